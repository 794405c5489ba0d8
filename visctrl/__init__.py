"""visctrl: uncalibrated fixed-camera visual servoing of planar arms, for python-control.

The names below are imported when first used, so that ``import visctrl`` (and
the command line's ``--help``) does not wait for python-control and CasADi.
"""

from __future__ import annotations

import importlib
import sys
import types

__version__ = "0.2.0"

# name -> module that defines it
_NAMES = {
    # problem description
    "Scenario": "scenario",
    "CameraSpec": "scenario",
    "CameraJump": "scenario",
    "ArmSpec": "scenario",
    "ReferenceSpec": "scenario",
    "ControllerSpec": "scenario",
    "IdentifierSpec": "scenario",
    "RobotSpec": "scenario",
    "SimulationSpec": "scenario",
    "ScenarioError": "scenario",
    "load_scenario": "scenario",
    # blocks
    "Block": "block",
    "BlockSystem": "block",
    "SimulationError": "block",
    "initial_state": "block",
    "camera": "camera",
    "kinematic_arm": "arm",
    "dynamic_arm": "arm",
    "reference": "reference",
    "algebraic_identifier": "identifier",
    "alpha_theta": "identifier",
    "xi_from_alpha_theta": "identifier",
    "estimator": "estimators",
    "least_squares_estimator": "estimators",
    "gradient_estimator": "estimators",
    "rls_estimator": "estimators",
    "pi_controller": "controllers",
    "calibrated_pi_controller": "controllers",
    "nominal_pi_controller": "controllers",
    "transpose_jacobian_controller": "controllers",
    "joint_pd": "controllers",
    # laws and estimators
    "register_law": "registry",
    "register_estimator": "registry",
    "unregister_law": "registry",
    "unregister_estimator": "registry",
    "get_law": "registry",
    "get_estimator": "registry",
    # loops and back ends
    "discretise": "sampled",
    "sampled_camera": "sampled",
    "sampled_identifier": "sampled",
    "sampled_estimator": "loops",
    "kinematic_loop": "loops",
    "dynamic_loop": "loops",
    "build_loop": "loops",
    "fuse": "fuse",
    "FusedSystem": "fuse",
    "compile": "compiled",
    "CompiledLoop": "compiled",
    "AlgebraicLoopError": "fusion",
    "run_batch": "batch",
    "BatchRun": "batch",
    # per-frame objects for a robot's control loop
    "AlgebraicIdentifier": "realtime",
    "LeastSquares": "realtime",
    "GradientEstimator": "realtime",
    "RLSEstimator": "realtime",
    "PILaw": "realtime",
    # running
    "simulate": "simulate",
    "simulate_loop": "simulate",
    "auto_method": "simulate",
    "Result": "results",
    "ResultFolderError": "results",
    "load_result": "results",
    "compute_metrics": "metrics",
    # tuning
    "tune": "tune",
    "TuneProblem": "tune",
    "TuneOptions": "tune",
    "TuneResult": "tune",
    "TuneError": "tune",
    "GainTuner": "tune",
    "theta_cameras": "tune",
    "random_cameras": "tune",
    "tracking_error": "metrics",
    # the noise study
    "noise_study": "noise",
    "NoiseStudy": "noise",
    "crlb": "noise",
    # reachable as attributes, not exported: the loops' internals
    "block_of": "block",
    "loop_values": "loops",
    "loop_outputs": "loops",
    "switch_times_of": "simulate",
    "compiled_for": "batch",
    "scenario_vectors": "batch",
}

_INTERNAL = {"block_of", "loop_values", "loop_outputs", "switch_times_of", "compiled_for"}
_INTERNAL |= {"scenario_vectors"}

# ``compile`` is visctrl.compile, but not exported: ``from visctrl import *``
# would shadow the builtin.
__all__ = sorted(n for n in _NAMES if n not in _INTERNAL and n != "compile")


class _Package(types.ModuleType):
    # The import system binds each submodule on its package as it loads; where
    # a submodule has the name of a function it defines (camera, reference,
    # simulate, fuse), the function stays the package's attribute, as it was
    # when this module imported everything.
    def __setattr__(self, name, value):
        if isinstance(value, types.ModuleType) and _NAMES.get(name) == name:
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name: str):
    module = _NAMES.get(name)
    if module is None:
        # A submodule (visctrl.batch, visctrl.plots, ...), imported on first use.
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
    return sorted(set(globals()) | set(_NAMES))
