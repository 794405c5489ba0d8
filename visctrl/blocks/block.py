"""One CasADi definition of a block, and its python-control system.

A :class:`Block` holds the symbolic expressions of a continuous-time block:
the state derivative ``dx = f(t, ts, x, u, p)`` and the output
``y = g(t, ts, x, u, p)``.  ``t`` is time; ``ts`` is the time at which
switching laws are decided (``ts = t`` unless the simulator pins it to a
segment between switch times, see :func:`pinned_mode_time`); ``p`` are the
block's numerical parameters.  :meth:`Block.iosys` returns a
:class:`BlockSystem`, a :class:`control.NonlinearIOSystem` evaluated through
``casadi.Function.buffer``.
"""

from __future__ import annotations

import contextlib
import difflib
import hashlib
import math
import numbers
import threading
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from functools import cached_property, wraps

import casadi as ca
import control as ct
import numpy as np

from ..errors import SimulationError
from ..errors import brief as _brief
from ..model.buffers import BufferedFunction, buffered
from ..registry.definition import Definition
from .adapter import HookedSystem, outermost_parameter_update, parameter_update_call

__all__ = [
    "Block",
    "BlockSystem",
    "BufferedFunction",
    "buffered",
    "Check",
    "SimulationError",
    "block_of",
    "as_system",
    "initial_state",
    "symbols",
]

_MODE = threading.local()


@contextlib.contextmanager
def pinned_mode_time(value: float):
    """Pin the switching clock ``ts`` of every block evaluated in this thread.

    :func:`visctrl.simulate_loop` uses it for each piece between switch times,
    so that no integrator stage straddles a change of law; it is private to
    the thread, unlike a parameter stored on the shared system objects.
    """
    previous = getattr(_MODE, "t", None)
    _MODE.t = float(value)
    try:
        yield
    finally:
        _MODE.t = previous


@dataclass(frozen=True)
class Check:
    """A scalar expression that must stay positive while the block runs.

    ``message(t, x, u)`` says what went wrong, when and where.  ``signed``,
    if given, is a measure whose sign must not change: a fixed-step integrator
    may step over the region where ``expr`` is small, but not over a change
    of sign.

    Attributes
    ----------
    expr : casadi.SX
        The scalar that must stay positive, of the block's ``(t, ts, x, u, p)``.
    message : callable
        ``message(t, x, u)``: the error's text where ``expr`` is not positive.
    signed : casadi.SX, optional
        A measure whose sign must not change along the run.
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

    def __init__(self, fn: ca.Function):
        self.buffer, self.trigger = fn.buffer()
        self.t = np.zeros(1)
        self.ts = np.zeros(1)
        self.x = np.zeros(fn.nnz_in(2))
        self.u = np.zeros(fn.nnz_in(3))
        self.p = np.zeros(fn.nnz_in(4))
        self.version = -1
        self.res = [np.zeros(fn.nnz_out(i)) for i in range(fn.n_out())]
        for i, a in enumerate((self.t, self.ts, self.x, self.u, self.p)):
            if a.size:
                self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            if r.size:
                self.buffer.set_res(i, memoryview(r))


def _switch_clock(t: float) -> float:
    pinned = getattr(_MODE, "t", None)
    return t if pinned is None else pinned


class _Direct:
    """``updfcn``/``outfcn`` of a block system for direct calls with a params dict.

    The simulation path does not use it (a :class:`BlockSystem` is evaluated
    through methods of its own, see ``visctrl.blocks.adapter.HookedSystem``);
    it keeps ``sys.updfcn(t, x, u, params)`` and ``sys.outfcn(...)`` working
    as python-control documents them, and it pickles, unlike a closure.
    """

    def __init__(self, block: Block, kind: str):
        self.block, self.kind = block, kind

    def __call__(self, t, x, u, params):
        block = self.block
        p = block.param_vector(params)
        args = (t, _switch_clock(t), np.asarray(x, float), np.asarray(u, float), p)
        if self.kind == "output":
            return np.array(block.output_function(*args)).ravel()
        return np.array(block.dynamics_function(*args)[0]).ravel()


#: The interconnect, the call's parameters and their names last found good.
_LAST_CHECK: list = [None]


def _param_names(system: ct.InterconnectedSystem) -> set | None:
    """Every parameter name the systems inside take; None if one may read any name.

    Each interconnect's own ``params`` count too (python-control merges its
    systems' into them only when it is built without ``params=``).
    """
    names = set(system.params)
    for s in system.syslist:
        if isinstance(s, ct.InterconnectedSystem):
            inner = _param_names(s)
            if inner is None:
                return None
            names |= inner
        elif isinstance(s, (BlockSystem, ct.StateSpace, ct.TransferFunction)):
            names |= set(s.params)
        else:  # a system of the user's own: its function may read any name
            return None
    return names


def check_param_names(
    params: Mapping, name: str, known: Sequence[str], *, where: str = "a parameter of"
) -> None:
    """Refuse a parameter name that ``known`` does not have (with the nearest one).

    Raises
    ------
    ValueError
        Naming the unknown parameter and the system.
    """
    unknown = [k for k in params if k not in known]
    if unknown:
        key = str(unknown[0])
        bare = key.rsplit(".", 1)[-1]
        if bare != key and bare in known:
            # CompiledLoop.param_labels qualify names by block; python-control's do not.
            hint = f" (python-control's names are not qualified by system: {bare!r})"
        else:
            near = difflib.get_close_matches(key, list(known), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
        raise ValueError(f"params: {unknown[0]!r} is not {where} {name!r}{hint}")


class BlockSystem(HookedSystem):
    """A :class:`Block` as a :class:`control.NonlinearIOSystem`.

    It is an ordinary python-control system: it copies, deep-copies and
    pickles, can appear twice in one ``interconnect``, and its runtime
    parameters are ``sys.params`` by name, so ``params=`` in
    ``input_output_response`` changes the run.  The CasADi functions are
    evaluated through per-thread buffers (about 1 us a call), rebuilt lazily
    after a copy.

    Parameters
    ----------
    block : Block
        The definition.
    name : str, optional
        System name (default: the block's).
    params : mapping, optional
        Parameter values by name, overriding the block's.
    """

    def __init__(self, block: Block, *, name: str | None = None, params=None):
        self.visctrl_block = block
        values = dict(zip(block.params, block.p_values.tolist(), strict=True))
        if params:
            check_param_names(params, block.name if name is None else name, block.params)
            values.update(params)
        super().__init__(
            _Direct(block, "dynamics"),
            _Direct(block, "output"),
            inputs=list(block.inputs),
            outputs=list(block.outputs),
            states=list(block.states),
            name=block.name if name is None else name,
            params=values,
            dt=0 if block.dt is None else block.dt,
        )
        self._threads = threading.local()
        self._pvec = block.param_vector(self.params)
        self._pversion = 0

    # python-control hands every system the merged parameters of its loop and
    # of the call once per simulation; the vector is taken from them then.
    def _params_current(self, current):
        self._pvec = self.visctrl_block.param_vector(current)
        self._pversion += 1

    def _params_given(self, params, caller):
        if not params:
            return
        call = parameter_update_call(caller)
        if call is not None and not call[1]:
            # The call named none (an inner interconnect is handed the merged
            # parameters): nothing to check, and no stack to walk on every
            # dynamics() or output() call.
            return
        top = outermost_parameter_update(caller)
        if top is None:
            check_param_names(params, self.name, self.visctrl_block.params)
            return
        # Inside an interconnect: the names of the call are checked against
        # the whole loop's (python-control merges them into its params), unless
        # a system of the user's own is in it, whose function may read any name.
        system, given = top
        if not given:
            return
        # Once a call, not once for each block it hands them to.
        done = (system, given, tuple(given))
        last = _LAST_CHECK[0]
        if last is not None and last[0] is system and last[1] is given and last[2] == done[2]:
            return
        known = _param_names(system)
        if known is not None:
            check_param_names(
                given, system.name, sorted(known), where="a parameter of any system of"
            )
        _LAST_CHECK[0] = done

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_threads", None)
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._threads = threading.local()

    def _bound(self, kind: int) -> _Bound:
        try:
            pair = self._threads.pair
        except AttributeError:
            block = self.visctrl_block
            dyn = _Bound(block.dynamics_function) if block.states else None
            pair = self._threads.pair = (_Bound(block.output_function), dyn)
        b = pair[kind]
        if b.version != self._pversion:
            b.p[:] = self._pvec
            b.version = self._pversion
        return b

    def _eval(self, kind, t, x, u) -> _Bound:
        b = self._bound(kind)
        b.t[0] = t
        b.ts[0] = _switch_clock(t)
        b.x[:] = x
        b.u[:] = u
        b.trigger()
        return b

    def _output_now(self, t, x, u):
        return self._eval(0, t, x, u).res[0].copy()

    def _dynamics_now(self, t, x, u):
        if not self.nstates:
            return np.zeros(0)
        b = self._eval(1, t, x, u)
        if len(b.res) > 1 and not (b.res[1] > 0).all():
            i = int(np.flatnonzero(~(b.res[1] > 0))[0])
            check = self.visctrl_block.checks[i]
            raise SimulationError(check.message(t, b.x.copy(), b.u.copy()))
        return b.res[0].copy()


class Block:
    """A continuous-time block defined once by CasADi expressions.

    A block is immutable: copies of its systems share it, and it pickles by
    its CasADi functions.

    Parameters
    ----------
    name : str
        System name (``docs/design.md``, signal names).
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
    dt : float, optional
        A sampled block's period (s): ``dx`` is then the state at ``t + dt``
        (``x[k+1] = f(t_k, ts, x[k], u[k], p)``) and the system is discrete-time.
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
        dt: float | None = None,
    ):
        self.name = name
        if dt is not None and (
            isinstance(dt, (bool, np.bool_)) or not isinstance(dt, numbers.Real)
        ):
            raise TypeError(f"dt: {name} needs a sampling period (s), got {_brief(dt)}")
        if dt is not None and not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt: {name} needs a sampling period > 0, got {dt}")
        self.dt = None if dt is None else float(dt)
        self.t, self.ts, self.x, self.u, self.p = t, ts, x, u, p
        if x.numel() and dx is None:
            what = "next state" if dt is not None else "state derivative"
            raise ValueError(f"dx: {name} has states, so it needs a {what}")
        self.dx = ca.densify(ca.vec(dx)) if x.numel() else ca.SX(0, 1)
        self.y = ca.densify(ca.vec(y))
        self.states, self.inputs = tuple(states), tuple(inputs)
        self.outputs, self.params = tuple(outputs), tuple(params)
        self.p_values = np.asarray(p_values, dtype=float).reshape(-1)
        self.x0 = np.asarray(x0, dtype=float).reshape(-1)
        self.checks = tuple(checks)
        self.switch_times = tuple(sorted(float(s) for s in switch_times))
        sizes = {
            "dx": (self.dx.numel(), x.numel()),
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
        for what in ("params", "inputs", "outputs", "states"):
            labels = getattr(self, what)
            twice = [label for label in labels if labels.count(label) > 1]
            if twice:
                # python-control would keep one of each name and lose the others' columns.
                raise ValueError(f"{what}: {name} names {twice[0]!r} twice")
        if not np.isfinite(self.x0).all():
            raise ValueError(f"x0: {name}'s initial state must be finite, got {_brief(self.x0)}")
        args = [t, ts, x, u, p]
        self.output_function = ca.Function(f"{name}_out", args, [self.y])
        chk = ca.vertcat(*[c.expr for c in self.checks]) if self.checks else ca.SX(0, 1)
        sgn = [ca.SX(1) if c.signed is None else c.signed for c in self.checks]
        sgn = ca.vertcat(*sgn) if sgn else ca.SX(0, 1)
        self.dynamics_function = ca.Function(f"{name}_dyn", args, [self.dx, chk, sgn])

    # A block is immutable, so copies share it; pickling keeps the CasADi
    # functions (SX expressions pickle only inside a CasADi context) and
    # rebuilds the expressions from them.
    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self

    def __getstate__(self):
        state = self.__dict__.copy()
        for key in ("t", "ts", "x", "u", "p", "y", "dx"):
            state.pop(key)
        state["checks"] = tuple(replace(c, expr=None, signed=None) for c in self.checks)
        return state

    def __setstate__(self, state):
        state.setdefault("dt", None)
        self.__dict__.update(state)
        t, ts, x, u, p = self.output_function.sx_in()
        self.t, self.ts, self.x, self.u, self.p = t, ts, x, u, p
        self.y = self.output_function(t, ts, x, u, p)
        self.dx = self.dynamics_function(t, ts, x, u, p)[0]

    def __repr__(self) -> str:
        kind = "" if self.dt is None else f", sampled every {self.dt:g} s"
        return (
            f"<Block {self.name}: {len(self.inputs)} in, {len(self.outputs)} out, "
            f"{len(self.states)} states{kind}>"
        )

    @cached_property
    def digest(self) -> str:
        """A digest of the block's definition: its equations and signal names, not its values.

        Two blocks with the same digest take the same parameter vector and
        initial state to the same run, so one compiled loop serves both; the
        numbers its factory bakes into the expressions (an arm's link lengths,
        say) are part of it, its ``p_values`` and ``x0`` are not.

        Examples
        --------
        >>> import visctrl
        >>> arm = visctrl.ArmSpec()
        >>> a = block_of(visctrl.kinematic_arm(arm))
        >>> b = block_of(visctrl.kinematic_arm(visctrl.ArmSpec(link_lengths=(0.4, 0.3))))
        >>> a.digest == block_of(visctrl.kinematic_arm(arm)).digest, a.digest == b.digest
        (True, False)
        """
        h = hashlib.sha256()
        names = (self.name, self.dt, self.states, self.inputs, self.outputs, self.params)
        h.update(repr(names).encode())
        for fn in (self.output_function, self.dynamics_function):
            h.update(fn.serialize().encode())
        return h.hexdigest()

    def param_vector(self, params: Mapping[str, float] | None) -> np.ndarray:
        """The parameter vector from ``params`` by name (the block's own values where absent).

        Parameters
        ----------
        params : mapping of str to float, or None
            Values by parameter name; names the block does not have are left out.

        Raises
        ------
        TypeError
            If a value is not a real number (the message names the key).
        """
        if not params:
            return self.p_values.copy()
        out = self.p_values.copy()
        for i, key in enumerate(self.params):
            if key in params:
                value = params[key]
                try:
                    # NumPy would read "10" as 10.0 and True as 1.0: neither is a value.
                    if isinstance(value, (str, bytes, bool, np.bool_)):
                        raise TypeError
                    out[i] = value
                except (TypeError, ValueError):
                    raise TypeError(
                        f"params: {key!r} of {self.name} must be a real number, got {value!r}"
                    ) from None
                if not math.isfinite(out[i]):
                    raise ValueError(f"params: {key!r} of {self.name} must be finite, got {value}")
        return out

    def iosys(self, *, name: str | None = None, params=None) -> BlockSystem:
        """The block as a named :class:`control.NonlinearIOSystem` (a :class:`BlockSystem`).

        The returned system keeps a reference to this block
        (``sys.visctrl_block``) so that loops built from it can be compiled.

        Parameters
        ----------
        name : str, optional
            System name (default: the block's).
        params : mapping, optional
            Parameter values by name, overriding the block's.
        """
        return BlockSystem(self, name=name, params=params)


def block_of(sys: ct.InputOutputSystem) -> Block:
    """The :class:`Block` behind a system made by a visctrl factory.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A system.

    Raises
    ------
    TypeError
        If ``sys`` was not made by a visctrl factory.
    """
    block = getattr(sys, "visctrl_block", None)
    if block is None:
        raise TypeError(f"sys: {sys.name!r} is not a visctrl block")
    return block


def block_transform(fn):
    """Let a function of a :class:`Block` take and give the python-control system of one too.

    The wrapped function's first argument may be a visctrl system (its
    block is transformed, and the result is a system of the same name, its
    parameters as the given system's where the new block has them) or a
    :class:`Block` (a block is returned); anything else is refused naming
    ``block``.

    Parameters
    ----------
    fn : callable
        ``fn(block, *args, **kwargs) -> Block``.
    """

    @wraps(fn)
    def wrapped(block, *args, **kwargs):
        system = None
        if isinstance(block, ct.InputOutputSystem):
            system = block
            block = getattr(system, "visctrl_block", None)
            if block is None:
                raise TypeError(f"block: {system.name!r} is not a visctrl block")
        elif not isinstance(block, Block):
            raise TypeError(
                f"block: expected a visctrl block or its python-control system, got {_brief(block)}"
            )
        made = fn(block, *args, **kwargs)
        if system is None or made is block:
            return made if system is None else system
        name = system.name if made.name == block.name else made.name
        params = {k: v for k, v in system.params.items() if k in made.params}
        return BlockSystem(made, name=name, params=params)

    return wrapped


def as_system(made: ct.InputOutputSystem | Block | Definition) -> ct.InputOutputSystem:
    """What a registry entry's factory made, as a python-control system.

    A :class:`~visctrl.registry.Definition` or a :class:`Block` becomes its
    :class:`BlockSystem`; a system is returned as it is.

    Parameters
    ----------
    made : control.InputOutputSystem, Block or Definition
        What the factory returned.

    Raises
    ------
    TypeError
        For anything else.

    Examples
    --------
    >>> import casadi as ca
    >>> from visctrl.registry import Definition
    >>> t, ts, x, u, p = symbols(0, 2, 0)
    >>> d = Definition("controller", t=t, ts=ts, x=x, u=u, p=p, y=-u,
    ...                inputs=["xs[0]", "xs[1]"], outputs=["u[0]", "u[1]"])
    >>> as_system(d).output_labels
    ['u[0]', 'u[1]']
    """
    if isinstance(made, Definition):
        made = Block(**made.fields())
    if isinstance(made, Block):
        return made.iosys()
    if not isinstance(made, ct.InputOutputSystem):
        raise TypeError(
            f"factory: expected a python-control system, a visctrl.Block or a "
            f"visctrl.registry.Definition, got {_brief(made)}"
        )
    return made


def initial_state(sys: ct.InputOutputSystem, x0: Mapping[str, object] | None = None) -> np.ndarray:
    """Initial state of a loop (or of one system), in the order of its state vector.

    Each visctrl block contributes its own initial state, an interconnect
    inside the loop its blocks'; any other system (a user's ``ct.nlsys`` or
    ``ct.ss``) zeros, unless ``x0`` gives it.

    Parameters
    ----------
    sys : control.InputOutputSystem
        An interconnect, or a single system.
    x0 : mapping, optional
        Overrides by sub-system name (the whole state of that system) or by
        state label (one entry, as in ``sys.state_labels``).

    Raises
    ------
    ValueError
        For a name or label that is not in ``sys``, or a value of the wrong
        size or not finite.
    TypeError
        For a ``sys`` that is no python-control system or has no state vector
        (a transfer function), or values that are not numbers.

    Examples
    --------
    >>> import control as ct
    >>> import visctrl
    >>> loop = visctrl.kinematic_loop(visctrl.Scenario.paper())
    >>> initial_state(loop).shape == (loop.nstates,)
    True
    >>> lpf = ct.ss(-50, 50, 1, 0, name="lpf")
    >>> initial_state(ct.interconnect([lpf], inplist=["lpf.u[0]"], outlist=["lpf.y[0]"]))
    array([0.])
    """
    if not isinstance(sys, ct.InputOutputSystem):
        raise TypeError(f"sys: expected a python-control system, got {_brief(sys)}")
    systems = getattr(sys, "syslist", [sys])
    for s in systems:
        if not isinstance(getattr(s, "nstates", None), (int, np.integer)):
            raise TypeError(
                f"sys: {s.name!r} is a {type(s).__name__}, which has no state vector "
                "(convert it with control.ss)"
            )
    offsets = np.cumsum([0] + [s.nstates for s in systems])
    parts = []
    for s in systems:
        block = getattr(s, "visctrl_block", None)
        if block is not None:
            parts.append(block.x0.copy())
        elif s is not sys and hasattr(s, "syslist"):
            parts.append(initial_state(s))  # a loop inside the loop
        else:
            parts.append(np.zeros(s.nstates))
    x = np.concatenate(parts) if parts else np.zeros(0)
    if x0 is None or (isinstance(x0, Mapping) and not x0):
        return x
    if not isinstance(x0, Mapping):
        raise TypeError(
            f"x0: expected a mapping of system names or state labels to values, "
            f"got {type(x0).__name__}"
        )
    names = {s.name: k for k, s in enumerate(systems)}
    names.update(getattr(sys, "syslist_index", {}))
    labels = {label: k for k, label in enumerate(sys.state_labels)}
    for key, value in x0.items():
        try:
            v = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise TypeError(f"x0: {key!r} must be real numbers, got {_brief(value)}") from None
        if not np.all(np.isfinite(v)):
            raise ValueError(f"x0: {key!r} must be finite, got {value!r}")
        if key in labels:
            if v.size != 1:
                raise ValueError(f"x0: {key!r} is one state, got {v.size} values")
            x[labels[key]] = v[0]
        elif key in names:
            k = names[key]
            if v.size != systems[k].nstates:
                raise ValueError(
                    f"x0: {key!r} has {systems[k].nstates} states, got {v.size} values"
                )
            x[offsets[k] : offsets[k + 1]] = v
        else:
            raise ValueError(f"x0: {key!r} is neither a sub-system nor a state of {sys.name!r}")
    return x


def symbols(nx: int, nu: int, n_p: int):
    """Fresh symbols ``t, ts, x, u, p`` for a block definition.

    Parameters
    ----------
    nx, nu, n_p : int
        Sizes of the state, the input and the parameter vector.
    """
    return (
        ca.SX.sym("t"),
        ca.SX.sym("ts"),
        ca.SX.sym("x", nx),
        ca.SX.sym("u", nu),
        ca.SX.sym("p", n_p),
    )
