"""The laws an engineer would use instead: where each converges and where it fails."""

import cmath
import math

import numpy as np
import pytest

import visctrl as vc
from visctrl.model.kinematics import kinematics_functions


def _final(sc):
    try:
        r = vc.simulate(sc, backend="compiled")
    except vc.SimulationError:
        return math.inf, None
    return r.metrics["err_final"], r


def _paper(law, theta_deg):
    return vc.Scenario.paper().replace(controller={"law": law}, camera={"theta_deg": theta_deg})


def test_nominal_pi_keeps_a_residual_error_at_40_degrees():
    err, _ = _final(_paper("nominal-pi", 40.0))
    assert 0.1 < err < 10.0  # of the order of a pixel
    err_alg, _ = _final(_paper("algebraic-pi", 40.0))
    assert err_alg <= 1e-3


def test_nominal_pi_does_not_converge_at_120_degrees():
    # It diverges: the error grows past 50 px, and the arm is driven into a
    # singular configuration, which stops the run.
    with pytest.raises(vc.SimulationError, match="singular") as info:
        vc.simulate(_paper("nominal-pi", 120.0), backend="compiled")
    partial = info.value.partial
    err = vc.tracking_error(partial.signals)
    assert err[-1] > 50.0 and err[-1] > err[0]
    err_alg, _ = _final(_paper("algebraic-pi", 120.0))
    assert err_alg <= 1e-3


def _near_point(law, theta_deg, **controller):
    # Regulation to a point 3 cm from the start: the local behaviour.
    sc = vc.Scenario.paper()
    f = kinematics_functions(sc.arm.link_lengths).position(sc.arm.q0)
    return sc.replace(
        reference={"shape": "point", "center": (f[0] - 0.03, f[1] - 0.03)},
        controller={"law": law, **controller},
        camera={"theta_deg": theta_deg},
    )


@pytest.mark.parametrize("theta_deg", [0.0, 45.0, 80.0, -80.0])
def test_transpose_jacobian_decays_below_90_degrees(theta_deg):
    err, r = _final(_near_point("transpose-jacobian", theta_deg))
    e0 = vc.tracking_error(r.signals)[0]
    assert err < 1e-3 * e0


@pytest.mark.parametrize("theta_deg", [100.0, 135.0, -120.0, 180.0])
def test_transpose_jacobian_does_not_decay_above_90_degrees(theta_deg):
    # The run completes (the law drives the joints directly): the error grows.
    r = vc.simulate(_near_point("transpose-jacobian", theta_deg), backend="compiled")
    e0 = vc.tracking_error(r.signals)[0]
    assert r.metrics["err_final"] > 0.5 * e0


def test_transpose_rotation_folds_in_the_sign_of_alpha():
    # xi0 = -400 (theta0 = 0): P is the rotation by pi, not the identity.
    ctrl = vc.blocks.transpose_jacobian_controller(-400 + 0j)
    p = vc.block_of(ctrl).p_values
    np.testing.assert_allclose(p[-2:], [-1.0, 0.0], atol=1e-15)


def _nominal_margin(ratio: complex, k1: float, k0: float) -> float:
    """Largest |arg(xi/xi0)| for which s^2 + g k1 s + g k0 has no root on the imaginary axis."""
    g = abs(ratio)
    # s = j w: g (k0 + j k1 w) = w^2 e^{-j arg g}  =>  g^2 (k0^2 + k1^2 w^2) = w^4
    w2 = (g**2 * k1**2 + math.sqrt(g**4 * k1**4 + 4 * g**2 * k0**2)) / 2
    return math.degrees(math.atan2(k1 * math.sqrt(w2), k0))


def test_nominal_pi_margin_matches_the_closed_form():
    sc = vc.Scenario.paper()
    ratio = sc.camera.xi / cmath.rect(1, math.radians(sc.camera.theta_deg)) / sc.identifier.prior
    margin = _nominal_margin(ratio, sc.controller.k1[0], sc.controller.k0[0])
    assert 70.0 < margin < 80.0  # integral action narrows the 90 degrees
    # Decaying just inside the margin, growing (or failing) just outside it.
    _, r_in = _final(_near_point("nominal-pi", margin - 3.0))
    at = r_in.metrics["err_px_at"]
    assert r_in.metrics["err_final"] < at["3"] < at["1"]
    err_out, r_out = _final(_near_point("nominal-pi", margin + 3.0))
    assert r_out is None or err_out > r_out.metrics["err_px_at"]["3"]


def test_dynamic_loop_with_the_transpose_law_has_no_joint_pd():
    sc = vc.Scenario.paper("dynamic").replace(controller={"law": "transpose-jacobian"})
    loop = vc.dynamic_loop(sc)
    assert [s.name for s in loop.syslist] == [
        "reference",
        "camera",
        "identifier",
        "controller",
        "arm",
    ]
    assert "u[0]" not in loop.output_labels and "tau[0]" in loop.output_labels
