"""The compiled loop's size does not depend on the run: compile time and memory.

What is measured
----------------
The paper's kinematic case compiled (``CompiledLoop.prepare``: CasADi code
generation and the system C compiler) and run for 6 s and 600 s at one RK4
sub-step per output step, and for 6 s at 100 sub-steps.  Each configuration
runs in a fresh Python process with an empty JIT cache, so that its compile
time and its peak resident memory (``ru_maxrss``) are its own (the simulation
stack is imported before the clock starts):

- compile time, and peak memory once compiled (before the run): the compiled
  code is one chunk of RK4 steps whose start, step and count are runtime data,
  so both must agree within 1.5x across the configurations;
- run time, and peak memory after the run: only the kept outputs and states
  grow with the duration, and the run time with the number of RK4 steps
  (the script prints the time per step, which should be flat; a run that
  keeps an output at every step pays a little more per step for it).

Run with ``python benchmarks/bench_compile_size.py``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from _record import Row, report

CONFIGS = [(6.0, 1), (600.0, 1), (6.0, 100)]


def child(duration: float, substeps: int) -> dict:
    """Compile and run one configuration in this process; return its figures."""
    import visctrl
    import visctrl.backends.compiled
    import visctrl.loops  # the simulation stack, imported before the clock starts

    sc = visctrl.Scenario.paper().replace(simulation={"duration": duration})
    start = time.perf_counter()
    c = visctrl.compile(visctrl.kinematic_loop(sc))
    c.prepare()
    compile_s = time.perf_counter() - start
    # An object is named NAME-KEY-DIGEST.so: KEY hashes its C source and compiler, DIGEST
    # its own bytes, which differ from one build to the next.
    cache = visctrl.backends.jit.cache_dir()
    objects = sorted(p.name.rsplit("-", 1)[0] for p in cache.glob("*.so"))
    compiled_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    T = sc.simulation.time
    start = time.perf_counter()
    _, signals, _ = c.run(T, substeps=substeps)
    run_s = time.perf_counter() - start
    return {
        "duration": duration,
        "substeps": substeps,
        "compile_s": compile_s,
        "compiled_rss_mb": compiled_rss,
        "run_s": run_s,
        "steps": (T.size - 1) * substeps,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        "err_final": float(abs(signals["xs[0]"][-1] - signals["xsd[0]"][-1])),
        "objects": objects,
    }


def main(repeats: int = 3) -> None:
    best: dict = {}
    for _ in range(repeats):  # interleaved, so that all share the machine's noise
        for duration, substeps in CONFIGS:
            # An empty JIT cache each time, so that every configuration compiles.
            with tempfile.TemporaryDirectory() as tmp:
                env = dict(os.environ, VISCTRL_CACHE_DIR=os.path.join(tmp, "jit"))
                out = subprocess.run(
                    [sys.executable, __file__, "--child", str(duration), str(substeps)],
                    check=True,
                    capture_output=True,
                    text=True,
                    env=env,
                )
            r = json.loads(out.stdout.strip().splitlines()[-1])
            old = best.get((duration, substeps))
            if old is not None:
                for key in ("compile_s", "run_s", "compiled_rss_mb", "peak_rss_mb"):
                    r[key] = min(r[key], old[key])
            best[(duration, substeps)] = r
    rows = [best[c] for c in CONFIGS]
    print(
        f"compiled paper kinematic case, each configuration in a fresh process, "
        f"best of {repeats} (interleaved)"
    )
    print(
        f"{'duration':>9} {'substeps':>8} {'compile s':>10} {'RSS compiled MB':>16} "
        f"{'run s':>8} {'us/step':>8} {'RSS peak MB':>12}"
    )
    for r in rows:
        print(
            f"{r['duration']:9g} {r['substeps']:8d} {r['compile_s']:10.3f} "
            f"{r['compiled_rss_mb']:16.1f} {r['run_s']:8.3f} {1e6 * r['run_s'] / r['steps']:8.3f} "
            f"{r['peak_rss_mb']:12.1f}"
        )
    c = [r["compile_s"] for r in rows]
    m = [r["compiled_rss_mb"] for r in rows]
    print(f"compile time max/min: {max(c) / min(c):.2f}x (target <= 1.5x)")
    names = {tuple(r["objects"]) for r in rows}
    print(
        f"compiled objects (by the hash of their C source): {sorted(names)[0]}; "
        f"{'the same code in every configuration' if len(names) == 1 else 'DIFFERENT code'}"
    )
    print(f"memory once compiled max/min: {max(m) / min(m):.2f}x (target <= 1.5x)")
    per = [r["run_s"] / r["steps"] for r in rows]
    print(
        f"run time per RK4 step, 600 s against 6 s (one output per step in both): "
        f"{per[1] / per[0]:.2f}x; 100 sub-steps against 1 (outputs kept every 100th step): "
        f"{per[2] / per[0]:.2f}x (linear in the steps: ~1 or below)"
    )
    same = "the same compiled object" if len(names) == 1 else "**different compiled objects**"
    report(
        __file__,
        [
            Row(
                "compiling the paper loop for 6 s and 600 s, 1 and 100 sub-steps",
                f"{same} in all three; compile time within **{max(c) / min(c):.2f}×**, memory "
                f"once compiled within **{max(m) / min(m):.2f}×** ({max(m):.0f} MB); time per "
                f"RK4 step {per[1] / per[0]:.2f}× and {per[2] / per[0]:.2f}× that of 6 s "
                f"(best of {repeats})",
                "≤ 1.5×",
            )
        ],
    )


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--child":
        print(json.dumps(child(float(sys.argv[2]), int(sys.argv[3]))))
    else:
        main()
