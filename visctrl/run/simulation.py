"""Simulation of a scenario with :func:`control.input_output_response`.

The integration method may be chosen by the loop's stiffness
(``method = "auto"``, :func:`auto_method`): DOP853 where the loop's fastest
mode is slow against the output step, otherwise Radau on the fused loop with
its CasADi Jacobian (docs/backends.md, "Which back end and method").
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import os
import time as _time
from collections.abc import Mapping

import control as ct
import numpy as np

from ..backends.compiled import _array_arg
from ..backends.fused import FusedSystem, fuse
from ..backends.symbolic import AlgebraicLoopError
from ..blocks.block import SimulationError, initial_state, pinned_mode_time
from ..errors import ScenarioError
from ..errors import brief as _brief
from ..interrupts import watching
from ..loops import build_loop
from ..result import Result
from ..sampled.camera import (
    REJECTED,
    SAMPLED_INPUTS,
    camera_inputs,
    frame_arrivals,
    frame_counts,
    show_lost_frames,
)
from ..scenario.bounds import limit_hint, limits
from ..scenario.files import as_scenario
from ..scenario.sections import BACKENDS, METHODS
from ..scenario.spec import Scenario
from .batch import compiled_for, scenario_vectors, switch_times
from .metrics import compute_metrics

__all__ = [
    "EXPLICIT_METHOD",
    "IMPLICIT_METHOD",
    "STIFF_RATIO",
    "Result",
    "auto_method",
    "simulate",
    "simulate_loop",
    "switch_times_of",
    "frame_metrics",
]

#: Longest stretch integrated in one call (a failing one is integrated again
#: in halves, so that a failed run keeps its signals up to the failing step).
_CHUNK_S = 0.5

#: ``method = "auto"`` on a loop that is not stiff.
EXPLICIT_METHOD = "DOP853"
#: ``method = "auto"`` on a stiff loop (run on the fused loop, with its Jacobian).
IMPLICIT_METHOD = "Radau"
#: A loop is stiff when its fastest rate (1/s) times the output step exceeds this.
STIFF_RATIO = 1.0

_IMPLICIT = ("Radau", "BDF", "LSODA")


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

    Parameters
    ----------
    system : control.InputOutputSystem
        The loop (an interconnect or a fused system).
    dt : float
        The output step (s).

    Returns
    -------
    str
        ``'DOP853'`` or ``'Radau'``.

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
        (:func:`visctrl.backends.fused`).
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
    Result
        Output times reached, and signals and states by label (it unpacks as
        ``time, signals, states``).

    Raises
    ------
    SimulationError
        If a block leaves its domain; its ``partial`` attribute holds
        ``(time, signals, states)`` up to the last output time before the
        failure (within an output step of it)
        (:func:`simulate` makes it a :class:`Result`).

    Examples
    --------
    >>> import numpy as np
    >>> import visctrl
    >>> t, sig, _ = simulate_loop(visctrl.kinematic_loop(), np.linspace(0, 0.05, 51))
    >>> sig["xs[0]"].shape
    (51,)
    """
    time = _array_arg("time", time, None)
    if time.size < 2 or np.any(np.diff(time) <= 0):
        raise ValueError("time: expected increasing output times, at least two")
    if x0 is not None:
        x0 = _array_arg("x0", x0, loop.nstates, "states")
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    for key, value in (("rtol", rtol), ("atol", atol)):
        real = isinstance(value, numbers.Real) and not isinstance(value, bool)
        if not (real and math.isfinite(value) and value > 0):
            raise ValueError(f"{key}: expected a finite number > 0, got {value!r}")
    system, method, jac = _plan(loop, time, method)
    return Result(
        *_integrate(system, time, x0, method, jac, rtol, atol, progress), sysname=loop.name
    )


class _GaveUp(Exception):
    """The solver stopped inside a piece (its partial solution is kept)."""


def _integrate(loop, time, x0, method, jac, rtol, atol, progress, inputs=None):
    x = initial_state(loop) if x0 is None else np.asarray(x0, dtype=float)
    # A sampled loop steps from frame to frame: its laws switch at frames.
    sampled = loop.isdtime(strict=True)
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
                if sampled:
                    idx = np.searchsorted(time, seg - 1e-9 * (time[1] - time[0]))
                    U = 0 if inputs is None else inputs[:, idx]
                    resp = ct.input_output_response(loop, seg, U, x)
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
            except (SimulationError, RuntimeError):
                if seg.size <= 2:
                    keep_start(seg, keep, x)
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


def simulate(
    scenario: Scenario | str | os.PathLike,
    *,
    progress: bool = False,
    backend: str | None = None,
    inputs: dict | None = None,
) -> Result:
    """Run ``scenario`` and return its signals and metrics.

    Parameters
    ----------
    scenario : Scenario, str or path
        The problem, or the path of its TOML file (:func:`visctrl.load_scenario`);
        ``scenario.simulation`` gives horizon, step, tolerances, method and
        back end.
    progress : bool
        Show a progress bar (python-control and fused back ends).
    backend : {'control', 'fused', 'compiled'}, optional
        Override ``scenario.simulation.backend``: python-control on the
        interconnect (on the fused loop if ``method = "auto"`` finds it stiff),
        python-control on the fused loop (:func:`visctrl.backends.fused`), or the
        compiled fixed-step integrator.
    inputs : dict, optional
        A sampled loop's input signals by label (``noise[0]``, ``noise[1]``,
        ``drop[0]``), one value per frame, in place of those drawn from
        ``camera.seed`` (``visctrl.sampled.camera_inputs``).

    Raises
    ------
    TypeError
        If ``scenario`` is neither a Scenario nor a path, or ``inputs`` not a
        mapping of input labels to numbers.
    ValueError
        For an unknown ``backend``, input label or number of input values.
    ScenarioError
        For a file that is not a scenario, or a compiled run whose fastest mode
        needs more RK4 steps than ``limits().max_rk4_steps``.
    SimulationError
        If the run fails: a block leaves its domain, or a signal becomes NaN or
        infinite (a failure at t = 0 names the scenario key most likely
        responsible).  Its ``partial`` attribute is the :class:`Result` up to
        the failure, with the metrics of that stretch.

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
    scenario = as_scenario(scenario)
    if backend is not None:
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r:.60}")
        scenario = scenario.replace(simulation={"backend": backend})
    sim = scenario.simulation
    method = "frames" if scenario.camera.sampled else sim.method
    W = _sampled_inputs(scenario, inputs)
    start = _time.perf_counter()
    setup_s = 0.0
    try:
        if sim.backend == "compiled":
            if not scenario.camera.sampled:
                method = "RK4"
            compiled = compiled_for(scenario)
            setup_start = _time.perf_counter()
            compiled.prepare()  # compiling (or loading the cached object) is not the run
            setup_s = _time.perf_counter() - setup_start
            x0, p = scenario_vectors(compiled, scenario)
            substeps = _compiled_substeps(compiled, scenario, x0, p)
            start = _time.perf_counter()
            t, signals, states = compiled.run(
                sim.time,
                x0=x0,
                p=p,
                substeps=substeps,
                switch_times=switch_times(scenario),
                inputs=W,
            )
        else:
            loop = build_loop(scenario)
            if sim.backend == "fused":
                loop = fuse(loop)
            if W is not None:
                system, jac = loop, None
            else:
                system, method, jac = _plan(loop, sim.time, sim.method)
            t, signals, states = _integrate(
                system, sim.time, None, method, jac, sim.rtol, sim.atol, progress, W
            )
        _refuse_nonfinite(t, signals, states)
        show_lost_frames(signals)
    except KeyboardInterrupt as err:
        t, signals, states = _finite_part(*getattr(err, "partial", (np.zeros(0), {}, {})))
        show_lost_frames(signals)
        metrics = {}
        if t.size > 1:
            wall = _time.perf_counter() - start
            metrics = _metrics(t, signals, states, W, scenario, wall, method, setup_s)
        err.partial = Result(t, signals, states, metrics, scenario)
        raise
    except SimulationError as err:
        t, signals, states = _finite_part(*err.partial)
        show_lost_frames(signals)
        failure = err
        if t.size <= 1:
            culprit = _start_culprit(scenario)
            if culprit is not None:
                failure = SimulationError(f"{culprit} (the run stopped: {err})")
        metrics = {}
        if t.size > 1:
            wall = _time.perf_counter() - start
            metrics = _metrics(t, signals, states, W, scenario, wall, method, setup_s)
        failure.partial = Result(
            t, signals, states, metrics, scenario, success=False, message=str(failure)
        )
        if failure is err:
            raise
        raise failure from err
    wall = _time.perf_counter() - start
    metrics = _metrics(t, signals, states, W, scenario, wall, method, setup_s)
    return Result(t, signals, states, metrics, scenario)


def _sampled_inputs(scenario: Scenario, inputs) -> np.ndarray | None:
    """A sampled loop's input signals over its frames (``None`` for a continuous loop)."""
    if inputs is not None and not isinstance(inputs, Mapping):
        raise TypeError(
            f"inputs: expected a mapping of input labels ({', '.join(SAMPLED_INPUTS)}) to "
            f"one value a frame, got {type(inputs).__name__}"
        )
    if not scenario.camera.sampled:
        if inputs:
            raise ValueError("inputs: only a sampled loop (camera.frame_rate) takes input signals")
        return None

    frames = scenario.simulation.time.size
    W = camera_inputs(scenario.camera, frames)
    for key, value in (inputs or {}).items():
        if key not in SAMPLED_INPUTS:
            raise ValueError(f"inputs: {key!r} is not an input ({', '.join(SAMPLED_INPUTS)})")
        try:
            v = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError):
            raise TypeError(
                f"inputs: {key!r} needs numbers, one a frame, got {_brief(value)}"
            ) from None
        if v.size != frames:
            raise ValueError(f"inputs: {key!r} needs {frames} values (one a frame), got {v.size}")
        if key == "drop[0]" and not np.isin(v, (0.0, 1.0, REJECTED)).all():
            bad = v[~np.isin(v, (0.0, 1.0, REJECTED))][0]
            raise ValueError(
                f"inputs: 'drop[0]' is 0 (a frame arrived), 1 (lost) or {REJECTED:g} "
                f"(arrived unusable) a frame, got {bad:g}"
            )
        W[SAMPLED_INPUTS.index(key)] = v
    # A detection that failed (noise not finite) is a frame that arrived unusable:
    # drop = 2.  NaN itself cannot enter python-control, which interpolates its
    # inputs (0 * NaN) and multiplies them through its connection maps.
    failed = ~np.all(np.isfinite(W[:2]), axis=0)
    W[:2, failed] = 0.0
    W[2, failed & (W[2] <= 0.5)] = REJECTED
    return W


def frame_metrics(t, signals, states, W, scenario: Scenario) -> dict:
    """A sampled run's frames: how many, lost by the camera, refused by the identifier.

    ``frames_dropped`` counts the frames the camera lost (``drop = 1``) that
    the run would have received; ``frames_rejected`` the frames that arrived
    but could not be measured (``drop = 2``, a NaN from the detector), which
    the estimators skip; ``identifier_resets`` the windows restarted, where
    the identifier has them.
    """
    if W is None or t.size == 0:
        return {}
    k = t.size
    arrived, dropped = frame_arrivals(W[:, :k], scenario.camera.latency_frames)
    rejected = int(((signals["frame[0]"] < 0.5) & arrived).sum())
    resets = states.get("identifier_resets")
    resets = resets[-1] if resets is not None and len(resets) else None
    return frame_counts(k, dropped, rejected, resets)


def _metrics(t, signals, states, W, scenario, wall, method, setup_s) -> dict:
    m = compute_metrics(t, signals, scenario, wall_s=wall, backend=scenario.simulation.backend)
    m["method"] = method
    # Compiling the loop (or loading it from the cache) is not the run.
    m["setup_s"] = setup_s
    m.update(frame_metrics(t, signals, states, W, scenario))
    return m


def _compiled_substeps(compiled, scenario: Scenario, x0, p) -> int:
    """The compiled run's RK4 steps per output step, refused beyond ``max_rk4_steps`` in all."""
    sim = scenario.simulation
    time = sim.time
    if scenario.camera.sampled:  # frame by frame; the arm's sub-steps are in the frame map
        return 1
    substeps = sim.substeps
    if substeps is None:
        substeps = compiled.substeps_for(float(time[1] - time[0]), x0=x0, p=p)
    total = substeps * (time.size - 1)
    bound = limits().max_rk4_steps
    if total > bound:
        need = (
            f"the loop's fastest mode needs {substeps:.3g} RK4 steps per output step, "
            f"{total:.3g} in all, more than {bound:.3g}"
        )
        culprit = _start_culprit(scenario)
        if culprit is not None:
            raise ScenarioError(f"{culprit} ({need})")
        raise ScenarioError(
            f"simulation.substeps: {need}; lower the gains, or run backend 'control' (an "
            f"implicit method) ({limit_hint('max_rk4_steps')})"
        )
    return substeps


def _first_nonfinite(signals: dict, states: dict) -> tuple[int, str] | None:
    """``(index, name)`` of the first NaN or infinite value of a run, or None."""
    first = None
    for name, values in (*signals.items(), *states.items()):
        bad = np.flatnonzero(~np.isfinite(values))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name)
    return first


def _refuse_nonfinite(t, signals, states) -> None:
    found = _first_nonfinite(signals, states)
    if found is not None:
        k, name = found
        err = SimulationError(f"{name} became NaN or infinite at t = {t[k]:.4f} s (an overflow)")
        err.partial = (t, signals, states)
        raise err


def _finite_part(t, signals, states):
    """A failed run's partial signals, up to the first NaN or infinite value."""
    found = _first_nonfinite(signals, states)
    if found is None:
        return t, signals, states
    k = found[0]
    return t[:k], {n: v[:k] for n, v in signals.items()}, {n: v[:k] for n, v in states.items()}


#: Blocks of the scenario's loops, and the sections whose values they take.
_BLOCK_SECTIONS = {
    "reference": ("reference", "camera"),
    "camera": ("camera",),
    "identifier": ("identifier",),
    "controller": ("controller",),
    "joint_pd": ("robot",),
    "arm": ("arm", "robot"),
}

#: Values beyond this at t = 0 count as an overflow to come.
_HUGE = 1e150


def _start_culprit(scenario: Scenario) -> str | None:
    """Why a run fails at its start: the block whose values are not finite there, and the key.

    The loop is evaluated at t = 0 and its initial state; a block that starts
    from a huge state (beyond 1e150), or that is fed inputs below that but
    puts out, or changes at, NaN, infinite or huge values, is a source.  Of
    the sections whose values the sources take, the value furthest from its
    default (in orders of magnitude) is named.  None if every value at t = 0
    is finite.
    """
    try:
        loop = build_loop(scenario)
        sources = _start_sources(loop, scenario.simulation.time)
    except Exception:  # noqa: BLE001 - a diagnosis must not hide the failure it explains
        return None
    if not sources:
        return None
    sections = [sec for name, _ in sources for sec in _BLOCK_SECTIONS.get(name, ())]
    extreme = _most_extreme(scenario, sections) or _most_extreme(scenario, _BLOCK_SECTIONS)
    where = "; ".join(f"the {name} block's {what}" for name, what in sources)
    if extreme is None:
        return f"{loop.name}: at t = 0, {where}"
    key, value = extreme
    return f"{key}: at t = 0, {where}, with {key} = {value:.3g}"


def _start_sources(loop, time) -> list[tuple[str, str]]:
    """``(block name, what is not finite)`` of each block that fails at t = 0 on finite inputs."""
    x = initial_state(loop)
    t0 = float(time[0])
    first = _segments(time[:2], switch_times_of(loop))[0][0]
    systems = loop.syslist if isinstance(loop, ct.InterconnectedSystem) else [loop]
    offsets, si, ui, yi = [], 0, 0, 0
    for sys in systems:
        offsets.append((si, ui, yi))
        si, ui, yi = si + sys.nstates, ui + sys.ninputs, yi + sys.noutputs
    bad = lambda v: not np.all(np.abs(v) <= _HUGE)  # noqa: E731 - NaN is bad too
    found = []
    with pinned_mode_time(0.5 * (first[0] + first[-1])), np.errstate(all="ignore"):
        if isinstance(loop, ct.InterconnectedSystem):
            loop._update_params({})
            u = np.zeros(ui)
            y = np.zeros(yi)
            for _ in range(len(systems) + 1):  # the feed-through settles
                for sys, (s0, u0, y0) in zip(systems, offsets, strict=True):
                    y[y0 : y0 + sys.noutputs] = sys._out(
                        t0, x[s0 : s0 + sys.nstates], u[u0 : u0 + sys.ninputs]
                    )
                u = loop.connect_map @ y
        else:
            u = np.zeros(loop.ninputs)
        for sys, (s0, u0, _) in zip(systems, offsets, strict=True):
            ui_, xi_ = u[u0 : u0 + sys.ninputs], x[s0 : s0 + sys.nstates]
            what = []
            mask = ~(np.abs(xi_) <= _HUGE)
            if mask.any():
                names = [sys.state_labels[i] for i in np.flatnonzero(mask)]
                what.append(f"initial {_are(names)} {_show(xi_, mask)}")
            if bad(ui_):  # fed by a source
                if what:
                    found.append((sys.name, " and ".join(what)))
                continue
            yv = np.asarray(sys._out(t0, xi_, ui_), dtype=float)
            names = [sys.output_labels[i] for i in np.flatnonzero(~(np.abs(yv) <= _HUGE))]
            if names:
                what.append(f"output {_are(names)} {_show(yv, ~(np.abs(yv) <= _HUGE))}")
            if sys.nstates:
                try:
                    dx = np.asarray(sys._rhs(t0, xi_, ui_), dtype=float)
                except SimulationError as err:
                    what.append(f"check fails ({err})")
                else:
                    mask = ~(np.abs(dx) <= _HUGE)
                    names = [sys.state_labels[i] for i in np.flatnonzero(mask)]
                    if names:
                        what.append(f"rate of {_are(names)} {_show(dx, mask)}")
            if what:
                found.append((sys.name, " and ".join(what)))
    return found


def _are(names: list[str]) -> str:
    return f"{names[0]} is" if len(names) == 1 else f"{', '.join(names)} are"


def _show(values: np.ndarray, mask: np.ndarray) -> str:
    shown = sorted({f"{v:.3g}" for v in values[mask]})
    return "/".join(shown)


def _most_extreme(scenario: Scenario, sections) -> tuple[str, float] | None:
    """The value of ``sections`` furthest from the default scenario's, in orders of magnitude."""
    default = Scenario()
    best = None
    for section in dict.fromkeys(sections):
        ours, theirs = getattr(scenario, section), getattr(default, section)
        for f in dataclasses.fields(ours):
            value, ref = getattr(ours, f.name), getattr(theirs, f.name)
            values = value if isinstance(value, tuple) else (value,)
            refs = ref if isinstance(ref, tuple) else (ref,)
            for i, v in enumerate(values):
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    continue
                r = refs[i] if i < len(refs) and isinstance(refs[i], (int, float)) else 1.0
                if v == r:
                    continue
                score = abs(math.log10(max(abs(v), 1e-300)) - math.log10(max(abs(r), 1.0)))
                key = f"{section}.{f.name}" + (f"[{i}]" if isinstance(value, tuple) else "")
                if best is None or score > best[0]:
                    best = (score, key, float(v))
    return None if best is None else best[1:]
