"""Studies over many runs: sweeps (on Dask), comparisons, the noise study."""

from .cluster import *  # noqa: F403
from .compare import *  # noqa: F403
from .noise import *  # noqa: F403
from .sweep import *  # noqa: F403
