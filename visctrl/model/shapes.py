"""Reference path shapes, written once for both NumPy and CasADi arguments.

The reference block (CasADi) and the scenario's reachability check (NumPy) use
the same expressions, so the path that is checked is the path that is flown.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["SHAPES", "path_point"]

SHAPES: tuple[str, ...] = ("circle", "lemniscate", "point")


def _ops(t: Any):
    if isinstance(t, (ca.SX, ca.MX, ca.DM)):
        return ca.cos, ca.sin
    return np.cos, np.sin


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
