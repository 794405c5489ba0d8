"""visctrl: uncalibrated fixed-camera visual servoing of planar arms, for python-control.

The names below are imported when first used, so that ``import visctrl`` (and
the command line's ``--help``) does not wait for python-control and CasADi.
"""

from __future__ import annotations

import importlib

__version__ = "0.2.0"

# name -> module that defines it
_NAMES = {
    # errors
    "VisctrlError": "errors",
    "UsageError": "errors",
    "OutputError": "errors",
    "CacheError": "errors",
    "ClusterError": "errors",
    # problem description
    "Scenario": "scenario.spec",
    "CameraSpec": "scenario.camera",
    "CameraJump": "scenario.camera",
    "ArmSpec": "scenario.sections",
    "ReferenceSpec": "scenario.sections",
    "ControllerSpec": "scenario.sections",
    "IdentifierSpec": "scenario.sections",
    "RobotSpec": "scenario.sections",
    "SimulationSpec": "scenario.sections",
    "ScenarioError": "errors",
    "load_scenario": "scenario.files",
    # blocks
    "Block": "blocks.block",
    "BlockSystem": "blocks.block",
    "SimulationError": "errors",
    "initial_state": "blocks.block",
    "camera": "blocks.imaging",
    "kinematic_arm": "blocks.arm",
    "dynamic_arm": "blocks.arm",
    "reference": "blocks.references",
    "algebraic_identifier": "blocks.identifier",
    "alpha_theta": "blocks.identifier",
    "xi_from_alpha_theta": "blocks.identifier",
    "estimator": "blocks.estimators",
    "least_squares_estimator": "blocks.estimators",
    "gradient_estimator": "blocks.estimators",
    "rls_estimator": "blocks.estimators",
    "pi_controller": "blocks.controllers",
    "calibrated_pi_controller": "blocks.controllers",
    "nominal_pi_controller": "blocks.controllers",
    "transpose_jacobian_controller": "blocks.controllers",
    "joint_pd": "blocks.controllers",
    # laws and estimators
    "register_law": "registry.entries",
    "register_estimator": "registry.entries",
    "unregister_law": "registry.entries",
    "unregister_estimator": "registry.entries",
    "get_law": "registry.entries",
    "get_estimator": "registry.entries",
    # loops and back ends
    "discretise": "sampled.held",
    "compensated": "sampled.latency",
    "sampled_camera": "sampled.camera",
    "sampled_plant": "sampled.held",
    "plant_substeps": "sampled.held",
    "sampled_reference": "sampled.held",
    "sampled_identifier": "sampled.identifier",
    "reset_false_alarm_rate": "sampled.identifier",
    "sampled_estimator": "loops",
    "kinematic_loop": "loops",
    "dynamic_loop": "loops",
    "build_loop": "loops",
    "fuse": "backends.fused",
    "FusedSystem": "backends.fused",
    "compile": "backends.compiled",
    "CompiledLoop": "backends.compiled",
    "AlgebraicLoopError": "errors",
    "run_batch": "run.batch",
    "BatchRun": "run.batch",
    # per-frame objects for a robot's control loop
    "AlgebraicIdentifier": "realtime.objects",
    "LeastSquares": "realtime.objects",
    "GradientEstimator": "realtime.objects",
    "RLSEstimator": "realtime.objects",
    "PILaw": "realtime.objects",
    "FrameEstimator": "realtime.base",
    "image_point": "realtime.image",
    "ScreenReference": "realtime.reference",
    "JointPD": "realtime.joint",
    "kinematics_functions": "model.kinematics",
    "KinematicsFunctions": "model.kinematics",
    "FrameLaw": "realtime.base",
    "FrameServo": "realtime.servo",
    "for_estimator": "realtime.objects",
    "for_law": "realtime.objects",
    # running
    "simulate": "run.simulation",
    "simulate_loop": "run.simulation",
    "auto_method": "run.simulation",
    "Result": "result",
    "MujocoSpec": "mujoco.scene",
    "MujocoResult": "mujoco.loop",
    "ResultFolderError": "errors",
    "load_result": "io.results",
    "compute_metrics": "run.metrics",
    # tuning
    "tune": "tuning.tuner",
    "TuneProblem": "tuning.problem",
    "TuneOptions": "tuning.options",
    "TuneResult": "tuning.options",
    "RangeTuneResult": "tuning.exchange",
    "TuneError": "errors",
    "SolverError": "errors",
    "GainTuner": "tuning.tuner",
    "theta_cameras": "tuning.cases",
    "theta_range": "tuning.cases",
    "CameraRange": "tuning.cases",
    "random_cameras": "tuning.cases",
    "random_starts": "tuning.cases",
    "tracking_error": "run.metrics",
    # the noise study
    "noise_study": "studies.noise",
    "NoiseStudy": "studies.noise",
    "crlb": "studies.noise",
    # reachable as attributes, not exported: the loops' internals
    "block_of": "blocks.block",
    "loop_values": "loops",
    "loop_outputs": "loops",
    "switch_times_of": "run.piecewise",
    "compiled_for": "run.batch",
    "scenario_vectors": "run.batch",
}

_INTERNAL = {"block_of", "loop_values", "loop_outputs", "switch_times_of", "compiled_for"}
_INTERNAL |= {"scenario_vectors"}

# ``compile`` is visctrl.compile, but not exported: ``from visctrl import *``
# would shadow the builtin.
__all__ = sorted(n for n in _NAMES if n not in _INTERNAL and n != "compile")


def __getattr__(name: str):
    module = _NAMES.get(name)
    if module is None:
        # A subpackage (visctrl.run, visctrl.plots, ...), imported on first use.
        try:
            return importlib.import_module(f"visctrl.{name}")
        except ModuleNotFoundError as err:
            if err.name != f"visctrl.{name}":
                raise
            raise AttributeError(f"module 'visctrl' has no attribute {name!r}") from None
    value = getattr(importlib.import_module(f"visctrl.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    # The module's own imports (annotations, importlib) are not the package's.
    return sorted(n for n in set(globals()) | set(_NAMES) if n not in ("annotations", "importlib"))
