"""The test suite's size and wall time, as a contributor runs it.

What is measured
----------------
``python -m pytest -q -p no:cacheprovider`` from the repository's root, in a
process of its own, with the project's own settings (``pyproject.toml``: the
``tests`` folder and the package's doctests), timed whole. The ``test`` extra
must be installed (``pip install -e ".[test]"``). The script prints pytest's
closing line and the wall time; it exits with pytest's status.

Run with ``python benchmarks/bench_suite.py [PYTEST ARGS ...]``; ``benchmarks/run.py``
writes its row into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

from _record import Row, report

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    command = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *argv]
    start = time.perf_counter()
    proc = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    last = lines[-1].strip("= ") if lines else "no output"
    print(proc.stdout[-4000:], end="")
    print(f"pytest exit {proc.returncode}: {last}; {wall:.0f} s")
    counts = re.findall(r"(\d+) (passed|failed|skipped|errors?|xfailed|deselected)", last)
    if not counts:
        print(proc.stderr[-4000:], file=sys.stderr)
        return proc.returncode or 1
    told = ", ".join(f"{n} {kind}" for n, kind in counts)
    minutes, seconds = divmod(round(wall), 60)
    narrowed = f" `{' '.join(argv)}`" if argv else ""
    report(
        __file__,
        [
            Row(
                f"the test suite (`pytest`{narrowed} from the repository's root, `test` extra)",
                f"**{told}** in {minutes} min {seconds} s",
            )
        ],
    )
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
