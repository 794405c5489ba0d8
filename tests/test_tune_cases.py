"""Settled error, joint-loop damping and starts of a tuning, checked against their definitions."""

import dataclasses
import importlib
import math

import numpy as np
import pytest

import visctrl as vc
from visctrl.cli.app import main
from visctrl.errors import TuneError
from visctrl.model.kinematics import joint_inertias, kinematics_functions
from visctrl.run.metrics import tracking_error
from visctrl.tuning import GainTuner, TuneOptions, TuneProblem, random_starts, theta_cameras
from visctrl.tuning.check import damping_peaks, damping_ratio, settled_error
from visctrl.tuning.exchange import violators
from visctrl.tuning.report import scenario_toml, start_check_text, tune_report

DYN = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.2})
FAST = TuneOptions(baselines=False, jit=False, max_iter=200)


def _paper_inertia(arm, q):
    # The two-link arm's inertia matrix diagonal, written out (Spong, Hutchinson
    # and Vidyasagar, eq. 7.87): point masses at the centres plus link inertias.
    (l1, _), (c1, c2), (m1, m2), (i1, i2) = (
        arm.link_lengths,
        arm.com_lengths,
        arm.masses,
        arm.inertias,
    )
    m11 = m1 * c1**2 + m2 * (l1**2 + c2**2 + 2 * l1 * c2 * math.cos(q[1])) + i1 + i2
    return np.array([m11, m2 * c2**2 + i2])


def test_joint_inertias_are_the_inertia_matrix_diagonal_written_out():
    arm = vc.Scenario.paper("dynamic").arm
    f = joint_inertias(arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias)
    rng = np.random.default_rng(3)
    for q in rng.uniform(-math.pi, math.pi, (5, 2)):
        np.testing.assert_allclose(np.array(f(q)).ravel(), _paper_inertia(arm, q), rtol=1e-13)


def test_the_damping_row_is_the_joint_loops_ratio_at_every_sample():
    # The rollout's damping rows against kp M_jj(q(t)) / kv^2 from its own q(t),
    # and the full-resolution check's least ratio against the same from the run.
    problem = TuneProblem(DYN, gains=("kp", "kv"), limits={"damping": 0.5})
    tuner = GainTuner(problem, FAST)
    J, Z = tuner.values(tuner.g0)
    assert [r[0] for r in tuner.rows] == ["damping", "damping"]
    sc = problem.scenario
    run = vc.simulate(sc, backend="compiled")
    full = damping_peaks(sc, run.signals)
    arm = sc.arm
    q = np.vstack([run.signals["q[0]"], run.signals["q[1]"]])
    written_out = np.array([_paper_inertia(arm, qk) for qk in q.T]).T
    ratio = np.array(sc.robot.kp)[:, None] * written_out / np.array(sc.robot.kv)[:, None] ** 2
    np.testing.assert_allclose(full, ratio.max(axis=1), rtol=1e-12)
    # The tuning grid's samples are fewer; the peak is where the arm starts.
    np.testing.assert_allclose(tuner.peaks(Z)["damping"][:, 0], full, rtol=1e-6)
    kp, kv = np.array(sc.robot.kp), np.array(sc.robot.kv)
    zeta = kv / (2 * np.sqrt(kp * written_out.max(axis=1)))
    np.testing.assert_allclose(damping_ratio(full), zeta, rtol=1e-12)


def test_a_damping_limit_is_met_on_python_control():
    # The paper's joint PD is overdamped (zeta about 1.9 and 2.0); ask for more
    # than it has and check the tuned loop on the fused python-control system.
    limits = {"tau": 20000.0, "damping": 2.5}
    problem = TuneProblem(DYN, gains=("kp", "kv"), limits=limits)
    r = GainTuner(problem, FAST).solve()
    assert r.success and r.feasible, r.status
    run = vc.simulate(r.scenario, backend="fused")
    zeta = damping_ratio(damping_peaks(r.scenario, run.signals))
    assert np.all(zeta >= 2.5 * (1 - 1e-3)), zeta
    assert np.all(np.array(r.after["per_camera"][0]["zeta_min"]) >= 2.5 * (1 - 1e-3))
    assert min(r.after["peaks"]["damping"]) == pytest.approx(zeta.min(), rel=1e-3)


def test_the_settled_error_holds_over_the_whole_window_on_python_control():
    # The terminal limit alone lets the error pass through the bound at the end;
    # over a window it stays below it from the window's start on.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.3})
    limits = {"u": 10.0, "err_final": 20.0}
    # Each screen axis on its own: on 0.3 s the ISE hardly moves with one K0 factor,
    # which IPOPT climbs for hundreds of iterations; the window is the subject here.
    r = vc.tune(
        s, gains=("k1", "k0"), limits=limits, settle=0.1, shared=(), options=FAST, bumpless=False
    )
    assert r.success and r.feasible, r.status
    run = vc.simulate(r.scenario, backend="fused")
    t = run.signals["time"] if "time" in run.signals else r.scenario.simulation.time
    e = tracking_error(run.signals)
    window = t >= t[-1] - 0.1 - 1e-12
    assert e[window].max() <= 20.0 * 1.005
    assert r.after["per_camera"][0]["err_settled"] == pytest.approx(e[window].max(), rel=1e-6)
    assert settled_error(t, e**2, 0.1) == pytest.approx(e[window].max(), rel=1e-12)
    # The rollout's constrained samples are exactly those of the window.
    tuner = GainTuner(
        TuneProblem(s, gains=("k1", "k0"), limits=limits, settle=0.1, bumpless=False), FAST
    )
    tail = tuner.time[tuner.program.tail]
    assert tail[0] >= tuner.time[-1] - 0.1 - 1e-12 and tail[-1] == tuner.time[-1]
    before = tuner.time[: tuner.program.tail[0]]
    assert before.size and before[-1] < tuner.time[-1] - 0.1


@pytest.mark.parametrize(
    "settle, match",
    [
        (0.2, r"^settle: expected seconds in \[0, 0.2\) \(the run's length\), got 0.2$"),
        (-1.0, r"^settle: expected seconds in \[0, 0.2\)"),
        (math.nan, r"^settle: expected seconds"),
        ("1", r"^settle: expected seconds"),
    ],
)
def test_a_settle_outside_the_run_is_refused(settle, match):
    with pytest.raises(TuneError, match=match):
        TuneProblem(DYN, settle=settle)


def test_the_default_settle_is_a_second_or_a_sixth_of_a_short_run():
    assert TuneProblem(vc.Scenario.paper("dynamic")).settle == 1.0
    assert TuneProblem(DYN).settle == pytest.approx(0.2 / 6)


def test_random_starts_reach_the_reference_and_repeat_with_their_seed():
    s = vc.Scenario.paper("dynamic")
    starts = random_starts(s, 5, seed=7)
    assert starts == random_starts(s, 5, seed=7) != random_starts(s, 5, seed=8)
    kin = kinematics_functions(s.arm.link_lengths)
    for q in starts:
        assert len(q) == 2 and kin.manipulability(q) > 1e-3
    with pytest.raises(TuneError, match=r"^random_starts: n must be an integer >= 0"):
        random_starts(s, -1, seed=0)


def test_every_camera_runs_from_every_start_its_own_first():
    s = DYN.replace(arm={"starts": [[1.0, -1.2]]})
    extra = [(2.5, -0.8), (1.0, -1.2)]  # the second is the scenario's own: once
    problem = TuneProblem(s, limits={"tau": 200.0}, cameras=theta_cameras(0, 60, 60),
                          starts=extra)  # fmt: skip
    cases = problem.camera_scenarios()
    assert [(c.camera.theta_deg, c.arm.q0) for c in cases] == [
        (t, q) for t in (0.0, 60.0) for q in ((2.0, -1.5), (1.0, -1.2), (2.5, -0.8))
    ]
    tuner = GainTuner(problem, FAST)
    assert tuner.rollout.cameras == 6


@pytest.mark.parametrize(
    "starts, match",
    [
        ([[1.0]], r"^starts\[0\]: expected 2 values, got 1$"),
        ([[2.0, -1.5], [1.0, 0.0]], r"^starts\[1\]: starts at a singular configuration"),
        ("1,2", r"^starts: expected a list of joint configurations"),
    ],
)
def test_bad_starts_are_refused_naming_them(starts, match):
    with pytest.raises(TuneError, match=match):
        TuneProblem(DYN, starts=starts)


def test_the_start_check_runs_the_tuned_gains_from_starts_not_tuned_for():
    far = (2.5, -0.8)
    problem = TuneProblem(DYN, limits={"tau": 200.0}, cameras=theta_cameras(0, 60, 60),
                          check_starts=[DYN.arm.q0, far], bumpless=False)  # fmt: skip
    assert [(c.camera.theta_deg, c.arm.q0) for c in problem.check_scenarios()] == [
        (t, q) for t in (0.0, 60.0) for q in (DYN.arm.q0, far)
    ]
    # IPOPT takes 170-190 iterations here as the last digit of a limit moves.
    result = GainTuner(problem, dataclasses.replace(FAST, max_iter=400)).solve()
    sc = result.start_check
    assert sc["starts"] == [list(DYN.arm.q0), list(far)] and sc["cameras"] == 2
    # The starts run as tuned.toml runs them: its drives saturate at the limit.
    shipped = result.scenario
    assert result.feasible and shipped.robot.tau_max == (200.0, 200.0)
    # The scenario's own start is the tuned cases' (the torque commanded, which
    # the drives clip where it touched the limit).
    own = np.max(result.after["peaks"]["tau"]) / 200.0 - 1.0
    assert sc["excess"]["tau"][0] == pytest.approx(min(own, 0.0), abs=1e-6)
    # The other, on python-control, at its worst camera, as tuned.toml runs it.
    w = sc["worst"]["tau"]
    at = shipped.replace(camera={"theta_deg": w["theta_deg"]}, arm={"q0": w["q0"]})
    sig = vc.simulate(at, backend="control").signals
    peak = max(np.abs(sig[k]).max() for k in ("tau[0]", "tau[1]"))
    assert max(sc["excess"]["tau"]) == w["excess"] == pytest.approx(peak / 200 - 1, abs=1e-4)
    holds = [e <= sc["tolerance"] for e in sc["excess"]["tau"]]
    assert sc["held"] == sum(holds) and holds[0] and sc["holds"] == holds
    text = start_check_text(result)
    assert text.startswith(f"the limits hold from {sc['held']} of 2 start(s)")


@pytest.mark.parametrize(
    "starts, match",
    [
        ([[1.0]], r"^check_starts\[0\]: expected 2 values, got 1$"),
        ("1,2", r"^check_starts: expected a list of joint configurations"),
    ],
)
def test_bad_check_starts_are_refused_naming_them(starts, match):
    with pytest.raises(TuneError, match=match):
        TuneProblem(DYN, check_starts=starts)


@pytest.mark.parametrize("where", ["the check", "its cases"])
def test_an_interrupt_in_the_start_check_keeps_the_tuning(monkeypatch, where):
    tuner_module = importlib.import_module("visctrl.tuning.tuner")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    if where == "the check":
        monkeypatch.setattr(tuner_module, "start_check", interrupted)
    else:  # while the cases are made, before the check runs
        monkeypatch.setattr(TuneProblem, "check_scenarios", interrupted)
    problem = TuneProblem(DYN, limits={"tau": 200.0}, check_starts=[(2.5, -0.8)])
    with pytest.raises(KeyboardInterrupt) as info:
        GainTuner(problem, FAST).solve()
    partial = info.value.partial
    assert partial.interrupted and partial.start_check == {} and partial.iterations > 0
    assert partial.gains != partial.start
    assert partial.interrupted_in == "start check"
    assert "interrupted in the start check" in tune_report(partial, problem)


def test_violators_take_each_angles_worst_start():
    # Two starts a camera: an angle counts by the worse of its two.
    theta = np.repeat([0.0, 1.0, 2.0, 3.0], 2)
    tau = np.array([-0.5, -0.4, 0.2, -0.1, -0.3, 0.4, -0.2, -0.3])
    check = {"theta_deg": theta, "excess": {"tau": tau}, "failed": []}
    assert violators(check, [], 0.005, 5) == [2.0]
    assert violators(check, [2.0], 0.005, 5) == []


def test_command_line_starts_settle_and_damping(tmp_path, monkeypatch, capsys):
    import importlib

    report = importlib.import_module("visctrl.tuning.report")
    asked = []

    def record(problem, *args, **kwargs):
        asked.append(problem)
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(report, "write_tune", record)
    f = tmp_path / "d.toml"
    f.write_text(scenario_toml(vc.Scenario.paper("dynamic")))
    args = ["tune", str(f), "--tau-max", "200"]
    out = [f"--out={tmp_path / 'o'}"]
    assert main([*args, *out, "--starts", "2", "--seed", "3", "--settle", "0.5",
                 "--damping", "0.7"]) == 130  # fmt: skip
    (p,) = asked
    drawn = random_starts(vc.Scenario.paper("dynamic"), 2 + 8, seed=3)
    # The starts tuned for, then the eight checked by default, one stream.
    assert p.starts == tuple(drawn[:2]) and p.check_starts == tuple(drawn[2:])
    assert p.settle == 0.5 and len(p.camera_scenarios()) == 3
    assert p.limit_vectors()["damping"].tolist() == [0.7, 0.7]
    assert p.limit_vectors()["err_final"].tolist() == [0.05]
    assert (
        main([*args, f"--out={tmp_path / 'p'}", "--damping", "none", "--err-final", "none"]) == 130
    )
    assert len(asked) == 2 and set(asked[-1].limits) == {"tau"}
    assert asked[-1].check_starts == tuple(random_starts(vc.Scenario.paper("dynamic"), 8, 0))
    assert main([*args, f"--out={tmp_path / 'n'}", "--check-starts", "0"]) == 130
    assert asked[-1].check_starts == ()
    # Random cameras bring their own starts from the same seed: none is checked again.
    assert main([*args, f"--out={tmp_path / 'r'}", "--random", "4"]) == 130
    own = [tuple(c.arm.q0) for c in asked[-1].camera_scenarios()]
    checked = asked[-1].check_starts
    assert len(checked) == 8 and not set(map(tuple, checked)) & set(own)
    drawn = random_starts(vc.Scenario.paper("dynamic"), 12, seed=0)
    assert set(own) & set(map(tuple, drawn))  # they would have been drawn again
    assert asked[0].shared == ("k1", "k0") and [e.name for e in asked[0].entries()][:2] == [
        "k1",
        "k0",
    ]
    assert main([*args, f"--out={tmp_path / 'a'}", "--per-axis"]) == 130
    assert asked[-1].shared == () and [e.name for e in asked[-1].entries()][:4] == [
        "k1_0",
        "k1_1",
        "k0_0",
        "k0_1",
    ]
    capsys.readouterr()
    for extra, message in (
        (["--settle", "7"], "--settle: expected seconds in [0, 6)"),
        (["--starts", "-1"], "--starts: must be >= 0, got -1"),
        (["--damping", "0"], "--damping: must be a finite number > 0, got 0.0"),
    ):
        assert main([*args, *out, *extra]) == 2
        assert message in capsys.readouterr().err
    kinematic = tmp_path / "k.toml"
    kinematic.write_text(scenario_toml(vc.Scenario.paper()))
    assert main(["tune", str(kinematic), "--out", str(tmp_path / "k"), "--damping", "0.5"]) == 2
    assert "--damping: needs robot.model = 'dynamic'" in capsys.readouterr().err


def test_screen_axis_gains_are_one_factor_at_their_ratio():
    sc = DYN.replace(controller={"k1": (10.0, 5.0)})
    p = TuneProblem(sc)
    assert p.shared == ("k1", "k0") and [e.name for e in p.entries()] == [
        "k1", "k0", "kp_0", "kp_1", "kv_0", "kv_1"
    ]  # fmt: skip
    assert p.start()[:2].tolist() == [10.0, 25.0]
    tuned = p.with_gains([4.0, 30.0, *p.start()[2:]])
    assert tuned.controller.k1 == (4.0, 2.0) and tuned.controller.k0 == (30.0, 30.0)
    # Per axis on request, or for a gain named by its axis.
    assert [e.name for e in TuneProblem(sc, shared=()).entries()][:2] == ["k1_0", "k1_1"]
    assert [e.name for e in TuneProblem(sc, gains=("k1_0", "kp")).entries()] == [
        "k1_0", "kp_0", "kp_1"
    ]  # fmt: skip
    with pytest.raises(TuneError, match=r"^shared: 'kp' is not a gain name of gains \(k1\)"):
        TuneProblem(sc, gains=("k1",), shared=("kp",))
    # One axis is no group to share.
    with pytest.raises(TuneError, match=r"^shared: 'k1_0' is not a gain name"):
        TuneProblem(sc, gains=("k1_0", "k1_1"), shared=("k1_0",))
    # The value is the largest start's, the others at their ratio to it (a 0 stays 0).
    zero = TuneProblem(sc.replace(controller={"k0": (0.0, 25.0)}), gains=("k0",))
    assert zero.start().tolist() == [25.0]
    assert zero.with_gains([5.0]).controller.k0 == (0.0, 5.0)
    with pytest.raises(TuneError, match=r"^gains: k0 starts at 0 on every axis"):
        TuneProblem(sc.replace(controller={"k0": (0.0, 0.0)}), gains=("k0",))


def _error_norm(scenario):
    r = vc.simulate(scenario.replace(simulation={"backend": "compiled"}))
    s = r.signals
    return np.hypot(s["xs[0]"] - s["xsd[0]"], s["xs[1]"] - s["xsd[1]"])


def test_one_gain_on_both_screen_axes_gives_the_same_loop_at_every_camera_angle():
    # With the true xi (calibrated law) and K1 = k1 I, K0 = k0 I the joint motion
    # is the task-space error's, which the camera's rotation does not change: the
    # image error's norm is the same at every angle.  Gains that differ between
    # the screen axes turn with the camera.
    sc = vc.Scenario.paper("dynamic").replace(
        controller={"law": "calibrated-pi", "k1": (3.0, 3.0), "k0": (6.0, 6.0)},
        robot={"kp": (1500.0, 300.0), "kv": (150.0, 60.0)},
        simulation={"duration": 1.0},
    )
    at = [_error_norm(sc.replace(camera={"theta_deg": t})) for t in (30.0, 120.0, -100.0)]
    scale = at[0].max()
    for e in at[1:]:
        np.testing.assert_allclose(e, at[0], rtol=0, atol=1e-8 * scale)
    apart = sc.replace(controller={"k1": (3.0, 1.5)})
    a, b = (_error_norm(apart.replace(camera={"theta_deg": t})) for t in (30.0, 120.0))
    assert np.abs(a - b).max() > 1e-2 * scale
