"""The algebraic identifier is exact (paper §4, docs/design.md §2)."""

import math

import numpy as np
import pytest
from conftest import rel_xi_error

import visctrl as vc


def _run(theta_deg=30.0, form="paper", model="kinematic", duration=1.0, **ident):
    sc = vc.Scenario.paper(model).replace(
        camera={"theta_deg": theta_deg},
        identifier={"form": form, **ident},
        simulation={"duration": duration},
    )
    return vc.simulate(sc)


@pytest.mark.parametrize("form", ["paper", "double-integral"])
@pytest.mark.parametrize("theta_deg", [30.0, 90.0, 135.0, -170.0])
def test_exact_on_kinematic_loop(theta_deg, form):
    r = _run(theta_deg, form)
    idn = r.scenario.identifier
    after = r.time >= idn.t0 + idn.delta + 1e-3 - 1e-12
    assert rel_xi_error(r)[after].max() <= 1e-8


@pytest.mark.parametrize("t0", [0.1, 0.4])
def test_exact_with_late_start(t0):
    r = _run(form="paper", duration=t0 + 0.3, t0=t0)
    after = r.time >= t0 + r.scenario.identifier.delta + 1e-3 - 1e-12
    assert rel_xi_error(r)[after].max() <= 1e-8
    # Before t0 + delta the prior is put out.
    before = r.time < t0 + r.scenario.identifier.delta - 1e-12
    prior = r.scenario.identifier.prior
    np.testing.assert_allclose(r.signals["xi[0]"][before], prior.real, rtol=0, atol=0)
    np.testing.assert_allclose(r.signals["xi[1]"][before], prior.imag, rtol=0, atol=0)


@pytest.mark.parametrize("form", ["paper", "double-integral"])
def test_exact_on_dynamic_loop_with_measured_velocity(form):
    r = _run(form=form, model="dynamic", duration=0.5)
    idn = r.scenario.identifier
    after = r.time >= idn.t0 + idn.delta + 1e-3 - 1e-12
    assert rel_xi_error(r)[after].max() <= 1e-6


def test_command_velocity_is_biased_in_dynamic_loop():
    # While the joint PD lags, u differs from J(q) dq, so fed the command the
    # identifier no longer sees dz/dt = xi v: the estimate is off by far more.
    measured = _run(model="dynamic", duration=0.3)
    command = _run(model="dynamic", duration=0.3, velocity="command")
    after = measured.time >= 0.01
    assert rel_xi_error(command)[after].max() > 1e3 * rel_xi_error(measured)[after].max()
    # In the kinematic loop vel equals u, so the two coincide.
    k_meas = _run(duration=0.3)
    k_cmd = _run(duration=0.3, velocity="command")
    np.testing.assert_allclose(k_cmd.signals["xi[0]"], k_meas.signals["xi[0]"], rtol=1e-9)


@pytest.mark.parametrize("theta_deg", [30.0, 90.0, 135.0, -170.0, 180.0, -45.0])
def test_alpha_theta_convention(theta_deg):
    alpha = -402.14
    a, th = vc.alpha_theta(vc.xi_from_alpha_theta(alpha, math.radians(theta_deg)))
    assert a == pytest.approx(alpha, rel=1e-14)
    # Same angle modulo 2 pi, reported in (-pi, pi].
    d = (math.degrees(th) - theta_deg + 180.0) % 360.0 - 180.0
    assert abs(d) < 1e-9
    assert -180.0 < math.degrees(th) <= 180.0


def test_metrics_report_alpha_theta(paper_kinematic_short):
    m = paper_kinematic_short.metrics
    cam = paper_kinematic_short.scenario.camera
    assert m["alpha_hat"] == pytest.approx(cam.alpha_value, rel=1e-9)
    assert m["theta_hat_deg"] == pytest.approx(cam.theta_deg, abs=1e-7)


def _excited_identifier(spec, xi, omega, bias=0.0):
    """The identifier driven by exact signals v = 0.1 cos wt, z = xi int v.

    ``bias`` is added to the velocity the identifier is fed (a sensor offset).
    """
    import control as ct

    def out(t, x, u, params):
        z = xi * 0.1 * math.sin(omega * t) / omega
        return [z.real, z.imag, 0.1 * math.cos(omega * t) + bias, 0.0]

    source = ct.nlsys(None, out, inputs=0, outputs=["xs[0]", "xs[1]", "vel[0]", "vel[1]"])
    ident = vc.algebraic_identifier(spec)
    sys = ct.interconnect(
        [source, ident], inplist=[], outlist=["xi[0]", "xi[1]"], outputs=["xi[0]", "xi[1]"]
    )
    return sys, vc.block_of(ident).x0


def _estimate(spec, xi, omega, T, bias=0.0):
    sys, x0 = _excited_identifier(spec, xi, omega, bias)
    _, sig, _ = vc.simulate_loop(sys, T, x0=x0, rtol=1e-12, atol=1e-14)
    return sig["xi[0]"] + 1j * sig["xi[1]"]


def test_guard_holds_last_good_value():
    # D = int tau v = t sin(wt)/w + (cos(wt) - 1)/w^2 returns through zero at
    # w t = 2 y, tan y = 2 y (w t = 2.3311).  With exact signals N vanishes
    # with D; with a velocity offset it does not, and N/D runs away there.
    xi = complex(-350.0, -200.0)
    omega = 2 * math.pi / 0.4
    T = np.linspace(0.0, 0.3, 3001)
    t_zero = 2.3311223704 / omega
    guarded = vc.IdentifierSpec(delta=0.003, guard=0.1, hold_rate=200.0)
    bare = vc.IdentifierSpec(delta=0.003, guard=0.0)
    exact = _estimate(guarded, xi, omega, T)
    after = T >= guarded.delta + 1e-3
    assert np.all(np.isfinite(exact))
    assert np.abs(exact[after] - xi).max() / abs(xi) < 1e-7
    # A 1 mm/s offset (1 % of the excitation): unguarded, N/D runs away near
    # t_zero; guarded, the error stays of the order of offset / guard.
    est_bare = _estimate(bare, xi, omega, T, bias=1e-3)
    est_guard = _estimate(guarded, xi, omega, T, bias=1e-3)
    near = np.abs(T - t_zero) < 2e-3
    assert np.abs(est_bare[near] - xi).max() / abs(xi) > 10.0
    assert np.abs(est_guard[near] - xi).max() / abs(xi) < 0.3


def test_alpha_theta_keeps_theta_in_its_interval_and_refuses_zero():
    # -xi of a real positive xi has a negative zero imaginary part: atan2 gives -pi.
    assert vc.alpha_theta(400.0) == (-400.0, math.pi)
    assert vc.alpha_theta(complex(400.0, -0.0))[1] == math.pi
    with pytest.raises(ValueError, match=r"^xi: zero has no scale or rotation"):
        vc.alpha_theta(0.0)


@pytest.mark.parametrize("signal", ["xs", "velocity", None])
def test_the_identifier_reads_vel_or_u_only(signal):
    with pytest.raises(ValueError, match=r"^velocity_signal: expected one of vel, u, got "):
        vc.algebraic_identifier(velocity_signal=signal)
    with pytest.raises(ValueError, match=r"^velocity_signal: expected one of vel, u"):
        vc.sampled_identifier(
            vc.IdentifierSpec(), vc.CameraSpec(frame_rate=100.0), velocity_signal=signal
        )


# ----------------------------------------------------------------------------- resets under noise
@pytest.mark.parametrize("form", ["paper", "double-integral"])
def test_the_predicted_errors_weights_are_the_numerators(form):
    # The numerator is linear in the frames, sum_k c_k z_k: with the arm at
    # rest, a unit frame k gives c_k; the states' sum of squares must be
    # sum_k c_k^2, at uneven intervals with lost frames (whose noise is the
    # last frame's that arrived).
    rng = np.random.default_rng(0)
    n = 40
    t = np.concatenate([[0.0], np.cumsum(rng.uniform(0.5e-3, 2e-3, n - 1))])
    lost = rng.random(n) < 0.25
    lost[[0, -1]] = False

    def states(z):
        obj = vc.AlgebraicIdentifier(form=form, prior=-400.0, z_ref=0j)
        for k in range(n):
            obj.update(float(t[k]), None if lost[k] else z[k], 0j)
        return obj.state

    st = states(np.zeros(n))
    b = t[-1] - st["tw"]
    if form == "paper":
        c2 = b * b - 2 * b * st["gl"] + st["gg"]
    else:
        c2 = 4 * st["tt"] - 4 * b * st["gt"] + b * b * st["gg"]
    cs = []
    for j in np.flatnonzero(~lost):
        s = states(np.eye(n)[j])
        cs.append(b * s["zc_0"] - s["Zc_0"] if form == "paper" else 2 * s["ZTc_0"] - b * s["Zc_0"])
    assert c2 == pytest.approx(np.sum(np.square(cs)), rel=1e-12)


@pytest.mark.parametrize("form", ["paper", "least-squares"])
def test_the_sampled_loop_keeps_the_noise_estimate_as_states(form):
    # As tests/test_sampled.py's residual run (3 s, 1 kHz, 0.5 px): sqrt of the
    # state noise_var reads sigma; its relative spread is 1.4 % (the
    # per-frame test in tests/test_realtime.py derives it), five of them 7 %.
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 1000.0, "noise_px": 0.5, "seed": 3},
        identifier={"form": form, "reset": "residual"},
        simulation={"duration": 3.0, "backend": "compiled"},
    )
    r = vc.simulate(s)
    assert r.states["identifier_noise_n"][-1] == 1000
    assert abs(math.sqrt(r.states["identifier_noise_var"][-1]) / 0.5 - 1) <= 0.07


def test_reset_tolerance_is_a_fraction():
    assert vc.IdentifierSpec(reset_tolerance=0.0).reset_tolerance == 0.0
    for bad in (-0.1, 1.5):
        with pytest.raises(vc.ScenarioError, match=r"^identifier.reset_tolerance: "):
            vc.IdentifierSpec(reset_tolerance=bad)
