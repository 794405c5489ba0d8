"""Per-frame objects for a robot's own control loop."""

from .objects import *  # noqa: F403
