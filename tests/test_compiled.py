"""The compiled back end agrees with python-control, at fourth order, on the same blocks."""

import time as time_
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
import pytest

import visctrl as vc
from visctrl.backends.compiled import AlgebraicLoopError
from visctrl.blocks.block import Block, Check, symbols
from visctrl.run.batch import compiled_for, run_batch, scenario_vectors

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _both(sc, substeps=None):
    # python-control on the fused loop, whose outputs are the interconnect's
    # bit for bit (tests/test_fuse.py) in a tenth of the time.
    ref = vc.simulate(sc, backend="fused")
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    sub = sc.simulation.substeps if substeps is None else substeps
    _, sig, _ = c.run(sc.simulation.time, x0=x0, p=p, substeps=sub)
    return ref, sig


def _xs_gap(ref, sig):
    return np.hypot(sig["xs[0]"] - ref.signals["xs[0]"], sig["xs[1]"] - ref.signals["xs[1]"]).max()


def _xi_gap(ref, sig, t_from=0.1):
    a = sig["xi[0]"] + 1j * sig["xi[1]"]
    b = ref.signals["xi[0]"] + 1j * ref.signals["xi[1]"]
    keep = ref.time >= t_from
    return (np.abs(a - b) / np.abs(b))[keep].max()


@pytest.mark.parametrize(
    "model, theta_deg, duration",
    [("kinematic", 30.0, 6.0), ("dynamic", 30.0, 6.0), ("kinematic", 90.0, 6.0)],
)
def test_agrees_with_python_control(model, theta_deg, duration):
    sc = vc.Scenario.paper(model).replace(
        camera={"theta_deg": theta_deg}, simulation={"duration": duration}
    )
    ref, sig = _both(sc)
    assert _xs_gap(ref, sig) <= 1e-3
    assert _xi_gap(ref, sig) <= 1e-6


FOURTH_ORDER_CASES = [
    ("kinematic", {"identifier": {"form": form}})
    for form in ("paper", "double-integral", "least-squares", "gradient", "rls")
] + [
    ("dynamic", {}),
    # Commanded and actual task velocity differ while the joint PD lags, so
    # the estimate moves: the case a step-held estimate makes first order.
    ("dynamic", {"identifier": {"velocity": "command"}}),
]


@pytest.mark.parametrize("model, extra", FOURTH_ORDER_CASES)
def test_fourth_order_in_the_internal_step(model, extra):
    sc = vc.Scenario.paper(model).replace(
        simulation={"duration": 0.3, "rtol": 1e-12, "atol": 1e-12}, **extra
    )
    ref = vc.simulate(sc, backend="control")
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    gaps = []
    for sub in (1, 2, 4):
        _, sig, _ = c.run(sc.simulation.time, x0=x0, p=p, substeps=sub)
        gaps.append(_xs_gap(ref, sig))
    assert gaps[0] <= 1e-3
    ratios = np.array(gaps[:-1]) / np.array(gaps[1:])
    # 2^4 = 16 per halving of the step.
    assert np.all((ratios > 12) & (ratios < 21)), (gaps, ratios)


def test_refining_after_switches_is_what_keeps_the_estimate_accurate(monkeypatch):
    # Just after t0 + delta the estimate N/D is formed from a few steps of data
    # and RK4's error constant grows like 1/(t - t0)^k; without the refined
    # steps there the paper's dynamic case misses 1e-3 px.
    import visctrl.backends.compiled as comp

    sc = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.1})
    ref = vc.simulate(sc, backend="control")
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    refined = _xs_gap(ref, c.run(sc.simulation.time, x0=x0, p=p, substeps=1)[1])
    monkeypatch.setattr(comp, "REFINE", 1)
    plain = _xs_gap(ref, c.run(sc.simulation.time, x0=x0, p=p, substeps=1)[1])
    assert refined <= 1e-4 < 1e-3 < plain


def test_compiled_code_does_not_grow_with_the_run():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    c = vc.compile(vc.kinematic_loop(sc))
    c.run(sc.simulation.time, substeps=1)
    chunk, compiled = c._chunk(), set(c._functions)
    long = vc.SimulationSpec(duration=2.0).time
    _, sig, _ = c.run(long, substeps=3)
    assert c._chunk() is chunk and set(c._functions) == compiled
    assert sig["xs[0]"].shape == long.shape and np.isfinite(sig["xs[0]"]).all()


def test_a_sampled_loops_compiled_code_does_not_grow_with_the_arms_sub_steps():
    # The arm's RK4 sub-steps are a loop in the frame map, not unrolled into it
    # (unrolled, the C grew 3.2 times from 12 to 48 sub-steps).
    def build(substeps):
        sc = vc.Scenario.paper("dynamic").replace(
            camera={"frame_rate": 60.0}, simulation={"substeps": substeps, "duration": 0.1}
        )
        c = vc.compile(vc.build_loop(sc), jit=False)
        gen = ca.CodeGenerator("chunk.c", {"with_header": False})
        gen.add(c._chunk())
        return sc, len(gen.dump())

    (_, few), (sc, many) = build(12), build(48)
    assert many < 1.1 * few
    # The looped frame map is still the one python-control iterates.
    a, b = vc.simulate(sc), vc.simulate(sc, backend="compiled")
    for key in ("xs[0]", "tau[1]", "xi[0]"):
        np.testing.assert_allclose(b.signals[key], a.signals[key], rtol=1e-12, atol=1e-9)


def test_divergence_is_reported_as_such_and_automatic_substeps_avoid_it():
    # K1 = 5000 /s against a 1 ms step: h |lambda| = 5 > 2.785.
    sc = vc.Scenario.paper().replace(
        controller={"k1": (5000.0, 5000.0)}, simulation={"duration": 0.05}
    )
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    with pytest.raises(
        vc.SimulationError, match=r"diverged at t = .*raise \[simulation\] substeps"
    ):
        c.run(sc.simulation.time, x0=x0, p=p, substeps=1)
    assert c.substeps_for(1e-3, x0=x0, p=p) >= 3
    ref = vc.simulate(sc, backend="control")
    auto = vc.simulate(sc, backend="compiled")
    assert _xs_gap(ref, auto.signals) <= 1e-3


def test_stiff_three_link_arm_picks_its_substeps():
    sc = vc.Scenario(
        arm=vc.ArmSpec(link_lengths=(0.3, 0.21, 0.15), q0=(2.0, -1.5, 0.5)),
        robot=vc.RobotSpec(model="dynamic", kp=(20000, 5000, 2000), kv=(2000, 500, 200)),
        simulation=vc.SimulationSpec(duration=0.02, rtol=1e-11, atol=1e-11),
    )
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    rate = c.fusion.fastest_rate(0.0, x0, None, p)
    sub = c.substeps_for(sc.simulation.dt, x0=x0, p=p)
    assert sub * 0.99 <= 1e-3 * rate / (0.7 * 2.785) <= sub  # RK4's bound, with margin
    ref = vc.simulate(sc, backend="control")
    run = vc.simulate(sc, backend="compiled")
    assert _xs_gap(ref, run.signals) <= 1e-3


def test_the_step_and_the_start_a_run_takes_are_public_functions():
    # step_function and probe_function are the maps every run steps through:
    # a run without refined steps is one step of step_function an output step.
    sc = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.005})
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    t = sc.simulation.time
    _, sig, states = c.run(t, x0=x0, p=p, substeps=1, switch_times=())
    run_y = np.array([sig[k] for k in c.output_labels])
    run_x = np.array([states[k] for k in c.state_labels])
    w = np.zeros(c.fusion.nw)
    y0, c0, _ = c.probe_function()(t[0], t[1] - t[0], x0, w, p)
    np.testing.assert_array_equal(np.array(y0).ravel(), run_y[:, 0])
    assert np.all(np.array(c0) > 0)  # the blocks' checks hold at the start
    step = c.step_function()
    x = x0
    for k in range(1, t.size):
        x, y, _, _ = step(x, t[k - 1], t[k] - t[k - 1], w, w, p)
        np.testing.assert_allclose(np.array(x).ravel(), run_x[:, k], rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(np.array(y).ravel(), run_y[:, k], rtol=1e-14, atol=1e-14)
    # The largest stable step is the one the sub-steps keep to.
    h, rate = c.stable_step(x0, p)
    assert rate == pytest.approx(c.fusion.fastest_rate(0.0, x0, None, p), rel=1e-12)
    assert c.substeps_for(0.05, x0=x0, p=p) == np.ceil(0.05 / h - 1e-12) > 1
    two = c.stable_step(np.column_stack([x0, x0]), np.column_stack([p, 2 * p]))
    assert two[1] > rate  # the faster run of the two sets it
    sampled = compiled_for(sc.replace(camera={"frame_rate": 200.0}))
    assert sampled.stable_step() == (np.inf, 0.0)


def _echo_block():
    # A visctrl block that feeds the measured velocity straight back as the
    # reference: with the arm's vel <- u feed-through it closes an algebraic loop.
    t, ts, x, u, p = symbols(0, 2, 0)
    return Block(
        "echo",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=ca.vertcat(u, u),
        inputs=("vel[0]", "vel[1]"),
        outputs=("xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]"),
    ).iosys()


def test_algebraic_loop_is_named():
    sc = vc.Scenario.paper()
    systems = [
        _echo_block(),
        vc.camera(sc.camera, sc.arm),
        vc.kinematic_arm(sc.arm),
        vc.calibrated_pi_controller(sc.camera.xi, sc.controller),
    ]
    loop = ct.interconnect(systems, inplist=[], outlist=["xs[0]"], outputs=["xs[0]"])
    with pytest.raises(AlgebraicLoopError, match=r"algebraic loop through arm, controller, echo"):
        vc.compile(loop)


def test_partial_feedthrough_is_not_an_algebraic_loop():
    # Block by block the kinematic loop is a cycle (arm -> camera -> identifier
    # -> controller -> arm); signal by signal it is not: q does not depend on u.
    c = vc.compile(vc.kinematic_loop(), jit=False)
    assert c.block_names == ("reference", "camera", "identifier", "controller", "arm")


@pytest.mark.filterwarnings("ignore:Unused")
def test_foreign_system_is_named():
    plain = ct.nlsys(None, lambda t, x, u, params: u, inputs=["u[0]"], outputs=["w"], name="gain")
    loop = ct.interconnect(
        [vc.kinematic_arm(), plain], inplist=["u[1]"], outlist=["w"], outputs=["w"]
    )
    with pytest.raises(TypeError, match=r"'gain'.*not visctrl blocks"):
        vc.compile(loop)


def test_simulate_with_compiled_backend_has_the_same_signals():
    sc = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.2})
    a = vc.simulate(sc, backend="control")
    b = vc.simulate(sc, backend="compiled")
    assert list(a.signals) == list(b.signals)
    assert set(a.states) == set(b.states)
    assert set(a.metrics) == set(b.metrics)
    assert b.metrics["backend"] == "compiled"
    np.testing.assert_allclose(b.signals["tau[0]"], a.signals["tau[0]"], rtol=1e-3, atol=1.0)


def test_batch_reports_failures_and_finishes_the_others():
    sc = vc.Scenario.paper().replace(simulation={"duration": 1.0})
    c = compiled_for(sc)
    items = [
        {"camera": {"theta_deg": 90.0}},
        {"arm": {"q0": (1.0, 0.0)}},  # singular start: refused
        # A small circle across the base: the way there passes the inner rim.
        {"reference": {"center": (-0.05, -0.35), "radius": 0.02}},
        {"camera": {"theta_deg": -120.0}},
    ]
    runs = run_batch(c, items, base=sc, chunk=2)
    assert [r.index for r in runs] == [0, 1, 2, 3]
    assert runs[0].ok and runs[3].ok
    assert "arm.q0" in runs[1].error and "singular" in runs[1].error
    assert "singular configuration between t = " in runs[2].error
    # The good runs are the same as when run alone.
    for r, item in ((runs[0], items[0]), (runs[3], items[3])):
        alone = vc.simulate(sc.replace(**item), backend="compiled")
        assert r.metrics["err_final"] == pytest.approx(alone.metrics["err_final"], rel=1e-12)
        assert r.metrics["xi_rel_err_final"] < 1e-6


def test_a_batch_share_that_raises_stops_the_other_at_its_next_chunk(monkeypatch):
    import threading
    import time

    import visctrl.run.batch as batch

    sc = vc.Scenario.paper().replace(simulation={"duration": 60.0})
    c = compiled_for(sc)
    items = [{"camera": {"theta_deg": t}} for t in (0.0, 30.0)]
    first, others = [], []  # the threads of the sink's calls
    lock = threading.Lock()
    update = batch.Reductions.update

    def update_or_fail(self, index, Y):  # each share's sink, after each chunk of steps
        with lock:
            failing = not first
            (first if failing else others).append(threading.current_thread())
        if failing:
            raise ValueError("one share failed")
        time.sleep(0.05)  # so that the other share's 140 chunks take 7 s
        update(self, index, Y)

    monkeypatch.setattr(batch.Reductions, "update", update_or_fail)
    with pytest.raises(ValueError, match="one share failed"):
        run_batch(c, items, base=sc, threads=2)
    assert len(others) < 20  # the other share stopped long before its end


def test_batch_with_raw_vectors():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    (run,) = run_batch(c, [(x0, p)], time=sc.simulation.time, keep_signals=True)
    _, sig, _ = c.run(sc.simulation.time, x0=x0, p=p)
    np.testing.assert_array_equal(run.signals["xs[0]"], sig["xs[0]"])
    with pytest.raises(vc.ScenarioError, match="structure"):
        scenario_vectors(c, sc.replace(identifier={"form": "double-integral"}))


def test_batch_of_a_hand_compiled_loop_refuses_scenarios_of_other_equations():
    # visctrl.compile knows the loop, not the scenario: a scenario whose arm or
    # path is another would otherwise run with this loop's equations.
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    c = vc.compile(vc.kinematic_loop(sc), jit=False)
    items = [
        {"camera": {"theta_deg": 40.0}},
        {"arm": {"link_lengths": (0.4, 0.3)}},
        {"reference": {"shape": "lemniscate"}},
    ]
    same, arm, shape = run_batch(c, items, base=sc, keep_signals=True)
    alone = vc.simulate(sc.replace(**items[0]), backend="compiled")
    np.testing.assert_allclose(same.signals["xs[0]"], alone.signals["xs[0]"], atol=1e-12)
    assert "its camera, arm are defined otherwise" in arm.error
    assert "its reference is defined otherwise" in shape.error


def test_batch_of_a_hand_compiled_sampled_loop_tells_its_arms_sub_steps_apart():
    # A sampled arm holds its RK4 sub-steps a frame, which the scenario's
    # structure does not name: in either order, the loop's own scenario runs
    # and the one with other sub-steps is refused.
    from visctrl.loops import build_loop, frame_substeps

    s = vc.load_scenario(EXAMPLES / "real_camera.toml").replace(simulation={"duration": 0.02})
    other = s.replace(simulation={"substeps": frame_substeps(s) + 5})
    c = vc.compile(build_loop(s), jit=False)
    for items in ([other, s], [s, other]):
        runs = {id(item): run for item, run in zip(items, run_batch(c, items), strict=True)}
        assert runs[id(s)].ok
        assert "its arm is defined otherwise" in runs[id(other)].error


def test_falls_back_to_the_virtual_machine_without_a_compiler(monkeypatch):
    import visctrl.backends.compiled as comp

    sc = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    ref = compiled_for(sc)
    x0, p = scenario_vectors(ref, sc)
    _, sig_jit, _ = ref.run(sc.simulation.time, x0=x0, p=p)
    monkeypatch.setattr(comp, "jit_available", lambda: False)
    with pytest.warns(RuntimeWarning, match="virtual machine"):
        c = vc.compile(vc.kinematic_loop())
    assert not c.jit
    _, sig, _ = c.run(sc.simulation.time)
    np.testing.assert_allclose(sig["xs[0]"], sig_jit["xs[0]"], rtol=1e-12, atol=1e-12)


def test_hand_wired_loop_compiles_and_matches_python_control():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.5})
    cam = vc.camera(sc.camera, sc.arm)
    systems = [
        vc.pi_controller(sc.controller),
        vc.kinematic_arm(sc.arm),
        cam,
        vc.algebraic_identifier(sc.identifier, z_ref=cam.output(0, [], sc.arm.q0)),
        vc.reference(sc.reference, sc.camera),
    ]
    names = ["xs[0]", "xs[1]", "xi[0]", "xi[1]"]
    loop = ct.interconnect(systems, inplist=[], outlist=names, outputs=names)
    c = vc.compile(loop)
    T = sc.simulation.time
    _, sig, _ = c.run(T)
    _, ref, _ = vc.simulate_loop(loop, T)
    np.testing.assert_allclose(sig["xs[0]"], ref["xs[0]"], rtol=0, atol=1e-3)
    np.testing.assert_allclose(sig["xi[1]"], ref["xi[1]"], rtol=1e-6, atol=0)


def test_a_compiled_loops_parameters_by_name_are_python_controls():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.3})
    loop = vc.kinematic_loop(sc)
    c = vc.compile(loop)
    T = sc.simulation.time
    params = {"k1_0": 2.0, "k0_1": 3.0}
    got = c.run(T, p=params).signals
    ivp = {"rtol": 1e-9, "atol": 1e-9}
    x0 = vc.initial_state(loop)
    resp = ct.input_output_response(
        loop, T, 0, x0, solve_ivp_method="DOP853", solve_ivp_kwargs=ivp, params=params
    )
    want = resp.outputs[loop.find_output("xs[0]")]
    np.testing.assert_allclose(got["xs[0]"], want, rtol=0, atol=1e-3)
    # A label sets that one entry; both forms give the same vector.
    label = next(s for s in c.param_labels if s.endswith(".k1_0"))
    np.testing.assert_array_equal(c.parameters({label: 2.0}), c.parameters({"k1_0": 2.0}))
    assert c.parameters({"k1_0": 2.0})[c.param_labels.index(label)] == 2.0
    assert not np.array_equal(got["xs[0]"], c.run(T).signals["xs[0]"])
    with pytest.raises(
        ValueError, match=r"^p: the loop has no parameter 'k9' \(see param_labels\)$"
    ):
        c.run(T, p={"k9": 1.0})
    with pytest.raises(TypeError, match=r"^p\['k1_0'\]: expected a real number"):
        c.parameters({"k1_0": "fast"})


@pytest.mark.parametrize("key, value", [("t0", 0.1005), ("delta", 0.0035)])
def test_switches_must_fall_on_the_step_grid(key, value):
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.5})
    with pytest.raises(vc.ScenarioError, match=rf"^identifier\.{key}: must be a whole number"):
        sc.replace(identifier={key: value}, simulation={"backend": "compiled"})
    # A batch checks its scenarios too, whatever their own back end.
    c = compiled_for(sc)
    (run,) = run_batch(c, [{"identifier": {key: value}}], base=sc)
    assert not run.ok and f"identifier.{key}" in run.error
    # Four substeps put 0.00025 s steps on the grid.
    ok = sc.replace(identifier={"t0": 0.10025}, simulation={"substeps": 4, "backend": "compiled"})
    assert ok.identifier.t0 == 0.10025


def test_batch_reports_a_state_that_blows_up():
    # Far too much damping for a 1 ms explicit step: the state overflows.
    sc = vc.Scenario.paper("dynamic").replace(
        controller={"law": "transpose-jacobian", "transpose_kv": (1e5, 1e5)},
        simulation={"duration": 0.2, "substeps": 1},
    )
    c = compiled_for(sc)
    (run,) = run_batch(c, [sc])
    assert not run.ok and "diverged" in run.error and "substeps" in run.error
    with pytest.raises(vc.SimulationError, match="diverged"):
        vc.simulate(sc, backend="compiled")


def test_python_control_systems_run_from_several_threads():
    from concurrent.futures import ThreadPoolExecutor

    sc = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    loop = vc.kinematic_loop(sc)
    T = sc.simulation.time

    def run(_):
        return vc.simulate_loop(loop, T, rtol=1e-9, atol=1e-9)[1]["xs[0]"]

    alone = run(None)
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(run, range(4)))
    for r in results:
        np.testing.assert_array_equal(r, alone)


def test_outputs_see_the_input_in_force_at_their_time():
    # An integrator with a straight-through output: y = (u, x), x' = u.  Each
    # output time sees the input held from that time on, and x integrates the
    # held inputs exactly.
    t, ts, x, u, p = symbols(1, 1, 0)
    block = Block(
        "hold",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        dx=u,
        y=ca.vertcat(u, x),
        inputs=("noise[0]",),
        outputs=("w", "x"),
        states=("x",),
        x0=(0.0,),
    ).iosys()
    loop = ct.interconnect([block], inplist=["noise[0]"], outlist=["w", "x"], outputs=["w", "x"])
    T = np.linspace(0.0, 0.5, 6)
    W = np.arange(1.0, 7.0)[None, :]
    _, sig, _ = vc.compile(loop).run(T, inputs=W, substeps=3)
    np.testing.assert_array_equal(sig["w"], W[0])
    np.testing.assert_allclose(sig["x"], np.concatenate([[0.0], np.cumsum(W[0, :-1]) * 0.1]))


def test_a_batch_refines_after_each_runs_own_switch_times():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.5})
    c = compiled_for(sc)
    late = {"identifier": {"delta": 0.2}}
    (run,) = run_batch(c, [late], base=sc)
    alone = vc.simulate(sc.replace(**late), backend="compiled")
    assert run.metrics["err_final"] == pytest.approx(alone.metrics["err_final"], rel=1e-12)
    fresh = vc.compile(vc.kinematic_loop(sc.replace(**late)))
    x0, p = scenario_vectors(c, sc.replace(**late))
    _, sig, _ = fresh.run(sc.simulation.time, x0=x0, p=p)
    assert alone.signals["xs[0]"][-1] == pytest.approx(sig["xs[0]"][-1], rel=1e-12)


def test_a_batch_refines_after_each_runs_own_camera_jumps():
    # A jump's time is a runtime parameter: a loop built for a jump at 0.4 s
    # runs one at 0.2 s as a loop built for it does (refined after 0.2 s).
    sc = vc.Scenario.paper().replace(
        camera={"jump": [{"at": 0.4, "theta_deg": 60.0}]}, simulation={"duration": 0.5}
    )
    early = sc.replace(camera={"jump": [{"at": 0.2, "theta_deg": 60.0}]})
    assert early.structure() == sc.structure()
    (run,) = run_batch(compiled_for(sc), [early], keep_signals=True)
    fresh = vc.compile(vc.kinematic_loop(early))
    assert fresh.fusion.switch_times == (0.0, 0.003, 0.2)
    x0, p = scenario_vectors(fresh, early)
    t = early.simulation.time
    _, sig, _ = fresh.run(t, x0=x0, p=p)
    # Unrefined after the jump, the image point differs by about 2e-10 px.
    _, coarse, _ = fresh.run(t, x0=x0, p=p, switch_times=(0.0, 0.003))
    assert np.abs(coarse["xs[0]"] - sig["xs[0]"]).max() > 1e-11
    for k in ("xs[0]", "xs[1]"):
        np.testing.assert_allclose(run.signals[k], sig[k], rtol=0, atol=1e-12)


def test_an_interrupted_compiled_run_keeps_what_it_had(monkeypatch):
    import visctrl.backends.driver as driver

    sc = vc.Scenario.paper().replace(simulation={"duration": 2.0})
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    calls = []

    def interrupted():  # the check for an interrupt after each chunk
        calls.append(1)
        if len(calls) > 3:
            raise KeyboardInterrupt

    whole = c.run(sc.simulation.time, x0=x0, p=p, substeps=1)
    monkeypatch.setattr(driver, "check", interrupted)
    with pytest.raises(KeyboardInterrupt) as info:
        c.run(sc.simulation.time, x0=x0, p=p, substeps=1)
    t, signals, states = info.value.partial
    assert 2 < t.size < sc.simulation.time.size
    # What it had is what the whole run has there, outputs and states.
    for k in ("xs[0]", "xi[1]", "u[0]"):
        np.testing.assert_array_equal(signals[k], whole.signals[k][: t.size])
    np.testing.assert_array_equal(states["arm_q[1]"], whole.states["arm_q[1]"][: t.size])


def test_sub_steps_beyond_the_limit_are_refused_before_the_first_step():
    c = vc.compile(vc.kinematic_loop(), jit=False)
    time = vc.SimulationSpec(duration=1.0).time
    start = time_.perf_counter()
    with pytest.raises(vc.ScenarioError, match=r"^substeps: .* RK4 steps in all, more than"):
        c.run(time, substeps=10**9)
    assert time_.perf_counter() - start < 5  # refused, not run


def test_a_batch_of_too_many_runs_side_by_side_is_refused():
    s = vc.Scenario.paper().replace(simulation={"duration": 0.05})
    with pytest.raises(vc.ScenarioError, match=r"^chunk: 100000 runs in one call, more than"):
        run_batch(compiled_for(s), [{}], base=s, chunk=100_000)


def test_a_run_in_chunks_is_the_run_step_by_step():
    # A run takes whole chunks, then its remaining steps in chunks of powers of
    # two, and its outputs come from each step's start: the states are the
    # public step map's, step by step, bit for bit (the same arithmetic at the
    # same times), and the outputs its outputs at each step's end, to the
    # rounding of the time (t + h there, the next step's own time here).  A
    # batch's mapped chunks give each run the same, bit for bit.
    sc = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.7})
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    t = sc.simulation.time
    switches = (0.0, 0.003)
    step, w = c.step_function(), np.zeros(c.fusion.nw)
    for sub in (1, 3):
        _, sig, states = c.run(t, x0=x0, p=p, substeps=sub, switch_times=switches)
        run_y = np.array([sig[k] for k in c.output_labels])
        run_x = np.array([states[k] for k in c.state_labels])
        x, ys, xs = x0, [], []
        for k_start, k_end, s in c._segments(t, sub, switches):
            h = (t[1] - t[0]) / s
            for g in range((k_end - k_start) * s):
                x, y, _, _ = step(x, t[k_start] + g * h, h, w, w, p)
                if (g + 1) % s == 0:
                    xs.append(np.array(x).ravel())
                    ys.append(np.array(y).ravel())
        np.testing.assert_array_equal(run_x[:, 1:], np.array(xs).T)
        ref = np.array(ys).T
        # Each signal to rounding of its own size (tau, 1e4 N m at its peak,
        # carries the time's last digit through the joint PD's gains).
        scale = np.abs(ref).max(axis=1, keepdims=True)
        assert (np.abs(run_y[:, 1:] - ref) <= 1e-13 * scale).all()
        one, two = run_batch(c, [sc, sc], keep_signals=True, substeps=sub, threads=1)
        for r in (one, two):
            for k in c.output_labels:
                np.testing.assert_array_equal(r.signals[k], sig[k])


def test_a_run_computes_no_step_it_does_not_keep(monkeypatch):
    import visctrl.backends.driver as driver

    sc = vc.Scenario.paper().replace(simulation={"duration": 0.7})
    c = compiled_for(sc)
    x0, p = scenario_vectors(c, sc)
    t = sc.simulation.time
    taken, chunk = [], driver.Drive._chunk

    def counted(self, k_start, sub, done, m, hs):
        taken.append(m)
        return chunk(self, k_start, sub, done, m, hs)

    monkeypatch.setattr(driver.Drive, "_chunk", counted)
    c.run(t, x0=x0, p=p, substeps=1)
    segments = c._segments(t, 1)
    # Every step of the run, and one more whose start is the last output time.
    assert sum(taken) == sum((b - a) * s for a, b, s in segments) + 1
    sizes = c._sizes()
    assert set(taken) <= set(sizes)
    # Whole chunks, then at most one of each smaller size a segment.
    whole = [m for m in taken if m == sizes[0]]
    assert len(taken) - len(whole) <= len(segments) * (len(sizes) - 1)


def _crossing_loop(low: float, high: float):
    # x' = 1 from 0, with a check whose signed measure (x - low)(x - high) is
    # negative only between low and high: a "singular" band one sub-step wide.
    t, ts, x, u, p = symbols(1, 0, 0)
    check = Check(1 + 0 * x[0], lambda t, x, u: "never", (x[0] - low) * (x[0] - high))
    block = Block(
        "band",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        dx=ca.SX(1),
        y=x,
        inputs=(),
        outputs=("x",),
        states=("x",),
        x0=(0.0,),
        checks=(check,),
    ).iosys()
    return ct.interconnect([block], inplist=[], outlist=["x"], outputs=["x"])


def test_a_crossing_between_output_steps_is_caught():
    # Output steps of 0.1 s, four RK4 steps each: the band (0.5125, 0.5375)
    # holds the sub-step state 0.525 and no output time, so the sign is the
    # same at every output time, and only the checks at each RK4 step see it.
    c = vc.compile(_crossing_loop(0.5125, 0.5375))
    T = np.linspace(0.0, 1.0, 11)
    with pytest.raises(vc.SimulationError, match=r"between t = 0\.5000 and 0\.5250 s") as info:
        c.run(T, substeps=4)
    kept, signals, _ = info.value.partial
    np.testing.assert_array_equal(kept, T[:6])  # up to 0.5 s, before the sub-step that crossed
    np.testing.assert_allclose(signals["x"], T[:6], rtol=1e-15, atol=1e-15)
    # One RK4 step an output step jumps over the band: nothing to see.
    _, whole, _ = c.run(T, substeps=1)
    np.testing.assert_allclose(whole["x"], T, rtol=1e-15, atol=1e-15)
