"""An estimator and the law that reads its estimate, one frame at a time in one compiled call.

A robot's loop that calls an estimator's ``update`` and then a law's pays
for two calls into CasADi, for the estimate passed back through Python
between them, and for each object's checks.  :class:`FrameServo` composes
the two blocks' own frame maps into one (:func:`~visctrl.realtime.series`: the law's ``xi``
input is the estimator's ``xi`` output, the inputs they share read once),
with the checks that span them (the estimate the law divides by, the
handedness of the frames) computed in the same map, compiles it through the
system C compiler and takes a frame in one call (``docs/realtime.md``).
"""

from __future__ import annotations

import functools
import inspect
import keyword
import warnings

import casadi as ca
import numpy as np

from ..blocks.block import Block
from ..errors import GENERATED
from ..sampled.held import _finite
from .base import MIRROR, FrameEstimator, FrameLaw, _point, mean_velocity, remember
from .image import _DECIDE_EVERY, Handedness

__all__ = ["FrameServo", "series"]

_MISSING = object()

#: The servo's own states, after the estimator's and the law's: the frames
#: taken, the end point's displacement since the first frame ``w`` (m), the
#: previous frame's time, whether a frame has come, the handedness check's
#: sums over the frames that arrived (those ``Handedness`` keeps: ``n``,
#: ``w``, ``z``, ``|w|^2``, ``z conj(w)``, ``z w``, ``|z|^2``, ``w^2``), and its
#: verdict (0 none yet, 1 direct, 2 mirror); then the outputs of the last
#: frame taken, which a refused frame puts out again.
SERVO_STATES = (
    "calls", "w_0", "w_1", "t_last", "on", "n", "sw_0", "sw_1", "sz_0", "sz_1", "ww",
    "zcw_0", "zcw_1", "zw_0", "zw_1", "zz", "w2_0", "w2_1", "verdict",
)  # fmt: skip

#: The servo's last output: what happened at the frame.
EVENTS = {0: None, 1: "refused", 2: "direct", 3: "mirror", 4: "not finite"}


def _kind(label: str) -> str:
    return label.split("[", 1)[0]


@functools.cache
def _decision(decide_px: float, ratio: float, spread: float) -> ca.Function:
    """``(looks, n, s) -> verdict``: ``Handedness._decide`` on the sums ``s`` where ``looks``.

    0 none, 1 direct, 2 mirror.  A call the frame map keeps (and a branch in
    its C): computed only at the frames that look, every ``_DECIDE_EVERY``
    that arrived.
    """
    n, s = ca.SX.sym("n"), ca.SX.sym("s", 12)
    ww, m = s[4], ca.fmax(n, 1)

    def cabs2(re, im):
        return re * re + im * im

    czz = s[9] - cabs2(s[2], s[3]) / m
    cww = ww - cabs2(s[0], s[1]) / m
    # |sum (w - mean)^2| against sum |w - mean|^2: the motion's spread across its line.
    line = ca.sqrt(cabs2(s[10] - (s[0] * s[0] - s[1] * s[1]) / m, s[11] - 2 * s[0] * s[1] / m))
    # z conj(w) and z w about their means: sz conj(sw) / n and sz sw / n.
    dr = s[5] - (s[2] * s[0] + s[3] * s[1]) / m
    di = s[6] - (s[3] * s[0] - s[2] * s[1]) / m
    mr = s[7] - (s[2] * s[0] - s[3] * s[1]) / m
    mi = s[8] - (s[2] * s[1] + s[3] * s[0]) / m
    safe = ca.if_else(cww > 0, cww, 1)
    direct = ca.fmax(czz - cabs2(dr, di) / safe, 0)
    mirror = ca.fmax(czz - cabs2(mr, mi) / safe, 0)
    apart = ca.logic_and(czz >= n * decide_px**2, cww > 0)
    apart = ca.logic_and(apart, 1 - line / safe >= spread)
    told = ca.if_else(mirror <= ratio * direct, 2, ca.if_else(direct <= ratio * mirror, 1, 0))
    decide = ca.Function("servo_decide", [n, s], [ca.if_else(apart, told, 0)])
    looks, nm, sm = ca.MX.sym("looks"), ca.MX.sym("n"), ca.MX.sym("s", 12)
    verdict = ca.if_else(looks, decide(nm, sm), 0, True)
    return ca.Function("servo_look", [looks, nm, sm], [verdict], {"never_inline": True})


def _check_next(h: ca.SX, t, xm, vel, arrived, check: Handedness) -> tuple[ca.SX, ca.SX]:
    """The next values of the check's states ``h``, and the verdict made at this frame (0 none).

    What ``Handedness.add`` and its ``_decide`` do, in the frame map, at
    the same frames (every ``_DECIDE_EVERY`` that arrived, until a verdict).
    """
    calls, w, t_last, on, n, s, verdict = h[0], h[1:3], h[3], h[4], h[5], h[6:18], h[18]
    w = w + ca.if_else(on > 0.5, (t - t_last) * vel, ca.DM.zeros(2))
    (wr, wi), (zr, zi) = ca.vertsplit(w), ca.vertsplit(xm)
    terms = ca.vertcat(
        wr, wi, zr, zi, wr * wr + wi * wi,
        zr * wr + zi * wi, zi * wr - zr * wi,  # z conj(w)
        zr * wr - zi * wi, zr * wi + zi * wr,  # z w
        zr * zr + zi * zi, wr * wr - wi * wi, 2 * wr * wi,  # |z|^2, w^2
    )  # fmt: skip
    n = n + ca.if_else(arrived, 1, 0)
    s = s + ca.if_else(arrived, terms, ca.DM.zeros(terms.numel()))
    # Every _DECIDE_EVERY-th frame that arrived (floor, not libm's slower fmod).
    every = n == _DECIDE_EVERY * ca.floor(n / _DECIDE_EVERY)
    looks = ca.logic_and(arrived, ca.logic_and(verdict == 0, every))
    now = _decision(check.decide_px, check.ratio, check.spread)(looks, n, s)
    verdict = ca.if_else(now > 0, now, verdict)
    return ca.vertcat(calls + 1, w, t, 1, n, s, verdict), now


def series(est: Block, law: Block, p_est, p_law) -> tuple[Block, np.ndarray]:
    """One sampled block: ``est``'s frame map, then ``law``'s reading its ``xi``.

    The inputs are ``xm``, then the estimator's, then the law's others (its
    ``xi`` the estimator's output; an input of both read once), then
    ``frame[0]``.  The outputs are the estimator's, the law's and last the
    frame's event (``EVENTS``): a frame whose time or inputs are not finite,
    or whose estimate is zero or not finite, which the law divides by, is
    refused (its outputs are the last frame's, and its next state is not to
    be kept), and the frames' handedness is
    checked as :class:`~visctrl.realtime.image.Handedness` checks it.  The states
    are the estimator's, the law's, ``SERVO_STATES`` and the outputs of
    the last frame taken; the parameters the estimator's and the law's.  The
    law's labels are prefixed with its name.

    Parameters
    ----------
    est, law : Block
        Per-frame blocks (``visctrl.realtime.FrameObject``'s ports): an
        estimator that reads ``xm`` first and puts out ``xi``, a law that
        reads ``xi``.
    p_est, p_law : array_like
        Their parameter values.

    Returns
    -------
    Block, ndarray
        The block and its parameter values.
    """
    if est.inputs[:2] != ("xm[0]", "xm[1]") or "xi[0]" not in est.outputs:
        raise ValueError(f"est: {est.name} reads xm first and puts out xi, got {est.inputs}")
    inputs: list[str] = []
    for label in est.inputs[:-1] + law.inputs[:-1]:
        if _kind(label) != "xi" and label not in inputs:
            inputs.append(label)
    inputs.append("frame[0]")
    ne, nl, nh, pe = est.x.numel(), law.x.numel(), len(SERVO_STATES), est.p.numel()
    ny = est.y.numel() + law.y.numel()
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    u = ca.SX.sym("u", len(inputs))
    x = ca.SX.sym("x", ne + nl + nh + ny)
    p = ca.SX.sym("p", pe + law.p.numel())
    xe, xl, xh, held = x[:ne], x[ne : ne + nl], x[ne + nl : ne + nl + nh], x[ne + nl + nh :]
    ue = ca.vertcat(*[u[inputs.index(label)] for label in est.inputs])
    mine = ca.vertcat(est.t, est.ts, est.x, est.u, est.p)
    y_est, dx_est = ca.substitute([est.y, est.dx], [mine], [ca.vertcat(t, ts, xe, ue, p[:pe])])
    at = est.outputs.index("xi[0]")
    xi = y_est[at : at + 2]
    ul = ca.vertcat(*[
        xi[int(label[3])] if _kind(label) == "xi" else u[inputs.index(label)]
        for label in law.inputs
    ])  # fmt: skip
    theirs = ca.vertcat(law.t, law.ts, law.x, law.u, law.p)
    y_law, dx_law = ca.substitute([law.y, law.dx], [theirs], [ca.vertcat(t, ts, xl, ul, p[pe:])])
    # The check's velocity is the estimator's first input, as FrameEstimator's;
    # a frame that did not arrive has its flag at 0 (and xm at 0, not NaN).
    vel = u[inputs.index(est.inputs[2]) :][:2]
    hn, told = _check_next(xh, t, u[0:2], vel, u[-1] > 0.5, Handedness())
    y = ca.vertcat(y_est, y_law)
    # A frame whose time or inputs are not finite (the lean path's, which
    # leaves that test here) or whose estimate the law cannot divide by is
    # refused: its next state is not kept (the object keeps the state it
    # had), its outputs are the last frame's.
    given = _finite(ca.vertcat(t, u[:-1]))
    ok = ca.logic_and(_finite(xi), ca.logic_or(xi[0] != 0, xi[1] != 0))
    x_next = ca.vertcat(dx_est, dx_law, hn, y)
    event = ca.if_else(given, ca.if_else(ok, ca.if_else(told > 0, told + 1, 0), 1), 4)
    out = ca.vertcat(ca.if_else(ca.logic_and(given, ok), y, held), event)

    def own(labels):
        return tuple(f"{law.name}.{label}" for label in labels)

    outputs = est.outputs + own(law.outputs)
    p_values = np.concatenate([np.asarray(p_est, float), np.asarray(p_law, float)])
    block = Block(
        f"{est.name}_{law.name}",
        t=t, ts=ts, x=x, u=u, p=p, y=out, dx=x_next,
        inputs=inputs, outputs=outputs + ("servo.event",),
        states=est.states + own(law.states) + tuple(f"servo.{s}" for s in SERVO_STATES)
        + tuple(f"servo.last.{s}" for s in outputs),
        params=est.params + own(law.params), p_values=p_values,
        x0=np.concatenate([est.x0, law.x0, np.zeros(nh + ny)]), dt=est.dt,
    )  # fmt: skip
    return block, p_values


class FrameServo(FrameEstimator):
    """An estimator and a law reading its estimate: ``update(t, xs, *inputs) -> u``.

    Each frame is one call of the two blocks' frame maps composed and
    compiled (:func:`~visctrl.realtime.series`): the commands and estimates are those of
    calling ``estimator.update`` and then ``law.update`` with its estimate,
    frame for frame.  Where the estimate is zero or not finite, which the law
    divides by, the servo refuses the frame (``ValueError`` naming ``xi``)
    and is left as it was; the two objects would let the estimator take it.
    The handedness check is the estimator's, made at the same frames in the
    compiled map.  The servo starts from the two objects' initial states
    with their settings (a prior, ``z_ref``, a bumpless law) and leaves the
    objects as they were.  A law that compensates a late camera
    (``latency_frames``) is refused: it reads the end point's motion now, its
    estimator at the frame's exposure, which one call cannot give both.  It is an estimator
    (:attr:`estimate`, :meth:`restart`, :attr:`resets`,
    :attr:`noise_estimate`, :attr:`handedness`) whose :meth:`update` returns
    the law's command, and :attr:`command` the last one.

    Parameters
    ----------
    estimator : FrameEstimator
        The estimator of ``xi``, e.g. :class:`~visctrl.realtime.AlgebraicIdentifier`.
    law : FrameLaw
        A task-space law that reads ``xi``, e.g. :class:`~visctrl.realtime.PILaw`.
    compiled : bool, optional
        Compile the frame map through the system C compiler (by default where
        one is found; the object is cached as the compiled back end's are).
        Otherwise CasADi's virtual machine runs it.

    Examples
    --------
    >>> from visctrl.realtime import AlgebraicIdentifier, PILaw
    >>> servo = FrameServo(AlgebraicIdentifier(prior=-400.0), PILaw(10.0, 25.0, 1e-3),
    ...                    compiled=False)
    >>> servo.inputs
    ('vel', 'xsd', 'dxsd')
    >>> u = servo.update(0.0, 320 + 240j, 0j, 300 + 200j, 0j)
    >>> servo.frames, servo.estimate
    (1, (-400+0j))
    """

    def __new__(cls, *args, **kwargs):
        # The usual frame's path is written out for the servo's inputs
        # (_lean_update) as its class's update: one built on the instance
        # would be a cycle, and an instance's class changed afterwards slows
        # every attribute it reads.
        named = (kwargs.get("estimator"), kwargs.get("law"))
        estimator, law = (tuple(args[:2]) + named[len(args[:2]) :])[:2]
        if (
            cls is FrameServo
            and isinstance(estimator, FrameEstimator)
            and isinstance(law, FrameLaw)
        ):
            names = tuple(
                dict.fromkeys(estimator.inputs + tuple(k for k in law.inputs if k != "xi"))
            )
            if _lean_names(names):
                law_y = len(estimator._block.outputs)
                cls = _lean_class(names, law_y, law_y + len(law._block.outputs))
        return super().__new__(cls)

    @remember
    def __init__(self, estimator: FrameEstimator, law: FrameLaw, *, compiled: bool | None = None):
        if not isinstance(estimator, FrameEstimator):
            what = type(estimator).__name__
            raise TypeError(f"estimator: expected a per-frame estimator, got {what}")
        if not isinstance(law, FrameLaw):
            raise TypeError(f"law: expected a per-frame law, got {type(law).__name__}")
        if compiled is not None and not isinstance(compiled, bool):
            raise TypeError(f"compiled: expected True, False or None, got {compiled!r}")
        if "xi" not in law.inputs or not law._task_space:
            name = law._block.name
            raise ValueError(f"law: {name} is no task-space law reading xi ({law.inputs})")
        if law._z_at is not None:
            raise ValueError(f"law: {law._block.name} takes a z_ref of its own")
        if "vel" in law.inputs:
            # One call gives both blocks one vel (or position): a late camera's
            # law needs the end point's now, its estimator the frame's.
            raise ValueError(
                f"law: {law._block.name} compensates a late camera, which reads the end "
                f"point's motion now where its estimator reads it at the frame's exposure; "
                f"run the estimator and the law as two objects"
            )
        if "jac[0]" in estimator._block.outputs or not estimator.inputs:
            name = estimator._block.name
            raise ValueError(f"estimator: {name} is no estimator of xi from the arm's velocity")
        periods = {o._period for o in (estimator, law)} - {None}
        if len(periods) > 1:
            raise ValueError(
                f"estimator: made for dt = {estimator._period:g} s and the law for "
                f"{law._period:g} s; one camera gives both the same frames"
            )
        e, lw = estimator._frames, law._frames
        block, p = series(estimator._block, law._block, np.array(e.p), np.array(lw.p))
        kinds = [_kind(s) for s in block.inputs]
        if law._start_at is not None:
            at = len(estimator._block.params) + law._start_at[2]
            self._start_at = (kinds.index("xsd"), kinds.index("dxsd"), at)
        self._law_y = len(estimator._block.outputs)
        self._event_at = len(block.outputs) - 1
        self._calls_at = block.states.index("servo.calls")
        self._compile = compiled
        self._period = periods.pop() if periods else None
        z_ref = None
        if estimator._z_given:
            z_ref = complex(e.p[estimator._z_at], e.p[estimator._z_at + 1])
        x0 = np.concatenate([e.x0, lw.x0, block.x0[e.x0.size + lw.x0.size :]])
        super().__init__(block, p, x0, z_ref)
        self._n_in = len(self.inputs)
        # The class __new__ chose writes the inputs in this order, to these places.
        self._usual = self._pairs and type(self)._lean_for == (
            self.inputs,
            self._law_y,
            self._event_at,
        )

    #: What the class's lean path was written for (none: the class's own update).
    _lean_for: tuple | None = None

    def __reduce__(self):
        rebuild, (_, args, kwargs, state) = super().__reduce__()
        return rebuild, (FrameServo, args, kwargs, state)

    def update(self, t: float, xs, *inputs, **named) -> complex:
        """Take the frame measured at ``t`` and return the command to hold until the next.

        Parameters
        ----------
        t : float
            Time the frame was measured (s), later than the previous call's.
        xs : complex, pair of float or None
            The measured image point (px), ``x`` right and ``y`` up; ``None``
            or NaN for a frame that did not arrive (the estimate is bridged
            and the command held).
        *inputs, **named
            The signals of ``inputs``, in order or by name: the
            estimator's (``vel``), then the law's but ``xi``.  ``position=``
            (m, from forward kinematics of the joint angles, with the frame)
            gives ``vel`` as the displacement since the previous call over
            the time between them.

        Returns
        -------
        complex
            The task-space velocity command ``u`` (m/s).

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not a number, a point or finite, a
            time that does not increase, or ``xi`` where the estimate is zero
            or not finite.

        Warns
        -----
        RuntimeWarning
            Once, where the frames follow a mirror image of the arm's motion.
        """
        position = named.pop("position", None)
        unknown = sorted(set(named) - set(self.inputs))
        if unknown:
            raise TypeError(f"{unknown[0]}: not an input of this servo ({', '.join(self.inputs)})")
        values = list(inputs[: self._n_in]) + [_MISSING] * (self._n_in - len(inputs))
        for j, name in enumerate(self.inputs):
            if name in named:
                if values[j] is not _MISSING:
                    raise TypeError(f"{name}: given twice, in order and by name")
                values[j] = named[name]
        return self._checked(t, xs, values, inputs[self._n_in :], position)

    def _checked(self, t, xs, values: list, more: tuple, position) -> complex:
        # Every frame the lean path does not take: the arguments sorted out
        # and named where they fail, then the frame as every object takes it.
        names = self.inputs
        if more:
            n = len(names)
            what = f"{n} input{'s' if n != 1 else ''} after xs ({', '.join(names)})"
            raise TypeError(f"{names[0]}: expected {what}")
        w = None
        if position is not None:
            w = _point("position", position)
            if "vel" not in names:
                raise TypeError("position: this servo reads no velocity (vel)")
            j = names.index("vel")
            if values[j] is not _MISSING:
                raise TypeError("vel: give the velocity or position=, not both")
            values[j] = mean_velocity(w, self._w_last, t, self._last)
        missing = [name for name, v in zip(names, values, strict=True) if v is _MISSING]
        if missing:
            raise TypeError(f"{missing[0]}: missing")
        f = self._frames
        kept = (self._last, self._count, self._skipped, self._z_pending, self._start_pending)
        p = np.array(f.p) if kept[3] or kept[4] else None
        y = self._frame(t, xs, tuple(values), names)
        # The flag is read only within the call: the lean path, which takes
        # arrived frames alone, finds it at 1.
        f.u[self._flag_at] = 1.0
        if y[self._event_at]:
            if y[self._event_at] == 1.0:  # refused: the state before it is kept
                f.k = 1 - f.k
                self._last, self._count, self._skipped = kept[:3]
                self._z_pending, self._start_pending = kept[3:]
                if p is not None:
                    np.asarray(f.p)[:] = p
            self._event(3)
        if w is not None:
            self._w_last = w
        # Once the first frame has set what it sets (and the second's interval
        # is held to the law's dt), the usual frames take the lean path.
        pending = self._z_pending or self._start_pending or self._interval_pending
        self._lean = self._usual and not pending
        i = self._law_y
        return complex(y[i], y[i + 1])

    def _event(self, stacklevel: int) -> None:
        # ``stacklevel``: frames from this one's caller up to the user's line.
        event = EVENTS[int(self._frames.y[self._event_at])]
        if event == "refused":
            raise ValueError(
                "xi: the estimate at this frame is zero or not finite, which the law "
                "divides by: the frame is refused, the servo left as it was"
            )
        self._hand.verdict = event
        if event == "mirror":
            warnings.warn(MIRROR, RuntimeWarning, stacklevel=stacklevel + 1)

    def reset(self) -> None:
        """Back to the state at construction: the counters at zero, as if no frame had come."""
        super().reset()
        self._lean = False  # the checked path until the first frame has arrived
        self._frames.u[self._flag_at] = 1.0  # see _checked

    def _kept(self) -> dict:
        return {**super()._kept(), "_lean": self._lean}

    def _restore(self, kept: dict) -> None:
        super()._restore(kept)
        self._frames.u[self._flag_at] = 1.0  # a copy's buffers are new

    @property
    def frames(self) -> int:
        """Calls of ``update`` taken since construction or :meth:`reset` (counted in the map)."""
        f = self._frames
        return int(f.x[f.k][self._calls_at])

    @property
    def command(self) -> complex:
        """The last command (zero before the first frame)."""
        y, i = self._frames.y, self._law_y
        return complex(y[i], y[i + 1])


# The constructor's signature is __init__'s: __new__ only picks the class.
FrameServo.__signature__ = inspect.signature(FrameServo.__init__).replace(
    parameters=list(inspect.signature(FrameServo.__init__).parameters.values())[1:]
)

#: Names :func:`_lean_update`'s parameters take besides the inputs'.
_TAKEN = frozenset({"self", "t", "xs", "more", "position"})


def _lean_names(names: tuple[str, ...]) -> bool:
    """Whether ``names`` can be the parameters of :func:`_lean_update`.

    ASCII identifiers (Python would fold others onto ASCII ones), not
    keywords, not the method's other parameters, and not starting with an
    underscore, as its locals do.
    """
    return bool(names) and all(
        n.isascii() and n.isidentifier() and not keyword.iskeyword(n)
        and n not in _TAKEN and not n.startswith("_")
        for n in names
    )  # fmt: skip


@functools.cache
def _lean_class(names: tuple[str, ...], law_y: int, event_at: int) -> type:
    """:class:`FrameServo` with :func:`_lean_update`'s ``update``, for servos of these inputs."""
    update = _lean_update(names, law_y, event_at)
    members = {"update": update, "__module__": __name__, "_lean_for": (names, law_y, event_at)}
    return type("FrameServo", (FrameServo,), members)


def _lean_update(names: tuple[str, ...], law_y: int, event_at: int):
    """:meth:`FrameServo.update` with the usual frame's path written out for ``names``.

    The usual frame (complex numbers in order, a float time after the
    last's, the frame arrived, nothing pending from the first frame) is
    written into the buffers without a loop and taken; the compiled map tests
    that its numbers are finite (event 4), and a frame that is not, like any
    other, takes the checked path, which names what it refuses.  The inputs
    are the method's parameters, given in order or by name as to any
    function.  Generated from the names
    (:func:`_lean_names`: identifiers that no local shares) and the places of
    the command and the event in the outputs, as ``dataclasses`` writes its
    methods, because a loop over the inputs costs as much as the call into
    the compiled map.
    """
    parts = ("xs", *names)
    reals = ", ".join(f"{z}.real, {z}.imag" for z in parts)
    cells = ", ".join(f"_u[{i}]" for i in range(2 * len(parts)))
    first, rest = names[0], ", ".join(names[1:])
    # With position= (a complex number) the velocity is the displacement
    # since the previous frame over the time between them, as the checked
    # path forms it; the first frame's, and any other, take that path.
    moved = (
        ""
        if first != "vel"
        else f"""
    if position is not None:
        _w = self._w_last
        if (
            {first} is _MISSING and position.__class__ is complex and _w is not None
            and t.__class__ is float and _before < t
        ):
            {first} = (position - _w) / (t - _before)
        else:
            return self._checked(t, xs, [{", ".join(names)}], more, position)
"""
    )
    kept = "" if first != "vel" else "\n        if position is not None: self._w_last = position"
    source = f"""
def update(self, t, xs, {", ".join(z + "=_MISSING" for z in names)}, *more, position=None):
    _f = self._frames
    _before = self._last{moved}
    if (
        self._lean and t.__class__ is float and _before < t and xs.__class__ is complex
        and {" and ".join(z + ".__class__ is complex" for z in names)} and not more
    ):
        _u = _f.u
        {cells} = {reals}
        _f.t[0] = t
        _k = _f.k
        _f.triggers[_k]()
        _f.k = 1 - _k
        _y = _f.y
        if _y[{event_at}]:  # the map's test that the numbers are finite, or a verdict
            if _y[{event_at}] == 4.0:  # not finite: the state before it kept, the checked path
                _f.k = _k
                given = [_MISSING, {rest}] if position is not None else [{", ".join(names)}]
                return self._checked(t, xs, given, more, position)
            if _y[{event_at}] == 1.0:  # refused: the state before it kept, and raised
                _f.k = _k
            self._event(2)
        self._last = t{kept}
        return complex(_y[{law_y}], _y[{law_y + 1}])
    if position is not None:  # a velocity formed above is formed again there
        return self._checked(t, xs, [_MISSING, {rest}], more, position)
    return self._checked(t, xs, [{", ".join(names)}], more, None)
"""
    scope = {"_MISSING": _MISSING}
    name = f"{GENERATED}FrameServo.update of {', '.join(names)}>"
    exec(compile(source, name, "exec"), scope)  # noqa: S102
    fn = scope["update"]
    fn.__doc__ = FrameServo.update.__doc__
    fn.__qualname__ = "FrameServo.update"
    return fn
