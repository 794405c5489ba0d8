"""Speed of one fused system against the interconnect on the python-control path.

What is measured
----------------
1. **Fused against interconnect.**  The paper's kinematic case
   (``visctrl.Scenario.paper("kinematic")``, 6 s, output step 1 ms) is integrated
   by one call of :func:`control.input_output_response` with
   ``solve_ivp_method="DOP853"`` and ``rtol = atol = 1e-9`` (the blocks benchmark
   beside this one times it the same way), for

   (a) ``visctrl.fuse(loop)``: the loop fused at signal level into one
       :class:`control.NonlinearIOSystem` (one CasADi right-hand side, one
       output function);
   (b) ``loop = visctrl.kinematic_loop(scenario)``: the interconnect of the five
       blocks, each evaluated through ``casadi.Function.buffer``, under
       python-control's fixed-point evaluation of the static signals.

   Only the ``input_output_response`` call is timed; fusing (CasADi
   substitution, a one-off) is reported on its own line.  The runs are
   interleaved a/b/a/b/... and the best of ``--repeats`` is kept for each.  The
   script prints both times, the ratio fused/interconnect (target <= 0.2) and
   the largest difference of the ``xs`` (target <= 1e-9 px) and ``xi`` outputs.

2. **Stiff arm.**  A three-link dynamic arm (links 0.3, 0.21, 0.15 m,
   ``q0 = (2.0, -1.5, 0.5)``, ``kp = (20000, 5000, 2000)``, ``kv = (2000, 500,
   200)``, 3 s, output step 1 ms), whose fastest mode is about 9e4 1/s, run by
   :func:`visctrl.run.simulation` with the default settings (python-control back end,
   ``method = "auto"``, ``rtol = atol = 1e-10``): the time of the whole call
   (building the loop included), the method it chose and, as a check, the
   largest ``xs`` difference against DOP853 on the fused loop at the same
   tolerances (``--no-check`` skips that reference, which takes ~30 s).
   Target: under 3 minutes (DOP853 on the interconnect needs minutes).  Run once.

Run with ``python benchmarks/bench_fuse.py [--repeats N] [--duration S]
[--stiff-duration S] [--no-check]`` (``--stiff-duration 0`` skips part 2);
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _record import Row, report, sci

# The python-control call is timed exactly as in the blocks benchmark beside it.
from bench_blocks import METHOD, RTOL, max_difference, run

import visctrl
from visctrl.backends.symbolic import Fusion


def _runs(values) -> str:
    return ", ".join(f"{v:.3f}" for v in values)


def bench_fused(duration: float, repeats: int) -> Row:
    scenario = visctrl.Scenario.paper("kinematic").replace(simulation={"duration": duration})
    T = scenario.simulation.time
    loop = visctrl.kinematic_loop(scenario)
    start = time.perf_counter()
    fused = visctrl.fuse(loop)
    fuse_s = time.perf_counter() - start
    x0 = visctrl.initial_state(loop)
    if not np.array_equal(visctrl.initial_state(fused), x0):
        raise RuntimeError("initial states differ")

    times_a, times_b = [], []
    resp_a = resp_b = None
    for _ in range(repeats):
        wall, resp_a = run(fused, T, x0)
        times_a.append(wall)
        wall, resp_b = run(loop, T, x0)
        times_b.append(wall)

    best_a, best_b = min(times_a), min(times_b)
    print(
        f"1. kinematic paper case: {duration:g} s, {T.size} output points, "
        f"{METHOD} rtol = atol = {RTOL:g}, best of {repeats} (interleaved)"
    )
    print(f"   one-off: visctrl.fuse(loop) {fuse_s * 1e3:.1f} ms")
    print(f"   (a) fused system: {best_a:.3f} s   runs: {_runs(times_a)}")
    print(f"   (b) interconnect: {best_b:.3f} s   runs: {_runs(times_b)}")
    print(f"   ratio fused/interconnect: {best_a / best_b:.3f}   (target <= 0.2)")
    dxs = max_difference(resp_a, resp_b, "xs")
    print(f"   max |xs_a - xs_b| = {dxs:.3e} px   (target <= 1e-9)")
    print(f"   max |xi_a - xi_b| = {max_difference(resp_a, resp_b, 'xi'):.3e} px/m")
    return Row(
        f"`visctrl.fuse(loop)` vs the interconnect, kinematic paper case ({duration:g} s), "
        f"{METHOD}, `rtol = atol = {RTOL:g}`".replace("e-0", "e-"),
        f"**{best_a / best_b:.2f}×** ({best_a:.2f} s vs {best_b:.2f} s, best of {repeats}; "
        f"outputs {sci(dxs)} px apart)",
        "≤ 0.2×",
    )


def three_link(duration: float) -> visctrl.Scenario:
    """The stiff three-link case (the paper's scenario otherwise)."""
    return visctrl.Scenario.paper("dynamic").replace(
        arm=visctrl.ArmSpec(link_lengths=(0.3, 0.21, 0.15), q0=(2.0, -1.5, 0.5)),
        robot=visctrl.RobotSpec(model="dynamic", kp=(20000, 5000, 2000), kv=(2000, 500, 200)),
        simulation={"duration": duration},
    )


def bench_stiff(duration: float, check: bool) -> Row:
    scenario = three_link(duration)
    rate = Fusion(visctrl.build_loop(scenario)).fastest_rate()
    start = time.perf_counter()
    result = visctrl.simulate(scenario)
    wall = time.perf_counter() - start
    sim = scenario.simulation
    print(
        f"2. three-link dynamic arm: {duration:g} s, fastest mode {rate:.3g} 1/s "
        f"(rate * dt = {rate * sim.dt:.3g}), default settings "
        f"(backend {sim.backend!r}, method {sim.method!r}, rtol = atol = {sim.rtol:g})"
    )
    print(
        f"   visctrl.simulate: {wall:.2f} s, method {result.metrics['method']}   (target < 180 s)"
    )
    what = f"three-link stiff arm ({duration:g} s), `visctrl.simulate` with default settings"
    text = f"**{wall:.1f} s** with {result.metrics['method']} (fastest mode {sci(rate)} 1/s)"
    if not check:
        return Row(what, text, "< 3 min")
    explicit = {"method": "DOP853", "backend": "fused"}
    start = time.perf_counter()
    ref = visctrl.simulate(scenario.replace(simulation=explicit))
    ref_s = time.perf_counter() - start
    dxs = max(float(np.max(np.abs(result.signals[k] - ref.signals[k]))) for k in ("xs[0]", "xs[1]"))
    print(f"   check: DOP853 on the fused loop {ref_s:.2f} s, max |xs - xs_DOP853| = {dxs:.3e} px")
    return Row(
        f"{what}, against DOP853 on the fused loop",
        f"{text}; DOP853 on the fused loop {ref_s:.0f} s, {sci(dxs)} px apart",
        "< 3 min",
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each system (best kept)")
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time, part 1 (s)")
    parser.add_argument(
        "--stiff-duration", type=float, default=3.0, help="simulated time, part 2 (s; 0 skips)"
    )
    parser.add_argument("--no-check", action="store_true", help="skip part 2's DOP853 reference")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    rows = [bench_fused(args.duration, args.repeats)]
    if args.stiff_duration > 0:
        rows.append(bench_stiff(args.stiff_duration, not args.no_check))
    report(__file__, rows)


if __name__ == "__main__":
    main()
