"""What a tuning sets, minimises and meets: :class:`TuneProblem`, its camera sets and limits.

The problem is described apart from the solver, as acados separates its
optimal-control problem from its solver.  Its gains come from the registry: a
law's are those its entry declares (``register_law(..., gains=...)``), the
robot's those of its joint PD (``robot.kp``, ``robot.kv``).
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import ScenarioError, TuneError, UsageError
from ..registry.entries import get_law, laws
from ..run.batch import compiled_for
from ..scenario.bounds import check_count, limit_hint
from ..scenario.bounds import limits as _limits
from ..scenario.camera import CameraSpec
from ..scenario.sections import ControllerSpec
from ..scenario.spec import Scenario
from ..studies.sweep import random_cases, theta_cases, theta_count

__all__ = [
    "TuneProblem",
    "TunedGain",
    "CameraRange",
    "theta_cameras",
    "theta_range",
    "random_cameras",
    "default_limits",
    "known_gains",
    "OBJECTIVES",
    "LIMIT_KINDS",
    "ROBOT_GAINS",
    "DEFAULT_TAU_MAX",
    "DEFAULT_ERR_FINAL",
    "DEFAULT_SETTLE",
    "NOISE_ERR_FACTOR",
    "default_err_final",
]

#: Objectives: integral of the squared image-error norm, or of time times its norm.
OBJECTIVES = ("ise", "itae")

#: Limits: ``tau`` peak joint torque per joint (N m), ``dq`` peak joint speed per
#: joint (rad/s), ``u`` peak norm of the Cartesian command (m/s), ``err_final``
#: the image error's norm over the last ``settle`` seconds of the run (px), so
#: that the loop has settled rather than passes through the limit at the end.
LIMIT_KINDS = ("tau", "dq", "u", "err_final")

#: The robot's gains (``robot.kp``, ``robot.kv``): those of its joint PD, whose
#: parameters ``kp_i``, ``kv_i`` are the ``joint_pd`` block's, or the ``arm``
#: block's in a sampled loop, which fuses the joint PD into its arm's frame map.
ROBOT_GAINS = ("kp", "kv")
_ROBOT_BLOCKS = ("joint_pd", "arm")

#: The default torque limit (N m): a two-link arm of the paper's size has
#: drives of a few hundred.
DEFAULT_TAU_MAX = 200.0

#: The default bound on the settled image error (px): below a tenth of a
#: pixel, which a noise-free camera resolves by interpolation.
DEFAULT_ERR_FINAL = 0.05

#: On a noisy camera the settled error is bounded by this many times its noise
#: (``camera.noise_px``), where that is above ``DEFAULT_ERR_FINAL``: the loop
#: follows its noisy measurements, and no gain settles it below their spread.
NOISE_ERR_FACTOR = 3.0

#: The default settling time (s): the error stays below its bound over the
#: whole last second of the run (the last sixth of a run shorter than 6 s).
DEFAULT_SETTLE = 1.0

_SECTIONS = ("camera", "arm", "reference", "controller", "identifier", "robot", "simulation")


class TunedGain(NamedTuple):
    """One tuned scalar gain: ``kp_0`` is ``robot.kp[0]``, the loop's ``joint_pd.kp_0``."""

    name: str
    section: str
    key: str
    joint: int
    label: str


# ----------------------------------------------------------------------------- defaults, cameras
def default_limits(scenario: Scenario) -> dict:
    """The limits a tuning meets unless told otherwise.

    A settled error: ``err_final``, the image error's norm over the last
    ``settle`` seconds, at most ``DEFAULT_ERR_FINAL`` px, or
    ``NOISE_ERR_FACTOR`` times a noisy camera's ``noise_px`` where that is
    larger (:func:`default_err_final`).  On the dynamic arm a torque limit as
    well (without one the gains grow until the loop's fastest mode leaves the
    step's stability region): the arm's own ``robot.tau_max`` if it has one,
    so that the command stays where its drives do not saturate, else
    ``DEFAULT_TAU_MAX``.

    Parameters
    ----------
    scenario : Scenario
        The scenario to tune.

    Examples
    --------
    >>> import visctrl
    >>> default_limits(visctrl.Scenario.paper("dynamic"))
    {'tau': 200.0, 'err_final': 0.05}
    >>> default_limits(visctrl.Scenario.paper())
    {'err_final': 0.05}
    >>> default_limits(visctrl.Scenario.paper("dynamic").replace(robot={"tau_max": [150, 90]}))
    {'tau': [150.0, 90.0], 'err_final': 0.05}
    """
    out: dict = {}
    if scenario.robot.model == "dynamic":
        own = scenario.robot.tau_max
        out["tau"] = DEFAULT_TAU_MAX if own is None else [float(v) for v in own]
    out["err_final"] = default_err_final(scenario)
    return out


def default_err_final(scenario: Scenario) -> float:
    """The default bound on the settled image error (px): ``DEFAULT_ERR_FINAL``, or the noise's.

    On a sampled camera with ``noise_px`` the bound is ``NOISE_ERR_FACTOR``
    times it where that is larger: the loop follows its noisy measurements.

    Parameters
    ----------
    scenario : Scenario
        The scenario to tune.

    Examples
    --------
    >>> import visctrl
    >>> sc = visctrl.Scenario.paper()
    >>> noisy = sc.replace(camera={"frame_rate": 1000.0, "noise_px": 0.5})
    >>> default_err_final(sc), default_err_final(noisy)
    (0.05, 1.5)
    """
    cam = scenario.camera
    noise = float(cam.noise_px or 0.0) if cam.sampled else 0.0
    return max(DEFAULT_ERR_FINAL, NOISE_ERR_FACTOR * noise)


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
    except UsageError:  # too many to count
        n = math.inf
    advice = f"{start:g} to {stop:g} by {step:g}; use a larger step"
    check_count("theta_cameras", n, "max_cameras", "cameras", advice, error=TuneError)
    return list(theta_cases(start, stop, step, max_runs=None)[1])


def _theta_override(theta: float) -> dict:
    # A camera of an angle set, as theta_cases writes it.
    return {"camera": {"theta_deg": float(theta)}}


@dataclass(frozen=True)
class CameraRange:
    """Every camera angle in ``[start, stop]``, tuned by the exchange method.

    The tuning solves on a working set of angles, checks the tuned gains at
    every angle of the dense set (``resolution`` apart, at full resolution on
    the compiled back end), adds the worst violators to the working set and
    solves again from the gains it has, until the dense check meets the
    limits or ``max_rounds`` solves have run (``docs/tuning.md``).  Made by
    :func:`theta_range`, which checks its arguments.

    Parameters
    ----------
    start, stop : float
        The range of camera angles in degrees (``stop >= start``).
    resolution : float
        Largest spacing of the dense check's angles, in degrees (0 < r <= 1).
    working : tuple of float
        The first working set's angles (default the ends and the midpoint).
    per_round : int
        Violators at most added to the working set after a round (each the
        worst of its stretch of the range).
    max_rounds : int
        Solves at most (the first one included).
    """

    start: float
    stop: float
    resolution: float = 1.0
    working: tuple[float, ...] = ()
    per_round: int = 2
    max_rounds: int = 5

    def dense_angles(self) -> np.ndarray:
        """The dense check's angles: the ends and evenly between, ``resolution`` apart or less."""
        n = max(math.ceil((self.stop - self.start) / self.resolution - 1e-9), 0) + 1
        return np.linspace(self.start, self.stop, n) if n > 1 else np.array([self.start])

    def cameras(self, angles: Sequence[float] | None = None) -> list[dict]:
        """Scenario overrides at ``angles`` (default the working set), as :func:`theta_cameras`'.

        Parameters
        ----------
        angles : sequence of float, optional
            Camera angles in degrees.
        """
        return [_theta_override(t) for t in (self.working if angles is None else angles)]

    def with_working(self, angles: Sequence[float]) -> CameraRange:
        """The same range with ``angles`` added to its working set (in order, once each).

        Parameters
        ----------
        angles : sequence of float
            Camera angles in degrees.
        """
        merged = sorted({float(t) for t in (*self.working, *angles)})
        return dataclasses.replace(self, working=tuple(merged))


def theta_range(
    start: float,
    stop: float,
    *,
    resolution: float = 1.0,
    working: Sequence[float] | None = None,
    per_round: int = 2,
    max_rounds: int = 5,
) -> CameraRange:
    """Every camera angle in ``[start, stop]`` (degrees), a continuous ``cameras`` set.

    A :class:`TuneProblem` over it meets its limits at every angle of the
    range as far as a check every ``resolution`` degrees tells, by the
    exchange method (``visctrl tune --theta=START:STOP``, ``docs/tuning.md``).

    Parameters
    ----------
    start, stop : float
        The range in degrees, both included (``stop >= start``).
    resolution : float
        Largest spacing of the dense check's angles (0 < ``resolution`` <= 1 degree).
    working : sequence of float, optional
        The first working set's angles, inside the range (default ``start``,
        the midpoint and ``stop``).
    per_round : int
        Violators at most added to the working set after each solve (>= 1).
    max_rounds : int
        Solves at most, the first included (>= 1); the tuning stops there
        whether or not the dense check holds.

    Returns
    -------
    CameraRange

    Raises
    ------
    TuneError
        Naming the argument that is out of range, or if the dense check has
        more than ``limits().max_cameras`` cameras.

    Examples
    --------
    >>> r = theta_range(-150, 150)
    >>> r.working, len(r.dense_angles())
    ((-150.0, 0.0, 150.0), 301)
    >>> r.cameras()[0]
    {'camera': {'theta_deg': -150.0}}
    """
    values = (start, stop, resolution)
    if any(isinstance(v, bool) or not isinstance(v, (int, float, np.number)) for v in values):
        raise TuneError(f"theta_range: expected numbers, got {start!r}, {stop!r}, {resolution!r}")
    if not all(math.isfinite(v) for v in values) or stop < start:
        raise TuneError(f"theta_range: need finite start <= stop, got {start}, {stop}")
    if not 0 < resolution <= 1:
        raise TuneError(f"theta_range: resolution must be in (0, 1] degree, got {resolution}")
    for key, v in (("per_round", per_round), ("max_rounds", max_rounds)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise TuneError(f"theta_range: {key} must be an integer >= 1, got {v!r}")
        check_count(f"theta_range: {key}", v, "max_iterations", key, error=TuneError)
    start, stop = float(start), float(stop)
    if working is None:
        working = (start, (start + stop) / 2, stop)
    working = sorted({float(t) for t in working})
    if not working or not all(start <= t <= stop for t in working):
        raise TuneError(f"theta_range: working angles must be inside [{start:g}, {stop:g}]")
    rng = CameraRange(start, stop, float(resolution), tuple(working), int(per_round),
                      int(max_rounds))  # fmt: skip
    n = rng.dense_angles().size
    advice = f"{start:g} to {stop:g} every {resolution:g} degree; use a coarser resolution"
    check_count("theta_range", n, "max_cameras", "cameras", advice, error=TuneError)
    return rng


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
    except (ScenarioError, UsageError) as err:  # it speaks of the command line's options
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


# ----------------------------------------------------------------------------- gains
def known_gains() -> tuple[str, ...]:
    """Every gain name a tuning knows: each registered law's, then the robot's.

    Examples
    --------
    >>> known_gains()
    ('k1', 'k0', 'kp', 'kv')
    """
    names = [g for law in laws() for g in (law.gains or {})]
    return tuple(dict.fromkeys([*names, *ROBOT_GAINS]))


def _loop_gains(scenario: Scenario) -> dict[str, tuple[str, str, tuple[str, ...]]]:
    """The gains of ``scenario``'s loop: ``{name: (section, key, loop labels)}``, in order.

    The law's, as its registry entry declares them (each a ``[controller]``
    key whose values its labels take in order), then the robot's, where the
    loop has a joint PD.
    """
    law = get_law(scenario.controller.law)
    labels = set(_loop_param_labels(scenario))
    out = {}
    for name, params in (law.gains or {}).items():
        section = "controller" if name in _CONTROLLER_KEYS else "controller.params"
        value = _section(scenario, section).get(name)
        size = len(value) if isinstance(value, tuple) else 1
        if not (isinstance(value, (tuple, float)) and size == len(params)):
            raise TuneError(
                f"gains: the {law.name!r} law's gain {name!r} is no [controller] key or "
                f"parameter of {len(params)} number(s), one for each parameter it sets"
            )
        full = tuple(f"controller.{p}" for p in params)
        missing = [p for p in full if p not in labels]
        if missing:
            raise TuneError(
                f"gains: the {law.name!r} law's gain {name!r} sets "
                f"{missing[0].split('.', 1)[1]!r}, which its block has no parameter of"
            )
        out[name] = (section, name, full)
    n = scenario.arm.n
    for name in ROBOT_GAINS:
        for block in _ROBOT_BLOCKS:
            full = tuple(f"{block}.{name}_{j}" for j in range(n))
            if all(p in labels for p in full):
                out[name] = ("robot", name, full)
                break
    return out


def _loop_param_labels(scenario: Scenario) -> tuple[str, ...]:
    # ``system.param`` of the loop's runtime parameters (the loop is built once
    # per structure and kept).
    return compiled_for(scenario, jit=False).param_labels


def _gain_sized(key: str, value: float, *, both_ways: bool = False) -> None:
    """Refuse ``value`` beyond ``limits().max_gain`` (and below its inverse, ``both_ways``)."""
    bound = _limits().max_gain
    if value > bound or (both_ways and value < 1.0 / bound):
        span = f"outside [{1.0 / bound:g}, {bound:g}]" if both_ways else f"beyond {bound:g}"
        raise TuneError(f"{key}: {value:g} is {span} ({limit_hint('max_gain')})")


def _default_gains(scenario: Scenario) -> tuple[str, ...]:
    """Every gain of the loop; refused where the law declares none, or the loop has none."""
    law = get_law(scenario.controller.law)
    present = tuple(_loop_gains(scenario))
    if law.gains is None:
        robot = f"; name the robot's ({', '.join(present)}) to tune them alone" if present else ""
        raise TuneError(
            f"gains: the {law.name!r} law declares no tunable gains "
            f"(register_law(..., gains=...)){robot}"
        )
    if not present:
        raise TuneError(
            f"gains: the loop ({law.name!r} law, {scenario.robot.model} arm) has none of the "
            f"gains a tuning sets ({', '.join(known_gains())})"
        )
    return present


# ----------------------------------------------------------------------------- problem
@dataclass(frozen=True)
class TuneProblem:
    """What to tune: gains, objective, limits, cameras and bounds (no solver settings).

    Parameters
    ----------
    scenario : Scenario
        The loop and its starting gains.
    gains : sequence of str, optional
        Gain names (``"kp"`` moves every joint's ``kp``) or single gains
        (``"kp_0"``): the law's, as its registry entry declares them
        (``k1``, ``k0`` of the built-in PI laws), and the robot's ``kp``,
        ``kv`` under the joint PD; default every gain the loop has.
    objective : {'ise', 'itae'}
        ``ise``: integral of ``|xs - xsd|^2`` (px^2 s); ``itae``: of
        ``t |xs - xsd|`` (px s^2).  Summed or maximised over the cameras.
    effort : float
        Weight on the integral of ``|tau|^2`` (dynamic) or ``|u|^2``
        (kinematic), added to each camera's objective.
    limits : mapping, optional
        ``{"tau": 200.0}``: bounds on the peaks, a number or one per joint
        (``visctrl.tuning.LIMIT_KINDS``); default ``visctrl.tuning.default_limits``.
    cameras : sequence or CameraRange, optional
        Scenario overrides (``visctrl.tuning.theta_cameras``, ``visctrl.tuning.random_cameras``),
        camera-key mappings or :class:`CameraSpec`; or a continuous range of
        angles (``visctrl.tuning.theta_range``), tuned by the exchange method
        on its working set; default the scenario's own.
    worst_case : bool
        Minimise the largest camera objective (an epigraph variable) instead of the sum.
    bounds : mapping
        ``{"kp": (100.0, 1e5)}``: bounds of a gain name (a group's bound applies
        to each of its joints); unset gains may move a factor ``span``
        either way from their start.
    span : float
        The default bound factor (> 1).
    settle : float, optional
        Seconds at the end of the run over which the ``err_final`` limit holds
        at every sample (0: at the last one only), shorter than the run;
        default ``DEFAULT_SETTLE``, or a sixth of a shorter run than six
        times that.
    """

    scenario: Scenario
    gains: tuple[str, ...] | None = None
    objective: str = "ise"
    effort: float = 0.0
    limits: Mapping[str, float | Sequence[float]] | None = None
    cameras: Sequence | CameraRange | None = None
    worst_case: bool = False
    bounds: Mapping[str, tuple[float, float]] = field(default_factory=dict)
    span: float = 100.0
    settle: float | None = None

    def __post_init__(self):
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"scenario: expected a Scenario, got {type(self.scenario).__name__}")
        c = self.cameras
        if isinstance(c, CameraRange):  # checked as theta_range checks its arguments
            again = theta_range(c.start, c.stop, resolution=c.resolution, working=c.working or None,
                                per_round=c.per_round, max_rounds=c.max_rounds)  # fmt: skip
            object.__setattr__(self, "cameras", again)
        if isinstance(self.cameras, Sequence) and not isinstance(self.cameras, (str, bytes)):
            # The count first: every camera is a scenario to check and a rollout to run.
            check_count("cameras", len(self.cameras), "max_cameras", "cameras", error=TuneError)
        if self.gains is None:
            object.__setattr__(self, "gains", _default_gains(self.scenario))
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
        duration = self.scenario.simulation.duration
        if self.settle is None:
            object.__setattr__(self, "settle", min(DEFAULT_SETTLE, duration / 6))
        if not (isinstance(self.settle, (int, float)) and not isinstance(self.settle, bool)
                and math.isfinite(self.settle) and 0 <= self.settle < duration):  # fmt: skip
            raise TuneError(
                f"settle: expected seconds in [0, {duration:g}) (the run's length), "
                f"got {self.settle!r}"
            )
        object.__setattr__(self, "settle", float(self.settle))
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
        outside = [e.name for e, g, a, b in zip(self.entries(), self.start(), lo, hi, strict=True)
                   if not a <= g <= b]  # fmt: skip
        if outside:
            warnings.warn(
                f"bounds: the start of {', '.join(outside)} is outside its bounds; "
                f"the tuning starts from inside them, the given gains stay the 'before' run",
                stacklevel=3,
            )
        self.camera_scenarios()

    # -- gains
    def entries(self) -> list[TunedGain]:
        """Every tuned scalar gain, in order: its name, scenario key, joint and loop label."""
        sc = self.scenario
        loop, known = _loop_gains(sc), known_gains()
        out, seen = [], set()
        for name in self.gains:
            group, sep, index = name.rpartition("_")
            if name in known or name in loop:
                group, index = name, ""
            elif not (sep and index.isdigit() and (group in known or group in loop)):
                raise TuneError(
                    f"gains: unknown gain {name!r}; expected {', '.join(known)} or one "
                    f"joint's, as kp_0"
                )
            if group not in loop:
                undeclared = get_law(sc.controller.law).gains is None and group not in ROBOT_GAINS
                raise TuneError(
                    f"gains: {name!r} is not a gain of this scenario's loop "
                    f"(robot.model {sc.robot.model!r}, law {sc.controller.law!r}"
                    + (", which declares no tunable gains)" if undeclared else ")")
                )
            section, key, labels = loop[group]
            joints = range(len(labels)) if not index else [int(index)]
            for j in joints:
                if j >= len(labels):
                    raise TuneError(
                        f"gains: {name!r} is not a gain of this scenario's loop "
                        f"(robot.model {sc.robot.model!r}, law {sc.controller.law!r})"
                    )
                if labels[j] in seen:
                    raise TuneError(f"gains: {group}_{j} is named twice")
                seen.add(labels[j])
                out.append(TunedGain(f"{group}_{j}", section, key, j, labels[j]))
        return out

    def start(self) -> np.ndarray:
        """The starting value of every tuned gain."""
        return np.array([_values(self.scenario, e.section, e.key)[e.joint] for e in self.entries()])

    def gain_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of every tuned gain (all > 0: gains are tuned on a log scale)."""
        entries, g0 = self.entries(), self.start()
        # No further than a scenario takes them: the tuned scenario is one.
        lo, hi = g0 / self.span, np.minimum(g0 * self.span, _limits().max_gain)
        names = {e.name for e in entries} | {e.key for e in entries}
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
                if name in (e.name, e.key):
                    lo[i], hi[i] = a, b
        return lo, hi

    def groups(self) -> list[list[int]]:
        """For each name of ``gains``, the indices of the scalar gains it moves."""
        entries = self.entries()
        return [[i for i, e in enumerate(entries) if g in (e.name, e.key)] for g in self.gains]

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
        if isinstance(self.cameras, CameraRange):  # its working set
            return self._scenarios(self.cameras.cameras())
        if isinstance(self.cameras, (str, bytes)) or not isinstance(self.cameras, Sequence):
            raise TuneError("cameras: expected a list of cameras")
        if not self.cameras:
            raise TuneError("cameras: the set is empty")
        return self._scenarios(self.cameras)

    def dense_scenarios(self) -> list[Scenario]:
        """The scenario at each angle of a camera range's dense check (:class:`CameraRange`).

        Raises
        ------
        TuneError
            If the problem's cameras are no range.
        """
        if not isinstance(self.cameras, CameraRange):
            raise TuneError("cameras: a dense check needs a camera range (theta_range)")
        return self._scenarios(self.cameras.cameras(self.cameras.dense_angles()))

    def _scenarios(self, cameras: Sequence) -> list[Scenario]:
        out = []
        for i, item in enumerate(cameras):
            override = _camera_override(item, i)
            try:
                out.append(self.scenario.replace(**override))
            except ScenarioError as err:
                raise TuneError(f"cameras[{i}]: {err}") from None
        return out

    def with_gains(self, values: np.ndarray, scenario: Scenario | None = None) -> Scenario:
        """``scenario`` (default the problem's) with the tuned gains set to ``values``.

        Parameters
        ----------
        values : numpy.ndarray
            One value per tuned scalar gain, in the order of :meth:`entries`
            (a joint's gain in its key's units: ``kp`` in N m/rad, say).
        scenario : Scenario, optional
            The scenario to change (one of :meth:`camera_scenarios`, say);
            the problem's by default.  Its other gains are kept.

        Returns
        -------
        Scenario

        Raises
        ------
        ScenarioError
            For a value the scenario refuses (not positive, beyond
            ``limits().max_gain``), naming the key.
        """
        sc = self.scenario if scenario is None else scenario
        changes: dict[str, dict[str, list]] = {}
        for e, v in zip(self.entries(), values, strict=True):
            current = changes.setdefault(e.section, {}).setdefault(
                e.key, list(_values(sc, e.section, e.key))
            )
            current[e.joint] = float(v)
        scalar = {(s, k) for s, kv in changes.items() for k in kv
                  if not isinstance(_section(sc, s)[k], tuple)}  # fmt: skip
        sections = {s: {k: v[0] if (s, k) in scalar else tuple(v) for k, v in kv.items()}
                    for s, kv in changes.items()}  # fmt: skip
        own = sections.pop("controller.params", None)
        if own is not None:  # the law's own parameters: the whole table, changed
            sections.setdefault("controller", {})["params"] = {**sc.controller.params, **own}
        return sc.replace(**sections)

    def objective_value(self, J: np.ndarray) -> float:
        """The problem's objective from the cameras' (their sum or, ``worst_case``, the largest).

        Parameters
        ----------
        J : numpy.ndarray
            Each camera's objective, in the order of :meth:`camera_scenarios`.

        Returns
        -------
        float
        """
        return float(np.max(J) if self.worst_case else np.sum(J))


def _values(scenario: Scenario, section: str, key: str) -> tuple[float, ...]:
    """A gain's values in ``scenario``: a scalar key as one value."""
    value = _section(scenario, section)[key]
    return tuple(value) if isinstance(value, tuple) else (float(value),)


#: The keys of ``[controller]`` itself; a law's other gains are its own parameters.
_CONTROLLER_KEYS = {f.name for f in dataclasses.fields(ControllerSpec)} - {"law", "params"}


def _section(scenario: Scenario, section: str) -> Mapping:
    """The keys of ``section`` (``controller.params``: the law's own parameters) by name."""
    if section == "controller.params":
        return scenario.controller.params
    spec = getattr(scenario, section)
    return {f.name: getattr(spec, f.name) for f in dataclasses.fields(spec)}
