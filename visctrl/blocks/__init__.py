"""The blocks of the visual flow as python-control systems, one CasADi definition each."""

from .arm import *  # noqa: F403
from .block import *  # noqa: F403
from .builtins import *  # noqa: F403
from .controllers import *  # noqa: F403
from .estimators import *  # noqa: F403
from .identifier import *  # noqa: F403
from .imaging import *  # noqa: F403
from .references import *  # noqa: F403
