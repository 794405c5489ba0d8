"""The fused back end's own run: ``solve_ivp`` on the fused loop, without ``input_output_response``.

``simulate(..., backend="fused")`` hands each piece of the run to SciPy itself
and evaluates the outputs many times a call; it must give the python-control
back end's signals (to the solver's tolerance), keep a failed or interrupted
run's signals as it does, and name the failing step alike.
"""

import copy
import importlib
import pickle

import control as ct
import numpy as np
import pytest
import scipy.integrate
from numpy.testing import assert_allclose, assert_array_equal

import visctrl as vc
from visctrl.backends.fused import OUTPUT_BATCH
from visctrl.blocks.block import pinned_mode_time

piecewise = importlib.import_module("visctrl.run.piecewise")

#: A reference point the arm cannot reach without crossing a singular configuration.
SINGULAR = {"reference": {"shape": "point", "center": (-0.05, -0.35)}}


@pytest.fixture
def no_python_control(monkeypatch):
    """``input_output_response`` refused: the run must not go through it."""

    def refused(*args, **kwargs):
        raise AssertionError("the fused back end called input_output_response")

    monkeypatch.setattr(ct, "input_output_response", refused)


def _fused_and_control(scenario, monkeypatch):
    """The fused back end's run (python-control's response refused meanwhile), the control one's."""

    def refused(*args, **kwargs):
        raise AssertionError("the fused back end called input_output_response")

    with monkeypatch.context() as m:
        m.setattr(ct, "input_output_response", refused)
        fused = vc.simulate(scenario, backend="fused")
    return fused, vc.simulate(scenario, backend="control")


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_fused_run_gives_the_python_control_signals(model, monkeypatch):
    s = vc.Scenario.paper(model).replace(simulation={"duration": 0.3})
    fused, ref = _fused_and_control(s, monkeypatch)
    assert fused.metrics["backend"] == "fused" and fused.metrics["method"] == "DOP853"
    assert_array_equal(fused.time, ref.time)
    assert fused.signals.keys() == ref.signals.keys()
    # The same solver, tolerances (1e-10) and equations: the signals agree well
    # within what the tolerance lets a step's error be.
    for name, y in ref.signals.items():
        assert_allclose(fused.signals[name], y, rtol=1e-9, atol=1e-9, err_msg=name)
    for name, x in ref.states.items():
        assert_allclose(fused.states[name], x, rtol=1e-9, atol=1e-9, err_msg=name)


def test_fused_run_follows_the_exact_error_dynamics(no_python_control):
    # With xi identified exactly from t1 = t0 + delta on, e' + K1 e + K0 int e = 0;
    # K1 = 10, K0 = 25 is the double root -5: e = (e1 + (-5 e1 - 25 w1) tau) e^{-5 tau},
    # tau = t - t1, from the error e1 and its integral w1 (the law's state) at t1.
    s = vc.Scenario.paper().replace(simulation={"duration": 1.0})
    assert s.controller.k1 == (10.0, 10.0) and s.controller.k0 == (25.0, 25.0)
    r = vc.simulate(s, backend="fused")
    k = int(np.argmin(np.abs(r.time - (s.identifier.t0 + s.identifier.delta))))
    tau = r.time[k:] - r.time[k]
    for i in range(2):
        e = r.signals[f"xs[{i}]"][k:] - r.signals[f"xsd[{i}]"][k:]
        w1 = r.states[f"controller_int_err_{i}"][k]
        exact = (e[0] + (-5.0 * e[0] - 25.0 * w1) * tau) * np.exp(-5.0 * tau)
        assert_allclose(e, exact, rtol=0, atol=1e-7 * np.abs(e).max())


def test_a_sampled_fused_run_steps_its_frames_as_python_control_does(monkeypatch):
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 250.0, "noise_px": 0.5, "drop_rate": 0.1},
        simulation={"duration": 0.4, "dt": 0.004},
    )
    fused, ref = _fused_and_control(s, monkeypatch)
    assert fused.metrics["frames_dropped"] == ref.metrics["frames_dropped"] > 0
    # Exact maps frame to frame, the same inputs each frame: the same arithmetic.
    for name, y in ref.signals.items():
        assert_allclose(fused.signals[name], y, rtol=1e-12, atol=1e-12, err_msg=name)


def test_an_implicit_method_gets_the_jacobian_on_the_fused_run(no_python_control):
    s = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.1, "method": "Radau"})
    radau = vc.simulate(s, backend="fused")
    tight = vc.simulate(s.replace(simulation={"method": "DOP853", "rtol": 1e-12, "atol": 1e-12}),
                        backend="fused")  # fmt: skip
    assert radau.metrics["method"] == "Radau"
    # Radau at 1e-10 against DOP853 at 1e-12: xs within 1e-10 relative of its size.
    for name in ("xs[0]", "xs[1]"):
        ref = tight.signals[name]
        assert_allclose(radau.signals[name], ref, rtol=0, atol=1e-8 * np.abs(ref).max())


def test_a_failed_fused_run_stops_where_python_control_does(no_python_control, monkeypatch):
    s = vc.Scenario.paper().replace(simulation={"duration": 1.0}, **SINGULAR)
    with pytest.raises(vc.SimulationError, match=r"^arm: Jacobian singular at t = ") as info:
        vc.simulate(s, backend="fused")
    fused = info.value.partial
    monkeypatch.undo()
    with pytest.raises(vc.SimulationError) as info_ref:
        vc.simulate(s, backend="control")
    ref = info_ref.value.partial
    # The same step fails, with the block's own message, and the same signals are kept.
    assert str(info.value) == str(info_ref.value)
    assert not fused.success and fused.message == ref.message
    assert_array_equal(fused.time, ref.time)
    assert_allclose(fused.signals["xs[0]"], ref.signals["xs[0]"], rtol=1e-9, atol=1e-9)
    assert fused.metrics["err_final"] == pytest.approx(vc.tracking_error(fused.signals)[-1])


def test_ctrl_c_in_a_fused_run_keeps_what_was_integrated(no_python_control, monkeypatch):
    s = vc.Scenario.paper().replace(simulation={"duration": 2.0})
    whole = vc.simulate(s, backend="fused")
    real, calls = scipy.integrate.solve_ivp, []

    def interrupted_later(*args, **kwargs):
        calls.append(1)
        if len(calls) > 3:  # three pieces done: 0-3 ms, 3 ms-0.5 s, 0.5-1 s
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(scipy.integrate, "solve_ivp", interrupted_later)
    with pytest.raises(KeyboardInterrupt) as info:
        vc.simulate(s, backend="fused")
    kept = info.value.partial
    # 1 s, where the fourth piece starts, is that piece's to keep: the run has 1 ms less.
    assert kept.time[-1] == pytest.approx(0.999) and kept.time.size == 1000
    for name in ("xs[0]", "xi[1]", "u[0]"):
        assert_array_equal(kept.signals[name], whole.signals[name][: kept.time.size])
    assert kept.metrics["err_final"] == pytest.approx(vc.tracking_error(kept.signals)[-1])


def test_a_solver_that_gives_up_is_a_named_failure_with_what_it_reached(
    no_python_control, monkeypatch
):
    s = vc.Scenario.paper().replace(simulation={"duration": 1.0})
    real, calls = scipy.integrate.solve_ivp, []

    def gives_up_in_the_third_piece(*args, **kwargs):
        sol = real(*args, **kwargs)
        calls.append(1)
        if len(calls) == 3:  # the piece 0.5-1 s: as if it stopped after 0.7 s
            reached = sol.t <= 0.7 + 1e-12
            sol.t, sol.y = sol.t[reached], sol.y[:, reached]
            sol.success, sol.message = False, "Required step size is less than spacing."
        return sol

    monkeypatch.setattr(scipy.integrate, "solve_ivp", gives_up_in_the_third_piece)
    with pytest.raises(vc.SimulationError) as info:
        vc.simulate(s, backend="fused")
    assert str(info.value) == (
        "kinematic_loop: the integration failed after t = 0.7000 s "
        "(solve_ivp failed: Required step size is less than spacing.)"
    )
    kept = info.value.partial
    assert not kept.success and kept.time.size == 701 and kept.time[-1] == pytest.approx(0.7)


def test_the_evaluator_is_the_fused_systems_own_functions():
    sys = vc.fuse(vc.dynamic_loop())
    rng = np.random.default_rng(3)
    n = OUTPUT_BATCH + 7  # a full batch of output times and a part of one
    t = np.sort(rng.uniform(0.0, 1.0, n))
    X = vc.initial_state(sys)[:, None] + 0.05 * rng.standard_normal((sys.nstates, n))
    other = copy.copy(sys)
    # python-control hands a run's parameters to the system it runs: the copy's own.
    ct.input_output_response(other, [0.0, 1e-3], 0, X[:, 0], params={"kp_0": 1.0e4})
    again = pickle.loads(pickle.dumps(sys))
    u = np.zeros(sys.ninputs)
    for system in (sys, other, again, sys):
        ev = system._evaluator()
        ev.start(0.5)
        with pinned_mode_time(0.5):
            rhs = np.column_stack([system._rhs(t[j], X[:, j], u) for j in range(n)])
            out = np.column_stack([system._out(t[j], X[:, j], u) for j in range(n)])
        assert_array_equal(np.column_stack([ev.rhs(t[j], X[:, j]) for j in range(n)]), rhs)
        assert_array_equal(ev.outputs(t, X), out)
    mine, its = other._evaluator(), sys._evaluator()
    mine.start(0.5)
    rhs = mine.rhs(0.5, X[:, 0])
    its.start(0.5)
    assert not np.array_equal(rhs, its.rhs(0.5, X[:, 0]))  # the copy's own parameters


def test_progress_is_shown_on_the_fused_run(no_python_control, capsys):
    s = vc.Scenario.paper().replace(simulation={"duration": 0.6})
    r = vc.simulate(s, backend="fused", progress=True)
    assert r.time.size == 601
    assert "kinematic_loop" in capsys.readouterr().err  # tqdm writes its bar there
    assert_array_equal(r.signals["xs[0]"], vc.simulate(s, backend="fused").signals["xs[0]"])


def test_the_pieces_go_to_solve_ivp_at_the_scenarios_settings(monkeypatch):
    s = vc.Scenario.paper().replace(
        simulation={"duration": 0.6, "method": "RK45", "rtol": 1e-8, "atol": 1e-9}
    )
    real, seen = scipy.integrate.solve_ivp, []

    def recorded(fun, span, y0, **kwargs):
        seen.append((span, kwargs["method"], kwargs["rtol"], kwargs["atol"]))
        return real(fun, span, y0, **kwargs)

    monkeypatch.setattr(scipy.integrate, "solve_ivp", recorded)
    vc.simulate(s, backend="fused")
    spans = [span for span, *_ in seen]
    # Cut at t0 + delta = 3 ms and every 0.5 s (visctrl.run.piecewise).
    assert piecewise._CHUNK_S == 0.5
    assert np.allclose(spans, [(0.0, 0.003), (0.003, 0.5), (0.5, 0.6)], rtol=0, atol=1e-12)
    assert {(m, r, a) for _, m, r, a in seen} == {("RK45", 1e-8, 1e-9)}
