"""The MuJoCo back end: the model against visctrl's, the camera read back, the loop closed.

Every check is against mathematics or visctrl's own simulation: MuJoCo's
camera map against the scenario's ``xi``, ``beta``; its kinematics and inertia
against visctrl's CasADi ones; the identifier fed the exact projection exact to
rounding; the rendered loop against ``visctrl.simulate`` of the same scenario
with the detection's noise.  Only an OpenGL back end that cannot be made to
work here skips the tests that render (the reason says what was tried).
"""

from __future__ import annotations

import copy
import importlib
import json
import pickle
import sys
import warnings

import casadi as ca
import numpy as np
import pytest

import visctrl as vc
from visctrl.cli.app import main
from visctrl.model.kinematics import inertia_matrix, kinetic_energy
from visctrl.mujoco import (
    ArmScene,
    MujocoSpec,
    MujocoUnavailable,
    RendererUnavailable,
    arm_mjcf,
    check_view,
    find_marker,
    gl,
    gl_backend,
)
from visctrl.run.metrics import tracking_error, xi_error

try:
    GL, NO_GL = gl_backend(), None
except RendererUnavailable as err:  # the one reason to skip
    GL, NO_GL = None, str(err)
needs_gl = pytest.mark.skipif(GL is None, reason=f"no OpenGL back end renders here: {NO_GL}")

#: The paper's case seen by a 320 x 240 camera right above its task: the circle
#: and the start within the image (docs/mujoco.md, "The paper's case").
VIEW = {"optical_axis": (-0.16, 0.21), "image_center": (159.5, -119.5)}


def paper(model="kinematic", rate=60.0, duration=2.0, **camera):
    return vc.Scenario.paper(model).replace(
        camera={**VIEW, "frame_rate": rate, **camera}, simulation={"duration": duration}
    )


def at(result, t):
    return int(np.searchsorted(result.time, t - 1e-9))


# --------------------------------------------------------------------------- the model
@pytest.mark.parametrize(
    "camera",
    [
        {},
        {"theta_deg": -75.0, "depth": 2.0},
        {"alpha": -300.0, "theta_deg": 120.0, "beta": (100.0, -80.0)},
    ],
    ids=["paper", "turned", "alpha-beta"],
)
def test_mujoco_camera_reproduces_the_scenarios_map(camera):
    base = {} if "alpha" in camera else VIEW
    s = vc.Scenario.paper().replace(camera={**base, "frame_rate": 60.0, **camera})
    cmap = ArmScene(s).camera_map()
    xi, beta = s.camera.xi, s.camera.beta_value
    assert abs(cmap.xi - xi) <= 1e-12 * abs(xi)
    assert abs(cmap.beta - beta) <= 1e-9
    assert abs(cmap.mirror) <= 1e-12 * abs(xi)
    assert cmap.depth == pytest.approx(s.camera.depth, rel=1e-12)


def test_mujoco_arm_is_visctrls_arm():
    s = vc.Scenario.paper("dynamic")
    scene = ArmScene(s)
    kin = vc.kinematics_functions(s.arm)
    a = s.arm
    q, dq = ca.SX.sym("q", 2), ca.SX.sym("dq", 2)
    T = kinetic_energy(q, dq, a.link_lengths, a.com_lengths, a.masses, a.inertias)
    H = ca.Function("H", [q], [inertia_matrix(T, dq)])
    mj = scene._mj
    for qv in ([2.0, -1.5], [0.3, 1.2], [-2.5, 0.4]):
        scene.set_state(qv)
        assert abs(scene.marker_position() - kin.point(qv)) < 1e-15
        np.testing.assert_allclose(scene.site_jacobian(), kin.jacobian(qv), atol=1e-15)
        M = np.zeros((2, 2))
        try:
            mj.mj_fullM(scene.model, scene.data, M)
        except TypeError:  # MuJoCo before 4 takes the sparse matrix itself
            mj.mj_fullM(scene.model, M, scene.data.qM)
        np.testing.assert_allclose(M, np.array(H(qv)), rtol=1e-12)
        # A marker point of the plane is imaged by MuJoCo's pinhole as by the map.
        assert abs(scene.marker() - scene.camera_map().point(kin.point(qv))) < 1e-9


def test_mjcf_takes_the_torque_limits():
    s = vc.Scenario.paper("dynamic").replace(robot={"tau_max": (300.0, 100.0)})
    xml = arm_mjcf(s)
    assert 'forcerange="-300.0 300.0"' in xml and 'forcerange="-100.0 100.0"' in xml


# --------------------------------------------------------------------------- the marker
def test_find_marker_is_the_weighted_centroid():
    img = np.full((40, 60, 3), 90, np.uint8)  # a grey scene weighs nothing
    img[10:13, 20:24] = (255, 0, 0)
    img[10:13, 24] = (90 + 82, 90, 90)  # edge pixels a third covered: red less grey
    z = find_marker(img)
    weights = np.r_[np.full(4, 3 * 255.0), 3 * 82.0]  # by column, 20 to 24
    assert z == pytest.approx(complex(weights @ np.arange(20, 25) / weights.sum(), -11.0))
    assert find_marker(np.zeros((40, 60, 3), np.uint8)) is None
    border = np.zeros((40, 60, 3), np.uint8)
    border[0:3, 10:14, 0] = 255  # cut by the image's top
    assert find_marker(border) is None
    with pytest.raises(ValueError, match=r"^image: expected an RGB uint8"):
        find_marker(np.zeros((40, 60)))


@needs_gl
def test_detection_is_within_a_tenth_of_a_pixel():
    s = paper()
    scene = ArmScene(s)
    rng = np.random.default_rng(3)
    errors = []
    for _ in range(24):
        scene.set_state(np.array(s.arm.q0) + rng.uniform(-0.3, 0.3, 2))
        found = find_marker(scene.render())
        if found is not None:
            errors.append(found - scene.marker())
    e = np.array(errors)
    assert e.size >= 20
    assert np.abs(e).max() < 0.15 and np.sqrt(np.mean(np.abs(e) ** 2) / 2) < 0.05


# --------------------------------------------------------------------------- the loop
@needs_gl
@pytest.mark.parametrize("rate", [30.0, 60.0, 120.0])
@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_paper_cases_through_the_rendered_camera(model, rate):
    r = vc.simulate(paper(model, rate), backend="mujoco", mujoco=MujocoSpec(video_frames=0))
    err = xi_error(r.signals, r.camera.xi)
    assert err[at(r, 0.1) :].max() < 1e-2
    assert err[-1] < 1e-3
    assert tracking_error(r.signals)[-1] < 0.2
    assert r.metrics["frames"] == r.time.size and r.metrics["frames_rejected"] == 0


@needs_gl
@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_fed_the_exact_projection_the_identifier_is_exact(model):
    spec = MujocoSpec(measure="truth", video_frames=0)
    r = vc.simulate(paper(model, 60.0, 0.5), backend="mujoco", mujoco=spec)
    err = xi_error(r.signals, r.camera.xi)
    assert err[2:].max() < 1e-12  # from the first frame after t0 + delta on


@needs_gl
@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_rendered_loop_against_visctrls_sampled_loop(model):
    s = paper(model, 60.0, 1.0)
    r = vc.simulate(s, backend="mujoco", mujoco=MujocoSpec(video_frames=0))
    sigma = r.metrics["mujoco"]["detection_rms_px"]
    assert 0 < sigma < 0.05
    own = vc.simulate(s.replace(camera={"noise_px": sigma}))
    assert list(r.signals) == list(own.signals)
    assert tracking_error(r.signals)[-1] == pytest.approx(tracking_error(own.signals)[-1], rel=0.05)
    assert set(own.metrics) <= set(r.metrics)


@needs_gl
def test_lost_and_late_frames_as_the_sampled_camera_loses_them():
    s = paper("kinematic", 60.0, 0.5, latency_frames=1, drop_rate=0.2, seed=4)
    r = vc.simulate(s, backend="mujoco", mujoco=MujocoSpec(video_frames=0))
    own = vc.simulate(s)
    assert r.metrics["frames_dropped"] == own.metrics["frames_dropped"] > 0
    np.testing.assert_array_equal(r.signals["frame[0]"], own.signals["frame[0]"])
    assert np.isnan(r.signals["xm[0]"][r.signals["frame[0]"] == 0]).all()


@needs_gl
def test_a_camera_jump_moves_mujocos_camera():
    s = paper("kinematic", 60.0, 1.0, jump=[{"at": 0.5, "theta_deg": 40.0}])
    r = vc.simulate(s, backend="mujoco", mujoco=MujocoSpec(video_frames=0, measure="truth"))
    (t0, before), (t1, after) = r.run.cameras
    assert (t0, t1) == (0.0, 0.5)
    assert abs(before.xi - s.camera.xi_at(0.0)) < 1e-9
    assert abs(after.xi - s.camera.xi_at(0.5)) < 1e-9


@needs_gl
def test_simulate_backend_mujoco_writes_the_folder_and_a_gif(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        "[camera]\nframe_rate = 30.0\noptical_axis = [-0.16, 0.21]\n"
        "image_center = [159.5, -119.5]\n[arm]\nlink_lengths = [0.3, 0.21]\n"
        "[simulation]\nduration = 0.4\n"
    )
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--backend", "mujoco", "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"signals.csv", "metrics.json", "camera.gif", "tracking_errors.png"} <= names
    assert (out / "camera.gif").read_bytes()[:6] == b"GIF89a"
    m = json.loads((out / "metrics.json").read_text())
    assert m["backend"] == "mujoco" and set(m["mujoco"]["fps_parts"]) == {
        "render",
        "detect",
        "visctrl",
        "physics",
    }
    header = (out / "signals.csv").read_text().splitlines()[0].split(",")
    own = vc.simulate(vc.load_scenario(f))
    assert header == ["time", *own.signals]
    # The folder's manifest holds what is on disk, the GIF too: --overwrite replaces it.
    listed = json.loads((out / "status.json").read_text())["files"]
    assert listed["camera.gif"]["size"] == (out / "camera.gif").stat().st_size
    again = ["simulate", str(f), "--backend", "mujoco", "--out", str(out), "--no-figures"]
    assert main([*again, "--overwrite"]) == 0


@needs_gl
def test_the_video_covers_the_whole_run_within_its_frames():
    spec = MujocoSpec(width=64, height=48, video_fps=15.0, video_frames=10, measure="truth")
    r = vc.simulate(paper(rate=30.0, duration=2.0), backend="mujoco", mujoco=spec)
    times = np.asarray(r.image_times)
    assert len(r.images) == times.size <= 10
    assert times[0] == 0.0 and times[-1] >= 2.0 - 2.0 / 10  # from the start to the end
    assert round(np.diff(times).mean() * 30.0) > 2  # more frames skipped than 15 a second would
    assert r.run.spec.video_fps == 15.0  # and played at 15 a second: faster than the run


# --------------------------------------------------------------------------- refusals
@needs_gl
def test_a_crossing_of_a_singular_configuration_stops_the_rendered_run(tmp_path):
    # A small circle across the base, the camera high enough to see the way
    # there: det J changes sign between two frames, as on the other back ends.
    f = tmp_path / "s.toml"
    f.write_text(
        "[camera]\nframe_rate = 120.0\ndepth = 3.0\noptical_axis = [0.0, 0.0]\n"
        "image_center = [159.5, -119.5]\n[arm]\nlink_lengths = [0.3, 0.21]\n"
        "[reference]\ncenter = [-0.05, -0.35]\nradius = 0.02\n[simulation]\nduration = 0.3\n"
    )
    s = vc.load_scenario(f)
    with pytest.raises(vc.SimulationError, match=r"^arm: crossed a singular configuration betw"):
        vc.simulate(s, backend="mujoco")
    out = tmp_path / "out"
    assert main(["simulate", str(f), "--backend", "mujoco", "--out", str(out)]) == 1
    kept = out if out.exists() else next(tmp_path.glob("out*"))
    status = json.loads((kept / "status.json").read_text())
    assert not status["complete"] and "camera.gif" in status["files"]
    assert (kept / "camera.gif").read_bytes()[:6] == b"GIF89a"


def test_a_task_out_of_the_image_is_refused_before_the_run(tmp_path):
    # The paper's own camera images the task above a 320 x 240 image: no frame
    # would show the marker.  Fed the truth, the loop needs no marker in view.
    s = vc.Scenario.paper().replace(camera={"frame_rate": 60.0}, simulation={"duration": 0.2})
    match = r"^reference, camera\.optical_axis, camera\.image_center: the reference at t = 0\.000"
    with pytest.raises(vc.ScenarioError, match=match):
        vc.simulate(s, backend="mujoco")
    f = tmp_path / "s.toml"
    f.write_text("[camera]\nframe_rate = 60.0\n[arm]\nlink_lengths = [0.3, 0.21]\n")
    assert main(["simulate", str(f), "--backend", "mujoco", "--out", str(tmp_path / "o")]) == 1
    assert not (tmp_path / "o").exists()
    inside = paper(duration=2.0)  # the camera right above the task
    check_view(inside, MujocoSpec())
    with pytest.raises(vc.ScenarioError, match=r"out of the 160 x 120 image"):
        check_view(inside, MujocoSpec(width=160, height=120))
    # A jump of the camera that leaves the end point out of view, before the
    # loop brings it back: named as the jump.
    jumped = inside.replace(camera={"jump": [{"at": 1.0, "optical_axis": (0.2, 0.5)}]})
    with pytest.raises(vc.ScenarioError, match=r"^camera\.jump: the end point the jump at 1 s"):
        check_view(jumped, MujocoSpec())
    start_out = inside.replace(arm={"q0": (0.3, -0.5)})  # the end point far off the task
    with pytest.raises(vc.ScenarioError, match=r"^arm\.q0, camera\.optical_axis, camera\.image_c"):
        check_view(start_out, MujocoSpec())
    if GL is not None:
        run = vc.simulate(s, backend="mujoco", mujoco=MujocoSpec(measure="truth"))
        assert run.metrics["xi_rel_err_final"] < 1e-9


def test_mujoco_backend_refuses_what_it_cannot_run():
    with pytest.raises(vc.ScenarioError, match=r"^simulation\.backend: 'mujoco' is asked for per"):
        vc.Scenario.paper().replace(simulation={"backend": "mujoco"})
    with pytest.raises(vc.ScenarioError, match=r"^camera\.frame_rate: the mujoco back end"):
        vc.simulate(vc.Scenario.paper(), backend="mujoco")
    with pytest.raises(ValueError, match=r"^inputs: backend 'mujoco'"):
        vc.simulate(paper(), backend="mujoco", inputs={"drop[0]": [0.0]})
    with pytest.raises(ValueError, match=r"^mujoco: the options of backend 'mujoco'"):
        vc.simulate(paper(), backend="compiled", mujoco=MujocoSpec())
    with pytest.raises(ValueError, match=r"^physics_step: must be a finite number > 0"):
        MujocoSpec(physics_step=0.0)
    with pytest.raises(TypeError, match=r"^width: expected a whole number"):
        MujocoSpec(width=320.5)
    with pytest.raises(ValueError, match=r"^measure: expected one of detection, truth"):
        MujocoSpec(measure="guess")


def test_without_mujoco_the_error_names_the_extra(monkeypatch):
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    monkeypatch.setattr(gl.importlib.util, "find_spec", lambda name: None)
    with pytest.raises(MujocoUnavailable, match=r"pip install 'visctrl\[mujoco\]'"):
        gl.load_mujoco()


def test_gl_backend_choice(monkeypatch):
    probed = []
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    monkeypatch.setitem(sys.modules, "mujoco", sys.modules.get("mujoco", object()))
    real_probe = gl._probe
    monkeypatch.setattr(gl, "_probe", lambda name: probed.append(name))
    assert gl.gl_backend() == "osmesa" and probed == []  # as MuJoCo already read it
    # Not imported yet: tried first, so that a value that cannot render is told at once.
    monkeypatch.delitem(sys.modules, "mujoco")
    monkeypatch.setattr(gl, "_require_package", lambda: None)
    monkeypatch.setattr(gl, "_chosen", None)
    assert gl.gl_backend() == "osmesa" and probed == ["osmesa"]
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "Bogus")
    monkeypatch.setattr(gl, "_probe", real_probe)
    with pytest.raises(RendererUnavailable, match=r"^MUJOCO_GL=bogus does not render .*bogus"):
        gl.gl_backend()
    assert gl._chosen is None
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(gl, "_probe", lambda name: probed.append(name))  # every one renders
    probed.clear()
    assert gl.gl_backend() == "glfw" and probed == ["glfw"]
    # A display that does not render (a stale DISPLAY): the offscreen ones are tried.
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setattr(gl, "_probe", lambda name: None if name == "egl" else f"no {name}")
    assert gl.gl_backend() == "egl" and gl.os.environ["MUJOCO_GL"] == "egl"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setattr(gl, "_probe", lambda name: f"no {name} here")
    with pytest.raises(RendererUnavailable, match=r"glfw: no glfw here; egl: no egl here"):
        gl.gl_backend()
    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setitem(sys.modules, "mujoco", sys.modules.get("mujoco", object()))
    with pytest.raises(RendererUnavailable, match=r"imported with MUJOCO_GL unset"):
        gl.gl_backend()
    monkeypatch.delitem(sys.modules, "mujoco")
    monkeypatch.setattr(gl, "_probe", lambda name: f"no {name} here")
    with pytest.raises(RendererUnavailable, match=r"egl: no egl here; osmesa: no osmesa here"):
        gl.gl_backend()
    assert "MUJOCO_GL" not in gl.os.environ


# --------------------------------------------------------------------------- the joint PD
def test_joint_pd_is_the_joint_pd_block_held_over_a_step():
    s = vc.Scenario.paper("dynamic")
    dt = 5e-4
    pd = vc.JointPD(dt, s.robot.kp, s.robot.kv, s.arm)
    kin = vc.kinematics_functions(s.arm)
    kp, kv = np.array(s.robot.kp), np.array(s.robot.kv)
    rng = np.random.default_rng(0)
    qd = None
    for _ in range(5):
        q = np.array(s.arm.q0) + rng.normal(0, 0.05, 2)
        qd = q if qd is None else qd  # from the first q read
        dq, u = rng.normal(0, 0.5, 2), complex(*rng.normal(0, 0.1, 2))
        dqd = np.linalg.solve(kin.jacobian(q), [u.real, u.imag])
        tau = pd.update(q, dq, u)
        np.testing.assert_allclose(tau, kp * (qd - q) + kv * (dqd - dq), rtol=1e-12)
        np.testing.assert_allclose(pd.dqd, dqd, rtol=1e-12)
        qd = qd + dt * dqd
        np.testing.assert_allclose(pd.qd, qd, rtol=1e-12)
    copies = [copy.deepcopy(pd), pickle.loads(pickle.dumps(pd))]
    expected = pd.update(q, dq, u)
    for other in copies:  # in the same state, going on alone
        np.testing.assert_array_equal(other.update(q, dq, u), expected)
        np.testing.assert_array_equal(other.qd, pd.qd)
    pd.reset()
    np.testing.assert_array_equal(pd.qd, s.arm.q0)
    np.testing.assert_allclose(pd.update(q, dq, u), kv * (dqd - dq), rtol=1e-12)  # qd from q


def test_joint_pd_puts_out_nothing_before_its_first_step_nor_pulls_from_where_it_starts():
    pd = vc.JointPD(1e-3, arm=vc.ArmSpec(link_lengths=(0.4, 0.3)))  # q0: the paper's
    np.testing.assert_array_equal(pd.tau, [0.0, 0.0])
    np.testing.assert_array_equal(pd.dqd, [0.0, 0.0])
    # A robot at rest far from the arm's q0, no command: no torque, qd where it is.
    np.testing.assert_array_equal(pd.update((0.5, 1.2), (0.0, 0.0), 0j), [0.0, 0.0])
    np.testing.assert_array_equal(pd.qd, [0.5, 1.2])
    kp = np.array(vc.RobotSpec().kp)
    np.testing.assert_allclose(pd.update((0.6, 1.2), (0.0, 0.0), 0j), kp * [-0.1, 0.0])
    pd.reset()
    np.testing.assert_array_equal(pd.tau, [0.0, 0.0])
    np.testing.assert_array_equal(pd.update((0.6, 1.2), (0.0, 0.0), 0j), [0.0, 0.0])


def test_a_law_that_commands_the_joints_is_refused_before_the_run():
    s = vc.Scenario.paper().replace(
        camera={"frame_rate": 60.0}, controller={"law": "transpose-jacobian"}
    )
    loop = importlib.import_module("visctrl.mujoco.loop")
    with pytest.raises(ValueError, match=r"^controller\.law: 'transpose-jacobian' commands the j"):
        loop._law(s, s.camera.frame_period)


def test_joint_pd_refuses_bad_input_naming_it():
    pd = vc.JointPD(1e-3)
    with pytest.raises(TypeError, match=r"^q: expected 2 real numbers"):
        pd.update((1.0,), (0.0, 0.0), 0j)
    with pytest.raises(ValueError, match=r"^dq: must be finite"):
        pd.update((1.0, 2.0), (np.nan, 0.0), 0j)
    with pytest.raises(TypeError, match=r"^u: expected a complex number"):
        pd.update((1.0, 2.0), (0.0, 0.0), "fast")
    with pytest.raises(ValueError, match=r"^kp\[0\]: must be > 0"):
        vc.JointPD(1e-3, kp=(-1.0, 1.0))
    with pytest.raises(ValueError, match=r"^dt: the frame period must be"):
        vc.JointPD(0.0)


@needs_gl
def test_a_marker_not_found_is_said_at_the_callers_line(monkeypatch):
    # Two frames of three without the marker: the warning names this file, the
    # line that called visctrl.simulate, not a line inside the back end.
    loop = importlib.import_module("visctrl.mujoco.loop")
    real, calls = loop.find_marker, []

    def sometimes(image):
        calls.append(1)
        return real(image) if len(calls) % 3 == 0 else None

    monkeypatch.setattr(loop, "find_marker", sometimes)
    with pytest.warns(RuntimeWarning, match="the marker was not found") as said:
        vc.simulate(paper(duration=0.2), backend="mujoco", mujoco=MujocoSpec(video_frames=0))
    found = [w for w in said if "marker was not found" in str(w.message)]
    assert [w.filename for w in found] == [__file__]


def test_joint_pd_tells_once_of_a_singular_configuration():
    # J^-1 u is held at zero where J is singular: a command that moves nothing.
    pd = vc.JointPD(1e-3)
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert np.abs(pd.update((0.5, 1e-3), (0.0, 0.0), 0.01j)).max() > 0  # near: it moves
        for _ in range(3):
            pd.update((0.5, 0.0), (0.0, 0.0), 0.01j)
        np.testing.assert_array_equal(pd.dqd, [0.0, 0.0])
        pd.update((0.5, 0.0), (0.0, 0.0), 0j)  # no command: nothing to tell
    told = [str(w.message) for w in seen if w.category is RuntimeWarning]
    assert len(told) == 1 and told[0].startswith("q: (0.5, 0) is a singular configuration")
    assert seen[0].filename == __file__
    copied = pickle.loads(pickle.dumps(pd))  # told already: a copy too
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        copied.update((0.5, 0.0), (0.0, 0.0), 0.01j)
    pd.reset()
    with pytest.warns(RuntimeWarning, match="singular configuration"):
        pd.update((0.5, 0.0), (0.0, 0.0), 0.01j)
