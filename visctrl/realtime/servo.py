"""An estimator and the law that reads its estimate, one frame at a time in one compiled call.

A robot's loop that calls an estimator's ``update`` and then a law's pays
for two calls into CasADi, for the estimate passed back through Python
between them, and for each object's checks.  :class:`FrameServo` composes
the two blocks' own frame maps into one (:func:`series`: the law's ``xi``
input is the estimator's ``xi`` output, the inputs they share read once),
compiles it through the system C compiler and takes a frame in one call:
the same arithmetic, frame for frame, as the two objects' (``docs/realtime.md``).
"""

from __future__ import annotations

import functools
import keyword
import math
import types
import warnings

import casadi as ca
import numpy as np

from ..blocks.block import Block
from .base import MIRROR, FrameEstimator, FrameLaw, _point, mean_velocity, remember

__all__ = ["FrameServo", "series"]

_INF = math.inf
_MISSING = object()

#: Frame time (s) between two looks of the handedness check at the sums the
#: frame map adds up: a verdict comes at most this late.
LOOK_S = 0.1

#: The servo's own states, after the estimator's and the law's: the frames
#: taken, the end point's displacement since the first frame ``w`` (m), the
#: previous frame's time, whether a frame has come, and the sums of the handedness check
#: (:meth:`visctrl.realtime.Handedness.add`) over the frames that arrived.
HAND_STATES = (
    "calls", "hand_w_0", "hand_w_1", "hand_t", "hand_on", "hand_n", "hand_sw_0", "hand_sw_1",
    "hand_sz_0", "hand_sz_1", "hand_ww", "hand_zcw_0", "hand_zcw_1", "hand_zw_0",
    "hand_zw_1", "hand_zz", "hand_w2_0", "hand_w2_1",
)  # fmt: skip


def _kind(label: str) -> str:
    return label.split("[", 1)[0]


def _handedness_next(x: ca.SX, t, xm, vel, arrived) -> ca.SX:
    """The next values of :data:`HAND_STATES` ``x``: what :meth:`Handedness.add` keeps, in C."""
    calls, w, t_last, on = x[0], x[1:3], x[3], x[4]
    w = w + ca.if_else(on > 0.5, (t - t_last) * vel, ca.DM.zeros(2))
    (wr, wi), (zr, zi) = ca.vertsplit(w), ca.vertsplit(xm)
    terms = ca.vertcat(
        1, wr, wi, zr, zi, wr * wr + wi * wi,
        zr * wr + zi * wi, zi * wr - zr * wi,  # z conj(w)
        zr * wr - zi * wi, zr * wi + zi * wr,  # z w
        zr * zr + zi * zi, wr * wr - wi * wi, 2 * wr * wi,  # |z|^2, w^2
    )  # fmt: skip
    sums = x[5:] + ca.if_else(arrived, terms, ca.DM.zeros(terms.numel()))
    return ca.vertcat(calls + 1, w, t, 1, sums)


def series(est: Block, law: Block, p_est, p_law) -> tuple[Block, np.ndarray]:
    """One sampled block: ``est``'s frame map, then ``law``'s reading its ``xi``.

    The inputs are ``xm``, then the estimator's, then the law's others (its
    ``xi`` the estimator's output; an input of both read once), then
    ``frame[0]``; the outputs the estimator's, then the law's; the states the
    estimator's, the law's and :data:`HAND_STATES`; the parameters the
    estimator's, then the law's (a label of the law's that the estimator
    also has is prefixed with the law's name).

    Parameters
    ----------
    est, law : Block
        Per-frame blocks (``visctrl.realtime.FrameObject``'s ports): an
        estimator whose outputs hold ``xi``, a law whose inputs do.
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
    ne, nl, pe = est.x.numel(), law.x.numel(), est.p.numel()
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    u = ca.SX.sym("u", len(inputs))
    x = ca.SX.sym("x", ne + nl + len(HAND_STATES))
    p = ca.SX.sym("p", pe + law.p.numel())
    xe, xl, xh, pe_, pl = x[:ne], x[ne : ne + nl], x[ne + nl :], p[:pe], p[pe:]
    ue = ca.vertcat(*[u[inputs.index(label)] for label in est.inputs])
    mine = ca.vertcat(est.t, est.ts, est.x, est.u, est.p)
    y_est, dx_est = ca.substitute([est.y, est.dx], [mine], [ca.vertcat(t, ts, xe, ue, pe_)])
    xi_at = est.outputs.index("xi[0]")
    ul = ca.vertcat(*[
        y_est[xi_at + int(label[3])] if _kind(label) == "xi" else u[inputs.index(label)]
        for label in law.inputs
    ])  # fmt: skip
    theirs = ca.vertcat(law.t, law.ts, law.x, law.u, law.p)
    y_law, dx_law = ca.substitute([law.y, law.dx], [theirs], [ca.vertcat(t, ts, xl, ul, pl)])
    # The check's velocity is the estimator's first input, as FrameEstimator's.
    xm, at = u[0:2], inputs.index(est.inputs[2])
    # A frame that did not arrive has its flag at 0 (and xm at 0, not NaN).
    dx_hand = _handedness_next(xh, t, xm, u[at : at + 2], u[-1] > 0.5)
    taken = set(est.states) | set(est.params) | set(HAND_STATES)

    def own(label: str) -> str:
        return f"{law.name}.{label}" if label in taken else label

    p_values = np.concatenate([np.asarray(p_est, float), np.asarray(p_law, float)])
    block = Block(
        f"{est.name}_{law.name}",
        t=t, ts=ts, x=x, u=u, p=p,
        y=ca.vertcat(y_est, y_law), dx=ca.vertcat(dx_est, dx_law, dx_hand),
        inputs=inputs, outputs=est.outputs + law.outputs,
        states=est.states + tuple(own(s) for s in law.states) + HAND_STATES,
        params=est.params + tuple(own(s) for s in law.params), p_values=p_values,
        x0=np.concatenate([est.x0, law.x0, np.zeros(len(HAND_STATES))]), dt=est.dt,
    )  # fmt: skip
    return block, p_values


class FrameServo(FrameEstimator):
    """An estimator and a law reading its estimate: ``update(t, xs, *inputs) -> u``.

    Each frame is one call of the two blocks' frame maps composed and
    compiled (:func:`series`): the commands and estimates are those of
    calling ``estimator.update`` and then ``law.update`` with its estimate,
    frame for frame.  The servo starts from the two objects' initial states
    with their parameters (a ``z_ref`` or a prior they were given); it does
    not change them.  It is an estimator (:attr:`estimate`, :meth:`restart`,
    :attr:`resets`, :attr:`noise_estimate`, :attr:`handedness`) whose
    :meth:`update` returns the law's command, and :attr:`command` the last
    one.  The handedness check's sums are added up in the frame map; it
    looks at them every :data:`LOOK_S` of frame time until its verdict.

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

    @remember
    def __init__(self, estimator: FrameEstimator, law: FrameLaw, *, compiled: bool | None = None):
        if not isinstance(estimator, FrameEstimator):
            what = type(estimator).__name__
            raise TypeError(f"estimator: expected a per-frame estimator, got {what}")
        if not isinstance(law, FrameLaw):
            raise TypeError(f"law: expected a per-frame law, got {type(law).__name__}")
        if "xi" not in law.inputs or not law._task_space:
            name = law._block.name
            raise ValueError(f"law: {name} is no task-space law reading xi ({law.inputs})")
        if "jac[0]" in estimator._block.outputs or not estimator.inputs:
            name = estimator._block.name
            raise ValueError(f"estimator: {name} is no estimator of xi from the arm's velocity")
        e, lw = estimator._frames, law._frames
        block, p = series(estimator._block, law._block, np.array(e.p), np.array(lw.p))
        kinds = [_kind(s) for s in block.inputs]
        if law._start_at is not None:
            at = len(estimator._block.params) + law._start_at[2]
            self._start_at = (kinds.index("xsd"), kinds.index("dxsd"), at)
        self._law_y = len(estimator._block.outputs)
        self._sums_at = block.states.index("hand_n")
        self._calls_at = block.states.index("calls")
        self._compile = compiled
        z_ref = None
        if estimator._z_given:
            z_ref = complex(e.p[estimator._z_at], e.p[estimator._z_at + 1])
        x0 = np.concatenate([e.x0, lw.x0, np.zeros(len(HAND_STATES))])
        super().__init__(block, p, x0, z_ref)
        self._n_in = len(self.inputs)
        if self._pairs and _lean_names(self.inputs):
            self.update = types.MethodType(_lean_update(self.inputs, self._law_y), self)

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
            The signals of :attr:`inputs`, in order or by name: the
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
            Naming the argument that is not a number, a point or finite, or a
            time that does not increase.

        Warns
        -----
        RuntimeWarning
            Once, where the frames follow a mirror image of the arm's motion.
        """
        position = named.pop("position", _MISSING)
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
        if position is not _MISSING:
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
        y = self._frame(t, xs, tuple(values), names)
        # The flag is read only within the call: the lean path, which takes
        # arrived frames alone, finds it at 1.
        self._frames.u[self._flag_at] = 1.0
        if w is not None:
            self._w_last = w
        if t >= self._look_at:
            self._look(t, 3)
        # Once the first frame has set what it sets, the usual frames take the lean path.
        self._lean = not (self._z_pending or self._start_pending)
        i = self._law_y
        return complex(y[i], y[i + 1])

    def _look(self, t: float, stacklevel: int) -> None:
        # ``stacklevel``: frames from this one's caller up to the user's line.
        f = self._frames
        x, at = f.x[f.k], self._sums_at
        v = [x[at + k] for k in range(len(HAND_STATES) - 5)]
        pairs = [complex(v[k], v[k + 1]) for k in (1, 3, 6, 8, 11)]
        sums = [v[0], pairs[0], pairs[1], v[5], pairs[2], pairs[3], v[10], pairs[4]]
        if self._hand.take(sums) == "mirror":
            warnings.warn(MIRROR, RuntimeWarning, stacklevel=stacklevel + 1)
        self._look_at = t + LOOK_S if self._hand.verdict is None else _INF

    def reset(self) -> None:
        """Back to the state at construction: the counters at zero, as if no frame had come."""
        super().reset()
        self._look_at = -_INF if not self._any_hand else _INF
        self._lean = False  # the checked path until the first frame has arrived
        self._frames.u[self._flag_at] = 1.0  # see _checked

    def _kept(self) -> dict:
        return {**super()._kept(), "_look_at": self._look_at, "_lean": self._lean}

    def _restore(self, kept: dict) -> None:
        super()._restore(kept)
        self._frames.u[self._flag_at] = 1.0  # a copy's buffers are new

    @property
    def frames(self) -> int:
        """Calls of ``update`` since construction or :meth:`reset` (counted in the frame map)."""
        f = self._frames
        return int(f.x[f.k][self._calls_at])

    @property
    def command(self) -> complex:
        """The last command (zero before the first frame)."""
        y, i = self._frames.y, self._law_y
        return complex(y[i], y[i + 1])


@functools.cache
def _lean_update(names: tuple[str, ...], law_y: int):
    """:meth:`FrameServo.update` with the usual frame's path written out for ``names``.

    The usual frame (complex numbers in order, a float time after the
    last's, the frame arrived, nothing pending from the first frame) is
    written into the buffers without a loop, and tested finite at once with
    the time (a sum of finite numbers is finite, short of an overflow, which
    the checked path then takes); any other frame takes the checked path,
    which names what it refuses.  The inputs are the method's parameters,
    given in order or by name as to any function.  Generated from the names (identifiers,
    :func:`_lean_names`) and the command's place in the outputs, as
    ``dataclasses`` writes its methods, because a loop over the inputs costs
    as much as the call into the compiled map.
    """
    parts = ("xs", *names)
    reals = ", ".join(f"{z}.real, {z}.imag" for z in parts)
    values = ", ".join(f"a{i}, b{i}" for i in range(len(parts)))
    cells = ", ".join(f"u[{i}]" for i in range(2 * len(parts)))
    first = names[0]
    # With position= (a complex number) the velocity is the displacement
    # since the previous frame over the time between them, as the checked
    # path forms it; the first frame's, and any other, take that path.
    moved = (
        ""
        if first != "vel"
        else f"""
    if position is not None:
        w = self._w_last
        if (
            {first} is _MISSING and position.__class__ is complex and w is not None
            and t.__class__ is float and self._last < t
        ):
            {first} = (position - w) / (t - self._last)
        else:
            return self._checked(t, xs, [{", ".join(names)}], more, position)
"""
    )
    kept = (
        ""
        if first != "vel"
        else """
            if position is not None:
                self._w_last = position"""
    )
    source = f"""
def update(self, t, xs, {", ".join(z + "=_MISSING" for z in names)}, *more, position=None):
    f = self._frames{moved}
    if (
        self._lean and t.__class__ is float and self._last < t and xs.__class__ is complex
        and {" and ".join(z + ".__class__ is complex" for z in names)} and not more
    ):
        {values} = {reals}
        total = t + {" + ".join(f"a{i} + b{i}" for i in range(len(parts)))}
        if total - total == 0.0:
            u = f.u
            {cells} = {values}
            f.t[0] = t
            k = f.k
            f.triggers[k]()
            f.k = 1 - k
            self._last = t{kept}
            if t >= self._look_at:
                self._look(t, 2)
            y = f.y
            return complex(y[{law_y}], y[{law_y + 1}])
    if position is not None:  # the velocity formed above is formed again there
        return self._checked(t, xs, [_MISSING, {", ".join(names[1:])}], more, position)
    return self._checked(t, xs, [{", ".join(names)}], more, _MISSING)
"""
    scope = {"_MISSING": _MISSING}
    exec(compile(source, f"<FrameServo.update of {', '.join(names)}>", "exec"), scope)  # noqa: S102
    fn = scope["update"]
    fn.__doc__ = FrameServo.update.__doc__
    return fn


def _lean_names(names: tuple[str, ...]) -> bool:
    """Whether ``names`` can be the parameters of :func:`_lean_update`."""
    taken = {"self", "t", "xs", "more", "position", "f", "before", "u", "k", "y", "total"}
    return bool(names) and all(
        n.isidentifier() and not keyword.iskeyword(n) and n not in taken
        and not (len(n) > 1 and n[0] in "ab" and n[1:].isdigit())
        for n in names
    )  # fmt: skip
