"""The scenario's loop on a MuJoCo arm, each frame rendered and its marker found.

:func:`run_mujoco` closes the loop of a sampled scenario through the
per-frame objects of :mod:`visctrl.realtime`: at each frame MuJoCo's state is
forwarded, the camera's image rendered and the marker found in it
(:func:`~visctrl.mujoco.find_marker`); the estimator takes the point with the
end point's position from the joint angles read with it (its exact mean
velocity), the law the point with the screen reference, and the command is
held over the frame while MuJoCo steps the arm: a velocity servo
``dq = J(q)^-1 u`` on the kinematic arm, the joint PD's torques
(:class:`visctrl.JointPD`) on the dynamic one, both at the physics step.
``visctrl.simulate(..., backend="mujoco")`` makes its :class:`MujocoResult`.
"""

from __future__ import annotations

import dataclasses
import io
import math
import time as _time
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import SimulationError, user_stacklevel
from ..errors import brief as _brief
from ..model.kinematics import SINGULARITY_TOL, kinematics_functions
from ..realtime.joint import JointPD
from ..realtime.objects import for_estimator, for_law
from ..realtime.reference import ScreenReference
from ..result import Result
from ..sampled.camera import camera_inputs
from ..scenario.sections import IdentifierSpec
from ..scenario.spec import Scenario
from ..signals import labels
from .gl import gl_backend
from .scene import ArmScene, MujocoSpec, check_camera, check_view, find_marker

__all__ = ["BACKEND", "MujocoRun", "MujocoResult", "run_mujoco", "save_gif"]

#: The name of the back end (``visctrl simulate --backend mujoco``).
BACKEND = "mujoco"

#: The parts of a frame whose time is measured, as the metrics name them.
PARTS = ("render", "detect", "visctrl", "physics")

# The estimator takes every identifier setting but these (the prior is given whole).
# ``velocity`` is the loop's to honour: it gives the object the command or the position.
_NOT_KEYS = ("form", "prior_alpha", "prior_theta_deg", "velocity")
_ID_KEYS = tuple(f.name for f in dataclasses.fields(IdentifierSpec) if f.name not in _NOT_KEYS)


@dataclass
class MujocoRun:
    """What :func:`~visctrl.mujoco.run_mujoco` measured: the signals, the images, the timings.

    Attributes
    ----------
    time : numpy.ndarray
        The frames' times (s).
    signals, states : dict of str to numpy.ndarray
        The sampled loop's signals by name (``xm`` 0 where no frame arrived,
        ``frame[0]`` 0 there), and the per-frame objects' states.
    inputs : numpy.ndarray
        The camera inputs of the frames (``visctrl.sampled.camera_inputs``:
        the lost frames; the noise rows are not added to the rendered camera's).
    images : list of numpy.ndarray
        The frames kept for the video.
    image_times : list of float
        Their times (s).
    cameras : list of (float, CameraMap)
        MuJoCo's camera map from each time on (one per camera jump).
    detection : numpy.ndarray
        The detected point less the marker's exact image at each frame (px),
        NaN where it was not found.
    timing : dict of str to float
        Seconds spent rendering, detecting, in visctrl's objects and in
        MuJoCo's physics, and in all (``total``).
    setup_s : float
        Building the model, the renderer and the objects (s).
    gl : str
        The OpenGL back end (:func:`~visctrl.mujoco.gl_backend`).
    spec : MujocoSpec
        The settings it ran with (``video_fps`` the rate the video plays at:
        the frame rate over a whole number of frames).
    """

    time: np.ndarray
    signals: dict
    states: dict
    inputs: np.ndarray
    images: list = field(default_factory=list)
    image_times: list = field(default_factory=list)
    cameras: list = field(default_factory=list)
    detection: np.ndarray | None = None
    timing: dict = field(default_factory=dict)
    setup_s: float = 0.0
    gl: str = ""
    spec: MujocoSpec = field(default_factory=MujocoSpec)

    def truncated(self, frames: int) -> MujocoRun:
        """The run's first ``frames`` frames (a run stopped early).

        Parameters
        ----------
        frames : int
            How many to keep.
        """
        cut = {k: v[:frames] for k, v in self.signals.items()}
        states = {k: v[:frames] for k, v in self.states.items()}
        end = self.time[frames - 1] if frames else -math.inf
        keep = [i for i, t in enumerate(self.image_times) if t <= end]
        return dataclasses.replace(
            self,
            time=self.time[:frames],
            signals=cut,
            states=states,
            inputs=self.inputs[:, :frames],
            detection=None if self.detection is None else self.detection[:frames],
            images=[self.images[i] for i in keep],
            image_times=[self.image_times[i] for i in keep],
        )

    def metrics(self) -> dict:
        """The figures this back end adds to ``metrics.json``."""
        frames = max(self.time.size, 1)
        found = self.detection[np.isfinite(self.detection)] if self.detection is not None else []
        t0, cam = self.cameras[0] if self.cameras else (0.0, None)
        out = {
            "gl": self.gl,
            "measure": self.spec.measure,
            "image": [self.spec.width, self.spec.height],
            "physics_step": self.timing.get("physics_step"),
            "integrator": self.spec.integrator,
            "frames_found": int(len(found)),
            "detection_rms_px": float(np.sqrt(np.mean(np.abs(found) ** 2) / 2))
            if len(found)
            else None,
            "detection_max_px": float(np.abs(found).max()) if len(found) else None,
            "fps": frames / self.timing["total"] if self.timing.get("total") else None,
            "fps_parts": {
                p: (frames / self.timing[p] if self.timing.get(p) else None) for p in PARTS
            },
        }
        if cam is not None:
            out["camera_xi"] = [cam.xi.real, cam.xi.imag]
            out["camera_beta"] = [cam.beta.real, cam.beta.imag]
            out["camera_mirror"] = abs(cam.mirror)
        return {"mujoco": out}


class MujocoResult(Result):
    """A :class:`visctrl.Result` of the MuJoCo back end, with the camera's view.

    Parameters
    ----------
    *args, **kwargs
        As for :class:`visctrl.Result`.
    run : MujocoRun
        What the back end measured: its images (``images``, at
        ``image_times``), MuJoCo's camera map (``camera``), timings.

    Attributes
    ----------
    images : list of numpy.ndarray
        Frames of the camera's view, ``(height, width, 3)`` ``uint8``.
    image_times : list of float
        Their times (s).
    camera : CameraMap
        MuJoCo's camera map at the start (its true ``xi`` and ``beta``).
    """

    def __init__(self, *args, run: MujocoRun, **kwargs):
        super().__init__(*args, **kwargs)
        self.run = run
        self.images = run.images
        self.image_times = run.image_times
        self.camera = run.cameras[0][1] if run.cameras else None

    def save_gif(self, target) -> None:
        """Write the camera's view as an animated GIF (:func:`save_gif`).

        Parameters
        ----------
        target : str, path-like or binary file
            Where to write.
        """
        save_gif(self.images, target, self.run.spec.video_fps)


def save_gif(images, target, fps: float) -> None:
    """Write ``images`` as an animated GIF playing at ``fps`` frames a second.

    Parameters
    ----------
    images : sequence of numpy.ndarray
        RGB frames, ``(height, width, 3)`` ``uint8``.
    target : str, path-like or binary file
        Where to write.
    fps : float
        Frames a second.

    Raises
    ------
    ValueError
        If there is no image.

    Examples
    --------
    >>> import io
    >>> buf = io.BytesIO()
    >>> save_gif([np.zeros((8, 8, 3), np.uint8)] * 2, buf, 10.0)
    >>> buf.getvalue()[:6]
    b'GIF89a'
    """
    from PIL import Image

    if not len(images):
        raise ValueError("images: no frame to write")
    frames = [Image.fromarray(np.asarray(a, dtype=np.uint8)) for a in images]
    # Pillow writes a file object's data through its file descriptor, past
    # the object's own write (a results folder counts what it is given).
    out = io.BytesIO() if hasattr(target, "write") else target
    frames[0].save(
        out,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=_gif_frame_ms(fps),
        loop=0,
    )
    if out is not target:
        target.write(out.getvalue())


def _gif_frame_ms(fps: float) -> int:
    # GIF keeps a frame's duration in hundredths of a second; viewers slow
    # anything under two down.
    return 10 * max(2, round(100.0 / fps))


def _signal_names(n: int, dynamic: bool) -> list[str]:
    # The sampled loop's signals, in its order (visctrl.simulate of the scenario).
    names = labels("xs", 2) + labels("xm", 2) + ["frame[0]"]
    names += labels("xsd", 2) + labels("dxsd", 2) + labels("xi", 2) + labels("u", 2)
    names += labels("vel", 2) + labels("q", n)
    if dynamic:
        names += labels("dq", n) + labels("tau", n) + labels("dqd", n)
    return names


def _estimator(sc: Scenario, dt: float):
    idn = sc.identifier
    keys = {k: getattr(idn, k) for k in _ID_KEYS}
    return for_estimator(idn.form, dt, prior=idn.prior, noise_px=sc.camera.noise_level, **keys)


def _law(sc: Scenario, dt: float):
    law = for_law(sc.controller.law, dt, scenario=sc)
    known = {"xsd", "dxsd", "xi", "jac", "vel", "q", "dq"}
    unknown = [k for k in law.inputs if k not in known]
    if unknown:
        raise ValueError(
            f"controller.law: {sc.controller.law!r} reads {unknown[0]!r}, which the mujoco back "
            f"end does not give it ({', '.join(sorted(known))})"
        )
    if not isinstance(law.command, complex):  # a joint command (dqd, tau) is an array
        raise ValueError(
            f"controller.law: {sc.controller.law!r} commands the joints; the mujoco "
            f"back end runs laws that command the end point's velocity u"
        )
    return law


class _Clock:
    """Seconds spent in each part of a frame."""

    def __init__(self):
        self.spent = dict.fromkeys(PARTS, 0.0)
        self._t = _time.perf_counter()

    def lap(self, part: str) -> None:
        now = _time.perf_counter()
        self.spent[part] += now - self._t
        self._t = now


def run_mujoco(
    scenario: Scenario, spec: MujocoSpec | None = None, *, progress: bool = False
) -> MujocoRun:
    """Run a sampled scenario on a MuJoCo arm through a rendered camera.

    Each frame (``camera.frame_rate``): MuJoCo's state forwarded, the image
    rendered, the marker found (or, with ``spec.measure = "truth"``, its
    exact image), the frame lost where ``camera.drop_rate`` draws it so (the
    sampled loop's draws, from ``camera.seed``), rounded with
    ``camera.quantize`` and delivered ``camera.latency_frames`` late; the
    estimator of ``[identifier]`` takes it with the end point's position
    (its exact mean velocity; the held command with ``velocity =
    "command"``), the law of ``[controller]`` with the screen reference;
    then MuJoCo steps the arm over the frame under the held command.  The
    camera's own noise is the detection's: ``camera.noise_px`` is not added,
    and is what the estimator is told of it.

    Parameters
    ----------
    scenario : Scenario
        A sampled scenario (``camera.frame_rate``).
    spec : MujocoSpec, optional
        Image, physics step, marker, what is measured.
    progress : bool
        Show a progress bar.

    Returns
    -------
    MujocoRun

    Raises
    ------
    ScenarioError
        For a camera without a frame rate, or a task out of the image
        (:func:`~visctrl.mujoco.check_view`).
    SimulationError
        If the arm reaches a singular configuration; its ``partial`` is the
        :class:`MujocoRun` up to there.
    """
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a visctrl.Scenario, got {_brief(scenario)}")
    spec = MujocoSpec() if spec is None else spec
    if not isinstance(spec, MujocoSpec):
        raise TypeError(f"spec: expected a MujocoSpec, got {_brief(spec)}")
    sc, cam = scenario, scenario.camera
    check_camera(cam)
    if spec.measure == "detection":  # the truth is fed wherever the marker is
        check_view(sc, spec)
    setup = _time.perf_counter()
    T = cam.frame_period
    time = sc.simulation.time
    frames = time.size
    dynamic = sc.robot.model == "dynamic"
    n = sc.arm.n
    steps = max(1, math.ceil(T / spec.physics_step - 1e-9))
    h = T / steps
    scene = ArmScene(sc, spec)
    model, data, mj = scene.model, scene.data, scene._mj
    model.opt.timestep = h
    kin = kinematics_functions(sc.arm)
    est, law, ref = _estimator(sc, T), _law(sc, T), ScreenReference(sc, T)
    pd = JointPD(h, sc.robot.kp, sc.robot.kv, sc.arm) if dynamic else None
    W = camera_inputs(cam, frames)
    names = _signal_names(n, dynamic)
    sig = {k: np.zeros(frames) for k in names}
    states: dict[str, np.ndarray] = {}
    detection = np.full(frames, np.nan + 0j)
    segments = cam.segments()
    run = MujocoRun(time, sig, states, W, spec=spec, gl=gl_backend(), detection=detection)
    # One frame in `stride`, played at the rate one in `every` would be: the
    # run's own pace, or faster where the whole run would not fit in
    # video_frames otherwise.
    every = max(1, round(cam.frame_rate / spec.video_fps))
    stride = max(every, math.ceil(frames / spec.video_frames)) if spec.video_frames else every
    run.spec = dataclasses.replace(spec, video_fps=cam.frame_rate / every)
    scene.render()  # the renderer's context is made here, not in the first frame
    run.setup_s = _time.perf_counter() - setup
    L = cam.latency_frames
    fifo: list = []  # frames in transit: (t, point or None, position, velocity)
    held = 0j  # the command held over the last frame
    w_prev = kin.point(sc.arm.q0)
    missed = []
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=frames, desc="mujoco", unit="frame", leave=False)
    clock = _Clock()
    start = clock._t
    k = 0
    last_sign = 0.0
    try:
        for k in range(frames):
            t = float(time[k])
            while len(segments) > 1 and t >= segments[1][0] - 1e-12:
                segments.pop(0)
                scene.set_camera(segments[0][1])
                run.cameras.append((segments[0][0], scene.camera_map()))
            scene.forward()
            if k == 0:
                run.cameras.append((0.0, scene.camera_map()))
            truth = scene.marker()
            q = data.qpos[:n].copy()
            clock.lap("physics")
            image = scene.render()
            clock.lap("render")
            found = find_marker(image)
            clock.lap("detect")
            if found is not None:
                detection[k] = found - truth
            elif W[2, k] < 0.5 and spec.measure == "detection":  # fed the truth, none is missed
                missed.append(t)
            point = truth if spec.measure == "truth" else found
            if point is not None and cam.quantize:
                point = complex(math.floor(point.real + 0.5), math.floor(point.imag + 0.5))
            if W[2, k] > 0.5:
                point = None  # the camera lost this frame
            w = kin.point(q)
            if kin.manipulability(q) < SINGULARITY_TOL:
                raise SimulationError(
                    f"arm: reached a singular configuration at t = {t:.4f} s (manipulability "
                    f"{kin.manipulability(q):.2e} < {SINGULARITY_TOL:g})"
                )
            if n == 2:  # det J's sign from frame to frame, as the sampled arm's check has it
                sign = math.copysign(1.0, math.sin(q[1]))
                if k and sign != last_sign:
                    raise SimulationError(
                        f"arm: crossed a singular configuration between t = {time[k - 1]:.4f} "
                        f"and {t:.4f} s (the sign of det J changed within one frame)"
                    )
                last_sign = sign
            fifo.append((t, point, w, held))
            xi_hat = est.estimate
            delivered = None
            if len(fifo) > L:
                t_cap, delivered, w_cap, held_cap = fifo.pop(0)
                if sc.identifier.velocity == "command":
                    xi_hat = est.update(t_cap, delivered, held_cap)
                else:
                    xi_hat = est.update(t_cap, delivered, position=w_cap)
            xsd, dxsd = ref.at(t)
            vel = (w - w_prev) / T if k else 0j  # the mean velocity over the last frame, now
            given = {"xsd": xsd, "dxsd": dxsd, "xi": xi_hat, "vel": vel, "q": q}
            given["dq"] = data.qvel[:n]
            if "jac" in law.inputs:
                given["jac"] = est.jacobian
            u = law.update(t, delivered, **{name: given[name] for name in law.inputs})
            clock.lap("visctrl")
            w_prev = w
            row = {
                "xs": truth,
                "xm": delivered if delivered is not None else 0j,
                "xsd": xsd,
                "dxsd": dxsd,
                "xi": xi_hat,
                "u": u,
                "vel": vel,
            }
            for key, z in row.items():
                sig[f"{key}[0]"][k] = z.real
                sig[f"{key}[1]"][k] = z.imag
            sig["frame[0]"][k] = float(delivered is not None)
            for i in range(n):
                sig[f"q[{i}]"][k] = q[i]
            _record(states, "identifier_", est.state, k, frames)
            _record(states, "controller_", law.state, k, frames)
            if len(run.images) < spec.video_frames and k % stride == 0:
                run.images.append(np.array(image))
                run.image_times.append(t)
            if dynamic:
                for i in range(n):
                    sig[f"dq[{i}]"][k] = data.qvel[i]
            if bar is not None:
                bar.update(1)
            if k == frames - 1:
                break
            # The frame's physics under the held command.
            if dynamic:
                for j in range(steps):
                    tau = pd.update(data.qpos[:n], data.qvel[:n], u)
                    if j == 0:
                        for i in range(n):
                            sig[f"tau[{i}]"][k] = tau[i]
                            sig[f"dqd[{i}]"][k] = pd.dqd[i]
                    data.ctrl[:n] = tau
                    mj.mj_step(model, data)
            else:
                for _ in range(steps):
                    mj.mj_kinematics(model, data)
                    mj.mj_comPos(model, data)
                    data.qvel[:n] = _joint_velocity(scene.site_jacobian(), u)
                    mj.mj_integratePos(model, data.qpos, data.qvel, h)
                    data.time += h
            held = u
            clock.lap("physics")
        if dynamic:
            # The last frame's torque is the one its command would start.
            tau = pd.update(data.qpos[:n], data.qvel[:n], u)
            for i in range(n):
                sig[f"tau[{i}]"][k] = tau[i]
                sig[f"dqd[{i}]"][k] = pd.dqd[i]
    except (SimulationError, KeyboardInterrupt) as err:
        run.timing = {**clock.spent, "total": _time.perf_counter() - start, "physics_step": h}
        err.partial = run.truncated(k)
        raise
    finally:
        if bar is not None:
            bar.close()
        scene.close()
    run.timing = {**clock.spent, "total": _time.perf_counter() - start, "physics_step": h}
    if missed:
        warnings.warn(
            f"the marker was not found in {len(missed)} of {frames} frames (first at "
            f"t = {missed[0]:.3f} s): out of the camera's view or at its border; see "
            f"camera.optical_axis and camera.image_center (docs/mujoco.md)",
            RuntimeWarning,
            stacklevel=user_stacklevel(),
        )
    return run


def _joint_velocity(J: np.ndarray, u: complex) -> np.ndarray:
    """``J^-1 u`` (least norm for more joints than two), as the kinematic arm's."""
    v = np.array([u.real, u.imag])
    if J.shape[1] == 2:
        return np.linalg.solve(J, v)
    return J.T @ np.linalg.solve(J @ J.T, v)


def _record(states: dict, prefix: str, values: dict, k: int, frames: int) -> None:
    for label, value in values.items():
        key = prefix + label
        row = states.get(key)
        if row is None:
            row = states[key] = np.zeros(frames)
        row[k] = value
