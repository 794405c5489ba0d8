"""Gain tuning with exact derivatives through the compiled closed loop (``docs/tuning.md``).

:class:`~visctrl.tuning.TuneProblem` says which gains move, what they
minimise, which limits the run must meet and over which cameras;
:class:`~visctrl.tuning.TuneOptions` says how the optimiser works;
:class:`GainTuner` builds the rollout and its NLP and solves; :func:`tune`
does all three.  The concepts are modules of their own: the rollout and its
sensitivities (:mod:`.rollout`), the NLP (:mod:`.nlp`), IPOPT's rounds
(:mod:`.rounds`), the full-resolution check (:mod:`.check`) and the baselines
(:mod:`.baselines`), which the tuner joins.

A sampled scenario (``camera.frame_rate``) is rolled out on its own frames with
its fused frame map, each camera's seed-drawn noise and lost frames as inputs,
and without whole-pixel rounding, which has no derivative; the check rounds.
"""

from __future__ import annotations

import os
import time as _time
import warnings
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..backends.compiled import CompiledLoop
from ..interrupts import is_interrupt, watching
from ..loops import frame_substeps
from ..run.batch import compiled_for, scenario_vectors
from ..sampled.camera import camera_inputs
from ..scenario.files import as_scenario
from ..scenario.spec import Scenario
from . import baselines, exchange, rounds
from .check import full_resolution, start_check
from .nlp import TuneNLP, compile_rollout
from .options import AUTO_EXACT_ROWS, TuneOptions, TuneResult
from .problem import CameraRange, TuneProblem
from .rollout import Rollout, rollout_grid

__all__ = ["GainTuner", "tune"]


class GainTuner:
    """The rollout and NLP of a :class:`TuneProblem`, and their solution with IPOPT.

    Parameters
    ----------
    problem : TuneProblem
        What is tuned.
    options : TuneOptions, optional
        How (default ``TuneOptions()``).  The rollout is built (and compiled,
        or loaded from the cache) here; :meth:`solve` runs IPOPT.

    Attributes
    ----------
    problem : TuneProblem
    options : TuneOptions
    compiled : CompiledLoop
        The loop whose step map the rollout accumulates.
    rollout : Rollout
        Each camera's objective and path signals on the tuning grid.
    program : TuneNLP
        The NLP on the rollout.
    oracle : casadi.Function or None
        The NLP compiled with the rollout, which IPOPT solves (``None`` in
        CasADi's virtual machine, where it solves :meth:`nlp`).
    time : ndarray
        The tuning grid.
    names : list of str
        The tuned scalar gains.
    g0, lower, upper : ndarray
        Their start and bounds.
    cameras, checked : list of Scenario
        Each camera's scenario as the rollout runs it, and as the
        full-resolution check does (of a camera range, its working set).
    settings : dict
        The ``simulation`` keys the full-resolution check runs with.
    limits : dict
        Each limit, one bound per joint, as its signal's peak reads it
        (:meth:`TuneProblem.row_limits`: a damping ratio as ``1 / (4 zeta^2)``).
    evaluate : casadi.Function
        ``gains (ng) -> (J (1 x cams), Z)``: each camera's objective and the
        path signals (rows ``rows``, columns the samples of each camera).
    W : ndarray
        Each camera's external inputs at the samples (``nw x cameras x samples``).
    rows : list of tuple
        ``(kind, joint, output rows)`` of each limited signal.
    nz : int
        Rows of the path signals a sample.
    evaluations : dict
        Rollouts run so far, one camera each (``rollouts``).
    clamp_left_out : bool
        Whether the rollout leaves out the arm's own ``robot.tau_max``: it
        does when the torque limit is at or below it at every joint, where no
        point that meets the limits reaches the clamp.  The full-resolution
        checks (``before``, ``after``) run the arm with it.
    build_s : float
        Seconds spent building the rollout (compiling it or loading it from the cache).
    """

    def __init__(self, problem: TuneProblem, options: TuneOptions | None = None):
        built = _time.perf_counter()
        self.problem = problem
        if options is not None and not isinstance(options, TuneOptions):
            raise TypeError(
                f"options: expected a TuneOptions, got {type(options).__name__} "
                f"(TuneOptions(**options) for a dict)"
            )
        self.options = TuneOptions() if options is None else options
        self.options.check(problem)
        self.sampled = problem.scenario.camera.sampled
        cams = problem.camera_scenarios()
        if self.sampled:
            # The arm's RK4 sub-steps are part of a sampled loop's frame map:
            # one count for every camera (the largest any needs at the start).
            sub = problem.scenario.simulation.substeps
            if sub is None:
                sub = max(frame_substeps(c) for c in [problem.scenario, *cams])
            settings = {"backend": "compiled", "substeps": sub}
        else:
            settings = {"backend": "compiled", "substeps": None}
        self.limits = problem.row_limits()
        # The full-resolution checks run the arm as given; the tuning's rollout
        # leaves out a torque clamp that no point meeting the limits reaches.
        # Without it the optimiser sees the command's smooth dependence on the
        # gains, rather than a clamped arm that may run into a singular
        # configuration far outside the limits.
        own = problem.scenario.robot.tau_max
        unclamped = own is not None and "tau" in self.limits
        unclamped = unclamped and bool(np.all(self.limits["tau"] <= np.asarray(own)))
        self.clamp_left_out = unclamped
        rollout = {"simulation": settings, **({"robot": {"tau_max": None}} if unclamped else {})}
        sc = problem.scenario.replace(**rollout)
        self.compiled: CompiledLoop = compiled_for(sc, jit=False)
        self.settings = settings
        self.checked = [c.replace(simulation=settings) for c in cams]
        self.cameras = [c.replace(**rollout) for c in cams]
        for c in self.cameras:
            c.require_step_grid()
        entries = problem.entries()
        self.names = [e.name for e in entries]
        labels = self.compiled.param_labels
        index = [[(labels.index(lab), r) for _, lab, r in e.targets()] for e in entries]
        self.g0 = problem.start()
        self.lower, self.upper = problem.gain_bounds()
        vectors = [scenario_vectors(self.compiled, c) for c in self.cameras]
        X0 = np.column_stack([v[0] for v in vectors])
        P = np.column_stack([v[1] for v in vectors])
        if self.sampled:
            # The frame grid, each camera's own noise and lost frames (drawn from
            # its camera.seed, as every back end draws them), and no rounding:
            # whole-pixel rounding is piecewise constant, its derivative zero
            # almost everywhere; the full-resolution check rounds.
            self.max_step = sc.camera.frame_period
            time = sc.simulation.time
            W = np.stack([camera_inputs(c.camera, time.size) for c in self.cameras], 1)
            if "camera.quantize" in labels:
                P[labels.index("camera.quantize"), :] = 0.0
        else:
            time, self.max_step = rollout_grid(self.compiled, sc, X0, P, self.options)
            W = np.zeros((self.compiled.fusion.nw, len(self.cameras), time.size))
        self.rollout = Rollout(
            self.compiled, time, X0, P, W, index, list(self.limits),
            problem.objective, problem.effort, problem.scenario.arm.n, problem.scenario.arm,
        )  # fmt: skip
        opts = self.options
        form = opts.constraints
        if form == "auto":  # every row of Z at every sample: the exact NLP's size, near enough
            rows = self.rollout.nz * self.rollout.cameras * time.size
            form = "exact" if rows <= AUTO_EXACT_ROWS else "windows"
        self.program = TuneNLP(self.rollout, problem, self.limits, form, opts.windows, opts.ks_rho)
        fn, self.oracle = compile_rollout(self.rollout, self.program, self.options.jit)
        if fn is not self.rollout.function:
            self.rollout.use(fn)
        # The rollout's, as the tuning reads them.
        ro = self.rollout
        self.time, self.W, self.evaluate = ro.time, ro.W, ro.evaluate
        self.rows, self.nz, self.evaluations = ro.rows, ro.nz, ro.evaluations
        self.build_s = _time.perf_counter() - built

    # -- the rollout's numbers, as the rollout and the NLP read them
    @property
    def J_start(self) -> np.ndarray:
        """Each camera's objective at the start (on the tuning grid)."""
        return self.program.J_start

    @property
    def Z_start(self) -> np.ndarray:
        """The path signals at the start."""
        return self.program.Z_start

    def values(self, gains: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each camera's objective (on the tuning grid) and the path signals at ``gains``.

        Parameters
        ----------
        gains : ndarray
            A value for each tuned gain.
        """
        return self.rollout.values(gains)

    def peaks(self, Z: np.ndarray) -> dict[str, np.ndarray]:
        """Peak of each limited signal (``TuneNLP.peaks``).

        Parameters
        ----------
        Z : ndarray
            The path signals (:meth:`values`).
        """
        return self.program.peaks(Z)

    def violation(self, Z: np.ndarray, scale: dict | None = None) -> float:
        """Largest relative excess over a limit or a check's bound (``TuneNLP.violation``).

        Parameters
        ----------
        Z : ndarray
            The path signals (:meth:`values`).
        scale : dict, optional
            A factor on each limit.
        """
        return self.program.violation(Z, scale)

    def objective_value(self, J: np.ndarray) -> float:
        """The problem's objective from the cameras' (:meth:`TuneProblem.objective_value`).

        Parameters
        ----------
        J : ndarray
            Each camera's objective.
        """
        return self.problem.objective_value(J)

    def nlp(self, scale: dict | None = None) -> tuple[dict, dict, float]:
        """The NLP, its bounds and objective scale (``TuneNLP.nlp``).

        Parameters
        ----------
        scale : dict, optional
            A factor on each limit (a recheck round's tightened limits).
        """
        return self.program.nlp(scale)

    def tuned_scenario(self, gains: np.ndarray, feasible: bool = True) -> Scenario:
        """The problem's scenario with ``gains``, as ``tuned.toml`` holds it.

        With a torque limit, no ``robot.tau_max`` of its own and ``gains``
        that meet the limits (``feasible``), it also gets ``tau_max`` at the
        limit, so that it runs as an arm whose drives saturate there.  Gains
        that break the limits are left unsaturated: the run is then the one
        the result's ``after`` describes, not another one that clips it.

        Parameters
        ----------
        gains : ndarray
            A value for each tuned gain.
        feasible : bool
            Whether they meet the limits.
        """
        tuned = self.problem.with_gains(gains)
        if feasible and "tau" in self.limits and tuned.robot.tau_max is None:
            tuned = tuned.replace(robot={"tau_max": tuple(map(float, self.limits["tau"]))})
        return tuned

    def full_resolution(self, gains: np.ndarray) -> dict:
        """Objective, peaks and final errors at full resolution (``check.full_resolution``).

        Parameters
        ----------
        gains : ndarray
            A value for each tuned gain.
        """
        return full_resolution(self.problem, self.checked, gains, self.limits)

    def dense_scenarios(self, angles: Sequence[float] | None = None) -> list[Scenario]:
        """Each case of the camera range's dense check, as the full-resolution check runs it.

        Parameters
        ----------
        angles : sequence of float, optional
            The angles to check (degrees), each from every start; default the
            range's dense set.
        """
        cases = self.problem.dense_scenarios(angles)
        return [c.replace(simulation=self.settings) for c in cases]

    # -- solving
    def solve(self, progress: Callable[[dict], None] | None = None) -> TuneResult:
        """Tune: IPOPT on the tuning grid, a full-resolution check, tightened limits if needed.

        See ``visctrl.tuning.rounds.solve``; over a camera range
        (:func:`~visctrl.tuning.theta_range`) the exchange method,
        ``visctrl.tuning.exchange.solve_range``, whose result also holds its
        ``exchange`` rounds.

        Parameters
        ----------
        progress : callable, optional
            Called with each history row after each IPOPT iteration.
        """
        if isinstance(self.problem.cameras, CameraRange):
            result = exchange.solve_range(self, progress)
        else:
            result = rounds.solve(self, progress)
        if self.problem.check_starts:
            self._start_check(result)
        return result

    def _start_check(self, result: TuneResult) -> None:
        # The tuned gains from the starts not tuned for, run as tuned.toml runs
        # them: with the drives saturating at the torque limit where it sets
        # them so (a start that asks for more then shows in the other limits,
        # or as a run that fails). An interrupt anywhere in it, the cases'
        # making too, keeps the tuning.
        try:
            with watching():
                every, settings = exchange.COARSE, self.settings
                cases = [
                    c.replace(simulation=settings) for c in self.problem.check_scenarios(every)
                ]
                clamp = result.scenario.robot.tau_max
                if clamp is not None and self.problem.scenario.robot.tau_max is None:
                    cases = [c.replace(robot={"tau_max": clamp}) for c in cases]
                gains = np.array([result.gains[n] for n in self.names])
                tol = self.options.recheck_tol
                result.start_check = start_check(self.problem, cases, gains, self.limits, tol)
        except (KeyboardInterrupt, SystemError) as err:
            if not is_interrupt(err):
                raise
            rounds.raise_partial(result, "start check")

    def _round(self, scale, x_start, history, progress, round_, before_s, stop_after=None):
        # One IPOPT solve (rounds.ipopt_round): the rounds and their replays call it here.
        return rounds.ipopt_round(
            self, scale, x_start, history, progress, round_, before_s, stop_after
        )

    def _rank(self, gains: np.ndarray, after: dict) -> tuple[int, float]:
        # A round's point ranked among the rounds' (rounds.rank_candidate).
        return rounds.rank_candidate(self, gains, after)

    def best_iterate(self, iterates: Sequence, fallback: np.ndarray) -> np.ndarray:
        """The iterate that meets the limits, lowest objective first (``rounds.best_iterate``).

        Parameters
        ----------
        iterates : sequence
            The gains of each iterate.
        fallback : ndarray
            IPOPT's returned point.
        """
        return rounds.best_iterate(self, iterates, fallback)

    def evaluations_to(self, result: TuneResult, round_: int, iteration: int) -> int:
        """Loop evaluations IPOPT spent to reach a history row (``rounds.evaluations_to``).

        Parameters
        ----------
        result : TuneResult
            The solved tuning.
        round_ : int
            Its round.
        iteration : int
            The history row of that round.
        """
        return rounds.evaluations_to(self, result, round_, iteration)

    def grid_baseline(self) -> dict:
        """The best point of a coarse grid within the limits (``baselines.grid_baseline``)."""
        return baselines.grid_baseline(self)

    def derivative_free_baseline(self) -> dict:
        """SciPy's derivative-free optimiser (``baselines.derivative_free_baseline``)."""
        return baselines.derivative_free_baseline(self)


def tune(
    scenario: Scenario | str | os.PathLike,
    gains: Sequence[str] | None = None,
    objective: str = "ise",
    limits: Mapping | None = None,
    cameras: Sequence | None = None,
    bounds: Mapping | None = None,
    *,
    effort: float = 0.0,
    worst_case: bool = False,
    span: float | None = None,
    starts: Sequence | None = None,
    settle: float | None = None,
    shared: Sequence[str] | None = None,
    check_starts: Sequence | None = None,
    bumpless: bool | None = None,
    options: TuneOptions | None = None,
    progress: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Tune a scenario's gains with IPOPT and exact derivatives through the compiled loop.

    Parameters
    ----------
    scenario : Scenario or path
        The loop and its starting gains (or a scenario file).
    gains, objective, limits, cameras, bounds, effort, worst_case, span, starts, settle, shared
    check_starts, bumpless
        As in :class:`TuneProblem` (``limits`` default ``visctrl.tuning.default_limits``,
        ``span``, ``settle``, ``shared`` and ``bumpless`` its defaults).
    options : TuneOptions, optional
        Solver settings.
    progress : callable, optional
        Called with ``{"round", "iteration", "objective", "max_violation"}``
        after each IPOPT iteration.

    Returns
    -------
    TuneResult

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.2})
    >>> r = tune(s, gains=("k1", "k0"), limits={"u": 1.0},
    ...          options=TuneOptions(baselines=False, jit=False))
    >>> r.success, r.after["peaks"]["u"][0] <= 1.0 * 1.005
    (True, True)
    """
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        problem = TuneProblem(
            as_scenario(scenario),
            gains=tuple(gains) if gains is not None and not isinstance(gains, str) else gains,
            objective=objective,
            effort=effort,
            limits=limits,
            cameras=cameras,
            worst_case=worst_case,
            bounds={} if bounds is None else bounds,
            **({} if span is None else {"span": span}),
            starts=() if starts is None else starts,
            **({} if settle is None else {"settle": settle}),
            shared=shared,
            check_starts=() if check_starts is None else check_starts,
            **({} if bumpless is None else {"bumpless": bumpless}),
        )
    for w in told:  # at the caller's line, not this one
        warnings.warn(w.message, w.category, stacklevel=2)
    return GainTuner(problem, options).solve(progress)
