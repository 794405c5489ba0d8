"""A real camera: frames, latency, noise, rounding, lost frames and jumps (``docs/design.md`` §3).

A sampled loop is a discrete-time interconnect whose step is the camera's
frame period ``T``.  Each block is a map from one frame to the next, built
from the continuous blocks' own CasADi definitions:

- the arm (with the joint PD on the dynamic arm) is integrated over one frame
  under the zero-order-held command by CasADi's ``integrator`` (RK4 sub-steps);
  its ``vel`` output is the end point's mean velocity over the last frame,
  from the joint angles, i.e. the velocity held since the previous frame;
- the camera samples ``xi f(q) + beta`` (the true ``xs``) and delivers ``xm``:
  plus the noise input, rounded to whole pixels if asked, ``latency_frames``
  frames late, NaN where the ``drop`` input says the frame is lost;
- the windowed estimators (``paper``, ``double-integral``, ``least-squares``)
  are exact discrete identifiers (:func:`sampled_identifier`); any other
  estimator and every law is its continuous block with its inputs held over
  the frame, integrated by the same ``integrator``;
- a frame that does not arrive (NaN) is skipped: estimators bridge it, laws
  hold their last command.

States stay finite (a lost frame is a flag, not a NaN in a state), so a
diverging run is still told from a lost frame.
"""

from __future__ import annotations

import math

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import Block, Check, block_of, symbols
from ..blocks.identifier import velocity_labels
from ..blocks.imaging import (
    camera_parameter_names,
    camera_parameters,
    complex_div,
    complex_mul,
    complex_mul_conj,
    image_point,
)
from ..model.kinematics import forward_kinematics, kinematics_functions
from ..scenario.spec import (
    MAX_FRAME_SUBSTEP,
    RESET_FRAMES,
    WINDOWED_FORMS,
    ArmSpec,
    CameraSpec,
    IdentifierSpec,
    check_count,
    held_substeps,
    spec_arg,
)
from ..signals import labels

__all__ = [
    "RESET_FRAMES",
    "MIN_NOISE_LEVEL",
    "discretise",
    "sampled",
    "sampled_camera",
    "sampled_camera_values",
    "sampled_reference",
    "sampled_plant",
    "sampled_identifier",
    "sampled_identifier_values",
    "camera_inputs",
    "frame_arrivals",
    "frame_counts",
    "REJECTED",
    "SAMPLED_INPUTS",
    "WINDOWED_FORMS",
    "MAX_FRAME_SUBSTEP",
    "held_substeps",
    "held_options",
    "velocity_delay",
    "show_lost_frames",
]

#: Floor of the noise level (px) that ``reset_threshold`` multiplies: a noise-free
#: camera still has rounding error of its own far below it.
MIN_NOISE_LEVEL = 1e-3

#: The inputs of a sampled loop: pixel noise and the lost-frame flag, per frame.
SAMPLED_INPUTS = (*labels("noise", 2), "drop[0]")


def held_options(dt: float, prior: complex | None = None) -> dict:
    """How a sampled loop discretises a block that reads the frames (:func:`discretise`'s keys).

    ``xs`` is read as the measured ``xm``, the inputs are held over each frame;
    an estimator (``prior`` given) takes :func:`held_substeps` RK4 sub-steps
    and puts out ``prior`` until its first frame, a law (no ``prior``) one.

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


def velocity_delay(camera: CameraSpec, velocity_signal: str) -> int:
    """Frames an estimator delays its velocity input to pair it with the frame delivered.

    ``latency_frames``; one more for the command ``u``, which was held over the
    frame before the one whose end it is read at.
    """
    return camera.latency_frames + (1 if velocity_signal == "u" else 0)


#: ``drop[0]`` of a frame that arrived but could not be measured (a detection
#: that failed: NaN given as its noise); 1 is a frame the camera lost.
REJECTED = 2.0


def frame_arrivals(W: np.ndarray, latency_frames: int) -> tuple[np.ndarray, int]:
    """Whether a frame arrived at each sample of a sampled run, and how many the camera lost.

    ``W`` is the run's camera inputs (noise and the drop flag, by sample); at
    sample ``k`` the frame taken at ``k - latency_frames`` arrives unless the
    camera lost it.  The count is of the lost frames the run would have
    received.

    Examples
    --------
    >>> W = np.zeros((3, 5))
    >>> W[2, 1] = 1.0  # the camera loses frame 1, which arrives one frame late
    >>> frame_arrivals(W, 1)
    (array([False,  True, False,  True,  True]), 1)
    """
    k, L = W.shape[1], latency_frames
    lost = (W[2] > 0.5) & (W[2] < REJECTED - 0.5)
    arrived = np.zeros(k, dtype=bool)
    if k <= L:
        return arrived, 0
    arrived[L:] = ~lost[: k - L]
    return arrived, int(lost[: k - L].sum())


def frame_counts(frames: int, dropped: int, rejected: int, resets=None) -> dict:
    """A sampled run's frame metrics, as ``metrics.json`` has them.

    ``resets`` (the identifier's restarted windows) is left out where the
    identifier has none to count (``None``).

    Examples
    --------
    >>> frame_counts(61, 2, 0)
    {'frames': 61, 'frames_dropped': 2, 'frames_rejected': 0}
    """
    out = {
        "frames": int(frames),
        "frames_dropped": int(dropped),
        "frames_rejected": int(rejected),
    }
    if resets is not None:
        out["identifier_resets"] = int(resets)
    return out


def show_lost_frames(signals: dict) -> None:
    """``xm`` as results show it, in place: NaN where no frame arrived (0 inside the loop)."""
    if "frame[0]" in signals:
        lost = signals["frame[0]"] < 0.5
        for key in ("xm[0]", "xm[1]"):
            signals[key] = np.where(lost, np.nan, signals[key])


def _finite(a) -> ca.SX:
    """1 where every entry of ``a`` is a finite number (NaN fails ``a == a``)."""
    ok = ca.SX(1)
    for i in range(a.numel()):
        ok = ca.logic_and(ok, ca.logic_and(a[i] == a[i], ca.fabs(a[i]) < ca.inf))
    return ok


def _held_integrator(name, dx, x, t, ts, u, p, dt, substeps, u_value):
    """``x(t + dt)`` with the input held at ``u_value``: CasADi's RK4 ``integrator``.

    The switching clock is the frame's own time: the law in force over a frame
    is decided when it starts.
    """
    tau = ca.SX.sym("tau")
    xv = ca.SX.sym("xv", x.numel())
    ode = ca.substitute(dx, ca.vertcat(t, ts, x), ca.vertcat(t + tau, t, xv))
    held = ca.vertcat(t, u, p)
    F = ca.integrator(
        f"{name}_frame",
        "rk",
        {"x": xv, "p": held, "t": tau, "ode": ode},
        0.0,
        float(dt),
        {"number_of_finite_elements": int(substeps), "simplify": True},
    )
    return F(x0=x, p=ca.vertcat(t, u_value, p))["xf"]


def discretise(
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
    """A continuous block as a sampled one: inputs held over each frame of ``dt`` s.

    The state is integrated over the frame by CasADi's RK4 ``integrator``
    (``substeps`` steps); the output is the continuous block's at the frame.

    Parameters
    ----------
    block : Block
        The continuous definition.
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
    >>> from visctrl.blocks.controllers import pi_controller
    >>> b = discretise(block_of(pi_controller()), 0.01, rename={"xs": "xm"}, measured="xm")
    >>> b.dt, b.inputs[:2], b.inputs[-1]
    (0.01, ('xm[0]', 'xm[1]'), 'frame[0]')

    Raises
    ------
    TypeError, ValueError
        For a ``dt`` that is not a finite number > 0, or ``substeps`` that is
        not a whole number >= 1; a :class:`visctrl.ScenarioError` (a
        ``ValueError``) for more than ``limits().max_frame_substeps`` of them.
    """
    dt, substeps = _frame_step(dt, substeps)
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


def _frame_step(dt, substeps) -> tuple[float, int]:
    """``dt`` and ``substeps`` of :func:`discretise`, checked before anything is built."""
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

    Examples
    --------
    >>> from visctrl.blocks.references import reference
    >>> sampled(reference(), 0.01).dt
    0.01
    """
    block = discretise(block_of(sys), dt, **kw)
    return block.iosys(name=sys.name)


def sampled_reference(sys: ct.InputOutputSystem, dt: float) -> ct.NonlinearIOSystem:
    """The reference once a frame: ``xsd`` at the frame, ``dxsd`` its mean rate over the next.

    Under a held command the image point moves by ``dt`` times the command's
    rate over a frame, so the feedforward that carries ``xsd`` from one frame
    to the next is ``(xsd(t + dt) - xsd(t)) / dt``, not the derivative at
    ``t``; with it and an exact ``xi`` the PI law's error obeys
    ``e[k+1] = e[k] - dt (K1 e[k] + K0 I[k])``, ``I[k+1] = I[k] + dt e[k]``.

    Examples
    --------
    >>> from visctrl.blocks.references import reference
    >>> sampled_reference(reference(), 0.01).output_labels
    ['xsd[0]', 'xsd[1]', 'dxsd[0]', 'dxsd[1]']
    """
    block = block_of(sys)
    base = discretise(block, dt)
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


# ----------------------------------------------------------------------------- camera
def _camera_params(spec: CameraSpec) -> tuple[list[str], list[float]]:
    # The continuous camera's, and whether to round to whole pixels.
    names = [*camera_parameter_names(spec), "quantize"]
    return names, [*camera_parameters(spec), float(spec.quantize)]


def sampled_camera_values(spec: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """Runtime parameters and initial state of :func:`sampled_camera` (no frame delivered yet)."""
    return np.array(_camera_params(spec)[1]), np.zeros(3 * spec.latency_frames)


def sampled_camera(
    spec: CameraSpec, arm: ArmSpec | None = None, *, name: str = "camera"
) -> ct.NonlinearIOSystem:
    """The camera delivering frames: ``q, noise, drop -> xs, xm, frame``.

    ``xs = xi f(q) + beta`` is the true image point at the frame (the camera
    takes each jump's values from its time on); ``xm`` is what the camera
    delivers: ``xs + noise``, rounded to whole pixels with ``quantize``, from
    ``latency_frames`` frames ago.  ``frame`` is 1 where a frame arrived and 0
    where it did not: lost (``drop > 0.5``), not finite (a NaN from the
    detector, given as a noise input), or before the first one arrives; ``xm``
    is then 0 in the loop, which cannot carry NaN, and NaN in a result of
    :func:`visctrl.run.simulation`.

    Parameters
    ----------
    spec : CameraSpec
        A sampled camera (``frame_rate`` given).
    arm : ArmSpec, optional
        The arm whose end point is imaged.
    name : str
        System name.

    Examples
    --------
    >>> cam = sampled_camera(CameraSpec(frame_rate=100.0, latency_frames=1))
    >>> cam.dt, cam.output_labels
    (0.01, ['xs[0]', 'xs[1]', 'xm[0]', 'xm[1]', 'frame[0]'])
    """
    if not spec.sampled:
        raise ValueError("spec: the camera has no frame_rate; use visctrl.camera()")
    arm = spec_arg(arm, ArmSpec, "arm")
    n, L = arm.n, spec.latency_frames
    names, values = _camera_params(spec)
    t, ts, x, u, p = symbols(3 * L, n + 3, len(names))
    q, noise, drop = u[:n], u[n : n + 2], u[n + 2]
    xs = image_point(p[:-1], q, arm.link_lengths, t)
    raw = xs + noise
    meas = ca.if_else(p[-1] > 0.5, ca.floor(raw + 0.5), raw)
    ok = ca.logic_and(drop <= 0.5, _finite(meas))  # drop: 1 lost, 2 arrived unusable
    meas = ca.if_else(ok, meas, 0)
    if L:
        line = ca.reshape(x, 3, L)  # columns: oldest first; rows: value, value, arrived
        out_val, out_ok = line[0:2, 0], line[2, 0]
        nxt = ca.horzcat(line[:, 1:], ca.vertcat(meas, ok))
        dx = ca.vec(nxt)
    else:
        out_val, out_ok, dx = meas, ok, None
    # python-control's interconnect cannot carry NaN (0 * NaN in its connection
    # map): a lost frame is the flag frame = 0, and xm is put out as NaN there
    # by visctrl.simulate.
    xm = ca.if_else(out_ok > 0.5, out_val, 0)
    states = [f"frame{j}_{k}" for j in range(L) for k in ("0", "1", "ok")]
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=ca.vertcat(xs, xm, out_ok),
        dx=dx,
        inputs=labels("q", n) + labels("noise", 2) + ["drop[0]"],
        outputs=labels("xs", 2) + labels("xm", 2) + ["frame[0]"],
        states=states,
        params=names,
        p_values=values,
        x0=np.zeros(3 * L),
        switch_times=[j.at for j in spec.jump],
        dt=spec.frame_period,
    )
    return block.iosys()


def camera_inputs(spec: CameraSpec, frames: int) -> np.ndarray:
    """The noise and lost-frame inputs of ``frames`` frames, drawn from ``spec.seed``.

    Rows ``noise[0]``, ``noise[1]`` (Gaussian, ``noise_px`` per axis) and
    ``drop[0]`` (1 with probability ``drop_rate``): the same sequence for both
    back ends.  The noise is drawn first, then the drops, from
    ``numpy.random.default_rng(seed)``.

    Examples
    --------
    >>> w = camera_inputs(CameraSpec(frame_rate=100.0, noise_px=0.5, seed=1), 4)
    >>> w.shape
    (3, 4)
    """
    rng = np.random.default_rng(spec.seed)
    noise = spec.noise_px * rng.standard_normal((2, frames))
    drop = (rng.random(frames) < spec.drop_rate).astype(float)
    return np.vstack([noise, drop])


# ----------------------------------------------------------------------------- arm
def sampled_plant(
    plant: ct.InputOutputSystem, arm: ArmSpec, dt: float, *, substeps: int, name: str = "arm"
) -> ct.NonlinearIOSystem:
    """The arm (with its joint loop) over one frame under a held command.

    ``plant`` is a continuous visctrl block or a fused loop of them whose
    outputs include ``q``; the sampled arm puts out the same signals at the
    frame, except ``vel``, which becomes the end point's mean velocity over the
    last frame, ``(f(q_k) - f(q_{k-1})) / dt``: the velocity held since the
    previous frame, as the joint encoders give it.

    Examples
    --------
    >>> from visctrl.blocks.arm import kinematic_arm
    >>> s = sampled_plant(kinematic_arm(), ArmSpec(), 0.01, substeps=10)
    >>> s.output_labels
    ['q[0]', 'q[1]', 'vel[0]', 'vel[1]']
    """
    base = discretise(block_of(plant), dt, substeps=substeps)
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


# ----------------------------------------------------------------------------- identifier
_ID_PARAMS = (
    "t0",
    "delta",
    "guard",
    "z_ref_0",
    "z_ref_1",
    "reset_window",
    "reset_level",
)


def _reset_level(spec: IdentifierSpec, camera: CameraSpec) -> float:
    # |r| of a complex residual with sigma per axis on both of its frames.
    return spec.reset_threshold * math.sqrt(2.0) * max(camera.noise_level, MIN_NOISE_LEVEL)


def _layout(form: str) -> list[tuple[str, int]]:
    """The discrete identifier's state, in order: (name, size)."""
    head = [("t_prev", 1), ("tw", 1), ("on", 1), ("w", 2), ("z_last", 2), ("w_last", 2)]
    if form == "paper":
        sums = [("Zc", 2), ("Zx", 2), ("V1", 2), ("E1", 1), ("zc", 2), ("zx", 2)]
    elif form == "double-integral":
        sums = [("Zc", 2), ("Zx", 2), ("ZTc", 2), ("ZTx", 2), ("V1", 2), ("V2", 2)]
        sums += [("E1", 1), ("E2", 1), ("zc", 2), ("zx", 2)]
    else:
        sums = [("n", 1), ("Sw", 2), ("Sww", 1), ("Szw", 2), ("Sz", 2)]
    tail = [("bad", 1), ("hold", 2), ("good", 2), ("skipped", 1), ("resets", 1)]
    return head + sums + tail


def sampled_identifier_values(
    spec: IdentifierSpec, camera: CameraSpec, z_ref=(0.0, 0.0), *, vel_delay: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Runtime parameters and initial state of :func:`sampled_identifier`."""
    prior = spec.prior
    p = (spec.t0, spec.delta, spec.guard, *z_ref, spec.reset_window)
    p = np.array((*p, _reset_level(spec, camera)))
    layout = _layout(spec.form)
    x0 = np.zeros(sum(k for _, k in layout) + 2 * vel_delay)
    names = [nm for nm, _ in layout]
    for key in ("hold", "good"):
        off = sum(k for _, k in layout[: names.index(key)])
        x0[off : off + 2] = (prior.real, prior.imag)
    return p, x0


def sampled_identifier(
    spec: IdentifierSpec,
    camera: CameraSpec,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """The exact discrete identifier of ``xi``: ``xm, vel -> xi`` once a frame.

    Under a velocity held between frames the end point, and so ``z``, moves
    linearly from frame to frame; the integrals of the ``paper`` and
    ``double-integral`` forms then have exact interval sums (the trapezoid for
    ``int z``, ``h/6 ((2a + b) z_a + (a + 2b) z_b)`` for ``int tau z`` on
    ``[a, b]``, and the held velocity against ``tau`` and ``tau^2`` in closed
    form), and the estimate is exact to rounding.  ``least-squares`` regresses
    the frames on ``w = int v`` with an intercept.

    A frame that did not arrive (``frame = 0``) or is not finite is skipped and
    counted (state ``skipped``).
    The sums bridge it exactly: over the gap ``z = z_a + xi (w - w_a)``, whose
    part in ``xi`` is carried to the denominator.  ``latency_frames`` is
    undone: each frame is taken at its own time ``t - latency T`` with the
    velocity of its interval (the velocity input is delayed as much).

    Resets (``spec.reset``) restart the window; the last good estimate is held
    until the new window is ``delta`` old.  ``residual``: the one-step
    prediction residual ``z_k - z_g - xi_hat (w_k - w_g)`` from the last frame
    ``g`` that fitted (the frame before, while the frames fit) is beyond
    ``reset_threshold`` times the residual's noise level, ``sqrt(2)`` times
    the camera's, for ``RESET_FRAMES`` (3) frames running; a window is tested
    once it is ``reset_window`` old.  An outlier is one frame and does not
    reset; a camera jump moves every later frame off the prediction and does.
    While frames miss, and after a reset, the estimate of the last frame that
    fitted is put out.

    Parameters
    ----------
    spec : IdentifierSpec
        Form (``paper``, ``double-integral`` or ``least-squares``), ``t0``,
        ``delta``, prior, guard and reset settings.
    camera : CameraSpec
        The sampled camera: frame period, latency and noise level.
    z_ref : pair
        Constant taken off ``xm`` in the sums (px), for rounding.
    velocity_signal : {'vel', 'u'}
        ``vel``: the arm's velocity over the last frame; ``u``: the command
        (which was held over the frame before, so it is delayed one more frame).
    name : str
        System name.

    Examples
    --------
    >>> cam = CameraSpec(frame_rate=100.0)
    >>> ident = sampled_identifier(IdentifierSpec(), cam)
    >>> ident.input_labels, ident.dt
    (['xm[0]', 'xm[1]', 'vel[0]', 'vel[1]', 'frame[0]'], 0.01)
    """
    form = spec.form
    if form not in WINDOWED_FORMS:
        raise ValueError(f"spec.form: {form!r} has no exact discrete form; use discretise()")
    velocity = velocity_labels(velocity_signal)
    T, L = camera.frame_period, camera.latency_frames
    d = velocity_delay(camera, velocity_signal)
    layout = _layout(form)
    nx = sum(k for _, k in layout)
    t, ts, x, u, p = symbols(nx + 2 * d, 5, len(_ID_PARAMS))
    P = dict(zip(_ID_PARAMS, [p[i] for i in range(len(_ID_PARAMS))], strict=True))
    z_ref_s = ca.vertcat(P["z_ref_0"], P["z_ref_1"])
    S, off = {}, 0
    for key, k in layout:
        S[key] = x[off : off + k]
        off += k
    line = ca.reshape(x[nx:], 2, d) if d else None
    v = line[:, 0] if d else u[2:4]
    tm = t - L * T  # when the frame now delivered was taken
    ok = ca.logic_and(u[4] > 0.5, _finite(u[0:2]))
    z = ca.if_else(ok, u[0:2] - z_ref_s, 0)
    on = S["on"] > 0.5
    tau_b = tm - S["tw"]
    a, b = S["t_prev"] - S["tw"], tau_b
    h = b - a
    w_b = S["w"] + h * v
    hold = S["hold"]

    # The one-step prediction from the last frame that fitted: the frame before
    # while the frames fit, and across a run of misses the one before them, so
    # that a camera jump keeps missing while an outlier misses once.
    pred = S["z_last"] + complex_mul(S["good"], w_b - S["w_last"])
    r = z - pred
    old = tau_b >= P["reset_window"] - 1e-9 * T
    # Only a window old enough to have an estimate is tested.
    exceed = ca.logic_and(ca.logic_and(ok, old), ca.sqrt(r[0] ** 2 + r[1] ** 2) > P["reset_level"])
    if spec.reset == "periodic":
        due = ca.logic_and(on, old)
    elif spec.reset == "residual":
        due = ca.logic_and(
            ca.logic_and(on, old), ca.logic_and(exceed, S["bad"] + 1 >= RESET_FRAMES)
        )
    else:
        due = ca.SX(0)
    begin = ca.logic_and(
        ca.logic_and(ok, tm >= P["t0"] - 1e-9 * T), ca.logic_or(ca.logic_not(on), due)
    )
    going = ca.logic_and(on, ca.logic_not(due))

    # The interval [a, b] of a window that goes on (z affine in xi across gaps).
    zc_b = ca.if_else(ok, z, S.get("zc", z))
    new, est = {}, None
    if form in ("paper", "double-integral"):
        zx_b = ca.if_else(ok, ca.DM.zeros(2), S["zx"] + h * v)
        zc_a, zx_a = S["zc"], S["zx"]
        speed = ca.sqrt(v[0] ** 2 + v[1] ** 2)
        b2a2 = h * (a + b)
        new["Zc"] = S["Zc"] + 0.5 * h * (zc_a + zc_b)
        new["Zx"] = S["Zx"] + 0.5 * h * (zx_a + zx_b)
        new["V1"] = S["V1"] + 0.5 * b2a2 * v
        new["E1"] = S["E1"] + 0.5 * b2a2 * speed
        new["zc"], new["zx"] = zc_b, zx_b
        if form == "paper":
            Nc = b * zc_b - new["Zc"]
            Nx = b * zx_b - new["Zx"]
            D, scale = new["V1"], new["E1"]
        else:
            b3a3 = h * (a * a + a * b + b * b)
            new["ZTc"] = S["ZTc"] + h / 6 * ((2 * a + b) * zc_a + (a + 2 * b) * zc_b)
            new["ZTx"] = S["ZTx"] + h / 6 * ((2 * a + b) * zx_a + (a + 2 * b) * zx_b)
            new["V2"] = S["V2"] + b3a3 / 3 * v
            new["E2"] = S["E2"] + b3a3 / 3 * speed
            Nc = 2 * new["ZTc"] - b * new["Zc"]
            Nx = 2 * new["ZTx"] - b * new["Zx"]
            D = b * new["V1"] - new["V2"]
            scale = b * new["E1"] - new["E2"]
        den = D - Nx  # xi D = Nc + xi Nx
        est = complex_div(Nc, den, safe=True)
        good = ca.sqrt(den[0] ** 2 + den[1] ** 2) > P["guard"] * scale
        good = ca.logic_and(good, scale > 0)
    else:
        inc = ca.if_else(ok, 1, 0)
        new["n"] = S["n"] + inc
        new["Sw"] = S["Sw"] + inc * w_b
        new["Sww"] = S["Sww"] + inc * (w_b[0] ** 2 + w_b[1] ** 2)
        new["Szw"] = S["Szw"] + inc * complex_mul_conj(w_b, z)
        new["Sz"] = S["Sz"] + inc * z
        Nc = new["n"] * new["Szw"] - complex_mul_conj(new["Sw"], new["Sz"])
        Dr = new["n"] * new["Sww"] - (new["Sw"][0] ** 2 + new["Sw"][1] ** 2)
        est = complex_div(Nc, ca.vertcat(Dr, 0), safe=True)
        scale = new["n"] * new["Sww"]
        good = ca.logic_and(Dr > P["guard"] * scale, scale > 0)

    # A window that begins now: this frame is its first point.
    first = {key: ca.DM.zeros(k) for key, k in layout}
    if form in ("paper", "double-integral"):
        first["zc"] = z
    else:
        first.update(n=ca.DM(1), Sz=z)
    active = ca.logic_and(going, ca.logic_and(b >= P["delta"] - 1e-9 * T, good))
    bad = ca.if_else(exceed, S["bad"] + 1, ca.if_else(ok, 0, S["bad"]))
    missing = bad > 0 if spec.reset == "residual" else ca.SX(0)
    # While frames miss the prediction and when a window restarts, the
    # estimate of the last frame that fitted.
    xi = ca.if_else(
        ca.logic_and(active, ca.logic_not(missing)), est, ca.if_else(due, S["good"], hold)
    )
    xi = ca.if_else(ca.logic_and(active, missing), S["good"], xi)

    nxt = {}
    for key, _ in layout:
        if key in new:
            nxt[key] = ca.if_else(begin, first[key], ca.if_else(going, new[key], S[key]))
    nxt["t_prev"] = ca.if_else(ca.logic_or(begin, going), tm, S["t_prev"])
    nxt["tw"] = ca.if_else(begin, tm, S["tw"])
    nxt["on"] = ca.if_else(begin, 1, ca.if_else(due, 0, S["on"]))
    nxt["w"] = ca.if_else(begin, ca.DM.zeros(2), ca.if_else(going, w_b, S["w"]))
    fits = ca.logic_and(ok, ca.logic_not(exceed))
    last = ca.logic_or(begin, ca.logic_and(going, fits))
    nxt["z_last"] = ca.if_else(last, z, S["z_last"])
    nxt["w_last"] = ca.if_else(
        begin, ca.DM.zeros(2), ca.if_else(ca.logic_and(going, fits), w_b, S["w_last"])
    )
    nxt["bad"] = ca.if_else(begin, 0, ca.if_else(going, bad, S["bad"]))
    nxt["hold"] = xi
    nxt["good"] = ca.if_else(ca.logic_and(active, ca.logic_not(missing)), est, S["good"])
    nxt["skipped"] = S["skipped"] + ca.if_else(ok, 0, 1)
    nxt["resets"] = S["resets"] + ca.if_else(ca.logic_and(due, S["on"] > 0.5), 1, 0)
    dx = [nxt[key] for key, _ in layout]
    if d:
        dx.append(ca.vec(ca.horzcat(line[:, 1:], u[2:4])))
    states = [f"{key}_{i}" if k > 1 else key for key, k in layout for i in range(k)]
    states += [f"v_line{j}_{i}" for j in range(d) for i in range(2)]
    params, x0 = sampled_identifier_values(spec, camera, z_ref, vel_delay=d)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=xi,
        dx=ca.vertcat(*dx),
        inputs=labels("xm", 2) + velocity + ["frame[0]"],
        outputs=labels("xi", 2),
        states=states,
        params=_ID_PARAMS,
        p_values=params,
        x0=x0,
        dt=T,
    )
    return block.iosys()
