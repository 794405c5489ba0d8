"""Result folders and the files written into them."""

from .folders import *  # noqa: F403
from .results import *  # noqa: F403
from .writers import *  # noqa: F403
