"""Rigid-body dynamics against the links: the articulated-body recursion and the Lagrangian.

What is measured
----------------
Dynamic arms of 2, 3, 5 and 8 links (the paper's two; otherwise links of
0.3, 0.21, 0.15, ... m, unit masses, ``m l^2 / 12``, ``q0 = (2, -0.5, 0.6,
...)`` rad, each joint's PD gains the paper's first joint's scaled by the
inertia the joint moves at the start, so every loop is as fast and as damped)
under the joint PD tracking the paper's circle:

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
from _record import Row, report

import visctrl
from visctrl.blocks.block import block_of
from visctrl.model.kinematics import bias_vector, inertia_matrix, joint_inertias, kinetic_energy

LINKS = (2, 3, 5, 8)


def scenario(n: int) -> visctrl.Scenario:
    """The dynamic case with ``n`` links."""
    s = visctrl.Scenario.paper("dynamic")
    if n == 2:
        return s
    lengths = tuple(0.3 * 0.7**i for i in range(n))
    q0 = (2.0,) + tuple(0.6 if i % 2 else -0.5 for i in range(1, n))
    arm = visctrl.ArmSpec(link_lengths=lengths, q0=q0)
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


def main() -> None:
    got = {}
    for n in LINKS:
        s = scenario(n)
        b = block_of(visctrl.dynamic_arm(s.arm))
        aba = ca.Function("aba", [b.x, b.u], [b.dx]).n_instructions()
        lag = lagrangian_instructions(s.arm)
        compiled = visctrl.compile(visctrl.dynamic_loop(s))
        step = compiled.step_function().n_instructions()
        dt = s.simulation.dt
        steps = round(s.simulation.duration / dt) * compiled.substeps_for(dt)
        visctrl.simulate(s, backend="compiled")  # compiled (or loaded) first
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            visctrl.simulate(s, backend="compiled")
            best = min(best, time.perf_counter() - t0)
        got[n] = (aba, lag, step, best, steps)
        print(f"{n} links: arm ABA {aba}, Lagrangian {lag}; loop step {step}; "
              f"6 s run {best * 1e3:.1f} ms, {steps} RK4 steps")  # fmt: skip
    two = got[2][2]
    text = "; ".join(
        f"{n} links: arm {a:,} (Lagrangian {lg:,}), loop step **{st:,} ({st / two:.2f}×)**, "
        f"6 s run {t * 1e3:.1f} ms in {k:,} RK4 steps ({t / k * 1e9:.0f} ns a step)"
        for n, (a, lg, st, t, k) in got.items()
    )
    rows = [
        Row(
            "the dynamic arm against its links: instructions of the arm's derivative "
            "(articulated-body; the Lagrangian's beside) and of a compiled loop step (× two "
            "links'), and a 6 s compiled run (best of 3, compiled object cached)",
            text,
            "8 links: step within 4× of 2 links', run ≤ 60 ms",
        )
    ]
    report(__file__, rows)


if __name__ == "__main__":
    main()
