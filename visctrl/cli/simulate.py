"""``visctrl simulate``: one scenario file's run, its signals, metrics and figures."""

from __future__ import annotations

import argparse
import sys
import time

from ..scenario import Scenario, load_scenario
from .exits import _EPILOG, EXIT_OK
from .options import (
    _backend_option,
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
    _backend_option(sim)


def _describe(m: dict) -> str:
    return f"xi rel. error {m['xi_rel_err_final']:.1e}, final error {m['err_final']:.2e} px"


def _run_one(scenario: Scenario, out, figures: bool) -> dict:
    """Simulate ``scenario`` into ``out``; a failed run keeps what it computed there."""
    from ..blocks.block import SimulationError
    from ..io.writers import write_run
    from ..run.simulation import simulate

    try:
        result = simulate(scenario, progress=sys.stderr.isatty())
    except (SimulationError, KeyboardInterrupt) as err:
        partial = getattr(err, "partial", None)
        if partial is not None and partial.time.size > 1:
            partial.metrics["failed"] = str(err) or "interrupted"
            write_run(partial, out, figures=False)
        raise
    write_run(result, out, figures=figures)
    return result.metrics


def _timing(m: dict, start: float) -> str:
    total = time.perf_counter() - start
    setup = m.get("setup_s") or 0.0
    extra = f"compiling {setup:.2f} s, " if m.get("backend") == "compiled" else ""
    return f"wall {total:.1f} s ({extra}run {m['wall_s']:.2f} s)"


def _simulate(args, start: float) -> int:
    scenario = load_scenario(args.scenario)
    if args.backend is not None:
        scenario = scenario.replace(simulation={"backend": args.backend})
    _warn_hints(scenario)
    folder = _result_folder(args, compiles=scenario.simulation.backend == "compiled")
    with folder as work:
        m = _run_one(scenario, work, not args.no_figures)
    print(f"{_describe(m)}, {_timing(m, start)} -> {folder.written}")
    return EXIT_OK
