"""The baselines a tuning is reported beside: a coarse grid and a derivative-free optimiser.

Both run the same rollout as IPOPT (on the tuning grid), through the tuner's
``values``, so that their loop evaluations count alike.
"""

from __future__ import annotations

import itertools
import math
import time as _time
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # the tuner hands itself in
    from .tuner import GainTuner

__all__ = ["grid_baseline", "derivative_free_baseline"]


def grid_baseline(tuner: GainTuner) -> dict:
    """The best point of a coarse log-spaced grid that meets the limits.

    One factor per tuned gain name, ``options.grid_points`` of them
    log-spaced over the range its bounds allow.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    """
    start = _time.perf_counter()
    before = tuner.evaluations["rollouts"]
    groups = tuner.problem.groups()
    k = tuner.options.grid_points
    g0, lower, upper = tuner.g0, tuner.lower, tuner.upper
    axes = []
    for idx in groups:
        lo = max(np.max(lower[idx] / g0[idx]), 1e-300)
        hi = np.min(upper[idx] / g0[idx])
        axes.append(np.geomspace(lo, hi, k))
    best, best_x, points = math.inf, None, 0
    named = None
    for factors in itertools.product(*axes):
        x = g0.copy()
        for idx, fac in zip(groups, factors, strict=True):
            x[idx] = g0[idx] * fac
        J, Z = tuner.values(x)
        points += 1
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Z))):
            continue
        value = tuner.objective_value(J)
        if tuner.violation(Z) <= 1e-9 and value < best:
            best, best_x = value, x
    if best_x is not None:
        named = dict(zip(tuner.names, map(float, best_x), strict=True))
    return {
        "objective": None if best_x is None else float(best),
        "feasible": best_x is not None,
        "gains": named,
        "points": points,
        "loop_evaluations": tuner.evaluations["rollouts"] - before,
        "wall_s": _time.perf_counter() - start,
    }


def derivative_free_baseline(tuner: GainTuner) -> dict:
    """SciPy's derivative-free optimiser on the penalised objective, from the same start.

    The objective over its start's, plus ``options.penalty`` times the largest
    limit excess (:meth:`GainTuner.violation`), in the log-gains within their
    bounds; ``options.derivative_free`` is the method, ``options.max_evals``
    its evaluations.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    """
    from scipy.optimize import minimize

    start = _time.perf_counter()
    opts = tuner.options
    log_lo, log_hi = np.log(tuner.lower), np.log(tuner.upper)
    fscale = tuner.objective_value(tuner.values(tuner.g0)[0]) or 1.0
    # The optimiser's own evaluations: not the scale's above, nor the
    # report's of its result below.
    before = tuner.evaluations["rollouts"]
    trace = []

    def merit(y):
        x = np.exp(np.clip(y, log_lo, log_hi))
        J, Z = tuner.values(x)
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Z))):
            return 1e30
        value = tuner.objective_value(J) / fscale + opts.penalty * tuner.violation(Z)
        trace.append((tuner.evaluations["rollouts"] - before, value))
        return value

    # From the start, or the nearest point inside the bounds if they leave it out.
    y0 = np.clip(np.log(tuner.g0), log_lo, log_hi)
    res = minimize(
        merit,
        y0,
        method=opts.derivative_free,
        bounds=list(zip(log_lo, log_hi, strict=True)),
        options={"maxfev": opts.max_evals, "xatol": 1e-4, "fatol": 1e-7},
    )
    used = tuner.evaluations["rollouts"] - before
    x = np.exp(np.clip(res.x, log_lo, log_hi))
    J, Z = tuner.values(x)
    return {
        "objective": tuner.objective_value(J),
        "max_violation": tuner.violation(Z),
        "feasible": tuner.violation(Z) <= 1e-3,
        "gains": dict(zip(tuner.names, map(float, x), strict=True)),
        "loop_evaluations": used,
        "wall_s": _time.perf_counter() - start,
        "status": str(res.message),
        "trace": trace,
    }
