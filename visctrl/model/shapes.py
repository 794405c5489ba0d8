"""Reference path shapes, written once for both NumPy and CasADi arguments.

The reference block (CasADi) and the scenario's reachability check (NumPy) use
the same expressions, so the path that is checked is the path that is flown.
"""

from __future__ import annotations

import functools
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["SHAPES", "path_point", "path_start", "blend_step", "blended_point"]

SHAPES: tuple[str, ...] = ("circle", "lemniscate", "point")


def _symbolic(t: Any) -> bool:
    return isinstance(t, (ca.SX, ca.MX, ca.DM))


def _ops(t: Any):
    if _symbolic(t):
        return ca.cos, ca.sin
    return np.cos, np.sin


def blend_step(t: Any, blend: Any):
    """The quintic smooth step ``s(t / blend)``: 0 at t = 0, 1 from ``t = blend`` on.

    ``s(r) = 10 r^3 - 15 r^4 + 6 r^5`` has zero first and second derivatives
    at both ends, so a path joined through it keeps a continuous velocity and
    acceleration.  ``blend = 0`` is the step 1 from t = 0 on.

    Parameters
    ----------
    t : float, ndarray or casadi.SX
        Time (s).
    blend : float or casadi.SX
        The joining time (s), >= 0.

    Examples
    --------
    >>> [round(float(blend_step(t, 2.0)), 6) for t in (0.0, 1.0, 2.0, 3.0)]
    [0.0, 0.5, 1.0, 1.0]
    """
    if _symbolic(t) or _symbolic(blend):
        # Both branches are evaluated: the guarded divisor keeps the unused one finite.
        r = ca.fmin(ca.fmax(t, 0) / ca.fmax(blend, 1e-300), 1)
        return ca.if_else(blend > 0, r**3 * (10 - 15 * r + 6 * r**2), 1)
    if blend == 0:
        return np.ones_like(np.asarray(t, dtype=float))
    r = np.clip(np.asarray(t, dtype=float) / blend, 0.0, 1.0)
    return r**3 * (10 - 15 * r + 6 * r**2)


def blended_point(point: tuple, start: Any, t: Any, blend: Any):
    """``start + s(t / blend) (point - start)``: a path joined from ``start``.

    Parameters
    ----------
    point : (x, y)
        The path's point at ``t`` (:func:`path_point`).
    start : pair
        Where the joined path starts.
    t, blend
        As :func:`blend_step`.
    """
    s = blend_step(t, blend)
    return tuple(start[i] + s * (point[i] - start[i]) for i in range(2))


def path_point(shape: str, t: Any, center: Any, radius: Any, omega: Any):
    """Point of a reference path at time ``t``.

    Parameters
    ----------
    shape : {'circle', 'lemniscate', 'point'}
        ``circle``: ``center + radius (cos wt, sin wt)``;
        ``lemniscate``: ``center + radius (sin wt, sin wt cos wt)``;
        ``point``: ``center``.
    t : float, ndarray or casadi.SX
        Time (s).
    center : pair
        Centre of the path.
    radius, omega : float or casadi.SX
        Size of the path and its angular rate ``2 pi / period``.

    Returns
    -------
    (x, y) : tuple
        The two coordinates, of the type of ``t``.

    Examples
    --------
    >>> x, y = path_point("circle", 0.0, (1.0, 2.0), 0.5, 1.0)
    >>> float(x), float(y)
    (1.5, 2.0)
    """
    cos, sin = _ops(t)
    if shape == "circle":
        return center[0] + radius * cos(omega * t), center[1] + radius * sin(omega * t)
    if shape == "lemniscate":
        s = sin(omega * t)
        return center[0] + radius * s, center[1] + radius * s * cos(omega * t)
    if shape == "point":
        return center[0] + 0 * t, center[1] + 0 * t
    raise ValueError(f"shape: unknown reference shape {shape!r}; known: {', '.join(SHAPES)}")


@functools.cache
def _start_function(shape: str) -> ca.Function:
    t, c, r, w = ca.SX.sym("t"), ca.SX.sym("c", 2), ca.SX.sym("r"), ca.SX.sym("w")
    p = ca.vertcat(*path_point(shape, t, c, r, w))
    return ca.Function("path_start", [t, c, r, w], [p, ca.jacobian(p, t)])


def path_start(shape: str, center: Any, radius: float, omega: float):
    """A path's point and velocity at t = 0, from the expression the reference block flies.

    Parameters
    ----------
    shape, center, radius, omega
        As :func:`path_point`.

    Returns
    -------
    point, velocity : numpy.ndarray
        Each of shape (2,).

    Examples
    --------
    >>> p, v = path_start("circle", (1.0, 2.0), 0.5, 2.0)
    >>> p.tolist(), (v + 0.0).tolist()  # + 0.0: the derivative's -0.0 printed as 0.0
    ([1.5, 2.0], [0.0, 1.0])
    """
    p, v = _start_function(shape)(0.0, ca.DM(center), radius, omega)
    return np.asarray(p, dtype=float).ravel(), np.asarray(v, dtype=float).ravel()
