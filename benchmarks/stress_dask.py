"""The suite's Dask tests, run again and again under full CPU load: none may hang.

What is measured
----------------
``python -m pytest -m dask tests`` (the tests marked ``dask``: sweeps on a
``LocalCluster``, its only worker killed holding a chunk's result, a chunk
whose worker dies on every try, the driver's tasks held where no worker runs
them, addresses where no scheduler answers), run
``--runs`` times in a row, each in a fresh process of its own process group,
with a hard deadline of ``--deadline`` seconds.  Beside it, for the whole
time, ``--burners`` processes (default: one per core) spin at full speed, so
that the scheduler, its worker and the sweep's driver all compete for the CPU,
which is when a wait without a way out shows itself.

Each run ends as one of: **pass** (pytest exit 0), **failure** (any other
exit), or **hang** (killed at the deadline, its whole process group with it,
or a test stopped by ``pytest-timeout``, which the suite sets for every test).
The script prints each run's outcome and wall time, then the counts and the
slowest run; it exits 1 unless every run passed.

Run with ``python benchmarks/stress_dask.py [--runs N] [--deadline S]
[--burners K] [-k EXPR]`` from a clone with the test extra installed
(``pip install -e ".[test]"``); ``benchmarks/run.py`` writes the counts into
``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from _record import Row, report

ROOT = Path(__file__).resolve().parent.parent

#: What pytest-timeout prints when it stops a test.
_TIMEOUT_MARK = "+ Timeout +"


def _burners(k: int) -> list[subprocess.Popen]:
    spin = "while True:\n    pass\n"
    return [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(k)]


def _stop(proc: subprocess.Popen) -> None:
    """End ``proc`` and every process of its group (a test's Dask workers too)."""
    with_group = proc.pid
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(with_group, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=5)
            return
        except subprocess.TimeoutExpired:
            continue


def _run(argv: list[str], deadline: float, log: Path) -> tuple[str, float, str]:
    """One run of the tests: ``(outcome, wall seconds, last line of pytest)``."""
    start = time.monotonic()
    with log.open("w") as out:
        proc = subprocess.Popen(
            argv, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, start_new_session=True
        )
        try:
            code = proc.wait(timeout=deadline)
        except subprocess.TimeoutExpired:
            code = None
        finally:
            _stop(proc)  # what the run left behind, if anything
    wall = time.monotonic() - start
    text = log.read_text(errors="replace")
    lines = [line for line in text.splitlines() if line.strip()]
    last = lines[-1] if lines else ""
    if code is None:
        return "hang", wall, f"killed after {deadline:g} s"
    if _TIMEOUT_MARK in text:
        return "hang", wall, last
    return ("pass" if code == 0 else "failure"), wall, last


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20, help="runs of the tests (default: 20)")
    parser.add_argument(
        "--deadline", type=float, default=180.0, help="seconds a run may take (default: 180)"
    )
    parser.add_argument(
        "--burners", type=int, default=os.cpu_count() or 1, help="spinning processes"
    )
    parser.add_argument("-k", default=None, metavar="EXPR", help="pytest's -k, to narrow")
    parser.add_argument("--logs", type=Path, default=None, help="keep each run's output here")
    args = parser.parse_args(argv)
    if args.runs < 1 or not args.deadline > 0 or args.burners < 0:
        parser.error("need --runs >= 1, --deadline > 0 and --burners >= 0")

    tests = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "dask"]
    tests += ["-k", args.k] if args.k else []
    tests.append("tests")
    logs = args.logs or Path(os.environ.get("TMPDIR", "/tmp")) / f"stress_dask.{os.getpid()}"
    logs.mkdir(parents=True, exist_ok=True)
    print(f"{args.runs} runs of: {' '.join(tests[1:])}")
    print(f"each with a deadline of {args.deadline:g} s, beside {args.burners} burner(s)")
    results = []
    burners = _burners(args.burners)
    try:
        for i in range(1, args.runs + 1):
            outcome, wall, last = _run(tests, args.deadline, logs / f"run-{i:02d}.log")
            results.append((outcome, wall))
            print(f"run {i:2d}: {outcome:<7} {wall:6.1f} s  {last}", flush=True)
    finally:
        for proc in burners:
            proc.kill()
            proc.wait(timeout=5)
    walls = [w for _, w in results]
    counts = {k: sum(o == k for o, _ in results) for k in ("pass", "failure", "hang")}
    slowest = max(range(len(walls)), key=walls.__getitem__)
    print(
        f"{counts['pass']}/{len(results)} passed, {counts['failure']} failed, "
        f"{counts['hang']} hung; wall per run median {statistics.median(walls):.1f} s, "
        f"slowest {walls[slowest]:.1f} s (run {slowest + 1}); logs in {logs}"
    )
    hung = "none hung" if not counts["hang"] else f"{counts['hang']} hung"
    narrowed = f" -k '{args.k}'" if args.k else ""
    what = (
        f"the suite's Dask tests (`pytest -m dask{narrowed} tests`: sweeps on a "
        "`LocalCluster` with its worker killed, chunks and tasks that no worker runs, "
        f"addresses where no scheduler answers), {len(results)} runs in a row beside "
        f"{args.burners} spinning processes, each run with a {args.deadline:g} s deadline"
    )
    report(
        __file__,
        [
            Row(
                what,
                f"**{counts['pass']}/{len(results)} passed, {hung}**; a run took "
                f"{min(walls):.1f}–{max(walls):.1f} s (median {statistics.median(walls):.1f} s)",
                "every run passes, none hangs",
            )
        ],
    )
    return 0 if counts["pass"] == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
