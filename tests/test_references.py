"""The reference block's blend from the arm's start (``reference.blend``)."""

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl as vc
from visctrl.blocks.references import REFERENCE_PARAMS
from visctrl.model.shapes import blend_step


def _outputs(sys, t):
    return np.array([sys.output(ti, [], []) for ti in np.atleast_1d(t)]).T


def test_blend_step_is_the_quintic_with_flat_ends():
    t, T = ca.SX.sym("t"), ca.SX.sym("T")
    s = blend_step(t, T)
    f = ca.Function("s", [t, T], [s, ca.jacobian(s, t), ca.hessian(s, t)[0]])
    for ti in (0.0, 2.0):
        v, d, dd = (float(a) for a in f(ti, 2.0))
        assert (v, abs(d), abs(dd)) == pytest.approx((ti / 2.0, 0.0, 0.0), abs=1e-12)
    r = np.linspace(0.0, 1.0, 11)
    assert_allclose(blend_step(2.0 * r, 2.0), 10 * r**3 - 15 * r**4 + 6 * r**5, atol=1e-15)
    assert_allclose([float(f(2.0 * ri, 2.0)[0]) for ri in r], blend_step(2.0 * r, 2.0), atol=1e-15)
    # No blend: the path from t = 0 on, in both forms, and nothing undefined.
    assert float(f(0.0, 0.0)[0]) == 1.0 and float(f(0.0, 0.0)[1]) == 0.0
    assert_allclose(blend_step(np.array([0.0, 1.0]), 0.0), 1.0)


def test_a_blended_reference_starts_at_the_arm_and_joins_the_path():
    sc = vc.Scenario.paper("dynamic").replace(reference={"blend": 1.5}, arm={"q0": [1.2, 1.0]})
    ref = vc.reference(sc.reference, sc.camera, arm=sc.arm)
    plain = vc.reference(sc.replace(reference={"blend": 0.0}).reference, sc.camera)
    assert ref.params.keys() == set(REFERENCE_PARAMS)
    cam = vc.camera(sc.camera, sc.arm)
    y0 = _outputs(ref, 0.0)[:, 0]
    assert_allclose(y0[:2], cam.output(0, [], sc.arm.q0), atol=1e-9)  # the error starts at 0
    assert_allclose(y0[2:], 0.0, atol=1e-12)  # and so does the command
    late = np.linspace(1.5, 6.0, 7)
    assert_allclose(_outputs(ref, late), _outputs(plain, late), atol=1e-9)
    # dxsd is the derivative of xsd, across the join too.
    t, h = np.linspace(0.05, 2.5, 25), 1e-6
    fd = (_outputs(ref, t + h)[:2] - _outputs(ref, t - h)[:2]) / (2 * h)
    assert_allclose(_outputs(ref, t)[2:], fd, rtol=1e-6, atol=1e-5)
    # The scenario's task path (figures, the reachability check) is the path flown.
    xi, beta = sc.camera.xi, sc.camera.beta_value
    p = sc.task_path(t)
    z = xi * (p[0] + 1j * p[1]) + beta
    assert_allclose(_outputs(ref, t)[:2], np.vstack([z.real, z.imag]), atol=1e-9)


def test_a_screen_frame_path_joins_from_the_start_as_the_camera_sees_it():
    sc = vc.Scenario.paper()
    z = sc.camera.xi * complex(-0.3, 0.1) + sc.camera.beta_value
    screen = sc.replace(
        reference={"frame": "screen", "center": [z.real, z.imag], "radius": 40.0, "blend": 1.0}
    )
    ref = vc.reference(screen.reference, screen.camera, arm=screen.arm)
    assert_allclose(
        _outputs(ref, 0.0)[:2, 0], vc.camera(sc.camera, sc.arm).output(0, [], sc.arm.q0), atol=1e-9
    )


def test_the_blend_is_checked_for_reach():
    # From this start the straight way to the circle passes by the base.
    sc = vc.Scenario.paper().replace(arm={"q0": [-0.5, 0.5]})
    with pytest.raises(vc.ScenarioError, match=r"^reference: path leaves .* at t = 1\.\d+ s"):
        sc.replace(reference={"blend": 2.0})
    # A start by the outer rim is where the arm is: the margin grows from it.
    assert sc.replace(arm={"q0": [2.6, 0.25]}, reference={"blend": 2.0}).reference.blend == 2.0


def test_each_start_of_a_batch_blends_from_its_own_configuration():
    sc = vc.Scenario.paper("dynamic").replace(
        reference={"blend": 2.0}, simulation={"duration": 3.0, "backend": "compiled"}
    )
    other = sc.replace(arm={"q0": [1.2, 1.0]})
    compiled = vc.compiled_for(sc)
    p_own, p_other = (vc.scenario_vectors(compiled, s)[1] for s in (sc, other))
    assert not np.allclose(p_own, p_other)
    for s in (sc, other):
        r = vc.simulate(s)
        e = np.hypot(
            r.signals["xs[0]"] - r.signals["xsd[0]"], r.signals["xs[1]"] - r.signals["xsd[1]"]
        )
        assert e[0] < 1e-9
        # The paper's gains, without the kick of a step: tens of N m, not thousands.
        assert np.abs(r.signals["tau[0]"]).max() < 100.0
