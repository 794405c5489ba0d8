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
from ..errors import brief as _brief
from ..scenario.camera import CameraSpec
from ..scenario.checks import is_number
from ..scenario.sections import RESET_FRAMES, IdentifierSpec
from ..signals import labels
from .held import _finite

__all__ = [
    "sampled_identifier",
    "sampled_identifier_values",
    "reset_false_alarm_rate",
    "velocity_delay",
    "MIN_NOISE_LEVEL",
    "RESET_FRAMES",
]


#: Floor of the noise level (px) that ``reset_threshold`` multiplies: a noise-free
#: camera still has rounding error of its own far below it.
MIN_NOISE_LEVEL = 1e-3

#: Frames the running noise estimate averages over: the mean of the residuals
#: up to this many, an exponential average with this horizon after (about 1.4 %
#: relative spread of the estimate of the standard deviation).
NOISE_FRAMES = 1000

#: A residual whose square exceeds this many times the running estimate's
#: (four times its RMS) is left out of the noise estimate: a camera jump's, an
#: outlier's.  White noise is left out once in 9e6 frames, which biases the
#: estimate by 2e-6; an estimate too low grows back, as the residuals kept then
#: average above it.
NOISE_CLIP = 16.0


def _root(square):
    """``sqrt(square)`` for ``square >= 0``, and 0 below, with a derivative of 0 at 0.

    A tuning differentiates the frames' sums: an arm at rest (a bumpless
    start's first frame) moves by exactly nothing, where ``sqrt``'s
    derivative is NaN.
    """
    return ca.if_else(square > 0, ca.sqrt(square), 0)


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
    "noise_level",
    "reset_tolerance",
)


def reset_false_alarm_rate(threshold: float) -> float:
    """False alarms a frame of a ``residual`` reset under white pixel noise: a model, from above.

    A reset needs ``RESET_FRAMES`` (3) frames running to miss the one-step
    prediction from one frame ``g`` by more than ``threshold sqrt(2)`` noise
    levels.  Given the noise ``n_g`` of ``g``, each misses independently, with
    ``Q = P(|n - n_g| > threshold sqrt(2) sigma)`` (a noncentral chi-square of
    two degrees of freedom); the model is ``E[Q^3]`` over ``n_g``.  It leaves
    out that ``g`` itself fitted and that a reset restarts the test, which
    make false alarms rarer (``docs/benchmarks.md`` compares it with the
    measured rates), and the estimate's own error, which enters the residual
    times one frame's motion.  The rate does not depend on ``sigma``.

    Parameters
    ----------
    threshold : float
        ``reset_threshold``, in noise levels (> 0).

    Returns
    -------
    float
        False alarms per frame tested; times ``3600 f``, per hour at ``f`` frames a second.

    Examples
    --------
    >>> round(reset_false_alarm_rate(4.5) * 3600 * 1000, 2)  # per hour of frames at 1 kHz
    0.1
    """
    from scipy import integrate, stats

    if isinstance(threshold, bool) or not isinstance(threshold, (int, float, np.number)):
        raise TypeError(f"threshold: expected a number of noise levels, got {threshold!r}")
    if not (math.isfinite(threshold) and threshold > 0):
        raise ValueError(f"threshold: must be a finite number > 0, got {threshold!r}")
    c = float(threshold) * math.sqrt(2.0)

    def missed(a):
        return stats.rayleigh.pdf(a) * stats.ncx2.sf(c * c, 2, a * a) ** RESET_FRAMES

    return integrate.quad(missed, 0.0, c + 40.0, limit=200, points=[c / 2, c])[0]


def _reset_level(spec: IdentifierSpec, camera: CameraSpec) -> float:
    # |r| of a complex residual with sigma per axis on both of its frames.
    return spec.reset_threshold * math.sqrt(2.0) * max(camera.noise_level, MIN_NOISE_LEVEL)


def _layout(form: str) -> list[tuple[str, int]]:
    """The discrete identifier's state, in order: (name, size)."""
    head = [("t_prev", 1), ("tw", 1), ("on", 1), ("w", 2), ("z_last", 2), ("w_last", 2)]
    # gl, tl: the weights of the last frame that arrived in int z and int tau z
    # (they grow until the next one arrives); gg, gt, tt: the sums of the
    # products of the frames' weights, from which the noise's variance in the
    # numerator follows.
    if form == "paper":
        sums = [("Zc", 2), ("Zx", 2), ("V1", 2), ("E1", 1), ("zc", 2), ("zx", 2)]
        sums += [("gl", 1), ("gg", 1)]
    elif form == "double-integral":
        sums = [("Zc", 2), ("Zx", 2), ("ZTc", 2), ("ZTx", 2), ("V1", 2), ("V2", 2)]
        sums += [("E1", 1), ("E2", 1), ("zc", 2), ("zx", 2)]
        sums += [("gl", 1), ("tl", 1), ("gg", 1), ("gt", 1), ("tt", 1)]
    else:
        sums = [("n", 1), ("Sw", 2), ("Sww", 1), ("Szw", 2), ("Sz", 2)]
    tail = [("bad", 1), ("hold", 2), ("good", 2), ("skipped", 1), ("resets", 1), ("own", 1)]
    tail += [("noise_n", 1), ("noise_var", 1)]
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
        reset level and the excitation level (px), the camera's noise level
        (px) and ``reset_tolerance``.
    x0 : numpy.ndarray
        Zeros (the sums, the counts, the velocity's delay line) except the
        held and the last good estimate, which start at the prior ``xi``.
    """
    if velocity_signal is not None:
        vel_delay = velocity_delay(camera, velocity_signal)
    prior = spec.prior
    p = (spec.t0, spec.delta, spec.guard, *z_ref, spec.reset_window)
    levels = (_reset_level(spec, camera), spec.excitation * camera.noise_level)
    p = np.array((*p, *levels, camera.noise_level, spec.reset_tolerance))
    layout = _layout(spec.form)
    x0 = np.zeros(sum(k for _, k in layout) + 2 * vel_delay)
    names = [nm for nm, _ in layout]
    for key in ("hold", "good"):
        off = sum(k for _, k in layout[: names.index(key)])
        x0[off : off + 2] = (prior.real, prior.imag)
    return p, x0


def _arguments(spec, camera, z_ref) -> tuple[float, float]:
    """Refuse what :func:`sampled_identifier` cannot build from, naming it; ``z_ref`` as floats."""
    if not isinstance(spec, IdentifierSpec):
        raise TypeError(f"spec: expected a visctrl.IdentifierSpec, got {_brief(spec)}")
    if not isinstance(camera, CameraSpec):
        raise TypeError(f"camera: expected a visctrl.CameraSpec, got {_brief(camera)}")
    if camera.frame_rate is None:
        raise ValueError("camera: a sampled identifier needs the camera's frame_rate (Hz)")
    try:
        a, b = z_ref
        if not (is_number(a) and is_number(b) and math.isfinite(a) and math.isfinite(b)):
            raise TypeError
    except (TypeError, ValueError):
        raise TypeError(
            f"z_ref: expected a pair of finite numbers (px), got {_brief(z_ref)}"
        ) from None
    return float(a), float(b)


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
    until the new window is ``delta`` old and its estimate's predicted error
    is below ``spec.reset_tolerance`` times the estimate held.  The predicted
    error is the RMS of ``|xi_hat - xi|`` under white noise of the camera's
    noise level ``sigma`` per axis: the numerator is linear in the frames,
    ``sum_k c_k z_k``, and its noise has the variance ``2 sigma^2 sum_k
    c_k^2`` over the squared denominator (for ``least-squares``, ``2
    sigma^2 n / (n S_ww - |S_w|^2)``); the weights' sums are states
    (``gl``, ``gg``, and ``tl``, ``gt``, ``tt`` for ``double-integral``),
    exact for any intervals and lost frames.  ``residual``: the one-step
    prediction residual ``z_k - z_g - xi_hat (w_k - w_g)`` from the last frame
    ``g`` that fitted (the frame before, while the frames fit) is beyond
    ``reset_threshold`` times the residual's noise level, ``sqrt(2)`` times
    the camera's, for ``RESET_FRAMES`` (3) frames running; a window is tested
    once it is ``reset_window`` old and its own estimate is in use (state
    ``own``).  An outlier is one frame and does not reset; a camera jump
    moves every later frame off the prediction and does.  While frames
    miss, and after a reset, the estimate of the last frame that fitted is
    put out.

    The residuals of the frames a window's own estimate predicts also give a
    running estimate of the pixel noise per axis, ``sqrt(noise_var)`` (states
    ``noise_var``, ``noise_n``): the mean of ``|r|^2 / 4``, exponential over
    the last ``NOISE_FRAMES`` (1000), a residual beyond ``NOISE_CLIP`` (16)
    times the mean left out.  Without a ``residual`` reset no frame is set
    aside as a miss, and ``g`` is always the frame before.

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
    z_ref = _arguments(spec, camera, z_ref)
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
    r2 = r[0] ** 2 + r[1] ** 2
    old = tau_b >= P["reset_window"] - 1e-9 * T
    # Only a window old enough, and whose own estimate is in use, is tested:
    # until then the prediction is the estimate from before, which a window
    # begun by a camera jump would miss again and again.
    tested = ca.logic_and(ca.logic_and(ok, on), S["own"] > 0.5)
    exceed = ca.logic_and(ca.logic_and(tested, old), _root(r2) > P["reset_level"])
    if spec.reset != "residual":
        # No frame is set aside: the residuals (the noise estimate's) are
        # then those of consecutive frames, whatever the noise level given.
        exceed = ca.SX(0)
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
        speed = _root(v[0] ** 2 + v[1] ** 2)
        b2a2 = h * (a + b)
        new["Zc"] = S["Zc"] + 0.5 * h * (zc_a + zc_b)
        new["Zx"] = S["Zx"] + 0.5 * h * (zx_a + zx_b)
        new["V1"] = S["V1"] + 0.5 * b2a2 * v
        new["E1"] = S["E1"] + 0.5 * b2a2 * speed
        new["zc"], new["zx"] = zc_b, zx_b
        # The noise's weights: an interval gives its end points' weights to
        # their frames, a frame that did not arrive to the last one that did.
        gn = ca.if_else(ok, 0.5 * h, 0)
        dg = h - gn
        new["gg"] = S["gg"] + (S["gl"] + dg) ** 2 - S["gl"] ** 2 + gn**2
        new["gl"] = ca.if_else(ok, gn, S["gl"] + dg)
        if form == "paper":
            Nc = b * zc_b - new["Zc"]
            Nx = b * zx_b - new["Zx"]
            D, scale = new["V1"], new["E1"]
            # Nc's noise: b times the last frame's, less int z's weights.
            c2 = b * b - 2 * b * new["gl"] + new["gg"]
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
            tn = ca.if_else(ok, h / 6 * (a + 2 * b), 0)
            dtl = h / 6 * (2 * a + b) + ca.if_else(ok, 0, h / 6 * (a + 2 * b))
            gl, tl = S["gl"] + dg, S["tl"] + dtl
            new["gt"] = S["gt"] + gl * tl - S["gl"] * S["tl"] + gn * tn
            new["tt"] = S["tt"] + tl**2 - S["tl"] ** 2 + tn**2
            new["tl"] = ca.if_else(ok, tn, tl)
            # Nc's noise: each frame's weight is 2 (its int tau z) - b (its int z).
            c2 = 4 * new["tt"] - 4 * b * new["gt"] + b * b * new["gg"]
        den = D - Nx  # xi D = Nc + xi Nx
        est = complex_div(Nc, den, safe=True)
        size = _root(den[0] ** 2 + den[1] ** 2)
        good = ca.logic_and(size > P["guard"] * scale, scale > 0)
        # The image's motion in the window (px), from the numerator (xi den
        # and the frames' noise, not xi_hat times den, which a noisy
        # estimate inflates): scaled so that motion at a constant velocity
        # reads its displacement over the window.
        nc = _root(Nc[0] ** 2 + Nc[1] ** 2)
        moved = ca.if_else(b > 0, 2 * nc / b if form == "paper" else 6 * nc / (b * b), 0)
        noise2 = ca.fmax(c2, 0)
    else:
        inc = ca.if_else(ok, 1, 0)
        new["n"] = S["n"] + inc
        new["Sw"] = S["Sw"] + inc * w_b
        new["Sww"] = S["Sww"] + inc * (w_b[0] ** 2 + w_b[1] ** 2)
        new["Szw"] = S["Szw"] + inc * complex_mul_conj(w_b, z)
        new["Sz"] = S["Sz"] + inc * z
        Nc = new["n"] * new["Szw"] - complex_mul_conj(new["Sw"], new["Sz"])
        Dr = new["n"] * new["Sww"] - (new["Sw"][0] ** 2 + new["Sw"][1] ** 2)
        den = ca.vertcat(Dr, 0)
        est = complex_div(Nc, den, safe=True)
        scale = new["n"] * new["Sww"]
        good = ca.logic_and(Dr > P["guard"] * scale, scale > 0)
        # |xi| times the end point's spread about its mean, sqrt(12) times its
        # RMS: a constant velocity's displacement over the window.
        spread = _root(Dr)
        nc = _root(Nc[0] ** 2 + Nc[1] ** 2)
        moved = ca.if_else(spread > 0, math.sqrt(12.0) * nc / (new["n"] * spread), 0)
        # Nc's noise: sum_k |n w_k - Sw|^2 = n Dr times a frame's.
        noise2 = new["n"] * ca.fmax(Dr, 0)
    excited = ca.logic_or(P["excitation_level"] <= 0, moved >= P["excitation_level"])
    good = ca.logic_and(good, excited)
    # The estimate's predicted error, the RMS of |xi_hat - xi|: Nc's noise (a
    # frame's is 2 sigma^2) over |den|.  A window begun by a reset is used
    # once it is below reset_tolerance times the estimate held, whose size,
    # unlike the new one's, the noise does not move (measured against its own
    # size, the new estimate would pass first where the noise has made it
    # large); the first window replaces the prior at delta, as the paper's does.
    sigma2 = P["noise_level"] ** 2
    held2 = S["good"][0] ** 2 + S["good"][1] ** 2
    size2 = held2 * (den[0] ** 2 + den[1] ** 2)
    precise = 2 * sigma2 * noise2 <= P["reset_tolerance"] ** 2 * size2
    gated = ca.logic_and(S["resets"] > 0.5, P["reset_tolerance"] > 0)
    good = ca.logic_and(good, ca.logic_or(ca.logic_not(gated), precise))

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
    nxt["own"] = ca.if_else(
        begin, 0, ca.if_else(ca.logic_and(active, ca.logic_not(missing)), 1, S["own"])
    )
    # The noise per axis from the one-step residuals (two frames' noise each),
    # over the frames tested, a jump's and an outlier's left out.
    count = S["noise_n"]
    sample = ca.logic_and(
        ca.logic_and(tested, ca.logic_not(begin)),
        ca.logic_or(count < 0.5, r2 <= 4 * NOISE_CLIP * S["noise_var"]),
    )
    count_n = ca.fmin(count + 1, NOISE_FRAMES)
    nxt["noise_n"] = ca.if_else(sample, count_n, count)
    var_n = S["noise_var"] + (0.25 * r2 - S["noise_var"]) / count_n
    nxt["noise_var"] = ca.if_else(sample, var_n, S["noise_var"])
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
