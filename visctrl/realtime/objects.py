"""Per-frame estimators of ``xi`` and the PI law for a robot's control loop (``docs/design.md`` §3).

Each object here is a sampled block of :mod:`visctrl.sampled` run one frame
at a time outside any simulation: ``update`` writes the frame's numbers into
preallocated arrays, makes one call of a CasADi function that gives the
block's output and its next state together, and swaps the two state arrays.
The work per frame is fixed (O(1)) and no array is allocated.  An object
serves one loop: its arrays are not shared between threads.

- :class:`AlgebraicIdentifier` (forms ``paper`` and ``double-integral``) and
  :class:`LeastSquares` are :func:`visctrl.sampled_identifier`: exact
  under a velocity held between frames, for any intervals between frames
  (the identifier keeps the time of the previous frame);
- :class:`GradientEstimator` and :class:`RLSEstimator` are their continuous
  blocks with the inputs held over each frame of a fixed period ``dt``, as in
  a sampled loop (:func:`visctrl.sampled_estimator`);
- :class:`PILaw` is :func:`visctrl.pi_controller` discretised with
  its inputs held over ``dt``; it holds its command on a lost frame.

A frame that did not arrive is given as ``None`` or NaN: the estimators
bridge it and count it.  Times are seconds; pass times that start near zero
(e.g. since the start of the run): a clock reading of days has too few
digits left for the intervals between frames.
"""

from __future__ import annotations

import cmath
import dataclasses
import functools
import math
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..blocks.block import Block, block_of
from ..blocks.controllers import pi_controller
from ..blocks.estimators import gradient_estimator, rls_estimator
from ..errors import ScenarioError
from ..errors import brief as _brief
from ..sampled.held import discretise, frame_step, held_options
from ..sampled.identifier import sampled_identifier
from ..scenario.bounds import held_substeps
from ..scenario.camera import CameraSpec
from ..scenario.sections import ControllerSpec, IdentifierSpec

__all__ = [
    "AlgebraicIdentifier",
    "LeastSquares",
    "GradientEstimator",
    "RLSEstimator",
    "PILaw",
]

# The defaults are the scenario's (one place for them).
_ID = {f.name: f.default for f in dataclasses.fields(IdentifierSpec)}
_CAMERA = {f.name: f.default for f in dataclasses.fields(CameraSpec)}
_PRIOR = _ID["prior_alpha"] * cmath.exp(1j * math.radians(_ID["prior_theta_deg"]))

# The windowed identifier compares times to within 1e-9 of a frame period;
# with frames at arbitrary times, that of a 1 kHz camera (1e-12 s).
_TIME_SCALE_RATE = 1000.0

_INF = math.inf
_NAN = math.nan
_REAL = (int, float, np.integer, np.floating)
_COMPLEX = (complex, np.complexfloating)
_PAIRS = (tuple, list, np.ndarray)
_BOOLS = (bool, np.bool_)
_ESTIMATOR_INPUTS = ("vel",)
_LAW_INPUTS = ("xsd", "dxsd", "xi")


# ----------------------------------------------------------------------------- arguments
def _spec(make: Callable, renames: dict[str, str] | None = None):
    """``make()``, with a scenario error worded for the argument instead of the key."""
    try:
        return make()
    except ScenarioError as err:
        msg = str(err).split(": ", 1)
        key = msg[0].split(".", 1)[-1]
        for old, new in (renames or {}).items():
            key = key.replace(old, new)
        raise ValueError(f"{key}: {msg[1]}") from None


def _real(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, _REAL):
        raise TypeError(f"{name}: expected a real number, got {_brief(value)}")
    return float(value)


def _parts(z):
    """A point's real and imaginary parts, fast; ``TypeError`` or ``ValueError`` if it is none.

    Taken on trust in the frame's hot path: :func:`_point` says what was wanted.
    """
    if isinstance(z, _COMPLEX):
        return z.real, z.imag
    if isinstance(z, _REAL) and z.__class__ is not bool:
        return z, 0.0
    a, b = _pair(z)
    if not (isinstance(a, _REAL) and isinstance(b, _REAL)) or bool in (a.__class__, b.__class__):
        raise TypeError  # an array or a bool, say
    return a, b


def _pair(value):
    """The two items of an ordered pair (a tuple, a list, an array); ``TypeError`` otherwise.

    A mapping or a set of two numbers unpacks too, but in no order a point has.
    """
    if not isinstance(value, _PAIRS):
        raise TypeError
    a, b = value
    return a, b


def _point(name: str, value, *, lost: bool = False) -> complex | None:
    """A number (complex or real) or a pair of real numbers; ``None`` or NaN where ``lost``."""
    if value is None and lost:
        return None
    if isinstance(value, (*_COMPLEX, *_REAL)) and not isinstance(value, bool):
        z = complex(value)
    else:
        try:
            re, im = _pair(value)
            z = complex(_real(name, re), _real(name, im))
        except (TypeError, ValueError):
            what = "a complex number or a pair of real numbers" + (", or None" if lost else "")
            raise TypeError(f"{name}: expected {what}, got {_brief(value)}") from None
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        if lost and (math.isnan(z.real) or math.isnan(z.imag)):
            return None
        lost_too = " (None or NaN: a frame that did not arrive)" if lost else ""
        raise ValueError(f"{name}: must be finite{lost_too}, got {value!r}")
    return z


def _refusal(checks, err: Exception) -> Exception:
    """The error of the first argument check that fails (``err`` if none does).

    ``update`` takes its arguments on trust and asks why only when they fail.
    """
    for check in checks:
        try:
            check()
        except (TypeError, ValueError) as why:
            return why
    return err


def _prior(value) -> complex:
    if isinstance(value, bool) or not isinstance(value, (int, float, complex, np.number)):
        raise TypeError(f"prior: expected a complex number, got {_brief(value)}")
    z = complex(value)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)) or z == 0:
        raise ValueError(f"prior: must be a finite non-zero complex number, got {value!r}")
    return z


def _prior_keys(prior: complex) -> dict[str, float]:
    # The scenario's prior_alpha < 0 and prior_theta_deg: the same xi.
    return {"prior_alpha": -abs(prior), "prior_theta_deg": math.degrees(cmath.phase(-prior))}


def _numbers(**values) -> None:
    for name, value in values.items():
        _real(name, value)


def _period(dt) -> float:
    # discretise's own check, before any block is built.
    return frame_step(_real("dt", dt), 1)[0]


# ----------------------------------------------------------------------------- frames
class _Frames:
    """A sampled block's output and next state in one CasADi call, through fixed buffers.

    Two buffers of the same function read the state from one array and write
    the next state into the other, in turn, so a frame swaps the arrays
    instead of copying or allocating.  The buffer objects are kept for as long
    as the arrays they point into (see :class:`visctrl.blocks.BufferedFunction`).
    The scalars are written and read through memoryviews of the arrays, the
    fastest element access from Python.
    """

    def __init__(self, block: Block, p: np.ndarray, x0: np.ndarray):
        t, x, u = block.t, block.x, block.u
        y, xn = ca.substitute([block.y, block.dx], [block.ts], [t])
        self.function = ca.Function(f"{block.name}_frame", [t, x, u, block.p], [y, xn])
        self.x0 = np.array(x0, dtype=float)
        self._arrays = [np.zeros(1), np.zeros(u.numel()), np.array(p, dtype=float)]
        self._arrays += [np.zeros(y.numel()), self.x0.copy(), self.x0.copy()]
        self.t, self.u, self.p, self.y = (memoryview(a) for a in self._arrays[:4])
        self.x = (memoryview(self._arrays[4]), memoryview(self._arrays[5]))
        self._buffers, triggers = [], []
        for k in (0, 1):
            buf, trigger = self.function.buffer()
            for i, a in enumerate((self.t, self.x[k], self.u, self.p)):
                if len(a):
                    buf.set_arg(i, a)
            buf.set_res(0, self.y)
            if len(self.x[1 - k]):
                buf.set_res(1, self.x[1 - k])
            self._buffers.append(buf)
            triggers.append(trigger)
        self.triggers = tuple(triggers)
        self.k = 0  # self.x[k] is the current state

    def reset(self) -> None:
        self._arrays[4][:] = self.x0
        self.k = 0


def _remember(init):
    """Keep a public constructor's arguments: a copy or a pickle is built anew from them."""

    @functools.wraps(init)
    def wrapper(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self._given = (args, kwargs)

    return wrapper


def _rebuilt(cls, args, kwargs, state):
    obj = cls(*args, **kwargs)
    f = obj._frames
    np.asarray(f.x[0])[:] = state["x"]  # views of the buffers' arrays
    np.asarray(f.p)[:] = state["p"]
    for key in ("_last", "_z_pending", "_count", "_skipped"):
        setattr(obj, key, state[key])
    return obj


class _Realtime:
    """What the per-frame objects share: the frames, the clock, the counters.

    A copy (``copy.copy``, ``copy.deepcopy``) or a pickle is a new object in
    the same state, with buffers of its own.
    """

    def __init__(self, block: Block, p, x0, held: tuple[str, str], z_ref):
        self._block = block
        self._frames = _Frames(block, p, x0)
        self._held = tuple(block.states.index(s) for s in held)
        self._z_at = block.params.index("z_ref_0") if "z_ref_0" in block.params else None
        self._z_given = z_ref is not None
        if z_ref is not None:
            z = _point("z_ref", z_ref)
            self._frames.p[self._z_at] = z.real
            self._frames.p[self._z_at + 1] = z.imag
        self.reset()

    def reset(self) -> None:
        """Back to the state at construction: the counters at zero, as if no frame had come."""
        self._frames.reset()
        self._last = -_INF
        self._z_pending = self._z_at is not None and not self._z_given
        self._count = 0
        self._skipped = 0

    def __reduce__(self):
        f = self._frames
        state = {"x": np.array(f.x[f.k]), "p": np.array(f.p)}
        state.update({key: getattr(self, key) for key in ("_last", "_z_pending", "_count")})
        state["_skipped"] = self._skipped
        args, kwargs = self._given
        return (_rebuilt, (type(self), args, kwargs, state))

    @property
    def frames(self) -> int:
        """Calls of ``update`` since construction or :meth:`reset`."""
        return self._count

    @property
    def frames_skipped(self) -> int:
        """Frames that did not arrive (``None`` or not finite), bridged or held over."""
        return self._skipped

    def _frame(self, t, xs, points: tuple, names: tuple[str, ...]) -> complex:
        """One frame: ``xs`` (may be lost), then ``points`` into the inputs, then the flag.

        The inputs are ``xm``, each of ``points`` and ``frame``, in that order,
        for the estimators and for the law alike.  The arguments are taken on
        trust and checked only when they fail (:func:`_refusal`); a refused
        frame changes nothing.
        """
        f = self._frames
        u = f.u
        try:
            # A bool compares as a number, but is no time (a float, the usual one, is).
            if not self._last < t < _INF or (t.__class__ is not float and t.__class__ in _BOOLS):
                raise ValueError
            # A complex point (the usual one) is read inline: this is the hot path.
            if isinstance(xs, _COMPLEX):
                re, im = xs.real, xs.imag
            else:
                re, im = (_NAN, _NAN) if xs is None else _parts(xs)
            n = 2
            for z in points:
                a, b = (z.real, z.imag) if isinstance(z, _COMPLEX) else _parts(z)
                if not (a - a == 0.0 and b - b == 0.0):
                    raise ValueError
                u[n] = a
                u[n + 1] = b
                n += 2
            arrived = re - re == 0.0 and im - im == 0.0
            if not arrived and re == re and im == im:
                raise ValueError  # infinite, not lost (lost is None or NaN)
            f.t[0] = t
        except (TypeError, ValueError) as err:
            checks = [lambda: self._time_error(t), lambda: _point("xs", xs, lost=True)]
            checks += [
                lambda z=z, name=name: _point(name, z)
                for z, name in zip(points, names, strict=True)
            ]
            raise _refusal(checks, err) from None
        if arrived:
            if self._z_pending:
                f.p[self._z_at] = re
                f.p[self._z_at + 1] = im
                self._z_pending = False
            u[0] = re
            u[1] = im
            u[n] = 1.0
        else:
            u[0] = u[1] = u[n] = 0.0
            self._skipped += 1
        k = f.k
        f.triggers[k]()
        f.k = 1 - k
        self._last = t
        self._count += 1
        y = f.y
        return complex(y[0], y[1])

    def _state(self, i: int) -> float:
        f = self._frames
        return f.x[f.k][i]

    def _value(self) -> complex:
        i, j = self._held
        return complex(self._state(i), self._state(j))

    def _time_error(self, t):
        t = _real("t", t)
        if not math.isfinite(t):
            raise ValueError(f"t: must be a finite time (s), got {t!r}")
        if not t > self._last:
            raise ValueError(
                f"t: must be later than the previous frame's ({self._last:g} s), got {t!r}"
            )


class _Estimator(_Realtime):
    """``update(t, xs, vel) -> xi``, the estimators' frame."""

    def update(self, t: float, xs, vel) -> complex:
        """Take the frame measured at ``t`` and return the estimate of ``xi``.

        Parameters
        ----------
        t : float
            Time the frame was measured (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px); ``None`` or NaN for a frame that did
            not arrive (skipped and counted in :attr:`frames_skipped`).
        vel : complex or pair of float
            The task-space velocity held since the previous call (m/s).

        Returns
        -------
        complex
            The estimate of ``xi`` after this frame.

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, or a
            time that does not increase.
        """
        return self._frame(t, xs, (vel,), _ESTIMATOR_INPUTS)

    @property
    def estimate(self) -> complex:
        """The last estimate of ``xi`` (the prior before the first frame)."""
        return self._value()


# ----------------------------------------------------------------------------- windowed
class _Windowed(_Estimator):
    def __init__(
        self, form, t0, delta, prior, guard, reset, reset_window, reset_threshold, noise_px, z_ref
    ):
        _numbers(
            t0=t0,
            delta=delta,
            guard=guard,
            reset_window=reset_window,
            reset_threshold=reset_threshold,
            noise_px=noise_px,
        )
        prior = _prior(prior)
        spec = _spec(
            lambda: IdentifierSpec(
                form=form,
                t0=t0,
                delta=delta,
                guard=guard,
                reset=reset,
                reset_window=reset_window,
                reset_threshold=reset_threshold,
                **_prior_keys(prior),
            ),
            {"prior_alpha": "prior", "prior_theta_deg": "prior"},
        )
        if spec.reset != "never" and spec.reset_window <= spec.delta:
            # Restarted before it is delta old, a window never gives an estimate.
            raise ValueError(
                f"reset_window: {reset_window!r} s leaves a window no time to give an estimate; "
                f"it must be longer than delta ({delta!r} s) by a few frames"
            )
        camera = _spec(lambda: CameraSpec(frame_rate=_TIME_SCALE_RATE, noise_px=noise_px))
        block = block_of(sampled_identifier(spec, camera))
        p, x0 = block.p_values, block.x0.copy()
        hold = block.states.index("hold_0")
        x0[hold : hold + 2] = prior.real, prior.imag
        self._on = block.states.index("on")
        self._resets = block.states.index("resets")
        super().__init__(block, p, x0, ("hold_0", "hold_1"), z_ref)

    @property
    def resets(self) -> int:
        """Restarts of the window: by the ``reset`` rule and by :meth:`restart`."""
        return int(self._state(self._resets))

    def restart(self) -> None:
        """Begin a new window at the next frame that arrives (the paper's Remark 2).

        The last estimate is held until the new window is ``delta`` old; the
        restart is counted in :attr:`resets`.  :meth:`reset` instead forgets
        everything.
        """
        f = self._frames
        x = f.x[f.k]
        if x[self._on] > 0.5:
            x[self._on] = 0.0
            x[self._resets] += 1.0


class AlgebraicIdentifier(_Windowed):
    """The algebraic identifier of ``xi``, one frame at a time (paper §4).

    The exact discrete identifier of a sampled loop
    (:func:`visctrl.sampled_identifier`) with no latency: each frame
    is taken at the time given to :meth:`update`, with the velocity held since
    the previous one, so frames need not be evenly spaced.  Under a held
    velocity the end point moves linearly between frames and the estimate is
    exact to rounding from ``t0 + delta`` on.

    Parameters
    ----------
    t0 : float
        Start of the estimation (s).
    delta : float
        Length of the window (s) before the estimate replaces the prior.
    prior : complex
        The estimate before ``t0 + delta`` (px/m).
    form : {'paper', 'double-integral'}
        The paper's form or the double-integral one.
    guard : float
        The estimate is held while its denominator is below ``guard`` times
        its scale (0: no guard).
    reset : {'never', 'periodic', 'residual'}
        Restart the window every ``reset_window`` s, or when the frames miss
        the identified model by more than ``reset_threshold`` times the noise
        level for a few frames running (tested once a window is
        ``reset_window`` old).  The last good estimate is held meanwhile.
    reset_window, reset_threshold : float
        See ``reset``.
    noise_px : float
        The measurement's standard deviation per axis (px), rounding
        included, for ``residual``: with 0 the threshold is that of a
        noise-free camera (``reset_threshold`` times 1e-3 px).
    z_ref : complex or pair, optional
        Constant taken off the measurements in the sums (px), for rounding;
        by default the first frame that arrives.

    Examples
    --------
    >>> xi = -400 * complex(0.866, 0.5)  # px/m
    >>> ident = AlgebraicIdentifier(prior=-400)
    >>> w, v = 0j, 0.1 + 0.05j  # end point (m), held velocity (m/s)
    >>> for k in range(8):
    ...     t = 0.001 * k
    ...     xi_hat = ident.update(t, 320 + 240j + xi * w, v)
    ...     w += 0.001 * v
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10
    True
    >>> xi_hat = ident.update(0.008, None, v)  # a lost frame: bridged
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10, ident.frames_skipped
    (True, 1)
    """

    @_remember
    def __init__(
        self,
        t0: float = _ID["t0"],
        delta: float = _ID["delta"],
        prior: complex = _PRIOR,
        form: str = _ID["form"],
        guard: float = _ID["guard"],
        reset: str = _ID["reset"],
        reset_window: float = _ID["reset_window"],
        reset_threshold: float = _ID["reset_threshold"],
        noise_px: float = _CAMERA["noise_px"],
        z_ref=None,
    ):
        if form not in ("paper", "double-integral"):
            raise ValueError(
                f"form: unknown value {form!r}; expected one of paper, double-integral "
                f"(LeastSquares, GradientEstimator and RLSEstimator are the other estimators)"
            )
        super().__init__(
            form, t0, delta, prior, guard, reset, reset_window, reset_threshold, noise_px, z_ref
        )


class LeastSquares(_Windowed):
    """Least squares of the frames on the integrated velocity, one frame at a time.

    The ``least-squares`` form of :func:`visctrl.sampled_identifier`:
    ``z = c + xi w`` fitted to the frames, ``w`` the end point's displacement
    under the held velocities; exact without noise from ``t0 + delta`` on,
    and the efficient estimator under white pixel noise.

    Parameters
    ----------
    t0, delta, prior, guard, reset, reset_window, reset_threshold, noise_px, z_ref
        As for :class:`AlgebraicIdentifier`.

    Examples
    --------
    >>> xi = -400 * complex(0.866, 0.5)
    >>> ls = LeastSquares(prior=-400)
    >>> w, v = 0j, 0.1 - 0.05j
    >>> for k in range(8):
    ...     xi_hat = ls.update(0.001 * k, 320 + 240j + xi * w, v)
    ...     w += 0.001 * v
    >>> abs(xi_hat - xi) / abs(xi) < 1e-10
    True
    """

    @_remember
    def __init__(
        self,
        t0: float = _ID["t0"],
        delta: float = _ID["delta"],
        prior: complex = _PRIOR,
        guard: float = _ID["guard"],
        reset: str = _ID["reset"],
        reset_window: float = _ID["reset_window"],
        reset_threshold: float = _ID["reset_threshold"],
        noise_px: float = _CAMERA["noise_px"],
        z_ref=None,
    ):
        super().__init__(
            "least-squares",
            t0,
            delta,
            prior,
            guard,
            reset,
            reset_window,
            reset_threshold,
            noise_px,
            z_ref,
        )


# ----------------------------------------------------------------------------- held inputs
def _held_estimator(sys, dt: float, prior: complex) -> Block:
    """An estimator block with its inputs held over each frame, as in a sampled loop."""
    return discretise(block_of(sys), dt, **held_options(dt, prior))


class _Adaptive(_Estimator):
    def __init__(self, factory, dt, prior, z_ref, **keys):
        dt = _period(dt)
        held_substeps(dt)  # counted before the frame's sub-steps are built
        _numbers(**keys)
        prior = _prior(prior)
        form = "rls" if factory is rls_estimator else "gradient"
        spec = _spec(
            lambda: IdentifierSpec(form=form, **keys, **_prior_keys(prior)),
            {"prior_alpha": "prior", "prior_theta_deg": "prior"},
        )
        block = _held_estimator(factory(spec), dt, prior)
        x0 = block.x0.copy()
        for label, value in (("xi_0", prior.real), ("xi_1", prior.imag)):
            x0[block.states.index(label)] = value
        super().__init__(block, block.p_values, x0, ("hold_xi_0", "hold_xi_1"), z_ref)
        self.dt = dt


class GradientEstimator(_Adaptive):
    """The normalized-gradient estimator of ``xi``, one frame of ``dt`` at a time.

    Its continuous block (:func:`visctrl.gradient_estimator`) with
    the frame's measurement and velocity held over the next ``dt``, integrated
    by RK4 (sub-steps of at most 1 ms), as in a sampled loop: frames are taken
    to come every ``dt``.  The estimate is held over a lost frame.

    Parameters
    ----------
    dt : float
        Frame period (s).
    t0 : float
        Start of the adaptation (s).
    prior : complex
        The initial estimate (px/m).
    filter_rate, gain, normalization : float
        The swapping filters' pole (1/s), the gradient's rate (1/s) and its
        normalization (m^2).
    z_ref : complex or pair, optional
        Constant taken off the measurements (px); by default the first frame
        that arrives, so that the filters start matched to it.

    Examples
    --------
    >>> est = GradientEstimator(0.001, prior=-400, gain=200.0)
    >>> est.update(0.0, (320.0, 240.0), (0.0, 0.0))
    (-400+0j)
    >>> est.dt, est.frames
    (0.001, 1)
    """

    @_remember
    def __init__(
        self,
        dt: float,
        t0: float = _ID["t0"],
        prior: complex = _PRIOR,
        filter_rate: float = _ID["filter_rate"],
        gain: float = _ID["gain"],
        normalization: float = _ID["normalization"],
        z_ref=None,
    ):
        super().__init__(
            gradient_estimator,
            dt,
            prior,
            z_ref,
            t0=t0,
            filter_rate=filter_rate,
            gain=gain,
            normalization=normalization,
        )


class RLSEstimator(_Adaptive):
    """Recursive least squares with forgetting, one frame of ``dt`` at a time.

    Its continuous block (:func:`visctrl.rls_estimator`) with the
    inputs held over each frame, like :class:`GradientEstimator`.

    Parameters
    ----------
    dt : float
        Frame period (s).
    t0 : float
        Start of the adaptation (s).
    prior : complex
        The initial estimate (px/m).
    filter_rate : float
        The swapping filters' pole (1/s).
    forgetting : float
        In (0, 1]: the weight kept of data one second old.
    p0 : float
        Initial gain (1/(m^2 s)).
    z_ref : complex or pair, optional
        As for :class:`GradientEstimator`.

    Examples
    --------
    >>> est = RLSEstimator(0.002, prior=-400 - 100j)
    >>> est.update(0.0, None, 0j), est.frames_skipped
    ((-400-100j), 1)
    """

    @_remember
    def __init__(
        self,
        dt: float,
        t0: float = _ID["t0"],
        prior: complex = _PRIOR,
        filter_rate: float = _ID["filter_rate"],
        forgetting: float = _ID["forgetting"],
        p0: float = _ID["p0"],
        z_ref=None,
    ):
        super().__init__(
            rls_estimator,
            dt,
            prior,
            z_ref,
            t0=t0,
            filter_rate=filter_rate,
            forgetting=forgetting,
            p0=p0,
        )


# ----------------------------------------------------------------------------- law
def _gains(name: str, value) -> tuple[float, float]:
    if isinstance(value, _REAL) and not isinstance(value, bool):
        return (float(value), float(value))
    try:
        a, b = _pair(value)
    except (TypeError, ValueError):
        what = "a gain or a pair of gains"
        raise TypeError(f"{name}: expected {what}, got {_brief(value)}") from None
    return (_real(name, a), _real(name, b))


class PILaw(_Realtime):
    """The certainty-equivalence PI law of eq. (12), one frame of ``dt`` at a time.

    :func:`visctrl.pi_controller` with its inputs held over each
    frame (the discrete law of a sampled loop):
    ``u_k = (dxsd_k - K1 e_k - K0 I_k) / xi_k`` with ``e_k = xs_k - xsd_k``
    and ``I_{k+1} = I_k + dt e_k``.  On a frame that did not arrive the
    integral stands still and the last command is held (zero before the
    first frame).

    Parameters
    ----------
    k1, k0 : float or pair of float
        Proportional and integral gains (1/s, 1/s^2), per axis or for both.
    dt : float
        Frame period (s).

    Examples
    --------
    >>> law = PILaw(10.0, 25.0, 0.001)
    >>> law.update(0.0, 101 + 50j, 100 + 50j, 0j, -400 + 0j)  # (0 - 10 * 1) / -400
    (0.025+0j)
    >>> law.update(0.001, None, 100 + 50j, 0j, -400 + 0j), law.frames_skipped
    ((0.025+0j), 1)
    """

    @_remember
    def __init__(self, k1, k0, dt: float):
        k1, k0 = _gains("k1", k1), _gains("k0", k0)
        dt = _period(dt)
        spec = _spec(lambda: ControllerSpec(k1=k1, k0=k0))
        sys = pi_controller(spec)
        block = discretise(block_of(sys), dt, **held_options(dt))
        super().__init__(block, block.p_values, block.x0, ("hold_u_0", "hold_u_1"), None)
        self.dt = dt

    @property
    def command(self) -> complex:
        """The last command ``u`` (m/s), zero before the first frame."""
        return self._value()

    def update(self, t: float, xs, xsd, dxsd, xi) -> complex:
        """Take the frame measured at ``t`` and return the command ``u`` to hold until the next.

        Parameters
        ----------
        t : float
            Time of the frame (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px); ``None`` or NaN where the frame did
            not arrive (the last command is held).
        xsd, dxsd : complex or pair of float
            The desired image point (px) and its velocity (px/s).
        xi : complex or pair of float
            The estimate of ``xi`` (px/m).

        Returns
        -------
        complex
            The task-space velocity command (m/s).

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, or a
            time that does not increase.
        """
        return self._frame(t, xs, (xsd, dxsd, xi), _LAW_INPUTS)
