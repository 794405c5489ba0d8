"""The cases a tuning meets its limits in: sets of cameras, a camera range, starting configurations.

A case is the scenario at one camera and from one start: the tuning's
rollout runs each, and the limits hold in every one (``docs/tuning.md``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError, TuneError, UsageError
from ..scenario.bounds import check_count
from ..scenario.camera import CameraSpec
from ..scenario.spec import Scenario
from ..studies.cases import within_a_turn
from ..studies.sweep import random_cases, random_start, theta_cases, theta_count

__all__ = [
    "CameraRange",
    "theta_cameras",
    "theta_range",
    "random_cameras",
    "random_starts",
    "camera_override",
]

#: The sections a camera override may set.
SECTIONS = ("camera", "arm", "reference", "controller", "identifier", "robot", "simulation")


def theta_cameras(start: float, stop: float, step: float) -> list[dict]:
    """Camera angles ``start, start + step, ..., stop`` (degrees) as scenario overrides.

    Parameters
    ----------
    start, stop, step : float
        The angles in degrees, ``stop`` included (``visctrl tune --theta``).

    Returns
    -------
    list of dict
        ``{"camera": {"theta_deg": ...}}`` for each angle, a ``cameras`` set.

    Raises
    ------
    TuneError
        If ``stop < start``, ``step <= 0`` or the set has more than
        ``limits().max_cameras`` cameras (:class:`visctrl.scenario.Limits`).

    Examples
    --------
    >>> theta_cameras(-150, 150, 60)[0]
    {'camera': {'theta_deg': -150.0}}
    >>> len(theta_cameras(-150, 150, 60))
    6
    """

    # theta_count's own errors name the command line's option; these name the arguments.
    if not all(math.isfinite(v) for v in (start, stop, step)) or step <= 0 or stop < start:
        raise TuneError(
            f"theta_cameras: need stop >= start and step > 0, got {start}, {stop}, {step}"
        )
    try:
        n = theta_count(start, stop, step, max_runs=None)
    except UsageError:  # too many to count
        n = math.inf
    advice = f"{start:g} to {stop:g} by {step:g}; use a larger step"
    check_count("theta_cameras", n, "max_cameras", "cameras", advice, error=TuneError)
    return list(theta_cases(start, stop, step, max_runs=None)[1])


def _theta_override(theta: float) -> dict:
    # A camera of an angle set, as theta_cases writes it.
    return {"camera": {"theta_deg": float(theta)}}


@dataclass(frozen=True)
class CameraRange:
    """Every camera angle in ``[start, stop]``, tuned by the exchange method.

    The tuning solves on a working set of angles, checks the tuned gains at
    every angle of the dense set (``resolution`` apart, at full resolution on
    the compiled back end), adds the worst violators to the working set and
    solves again from the gains it has, until the dense check meets the
    limits or ``max_rounds`` solves have run (``docs/tuning.md``).  Made by
    :func:`theta_range`, which checks its arguments.

    Parameters
    ----------
    start, stop : float
        The range of camera angles in degrees (``stop >= start``).
    resolution : float
        Largest spacing of the dense check's angles, in degrees (0 < r <= 1).
    working : tuple of float
        The first working set's angles (:func:`theta_range`'s default: the
        ends and the midpoint, or three a third of a turn apart over a turn).
    per_round : int
        Violators at most added to the working set after a round (each the
        worst of its stretch of the range).
    max_rounds : int
        Solves at most (the first one included).
    """

    start: float
    stop: float
    resolution: float = 1.0
    working: tuple[float, ...] = ()
    per_round: int = 4
    max_rounds: int = 5

    def dense_angles(self) -> np.ndarray:
        """The dense check's angles: the ends and evenly between, ``resolution`` apart or less.

        Over a whole turn ``stop`` is the camera ``start`` is and is left out.
        """
        n = max(math.ceil((self.stop - self.start) / self.resolution - 1e-9), 0) + 1
        angles = np.linspace(self.start, self.stop, n) if n > 1 else np.array([self.start])
        return angles[:-1] if self.stop - self.start == 360.0 else angles

    def cameras(self, angles: Sequence[float] | None = None) -> list[dict]:
        """Scenario overrides at ``angles`` (default the working set), as :func:`theta_cameras`'.

        Parameters
        ----------
        angles : sequence of float, optional
            Camera angles in degrees.
        """
        return [_theta_override(t) for t in (self.working if angles is None else angles)]

    def with_working(self, angles: Sequence[float]) -> CameraRange:
        """The same range with ``angles`` added to its working set (in order, once each).

        Parameters
        ----------
        angles : sequence of float
            Camera angles in degrees.
        """
        merged = sorted({float(t) for t in (*self.working, *angles)})
        return dataclasses.replace(self, working=tuple(merged))


def theta_range(
    start: float,
    stop: float,
    *,
    resolution: float = 1.0,
    working: Sequence[float] | None = None,
    per_round: int = 4,
    max_rounds: int = 5,
) -> CameraRange:
    """Every camera angle in ``[start, stop]`` (degrees), a continuous ``cameras`` set.

    A :class:`TuneProblem` over it meets its limits at every angle of the
    range as far as a check every ``resolution`` degrees tells, by the
    exchange method (``visctrl tune --theta=START:STOP``, ``docs/tuning.md``).

    Parameters
    ----------
    start, stop : float
        The range in degrees, both included (``stop >= start``).
    resolution : float
        Largest spacing of the dense check's angles (0 < ``resolution`` <= 1 degree).
    working : sequence of float, optional
        The first working set's angles, inside the range (default ``start``,
        the midpoint and ``stop``; over a whole turn, where ``stop`` is the
        camera ``start`` is, three angles a third of a turn apart from ``start``).
    per_round : int
        Violators at most added to the working set after each solve (>= 1).
    max_rounds : int
        Solves at most, the first included (>= 1); the tuning stops there
        whether or not the dense check holds.

    Returns
    -------
    CameraRange

    Raises
    ------
    TuneError
        Naming the argument that is out of range, or if the dense check has
        more than ``limits().max_cameras`` cameras.

    Examples
    --------
    >>> r = theta_range(-150, 150)
    >>> r.working, len(r.dense_angles())
    ((-150.0, 0.0, 150.0), 301)
    >>> r.cameras()[0]
    {'camera': {'theta_deg': -150.0}}
    """
    values = (start, stop, resolution)
    if any(isinstance(v, bool) or not isinstance(v, (int, float, np.number)) for v in values):
        raise TuneError(f"theta_range: expected numbers, got {start!r}, {stop!r}, {resolution!r}")
    if not all(math.isfinite(v) for v in values) or stop < start:
        raise TuneError(f"theta_range: need finite start <= stop, got {start}, {stop}")
    within_a_turn("theta_range", start, stop, TuneError)
    if not 0 < resolution <= 1:
        raise TuneError(f"theta_range: resolution must be in (0, 1] degree, got {resolution}")
    for key, v in (("per_round", per_round), ("max_rounds", max_rounds)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise TuneError(f"theta_range: {key} must be an integer >= 1, got {v!r}")
        check_count(f"theta_range: {key}", v, "max_iterations", key, error=TuneError)
    start, stop = float(start), float(stop)
    if working is None:
        whole = stop - start == 360.0
        working = (start, start + 120, start + 240) if whole else (start, (start + stop) / 2, stop)
    working = sorted({float(t) for t in working})
    if not working or not all(start <= t <= stop for t in working):
        raise TuneError(f"theta_range: working angles must be inside [{start:g}, {stop:g}]")
    rng = CameraRange(start, stop, float(resolution), tuple(working), int(per_round),
                      int(max_rounds))  # fmt: skip
    n = rng.dense_angles().size
    advice = f"{start:g} to {stop:g} every {resolution:g} degree; use a coarser resolution"
    check_count("theta_range", n, "max_cameras", "cameras", advice, error=TuneError)
    return rng


def random_cameras(
    base: Scenario,
    n: int,
    seed: int,
    *,
    scale_range: tuple[float, float] | None = None,
    depth_range: tuple[float, float] | None = None,
) -> list[dict]:
    """``n`` random cameras (scale, depth, angle) and starts, as ``visctrl sweep --random``.

    Parameters
    ----------
    base : Scenario
        The scenario whose camera and start are varied (its camera given by
        scale and depth, not ``alpha``).
    n : int
        Number of cameras, 1 to ``limits().max_cameras`` (:class:`visctrl.scenario.Limits`).
    seed : int
        Seed of the generator (>= 0): the same seed gives the same set.
    scale_range, depth_range : (float, float), optional
        Uniform ranges of the scale (px/m) and depth (m); default those of
        ``visctrl.studies.random_cases`` (``visctrl sweep --random``).

    Returns
    -------
    list of dict
        Scenario overrides (``camera`` and ``arm`` sections), a ``cameras`` set.

    Raises
    ------
    TuneError
        If an argument is out of range.

    Examples
    --------
    >>> import visctrl
    >>> cams = random_cameras(visctrl.Scenario.paper(), 2, seed=1)
    >>> sorted(cams[0])
    ['arm', 'camera']
    """

    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise TuneError(f"random_cameras: seed must be an integer >= 0, got {seed!r}")
    ranges = {"scale_range": scale_range, "depth_range": depth_range}
    ranges = {k: v for k, v in ranges.items() if v is not None}
    if isinstance(n, (int, np.integer)) and not isinstance(n, bool):
        # Counted here, against the cameras' limit (random_cases counts a sweep's runs).
        if n < 1:
            raise TuneError(f"random_cameras: --random: need at least one camera, got {n}")
        check_count("random_cameras", n, "max_cameras", "cameras", error=TuneError)
    try:
        return list(random_cases(base, n, seed, max_runs=None, **ranges)[1])
    except (ScenarioError, UsageError) as err:  # it speaks of the command line's options
        raise TuneError(f"random_cameras: {err}") from None


def camera_override(item, i: int) -> dict:
    """Camera ``i`` of a set as scenario overrides (a spec, camera keys or sections).

    Parameters
    ----------
    item : CameraSpec or mapping
        The camera: a spec, a mapping of camera keys, or one of sections.
    i : int
        Its place in the set, which an error names.
    """
    if isinstance(item, CameraSpec):
        return {"camera": item}
    if isinstance(item, Mapping):
        if item and set(item) <= set(SECTIONS):
            return dict(item)
        return {"camera": dict(item)}
    raise TuneError(
        f"cameras[{i}]: expected a CameraSpec or a mapping of camera keys or of sections, "
        f"got {type(item).__name__}"
    )


def random_starts(scenario: Scenario, n: int, seed: int) -> list[tuple[float, ...]]:
    """``n`` random starts of ``scenario``'s arm from which its reference is reachable.

    Drawn as ``visctrl sweep --random`` draws its starts
    (``visctrl.studies.random_start``): uniform joint angles, kept when
    they are away from a singular configuration and the straight paths from
    their end point to the reference path clear the workspace's inner rim.

    Parameters
    ----------
    scenario : Scenario
        The arm and the reference.
    n : int
        Number of starts (>= 0).
    seed : int
        Seed of the generator (>= 0): the same seed gives the same starts.

    Returns
    -------
    list of tuple of float
        Joint angles (rad), one tuple a start (``TuneProblem.starts``).

    Raises
    ------
    TuneError
        If ``n`` or ``seed`` is not an integer >= 0, or ``n`` is above
        ``limits().max_cameras``.

    Examples
    --------
    >>> import visctrl
    >>> starts = random_starts(visctrl.Scenario.paper(), 2, seed=0)
    >>> len(starts), len(starts[0]), starts == random_starts(visctrl.Scenario.paper(), 2, seed=0)
    (2, 2, True)
    """
    for key, v in (("n", n), ("seed", seed)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
            raise TuneError(f"random_starts: {key} must be an integer >= 0, got {v!r}")
    check_count("random_starts", n, "max_cameras", "starts", error=TuneError)
    rng = np.random.default_rng(seed)
    try:
        return [random_start(scenario, rng) for _ in range(int(n))]
    except ScenarioError as err:  # pragma: no cover - a reference no start reaches
        raise TuneError(f"random_starts: {err}") from None
