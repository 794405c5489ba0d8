"""The ``visctrl`` command line: ``reproduce`` and ``simulate``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .block import SimulationError
from .output import summary_table, write_run
from .scenario import Scenario, ScenarioError, load_scenario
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
    return p


def _run_one(scenario: Scenario, out: Path, figures: bool) -> dict:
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
        rows[case] = _run_one(scenario, args.out / case, not args.no_figures)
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
    m = _run_one(scenario, args.out, not args.no_figures)
    print(
        f"xi rel. error {m['xi_rel_err_final']:.1e}, final error {m['err_final']:.2e} px, "
        f"wall {m['wall_s']:.1f} s -> {args.out}"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visctrl`` command; returns the exit status."""
    args = _parser().parse_args(argv)
    try:
        if args.command == "reproduce":
            return _reproduce(args)
        return _simulate(args)
    except (ScenarioError, SimulationError, OSError) as err:
        print(f"visctrl: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("visctrl: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
