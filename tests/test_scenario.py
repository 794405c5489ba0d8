"""Scenario dataclasses and the TOML reader: every bad value is a ScenarioError naming its key."""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose

from visctrl import (
    ArmSpec,
    CameraSpec,
    ControllerSpec,
    IdentifierSpec,
    ReferenceSpec,
    RobotSpec,
    Scenario,
    ScenarioError,
    SimulationSpec,
    load_scenario,
)
from visctrl.model.kinematics import KinematicsFunctions, reach_annulus

PAPER_ARM = "[arm]\nlink_lengths = [0.3, 0.21]\n"


# ----------------------------------------------------------------------------- helpers
def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):  # an inline table; None is an absent key
        items = [f"{k} = {_toml_value(v)}" for k, v in value.items() if v is not None]
        return "{" + ", ".join(items) + "}"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return repr(value)
    return str(value)


def _toml(data: dict) -> str:
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        for key, value in table.items():
            if value is not None:
                lines.append(f"{key} = {_toml_value(value)}")
        lines.append("")
    return "\n".join(lines)


def _write(tmp_path, text: str, name: str = "scenario.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _screen_point(camera: CameraSpec, p) -> complex:
    """Closed-form image of a robot-frame point: alpha R(theta) p + beta (eq. 4)."""
    alpha = camera.scale * camera.focal_length / (camera.focal_length - camera.depth)
    th = math.radians(camera.theta_deg)
    R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
    x = alpha * R @ (np.asarray(p) - np.asarray(camera.optical_axis)) + np.asarray(
        camera.image_center
    )
    return complex(*x)


# ----------------------------------------------------------------------------- positive cases
def test_paper_scenario_alpha():
    s = Scenario.paper()
    expected = 75000 * 0.008 / (0.008 - 1.5)
    assert_allclose(s.camera.alpha_value, expected, rtol=1e-14, atol=0)
    assert round(s.camera.alpha_value, 2) == -402.14
    assert round(expected, 4) == round(s.camera.alpha_value, 4)
    assert s.camera.alpha_value < 0
    th = math.radians(30.0)
    assert_allclose(s.camera.xi, expected * complex(math.cos(th), math.sin(th)), rtol=1e-14)
    assert s.robot.model == "kinematic"
    assert Scenario.paper("dynamic").robot.model == "dynamic"


def test_paper_scenario_beta_closed_form():
    cam = Scenario.paper().camera
    # beta = -alpha R(theta) O_R + C is the image of the robot origin.
    assert_allclose(cam.beta_value, _screen_point(cam, (0.0, 0.0)), rtol=1e-13, atol=1e-12)


def test_paper_scenario_unknown_model():
    with pytest.raises(ScenarioError, match=r"^model:"):
        Scenario.paper("flexible")


FULL = {
    "camera": {
        "scale": 70000.0,
        "focal_length": 0.01,
        "depth": 1.2,
        "theta_deg": -45.0,
        "optical_axis": [0.05, -0.02],
        "image_center": [320.0, 240.0],
        "frame_rate": 100.0,
        "latency_frames": 2,
        "noise_px": 0.25,
        "quantize": True,
        "drop_rate": 0.05,
        "seed": 7,
        "jump": [{"at": 1.0, "theta_deg": -15.0, "depth": 1.4}],
    },
    "arm": {
        "link_lengths": [0.4, 0.3],
        "com_lengths": [0.2, 0.15],
        "masses": [2.0, 1.5],
        "inertias": [0.03, 0.01],
        "q0": [1.0, 1.2],
        "dq0": [0.1, -0.1],
        "starts": [[1.0, -1.2], [2.5, -0.8]],
    },
    "reference": {
        "shape": "lemniscate",
        "frame": "task",
        "center": [0.3, 0.3],
        "radius": 0.1,
        "period": 4.0,
        "blend": 1.5,
    },
    "controller": {
        "law": "calibrated-pi",
        "k1": [5.0, 6.0],
        "k0": [7.0, 8.0],
        "transpose_gain": 0.2,
        "transpose_kp": [1.0, 3.0],
        "transpose_kv": [30.0, 8.0],
        "params": {},  # calibrated-pi has none (tests/test_toy_law.py: a law that has)
        "latency_compensation": True,
        "bumpless": True,
    },
    "identifier": {
        "form": "double-integral",
        "t0": 0.5,
        "delta": 0.01,
        "prior_alpha": -350.0,
        "prior_theta_deg": 10.0,
        "guard": 1e-05,
        "hold_rate": 50.0,
        "velocity": "command",
        "filter_rate": 5.0,
        "gain": 30.0,
        "normalization": 1e-3,
        "forgetting": 0.5,
        "p0": 1e5,
        "reset": "residual",
        "reset_window": 0.2,
        "reset_threshold": 4.0,
        "excitation": 3.0,
        "reset_tolerance": 0.1,
        "params": {},  # double-integral has none (tests/test_broyden.py: one that has)
    },
    "robot": {
        "model": "dynamic",
        "kp": [100.0, 200.0],
        "kv": [10.0, 20.0],
        "tau_max": [150.0, 90.0],
    },
    "simulation": {
        "duration": 2.0,
        "dt": 0.01,
        "method": "RK45",
        "rtol": 1e-08,
        "atol": 1e-09,
        "backend": "compiled",
        "substeps": 3,
    },
}

SPECS = {
    "camera": CameraSpec,
    "arm": ArmSpec,
    "reference": ReferenceSpec,
    "controller": ControllerSpec,
    "identifier": IdentifierSpec,
    "robot": RobotSpec,
    "simulation": SimulationSpec,
}


def test_full_file_covers_every_key_of_the_schema():
    for section, spec in SPECS.items():
        fields = {f.name for f in dataclasses.fields(spec)}
        if section == "camera":
            fields -= {"alpha", "beta"}  # the direct form, tested separately
        assert set(FULL[section]) == fields, section


def test_toml_round_trip_of_full_file(tmp_path):
    s = load_scenario(_write(tmp_path, _toml(FULL)))
    d = s.to_dict()
    for section, table in FULL.items():
        for key, value in table.items():
            got = d[section][key]
            if key == "jump":
                assert [{k: v for k, v in j.items() if v is not None} for j in got] == value
            elif isinstance(value, (str, dict)):
                assert got == value, f"{section}.{key}"
            else:
                assert_allclose(got, value, rtol=0, atol=0, err_msg=f"{section}.{key}")
    assert d["camera"]["alpha"] is None and d["camera"]["beta"] is None
    # Written back and read again: the same scenario.
    again = load_scenario(_write(tmp_path, _toml(d), "again.toml"))
    assert again == s
    # And the same as building the dataclasses directly.
    direct = Scenario(**{name: SPECS[name](**table) for name, table in FULL.items()})
    assert direct == s


def test_toml_integers_are_numbers(tmp_path):
    text = PAPER_ARM + "[camera]\ndepth = 2\nscale = 75000\n[simulation]\nduration = 3\n"
    s = load_scenario(_write(tmp_path, text))
    assert s.camera.depth == 2.0 and isinstance(s.camera.depth, float)
    assert s.simulation.duration == 3.0


def test_direct_camera_form(tmp_path):
    text = PAPER_ARM + "[camera]\nalpha = -380.5\ntheta_deg = 120.0\nbeta = [12.0, -7.5]\n"
    cam = load_scenario(_write(tmp_path, text)).camera
    assert cam.alpha_value == -380.5
    th = math.radians(120.0)
    assert_allclose(cam.xi, -380.5 * complex(math.cos(th), math.sin(th)), rtol=1e-14)
    assert_allclose(cam.beta_value, 12.0 - 7.5j, rtol=0, atol=0)
    # beta defaults to zero in the direct form.
    assert CameraSpec(alpha=-400.0).beta_value == 0j


def test_defaults_of_a_three_link_arm():
    lengths = (0.4, 0.3, 0.2)
    arm = ArmSpec(link_lengths=lengths, q0=(0.3, 0.5, 0.5))
    assert_allclose(arm.com_lengths, [v / 2 for v in lengths], rtol=1e-15, atol=0)
    assert_allclose(arm.masses, [1.0, 1.0, 1.0], rtol=0, atol=0)
    assert_allclose(arm.inertias, [v**2 / 12 for v in lengths], rtol=1e-15, atol=0)
    assert_allclose(arm.dq0, [0.0, 0.0, 0.0], rtol=0, atol=0)
    assert arm.n == 3
    # Inertias follow given masses: m l^2 / 12.
    arm = ArmSpec(link_lengths=lengths, masses=(2.0, 3.0, 4.0), q0=(0.3, 0.5, 0.5))
    assert_allclose(arm.inertias, [2 * 0.16 / 12, 3 * 0.09 / 12, 4 * 0.04 / 12], rtol=1e-14)


def test_three_link_arm_requires_q0(tmp_path):
    with pytest.raises(ScenarioError, match=r"^arm\.q0:"):
        ArmSpec(link_lengths=(0.4, 0.3, 0.2))
    text = "[arm]\nlink_lengths = [0.4, 0.3, 0.2]\n[robot]\nkp = [1.0, 2.0, 3.0]\n"
    text += "kv = [1.0, 1.0, 1.0]\n"
    with pytest.raises(ScenarioError, match=r"^arm\.q0:"):
        load_scenario(_write(tmp_path, text))
    text = text.replace("[robot]", "q0 = [0.3, 0.5, 0.5]\n[robot]")
    s = load_scenario(_write(tmp_path, text, "ok.toml"))
    assert s.arm.q0 == (0.3, 0.5, 0.5)


def test_paper_arm_defaults():
    arm = ArmSpec()
    assert arm.link_lengths == (0.3, 0.21)
    assert arm.com_lengths == (0.21, 0.18)
    assert arm.masses == (10.1, 3.1)
    assert arm.inertias == (10.1, 3.1)
    assert arm.q0 == (2.0, -1.5)


def test_screen_frame_reference_inside_the_annulus():
    cam = CameraSpec()
    center = _screen_point(cam, (-0.3, 0.1))
    radius_px = 0.1 * abs(cam.scale * cam.focal_length / (cam.focal_length - cam.depth))
    s = Scenario(
        reference=ReferenceSpec(frame="screen", center=(center.real, center.imag), radius=radius_px)
    )
    # The task-frame path is the paper's circle, traversed with the camera's rotation.
    p = s.task_path(np.linspace(0.0, 6.0, 61))
    assert_allclose(np.hypot(p[0] + 0.3, p[1] - 0.1), 0.1, rtol=1e-10, atol=1e-12)


def test_replace_checks_values():
    s = Scenario.paper()
    assert s.replace(camera={"depth": 2.0}).camera.depth == 2.0
    with pytest.raises(ScenarioError, match=r"^camera\.depth:"):
        s.replace(camera={"depth": 0.001})
    with pytest.raises(ScenarioError, match=r"^reference:"):
        s.replace(reference={"radius": 0.4})


# ----------------------------------------------------------------------------- TOML errors
BAD_TOML = [
    # (id, toml text before the paper arm's table, key regex)
    ("depth-below-focal", "[camera]\ndepth = 0.005\n", r"camera\.depth"),
    ("depth-equals-focal", "[camera]\ndepth = 0.008\n", r"camera\.depth"),
    ("scale-zero", "[camera]\nscale = 0.0\n", r"camera\.scale"),
    ("scale-negative", "[camera]\nscale = -75000.0\n", r"camera\.scale"),
    ("focal-zero", "[camera]\nfocal_length = 0.0\n", r"camera\.focal_length"),
    ("alpha-zero", "[camera]\nalpha = 0.0\n", r"camera\.alpha"),
    ("alpha-positive", "[camera]\nalpha = 402.0\n", r"camera\.alpha"),
    ("nan-depth", "[camera]\ndepth = nan\n", r"camera\.depth"),
    ("nan-alpha", "[camera]\nalpha = nan\n", r"camera\.alpha"),
    ("inf-theta", "[camera]\ntheta_deg = inf\n", r"camera\.theta_deg"),
    ("nan-in-list", "[reference]\ncenter = [nan, 0.1]\n", r"reference\.center\[0\]"),
    ("nan-gain", "[controller]\nk1 = [10.0, nan]\n", r"controller\.k1\[1\]"),
    ("string-number", '[camera]\nscale = "big"\n', r"camera\.scale"),
    ("string-in-list", '[controller]\nk0 = [1.0, "two"]\n', r"controller\.k0\[1\]"),
    ("bool-number", "[camera]\ndepth = true\n", r"camera\.depth"),
    ("bool-in-list", "[robot]\nkp = [true, 1.0]\n", r"robot\.kp\[0\]"),
    ("bool-period", "[reference]\nperiod = false\n", r"reference\.period"),
    ("number-for-list", "[camera]\noptical_axis = 0.1\n", r"camera\.optical_axis"),
    ("string-for-list", '[reference]\ncenter = "middle"\n', r"reference\.center"),
    ("short-axis", "[camera]\noptical_axis = [0.1]\n", r"camera\.optical_axis"),
    ("long-center", "[camera]\nimage_center = [1.0, 2.0, 3.0]\n", r"camera\.image_center"),
    ("k1-one-value", "[controller]\nk1 = [10.0]\n", r"controller\.k1"),
    ("k0-three-values", "[controller]\nk0 = [1.0, 2.0, 3.0]\n", r"controller\.k0"),
    ("kp-three-values", "[robot]\nkp = [1.0, 2.0, 3.0]\n", r"robot\.kp"),
    ("kv-one-value", "[robot]\nkv = [1.0]\n", r"robot\.kv"),
    ("unknown-key", "[camera]\nfocus = 0.008\n", r"camera\.focus"),
    ("unknown-section", "[lighting]\nlux = 300.0\n", r"lighting"),
    ("shape-square", '[reference]\nshape = "square"\n', r"reference\.shape"),
    ("frame-x", '[reference]\nframe = "image"\n', r"reference\.frame"),
    ("law-x", '[controller]\nlaw = "x"\n', r"controller\.law"),
    ("form-x", '[identifier]\nform = "x"\n', r"identifier\.form"),
    ("velocity-x", '[identifier]\nvelocity = "x"\n', r"identifier\.velocity"),
    ("model-x", '[robot]\nmodel = "x"\n', r"robot\.model"),
    ("method-x", '[simulation]\nmethod = "x"\n', r"simulation\.method"),
    ("backend-x", '[simulation]\nbackend = "x"\n', r"simulation\.backend"),
    ("substeps-zero", "[simulation]\nsubsteps = 0\n", r"simulation\.substeps"),
    ("substeps-float", "[simulation]\nsubsteps = 1.5\n", r"simulation\.substeps"),
    ("shape-number", "[reference]\nshape = 1\n", r"reference\.shape"),
    ("delta-zero", "[identifier]\ndelta = 0.0\n", r"identifier\.delta"),
    ("delta-negative", "[identifier]\ndelta = -0.003\n", r"identifier\.delta"),
    ("t0-negative", "[identifier]\nt0 = -1.0\n", r"identifier\.t0"),
    ("prior-zero", "[identifier]\nprior_alpha = 0.0\n", r"identifier\.prior_alpha"),
    ("prior-positive", "[identifier]\nprior_alpha = 400.0\n", r"identifier\.prior_alpha"),
    ("guard-negative", "[identifier]\nguard = -1e-6\n", r"identifier\.guard"),
    ("hold-rate-zero", "[identifier]\nhold_rate = 0.0\n", r"identifier\.hold_rate"),
    ("k1-negative", "[controller]\nk1 = [-10.0, 10.0]\n", r"controller\.k1\[0\]"),
    ("k1-zero", "[controller]\nk1 = [10.0, 0.0]\n", r"controller\.k1\[1\]"),
    ("k0-negative", "[controller]\nk0 = [25.0, -25.0]\n", r"controller\.k0\[1\]"),
    ("kp-negative", "[robot]\nkp = [-1.0, 1.0]\n", r"robot\.kp\[0\]"),
    ("kv-negative", "[robot]\nkv = [1.0, -1.0]\n", r"robot\.kv\[1\]"),
    ("duration-zero", "[simulation]\nduration = 0.0\n", r"simulation\.duration"),
    ("dt-negative", "[simulation]\ndt = -0.001\n", r"simulation\.dt"),
    ("dt-too-long", "[simulation]\nduration = 1.0\ndt = 2.0\n", r"simulation\.dt"),
    ("dt-not-whole", "[simulation]\nduration = 1.0\ndt = 0.3\n", r"simulation\.dt"),
    ("rtol-zero", "[simulation]\nrtol = 0.0\n", r"simulation\.rtol"),
    ("period-zero", "[reference]\nperiod = 0.0\n", r"reference\.period"),
    ("blend-negative", "[reference]\nblend = -1.0\n", r"reference\.blend"),
    ("blend-text", '[reference]\nblend = "2 s"\n', r"reference\.blend"),
    ("radius-negative", "[reference]\nradius = -0.1\n", r"reference\.radius"),
    ("circle-too-big", "[reference]\nradius = 0.3\n", r"reference"),
    ("centre-too-far", "[reference]\ncenter = [0.8, 0.0]\nradius = 0.05\n", r"reference"),
    ("near-the-base", "[reference]\ncenter = [0.0, 0.0]\nradius = 0.05\n", r"reference"),
    ("point-at-base", '[reference]\nshape = "point"\ncenter = [0.02, 0.0]\n', r"reference"),
    ("lemniscate-out", '[reference]\nshape = "lemniscate"\nradius = 0.4\n', r"reference"),
    ("screen-no-center", '[reference]\nframe = "screen"\nradius = 40.0\n', r"reference\.center"),
    (
        "screen-no-radius",
        '[reference]\nframe = "screen"\ncenter = [0.0, 0.0]\n',
        r"reference\.radius",
    ),
    ("mixed-camera", "[camera]\nalpha = -400.0\ndepth = 1.5\n", r"camera\.alpha"),
    (
        "mixed-camera-beta",
        "[camera]\nscale = 75000.0\nalpha = -400.0\nbeta = [0.0, 0.0]\n",
        r"camera\.(alpha|beta)",
    ),
    ("beta-without-alpha", "[camera]\nbeta = [1.0, 2.0]\n", r"camera\.beta"),
    ("section-not-table", "camera = 3.0\n", r"camera"),
    ("steps-too-many", "[simulation]\nduration = 1e9\n", r"simulation\.dt"),
    ("period-below-steps", "[reference]\nperiod = 1e-6\n", r"reference\.period"),
    ("scale-huge", "[camera]\nscale = 1e300\n", r"camera\.scale"),
    ("scale-tiny", "[camera]\nscale = 1e-300\n", r"camera\.scale"),
    ("center-huge", "[camera]\nimage_center = [1e300, 0.0]\n", r"camera\.image_center\[0\]"),
    ("k1-huge", "[controller]\nk1 = [1e300, 1e300]\n", r"controller\.k1\[0\]"),
    ("inf-float", "[camera]\ndepth = 1e400\n", r"camera\.depth"),
    ("substeps-too-many", "[simulation]\nsubsteps = 1000000\n", r"simulation\.substeps"),
]


@pytest.mark.parametrize(("text", "key"), [pytest.param(t, k, id=i) for i, t, k in BAD_TOML])
def test_bad_toml_values(tmp_path, text, key):
    path = _write(tmp_path, text + PAPER_ARM)  # top-level keys must come before tables
    with pytest.raises(ScenarioError, match=rf"^{key}:") as info:
        load_scenario(path)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


BAD_ARM_TOML = [
    ("q0-three-values", "link_lengths = [0.3, 0.21]\nq0 = [1.0, 0.5, 0.2]\n", r"arm\.q0"),
    ("q0-singular", "link_lengths = [0.3, 0.21]\nq0 = [1.0, 0.0]\n", r"arm\.q0"),
    ("q0-folded", "link_lengths = [0.3, 0.21]\nq0 = [1.0, 3.141592653589793]\n", r"arm\.q0"),
    ("q0-nan", "link_lengths = [0.3, 0.21]\nq0 = [nan, 0.5]\n", r"arm\.q0\[0\]"),
    ("dq0-short", "link_lengths = [0.3, 0.21]\ndq0 = [0.0]\n", r"arm\.dq0"),
    ("one-link", "link_lengths = [0.5]\nq0 = [0.3]\n", r"arm\.link_lengths"),
    ("length-zero", "link_lengths = [0.3, 0.0]\n", r"arm\.link_lengths\[1\]"),
    ("length-string", 'link_lengths = ["0.3", 0.21]\n', r"arm\.link_lengths\[0\]"),
    ("masses-short", "link_lengths = [0.3, 0.21]\nmasses = [1.0]\n", r"arm\.masses"),
    ("mass-zero", "link_lengths = [0.3, 0.21]\nmasses = [1.0, 0.0]\n", r"arm\.masses\[1\]"),
    (
        "inertia-negative",
        "link_lengths = [0.3, 0.21]\ninertias = [-1.0, 1.0]\n",
        r"arm\.inertias\[0\]",
    ),
    (
        "com-negative",
        "link_lengths = [0.3, 0.21]\ncom_lengths = [0.1, -0.1]\n",
        r"arm\.com_lengths\[1\]",
    ),
    (
        "com-beyond-link",
        "link_lengths = [0.3, 0.21]\ncom_lengths = [5.0, 0.1]\n",
        r"arm\.com_lengths\[0\]",
    ),
    ("missing-lengths", "q0 = [1.0, 0.5]\n", r"arm\.link_lengths"),
    ("unknown-key", "link_lengths = [0.3, 0.21]\nlength = 0.3\n", r"arm\.length"),
]


@pytest.mark.parametrize(("text", "key"), [pytest.param(t, k, id=i) for i, t, k in BAD_ARM_TOML])
def test_bad_arm_toml(tmp_path, text, key):
    with pytest.raises(ScenarioError, match=rf"^{key}:"):
        load_scenario(_write(tmp_path, "[arm]\n" + text))


def test_missing_arm_section(tmp_path):
    with pytest.raises(ScenarioError, match=r"^arm\.link_lengths:"):
        load_scenario(_write(tmp_path, "[camera]\ndepth = 1.5\n"))
    with pytest.raises(ScenarioError, match=r"^arm\.link_lengths:"):
        load_scenario(_write(tmp_path, ""))


def test_missing_file(tmp_path):
    path = tmp_path / "nowhere.toml"
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}:"):
        load_scenario(path)


def test_invalid_toml(tmp_path):
    path = _write(tmp_path, "[camera\ndepth = = 1.5\n")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}: not valid TOML"):
        load_scenario(path)


def test_non_utf8_file_is_a_scenario_error(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b"\xff\xfe[camera]\n")
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(path))}:"):
        load_scenario(path)


def test_directory_is_a_scenario_error(tmp_path):
    with pytest.raises(ScenarioError, match=rf"^{re.escape(str(tmp_path))}:"):
        load_scenario(tmp_path)


def test_huge_integer_is_a_scenario_error(tmp_path):
    path = _write(tmp_path, PAPER_ARM + "[camera]\nscale = 1" + "0" * 400 + "\n")
    with pytest.raises(ScenarioError, match=r"^camera\.scale:"):
        load_scenario(path)


def test_screen_reference_that_maps_outside(tmp_path):
    cam = CameraSpec()
    far = _screen_point(cam, (0.8, 0.0))  # beyond the 0.51 m reach
    text = PAPER_ARM + (
        f'[reference]\nframe = "screen"\ncenter = [{far.real!r}, {far.imag!r}]\nradius = 10.0\n'
    )
    with pytest.raises(ScenarioError, match=r"^reference:.*annulus"):
        load_scenario(_write(tmp_path, text))
    # The same pixel circle at the image of a reachable point is accepted.
    ok = _screen_point(cam, (-0.3, 0.1))
    text = PAPER_ARM + (
        f'[reference]\nframe = "screen"\ncenter = [{ok.real!r}, {ok.imag!r}]\nradius = 10.0\n'
    )
    assert load_scenario(_write(tmp_path, text, "ok.toml")).reference.frame == "screen"


def test_reachability_margin_boundaries():
    """Just inside and just outside the annulus less its margin, from the closed form."""
    inner, outer = reach_annulus((0.3, 0.21))
    margin = 0.02 * outer
    r_ok = outer - margin - 1e-3
    Scenario(reference=ReferenceSpec(shape="point", center=(r_ok, 0.0)))
    with pytest.raises(ScenarioError, match=r"^reference:"):
        Scenario(reference=ReferenceSpec(shape="point", center=(outer - margin + 1e-3, 0.0)))
    Scenario(reference=ReferenceSpec(shape="point", center=(0.0, inner + margin + 1e-3)))
    with pytest.raises(ScenarioError, match=r"^reference:"):
        Scenario(reference=ReferenceSpec(shape="point", center=(0.0, inner + margin - 1e-3)))


# ----------------------------------------------------------------------------- dataclass errors
BAD_SPECS = [
    (CameraSpec, {"depth": 0.005}, r"camera\.depth"),
    (CameraSpec, {"depth": float("nan")}, r"camera\.depth"),
    (CameraSpec, {"scale": 0.0}, r"camera\.scale"),
    (CameraSpec, {"scale": -1.0}, r"camera\.scale"),
    (CameraSpec, {"alpha": 0.0}, r"camera\.alpha"),
    (CameraSpec, {"alpha": 1.0}, r"camera\.alpha"),
    (CameraSpec, {"alpha": float("nan")}, r"camera\.alpha"),
    (CameraSpec, {"alpha": True}, r"camera\.alpha"),
    (CameraSpec, {"theta_deg": "30"}, r"camera\.theta_deg"),
    (CameraSpec, {"theta_deg": None}, r"camera\.theta_deg"),
    (CameraSpec, {"beta": (1.0, 2.0)}, r"camera\.beta"),
    (CameraSpec, {"alpha": -400.0, "beta": (1.0,)}, r"camera\.beta"),
    (CameraSpec, {"optical_axis": (0.1, 0.1, 0.1)}, r"camera\.optical_axis"),
    (ArmSpec, {"q0": (1.0, 0.0)}, r"arm\.q0"),
    (ArmSpec, {"q0": (1.0, 0.5, 0.3)}, r"arm\.q0"),
    (ArmSpec, {"q0": (1.0, np.nan)}, r"arm\.q0\[1\]"),
    (ArmSpec, {"link_lengths": (0.3, -0.2)}, r"arm\.link_lengths\[1\]"),
    (ArmSpec, {"link_lengths": 0.3}, r"arm\.link_lengths"),
    (ArmSpec, {"masses": (1.0, 2.0, 3.0)}, r"arm\.masses"),
    (ArmSpec, {"dq0": (0.0, False)}, r"arm\.dq0\[1\]"),
    (ReferenceSpec, {"shape": "square"}, r"reference\.shape"),
    (ReferenceSpec, {"frame": "world"}, r"reference\.frame"),
    (ReferenceSpec, {"period": -6.0}, r"reference\.period"),
    (ReferenceSpec, {"center": (0.1,)}, r"reference\.center"),
    (ReferenceSpec, {"radius": "0.1"}, r"reference\.radius"),
    (ControllerSpec, {"law": "x"}, r"controller\.law"),
    (ControllerSpec, {"k1": (10.0,)}, r"controller\.k1"),
    (ControllerSpec, {"k1": (10.0, -1.0)}, r"controller\.k1\[1\]"),
    (ControllerSpec, {"k0": (-1.0, 1.0)}, r"controller\.k0\[0\]"),
    (IdentifierSpec, {"form": "x"}, r"identifier\.form"),
    (IdentifierSpec, {"delta": 0.0}, r"identifier\.delta"),
    (IdentifierSpec, {"delta": -1.0}, r"identifier\.delta"),
    (IdentifierSpec, {"prior_alpha": 0.0}, r"identifier\.prior_alpha"),
    (IdentifierSpec, {"prior_theta_deg": float("inf")}, r"identifier\.prior_theta_deg"),
    (IdentifierSpec, {"velocity": "x"}, r"identifier\.velocity"),
    (RobotSpec, {"model": "x"}, r"robot\.model"),
    (RobotSpec, {"kp": (0.0, 1.0)}, r"robot\.kp\[0\]"),
    (RobotSpec, {"kv": (1.0, -1.0)}, r"robot\.kv\[1\]"),
    (SimulationSpec, {"method": "x"}, r"simulation\.method"),
    (SimulationSpec, {"dt": 0.0}, r"simulation\.dt"),
    (SimulationSpec, {"atol": -1e-9}, r"simulation\.atol"),
    (SimulationSpec, {"duration": float("nan")}, r"simulation\.duration"),
    (SimulationSpec, {"duration": 1.7e308}, r"simulation\.dt"),  # duration / dt overflows
    (ArmSpec, {"link_lengths": {0.3, 0.21}}, r"arm\.link_lengths"),
    (ArmSpec, {"q0": {1.0: 2.0, 0.5: 1.0}}, r"arm\.q0"),
    (ArmSpec, {"link_lengths": np.ones((2, 2))}, r"arm\.link_lengths"),
    (ArmSpec, {"link_lengths": (1e300, 1e300)}, r"arm\.link_lengths\[0\]"),
    (ArmSpec, {"inertias": (1e300, 1.0)}, r"arm\.inertias\[0\]"),
    (CameraSpec, {"scale": 1e300}, r"camera\.scale"),
    (CameraSpec, {"optical_axis": (1e4, 0.0)}, r"camera\.optical_axis\[0\]"),
    (CameraSpec, {"alpha": -1e13}, r"camera\.alpha"),
    (ControllerSpec, {"transpose_gain": 1e300}, r"controller\.transpose_gain"),
    (ControllerSpec, {"k1": {1.0, 2.0}}, r"controller\.k1"),
    (IdentifierSpec, {"hold_rate": 1e300}, r"identifier\.hold_rate"),
    (RobotSpec, {"kv": (1.0, 1e300)}, r"robot\.kv\[1\]"),
    (SimulationSpec, {"substeps": 10**9}, r"simulation\.substeps"),
]


@pytest.mark.parametrize(
    ("spec", "kwargs", "key"),
    [pytest.param(s, kw, k, id=f"{s.__name__}-{k}-{i}") for i, (s, kw, k) in enumerate(BAD_SPECS)],
)
def test_bad_dataclass_values(spec, kwargs, key):
    with pytest.raises(ScenarioError, match=rf"^{key}:"):
        spec(**kwargs)


@pytest.mark.parametrize(
    ("kwargs", "key"),
    [
        ({"camera": {"depth": 1.5}}, r"camera"),
        ({"robot": RobotSpec(kp=(1.0, 2.0, 3.0), kv=(1.0, 1.0, 1.0))}, r"robot\.kp"),
        ({"robot": RobotSpec(kv=(1.0,))}, r"robot\.kv"),
        ({"reference": ReferenceSpec(center=(-0.3, 0.1), radius=0.3)}, r"reference"),
        ({"reference": ReferenceSpec(center=(1.0, 0.0), radius=0.05)}, r"reference"),
        ({"reference": ReferenceSpec(center=(0.0, 0.0), radius=0.05)}, r"reference"),
        (
            {
                "arm": ArmSpec(link_lengths=(0.4, 0.3, 0.2), q0=(0.3, 0.5, 0.5)),
                "robot": RobotSpec(model="dynamic"),
            },
            r"robot\.kp",
        ),
        ({"identifier": IdentifierSpec(t0=10.0)}, r"identifier\.delta"),
    ],
)
def test_bad_scenario_combinations(kwargs, key):
    with pytest.raises(ScenarioError, match=rf"^{key}:"):
        Scenario(**kwargs)


def test_reference_error_reports_where_the_path_leaves():
    with pytest.raises(ScenarioError, match=r"radius 0\.\d{3} m at t = \d+\.\d{3} s"):
        Scenario(reference=ReferenceSpec(center=(-0.3, 0.1), radius=0.3))


def test_singular_start_of_three_links():
    lengths = (0.4, 0.3, 0.2)
    q0 = (0.3, 0.0, 0.0)  # stretched out: J has rank 1
    assert KinematicsFunctions(lengths).manipulability(q0) < 1e-8
    with pytest.raises(ScenarioError, match=r"^arm\.q0:.*singular"):
        ArmSpec(link_lengths=lengths, q0=q0)


def test_direct_camera_rejects_physical_fields():
    with pytest.raises(ScenarioError, match=r"^camera\.depth:"):
        CameraSpec(alpha=-400.0, depth=2.0)


def test_replace_with_unknown_key_names_it():
    with pytest.raises(ScenarioError, match=r"^camera\.focus:"):
        Scenario.paper().replace(camera={"focus": 1.0})


def test_replace_with_unknown_section_is_a_type_error_naming_it():
    # A keyword that is no section is a caller's slip (a TypeError, as Python's
    # own for an unknown keyword); a key or value of a section is the
    # scenario's to refuse (a ScenarioError), as a file's would be.
    s = Scenario.paper()
    with pytest.raises(TypeError, match=r"^replace: unrecognized keyword 'cmaera'") as info:
        s.replace(camera={"theta_deg": 60.0}, cmaera={"theta_deg": 60.0})
    assert not isinstance(info.value, ScenarioError)
    assert "camera, arm, reference" in str(info.value)
    with pytest.raises(ScenarioError, match=r"^camera: expected a CameraSpec"):
        s.replace(camera=ArmSpec())


def test_three_link_kinematic_arm_needs_no_joint_gains():
    s = Scenario(arm=ArmSpec(link_lengths=(0.4, 0.3, 0.2), q0=(0.3, 0.5, 0.5)))
    assert s.arm.n == 3


def test_ordered_sequences_are_accepted():
    arm = ArmSpec(link_lengths=np.array([0.3, 0.21]), q0=[2.0, -1.5])
    assert arm.link_lengths == (0.3, 0.21) and arm.q0 == (2.0, -1.5)


@pytest.mark.parametrize(
    "kwargs",
    [{"max_steps": 0}, {"max_steps": 1.5}, {"max_links": True}, {"max_gain": float("inf")}],
)
def test_limits_are_checked(kwargs):
    from visctrl.scenario.bounds import Limits

    with pytest.raises(ScenarioError, match=rf"^limits\.{next(iter(kwargs))}:"):
        Limits(**kwargs)


def test_limits_name_how_to_raise_them():
    with pytest.raises(ScenarioError, match=r"max_steps.*VISCTRL_LIMITS"):
        SimulationSpec(duration=1e9)


def test_a_lower_bound_is_lowered_not_raised():
    with pytest.raises(ScenarioError, match=r"limits\.min_alpha; lower it with VISCTRL_LIMITS"):
        CameraSpec(scale=1e-300)


def test_ipopt_counts_no_more_iterations_than_a_32_bit_integer():
    from visctrl.scenario.bounds import Limits

    assert Limits(max_iterations=2**31 - 1).max_iterations == 2**31 - 1
    with pytest.raises(ScenarioError, match=r"^limits\.max_iterations: at most 2147483647"):
        Limits(max_iterations=2**32)


@pytest.mark.parametrize("text", ["max_steps=-1", "max_steps=1.5", "max_cameras=inf"])
def test_a_bad_limit_in_the_environment_is_named(monkeypatch, text):
    monkeypatch.setenv("VISCTRL_LIMITS", text)
    name = text.split("=")[0]
    with pytest.raises(
        ScenarioError, match=rf"^VISCTRL_LIMITS: {name}: expected a whole number > 0"
    ):
        Scenario.paper()


def _hinted_limits() -> set[str]:
    """Every limit a refusal in the package's source names: its hints and its counts."""
    import visctrl

    root = Path(visctrl.__file__).parent
    text = "\n".join(f.read_text() for f in root.rglob("*.py"))
    calls = re.findall(r"limit_hint\(\s*[\"'](\w+)[\"']", text)
    calls += re.findall(r"check_count\((?:[^()]|\([^()]*\))*?,\s*[\"'](\w+)[\"']\s*,", text)
    calls += re.findall(r"_at_most\([^)]*?[\"'](\w+)[\"']", text)
    calls += re.findall(r"_bounded_vector\([^)]*?[\"'](\w+)[\"'],\s*[\"'][^\"']*[\"']\s*\)", text)
    calls += re.findall(r"limits\.(\w+)\s*=", text)  # "limits.NAME = ..." in a message
    calls += re.findall(r"limits\(\)\.(\w+)", text)
    return set(calls)


def test_every_limit_a_refusal_names_exists():
    from visctrl.scenario.bounds import Limits

    fields = {f.name for f in dataclasses.fields(Limits)}
    named = _hinted_limits()
    # The search finds the hints it is meant to (a search that found none would pass).
    assert {"max_frame_substeps", "max_cameras", "max_runs", "max_rk4_steps", "max_gain"} <= named
    assert named <= fields, sorted(named - fields)


def test_the_limits_table_of_the_docs_has_every_limit():
    from visctrl.scenario.bounds import Limits

    text = (Path(__file__).resolve().parents[1] / "docs" / "scenario.md").read_text()
    table = text.split("## Limits", 1)[1].split("\n\n")[2]
    rows = re.findall(r"^\| `(\w+)` \| ([^|]+) \|", table, flags=re.M)
    assert [name for name, _ in rows] == [f.name for f in dataclasses.fields(Limits)]


def test_a_hint_of_no_limit_is_a_bug_of_its_own():
    from visctrl.scenario.bounds import limit_hint

    with pytest.raises(ValueError, match=r"^name: 'max_camera' is not a limit"):
        limit_hint("max_camera")


@pytest.mark.parametrize("count", [1001, 10**30, math.inf, math.nan])
def test_check_count_refuses_past_the_limit_by_the_key_given(count):
    from visctrl.scenario.bounds import check_count

    refusal = (
        r"^cameras\[\]: .* cameras, more than 1000 \(fewer, please; limits\.max_cameras; raise"
    )
    with pytest.raises(ScenarioError, match=refusal) as err:
        check_count("cameras[]", count, "max_cameras", "cameras", "fewer, please")
    assert "\n" not in str(err.value)
    assert check_count("cameras[]", 1000, "max_cameras", "cameras") == 1000


def test_too_many_camera_jumps_are_refused_before_they_are_read():
    jumps = [{"at": 0.001 * (i + 1), "theta_deg": float(i % 2)} for i in range(100_000)]
    with pytest.raises(
        ScenarioError, match=r"^camera\.jump: 100000 jumps, more than 1000 .*max_jumps"
    ):
        CameraSpec(jump=jumps)
    assert len(CameraSpec(jump=jumps[:1000]).jump) == 1000


def test_replace_refuses_what_a_file_refuses_and_drops_what_a_switch_leaves():
    s = Scenario.paper()
    # The task frame's center and radius are metres, not pixels.
    with pytest.raises(ScenarioError, match=r"^reference\.center: required when frame = 'screen'"):
        s.replace(reference={"frame": "screen"})
    with pytest.raises(ScenarioError, match=r"^camera\.alpha: give either the physical"):
        s.replace(camera={"alpha": -400.0, "scale": 75000.0})
    with pytest.raises(ScenarioError, match=r"^camera\.beta: give beta together with alpha"):
        s.replace(camera={"beta": (1.0, 2.0)})
    deep = s.replace(camera={"depth": 2.0})
    direct = deep.replace(camera={"alpha": -400.0})  # the physical parameters go
    assert direct.camera.alpha_value == -400.0 and direct.camera.depth == 1.5
    assert direct.replace(camera={"beta": (1.0, 2.0)}).camera.beta == (1.0, 2.0)
    back = direct.replace(camera={"depth": 2.0})  # and alpha, beta the other way
    assert back.camera.alpha is None and back.camera == deep.camera
    assert direct.replace(camera={"alpha": None}).camera == s.camera  # beta goes too
    # A section as to_dict writes it (an unused alpha as None) goes back in.
    for sc in (deep, direct):
        assert sc.replace(camera=sc.to_dict()["camera"]).camera == sc.camera


def test_camera_segments_are_the_camera_without_jumps_then_after_each():
    # A camera without jumps is its own one segment (not made and checked
    # again); with jumps, the first segment is the camera with none.
    still = CameraSpec(theta_deg=12.5, scale=60_000.0, depth=1.2)
    assert still.segments() == [(0.0, dataclasses.replace(still, jump=()))]
    assert still.segments()[0][1] is still
    moved = dataclasses.replace(
        still, jump=[{"at": 1.0, "theta_deg": 40.0}, {"at": 2.0, "depth": 1.4}]
    )
    (t0, first), (t1, after), (t2, last) = moved.segments()
    assert (t0, t1, t2) == (0.0, 1.0, 2.0)
    assert first == still and first.jump == ()
    assert after == dataclasses.replace(still, theta_deg=40.0)
    assert last == dataclasses.replace(still, theta_deg=40.0, depth=1.4)
    assert_allclose(moved.xi_at([0.5, 1.5, 2.5]), [still.xi, after.xi, last.xi], rtol=0, atol=0)
