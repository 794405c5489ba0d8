"""Forward dynamics of a planar serial arm by the articulated-body algorithm, in CasADi.

``H(q) ddq + C(q, dq) dq = tau`` solved for ``ddq`` without forming ``H``:
Featherstone's articulated-body algorithm in planar spatial algebra (motion
vectors ``(omega, v_x, v_y)``, force vectors ``(n, f_x, f_y)``, each link's
frame at its joint with ``x`` along the link), three passes over the links,
so its expression grows linearly with them where the Lagrangian's ``H`` (a
Hessian), ``C`` (a Jacobian of ``H dq``) and a symbolic solve grow as
``n^2`` and more.  It is the same mechanics: ``tests/test_dynamics.py`` holds
it against :func:`~visctrl.model.kinematics.kinetic_energy`'s Lagrangian to
rounding for 2 to 8 links.
"""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca

__all__ = ["forward_dynamics"]


def _transform(angle, offset: float) -> ca.SX:
    """Motion transform from a link's frame to the next: ``offset`` m along, turned ``angle``."""
    c, s = ca.cos(angle), ca.sin(angle)
    # E = R(angle)^T; the translation r = (offset, 0) gives E (-r_y, r_x) = E (0, offset).
    return ca.vertcat(
        ca.horzcat(1, 0, 0),
        ca.horzcat(s * offset, c, s),
        ca.horzcat(c * offset, -s, c),
    )


def _cross_motion(v) -> ca.SX:
    """``v x`` on motion vectors (planar ``crm``)."""
    w, vx, vy = v[0], v[1], v[2]
    return ca.vertcat(ca.horzcat(0, 0, 0), ca.horzcat(vy, 0, -w), ca.horzcat(-vx, w, 0))


def _congruence(X, A) -> ca.SX:
    """``X^T A X`` for a symmetric ``A``: its upper triangle, mirrored (half the work saved)."""
    M = A @ X
    out = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(i, 3):
            out[i][j] = out[j][i] = ca.dot(X[:, i], M[:, j])
    return ca.vertcat(*[ca.horzcat(*row) for row in out])


def _articulated(IA, U, invD) -> ca.SX:
    """``IA - U U^T / D`` with ``U = IA S``, ``D = U_0``: its first row and column are zero.

    They are ``IA_0j - U_0 U_j / U_0``, exactly zero, and so set: the joint
    passes no torque about its own axis, and the congruence and products that
    follow skip them (rounding would leave a residue there for them to carry).
    """
    a = IA[1, 1] - U[1] * U[1] * invD
    b = IA[1, 2] - U[1] * U[2] * invD
    d = IA[2, 2] - U[2] * U[2] * invD
    return ca.vertcat(ca.horzcat(0, 0, 0), ca.horzcat(0, a, b), ca.horzcat(0, b, d))


def _inertia(mass: float, com: float, inertia: float) -> ca.DM:
    """A link's spatial inertia at its joint, its centre of mass ``com`` m along it."""
    return ca.DM(
        [
            [inertia + mass * com**2, 0.0, mass * com],
            [0.0, mass, 0.0],
            [mass * com, 0.0, mass],
        ]
    )


def forward_dynamics(
    q: ca.SX,
    dq: ca.SX,
    tau: ca.SX,
    lengths: Sequence[float],
    com_lengths: Sequence[float],
    masses: Sequence[float],
    inertias: Sequence[float],
) -> ca.SX:
    """Joint accelerations ``ddq`` of the chain under joint torques ``tau`` (``G = 0``).

    Parameters
    ----------
    q, dq, tau : casadi.SX
        Joint angles (rad, each relative to the link before), joint
        velocities (rad/s) and joint torques (N m), columns of n.
    lengths : sequence of float
        Link lengths (m).
    com_lengths : sequence of float
        Distance (m) from each joint to its link's centre of mass.
    masses : sequence of float
        Link masses (kg).
    inertias : sequence of float
        Link moments of inertia about their centres of mass (kg m^2).

    Returns
    -------
    casadi.SX
        ``ddq``, a column of n: ``H(q)^-1 (tau - C(q, dq) dq)``.

    Examples
    --------
    >>> q, dq, tau = ca.SX.sym("q", 2), ca.SX.sym("dq", 2), ca.SX.sym("tau", 2)
    >>> ddq = forward_dynamics(q, dq, tau, (1.0, 1.0), (0.5, 0.5), (1.0, 1.0), (0.0, 0.0))
    >>> f = ca.Function("f", [q, dq, tau], [ddq])
    >>> # Point masses at the middles, stretched: H = [[2.5, 0.75], [0.75, 0.25]].
    >>> float(f([0, 0], [0, 0], [0, 1])[1])  # a torque on the last joint: 2.5 / det H
    40.0
    """
    n = q.numel()
    S = ca.DM([1.0, 0.0, 0.0])  # a revolute joint about the plane's normal
    X, v, c, IA, pA = [], [], [], [], []
    # Pass 1, out along the chain: velocities, velocity-product accelerations, bias forces.
    for i in range(n):
        Xi = _transform(q[i], lengths[i - 1] if i else 0.0)
        vJ = S * dq[i]
        vi = Xi @ v[i - 1] + vJ if i else vJ
        Ii = _inertia(masses[i], com_lengths[i], inertias[i])
        X.append(Xi)
        v.append(vi)
        c.append(_cross_motion(vi) @ vJ)
        IA.append(Ii)
        # crf(v) I v with crf(v) = -crm(v)^T.
        pA.append(-_cross_motion(vi).T @ (Ii @ vi))
    # Pass 2, back to the base: articulated inertias and bias forces.
    # One division a link: 1 / D_i (a constant at the last link), then products.
    U, invD, u = [None] * n, [None] * n, [None] * n
    for i in reversed(range(n)):
        U[i] = IA[i] @ S
        invD[i] = 1 / U[i][0]
        u[i] = tau[i] - pA[i][0]
        if i:
            Ia = _articulated(IA[i], U[i], invD[i])
            pa = pA[i] + Ia @ c[i] + U[i] * (u[i] * invD[i])
            IA[i - 1] = IA[i - 1] + _congruence(X[i], Ia)
            pA[i - 1] = pA[i - 1] + X[i].T @ pa
    # Pass 3, out again: accelerations (the base does not move; no gravity in the plane).
    ddq, a = [], None
    for i in range(n):
        ai = X[i] @ a + c[i] if i else c[i]
        ddq_i = (u[i] - ca.dot(U[i], ai)) * invD[i]
        ddq.append(ddq_i)
        a = ai + S * ddq_i
    return ca.vertcat(*ddq)
