"""Scenario description: frozen dataclasses with every default in one place, and a TOML reader.

A scenario describes a problem (camera, arm, reference, controller, identifier,
robot model, simulation settings) and nothing about how it is solved.  Every
value is checked on construction; a bad one raises :class:`ScenarioError`
whose one-line message starts with the offending key (``camera.depth: ...``).
Sizes that would make a run hang, exhaust memory or overflow (output steps,
sub-steps, links, gains, pixels, camera jumps, file size, and the counts of a
tuning or a noise study) are bounded by :class:`Limits`, in one place:
:func:`set_limits` or the environment variable ``VISCTRL_LIMITS`` raise them.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import stat
import sys
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..errors import brief as _brief
from ..model.kinematics import SINGULARITY_TOL, kinematics_functions, reach_annulus
from ..model.shapes import SHAPES, path_point
from ..registry import entries as _registry
from ..signals import MODELS

__all__ = [
    "spec_arg",
    "ScenarioError",
    "Limits",
    "LIMITS",
    "limits",
    "set_limits",
    "limit_hint",
    "check_count",
    "check_seconds",
    "held_substeps",
    "MAX_FRAME_SUBSTEP",
    "CameraSpec",
    "CameraJump",
    "ArmSpec",
    "ReferenceSpec",
    "ControllerSpec",
    "IdentifierSpec",
    "RobotSpec",
    "SimulationSpec",
    "Scenario",
    "load_scenario",
    "as_scenario",
    "MODELS",
    "BACKENDS",
    "METHODS",
    "REACH_MARGIN",
]

BACKENDS = ("control", "fused", "compiled")
METHODS = ("auto", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
VELOCITY_SOURCES = ("measured", "command")
RESETS = ("never", "periodic", "residual")
#: Frames running whose residual misses before a ``residual`` reset.
RESET_FRAMES = 3
#: Estimators with a window of data (the ones a reset restarts).
WINDOWED_FORMS = ("paper", "double-integral", "least-squares")

#: The reference must stay this fraction of the arm's total reach inside the annulus.
REACH_MARGIN = 0.02

#: Longest RK4 sub-step of a block integrated over a frame (s), for accuracy.
MAX_FRAME_SUBSTEP = 1e-3

# Table 1 of the paper (inertias taken as kg m^2, as printed; see docs/errata.md).
_PAPER_LENGTHS = (0.3, 0.21)
_PAPER_ARM = dict(com_lengths=(0.21, 0.18), masses=(10.1, 3.1), inertias=(10.1, 3.1))
_PAPER_Q0 = (2.0, -1.5)


# ----------------------------------------------------------------------------- limits
@dataclass(frozen=True)
class Limits:
    """Bounds on a scenario, checked before any work starts.

    They keep a run's time, memory and numbers within reach: a value beyond
    one is refused with a :class:`ScenarioError` that names the key and the
    limit.  The limits in force are :func:`limits`: the module's
    ``LIMITS``, then the environment variable ``VISCTRL_LIMITS``, where set,
    which overrides them field by field (``VISCTRL_LIMITS="max_steps=1e7
    max_links=40"``, names separated by spaces or commas; the way to raise them
    for the command line).  From Python, :func:`set_limits` replaces
    ``LIMITS`` for the process.

    Attributes
    ----------
    max_steps : int
        Output steps of a run, ``simulation.duration / simulation.dt``.  Every
        step keeps each signal and state (8 bytes each, some 35 of them for the
        paper's dynamic loop: 0.6 GB at the default); the python-control back
        end takes about a millisecond a step, the compiled one microseconds.
    max_rk4_steps : int
        RK4 steps of a compiled run (output steps times sub-steps, explicit or
        from the loop's fastest mode), and of a sampled run (frames times the
        sub-steps of a frame).
    max_frame_substeps : int
        RK4 sub-steps over one frame of a block integrated under held inputs
        (a sampled loop's arm, an adaptive estimator's frame, :func:`visctrl.discretise`):
        each sub-step is unrolled into the frame's symbolic map, which takes
        about a millisecond a sub-step to build (and more to compile).  At the
        1 ms sub-step, frames of up to 1 s.
    max_links : int
        Links of an arm (and values of any per-joint list): every link adds
        to the symbolic kinematics and dynamics that each check and run builds.
    min_period_steps : float
        Output steps in one ``reference.period`` at least; a reference faster
        than its sampling is not tracked, and costs the integrator its period.
    max_length : float
        Metres: link lengths and the camera's optical axis.
    max_mass : float
        Kilograms, and kg m^2: link masses and inertias.
    max_pixels : float
        Pixels: any image coordinate (``beta``, the image centre, a screen
        reference, and the image of the arm's reach, ``|alpha| reach + |beta|``)
        and ``|alpha|`` (px/m); at 1e12 px a double still resolves 1e-4 px.
    min_alpha : float
        Smallest ``|alpha|`` and ``|prior_alpha|`` (px/m): the image must move.
    max_gain : float
        Gains and rates of the controller, the joint PD and the identifier; a
        tuning's gain bounds, ``span`` and ``effort``, and its limits (which
        lie within ``1 / max_gain`` and ``max_gain``).
    max_latency_frames : int
        ``camera.latency_frames``: every frame of delay is two states of the camera
        (and of each estimator, which aligns its velocity with the late frame).
    max_jumps : int
        ``camera.jump`` entries: every jump is a switch of the camera's
        expressions and a segment of the integration.
    max_cameras : int
        Cameras of a tuning (``cameras``, ``--theta``, ``--random``): each is a
        rollout in every evaluation of the problem.
    max_iterations : int
        Iterations of a tuning: IPOPT's ``max_iter``, the derivative-free
        baseline's ``max_evals`` and the ``recheck_rounds`` (IPOPT counts in a
        32-bit integer).
    max_grid_points : int
        Points of a tuning's coarse grid baseline, ``grid_points`` to the power
        of the tuned gain names: each point is a rollout at every camera.
    max_runs : int
        Noise draws of a noise study (``runs``, ``--runs``), and runs per law
        of a sweep (``max_runs``, ``--max-runs`` by default).
    max_batch : int
        Runs integrated side by side in one call (a batch's ``chunk``, a
        sweep's ``--chunk``): each holds its states, inputs and outputs over a
        chunk of steps, some 100 kB, while the call runs.
    max_wait_s : float
        Seconds of any timeout (``--connect-timeout``, ``--worker-timeout``):
        a wait longer than a day is no timeout.
    max_file_bytes : int
        Size of a scenario file read by :func:`visctrl.load_scenario`.
    max_depth : int
        Nesting of tables and lists in a scenario file.

    Examples
    --------
    >>> limits().max_links
    20
    >>> previous = set_limits(max_steps=10_000_000)
    >>> SimulationSpec(duration=5000.0).duration
    5000.0
    >>> _ = set_limits(previous)
    """

    max_steps: int = 2_000_000
    max_rk4_steps: int = 100_000_000
    max_frame_substeps: int = 1000
    max_links: int = 20
    min_period_steps: float = 10.0
    max_length: float = 1e3
    max_mass: float = 1e6
    max_pixels: float = 1e12
    min_alpha: float = 1e-6
    max_gain: float = 1e9
    max_latency_frames: int = 100
    max_jumps: int = 1000
    max_cameras: int = 1000
    max_iterations: int = 100_000
    max_grid_points: int = 10_000
    max_runs: int = 1_000_000
    max_batch: int = 4096
    max_wait_s: float = 86_400.0
    max_file_bytes: int = 1 << 20
    max_depth: int = 8

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            whole = f.type == "int"
            if whole:
                ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
                if not ok and isinstance(value, float) and value.is_integer():
                    value, ok = int(value), True
                value = int(value) if ok else value
            else:
                ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
                value = float(value) if ok else value
            if not ok or not value > 0 or (isinstance(value, float) and not math.isfinite(value)):
                kind = "a whole number" if whole else "a number"
                raise ScenarioError(f"limits.{f.name}: expected {kind} > 0, got {value!r}")
            object.__setattr__(self, f.name, value)
        if self.max_iterations > _MAX_INT32:
            raise ScenarioError(
                f"limits.max_iterations: at most {_MAX_INT32} (IPOPT counts its iterations in "
                f"a 32-bit integer), got {self.max_iterations}"
            )


#: The largest count IPOPT takes.
_MAX_INT32 = 2**31 - 1


#: The limits of this process (:func:`set_limits` replaces them).
LIMITS = Limits()

_LIMITS_ENV = "VISCTRL_LIMITS"


def limits() -> Limits:
    """The limits in force: ``LIMITS``, overridden by ``$VISCTRL_LIMITS`` where set.

    Raises
    ------
    ScenarioError
        If ``VISCTRL_LIMITS`` is malformed (the message names it).
    """
    text = os.environ.get(_LIMITS_ENV, "").strip()
    if not text:
        return LIMITS
    names = [f.name for f in dataclasses.fields(Limits)]
    changes = {}
    for item in text.replace(",", " ").split():
        name, sep, value = item.partition("=")
        if name not in names or not sep:
            raise ScenarioError(
                f"{_LIMITS_ENV}: {item!r} is not NAME=VALUE with NAME one of {', '.join(names)}"
            )
        try:
            changes[name] = float(value)
        except ValueError:
            raise ScenarioError(f"{_LIMITS_ENV}: {name} = {value!r} is not a number") from None
    try:
        return dataclasses.replace(LIMITS, **changes)
    except ScenarioError as err:
        # "limits.max_steps: ..." as "VISCTRL_LIMITS: max_steps: ...": the name the user wrote.
        raise ScenarioError(f"{_LIMITS_ENV}: {str(err).removeprefix('limits.')}") from None


def set_limits(new: Limits | None = None, /, **changes: float) -> Limits:
    """Replace ``LIMITS`` for this process; return the previous ones.

    Give a whole :class:`Limits`, or the fields to change
    (``set_limits(max_steps=10_000_000)``); ``set_limits(previous)`` restores.
    ``VISCTRL_LIMITS``, where set, still overrides them (:func:`limits`).
    """
    global LIMITS
    previous = LIMITS
    if new is not None and not isinstance(new, Limits):
        raise TypeError(f"new: expected a Limits, got {type(new).__name__}")
    LIMITS = dataclasses.replace(new or LIMITS, **changes)
    return previous


def limit_hint(name: str) -> str:
    """How a refusal names the limit ``name`` (a field of :class:`Limits`) and how to raise it.

    Examples
    --------
    >>> limit_hint("max_runs")
    'limits.max_runs; raise it with VISCTRL_LIMITS=max_runs=... or visctrl.scenario.set_limits'
    """
    if name not in _LIMIT_NAMES:
        raise ValueError(f"name: {name!r} is not a limit ({', '.join(_LIMIT_NAMES)})")
    verb = "lower" if name.startswith("min_") else "raise"
    return f"limits.{name}; {verb} it with VISCTRL_LIMITS={name}=... or visctrl.scenario.set_limits"


_LIMIT_NAMES = tuple(f.name for f in dataclasses.fields(Limits))


def check_count(
    key: str,
    count: Any,
    name: str,
    what: str,
    advice: str = "",
    *,
    error: type[ScenarioError] | None = None,
) -> int:
    """``count`` as an int, refused above the limit ``name`` with a message naming ``key``.

    Parameters
    ----------
    key : str
        What the user gave: a scenario key, an argument or an option.
    count : int or float
        The count, checked before the work it counts starts (a float may be
        beyond any int: ``inf`` is refused like any count over the limit).
    name : str
        The field of :class:`Limits` that bounds it.
    what : str
        What is counted, plural (``"cameras"``).
    advice : str, optional
        How to ask for less, put before the limit's name.
    error : type, optional
        The error raised, a :class:`ScenarioError` by default.

    Raises
    ------
    ScenarioError
        ``key: N what, more than LIMIT (advice; limits.NAME; raise it with ...)``.

    Examples
    --------
    >>> check_count("cameras", 12, "max_cameras", "cameras")
    12
    >>> check_count("cameras", 2000, "max_cameras", "cameras")
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: cameras: 2000 cameras, more than 1000 (limits.max_cameras; ...
    """
    bound = getattr(limits(), name)
    if not count <= bound:  # NaN too
        raise (error or ScenarioError)(
            f"{key}: {_count_text(count)} {what}, more than {_count_text(bound)} "
            f"({advice + '; ' if advice else ''}{limit_hint(name)})"
        )
    return int(count)


def check_seconds(key: str, value: Any, *, error: type[ScenarioError] | None = None) -> float:
    """A timeout in seconds: a finite number > 0 and at most ``limits().max_wait_s``.

    Examples
    --------
    >>> check_seconds("--worker-timeout", 60)
    60.0
    >>> check_seconds("--worker-timeout", 1e300)
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: --worker-timeout: 1e+300 s, more than 86400 s (limits...
    """
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and value > 0):
        raise (error or ScenarioError)(f"{key}: must be a finite number > 0, got {value!r}")
    bound = limits().max_wait_s
    if value > bound:
        raise (error or ScenarioError)(
            f"{key}: {value:g} s, more than {bound:g} s ({limit_hint('max_wait_s')})"
        )
    return float(value)


def _count_text(n: float) -> str:
    """A count as a message shows it: an int in full up to 15 digits, else to three digits."""
    if isinstance(n, (int, np.integer)):
        n = int(n)
        if abs(n) < 10**15:
            return str(n)
        return f"{float(n):.3g}" if n.bit_length() < 1000 else "too many"
    n = float(n)
    if n.is_integer() and abs(n) < 1e7:
        return str(int(n))
    return "too many" if math.isinf(n) else f"{n:.3g}"


def __getattr__(name: str):
    # LAWS and FORMS, kept for compatibility: the names in the registry now,
    # registered ones included (visctrl.registry.law_names, estimator_names).
    if name == "LAWS":
        return _registry.law_names()
    if name == "FORMS":
        return _registry.estimator_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ----------------------------------------------------------------------------- checks
def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ScenarioError(f"{key}: expected a number, got {_brief(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ScenarioError(f"{key}: number too large, got {value!r:.40}") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{key}: must be a finite number, got {value}")
    return value


def _positive(key: str, value: Any, *, strict: bool = True) -> float:
    value = _number(key, value)
    if value < 0 or (strict and value == 0):
        raise ScenarioError(f"{key}: must be {'> 0' if strict else '>= 0'}, got {value:g}")
    return value


def _at_most(key: str, value: float, bound: float, name: str, unit: str = "") -> float:
    """``value``, refused above the limit ``name`` (``bound``) in magnitude."""
    if abs(value) > bound:
        raise ScenarioError(
            f"{key}: {value:g}{unit} is beyond {bound:g}{unit}, not a physical value "
            f"({limit_hint(name)})"
        )
    return value


def _sized(key: str, value: Any) -> int:
    """The length of a list of values; anything but an ordered sequence is refused."""
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise ScenarioError(
            f"{key}: expected a list of numbers, got an array of shape {value.shape}"
        )
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        if isinstance(value, (set, frozenset)):
            kind = "a set, which has no order"
        elif isinstance(value, Mapping):
            kind = "a mapping"
        else:
            kind = _brief(value)
        raise ScenarioError(f"{key}: expected a list of numbers (a sequence), got {kind}")
    return len(value)


def _vector(key: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    _sized(key, value)
    if n is not None and len(value) != n:
        raise ScenarioError(f"{key}: expected {n} values, got {len(value)}")
    check_count(key, len(value), "max_links", "values", "the most links of an arm")
    return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))


def _positive_vector(key: str, value: Any, n: int | None = None, *, strict=True):
    vec = _vector(key, value, n)
    for i, v in enumerate(vec):
        _positive(f"{key}[{i}]", v, strict=strict)
    return vec


def _gain(key: str, value: Any, *, strict: bool = True) -> float:
    return _at_most(key, _positive(key, value, strict=strict), limits().max_gain, "max_gain")


def _gains(key: str, value: Any, n: int | None = None, *, strict: bool = True):
    vec = _positive_vector(key, value, n, strict=strict)
    bound = limits().max_gain
    for i, v in enumerate(vec):
        _at_most(f"{key}[{i}]", v, bound, "max_gain")
    return vec


def _bounded_vector(key: str, value: Any, n: int, bound: float, name: str, unit: str):
    vec = _vector(key, value, n)
    for i, v in enumerate(vec):
        _at_most(f"{key}[{i}]", v, bound, name, unit)
    return vec


def _alpha_range(key: str, alpha: float, how: str = "") -> None:
    lim = limits()
    if not lim.min_alpha <= abs(alpha) <= lim.max_pixels:
        name = "min_alpha" if abs(alpha) < lim.min_alpha else "max_pixels"
        raise ScenarioError(
            f"{key}: gives |alpha| = {abs(alpha):.3g} px/m{how}, outside "
            f"[{lim.min_alpha:g}, {lim.max_pixels:g}] px/m ({limit_hint(name)})"
        )


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ScenarioError(f"{key}: unknown value {value!r}; expected one of {', '.join(choices)}")
    return value


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


# ----------------------------------------------------------------------------- sections
@dataclass(frozen=True)
class CameraJump:
    """The camera is bumped at ``at`` (s) and keeps the new values from then on.

    Each jump starts from the camera as the previous one left it.

    Parameters
    ----------
    at : float
        Time of the jump (s), inside the run.
    theta_deg, scale, depth : float, optional
        New rotation (degrees), scale (px/m) and depth (m); ``None``: unchanged.
    optical_axis : (float, float), optional
        New optical-axis point (m); ``None``: unchanged.

    Examples
    --------
    >>> CameraSpec(jump=[{"at": 3.0, "theta_deg": 60.0}]).jump[0].changes()
    {'theta_deg': 60.0}
    """

    at: float
    theta_deg: float | None = None
    scale: float | None = None
    depth: float | None = None
    optical_axis: tuple[float, float] | None = None

    def __post_init__(self):
        _set(self, "at", _positive("camera.jump.at", self.at))
        if all(getattr(self, k) is None for k in _JUMP_KEYS):
            raise ScenarioError(
                f"camera.jump: the jump at {self.at:g} s changes nothing; give any of "
                f"{', '.join(_JUMP_KEYS)}"
            )
        if self.optical_axis is not None:
            _set(self, "optical_axis", _vector("camera.jump.optical_axis", self.optical_axis, 2))

    def changes(self) -> dict[str, Any]:
        """The keys the jump sets, for ``dataclasses.replace`` of a :class:`CameraSpec`."""
        return {k: getattr(self, k) for k in _JUMP_KEYS if getattr(self, k) is not None}


_JUMP_KEYS = ("theta_deg", "scale", "depth", "optical_axis")


def _jumps(value: Any) -> tuple[CameraJump, ...]:
    if isinstance(value, (Mapping, str, bytes)) or not isinstance(value, Sequence):
        raise ScenarioError(
            f"camera.jump: expected an array of tables ([[camera.jump]]), got {_brief(value)}"
        )
    check_count("camera.jump", len(value), "max_jumps", "jumps")
    out = []
    known = {f.name for f in dataclasses.fields(CameraJump)}
    for i, item in enumerate(value):
        if isinstance(item, CameraJump):
            out.append(item)
            continue
        if not isinstance(item, Mapping):
            raise ScenarioError(f"camera.jump[{i}]: expected a table, got {_brief(item)}")
        for key in item:
            if key not in known:
                raise ScenarioError(f"camera.jump[{i}].{key}: unknown key")
        if "at" not in item:
            raise ScenarioError(f"camera.jump[{i}].at: required (the time of the jump, s)")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in item.items()}
        out.append(CameraJump(**kwargs))
    times = [j.at for j in out]
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ScenarioError(f"camera.jump: times must increase, got {times}")
    return tuple(out)


def held_substeps(dt: float, key: str = "dt") -> int:
    """RK4 sub-steps over a frame of ``dt`` s, each at most :data:`MAX_FRAME_SUBSTEP` (1 ms).

    Refused beyond ``limits().max_frame_substeps`` (a :class:`ScenarioError`
    naming ``key``), before anything is built.

    Examples
    --------
    >>> held_substeps(0.01), held_substeps(0.0001)
    (10, 1)
    """
    n = dt / MAX_FRAME_SUBSTEP - 1e-9
    n = max(1, math.ceil(n)) if n < 2.0**62 else n  # not a count of any int beyond that
    return check_count(
        key,
        n,
        "max_frame_substeps",
        "RK4 sub-steps a frame",
        f"a frame of {dt:g} s in sub-steps of at most {MAX_FRAME_SUBSTEP:g} s",
    )


def _whole(key: str, value: Any, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ScenarioError(f"{key}: expected a whole number >= {minimum}, got {_brief(value)}")
    return int(value)


@dataclass(frozen=True)
class CameraSpec:
    """Fixed camera above the plane, ``x_s = alpha R(theta) f(q) + beta`` (eq. 4).

    Give the physical parameters (``scale``, ``focal_length``, ``depth``,
    ``theta_deg``, ``optical_axis``, ``image_center``) or ``alpha``,
    ``theta_deg``, ``beta`` directly.  ``alpha = scale * h``,
    ``h = focal_length / (focal_length - depth) < 0``.

    Parameters
    ----------
    scale : float
        ``alpha0`` (px/m), > 0 (``docs/errata.md`` 3).
    focal_length : float
        ``lambda`` (m), > 0.
    depth : float
        ``z`` (m), the camera's height above the plane; more than ``focal_length``.
    theta_deg : float
        Rotation about the optical axis (degrees).
    optical_axis : (float, float)
        ``O_R`` (m), where the optical axis meets the plane, in the robot frame.
    image_center : (float, float)
        ``C`` (px).
    alpha : float, optional
        ``alpha`` (px/m), < 0, in place of the physical parameters.
    beta : (float, float), optional
        ``beta`` (px), with ``alpha``; zero when omitted.
    frame_rate : float, optional
        Frames per second: a sampled camera, and a sampled loop
        (``docs/scenario.md``, "A real camera"); ``None`` is the continuous camera.
    latency_frames : int
        Frames between taking a frame and delivering it.
    noise_px : float
        Standard deviation of Gaussian pixel noise per axis (px).
    quantize : bool
        Round the delivered point to whole pixels.
    drop_rate : float
        Probability in [0, 1) that a frame is lost.
    seed : int
        Seed of the noise and the lost frames.
    jump : sequence of CameraJump or mappings
        Camera jumps (``[[camera.jump]]``), at increasing times.
    """

    scale: float = 75_000.0
    focal_length: float = 0.008
    depth: float = 1.5
    theta_deg: float = 30.0
    optical_axis: tuple[float, float] = (0.1, 0.1)
    image_center: tuple[float, float] = (0.0, 0.0)
    alpha: float | None = None
    beta: tuple[float, float] | None = None
    frame_rate: float | None = None
    latency_frames: int = 0
    noise_px: float = 0.0
    quantize: bool = False
    drop_rate: float = 0.0
    seed: int = 0
    jump: tuple[CameraJump, ...] = ()

    def __post_init__(self):
        _set(self, "theta_deg", _number("camera.theta_deg", self.theta_deg))
        self._check_sensor()
        if self.alpha is None:
            if self.beta is not None:
                raise ScenarioError("camera.beta: give beta together with alpha")
            _set(self, "scale", _positive("camera.scale", self.scale))
            _set(self, "focal_length", _positive("camera.focal_length", self.focal_length))
            depth = _positive("camera.depth", self.depth)
            if depth <= self.focal_length:
                raise ScenarioError(
                    f"camera.depth: must exceed focal_length ({self.focal_length:g} m), "
                    f"got {depth:g} m"
                )
            _set(self, "depth", depth)
            lim = limits()
            axis = _bounded_vector(
                "camera.optical_axis", self.optical_axis, 2, lim.max_length, "max_length", " m"
            )
            _set(self, "optical_axis", axis)
            center = _bounded_vector(
                "camera.image_center", self.image_center, 2, lim.max_pixels, "max_pixels", " px"
            )
            _set(self, "image_center", center)
            _alpha_range(
                "camera.scale",
                self.alpha_value,
                f" (scale {self.scale:g} * focal_length / (focal_length - depth))",
            )
            beta = self.beta_value
            if abs(beta) > lim.max_pixels:
                # Whichever of -xi O_R and C puts it there.
                shift = abs(beta - complex(*center))
                key = "optical_axis" if shift > abs(complex(*center)) else "image_center"
                raise ScenarioError(
                    f"camera.{key}: puts the robot's origin at {abs(beta):.3g} px on the "
                    f"screen, beyond {lim.max_pixels:g} px ({limit_hint('max_pixels')})"
                )
        else:
            for f in dataclasses.fields(self):
                if f.name in _CAMERA_PHYSICAL and getattr(self, f.name) != f.default:
                    raise ScenarioError(
                        f"camera.{f.name}: not used with alpha; give either the physical "
                        f"parameters or alpha, theta_deg, beta"
                    )
            alpha = _number("camera.alpha", self.alpha)
            if alpha >= 0:
                raise ScenarioError(
                    f"camera.alpha: must be < 0 (a camera above the plane inverts the image), "
                    f"got {alpha:g}"
                )
            _alpha_range("camera.alpha", alpha)
            _set(self, "alpha", alpha)
            beta = (0.0, 0.0) if self.beta is None else self.beta
            bound = limits().max_pixels
            _set(self, "beta", _bounded_vector("camera.beta", beta, 2, bound, "max_pixels", " px"))

    def _check_sensor(self):
        lim = limits()
        if self.frame_rate is not None:
            rate = _positive("camera.frame_rate", self.frame_rate)
            _set(self, "frame_rate", _at_most("camera.frame_rate", rate, lim.max_gain, "max_gain"))
        latency = _whole("camera.latency_frames", self.latency_frames)
        check_count("camera.latency_frames", latency, "max_latency_frames", "frames")
        _set(self, "latency_frames", latency)
        _set(self, "noise_px", _positive("camera.noise_px", self.noise_px, strict=False))
        _at_most("camera.noise_px", self.noise_px, lim.max_pixels, "max_pixels", " px")
        if not isinstance(self.quantize, (bool, np.bool_)):
            raise ScenarioError(
                f"camera.quantize: expected true or false, got {_brief(self.quantize)}"
            )
        _set(self, "quantize", bool(self.quantize))
        rate = _number("camera.drop_rate", self.drop_rate)
        if not 0 <= rate < 1:
            raise ScenarioError(f"camera.drop_rate: must be in [0, 1), got {rate:g}")
        _set(self, "drop_rate", rate)
        _set(self, "seed", _whole("camera.seed", self.seed))
        if self.frame_rate is None:
            for key, off in (
                ("latency_frames", 0),
                ("noise_px", 0.0),
                ("quantize", False),
                ("drop_rate", 0.0),
            ):
                if getattr(self, key) != off:
                    raise ScenarioError(
                        f"camera.{key}: needs camera.frame_rate (a sampled camera); the "
                        f"continuous camera has no frames"
                    )
        _set(self, "jump", _jumps(self.jump))
        if self.alpha is not None:
            for j in self.jump:
                extra = sorted(set(j.changes()) - {"theta_deg"})
                if extra:
                    raise ScenarioError(
                        f"camera.jump.{extra[0]}: a camera given by alpha and beta can only "
                        f"jump in theta_deg"
                    )
        camera = self
        for j in self.jump:
            try:
                camera = dataclasses.replace(camera, jump=(), **j.changes())
            except ScenarioError as err:
                raise ScenarioError(f"camera.jump (at {j.at:g} s): {err}") from None

    @property
    def sampled(self) -> bool:
        """Whether the camera delivers frames (``frame_rate`` given)."""
        return self.frame_rate is not None

    @property
    def frame_period(self) -> float | None:
        """``1 / frame_rate`` (s), or ``None`` for the continuous camera."""
        return None if self.frame_rate is None else 1.0 / self.frame_rate

    @property
    def noise_level(self) -> float:
        """The measurement's standard deviation per axis (px): noise and rounding."""
        return math.sqrt(self.noise_px**2 + (1.0 / 12.0 if self.quantize else 0.0))

    def describe_angle(self) -> str:
        """``θ = 30°``, with the camera's jumps (``→ 60° at 3 s``, or only their time).

        Examples
        --------
        >>> from visctrl import CameraSpec
        >>> CameraSpec(theta_deg=30, jump=[{"at": 3, "theta_deg": 60}]).describe_angle()
        'θ = 30° → 60° at 3 s'
        """
        text = f"θ = {self.theta_deg:g}°"
        for jump in self.jump:
            changes = jump.changes()
            if "theta_deg" in changes:
                text += f" → {changes['theta_deg']:g}° at {jump.at:g} s"
            else:
                text += f", camera moved at {jump.at:g} s"
        return text

    def segments(self) -> list[tuple[float, CameraSpec]]:
        """``(start, camera)`` for the camera before the first jump and after each one."""
        out = [(0.0, dataclasses.replace(self, jump=()))]
        for j in self.jump:
            out.append((j.at, dataclasses.replace(out[-1][1], **j.changes())))
        return out

    def xi_at(self, t) -> np.ndarray:
        """The true ``xi`` in force at each time of ``t`` (after the jumps before it)."""
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.segments()[0][1].xi, dtype=complex)
        for at, cam in self.segments()[1:]:
            out[t >= at] = cam.xi
        return out

    @property
    def theta(self) -> float:
        """Rotation about the optical axis (rad)."""
        return math.radians(self.theta_deg)

    @property
    def alpha_value(self) -> float:
        """``alpha`` (px/m), negative."""
        if self.alpha is not None:
            return self.alpha
        return self.scale * self.focal_length / (self.focal_length - self.depth)

    @property
    def xi(self) -> complex:
        """The true ``xi = alpha exp(j theta)`` (px/m)."""
        return self.alpha_value * complex(math.cos(self.theta), math.sin(self.theta))

    @property
    def beta_value(self) -> complex:
        """``beta = -alpha R(theta) O_R + C`` as a complex number (px)."""
        if self.beta is not None:
            return complex(*self.beta)
        return -self.xi * complex(*self.optical_axis) + complex(*self.image_center)


@dataclass(frozen=True)
class ArmSpec:
    """Planar serial arm.  Defaults are Table 1 of the paper for its two links.

    For other link lengths, unset values default to ``com_lengths = l/2``,
    ``masses = 1 kg``, ``inertias = m l^2 / 12``; ``q0`` must then be given
    unless the arm has two links.

    Parameters
    ----------
    link_lengths : sequence of float
        Link lengths (m), two or more.
    com_lengths : sequence of float, optional
        Distance of each link's centre of mass from its joint (m).
    masses : sequence of float, optional
        Link masses (kg).
    inertias : sequence of float, optional
        Link inertias about their centres of mass (kg m^2).
    q0 : sequence of float, optional
        Initial joint angles (rad), not a singular configuration.
    dq0 : sequence of float, optional
        Initial joint velocities (rad/s); zero when omitted.
    """

    link_lengths: tuple[float, ...] = _PAPER_LENGTHS
    com_lengths: tuple[float, ...] | None = None
    masses: tuple[float, ...] | None = None
    inertias: tuple[float, ...] | None = None
    q0: tuple[float, ...] | None = None
    dq0: tuple[float, ...] | None = None

    def __post_init__(self):
        lim = limits()
        # The count first: all that follows is work per link.
        count = _sized("arm.link_lengths", self.link_lengths)
        check_count("arm.link_lengths", count, "max_links", "links")
        lengths = _positive_vector("arm.link_lengths", self.link_lengths)
        for i, v in enumerate(lengths):
            _at_most(f"arm.link_lengths[{i}]", v, lim.max_length, "max_length", " m")
        n = len(lengths)
        if n < 2:
            raise ScenarioError(f"arm.link_lengths: need at least 2 links, got {n}")
        _set(self, "link_lengths", lengths)
        paper = lengths == _PAPER_LENGTHS
        com = self.com_lengths
        if com is None:
            com = _PAPER_ARM["com_lengths"] if paper else tuple(v / 2 for v in lengths)
        _set(self, "com_lengths", _positive_vector("arm.com_lengths", com, n, strict=False))
        for i, (c, l) in enumerate(zip(self.com_lengths, lengths, strict=True)):
            if c > l:
                raise ScenarioError(
                    f"arm.com_lengths[{i}]: must not exceed the link length ({l:g} m), got {c:g}"
                )
        masses = self.masses
        if masses is None:
            masses = _PAPER_ARM["masses"] if paper else (1.0,) * n
        _set(self, "masses", _positive_vector("arm.masses", masses, n))
        for i, v in enumerate(self.masses):
            _at_most(f"arm.masses[{i}]", v, lim.max_mass, "max_mass", " kg")
        inertias = self.inertias
        if inertias is None:
            inertias = (
                _PAPER_ARM["inertias"]
                if paper
                else tuple(m * v**2 / 12 for m, v in zip(self.masses, lengths, strict=True))
            )
        _set(self, "inertias", _positive_vector("arm.inertias", inertias, n, strict=False))
        for i, v in enumerate(self.inertias):
            _at_most(f"arm.inertias[{i}]", v, lim.max_mass, "max_mass", " kg m^2")
        q0 = self.q0
        if q0 is None:
            if n != 2:
                raise ScenarioError(f"arm.q0: required for an arm of {n} links")
            q0 = _PAPER_Q0
        _set(self, "q0", _vector("arm.q0", q0, n))
        _set(self, "dq0", _vector("arm.dq0", (0.0,) * n if self.dq0 is None else self.dq0, n))
        w = kinematics_functions(lengths).manipulability(self.q0)
        if w < SINGULARITY_TOL:
            raise ScenarioError(
                f"arm.q0: starts at a singular configuration (manipulability {w:.2e} "
                f"< {SINGULARITY_TOL:g})"
            )

    @property
    def n(self) -> int:
        """Number of links."""
        return len(self.link_lengths)


@dataclass(frozen=True)
class ReferenceSpec:
    """Desired end-point path.

    ``frame = 'task'``: ``center`` and ``radius`` in metres in the robot frame,
    imaged by the true camera; ``frame = 'screen'``: in pixels on the screen
    (then both must be given).  ``circle``: ``center + radius (cos wt, sin wt)``;
    ``lemniscate``: ``center + radius (sin wt, sin wt cos wt)``; ``w = 2 pi / period``.

    Parameters
    ----------
    shape : {'circle', 'lemniscate', 'point'}
        The path.
    frame : {'task', 'screen'}
        Where ``center`` and ``radius`` are given.
    center : (float, float), optional
        Centre of the path (m, or px in the screen frame).
    radius : float, optional
        Radius of the path (m, or px in the screen frame).
    period : float
        Time of one lap (s).
    """

    shape: str = "circle"
    frame: str = "task"
    center: tuple[float, float] | None = None
    radius: float | None = None
    period: float = 6.0

    def __post_init__(self):
        _choice("reference.shape", self.shape, SHAPES)
        _choice("reference.frame", self.frame, ("task", "screen"))
        center, radius = self.center, self.radius
        if self.frame == "screen":
            if center is None:
                raise ScenarioError("reference.center: required when frame = 'screen'")
            if radius is None and self.shape != "point":
                raise ScenarioError("reference.radius: required when frame = 'screen'")
        center = (-0.3, 0.1) if center is None else center
        radius = 0.1 if radius is None else radius
        _set(self, "center", _vector("reference.center", center, 2))
        _set(self, "radius", _positive("reference.radius", radius, strict=False))
        if self.frame == "screen":
            bound = limits().max_pixels
            for i, v in enumerate(self.center):
                _at_most(f"reference.center[{i}]", v, bound, "max_pixels", " px")
            _at_most("reference.radius", self.radius, bound, "max_pixels", " px")
        _set(self, "period", _positive("reference.period", self.period))
        if not math.isfinite(2 * math.pi / self.period):
            raise ScenarioError(f"reference.period: too small, got {self.period:g} s")

    @property
    def omega(self) -> float:
        """Angular rate ``2 pi / period`` (rad/s)."""
        return 2 * math.pi / self.period


@dataclass(frozen=True)
class ControllerSpec:
    """The image-space control law.

    PI laws of eq. (12), ``v = dxsd - K1 dx - K0 int dx``, ``u = v / xi``, with
    ``k1``, ``k0``: ``algebraic-pi`` on the identifier's estimate,
    ``calibrated-pi`` on the true ``xi``, ``nominal-pi`` on the prior ``xi0``
    for ever.  ``transpose-jacobian`` (Kelly's fixed-camera regulator):
    kinematic ``dq = -transpose_gain J^T P^T (xs - xsd)``, dynamic
    ``tau = J^T P^T transpose_kp (xsd - xs) - transpose_kv dq``, ``P`` the
    rotation of ``xi0 / |xi0|``; it needs the angle between ``xi`` and ``xi0``
    below 90 degrees.

    Parameters
    ----------
    law : str
        A registered law (:func:`visctrl.get_law`): ``'algebraic-pi'``,
        ``'calibrated-pi'``, ``'nominal-pi'``, ``'transpose-jacobian'`` or one
        of :func:`visctrl.register_law`.
    k1, k0 : (float, float)
        Diagonals of ``K1`` (1/s, > 0) and ``K0`` (1/s^2, >= 0).
    transpose_gain : float
        ``k`` of the kinematic transpose law (rad/(s m px)).
    transpose_kp : (float, float)
        ``Kp`` of the dynamic transpose law (N m/(m px)).
    transpose_kv : sequence of float
        ``Kv`` of the dynamic transpose law, one per joint (N m s/rad).
    """

    law: str = "algebraic-pi"
    k1: tuple[float, float] = (10.0, 10.0)
    k0: tuple[float, float] = (25.0, 25.0)
    transpose_gain: float = 0.5
    transpose_kp: tuple[float, float] = (2.0, 2.0)
    transpose_kv: tuple[float, ...] = (40.0, 10.0)

    def __post_init__(self):
        _choice("controller.law", self.law, _registry.law_names())
        _set(self, "k1", _gains("controller.k1", self.k1, 2))
        _set(self, "k0", _gains("controller.k0", self.k0, 2, strict=False))
        _set(self, "transpose_gain", _gain("controller.transpose_gain", self.transpose_gain))
        _set(self, "transpose_kp", _gains("controller.transpose_kp", self.transpose_kp, 2))
        kv = _gains("controller.transpose_kv", self.transpose_kv, strict=False)
        _set(self, "transpose_kv", kv)


@dataclass(frozen=True)
class IdentifierSpec:
    """Estimator of ``xi`` (paper §4, ``docs/design.md`` §2; ``docs/estimators.md``).

    Parameters
    ----------
    form : str
        ``paper`` and ``double-integral`` (the algebraic identifier),
        ``least-squares`` (of ``z`` on ``int v``), ``gradient`` and ``rls`` (on
        swapping filters), or one of :func:`visctrl.register_estimator`.
    t0 : float
        Start of the estimation (s).
    delta : float
        Time after ``t0`` before an algebraic or least-squares estimate
        replaces the prior (the adaptive ones start from the prior).
    prior_alpha, prior_theta_deg : float
        The prior ``xi0 = prior_alpha exp(j prior_theta)`` (px/m, < 0; degrees).
    guard : float
        A ratio estimate is held while its denominator is below ``guard``
        times its scale (0 switches the guard off).
    hold_rate : float
        Bandwidth at which the held value tracks the estimate (1/s).
    velocity : {'measured', 'command'}
        ``measured`` feeds ``vel = J(q) dq``, ``command`` feeds the command ``u``.
    filter_rate : float
        Adaptive forms: the swapping filters' pole (1/s).
    gain, normalization : float
        Normalized gradient: its rate (1/s) and normalization (m^2).
    forgetting : float
        RLS: in (0, 1], the weight kept of data one second old.
    p0 : float
        RLS: the initial gain (1/(m^2 s)).
    reset : {'never', 'periodic', 'residual'}
        Sampled cameras only (``camera.frame_rate``), windowed estimators
        (``paper``, ``double-integral``, ``least-squares``): restart the
        estimate's window every ``reset_window`` seconds (``periodic``), or when
        the frames' residual against the identified model ``z = c + xi w``
        exceeds ``reset_threshold`` noise levels for a few frames running
        (``residual``, tested once a window is ``reset_window`` old).  The last
        good estimate is held until the new window is ``delta`` old.
    reset_window : float
        The period (``periodic``) or the age before a window is tested
        (``residual``), in s.
    reset_threshold : float
        ``residual``: the threshold in noise levels (``noise_px``, rounding).
    """

    form: str = "paper"
    t0: float = 0.0
    delta: float = 0.003
    prior_alpha: float = -400.0
    prior_theta_deg: float = 0.0
    guard: float = 1e-6
    hold_rate: float = 100.0
    velocity: str = "measured"
    filter_rate: float = 10.0
    gain: float = 20.0
    normalization: float = 1e-4
    forgetting: float = 0.01
    p0: float = 1e6
    reset: str = "never"
    reset_window: float = 0.5
    reset_threshold: float = 6.0

    def __post_init__(self):
        _choice("identifier.form", self.form, _registry.estimator_names())
        _set(self, "t0", _positive("identifier.t0", self.t0, strict=False))
        _set(self, "delta", _positive("identifier.delta", self.delta))
        prior = _number("identifier.prior_alpha", self.prior_alpha)
        if prior >= 0:
            raise ScenarioError(
                f"identifier.prior_alpha: must be < 0 (alpha < 0 for a camera above the plane), "
                f"got {prior:g}"
            )
        _alpha_range("identifier.prior_alpha", prior)
        _set(self, "prior_alpha", prior)
        _set(self, "prior_theta_deg", _number("identifier.prior_theta_deg", self.prior_theta_deg))
        _set(self, "guard", _positive("identifier.guard", self.guard, strict=False))
        _set(self, "hold_rate", _gain("identifier.hold_rate", self.hold_rate))
        _choice("identifier.velocity", self.velocity, VELOCITY_SOURCES)
        for key in ("filter_rate", "gain", "p0"):
            _set(self, key, _gain(f"identifier.{key}", getattr(self, key)))
        _set(self, "normalization", _positive("identifier.normalization", self.normalization))
        lam = _number("identifier.forgetting", self.forgetting)
        if not 0 < lam <= 1:
            raise ScenarioError(f"identifier.forgetting: must be in (0, 1], got {lam:g}")
        _set(self, "forgetting", lam)
        _choice("identifier.reset", self.reset, RESETS)
        _set(self, "reset_window", _positive("identifier.reset_window", self.reset_window))
        # A ratio of noise levels, bounded as the gains are (the bound its hint names).
        _set(self, "reset_threshold", _gain("identifier.reset_threshold", self.reset_threshold))

    @property
    def prior(self) -> complex:
        """The prior ``xi0 = prior_alpha exp(j prior_theta)``."""
        th = math.radians(self.prior_theta_deg)
        return self.prior_alpha * complex(math.cos(th), math.sin(th))


@dataclass(frozen=True)
class RobotSpec:
    """Robot model: ``kinematic`` (``dq = J^-1 u``) or ``dynamic`` under the joint PD.

    Parameters
    ----------
    model : {'kinematic', 'dynamic'}
        The arm's model.
    kp, kv : sequence of float
        Joint PD gains, one per joint (N m/rad, N m s/rad; defaults: the
        paper's two-link values).
    tau_max : sequence of float, optional
        The motors' torque limits (N m, one per joint, dynamic model only;
        default none): the torque the arm receives is clamped to
        ``[-tau_max, tau_max]`` (a hard clamp, as a saturated drive does), while
        the ``tau`` signal stays the commanded torque.
    """

    model: str = "kinematic"
    kp: tuple[float, ...] = (20000.0, 5000.0)
    kv: tuple[float, ...] = (2000.0, 500.0)
    tau_max: tuple[float, ...] | None = None

    def __post_init__(self):
        _choice("robot.model", self.model, MODELS)
        _set(self, "kp", _gains("robot.kp", self.kp))
        _set(self, "kv", _gains("robot.kv", self.kv, strict=False))
        if self.tau_max is not None:
            if self.model != "dynamic":
                raise ScenarioError(
                    "robot.tau_max: torque limits need robot.model = 'dynamic' (the kinematic "
                    "arm has no torques)"
                )
            _set(self, "tau_max", _gains("robot.tau_max", self.tau_max))


@dataclass(frozen=True)
class SimulationSpec:
    """Horizon, output step and integrator settings.

    ``method = 'auto'`` (python-control and fused back ends): DOP853, or Radau
    on the fused loop with its CasADi Jacobian where the loop's fastest mode
    times ``dt`` exceeds 1 (:func:`visctrl.run.auto_method`); any other
    ``solve_ivp`` method is used as given.  ``backend = 'fused'``: as
    ``'control'``, on the loop fused into one system (:func:`visctrl.backends.fused`).

    ``backend = 'control'``: python-control's ``input_output_response`` with
    ``method``, ``rtol``, ``atol``.  ``backend = 'compiled'``: the fused CasADi
    loop with fixed-step RK4, ``substeps`` steps per output step ``dt``
    (default: as many as the loop's fastest mode needs, from CasADi's Jacobian
    at the start).

    Parameters
    ----------
    duration : float
        Length of the run (s), a whole number of output steps.
    dt : float
        Output step (s).
    method : str
        ``'auto'`` or a ``scipy.integrate.solve_ivp`` method.
    rtol, atol : float
        Tolerances of the adaptive integrators.
    backend : {'control', 'fused', 'compiled'}
        How the loop is run (``docs/backends.md``).
    substeps : int, optional
        Compiled back end: RK4 steps per output step.
    """

    duration: float = 6.0
    dt: float = 0.001
    method: str = "auto"
    rtol: float = 1e-10
    atol: float = 1e-10
    backend: str = "control"
    substeps: int | None = None

    def __post_init__(self):
        _set(self, "duration", _positive("simulation.duration", self.duration))
        dt = _positive("simulation.dt", self.dt)
        if dt > self.duration:
            raise ScenarioError(f"simulation.dt: must not exceed duration, got {dt:g} s")
        steps = self.duration / dt
        # The count first: duration / dt can overflow to infinity.
        advice = "duration / dt; lengthen dt or shorten duration"
        check_count("simulation.dt", steps, "max_steps", "output steps", advice)
        if abs(steps - round(steps)) > 1e-6 * steps:
            raise ScenarioError(
                f"simulation.dt: duration ({self.duration:g} s) must be a whole number of steps"
            )
        _set(self, "dt", dt)
        _choice("simulation.method", self.method, METHODS)
        _set(self, "rtol", _positive("simulation.rtol", self.rtol))
        _set(self, "atol", _positive("simulation.atol", self.atol))
        _choice("simulation.backend", self.backend, BACKENDS)
        sub = self.substeps
        if sub is not None:
            if isinstance(sub, bool) or not isinstance(sub, (int, np.integer)) or sub < 1:
                raise ScenarioError(
                    f"simulation.substeps: must be an integer >= 1, got {_brief(sub)}"
                )
            check_count(
                "simulation.substeps", round(steps) * sub, "max_rk4_steps", "RK4 steps in all"
            )
            _set(self, "substeps", int(sub))

    @property
    def time(self) -> np.ndarray:
        """Output times ``0, dt, ..., duration``."""
        return np.linspace(0.0, self.duration, round(self.duration / self.dt) + 1)


_SECTIONS = {
    "camera": CameraSpec,
    "arm": ArmSpec,
    "reference": ReferenceSpec,
    "controller": ControllerSpec,
    "identifier": IdentifierSpec,
    "robot": RobotSpec,
    "simulation": SimulationSpec,
}


@dataclass(frozen=True)
class Scenario:
    """A whole visual-servoing problem.

    Parameters
    ----------
    camera : CameraSpec
    arm : ArmSpec
    reference : ReferenceSpec
    controller : ControllerSpec
    identifier : IdentifierSpec
    robot : RobotSpec
    simulation : SimulationSpec
        The sections of a scenario file, each checked on construction and
        again together (sizes per joint, the reference within reach, the
        switch times inside the run).

    Examples
    --------
    >>> s = Scenario.paper()
    >>> round(s.camera.alpha_value, 2)
    -402.14
    >>> s.robot.model
    'kinematic'
    """

    camera: CameraSpec = field(default_factory=CameraSpec)
    arm: ArmSpec = field(default_factory=ArmSpec)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    identifier: IdentifierSpec = field(default_factory=IdentifierSpec)
    robot: RobotSpec = field(default_factory=RobotSpec)
    simulation: SimulationSpec = field(default_factory=SimulationSpec)

    def __post_init__(self):
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ScenarioError(f"{name}: expected a {cls.__name__}")
        n = self.arm.n
        dynamic = self.robot.model == "dynamic"
        law = self._check_law()
        transpose = self.controller.law == "transpose-jacobian"
        gains = [
            ("robot", self.robot, "kp", dynamic and not law.joint_space),
            ("robot", self.robot, "kv", dynamic and not law.joint_space),
            ("controller", self.controller, "transpose_kv", dynamic and transpose),
            ("robot", self.robot, "tau_max", dynamic),
        ]
        for section, spec, key, used in gains:
            # Two-link defaults are not an error where the gains are not used.
            default = {f.name: f.default for f in dataclasses.fields(spec)}[key]
            value = getattr(spec, key)
            if value is None:
                continue
            if (used or value != default) and len(value) != n:
                raise ScenarioError(
                    f"{section}.{key}: expected {n} values (one per joint), got {len(value)}"
                )
        idn, sim = self.identifier, self.simulation
        self._check_sampled()
        sim = self.simulation
        self._check_sizes()
        if sim.backend == "compiled" and not self.camera.sampled:
            self.require_step_grid()
        if idn.t0 + idn.delta >= sim.duration:
            raise ScenarioError(
                f"identifier.delta: t0 + delta = {idn.t0 + idn.delta:g} s must fall inside "
                f"the run (simulation.duration = {sim.duration:g} s)"
            )
        self._check_reachable()

    def _check_sampled(self):
        # A sampled loop puts out one value per frame: its step is the frame period.
        cam, idn, sim = self.camera, self.identifier, self.simulation
        for j in cam.jump:
            if j.at >= sim.duration:
                raise ScenarioError(
                    f"camera.jump.at: {j.at:g} s is not inside the run "
                    f"(simulation.duration = {sim.duration:g} s)"
                )
        if not cam.sampled:
            if idn.reset != "never":
                raise ScenarioError(
                    "identifier.reset: needs camera.frame_rate; a reset is a state update "
                    "of the sampled identifier"
                )
            return
        if idn.reset != "never" and idn.form not in WINDOWED_FORMS:
            raise ScenarioError(
                f"identifier.reset: restarts the window of {', '.join(WINDOWED_FORMS)}; "
                f"{idn.form!r} has none"
            )
        T = cam.frame_period
        frames = sim.duration / T
        # The count first: beyond it, frames may not even be a finite number.
        check_count("camera.frame_rate", frames, "max_steps", "frames")
        if frames < 1 - 1e-6:
            raise ScenarioError(
                f"camera.frame_rate: a frame of {T:g} s is longer than the run "
                f"(simulation.duration = {sim.duration:g} s)"
            )
        if abs(frames - round(frames)) > 1e-6 * max(1.0, frames):
            raise ScenarioError(
                f"camera.frame_rate: simulation.duration ({sim.duration:g} s) must be a whole "
                f"number of frames ({frames:.6g} at {cam.frame_rate:g} Hz)"
            )
        frames = round(frames)
        self._check_frame_substeps(frames)
        if idn.reset != "never" and idn.reset_window < idn.delta + RESET_FRAMES * T - 1e-12:
            raise ScenarioError(
                f"identifier.reset_window: {idn.reset_window:g} s leaves a window no time to "
                f"give an estimate; at least delta + {RESET_FRAMES} frames "
                f"({idn.delta + RESET_FRAMES * T:g} s)"
            )
        if cam.latency_frames >= frames:
            raise ScenarioError(
                f"camera.latency_frames: {cam.latency_frames} frames of delay, and the run has "
                f"{frames}: no frame would arrive"
            )
        if sim.dt != T:  # the output step of a sampled loop is its frame period
            _set(self, "simulation", dataclasses.replace(sim, dt=T))

    def _check_frame_substeps(self, frames: int) -> None:
        # Each sub-step of a frame is unrolled into the frame's map: counted
        # before any is built, per frame and in all.  The arm takes
        # simulation.substeps where given; an estimator that is not windowed
        # is integrated over the frame in held_substeps.
        T, sub = self.camera.frame_period, self.simulation.substeps
        counts = []
        if sub is not None:
            sub = check_count(
                "simulation.substeps", sub, "max_frame_substeps", "RK4 sub-steps a frame"
            )
            counts.append(("simulation.substeps", sub))
        if sub is None or self.identifier.form not in WINDOWED_FORMS:
            counts.append(("camera.frame_rate", held_substeps(T, "camera.frame_rate")))
        key, most = max(counts, key=lambda item: item[1])
        check_count(
            key, frames * most, "max_rk4_steps", "RK4 steps in all", f"{frames} frames of {most}"
        )

    def _check_sizes(self):
        # Limits that join two sections: the image of the reach, the reference's
        # period against the output step.
        lim = limits()
        cam, ref, dt = self.camera, self.reference, self.simulation.dt
        extent = abs(cam.alpha_value) * reach_annulus(self.arm.link_lengths)[1]
        extent += abs(cam.beta_value)
        if extent > lim.max_pixels:
            key = "camera.alpha" if cam.alpha is not None else "camera.scale"
            raise ScenarioError(
                f"{key}: the arm's reach spans up to {extent:.3g} px on the screen, beyond "
                f"{lim.max_pixels:g} px ({limit_hint('max_pixels')})"
            )
        if ref.shape != "point" and ref.period < lim.min_period_steps * dt:
            raise ScenarioError(
                f"reference.period: {ref.period:g} s is shorter than "
                f"{lim.min_period_steps:g} output steps (simulation.dt = {dt:g} s); lengthen "
                f"the period or shorten simulation.dt ({limit_hint('min_period_steps')})"
            )

    def _check_law(self):
        # What the registry entry of the law declares, against the other sections.
        try:
            law = _registry.get_law(self.controller.law)
        except ValueError:
            raise ScenarioError(
                f"controller.law: {self.controller.law!r} is no longer registered"
            ) from None
        model = self.robot.model
        if model not in law.models:
            raise ScenarioError(
                f"controller.law: {law.name!r} does not run on robot.model {model!r} "
                f"(it runs on {', '.join(law.models)})"
            )
        if self.identifier.velocity == "command" and "u" not in law.outputs[model]:
            raise ScenarioError(
                f"identifier.velocity: 'command' needs a law that puts out the command u; "
                f"{law.name!r} puts out {', '.join(law.outputs[model])} in the {model} loop"
            )
        return law

    def require_step_grid(self) -> None:
        """Check that ``t0`` and ``t0 + delta`` fall on the compiled back end's step grid.

        The compiled integrator decides the law at the start of each step, so a
        switch between two step boundaries would be moved to the next one.
        """
        if self.camera.sampled:  # frames are exact maps, decided at each frame
            return
        # Automatic sub-steps are a whole number per output step, so the output
        # step's grid is theirs too.
        h = self.simulation.dt / (self.simulation.substeps or 1)
        times = [("identifier.t0", self.identifier.t0), ("identifier.delta", self.identifier.delta)]
        times += [("camera.jump.at", j.at) for j in self.camera.jump]
        for key, value in times:
            steps = value / h
            if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
                raise ScenarioError(
                    f"{key}: must be a whole number of compiled steps "
                    f"(dt / substeps = {h:g} s), got {value:g} s"
                )

    # -- geometry
    def task_path(self, t: np.ndarray) -> np.ndarray:
        """Desired end-point path in the robot frame (m), shape (2, len(t))."""
        r = self.reference
        x, y = path_point(r.shape, np.asarray(t, dtype=float), r.center, r.radius, r.omega)
        p = np.vstack([np.broadcast_to(x, np.shape(t)), np.broadcast_to(y, np.shape(t))])
        if r.frame == "task":
            return p
        z = (p[0] + 1j * p[1] - self.camera.beta_value) / self.camera.xi
        return np.vstack([z.real, z.imag])

    def _check_reachable(self):
        inner, outer = reach_annulus(self.arm.link_lengths)
        margin = REACH_MARGIN * outer
        t = np.linspace(0.0, self.reference.period, 2001)
        p = self.task_path(t)
        r = np.hypot(p[0], p[1])
        bad = np.flatnonzero(~((r >= inner + margin) & (r <= outer - margin)))
        if bad.size:
            k = bad[0]
            raise ScenarioError(
                f"reference: path leaves the arm's reachable annulus "
                f"[{inner:.3f}, {outer:.3f}] m less a margin of {margin:.3f} m "
                f"(radius {r[k]:.3f} m at t = {t[k]:.3f} s)"
            )

    # -- construction
    def describe(self, theta: float | str | None = None) -> str:
        """One line naming the run: arm, camera angle, law (and estimator where it uses one).

        Parameters
        ----------
        theta : float or str, optional
            The camera angle to name instead of the scenario's: a number in
            degrees, or a text used as it is.

        Examples
        --------
        >>> from visctrl import Scenario
        >>> Scenario.paper("dynamic").describe()
        'dynamic arm, joint PD, θ = 30°, algebraic-pi + paper'
        """
        law = self.controller.law
        try:
            uses_estimate = _registry.get_law(law).uses_estimate
        except (KeyError, ValueError):
            uses_estimate = True
        if uses_estimate:
            law = f"{law} + {self.identifier.form}"
        pd = ", joint PD" if self.robot.model == "dynamic" else ""
        if theta is None:
            angle = self.camera.describe_angle()
        else:
            angle = theta if isinstance(theta, str) else f"θ = {theta:g}°"
        return f"{self.robot.model} arm{pd}, {angle}, {law}"

    @classmethod
    def paper(cls, model: str = "kinematic", *, backend: str = "control") -> Scenario:
        """The paper's §5 case (``docs/design.md`` §5) for ``model = 'kinematic' | 'dynamic'``."""
        _choice("model", model, MODELS)
        _choice("backend", backend, BACKENDS)
        return cls(robot=RobotSpec(model=model), simulation=SimulationSpec(backend=backend))

    def structure(self) -> tuple:
        """The choices that shape the loop's equations (not its numbers).

        Scenarios with equal structure share one compiled loop.
        """
        return (
            self.arm.link_lengths,
            self.arm.com_lengths,
            self.arm.masses,
            self.arm.inertias,
            self.reference.shape,
            self.reference.frame,
            self.controller.law,
            self.identifier.form,
            self.identifier.velocity,
            self.robot.model,
            self.camera.frame_rate,
            self.camera.latency_frames,
            len(self.camera.jump),
            self.identifier.reset,
            self.robot.tau_max,
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, require_arm: bool = False) -> Scenario:
        """Build a scenario from nested mappings (the TOML layout); unknown keys are errors."""
        if not isinstance(data, Mapping):
            raise ScenarioError("scenario: expected a table of sections")
        arm = data.get("arm", {})
        if require_arm and not (isinstance(arm, Mapping) and "link_lengths" in arm):
            raise ScenarioError("arm.link_lengths: required")
        sections = {}
        for name, table in data.items():
            if name not in _SECTIONS:
                raise ScenarioError(
                    f"{name}: unknown section; expected one of {', '.join(_SECTIONS)}"
                )
            if not isinstance(table, Mapping):
                raise ScenarioError(f"{name}: expected a table")
            # None is an absent key (to_dict writes the camera's unused alpha, beta so).
            table = {k: v for k, v in table.items() if v is not None}
            spec = _SECTIONS[name]
            known = {f.name for f in dataclasses.fields(spec)}
            for key in table:
                if key not in known:
                    raise ScenarioError(f"{name}.{key}: unknown key")
            if name == "camera":
                _check_camera_keys(table)
                _check_frame_step(table, data.get("simulation"))
            kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
            camera = data.get("camera")
            sampled = isinstance(camera, Mapping) and camera.get("frame_rate") is not None
            if name == "simulation" and sampled:
                kwargs = _frame_step_pending(kwargs, SimulationSpec.duration)
            try:
                sections[name] = spec(**kwargs)
            except TypeError as err:  # pragma: no cover - guarded by the key check
                raise ScenarioError(f"{name}: {err}") from None
        return cls(**sections)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The scenario as nested plain dicts (the TOML layout, resolved defaults).

        The way of stating the camera it does not use is ``None`` (absent in a
        file), so that :meth:`from_dict` and :meth:`replace` take it back:
        ``alpha`` and ``beta`` of a physical camera, the physical parameters of
        one stated by ``alpha``.

        Examples
        --------
        >>> s = Scenario.paper().replace(camera={"alpha": -400.0})
        >>> s.to_dict()["camera"]["depth"] is None, Scenario.from_dict(s.to_dict()) == s
        (True, True)
        """
        out = dataclasses.asdict(self)
        if self.camera.alpha is not None:
            out["camera"].update(dict.fromkeys(_CAMERA_PHYSICAL))
        return out

    def replace(self, **sections: Any) -> Scenario:
        """Copy with whole sections replaced, or ``section={key: value}`` updates.

        An update is read as a file's table would be: a camera given by
        ``alpha`` drops its physical parameters and the other way round, and a
        reference moved to the other frame drops its center and radius. A
        ``None`` is what the key takes when a file leaves it out (its default,
        or unset), except that a camera's physical parameters given as
        ``None`` (as :meth:`to_dict` writes them for a camera stated by
        ``alpha``) are left as they are; ``alpha=None`` sets ``beta`` aside too.
        """
        new = {}
        # The simulation last: its step depends on whether the camera is sampled.
        for name, value in sorted(sections.items(), key=lambda item: item[0] == "simulation"):
            if name not in _SECTIONS:
                raise ScenarioError(f"{name}: unknown section")
            if isinstance(value, Mapping):
                known = {f.name for f in dataclasses.fields(_SECTIONS[name])}
                for key in value:
                    if key not in known:
                        raise ScenarioError(f"{name}.{key}: unknown key")
                value = _switched(getattr(self, name), dict(value))
                camera = new.get("camera", self.camera)
                if name == "simulation" and isinstance(camera, CameraSpec) and camera.sampled:
                    value = _frame_step_pending(value, self.simulation.duration)
                value = dataclasses.replace(getattr(self, name), **value)
            new[name] = value
        return dataclasses.replace(self, **new)


_CAMERA_PHYSICAL = {"scale", "focal_length", "depth", "optical_axis", "image_center"}
_CAMERA_DIRECT = {"alpha", "beta"}


def _frame_step_pending(simulation: dict, duration: float) -> dict:
    """A sampled scenario's ``simulation`` table, its step left to the camera.

    A sampled loop's step is its frame period, set once the camera is checked
    (:meth:`Scenario._check_sampled`), which counts the run's frames.  Until
    then the step is the whole run: the default ``dt``, which the loop does not
    use, would count output steps that are not there.
    """
    if "dt" in simulation:
        return simulation
    return {**simulation, "dt": simulation.get("duration", duration)}


def _switched(current: Any, update: dict) -> dict:
    """``update`` of a section as a file would give it: the other way of stating it dropped.

    A camera stated by ``alpha`` and ``beta`` takes no physical parameters and
    the other way round; a reference moved to the other frame has no center
    or radius in its units unless the update gives them.
    """
    if isinstance(current, CameraSpec):
        # None is an absent key, as in a file (to_dict writes the unused way so).
        given = {k: v for k, v in update.items() if v is not None}
        update = {k: v for k, v in update.items() if v is not None or k not in _CAMERA_PHYSICAL}
        if "alpha" in update and update["alpha"] is None:
            update.setdefault("beta", None)  # beta goes with alpha
        # beta alone moves the image of a camera already stated by alpha.
        _check_camera_keys(given, has_alpha=current.alpha is not None)
        if _CAMERA_DIRECT & set(given):
            fields = {f.name: f.default for f in dataclasses.fields(CameraSpec)}
            update = {k: fields[k] for k in _CAMERA_PHYSICAL} | update
        elif _CAMERA_PHYSICAL & set(given):
            update = {"alpha": None, "beta": None} | update
    elif isinstance(current, ReferenceSpec):
        if update.get("frame", current.frame) != current.frame:
            update = {"center": None, "radius": None} | update
    return update


def _check_frame_step(camera: Mapping[str, Any], simulation: Any):
    # A sampled loop puts out one value per frame: a step written beside a
    # frame rate must be its period.
    if not isinstance(simulation, Mapping) or "dt" not in simulation:
        return
    rate, dt = camera.get("frame_rate"), simulation["dt"]
    if rate is None or not all(isinstance(v, (int, float)) for v in (rate, dt)) or rate <= 0:
        return
    if not math.isclose(float(dt) * float(rate), 1.0, rel_tol=1e-9):
        raise ScenarioError(
            f"simulation.dt: a sampled loop puts out one value per frame (camera.frame_rate "
            f"= {rate:g} Hz, a frame every {1 / rate:g} s); leave simulation.dt out"
        )


def _check_camera_keys(table: Mapping[str, Any], has_alpha: bool = False):
    phys = _CAMERA_PHYSICAL & set(table)
    direct = _CAMERA_DIRECT & set(table)
    if phys and direct:
        raise ScenarioError(
            f"camera.{sorted(direct)[0]}: give either the physical parameters "
            f"({', '.join(sorted(_CAMERA_PHYSICAL))}) or alpha, theta_deg, beta, not both"
        )
    if "beta" in table and "alpha" not in table and not has_alpha:
        raise ScenarioError("camera.beta: give beta together with alpha")


def spec_arg(value: Any, cls: type, name: str, **defaults: Any) -> Any:
    """A factory's spec argument: ``value`` if it is a ``cls``, ``cls(**defaults)`` for None.

    Raises
    ------
    TypeError
        Naming the argument, for anything else (arguments swapped, say).

    Examples
    --------
    >>> spec_arg(None, ArmSpec, "arm").link_lengths
    (0.3, 0.21)
    >>> spec_arg(CameraSpec(), ArmSpec, "arm")
    Traceback (most recent call last):
    ...
    TypeError: arm: expected an ArmSpec (or None), got CameraSpec
    """
    if value is None:
        return cls(**defaults)
    if not isinstance(value, cls):
        article = "an" if cls.__name__[0] in "AEIOU" else "a"
        raise TypeError(
            f"{name}: expected {article} {cls.__name__} (or None), got {type(value).__name__}"
        )
    return value


def as_scenario(scenario: Scenario | str | os.PathLike) -> Scenario:
    """``scenario`` itself, or the scenario file it names (:func:`load_scenario`).

    Raises
    ------
    TypeError
        If ``scenario`` is neither a Scenario nor a path.

    Examples
    --------
    >>> as_scenario(Scenario.paper()).robot.model
    'kinematic'
    """
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(
            f"scenario: expected a Scenario or the path of a scenario file, "
            f"got {type(scenario).__name__}"
        )
    return scenario


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read a scenario TOML file (schema in ``docs/scenario.md``).

    The file must be a regular file of at most ``limits().max_file_bytes``
    (1 MiB), its tables and lists nested at most ``limits().max_depth`` deep
    (:class:`Limits`).

    Parameters
    ----------
    path : str or path-like
        The TOML file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        For a missing, unreadable, oversized or non-regular file (a device, a
        FIFO, a directory), bad TOML, an unknown key or a bad value.
    """
    path = Path(path)
    lim = limits()
    data = _parse_toml(path, _read_bounded(path, lim.max_file_bytes))
    depth = _nesting(data, lim.max_depth)
    if depth > lim.max_depth:
        raise ScenarioError(
            f"{path}: tables and lists nested more than {lim.max_depth} deep "
            f"({limit_hint('max_depth')})"
        )
    return Scenario.from_dict(data, require_arm=True)


_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, refused beyond ``limit`` bytes."""
    # Opened without blocking (a FIFO would wait for a writer), then checked
    # on the open descriptor, so that what is read is what was checked.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: not a regular file (a directory)") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read ({err.strerror or err})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a file")
            raise ScenarioError(f"{path}: not a regular file ({kind})")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, limit + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read ({err.strerror or err})") from None
    finally:
        os.close(fd)
    if size > limit:
        raise ScenarioError(
            f"{path}: larger than {limit} bytes, too large for a scenario file "
            f"({limit_hint('max_file_bytes')})"
        )
    return b"".join(chunks)


def _parse_toml(path: Path, raw: bytes) -> dict:
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text)
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not valid TOML (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as err:
        reason = " ".join(str(err).split())
        raise ScenarioError(f"{path}: not valid TOML ({reason})") from None
    except RecursionError:
        raise ScenarioError(
            f"{path}: tables or lists nested too deep to read (a scenario needs 3 levels)"
        ) from None
    except ValueError:  # an integer of more digits than Python converts from text
        raise _long_integer(path, text) from None


_TABLE = re.compile(r"\s*\[\[?\s*([^\]]+?)\s*\]")
_KEY = re.compile(r"\s*([\w.\"'-]+?)\s*=")
_DIGITS = re.compile(r"\d[\d_]*")


def _long_integer(path: Path, text: str) -> ScenarioError:
    """The error of a decimal integer longer than ``sys.get_int_max_str_digits()``, by its key.

    The TOML reader gives no place for it; the key is that of the line it is
    on, or of the last key before it (a list over several lines).
    """
    most = sys.get_int_max_str_digits()
    table, key = "", ""
    for number, line in enumerate(text.splitlines(), 1):
        code = line.split("#", 1)[0]
        if header := _TABLE.match(code):
            table, key = header.group(1).replace(" ", ""), ""
            continue
        if name := _KEY.match(code):
            key = name.group(1)
        for run in _DIGITS.finditer(code):
            digits = len(run.group().replace("_", ""))
            if digits > most:
                where = ".".join(k for k in (table, key) if k) or str(path)
                return ScenarioError(
                    f"{where}: an integer of {digits} digits, more than the {most} that Python "
                    f"reads (line {number} of {path})"
                )
    return ScenarioError(f"{path}: not valid TOML (an integer too long to read)")


def _nesting(data: Any, stop: int) -> int:
    """Depth of the tables and lists in ``data`` (1 for a flat table), up to ``stop + 1``."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if not isinstance(value, (dict, list)):
            continue
        deepest = max(deepest, depth)
        if deepest > stop:
            break
        items = value.values() if isinstance(value, dict) else value
        stack.extend((v, depth + 1) for v in items if isinstance(v, (dict, list)))
    return deepest
