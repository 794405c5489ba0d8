"""visctrl's exceptions, one per kind of failure, and the one-line value in a message.

Every exception visctrl raises on purpose is a :class:`VisctrlError`; each also
derives from the built-in exception a Python caller would catch for it
(``ValueError`` for a bad value, ``OSError`` for a folder, ``RuntimeError`` for a
run), so code written against either keeps working. The command line maps them
to its exit statuses (:mod:`visctrl.cli`): a :class:`UsageError` is a usage error
(2), the others an error (1).
"""

from __future__ import annotations

import inspect
import os
from typing import Any

__all__ = [
    "VisctrlError",
    "ScenarioError",
    "UsageError",
    "SimulationError",
    "TuneError",
    "SolverError",
    "OutputError",
    "CacheError",
    "ClusterError",
    "ResultFolderError",
    "AlgebraicLoopError",
    "brief",
    "user_stacklevel",
]


class VisctrlError(Exception):
    """The base of the exceptions visctrl raises on purpose."""


class ScenarioError(VisctrlError, ValueError):
    """A scenario value is invalid; the message names the key."""


class UsageError(VisctrlError, ValueError):
    """A command-line option or a function's argument is invalid; the message names it."""


class SimulationError(VisctrlError, RuntimeError):
    """A run left the region where its model is defined (e.g. a singular Jacobian)."""


class TuneError(UsageError):
    """A tuning request is invalid; the message names the option."""


class SolverError(VisctrlError, RuntimeError):
    """An optimiser ended without what it was asked for (IPOPT did not converge, or
    the gains it found miss a limit); the message says how, and where the best
    point found is."""


class OutputError(VisctrlError, OSError):
    """The output folder cannot be used (the message names it and says why)."""


class CacheError(VisctrlError, RuntimeError):
    """The JIT cache folder is not safe to use (the message says why and where)."""


class ClusterError(VisctrlError, ConnectionError):
    """A Dask scheduler cannot be reached or used (the message names ``--scheduler``)."""


class ResultFolderError(VisctrlError, ValueError):
    """A folder that :func:`~visctrl.load_result` cannot read as a run's results."""


class AlgebraicLoopError(VisctrlError, ValueError):
    """The blocks' direct feedthrough forms a loop with no state to break it."""


def brief(value: Any, width: int = 60) -> str:
    """``repr(value)``, cut to ``width`` characters: messages stay one short line.

    Parameters
    ----------
    value : object
        The value to show.
    width : int, optional
        The longest text returned, in characters.

    Examples
    --------
    >>> brief("x" * 100, width=10)
    "'xxxxxx..."
    """
    try:
        text = repr(value)
    except RecursionError:  # pragma: no cover - nesting is bounded by load_scenario
        text = f"<a deeply nested {type(value).__name__}>"
    text = " ".join(text.split())
    return text if len(text) <= width else text[: width - 3] + "..."


def user_stacklevel() -> int:
    """The ``stacklevel`` that points a warning at the first caller outside visctrl.

    For ``warnings.warn(..., stacklevel=user_stacklevel())`` in the function
    that warns, however deep inside the package it was reached from (a back
    end under :func:`visctrl.simulate`, say): the line the warning names is
    the user's.

    Examples
    --------
    >>> user_stacklevel() >= 1
    True
    """
    package = os.path.dirname(os.path.abspath(__file__)) + os.sep

    def ours(name: str) -> bool:
        # The package's files, and the code it generates (named "<visctrl. ...>").
        return name.startswith(GENERATED) or os.path.abspath(name).startswith(package)

    level, frame = 1, inspect.currentframe().f_back
    while frame is not None and ours(frame.f_code.co_filename):
        frame, level = frame.f_back, level + 1
    return level


#: How the code visctrl generates names its source (``compile``'s filename).
GENERATED = "<visctrl."
