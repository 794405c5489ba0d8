"""Many runs of one compiled loop: scenarios to runtime inputs, and ``casadi`` ``map`` batches."""

from __future__ import annotations

import contextlib
import os
import threading
import time as _time
import warnings
from collections import deque
from collections.abc import Iterable, Mapping, Sized
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from dataclasses import dataclass
from itertools import islice

import numpy as np

from ..backends.compiled import CompiledLoop, compile, jit_available
from ..blocks.block import block_of
from ..errors import ScenarioError, user_stacklevel
from ..loops import build_loop, frame_substeps, loop_values
from ..registry.entries import forget, on_change
from ..sampled.camera import camera_inputs, frame_arrivals, frame_counts, show_lost_frames
from ..sampled.rotated import rotated_stages
from ..scenario.bounds import (
    MAX_FRAME_SUBSTEP,
    check_count,
    held_substeps,
    limits,
    limits_read_once,
)
from ..scenario.spec import Scenario
from .metrics import Reductions, metrics_from_values

__all__ = ["BatchRun", "compiled_for", "scenario_vectors", "run_batch", "default_threads"]

_CACHE: dict[tuple, CompiledLoop] = {}
_DEFINITIONS: dict[tuple, dict[str, str]] = {}


@on_change
def _forget(kind: str, name: str) -> None:
    # Compiled loops are cached by the scenario's structure, which holds the
    # law's and the form's names: a name registered again with another
    # definition must be compiled again.  Dropping more than needed only
    # costs a compilation.
    forget(_CACHE, name)
    forget(_DEFINITIONS, name)


def default_threads() -> int:
    """Threads a batch uses by default: every core this process may run on."""
    # The cores the process is pinned to (taskset, a container's cpuset), not the machine's.
    cores = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
    return max(1, len(cores) if cores else os.cpu_count() or 1)


@dataclass
class BatchRun:
    """One run of a batch.

    Attributes
    ----------
    index : int
        Position in the batch.
    scenario : Scenario or None
        The run's scenario (``None`` for raw parameter vectors or a bad one).
    metrics : dict or None
        As in ``metrics.json``; ``None`` if the run failed before it started.
    error : str or None
        Why the run failed (a bad parameter set, a singular Jacobian, ...).
    signals : dict or None
        Signals by name, when the batch keeps them.
    """

    index: int
    scenario: Scenario | None
    metrics: dict | None
    error: str | None = None
    signals: dict | None = None

    @property
    def ok(self) -> bool:
        """The run completed."""
        return self.error is None


#: RK4 sub-steps a frame beyond which a sampled loop is warned of: every frame
#: integrates the arm over that many, so the run's time grows with them (the
#: compiled code does not: they are a loop in it).
STIFF_SUBSTEPS = 50


def compiled_for(scenario: Scenario, *, jit: bool | None = None) -> CompiledLoop:
    """The compiled loop of ``scenario``'s structure, built once per process.

    Scenarios of equal :meth:`~visctrl.Scenario.structure` (and, sampled, equal
    sub-steps a frame) share the loop; their numbers are its runtime values
    (:func:`scenario_vectors`).

    Parameters
    ----------
    scenario : Scenario
        The scenario whose loop (:func:`~visctrl.build_loop`) is compiled.
    jit : bool, optional
        Compile through the system C compiler (default: where one is found),
        as :func:`~visctrl.compile`; loops compiled either way are kept apart.

    Returns
    -------
    CompiledLoop
        The loop, kept for the rest of the process.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper()
    >>> compiled_for(s) is compiled_for(s.replace(camera={"theta_deg": 90.0}))
    True
    """
    # A sampled loop's arm takes its RK4 sub-steps inside each frame map.
    sub = frame_substeps(scenario) if scenario.camera.sampled else None
    key = (scenario.structure(), jit, sub)
    if key not in _CACHE:
        if sub is not None and sub > STIFF_SUBSTEPS:
            warnings.warn(
                _substeps_warning(scenario, sub), RuntimeWarning, stacklevel=user_stacklevel()
            )
        # Compiled to C, a frame's trigonometry is cheaper rotated than called.
        on = jit is not False and sub is not None and jit_available()
        with rotated_stages() if on else contextlib.nullcontext():
            loop = build_loop(scenario)
        compiled = compile(loop, jit=jit)
        compiled.structure = scenario.structure()
        compiled.frame_substeps = sub
        _CACHE[key] = compiled
    return _CACHE[key]


def _substeps_warning(scenario: Scenario, sub: int) -> str:
    """What many RK4 sub-steps a frame cost, and what set them (scenario, joint loop, frame)."""
    T = scenario.camera.frame_period
    alone = held_substeps(T, "camera.frame_rate")
    if scenario.simulation.substeps is not None:
        why, advice = "simulation.substeps", "give fewer for a faster run"
    elif sub > alone:
        why = (
            f"its joint loop is stiff against the links' inertia; sub-steps of at most "
            f"{MAX_FRAME_SUBSTEP:g} s would be {alone}"
        )
        advice = "lower robot.kp and robot.kv, or raise the frame rate, for fewer"
    else:
        why = f"sub-steps of at most {MAX_FRAME_SUBSTEP:g} s over a frame of {T:g} s"
        advice = "raise the frame rate for fewer"
    return (
        f"camera.frame_rate: the arm needs {sub} RK4 sub-steps a frame at "
        f"{scenario.camera.frame_rate:g} Hz ({why}): every frame integrates the arm over "
        f"that many, on every back end, so the run's time grows with them; {advice}"
    )


def scenario_vectors(compiled: CompiledLoop, scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Initial state and runtime parameters of ``scenario`` for ``compiled``.

    Parameters
    ----------
    compiled : CompiledLoop
        From :func:`compiled_for`, or :func:`~visctrl.compile` of a loop whose
        blocks are defined as ``build_loop(scenario)`` defines them.
    scenario : Scenario
        The run's scenario.

    Returns
    -------
    x0 : numpy.ndarray
        The loop's initial state, block by block.
    p : numpy.ndarray
        The loop's runtime parameters, block by block.

    Raises
    ------
    ScenarioError
        If ``scenario`` does not have the compiled loop's structure.
    """
    structure = getattr(compiled, "structure", None)
    if structure is not None and structure != scenario.structure():
        raise ScenarioError(
            "scenario: its structure (arm, shape, frame, law, form, model) differs from "
            "the compiled loop's"
        )
    values = loop_values(scenario)
    if set(values) != set(compiled.block_names):
        raise ScenarioError(
            f"scenario: its blocks {sorted(values)} are not the compiled loop's "
            f"{sorted(compiled.block_names)}"
        )
    if structure is None:
        # A loop from visctrl.compile (by hand, or the user's own blocks): its
        # blocks' definitions must be those the scenario builds, or the run
        # would take this scenario's numbers into other equations.
        ours = dict(zip(compiled.block_names, (b.digest for b in compiled.blocks), strict=True))
        theirs = _definitions(scenario)
        differ = [n for n in compiled.block_names if ours[n] != theirs[n]]
        if differ:
            raise ScenarioError(
                f"scenario: its {', '.join(differ)} {'is' if len(differ) == 1 else 'are'} "
                "defined otherwise than the compiled loop's (another arm, path shape, frame, "
                "law, form or model, or a sampled arm's sub-steps); compile its own loop, or "
                "pass (x0, p) pairs"
            )
    x0 = np.concatenate([values[n][1] for n in compiled.block_names])
    p = np.concatenate([values[n][0] for n in compiled.block_names])
    if x0.size != compiled.x0.size or p.size != compiled.p0.size:
        raise ScenarioError("scenario: its sizes do not match the compiled loop")
    return x0, p


def _definitions(scenario: Scenario) -> dict[str, str]:
    """Each block's :attr:`~visctrl.blocks.Block.digest` in ``build_loop(scenario)``, by name."""
    # As compiled_for keys its loops: a sampled arm holds its sub-steps a frame.
    key = (scenario.structure(), frame_substeps(scenario) if scenario.camera.sampled else None)
    if key not in _DEFINITIONS:
        loop = build_loop(scenario)
        _DEFINITIONS[key] = {s.name: block_of(s).digest for s in loop.syslist}
    return _DEFINITIONS[key]


def _resolve(
    compiled, item, base, time, grids: set
) -> tuple[Scenario | None, np.ndarray, np.ndarray]:
    """A batch item as ``(scenario or None, x0, p)``.

    ``grids`` holds the ``simulation`` sections already found on the batch's
    time grid.
    """
    if isinstance(item, Mapping):
        if base is None:
            raise ScenarioError("params: overrides need the base scenario (base=)")
        item = base.replace(**item)
    if isinstance(item, Scenario):
        sim = item.simulation
        if sim not in grids:  # most runs of a batch share one: its grid is built once
            grid = sim.time
            if grid.shape != time.shape or not np.allclose(grid, time, rtol=0, atol=1e-12):
                raise ScenarioError("simulation: duration and dt differ from the batch's time grid")
            grids.add(sim)
        item.require_step_grid()
        sub = getattr(compiled, "frame_substeps", None)
        if sub is not None and frame_substeps(item) != sub:
            raise ScenarioError(
                f"simulation.substeps: this run's arm needs {frame_substeps(item)} RK4 steps a "
                f"frame, the compiled loop takes {sub}; give simulation.substeps"
            )
        return (item, *scenario_vectors(compiled, item))
    x0, p = item
    x0, p = np.asarray(x0, dtype=float), np.asarray(p, dtype=float)
    if x0.shape != compiled.x0.shape or p.shape != compiled.p0.shape:
        raise ScenarioError(
            f"params: expected x0 of {compiled.x0.size} and p of {compiled.p0.size} values"
        )
    return None, x0, p


def run_batch(
    compiled: CompiledLoop,
    params_list: Iterable,
    *,
    base: Scenario | None = None,
    time: np.ndarray | None = None,
    substeps: int | None = None,
    threads: int | None = None,
    chunk: int = 32,
    progress: bool = False,
    keep_signals: bool = False,
    on_chunk=None,
    collect: bool = True,
) -> list[BatchRun]:
    """Evaluate many parameter sets of one compiled loop with ``casadi`` ``map``.

    ``params_list`` is read ``chunk`` items at a time, as the runs go: it may be
    a generator, and with ``collect=False`` memory does not grow with the
    number of runs.  It is read one chunk ahead: while the threads integrate
    a chunk, the calling thread makes the next one ready (its scenarios, their
    vectors), queues it and reports the chunk before, so that its per-run
    work overlaps the runs; at most three chunks are held at a time.

    Parameters
    ----------
    compiled : CompiledLoop
        From :func:`visctrl.compile` or ``visctrl.run.compiled_for``.
    params_list : iterable
        Each item a :class:`Scenario` of the loop's structure, a mapping of
        section overrides of ``base`` (``{"camera": {"theta_deg": 90}}``), or a
        pair ``(x0, p)`` of raw vectors (a sampled loop runs those without
        noise or lost frames; a scenario draws its own from ``camera.seed``).
        Its length, if it has one, sizes the progress bar.
    base : Scenario, optional
        The scenario that overrides apply to.
    time : ndarray, optional
        Output times (default: those of ``base``, else of the first scenario of
        the first chunk).
    substeps : int, optional
        RK4 steps per output step (default: from the same scenario, else
        chosen per run by :meth:`CompiledLoop.substeps_for`).
    threads : int, optional
        Threads of the ``map`` (default: every core).
    chunk : int
        Parameter sets read and evaluated per ``map`` call; bounds memory.
    progress : bool
        Show a progress bar.
    keep_signals : bool
        Keep each run's signals (memory grows with the batch).
    on_chunk : callable, optional
        Called after each chunk with its finished :class:`BatchRun` (the
        parameter sets it refused included), in index order, so that a caller
        can write them out as they come.
    collect : bool
        Keep and return every run (the default); if false, only ``on_chunk``
        sees them and an empty list is returned.

    Returns
    -------
    list of BatchRun
        In the order of ``params_list``.  A bad parameter set or a failed run is
        reported with its reason; the others complete.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.05})
    >>> cases = ({"camera": {"theta_deg": th}} for th in (0.0, 90.0, 180.0))
    >>> compiled = visctrl.compile(visctrl.build_loop(s))
    >>> [r.ok for r in run_batch(compiled, cases, base=s, chunk=2)]
    [True, True, True]
    """
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise ValueError(f"chunk: must be an int >= 1, got {chunk!r}")
    check_count("chunk", chunk, "max_batch", "runs in one call")
    total = len(params_list) if isinstance(params_list, Sized) else None
    items = _handing_over(params_list)
    part = list(islice(items, chunk))
    first = base or next((i for i in part if isinstance(i, Scenario)), None)
    if time is None:
        if first is None:
            raise ValueError("time: required when no scenario gives it")
        time = first.simulation.time
    if compiled.fusion.dt is not None:
        substeps = 1  # a sampled loop steps frame by frame (its arm's sub-steps are built in)
    elif substeps is None and first is not None:
        substeps = first.simulation.substeps
    threads = default_threads() if threads is None else int(threads)
    time = np.asarray(time, dtype=float)
    runs: list[BatchRun] = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="run", desc=compiled.name)

    def finish(done_chunk: _Chunk) -> None:
        done = done_chunk.result()
        if collect:
            runs.extend(done)
        if on_chunk is not None:
            on_chunk(done)
        if bar is not None:
            bar.update(done_chunk.size)

    # One chunk ahead: while the threads integrate a chunk (the compiled code
    # releases the interpreter), this thread resolves the next one and queues
    # it, and reports the one before, so that the threads do not wait on it.
    pool = ThreadPoolExecutor(max(1, threads), thread_name_prefix="visctrl-batch")
    stop = threading.Event()
    ahead: deque[_Chunk] = deque()
    grids: set = set()
    offset = 0
    try:
        while part or ahead:
            if part:
                queued = _Chunk(len(part), pool, stop)
                ahead.append(queued)
                ready = []
                with limits_read_once():  # a chunk's scenarios, checked against one reading
                    for i, item in enumerate(_handing_over(part), offset):
                        try:
                            ready.append((i, *_resolve(compiled, item, base, time, grids)))
                        except (ScenarioError, ValueError, TypeError) as err:
                            queued.refused.append(BatchRun(i, None, None, str(err)))
                if ready:
                    queued.start(compiled, ready, time, substeps, threads, keep_signals)
                offset += len(part)
                part = list(islice(items, chunk))
            if len(ahead) > 1 or (ahead and not part):
                finish(ahead[0])  # left in ahead until done, to be stopped with the rest
                ahead.popleft()
    except BaseException:
        # An interrupt, or one share's error: the shares queued are not started,
        # and those running end at their next chunk of steps rather than at their last.
        stop.set()
        for queued in ahead:
            queued.cancel()
        raise
    finally:
        pool.shutdown(wait=False, cancel_futures=True)
        if bar is not None:
            bar.close()
    return runs


def _handing_over(items: Iterable):
    """``items``, the interpreter handed to the batch's threads after each one.

    Reading a run, making its scenario and its vectors hold the interpreter,
    which a worker back from its compiled steps waits for: for up to the
    interpreter's switch interval (5 ms), its core idle, if this thread does
    not let it go.  Let go between runs, a worker waits for one run's work at
    most, and this thread's work overlaps the runs.
    """
    for item in items:
        yield item
        _time.sleep(0)  # a call that lets the interpreter go


#: Seconds a batch stopped early waits for its running shares to reach their
#: next chunk of steps and see the stop (they take milliseconds).
STOP_WAIT_S = 10.0


class _Chunk:
    """A chunk of a batch on its way: its refused runs, and its shares, queued or running.

    The runs of a chunk are grouped by their sub-steps (and switch times) so
    that each is as it would be alone; each group is split between
    ``threads`` shares, each integrating its runs side by side through its own
    buffers on a thread of the batch's pool.  This measured faster than
    CasADi's own thread ``map`` of the compiled function, which ran slower
    than one thread.
    """

    def __init__(self, size: int, pool: ThreadPoolExecutor, stop: threading.Event):
        self.size, self.pool, self.stop = size, pool, stop
        self.refused: list[BatchRun] = []
        self.jobs: list = []

    def start(self, compiled, part, time, substeps, threads, keep_signals) -> None:
        """Queue the shares of the resolved runs ``part`` on the pool."""
        groups: dict[tuple, list] = {}
        dt = float(time[1] - time[0])
        bound = limits().max_rk4_steps
        if substeps is None:
            X0 = np.column_stack([x for _, _, x, _ in part])
            P = np.column_stack([q for _, _, _, q in part])
            subs = compiled.substeps_for(dt, x0=X0, p=P).tolist()
        else:
            subs = [substeps] * len(part)
        for item, sub in zip(part, subs, strict=True):
            index, scenario, x0, p = item
            if sub * (time.size - 1) > bound:
                self.refused.append(
                    BatchRun(
                        index,
                        scenario,
                        None,
                        f"simulation.substeps: the loop's fastest mode needs {sub:.3g} RK4 "
                        f"steps per output step, more than limits.max_rk4_steps = {bound:.3g} "
                        "in all",
                    )
                )
                continue
            # A sampled loop's frames are exact maps with nothing to refine: its
            # runs group by sub-steps alone.
            switches = None if compiled.fusion.dt is not None else switch_times(scenario)
            groups.setdefault((sub, switches), []).append(item)
        for (sub, switches), items in groups.items():
            k = max(1, min(threads, len(items)))
            args = (compiled, time, sub, switches, keep_signals)
            for i in range(k):
                self.jobs.append(self.pool.submit(_run_group, items[i::k], *args, stop=self.stop))

    def result(self) -> list[BatchRun]:
        """The chunk's runs in index order, once its shares are done (a share's error raises)."""
        pending = set(self.jobs)
        while pending:  # woken at least once a second, so that an interrupt lands
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_EXCEPTION)
            for job in done:
                job.result(timeout=0)  # done: a share that raised raises here, first
        out = list(self.refused)
        for job in self.jobs:
            out += job.result(timeout=0)  # every share is done
        return sorted(out, key=lambda r: r.index)

    def cancel(self) -> None:
        """Drop the shares not started; give those running :data:`STOP_WAIT_S` to stop."""
        running = [job for job in self.jobs if not job.cancel()]
        if running:
            wait(running, timeout=STOP_WAIT_S)


def switch_times(scenario: Scenario | None) -> tuple[float, ...] | None:
    """Where ``scenario``'s laws switch: the identifier's ``t0`` and ``t0 + delta``,
    and the camera's jumps (the times its blocks declare).

    They are runtime parameters of a compiled loop, which refines the steps
    after them; ``None`` (raw vectors) means the times the loop was built with.
    """
    if scenario is None:
        return None
    idn = scenario.identifier
    return tuple(sorted({idn.t0, idn.t0 + idn.delta, *(j.at for j in scenario.camera.jump)}))


def _run_inputs(compiled, part, time) -> np.ndarray | None:
    """A sampled loop's noise and lost frames, each run's from its own ``camera.seed``."""
    if compiled.fusion.dt is None:
        return None

    W = np.zeros((compiled.fusion.nw, len(part), time.size))
    for r, (_, scenario, _, _) in enumerate(part):
        if scenario is not None:
            W[:, r, :] = camera_inputs(scenario.camera, time.size)
    return W


class _Stopped(Exception):
    """A share of a group given up, as the thread waiting for it stopped."""


def _run_group(part, compiled, time, substeps, switches, keep_signals, stop=None) -> list[BatchRun]:
    n = len(part)
    X0 = np.column_stack([x for _, _, x, _ in part])
    P = np.column_stack([q for _, _, _, q in part])
    red = Reductions(compiled.output_labels, time, n)
    kept = np.full((len(compiled.output_labels), n, time.size), np.nan) if keep_signals else None
    W = _run_inputs(compiled, part, time)
    frames = _FrameCounts(compiled, part, W) if W is not None else None

    def sink(index, Y, X, ok):
        if stop is not None and stop.is_set():
            raise _Stopped
        # A failed run's values past its failure may overflow; they are dropped with it.
        with np.errstate(over="ignore", invalid="ignore"):
            red.update(index, Y)
        if kept is not None:
            kept[:, :, index] = Y
        if frames is not None:
            frames.update(index, Y, X)

    start = _time.perf_counter()
    _, failures = compiled.drive(
        time, X0, P, substeps=substeps, W=W, sink=sink, switch_times=switches
    )
    wall = (_time.perf_counter() - start) / n
    values = red.values()
    out = []
    for r, (index, scenario, _, _) in enumerate(part):
        if failures[r] is not None:
            out.append(BatchRun(index, scenario, None, failures[r][1]))
            continue
        metrics = None
        if scenario is not None:
            own = {k: v[r] for k, v in values.items()}
            metrics = metrics_from_values(own, scenario, wall_s=wall, backend="compiled")
            if frames is not None:
                metrics.update(frames.metrics(r))
        signals = None
        if kept is not None:
            signals = dict(zip(compiled.output_labels, kept[:, r, :].copy(), strict=True))
            show_lost_frames(signals)  # as simulate shows them
        out.append(BatchRun(index, scenario, metrics, None, signals))
    return out


class _FrameCounts:
    """A sampled batch's frame metrics (as :func:`visctrl.sampled.frame_counts`), as it runs.

    The lost frames come from each run's camera inputs; the frames that arrived
    but were refused (``frame[0]`` low) are counted sample by sample, so that
    a batch keeps no signals for them.
    """

    def __init__(self, compiled, part, W):
        T = W.shape[2]
        self.T = T
        self.arrived = np.zeros((len(part), T), dtype=bool)
        self.dropped = np.zeros(len(part), dtype=int)
        for r, (_, scenario, _, _) in enumerate(part):
            if scenario is not None:
                self.arrived[r], self.dropped[r] = frame_arrivals(
                    W[:, r, :], scenario.camera.latency_frames
                )
        self.rejected = np.zeros(len(part), dtype=int)
        self.row = compiled.output_labels.index("frame[0]")
        labels = compiled.state_labels
        key = "identifier_resets"
        self.resets_row = labels.index(key) if key in labels else None
        self.resets = np.zeros(len(part))

    def update(self, index, Y, X):
        bad = Y[self.row] < 0.5  # runs x samples
        self.rejected += (bad & self.arrived[:, index]).sum(axis=1)
        if self.resets_row is not None and index[-1] == self.T - 1:
            self.resets = X[self.resets_row, :, -1]

    def metrics(self, r: int) -> dict:
        resets = None if self.resets_row is None else self.resets[r]
        return frame_counts(self.T, self.dropped[r], self.rejected[r], resets)
