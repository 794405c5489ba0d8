"""``visctrl tune``: a scenario's gains tuned by IPOPT through the compiled loop."""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from ..errors import UsageError
from ..scenario import load_scenario
from .exits import _EPILOG, EXIT_OK
from .options import _out_options, _result_folder, _scenario_argument


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``visctrl tune``'s parser to ``sub``.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The subparsers of the ``visctrl`` parser.
    """
    tn = sub.add_parser(
        "tune",
        help="tune the gains with IPOPT and exact derivatives through the compiled loop",
        description=(
            "Tune a scenario's gains (IPOPT on the compiled loop's rollout, exact gradients) to "
            "minimise the image error's ISE or ITAE under limits on the joint torque, speed or "
            "command, over a set of cameras; write tuned.toml (loadable by visctrl simulate), "
            "tune.json, tune.md and before/after figures, with a coarse grid and a "
            "derivative-free optimiser as baselines, except over a camera range "
            "(docs/tuning.md)."
        ),
        epilog=_EPILOG,
    )
    _scenario_argument(tn)
    _out_options(tn)
    tn.add_argument(
        "--gains",
        default=None,
        metavar="NAME[,NAME...]",
        help="gains to tune: k1, k0, kp, kv (every joint) or one joint's, as kp_0 "
        "(default: every one the loop has)",
    )
    tn.add_argument(
        "--per-axis",
        action="store_true",
        help="tune k1, k0 on each screen axis on its own (default: one factor on both, which "
        "keeps the loop's response the same whatever the camera's rotation)",
    )
    tn.add_argument("--objective", choices=("ise", "itae"), default="ise", help="default: ise")
    tn.add_argument(
        "--effort", type=float, default=0.0, metavar="W", help="weight on the effort integral"
    )
    tn.add_argument(
        "--tau-max",
        type=_limit_or_none,
        default=None,
        metavar="NM",
        help="limit on |tau_i| in N m, one or one per joint (150,90); default: the scenario's "
        "robot.tau_max, else 200 on the dynamic arm; 'none': no torque limit",
    )
    tn.add_argument(
        "--speed-max",
        type=_per_joint,
        default=None,
        metavar="RAD_S",
        help="limit on |dq_i| in rad/s, one or one per joint",
    )
    tn.add_argument(
        "--command-max", type=float, default=None, metavar="M_S", help="limit on |u| in m/s"
    )
    tn.add_argument(
        "--err-final",
        type=_limit_or_none,
        default=None,
        metavar="PX",
        help="limit on the image error over the last --settle seconds, in px (default: 0.05, "
        "or 3 times a noisy camera's noise_px where that is larger); 'none': no such limit",
    )
    tn.add_argument(
        "--damping",
        type=_limit_or_none,
        default=None,
        metavar="ZETA",
        help="least damping ratio of each joint PD loop, kv / (2 sqrt(kp M_jj(q))) along the "
        "run, one or one per joint (default: 0.5 on the dynamic arm); 'none': no such limit",
    )
    tn.add_argument(
        "--settle",
        type=float,
        default=None,
        metavar="S",
        help="seconds at the end of the run over which the error stays below --err-final "
        "(default: 1, or a sixth of a run shorter than 6 s; 0: the last instant only)",
    )
    cams = tn.add_mutually_exclusive_group()
    cams.add_argument(
        "--theta",
        metavar="START:STOP[:STEP]",
        help="camera angles in degrees from START to STOP: every STEP (STOP included where a "
        "step lands on it), or without STEP every angle of the range, by the exchange method, "
        "checked every degree (default: the scenario's camera only)",
    )
    cams.add_argument("--random", type=int, metavar="N", help="N random cameras and starts")
    tn.add_argument(
        "--starts",
        type=int,
        default=None,
        metavar="N",
        help="N random reachable starting configurations besides the scenario's (and its "
        "arm.starts): every camera from each (default: 0)",
    )
    tn.add_argument(
        "--check-starts",
        type=int,
        default=None,
        metavar="N",
        help="N more random reachable starts the tuned gains are run from but not tuned for, "
        "at each camera (over a range, every fifth angle of the dense check): tune.md says "
        "which hold the limits (default: 8; 0: none)",
    )
    tn.add_argument(
        "--seed",
        type=int,
        default=None,
        help="with --random, --starts or --check-starts: seed (default: 0)",
    )
    tn.add_argument(
        "--bumpless",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="tune the PI law started bumpless, its first command zero (controller.bumpless, "
        "written into tuned.toml): a step at the start is a torque kick no damped joint loop "
        "holds under a limit (default: on; --no-bumpless tunes the law as the scenario has it)",
    )
    tn.add_argument(
        "--worst-case", action="store_true", help="minimise the worst camera instead of the sum"
    )
    tn.add_argument("--max-iter", type=int, default=None, help="IPOPT iterations (default: 300)")
    base = tn.add_mutually_exclusive_group()
    base.add_argument(
        "--no-baselines", action="store_true", help="skip the grid and derivative-free baselines"
    )
    base.add_argument(
        "--baselines",
        default=None,
        metavar="NAME[,NAME...]",
        help="baselines to run: grid, nelder-mead, powell, cma-es, tpe (cma-es and tpe need "
        "pip install 'visctrl[baselines]'), or all (those installed); default: grid,nelder-mead, "
        "none over a --theta range without a step",
    )


def _tune(args, start: float) -> int:
    import numpy as np

    from ..errors import TuneError
    from ..scenario.bounds import check_count
    from ..tuning.cases import random_cameras, random_starts, theta_cameras, theta_range
    from ..tuning.options import TuneOptions
    from ..tuning.problem import DEFAULT_CHECK_STARTS, TuneProblem, default_limits
    from ..tuning.report import tune_failure, tune_summary, tune_warnings, unbounded, write_tune

    if args.seed is not None and args.starts is None and args.random is None:
        if args.check_starts == 0:  # no draw the seed would seed
            raise UsageError("--seed: applies only with --random, --starts or --check-starts")
    args.seed = 0 if args.seed is None else args.seed
    base = load_scenario(args.scenario)
    limits = {}
    for kind, option in _LIMIT_OPTIONS.items():
        value = getattr(args, option[2:].replace("-", "_"))
        if value is not None and value != _NO_LIMIT:
            for v in value if isinstance(value, tuple) else (value,):
                if not (v > 0 and v < float("inf")):
                    raise UsageError(f"{option}: must be a finite number > 0, got {v}")
            limits[kind] = value
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    # The defaults hold beside the limits given; 'none' drops one.
    defaults = default_limits(base)
    for kind, option in _LIMIT_OPTIONS.items():
        if getattr(args, option[2:].replace("-", "_")) == _NO_LIMIT:
            defaults.pop(kind, None)
    limits = {**defaults, **limits}
    cameras = None
    try:
        if args.theta is not None:
            values = _theta(args.theta)
            cameras = theta_cameras(*values) if len(values) == 3 else theta_range(*values)
        elif args.random is not None:
            cameras = random_cameras(base, args.random, args.seed)
        n = 0 if args.starts is None else args.starts
        m = DEFAULT_CHECK_STARTS if args.check_starts is None else args.check_starts
        for option, count in (("--starts", n), ("--check-starts", m)):
            if count < 0:
                raise UsageError(f"{option}: must be >= 0, got {count}")
        # One stream: the starts tuned for, then those checked, never the same draw.
        check_count("--starts", n, "max_cameras", "starts", error=UsageError)
        check_count("--check-starts", m, "max_cameras", "starts", error=UsageError)
        # Random cameras bring starts of their own, drawn from the same seed:
        # none of those is drawn again (as a start tuned for, or as one checked).
        own = []
        if args.random is not None:
            own = [tuple(c["arm"]["q0"]) for c in cameras if "q0" in c.get("arm", {})]

        def others(drawn):
            return [q for q in drawn if not any(np.allclose(q, o, rtol=0, atol=1e-12) for o in own)]

        try:
            # The stream's first n + m that are no camera's own (a draw of more
            # starts begins with the same ones): the few skipped are drawn on.
            drawn, count = [], n + m
            while len(drawn) < n + m:
                drawn = others(random_starts(base, count, args.seed)) if count else []
                count += n + m - len(drawn)
        except TuneError as err:
            option = "--starts" if n else "--check-starts"
            raise UsageError(f"{option}: {str(err).partition(': ')[2]}") from None
        starts, check_starts = drawn[:n], drawn[n : n + m]
        problem = TuneProblem(
            base,
            gains=args.gains,
            objective=args.objective,
            effort=args.effort,
            limits=limits,
            cameras=cameras,
            worst_case=args.worst_case,
            starts=starts,
            check_starts=check_starts,
            **({} if args.settle is None else {"settle": args.settle}),
            **({"shared": ()} if args.per_axis else {}),
            **({} if args.bumpless is None else {"bumpless": args.bumpless}),
        )
        options = TuneOptions(
            baselines=False if args.no_baselines else (args.baselines or True),
            **({} if args.max_iter is None else {"max_iter": args.max_iter}),
        )
        options.check(problem)  # before the folder is made
    except TuneError as err:
        raise UsageError(_tune_option_names(str(err))) from None

    if unbounded(problem):
        give = "--tau-max, " if base.robot.model == "dynamic" else ""
        warnings.warn(
            "no torque, speed or command limit and no --effort: nothing but the gains' bounds "
            "stops the objective falling as they grow, so the tuning may run until the rollout "
            f"is unstable (give {give}--command-max, --speed-max or --effort)",
            stacklevel=1,
        )

    def report(row):
        exchange = f"exchange {row['exchange']} " if "exchange" in row else ""
        print(
            f"{exchange}round {row['round']} iteration {row['iteration']:3d}: objective "
            f"{row['objective']:.6g} (scaled), largest limit excess {row['max_violation']:.2e}",
            file=sys.stderr,
            flush=True,
        )

    folder = _result_folder(args)
    with folder as work:
        result = write_tune(problem, options, work, figures=not args.no_figures, progress=report)
    for message in tune_warnings(result):
        warnings.warn(message, stacklevel=1)
    print(f"{tune_summary(result)}; wall {time.perf_counter() - start:.1f} s -> {folder.written}")
    failure = tune_failure(result, problem, folder.written / "tune.json")
    if failure is not None:
        raise failure
    return EXIT_OK


def _theta(text: str) -> tuple[float, ...]:
    """``--theta``'s ``START:STOP`` (a range) or ``START:STOP:STEP`` (a grid) as numbers."""
    from ..studies.sweep import parse_range

    message = f"--theta: expected START:STOP or START:STOP:STEP (degrees), got {text!r}"
    parts = text.count(":") + 1
    if parts not in (2, 3):
        raise UsageError(message)
    try:
        return parse_range(text, "--theta", parts=parts)
    except UsageError:
        raise UsageError(message) from None


#: ``--tau-max none``: no torque limit, not the default one.
_NO_LIMIT = "none"


def _per_joint(text: str, also: str = ""):
    """A limit: one number, or one per joint separated by commas (a tuple)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number or one per joint (150,90){also}, got {text!r}"
        ) from None
    return values[0] if len(values) == 1 else values


def _limit_or_none(text: str):
    """A limit's value (or one per joint), or ``none`` (the option's default limit dropped)."""
    if text.strip().lower() == _NO_LIMIT:
        return _NO_LIMIT
    return _per_joint(text, also=" or 'none'")


#: The option that sets each limit of a tuning.
_LIMIT_OPTIONS = {
    "tau": "--tau-max",
    "dq": "--speed-max",
    "u": "--command-max",
    "err_final": "--err-final",
    "damping": "--damping",
}

#: The library's names of a tuning request and the options that set them.
_TUNE_OPTIONS = {
    "gains": "--gains",
    "objective": "--objective",
    "effort": "--effort",
    "max_iter": "--max-iter",
    "theta_cameras": "--theta",
    "theta_range": "--theta",
    "random_cameras": "--random",
    "random_starts": "--starts",
    "starts": "--starts",
    "grid_points": "--gains",
    "baselines": "--baselines",
    "settle": "--settle",
    "shared": "--gains",
    **{f"limits.{kind}": option for kind, option in _LIMIT_OPTIONS.items()},
}


def _tune_option_names(message: str) -> str:
    """A :class:`~visctrl.errors.TuneError` message naming the option instead of the field."""
    key, sep, rest = message.partition(": ")
    if key in ("theta_cameras", "random_cameras", "random_starts") and rest.startswith("--"):
        return rest  # it names the option already
    return f"{_TUNE_OPTIONS[key]}: {rest}" if sep and key in _TUNE_OPTIONS else message
