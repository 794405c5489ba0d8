"""The scenario's arm and camera as a MuJoCo model, its camera map read back, the marker found.

:func:`arm_mjcf` writes the MJCF of a scenario's planar arm (the links'
lengths, masses and inertias, hinges about ``z`` in a horizontal plane) with a
flat red marker at the end point and a fixed camera looking straight down on
it.  The camera reproduces the scenario's camera map ``xs = xi w + beta``
(``docs/mujoco.md``, "The camera"): its height above the marker is
``camera.depth``, its focal length in pixels ``|xi| depth`` (its ``fovy`` at the
image's height), its turn about the optical axis ``-arg(xi)`` and its place
over the plane what puts ``beta`` at the image's centre.  :class:`ArmScene`
holds the model, renders it and reads the map back from MuJoCo's own camera
(:meth:`ArmScene.camera_map`); :func:`find_marker` finds the marker in an image.

Image points are visctrl's, ``xs = u - j v`` for pixel column ``u`` and row
``v`` (:func:`visctrl.image_point`).
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..errors import ScenarioError
from ..errors import brief as _brief
from ..model.kinematics import kinematics_functions
from ..realtime.image import image_point
from ..realtime.reference import ScreenReference
from ..scenario.camera import CameraSpec
from ..scenario.spec import Scenario
from .gl import gl_backend, load_mujoco

__all__ = [
    "MujocoSpec",
    "CameraMap",
    "ArmScene",
    "arm_mjcf",
    "camera_pose",
    "find_marker",
    "check_view",
    "MEASURES",
    "INTEGRATORS",
]

#: What the loop is fed as the image point: the marker found in the rendered
#: image, or the marker's exact projection by MuJoCo's camera.
MEASURES = ("detection", "truth")
#: MuJoCo's integrators a dynamic arm may be stepped with.
INTEGRATORS = ("RK4", "Euler", "implicit", "implicitfast")

# The scene is grey (equal red, green and blue) but for the marker, which is
# pure red and unlit: red minus the larger of green and blue is then the
# marker's coverage of each pixel, and zero elsewhere.
_FLOOR_RGBA = "0.32 0.32 0.32 1"
_LINK_RGBA = ("0.78 0.78 0.78 1", "0.62 0.62 0.62 1")
_JOINT_RGBA = "0.18 0.18 0.18 1"
_MARKER_HALF_THICKNESS = 1e-4  # m: a disc seen face on, its rim out of sight


@dataclass(frozen=True)
class MujocoSpec:
    """How the MuJoCo back end renders and steps the scenario (``docs/mujoco.md``).

    Parameters
    ----------
    width, height : int
        The camera's image (px).
    physics_step : float
        The longest physics step (s): a frame is split into the fewest equal
        steps no longer than this; the joint servo (velocity or PD) runs at it.
    integrator : {'RK4', 'Euler', 'implicit', 'implicitfast'}
        MuJoCo's integrator for the dynamic arm.
    samples : int
        Multisampling of the offscreen image (MuJoCo's ``offsamples``): the
        marker's edge pixels are then shaded by coverage, which the centroid
        weighs (0: hard edges).
    marker_radius : float
        Radius of the marker disc (m).
    marker_height : float
        Height of the marker's plane above the joints' plane (m), clear of the
        links; the camera's depth is measured from it.
    measure : {'detection', 'truth'}
        Feed the loop the marker found in the image, or its exact projection.
    video_fps : float
        Frame rate of the camera's video kept with the run (its frames one in
        ``round(frame_rate / video_fps)``), the GIF's to hundredths of a
        second.
    video_frames : int
        The most frames kept for the video (0: none): a run of more frames
        than that at ``video_fps`` keeps fewer of them, over the whole run,
        and its video plays faster than the run.

    Examples
    --------
    >>> MujocoSpec(width=640, height=480).physics_step
    0.001
    """

    width: int = 320
    height: int = 240
    physics_step: float = 1e-3
    integrator: str = "RK4"
    samples: int = 4
    marker_radius: float = 0.01
    marker_height: float = 0.02
    measure: str = "detection"
    video_fps: float = 15.0
    video_frames: int = 200

    def __post_init__(self):
        for key, low in (("width", 16), ("height", 16), ("samples", 0), ("video_frames", 0)):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise TypeError(f"{key}: expected a whole number, got {_brief(value)}")
            if not low <= value <= 8192:
                raise ValueError(f"{key}: must be from {low} to 8192, got {value}")
            object.__setattr__(self, key, int(value))
        for key in ("physics_step", "marker_radius", "marker_height", "video_fps"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"{key}: expected a number, got {_brief(value)}")
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{key}: must be a finite number > 0, got {value!r}")
            object.__setattr__(self, key, float(value))
        for key, choices in (("integrator", INTEGRATORS), ("measure", MEASURES)):
            if getattr(self, key) not in choices:
                raise ValueError(
                    f"{key}: expected one of {', '.join(choices)}, got {_brief(getattr(self, key))}"
                )

    def replace(self, **changes) -> MujocoSpec:
        """A copy with ``changes`` (checked as on construction).

        Parameters
        ----------
        **changes
            Fields and their new values.
        """
        return dataclasses.replace(self, **changes)

    @property
    def center(self) -> complex:
        """The image's centre, where the optical axis meets it, as visctrl's point (px)."""
        return image_point((self.width - 1) / 2, (self.height - 1) / 2)


@dataclass(frozen=True)
class CameraMap:
    """A camera's map of the marker's plane, ``xs = xi w + mirror conj(w) + beta``.

    Read from MuJoCo's camera by :meth:`ArmScene.camera_map`; a camera whose
    optical axis is perpendicular to the plane and whose image is not flipped
    has ``mirror = 0`` (to rounding), and ``xi``, ``beta`` are then the true
    values of visctrl's model.

    Attributes
    ----------
    xi : complex
        px/m.
    beta : complex
        The image of the robot's origin (px).
    mirror : complex
        The map's mirror part (px/m), zero for a camera visctrl's model represents.
    depth : float
        The camera's distance from the marker's plane (m).
    focal_px : float
        Its focal length in pixels.
    """

    xi: complex
    beta: complex
    mirror: complex
    depth: float
    focal_px: float

    def point(self, w: complex) -> complex:
        """The image of the point ``w`` of the marker's plane (px).

        Parameters
        ----------
        w : complex
            The point (m, robot frame), ``x + j y``.
        """
        return self.xi * w + self.mirror * w.conjugate() + self.beta


def camera_pose(camera: CameraSpec, spec: MujocoSpec, plane: float = 0.0) -> dict:
    """Where a MuJoCo camera must be to map the plane at height ``plane`` as ``camera`` does.

    A camera looking straight down from ``camera.depth`` above the plane, its
    image upright (not flipped), maps a point ``w`` of the plane to
    ``xs = (f / depth) exp(-j phi) (w - c) + centre`` (``f`` its focal length in
    pixels, ``phi`` its turn about the optical axis, ``c`` where the axis meets
    the plane, ``centre`` the image's centre).  That is the scenario's
    ``xi w + beta`` for ``f = |xi| depth``, ``phi = -arg(xi)`` and
    ``c = (centre - beta) / xi``.  The paper's inverted pinhole (``alpha < 0``)
    is such a camera turned half a turn further.

    Parameters
    ----------
    camera : CameraSpec
        The camera (before any jump).
    spec : MujocoSpec
        The image size.
    plane : float
        Height of the marker's plane (m).

    Returns
    -------
    dict
        ``pos`` (3 floats, m), ``quat`` (4 floats, MuJoCo's w, x, y, z) and
        ``fovy`` (degrees).

    Examples
    --------
    >>> pose = camera_pose(CameraSpec(), MujocoSpec())
    >>> round(pose["pos"][2], 6), round(pose["fovy"], 3)
    (1.5, 22.502)
    """
    xi, beta = camera.xi, camera.beta_value
    depth = float(camera.depth)
    focal = abs(xi) * depth
    phi = -math.atan2(xi.imag, xi.real)
    c = (spec.center - beta) / xi
    fovy = math.degrees(2.0 * math.atan(spec.height / (2.0 * focal)))
    return {
        "pos": (c.real, c.imag, plane + depth),
        "quat": (math.cos(phi / 2), 0.0, 0.0, math.sin(phi / 2)),
        "fovy": fovy,
    }


def _numbers(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def arm_mjcf(scenario: Scenario | None = None, spec: MujocoSpec | None = None) -> str:
    """The MJCF of a scenario's planar arm, its end-point marker and its camera.

    Each link is a body with a hinge about ``z`` at its joint, its mass at
    ``com_lengths`` along it, its inertia about the centre of mass about ``z``
    (the plane is horizontal: gravity acts along the hinges and does no work,
    ``G = 0``); a motor per joint takes the torque (clamped at ``tau_max``
    where the scenario has it).  The marker is a thin red disc at the end
    point, ``marker_height`` above the joints' plane; the camera is
    :func:`camera_pose`'s for the scenario's camera.

    Parameters
    ----------
    scenario : Scenario, optional
        Its ``arm``, ``camera`` and ``robot`` (default: the paper's).
    spec : MujocoSpec, optional
        Image size and marker (default :class:`MujocoSpec`).

    Returns
    -------
    str
        The model, for ``mujoco.MjModel.from_xml_string``.

    Examples
    --------
    >>> xml = arm_mjcf()
    >>> xml.count("<joint "), 'name="camera"' in xml
    (2, True)
    """
    sc = Scenario.paper() if scenario is None else scenario
    spec = MujocoSpec() if spec is None else spec
    if not isinstance(sc, Scenario):
        raise TypeError(f"scenario: expected a visctrl.Scenario, got {_brief(sc)}")
    if not isinstance(spec, MujocoSpec):
        raise TypeError(f"spec: expected a MujocoSpec, got {_brief(spec)}")
    arm, robot = sc.arm, sc.robot
    lengths = arm.link_lengths
    radius = min(0.015, 0.08 * min(lengths))
    z = spec.marker_height
    if spec.marker_height <= radius:
        raise ValueError(
            f"marker_height: must clear the links ({radius:g} m thick), got {spec.marker_height:g}"
        )
    pose = camera_pose(sc.camera, spec, z)
    reach = sum(lengths)
    bodies, close = [], []
    for i, (length, com, mass, inertia) in enumerate(
        zip(lengths, arm.com_lengths, arm.masses, arm.inertias, strict=True)
    ):
        at = "0 0 0" if i == 0 else f"{lengths[i - 1]!r} 0 0"
        # The planar inertia is izz; the others keep the principal moments valid.
        bodies.append(
            f'<body name="link{i}" pos="{at}">'
            f'<joint name="q{i}" type="hinge" axis="0 0 1"/>'
            f'<inertial pos="{com!r} 0 0" mass="{mass!r}" '
            f'diaginertia="{_numbers((inertia,) * 3)}"/>'
            f'<geom type="capsule" fromto="0 0 0 {length!r} 0 0" size="{radius!r}" '
            f'rgba="{_LINK_RGBA[i % 2]}"/>'
            f'<geom type="cylinder" size="{1.5 * radius!r} {1.1 * radius!r}" '
            f'rgba="{_JOINT_RGBA}"/>'
        )
        close.append("</body>")
    last = lengths[-1]
    bodies.append(
        f'<site name="marker" pos="{last!r} 0 {z!r}" size="0.001" group="5"/>'
        f'<geom name="marker" type="cylinder" pos="{last!r} 0 {z!r}" '
        f'size="{spec.marker_radius!r} {_MARKER_HALF_THICKNESS!r}" material="marker"/>'
    )
    motors = []
    for i in range(arm.n):
        limit = ""
        if robot.tau_max is not None:
            limit = f' forcelimited="true" forcerange="{-robot.tau_max[i]!r} {robot.tau_max[i]!r}"'
        motors.append(f'<motor name="tau{i}" joint="q{i}" gear="1"{limit}/>')
    floor = 4 * max(reach, abs(complex(*pose["pos"][:2])))
    return f"""<mujoco model="visctrl_arm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{spec.physics_step!r}" integrator="{spec.integrator}" gravity="0 0 -9.81"/>
  <default><geom contype="0" conaffinity="0"/></default>
  <visual>
    <global offwidth="{spec.width}" offheight="{spec.height}"/>
    <quality offsamples="{spec.samples}" shadowsize="0"/>
  </visual>
  <asset>
    <material name="marker" rgba="1 0 0 1" emission="1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <light directional="true" pos="0 0 3" dir="0 0 -1" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 {-3 * radius!r}" size="{floor!r} {floor!r} 0.1"
          rgba="{_FLOOR_RGBA}"/>
    <geom name="base" type="cylinder" size="{2.5 * radius!r} {radius!r}" pos="0 0 {-radius!r}"
          rgba="{_JOINT_RGBA}"/>
    {"".join(bodies)}{"".join(close)}
    <camera name="camera" mode="fixed" pos="{_numbers(pose["pos"])}"
            quat="{_numbers(pose["quat"])}" fovy="{pose["fovy"]!r}"/>
  </worldbody>
  <actuator>{"".join(motors)}</actuator>
</mujoco>
"""


def find_marker(image: np.ndarray, threshold: float = 0.5) -> complex | None:
    """The centroid of the red marker in an RGB image, as visctrl's image point (px).

    Each pixel weighs its red less the larger of its green and blue (the
    marker's coverage of the pixel in a grey scene); the marker is the pixels
    above ``threshold`` of full red, and its centroid is weighed over them and
    a margin of two pixels, which holds its anti-aliased edge.

    Parameters
    ----------
    image : numpy.ndarray
        ``(rows, columns, 3)`` RGB, ``uint8``, row 0 at the top (as
        :meth:`ArmScene.render` gives it).
    threshold : float
        Part of full red (0 to 1) a marker pixel exceeds.

    Returns
    -------
    complex or None
        ``column - 1j * row`` of the centroid (:func:`visctrl.image_point`);
        ``None`` where no pixel is red enough or the marker touches the
        image's border (cut off, its centroid would be biased).

    Examples
    --------
    >>> img = np.zeros((40, 60, 3), np.uint8)
    >>> img[10:13, 20:24, 0] = 255  # rows 10..12, columns 20..23
    >>> find_marker(img)
    (21.5-11j)
    """
    a = np.asarray(image)
    if a.ndim != 3 or a.shape[2] < 3 or a.dtype != np.uint8:
        raise ValueError(f"image: expected an RGB uint8 array (rows, columns, 3), got {a.shape}")
    if not 0 < threshold < 1:
        raise ValueError(f"threshold: must be between 0 and 1, got {threshold!r}")
    rgb = a[..., :3].astype(np.int16)
    w = rgb[..., 0] - np.maximum(rgb[..., 1], rgb[..., 2])
    rows, cols = np.nonzero(w > threshold * 255)
    if rows.size == 0:
        return None
    r0, r1, c0, c1 = rows.min() - 2, rows.max() + 3, cols.min() - 2, cols.max() + 3
    if r0 < 0 or c0 < 0 or r1 > w.shape[0] or c1 > w.shape[1]:
        return None
    win = np.clip(w[r0:r1, c0:c1], 0, None).astype(float)
    total = win.sum()
    row = win.sum(axis=1) @ np.arange(r0, r1) / total
    col = win.sum(axis=0) @ np.arange(c0, c1) / total
    return image_point(col, row)


class ArmScene:
    """A scenario's arm in MuJoCo: its model and data, the camera's image and its map.

    Parameters
    ----------
    scenario : Scenario, optional
        The arm, camera and robot (default: the paper's); the arm starts at
        its ``q0``, ``dq0``.
    spec : MujocoSpec, optional
        Image size, marker, physics step.

    Attributes
    ----------
    model, data : mujoco.MjModel, mujoco.MjData
        MuJoCo's.
    spec : MujocoSpec
    n : int
        Joints.

    Examples
    --------
    >>> scene = ArmScene()
    >>> cmap = scene.camera_map()
    >>> xi = Scenario.paper().camera.xi
    >>> bool(abs(cmap.xi - xi) < 1e-12 * abs(xi)), bool(abs(cmap.mirror) < 1e-9)
    (True, True)
    """

    def __init__(self, scenario: Scenario | None = None, spec: MujocoSpec | None = None):
        self.scenario = Scenario.paper() if scenario is None else scenario
        self.spec = MujocoSpec() if spec is None else spec
        xml = arm_mjcf(self.scenario, self.spec)
        mj = load_mujoco()
        self._mj = mj
        self.model = mj.MjModel.from_xml_string(xml)
        self.data = mj.MjData(self.model)
        self.n = self.scenario.arm.n
        self._camera = mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_CAMERA, "camera")
        self._site = mj.mj_name2id(self.model, mj.mjtObj.mjOBJ_SITE, "marker")
        self._renderer = None
        self.set_state(self.scenario.arm.q0, self.scenario.arm.dq0)

    def set_state(self, q, dq=None) -> None:
        """Put the arm at ``q`` moving at ``dq``, and forward it (:meth:`forward`).

        Parameters
        ----------
        q : sequence of float
            Joint angles (rad).
        dq : sequence of float, optional
            Joint velocities (rad/s); zero by default.
        """
        self.data.qpos[: self.n] = np.asarray(q, dtype=float)
        self.data.qvel[: self.n] = 0.0 if dq is None else np.asarray(dq, dtype=float)
        self.forward()

    def forward(self) -> None:
        """``mj_forward``: positions, the camera and the rest from the state, before an image."""
        self._mj.mj_forward(self.model, self.data)

    def set_camera(self, camera: CameraSpec) -> None:
        """Move MuJoCo's camera to map the marker's plane as ``camera`` does (a camera jump).

        Parameters
        ----------
        camera : CameraSpec
            The camera to reproduce (:func:`camera_pose`).
        """
        pose = camera_pose(camera, self.spec, self.spec.marker_height)
        i = self._camera
        self.model.cam_pos[i] = pose["pos"]
        self.model.cam_quat[i] = pose["quat"]
        self.model.cam_fovy[i] = pose["fovy"]
        self.forward()

    def camera_map(self) -> CameraMap:
        """The map of the marker's plane read from MuJoCo's camera: its pose, ``fovy``, image.

        From the camera's position and axes (``cam_xpos``, ``cam_xmat``, after
        :meth:`forward`), its vertical field of view and the image's size:
        nothing from the scenario.

        Raises
        ------
        ValueError
            If the camera's optical axis is not perpendicular to the plane
            (the map is then no affine one).
        """
        i, d = self._camera, self.data
        axes = d.cam_xmat[i].reshape(3, 3)  # columns: the camera's x, y, z in the world
        X, Y, Z = axes[:, 0], axes[:, 1], axes[:, 2]
        if math.hypot(Z[0], Z[1]) > 1e-9 or Z[2] <= 0:
            raise ValueError("camera: its optical axis is not perpendicular to the arm's plane")
        c = d.cam_xpos[i]
        depth = float(c[2] - self.spec.marker_height)
        focal = (self.spec.height / 2) / math.tan(math.radians(float(self.model.cam_fovy[i])) / 2)
        a, b = complex(X[0], Y[0]), complex(X[1], Y[1])  # d(x_c + j y_c)/dx, .../dy
        k = focal / depth
        origin = np.array([0.0, 0.0, self.spec.marker_height]) - c
        beta = self.spec.center + k * complex(X @ origin, Y @ origin)
        return CameraMap(k * (a - 1j * b) / 2, beta, k * (a + 1j * b) / 2, depth, focal)

    def project(self, point) -> complex:
        """A world point's image (px) by MuJoCo's camera as a pinhole, ``centre + f (x + j y) / d``.

        ``x``, ``y`` along the camera's axes and ``d`` the point's depth in front of it.

        Parameters
        ----------
        point : sequence of float
            The point in the world (m), three coordinates.
        """
        i, d = self._camera, self.data
        axes = d.cam_xmat[i].reshape(3, 3)
        rel = np.asarray(point, dtype=float) - d.cam_xpos[i]
        x, y, z = rel @ axes
        focal = (self.spec.height / 2) / math.tan(math.radians(float(self.model.cam_fovy[i])) / 2)
        return self.spec.center + focal * complex(x, y) / -z

    def marker(self) -> complex:
        """The marker's exact image (px): its site's position projected by :meth:`project`."""
        return self.project(self.data.site_xpos[self._site])

    def marker_position(self) -> complex:
        """The marker's position in the plane (m, robot frame), from MuJoCo's kinematics."""
        p = self.data.site_xpos[self._site]
        return complex(p[0], p[1])

    def render(self) -> np.ndarray:
        """The camera's image of the state as last forwarded: ``(height, width, 3)`` ``uint8``."""
        if self._renderer is None:
            gl_backend()
            self._renderer = self._mj.Renderer(self.model, self.spec.height, self.spec.width)
        self._renderer.update_scene(self.data, camera=self._camera)
        return self._renderer.render()

    def site_jacobian(self) -> np.ndarray:
        """MuJoCo's Jacobian of the marker's plane position in the joints (2 x n), at the state."""
        jac = np.zeros((3, self.model.nv))
        self._mj.mj_jacSite(self.model, self.data, jac, None, self._site)
        return jac[:2, : self.n]

    def close(self) -> None:
        """Free the renderer's OpenGL context (a new one is made if it renders again)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __del__(self):
        # A context left to the interpreter's exit can outlive the GL library.
        try:
            self.close()
        except Exception:  # noqa: BLE001 - nothing to do about it here
            pass


def check_view(scenario: Scenario, spec: MujocoSpec) -> None:
    """Refuse a scenario whose task leaves the rendered image, naming the keys that place it.

    The task is the end point's start, the screen reference over the run,
    and the end point where each camera jump finds it (the reference's point
    before the jump, seen by the camera after it): each must be imaged
    inside the ``spec.width`` x ``spec.height`` image, the marker whole with
    the detection's border of two pixels.  A marker out of view is no frame,
    and a loop without frames runs blind.

    Parameters
    ----------
    scenario : Scenario
        A sampled scenario.
    spec : MujocoSpec
        The image's size and the marker's.

    Raises
    ------
    ScenarioError
        Naming the keys that place the point out of view (the camera's, and
        ``arm.q0``, ``reference`` or ``camera.jump``), with the point.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(camera={"frame_rate": 60.0})
    >>> try:
    ...     check_view(s, MujocoSpec())
    ... except visctrl.ScenarioError as err:
    ...     print(str(err).split(":")[0])
    reference, camera.optical_axis, camera.image_center
    >>> above = {"optical_axis": (-0.16, 0.21), "image_center": (159.5, -119.5)}
    >>> check_view(s.replace(camera=above), MujocoSpec()) is None
    True
    """
    cam = scenario.camera
    time = scenario.simulation.time
    ref = ScreenReference(scenario, cam.frame_period)
    step = max(1, time.size // 400)
    segments = cam.segments()
    placed = "camera.alpha, camera.beta" if cam.alpha is not None else (
        "camera.optical_axis, camera.image_center"
    )  # fmt: skip
    w0 = kinematics_functions(scenario.arm).point(scenario.arm.q0)
    first = segments[0][1]
    points = [(f"arm.q0, {placed}", "the start", 0.0, first.xi * w0 + first.beta_value, first)]
    for t in time[::step]:
        seg = next(c for at, c in reversed(segments) if at <= t)  # the camera in force
        points.append((f"reference, {placed}", "the reference", float(t), ref.at(float(t))[0], seg))
    for (_, before), (at, after) in zip(segments, segments[1:], strict=False):
        w = (ref.at(float(at))[0] - before.beta_value) / before.xi
        what = f"the end point the jump at {at:g} s finds"
        points.append(("camera.jump", what, float(at), after.xi * w + after.beta_value, after))
    for keys, what, t, z, seg in points:
        margin = abs(seg.xi) * spec.marker_radius + 2.0
        col, row = z.real, -z.imag
        inside = margin <= col <= spec.width - 1 - margin
        if not (inside and margin <= row <= spec.height - 1 - margin):
            raise ScenarioError(
                f"{keys}: {what} at t = {t:.3f} s is imaged at column {col:.0f}, row {row:.0f}, "
                f"out of the {spec.width} x {spec.height} image (docs/mujoco.md, \"The paper's "
                'case")'
            )


def check_camera(camera: CameraSpec) -> None:
    """Refuse a camera the MuJoCo back end cannot reproduce, naming its key."""
    if not camera.sampled:
        raise ScenarioError(
            "camera.frame_rate: the mujoco back end renders the camera's frames; give its "
            "frame rate"
        )
