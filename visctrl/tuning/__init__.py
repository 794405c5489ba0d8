"""Gain tuning with CasADi and IPOPT (``docs/tuning.md``).

One concept a module: the request (:mod:`.problem`), its cases
(:mod:`.cases`), the solver's settings and its result (:mod:`.options`), the
rollout and its sensitivities (:mod:`.rollout`), the NLP (:mod:`.nlp`),
IPOPT's rounds (:mod:`.rounds`), the full-resolution check (:mod:`.check`),
the exchange method over a camera range (:mod:`.exchange`), the baselines
(:mod:`.baselines`), the tuner that joins them (:mod:`.tuner`) and what a
tuning writes (:mod:`.report`).
"""

from .cases import CameraRange, random_cameras, random_starts, theta_cameras, theta_range
from .check import PEAK_KEYS
from .exchange import RangeTuneResult
from .options import TuneOptions, TuneResult
from .problem import (
    DEFAULT_TAU_MAX,
    IMAGE_AXIS_GAINS,
    LIMIT_KINDS,
    OBJECTIVES,
    ROBOT_GAINS,
    TuneProblem,
    default_limits,
    known_gains,
)
from .report import scenario_toml, tune_report, write_tune
from .rollout import tuning_grid
from .tuner import GainTuner, tune

__all__ = [
    "TuneProblem",
    "TuneOptions",
    "TuneResult",
    "RangeTuneResult",
    "GainTuner",
    "tune",
    "theta_cameras",
    "theta_range",
    "CameraRange",
    "random_cameras",
    "random_starts",
    "default_limits",
    "known_gains",
    "tuning_grid",
    "write_tune",
    "tune_report",
    "scenario_toml",
    "OBJECTIVES",
    "LIMIT_KINDS",
    "PEAK_KEYS",
    "ROBOT_GAINS",
    "IMAGE_AXIS_GAINS",
    "DEFAULT_TAU_MAX",
]
