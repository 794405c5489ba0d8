"""The ``visctrl`` command line: ``reproduce``, ``simulate`` and ``sweep``."""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from .block import SimulationError
from .output import summary_table, write_run
from .registry import estimators, law_names, laws
from .scenario import BACKENDS, Scenario, ScenarioError, load_scenario
from .simulate import simulate

__all__ = ["main"]

_CASES = ("kinematic", "dynamic")


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="visctrl",
        description=(
            "Uncalibrated fixed-camera visual servoing of planar arms: an exact algebraic "
            "identifier of the camera's xi = alpha exp(j theta) driving an image-space PI law."
        ),
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's kinematic and dynamic cases (§5) and write their figures",
        description=(
            "Run the paper's §5 study: the kinematic and the dynamic (joint PD) case. "
            "Each case gets a folder with signals.csv, metrics.json, scenario.json and the "
            "figures matching the paper's Figs. 2, 3, 5, 7 and 9; summary.md tabulates both."
        ),
    )
    rep.add_argument(
        "--out", type=Path, default=Path("results"), help="output folder (default: results)"
    )
    rep.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    rep.add_argument(
        "--duration", type=float, default=None, help="override the horizon in seconds (default: 6)"
    )
    _backend_option(rep)

    sim = sub.add_parser(
        "simulate",
        help="simulate a scenario file",
        description=(
            "Simulate the scenario in a TOML file and write signals.csv, metrics.json and figures."
        ),
    )
    sim.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    sim.add_argument("--out", type=Path, required=True, help="output folder")
    sim.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _backend_option(sim)

    sw = sub.add_parser(
        "sweep",
        help="vary a scenario's camera over a grid or at random (compiled back end)",
        description=(
            "Run a scenario over a grid of camera angles (--theta) or N random cameras and "
            "start configurations (--random) on the compiled back end, and write runs.csv "
            "(one row per run), summary.json and figures (final error against theta, "
            "histogram of final errors)."
        ),
    )
    sw.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    sw.add_argument("--out", type=Path, required=True, help="output folder")
    what = sw.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--theta",
        metavar="START:STOP:STEP",
        help="camera angles in degrees, STOP included; write --theta=-175:180:5 "
        "when START is negative",
    )
    what.add_argument("--random", type=int, metavar="N", help="N random cameras and starts")
    sw.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    sw.add_argument(
        "--scale-range",
        default="50000:100000",
        metavar="LO:HI",
        help="range of the scale alpha0 in px/m for --random (default: 50000:100000)",
    )
    sw.add_argument(
        "--depth-range",
        default="1.0:2.0",
        metavar="LO:HI",
        help="range of the depth in m for --random (default: 1.0:2.0)",
    )
    sw.add_argument(
        "--tol",
        type=float,
        default=1e-3,
        help="a run converged if its final error is at most this, in px (default: 1e-3)",
    )
    sw.add_argument("--chunk", type=int, default=64, help="runs per batch call (default: 64)")
    sw.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="send chunks to this Dask distributed scheduler (needs visctrl[dask])",
    )
    sw.add_argument(
        "--law",
        default=None,
        metavar="LAW[,LAW...]",
        help=f"control law(s) to sweep, comma-separated, from {', '.join(law_names())} "
        "(default: the scenario's); the figures overlay them",
    )
    sw.add_argument("--no-figures", action="store_true", help="skip the PNG figures")

    cmp_ = sub.add_parser(
        "compare",
        help="run every controller and estimator on a scenario, side by side",
        description=_compare_description(),
    )
    cmp_.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    cmp_.add_argument("--out", type=Path, required=True, help="output folder")
    cmp_.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    _backend_option(cmp_)
    return p


def _compare_description() -> str:
    # From the registry, so that registered laws and estimators are listed too.
    estimating = [law.name for law in laws() if law.uses_estimate]
    others = [law.name for law in laws() if not law.uses_estimate]
    exact = [e.name for e in estimators() if e.exact]
    adaptive = [e.name for e in estimators() if not e.exact]
    text = f"Run each law that uses the estimate of xi ({', '.join(estimating)}) with every "
    text += f"estimator (exact: {', '.join(exact) or 'none'}; "
    text += f"asymptotic: {', '.join(adaptive) or 'none'})"
    if others:
        text += f", and the laws {', '.join(others)}"
    return text + ", on one scenario; write comparison.csv, comparison.md and overlaid figures."


def _backend_option(parser):
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default=None,
        help="python-control's input_output_response or the compiled CasADi loop "
        "(default: the scenario's, 'control')",
    )


def _run_one(scenario: Scenario, out: Path, figures: bool, backend: str | None = None) -> dict:
    if backend is not None:
        scenario = scenario.replace(simulation={"backend": backend})
    try:
        result = simulate(scenario, progress=sys.stderr.isatty())
    except SimulationError as err:
        partial = getattr(err, "partial", None)
        if partial is not None and partial.time.size > 1:
            partial.metrics["failed"] = str(err)
            write_run(partial, out, figures=False)
        raise
    write_run(result, out, figures=figures)
    return result.metrics


def _reproduce(args) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    rows = {}
    for case in _CASES:
        scenario = Scenario.paper(case)
        if args.duration is not None:
            scenario = scenario.replace(simulation={"duration": args.duration})
        rows[case] = _run_one(scenario, args.out / case, not args.no_figures, args.backend)
        # Written after each case, so a later failure keeps what was done.
        text = "# Paper §5 reproduced\n\n" + summary_table(rows)
        (args.out / "summary.md").write_text(text)
        m = rows[case]
        print(
            f"{case}: xi rel. error {m['xi_rel_err_final']:.1e}, final error "
            f"{m['err_final']:.2e} px, wall {m['wall_s']:.1f} s -> {args.out / case}"
        )
    return 0


def _simulate(args) -> int:
    scenario = load_scenario(args.scenario)
    m = _run_one(scenario, args.out, not args.no_figures, args.backend)
    print(
        f"xi rel. error {m['xi_rel_err_final']:.1e}, final error {m['err_final']:.2e} px, "
        f"wall {m['wall_s']:.1f} s -> {args.out}"
    )
    return 0


def _sweep(args) -> int:
    from .sweep import parse_laws, parse_range, random_cases, run_sweep, theta_grid

    base = load_scenario(args.scenario).replace(simulation={"backend": "compiled"})
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise ScenarioError(f"--tol: must be a finite number > 0, got {args.tol}")
    if args.seed < 0:
        raise ScenarioError(f"--seed: must be >= 0, got {args.seed}")
    if args.chunk < 1:
        raise ScenarioError(f"--chunk: must be >= 1, got {args.chunk}")
    if args.theta is not None:
        grid = theta_grid(*parse_range(args.theta, "--theta"))
        varied = ["theta_deg"]
        overrides = [{"camera": {"theta_deg": float(th)}} for th in grid]
        describe = {"theta": args.theta}
    else:
        varied, overrides = random_cases(
            base,
            args.random,
            args.seed,
            scale_range=parse_range(args.scale_range, "--scale-range", parts=2),
            depth_range=parse_range(args.depth_range, "--depth-range", parts=2),
        )
        describe = {
            "random": args.random,
            "seed": args.seed,
            "scale_range": args.scale_range,
            "depth_range": args.depth_range,
        }
    chosen = None
    if args.law is not None:
        chosen = parse_laws(args.law, "--law")
        describe["laws"] = chosen
    summary = run_sweep(
        base,
        overrides,
        varied,
        args.out,
        laws=chosen,
        tol=args.tol,
        chunk=args.chunk,
        scheduler=args.scheduler,
        progress=sys.stderr.isatty(),
        figures=not args.no_figures,
        describe=describe,
    )
    print(
        f"{summary['runs']} runs: {summary['converged']} converged, {summary['failed']} failed, "
        f"wall {summary['wall_s']:.1f} s -> {args.out}"
    )
    return 0


def _compare(args) -> int:
    from .compare import run_compare

    scenario = load_scenario(args.scenario)
    rows = run_compare(
        scenario,
        args.out,
        backend=args.backend,
        figures=not args.no_figures,
        progress=sys.stderr.isatty(),
    )
    failed = sum(bool(r["failed"]) for r in rows)
    print(f"{len(rows)} combinations ({failed} failed) -> {args.out / 'comparison.md'}")
    return 0


def _one_line_warning(message, category, filename, lineno, line=None) -> str:
    return f"visctrl: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visctrl`` command; returns the exit status."""
    warnings.formatwarning = _one_line_warning
    args = _parser().parse_args(argv)
    # A run that overflows is reported by its SimulationError; NumPy's own
    # floating-point warnings on the way there would only add noise.
    with np.errstate(all="ignore"):
        return _dispatch(args)


def _dispatch(args) -> int:
    try:
        if args.command == "reproduce":
            return _reproduce(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "compare":
            return _compare(args)
        return _simulate(args)
    except (ScenarioError, SimulationError, OSError) as err:
        print(f"visctrl: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("visctrl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
