"""The exact discrete identifier of ``xi``: the windowed estimators once a frame.

Under a velocity held between frames, the sums of the ``paper``,
``double-integral`` and ``least-squares`` forms have closed forms over each
interval, and the estimate is exact to rounding (:func:`sampled_identifier`).
"""

from __future__ import annotations

import math

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import Block, symbols
from ..blocks.identifier import velocity_labels
from ..blocks.imaging import complex_div, complex_mul, complex_mul_conj
from ..scenario.camera import CameraSpec
from ..scenario.sections import RESET_FRAMES, IdentifierSpec
from ..signals import labels
from .held import _finite

__all__ = [
    "sampled_identifier",
    "sampled_identifier_values",
    "velocity_delay",
    "MIN_NOISE_LEVEL",
    "RESET_FRAMES",
]


#: Floor of the noise level (px) that ``reset_threshold`` multiplies: a noise-free
#: camera still has rounding error of its own far below it.
MIN_NOISE_LEVEL = 1e-3


def velocity_delay(camera: CameraSpec, velocity_signal: str) -> int:
    """Frames an estimator delays its velocity input to pair it with the frame delivered.

    ``latency_frames``; one more for the command ``u``, which was held over the
    frame before the one whose end it is read at.

    Parameters
    ----------
    camera : CameraSpec
        The sampled camera (its ``latency_frames``).
    velocity_signal : {'vel', 'u'}
        The velocity the estimator reads: the arm's over the last frame, or
        the command.

    Returns
    -------
    int
        The delay, in frames.

    Examples
    --------
    >>> cam = CameraSpec(frame_rate=100.0, latency_frames=2)
    >>> velocity_delay(cam, "vel"), velocity_delay(cam, "u")
    (2, 3)
    """
    return camera.latency_frames + (1 if velocity_signal == "u" else 0)


#: The forms with an exact discrete identifier (a layout of :func:`_layout`).
_EXACT_FORMS = ("paper", "double-integral", "least-squares")

_ID_PARAMS = (
    "t0",
    "delta",
    "guard",
    "z_ref_0",
    "z_ref_1",
    "reset_window",
    "reset_level",
    "excitation_level",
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
    spec: IdentifierSpec,
    camera: CameraSpec,
    z_ref=(0.0, 0.0),
    *,
    vel_delay: int = 0,
    velocity_signal: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Runtime parameters and initial state of :func:`sampled_identifier`.

    Parameters
    ----------
    spec : IdentifierSpec
        The identifier: ``t0``, ``delta`` (s), ``guard``, reset settings, and
        its ``form``, which lays out the state.
    camera : CameraSpec
        The sampled camera, whose noise level scales the reset threshold.
    z_ref : pair of float, default (0, 0)
        Constant taken off ``xm`` in the sums (px), as the block was built.
    vel_delay : int, default 0
        Frames the velocity input is delayed (:func:`velocity_delay`): two
        states of the delay line each.
    velocity_signal : {'vel', 'u'}, optional
        The velocity read; with it the delay is :func:`velocity_delay`'s (the
        registry's ``frame_values`` contract) and ``vel_delay`` is not used.

    Returns
    -------
    p : numpy.ndarray
        ``t0``, ``delta``, ``guard``, ``z_ref``, ``reset_window``, the
        reset level and the excitation level (px).
    x0 : numpy.ndarray
        Zeros (the sums, the counts, the velocity's delay line) except the
        held and the last good estimate, which start at the prior ``xi``.
    """
    if velocity_signal is not None:
        vel_delay = velocity_delay(camera, velocity_signal)
    prior = spec.prior
    p = (spec.t0, spec.delta, spec.guard, *z_ref, spec.reset_window)
    p = np.array((*p, _reset_level(spec, camera), spec.excitation * camera.noise_level))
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

    A window's estimate is used once the image has moved
    ``spec.excitation`` noise levels in it (read from the estimate's
    numerator, scaled to the displacement over the window at a constant
    velocity); before, the last good estimate is held.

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
    if form not in _EXACT_FORMS:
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
        size = ca.sqrt(den[0] ** 2 + den[1] ** 2)
        good = ca.logic_and(size > P["guard"] * scale, scale > 0)
        # The image's motion in the window (px), from the numerator (xi den
        # and the frames' noise, not xi_hat times den, which a noisy
        # estimate inflates): scaled so that motion at a constant velocity
        # reads its displacement over the window.
        nc = ca.sqrt(Nc[0] ** 2 + Nc[1] ** 2)
        moved = ca.if_else(b > 0, 2 * nc / b if form == "paper" else 6 * nc / (b * b), 0)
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
        # |xi| times the end point's spread about its mean, sqrt(12) times its
        # RMS: a constant velocity's displacement over the window.
        spread = ca.sqrt(ca.fmax(Dr, 0))
        nc = ca.sqrt(Nc[0] ** 2 + Nc[1] ** 2)
        moved = ca.if_else(spread > 0, math.sqrt(12.0) * nc / (new["n"] * spread), 0)
    excited = ca.logic_or(P["excitation_level"] <= 0, moved >= P["excitation_level"])
    good = ca.logic_and(good, excited)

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
