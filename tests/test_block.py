"""The CasADi-backed python-control systems: zero-input evaluation, buffer lifetime, checks."""

from __future__ import annotations

import gc
import re

import casadi as ca
import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl
from visctrl import ArmSpec, SimulationError, block_of
from visctrl.model.kinematics import KinematicsFunctions

FACTORIES = {
    "camera": lambda: visctrl.camera(),
    "kinematic_arm": lambda: visctrl.kinematic_arm(),
    "dynamic_arm": lambda: visctrl.dynamic_arm(),
    "reference": lambda: visctrl.reference(),
    "identifier-paper": lambda: visctrl.algebraic_identifier(),
    "identifier-double": lambda: visctrl.algebraic_identifier(
        visctrl.IdentifierSpec(form="double-integral")
    ),
    "pi_controller": lambda: visctrl.pi_controller(),
    "calibrated_pi_controller": lambda: visctrl.calibrated_pi_controller(-400 + 0j),
    "joint_pd": lambda: visctrl.joint_pd(),
    "kinematic_arm-3": lambda: visctrl.kinematic_arm(
        ArmSpec(link_lengths=(0.4, 0.3, 0.2), q0=(0.3, 0.5, 0.5))
    ),
}


def _evaluate_directly(sys, t, x, u):
    """Output and state derivative from the block's CasADi functions, called directly."""
    block = block_of(sys)
    y = np.array(block.output_function(t, t, x, u, block.p_values)).ravel()
    dx = None
    if block.states:
        dx = np.array(block.dynamics_function(t, t, x, u, block.p_values)[0]).ravel()
    return y, dx


def _regular_state(name, rng, sys):
    """A random state and input away from singular configurations."""
    x = rng.normal(size=sys.nstates)
    if "arm" in name or name == "joint_pd":
        n = sys.nstates if name != "dynamic_arm" else sys.nstates // 2
        x[:n] = rng.uniform(0.3, 1.2, n) * rng.choice([-1, 1], n)
    u = rng.normal(size=sys.ninputs)
    if name == "joint_pd":
        u[:2] = rng.uniform(0.3, 1.2, 2)  # q inputs
    if name.startswith("identifier"):
        x[-2:] = (-400.0, 10.0)
    return x, u


@pytest.mark.parametrize("name", list(FACTORIES))
def test_outputs_finite_at_zero_state_and_inputs(name):
    sys = FACTORIES[name]()
    for t in (0.0, 0.5, 3.0):
        y = sys.output(t, np.zeros(sys.nstates), np.zeros(sys.ninputs))
        assert y.shape == (sys.noutputs,)
        assert np.all(np.isfinite(y)), (name, t, y)


def test_interconnect_with_zero_inputs_evaluates():
    """An interconnect of the blocks evaluates outputs at zero inputs without NaN."""
    loop = visctrl.kinematic_loop(visctrl.Scenario.paper())
    x0 = visctrl.initial_state(loop)
    dx = loop.dynamics(0.0, x0, np.zeros(loop.ninputs))
    assert np.all(np.isfinite(dx))
    y = loop.output(0.0, x0, np.zeros(loop.ninputs))
    assert np.all(np.isfinite(y))


def _build(name):
    sys = FACTORIES[name]()  # nothing but the system leaves this frame
    return sys


@pytest.mark.parametrize("name", list(FACTORIES))
def test_buffer_stays_alive_after_gc(name):
    sys = _build(name)
    gc.collect()
    rng = np.random.default_rng(7)
    previous = None
    for _ in range(300):
        t = rng.uniform(0.0, 6.0)
        x, u = _regular_state(name, rng, sys)
        y = sys.output(t, x, u)
        y_ref, dx_ref = _evaluate_directly(sys, t, x, u)
        assert_allclose(y, y_ref, rtol=1e-14, atol=1e-14)
        if dx_ref is not None:
            assert_allclose(sys.dynamics(t, x, u), dx_ref, rtol=1e-14, atol=1e-14)
        if previous is not None:
            # Results are copies, not views of the reused output buffer.
            assert_allclose(previous[1], previous[0], rtol=0, atol=0)
        previous = (y, y.copy())
        gc.collect(0)


def test_camera_output_closed_form():
    """xs = alpha R(theta) f(q) + beta, with everything from the closed forms."""
    spec = visctrl.CameraSpec()
    cam = visctrl.camera(spec)
    alpha = spec.scale * spec.focal_length / (spec.focal_length - spec.depth)
    th = np.radians(spec.theta_deg)
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    l1, l2 = 0.3, 0.21
    rng = np.random.default_rng(3)
    for q in rng.uniform(-np.pi, np.pi, (5, 2)):
        f = np.array(
            [l1 * np.cos(q[0]) + l2 * np.cos(q.sum()), l1 * np.sin(q[0]) + l2 * np.sin(q.sum())]
        )
        expected = alpha * R @ (f - np.asarray(spec.optical_axis)) + spec.image_center
        assert_allclose(cam.output(0.0, [], q), expected, rtol=1e-12, atol=1e-10)


def test_singular_jacobian_stops_the_run():
    arm = ArmSpec()  # q0 = (2.0, -1.5)
    l1, l2 = arm.link_lengths
    sys = visctrl.kinematic_arm(arm)
    p0 = KinematicsFunctions(arm.link_lengths).position(arm.q0)
    speed = 0.1
    u = speed * p0 / np.linalg.norm(p0)  # radially outward: the arm stretches, q2 -> 0
    time = np.linspace(0.0, 3.0, 301)
    with pytest.raises(SimulationError, match=r"t = ") as info:
        ct.input_output_response(sys, time, np.tile(u[:, None], (1, time.size)), X0=arm.q0)
    msg = str(info.value)
    m = re.search(r"t = ([-+0-9.e]+) s, q = \[([^\]]*)\]", msg)
    assert m, msg
    t_hit = float(m.group(1))
    q_hit = np.array([float(v) for v in m.group(2).split(",")])
    # Under a constant radial command the reach grows linearly, |f| = |f(q0)| + speed t,
    # and the arm is fully stretched (q2 = 0) at (l1 + l2 - |f(q0)|) / speed.
    r0 = np.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * np.cos(arm.q0[1]))
    assert_allclose(np.linalg.norm(p0), r0, rtol=1e-12)
    assert_allclose(t_hit, (l1 + l2 - r0) / speed, rtol=0, atol=5e-3)
    assert q_hit.shape == (2,)
    assert abs(q_hit[1]) < 1e-2
    assert abs(l1 * l2 * np.sin(q_hit[1])) / (l1 + l2) ** 2 < 2e-3
    assert isinstance(info.value, RuntimeError)


def test_singular_dynamics_evaluation_names_time_and_angles():
    sys = visctrl.kinematic_arm()
    with pytest.raises(SimulationError, match=r"^arm: .*t = 1\.2500 s, q = \[0\.7000, 0\.0000\]"):
        sys.dynamics(1.25, [0.7, 0.0], [0.1, 0.0])
    # Just off the singularity the derivative is finite: J(q) dq = u.
    q = np.array([0.7, 0.3])
    dq = sys.dynamics(1.25, q, [0.1, 0.0])
    assert_allclose(
        KinematicsFunctions((0.3, 0.21)).jacobian(q) @ dq, [0.1, 0.0], rtol=1e-12, atol=1e-14
    )


def test_joint_pd_singular_input_raises():
    pd = visctrl.joint_pd()
    with pytest.raises(SimulationError, match=r"^joint_pd: .*t = 0\.5000 s"):
        pd.dynamics(0.5, [2.0, -1.5], [1.0, 0.0, 0.0, 0.0, 0.1, 0.0])


def test_block_of_plain_system_raises():
    plain = ct.nlsys(None, lambda t, x, u, params: u, inputs=1, outputs=1, name="plain_gain")
    with pytest.raises(TypeError, match=r"'plain_gain'"):
        block_of(plain)
    assert block_of(visctrl.camera()).name == "camera"


def _pendulum(**changes):
    t, ts, x, u, p = visctrl.blocks.block.symbols(2, 1, 1)
    made = dict(
        t=t, ts=ts, x=x, u=u, p=p, y=x, dx=ca.vertcat(x[1], -p[0] * ca.sin(x[0]) + u[0]),
        inputs=["f[0]"], outputs=["q[0]", "q[1]"], states=["q0", "q1"], params=["g"],
        p_values=[9.81], x0=[0.3, 0.0],
    )  # fmt: skip
    made.update(changes)
    return visctrl.Block("pendulum", **{k: v(p, u) if callable(v) else v for k, v in made.items()})


@pytest.mark.parametrize(
    ("changes", "error", "match"),
    [
        # One derivative for two states: python-control would broadcast it to both.
        ({"dx": lambda p, u: p[0] * u[0]}, ValueError, r"^dx: pendulum has 2 entries, got 1"),
        ({"outputs": ["q", "q"]}, ValueError, r"^outputs: pendulum names 'q' twice"),
        ({"states": ["s", "s"]}, ValueError, r"^states: pendulum names 's' twice"),
        ({"x0": [float("nan"), 0.0]}, ValueError, r"^x0: pendulum's initial state must be fin"),
        ({"dt": True}, TypeError, r"^dt: pendulum needs a sampling period \(s\), got True"),
        ({"dt": "0.01"}, TypeError, r"^dt: pendulum needs a sampling period"),
    ],
)
def test_a_block_that_python_control_would_misread_is_refused(changes, error, match):
    with pytest.raises(error, match=match):
        _pendulum(**changes)
    assert _pendulum(dt=np.float32(0.01)).dt == pytest.approx(0.01)
