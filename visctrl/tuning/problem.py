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

from ..errors import ScenarioError, TuneError
from ..registry.entries import get_law, laws
from ..run.batch import compiled_for
from ..scenario.bounds import check_count, limit_hint
from ..scenario.bounds import limits as _limits
from ..scenario.camera import NOISE_BAND, SETTLED_PX
from ..scenario.sections import ControllerSpec
from ..scenario.spec import Scenario
from .cases import CameraRange, camera_override, theta_range

__all__ = [
    "TuneProblem",
    "TunedGain",
    "default_limits",
    "known_gains",
    "OBJECTIVES",
    "LIMIT_KINDS",
    "ROBOT_GAINS",
    "DEFAULT_TAU_MAX",
    "DEFAULT_ERR_FINAL",
    "DEFAULT_SETTLE",
    "DEFAULT_DAMPING",
    "IMAGE_AXIS_GAINS",
    "NOISE_ERR_FACTOR",
    "default_err_final",
]

#: Objectives: integral of the squared image-error norm, or of time times its norm.
OBJECTIVES = ("ise", "itae")

#: Limits: ``tau`` peak joint torque per joint (N m), ``dq`` peak joint speed per
#: joint (rad/s), ``u`` peak norm of the Cartesian command (m/s), ``err_final``
#: the image error's norm over the last ``settle`` seconds of the run (px), so
#: that the loop has settled rather than passes through the limit at the end;
#: ``damping`` the least damping ratio of each joint PD loop, ``kv / (2 sqrt(kp
#: M_jj(q)))`` with the inertia ``M_jj`` its joint moves at each instant.
LIMIT_KINDS = ("tau", "dq", "u", "err_final", "damping")

#: The robot's gains (``robot.kp``, ``robot.kv``): those of its joint PD, whose
#: parameters ``kp_i``, ``kv_i`` are the ``joint_pd`` block's, or the ``arm``
#: block's in a sampled loop, which fuses the joint PD into its arm's frame map.
ROBOT_GAINS = ("kp", "kv")
_ROBOT_BLOCKS = ("joint_pd", "arm")

#: The default torque limit (N m): a two-link arm of the paper's size has
#: drives of a few hundred.
DEFAULT_TAU_MAX = 200.0

#: The default bound on the settled image error (px) on a camera without noise
#: (``visctrl.scenario.camera.SETTLED_PX``, a sweep's tolerance too).
DEFAULT_ERR_FINAL = SETTLED_PX

#: On a noisy camera the settled error is bounded by this many times its spread
#: (``camera.noise_level``), where that is above ``DEFAULT_ERR_FINAL``: the loop
#: follows its noisy measurements, and no gain settles it below their spread.
NOISE_ERR_FACTOR = NOISE_BAND

#: The default least damping ratio of each joint PD loop: a lightly damped
#: joint loop rings in the torque and the image error.
DEFAULT_DAMPING = 0.5

#: The default settling time (s): the error stays below its bound over the
#: whole last second of the run (the last sixth of a run shorter than 6 s).
DEFAULT_SETTLE = 1.0

#: Random starts ``visctrl tune`` runs the tuned gains from but does not tune
#: for (``--check-starts``), drawn after its ``--starts``.
DEFAULT_CHECK_STARTS = 8


#: Gains that act on the screen's two axes (the PI laws' ``K1``, ``K0``):
#: tuned by default as one factor on both axes (``TuneProblem.shared``).
#: The camera's rotation is unknown, so no screen axis is special: gains that
#: differ between the axes give a loop whose response turns with the camera,
#: tuned to the angles of the set.
IMAGE_AXIS_GAINS = ("k1", "k0")


class TunedGain(NamedTuple):
    """One tuned gain: ``kp_0`` is ``robot.kp[0]``, the loop's ``joint_pd.kp_0``.

    A shared gain (``k1`` on both screen axes) is one value that sets
    ``joint`` and ``label``, and each of ``also``'s ``(joint, label, ratio)``
    at ``ratio`` times it (their ratio at the start).
    """

    name: str
    section: str
    key: str
    joint: int
    label: str
    also: tuple[tuple[int, str, float], ...] = ()

    def targets(self) -> list[tuple[int, str, float]]:
        """Every ``(joint, label, ratio)`` this gain sets, itself first at ratio 1."""
        return [(self.joint, self.label, 1.0), *self.also]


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
    ``DEFAULT_TAU_MAX``; and each joint PD's damping ratio at least
    ``DEFAULT_DAMPING``.

    Parameters
    ----------
    scenario : Scenario
        The scenario to tune.

    Examples
    --------
    >>> import visctrl
    >>> default_limits(visctrl.Scenario.paper("dynamic"))
    {'tau': 200.0, 'err_final': 0.05, 'damping': 0.5}
    >>> default_limits(visctrl.Scenario.paper())
    {'err_final': 0.05}
    >>> default_limits(visctrl.Scenario.paper("dynamic").replace(robot={"tau_max": [150, 90]}))
    {'tau': [150.0, 90.0], 'err_final': 0.05, 'damping': 0.5}
    """
    out: dict = {}
    if scenario.robot.model == "dynamic":
        own = scenario.robot.tau_max
        out["tau"] = DEFAULT_TAU_MAX if own is None else [float(v) for v in own]
    out["err_final"] = default_err_final(scenario)
    if scenario.robot.model == "dynamic":
        out["damping"] = DEFAULT_DAMPING
    return out


def default_err_final(scenario: Scenario) -> float:
    """The default bound on the settled image error (px): ``DEFAULT_ERR_FINAL``, or the noise's.

    On a sampled camera with ``noise_px`` or ``quantize`` the bound is
    ``NOISE_ERR_FACTOR`` times the measurement's spread (``noise_level``)
    where that is larger: the loop follows its noisy measurements
    (``CameraSpec.settled_px``).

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
    return scenario.camera.settled_px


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
        if name in ROBOT_GAINS:
            # A tuning names the joint PD's gains by these: it would set those instead.
            raise TuneError(
                f"gains: the {law.name!r} law's gain {name!r} is named as the joint PD's "
                "[robot] gain; register it under a name of its own"
            )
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
    starts : sequence of sequence of float, optional
        Starting configurations (rad) besides each camera's own start (and
        the scenario's ``arm.starts``): each camera is a case from each of
        them, and the limits hold in every case
        (``visctrl.tuning.random_starts``).
    settle : float, optional
        Seconds at the end of the run over which the ``err_final`` limit holds
        at every sample (0: at the last one only), shorter than the run;
        default ``DEFAULT_SETTLE``, or a sixth of a shorter run than six
        times that.
    shared : sequence of str, optional
        Gain names of ``gains`` tuned as one factor on all their axes or
        joints, which keep their ratio at the start (reported under the
        name, ``k1``); default those of ``IMAGE_AXIS_GAINS`` that ``gains``
        names whole; ``()`` tunes each axis on its own (``k1_0``, ``k1_1``).
    check_starts : sequence of sequence of float, optional
        Starting configurations (rad) the tuned gains are run from but not
        tuned for, at each camera (over a range, every ``COARSE``-th angle of
        its dense set): the result says which hold the limits
        (``visctrl.tuning.check.start_check``), a start being part of the
        problem the tuning solves.
    bumpless : bool
        Tune the law started bumpless (``controller.bumpless`` set on in
        ``scenario``, and so in the tuned scenario), where it is a PI law
        with ``k0 > 0``: a step at the start is a torque kick that no damped
        joint loop holds under a torque limit.  ``False`` tunes the
        scenario's law as it is.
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
    starts: Sequence[Sequence[float]] = ()
    settle: float | None = None
    shared: Sequence[str] | None = None
    check_starts: Sequence[Sequence[float]] = ()
    bumpless: bool = True

    def __post_init__(self):
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"scenario: expected a Scenario, got {type(self.scenario).__name__}")
        if not isinstance(self.bumpless, (bool, np.bool_)):
            raise TuneError(f"bumpless: expected True or False, got {self.bumpless!r}")
        object.__setattr__(self, "bumpless", bool(self.bumpless))
        c = self.scenario.controller
        if self.bumpless and not c.bumpless and min(c.k0) > 0 and get_law(c.law).bumpless:
            bumpless = self.scenario.replace(controller={"bumpless": True})
            object.__setattr__(self, "scenario", bumpless)
        c = self.cameras
        if isinstance(c, CameraRange):  # checked as theta_range checks its arguments
            again = theta_range(c.start, c.stop, resolution=c.resolution, working=c.working or None,
                                per_round=c.per_round, max_rounds=c.max_rounds)  # fmt: skip
            object.__setattr__(self, "cameras", again)
        self._check_starts()
        if isinstance(self.cameras, Sequence) and not isinstance(self.cameras, (str, bytes)):
            # The count first: every case is a scenario to check and a rollout to run.
            starts = len(self.start_configurations())
            what = "cameras" if starts == 1 else "cases (cameras times starts)"
            check_count("cameras", len(self.cameras) * starts, "max_cameras", what, error=TuneError)
        if self.gains is None:
            object.__setattr__(self, "gains", _default_gains(self.scenario))
        if isinstance(self.gains, str):
            object.__setattr__(self, "gains", tuple(g for g in self.gains.split(",") if g))
        object.__setattr__(self, "gains", tuple(str(g).strip() for g in self.gains))
        if not self.gains:
            raise TuneError("gains: name at least one gain")
        self._check_shared()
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

    def _check_shared(self) -> None:
        shared = self.shared
        if shared is None:
            shared = [g for g in IMAGE_AXIS_GAINS if g in self.gains]
        if isinstance(shared, str):
            shared = [g for g in shared.split(",") if g]
        if not isinstance(shared, Sequence):
            raise TuneError(f"shared: expected a list of gain names, got {shared!r}")
        shared = tuple(str(g).strip() for g in shared)
        whole = set(_loop_gains(self.scenario)) | set(known_gains())
        for name in shared:
            if name not in self.gains or name not in whole:
                raise TuneError(
                    f"shared: {name!r} is not a gain name of gains ({', '.join(self.gains)}) "
                    f"that moves several axes or joints, as k1"
                )
        object.__setattr__(self, "shared", shared)

    def _check_starts(self) -> None:
        for key in ("starts", "check_starts"):
            starts = getattr(self, key)
            if starts is None:
                starts = ()
            if isinstance(starts, (str, bytes)) or not isinstance(starts, Sequence):
                raise TuneError(f"{key}: expected a list of joint configurations, got {starts!r}")
            check_count(key, len(starts), "max_cameras", "starts", error=TuneError)
            n, out = self.scenario.arm.n, []
            for i, q in enumerate(starts):
                try:  # checked as the scenario checks its own q0
                    arm = dataclasses.replace(self.scenario.arm, q0=q, starts=())
                except ScenarioError as err:
                    raise TuneError(f"{key}[{i}]: {str(err).partition(': ')[2]}") from None
                out.append(arm.q0)
            if any(len(q) != n for q in out):  # pragma: no cover - the arm refuses it first
                raise TuneError(f"{key}: expected {n} joint angles a start")
            object.__setattr__(self, key, tuple(out))

    def start_configurations(self) -> list[tuple[float, ...] | None]:
        """Each case's start at a camera: ``None`` its own, then the scenario's and the problem's.

        The scenario's ``arm.starts`` and the problem's ``starts``, each once, in order.
        """
        extra = [q for q in (*self.scenario.arm.starts, *self.starts) if q != self.scenario.arm.q0]
        return [None, *dict.fromkeys(extra)]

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
            if name in self.shared and len(labels) > 1:
                # One value, the largest start's; the others at their ratio to it.
                v = _values(sc, section, key)
                ref = int(np.argmax(np.abs(v)))
                if v[ref] == 0:
                    raise TuneError(
                        f"gains: {name} starts at 0 on every axis, and gains are tuned on a "
                        f"log scale; give it a start > 0"
                    )
                others = [j for j in range(len(labels)) if j != ref]
                also = tuple((j, labels[j], v[j] / v[ref]) for j in others)
                out.append(TunedGain(name, section, key, ref, labels[ref], also))
                continue
            out.extend(TunedGain(f"{group}_{j}", section, key, j, labels[j]) for j in joints)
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
            if kind in ("tau", "dq", "damping") and sc.robot.model != "dynamic":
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

    def row_limits(self) -> dict[str, np.ndarray]:
        """Each limit as the bound its signal's peak stays at or below, one per joint.

        As :meth:`limit_vectors`, but a ``damping`` ratio ``zeta`` as the
        bound ``1 / (4 zeta^2)`` on ``kp M_jj(q) / kv^2``, the signal the
        rollout and the checks read, so that every limit is a peak below a bound.
        """
        out = self.limit_vectors()
        if "damping" in out:
            out["damping"] = 1.0 / (4.0 * out["damping"] ** 2)
        return out

    # -- cameras
    def camera_scenarios(self) -> list[Scenario]:
        """The scenario of each case: each camera of the set from each start, camera by camera."""
        if self.cameras is None:  # the scenario's own camera, from every start
            return self._scenarios([{}])
        if isinstance(self.cameras, CameraRange):  # its working set
            return self._scenarios(self.cameras.cameras())
        if isinstance(self.cameras, (str, bytes)) or not isinstance(self.cameras, Sequence):
            raise TuneError("cameras: expected a list of cameras")
        if not self.cameras:
            raise TuneError("cameras: the set is empty")
        return self._scenarios(self.cameras)

    def dense_scenarios(self, angles: Sequence[float] | None = None) -> list[Scenario]:
        """Each case of a camera range's dense check: every angle from every start.

        Parameters
        ----------
        angles : sequence of float, optional
            The angles (degrees); default the range's dense set.

        Raises
        ------
        TuneError
            If the problem's cameras are no range.
        """
        if not isinstance(self.cameras, CameraRange):
            raise TuneError("cameras: a dense check needs a camera range (theta_range)")
        if angles is None:
            angles = self.cameras.dense_angles()
        return self._scenarios(self.cameras.cameras(angles))

    def check_scenarios(self, every: int = 1) -> list[Scenario]:
        """Each case of the start check: each camera from each of ``check_starts``.

        Over a camera range, every ``every``-th angle of its dense set; of a
        set, each of its cameras.

        Parameters
        ----------
        every : int
            Over a range, the dense angles' stride.
        """
        if isinstance(self.cameras, CameraRange):
            cameras = self.cameras.cameras(self.cameras.dense_angles()[::every])
        else:
            cameras = [{}] if self.cameras is None else self.cameras
        return self._scenarios(cameras, self.check_starts)

    def _scenarios(self, cameras: Sequence, starts=None) -> list[Scenario]:
        # Camera by camera, each from every start (its own first).
        out = []
        starts = self.start_configurations() if starts is None else starts
        for i, item in enumerate(cameras):
            override = camera_override(item, i)
            try:
                at = self.scenario.replace(**override)
            except ScenarioError as err:
                raise TuneError(f"cameras[{i}]: {err}") from None
            for j, q in enumerate(starts):
                try:
                    out.append(at if q is None else at.replace(arm={"q0": q}))
                except ScenarioError as err:  # pragma: no cover - checked as a start
                    raise TuneError(f"cameras[{i}], starts[{j - 1}]: {err}") from None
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
            for j, _, ratio in e.targets():
                current[j] = float(v) * ratio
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
