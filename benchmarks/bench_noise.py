"""The noise study on the paper's kinematic case: CasADi's virtual machine against the C compiler.

What is measured
----------------
``visctrl.studies.noise.noise_study`` on the paper's kinematic case at 1 kHz,
sigma = 0.5 px, 200 runs, horizons 10 ms, 100 ms and 1 s, every estimator:

1. with the chunks in CasADi's virtual machine (``jit=False``);
2. compiled through the system C compiler, the objects already in the JIT
   cache (``jit=True``; a first compile, into a private temporary cache, is
   timed apart).

The two are interleaved, best of ``--repeats``, and their tables must agree to
rounding.  The study chooses the compiler from
``visctrl.studies.noise.JIT_MIN_FRAME_RUNS`` frame-runs per estimator (200,200 here).

Run with ``python benchmarks/bench_noise.py [--repeats N]``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

from _record import Row, report, sci

import visctrl as vc
from visctrl.studies.noise import noise_study


def _timed(scenario, jit: bool):
    start = time.perf_counter()
    study = noise_study(scenario, jit=jit)
    return time.perf_counter() - start, study


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    scenario = vc.Scenario.paper().replace(camera={"frame_rate": 1000.0})
    with tempfile.TemporaryDirectory() as cache:
        os.environ["VISCTRL_CACHE_DIR"] = cache
        first, _ = _timed(scenario, True)
        vm, jit = [], []
        for _ in range(args.repeats):
            t, a = _timed(scenario, False)
            vm.append(t)
            t, b = _timed(scenario, True)
            jit.append(t)
    worst = max(
        abs(x["rms_rel_err"] - y["rms_rel_err"]) / y["rms_rel_err"]
        for x, y in zip(a.rows, b.rows, strict=True)
    )
    print(f"virtual machine: best {min(vm):.2f} s of {args.repeats}")
    print(f"compiled, cached: best {min(jit):.2f} s (first, compiling: {first:.2f} s)")
    print(f"ratio compiled / virtual machine: {min(jit) / min(vm):.2f}")
    print(f"tables agree to {worst:.1e} (relative)")
    for row in b.rows:
        print(
            f"  {row['estimator']:16s} {row['horizon_s']:5g} s  rms {row['rms_rel_err']:.3g}  "
            f"bound {row['crlb_rel_err']:.3g}  ratio {row['ratio']:.3f}"
        )
    estimators = len({row["estimator"] for row in b.rows})
    report(
        __file__,
        [
            Row(
                f"noise study, paper kinematic case at 1 kHz, 200 runs, {estimators} "
                "estimators: compiled chunks (from the cache) vs CasADi's virtual machine",
                f"**{min(jit) / min(vm):.2f}×** ({min(jit):.2f} s vs {min(vm):.2f} s, best of "
                f"{args.repeats}; tables agree to {sci(worst, 0)}); compiling first takes "
                f"{first:.1f} s",
            )
        ],
    )


if __name__ == "__main__":
    main()
