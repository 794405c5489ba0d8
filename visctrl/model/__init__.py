"""The arm's kinematics (numeric and CasADi) and the reference shapes."""

from .kinematics import *  # noqa: F403
from .shapes import *  # noqa: F403
