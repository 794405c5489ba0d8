"""The arm's kinematics and dynamics (numeric and CasADi) and the reference shapes."""

from .dynamics import *  # noqa: F403
from .kinematics import *  # noqa: F403
from .shapes import *  # noqa: F403
