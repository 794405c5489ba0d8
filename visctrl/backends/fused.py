"""A whole loop of visctrl blocks as one python-control system.

:func:`fuse` takes an interconnect of visctrl blocks (the package's factories
or a user's own :class:`~visctrl.Block`), fuses it at signal level with
:class:`~visctrl.backends.Fusion` and returns a :class:`FusedSystem`: one
:class:`control.NonlinearIOSystem` with the loop's input, output and state
names, whose right-hand side and outputs are each one CasADi function
evaluated through per-thread buffers.  python-control's interconnect
re-evaluates every block output ``n + 1`` times per right-hand side to solve
its static signals (docs/backends.md); the fused system evaluates each signal
once, so ``input_output_response`` on it gives the interconnect's outputs at a
fraction of the cost.  It also carries the loop's CasADi Jacobian, for
implicit integrators on stiff loops.

``simulate(..., backend="fused")`` goes one step further: where the inputs
are known before the run, it hands the fused right-hand side to
``scipy.integrate.solve_ivp`` itself (``FusedSystem._evaluator``), without
``input_output_response``'s interpolation of the inputs at every call, and
evaluates the outputs over many output times in one CasADi call.
"""

from __future__ import annotations

import re
from collections.abc import Callable

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import (
    Block,
    BlockSystem,
    BufferedFunction,
    Check,
    SimulationError,
    _Bound,
    _switch_clock,
    buffered,
    check_param_names,
)
from .symbolic import Fusion

__all__ = ["FusedSystem", "fuse"]

#: Output times one call of the mapped output function takes (a piece's last
#: few repeat its last time, and are dropped).
OUTPUT_BATCH = 64


class _Kernel:
    """What a fused system needs beyond its :class:`Block`: the fusion and the Jacobian.

    Immutable, so copies of a system share it; it pickles by its CasADi
    functions.  ``expand`` maps the fused system's parameter vector (one entry
    per name) onto the fusion's (one entry per block parameter).
    """

    def __init__(self, fusion: Fusion, expand: np.ndarray, jacobian: ca.Function):
        self.fusion, self.expand, self.jacobian = fusion, expand, jacobian
        self._outputs = self._checked = None

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_outputs"] = state["_checked"] = None  # rebuilt where they are needed
        return state

    def checked(self, fn: ca.Function) -> ca.Function:
        """The dynamics ``fn`` with its checks as one flag: ``(dx, ok)``, ``ok = 1`` where all hold.

        A check that is NaN fails, as ``(c > 0).all()`` has it; one flag is
        read faster than the checks at every call of a solver.
        """
        if self._checked is None:
            args = fn.sx_in()
            dx, chk, _ = fn(*args)
            ok = ca.SX(1)
            for i in range(chk.numel()):
                ok = ca.logic_and(ok, chk[i] > 0)
            self._checked = ca.Function(f"{fn.name()}_checked", args, [dx, ok])
        return self._checked

    def outputs(self, fn: ca.Function) -> ca.Function:
        """``fn(t, ts, x, w, p)`` mapped over :data:`OUTPUT_BATCH` times, ``ts`` and ``p`` shared.

        Built once, at the first run that needs it (a fused system that is
        only ever handed to python-control does not pay for it).
        """
        if self._outputs is None:
            n = OUTPUT_BATCH
            t = ca.MX.sym("t", 1, n)
            ts = ca.MX.sym("ts")
            x = ca.MX.sym("x", fn.size1_in(2), n)
            w = ca.MX.sym("w", fn.size1_in(3), n)
            p = ca.MX.sym("p", fn.size1_in(4))
            y = fn.map(n)(t, ca.repmat(ts, 1, n), x, w, ca.repmat(p, 1, n))
            self._outputs = ca.Function(
                f"{fn.name()}_many", [t, ts, x, w, p], [y], ["t", "ts", "x", "w", "p"], ["y"]
            )
        return self._outputs

    def message(self, row: int, t: float, x, w, p) -> str:
        """The message of check ``row`` at ``(t, x)`` under the fused parameters ``p``."""
        return self.fusion.check_message(row, t, np.asarray(x, float), w, p[self.expand])


class _Message:
    """``Check.message`` of the fused block (at the parameters it was fused with)."""

    def __init__(self, kernel: _Kernel, row: int, p: np.ndarray):
        self.kernel, self.row, self.p = kernel, row, p

    def __call__(self, t, x, u) -> str:
        return self.kernel.message(self.row, t, x, u, self.p)


class FusedSystem(BlockSystem):
    """A loop of visctrl blocks fused into one :class:`control.NonlinearIOSystem`.

    Made by :func:`fuse`.  It has the loop's input, output and state labels,
    and ``params`` is a flat dict of every block parameter by name
    (python-control's namespace: a name that several blocks use is one
    parameter here, as it is in the interconnect).  It copies, deep-copies and
    pickles, and ``params=`` in ``input_output_response`` changes the run; a
    name the loop does not have is a :class:`ValueError`.  It is itself a
    visctrl block (``sys.visctrl_block``), so it can be wired into a larger
    loop and fused again.

    Parameters
    ----------
    block : Block
        The loop fused into one block.
    kernel : object
        The fused loop's CasADi functions and buffers (made by :func:`fuse`).
    name : str, optional
        System name (default: the block's).
    params : dict, optional
        Parameter values by name, in place of the block's.

    Attributes
    ----------
    fusion : visctrl.backends.Fusion
        The loop's CasADi functions of ``(t, ts, x, w, p)``.
    switch_times : tuple of float
        Where any block switches law (:func:`visctrl.simulate_loop` splits
        the run there).
    x0 : ndarray
        The blocks' initial state (also ``visctrl.initial_state(sys)``).
    """

    def __init__(self, block: Block, kernel: _Kernel, *, name=None, params=None):
        self._kernel = kernel
        if params:
            check_param_names(params, block.name if name is None else name, block.params)
        super().__init__(block, name=name, params=params)

    @property
    def fusion(self) -> Fusion:
        return self._kernel.fusion

    @property
    def switch_times(self) -> tuple[float, ...]:
        return self.visctrl_block.switch_times

    @property
    def x0(self) -> np.ndarray:
        return self.visctrl_block.x0.copy()

    def _dynamics_now(self, t, x, u):
        if not self.nstates:
            return np.zeros(0)
        b = self._eval(1, t, x, u)
        c = b.res[1]
        if c.size and not (c > 0).all():
            self._refuse(t, b, self._pvec)
        return b.res[0].copy()

    def _refuse(self, t: float, b: _Bound, p: np.ndarray):
        """Raise for the check that ``b``'s last evaluation failed, at time ``t``."""
        if not (np.isfinite(t) and np.isfinite(b.x).all() and np.isfinite(b.u).all()):
            # Not the block's domain: the run itself blew up (as python-control
            # reports it for an interconnect, a RuntimeError).
            raise RuntimeError(f"{self.name}: a signal became NaN or infinite (t = {t})")
        row = int(np.flatnonzero(~(b.res[1] > 0))[0])
        raise SimulationError(self._kernel.message(row, t, b.x.copy(), b.u.copy(), p))

    def _evaluator(self) -> _Evaluator:
        """This thread's :class:`_Evaluator` of the system (made at its first use)."""
        ev = getattr(self._threads, "evaluator", None)
        if ev is None or ev.system is not self:  # a copy shares the thread-local store
            ev = self._threads.evaluator = _Evaluator(self)
        return ev

    def jacobian(self, t: float, x, u=None) -> np.ndarray:
        """Jacobian of the state derivative in the state at ``(t, x, u)`` (CasADi, exact).

        ``u`` defaults to zero inputs; the switching clock is the one in force
        (``visctrl.blocks.block.pinned_mode_time``).  Entries that are not finite
        (the derivative of ``|v|`` in the identifiers' scale integrals at
        ``v = 0``; those states feed nothing back) are set to zero.

        Parameters
        ----------
        t : float
            Time (s).
        x : array_like
            The fused state.
        u : array_like, optional
            The loop's inputs (default: zeros).

        Examples
        --------
        >>> import visctrl
        >>> sys = visctrl.fuse(visctrl.kinematic_loop())
        >>> sys.jacobian(0.0, sys.x0).shape
        (11, 11)
        """
        if u is None:
            u = np.zeros(self.ninputs)
        (J,) = buffered(self._kernel.jacobian)(t, _switch_clock(t), x, u, self._pvec)
        J[~np.isfinite(J)] = 0.0
        return J

    def ivp_jacobian(self, inputs=None) -> Callable[[float, np.ndarray], np.ndarray]:
        """``jac(t, x)`` for ``solve_ivp_kwargs={"jac": ...}`` of ``input_output_response``.

        Parameters
        ----------
        inputs : array_like or callable, optional
            The input the run applies: a constant vector (default zero), or a
            function of time.

        Examples
        --------
        >>> import control as ct
        >>> import visctrl
        >>> sys = visctrl.fuse(visctrl.kinematic_loop())
        >>> resp = ct.input_output_response(
        ...     sys, [0.0, 0.01], 0, sys.x0, solve_ivp_method="Radau",
        ...     solve_ivp_kwargs={"jac": sys.ivp_jacobian()})
        >>> resp.outputs.shape
        (14, 2)
        """
        if callable(inputs):
            return lambda t, x: self.jacobian(t, x, inputs(t))
        u = np.zeros(self.ninputs) if inputs is None else np.broadcast_to(inputs, self.ninputs)
        u = np.array(u, dtype=float)
        return lambda t, x: self.jacobian(t, x, u)

    def fastest_rate(self, t: float = 0.0, x=None, u=None) -> float:
        """Largest ``|eigenvalue|`` of :meth:`jacobian` (1/s), at the initial state by default.

        The loop's fastest mode, under the current parameters: an explicit
        method's step ``h`` must keep ``h * rate`` inside its stability region.

        Parameters
        ----------
        t : float
            Time (s).
        x : array_like, optional
            The fused state (default: the system's ``x0``).
        u : array_like, optional
            The loop's inputs (default: zeros).
        """
        if not self.nstates:
            return 0.0
        J = self.jacobian(t, self.x0 if x is None else x, u)
        return float(np.max(np.abs(np.linalg.eigvals(J))))


class _Evaluator:
    """A fused system's functions on one thread's buffers, for a run outside python-control.

    ``input_output_response`` interpolates the inputs at every call of the
    right-hand side and evaluates the outputs one time at a time; where the
    inputs are known before the run (zero, or one value a frame) neither is
    needed.  :meth:`start` fixes a piece's switching clock, inputs and the
    system's current parameters; :meth:`rhs` is then ``fun(t, x)`` for
    ``scipy.integrate.solve_ivp``, :meth:`step` a sampled loop's next state,
    and :meth:`outputs` the outputs at many times in a few CasADi calls.  The
    blocks' checks raise as they do in the system (the same messages).
    """

    def __init__(self, system: FusedSystem):
        block = system.visctrl_block
        self.system = system
        self.dyn = _Bound(system._kernel.checked(block.dynamics_function))
        self.full = None  # the checks one by one, for the message of one that fails
        out = self.out = BufferedFunction(system._kernel.outputs(block.output_function))
        n = OUTPUT_BATCH
        # CasADi's columns are the times: C-ordered (time, entry) views of its buffers.
        self.t, self.ts = out.args[0], out.args[1]
        self.x = out.args[2].reshape(n, system.nstates)
        self.w = out.args[3].reshape(n, system.ninputs)
        self.p = out.args[4]

    def start(self, ts: float, w=None) -> None:
        """Pin the switching clock at ``ts`` and hold the inputs at ``w`` (default zero).

        Parameters
        ----------
        ts : float
            The piece's switching clock (``visctrl.blocks.block.pinned_mode_time``).
        w : array_like, optional
            The inputs :meth:`rhs` holds.
        """
        p = self.system._pvec
        self.dyn.ts[0] = self.ts[0] = ts
        self.dyn.p[:] = self.p[:] = p
        self.dyn.u[:] = 0.0 if w is None else w

    def rhs(self, t: float, x: np.ndarray) -> np.ndarray:
        """The state derivative at ``(t, x)`` (a sampled loop's next state), under :meth:`start`."""
        b = self.dyn
        b.t[0] = t
        b.x[:] = x
        b.trigger()
        if not b.res[1][0]:
            self._refuse(t)
        return b.res[0].copy()

    def _refuse(self, t: float):
        b = self.dyn
        if self.full is None:
            self.full = _Bound(self.system.visctrl_block.dynamics_function)
        full = self.full
        full.t[0], full.ts[0] = t, b.ts[0]
        full.x[:], full.u[:], full.p[:] = b.x, b.u, b.p
        full.trigger()
        self.system._refuse(t, full, full.p)

    def step(self, t: float, x: np.ndarray, w: np.ndarray) -> np.ndarray:
        """A sampled loop's state after the frame at ``t``, under the inputs ``w``."""
        self.dyn.u[:] = w
        return self.rhs(t, x)

    def outputs(self, t: np.ndarray, X: np.ndarray, W: np.ndarray | None = None) -> np.ndarray:
        """The outputs (one column a time) at the times ``t``, states ``X`` and inputs ``W``.

        ``W`` is zero by default, or one column a time; the switching clock is
        :meth:`start`'s.
        """
        n, y = OUTPUT_BATCH, self.out.res[0]
        Y = np.empty((self.system.noutputs, t.size))
        if W is None:
            self.w[:] = 0.0
        for a in range(0, t.size, n):
            k = min(n, t.size - a)
            self.t[:k] = t[a : a + k]
            self.x[:k] = X[:, a : a + k].T
            if W is not None:
                self.w[:k] = W[:, a : a + k].T
            # The times past the piece's end repeat its last: finite, and dropped.
            self.t[k:], self.x[k:], self.w[k:] = self.t[k - 1], self.x[k - 1], self.w[k - 1]
            self.out.trigger()
            Y[:, a : a + k] = y[:k].T
        return Y


def _flat_params(fusion: Fusion) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
    """Unique parameter names, their values and the map from them onto ``fusion``'s ``p``.

    A name shared by several blocks takes the value of its last block, as the
    merged ``params`` of an interconnect do.
    """
    names: list[str] = []
    index: dict[str, int] = {}
    for label in fusion.param_labels:
        if label not in index:
            index[label] = len(names)
            names.append(label)
    expand = np.array([index[label] for label in fusion.param_labels], dtype=int)
    values = np.zeros(len(names))
    values[expand] = fusion.p0  # later entries overwrite earlier ones
    return tuple(names), values, expand


def _function_name(name: str) -> str:
    """``name`` as CasADi accepts it for a function (letters, digits, single underscores)."""
    clean = re.sub(r"_+", "_", re.sub(r"[^0-9A-Za-z]", "_", name)).strip("_")
    return clean if clean[:1].isalpha() else f"fused_{clean}".rstrip("_")


def fuse(loop: ct.InterconnectedSystem, *, name: str | None = None) -> FusedSystem:
    """Fuse a loop of visctrl blocks into one python-control system.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        An interconnect whose sub-systems are all visctrl blocks (the
        package's factories, or a user's :class:`~visctrl.Block` through
        ``Block.iosys()``), with no algebraic loop.
    name : str, optional
        System name (default: the loop's).

    Returns
    -------
    FusedSystem
        The loop's inputs, outputs, states, parameters (by name, from the
        loop's current values) and initial state.

    Raises
    ------
    TypeError
        If ``loop`` is not an interconnect, or a sub-system is not a visctrl
        block (named in the message).
    visctrl.AlgebraicLoopError
        If the loop's feed-through signals depend on themselves.

    Examples
    --------
    >>> import control as ct
    >>> import numpy as np
    >>> import visctrl
    >>> loop = visctrl.kinematic_loop()
    >>> sys = visctrl.fuse(loop)
    >>> sys.output_labels == loop.output_labels and sys.state_labels == loop.state_labels
    True
    >>> T = np.linspace(0.0, 0.1, 101)
    >>> a = ct.input_output_response(sys, T, 0, visctrl.initial_state(sys))
    >>> b = ct.input_output_response(loop, T, 0, visctrl.initial_state(loop))
    >>> bool(np.allclose(a.outputs, b.outputs, rtol=1e-6, atol=1e-6))
    True
    """
    fusion = Fusion(loop, "fused")
    names, values, expand = _flat_params(fusion)
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    x = ca.SX.sym("x", fusion.nx)
    w = ca.SX.sym("w", fusion.nw)
    p = ca.SX.sym("p", len(names))
    pf = ca.vertcat(*[p[int(i)] for i in expand]) if expand.size else ca.SX(0, 1)
    args = (t, ts, x, w, pf)
    dx = fusion.rhs(*args)
    y = fusion.out(*args)
    chk, sgn = fusion.checks(*args)
    # The functions were inlined one by one: share what they have in common.
    dx, y, chk, sgn = ca.cse([dx, y, chk, sgn])
    J = ca.densify(fusion.jacobian(*args))
    label = _function_name(fusion.name)
    jacobian = ca.Function(
        f"{label}_jacobian", [t, ts, x, w, p], [J], ["t", "ts", "x", "w", "p"], ["J"]
    )
    kernel = _Kernel(fusion, expand, jacobian)
    checks = [Check(chk[i], _Message(kernel, i, values), sgn[i]) for i in range(chk.numel())]
    # The block's name names its CasADi functions; the system keeps the loop's.
    block = Block(
        label,
        t=t,
        ts=ts,
        x=x,
        u=w,
        p=p,
        y=y,
        dx=dx,
        inputs=fusion.input_labels,
        outputs=fusion.output_labels,
        states=fusion.state_labels,
        params=names,
        p_values=values,
        x0=fusion.x0,
        checks=checks,
        switch_times=fusion.switch_times,
        dt=fusion.dt,
    )
    return FusedSystem(block, kernel, name=fusion.name if name is None else name)
