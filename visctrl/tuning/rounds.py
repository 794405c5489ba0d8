"""IPOPT's rounds of a tuning: the solve, its progress, and the best point of each round.

IPOPT (``nlpsol``) solves the NLP on the tuning grid; the result is checked at
full resolution on the compiled back end, and the limits are tightened and
the problem solved again where that check misses them.  Each function takes
the :class:`~visctrl.tuning.GainTuner` whose rollout, NLP and checks it runs.
"""

from __future__ import annotations

import math
import threading
import time as _time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..backends.blas import one_blas_thread
from ..errors import TuneError
from ..interrupts import deferred, interrupt_handlers, is_interrupt, pending, watching
from .baselines import run_baselines
from .check import public_summary
from .nlp import ROW_CHECK, ROW_SIGNED, ROW_SQUARED
from .options import STAGES, TuneResult, gains_at_bound

if TYPE_CHECKING:  # the tuner hands itself in
    from .tuner import GainTuner

__all__ = [
    "solve",
    "baselines_kept",
    "raise_partial",
    "ipopt_round",
    "rank_candidate",
    "best_iterate",
    "evaluations_to",
]


def solve(
    tuner: GainTuner,
    progress: Callable[[dict], None] | None = None,
    start_gains: np.ndarray | None = None,
) -> TuneResult:
    """Tune: IPOPT on the tuning grid, a full-resolution check, tightened limits if needed.

    A round IPOPT does not finish (an iteration limit, a failed
    restoration, an interrupt) gives its best iterate: the one that meets
    the limits on the tuning grid with the lowest objective, or failing
    that the one closest to them.  The result is the best point of all
    rounds: one that meets the limits at full resolution before one that
    does not, then the lower objective (or the smaller excess).

    Parameters
    ----------
    tuner : GainTuner
        The tuning to solve.
    progress : callable, optional
        Called with each history row (:class:`TuneResult`'s ``history``).
    start_gains : ndarray, optional
        The gains IPOPT starts from (default the problem's start, which the
        result's ``start`` and ``before`` stay): an exchange round's, say.

    Raises
    ------
    KeyboardInterrupt
        On an interrupt, after the best point found so far has been
        checked: its ``partial`` attribute is that :class:`TuneResult`
        (status ``Interrupted``, no baselines).
    TypeError
        If ``progress`` is not callable.  What ``progress`` raises stops
        the tuning and is passed on.
    """
    if progress is not None and not callable(progress):
        raise TypeError(f"progress: expected a callable or None, got {progress!r}")
    start = _time.perf_counter()
    opts = tuner.options
    scale = {k: 1.0 for k in tuner.limits}
    x_start = None if start_gains is None else np.asarray(start_gains, dtype=float)
    history, rounds = [], []
    total_iter, status, success = 0, "", False
    ipopt_stats = {"rollouts": 0, "derivatives": 0, "wall_s": 0.0}
    before = tuner.full_resolution(tuner.g0)
    best = None  # (rank, gains, full-resolution check, IPOPT's status and success)
    stage = None  # what an interrupt stopped (TuneResult.interrupted_in), None while none came
    for round_ in range(opts.recheck_rounds + 1):
        x0_round = None if x_start is None else np.array(x_start)
        try:
            with watching():
                _, _, (sol, stats, wall), cb = tuner._round(
                    scale, x0_round, history, progress, round_, ipopt_stats["wall_s"]
                )
        except (KeyboardInterrupt, SystemError) as err:
            if not is_interrupt(err):
                raise
            stage = "ipopt"
            rows = [h for h in history if h["round"] == round_]
            if best is None and rows:
                # Stopped as the first round was ending (after an iterate, before
                # IPOPT returned): its likely best iterate is checked and kept,
                # as a stop during the round's own check keeps its point.
                with deferred():
                    x = np.asarray(rows[-1]["gains"], dtype=float)
                    x = tuner.best_iterate([h["gains"] for h in _likely_best(rows)], x)
                    after = tuner.full_resolution(x)
                    best = (tuner._rank(x, after), x, after, "Interrupted", False)
            if best is None:
                raise
            break  # before a later round's first iterate, or as the first one ended
        # An error in the iteration callback (an interrupt raised from the
        # caller's progress, say) is IPOPT's user-requested stop, which
        # nothing else here requests.
        if cb.interrupted or stats.get("return_status") == "User_Requested_Stop":
            stage = "ipopt"
        ipopt_stats["wall_s"] += wall
        status = "Interrupted" if stage else stats.get("return_status", "unknown")
        success = bool(stats.get("success", False)) and not stage
        total_iter += int(stats.get("iter_count", 0))
        used = _ipopt_evaluations(stats, len(tuner.cameras))
        ipopt_stats["rollouts"] += used["rollouts"]
        ipopt_stats["derivatives"] += used["derivatives"]
        x = np.exp(np.array(sol["x"]).ravel()[: len(tuner.names)])
        try:
            with watching():
                if not success:
                    rows = [h for h in history if h["round"] == round_]
                    if stage:
                        rows = _likely_best(rows)
                    x = tuner.best_iterate([h["gains"] for h in rows], x)
                after = tuner.full_resolution(x)
        except (KeyboardInterrupt, SystemError) as err:
            if not is_interrupt(err):
                raise
            stage = stage or "full-resolution check"
            if best is not None:
                break  # keep the best of the rounds before
            # The first round's point, checked all the same: what the
            # tuning found is kept (an interrupt waits for this check).
            with deferred():
                after = tuner.full_resolution(x)
        x_start = x
        # The round's record and the best point so far agree, whenever an interrupt comes.
        with deferred() as came:
            excess = {
                k: float(np.max(after["peaks"][k] / tuner.limits[k][:, None])) for k in tuner.limits
            }
            rank = tuner._rank(x, after)
            if best is None or rank < best[0]:
                best = (rank, x, after, status, success)
        if came and not stage:
            stage = "full-resolution check"
        rounds.append(
            {
                "round": round_,
                "limits_solved": {k: (tuner.limits[k] * scale[k]).tolist() for k in tuner.limits},
                "start": None if x0_round is None else x0_round.tolist(),
                "status": status,
                "iterations": int(stats.get("iter_count", 0)),
                "loop_evaluations": used["rollouts"] + used["derivatives"],
                "wall_s": wall,
                # Where IPOPT's time went: its own work and each function's.
                "timing": {
                    k[len("t_wall_") :]: float(v)
                    for k, v in stats.items()
                    if k.startswith("t_wall_") and v
                },
                "gains": x.tolist(),
                # How IPOPT saw the limits: each pass of a windowed round.
                "constraints": stats.get("constraints", {"form": tuner.program.constraints}),
                "full_resolution_peak_over_limit": excess,
            }
        )
        missed = {k: v for k, v in excess.items() if v > 1 + opts.recheck_tol}
        if stage or not missed or not success or round_ == opts.recheck_rounds:
            break
        for k, v in missed.items():
            # Aim a little inside: the grid's peak and the full run's differ.
            scale[k] = scale[k] / v * (1 - opts.recheck_tol / 2)
    rank, best_x, after, status, success = best
    with deferred() as came:  # one run: the best point's figures on the tuning grid
        J, Z = tuner.values(best_x)
        scenario = tuner.tuned_scenario(best_x, feasible=rank[0] == 0)
    if came and not stage:
        stage = "full-resolution check"
    wall = tuner.build_s + _time.perf_counter() - start
    ipopt = {
        "objective": tuner.objective_value(J),
        "max_violation": tuner.violation(Z),
        "loop_evaluations": ipopt_stats["rollouts"] + ipopt_stats["derivatives"],
        "rollouts": ipopt_stats["rollouts"],
        "derivative_rollouts": ipopt_stats["derivatives"],
        "wall_s": ipopt_stats["wall_s"],
        "iterations": total_iter,
        "status": status,
    }
    baselines = {"ipopt": ipopt}
    result = TuneResult(
        gains=dict(zip(tuner.names, map(float, best_x), strict=True)),
        start=dict(zip(tuner.names, map(float, tuner.g0), strict=True)),
        scenario=scenario,
        status="Interrupted" if stage else status,
        success=success and not stage,
        iterations=total_iter,
        wall_s=wall,
        before=public_summary(before),
        after=public_summary(after),
        baselines=baselines,
        history=history,
        rounds=rounds,
        feasible=rank[0] == 0,
        limits={k: v.tolist() for k, v in tuner.problem.limit_vectors().items()},
        signals={"before": before["signals"], "after": after["signals"]},
        at_bound=gains_at_bound(tuner.names, best_x, tuner.lower, tuner.upper),
        settle=tuner.problem.settle,
    )
    if not stage and opts.baseline_names() and baselines_kept(tuner, baselines):
        stage = "baselines"
    if stage:
        raise_partial(result, stage)
    return result


def baselines_kept(tuner: GainTuner, baselines: dict) -> bool:
    """Run the baselines the options select into ``baselines``; whether an interrupt cut them.

    The tuned point stands; the baselines that finished are kept.

    Parameters
    ----------
    tuner : GainTuner
        The tuning.
    baselines : dict
        A result's ``baselines``, IPOPT's among them.
    """
    try:
        with watching():
            run_baselines(tuner, baselines)
    except (KeyboardInterrupt, SystemError) as err:
        if not is_interrupt(err):
            raise
        return True
    return False


def raise_partial(result: TuneResult, stage: str):
    """Raise the ``KeyboardInterrupt`` of an interrupted tuning, ``result`` its ``partial``.

    Parameters
    ----------
    result : TuneResult
        The best point found so far, marked ``interrupted``.
    stage : str
        What the interrupt stopped (``visctrl.tuning.options.STAGES``).
    """
    if stage not in STAGES:
        raise ValueError(f"stage: expected one of {', '.join(STAGES)}, got {stage!r}")
    result.interrupted = True
    result.interrupted_in = stage
    err = KeyboardInterrupt("tuning interrupted")
    err.partial = result
    raise err


def rank_candidate(tuner: GainTuner, gains: np.ndarray, after: dict) -> tuple[int, float]:
    """Sort key of a candidate: meets the limits (0) or not (1), then objective or excess.

    Parameters
    ----------
    tuner : GainTuner
        The tuning.
    gains : ndarray
        The candidate's gains.
    after : dict
        Their full-resolution check (:meth:`GainTuner.full_resolution`).
    """
    _, Z = tuner.values(gains)
    full = max(
        (float(np.max(after["peaks"][k] / tuner.limits[k][:, None])) for k in tuner.limits),
        default=0.0,
    )
    grid = tuner.violation(Z)
    if not np.isfinite(after["objective"]):
        return (2, math.inf)
    if grid <= 1e-3 and full <= 1 + tuner.options.recheck_tol:
        return (0, float(after["objective"]))
    return (1, max(grid, full - 1))


def best_iterate(tuner: GainTuner, iterates: Sequence, fallback: np.ndarray) -> np.ndarray:
    """The iterate that meets the limits on the tuning grid with the lowest objective.

    Failing that, the one with the smallest excess; ``fallback`` (IPOPT's
    returned point) when no iterate runs.

    Parameters
    ----------
    tuner : GainTuner
        The tuning.
    iterates : sequence
        The gains of each iterate.
    fallback : ndarray
        IPOPT's returned point.
    """
    best, best_key = np.asarray(fallback, dtype=float), (2, math.inf)
    for gains in [*iterates, fallback]:
        gains = np.asarray(gains, dtype=float)
        J, Z = tuner.values(gains)
        value = tuner.objective_value(J)
        if not (np.isfinite(value) and np.all(np.isfinite(Z))):
            continue
        viol = tuner.violation(Z)
        key = (0, value) if viol <= 1e-3 else (1, viol)
        if key < best_key:
            best, best_key = gains, key
    return best


def ipopt_round(
    tuner: GainTuner, scale, x_start, history, progress, round_, before_s, stop_after=None
):
    """One IPOPT solve of the NLP with the limits ``scale``d, from ``x_start`` (gains).

    Returns the solver, its bounds, ``(solution, stats, wall time)`` and
    the iteration callback (``interrupted`` if an interrupt stopped IPOPT).

    Parameters
    ----------
    tuner : GainTuner
        The tuning.
    scale : dict
        A factor on each limit.
    x_start : ndarray or None
        The gains to start from (default the problem's start).
    history : list
        Where each iteration's row is appended.
    progress : callable or None
        Called with each row.
    round_ : int
        The round, as the rows name it.
    before_s : float
        IPOPT's wall time in the rounds before (the rows' ``wall_s`` go on from it).
    stop_after : int, optional
        Stop IPOPT at this history row (a replay, :func:`evaluations_to`).

    Raises
    ------
    TuneError
        If IPOPT fails with an error of its own (not a status).
    """
    program = tuner.program
    windowed = program.windows is not None
    corr = None
    if windowed:
        # The windows' corrections start where the round does: none from the
        # problem's start (the bounds conservative), read at a round's given start.
        corr = np.ones(program.n_corrections)
        program.sharp = program.add = None  # each round starts at rho itself (TuneNLP.setup)
        if x_start is not None:
            corr = program.corrections(tuner.values(x_start)[1], scale)
    nlp, bounds, fscale = _nlp(tuner, scale, corr)
    if x_start is not None:
        bounds["x0"][: len(tuner.names)] = np.log(x_start)
        bounds["x0"][-1] = tuner.objective_value(tuner.values(x_start)[0]) / fscale
    cb = _Progress(
        program, len(tuner.names), bounds, history, progress, round_, stop_after=stop_after
    )
    solver = _ipopt(tuner, nlp, cb)
    # Each iteration's time is counted from where the round's wall time is.
    t0 = _time.perf_counter()
    cb.clock = (before_s, t0)

    # Where an interrupt lands inside IPOPT decides how CasADi reports it
    # (a user-requested stop, an exception, or the interrupt itself), so
    # the handler itself notes it.
    def noted(signum, frame, previous):
        cb.interrupted = True
        previous(signum, frame)  # raises KeyboardInterrupt

    passes, stats, sol, good = [], {}, {}, None
    first, retries, k = dict(bounds), 0, 0
    try:
        with watching(), interrupt_handlers(noted), one_blas_thread():
            while k < (_PASSES if windowed else 1):
                if k:  # from the last pass's point, with its corrections
                    nlp, pass_bounds, _ = _nlp(tuner, scale, corr)
                    # Warm: the point and multipliers of the last pass, the barrier
                    # small, so that IPOPT stays at the active windows it found.
                    bounds = {**pass_bounds, "x0": np.array(sol["x"]).ravel(),
                              "lam_x0": sol["lam_x"], "lam_g0": sol["lam_g"]}  # fmt: skip
                    if tuner.oracle is None or k == 1:  # the NLP's constants, or warm options
                        solver = _ipopt(tuner, nlp, cb, warm=True)
                    # Its first point is the last pass's: one history row an iterate.
                    cb.skip = True
                sol = _solve_waiting(solver, bounds, cb)
                last = solver.stats()
                stats = _merged(stats, last)
                if cb.interrupted or last.get("return_status") == "User_Requested_Stop":
                    break
                record = {"iterations": int(last.get("iter_count", 0))}
                record["status"] = last.get("return_status", "unknown")
                if not last.get("success"):
                    if good is not None:
                        # A correction's solve that fails keeps the last one that converged.
                        passes.append(record)
                        sol = good[0]
                        stats.update({k: good[1][k] for k in _STATUS if k in good[1]})
                    elif windowed and retries < _RETRIES and _sharper_may_help(last):
                        # IPOPT's path through smooth bounds can end in a failed
                        # restoration where a sharper one does not: the first
                        # solve again from the round's start, the windows twice as sharp.
                        retries += 1
                        passes.append({**record, "sharper_after": True})
                        program.sharp = program.sharp * 2.0
                        nlp, bounds, _ = _nlp(tuner, scale, corr)
                        bounds["x0"] = first["x0"]
                        if tuner.oracle is None:
                            solver = _ipopt(tuner, nlp, cb)
                        continue
                    break
                if not windowed:
                    break
                good = (sol, last)
                corr, found = _corrected(tuner, scale, sol, corr)
                passes.append({**record, **found})
                if found["grid_excess"] <= _EXCESS_TOL and found["moved"] <= _MOVE_TOL:
                    break
                k += 1
    except KeyboardInterrupt:
        # Raised while the main thread waits for the solve (or by CasADi's
        # own check between iterations): IPOPT's point is the last one the
        # callback saw.
        cb.interrupted = True
        seen = [h["gains"] for h in history if h["round"] == round_]
        last = seen[-1] if seen else (tuner.g0 if x_start is None else x_start)
        # IPOPT's own count is lost with the call: the callback saw iteration 0 on.
        sol, stats = {"x": np.append(np.log(last), 0.0)}, {"iter_count": max(len(seen) - 1, 0)}
    except RuntimeError as err:
        if is_interrupt(err):
            raise
        what = str(err).strip().splitlines()[-1] if str(err).strip() else type(err).__name__
        raise TuneError(f"tune: IPOPT failed in round {round_}: {what}") from err
    if cb.error is not None:
        raise cb.error
    stats["constraints"] = {"form": program.constraints}
    if windowed:
        stats["constraints"].update(
            windows=tuner.options.windows,
            rows=len(program.windows),
            ks_rho=program.rho,
            passes=passes,
        )
    return solver, bounds, (sol, stats, _time.perf_counter() - t0), cb


#: Seconds between the main thread's looks at a solve it waits for.
_WAIT_S = 0.2


def _solve_waiting(solver, bounds: dict, cb: _Progress):
    """``solver(**bounds)`` on a worker thread, the main thread waiting where an interrupt lands.

    IPOPT's callback, which stops it on an interrupt, runs once an iteration;
    a linear solve can take minutes between two (MUMPS refactorizing a badly
    conditioned system with more and more memory), and a signal handler runs
    only when the main thread is back in Python.  So the main thread waits:
    an interrupt leaves at once, with the iterates the callback saw, and the
    solve left behind stops at its next iteration, keeping nothing.
    """
    out: dict = {}

    def run(callback: _Progress):
        # The thread holds the callback (``callback``) for as long as IPOPT
        # may call it: a caller that left on an interrupt drops its own
        # reference, and IPOPT calling into a collected Python object crashes.
        try:
            out["sol"] = solver(**bounds)
        except BaseException as err:  # handed to the caller's thread
            out["error"] = err

    # Not a daemon: a program that ends meanwhile waits for the solve to stop
    # at its next iteration, rather than killing the thread inside IPOPT's
    # C++ (which aborts the process).
    worker = threading.Thread(target=run, args=(cb,), name="visctrl-ipopt")
    try:  # an interrupt from the moment the solve starts leaves it abandoned
        worker.start()
        while worker.is_alive():
            worker.join(_WAIT_S)
    except BaseException:
        cb.abandoned = True
        raise
    if "error" in out:
        raise out["error"]
    return out["sol"]


#: IPOPT solves of a round at most with windowed constraints: the first and its corrections.
_PASSES = 4
#: First solves again, each with windows twice as sharp, where one fails.
_RETRIES = 2


def _sharper_may_help(stats: dict) -> bool:
    # Only a failed restoration is a path to try again: a cap on the iterations
    # is the caller's, and a rollout that ran away does so with any sharpness.
    return stats.get("return_status") == "Restoration_Failed"


#: IPOPT's stats that say how a solve ended.
_STATUS = ("return_status", "success", "unified_return_status")
#: A pass ends the round when the tuning grid's largest excess over a limit
#: is within the first (IPOPT's own feasibility, as the exact constraints
#: end) and the corrections moved by no more than the second.
_EXCESS_TOL, _MOVE_TOL = 1e-6, 1e-3


def _nlp(tuner: GainTuner, scale: dict, corr):
    """The round's NLP with the windows' corrections ``corr``, its bounds and objective scale.

    The compiled oracle takes them in its parameters; the NLP CasADi builds, as constants.
    """
    if tuner.oracle is not None:
        consts, bounds, fscale = tuner.program.setup(scale)
        if corr is not None:
            consts["rs"] = 1.0 / corr
        nlp = tuner.oracle
        bounds["p"] = tuner.program.parameters(consts)
    else:
        nlp, bounds, fscale = tuner.program.nlp(scale, corr)
    return nlp, bounds, fscale


#: IPOPT's options of a correction pass, warm from the pass before: its point
#: and multipliers kept where they are, the barrier started small.
_WARM = {
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-9,
    "ipopt.warm_start_slack_bound_push": 1e-9,
    "ipopt.warm_start_mult_bound_push": 1e-9,
    "ipopt.mu_init": 1e-6,
}


def _ipopt(tuner: GainTuner, nlp, cb, *, warm: bool = False) -> ca.Function:
    """IPOPT on ``nlp``, with the options' limits and ``cb`` its iteration callback."""
    opts = tuner.options
    return ca.nlpsol(
        "tune",
        "ipopt",
        nlp,
        {
            **(_WARM if warm else {}),
            "ipopt.hessian_approximation": "limited-memory",
            "ipopt.max_iter": opts.max_iter,
            "ipopt.tol": opts.tol,
            "ipopt.print_level": 0,
            "print_time": False,
            # A trial point past the runaway guard evaluates to NaN on
            # purpose, for IPOPT to step back from; CasADi would print a
            # warning for each among the progress lines.  A real failure
            # is IPOPT's status.
            "show_eval_warnings": False,
            # The multipliers of the parameters are read nowhere, and
            # would cost a gradient pass over every camera after a solve.
            "calc_lam_p": False,
            "ipopt.sb": "yes",
            # Approximate minimum degree: the constraint Jacobian has a
            # dense column per gain, which MUMPS's default ordering
            # turns into seconds of fill-in an iteration.
            "ipopt.mumps_pivot_order": 0,
            # A pivot tolerance of 1e-4 (IPOPT's default 1e-6): past a
            # trial step far outside the limits the KKT matrix is nearly
            # singular, and with the default MUMPS refactored it with growing
            # workspace for minutes an iteration (the exact constraints on
            # bench_tune's six cameras, from iteration 79); with 1e-4 the
            # solve ends in 90 iterations, 8 s.
            "ipopt.mumps_pivtol": 1e-4,
            # The start is often far outside the limits (the paper's
            # torque peaks at 85 times 200 N m): the adaptive barrier
            # leaves it in far fewer iterations than the monotone one.
            "ipopt.mu_strategy": "adaptive",
            "iteration_callback": cb,
        },
    )


def _corrected(tuner: GainTuner, scale: dict, sol: dict, corr: np.ndarray):
    """The windows' corrections at a pass's solution, and what the pass found there.

    On the tuning grid: the largest excess over a limit or a check at any
    sample (``grid_excess``), and how far the corrections moved (``moved``).
    """
    x = np.exp(np.array(sol["x"]).ravel()[: len(tuner.names)])
    _, Z = tuner.values(x)
    new = tuner.program.corrections(Z, scale)
    record = {
        "grid_excess": tuner.program.violation(Z, scale),
        "moved": float(np.max(np.abs(new - corr), initial=0.0)),
        "correction_max": float(np.max(new, initial=1.0)),
    }
    return new, record


def _merged(total: dict, stats: dict) -> dict:
    """IPOPT's stats of a round's passes: counts and times summed, the status the last's."""
    out = dict(stats)
    for key, v in total.items():
        if key == "iter_count" or key.startswith(("n_call_", "t_wall_", "t_proc_")):
            out[key] = v + stats.get(key, 0)
    return out


def evaluations_to(tuner: GainTuner, result: TuneResult, round_: int, iteration: int) -> int:
    """Loop evaluations IPOPT spent to reach history row ``iteration`` of ``round_``.

    CasADi counts a solver's function calls only when it returns, so the
    round is solved again, as it was, and stopped from its callback at
    that row (IPOPT is deterministic); the rounds before it count in full.

    Parameters
    ----------
    tuner : GainTuner
        The tuning ``result`` came from.
    result : TuneResult
        The solved tuning.
    round_ : int
        Its round.
    iteration : int
        The history row of that round.
    """
    rounds = result.rounds
    if not 0 <= round_ < len(rounds):
        raise ValueError(f"round_: expected 0..{len(rounds) - 1}, got {round_}")
    done = sum(r["loop_evaluations"] for r in rounds[:round_])
    r = rounds[round_]
    rows = sum(1 for h in result.history if h["round"] == round_)
    if isinstance(iteration, bool) or not isinstance(iteration, (int, np.integer)):
        raise TypeError(f"iteration: expected an int, got {iteration!r}")
    if not 0 <= iteration < rows:
        raise ValueError(f"iteration: expected 0..{rows - 1} (round {round_}), got {iteration}")
    if iteration >= rows - 1:
        return done + r["loop_evaluations"]
    scale = {
        k: float(np.max(np.asarray(v) / tuner.limits[k])) for k, v in r["limits_solved"].items()
    }
    start = None if r["start"] is None else np.asarray(r["start"])
    _, _, (_, stats, _), _ = tuner._round(scale, start, [], None, round_, 0.0, stop_after=iteration)
    used = _ipopt_evaluations(stats, len(tuner.cameras))
    return done + used["rollouts"] + used["derivatives"]


def _ipopt_evaluations(stats: dict, cameras: int) -> dict:
    """Rollouts (one camera each) without and with derivatives in an IPOPT solve's stats.

    The objective is the epigraph variable, so ``nlp_f`` and ``nlp_grad_f``
    read it alone and run no rollout; ``nlp_g`` and ``nlp_jac_g`` (and
    ``nlp_grad``, called only for the parameters' multipliers, which the
    solves do not ask for) each run one at every camera.
    """
    plain = int(stats.get("n_call_nlp_g", 0))
    deriv = sum(int(stats.get(f"n_call_{k}", 0)) for k in ("nlp_jac_g", "nlp_grad"))
    return {"rollouts": plain * cameras, "derivatives": deriv * cameras}


def _excess(g, lbg, ubg, n_objective: int, kinds: np.ndarray) -> float:
    """The largest limit excess of IPOPT's constraint values, as ``TuneNLP.violation`` has it.

    Past the objective's epigraph rows (not limits), each row as ``kinds``
    reads it: a squared limit by its root, a signed one against both its
    bounds, a block's check against its lower bound.
    """
    g, lbg, ubg = g[n_objective:], lbg[n_objective:], ubg[n_objective:]
    sq, signed, check = (kinds == k for k in (ROW_SQUARED, ROW_SIGNED, ROW_CHECK))
    over = [
        np.sqrt(np.maximum(g[sq], 0.0)) - 1.0,
        g[signed] - ubg[signed],
        lbg[signed] - g[signed],
        lbg[check] - g[check],
    ]
    return float(max([0.0, *(float(np.max(v)) for v in over if v.size)]))


class _Progress(ca.Callback):
    """IPOPT's per-iteration callback: history and the caller's progress."""

    def __init__(self, program, ng, bounds, history, report, round_, clock=None, stop_after=None):
        ca.Callback.__init__(self)
        self.program, self.ng_gains = program, ng
        self.history, self.report, self.round = history, report, round_
        self.stop_after = stop_after
        self.lbg, self.ubg = bounds["lbg"], bounds["ubg"]
        self.nx, self.ng = bounds["x0"].size, bounds["lbg"].size
        self.np_ = bounds["p"].size if "p" in bounds else 0
        self.iteration = 0
        self.skip = False  # the next call is a correction pass's start (no row)
        self.interrupted = False
        self.abandoned = False  # the caller left on an interrupt: stop, keep nothing
        self.error: Exception | None = None  # raised by ``report``
        # (seconds of IPOPT before this round, perf_counter at this round's start)
        self.clock = clock
        self.construct("tune_progress", {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        name = ca.nlpsol_out(i)
        if name in ("f",):
            return ca.Sparsity.dense(1)
        if name in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if name in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if name == "lam_p":
            return ca.Sparsity.dense(self.np_)
        return ca.Sparsity(0, 0)

    def eval(self, arg):
        if self.abandoned:
            return [1]
        if self.skip:
            self.skip = False
            return [0]
        names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
        g = np.array(arg[names.index("g")]).ravel() if self.ng else np.zeros(0)
        viol = _excess(g, self.lbg, self.ubg, *self.program.g_layout)
        x = np.array(arg[names.index("x")]).ravel()
        row = {
            "round": self.round,
            "iteration": self.iteration,
            "objective": float(arg[names.index("f")]),
            "max_violation": viol,
            "gains": np.exp(x[: self.ng_gains]).tolist(),
        }
        if self.clock is not None:
            before, t0 = self.clock
            row["wall_s"] = before + _time.perf_counter() - t0
        self.history.append(row)
        if pending() is not None:
            # An interrupt lost on its way through CasADi: stop at this iterate.
            self.interrupted = True
            return [1]
        if self.report is not None:
            try:
                self.report(row)
            except Exception as err:  # the caller's bug, not IPOPT's: stop and pass it on
                self.error = err
                return [1]
        self.iteration += 1
        # Nonzero stops IPOPT, as a user's request (evaluations_to).
        return [int(self.stop_after is not None and row["iteration"] >= self.stop_after)]


#: Iterates a stopped round checks for its best point: the solver's own best few.
_STOPPED_CANDIDATES = 5


def _likely_best(rows: list[dict]) -> list[dict]:
    """A stopped round's candidates: the few best by IPOPT's own figures, and the last.

    Each iterate's objective is checked again before it is kept
    (:func:`best_iterate`); a stopped tuning checks these few rather
    than every iterate, so that it stops at once.
    """

    def key(h):
        over = h["max_violation"] > 1e-3
        return (over, h["max_violation"] if over else h["objective"])

    chosen = sorted(rows, key=key)[:_STOPPED_CANDIDATES]
    return chosen + [r for r in rows[-1:] if r not in chosen]
