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

__all__ = [
    "Window",
    "WindowMatrices",
    "window_layout",
    "window_matrices",
    "ks",
    "ks_values",
    "corrections",
    "MARGIN",
    "as_dm",
]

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
    """The windows camera by camera, each camera's row by row, in order.

    Every camera's windows are the first camera's, its samples a whole
    camera's block of ``vec(Z)`` further on: one camera's windows, mapped over
    the cameras, are the NLP's rows (:meth:`TuneNLP._window_functions`).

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
    per_row = [np.asarray(idx, dtype=int).reshape(cameras, -1) for idx in rows]
    for c in range(cameras):
        for r, idx in enumerate(per_row):
            count = idx.shape[1]
            cuts = np.array_split(np.arange(count), min(windows, count)) if count else []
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


def ks_values(V: list[np.ndarray], rho) -> tuple[np.ndarray, np.ndarray]:
    """Each window's bound (:func:`ks`) and exact maximum, from its values ``V``.

    Parameters
    ----------
    V : list of ndarray
        Each window's values (as the constraint reads them).
    rho : float or ndarray
        The bound's sharpness, or each window's.
    """
    mx = np.array([v.max() for v in V])
    rho = np.broadcast_to(np.asarray(rho, dtype=float), mx.shape)
    bound = np.array(
        [m + np.log(np.sum(np.exp(r * (v - m)))) / r for v, m, r in zip(V, mx, rho, strict=True)]
    )
    return bound, mx


def corrections(V: list[np.ndarray], rho) -> np.ndarray:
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


#: The value a window's padding takes, below any value a constraint reads:
#: ``exp(rho (pad - max))`` is zero, and the padding never the window's maximum.
_PAD = -1e300


@dataclass(frozen=True)
class WindowMatrices:
    """The windows as index vectors, so that their bounds are a few vector operations.

    Every window's entries (a sample of its row, twice for both signs of a
    signed limit) are one vector ``u`` of ``n`` entries, read from ``vec(Z)``
    at ``sample``; ``slot`` lays them out as the columns of a matrix of
    ``length`` rows, one column a window, padded where a window is shorter.
    Built once per NLP for one camera's windows, which the NLP maps over the
    cameras, they keep the compiled NLP's size independent of the number of
    windows and of cameras: a window by window expression of hundreds of
    windows grew the generated code past what the compiler builds in
    minutes.  Each is a gather (CasADi's ``GetNonzeros``, one load an
    entry), where products with sparse selection matrices cost some 30 ns a
    nonzero, in compiled code as in the virtual machine.

    Attributes
    ----------
    sample : numpy.ndarray
        ``n``: each entry's sample, an index into ``vec(Z)``.
    source : numpy.ndarray
        ``n``: each entry's factor, an index into the reciprocal limits and
        then the checks' weights, end to end.
    sign : numpy.ndarray
        Each entry's sign: +1 or -1 for a limit's, -1 for a check's (its
        least value is minus the bound of its negation).
    slot : numpy.ndarray
        ``length * windows``: the entry at each place of the matrix, column
        by column, or ``n`` (the padding) where a window has no more.
    place : numpy.ndarray
        ``n``: each entry's place in that matrix.
    correction : numpy.ndarray
        Each window's reciprocal correction, an index into the limit
        windows' (one past them for a check's window, which has none).
    check : numpy.ndarray
        ``-1`` for a check's window (its row is ``-KS(-v)``), 0 for a limit's.
    length : int
        The longest window's entries.
    """

    sample: np.ndarray
    source: np.ndarray
    sign: np.ndarray
    slot: np.ndarray
    place: np.ndarray
    correction: np.ndarray
    check: np.ndarray
    length: int

    @property
    def windows(self) -> int:
        """The windows."""
        return self.check.size

    def values(self, Zv, rlim, weights):
        """Each entry's value ``u`` from ``vec(Z)``, the reciprocal limits and the checks' weights.

        Parameters
        ----------
        Zv : casadi.MX
            ``vec(Z)``, the rollout's path signals.
        rlim : casadi.MX
            Each limit row's reciprocal divisor.
        weights : casadi.MX
            The checks' per-sample weights, end to end.
        """
        return self.coefficients(rlim, weights) * Zv[self.sample.tolist()]

    def coefficients(self, rlim, weights):
        """Each entry's factor on its sample: its sign times its limit's or its check's weight.

        Parameters
        ----------
        rlim, weights : casadi.MX
            As :meth:`values` takes them.
        """
        return ca.DM(self.sign) * ca.vertcat(rlim, weights)[self.source.tolist()]

    def bounds(self, u, rho):
        """Each window's bound :func:`ks` of its entries ``u``, and the softmax weights of them.

        Parameters
        ----------
        u : casadi.MX
            The entries' values (:meth:`values`).
        rho : casadi.MX
            Each window's sharpness, a row.

        Returns
        -------
        KS : casadi.MX
            ``windows x 1``.
        soft : casadi.MX
            ``n x 1``: each entry's weight in its window's bound, its derivative.
        """
        L = self.length
        U = ca.reshape(ca.vertcat(u, ca.DM(_PAD))[self.slot.tolist()], L, self.windows)
        m = _column_max(U)
        E = ca.exp(ca.repmat(rho, L, 1) * (U - ca.repmat(m, L, 1)))
        S = ca.sum1(E)
        soft = ca.vec(E / ca.repmat(S, L, 1))[self.place.tolist()]
        return (m + ca.log(S) / rho).T, soft

    def sums(self, P):
        """Each window's sum of the rows of ``P`` (``n x k``) that are its entries: ``windows x k``.

        Parameters
        ----------
        P : casadi.MX
            A row an entry.
        """
        k, L = P.shape[1], self.length
        padded = ca.vertcat(P, ca.DM.zeros(1, k))[self.slot.tolist(), :]
        return ca.reshape(ca.sum1(ca.reshape(padded, L, self.windows * k)), self.windows, k)

    def factors(self, rs):
        """Each window's row factor: its reciprocal correction, or -1 for a check's.

        Parameters
        ----------
        rs : casadi.MX
            The limit windows' reciprocal corrections.
        """
        rs = as_dm(rs)
        if rs.numel() == 0:  # no limit: every window a check's
            return ca.DM(self.check)
        return ca.vertcat(rs, 0.0)[self.correction.tolist()] + ca.DM(self.check)


def as_dm(v):
    """``v`` as CasADi takes it: numbers (the NLP CasADi builds) as a DM, symbols as they are.

    Parameters
    ----------
    v : numpy.ndarray or casadi.MX
        A window quantity: numbers, or parameters of the compiled NLP.
    """
    return ca.DM(np.asarray(v, dtype=float)) if isinstance(v, np.ndarray) else v


def _column_max(U):
    """Each column's largest entry, by halving the rows (a few vector operations, not one a row)."""
    rows = U.shape[0]
    while rows > 1:
        half = (rows + 1) // 2
        low = U[half:rows, :]
        if low.shape[0] < half:  # an odd count: the last row meets the padding
            low = ca.vertcat(low, ca.DM(np.full((1, U.shape[1]), _PAD)))
        U = ca.fmax(U[:half, :], low)
        rows = half
    return U


def window_matrices(windows: list, n_rows: int, per_row: int):
    """:class:`WindowMatrices` of the windows ``windows`` (:func:`window_layout`).

    Parameters
    ----------
    windows : list of Window
        The windows, in the NLP's row order.
    n_rows : int
        The limit rows (one reciprocal limit each), the first of ``Z``'s rows;
        the reciprocal limits are ``max(n_rows, 1)`` (one zero where there
        are none), and the checks' weights come after them.
    per_row : int
        A check row's weights (one a sample of every camera).

    Returns
    -------
    WindowMatrices
    """
    ent_sample, ent_window, ent_sign, ent_row, ent_weight, ent_pos = [], [], [], [], [], []
    lengths = []
    for w_i, w in enumerate(windows):
        idx = np.asarray(w.index, dtype=int)
        if w.limit is not None:
            signs = [1.0, -1.0] if w.signed else [1.0]
            for s in signs:
                ent_sample += idx.tolist()
                ent_sign += [s] * idx.size
                ent_row += [w.row] * idx.size
                ent_weight += [-1] * idx.size
        else:
            ent_sample += idx.tolist()
            ent_sign += [-1.0] * idx.size
            ent_row += [-1] * idx.size
            ent_weight += ((w.row - n_rows) * per_row + np.asarray(w.where)).tolist()
        count = len(ent_sample) - len(ent_window)
        ent_pos += list(range(count))
        ent_window += [w_i] * count
        lengths.append(count)
    n, n_win, L = len(ent_sample), len(windows), max(lengths, default=1)
    slot = np.full(L * n_win, n)
    place = np.asarray(ent_window) * L + np.asarray(ent_pos, dtype=int)
    slot[place] = np.arange(n)
    # An entry's factor: its limit row's reciprocal, or (after them) its check's weight.
    n_rlim = max(n_rows, 1)
    source = np.where(np.asarray(ent_row) >= 0, ent_row, n_rlim + np.asarray(ent_weight, int))
    n_limits = sum(w.limit is not None for w in windows)
    correction = np.array([n_limits if w.limit is None else w.limit for w in windows])
    check = np.array([0.0 if w.limit is not None else -1.0 for w in windows])
    return WindowMatrices(np.asarray(ent_sample, dtype=int), source.astype(int),
                          np.asarray(ent_sign), slot, place, correction, check, int(L))  # fmt: skip
