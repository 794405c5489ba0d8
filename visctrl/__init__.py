"""visctrl: uncalibrated fixed-camera visual servoing of planar arms, for python-control."""

from .arm import dynamic_arm, kinematic_arm
from .batch import BatchRun, compiled_for, run_batch, scenario_vectors
from .block import Block, BlockSystem, SimulationError, block_of, initial_state
from .camera import camera
from .compiled import AlgebraicLoopError, CompiledLoop, compile
from .controllers import (
    calibrated_pi_controller,
    joint_pd,
    nominal_pi_controller,
    pi_controller,
    transpose_jacobian_controller,
)
from .estimators import estimator, gradient_estimator, least_squares_estimator, rls_estimator
from .fuse import FusedSystem, fuse
from .identifier import algebraic_identifier, alpha_theta, xi_from_alpha_theta
from .loops import (
    build_loop,
    dynamic_loop,
    kinematic_loop,
    loop_outputs,
    loop_values,
    switch_times,
)
from .metrics import compute_metrics, tracking_error
from .reference import reference
from .registry import (
    get_estimator,
    get_law,
    register_estimator,
    register_law,
    unregister_estimator,
    unregister_law,
)
from .scenario import (
    ArmSpec,
    CameraSpec,
    ControllerSpec,
    IdentifierSpec,
    ReferenceSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    SimulationSpec,
    load_scenario,
)
from .simulate import Result, auto_method, simulate, simulate_loop

__all__ = [
    "FusedSystem",
    "fuse",
    "auto_method",
    "estimator",
    "gradient_estimator",
    "least_squares_estimator",
    "rls_estimator",
    "nominal_pi_controller",
    "transpose_jacobian_controller",
    "loop_values",
    "register_law",
    "register_estimator",
    "unregister_law",
    "unregister_estimator",
    "get_law",
    "get_estimator",
    "AlgebraicLoopError",
    "BatchRun",
    "CompiledLoop",
    "compile",
    "compiled_for",
    "run_batch",
    "scenario_vectors",
    "ArmSpec",
    "Block",
    "CameraSpec",
    "ControllerSpec",
    "IdentifierSpec",
    "BlockSystem",
    "ReferenceSpec",
    "Result",
    "RobotSpec",
    "Scenario",
    "ScenarioError",
    "SimulationError",
    "SimulationSpec",
    "algebraic_identifier",
    "alpha_theta",
    "block_of",
    "build_loop",
    "calibrated_pi_controller",
    "camera",
    "dynamic_arm",
    "dynamic_loop",
    "initial_state",
    "joint_pd",
    "kinematic_arm",
    "kinematic_loop",
    "loop_outputs",
    "pi_controller",
    "reference",
    "simulate",
    "simulate_loop",
    "compute_metrics",
    "tracking_error",
    "load_scenario",
    "switch_times",
    "xi_from_alpha_theta",
]

__version__ = "0.1.0"
