"""A sweep's cases: a grid of camera angles, or random cameras and starts, drawn lazily.

:func:`theta_cases` and :func:`random_cases` give the overrides
:func:`visctrl.studies.sweep.run_sweep` runs (``visctrl sweep --theta``,
``--random``), each checked at once and generated as it is read.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from itertools import islice

import casadi as ca
import numpy as np

from ..blocks.block import BufferedFunction
from ..errors import ScenarioError, UsageError
from ..model.kinematics import (
    SINGULARITY_TOL,
    forward_kinematics,
    jacobian,
    manipulability,
    reach_annulus,
)
from ..scenario.bounds import limit_hint, limits
from ..scenario.spec import REACH_MARGIN, Scenario

__all__ = [
    "theta_count",
    "theta_grid",
    "theta_cases",
    "random_cases",
    "run_seed",
    "RANGE_THIRDS",
    "camera_ranges",
    "random_start",
    "SweepCases",
    "LIMIT",
]

#: ``max_runs`` not given: the bound in force, ``limits().max_runs``.
LIMIT = "limits.max_runs"


def _runs_bound(max_runs) -> tuple[int | None, str]:
    """The bound on the runs per law, and how a refusal names it and says to raise it."""
    if max_runs == LIMIT:
        bound = limits().max_runs
        return bound, f"more than {bound} ({limit_hint('max_runs')}, or give --max-runs)"
    if max_runs is not None and (isinstance(max_runs, bool) or not isinstance(max_runs, int)):
        raise TypeError(f"max_runs: expected an int or None, got {max_runs!r}")
    if max_runs is not None and max_runs < 1:
        raise UsageError(f"--max-runs: must be >= 1, got {max_runs}")
    return max_runs, f"more than --max-runs {max_runs}; raise --max-runs"


def within_a_turn(key: str, start: float, stop: float, error: type[Exception]) -> None:
    """Refuse camera angles from ``start`` to ``stop`` (degrees) wider than a turn.

    The cameras beyond a turn are those before it again.

    Examples
    --------
    >>> within_a_turn("--theta", -180, 180, ValueError)
    >>> within_a_turn("--theta", 0, 720, ValueError)  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: --theta: 0 to 720 spans 720 degrees, more than a turn: ...
    """
    if stop - start > 360.0:
        raise error(
            f"{key}: {start:g} to {stop:g} spans {stop - start:g} degrees, more than a turn: "
            "the cameras beyond it are those before it again"
        )


def theta_count(start: float, stop: float, step: float, *, max_runs: int | None = LIMIT) -> int:
    """The number of angles of :func:`theta_grid`, without building them.

    Parameters
    ----------
    start, stop, step : float
        The range of camera angles (degrees), ``stop`` included.
    max_runs : int or None
        The most angles allowed (default: ``limits().max_runs``; None: no bound).

    Raises
    ------
    ScenarioError
        Naming ``--theta``, if the range is empty, not finite or wider than a
        turn (360 degrees), or if it has
        more than ``max_runs`` angles (by default ``limits().max_runs``;
        ``None``: no bound, for a caller that bounds the count itself).

    Examples
    --------
    >>> theta_count(-175, 180, 5)
    72
    """
    max_runs, beyond = _runs_bound(max_runs)
    values = (start, stop, step)
    if not all(math.isfinite(v) for v in values) or step <= 0 or stop < start:
        raise UsageError(f"--theta: need STOP >= START and STEP > 0, got {start}:{stop}:{step}")
    within_a_turn("--theta", start, stop, UsageError)
    steps = (stop - start) / step  # inf for a range far wider than its step
    count = int(math.floor(steps + 1e-9)) + 1 if steps < 2.0**62 else None
    if count is None or (max_runs is not None and count > max_runs):
        if count is not None:
            many = str(count)
        else:
            many = f"{steps + 1:.3g}" if math.isfinite(steps) else "more than 1e308"
        bound = beyond if max_runs is not None else "too many"
        raise UsageError(
            f"--theta: {start:g}:{stop:g}:{step:g} gives {many} runs per law, {bound}; "
            f"use a larger STEP"
        )
    return count


def theta_grid(
    start: float, stop: float, step: float, *, max_runs: int | None = LIMIT
) -> np.ndarray:
    """Angles ``start, start + step, ...`` up to ``stop`` inclusive (degrees).

    At most ``max_runs`` of them (see :func:`theta_count`); a sweep does not
    build this array, it reads :func:`theta_cases`.

    Parameters
    ----------
    start, stop, step : float
        The range of camera angles (degrees), ``stop`` included.
    max_runs : int or None
        The most angles allowed (default: ``limits().max_runs``; None: no bound).

    Examples
    --------
    >>> theta_grid(-175, 180, 5).size
    72
    """
    return start + step * np.arange(theta_count(start, stop, step, max_runs=max_runs))


class SweepCases:
    """The runs of a sweep: a count and the overrides, generated as they are read.

    Iterating gives the same overrides each time (for each law of a sweep);
    ``len`` gives their number without generating them.

    Parameters
    ----------
    count : int
        The number of runs.
    generate : callable
        Returns a new iterator over the ``count`` override mappings.
    """

    def __init__(self, count: int, generate: Callable[[], Iterator[dict]]):
        self.count = int(count)
        self._generate = generate

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[dict]:
        return islice(self._generate(), self.count)

    def __repr__(self) -> str:
        return f"<SweepCases: {self.count} runs>"


def theta_cases(
    start: float, stop: float, step: float, *, max_runs: int | None = LIMIT
) -> tuple[list[str], SweepCases]:
    """The camera angles of :func:`theta_grid` as sweep overrides, generated lazily.

    Parameters
    ----------
    start, stop, step : float
        The range of camera angles (degrees), ``stop`` included.
    max_runs : int or None
        The most angles allowed (default: ``limits().max_runs``; None: no bound).

    Examples
    --------
    >>> varied, cases = theta_cases(-90, 90, 45)
    >>> varied, len(cases), next(iter(cases))
    (['theta_deg'], 5, {'camera': {'theta_deg': -90.0}})
    """
    n = theta_count(start, stop, step, max_runs=max_runs)
    start, step = float(start), float(step)

    def generate():
        # As theta_grid computes them: start + step * i in double precision.
        return ({"camera": {"theta_deg": start + step * i}} for i in range(n))

    return ["theta_deg"], SweepCases(n, generate)


class _StartSampler:
    """:func:`random_start` with the scenario's reach and reference path worked out once.

    Each draw's manipulability and end point come from one CasADi function of
    the model's own expressions, evaluated through a buffer: a sweep draws its
    starts on the thread that feeds the runs.
    """

    def __init__(self, scenario: Scenario):
        arm = scenario.arm
        self.n = arm.n
        q = ca.SX.sym("q", self.n)
        w = manipulability(jacobian(q, arm.link_lengths), arm.link_lengths)
        self.reach = BufferedFunction(
            ca.Function("start_reach", [q], [w, forward_kinematics(q, arm.link_lengths)])
        )
        inner, self.outer = reach_annulus(arm.link_lengths)
        self.clearance = inner + 2 * REACH_MARGIN * self.outer
        period = scenario.reference.period
        self.goals = scenario.task_path(np.linspace(0.0, period, 64, endpoint=False))

    def __call__(self, rng: np.random.Generator, tries: int) -> tuple:
        reach, goals = self.reach, self.goals
        for _ in range(tries):
            q = rng.uniform(-math.pi, math.pi, self.n)
            w, a = reach.views(q)
            if w[0, 0] < 100 * SINGULARITY_TOL:
                continue
            a = a.ravel()
            if np.hypot(*a) > self.outer * (1 - 2 * REACH_MARGIN):
                continue
            d = goals - a[:, None]
            s = np.clip(-(a @ d) / np.maximum((d * d).sum(axis=0), 1e-300), 0.0, 1.0)
            nearest = a[:, None] + s * d
            if np.hypot(*nearest).min() >= self.clearance:
                return tuple(float(v) for v in q)
        raise ScenarioError("arm.q0: no reachable random start found")  # pragma: no cover


def random_start(scenario: Scenario, rng: np.random.Generator, *, tries: int = 10000) -> tuple:
    """A random start configuration from which the reference is reachable.

    Joint angles are uniform; a draw is kept when it is not near a singular
    configuration and the straight paths from its end point to every point of
    the reference path clear the workspace's inner rim by twice the reach
    margin (the image-space laws move the end point along near-straight
    paths, so one through the rim would cross a singular configuration).

    Parameters
    ----------
    scenario : Scenario
        The arm and the reference.
    rng : numpy.random.Generator
        The draws' source.
    tries : int
        Draws to make at most before giving up.
    """
    return _StartSampler(scenario)(rng, tries)


#: A random camera's scale and depth are uniform, by default, between these
#: thirds of the scenario's own (:func:`camera_ranges`): the paper's
#: 75,000 px/m and 1.5 m give 50,000 to 100,000 px/m and 1 to 2 m.
RANGE_THIRDS = (2.0, 4.0)


def camera_ranges(base: Scenario) -> dict[str, tuple[float, float]]:
    """A random sweep's ranges of the scale (px/m) and depth (m) by default.

    The scenario's own camera's, from :data:`RANGE_THIRDS` thirds of it:
    cameras like the one the scenario describes, whatever its size; the
    depth stays beyond the lens (at least halfway from the focal length to
    the scenario's depth).

    Parameters
    ----------
    base : Scenario
        The scenario varied.

    Examples
    --------
    >>> import visctrl
    >>> camera_ranges(visctrl.Scenario.paper())
    {'scale_range': (50000.0, 100000.0), 'depth_range': (1.0, 2.0)}
    """
    cam = base.camera

    def around(value: float) -> tuple[float, float]:
        # Times the whole numbers first: the paper's values give round ranges.
        return tuple(value * k / 3.0 for k in RANGE_THIRDS)

    lo, hi = around(cam.depth)
    lo = max(lo, (cam.focal_length + cam.depth) / 2.0)
    return {"scale_range": around(cam.scale), "depth_range": (lo, hi)}


def random_cases(
    base: Scenario,
    n: int,
    seed: int,
    *,
    scale_range: tuple[float, float] | None = None,
    depth_range: tuple[float, float] | None = None,
    max_runs: int | None = LIMIT,
) -> tuple[list[str], SweepCases]:
    """``n`` random cameras and start configurations of ``base``, generated lazily.

    ``theta`` is uniform on ``(-180, 180]`` degrees, ``scale`` and ``depth``
    uniform on their ranges, the start from :func:`random_start`; on a
    sampled camera each run's ``camera.seed`` is its own (:func:`run_seed`),
    so that each draws its own noise and lost frames.  The
    arguments are checked at once; the overrides are drawn as they are read,
    the same ones on every reading (one generator seeded with ``seed``).

    Parameters
    ----------
    base : Scenario
        The scenario varied.
    n : int
        Number of runs.
    seed : int
        Seed of the one generator the draws come from.
    scale_range, depth_range : tuple of float, optional
        The uniform ranges of the camera's scale (px/m) and depth (m); by
        default the base camera's own, from two thirds to four thirds
        (:func:`camera_ranges`).
    max_runs : int or None
        The most runs allowed (default: ``limits().max_runs``; None: no bound).

    Returns
    -------
    varied, cases
        The names of the varied parameters, and the ``n`` override mappings
        as :class:`SweepCases` (``list(cases)`` for a list).

    Examples
    --------
    >>> import visctrl
    >>> varied, cases = random_cases(visctrl.Scenario.paper(), 3, seed=0)
    >>> varied, len(cases), list(cases) == list(cases)
    (['theta_deg', 'scale', 'depth', 'q0_0', 'q0_1'], 3, True)
    """
    max_runs, beyond = _runs_bound(max_runs)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise TypeError(f"n: expected an int, got {n!r}")
    if n < 1:
        raise UsageError(f"--random: need at least one run, got {n}")
    if max_runs is not None and n > max_runs:
        raise UsageError(f"--random: {n} runs per law, {beyond}")
    if base.camera.alpha is not None:
        raise UsageError(
            "--random: varies scale and depth, so the scenario's camera must be given by its "
            "physical parameters, not alpha"
        )
    ranges = camera_ranges(base)
    lo, hi = ranges["scale_range"] if scale_range is None else scale_range
    if not 0 < lo <= hi:
        raise UsageError(f"--scale-range: need 0 < LO <= HI, got {lo}:{hi}")
    dlo, dhi = ranges["depth_range"] if depth_range is None else depth_range
    if not base.camera.focal_length < dlo <= dhi:
        raise UsageError(
            f"--depth-range: need focal_length ({base.camera.focal_length:g} m) < LO <= HI, "
            f"got {dlo}:{dhi}"
        )
    varied = ["theta_deg", "scale", "depth"] + [f"q0_{i}" for i in range(base.arm.n)]
    sampled = base.camera.sampled
    if sampled:  # each run its own noise and lost frames
        varied.append("seed")

    def generate():
        rng = np.random.default_rng(seed)
        start = _StartSampler(base)
        index = 0
        while True:
            theta = 180.0 - 360.0 * rng.random()  # (-180, 180]
            scale, depth = rng.uniform(lo, hi), rng.uniform(dlo, dhi)
            q0 = start(rng, 10000)
            camera = {"theta_deg": theta, "scale": scale, "depth": depth}
            if sampled:
                camera["seed"] = run_seed(seed, index)
            index += 1
            yield {"camera": camera, "arm": {"q0": q0}}

    return varied, SweepCases(int(n), generate)


def run_seed(seed: int, index: int) -> int:
    """The ``camera.seed`` of a random sweep's run ``index``: its own, from ``seed`` and ``index``.

    A sampled camera draws its noise and lost frames from ``camera.seed``: one
    seed for every run would give a Monte Carlo one noise sequence.

    Parameters
    ----------
    seed : int
        The sweep's seed (``--seed``).
    index : int
        The run's index.

    Examples
    --------
    >>> run_seed(0, 0) == run_seed(0, 0) != run_seed(0, 1)
    True
    """
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0] >> 1)
