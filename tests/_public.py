"""The public names of visctrl and their signatures, for the meta-tests.

The public names are ``visctrl.__all__`` and the ``__all__`` of every module
(a subpackage's public names are those its modules export); with each public
class come the public methods it defines itself.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import inspect
import pkgutil
import warnings

import numpydoc.docscrape as npd

import visctrl


def _modules() -> list:
    names = ["visctrl"] + [m.name for m in pkgutil.walk_packages(visctrl.__path__, "visctrl.")]
    return [importlib.import_module(n) for n in names if not n.endswith("__main__")]


def _own(obj) -> bool:
    """Whether ``obj`` is defined in visctrl (not imported into it from elsewhere)."""
    module = getattr(obj, "__module__", None) or ""
    return module.split(".")[0] == "visctrl"


def public_objects() -> dict[str, object]:
    """Each public function, class and method of a public class, by qualified name."""
    found: dict[str, object] = {}
    for module in _modules():
        exported = visctrl.__all__ if module is visctrl else getattr(module, "__all__", ())
        for name in exported:
            obj = getattr(module, name)
            if not (inspect.isfunction(obj) or inspect.isclass(obj)) or not _own(obj):
                continue
            found.setdefault(obj.__qualname__, obj)
            if not inspect.isclass(obj) or issubclass(obj, (BaseException, enum.Enum)):
                continue
            for attr, member in vars(obj).items():
                member = (
                    member.__func__ if isinstance(member, (classmethod, staticmethod)) else member
                )
                if attr.startswith("_") or not inspect.isfunction(member):
                    continue
                found.setdefault(f"{obj.__qualname__}.{attr}", member)
    return found


def constructor(cls):
    """The ``__init__`` that makes ``cls``; None if another package's class defines it.

    A class built on python-control's (or on ``object``) without its own
    constructor takes that package's parameters, documented there.
    """
    package = cls.__module__.split(".")[0]
    for klass in cls.__mro__:
        if "__init__" in vars(klass):
            init = vars(klass)["__init__"]
            own = klass.__module__.split(".")[0] == package
            return init if own and inspect.isfunction(init) else None
    return None


def documented(obj) -> set[str] | None:
    """The names in the Parameters sections of ``obj`` (and of its ``__init__``); None if none.

    A dataclass's fields are its parameters: its Attributes section documents
    them (as ``docs/conf.py`` reads them for the API reference).
    """
    kinds = ("Parameters", "Attributes") if dataclasses.is_dataclass(obj) else ("Parameters",)
    docs = [obj]
    if inspect.isclass(obj) and constructor(obj) is not None:
        docs.append(constructor(obj))
    names: set[str] = set()
    sections = 0
    for item in docs:
        # The constructor's own text only: getdoc would fall back on a base class's.
        text = inspect.getdoc(item) if item is obj else inspect.cleandoc(item.__doc__ or "")
        if not text:
            continue
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numpydoc warns on sections it does not know
            parsed = npd.NumpyDocString(text)
        for kind in kinds:
            sections += bool(parsed[kind])
            for entry in parsed[kind]:
                names.update(n.strip() for n in entry.name.split(","))
    return names if sections else None


def signature(obj) -> list[inspect.Parameter]:
    """The parameters a caller passes (``self``, ``cls`` and private ones left out)."""
    if inspect.isclass(obj):
        init = constructor(obj)
        if init is None:
            return []
        params = list(inspect.signature(init).parameters.values())[1:]
    else:
        params = list(inspect.signature(obj).parameters.values())
        if params and params[0].name in ("self", "cls"):
            params = params[1:]
    return [p for p in params if not p.name.startswith("_")]


def spelled(p: inspect.Parameter) -> str:
    """A parameter as a docstring names it: ``x``, ``*args``, ``**kwargs``."""
    if p.kind is inspect.Parameter.VAR_POSITIONAL:
        return f"*{p.name}"
    if p.kind is inspect.Parameter.VAR_KEYWORD:
        return f"**{p.name}"
    return p.name


def missing(obj) -> list[str] | None:
    """The parameters of ``obj`` its docstring leaves out; None if it has no Parameters section.

    An empty list: every parameter is documented (or there are none).
    """
    params = [spelled(p) for p in signature(obj)]
    names = documented(obj)
    if names is None:
        return None if params else []
    return [p for p in params if p not in names]


def takes_keywords(obj) -> bool:
    """Whether a caller may pass ``obj`` any keyword (``**kwargs``)."""
    return any(p.kind is inspect.Parameter.VAR_KEYWORD for p in signature(obj))
