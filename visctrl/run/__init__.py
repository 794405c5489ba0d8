"""Running a loop: simulate, piece by piece, the metrics, batches."""

from .batch import *  # noqa: F403
from .metrics import *  # noqa: F403
from .piecewise import *  # noqa: F403
from .simulation import *  # noqa: F403
