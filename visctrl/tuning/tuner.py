"""Gain tuning with exact derivatives through the compiled closed loop (``docs/tuning.md``).

The problem is described apart from the solver, as acados separates its
optimal-control problem from its solver: :class:`TuneProblem` says which gains
move, what they minimise, which limits the run must meet and over which
cameras; :class:`TuneOptions` says how the optimiser works; :class:`GainTuner`
builds the CasADi functions and solves; :func:`tune` does all three.

The rollout is the compiled loop's own step map (the fused blocks and RK4, from
:class:`visctrl.backends.CompiledLoop`) accumulated over a time grid with
``mapaccum``, the gains symbols among the runtime parameters, the cameras
through ``map``.  The objective (ISE or ITAE of the image error, plus an
optional effort weight) and the limits (peak joint torque per joint, peak joint
speed, peak command) are functions of that rollout, so IPOPT (``nlpsol``) gets
their exact gradients.  Peaks are path constraints at every sample of the
rollout, never the ``max()`` of a trajectory; the blocks' own checks (a
singular Jacobian) are path constraints too, so the optimiser stays where the
model holds.  The tuning grid is coarser than the scenario's (geometric steps
from each switch time, capped by the loop's fastest mode); the result is
checked at full resolution on the compiled back end, and the limits are
tightened and the problem solved again where that check misses them.

A sampled scenario (``camera.frame_rate``) is rolled out on its own frames with
its fused frame map, each camera's seed-drawn noise and lost frames as inputs,
and without whole-pixel rounding, which has no derivative; the check rounds.
"""

from __future__ import annotations

import math
import os
import time as _time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..backends import jit
from ..backends.blas import one_blas_thread
from ..backends.compiled import _STEP_MARGIN, REFINE, RK4_STABILITY, CompiledLoop
from ..errors import ScenarioError, TuneError
from ..interrupts import (
    deferred,
    interrupt_handlers,
    interrupts_held,
    is_interrupt,
    pending,
    watching,
)
from ..loops import frame_substeps
from ..run.batch import compiled_for, run_batch, scenario_vectors
from ..run.metrics import JOINT_PEAK
from ..safedir import as_folder
from ..sampled.camera import camera_inputs
from ..scenario.bounds import check_count, limit_hint
from ..scenario.bounds import limits as _limits
from ..scenario.camera import CameraSpec
from ..scenario.files import as_scenario
from ..scenario.spec import Scenario
from ..studies.sweep import random_cases, theta_cases, theta_count

__all__ = [
    "TuneProblem",
    "TuneOptions",
    "TuneResult",
    "GainTuner",
    "tune",
    "theta_cameras",
    "random_cameras",
    "OBJECTIVES",
    "LIMIT_KINDS",
    "PEAK_KEYS",
    "GAIN_GROUPS",
    "TuneError",
    "tuning_grid",
    "default_limits",
    "write_tune",
    "scenario_toml",
]

#: Objectives: integral of the squared image-error norm, or of time times its norm.
OBJECTIVES = ("ise", "itae")

#: Limits: ``tau`` peak joint torque per joint (N m), ``dq`` peak joint speed per
#: joint (rad/s), ``u`` peak norm of the Cartesian command (m/s), ``err_final``
#: the image error's norm at the end of the run (px), a terminal constraint.
LIMIT_KINDS = ("tau", "dq", "u", "err_final")

#: Where a camera's peak of each limited signal is in ``tune.json``:
#: ``tau_joint_peak`` and ``u_peak`` as ``metrics.json`` names them (each
#: joint's largest ``|tau_i|``, not ``tau_peak``, the torque vector's norm; the
#: command's largest norm), ``dq_joint_peak`` each joint's largest ``|dq_i|``.
#: ``err_final`` is the camera's own ``err_final``.
PEAK_KEYS = {"tau": JOINT_PEAK, "dq": "dq_joint_peak", "u": "u_peak"}

#: How ``tune.md`` writes each limited quantity (escaped for a table) and its unit.
_LIMIT_TEXT = {
    "tau": ("\\|τ_i\\|", "N m"),
    "dq": ("\\|dq_i\\|", "rad/s"),
    "u": ("\\|u\\|", "m/s"),
    "err_final": ("final error", "px"),
}

#: Gain names: a group moves all its joints' gains (by index ``_i`` alone).
GAIN_GROUPS = {
    "k1": ("controller", "k1", "controller.k1_"),
    "k0": ("controller", "k0", "controller.k0_"),
    "kp": ("robot", "kp", "joint_pd.kp_"),
    "kv": ("robot", "kv", "joint_pd.kv_"),
}

#: The default torque limit (N m): a two-link arm of the paper's size has
#: drives of a few hundred.
DEFAULT_TAU_MAX = 200.0

#: Softening of the error norm in ITAE (px): ``sqrt(e.e + eps^2)`` has a
#: derivative at ``e = 0`` and differs from ``|e|`` by at most ``eps``.
ITAE_EPS = 1e-6

#: Limits on a norm, constrained through its square (smooth at zero).
_SQUARED = ("u", "err_final")

#: A limited signal beyond this many times its limit (or its peak at the
#: start, if further over) ends an IPOPT trial step.  At 100 a trial step of a
#: worst-case tuning reached 65 times the start's torque peak and was taken;
#: IPOPT's restoration phase then ran 150 s in a near-singular KKT system and
#: failed, where 10 turns that step back and the tuning converges.
_RUNAWAY = 10.0

_SECTIONS = ("camera", "arm", "reference", "controller", "identifier", "robot", "simulation")


# ----------------------------------------------------------------------------- cameras
def default_limits(scenario: Scenario) -> dict:
    """The limits a tuning meets unless told otherwise.

    On the dynamic arm a torque limit (without one the gains grow until the
    loop's fastest mode leaves the step's stability region): the arm's own
    ``robot.tau_max`` if it has one, so that the command stays where its
    drives do not saturate, else ``DEFAULT_TAU_MAX``.  None on the kinematic arm.

    Examples
    --------
    >>> import visctrl
    >>> default_limits(visctrl.Scenario.paper("dynamic")), default_limits(visctrl.Scenario.paper())
    ({'tau': 200.0}, {})
    >>> default_limits(visctrl.Scenario.paper("dynamic").replace(robot={"tau_max": [150, 90]}))
    {'tau': [150.0, 90.0]}
    """
    if scenario.robot.model != "dynamic":
        return {}
    own = scenario.robot.tau_max
    return {"tau": DEFAULT_TAU_MAX if own is None else [float(v) for v in own]}


def theta_cameras(start: float, stop: float, step: float) -> list[dict]:
    """Camera angles ``start, start + step, ..., stop`` (degrees) as scenario overrides.

    Parameters
    ----------
    start, stop, step : float
        The angles in degrees, ``stop`` included (``visctrl tune --theta``).

    Returns
    -------
    list of dict
        ``{"camera": {"theta_deg": ...}}`` for each angle, a ``cameras`` set.

    Raises
    ------
    TuneError
        If ``stop < start``, ``step <= 0`` or the set has more than
        ``limits().max_cameras`` cameras (:class:`visctrl.scenario.Limits`).

    Examples
    --------
    >>> theta_cameras(-150, 150, 60)[0]
    {'camera': {'theta_deg': -150.0}}
    >>> len(theta_cameras(-150, 150, 60))
    6
    """

    # theta_count's own errors name the command line's option; these name the arguments.
    if not all(math.isfinite(v) for v in (start, stop, step)) or step <= 0 or stop < start:
        raise TuneError(
            f"theta_cameras: need stop >= start and step > 0, got {start}, {stop}, {step}"
        )
    try:
        n = theta_count(start, stop, step, max_runs=None)
    except ScenarioError:  # too many to count
        n = math.inf
    advice = f"{start:g} to {stop:g} by {step:g}; use a larger step"
    check_count("theta_cameras", n, "max_cameras", "cameras", advice, error=TuneError)
    return list(theta_cases(start, stop, step, max_runs=None)[1])


def random_cameras(
    base: Scenario,
    n: int,
    seed: int,
    *,
    scale_range: tuple[float, float] | None = None,
    depth_range: tuple[float, float] | None = None,
) -> list[dict]:
    """``n`` random cameras (scale, depth, angle) and starts, as ``visctrl sweep --random``.

    Parameters
    ----------
    base : Scenario
        The scenario whose camera and start are varied (its camera given by
        scale and depth, not ``alpha``).
    n : int
        Number of cameras, 1 to ``limits().max_cameras`` (:class:`visctrl.scenario.Limits`).
    seed : int
        Seed of the generator (>= 0): the same seed gives the same set.
    scale_range, depth_range : (float, float), optional
        Uniform ranges of the scale (px/m) and depth (m); default those of
        ``visctrl.studies.random_cases`` (``visctrl sweep --random``).

    Returns
    -------
    list of dict
        Scenario overrides (``camera`` and ``arm`` sections), a ``cameras`` set.

    Raises
    ------
    TuneError
        If an argument is out of range.

    Examples
    --------
    >>> import visctrl
    >>> cams = random_cameras(visctrl.Scenario.paper(), 2, seed=1)
    >>> sorted(cams[0])
    ['arm', 'camera']
    """

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TuneError(f"random_cameras: seed must be an integer >= 0, got {seed!r}")
    ranges = {"scale_range": scale_range, "depth_range": depth_range}
    ranges = {k: v for k, v in ranges.items() if v is not None}
    if isinstance(n, (int, np.integer)) and not isinstance(n, bool):
        # Counted here, against the cameras' limit (random_cases counts a sweep's runs).
        if n < 1:
            raise TuneError(f"random_cameras: --random: need at least one camera, got {n}")
        check_count("random_cameras", n, "max_cameras", "cameras", error=TuneError)
    try:
        return list(random_cases(base, n, seed, max_runs=None, **ranges)[1])
    except ScenarioError as err:  # it speaks of the command line's options
        raise TuneError(f"random_cameras: {err}") from None


def _camera_override(item, i: int) -> dict:
    if isinstance(item, CameraSpec):
        return {"camera": item}
    if isinstance(item, Mapping):
        if item and set(item) <= set(_SECTIONS):
            return dict(item)
        return {"camera": dict(item)}
    raise TuneError(
        f"cameras[{i}]: expected a CameraSpec or a mapping of camera keys or of sections, "
        f"got {type(item).__name__}"
    )


# ----------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class TuneProblem:
    """What to tune: gains, objective, limits, cameras and bounds (no solver settings).

    Parameters
    ----------
    scenario : Scenario
        The loop and its starting gains.
    gains : sequence of str, optional
        Names from ``visctrl.tuning.GAIN_GROUPS`` (``"kp"`` moves every joint's ``kp``)
        or single gains (``"kp_0"``); default every group the loop has
        (``k1, k0`` and, under the joint PD, ``kp, kv``).
    objective : {'ise', 'itae'}
        ``ise``: integral of ``|xs - xsd|^2`` (px^2 s); ``itae``: of
        ``t |xs - xsd|`` (px s^2).  Summed or maximised over the cameras.
    effort : float
        Weight on the integral of ``|tau|^2`` (dynamic) or ``|u|^2``
        (kinematic), added to each camera's objective.
    limits : mapping, optional
        ``{"tau": 200.0}``: bounds on the peaks, a number or one per joint
        (``visctrl.tuning.LIMIT_KINDS``); default ``visctrl.tuning.default_limits``.
    cameras : sequence, optional
        Scenario overrides (``visctrl.tuning.theta_cameras``, ``visctrl.tuning.random_cameras``),
        camera-key mappings or :class:`CameraSpec`; default the scenario's own.
    worst_case : bool
        Minimise the largest camera objective (an epigraph variable) instead of the sum.
    bounds : mapping
        ``{"kp": (100.0, 1e5)}``: bounds of a gain name (a group's bound applies
        to each of its joints); unset gains may move a factor ``span``
        either way from their start.
    span : float
        The default bound factor (> 1).
    """

    scenario: Scenario
    gains: tuple[str, ...] | None = None
    objective: str = "ise"
    effort: float = 0.0
    limits: Mapping[str, float | Sequence[float]] | None = None
    cameras: Sequence | None = None
    worst_case: bool = False
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    span: float = 100.0

    def __post_init__(self):
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"scenario: expected a Scenario, got {type(self.scenario).__name__}")
        if isinstance(self.cameras, Sequence) and not isinstance(self.cameras, (str, bytes)):
            # The count first: every camera is a scenario to check and a rollout to run.
            check_count("cameras", len(self.cameras), "max_cameras", "cameras", error=TuneError)
        if self.gains is None:
            labels = _loop_param_labels(self.scenario)
            present = [g for g in GAIN_GROUPS if _gain_label(labels, g, 0)]
            if not present:
                raise TuneError(
                    f"gains: the loop ({self.scenario.controller.law!r} law, "
                    f"{self.scenario.robot.model} arm) has none of the gains a tuning sets "
                    f"({', '.join(GAIN_GROUPS)})"
                )
            object.__setattr__(self, "gains", tuple(present))
        if isinstance(self.gains, str):
            object.__setattr__(self, "gains", tuple(g for g in self.gains.split(",") if g))
        object.__setattr__(self, "gains", tuple(str(g).strip() for g in self.gains))
        if not self.gains:
            raise TuneError("gains: name at least one gain")
        if self.objective not in OBJECTIVES:
            raise TuneError(
                f"objective: unknown {self.objective!r}; expected one of {', '.join(OBJECTIVES)}"
            )
        if not (isinstance(self.effort, (int, float)) and math.isfinite(self.effort)):
            raise TuneError(f"effort: expected a finite number >= 0, got {self.effort!r}")
        if self.effort < 0:
            raise TuneError(f"effort: must be >= 0, got {self.effort:g}")
        _gain_sized("effort", self.effort)
        if not (isinstance(self.span, (int, float)) and math.isfinite(self.span) and self.span > 1):
            raise TuneError(f"span: expected a finite number > 1, got {self.span!r}")
        _gain_sized("span", self.span)
        if not isinstance(self.worst_case, (bool, np.bool_)):
            raise TuneError(f"worst_case: expected True or False, got {self.worst_case!r}")
        if self.limits is None:
            object.__setattr__(self, "limits", default_limits(self.scenario))
        if not isinstance(self.limits, Mapping):
            raise TuneError("limits: expected a mapping such as {'tau': 200.0}")
        if not isinstance(self.bounds, Mapping):
            raise TuneError("bounds: expected a mapping such as {'kp': (100.0, 1e5)}")
        # Every name, limit and bound is checked here, against the loop.
        self.entries()
        self.limit_vectors()
        lo, hi = self.gain_bounds()
        outside = [e[0] for e, g, a, b in zip(self.entries(), self.start(), lo, hi, strict=True)
                   if not a <= g <= b]  # fmt: skip
        if outside:
            warnings.warn(
                f"bounds: the start of {', '.join(outside)} is outside its bounds; "
                f"the tuning starts from inside them, the given gains stay the 'before' run",
                stacklevel=3,
            )
        self.camera_scenarios()

    # -- gains
    def entries(self) -> list[tuple[str, str, str, int]]:
        """``(name, section, key, joint)`` of every tuned scalar gain, in order."""
        sc = self.scenario
        labels = _loop_param_labels(sc)
        out, seen = [], set()
        for name in self.gains:
            group, _, index = name.partition("_")
            if group not in GAIN_GROUPS or (index and not index.isdigit()):
                raise TuneError(
                    f"gains: unknown gain {name!r}; expected {', '.join(GAIN_GROUPS)} or one "
                    f"joint's, as kp_0"
                )
            section, key, _ = GAIN_GROUPS[group]
            values = getattr(getattr(sc, section), key)
            joints = range(len(values)) if not index else [int(index)]
            for j in joints:
                label = _gain_label(labels, group, j) if j < len(values) else None
                if label is None:
                    raise TuneError(
                        f"gains: {name!r} is not a gain of this scenario's loop "
                        f"(robot.model {sc.robot.model!r}, law {sc.controller.law!r})"
                    )
                if label in seen:
                    raise TuneError(f"gains: {label.split('.')[1]} is named twice")
                seen.add(label)
                out.append((f"{group}_{j}", section, key, j))
        return out

    def start(self) -> np.ndarray:
        """The starting value of every tuned gain."""
        return np.array([getattr(getattr(self.scenario, s), k)[j] for _, s, k, j in self.entries()])

    def gain_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of every tuned gain (all > 0: gains are tuned on a log scale)."""
        entries, g0 = self.entries(), self.start()
        # No further than a scenario takes them: the tuned scenario is one.
        lo, hi = g0 / self.span, np.minimum(g0 * self.span, _limits().max_gain)
        names = {e[0] for e in entries} | {e[0].split("_")[0] for e in entries}
        for name, pair in self.bounds.items():
            if name not in names:
                raise TuneError(f"bounds: {name!r} is not a tuned gain ({', '.join(self.gains)})")
            try:
                a, b = (float(v) for v in pair)
            except (TypeError, ValueError):
                raise TuneError(f"bounds.{name}: expected (lower, upper), got {pair!r}") from None
            if not (math.isfinite(a) and math.isfinite(b)):
                raise TuneError(f"bounds.{name}: must be finite, got ({a:g}, {b:g})")
            if a <= 0:
                raise TuneError(
                    f"bounds.{name}: lower bound must be > 0 (gains are tuned on a log scale), "
                    f"got {a:g}"
                )
            if a > b:
                raise TuneError(f"bounds.{name}: lower bound {a:g} above the upper {b:g}")
            _gain_sized(f"bounds.{name}", b)
            for i, e in enumerate(entries):
                if e[0] == name or e[0].split("_")[0] == name:
                    lo[i], hi[i] = a, b
        return lo, hi

    # -- limits
    def limit_vectors(self) -> dict[str, np.ndarray]:
        """Each limit as one bound per joint (``u``: one bound on the norm)."""
        sc, out = self.scenario, {}
        n = sc.arm.n
        for kind, value in self.limits.items():
            if kind not in LIMIT_KINDS:
                raise TuneError(
                    f"limits: unknown {kind!r}; expected one of {', '.join(LIMIT_KINDS)}"
                )
            if kind in ("tau", "dq") and sc.robot.model != "dynamic":
                raise TuneError(f"limits.{kind}: needs robot.model = 'dynamic'")
            size = 1 if kind in ("u", "err_final") else n
            vec = np.atleast_1d(np.asarray(value, dtype=object))
            if vec.size == 1:
                vec = np.repeat(vec, size)
            if vec.size != size:
                raise TuneError(f"limits.{kind}: expected 1 or {size} values, got {vec.size}")
            try:
                if any(isinstance(v, (str, bytes, bool, np.bool_)) for v in vec):
                    raise TypeError("not a number")
                vec = np.array([float(v) for v in vec])
            except (TypeError, ValueError):
                raise TuneError(f"limits.{kind}: expected numbers, got {value!r}") from None
            if not np.all(np.isfinite(vec)) or np.any(vec <= 0):
                raise TuneError(f"limits.{kind}: must be finite and > 0, got {value!r}")
            for v in vec:
                # Constrained through its square and scaled by it: a limit of
                # 1e300 or 1e-300 is no number in the NLP.
                _gain_sized(f"limits.{kind}", v, both_ways=True)
            out[kind] = vec
        return out

    # -- cameras
    def camera_scenarios(self) -> list[Scenario]:
        """The scenario at each camera of the set."""
        if self.cameras is None:
            return [self.scenario]
        if isinstance(self.cameras, (str, bytes)) or not isinstance(self.cameras, Sequence):
            raise TuneError("cameras: expected a list of cameras")
        if not self.cameras:
            raise TuneError("cameras: the set is empty")
        out = []
        for i, item in enumerate(self.cameras):
            override = _camera_override(item, i)
            try:
                out.append(self.scenario.replace(**override))
            except ScenarioError as err:
                raise TuneError(f"cameras[{i}]: {err}") from None
        return out

    def with_gains(self, values: np.ndarray, scenario: Scenario | None = None) -> Scenario:
        """``scenario`` (default the problem's) with the tuned gains set to ``values``."""
        sc = self.scenario if scenario is None else scenario
        changes: dict[str, dict[str, list]] = {}
        for (_, section, key, j), v in zip(self.entries(), values, strict=True):
            current = changes.setdefault(section, {}).setdefault(
                key, list(getattr(getattr(sc, section), key))
            )
            current[j] = float(v)
        return sc.replace(**{s: {k: tuple(v) for k, v in kv.items()} for s, kv in changes.items()})


def _gain_sized(key: str, value: float, *, both_ways: bool = False) -> None:
    """Refuse ``value`` beyond ``limits().max_gain`` (and below its inverse, ``both_ways``)."""
    bound = _limits().max_gain
    if value > bound or (both_ways and value < 1.0 / bound):
        span = f"outside [{1.0 / bound:g}, {bound:g}]" if both_ways else f"beyond {bound:g}"
        raise TuneError(f"{key}: {value:g} is {span} ({limit_hint('max_gain')})")


def _gain_label(labels: Sequence[str], group: str, joint: int) -> str | None:
    """The loop's parameter label of a gain, or ``None`` if the loop has none.

    A sampled loop fuses the joint PD into its arm's frame map, whose
    parameters carry the arm's name.
    """
    prefix = GAIN_GROUPS[group][2]
    for label in (f"{prefix}{joint}", f"arm.{prefix.split('.', 1)[1]}{joint}"):
        if label in labels:
            return label
    return None


def _loop_param_labels(scenario: Scenario) -> tuple[str, ...]:
    # ``system.param`` of the loop's runtime parameters (the loop is built once
    # per structure and kept).
    return compiled_for(scenario, jit=False).param_labels


# ----------------------------------------------------------------------------- options
#: The counts of :class:`TuneOptions`: the least of each, the limit that bounds it, what it counts.
_OPTION_COUNTS = {
    "max_iter": (1, "max_iterations", "iterations"),
    "max_evals": (1, "max_iterations", "evaluations"),
    "recheck_rounds": (0, "max_iterations", "rounds"),
    "grid_points": (1, "max_grid_points", "points a gain"),
}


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
    baselines : bool
        Also run the coarse grid and the derivative-free optimiser.
    grid_points : int
        Points per tuned gain name of the coarse grid (log-spaced over its
        bounds); the grid, ``grid_points`` to the power of the names, has at
        most ``limits().max_grid_points``.
    derivative_free : {'Nelder-Mead', 'Powell'}
        SciPy method of the derivative-free baseline.
    max_evals : int
        Objective evaluations the derivative-free baseline may spend.
    penalty : float
        Weight of the summed (scaled) limit violations in its objective.
    jit : bool, optional
        Compile the rollout and its Jacobian with the system C compiler
        (default: when one is found).
    """

    max_iter: int = 300
    tol: float = 1e-6
    max_step: float = 0.01
    growth: float = 1.15
    recheck_rounds: int = 2
    recheck_tol: float = 0.005
    baselines: bool = True
    grid_points: int = 5
    derivative_free: str = "Nelder-Mead"
    max_evals: int = 3000
    penalty: float = 100.0
    jit: bool | None = None

    def __post_init__(self):
        for key, (low, name, what) in _OPTION_COUNTS.items():
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise TuneError(f"{key}: expected an integer >= {low}, got {v!r}")
            object.__setattr__(self, key, check_count(key, v, name, what, error=TuneError))
        for key in ("tol", "max_step", "recheck_tol", "penalty"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise TuneError(f"{key}: expected a finite number > 0, got {v!r}")
        if not (isinstance(self.growth, (int, float)) and 1 < self.growth <= 4):
            raise TuneError(f"growth: expected a number in (1, 4], got {self.growth!r}")
        if self.derivative_free not in ("Nelder-Mead", "Powell"):
            raise TuneError(
                f"derivative_free: expected 'Nelder-Mead' or 'Powell', got {self.derivative_free!r}"
            )

    def check(self, problem: TuneProblem) -> None:
        """Refuse options that ``problem`` makes too large, before anything is built.

        Raises
        ------
        TuneError
            Naming ``grid_points`` if the baselines' coarse grid, ``grid_points``
            to the power of the tuned gain names, has more than
            ``limits().max_grid_points`` points (each a rollout at every camera).
        """
        if self.baselines:
            names, k = len(problem.gains), self.grid_points
            advice = f"{k} points a gain, {names} gains; tune fewer gains or skip the baselines"
            points = "points in the coarse grid"
            check_count("grid_points", k**names, "max_grid_points", points, advice, error=TuneError)


# ----------------------------------------------------------------------------- result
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
        ``ipopt``, ``grid`` and the derivative-free method: objective (on the
        tuning grid), feasibility, loop evaluations and wall time.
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
    limits : dict
        Each limit, one bound per joint (``u``, ``err_final``: one).
    signals : dict
        The full-resolution signals of every camera, ``before`` and ``after``.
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
    limits: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict, repr=False)

    def to_dict(self) -> dict:
        """As written to ``tune.json``."""
        return {
            "status": self.status,
            "success": self.success,
            "feasible": self.feasible,
            "interrupted": self.interrupted,
            "iterations": self.iterations,
            "wall_s": self.wall_s,
            "gains": self.gains,
            "start": self.start,
            "limits": {k: list(v) for k, v in self.limits.items()},
            "before": self.before,
            "after": self.after,
            "baselines": self.baselines,
            "rounds": self.rounds,
            "history": self.history,
        }


# ----------------------------------------------------------------------------- grid
def tuning_grid(scenario: Scenario, max_step: float, growth: float) -> np.ndarray:
    """Times of the tuning rollout: geometric steps from each switch time, capped at ``max_step``.

    After a switch (the identifier's ``t0`` and ``t0 + delta``, and the start)
    the loop's derivatives scale with the inverse of the time since it, so the
    steps start at the compiled back end's refined step and grow by ``growth``;
    every switch time is a grid point.

    Examples
    --------
    >>> import visctrl
    >>> t = tuning_grid(visctrl.Scenario.paper(), 0.01, 1.15)
    >>> bool(np.isclose(t, 0.003).any()), float(t[-1])
    (True, 6.0)
    """
    sim, idn = scenario.simulation, scenario.identifier
    h0 = sim.dt / ((sim.substeps or 1) * REFINE)
    marks = sorted({0.0, idn.t0, idn.t0 + idn.delta, sim.duration})
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise TuneError(f"max_step: expected a finite number > 0, got {max_step!r}")
    if not (isinstance(growth, (int, float)) and 1 < growth <= 4):
        raise TuneError(f"growth: expected a number in (1, 4], got {growth!r}")
    # Counted before the grid is built (a step far below the run's length would never end).
    count = sum(
        _grid_steps(b - a, h0, growth, max_step) for a, b in zip(marks[:-1], marks[1:], strict=True)
    )
    advice = f"{sim.duration:g} s in steps of at most {max_step:g} s; lengthen max_step"
    check_count(
        "max_step", count, "max_steps", "points in the tuning grid", advice, error=TuneError
    )
    times = [0.0]
    for a, b in zip(marks[:-1], marks[1:], strict=True):
        steps, h, total = [], h0, 0.0
        while total < (b - a) * (1 - 1e-12):
            steps.append(h)
            total += h
            h = min(h * growth, max_step)
        steps = np.asarray(steps) * ((b - a) / total)  # land on b
        times.extend(a + np.cumsum(steps))
        times[-1] = b
    return np.asarray(times)


def _grid_steps(length: float, h0: float, growth: float, max_step: float) -> float:
    """How many steps of :func:`tuning_grid` cover ``length`` (an upper bound by one, closed form).

    The steps start at ``h0`` and grow by ``growth`` up to ``max_step``.
    """
    log_g = math.log(growth)
    ramp = max(0.0, math.log(max_step / h0) / log_g)  # steps before the cap
    covered = h0 * math.expm1(ramp * log_g) / (growth - 1.0)
    if covered >= length:
        return math.log1p(length * (growth - 1.0) / h0) / log_g + 1.0
    return ramp + (length - covered) / max_step + 1.0


def _trapezoid(t):
    h = np.diff(t)
    w = np.zeros(t.size)
    w[:-1] += h / 2
    w[1:] += h / 2
    return w


def _integrand(objective: str, t, e2, effort2, weight: float):
    """The objective's integrand from the squared error and effort norms (NumPy or CasADi)."""
    core = e2 if objective == "ise" else t * (e2 + ITAE_EPS**2) ** 0.5
    return core + weight * effort2 if weight else core


# ----------------------------------------------------------------------------- the tuner
class GainTuner:
    """The NLP of a :class:`TuneProblem`, and its solution with IPOPT.

    Parameters
    ----------
    problem : TuneProblem
        What is tuned.
    options : TuneOptions, optional
        How (default ``TuneOptions()``).  The rollout is built (and compiled,
        or loaded from the cache) here; :meth:`solve` runs IPOPT.

    Attributes
    ----------
    problem : TuneProblem
    options : TuneOptions
    compiled : CompiledLoop
        The loop whose step map the rollout accumulates.
    time : ndarray
        The tuning grid.
    names : list of str
        The tuned scalar gains.
    evaluate : casadi.Function
        ``gains (ng) -> (J (1 x cams), Z)``: each camera's objective and the
        path signals (rows ``rows``, columns the samples of each camera).
    clamp_left_out : bool
        Whether the rollout leaves out the arm's own ``robot.tau_max``: it
        does when the torque limit is at or below it at every joint, where no
        point that meets the limits reaches the clamp.  The full-resolution
        checks (``before``, ``after``) run the arm with it.
    """

    def __init__(self, problem: TuneProblem, options: TuneOptions | None = None):
        built = _time.perf_counter()
        self.problem = problem
        if options is not None and not isinstance(options, TuneOptions):
            raise TypeError(
                f"options: expected a TuneOptions, got {type(options).__name__} "
                f"(TuneOptions(**options) for a dict)"
            )
        self.options = TuneOptions() if options is None else options
        self.options.check(problem)
        self.sampled = problem.scenario.camera.sampled
        cams = problem.camera_scenarios()
        if self.sampled:
            # The arm's RK4 sub-steps are part of a sampled loop's frame map:
            # one count for every camera (the largest any needs at the start).
            sub = problem.scenario.simulation.substeps
            if sub is None:
                sub = max(frame_substeps(c) for c in [problem.scenario, *cams])
            settings = {"backend": "compiled", "substeps": sub}
        else:
            settings = {"backend": "compiled", "substeps": None}
        self.limits = problem.limit_vectors()
        # The full-resolution checks run the arm as given; the tuning's rollout
        # leaves out a torque clamp that no point meeting the limits reaches.
        # Without it the optimiser sees the command's smooth dependence on the
        # gains, rather than a clamped arm that may run into a singular
        # configuration far outside the limits.
        own = problem.scenario.robot.tau_max
        unclamped = own is not None and "tau" in self.limits
        unclamped = unclamped and bool(np.all(self.limits["tau"] <= np.asarray(own)))
        self.clamp_left_out = unclamped
        rollout = {"simulation": settings, **({"robot": {"tau_max": None}} if unclamped else {})}
        sc = problem.scenario.replace(**rollout)
        self.compiled: CompiledLoop = compiled_for(sc, jit=False)
        self.checked = [c.replace(simulation=settings) for c in cams]
        self.cameras = [c.replace(**rollout) for c in cams]
        for c in self.cameras:
            c.require_step_grid()
        entries = problem.entries()
        self.names = [e[0] for e in entries]
        labels = self.compiled.param_labels
        self.index = [labels.index(_gain_label(labels, e[0].split("_")[0], e[3])) for e in entries]
        self.g0 = problem.start()
        self.lower, self.upper = problem.gain_bounds()
        vectors = [scenario_vectors(self.compiled, c) for c in self.cameras]
        self.X0 = np.column_stack([v[0] for v in vectors])
        self.P = np.column_stack([v[1] for v in vectors])
        if self.sampled:
            # The frame grid, each camera's own noise and lost frames (drawn from
            # its camera.seed, as every back end draws them), and no rounding:
            # whole-pixel rounding is piecewise constant, its derivative zero
            # almost everywhere; the full-resolution check rounds.
            self.max_step = sc.camera.frame_period
            self.time = sc.simulation.time
            self.W = np.stack([camera_inputs(c.camera, self.time.size) for c in self.cameras], 1)
            if "camera.quantize" in labels:
                self.P[labels.index("camera.quantize"), :] = 0.0
        else:
            rate = max(
                self.compiled.fusion.fastest_rate(0.0, self.X0[:, i], None, self.P[:, i])
                for i in range(self.X0.shape[1])
            )
            cap = _STEP_MARGIN * RK4_STABILITY / rate if rate > 0 else math.inf
            self.max_step = min(self.options.max_step, cap)
            try:
                self.time = tuning_grid(sc, self.max_step, self.options.growth)
            except TuneError as err:
                if cap >= self.options.max_step:
                    raise
                raise TuneError(
                    f"{err} (the loop's fastest mode, {rate:.3g} 1/s, caps the step at "
                    f"{cap:.3g} s: lower the gains)"
                ) from None
            self.W = np.zeros((self.compiled.fusion.nw, len(self.cameras), self.time.size))
        self.evaluations = {"rollouts": 0, "derivatives": 0}
        self._build()
        #: Seconds spent building the rollout (compiling it or loading it from the cache).
        self.build_s = _time.perf_counter() - built

    # -- the rollout
    def _rows(self):
        out = self.compiled.output_labels
        r = {n: i for i, n in enumerate(out)}
        n = self.problem.scenario.arm.n
        rows = []  # (kind, joint or None, how the raw rows make it)
        for kind in self.limits:
            if kind == "u":
                rows.append(("u", 0, (r["u[0]"], r["u[1]"])))
            elif kind == "err_final":
                rows.append((kind, 0, ()))
            else:
                rows += [(kind, j, (r[f"{kind}[{j}]"],)) for j in range(n)]
        return r, rows

    def _build(self):
        self._sens = None
        comp = self.compiled
        f = comp.fusion
        # The step map: RK4 over the fused right-hand side for a continuous loop,
        # the fused frame map for a sampled one (same signature; h the frame period).
        step, probe = comp._step(), comp._probe()
        t = self.time
        N = t.size - 1
        ng, nc = len(self.index), self.X0.shape[1]
        r, rows = self._rows()
        self.rows = rows
        used = self._used_outputs(r)
        post = self._post(r, used, N, probe.size1_out(1))
        g = ca.MX.sym("g", ng)
        x0 = ca.MX.sym("x0", f.nx)
        p = ca.MX.sym("p", comp.p0.size)
        T = ca.MX.sym("T", 1, N + 1)
        sel = np.zeros((comp.p0.size, ng))
        sel[self.index, np.arange(ng)] = 1.0
        keep = np.ones(comp.p0.size)
        keep[self.index] = 0.0
        pg = p * ca.DM(keep) + ca.mtimes(ca.DM(sel), g)
        H = T[:, 1:] - T[:, :-1]
        acc = step.mapaccum("tune_steps", N)
        # The external inputs at the samples (a sampled camera's noise and lost
        # frames; zero otherwise): step j holds column j, its end sees j + 1.
        Wx = ca.MX.sym("Wx", f.nw, N + 1)
        _, Y, C, S = acc(x0, T[:, :-1], H, Wx[:, :-1], Wx[:, 1:], ca.repmat(pg, 1, N))
        y0, c0, s0 = probe(T[0, 0], H[0, 0], x0, Wx[:, 0], pg)
        Y, C, S = ca.horzcat(y0, Y), ca.horzcat(c0, C), ca.horzcat(s0, S)
        W = ca.MX.sym("W", N + 1)  # trapezoid weights, an input like the grid
        J, Zm = post(Y[used, :], C, S, T, W)
        self.n_checks = C.shape[0]
        self.nz = Zm.shape[0]
        one = ca.Function("tune_rollout_one", [g, x0, p, Wx, T, W], [J, Zm])
        mapped = one.map(nc, "serial")
        gs = ca.MX.sym("g", ng)
        Xs, Ps = ca.MX.sym("X0", f.nx, nc), ca.MX.sym("P", comp.p0.size, nc)
        Us = ca.MX.sym("U", f.nw, nc * (N + 1))
        Ts, Ws = ca.MX.sym("T", 1, N + 1), ca.MX.sym("W", N + 1)
        Jc, Zc = mapped(gs, Xs, Ps, Us, Ts, Ws)
        fn = ca.Function(
            f"tune_{comp.name}_{nc}x{N}", [gs, Xs, Ps, Us, Ts, Ws], [Jc, Zc],
            ["g", "X0", "P", "U", "T", "W"], ["J", "Z"],
        )  # fmt: skip
        self._raw = fn
        # What the Jacobian's one pass is built from (the step maps, not built again).
        self._parts = (step, probe, post, sel, keep, used)
        U = self.W.reshape(f.nw, nc * (N + 1))  # camera by camera, as map lays them out
        self._data = [ca.DM(self.X0), ca.DM(self.P), ca.DM(U), ca.DM(t).T, ca.DM(_trapezoid(t))]
        self._fn, self._oracle = self._compiled(fn)
        gsym = ca.MX.sym("gains", ng)
        Jo, Zo = self._fn(gsym, *self._data)
        self.evaluate = ca.Function("tune_evaluate", [gsym], [Jo, Zo], ["gains"], ["J", "Z"])

    def _effort_outputs(self, r: dict) -> list[str]:
        # The effort's signals: the torque on a dynamic arm, the command on a kinematic one.
        if not self.problem.effort:
            return []
        kind = "tau" if "tau[0]" in r else "u"
        return [k for k in r if k.startswith(kind + "[")]

    def _used_outputs(self, r: dict) -> list[int]:
        # The loop outputs the objective and the limits read, in output order.
        names = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", *self._effort_outputs(r)]
        rows = [i for _, _, raw in self.rows for i in raw]
        return sorted({r[n] for n in names} | set(rows))

    def _post(self, r: dict, used: list[int], N: int, nchk: int) -> ca.Function:
        """``(Y, C, S, T, W) -> (J, Z)``: one camera's objective and path signals.

        ``Y`` holds the ``used`` loop outputs at the samples, ``C`` and ``S``
        the blocks' checks and signed measures, ``T`` the grid and ``W`` its
        trapezoid weights.
        """
        prob = self.problem
        at = {k: used.index(i) for k, i in r.items() if i in used}
        Y = ca.MX.sym("Y", len(used), N + 1)
        C, S = ca.MX.sym("C", nchk, N + 1), ca.MX.sym("S", nchk, N + 1)
        T, W = ca.MX.sym("T", 1, N + 1), ca.MX.sym("W", N + 1)
        e2 = (Y[at["xs[0]"], :] - Y[at["xsd[0]"], :]) ** 2
        e2 += (Y[at["xs[1]"], :] - Y[at["xsd[1]"], :]) ** 2
        effort = sum(Y[at[k], :] ** 2 for k in self._effort_outputs(r)) if prob.effort else 0
        J = ca.mtimes(_integrand(prob.objective, T, e2, effort, prob.effort), W)
        Z = []
        for kind, _, raw in self.rows:
            if kind == "err_final":
                Z.append(e2)
            elif kind == "u":
                Z.append(Y[used.index(raw[0]), :] ** 2 + Y[used.index(raw[1]), :] ** 2)
            else:
                Z.append(Y[used.index(raw[0]), :])
        Z += [C, S] if nchk else []
        Zm = ca.vertcat(*Z) if Z else ca.MX(0, N + 1)
        return ca.Function(
            "tune_post", [Y, C, S, T, W], [J, Zm], ["Y", "C", "S", "T", "W"], ["J", "Z"]
        )

    def _sensitivities(self) -> ca.Function:
        """``(g, X0, P, U, T, W) -> (J, Z, dJ, dZ)``: the rollout and its derivative in the gains.

        One pass over the grid that carries the state's sensitivity to the
        gains (``nx`` by ``ng``) beside the state: each step's forward
        derivative in the state and the gains only, so that nothing that
        depends on time, the inputs or the other parameters alone is
        differentiated, and the step is evaluated once, not again under a
        forward derivative of the whole ``mapaccum``.  ``J`` and ``Z`` are the
        rollout's outputs (bit for bit those of the plain rollout); ``dJ``
        (``cams x ng``) and ``dZ`` (``Z.numel() x ng``) their Jacobians, rows
        in the order of ``vec(J)`` and ``vec(Z)``.  Built once, and shared by
        the rollout's ``jac_`` function and the NLP's, so that compiled code
        holds one copy.
        """
        if self._sens is not None:
            return self._sens
        comp, fn = self.compiled, self._raw
        f = comp.fusion
        step, probe, post, sel, keep, used = self._parts
        nx, nw, npar, ng = f.nx, f.nw, comp.p0.size, len(self.index)
        N, nc, nchk = self.time.size - 1, self.X0.shape[1], self.n_checks
        ne = len(used) + 2 * nchk
        # One step and the outputs at its end, with their sensitivities.
        t, h, w, wn = ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("w", nw), ca.SX.sym("wn", nw)
        p, g = ca.SX.sym("p", npar), ca.SX.sym("g", ng)
        x, Sx = ca.SX.sym("x", nx), ca.SX.sym("Sx", nx, ng)
        pg = p * ca.DM(keep) + ca.mtimes(ca.DM(sel), g)
        xn, y, c, s = step(x, t, h, w, wn, pg)
        E = ca.vertcat(xn, y[used], c, s)
        dE = ca.jtimes(E, ca.vertcat(x, g), ca.vertcat(Sx, ca.DM.eye(ng)))
        sens_step = ca.Function(
            "tune_sens_step", [ca.vertcat(x, ca.vec(Sx)), t, h, w, wn, p, g],
            [ca.vertcat(xn, ca.vec(dE[:nx, :])), ca.vertcat(E[nx:], ca.vec(dE[nx:, :]))],
        )  # fmt: skip
        # The outputs at the start, where the state is the camera's (no gain in it).
        x = ca.SX.sym("x", nx)
        y, c, s = probe(t, h, x, w, pg)
        E = ca.vertcat(y[used], c, s)
        dE = ca.jtimes(E, g, ca.DM.eye(ng))
        sens_probe = ca.Function("tune_sens_probe", [t, h, x, w, p, g], [ca.vertcat(E, ca.vec(dE))])

        g, x0, p = ca.MX.sym("g", ng), ca.MX.sym("x0", nx), ca.MX.sym("p", npar)
        T, Wx, W = ca.MX.sym("T", 1, N + 1), ca.MX.sym("Wx", nw, N + 1), ca.MX.sym("W", N + 1)
        H = T[:, 1:] - T[:, :-1]
        acc = sens_step.mapaccum("tune_sens_steps", N)
        xa0 = ca.vertcat(x0, ca.DM.zeros(nx * ng))
        _, O = acc(xa0, T[:, :-1], H, Wx[:, :-1], Wx[:, 1:], ca.repmat(p, 1, N), ca.repmat(g, 1, N))
        O = ca.horzcat(sens_probe(T[0, 0], H[0, 0], x0, Wx[:, 0], p, g), O)
        nu = len(used)
        parts = [(0, nu), (nu, nu + nchk), (nu + nchk, ne)]  # Y, C, S
        nominal = [O[a:b, :] for a, b in parts]
        seeds = [
            ca.horzcat(*[O[ne * (1 + j) + a : ne * (1 + j) + b, :] for j in range(ng)])
            for a, b in parts
        ]
        J, Z = post(*nominal, T, W)
        dJ, dZ = post.forward(ng)(
            *nominal, T, W, J, Z, *seeds, ca.MX(1, (N + 1) * ng), ca.MX(N + 1, ng)
        )
        m = N + 1
        dZ = ca.horzcat(*[ca.vec(dZ[:, j * m : (j + 1) * m]) for j in range(ng)])
        one = ca.Function("tune_sens_one", [g, x0, p, Wx, T, W], [J, Z, dJ, dZ])
        ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        Jc, Zc, dJc, dZc = one.map(nc, "serial")(*ins)
        # Camera by camera, as the rollout's outputs lay them out.
        dJc = ca.reshape(dJc, ng, nc).T
        dZc = ca.vertcat(*[dZc[:, k * ng : (k + 1) * ng] for k in range(nc)])
        names = [fn.name_in(i) for i in range(fn.n_in())]
        self._sens = ca.Function(
            f"sens_{fn.name()}", ins, [Jc, Zc, dJc, dZc], names, ["J", "Z", "dJ", "dZ"]
        )
        return self._sens

    def _gain_jacobian(self) -> ca.Function:
        """``jac_NAME`` of the rollout in CasADi's layout, exact in the gains.

        The other inputs (cameras, grid, weights) are data of the problem, never
        differentiated: their blocks are structurally zero.  The gains' block
        is :meth:`_sensitivities`'.
        """
        fn = self._raw
        ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        outs = [ca.MX.sym(f"out_{fn.name_out(j)}", fn.sparsity_out(j)) for j in range(fn.n_out())]
        gains = self._sensitivities()(*ins)[2:]
        blocks, names = [], []
        for j, d in enumerate(gains):
            for i, x in enumerate(ins):
                blocks.append(d if i == 0 else ca.MX(fn.sparsity_out(j).numel(), x.numel()))
                names.append(f"jac_{fn.name_out(j)}_{fn.name_in(i)}")
        in_names = [fn.name_in(i) for i in range(fn.n_in())] + [
            f"out_{fn.name_out(j)}" for j in range(fn.n_out())
        ]
        return ca.Function(f"jac_{fn.name()}", ins + outs, blocks, in_names, names)

    def _compiled(self, fn: ca.Function) -> tuple[ca.Function, ca.Function | None]:
        """The rollout compiled with its Jacobian, and the NLP's oracle from the same object.

        The oracle (``None`` in CasADi's virtual machine) is :meth:`_nlp_functions`'.
        """
        use = self.options.jit
        if use is None:
            use = jit.compiler() is not None
            if not use:
                warnings.warn(
                    "no C compiler found: the tuning rollout runs in CasADi's virtual machine",
                    RuntimeWarning,
                    stacklevel=3,
                )
        if not use:
            return fn, None
        nlp = self._nlp_functions()
        # -O1: -O2 and -O3 ran the Jacobian no faster and compile longer.
        loaded, done = jit.compiled_or_virtual(
            fn, stacklevel=3, extra=(self._gain_jacobian(), *nlp), flags=("-O1",), load=("nlp",)
        )
        return (loaded[0], loaded[1]) if done else (fn, None)

    # -- the compiled NLP
    def _nlp_functions(self) -> list[ca.Function]:
        """The NLP as IPOPT's CasADi interface asks for it, for the compiled object.

        ``nlp``, ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g`` and
        ``nlp_grad`` of ``(x, p)``: ``x`` the NLP's variables, ``p`` the
        rollout's data and :meth:`_nlp_setup`'s numbers (:meth:`_nlp_parameters`),
        so that one compiled object serves every round and start.  They
        compute what CasADi derives from :meth:`nlp`, bit for bit, but
        ``nlp_jac_g`` takes the constraints and their Jacobian from one pass of
        :meth:`_sensitivities` and scales them in compiled code, where CasADi's
        Jacobian of :meth:`nlp` runs the rollout again for its values and
        scales and copies the Jacobian's entries in its virtual machine
        (181,497 of them, a fifth of each call, on the paper's case).  ``nlp_grad``
        (which CasADi calls for the parameters' multipliers, switched off in
        :meth:`_round`) takes the rollout's data as constants, as the rollout's
        Jacobian does.
        """
        fn, sens = self._raw, self._sensitivities()
        ng, nc = len(self.index), len(self.cameras)
        data = [fn.sparsity_in(i) for i in range(1, fn.n_in())]
        samples = self.time.size
        sizes = [sp.numel() for sp in data]
        sizes += [1, 1, 1, len(self.rows), len(self.rows), len(self.rows)]
        sizes += [nc * samples] * (2 * self.n_checks)
        x = ca.MX.sym("x", ng + 1)
        p = ca.MX.sym("p", sum(sizes))
        cuts = np.cumsum([0, *sizes]).tolist()
        parts = [p[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        args = [
            ca.reshape(v, sp.size1(), sp.size2())
            for v, sp in zip(parts[: len(data)], data, strict=True)
        ]
        rest = parts[len(data) :]
        m = self.n_checks
        consts = {
            "fscale": rest[0],
            "rfscale": rest[1],
            "guard": rest[2],
            "peak": rest[3],
            "lim": [rest[4][i] for i in range(len(self.rows))],
            "rlim": [rest[5][i] for i in range(len(self.rows))],
            "check_w": rest[6 : 6 + m],
            "sign_w": rest[6 + m :],
        }
        # The constraints from the rollout's outputs, as a function of them.
        Js = ca.MX.sym("J", fn.sparsity_out(0))
        Zs = ca.MX.sym("Z", fn.sparsity_out(1))
        gfun = ca.Function("tune_nlp_constraints", [Js, Zs, x, p],
                           [self._constraints(Js, Zs, x, consts)])  # fmt: skip
        e = ca.exp(x[:ng])
        f, grad_f = x[ng], ca.DM(np.eye(ng + 1)[ng])
        J, Z = fn(e, *args)
        g = gfun(J, Z, x, p)
        J, Z, dJ, dZ = sens(e, *args)
        gs = gfun(J, Z, x, p)
        de = ca.diag(e)
        jac = self._constraint_jacobian(ca.mtimes(dJ, de), ca.mtimes(dZ, de), consts)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        # The data's part of the gradient in p is zero, as in the rollout's Jacobian.
        adj_p = gfun.reverse(1)(J, Z, x, p, gs, lam_g)[3]
        grad_x = ca.mtimes(jac.T, lam_g) + lam_f * grad_f
        xp, names = [x, p], ["x", "p"]
        return [
            ca.Function("nlp", xp, [f, g], names, ["f", "g"]),
            ca.Function("nlp_f", xp, [f], names, ["f"]),
            ca.Function("nlp_g", xp, [g], names, ["g"]),
            ca.Function("nlp_grad_f", xp, [f, grad_f], names, ["f", "grad_f_x"]),
            ca.Function("nlp_jac_g", xp, [gs, jac], names, ["g", "jac_g_x"]),
            ca.Function(
                "nlp_grad",
                [*xp, lam_f, lam_g],
                [f, gs, grad_x, adj_p],
                [*names, "lam_f", "lam_g"],
                ["f", "g", "grad_gamma_x", "grad_gamma_p"],
            ),  # fmt: skip
        ]

    def _nlp_parameters(self, consts: dict) -> np.ndarray:
        """The compiled NLP's ``p``: the rollout's data, then :meth:`_nlp_setup`'s numbers."""
        parts = [np.asarray(ca.vec(d)).ravel() for d in self._data]
        parts += [[consts["fscale"]], [consts["rfscale"]], [consts["guard"]], consts["peak"]]
        parts += [consts["lim"], consts["rlim"]]
        parts += [*consts["check_w"], *consts["sign_w"]]
        return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])

    def tuned_scenario(self, gains: np.ndarray, feasible: bool = True) -> Scenario:
        """The problem's scenario with ``gains``, as ``tuned.toml`` holds it.

        With a torque limit, no ``robot.tau_max`` of its own and ``gains``
        that meet the limits (``feasible``), it also gets ``tau_max`` at the
        limit, so that it runs as an arm whose drives saturate there.  Gains
        that break the limits are left unsaturated: the run is then the one
        the result's ``after`` describes, not another one that clips it.
        """
        tuned = self.problem.with_gains(gains)
        if feasible and "tau" in self.limits and tuned.robot.tau_max is None:
            tuned = tuned.replace(robot={"tau_max": tuple(map(float, self.limits["tau"]))})
        return tuned

    # -- numbers at a point
    def values(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each camera's objective (on the tuning grid) and the path signals at ``gains``."""
        self.evaluations["rollouts"] += len(self.cameras)
        J, Z = self.evaluate(np.asarray(gains, dtype=float))
        return np.array(J).ravel(), np.array(Z)

    def peaks(self, Z: np.ndarray) -> dict[str, np.ndarray]:
        """Peak of each limited signal: ``{kind: array (joints, cameras)}``."""
        nc = len(self.cameras)
        Z = Z.reshape(self.nz, nc, -1)
        out: dict[str, list] = {}
        for i, (kind, _, _) in enumerate(self.rows):
            v = np.abs(Z[i][:, -1:] if kind == "err_final" else Z[i]).max(axis=1)
            out.setdefault(kind, []).append(np.sqrt(v) if kind in _SQUARED else v)
        return {k: np.array(v) for k, v in out.items()}

    def violation(self, Z: np.ndarray, scale: dict | None = None) -> float:
        """Largest relative excess over a limit, or over a check's bound, at any sample.

        In each limited quantity's own units (the command's norm and the final
        error, not their squares): 1 is twice the limit.
        """
        cons = self._constraint_values(Z, scale)
        return float(max(0.0, np.max(cons - 1.0), -np.min(self._check_values(Z)), 0.0))

    def _constraint_values(self, Z, scale=None):
        nc = len(self.cameras)
        Z = Z.reshape(self.nz, nc, -1)
        vals = []
        for i, (kind, j, _) in enumerate(self.rows):
            lim = self.limits[kind][j] * (1.0 if scale is None else scale[kind])
            z = np.abs(Z[i][:, -1:] if kind == "err_final" else Z[i])
            vals.append(((np.sqrt(z) if kind in _SQUARED else z) / lim).ravel())
        return np.concatenate(vals) if vals else np.zeros(1)

    def _check_values(self, Z):
        nc = len(self.cameras)
        Z = Z.reshape(self.nz, nc, -1)
        k, m = len(self.rows), self.n_checks
        if not m:
            return np.zeros(1)
        C, S = Z[k : k + m], Z[k + m : k + 2 * m]
        sign = np.sign(S[:, :, :1])
        return np.concatenate([C.ravel(), (S * sign).ravel()])

    # -- the NLP
    def nlp(self, scale: dict | None = None) -> tuple[dict, dict, float]:
        """The NLP in the log-gains (and an epigraph variable), its bounds and objective scale.

        Objective: the camera objectives' sum (or worst case) divided by its
        value at the start.  Constraints: each limited signal at every sample
        over its limit (``u``: its squared norm over the squared limit) in
        ``[-1, 1]``, each block check at every sample over its size at the start
        ``>= 0``, and ``det J`` keeping its sign at every sample.

        With a compiler IPOPT solves its compiled form, which gives the same
        numbers faster (compiled into the rollout's object).
        """
        consts, bounds, fscale = self._nlp_setup(scale)
        ng = len(self.index)
        y = ca.MX.sym("y", ng + 1)
        Jc, Zc = self.evaluate(ca.exp(y[:ng]))
        return {"x": y, "f": y[ng], "g": self._constraints(Jc, Zc, y, consts)}, bounds, fscale

    def _nlp_setup(self, scale: dict | None) -> tuple[dict, dict, float]:
        """The NLP's numbers (limits, scales, the runaway guard), its bounds and objective scale.

        The numbers are those :meth:`_constraints` and
        :meth:`_constraint_jacobian` read, each a float or a vector:
        ``fscale``, ``guard`` (the runaway threshold), ``peak`` (each limited
        row's limit, squared for a squared row, unscaled), ``lim`` (each limit
        row's divisor this round), ``check_w``, ``sign_w`` (each check's rows'
        weights), and the reciprocals ``rfscale`` and ``rlim``.
        """
        prob, nc = self.problem, len(self.cameras)
        J0, Z0 = self.values(self.g0)
        self.J_start, self.Z_start = J0, Z0
        if not np.all(np.isfinite(J0)) or not np.all(np.isfinite(Z0)):
            raise TuneError(
                "scenario: the loop does not run at the starting gains on the tuning grid "
                "(non-finite values); start from gains that run"
            )
        consts: dict = {"peak": self._row_scale(), "guard": math.inf}
        peak_rows = [i for i, (kind, _, _) in enumerate(self.rows) if kind != "err_final"]
        if peak_rows:
            Z0r = np.abs(Z0.reshape(self.nz, -1))
            start_size = max(self._over(Z0r[i].max(), i, consts["peak"]) for i in peak_rows)
            consts["guard"] = _RUNAWAY * max(1.0, start_size)
        fscale = self.objective_value(J0)
        fscale = fscale if fscale > 0 else 1.0
        consts["fscale"] = fscale
        consts["rfscale"] = 1.0 / fscale
        n_epi = nc if prob.worst_case else 1
        lbg, ubg = [-np.inf * np.ones(n_epi)], [np.zeros(n_epi)]
        squared = []  # per limit row: constrained by its square (the command, the final error)
        consts["lim"], consts["rlim"] = [], []
        samples = Z0.size // (self.nz * nc)
        for kind, j, _ in self.rows:
            lim = self.limits[kind][j] * (1.0 if scale is None else scale[kind])
            n_rows = nc if kind == "err_final" else nc * samples
            consts["lim"].append(lim**2 if kind in _SQUARED else lim)
            consts["rlim"].append(1.0 / consts["lim"][-1])
            lbg.append(-np.inf * np.ones(n_rows) if kind in _SQUARED else -np.ones(n_rows))
            ubg.append(np.ones(n_rows))
            squared.append(np.full(n_rows, kind in _SQUARED))
        k, m = len(self.rows), self.n_checks
        consts["check_w"], consts["sign_w"] = [], []
        Z0r = Z0.reshape(self.nz, nc, -1)
        for i in range(m):
            c_scale = np.maximum(np.abs(Z0r[k + i, :, 0]), 1e-12)
            s_first = Z0r[k + m + i, :, 0]
            s_sign = np.where(s_first < 0, -1.0, 1.0) / np.maximum(np.abs(s_first), 1e-12)
            consts["check_w"].append(np.repeat(1.0 / c_scale, samples))
            consts["sign_w"].append(np.repeat(s_sign, samples))
            lbg += [np.zeros(nc * samples), np.zeros(nc * samples)]
            ubg += [np.inf * np.ones(nc * samples), np.inf * np.ones(nc * samples)]
        # Where the progress lines read the limit excess in each quantity's units.
        squared = np.concatenate(squared) if squared else np.zeros(0, bool)
        self.g_layout = (n_epi, squared)
        lbx = np.append(np.log(self.lower), 0.0)  # objectives are >= 0
        ubx = np.append(np.log(self.upper), np.inf)
        x0 = np.append(np.log(self.g0), self.objective_value(J0) / fscale)
        bounds = {
            "lbx": lbx,
            "ubx": ubx,
            "lbg": np.concatenate(lbg),
            "ubg": np.concatenate(ubg),
            "x0": x0,
        }
        return consts, bounds, fscale

    def _over(self, peak, i: int, row_scale):
        # A row's peak over its limit: the command's norm, not its square.
        ratio = peak / row_scale[i]
        return ratio**0.5 if self.rows[i][0] in _SQUARED else ratio

    def _constraints(self, Jc, Zc, y, c: dict):
        """The NLP's constraints from the rollout's outputs ``Jc``, ``Zc`` and the variables ``y``.

        ``c`` holds :meth:`_nlp_setup`'s numbers, as numbers (the NLP of
        :meth:`nlp`) or as symbols (the compiled NLP, whose parameters they are).
        """
        prob, ng = self.problem, len(self.index)
        Zv, Zc = Zc, ca.reshape(Zc, self.nz, -1)
        # A rollout far outside the region of interest (a fixed step beyond
        # RK4's stability bound for gains far above the start, say) is an
        # evaluation error for IPOPT, which then steps back, rather than huge
        # numbers that wreck its linear algebra.
        peak_rows = [i for i, (kind, _, _) in enumerate(self.rows) if kind != "err_final"]
        if peak_rows:
            sizes = [self._over(ca.mmax(ca.fabs(Zc[i, :])), i, c["peak"]) for i in peak_rows]
            Jc = Jc + ca.if_else(ca.mmax(ca.vertcat(*sizes)) > c["guard"], np.nan, 0.0)
        epigraph = ca.vec(Jc) if prob.worst_case else ca.sum2(Jc)
        g = [epigraph / c["fscale"] - y[ng]]
        for i in range(len(self.rows)):
            g.append(Zv[self._z_rows(i, Zv.numel())] / c["lim"][i])
        k, m = len(self.rows), self.n_checks
        for i in range(m):
            g.append(Zv[self._z_rows(k + i, Zv.numel())] * c["check_w"][i])
            g.append(Zv[self._z_rows(k + m + i, Zv.numel())] * c["sign_w"][i])
        return ca.vertcat(*g)

    def _z_rows(self, i: int, size: int) -> list[int]:
        """Where row ``i`` of ``Z`` is constrained, as indices into ``vec(Z)`` of ``size``.

        Every sample of every camera, camera by camera; the final error only
        at each camera's last sample.
        """
        rows = list(range(i, size, self.nz))
        if i < len(self.rows) and self.rows[i][0] == "err_final":
            samples = len(rows) // len(self.cameras)
            rows = rows[samples - 1 :: samples]
        return rows

    def _constraint_jacobian(self, dJ, dZ, c: dict):
        """The Jacobian of :meth:`_constraints` in the log-gains and the epigraph variable.

        ``dJ`` and ``dZ`` are the rollout's Jacobian in the gains already times
        ``exp(log-gains)`` (rows in the order of ``vec(J)`` and ``vec(Z)``).
        Every entry is the product CasADi's forward derivative of
        :meth:`nlp` forms, in its order: a division by a constant there is a
        product with its reciprocal (``rlim``, ``rfscale``), so that the
        compiled NLP gives IPOPT the same numbers and the same path.
        """
        epi = dJ if self.problem.worst_case else ca.sum1(dJ)
        blocks = [epi * c["rfscale"]]
        for i in range(len(self.rows)):
            blocks.append(dZ[self._z_rows(i, dZ.shape[0]), :] * c["rlim"][i])
        k, m = len(self.rows), self.n_checks
        for i in range(m):
            for row, w in ((k + i, c["check_w"][i]), (k + m + i, c["sign_w"][i])):
                blocks.append(ca.mtimes(ca.diag(w), dZ[self._z_rows(row, dZ.shape[0]), :]))
        gains = ca.vertcat(*blocks)
        n_epi = epi.shape[0]
        column = ca.Sparsity.triplet(gains.shape[0], 1, list(range(n_epi)), [0] * n_epi)
        epigraph = ca.DM(column, -1.0)
        return ca.horzcat(gains, epigraph)

    def _row_scale(self) -> np.ndarray:
        # Each limited row's limit (squared for the command's squared norm).
        return np.array([self.limits[k][j] ** (2 if k in _SQUARED else 1) for k, j, _ in self.rows])

    def objective_value(self, J: np.ndarray) -> float:
        """The problem's objective from the cameras' (sum or worst case)."""
        return float(np.max(J) if self.problem.worst_case else np.sum(J))

    def solve(self, progress: Callable[[dict], None] | None = None) -> TuneResult:
        """Tune: IPOPT on the tuning grid, a full-resolution check, tightened limits if needed.

        A round IPOPT does not finish (an iteration limit, a failed
        restoration, an interrupt) gives its best iterate: the one that meets
        the limits on the tuning grid with the lowest objective, or failing
        that the one closest to them.  The result is the best point of all
        rounds: one that meets the limits at full resolution before one that
        does not, then the lower objective (or the smaller excess).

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
        opts = self.options
        scale = {k: 1.0 for k in self.limits}
        x_start = None
        history, rounds = [], []
        total_iter, status, success = 0, "", False
        ipopt_stats = {"rollouts": 0, "derivatives": 0, "wall_s": 0.0}
        before = self.full_resolution(self.g0)
        best = None  # (rank, gains, full-resolution check, IPOPT's status and success)
        interrupted = False
        for round_ in range(opts.recheck_rounds + 1):
            x0_round = None if x_start is None else np.array(x_start)
            try:
                with watching():
                    _, _, (sol, stats, wall), cb = self._round(
                        scale, x0_round, history, progress, round_, ipopt_stats["wall_s"]
                    )
            except (KeyboardInterrupt, SystemError) as err:
                if best is None or not is_interrupt(err):
                    raise
                interrupted = True  # before a later round's first iterate
                break
            # An error in the iteration callback (an interrupt raised from the
            # caller's progress, say) is IPOPT's user-requested stop, which
            # nothing else here requests.
            interrupted = cb.interrupted or stats.get("return_status") == "User_Requested_Stop"
            ipopt_stats["wall_s"] += wall
            status = "Interrupted" if interrupted else stats.get("return_status", "unknown")
            success = bool(stats.get("success", False)) and not interrupted
            total_iter += int(stats.get("iter_count", 0))
            used = _ipopt_evaluations(stats, len(self.cameras))
            ipopt_stats["rollouts"] += used["rollouts"]
            ipopt_stats["derivatives"] += used["derivatives"]
            x = np.exp(np.array(sol["x"]).ravel()[: len(self.index)])
            try:
                with watching():
                    if not success:
                        rows = [h for h in history if h["round"] == round_]
                        if interrupted:
                            rows = _likely_best(rows)
                        x = self.best_iterate([h["gains"] for h in rows], x)
                    after = self.full_resolution(x)
            except (KeyboardInterrupt, SystemError) as err:
                if not is_interrupt(err):
                    raise
                interrupted = True
                if best is not None:
                    break  # keep the best of the rounds before
                # The first round's point, checked all the same: what the
                # tuning found is kept (an interrupt waits for this check).
                with deferred():
                    after = self.full_resolution(x)
            x_start = x
            # The round's record and the best point so far agree, whenever an interrupt comes.
            with deferred() as came:
                excess = {
                    k: float(np.max(after["peaks"][k] / self.limits[k][:, None]))
                    for k in self.limits
                }
                rank = self._rank(x, after)
                if best is None or rank < best[0]:
                    best = (rank, x, after, status, success)
            interrupted = interrupted or bool(came)
            rounds.append(
                {
                    "round": round_,
                    "limits_solved": {k: (self.limits[k] * scale[k]).tolist() for k in self.limits},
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
                    "full_resolution_peak_over_limit": excess,
                }
            )
            missed = {k: v for k, v in excess.items() if v > 1 + opts.recheck_tol}
            if interrupted or not missed or not success or round_ == opts.recheck_rounds:
                break
            for k, v in missed.items():
                # Aim a little inside: the grid's peak and the full run's differ.
                scale[k] = scale[k] / v * (1 - opts.recheck_tol / 2)
        rank, best_x, after, status, success = best
        with deferred() as came:  # one run: the best point's figures on the tuning grid
            J, Z = self.values(best_x)
            scenario = self.tuned_scenario(best_x, feasible=rank[0] == 0)
        interrupted = interrupted or bool(came)
        wall = self.build_s + _time.perf_counter() - start
        ipopt = {
            "objective": self.objective_value(J),
            "max_violation": self.violation(Z),
            "loop_evaluations": ipopt_stats["rollouts"] + ipopt_stats["derivatives"],
            "rollouts": ipopt_stats["rollouts"],
            "derivative_rollouts": ipopt_stats["derivatives"],
            "wall_s": ipopt_stats["wall_s"],
            "iterations": total_iter,
            "status": status,
        }
        baselines = {"ipopt": ipopt}
        result = TuneResult(
            gains=dict(zip(self.names, map(float, best_x), strict=True)),
            start=dict(zip(self.names, map(float, self.g0), strict=True)),
            scenario=scenario,
            status="Interrupted" if interrupted else status,
            success=success and not interrupted,
            iterations=total_iter,
            wall_s=wall,
            before=_public(before),
            after=_public(after),
            baselines=baselines,
            history=history,
            rounds=rounds,
            feasible=rank[0] == 0,
            limits={k: v.tolist() for k, v in self.limits.items()},
            signals={"before": before["signals"], "after": after["signals"]},
        )
        if not interrupted and opts.baselines:
            try:
                with watching():
                    baselines["grid"] = self.grid_baseline()
                    baselines[opts.derivative_free.lower()] = self.derivative_free_baseline()
            except (KeyboardInterrupt, SystemError) as err:
                if not is_interrupt(err):
                    raise
                interrupted = True  # the tuned point stands; the baselines are cut short
        if interrupted:
            result.interrupted = True
            err = KeyboardInterrupt("tuning interrupted")
            err.partial = result
            raise err
        return result

    def _rank(self, gains: np.ndarray, after: dict) -> tuple[int, float]:
        """Sort key of a candidate: meets the limits (0) or not (1), then objective or excess."""
        _, Z = self.values(gains)
        full = max(
            (float(np.max(after["peaks"][k] / self.limits[k][:, None])) for k in self.limits),
            default=0.0,
        )
        grid = self.violation(Z)
        if not np.isfinite(after["objective"]):
            return (2, math.inf)
        if grid <= 1e-3 and full <= 1 + self.options.recheck_tol:
            return (0, float(after["objective"]))
        return (1, max(grid, full - 1))

    def best_iterate(self, iterates: Sequence, fallback: np.ndarray) -> np.ndarray:
        """The iterate that meets the limits on the tuning grid with the lowest objective.

        Failing that, the one with the smallest excess; ``fallback`` (IPOPT's
        returned point) when no iterate runs.
        """
        best, best_key = np.asarray(fallback, dtype=float), (2, math.inf)
        for gains in [*iterates, fallback]:
            gains = np.asarray(gains, dtype=float)
            J, Z = self.values(gains)
            value = self.objective_value(J)
            if not (np.isfinite(value) and np.all(np.isfinite(Z))):
                continue
            viol = self.violation(Z)
            key = (0, value) if viol <= 1e-3 else (1, viol)
            if key < best_key:
                best, best_key = gains, key
        return best

    def _round(self, scale, x_start, history, progress, round_, before_s, stop_after=None):
        """One IPOPT solve of the NLP with the limits ``scale``d, from ``x_start`` (gains).

        Returns the solver, its bounds, ``(solution, stats, wall time)`` and
        the iteration callback (``interrupted`` if an interrupt stopped IPOPT).
        """
        opts = self.options
        if self._oracle is not None:
            consts, bounds, fscale = self._nlp_setup(scale)
            nlp = self._oracle
            bounds["p"] = self._nlp_parameters(consts)
        else:
            nlp, bounds, fscale = self.nlp(scale)
        if x_start is not None:
            bounds["x0"][: len(self.index)] = np.log(x_start)
            bounds["x0"][-1] = self.objective_value(self.values(x_start)[0]) / fscale
        cb = _Progress(self, bounds, history, progress, round_, stop_after=stop_after)
        solver = ca.nlpsol(
            "tune",
            "ipopt",
            nlp,
            {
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
                # The start is often far outside the limits (the paper's
                # torque peaks at 85 times 200 N m): the adaptive barrier
                # leaves it in far fewer iterations than the monotone one.
                "ipopt.mu_strategy": "adaptive",
                "iteration_callback": cb,
            },
        )
        # Each iteration's time is counted from where the round's wall time is.
        t0 = _time.perf_counter()
        cb.clock = (before_s, t0)

        # Where an interrupt lands inside IPOPT decides how CasADi reports it
        # (a user-requested stop, an exception, or the interrupt itself), so
        # the handler itself notes it.
        def noted(signum, frame, previous):
            cb.interrupted = True
            previous(signum, frame)  # raises KeyboardInterrupt

        try:
            with watching(), interrupt_handlers(noted), one_blas_thread():
                sol, stats = solver(**bounds), solver.stats()
        except KeyboardInterrupt:
            # Raised by CasADi's own check between iterations: IPOPT's point
            # is then the last one the callback saw.
            cb.interrupted = True
            seen = [h["gains"] for h in history if h["round"] == round_]
            last = seen[-1] if seen else (self.g0 if x_start is None else x_start)
            # IPOPT's own count is lost with the call: the callback saw iteration 0 on.
            sol, stats = {"x": np.append(np.log(last), 0.0)}, {"iter_count": max(len(seen) - 1, 0)}
        if cb.error is not None:
            raise cb.error
        return solver, bounds, (sol, stats, _time.perf_counter() - t0), cb

    def evaluations_to(self, result: TuneResult, round_: int, iteration: int) -> int:
        """Loop evaluations IPOPT spent to reach history row ``iteration`` of ``round_``.

        CasADi counts a solver's function calls only when it returns, so the
        round is solved again, as it was, and stopped from its callback at
        that row (IPOPT is deterministic); the rounds before it count in full.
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
            k: float(np.max(np.asarray(v) / self.limits[k])) for k, v in r["limits_solved"].items()
        }
        start = None if r["start"] is None else np.asarray(r["start"])
        _, _, (_, stats, _), _ = self._round(
            scale, start, [], None, round_, 0.0, stop_after=iteration
        )
        used = _ipopt_evaluations(stats, len(self.cameras))
        return done + used["rollouts"] + used["derivatives"]

    # -- full resolution
    def full_resolution(self, gains: np.ndarray) -> dict:
        """Objective, peaks and final errors at the scenario's own step on the compiled back end.

        A sampled scenario runs as given: with whole-pixel rounding if it asks
        for it, and with its own arm sub-steps (``frame_substeps`` at these
        gains, unless ``simulation.substeps`` sets them).
        """
        cams = [self.problem.with_gains(gains, s) for s in self.checked]
        groups: dict = {}
        if self.sampled:
            own = self.problem.scenario.simulation.substeps
            cams = [c.replace(simulation={"substeps": own}) for c in cams]
        for i, c in enumerate(cams):
            groups.setdefault(frame_substeps(c) if self.sampled else None, []).append(i)
        runs: list = [None] * len(cams)
        for idx in groups.values():
            part = [cams[i] for i in idx]
            done = run_batch(compiled_for(part[0]), part, keep_signals=True, chunk=len(part))
            for i, run in zip(idx, done, strict=True):
                runs[i] = run
        return _summarise(self, runs, cams)

    # -- baselines
    def grid_baseline(self) -> dict:
        """The best point of a coarse log-spaced grid that meets the limits."""
        import itertools

        start = _time.perf_counter()
        before = self.evaluations["rollouts"]
        names = list(self.problem.gains)
        groups = [
            [i for i, n in enumerate(self.names) if n == name or n.split("_")[0] == name]
            for name in names
        ]
        k = self.options.grid_points
        axes = []
        for idx in groups:
            # One factor per tuned name, over the range its bounds allow.
            lo = max(np.max(self.lower[idx] / self.g0[idx]), 1e-300)
            hi = np.min(self.upper[idx] / self.g0[idx])
            axes.append(np.geomspace(lo, hi, k))
        best, best_x, points = math.inf, None, 0
        for factors in itertools.product(*axes):
            x = self.g0.copy()
            for idx, fac in zip(groups, factors, strict=True):
                x[idx] = self.g0[idx] * fac
            J, Z = self.values(x)
            points += 1
            if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Z))):
                continue
            value = self.objective_value(J)
            if self.violation(Z) <= 1e-9 and value < best:
                best, best_x = value, x
        return {
            "objective": None if best_x is None else float(best),
            "feasible": best_x is not None,
            "gains": None
            if best_x is None
            else dict(zip(self.names, map(float, best_x), strict=True)),
            "points": points,
            "loop_evaluations": self.evaluations["rollouts"] - before,
            "wall_s": _time.perf_counter() - start,
        }

    def derivative_free_baseline(self) -> dict:
        """SciPy's derivative-free optimiser on the penalised objective, from the same start."""
        from scipy.optimize import minimize

        start = _time.perf_counter()
        fscale = self.objective_value(self.values(self.g0)[0]) or 1.0
        # The optimiser's own evaluations: not the scale's above, nor the
        # report's of its result below.
        before = self.evaluations["rollouts"]
        pen = self.options.penalty
        trace = []

        def merit(y):
            x = np.exp(np.clip(y, np.log(self.lower), np.log(self.upper)))
            J, Z = self.values(x)
            if not (np.all(np.isfinite(J)) and np.all(np.isfinite(Z))):
                return 1e30
            value = self.objective_value(J) / fscale + pen * self.violation(Z)
            trace.append((self.evaluations["rollouts"] - before, value))
            return value

        method = self.options.derivative_free
        # From the start, or the nearest point inside the bounds if they leave it out.
        y0 = np.clip(np.log(self.g0), np.log(self.lower), np.log(self.upper))
        res = minimize(
            merit,
            y0,
            method=method,
            bounds=list(zip(np.log(self.lower), np.log(self.upper), strict=True)),
            options={"maxfev": self.options.max_evals, "xatol": 1e-4, "fatol": 1e-7},
        )
        used = self.evaluations["rollouts"] - before
        x = np.exp(np.clip(res.x, np.log(self.lower), np.log(self.upper)))
        J, Z = self.values(x)
        return {
            "objective": self.objective_value(J),
            "max_violation": self.violation(Z),
            "feasible": self.violation(Z) <= 1e-3,
            "gains": dict(zip(self.names, map(float, x), strict=True)),
            "loop_evaluations": used,
            "wall_s": _time.perf_counter() - start,
            "status": str(res.message),
            "trace": trace,
        }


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


def _excess(g, lbg, ubg, n_objective: int, squared: np.ndarray) -> float:
    """The largest limit excess of IPOPT's constraint values, as :meth:`GainTuner.violation`.

    Past the objective's epigraph rows (not limits): the limit rows, squared
    ones compared by their roots, then the blocks' checks.
    """
    g, lbg, ubg = g[n_objective:], lbg[n_objective:], ubg[n_objective:]
    k = squared.size
    root = np.sqrt(np.maximum(g[:k][squared], 0.0))
    over = [root - 1.0, g[:k][~squared] - ubg[:k][~squared], lbg[:k][~squared] - g[:k][~squared]]
    over.append(lbg[k:] - g[k:])  # a check's rows are bounded below only
    return float(max([0.0, *(float(np.max(v)) for v in over if v.size)]))


class _Progress(ca.Callback):
    """IPOPT's per-iteration callback: history and the caller's progress."""

    def __init__(self, tuner, bounds, history, report, round_, clock=None, stop_after=None):
        ca.Callback.__init__(self)
        self.tuner, self.history, self.report, self.round = tuner, history, report, round_
        self.stop_after = stop_after
        self.lbg, self.ubg = bounds["lbg"], bounds["ubg"]
        self.nx, self.ng = bounds["x0"].size, bounds["lbg"].size
        self.np_ = bounds["p"].size if "p" in bounds else 0
        self.iteration = 0
        self.interrupted = False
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
        names = [ca.nlpsol_out(i) for i in range(ca.nlpsol_n_out())]
        g = np.array(arg[names.index("g")]).ravel() if self.ng else np.zeros(0)
        viol = _excess(g, self.lbg, self.ubg, *self.tuner.g_layout)
        x = np.array(arg[names.index("x")]).ravel()
        row = {
            "round": self.round,
            "iteration": self.iteration,
            "objective": float(arg[names.index("f")]),
            "max_violation": viol,
            "gains": np.exp(x[: len(self.tuner.index)]).tolist(),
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
    (:meth:`GainTuner.best_iterate`); a stopped tuning checks these few rather
    than every iterate, so that it stops at once.
    """

    def key(h):
        over = h["max_violation"] > 1e-3
        return (over, h["max_violation"] if over else h["objective"])

    chosen = sorted(rows, key=key)[:_STOPPED_CANDIDATES]
    return chosen + [r for r in rows[-1:] if r not in chosen]


def _summarise(tuner: GainTuner, runs, cams) -> dict:
    prob = tuner.problem
    per_camera, peaks, objectives, signals = [], {k: [] for k in tuner.limits}, [], []
    for run, sc in zip(runs, cams, strict=True):
        if not run.ok:
            per_camera.append({"camera": _camera_label(sc), "error": run.error})
            objectives.append(math.inf)
            for k in peaks:
                peaks[k].append(np.full(tuner.limits[k].size, math.inf))
            signals.append(None)
            continue
        sig = run.signals
        t = sc.simulation.time
        e2 = (sig["xs[0]"] - sig["xsd[0]"]) ** 2 + (sig["xs[1]"] - sig["xsd[1]"]) ** 2
        effort = 0.0
        if prob.effort:
            kind = "tau" if "tau[0]" in sig else "u"
            effort = sum(v**2 for k, v in sig.items() if k.startswith(kind + "["))
        value = float(_integrand(prob.objective, t, e2, effort, prob.effort) @ _trapezoid(t))
        row = {
            "camera": _camera_label(sc),
            "objective": value,
            "err_final": float(np.sqrt(e2[-1])),
            "err_max": float(np.sqrt(e2.max())),
        }
        for k in peaks:
            if k == "u":
                v = np.array([np.hypot(sig["u[0]"], sig["u[1]"]).max()])
            elif k == "err_final":
                v = np.array([np.sqrt(e2[-1])])  # the row's err_final
            else:
                v = np.array([np.abs(sig[f"{k}[{j}]"]).max() for j in range(prob.scenario.arm.n)])
            peaks[k].append(v)
            if k in PEAK_KEYS:
                row[PEAK_KEYS[k]] = v.tolist()
        per_camera.append(row)
        objectives.append(value)
        signals.append({"time": t, **sig})
    J = np.array(objectives)
    return {
        "objective": tuner.objective_value(J),
        "per_camera": per_camera,
        "peaks": {k: np.array(v).T for k, v in peaks.items()},
        "signals": signals,
    }


def _public(summary: dict) -> dict:
    return {
        "objective": summary["objective"],
        "peaks": {k: v.max(axis=1).tolist() for k, v in summary["peaks"].items()},
        "per_camera": summary["per_camera"],
    }


def _camera_label(sc: Scenario) -> dict:
    cam = sc.camera
    out = {"theta_deg": cam.theta_deg}
    if cam.alpha is None:
        out.update(scale=cam.scale, depth=cam.depth)
    else:
        out["alpha"] = cam.alpha
    if cam.noise_px or cam.drop_rate:
        out["seed"] = cam.seed  # draws its noise and lost frames
    out["q0"] = list(sc.arm.q0)
    return out


def _camera_names(cameras: Sequence[dict]) -> list[str]:
    """A table's name of each camera: the keys that tell the set apart (all but ``q0`` for one)."""
    keys = list(dict.fromkeys(k for c in cameras for k in c))
    differ = [k for k in keys if len({repr(c.get(k)) for c in cameras}) > 1]
    shown = differ or [k for k in keys if k != "q0"]
    return [", ".join(f"{k} {_num_text(c.get(k))}" for k in shown) for c in cameras]


def _num_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_num(v) for v in value) + ")"
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


def tune(
    scenario: Scenario | str | os.PathLike,
    gains: Sequence[str] | None = None,
    objective: str = "ise",
    limits: Mapping | None = None,
    cameras: Sequence | None = None,
    bounds: Mapping | None = None,
    *,
    effort: float = 0.0,
    worst_case: bool = False,
    span: float | None = None,
    options: TuneOptions | None = None,
    progress: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Tune a scenario's gains with IPOPT and exact derivatives through the compiled loop.

    Parameters
    ----------
    scenario : Scenario or path
        The loop and its starting gains (or a scenario file).
    gains, objective, limits, cameras, bounds, effort, worst_case, span
        As in :class:`TuneProblem` (``limits`` default ``visctrl.tuning.default_limits``,
        ``span`` its default).
    options : TuneOptions, optional
        Solver settings.
    progress : callable, optional
        Called with ``{"round", "iteration", "objective", "max_violation"}``
        after each IPOPT iteration.

    Returns
    -------
    TuneResult

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.2})
    >>> r = tune(s, gains=("k1", "k0"), limits={"u": 1.0},
    ...          options=TuneOptions(baselines=False, jit=False))
    >>> r.success, r.after["peaks"]["u"][0] <= 1.0 * 1.005
    (True, True)
    """
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        problem = TuneProblem(
            as_scenario(scenario),
            gains=tuple(gains) if gains is not None and not isinstance(gains, str) else gains,
            objective=objective,
            effort=effort,
            limits=limits,
            cameras=cameras,
            worst_case=worst_case,
            bounds={} if bounds is None else bounds,
            **({} if span is None else {"span": span}),
        )
    for w in told:  # at the caller's line, not this one
        warnings.warn(w.message, w.category, stacklevel=2)
    return GainTuner(problem, options).solve(progress)


# ----------------------------------------------------------------------------- output
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # a camera jump: an inline table, unset keys left out
        items = (f"{k} = {_toml_value(v)}" for k, v in value.items() if v is not None)
        return "{" + ", ".join(items) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def scenario_toml(scenario: Scenario, header: str = "") -> str:
    """``scenario`` as a TOML file that :func:`visctrl.load_scenario` reads back equal.

    Every value is written resolved; unset optional keys (``None``) are left out.

    Examples
    --------
    >>> import tomllib, visctrl
    >>> s = visctrl.Scenario.paper("dynamic")
    >>> visctrl.Scenario.from_dict(tomllib.loads(scenario_toml(s))) == s
    True
    >>> j = s.replace(camera={"jump": [{"at": 3.0, "theta_deg": 60.0}], "alpha": -400.0})
    >>> visctrl.Scenario.from_dict(tomllib.loads(scenario_toml(j))) == j
    True
    """
    lines = [f"# {line}" for line in header.splitlines()]
    for section, table in scenario.to_dict().items():
        lines += ["", f"[{section}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None]
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(result: TuneResult) -> str:
    b = result.baselines
    rows = [
        "| method | objective | limits met | loop evaluations | wall (s) |",
        "|---|---|---|---|---|",
    ]
    for name, m in b.items():
        obj = "—" if m.get("objective") is None else f"{m['objective']:.6g}"
        met = m.get("feasible", m.get("max_violation", 0.0) <= 1e-3)
        rows.append(
            f"| {name} | {obj} | {'yes' if met else 'no'} | {m['loop_evaluations']} "
            f"| {m['wall_s']:.2f} |"
        )
    return "\n".join(rows) + "\n"


def tune_report(result: TuneResult, problem: TuneProblem) -> str:
    """``tune.md``: gains, objective and limits before and after, per camera; the baselines."""
    unit = "px² s" if problem.objective == "ise" else "px s²"
    out = [
        "# Gain tuning",
        "",
        f"Objective: {problem.objective.upper()} of the image error ({unit})"
        + (f" + {problem.effort:g} × effort" if problem.effort else "")
        + f", {'worst case' if problem.worst_case else 'sum'} over "
        f"{len(result.after['per_camera'])} camera(s). Limits: "
        + (", ".join(_limit_text(k, v) for k, v in result.limits.items()) or "none")
        + ".",
        "",
        f"IPOPT: {result.status}, {result.iterations} iterations "
        f"({result.baselines['ipopt']['wall_s']:.1f} s); the whole tuning (building the "
        f"rollout, IPOPT and the full-resolution checks, not the baselines) "
        f"{result.wall_s:.1f} s; limits met at full resolution: "
        f"{'yes' if result.feasible else 'no'}.",
        "",
    ]
    grid = result.baselines.get("grid") or {}
    if not result.feasible and grid.get("feasible"):
        out += [
            f"The grid baseline has a point that meets the limits on the tuning grid "
            f"(objective {grid['objective']:.6g}): `baselines.grid.gains` in tune.json.",
            "",
        ]
    if getattr(result, "interrupted", False):
        cut = (
            "IPOPT: the gains are the best point it had found, and no baselines were run"
            if result.status == "Interrupted"
            else "the baselines: those it had not finished are left out"
        )
        out += [f"The tuning was interrupted in {cut}.", ""]
    out += [
        "| gain | given | tuned |",
        "|---|---|---|",
    ]
    out += [f"| {k} | {result.start[k]:.6g} | {v:.6g} |" for k, v in result.gains.items()]
    out += [
        "",
        "## Before and after (full resolution, compiled back end)",
        "",
        f"Objective: {result.before['objective']:.6g} → {result.after['objective']:.6g} {unit}.",
        "",
    ]
    kinds = [k for k in result.limits if k in PEAK_KEYS]
    head = "| camera | objective before | after | final error before (px) | after |"
    head += "".join(
        f" max {_LIMIT_TEXT[k][0]} ({_LIMIT_TEXT[k][1]}) before | after |" for k in kinds
    )
    out += [head, "|" + "---|" * (head.replace("\\|", "").count("|") - 1)]
    names = _camera_names([c["camera"] for c in result.before["per_camera"]])
    pairs = list(zip(result.before["per_camera"], result.after["per_camera"], strict=True))
    for cam, (cb, ca_) in zip(names, pairs, strict=True):
        cells = [cam]
        for key in ("objective", "err_final"):
            cells += [_num(cb.get(key)), _num(ca_.get(key))]
        for k in kinds:
            cells += [_num(max(cb.get(PEAK_KEYS[k], [math.nan]))),
                      _num(max(ca_.get(PEAK_KEYS[k], [math.nan])))]  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    failed = [
        f"- {cam}, {which} gains: {c['error']}"
        for cam, pair in zip(names, pairs, strict=True)
        for which, c in zip(("given", "tuned"), pair, strict=True)
        if c.get("error")
    ]
    if failed:
        out += ["", "Runs that failed (their figures are dashes):", "", *failed]
    out += [
        "",
        "## Baselines (objective on the tuning grid)" if len(result.baselines) > 1 else
        "## IPOPT's solve (objective on the tuning grid; no baselines were run)",
        "",
        "A loop evaluation is one rollout of one camera; IPOPT's count includes the "
        "rollouts with derivatives.",
        "",
        _table(result),
    ]  # fmt: skip
    return "\n".join(out)


def _limit_text(kind: str, bounds) -> str:
    """``tau ≤ [200, 200] N m``: a limit as ``tune.md`` states it."""
    values = ", ".join(f"{v:g}" for v in bounds)
    what, unit = _LIMIT_TEXT[kind]
    return f"{what} ≤ {values if len(bounds) == 1 else '[' + values + ']'} {unit}"


def _num(v) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def write_tune(
    problem: TuneProblem,
    options: TuneOptions | None,
    out,
    *,
    figures: bool = True,
    progress: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Tune and write ``tuned.toml``, ``tune.json``, ``tune.md`` and the figures into ``out``.

    ``tuned.toml`` is the result's scenario (:meth:`GainTuner.tuned_scenario`).  An
    interrupt writes the best point found so far (status ``Interrupted``,
    no figures) and goes up.
    """

    out = as_folder(out)
    try:
        result = GainTuner(problem, options).solve(progress)
    except KeyboardInterrupt as err:  # keep the best point found so far
        partial = getattr(err, "partial", None)
        if partial is not None:
            _write_result(partial, problem, out, figures=False)
        raise
    _write_result(result, problem, out, figures=figures)
    return result


def _write_result(result: TuneResult, problem: TuneProblem, out, *, figures: bool) -> None:
    import json

    # The numbers first: what a later file fails on does not take them along.
    # A signal that comes while they are written waits for the last of them
    # (a fraction of a second): a stop never leaves one of them half written.
    data = result.to_dict()
    toml = scenario_toml(result.scenario, f"Tuned by visctrl tune ({result.status}); see tune.md.")
    report = tune_report(result, problem)
    with interrupts_held():
        out.write_text("tune.json", json.dumps(data, indent=2, default=_json) + "\n")
        out.write_text("tuned.toml", toml)
        out.write_text("tune.md", report)
    if figures:
        from ..plots.tune import plot_tune

        plot_tune(result, out)


def _json(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")
