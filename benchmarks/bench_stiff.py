"""A stiff arm on both back ends with default settings.

What is measured
----------------
A three-link dynamic arm (link lengths 0.3, 0.21, 0.15 m, unit masses,
inertias ``m l^2 / 12``, ``q0 = (2, -1.5, 0.5)``) under the joint PD with
``kp = (20000, 5000, 2000)``, ``kv = (2000, 500, 200)``, tracking the paper's
circle for 3 s.  The light third link under ``kv = 200`` gives the loop a mode
near 1e5 1/s: an explicit method at default settings needs tens of thousands
of steps a second.

- compiled: ``visctrl.simulate(scenario, backend="compiled")`` with default
  sub-steps (chosen from CasADi's Jacobian of the loop at the start), compile
  included (target: under 30 s);
- python-control: ``visctrl.simulate(scenario)`` with the default method
  (target: under 3 minutes);
- the largest distance between the two runs' ``xs`` (target: 1e-3 px).

Both are timed once, wall clock, whole calls.  Run with
``python benchmarks/bench_stiff.py``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import time

import numpy as np
from _record import Row, report, sci

import visctrl


def scenario() -> visctrl.Scenario:
    """The three-link stiff case."""
    return visctrl.Scenario(
        arm=visctrl.ArmSpec(link_lengths=(0.3, 0.21, 0.15), q0=(2.0, -1.5, 0.5)),
        robot=visctrl.RobotSpec(model="dynamic", kp=(20000, 5000, 2000), kv=(2000, 500, 200)),
        simulation=visctrl.SimulationSpec(duration=3.0),
    )


def main() -> None:
    sc = scenario()
    c = visctrl.run.batch.compiled_for(sc)
    x0, p = visctrl.run.batch.scenario_vectors(c, sc)
    rate = c.fusion.fastest_rate(0.0, x0, None, p)
    sub = c.substeps_for(sc.simulation.dt, x0=x0, p=p)
    start = time.perf_counter()
    comp = visctrl.simulate(sc, backend="compiled")
    comp_s = time.perf_counter() - start
    start = time.perf_counter()
    ctrl = visctrl.simulate(sc)
    ctrl_s = time.perf_counter() - start
    gap = np.hypot(
        comp.signals["xs[0]"] - ctrl.signals["xs[0]"], comp.signals["xs[1]"] - ctrl.signals["xs[1]"]
    ).max()
    print(f"three-link stiff arm, 3 s: fastest mode {rate:.3g} 1/s at the start")
    print(f"  compiled, default sub-steps ({sub} per 1 ms step): {comp_s:.2f} s (target < 30 s)")
    print(
        f"  python-control, default method ({ctrl.metrics.get('method', sc.simulation.method)}): "
        f"{ctrl_s:.2f} s (target < 180 s)"
    )
    print(f"  largest |xs_compiled - xs_control|: {gap:.2e} px (target <= 1e-3)")
    print(f"  final tracking error: {comp.metrics['err_final']:.3g} px")
    method = ctrl.metrics.get("method", sc.simulation.method)
    report(
        __file__,
        [
            Row(
                "three-link stiff arm, 3 s, default settings, compiled and python-control",
                f"compiled **{comp_s:.1f} s** ({sub} sub-steps), python-control "
                f"**{ctrl_s:.1f} s** ({method}); they agree to {sci(gap)} px",
                "< 30 s, < 3 min",
            )
        ],
    )


if __name__ == "__main__":
    main()
