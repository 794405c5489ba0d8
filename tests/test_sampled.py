"""Sampled loops: a camera with frames, latency, noise, rounding, lost frames and jumps.

Held against mathematics: the discrete identifier is exact to rounding under a
held velocity (with lost frames too), the PI law's error obeys its linear
recurrence, and the back ends, which iterate the same frame maps, agree.
"""

from __future__ import annotations

import copy
import csv
import json
import math
import pickle
import time
from pathlib import Path

import casadi as ca
import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl as vc
from visctrl.errors import ScenarioError
from visctrl.loops import frame_substeps, sampled_estimator
from visctrl.run.batch import compiled_for, run_batch
from visctrl.run.metrics import tracking_error, xi_error
from visctrl.sampled.camera import camera_inputs, sampled_camera
from visctrl.sampled.held import discretise
from visctrl.scenario.camera import CameraSpec
from visctrl.scenario.sections import BACKENDS

PAPER_ARM = "[arm]\nlink_lengths = [0.3, 0.21]\n"

# Gains slow enough for 30 Hz with two frames of latency (T K1 = 0.1).
SLOW = {"k1": (3.0, 3.0), "k0": (2.0, 2.0)}


def _sampled(duration, **camera):
    return vc.Scenario.paper().replace(
        camera=camera, simulation={"duration": duration}, controller=SLOW
    )


def _frames(s) -> tuple[int, int]:
    """``(active, moved)``: the frames at which the estimate may replace the prior.

    ``active``: the first frame delivered at or after ``t0 + delta`` (its
    measurement ``L`` frames old).  ``moved``: with ``L`` frames of latency the
    first frame arrives at frame ``L``, the law first moves the arm over the
    next frame, and that interval is delivered at frame ``2 L + 1``; before it
    the velocity is zero and the estimate has nothing to divide by.
    """
    T, L = s.camera.frame_period, s.camera.latency_frames
    return math.ceil((s.identifier.t0 + s.identifier.delta) / T - 1e-9) + L, 2 * L + 1


@pytest.mark.parametrize("form", ["paper", "double-integral"])
@pytest.mark.parametrize("rate", [30.0, 60.0, 500.0, 1000.0])
@pytest.mark.parametrize("latency", [0, 1, 2])
def test_discrete_identifier_is_exact(form, rate, latency):
    frames = 12 if rate < 100 else 40
    s = _sampled(frames / rate, frame_rate=rate, latency_frames=latency)
    s = s.replace(identifier={"form": form})
    r = vc.simulate(s)
    err = xi_error(r.signals, s.camera.xi)
    active, moved = _frames(s)
    assert err[0] > 0.1  # the prior, far from the truth
    assert err[active + 2 :].max() <= 1e-12  # from the second frame after t0 + delta
    assert err[max(active, moved) :].max() <= 1e-12  # indeed from the first it can be


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_lost_frames_are_bridged_exactly(form):
    s = _sampled(0.5, frame_rate=200.0, latency_frames=1, drop_rate=0.3, seed=3)
    s = s.replace(identifier={"form": form})
    r = vc.simulate(s, backend="compiled")
    lost = r.signals["frame[0]"] < 0.5
    assert lost[5:].sum() > 20  # many frames lost after the start
    assert np.isnan(r.signals["xm[0]"][lost]).all()
    err = xi_error(r.signals, s.camera.xi)
    assert err[10:].max() <= 1e-12


def test_pi_error_obeys_its_discrete_recurrence():
    # With the exact estimate: e[k+1] = e[k] - T (K1 e[k] + K0 I[k]), I[k+1] = I[k] + T e[k].
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 100.0}, simulation={"duration": 1.0, "backend": "compiled"}
    )
    r = vc.simulate(s)
    T = s.camera.frame_period
    k1, k0 = np.array(s.controller.k1)[:, None], np.array(s.controller.k0)[:, None]
    sig, st = r.signals, r.states
    e = np.vstack([sig["xs[0]"] - sig["xsd[0]"], sig["xs[1]"] - sig["xsd[1]"]])
    integral = np.vstack([st["controller_int_err_0"], st["controller_int_err_1"]])
    k = 2  # the estimate is exact from frame 1 on
    pred = e[:, k:-1] - T * (k1 * e[:, k:-1] + k0 * integral[:, k:-1])
    assert np.abs(e[:, k:]).max() > 10
    assert_allclose(e[:, k + 1 :], pred, rtol=0, atol=1e-8)
    assert_allclose(integral[:, k + 1 :], integral[:, k:-1] + T * e[:, k:-1], rtol=0, atol=1e-12)


def test_kilohertz_loop_tracks_like_the_continuous_one():
    s = vc.Scenario.paper().replace(simulation={"duration": 2.0, "backend": "compiled"})
    cont = vc.simulate(s)
    samp = vc.simulate(s.replace(camera={"frame_rate": 1000.0}))
    assert_allclose(samp.time, cont.time, rtol=0, atol=1e-12)
    ec, ed = tracking_error(cont.signals), tracking_error(samp.signals)
    assert np.abs(ed - ec).max() <= 0.01 * ec.max()
    assert samp.metrics["ise"] == pytest.approx(cont.metrics["ise"], rel=0.01)
    assert ed[-1] < 0.1  # and it converges, like the continuous loop


def test_back_ends_agree_on_a_noisy_sampled_run():
    s = _sampled(
        0.3,
        frame_rate=200.0,
        latency_frames=1,
        noise_px=0.5,
        quantize=True,
        drop_rate=0.1,
        seed=5,
    )
    ref = vc.simulate(s)
    assert np.ptp(ref.signals["xm[0]"][np.isfinite(ref.signals["xm[0]"])] % 1.0) == 0.0
    for backend in ("fused", "compiled"):
        other = vc.simulate(s, backend=backend)
        for key, value in ref.signals.items():
            assert_allclose(other.signals[key], value, rtol=0, atol=1e-9, err_msg=key)


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_a_singular_crossing_between_frames_stops_every_back_end(model):
    # A small circle across the base: the way there passes the inner rim, and
    # det J changes sign between two frames where no frame is near singular.
    s = vc.Scenario.paper(model).replace(
        simulation={"duration": 0.2},
        reference={"center": (-0.05, -0.35), "radius": 0.02},
        camera={"frame_rate": 60.0},
    )
    told = {}
    for backend in BACKENDS:
        with pytest.raises(vc.SimulationError, match="crossed a singular configuration") as err:
            vc.simulate(s, backend=backend)
        told[backend] = (str(err.value), err.value.partial.time[-1])
    assert len(set(told.values())) == 1, told
    msg, last = told["control"]
    t0 = float(msg.split("between t = ")[1].split(" ")[0])
    assert last == pytest.approx(t0 - 1 / 60.0, abs=1e-4)  # the run kept up to the frames before


def test_camera_delivers_late_noisy_frames():
    s = _sampled(0.1, frame_rate=100.0, latency_frames=2, noise_px=0.3, seed=1)
    r = vc.simulate(s)
    W = camera_inputs(s.camera, r.time.size)
    xs, xm = r.signals["xs[0]"], r.signals["xm[0]"]
    assert np.isnan(xm[:2]).all()  # nothing has arrived yet
    assert_allclose(xm[2:], xs[:-2] + W[0, :-2], rtol=0, atol=1e-9)
    assert r.metrics["frames_rejected"] == 0


def test_drops_and_a_nan_frame_are_counted():
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 1000.0, "drop_rate": 0.1, "seed": 2},
        simulation={"duration": 6.0, "backend": "compiled"},
    )
    noise = np.zeros(s.simulation.time.size)
    noise[400] = np.nan  # a frame whose detection failed
    r = vc.simulate(s, inputs={"noise[0]": noise})
    drops = camera_inputs(s.camera, noise.size)[2]
    assert r.metrics["frames"] == noise.size
    assert r.metrics["frames_dropped"] == int(drops.sum()) > 500
    assert r.metrics["frames_rejected"] == (0 if drops[400] else 1)
    # The run goes on: the estimate stays exact across the gaps, and the loop
    # converges (to a floor of a lost frame's drift, not to rounding).
    assert r.time[-1] == s.simulation.duration
    assert xi_error(r.signals, s.camera.xi)[5:].max() <= 1e-12
    assert r.metrics["err_final"] < 0.01
    assert r.states["identifier_skipped"][-1] == int(drops.sum()) + r.metrics["frames_rejected"]


@pytest.mark.parametrize("reset", ["residual", "never"])
def test_camera_jump_recovers_with_residual_reset(reset):
    s = vc.load_scenario("examples/camera_jump.toml")
    s = s.replace(identifier={"reset": reset}, simulation={"duration": 4.0, "backend": "compiled"})
    try:
        r = vc.simulate(s)
    except vc.SimulationError as err:  # without a reset the loop may not survive
        assert reset == "never"
        r = err.partial
    e, t = tracking_error(r.signals), r.time
    new = s.camera.segments()[1][1].xi
    back = (t >= 3.5) & (t <= t[-1])
    rel = abs(complex(r.signals["xi[0]"][-1], r.signals["xi[1]"][-1]) / new - 1)
    assert e[(t > 3.0) & (t < 3.01)].max() > 50  # the jump moved the image
    if reset == "residual":
        assert r.metrics["identifier_resets"] >= 1
        assert e[back].max() < 1.0
        assert rel < 0.01
    else:
        assert t[-1] < 3.5 or e[back].max() >= 1.0 or rel >= 0.01


def test_periodic_reset_restarts_every_window():
    s = _sampled(1.0, frame_rate=1000.0).replace(
        identifier={"reset": "periodic", "reset_window": 0.1}, controller={"k1": (10.0, 10.0)}
    )
    r = vc.simulate(s, backend="compiled")
    assert r.metrics["identifier_resets"] == 9
    assert_allclose(np.unique(r.states["identifier_tw"]), np.arange(10) * 0.1, atol=1e-12)
    assert xi_error(r.signals, s.camera.xi)[5:].max() <= 1e-12  # held, then exact again


def test_sampled_loops_are_python_control_systems():
    s = _sampled(0.05, frame_rate=100.0)
    loop = vc.kinematic_loop(s)
    assert loop.dt == 0.01 and loop.input_labels == ["noise[0]", "noise[1]", "drop[0]"]
    T = s.simulation.time
    x0 = vc.initial_state(loop)
    base = ct.input_output_response(loop, T, 0, x0)
    again = ct.input_output_response(copy.deepcopy(loop), T, 0, x0)
    assert_allclose(again.outputs, base.outputs, rtol=0, atol=0)
    faster = ct.input_output_response(loop, T, 0, x0, params={"k1_0": 6.0})
    assert not np.allclose(faster.outputs, base.outputs)
    with pytest.raises(ValueError, match="k1_O"):
        ct.input_output_response(loop, T, 0, x0, params={"k1_O": 6.0})
    cam = pickle.loads(pickle.dumps(sampled_camera(s.camera)))
    assert cam.dt == 0.01 and cam.output_labels[-1] == "frame[0]"


def test_estimators_on_a_sampled_camera():
    for form in ("gradient", "rls"):
        s = _sampled(0.5, frame_rate=200.0, latency_frames=1, noise_px=0.2)
        s = s.replace(identifier={"form": form})
        est = sampled_estimator(s)
        assert est.dt == s.camera.frame_period
        assert "frame[0]" in est.input_labels
        r = vc.simulate(s, backend="compiled")
        assert np.isfinite(r.signals["xi[0]"]).all()
        assert_allclose(vc.simulate(s).signals["xi[0]"], r.signals["xi[0]"], rtol=0, atol=1e-9)


def test_discretise_holds_over_a_lost_frame():
    from visctrl.blocks.controllers import pi_controller

    b = discretise(vc.block_of(pi_controller()), 0.01, rename={"xs": "xm"}, measured="xm")
    f = b.dynamics_function
    x = np.array([1.0, 2.0, 0.3, -0.4])  # integral, then the held command
    u = np.array([5.0, 6.0, 0.0, 0.0, 0.0, 0.0, -400.0, 0.0, 0.0])  # frame[0] = 0: lost
    assert_allclose(np.array(f(0.0, 0.0, x, u, b.p_values)[0]).ravel(), x)
    assert_allclose(np.array(b.output_function(0.0, 0.0, x, u, b.p_values)).ravel(), x[2:])
    u[-1] = 1.0  # arrived: the integral takes T e
    xn = np.array(f(0.0, 0.0, x, u, b.p_values)[0]).ravel()
    assert_allclose(xn[:2], x[:2] + 0.01 * u[:2], rtol=1e-12)


def test_a_misspelt_or_missing_input_is_refused_naming_the_key():
    # A misspelt rename would leave the law reading the true xs, wired without a word.
    pi = vc.pi_controller()
    with pytest.raises(ValueError, match=r"^rename: 'xz' is not an input of 'controller' \(xs,"):
        discretise(pi, 0.01, rename={"xz": "xm"}, measured="xm")
    with pytest.raises(ValueError, match=r"^measured: 'xs' is not an input of 'controller' aft"):
        discretise(pi, 0.01, rename={"xs": "xm"}, measured="xs")
    with pytest.raises(ValueError, match=r"^delay: 'q' is not an input of 'controller'"):
        discretise(pi, 0.01, delay={"q": 1})
    with pytest.raises(TypeError, match=r"^rename: expected a dict"):
        discretise(pi, 0.01, rename=["xs"])
    # A sampled block's dx is its next state, no derivative to hold over a frame.
    with pytest.raises(ValueError, match=r"^block: 'controller' is sampled already \(every 0.01"):
        discretise(discretise(pi, 0.01), 0.02)
    made = discretise(pi, 0.01, rename={"xs": "xm"}, measured="xm", delay={"xm": 1})
    assert made.input_labels[0] == "xm[0]" and made.input_labels[-1] == "frame[0]"


def test_the_sampled_factories_name_what_they_cannot_build_from():
    arm = vc.ArmSpec()
    three = vc.ArmSpec(link_lengths=(0.3, 0.2, 0.1), q0=(2.0, -1.5, 0.5))
    cases = [
        (lambda: vc.sampled_plant(vc.kinematic_arm(arm), three, 0.01), ValueError,
         r"^plant: 'arm' is not an arm of 3 joints: it puts out no q\[2\]"),
        (lambda: vc.sampled_plant(vc.kinematic_arm(arm), None, 0.01), TypeError,
         r"^arm: expected a visctrl.ArmSpec"),
        (lambda: vc.sampled_reference(vc.kinematic_arm(arm), 0.01), ValueError,
         r"^sys: 'arm' is not a reference: it puts out no xsd\[0\]"),
        (lambda: vc.sampled_identifier(vc.IdentifierSpec(), vc.CameraSpec()), ValueError,
         r"^camera: a sampled identifier needs the camera's frame_rate"),
        (lambda: vc.sampled_identifier(vc.IdentifierSpec(), None), TypeError,
         r"^camera: expected a visctrl.CameraSpec"),
        (lambda: vc.sampled_identifier(None, vc.CameraSpec(frame_rate=100.0)), TypeError,
         r"^spec: expected a visctrl.IdentifierSpec"),
        (lambda: vc.sampled_identifier(
            vc.IdentifierSpec(), vc.CameraSpec(frame_rate=100.0), z_ref=[1.0]), TypeError,
         r"^z_ref: expected a pair of finite numbers \(px\), got \[1.0\]"),
    ]  # fmt: skip
    for make, error, match in cases:
        with pytest.raises(error, match=match):
            make()


def test_frame_substeps_follow_the_arm():
    kin = vc.Scenario.paper().replace(camera={"frame_rate": 30.0})
    dyn = vc.Scenario.paper("dynamic").replace(camera={"frame_rate": 30.0})
    assert frame_substeps(kin) == math.ceil(1 / 30 / 1e-3)
    assert frame_substeps(dyn) >= frame_substeps(kin)
    given = kin.replace(simulation={"substeps": 7})
    assert frame_substeps(given) == 7


@pytest.mark.parametrize("substeps", [1, 7, 40])
def test_a_frames_sub_step_loop_is_casadis_rk4_integrator(substeps):
    # A forced pendulum whose law switches at ts = 0.05 s: the frame map, a
    # loop over sub-steps, against CasADi's own RK4 integrator over the frame.
    t, ts, x, u, p = vc.blocks.block.symbols(2, 1, 1)
    force = ca.if_else(ts < 0.05, ca.cos(40 * t), 2 * ca.sin(25 * t)) + u
    dx = ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - 0.3 * x[1] + force)
    block = vc.Block(
        "pendulum", t=t, ts=ts, x=x, u=u, p=p, y=x, dx=dx, inputs=["u[0]"],
        outputs=["q[0]", "q[1]"], states=["q0", "q1"], params=["g"], p_values=[9.81],
        x0=[0.3, 0.0],
    )  # fmt: skip
    dt, tk = 0.02, 0.04
    b = discretise(block, dt, substeps=substeps)
    tau, xv, uv = ca.SX.sym("tau"), ca.SX.sym("xv", 2), ca.SX.sym("uv")
    ode = ca.substitute(dx, ca.vertcat(t, ts, x, u), ca.vertcat(tk + tau, tk, xv, uv))
    rk = ca.integrator(
        "rk", "rk", {"x": xv, "p": ca.vertcat(uv, p), "t": tau, "ode": ode}, 0.0, dt,
        {"number_of_finite_elements": substeps},
    )  # fmt: skip
    rng = np.random.default_rng(substeps)
    for _ in range(5):
        x0, u0 = rng.normal(size=2), rng.normal()
        got = np.array(b.dynamics_function(tk, tk, x0, [u0], [9.81])[0]).ravel()
        want = np.array(rk(x0=x0, p=[u0, 9.81])["xf"]).ravel()
        assert_allclose(got, want, rtol=1e-14, atol=1e-15)
        assert np.abs(got - x0).max() > 1e-3  # the frame moved it


def test_dynamic_sampled_loop_agrees_between_back_ends():
    s = vc.Scenario.paper("dynamic").replace(
        camera={"frame_rate": 500.0, "noise_px": 0.2, "seed": 4},
        simulation={"duration": 0.2},
    )
    a, b = vc.simulate(s), vc.simulate(s, backend="compiled")
    for key in ("xs[0]", "tau[0]", "xi[1]"):
        assert_allclose(b.signals[key], a.signals[key], rtol=1e-12, atol=1e-9, err_msg=key)


@pytest.mark.parametrize(
    ("camera", "identifier", "match"),
    [
        ({"noise_px": 0.5}, {}, "camera.noise_px: needs camera.frame_rate"),
        ({"frame_rate": 100.0, "latency_frames": -1}, {}, "camera.latency_frames"),
        ({"frame_rate": 100.0, "drop_rate": 1.0}, {}, "camera.drop_rate"),
        ({"frame_rate": 100.0, "quantize": "yes"}, {}, "camera.quantize"),
        ({"frame_rate": 0.0}, {}, "camera.frame_rate"),
        ({"frame_rate": 7.7}, {}, "camera.frame_rate: simulation.duration"),
        ({"jump": [{"at": 9.0, "theta_deg": 1.0}]}, {}, "camera.jump.at"),
        ({"jump": [{"at": 1.0}]}, {}, "camera.jump: the jump at 1 s changes nothing"),
        ({"jump": [{"at": 1.0, "tilt": 1.0}]}, {}, r"camera.jump\[0\].tilt: unknown key"),
        ({"jump": [{"at": 1.0, "depth": 0.001}]}, {}, "camera.jump .at 1 s.: camera.depth"),
        ({}, {"reset": "periodic"}, "identifier.reset: needs camera.frame_rate"),
        ({"frame_rate": 100.0}, {"reset": "sometimes"}, "identifier.reset: unknown value"),
        ({"frame_rate": 100.0}, {"reset": "residual", "form": "rls"}, "identifier.reset"),
        ({"frame_rate": 100.0}, {"reset_threshold": -1.0}, "identifier.reset_threshold"),
        (
            {"frame_rate": 1000.0},
            {"reset": "periodic", "reset_window": 0.002},
            "identifier.reset_window: 0.002 s leaves a window no time",
        ),
        ({"frame_rate": 1.0, "latency_frames": 6}, {}, "camera.latency_frames: 6 frames"),
    ],
)
def test_bad_sampled_keys_name_the_key(camera, identifier, match):
    with pytest.raises(ScenarioError, match=match):
        vc.Scenario.paper().replace(camera=camera, identifier=identifier)


def test_sampled_step_is_the_frame_period():
    data = {"camera": {"frame_rate": 100.0}, "simulation": {"dt": 0.002}}
    with pytest.raises(ScenarioError, match="simulation.dt: a sampled loop"):
        vc.Scenario.from_dict(data)
    data["simulation"]["dt"] = 0.01
    assert vc.Scenario.from_dict(data).simulation.dt == 0.01
    s = vc.Scenario.paper().replace(camera={"frame_rate": 100.0})
    assert s.simulation.dt == 0.01
    assert s.replace(camera={"frame_rate": 50.0}).simulation.dt == 0.02
    assert CameraSpec(frame_rate=100.0).frame_period == 0.01


def _sampled_file(tmp_path, duration=0.2):
    text = Path("examples/real_camera.toml").read_text()
    text += f"\n[simulation]\nduration = {duration}\n"
    path = tmp_path / "real.toml"
    path.write_text(text)
    return path


def test_command_line_takes_sampled_scenarios(tmp_path):
    from visctrl.cli.app import main

    f = _sampled_file(tmp_path)
    out = tmp_path / "sim"
    assert main(["simulate", str(f), "--out", str(out), "--no-figures"]) == 0
    with open(out / "signals.csv") as fh:
        header = next(csv.reader(fh))
    assert {"xs[0]", "xm[0]", "frame[0]"} <= set(header)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["frames"] == 201 and metrics["frames_dropped"] >= 0
    sweep = tmp_path / "sweep"
    assert main(["sweep", str(f), "--theta", "0:90:45", "--out", str(sweep), "--no-figures"]) == 0
    rows = list(csv.DictReader(open(sweep / "runs.csv")))
    assert len(rows) == 3 and all(r["error"] == "" for r in rows)
    # Each row's frames, as the scenario at that angle simulated alone.
    for row in rows:
        at = vc.load_scenario(f).replace(camera={"theta_deg": float(row["theta_deg"])})
        alone = vc.simulate(at, backend="compiled").metrics
        assert alone["frames_dropped"] > 0
        for key in ("frames_dropped", "frames_rejected"):
            assert int(row[key]) == alone[key]
    comp = tmp_path / "compare"
    assert main(["compare", str(f), "--out", str(comp), "--no-figures"]) == 0
    table = list(csv.DictReader(open(comp / "comparison.csv")))
    # Every combination compare makes of the registry's laws and estimators
    # (the algebraic PI law with each estimator among them), none failed.
    from visctrl.studies.compare import combinations

    assert len(table) == len(combinations(vc.load_scenario(f)))
    assert sum(r["combination"].startswith("algebraic-pi + ") for r in table) >= 5
    assert all(r["failed"] == "" and r["err_final"] for r in table)


def test_a_nan_frame_runs_alike_on_every_back_end():
    s = _sampled(0.2, frame_rate=100.0)
    noise = np.zeros(s.simulation.time.size)
    noise[5] = np.nan
    runs = [vc.simulate(s, backend=b, inputs={"noise[0]": noise}) for b in BACKENDS]
    for r in runs:
        assert r.metrics["frames_rejected"] == 1 and r.metrics["frames_dropped"] == 0
        assert np.isnan(r.signals["xm[0]"][5]) and np.isfinite(r.signals["xm[0]"][6])
        assert_allclose(r.signals["xs[0]"], runs[0].signals["xs[0]"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_residual_reset_does_not_fire_on_noise(form):
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 1000.0, "noise_px": 0.5, "seed": 3},
        identifier={"form": form, "reset": "residual"},
        simulation={"duration": 3.0, "backend": "compiled"},
    )
    assert vc.simulate(s).metrics["identifier_resets"] == 0


def test_residual_reset_holds_the_estimate_from_before_the_jump():
    s = vc.load_scenario("examples/camera_jump.toml").replace(
        camera={"jump": [{"at": 0.25, "theta_deg": 45.0}]},
        simulation={"duration": 0.3, "backend": "compiled"},
    )
    r = vc.simulate(s)
    t, xi = r.time, r.signals["xi[0]"] + 1j * r.signals["xi[1]"]
    old, new = s.camera.xi, s.camera.segments()[1][1].xi
    assert r.metrics["identifier_resets"] == 1
    fresh = np.flatnonzero(np.abs(xi / new - 1) < 1e-10)
    fresh = fresh[t[fresh] >= 0.25][0]
    # From the jump until the new window gives the new camera: the old one, exactly.
    assert np.abs(xi[(t >= 0.25) & (t < t[fresh])] / old - 1).max() < 1e-10
    assert t[fresh] - 0.25 < 0.01


def test_sampled_compiled_run_takes_the_arms_substeps():
    s = _sampled(0.1, frame_rate=100.0).replace(simulation={"substeps": 20})
    a, b = vc.simulate(s), vc.simulate(s, backend="compiled")
    assert frame_substeps(s) == 20
    assert_allclose(b.signals["xs[0]"], a.signals["xs[0]"], rtol=0, atol=1e-9)


def test_compare_takes_a_sampled_scenario_with_resets():
    from visctrl.studies.compare import combinations

    s = _sampled(0.1, frame_rate=200.0).replace(identifier={"reset": "periodic"})
    combos = combinations(s)
    assert all(isinstance(c.scenario, vc.Scenario) for c in combos)
    resets = {c.estimator: c.scenario.identifier.reset for c in combos if c.estimator}
    assert resets["paper"] == "periodic" and resets["rls"] == "never"


def test_from_dict_of_to_dict_round_trips_a_sampled_scenario():
    s = vc.load_scenario("examples/camera_jump.toml")
    assert vc.Scenario.from_dict(s.to_dict()) == s


def test_a_batch_counts_frames_as_each_run_does():
    # Lost frames from each run's own seed and rate, a frame of latency, and
    # each run's own reset window, over more frames than one of the compiled
    # loop's chunks: the batch's frame metrics are those of each scenario
    # simulated alone.
    base = _sampled(3.0, frame_rate=200.0, latency_frames=1).replace(
        identifier={"reset": "periodic"}
    )
    cases = [
        base.replace(camera={"seed": seed, "drop_rate": rate}, identifier={"reset_window": w})
        for seed, rate, w in ((1, 0.1, 0.1), (2, 0.2, 0.25), (3, 0.3, 0.4))
    ]
    assert base.simulation.time.size > 512
    runs = run_batch(compiled_for(cases[0]), cases, chunk=len(cases))
    keys = ("frames", "frames_dropped", "frames_rejected", "identifier_resets")
    seen = []
    for run, s in zip(runs, cases, strict=True):
        alone = vc.simulate(s, backend="compiled").metrics
        assert {k: run.metrics[k] for k in keys} == {k: alone[k] for k in keys}
        seen.append((alone["frames_dropped"], alone["identifier_resets"]))
    assert len({d for d, _ in seen}) == 3 and len({r for _, r in seen}) == 3


def test_a_batchs_frame_counts_add_up_over_its_sink_calls():
    # Frames refused (arrived, frame[0] low) and the resets at the end, fed in
    # two calls as the compiled loop feeds them: as frame_metrics counts the
    # whole run.
    from visctrl.run.batch import _FrameCounts
    from visctrl.run.simulation import frame_metrics

    base = _sampled(0.3, frame_rate=200.0, latency_frames=2, drop_rate=0.3).replace(
        identifier={"reset": "periodic", "reset_window": 0.1}
    )
    cases = [base.replace(camera={"seed": seed}) for seed in (1, 2)]
    comp = compiled_for(base)
    t = base.simulation.time
    W = np.stack([camera_inputs(c.camera, t.size) for c in cases], 1)
    rng = np.random.default_rng(0)
    Y = np.zeros((len(comp.output_labels), 2, t.size))
    row = comp.output_labels.index("frame[0]")
    Y[row] = rng.random((2, t.size)) < 0.7
    X = np.zeros((len(comp.state_labels), 2, t.size))
    resets = comp.state_labels.index("identifier_resets")
    X[resets] = np.cumsum(rng.random((2, t.size)) < 0.05, axis=1)
    counts = _FrameCounts(comp, [(i, c, None, None) for i, c in enumerate(cases)], W)
    for index in np.array_split(np.arange(t.size), [25]):
        counts.update(index, Y[:, :, index], X[:, :, index])
    for r, c in enumerate(cases):
        signals, states = {"frame[0]": Y[row, r]}, {"identifier_resets": X[resets, r]}
        want = frame_metrics(t, signals, states, W[:, r], c)
        assert counts.metrics(r) == want
        assert want["frames_rejected"] > 5 and want["identifier_resets"] > 0


def test_a_drop_input_other_than_a_frames_state_is_refused():
    s = vc.load_scenario("examples/real_camera.toml").replace(simulation={"duration": 0.01})
    n = s.simulation.time.size
    for bad in (0.5, 3.0):
        with pytest.raises(ValueError, match=rf"^inputs: 'drop\[0\]' is 0 .* got {bad:g}$"):
            vc.simulate(s, inputs={"drop[0]": np.full(n, bad)})


# ----------------------------------------------------------------------------- bounds
def _refused_at_once(make, match: str) -> str:
    start = time.perf_counter()
    with pytest.raises(ScenarioError, match=match) as err:
        make()
    assert time.perf_counter() - start < 5.0  # a guard: the count comes before the work
    assert "\n" not in str(err.value)
    return str(err.value)


@pytest.mark.parametrize(("rate", "frames"), [(1e-3, 2), (1e-6, 2), (1e-300, 0.5)])
def test_a_frame_too_long_is_refused_before_its_map_is_built(monkeypatch, rate, frames):
    # Each RK4 sub-step is unrolled into the frame's map: a 1000 s frame in
    # 1 ms sub-steps is a million of them, which no memory holds.
    from visctrl.sampled import held as sd

    monkeypatch.setattr(sd, "_held_integrator", _forbidden)
    change = {"camera": {"frame_rate": rate}, "simulation": {"duration": frames / rate}}
    if frames < 1:
        change.pop("simulation")  # the default 6 s
    many = r"\d+ RK4 sub-steps a frame, more than 1000 .*limits\.max_frame_substeps"
    match = rf"^camera\.frame_rate: ({many}|a frame of 1e\+300 s is longer than the run)"
    _refused_at_once(lambda: vc.Scenario.paper().replace(**change), match)


def test_a_long_sampled_run_counts_its_frames_not_steps_of_a_step_it_does_not_use(tmp_path):
    # 3000 s at 30 Hz: 90,000 frames, where 1 ms steps would be 3e6.
    s = vc.Scenario.paper().replace(camera={"frame_rate": 30.0}, simulation={"duration": 3000.0})
    assert s.simulation.dt == 1 / 30.0 and s.simulation.time.size == 90_001
    path = tmp_path / "long.toml"
    path.write_text(PAPER_ARM + "[simulation]\nduration = 3000.0\n[camera]\nframe_rate = 30.0\n")
    assert vc.load_scenario(path).simulation.dt == 1 / 30.0
    assert vc.Scenario.from_dict(vc.Scenario.paper().to_dict()).simulation.dt == 0.001


def test_too_many_frames_to_count_are_refused():
    # duration / dt is 1e5 output steps, but 1e309 frames: beyond any float.
    sim = {"duration": 1e300, "dt": 1e295}
    match = r"^camera\.frame_rate: too many frames, more than 2000000 .*limits\.max_steps"
    _refused_at_once(
        lambda: vc.Scenario.paper().replace(camera={"frame_rate": 1e9}, simulation=sim), match
    )


def test_explicit_sub_steps_of_a_frame_are_bounded():
    change = {"camera": {"frame_rate": 100.0}, "simulation": {"substeps": 5000}}
    match = r"^simulation\.substeps: 5000 RK4 sub-steps a frame, more than 1000"
    _refused_at_once(lambda: vc.Scenario.paper().replace(**change), match)
    change["simulation"]["substeps"] = 1000
    assert vc.Scenario.paper().replace(**change).simulation.substeps == 1000


def test_sub_steps_in_all_are_bounded():
    # 1 s frames at 1 ms sub-steps over 2e5 s: 2e8 RK4 steps in all.
    change = {
        "camera": {"frame_rate": 1.0},
        "simulation": {"duration": 2e5, "dt": 1.0},
        "reference": {"shape": "point"},
    }
    match = r"^camera\.frame_rate: 200000000 RK4 steps in all, more than 100000000 \(200000 frames"
    _refused_at_once(lambda: vc.Scenario.paper().replace(**change), match)


def test_a_windowed_identifier_needs_no_sub_steps_of_its_own():
    # With the arm's sub-steps given, only an estimator integrated over the
    # frame takes the 1 ms ones.
    change = {"camera": {"frame_rate": 0.5}, "simulation": {"duration": 20.0, "substeps": 10}}
    change["reference"] = {"shape": "point"}
    assert vc.Scenario.paper().replace(**change).camera.frame_period == 2.0
    change["identifier"] = {"form": "rls"}
    match = r"^camera\.frame_rate: 2000 RK4 sub-steps a frame, more than 1000 \(a frame of 2 s"
    _refused_at_once(lambda: vc.Scenario.paper().replace(**change), match)


def test_a_stiff_arm_needs_too_many_sub_steps_a_frame():
    s = vc.Scenario.paper("dynamic").replace(
        camera={"frame_rate": 2.0}, robot={"kp": (2e8, 5e7)}, reference={"shape": "point"}
    )
    match = (
        r"^camera\.frame_rate: \d+ RK4 sub-steps a frame, more than 1000 \(the arm's fastest mode"
    )
    _refused_at_once(lambda: frame_substeps(s), match)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        (
            {"substeps": 10**6},
            ScenarioError,
            r"^substeps: 1000000 RK4 sub-steps a frame, more than",
        ),
        ({"substeps": 0}, ValueError, r"^substeps: expected a whole number >= 1"),
        ({"substeps": 2.5}, TypeError, r"^substeps: expected a whole number >= 1"),
        ({"substeps": True}, TypeError, r"^substeps: expected a whole number >= 1"),
        ({"dt": math.nan}, ValueError, r"^dt: the frame period must be a finite number > 0"),
        ({"dt": "10 ms"}, TypeError, r"^dt: expected a number of seconds"),
    ],
)
def test_discretise_checks_its_frame_before_building_it(monkeypatch, kwargs, error, match):
    from visctrl.blocks.block import block_of
    from visctrl.blocks.estimators import gradient_estimator
    from visctrl.sampled import held as sd

    block = block_of(gradient_estimator())
    monkeypatch.setattr(sd, "_held_integrator", _forbidden)
    with pytest.raises(error, match=match):
        discretise(block, **{"dt": 0.01, **kwargs})


def _forbidden(*args, **kwargs):
    raise AssertionError("the frame map was built before its size was checked")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: vc.kinematic_arm(), r"^block: 'arm' is an arm .*visctrl\.sampled_plant"),
        (
            lambda: vc.reference(),
            r"^block: 'reference' is a reference .*visctrl\.sampled_reference",
        ),
    ],
)
def test_discretise_points_an_arm_or_a_reference_to_its_own_frame_map(make, match):
    # Held over a frame, an arm's vel = J(q) u passes the command straight back
    # (an algebraic loop through the identifier), and a reference's dxsd is
    # not the mean rate the sampled law is exact with.
    with pytest.raises(ValueError, match=match):
        vc.discretise(make(), 0.01)
    # A block of one's own that puts out a velocity (a filter) is neither.
    t, ts, x, u, p = vc.blocks.block.symbols(2, 2, 0)
    filt = vc.Block(
        "velfilter", t=t, ts=ts, x=x, u=u, p=p, y=x, dx=20 * (u - x),
        inputs=["q[0]", "q[1]"], outputs=["vel[0]", "vel[1]"], states=["v0", "v1"], x0=[0.0, 0.0],
    )  # fmt: skip
    assert vc.discretise(filt, 0.01).outputs == ("vel[0]", "vel[1]")
    arm = vc.sampled_plant(vc.kinematic_arm(), vc.ArmSpec(), 0.01, substeps=2)
    ref = vc.sampled_reference(vc.reference(), 0.01)
    assert arm.dt == ref.dt == 0.01
    # The arm's vel is its end point's displacement over the frame, per second.
    fk = vc.kinematics_functions(vc.ArmSpec().link_lengths)
    x0 = vc.initial_state(arm)
    u = np.array([0.05, -0.02])
    x1 = arm.dynamics(0.0, x0, u)
    moved = (fk.position(x1[:2]) - fk.position(x0[:2])) / 0.01
    assert_allclose(arm.output(0.01, x1, u)[2:4], np.ravel(moved), rtol=1e-12)
    assert np.linalg.norm(moved) > 1e-3


@pytest.mark.parametrize(
    "scenario",
    [
        vc.Scenario.paper().replace(camera={"frame_rate": 100.0}),
        vc.Scenario.paper("dynamic").replace(camera={"frame_rate": 60.0}),
        # Light links: the joint loop is stiff, and sets the count.
        vc.Scenario.paper("dynamic").replace(
            camera={"frame_rate": 60.0},
            arm={
                "masses": (1.0, 1.0),
                "com_lengths": (0.15, 0.105),
                "inertias": (0.3**2 / 12, 0.21**2 / 12),
            },
        ),
    ],
    ids=["kinematic", "dynamic", "stiff"],
)
def test_a_sampled_plants_default_substeps_are_the_sampled_loops(scenario):
    from visctrl.loops import _plant, frame_substeps

    T = scenario.camera.frame_period
    plant = _plant(scenario)
    n = frame_substeps(scenario)
    assert vc.plant_substeps(plant, T) == n
    given = vc.sampled_plant(plant, scenario.arm, T, substeps=n)
    default = vc.sampled_plant(plant, scenario.arm, T)
    x0, u = vc.initial_state(given), np.full(given.ninputs, 0.01)
    np.testing.assert_array_equal(default.dynamics(0.0, x0, u), given.dynamics(0.0, x0, u))


def test_a_plants_substeps_are_refused_by_name():
    with pytest.raises(ValueError, match="^dt: "):
        vc.plant_substeps(vc.kinematic_arm(), 0.0)
    # A mode at 1e6 1/s asks for some 5e3 sub-steps of a 10 ms frame.
    t, ts, x, u, p = vc.blocks.block.symbols(1, 1, 0)
    stiff = vc.Block(
        "stiff", t=t, ts=ts, x=x, u=u, p=p, y=x, dx=-1e6 * (x - u),
        inputs=["u[0]"], outputs=["y[0]"], states=["s"], x0=[0.0],
    )  # fmt: skip
    with pytest.raises(vc.ScenarioError, match="^dt: .*fastest mode"):
        vc.plant_substeps(stiff.iosys(), 0.01)
