"""``visctrl tune``: a scenario's gains tuned by IPOPT through the compiled loop."""

from __future__ import annotations

import argparse
import sys
import time
import warnings

from ..scenario import ScenarioError, load_scenario
from .exits import _EPILOG, EXIT_OK
from .options import _only_with, _out_options, _result_folder, _scenario_argument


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
            "derivative-free optimiser as baselines (docs/tuning.md)."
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
        type=float,
        default=None,
        metavar="PX",
        help="limit on the image error at the end of the run, in px (a terminal constraint)",
    )
    cams = tn.add_mutually_exclusive_group()
    cams.add_argument(
        "--theta",
        metavar="START:STOP:STEP",
        help="camera angles in degrees, STOP included (default: the scenario's camera only)",
    )
    cams.add_argument("--random", type=int, metavar="N", help="N random cameras and starts")
    tn.add_argument("--seed", type=int, default=None, help="with --random: seed (default: 0)")
    tn.add_argument(
        "--worst-case", action="store_true", help="minimise the worst camera instead of the sum"
    )
    tn.add_argument("--max-iter", type=int, default=None, help="IPOPT iterations (default: 300)")
    tn.add_argument(
        "--no-baselines", action="store_true", help="skip the grid and derivative-free baselines"
    )


def _tune(args, start: float) -> int:
    from ..studies.sweep import parse_range
    from ..tuning.tuner import (
        PEAK_KEYS,
        TuneError,
        TuneOptions,
        TuneProblem,
        default_limits,
        random_cameras,
        theta_cameras,
        write_tune,
    )

    _only_with(args, "--random", "--seed")
    args.seed = 0 if args.seed is None else args.seed
    base = load_scenario(args.scenario)
    limits = {}
    for kind, option in _LIMIT_OPTIONS.items():
        value = getattr(args, option[2:].replace("-", "_"))
        if value is not None and value != _NO_LIMIT:
            for v in value if isinstance(value, tuple) else (value,):
                if not (v > 0 and v < float("inf")):
                    raise ScenarioError(f"{option}: must be a finite number > 0, got {v}")
            limits[kind] = value
    if args.seed < 0:
        raise ScenarioError(f"--seed: must be >= 0, got {args.seed}")
    if args.tau_max is None:
        # The torque default holds beside the other limits; only --tau-max none drops it.
        limits = {**default_limits(base), **limits}
    cameras = None
    try:
        if args.theta is not None:
            cameras = theta_cameras(*parse_range(args.theta, "--theta"))
        elif args.random is not None:
            cameras = random_cameras(base, args.random, args.seed)
        problem = TuneProblem(
            base,
            gains=args.gains,
            objective=args.objective,
            effort=args.effort,
            limits=limits,
            cameras=cameras,
            worst_case=args.worst_case,
        )
        options = TuneOptions(
            baselines=not args.no_baselines,
            **({} if args.max_iter is None else {"max_iter": args.max_iter}),
        )
        options.check(problem)  # before the folder is made
    except TuneError as err:
        raise ScenarioError(_tune_option_names(str(err))) from None

    if _unbounded(problem):
        give = "--tau-max, " if base.robot.model == "dynamic" else ""
        warnings.warn(
            "no torque, speed or command limit and no --effort: nothing but the gains' bounds "
            "stops the objective falling as they grow, so the tuning may run until the rollout "
            f"is unstable (give {give}--command-max, --speed-max or --effort)",
            stacklevel=1,
        )

    def report(row):
        print(
            f"round {row['round']} iteration {row['iteration']:3d}: objective "
            f"{row['objective']:.6g} (scaled), largest limit excess {row['max_violation']:.2e}",
            file=sys.stderr,
            flush=True,
        )

    folder = _result_folder(args)
    with folder as work:
        result = write_tune(problem, options, work, figures=not args.no_figures, progress=report)
    after = result.after
    worst = max(c.get("err_final", float("inf")) for c in after["per_camera"])
    given = max(c.get("err_final", float("inf")) for c in result.before["per_camera"])
    for which, summary in (("given", result.before), ("tuned", result.after)):
        failed = [c["error"] for c in summary["per_camera"] if c.get("error")]
        if failed:
            # Its figures are then inf; say why.
            warnings.warn(
                f"the {which} gains' run fails at {len(failed)} of "
                f"{len(summary['per_camera'])} camera(s): {failed[0]}",
                stacklevel=1,
            )
    if "err_final" not in result.limits and worst > max(10 * given, _SETTLED_PX):
        # An integral objective under a peak limit can trade the end of the
        # run for its start; only --err-final asks the loop to settle.
        warnings.warn(
            f"the tuned gains end {worst:.3g} px off at their worst camera (the given ones "
            f"{given:.3g} px); --err-final PX requires them to settle",
            stacklevel=1,
        )
    figures = [f"objective {result.before['objective']:.4g} -> {after['objective']:.4g}"]
    # The given gains' peaks beside the tuned ones: a higher objective is the limits' price.
    before = result.before.get("peaks", {})
    figures += [
        f"{PEAK_KEYS[k]} {max(before[k]):.4g} -> {max(v):.4g}" if k in before
        else f"{PEAK_KEYS[k]} {max(v):.4g}"
        for k, v in after["peaks"].items() if k in PEAK_KEYS
    ]  # fmt: skip
    figures.append(f"worst final error {worst:.3g} px")
    print(
        f"{result.status} after {result.iterations} iterations: {', '.join(figures)}; "
        f"wall {time.perf_counter() - start:.1f} s -> {folder.written}"
    )
    best = f"the best point found is in {folder.written / 'tune.json'}"
    if not result.feasible:
        if (result.baselines.get("grid") or {}).get("feasible"):
            best += "; the grid baseline's best point meets them on the tuning grid: "
            best += "baselines.grid.gains there"
        raise ScenarioError(
            f"tune: the optimiser could not meet the limits ({result.status}); {best}"
        )
    if not result.success:
        hint = ""
        if _unbounded(problem) and result.status in _RUNAWAY_STATUS:
            # The rollout's derivatives overflowed, or its KKT systems turned
            # singular: with nothing but the bounds to stop them, the gains
            # grew until the rollout left its stability region.
            hint = " (with no torque, speed or command limit and no --effort, the objective "
            hint += "falls as the gains grow until the rollout is unstable: give one)"
        raise ScenarioError(f"tune: IPOPT did not converge ({result.status}){hint}; {best}")
    return EXIT_OK


#: IPOPT's ends of a run whose gains grew until the rollout turned unstable
#: (not a cap on the iterations or the time).
_RUNAWAY_STATUS = ("Invalid_Number_Detected", "Restoration_Failed", "Error_In_Step_Computation")


def _unbounded(problem) -> bool:
    # No limit on what grows with the gains, and no effort weight against them.
    return not set(problem.limits) & {"tau", "dq", "u"} and not problem.effort


#: A final error (px) below which tuned gains count as settled, whatever the
#: given ones reached: the tuning's sense of converged (docs/tuning.md).
_SETTLED_PX = 0.1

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
}

#: The library's names of a tuning request and the options that set them.
_TUNE_OPTIONS = {
    "gains": "--gains",
    "objective": "--objective",
    "effort": "--effort",
    "max_iter": "--max-iter",
    "theta_cameras": "--theta",
    "random_cameras": "--random",
    "grid_points": "--gains",
    **{f"limits.{kind}": option for kind, option in _LIMIT_OPTIONS.items()},
}


def _tune_option_names(message: str) -> str:
    """A :class:`visctrl.tuning.TuneError` message naming the option instead of the field."""
    key, sep, rest = message.partition(": ")
    if key in ("theta_cameras", "random_cameras") and rest.startswith("--"):
        return rest  # it names the option already
    return f"{_TUNE_OPTIONS[key]}: {rest}" if sep and key in _TUNE_OPTIONS else message
