"""Sphinx configuration: the API reference from the docstrings, notebooks executed at every build.

Build with ``sphinx-build -W -b html docs docs/_build/html`` (README).  The
notebooks under ``notebooks/`` are MyST Markdown text, executed by myst-nb on
every build; an error in a cell fails the build.  ``VISCTRL_DOCS_FAST=1``
shortens the notebooks that would take long (their cells read it).
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# The package documented is this checkout's, for autodoc and for the notebooks'
# kernels (which inherit the environment), installed or not.
sys.path.insert(0, str(ROOT))
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]
)

import visctrl  # noqa: E402

project = "visctrl"
author = "the visctrl developers"
copyright = "the visctrl developers"
release = version = visctrl.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "numpydoc",
    "myst_nb",
]

source_suffix = {".rst": "restructuredtext", ".md": "myst-nb"}
exclude_patterns = ["_build", "**.ipynb_checkpoints", "figures/README*"]
templates_path = ["_templates"]
html_theme = "pydata_sphinx_theme"
html_static_path = ["_static"]
html_css_files = ["visctrl.css"]  # a content column wide enough for the pages' code
html_title = f"visctrl {release}"
html_theme_options = {
    "navbar_align": "left",
    "header_links_before_dropdown": 4,
    "navigation_with_keys": False,
    "show_toc_level": 2,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version", "theme-version"],
}
# The site is flat (the pages, the notebooks, the reference): the navigation bar
# and the index list every page, so no left sidebar takes the code's width.
html_sidebars = {"**": []}
# Mathematics in the pages is MyST's $...$ and $$...$$ (dollarmath), drawn by MathJax.

# Cross-references are checked: a link to a page or an object that does not
# exist is a warning, and the build runs with -W.
nitpicky = True
nitpick_ignore_regex = [
    # Types of other packages (no inventories are fetched: the build is offline).
    (r"py:.*", r"(control|ct|numpy|np|casadi|ca|scipy|dask|distributed|matplotlib)(\..*)?"),
    (r"py:.*", r"(collections|typing|pathlib|os|concurrent)\..*"),
    (r"py:class", r"(Exception|ValueError|TypeError|RuntimeError|KeyError|TimeoutError)"),
]

autosummary_generate = True
autodoc_typehints = "none"  # numpydoc's parameter lists give the types
autodoc_member_order = "bysource"
autodoc_default_options = {"members": True, "show-inheritance": True}
numpydoc_show_class_members = False
numpydoc_xref_param_type = False

myst_enable_extensions = ["dollarmath", "amsmath"]
myst_heading_anchors = 3
nb_execution_mode = "force"
nb_execution_raise_on_error = True
nb_execution_timeout = 600
nb_execution_show_tb = True
nb_merge_streams = True


# --------------------------------------------------------------------------- API checks
def _public_names() -> list[str]:
    # visctrl.compile is public (not in __all__, which would shadow the builtin).
    return [*visctrl.__all__, "compile"]


def _check_api(app) -> None:
    """Every public name is in the API reference, with a documented parameter list."""
    from numpydoc.docscrape import ClassDoc, FunctionDoc
    from sphinx.util import logging

    log = logging.getLogger("visctrl.api")
    listed = set()
    for line in (Path(app.srcdir) / "api.rst").read_text().splitlines():
        if line.startswith("   ") and line.strip() and not line.strip().startswith(":"):
            listed.add(line.strip())
    for name in _public_names():
        if name not in listed:
            log.warning(f"visctrl.{name} is public but not listed in api.rst")
        obj = getattr(visctrl, name)
        doc = ClassDoc(obj) if inspect.isclass(obj) else FunctionDoc(obj)
        # A dataclass's fields are its parameters: its Attributes document them.
        sections = ["Parameters", "Attributes"] if dataclasses.is_dataclass(obj) else ["Parameters"]
        documented = {
            part.strip().lstrip("*")
            for section in sections
            for p in doc[section]
            for part in p.name.split(",")
        }
        try:
            signature = inspect.signature(obj)
        except (TypeError, ValueError):
            continue
        for p in signature.parameters.values():
            if p.name != "self" and p.name not in documented:
                log.warning(f"visctrl.{name}: parameter {p.name!r} is not documented")


def _public_name(app, env, node, contnode):
    """A reference to a public name by a module's path that has it (a base class,
    ``visctrl.errors.X``, ``visctrl.scenario.X``) or bare (``ScenarioError``) goes to its
    entry in the reference, ``visctrl.X``."""
    target = node.get("reftarget", "")
    if node.get("refdomain") != "py":
        return None
    module, _, name = target.rpartition(".")
    if name not in _public_names() or target == f"visctrl.{name}":
        return None
    if module and _exported(module, name) is not getattr(visctrl, name):
        return None
    py = env.get_domain("py")
    return py.resolve_xref(
        env, node["refdoc"], app.builder, node["reftype"], f"visctrl.{name}", node, contnode
    )


def _exported(module: str, name: str):
    """``module.name`` where ``module`` is a visctrl module that has it, else None."""
    if module.split(".")[0] != "visctrl":
        return None
    try:
        return getattr(importlib.import_module(module), name, None)
    except ImportError:
        return None


def _in_reference(cls) -> bool:
    """Whether ``cls`` has an entry in the reference: another package's, or a public name."""
    if cls.__module__.split(".")[0] != "visctrl":
        return True
    return getattr(visctrl, cls.__name__, None) is cls


def _shown_bases(app, name, obj, options, bases):
    """A class's bases as the reference shows them: one it does not document, by its own.

    ``BlockSystem`` derives from an adapter of python-control's
    ``NonlinearIOSystem`` internal to ``visctrl.blocks``: the reader is shown
    the python-control class.
    """
    shown = []
    todo = list(bases)
    while todo:
        base = todo.pop(0)
        if _in_reference(base):
            shown.append(base)
        else:
            todo[:0] = [b for b in base.__bases__ if b is not object]
    bases[:] = list(dict.fromkeys(shown))


def setup(app):
    app.connect("builder-inited", _check_api)
    app.connect("missing-reference", _public_name)
    app.connect("autodoc-process-bases", _shown_bases)
