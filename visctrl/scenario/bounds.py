"""Bounds on a scenario's sizes, in one place: :class:`Limits` and the counts checked against them.

Sizes that would make a run hang, exhaust memory or overflow (output steps,
sub-steps, links, gains, pixels, camera jumps, file size, and the counts of a
tuning or a noise study) are bounded by :class:`Limits`: :func:`set_limits`
or the environment variable ``VISCTRL_LIMITS`` raise them.  A count beyond
one is refused with a :class:`ScenarioError` naming the key and the limit,
before the work it counts starts.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ScenarioError, VisctrlError

__all__ = [
    "Limits",
    "LIMITS",
    "limits",
    "set_limits",
    "limit_hint",
    "check_count",
    "check_seconds",
    "held_substeps",
    "MAX_FRAME_SUBSTEP",
]


@dataclass(frozen=True)
class Limits:
    """Bounds on a scenario, checked before any work starts.

    They keep a run's time, memory and numbers within reach: a value beyond
    one is refused with a :class:`ScenarioError` that names the key and the
    limit.  The limits in force are :func:`limits`: the module's
    ``LIMITS``, then the environment variable ``VISCTRL_LIMITS``, where set,
    which overrides them field by field (``VISCTRL_LIMITS="max_steps=1e7
    max_links=40"``, names separated by spaces or commas; the way to raise them
    for the command line).  From Python, :func:`set_limits` replaces
    ``LIMITS`` for the process.

    Attributes
    ----------
    max_steps : int
        Output steps of a run, ``simulation.duration / simulation.dt``.  Every
        step keeps each signal and state (8 bytes each, some 35 of them for the
        paper's dynamic loop: 0.6 GB at the default); the python-control back
        end takes about a millisecond a step, the compiled one microseconds.
    max_rk4_steps : int
        RK4 steps of a compiled run (output steps times sub-steps, explicit or
        from the loop's fastest mode), and of a sampled run (frames times the
        sub-steps of a frame).
    max_frame_substeps : int
        RK4 sub-steps over one frame of a block integrated under held inputs
        (a sampled loop's arm, an adaptive estimator's frame, :func:`visctrl.discretise`):
        one sub-step's map is folded over them, so each costs run time at
        every frame, not code.  At the 1 ms sub-step, frames of up to 1 s.
    max_links : int
        Links of an arm (and values of any per-joint list): every link adds
        to the symbolic kinematics and dynamics that each check and run builds.
    min_period_steps : float
        Output steps in one ``reference.period`` at least; a reference faster
        than its sampling is not tracked, and costs the integrator its period.
    max_length : float
        Metres: link lengths and the camera's optical axis.
    max_mass : float
        Kilograms, and kg m^2: link masses and inertias.
    max_pixels : float
        Pixels: any image coordinate (``beta``, the image centre, a screen
        reference, and the image of the arm's reach, ``|alpha| reach + |beta|``)
        and ``|alpha|`` (px/m); at 1e12 px a double still resolves 1e-4 px.
    min_alpha : float
        Smallest ``|alpha|`` and ``|prior_alpha|`` (px/m): the image must move.
    max_gain : float
        Gains and rates of the controller, the joint PD and the identifier; a
        tuning's gain bounds, ``span`` and ``effort``, and its limits (which
        lie within ``1 / max_gain`` and ``max_gain``).
    max_latency_frames : int
        ``camera.latency_frames``: every frame of delay is two states of the camera
        (and of each estimator, which aligns its velocity with the late frame).
    max_jumps : int
        ``camera.jump`` entries: every jump is a switch of the camera's
        expressions and a segment of the integration.
    max_cameras : int
        Cameras of a tuning (``cameras``, ``--theta``, ``--random``): each is a
        rollout in every evaluation of the problem.
    max_iterations : int
        Iterations of a tuning: IPOPT's ``max_iter``, the derivative-free
        baseline's ``max_evals`` and the ``recheck_rounds`` (IPOPT counts in a
        32-bit integer).
    max_grid_points : int
        Points of a tuning's coarse grid baseline, ``grid_points`` to the power
        of the tuned gain names: each point is a rollout at every camera.
    max_runs : int
        Noise draws of a noise study (``runs``, ``--runs``), and runs per law
        of a sweep (``max_runs``, ``--max-runs`` by default).
    max_batch : int
        Runs integrated side by side in one call (a batch's ``chunk``, a
        sweep's ``--chunk``): each holds its states, inputs and outputs over a
        chunk of steps, some 100 kB, while the call runs.
    max_wait_s : float
        Seconds of any timeout (``--connect-timeout``, ``--worker-timeout``):
        a wait longer than a day is no timeout.
    max_file_bytes : int
        Size of a scenario file read by :func:`visctrl.load_scenario`.
    max_depth : int
        Nesting of tables and lists in a scenario file.

    Examples
    --------
    >>> limits().max_links
    20
    >>> from visctrl import SimulationSpec
    >>> previous = set_limits(max_steps=10_000_000)
    >>> SimulationSpec(duration=5000.0).duration
    5000.0
    >>> _ = set_limits(previous)
    """

    max_steps: int = 2_000_000
    max_rk4_steps: int = 100_000_000
    max_frame_substeps: int = 1000
    max_links: int = 20
    min_period_steps: float = 10.0
    max_length: float = 1e3
    max_mass: float = 1e6
    max_pixels: float = 1e12
    min_alpha: float = 1e-6
    max_gain: float = 1e9
    max_latency_frames: int = 100
    max_jumps: int = 1000
    max_cameras: int = 1000
    max_iterations: int = 100_000
    max_grid_points: int = 10_000
    max_runs: int = 1_000_000
    max_batch: int = 4096
    max_wait_s: float = 86_400.0
    max_file_bytes: int = 1 << 20
    max_depth: int = 8

    def __post_init__(self):
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            whole = f.type == "int"
            if whole:
                ok = isinstance(value, (int, np.integer)) and not isinstance(value, bool)
                if not ok and isinstance(value, float) and value.is_integer():
                    value, ok = int(value), True
                value = int(value) if ok else value
            else:
                ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
                value = float(value) if ok else value
            if not ok or not value > 0 or (isinstance(value, float) and not math.isfinite(value)):
                kind = "a whole number" if whole else "a number"
                raise ScenarioError(f"limits.{f.name}: expected {kind} > 0, got {value!r}")
            object.__setattr__(self, f.name, value)
        if self.max_iterations > _MAX_INT32:
            raise ScenarioError(
                f"limits.max_iterations: at most {_MAX_INT32} (IPOPT counts its iterations in "
                f"a 32-bit integer), got {self.max_iterations}"
            )


#: The largest count IPOPT takes.
_MAX_INT32 = 2**31 - 1


#: The limits of this process (:func:`set_limits` replaces them).
LIMITS = Limits()


_LIMITS_ENV = "VISCTRL_LIMITS"


#: The limits a block of checks on this thread reads (:func:`limits_read_once`).
_PINNED = threading.local()


@contextlib.contextmanager
def limits_read_once():
    """Within the block, :func:`limits` gives the limits read at its start.

    A scenario's checks ask for the limits a few ten times, each a read of
    the environment; a batch makes a scenario per run.  Blocks nest (the
    outermost reads), and each thread has its own.
    """
    if getattr(_PINNED, "value", None) is not None:
        yield
        return
    _PINNED.value = limits()
    try:
        yield
    finally:
        _PINNED.value = None


def limits() -> Limits:
    """The limits in force: ``LIMITS``, overridden by ``$VISCTRL_LIMITS`` where set.

    Raises
    ------
    ScenarioError
        If ``VISCTRL_LIMITS`` is malformed (the message names it).
    """
    pinned = getattr(_PINNED, "value", None)
    if pinned is not None:
        return pinned
    text = os.environ.get(_LIMITS_ENV, "").strip()
    if not text:
        return LIMITS
    names = [f.name for f in dataclasses.fields(Limits)]
    changes = {}
    for item in text.replace(",", " ").split():
        name, sep, value = item.partition("=")
        if name not in names or not sep:
            raise ScenarioError(
                f"{_LIMITS_ENV}: {item!r} is not NAME=VALUE with NAME one of {', '.join(names)}"
            )
        try:
            changes[name] = float(value)
        except ValueError:
            raise ScenarioError(f"{_LIMITS_ENV}: {name} = {value!r} is not a number") from None
    try:
        return dataclasses.replace(LIMITS, **changes)
    except ScenarioError as err:
        # "limits.max_steps: ..." as "VISCTRL_LIMITS: max_steps: ...": the name the user wrote.
        raise ScenarioError(f"{_LIMITS_ENV}: {str(err).removeprefix('limits.')}") from None


def set_limits(new: Limits | None = None, /, **changes: float) -> Limits:
    """Replace ``LIMITS`` for this process; return the previous ones.

    Give a whole :class:`Limits`, or the fields to change
    (``set_limits(max_steps=10_000_000)``); ``set_limits(previous)`` restores.
    ``VISCTRL_LIMITS``, where set, still overrides them (:func:`limits`).

    Parameters
    ----------
    new : Limits, optional
        The limits to put in force (positional only); by default the ones
        in force now, changed by ``changes``.
    **changes : float
        Fields of :class:`Limits` to change, each to its new value (the
        field's unit: steps, seconds, bytes, pixels, ...).

    Returns
    -------
    Limits
        The limits replaced, for ``set_limits(previous)``.

    Raises
    ------
    TypeError
        If ``new`` is not a :class:`Limits`, or a keyword is not one of its
        fields.
    ScenarioError
        For a value a limit cannot take, naming the field.

    Examples
    --------
    >>> previous = set_limits(max_links=40)
    >>> limits().max_links, previous.max_links
    (40, 20)
    >>> _ = set_limits(previous)
    """
    global LIMITS
    previous = LIMITS
    if new is not None and not isinstance(new, Limits):
        raise TypeError(f"new: expected a Limits, got {type(new).__name__}")
    LIMITS = dataclasses.replace(new or LIMITS, **changes)
    return previous


def limit_hint(name: str) -> str:
    """How a refusal names the limit ``name`` (a field of :class:`Limits`) and how to raise it.

    Parameters
    ----------
    name : str
        A field of :class:`Limits` (``"max_runs"``).

    Returns
    -------
    str
        ``limits.NAME; raise it with ...`` (``lower`` for a ``min_`` limit),
        to end a refusal's message.

    Raises
    ------
    ValueError
        If ``name`` is not a field of :class:`Limits`.

    Examples
    --------
    >>> limit_hint("max_runs")
    'limits.max_runs; raise it with VISCTRL_LIMITS=max_runs=... or visctrl.scenario.set_limits'
    """
    if name not in _LIMIT_NAMES:
        raise ValueError(f"name: {name!r} is not a limit ({', '.join(_LIMIT_NAMES)})")
    verb = "lower" if name.startswith("min_") else "raise"
    return f"limits.{name}; {verb} it with VISCTRL_LIMITS={name}=... or visctrl.scenario.set_limits"


_LIMIT_NAMES = tuple(f.name for f in dataclasses.fields(Limits))


def check_count(
    key: str,
    count: Any,
    name: str,
    what: str,
    advice: str = "",
    *,
    error: type[VisctrlError] | None = None,
) -> int:
    """``count`` as an int, refused above the limit ``name`` with a message naming ``key``.

    Parameters
    ----------
    key : str
        What the user gave: a scenario key, an argument or an option.
    count : int or float
        The count, checked before the work it counts starts (a float may be
        beyond any int: ``inf`` is refused like any count over the limit).
    name : str
        The field of :class:`Limits` that bounds it.
    what : str
        What is counted, plural (``"cameras"``).
    advice : str, optional
        How to ask for less, put before the limit's name.
    error : type, optional
        The error raised, a :class:`ScenarioError` by default.

    Raises
    ------
    ScenarioError
        ``key: N what, more than LIMIT (advice; limits.NAME; raise it with ...)``.

    Examples
    --------
    >>> check_count("cameras", 12, "max_cameras", "cameras")
    12
    >>> check_count("cameras", 2000, "max_cameras", "cameras")
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: cameras: 2000 cameras, more than 1000 (limits.max_cameras; ...
    """
    bound = getattr(limits(), name)
    if not count <= bound:  # NaN too
        raise (error or ScenarioError)(
            f"{key}: {_count_text(count)} {what}, more than {_count_text(bound)} "
            f"({advice + '; ' if advice else ''}{limit_hint(name)})"
        )
    return int(count)


def check_seconds(key: str, value: Any, *, error: type[VisctrlError] | None = None) -> float:
    """A timeout in seconds: a finite number > 0 and at most ``limits().max_wait_s``.

    Parameters
    ----------
    key : str
        What the user gave (an option such as ``--worker-timeout``, or an
        argument), to start the message of a refusal.
    value : float
        The timeout (s).
    error : type, optional
        The error class raised, :class:`ScenarioError` by default (a
        command's options pass ``UsageError``).

    Returns
    -------
    float
        ``value`` as a float.

    Raises
    ------
    ScenarioError
        (or ``error``) For a value that is not a finite number > 0, or one
        over the limit, naming ``key``.

    Examples
    --------
    >>> check_seconds("--worker-timeout", 60)
    60.0
    >>> check_seconds("--worker-timeout", 1e300)
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: --worker-timeout: 1e+300 s, more than 86400 s (limits...
    """
    ok = isinstance(value, (int, float, np.number)) and not isinstance(value, bool)
    if not (ok and math.isfinite(value) and value > 0):
        raise (error or ScenarioError)(f"{key}: must be a finite number > 0, got {value!r}")
    bound = limits().max_wait_s
    if value > bound:
        raise (error or ScenarioError)(
            f"{key}: {value:g} s, more than {bound:g} s ({limit_hint('max_wait_s')})"
        )
    return float(value)


def _count_text(n: float) -> str:
    """A count as a message shows it: an int in full up to 15 digits, else to three digits."""
    if isinstance(n, (int, np.integer)):
        n = int(n)
        if abs(n) < 10**15:
            return str(n)
        return f"{float(n):.3g}" if n.bit_length() < 1000 else "too many"
    n = float(n)
    if n.is_integer() and abs(n) < 1e7:
        return str(int(n))
    return "too many" if math.isinf(n) else f"{n:.3g}"


#: Longest RK4 sub-step of a block integrated over a frame (s), for accuracy.
MAX_FRAME_SUBSTEP = 1e-3


def held_substeps(dt: float, key: str = "dt") -> int:
    """RK4 sub-steps over a frame of ``dt`` s, each at most :data:`MAX_FRAME_SUBSTEP` (1 ms).

    Refused beyond ``limits().max_frame_substeps`` (a :class:`ScenarioError`
    naming ``key``), before anything is built.

    Parameters
    ----------
    dt : float
        The frame's length (s), over which the inputs are held.
    key : str, default 'dt'
        What gave ``dt`` (a scenario key such as ``camera.frame_rate``, or an
        argument), to name in a refusal.

    Returns
    -------
    int
        The sub-steps, at least 1: ``ceil(dt / MAX_FRAME_SUBSTEP)``.

    Raises
    ------
    ScenarioError
        For more sub-steps than ``limits().max_frame_substeps``.

    Examples
    --------
    >>> held_substeps(0.01), held_substeps(0.0001)
    (10, 1)
    """
    n = dt / MAX_FRAME_SUBSTEP - 1e-9
    n = max(1, math.ceil(n)) if n < 2.0**62 else n  # not a count of any int beyond that
    return check_count(
        key,
        n,
        "max_frame_substeps",
        "RK4 sub-steps a frame",
        f"a frame of {dt:g} s in sub-steps of at most {MAX_FRAME_SUBSTEP:g} s",
    )
