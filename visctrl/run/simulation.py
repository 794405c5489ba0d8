"""Simulation of a scenario with :func:`control.input_output_response`.

The integration method may be chosen by the loop's stiffness
(``method = "auto"``, :func:`auto_method`): DOP853 where the loop's fastest
mode is slow against the output step, otherwise Radau on the fused loop with
its CasADi Jacobian (docs/backends.md, "Which back end and method").  The
loop is integrated piece by piece (:mod:`visctrl.run.piecewise`); a run that
fails says why (:mod:`visctrl.run.diagnosis`).
"""

from __future__ import annotations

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
from ..blocks.block import SimulationError
from ..errors import ScenarioError
from ..errors import brief as _brief
from ..loops import build_loop
from ..mujoco import loop as _mujoco
from ..mujoco.scene import MujocoSpec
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
from .diagnosis import _finite_part, _refuse_nonfinite, _start_culprit
from .metrics import compute_metrics
from .piecewise import _integrate

__all__ = [
    "EXPLICIT_METHOD",
    "IMPLICIT_METHOD",
    "STIFF_RATIO",
    "Result",
    "auto_method",
    "simulate",
    "simulate_loop",
    "frame_metrics",
]

#: ``method = "auto"`` on a loop that is not stiff.
EXPLICIT_METHOD = "DOP853"
#: ``method = "auto"`` on a stiff loop (run on the fused loop, with its Jacobian).
IMPLICIT_METHOD = "Radau"
#: A loop is stiff when its fastest rate (1/s) times the output step exceeds this.
STIFF_RATIO = 1.0

_IMPLICIT = ("Radau", "BDF", "LSODA")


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
    ``IMPLICIT_METHOD`` (Radau); otherwise ``EXPLICIT_METHOD`` (DOP853),
    both constants of ``visctrl.run``.  A loop that cannot be fused (a
    sub-system that is not a visctrl block) takes DOP853.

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


def simulate(
    scenario: Scenario | str | os.PathLike,
    *,
    progress: bool = False,
    backend: str | None = None,
    inputs: dict | None = None,
    mujoco: MujocoSpec | None = None,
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
    backend : {'control', 'fused', 'compiled', 'mujoco'}, optional
        Override ``scenario.simulation.backend``: python-control on the
        interconnect (on the fused loop if ``method = "auto"`` finds it stiff),
        the fused loop (:func:`visctrl.fuse`) under ``solve_ivp`` directly
        (the same solver and tolerances, without ``input_output_response``'s
        handling of the inputs at every call), or the compiled fixed-step
        integrator.  ``'mujoco'`` runs a sampled scenario
        on a MuJoCo arm through its rendered camera (``docs/mujoco.md``;
        ``pip install 'visctrl[mujoco]'``) and returns a
        :class:`visctrl.mujoco.MujocoResult`.
    inputs : dict, optional
        A sampled loop's input signals by label (``noise[0]``, ``noise[1]``,
        ``drop[0]``), one value per frame, in place of those drawn from
        ``camera.seed`` (``visctrl.sampled.camera_inputs``).
    mujoco : visctrl.mujoco.MujocoSpec, optional
        With ``backend='mujoco'``: the image, physics step, marker and what
        is measured (default :class:`~visctrl.mujoco.MujocoSpec`).

    Raises
    ------
    TypeError
        If ``scenario`` is neither a Scenario nor a path, or ``inputs`` not a
        mapping of input labels to numbers.
    ValueError
        For an unknown ``backend``, input label or number of input values.
    visctrl.mujoco.MujocoUnavailable
        With ``backend='mujoco'`` where the ``mujoco`` package is not installed.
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
    if backend == _mujoco.BACKEND:
        return _simulate_mujoco(scenario, mujoco, inputs, progress)
    if mujoco is not None:
        raise ValueError(
            f"mujoco: the options of backend {_mujoco.BACKEND!r}, given with {backend!r}"
        )
    if backend is not None:
        if not isinstance(backend, str) or backend not in BACKENDS:
            raise ValueError(
                f"backend: expected one of {', '.join(BACKENDS)}, got {backend!r:.60} (or "
                f"{_mujoco.BACKEND!r}, a MuJoCo arm and its rendered camera)"
            )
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
            fused = sim.backend == "fused"
            if fused:
                loop = fuse(loop)
            if W is not None:
                system, jac = loop, None
            else:
                system, method, jac = _plan(loop, sim.time, sim.method)
            # The fused back end knows its inputs in advance: its pieces go to
            # solve_ivp directly, not through input_output_response.
            t, signals, states = _integrate(
                system, sim.time, None, method, jac, sim.rtol, sim.atol, progress, W, fused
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


def _simulate_mujoco(scenario: Scenario, spec, inputs, progress: bool) -> Result:
    """``simulate`` on MuJoCo: the run of :func:`visctrl.mujoco.run_mujoco`, its metrics."""
    if inputs is not None:
        raise ValueError(
            f"inputs: backend {_mujoco.BACKEND!r} renders its frames and takes no input signals"
        )
    try:
        run = _mujoco.run_mujoco(scenario, spec, progress=progress)
    except (SimulationError, KeyboardInterrupt) as err:
        partial = getattr(err, "partial", None)
        if partial is not None:
            err.partial = _mujoco_result(partial, scenario, str(err) or "interrupted")
        raise
    return _mujoco_result(run, scenario)


def _mujoco_result(run, scenario: Scenario, failed: str | None = None) -> Result:
    t, signals, states = run.time, dict(run.signals), run.states
    show_lost_frames(signals)
    metrics = {}
    if t.size > 1:
        wall = run.timing.get("total", 0.0)
        metrics = _metrics(t, signals, states, run.inputs, scenario, wall, "frames", run.setup_s)
        metrics["backend"] = _mujoco.BACKEND
        metrics.update(run.metrics())
    return _mujoco.MujocoResult(
        t, signals, states, metrics, scenario, success=failed is None, message=failed, run=run
    )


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


def frame_metrics(
    t: np.ndarray,
    signals: dict[str, np.ndarray],
    states: dict[str, np.ndarray],
    W: np.ndarray | None,
    scenario: Scenario,
) -> dict:
    """A sampled run's frames: how many, lost by the camera, refused by the identifier.

    ``frames_dropped`` counts the frames the camera lost (``drop = 1``) that
    the run would have received; ``frames_rejected`` the frames that arrived
    but could not be measured (``drop = 2``, a NaN from the detector), which
    the estimators skip; ``identifier_resets`` the windows restarted, where
    the identifier has them.

    Parameters
    ----------
    t : ndarray
        The run's output times (s), one a frame; a run stopped early has
        fewer than ``W`` has columns.
    signals : dict of str to ndarray
        The run's signals by name, with ``frame[0]`` (before
        :func:`~visctrl.sampled.camera.show_lost_frames` or after: it reads
        only the flag).
    states : dict of str to ndarray
        The run's states by name; ``identifier_resets``, where present, is
        the identifier's count of restarted windows.
    W : ndarray or None
        The camera inputs fed to the run, shape ``(3, frames)``
        (:func:`~visctrl.sampled.camera.camera_inputs`); None for a
        continuous camera.
    scenario : Scenario
        The run's scenario (its ``camera.latency_frames``).

    Returns
    -------
    dict
        :func:`~visctrl.sampled.camera.frame_counts` of the run; empty for a
        continuous camera or a run with no output.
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
