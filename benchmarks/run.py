"""Run the benchmark scripts and write what they measured into ``docs/benchmarks.md``.

Every ``bench_*.py`` and ``stress_*.py`` beside this file reports its figures
through ``_record.report``; this runs them, each in a process of its own, one
after the other, and with ``--write`` puts each script's rows into the page's
table as soon as it finishes (in place of the rows it wrote before, with this
machine and today's date). A script that fails, or reports nothing, leaves its
rows as they were.

Usage::

    python benchmarks/run.py --list
    python benchmarks/run.py [--only NAME ...] [--write] [-- ARGS ...]

``ARGS`` after ``--`` go to every script run (so give one ``--only``); the
script cell of its rows then names them, since the figures are those of that
run and not of the script's defaults.
"""

from __future__ import annotations

import argparse
import ast
import datetime
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import _record  # noqa: E402


def scripts(folder: Path = HERE) -> dict[str, Path]:
    """The benchmark scripts in ``folder`` by name: ``bench_*.py``, then ``stress_*.py``.

    Parameters
    ----------
    folder : Path
        Where the scripts are.
    """
    found = sorted(folder.glob("bench_*.py")) + sorted(folder.glob("stress_*.py"))
    return {p.stem: p for p in found}


def summary(path: Path) -> str:
    """The first line of a script's docstring."""
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    return doc.strip().splitlines()[0] if doc.strip() else ""


def run_script(path: Path, args: list[str]) -> tuple[int, list[_record.Row]]:
    """Run one script in a process of its own; its exit status and the rows it reported.

    Parameters
    ----------
    path : Path
        The script.
    args : list of str
        Its arguments.
    """
    with tempfile.TemporaryDirectory(prefix="visctrl_bench_") as tmp:
        rows_file = Path(tmp) / "rows.jsonl"
        # _record sits beside this file, wherever the script is.
        path_env = os.pathsep.join(filter(None, [str(HERE), os.environ.get("PYTHONPATH")]))
        env = {**os.environ, _record.ROWS_ENV: str(rows_file), "PYTHONPATH": path_env}
        code = subprocess.run([sys.executable, str(path), *args], env=env, check=False).returncode
        reported = _record.read_reported(rows_file)
    return code, reported.get(path.stem, [])


def main(argv: list[str] | None = None) -> int:
    """Run the chosen scripts; 0 when every one reported its rows."""
    argv = list(sys.argv[1:] if argv is None else argv)
    passed: list[str] = []
    if "--" in argv:
        k = argv.index("--")
        argv, passed = argv[:k], argv[k + 1 :]
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--list", action="store_true", help="list the scripts and stop")
    ap.add_argument(
        "--only", action="append", default=[], metavar="NAME", help="run NAME only (repeatable)"
    )
    ap.add_argument("--write", action="store_true", help="write the rows into the page")
    ap.add_argument("--page", type=Path, default=_record.PAGE, help="the page to write")
    ap.add_argument("--dir", type=Path, default=HERE, help="where the scripts are")
    args = ap.parse_args(argv)
    found = scripts(args.dir)
    if args.list:
        for name, path in found.items():
            print(f"{name:20} {summary(path)}")
        return 0
    names = [n.removesuffix(".py") for part in args.only for n in part.split(",") if n]
    unknown = [n for n in names if n not in found]
    if unknown:
        ap.error(f"--only: no script {', '.join(unknown)} (--list lists them)")
    if passed and len(names) != 1:
        ap.error("arguments after -- go to one script: give one --only")
    chosen = names or list(found)
    if args.write:
        _record.table_rows(args.page)  # the page has the table, before hours of work
    where, today = _record.machine(), datetime.date.today().isoformat()
    failed = []
    for name in chosen:
        print(f"== {name} {' '.join(passed)}".rstrip(), flush=True)
        start = time.monotonic()
        code, rows = run_script(found[name], passed)
        took = time.monotonic() - start
        if not rows:
            failed.append(name)
            print(f"== {name}: exit {code}, no rows reported; its rows are left as they were")
            continue
        if code != 0:
            print(f"== {name}: exit {code} (its figures are written all the same)")
        if args.write:
            _record.write(name, rows, machine=where, date=today, args=passed, page=args.page)
        print(f"== {name}: {len(rows)} row(s){' written' if args.write else ''}, {took:.0f} s")
    if failed:
        print(f"no rows from: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
