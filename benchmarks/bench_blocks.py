"""Speed of visctrl's CasADi-backed blocks against the same loop written as NumPy blocks.

What is measured
----------------
The paper's kinematic case (``visctrl.Scenario.paper("kinematic")``, 6 s, output
step 1 ms) is integrated by one call of :func:`control.input_output_response`
with ``solve_ivp_method="DOP853"`` and ``rtol = atol = 1e-9``, for two builds of
the same closed loop:

(a) ``visctrl.kinematic_loop(scenario)``: every block is one CasADi definition
    evaluated through ``casadi.Function.buffer`` (``docs/design.md`` §3);
(b) the same five blocks (reference, camera, identifier in the "paper" form, PI
    controller, kinematic arm) written here as plain NumPy ``control.nlsys``
    blocks, with the same signal names, states, state order and initial state,
    wired by signal name with ``control.interconnect`` in the same ``syslist``
    order as ``visctrl.loops``.

Both sides go through exactly the same python-control machinery (the
interconnect's fixed-point evaluation of the outputs, then each block's
dynamics), so the difference is the cost of evaluating the blocks themselves.
Only the ``input_output_response`` call is timed, not the building of the loops
(CasADi code generation is a one-off).  The two runs are interleaved
a/b/a/b/... so that they share the machine's noise, and the best of
``--repeats`` is kept for each.  The script prints both wall times, the ratio
visctrl/numpy (the design target is <= 0.6) and the largest difference between
the two runs' ``xs`` and ``xi`` outputs, which checks that the NumPy loop is
the same model.

Run with ``python benchmarks/bench_blocks.py [--repeats N] [--duration S]``;
``benchmarks/run.py`` writes its row into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import time

import control as ct
import numpy as np
from _record import Row, report, sci

import visctrl
from visctrl.model.kinematics import SINGULARITY_TOL

METHOD = "DOP853"
RTOL = ATOL = 1e-9


# ----------------------------------------------------------------------------- NumPy blocks
def _kinematics(arm: visctrl.ArmSpec):
    """Forward kinematics, Jacobian and scale-free manipulability of a two-link arm."""
    if arm.n != 2:
        raise ValueError(f"arm: the NumPy benchmark loop has two links, got {arm.n}")
    l1, l2 = arm.link_lengths
    reach2 = (l1 + l2) ** 2

    def position(q):
        return np.array(
            [
                l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]),
                l1 * np.sin(q[0]) + l2 * np.sin(q[0] + q[1]),
            ]
        )

    def jacobian(q):
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])

    def manipulability(J):
        return abs(np.linalg.det(J)) / reach2

    return position, jacobian, manipulability


def numpy_reference(scenario: visctrl.Scenario) -> ct.NonlinearIOSystem:
    """Circle ``c + r e^{j w t}`` in the robot frame, imaged by the true camera."""
    ref = scenario.reference
    if ref.shape != "circle" or ref.frame != "task":
        raise ValueError("reference: the NumPy benchmark loop draws a task-frame circle")
    xi, beta = scenario.camera.xi, scenario.camera.beta_value
    center, radius, omega = complex(*ref.center), ref.radius, ref.omega

    def output(t, x, u, params):
        e = np.exp(1j * omega * t)
        xsd = xi * (center + radius * e) + beta
        dxsd = xi * (1j * omega * radius * e)
        return np.array([xsd.real, xsd.imag, dxsd.real, dxsd.imag])

    return ct.nlsys(
        None,
        output,
        inputs=[],
        outputs=["xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]"],
        name="reference",
    )


def numpy_camera(scenario: visctrl.Scenario) -> ct.NonlinearIOSystem:
    """Camera ``xs = xi f(q) + beta`` (complex form of eq. 4)."""
    xi, beta = scenario.camera.xi, scenario.camera.beta_value
    position, _, _ = _kinematics(scenario.arm)

    def output(t, x, q, params):
        z = xi * complex(*position(q)) + beta
        return np.array([z.real, z.imag])

    return ct.nlsys(
        None, output, inputs=["q[0]", "q[1]"], outputs=["xs[0]", "xs[1]"], name="camera"
    )


def numpy_identifier(scenario: visctrl.Scenario, z_ref: complex) -> ct.NonlinearIOSystem:
    """Algebraic identifier, paper form ``xi = [(t - t0) z - int z] / int (s - t0) v``.

    States ``int z`` (2), ``int tau v`` (2), ``int tau |v|`` and the held value (2);
    ``z`` is taken relative to ``z_ref``.  Before ``t0 + delta`` the output is the
    prior; afterwards the estimate, or the held value while ``|D| <= guard int tau |v|``.
    """
    spec = scenario.identifier
    if spec.form != "paper" or spec.velocity != "measured":
        raise ValueError("identifier: the NumPy benchmark loop uses the paper form on vel")
    t0, delta, prior = spec.t0, spec.delta, spec.prior
    guard, rate = spec.guard, spec.hold_rate

    def estimate(t, x, u):
        """``(estimate or None, hold, good)`` from the states and inputs."""
        z = complex(u[0], u[1]) - z_ref
        Z, D, E = complex(x[0], x[1]), complex(x[2], x[3]), x[4]
        hold = complex(x[5], x[6])
        good = E > 0 and abs(D) > guard * E
        xi = ((t - t0) * z - Z) / D if good else None
        return xi, hold, good

    def update(t, x, u, params):
        dx = np.zeros(7)
        if t >= t0:
            tau = t - t0
            v = np.array([u[2], u[3]])
            dx[0:2] = u[0] - z_ref.real, u[1] - z_ref.imag
            dx[2:4] = tau * v
            dx[4] = tau * np.hypot(v[0], v[1])
        if t >= t0 + delta:
            xi, hold, good = estimate(t, x, u)
            if good:
                dhold = rate * (xi - hold)
                dx[5:7] = dhold.real, dhold.imag
        return dx

    def output(t, x, u, params):
        if t >= t0 + delta:
            xi, hold, good = estimate(t, x, u)
            out = xi if good else hold
        else:
            out = prior
        return np.array([out.real, out.imag])

    return ct.nlsys(
        update,
        output,
        inputs=["xs[0]", "xs[1]", "vel[0]", "vel[1]"],
        outputs=["xi[0]", "xi[1]"],
        states=[
            "int_z_0",
            "int_z_1",
            "int_tv_0",
            "int_tv_1",
            "int_t_speed",
            "hold_0",
            "hold_1",
        ],
        name="identifier",
    )


def numpy_controller(scenario: visctrl.Scenario) -> ct.NonlinearIOSystem:
    """PI law ``v = dxsd - K1 e - K0 int e``, ``u = v / xi`` (zero when ``xi = 0``)."""
    k1 = np.array(scenario.controller.k1)
    k0 = np.array(scenario.controller.k0)

    def update(t, x, u, params):
        return u[0:2] - u[2:4]

    def output(t, x, u, params):
        v = u[4:6] - k1 * (u[0:2] - u[2:4]) - k0 * x
        xi = complex(u[6], u[7])
        cmd = complex(*v) / xi if xi != 0 else 0j
        return np.array([cmd.real, cmd.imag])

    return ct.nlsys(
        update,
        output,
        inputs=["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]", "xi[0]", "xi[1]"],
        outputs=["u[0]", "u[1]"],
        states=["int_err_0", "int_err_1"],
        name="controller",
    )


def numpy_arm(scenario: visctrl.Scenario) -> ct.NonlinearIOSystem:
    """Kinematic arm ``dq = J(q)^-1 u`` (zero at a singular ``J``), outputs ``q``, ``J dq``."""
    _, jacobian, manipulability = _kinematics(scenario.arm)

    def joint_velocity(J, u):
        if manipulability(J) > SINGULARITY_TOL:
            return np.linalg.solve(J, u)
        return np.zeros(2)

    def update(t, q, u, params):
        J = jacobian(q)
        if not manipulability(J) > SINGULARITY_TOL:
            raise visctrl.SimulationError(f"arm: Jacobian singular at t = {t:.4f} s, q = {q}")
        return np.linalg.solve(J, u)

    def output(t, q, u, params):
        J = jacobian(q)
        return np.concatenate([q, J @ joint_velocity(J, u)])

    return ct.nlsys(
        update,
        output,
        inputs=["u[0]", "u[1]"],
        outputs=["q[0]", "q[1]", "vel[0]", "vel[1]"],
        states=["q[0]", "q[1]"],
        name="arm",
    )


def numpy_loop(scenario: visctrl.Scenario) -> tuple[ct.InterconnectedSystem, np.ndarray]:
    """The kinematic loop of NumPy blocks and its initial state (as ``visctrl.loops``)."""
    cam = numpy_camera(scenario)
    xs0 = cam.output(0.0, [], scenario.arm.q0)
    systems = [
        numpy_reference(scenario),
        cam,
        numpy_identifier(scenario, complex(*xs0)),
        numpy_controller(scenario),
        numpy_arm(scenario),
    ]
    outputs = visctrl.loop_outputs(scenario)
    loop = ct.interconnect(
        systems, inplist=[], outlist=outputs, outputs=outputs, name="numpy_kinematic_loop"
    )
    prior = scenario.identifier.prior
    x0 = np.concatenate(
        [np.zeros(5), [prior.real, prior.imag], np.zeros(2), np.asarray(scenario.arm.q0)]
    )
    return loop, x0


# ----------------------------------------------------------------------------- benchmark
def run(loop: ct.InterconnectedSystem, T: np.ndarray, x0: np.ndarray):
    """One timed ``input_output_response`` call; returns ``(seconds, response)``."""
    start = time.perf_counter()
    resp = ct.input_output_response(
        loop,
        T,
        0,
        x0,
        solve_ivp_method=METHOD,
        solve_ivp_kwargs=dict(rtol=RTOL, atol=ATOL),
    )
    return time.perf_counter() - start, resp


def max_difference(a, b, name: str) -> float:
    """Largest ``|a - b|`` over the elements of signal ``name`` of two responses."""
    labels = [f"{name}[0]", f"{name}[1]"]
    return max(float(np.max(np.abs(a.outputs[k] - b.outputs[k]))) for k in labels)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of each loop (best kept)")
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time (s)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")

    scenario = visctrl.Scenario.paper("kinematic").replace(simulation={"duration": args.duration})
    T = scenario.simulation.time

    loop_a = visctrl.kinematic_loop(scenario)
    x0_a = visctrl.initial_state(loop_a)
    loop_b, x0_b = numpy_loop(scenario)
    if loop_b.state_labels != loop_a.state_labels:
        raise RuntimeError(f"state labels differ: {loop_b.state_labels} vs {loop_a.state_labels}")
    if loop_b.output_labels != loop_a.output_labels:
        raise RuntimeError("output labels differ")
    if not np.array_equal(x0_a, x0_b):
        raise RuntimeError(f"initial states differ: {x0_a} vs {x0_b}")

    times_a, times_b = [], []
    resp_a = resp_b = None
    for _ in range(args.repeats):
        wall, resp_a = run(loop_a, T, x0_a)
        times_a.append(wall)
        wall, resp_b = run(loop_b, T, x0_b)
        times_b.append(wall)

    best_a, best_b = min(times_a), min(times_b)
    dxs = max_difference(resp_a, resp_b, "xs")
    print(
        f"kinematic paper case: {args.duration:g} s, {T.size} output points, "
        f"{METHOD} rtol = atol = {RTOL:g}, best of {args.repeats} (interleaved)"
    )
    print(f"(a) visctrl blocks: {best_a:.3f} s   runs: {', '.join(f'{v:.3f}' for v in times_a)}")
    print(f"(b) NumPy blocks:   {best_b:.3f} s   runs: {', '.join(f'{v:.3f}' for v in times_b)}")
    print(f"ratio visctrl/numpy: {best_a / best_b:.3f}   (target <= 0.6)")
    print(f"max |xs_a - xs_b| = {dxs:.3e} px")
    print(f"max |xi_a - xi_b| = {max_difference(resp_a, resp_b, 'xi'):.3e} px/m")
    what = (
        "visctrl's blocks vs the same loop as plain NumPy `nlsys` blocks, kinematic paper "
        f"case ({args.duration:g} s), `input_output_response`, {METHOD}, "
        f"`rtol = atol = {RTOL:g}`"
    ).replace("e-0", "e-")
    result = (
        f"**{best_a / best_b:.2f}×** ({best_a:.2f} s vs {best_b:.2f} s, best of "
        f"{args.repeats}; the loops agree to {sci(dxs)} px)"
    )
    report(__file__, [Row(what, result, "≤ 0.6×")])


if __name__ == "__main__":
    main()
