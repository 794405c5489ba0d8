"""Back ends: the fused system, the compiled loop, and their compile cache."""

from .blas import *  # noqa: F403
from .compiled import *  # noqa: F403
from .fused import *  # noqa: F403
from .jit import *  # noqa: F403
from .symbolic import *  # noqa: F403
