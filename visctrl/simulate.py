"""Simulation of a scenario with :func:`control.input_output_response`.

The integration method may be chosen by the loop's stiffness
(``method = "auto"``, :func:`auto_method`): DOP853 where the loop's fastest
mode is slow against the output step, otherwise Radau on the fused loop with
its CasADi Jacobian (docs/backends.md, "Which back end and method").
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass, field

import control as ct
import numpy as np

from .block import SimulationError, initial_state, pinned_mode_time
from .fuse import FusedSystem, fuse
from .fusion import AlgebraicLoopError
from .loops import build_loop
from .metrics import compute_metrics
from .scenario import Scenario

__all__ = [
    "EXPLICIT_METHOD",
    "IMPLICIT_METHOD",
    "STIFF_RATIO",
    "Result",
    "auto_method",
    "simulate",
    "simulate_loop",
    "switch_times_of",
]

#: Longest stretch integrated in one call; bounds what a failed run loses.
_CHUNK_S = 0.5

#: ``method = "auto"`` on a loop that is not stiff.
EXPLICIT_METHOD = "DOP853"
#: ``method = "auto"`` on a stiff loop (run on the fused loop, with its Jacobian).
IMPLICIT_METHOD = "Radau"
#: A loop is stiff when its fastest rate (1/s) times the output step exceeds this.
STIFF_RATIO = 1.0

_IMPLICIT = ("Radau", "BDF", "LSODA")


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


def switch_times_of(system: ct.InputOutputSystem) -> list[float]:
    """Sorted times at which ``system`` switches law: a loop's blocks', or a fused system's.

    Sub-systems that are not visctrl blocks declare no switches; nested
    interconnects are searched too.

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


def _output_step(time: np.ndarray) -> float:
    return float(time[-1] - time[0]) / max(time.size - 1, 1)


def _fused(system: ct.InputOutputSystem) -> FusedSystem | None:
    """``system`` fused, or None where it cannot be (a sub-system that is not a block)."""
    if isinstance(system, FusedSystem):
        return system
    try:
        return fuse(system)
    except (TypeError, AlgebraicLoopError):
        return None


def _auto(fused: FusedSystem | None, dt: float) -> str:
    if fused is None:
        return EXPLICIT_METHOD
    try:
        rate = fused.fastest_rate()
    except np.linalg.LinAlgError:  # eigenvalues that do not converge: no verdict
        return EXPLICIT_METHOD
    return IMPLICIT_METHOD if rate * dt > STIFF_RATIO else EXPLICIT_METHOD


def auto_method(system: ct.InputOutputSystem, dt: float) -> str:
    """The method ``method = "auto"`` integrates ``system`` with, at output step ``dt``.

    The loop is stiff when its fastest mode (``rate``, the largest
    ``|eigenvalue|`` of the CasADi Jacobian at the initial state) is faster
    than the output step: ``rate * dt > STIFF_RATIO`` (1).  An explicit
    method's step is then held by stability below what the signals asked
    for need (DOP853 keeps ``h * rate`` below about 6), so the run takes
    :data:`IMPLICIT_METHOD` (Radau); otherwise :data:`EXPLICIT_METHOD`
    (DOP853).  A loop that cannot be fused (a sub-system that is not a visctrl
    block) takes DOP853.

    Examples
    --------
    >>> import visctrl
    >>> auto_method(visctrl.dynamic_loop(), 1e-3)  # fastest mode 254 1/s
    'DOP853'
    """
    return _auto(_fused(system), dt)


def _plan(system, time, method):
    """``(system to run, method, jac or None)`` for ``method`` (maybe ``"auto"``).

    ``"auto"`` on a stiff loop runs the fused loop (one evaluation and one
    Jacobian for the whole loop).  An implicit method named explicitly runs
    the system given, with the Jacobian of the same equations from its fusion
    (without one, solve_ivp would difference the right-hand side).
    """
    fused = _fused(system) if method == "auto" or method in _IMPLICIT else None
    if method == "auto":
        method = _auto(fused, _output_step(time))
        if method in _IMPLICIT:
            system = fused
    jac = fused.ivp_jacobian() if method in _IMPLICIT and fused is not None else None
    return system, method, jac


def simulate_loop(
    loop: ct.InputOutputSystem,
    time: np.ndarray,
    *,
    x0: np.ndarray | None = None,
    method: str = "auto",
    rtol: float = 1e-10,
    atol: float = 1e-10,
    progress: bool = False,
) -> tuple[np.ndarray, dict, dict]:
    """Integrate a loop of visctrl blocks over ``time`` with ``input_output_response``.

    The run is split at the blocks' switch times, and the switching clock is
    pinned inside each piece, so that no integrator stage straddles a change
    of law.  Outputs at a switch time follow the new law.  The inputs, if
    the loop has any, are zero.

    Parameters
    ----------
    loop : control.InputOutputSystem
        An interconnect (of visctrl blocks or not), or a fused loop
        (:func:`visctrl.fuse`).
    time : array_like
        Output times.
    x0 : array_like, optional
        Initial state (default: :func:`visctrl.initial_state`).
    method : str
        A ``scipy.integrate.solve_ivp`` method, or ``"auto"``
        (:func:`auto_method`: DOP853, or Radau on the fused loop when the loop
        is stiff).  Radau, BDF and LSODA get the loop's CasADi Jacobian
        wherever the loop can be fused.
    rtol, atol : float
        Tolerances of ``solve_ivp``.
    progress : bool
        Show a progress bar.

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

    Examples
    --------
    >>> import numpy as np
    >>> import visctrl
    >>> t, sig, _ = simulate_loop(visctrl.kinematic_loop(), np.linspace(0, 0.05, 51))
    >>> sig["xs[0]"].shape
    (51,)
    """
    time = np.asarray(time, dtype=float)
    system, method, jac = _plan(loop, time, method)
    return _integrate(system, time, x0, method, jac, rtol, atol, progress)


def _integrate(loop, time, x0, method, jac, rtol, atol, progress):
    x = initial_state(loop) if x0 is None else np.asarray(x0, dtype=float)
    pieces = _segments(time, switch_times_of(loop))
    kwargs = {"rtol": rtol, "atol": atol}
    if jac is not None:
        kwargs["jac"] = jac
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
                    loop, seg, 0, x, solve_ivp_method=method, solve_ivp_kwargs=kwargs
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
    return collect(len(ts))


def simulate(scenario: Scenario, *, progress: bool = False, backend: str | None = None) -> Result:
    """Run ``scenario`` and return its signals and metrics.

    Parameters
    ----------
    scenario : Scenario
        The problem; ``scenario.simulation`` gives horizon, step, tolerances,
        method and back end.
    progress : bool
        Show a progress bar (python-control and fused back ends).
    backend : {'control', 'fused', 'compiled'}, optional
        Override ``scenario.simulation.backend``: python-control on the
        interconnect (on the fused loop if ``method = "auto"`` finds it stiff),
        python-control on the fused loop (:func:`visctrl.fuse`), or the
        compiled fixed-step integrator.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.1, "rtol": 1e-8})
    >>> r = visctrl.simulate(s)
    >>> r.signals["xs[0]"].shape
    (101,)
    >>> r.metrics["method"]
    'DOP853'
    >>> f = visctrl.simulate(s, backend="fused")
    >>> bool(abs(f.signals["xs[0]"] - r.signals["xs[0]"]).max() < 1e-9)
    True
    """
    if backend is not None:
        scenario = scenario.replace(simulation={"backend": backend})
    sim = scenario.simulation
    method = sim.method
    start = _time.perf_counter()
    try:
        if sim.backend == "compiled":
            from .batch import compiled_for, scenario_vectors

            method = "RK4"
            compiled = compiled_for(scenario)
            compiled.prepare()  # compiling is not the run
            x0, p = scenario_vectors(compiled, scenario)
            start = _time.perf_counter()
            t, signals, states = compiled.run(sim.time, x0=x0, p=p, substeps=sim.substeps)
        else:
            loop = build_loop(scenario)
            if sim.backend == "fused":
                loop = fuse(loop)
            system, method, jac = _plan(loop, sim.time, sim.method)
            t, signals, states = _integrate(
                system, sim.time, None, method, jac, sim.rtol, sim.atol, progress
            )
    except SimulationError as err:
        t, signals, states = err.partial
        metrics = {}
        if t.size > 1:
            wall = _time.perf_counter() - start
            metrics = _metrics(t, signals, scenario, wall, method)
        err.partial = Result(t, signals, states, metrics, scenario)
        raise
    wall = _time.perf_counter() - start
    return Result(t, signals, states, _metrics(t, signals, scenario, wall, method), scenario)


def _metrics(t, signals, scenario, wall, method) -> dict:
    m = compute_metrics(t, signals, scenario, wall_s=wall, backend=scenario.simulation.backend)
    m["method"] = method
    return m
