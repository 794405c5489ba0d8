"""Planar serial-arm kinematics and Lagrangian dynamics, defined once in CasADi.

Every Jacobian here is CasADi's symbolic derivative of the forward kinematics;
the inertia matrix and the Coriolis/centripetal vector follow from the
Lagrangian.  Nothing is hand-differentiated.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from ..errors import brief as _brief
from .buffers import buffered

__all__ = [
    "SINGULARITY_TOL",
    "forward_kinematics",
    "jacobian",
    "manipulability",
    "kinetic_energy",
    "inertia_matrix",
    "bias_vector",
    "joint_velocity",
    "KinematicsFunctions",
    "kinematics_functions",
    "reach_annulus",
    "joint_inertias",
]

#: A configuration is singular when ``sqrt(det(J J^T)) / (sum l)^2`` falls below this.
SINGULARITY_TOL = 1e-4


def _angles(q: ca.SX) -> list:
    phi, out = 0, []
    for i in range(q.numel()):
        phi = phi + q[i]
        out.append(phi)
    return out


def forward_kinematics(q: ca.SX, lengths: Sequence[float]) -> ca.SX:
    """End-point position ``f(q)`` (m, robot frame) of a planar chain.

    Parameters
    ----------
    q : casadi.SX
        Joint angles (rad), a column of n.
    lengths : sequence of float
        Link lengths (m), n of them.
    """
    x = y = 0
    for length, (c, s) in zip(lengths, _directions(q), strict=True):
        x, y = x + length * c, y + length * s
    return ca.vertcat(x, y)


def _directions(q: ca.SX) -> list:
    """``(cos, sin)`` of each link's absolute angle ``q_1 + ... + q_i``.

    Each by the angle-addition formulas from the one before and the joint's
    own angle, so that a chain of n links costs n sines and cosines, those of
    the joint angles that the dynamics uses too, not another n.
    """
    out, c, s = [], None, None
    for i in range(q.numel()):
        ci, si = ca.cos(q[i]), ca.sin(q[i])
        c, s = (ci, si) if c is None else (c * ci - s * si, s * ci + c * si)
        out.append((c, s))
    return out


def jacobian(q: ca.SX, lengths: Sequence[float]) -> ca.SX:
    """Analytic Jacobian ``J(q) = df/dq`` (2 x n).

    Column ``j`` is ``sum_{i >= j} l_i (-sin phi_i, cos phi_i)``, summed from
    the last link back, so that it grows linearly with the links
    (``tests/test_kinematics.py`` holds it to CasADi's derivative of
    :func:`forward_kinematics`).

    Parameters
    ----------
    q : casadi.SX
        Joint angles (rad), a column of n.
    lengths : sequence of float
        Link lengths (m), n of them.
    """
    cols, x, y = [], 0, 0
    for length, (c, s) in reversed(list(zip(lengths, _directions(q), strict=True))):
        x, y = x - length * s, y + length * c
        cols.append(ca.vertcat(x, y))
    return ca.horzcat(*reversed(cols))


def manipulability(J: ca.SX, lengths: Sequence[float]) -> ca.SX:
    """Scale-free manipulability ``sqrt(det(J J^T)) / (sum l)^2``.

    Parameters
    ----------
    J : casadi.SX
        The Jacobian ``J(q)`` (2 x n).
    lengths : sequence of float
        Link lengths (m): their sum scales the measure to the arm's size.
    """
    scale = float(sum(lengths)) ** 2
    if J.shape[0] == J.shape[1]:
        # sqrt(det(J J^T)) is |det J| for a square J, without the square root.
        return ca.fabs(ca.det(J)) / scale
    return ca.sqrt(ca.fmax(ca.det(J @ J.T), 0)) / scale


def joint_velocity(J: ca.SX, v: ca.SX, lengths: Sequence[float]) -> ca.SX:
    """Joint velocity ``J^+ v`` (``J^-1 v`` for two links, least norm otherwise).

    Zero where ``J`` is singular, so that an output evaluated at a singular
    configuration (python-control first evaluates every output with zero
    inputs) is finite; the blocks' checks stop a run that gets there.

    Parameters
    ----------
    J : casadi.SX
        The Jacobian ``J(q)`` (2 x n).
    v : casadi.SX
        End-point velocity (m/s, robot frame), a column of 2.
    lengths : sequence of float
        Link lengths (m), for the singularity test (:func:`manipulability`).
    """
    if J.shape[0] == J.shape[1]:
        dq = ca.solve(J, v)
    else:
        dq = J.T @ ca.solve(J @ J.T, v)
    regular = manipulability(J, lengths) > SINGULARITY_TOL
    return ca.if_else(regular, dq, ca.DM.zeros(dq.numel()))


def kinetic_energy(
    q: ca.SX,
    dq: ca.SX,
    lengths: Sequence[float],
    com_lengths: Sequence[float],
    masses: Sequence[float],
    inertias: Sequence[float],
) -> ca.SX:
    """Kinetic energy of the chain: point masses at the centres plus link inertias.

    Parameters
    ----------
    q, dq : casadi.SX
        Joint angles (rad) and joint velocities (rad/s), columns of n.
    lengths : sequence of float
        Link lengths (m).
    com_lengths : sequence of float
        Distance (m) from each joint to its link's centre of mass.
    masses : sequence of float
        Link masses (kg).
    inertias : sequence of float
        Link moments of inertia about their centres of mass (kg m^2).
    """
    phi = _angles(q)
    dphi = _angles(dq)
    T = 0
    base = ca.vertcat(0, 0)
    for i in range(q.numel()):
        c = base + com_lengths[i] * ca.vertcat(ca.cos(phi[i]), ca.sin(phi[i]))
        vc = ca.jacobian(c, q) @ dq
        T = T + 0.5 * masses[i] * ca.dot(vc, vc) + 0.5 * inertias[i] * dphi[i] ** 2
        base = base + lengths[i] * ca.vertcat(ca.cos(phi[i]), ca.sin(phi[i]))
    return T


def inertia_matrix(T: ca.SX, dq: ca.SX) -> ca.SX:
    """Inertia matrix ``H(q) = d^2 T / d dq^2``.

    Parameters
    ----------
    T : casadi.SX
        Kinetic energy (:func:`kinetic_energy`).
    dq : casadi.SX
        The joint velocity symbols ``T`` is a function of.
    """
    return ca.hessian(T, dq)[0]


def bias_vector(T: ca.SX, q: ca.SX, dq: ca.SX) -> ca.SX:
    """Coriolis and centripetal torques ``C(q, dq) dq`` from Lagrange's equations.

    ``d/dt dT/d(dq) - dT/dq = H q'' + (d(H dq)/dq) dq - dT/dq``.

    Parameters
    ----------
    T : casadi.SX
        Kinetic energy (:func:`kinetic_energy`).
    q, dq : casadi.SX
        The joint angle and velocity symbols ``T`` is a function of.
    """
    H = inertia_matrix(T, dq)
    return ca.jacobian(H @ dq, q) @ dq - ca.gradient(T, q)


class KinematicsFunctions:
    """Numerical CasADi functions of an arm's geometry, for checks and post-processing.

    Parameters
    ----------
    lengths : sequence of float
        Link lengths (m).

    Examples
    --------
    >>> k = KinematicsFunctions((0.3, 0.21))
    >>> k.position((0.0, 0.0)).round(3).tolist()
    [0.51, 0.0]
    """

    def __init__(self, lengths: Sequence[float]):
        self.lengths = tuple(float(v) for v in lengths)
        q = ca.SX.sym("q", len(self.lengths))
        J = jacobian(q, self.lengths)
        self._fk = ca.Function("fk", [q], [forward_kinematics(q, self.lengths)])
        self._J = ca.Function("J", [q], [J])
        self._w = ca.Function("w", [q], [manipulability(J, self.lengths)])
        # One configuration is evaluated through this thread's buffers, without
        # the conversions to and from DM of a call;
        # positions of many go through the call, which maps over columns.
        self._n = len(self.lengths)
        self._shape = (self._n,)

    def position(self, q) -> np.ndarray:
        """End-point position(s); ``q`` of shape (n,) or (n, N).

        Parameters
        ----------
        q : array_like
            Joint angles (rad), of shape (n,) or (n, N).
        """
        q = _joint_angles(q, self._n, many=True)
        if q.shape == self._shape:
            return _value(self._fk, q).ravel()
        return np.array(self._fk(q)).squeeze()

    def point(self, q) -> complex:
        """The end point at ``q`` as a complex number ``x + j y`` (m), as the loop's ``w``.

        Parameters
        ----------
        q : array_like
            Joint angles (rad), n of them.

        Examples
        --------
        >>> KinematicsFunctions((0.3, 0.21)).point((0.0, 0.0))
        (0.51+0j)
        """
        x, y = _value(self._fk, _joint_angles(q, self._n)).ravel()
        return complex(x, y)

    def positions(self, q: np.ndarray) -> np.ndarray:
        """End-point positions (2, N) of joint trajectories ``q`` (n, N).

        Parameters
        ----------
        q : ndarray
            Joint angles (rad), one column per sample (n, N).
        """
        q = _joint_angles(q, self._n, many=True)
        if q.ndim != 2:
            raise ValueError(f"q: expected ({self._n}, N) joint angles (rad), got shape {q.shape}")
        return np.array(self._fk.map(q.shape[1])(q))

    def jacobian(self, q) -> np.ndarray:
        """Jacobian ``J(q)`` (2 x n).

        Parameters
        ----------
        q : array_like
            Joint angles (rad), n of them.
        """
        q = _joint_angles(q, self._n)
        return _value(self._J, q) if q.shape == self._shape else np.array(self._J(q))

    def manipulability(self, q) -> float:
        """Scale-free manipulability at ``q``; singular below ``SINGULARITY_TOL``.

        Parameters
        ----------
        q : array_like
            Joint angles (rad), n of them.
        """
        q = _joint_angles(q, self._n)
        return _value(self._w, q).item() if q.shape == self._shape else float(self._w(q))


def _joint_angles(q, n: int, many: bool = False) -> np.ndarray:
    """``q`` as ``n`` joint angles (``(n, N)`` of them too, ``many``), or refused naming ``q``."""
    a = np.asarray(q)
    if a.dtype.kind not in "iuf":  # strings, bools, complex numbers are no angles
        raise TypeError(f"q: expected {n} joint angles (rad), got {_brief(q)}")
    a = a.astype(float, copy=False)
    if a.shape == (n,) or (many and a.ndim == 2 and a.shape[0] == n and a.shape[1] > 0):
        return a
    what = f"{n} joint angles (rad)" + (f", or ({n}, N) of them" if many else "")
    raise ValueError(f"q: expected {what}, got an array of shape {a.shape}")


def _value(fn: ca.Function, q: np.ndarray) -> np.ndarray:
    """``fn(q)``'s one result, evaluated through this thread's buffers (a copy)."""
    return buffered(fn).views(q)[0].copy()


def kinematics_functions(lengths) -> KinematicsFunctions:
    """Shared :class:`KinematicsFunctions` of an arm geometry (built once per geometry).

    Numeric forward kinematics and Jacobian for a robot's own loop: the end
    point's position a per-frame identifier takes (``FrameEstimator.update``'s
    ``position``), from the joint angles read with the frame.

    Parameters
    ----------
    lengths : sequence of float or ArmSpec
        Link lengths (m), or an arm whose ``link_lengths`` they are.

    Examples
    --------
    >>> import visctrl
    >>> k = visctrl.kinematics_functions(visctrl.Scenario.paper().arm)
    >>> k.point((0.0, 0.0))
    (0.51+0j)
    """
    lengths = getattr(lengths, "link_lengths", lengths)
    try:
        if not isinstance(lengths, (str, bytes)):
            lengths = tuple(lengths)  # read once: an iterator is checked and used alike
        # A string iterates into characters and a bool is a number: neither is a length.
        if isinstance(lengths, (str, bytes)) or any(
            isinstance(v, (bool, np.bool_)) for v in lengths
        ):
            raise TypeError
        key = tuple(float(v) for v in lengths)
    except (TypeError, ValueError):
        raise TypeError(f"lengths: expected link lengths (m), got {_brief(lengths)}") from None
    if not key or not all(math.isfinite(v) and v > 0 for v in key):
        raise ValueError(f"lengths: expected finite link lengths > 0 (m), got {lengths!r}")
    return _shared(key)


@functools.lru_cache(maxsize=64)
def _shared(lengths: tuple[float, ...]) -> KinematicsFunctions:
    return KinematicsFunctions(lengths)


def reach_annulus(lengths: Sequence[float]) -> tuple[float, float]:
    """Inner and outer radius (m) of the workspace of a planar chain.

    Parameters
    ----------
    lengths : sequence of float
        Link lengths (m).
    """
    total = float(sum(lengths))
    inner = max(0.0, max(2 * float(v) - total for v in lengths))
    return inner, total


@functools.lru_cache(maxsize=64)
def joint_inertias(
    lengths: tuple[float, ...],
    com_lengths: tuple[float, ...],
    masses: tuple[float, ...],
    inertias: tuple[float, ...],
) -> ca.Function:
    """``q -> diag H(q)``: the inertia each joint moves with the others held (kg m^2).

    The diagonal of the inertia matrix (:func:`inertia_matrix`), the largest
    inertia a joint's own loop sees, so that a damping ratio taken with it
    is the joint loop's smallest.  Built once per arm.

    Parameters
    ----------
    lengths, com_lengths, masses, inertias : tuple of float
        The arm's links, as :func:`kinetic_energy` takes them.

    Examples
    --------
    >>> f = joint_inertias((1.0, 1.0), (0.5, 0.5), (1.0, 1.0), (0.0, 0.0))
    >>> [round(float(v), 6) for v in f([0.0, 0.0]).full().ravel()]  # m (l/2)^2 + m (l + l/2)^2
    [2.5, 0.25]
    """
    n = len(lengths)
    q, dq = ca.SX.sym("q", n), ca.SX.sym("dq", n)
    H = inertia_matrix(kinetic_energy(q, dq, lengths, com_lengths, masses, inertias), dq)
    return ca.Function("joint_inertias", [q], [ca.diag(H)], ["q"], ["m"])
