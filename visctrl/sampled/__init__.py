"""The camera sampled at its frame rate: discretisation, sampled camera and identifier."""

from .frames import *  # noqa: F403
