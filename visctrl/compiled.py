"""The compiled back end: one CasADi closed loop fused from the blocks of an interconnect.

:func:`compile` reads an interconnected system's connection maps, orders the
blocks' output signals by feed-through (single signals, not whole blocks: the
kinematic arm's ``q`` does not depend on its input, its ``vel`` does), and
substitutes them into each other.  The result integrates with fixed-step RK4
through ``casadi`` ``mapaccum``; the camera, initial state, gains and
identifier settings are inputs of the compiled function, so one compiled loop
serves a whole batch.
"""

from __future__ import annotations

import functools
import os
import shutil
import tempfile
import warnings

import casadi as ca
import control as ct
import numpy as np

from .block import SimulationError, buffered
from .fusion import AlgebraicLoopError, Fusion

__all__ = ["CompiledLoop", "compile", "AlgebraicLoopError", "jit_available"]


@functools.cache
def jit_available() -> bool:
    """Whether a system C compiler is found for CasADi's JIT."""
    return shutil.which(os.environ.get("CC", "gcc")) is not None or shutil.which("cc") is not None


@functools.cache
def _jit_directory() -> str:
    # CasADi writes its generated C and objects to the working directory unless
    # told otherwise, and a process killed mid-compile would leave them there.
    # One folder per user, reused: CasADi names and removes its own files.
    path = os.path.join(tempfile.gettempdir(), f"visctrl-jit-{os.getuid()}")
    os.makedirs(path, exist_ok=True)
    return path + os.sep


def _jit_options() -> dict:
    if not jit_available():
        return {}
    cc = os.environ.get("CC") or ("gcc" if shutil.which("gcc") else "cc")
    return {
        "jit": True,
        "compiler": "shell",
        "jit_options": {
            "compiler": cc,
            "flags": ["-O2"],
            "verbose": False,
            "directory": _jit_directory(),
        },
    }


class CompiledLoop:
    """A closed loop of visctrl blocks fused into CasADi functions.

    Attributes
    ----------
    name : str
        Name of the interconnected system.
    block_names : tuple of str
        The blocks, in ``syslist`` order.
    output_labels, state_labels : tuple of str
        The loop's outputs and states, as in the interconnect.
    param_labels : tuple of str
        ``block.param`` for every runtime parameter.
    x0, p0 : ndarray
        Initial state and parameters the blocks were built with.
    rhs : casadi.Function
        ``(t, ts, x, p, held)`` to the state derivative, with the blocks'
        sampled outputs (``Block.sampled_outputs``) given as ``held``.
    held, out, checks : casadi.Function
        ``(t, ts, x, p)`` to the sampled outputs, the loop outputs and the
        blocks' checks (each must stay positive).
    jit : bool
        Whether integrators are compiled through the system C compiler.
    """

    def __init__(self, loop: ct.InterconnectedSystem, *, jit: bool | None = None):
        fusion = Fusion(loop, "compiled")
        if loop.ninputs:
            raise ValueError(
                f"loop: {loop.name!r} has external inputs {loop.input_labels}; "
                f"a compiled loop must be closed"
            )
        self.fusion = fusion
        self.name = fusion.name
        self.blocks = fusion.blocks
        self.block_names = fusion.block_names
        self.output_labels = fusion.output_labels
        self.state_labels = fusion.state_labels
        self.param_labels = tuple(
            f"{n}.{p}"
            for n, b in zip(fusion.block_names, fusion.blocks, strict=True)
            for p in b.params
        )
        self.x0, self.p0 = fusion.x0, fusion.p0
        if jit is None:
            jit = jit_available()
            if not jit:
                warnings.warn(
                    "no C compiler found: compiled loops run in CasADi's virtual machine",
                    RuntimeWarning,
                    stacklevel=2,
                )
        self.jit = bool(jit)
        self._integrators: dict[tuple, ca.Function] = {}
        t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
        x, p = ca.SX.sym("x", fusion.nx), ca.SX.sym("p", self.p0.size)
        w = ca.DM.zeros(fusion.nw)
        sym, names = [t, ts, x, p], ["t", "ts", "x", "p"]
        c, sg = fusion.checks(t, ts, x, w, p)
        self.rhs = ca.Function("rhs", sym, [fusion.rhs(t, ts, x, w, p)], names, ["dx"])
        self.out = ca.Function("out", sym, [fusion.out(t, ts, x, w, p)], names, ["y"])
        self.checks = ca.Function("checks", sym, [ca.vertcat(c, sg)], names, ["c"])
        self._check_rows = fusion.check_rows
        self._row_kind = np.array([0] * len(fusion.check_rows) + [1] * len(fusion.check_rows))

    # ------------------------------------------------------------- integration
    def integrator(self, time: np.ndarray, substeps: int = 1) -> ca.Function:
        """``sim(x0, p) -> (X, Y, C)`` on the uniform grid ``time`` with RK4.

        Each output step is ``substeps`` RK4 steps.  The law in force over a
        step is decided at its start: the switching clock ``ts`` is the step's
        midpoint, constant over its four stages, and the blocks' sampled
        outputs (the identifier's estimate) are evaluated at the step's start
        and held over its stages, as in a sampled-data implementation.
        ``X``, ``Y``, ``C`` hold states, outputs and checks at every output
        time (columns).
        """
        time = np.asarray(time, dtype=float)
        if substeps < 1 or int(substeps) != substeps:
            raise ValueError(f"substeps: must be a positive integer, got {substeps}")
        dt = np.diff(time)
        if time.size < 2 or not np.allclose(dt, dt[0], rtol=1e-9, atol=0):
            raise ValueError("time: expected a uniform grid of at least two points")
        key = (time.size, float(time[0]), float(time[-1]), int(substeps))
        if key in self._integrators:
            return self._integrators[key]
        N, h_out = time.size - 1, float(dt[0])
        h = h_out / substeps
        nx, n_p = self.x0.size, self.p0.size
        x, tk, p = ca.SX.sym("x", nx), ca.SX.sym("tk"), ca.SX.sym("p", n_p)
        xi = x
        for m in range(int(substeps)):
            t = tk + m * h
            ts = t + 0.5 * h
            k1 = self.rhs(t, ts, xi, p)
            k2 = self.rhs(t + 0.5 * h, ts, xi + 0.5 * h * k1, p)
            k3 = self.rhs(t + 0.5 * h, ts, xi + 0.5 * h * k2, p)
            k4 = self.rhs(t + h, ts, xi + h * k3, p)
            xi = xi + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        step = ca.Function("step", [x, tk, p], [xi])
        x0s, ps = ca.MX.sym("x0", nx), ca.MX.sym("p", n_p)
        T = ca.DM(time[:-1]).T
        Xs = step.mapaccum("steps", N)(x0s, T, ca.repmat(ps, 1, N))
        Xall = ca.horzcat(x0s, Xs)
        Tall = ca.DM(time).T
        TSall = Tall + 0.5 * h
        Pall = ca.repmat(ps, 1, N + 1)
        Yall = self.out.map(N + 1)(Tall, TSall, Xall, Pall)
        Call = self.checks.map(N + 1)(Tall, TSall, Xall, Pall)
        fn = self._function("sim", [x0s, ps], [Xall, Yall, Call], ["x0", "p"], ["X", "Y", "C"])
        self._integrators[key] = fn
        return fn

    def _function(self, name, ins, outs, in_names, out_names) -> ca.Function:
        # Through the system C compiler, or CasADi's virtual machine if that fails.
        if self.jit:
            try:
                return ca.Function(name, ins, outs, in_names, out_names, _jit_options())
            except RuntimeError as err:  # pragma: no cover - depends on the machine
                warnings.warn(
                    f"JIT compilation failed ({str(err).splitlines()[0][:80]}); "
                    f"using CasADi's virtual machine",
                    RuntimeWarning,
                    stacklevel=3,
                )
                self.jit = False
        return ca.Function(name, ins, outs, in_names, out_names)

    def summary_function(
        self, time: np.ndarray, reducer: ca.Function, n: int, substeps: int = 1, threads: int = 0
    ) -> ca.Function:
        """Runs reduced to a few numbers each: ``(x0, p) -> [reducer(Y); first_bad]``.

        ``x0`` (nx x n) and ``p`` (np x n) hold ``n`` runs side by side; each
        column of the result is ``reducer`` of the run's outputs and the first
        output index at which it failed a check (``len(time)`` if none), so
        that a batch moves a handful of numbers per run, not its trajectories.
        """
        key = ("summary", id(self.integrator(time, substeps)), id(reducer), n, threads)
        if key in self._integrators:
            return self._integrators[key]
        fn = self.integrator(time, substeps)
        N1 = np.asarray(time).size
        x0, p = ca.MX.sym("x0", self.x0.size), ca.MX.sym("p", self.p0.size)
        X, Y, C = fn(x0, p)
        bad = ca.sum1(self._failure_flags(N1)(X, C)) > 0
        k = ca.DM(np.arange(N1)).T
        first = ca.mmin(bad * k + (1 - bad) * N1)
        one = ca.Function("summary", [x0, p], [ca.vertcat(reducer(Y), first)])
        mapped = one.map(n, "thread", threads) if threads > 1 else one.map(n)
        self._integrators[key] = mapped
        return mapped

    def _failure_flags(self, n1: int) -> ca.Function:
        """``(X, C) -> F``: which check fails at which of ``n1`` output times.

        Row ``i`` of ``F`` flags check ``i`` of ``_check_rows`` where its
        expression is not positive or its signed measure changed sign since the
        previous output time (a fixed step that went over a singular
        configuration); the last row flags a state that is not finite.  Written
        so that NaN counts as a failure: comparisons with NaN are false.
        """
        key = ("failure_flags", n1)
        if key not in self._integrators:
            kind = self._row_kind
            X = ca.MX.sym("X", self.x0.size, n1)
            C = ca.MX.sym("C", kind.size, n1)
            nonfinite = ca.sum1(ca.logic_not(ca.fabs(X) < ca.inf)) > 0
            rows = []
            if (kind == 0).any():
                checks = C[np.flatnonzero(kind == 0).tolist(), :]
                signed = C[np.flatnonzero(kind == 1).tolist(), :]
                crossed = ca.horzcat(ca.MX(checks.shape[0], 1), signed[:, 1:] * signed[:, :-1] < 0)
                rows.append((ca.logic_not(checks > 0) + crossed) > 0)
            flags = ca.vertcat(*rows, nonfinite)
            self._integrators[key] = ca.Function("failure_flags", [X, C], [flags])
        return self._integrators[key]

    def batch_function(self, time: np.ndarray, n: int, substeps: int = 1, threads: int = 0):
        """The simulation of :meth:`integrator` mapped over ``n`` parameter sets.

        Inputs are ``x0`` (nx x n) and ``p`` (np x n); outputs stack the runs
        side by side.  ``threads`` > 1 evaluates the runs on that many threads.
        """
        fn = self.integrator(time, substeps)
        key = ("map", fn.name(), id(fn), n, threads)
        if key not in self._integrators:
            if threads > 1:
                self._integrators[key] = fn.map(n, "thread", threads)
            else:
                self._integrators[key] = fn.map(n)
        return self._integrators[key]

    def run(
        self,
        time: np.ndarray,
        *,
        x0: np.ndarray | None = None,
        p: np.ndarray | None = None,
        substeps: int = 1,
    ) -> tuple[np.ndarray, dict, dict]:
        """Simulate once; return ``(time, signals, states)`` as :func:`simulate_loop` does.

        Raises
        ------
        SimulationError
            If a block's check fails (e.g. a singular Jacobian); its ``partial``
            attribute holds the run up to the last good output time.
        """
        fn = self.integrator(time, substeps)
        x0 = self.x0 if x0 is None else np.asarray(x0, dtype=float)
        p = self.p0 if p is None else np.asarray(p, dtype=float)
        X, Y, C = buffered(fn)(x0, p)
        return self._unpack(np.asarray(time, dtype=float), X, Y, C, p)

    def _unpack(self, time, X, Y, C, p):
        signals = dict(zip(self.output_labels, Y, strict=True))
        states = dict(zip(self.state_labels, X, strict=True))
        failed = self.failure(time, X, C, p)
        if failed is not None:
            k, message = failed
            err = SimulationError(message)
            err.partial = (
                time[:k],
                {n: v[:k] for n, v in signals.items()},
                {n: v[:k] for n, v in states.items()},
            )
            raise err
        return time, signals, states

    def failure(self, time, X, C, p) -> tuple[int, str] | None:
        """First output index at which a check fails, and its message; else ``None``.

        The rule is :meth:`_failure_flags`, the one batches use inside CasADi.
        """
        (flags,) = buffered(self._failure_flags(time.size))(X, C)
        cols = flags.any(axis=0)
        if not cols.any():
            return None
        k = int(np.argmax(cols))
        which = np.flatnonzero(flags[:-1, k])
        if flags[-1, k] or which.size == 0:
            return k, (
                f"{self.name}: state not finite at t = {time[k]:.4f} s (the fixed step may be "
                f"too long for the loop's fastest mode: try more [simulation] substeps)"
            )
        w = np.zeros(self.fusion.nw)
        return k, self.fusion.check_message(int(which[0]), time[k], X[:, k], w, p)


def compile(loop: ct.InterconnectedSystem, *, jit: bool | None = None) -> CompiledLoop:
    """Fuse an interconnect of visctrl blocks into a compiled closed loop.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        A closed loop (no external inputs) of visctrl blocks, e.g. from
        :func:`visctrl.kinematic_loop` or wired by hand with ``control.interconnect``.
    jit : bool, optional
        Compile the integrators through the system C compiler (default: when
        one is found; otherwise CasADi's virtual machine, with a warning).

    Returns
    -------
    CompiledLoop

    Raises
    ------
    TypeError
        If a sub-system is not a visctrl block (named in the message).
    AlgebraicLoopError
        If feed-through signals form a loop (the systems are named).

    Examples
    --------
    >>> import visctrl
    >>> c = visctrl.compile(visctrl.kinematic_loop(), jit=False)
    >>> t, signals, states = c.run(visctrl.SimulationSpec(duration=0.01).time)
    >>> signals["xs[0]"].shape
    (11,)
    """
    return CompiledLoop(loop, jit=jit)
