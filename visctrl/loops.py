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
    pi_controller,
    pi_parameters,
)
from .identifier import algebraic_identifier, identifier_initial_state, identifier_parameters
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


def loop_outputs(scenario: Scenario) -> list[str]:
    """Signal names a loop for ``scenario`` puts out, in ``signals.csv`` order."""
    n = scenario.arm.n
    out = labels("xs", 2) + labels("xsd", 2) + labels("dxsd", 2) + labels("xi", 2)
    out += labels("u", 2) + labels("vel", 2) + labels("q", n)
    if scenario.robot.model == "dynamic":
        out += labels("dq", n) + labels("tau", n) + labels("dqd", n)
    return out


def first_measurement(scenario: Scenario) -> np.ndarray:
    """``xs`` at the start, the identifier's ``z_ref``."""
    f = kinematics_functions(scenario.arm.link_lengths).position(scenario.arm.q0)
    z = scenario.camera.xi * complex(f[0], f[1]) + scenario.camera.beta_value
    return np.array([z.real, z.imag])


def loop_values(scenario: Scenario) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Runtime parameters and initial state of each block of ``build_loop(scenario)``.

    The same values the factories give their blocks, without building them: a
    compiled loop takes them as inputs, so one compiled loop serves a batch.
    """
    arm, empty = scenario.arm, np.zeros(0)
    xi = scenario.camera.xi if scenario.controller.law == "calibrated-pi" else None
    values = {
        "reference": (reference_parameters(scenario.reference, scenario.camera), empty),
        "camera": (camera_parameters(scenario.camera), empty),
        "identifier": (
            identifier_parameters(scenario.identifier, first_measurement(scenario)),
            identifier_initial_state(scenario.identifier),
        ),
        "controller": (pi_parameters(scenario.controller, xi), np.zeros(2)),
    }
    if scenario.robot.model == "dynamic":
        values["joint_pd"] = (joint_pd_parameters(scenario.robot), np.asarray(arm.q0))
        values["arm"] = (empty, np.concatenate([arm.q0, arm.dq0]))
    else:
        values["arm"] = (empty, np.asarray(arm.q0))
    return {
        k: (np.asarray(p, dtype=float), np.asarray(x, dtype=float)) for k, (p, x) in values.items()
    }


def _common(scenario: Scenario) -> list[ct.NonlinearIOSystem]:
    cam = camera(scenario.camera, scenario.arm)
    xs0 = first_measurement(scenario)
    velocity = "vel" if scenario.identifier.velocity == "measured" else "u"
    ident = algebraic_identifier(scenario.identifier, z_ref=xs0, velocity_signal=velocity)
    if scenario.controller.law == "calibrated-pi":
        ctrl = calibrated_pi_controller(scenario.camera.xi, scenario.controller)
    else:
        ctrl = pi_controller(scenario.controller)
    return [reference(scenario.reference, scenario.camera), cam, ident, ctrl]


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
    systems = _common(scenario) + [kinematic_arm(scenario.arm)]
    outputs = loop_outputs(scenario.replace(robot={"model": "kinematic"}))
    return ct.interconnect(
        systems, inplist=[], outlist=outputs, outputs=outputs, name="kinematic_loop"
    )


def dynamic_loop(scenario: Scenario | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the rigid-body arm under the resolved-rate joint PD.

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
    systems = _common(scenario) + [
        joint_pd(scenario.robot, scenario.arm),
        dynamic_arm(scenario.arm),
    ]
    outputs = loop_outputs(scenario.replace(robot={"model": "dynamic"}))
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
