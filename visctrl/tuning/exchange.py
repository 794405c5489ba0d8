"""A tuning over a continuous range of cameras, by the exchange method.

Semi-infinite programming, as MATLAB's robust ``systune`` does it: the limits
must hold at every angle of a range, infinitely many constraints.  IPOPT
solves on a finite working set of cameras (:class:`~visctrl.tuning.CameraRange`);
the tuned gains are checked at every angle of a dense set on the compiled
back end (:func:`~visctrl.tuning.check.dense_check`); the worst violators,
each the worst of its stretch of the range, join the working set and IPOPT
solves again from the gains it has, until the dense check holds or the
range's ``max_rounds`` solves have run.
"""

from __future__ import annotations

import dataclasses
import time as _time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..interrupts import is_interrupt, watching
from .check import dense_check, full_resolution
from .options import TuneResult
from .problem import CameraRange
from .rounds import baselines_kept, raise_partial, solve

if TYPE_CHECKING:  # the tuner hands itself in
    from .tuner import GainTuner

__all__ = ["RangeTuneResult", "solve_range", "violators"]

#: IPOPT's status for a working set whose limits it found no way to meet.
_INFEASIBLE = "Infeasible_Problem_Detected"

#: The ``ipopt`` baseline's counts, summed over the exchange rounds.
_IPOPT_SUMS = ("loop_evaluations", "rollouts", "derivative_rollouts", "wall_s", "iterations")


@dataclass
class RangeTuneResult(TuneResult):
    """A tuning over a camera range: a :class:`TuneResult` and its exchange rounds.

    Its ``before``, ``after`` and ``rounds`` are those of the last working
    set (each round's row names its exchange round); ``feasible`` also asks
    that the last dense check holds; ``iterations``, ``history`` and IPOPT's
    counts cover every exchange round.

    Attributes
    ----------
    gains, start, scenario, status, success, iterations, wall_s, before, after
        As in :class:`TuneResult`, over the rounds as above.
    baselines, history, rounds, feasible, interrupted, interrupted_in, limits, signals
    at_bound, settle, start_check
        As in :class:`TuneResult`, over the rounds as above.
    exchange : dict
        ``range`` (its ends, resolution, dense cameras, ``per_round``,
        ``max_rounds`` and the excess ``tolerance`` a check accepts),
        ``rounds`` (each solve's working set, IPOPT's status and
        iterations, the gains, the dense check's worst excess over each limit
        and the angle where it is, and the angles it added), ``dense`` (the
        last dense check's worst excess per limit and where) and ``holds``
        (whether it meets every limit within ``recheck_tol``).
    dense, dense_before : dict
        Every case of the last dense check, of the tuned gains and of the
        given ones: ``theta_deg``, ``q0`` and ``peaks`` (as
        ``visctrl.tuning.check.dense_check`` has them, in the limits'
        units); empty where no check ran (or an interrupt cut it short).
    worst : dict
        The last dense check's worst case (its largest excess over a limit):
        ``index`` into ``dense``, ``theta_deg``, ``q0``, ``excess`` (each
        limit's) and the full-resolution ``signals`` of its run ``before``
        and ``after`` (None for a run that failed); empty as ``dense_before``.
    """

    exchange: dict = field(default_factory=dict)
    dense: dict = field(default_factory=dict, repr=False)
    dense_before: dict = field(default_factory=dict, repr=False)
    worst: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """As written to ``tune.json``: :meth:`TuneResult.to_dict`, ``exchange`` and the cases.

        ``dense_cases``: each case's angle, start and peaks, ``after`` (the
        tuned gains) and ``before`` (the given ones), a failed run's as null.
        """
        cases = {}
        if self.dense:
            cases = {"theta_deg": self.dense["theta_deg"], "q0": self.dense["q0"]}
            for when, d in (("after", self.dense), ("before", self.dense_before)):
                if d:
                    cases[when] = {k: _nulls(v) for k, v in d["peaks"].items()}
            cases = {k: _nulls(v) if isinstance(v, np.ndarray) else v for k, v in cases.items()}
        return {**super().to_dict(), "exchange": self.exchange, "dense_cases": cases}


def _nulls(values: np.ndarray) -> list:
    """``values`` as JSON lists, NaN (a failed run) as null."""
    v = np.asarray(values, dtype=float)
    return np.where(np.isnan(v), None, v).tolist()


def violators(
    check: dict, working, tol: float, most: int, *, circular: bool = False
) -> list[float]:
    """The angles to add to the working set: the worst of each stretch over the limits.

    An angle counts if its largest excess over a limit, from any start, is
    above ``tol`` (or a run failed) and no neighbour in the dense set is
    worse: adjacent angles of one violation are one camera, not several.
    Over a whole turn (``circular``) the first and last angles are neighbours.

    Parameters
    ----------
    check : dict
        :func:`~visctrl.tuning.check.dense_check`'s.
    working : sequence of float
        The working set's angles, never added again.
    tol : float
        The relative excess accepted (``TuneOptions.recheck_tol``).
    most : int
        Angles at most, the worst first.
    circular : bool
        Whether the dense angles close a whole turn.
    """
    theta = check["theta_deg"]
    if not check["excess"] or theta.size == 0:
        return []
    per_case = np.max(np.vstack(list(check["excess"].values())), axis=0)
    # Each angle's worst start (the dense set's angles are in increasing order).
    theta, at = np.unique(theta, return_inverse=True)
    e = np.full(theta.size, -np.inf)
    np.maximum.at(e, at, per_case)
    if circular and e.size > 1:
        left, right = np.roll(e, 1), np.roll(e, -1)
    else:
        left = np.concatenate([[-np.inf], e[:-1]])
        right = np.concatenate([e[1:], [-np.inf]])
    peaks = np.flatnonzero((e > tol) & (e >= left) & (e >= right))
    known = np.asarray(list(working), dtype=float)
    fresh = [i for i in peaks if not np.any(np.isclose(known, theta[i], rtol=0, atol=1e-9))]
    fresh.sort(key=lambda i: -e[i])
    return [float(theta[i]) for i in fresh[:most]]


def _worst(check: dict) -> dict:
    """Each limit's largest excess over the dense set, its angle and start."""
    out = {}
    for k, e in check["excess"].items():
        i = int(np.argmax(e))
        out[k] = {"excess": float(e[i]), "theta_deg": float(check["theta_deg"][i])}
        if "q0" in check:
            out[k]["q0"] = [float(v) for v in check["q0"][i]]
    return out


def _holds(check: dict, tol: float) -> bool:
    return not check["failed"] and all(float(np.max(e)) <= tol for e in check["excess"].values())


def solve_range(
    tuner: GainTuner, progress: Callable[[dict], None] | None = None
) -> RangeTuneResult:
    """Tune over the problem's camera range by the exchange method.

    Each exchange round is a whole solve (:func:`~visctrl.tuning.rounds.solve`,
    its full-resolution rechecks included) on the working set, started from
    the gains of the round before, then a dense check of its gains.  The
    baselines, if asked for, run once, on the last working set.

    Parameters
    ----------
    tuner : GainTuner
        The tuning, on the range's first working set.
    progress : callable, optional
        Called with each history row, which also names its ``exchange`` round.

    Raises
    ------
    KeyboardInterrupt
        On an interrupt: its ``partial`` attribute is the
        :class:`RangeTuneResult` of the rounds so far.
    TypeError
        If ``progress`` is not callable.
    """
    if progress is not None and not callable(progress):
        raise TypeError(f"progress: expected a callable or None, got {progress!r}")
    given = opts = tuner.options
    if opts.baselines is True:  # the default: none over a range (TuneOptions.baselines)
        opts = dataclasses.replace(opts, baselines=False)
    # The baselines once, at the end, on the last working set.
    quiet = dataclasses.replace(opts, baselines=False)
    first, tuner.options = tuner, quiet
    try:
        return _exchange(tuner, progress, opts, quiet)
    finally:
        first.options = given


def _exchange(tuner: GainTuner, progress, opts, quiet) -> RangeTuneResult:
    problem = tuner.problem
    rng: CameraRange = problem.cameras
    dense = tuner.dense_scenarios()
    tol = opts.recheck_tol
    records, results = [], []
    start_gains, check = None, None
    extra_s = 0.0
    for k in range(rng.max_rounds):

        def tagged(row, k=k):
            row["exchange"] = k
            if progress is not None:
                progress(row)

        try:
            result = solve(tuner, tagged, start_gains)
        except KeyboardInterrupt as err:
            partial = getattr(err, "partial", None)
            if partial is None:  # before this round's first iterate
                if not results:
                    raise
                joined = _joined(tuner, results, records, rng, check, tol, extra_s)
                raise_partial(joined, "ipopt")
            results.append(partial)
            records.append(_record(k, rng, partial, None, []))
            joined = _joined(tuner, results, records, rng, None, tol)
            raise_partial(joined, partial.interrupted_in or "ipopt")
        results.append(result)
        gains = np.array([result.gains[n] for n in tuner.names])
        # More cameras only add constraints to a problem IPOPT found infeasible.
        last = k == rng.max_rounds - 1 or result.status == _INFEASIBLE
        began = _time.perf_counter()
        try:
            with watching():
                check, added, every = _checked(tuner, dense, gains, tol, coarse=not last)
        except (KeyboardInterrupt, SystemError) as err:
            if not is_interrupt(err):
                raise
            records.append(_record(k, rng, result, None, []))
            raise_partial(_joined(tuner, results, records, rng, None, tol), "dense check")
        extra_s += _time.perf_counter() - began
        added = [] if last else added
        records.append(_record(k, rng, result, check, added, every))
        if not added:
            break
        wider = rng.with_working(added)
        try:  # building (compiling) the next round's rollout: the rounds so far stay
            with watching():
                tuner = type(tuner)(dataclasses.replace(problem, cameras=wider), quiet)
        except (KeyboardInterrupt, SystemError) as err:
            if not is_interrupt(err):
                raise
            joined = _joined(tuner, results, records, rng, check, tol, extra_s)
            raise_partial(joined, "next round")
        rng, start_gains = wider, gains
    joined = _joined(tuner, results, records, rng, check, tol, extra_s)
    try:
        with watching():
            _before_and_worst(joined, problem, dense, gains, tuner.limits, check)
    except (KeyboardInterrupt, SystemError) as err:
        if not is_interrupt(err):
            raise
        raise_partial(joined, "figures")
    tuner.options = opts
    if opts.baseline_names() and baselines_kept(tuner, joined.baselines):
        raise_partial(joined, "baselines")
    return joined


#: A round's dense check looks at every this many of its angles first, and
#: where that finds nothing to add, at all of them: a stretch of the range over
#: a limit spans several degrees, and the last check is always the whole set.
COARSE = 5


def _checked(tuner: GainTuner, dense, gains, tol: float, coarse: bool):
    """A round's dense check, the angles it adds and the spacing checked (degrees).

    ``dense``: the whole dense set's cases, as :meth:`GainTuner.dense_scenarios`.
    """
    problem, rng = tuner.problem, tuner.problem.cameras
    turn = rng.stop - rng.start == 360.0
    angles = rng.dense_angles()
    if coarse and angles.size > 4 * COARSE:
        cases = tuner.dense_scenarios(angles[::COARSE])
        check = dense_check(problem, cases, gains, tuner.limits)
        added = violators(check, rng.working, tol, rng.per_round, circular=turn)
        if added:
            return check, added, float(angles[COARSE] - angles[0])
    check = dense_check(problem, dense, gains, tuner.limits)
    added = violators(check, rng.working, tol, rng.per_round, circular=turn)
    return check, added, float(angles[1] - angles[0]) if angles.size > 1 else 0.0


def _cases(check: dict) -> dict:
    """A dense check's cases as the result keeps them: angles, starts and peaks."""
    return {k: check[k] for k in ("theta_deg", "q0", "peaks")}


def _before_and_worst(joined: RangeTuneResult, problem, dense, gains, limits, check) -> None:
    """The given gains' dense check, and both gains' runs at the tuned ones' worst case.

    For the figures: each is kept on ``joined`` as soon as it is done, so an
    interrupt keeps what was finished.
    """
    joined.dense_before = _cases(dense_check(problem, dense, problem.start(), limits))
    if not check["excess"]:
        return
    excess = np.vstack(list(check["excess"].values()))
    i = int(np.argmax(np.max(excess, axis=0)))
    runs = {
        when: full_resolution(problem, [dense[i]], g, limits)["signals"][0]
        for when, g in (("before", problem.start()), ("after", gains))
    }
    joined.worst = {
        "index": i,
        "theta_deg": float(check["theta_deg"][i]),
        "q0": [float(v) for v in check["q0"][i]],
        "excess": {k: float(e[i]) for k, e in check["excess"].items()},
        "signals": runs,
    }


def _record(k: int, rng: CameraRange, result: TuneResult, check, added, every=None) -> dict:
    """One exchange round as ``tune.json`` lists it."""
    return {
        "round": k,
        "working_set": list(rng.working),
        "status": result.status,
        "iterations": result.iterations,
        "feasible_on_working_set": result.feasible,
        "gains": dict(result.gains),
        "dense": None if check is None else _worst(check),
        "dense_every": every,
        "dense_failed": [] if check is None else [list(f) for f in check["failed"]],
        "added": list(added),
    }


def _joined(tuner, results, records, rng, check, tol, extra_s=0.0) -> RangeTuneResult:
    """The rounds' results as one: the last one's point, every round's counts."""
    last = results[-1]
    holds = check is not None and _holds(check, tol)
    feasible = last.feasible and holds
    gains = np.array([last.gains[n] for n in tuner.names])
    fields = {f.name: getattr(last, f.name) for f in dataclasses.fields(TuneResult)}
    ipopt = dict(last.baselines["ipopt"])
    for key in _IPOPT_SUMS:
        ipopt[key] = sum(r.baselines["ipopt"][key] for r in results)
    for k, r in enumerate(results):
        for row in r.rounds:
            row["exchange"] = k
    fields.update(
        scenario=tuner.tuned_scenario(gains, feasible=feasible),
        iterations=sum(r.iterations for r in results),
        wall_s=sum(r.wall_s for r in results) + extra_s,
        history=[h for r in results for h in r.history],
        rounds=[row for r in results for row in r.rounds],
        baselines={"ipopt": ipopt},
        feasible=feasible,
        interrupted=any(r.interrupted for r in results),
    )
    dense = rng.dense_angles()
    exchange = {
        "range": {
            "start": rng.start,
            "stop": rng.stop,
            "resolution": rng.resolution,
            "cameras": int(dense.size),
            "per_round": rng.per_round,
            "max_rounds": rng.max_rounds,
            "tolerance": tol,
        },
        "rounds": records,
        "dense": None if check is None else _worst(check),
        "holds": holds,
    }
    cases = {} if check is None else _cases(check)
    return RangeTuneResult(**fields, exchange=exchange, dense=cases)
