"""The problem's description: limits, sections, the Scenario and its TOML files."""

from .spec import *  # noqa: F403
