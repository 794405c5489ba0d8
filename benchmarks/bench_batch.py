"""Batches of compiled runs: a sweep against ``run_batch`` of its cases, and against a loop.

What is measured
----------------
The paper's kinematic case (``visctrl.Scenario.paper("kinematic")``, 6 s,
output step 1 ms) on the compiled back end, the ``--runs`` random cameras and
starts of ``random_cases(scenario, runs, seed=0)`` (1,000 by default), three
ways, interleaved a/b/c/a/b/c/... so that all share the machine's noise; the
best of ``--repeats`` is kept for each:

(a) **sweep**: :func:`visctrl.studies.sweep.run_sweep` of those cases into a
    temporary folder, without figures (``runs.csv`` and ``summary.json``
    written), as ``visctrl sweep --random`` runs them: each case is drawn as
    the sweep reads it, its scenario made from the override
    (``Scenario.replace``) and resolved to the compiled loop's vectors as the
    sweep goes;
(b) **batch**: one :func:`visctrl.run.batch.run_batch` call on the same runs
    as prebuilt scenarios (drawn and made outside the timed region), the
    sweep's chunk;
(c) **sequential**: the same scenarios one at a time, ``scenario_vectors`` +
    ``CompiledLoop.run`` + ``compute_metrics`` each (``bench_compiled.py``'s
    loop), the work (b) does per run;
(d) **batch of the overrides**: ``run_batch`` of the sweep's cases as they
    are, drawn beforehand, with ``base=``: the batch makes each scenario
    (``Scenario.replace``) as the sweep does.

The time ``Scenario.replace`` takes a run (made once, outside the timed
runs) is printed beside them: it is what (a) does that (b) does not, on the
thread that feeds the others.

Ratios: sweep / batch (target <= 1.1: the sweep's own per-run work, drawing
the cases, making their scenarios and writing the rows, overlaps the runs),
batch / sequential (target <= 0.55 on two free cores) and, for what the
sweep adds beyond making the scenarios, sweep / batch of the overrides.  The
script checks that (a) and (b) found the same converged and failed runs and
that (b) and (c) agree on every run's final error (1e-9 px).  The threads of
(a), (b) and (d) are ``run_batch``'s default, every core.  On a shared
machine other processes' jobs slow some calls down: for each call the script
reads how many cores other processes kept busy meanwhile (``/proc/stat``
less this process's own time), prints it, and says how many calls of each ran
with the machine quiet (under 0.1 of a core); the load average before and
after is printed too.

Run with ``python benchmarks/bench_batch.py [--runs N] [--repeats N]``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import inspect
import os
import tempfile
import time

from _record import Row, report

# The batch against the loop is timed exactly as in the compiled benchmark beside it.
from bench_compiled import compare, run_sequential

import visctrl
from visctrl.run.batch import compiled_for, default_threads, run_batch
from visctrl.studies.sweep import default_tol, random_cases, run_sweep

#: The sweep's chunk, which the batch takes too.
SWEEP_CHUNK = inspect.signature(run_sweep).parameters["chunk"].default

#: Other processes' CPU (cores, on average) below which a timed call counts as quiet.
QUIET = 0.1


def _runs(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values)


def _load() -> str:
    one, five, _ = os.getloadavg()
    return f"{one:.2f} (1 min), {five:.2f} (5 min)"


def _busy() -> float | None:
    """Seconds of CPU every process has used so far (``/proc/stat``), or None off Linux."""
    try:
        with open("/proc/stat") as fh:
            fields = [float(v) for v in fh.readline().split()[1:]]
    except OSError:
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle, iowait
    return (sum(fields[:8]) - idle) / os.sysconf("SC_CLK_TCK")


def timed(fn):
    """``(seconds, others, result)`` of ``fn()``: ``others`` is the cores other processes
    kept busy meanwhile, on average (None where it cannot be read)."""
    busy, own, start = _busy(), time.process_time(), time.perf_counter()
    out = fn()
    wall = time.perf_counter() - start
    own = time.process_time() - own
    others = None if busy is None else max(0.0, (_busy() - busy - own) / wall)
    return wall, others, out


def run_swept(base, cases, varied, folder: str) -> dict:
    """``run_sweep`` into a new sub-folder of ``folder``; its counts."""
    out = tempfile.mkdtemp(dir=folder)
    summary = run_sweep(base, cases, varied, os.path.join(out, "sweep"), figures=False)
    return {k: summary[k] for k in ("runs", "converged", "failed")}


def run_scenarios(scenarios, tol: float) -> tuple[dict, list]:
    """``run_batch`` of prebuilt scenarios; ``(counts, results)``.

    The counts are the sweep's; the results, each run's metrics or its error,
    those of ``bench_compiled.run_sequential``.
    """
    runs = run_batch(compiled_for(scenarios[0]), scenarios, chunk=SWEEP_CHUNK)
    failed = sum(not r.ok for r in runs)
    converged = sum(r.ok and r.metrics["err_final"] <= tol for r in runs)
    counts = {"runs": len(runs), "converged": converged, "failed": failed}
    return counts, [r.metrics if r.ok else r.error for r in runs]


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000, help="runs of each batch")
    parser.add_argument("--repeats", type=int, default=7, help="repetitions (best kept)")
    args = parser.parse_args(argv)
    if args.runs < 1 or args.repeats < 1:
        parser.error("--runs and --repeats must be at least 1")
    n = args.runs
    base = visctrl.Scenario.paper("kinematic")
    varied, cases = random_cases(base, n, seed=0)  # the sweep draws them as it reads them
    start = time.perf_counter()
    scenarios = [base.replace(**o) for o in cases]  # the batch is given them
    replace_ms = 1e3 * (time.perf_counter() - start) / n
    overrides = list(cases)
    tol = default_tol(base)
    compiled = compiled_for(base)
    load_before = _load()

    runs = {
        "a": lambda: run_swept(base, cases, varied, folder),
        "b": lambda: run_scenarios(scenarios, tol),
        "c": lambda: run_sequential(compiled, scenarios)[1],
        "d": lambda: run_batch(compiled, overrides, base=base, chunk=SWEEP_CHUNK, collect=False),
    }
    times = {key: [] for key in runs}
    others = {key: [] for key in runs}
    out = {}
    with tempfile.TemporaryDirectory(prefix="bench_batch_") as folder:
        # Warm-up: the compiled loop, its mapped functions and buffers for every chunk size.
        run_scenarios(scenarios, tol)
        run_sequential(compiled, scenarios[: min(n, 8)])
        for _ in range(args.repeats):
            for key, fn in runs.items():
                wall, busy, out[key] = timed(fn)
                times[key].append(wall)
                others[key].append(busy)
    swept, (batched, res_batch), res_seq = out["a"], out["b"], out["c"]
    if swept != batched:
        raise AssertionError(f"the sweep and the batch of its cases differ: {swept} / {batched}")
    worst, failed = compare(res_batch, res_seq)
    if worst > 1e-9:
        raise AssertionError(f"err_final differs by up to {worst:.3e} px, batch and sequential")
    # Other processes only ever slow a call down: the best of each is the one
    # least slowed; how many ran with the machine quiet is said beside it.
    best = {key: min(times[key]) for key in runs}
    quiet = {key: sum(o is not None and o < QUIET for o in others[key]) for key in runs}
    r_sweep, r_batch, r_own = best["a"] / best["b"], best["b"] / best["c"], best["a"] / best["d"]
    threads = default_threads()
    print(
        f"{n} random cameras and starts of the kinematic paper case (6 s), compiled, "
        f"{threads} threads, best of {args.repeats} (interleaved)"
    )
    print(f"   load average before: {load_before}; after: {_load()}")
    labels = {
        "a": "(a) sweep, cases drawn as read",
        "b": "(b) run_batch of scenarios    ",
        "c": "(c) sequential                ",
        "d": "(d) run_batch of the overrides",
    }
    for key, label in labels.items():
        print(
            f"   {label} {best[key]:7.2f} s   runs [s]: {_runs(times[key])}   "
            f"others' cores: {_runs(o for o in others[key] if o is not None)}"
        )
    calm = min(quiet.values())
    print(f"   quiet calls (others under {QUIET:g} of a core): {quiet}")
    print(f"   Scenario.replace: {replace_ms:.3f} ms a run")
    print(f"   sweep / batch:                {r_sweep:.3f}   (target <= 1.1)")
    print(f"   batch / sequential:           {r_batch:.3f}   (target <= 0.55 on 2 free cores)")
    print(f"   sweep / batch of overrides:   {r_own:.3f}")
    print(f"   sweep: {swept}; batch vs sequential: err_final within {worst:.1e} px")
    load = (
        f"best of {args.repeats}, interleaved; at least {calm} of the {args.repeats} calls of "
        f"each ran while other processes kept under {QUIET:g} of a core busy"
    )
    rows = [
        Row(
            f"sweep of {n:,} random cameras and starts (`run_sweep`) vs `run_batch` of the "
            f"same runs as scenarios, 6 s kinematic paper case, {threads} threads",
            f"**{r_sweep:.2f}×** ({best['a']:.2f} s vs {best['b']:.2f} s, "
            f"{load}; `Scenario.replace` {replace_ms:.2f} ms a run; "
            f"against `run_batch` of the overrides, which makes the scenarios too, {r_own:.2f}×)",
            "≤ 1.1×",
        ),
        Row(
            f"the batch above (`run_batch`, {threads} threads) vs the same {n:,} runs one at a "
            "time, in the same run",
            f"**{r_batch:.2f}×** ({best['b']:.2f} s vs {best['c']:.2f} s, as above; "
            f"{failed} failed run{'' if failed == 1 else 's'} on both)",
            "≤ 0.55× on 2 free cores",
        ),
    ]
    report(__file__, rows)


if __name__ == "__main__":
    main()
