"""The bumpless start of the PI laws: a zero first command, the same error dynamics."""

import copy

import numpy as np
import pytest
from scipy.linalg import expm

import visctrl as vc
from visctrl.tuning import GainTuner, TuneOptions, TuneProblem, scenario_toml, theta_cameras

KIN = vc.Scenario.paper().replace(
    controller={"law": "calibrated-pi", "bumpless": True}, simulation={"duration": 1.0}
)
DYN = vc.Scenario.paper("dynamic").replace(
    controller={"bumpless": True}, simulation={"duration": 0.3}
)


def _c(result, name):
    return result.signals[f"{name}[0]"] + 1j * result.signals[f"{name}[1]"]


def _closed_form(scenario, t):
    """``e`` of ``de/dt = -dxsd(0) - K1 (e - e(0)) - K0 int e`` from ``e(0)``, ``int e = 0``."""
    c = scenario.controller
    dx0, dxsd0 = np.reshape(scenario.law_start(), (2, 2))
    out = []
    for i in range(2):
        # The affine system as a linear one of (e, int e, 1).
        A = np.array(
            [[-c.k1[i], -c.k0[i], c.k1[i] * dx0[i] - dxsd0[i]], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
        )
        out.append([(expm(A * tk) @ [dx0[i], 0.0, 1.0])[0] for tk in t])
    return np.array(out)


def test_the_first_command_is_zero_and_the_error_keeps_the_linear_dynamics():
    r = vc.simulate(KIN)
    e = np.vstack([r.signals[f"xs[{i}]"] - r.signals[f"xsd[{i}]"] for i in range(2)])
    scale = np.abs(e[:, 0]).max()
    np.testing.assert_allclose(e, _closed_form(KIN, r.time), rtol=0, atol=1e-7 * scale)
    assert abs(_c(r, "u")[0]) <= 1e-12 * abs(_c(r, "u")).max()
    # The plain law from the same start: a step first, another path (the test can fail).
    plain = vc.simulate(KIN.replace(controller={"bumpless": False}))
    assert abs(_c(plain, "u")[0]) > 0.1
    e_plain = np.vstack([plain.signals[f"xs[{i}]"] - plain.signals[f"xsd[{i}]"] for i in range(2)])
    assert np.abs(e_plain - e).max() > 1e-2 * scale


@pytest.mark.parametrize("backend", ["fused", "compiled"])
def test_every_back_end_starts_the_dynamic_arm_without_a_kick(backend):
    ref = vc.simulate(DYN)
    run = vc.simulate(DYN, backend=backend)
    for r in (ref, run):
        assert abs(_c(r, "u")[0]) < 1e-12
    tau = [np.abs(np.vstack([r.signals[f"tau[{j}]"] for j in range(2)])).max() for r in (ref, run)]
    assert tau[1] == pytest.approx(tau[0], rel=1e-4)
    plain = vc.simulate(DYN.replace(controller={"bumpless": False}), backend=backend)
    assert np.abs([plain.signals["tau[0]"], plain.signals["tau[1]"]]).max() > 20 * tau[1]
    np.testing.assert_allclose(_c(run, "xs"), _c(ref, "xs"), rtol=0, atol=1e-4)


# The paper's circle given on the screen, as the true camera sees it.
_CENTER = KIN.camera.xi * complex(*KIN.reference.center) + KIN.camera.beta_value
SCREEN = KIN.replace(
    reference={
        "frame": "screen",
        "center": [_CENTER.real, _CENTER.imag],
        "radius": abs(KIN.camera.xi) * KIN.reference.radius,
    }
)


def test_law_start_is_the_runs_first_error_and_reference_velocity():
    for sc in (
        KIN,
        KIN.replace(reference={"shape": "lemniscate"}, camera={"theta_deg": -120.0}),
        SCREEN,
    ):
        r = vc.simulate(sc.replace(simulation={"duration": 0.01}))
        dx0, dxsd0 = _c(r, "xs")[0] - _c(r, "xsd")[0], _c(r, "dxsd")[0]
        got = np.reshape(sc.law_start(), (2, 2)) @ [1, 1j]
        np.testing.assert_allclose(got, [dx0, dxsd0], rtol=1e-12, atol=1e-9)
    # A blended reference starts where the arm is, at rest: nothing to subtract;
    # nor for the plain law.
    assert KIN.replace(reference={"blend": 1.0}).law_start() == (0.0,) * 4
    assert KIN.replace(controller={"bumpless": False}).law_start() == (0.0,) * 4


def test_the_sampled_loop_and_the_per_frame_law_agree_from_the_first_frame():
    # A simulation's offsets are the scenario's start; a per-frame law's, its
    # first frame's: the same where the first frame is exact (no rounding to
    # whole pixels, no noise).
    sc = KIN.replace(
        controller={"law": "algebraic-pi"},
        camera={"frame_rate": 500.0, "quantize": False},
        simulation={"duration": 0.3},
    )
    res = vc.simulate(sc, backend="compiled")
    xm, xsd, dxsd, xi = (_c(res, s) for s in ("xm", "xsd", "dxsd", "xi"))
    law = vc.PILaw(sc.controller.k1, sc.controller.k0, sc.camera.frame_period, bumpless=True)
    out = []
    for k, args in enumerate(zip(res.time, xm, xsd, dxsd, xi, strict=True)):
        out.append(law.update(*args))
        if k == 3:  # a copy goes on from the latched start, as the law does
            twin = copy.deepcopy(law)
    assert out[0] == 0
    np.testing.assert_allclose(out, _c(res, "u"), rtol=1e-11, atol=1e-13)
    assert twin.update(res.time[4], xm[4], xsd[4], dxsd[4], xi[4]) == out[4]
    # The offsets are the first frame's, not the scenario's: a restart takes them again.
    law.reset()
    assert law.update(0.0, 10 + 5j, 3 + 1j, 2j, -400 + 0j) == 0


def test_a_registered_law_object_reads_bumpless_from_its_scenario_or_keys():
    dt = 1e-3
    first = (0.0, 101 + 50j, 100 + 50j, 0j, -400 + 0j)
    assert vc.for_law("algebraic-pi", dt, bumpless=True).update(*first) == 0
    assert vc.for_law("algebraic-pi", dt, scenario=KIN).update(*first) == 0
    assert vc.for_law("algebraic-pi", dt).update(*first) == pytest.approx(0.025)
    broyden = vc.for_law("broyden-pi", dt, bumpless=True)
    assert broyden.update(0.0, 101 + 50j, 100 + 50j, 0j, [[-400, 0], [0, -400]]) == 0


@pytest.mark.parametrize(
    ("sections", "message"),
    [
        (
            {"controller": {"law": "transpose-jacobian", "bumpless": True}},
            "controller.bumpless: law 'transpose-jacobian' has no bumpless start",
        ),
        (
            {"controller": {"bumpless": True, "k0": [25.0, 0.0]}},
            r"controller.bumpless: needs k0 > 0 on both axes, got k0 = \[25.0, 0.0\]",
        ),
        ({"controller": {"bumpless": "yes"}}, "controller.bumpless: expected true or false"),
    ],
)
def test_a_bumpless_start_that_cannot_be_is_refused_by_name(sections, message):
    with pytest.raises(vc.ScenarioError, match="^" + message):
        vc.Scenario.paper().replace(**sections)


def test_tuning_starts_the_law_bumpless_unless_told_not_to(tmp_path):
    plain = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.2})
    assert TuneProblem(plain).scenario.controller.bumpless
    assert not TuneProblem(plain, bumpless=False).scenario.controller.bumpless
    assert TuneProblem(DYN, bumpless=False).scenario.controller.bumpless  # as the scenario has it
    # Laws without one, or a law with no integral, are tuned as they are.
    from visctrl.blocks.controllers import pi_controller, pi_initial_state, pi_parameters

    gains = {"k1": ("k1_0", "k1_1"), "k0": ("k0_0", "k0_1")}
    vc.register_law(
        "plain-pi",
        lambda s: pi_controller(s.controller),
        lambda s: (pi_parameters(s.controller), pi_initial_state(s.controller)),
        inputs=("xs", "xsd", "dxsd", "xi"),
        gains=gains,
    )
    try:
        own = TuneProblem(plain.replace(controller={"law": "plain-pi"}), gains=("k1",))
        assert not own.scenario.controller.bumpless
    finally:
        vc.unregister_law("plain-pi")
    p_only = plain.replace(controller={"k0": [0.0, 0.0]})
    assert not TuneProblem(p_only, gains=("k1",)).scenario.controller.bumpless
    with pytest.raises(vc.TuneError, match="^bumpless: expected True or False"):
        TuneProblem(plain, bumpless=1)
    # The tuned scenario keeps it: tuned.toml runs the law that was tuned.
    f = tmp_path / "tuned.toml"
    f.write_text(scenario_toml(TuneProblem(plain).scenario))
    assert vc.load_scenario(f).controller.bumpless


def test_gradients_of_a_bumpless_tuning_match_central_differences():
    from test_tune import _check_gradients

    problem = TuneProblem(
        DYN.replace(simulation={"duration": 0.2}),
        limits={"tau": 200.0, "dq": 5.0, "err_final": 1.0, "damping": 0.5},
        cameras=theta_cameras(-90, 90, 180),
        starts=[(1.0, -1.2)],
        settle=0.05,
    )
    assert problem.scenario.controller.bumpless
    # Without the kick the torque peaks early, just after the identifier's t0:
    # its smallest components there are within 3e-5 of central differences
    # at every step tried (1e-3 to 1e-4), at a noise floor of the rollout.
    _check_gradients(GainTuner(problem, TuneOptions(baselines=False, jit=False)), peak_atol=1e-5)
