"""``visctrl simulate``: one scenario file's run, its signals, metrics and figures."""

from __future__ import annotations

import argparse
import sys
import time

from ..scenario import BACKENDS, Scenario, load_scenario
from .exits import _EPILOG, EXIT_OK
from .options import (
    _out_options,
    _result_folder,
    _scenario_argument,
    _warn_hints,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl simulate``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    sim = sub.add_parser(
        "simulate",
        help="simulate a scenario file",
        description=(
            "Simulate the scenario in a TOML file and write signals.csv, metrics.json and figures."
        ),
        epilog=_EPILOG,
    )
    _scenario_argument(sim)
    _out_options(sim)
    sim.add_argument(
        "--backend",
        choices=(*BACKENDS, MUJOCO),
        default=None,
        help="python-control's input_output_response on the interconnect or on the fused "
        "loop, the compiled CasADi loop, or a MuJoCo arm seen by its rendered camera (a "
        "sampled scenario; writes camera.gif too; pip install 'visctrl[mujoco]') (default: "
        "the scenario's, 'control')",
    )


#: The back end run on MuJoCo (``visctrl.mujoco.BACKEND``; named here for a quick ``--help``).
MUJOCO = "mujoco"

#: The camera's view a MuJoCo run writes beside its figures.
VIDEO_FILE = "camera.gif"


def _describe(m: dict) -> str:
    text = f"xi rel. error {m['xi_rel_err_final']:.1e}, final error {m['err_final']:.2e} px"
    rendered = m.get("mujoco")
    if rendered and rendered.get("fps"):
        text += f", {rendered['fps']:.0f} frames/s ({rendered['gl']})"
    return text


def _run_one(scenario: Scenario, out, figures: bool, backend: str | None = None) -> dict:
    """Simulate ``scenario`` into ``out``; a failed run keeps what it computed there."""
    from ..blocks.block import SimulationError
    from ..io.writers import write_run
    from ..run.simulation import simulate

    try:
        result = simulate(scenario, progress=sys.stderr.isatty(), backend=backend)
    except (SimulationError, KeyboardInterrupt) as err:
        partial = getattr(err, "partial", None)
        if partial is not None and partial.time.size > 1:
            partial.metrics["failed"] = str(err) or "interrupted"
            write_run(partial, out, figures=False)
            if isinstance(err, SimulationError):  # a stop is kept quick; a failure, seen
                _write_video(partial, out)
        raise
    write_run(result, out, figures=figures)
    _write_video(result, out)
    return result.metrics


def _write_video(result, out) -> None:
    if getattr(result, "images", None):
        with out.open(VIDEO_FILE, "wb", atomic=True) as fh:
            result.save_gif(fh)


def _check_rendered(scenario: Scenario) -> None:
    """Refuse, before a folder is made, what a MuJoCo run cannot do: a usage error naming it."""
    from ..errors import UsageError
    from ..mujoco.gl import gl_backend

    if not scenario.camera.sampled:
        raise UsageError(
            "--backend mujoco: renders the camera's frames; the scenario needs "
            "camera.frame_rate (docs/mujoco.md)"
        )
    gl_backend()  # no MuJoCo or no OpenGL: said now, in one line
    from ..mujoco import MujocoSpec, check_view

    check_view(scenario, MujocoSpec())  # a task out of the image: said now too


def _timing(m: dict, start: float) -> str:
    total = time.perf_counter() - start
    setup = m.get("setup_s") or 0.0
    extra = f"compiling {setup:.2f} s, " if m.get("backend") == "compiled" else ""
    return f"wall {total:.1f} s ({extra}run {m['wall_s']:.2f} s)"


def _simulate(args, start: float) -> int:
    scenario = load_scenario(args.scenario)
    rendered = args.backend == MUJOCO
    if args.backend is not None and not rendered:
        scenario = scenario.replace(simulation={"backend": args.backend})
    if rendered:
        _check_rendered(scenario)
    folder = _result_folder(
        args, compiles=scenario.simulation.backend == "compiled" and not rendered
    )
    _warn_hints(scenario)  # once the run can go ahead: a refusal is its one line
    with folder as work:
        m = _run_one(scenario, work, not args.no_figures, MUJOCO if rendered else None)
    print(f"{_describe(m)}, {_timing(m, start)} -> {folder.written}")
    return EXIT_OK
