"""The tuning's limits and checks aggregated by windows of samples (``TuneOptions.constraints``).

A limited row of the rollout is constrained at each of its samples by the
exact formulation; here each camera's constrained samples of a row are cut
into ``windows`` runs of consecutive samples, and each run gives IPOPT one
constraint: a Kreisselmeier–Steinhauser bound

    KS(v) = max(v) + log(sum(exp(rho (v - max(v))))) / rho  <=  s,

smooth and never below ``max(v)``, with ``v`` the row's values over its limit
(both signs of a signed row).  ``s`` is a correction of each window, a
parameter of the compiled NLP: ``1 + KS - max`` at the last solution
(:func:`corrections`), so that the bound reads ``max(v) <= 1`` where the
solution is, and a re-solve from there meets the per-sample limits.  A
block's check keeps ``-KS(-v) >= 0`` (its least value over the window at
least zero, conservatively).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

__all__ = ["Window", "window_layout", "ks", "ks_values", "corrections", "MARGIN"]

#: How far inside its limit a corrected window aims (of the limit): a change
#: of the objective far below the 1 % the windows are held to, so that the
#: last solve ends inside the per-sample limits rather than a few 1e-6 out.
MARGIN = 1e-4


@dataclass(frozen=True)
class Window:
    """One window: where its samples are and how they read.

    Attributes
    ----------
    row : int
        The row of ``Z`` (a limited signal, or a block's check or sign).
    index : ndarray
        Its samples, as indices into ``vec(Z)``.
    where : ndarray
        Their positions among the row's constrained samples (``TuneNLP._z_rows``),
        where a check's per-sample weights are read.
    limit : int or None
        Which limit window it is (its correction's index), ``None`` for a check.
    signed : bool
        Whether both signs of the value are bounded (a limit that is not squared).
    """

    row: int
    index: np.ndarray
    where: np.ndarray
    limit: int | None
    signed: bool


def window_layout(rows: list[list[int]], cameras: int, windows: int, limits: int, signed) -> list:
    """Each row's windows, camera by camera, in order.

    Parameters
    ----------
    rows : list of list of int
        Each row's constrained samples, indices into ``vec(Z)``, camera by
        camera with as many for each (``TuneNLP._z_rows``).
    cameras : int
        The cameras.
    windows : int
        Windows a row has at each camera (fewer where it has fewer samples).
    limits : int
        The first ``limits`` rows are limits (corrected), the rest checks.
    signed : sequence of bool
        Whether each limit row is bounded on both signs.
    """
    out, n_limit = [], 0
    for r, idx in enumerate(rows):
        idx = np.asarray(idx, dtype=int).reshape(cameras, -1)
        count = idx.shape[1]
        cuts = np.array_split(np.arange(count), min(windows, count)) if count else []
        for c in range(cameras):
            for part in cuts:
                limit = n_limit if r < limits else None
                n_limit += r < limits
                out.append(Window(r, idx[c, part], c * count + part, limit, bool(
                    r < limits and signed[r])))  # fmt: skip
    return out


def ks(v, rho):
    """The shifted Kreisselmeier–Steinhauser bound of a CasADi vector ``v``.

    Parameters
    ----------
    v : casadi.MX
        A column of values.
    rho : float or casadi.MX
        Its sharpness.
    """
    m = ca.mmax(v)
    return m + ca.log(ca.sum1(ca.exp(rho * (v - m)))) / rho


def ks_values(V: list[np.ndarray], rho: float) -> tuple[np.ndarray, np.ndarray]:
    """Each window's bound (:func:`ks`) and exact maximum, from its values ``V``.

    Parameters
    ----------
    V : list of ndarray
        Each window's values (as the constraint reads them).
    rho : float
        The bound's sharpness.
    """
    mx = np.array([v.max() for v in V])
    bound = np.array(
        [m + np.log(np.sum(np.exp(rho * (v - m)))) / rho for v, m in zip(V, mx, strict=True)]
    )
    return bound, mx


def corrections(V: list[np.ndarray], rho: float) -> np.ndarray:
    """Each limit window's correction at the point ``V`` was read at: ``1 + KS - max``.

    With it the window's bound ``KS <= s`` reads ``max <= 1`` there; the
    gap ``KS - max`` is at least zero and at most ``log(samples) / rho``.
    A window whose peak is over its limit aims as far inside (at most its
    gap, so ``s >= 1``): its overshoot is the gap's change between solves,
    which shrinks from one to the next, so that the next solve ends inside
    rather than as far out again; every window aims :data:`MARGIN` inside
    besides, for what IPOPT's own tolerance leaves.

    Parameters
    ----------
    V : list of ndarray
        Each limit window's values.
    rho : float
        The bound's sharpness.
    """
    bound, mx = ks_values(V, rho)
    gap = np.maximum(bound - mx, 0.0)
    return 1.0 + gap - np.minimum(np.maximum(mx - 1.0, 0.0) + MARGIN, gap)
