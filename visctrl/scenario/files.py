"""Scenario files: :func:`load_scenario` reads a TOML file within bounds.

The file is read whole only if it is a regular file of at most
``limits().max_file_bytes``, and its tables and lists are nested at most
``limits().max_depth`` deep (:class:`visctrl.scenario.Limits`).
"""

from __future__ import annotations

import os
import re
import stat
import sys
import tomllib
from pathlib import Path
from typing import Any

from ..errors import ScenarioError
from .bounds import limit_hint, limits
from .spec import Scenario

__all__ = ["load_scenario", "as_scenario"]


def as_scenario(scenario: Scenario | str | os.PathLike) -> Scenario:
    """``scenario`` itself, or the scenario file it names (:func:`load_scenario`).

    Parameters
    ----------
    scenario : Scenario, str or path-like
        A scenario, or the path of a scenario TOML file.

    Returns
    -------
    Scenario

    Raises
    ------
    TypeError
        If ``scenario`` is neither a Scenario nor a path.

    Examples
    --------
    >>> as_scenario(Scenario.paper()).robot.model
    'kinematic'
    """
    if isinstance(scenario, (str, os.PathLike)):
        return load_scenario(scenario)
    if not isinstance(scenario, Scenario):
        raise TypeError(
            f"scenario: expected a Scenario or the path of a scenario file, "
            f"got {type(scenario).__name__}"
        )
    return scenario


def load_scenario(path: str | os.PathLike) -> Scenario:
    """Read a scenario TOML file (schema in ``docs/scenario.md``).

    The file must be a regular file of at most ``limits().max_file_bytes``
    (1 MiB), its tables and lists nested at most ``limits().max_depth`` deep
    (:class:`~visctrl.scenario.Limits`).

    Parameters
    ----------
    path : str or path-like
        The TOML file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        For a missing, unreadable, oversized or non-regular file (a device, a
        FIFO, a directory), bad TOML, an unknown key or a bad value.
    """
    path = Path(path)
    lim = limits()
    data = _parse_toml(path, _read_bounded(path, lim.max_file_bytes))
    depth = _nesting(data, lim.max_depth)
    if depth > lim.max_depth:
        raise ScenarioError(
            f"{path}: tables and lists nested more than {lim.max_depth} deep "
            f"({limit_hint('max_depth')})"
        )
    return Scenario.from_dict(data, require_arm=True)


_FILE_KINDS = (
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _read_bounded(path: Path, limit: int) -> bytes:
    """The bytes of the regular file ``path``, refused beyond ``limit`` bytes."""
    # Opened without blocking (a FIFO would wait for a writer), then checked
    # on the open descriptor, so that what is read is what was checked.
    flags = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_BINARY", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise ScenarioError(f"{path}: no such scenario file") from None
    except IsADirectoryError:
        raise ScenarioError(f"{path}: not a regular file (a directory)") from None
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read ({err.strerror or err})") from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _FILE_KINDS if test(mode)), "not a file")
            raise ScenarioError(f"{path}: not a regular file ({kind})")
        if hasattr(os, "set_blocking"):
            os.set_blocking(fd, True)
        chunks, size = [], 0
        while size <= limit:
            chunk = os.read(fd, limit + 1 - size)
            if not chunk:
                break
            chunks.append(chunk)
            size += len(chunk)
    except OSError as err:
        raise ScenarioError(f"{path}: cannot read ({err.strerror or err})") from None
    finally:
        os.close(fd)
    if size > limit:
        raise ScenarioError(
            f"{path}: larger than {limit} bytes, too large for a scenario file "
            f"({limit_hint('max_file_bytes')})"
        )
    return b"".join(chunks)


def _parse_toml(path: Path, raw: bytes) -> dict:
    try:
        text = raw.decode("utf-8")
        return tomllib.loads(text)
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not valid TOML (not UTF-8 text)") from None
    except tomllib.TOMLDecodeError as err:
        reason = " ".join(str(err).split())
        raise ScenarioError(f"{path}: not valid TOML ({reason})") from None
    except RecursionError:
        raise ScenarioError(
            f"{path}: tables or lists nested too deep to read (a scenario needs 3 levels)"
        ) from None
    except ValueError:  # an integer of more digits than Python converts from text
        raise _long_integer(path, text) from None


_TABLE = re.compile(r"\s*\[\[?\s*([^\]]+?)\s*\]")
_KEY = re.compile(r"\s*([\w.\"'-]+?)\s*=")
_DIGITS = re.compile(r"\d[\d_]*")


def _long_integer(path: Path, text: str) -> ScenarioError:
    """The error of a decimal integer longer than ``sys.get_int_max_str_digits()``, by its key.

    The TOML reader gives no place for it; the key is that of the line it is
    on, or of the last key before it (a list over several lines).
    """
    most = sys.get_int_max_str_digits()
    table, key = "", ""
    for number, line in enumerate(text.splitlines(), 1):
        code = line.split("#", 1)[0]
        if header := _TABLE.match(code):
            table, key = header.group(1).replace(" ", ""), ""
            continue
        if name := _KEY.match(code):
            key = name.group(1)
        for run in _DIGITS.finditer(code):
            digits = len(run.group().replace("_", ""))
            if digits > most:
                where = ".".join(k for k in (table, key) if k) or str(path)
                return ScenarioError(
                    f"{where}: an integer of {digits} digits, more than the {most} that Python "
                    f"reads (line {number} of {path})"
                )
    return ScenarioError(f"{path}: not valid TOML (an integer too long to read)")


def _nesting(data: Any, stop: int) -> int:
    """Depth of the tables and lists in ``data`` (1 for a flat table), up to ``stop + 1``."""
    deepest, stack = 0, [(data, 1)]
    while stack:
        value, depth = stack.pop()
        if not isinstance(value, (dict, list)):
            continue
        deepest = max(deepest, depth)
        if deepest > stop:
            break
        items = value.values() if isinstance(value, dict) else value
        stack.extend((v, depth + 1) for v in items if isinstance(v, (dict, list)))
    return deepest
