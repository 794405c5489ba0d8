"""Simulation of a scenario with :func:`control.input_output_response`."""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .block import SimulationError, initial_state, pinned_mode_time
from .loops import build_loop, switch_times
from .metrics import compute_metrics
from .scenario import Scenario

__all__ = ["Result", "simulate", "simulate_loop"]

#: Longest stretch integrated in one call; bounds what a failed run loses.
_CHUNK_S = 0.5


@dataclass
class Result:
    """Outcome of a run.

    Attributes
    ----------
    time : ndarray
        Output times (s).
    signals : dict of str to ndarray
        Every output signal by its name (``'xs[0]'``, ``'q[1]'``, ...).
    states : dict of str to ndarray
        Every state by its interconnect label (``'controller_int_err_0'``, ...).
    metrics : dict
        The figures written to ``metrics.json``.
    scenario : Scenario
        The scenario that was run.
    """

    time: np.ndarray
    signals: dict[str, np.ndarray]
    states: dict[str, np.ndarray]
    metrics: dict = field(default_factory=dict)
    scenario: Scenario | None = None


def _segments(grid: np.ndarray, switches: list[float]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Split the output grid at switch times and chunk boundaries.

    Returns ``(times, keep)`` per piece: the piece's evaluation times (both
    ends included) and which of them are output times to keep.  A switch time
    within rounding of a grid point is moved onto it; one between grid points
    becomes an extra piece boundary that is not put out.  Each boundary is kept
    from the later piece, so outputs at a switch follow the new law.
    """
    tol = 1e-9 * max(1.0, abs(grid[-1]))

    def snap(t):
        k = int(np.argmin(np.abs(grid - t)))
        return grid[k] if abs(grid[k] - t) <= tol else t

    cuts = {grid[0], grid[-1]}
    cuts.update(snap(s) for s in switches if grid[0] + tol < s < grid[-1] - tol)
    edge = grid[0] + _CHUNK_S
    while edge < grid[-1] - tol:
        cuts.add(snap(grid[int(np.argmin(np.abs(grid - edge)))]))
        edge += _CHUNK_S
    cuts = sorted(cuts)
    pieces = []
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        inner = grid[(grid > a + tol) & (grid < b - tol)]
        times = np.concatenate([[a], inner, [b]])
        keep = np.ones(times.size, dtype=bool)
        keep[0] = bool(np.any(np.abs(grid - a) <= tol))
        keep[-1] = i == len(cuts) - 2
        pieces.append((times, keep))
    return pieces


def simulate_loop(
    loop: ct.InterconnectedSystem,
    time: np.ndarray,
    *,
    x0: np.ndarray | None = None,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float = 1e-10,
    progress: bool = False,
) -> tuple[np.ndarray, dict, dict]:
    """Integrate a loop of visctrl blocks over ``time`` with ``input_output_response``.

    The run is split at the blocks' switch times, and the switching clock is
    pinned inside each piece, so that no integrator stage straddles a change
    of law.  Outputs at a switch time follow the new law.

    Returns
    -------
    time, signals, states
        Output times reached, and signals and states by label.

    Raises
    ------
    SimulationError
        If a block leaves its domain; its ``partial`` attribute holds
        ``(time, signals, states)`` up to the last completed piece
        (:func:`simulate` makes it a :class:`Result`).
    """
    x = initial_state(loop) if x0 is None else np.asarray(x0, dtype=float)
    pieces = _segments(np.asarray(time, dtype=float), switch_times(loop))
    ts, ys, xs = [], [], []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=float(time[-1] - time[0]), unit="s", desc=loop.name, leave=False)

    def collect(n):
        if not ts:
            return np.zeros(0), {}, {}
        t = np.concatenate(ts[:n])
        y = np.concatenate(ys[:n], axis=1)
        s = np.concatenate(xs[:n], axis=1)
        return (
            t,
            dict(zip(loop.output_labels, y, strict=True)),
            dict(zip(loop.state_labels, s, strict=True)),
        )

    try:
        for seg, keep in pieces:
            with pinned_mode_time(0.5 * (seg[0] + seg[-1])):
                resp = ct.input_output_response(
                    loop,
                    seg,
                    0,
                    x,
                    solve_ivp_method=method,
                    solve_ivp_kwargs={"rtol": rtol, "atol": atol},
                )
            ts.append(resp.time[keep])
            ys.append(np.atleast_2d(resp.outputs)[:, keep])
            xs.append(np.atleast_2d(resp.states)[:, keep])
            x = np.atleast_2d(resp.states)[:, -1]
            if bar is not None:
                bar.update(float(seg[-1] - seg[0]))
    except SimulationError as err:
        err.partial = collect(len(ts))
        raise
    except RuntimeError as err:
        # python-control's own failures (a solver that gives up, or NaN that its
        # fixed-point iteration reads as an algebraic loop) end the run too.
        done = collect(len(ts))
        reached = done[0][-1] if done[0].size else float(time[0])
        reason = str(err)
        if "algebraic loop" in reason:
            reason = "a signal became NaN or infinite"
        failure = SimulationError(
            f"{loop.name}: the integration failed after t = {reached:.4f} s ({reason})"
        )
        failure.partial = done
        raise failure from None
    finally:
        if bar is not None:
            bar.close()
    return collect(len(ts))


def simulate(scenario: Scenario, *, progress: bool = False, backend: str | None = None) -> Result:
    """Run ``scenario`` and return its signals and metrics.

    Parameters
    ----------
    scenario : Scenario
        The problem; ``scenario.simulation`` gives horizon, step, tolerances
        and back end.
    progress : bool
        Show a progress bar (python-control back end).
    backend : {'control', 'compiled'}, optional
        Override ``scenario.simulation.backend``.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.1, "rtol": 1e-8})
    >>> r = visctrl.simulate(s)
    >>> r.signals["xs[0]"].shape
    (101,)
    """
    if backend is not None:
        scenario = scenario.replace(simulation={"backend": backend})
    sim = scenario.simulation
    start = _time.perf_counter()
    try:
        if sim.backend == "compiled":
            from .batch import compiled_for, scenario_vectors

            compiled = compiled_for(scenario)
            compiled.integrator(sim.time, sim.substeps)  # compiling is not the run
            x0, p = scenario_vectors(compiled, scenario)
            start = _time.perf_counter()
            t, signals, states = compiled.run(sim.time, x0=x0, p=p, substeps=sim.substeps)
        else:
            t, signals, states = simulate_loop(
                build_loop(scenario),
                sim.time,
                method=sim.method,
                rtol=sim.rtol,
                atol=sim.atol,
                progress=progress,
            )
    except SimulationError as err:
        t, signals, states = err.partial
        metrics = {}
        if t.size > 1:
            wall = _time.perf_counter() - start
            metrics = compute_metrics(t, signals, scenario, wall_s=wall, backend=sim.backend)
        err.partial = Result(t, signals, states, metrics, scenario)
        raise
    wall = _time.perf_counter() - start
    metrics = compute_metrics(t, signals, scenario, wall_s=wall, backend=sim.backend)
    return Result(t, signals, states, metrics, scenario)
