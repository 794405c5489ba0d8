"""A benchmark's measured figures and their one home, the table of ``docs/benchmarks.md``.

A script hands its rows to :func:`report` (what it measured, the figure, the
target). Run alone, the script prints them; run by ``benchmarks/run.py``
(which names a file in ``$VISCTRL_BENCH_ROWS``) the rows go to that file too,
and ``run.py --write`` puts them into the page with :func:`write`: a script's
rows replace the rows it wrote before, marked with the machine
(:func:`machine`) and the date, so that the page states what each script
measured last and no other page restates it. Rows of scripts that were not run
keep their figures.
"""

from __future__ import annotations

import json
import os
import platform
import re
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

PAGE = Path(__file__).resolve().parent.parent / "docs" / "benchmarks.md"
#: The file ``run.py`` gives a script for its rows (one JSON object a line).
ROWS_ENV = "VISCTRL_BENCH_ROWS"
#: The table's columns, in order: its header row is these words.
COLUMNS = ("what", "script", "machine", "date", "result", "target")

_CELL = re.compile(r"(?<!\\)\|")  # a cell border: a pipe that is not escaped


@dataclass(frozen=True)
class Row:
    """One measured figure of a script: what was measured, the result, the target.

    Parameters
    ----------
    what : str
        What was measured, with the settings that matter (Markdown, one line).
    result : str
        The figure as measured, the headline in bold (Markdown, one line).
    target : str
        The bound it is held to, or ``"—"`` for none.
    """

    what: str
    result: str
    target: str = "—"

    def __post_init__(self) -> None:
        for name in ("what", "result", "target"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value.strip():
                raise TypeError(f"{name}: a non-empty str, got {value!r}")
            if "\n" in value:
                raise ValueError(f"{name}: one line, got {value!r}")


def report(script_file: str | Path, rows: Iterable[Row]) -> list[Row]:
    """Print a script's rows and hand them to ``run.py`` when it runs the script.

    Parameters
    ----------
    script_file : str or Path
        The script's ``__file__``: its name names its rows.
    rows : iterable of Row
        What it measured.

    Returns
    -------
    list of Row
        The rows, as given.
    """
    rows = list(rows)
    if not rows or not all(isinstance(r, Row) for r in rows):
        raise TypeError("rows: one Row or more")
    script = Path(script_file).stem
    print(f"\n{script}: rows for docs/benchmarks.md")
    for r in rows:
        print(f"- {r.what}\n  {r.result}   (target: {r.target})")
    out = os.environ.get(ROWS_ENV)
    if out:
        with open(out, "a", encoding="utf-8") as f:
            f.write(json.dumps({"script": script, "rows": [asdict(r) for r in rows]}) + "\n")
    return rows


def sci(x: float, digits: int = 1) -> str:
    """``x`` in scientific notation as the pages write it: ``1.4e-10``, ``9.3e4``, ``0``.

    Parameters
    ----------
    x : float
        The value.
    digits : int
        Digits after the point.
    """
    if x == 0:
        return "0"
    mantissa, exponent = f"{x:.{digits}e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def read_reported(path: str | Path) -> dict[str, list[Row]]:
    """The rows scripts reported into ``path`` (as :func:`report` writes it), by script.

    Parameters
    ----------
    path : str or Path
        The file named in ``$VISCTRL_BENCH_ROWS``.
    """
    path = Path(path)
    out: dict[str, list[Row]] = {}
    if not path.exists():
        return out
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.strip():
            item = json.loads(line)
            out.setdefault(item["script"], []).extend(Row(**r) for r in item["rows"])
    return out


def machine() -> str:
    """This machine, as a row names it: the CPU model, its logical CPUs, the system."""
    model = ""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    model = re.sub(r"\s+", " ", model or platform.processor() or platform.machine() or "CPU")
    return f"{model}, {os.cpu_count() or 1} CPUs, {platform.system()} {platform.machine()}"


def cells(line: str) -> list[str] | None:
    """The cells of a Markdown table row (``None`` for a line that is not one).

    Parameters
    ----------
    line : str
        One line of the page.
    """
    line = line.strip()
    if not (line.startswith("|") and line.endswith("|")) or len(line) < 2:
        return None
    return [c.strip() for c in _CELL.split(line[1:-1])]


def script_of(cell: str) -> str | None:
    """The script a row's script cell names (``bench_x`` for ```benchmarks/bench_x.py ...```).

    Parameters
    ----------
    cell : str
        The row's script cell.
    """
    m = re.match(r"`benchmarks/([\w-]+)\.py\b", cell)
    return m.group(1) if m else None


def _escape(text: str) -> str:
    return _CELL.sub(r"\\|", text)


def _table(lines: list[str]) -> tuple[int, int]:
    """The first and past-the-last line of the page's table of figures (its body)."""
    for i, line in enumerate(lines):
        if cells(line) == list(COLUMNS):
            start = i + 2  # past the header and its rule
            end = start
            while end < len(lines) and cells(lines[end]) is not None:
                end += 1
            return start, end
    raise ValueError(f"no table headed {' | '.join(COLUMNS)}")


def table_rows(page: Path = PAGE) -> list[dict[str, str]]:
    """The rows of the page's table, each a mapping of :data:`COLUMNS` to cells.

    Parameters
    ----------
    page : Path
        The page (``docs/benchmarks.md``).
    """
    lines = Path(page).read_text(encoding="utf-8").splitlines()
    start, end = _table(lines)
    return [dict(zip(COLUMNS, cells(line), strict=False)) for line in lines[start:end]]


def write(
    script: str,
    rows: Iterable[Row],
    *,
    machine: str,
    date: str,
    args: Iterable[str] = (),
    page: Path = PAGE,
) -> None:
    """Put a script's rows into the page's table, in place of those it wrote before.

    The new rows go where the script's first old row was, or at the table's end.

    Parameters
    ----------
    script : str
        The script's name without ``.py`` (``"bench_startup"``).
    rows : iterable of Row
        What it measured.
    machine : str
        The machine it ran on (:func:`machine`).
    date : str
        The day it ran (ISO 8601).
    args : iterable of str
        The arguments it was run with, named in the script cell.
    page : Path
        The page (``docs/benchmarks.md``).
    """
    rows = list(rows)
    if not re.fullmatch(r"[\w-]+", script):
        raise ValueError(f"script: a script's name without .py, got {script!r}")
    if not rows:
        raise ValueError(f"rows: {script} reported none")
    command = " ".join([f"benchmarks/{script}.py", *args])
    if "`" in command:
        raise ValueError(f"args: no backquote, got {list(args)!r}")
    page = Path(page)
    lines = page.read_text(encoding="utf-8").splitlines()
    start, end = _table(lines)
    body = lines[start:end]
    mine = [i for i, line in enumerate(body) if script_of(cells(line)[1]) == script]
    at = mine[0] if mine else len(body)
    kept = [line for i, line in enumerate(body) if i not in mine]
    at -= sum(1 for i in mine if i < at)
    new = [
        "| "
        + " | ".join(
            _escape(c) for c in (r.what, f"`{command}`", machine, date, r.result, r.target)
        )
        + " |"
        for r in rows
    ]
    lines[start:end] = kept[:at] + new + kept[at:]
    page.write_text("\n".join(lines) + "\n", encoding="utf-8")
