"""Gain tuning's baselines: IPOPT against the grid, Nelder-Mead, CMA-ES and TPE on one objective.

What is measured
----------------
The paper's dynamic case (``visctrl.Scenario.paper("dynamic")``), its first
``--duration`` seconds (1 by default, so that the run takes minutes), is tuned
over its gains ``k1, k0, kp, kv`` (six scalars: ``K1`` and ``K0`` one factor on both
screen axes) with ``|tau_i| <= 200 N m`` at three cameras, theta = -120, 0,
120 degrees, the law started as the paper's is (``bumpless=False``); the
objective is the summed ISE.  IPOPT (exact derivatives) solves it; then, in
the same run and on the same tuning grid, cameras and limits:

- the coarse grid (``--grid-points`` log-spaced factors per gain name), its
  best point that meets the limits;
- Nelder-Mead (SciPy), CMA-ES (``cma``) and Optuna's TPE, each on the same
  penalised objective (the objective over its start value plus ``penalty``
  times the largest relative limit excess), in the log-gains within their
  bounds, from the given gains, with ``--max-evals`` evaluations of it
  (each a rollout at every camera), seeded with ``--seed``.

Each method's row: its objective on the tuning grid, its worst relative limit
excess there (0 inside the limits; 1 is twice a limit), its loop evaluations
(one rollout of one camera; IPOPT's include those with derivatives) and its
wall time; for a derivative-free one also the loop evaluations after which
its penalised objective first came within 1 % of IPOPT's objective, and that
share of its wall time (each evaluation is the same rollout).  CMA-ES and
TPE need ``pip install 'visctrl[baselines]'``; a missing one is skipped and
said so.

Then the race the tuning is judged by: IPOPT's first iterate that meets the
limits (largest relative excess at most 1e-3 on the tuning grid, the threshold
a baseline's result is judged by) with an objective no worse than the best
baseline's, and IPOPT's wall time to it (its iteration callback's clock);
against it, each derivative-free method's time, pro rata, to come within 1 %
of that iterate's objective.

Run with ``python benchmarks/bench_baselines.py [--duration S] [--max-evals N]
[--grid-points K] [--seed N]``; ``benchmarks/run.py`` writes its rows into
``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse

import numpy as np
from _record import Row, report


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=1.0)
    ap.add_argument("--max-evals", type=int, default=3000)
    ap.add_argument("--grid-points", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()

    import visctrl
    from visctrl.tuning import TuneOptions, TuneProblem, theta_cameras, tune_report

    s = visctrl.Scenario.paper("dynamic").replace(simulation={"duration": args.duration})
    cams = theta_cameras(-120, 120, 120)
    # The law as the paper starts it (its kick included): the problem measured since.
    problem = TuneProblem(s, limits={"tau": 200.0}, cameras=cams, bumpless=False)
    opts = TuneOptions(
        baselines="all",
        grid_points=args.grid_points,
        max_evals=args.max_evals,
        seed=args.seed,
    )
    tuner = visctrl.GainTuner(problem, opts)
    r = tuner.solve()
    print(tune_report(r, problem).split("## Baselines", 1)[-1])
    # Within 1 % of IPOPT: the first evaluation whose penalised objective (the
    # objective over its start value, plus the penalty on any excess) is at
    # most 1.01 times IPOPT's objective over that start value.
    fscale = tuner.objective_value(tuner.values(tuner.g0)[0]) or 1.0
    target = 1.01 * r.baselines["ipopt"]["objective"] / fscale
    case = (
        f"tuning the paper's dynamic case, its first {args.duration:g} s ({len(r.gains)} gains, "
        f"|τ_i| ≤ 200 N m, 3 cameras); baselines on the same penalised objective from the "
        f"same start, {args.max_evals} evaluations each, seed {args.seed}"
    )
    rows = []
    for name, m in r.baselines.items():
        if "skipped" in m:
            print(f"{name}: skipped, {m['skipped']}")
            continue
        obj = "no point meets the limits" if m.get("objective") is None else (
            f"objective **{m['objective']:.5g}** px² s"
        )  # fmt: skip
        excess = m.get("max_violation")
        excess = "—" if excess is None else f"{excess:.3g}"
        label = {"ipopt": f"IPOPT (`{r.status}`, {r.iterations} iterations)",
                 "grid": f"coarse grid ({m.get('points')} points)"}.get(name, name)  # fmt: skip
        reach = ""
        if "trace" in m:
            n = next((k for k, v in m["trace"] if v <= target), None)
            reach = (
                "; never within 1 % of IPOPT's objective"
                if n is None
                else f"; within 1 % of IPOPT's objective after {n} loop evaluations, "
                f"**{m['wall_s'] * n / m['loop_evaluations']:.2f} s** pro rata"
            )
        rows.append(
            Row(
                f"{case}: {label}",
                f"{obj}, worst limit excess {excess}, {m['loop_evaluations']} loop "
                f"evaluations, {m['wall_s']:.1f} s{reach}",
            )
        )
    rows.append(race(tuner, r, fscale, case))
    report(__file__, rows)


def race(tuner, r, fscale: float, case: str):
    """IPOPT's time to the best baseline's objective against each method's time to within 1 %."""
    done = {n: m for n, m in r.baselines.items() if n != "ipopt" and "skipped" not in m}
    met = [m["objective"] for m in done.values() if m.get("feasible")]
    if not met:
        return Row(f"{case}: IPOPT against the best baseline", "no baseline met the limits")
    best = min(met)
    point = None
    for row in r.history:
        J, Z = tuner.values(np.asarray(row["gains"]))
        obj = tuner.objective_value(J)
        if np.isfinite(obj) and tuner.violation(Z) <= 1e-3 and obj <= best:
            point = (row, obj)
            break
    if point is None:
        return Row(f"{case}: IPOPT against the best baseline", "no IPOPT iterate reaches it")
    row, obj = point
    parts = []
    for name, m in done.items():
        if "trace" not in m:
            continue
        n = next((k for k, v in m["trace"] if v <= 1.01 * obj / fscale), None)
        t = None if n is None else m["wall_s"] * n / m["loop_evaluations"]
        parts.append(f"{name} " + ("never" if t is None else f"{t:.2f} s"))
        print(f"{name}: within 1 % of IPOPT's iterate after "
              f"{'never' if t is None else f'{t:.2f} s'}")  # fmt: skip
    print(f"IPOPT: iterate {row['iteration']} (objective {obj:.6g}, the best baseline's "
          f"{best:.6g}) at {row['wall_s']:.2f} s")  # fmt: skip
    return Row(
        f"{case}: IPOPT's wall time to its first iterate within the limits and as good as the "
        f"best baseline, against each derivative-free method's time to within 1 % of it",
        f"IPOPT **{row['wall_s']:.2f} s** (iterate {row['iteration']}, objective {obj:.5g}; "
        f"the best baseline's {best:.5g}); " + ", ".join(parts) + " (pro rata)",
        "IPOPT first",
    )


if __name__ == "__main__":
    main()
