"""``visctrl sweep``: a scenario over a grid of camera angles or random cameras."""

from __future__ import annotations

import argparse
import time

from ..errors import UsageError
from ..registry.entries import law_names
from ..scenario import Scenario, ScenarioError, check_count, check_seconds, load_scenario
from ..scenario.camera import NOISE_BAND, SETTLED_PX
from .exits import _EPILOG, EXIT_OK, EXIT_PARTIAL
from .options import (
    _at_least,
    _finite_positive,
    _only_with,
    _out_options,
    _result_folder,
    _scenario_argument,
    _warn_hints,
)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl sweep``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    sw = sub.add_parser(
        "sweep",
        help="vary a scenario's camera over a grid or at random (compiled back end)",
        description=(
            "Run a scenario over a grid of camera angles (--theta) or N random cameras and "
            "start configurations (--random) on the compiled back end, and write runs.csv "
            "(one row per run, as runs finish), summary.json and figures (final error against "
            "theta, histogram of final errors)."
        ),
        epilog=_EPILOG,
    )
    _scenario_argument(sw)
    _out_options(sw)
    what = sw.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--theta",
        metavar="START:STOP:STEP",
        help="camera angles in degrees from START every STEP up to STOP, STOP included where "
        "a step lands on it (e.g. --theta -175:180:5)",
    )
    what.add_argument("--random", type=int, metavar="N", help="N random cameras and starts")
    sw.add_argument(
        "--seed",
        type=int,
        default=None,
        help="with --random: seed (default: 0); on a sampled camera each run draws its own "
        "camera.seed from it and the run's index",
    )
    sw.add_argument(
        "--scale-range",
        default=None,
        metavar="LO:HI",
        help="range of the scale alpha0 in px/m for --random (default: the scenario's "
        "camera.scale from 2/3 to 4/3 of it; the paper's 75000 gives 50000:100000)",
    )
    sw.add_argument(
        "--depth-range",
        default=None,
        metavar="LO:HI",
        help="range of the depth in m for --random (default: the scenario's camera.depth "
        "from 2/3 to 4/3 of it; the paper's 1.5 gives 1:2)",
    )
    sw.add_argument(
        "--tol",
        type=float,
        default=None,
        help=f"a run converged if its final error is at most this, in px (default: "
        f"{SETTLED_PX:g}, the tuning's settled error, or {NOISE_BAND:g} times a noisy "
        f"camera's spread, camera.noise_px and its rounding)",
    )
    sw.add_argument("--chunk", type=int, default=64, help="runs per batch call (default: 64)")
    sw.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="send chunks to this Dask distributed scheduler (needs visctrl[dask])",
    )
    sw.add_argument(
        "--connect-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="with --scheduler: give up connecting after this long (default: 10)",
    )
    sw.add_argument(
        "--worker-timeout",
        type=float,
        default=None,
        metavar="SECONDS",
        help="with --scheduler: stop, keeping the finished runs, when no Dask worker has been "
        "there for this long (default: 60)",
    )
    sw.add_argument(
        "--max-runs",
        type=int,
        default=None,
        metavar="N",
        help="refuse a sweep of more than N runs per law (default: limits.max_runs, 1000000)",
    )
    sw.add_argument(
        "--law",
        default=None,
        metavar="LAW[,LAW...]",
        help=f"control law(s) to sweep, comma-separated, from {', '.join(law_names())} "
        "(default: the scenario's); the figures overlay them",
    )


def _sweep(args, start: float) -> int:
    from ..studies import sweep
    from ..studies.cluster import close, connect
    from ..studies.sweep import parse_laws, parse_range, random_cases, run_sweep, theta_cases

    _only_with(args, "--random", "--seed", "--scale-range", "--depth-range")
    _only_with(args, "--scheduler", "--connect-timeout", "--worker-timeout")
    args.seed = 0 if args.seed is None else args.seed
    base = load_scenario(args.scenario).replace(simulation={"backend": "compiled"})
    if args.tol is not None:
        _finite_positive("--tol", args.tol)
    _at_least("--seed", args.seed, 0)
    _at_least("--chunk", args.chunk, 1)
    check_count("--chunk", args.chunk, "max_batch", "runs in one call", error=UsageError)
    max_runs = sweep.LIMIT if args.max_runs is None else args.max_runs
    given = {
        "--connect-timeout": (args.connect_timeout, sweep.CONNECT_TIMEOUT),
        "--worker-timeout": (args.worker_timeout, sweep.WORKER_TIMEOUT),
    }
    timeouts = {k: default if v is None else v for k, (v, default) in given.items()}
    for option, value in timeouts.items():
        check_seconds(option, value, error=UsageError)
    # The cases are generated as the sweep reads them; only their number is known here.
    if args.theta is not None:
        varied, cases = theta_cases(*parse_range(args.theta, "--theta"), max_runs=max_runs)
        describe = {"theta": args.theta}
    else:
        # Only the ranges given: random_cases holds the defaults.
        ranges = {
            key: parse_range(text, option, parts=2)
            for key, text, option in (
                ("scale_range", args.scale_range, "--scale-range"),
                ("depth_range", args.depth_range, "--depth-range"),
            )
            if text is not None
        }
        varied, cases = random_cases(base, args.random, args.seed, max_runs=max_runs, **ranges)
        used = sweep.camera_ranges(base) | ranges
        _check_random_cameras(base, used, ranges)
        describe = {"random": args.random, "seed": args.seed}
        describe.update({k: list(v) for k, v in used.items()})
    chosen = None
    if args.law is not None:
        chosen = parse_laws(args.law, "--law")
        describe["laws"] = chosen
    # Connected before the result folder is touched: a bad address writes nothing.
    client = None
    if args.scheduler is not None:
        client = connect(args.scheduler, timeout=timeouts["--connect-timeout"])
    try:
        folder = _result_folder(args)
        # Hints once the options are good: a usage error is then its one line.
        _warn_hints(base)
        with folder as work:
            summary = run_sweep(
                base,
                cases,
                varied,
                work,
                laws=chosen,
                tol=sweep.default_tol(base) if args.tol is None else args.tol,
                chunk=args.chunk,
                scheduler=client,
                progress=True,
                figures=not args.no_figures,
                describe=describe,
                worker_timeout=timeouts["--worker-timeout"],
            )
    finally:
        if client is not None:
            close(client)
    print(
        f"{summary['runs']} runs: {summary['converged']} converged "
        f"(final error <= {summary['tol_px']:g} px), {summary['unconverged']} did not"
        f"{_largest_final(summary)}, {summary['failed']} failed; "
        f"wall {time.perf_counter() - start:.1f} s (runs {summary['wall_s']:.2f} s) "
        f"-> {folder.written}"
    )
    return EXIT_PARTIAL if summary["failed"] else EXIT_OK


def _check_random_cameras(base: Scenario, used: dict, given: dict) -> None:
    """Refuse ``--scale-range`` and ``--depth-range`` that would give cameras no run can take.

    ``|alpha| = scale f / (depth - f)`` grows with the scale and falls with the
    depth, and the image's bounds with ``|alpha|``: the cameras of the two
    corners with the largest and the smallest ``|alpha|`` bound every random one.
    """
    (lo, hi), (dlo, dhi) = used["scale_range"], used["depth_range"]
    for scale, depth, first in ((hi, dlo, "scale_range"), (lo, dhi, "depth_range")):
        try:
            base.replace(camera={"scale": scale, "depth": depth})
        except ScenarioError as err:
            other = "depth_range" if first == "scale_range" else "scale_range"
            key = first if first in given else other if other in given else None
            option = "--random" if key is None else "--" + key.replace("_", "-")
            raise UsageError(
                f"{option}: the camera at scale {scale:g} px/m and depth {depth:g} m: {err}"
            ) from None


def _largest_final(summary: dict) -> str:
    """The largest final error when some runs did not converge, so ``--tol`` can be chosen.

    A sampled camera's error settles to a band set by its latency and noise
    rather than to zero; the default tolerance suits the ideal camera.
    """
    errs = [v["err_final_max"] for v in summary["by_law"].values()]
    errs = [e for e in errs if e is not None]
    if not summary["unconverged"] or not errs:
        return ""
    return f" (largest final error {max(errs):.3g} px; see --tol)"
