"""The compiled back end: a loop's fused blocks integrated by fixed-step RK4 in CasADi.

:func:`compile` fuses an interconnect of visctrl blocks (:class:`visctrl.backends.Fusion`)
and compiles one object, once: chunks of RK4 steps through ``casadi``
``mapaccum`` (of :data:`CHUNK_STEPS` and of the powers of two below, built on
each other).  Everything that describes a run is a runtime input: the initial
state, the blocks' parameters, the steps' times and sizes.  A short Python
loop calls the chunks as often as the run needs (``visctrl.backends.driver``),
so the compiled code, its compile time and its memory are the same for 6 s and
for 3000 s, for one sub-step per output step and for a hundred, and for a
sampled loop whose arm takes ten RK4 sub-steps a frame and a thousand (a loop
in its frame map, :func:`visctrl.discretise`); only the outputs kept grow with
the run.  The same chunks, mapped, integrate a batch of runs side by side.

Every stage of a step evaluates the whole loop, estimates included (fourth
order whatever the blocks compute), with the switching clock ``ts`` fixed at
the step's midpoint: the switch times of the blocks fall on step boundaries
(the scenario checks it), so no step straddles a change of law.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import SimulationError
from ..errors import brief as _brief
from ..errors import user_stacklevel
from ..interrupts import watching
from ..result import Result
from ..scenario.bounds import MAX_FRAME_SUBSTEP, check_count
from . import jit
from .driver import Drive, Kept
from .symbolic import AlgebraicLoopError, Fusion

__all__ = ["CompiledLoop", "compile", "AlgebraicLoopError", "jit_available", "RK4_STABILITY"]

#: RK4's stability bound on the real axis (``|h lambda|``); sub-steps are
#: chosen so that the loop's fastest mode stays at :data:`_STEP_MARGIN` of it.
RK4_STABILITY = 2.785
_STEP_MARGIN = 0.7

#: Output steps after each switch time that take :data:`REFINE` times the sub-steps.
REFINE_STEPS = 16
REFINE = 8

#: RK4 steps per compiled chunk: large enough that the Python loop around it
#: costs nothing, small enough that a chunk of a batch stays in cache.
CHUNK_STEPS = 512


#: The fused expression repeats shared work (RK4's stages share the
#: trigonometry of the angles; a block evaluated at two sets of its inputs,
#: what does not depend on them): CasADi's common-subexpression elimination
#: keeps one of each.
_CSE = {"cse": True}


def _chunk_steps(period: float | None) -> int:
    """Steps of one compiled chunk: :data:`CHUNK_STEPS`, or frames of a sampled loop.

    A frame holds its blocks' RK4 sub-steps, each at most
    ``MAX_FRAME_SUBSTEP`` (1 ms), so a sampled loop's chunk spans about
    :data:`CHUNK_STEPS` of those (at least one frame).
    """
    if period is None:
        return CHUNK_STEPS
    return int(min(CHUNK_STEPS, max(1, math.ceil(CHUNK_STEPS * MAX_FRAME_SUBSTEP / period))))


def _chunk_sizes(steps: int) -> list[int]:
    """The chunk sizes a run takes, largest first: ``steps``, then the powers of two below it.

    Taken largest first, a run's steps are whole chunks and a sum of at most
    one of each smaller size, so a run computes no step it does not take.
    """
    return [steps] + [1 << i for i in reversed(range(steps.bit_length())) if 1 << i < steps]


def rk4_substeps(h, rate):
    """RK4 sub-steps over ``h`` that keep ``h_sub |lambda|`` within the margin of the bound.

    ``rate`` is the loop's fastest ``|lambda|`` (a number or an array); the
    count is a float array of ``ceil`` values, at least 0.
    """
    return np.ceil(h * np.asarray(rate, dtype=float) / (_STEP_MARGIN * RK4_STABILITY) - 1e-12)


def jit_available() -> bool:
    """Whether a system C compiler is found for compiled loops."""
    return jit.compiler() is not None


class CompiledLoop:
    """A loop of visctrl blocks fused and compiled for fixed-step RK4.

    Made by :func:`visctrl.compile`.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        An interconnect of visctrl blocks.
    jit : bool, optional
        Compile through the system C compiler (default: where one is found).

    Attributes
    ----------
    name : str
        Name of the interconnected system.
    fusion : visctrl.backends.Fusion
        The fused right-hand side, outputs and checks.
    block_names : tuple of str
        The blocks, in ``syslist`` order.
    input_labels, output_labels, state_labels : tuple of str
        The loop's external inputs (held over each output step), outputs and states.
    param_labels : tuple of str
        ``system.param`` for every runtime parameter.
    x0, p0 : ndarray
        Initial state and parameters the loop was built with.
    jit : bool
        Whether the chunk is compiled through the system C compiler.
    """

    def __init__(self, loop: ct.InterconnectedSystem, *, jit: bool | None = None):
        fusion = Fusion(loop, "compiled")
        self.fusion = fusion
        self.name = fusion.name
        self.blocks = fusion.blocks
        self.block_names = fusion.block_names
        self.input_labels = fusion.input_labels
        self.output_labels = fusion.output_labels
        self.state_labels = fusion.state_labels
        pairs = list(zip(fusion.block_names, fusion.blocks, strict=True))
        self.param_labels = tuple(f"{n}.{p}" for n, b in pairs for p in b.params)
        self._param_names = tuple(p for _, b in pairs for p in b.params)
        self.x0, self.p0 = fusion.x0, fusion.p0
        if jit is None:
            jit = jit_available()
            if not jit:
                warnings.warn(
                    "no C compiler found: compiled loops run in CasADi's virtual machine",
                    RuntimeWarning,
                    stacklevel=user_stacklevel(),
                )
        self.jit = bool(jit)
        self._functions: dict[tuple, ca.Function] = {}

    # ------------------------------------------------------------ the chunk
    def step_function(self) -> ca.Function:
        """``(x, t, h, w, wn, p) -> (x+, y+, c+, s+)``: one step, and the loop at its end.

        The step every run takes: RK4 over the fused right-hand side from
        ``t`` to ``t + h``, or for a sampled loop its blocks' map from one
        frame to the next (``h`` the frame period).  ``x`` is the state, ``p``
        the runtime parameters (``param_labels``), ``w`` the external input
        held over the step and ``wn`` the one in force at its end (where the
        outputs are taken: an input that feeds an output straight through must
        not lag a step).  ``y+`` are the outputs (``output_labels``), ``c+``
        the blocks' checks (positive where the model holds) and ``s+`` their
        signed measures (a change of sign is a crossing) at the step's end.
        A CasADi function of symbols, for a caller that builds on the step
        (``mapaccum`` over a grid of its own, derivatives in the parameters).

        Returns
        -------
        casadi.Function
        """
        f = self.fusion
        x, t, h = ca.SX.sym("x", f.nx), ca.SX.sym("t"), ca.SX.sym("h")
        w, wn, p = ca.SX.sym("w", f.nw), ca.SX.sym("wn", f.nw), ca.SX.sym("p", self.p0.size)
        if f.dt is not None:
            # A sampled loop: its blocks' own maps from one frame to the next
            # (the same maps python-control iterates), decided at the frame.
            xn, tn = f.rhs(t, t, x, w, p), t + h
            c, s = f.checks(tn, tn, xn, wn, p)
            y = f.out(tn, tn, xn, wn, p)
            return ca.Function("frame_step", [x, t, h, w, wn, p], [xn, y, c, s], _CSE)
        ts = t + 0.5 * h
        k1 = f.rhs(t, ts, x, w, p)
        k2 = f.rhs(t + 0.5 * h, ts, x + 0.5 * h * k1, w, p)
        k3 = f.rhs(t + 0.5 * h, ts, x + 0.5 * h * k2, w, p)
        k4 = f.rhs(t + h, ts, x + h * k3, w, p)
        xn = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        # The outputs at a step boundary follow the law of the step that starts there.
        tn, tsn = t + h, t + 1.5 * h
        c, s = f.checks(tn, tsn, xn, wn, p)
        y = f.out(tn, tsn, xn, wn, p)
        return ca.Function("rk4_step", [x, t, h, w, wn, p], [xn, y, c, s], _CSE)

    def _run_step(self) -> ca.Function:
        """``(x, s0, t, h, w, p) -> (x+, s, y, bad)``: one step, and the loop at its start.

        The step of :meth:`step_function`, but with the outputs ``y``, the
        signed measures ``s`` and whether the run fails at its start state
        (a check not positive, a signed measure whose sign differs from ``s0``,
        the one before, or a state that is not finite): the loop's signals at
        the step's start are those its first stage evaluates, so the outputs
        cost only their storing.  A run's output at a step boundary follows
        the law of the step that starts there, as :meth:`step_function`'s.
        """
        key = ("run_step",)
        if key not in self._functions:
            f = self.fusion
            x, t, h = ca.SX.sym("x", f.nx), ca.SX.sym("t"), ca.SX.sym("h")
            w, p = ca.SX.sym("w", f.nw), ca.SX.sym("p", self.p0.size)
            ts = t if f.dt is not None else t + 0.5 * h
            c, s = f.checks(t, ts, x, w, p)
            y = f.out(t, ts, x, w, p)
            if f.dt is not None:
                xn = f.rhs(t, t, x, w, p)
            else:
                k1 = f.rhs(t, ts, x, w, p)
                k2 = f.rhs(t + 0.5 * h, ts, x + 0.5 * h * k1, w, p)
                k3 = f.rhs(t + 0.5 * h, ts, x + 0.5 * h * k2, w, p)
                k4 = f.rhs(t + h, ts, x + h * k3, w, p)
                xn = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
            s = s if s.numel() else ca.SX(1)  # a measure that never changes sign
            s0 = ca.SX.sym("s0", s.numel())
            # A state that is not finite makes its sum so (an overflowing sum
            # of finite states is a run that diverged all the same).
            ok = ca.fabs(ca.sum1(x)) < ca.inf if f.nx else ca.SX(1)
            crossed = ca.SX(0)
            for i in range(c.numel()):
                ok = ca.logic_and(ok, c[i] > 0)
            for i in range(s.numel()):
                crossed = ca.logic_or(crossed, s[i] * s0[i] < 0)
            bad = ca.logic_or(ca.logic_not(ok), crossed)
            self._functions[key] = ca.Function(
                "run_step", [x, s0, t, h, w, p], [xn, s, y, bad], _CSE
            )
        return self._functions[key]

    def _chunk_functions(self) -> dict[int, ca.Function]:
        """``(x0, s0, T, H, W, P) -> (X, S, Y, B)``: :meth:`_run_step` over each size of steps.

        ``T``, ``H``, ``W`` and ``P`` have a column per step (its time, size,
        input and parameters); ``X`` holds the states after each step, ``S``,
        ``Y`` and ``B`` the signed measures, outputs and failures at each
        step's start.  The powers of two are built on each other, eight steps
        a level (the 512 steps of :data:`CHUNK_STEPS` are eight calls of the
        64, each eight of the 8, each eight steps), so that every size calls
        the one step's code through levels of a few calls each.  A level
        copies its calls' results out of its own work, a small part of a
        step; flatter levels save some of the copies at more compile time.
        """
        K = _chunk_steps(self.fusion.dt)
        fns = {1: self._run_step()}
        for m in _chunk_sizes(K)[::-1][1:]:
            # The largest level below m (a power of eight), m / it times; a
            # sampled loop's frames a chunk, not a power of two: its steps.
            base = 1 << (3 * ((m.bit_length() - 2) // 3)) if m & (m - 1) == 0 else 1
            fns[m] = fns[base].mapaccum(f"chunk{m}", m // base, 2)
        return fns

    def _compiled(self) -> dict:
        """The chunks of every size of :func:`_chunk_sizes` and the probe, compiled once.

        One object holds them all (the step's code once): a run takes whole
        chunks, then its remaining steps in chunks of powers of two, so that
        no step is computed that the run does not take.
        """
        key = ("compiled",)
        if key not in self._functions:
            chunks = self._chunk_functions()
            sizes = sorted(chunks, reverse=True)
            fns = [chunks[m] for m in sizes] + [self.probe_function()]
            if self.jit:
                # Through the system C compiler (and the private cache), or
                # CasADi's virtual machine if the compiler fails; an unsafe
                # cache folder and an interrupt are not failures of the
                # compiler, and go up.
                names = tuple(fn.name() for fn in fns[1:])
                got, self.jit = jit.compiled_or_virtual(
                    fns[0], extra=tuple(fns[1:]), load=names, flags=jit.LOOP_FLAGS, stacklevel=3
                )
                fns = list(got) if self.jit else fns
            self._functions[key] = {**dict(zip(sizes, fns[:-1], strict=True)), "probe": fns[-1]}
        return self._functions[key]

    def _chunk(self) -> ca.Function:
        """A batch's largest chunk (compiled where the loop is)."""
        return self._compiled()[_chunk_steps(self.fusion.dt)]

    def _sizes(self) -> list[int]:
        """The chunk sizes a run takes, largest first."""
        return [k for k in self._compiled() if k != "probe"]

    def probe_function(self) -> ca.Function:
        """``(t, h, x, w, p) -> (y, c, s)``: the loop's outputs, checks and measures at the start.

        The outputs, checks and signed measures of :meth:`step_function`, at
        the state ``x`` itself (the law in force over a first step ``h``);
        built once and kept.

        Returns
        -------
        casadi.Function
        """
        key = ("probe",)
        if key not in self._functions:
            f = self.fusion
            t, h, x = ca.SX.sym("t"), ca.SX.sym("h"), ca.SX.sym("x", f.nx)
            w, p = ca.SX.sym("w", f.nw), ca.SX.sym("p", self.p0.size)
            ts = t if f.dt is not None else t + 0.5 * h
            c, s = f.checks(t, ts, x, w, p)
            y = f.out(t, ts, x, w, p)
            self._functions[key] = ca.Function("probe", [t, h, x, w, p], [y, c, s], _CSE)
        return self._functions[key]

    def _mapped(self, which, n: int) -> ca.Function:
        """A compiled chunk (``which`` its steps) or the probe (``'probe'``) over ``n`` runs."""
        base = self._compiled()[which]
        if n == 1:
            return base
        key = (which, n)
        if key not in self._functions:
            self._functions[key] = base.map(n, "serial")
        return self._functions[key]

    def prepare(self) -> None:
        """Compile now (the first run would otherwise pay for it)."""
        self._compiled()

    # ------------------------------------------------------------- sub-steps
    def stable_step(self, x0=None, p=None) -> tuple[float, float]:
        """The largest fixed RK4 step for the loop's fastest mode at the start, and that mode.

        The step keeps ``h |lambda|`` within ``_STEP_MARGIN`` (0.7) of RK4's
        stability bound, as :meth:`substeps_for` does; ``|lambda|`` is the
        largest ``|eigenvalue|`` of the fused right-hand side's Jacobian at the
        start.  Given many runs as columns (``x0`` of ``nx x n``), the fastest
        of them sets both.

        Parameters
        ----------
        x0, p : ndarray, optional
            Initial states and parameters, a vector or a run a column
            (default: the loop's).

        Returns
        -------
        step : float
            The largest stable step (s); ``inf`` where the loop has no mode
            that moves, or steps frame by frame (a sampled loop).
        rate : float
            The fastest mode's ``|lambda|`` (1/s), 0 for a sampled loop.
        """
        if self.fusion.dt is not None:
            return math.inf, 0.0
        X0 = np.asarray(self.x0 if x0 is None else x0, dtype=float)
        P = np.asarray(self.p0 if p is None else p, dtype=float)
        n = X0.shape[1] if X0.ndim == 2 else P.shape[1] if P.ndim == 2 else 1
        X0, P = X0.reshape(self.x0.size, -1), P.reshape(self.p0.size, -1)
        X0 = np.repeat(X0, n, axis=1) if X0.shape[1] < n else X0
        P = np.repeat(P, n, axis=1) if P.shape[1] < n else P
        rate = max(float(self.fusion.fastest_rate(0.0, X0[:, i], None, P[:, i])) for i in range(n))
        return (_STEP_MARGIN * RK4_STABILITY / rate if rate > 0 else math.inf), rate

    def substeps_for(self, dt: float, *, x0=None, p=None, minimum: int = 1):
        """RK4 sub-steps per output step ``dt`` that keep the fastest mode stable.

        The fastest mode is the largest ``|eigenvalue|`` of CasADi's Jacobian of
        the fused right-hand side at the start; the step ``dt / substeps`` keeps
        ``h |lambda|`` within ``_STEP_MARGIN`` (0.7) of RK4's stability bound.
        Given many runs as columns (``x0`` of ``nx x n``), one count per run.

        Parameters
        ----------
        dt : float
            The output step (s).
        x0 : array_like, optional
            The initial state (default: the blocks'), or one column per run.
        p : array_like, optional
            The parameters (default: the loop's), or one column per run.
        minimum : int
            The fewest sub-steps to return.
        """
        if self.fusion.dt is not None:  # a sampled loop steps frame by frame
            many = x0 is not None and np.ndim(x0) == 2
            return np.ones(np.shape(x0)[1], dtype=np.int64) if many else 1
        rate = np.asarray(self.fusion.fastest_rate(0.0, self.x0 if x0 is None else x0, None, p))
        rate = np.where(np.isfinite(rate), rate, 0.0)
        need = rk4_substeps(dt, rate)
        # Beyond any sensible count (a gain of 1e300, say) without overflowing.
        need = np.maximum(np.minimum(need, 2.0**62), max(int(minimum), 1)).astype(np.int64)
        return int(need) if need.ndim == 0 else need

    # ---------------------------------------------------------------- driving
    def drive(
        self,
        time: np.ndarray,
        X0: np.ndarray,
        P: np.ndarray,
        *,
        substeps: int = 1,
        W: np.ndarray | None = None,
        sink: Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None] | None = None,
        switch_times=None,
    ) -> tuple[np.ndarray, list[tuple[int, str] | None]]:
        """Integrate ``n`` runs side by side over the uniform grid ``time``.

        Parameters
        ----------
        time : ndarray
            Output times, uniform, at least two.
        X0, P : ndarray
            Initial states (nx x n) and parameters (np x n), a run a column.
        substeps : int
            RK4 steps per output step.
        W : ndarray, optional
            External inputs (nw x len(time), or nw x n x len(time) for inputs
            of each run), each held over the output step that starts at its
            time; zero by default.
        switch_times : sequence of float, optional
            Where the runs' laws switch (the identifier's ``t0`` and
            ``t0 + delta``, which are runtime parameters): the steps after them
            are refined.  Default: the switch times the loop was built with.
        sink : callable, optional
            Called as ``sink(index, Y, X, ok)`` with output indices (m,), the
            outputs (ny x n x m) and states (nx x n x m) there, and whether each
            run was still good there (n x m), once a chunk of steps.

        Returns
        -------
        reached : ndarray of int
            For each run, the number of output times it completed (``len(time)``
            if it finished).
        failures : list
            For each run, ``None`` or ``(k, message)``: the first output index
            it failed at and why.
        """
        return self._drive(time, X0, P, substeps, W, sink, switch_times)

    def _drive(self, time, X0, P, substeps, W, sink, switch_times, kept=None):
        """:meth:`drive`, or with ``kept`` (a ``Kept``) one run written straight into it."""
        time = np.asarray(time, dtype=float)
        dt = _uniform_step(time)
        if substeps < 1 or int(substeps) != substeps:
            raise ValueError(f"substeps: must be a positive integer, got {substeps}")
        S = int(substeps)
        # Refused before the first step, rather than run for days.
        check_count("substeps", S * (time.size - 1), "max_rk4_steps", "RK4 steps in all")
        period = self.fusion.dt
        if period is not None and (S != 1 or not abs(dt - period) <= 1e-9 * abs(period)):
            raise ValueError(
                f"time: {self.name!r} is sampled every {period:g} s; its grid must step by "
                f"that, once (got a step of {dt:g} s and {S} sub-steps)"
            )
        X0, P = np.asarray(X0, dtype=float), np.asarray(P, dtype=float)
        n = X0.shape[1] if X0.ndim == 2 else P.shape[1] if P.ndim == 2 else 1
        X0, P = X0.reshape(self.x0.size, n), P.reshape(self.p0.size, n)
        W = None if W is None else np.asarray(W, dtype=float)
        drive = Drive(self, time, X0, P, W, sink, kept)
        return drive.run(self._segments(time, S, switch_times))

    def _segments(self, time: np.ndarray, substeps: int, switch_times=None) -> list:
        """``(first, last, substeps)`` output-step ranges of a run.

        Just after a block's switch time (an estimate that starts from a few
        milliseconds of data, say) the loop's derivatives scale with the
        inverse of the time since the switch, and so does RK4's error constant;
        :data:`REFINE_STEPS` output steps there take :data:`REFINE` times the
        sub-steps.  A fixed number of refined steps keeps the method's order.
        """
        n = time.size - 1
        dt = time[1] - time[0]
        fine = np.zeros(n, dtype=bool)
        if self.fusion.dt is not None:  # frames are exact maps: nothing to refine
            return [(0, n, 1)]
        for ts in self.fusion.switch_times if switch_times is None else switch_times:
            k = int(round((ts - time[0]) / dt))
            if 0 <= k < n:
                fine[k : k + REFINE_STEPS] = True
        edges = np.flatnonzero(np.diff(fine)) + 1
        bounds = np.concatenate([[0], edges, [n]])
        segments = [
            (int(a), int(b), substeps * (REFINE if fine[a] else 1))
            for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        ]
        return segments

    def _reason(self, t, h, x, c, crossed, p, x0) -> str:
        """Why a run stopped at ``t``: divergence of the fixed step, or a block's check.

        A run whose step is beyond RK4's stability bound for the loop's fastest
        mode at the start diverges, and the singular configuration its runaway
        state runs into is not the cause.
        """
        f = self.fusion
        w = np.zeros(f.nw)
        with np.errstate(over="ignore", invalid="ignore"):
            # (Finite states whose sum overflows: a run diverged all the same.)
            diverged = not math.isfinite(float(np.sum(x)))
        if f.dt is not None and diverged:
            return (
                f"{self.name}: the sampled loop diverged at t = {t:.4f} s (a state is not finite)"
            )
        rate = 0.0 if f.dt is not None else f.fastest_rate(0.0, x0, w, p)
        started = not np.array_equal(x, x0)  # a check that fails at the start is no step's fault
        if diverged or (started and h * rate > RK4_STABILITY):
            return (
                f"{self.name}: the fixed-step RK4 diverged at t = {t:.4f} s (step {h:.3g} s; "
                f"the loop's fastest mode at the start is {rate:.3g} 1/s, h |lambda| = "
                f"{h * rate:.3g}, stable below {RK4_STABILITY}): raise [simulation] substeps "
                f"or use the python-control back end"
            )
        if not (c > 0).all():
            row = int(np.flatnonzero(~(c > 0))[0])
            return f.check_message(row, t, x, w, p)
        row = int(np.flatnonzero(crossed)[0])
        b, _ = f.check_rows[row]
        return (
            f"{f.blocks[b].name}: crossed a singular configuration between t = {t - h:.4f} "
            f"and {t:.4f} s (the sign of det J changed within one fixed step)"
        )

    def run(
        self,
        time: np.ndarray,
        *,
        x0: np.ndarray | None = None,
        p: np.ndarray | None = None,
        substeps: int | None = None,
        inputs: np.ndarray | None = None,
        switch_times=None,
    ) -> Result:
        """Simulate once: a :class:`visctrl.Result` (``time, signals, states = c.run(T)``).

        Parameters
        ----------
        time : ndarray
            Uniform output times.
        x0, p : ndarray, optional
            Initial state and parameters (default: the loop's); ``p`` also as
            a mapping of the parameters to change by name (:meth:`parameters`).
        substeps : int, optional
            RK4 steps per output step (default: :meth:`substeps_for`).
        inputs : ndarray, optional
            The loop's external inputs at the output times (nw x len(time)),
            held over each output step; zero by default.
        switch_times : sequence of float, optional
            As in :meth:`drive`.

        Raises
        ------
        SimulationError
            If a block's check fails (a singular Jacobian, say) or the fixed
            step diverges; its ``partial`` attribute holds the run up to the
            last good output time.
        """
        time = _array_arg("time", time, None)
        x0 = self.x0 if x0 is None else _array_arg("x0", x0, self.x0.size, "states")
        if isinstance(p, Mapping):
            p = self.parameters(p)
        p = self.p0 if p is None else _array_arg("p", p, self.p0.size, "parameters")
        if inputs is not None:
            inputs = _real_array("inputs", inputs)
            shape = (self.fusion.nw, time.size)
            if inputs.shape != shape:
                raise ValueError(
                    f"inputs: expected shape {shape} (the loop's inputs by the output times), "
                    f"got {inputs.shape}"
                )
        if substeps is None:
            substeps = self.substeps_for(_uniform_step(time), x0=x0, p=p)
        kept = Kept(time.size, len(self.output_labels), x0.size)
        try:
            with watching():
                _, failures = self._drive(
                    time, x0[:, None], p[:, None], substeps, inputs, None, switch_times, kept
                )
        except KeyboardInterrupt as err:  # an interrupted run keeps what it had
            err.partial = self._partial(time, kept, kept.count)
            raise
        if failures[0] is not None:
            k, message = failures[0]
            err = SimulationError(message)
            err.partial = self._partial(time, kept, k)
            raise err
        # The rows the chunks wrote, kept as they are: a signal a row, strided.
        Y, X = kept.Y.T, kept.X[: time.size].T
        return Result._of_rows(time, self.output_labels, Y, self.state_labels, X, sysname=self.name)

    def parameters(self, values: Mapping[str, float]) -> np.ndarray:
        """The loop's parameters (``p0``) with ``values`` set by name.

        A name is a label (``controller.k1_0``, one of ``param_labels``), or
        a block's own name for it (``k1_0``), which sets it in every block
        that has it, as python-control's ``params=`` does in an interconnect.

        Parameters
        ----------
        values : mapping of str to float
            The parameters to set.

        Returns
        -------
        ndarray
            The parameter vector, for :meth:`run` (and a batch's columns).

        Raises
        ------
        ValueError
            Naming a name the loop has no parameter by, or a value that is
            not finite.
        TypeError
            Naming a value that is not a real number.
        """
        p = np.array(self.p0, dtype=float)
        for key, value in values.items():
            hits = [
                i
                for i, (label, name) in enumerate(
                    zip(self.param_labels, self._param_names, strict=True)
                )
                if key in (label, name)
            ]
            if not hits:
                raise ValueError(f"p: the loop has no parameter {key!r} (see param_labels)")
            try:
                v = float(value)
            except (TypeError, ValueError):
                raise TypeError(
                    f"p[{key!r}]: expected a real number, got {_brief(value)}"
                ) from None
            if not math.isfinite(v):
                raise ValueError(f"p[{key!r}]: must be finite, got {v!r}")
            p[hits] = v
        return p

    def _partial(self, time, kept, k: int) -> tuple:
        """``(time, signals, states)`` of a run's first ``k`` output times."""
        return (
            time[:k],
            dict(zip(self.output_labels, kept.Y[:k].T, strict=True)),
            dict(zip(self.state_labels, kept.X[:k].T, strict=True)),
        )


def _real_array(name: str, value) -> np.ndarray:
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected an array of real numbers, got {_brief(value)}") from None
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: expected finite values, got NaN or infinity")
    return out


def _array_arg(name: str, value, size: int | None, what: str = "") -> np.ndarray:
    out = _real_array(name, value)
    if out.ndim != 1 or (size is not None and out.size != size):
        expected = "a 1-D array" if size is None else f"{size} values (the loop's {what})"
        raise ValueError(f"{name}: expected {expected}, got shape {out.shape}")
    return out


def _uniform_step(time: np.ndarray) -> float:
    dt = np.diff(time)
    # (NaN fails the comparison.)
    if time.size < 2 or not dt[0] > 0 or not (np.abs(dt - dt[0]) <= 1e-9 * dt[0]).all():
        raise ValueError("time: expected a uniform increasing grid of at least two points")
    return float(dt[0])


def compile(loop: ct.InterconnectedSystem, *, jit: bool | None = None) -> CompiledLoop:
    """Fuse an interconnect of visctrl blocks into a compiled closed loop.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        A loop of visctrl blocks, e.g. from :func:`visctrl.kinematic_loop` or
        wired by hand with ``control.interconnect``.  Its external inputs, if
        any, are given to :meth:`CompiledLoop.run` as signals (zero by default).
    jit : bool, optional
        Compile through the system C compiler (default: when one is found;
        otherwise CasADi's virtual machine, with a warning).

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
