"""Speed of visctrl's compiled back end: one run, a batch of runs, and a random sweep.

What is measured
----------------
1. **Single run.**  The paper's kinematic case (``visctrl.Scenario.paper("kinematic")``,
   6 s, output step 1 ms) on the same closed loop through both back ends (``docs/design.md`` §3):

   (a) python-control: ``visctrl.kinematic_loop(scenario)`` integrated by one
       :func:`control.input_output_response` call with ``solve_ivp_method="DOP853"``
       and ``rtol = atol = 1e-9``;
   (b) compiled: ``visctrl.run.batch.compiled_for(scenario)``, then
       ``CompiledLoop.run`` (fixed-step RK4 through ``casadi`` ``mapaccum``) with
       the scenario's initial state, parameters and substeps.

   Only the simulation call is timed.  The one-off cost of compiling (b) — the
   first ``CompiledLoop.prepare`` call, which generates C code and runs the
   system compiler when JIT is on — is reported on its own line, and (b) is
   called once as a warm-up before the timed runs.  The script prints the best
   of ``--repeats`` for each, the speed-up (a)/(b) (target >= 150) and the
   largest ``|xs_a - xs_b|`` as a check that both back ends ran the same loop.

2. **Batch.**  ``--batch-runs`` runs of the kinematic paper case with varied
   cameras (``theta`` evenly spread over (-180, 180] degrees, ``scale`` and
   ``depth`` within +-10 % of the paper's), as prebuilt :class:`visctrl.Scenario`
   objects (``Scenario.replace`` happens outside every timed region):

   (batch)      one :func:`visctrl.run.batch.run_batch` call (``casadi`` ``map`` on
                every core, chunks of 32);
   (sequential) a Python loop doing, per run, ``scenario_vectors`` +
                ``CompiledLoop.run`` + :func:`visctrl.compute_metrics`, i.e. the
                same work ``run_batch`` does per run, one run at a time.

   Both give the same metrics; the script checks that every run's ``err_final``
   (and which runs failed) agree, and prints the best wall times and the ratio
   batch/sequential (target <= 0.6 on a two-core machine).  Both sides are
   warmed up once before the timed repetitions.

3. **Sweep.**  ``visctrl.studies.sweep.random_cases(scenario, --sweep-runs, seed=0)`` (random
   cameras and start configurations; timed apart) and one
   :func:`visctrl.studies.sweep.run_sweep` call into a temporary directory without
   figures; the script prints its wall time and the converged / failed counts of
   the returned summary.  The sweep is run once (it is the long part).

The repetitions of 1 and 2 are interleaved a/b/a/b/... so that both sides share
the machine's noise, and the best of ``--repeats`` is kept for each.

Run with ``python benchmarks/bench_compiled.py [--repeats N] [--batch-runs N]
[--sweep-runs N]`` (``--sweep-runs 0`` skips the sweep);
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time

import numpy as np
from _record import Row, report, sci

# The python-control side is timed exactly as in the blocks benchmark beside it.
from bench_blocks import METHOD, RTOL
from bench_blocks import run as run_control

import visctrl
import visctrl.run.batch
import visctrl.studies.sweep

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0  # low-discrepancy offsets for scale and depth


def _runs(values) -> str:
    return ", ".join(f"{v:.4g}" for v in values)


# ----------------------------------------------------------------------------- 1. single run
def run_compiled(c, T: np.ndarray, x0: np.ndarray, p: np.ndarray, substeps: int):
    """One timed ``CompiledLoop.run`` call; returns ``(seconds, (time, signals, states))``."""
    start = time.perf_counter()
    out = c.run(T, x0=x0, p=p, substeps=substeps)
    return time.perf_counter() - start, out


def bench_single(scenario: visctrl.Scenario, repeats: int) -> Row:
    T = scenario.simulation.time
    substeps = scenario.simulation.substeps

    loop = visctrl.kinematic_loop(scenario)
    x0_a = visctrl.initial_state(loop)

    start = time.perf_counter()
    c = visctrl.run.batch.compiled_for(scenario)
    fuse_s = time.perf_counter() - start
    start = time.perf_counter()
    c.prepare()
    compile_s = time.perf_counter() - start
    x0_b, p_b = visctrl.run.batch.scenario_vectors(c, scenario)
    substeps = substeps or c.substeps_for(T[1] - T[0], x0=x0_b, p=p_b)
    run_compiled(c, T, x0_b, p_b, substeps)  # warm-up (Runner buffers, caches)

    times_a, times_b = [], []
    resp_a = out_b = None
    for _ in range(repeats):
        wall, resp_a = run_control(loop, T, x0_a)
        times_a.append(wall)
        wall, out_b = run_compiled(c, T, x0_b, p_b, substeps)
        times_b.append(wall)

    best_a, best_b = min(times_a), min(times_b)
    _, signals_b, _ = out_b
    dxs = max(float(np.max(np.abs(resp_a.outputs[k] - signals_b[k]))) for k in ("xs[0]", "xs[1]"))
    print(
        f"1. single run: kinematic paper case, {T[-1] - T[0]:g} s, {T.size} output points, "
        f"best of {repeats} (interleaved)"
    )
    print(f"   compiled loop: jit = {c.jit}, substeps = {substeps}")
    print(
        f"   one-off: compiled_for (fuse blocks) {fuse_s:.3f} s, "
        f"first prepare() (JIT compile) {compile_s:.3f} s"
    )
    print(
        f"   (a) python-control {METHOD} rtol=atol={RTOL:g}: {best_a * 1e3:9.2f} ms   "
        f"runs [ms]: {_runs(1e3 * np.array(times_a))}"
    )
    print(
        f"   (b) compiled RK4:                     {best_b * 1e3:9.3f} ms   "
        f"runs [ms]: {_runs(1e3 * np.array(times_b))}"
    )
    print(f"   speed-up (a)/(b): {best_a / best_b:.0f}x   (target >= 150)")
    print(f"   max |xs_a - xs_b| = {dxs:.3e} px")
    return Row(
        "compiled loop vs visctrl's python-control back end, kinematic paper case "
        f"({T[-1] - T[0]:g} s)",
        f"{best_b * 1e3:.1f} ms vs {best_a:.2f} s: **{best_a / best_b:.0f}×** (best of {repeats}; "
        f"`xs` {sci(dxs)} px apart)",
        "≥ 150×",
    )


# ----------------------------------------------------------------------------- 2. batch
def camera_scenarios(base: visctrl.Scenario, n: int) -> list[visctrl.Scenario]:
    """``n`` copies of ``base`` with ``theta`` evenly over (-180, 180] and scale/depth +-10 %."""
    cam = base.camera
    out = []
    for k in range(n):
        theta = 180.0 - 360.0 * k / n
        scale = cam.scale * (0.9 + 0.2 * ((k * GOLDEN) % 1.0))
        depth = cam.depth * (0.9 + 0.2 * ((k * GOLDEN * GOLDEN) % 1.0))
        out.append(base.replace(camera={"theta_deg": theta, "scale": scale, "depth": depth}))
    return out


def run_sequential(c, scenarios: list[visctrl.Scenario]) -> tuple[float, list]:
    """Per run ``scenario_vectors`` + ``run`` + ``compute_metrics``; ``(seconds, results)``.

    Each result is the run's metrics, or the error message of a failed run.
    """
    start = time.perf_counter()
    results = []
    for s in scenarios:
        sim = s.simulation
        x0, p = visctrl.run.batch.scenario_vectors(c, s)
        t0 = time.perf_counter()
        try:
            t, signals, _ = c.run(sim.time, x0=x0, p=p, substeps=sim.substeps)
        except visctrl.SimulationError as err:
            results.append(str(err))
            continue
        wall = time.perf_counter() - t0
        results.append(visctrl.compute_metrics(t, signals, s, wall_s=wall, backend="compiled"))
    return time.perf_counter() - start, results


def run_batched(c, scenarios: list[visctrl.Scenario]) -> tuple[float, list]:
    """One ``run_batch`` call; ``(seconds, results)`` as :func:`run_sequential`."""
    start = time.perf_counter()
    runs = visctrl.run.batch.run_batch(c, scenarios)
    wall = time.perf_counter() - start
    return wall, [r.metrics if r.ok else r.error for r in runs]


def compare(batch: list, seq: list) -> tuple[float, int]:
    """Largest ``|err_final|`` difference over the runs, and how many runs failed."""
    if len(batch) != len(seq):
        raise AssertionError(f"run counts differ: {len(batch)} vs {len(seq)}")
    worst, failed = 0.0, 0
    for i, (a, b) in enumerate(zip(batch, seq, strict=True)):
        if isinstance(a, str) or isinstance(b, str):
            if not (isinstance(a, str) and isinstance(b, str)):
                raise AssertionError(f"run {i}: failed on one side only: {a!r} / {b!r}")
            failed += 1
            continue
        worst = max(worst, abs(a["err_final"] - b["err_final"]))
    return worst, failed


def bench_batch(scenario: visctrl.Scenario, n: int, repeats: int) -> Row:
    c = visctrl.run.batch.compiled_for(scenario)
    scenarios = camera_scenarios(scenario, n)
    # Warm-up: builds the mapped functions and their buffers for every chunk size.
    run_batched(c, scenarios)
    run_sequential(c, scenarios[: min(n, 8)])

    times_batch, times_seq = [], []
    res_batch = res_seq = None
    for _ in range(repeats):
        wall, res_batch = run_batched(c, scenarios)
        times_batch.append(wall)
        wall, res_seq = run_sequential(c, scenarios)
        times_seq.append(wall)

    worst, failed = compare(res_batch, res_seq)
    assert worst <= 1e-9, f"err_final differs by up to {worst:.3e} px between batch and sequential"
    best_b, best_s = min(times_batch), min(times_seq)
    print(
        f"2. batch: {n} runs, theta evenly over (-180, 180], scale/depth +-10 %, "
        f"best of {repeats} (interleaved)"
    )
    print(
        f"   run_batch, {visctrl.run.batch.default_threads()} threads: {best_b:8.3f} s   "
        f"({1e3 * best_b / n:.3f} ms/run)   runs [s]: {_runs(times_batch)}"
    )
    print(
        f"   sequential run + metrics:  {best_s:8.3f} s   "
        f"({1e3 * best_s / n:.3f} ms/run)   runs [s]: {_runs(times_seq)}"
    )
    print(f"   ratio batch/sequential: {best_b / best_s:.3f}   (target <= 0.6)")
    print(f"   max |err_final batch - sequential| = {worst:.3e} px; failed runs: {failed} on both")
    threads = visctrl.run.batch.default_threads()
    return Row(
        f"batch of {n} runs (`run_batch`, {threads} threads) vs {n} sequential compiled runs",
        f"**{best_b / best_s:.2f}×** ({best_b:.2f} s vs {best_s:.2f} s, best of {repeats})",
        "≤ 0.6×",
    )


# ----------------------------------------------------------------------------- 3. sweep
def bench_sweep(scenario: visctrl.Scenario, n: int) -> Row:
    start = time.perf_counter()
    varied, overrides = visctrl.studies.sweep.random_cases(scenario, n, seed=0)
    cases_s = time.perf_counter() - start
    with tempfile.TemporaryDirectory(prefix="bench_compiled_") as out_dir:
        start = time.perf_counter()
        summary = visctrl.studies.sweep.run_sweep(
            scenario, overrides, varied, out_dir, figures=False
        )
        wall = time.perf_counter() - start
    print(f"3. sweep: {n} random cameras and starts (random_cases seed 0: {cases_s:.3f} s)")
    print(
        f"   run_sweep wall time: {wall:.3f} s   ({1e3 * wall / n:.3f} ms/run; "
        f"summary wall_s {summary['wall_s']:.3f} s)"
    )
    print(f"   converged: {summary['converged']} / {summary['runs']}   failed: {summary['failed']}")
    return Row(
        f"sweep of {n:,} random cameras and starts, 6 s paper case",
        f"**{wall:.0f} s**; {summary['converged']:,} of {summary['runs']:,} converged, "
        f"{summary['failed']} failed",
        "finishes",
    )


# ----------------------------------------------------------------------------- main
def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="repetitions of 1 and 2 (best kept)")
    parser.add_argument("--batch-runs", type=int, default=1000, help="runs in the batch of 2")
    parser.add_argument(
        "--sweep-runs", type=int, default=10000, help="runs of the sweep of 3 (0: skip it)"
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    if args.batch_runs < 1:
        parser.error("--batch-runs must be at least 1")
    if args.sweep_runs < 0:
        parser.error("--sweep-runs must be at least 0")

    scenario = visctrl.Scenario.paper("kinematic")
    rows = [bench_single(scenario, args.repeats)]
    rows.append(bench_batch(scenario, args.batch_runs, args.repeats))
    if args.sweep_runs:
        rows.append(bench_sweep(scenario, args.sweep_runs))
    report(__file__, rows)


if __name__ == "__main__":
    main()
