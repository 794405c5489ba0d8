"""Writing a script's measured figure into ``docs/benchmarks.md``, its one home.

A script's row is the table row whose second cell names the script
(``benchmarks/NAME.py``); :func:`record` replaces that row's result cell, so
that the page states what the script measured last and nothing else does.
"""

from __future__ import annotations

from pathlib import Path

PAGE = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"


def record(script: str, result: str, *, what: str | None = None, page: Path = PAGE) -> None:
    """Set the result of ``benchmarks/SCRIPT.py``'s row in the page's tables.

    Parameters
    ----------
    script : str
        The script's name without ``.py`` (``"stress_signals"``).
    result : str
        The new result cell (Markdown, one line).
    what : str, optional
        The row's first cell, for a row the page does not have yet (added to
        the page's "Robustness" table).
    """
    if "|" in result or "\n" in result:
        raise ValueError("result: one line without '|'")
    name = f"`benchmarks/{script}.py`"
    lines = page.read_text().splitlines()
    for i, line in enumerate(lines):
        cells = line.split(" | ")
        if line.startswith("|") and len(cells) >= 3 and cells[1] == name:
            cells[2] = result
            lines[i] = " | ".join(cells)
            break
    else:
        if what is None:
            raise ValueError(f"{page.name}: no row for {name}; give what=")
        lines = _add_row(lines, f"| {what} | {name} | {result} |")
    page.write_text("\n".join(lines) + "\n")


def _add_row(lines: list[str], row: str) -> list[str]:
    head = "## Robustness"
    if head not in lines:
        lines += ["", head, "", "| what | script | result |", "|---|---|---|"]
    i = lines.index(head) + 1
    while i < len(lines) and not lines[i].startswith("|"):
        i += 1
    while i < len(lines) and lines[i].startswith("|"):
        i += 1
    return lines[:i] + [row] + lines[i:]
