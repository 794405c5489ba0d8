"""The table of laws and estimators: what each part of visctrl needs to build one."""

from .entries import *  # noqa: F403
