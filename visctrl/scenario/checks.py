"""Checks of a scenario's values, shared by its sections.

Each check returns the value it was given, as the section keeps it (a float,
a tuple), or raises a :class:`ScenarioError` whose one-line message starts
with the offending key (``camera.depth: ...``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import ScenarioError
from ..errors import brief as _brief
from .bounds import check_count, limit_hint, limits

__all__ = ["check_vector", "is_number", "spec_arg"]


def _number(key: str, value: Any) -> float:
    if type(value) is float and math.isfinite(value):
        return value  # the common case first: a scenario is checked per run of a batch
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ScenarioError(f"{key}: expected a number, got {_brief(value)}")
    try:
        value = float(value)
    except OverflowError:
        raise ScenarioError(f"{key}: number too large, got {value!r:.40}") from None
    if not math.isfinite(value):
        raise ScenarioError(f"{key}: must be a finite number, got {value}")
    return value


def _positive(key: str, value: Any, *, strict: bool = True) -> float:
    value = _number(key, value)
    if value < 0 or (strict and value == 0):
        raise ScenarioError(f"{key}: must be {'> 0' if strict else '>= 0'}, got {value:g}")
    return value


def _at_most(key: str, value: float, bound: float, name: str, unit: str = "") -> float:
    """``value``, refused above the limit ``name`` (``bound``) in magnitude."""
    if abs(value) > bound:
        raise ScenarioError(
            f"{key}: {value:g}{unit} is beyond {bound:g}{unit}, not a physical value "
            f"({limit_hint(name)})"
        )
    return value


def _sized(key: str, value: Any) -> int:
    """The length of a list of values; anything but an ordered sequence is refused."""
    if type(value) is tuple or type(value) is list:
        return len(value)  # before the checks against abstract classes, which are slow
    if isinstance(value, np.ndarray) and value.ndim != 1:
        raise ScenarioError(
            f"{key}: expected a list of numbers, got an array of shape {value.shape}"
        )
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        if isinstance(value, (set, frozenset)):
            kind = "a set, which has no order"
        elif isinstance(value, Mapping):
            kind = "a mapping"
        else:
            kind = _brief(value)
        raise ScenarioError(f"{key}: expected a list of numbers (a sequence), got {kind}")
    return len(value)


def check_vector(key: str, value: Any, n: int | None = None) -> tuple[float, ...]:
    """A list of finite numbers as a tuple of floats, refused with a message naming ``key``.

    Parameters
    ----------
    key : str
        What the user gave (``arm.q0``, ``z_ref``), the start of the message.
    value : sequence of float
        The values: an ordered sequence, at most ``limits().max_links`` long.
    n : int, optional
        The number of values required.

    Raises
    ------
    ScenarioError
        For anything but a sequence of ``n`` finite numbers.

    Examples
    --------
    >>> check_vector("z_ref", [1, 2.5], 2)
    (1.0, 2.5)
    >>> check_vector("z_ref", [1.0], 2)
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: z_ref: expected 2 values, got 1
    """
    _sized(key, value)
    if n is not None and len(value) != n:
        raise ScenarioError(f"{key}: expected {n} values, got {len(value)}")
    check_count(key, len(value), "max_links", "values", "the most links of an arm")
    return tuple(_number(f"{key}[{i}]", v) for i, v in enumerate(value))


def _positive_vector(key: str, value: Any, n: int | None = None, *, strict=True):
    vec = check_vector(key, value, n)
    for i, v in enumerate(vec):
        _positive(f"{key}[{i}]", v, strict=strict)
    return vec


def _gain(key: str, value: Any, *, strict: bool = True) -> float:
    return _at_most(key, _positive(key, value, strict=strict), limits().max_gain, "max_gain")


def is_number(value: Any) -> bool:
    """Whether ``value`` is one real number (a bool is not): a gain given for every axis.

    Parameters
    ----------
    value : object
        What was given for a gain or a list of them.

    Examples
    --------
    >>> is_number(10), is_number(2.5), is_number(True), is_number([1.0, 2.0])
    (True, True, False, False)
    """
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)


def _gains(key: str, value: Any, n: int | None = None, *, strict: bool = True):
    # One number for every axis where their count is known (k1 = 10 in a file,
    # as PILaw(10.0, ...) takes it); otherwise one per joint.
    if is_number(value):
        if n is None:
            raise ScenarioError(f"{key}: expected a list of numbers, one per joint, got {value!r}")
        return (_gain(key, value, strict=strict),) * n
    vec = _positive_vector(key, value, n, strict=strict)
    bound = limits().max_gain
    for i, v in enumerate(vec):
        _at_most(f"{key}[{i}]", v, bound, "max_gain")
    return vec


def _bounded_vector(key: str, value: Any, n: int, bound: float, name: str, unit: str):
    vec = check_vector(key, value, n)
    for i, v in enumerate(vec):
        _at_most(f"{key}[{i}]", v, bound, name, unit)
    return vec


def _alpha_range(key: str, alpha: float, how: str = "") -> None:
    lim = limits()
    if not lim.min_alpha <= abs(alpha) <= lim.max_pixels:
        name = "min_alpha" if abs(alpha) < lim.min_alpha else "max_pixels"
        raise ScenarioError(
            f"{key}: gives |alpha| = {abs(alpha):.3g} px/m{how}, outside "
            f"[{lim.min_alpha:g}, {lim.max_pixels:g}] px/m ({limit_hint(name)})"
        )


def _choice(key: str, value: Any, choices: tuple[str, ...]) -> str:
    if value not in choices:
        raise ScenarioError(f"{key}: unknown value {value!r}; expected one of {', '.join(choices)}")
    return value


def _whole(key: str, value: Any, *, minimum: int = 0) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise ScenarioError(f"{key}: expected a whole number >= {minimum}, got {_brief(value)}")
    return int(value)


def _set(obj, name, value):
    object.__setattr__(obj, name, value)


def spec_arg(value: Any, cls: type, name: str, **defaults: Any) -> Any:
    """A factory's spec argument: ``value`` if it is a ``cls``, ``cls(**defaults)`` for None.

    Parameters
    ----------
    value : object
        What the caller passed: a ``cls``, or None for the default.
    cls : type
        The spec class expected (:class:`~visctrl.ArmSpec`, ...).
    name : str
        The factory's argument, to name in a refusal.
    **defaults
        Fields of the ``cls`` made when ``value`` is None, in place of the
        spec's own defaults; an unknown field is a ``TypeError`` naming it.

    Returns
    -------
    object
        A ``cls``.

    Raises
    ------
    TypeError
        Naming the argument, for anything else (arguments swapped, say).

    Examples
    --------
    >>> from visctrl import ArmSpec, CameraSpec
    >>> spec_arg(None, ArmSpec, "arm").link_lengths
    (0.3, 0.21)
    >>> spec_arg(CameraSpec(), ArmSpec, "arm")
    Traceback (most recent call last):
    ...
    TypeError: arm: expected an ArmSpec (or None), got CameraSpec
    """
    if value is None:
        return cls(**defaults)
    if not isinstance(value, cls):
        article = "an" if cls.__name__[0] in "AEIOU" else "a"
        raise TypeError(
            f"{name}: expected {article} {cls.__name__} (or None), got {type(value).__name__}"
        )
    return value
