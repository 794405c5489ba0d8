"""The paper's closed loops, wired by signal name with :func:`control.interconnect`."""

from __future__ import annotations

from collections.abc import Callable

import control as ct
import numpy as np

from .arm import arm_initial_state, dynamic_arm, kinematic_arm
from .block import _from_interconnect, check_param_names
from .camera import camera, camera_parameters
from .controllers import joint_pd, joint_pd_initial_state, joint_pd_parameters
from .kinematics import kinematics_functions
from .reference import reference, reference_parameters
from .registry import Law, get_estimator, get_law
from .scenario import Scenario
from .signals import labels

__all__ = [
    "Loop",
    "kinematic_loop",
    "dynamic_loop",
    "build_loop",
    "loop_outputs",
    "loop_values",
    "first_measurement",
]

# The order of the signals in a loop's outputs (and in signals.csv).
_OUTPUT_ORDER = ("xs", "xsd", "dxsd", "xi", "u", "vel", "q", "dq", "tau", "dqd")


def _size(signal: str, n: int) -> int:
    return n if signal in ("q", "dq", "dqd", "tau") else 2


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
    sys = entry.factory(
        scenario.identifier,
        z_ref=first_measurement(scenario),
        velocity_signal=velocity,
        name="identifier",
    )
    _check_ports(f"estimator {entry.name!r}", sys, "identifier", {"xs", velocity}, {"xi"})
    return sys


def _controller(scenario: Scenario) -> ct.InputOutputSystem:
    law = _law(scenario)
    model = scenario.robot.model
    missing = set(law.inputs[model]) - _kinds(loop_outputs(scenario))
    if missing:
        raise ValueError(
            f"law {law.name!r}: reads {', '.join(sorted(missing))}, which the {model} loop "
            f"does not provide"
        )
    sys = law.factory(scenario)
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
            lambda: reference(sc.reference, sc.camera),
            lambda: (reference_parameters(sc.reference, sc.camera), empty),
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


def loop_outputs(scenario: Scenario) -> list[str]:
    """Signal names a loop for ``scenario`` puts out, in ``signals.csv`` order.

    Every signal that a block of the loop puts out: the law's from its
    registry entry.

    Examples
    --------
    >>> loop_outputs(Scenario.paper())[-4:]
    ['vel[0]', 'vel[1]', 'q[0]', 'q[1]']
    """
    law = _law(scenario)
    produced = {"xs", "xsd", "dxsd", "xi", "vel", "q", *law.outputs[scenario.robot.model]}
    if scenario.robot.model == "dynamic":
        produced.add("dq")
    if _joint_pd_used(scenario):
        produced |= {"tau", "dqd"}
    n = scenario.arm.n
    return [name for s in _OUTPUT_ORDER if s in produced for name in labels(s, _size(s, n))]


def first_measurement(scenario: Scenario) -> np.ndarray:
    """``xs`` at the start, the estimator's ``z_ref``."""
    f = kinematics_functions(scenario.arm.link_lengths).position(scenario.arm.q0)
    z = scenario.camera.xi * complex(f[0], f[1]) + scenario.camera.beta_value
    return np.array([z.real, z.imag])


def loop_values(scenario: Scenario) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Runtime parameters and initial state of each block of ``build_loop(scenario)``.

    The same values the factories give their blocks, without building them
    (the law's and the estimator's from their registry entries), keyed by
    system name in the loop's order: a compiled loop takes them as inputs, so
    one compiled loop serves a batch.

    Examples
    --------
    >>> list(loop_values(Scenario.paper("dynamic")))
    ['reference', 'camera', 'identifier', 'controller', 'joint_pd', 'arm']
    """
    out = {}
    for name, _, values in _blocks(scenario):
        p, x0 = values()
        out[name] = (
            np.asarray(p, dtype=float).reshape(-1),
            np.asarray(x0, dtype=float).reshape(-1),
        )
    return out


#: The loops' inputs: a disturbance or pixel noise on the measured point,
#: zero in a plain run (``input_output_response(loop, T, 0, x0)``).
LOOP_INPUTS = tuple(labels("noise", 2))


class Loop(ct.InterconnectedSystem):
    """A loop built by visctrl: an interconnect whose ``params=`` names are checked.

    ``input_output_response(loop, ..., params={"k1_O": 5})`` (a typo) is a
    :class:`ValueError` naming the key; inside a larger interconnect, which hands
    every sub-system all of its parameters, names from elsewhere are let through.
    """

    def _update_params(self, params):
        if params and not _from_interconnect():
            check_param_names(params, self.name, tuple(self.params))
        super()._update_params(params)


def _interconnect(scenario: Scenario, name: str) -> ct.InterconnectedSystem:
    systems = [build() for _, build, _ in _blocks(scenario)]
    outputs = loop_outputs(scenario)
    inputs = list(LOOP_INPUTS)
    loop = ct.interconnect(
        systems, inplist=inputs, inputs=inputs, outlist=outputs, outputs=outputs, name=name
    )
    # interconnect() resolves the signal names and builds the system; the
    # subclass only adds the check of parameter names.
    loop.__class__ = Loop
    return loop


def kinematic_loop(scenario: Scenario | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the kinematic arm: reference, camera, arm, identifier, controller.

    The controller is the block of the law's registry entry; a joint-space
    law drives the arm's joint velocity directly.

    Parameters
    ----------
    scenario : Scenario, optional
        The problem (default: the paper's kinematic case).

    Returns
    -------
    control.InterconnectedSystem
        Inputs ``noise[0..1]`` (px, added to the measured point; zero for a
        plain run); outputs :func:`loop_outputs`.

    Examples
    --------
    >>> loop = kinematic_loop()
    >>> [s.name for s in loop.syslist]
    ['reference', 'camera', 'identifier', 'controller', 'arm']
    """
    scenario = Scenario.paper("kinematic") if scenario is None else scenario
    scenario = scenario.replace(robot={"model": "kinematic"})
    return _interconnect(scenario, "kinematic_loop")


def dynamic_loop(scenario: Scenario | None = None) -> ct.InterconnectedSystem:
    """Closed loop on the rigid-body arm, under the joint PD (or a joint-space law's torque).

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
    return _interconnect(scenario, "dynamic_loop")


def build_loop(scenario: Scenario) -> ct.InterconnectedSystem:
    """The loop of ``scenario.robot.model``."""
    if scenario.robot.model == "dynamic":
        return dynamic_loop(scenario)
    return kinematic_loop(scenario)
