"""Rigid-body dynamics against the links: the articulated-body recursion and the Lagrangian.

What is measured
----------------
Dynamic arms of 2, 3, 5 and 8 links (the paper's two; otherwise each link
the one before it scaled by 0.7 in every dimension: lengths 0.3, 0.21,
0.147, ... m, masses 1, 0.343, 0.118, ... kg, uniform rods, ``m l^2 / 12``;
``q0 = (2, -0.5, 0.6, ...)`` rad; each joint's PD gains the paper's first
joint's scaled by the inertia the joint moves at the start) under the joint
PD tracking the paper's circle.  These arms' fastest modes are as slow as
the paper's: each takes the two links' 6,000 RK4 steps in 6 s, so the run
measures what a step costs.  Links of 1 kg each on the same lengths (a
light link moved by a heavy one) make the coupled joint loops of 8 links
far faster, 66,000 steps where this arm needs 6,000: the same 8-link run is
measured on that arm too, apart.

- the instructions of the arm's state derivative (CasADi ``n_instructions``)
  by the articulated-body algorithm (``visctrl.model.forward_dynamics``, the
  arm's block) and by the Lagrangian (``H`` the Hessian of the kinetic
  energy, ``C dq`` a Jacobian of ``H dq``, a symbolic ``solve``), the latter
  built here for the comparison;
- the instructions of one step of the compiled loop
  (``visctrl.compile(loop).step_function()``), as a ratio to two links'
  (target: within 4x at 8 links);
- a 6 s run on the compiled back end with its object compiled, best of 3
  (target: at most 60 ms at 8 links), with the RK4 steps it takes (the
  compiled back end's sub-steps for the arm's fastest mode) and the time a
  step.

Run with ``python benchmarks/bench_dynamics.py``; ``benchmarks/run.py``
writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
from _record import Row, report, sci

import visctrl
from visctrl.blocks.block import block_of
from visctrl.model.kinematics import bias_vector, inertia_matrix, joint_inertias, kinetic_energy

LINKS = (2, 3, 5, 8)


#: Each link the one before it scaled by this in every dimension.
SCALE = 0.7


def scenario(n: int, *, unit_masses: bool = False) -> visctrl.Scenario:
    """The dynamic case with ``n`` links (``unit_masses``: 1 kg each, a stiffer arm)."""
    s = visctrl.Scenario.paper("dynamic")
    if n == 2:
        return s
    lengths = tuple(0.3 * SCALE**i for i in range(n))
    masses = tuple(1.0 if unit_masses else SCALE ** (3 * i) for i in range(n))
    q0 = (2.0,) + tuple(0.6 if i % 2 else -0.5 for i in range(1, n))
    arm = visctrl.ArmSpec(link_lengths=lengths, q0=q0, masses=masses)
    # Each joint loop as fast and as damped as the paper's first joint's, on the
    # inertia it moves at the start (stiffer distal loops would need tiny steps).
    m = joint_inertias(arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias)
    m = np.asarray(m(arm.q0)).ravel()
    paper = s.arm
    m11 = float(joint_inertias(paper.link_lengths, paper.com_lengths, paper.masses,
                               paper.inertias)(paper.q0)[0])  # fmt: skip
    kp, kv = s.robot.kp[0] / m11 * m, s.robot.kv[0] / m11 * m
    return s.replace(arm=arm, robot={"kp": tuple(kp), "kv": tuple(kv)})


def lagrangian_instructions(arm: visctrl.ArmSpec) -> int:
    """Instructions of ``ddq = H^-1 (tau - C dq)`` from the Lagrangian."""
    n = arm.n
    q, dq, tau = ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("tau", n)
    T = kinetic_energy(q, dq, arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias)
    ddq = ca.solve(inertia_matrix(T, dq), tau - bias_vector(T, q, dq))
    return ca.Function("lagrangian", [q, dq, tau], [ddq]).n_instructions()


def measure(s: visctrl.Scenario) -> tuple:
    """Instructions, the best of three cached compiled runs, its RK4 steps and final error."""
    b = block_of(visctrl.dynamic_arm(s.arm))
    aba = ca.Function("aba", [b.x, b.u], [b.dx]).n_instructions()
    lag = lagrangian_instructions(s.arm)
    compiled = visctrl.compile(visctrl.dynamic_loop(s))
    step = compiled.step_function().n_instructions()
    dt = s.simulation.dt
    steps = round(s.simulation.duration / dt) * compiled.substeps_for(dt)
    visctrl.simulate(s, backend="compiled")  # compiled (or loaded) first
    best, run = float("inf"), None
    for _ in range(3):
        t0 = time.perf_counter()
        run = visctrl.simulate(s, backend="compiled")
        best = min(best, time.perf_counter() - t0)
    return aba, lag, step, best, steps, run.metrics["err_final"]


def main() -> None:
    got = {}
    for n in LINKS:
        got[n] = measure(scenario(n))
        aba, lag, step, best, steps, err = got[n]
        print(f"{n} links: arm ABA {aba}, Lagrangian {lag}; loop step {step}; 6 s run "
              f"{best * 1e3:.1f} ms, {steps} RK4 steps; final error {err:.2g} px")  # fmt: skip
    *_, best, steps, err = heavy = measure(scenario(8, unit_masses=True))
    print(f"8 links of 1 kg: 6 s run {best * 1e3:.1f} ms, {steps} RK4 steps; "
          f"final error {err:.2g} px")  # fmt: skip
    two = got[2][2]
    text = "; ".join(
        f"{n} links: arm {a:,} (Lagrangian {lg:,}), loop step **{st:,} ({st / two:.2f}×)**, "
        f"6 s run **{t * 1e3:.1f} ms** in {k:,} RK4 steps ({t / k * 1e9:.0f} ns a step; "
        f"final error {sci(e)} px)"
        for n, (a, lg, st, t, k, e) in got.items()
    )
    rows = [
        Row(
            "the dynamic arm against its links (each link the one before scaled by 0.7): "
            "instructions of the arm's derivative (articulated-body; the Lagrangian's beside) "
            "and of a compiled loop step (× two links'), and a 6 s compiled run (best of 3, "
            "compiled object cached)",
            text,
            "8 links: step within 4× of 2 links', run ≤ 60 ms",
        ),
        Row(
            "8 links of 1 kg each on the same lengths (faster coupled joint loops): a 6 s "
            "compiled run (best of 3, compiled object cached)",
            f"{best * 1e3:.1f} ms in {steps:,} RK4 steps ({best / steps * 1e9:.0f} ns a step; "
            f"final error {sci(heavy[5])} px)",
            "—",
        ),
    ]
    report(__file__, rows)


if __name__ == "__main__":
    main()
