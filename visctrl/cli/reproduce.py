"""``visctrl reproduce``: the paper's kinematic and dynamic cases (§5) and their figures."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from ..scenario import Scenario
from .exits import _EPILOG, EXIT_OK
from .options import _backend_option, _out_options, _result_folder, _set_by_option
from .simulate import _describe, _run_one, _timing

_CASES = ("kinematic", "dynamic")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl reproduce``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    rep = sub.add_parser(
        "reproduce",
        help="run the paper's kinematic and dynamic cases (§5) and write their figures",
        description=(
            "Run the paper's §5 study: the kinematic and the dynamic (joint PD) case. "
            "Each case gets a folder with signals.csv, states.csv, metrics.json, scenario.json and "
            "the figures matching the paper's Figs. 2, 3, 5, 7 and 9; summary.md tabulates both."
        ),
        epilog=_EPILOG,
    )
    _out_options(rep, default=Path("results"))
    rep.add_argument(
        "--duration", type=float, default=None, help="override the horizon in seconds (default: 6)"
    )
    _backend_option(rep)


def _reproduce(args, start: float) -> int:
    from ..io.writers import summary_table

    scenarios = {}
    for case in _CASES:
        scenario = Scenario.paper(case)
        if args.backend is not None:
            scenario = scenario.replace(simulation={"backend": args.backend})
        if args.duration is not None:
            scenario = _set_by_option(scenario, "--duration", "simulation.duration", args.duration)
        scenarios[case] = scenario
    rows = {}
    compiles = any(sc.simulation.backend == "compiled" for sc in scenarios.values())
    with _result_folder(args, compiles=compiles) as work:
        for case, scenario in scenarios.items():
            # Each case's own wall time; the first's has the command's start in it.
            began = time.perf_counter() if rows else start
            rows[case] = m = _run_one(scenario, work.sub(case), not args.no_figures)
            # Written after each case, so a later failure keeps what was done.
            text = "# Paper §5 reproduced\n\n"
            if len(rows) < len(scenarios):
                text += f"**Incomplete: {len(rows)} of {len(scenarios)} cases finished**\n\n"
            text += summary_table(rows)
            work.write_text("summary.md", text)
            print(f"{case}: {_describe(m)}, {_timing(m, began)} -> {args.out / case}")
    return EXIT_OK
