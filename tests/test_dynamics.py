"""The articulated-body forward dynamics against the Lagrangian, and its growth in the links."""

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl
from visctrl.blocks.block import block_of
from visctrl.model.dynamics import forward_dynamics
from visctrl.model.kinematics import bias_vector, inertia_matrix, kinetic_energy


def _links(n, seed=7):
    rng = np.random.default_rng(seed + n)
    lengths = rng.uniform(0.1, 0.5, n)
    masses = rng.uniform(0.5, 3.0, n)
    return (
        lengths,
        lengths * rng.uniform(0.2, 0.8, n),
        masses,
        masses * lengths**2 / 12 * rng.uniform(0.5, 1.5, n),
    )


def _symbols(n):
    return ca.SX.sym("q", n), ca.SX.sym("dq", n), ca.SX.sym("tau", n)


@pytest.mark.parametrize("n", [2, 3, 5, 8])
def test_the_recursion_is_the_lagrangians_mechanics(n):
    links = _links(n)
    q, dq, tau = _symbols(n)
    T = kinetic_energy(q, dq, *links)
    H, c = inertia_matrix(T, dq), bias_vector(T, q, dq)
    aba = ca.Function("aba", [q, dq, tau], [forward_dynamics(q, dq, tau, *links)])
    # H ddq + C dq = tau, the Lagrangian's, with ddq from the recursion.
    residual = ca.Function("r", [q, dq, tau], [H @ aba(q, dq, tau) + c - tau])
    scale = ca.Function("s", [q, dq, tau], [ca.norm_inf(H) * ca.norm_inf(aba(q, dq, tau))])
    rng = np.random.default_rng(n)
    for _ in range(10):
        args = (rng.uniform(-np.pi, np.pi, n), rng.normal(scale=2.0, size=n), rng.normal(size=n))
        r = np.abs(np.array(residual(*args))).max()
        assert r <= 1e-13 * (float(scale(*args)) + np.abs(args[2]).max())


@pytest.mark.parametrize("n", [2, 5])
def test_the_recursion_balances_power(n):
    # dT/dt = dT/dq dq + dT/ddq ddq must equal the power tau . dq (no gravity, no friction).
    links = _links(n, seed=11)
    q, dq, tau = _symbols(n)
    T = kinetic_energy(q, dq, *links)
    ddq = forward_dynamics(q, dq, tau, *links)
    dT = ca.gradient(T, q).T @ dq + ca.gradient(T, dq).T @ ddq
    f = ca.Function("p", [q, dq, tau], [dT, tau.T @ dq])
    rng = np.random.default_rng(3)
    for _ in range(10):
        rate, power = f(rng.uniform(-3, 3, n), rng.normal(size=n), rng.normal(size=n))
        assert_allclose(float(rate), float(power), rtol=1e-11, atol=1e-12)


def test_a_torque_on_the_last_joint_of_a_stretched_arm_is_closed_form():
    # Two unit rods at rest, stretched: H = [[m(l^2/4 + (l + l/2)^2) + m l^2/4 ..]]; solved by hand.
    q, dq, tau = _symbols(2)
    links = ((1.0, 1.0), (0.5, 0.5), (1.0, 1.0), (1 / 12, 1 / 12))
    f = ca.Function("f", [q, dq, tau], [forward_dynamics(q, dq, tau, *links)])
    # H = [[I1 + I2 + m1 c1^2 + m2 (l1^2 + c2^2 + 2 l1 c2), I2 + m2 (c2^2 + l1 c2)],
    #      [I2 + m2 (c2^2 + l1 c2), I2 + m2 c2^2]] at q2 = 0.
    h11 = 1 / 12 + 1 / 12 + 0.25 + (1 + 0.25 + 1)
    h12 = 1 / 12 + 0.25 + 0.5
    h22 = 1 / 12 + 0.25
    expected = np.linalg.solve([[h11, h12], [h12, h22]], [0.0, 1.0])
    assert_allclose(np.array(f([0.3, 0.0], [0, 0], [0, 1])).ravel(), expected, rtol=1e-14)


def test_the_dynamic_arms_expression_grows_linearly_in_the_links():
    counts = {}
    for n in (3, 5, 7):
        arm = visctrl.ArmSpec(link_lengths=(0.2,) * n, q0=(0.3,) * n)
        b = block_of(visctrl.dynamic_arm(arm))
        counts[n] = ca.Function("dx", [b.x, b.u], [b.dx]).n_instructions()
    # Each two links more cost the same (the Lagrangian's grew as n^2 and more).
    first, second = counts[5] - counts[3], counts[7] - counts[5]
    assert abs(second - first) <= 0.1 * first
