"""Gain tuning: exact derivatives against finite differences, limits met, one-line errors.

The rollouts here are short (a fraction of a second, a few cameras) and run in
CasADi's virtual machine; the paper's full case is ``benchmarks/bench_tune.py``.
"""

import dataclasses
import importlib
import json
import re
import time as _time
import tomllib
import warnings

import numpy as np
import pytest
from conftest import SHORT, assert_nlp_matches, nlp_pair, scenario_file

import visctrl as vc
from visctrl.backends import jit
from visctrl.cli.app import main
from visctrl.errors import TuneError
from visctrl.tuning import (
    GainTuner,
    TuneOptions,
    TuneProblem,
    random_cameras,
    scenario_toml,
    theta_cameras,
    tune,
    tune_report,
    tuning_grid,
    write_tune,
)

DYN = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.3})
FAST = TuneOptions(baselines=False, jit=False, max_iter=200)


def _central_jacobian(tuner, g0, h=1e-4):
    """d(J, Z)/d(log g) by central differences."""
    cols = []
    for i in range(g0.size):
        up, dn = g0.copy(), g0.copy()
        up[i] *= np.exp(h)
        dn[i] *= np.exp(-h)
        (Ju, Zu), (Jd, Zd) = tuner.values(up), tuner.values(dn)
        cols.append(np.concatenate([Ju, Zu.ravel()]) - np.concatenate([Jd, Zd.ravel()]))
    return np.column_stack(cols) / (2 * h)


@pytest.mark.parametrize("objective, effort", [("ise", 0.0), ("itae", 1e-4)])
def test_gradients_match_central_differences(objective, effort):
    # Objective and every limited signal at every sample, in the log-gains.
    problem = TuneProblem(
        DYN.replace(simulation={"duration": 0.2}),
        objective=objective,
        effort=effort,
        limits={"tau": 200.0, "dq": 5.0, "u": 0.5, "err_final": 1.0},
        cameras=theta_cameras(-90, 90, 180),
        bumpless=False,
    )
    _check_gradients(GainTuner(problem, FAST))


def test_gradients_of_the_damping_rows_from_several_starts_match_central_differences():
    # The damping rows read the joint PD's gains and the arm's inertia along q(t);
    # every camera runs from two starts; the settled error is a window of samples.
    # K1 starts unequal on the two screen axes: one factor moves both, at their ratio.
    problem = TuneProblem(
        DYN.replace(simulation={"duration": 0.2}, controller={"k1": (10.0, 6.0)}),
        limits={"tau": 200.0, "err_final": 1.0, "damping": 0.5},
        cameras=theta_cameras(-90, 90, 180),
        starts=[(1.0, -1.2)],
        settle=0.05,
        bumpless=False,
    )
    tuner = GainTuner(problem, FAST)
    assert len(tuner.cameras) == 4 and [r[0] for r in tuner.rows].count("damping") == 2
    assert tuner.names[:2] == ["k1", "k0"]
    _check_gradients(tuner)


@pytest.mark.parametrize("threads", [2, 3])
def test_the_cameras_rollouts_on_threads_are_the_serial_ones_bit_for_bit(monkeypatch, threads):
    # Three cameras: on two threads the map pads a share; on three, one each.
    rollout = importlib.import_module("visctrl.tuning.rollout")
    problem = TuneProblem(DYN, limits={"tau": 200.0}, cameras=theta_cameras(-120, 120, 120))
    out = {}
    for n in (1, threads):
        monkeypatch.setattr(rollout, "_threads", lambda cameras, n=n: n)
        ro = GainTuner(problem, FAST).rollout
        inner = [f.name() for f in ro.function.find_functions() if f.class_name() == "ThreadMap"]
        assert [name.startswith(f"threadmap{n}_") for name in inner] == [True] * (n > 1)
        J, Z = ro.values(problem.start())
        sens = [np.array(v) for v in ro.sensitivities()(problem.start(), *ro.data)]
        out[n] = [J, Z, *sens]
    for a, b in zip(out[1], out[threads], strict=True):
        np.testing.assert_array_equal(a, b)


def _check_gradients(tuner, *, peak_atol=0.0):
    """The tuner's exact derivatives against central differences.

    ``peak_atol``: the arg-max sample's row is compared to that fraction of its
    largest component as well as to 1e-5 of each (where the peak is early in
    the run, the identifier's estimate from tiny integrals leaves the samples a
    rounding noise that central differences cannot resolve in the small ones).
    """
    import casadi as ca

    g0 = tuner.g0
    y = ca.MX.sym("y", g0.size)
    J, Z = tuner.evaluate(ca.exp(y))
    jac = ca.Function("exact_jacobian", [y], [ca.jacobian(ca.vertcat(ca.vec(J), ca.vec(Z.T)), y)])
    exact = np.array(jac(np.log(g0)))
    fd = _central_jacobian(tuner, g0)
    nc = len(tuner.cameras)
    # The objective of each camera, row by row.
    for c in range(nc):
        np.testing.assert_allclose(exact[c], fd[c], rtol=1e-5, atol=1e-5 * np.abs(exact[c]).max())
    # Each limit's rows (every sample of each joint at each camera), as a block.
    Zrows = exact[nc:].reshape(tuner.nz, nc, -1, g0.size)
    Zfd = fd[nc:].reshape(tuner.nz, nc, -1, g0.size)
    for i, (kind, joint, _) in enumerate(tuner.rows):
        scale = np.abs(Zrows[i]).max()
        assert scale > 0, (kind, joint)
        np.testing.assert_allclose(Zrows[i], Zfd[i], rtol=1e-5, atol=1e-5 * scale)
        # The peak's gradient is that of its sample: checked at the arg-max too.
        k = np.unravel_index(np.argmax(np.abs(Zrows[i]).sum(axis=-1)), Zrows[i].shape[:2])
        row = Zrows[i][k]
        np.testing.assert_allclose(row, Zfd[i][k], rtol=1e-5, atol=peak_atol * np.abs(row).max())


SAMPLED_KIN = vc.Scenario.paper().replace(
    camera={
        "frame_rate": 200.0,
        "latency_frames": 1,
        "noise_px": 0.3,
        "drop_rate": 0.1,
        "quantize": True,
        "seed": 4,
    },
    simulation={"duration": 0.2},
)
SAMPLED_DYN = vc.Scenario.paper("dynamic").replace(
    camera={"frame_rate": 200.0}, simulation={"duration": 0.1}
)


@pytest.mark.parametrize(
    "scenario, limits",
    [
        (SAMPLED_KIN, {"u": 0.5, "err_final": 1.0}),
        (SAMPLED_DYN, {"tau": 200.0, "dq": 5.0}),
    ],
    ids=["kinematic-noisy-late-rounded", "dynamic"],
)
def test_sampled_gradients_match_central_differences(scenario, limits):
    # The rollout is the fused frame map over the frames, noise and lost frames
    # from camera.seed, without the rounding (piecewise constant); the joint
    # PD's gains are the sampled arm's parameters.
    problem = TuneProblem(
        scenario, limits=limits, cameras=theta_cameras(-90, 90, 180), bumpless=False
    )
    tuner = GainTuner(problem, FAST)
    assert np.allclose(np.diff(tuner.time), scenario.camera.frame_period, rtol=1e-12, atol=0)
    noisy = scenario.camera.noise_px > 0
    assert tuner.W.shape[1] == 2 and bool(tuner.W[:2].any()) == noisy
    _check_gradients(tuner)


def test_sampled_rollout_is_the_scenarios_run():
    # Same frames, same noise and lost frames: the tuning objective and peaks
    # are those of the compiled back end's own run (rounding off in both).
    s = SAMPLED_KIN.replace(camera={"quantize": False})
    tuner = GainTuner(TuneProblem(s, gains=("k1", "k0"), limits={"u": 0.5}), FAST)
    J, Z = tuner.values(tuner.g0)
    full = tuner.full_resolution(tuner.g0)
    np.testing.assert_allclose(J[0], full["objective"], rtol=1e-9)
    np.testing.assert_allclose(tuner.peaks(Z)["u"], full["peaks"]["u"], rtol=1e-9)


def test_sampled_tuning_meets_the_limit_on_python_control():
    s = vc.Scenario.paper().replace(camera={"frame_rate": 100.0}, simulation={"duration": 0.5})
    # settle=0: the error's limit at the end only, which the check below reads.
    limits = {"u": 2.0, "err_final": 1.0}
    r = tune(s, gains=("k1", "k0"), limits=limits, settle=0.0, options=FAST, bumpless=False)
    assert r.success and r.feasible, r.status
    assert r.before["peaks"]["u"][0] > 3.0  # the paper's gains are outside the limit
    run = vc.simulate(r.scenario.replace(simulation={"backend": "control"}))
    assert run.metrics["u_peak"] <= 2.0 * 1.005
    # From about 150 px at its largest to within the terminal limit.
    assert run.metrics["err_max"] > 100.0
    assert run.metrics["err_final"] <= 1.0 * 1.005


def test_the_checks_figures_are_those_of_metrics_json():
    # The full-resolution check reads its figures from the run's reductions,
    # each joint's speed among them, as metrics.json has the rest.
    s = DYN.replace(simulation={"duration": 0.1})
    problem = TuneProblem(
        s, gains=("kp",), limits={"tau": 200.0, "dq": 5.0, "err_final": 1.0}, bumpless=False
    )
    cam = GainTuner(problem, FAST).full_resolution(problem.start())["per_camera"][0]
    run = vc.simulate(s, backend="compiled")
    for key in ("err_final", "err_max", "tau_joint_peak"):
        assert cam[key] == pytest.approx(run.metrics[key], rel=1e-12), key
    dq = [np.abs(run.signals[f"dq[{j}]"]).max() for j in range(s.arm.n)]
    assert cam["dq_joint_peak"] == pytest.approx(dq, rel=1e-12)
    assert "dq_joint_peak" not in run.metrics  # metrics.json keeps its keys


def test_grid_lands_on_switch_times_and_end():
    s = vc.Scenario.paper().replace(identifier={"t0": 0.01, "delta": 0.004})
    t = tuning_grid(s, 0.01, 1.2)
    for mark in (0.0, 0.01, 0.014, 6.0):
        assert np.isclose(t, mark, rtol=0, atol=1e-12).any()
    assert np.all(np.diff(t) > 0) and np.diff(t).max() <= 0.01 * (1 + 1e-9)
    # The first step after a switch is about the compiled back end's refined step.
    assert 0.001 / 8 / 1.2 < np.diff(t)[0] <= 0.001 / 8


@pytest.fixture(scope="module")
def tuned_dynamic():
    """The paper's dynamic case over 0.3 s tuned for 200 N m at six cameras, 60 degrees apart."""
    opts = TuneOptions(baselines=False, jit=False, max_iter=300)
    cams = theta_cameras(-150, 150, 60)
    return tune(DYN, limits={"tau": 200.0}, cameras=cams, options=opts, bumpless=False)


def test_torque_limit_met_on_the_grid_and_at_full_resolution(tuned_dynamic):
    r = tuned_dynamic
    assert r.success, r.status
    assert r.feasible
    # The tuned scenario runs as an arm whose drives saturate at the limit, as tuned.toml.
    assert r.scenario.robot.tau_max == (200.0, 200.0)
    peaks = np.array([c["tau_joint_peak"] for c in r.after["per_camera"]])
    assert peaks.shape == (6, 2)
    assert peaks.max() <= 200.0 * 1.005
    before = np.array([c["tau_joint_peak"] for c in r.before["per_camera"]])
    assert before.max() > 1e4  # the paper's gains are far outside the limit
    assert r.baselines["ipopt"]["max_violation"] <= 1e-6
    # The per-iteration history starts far outside the limit and ends inside it.
    assert r.history[0]["max_violation"] > 100 and r.history[-1]["max_violation"] <= 1e-6
    assert r.iterations > 0


def test_tuned_scenario_on_python_control_outside_the_set(tuned_dynamic):
    # Simulated by python-control at cameras between those of the set.
    tuned = tuned_dynamic.scenario.replace(robot={"tau_max": None})
    for theta in (-120.0, 0.0, 60.0):
        run = vc.simulate(tuned.replace(camera={"theta_deg": theta}, simulation={"rtol": 1e-8}))
        tau = np.vstack([run.signals["tau[0]"], run.signals["tau[1]"]])
        assert np.abs(tau).max() <= 200.0 * 1.02


def test_evaluations_to_an_iteration_replay_the_round():
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    import time

    t0 = time.perf_counter()
    tuner = GainTuner(TuneProblem(s, gains=("k1", "k0"), limits={"u": 1.0}), FAST)
    r = tuner.solve()
    total = time.perf_counter() - t0
    # The tuning's wall time counts the building of the rollout too.
    assert tuner.build_s > 0 and tuner.build_s + r.baselines["ipopt"]["wall_s"] <= r.wall_s <= total
    n = r.rounds[0]["iterations"]
    # No restoration here: a row per iteration and one for the start.
    assert n > 3 and [h["iteration"] for h in r.history if h["round"] == 0] == list(range(n + 1))
    walls = [h["wall_s"] for h in r.history]
    assert np.all(np.diff(walls) > 0) and walls[-1] <= r.baselines["ipopt"]["wall_s"]
    counts = [tuner.evaluations_to(r, 0, k) for k in (0, 1, n // 2, n - 1)]
    # A rollout and its derivatives at the start, more with every iteration,
    # and the solve's own count at its end.
    assert counts[0] >= 2 and np.all(np.diff(counts) > 0)
    assert counts[-1] < r.rounds[0]["loop_evaluations"] == tuner.evaluations_to(r, 0, n)
    assert r.baselines["ipopt"]["loop_evaluations"] == r.rounds[0]["loop_evaluations"]


def test_evaluations_to_a_history_row_stop_the_replay_there_through_restorations():
    # Far outside the limit IPOPT restores feasibility, and its callback then
    # comes once more than its iteration count: a history row is a callback.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    # About 160 iterations, a count that moves by a tenth with the last digit.
    roomy = dataclasses.replace(FAST, max_iter=400)
    tuner = GainTuner(TuneProblem(s, gains=("k1", "k0"), limits={"u": 0.1}), roomy)
    r = tuner.solve()
    rows = [h for h in r.history if h["round"] == 0]
    assert r.success and len(rows) > r.rounds[0]["iterations"] + 1
    gains = np.array([h["gains"] for h in rows])
    k = len(rows) - 3  # past every restoration
    replay = []
    _, _, (_, stats, _), _ = tuner._round({"u": 1.0}, None, replay, None, 0, 0.0, stop_after=k)
    # The replay stops at that row, on the same iterates.
    assert len(replay) == k + 1 and np.array_equal([h["gains"] for h in replay], gains[: k + 1])
    assert stats["return_status"] == "User_Requested_Stop"
    # Its count is what evaluations_to gives for that row: IPOPT's own calls
    # that run the rollout, one camera each, with and without derivatives (the
    # objective is the epigraph variable: its calls run none).
    calls = stats["n_call_nlp_g"] + stats["n_call_nlp_jac_g"]
    assert stats["n_call_nlp_f"] > 0 and stats["n_call_nlp_grad_f"] > 0
    assert tuner.evaluations_to(r, 0, k) == calls
    counts = [tuner.evaluations_to(r, 0, j) for j in (k - 1, k, len(rows) - 1)]
    assert counts[0] < counts[1] < counts[2] == r.rounds[0]["loop_evaluations"]
    for bad in (-1, len(rows)):
        with pytest.raises(ValueError, match="iteration: expected 0"):
            tuner.evaluations_to(r, 0, bad)


def test_worst_case_is_no_worse_at_its_worst_camera():
    cams = theta_cameras(-90, 90, 90)
    args = dict(gains=("k1", "k0"), limits={"u": 1.0}, cameras=cams, options=FAST)
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    total = tune(s, **args)
    worst = tune(s, worst_case=True, **args)
    assert total.success and worst.success, (total.status, worst.status)
    t = GainTuner(TuneProblem(s, gains=("k1", "k0"), limits={"u": 1.0}, cameras=cams), FAST)
    J_sum = t.values(np.array(list(total.gains.values())))[0]
    J_worst = t.values(np.array(list(worst.gains.values())))[0]
    assert J_worst.max() <= J_sum.max() * (1 + 1e-6)
    assert J_sum.sum() <= J_worst.sum() * (1 + 1e-6)


def test_baselines_are_reported_beside_ipopt():
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    # IPOPT creeps along a flat valley here (about 280 iterations, a count
    # that moves by a tenth with the last digit of the rollout): room for it.
    opts = TuneOptions(jit=False, grid_points=4, max_evals=300, max_iter=600)
    r = tune(s, gains=("k1", "k0"), limits={"u": 1.0}, options=opts)
    b = r.baselines
    assert set(b) == {"ipopt", "grid", "nelder-mead"}
    assert b["grid"]["points"] == 16 and b["grid"]["loop_evaluations"] == 16
    assert b["grid"]["feasible"]
    # IPOPT's point meets the limit and is no worse than the grid's best feasible one.
    assert b["ipopt"]["max_violation"] <= 1e-6
    assert b["ipopt"]["objective"] <= b["grid"]["objective"] * (1 + 1e-6)
    nm = b["nelder-mead"]
    assert 0 < nm["loop_evaluations"] <= 310  # maxfev, give or take a step
    # Its count is its own evaluations (one camera each here), each in its trace.
    assert nm["loop_evaluations"] == len(nm["trace"]) == nm["trace"][-1][0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"gains": ("k2",)}, r"gains: unknown gain 'k2'"),
        ({"gains": ("kp_5",)}, r"gains: 'kp_5' is not a gain"),
        ({"gains": ("k1", "k1_0")}, r"gains: k1_0 is named twice"),
        ({"bounds": {"k1": (5.0, 1.0)}}, r"bounds.k1: lower bound 5 above the upper 1"),
        ({"bounds": {"k1": (0.0, 1.0)}}, r"bounds.k1: lower bound must be > 0"),
        ({"bounds": {"kq": (1.0, 2.0)}}, r"bounds: 'kq' is not a tuned gain"),
        ({"limits": {"tau": -1.0}}, r"limits.tau: must be finite and > 0"),
        ({"limits": {"torque": 1.0}}, r"limits: unknown 'torque'"),
        ({"limits": {"tau": [1.0, 2.0, 3.0]}}, r"limits.tau: expected 1 or 2 values"),
        ({"objective": "iae"}, r"objective: unknown 'iae'"),
        ({"effort": -1.0}, r"effort: must be >= 0"),
        ({"cameras": []}, r"cameras: the set is empty"),
        ({"cameras": [{"depth": 0.001}]}, r"cameras\[0\]: camera.depth"),
        ({"cameras": ["x"]}, r"^cameras\[0\]: expected a CameraSpec or a mapping"),
        ({"limits": {"tau": "200"}}, r"limits.tau: expected numbers, got '200'"),
        ({"limits": {"tau": True}}, r"limits.tau: expected numbers, got True"),
        ({"worst_case": "yes"}, r"worst_case: expected True or False, got 'yes'"),
        # Numbers the NLP cannot hold: an effort that overflows the objective,
        # limits whose squares or scales overflow, gains no scenario takes.
        ({"effort": 1e308}, r"^effort: 1e\+308 is beyond 1e\+09 \(limits\.max_gain"),
        ({"span": 1e300}, r"^span: 1e\+300 is beyond 1e\+09"),
        ({"bounds": {"kp": (1.0, 1e300)}}, r"^bounds\.kp: 1e\+300 is beyond 1e\+09"),
        ({"limits": {"tau": 1e300}}, r"^limits\.tau: 1e\+300 is outside \[1e-09, 1e\+09\]"),
        ({"limits": {"u": 1e-300}}, r"^limits\.u: 1e-300 is outside \[1e-09, 1e\+09\]"),
        ({"limits": {"tau": (200.0, 1e-300)}}, r"^limits\.tau: 1e-300 is outside"),
    ],
)
def test_bad_requests_are_one_line_errors(kwargs, match):
    with pytest.raises(TuneError, match=match) as err:
        TuneProblem(vc.Scenario.paper("dynamic"), **kwargs)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: theta_cameras(0, 10, 0), r"^theta_cameras: need stop >= start and step > 0"),
        (lambda: theta_cameras(0, 1e9, 1e-3), r"^theta_cameras: .* cameras, more than 1000"),
        (lambda: theta_cameras(0, 1e300, 1e-10), r"^theta_cameras: too many cameras, more than"),
        (
            lambda: random_cameras(vc.Scenario.paper(), 10**9, 1),
            r"^random_cameras: 1000000000 cameras, more than 1000 \(limits\.max_cameras",
        ),
        (lambda: random_cameras(vc.Scenario.paper(), 0, 1), r"^random_cameras: --random: need"),
        (lambda: random_cameras(vc.Scenario.paper(), 2, -1), r"^random_cameras: seed must be"),
    ],
)
def test_camera_sets_name_the_function_in_their_errors(call, match):
    with pytest.raises(TuneError, match=match):
        call()


def test_kinematic_loop_has_no_joint_gains_or_torques():
    with pytest.raises(TuneError, match=r"gains: 'kp' is not a gain of this scenario's loop"):
        TuneProblem(vc.Scenario.paper(), gains=("kp",), limits={})
    with pytest.raises(TuneError, match=r"limits.tau: needs robot.model = 'dynamic'"):
        TuneProblem(vc.Scenario.paper(), limits={"tau": 1.0})


def test_tune_takes_a_scenario_file_and_a_span(tmp_path):
    opts = TuneOptions(baselines=False, jit=False, max_iter=30)
    f = scenario_file(tmp_path)
    r = tune(f, gains=("k1",), limits={"u": 1.0}, span=2.0, options=opts, bumpless=False)
    start = np.array(list(r.start.values()))
    ratio = np.array(list(r.gains.values())) / start
    assert np.all((ratio >= 0.5 * (1 - 1e-9)) & (ratio <= 2.0 * (1 + 1e-9)))
    with pytest.raises(TypeError, match="scenario: expected a Scenario or the path"):
        tune(3)


def test_the_limit_excess_is_in_each_quantitys_own_units():
    # The command and the final error are constrained by their squares; their
    # excess is told in m/s and px, as the torque's is in N m.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    limits = {"u": 1.0, "err_final": 1e-3}
    t = GainTuner(TuneProblem(s, gains=("k1",), limits=limits, bumpless=False), FAST)
    _, Z = t.values(t.g0)
    over = [t.peaks(Z)[k].max() / v for k, v in limits.items()]
    assert min(over) > 2.0
    assert t.violation(Z) == pytest.approx(max(over) - 1.0, rel=1e-12)
    # The progress lines read IPOPT's constraint values the same way.
    rows = []
    t.solve(progress=rows.append)
    assert rows[0]["gains"] == pytest.approx(t.g0.tolist(), rel=1e-12)
    assert rows[0]["max_violation"] == pytest.approx(max(over) - 1.0, rel=1e-9)


def test_bounds_that_leave_out_the_start_are_told():
    with pytest.warns(UserWarning, match=r"^bounds: the start of kp_0, kp_1 is outside its bounds"):
        TuneProblem(DYN, bounds={"kp": (1.0, 10.0)})
    # Through tune(), at the caller's line, once, and the baselines start inside the bounds.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.1})
    opts = TuneOptions(jit=False, max_iter=5, grid_points=2, max_evals=20)
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        tune(s, gains=("k1",), limits={"u": 10.0}, bounds={"k1": (20.0, 40.0)}, options=opts)
    assert [(w.filename, str(w.message)[:30]) for w in told] == [
        (__file__, "bounds: the start of k1 is out"),
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        TuneProblem(DYN, bounds={"kp": (1.0, 1e6)})


def test_a_law_without_the_tuned_gains_is_told_as_such():
    s = vc.Scenario.paper().replace(controller={"law": "transpose-jacobian"})
    match = (
        r"^gains: the loop \('transpose-jacobian' law, kinematic arm\) has none of the gains "
        r"a tuning sets \(k1, k0, kp, kv\)$"
    )
    with pytest.raises(TuneError, match=match):
        TuneProblem(s)


def test_an_infeasible_request_is_reported_with_the_best_point():
    # No k1 makes the command's peak at t = 0 vanish: a limit of 1e-6 m/s cannot be met.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.1})
    opts = TuneOptions(baselines=False, jit=False, max_iter=30, recheck_rounds=0)
    r = tune(s, gains=("k1",), limits={"u": 1e-6}, bounds={"k1": (1.0, 20.0)}, options=opts)
    assert not r.feasible
    assert set(r.gains) == {"k1"}


def test_an_unfinished_round_gives_its_best_iterate():
    # Three iterations cannot converge; the result is the history's best point
    # (inside the limit with the lowest objective, or else the smallest excess),
    # judged here by rolling each iterate out again.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    opts = TuneOptions(baselines=False, jit=False, max_iter=3, recheck_rounds=0)
    problem = TuneProblem(s, gains=("k1", "k0"), limits={"u": 0.5})
    tuner = GainTuner(problem, opts)
    r = tuner.solve()
    assert r.status == "Maximum_Iterations_Exceeded" and not r.success
    keys = []
    for h in r.history:
        J, Z = tuner.values(np.asarray(h["gains"]))
        viol = tuner.violation(Z)
        keys.append((0, J.sum()) if viol <= 1e-3 else (1, viol))
    best = np.asarray(r.history[min(range(len(keys)), key=keys.__getitem__)]["gains"])
    assert np.array(list(r.gains.values())) == pytest.approx(best, rel=1e-12)
    assert r.rounds[0]["gains"] == pytest.approx(best, rel=1e-12)


def _interrupt_at(iteration):
    """A progress callback that sends this process an interrupt at ``iteration``."""
    import os
    import signal

    def progress(row):
        if row["iteration"] == iteration:
            os.kill(os.getpid(), signal.SIGINT)

    return progress


@pytest.fixture
def interrupts():
    # Python's own handler, as a user's terminal has it (whatever the runner set).
    import signal

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    yield
    signal.signal(signal.SIGINT, previous)


def test_an_interrupt_keeps_the_best_point_so_far(tmp_path, interrupts):
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    problem = TuneProblem(s, gains=("k1", "k0"), limits={"u": 0.5})
    opts = TuneOptions(jit=False, max_iter=100)
    with pytest.raises(KeyboardInterrupt) as err:
        write_tune(problem, opts, tmp_path, progress=_interrupt_at(4))
    r = err.value.partial
    assert r.status == "Interrupted" and r.interrupted and not r.success
    # IPOPT stopped there: no more iterations, no second round, no baselines.
    assert 4 <= len(r.history) <= 6 and len(r.rounds) == 1 and set(r.baselines) == {"ipopt"}
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["status"] == "Interrupted" and data["interrupted"]
    assert data["gains"] == pytest.approx(r.gains)
    report = (tmp_path / "tune.md").read_text()
    assert "The tuning was interrupted in IPOPT: the gains are the best point it had" in report
    assert vc.load_scenario(tmp_path / "tuned.toml").controller.k1 == pytest.approx(
        (r.gains["k1"], r.gains["k1"])
    )


def test_an_interrupt_in_the_baselines_keeps_the_tuned_point(monkeypatch):
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    # With starts to check after the baselines: the stop is told as the baselines'.
    problem = TuneProblem(s, gains=("k1", "k0"), limits={"u": 1.0}, check_starts=[(2.1, -1.4)])
    tuner = GainTuner(problem, TuneOptions(jit=False, grid_points=3))

    def stop():
        raise KeyboardInterrupt

    monkeypatch.setattr(tuner, "derivative_free_baseline", stop)
    with pytest.raises(KeyboardInterrupt) as err:
        tuner.solve()
    r = err.value.partial
    assert r.success and r.feasible and r.interrupted and r.interrupted_in == "baselines"
    assert set(r.baselines) == {"ipopt", "grid"} and r.start_check == {}
    report = tune_report(r, problem)
    assert "The tuning was interrupted in the baselines: those it had not finished" in report
    assert r.to_dict()["interrupted_in"] == "baselines"


def test_an_interrupt_as_the_first_round_ends_keeps_its_best_iterate(monkeypatch):
    # A stop after IPOPT's iterates but before the round returns (its
    # teardown) leaves no round record: the iterates seen are checked and the
    # likely best of them kept, not the stop passed on with nothing.
    s = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    problem = TuneProblem(s, gains=("k1", "k0"), limits={"u": 1.0})
    tuner = GainTuner(problem, TuneOptions(jit=False, baselines=False, max_iter=4))
    real = tuner._round

    def ends_interrupted(scale, x0, history, progress, round_, wall):
        real(scale, x0, history, progress, round_, wall)
        raise KeyboardInterrupt

    monkeypatch.setattr(tuner, "_round", ends_interrupted)
    with pytest.raises(KeyboardInterrupt) as err:
        tuner.solve()
    r = err.value.partial
    assert r.interrupted and r.status == "Interrupted" and not r.success
    assert r.interrupted_in == "ipopt"
    seen = [np.asarray(h["gains"]) for h in r.history]
    assert seen and any(np.allclose(list(r.gains.values()), g, rtol=1e-12) for g in seen)
    assert r.rounds == []
    assert "interrupted" in tune_report(r, problem) and r.to_dict()["status"] == "Interrupted"


def _raise_interrupt():
    raise KeyboardInterrupt


def _send_sigterm():
    import os
    import signal

    os.kill(os.getpid(), signal.SIGTERM)


@pytest.mark.parametrize(
    "stop, sigint, code, said",
    [
        # Ctrl-C in a terminal.
        (_raise_interrupt, "default", 130, "visctrl: interrupted"),
        # A background job (SIGINT ignored) stopped by `timeout` or a scheduler.
        (_send_sigterm, "ignored", 143, "visctrl: terminated"),
    ],
)
def test_command_line_stopped_inside_ipopt_keeps_the_best_point_so_far(
    tmp_path, capsys, monkeypatch, stop, sigint, code, said
):
    import signal

    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    real = GainTuner.solve

    def stopped(self, progress=None):
        def report(row):
            progress(row)
            if row["iteration"] == 3:
                stop()

        return real(self, report)

    monkeypatch.setattr(GainTuner, "solve", stopped)
    handler = signal.SIG_IGN if sigint == "ignored" else signal.default_int_handler
    previous = signal.signal(signal.SIGINT, handler), signal.getsignal(signal.SIGTERM)
    try:
        args = ["tune", str(f), "--out", str(out), "--gains", "k1,k0", "--command-max", "0.5"]
        assert main(args) == code
    finally:
        signal.signal(signal.SIGINT, previous[0])
    assert signal.getsignal(signal.SIGTERM) is previous[1]  # put back
    kept = f"; what was finished is in {out}, marked incomplete (status.json)"
    assert capsys.readouterr().err.splitlines()[-1] == said + kept
    data = json.loads((out / "tune.json").read_text())
    # IPOPT stopped there, noted as an interrupt (not as a failed solve): no
    # second round, no baselines.
    assert data["status"] == "Interrupted" and data["interrupted"]
    assert 4 <= len(data["history"]) <= 6 and set(data["baselines"]) == {"ipopt"}
    assert json.loads((out / "status.json").read_text())["complete"] is False


def test_the_command_line_defaults_to_the_librarys_limits(tmp_path, capsys, monkeypatch):
    import importlib

    from visctrl.tuning.problem import default_limits

    module = importlib.import_module("visctrl.tuning.report")
    seen = []

    def record(problem, *args, **kwargs):
        seen.append(dict(problem.limits))
        # An interrupt that CasADi's bindings wrap on its way up is still one.
        raise SystemError("returned a result with an exception set") from KeyboardInterrupt()

    monkeypatch.setattr(module, "write_tune", record)
    f = scenario_file(tmp_path, SHORT + '[robot]\nmodel = "dynamic"\n')
    assert main(["tune", str(f), "--out", str(tmp_path / "o")]) == 130
    assert "visctrl: interrupted" in capsys.readouterr().err
    dyn = {"tau": 200.0, "err_final": 0.05, "damping": 0.5}
    assert seen == [dyn] == [default_limits(vc.Scenario.paper("dynamic"))]
    kinematic = {"err_final": 0.05}
    assert (
        TuneProblem(vc.Scenario.paper()).limits == kinematic == default_limits(vc.Scenario.paper())
    )


def test_scenario_toml_round_trip():
    s = vc.Scenario.paper("dynamic").replace(
        robot={"tau_max": (150.0, 80.0)}, controller={"k1": (3.5, 2.25)}
    )
    assert vc.Scenario.from_dict(tomllib.loads(scenario_toml(s, "a\nb"))) == s


def test_command_line_writes_the_results(tmp_path, capsys):
    f = scenario_file(tmp_path)
    out = tmp_path / "out"
    args = ["tune", str(f), "--out", str(out), "--gains", "k1,k0", "--command-max", "1.0"]
    # IPOPT takes about 47 iterations here, a count that moves by a tenth with
    # the last digit of the rollout: the budget leaves it room.
    args += ["--theta=0:60:60", "--max-iter", "100", "--err-final", "none", "--no-bumpless"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "iteration   0" in err and "iteration   1" in err
    for name in ("tuned.toml", "tune.json", "tune.md", "tune_error.png", "tune_command.png"):
        assert (out / name).is_file(), name
    data = json.loads((out / "tune.json").read_text())
    assert data["success"] and data["feasible"]
    assert {"ipopt", "grid", "nelder-mead"} <= set(data["baselines"])
    assert len(data["after"]["per_camera"]) == 2
    # By default the tuned gains are run from eight starts not tuned for, at each camera.
    checked = data["start_check"]
    assert len(checked["starts"]) == 8 and checked["cameras"] == 2
    assert 0 <= checked["held"] <= 8 and len(checked["excess"]["u"]) == 8
    if checked["held"] < 8:
        assert "they hold only from the starts tuned for" in err
    assert "## Starts not tuned for" in (out / "tune.md").read_text()
    # Every table of tune.md renders: its rows have the header's cells
    # (a limit's label such as \|u\| holds escaped pipes).
    lines = (out / "tune.md").read_text().splitlines()
    first_cells = {x.split("|")[1].strip() for x in lines if x.startswith("|")}
    assert {"theta_deg 0", "theta_deg 60"} <= first_cells  # what sets the cameras apart
    cells = [len(re.split(r"(?<!\\)\|", x)) if x.startswith("|") else 0 for x in lines]
    tables = [i for i, x in enumerate(lines) if x.startswith("|---")]
    assert len(tables) >= 3 and any("\\|u\\|" in lines[i - 1] for i in tables)
    for i in tables:
        k = i + 1
        while k < len(lines) and cells[k]:
            assert cells[k] == cells[i] == cells[i - 1], lines[k]
            k += 1
    tuned = vc.load_scenario(out / "tuned.toml")
    # One factor on both screen axes, which start equal.
    assert tuned.controller.k1 == pytest.approx((data["gains"]["k1"],) * 2)
    assert tuned.controller.k0 == pytest.approx((data["gains"]["k0"],) * 2)
    sim = tmp_path / "sim"
    assert main(["simulate", str(out / "tuned.toml"), "--out", str(sim), "--no-figures"]) == 0
    m = json.loads((sim / "metrics.json").read_text())
    assert m["u_peak"] <= 1.0 * 1.02


@pytest.mark.parametrize(
    "extra, match, status",
    [
        (["--gains", "k9"], "--gains: unknown gain 'k9'", 2),
        (["--gains", "k1,k1"], "--gains: k1_0 is named twice", 2),
        (["--tau-max", "-5"], "--tau-max: must be a finite number > 0, got -5", 2),
        (["--tau-max", "inf"], "--tau-max: must be a finite number > 0, got inf", 2),
        (["--tau-max", "200"], "--tau-max: needs robot.model = 'dynamic'", 2),
        (["--max-iter", "0"], "--max-iter: expected an integer >= 1, got 0", 2),
        (["--theta=10:0:5"], "--theta: need stop >= start", 2),
        (
            ["--check-starts", "0", "--seed", "3"],
            "--seed: applies only with --random, --starts or --check-starts",
            2,
        ),
        (["--check-starts", "-1"], "--check-starts: must be >= 0, got -1", 2),
        # IPOPT counts in 32 bits: 2**32 iterations were none, 2**31 an internal error.
        (["--max-iter", "4294967296"], "--max-iter: 4294967296 iterations, more than 100000", 2),
        (["--max-iter", "2147483648"], "--max-iter: 2147483648 iterations, more than 100000", 2),
        (
            ["--random", "1000000000"],
            "--random: 1000000000 cameras, more than 1000 (limits.max_c",
            2,
        ),
        (["--theta=0:360:1e-9"], "--theta: 360000000001 cameras, more than 1000 (0 to 360 by", 2),
        (["--effort", "1e308"], "--effort: 1e+308 is beyond 1e+09 (limits.max_gain", 2),
        (["--command-max", "1e300"], "--command-max: 1e+300 is outside [1e-09, 1e+09]", 2),
        (["--err-final", "1e-300"], "--err-final: 1e-300 is outside [1e-09, 1e+09]", 2),
    ],
)
def test_command_line_errors_are_one_line(tmp_path, capsys, extra, match, status):
    f = scenario_file(tmp_path)
    code = main(["tune", str(f), "--out", str(tmp_path / "o"), *extra])
    err = capsys.readouterr().err
    assert code == status
    assert match in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "--max-runs" not in err  # an option of visctrl sweep, not of visctrl tune
    assert not (tmp_path / "o").exists()  # found before the folder is made


def test_command_line_refuses_a_coarse_grid_too_large_before_the_folder(tmp_path, capsys):
    f = tmp_path / "d.toml"
    f.write_text(SHORT + "[robot]\nmodel = 'dynamic'\n")
    gains = "kp_0,kp_1,kv_0,kv_1,k1_0,k1_1,k0_0,k0_1"  # 5 points each: 390625 of them
    assert main(["tune", str(f), "--out", str(tmp_path / "o"), "--gains", gains]) == 2
    err = capsys.readouterr().err
    assert err.startswith("visctrl: error: --gains: 390625 points in the coarse grid, more than")
    assert "limits.max_grid_points" in err and not (tmp_path / "o").exists()


def _quick(call, match: str):
    """``call()`` refused with ``match`` within a guard of 5 s: checked before the work."""
    start = _time.perf_counter()
    with pytest.raises(TuneError, match=match) as err:
        call()
    assert _time.perf_counter() - start < 5.0 and "\n" not in str(err.value)


def test_the_default_bounds_stop_where_a_scenario_takes_gains():
    lo, hi = TuneProblem(DYN, gains=("kp",), span=1e6).gain_bounds()
    # kp starts at 20000 and 5000: a factor 1e6 up is beyond limits().max_gain.
    np.testing.assert_array_equal(hi, [1e9, 1e9])
    np.testing.assert_allclose(lo, [0.02, 0.005], rtol=1e-12)


def test_ten_thousand_cameras_are_refused_before_any_is_read():
    cams = [{"theta_deg": float(i % 360)} for i in range(10_000)]
    refusal = r"^cameras: 10000 cameras, more than 1000 \(limits\.max_cameras; raise it"
    _quick(lambda: TuneProblem(DYN, cameras=cams), refusal)
    _quick(lambda: tune(DYN, cameras=cams, options=FAST), refusal)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"max_iter": 2**32}, r"^max_iter: 4294967296 iterations, more than 100000"),
        ({"max_evals": 10**9}, r"^max_evals: 1000000000 evaluations, more than 100000"),
        ({"recheck_rounds": 10**6}, r"^recheck_rounds: 1000000 rounds, more than 100000"),
        ({"grid_points": 10**5}, r"^grid_points: 100000 points a gain, more than 10000"),
        ({"max_iter": 2.0}, r"^max_iter: expected an integer >= 1, got 2.0"),
        ({"recheck_rounds": -1}, r"^recheck_rounds: expected an integer >= 0, got -1"),
    ],
)
def test_option_counts_are_bounded(kwargs, match):
    _quick(lambda: TuneOptions(**kwargs), match)


def test_the_coarse_grid_is_counted_before_anything_is_built(monkeypatch):
    problem = TuneProblem(DYN, gains=("kp_0", "kp_1", "kv_0", "kv_1", "k1_0", "k1_1"))
    monkeypatch.setattr(importlib.import_module("visctrl.tuning.tuner"), "compiled_for", _forbidden)
    refusal = r"^grid_points: 15625 points in the coarse grid, more than 10000 \(5 points a gain"
    _quick(lambda: GainTuner(problem, TuneOptions(jit=False)), refusal)
    # Without the baselines there is no grid to count.
    TuneOptions(baselines=False).check(problem)


@pytest.mark.parametrize(("max_step", "growth"), [(1e-9, 1.15), (1e-300, 1.15), (0.01, 1 + 1e-15)])
def test_a_tuning_grid_too_fine_is_refused_before_it_is_built(max_step, growth):
    s = vc.Scenario.paper().replace(simulation={"duration": 600.0})
    refusal = r"^max_step: .* points in the tuning grid, more than 2000000 .*limits\.max_steps"
    _quick(lambda: tuning_grid(s, max_step, growth), refusal)


def test_the_tuning_grid_count_bounds_the_grid_built():
    from visctrl.backends.compiled import REFINE
    from visctrl.tuning.rollout import _grid_steps

    s = vc.Scenario.paper()
    marks = [0.0, 0.003, 6.0]  # the start, t0 + delta, the end
    h0 = s.simulation.dt / REFINE
    for max_step, growth in [(0.01, 1.15), (1e-4, 1.5), (1.0, 1.01), (0.01, 1.0000001)]:
        built = tuning_grid(s, max_step, growth).size - 1
        counted = sum(
            _grid_steps(b - a, h0, growth, max_step)
            for a, b in zip(marks[:-1], marks[1:], strict=True)
        )
        assert built <= counted <= built + len(marks), (max_step, growth)


def _forbidden(*args, **kwargs):
    raise AssertionError("work started before the request was refused")


def test_command_line_exits_1_when_ipopt_does_not_converge(tmp_path, capsys):
    # Two iterations are not enough; the best point is written all the same.
    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    args = ["tune", str(f), "--out", str(out), "--gains", "k1,k0", "--theta=0:60:60"]
    args += ["--err-final", "none"]  # no limit to miss: a cap on the iterations alone
    assert main([*args, "--max-iter", "2", "--no-baselines", "--no-figures"]) == 1
    err = capsys.readouterr().err.splitlines()[-1]
    assert "tune: IPOPT did not converge (Maximum_Iterations_Exceeded)" in err
    assert "--effort" not in err  # a cap on the iterations is not a runaway
    data = json.loads((out / "tune.json").read_text())
    assert data["status"] == "Maximum_Iterations_Exceeded" and not data["success"]
    assert vc.load_scenario(out / "tuned.toml").controller.k1 == pytest.approx(
        (data["gains"]["k1"], data["gains"]["k1"])
    )


@pytest.mark.parametrize(
    "status, extra, hinted",
    [
        # A sampled loop's KKT systems turn singular as the gains run away.
        ("Restoration_Failed", [], True),
        ("Maximum_Iterations_Exceeded", [], False),  # a cap, not a runaway
        ("Restoration_Failed", ["--command-max", "1"], False),  # a limit held them
    ],
)
def test_command_line_hint_on_a_runaway_follows_ipopts_status(
    tmp_path, capsys, monkeypatch, status, extra, hinted
):
    import importlib
    from types import SimpleNamespace

    module = importlib.import_module("visctrl.tuning.report")

    def ended(problem, options, out, **kwargs):
        per_camera = [{"err_final": 0.01}]
        return SimpleNamespace(
            status=status, iterations=9, feasible=True, success=False, limits=problem.limits,
            before={"objective": 2.0, "per_camera": per_camera},
            after={"objective": 1.0, "per_camera": per_camera, "peaks": {}},
        )  # fmt: skip

    monkeypatch.setattr(module, "write_tune", ended)
    f = scenario_file(tmp_path)
    assert main(["tune", str(f), "--out", str(tmp_path / "o"), *extra]) == 1
    lines = capsys.readouterr().err.splitlines()
    assert f"tune: IPOPT did not converge ({status})" in lines[-1]
    assert ("with no torque, speed or command limit" in lines[-1]) is hinted
    assert lines[0].startswith("visctrl: warning: no torque") is not bool(extra)


def test_command_line_says_when_nothing_but_the_bounds_held_the_gains(tmp_path, capsys):
    # Without its settled-error limit the kinematic arm has none: the ISE falls as the gains grow,
    # until the rollout leaves RK4's stability region and its derivatives overflow.
    f = tmp_path / "k.toml"
    f.write_text(scenario_toml(vc.Scenario.paper().replace(simulation={"duration": 1.0}), "k"))
    out = tmp_path / "o"
    args = ["tune", str(f), "--out", str(out), "--no-baselines", "--no-figures", "--no-bumpless"]
    assert main([*args, "--err-final", "none"]) == 1  # no limit at all
    lines = capsys.readouterr().err.splitlines()
    # Said before the run, and again with the result.
    assert lines[0].startswith(
        "visctrl: warning: no torque, speed or command limit and no --effort"
    )
    err = lines[-1]
    assert "tune: IPOPT did not converge (Invalid_Number_Detected)" in err
    assert "with no torque, speed or command limit and no --effort" in err
    data = json.loads((out / "tune.json").read_text())
    # The gains grew before it stopped, and the best point found is written.
    assert data["gains"]["k1"] > 2 * data["start"]["k1"]
    assert vc.load_scenario(out / "tuned.toml").controller.k1[0] == pytest.approx(
        data["gains"]["k1"]
    )


def test_tau_max_saturates_the_arm_on_both_back_ends():
    s = vc.Scenario.paper("dynamic").replace(
        robot={"tau_max": (150.0, 60.0)}, simulation={"duration": 0.05, "rtol": 1e-9}
    )
    arm = vc.dynamic_arm(s.arm, tau_max=s.robot.tau_max)
    blk = vc.block_of(arm)
    x = np.concatenate([s.arm.q0, [0.3, -0.2]])
    f = blk.dynamics_function
    # Beyond the limit the arm receives the limit itself; inside it, the command.
    high = np.array(f(0, 0, x, [1e4, -1e4], [])[0]).ravel()
    at = np.array(f(0, 0, x, [150.0, -60.0], [])[0]).ravel()
    inside = np.array(f(0, 0, x, [100.0, -50.0], [])[0]).ravel()
    free = vc.block_of(vc.dynamic_arm(s.arm))
    np.testing.assert_allclose(high, at, rtol=1e-14)
    np.testing.assert_allclose(
        inside, np.array(free.dynamics_function(0, 0, x, [100.0, -50.0], [])[0]).ravel(), rtol=1e-14
    )
    ctrl = vc.simulate(s)
    comp = vc.simulate(s, backend="compiled")
    assert np.abs(ctrl.signals["tau[0]"]).max() > 150.0  # the command saturates
    for name in ("q[0]", "q[1]", "dq[0]", "dq[1]"):
        np.testing.assert_allclose(comp.signals[name], ctrl.signals[name], rtol=1e-5, atol=1e-6)
    plain = vc.simulate(s.replace(robot={"tau_max": None}))
    assert np.abs(plain.signals["dq[0]"] - ctrl.signals["dq[0]"]).max() > 1e-2


@pytest.mark.parametrize(
    "robot, match",
    [
        ({"model": "kinematic", "tau_max": (1.0, 1.0)}, "robot.tau_max: torque limits need"),
        ({"model": "dynamic", "tau_max": (1.0, -1.0)}, r"robot.tau_max\[1\]: must be > 0"),
        ({"model": "dynamic", "tau_max": (1.0,)}, "robot.tau_max: expected 2 values"),
    ],
)
def test_tau_max_is_checked(robot, match):
    with pytest.raises(vc.ScenarioError, match=match):
        vc.Scenario.from_dict({"robot": robot})


@pytest.mark.parametrize(
    "scenario, kwargs",
    [
        (DYN.replace(simulation={"duration": 0.1}), {"limits": {"tau": 200.0}}),
        (
            DYN.replace(simulation={"duration": 0.1}),
            {"objective": "itae", "effort": 1e-4, "limits": {"dq": 5.0, "err_final": 1.0}},
        ),
        (vc.Scenario.paper().replace(simulation={"duration": 0.1}), {"limits": {"u": 0.5}}),
        (SAMPLED_KIN, {"effort": 1e-3, "limits": {"u": 0.5, "err_final": 1.0}}),
        (SAMPLED_DYN, {"limits": {"tau": 200.0, "dq": 5.0}}),
        (
            DYN.replace(simulation={"duration": 0.1}),
            {"limits": {}, "worst_case": True, "cameras": theta_cameras(30, 30, 1)},
        ),
        (vc.Scenario.paper().replace(simulation={"duration": 0.1}), {"effort": 1e-3}),
    ],
    ids=[
        "dynamic-tau",
        "dynamic-itae-effort",
        "kinematic-u",
        "sampled-kinematic",
        "sampled-dynamic",
        "dynamic-one-camera-worst-no-limits",
        "kinematic-effort-only",
    ],
)
def test_compiled_jacobian_is_the_rollouts_derivative_in_the_gains(scenario, kwargs):
    # The Jacobian compiled with the rollout (one pass carrying the state's
    # sensitivity to the gains), against CasADi's own Jacobian of the same
    # rollout: the compiled path of GainTuner uses it, the tests above run in
    # the virtual machine.
    import casadi as ca

    problem = TuneProblem(scenario, **{"cameras": theta_cameras(-90, 90, 180), **kwargs})
    tuner = GainTuner(problem, FAST)
    fn = tuner.rollout.function
    # Away from the start, where every gain moves the run.
    args = [ca.DM(tuner.g0 * np.linspace(0.7, 1.3, tuner.g0.size)), *tuner.rollout.data]
    outs = fn(*args)
    ours = tuner.rollout.gain_jacobian()(*args, *outs)
    ins = [ca.MX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
    ref = ca.Function("ref", ins, [ca.jacobian(o, ins[0]) for o in fn.call(ins)])(*args)
    gains_blocks = [ours[j * fn.n_in()] for j in range(fn.n_out())]
    for got, want in zip(gains_blocks, ref, strict=True):
        want = np.array(ca.densify(want))
        assert np.abs(want).max() > 0
        np.testing.assert_allclose(np.array(ca.densify(got)), want, rtol=1e-12, atol=1e-12)
    for j in range(fn.n_out()):  # the data's blocks are structurally zero
        for i in range(1, fn.n_in()):
            assert ours[j * fn.n_in() + i].nnz() == 0


@pytest.mark.parametrize(
    "scenario, kwargs, compiled",
    [
        (
            DYN.replace(simulation={"duration": 0.1}),
            {
                "limits": {"tau": 200.0, "u": 50.0, "err_final": 1.0},
                "worst_case": True,
                "cameras": theta_cameras(-90, 90, 180),
            },
            True,
        ),
        (
            DYN.replace(simulation={"duration": 0.1}),
            {"limits": {"tau": 200.0, "err_final": 1.0}, "cameras": theta_cameras(-90, 90, 180)},
            False,
        ),
        (
            SAMPLED_KIN,
            {"effort": 1e-3, "limits": {"u": 0.5, "err_final": 1.0}, "worst_case": True},
            False,
        ),
        (
            DYN.replace(simulation={"duration": 0.1}),
            {"limits": {}, "worst_case": True, "cameras": theta_cameras(30, 30, 1)},
            False,
        ),
    ],
    ids=[
        "dynamic-worst-compiled",
        "dynamic-sum",
        "sampled-kinematic-worst",
        "one-camera-no-limits",
    ],
)
def test_the_compiled_nlp_gives_ipopt_casadis_own_numbers(scenario, kwargs, compiled):
    # IPOPT solves the compiled NLP (one pass for the constraints and their
    # Jacobian); it must see what CasADi derives from GainTuner.nlp(), bit for
    # bit, sparsity included, so that its path is the same. One case compiled
    # (a compile costs seconds), with every kind of row (a peak, a squared
    # peak, the final error, a block's check) and the worst case; on the
    # others the same functions in CasADi's virtual machine give the same
    # numbers to rounding.

    if compiled and jit.compiler() is None:
        pytest.skip("no C compiler")
    problem = TuneProblem(scenario, **kwargs)
    # The exact formulation; tests/test_tune_constraints.py compares the windows'.
    tuner = GainTuner(problem, dataclasses.replace(FAST, jit=compiled, constraints="exact"))
    scale = {k: 0.9 for k in tuner.limits}  # a recheck round's tightened limits
    nlp, bounds, _ = tuner.nlp(scale)
    par = tuner.program.parameters(tuner.program.setup(scale)[0])
    ref, ours = nlp_pair(nlp, tuner, compiled)
    # The objective is the epigraph variable: its calls run no rollout (nor
    # are they counted as loop evaluations).
    assert ref.get_function("nlp_f").n_instructions() < 5
    assert_nlp_matches(ref, ours, par, bounds, bitwise=compiled)
    if not compiled:
        return
    # And so IPOPT's iterates are the same, round for round.
    runs = []
    for oracle in (tuner.oracle, None):
        tuner.oracle, history = oracle, []
        _, _, (sol, stats, _), _ = tuner._round(scale, None, history, None, 0, 0.0)
        runs.append((np.array(sol["x"]).ravel(), stats["iter_count"], history))
    (x1, n1, h1), (x2, n2, h2) = runs
    np.testing.assert_array_equal(x1, x2)
    assert n1 == n2 > 3
    assert [h["gains"] for h in h1] == [h["gains"] for h in h2]


@pytest.mark.parametrize(
    "scenario, kind, gains, below",
    [
        (DYN, "tau", ("k1", "k0", "kp", "kv"), 8.0),
        # The command's constraint is its squared norm; the guard is on the norm.
        (vc.Scenario.paper().replace(simulation={"duration": 0.2}), "u", ("k1", "k0"), 4.0),
    ],
)
def test_a_trial_point_far_past_the_starts_peak_is_an_evaluation_error(
    scenario, kind, gains, below
):
    # The runaway guard: IPOPT gets NaN for a point whose limited signal peaks
    # past 10 times the start's (the start is past the limit), numbers below.
    import casadi as ca

    tuner = GainTuner(TuneProblem(scenario, gains=gains, limits={kind: 1.0}, bumpless=False), FAST)
    nlp, _, _ = tuner.nlp()
    constraints = ca.Function("constraints", [nlp["x"]], [nlp["g"]])
    start = tuner.peaks(tuner.Z_start)[kind].max()
    assert start > 1.0
    k1 = [tuner.names.index("k1")]
    for factor, runaway in ((below, False), (12.0, True)):
        values = tuner.g0.copy()
        values[k1] *= factor
        _, Z = tuner.values(values)
        assert np.all(np.isfinite(Z))  # the rollout itself runs
        peak = tuner.peaks(Z)[kind].max() / start
        assert (peak > 10) == runaway and peak > 0.9 * factor
        g = np.array(constraints(np.append(np.log(values), 1.0)))
        assert np.isnan(g).any() == runaway


@pytest.mark.parametrize(
    "limits, given, final, warned",
    [
        ({"tau": [200.0]}, 0.002, 2.7, True),
        ({"err_final": [1.0]}, 0.002, 2.7, False),
        # Ten times further off, but settled all the same.
        ({"tau": [200.0]}, 4.7e-11, 0.0044, False),
    ],
)
def test_command_line_warns_when_the_tuned_gains_settle_far_worse(
    tmp_path, capsys, monkeypatch, limits, given, final, warned
):
    # The paper's dynamic case tuned for the torque alone ends about 2.7 px off
    # where its given gains end 0.002 px off (6 s, too long to tune here): the
    # command's report of such a result, from what the tuning returns.
    import importlib
    from types import SimpleNamespace

    module = importlib.import_module("visctrl.tuning.report")

    def tuned(problem, options, out, **kwargs):
        return SimpleNamespace(
            status="Solve_Succeeded", iterations=1, feasible=True, success=True, limits=limits,
            before={"objective": 1.0, "per_camera": [{"err_settled": given}]},
            after={"objective": 2.0, "per_camera": [{"err_settled": final}], "peaks": {}},
        )  # fmt: skip

    monkeypatch.setattr(module, "write_tune", tuned)
    f = scenario_file(tmp_path, SHORT + '[robot]\nmodel = "dynamic"\n')
    assert main(["tune", str(f), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    expected = (
        f"visctrl: warning: the tuned gains end {final:.3g} px off at their worst camera (the "
        f"given ones {given:.3g} px); --err-final PX requires them to settle"
    )
    assert (expected in err) is warned
    assert ("warning: the tuned gains end" in err) is warned


def test_command_line_says_why_the_given_gains_run_failed(tmp_path, capsys, monkeypatch):
    # The given gains on an arm clamped at 150 N m cross a singular
    # configuration: the summary's figures are inf, and a warning says why.
    module = importlib.import_module("visctrl.tuning.report")
    why = "joint_pd: crossed a singular configuration between t = 0.2140 and 0.2150 s"

    def tuned(problem, options, out, **kwargs):
        from types import SimpleNamespace

        return SimpleNamespace(
            status="Solve_Succeeded", iterations=1, feasible=True, success=True, limits={},
            before={"objective": np.inf, "per_camera": [{"error": why}, {"err_final": 0.1}]},
            after={"objective": 2.0, "per_camera": [{"err_final": 0.01}] * 2, "peaks": {}},
        )  # fmt: skip

    monkeypatch.setattr(module, "write_tune", tuned)
    f = scenario_file(tmp_path, SHORT + '[robot]\nmodel = "dynamic"\n')
    assert main(["tune", str(f), "--out", str(tmp_path / "o")]) == 0
    err = capsys.readouterr().err
    assert f"visctrl: warning: the given gains' run fails at 1 of 2 camera(s): {why}" in err
    assert "the tuned gains' run fails" not in err


@pytest.mark.parametrize("grid_met", [True, False])
def test_command_line_points_to_a_grid_point_that_meets_the_limits(
    tmp_path, capsys, monkeypatch, grid_met
):
    module = importlib.import_module("visctrl.tuning.report")

    def tuned(problem, options, out, **kwargs):
        from types import SimpleNamespace

        return SimpleNamespace(
            status="Infeasible_Problem_Detected", iterations=9, feasible=False, success=False,
            limits={"u": [1.0]}, baselines={"grid": {"feasible": grid_met}},
            before={"objective": 1.0, "per_camera": [{"err_final": 0.1}]},
            after={"objective": 2.0, "per_camera": [{"err_final": 0.01}], "peaks": {}},
        )  # fmt: skip

    monkeypatch.setattr(module, "write_tune", tuned)
    f = scenario_file(tmp_path, SHORT)
    assert main(["tune", str(f), "--out", str(tmp_path / "o"), "--command-max", "1"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert err.startswith("visctrl: error: tune: the optimiser could not meet the limits")
    assert err.endswith("meets them on the tuning grid: baselines.grid.gains there") is grid_met


@pytest.mark.parametrize(
    "extra, own, limits",
    [
        ([], None, {"tau": 200.0}),
        (["--err-final", "0.05"], None, {"tau": 200.0, "err_final": 0.05}),
        (["--tau-max", "150", "--err-final", "0.05"], None, {"tau": 150.0, "err_final": 0.05}),
        (["--tau-max", "none", "--err-final", "0.05"], None, {"err_final": 0.05}),
        # One per joint, and the arm's own tau_max as the default.
        (["--tau-max", "150,90", "--speed-max", "3,4"], None, {"tau": [150, 90], "dq": [3, 4]}),
        ([], (120.0, 110.0), {"tau": [120, 110]}),
    ],
)
def test_command_line_keeps_the_default_limits_beside_other_limits(
    tmp_path, monkeypatch, extra, own, limits
):
    tune_module = importlib.import_module("visctrl.tuning.report")
    asked = {}

    def record(problem, *args, **kwargs):
        asked.update({k: list(v) for k, v in problem.limit_vectors().items()})
        raise KeyboardInterrupt  # stop before any work

    monkeypatch.setattr(tune_module, "write_tune", record)
    f = tmp_path / "d.toml"
    f.write_text(tune_module.scenario_toml(DYN.replace(robot={"tau_max": own})))
    main(["tune", str(f), "--out", str(tmp_path / "o"), *extra])
    joints = DYN.arm.n
    # The settled error and the joint PD's damping hold unless given otherwise.
    limits = {"err_final": 0.05, "damping": 0.5, **limits}
    expected = {k: list(v) if isinstance(v, list) else [v] * (1 if k == "err_final" else joints)
                for k, v in limits.items()}  # fmt: skip
    assert asked == expected


@pytest.mark.parametrize("name", ["camera_jump.toml", "real_camera.toml", "paper_dynamic.toml"])
def test_tuned_toml_of_every_example_loads_back_equal(name):
    # tuned.toml is the scenario with the tuned gains: every section, camera
    # jumps (an array of tables) included, must read back as it was.
    tune_module = importlib.import_module("visctrl.tuning.report")
    s = vc.load_scenario(f"examples/{name}")
    for sc in (s, s.replace(camera={"alpha": -400.0})) if not s.camera.jump else (s,):
        text = tune_module.scenario_toml(sc, "header")
        assert vc.Scenario.from_dict(tomllib.loads(text)) == sc


def test_an_error_in_progress_is_passed_on_and_a_bad_progress_or_options_refused():
    problem = TuneProblem(DYN, gains=("k1",))
    with pytest.raises(TypeError, match=r"^options: expected a TuneOptions, got dict"):
        GainTuner(problem, {"max_iter": 3})
    tuner = GainTuner(problem, TuneOptions(baselines=False, jit=False, max_iter=5))
    with pytest.raises(TypeError, match=r"^progress: expected a callable or None, got 5"):
        tuner.solve(5)
    seen = []

    def buggy(row):  # the caller's own bug: not an interrupt, not IPOPT's failure
        seen.append(row["iteration"])
        if len(seen) == 2:
            raise ValueError("my callback bug")

    with pytest.raises(ValueError, match="^my callback bug$"):
        tuner.solve(buggy)
    assert seen == [0, 1]


def test_an_arm_with_its_own_tau_max_is_tuned_to_stay_inside_it():
    own = (150.0, 150.0)
    s = DYN.replace(robot={"tau_max": own})
    assert TuneProblem(s, bumpless=False).limits == {
        "tau": list(own),
        "err_final": 0.05,
        "damping": 0.5,
    }
    problem = TuneProblem(s, limits={"tau": list(own)}, bumpless=False)  # a run too short to settle
    tuner = GainTuner(problem, TuneOptions(baselines=False, jit=False, max_iter=80))
    assert tuner.clamp_left_out
    # The given gains on the clamped arm cross a singular configuration; the
    # rollout without the clamp runs, and the checks run the arm as given.
    assert np.all(np.isfinite(tuner.values(tuner.g0)[0]))
    r = tuner.solve()
    assert not np.isfinite(r.before["objective"])
    assert "singular" in r.before["per_camera"][0]["error"]
    assert r.feasible and r.scenario.robot.tau_max == own
    assert max(r.after["peaks"]["tau"]) <= 150.0 * (1 + tuner.options.recheck_tol)
    run = vc.simulate(r.scenario, backend="compiled")
    assert np.isclose(run.metrics["ise"], r.after["objective"], rtol=1e-6)
    # A limit above the drives' leaves the clamp in: the tuned arm saturates.
    assert not GainTuner(TuneProblem(s, limits={"tau": 300.0}, bumpless=False), FAST).clamp_left_out
    # tune.md gives the failed run's reason; were the tuned gains infeasible, it
    # would point to a feasible point of the grid baseline.
    why = r.before["per_camera"][0]["error"]
    report = tune_report(r, problem)
    assert f"- theta_deg 30, scale 75000, depth 1.5, given gains: {why}" in report
    assert "baselines.grid.gains" not in report
    grid = {"objective": 123.0, "feasible": True, "loop_evaluations": 9, "wall_s": 0.1}
    missed = dataclasses.replace(r, feasible=False, baselines={**r.baselines, "grid": grid})
    assert "(objective 123): `baselines.grid.gains` in tune.json" in tune_report(missed, problem)


def test_tune_md_names_cameras_by_what_sets_them_apart():
    from visctrl.tuning.report import _camera_names

    cams = [{"theta_deg": t, "scale": 75000.0, "q0": [2.0, -1.5]} for t in (-30.0, 30.0)]
    assert _camera_names(cams) == ["theta_deg -30", "theta_deg 30"]
    assert _camera_names(cams[:1]) == ["theta_deg -30, scale 75000"]
    starts = [{**cams[0], "q0": [2.0, -1.5]}, {**cams[0], "q0": [1.0, -1.0]}]
    assert _camera_names(starts) == ["q0 (2, -1.5)", "q0 (1, -1)"]
    seeds = [{**cams[0], "seed": k} for k in (1, 2)]
    assert _camera_names(seeds) == ["seed 1", "seed 2"]


def test_gains_that_break_the_limits_get_no_saturation():
    # Simulating the result's scenario must give the run its `after` describes.
    problem = TuneProblem(DYN, gains=("k1",), limits={"tau": 200.0})
    r = GainTuner(problem, TuneOptions(baselines=False, jit=False, max_iter=1)).solve()
    assert not r.feasible and r.scenario.robot.tau_max is None
    run = vc.simulate(r.scenario)  # the one camera of the set: the scenario's
    peak = max(np.abs(run.signals[f"tau[{i}]"]).max() for i in (0, 1))
    assert peak == pytest.approx(max(r.after["per_camera"][0]["tau_joint_peak"]), rel=0.02)


# ----------------------------------------------------------------------------- a camera range
def test_theta_range_is_every_angle_checked_at_its_resolution():
    r = vc.theta_range(0, 120)
    assert r.working == (0.0, 60.0, 120.0)
    dense = r.dense_angles()
    assert dense[0] == 0.0 and dense[-1] == 120.0 and np.max(np.diff(dense)) <= 1.0 + 1e-12
    fine = vc.theta_range(0, 1, resolution=0.3)
    assert np.max(np.diff(fine.dense_angles())) <= 0.3 and fine.dense_angles().size == 5
    assert r.with_working([40.0, 60.0]).working == (0.0, 40.0, 60.0, 120.0)
    problem = TuneProblem(DYN, cameras=r)
    assert [s.camera.theta_deg for s in problem.camera_scenarios()] == [0.0, 60.0, 120.0]
    assert len(problem.dense_scenarios()) == dense.size
    # A whole turn's ends are one camera: checked once, and three apart to start.
    turn = vc.theta_range(-180, 180)
    assert turn.working == (-180.0, -60.0, 60.0)
    assert turn.dense_angles().size == 360 and turn.dense_angles()[-1] == 179.0


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"start": 10, "stop": 0}, r"^theta_range: need finite start <= stop"),
        ({"start": 0, "stop": 10, "resolution": 2}, r"^theta_range: resolution must be in"),
        ({"start": 0, "stop": 10, "working": [20]}, r"^theta_range: working angles must be"),
        ({"start": 0, "stop": 10, "per_round": 0}, r"^theta_range: per_round must be"),
        (
            {"start": 0, "stop": 360, "resolution": 0.1},
            r"^theta_range: 3600 cameras, more than 1000",
        ),
        ({"start": 0, "stop": 720}, r"^theta_range: 0 to 720 spans 720 degrees, more than a turn"),
    ],
)
def test_theta_range_refuses_bad_arguments(kwargs, match):
    with pytest.raises(TuneError, match=match):
        vc.theta_range(**kwargs)


@pytest.mark.parametrize(
    "theta, match",
    [
        ("0:x", "--theta: expected START:STOP or START:STOP:STEP (degrees), got '0:x'"),
        ("0:1:2:3", "--theta: expected START:STOP or START:STOP:STEP (degrees), got '0:1:2:3'"),
        ("5", "--theta: expected START:STOP or START:STOP:STEP (degrees), got '5'"),
        ("10:0", "--theta: need finite start <= stop, got 10.0, 0.0"),
        ("0:1e6", "--theta: 0 to 1e+06 spans 1e+06 degrees, more than a turn"),
    ],
)
def test_command_line_theta_range_errors_are_one_line(tmp_path, capsys, theta, match):
    f = scenario_file(tmp_path)
    code = main(["tune", str(f), "--out", str(tmp_path / "o"), f"--theta={theta}"])
    err = capsys.readouterr().err
    assert code == 2 and match in err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_violators_are_the_worst_of_each_stretch_and_new():
    from visctrl.tuning.exchange import violators

    theta = np.arange(0.0, 10.0)
    tau = np.array([-0.5, 0.1, 0.3, 0.2, -0.1, 0.05, 0.4, 0.6, 0.5, -0.2])
    check = {"theta_deg": theta, "excess": {"tau": tau}, "failed": []}
    assert violators(check, [0.0, 9.0], 0.005, 5) == [7.0, 2.0]
    assert violators(check, [0.0, 9.0], 0.005, 1) == [7.0]
    assert violators(check, [7.0], 0.005, 5) == [2.0]  # the working set's own stays out
    assert violators(check, [], 0.7, 5) == []
    # Over a whole turn the ends are neighbours: one violation across them is one camera.
    ends = {"theta_deg": theta, "excess": {"tau": np.array([0.4, *tau[1:-1], 0.5])}, "failed": []}
    assert violators(ends, [], 0.005, 5) == [7.0, 9.0, 0.0, 2.0]
    assert violators(ends, [], 0.005, 5, circular=True) == [7.0, 9.0, 2.0]


def test_exchange_adds_the_camera_a_coarse_set_misses(tmp_path, capsys):
    # The working set 0, 60, 120 degrees: the gains tuned there exceed the
    # torque limit between them, which the dense check finds and the next
    # round's working set holds.
    f = tmp_path / "d.toml"
    f.write_text(scenario_toml(DYN))
    out = tmp_path / "out"
    args = ["tune", str(f), "--out", str(out), "--theta=0:120", "--no-baselines", "--no-figures"]
    # The torque alone, on a short run, with the plain law's kick to hold.
    args += ["--err-final", "none", "--damping", "none", "--no-bumpless"]
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "exchange 0 round 0 iteration   0" in err and "exchange 1 round 0" in err
    data = json.loads((out / "tune.json").read_text())
    ex = data["exchange"]
    tol = TuneOptions().recheck_tol
    assert ex["range"]["cameras"] == 121 and ex["range"]["resolution"] == 1.0
    first, last = ex["rounds"][0], ex["rounds"][-1]
    assert first["working_set"] == [0.0, 60.0, 120.0]
    assert first["dense"]["tau"]["excess"] > tol  # missed between the cameras
    assert first["added"] and first["dense"]["tau"]["theta_deg"] == first["added"][0]
    assert set(first["added"]) <= set(last["working_set"])
    assert first["dense"]["tau"]["theta_deg"] not in (0.0, 60.0, 120.0)
    assert last["dense"]["tau"]["excess"] <= tol and not last["added"]
    assert ex["holds"] and ex["dense"] == last["dense"] and data["feasible"]
    # The final working set's cameras, each its tuned peaks within the limit.
    assert len(data["after"]["per_camera"]) == len(last["working_set"])
    assert max(data["after"]["peaks"]["tau"]) <= 200.0 * (1 + tol)
    assert {r["exchange"] for r in data["rounds"]} == set(range(len(ex["rounds"])))
    assert data["iterations"] == sum(r["iterations"] for r in ex["rounds"])
    report = (out / "tune.md").read_text()
    assert "## Exchange rounds (camera range)" in report
    rows = [x for x in report.splitlines() if x.startswith("| 0 | 0, 60, 120 |")]
    assert len(rows) == 1 and f"{first['dense']['tau']['theta_deg']:g}" in rows[0]
    assert len([x for x in report.splitlines() if re.match(r"\| \d+ \| [-\d., ]+ \|", x)]) == len(
        ex["rounds"]
    )
    assert "Final dense check: holds" in report
    # The tuned scenario meets the limit between the first working set's cameras too.
    tuned = vc.load_scenario(out / "tuned.toml")
    theta = first["dense"]["tau"]["theta_deg"]
    run = vc.simulate(tuned.replace(camera={"theta_deg": theta}, robot={"tau_max": None}))
    peak = max(np.max(np.abs(run.signals[k])) for k in ("tau[0]", "tau[1]"))
    assert peak <= 200.0 * (1 + tol)


def test_exchange_stops_at_its_round_limit():
    opts = dataclasses.replace(FAST, max_iter=40)  # one round, cut short: its dense check misses
    r = tune(DYN, cameras=vc.theta_range(0, 120, max_rounds=1), options=opts)
    assert isinstance(r, vc.RangeTuneResult) and len(r.exchange["rounds"]) == 1
    rec = r.exchange["rounds"][0]
    assert rec["dense"]["tau"]["excess"] > FAST.recheck_tol and rec["added"] == []
    assert not r.exchange["holds"] and not r.feasible
    assert r.scenario.robot.tau_max is None  # gains that miss the limits get no clamp
    assert "Final dense check: does not hold" in tune_report(r, TuneProblem(DYN))


def test_an_interrupt_while_the_next_round_builds_keeps_the_rounds_so_far(monkeypatch):
    # The first round's dense check adds cameras; building (compiling) the
    # second round's rollout is interrupted: the first round's point stands.
    built = []
    real = GainTuner.__init__

    def init(self, *args, **kwargs):
        built.append(1)
        if len(built) == 2:
            raise KeyboardInterrupt
        real(self, *args, **kwargs)

    monkeypatch.setattr(GainTuner, "__init__", init)
    problem = TuneProblem(
        DYN, limits={"tau": 200.0}, cameras=vc.theta_range(0, 120), bumpless=False
    )
    # Iterations enough for the first round to end and its dense check to add cameras.
    with pytest.raises(KeyboardInterrupt) as err:
        GainTuner(problem, dataclasses.replace(FAST, max_iter=400)).solve()
    r = err.value.partial
    assert isinstance(r, vc.RangeTuneResult) and len(built) == 2
    (first,) = r.exchange["rounds"]
    assert first["added"] and r.gains == pytest.approx(first["gains"])
    assert first["working_set"] == [0.0, 60.0, 120.0]
    assert r.interrupted_in == "next round"
    assert "interrupted in building the next exchange round" in tune_report(r, problem)


def test_every_stage_an_interrupt_can_stop_is_told_and_no_other():
    from visctrl.tuning.options import STAGES
    from visctrl.tuning.report import _STOPPED
    from visctrl.tuning.rounds import raise_partial

    assert set(_STOPPED) == set(STAGES)
    with pytest.raises(ValueError, match=r"^stage: expected one of ipopt, "):
        raise_partial(None, "the dense chek")


def test_an_interrupt_in_the_dense_check_says_the_range_is_not_checked(monkeypatch):
    # IPOPT has finished: its point stands, checked at the working set's
    # cameras; between them nothing is known, which tune.md says, not "missed".
    exchange = importlib.import_module("visctrl.tuning.exchange")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(exchange, "_checked", interrupted)
    problem = TuneProblem(
        DYN, limits={"tau": 200.0}, cameras=vc.theta_range(0, 120), bumpless=False
    )
    with pytest.raises(KeyboardInterrupt) as err:
        GainTuner(problem, FAST).solve()
    r = err.value.partial
    assert r.interrupted and r.status != "Interrupted" and r.exchange["dense"] is None
    assert r.interrupted_in == "dense check"
    report = tune_report(r, problem)
    assert "interrupted in the dense check over the angles" in report
    assert "over the range not known (its dense check did not finish)" in report
    assert "The limits are not met by the best point found" not in report


def test_an_interrupt_inside_a_long_linear_solve_leaves_at_once(monkeypatch, interrupts):
    # IPOPT's callback runs once an iteration; a factorization can take minutes
    # between two.  A solve that blocks (as MUMPS does, outside Python) still
    # gives way to Ctrl-C within a fraction of a second, keeping the start.
    import signal
    import threading
    import time

    import casadi as ca

    from visctrl.tuning import rounds

    # Seconds of work in compiled code, where no signal handler can run.
    x = ca.SX.sym("x")
    e = x
    for _ in range(1000):
        e = ca.sin(e) + x
    n = 200_000
    busy = ca.Function("busy", [x], [e]).map(n, "serial")

    class Stuck:
        def __call__(self, **bounds):
            busy(ca.DM.ones(1, n))
            return {}

        def stats(self):
            return {"return_status": "User_Requested_Stop"}

    monkeypatch.setattr(rounds, "_ipopt", lambda *a, **k: Stuck())
    s = vc.Scenario.paper().replace(simulation={"duration": 0.1})
    tuner = GainTuner(TuneProblem(s, gains=("k1",), limits={"u": 1.0}), FAST)
    main_thread = threading.main_thread().ident
    timer = threading.Timer(0.3, signal.pthread_kill, (main_thread, signal.SIGINT))
    began = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt) as err:
            tuner.solve()
    finally:
        timer.cancel()
    assert time.perf_counter() - began < 2.5
    r = err.value.partial
    assert r.interrupted and r.gains == pytest.approx({"k1": 10.0})
