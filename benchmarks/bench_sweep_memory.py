"""Peak memory of ``visctrl sweep`` against its number of runs: a sweep streams.

What is measured
----------------
``visctrl sweep SCENARIO --random N --seed 0`` for a small and a large ``N``
(default 1,000 and 100,000), each in a fresh process (``python -c``, started
with an argument list, no shell), which reports its own peak resident set size
(``resource.getrusage(RUSAGE_SELF).ru_maxrss``) and the command's wall time.
The scenario is the paper's kinematic case (``examples/paper_kinematic.toml``)
with a short horizon, ``duration = 0.5`` s by default, on the compiled back end
(the only one ``sweep`` uses), with the figures written as usual.  A warm-up
sweep of 10 runs first fills a private JIT cache (``VISCTRL_CACHE_DIR`` in a
temporary folder), so that neither measured sweep runs the C compiler.

Target: peak RSS of the large sweep at most 1.2 times that of the small one.
What still grows with ``N`` is the running summary, 4 bytes per run
(``float32`` final errors; 8 with a theta grid), and ``runs.csv`` on disk.

Run with ``python benchmarks/bench_sweep_memory.py [--small N] [--large N]
[--duration S] [--no-figures]``; the large sweep takes a few minutes.
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from _record import Row, report

_CHILD = """
import json, resource, sys, time
from visctrl.cli.app import main
start = time.perf_counter()
code = main(sys.argv[1:])
wall = time.perf_counter() - start
rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"code": code, "wall_s": wall, "maxrss_kib": rss}))
"""

_EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "paper_kinematic.toml"


def _scenario(folder: Path, duration: float) -> Path:
    text = _EXAMPLE.read_text()
    if "[simulation]" in text:
        raise SystemExit(f"{_EXAMPLE}: has a [simulation] table; update this benchmark")
    path = folder / "scenario.toml"
    path.write_text(text + f"\n[simulation]\nduration = {duration!r}\n")
    return path


def _sweep(scenario: Path, out: Path, n: int, env: dict, figures: bool) -> dict:
    argv = [sys.executable, "-c", _CHILD, "sweep", str(scenario), "--out", str(out)]
    argv += ["--random", str(n), "--seed", "0"]
    if not figures:
        argv.append("--no-figures")
    proc = subprocess.run(argv, capture_output=True, text=True, env=env, check=False)
    lines = proc.stdout.strip().splitlines()
    if proc.returncode != 0 or not lines:
        raise SystemExit(f"sweep of {n} runs failed ({proc.returncode}):\n{proc.stderr}")
    result = json.loads(lines[-1])
    if result["code"] not in (0, 3):  # 3: some runs failed, which a random sweep may have
        raise SystemExit(f"sweep of {n} runs exited {result['code']}:\n{proc.stderr}")
    result["line"] = lines[-2] if len(lines) > 1 else ""
    return result


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--small", type=int, default=1000, help="runs of the small sweep")
    parser.add_argument("--large", type=int, default=100_000, help="runs of the large sweep")
    parser.add_argument("--duration", type=float, default=0.5, help="horizon of each run (s)")
    parser.add_argument("--no-figures", action="store_true", help="skip the figures")
    args = parser.parse_args(argv)
    if not 1 <= args.small <= args.large:
        parser.error("need 1 <= --small <= --large")
    if not args.duration > 0:
        parser.error("--duration must be > 0")

    work = Path(tempfile.mkdtemp(prefix="bench_sweep_memory_"))
    try:
        env = dict(os.environ, VISCTRL_CACHE_DIR=str(work / "jit"))
        scenario = _scenario(work, args.duration)
        _sweep(scenario, work / "warm-up", 10, env, figures=False)
        results = {}
        for n in (args.small, args.large):
            results[n] = r = _sweep(scenario, work / f"sweep-{n}", n, env, not args.no_figures)
            size = (work / f"sweep-{n}" / "runs.csv").stat().st_size
            print(
                f"{n:>9} runs: peak RSS {r['maxrss_kib'] / 1024:8.1f} MiB, "
                f"wall {r['wall_s']:7.1f} s ({1e3 * r['wall_s'] / n:.2f} ms/run), "
                f"runs.csv {size / 1e6:.1f} MB"
            )
            print(f"           {r['line']}")
        small, large = results[args.small], results[args.large]
        ratio = large["maxrss_kib"] / small["maxrss_kib"]
        extra = (large["maxrss_kib"] - small["maxrss_kib"]) * 1024 / (args.large - args.small or 1)
        print(
            f"peak RSS ratio {args.large} / {args.small} runs: {ratio:.3f} (target <= 1.2); "
            f"{extra:.1f} bytes per extra run"
        )
        figures = "without figures" if args.no_figures else "with figures"
        report(
            __file__,
            [
                Row(
                    f"random sweep of {args.large:,} runs vs {args.small:,} "
                    f"({args.duration:g} s horizon), peak memory, {figures}",
                    f"**{ratio:.2f}×** ({large['maxrss_kib'] / 1024:.0f} vs "
                    f"{small['maxrss_kib'] / 1024:.0f} MiB)",
                    "≤ 1.2×",
                )
            ],
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
