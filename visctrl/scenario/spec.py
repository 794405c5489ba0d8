"""The :class:`Scenario`: a whole problem, its sections checked together.

A scenario describes a problem (camera, arm, reference, controller, identifier,
robot model, simulation settings) and nothing about how it is solved.  Every
value is checked on construction; a bad one raises :class:`ScenarioError`
whose one-line message starts with the offending key (``camera.depth: ...``).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..model.kinematics import kinematics_functions, reach_annulus
from ..model.shapes import blend_step, blended_point, path_point, path_start
from ..registry import entries as _registry
from ..signals import MODELS
from .bounds import check_count, held_substeps, limit_hint, limits, limits_read_once
from .camera import _CAMERA_DIRECT, _CAMERA_PHYSICAL, CameraSpec, _check_camera_keys
from .checks import _choice, _set
from .sections import (
    BACKENDS,
    RESET_FRAMES,
    ArmSpec,
    ControllerSpec,
    IdentifierSpec,
    ReferenceSpec,
    RobotSpec,
    SimulationSpec,
)

__all__ = ["Scenario", "ScenarioError", "REACH_MARGIN"]


#: The reference must stay this fraction of the arm's total reach inside the annulus.
REACH_MARGIN = 0.02


_SECTIONS = {
    "camera": CameraSpec,
    "arm": ArmSpec,
    "reference": ReferenceSpec,
    "controller": ControllerSpec,
    "identifier": IdentifierSpec,
    "robot": RobotSpec,
    "simulation": SimulationSpec,
}


#: The reach checks of the paths seen (key: what a path depends on), the
#: failure's message or None; the oldest forgotten past :data:`_REACH_KEPT`.
_REACH: dict[tuple, str | None] = {}
_REACH_KEPT = 256
_UNSEEN = object()


@dataclass(frozen=True)
class Scenario:
    """A whole visual-servoing problem.

    Parameters
    ----------
    camera : CameraSpec
    arm : ArmSpec
    reference : ReferenceSpec
    controller : ControllerSpec
    identifier : IdentifierSpec
    robot : RobotSpec
    simulation : SimulationSpec
        The sections of a scenario file, each checked on construction and
        again together (sizes per joint, the reference within reach, the
        switch times inside the run).

    Examples
    --------
    >>> s = Scenario.paper()
    >>> round(s.camera.alpha_value, 2)
    -402.14
    >>> s.robot.model
    'kinematic'
    """

    camera: CameraSpec = field(default_factory=CameraSpec)
    arm: ArmSpec = field(default_factory=ArmSpec)
    reference: ReferenceSpec = field(default_factory=ReferenceSpec)
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    identifier: IdentifierSpec = field(default_factory=IdentifierSpec)
    robot: RobotSpec = field(default_factory=RobotSpec)
    simulation: SimulationSpec = field(default_factory=SimulationSpec)

    def __post_init__(self):
        for name, cls in _SECTIONS.items():
            if not isinstance(getattr(self, name), cls):
                raise ScenarioError(f"{name}: expected a {cls.__name__}")
        n = self.arm.n
        dynamic = self.robot.model == "dynamic"
        law = self._check_law()
        transpose = self.controller.law == "transpose-jacobian"
        gains = [
            ("robot", self.robot, "kp", dynamic and not law.joint_space),
            ("robot", self.robot, "kv", dynamic and not law.joint_space),
            ("controller", self.controller, "transpose_kv", dynamic and transpose),
            ("robot", self.robot, "tau_max", dynamic),
        ]
        for section, spec, key, used in gains:
            # Two-link defaults are not an error where the gains are not used.
            default = _defaults(type(spec))[key]
            value = getattr(spec, key)
            if value is None:
                continue
            if (used or value != default) and len(value) != n:
                raise ScenarioError(
                    f"{section}.{key}: expected {n} values (one per joint), got {len(value)}"
                )
        idn, sim = self.identifier, self.simulation
        self._check_sampled()
        sim = self.simulation
        self._check_sizes()
        if sim.backend == "compiled" and not self.camera.sampled:
            self.require_step_grid()
        if idn.t0 + idn.delta >= sim.duration:
            raise ScenarioError(
                f"identifier.delta: t0 + delta = {idn.t0 + idn.delta:g} s must fall inside "
                f"the run (simulation.duration = {sim.duration:g} s)"
            )
        self._check_reachable()

    def _check_sampled(self):
        # A sampled loop puts out one value per frame: its step is the frame period.
        cam, idn, sim = self.camera, self.identifier, self.simulation
        for j in cam.jump:
            if j.at >= sim.duration:
                raise ScenarioError(
                    f"camera.jump.at: {j.at:g} s is not inside the run "
                    f"(simulation.duration = {sim.duration:g} s)"
                )
        if not cam.sampled:
            if idn.reset != "never":
                raise ScenarioError(
                    "identifier.reset: needs camera.frame_rate; a reset is a state update "
                    "of the sampled identifier"
                )
            return
        if idn.reset != "never" and not self._estimator().windowed:
            windowed = [e.name for e in _registry.estimators() if e.windowed]
            raise ScenarioError(
                f"identifier.reset: restarts the window of {', '.join(windowed)}; "
                f"{idn.form!r} has none"
            )
        T = cam.frame_period
        frames = sim.duration / T
        # The count first: beyond it, frames may not even be a finite number.
        check_count("camera.frame_rate", frames, "max_steps", "frames")
        if frames < 1 - 1e-6:
            raise ScenarioError(
                f"camera.frame_rate: a frame of {T:g} s is longer than the run "
                f"(simulation.duration = {sim.duration:g} s)"
            )
        if abs(frames - round(frames)) > 1e-6 * max(1.0, frames):
            raise ScenarioError(
                f"camera.frame_rate: simulation.duration ({sim.duration:g} s) must be a whole "
                f"number of frames ({frames:.6g} at {cam.frame_rate:g} Hz)"
            )
        frames = round(frames)
        self._check_frame_substeps(frames)
        if idn.reset != "never" and idn.reset_window < idn.delta + RESET_FRAMES * T - 1e-12:
            raise ScenarioError(
                f"identifier.reset_window: {idn.reset_window:g} s leaves a window no time to "
                f"give an estimate; at least delta + {RESET_FRAMES} frames "
                f"({idn.delta + RESET_FRAMES * T:g} s)"
            )
        if cam.latency_frames >= frames:
            raise ScenarioError(
                f"camera.latency_frames: {cam.latency_frames} frames of delay, and the run has "
                f"{frames}: no frame would arrive"
            )
        if sim.dt != T:  # the output step of a sampled loop is its frame period
            _set(self, "simulation", dataclasses.replace(sim, dt=T))

    def _check_frame_substeps(self, frames: int) -> None:
        # Each sub-step of a frame is run at every frame: counted before any
        # is built, per frame and in all.  The arm takes
        # simulation.substeps where given; an estimator without a per-frame
        # form of its own is integrated over the frame in held_substeps.
        T, sub = self.camera.frame_period, self.simulation.substeps
        counts = []
        if sub is not None:
            sub = check_count(
                "simulation.substeps", sub, "max_frame_substeps", "RK4 sub-steps a frame"
            )
            counts.append(("simulation.substeps", sub))
        if sub is None or self._estimator().frame is None:
            counts.append(("camera.frame_rate", held_substeps(T, "camera.frame_rate")))
        key, most = max(counts, key=lambda item: item[1])
        check_count(
            key, frames * most, "max_rk4_steps", "RK4 steps in all", f"{frames} frames of {most}"
        )

    def _check_sizes(self):
        # Limits that join two sections: the image of the reach, the reference's
        # period against the output step.
        lim = limits()
        cam, ref, dt = self.camera, self.reference, self.simulation.dt
        extent = abs(cam.alpha_value) * reach_annulus(self.arm.link_lengths)[1]
        extent += abs(cam.beta_value)
        if extent > lim.max_pixels:
            key = "camera.alpha" if cam.alpha is not None else "camera.scale"
            raise ScenarioError(
                f"{key}: the arm's reach spans up to {extent:.3g} px on the screen, beyond "
                f"{lim.max_pixels:g} px ({limit_hint('max_pixels')})"
            )
        if ref.shape != "point" and ref.period < lim.min_period_steps * dt:
            raise ScenarioError(
                f"reference.period: {ref.period:g} s is shorter than "
                f"{lim.min_period_steps:g} output steps (simulation.dt = {dt:g} s); lengthen "
                f"the period or shorten simulation.dt ({limit_hint('min_period_steps')})"
            )

    def _check_law(self):
        # What the registry entry of the law declares, against the other sections.
        try:
            law = _registry.get_law(self.controller.law)
        except ValueError:
            raise ScenarioError(
                f"controller.law: {self.controller.law!r} is no longer registered"
            ) from None
        if self.controller.bumpless and not law.bumpless:
            raise ScenarioError(
                f"controller.bumpless: law {law.name!r} has no bumpless start (the PI laws do)"
            )
        model = self.robot.model
        if model not in law.models:
            raise ScenarioError(
                f"controller.law: {law.name!r} does not run on robot.model {model!r} "
                f"(it runs on {', '.join(law.models)})"
            )
        if self.identifier.velocity == "command" and "u" not in law.outputs[model]:
            raise ScenarioError(
                f"identifier.velocity: 'command' needs a law that puts out the command u; "
                f"{law.name!r} puts out {', '.join(law.outputs[model])} in the {model} loop"
            )
        est = self._estimator()
        missing = [e for e in law.estimates if e not in est.outputs]
        if missing:
            serving = [e.name for e in _registry.pairs(law)]
            raise ScenarioError(
                f"controller.law: {law.name!r} reads {', '.join(missing)}, which "
                f"identifier.form {est.name!r} does not put out (give one that does: "
                f"{', '.join(serving) or 'none is registered'})"
            )
        return law

    def _estimator(self):
        try:
            return _registry.get_estimator(self.identifier.form)
        except ValueError:
            raise ScenarioError(
                f"identifier.form: {self.identifier.form!r} is no longer registered"
            ) from None

    def require_step_grid(self) -> None:
        """Check that ``t0`` and ``t0 + delta`` fall on the compiled back end's step grid.

        The compiled integrator decides the law at the start of each step, so a
        switch between two step boundaries would be moved to the next one.
        """
        if self.camera.sampled:  # frames are exact maps, decided at each frame
            return
        # Automatic sub-steps are a whole number per output step, so the output
        # step's grid is theirs too.
        h = self.simulation.dt / (self.simulation.substeps or 1)
        times = [("identifier.t0", self.identifier.t0), ("identifier.delta", self.identifier.delta)]
        times += [("camera.jump.at", j.at) for j in self.camera.jump]
        for key, value in times:
            steps = value / h
            if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
                raise ScenarioError(
                    f"{key}: must be a whole number of compiled steps "
                    f"(dt / substeps = {h:g} s), got {value:g} s"
                )

    # -- geometry
    def task_path(self, t: np.ndarray) -> np.ndarray:
        """Desired end-point path in the robot frame (m), shape (2, len(t)).

        Parameters
        ----------
        t : array_like
            Times (s) from the start of the run.

        Returns
        -------
        numpy.ndarray
            The ``x`` and ``y`` rows (m); a path given on the screen
            (``reference.frame = 'screen'``) is mapped back through the true
            camera before any jump.  A blended reference (``reference.blend``)
            joins it from the arm's start.
        """
        r, t = self.reference, np.asarray(t, dtype=float)
        x, y = path_point(r.shape, t, r.center, r.radius, r.omega)
        p = np.vstack([np.broadcast_to(x, np.shape(t)), np.broadcast_to(y, np.shape(t))])
        if r.frame == "screen":
            z = (p[0] + 1j * p[1] - self.camera.beta_value) / self.camera.xi
            p = np.vstack([z.real, z.imag])
        if r.blend > 0:
            start = kinematics_functions(self.arm.link_lengths).position(self.arm.q0)
            p = np.vstack(blended_point(tuple(p), start, t, r.blend))
        return p

    def law_start(self) -> tuple[float, float, float, float]:
        """The PI law's start offsets: the image error and ``dxsd`` at t = 0 if bumpless.

        Returns
        -------
        tuple of float
            ``(dx_0, dx_1, dxsd_0, dxsd_1)`` (px, px/s) where
            ``controller.bumpless`` is on, with ``dx = xs - xsd`` as the true
            camera sees the arm's start, noise-free, and ``dxsd`` as the loop
            gives it: on a sampled camera its mean over the first frame
            (``visctrl.sampled_reference``).  Zeros otherwise (the law of
            eq. (12) as it is), and for a blended reference, which starts
            there at rest.

        Examples
        --------
        >>> sc = Scenario.paper()
        >>> sc.law_start()
        (0.0, 0.0, 0.0, 0.0)
        >>> [round(v, 3) for v in sc.replace(controller={"bumpless": True}).law_start()]
        [-35.37, -147.408, 21.056, -36.47]
        """
        r, cam = self.reference, self.camera
        if not self.controller.bumpless or r.blend > 0:
            return (0.0, 0.0, 0.0, 0.0)
        p, v = path_start(r.shape, r.center, r.radius, r.omega)
        xi, beta = (cam.xi, cam.beta_value) if r.frame == "task" else (1.0 + 0j, 0j)
        xsd, dxsd = xi * complex(*p) + beta, xi * complex(*v)
        if cam.frame_rate is not None:
            T = cam.frame_period
            nxt = xi * complex(*path_point(r.shape, T, r.center, r.radius, r.omega)) + beta
            dxsd = (nxt - xsd) / T
        end = kinematics_functions(self.arm.link_lengths).position(self.arm.q0)
        err = cam.xi * complex(*end) + cam.beta_value - xsd
        return (err.real, err.imag, dxsd.real, dxsd.imag)

    def _check_reachable(self):
        # What the path depends on, so that a sweep's many scenarios on one
        # path check it once.
        r, cam = self.reference, self.camera
        seen = (cam.xi, cam.beta_value) if r.frame == "screen" else None
        start = self.arm.q0 if r.blend > 0 else None
        key = (r, self.arm.link_lengths, seen, start)
        failure = _REACH.get(key, _UNSEEN)
        if failure is _UNSEEN:
            failure = _REACH[key] = self._reach_failure()
            if len(_REACH) > _REACH_KEPT:
                _REACH.pop(next(iter(_REACH)))
        if failure is not None:
            raise ScenarioError(failure)

    def _reach_failure(self) -> str | None:
        inner, outer = reach_annulus(self.arm.link_lengths)
        margin = REACH_MARGIN * outer
        # A blended reference is checked over its blend and one whole lap after
        # it, its margin growing from the start's own clearance (the arm is
        # there, whatever the margin) to the whole margin as it joins the path.
        blend = self.reference.blend
        t = np.linspace(0.0, self.reference.period + blend, 2001)
        p = self.task_path(t)
        r = np.hypot(p[0], p[1])
        first = min(margin, max(min(r[0] - inner, outer - r[0]), 0.0))
        grown = first + (margin - first) * blend_step(t, blend)
        bad = np.flatnonzero(~((r >= inner + grown) & (r <= outer - grown)))
        if not bad.size:
            return None
        k = bad[0]
        return (
            f"reference: path leaves the arm's reachable annulus "
            f"[{inner:.3f}, {outer:.3f}] m less a margin of {margin:.3f} m "
            f"(radius {r[k]:.3f} m at t = {t[k]:.3f} s)"
        )

    # -- construction
    def describe(self, theta: float | str | None = None) -> str:
        """One line naming the run: arm, camera angle, law (and estimator where it uses one).

        Parameters
        ----------
        theta : float or str, optional
            The camera angle to name instead of the scenario's: a number in
            degrees, or a text used as it is.

        Examples
        --------
        >>> from visctrl import Scenario
        >>> Scenario.paper("dynamic").describe()
        'dynamic arm, joint PD, θ = 30°, algebraic-pi + paper'
        """
        law = self.controller.law
        try:
            uses_estimate = _registry.get_law(law).uses_estimate
        except (KeyError, ValueError):
            uses_estimate = True
        if uses_estimate:
            law = f"{law} + {self.identifier.form}"
        pd = ", joint PD" if self.robot.model == "dynamic" else ""
        if theta is None:
            angle = self.camera.describe_angle()
        else:
            angle = theta if isinstance(theta, str) else f"θ = {theta:g}°"
        return f"{self.robot.model} arm{pd}, {angle}, {law}"

    @classmethod
    def paper(cls, model: str = "kinematic", *, backend: str = "control") -> Scenario:
        """The paper's §5 case (``docs/design.md`` §5) for ``model = 'kinematic' | 'dynamic'``.

        Parameters
        ----------
        model : {'kinematic', 'dynamic'}, default 'kinematic'
            The robot model: the arm driven by joint velocities, or its
            dynamics under the joint PD loop.
        backend : {'control', 'fused', 'compiled'}, default 'control'
            How :func:`~visctrl.simulate` runs it (``simulation.backend``).

        Raises
        ------
        ScenarioError
            For a model or a back end that does not exist.

        Examples
        --------
        >>> Scenario.paper("dynamic", backend="compiled").simulation.backend
        'compiled'
        """
        _choice("model", model, MODELS)
        _choice("backend", backend, BACKENDS)
        return cls(robot=RobotSpec(model=model), simulation=SimulationSpec(backend=backend))

    def structure(self) -> tuple:
        """The choices that shape the loop's equations (not its numbers).

        Scenarios with equal structure share one compiled loop.  A law's or
        an estimator's own parameter that is a number (or numbers) is a
        runtime value of its block; one that is a choice (a string, a bool)
        is part of the structure.
        """
        return (
            _choices(self.controller.params),
            _choices(self.identifier.params),
            self.arm.link_lengths,
            self.arm.com_lengths,
            self.arm.masses,
            self.arm.inertias,
            self.reference.shape,
            self.reference.frame,
            self.controller.law,
            self.identifier.form,
            self.identifier.velocity,
            self.robot.model,
            self.camera.frame_rate,
            self.camera.latency_frames,
            self.controller.latency_compensation,
            len(self.camera.jump),
            self.identifier.reset,
            self.robot.tau_max,
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, require_arm: bool = False) -> Scenario:
        """Build a scenario from nested mappings (the TOML layout); unknown keys are errors.

        Parameters
        ----------
        data : mapping
            Section name to a mapping of that section's keys, as a scenario
            file's tables (``docs/scenario.md``); lists become tuples, and a
            ``None`` is a key left out.  Sections left out take their defaults.
        require_arm : bool, default False
            Refuse data without ``arm.link_lengths`` (as a scenario file must
            give it).

        Returns
        -------
        Scenario

        Raises
        ------
        ScenarioError
            For an unknown section or key, a table that is not a mapping, or a
            value the scenario refuses, naming the key.

        Examples
        --------
        >>> Scenario.from_dict({"camera": {"theta_deg": 60}}).camera.theta_deg
        60.0
        """
        if not isinstance(data, Mapping):
            raise ScenarioError("scenario: expected a table of sections")
        arm = data.get("arm", {})
        if require_arm and not (isinstance(arm, Mapping) and "link_lengths" in arm):
            raise ScenarioError("arm.link_lengths: required")
        sections = {}
        for name, table in data.items():
            if name not in _SECTIONS:
                raise ScenarioError(
                    f"{name}: unknown section; expected one of {', '.join(_SECTIONS)}"
                )
            if not isinstance(table, Mapping):
                raise ScenarioError(f"{name}: expected a table")
            # None is an absent key (to_dict writes the camera's unused alpha, beta so).
            table = {k: v for k, v in table.items() if v is not None}
            spec = _SECTIONS[name]
            known = _defaults(spec)
            for key in table:
                if key not in known:
                    raise ScenarioError(f"{name}.{key}: unknown key")
            if name == "camera":
                _check_camera_keys(table)
                _check_frame_step(table, data.get("simulation"))
            kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
            camera = data.get("camera")
            sampled = isinstance(camera, Mapping) and camera.get("frame_rate") is not None
            if name == "simulation" and sampled:
                kwargs = _frame_step_pending(kwargs, SimulationSpec.duration)
            try:
                sections[name] = spec(**kwargs)
            except TypeError as err:  # pragma: no cover - guarded by the key check
                raise ScenarioError(f"{name}: {err}") from None
        return cls(**sections)

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The scenario as nested plain dicts (the TOML layout, resolved defaults).

        The way of stating the camera it does not use is ``None`` (absent in a
        file), so that :meth:`from_dict` and :meth:`replace` take it back:
        ``alpha`` and ``beta`` of a physical camera, the physical parameters of
        one stated by ``alpha``.

        Examples
        --------
        >>> s = Scenario.paper().replace(camera={"alpha": -400.0})
        >>> s.to_dict()["camera"]["depth"] is None, Scenario.from_dict(s.to_dict()) == s
        (True, True)
        """
        out = dataclasses.asdict(self)
        if self.camera.alpha is not None:
            out["camera"].update(dict.fromkeys(_CAMERA_PHYSICAL))
        for section in ("controller", "identifier"):  # a table of their own
            out[section]["params"] = dict(getattr(self, section).params)
        return out

    def with_law(self, law: str) -> Scenario:
        """This scenario run with the law ``law``, and an estimator that gives what it reads.

        A law that reads an estimate the scenario's estimator does not put out
        (``broyden-pi`` reads the image Jacobian ``jac``; ``paper`` gives ``xi``
        only) gets the first registered estimator that does, as ``visctrl
        compare`` pairs them; otherwise this is ``replace(controller={"law": law})``.

        Parameters
        ----------
        law : str
            A registered law's name.

        Returns
        -------
        Scenario

        Examples
        --------
        >>> Scenario.paper().with_law("broyden-pi").identifier.form
        'broyden'
        >>> Scenario.paper().with_law("nominal-pi").identifier.form
        'paper'
        """
        entry = _registry.get_law(law)
        if entry.uses_estimate and not _registry.get_estimator(self.identifier.form).serves(entry):
            served = _registry.pairs(entry)
            if served:
                return self.replace(controller={"law": law}, identifier={"form": served[0].name})
        return self.replace(controller={"law": law})

    def replace(self, **sections: Any) -> Scenario:
        """Copy with whole sections replaced, or ``section={key: value}`` updates.

        An update is read as a file's table would be: a camera given by
        ``alpha`` drops its physical parameters and the other way round, and a
        reference moved to the other frame drops its center and radius. A
        ``None`` is what the key takes when a file leaves it out (its default,
        or unset), except that a camera's physical parameters given as
        ``None`` (as :meth:`to_dict` writes them for a camera stated by
        ``alpha``) are left as they are; ``alpha=None`` sets ``beta`` aside too.

        Parameters
        ----------
        **sections : section spec or mapping
            Keyed by section name (``arm``, ``camera``, ``reference``,
            ``controller``, ``identifier``, ``robot``, ``simulation``): the
            whole section (an :class:`ArmSpec`, :class:`CameraSpec`, ...), or a
            mapping of that section's keys to their new values, in the units
            of a scenario file.

        Returns
        -------
        Scenario
            The new scenario, checked as a whole; ``self`` is left as it is.

        Raises
        ------
        TypeError
            For a keyword that is not a section (a misspelt name is a
            programming error), naming it.
        ScenarioError
            For an unknown key of a section or a value the scenario refuses,
            naming the key.

        Examples
        --------
        >>> Scenario.paper().replace(camera={"theta_deg": 60.0}).camera.theta_deg
        60.0
        >>> Scenario.paper().replace(cmaera={"theta_deg": 60.0})
        Traceback (most recent call last):
        ...
        TypeError: replace: unrecognized keyword 'cmaera' (not a section; expected one of ...
        """
        unknown = [name for name in sections if name not in _SECTIONS]
        if unknown:
            raise TypeError(
                f"replace: unrecognized keyword {unknown[0]!r} "
                f"(not a section; expected one of {', '.join(_SECTIONS)})"
            )
        with limits_read_once():
            return self._replaced(sections)

    def _replaced(self, sections: dict) -> Scenario:
        new = {}
        # The simulation last: its step depends on whether the camera is sampled.
        for name, value in sorted(sections.items(), key=lambda item: item[0] == "simulation"):
            if isinstance(value, Mapping):
                known = _defaults(_SECTIONS[name])
                for key in value:
                    if key not in known:
                        raise ScenarioError(f"{name}.{key}: unknown key")
                value = _switched(getattr(self, name), dict(value))
                camera = new.get("camera", self.camera)
                if name == "simulation" and isinstance(camera, CameraSpec) and camera.sampled:
                    value = _frame_step_pending(value, self.simulation.duration)
                value = dataclasses.replace(getattr(self, name), **value)
            new[name] = value
        return dataclasses.replace(self, **new)


def _choices(params: Mapping[str, Any]) -> tuple:
    """The parameters that are choices (strings, bools), which shape a block's equations."""
    return tuple((k, v) for k, v in params.items() if isinstance(v, (str, bool)))


def _frame_step_pending(simulation: dict, duration: float) -> dict:
    """A sampled scenario's ``simulation`` table, its step left to the camera.

    A sampled loop's step is its frame period, set once the camera is checked
    (:meth:`Scenario._check_sampled`), which counts the run's frames.  Until
    then the step is the whole run: the default ``dt``, which the loop does not
    use, would count output steps that are not there.
    """
    if "dt" in simulation:
        return simulation
    return {**simulation, "dt": simulation.get("duration", duration)}


@functools.cache
def _defaults(section: type) -> dict[str, Any]:
    """A section's fields and their defaults, by name (read per run of a batch: kept)."""
    return {f.name: f.default for f in dataclasses.fields(section)}


def _switched(current: Any, update: dict) -> dict:
    """``update`` of a section as a file would give it: the other way of stating it dropped.

    A camera stated by ``alpha`` and ``beta`` takes no physical parameters and
    the other way round; a reference moved to the other frame has no center
    or radius in its units unless the update gives them.
    """
    if isinstance(current, CameraSpec):
        # None is an absent key, as in a file (to_dict writes the unused way so).
        given = {k: v for k, v in update.items() if v is not None}
        update = {k: v for k, v in update.items() if v is not None or k not in _CAMERA_PHYSICAL}
        if "alpha" in update and update["alpha"] is None:
            update.setdefault("beta", None)  # beta goes with alpha
        # beta alone moves the image of a camera already stated by alpha.
        _check_camera_keys(given, has_alpha=current.alpha is not None)
        if _CAMERA_DIRECT & set(given):
            fields = _defaults(CameraSpec)
            update = {k: fields[k] for k in _CAMERA_PHYSICAL} | update
        elif _CAMERA_PHYSICAL & set(given):
            update = {"alpha": None, "beta": None} | update
    elif isinstance(current, ReferenceSpec):
        if update.get("frame", current.frame) != current.frame:
            update = {"center": None, "radius": None} | update
    # Another law or estimator takes its own parameters: those of the one it
    # replaces go, unless the update gives them.
    elif isinstance(current, ControllerSpec) and update.get("law", current.law) != current.law:
        update = {"params": {}} | update
    elif isinstance(current, IdentifierSpec) and update.get("form", current.form) != current.form:
        update = {"params": {}} | update
    return update


def _check_frame_step(camera: Mapping[str, Any], simulation: Any):
    # A sampled loop puts out one value per frame: a step written beside a
    # frame rate must be its period.
    if not isinstance(simulation, Mapping) or "dt" not in simulation:
        return
    rate, dt = camera.get("frame_rate"), simulation["dt"]
    if rate is None or not all(isinstance(v, (int, float)) for v in (rate, dt)) or rate <= 0:
        return
    if not math.isclose(float(dt) * float(rate), 1.0, rel_tol=1e-9):
        raise ScenarioError(
            f"simulation.dt: a sampled loop puts out one value per frame (camera.frame_rate "
            f"= {rate:g} Hz, a frame every {1 / rate:g} s); leave simulation.dt out"
        )


def __getattr__(name: str):
    # LAWS and FORMS, kept for compatibility: the names in the registry now,
    # registered ones included (visctrl.registry.law_names, estimator_names).
    if name == "LAWS":
        return _registry.law_names()
    if name == "FORMS":
        return _registry.estimator_names()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
