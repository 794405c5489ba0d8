"""visctrl's blocks are ordinary python-control systems: copies, pickles, params, mixed loops."""

from __future__ import annotations

import copy
import pickle

import control as ct
import matplotlib
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl as vc

matplotlib.use("Agg")

FACTORIES = {
    "camera": lambda: vc.camera(),
    "kinematic_arm": lambda: vc.kinematic_arm(),
    "dynamic_arm": lambda: vc.dynamic_arm(),
    "reference": lambda: vc.reference(),
    "identifier": lambda: vc.algebraic_identifier(),
    "rls": lambda: vc.rls_estimator(),
    "pi_controller": lambda: vc.pi_controller(),
    "joint_pd": lambda: vc.joint_pd(),
}


def _probe(sys, rng):
    x = rng.uniform(0.3, 1.2, sys.nstates)
    u = rng.uniform(0.3, 1.2, sys.ninputs)
    dx = sys.dynamics(0.1, x, u) if sys.nstates else None
    return sys.output(0.1, x, u), dx, (x, u)


COPIES = {
    "copy.copy": copy.copy,
    "copy.deepcopy": copy.deepcopy,
    ".copy()": lambda s: s.copy(),
    "pickle": lambda s: pickle.loads(pickle.dumps(s)),
}


@pytest.mark.parametrize("how", list(COPIES))
@pytest.mark.parametrize("name", list(FACTORIES))
def test_copies_evaluate_like_the_original(name, how):
    sys = FACTORIES[name]()
    dup = COPIES[how](sys)
    rng = np.random.default_rng(3)
    y, dx, (x, u) = _probe(sys, rng)
    assert_allclose(dup.output(0.1, x, u), y, rtol=0, atol=0)
    if dx is not None:
        assert_allclose(dup.dynamics(0.1, x, u), dx, rtol=0, atol=0)
    assert dup.params == sys.params
    assert dup.input_labels == sys.input_labels and dup.state_labels == sys.state_labels


def test_a_copy_has_its_own_parameters():
    ctrl = vc.pi_controller()
    dup = ctrl.copy()
    x, u = np.zeros(2), np.array([1.0, 0, 0, 0, 0, 0, -400.0, 0])
    base = ctrl.output(0, x, u)
    assert not np.allclose(dup.output(0, x, u, params={"k1_0": 20.0}), base)
    assert_allclose(ctrl.output(0, x, u), base, rtol=0, atol=0)  # the original is untouched


@pytest.mark.filterwarnings("ignore:Unused output", "ignore:duplicate object")
def test_a_system_used_twice_in_one_interconnect():
    # python-control copies the second occurrence; both feed the summed output.
    cam = vc.camera()
    q0 = vc.ArmSpec().q0
    twice = ct.interconnect([cam, cam], inplist=["q[0]", "q[1]"], outlist=["xs[0]"])
    assert list(twice.syslist_index) == ["camera", "camera$copy"]
    assert_allclose(twice.output(0, [], q0), 2 * cam.output(0, [], q0)[0], rtol=1e-15)


def test_params_change_a_run_of_the_loop_as_the_scenario_would():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    loop = vc.kinematic_loop(sc)
    T, x0 = sc.simulation.time, vc.initial_state(loop)
    kw = dict(solve_ivp_method="DOP853", solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-10})
    base = ct.input_output_response(loop, T, 0, x0, **kw)
    fast = ct.input_output_response(loop, T, 0, x0, params={"k1_0": 40.0}, **kw)
    assert np.abs(fast.outputs[0] - base.outputs[0]).max() > 1.0
    same = vc.kinematic_loop(sc.replace(controller={"k1": (40.0, 10.0)}))
    ref = ct.input_output_response(same, T, 0, vc.initial_state(same), **kw)
    assert_allclose(fast.outputs, ref.outputs, rtol=1e-9, atol=1e-9)
    assert loop.params["k1_0"] == 10.0 and "xi_re" in loop.params


def test_an_unknown_parameter_name_is_an_error():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    loop = vc.kinematic_loop(sc)
    T, x0 = sc.simulation.time, vc.initial_state(loop)
    with pytest.raises(
        ValueError, match=r"'k1_O' is not a parameter of 'kinematic_loop' \(did you mean"
    ):
        ct.input_output_response(loop, T, 0, x0, params={"k1_O": 5.0})
    with pytest.raises(ValueError, match=r"'gain' is not a parameter of 'controller'"):
        ct.input_output_response(vc.pi_controller(), T, 0, np.zeros(2), params={"gain": 5.0})
    # Inside a larger interconnect every sub-system is handed all the names.
    lpf = ct.ss(-1.0, 1.0, 1.0, 0, inputs=["xs[0]"], outputs=["xf"], name="lpf", params={})
    wide = ct.interconnect([loop, lpf], inplist=["noise[0]"], outlist=["xf"], check_unused=False)
    ct.input_output_response(wide, T, 0, vc.initial_state(wide), params={"k1_0": 5.0})


def test_an_unknown_name_is_an_error_on_an_interconnect_wired_by_hand():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    T = sc.simulation.time
    loop = vc.kinematic_loop(sc)
    names = ["xs[0]", "xs[1]"]
    by_hand = ct.interconnect(loop.syslist, inplist=[], outlist=names, check_unused=False)
    x0 = vc.initial_state(by_hand)
    base = ct.input_output_response(by_hand, T, 0, x0)
    fast = ct.input_output_response(by_hand, T, 0, x0, params={"k1_0": 40.0})
    assert np.abs(fast.outputs[0] - base.outputs[0]).max() > 1e-3
    with pytest.raises(ValueError, match=r"'k1_O' is not a parameter of any system of 'sys\["):
        ct.input_output_response(by_hand, T, 0, x0, params={"k1_O": 40.0})
    with pytest.raises(ValueError, match=r"not qualified by system: 'k1_0'"):
        ct.input_output_response(by_hand, T, 0, x0, params={"controller.k1_0": 40.0})
    # Built with params= of its own, the interconnect still knows its systems' names.
    own = ct.interconnect(
        loop.syslist, inplist=[], outlist=names, check_unused=False, params={"k1_0": 40.0}
    )
    again = ct.input_output_response(own, T, 0, x0, params={"k1_1": 10.0})
    assert_allclose(again.outputs, fast.outputs, rtol=1e-9, atol=1e-9)
    # A linear system of the user's reads no names: still checked.
    lpf = ct.ss(-1.0, 1.0, 1.0, 0, inputs=["xs[0]"], outputs=["xf"], name="lpf")
    wide = ct.interconnect([loop, lpf], inplist=["noise[0]"], outlist=["xf"], check_unused=False)
    with pytest.raises(ValueError, match=r"'k1_O' is not a parameter of any system of"):
        ct.input_output_response(wide, T, 0, vc.initial_state(wide), params={"k1_O": 5.0})
    # A nonlinear one's function may read any name, as python-control allows.
    gain = ct.nlsys(
        None, lambda t, x, u, params: params.get("g", 1.0) * u, inputs=["xs[0]"],
        outputs=["xg"], name="gain",
    )  # fmt: skip
    mixed = ct.interconnect([loop, gain], inplist=["noise[0]"], outlist=["xg"], check_unused=False)
    out = ct.input_output_response(mixed, T, 0, vc.initial_state(mixed), params={"g": 2.0})
    assert_allclose(out.outputs, 2.0 * base.outputs[0], rtol=1e-9)


def test_a_block_built_with_an_unknown_parameter_is_refused():
    with pytest.raises(ValueError, match=r"'k1_9' is not a parameter of 'controller'"):
        vc.block_of(vc.pi_controller()).iosys(params={"k1_9": 5.0})


def test_a_bad_parameter_value_names_the_key():
    # A number written as a string, or a bool, is no value, though NumPy would read one.
    for bad in ("fast", "10", True):
        with pytest.raises(TypeError, match=r"'k1_0' of controller must be a real number"):
            vc.pi_controller().output(0, np.zeros(2), np.zeros(8), params={"k1_0": bad})


def _user_loop(sc, wc=2000.0):
    """The kinematic loop with a user's first-order low-pass between xs and the identifier."""
    cam = vc.camera(sc.camera, sc.arm)
    z_ref = cam.output(0, [], sc.arm.q0)
    ident = vc.algebraic_identifier(sc.identifier, z_ref=z_ref)
    ident.set_inputs(["xf[0]", "xf[1]", "vel[0]", "vel[1]"])
    lpf = ct.ss(
        -wc * np.eye(2),
        wc * np.eye(2),
        np.eye(2),
        0,
        inputs=["xs[0]", "xs[1]"],
        outputs=["xf[0]", "xf[1]"],
        states=["xf0", "xf1"],
        name="lpf",
    )
    systems = [
        vc.reference(sc.reference, sc.camera),
        cam,
        lpf,
        ident,
        vc.pi_controller(sc.controller),
        vc.kinematic_arm(sc.arm),
    ]
    names = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "xi[0]", "xi[1]", "xf[0]", "xf[1]"]
    return ct.interconnect(systems, inplist=[], outlist=names, outputs=names), z_ref


def test_a_loop_with_a_users_filter_runs_from_initial_state():
    sc = vc.Scenario.paper().replace(simulation={"duration": 1.0})
    loop, z_ref = _user_loop(sc)
    x0 = vc.initial_state(loop)
    assert_allclose(x0[loop.state_labels.index("lpf_xf0") :][:2], 0.0)
    x0 = vc.initial_state(loop, {"lpf": z_ref})
    T = sc.simulation.time
    _, sig, _ = vc.simulate_loop(loop, T, x0=x0, rtol=1e-9, atol=1e-9)
    xi = sig["xi[0]"] + 1j * sig["xi[1]"]
    rel = np.abs(xi - sc.camera.xi) / abs(sc.camera.xi)
    # The filter delays z by 1/wc = 0.5 ms against an exact v: the estimate is
    # off by about the velocity's change over that lag, and tracking still works.
    assert rel[T >= 0.5].max() < 1e-2
    err = np.hypot(sig["xs[0]"] - sig["xsd[0]"], sig["xs[1]"] - sig["xsd[1]"])
    assert err[-1] < 0.1 * err.max()
    with pytest.raises(ValueError, match="'nope' is neither a sub-system nor a state"):
        vc.initial_state(loop, {"nope": 1.0})
    with pytest.raises(ValueError, match="'lpf' has 2 states, got 3 values"):
        vc.initial_state(loop, {"lpf": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match=r"^x0: 'lpf' must be finite, got \[nan, 0.0\]"):
        vc.initial_state(loop, {"lpf": [np.nan, 0.0]})


def test_initial_state_refuses_what_has_no_state_vector():
    with pytest.raises(TypeError, match=r"^sys: 'g' is a TransferFunction, .*control\.ss"):
        vc.initial_state(ct.tf([1], [1, 1], name="g"))
    with pytest.raises(TypeError, match=r"^sys: expected a python-control system, got 'loop'"):
        vc.initial_state("loop")


def test_a_loop_response_plots_with_python_controls_defaults():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    loop = vc.kinematic_loop(sc)
    resp = ct.input_output_response(loop, sc.simulation.time, 0, vc.initial_state(loop))
    plot = resp.plot()
    assert plot.lines.shape[0] == loop.ninputs + loop.noutputs
    matplotlib.pyplot.close("all")


def test_the_noise_input_adds_to_the_measurement():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    loop = vc.kinematic_loop(sc)
    assert loop.input_labels == ["noise[0]", "noise[1]"]
    T = sc.simulation.time
    x0 = vc.initial_state(loop)
    quiet = ct.input_output_response(loop, T, 0, x0)
    bumped = ct.input_output_response(loop, T, [np.full(T.size, 2.0), np.zeros(T.size)], x0)
    row = loop.output_labels.index("xs[0]")
    assert bumped.outputs[row, 0] - quiet.outputs[row, 0] == pytest.approx(2.0, abs=1e-12)
