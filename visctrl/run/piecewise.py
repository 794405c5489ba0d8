"""A loop integrated piece by piece: between its blocks' switch times, in chunks.

No integrator stage straddles a change of law: the run is cut at every
switch time and every :data:`_CHUNK_S`, each piece is integrated with the
switching clock pinned inside it, and a piece whose right-hand side fails is
integrated again in halves, so that a failed run keeps its signals up to the
failing output step (docs/backends.md).

Each piece is :func:`control.input_output_response` of the system, or, for a
fused loop run directly (``backend = "fused"``), ``scipy.integrate.solve_ivp``
of its right-hand side with the inputs known in advance (``_direct``):
the same solver and equations, without python-control's handling of the
inputs at every call.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import control as ct
import numpy as np
import scipy.integrate

from ..backends.fused import FusedSystem
from ..blocks.block import SimulationError, initial_state, pinned_mode_time
from ..interrupts import watching

__all__ = ["switch_times_of"]

#: Longest stretch integrated in one call (a failing one is integrated again
#: in halves, so that a failed run keeps its signals up to the failing step).
_CHUNK_S = 0.5


def _segments(grid: np.ndarray, switches: list[float]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split the output grid at switch times and chunk boundaries.

    Returns ``(times, keep)`` per piece: the piece's evaluation times (both
    ends included) and which of them are output times to keep.  A switch time
    within rounding of a grid point is moved onto it; one between grid points
    becomes an extra piece boundary that is not put out.  Each boundary is kept
    from the later piece, so outputs at a switch follow the new law.  The
    chunk boundaries, every :data:`_CHUNK_S` from the start, are moved onto
    their nearest grid points.  Linear in the grid's length (the grid sorted).
    """
    grid = np.asarray(grid, dtype=float)
    n = grid.size
    if n < 2:
        return []
    start, stop = float(grid[0]), float(grid[-1])
    tol = 1e-9 * max(1.0, abs(stop))
    cut = np.zeros(n, dtype=bool)
    cut[[0, -1]] = True
    # Chunk edges start + k C (k = 1 .. last, each < stop - tol): a grid point
    # is cut where an edge falls in its cell of nearest points, (lo, hi].
    last = math.floor((stop - tol - start) / _CHUNK_S)
    while last >= 1 and start + last * _CHUNK_S >= stop - tol:
        last -= 1
    if last >= 1:
        mid = 0.5 * (grid[:-1] + grid[1:])
        lo = np.concatenate([[-np.inf], mid])
        hi = np.concatenate([mid, [np.inf]])
        with np.errstate(invalid="ignore"):
            first_k = np.maximum(np.floor((lo - start) / _CHUNK_S) + 1, 1)
            last_k = np.minimum(np.floor((hi - start) / _CHUNK_S), last)
        cut |= first_k <= last_k
    # Switches: onto the nearest grid point within tol, else extra boundaries.
    extra = []
    for s in switches:
        if not start + tol < s < stop - tol:
            continue
        j = int(np.searchsorted(grid, s))
        k = j if j < n and (j == 0 or grid[j] - s < s - grid[j - 1]) else j - 1
        if abs(grid[k] - s) <= tol:
            cut[k] = True
        else:
            extra.append(float(s))
    extra = np.unique(extra)
    bounds = np.concatenate([grid[cut], extra])
    on_grid = np.concatenate([np.ones(int(cut.sum()), dtype=bool), np.zeros(extra.size, bool)])
    order = np.argsort(bounds, kind="stable")
    bounds, on_grid = bounds[order], on_grid[order]
    # The grid points strictly inside each piece: first[i]:after[i].
    first = np.searchsorted(grid, bounds[:-1] + tol, side="right")
    after = np.maximum(np.searchsorted(grid, bounds[1:] - tol, side="left"), first)
    pieces = []
    for i in range(bounds.size - 1):
        times = np.concatenate(
            [bounds[i : i + 1], grid[first[i] : after[i]], bounds[i + 1 : i + 2]]
        )
        keep = np.ones(times.size, dtype=bool)
        keep[0] = on_grid[i]
        keep[-1] = i == bounds.size - 2
        pieces.append((times, keep))
    return pieces


def switch_times_of(system: ct.InputOutputSystem) -> list[float]:
    """Sorted times at which ``system`` switches law: a loop's blocks', or a fused system's.

    Sub-systems that are not visctrl blocks declare no switches; nested
    interconnects are searched too.

    Parameters
    ----------
    system : control.InputOutputSystem
        A visctrl block, a loop of them (``control.interconnect``), or a
        fused loop (:func:`~visctrl.fuse`).

    Returns
    -------
    list of float
        The switch times (s), each once.

    Examples
    --------
    >>> import visctrl
    >>> loop = visctrl.kinematic_loop()
    >>> switch_times_of(loop) == switch_times_of(visctrl.fuse(loop)) == [0.0, 0.003]
    True
    """
    found: set[float] = set()
    stack = [system]
    while stack:
        sys = stack.pop()
        if isinstance(sys, ct.InterconnectedSystem):
            stack.extend(sys.syslist)
            continue
        block = getattr(sys, "visctrl_block", None)
        if block is not None:
            found.update(block.switch_times)
    return sorted(found)


class _GaveUp(Exception):
    """The solver stopped inside a piece (its partial solution is kept)."""


class _Piece(NamedTuple):
    """A piece's run as :func:`_direct` gives it: what ``input_output_response`` returns."""

    time: np.ndarray
    outputs: np.ndarray
    states: np.ndarray
    success: bool
    message: str | None


def _direct(ev, seg: np.ndarray, x: np.ndarray, mode: float, method, kwargs, W) -> _Piece:
    """One piece of a fused loop, its right-hand side handed to ``solve_ivp`` itself.

    ``ev`` is the fused system's evaluator; ``W`` a sampled loop's inputs at
    ``seg`` (None for a continuous loop, whose inputs are zero).  It steps and
    fails as ``input_output_response`` does: a sampled loop's next state is
    taken at every time of the piece, the last included, and a solver that
    gives up returns what it reached.
    """
    ev.start(mode)
    if W is not None:
        X = np.empty((x.size, seg.size))
        for k, t in enumerate(seg):
            X[:, k] = x
            x = ev.step(t, x, W[:, k])
        return _Piece(seg, ev.outputs(seg, X, W), X, True, None)
    sol = scipy.integrate.solve_ivp(
        ev.rhs, (seg[0], seg[-1]), x, method=method, t_eval=seg, **kwargs
    )
    message = None if sol.success else f"solve_ivp failed: {sol.message}"
    return _Piece(sol.t, ev.outputs(sol.t, sol.y), sol.y, bool(sol.success), message)


def _integrate(loop, time, x0, method, jac, rtol, atol, progress, inputs=None, direct=False):
    """``(time, signals, states)`` of ``loop`` over ``time``, piece by piece.

    ``direct``: a fused loop is run by :func:`_direct` rather than by
    ``input_output_response`` (a loop that is not fused is run as usual).
    """
    x = initial_state(loop) if x0 is None else np.asarray(x0, dtype=float)
    # A sampled loop steps from frame to frame: its laws switch at frames.
    sampled = loop.isdtime(strict=True)
    ev = None
    if direct and isinstance(loop, FusedSystem) and loop.nstates:
        ev = loop._evaluator()
    pieces = _segments(time, [] if sampled else switch_times_of(loop))
    kwargs = {"rtol": rtol, "atol": atol}
    if jac is not None:
        kwargs["jac"] = jac
    ts, ys, xs = [], [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=float(time[-1] - time[0]), unit="s", desc=loop.name, leave=False)

    def collect():
        if not ts:
            return np.zeros(0), {}, {}
        t = np.concatenate(ts)
        y = np.concatenate(ys, axis=1)
        s = np.concatenate(xs, axis=1)
        return (
            t,
            dict(zip(loop.output_labels, y, strict=True)),
            dict(zip(loop.state_labels, s, strict=True)),
        )

    def keep_start(seg, keep, x):
        # A step that fails at once: its first output, from the state reached.
        if not keep[0]:
            return
        try:
            y = np.asarray(loop.output(seg[0], x, np.zeros(loop.ninputs)), dtype=float)
        except (SimulationError, RuntimeError, ValueError, FloatingPointError):
            return
        if np.all(np.isfinite(y)):
            ts.append(seg[:1])
            ys.append(y.reshape(-1, 1))
            xs.append(np.asarray(x, dtype=float).reshape(-1, 1))

    def advance(seg, keep, x, mode):
        """Integrate one piece from ``x``; return the state at its end.

        Where the right-hand side raises (a block's check, or NaN), the piece
        is integrated again in halves, down to the output step that fails, so
        that the signals are kept up to it; where the solver gives up, its
        partial solution is kept.
        """
        with pinned_mode_time(mode):
            try:
                U = None
                if sampled:
                    idx = np.searchsorted(time, seg - 1e-9 * (time[1] - time[0]))
                    U = np.zeros((loop.ninputs, seg.size)) if inputs is None else inputs[:, idx]
                if ev is not None:
                    resp = _direct(ev, seg, x, mode, method, kwargs, U)
                elif sampled:
                    resp = ct.input_output_response(loop, seg, 0 if inputs is None else U, x)
                else:
                    resp = ct.input_output_response(
                        loop,
                        seg,
                        0,
                        x,
                        solve_ivp_method=method,
                        solve_ivp_kwargs=kwargs,
                        ignore_errors=True,
                    )
            except (SimulationError, RuntimeError, ValueError) as err:
                # SciPy's implicit solvers refuse a Jacobian with infs or NaNs
                # (asarray_chkfinite): the state ran away, as a RuntimeError would say.
                nonfinite = isinstance(err, ValueError) and "infs or NaNs" in str(err)
                if isinstance(err, ValueError) and not nonfinite:
                    raise
                if seg.size <= 2:
                    keep_start(seg, keep, x)
                    if nonfinite:
                        raise RuntimeError("a signal became NaN or infinite") from err
                    raise
                resp = None
        if resp is None:
            m = seg.size // 2
            head = keep[: m + 1].copy()
            head[-1] = False  # kept from the second half
            x = advance(seg[: m + 1], head, x, mode)
            return advance(seg[m:], keep[m:], x, mode)
        reached = resp.time.size
        k = keep[:reached]
        states = np.atleast_2d(resp.states)
        ts.append(resp.time[k])
        ys.append(np.atleast_2d(resp.outputs)[:, k])
        xs.append(states[:, k])
        if not resp.success:
            raise _GaveUp(resp.message or "the solver stopped")
        return states[:, -1]

    try:
        with watching():
            for seg, keep in pieces:
                x = advance(seg, keep, x, 0.5 * (seg[0] + seg[-1]))
                if bar is not None:
                    bar.update(float(seg[-1] - seg[0]))
    except (SimulationError, KeyboardInterrupt) as err:
        err.partial = collect()  # an interrupted run keeps what it had too
        raise
    except (RuntimeError, _GaveUp) as err:
        # python-control's own failures (a solver that gives up, or NaN that its
        # fixed-point iteration reads as an algebraic loop) end the run too.
        done = collect()
        reached = done[0][-1] if done[0].size else float(time[0])
        reason = " ".join(str(err).split())
        if "algebraic loop" in reason or "NaN or infinite" in reason:
            reason = "a signal became NaN or infinite"
        failure = SimulationError(
            f"{loop.name}: the integration failed after t = {reached:.4f} s ({reason})"
        )
        failure.partial = done
        raise failure from None
    finally:
        if bar is not None:
            bar.close()
    return collect()
