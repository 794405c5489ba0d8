"""Kinematics and Lagrangian dynamics against closed forms, finite differences and physics."""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl
from visctrl import ArmSpec, block_of
from visctrl.model.kinematics import (
    KinematicsFunctions,
    bias_vector,
    forward_kinematics,
    inertia_matrix,
    jacobian,
    kinetic_energy,
    reach_annulus,
)

RNG_SEED = 20240611


# ----------------------------------------------------------------------------- helpers
def _random_lengths(rng, n):
    return tuple(rng.uniform(0.1, 0.6, n))


def _random_arm(rng, n=2):
    lengths = _random_lengths(rng, n)
    return ArmSpec(
        link_lengths=lengths,
        com_lengths=tuple(rng.uniform(0.1, 0.9) * v for v in lengths),
        masses=tuple(rng.uniform(0.5, 5.0, n)),
        inertias=tuple(rng.uniform(0.01, 0.5, n)),
        q0=(0.4,) * n,
    )


def _dynamics_functions(arm: ArmSpec):
    """Numerical CasADi functions T(q, dq), H(q, dq), c(q, dq), f(q), J(q) of an arm."""
    n = arm.n
    q = ca.SX.sym("q", n)
    dq = ca.SX.sym("dq", n)
    T = kinetic_energy(q, dq, arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias)
    return {
        "T": ca.Function("T", [q, dq], [T]),
        "H": ca.Function("H", [q, dq], [inertia_matrix(T, dq)]),
        "c": ca.Function("c", [q, dq], [bias_vector(T, q, dq)]),
        "p": ca.Function("p", [q, dq], [ca.gradient(T, dq)]),
        "f": ca.Function("f", [q], [forward_kinematics(q, arm.link_lengths)]),
        "J": ca.Function("J", [q], [jacobian(q, arm.link_lengths)]),
    }


def _num(f, *args):
    return np.array(f(*args), dtype=float)


def _fd_jacobian(fun, q, h=1e-6):
    """Central finite differences of a vector function of q."""
    q = np.asarray(q, dtype=float)
    cols = []
    for i in range(q.size):
        e = np.zeros(q.size)
        e[i] = h
        cols.append((np.ravel(fun(q + e)) - np.ravel(fun(q - e))) / (2 * h))
    return np.column_stack(cols)


def _fd_hessian_dq(T, q, dq, h=1e-2):
    """Second central differences of the kinetic energy in dq."""
    n = dq.size
    H = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            ei = np.zeros(n)
            ej = np.zeros(n)
            ei[i] = h
            ej[j] = h
            H[i, j] = (
                float(T(q, dq + ei + ej))
                - float(T(q, dq + ei - ej))
                - float(T(q, dq - ei + ej))
                + float(T(q, dq - ei - ej))
            ) / (4 * h * h)
    return H


def _fd_bias(T, q, dq, h=1e-5):
    """``c = d/dt(dT/d dq) - dT/dq`` at ``ddq = 0``, by finite differences of T alone."""
    n = q.size

    def momentum(qq):
        # dT/d dq by central differences in dq; exact up to rounding (T is quadratic in dq).
        return _fd_jacobian(lambda v: float(T(qq, v)), dq, h=1e-2).ravel()

    dp_dt = (momentum(q + h * dq) - momentum(q - h * dq)) / (2 * h)
    dT_dq = _fd_jacobian(lambda qq: float(T(qq, dq)), q, h=h).ravel()
    assert dp_dt.shape == dT_dq.shape == (n,)
    return dp_dt - dT_dq


def _closed_form_H(arm: ArmSpec, q):
    l1, _ = arm.link_lengths
    lc1, lc2 = arm.com_lengths
    m1, m2 = arm.masses
    I1, I2 = arm.inertias
    c2 = np.cos(q[1])
    H11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + I1 + I2
    H12 = m2 * (lc2**2 + l1 * lc2 * c2) + I2
    H22 = m2 * lc2**2 + I2
    return np.array([[H11, H12], [H12, H22]])


def _closed_form_c(arm: ArmSpec, q, dq):
    l1, _ = arm.link_lengths
    _, lc2 = arm.com_lengths
    _, m2 = arm.masses
    h = m2 * l1 * lc2 * np.sin(q[1])
    return np.array([-h * (2 * dq[0] * dq[1] + dq[1] ** 2), h * dq[0] ** 2])


def _two_link_arms():
    rng = np.random.default_rng(RNG_SEED)
    return [pytest.param(ArmSpec(), id="paper"), pytest.param(_random_arm(rng), id="random")]


# ----------------------------------------------------------------------------- kinematics
@pytest.mark.parametrize("n", [2, 3, 4])
def test_jacobian_matches_central_differences(n):
    rng = np.random.default_rng(RNG_SEED + n)
    kin = KinematicsFunctions(_random_lengths(rng, n))
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, n)
        J = kin.jacobian(q)
        assert J.shape == (2, n)
        assert_allclose(J, _fd_jacobian(kin.position, q), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8])
def test_jacobian_is_casadis_derivative_of_the_end_point(n):
    # Written out column by column; CasADi's own derivative of f(q) to rounding.
    rng = np.random.default_rng(RNG_SEED + 10 * n)
    lengths = _random_lengths(rng, n)
    q = ca.SX.sym("q", n)
    ours = ca.Function("J", [q], [jacobian(q, lengths)])
    theirs = ca.Function("dfdq", [q], [ca.jacobian(forward_kinematics(q, lengths), q)])
    # Each angle's sum taken directly, not by the angle-addition formulas.
    phi = ca.cumsum(q)
    direct = ca.vertcat(
        sum(l * ca.cos(p) for l, p in zip(lengths, ca.vertsplit(phi), strict=True)),
        sum(l * ca.sin(p) for l, p in zip(lengths, ca.vertsplit(phi), strict=True)),
    )
    plain = ca.Function("f", [q], [direct])
    fk = ca.Function("fk", [q], [forward_kinematics(q, lengths)])
    for _ in range(5):
        v = rng.uniform(-np.pi, np.pi, n)
        assert_allclose(ours(v), theirs(v), rtol=1e-12, atol=1e-14)
        assert_allclose(fk(v), plain(v), rtol=1e-12, atol=1e-14)


def test_jacobian_grows_by_the_same_for_each_link():
    # Each column from the one after it: linear in the links, where CasADi's
    # derivative of the angle-addition chain grows faster.
    def count(n, derive=False):
        q = ca.SX.sym("q", n)
        lengths = [0.3] * n
        J = ca.jacobian(forward_kinematics(q, lengths), q) if derive else jacobian(q, lengths)
        return ca.Function("J", [q], [J]).n_instructions()

    steps = np.diff([count(n) for n in (3, 4, 5, 6, 7, 8)])
    assert np.all(steps == steps[0]) and steps[0] > 0
    assert count(8) < count(8, derive=True)


def test_jacobian_two_links_closed_form():
    rng = np.random.default_rng(RNG_SEED)
    l1, l2 = 0.37, 0.22
    kin = KinematicsFunctions((l1, l2))
    for q in [(0.0, 0.0), (np.pi / 2, -np.pi / 3), *rng.uniform(-np.pi, np.pi, (5, 2))]:
        s1, c1 = np.sin(q[0]), np.cos(q[0])
        s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
        expected = np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])
        assert_allclose(kin.jacobian(q), expected, rtol=1e-13, atol=1e-15)


def test_forward_kinematics_two_links_closed_form():
    rng = np.random.default_rng(RNG_SEED)
    l1, l2 = 0.3, 0.21
    kin = KinematicsFunctions((l1, l2))
    qs = rng.uniform(-np.pi, np.pi, (2, 7))
    expected = np.vstack(
        [
            l1 * np.cos(qs[0]) + l2 * np.cos(qs[0] + qs[1]),
            l1 * np.sin(qs[0]) + l2 * np.sin(qs[0] + qs[1]),
        ]
    )
    for k in range(qs.shape[1]):
        assert_allclose(kin.position(qs[:, k]), expected[:, k], rtol=1e-13, atol=1e-15)
    assert_allclose(kin.positions(qs), expected, rtol=1e-13, atol=1e-15)
    # Stretched out along the x axis, and folded back.
    assert_allclose(kin.position((0.0, 0.0)), (l1 + l2, 0.0), rtol=0, atol=1e-15)
    assert_allclose(kin.position((0.0, np.pi)), (l1 - l2, 0.0), rtol=0, atol=1e-15)


def test_kinematics_of_a_three_link_chain_against_the_closed_form():
    # f = sum_i l_i (cos phi_i, sin phi_i), phi_i = q_1 + ... + q_i, and column k
    # of J sums l_i (-sin phi_i, cos phi_i) over the links from k outwards.
    rng = np.random.default_rng(RNG_SEED)
    arm = _random_arm(rng, 3)
    lengths = np.asarray(arm.link_lengths)
    fns = _dynamics_functions(arm)
    kin = KinematicsFunctions(arm.link_lengths)
    for q in rng.uniform(-np.pi, np.pi, (4, 3)):
        phi = np.cumsum(q)
        f = np.array([lengths @ np.cos(phi), lengths @ np.sin(phi)])
        J = np.array(
            [
                [-(lengths[k:] @ np.sin(phi[k:])) for k in range(3)],
                [lengths[k:] @ np.cos(phi[k:]) for k in range(3)],
            ]
        )
        for position, jac in (
            (_num(fns["f"], q).ravel(), _num(fns["J"], q)),
            (kin.position(q), kin.jacobian(q)),
        ):
            assert_allclose(position, f, rtol=1e-13, atol=1e-15)
            assert_allclose(jac, J, rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------- inertia matrix
@pytest.mark.parametrize("arm", _two_link_arms())
def test_inertia_matrix_two_links_closed_form(arm):
    rng = np.random.default_rng(RNG_SEED)
    fns = _dynamics_functions(arm)
    for q in [np.zeros(2), np.array([0.3, np.pi]), *rng.uniform(-np.pi, np.pi, (5, 2))]:
        dq = rng.normal(size=2)
        assert_allclose(_num(fns["H"], q, dq), _closed_form_H(arm, q), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("arm", _two_link_arms())
def test_inertia_matrix_depends_on_q2_only(arm):
    """H does not depend on q1 or dq, only on q2."""
    rng = np.random.default_rng(RNG_SEED + 1)
    fns = _dynamics_functions(arm)
    q2 = 0.7
    ref = _num(fns["H"], [0.0, q2], [0.0, 0.0])
    for q1 in rng.uniform(-np.pi, np.pi, 4):
        H = _num(fns["H"], [q1, q2], rng.normal(size=2))
        assert_allclose(H, ref, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3])
def test_inertia_matrix_matches_second_differences_of_energy(n):
    rng = np.random.default_rng(RNG_SEED + 10 * n)
    arms = [_random_arm(rng, n)] + ([ArmSpec()] if n == 2 else [])
    for arm in arms:
        fns = _dynamics_functions(arm)
        for _ in range(3):
            q = rng.uniform(-np.pi, np.pi, n)
            dq = rng.normal(size=n)
            H_fd = _fd_hessian_dq(fns["T"], q, dq)
            assert_allclose(_num(fns["H"], q, dq), H_fd, rtol=1e-8, atol=1e-9)
            # The kinetic energy is the quadratic form of H.
            H = _num(fns["H"], q, dq)
            assert_allclose(float(fns["T"](q, dq)), 0.5 * dq @ H @ dq, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_inertia_matrix_symmetric_positive_definite(n):
    rng = np.random.default_rng(RNG_SEED + 100 * n)
    arm = _random_arm(rng, n)
    fns = _dynamics_functions(arm)
    for q in rng.uniform(-np.pi, np.pi, (10, n)):
        H = _num(fns["H"], q, np.zeros(n))
        assert_allclose(H, H.T, rtol=1e-14, atol=1e-15)
        assert np.linalg.eigvalsh(H).min() > 0


# ----------------------------------------------------------------------------- bias vector
@pytest.mark.parametrize("arm", _two_link_arms())
def test_bias_vector_two_links_closed_form(arm):
    rng = np.random.default_rng(RNG_SEED + 2)
    fns = _dynamics_functions(arm)
    for _ in range(6):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.normal(scale=2.0, size=2)
        assert_allclose(
            _num(fns["c"], q, dq).ravel(), _closed_form_c(arm, q, dq), rtol=1e-11, atol=1e-13
        )
    # No velocity, no bias; stretched arm (q2 = 0), no bias.
    assert_allclose(_num(fns["c"], [0.4, 1.1], [0.0, 0.0]).ravel(), 0.0, rtol=0, atol=1e-15)
    assert_allclose(_num(fns["c"], [0.4, 0.0], [1.0, -2.0]).ravel(), 0.0, rtol=0, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3])
def test_bias_vector_matches_finite_differences_of_energy(n):
    rng = np.random.default_rng(RNG_SEED + 3 * n)
    arm = _random_arm(rng, n)
    fns = _dynamics_functions(arm)
    for _ in range(3):
        q = rng.uniform(-np.pi, np.pi, n)
        dq = rng.normal(size=n)
        assert_allclose(
            _num(fns["c"], q, dq).ravel(), _fd_bias(fns["T"], q, dq), rtol=1e-6, atol=1e-8
        )


# ----------------------------------------------------------------------------- physics
@pytest.mark.parametrize(
    "arm",
    [
        pytest.param(ArmSpec(dq0=(1.0, -2.0)), id="paper"),
        pytest.param(
            ArmSpec(link_lengths=(0.4, 0.3, 0.2), q0=(0.3, 0.8, -0.6), dq0=(2.0, -1.0, 3.0)),
            id="three-links",
        ),
    ],
)
def test_free_arm_conserves_energy_and_base_momentum(arm):
    """Zero torque, horizontal plane: T and the momentum conjugate to q1 are constant."""
    sys = visctrl.dynamic_arm(arm)
    x0 = block_of(sys).x0
    n = arm.n
    time = np.linspace(0.0, 1.0, 201)
    resp = ct.input_output_response(
        sys,
        time,
        np.zeros((n, time.size)),
        X0=x0,
        solve_ivp_method="DOP853",
        solve_ivp_kwargs={"rtol": 1e-11, "atol": 1e-11},
    )
    assert resp.success
    q = np.vstack([resp.outputs[f"q[{i}]"] for i in range(n)])
    dq = np.vstack([resp.outputs[f"dq[{i}]"] for i in range(n)])
    # The arm must actually move, or the check is empty.
    assert np.ptp(q[1]) > 0.1
    fns = _dynamics_functions(arm)
    energy = np.array([float(fns["T"](q[:, k], dq[:, k])) for k in range(time.size)])
    p1 = np.array([float(fns["p"](q[:, k], dq[:, k])[0]) for k in range(time.size)])
    assert_allclose(energy, energy[0], rtol=1e-8, atol=0)
    assert_allclose(p1, p1[0], rtol=0, atol=1e-8 * np.abs(p1).max() + 1e-12)
    # vel output is J(q) dq.
    vel = np.vstack([resp.outputs["vel[0]"], resp.outputs["vel[1]"]])
    for k in (0, 100, 200):
        assert_allclose(vel[:, k], _num(fns["J"], q[:, k]) @ dq[:, k], rtol=1e-12, atol=1e-14)


def test_dynamic_arm_acceleration_solves_lagrange_equations():
    """At a random state and torque, H ddq + c = tau with the closed-form H and c."""
    rng = np.random.default_rng(RNG_SEED + 7)
    arm = _random_arm(rng, 2)
    sys = visctrl.dynamic_arm(arm)
    for _ in range(4):
        q = rng.uniform(-np.pi, np.pi, 2)
        dq = rng.normal(size=2)
        tau = rng.normal(size=2)
        dx = sys.dynamics(0.0, np.concatenate([q, dq]), tau)
        assert_allclose(dx[:2], dq, rtol=1e-15, atol=0)
        residual = _closed_form_H(arm, q) @ dx[2:] + _closed_form_c(arm, q, dq) - tau
        assert_allclose(residual, 0.0, rtol=0, atol=1e-11)


# ----------------------------------------------------------------------------- workspace
@pytest.mark.parametrize(
    ("lengths", "expected"),
    [
        ((0.3, 0.21), (0.09, 0.51)),
        ((0.21, 0.3), (0.09, 0.51)),
        ((0.5, 0.5), (0.0, 1.0)),
        ((1.0, 0.2, 0.3), (0.5, 1.5)),
        ((0.3, 0.3, 0.3), (0.0, 0.9)),
        ((0.1, 0.8, 0.2, 0.1), (0.4, 1.2)),
    ],
)
def test_reach_annulus(lengths, expected):
    inner, outer = reach_annulus(lengths)
    assert_allclose((inner, outer), expected, rtol=1e-12, atol=1e-15)
    # Every configuration lies in the annulus, and sampled radii come near both ends.
    rng = np.random.default_rng(RNG_SEED)
    kin = KinematicsFunctions(lengths)
    qs = rng.uniform(-np.pi, np.pi, (len(lengths), 20000))
    r = np.hypot(*kin.positions(qs))
    assert r.min() >= inner - 1e-12
    assert r.max() <= outer + 1e-12
    assert r.max() > outer - 0.02 * outer
    assert r.min() < inner + 0.05 * outer


def test_manipulability_two_links():
    l1, l2 = 0.3, 0.21
    kin = KinematicsFunctions((l1, l2))
    # sqrt(det(J J^T)) turns the rounding of det (~1e-17) into ~1e-8: far below the
    # singularity threshold of 1e-4, which is what matters.
    for q1 in (-2.0, 0.0, 1.3):
        assert_allclose(kin.manipulability((q1, 0.0)), 0.0, rtol=0, atol=1e-7)
        assert_allclose(kin.manipulability((q1, np.pi)), 0.0, rtol=0, atol=1e-7)
        assert kin.manipulability((q1, 0.0)) < visctrl.model.kinematics.SINGULARITY_TOL
    rng = np.random.default_rng(RNG_SEED)
    for q in rng.uniform(-np.pi, np.pi, (6, 2)):
        # det(J J^T) = (l1 l2 sin q2)^2 for two links.
        expected = abs(l1 * l2 * np.sin(q[1])) / (l1 + l2) ** 2
        assert_allclose(kin.manipulability(q), expected, rtol=1e-10, atol=1e-14)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_one_configuration_is_evaluated_as_the_casadi_call_does_bit_for_bit(n):
    # One configuration goes through this thread's buffers; the call (any
    # other shape) converts to and from DM: the same CasADi evaluation.
    import threading

    rng = np.random.default_rng(RNG_SEED + n)
    kin = KinematicsFunctions(_random_lengths(rng, n))
    qs = rng.uniform(-2 * np.pi, 2 * np.pi, (50, n))

    def compare(out: list) -> None:
        for q in qs:
            fk = np.array(kin._fk(q)).squeeze()
            out.append(np.array_equal(kin.position(q), fk) and kin.position(q).shape == (2,))
            out.append(np.array_equal(kin.position(list(q)), fk))
            out.append(kin.point(q) == complex(*fk))
            out.append(np.array_equal(kin.jacobian(q), np.array(kin._J(q))))
            w = kin.manipulability(q)
            out.append(type(w) is float and w == float(kin._w(q)))

    here, there = [], []
    compare(here)
    worker = threading.Thread(target=compare, args=(there,))
    worker.start()
    worker.join(timeout=60)
    assert not worker.is_alive()
    assert all(here) and len(there) == len(here) and all(there)
    # Many configurations at once still map over the columns.
    assert_allclose(kin.position(qs.T)[:, 3], kin.position(qs[3]), rtol=0, atol=0)


def test_the_numeric_functions_refuse_what_is_no_configuration():
    kf = visctrl.kinematics_functions((0.3, 0.21))
    for method in (kf.point, kf.position, kf.jacobian, kf.manipulability):
        with pytest.raises(ValueError, match=r"^q: expected 2 joint angles \(rad\)"):
            method((1.0, 2.0, 3.0))
        with pytest.raises(TypeError, match=r"^q: expected 2 joint angles \(rad\), got 'ab'"):
            method("ab")
    for method in (kf.jacobian, kf.manipulability):  # one configuration only
        with pytest.raises(ValueError, match=r"got an array of shape \(\)$"):
            method(1.0)
    # Many configurations, a column each, where a position is asked for.
    q = np.array([[0.0, 0.5], [0.0, -1.0]])
    np.testing.assert_array_equal(kf.position(q)[:, 1], kf.position(q[:, 1]))


def test_the_singularity_checks_signed_measure_is_det_j():
    # Two links: l1 l2 sin(q2), the determinant of J in closed form.
    from visctrl.blocks.arm import singularity_check

    lengths = (0.3, 0.21)
    q = ca.SX.sym("q", 2)
    check = singularity_check("arm", q, lengths)
    f = ca.Function("f", [q], [check.signed, ca.det(jacobian(q, lengths))])
    rng = np.random.default_rng(RNG_SEED)
    for qv in rng.uniform(-np.pi, np.pi, size=(50, 2)):
        signed, det = (float(v) for v in f(qv))
        assert signed == pytest.approx(det, rel=1e-12, abs=1e-16)
    assert singularity_check("arm", ca.SX.sym("q", 3), (0.3, 0.2, 0.1)).signed is None


def test_the_per_thread_buffers_let_their_functions_go():
    import gc

    from visctrl.model import buffers

    KinematicsFunctions((0.3, 0.21)).point((0.1, 0.2))
    gc.collect()
    before = len(buffers._LOCAL.cache)
    for i in range(20):  # geometries a batch might go through, each once
        KinematicsFunctions((0.3, 0.2 + 1e-3 * i)).point((0.1, 0.2))
    kept = KinematicsFunctions((0.3, 0.21))
    assert kept.point((0.1, 0.2)) == kept.point((0.1, 0.2))
    gc.collect()
    assert len(buffers._LOCAL.cache) == before + 1  # kept's function alone
