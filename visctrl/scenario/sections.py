"""The scenario's other sections: arm, reference, controller, identifier, robot, simulation.

Frozen dataclasses with every default in one place, each value checked on
construction (:mod:`visctrl.scenario.checks`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import ScenarioError
from ..errors import brief as _brief
from ..model.kinematics import SINGULARITY_TOL, kinematics_functions
from ..model.shapes import SHAPES
from ..registry import entries as _registry
from ..registry.params import ParamValues
from ..signals import MODELS
from .bounds import check_count, limits
from .checks import (
    _alpha_range,
    _at_most,
    _choice,
    _gain,
    _gains,
    _number,
    _positive,
    _positive_vector,
    _set,
    _sized,
    check_vector,
)

__all__ = [
    "ArmSpec",
    "ReferenceSpec",
    "ControllerSpec",
    "IdentifierSpec",
    "RobotSpec",
    "SimulationSpec",
    "MODELS",
    "BACKENDS",
    "METHODS",
]


BACKENDS = ("control", "fused", "compiled")
METHODS = ("auto", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
VELOCITY_SOURCES = ("measured", "command")
RESETS = ("never", "periodic", "residual")
#: Frames running whose residual misses before a ``residual`` reset.
RESET_FRAMES = 3


# Table 1 of the paper (inertias taken as kg m^2, as printed; see docs/errata.md).
_PAPER_LENGTHS = (0.3, 0.21)
_PAPER_ARM = dict(com_lengths=(0.21, 0.18), masses=(10.1, 3.1), inertias=(10.1, 3.1))
_PAPER_Q0 = (2.0, -1.5)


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
    starts : sequence of sequence of float, optional
        Other starting configurations (rad), each as ``q0``, that a tuning
        meets its limits from besides ``q0`` (``visctrl tune``); none by default.
    """

    link_lengths: tuple[float, ...] = _PAPER_LENGTHS
    com_lengths: tuple[float, ...] | None = None
    masses: tuple[float, ...] | None = None
    inertias: tuple[float, ...] | None = None
    q0: tuple[float, ...] | None = None
    dq0: tuple[float, ...] | None = None
    starts: tuple[tuple[float, ...], ...] = ()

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
        _set(self, "q0", check_vector("arm.q0", q0, n))
        _set(self, "dq0", check_vector("arm.dq0", (0.0,) * n if self.dq0 is None else self.dq0, n))
        kin = kinematics_functions(lengths)
        _sized("arm.starts", self.starts)
        check_count("arm.starts", len(self.starts), "max_cameras", "starts")
        starts = tuple(check_vector(f"arm.starts[{i}]", q, n) for i, q in enumerate(self.starts))
        _set(self, "starts", starts)
        for key, q in (
            ("arm.q0", self.q0),
            *((f"arm.starts[{i}]", q) for i, q in enumerate(starts)),
        ):
            w = kin.manipulability(q)
            if w < SINGULARITY_TOL:
                raise ScenarioError(
                    f"{key}: starts at a singular configuration (manipulability {w:.2e} "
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

    ``blend > 0`` starts the reference where the arm's end point starts and
    joins the path over the first ``blend`` seconds,
    ``p0 + s(t / blend) (path(t) - p0)`` with the quintic smooth step ``s``
    (``s``, ``s'`` and ``s''`` are 0 at the start and ``s = 1``, ``s' = s'' = 0``
    at the end): the image error and the velocity command start at zero
    instead of a step, which a joint PD turns into a torque kick of
    ``Kv K1 J^-1 e(0) / |xi|``.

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
    blend : float
        Time over which the reference joins the path from the arm's start
        (s, default 0: the path from t = 0, as the paper flies it).
    """

    shape: str = "circle"
    frame: str = "task"
    center: tuple[float, float] | None = None
    radius: float | None = None
    period: float = 6.0
    blend: float = 0.0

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
        _set(self, "center", check_vector("reference.center", center, 2))
        _set(self, "radius", _positive("reference.radius", radius, strict=False))
        if self.frame == "screen":
            bound = limits().max_pixels
            for i, v in enumerate(self.center):
                _at_most(f"reference.center[{i}]", v, bound, "max_pixels", " px")
            _at_most("reference.radius", self.radius, bound, "max_pixels", " px")
        _set(self, "period", _positive("reference.period", self.period))
        if not math.isfinite(2 * math.pi / self.period):
            raise ScenarioError(f"reference.period: too small, got {self.period:g} s")
        _set(self, "blend", _positive("reference.blend", self.blend, strict=False))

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
    params : mapping
        The law's own parameters (``[controller.params]``), checked against
        its registry entry's schema; the defaults fill in the rest.
    latency_compensation : bool
        On a late sampled camera (``camera.latency_frames`` L > 0), give the
        law the point predicted for now instead of the late frame:
        ``xm + xi_hat * (w_k - w_{k-L})``, the identifier's estimate times the
        end point's displacement since the frame was taken
        (:func:`visctrl.compensated`).  No effect without latency.
    bumpless : bool
        Start a PI law bumpless: ``v = (dxsd - dxsd(0)) - K1 (dx - dx(0)) -
        K0 int dx``, so that its first command is zero (the arm's own rest)
        where the plain law's is the step ``dxsd(0) - K1 dx(0)``, which a joint
        PD turns into a torque kick.  The error obeys the same
        ``d2e/dt2 + K1 de/dt + K0 e = 0``, from ``de/dt(0) = -dxsd(0)``: it
        goes to zero in the same time, without the kick.  Needs ``k0 > 0``.
    """

    law: str = "algebraic-pi"
    k1: tuple[float, float] = (10.0, 10.0)
    k0: tuple[float, float] = (25.0, 25.0)
    transpose_gain: float = 0.5
    transpose_kp: tuple[float, float] = (2.0, 2.0)
    transpose_kv: tuple[float, ...] = (40.0, 10.0)
    params: ParamValues = field(default_factory=ParamValues)
    latency_compensation: bool = False
    bumpless: bool = False

    def __post_init__(self):
        _choice("controller.law", self.law, _registry.law_names())
        for key in ("latency_compensation", "bumpless"):
            value = getattr(self, key)
            if not isinstance(value, (bool, np.bool_)):
                raise ScenarioError(
                    f"controller.{key}: expected true or false, got {_brief(value)}"
                )
            _set(self, key, bool(value))
        _set(self, "params", _registry.get_law(self.law).param_values(self.params))
        _set(self, "k1", _gains("controller.k1", self.k1, 2))
        _set(self, "k0", _gains("controller.k0", self.k0, 2, strict=False))
        if self.bumpless and not min(self.k0) > 0:
            raise ScenarioError(
                f"controller.bumpless: needs k0 > 0 on both axes, got k0 = "
                f"{list(self.k0)} (without the integral the error keeps its start)"
            )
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
        (``residual``, tested once a window is ``reset_window`` old and its
        own estimate is in use).  The last good estimate is held until the new
        window is ``delta`` old and its estimate's predicted error is below
        ``reset_tolerance``.
    reset_window : float
        The period (``periodic``) or the age before a window is tested
        (``residual``), in s.
    reset_threshold : float
        ``residual``: the threshold in noise levels (``noise_px``, rounding).
        The default, 4.5, gives about 0.1 false alarms per hour of frames
        under white noise (at 1 kHz; ``docs/benchmarks.md``).
    reset_tolerance : float
        Sampled cameras, windowed estimators: after a reset (or a
        ``restart()``), the new window's estimate is used once its predicted
        error, the RMS of ``|xi_hat - xi|`` under the camera's noise level
        (``noise_px``, rounding), is below this fraction of the estimate
        held; until then that estimate is held.  In [0, 1]; 0, or a camera
        without noise, switches it off.
    excitation : float
        Sampled cameras, windowed estimators: a window's estimate is used
        only once the image has moved this many noise levels (``noise_px``,
        rounding) in it; until then the last good estimate (or the prior) is
        held.  An arm at rest gives a window no excitation, and its estimate is
        the noise's.  0, or a camera without noise, switches it off.
    params : mapping
        The estimator's own parameters (``[identifier.params]``), checked
        against its registry entry's schema; the defaults fill in the rest.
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
    reset_threshold: float = 4.5
    excitation: float = 5.0
    reset_tolerance: float = 0.1
    params: ParamValues = field(default_factory=ParamValues)

    def __post_init__(self):
        _choice("identifier.form", self.form, _registry.estimator_names())
        _set(self, "params", _registry.get_estimator(self.form).param_values(self.params))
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
        _set(self, "excitation", _gain("identifier.excitation", self.excitation, strict=False))
        tol = _positive("identifier.reset_tolerance", self.reset_tolerance, strict=False)
        if tol > 1:
            raise ScenarioError(f"identifier.reset_tolerance: must be in [0, 1], got {tol:g}")
        _set(self, "reset_tolerance", tol)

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
    times ``dt`` exceeds 1 (:func:`visctrl.auto_method`); any other
    ``solve_ivp`` method is used as given.  ``backend = 'fused'``: the loop
    fused into one system (:func:`visctrl.fuse`), its right-hand side handed
    to ``scipy.integrate.solve_ivp`` with ``method``, ``rtol``, ``atol``
    directly, without ``input_output_response``'s handling of the inputs at
    every call (the same signals as ``'control'`` to the solver's tolerance).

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
        if self.backend == "mujoco":  # an optional extra's renderer, asked for per run
            raise ScenarioError(
                "simulation.backend: 'mujoco' is asked for per run, not in a scenario: "
                "visctrl simulate --backend mujoco, or visctrl.simulate(..., backend='mujoco')"
            )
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
