"""Gain tuning of the paper's dynamic case: IPOPT with exact derivatives against the baselines.

What is measured
----------------
The paper's dynamic case (``visctrl.Scenario.paper("dynamic")``, 6 s) is tuned
by :func:`visctrl.tune` over its gains ``k1, k0, kp, kv`` (six scalars:
``K1`` and ``K0`` one factor on both screen axes) with ``|tau_i| <= 200 N m``
and a final image error of at most ``--err-final`` px
(0.05 by default; at the end of the run, ``settle=0``) at six cameras,
theta = -150, -90, ..., 150 degrees; the objective is the summed ISE; the law
starts as the paper's does, with the step (``bumpless=False``).  In one run,
side by side:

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
loop evaluations and of the wall time, in totals and to the point where IPOPT
first reached the derivative-free optimiser's result: the first IPOPT iterate
that meets the limits (largest relative excess <= 1e-3 on the tuning grid, the
threshold the derivative-free result is judged by) with an objective no worse
than the derivative-free optimiser's final one if that met the limits, and
otherwise with a penalised objective (the same merit it minimised: objective
over its start value plus ``penalty`` times the excess) no worse than its best.
Every IPOPT iterate is evaluated afterwards for this (not counted); the loop
evaluations to that iterate are IPOPT's function calls up to it, counted by
solving its round again and stopping it from the callback at that iterate
(CasADi counts calls only when a solve returns; IPOPT is deterministic); its
wall time is IPOPT's own up to that callback.  Iterates are numbered by
IPOPT's callback, which comes once an iteration and once more where a
restoration phase starts, so the numbers can run past IPOPT's iteration count.

The whole tuning (building the rollout, compiling it or loading it from the
cache, IPOPT, the full-resolution checks; not the baselines) is timed
``--repeat`` times (default 2) and the best is printed against the 2-minute
target; the first run's baselines are left out of its time.

Then the full-resolution check of the tuned gains at the set and at six
cameras outside it on the python-control back end (peak torque against
200 N m, final error).

The constraint formulations (``TuneOptions.constraints``), side by side on the
same problem (the default, ``"auto"``, is the tuning above: windows at this
size): the exact per-sample constraints against the windowed bounds, each tuned
alone (no baselines, compiled object from the cache): the whole tuning's wall
time, IPOPT's iterations, the objective and the worst excess over a limit at
full resolution (target: the windowed objective within 1 % of the exact one, or
better, in at most a third of its wall time). Then IPOPT's time per iteration,
in all and its own (less the NLP functions' calls), of each formulation at 1, 6
and 24 cameras (the first ``--scaling-iter`` iterations from the start, the
compiled object built first), each as a ratio to its 1-camera cost, so that how
it grows with the cameras can be read.

Run with ``python benchmarks/bench_tune.py [--grid-points K] [--max-evals N]
[--err-final PX] [--repeat R] [--no-outside] [--quick]``; ``--quick`` tunes the
case's first 2 s, scales over 1, 3 and 12 cameras and repeats once (a
check of the script, not the figures of record).  ``benchmarks/run.py``
writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
from _record import Row, report


def first_reach(tuner, result, df: dict, *, objective_only: bool = False) -> dict | None:
    """The first IPOPT iterate that meets the limits and matches the derivative-free result.

    ``objective_only``: match its final objective whether or not it met the limits.
    """
    fscale = tuner.objective_value(tuner.J_start) or 1.0
    pen = tuner.options.penalty
    if objective_only:
        what, target = "final objective", df["objective"]
    elif df["feasible"]:
        what, target = "final objective (it met the limits)", df["objective"]
    else:
        what = "best penalised objective (it ended outside the limits)"
        target = min(v for _, v in df["trace"])
    for row in result.history:
        J, Z = tuner.evaluate(np.asarray(row["gains"]))
        J, Z = np.array(J).ravel(), np.array(Z)
        viol = tuner.violation(Z)
        obj = tuner.objective_value(J)
        if not (np.isfinite(obj) and viol <= 1e-3):
            continue
        value = obj if objective_only or df["feasible"] else obj / fscale + pen * viol
        if value <= target:
            evals = tuner.evaluations_to(result, row["round"], row["iteration"])
            return {
                "what": what,
                "target": target,
                "round": row["round"],
                "iteration": row["iteration"],
                "objective": obj,
                "value": value,
                "loop_evaluations": evals,
                "wall_s": row["wall_s"],
            }
    return None


def formulations(problem, args) -> list:
    """The exact and the windowed constraints, each tuned alone: rows.

    Each NLP is built once first, so that its tuning loads its compiled
    object from the cache.
    """
    from visctrl.tuning import GainTuner, TuneOptions

    tuned = {}
    for form in ("exact", "windows"):
        opts = TuneOptions(baselines=False, constraints=form)
        GainTuner(problem, opts)  # compiled into the cache
        t0 = time.perf_counter()
        r = GainTuner(problem, opts).solve()
        tuned[form] = (r, time.perf_counter() - t0)
    print(f"\n{'constraints':<12} {'wall s':>8} {'iter':>6} {'objective':>12} {'excess':>10}")
    got = {}
    for name, (r, wall) in tuned.items():
        worst = max(
            float(np.max(np.asarray(r.after["peaks"][k]) / np.asarray(r.limits[k])))
            for k in r.limits
        )
        obj = r.baselines["ipopt"]["objective"]
        got[name] = (wall, r.iterations, obj, worst - 1.0)
        print(f"{name:<12} {wall:>8.1f} {r.iterations:>6} {obj:>12.6g} {worst - 1.0:>+10.2e}")
        for rd in r.rounds:
            c = rd.get("constraints", {})
            passes = c.get("passes", [])
            told = "; ".join(
                f"{p['iterations']} it, grid excess {p['grid_excess']:.1e}, moved {p['moved']:.1e}"
                for p in passes
            )
            print(f"  round {rd['round']}: {rd['status']}, {rd['iterations']} iterations"
                  f"{', passes: ' + told if told else ''}")  # fmt: skip
    (we, ie, oe, xe), (ww, iw, ow, xw) = got["exact"], got["windows"]
    print(f"windows / exact: wall time {ww / we:.3f}, objective {ow / oe - 1:+.3%}")
    # From the same start the two can end at different local optima; each one's
    # optimum as the other formulation finds it from there tells the formulation's
    # own loss apart from the basin it ended in.
    cross = {}
    for here, other in (("windows", "exact"), ("exact", "windows")):
        start = dataclasses.replace(problem, scenario=tuned[here][0].scenario)
        r = GainTuner(start, TuneOptions(baselines=False, constraints=other)).solve()
        cross[here] = (r.baselines["ipopt"]["objective"], r.iterations)
        print(f"{other} from the {here} optimum: objective {cross[here][0]:.6g} "
              f"({cross[here][0] / got[here][2] - 1:+.3%}), {r.iterations} iterations")  # fmt: skip
    (ew, _), (wx, _) = cross["windows"], cross["exact"]
    case = f"{len(problem.cameras)} cameras"
    rows = [
        Row(
            f"tuning the paper's dynamic case ({case}): windowed constraints (24 windows, KS "
            f"bound, corrected) against the exact per-sample ones",
            f"windows **{ww:.2f} s**, {iw} iterations, objective {ow:.5g} "
            f"({ow / oe - 1:+.2%}), worst excess {xw:+.1e}; exact {we:.2f} s, {ie} "
            f"iterations, objective {oe:.5g}, worst excess {xe:+.1e} (at full resolution). "
            f"At the same optimum: the exact solve from the windowed optimum ends at "
            f"{ew:.5g} (**{ow / ew - 1:+.2%}** of it), the windowed solve from the exact "
            f"optimum at {wx:.5g} (**{wx / oe - 1:+.2%}**)",
            "objective within 1 %, at most a third of the wall time",
        )
    ]
    rows.append(scaling(problem, args))
    return rows


def scaling(problem, args) -> Row:
    """IPOPT's time per iteration of each formulation against the cameras: one row."""
    from visctrl.tuning import GainTuner, TuneOptions, theta_cameras

    counts = (1, 3, 12) if args.quick else (1, 6, 24)
    per: dict = {}
    print(f"\nIPOPT per iteration (first {args.scaling_iter} iterations from the start)")
    print(f"{'constraints':<12} {'cameras':>7} {'s/iter':>9} {'own s/iter':>10} {'ratio':>7} "
          f"{'own ratio':>9}")  # fmt: skip
    for form in ("exact", "windows"):
        for n in counts:
            step = 360.0 / n
            cams = theta_cameras(-180 + step / 2, 180 - step / 2, step)
            prob = problem.__class__(
                problem.scenario,
                limits=problem.limits,
                cameras=cams,
                settle=problem.settle,
                bumpless=problem.bumpless,
            )
            opts = TuneOptions(
                baselines=False, constraints=form, max_iter=args.scaling_iter, recheck_rounds=0
            )
            r = GainTuner(prob, opts).solve()
            tm = r.rounds[0]["timing"]
            total = tm.get("total", r.baselines["ipopt"]["wall_s"])
            calls = sum(v for k, v in tm.items() if k.startswith("nlp_"))
            it = max(r.iterations, 1)
            per[form, n] = (total / it, (total - calls) / it)
            t1, o1 = per[form, counts[0]]
            t, o = per[form, n]
            print(f"{form:<12} {n:>7} {t:>9.4f} {o:>10.4f} {t / t1:>7.1f} {o / o1:>9.1f}")
    parts = []
    for form in ("exact", "windows"):
        t1, o1 = per[form, counts[0]]
        ratios = ", ".join(
            f"{per[form, n][0] / t1:.1f}× ({per[form, n][1] / o1:.1f}× own)" for n in counts[1:]
        )
        parts.append(f"{form}: {per[form, counts[0]][0] * 1e3:.1f} ms at 1 camera, {ratios}")
    return Row(
        f"IPOPT's time per iteration against the cameras ({', '.join(map(str, counts))}), "
        f"each formulation as a ratio to its 1-camera cost (its own work in brackets)",
        "; ".join(parts),
        "about linear",
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--grid-points", type=int, default=5)
    ap.add_argument("--max-evals", type=int, default=3000)
    ap.add_argument("--err-final", type=float, default=0.05)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--no-outside", action="store_true")
    ap.add_argument("--quick", action="store_true", help="the first 2 s, fewer cameras, once")
    ap.add_argument("--scaling-iter", type=int, default=30)
    args = ap.parse_args()
    if args.quick:
        args.repeat = 1

    import visctrl
    from visctrl.tuning import GainTuner, TuneOptions, TuneProblem, theta_cameras

    s = visctrl.Scenario.paper("dynamic")
    if args.quick:
        s = s.replace(simulation={"duration": 2.0})
    limits = {"tau": 200.0}
    if args.err_final > 0:
        limits["err_final"] = args.err_final
    # The error's limit at the end of the run (settle=0), as this problem has always
    # had it, so that its figures compare with those measured before.
    cams = theta_cameras(-150, 150, 60)
    # The law as the paper starts it (its kick included): the problem measured since.
    problem = TuneProblem(s, limits=limits, cameras=cams, settle=0.0, bumpless=False)
    walls = []
    for k in range(max(1, args.repeat)):
        opts = TuneOptions(
            grid_points=args.grid_points, max_evals=args.max_evals, baselines=(k == 0)
        )
        t0 = time.perf_counter()
        tuner = GainTuner(problem, opts)
        res = tuner.solve()
        whole = time.perf_counter() - t0
        spent = sum(m["wall_s"] for name, m in res.baselines.items() if name != "ipopt")
        walls.append(whole - spent)
        build = whole - spent - res.wall_s
        print(f"run {k + 1}: whole tuning {walls[-1]:.1f} s (build {build:.1f} s, "
              f"IPOPT and checks {res.wall_s:.1f} s); baselines {spent:.1f} s")  # fmt: skip
        if k == 0:
            r, first_tuner = res, tuner
    whole = min(walls)
    print(f"whole tuning, best of {len(walls)}: {whole:.1f} s (target < 120 s)")
    b = r.baselines
    given = [max(c["tau_joint_peak"]) for c in r.before["per_camera"]]
    print(f"given gains at full resolution: tau peak {min(given):.0f} to {max(given):.0f} N m "
          f"over the cameras")  # fmt: skip
    _, bounds, _ = first_tuner.nlp()
    print(f"IPOPT: {r.status}, {r.iterations} iterations, {bounds['lbg'].size} constraints")
    print(f"tuned gains: {', '.join(f'{k} {v:.4g}' for k, v in r.gains.items())}")
    print(f"{'method':<12} {'objective':>12} {'limits met':>10} {'excess':>8} {'loop evals':>10} "
          f"{'wall s':>8}")  # fmt: skip
    for name, m in b.items():
        obj = "-" if m.get("objective") is None else f"{m['objective']:.6g}"
        viol = m.get("max_violation")
        met = m.get("feasible", viol is not None and viol <= 1e-3)
        # The largest relative excess over a limit on the tuning grid (1: twice the limit).
        excess = "-" if m.get("max_violation") is None else f"{m['max_violation']:.3g}"
        print(f"{name:<12} {obj:>12} {str(met):>10} {excess:>8} {m['loop_evaluations']:>10} "
              f"{m['wall_s']:>8.2f}")  # fmt: skip
    df = b.get("nelder-mead")
    first = None
    if df is not None:
        ip = b["ipopt"]
        evals = df["loop_evaluations"] / ip["loop_evaluations"]
        print(f"totals, derivative-free / IPOPT: loop evaluations {evals:.2f}, wall time "
              f"{df['wall_s'] / ip['wall_s']:.2f}; objective IPOPT {ip['objective']:.6g} "
              f"vs {df['objective']:.6g}")  # fmt: skip
        for strict in (False, True):
            reach = first_reach(first_tuner, r, df, objective_only=strict)
            if reach is None:
                print("IPOPT never met the limits with the derivative-free objective or better")
                continue
            print(f"IPOPT first met the limits with the derivative-free optimiser's "
                  f"{reach['what']} ({reach['target']:.6g}) or better at round "
                  f"{reach['round']} iteration {reach['iteration']}: objective "
                  f"{reach['objective']:.6g}, {reach['loop_evaluations']} loop evaluations, "
                  f"{reach['wall_s']:.2f} s")  # fmt: skip
            if not strict:
                first = reach
            print(f"  derivative-free totals / IPOPT to that point: loop evaluations "
                  f"{df['loop_evaluations'] / reach['loop_evaluations']:.2f}, wall time "
                  f"{df['wall_s'] / reach['wall_s']:.2f}")  # fmt: skip
    for rd in r.rounds:
        tm = rd.get("timing", {})
        parts = ", ".join(f"{k} {v:.1f} s" for k, v in sorted(tm.items(), key=lambda kv: -kv[1]))
        print(f"IPOPT round {rd['round']} wall: {parts}")
    peaks = np.array([c["tau_joint_peak"] for c in r.after["per_camera"]])
    finals = np.array([c["err_final"] for c in r.after["per_camera"]])
    print(f"full resolution at the set: tau peak {peaks.max():.2f} N m, final error "
          f"<= {finals.max():.3g} px")  # fmt: skip
    case = (
        f"tuning the paper's dynamic case ({len(r.gains)} gains, |τ_i| ≤ 200 N m, final error ≤ "
        f"{args.err_final:g} px, 6 cameras)"
    )
    ip = b["ipopt"]
    rows = [
        Row(
            f"{case}: the whole tuning, compiled object from the cache",
            f"**{whole:.2f} s** (best of {len(walls)}); IPOPT `{r.status}` in {r.iterations} "
            f"iterations and {ip['loop_evaluations']} loop evaluations, objective "
            f"{ip['objective']:.5g} px² s; torque peak {peaks.max():.2f} N m at full "
            f"resolution (the given gains: {min(given):,.0f}–{max(given):,.0f} N m)",
            "< 2 min",
        )
    ]
    if df is not None:
        grid = b.get("grid", {})
        met = "meets" if grid.get("feasible") else "no point meets"
        versus = "no IPOPT iterate reaches its result"
        if first is not None:
            versus = (
                f"IPOPT's first iterate that does (iterate {first['iteration']}, objective "
                f"{first['objective']:.5g}): Nelder–Mead's totals are **"
                f"{df['loop_evaluations'] / first['loop_evaluations']:.2f}×** its loop "
                f"evaluations and **{df['wall_s'] / first['wall_s']:.2f}×** its wall time"
            )
        rows.append(
            Row(
                f"{case}: IPOPT against Nelder–Mead and a coarse grid from the same start",
                f"Nelder–Mead objective {df['objective']:.5g}, largest excess "
                f"{df['max_violation']:.3g}, {df['loop_evaluations']} loop evaluations; the "
                f"{grid.get('points', 0)}-point grid: {met} the limits; against {versus}",
                "fewer loop evaluations, less wall time",
            )
        )
    rows += formulations(problem, args)
    if args.no_outside:
        report(__file__, rows)
        return
    outside = []
    tuned = r.scenario.replace(robot={"tau_max": None})
    for theta in (-180.0, -120.0, -60.0, 0.0, 60.0, 120.0):
        run = visctrl.simulate(tuned.replace(camera={"theta_deg": theta}))
        tau = max(np.abs(run.signals[k]).max() for k in ("tau[0]", "tau[1]"))
        final = run.metrics["err_final"]
        print(f"python-control at theta {theta:+6.1f}: tau peak {tau:.2f} N m "
              f"({tau / 200.0:.4f} of the limit), final error {final:.3g} px")  # fmt: skip
        outside.append((tau, final))
    taus, ends = [t for t, _ in outside], [e for _, e in outside]
    rows.append(
        Row(
            "the tuned gains at six cameras outside the set (θ = −180°, −120°, …, 120°), "
            "python-control back end",
            f"torque peaks {min(taus):.1f}–{max(taus):.1f} N m (at most **"
            f"{max(0.0, 100 * (max(taus) / 200.0 - 1)):.2f} %** over the limit), final errors "
            f"{min(ends):.3f}–{max(ends):.3f} px",
        )
    )
    report(__file__, rows)


if __name__ == "__main__":
    main()
