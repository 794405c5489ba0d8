"""Latency compensation: a law that predicts the point now from a late frame."""

import casadi as ca
import control as ct
import numpy as np
import pytest

import visctrl as vc
from visctrl.blocks.block import block_of
from visctrl.blocks.controllers import pi_controller
from visctrl.sampled.held import discretise, held_options

RATE = 60.0
T = 1.0 / RATE


def _late(latency, compensate, **sections):
    base = {
        "camera": {"frame_rate": RATE, "latency_frames": latency},
        "identifier": {"form": "least-squares"},
        "controller": {"latency_compensation": compensate},
        "simulation": {"duration": 2.0},
    }
    for key, value in sections.items():
        base[key] = {**base.get(key, {}), **value}
    return vc.Scenario.paper().replace(**base)


def _error(sig):
    return (sig["xs[0]"] - sig["xsd[0]"]) + 1j * (sig["xs[1]"] - sig["xsd[1]"])


def _recursion_residual(e, k1, k0, start):
    # The latency-free sampled PI: e[k+1] = e[k] - T (K1 e[k] + K0 I[k]), I[k+1] = I[k] + T e[k],
    # so e[k+2] = (2 - T K1) e[k+1] - (1 - T K1 + T^2 K0) e[k] (K1, K0 equal on both axes).
    a, b = 2 - T * k1, 1 - T * k1 + T**2 * k0
    r = e[start + 2 :] - a * e[start + 1 : -1] + b * e[start:-2]
    return np.max(np.abs(r)) / np.max(np.abs(e[start:]))


def test_the_prediction_is_the_law_at_the_point_moved_by_xi_times_the_displacement():
    law = discretise(block_of(pi_controller()), T, **held_options(T))
    L = 3
    late = vc.compensated(law, L)
    assert late.inputs == law.inputs[:-1] + ("vel[0]", "vel[1]", "frame[0]")
    rng = np.random.default_rng(4)
    u = rng.normal(size=law.u.numel())
    u[-1] = 1.0  # the frame arrived
    vel, line = rng.normal(size=2), rng.normal(size=2 * (L - 1))
    x = rng.normal(size=law.x.numel())
    p = law.p_values
    f_late = ca.Function("f", [late.t, late.x, late.u, late.p], [late.y, late.dx])
    f = ca.Function("f", [law.t, law.x, law.u, law.p], [law.y, law.dx])
    xi = complex(u[6], u[7])
    moved = T * (complex(*vel) + complex(*line[:2]) + complex(*line[2:]))
    now = complex(u[0], u[1]) + xi * moved
    shifted = u.copy()
    shifted[:2] = now.real, now.imag
    out = f_late(0.5, np.r_[x, line], np.r_[u[:-1], vel, 1.0], p)
    y_late, dx_late = (np.array(v).ravel() for v in out)
    y, dx = (np.array(v).ravel() for v in f(0.5, x, shifted, p))
    np.testing.assert_allclose(y_late, y, rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(dx_late[: x.size], dx, rtol=1e-13, atol=1e-15)
    # The line shifts in the newest velocity.
    np.testing.assert_array_equal(dx_late[x.size :], np.r_[vel, line[:2]])


def test_no_latency_is_the_law_itself_and_bad_input_is_named():
    law = discretise(block_of(pi_controller()), T, **held_options(T))
    assert vc.compensated(law, 0) is law
    with pytest.raises(ValueError, match=r"^latency_frames: expected a number of frames >= 0"):
        vc.compensated(law, -1)
    with pytest.raises(TypeError, match=r"^latency_frames: expected a whole number"):
        vc.compensated(law, 1.5)
    with pytest.raises(vc.ScenarioError, match=r"^latency_frames: 101 frames, more than 100"):
        vc.PILaw(10.0, 25.0, T, latency_frames=101)  # a camera's own bound
    with pytest.raises(ValueError, match=r"not sampled"):
        vc.compensated(block_of(pi_controller()), 1)
    with pytest.raises(vc.ScenarioError, match=r"^controller.latency_compensation: expected true"):
        vc.ControllerSpec(latency_compensation="yes")


def test_a_python_control_system_is_transformed_as_its_block():
    mine = vc.BlockSystem(block_of(pi_controller()), name="mine", params={"k1_0": 3.0})
    law = vc.discretise(mine, T, **held_options(T))
    assert isinstance(law, ct.NonlinearIOSystem) and (law.name, law.dt) == ("mine", T)
    assert vc.compensated(law, 0) is law
    late = vc.compensated(law, 2)
    block = vc.compensated(discretise(block_of(pi_controller()), T, **held_options(T)), 2)
    assert late.params == {**dict(zip(block.params, block.p_values, strict=True)), "k1_0": 3.0}
    assert (late.input_labels, late.state_labels) == (list(block.inputs), list(block.states))
    twin = block.iosys(params=late.params)
    rng = np.random.default_rng(7)
    x, u = rng.normal(size=late.nstates), rng.normal(size=late.ninputs)
    u[-1] = 1.0
    np.testing.assert_array_equal(late.dynamics(0.5, x, u), twin.dynamics(0.5, x, u))
    np.testing.assert_array_equal(late.output(0.5, x, u), twin.output(0.5, x, u))
    refused = ((ct.ss(1, 1, 1, 1), "is not a visctrl block"), ("law", "expected a visctrl"))
    for bad, match in refused:
        for transform in (lambda b: vc.compensated(b, 1), lambda b: vc.discretise(b, T)):
            with pytest.raises(TypeError, match=f"^block: .*{match}"):
                transform(bad)


@pytest.mark.parametrize("backend", ["control", "compiled"])
@pytest.mark.parametrize("latency", [1, 2])
def test_compensated_error_obeys_the_latency_free_dynamics(backend, latency):
    k1, k0 = 10.0, 25.0
    on = vc.simulate(_late(latency, True), backend=backend).signals
    off = vc.simulate(_late(latency, False), backend=backend).signals
    start = latency + 5  # the first frames arrived and the estimate is exact
    assert _recursion_residual(_error(on), k1, k0, start) <= 1e-9
    assert _recursion_residual(_error(off), k1, k0, start) >= 1e-3


def test_compensation_removes_the_lag_on_a_moving_reference():
    duration = {"simulation": {"duration": 8.0}}
    free = _error(vc.simulate(_late(0, False, **duration), backend="compiled").signals)
    late = _error(vc.simulate(_late(1, False, **duration), backend="compiled").signals)
    fixed = _error(vc.simulate(_late(1, True, **duration), backend="compiled").signals)
    tail = slice(-int(RATE), None)  # the last second
    assert np.max(np.abs(late[tail])) > 0.5  # the lag of one frame on the circle
    assert np.max(np.abs(fixed[tail])) <= 1e-6
    assert np.max(np.abs(fixed[tail] - free[tail])) <= 1e-6


def test_the_dynamic_arms_compensated_error_is_the_latency_free_ones():
    sections = {"robot": {"model": "dynamic"}, "simulation": {"duration": 8.0}}
    free = _error(vc.simulate(_late(0, False, **sections)).signals)
    fixed = _error(vc.simulate(_late(2, True, **sections)).signals)
    tail = slice(-int(RATE), None)
    # The joint loop's own lag stays; the camera's is gone.
    np.testing.assert_allclose(fixed[tail], free[tail], rtol=0, atol=1e-6)


def test_compensation_restores_the_latency_free_stability_limit():
    # K0 = 0: stable for K1 T < 2 without latency, < 1 with one frame of it.
    # Between the two: z^2 - z + K1 T = 0 grows by sqrt(1.5) a frame, z = 1 - K1 T decays by 0.5.
    gains = {"k1": (1.5 * RATE,) * 2, "k0": (0.0, 0.0)}
    arm = vc.Scenario.paper().arm
    end = vc.kinematics_functions(arm).point(arm.q0)
    goal = {"shape": "point", "center": (end.real + 5e-4, end.imag)}  # 0.2 px away
    runs = {}
    for compensate in (False, True):
        s = _late(1, compensate, controller=gains, reference=goal, simulation={"duration": 0.4})
        e = np.abs(_error(vc.simulate(s, backend="compiled").signals))
        runs[compensate] = e[-3:].max() / e[2:5].max()
    assert runs[False] > 10.0
    assert runs[True] < 1e-4


@pytest.mark.parametrize("law", ["algebraic-pi", "calibrated-pi"])
def test_the_per_frame_law_is_the_loops(law):
    s = _late(2, True, controller={"law": law})
    run = vc.simulate(s)
    sig, time = run.signals, run.time
    xi_true = s.camera.xi
    keys = {"k1": s.controller.k1, "k0": s.controller.k0}
    if law == "algebraic-pi":
        obj = vc.PILaw(*keys.values(), T, latency_frames=2)
    else:
        obj = vc.realtime.for_law(law, T, scenario=s, **keys)
        assert obj.inputs[-1] == "vel"
    for k in range(time.size):
        xm = complex(sig["xm[0]"][k], sig["xm[1]"][k]) if sig["frame[0]"][k] else None
        args = [complex(sig["xsd[0]"][k], sig["xsd[1]"][k])]
        args.append(complex(sig["dxsd[0]"][k], sig["dxsd[1]"][k]))
        if law == "algebraic-pi":
            args.append(complex(sig["xi[0]"][k], sig["xi[1]"][k]))
        u = obj.update(time[k], xm, *args, complex(sig["vel[0]"][k], sig["vel[1]"][k]))
        assert abs(u - complex(sig["u[0]"][k], sig["u[1]"][k])) <= 1e-12 * (1 + abs(u))
    assert np.isclose(xi_true, complex(sig["xi[0]"][-1], sig["xi[1]"][-1]), rtol=1e-10)


def test_the_per_frame_law_takes_the_position_and_refuses_what_it_cannot_use():
    w = 0.1 + 0.2j
    by_vel = vc.PILaw(10.0, 25.0, T, latency_frames=1)
    by_pos = vc.PILaw(10.0, 25.0, T, latency_frames=1)
    xsd, xi = 100 + 50j, -400 + 0j
    for k in range(5):
        wk = w + 0.001 * k * (1 + 1j)
        v = 0j if k == 0 else 0.001 * (1 + 1j) / T
        a = by_vel.update(k * T, 101 + 50j, xsd, 0j, xi, v)
        b = by_pos.update(k * T, 101 + 50j, xsd, 0j, xi, position=wk)
        assert abs(a - b) <= 1e-12
    with pytest.raises(
        TypeError, match=r"^vel: expected the end point's velocity now .* got None$"
    ):
        by_vel.update(1.0, 101 + 50j, xsd, 0j, xi)
    with pytest.raises(TypeError, match=r"^vel: a law without latency_frames predicts nothing"):
        vc.PILaw(10.0, 25.0, T).update(0.0, 101 + 50j, xsd, 0j, xi, 0j)
    with pytest.raises(ValueError, match=r"^latency_frames: expected a number of frames >= 0"):
        vc.PILaw(10.0, 25.0, T, latency_frames=-1)
    # Both the velocity and the position, or a zero xi: refused, the law as it was.
    before = by_pos.command
    for args, named in (((v,), {"position": w}), ((), {"vel": v, "position": w})):
        with pytest.raises(TypeError, match=r"^vel: give the velocity or position=, not both$"):
            by_pos.update(9.0, 101 + 50j, xsd, 0j, xi, *args, **named)
    for zero in (0j, (0.0, 0.0), 0.0):
        with pytest.raises(ValueError, match=r"^xi: must be non-zero \(the law divides by it\)"):
            by_vel.update(9.0, 101 + 50j, xsd, 0j, zero, v)
    assert by_pos.command == before and by_pos.frames == 5 == by_vel.frames
