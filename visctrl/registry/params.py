"""The schema of an entry's own parameters (``[controller.params]``, ``[identifier.params]``).

A registry entry declares its parameters as a mapping of name to default
(and optionally a check); a scenario's ``params`` table gives values for some
of them, and :func:`resolve` checks those against the schema and fills in the
defaults.  A value has the kind of its default: a real number, a bool, a
string, or a tuple of real numbers (a TOML array) of the default's length.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from ..errors import ScenarioError
from ..errors import brief as _brief

__all__ = ["Param", "ParamValues", "schema", "resolve"]

_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
_REAL = (int, float)


@dataclass(frozen=True)
class Param:
    """One parameter of a law or an estimator.

    Attributes
    ----------
    default : float, bool, str or tuple of float
        Its value where a scenario gives none; a given value must be of the
        same kind (a tuple of the same length).
    check : callable, optional
        ``check(value)`` raises ``ValueError`` or ``TypeError`` with a message
        (without the key, which the caller puts in front) for a value it
        refuses; what it returns, if not ``None``, is the value taken.
    summary : str
        One line for the docs: what it is, and its unit.
    """

    default: Any
    check: Callable[[Any], Any] | None = None
    summary: str = ""


class ParamValues(Mapping):
    """An entry's parameter values by name: a read-only, hashable mapping.

    What a scenario section keeps (``ControllerSpec.params``,
    ``IdentifierSpec.params``): a frozen section stays hashable and compares
    by value (with any mapping of the same items).

    Parameters
    ----------
    values : mapping, optional
        The values.

    Examples
    --------
    >>> v = ParamValues({"gamma": 2.0})
    >>> v["gamma"], hash(v) == hash(ParamValues({"gamma": 2.0})), v == {"gamma": 2.0}
    (2.0, True, True)
    """

    def __init__(self, values: Mapping[str, Any] | None = None):
        self._values = dict(values or {})

    def __getitem__(self, name: str) -> Any:
        return self._values[name]

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __hash__(self) -> int:
        return hash(tuple(sorted(self._values.items())))

    def __repr__(self) -> str:
        return f"ParamValues({self._values!r})"


def _kind(value: Any) -> str:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, _REAL):
        return "real"
    if isinstance(value, str):
        return "str"
    if isinstance(value, Sequence) and all(
        isinstance(v, _REAL) and not isinstance(v, bool) for v in value
    ):
        return "tuple"
    return ""


def _coerce(key: str, value: Any, default: Any) -> Any:
    kind = _kind(default)
    if kind == "real":
        if isinstance(value, bool) or not isinstance(value, _REAL):
            raise ScenarioError(f"{key}: expected a real number, got {_brief(value)}")
        value = float(value)
        if not math.isfinite(value):
            raise ScenarioError(f"{key}: must be finite, got {value!r}")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true or false, got {_brief(value)}")
        return value
    if kind == "str":
        if not isinstance(value, str):
            raise ScenarioError(f"{key}: expected a string, got {_brief(value)}")
        return value
    if isinstance(value, str) or not isinstance(value, Sequence) or _kind(value) != "tuple":
        raise ScenarioError(f"{key}: expected a list of real numbers, got {_brief(value)}")
    if len(default) and len(value) != len(default):
        raise ScenarioError(f"{key}: expected {len(default)} numbers, got {len(value)}")
    out = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in out):
        raise ScenarioError(f"{key}: must be finite, got {list(value)}")
    return out


def _checked(key: str, param: Param, value: Any) -> Any:
    value = _coerce(key, value, param.default)
    if param.check is None:
        return value
    try:
        taken = param.check(value)
    except (TypeError, ValueError) as err:
        raise ScenarioError(f"{key}: {err}") from None
    return value if taken is None else taken


def schema(value: Mapping[str, Any] | None, owner: str) -> Mapping[str, Param]:
    """A registration's ``params``: a read-only mapping of name to :class:`~visctrl.registry.Param`.

    Parameters
    ----------
    value : mapping, optional
        Name to default, or to a :class:`~visctrl.registry.Param`.
    owner : str
        ``"law 'NAME'"`` or ``"estimator 'NAME'"``, for the messages.

    Raises
    ------
    TypeError, ValueError
        For a name that is not a lower-case identifier, a default of no
        scenario kind, or a default its own check refuses (naming ``params``).

    Examples
    --------
    >>> s = schema({"gamma": 20.0, "start": Param((0.0, 0.0), summary="m")}, "law 'x'")
    >>> s["gamma"].default, s["start"].summary
    (20.0, 'm')
    """
    if value is None:
        return MappingProxyType({})
    if not isinstance(value, Mapping):
        raise TypeError(f"params: expected a mapping of name to default, got {_brief(value)}")
    out = {}
    for name, item in value.items():
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(
                f"params: a parameter name is a lower-case identifier (a TOML key), got {name!r}"
            )
        param = item if isinstance(item, Param) else Param(item)
        if param.check is not None and not callable(param.check):
            raise TypeError(f"params: the check of {name!r} is not callable")
        if not _kind(param.default):
            raise TypeError(
                f"params: the default of {name!r} must be a real number, a bool, a string or "
                f"a tuple of real numbers, got {_brief(param.default)}"
            )
        default = param.default
        if isinstance(default, Sequence) and not isinstance(default, str):
            default = tuple(float(v) for v in default)
        try:
            default = _checked(f"params.{name}", param, default)
        except ScenarioError as err:
            raise ValueError(f"{err} (the default of {owner})") from None
        out[name] = Param(default, param.check, str(param.summary))
    return MappingProxyType(out)


def resolve(
    params: Mapping[str, Param], given: Mapping[str, Any] | None, key: str, owner: str
) -> Mapping[str, Any]:
    """The values of every parameter: those ``given``, checked, and the defaults.

    Parameters
    ----------
    params : mapping of str to Param
        The entry's schema.
    given : mapping, optional
        Values by name (a scenario's ``params`` table).
    key : str
        Where ``given`` comes from (``identifier.params``): an error names
        ``KEY.NAME``.
    owner : str
        ``"law 'NAME'"`` or ``"estimator 'NAME'"``, for the messages.

    Returns
    -------
    ParamValues
        Read-only, in the schema's order.

    Raises
    ------
    ScenarioError
        A one-line message naming the key, for an unknown name or a bad value.

    Examples
    --------
    >>> s = schema({"gamma": 20.0}, "estimator 'x'")
    >>> dict(resolve(s, {"gamma": 5}, "identifier.params", "estimator 'x'"))
    {'gamma': 5.0}
    >>> resolve(s, {"gama": 5}, "identifier.params", "estimator 'x'")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    visctrl.errors.ScenarioError: identifier.params.gama: ... has no such parameter; it takes gamma
    """
    given = {} if given is None else given
    if not isinstance(given, Mapping):
        raise ScenarioError(f"{key}: expected a table of parameters, got {_brief(given)}")
    for name in given:
        if name not in params:
            takes = f"it takes {', '.join(params)}" if params else "it takes none"
            raise ScenarioError(f"{key}.{name}: {owner} has no such parameter; {takes}")
    out = {}
    for name, param in params.items():
        out[name] = (
            _checked(f"{key}.{name}", param, given[name]) if name in given else param.default
        )
    return ParamValues(out)
