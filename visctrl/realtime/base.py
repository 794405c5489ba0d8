"""The per-frame contract: a sampled block run one frame at a time (``docs/realtime.md``).

:class:`FrameEstimator` (``update(t, xs, vel) -> xi``) and :class:`FrameLaw`
(``update(t, xs, ...) -> u``) run any sampled block with the ports of an
estimator or a law: ``update`` writes the frame's numbers into preallocated
arrays, makes one call of a CasADi function that gives the block's output and
its next state together, and swaps the two state arrays.  The work per frame
is fixed (O(1)) and no array is allocated.  An object serves one loop: its
arrays are not shared between threads.

A frame that did not arrive is given as ``None`` or NaN: the estimators
bridge it, the laws hold their command, and both count it.  Times are
seconds; pass times that start near zero (e.g. since the start of the run): a
clock reading of days has too few digits left for the intervals between
frames.
"""

from __future__ import annotations

import cmath
import copy
import functools
import math
import warnings
from collections.abc import Callable

import casadi as ca
import numpy as np

from ..backends import jit
from ..blocks.block import Block
from ..errors import ScenarioError, user_stacklevel
from ..errors import brief as _brief
from ..registry.entries import PI_START_PARAMS
from ..sampled.held import frame_step
from .image import Handedness

__all__ = ["FrameObject", "FrameEstimator", "FrameLaw"]

_INF = math.inf
_NAN = math.nan
_REAL = (int, float, np.integer, np.floating)
_COMPLEX = (complex, np.complexfloating)
_PAIRS = (tuple, list, np.ndarray)
_BOOLS = (bool, np.bool_)


# ----------------------------------------------------------------------------- arguments
def spec_of(make: Callable, renames: dict[str, str] | None = None):
    """``make()``, with a scenario error worded for the argument instead of the key."""
    try:
        return make()
    except ScenarioError as err:
        msg = str(err).split(": ", 1)
        key = msg[0].split(".", 1)[-1]
        for old, new in (renames or {}).items():
            key = key.replace(old, new)
        raise ValueError(f"{key}: {msg[1]}") from None


def real(name: str, value) -> float:
    """``value`` as a float; a ``TypeError`` naming ``name`` if it is no real number."""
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
    a, b = pair(z)
    if not (isinstance(a, _REAL) and isinstance(b, _REAL)) or bool in (a.__class__, b.__class__):
        raise TypeError  # an array or a bool, say
    return a, b


def pair(value):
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
            re, im = pair(value)
            z = complex(real(name, re), real(name, im))
        except (TypeError, ValueError):
            what = "a complex number or a pair of real numbers" + (", or None" if lost else "")
            raise TypeError(f"{name}: expected {what}, got {_brief(value)}") from None
    if not (math.isfinite(z.real) and math.isfinite(z.imag)):
        if lost and (math.isnan(z.real) or math.isnan(z.imag)):
            return None
        lost_too = " (None or NaN: a frame that did not arrive)" if lost else ""
        raise ValueError(f"{name}: must be finite{lost_too}, got {value!r}")
    return z


def _vector(name: str, value, n: int) -> np.ndarray:
    """``n`` finite real numbers (a sequence or an array of any shape, read by rows)."""
    try:
        a = np.asarray(value, dtype=float).reshape(-1)
        if isinstance(value, (str, bytes, dict, set)) or a.size != n:
            raise TypeError
        items = np.asarray(value, dtype=object).reshape(-1)
        if any(isinstance(v, _BOOLS) for v in items):
            raise TypeError
    except (TypeError, ValueError):
        raise TypeError(f"{name}: expected {n} real numbers, got {_brief(value)}") from None
    if not np.isfinite(a).all():
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return a


def _is_zero(name: str, z) -> bool:
    """Whether the point ``z`` is zero (``False`` for what is no point: its check names it)."""
    if z.__class__ is complex:
        return z == 0
    try:
        return _point(name, z) == 0
    except (TypeError, ValueError):
        return False


def zero_xi(xi) -> ValueError:
    """The error of a law given ``xi = 0``, which it divides by."""
    return ValueError(f"xi: must be non-zero (the law divides by it), got {xi!r}")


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


def prior_of(value) -> complex:
    """A prior ``xi0``: a finite non-zero complex number (``prior`` in the messages)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, complex, np.number)):
        raise TypeError(f"prior: expected a complex number, got {_brief(value)}")
    z = complex(value)
    if not (math.isfinite(z.real) and math.isfinite(z.imag)) or z == 0:
        raise ValueError(f"prior: must be a finite non-zero complex number, got {value!r}")
    return z


def prior_keys(prior: complex) -> dict[str, float]:
    """The scenario's ``prior_alpha < 0`` and ``prior_theta_deg`` of the same ``xi``."""
    return {"prior_alpha": -abs(prior), "prior_theta_deg": math.degrees(cmath.phase(-prior))}


def period(dt) -> float:
    """A frame period: :func:`visctrl.discretise`'s own check, before any block is built."""
    return frame_step(real("dt", dt), 1)[0]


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

    def __init__(self, block: Block, p: np.ndarray, x0: np.ndarray, *, compiled: bool = False):
        t, x, u = block.t, block.x, block.u
        y, xn = ca.substitute([block.y, block.dx], [block.ts], [t])
        self.function = ca.Function(f"{block.name}_frame", [t, x, u, block.p], [y, xn])
        fn = self.function
        if compiled:
            fn, compiled = jit.compiled_or_virtual(fn, stacklevel=4)
        self.compiled = compiled
        self.x0 = np.array(x0, dtype=float)
        self._arrays = [np.zeros(1), np.zeros(u.numel()), np.array(p, dtype=float)]
        self._arrays += [np.zeros(y.numel()), self.x0.copy(), self.x0.copy()]
        self.t, self.u, self.p, self.y = (memoryview(a) for a in self._arrays[:4])
        self.x = (memoryview(self._arrays[4]), memoryview(self._arrays[5]))
        self._buffers, triggers = [], []
        for k in (0, 1):
            buf, trigger = fn.buffer()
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
        # The output before any frame: a lost frame's, from the initial state
        # (the next state it writes into the other array is not kept).
        self.triggers[0]()
        self.y0 = np.array(self._arrays[3])

    def reset(self) -> None:
        self._arrays[4][:] = self.x0
        self._arrays[3][:] = self.y0
        self.k = 0


#: What a per-frame estimator says, once, where the frames follow a mirror image.
MIRROR = (
    "xs: the frames follow a mirror image of the arm's motion (xi conj(w) + beta), which no "
    "xi represents: give image points with y up, xs = column - 1j * row (visctrl.image_point)"
)


def remember(init):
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
    np.asarray(f.y)[:] = state["y"]
    obj._restore(state["kept"])
    return obj


def mean_velocity(w: complex, w_last: complex | None, t, t_last: float) -> complex:
    """The end point's mean velocity since the previous frame: its displacement over the time.

    Zero at the first frame (``w_last`` None); a time that cannot divide is
    left to the frame's own check, which names it.
    """
    if w_last is None:
        return 0j
    try:
        return (w - w_last) / (float(t) - t_last)
    except (TypeError, ValueError, ZeroDivisionError):
        return 0j


class FrameObject:
    """A sampled block run one frame at a time: the frames, the clock, the counters.

    The block's inputs are ``xm`` (the frame), then the other signals in its
    order, then ``frame[0]`` (1 where the frame arrived), which this object
    sets.  A copy (``copy.copy``, ``copy.deepcopy``) or a pickle is a new
    object in the same state, with buffers of its own.

    Parameters
    ----------
    block : Block
        A sampled block (:func:`visctrl.discretise`, or an entry's per-frame form).
    p, x0 : array_like
        Its parameters and initial state.
    z_ref : complex or pair, optional
        Its ``z_ref_0``, ``z_ref_1`` parameters, if it has them; by default
        the first frame that arrives.
    """

    #: Where a bumpless law's start offsets come from (see :class:`FrameLaw`).
    _start_at: tuple[int, int, int] | None = None
    #: The frame period the block was made for (s), if it assumes one (a law
    #: held over ``dt``, an estimator that steps by it): the first two
    #: frames' interval is held to it.
    _period: float | None = None
    #: Whether the frame map is compiled through the system C compiler
    #: (``None``: where one is found); a single object's is not, its frame
    #: costing less than a compile (:class:`~visctrl.realtime.FrameServo` is).
    _compile: bool | None = False

    def __init__(self, block: Block, p, x0, z_ref=None):
        kinds = [s.split("[", 1)[0] for s in block.inputs]
        if "xm" not in kinds or kinds[-1] != "frame":
            raise ValueError(
                f"block: a per-frame block reads xm and ends with frame[0], got {block.inputs}"
            )
        self._block = block
        compiled = self._compile
        if compiled is None:
            compiled = jit.compiler() is not None
        self._frames = _Frames(block, p, x0, compiled=compiled)
        self._xs_at = kinds.index("xm")
        order = [k for k in dict.fromkeys(kinds) if k not in ("xm", "frame")]
        self.inputs = tuple(order)
        self._slots = tuple((kinds.index(k), kinds.count(k)) for k in order)
        self._flag_at = len(kinds) - 1
        # The usual layout (xm first, then pairs, then the flag) has a faster path.
        pairs_after = [(2 + 2 * j, 2) for j in range(len(order))]
        self._pairs = self._xs_at == 0 and list(self._slots) == pairs_after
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
        self._start_pending = self._start_at is not None
        self._count = 0
        self._skipped = 0
        self._interval_pending = self._period is not None

    def __reduce__(self):
        f = self._frames
        state = {"x": np.array(f.x[f.k]), "p": np.array(f.p), "y": np.array(f.y)}
        state["kept"] = self._kept()
        args, kwargs = self._given
        return (_rebuilt, (type(self), args, kwargs, state))

    def _kept(self) -> dict:
        # What a copy takes beside the block's arrays.
        keys = ("_last", "_z_pending", "_start_pending", "_count", "_skipped", "_interval_pending")
        return {key: getattr(self, key) for key in keys}

    def _restore(self, kept: dict) -> None:
        for key, value in kept.items():
            setattr(self, key, value)

    @property
    def frames(self) -> int:
        """Calls of ``update`` since construction or :meth:`reset`."""
        return self._count

    @property
    def frames_skipped(self) -> int:
        """Frames that did not arrive (``None`` or not finite), bridged or held over."""
        return self._skipped

    @property
    def state(self) -> dict[str, float]:
        """The block's state by label (a copy)."""
        f = self._frames
        return dict(zip(self._block.states, np.array(f.x[f.k]).tolist(), strict=True))

    @property
    def output(self) -> dict[str, float]:
        """The block's last output by label (before any frame: a lost frame's)."""
        return dict(zip(self._block.outputs, np.array(self._frames.y).tolist(), strict=True))

    def _frame(self, t, xs, points: tuple, names: tuple[str, ...]):
        """One frame: ``xs`` (may be lost), then ``points`` into the inputs, then the flag.

        The arguments are taken on trust and checked only when they fail
        (:func:`_refusal`); a refused frame changes nothing.
        """
        f = self._frames
        u = f.u
        slots = self._slots
        try:
            # A bool compares as a number, but is no time (a float, the usual one, is).
            if not self._last < t < _INF or (t.__class__ is not float and t.__class__ in _BOOLS):
                raise ValueError
            # A complex point (the usual one) is read inline: this is the hot path.
            if isinstance(xs, _COMPLEX):
                re, im = xs.real, xs.imag
            else:
                re, im = (_NAN, _NAN) if xs is None else _parts(xs)
            if len(points) != len(slots):
                raise TypeError
            if self._pairs:
                n = 2
                for z in points:
                    a, b = (z.real, z.imag) if isinstance(z, _COMPLEX) else _parts(z)
                    if not (a - a == 0.0 and b - b == 0.0):
                        raise ValueError
                    u[n] = a
                    u[n + 1] = b
                    n += 2
            else:
                for (at, size), z in zip(slots, points):  # noqa: B905 (counted above)
                    if size == 2:
                        a, b = (z.real, z.imag) if isinstance(z, _COMPLEX) else _parts(z)
                        if not (a - a == 0.0 and b - b == 0.0):
                            raise ValueError
                        u[at] = a
                        u[at + 1] = b
                    else:
                        u[at : at + size] = memoryview(_vector("", z, size))
            arrived = re - re == 0.0 and im - im == 0.0
            if not arrived and re == re and im == im:
                raise ValueError  # infinite, not lost (lost is None or NaN)
            f.t[0] = t
        except (TypeError, ValueError) as err:
            checks = [lambda: self._time_error(t), lambda: _point("xs", xs, lost=True)]
            if len(points) != len(slots):
                n = len(slots)
                what = f"{n} input{'s' if n != 1 else ''} after xs ({', '.join(names)})"
                checks.append(lambda: _raise(TypeError(f"{names[0]}: expected {what}")))
            checks += [
                (lambda z=z, name=name: _point(name, z))
                if size == 2
                else (lambda z=z, name=name, size=size: _vector(name, z, size))
                for z, name, (_, size) in zip(points, names, slots)  # noqa: B905
            ]
            raise _refusal(checks, err) from None
        i = self._xs_at
        if arrived:
            if self._z_pending:
                f.p[self._z_at] = re
                f.p[self._z_at + 1] = im
                self._z_pending = False
            if self._start_pending:
                xsd, dxsd, at = self._start_at
                f.p[at] = re - u[xsd]
                f.p[at + 1] = im - u[xsd + 1]
                f.p[at + 2] = u[dxsd]
                f.p[at + 3] = u[dxsd + 1]
                self._start_pending = False
            u[i] = re
            u[i + 1] = im
            u[self._flag_at] = 1.0
        else:
            u[i] = u[i + 1] = u[self._flag_at] = 0.0
            self._skipped += 1
        if self._interval_pending and self._count:
            # The camera's rate against the block's dt, from the frames' first
            # interval (a frame refused after this is still a frame of it).
            self._interval_pending = False
            self._check_interval(t - self._last)
        k = f.k
        f.triggers[k]()
        f.k = 1 - k
        self._last = t if t.__class__ is float else float(t)  # not the caller's array
        self._count += 1
        return f.y

    def _check_interval(self, interval: float) -> None:
        # A law's integral (and a late camera's prediction, an estimator's
        # update) steps by its dt a frame: frames at another rate scale its
        # gains, with no other sign.
        dt = self._period
        if abs(interval - dt) > INTERVAL_RTOL * dt:
            warnings.warn(
                f"t: frames {interval * 1e3:.4g} ms apart, where {type(self).__name__} was "
                f"made for dt = {dt * 1e3:.4g} ms, by which it steps each frame; give dt the "
                f"camera's frame period",
                RuntimeWarning,
                stacklevel=user_stacklevel(),
            )

    def _time_error(self, t):
        t = real("t", t)
        if not math.isfinite(t):
            raise ValueError(f"t: must be a finite time (s), got {t!r}")
        if not t > self._last:
            raise ValueError(
                f"t: must be later than the previous frame's ({self._last:g} s), got {t!r}"
            )


#: How far (relative) the first two frames' interval may be from a law's dt
#: before it is told: a camera's timestamps jitter, a dt copied from another
#: rate is off by a factor.
INTERVAL_RTOL = 0.1


def _raise(err: Exception):
    raise err


class FrameEstimator(FrameObject):
    """An estimator one frame at a time: ``update(t, xs, vel) -> xi``.

    The contract every per-frame estimator keeps (as do-mpc's
    ``Estimator.make_step``): :meth:`update` takes a frame and returns the
    estimate of ``xi``; :attr:`estimate` is the last one (the prior before any
    frame); :meth:`restart` begins estimating anew, :meth:`reset` returns to
    the state at construction; :attr:`frames`, :attr:`frames_skipped`,
    :attr:`resets` count; :attr:`state` and :attr:`output` show the block.
    An estimator of the whole image Jacobian gives it as :attr:`jacobian`;
    a windowed identifier its running estimate of the pixel noise as
    :attr:`noise_estimate`.  The block's outputs are ``xi`` first, and
    ``jac`` if it has it.

    Parameters
    ----------
    block : Block
        A sampled block with the ports of ``FrameObject``.
    p, x0 : array_like
        Its parameters and initial state.
    z_ref : complex or pair, optional
        Its ``z_ref_0``, ``z_ref_1`` parameters, if it has them; by default
        the first frame that arrives.
    """

    def reset(self) -> None:
        """Back to the state at construction: the counters at zero, as if no frame had come."""
        super().reset()
        self._w_last = None
        self._hand = Handedness()
        # An estimator of the whole image Jacobian represents a mirror too: no check.
        self._any_hand = "jac[0]" in self._block.outputs

    def _kept(self) -> dict:
        # A copy of the check of its own: a copy goes on alone.
        return {**super()._kept(), "_w_last": self._w_last, "_hand": copy.deepcopy(self._hand)}

    def update(self, t: float, xs, vel=None, *, position=None) -> complex:
        """Take the frame measured at ``t`` and return the estimate of ``xi``.

        Parameters
        ----------
        t : float
            Time the frame was measured (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px), ``x`` right and ``y`` up
            (:func:`visctrl.image_point` from an image's column and row);
            ``None`` or NaN for a frame that did not arrive (skipped and
            counted in :attr:`frames_skipped`).
        vel : complex or pair of float
            The end point's velocity over the time since the previous call
            (m/s): its displacement over that time, which the command held
            over the frame is for a kinematic arm.  Give ``vel`` or ``position``.
        position : complex or pair of float, optional
            The end point's position (m) at ``t``, measured with the frame
            (:func:`visctrl.kinematics_functions` from the joint angles): the
            velocity is then its displacement since the previous call over
            the time between them, the mean the identifier is exact with
            (zero at the first call).

        Returns
        -------
        complex
            The estimate of ``xi`` after this frame.

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, or a
            time that does not increase.

        Warns
        -----
        RuntimeWarning
            Once, where the frames follow a mirror image of the arm's motion
            (``xi conj(w) + beta``, an image's rows taken as ``y``), which no
            ``xi`` represents (an estimator of ``xi``; one of the whole image
            Jacobian represents it and is not checked).
        """
        before = self._last
        if position is not None:
            w = _point("position", position)
            if vel is not None:
                raise TypeError("vel: give the velocity or position=, not both")
            vel = mean_velocity(w, self._w_last, t, before)
        elif vel is None:
            raise TypeError(
                "vel: expected the end point's velocity (a complex number or a pair) "
                "or position=, got None"
            )
        y = self._frame(t, xs, (vel,), self.inputs)
        if position is not None:
            self._w_last = w
        if self._hand.verdict is None and not self._any_hand:
            self._handedness(t - before if before > -_INF else 0.0)
        return complex(y[0], y[1])

    def _handedness(self, dt: float) -> None:
        # The frame as the block took it: the point, whether it arrived, the velocity.
        u, i = self._frames.u, self._xs_at
        at = self._slots[0][0]
        xs = complex(u[i], u[i + 1]) if u[self._flag_at] == 1.0 else None
        if self._hand.add(xs, complex(u[at], u[at + 1]) * dt) == "mirror":
            warnings.warn(MIRROR, RuntimeWarning, stacklevel=3)

    @property
    def handedness(self) -> str | None:
        """Which camera map the frames follow: ``"direct"`` (``xi w + beta``), ``"mirror"``.

        ``None`` until the image has moved enough, the arm in more than one
        direction, to tell (:class:`visctrl.realtime.image.Handedness`); the
        check stops once it has a verdict.  Always ``None`` for an estimator
        of the whole image Jacobian (:attr:`jacobian`), which represents a
        mirrored camera too and is not checked.
        """
        return self._hand.verdict

    @property
    def estimate(self) -> complex:
        """The last estimate of ``xi`` (the prior before the first frame)."""
        y = self._frames.y
        return complex(y[0], y[1])

    @property
    def jacobian(self) -> np.ndarray | None:
        """The last estimate of the image Jacobian (2 x 2, px/m); ``None`` if it has none."""
        if "jac[0]" not in self._block.outputs:
            return None
        i = self._block.outputs.index("jac[0]")
        return np.array(self._frames.y[i : i + 4]).reshape(2, 2)

    @property
    def resets(self) -> int:
        """Restarts of a window: by a ``reset`` rule and by :meth:`restart` (0 if it has none)."""
        states = self._block.states
        return int(self._state("resets")) if "resets" in states else 0

    @property
    def noise_estimate(self) -> float | None:
        """The pixel noise per axis (px) the frames show, from the identifier's residuals.

        Half the RMS of the one-step residuals ``z_k - z_g - xi_hat (w_k -
        w_g)``, each the difference of two frames' noise: the standard
        deviation per axis of white noise on the frames, to hold ``noise_px``
        against.  The mean over the frames that a window's own estimate
        predicts, exponential over the last 1000 once there are that many; a
        residual beyond four times the running RMS (a camera jump, an
        outlier) is left out.  It reads the camera's noise while the frames
        fit the model (``vel`` the mean velocity over each frame).
        ``None`` before the first residual, and for an estimator without a
        window (block states ``noise_n``, ``noise_var``).
        """
        if "noise_var" not in self._block.states or self._state("noise_n") < 1:
            return None
        return math.sqrt(self._state("noise_var"))

    def restart(self) -> None:
        """Begin a new window at the next frame that arrives (the paper's Remark 2).

        For an estimator with a window of data (its block has the states
        ``on`` and ``resets``): the last estimate is held until the new window
        is ``delta`` old and, under noise, its estimate's predicted error is
        below ``reset_tolerance`` of it; the restart is counted in
        :attr:`resets`.  An adaptive estimator has no window: it follows a
        change by adapting, and a restart changes nothing.  :meth:`reset`
        instead forgets everything.
        """
        states = self._block.states
        if "on" not in states or "resets" not in states:
            return
        f = self._frames
        x = f.x[f.k]
        on, resets = states.index("on"), states.index("resets")
        if x[on] > 0.5:
            x[on] = 0.0
            x[resets] += 1.0

    def _state(self, label: str) -> float:
        f = self._frames
        return f.x[f.k][self._block.states.index(label)]


class FrameLaw(FrameObject):
    """A control law one frame at a time: ``update(t, xs, *inputs) -> u``.

    ``inputs`` names the signals ``update`` takes after ``xs``, in order
    (for the PI law of eq. (12): ``xsd``, ``dxsd``, ``xi``); each is a complex
    number or a pair, or for a signal of other size (``jac``, ``q``) that
    many numbers.  On a frame that did not arrive the command is held.

    Parameters
    ----------
    block : Block
        A sampled block with the ports of ``FrameObject``.
    p, x0 : array_like
        Its parameters and initial state.
    z_ref : complex or pair, optional
        Its ``z_ref_0``, ``z_ref_1`` parameters, if it has them; by default
        the first frame that arrives.
    bumpless : bool, optional
        A PI law's bumpless start: its start offsets
        (``visctrl.registry.PI_START_PARAMS``) taken from the first frame
        that arrives, ``xs - xsd`` and ``dxsd``, so that its first command is zero.
    """

    def __init__(self, block: Block, p, x0, z_ref=None, *, bumpless: bool = False):
        if bumpless:
            kinds = [s.split("[", 1)[0] for s in block.inputs]
            if not set(PI_START_PARAMS) <= set(block.params) or "dxsd" not in kinds:
                raise ValueError(f"bumpless: block {block.name!r} has no bumpless start")
            at = block.params.index(PI_START_PARAMS[0])
            self._start_at = (kinds.index("xsd"), kinds.index("dxsd"), at)
        self._task_space = tuple(block.outputs[:2]) == ("u[0]", "u[1]")
        super().__init__(block, p, x0, z_ref)
        self._xi_at = self.inputs.index("xi") if "xi" in self.inputs else None

    def update(self, t: float, xs, *inputs, **named):
        """Take the frame measured at ``t`` and return the command to hold until the next.

        Parameters
        ----------
        t : float
            Time of the frame (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px); ``None`` or NaN where the frame did
            not arrive (the last command is held).
        *inputs, **named
            The signals of ``inputs``, in order or by name.  A law that
            predicts over a late camera (``latency_frames``) reads ``vel``,
            the end point's mean velocity over the last frame (m/s), *now*
            (not with the late frame); ``position=`` (m, now, from forward
            kinematics of the joint angles) gives it as the displacement
            since the previous call over the time between them.

        Returns
        -------
        complex or ndarray
            The task-space velocity command ``u`` (m/s) as a complex number,
            or a joint-space law's command (``dqd`` or ``tau``) as an array.

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, or a
            time that does not increase.
        """
        position = named.pop("position", None)
        if position is not None:
            if "vel" not in self.inputs:
                raise TypeError("position: this law reads no velocity (vel)")
            w = _point("position", position)
            if len(inputs) > self.inputs.index("vel") or "vel" in named:
                raise TypeError("vel: give the velocity or position=, not both")
            named["vel"] = mean_velocity(w, self._w_last, t, self._last)
        if named:
            unknown = sorted(set(named) - set(self.inputs))
            if unknown:
                raise TypeError(
                    f"{unknown[0]}: not an input of this law ({', '.join(self.inputs)})"
                )
            given = dict(zip(self.inputs, inputs))  # noqa: B905 (checked in _frame)
            twice = [n for n in self.inputs if n in given and n in named]
            if twice:
                raise TypeError(f"{twice[0]}: given twice, in order and by name")
            missing = [n for n in self.inputs[len(inputs) :] if n not in named]
            if missing:
                raise TypeError(f"{missing[0]}: missing")
            inputs = tuple(given.get(n, named.get(n)) for n in self.inputs)
        at = self._xi_at
        if at is not None and at < len(inputs):
            xi = inputs[at]  # a complex one (the usual) compared inline: the hot path
            if xi == 0 if xi.__class__ is complex else _is_zero("xi", xi):
                raise zero_xi(xi)
        y = self._frame(t, xs, inputs, self.inputs)
        if position is not None:
            self._w_last = w
        return self._command(y)

    def reset(self) -> None:
        """Back to the state at construction: the counters at zero, as if no frame had come."""
        super().reset()
        self._w_last = None

    def _kept(self) -> dict:
        return {**super()._kept(), "_w_last": self._w_last}

    @property
    def command(self):
        """The last command (zero before the first frame)."""
        return self._command(self._frames.y)

    def _command(self, y):
        # The end point's velocity u is a point of the plane; a joint command
        # (dqd, tau) is an array, whatever the number of joints.
        if self._task_space:
            return complex(y[0], y[1])
        return np.array(y)
