"""The sampled camera: its frames, late, noisy, rounded or lost, and their counts in a run."""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import Block, symbols
from ..blocks.imaging import camera_parameter_names, camera_parameters, image_point
from ..scenario.camera import CameraSpec
from ..scenario.checks import spec_arg
from ..scenario.sections import ArmSpec
from ..signals import labels
from .held import _finite

__all__ = [
    "sampled_camera",
    "sampled_camera_values",
    "camera_inputs",
    "frame_arrivals",
    "frame_counts",
    "show_lost_frames",
    "REJECTED",
    "SAMPLED_INPUTS",
]


#: The inputs of a sampled loop: pixel noise and the lost-frame flag, per frame.
SAMPLED_INPUTS = (*labels("noise", 2), "drop[0]")


#: ``drop[0]`` of a frame that arrived but could not be measured (a detection
#: that failed: NaN given as its noise); 1 is a frame the camera lost.
REJECTED = 2.0


def frame_arrivals(W: np.ndarray, latency_frames: int) -> tuple[np.ndarray, int]:
    """Whether a frame arrived at each sample of a sampled run, and how many the camera lost.

    ``W`` is the run's camera inputs (noise and the drop flag, by sample); at
    sample ``k`` the frame taken at ``k - latency_frames`` arrives unless the
    camera lost it.  The count is of the lost frames the run would have
    received.

    Parameters
    ----------
    W : numpy.ndarray
        The camera inputs, shape ``(3, samples)``: rows ``noise[0]``,
        ``noise[1]`` (px) and ``drop[0]`` (1 a frame the camera lost,
        :data:`REJECTED` one that arrived unusable, else 0).
    latency_frames : int
        Frames between a frame's capture and its arrival
        (``camera.latency_frames``).

    Returns
    -------
    arrived : numpy.ndarray of bool
        One per sample: whether a frame arrived there.
    lost : int
        Frames the camera lost among those that would have arrived in the run.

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

    Parameters
    ----------
    frames : int
        Frames of the run (samples of the sampled loop).
    dropped : int
        Frames the camera lost.
    rejected : int
        Frames that arrived but could not be measured (not finite).
    resets : int, optional
        Windows the identifier restarted (``identifier.reset``); None, the
        default, where it has none.

    Returns
    -------
    dict
        ``frames``, ``frames_dropped``, ``frames_rejected`` and, where
        counted, ``identifier_resets``, each an int.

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
    """``xm`` as results show it, in place: NaN where no frame arrived (0 inside the loop).

    Parameters
    ----------
    signals : dict
        A run's signals by label (arrays over the output times); ``xm[0]``
        and ``xm[1]`` are replaced where ``frame[0]`` is 0.  Signals without
        ``frame[0]`` (a continuous camera's) are left as they are.

    Examples
    --------
    >>> s = {"frame[0]": np.array([0.0, 1.0]), "xm[0]": np.zeros(2), "xm[1]": np.ones(2)}
    >>> show_lost_frames(s)
    >>> s["xm[0]"], s["xm[1]"]
    (array([nan,  0.]), array([nan,  1.]))
    """
    if "frame[0]" in signals:
        lost = signals["frame[0]"] < 0.5
        for key in ("xm[0]", "xm[1]"):
            signals[key] = np.where(lost, np.nan, signals[key])


def _camera_params(spec: CameraSpec) -> tuple[list[str], list[float]]:
    # The continuous camera's, and whether to round to whole pixels.
    names = [*camera_parameter_names(spec), "quantize"]
    return names, [*camera_parameters(spec), float(spec.quantize)]


def sampled_camera_values(spec: CameraSpec) -> tuple[np.ndarray, np.ndarray]:
    """Runtime parameters and initial state of :func:`sampled_camera` (no frame delivered yet).

    Parameters
    ----------
    spec : CameraSpec
        A sampled camera (``frame_rate`` given).

    Returns
    -------
    p : numpy.ndarray
        The camera's parameters: ``xi`` (real and imaginary parts, px/m),
        ``beta`` (px), each jump's time (s) and values, then ``quantize``
        (1.0 to round to whole pixels, else 0.0).
    x0 : numpy.ndarray
        Zeros: three states (a frame's two coordinates and whether it
        arrived) for each of the ``latency_frames`` frames in transit.
    """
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
    :func:`~visctrl.simulate`.

    Parameters
    ----------
    spec : CameraSpec
        A sampled camera (``frame_rate`` given).
    arm : ArmSpec, optional
        The arm whose end point is imaged (default: the paper's).
    name : str, default 'camera'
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

    Parameters
    ----------
    spec : CameraSpec
        The camera: its ``noise_px`` (px, standard deviation per axis),
        ``drop_rate`` (probability a frame is lost) and ``seed``.
    frames : int
        Frames to draw (samples of the run).

    Returns
    -------
    numpy.ndarray
        Shape ``(3, frames)``.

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
