"""The command line."""

from .app import *  # noqa: F403
