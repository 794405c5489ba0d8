"""The paper's closed loops, wired by signal name with :func:`control.interconnect`."""

from __future__ import annotations

import os
from collections.abc import Callable

import control as ct
import numpy as np

from . import sampled as sd
from .backends.fused import fuse
from .blocks.adapter import HookedInterconnect, is_parameter_update
from .blocks.arm import arm_initial_state, dynamic_arm, kinematic_arm
from .blocks.block import as_system, block_of, check_param_names
from .blocks.controllers import joint_pd, joint_pd_initial_state, joint_pd_parameters
from .blocks.imaging import camera, camera_parameters
from .blocks.references import reference, reference_parameters
from .errors import ScenarioError
from .model.kinematics import kinematics_functions
from .registry.entries import Estimator, Law, forget, get_estimator, get_law, on_change
from .sampled.camera import SAMPLED_INPUTS
from .sampled.held import mode_substeps, plant_jacobian
from .sampled.identifier import velocity_delay
from .scenario.bounds import check_count, held_substeps
from .scenario.files import as_scenario
from .scenario.spec import Scenario
from .signals import SIZES, labels

__all__ = [
    "Loop",
    "kinematic_loop",
    "dynamic_loop",
    "build_loop",
    "loop_outputs",
    "loop_values",
    "loop_inputs",
    "frame_substeps",
    "sampled_estimator",
    "first_measurement",
]

# The order of the signals in a loop's outputs (and in signals.csv).
_OUTPUT_ORDER = (
    "xs", "xm", "frame", "xsd", "dxsd", "xi", "jac", "u", "vel", "q", "dq", "tau", "dqd",
)  # fmt: skip


def _size(signal: str, n: int) -> int:
    return n if signal in ("q", "dq", "dqd", "tau") else SIZES.get(signal, 2)


def _kinds(names) -> set[str]:
    return {name.split("[", 1)[0] for name in names}


def _law(scenario: Scenario) -> Law:
    law = get_law(scenario.controller.law)
    if scenario.robot.model not in law.models:
        raise ValueError(
            f"controller.law: {law.name!r} does not run on robot.model {scenario.robot.model!r}"
        )
    return law


def _joint_pd_used(scenario: Scenario) -> bool:
    return scenario.robot.model == "dynamic" and not _law(scenario).joint_space


def _arm(scenario: Scenario) -> ct.InputOutputSystem:
    if scenario.robot.model == "dynamic":
        return dynamic_arm(scenario.arm, tau_max=scenario.robot.tau_max)
    command = "joint" if _law(scenario).joint_space else "cartesian"
    return kinematic_arm(scenario.arm, command=command)


def _velocity_signal(scenario: Scenario) -> str:
    return "vel" if scenario.identifier.velocity == "measured" else "u"


def _identifier(scenario: Scenario) -> ct.InputOutputSystem:
    entry = get_estimator(scenario.identifier.form)
    velocity = _velocity_signal(scenario)
    sys = as_system(
        entry.factory(
            scenario.identifier,
            z_ref=first_measurement(scenario),
            velocity_signal=velocity,
            name="identifier",
        )
    )
    _check_ports(
        f"estimator {entry.name!r}", sys, "identifier", {"xs", velocity}, set(entry.outputs)
    )
    return sys


def _sampled_identifier(scenario: Scenario, entry: Estimator) -> ct.InputOutputSystem:
    # The estimator's own per-frame form, held to the ports its entry declares.
    velocity = _velocity_signal(scenario)
    sys = as_system(
        entry.frame(
            scenario.identifier,
            scenario.camera,
            z_ref=first_measurement(scenario),
            velocity_signal=velocity,
            name="identifier",
        )
    )
    ports = {"xm", velocity, "frame"}
    _check_ports(f"estimator {entry.name!r}", sys, "identifier", ports, set(entry.outputs))
    if sys.dt != scenario.camera.frame_period:
        raise ValueError(
            f"estimator {entry.name!r}: its per-frame block's period is {sys.dt!r} s, the "
            f"camera's frame period {scenario.camera.frame_period!r} s"
        )
    return sys


def _controller(scenario: Scenario) -> ct.InputOutputSystem:
    law = _law(scenario)
    model = scenario.robot.model
    missing = set(law.inputs[model]) - _kinds(loop_outputs(scenario))
    if missing:
        form = scenario.identifier.form
        estimates = sorted(missing & set(law.estimates))
        why = f" (identifier.form {form!r} does not put it out)" if estimates else ""
        raise ScenarioError(
            f"controller.law: {law.name!r} reads {', '.join(sorted(missing))}, which the "
            f"{model} loop does not provide{why}"
        )
    sys = as_system(law.factory(scenario))
    _check_ports(
        f"law {law.name!r}", sys, "controller", set(law.inputs[model]), set(law.outputs[model])
    )
    return sys


def _check_ports(what, sys, name, inputs, outputs) -> None:
    # A registry entry declares its block's ports; hold the block to them.
    if sys.name != name:
        raise ValueError(f"{what}: its factory must name the system {name!r}, got {sys.name!r}")
    for kind, declared, labels_ in (
        ("reads", inputs, sys.input_labels),
        ("puts out", outputs, sys.output_labels),
    ):
        if _kinds(labels_) != declared:
            raise ValueError(
                f"{what}: its block {kind} {', '.join(sorted(_kinds(labels_)))}, "
                f"its entry declares {', '.join(sorted(declared))}"
            )


def _blocks(scenario: Scenario) -> list[tuple[str, Callable, Callable]]:
    """The loop's blocks in order: ``(name, build, values)``, one line each.

    ``build()`` makes the block; ``values()`` gives its ``(params, x0)``
    without building it, from the same functions as the factory.
    """
    sc, empty = scenario, ()
    est = get_estimator(sc.identifier.form)
    law = _law(sc)
    blocks = [
        (
            "reference",
            lambda: reference(sc.reference, sc.camera, arm=sc.arm),
            lambda: (reference_parameters(sc.reference, sc.camera, sc.arm), empty),
        ),
        (
            "camera",
            lambda: camera(sc.camera, sc.arm, noise_input=True),
            lambda: (camera_parameters(sc.camera), empty),
        ),
        (
            "identifier",
            lambda: _identifier(sc),
            lambda: est.values(sc.identifier, first_measurement(sc)),
        ),
        ("controller", lambda: _controller(sc), lambda: law.values(sc)),
    ]
    if _joint_pd_used(sc):
        blocks.append(
            (
                "joint_pd",
                lambda: joint_pd(sc.robot, sc.arm),
                lambda: (joint_pd_parameters(sc.robot), joint_pd_initial_state(sc.arm)),
            )
        )
    blocks.append(
        ("arm", lambda: _arm(sc), lambda: (empty, arm_initial_state(sc.arm, sc.robot.model)))
    )
    return blocks


_PLANT_JACOBIANS: dict[tuple, object] = {}
# Keyed by structure, which holds the law's name: a law registered again may
# command the arm otherwise.
on_change(lambda kind, name: forget(_PLANT_JACOBIANS, name))


def frame_substeps(scenario: Scenario) -> int:
    """RK4 sub-steps of a sampled loop's arm over one frame.

    ``[simulation] substeps`` if given; otherwise enough that a sub-step is at
    most ``visctrl.sampled.MAX_FRAME_SUBSTEP`` (1 ms) and that the arm's fastest mode at the start
    (CasADi's Jacobian of the arm with its joint loop) stays within the margin
    of RK4's stability bound that the compiled back end keeps.

    Parameters
    ----------
    scenario : Scenario
        A scenario with a sampled camera.

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 100.0})
    >>> frame_substeps(s)
    10
    """
    if scenario.simulation.substeps is not None:
        return scenario.simulation.substeps
    T = scenario.camera.frame_period
    need = held_substeps(T, "camera.frame_rate")
    key = scenario.structure()
    fn = _PLANT_JACOBIANS.get(key)
    if fn is None:
        fn = _PLANT_JACOBIANS[key] = plant_jacobian(block_of(_plant(scenario)))
    p, x0 = _sampled_arm_values(scenario)
    x0 = x0[:-2]  # not the end point of the frame before
    if x0.size:
        stiff, rate = mode_substeps(fn, T, x0, p)
        if stiff > need:
            # Counted before the frame map is built: every frame runs that many.
            frames = round(scenario.simulation.duration / T)
            advice = (
                f"the arm's fastest mode ({rate:.3g} 1/s) needs them; raise the frame "
                "rate or lower robot.kp and robot.kv"
            )
            what = "RK4 sub-steps a frame"
            need = check_count("camera.frame_rate", stiff, "max_frame_substeps", what, advice)
            total = frames * need
            what, advice = "RK4 steps in all", f"{frames} frames of {need}; {advice}"
            check_count("camera.frame_rate", total, "max_rk4_steps", what, advice)
    return max(1, need)


def _sampled_arm_values(sc: Scenario):
    p = joint_pd_parameters(sc.robot) if _joint_pd_used(sc) else ()
    x0 = [arm_initial_state(sc.arm, sc.robot.model)]
    if _joint_pd_used(sc):
        x0.insert(0, joint_pd_initial_state(sc.arm))
    end = kinematics_functions(sc.arm.link_lengths).position(sc.arm.q0)
    x0.append(np.asarray(end, dtype=float).ravel())
    return np.asarray(p, dtype=float), np.concatenate(x0)


def _sampled_blocks(scenario: Scenario) -> list[tuple[str, Callable, Callable]]:
    """The blocks of a sampled loop, as :func:`_blocks` gives a continuous loop's."""

    sc, empty = scenario, ()
    cam, T = sc.camera, sc.camera.frame_period
    est = get_estimator(sc.identifier.form)
    law = _law(sc)
    velocity = _velocity_signal(sc)
    delay = velocity_delay(cam, velocity)
    prior = sc.identifier.prior

    def identifier_values():
        z_ref = first_measurement(sc)
        if est.frame is not None:
            return est.frame_values(sc.identifier, cam, z_ref, velocity_signal=velocity)
        p, x0 = est.values(sc.identifier, z_ref)
        hold = np.zeros(sum(_size(s, 0) for s in est.outputs))
        hold[:2] = prior.real, prior.imag
        return p, np.concatenate([np.asarray(x0, dtype=float).ravel(), hold, np.zeros(2 * delay)])

    # The law's prediction over a late camera's frames, if asked for (none without latency).
    late = cam.latency_frames if sc.controller.latency_compensation else 0

    def controller():
        if law.frame is not None:
            sys = _sampled_controller(sc, law)
        else:
            sys = sd.sampled(_controller(sc), T, **sd.held_options(T))
        if not late:
            return sys
        return sd.compensated(block_of(sys), late).iosys(name=sys.name)

    def controller_values():
        if law.frame is not None:
            p, x0 = law.frame_values(sc)
        else:
            p, x0 = law.values(sc)
            n = len([s for s in law.outputs[sc.robot.model] for _ in range(_size(s, sc.arm.n))])
            x0 = np.concatenate([np.asarray(x0, dtype=float).ravel(), np.zeros(n)])
        line = np.zeros(2 * max(late - 1, 0))  # the velocities a late law predicts over
        return p, np.concatenate([np.asarray(x0, dtype=float).ravel(), line])

    def arm():
        return sd.sampled_plant(_plant(sc), sc.arm, T, substeps=frame_substeps(sc))

    return [
        (
            "reference",
            lambda: sd.sampled_reference(reference(sc.reference, sc.camera, arm=sc.arm), T),
            lambda: (reference_parameters(sc.reference, sc.camera, sc.arm), empty),
        ),
        ("camera", lambda: sd.sampled_camera(cam, sc.arm), lambda: sd.sampled_camera_values(cam)),
        ("identifier", lambda: sampled_estimator(sc), identifier_values),
        ("controller", controller, controller_values),
        ("arm", arm, lambda: _sampled_arm_values(sc)),
    ]


def sampled_estimator(scenario: Scenario) -> ct.NonlinearIOSystem:
    """The estimator block of a sampled scenario's loop: ``xm, vel, frame -> xi`` once a frame.

    The per-frame form of the estimator's registry entry where it has one
    (for the windowed forms the exact discrete identifier,
    :func:`visctrl.sampled_identifier`); any other estimator's continuous
    block with its inputs held over each frame, its velocity delayed with the
    frames, and its estimate held over lost frames (:func:`visctrl.discretise`).

    Examples
    --------
    >>> s = Scenario.paper().replace(camera={"frame_rate": 100.0}, identifier={"form": "rls"})
    >>> sampled_estimator(s).input_labels
    ['xm[0]', 'xm[1]', 'vel[0]', 'vel[1]', 'frame[0]']

    Parameters
    ----------
    scenario : Scenario
        A scenario with a sampled camera (``camera.frame_rate``).

    Returns
    -------
    control.NonlinearIOSystem
        A discrete-time system named ``identifier`` (``dt`` = the frame period).
    """

    sc, cam = scenario, scenario.camera
    if not cam.sampled:
        raise ValueError("scenario: camera.frame_rate is not set; use the continuous loop")
    entry = get_estimator(sc.identifier.form)
    if entry.frame is not None:
        return _sampled_identifier(sc, entry)
    velocity = _velocity_signal(sc)
    prior = sc.identifier.prior
    T = cam.frame_period
    sys = _identifier(sc)
    hold0 = np.zeros(sys.noutputs)
    hold0[:2] = prior.real, prior.imag  # the other estimates start at zero, held
    return sd.sampled(
        sys,
        T,
        delay={velocity: velocity_delay(cam, velocity)},
        **{**sd.held_options(T, prior), "hold0": hold0},
    )


def _sampled_controller(scenario: Scenario, law: Law) -> ct.InputOutputSystem:
    """The law's own per-frame form, held to the ports its entry declares."""
    sys = as_system(law.frame(scenario))
    model = scenario.robot.model
    inputs = {"xm" if s == "xs" else s for s in law.inputs[model]} | {"frame"}
    _check_ports(f"law {law.name!r}", sys, "controller", inputs, set(law.outputs[model]))
    if sys.dt != scenario.camera.frame_period:
        raise ValueError(
            f"law {law.name!r}: its per-frame block's period is {sys.dt!r} s, the camera's "
            f"frame period {scenario.camera.frame_period!r} s"
        )
    return sys


def _plant(scenario: Scenario) -> ct.InputOutputSystem:
    """The continuous arm of a sampled loop, with the joint PD where the law uses it."""
    if not _joint_pd_used(scenario):
        return _arm(scenario)

    n = scenario.arm.n
    outputs = labels("q", n) + labels("dq", n) + labels("vel", 2) + labels("tau", n)
    outputs += labels("dqd", n)
    plant = ct.interconnect(
        [joint_pd(scenario.robot, scenario.arm), _arm(scenario)],
        inplist=labels("u", 2),
        inputs=labels("u", 2),
        outlist=outputs,
        outputs=outputs,
        name="arm",
    )
    return fuse(plant)


def loop_outputs(scenario: Scenario) -> list[str]:
    """Signal names a loop for ``scenario`` puts out, in ``signals.csv`` order.

    Every signal that a block of the loop puts out: the law's from its
    registry entry.

    Parameters
    ----------
    scenario : Scenario
        The problem.

    Examples
    --------
    >>> loop_outputs(Scenario.paper())[-4:]
    ['vel[0]', 'vel[1]', 'q[0]', 'q[1]']
    """
    law = _law(scenario)
    estimates = get_estimator(scenario.identifier.form).outputs
    produced = {"xs", "xsd", "dxsd", *estimates, "vel", "q", *law.outputs[scenario.robot.model]}
    if scenario.robot.model == "dynamic":
        produced.add("dq")
    if _joint_pd_used(scenario):
        produced |= {"tau", "dqd"}
    if scenario.camera.sampled:
        produced |= {"xm", "frame"}
    n = scenario.arm.n
    return [name for s in _OUTPUT_ORDER if s in produced for name in labels(s, _size(s, n))]


def first_measurement(scenario: Scenario) -> np.ndarray:
    """``xs`` at the start, the estimator's ``z_ref``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its arm's ``q0`` and its camera.
    """
    f = kinematics_functions(scenario.arm.link_lengths).position(scenario.arm.q0)
    z = scenario.camera.xi * complex(f[0], f[1]) + scenario.camera.beta_value
    return np.array([z.real, z.imag])


def loop_values(scenario: Scenario) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Runtime parameters and initial state of each block of ``build_loop(scenario)``.

    The same values the factories give their blocks, without building them
    (the law's and the estimator's from their registry entries), keyed by
    system name in the loop's order: a compiled loop takes them as inputs, so
    one compiled loop serves a batch.

    Parameters
    ----------
    scenario : Scenario
        The problem.

    Examples
    --------
    >>> list(loop_values(Scenario.paper("dynamic")))
    ['reference', 'camera', 'identifier', 'controller', 'joint_pd', 'arm']
    """
    out = {}
    for name, _, values in _loop_blocks(scenario):
        p, x0 = values()
        out[name] = (
            np.asarray(p, dtype=float).reshape(-1),
            np.asarray(x0, dtype=float).reshape(-1),
        )
    return out


#: The loops' inputs: a disturbance or pixel noise on the measured point,
#: zero in a plain run (``input_output_response(loop, T, 0, x0)``).
LOOP_INPUTS = tuple(labels("noise", 2))


class Loop(HookedInterconnect):
    """A loop built by visctrl: an interconnect whose ``params=`` names are checked.

    ``input_output_response(loop, ..., params={"k1_O": 5})`` (a typo) is a
    :class:`ValueError` naming the key; inside a larger interconnect, which hands
    every sub-system all of its parameters, names from elsewhere are let through.
    A copy or an unpickled loop evaluates its own blocks.
    """

    def _params_given(self, params, caller):
        if params and not is_parameter_update(caller):
            check_param_names(params, self.name, tuple(self.params))


def _loop_blocks(scenario: Scenario):
    return _sampled_blocks(scenario) if scenario.camera.sampled else _blocks(scenario)


def loop_inputs(scenario: Scenario) -> tuple[str, ...]:
    """The loop's inputs: :data:`LOOP_INPUTS`, and ``drop[0]`` for a sampled camera.

    Parameters
    ----------
    scenario : Scenario
        The problem.
    """
    if scenario.camera.sampled:
        return SAMPLED_INPUTS
    return LOOP_INPUTS


def _distinct_params(systems) -> None:
    """Refuse a parameter name that two of the loop's blocks have.

    python-control sets a loop's parameters by name: two blocks with one name
    would take one value (a registered law's ``t0`` would move the
    identifier's window), while the compiled back end, which names them by
    block, would not.
    """
    owner: dict[str, str] = {}
    for system in systems:
        for key in system.params:
            if key in owner and owner[key] != system.name:
                raise ScenarioError(
                    f"params: {key!r} is a parameter of both {owner[key]!r} and "
                    f"{system.name!r}, which python-control would set to one value: "
                    "give the registered block's parameter a name of its own"
                )
            owner.setdefault(key, system.name)


def _values_agree(scenario: Scenario, blocks, systems) -> None:
    """Refuse a registered entry whose ``values`` (or ``frame_values``) differ from its block.

    python-control runs each block's own parameters and initial state; the
    compiled back end, whose loop serves every scenario of a structure, sets
    them from the entry's ``values(scenario)``.  Where the two disagree the
    back ends would run two different loops.
    """
    for (name, _, values), system in zip(blocks, systems, strict=True):
        if name not in ("identifier", "controller"):
            continue  # visctrl's own blocks and values are one definition
        block = block_of(system)
        p, x0 = (np.asarray(v, dtype=float).ravel() for v in values())
        what = (
            f"identifier.form {scenario.identifier.form!r}"
            if name == "identifier"
            else f"controller.law {scenario.controller.law!r}"
        )
        for label, got, own in (("parameters", p, block.p_values), ("initial state", x0, block.x0)):
            if got.shape != own.shape or not np.allclose(got, own, rtol=1e-12, atol=1e-300):
                raise ScenarioError(
                    f"{what}: its registered values give {got.size} {label} "
                    f"{np.array2string(got, threshold=6, precision=6)} where its block has "
                    f"{own.size} {np.array2string(own, threshold=6, precision=6)}; they must "
                    "agree (the compiled back end runs the values, python-control the block)"
                )


def _interconnect(scenario: Scenario, name: str) -> ct.InterconnectedSystem:
    blocks = _loop_blocks(scenario)
    systems = [build() for _, build, _ in blocks]
    _distinct_params(systems)
    _values_agree(scenario, blocks, systems)
    outputs = loop_outputs(scenario)
    inputs = list(loop_inputs(scenario))
    loop = ct.interconnect(
        systems, inplist=inputs, inputs=inputs, outlist=outputs, outputs=outputs, name=name
    )
    # interconnect() resolves the signal names and builds the system; the
    # subclass only adds the check of parameter names.
    return Loop.adopt(loop)


def kinematic_loop(scenario: Scenario | str | os.PathLike | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the kinematic arm: reference, camera, arm, identifier, controller.

    The controller is the block of the law's registry entry; a joint-space
    law drives the arm's joint velocity directly.

    Parameters
    ----------
    scenario : Scenario or path, optional
        The problem, or its TOML file (default: the paper's kinematic case).

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``noise[0..1]`` (px, added to the measured point; zero for a
        plain run); outputs those of ``visctrl.loops.loop_outputs(scenario)``.

    Examples
    --------
    >>> loop = kinematic_loop()
    >>> [s.name for s in loop.syslist]
    ['reference', 'camera', 'identifier', 'controller', 'arm']
    """
    scenario = Scenario.paper("kinematic") if scenario is None else as_scenario(scenario)
    scenario = scenario.replace(robot={"model": "kinematic"})
    return _interconnect(scenario, "kinematic_loop")


def dynamic_loop(scenario: Scenario | str | os.PathLike | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the rigid-body arm, under the joint PD (or a joint-space law's torque).

    Parameters
    ----------
    scenario : Scenario or path, optional
        The problem, or its TOML file (default: the paper's dynamic case).

    Examples
    --------
    >>> loop = dynamic_loop()
    >>> loop.nstates
    15
    """
    scenario = Scenario.paper("dynamic") if scenario is None else as_scenario(scenario)
    scenario = scenario.replace(robot={"model": "dynamic"})
    return _interconnect(scenario, "dynamic_loop")


def build_loop(scenario: Scenario) -> ct.InterconnectedSystem:
    """The loop of ``scenario.robot.model``: :func:`kinematic_loop` or :func:`dynamic_loop`.

    Parameters
    ----------
    scenario : Scenario
        The problem.

    Returns
    -------
    control.InterconnectedSystem
    """
    if scenario.robot.model == "dynamic":
        return dynamic_loop(scenario)
    return kinematic_loop(scenario)
