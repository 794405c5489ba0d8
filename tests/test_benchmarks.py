"""The benchmark scripts write their figures into docs/benchmarks.md, through run.py.

No timing is asserted: the scripts here are stand-ins that report fixed rows.
"""

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
PAGE = ROOT / "docs" / "benchmarks.md"

sys.path.insert(0, str(BENCH))
import _record  # noqa: E402

sys.path.remove(str(BENCH))

FAKE = '''"""A stand-in benchmark."""
import sys
from _record import Row, report

args = sys.argv[1:]
report(__file__, [Row("fake work, {what}", "**{result}×** (a | b)", "≤ 2×")] * {rows})
sys.exit(int(args[0]) if args else 0)
'''


def fake(folder: Path, name: str, *, what="once", result="1.50", rows=1) -> None:
    (folder / f"{name}.py").write_text(FAKE.format(what=what, result=result, rows=rows))


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(BENCH / "run.py"), *args],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


@pytest.fixture
def page(tmp_path):
    copy = tmp_path / "benchmarks.md"
    shutil.copy(PAGE, copy)
    return copy


def test_run_writes_a_scripts_rows_with_machine_and_date(tmp_path, page):
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "bench_fake")
    before = _record.table_rows(page)
    proc = run("--dir", str(scripts), "--page", str(page), "--write")
    assert proc.returncode == 0, proc.stderr
    rows = _record.table_rows(page)
    assert rows[: len(before)] == before  # the measured rows are kept
    (new,) = rows[len(before) :]
    assert new["what"] == "fake work, once"
    assert new["script"] == "`benchmarks/bench_fake.py`"
    assert new["machine"] == _record.machine()
    assert re.fullmatch(r"\d{4}-\d\d-\d\d", new["date"])
    assert new["result"] == r"**1.50×** (a \| b)"  # a pipe in a cell is escaped
    assert new["target"] == "≤ 2×"


def test_a_script_run_again_replaces_its_rows_in_place(tmp_path, page):
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "bench_a", rows=2)
    fake(scripts, "bench_b", what="b")
    assert run("--dir", str(scripts), "--page", str(page), "--write").returncode == 0
    first = _record.table_rows(page)
    fake(scripts, "bench_a", result="0.75", rows=1)
    proc = run("--dir", str(scripts), "--page", str(page), "--write", "--only", "bench_a")
    assert proc.returncode == 0, proc.stderr
    rows = _record.table_rows(page)
    assert len(rows) == len(first) - 1
    mine = [r for r in rows if _record.script_of(r["script"]) == "bench_a"]
    assert [r["result"] for r in mine] == [r"**0.75×** (a \| b)"]
    # in the place of the old ones, before bench_b's
    names = [_record.script_of(r["script"]) for r in rows]
    assert names.index("bench_a") < names.index("bench_b")


def test_arguments_are_named_in_the_script_cell(tmp_path, page):
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "bench_fake")
    proc = run("--dir", str(scripts), "--page", str(page), "--write", "--only", "bench_fake")
    assert proc.returncode == 0
    proc = run(
        "--dir", str(scripts), "--page", str(page), "--write", "--only", "bench_fake", "--", "0"
    )
    assert proc.returncode == 0, proc.stderr
    cells = [r["script"] for r in _record.table_rows(page) if "bench_fake" in r["script"]]
    assert cells == ["`benchmarks/bench_fake.py 0`"]


def test_a_script_that_reports_nothing_leaves_its_rows(tmp_path, page):
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    (scripts / "bench_startup.py").write_text("raise SystemExit(3)\n")
    before = page.read_text()
    proc = run("--dir", str(scripts), "--page", str(page), "--write")
    assert proc.returncode == 1
    assert "no rows" in proc.stdout
    assert page.read_text() == before


def test_dry_run_and_list_leave_the_page_alone(tmp_path, page):
    scripts = tmp_path / "scripts"
    scripts.mkdir()
    fake(scripts, "bench_fake")
    fake(scripts, "stress_fake")
    before = page.read_text()
    proc = run("--dir", str(scripts), "--page", str(page))
    assert proc.returncode == 0
    assert "fake work, once" in proc.stdout
    proc = run("--dir", str(scripts), "--list")
    assert proc.stdout.split()[::4] == ["bench_fake", "stress_fake"]
    assert page.read_text() == before


def test_unknown_names_and_stray_arguments_are_refused(tmp_path):
    assert "no script nowhere" in run("--only", "nowhere").stderr
    proc = run("--only", "bench_startup", "--only", "bench_blocks", "--", "--repeats", "1")
    assert proc.returncode == 2 and "one --only" in proc.stderr


def test_every_script_reports_and_has_rows_on_the_page():
    listed = run("--list").stdout.split("\n")
    names = sorted(line.split()[0] for line in listed if line.strip())
    assert names == sorted(p.stem for p in [*BENCH.glob("bench_*.py"), *BENCH.glob("stress_*.py")])
    on_page = {_record.script_of(r["script"]) for r in _record.table_rows(PAGE)}
    for name in names:
        assert "report(" in (BENCH / f"{name}.py").read_text(), name
        assert name in on_page, name
    assert on_page <= set(names)  # no row of a script that is gone


def test_a_row_is_one_line_of_text():
    with pytest.raises(ValueError, match="result: one line"):
        _record.Row("what", "two\nlines")
    with pytest.raises(TypeError, match="what"):
        _record.Row("", "result")
    assert _record.sci(1.4e-10) == "1.4e-10" and _record.sci(0.0) == "0"
