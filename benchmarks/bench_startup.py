"""Start-up costs a user sees: ``visctrl --help``, and a compiled run in a new process.

What is measured
----------------
1. ``visctrl --help`` (``python -m visctrl --help``) in a fresh process, whole
   command, best of ``--repeats`` (target: at most 0.5 s).  Arguments are
   parsed before the simulation stack is imported.
2. A fresh process that builds the paper's kinematic loop, compiles it and runs
   it once (``visctrl.simulate(..., backend="compiled")``), timed from after
   importing the simulation stack to the end of the run: first with an empty JIT cache (the
   system C compiler runs), then in a second process that finds the cached
   object (target: at most 0.2 s).  The cache is a temporary folder
   (``VISCTRL_CACHE_DIR``), so the user's own is untouched.

Run with ``python benchmarks/bench_startup.py [--repeats N]``; ``benchmarks/run.py``
writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

from _record import Row, report

_RUN = """
import time
import visctrl
import visctrl.run.batch, visctrl.loops, visctrl.run.simulation  # the stack, before the clock
start = time.perf_counter()
r = visctrl.simulate(visctrl.Scenario.paper(), backend="compiled")
print(time.perf_counter() - start, r.metrics["err_final"])
"""


def _help_seconds() -> float:
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "visctrl", "--help"], check=True, capture_output=True)
    return time.perf_counter() - start


def _first_run(cache: str) -> tuple[float, float]:
    env = dict(os.environ, VISCTRL_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, "-c", _RUN], check=True, capture_output=True, text=True, env=env
    )
    wall, err = out.stdout.split()
    return float(wall), float(err)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    helps = [_help_seconds() for _ in range(args.repeats)]
    print(f"1. visctrl --help: best {min(helps):.3f} s of {args.repeats} (target <= 0.5 s)")
    cold, warm = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            cache = os.path.join(tmp, "jit")
            cold.append(_first_run(cache))
            warm.append(_first_run(cache))
    cold_s, warm_s = min(w for w, _ in cold), min(w for w, _ in warm)
    print(
        f"2. first compiled run of a new process, paper kinematic case, best of {args.repeats}:\n"
        f"   empty cache (compiles): {cold_s:.3f} s\n"
        f"   cached object:          {warm_s:.3f} s (target <= 0.2 s)\n"
        f"   final errors agree: {cold[0][1]:.3e} / {warm[0][1]:.3e} px"
    )
    best = f"best of {args.repeats}"
    report(
        __file__,
        [
            Row("`visctrl --help`", f"**{min(helps):.2f} s** ({best})", "≤ 0.5 s"),
            Row(
                "a new process's first compiled run of the paper's kinematic case, "
                "cached compile vs empty cache",
                f"**{warm_s:.2f} s** vs {cold_s:.2f} s ({best})",
                "≤ 0.2 s",
            ),
        ],
    )


if __name__ == "__main__":
    main()
