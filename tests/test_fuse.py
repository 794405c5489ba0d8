"""One fused python-control system per loop: same outputs, parameters, copies, stiff arms."""

from __future__ import annotations

import copy
import pickle

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl as vc
from visctrl.backends.symbolic import Fusion
from visctrl.blocks.block import symbols
from visctrl.run.piecewise import switch_times_of
from visctrl.run.simulation import STIFF_RATIO

DOP853 = {"solve_ivp_method": "DOP853", "solve_ivp_kwargs": {"rtol": 1e-10, "atol": 1e-10}}
T = np.linspace(0.0, 0.3, 301)


def _lowpass(rate: float = 50.0) -> vc.BlockSystem:
    """A user's own CasADi block: a first-order low-pass on ``xs``."""
    t, ts, x, u, p = symbols(2, 2, 1)
    block = vc.Block(
        "lpf",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=x,
        dx=p[0] * (u - x),
        inputs=["xs[0]", "xs[1]"],
        outputs=["xf[0]", "xf[1]"],
        states=["xf_0", "xf_1"],
        params=["lpf_rate"],
        p_values=[rate],
        x0=[0.0, 0.0],
    )
    return block.iosys()


def _three_link(duration: float) -> vc.Scenario:
    """The stiff case: three links under the joint PD, fastest mode about 9e4 1/s."""
    return vc.Scenario.paper("dynamic").replace(
        arm=vc.ArmSpec(link_lengths=(0.3, 0.21, 0.15), q0=(2.0, -1.5, 0.5)),
        robot=vc.RobotSpec(model="dynamic", kp=(20000, 5000, 2000), kv=(2000, 500, 200)),
        simulation={"duration": duration},
    )


def _run(sys, time=T, **kw):
    return ct.input_output_response(sys, time, 0, vc.initial_state(sys), **{**DOP853, **kw})


def _assert_same_outputs(a, b, rtol=1e-9, atol=1e-9):
    assert a.output_labels == b.output_labels
    assert_allclose(a.outputs, b.outputs, rtol=rtol, atol=atol)


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_fused_loop_has_the_interconnects_signals_and_outputs(model):
    loop = vc.build_loop(vc.Scenario.paper(model))
    sys = vc.fuse(loop)
    assert isinstance(sys, ct.NonlinearIOSystem)
    assert sys.name == loop.name
    assert sys.input_labels == loop.input_labels
    assert sys.output_labels == loop.output_labels
    assert sys.state_labels == loop.state_labels
    assert_allclose(vc.initial_state(sys), vc.initial_state(loop), rtol=0, atol=0)
    assert list(sys.switch_times) == switch_times_of(loop)
    # The same model through a different evaluation order: within 1e-9 px (and relative).
    _assert_same_outputs(_run(sys), _run(loop))


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_each_block_is_evaluated_once_for_each_set_of_its_inputs_known(model, monkeypatch):
    # Each block is evaluated (outputs, state map and checks together) once,
    # not once per output signal, but for a block some of whose outputs are
    # needed before the inputs that the others, or its state, need: the arm,
    # whose q (and the dynamic arm's dq and vel) needs no input, its state the
    # command; and, in the kinematic loop, the identifier, whose xi is needed
    # before the arm's velocity (which follows the command, which needs xi).
    import visctrl.backends.symbolic as symbolic

    calls, real = {}, symbolic._block_function

    def counting(block):
        fn = real(block)

        def evaluate(*args):
            calls[block.name] = calls.get(block.name, 0) + 1
            return fn(*args)

        return evaluate

    monkeypatch.setattr(symbolic, "_block_function", counting)
    loop = vc.build_loop(vc.Scenario.paper(model))
    Fusion(loop)
    twice = ["arm"] + (["identifier"] if model == "kinematic" else [])
    assert calls == {**dict.fromkeys(calls, 1), **dict.fromkeys(twice, 2)}
    assert set(calls) == {s.name for s in loop.syslist}


def test_fused_system_takes_its_parameters_by_name():
    loop = vc.kinematic_loop()
    sys = vc.fuse(loop)
    assert len(sys.params) == len(set(Fusion(loop).param_labels))
    assert sys.params["k1_0"] == loop.params["k1_0"]
    gains = {"k1_0": 4.0, "k1_1": 4.0}
    slow, base = _run(sys, params=gains), _run(sys)
    assert np.max(np.abs(slow.outputs - base.outputs)) > 1.0
    _assert_same_outputs(slow, _run(loop, params=gains))
    # params= is for that run only
    _assert_same_outputs(_run(sys), base, rtol=0, atol=0)
    with pytest.raises(ValueError, match=r"params: 'k1_x' is not a parameter of 'kinematic_loop'"):
        _run(sys, params={"k1_x": 4.0})
    with pytest.raises(TypeError, match=r"'k1_0'"):
        _run(sys, params={"k1_0": "fast"})


def test_copies_and_pickles_simulate_identically():
    sys = vc.fuse(vc.kinematic_loop())
    time = T[:101]
    ref = _run(sys, time)
    twins = [copy.copy(sys), copy.deepcopy(sys), pickle.loads(pickle.dumps(sys)), sys.copy("twin")]
    for twin in twins:
        assert isinstance(twin, vc.FusedSystem)
        _assert_same_outputs(_run(twin, time), ref, rtol=0, atol=0)
    twins[1].params["k1_0"] = 4.0  # a copy's parameters are its own
    assert sys.params["k1_0"] == 10.0
    assert not np.allclose(_run(twins[1], time).outputs, ref.outputs)


def test_loop_with_a_users_own_block_fuses():
    loop = vc.kinematic_loop()
    lpf = _lowpass()
    outputs = list(loop.output_labels) + ["xf[0]", "xf[1]"]
    wide = ct.interconnect(
        [*loop.syslist, lpf], inplist=list(loop.input_labels), outlist=outputs, outputs=outputs
    )
    sys = vc.fuse(wide)
    assert "lpf_rate" in sys.params
    _assert_same_outputs(_run(sys), _run(wide))
    fast = _run(sys, params={"lpf_rate": 500.0})
    k = np.searchsorted(T, 0.05)
    lag = np.abs(fast.outputs[-2] - fast.outputs[0])[k:].max()
    assert lag < np.abs(_run(sys).outputs[-2] - fast.outputs[0])[k:].max()


def test_fused_loop_nests_in_a_larger_interconnect():
    inner = vc.fuse(vc.kinematic_loop())
    outer = ct.interconnect(
        [inner, _lowpass()],
        inplist=[],
        outlist=["xs[0]", "xf[0]"],
        outputs=["xs[0]", "xf[0]"],
        check_unused=False,
    )
    time = T[:51]
    # The interconnect hands the fused system every sub-system's parameters.
    a = _run(outer, time, params={"lpf_rate": 80.0})
    b = _run(vc.fuse(outer), time, params={"lpf_rate": 80.0})
    _assert_same_outputs(a, b)


def test_fused_loop_with_inputs_responds_and_plots():
    import matplotlib

    matplotlib.use("Agg")
    lpf = _lowpass()
    loop = ct.interconnect(
        [lpf],
        inplist=["lpf.xs[0]", "lpf.xs[1]"],
        inputs=["xs[0]", "xs[1]"],
        outlist=["lpf.xf[0]", "lpf.xf[1]"],
        outputs=["xf[0]", "xf[1]"],
        name="filter",
    )
    sys = vc.fuse(loop)
    assert sys.input_labels == ["xs[0]", "xs[1]"]
    U = np.vstack([np.sin(20 * T), np.cos(7 * T)])
    a = ct.input_output_response(sys, T, U, 0, **DOP853)
    b = ct.input_output_response(loop, T, U, 0, **DOP853)
    _assert_same_outputs(a, b)
    a.plot()
    matplotlib.pyplot.close("all")


def test_plain_subsystem_is_refused_by_name():
    loop = vc.kinematic_loop()
    plain = ct.nlsys(
        lambda t, x, u, params: 50.0 * (u - x),
        None,
        inputs=["xs[0]"],
        outputs=["xf[0]"],
        states=1,
        name="plain_lpf",
    )
    wide = ct.interconnect(
        [*loop.syslist, plain], inplist=list(loop.input_labels), outlist=["xf[0]"]
    )
    with pytest.raises(TypeError, match=r"^[^\n]*'plain_lpf'[^\n]*cannot be fused$"):
        vc.fuse(wide)
    # A loop nested in an interconnect is said to be one, not "not a block".
    nested = ct.interconnect([loop], inplist=list(loop.input_labels), outlist=["xs[0]"])
    with pytest.raises(TypeError, match=r"'kinematic_loop' of .* are interconnects; only one"):
        vc.fuse(nested)
    # simulate_loop still runs it, on the interconnect, with DOP853.
    assert vc.auto_method(wide, 1e-3) == "DOP853"


def test_fused_checks_stop_the_run_with_the_blocks_message():
    sys = vc.fuse(vc.kinematic_loop())
    x = vc.initial_state(sys)
    x[[sys.state_labels.index("arm_q[0]"), sys.state_labels.index("arm_q[1]")]] = (0.7, 0.0)
    with pytest.raises(vc.SimulationError, match=r"^arm: .*t = 0\.5000 s"):
        sys.dynamics(0.5, x, np.zeros(sys.ninputs))


def test_jacobian_matches_finite_differences():
    sys = vc.fuse(vc.dynamic_loop())
    t, x = 0.2, vc.initial_state(sys) + 0.01
    J = sys.jacobian(t, x)
    h, u = 1e-6, np.zeros(sys.ninputs)
    fd = np.column_stack(
        [(sys._rhs(t, x + h * e, u) - sys._rhs(t, x - h * e, u)) / (2 * h) for e in np.eye(x.size)]
    )
    assert_allclose(J, fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())
    assert np.isfinite(sys.jacobian(0.0, vc.initial_state(sys))).all()  # |v| = 0 at rest


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_auto_method_keeps_dop853_for_the_paper_cases(model):
    sc = vc.Scenario.paper(model)
    assert sc.simulation.method == "auto"
    assert vc.auto_method(vc.build_loop(sc), sc.simulation.dt) == "DOP853"
    r = vc.simulate(sc.replace(simulation={"duration": 0.05}))
    assert r.metrics["method"] == "DOP853"


def test_fused_backend_agrees_with_control():
    sc = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.2})
    a = vc.simulate(sc)
    b = vc.simulate(sc, backend="fused")
    assert b.metrics["backend"] == "fused"
    for name in ("xs[0]", "xs[1]", "xi[0]", "tau[1]"):
        assert_allclose(b.signals[name], a.signals[name], rtol=1e-9, atol=1e-9)


def test_stiff_three_link_arm_runs_implicit_and_agrees():
    sc = _three_link(0.05)
    loop = vc.build_loop(sc)
    assert Fusion(loop).fastest_rate() * sc.simulation.dt > STIFF_RATIO
    assert vc.auto_method(loop, sc.simulation.dt) == "Radau"
    r = vc.simulate(sc)  # python-control back end, default settings
    assert r.metrics["backend"] == "control" and r.metrics["method"] == "Radau"
    # Reference: DOP853 at 1e-12 (over 0.05 s the explicit run is still short).
    tight = {"method": "DOP853", "rtol": 1e-12, "atol": 1e-12, "backend": "fused"}
    ref = vc.simulate(sc.replace(simulation=tight))
    # Radau holds each step's local error to rtol * |x| + atol = 1e-10 on states of
    # order 1 (rad, rad/s, the identifier's integrals); the camera maps a joint
    # error to at most |alpha| * reach = 402 * 0.66 = 265 px/rad, and xs is at
    # most 150 px here, so 1e-10 relative of xs is 1.5e-8 px.  Measured: 3e-10 px
    # and 7e-12 relative on tau (peak 3e4 N m); the bounds keep a margin of 30.
    for name in ("xs[0]", "xs[1]"):
        assert_allclose(r.signals[name], ref.signals[name], rtol=0, atol=1e-8)
    tau = ref.signals["tau[0]"]
    assert_allclose(r.signals["tau[0]"], tau, rtol=0, atol=2e-10 * np.abs(tau).max())


def test_explicit_method_is_honoured():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05, "method": "RK45"})
    assert vc.simulate(sc).metrics["method"] == "RK45"
    r = vc.simulate(sc.replace(simulation={"method": "Radau"}))  # interconnect + fused Jacobian
    assert r.metrics["method"] == "Radau"
