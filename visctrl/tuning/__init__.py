"""Gain tuning with CasADi and IPOPT."""

from .tuner import *  # noqa: F403
