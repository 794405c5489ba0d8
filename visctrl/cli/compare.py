"""``visctrl compare``: every law and estimator on one scenario, side by side."""

from __future__ import annotations

import argparse
import time

from ..registry.entries import estimators, laws
from ..scenario import load_scenario
from .exits import _EPILOG, EXIT_OK, EXIT_PARTIAL
from .options import _backend_option, _out_options, _result_folder, _scenario_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl compare``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    cmp_ = sub.add_parser(
        "compare",
        help="run every controller and estimator on a scenario, side by side",
        description=_compare_description(),
        epilog=_EPILOG,
    )
    _scenario_argument(cmp_)
    _out_options(cmp_)
    _backend_option(cmp_)


def _compare_description() -> str:
    # From the registry, so that registered laws and estimators are listed too.
    estimating = [law.name for law in laws() if law.uses_estimate]
    others = [law.name for law in laws() if not law.uses_estimate]
    exact = [e.name for e in estimators() if e.exact]
    adaptive = [e.name for e in estimators() if not e.exact]
    text = f"Run each law that uses an estimate ({', '.join(estimating)}) with every "
    text += f"estimator that puts it out (exact: {', '.join(exact) or 'none'}; "
    text += f"asymptotic: {', '.join(adaptive) or 'none'})"
    if others:
        text += f", and the laws {', '.join(others)}"
    return text + ", on one scenario; write comparison.csv, comparison.md and overlaid figures."


def _compare(args, start: float) -> int:
    from ..studies.compare import run_compare

    scenario = load_scenario(args.scenario)
    backend = args.backend or scenario.simulation.backend
    folder = _result_folder(args, compiles=backend == "compiled")
    with folder as work:
        rows = run_compare(
            scenario,
            work,
            backend=args.backend,
            figures=not args.no_figures,
            progress=True,
        )
    failed = sum(bool(r["failed"]) for r in rows)
    print(
        f"{len(rows)} combinations ({failed} failed), wall {time.perf_counter() - start:.1f} s "
        f"-> {folder.written / 'comparison.md'}"
    )
    return EXIT_PARTIAL if failed else EXIT_OK
