"""One CasADi definition of a block, and its python-control system.

A :class:`Block` holds the symbolic expressions of a continuous-time block:
the state derivative ``dx = f(t, ts, x, u, p)`` and the output
``y = g(t, ts, x, u, p)``.  ``t`` is time; ``ts`` is the time at which
switching laws are decided (``ts = t`` unless the simulator pins it to a
segment between switch times, see :data:`MODE_TIME`); ``p`` are the block's
numerical parameters.  :meth:`Block.iosys` returns a
:class:`control.NonlinearIOSystem` evaluated through ``casadi.Function.buffer``.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import casadi as ca
import control as ct
import numpy as np

__all__ = [
    "Block",
    "BufferedFunction",
    "buffered",
    "Check",
    "MODE_TIME",
    "SimulationError",
    "block_of",
    "initial_state",
    "symbols",
]

#: python-control parameter that pins the switching clock ``ts`` for one segment.
MODE_TIME = "visctrl_mode_time"

_MODE = threading.local()


@contextlib.contextmanager
def pinned_mode_time(value: float):
    """Pin the switching clock ``ts`` of every block evaluated in this thread.

    :func:`visctrl.simulate_loop` uses it for each piece between switch times;
    unlike the :data:`MODE_TIME` parameter, which python-control stores on the
    shared system objects, it is private to the thread.
    """
    previous = getattr(_MODE, "t", None)
    _MODE.t = float(value)
    try:
        yield
    finally:
        _MODE.t = previous


class SimulationError(RuntimeError):
    """A run left the region where its model is defined (e.g. a singular Jacobian)."""


@dataclass(frozen=True)
class Check:
    """A scalar expression that must stay positive while the block runs.

    ``message(t, x, u)`` says what went wrong, when and where.  ``signed``,
    if given, is a measure whose sign must not change: a fixed-step integrator
    may step over the region where ``expr`` is small, but not over a change
    of sign.
    """

    expr: ca.SX
    message: Callable[[float, np.ndarray, np.ndarray], str]
    signed: ca.SX | None = None


class _Bound:
    """One thread's buffers of a block function (about 1 us a call).

    The buffer object is kept as an attribute for as long as the arrays it
    points into: letting it go while its trigger is still in use crashes the
    interpreter.
    """

    def __init__(self, fn: ca.Function, p: np.ndarray):
        self.buffer, self.trigger = fn.buffer()
        self.t = np.zeros(1)
        self.ts = np.zeros(1)
        self.x = np.zeros(fn.nnz_in(2))
        self.u = np.zeros(fn.nnz_in(3))
        self.p = p.copy()
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate((self.t, self.ts, self.x, self.u, self.p)):
            if a.size:
                self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            if r.size:
                self.buffer.set_res(i, memoryview(r))


class _Evaluator:
    """A block function evaluated through buffers, one set per thread.

    python-control may be driven from several threads at once (a batch of
    simulations, say); each thread gets buffers of its own.
    """

    def __init__(self, fn: ca.Function, p: np.ndarray):
        self.fn = fn
        self.p = np.array(p, dtype=float)
        self._local = threading.local()
        self._bind()

    def _bind(self) -> _Bound:
        bound = self._local.bound = _Bound(self.fn, self.p)
        return bound

    def _eval(self, t, x, u, params) -> _Bound:
        try:
            b = self._local.bound
        except AttributeError:
            b = self._bind()
        b.t[0] = t
        pinned = getattr(_MODE, "t", None)
        if pinned is not None:
            b.ts[0] = pinned
        else:
            b.ts[0] = params.get(MODE_TIME, t) if params else t
        b.x[:] = x
        b.u[:] = u
        b.trigger()
        return b


class BufferedFunction:
    """A CasADi function bound to preallocated NumPy arrays (no DM conversion).

    CasADi stores matrices column-major, so an ``(n, m)`` result is written
    into a C-ordered ``(m, n)`` array and read back transposed.  The buffer is
    kept alive with the arrays it points into.
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.buffer, self.trigger = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros((fn.size2_out(i), fn.size1_out(i))) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            if r.size:
                self.buffer.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        for dst, src in zip(self.args, args, strict=True):
            dst[:] = np.asarray(src, dtype=float).reshape(-1, order="F")
        self.trigger()
        return [r.T.copy() for r in self.res]


_LOCAL = threading.local()


def buffered(fn: ca.Function) -> BufferedFunction:
    """This thread's :class:`BufferedFunction` of ``fn`` (buffers are not shared)."""
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        cache = _LOCAL.cache = {}
    entry = cache.get(id(fn))
    if entry is None or entry.fn is not fn:
        entry = cache[id(fn)] = BufferedFunction(fn)
    return entry


class _Dynamics(_Evaluator):
    def __init__(self, fn, p, block: Block):
        super().__init__(fn, p)
        self.block = block

    def __call__(self, t, x, u, params):
        b = self._eval(t, x, u, params)
        if len(b.res) > 1 and not (b.res[1] > 0).all():
            i = int(np.flatnonzero(~(b.res[1] > 0))[0])
            raise SimulationError(self.block.checks[i].message(t, b.x.copy(), b.u.copy()))
        return b.res[0].copy()


class _Output(_Evaluator):
    def __call__(self, t, x, u, params):
        return self._eval(t, x, u, params).res[0].copy()


class Block:
    """A continuous-time block defined once by CasADi expressions.

    Parameters
    ----------
    name : str
        System name (DESIGN §4).
    t, ts : casadi.SX
        Scalar symbols for time and for the switching clock.
    x, u, p : casadi.SX
        Column symbols for the state, the input and the parameters.
    y, dx : casadi.SX
        Output and state derivative expressions (``dx`` only with states).
    inputs, outputs, states, params : sequence of str
        Labels of the elements of ``u``, ``y``, ``x`` and ``p``.
    p_values, x0 : array_like
        Parameter values and default initial state (empty by default).
    checks : sequence of Check
        Conditions that stop a run with :class:`SimulationError`.
    switch_times : sequence of float
        Times at which the block's expressions switch law.
    sampled_outputs : sequence of str
        Outputs that the compiled back end evaluates at the start of each
        integration step and holds over its stages (the law in force over a
        step).  python-control evaluates them continuously.
    """

    def __init__(
        self,
        name: str,
        *,
        t: ca.SX,
        ts: ca.SX,
        x: ca.SX,
        u: ca.SX,
        p: ca.SX,
        y: ca.SX,
        inputs: Sequence[str],
        outputs: Sequence[str],
        dx: ca.SX | None = None,
        states: Sequence[str] = (),
        params: Sequence[str] = (),
        p_values=(),
        x0=(),
        checks: Sequence[Check] = (),
        switch_times: Sequence[float] = (),
        sampled_outputs: Sequence[str] = (),
    ):
        self.name = name
        self.t, self.ts, self.x, self.u, self.p = t, ts, x, u, p
        if x.numel() and dx is None:
            raise ValueError(f"dx: {name} has states, so it needs a state derivative")
        self.dx = ca.densify(ca.vec(dx)) if x.numel() else ca.SX(0, 1)
        self.y = ca.densify(ca.vec(y))
        self.states, self.inputs = tuple(states), tuple(inputs)
        self.outputs, self.params = tuple(outputs), tuple(params)
        self.p_values = np.asarray(p_values, dtype=float).reshape(-1)
        self.x0 = np.asarray(x0, dtype=float).reshape(-1)
        self.checks = tuple(checks)
        self.switch_times = tuple(sorted(float(s) for s in switch_times))
        self.sampled_outputs = tuple(sampled_outputs)
        unknown = set(self.sampled_outputs) - set(outputs)
        if unknown:
            raise ValueError(f"sampled_outputs: {name} has no output(s) {sorted(unknown)}")
        sizes = {
            "states": (len(self.states), x.numel()),
            "inputs": (len(self.inputs), u.numel()),
            "outputs": (len(self.outputs), self.y.numel()),
            "params": (len(self.params), p.numel()),
            "p_values": (self.p_values.size, p.numel()),
            "x0": (self.x0.size, x.numel()),
        }
        for what, (given, expected) in sizes.items():
            if given != expected:
                raise ValueError(f"{what}: {name} has {expected} entries, got {given}")
        args = [t, ts, x, u, p]
        self.output_function = ca.Function(f"{name}_out", args, [self.y])
        chk = ca.vertcat(*[c.expr for c in self.checks]) if self.checks else ca.SX(0, 1)
        sgn = [ca.SX(1) if c.signed is None else c.signed for c in self.checks]
        sgn = ca.vertcat(*sgn) if sgn else ca.SX(0, 1)
        self.dynamics_function = ca.Function(f"{name}_dyn", args, [self.dx, chk, sgn])

    def __repr__(self) -> str:
        return (
            f"<Block {self.name}: {len(self.inputs)} in, {len(self.outputs)} out, "
            f"{len(self.states)} states>"
        )

    def iosys(self) -> ct.NonlinearIOSystem:
        """The block as a named :class:`control.NonlinearIOSystem`.

        The returned system keeps a reference to this block
        (``sys.visctrl_block``) so that loops built from it can be compiled.
        """
        out = _Output(self.output_function, self.p_values)
        upd = None
        if self.states:
            upd = _Dynamics(self.dynamics_function, self.p_values, self)
        sys = ct.nlsys(
            upd,
            out,
            inputs=list(self.inputs),
            outputs=list(self.outputs),
            name=self.name,
            **({"states": list(self.states)} if self.states else {}),
        )
        sys.visctrl_block = self
        return sys


def block_of(sys: ct.InputOutputSystem) -> Block:
    """The :class:`Block` behind a system made by a visctrl factory.

    Raises
    ------
    TypeError
        If ``sys`` was not made by a visctrl factory.
    """
    block = getattr(sys, "visctrl_block", None)
    if block is None:
        raise TypeError(f"sys: {sys.name!r} is not a visctrl block")
    return block


def initial_state(loop: ct.InterconnectedSystem) -> np.ndarray:
    """Initial state of a loop of visctrl blocks: each block's ``x0`` in ``syslist`` order.

    Examples
    --------
    >>> import visctrl
    >>> loop = visctrl.kinematic_loop(visctrl.Scenario.paper())
    >>> initial_state(loop).shape == (loop.nstates,)
    True
    """
    parts = [block_of(s).x0 for s in loop.syslist]
    return np.concatenate(parts) if parts else np.zeros(0)


def symbols(nx: int, nu: int, n_p: int):
    """Fresh symbols ``t, ts, x, u, p`` for a block definition."""
    return (
        ca.SX.sym("t"),
        ca.SX.sym("ts"),
        ca.SX.sym("x", nx),
        ca.SX.sym("u", nu),
        ca.SX.sym("p", n_p),
    )
