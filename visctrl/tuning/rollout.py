"""The tuning's rollout: the compiled loop's step map over a tuning grid, and its sensitivities.

The rollout is the compiled loop's own step map
(:meth:`visctrl.backends.CompiledLoop.step_function`: the fused blocks and
RK4, or a sampled loop's frame map) accumulated over a time grid with
``mapaccum``, the gains symbols among the runtime parameters, the cameras
through ``map``.  It gives each camera's objective (ISE or ITAE of the image
error, plus an optional effort weight) and the path signals the limits read,
the blocks' checks among them; :meth:`Rollout.sensitivities` carries the
state's derivative in the gains through the same grid in one pass.

The tuning grid is coarser than the scenario's: geometric steps from each
switch time (:func:`tuning_grid`), capped by the loop's fastest mode.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from ..backends.compiled import REFINE, CompiledLoop
from ..errors import TuneError
from ..model.kinematics import joint_inertias
from ..run.batch import default_threads
from ..scenario.bounds import check_count
from ..scenario.sections import ArmSpec
from ..scenario.spec import Scenario

__all__ = ["Rollout", "tuning_grid", "rollout_grid", "trapezoid", "integrand", "ITAE_EPS"]

#: Softening of the error norm in ITAE (px): ``sqrt(e.e + eps^2)`` has a
#: derivative at ``e = 0`` and differs from ``|e|`` by at most ``eps``.
ITAE_EPS = 1e-6


# ----------------------------------------------------------------------------- grid
def tuning_grid(scenario: Scenario, max_step: float, growth: float) -> np.ndarray:
    """Times of the tuning rollout: geometric steps from each switch time, capped at ``max_step``.

    After a switch (the identifier's ``t0`` and ``t0 + delta``, and the start)
    the loop's derivatives scale with the inverse of the time since it, so the
    steps start at the compiled back end's refined step and grow by ``growth``;
    every switch time is a grid point.

    Parameters
    ----------
    scenario : Scenario
        The scenario whose run the grid covers.
    max_step : float
        The largest step (s).
    growth : float
        Ratio of successive steps after each switch time, in (1, 4].

    Examples
    --------
    >>> import visctrl
    >>> t = tuning_grid(visctrl.Scenario.paper(), 0.01, 1.15)
    >>> bool(np.isclose(t, 0.003).any()), float(t[-1])
    (True, 6.0)
    """
    sim, idn = scenario.simulation, scenario.identifier
    h0 = sim.dt / ((sim.substeps or 1) * REFINE)
    marks = sorted({0.0, idn.t0, idn.t0 + idn.delta, sim.duration})
    if not (isinstance(max_step, (int, float)) and max_step > 0):
        raise TuneError(f"max_step: expected a finite number > 0, got {max_step!r}")
    if not (isinstance(growth, (int, float)) and 1 < growth <= 4):
        raise TuneError(f"growth: expected a number in (1, 4], got {growth!r}")
    # Counted before the grid is built (a step far below the run's length would never end).
    count = sum(
        _grid_steps(b - a, h0, growth, max_step) for a, b in zip(marks[:-1], marks[1:], strict=True)
    )
    advice = f"{sim.duration:g} s in steps of at most {max_step:g} s; lengthen max_step"
    check_count(
        "max_step", count, "max_steps", "points in the tuning grid", advice, error=TuneError
    )
    times = [0.0]
    for a, b in zip(marks[:-1], marks[1:], strict=True):
        steps, h, total = [], h0, 0.0
        while total < (b - a) * (1 - 1e-12):
            steps.append(h)
            total += h
            h = min(h * growth, max_step)
        steps = np.asarray(steps) * ((b - a) / total)  # land on b
        times.extend(a + np.cumsum(steps))
        times[-1] = b
    return np.asarray(times)


def _grid_steps(length: float, h0: float, growth: float, max_step: float) -> float:
    """How many steps of :func:`tuning_grid` cover ``length`` (an upper bound by one, closed form).

    The steps start at ``h0`` and grow by ``growth`` up to ``max_step``.
    """
    log_g = math.log(growth)
    ramp = max(0.0, math.log(max_step / h0) / log_g)  # steps before the cap
    covered = h0 * math.expm1(ramp * log_g) / (growth - 1.0)
    if covered >= length:
        return math.log1p(length * (growth - 1.0) / h0) / log_g + 1.0
    return ramp + (length - covered) / max_step + 1.0


def rollout_grid(
    compiled: CompiledLoop, scenario: Scenario, X0: np.ndarray, P: np.ndarray, options
) -> tuple[np.ndarray, float]:
    """A continuous loop's tuning grid and its largest step, within the fastest mode's bound.

    The step is ``options.max_step``, or less where the loop's fastest mode at
    the start of any camera's run (``X0``, ``P``, a camera a column) needs it to
    stay within the compiled back end's margin of RK4's stability bound
    (:meth:`~visctrl.backends.CompiledLoop.stable_step`).

    Parameters
    ----------
    compiled : CompiledLoop
        The loop the rollout steps.
    scenario : Scenario
        The scenario whose run the grid covers.
    X0, P : ndarray
        Each camera's initial state and parameters, a camera a column.
    options : TuneOptions
        ``max_step`` and ``growth``.

    Returns
    -------
    time : ndarray
        The grid (:func:`tuning_grid`).
    max_step : float
        Its largest step.
    """
    cap, rate = compiled.stable_step(X0, P)
    max_step = min(options.max_step, cap)
    try:
        return tuning_grid(scenario, max_step, options.growth), max_step
    except TuneError as err:
        if cap >= options.max_step:
            raise
        raise TuneError(
            f"{err} (the loop's fastest mode, {rate:.3g} 1/s, caps the step at "
            f"{cap:.3g} s: lower the gains)"
        ) from None


def trapezoid(t: np.ndarray) -> np.ndarray:
    """The trapezoid rule's weights on the grid ``t``: ``f @ trapezoid(t)`` integrates ``f``.

    Parameters
    ----------
    t : numpy.ndarray
        The grid's times (s), increasing, at least two of them.

    Returns
    -------
    numpy.ndarray
        One weight (s) per time of ``t``: half of each neighbouring step.

    Examples
    --------
    >>> t = np.array([0.0, 1.0, 3.0])
    >>> trapezoid(t), float(t @ trapezoid(t))  # exact on a line: 3^2 / 2
    (array([0.5, 1.5, 1. ]), 4.5)
    """
    h = np.diff(t)
    w = np.zeros(t.size)
    w[:-1] += h / 2
    w[1:] += h / 2
    return w


def integrand(objective: str, t, e2, effort2, weight: float):
    """The objective's integrand from the squared error and effort norms (NumPy or CasADi).

    Parameters
    ----------
    objective : {'ise', 'itae'}
        The objective.
    t, e2, effort2
        Times, squared image-error norms and squared effort norms at them.
    weight : float
        The effort's weight.
    """
    core = e2 if objective == "ise" else t * (e2 + ITAE_EPS**2) ** 0.5
    return core + weight * effort2 if weight else core


# ----------------------------------------------------------------------------- the rollout
class Rollout:
    """Each camera's objective and path signals on the tuning grid, as functions of the gains.

    Parameters
    ----------
    compiled : CompiledLoop
        The loop whose step map is accumulated.
    time : ndarray
        The tuning grid.
    X0, P : ndarray
        Each camera's initial state and runtime parameters, a camera a column.
    W : ndarray
        Each camera's external inputs at the samples (``nw x cameras x samples``).
    index : sequence of int, or of sequences of (int, float)
        Where each tuned gain is among the runtime parameters: one index, or
        the ``(index, ratio)`` of each parameter a shared gain sets at
        ``ratio`` times its value.
    limits : sequence of str
        The limited quantities (``visctrl.tuning.LIMIT_KINDS``), in order.
    objective : {'ise', 'itae'}
        The objective.
    effort : float
        The effort's weight.
    joints : int
        The arm's joints.
    arm : ArmSpec, optional
        The arm, whose inertia a ``damping`` limit reads (required with one).

    Attributes
    ----------
    function : casadi.Function
        ``(g, X0, P, U, T, W) -> (J, Z)``: the rollout as CasADi builds it,
        ``g`` the gains and the rest :attr:`data`.
    data : list of casadi.DM
        The rollout's other inputs: states, parameters, inputs, grid and
        trapezoid weights.
    evaluate : casadi.Function
        ``gains (ng) -> (J (1 x cams), Z)``: each camera's objective and the
        path signals (rows :attr:`rows`, then each block check and its
        signed measure; columns the samples of each camera).
    rows : list of tuple
        ``(kind, joint, output rows)`` of each limited signal.
    n_checks : int
        The blocks' checks (each a row of ``Z``, and its signed measure another).
    nz : int
        Rows of ``Z`` a sample.
    evaluations : dict
        Rollouts run so far at one camera each, ``rollouts`` (by :meth:`values`).
    """

    def __init__(
        self,
        compiled: CompiledLoop,
        time: np.ndarray,
        X0: np.ndarray,
        P: np.ndarray,
        W: np.ndarray,
        index: Sequence[int],
        limits: Sequence[str],
        objective: str,
        effort: float,
        joints: int,
        arm: ArmSpec | None = None,
    ):
        self.compiled, self.time, self.X0, self.P, self.W = compiled, time, X0, P, W
        self.index = list(index)
        self.arm = arm
        if "damping" in limits:
            if arm is None:
                raise TypeError("arm: a damping limit reads the arm's inertia; pass the arm")
            self._pd = _joint_pd_index(compiled.param_labels, joints)
        self.objective, self.effort = objective, effort
        self.evaluations = {"rollouts": 0, "derivatives": 0}
        self._sens = None
        out = {n: i for i, n in enumerate(compiled.output_labels)}
        self.rows = _limit_rows(out, limits, joints)
        self._build(out)

    @property
    def cameras(self) -> int:
        """The cameras of the set."""
        return self.X0.shape[1]

    def _build(self, r: dict) -> None:
        comp = self.compiled
        f = comp.fusion
        # The step map: RK4 over the fused right-hand side for a continuous loop,
        # the fused frame map for a sampled one (same signature; h the frame period).
        step, probe = comp.step_function(), comp.probe_function()
        t = self.time
        N = t.size - 1
        ng, nc = len(self.index), self.cameras
        used = self._used_outputs(r)
        post = self._post(r, used, N, probe.size1_out(1))
        g = ca.MX.sym("g", ng)
        x0 = ca.MX.sym("x0", f.nx)
        p = ca.MX.sym("p", comp.p0.size)
        T = ca.MX.sym("T", 1, N + 1)
        # The parameters as the gains set them: p * keep + sel g.
        sel = np.zeros((comp.p0.size, ng))
        for j, where in enumerate(self.index):
            for i, ratio in [(where, 1.0)] if np.isscalar(where) else where:
                sel[i, j] = ratio
        keep = np.where(sel.any(axis=1), 0.0, 1.0)
        pg = p * ca.DM(keep) + ca.mtimes(ca.DM(sel), g)
        H = T[:, 1:] - T[:, :-1]
        acc = step.mapaccum("tune_steps", N)
        # The external inputs at the samples (a sampled camera's noise and lost
        # frames; zero otherwise): step j holds column j, its end sees j + 1.
        Wx = ca.MX.sym("Wx", f.nw, N + 1)
        _, Y, C, S = acc(x0, T[:, :-1], H, Wx[:, :-1], Wx[:, 1:], ca.repmat(pg, 1, N))
        y0, c0, s0 = probe(T[0, 0], H[0, 0], x0, Wx[:, 0], pg)
        Y, C, S = ca.horzcat(y0, Y), ca.horzcat(c0, C), ca.horzcat(s0, S)
        W = ca.MX.sym("W", N + 1)  # trapezoid weights, an input like the grid
        J, Zm = post(Y[used, :], C, S, T, W, pg)
        self.n_checks = C.shape[0]
        self.nz = Zm.shape[0]
        one = ca.Function("tune_rollout_one", [g, x0, p, Wx, T, W], [J, Zm])
        mapped = one.map(nc, "thread", _threads(nc))
        gs = ca.MX.sym("g", ng)
        Xs, Ps = ca.MX.sym("X0", f.nx, nc), ca.MX.sym("P", comp.p0.size, nc)
        Us = ca.MX.sym("U", f.nw, nc * (N + 1))
        Ts, Ws = ca.MX.sym("T", 1, N + 1), ca.MX.sym("W", N + 1)
        Jc, Zc = mapped(gs, Xs, Ps, Us, Ts, Ws)
        self.function = ca.Function(
            f"tune_{comp.name}_{nc}x{N}", [gs, Xs, Ps, Us, Ts, Ws], [Jc, Zc],
            ["g", "X0", "P", "U", "T", "W"], ["J", "Z"],
        )  # fmt: skip
        # What the Jacobian's one pass is built from (the step maps, not built again).
        self._parts = (step, probe, post, sel, keep, used)
        U = self.W.reshape(f.nw, nc * (N + 1))  # camera by camera, as map lays them out
        self.data = [ca.DM(self.X0), ca.DM(self.P), ca.DM(U), ca.DM(t).T, ca.DM(trapezoid(t))]
        self.use(self.function)

    def use(self, fn: ca.Function) -> None:
        """Evaluate through ``fn``, the rollout's :attr:`function` compiled (or itself).

        Parameters
        ----------
        fn : casadi.Function
            A function of :attr:`function`'s inputs and outputs.
        """
        gsym = ca.MX.sym("gains", len(self.index))
        Jo, Zo = fn(gsym, *self.data)
        self.evaluate = ca.Function("tune_evaluate", [gsym], [Jo, Zo], ["gains"], ["J", "Z"])

    def values(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each camera's objective (on the tuning grid) and the path signals at ``gains``.

        Parameters
        ----------
        gains : ndarray
            A value for each tuned gain.
        """
        self.evaluations["rollouts"] += self.cameras
        J, Z = self.evaluate(np.asarray(gains, dtype=float))
        return np.array(J).ravel(), np.array(Z)

    def _effort_outputs(self, r: dict) -> list[str]:
        # The effort's signals: the torque on a dynamic arm, the command on a kinematic one.
        if not self.effort:
            return []
        kind = "tau" if "tau[0]" in r else "u"
        return [k for k in r if k.startswith(kind + "[")]

    def _used_outputs(self, r: dict) -> list[int]:
        # The loop outputs the objective and the limits read, in output order.
        names = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", *self._effort_outputs(r)]
        rows = [i for _, _, raw in self.rows for i in raw]
        return sorted({r[n] for n in names} | set(rows))

    def _post(self, r: dict, used: list[int], N: int, nchk: int) -> ca.Function:
        """``(Y, C, S, T, W, P) -> (J, Z)``: one camera's objective and path signals.

        ``Y`` holds the ``used`` loop outputs at the samples, ``C`` and ``S``
        the blocks' checks and signed measures, ``T`` the grid, ``W`` its
        trapezoid weights and ``P`` the runtime parameters, gains set (a
        ``damping`` row reads the joint PD's).
        """
        at = {k: used.index(i) for k, i in r.items() if i in used}
        Y = ca.MX.sym("Y", len(used), N + 1)
        C, S = ca.MX.sym("C", nchk, N + 1), ca.MX.sym("S", nchk, N + 1)
        T, W = ca.MX.sym("T", 1, N + 1), ca.MX.sym("W", N + 1)
        P = ca.MX.sym("P", self.compiled.p0.size)
        e2 = (Y[at["xs[0]"], :] - Y[at["xsd[0]"], :]) ** 2
        e2 += (Y[at["xs[1]"], :] - Y[at["xsd[1]"], :]) ** 2
        effort = sum(Y[at[k], :] ** 2 for k in self._effort_outputs(r)) if self.effort else 0
        J = ca.mtimes(integrand(self.objective, T, e2, effort, self.effort), W)
        Z = []
        for kind, j, raw in self.rows:
            if kind == "err_final":
                Z.append(e2)
            elif kind == "u":
                Z.append(Y[used.index(raw[0]), :] ** 2 + Y[used.index(raw[1]), :] ** 2)
            elif kind == "damping":
                # kp M_jj(q) / kv^2 = 1 / (4 zeta^2): the joint loop's damping ratio
                # with the inertia its joint moves at each sample.
                q = Y[[used.index(i) for i in raw], :]
                a = self.arm
                inertia = joint_inertias(a.link_lengths, a.com_lengths, a.masses, a.inertias)
                kp, kv = P[self._pd[j][0]], P[self._pd[j][1]]
                Z.append(kp * inertia.map(N + 1)(q)[j, :] / kv**2)
            else:
                Z.append(Y[used.index(raw[0]), :])
        Z += [C, S] if nchk else []
        Zm = ca.vertcat(*Z) if Z else ca.MX(0, N + 1)
        return ca.Function(
            "tune_post", [Y, C, S, T, W, P], [J, Zm], ["Y", "C", "S", "T", "W", "P"], ["J", "Z"]
        )

    def sensitivities(self) -> ca.Function:
        """``(g, X0, P, U, T, W) -> (J, Z, dJ, dZ)``: the rollout and its derivative in the gains.

        One pass over the grid that carries the state's sensitivity to the
        gains (``nx`` by ``ng``) beside the state: each step's forward
        derivative in the state and the gains only, so that nothing that
        depends on time, the inputs or the other parameters alone is
        differentiated, and the step is evaluated once, not again under a
        forward derivative of the whole ``mapaccum``.  ``J`` and ``Z`` are the
        rollout's outputs (bit for bit those of the plain rollout); ``dJ``
        (``cams x ng``) and ``dZ`` (``Z.numel() x ng``) their Jacobians, rows
        in the order of ``vec(J)`` and ``vec(Z)``.  Built once, and shared by
        the rollout's ``jac_`` function and the NLP's, so that compiled code
        holds one copy.
        """
        if self._sens is not None:
            return self._sens
        comp, fn = self.compiled, self.function
        f = comp.fusion
        step, probe, post, sel, keep, used = self._parts
        nx, nw, npar, ng = f.nx, f.nw, comp.p0.size, len(self.index)
        N, nc, nchk = self.time.size - 1, self.cameras, self.n_checks
        ne = len(used) + 2 * nchk
        # One step and the outputs at its end, with their sensitivities.
        t, h, w, wn = ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("w", nw), ca.SX.sym("wn", nw)
        p, g = ca.SX.sym("p", npar), ca.SX.sym("g", ng)
        x, Sx = ca.SX.sym("x", nx), ca.SX.sym("Sx", nx, ng)
        pg = p * ca.DM(keep) + ca.mtimes(ca.DM(sel), g)
        xn, y, c, s = step(x, t, h, w, wn, pg)
        E = ca.vertcat(xn, y[used], c, s)
        dE = ca.jtimes(E, ca.vertcat(x, g), ca.vertcat(Sx, ca.DM.eye(ng)))
        sens_step = ca.Function(
            "tune_sens_step", [ca.vertcat(x, ca.vec(Sx)), t, h, w, wn, p, g],
            [ca.vertcat(xn, ca.vec(dE[:nx, :])), ca.vertcat(E[nx:], ca.vec(dE[nx:, :]))],
        )  # fmt: skip
        # The outputs at the start, where the state is the camera's (no gain in it).
        x = ca.SX.sym("x", nx)
        y, c, s = probe(t, h, x, w, pg)
        E = ca.vertcat(y[used], c, s)
        dE = ca.jtimes(E, g, ca.DM.eye(ng))
        sens_probe = ca.Function("tune_sens_probe", [t, h, x, w, p, g], [ca.vertcat(E, ca.vec(dE))])

        g, x0, p = ca.MX.sym("g", ng), ca.MX.sym("x0", nx), ca.MX.sym("p", npar)
        T, Wx, W = ca.MX.sym("T", 1, N + 1), ca.MX.sym("Wx", nw, N + 1), ca.MX.sym("W", N + 1)
        H = T[:, 1:] - T[:, :-1]
        acc = sens_step.mapaccum("tune_sens_steps", N)
        xa0 = ca.vertcat(x0, ca.DM.zeros(nx * ng))
        _, O = acc(xa0, T[:, :-1], H, Wx[:, :-1], Wx[:, 1:], ca.repmat(p, 1, N), ca.repmat(g, 1, N))
        O = ca.horzcat(sens_probe(T[0, 0], H[0, 0], x0, Wx[:, 0], p, g), O)
        nu = len(used)
        parts = [(0, nu), (nu, nu + nchk), (nu + nchk, ne)]  # Y, C, S
        nominal = [O[a:b, :] for a, b in parts]
        seeds = [
            ca.horzcat(*[O[ne * (1 + j) + a : ne * (1 + j) + b, :] for j in range(ng)])
            for a, b in parts
        ]
        # The parameters with the gains set, and their derivative in the gains.
        pg = p * ca.DM(keep) + ca.mtimes(ca.DM(sel), g)
        J, Z = post(*nominal, T, W, pg)
        dJ, dZ = post.forward(ng)(
            *nominal, T, W, pg, J, Z, *seeds, ca.MX(1, (N + 1) * ng), ca.MX(N + 1, ng), ca.DM(sel)
        )
        m = N + 1
        dZ = ca.horzcat(*[ca.vec(dZ[:, j * m : (j + 1) * m]) for j in range(ng)])
        one = ca.Function("tune_sens_one", [g, x0, p, Wx, T, W], [J, Z, dJ, dZ])
        ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        names = [fn.name_in(i) for i in range(fn.n_in())]
        outs = ["J", "Z", "dJ", "dZ"]
        self._blocks = ca.Function(
            f"sensb_{fn.name()}", ins, one.map(nc, "thread", _threads(nc))(*ins), names, outs
        )
        Jc, Zc, dJc, dZc = self._blocks(*ins)
        # Camera by camera, as the rollout's outputs lay them out.
        dJc = ca.reshape(dJc, ng, nc).T
        dZc = camera_rows(dZc, nc)
        self._sens = ca.Function(f"sens_{fn.name()}", ins, [Jc, Zc, dJc, dZc], names, outs)
        return self._sens

    def sensitivity_blocks(self) -> ca.Function:
        """:meth:`sensitivities` as its map over the cameras gives them: one block a camera.

        ``dJ`` is ``1 x (ng cams)`` and ``dZ`` ``(nz samples) x (ng cams)``,
        camera ``k``'s Jacobian in columns ``k ng`` to ``(k + 1) ng``: what a
        function of one camera's path signals, mapped over the cameras, reads
        (:meth:`TuneNLP.functions` with windows).  The same compiled code as
        :meth:`sensitivities`, which is built on it.
        """
        self.sensitivities()
        return self._blocks

    def gain_jacobian(self) -> ca.Function:
        """``jac_NAME`` of the rollout in CasADi's layout, exact in the gains.

        The other inputs (cameras, grid, weights) are data of the problem, never
        differentiated: their blocks are structurally zero.  The gains' block
        is :meth:`sensitivities`'.
        """
        fn = self.function
        ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        outs = [ca.MX.sym(f"out_{fn.name_out(j)}", fn.sparsity_out(j)) for j in range(fn.n_out())]
        gains = self.sensitivities()(*ins)[2:]
        blocks, names = [], []
        for j, d in enumerate(gains):
            for i, x in enumerate(ins):
                blocks.append(d if i == 0 else ca.MX(fn.sparsity_out(j).numel(), x.numel()))
                names.append(f"jac_{fn.name_out(j)}_{fn.name_in(i)}")
        in_names = [fn.name_in(i) for i in range(fn.n_in())] + [
            f"out_{fn.name_out(j)}" for j in range(fn.n_out())
        ]
        return ca.Function(f"jac_{fn.name()}", ins + outs, blocks, in_names, names)


def camera_rows(blocks, cameras: int):
    """A map's outputs side by side, a block of columns a camera, as rows camera by camera.

    Parameters
    ----------
    blocks : casadi.MX
        ``rows x (cols cameras)``, camera ``k``'s block in columns ``k cols`` on.
    cameras : int
        The cameras.
    """
    cols = blocks.shape[1] // cameras
    return ca.vertcat(*[blocks[:, k * cols : (k + 1) * cols] for k in range(cameras)])


def _joint_pd_index(labels: Sequence[str], n: int) -> list[tuple[int, int]]:
    """Where each joint's ``kp``, ``kv`` are among the runtime parameters (PD or sampled arm)."""
    for block in ("joint_pd", "arm"):
        names = [(f"{block}.kp_{j}", f"{block}.kv_{j}") for j in range(n)]
        if all(a in labels and b in labels for a, b in names):
            return [(labels.index(a), labels.index(b)) for a, b in names]
    raise TuneError("limits.damping: needs a joint PD (robot.model = 'dynamic')")


def _limit_rows(r: dict, limits: Sequence[str], n: int) -> list[tuple]:
    """``(kind, joint, output rows)`` of each limited signal: a row per joint, one for a norm."""
    rows = []
    for kind in limits:
        if kind == "u":
            rows.append(("u", 0, (r["u[0]"], r["u[1]"])))
        elif kind == "err_final":
            rows.append((kind, 0, ()))
        elif kind == "damping":  # each joint's reads every joint angle
            rows += [(kind, j, tuple(r[f"q[{k}]"] for k in range(n))) for j in range(n)]
        else:
            rows += [(kind, j, (r[f"{kind}[{j}]"],)) for j in range(n)]
    return rows


def _threads(cameras: int) -> int:
    """Threads of the rollout's map over the cameras: every core, as a batch, at most one a camera.

    Each camera's rollout is its own, so the results are those of a serial
    map bit for bit; the threads start and end within each call.
    """
    return max(1, min(cameras, default_threads()))
