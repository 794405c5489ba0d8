"""The tuning's NLP: objective, limits and checks of the rollout, in the log-gains.

Peaks are path constraints at every sample of the rollout, never the ``max()``
of a trajectory; the blocks' own checks (a singular Jacobian) are path
constraints too, so the optimiser stays where the model holds.  They are
given to IPOPT at every sample (``exact``) or as one smooth bound per window
of samples (``windows``, :mod:`visctrl.tuning.windows`), corrected between
solves until every sample holds.  The NLP is
given to IPOPT as CasADi builds it (:meth:`TuneNLP.nlp`), or compiled with the
rollout into one object (:meth:`TuneNLP.functions`, :func:`compile_rollout`),
whose constraint Jacobian comes from one pass of the rollout's sensitivities.
"""

from __future__ import annotations

import math
import warnings

import casadi as ca
import numpy as np

from ..backends import jit
from ..errors import SimulationError
from .problem import TuneProblem
from .rollout import Rollout, camera_rows
from .windows import MARGIN, as_dm, corrections, ks_values, window_layout, window_matrices

__all__ = ["TuneNLP", "compile_rollout", "SQUARED"]

#: Limits on a norm, constrained through its square (smooth at zero).
SQUARED = ("u", "err_final")

#: How a constraint row past the epigraph reads as a limit excess
#: (``TuneNLP.g_layout``): a signed limit, a squared one, a block's check.
ROW_SIGNED, ROW_SQUARED, ROW_CHECK = 0, 1, 2

#: A limited signal beyond this many times its limit (or its peak at the
#: start, if further over) ends an IPOPT trial step.  At 100 a trial step of a
#: worst-case tuning reached 65 times the start's torque peak and was taken;
#: IPOPT's restoration phase then ran 150 s in a near-singular KKT system and
#: failed, where 10 turns that step back and the tuning converges.
_RUNAWAY = 10.0


class TuneNLP:
    """The NLP of a :class:`TuneProblem` on its :class:`Rollout`, and how its numbers read.

    Parameters
    ----------
    rollout : Rollout
        The rollout the NLP constrains.
    problem : TuneProblem
        The problem (objective's sum or worst case, the gains' start and bounds).
    limits : dict
        Each limit, one bound per joint (:meth:`TuneProblem.limit_vectors`).
    constraints : {'exact', 'windows'}
        The limits and checks at every sample (``exact``), or one bound per
        window of samples (``windows``, :mod:`visctrl.tuning.windows`).
    windows : int
        Windows of each row at each camera (``windows`` only).
    rho : float
        The windows' Kreisselmeier–Steinhauser sharpness (on values over their limit).

    Attributes
    ----------
    J_start, Z_start : ndarray
        The rollout's objectives and path signals at the start (set by :meth:`setup`).
    g_layout : tuple
        The epigraph's rows and how each row past them reads (``ROW_SIGNED``,
        ``ROW_SQUARED``, ``ROW_CHECK``; set by :meth:`setup`), to read IPOPT's
        constraint values as limit excesses.
    """

    def __init__(
        self,
        rollout: Rollout,
        problem: TuneProblem,
        limits: dict,
        constraints: str = "exact",
        windows: int = 24,
        rho: float = 100.0,
    ):
        if constraints not in ("windows", "exact"):
            raise ValueError(f"constraints: expected 'windows' or 'exact', got {constraints!r}")
        self.rollout, self.problem, self.limits = rollout, problem, limits
        self.constraints, self.rho = constraints, float(rho)
        self.g0 = problem.start()
        self.lower, self.upper = problem.gain_bounds()
        self.J_start = self.Z_start = None
        self.g_layout = None
        # The samples the settled error is constrained at: the last ``settle`` seconds.
        t = rollout.time
        self.tail = np.flatnonzero(t >= t[-1] - problem.settle - 1e-9 * max(t[-1], 1.0))
        self.windows = None
        self._window_matrices = self._window_fns = None
        #: Each window's additive correction (``windows`` only): a check's window
        #: reads its least value >= 0 at the last pass's point (:meth:`corrections`).
        self.add = None
        self._check_weights = None
        #: Each window's sharpness, a factor on ``rho`` (``windows`` only): a round's
        #: first solve that fails is tried again with windows twice as sharp.
        self.sharp = None
        if constraints == "windows":
            size = rollout.nz * rollout.cameras * t.size
            rows = [self._z_rows(i, size) for i in range(rollout.nz)]
            signed = [kind not in SQUARED for kind, _, _ in self._rows]
            self.windows = window_layout(rows, rollout.cameras, windows, len(signed), signed)
        #: Each limit window's correction (``windows`` only; set by :meth:`corrections`).
        self.n_corrections = sum(w.limit is not None for w in self.windows or ())

    @property
    def _rows(self):
        return self.rollout.rows

    # -- reading the rollout's signals
    def peaks(self, Z: np.ndarray) -> dict[str, np.ndarray]:
        """Peak of each limited signal: ``{kind: array (joints, cameras)}``.

        Parameters
        ----------
        Z : ndarray
            The rollout's path signals (:meth:`Rollout.values`).
        """
        ro = self.rollout
        Z = Z.reshape(ro.nz, ro.cameras, -1)
        out: dict[str, list] = {}
        for i, (kind, _, _) in enumerate(self._rows):
            v = np.abs(Z[i][:, self.tail] if kind == "err_final" else Z[i]).max(axis=1)
            out.setdefault(kind, []).append(np.sqrt(v) if kind in SQUARED else v)
        return {k: np.array(v) for k, v in out.items()}

    def violation(self, Z: np.ndarray, scale: dict | None = None) -> float:
        """Largest relative excess over a limit, or over a check's bound, at any sample.

        In each limited quantity's own units (the command's norm and the final
        error, not their squares): 1 is twice the limit.

        Parameters
        ----------
        Z : ndarray
            The rollout's path signals (:meth:`Rollout.values`).
        scale : dict, optional
            A factor on each limit (a recheck round's tightened limits).
        """
        cons = self._constraint_values(Z, scale)
        return float(max(0.0, np.max(cons - 1.0), -np.min(self._check_values(Z)), 0.0))

    def _constraint_values(self, Z, scale=None):
        ro = self.rollout
        Z = Z.reshape(ro.nz, ro.cameras, -1)
        vals = []
        for i, (kind, j, _) in enumerate(self._rows):
            lim = self.limits[kind][j] * (1.0 if scale is None else scale[kind])
            z = np.abs(Z[i][:, self.tail] if kind == "err_final" else Z[i])
            vals.append(((np.sqrt(z) if kind in SQUARED else z) / lim).ravel())
        return np.concatenate(vals) if vals else np.zeros(1)

    def _check_values(self, Z):
        ro = self.rollout
        Z = Z.reshape(ro.nz, ro.cameras, -1)
        k, m = len(self._rows), ro.n_checks
        if not m:
            return np.zeros(1)
        C, S = Z[k : k + m], Z[k + m : k + 2 * m]
        sign = np.sign(S[:, :, :1])
        return np.concatenate([C.ravel(), (S * sign).ravel()])

    # -- the NLP
    def nlp(
        self, scale: dict | None = None, corrections: np.ndarray | None = None
    ) -> tuple[dict, dict, float]:
        """The NLP in the log-gains (and an epigraph variable), its bounds and objective scale.

        Objective: the camera objectives' sum (or worst case) divided by its
        value at the start.  Constraints: each limited signal at every sample
        over its limit (``u``: its squared norm over the squared limit) in
        ``[-1, 1]``, each block check at every sample over its size at the start
        ``>= 0``, and ``det J`` keeping its sign at every sample.

        With a compiler IPOPT solves its compiled form (:meth:`functions`),
        which gives the same numbers faster.

        Parameters
        ----------
        scale : dict, optional
            A factor on each limit (a recheck round's tightened limits).
        corrections : ndarray, optional
            Each limit window's correction (``windows``; default ones).
        """
        consts, bounds, fscale = self.setup(scale)
        if corrections is not None:
            consts["rs"] = 1.0 / np.asarray(corrections, dtype=float)
        ng = len(self.rollout.index)
        y = ca.MX.sym("y", ng + 1)
        Jc, Zc = self.rollout.evaluate(ca.exp(y[:ng]))
        return {"x": y, "f": y[ng], "g": self._constraints(Jc, Zc, y, consts)}, bounds, fscale

    def setup(self, scale: dict | None) -> tuple[dict, dict, float]:
        """The NLP's numbers (limits, scales, the runaway guard), its bounds and objective scale.

        The numbers are those :meth:`_constraints` and
        :meth:`_constraint_jacobian` read, each a float or a vector:
        ``fscale``, ``guard`` (the runaway threshold), ``peak`` (each limited
        row's limit, squared for a squared row, unscaled), ``lim`` (each limit
        row's divisor this round), ``check_w``, ``sign_w`` (each check's rows'
        weights), and the reciprocals ``rfscale`` and ``rlim``.

        Parameters
        ----------
        scale : dict or None
            A factor on each limit (a recheck round's tightened limits).

        Raises
        ------
        SimulationError
            If the loop does not run at the starting gains on the tuning grid.
        """
        ro, prob = self.rollout, self.problem
        nc = ro.cameras
        J0, Z0 = ro.values(self.g0)
        self.J_start, self.Z_start = J0, Z0
        if not np.all(np.isfinite(J0)) or not np.all(np.isfinite(Z0)):
            raise SimulationError(
                "tune: the loop does not run at the starting gains on the tuning grid "
                "(non-finite values); start from gains that run"
            )
        consts: dict = {"peak": self._row_scale(), "guard": math.inf}
        peak_rows = [i for i, (kind, _, _) in enumerate(self._rows) if kind != "err_final"]
        if peak_rows:
            Z0r = np.abs(Z0.reshape(ro.nz, -1))
            start_size = max(self._over(Z0r[i].max(), i, consts["peak"]) for i in peak_rows)
            consts["guard"] = _RUNAWAY * max(1.0, start_size)
        fscale = prob.objective_value(J0)
        fscale = fscale if fscale > 0 else 1.0
        consts["fscale"] = fscale
        consts["rfscale"] = 1.0 / fscale
        n_epi = nc if prob.worst_case else 1
        lbg, ubg = [-np.inf * np.ones(n_epi)], [np.zeros(n_epi)]
        kinds = []  # per row: a limit (signed, or by its square: command, settled error) or a check
        consts["lim"], consts["rlim"] = [], []
        samples = Z0.size // (ro.nz * nc)
        for (kind, _, _), lim in zip(self._rows, self._divisors(scale), strict=True):
            n_rows = nc * (self.tail.size if kind == "err_final" else samples)
            consts["lim"].append(lim)
            consts["rlim"].append(1.0 / lim)
            lbg.append(-np.inf * np.ones(n_rows) if kind in SQUARED else -np.ones(n_rows))
            ubg.append(np.ones(n_rows))
            kinds.append(np.full(n_rows, ROW_SQUARED if kind in SQUARED else ROW_SIGNED))
        k, m = len(self._rows), ro.n_checks
        consts["check_w"], consts["sign_w"] = [], []
        Z0r = Z0.reshape(ro.nz, nc, -1)
        for i in range(m):
            c_scale = np.maximum(np.abs(Z0r[k + i, :, 0]), 1e-12)
            s_first = Z0r[k + m + i, :, 0]
            s_sign = np.where(s_first < 0, -1.0, 1.0) / np.maximum(np.abs(s_first), 1e-12)
            consts["check_w"].append(np.repeat(1.0 / c_scale, samples))
            consts["sign_w"].append(np.repeat(s_sign, samples))
            lbg += [np.zeros(nc * samples), np.zeros(nc * samples)]
            ubg += [np.inf * np.ones(nc * samples), np.inf * np.ones(nc * samples)]
            kinds.append(np.full(2 * nc * samples, ROW_CHECK))
        if self.windows is not None:
            # One row a window: a limit's bound over its correction <= 1, a check's least >= 0.
            lbg, ubg, kinds = lbg[:1], ubg[:1], []
            for w in self.windows:
                lim = w.limit is not None
                lbg.append([-np.inf if lim else 0.0])
                ubg.append([1.0 if lim else np.inf])
                squared = lim and self._rows[w.row][0] in SQUARED
                kinds.append([ROW_SQUARED if squared else ROW_SIGNED if lim else ROW_CHECK])
            consts["rs"] = np.ones(self.n_corrections)
            if self.sharp is None:  # rho itself, until a failed first solve sharpens it
                self.sharp = np.ones(len(self.windows))
            if self.add is None:  # the checks' windows as conservative as their bound
                self.add = np.zeros(len(self.windows))
            consts["sharp"], consts["add"] = self.sharp, self.add
            # The checks' weights as numbers, for their windows' corrections.
            self._check_weights = np.concatenate([*consts["check_w"], *consts["sign_w"]] or [[]])
        # How the progress lines read each row's excess, in its quantity's units:
        # the windows interleave the limits' rows with the checks', camera by camera.
        self.g_layout = (n_epi, np.concatenate(kinds).astype(int) if kinds else np.zeros(0, int))
        lbx = np.append(np.log(self.lower), 0.0)  # objectives are >= 0
        ubx = np.append(np.log(self.upper), np.inf)
        x0 = np.append(np.log(self.g0), prob.objective_value(J0) / fscale)
        bounds = {
            "lbx": lbx,
            "ubx": ubx,
            "lbg": np.concatenate(lbg),
            "ubg": np.concatenate(ubg),
            "x0": x0,
        }
        return consts, bounds, fscale

    def parameters(self, consts: dict) -> np.ndarray:
        """The compiled NLP's ``p``: the rollout's data, then :meth:`setup`'s numbers.

        Parameters
        ----------
        consts : dict
            :meth:`setup`'s numbers.
        """
        parts = [np.asarray(ca.vec(d)).ravel() for d in self.rollout.data]
        parts += [[consts["fscale"]], [consts["rfscale"]], [consts["guard"]], consts["peak"]]
        parts += [consts["lim"], consts["rlim"]]
        parts += [*consts["check_w"], *consts["sign_w"]]
        if self.windows is not None:
            parts += [consts["rs"], consts["sharp"], consts["add"]]
        return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])

    def _over(self, peak, i: int, row_scale):
        # A row's peak over its limit: the command's norm, not its square.
        ratio = peak / row_scale[i]
        return ratio**0.5 if self._rows[i][0] in SQUARED else ratio

    def _constraints(self, Jc, Zc, y, c: dict):
        """The NLP's constraints from the rollout's outputs ``Jc``, ``Zc`` and the variables ``y``.

        ``c`` holds :meth:`setup`'s numbers, as numbers (the NLP of
        :meth:`nlp`) or as symbols (the compiled NLP, whose parameters they are).
        """
        ro = self.rollout
        ng = len(ro.index)
        Zv, Zc = Zc, ca.reshape(Zc, ro.nz, -1)
        # A rollout far outside the region of interest (a fixed step beyond
        # RK4's stability bound for gains far above the start, say) is an
        # evaluation error for IPOPT, which then steps back, rather than huge
        # numbers that wreck its linear algebra.
        peak_rows = [i for i, (kind, _, _) in enumerate(self._rows) if kind != "err_final"]
        if peak_rows:
            sizes = [self._over(ca.mmax(ca.fabs(Zc[i, :])), i, c["peak"]) for i in peak_rows]
            Jc = Jc + ca.if_else(ca.mmax(ca.vertcat(*sizes)) > c["guard"], np.nan, 0.0)
        epigraph = ca.vec(Jc) if self.problem.worst_case else ca.sum2(Jc)
        g = [epigraph / c["fscale"] - y[ng]]
        if self.windows is not None:
            return ca.vertcat(*g, self._window_rows(Zv, c))
        for i in range(len(self._rows)):
            g.append(Zv[self._z_rows(i, Zv.numel())] / c["lim"][i])
        k, m = len(self._rows), ro.n_checks
        for i in range(m):
            g.append(Zv[self._z_rows(k + i, Zv.numel())] * c["check_w"][i])
            g.append(Zv[self._z_rows(k + m + i, Zv.numel())] * c["sign_w"][i])
        return ca.vertcat(*g)

    def _window_rows(self, Zv, c: dict):
        """Each window's row of the NLP from ``vec(Z)``: a limit's bound, a check's least value.

        A limit's values are its row's over its limit (both signs of a
        signed row), its bound :func:`~visctrl.tuning.windows.ks` times the
        window's reciprocal correction ``rs``; a check's, its row's times
        its per-sample weights, bounded from below by ``-KS(-v)``.  One
        camera's windows at once (:class:`~visctrl.tuning.windows.WindowMatrices`),
        mapped over the cameras.
        """
        rows, _ = self._window_functions()
        return ca.vec(rows(self._by_camera(Zv), *self._window_numbers(c)))

    def _by_camera(self, Z):
        # vec(Z) a column a camera: each camera's path signals are a block of it.
        ro = self.rollout
        return ca.reshape(ca.vec(Z), ro.nz * ro.time.size, ro.cameras)

    def _window_numbers(self, c: dict) -> list:
        """``rlim``, the checks' weights, ``rs``, ``sharp`` and ``add``, a column a camera.

        As :meth:`_window_functions` maps them: numbers in the NLP CasADi
        builds, parameters in the compiled one.
        """
        ro = self.rollout
        nc, samples = ro.cameras, ro.time.size
        rlim = ca.vertcat(*c["rlim"]) if self._rows else ca.DM.zeros(1)
        weights = [ca.reshape(as_dm(w), samples, nc) for w in (*c["check_w"], *c["sign_w"])]
        per = self._per_camera
        return [
            ca.repmat(rlim, 1, nc),
            ca.vertcat(*weights) if weights else ca.DM.zeros(1, nc),
            ca.reshape(as_dm(c["rs"]), self.n_corrections // nc, nc),
            ca.reshape(as_dm(c["sharp"]), per, nc),
            ca.reshape(as_dm(c["add"]), per, nc),
        ]

    def _matrices(self):
        # One camera's windows: every camera's are the same a camera's block of vec(Z) on.
        if self._window_matrices is None:
            ro = self.rollout
            samples = ro.time.size
            self._window_matrices = window_matrices(
                self.windows[: self._per_camera], len(self._rows), samples
            )
        return self._window_matrices

    @property
    def _per_camera(self) -> int:
        return len(self.windows) // self.rollout.cameras

    def _window_functions(self) -> tuple[ca.Function, ca.Function]:
        """One camera's window rows and their Jacobian, each mapped over the cameras.

        ``rows(z, rlim, w, rs, sharp, add)`` and ``jac(z, dz, e, rlim, w, rs,
        sharp)``, every input a column a camera (:meth:`_window_numbers`;
        ``dz`` the camera's Jacobian block in the gains, ``e`` the gains): a
        window's bound's derivative is the softmax of its values times their
        derivatives (the maximum's shift cancels), each entry's weight times
        its factor times its row of ``dz``, gathered by window.  Their
        constants are one camera's, so that the compiled NLP's size does not
        grow with the cameras.
        """
        if self._window_fns is not None:
            return self._window_fns
        M, ro = self._matrices(), self.rollout
        ng, per, size = len(ro.index), self._per_camera, ro.nz * ro.time.size
        z = ca.MX.sym("z", size)
        rlim = ca.MX.sym("rlim", max(len(self._rows), 1))
        w = ca.MX.sym("w", max(2 * ro.n_checks * ro.time.size, 1))
        rs = ca.MX.sym("rs", self.n_corrections // ro.cameras)
        sharp, add = ca.MX.sym("sharp", per), ca.MX.sym("add", per)
        rho = self.rho * sharp.T
        bound, _ = M.bounds(M.values(z, rlim, w), rho)
        rows = ca.Function("tune_window_rows", [z, rlim, w, rs, sharp, add],
                           [M.factors(rs) * bound + add])  # fmt: skip
        dz, e = ca.MX.sym("dz", size, ng), ca.MX.sym("e", ng)
        coef = M.coefficients(rlim, w)
        _, soft = M.bounds(coef * z[M.sample.tolist()], rho)
        rows_dz = ca.mtimes(dz, ca.diag(e))[M.sample.tolist(), :]
        entries = rows_dz * ca.repmat(soft * coef, 1, ng)
        gains = M.sums(entries) * ca.repmat(M.factors(rs), 1, ng)
        jac = ca.Function("tune_window_jac", [z, dz, e, rlim, w, rs, sharp], [gains])
        self._window_fns = (rows.map(ro.cameras, "serial"), jac.map(ro.cameras, "serial"))
        return self._window_fns

    def window_values(self, Z: np.ndarray, scale: dict | None = None) -> list[np.ndarray]:
        """Each limit window's values at ``Z``, as its bound reads them (``windows`` only).

        Parameters
        ----------
        Z : ndarray
            The rollout's path signals (:meth:`Rollout.values`).
        scale : dict, optional
            A factor on each limit (a recheck round's tightened limits).
        """
        zv = np.asarray(Z).ravel(order="F")
        lim = self._divisors(scale)
        out = []
        for w in self.windows:
            if w.limit is not None:
                v = zv[w.index] / lim[w.row]
                out.append(np.concatenate([v, -v]) if w.signed else v)
        return out

    def corrections(self, Z: np.ndarray, scale: dict | None = None) -> np.ndarray:
        """Each limit window's correction at ``Z``: ``1 + KS - max`` of its values.

        Read with each window's sharpness (:attr:`sharp`, a factor on ``rho``).

        Parameters
        ----------
        Z : ndarray
            The rollout's path signals (:meth:`Rollout.values`).
        scale : dict, optional
            A factor on each limit (a recheck round's tightened limits).
        """
        if self.sharp is None:
            self.sharp = np.ones(len(self.windows))
        limited = np.array([w.limit is not None for w in self.windows])
        self.add = np.zeros(len(self.windows))
        if not limited.all() and self._check_weights is not None:
            # A check's window: its row -KS(-v) + gap reads min(v) >= 0 here.
            zv = np.asarray(Z).ravel(order="F")
            k, per_row = len(self._rows), self.rollout.cameras * self.rollout.time.size
            V = [-self._check_weights[(w.row - k) * per_row + w.where] * zv[w.index]
                 for w in self.windows if w.limit is None]  # fmt: skip
            bound, mx = ks_values(V, self.rho * self.sharp[~limited])
            self.add[~limited] = np.maximum(bound - mx - MARGIN, 0.0)
        return corrections(self.window_values(Z, scale), self.rho * self.sharp[limited])

    def _z_rows(self, i: int, size: int) -> list[int]:
        """Where row ``i`` of ``Z`` is constrained, as indices into ``vec(Z)`` of ``size``.

        Every sample of every camera, camera by camera; the settled error
        only at each camera's samples of the last ``settle`` seconds.
        """
        rows = list(range(i, size, self.rollout.nz))
        if i < len(self._rows) and self._rows[i][0] == "err_final":
            samples = len(rows) // self.rollout.cameras
            rows = [rows[k * samples + j] for k in range(self.rollout.cameras) for j in self.tail]
        return rows

    def _constraint_jacobian(self, dJ, dZ, c: dict):
        """The Jacobian of :meth:`_constraints` in the log-gains and the epigraph variable.

        ``dJ`` and ``dZ`` are the rollout's Jacobian in the gains already times
        ``exp(log-gains)`` (rows in the order of ``vec(J)`` and ``vec(Z)``).
        Every entry is the product CasADi's forward derivative of
        :meth:`nlp` forms, in its order: a division by a constant there is a
        product with its reciprocal (``rlim``, ``rfscale``), so that the
        compiled NLP gives IPOPT the same numbers and the same path.
        """
        epi = dJ if self.problem.worst_case else ca.sum1(dJ)
        blocks = [epi * c["rfscale"]]
        for i in range(len(self._rows)):
            blocks.append(dZ[self._z_rows(i, dZ.shape[0]), :] * c["rlim"][i])
        k, m = len(self._rows), self.rollout.n_checks
        for i in range(m):
            for row, w in ((k + i, c["check_w"][i]), (k + m + i, c["sign_w"][i])):
                blocks.append(ca.mtimes(ca.diag(w), dZ[self._z_rows(row, dZ.shape[0]), :]))
        gains = ca.vertcat(*blocks)
        n_epi = epi.shape[0]
        column = ca.Sparsity.triplet(gains.shape[0], 1, list(range(n_epi)), [0] * n_epi)
        epigraph = ca.DM(column, -1.0)
        return ca.horzcat(gains, epigraph)

    def _window_jacobian(self, Z, dJ, dZ, e, c: dict):
        """The Jacobian of the windowed constraints in the log-gains and the epigraph variable.

        ``dJ`` is the objectives' Jacobian in the gains already times ``e``,
        the gains; ``dZ`` the path signals', a block a camera
        (:meth:`Rollout.sensitivity_blocks`).  Each camera's windows' rows
        from :meth:`_window_functions`, a few matrix products in compiled
        code beside the rollout.
        """
        nc = self.rollout.cameras
        _, jac = self._window_functions()
        rlim, w, rs, sharp, _ = self._window_numbers(c)
        G = jac(self._by_camera(Z), dZ, ca.repmat(e, 1, nc), rlim, w, rs, sharp)
        gains = camera_rows(G, nc)
        epi = dJ if self.problem.worst_case else ca.sum1(dJ)
        gains = ca.vertcat(epi * c["rfscale"], gains)
        n_epi = epi.shape[0]
        column = ca.Sparsity.triplet(gains.shape[0], 1, list(range(n_epi)), [0] * n_epi)
        return ca.horzcat(gains, ca.DM(column, -1.0))

    def _row_scale(self) -> np.ndarray:
        # Each limited row's limit (squared for the command's squared norm).
        return np.array(self._divisors())

    def _divisors(self, scale: dict | None = None) -> list[float]:
        # Each limit row's divisor this round: its limit times the round's factor,
        # squared for a row constrained by its square.
        out = []
        for kind, j, _ in self._rows:
            lim = self.limits[kind][j] * (1.0 if scale is None else scale[kind])
            out.append(lim**2 if kind in SQUARED else lim)
        return out

    # -- the compiled NLP
    def functions(self) -> list[ca.Function]:
        """The NLP as IPOPT's CasADi interface asks for it, for the compiled object.

        ``nlp``, ``nlp_f``, ``nlp_g``, ``nlp_grad_f``, ``nlp_jac_g`` and
        ``nlp_grad`` of ``(x, p)``: ``x`` the NLP's variables, ``p`` the
        rollout's data and :meth:`setup`'s numbers (:meth:`parameters`), so
        that one compiled object serves every round and start.  They compute
        what CasADi derives from :meth:`nlp`, bit for bit, but ``nlp_jac_g``
        takes the constraints and their Jacobian from one pass of
        :meth:`Rollout.sensitivities` and scales them in compiled code, where
        CasADi's Jacobian of :meth:`nlp` runs the rollout again for its values
        and scales and copies the Jacobian's entries in its virtual machine
        (181,497 of them, a fifth of each call, on the paper's case).
        ``nlp_grad`` (which CasADi calls for the parameters' multipliers,
        switched off by the solves) takes the rollout's data as constants, as
        the rollout's Jacobian does.
        """
        ro = self.rollout
        fn, sens = ro.function, ro.sensitivities()
        ng, nc = len(ro.index), ro.cameras
        data = [fn.sparsity_in(i) for i in range(1, fn.n_in())]
        samples = ro.time.size
        sizes = [sp.numel() for sp in data]
        sizes += [1, 1, 1, len(self._rows), len(self._rows), len(self._rows)]
        sizes += [nc * samples] * (2 * ro.n_checks)
        sizes += [self.n_corrections, *[len(self.windows)] * 2] if self.windows is not None else []
        x = ca.MX.sym("x", ng + 1)
        p = ca.MX.sym("p", sum(sizes))
        cuts = np.cumsum([0, *sizes]).tolist()
        parts = [p[a:b] for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
        args = [
            ca.reshape(v, sp.size1(), sp.size2())
            for v, sp in zip(parts[: len(data)], data, strict=True)
        ]
        rest = parts[len(data) :]
        m = ro.n_checks
        consts = {
            "fscale": rest[0],
            "rfscale": rest[1],
            "guard": rest[2],
            "peak": rest[3],
            "lim": [rest[4][i] for i in range(len(self._rows))],
            "rlim": [rest[5][i] for i in range(len(self._rows))],
            "check_w": rest[6 : 6 + m],
            "sign_w": rest[6 + m : 6 + 2 * m],
            "rs": rest[6 + 2 * m] if self.windows is not None else None,
            "sharp": rest[7 + 2 * m] if self.windows is not None else None,
            "add": rest[8 + 2 * m] if self.windows is not None else None,
        }
        # The constraints from the rollout's outputs, as a function of them.
        Js = ca.MX.sym("J", fn.sparsity_out(0))
        Zs = ca.MX.sym("Z", fn.sparsity_out(1))
        gfun = ca.Function("tune_nlp_constraints", [Js, Zs, x, p],
                           [self._constraints(Js, Zs, x, consts)])  # fmt: skip
        e = ca.exp(x[:ng])
        f, grad_f = x[ng], ca.DM(np.eye(ng + 1)[ng])
        J, Z = fn(e, *args)
        g = gfun(J, Z, x, p)
        de = ca.diag(e)
        if self.windows is None:
            J, Z, dJ, dZ = sens(e, *args)
            jac = self._constraint_jacobian(ca.mtimes(dJ, de), ca.mtimes(dZ, de), consts)
        else:
            J, Z, dJ, dZ = ro.sensitivity_blocks()(e, *args)
            dJ = ca.mtimes(ca.reshape(dJ, ng, nc).T, de)
            jac = self._window_jacobian(Z, dJ, dZ, e, consts)
        gs = gfun(J, Z, x, p)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.numel())
        # The data's part of the gradient in p is zero, as in the rollout's Jacobian.
        adj_p = gfun.reverse(1)(J, Z, x, p, gs, lam_g)[3]
        grad_x = ca.mtimes(jac.T, lam_g) + lam_f * grad_f
        xp, names = [x, p], ["x", "p"]
        return [
            ca.Function("nlp", xp, [f, g], names, ["f", "g"]),
            ca.Function("nlp_f", xp, [f], names, ["f"]),
            ca.Function("nlp_g", xp, [g], names, ["g"]),
            ca.Function("nlp_grad_f", xp, [f, grad_f], names, ["f", "grad_f_x"]),
            ca.Function("nlp_jac_g", xp, [gs, jac], names, ["g", "jac_g_x"]),
            ca.Function(
                "nlp_grad",
                [*xp, lam_f, lam_g],
                [f, gs, grad_x, adj_p],
                [*names, "lam_f", "lam_g"],
                ["f", "g", "grad_gamma_x", "grad_gamma_p"],
            ),  # fmt: skip
        ]


def compile_rollout(
    rollout: Rollout, program: TuneNLP, use: bool | None
) -> tuple[ca.Function, ca.Function | None]:
    """The rollout compiled with its Jacobian, and the NLP's oracle from the same object.

    The oracle (``None`` in CasADi's virtual machine) is :meth:`TuneNLP.functions`'.

    Parameters
    ----------
    rollout : Rollout
        The rollout to compile.
    program : TuneNLP
        Its NLP, compiled into the same object.
    use : bool or None
        Compile with the system C compiler (``None``: when one is found).
    """
    fn = rollout.function
    if use is None:
        use = jit.compiler() is not None
        if not use:
            warnings.warn(
                "no C compiler found: the tuning rollout runs in CasADi's virtual machine",
                RuntimeWarning,
                stacklevel=3,
            )
    if not use:
        return fn, None
    nlp = program.functions()
    # -O1: -O2 and -O3 ran the Jacobian no faster and compile longer.
    loaded, done = jit.compiled_or_virtual(
        fn, stacklevel=3, extra=(rollout.gain_jacobian(), *nlp), flags=("-O1",), load=("nlp",)
    )
    return (loaded[0], loaded[1]) if done else (fn, None)
