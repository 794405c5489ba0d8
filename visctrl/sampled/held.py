"""Blocks over one frame: a continuous block integrated under inputs held over the frame.

:func:`discretise` turns a block's own CasADi definition into a map from one
frame to the next (RK4 sub-steps, a loop in the map), with delay lines for a
late camera and a held output where a frame is lost; :func:`sampled_reference`
and :func:`sampled_plant` are the reference and the arm so sampled.
"""

from __future__ import annotations

import math
from functools import partial

import casadi as ca
import control as ct
import numpy as np

from ..backends.compiled import rk4_substeps
from ..backends.symbolic import largest_rate
from ..blocks.block import Block, Check, block_of, block_transform
from ..errors import brief as _brief
from ..model.kinematics import forward_kinematics, kinematics_functions
from ..scenario.bounds import MAX_FRAME_SUBSTEP, check_count, held_substeps
from ..scenario.sections import ArmSpec
from ..signals import labels
from . import rotated

__all__ = [
    "discretise",
    "frame_step",
    "sampled",
    "sampled_reference",
    "sampled_plant",
    "plant_substeps",
    "held_options",
    "MAX_FRAME_SUBSTEP",
    "held_substeps",
]


def held_options(dt: float, prior: complex | None = None) -> dict:
    """How a sampled loop discretises a block that reads the frames (:func:`discretise`'s keys).

    ``xs`` is read as the measured ``xm``, the inputs are held over each frame;
    an estimator (``prior`` given) takes :func:`held_substeps` RK4 sub-steps
    and puts out ``prior`` until its first frame, a law (no ``prior``) one.

    Parameters
    ----------
    dt : float
        Frame period (s).
    prior : complex, optional
        The estimator's prior ``xi`` (px/m), held as its output until the
        first frame arrives; None (the default) for a law.

    Returns
    -------
    dict
        Keywords of :func:`discretise`: ``rename``, ``measured``,
        ``substeps`` and, for an estimator, ``hold0``.

    Raises
    ------
    ScenarioError
        For an estimator's frame needing more than
        ``limits().max_frame_substeps`` sub-steps.

    Examples
    --------
    >>> held_options(0.01)
    {'rename': {'xs': 'xm'}, 'measured': 'xm', 'substeps': 1}
    >>> held_options(0.01, -400 + 0j)["substeps"]
    10
    """
    opts = {"rename": {"xs": "xm"}, "measured": "xm"}
    if prior is None:
        return {**opts, "substeps": 1}
    return {**opts, "substeps": held_substeps(dt), "hold0": (prior.real, prior.imag)}


def _finite(a) -> ca.SX:
    """1 where every entry of ``a`` is a finite number (NaN fails ``a == a``)."""
    ok = ca.SX(1)
    for i in range(a.numel()):
        ok = ca.logic_and(ok, ca.logic_and(a[i] == a[i], ca.fabs(a[i]) < ca.inf))
    return ok


def _held_integrator(name, dx, x, t, ts, u, p, dt, substeps, u_value):
    """``x(t + dt)`` with the input held at ``u_value``: ``substeps`` classical RK4 steps.

    The arithmetic of CasADi's RK4 ``integrator``, step for step, but as a
    loop: one sub-step is a function, folded over the frame, and the frame a
    call that the block's expressions keep (never inlined), so that they, and
    the C the compiled back end generates from them, are the same size for
    ten sub-steps and for a thousand.  The switching clock is the frame's own
    time: the law in force over a frame is decided when it starts.  Built
    within :func:`~visctrl.sampled.rotated.rotated_stages`, the frame takes
    sub-steps whose later stages rotate the first stage's sines and cosines
    (the same arithmetic to rounding), and the plain ones for a frame the
    rotation's series cannot take.
    """
    n, nx = int(substeps), x.numel()
    h = float(dt) / n
    tau, xv, j = ca.SX.sym("tau"), ca.SX.sym("xv", nx), ca.SX.sym("j")
    held = ca.vertcat(t, u, p)
    ode = ca.Function(
        f"{name}_ode",
        [tau, xv, held],
        [ca.substitute(dx, ca.vertcat(t, ts, x), ca.vertcat(t + tau, t, xv))],
    )
    # The first stage at tau itself: the expressions, and so the results, as before.
    xn = rotated.rk4(lambda c, xs: ode(tau + c if c else tau, xs, held), xv, h)
    xn = ca.substitute(xn, tau, j * h)
    # The sub-step's index rides with the state: its time is j h, as the
    # integrator's, and no constant of the code grows with the count.
    step = ca.Function(f"{name}_substep", [ca.vertcat(xv, j), held], [ca.vertcat(xn, j + 1)])
    start, now = ca.vertcat(x, 0), ca.vertcat(t, u_value, p)
    if n == 1:  # a law's frame: one step, inline
        return step(start, now)[:nx]
    z, hv = ca.MX.sym("z", nx + 1), ca.MX.sym("held", held.numel())
    x_end = plain = step.fold(n)(z, ca.repmat(hv, 1, n))[:nx]
    fast = rotated.rotated_substep(name, ode, nx, h) if rotated.active() else None
    if fast is not None:
        end = fast.fold(n)(ca.vertcat(z, 0), ca.repmat(hv, 1, n))
        went = ca.MX.sym("went", nx)
        # Short-circuit: the plain sub-steps run only for a frame the series cannot take.
        redo = ca.Function.if_else(
            f"{name}_frame_redo",
            ca.Function(f"{name}_frame_kept", [went, z, hv], [went]),
            ca.Function(f"{name}_frame_plain", [went, z, hv], [plain]),
        )
        x_end = redo(end[-1] <= rotated.DELTA_MAX, end[:nx], z, hv)
    frame = ca.Function(f"{name}_frame", [z, hv], [x_end], {"never_inline": True})
    return frame(start, now)


@block_transform
def discretise(
    block: Block | ct.InputOutputSystem,
    dt: float,
    *,
    substeps: int = 1,
    measured: str | None = None,
    rename: dict[str, str] | None = None,
    delay: dict[str, int] | None = None,
    hold0=None,
    name: str | None = None,
) -> Block | ct.InputOutputSystem:
    """A continuous block as a sampled one: inputs held over each frame of ``dt`` s.

    The state is integrated over the frame in ``substeps`` classical RK4
    steps, the arithmetic of CasADi's RK4 ``integrator``, kept as a loop (a
    call to one sub-step folded over the frame): the map's expressions, and
    the compiled back end's C, do not grow with ``substeps``.  The output is
    the continuous block's at the frame.

    Parameters
    ----------
    block : Block or BlockSystem
        The continuous definition, or its python-control system (a system
        is then returned, of its name unless ``name`` is given, its
        parameters kept).
    dt : float
        Frame period (s).
    substeps : int
        RK4 steps per frame.
    measured : str, optional
        An input signal (after ``rename``) that can be lost: the block gets an
        input ``frame[0]``, and where it is 0 (or the signal is not finite)
        the state is frozen and the output held at its last value.
    rename : dict, optional
        Input signal renames, e.g. ``{"xs": "xm"}`` for a block that reads the
        measured point.
    delay : dict, optional
        Input signals to delay by a number of frames (a camera's latency:
        the velocity that goes with a late frame is as late).
    hold0 : array_like, optional
        The held output before the first frame arrives (default zero).
    name : str, optional
        Name of the sampled block (default: the block's).

    Examples
    --------
    >>> import visctrl
    >>> law = visctrl.pi_controller()
    >>> b = discretise(law, 0.01, rename={"xs": "xm"}, measured="xm")
    >>> b.dt, b.input_labels[:2], b.input_labels[-1]
    (0.01, ['xm[0]', 'xm[1]'], 'frame[0]')

    Raises
    ------
    TypeError, ValueError
        For a ``block`` that is neither, a ``dt`` that is not a finite number
        > 0, or ``substeps`` that is not a whole number >= 1; a :class:`visctrl.ScenarioError` (a
        ``ValueError``) for more than ``limits().max_frame_substeps`` of them.
        For an arm (a block that puts out ``q`` and ``vel``) or a reference
        (``xsd`` and ``dxsd``):
        the sampled loop's are :func:`sampled_plant` (``vel`` the mean over
        the last frame) and :func:`sampled_reference` (``dxsd`` the mean rate
        over the next), with which the identifier and the PI law are exact.
    """
    outputs = {s.split("[", 1)[0] for s in block.outputs}
    # An arm puts out its joints and its end point's velocity; a reference its
    # point and rate.  A block of the user's with one of the names is neither.
    if {"q", "vel"} <= outputs:
        raise ValueError(
            f"block: {block.name!r} is an arm (it puts out vel): its frame map is "
            "visctrl.sampled_plant(arm_system, arm_spec, dt, substeps=...), whose vel is the "
            "mean velocity over the last frame (held, J(q) u passes the command straight back)"
        )
    if {"xsd", "dxsd"} <= outputs:
        raise ValueError(
            f"block: {block.name!r} is a reference (it puts out dxsd): its frame map is "
            "visctrl.sampled_reference(reference_system, dt), whose dxsd is the mean rate over "
            "the next frame, the feedforward with which the sampled PI law is exact"
        )
    if block.dt is not None:
        raise ValueError(
            f"block: {block.name!r} is sampled already (every {block.dt:g} s); discretise "
            "the continuous block"
        )
    _known_inputs(block, rename, measured, delay)
    return _held_block(
        block,
        dt,
        substeps=substeps,
        measured=measured,
        rename=rename,
        delay=delay,
        hold0=hold0,
        name=name,
    )


def _known_inputs(block: Block, rename, measured, delay) -> None:
    """Refuse a ``rename``, ``measured`` or ``delay`` that names no input of ``block``.

    A misspelt one would leave the block reading the signal it read before
    (the true ``xs`` for the measured ``xm``, say), which the interconnect
    then wires without a word.
    """
    kinds = list(dict.fromkeys(s.split("[", 1)[0] for s in block.inputs))
    for key, value in (("rename", rename), ("delay", delay)):
        if value is not None and not isinstance(value, dict):
            raise TypeError(f"{key}: expected a dict of input signal names, got {_brief(value)}")
    have = ", ".join(kinds) or "none"
    for old in rename or {}:
        if old not in kinds:
            raise ValueError(f"rename: {old!r} is not an input of {block.name!r} ({have})")
    after = [(rename or {}).get(k, k) for k in kinds]
    then = ", ".join(after) or "none"
    if measured is not None and measured not in after:
        raise ValueError(
            f"measured: {measured!r} is not an input of {block.name!r} after rename ({then})"
        )
    for kind in delay or {}:
        if kind not in after:
            raise ValueError(f"delay: {kind!r} is not an input of {block.name!r} ({then})")


def _held_block(
    block: Block,
    dt: float,
    *,
    substeps: int = 1,
    measured: str | None = None,
    rename: dict[str, str] | None = None,
    delay: dict[str, int] | None = None,
    hold0=None,
    name: str | None = None,
) -> Block:
    """:func:`discretise` of any block, an arm's or a reference's too (their own maps' base)."""
    dt, substeps = frame_step(dt, substeps)
    rename, delay = dict(rename or {}), dict(delay or {})
    t, ts, x, u, p = block.t, block.ts, block.x, block.u, block.p
    inputs = [_renamed(s, rename) for s in block.inputs]
    kinds = [s.split("[", 1)[0] for s in inputs]
    # Delay lines: the block sees the input of d frames ago.
    line_x, line_next, seen = [], [], []
    for i, kind in enumerate(kinds):
        d = delay.get(kind, 0)
        if d <= 0:
            seen.append(u[i])
            continue
        buf = ca.SX.sym(f"{kind}_line_{i}", d)
        line_x.append(buf)
        # (CasADi slices a 1 x 1 symbol's [1:] as 1 x 0, which vertcat does not drop.)
        line_next.append(ca.vertcat(buf[1:d], u[i]) if d > 1 else u[i])
        seen.append(buf[0])
    seen = ca.vertcat(*seen) if seen else ca.SX(0, 1)
    lines = ca.vertcat(*line_x) if line_x else ca.SX(0, 1)
    line_states = [
        f"line{j}_{label.replace('[', '_').rstrip(']')}"
        for label, k in zip(inputs, kinds, strict=True)
        for j in range(delay.get(k, 0))
    ]
    mask = [k == measured for k in kinds]
    if any(mask):
        flag = ca.SX.sym("frame")
        ok = ca.logic_and(
            flag > 0.5, _finite(ca.vertcat(*[seen[i] for i, m in enumerate(mask) if m]))
        )
        u_all, inputs = ca.vertcat(u, flag), inputs + ["frame[0]"]
    else:
        ok, u_all = 1, u
    # A lost input is replaced by zero inside the block's expressions, whose
    # results are then not used: NaN must not reach a state.
    clean = ca.vertcat(*[ca.if_else(ok, seen[i], 0) if m else seen[i] for i, m in enumerate(mask)])
    y = ca.substitute(block.y, ca.vertcat(ts, u), ca.vertcat(t, clean))
    if x.numel():
        xn = _held_integrator(block.name, block.dx, x, t, ts, u, p, dt, substeps, clean)
    else:
        xn = ca.SX(0, 1)
    states, x_all, x_next, x0 = list(block.states), [x], [xn], [block.x0]
    if any(mask):
        hold = ca.SX.sym("y_hold", y.numel())
        y_out = ca.if_else(ok, y, hold)
        x_next = [ca.if_else(ok, xn, x)] if x.numel() else []
        x_all, x_next = x_all + [hold], x_next + [y_out]
        states += ["hold_" + s.replace("[", "_").rstrip("]") for s in block.outputs]
        x0 += [np.zeros(y.numel()) if hold0 is None else np.asarray(hold0, dtype=float)]
        y = y_out
    x_all.append(lines)
    x_next += line_next
    states += line_states
    x0.append(np.zeros(lines.numel()))

    def held(e):
        return None if e is None else ca.substitute(e, ca.vertcat(ts, u), ca.vertcat(t, clean))

    checks = [Check(held(c.expr), c.message, held(c.signed)) for c in block.checks]
    if x.numel():
        # python-control's update sees the frames only: a measure whose sign
        # changes from one frame to the next has crossed between them.
        checks += [
            _crossing(held(c.signed), x, x_next[0], block.name, dt)
            for c in block.checks
            if c.signed is not None and ca.depends_on(c.signed, x)  # a joint PD's is its input's
        ]
    return Block(
        block.name if name is None else name,
        t=t,
        ts=ts,
        x=ca.vertcat(*x_all),
        u=u_all,
        p=p,
        y=y,
        dx=ca.vertcat(*x_next) if x_next else None,
        inputs=inputs,
        outputs=block.outputs,
        states=states,
        params=block.params,
        p_values=block.p_values,
        x0=np.concatenate(x0),
        checks=checks,
        dt=dt,
    )


def _crossing(signed: ca.SX, x: ca.SX, x_next: ca.SX, name: str, dt: float) -> Check:
    """A check that ``signed`` keeps its sign from a frame's state to the next's."""
    return Check(signed * ca.substitute(signed, x, x_next), partial(_crossed, name, dt))


def _crossed(name: str, dt: float, t: float, _x, _u) -> str:
    return (
        f"{name}: crossed a singular configuration between t = {t:.4f} and {t + dt:.4f} s "
        "(the sign of det J changed within one frame)"
    )


def frame_step(dt: float, substeps: int) -> tuple[float, int]:
    """``dt`` and ``substeps`` of :func:`discretise`, checked before anything is built.

    Parameters
    ----------
    dt : float
        Frame period (s), a finite number > 0.
    substeps : int
        RK4 steps per frame, a whole number from 1 to ``limits().max_frame_substeps``.

    Returns
    -------
    tuple
        ``(float(dt), int(substeps))``.

    Raises
    ------
    TypeError, ValueError
        Naming the argument; a :class:`visctrl.ScenarioError` (a ``ValueError``)
        beyond the limit.

    Examples
    --------
    >>> frame_step(0.01, 10)
    (0.01, 10)
    >>> frame_step(0.0, 1)
    Traceback (most recent call last):
    ...
    ValueError: dt: the frame period must be a finite number > 0 (s), got 0.0
    """
    if isinstance(dt, bool) or not isinstance(dt, (int, float, np.integer, np.floating)):
        raise TypeError(f"dt: expected a number of seconds, got {type(dt).__name__}")
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"dt: the frame period must be a finite number > 0 (s), got {dt!r}")
    if isinstance(substeps, bool) or not isinstance(substeps, (int, np.integer)):
        raise TypeError(f"substeps: expected a whole number >= 1, got {substeps!r}")
    if substeps < 1:
        raise ValueError(f"substeps: expected a whole number >= 1, got {substeps}")
    return float(dt), check_count(
        "substeps", substeps, "max_frame_substeps", "RK4 sub-steps a frame"
    )


def _renamed(label: str, rename: dict[str, str]) -> str:
    kind, _, rest = label.partition("[")
    return f"{rename.get(kind, kind)}[{rest}" if rest else rename.get(kind, kind)


def sampled(sys: ct.InputOutputSystem, dt: float, **kw) -> ct.NonlinearIOSystem:
    """:func:`discretise` for a system made by a visctrl factory; returns the sampled system.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A continuous system made by a visctrl factory (one that carries its
        :class:`~visctrl.Block`).
    dt : float
        Frame period (s).
    **kw
        Keywords of :func:`discretise` (``substeps``, ``measured``,
        ``rename``, ``delay``, ``hold0``); an unknown one is a ``TypeError``
        naming it.  The sampled system keeps the name of ``sys``.

    Returns
    -------
    control.NonlinearIOSystem
        The system once a frame (``dt`` set).

    Examples
    --------
    >>> from visctrl.blocks.controllers import pi_controller
    >>> sampled(pi_controller(), 0.01).dt
    0.01
    """
    block = discretise(block_of(sys), dt, **kw)
    return block.iosys(name=sys.name)


def _puts_out(block: Block, wanted: list[str], name: str, what: str) -> None:
    missing = [s for s in wanted if s not in block.outputs]
    if missing:
        raise ValueError(
            f"{name}: {block.name!r} is not {what}: it puts out no {missing[0]} "
            f"({', '.join(block.outputs)})"
        )


def sampled_reference(sys: ct.InputOutputSystem, dt: float) -> ct.NonlinearIOSystem:
    """The reference once a frame: ``xsd`` at the frame, ``dxsd`` its mean rate over the next.

    Under a held command the image point moves by ``dt`` times the command's
    rate over a frame, so the feedforward that carries ``xsd`` from one frame
    to the next is ``(xsd(t + dt) - xsd(t)) / dt``, not the derivative at
    ``t``; with it and an exact ``xi`` the PI law's error obeys
    ``e[k+1] = e[k] - dt (K1 e[k] + K0 I[k])``, ``I[k+1] = I[k] + dt e[k]``.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The continuous reference (:func:`~visctrl.reference`).
    dt : float
        Frame period (s).

    Returns
    -------
    control.NonlinearIOSystem
        The sampled reference, with the name of ``sys``.

    Examples
    --------
    >>> import visctrl
    >>> visctrl.sampled_reference(visctrl.reference(), 0.01).output_labels
    ['xsd[0]', 'xsd[1]', 'dxsd[0]', 'dxsd[1]']
    """
    block = block_of(sys)
    _puts_out(block, labels("xsd", 2) + labels("dxsd", 2), "sys", "a reference")
    base = _held_block(block, dt)
    ix = [base.outputs.index(s) for s in labels("xsd", 2)]
    idx = [base.outputs.index(s) for s in labels("dxsd", 2)]
    xsd = ca.vertcat(*[base.y[i] for i in ix])
    rate = (ca.substitute(xsd, base.t, base.t + dt) - xsd) / dt
    y = [base.y[i] for i in range(base.y.numel())]
    for k, i in enumerate(idx):
        y[i] = rate[k]
    fields = {k: getattr(base, k) for k in ("t", "ts", "x", "u", "p")}
    return Block(
        base.name,
        **fields,
        y=ca.vertcat(*y),
        inputs=base.inputs,
        outputs=base.outputs,
        params=base.params,
        p_values=base.p_values,
        dt=dt,
    ).iosys(name=sys.name)


def plant_substeps(plant: ct.InputOutputSystem, dt: float) -> int:
    """RK4 sub-steps of a plant over a frame of ``dt``: as a sampled loop's arm takes them.

    Enough that a sub-step is at most ``MAX_FRAME_SUBSTEP`` (1 ms) and that
    the plant's fastest mode at its initial state (CasADi's Jacobian of its
    state map, the input zero) stays within the margin of RK4's stability
    bound that the compiled back end keeps: ``visctrl.loops.frame_substeps``
    of a scenario, for a plant of one's own.

    Parameters
    ----------
    plant : control.InputOutputSystem
        A continuous visctrl block, or a fused loop of them.
    dt : float
        Frame period (s).

    Raises
    ------
    ScenarioError
        For more sub-steps than ``limits().max_frame_substeps``, naming ``dt``.

    Examples
    --------
    >>> import visctrl
    >>> plant_substeps(visctrl.kinematic_arm(), 0.01)  # no mode: a millisecond a step
    10
    """
    dt = frame_step(dt, 1)[0]
    b = block_of(plant)
    need = held_substeps(dt, "dt")
    if b.x.numel():
        need = max(need, mode_substeps(plant_jacobian(b), dt, b.x0, b.p_values)[0])
    advice = "the plant's fastest mode needs them; a shorter dt or a softer joint loop needs fewer"
    return check_count("dt", need, "max_frame_substeps", "RK4 sub-steps a frame", advice)


def plant_jacobian(block: Block) -> ca.Function:
    """``(x, u, p) -> d(dx)/dx``: a plant block's Jacobian in its state, where its modes are.

    Taken at ``t = 0``: an arm's state map does not read the time.

    Parameters
    ----------
    block : Block
        A continuous block (a plant, or a fused loop of them).
    """
    jac = ca.jacobian(block.dx, block.x) if block.x.numel() else ca.SX(0, 0)
    jac = ca.substitute(jac, ca.vertcat(block.t, block.ts), ca.DM.zeros(2))
    return ca.Function("plant_jacobian", [block.x, block.u, block.p], [jac])


def mode_substeps(jacobian: ca.Function, dt: float, x, p) -> tuple[int, float]:
    """RK4 sub-steps over ``dt`` that keep the fastest mode at ``x`` within the stability margin.

    Returns the count and the mode's rate ``|lambda|`` (1/s).

    The margin of RK4's stability bound that the compiled back end keeps
    (``visctrl.backends.compiled.rk4_substeps``), the input zero.

    Parameters
    ----------
    jacobian : casadi.Function
        :func:`plant_jacobian` of the plant.
    dt : float
        The frame's length (s).
    x, p : array_like
        The state and the parameters where the modes are read.
    """
    rate = float(largest_rate(jacobian(x, np.zeros(jacobian.nnz_in(1)), p)))
    return int(rk4_substeps(dt, rate)), rate


def sampled_plant(
    plant: ct.InputOutputSystem,
    arm: ArmSpec,
    dt: float,
    *,
    substeps: int | None = None,
    name: str = "arm",
) -> ct.NonlinearIOSystem:
    """The arm (with its joint loop) over one frame under a held command.

    ``plant`` is a continuous visctrl block or a fused loop of them whose
    outputs include ``q``; the sampled arm puts out the same signals at the
    frame, except ``vel``, which becomes the end point's mean velocity over the
    last frame, ``(f(q_k) - f(q_{k-1})) / dt``: the velocity held since the
    previous frame, as the joint encoders give it.

    Parameters
    ----------
    plant : control.InputOutputSystem
        The continuous arm (:func:`~visctrl.kinematic_arm`), or the dynamic
        arm fused with its joint PD loop.
    arm : ArmSpec
        The arm's geometry, for the end point's position (``link_lengths``)
        and its value at the start (``q0``).
    dt : float
        Frame period (s).
    substeps : int, optional
        RK4 steps per frame (keyword only); by default :func:`plant_substeps`
        of ``plant``, as a scenario's sampled loop chooses them.
    name : str, default 'arm'
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        The sampled arm, with the states of ``plant`` then the end point's
        position at the previous frame (m).

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.sampled_plant(visctrl.kinematic_arm(), ArmSpec(), 0.01, substeps=10)
    >>> s.output_labels
    ['q[0]', 'q[1]', 'vel[0]', 'vel[1]']
    """
    if not isinstance(arm, ArmSpec):
        raise TypeError(f"arm: expected a visctrl.ArmSpec, got {_brief(arm)}")
    _puts_out(block_of(plant), labels("q", arm.n), "plant", f"an arm of {arm.n} joints")
    if substeps is None:
        substeps = plant_substeps(plant, dt)
    base = _held_block(block_of(plant), dt, substeps=substeps)
    n = arm.n
    iq = [base.outputs.index(s) for s in labels("q", n)]
    q = ca.vertcat(*[base.y[i] for i in iq])
    f = forward_kinematics(q, arm.link_lengths)
    prev = ca.SX.sym("end_prev", 2)
    vel = (f - prev) / dt
    y = [vel[int(s[4])] if s.startswith("vel[") else base.y[i] for i, s in enumerate(base.outputs)]
    end0 = kinematics_functions(arm.link_lengths).position(arm.q0)
    block = Block(
        name,
        t=base.t,
        ts=base.ts,
        x=ca.vertcat(base.x, prev),
        u=base.u,
        p=base.p,
        y=ca.vertcat(*y),
        dx=ca.vertcat(base.dx, f),
        inputs=base.inputs,
        outputs=base.outputs,
        states=base.states + ("end_prev_0", "end_prev_1"),
        params=base.params,
        p_values=base.p_values,
        x0=np.concatenate([base.x0, np.asarray(end0, dtype=float).ravel()]),
        checks=base.checks,
        dt=dt,
    )
    return block.iosys()
