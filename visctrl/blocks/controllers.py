"""Controller blocks: the certainty-equivalence image-space PI law and the joint PD loop."""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np

from ..model.kinematics import jacobian, joint_velocity
from ..registry.entries import PI_START_PARAMS
from ..scenario.checks import spec_arg
from ..scenario.sections import ArmSpec, ControllerSpec, RobotSpec
from ..signals import labels
from .arm import singularity_check
from .block import Block, symbols
from .imaging import complex_div, complex_mul_conj

__all__ = [
    "pi_controller",
    "calibrated_pi_controller",
    "nominal_pi_controller",
    "transpose_jacobian_controller",
    "transpose_parameters",
    "joint_pd",
    "pi_parameters",
    "pi_values",
    "pi_initial_state",
    "joint_pd_parameters",
    "joint_pd_initial_state",
]


def pi_parameters(
    spec: ControllerSpec, xi: complex | None = None, start: tuple | None = None
) -> tuple[float, ...]:
    """Runtime parameters of the PI block: gains, start offsets, and the true ``xi`` if calibrated.

    Parameters
    ----------
    spec : ControllerSpec
        The law's gains.
    xi : complex, optional
        The true ``xi``, for the calibrated law.
    start : tuple of 4 float, optional
        :data:`PI_START_PARAMS`, ``Scenario.law_start()``; default zeros,
        the law of eq. (12) as it is.
    """
    offsets = (0.0,) * 4 if start is None else tuple(float(v) for v in start)
    values = (*spec.k1, *spec.k0, *offsets)
    return values if xi is None else values + (xi.real, xi.imag)


def pi_values(scenario, xi: complex | None = None) -> tuple[tuple[float, ...], np.ndarray]:
    """The PI block's ``(params, x0)`` for ``scenario``, bumpless if its controller is.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, and for a bumpless start its camera,
        arm and reference.
    xi : complex, optional
        The ``xi`` the law divides by where it is a parameter (calibrated,
        nominal).
    """
    c = scenario.controller
    return pi_parameters(c, xi, scenario.law_start()), pi_initial_state(c)


def pi_initial_state(spec: ControllerSpec) -> np.ndarray:
    """Initial state ``int_err_0..1`` of the PI block: zero.

    Parameters
    ----------
    spec : ControllerSpec
        The law (its state does not depend on it).
    """
    return np.zeros(2)


def joint_pd_parameters(robot: RobotSpec) -> tuple[float, ...]:
    """Runtime parameters ``(kp..., kv...)`` of the joint PD block.

    Parameters
    ----------
    robot : RobotSpec
        The joint loop's gains.
    """
    return (*robot.kp, *robot.kv)


def joint_pd_initial_state(arm: ArmSpec) -> np.ndarray:
    """Initial state ``qd[i]`` of the joint PD block: the arm's ``q0``.

    Parameters
    ----------
    arm : ArmSpec
        The arm, whose ``q0`` starts the desired joint angles.
    """
    return np.asarray(arm.q0, dtype=float)


def _pi_block(spec: ControllerSpec, xi_input: bool, xi_true: complex, name: str, start=None):
    nu = 8 if xi_input else 6
    t, ts, integral, u, p = symbols(2, nu, 8 if xi_input else 10)
    xs, xsd, dxsd = u[0:2], u[2:4], u[4:6]
    k1, k0, dx0, dxsd0 = p[0:2], p[2:4], p[4:6], p[6:8]
    xi = u[6:8] if xi_input else p[8:10]
    err = xs - xsd
    # Zero offsets give eq. (12) to the bit; a bumpless start's make v(0) = 0.
    v = (dxsd - dxsd0) - k1 * (err - dx0) - k0 * integral
    inputs = labels("xs", 2) + labels("xsd", 2) + labels("dxsd", 2)
    params = ["k1_0", "k1_1", "k0_0", "k0_1", *PI_START_PARAMS]
    if xi_input:
        inputs += labels("xi", 2)
    else:
        params += ["law_xi_re", "law_xi_im"]
    values = pi_parameters(spec, None if xi_input else xi_true, start)
    return Block(
        name,
        t=t,
        ts=ts,
        x=integral,
        u=u,
        p=p,
        dx=err,
        y=complex_div(v, xi, safe=True),
        states=("int_err_0", "int_err_1"),
        inputs=inputs,
        outputs=labels("u", 2),
        params=params,
        p_values=values,
        x0=pi_initial_state(spec),
    ).iosys()


def pi_controller(
    spec: ControllerSpec | None = None, *, start=None, name: str = "controller"
) -> ct.NonlinearIOSystem:
    """Certainty-equivalence PI law of eq. (12) on the estimate ``xi``.

    ``v = dxsd - K1 (xs - xsd) - K0 int (xs - xsd)`` and ``u = v / xi`` (complex
    division, equal to ``alpha^-1 R(theta)^T v``).  With ``xi`` exact the error
    obeys ``de/dt + K1 e + K0 int e = 0``.  A bumpless start subtracts the
    error and ``dxsd`` at t = 0 (``start``) from ``xs - xsd`` and ``dxsd``:
    the first command is zero and the error obeys the same dynamics less the
    constant ``K1 e(0) - dxsd(0)``.

    Parameters
    ----------
    spec : ControllerSpec, optional
        Gains ``k1``, ``k0`` (default ``diag(10, 10)``, ``diag(25, 25)``).
    start : tuple of 4 float, optional
        The start offsets of a bumpless start (``controller.bumpless``):
        ``(dx(0), dxsd(0))``, ``Scenario.law_start()``; by default zeros,
        eq. (12) as it is.
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``xs``, ``xsd``, ``dxsd``, ``xi``; output ``u``; states ``int_err_0..1``.

    Examples
    --------
    >>> ctrl = pi_controller()
    >>> ctrl.input_labels[-2:], ctrl.output_labels
    (['xi[0]', 'xi[1]'], ['u[0]', 'u[1]'])
    """
    spec = spec_arg(spec, ControllerSpec, "spec")
    return _pi_block(spec, True, 0j, name, start)


def calibrated_pi_controller(
    xi: complex, spec: ControllerSpec | None = None, *, start=None, name: str = "controller"
) -> ct.NonlinearIOSystem:
    """The PI law of eq. (12) with the true ``xi`` (a calibrated camera), for reference.

    Parameters
    ----------
    xi : complex
        The true ``alpha exp(j theta)`` (px/m).
    spec : ControllerSpec, optional
        Gains.
    start : tuple of 4 float, optional
        The start offsets of a bumpless start (``controller.bumpless``):
        ``(dx(0), dxsd(0))``, ``Scenario.law_start()``; by default zeros,
        eq. (12) as it is.
    name : str
        System name.

    Examples
    --------
    >>> calibrated_pi_controller(-400 + 0j).input_labels
    ['xs[0]', 'xs[1]', 'xsd[0]', 'xsd[1]', 'dxsd[0]', 'dxsd[1]']
    """
    spec = spec_arg(spec, ControllerSpec, "spec")
    return _pi_block(spec, False, complex(xi), name, start)


def nominal_pi_controller(
    prior: complex, spec: ControllerSpec | None = None, *, start=None, name: str = "controller"
) -> ct.NonlinearIOSystem:
    """The PI law of eq. (12) on the prior ``xi0`` held for ever.

    Uncalibrated certainty equivalence; with ``xi0 = alpha_prior`` (angle 0)
    it is the "assume the camera is aligned" scheme.  On a point the error
    obeys ``e' = -(xi / xi0)(K1 e + K0 int e)``, stable only while
    ``arg(xi / xi0)`` stays inside a margin below 90 degrees that the integral
    action narrows (``docs/estimators.md``).

    Parameters
    ----------
    prior : complex
        The prior ``xi0`` the law divides by.
    spec : ControllerSpec, optional
        Gains ``k1``, ``k0``.
    start : tuple of 4 float, optional
        The start offsets of a bumpless start (``controller.bumpless``):
        ``(dx(0), dxsd(0))``, ``Scenario.law_start()``; by default zeros,
        eq. (12) as it is.
    name : str
        System name.

    Examples
    --------
    >>> nominal_pi_controller(-400 + 0j).input_labels[-1]
    'dxsd[1]'
    """
    spec = spec_arg(spec, ControllerSpec, "spec", law="nominal-pi")
    return _pi_block(spec, False, complex(prior), name, start)


def transpose_parameters(spec: ControllerSpec, prior: complex, model: str) -> tuple[float, ...]:
    """Runtime parameters of the transpose-Jacobian law: gains and ``P = xi0 / |xi0|``.

    Parameters
    ----------
    spec : ControllerSpec
        The law's gains.
    prior : complex
        The prior ``xi0``; only its direction is used.
    model : {'kinematic', 'dynamic'}
        The arm's model: one gain for a kinematic arm, ``kp`` and ``kv`` for a dynamic one.
    """
    unit = complex(prior) / abs(prior)
    gains = (
        (spec.transpose_gain,) if model == "kinematic" else (*spec.transpose_kp, *spec.transpose_kv)
    )
    return (*gains, unit.real, unit.imag)


def transpose_jacobian_controller(
    prior: complex,
    spec: ControllerSpec | None = None,
    arm: ArmSpec | None = None,
    *,
    model: str = "kinematic",
    name: str = "controller",
) -> ct.NonlinearIOSystem:
    """Kelly's fixed-camera transpose-Jacobian regulator.

    Kinematic: ``dq = -k J(q)^T P^T (xs - xsd)``, put out as the joint
    velocity ``dqd`` (for ``kinematic_arm(command='joint')``).  Dynamic:
    ``tau = J(q)^T P^T Kp (xsd - xs) - Kv dq``, in place of the joint PD.
    ``P`` is the rotation of the unit complex number ``xi0 / |xi0|``: the
    prior's angle with the sign of ``alpha`` folded in (``alpha < 0`` is a
    rotation by pi; without it the law is positive feedback).  The loop is
    stable only while the angle between ``xi`` and ``xi0`` is below 90 degrees.

    Parameters
    ----------
    prior : complex
        The prior ``xi0``.
    spec : ControllerSpec, optional
        ``transpose_gain`` (kinematic), ``transpose_kp``, ``transpose_kv`` (dynamic).
    arm : ArmSpec, optional
        The arm whose Jacobian the law uses.
    model : {'kinematic', 'dynamic'}
        Which loop the law is for.
    name : str
        System name.

    Examples
    --------
    >>> transpose_jacobian_controller(-400 + 0j, model="dynamic").output_labels
    ['tau[0]', 'tau[1]']
    """
    spec = spec_arg(spec, ControllerSpec, "spec", law="transpose-jacobian")
    arm = spec_arg(arm, ArmSpec, "arm")
    n = arm.n
    kinematic = model == "kinematic"
    n_p = 3 if kinematic else 2 + n + 2
    nu = 4 + n if kinematic else 4 + 2 * n
    t, ts, x, u, p = symbols(0, nu, n_p)
    xs, xsd, q = u[0:2], u[2:4], u[4 : 4 + n]
    J = jacobian(q, arm.link_lengths)
    unit = p[-2:]
    err = xs - xsd
    if not kinematic:
        err = p[0:2] * err  # Kp (xs - xsd)
    rotated = complex_mul_conj(unit, err)  # P^T e = conj(xi0/|xi0|) e
    inputs = labels("xs", 2) + labels("xsd", 2) + labels("q", n)
    if kinematic:
        y, outputs = -p[0] * (J.T @ rotated), labels("dqd", n)
        params = ("jt_gain", "jt_unit_re", "jt_unit_im")
    else:
        dq_in = u[4 + n : 4 + 2 * n]
        y = -(J.T @ rotated) - p[2 : 2 + n] * dq_in
        inputs += labels("dq", n)
        outputs = labels("tau", n)
        params = (
            "jt_kp_0",
            "jt_kp_1",
            *[f"jt_kv_{i}" for i in range(n)],
            "jt_unit_re",
            "jt_unit_im",
        )
    return Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=y,
        inputs=inputs,
        outputs=outputs,
        params=params,
        p_values=transpose_parameters(spec, prior, model),
    ).iosys()


def joint_pd(
    robot: RobotSpec | None = None, arm: ArmSpec | None = None, *, name: str = "joint_pd"
) -> ct.NonlinearIOSystem:
    """Resolved-rate joint PD loop (``docs/design.md`` §1).

    ``dqd = J(q)^-1 u``; the state ``q_d`` integrates ``dqd`` from ``q(0)``;
    ``tau = Kp (q_d - q) + Kv (dqd - dq)``.

    Parameters
    ----------
    robot : RobotSpec, optional
        Gains ``kp``, ``kv`` (default: the paper's).
    arm : ArmSpec, optional
        The arm (its geometry gives ``J``, its ``q0`` the initial ``q_d``).
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``q``, ``dq``, ``u``; outputs ``tau``, ``dqd``; states ``qd[i]``.

    Examples
    --------
    >>> joint_pd().output_labels
    ['tau[0]', 'tau[1]', 'dqd[0]', 'dqd[1]']
    """
    arm = spec_arg(arm, ArmSpec, "arm")
    robot = spec_arg(robot, RobotSpec, "robot")
    n = arm.n
    kp, kv = robot.kp, robot.kv
    if len(kp) != n or len(kv) != n:
        raise ValueError(f"robot: kp and kv need {n} gains each, got {len(kp)} and {len(kv)}")
    t, ts, qd, u, p = symbols(n, 2 * n + 2, 2 * n)
    q, dq, v = u[:n], u[n : 2 * n], u[2 * n :]
    dqd = joint_velocity(jacobian(q, arm.link_lengths), v, arm.link_lengths)
    tau = p[:n] * (qd - q) + p[n : 2 * n] * (dqd - dq)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=qd,
        u=u,
        p=p,
        dx=dqd,
        y=ca.vertcat(tau, dqd),
        states=[f"qd[{i}]" for i in range(n)],
        inputs=labels("q", n) + labels("dq", n) + labels("u", 2),
        outputs=labels("tau", n) + labels("dqd", n),
        params=[f"kp_{i}" for i in range(n)] + [f"kv_{i}" for i in range(n)],
        p_values=joint_pd_parameters(robot),
        x0=joint_pd_initial_state(arm),
        checks=(singularity_check(name, q, arm.link_lengths, source="input"),),
    )
    return block.iosys()
