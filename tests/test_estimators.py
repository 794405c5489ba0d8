"""Every estimator recovers xi; the algebraic and least-squares ones exactly."""

import math

import control as ct
import numpy as np
import pytest

import visctrl as vc
from visctrl.blocks.estimators import estimator


def _driven(spec, xi, omega=2 * math.pi / 0.8):
    """An estimator fed exact signals: v = 0.1 (cos wt, sin 2wt), z = xi int v + z0."""
    z0 = complex(120.0, -40.0)

    def out(t, x, u, params):
        w = 0.1 * complex(math.sin(omega * t) / omega, (1 - math.cos(2 * omega * t)) / (2 * omega))
        v = 0.1 * complex(math.cos(omega * t), math.sin(2 * omega * t))
        z = xi * w + z0
        return [z.real, z.imag, v.real, v.imag]

    source = ct.nlsys(None, out, inputs=0, outputs=["xs[0]", "xs[1]", "vel[0]", "vel[1]"])
    est = estimator(spec, z_ref=(z0.real, z0.imag))
    sys = ct.interconnect(
        [source, est], inplist=[], outlist=["xi[0]", "xi[1]"], outputs=["xi[0]", "xi[1]"]
    )
    return sys, vc.block_of(est).x0


def _estimate(form, T, **kw):
    xi = complex(-300.0, 260.0)
    spec = vc.IdentifierSpec(form=form, **kw)
    sys, x0 = _driven(spec, xi)
    _, sig, _ = vc.simulate_loop(sys, T, x0=x0, rtol=1e-11, atol=1e-11)
    return np.abs(sig["xi[0]"] + 1j * sig["xi[1]"] - xi) / abs(xi)


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_exact_estimators_are_exact_from_t0_plus_delta(form):
    T = np.linspace(0.0, 1.0, 1001)
    rel = _estimate(form, T)
    assert rel[T >= 0.003 + 1e-3].max() <= 1e-8
    assert rel[0] > 0.1  # the prior, before t0 + delta


@pytest.mark.parametrize("form", ["gradient", "rls"])
def test_adaptive_estimators_converge_only_asymptotically(form):
    T = np.linspace(0.0, 4.0, 2001)
    rel = _estimate(form, T)
    assert rel[-1] <= 1e-6
    # Not exact early on: still far off after t0 + delta + 1 ms.
    assert rel[np.searchsorted(T, 0.004)] > 1e-3
    # And decreasing over the run, second by second.
    marks = [rel[np.searchsorted(T, s)] for s in (0.5, 1.5, 2.5, 3.5)]
    assert all(b < a for a, b in zip(marks, marks[1:], strict=False))


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares", "gradient", "rls"])
def test_every_estimator_converges_in_the_paper_loop(form):
    sc = vc.Scenario.paper().replace(identifier={"form": form})
    r = vc.simulate(sc, backend="compiled")
    assert r.metrics["xi_rel_err_final"] <= 1e-6
    assert r.metrics["err_final"] <= 1e-3


@pytest.mark.parametrize(
    "key, value",
    [
        ("gain", -1.0),
        ("gain", 0.0),
        ("filter_rate", -5.0),
        ("normalization", 0.0),
        ("p0", -1.0),
        ("forgetting", 0.0),
        ("forgetting", 1.5),
        ("forgetting", -0.2),
    ],
)
def test_bad_estimator_tuning_names_the_key(key, value):
    with pytest.raises(vc.ScenarioError, match=rf"^identifier\.{key}:"):
        vc.IdentifierSpec(form="rls", **{key: value})


@pytest.mark.parametrize("form", ["least-squares", "gradient", "rls"])
@pytest.mark.parametrize("signal", ["xs", "v", 5, ["vel"]])
def test_a_velocity_signal_other_than_vel_or_u_is_refused(form, signal):
    # 'xs' would give the block two inputs of each label.
    spec = vc.IdentifierSpec(form=form)
    with pytest.raises(ValueError, match=r"^velocity_signal: expected one of vel, u, got "):
        estimator(spec, velocity_signal=signal)
    assert estimator(spec, velocity_signal="u").input_labels[2:] == ["u[0]", "u[1]"]


@pytest.mark.parametrize(
    "key, value",
    [
        ("transpose_gain", -0.5),
        ("transpose_kp", (1.0, -1.0)),
        ("transpose_kv", (-1.0, 1.0)),
        ("k1", (-1.0, 1.0)),
    ],
)
def test_bad_controller_tuning_names_the_key(key, value):
    with pytest.raises(vc.ScenarioError, match=rf"^controller\.{key}"):
        vc.ControllerSpec(law="transpose-jacobian", **{key: value})


def test_least_squares_output_is_the_regression_of_z_on_w():
    # xi = (tau S_zw - S_z conj(S_w)) / (tau S_ww - |S_w|^2) from the running
    # sums, written here with complex numbers independently of the block.
    spec = vc.IdentifierSpec(form="least-squares", guard=0.0)
    est = estimator(spec)
    rng = np.random.default_rng(5)
    labels = est.state_labels
    for _ in range(5):
        x = rng.normal(size=est.nstates)
        t = 0.2 + rng.random()
        # A reachable state: tau S_ww >= |S_w|^2 (Cauchy-Schwarz).
        w0, w1 = x[labels.index("int_w_0")], x[labels.index("int_w_1")]
        x[labels.index("int_ww")] = (w0**2 + w1**2 + rng.random()) / (t - spec.t0)
        s = dict(zip(labels, x, strict=True))
        Sw = s["int_w_0"] + 1j * s["int_w_1"]
        Szw = s["int_zw_0"] + 1j * s["int_zw_1"]
        Sz = s["int_z_0"] + 1j * s["int_z_1"]
        tau = t - spec.t0
        expected = (tau * Szw - Sz * np.conj(Sw)) / (tau * s["int_ww"] - abs(Sw) ** 2)
        y = est.output(t, x, np.zeros(4))
        np.testing.assert_allclose(y[0] + 1j * y[1], expected, rtol=1e-12)


@pytest.mark.parametrize("form", ["gradient", "rls"])
def test_adaptive_estimators_started_late_do_not_overshoot(form):
    # The swapping filters run from the start, so at t0 they are matched to the
    # measurement and the estimate moves from the prior towards xi at once.
    sc = vc.Scenario.paper().replace(identifier={"form": form, "t0": 0.5})
    r = vc.simulate(sc, backend="compiled")
    xi = sc.camera.xi
    rel = np.abs(r.signals["xi[0]"] + 1j * r.signals["xi[1]"] - xi) / abs(xi)
    prior_err = abs(sc.identifier.prior - xi) / abs(xi)
    assert rel.max() <= prior_err * (1 + 1e-12)
    assert rel[-1] < 1e-6
