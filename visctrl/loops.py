"""The paper's closed loops, wired by signal name with :func:`control.interconnect`."""

from __future__ import annotations

import control as ct
import numpy as np

from .arm import dynamic_arm, kinematic_arm
from .camera import camera, camera_parameters
from .controllers import (
    calibrated_pi_controller,
    joint_pd,
    joint_pd_parameters,
    nominal_pi_controller,
    pi_controller,
    pi_parameters,
    transpose_jacobian_controller,
    transpose_parameters,
)
from .estimators import estimator, estimator_initial_state, estimator_parameters
from .kinematics import kinematics_functions
from .reference import reference, reference_parameters
from .scenario import Scenario
from .signals import labels

__all__ = [
    "kinematic_loop",
    "dynamic_loop",
    "build_loop",
    "switch_times",
    "loop_outputs",
    "loop_values",
    "first_measurement",
]


def _joint_pd_used(scenario: Scenario) -> bool:
    return scenario.robot.model == "dynamic" and scenario.controller.law != "transpose-jacobian"


def loop_outputs(scenario: Scenario) -> list[str]:
    """Signal names a loop for ``scenario`` puts out, in ``signals.csv`` order."""
    n = scenario.arm.n
    transpose = scenario.controller.law == "transpose-jacobian"
    out = labels("xs", 2) + labels("xsd", 2) + labels("dxsd", 2) + labels("xi", 2)
    if not transpose:
        out += labels("u", 2)
    out += labels("vel", 2) + labels("q", n)
    if scenario.robot.model == "dynamic":
        out += labels("dq", n) + labels("tau", n)
    if _joint_pd_used(scenario) or (transpose and scenario.robot.model == "kinematic"):
        out += labels("dqd", n)
    return out


def first_measurement(scenario: Scenario) -> np.ndarray:
    """``xs`` at the start, the estimator's ``z_ref``."""
    f = kinematics_functions(scenario.arm.link_lengths).position(scenario.arm.q0)
    z = scenario.camera.xi * complex(f[0], f[1]) + scenario.camera.beta_value
    return np.array([z.real, z.imag])


def _controller_values(scenario: Scenario) -> np.ndarray:
    c, prior = scenario.controller, scenario.identifier.prior
    if c.law == "transpose-jacobian":
        return np.asarray(transpose_parameters(c, prior, scenario.robot.model))
    xi = {"calibrated-pi": scenario.camera.xi, "nominal-pi": prior}.get(c.law)
    return np.asarray(pi_parameters(c, xi))


def loop_values(scenario: Scenario) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Runtime parameters and initial state of each block of ``build_loop(scenario)``.

    The same values the factories give their blocks, without building them: a
    compiled loop takes them as inputs, so one compiled loop serves a batch.
    """
    arm, empty = scenario.arm, np.zeros(0)
    stateless = scenario.controller.law == "transpose-jacobian"
    values = {
        "reference": (reference_parameters(scenario.reference, scenario.camera), empty),
        "camera": (camera_parameters(scenario.camera), empty),
        "identifier": (
            estimator_parameters(scenario.identifier, first_measurement(scenario)),
            estimator_initial_state(scenario.identifier),
        ),
        "controller": (_controller_values(scenario), empty if stateless else np.zeros(2)),
    }
    if _joint_pd_used(scenario):
        values["joint_pd"] = (joint_pd_parameters(scenario.robot), np.asarray(arm.q0))
    if scenario.robot.model == "dynamic":
        values["arm"] = (empty, np.concatenate([arm.q0, arm.dq0]))
    else:
        values["arm"] = (empty, np.asarray(arm.q0))
    return {
        k: (np.asarray(p, dtype=float), np.asarray(x, dtype=float)) for k, (p, x) in values.items()
    }


def controller(scenario: Scenario) -> ct.NonlinearIOSystem:
    """The controller block of ``scenario.controller.law``."""
    c, prior = scenario.controller, scenario.identifier.prior
    if c.law == "calibrated-pi":
        return calibrated_pi_controller(scenario.camera.xi, c)
    if c.law == "nominal-pi":
        return nominal_pi_controller(prior, c)
    if c.law == "transpose-jacobian":
        return transpose_jacobian_controller(prior, c, scenario.arm, model=scenario.robot.model)
    return pi_controller(c)


def _common(scenario: Scenario) -> list[ct.NonlinearIOSystem]:
    cam = camera(scenario.camera, scenario.arm)
    xs0 = first_measurement(scenario)
    velocity = "vel" if scenario.identifier.velocity == "measured" else "u"
    ident = estimator(scenario.identifier, z_ref=xs0, velocity_signal=velocity)
    return [reference(scenario.reference, scenario.camera), cam, ident, controller(scenario)]


def kinematic_loop(scenario: Scenario | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the kinematic arm: reference, camera, arm, identifier, controller.

    Parameters
    ----------
    scenario : Scenario, optional
        The problem (default: the paper's kinematic case).

    Returns
    -------
    control.InterconnectedSystem
        No inputs; outputs :func:`loop_outputs`.

    Examples
    --------
    >>> loop = kinematic_loop()
    >>> [s.name for s in loop.syslist]
    ['reference', 'camera', 'identifier', 'controller', 'arm']
    """
    scenario = Scenario.paper("kinematic") if scenario is None else scenario
    scenario = scenario.replace(robot={"model": "kinematic"})
    command = "joint" if scenario.controller.law == "transpose-jacobian" else "cartesian"
    systems = _common(scenario) + [kinematic_arm(scenario.arm, command=command)]
    outputs = loop_outputs(scenario)
    return ct.interconnect(
        systems, inplist=[], outlist=outputs, outputs=outputs, name="kinematic_loop"
    )


def dynamic_loop(scenario: Scenario | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the rigid-body arm, under the joint PD (or the transpose law's torque).

    Parameters
    ----------
    scenario : Scenario, optional
        The problem (default: the paper's dynamic case).

    Examples
    --------
    >>> loop = dynamic_loop()
    >>> loop.nstates
    15
    """
    scenario = Scenario.paper("dynamic") if scenario is None else scenario
    scenario = scenario.replace(robot={"model": "dynamic"})
    systems = _common(scenario)
    if _joint_pd_used(scenario):
        systems.append(joint_pd(scenario.robot, scenario.arm))
    systems.append(dynamic_arm(scenario.arm))
    outputs = loop_outputs(scenario)
    return ct.interconnect(
        systems, inplist=[], outlist=outputs, outputs=outputs, name="dynamic_loop"
    )


def build_loop(scenario: Scenario) -> ct.InterconnectedSystem:
    """The loop of ``scenario.robot.model``."""
    if scenario.robot.model == "dynamic":
        return dynamic_loop(scenario)
    return kinematic_loop(scenario)


def switch_times(loop: ct.InterconnectedSystem) -> list[float]:
    """Sorted times at which any visctrl block of ``loop`` switches law.

    Systems that are not visctrl blocks declare no switches.
    """
    blocks = [getattr(sys, "visctrl_block", None) for sys in loop.syslist]
    return sorted({s for b in blocks if b is not None for s in b.switch_times})
