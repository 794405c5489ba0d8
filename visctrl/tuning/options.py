"""How a tuning is solved (:class:`TuneOptions`) and what it gives (:class:`TuneResult`)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import TuneError
from ..scenario.bounds import check_count
from ..scenario.spec import Scenario
from .baselines import BASELINES, missing_package
from .problem import TuneProblem

__all__ = [
    "TuneOptions",
    "TuneResult",
    "gains_at_bound",
    "AT_BOUND_RTOL",
    "AUTO_EXACT_ROWS",
    "CONSTRAINT_FORMS",
]

#: The ways IPOPT can see the limits (``TuneOptions.constraints``).
CONSTRAINT_FORMS = ("auto", "exact", "windows")

#: ``constraints="auto"``: the per-sample rows at most for the exact
#: formulation.  Past a few ten thousand rows MUMPS can take minutes a
#: factorization once the KKT system is badly conditioned (four starts of the
#: paper's 6 s, 23,940 rows, did under a tight torque limit; the pivot
#: tolerance of ``rounds._ipopt`` cures the case known), while the windows'
#: few hundred rows stay cheap at any count; from the same start the two can
#: end at different local optima (``bench_tune``: docs/benchmarks.md).
AUTO_EXACT_ROWS = 10_000

#: How near (relative) a gain must be to a bound to count as ending at it.
#: IPOPT ends a few 1e-6 inside a bound it presses against (its interior
#: push), so a tighter tolerance would miss the gains a bound holds.
AT_BOUND_RTOL = 1e-4

#: The counts of :class:`TuneOptions`: the least of each, the limit that bounds it, what it counts.
_OPTION_COUNTS = {
    "max_iter": (1, "max_iterations", "iterations"),
    "max_evals": (1, "max_iterations", "evaluations"),
    "recheck_rounds": (0, "max_iterations", "rounds"),
    "grid_points": (1, "max_grid_points", "points a gain"),
    "windows": (1, "max_grid_points", "windows a signal"),
}


#: What an interrupt of a tuning can stop (``TuneResult.interrupted_in``), in order.
STAGES = (
    "ipopt", "full-resolution check", "dense check", "next round", "figures", "baselines",
    "start check",
)  # fmt: skip


@dataclass(frozen=True)
class TuneOptions:
    """How the tuning is solved.

    Parameters
    ----------
    max_iter : int
        IPOPT iterations, at most ``limits().max_iterations``
        (:class:`visctrl.scenario.Limits`), as ``max_evals`` and
        ``recheck_rounds`` are.
    tol : float
        IPOPT's convergence tolerance (on the scaled problem).
    max_step : float
        Largest step of the tuning grid (s); it also keeps the loop's fastest
        mode at the start within the compiled back end's margin of RK4's
        stability bound.
    growth : float
        Ratio of successive steps after each switch time (> 1).
    recheck_rounds : int
        Times the limits are tightened and the problem solved again when the
        full-resolution check misses them by more than ``recheck_tol``.
    recheck_tol : float
        Relative excess over a limit that the full-resolution check accepts.
    baselines : bool, str or sequence of str
        Which baselines to run after IPOPT, on the same penalised objective,
        cameras and start: names among ``grid``, ``nelder-mead``, ``powell``
        (SciPy), ``cma-es`` (``cma``) and ``tpe`` (Optuna), as a sequence or
        one comma-separated string; ``True`` the coarse grid and
        ``derivative_free`` (what it has always run), except over a camera
        range, where it is none: a baseline there would run on the last
        working set only, which the exchange's dense check judges, not
        the range; ``False`` or ``()`` none, ``"all"`` the grid,
        ``derivative_free``, ``cma-es`` and ``tpe``, each whose package is
        installed (the others are skipped, with a note in the report).  A
        named baseline whose package is missing is refused, naming the
        ``baselines`` extra.
    grid_points : int
        Points per tuned gain name of the coarse grid (log-spaced over its
        bounds); the grid, ``grid_points`` to the power of the names, has at
        most ``limits().max_grid_points``.
    derivative_free : {'Nelder-Mead', 'Powell'}
        SciPy method of the derivative-free baseline.
    max_evals : int
        Objective evaluations the derivative-free baseline may spend.
    penalty : float
        Weight of the largest (relative) limit excess in the derivative-free
        baselines' objective.
    seed : int
        Seed of the randomised baselines (``cma-es``, ``tpe``).
    jit : bool, optional
        Compile the rollout and its Jacobian with the system C compiler
        (default: when one is found).
    constraints : {'auto', 'exact', 'windows'}
        How IPOPT sees the limits and the blocks' checks: ``auto`` (the
        default) is ``exact`` up to ``AUTO_EXACT_ROWS`` rows, ``windows``
        beyond, where IPOPT's factorizations of the exact rows take minutes
        each; one constraint at every sample (``exact``), or one smooth bound
        (Kreisselmeier–Steinhauser) per window of samples of each limited
        signal and check at each camera, corrected after each solve until
        they hold at every sample of the tuning grid (``windows``: far fewer
        rows for IPOPT's linear algebra, but from the same start IPOPT may
        end at another local optimum; ``docs/tuning.md``).
    windows : int
        Windows of each limited signal at each camera (``windows``), at most
        ``limits().max_grid_points``.
    ks_rho : float
        Sharpness of the windows' bound on values over their limit: its
        excess over the window's peak is at most ``log(samples) / ks_rho``.
    """

    max_iter: int = 300
    tol: float = 1e-6
    max_step: float = 0.01
    growth: float = 1.15
    recheck_rounds: int = 2
    recheck_tol: float = 0.005
    baselines: bool | str | Sequence[str] = True
    grid_points: int = 5
    derivative_free: str = "Nelder-Mead"
    max_evals: int = 3000
    penalty: float = 100.0
    seed: int = 0
    jit: bool | None = None
    constraints: str = "auto"
    windows: int = 24
    ks_rho: float = 100.0

    def __post_init__(self):
        for key, (low, name, what) in _OPTION_COUNTS.items():
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise TuneError(f"{key}: expected an integer >= {low}, got {v!r}")
            object.__setattr__(self, key, check_count(key, v, name, what, error=TuneError))
        if self.constraints not in CONSTRAINT_FORMS:
            raise TuneError(
                f"constraints: expected one of {', '.join(CONSTRAINT_FORMS)}, "
                f"got {self.constraints!r}"
            )
        for key in ("tol", "max_step", "recheck_tol", "penalty", "ks_rho"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TuneError(f"{key}: expected a finite number > 0, got {v!r}")
        if not (isinstance(self.growth, (int, float)) and 1 < self.growth <= 4):
            raise TuneError(f"growth: expected a number in (1, 4], got {self.growth!r}")
        if self.derivative_free not in ("Nelder-Mead", "Powell"):
            raise TuneError(
                f"derivative_free: expected 'Nelder-Mead' or 'Powell', got {self.derivative_free!r}"
            )
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)):
            raise TuneError(f"seed: expected an integer >= 0, got {self.seed!r}")
        if not 0 <= self.seed < 2**31 - 1:
            raise TuneError(f"seed: expected an integer in [0, 2**31 - 1), got {self.seed!r}")
        for name, named in self.baseline_names():
            why = missing_package(name) if named else None
            if why is not None:
                raise TuneError(f"baselines: {why}")

    def baseline_names(self) -> list[tuple[str, bool]]:
        """The baselines to run, in order, each with whether it was named.

        ``True`` names the coarse grid and ``derivative_free``; ``"all"``
        runs those, ``cma-es`` and ``tpe`` but names none of them, so that
        one whose package is missing is skipped rather than refused.

        Raises
        ------
        TuneError
            Naming ``baselines`` if it is not a bool, ``"all"`` or names of
            known baselines, or names one twice.
        """
        value = self.baselines
        if isinstance(value, bool):
            return [("grid", True), (self.derivative_free.lower(), True)] if value else []
        if isinstance(value, str) and value.strip().lower() == "all":
            every = ("grid", self.derivative_free.lower(), "cma-es", "tpe")
            return [(name, False) for name in every]
        names = value.split(",") if isinstance(value, str) else value
        if not isinstance(names, Sequence) or not all(isinstance(n, str) for n in names):
            raise TuneError(
                f"baselines: expected True, False, 'all' or names of baselines, got {value!r}"
            )
        out: list[tuple[str, bool]] = []
        for raw in names:
            name = raw.strip().lower()
            if name not in BASELINES:
                raise TuneError(
                    f"baselines: unknown {raw.strip()!r}; expected {', '.join(BASELINES)} or all"
                )
            if any(name == n for n, _ in out):
                raise TuneError(f"baselines: {name} is named twice")
            out.append((name, True))
        return out

    def check(self, problem: TuneProblem) -> None:
        """Refuse options that ``problem`` makes too large, before anything is built.

        Parameters
        ----------
        problem : TuneProblem
            The problem these options are to solve.

        Raises
        ------
        TuneError
            Naming ``grid_points`` if the baselines' coarse grid, ``grid_points``
            to the power of the tuned gain names, has more than
            ``limits().max_grid_points`` points (each a rollout at every camera).
        """
        if any(name == "grid" for name, _ in self.baseline_names()):
            names, k = len(problem.gains), self.grid_points
            advice = f"{k} points a gain, {names} gains; tune fewer gains or skip the baselines"
            points = "points in the coarse grid"
            check_count("grid_points", k**names, "max_grid_points", points, advice, error=TuneError)


@dataclass
class TuneResult:
    """A finished tuning.

    Attributes
    ----------
    gains : dict
        Tuned value of every scalar gain (``kp_0``...).
    start : dict
        Their starting values.
    scenario : Scenario
        The scenario with the tuned gains.
    status : str
        IPOPT's return status, or ``Interrupted``.
    success : bool
        Whether IPOPT converged.
    iterations : int
        IPOPT iterations (all rounds).
    wall_s : float
        Wall time of the whole tuning (building, IPOPT, rechecks, not the baselines).
    before, after : dict
        Objective and limits at full resolution, total and per camera.
    baselines : dict
        ``ipopt`` and each baseline run (``TuneOptions.baselines``):
        objective (on the tuning grid), the largest relative limit excess
        (``max_violation``), feasibility, loop evaluations and wall time; the
        derivative-free ones also their penalised objective; one skipped
        for want of its package is ``{"skipped": why}``.
    history : list of dict
        Per call of IPOPT's iteration callback (once an iteration, and once
        more where a restoration phase starts): objective (scaled), the
        largest limit violation, the gains and IPOPT's wall time up to it
        (all rounds).
    rounds : list of dict
        The limits solved for in each round, its start, IPOPT's iterations,
        loop evaluations and wall time, and what the full-resolution check found.
    feasible : bool
        Whether the tuned gains meet every limit at full resolution (within
        ``recheck_tol``) and on the tuning grid.
    interrupted : bool
        Whether an interrupt cut the tuning or its baselines short (the
        result is then the best point found so far).
    interrupted_in : str or None
        What the interrupt stopped, one of ``visctrl.tuning.options.STAGES``:
        ``"ipopt"``, the ``"full-resolution check"`` of its point, a range's
        ``"dense check"``, the ``"next round"`` being built or the worst
        case's ``"figures"``, the ``"baselines"``, the ``"start check"``;
        ``None`` if none came.
    limits : dict
        Each limit, one bound per joint (``u``, ``err_final``: one).
    signals : dict
        The full-resolution signals of every camera, ``before`` and ``after``.
    at_bound : dict
        Each tuned gain that ends at (within a relative ``AT_BOUND_RTOL``
        of) one of its bounds: ``{"k0": "lower"}`` (``visctrl.tuning.gains_at_bound``).
    settle : float
        Seconds at the end of the run the ``err_final`` limit and each
        camera's ``err_settled`` cover (``TuneProblem.settle``).
    start_check : dict
        The tuned gains from the problem's ``check_starts``, which it did not
        tune for (``visctrl.tuning.check.start_check``); empty where it has
        none, or an interrupt came first.
    """

    gains: dict
    start: dict
    scenario: Scenario
    status: str
    success: bool
    iterations: int
    wall_s: float
    before: dict
    after: dict
    baselines: dict
    history: list
    rounds: list
    feasible: bool = True
    interrupted: bool = False
    interrupted_in: str | None = None
    limits: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict, repr=False)
    at_bound: dict = field(default_factory=dict)
    settle: float = 0.0
    start_check: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """As written to ``tune.json``."""
        return {
            "status": self.status,
            "success": self.success,
            "feasible": self.feasible,
            "interrupted": self.interrupted,
            "interrupted_in": self.interrupted_in,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "gains": self.gains,
            "at_bound": self.at_bound,
            "start": self.start,
            "limits": {k: list(v) for k, v in self.limits.items()},
            "settle_s": self.settle,
            "before": self.before,
            "after": self.after,
            "baselines": self.baselines,
            "rounds": self.rounds,
            "start_check": self.start_check,
            "history": self.history,
        }


def gains_at_bound(
    names: Sequence[str], gains: np.ndarray, lower: np.ndarray, upper: np.ndarray
) -> dict[str, str]:
    """The gains that end at one of their bounds: ``{name: "lower" or "upper"}``.

    At a bound means within a relative :data:`AT_BOUND_RTOL` of it: a gain
    there was held by its bound rather than chosen by the objective and the
    limits, and a wider bound may do better.

    Parameters
    ----------
    names : sequence of str
        The tuned scalar gains.
    gains, lower, upper : ndarray
        Their values and bounds, in the same order.
    """
    out = {}
    for name, g, lo, hi in zip(names, gains, lower, upper, strict=True):
        if abs(g - lo) <= AT_BOUND_RTOL * abs(lo):
            out[name] = "lower"
        elif abs(g - hi) <= AT_BOUND_RTOL * abs(hi):
            out[name] = "upper"
    return out
