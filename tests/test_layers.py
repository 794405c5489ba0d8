"""The package's floors, read from its source: imports run downwards, none in a circle.

Every module of ``visctrl`` sits on one floor (docs/design.md, "Layout"); a
module may import from its own floor or below, never above, at the top of the
module or inside a function alike. A function-level import is kept for what is
heavy to import (python-control, CasADi, Matplotlib behind the command line's
quick ``--help``), never to get round a cycle.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import visctrl

ROOT = Path(visctrl.__file__).parent

#: The floors, from the ground up: a module's floor is that of its longest
#: prefix here.
FLOORS = [
    ("errors", "signals", "interrupts", "safedir"),
    ("model",),
    ("registry",),
    ("scenario",),
    ("result",),
    ("blocks",),
    ("backends",),
    ("sampled",),
    ("loops",),
    ("realtime",),
    ("mujoco",),
    ("run",),
    ("plots",),
    ("io",),
    ("studies",),
    ("tuning",),
    ("cli", "__main__", "__init__"),
]
FLOOR = {name: level for level, names in enumerate(FLOORS) for name in names}

#: A module over this many lines holds more than one concept.
MAX_LINES = 800


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        if parts[-1] == "__init__" and len(parts) > 1:
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def floor_of(module: str) -> int:
    """The floor of a module named relative to ``visctrl`` (``run.batch``)."""
    return FLOOR[module.split(".")[0]]


def _is_type_checking(node: ast.If) -> bool:
    test = node.test
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports(module: str) -> list[tuple[str, int, bool]]:
    """``(imported module, line, inside a function)`` for each import of a visctrl module.

    Imports under ``if TYPE_CHECKING:`` are left out: they never run.
    """
    path = MODULES[module]
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    if module == "__init__":
        package = []
    found = []

    def target(node: ast.ImportFrom) -> list[str]:
        if node.level == 0:
            if not (node.module or "").startswith("visctrl"):
                return []
            base = node.module.split(".")[1:]
        else:
            base = package[: len(package) - (node.level - 1)] + (
                node.module.split(".") if node.module else []
            )
        names = []
        for alias in node.names:
            sub = ".".join(base + [alias.name])
            names.append(sub if sub in MODULES else ".".join(base))
        return [n for n in names if n]

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.If) and _is_type_checking(child):
                for sub in child.orelse:
                    visit(sub, in_function)
                continue
            inner = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.ImportFrom):
                found.extend((t, child.lineno, in_function) for t in target(child))
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    if alias.name.startswith("visctrl."):
                        found.append(
                            (alias.name.removeprefix("visctrl."), child.lineno, in_function)
                        )
            visit(child, inner)

    visit(ast.parse(path.read_text()), False)
    return [(t, line, fn) for t, line, fn in found if t and t != module]


def test_every_module_has_a_floor():
    assert {m.split(".")[0] for m in MODULES} <= set(FLOOR)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_imports_never_climb(module):
    climbs = [
        f"{module}:{line} imports {target}" + (" (in a function)" if fn else "")
        for target, line, fn in imports(module)
        if floor_of(target) > floor_of(module)
    ]
    assert not climbs, "\n".join(climbs)


def test_no_import_cycle():
    graph = {m: {t for t, _, _ in imports(m) if t in MODULES} for m in MODULES}
    # A package's __init__ re-exports its modules; a module importing its own
    # package's name is an import of the modules it re-exports.
    state: dict[str, int] = {}
    stack: list[str] = []

    def walk(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph[node]):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (cycle := walk(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for module in sorted(graph):
        if module not in state and (cycle := walk(module)):
            pytest.fail("import cycle: " + " -> ".join(cycle))


#: Where an import inside a function is kept: the command line answers
#: ``--help`` without python-control, CasADi or Matplotlib, and a figure's
#: Matplotlib is loaded only when a figure is drawn.
LAZY_IMPORTERS = ("cli", "__main__")
LAZY_TARGETS = ("plots",)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_function_level_imports_are_for_heavy_modules_only(module):
    lazy = [
        f"{module}:{line} imports {target} in a function"
        for target, line, fn in imports(module)
        if fn
        and module.split(".")[0] not in LAZY_IMPORTERS
        and target.split(".")[0] not in LAZY_TARGETS
    ]
    assert not lazy, "\n".join(lazy)


def test_the_graph_reader_sees_function_level_imports():
    # A reader that missed imports inside functions would pass every test above.
    found = imports("cli.app")
    assert any(fn for _, _, fn in found) and any(not fn for _, _, fn in found)


def test_no_module_is_a_package_in_one_file():
    long = {m: n for m, p in MODULES.items() if (n := len(p.read_text().splitlines())) > MAX_LINES}
    assert not long, long
