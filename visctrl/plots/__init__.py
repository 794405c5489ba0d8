"""Figures."""

from .figures import *  # noqa: F403
