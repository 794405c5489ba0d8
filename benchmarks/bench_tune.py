"""Gain tuning of the paper's dynamic case: IPOPT with exact derivatives against the baselines.

What is measured
----------------
The paper's dynamic case (``visctrl.Scenario.paper("dynamic")``, 6 s) is tuned
by :func:`visctrl.tune` over its gains ``k1, k0, kp, kv`` (eight scalars) with
``|tau_i| <= 200 N m`` and a final image error of at most ``--err-final`` px
(0.05 by default) at six cameras, theta = -150, -90, ..., 150 degrees; the
objective is the summed ISE.  In one run, side by side:

1. **IPOPT** (CasADi ``nlpsol``, L-BFGS Hessian, exact gradients of the rollout
   through ``mapaccum``): its objective on the tuning grid, loop evaluations (one
   rollout of one camera, with or without derivatives) and wall time, and the
   wall time of the whole tuning (building and compiling the rollout included,
   with the full-resolution check; target: under 2 minutes).
2. **The coarse grid** (``--grid-points`` log-spaced factors per gain group)
   and **Nelder-Mead** (SciPy, on the objective plus ``penalty`` times the
   largest relative limit excess, from the same start): objective, limits met,
   loop evaluations, wall time.

It prints each method's figures and the ratios derivative-free / IPOPT of the
loop evaluations and of the wall time, then the full-resolution check of the
tuned gains at the set and at six cameras outside it on the python-control
back end (peak torque against 200 N m, final error).

Run with ``python benchmarks/bench_tune.py [--grid-points K] [--max-evals N]
[--err-final PX] [--no-outside]``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid-points", type=int, default=5)
    ap.add_argument("--max-evals", type=int, default=3000)
    ap.add_argument("--err-final", type=float, default=0.05)
    ap.add_argument("--no-outside", action="store_true")
    args = ap.parse_args()

    import visctrl
    from visctrl.tune import TuneOptions, theta_cameras, tune

    s = visctrl.Scenario.paper("dynamic")
    limits = {"tau": 200.0}
    if args.err_final > 0:
        limits["err_final"] = args.err_final
    opts = TuneOptions(grid_points=args.grid_points, max_evals=args.max_evals)
    t0 = time.perf_counter()
    r = tune(s, limits=limits, cameras=theta_cameras(-150, 150, 60), options=opts)
    wall = time.perf_counter() - t0
    b = r.baselines
    print(f"IPOPT: {r.status}, {r.iterations} iterations; tuning wall {r.wall_s:.1f} s "
          f"(with the baselines {wall:.1f} s)")  # fmt: skip
    print(f"tuned gains: {', '.join(f'{k} {v:.4g}' for k, v in r.gains.items())}")
    print(f"{'method':<12} {'objective':>12} {'limits met':>10} {'loop evals':>10} {'wall s':>8}")
    for name, m in b.items():
        obj = "-" if m.get("objective") is None else f"{m['objective']:.6g}"
        met = m.get("feasible", m.get("max_violation", 0.0) <= 1e-3)
        print(f"{name:<12} {obj:>12} {str(met):>10} {m['loop_evaluations']:>10} "
              f"{m['wall_s']:>8.2f}")  # fmt: skip
    df = b.get("nelder-mead")
    if df is not None:
        ip = b["ipopt"]
        evals = df["loop_evaluations"] / ip["loop_evaluations"]
        print(f"derivative-free / IPOPT: loop evaluations {evals:.2f}, wall time "
              f"{df['wall_s'] / ip['wall_s']:.2f}; objective IPOPT {ip['objective']:.6g} "
              f"vs {df['objective']:.6g}")  # fmt: skip
        # Where the derivative-free run first reached IPOPT's objective, if it did.
        reached = [n for n, v in df["trace"] if v <= ip["objective"] / df["trace"][0][1]]
        print(f"derivative-free evaluations to reach IPOPT's objective: "
              f"{reached[0] if reached else 'never'}")  # fmt: skip
    peaks = np.array([c["tau_peak"] for c in r.after["per_camera"]])
    finals = np.array([c["err_final"] for c in r.after["per_camera"]])
    print(f"full resolution at the set: tau peak {peaks.max():.2f} N m, final error "
          f"<= {finals.max():.3g} px")  # fmt: skip
    if args.no_outside:
        return
    tuned = r.scenario.replace(robot={"tau_max": None})
    for theta in (-180.0, -120.0, -60.0, 0.0, 60.0, 120.0):
        run = visctrl.simulate(tuned.replace(camera={"theta_deg": theta}))
        tau = max(np.abs(run.signals[k]).max() for k in ("tau[0]", "tau[1]"))
        final = run.metrics["err_final"]
        print(f"python-control at theta {theta:+6.1f}: tau peak {tau:.2f} N m "
              f"({tau / 200.0:.4f} of the limit), final error {final:.3g} px")  # fmt: skip


if __name__ == "__main__":
    main()
