"""The baselines a tuning is reported beside: a coarse grid and derivative-free optimisers.

Each runs the same rollout as IPOPT (on the tuning grid), through the tuner's
``values``, so that their loop evaluations count alike.  The optimisers
(SciPy's Nelder-Mead or Powell, CMA-ES from ``cma``, Optuna's TPE) minimise one
penalised objective (:func:`penalised`) in the log-gains within their bounds,
from the same start, with ``options.max_evals`` evaluations of it each;
``cma`` and ``optuna`` are the optional ``baselines`` extra.
"""

from __future__ import annotations

import importlib.util
import itertools
import math
import time as _time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from ..errors import TuneError

if TYPE_CHECKING:  # the tuner hands itself in
    from .tuner import GainTuner

__all__ = [
    "grid_baseline",
    "derivative_free_baseline",
    "cma_baseline",
    "tpe_baseline",
    "penalised",
    "run_baselines",
    "BASELINES",
    "missing_package",
]

#: Each baseline's name and the optional package it needs (``None``: SciPy, always there).
BASELINES = {"grid": None, "nelder-mead": None, "powell": None, "cma-es": "cma", "tpe": "optuna"}

#: The extra that installs the optional baselines' packages.
EXTRA = "pip install 'visctrl[baselines]'"


def missing_package(name: str) -> str | None:
    """Why baseline ``name`` cannot run here (its package is not installed), or ``None``.

    Parameters
    ----------
    name : str
        A key of :data:`BASELINES`.
    """
    package = BASELINES[name]
    if package is None or importlib.util.find_spec(package) is not None:
        return None
    return f"the {name} baseline needs the {package} package: {EXTRA}"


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
    best, best_x, points, best_violation = math.inf, None, 0, None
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
            best, best_x, best_violation = value, x, tuner.violation(Z)
    if best_x is not None:
        named = dict(zip(tuner.names, map(float, best_x), strict=True))
    return {
        "objective": None if best_x is None else float(best),
        "max_violation": best_violation,
        "feasible": best_x is not None,
        "gains": named,
        "points": points,
        "loop_evaluations": tuner.evaluations["rollouts"] - before,
        "wall_s": _time.perf_counter() - start,
    }


def derivative_free_baseline(tuner: GainTuner, method: str | None = None) -> dict:
    """SciPy's derivative-free optimiser on the penalised objective, from the same start.

    The objective over its start's, plus ``options.penalty`` times the largest
    limit excess (:meth:`GainTuner.violation`), in the log-gains within their
    bounds (:func:`penalised`); ``options.max_evals`` its evaluations.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    method : {'Nelder-Mead', 'Powell'}, optional
        SciPy's method (default ``options.derivative_free``).
    """
    from scipy.optimize import minimize

    method = tuner.options.derivative_free if method is None else method

    def run(merit, y0, log_lo, log_hi):
        res = minimize(
            merit,
            y0,
            method=method,
            bounds=list(zip(log_lo, log_hi, strict=True)),
            options={"maxfev": tuner.options.max_evals, **_TOLERANCES[method]},
        )
        return res.x, str(res.message)

    return _optimise(tuner, run)


#: SciPy's stopping tolerances of each method (in the log-gains, and on the penalised objective).
_TOLERANCES = {
    "Nelder-Mead": {"xatol": 1e-4, "fatol": 1e-7},
    "Powell": {"xtol": 1e-4, "ftol": 1e-7},
}


def penalised(tuner: GainTuner) -> tuple[Callable, list, np.ndarray, np.ndarray, np.ndarray]:
    """The derivative-free baselines' objective, in the log-gains, and their start.

    The problem's objective over its value at the start, plus
    ``options.penalty`` times the largest relative limit excess
    (:meth:`GainTuner.violation`); ``1e30`` where the rollout is not finite.
    A point outside the bounds is evaluated at the nearest one inside.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).

    Returns
    -------
    merit : callable
        Log-gains to the penalised objective; each finite value is appended
        to ``trace`` with the loop evaluations spent up to it.  Its
        ``score(J, Z)`` is the same value from a rollout's figures, its
        ``best`` the lowest value it has given and its point.
    trace : list of tuple
        ``(loop evaluations, value)`` of each evaluation of ``merit``.
    y0 : ndarray
        The start: the given gains' logarithms, or the nearest point inside
        the bounds if they leave it out.
    log_lo, log_hi : ndarray
        The bounds' logarithms.
    """
    opts = tuner.options
    log_lo, log_hi = np.log(tuner.lower), np.log(tuner.upper)
    fscale = tuner.objective_value(tuner.values(tuner.g0)[0]) or 1.0
    # The optimiser's own evaluations: not the scale's above, nor the
    # report's of its result.
    before = tuner.evaluations["rollouts"]
    trace: list = []

    def score(J, Z) -> float:
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Z))):
            return 1e30
        return float(tuner.objective_value(J) / fscale + opts.penalty * tuner.violation(Z))

    def merit(y) -> float:
        J, Z = tuner.values(np.exp(np.clip(np.asarray(y, dtype=float), log_lo, log_hi)))
        value = score(J, Z)
        if value < 1e30:
            trace.append((tuner.evaluations["rollouts"] - before, value))
        if value < merit.best[0]:
            merit.best = (value, np.array(y, dtype=float))
        return value

    merit.score = score  # the same value at a point already rolled out
    merit.best = (math.inf, None)  # the lowest value it has given, and where

    return merit, trace, np.clip(np.log(tuner.g0), log_lo, log_hi), log_lo, log_hi


def _optimiser_result(tuner, merit, y, used: int, start: float, status: str, trace) -> dict:
    # An optimiser's point, judged on the tuning grid as every derivative-free
    # baseline reports it (the report's own rollout, not counted).
    x = np.exp(np.clip(np.asarray(y, dtype=float), np.log(tuner.lower), np.log(tuner.upper)))
    J, Z = tuner.values(x)
    violation = tuner.violation(Z)
    return {
        "objective": tuner.objective_value(J),
        "penalised": merit.score(J, Z),
        "max_violation": violation,
        "feasible": violation <= 1e-3,
        "gains": dict(zip(tuner.names, map(float, x), strict=True)),
        "loop_evaluations": used,
        "wall_s": _time.perf_counter() - start,
        "status": status,
        "trace": trace,
    }


def _optimise(tuner: GainTuner, run: Callable) -> dict:
    # One derivative-free baseline: ``run(merit, y0, log_lo, log_hi) -> (y, status)``
    # minimises the penalised objective; its own evaluations are counted.
    start = _time.perf_counter()
    merit, trace, y0, log_lo, log_hi = penalised(tuner)
    before = tuner.evaluations["rollouts"]
    y, status = run(merit, y0, log_lo, log_hi)
    used = tuner.evaluations["rollouts"] - before
    if merit.best[1] is not None:
        # The best point it evaluated: where Powell, say, stops at its budget may be worse.
        y = merit.best[1]
    return _optimiser_result(tuner, merit, y, used, start, status, trace)


def cma_baseline(tuner: GainTuner) -> dict:
    """CMA-ES (``cma``) on the penalised objective, from the same start, seeded.

    The objective of :func:`penalised`, in the log-gains within their
    bounds (``cma``'s own bound handling), from the given gains; the initial
    step a fifth of the widest log-bound range, each gain's scaled by its
    own range; whole generations while ``options.max_evals`` has room for
    one (``cma`` takes no generation smaller than its parents, so the budget
    may be left up to a generation short; at least one is run);
    ``options.seed`` seeds it.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    """
    import cma

    opts = tuner.options

    def run(merit, y0, log_lo, log_hi):
        width = np.maximum(log_hi - log_lo, 1e-12)
        settings = {
            "bounds": [list(log_lo), list(log_hi)],
            "CMA_stds": list(width / width.max()),
            "maxfevals": opts.max_evals,
            # cma takes a seed of 0 for "draw one": shifted by one, every seed is fixed.
            "seed": opts.seed + 1,
            "verbose": -9,
            "verb_log": 0,
            "verb_disp": 0,
        }
        es = cma.CMAEvolutionStrategy(list(y0), 0.2 * float(width.max()), settings)
        evals = 0
        while not es.stop() and (evals == 0 or opts.max_evals - evals >= es.popsize):
            ask = es.ask()
            es.tell(ask, [merit(y) for y in ask])
            evals += len(ask)
        best = es.result.xbest if es.result.xbest is not None else y0
        return best, ", ".join(es.stop()) or "maxfevals"

    return _optimise(tuner, run)


def tpe_baseline(tuner: GainTuner) -> dict:
    """Optuna's TPE sampler on the penalised objective, its first trial the start, seeded.

    The objective of :func:`penalised`, each log-gain a float within its
    bounds; the first trial is the start (the given gains), then
    ``options.max_evals - 1`` trials sampled by TPE seeded with
    ``options.seed``.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    """
    import optuna

    opts = tuner.options
    keys = [f"log_{name}" for name in tuner.names]

    def run(merit, y0, log_lo, log_hi):
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.TPESampler(seed=opts.seed)
        study = optuna.create_study(direction="minimize", sampler=sampler)
        study.enqueue_trial(dict(zip(keys, map(float, y0), strict=True)))

        def objective(trial) -> float:
            bounds = zip(keys, log_lo, log_hi, strict=True)
            return merit([trial.suggest_float(k, float(a), float(b)) for k, a, b in bounds])

        study.optimize(objective, n_trials=opts.max_evals)
        return [study.best_params[k] for k in keys], f"{opts.max_evals} trials"

    return _optimise(tuner, run)


def run_baselines(tuner: GainTuner, into: dict) -> dict:
    """Run the baselines ``options.baselines`` selects, each into ``into`` as it finishes.

    An interrupt leaves the baselines that finished in ``into``.  One that
    was not named (``baselines="all"``) and whose package is missing is
    entered as ``{"skipped": why}``.

    Parameters
    ----------
    tuner : GainTuner
        The tuning (its rollout, bounds and options).
    into : dict
        The result's baselines (``ipopt`` already there).

    Returns
    -------
    dict
        ``into``.
    """
    opts = tuner.options
    for name, named in opts.baseline_names():
        why = missing_package(name)
        if why is not None:
            if named:  # TuneOptions refuses it; the package went since
                raise TuneError(f"baselines: {why}")
            into[name] = {"skipped": why}
        elif name == "grid":
            into[name] = tuner.grid_baseline()
        elif name == opts.derivative_free.lower():
            into[name] = tuner.derivative_free_baseline()
        elif name in ("nelder-mead", "powell"):
            method = {"nelder-mead": "Nelder-Mead", "powell": "Powell"}[name]
            into[name] = derivative_free_baseline(tuner, method)
        else:
            into[name] = {"cma-es": cma_baseline, "tpe": tpe_baseline}[name](tuner)
    return into
