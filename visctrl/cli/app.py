"""The ``visctrl`` command line: ``reproduce``, ``simulate``, ``compare``, ``sweep``,
``noise``, ``tune``, ``cache``.

Arguments are parsed before the simulation stack (python-control, SciPy,
matplotlib) is imported, so ``--help``, ``--version`` and usage errors answer
at once.  Exit codes: 0 all good, 1 a handled error (a bad scenario, a run
that failed, an unusable output folder, or results that went beside
``--out`` because a folder appeared there during the run), 2 usage, 3 some runs of a sweep or a
comparison failed, 4 an internal error (a bug: please report it), 130
interrupted (Ctrl-C), 143 terminated (``SIGTERM``, as ``timeout`` and job
schedulers send it), 129 hung up (``SIGHUP``, a closed terminal); each of these
three stops the command within a second and keeps what was done, marked
incomplete (:mod:`visctrl.interrupts`).  No traceback is printed unless
``VISCTRL_DEBUG`` is set.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import signal
import sys
import time
import warnings
from pathlib import Path

from .. import __version__, interrupts
from ..registry.entries import estimators, law_names, laws
from ..scenario.spec import (
    BACKENDS,
    Scenario,
    ScenarioError,
    check_count,
    check_seconds,
    load_scenario,
)

__all__ = ["main"]

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_PARTIAL, EXIT_BUG = 0, 1, 2, 3, 4
#: A command stopped by a signal exits with 128 plus its number, as a shell reports it.
EXIT_INTERRUPTED, EXIT_TERMINATED = 128 + signal.SIGINT, 128 + signal.SIGTERM
EXIT_HUNG_UP = 128 + getattr(signal, "SIGHUP", 1)

_CASES = ("kinematic", "dynamic")
_EPILOG = (
    "exit codes: 0 all good, 1 error, 2 usage, 3 some runs failed (sweep, compare), "
    "4 internal error, 130 interrupted, 143 terminated, 129 hung up"
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="visctrl",
        description=(
            "Uncalibrated fixed-camera visual servoing of planar arms: an exact algebraic "
            "identifier of the camera's xi = alpha exp(j theta) driving an image-space PI law."
        ),
        epilog=_EPILOG,
    )
    p.add_argument("--version", action="version", version=f"visctrl {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser(
        "reproduce",
        help="run the paper's kinematic and dynamic cases (§5) and write their figures",
        description=(
            "Run the paper's §5 study: the kinematic and the dynamic (joint PD) case. "
            "Each case gets a folder with signals.csv, metrics.json, scenario.json and the "
            "figures matching the paper's Figs. 2, 3, 5, 7 and 9; summary.md tabulates both."
        ),
        epilog=_EPILOG,
    )
    _out_options(rep, default=Path("results"))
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
        epilog=_EPILOG,
    )
    sim.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    _out_options(sim)
    _backend_option(sim)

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
    sw.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    _out_options(sw)
    what = sw.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--theta",
        metavar="START:STOP:STEP",
        help="camera angles in degrees, STOP included (e.g. --theta -175:180:5)",
    )
    what.add_argument("--random", type=int, metavar="N", help="N random cameras and starts")
    sw.add_argument("--seed", type=int, default=None, help="with --random: seed (default: 0)")
    sw.add_argument(
        "--scale-range",
        default=None,
        metavar="LO:HI",
        help="range of the scale alpha0 in px/m for --random (default: 50000:100000)",
    )
    sw.add_argument(
        "--depth-range",
        default=None,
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

    cmp_ = sub.add_parser(
        "compare",
        help="run every controller and estimator on a scenario, side by side",
        description=_compare_description(),
        epilog=_EPILOG,
    )
    cmp_.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    _out_options(cmp_)
    _backend_option(cmp_)

    noise = sub.add_parser(
        "noise",
        help="every estimator under pixel noise against the Cramér–Rao bound (a sampled camera)",
        description=(
            "Run the sampled scenario's loop once without noise, then every estimator open loop "
            "on its frames plus Gaussian pixel noise, over many noise seeds; write noise.csv "
            "(estimator, horizon_s, rms_rel_err, crlb_rel_err, ratio) and noise.png (RMS "
            "relative error of xi_hat against time, with the Cramér–Rao bound). "
            "See docs/estimators.md, 'Noise study'."
        ),
        epilog=_EPILOG,
    )
    noise.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
    _out_options(noise)
    noise.add_argument(
        "--sigma", type=float, default=None, help="pixel noise per axis, px (default: 0.5)"
    )
    noise.add_argument("--runs", type=int, default=None, help="noise seeds (default: 200)")
    noise.add_argument("--seed", type=int, default=None, help="seed of the noise (default: 0)")
    noise.add_argument(
        "--horizons",
        default=None,
        metavar="S[,S...]",
        help="times after identifier.t0 for the table, s (default: 0.01,0.1,1)",
    )
    noise.add_argument(
        "--estimators",
        default=None,
        metavar="FORM[,FORM...]",
        help="estimators to study (default: all registered)",
    )
    noise.add_argument(
        "--frame-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="the camera's frame rate (default: the scenario's camera.frame_rate, required "
        "if the scenario has none)",
    )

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
    tn.add_argument("scenario", type=Path, help="scenario TOML file (schema: docs/scenario.md)")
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

    cache = sub.add_parser(
        "cache",
        help="show or clear the cache of compiled loops",
        description=(
            "Compiled loops are kept in a private per-user folder ($VISCTRL_CACHE_DIR, else "
            "$XDG_CACHE_HOME/visctrl/jit, else ~/.cache/visctrl/jit), so that a new process "
            "reuses them."
        ),
    )
    cache.add_argument("action", choices=("path", "clear"), help="print the folder, or empty it")
    return p


def _folder(text: str) -> Path:
    # Path("") is the current folder: an empty --out is a mistake, not that.
    if not text:
        raise argparse.ArgumentTypeError("empty; give a folder")
    return Path(text)


def _out_options(parser, default: Path | None = None) -> None:
    if default is None:
        parser.add_argument("--out", type=_folder, required=True, help="output folder (a new one)")
    else:
        parser.add_argument(
            "--out", type=_folder, default=default, help=f"output folder (default: {default})"
        )
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an output folder that holds results"
    )
    parser.add_argument("--no-figures", action="store_true", help="skip the PNG figures")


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
        help="python-control's input_output_response on the interconnect or on the fused "
        "loop, or the compiled CasADi loop (default: the scenario's, 'control')",
    )


_RANGE = re.compile(r"^-[\d.]")


def _join_ranges(argv: list[str]) -> list[str]:
    # ``--theta -90:90:10`` (a space, as most type it): argparse would read the
    # range, which starts with '-', as an option.
    out, i = [], 0
    while i < len(argv):
        if argv[i] == "--theta" and i + 1 < len(argv) and _RANGE.match(argv[i + 1]):
            out.append(f"--theta={argv[i + 1]}")
            i += 2
        else:
            out.append(argv[i])
            i += 1
    return out


# ------------------------------------------------------------------------- commands
def _result_folder(args, *, compiles: bool = True):
    """The command's result folder, kept on ``args`` for :func:`_dispatch`'s exit status.

    A command that ``compiles`` (its loop through the C compiler) has the
    compile cache checked first, so that an unsafe one makes no folder.
    """
    from ..backends.jit import cache_dir, compiler
    from ..io.folders import ResultFolder

    if compiles and compiler() is not None:
        cache_dir()
    args.folder = ResultFolder(args.out, overwrite=args.overwrite)
    return args.folder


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
            rows[case] = m = _run_one(scenario, work.sub(case), not args.no_figures)
            # Written after each case, so a later failure keeps what was done.
            text = "# Paper §5 reproduced\n\n"
            if len(rows) < len(scenarios):
                text += f"**Incomplete: {len(rows)} of {len(scenarios)} cases finished**\n\n"
            text += summary_table(rows)
            work.write_text("summary.md", text)
            print(f"{case}: {_describe(m)}, {_timing(m, start)} -> {args.out / case}")
    return EXIT_OK


def _simulate(args, start: float) -> int:
    scenario = load_scenario(args.scenario)
    if args.backend is not None:
        scenario = scenario.replace(simulation={"backend": args.backend})
    folder = _result_folder(args, compiles=scenario.simulation.backend == "compiled")
    with folder as work:
        m = _run_one(scenario, work, not args.no_figures)
    print(f"{_describe(m)}, {_timing(m, start)} -> {folder.written}")
    return EXIT_OK


def _sweep(args, start: float) -> int:
    import math

    from ..studies import sweep
    from ..studies.cluster import close, connect
    from ..studies.sweep import parse_laws, parse_range, random_cases, run_sweep, theta_cases

    _only_with(args, "--random", "--seed", "--scale-range", "--depth-range")
    _only_with(args, "--scheduler", "--connect-timeout", "--worker-timeout")
    args.seed = 0 if args.seed is None else args.seed
    base = load_scenario(args.scenario).replace(simulation={"backend": "compiled"})
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise ScenarioError(f"--tol: must be a finite number > 0, got {args.tol}")
    if args.seed < 0:
        raise ScenarioError(f"--seed: must be >= 0, got {args.seed}")
    if args.chunk < 1:
        raise ScenarioError(f"--chunk: must be >= 1, got {args.chunk}")
    check_count("--chunk", args.chunk, "max_batch", "runs in one call")
    max_runs = sweep.LIMIT if args.max_runs is None else args.max_runs
    given = {
        "--connect-timeout": (args.connect_timeout, sweep.CONNECT_TIMEOUT),
        "--worker-timeout": (args.worker_timeout, sweep.WORKER_TIMEOUT),
    }
    timeouts = {k: default if v is None else v for k, (v, default) in given.items()}
    for option, value in timeouts.items():
        check_seconds(option, value)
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
        used = {"scale_range": sweep.SCALE_RANGE, "depth_range": sweep.DEPTH_RANGE} | ranges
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
        with folder as work:
            summary = run_sweep(
                base,
                cases,
                varied,
                work,
                laws=chosen,
                tol=args.tol,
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
            raise ScenarioError(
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


def _csv_list(text: str, option: str, convert=str) -> list:
    items = [item.strip() for item in text.split(",")]
    if not all(items):
        raise ScenarioError(f"{option}: expected a comma-separated list, got {text!r}")
    try:
        return [convert(item) for item in items]
    except ValueError:
        raise ScenarioError(f"{option}: expected comma-separated numbers, got {text!r}") from None


def _noise(args, start: float) -> int:
    import math

    from ..studies.noise import check_options, noise_study

    scenario = load_scenario(args.scenario)
    if args.frame_rate is not None:
        if not (math.isfinite(args.frame_rate) and args.frame_rate > 0):
            raise ScenarioError(f"--frame-rate: must be a finite number > 0, got {args.frame_rate}")
        rate = args.frame_rate
        scenario = _set_by_option(scenario, "--frame-rate", "camera.frame_rate", rate, "Hz")
    given = {
        "sigma": args.sigma,
        "runs": args.runs,
        "seed": args.seed,
        "horizons": None
        if args.horizons is None
        else _csv_list(args.horizons, "--horizons", float),
        "estimators": None
        if args.estimators is None
        else _csv_list(args.estimators, "--estimators"),
    }
    options = {k: v for k, v in given.items() if v is not None}
    planned = check_options(scenario, **options, flag="--")[1]  # before the folder is touched
    folder = _result_folder(args)
    with folder as work:
        try:
            study = noise_study(scenario, **options, progress=sys.stderr.isatty())
        except KeyboardInterrupt as err:  # keep the runs that were done
            partial = getattr(err, "partial", None)
            if partial is not None and partial.runs:
                # Its numbers, at once; no figure (as every command that is stopped).
                _write_noise(partial, work, False)
            done = partial.runs if partial is not None else 0
            folder.note(runs=done, runs_planned=planned)  # what noise.csv rests on
            raise
        _write_noise(study, work, not args.no_figures)
    for h in study.horizons:
        row = study.best(h)
        print(
            f"{h:g} s: best {row['estimator']}, {row['rms_rel_err']:.3g} "
            f"(bound {row['crlb_rel_err']:.3g}, ratio {row['ratio']:.3f})"
        )
    print(f"{study.runs} runs, wall {time.perf_counter() - start:.1f} s -> {folder.written}")
    return EXIT_OK


def _write_noise(study, out, figures: bool) -> None:
    study.to_csv(out)
    if figures:
        from ..plots.figures import plot_noise

        plot_noise(study, out)


def _tune(args, start: float) -> int:
    from ..errors import TuneError
    from ..studies.sweep import parse_range
    from ..tuning.options import TuneOptions
    from ..tuning.problem import TuneProblem, default_limits, random_cameras, theta_cameras
    from ..tuning.report import tune_failure, tune_summary, tune_warnings, unbounded, write_tune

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

    if unbounded(problem):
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
    for message in tune_warnings(result):
        warnings.warn(message, stacklevel=1)
    print(f"{tune_summary(result)}; wall {time.perf_counter() - start:.1f} s -> {folder.written}")
    failure = tune_failure(result, problem, folder.written / "tune.json")
    if failure is not None:
        raise failure
    return EXIT_OK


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


def _cache(args, start: float) -> int:
    from ..backends.jit import cache_dir, cache_path, clear_cache

    if args.action == "clear":
        print(f"removed {clear_cache()} file(s) from the cache")
        return EXIT_OK
    path = cache_path()
    if path.exists():
        cache_dir(create=False)  # a folder that would be refused is said so
    else:  # asking where it is does not make it; the first compiled run does
        print("visctrl: the cache folder is not made yet", file=sys.stderr)
    print(path)
    return EXIT_OK


_COMMANDS = {
    "reproduce": _reproduce,
    "simulate": _simulate,
    "sweep": _sweep,
    "compare": _compare,
    "noise": _noise,
    "tune": _tune,
    "cache": _cache,
}


@contextlib.contextmanager
def _one_line_warnings():
    # Warnings on the way (a JIT fallback, say) as one line each; the
    # process's own warning settings are restored on the way out.
    with warnings.catch_warnings():

        def show(message, category, filename, lineno, file=None, line=None):
            print(f"visctrl: warning: {message}", file=sys.stderr)

        warnings.showwarning = show
        yield


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visctrl`` command; returns the exit status."""
    start = time.perf_counter()
    try:
        argv = _join_ranges(list(sys.argv[1:] if argv is None else argv))
        try:
            args = _parser().parse_args(argv)
        except SystemExit as exit_:  # --help, --version, usage errors
            return int(exit_.code or 0)
        with _one_line_warnings(), interrupts.stop_signals():
            return _dispatch(args, start)
    except KeyboardInterrupt:  # before or after a command's own handling
        return _interrupted()


def _dispatch(args, start: float) -> int:
    from ..interrupts import is_interrupt, watching
    from ..io.folders import OutputError

    try:
        # An interrupt in the first second lands in these imports (NumPy's
        # may turn it into an ImportError): it is an interrupt all the same.
        import numpy as np

        from ..backends.jit import CacheError
        from ..blocks.block import SimulationError
    except BaseException as err:
        if is_interrupt(err) or interrupts.received() is not None:
            return _interrupted()
        raise

    try:
        # A run that overflows is reported by its SimulationError; NumPy's own
        # floating-point warnings on the way there would only add noise.
        with np.errstate(all="ignore"), watching():
            code = _COMMANDS[args.command](args, start)
        folder = getattr(args, "folder", None)
        if code == EXIT_OK and folder is not None and folder.written != folder.path:
            # A folder appeared at --out during the run: the results went
            # beside it (a warning said where), which is no clean success.
            return EXIT_ERROR
        return code
    except (ScenarioError, SimulationError, OutputError, CacheError, OSError) as err:
        print(f"visctrl: error: {_printable(str(err))}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        return _interrupted()
    except Exception as err:
        if is_interrupt(err):
            # An interrupt inside a call into CasADi's bindings comes out wrapped.
            return _interrupted()
        if os.environ.get("VISCTRL_DEBUG"):
            raise
        print(
            f"visctrl: internal error ({type(err).__name__}: {err}); "
            f"set VISCTRL_DEBUG=1 for the traceback, and please report it",
            file=sys.stderr,
        )
        return EXIT_BUG


def _set_by_option(scenario: Scenario, option: str, key: str, value, unit: str = "") -> Scenario:
    """``scenario`` with ``key`` set to ``value``; what it says of the key is said of ``option``."""
    section, name = key.split(".")
    try:
        return scenario.replace(**{section: {name: value}})
    except ScenarioError as err:
        text = str(err).removeprefix(f"{key}: ")
        if "got " not in text:  # say what was given
            text = f"{value:g}{' ' + unit if unit else ''}: {text}"
        raise ScenarioError(f"{option}: {text}") from None


def _only_with(args, needed: str, *options: str) -> None:
    """Refuse ``options`` given without ``needed``, which alone gives them a meaning."""
    if getattr(args, needed[2:].replace("-", "_")) is not None:
        return
    for option in options:
        if getattr(args, option[2:].replace("-", "_")) is not None:
            raise ScenarioError(f"{option}: applies only with {needed}")


def _printable(text: str, limit: int = 400) -> str:
    """``text`` for a terminal: control characters escaped (keys can hold any), cut short."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


#: The exit status of a command stopped by each signal.
_EXIT_BY_SIGNAL = {signal.SIGINT: EXIT_INTERRUPTED, signal.SIGTERM: EXIT_TERMINATED}
if hasattr(signal, "SIGHUP"):
    _EXIT_BY_SIGNAL[signal.SIGHUP] = EXIT_HUNG_UP


def _interrupted() -> int:
    with contextlib.suppress(OSError):  # a hung-up terminal takes no more lines
        print(f"visctrl: {interrupts.interrupt_reason()}", file=sys.stderr)
    return _EXIT_BY_SIGNAL.get(interrupts.received(), EXIT_INTERRUPTED)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
