"""The driver of a compiled loop: whole chunks of steps, their results where they are kept.

:class:`Drive` runs :meth:`visctrl.backends.CompiledLoop.drive`: it hands a
compiled chunk its start (state, signed measures, time, step, inputs,
parameters), takes back the chunk's states, outputs, measures and failures
whole, and looks at single steps only where a run failed.  A single run with
one step an output step has the chunk write its outputs and states straight
into the run's rows (:class:`Kept`).

CasADi's matrices are column-major: a chunk's ``(rows, runs x steps)``
result is a C-ordered ``(runs x steps, rows)`` array here, a step a row.
"""

from __future__ import annotations

import itertools
import math
import threading
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..blocks.block import buffered
from ..interrupts import check

if TYPE_CHECKING:
    from .compiled import CompiledLoop

__all__: list[str] = []  # the compiled back end's own


class Kept:
    """One run's outputs and states, an output time a row, as its chunks write them.

    ``count`` rows are complete.  ``X`` has a row more, for the state that the
    step after the last output time reaches (not kept).
    """

    def __init__(self, times: int, ny: int, nx: int):
        self.Y, self.X = np.empty((times, ny)), np.empty((times + 1, nx))
        self.count = 0


_LOCAL = threading.local()
_DRIVES = itertools.count()


class _Call:
    """One thread's CasADi buffer of a compiled chunk, its states and outputs written where asked.

    The buffer is kept with the arrays it points into.  Before each trigger
    the states and outputs point at the caller's arrays or back at the
    buffer's own, so that no trigger writes into an array that may have gone
    (that, or a trigger whose buffer has gone, crashes the interpreter).
    """

    def __init__(self, fn: ca.Function):
        self.fn = fn
        self.buffer, self.trigger = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.own = [np.zeros((fn.size2_out(i), fn.size1_out(i))) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            if a.size:
                self.buffer.set_arg(i, memoryview(a))
        self._views = [memoryview(r) for r in self.own]
        for i, v in enumerate(self._views):
            if self.own[i].size:
                self.buffer.set_res(i, v)
        self.pointed = False  # states and outputs into a caller's arrays
        self.quiet = True  # the input W is zero
        self.drive = -1  # the drive that set it up last
        self.P = None  # the bytes of the parameters it holds
        self.h = math.nan  # the step it holds

    def __call__(self, X=None, Y=None) -> tuple[np.ndarray, np.ndarray]:
        """Evaluate; the states and outputs (into ``X`` and ``Y`` where given)."""
        if X is not None:
            self.buffer.set_res(0, memoryview(X))
            self.buffer.set_res(2, memoryview(Y))
            self.pointed = True
        elif self.pointed:
            self.buffer.set_res(0, self._views[0])
            self.buffer.set_res(2, self._views[2])
            self.pointed = False
        self.trigger()
        return (self.own[0], self.own[2]) if X is None else (X, Y)


def _call(fn: ca.Function) -> _Call:
    """This thread's :class:`_Call` of ``fn`` (kept while ``fn`` lives)."""
    cache = getattr(_LOCAL, "calls", None)
    if cache is None:
        cache = _LOCAL.calls = {}
    entry = cache.get(id(fn))
    if entry is None or entry.fn is not fn:
        entry = cache[id(fn)] = _Call(fn)
    return entry


class Drive:
    """One drive of a compiled loop: ``n`` runs side by side, a chunk of steps a call.

    ``x`` and ``s`` hold each run's state and signed measures, a run a row,
    as the chunks take them.
    """

    def __init__(self, loop: CompiledLoop, time, X0, P, W, sink, kept=None):
        self.loop, self.time, self.X0, self.P, self.sink, self.kept = loop, time, X0, P, sink, kept
        self.n = n = X0.shape[1]
        self.W, self.quiet = W, W is None or not W.any()
        self.sizes = loop._sizes()
        self.calls: dict[int, _Call] = {}
        self.id = next(_DRIVES)
        self.bad_at = np.full(n, -1)  # first failing output index, -1 while good
        self.good = n  # runs still good
        self.P_bytes = P.tobytes()  # what a chunk's buffer is compared by, once a chunk
        self.why: list = [None] * n
        self.x = X0.T.copy()
        # No sign before the start: no crossing there.
        self.s = np.full((n, loop._run_step().size1_in(1)), np.nan)
        self.h_before = math.nan  # the step that led to the current state
        self.times = np.zeros(0)  # the current segment's steps' times

    def run(self, segments) -> tuple[np.ndarray, list]:
        """Every segment ``(first, end, sub-steps)`` in chunks; where each run got, and why."""
        dt = self.time[1] - self.time[0]
        for k_start, k_end, sub in segments:
            hs = dt / sub
            total, done = (k_end - k_start) * sub, 0
            if k_end == self.time.size - 1:
                # The last output time is the start of one step more, whose
                # end is not kept: its outputs, measures and checks are those
                # every other output time has.
                total += 1
            # The times of the segment's steps, as every run counts them.
            self.times = self.time[k_start] + hs * np.arange(total)
            while done < total and self.good:
                m = next(size for size in self.sizes if size <= total - done)
                self._chunk(k_start, sub, done, m, hs)
                done += m
                check()  # a batch's worker threads stop too
        N = self.time.size
        reached = np.where(self.bad_at < 0, N, self.bad_at)
        failures = [None if b < 0 else (int(b), self.why[r]) for r, b in enumerate(self.bad_at)]
        return reached, failures

    def _held(self, idx) -> np.ndarray:
        """The external inputs at output indices ``idx`` (or a slice), runs x steps x inputs.

        A chunk's inputs as map lays them out (a run's steps in a row, a
        step's inputs in a row); one row of runs where all runs share them.
        """
        W = self.W
        if W.ndim == 3:
            return W[:, :, idx].transpose(1, 2, 0)
        return W[:, idx].T[None]

    def _bind(self, m: int) -> _Call:
        call = self.calls.get(m)
        if call is None:
            call = self.calls[m] = _call(self.loop._mapped(m, self.n))
        if call.drive != self.id:
            if call.P != self.P_bytes:
                # Each run's parameters at each of its steps.
                call.args[5][:] = np.repeat(self.P.T, m, axis=0).ravel()
                call.P = self.P_bytes
            call.drive = self.id
        return call

    def _chunk(self, k_start: int, sub: int, done: int, m: int, hs: float) -> None:
        n, kept = self.n, self.kept
        k0 = k_start + done  # where the chunk's first step is, when steps are output steps
        call = self._bind(m)
        args = call.args
        args[0][:] = self.x.ravel()
        args[1][:] = self.s.ravel()
        args[2].reshape(n, m)[:] = self.times[done : done + m]
        if call.h != hs:
            args[3].fill(hs)
            call.h = hs
        if not (self.quiet and call.quiet):
            w = args[4].reshape(n, m, -1)
            if self.quiet:
                w.fill(0.0)
            else:
                # The output step of each internal step holds its input.
                idx = slice(k0, k0 + m) if sub == 1 else k_start + (done + np.arange(m)) // sub
                w[:] = self._held(idx)
            call.quiet = self.quiet
        x_in, s_in = self.x, self.s
        direct = kept is not None and self.sink is None and sub == 1
        if direct:
            kept.X[k0] = x_in[0]  # (a segment of several steps an output step may end here)
            X, Y = call(kept.X[k0 + 1 : k0 + 1 + m], kept.Y[k0 : k0 + m])
        else:
            X, Y = call()
        S, B = call.own[1], call.own[3]
        if np.count_nonzero(B):
            self._failed(B.reshape(n, m) > 0.5, x_in, s_in, X, S, k_start, sub, done, hs, m)
        if direct:
            kept.count = k0 + m
        elif kept is not None or self.sink is not None:
            steps = done + np.arange(m)
            pick = np.flatnonzero(steps % sub == 0)
            if pick.size:
                Xr = X.reshape(n, m, -1)
                # The states at the steps' starts: the chunk's own, then those it reached.
                Xs = np.concatenate([x_in[:, None, :], Xr[:, : m - 1]], axis=1)[:, pick]
                Ys = Y.reshape(n, m, -1)[:, pick]
                kout = k_start + steps[pick] // sub
                self._give(kout, Ys.transpose(2, 0, 1), Xs.transpose(2, 0, 1))
        # The states reached: the run's own rows, or copies of the buffer's.
        self.x = X[m - 1 :: m] if direct else X[m - 1 :: m].copy()
        self.s = S[m - 1 :: m].copy()
        self.h_before = hs

    def _give(self, kout: np.ndarray, Y: np.ndarray, X: np.ndarray) -> None:
        """Outputs (ny x n x m) and states at output indices ``kout`` to the sink or the rows."""
        if self.kept is not None:
            self.kept.Y[kout], self.kept.X[kout] = Y[:, 0, :].T, X[:, 0, :].T
            self.kept.count = int(kout[-1]) + 1
        if self.sink is not None:
            b = self.bad_at[:, None]
            self.sink(kout, Y, X, (b < 0) | (kout[None, :] < b))

    def _failed(self, B, x_in, s_in, X, S, k_start, sub, done, hs, m) -> None:
        """Where each good run first fails in a chunk (``B``: runs x steps), and why."""
        for r in np.flatnonzero((self.bad_at < 0) & B.any(axis=1)):
            j = int(np.argmax(B[r]))
            g = done + j  # the failing state: the start of the segment's step g
            self.bad_at[r] = k_start + -(-g // sub)  # the output times complete before it
            self.good -= 1
            x = x_in[r] if j == 0 else X[r * m + j - 1]
            before = s_in[r] if j == 0 else S[r * m + j - 1]
            k = k_start + g // sub
            if self.quiet:
                w = np.zeros(self.loop.fusion.nw)
            else:
                w = self._held([k])[r if self.W.ndim == 3 else 0, 0]
            h = hs if g else self.h_before
            self.why[r] = self._reason(self.times[g], h, hs, x, before, w, r)

    def _reason(self, t, h, h_next, x, before, w, r) -> str:
        """Why run ``r`` failed at the state ``x`` at ``t`` (``before``: its measures before)."""
        loop = self.loop
        probe = buffered(loop._mapped("probe", 1))
        _, c, s = (np.ravel(a) for a in probe(t, h_next, x, w, self.P[:, r]))
        crossed = s * before[: s.size] < 0
        return loop._reason(float(t), h, x.copy(), c, crossed, self.P[:, r], self.X0[:, r])
