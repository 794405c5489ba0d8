"""Laws and estimators from other packages: entry points, and modules named on the command line.

An installed package declares entry points in the groups ``visctrl.laws`` and
``visctrl.estimators``, each naming a module that registers when imported,
or a callable that registers when called (``pyproject.toml``)::

    [project.entry-points."visctrl.laws"]
    my-law = "my_package.visctrl_law"

They are loaded once, when the registry is first read (a name looked up or
listed).  ``visctrl --plugin MODULE`` imports a module by its name, for one
command.  A plugin that registers quickly (its blocks as
:class:`visctrl.registry.Definition`, or its functions as ``"module:name"``
references) keeps the command line's ``--help`` quick.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import re
import types
import warnings

from ..errors import UsageError

__all__ = ["GROUPS", "load_entry_points", "load_plugin"]

#: The entry point groups read.
GROUPS = ("visctrl.laws", "visctrl.estimators")

_MODULE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")


def load_entry_points() -> list[str]:
    """Load every entry point of ``GROUPS``; returns the ``group:name`` of each loaded.

    One that fails to load is a warning naming it, not an error: a broken
    plugin does not stop visctrl.
    """
    loaded = []
    for group in GROUPS:
        for ep in importlib.metadata.entry_points(group=group):
            try:
                target = ep.load()
                if callable(target) and not isinstance(target, types.ModuleType):
                    target()
            except Exception as err:  # a plugin's own failure, whatever it is
                warnings.warn(
                    f"plugin {ep.name!r} ({ep.value}) of {group} failed to load: "
                    f"{type(err).__name__}: {err}",
                    RuntimeWarning,
                    stacklevel=2,
                )
                continue
            loaded.append(f"{group}:{ep.name}")
    return loaded


def load_plugin(module: str, option: str = "--plugin") -> types.ModuleType:
    """Import the module named ``module`` (which registers laws or estimators as it loads).

    Parameters
    ----------
    module : str
        A dotted module name (``my_package.laws``), importable from
        ``sys.path``; never a path or code.
    option : str
        What the messages name.

    Raises
    ------
    UsageError
        A one-line message naming ``option``, for a name that is not a module
        name or a module that fails to import.

    Examples
    --------
    >>> load_plugin("json").__name__
    'json'
    >>> load_plugin("no/such.py")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    visctrl.errors.UsageError: --plugin: 'no/such.py' is not a module name (a dotted name ...)
    """
    if not isinstance(module, str) or not _MODULE.match(module):
        raise UsageError(
            f"{option}: {module!r:.80} is not a module name (a dotted name such as "
            f"my_package.laws, not a path)"
        )
    try:
        return importlib.import_module(module)
    except Exception as err:  # whatever the module raises as it loads
        what = str(err).splitlines()[0] if str(err) else ""
        raise UsageError(
            f"{option}: {module} failed to import: {type(err).__name__}"
            + (f": {what}" if what else "")
        ) from None
