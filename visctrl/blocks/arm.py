"""Planar arm blocks: the kinematic arm and the rigid-body (dynamic) arm."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import control as ct
import numpy as np

from ..model.dynamics import forward_dynamics
from ..model.kinematics import SINGULARITY_TOL, jacobian, joint_velocity, manipulability
from ..scenario.checks import spec_arg
from ..scenario.sections import ArmSpec
from ..signals import labels
from .block import Block, Check, symbols

__all__ = ["kinematic_arm", "dynamic_arm", "singularity_check", "arm_initial_state"]


def arm_initial_state(arm: ArmSpec, model: str) -> np.ndarray:
    """The arm block's initial state: ``q0`` (kinematic) or ``q0, dq0`` (dynamic).

    Parameters
    ----------
    arm : ArmSpec
        The arm.
    model : {'kinematic', 'dynamic'}
        The arm's model.
    """
    if model == "dynamic":
        return np.concatenate([arm.q0, arm.dq0])
    return np.asarray(arm.q0, dtype=float)


def singularity_check(name: str, q: ca.SX, lengths, *, source: str = "state") -> Check:
    """A :class:`Check` that stops a run where ``J(q)`` turns singular.

    ``q`` is the first part of the block's state (``source='state'``) or of its
    input (``source='input'``).  For two links ``det J`` is also given as the
    check's signed measure, so that a fixed-step run that steps over
    ``det J = 0`` between two evaluations is caught too.

    Parameters
    ----------
    name : str
        The block's name, for the message.
    q : casadi.SX
        The joint angle symbols (a part of the block's state or input).
    lengths : sequence of float
        Link lengths (m).
    source : {'state', 'input'}
        Where ``q`` comes from, for the message.
    """
    J = jacobian(q, lengths)
    w = manipulability(J, lengths)
    # det J of two links in closed form, l1 l2 sin(q2): one sine where J's
    # determinant takes four, in every frame a sampled check evaluates it twice.
    signed = float(lengths[0]) * float(lengths[1]) * ca.sin(q[1]) if q.numel() == 2 else None
    return Check(w - SINGULARITY_TOL, _SingularMessage(name, q.numel(), source), signed)


@dataclass(frozen=True)
class _SingularMessage:
    """The message of :func:`singularity_check` (an object, so that blocks pickle)."""

    name: str
    n: int
    source: str

    def __call__(self, t, x, u) -> str:
        qv = x[: self.n] if self.source == "state" else u[: self.n]
        return (
            f"{self.name}: Jacobian singular at t = {t:.4f} s, q = "
            f"[{', '.join(f'{v:.4f}' for v in qv)}] rad "
            f"(manipulability below {SINGULARITY_TOL:g})"
        )


def kinematic_arm(
    arm: ArmSpec | None = None, *, command: str = "cartesian", name: str = "arm"
) -> ct.NonlinearIOSystem:
    """Kinematic arm ``dq = J(q)^+ u`` with outputs ``q`` and ``vel = J(q) dq``.

    Parameters
    ----------
    arm : ArmSpec, optional
        Geometry and initial configuration (default: the paper's arm).
    command : {'cartesian', 'joint'}
        ``cartesian``: the input is the Cartesian command ``u`` (inverted through
        ``J``, so a singular ``J`` stops the run); ``joint``: the input is the
        joint velocity ``dqd`` itself, for joint-space laws (no inversion).
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``u[0..1]`` (or ``dqd[i]``); outputs ``q[i]``, ``vel[0..1]``; states ``q[i]``.

    Examples
    --------
    >>> sys = kinematic_arm()
    >>> sys.input_labels, sys.output_labels
    (['u[0]', 'u[1]'], ['q[0]', 'q[1]', 'vel[0]', 'vel[1]'])
    """
    arm = spec_arg(arm, ArmSpec, "arm")
    n = arm.n
    if command not in ("cartesian", "joint"):
        raise ValueError(f"command: expected 'cartesian' or 'joint', got {command!r}")
    joint = command == "joint"
    t, ts, q, u, p = symbols(n, n if joint else 2, 0)
    J = jacobian(q, arm.link_lengths)
    dq = u if joint else joint_velocity(J, u, arm.link_lengths)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=q,
        u=u,
        p=p,
        dx=dq,
        y=ca.vertcat(q, J @ dq),
        states=labels("q", n),
        inputs=labels("dqd", n) if joint else labels("u", 2),
        outputs=labels("q", n) + labels("vel", 2),
        x0=arm_initial_state(arm, "kinematic"),
        checks=() if joint else (singularity_check(name, q, arm.link_lengths),),
    )
    return block.iosys()


def dynamic_arm(
    arm: ArmSpec | None = None, *, tau_max=None, name: str = "arm"
) -> ct.NonlinearIOSystem:
    """Rigid-body arm ``H(q) ddq + C(q, dq) dq = sat(tau)`` (``G = 0``, horizontal plane).

    ``ddq`` by the articulated-body algorithm
    (``visctrl.model.dynamics.forward_dynamics``), which is the
    Lagrangian's ``H`` and ``C`` solved without forming them.  With ``tau_max``
    the torque each joint receives is clamped to ``[-tau_max_i, tau_max_i]``,
    a hard clamp as a saturated drive applies it (``docs/tuning.md``); the
    right-hand side stays continuous, so both back ends integrate it.

    Parameters
    ----------
    arm : ArmSpec, optional
        Geometry, mass properties and initial state (default: the paper's arm).
    tau_max : sequence of float, optional
        Torque limit of each joint (N m); default none.
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``tau[i]``; outputs ``q[i]``, ``dq[i]``, ``vel[0..1]``; states ``q[i]``, ``dq[i]``.

    Examples
    --------
    >>> dynamic_arm().output_labels
    ['q[0]', 'q[1]', 'dq[0]', 'dq[1]', 'vel[0]', 'vel[1]']
    """
    arm = spec_arg(arm, ArmSpec, "arm")
    n = arm.n
    t, ts, x, tau, p = symbols(2 * n, n, 0)
    q, dq = x[:n], x[n:]
    applied = tau
    if tau_max is not None:
        limit = np.asarray(tau_max, dtype=float).reshape(-1)
        if limit.size != n or not np.all(limit > 0):
            raise ValueError(f"tau_max: expected {n} limits > 0, got {tuple(limit)}")
        applied = ca.fmin(ca.fmax(tau, -ca.DM(limit)), ca.DM(limit))
    # The articulated-body recursion: linear in the links, the Lagrangian's mechanics.
    ddq = forward_dynamics(
        q, dq, applied, arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias
    )
    J = jacobian(q, arm.link_lengths)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=tau,
        p=p,
        dx=ca.vertcat(dq, ddq),
        y=ca.vertcat(q, dq, J @ dq),
        states=labels("q", n) + labels("dq", n),
        inputs=labels("tau", n),
        outputs=labels("q", n) + labels("dq", n) + labels("vel", 2),
        x0=arm_initial_state(arm, "dynamic"),
    )
    return block.iosys()
