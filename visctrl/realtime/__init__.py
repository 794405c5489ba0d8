"""Per-frame objects for a robot's own control loop: the contract, and any registered entry's."""

from .base import *  # noqa: F403
from .image import *  # noqa: F403
from .joint import *  # noqa: F403
from .objects import *  # noqa: F403
from .reference import *  # noqa: F403
from .servo import *  # noqa: F403
