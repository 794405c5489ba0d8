"""The scenario's camera: :class:`CameraSpec`, continuous or sampled, and its jumps."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..errors import brief as _brief
from .bounds import check_count, limit_hint, limits
from .checks import (
    _alpha_range,
    _at_most,
    _bounded_vector,
    _number,
    _positive,
    _set,
    _whole,
    check_vector,
)

__all__ = ["CameraSpec", "CameraJump", "NOISE_BAND", "SETTLED_PX"]

#: On a noisy camera a settled image error is bounded by this many times its
#: noise (``noise_px``): the loop follows its noisy measurements, and no gain
#: settles it below their spread (the tuning's ``err_final`` and a sweep's
#: tolerance by default).
NOISE_BAND = 3.0

#: A settled image error on a camera without noise (px): below a tenth of a
#: pixel, which such a camera resolves by interpolation. It also takes in the
#: lag a dynamic arm's joint loop keeps behind a moving reference (a few
#: thousandths of a pixel in the paper's dynamic case), which no image-space
#: law removes.
SETTLED_PX = 0.05


@dataclass(frozen=True)
class CameraJump:
    """The camera is bumped at ``at`` (s) and keeps the new values from then on.

    Each jump starts from the camera as the previous one left it.

    Parameters
    ----------
    at : float
        Time of the jump (s), inside the run.
    theta_deg, scale, depth : float, optional
        New rotation (degrees), scale (px/m) and depth (m); ``None``: unchanged.
    optical_axis : (float, float), optional
        New optical-axis point (m); ``None``: unchanged.

    Examples
    --------
    >>> CameraSpec(jump=[{"at": 3.0, "theta_deg": 60.0}]).jump[0].changes()
    {'theta_deg': 60.0}
    """

    at: float
    theta_deg: float | None = None
    scale: float | None = None
    depth: float | None = None
    optical_axis: tuple[float, float] | None = None

    def __post_init__(self):
        _set(self, "at", _positive("camera.jump.at", self.at))
        if all(getattr(self, k) is None for k in _JUMP_KEYS):
            raise ScenarioError(
                f"camera.jump: the jump at {self.at:g} s changes nothing; give any of "
                f"{', '.join(_JUMP_KEYS)}"
            )
        if self.optical_axis is not None:
            _set(
                self, "optical_axis", check_vector("camera.jump.optical_axis", self.optical_axis, 2)
            )

    def changes(self) -> dict[str, Any]:
        """The keys the jump sets, for ``dataclasses.replace`` of a :class:`CameraSpec`."""
        return {k: getattr(self, k) for k in _JUMP_KEYS if getattr(self, k) is not None}


_JUMP_KEYS = ("theta_deg", "scale", "depth", "optical_axis")


def _jumps(value: Any) -> tuple[CameraJump, ...]:
    if isinstance(value, (Mapping, str, bytes)) or not isinstance(value, Sequence):
        raise ScenarioError(
            f"camera.jump: expected an array of tables ([[camera.jump]]), got {_brief(value)}"
        )
    check_count("camera.jump", len(value), "max_jumps", "jumps")
    out = []
    known = {f.name for f in dataclasses.fields(CameraJump)}
    for i, item in enumerate(value):
        if isinstance(item, CameraJump):
            out.append(item)
            continue
        if not isinstance(item, Mapping):
            raise ScenarioError(f"camera.jump[{i}]: expected a table, got {_brief(item)}")
        for key in item:
            if key not in known:
                raise ScenarioError(f"camera.jump[{i}].{key}: unknown key")
        if "at" not in item:
            raise ScenarioError(f"camera.jump[{i}].at: required (the time of the jump, s)")
        kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in item.items()}
        out.append(CameraJump(**kwargs))
    times = [j.at for j in out]
    if any(b <= a for a, b in zip(times, times[1:], strict=False)):
        raise ScenarioError(f"camera.jump: times must increase, got {times}")
    return tuple(out)


@dataclass(frozen=True)
class CameraSpec:
    """Fixed camera above the plane, ``x_s = alpha R(theta) f(q) + beta`` (eq. 4).

    Give the physical parameters (``scale``, ``focal_length``, ``depth``,
    ``theta_deg``, ``optical_axis``, ``image_center``) or ``alpha``,
    ``theta_deg``, ``beta`` directly.  ``alpha = scale * h``,
    ``h = focal_length / (focal_length - depth) < 0``.

    Parameters
    ----------
    scale : float
        ``alpha0`` (px/m), > 0 (``docs/errata.md`` 3).
    focal_length : float
        ``lambda`` (m), > 0.
    depth : float
        ``z`` (m), the camera's height above the plane; more than ``focal_length``.
    theta_deg : float
        Rotation about the optical axis (degrees).
    optical_axis : (float, float)
        ``O_R`` (m), where the optical axis meets the plane, in the robot frame.
    image_center : (float, float)
        ``C`` (px).
    alpha : float, optional
        ``alpha`` (px/m), < 0, in place of the physical parameters.
    beta : (float, float), optional
        ``beta`` (px), with ``alpha``; zero when omitted.
    frame_rate : float, optional
        Frames per second: a sampled camera, and a sampled loop
        (``docs/scenario.md``, "A real camera"); ``None`` is the continuous camera.
    latency_frames : int
        Frames between taking a frame and delivering it.
    noise_px : float
        Standard deviation of Gaussian pixel noise per axis (px).
    quantize : bool
        Round the delivered point to whole pixels.
    drop_rate : float
        Probability in [0, 1) that a frame is lost.
    seed : int
        Seed of the noise and the lost frames.
    jump : sequence of CameraJump or mappings
        Camera jumps (``[[camera.jump]]``), at increasing times.
    """

    scale: float = 75_000.0
    focal_length: float = 0.008
    depth: float = 1.5
    theta_deg: float = 30.0
    optical_axis: tuple[float, float] = (0.1, 0.1)
    image_center: tuple[float, float] = (0.0, 0.0)
    alpha: float | None = None
    beta: tuple[float, float] | None = None
    frame_rate: float | None = None
    latency_frames: int = 0
    noise_px: float = 0.0
    quantize: bool = False
    drop_rate: float = 0.0
    seed: int = 0
    jump: tuple[CameraJump, ...] = ()

    def __post_init__(self):
        _set(self, "theta_deg", _number("camera.theta_deg", self.theta_deg))
        self._check_sensor()
        if self.alpha is None:
            if self.beta is not None:
                raise ScenarioError("camera.beta: give beta together with alpha")
            _set(self, "scale", _positive("camera.scale", self.scale))
            _set(self, "focal_length", _positive("camera.focal_length", self.focal_length))
            depth = _positive("camera.depth", self.depth)
            if depth <= self.focal_length:
                raise ScenarioError(
                    f"camera.depth: must exceed focal_length ({self.focal_length:g} m), "
                    f"got {depth:g} m"
                )
            _set(self, "depth", depth)
            lim = limits()
            axis = _bounded_vector(
                "camera.optical_axis", self.optical_axis, 2, lim.max_length, "max_length", " m"
            )
            _set(self, "optical_axis", axis)
            center = _bounded_vector(
                "camera.image_center", self.image_center, 2, lim.max_pixels, "max_pixels", " px"
            )
            _set(self, "image_center", center)
            _alpha_range(
                "camera.scale",
                self.alpha_value,
                f" (scale {self.scale:g} * focal_length / (focal_length - depth))",
            )
            beta = self.beta_value
            if abs(beta) > lim.max_pixels:
                # Whichever of -xi O_R and C puts it there.
                shift = abs(beta - complex(*center))
                key = "optical_axis" if shift > abs(complex(*center)) else "image_center"
                raise ScenarioError(
                    f"camera.{key}: puts the robot's origin at {abs(beta):.3g} px on the "
                    f"screen, beyond {lim.max_pixels:g} px ({limit_hint('max_pixels')})"
                )
        else:
            for f in dataclasses.fields(self):
                if f.name in _CAMERA_PHYSICAL and getattr(self, f.name) != f.default:
                    raise ScenarioError(
                        f"camera.{f.name}: not used with alpha; give either the physical "
                        f"parameters or alpha, theta_deg, beta"
                    )
            alpha = _number("camera.alpha", self.alpha)
            if alpha >= 0:
                raise ScenarioError(
                    f"camera.alpha: must be < 0 (a camera above the plane inverts the image), "
                    f"got {alpha:g}"
                )
            _alpha_range("camera.alpha", alpha)
            _set(self, "alpha", alpha)
            beta = (0.0, 0.0) if self.beta is None else self.beta
            bound = limits().max_pixels
            _set(self, "beta", _bounded_vector("camera.beta", beta, 2, bound, "max_pixels", " px"))

    def _check_sensor(self):
        lim = limits()
        if self.frame_rate is not None:
            rate = _positive("camera.frame_rate", self.frame_rate)
            _set(self, "frame_rate", _at_most("camera.frame_rate", rate, lim.max_gain, "max_gain"))
        latency = _whole("camera.latency_frames", self.latency_frames)
        check_count("camera.latency_frames", latency, "max_latency_frames", "frames")
        _set(self, "latency_frames", latency)
        _set(self, "noise_px", _positive("camera.noise_px", self.noise_px, strict=False))
        _at_most("camera.noise_px", self.noise_px, lim.max_pixels, "max_pixels", " px")
        if not isinstance(self.quantize, (bool, np.bool_)):
            raise ScenarioError(
                f"camera.quantize: expected true or false, got {_brief(self.quantize)}"
            )
        _set(self, "quantize", bool(self.quantize))
        rate = _number("camera.drop_rate", self.drop_rate)
        if not 0 <= rate < 1:
            raise ScenarioError(f"camera.drop_rate: must be in [0, 1), got {rate:g}")
        _set(self, "drop_rate", rate)
        _set(self, "seed", _whole("camera.seed", self.seed))
        if self.frame_rate is None:
            for key, off in (
                ("latency_frames", 0),
                ("noise_px", 0.0),
                ("quantize", False),
                ("drop_rate", 0.0),
            ):
                if getattr(self, key) != off:
                    raise ScenarioError(
                        f"camera.{key}: needs camera.frame_rate (a sampled camera); the "
                        f"continuous camera has no frames"
                    )
        _set(self, "jump", _jumps(self.jump))
        if self.alpha is not None:
            for j in self.jump:
                extra = sorted(set(j.changes()) - {"theta_deg"})
                if extra:
                    raise ScenarioError(
                        f"camera.jump.{extra[0]}: a camera given by alpha and beta can only "
                        f"jump in theta_deg"
                    )
        camera = self
        for j in self.jump:
            try:
                camera = dataclasses.replace(camera, jump=(), **j.changes())
            except ScenarioError as err:
                raise ScenarioError(f"camera.jump (at {j.at:g} s): {err}") from None

    @property
    def sampled(self) -> bool:
        """Whether the camera delivers frames (``frame_rate`` given)."""
        return self.frame_rate is not None

    @property
    def frame_period(self) -> float | None:
        """``1 / frame_rate`` (s), or ``None`` for the continuous camera."""
        return None if self.frame_rate is None else 1.0 / self.frame_rate

    @property
    def settled_px(self) -> float:
        """The image error a loop seen by this camera settles within (px).

        ``SETTLED_PX``, or ``NOISE_BAND`` times the measurement's
        spread (:attr:`noise_level`: ``noise_px`` and a whole pixel's
        rounding) where that is larger: the loop follows its noisy
        measurements. It is the tuning's settled-error limit and a sweep's
        tolerance by default.

        Examples
        --------
        >>> from visctrl import CameraSpec
        >>> CameraSpec().settled_px, CameraSpec(frame_rate=60.0, noise_px=0.5).settled_px
        (0.05, 1.5)
        >>> round(CameraSpec(frame_rate=60.0, quantize=True).settled_px, 3)  # 3 / sqrt(12)
        0.866
        """
        return max(SETTLED_PX, NOISE_BAND * self.noise_level)

    @property
    def noise_level(self) -> float:
        """The measurement's standard deviation per axis (px): noise and rounding."""
        return math.sqrt(self.noise_px**2 + (1.0 / 12.0 if self.quantize else 0.0))

    def describe_angle(self) -> str:
        """``θ = 30°``, with the camera's jumps (``→ 60° at 3 s``, or only their time).

        Examples
        --------
        >>> from visctrl import CameraSpec
        >>> CameraSpec(theta_deg=30, jump=[{"at": 3, "theta_deg": 60}]).describe_angle()
        'θ = 30° → 60° at 3 s'
        """
        text = f"θ = {self.theta_deg:g}°"
        for jump in self.jump:
            changes = jump.changes()
            if "theta_deg" in changes:
                text += f" → {changes['theta_deg']:g}° at {jump.at:g} s"
            else:
                text += f", camera moved at {jump.at:g} s"
        return text

    def segments(self) -> list[tuple[float, CameraSpec]]:
        """``(start, camera)`` for the camera before the first jump and after each one."""
        # Without jumps the camera is its own first segment: made again, it
        # would be checked again (per run of a batch, and per metrics).
        out = [(0.0, dataclasses.replace(self, jump=()) if self.jump else self)]
        for j in self.jump:
            out.append((j.at, dataclasses.replace(out[-1][1], **j.changes())))
        return out

    def xi_at(self, t) -> np.ndarray:
        """The true ``xi`` in force at each time of ``t`` (after the jumps before it).

        Parameters
        ----------
        t : float or array_like
            Times (s) from the start of the run.

        Returns
        -------
        numpy.ndarray
            ``xi = alpha exp(j theta)`` (px/m, complex), the shape of ``t``.

        Examples
        --------
        >>> cam = CameraSpec(alpha=-400.0, theta_deg=0.0, jump=[{"at": 1.0, "theta_deg": 90.0}])
        >>> xi = cam.xi_at([0.5, 1.5])  # alpha < 0: theta = 0 puts xi at 180 degrees
        >>> np.abs(xi), np.degrees(np.angle(xi)).round(6)
        (array([400., 400.]), array([180., -90.]))
        """
        t = np.asarray(t, dtype=float)
        out = np.full(t.shape, self.segments()[0][1].xi, dtype=complex)
        for at, cam in self.segments()[1:]:
            out[t >= at] = cam.xi
        return out

    @property
    def theta(self) -> float:
        """Rotation about the optical axis (rad)."""
        return math.radians(self.theta_deg)

    @property
    def alpha_value(self) -> float:
        """``alpha`` (px/m), negative."""
        if self.alpha is not None:
            return self.alpha
        return self.scale * self.focal_length / (self.focal_length - self.depth)

    @property
    def xi(self) -> complex:
        """The true ``xi = alpha exp(j theta)`` (px/m)."""
        return self.alpha_value * complex(math.cos(self.theta), math.sin(self.theta))

    @property
    def beta_value(self) -> complex:
        """``beta = -alpha R(theta) O_R + C`` as a complex number (px)."""
        if self.beta is not None:
            return complex(*self.beta)
        return -self.xi * complex(*self.optical_axis) + complex(*self.image_center)


_CAMERA_PHYSICAL = {"scale", "focal_length", "depth", "optical_axis", "image_center"}
_CAMERA_DIRECT = {"alpha", "beta"}


def _check_camera_keys(table: Mapping[str, Any], has_alpha: bool = False):
    phys = _CAMERA_PHYSICAL & set(table)
    direct = _CAMERA_DIRECT & set(table)
    if phys and direct:
        raise ScenarioError(
            f"camera.{sorted(direct)[0]}: give either the physical parameters "
            f"({', '.join(sorted(_CAMERA_PHYSICAL))}) or alpha, theta_deg, beta, not both"
        )
    if "beta" in table and "alpha" not in table and not has_alpha:
        raise ScenarioError("camera.beta: give beta together with alpha")
