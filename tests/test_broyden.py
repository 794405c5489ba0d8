"""Broyden's estimator of the whole image Jacobian and its PI law, on every back end."""

import ast
import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

import visctrl as vc
from visctrl.cli.app import main
from visctrl.registry import broyden
from visctrl.registry.entries import get_estimator, get_law, pairs
from visctrl.run.batch import compiled_for, run_batch
from visctrl.studies.compare import combinations

BROYDEN = {"controller": {"law": "broyden-pi"}, "identifier": {"form": "broyden"}}


def _scenario(**sections):
    sc = vc.Scenario.paper().replace(**BROYDEN)
    return sc.replace(**sections) if sections else sc


def _jac(signals, k=-1):
    return np.array([signals[f"jac[{i}]"][k] for i in range(4)])


def _true(scenario):
    return np.array(broyden.similarity(scenario.camera.xi))


def _rel(J, A):
    return np.linalg.norm(J - A) / np.linalg.norm(A)


def _error(signals):
    return np.hypot(signals["xs[0]"] - signals["xsd[0]"], signals["xs[1]"] - signals["xsd[1]"])


def test_registered_through_the_public_registry_only():
    # The file names only public names of visctrl.registry: it is a plugin.
    path = Path(broyden.__file__)
    public = set(vc.registry.__all__)
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            assert {a.name for a in node.names} <= public, ast.dump(node)
    est, law = get_estimator("broyden"), get_law("broyden-pi")
    assert est.outputs == ("xi", "jac") and not est.windowed and not est.exact
    assert est.frame is not None and law.estimates == ("jac",)
    assert [e.name for e in pairs(law)] == ["broyden"]
    assert list(est.params) == ["forgetting", "gain", "epsilon", "initial"]


@pytest.mark.parametrize(
    "given, match",
    [
        ({"forgetting": 0.0}, r"^identifier\.params\.forgetting: must be in \(0, 1\]"),
        ({"gain": -1.0}, r"^identifier\.params\.gain: must be > 0"),
        ({"initial": [1.0, 2.0]}, r"^identifier\.params\.initial: expected 4 numbers"),
        ({"initial": [1.0, 2.0, 2.0, 4.0]}, r"^identifier\.params\.initial: a singular matrix"),
        ({"gamma": 1.0}, r"^identifier\.params\.gamma: estimator 'broyden' has no such"),
        ({"epsilon": "small"}, r"^identifier\.params\.epsilon: expected a real number"),
    ],
)
def test_bad_parameters_name_their_key(given, match):
    with pytest.raises(vc.ScenarioError, match=match):
        get_estimator("broyden").param_values(given)


def test_the_law_with_the_exact_jacobian_has_the_pi_error_dynamics():
    # Started at J ([identifier.params] initial), the estimate stays there (its
    # residual is zero), and the law is eq. (12) on the exact xi: the
    # calibrated PI law's run, to the integrator's tolerance.
    sc = _scenario(simulation={"duration": 1.0})
    exact = sc.replace(identifier={"params": {"initial": list(_true(sc))}})
    run = vc.simulate(exact, backend="fused")
    ref = vc.simulate(sc.replace(controller={"law": "calibrated-pi"}), backend="fused")
    for i in range(2):
        np.testing.assert_allclose(
            run.signals[f"xs[{i}]"], ref.signals[f"xs[{i}]"], rtol=0, atol=1e-6
        )
    np.testing.assert_allclose(_jac(run.signals), _true(sc), rtol=1e-9)
    assert _error(ref.signals)[0] > 100.0  # the error that PI law removed was large


def test_the_same_functions_serve_under_another_name():
    # An entry's functions read their parameters from the spec, which the
    # scenario checked against the entry its form names.
    est = get_estimator("broyden")
    params = {**est.params, "gain": vc.registry.Param(1000.0)}
    vc.register_estimator(
        "test-broyden-fast",
        est.factory,
        est.values,
        outputs=est.outputs,
        frame=est.frame,
        frame_values=est.frame_values,
        params=params,
    )
    try:
        sc = _scenario(simulation={"backend": "compiled"})
        fast = sc.replace(identifier={"form": "test-broyden-fast"})
        assert fast.identifier.params["gain"] == 1000.0
        a, b = (vc.simulate(s).signals for s in (sc, fast))
    finally:
        vc.unregister_estimator("test-broyden-fast")
    # The prior weighs less: 1/gain (measured: 1.5e-5 against 1.6e-4 at 6 s).
    assert _rel(_jac(b), _true(sc)) < _rel(_jac(a), _true(sc)) / 5


THETAS = np.arange(-80.0, 81.0, 20.0)


@pytest.fixture(scope="module")
def over_theta():
    sc = _scenario(simulation={"backend": "compiled"})
    cases = [{"camera": {"theta_deg": float(th)}} for th in (*THETAS, 90.0, 180.0)]
    return run_batch(compiled_for(sc), cases, base=sc, keep_signals=True)


def test_converges_from_the_prior_within_80_degrees_of_it(over_theta):
    # The prior is the paper's (theta = 0): from it the estimate reaches the
    # camera's J, exactly but for the prior's weight, which fades as
    # forgetting^t / gain (measured: 2e-6 at 0 degrees, 4e-4 at 80), and the
    # image error follows.
    for th, run in zip(THETAS, over_theta, strict=False):
        assert run.ok, (th, run.error)
        A = _true(run.scenario)
        assert _rel(_jac(run.signals), A) < 1e-3, th
        assert _error(run.signals)[-1] < 5e-3, th
        # It learnt: from the prior, 80 degrees off, it was up to 1.3 away.
        assert _rel(_jac(run.signals, 0), A) > 0.9 * 2 * abs(np.sin(np.radians(th) / 2)) - 1e-9


def test_near_90_degrees_from_the_prior_the_first_command_breaks_the_arm(over_theta):
    # Where it cannot: the first commands, on a prior 90 degrees or more off,
    # drive the arm through a singular configuration in the first tenth of a
    # second, before the estimate has learnt the camera (docs/estimators.md).
    for run in over_theta[len(THETAS) :]:
        assert not run.ok and "singular configuration" in run.error


def test_python_control_fused_and_compiled_agree():
    sc = _scenario(simulation={"duration": 2.0, "substeps": 4})
    runs = {b: vc.simulate(sc, backend=b) for b in ("control", "fused", "compiled")}
    ref = runs["control"].signals
    for b in ("fused", "compiled"):
        for i in range(2):
            np.testing.assert_allclose(
                runs[b].signals[f"xs[{i}]"], ref[f"xs[{i}]"], rtol=0, atol=1e-6, err_msg=b
            )
    assert _rel(_jac(ref), _true(sc)) < 1e-2  # it moved toward J: not a comparison of priors
    assert _rel(_jac(ref, 0), _true(sc)) > 0.5


def test_dynamic_arm_runs_on_the_estimated_jacobian():
    sc = _scenario(robot={"model": "dynamic"}, simulation={"duration": 3.0})
    run = vc.simulate(sc, backend="compiled")
    assert _rel(_jac(run.signals), _true(sc)) < 1e-2
    assert _error(run.signals)[-1] < 0.1


@pytest.fixture(scope="module")
def sampled_run():
    sc = _scenario(camera={"frame_rate": 100.0, "noise_px": 0.3, "drop_rate": 0.1, "seed": 3})
    return sc, vc.simulate(sc, backend="compiled")


def test_the_sampled_loop_runs_the_secant_update(sampled_run):
    sc, run = sampled_run
    assert run.metrics["frames_dropped"] > 20
    # Each secant sees the image move about 0.4 px a frame, against 0.3 px of
    # noise on each end: the estimate averages them over its forgetting's
    # window, about 1.4 s (measured: 4.3e-2 off at the end, from 0.5 at the start).
    assert _rel(_jac(run.signals), _true(sc)) < 0.1 < _rel(_jac(run.signals, 0), _true(sc))
    assert _error(run.signals)[-1] < 1.0
    ctl = vc.simulate(sc, backend="control")
    for key in ("xi[0]", "jac[1]", "xs[0]"):
        np.testing.assert_allclose(ctl.signals[key], run.signals[key], rtol=1e-9, atol=1e-9)


def test_the_per_frame_object_matches_the_sampled_loop(sampled_run):
    sc, run = sampled_run
    s = run.signals
    est = vc.for_estimator("broyden", sc.camera.frame_period, prior=sc.identifier.prior)
    xm, vel = s["xm[0]"] + 1j * s["xm[1]"], s["vel[0]"] + 1j * s["vel[1]"]
    xi, jac = [], []
    for t, z, v in zip(run.time, xm, vel, strict=True):
        xi.append(est.update(t, z if np.isfinite(z) else None, v))
        jac.append(est.jacobian.ravel())
    np.testing.assert_allclose(np.array(xi), s["xi[0]"] + 1j * s["xi[1]"], rtol=0, atol=1e-9)
    ref = np.array([s[f"jac[{i}]"] for i in range(4)]).T
    np.testing.assert_allclose(np.array(jac), ref, rtol=0, atol=1e-9)
    assert est.frames_skipped == run.metrics["frames_dropped"] > 0
    # The law too: fed the loop's signals, it gives the loop's commands.
    law = vc.for_law("broyden-pi", sc.camera.frame_period)
    u = [
        law.update(t, z if np.isfinite(z) else None, a, b, J)
        for t, z, a, b, J in zip(
            run.time, xm, s["xsd[0]"] + 1j * s["xsd[1]"], s["dxsd[0]"] + 1j * s["dxsd[1]"],
            ref, strict=True,
        )
    ]  # fmt: skip
    np.testing.assert_allclose(np.array(u), s["u[0]"] + 1j * s["u[1]"], rtol=0, atol=1e-9)


def test_a_latency_is_undone():
    sc = _scenario(camera={"frame_rate": 100.0, "latency_frames": 2})
    run = vc.simulate(sc, backend="compiled")
    assert _rel(_jac(run.signals), _true(sc)) < 1e-3


# ----------------------------------------------------------------------------- a mirror
MIRROR = np.array([[300.0, 150.0], [120.0, -350.0]])  # det < 0: no similarity is near it


def _mirrored_loop(estimator, law, frames=6000, dt=1e-3):
    """docs/realtime.md's loop on a camera that mirrors the image, tracking a circle.

    The circle turns the motion through every direction, so that both
    columns of the Jacobian are seen (a point to reach excites one).
    """
    w, u, beta = np.array([0.1, 0.2]), 0j, np.array([320.0, 240.0])
    omega = 2 * np.pi / 3.0
    for k in range(frames):
        t = k * dt
        w = w + dt * np.array([u.real, u.imag])
        frame = complex(*(MIRROR @ w + beta))
        target = 300 + 200j + 40 * np.exp(1j * omega * t)
        rate = 40j * omega * np.exp(1j * omega * t)
        estimator.update(t, frame, u)
        estimate = estimator.jacobian if law.inputs[-1] == "jac" else estimator.estimate
        u = law.update(t, frame, target, rate, estimate)
        if not (np.isfinite(u) and abs(u) < 1e3):
            return np.inf
    return abs(frame - target)


def test_a_mirrored_camera_is_learnt_and_served():
    est = vc.for_estimator("broyden", 1e-3, prior=-400.0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the whole Jacobian represents a mirror: no word
        assert _mirrored_loop(est, vc.for_law("broyden-pi", 1e-3)) < 0.1
    np.testing.assert_allclose(est.jacobian, MIRROR, rtol=1e-3)
    assert est.handedness is None
    # A similarity cannot: on the algebraic identifier the PI law does not get there,
    # and the identifier says why.
    ident = vc.AlgebraicIdentifier(prior=-400.0)
    with pytest.warns(RuntimeWarning, match=r"^xs: the frames follow a mirror image"):
        assert not _mirrored_loop(ident, vc.PILaw(10.0, 25.0, 1e-3)) < 1.0
    assert ident.handedness == "mirror"


# ----------------------------------------------------------------------------- command line
SHORT = (
    "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 2.0\nbackend = 'compiled'\n"
    '[identifier]\nform = "broyden"\n'
)


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_compare_lists_it():
    labels = [c.label for c in combinations(vc.Scenario.paper())]
    assert "algebraic-pi + broyden" in labels and "broyden-pi + broyden" in labels
    assert not any(
        label.startswith("broyden-pi + ") and label.endswith("paper") for label in labels
    )


def test_compare_runs_it(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    out = tmp_path / "cmp"
    assert main(["compare", str(f), "--out", str(out), "--no-figures"]) == 0
    by = {r["combination"]: r for r in _rows(out / "comparison.csv")}
    row = by["broyden-pi + broyden"]
    assert row["failed"] == "" and float(row["err_final"]) < 0.1  # from 150 px, in 2 s


def test_sweep_over_its_law_and_simulate(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    out = tmp_path / "sw"
    args = ["sweep", str(f), "--out", str(out), "--theta=-60:60:60", "--law"]
    assert main([*args, "algebraic-pi,broyden-pi", "--no-figures"]) == 0
    rows = _rows(out / "runs.csv")
    assert [r["law"] for r in rows] == ["algebraic-pi"] * 3 + ["broyden-pi"] * 3
    assert all(r["error"] == "" and float(r["err_final"]) < 1.0 for r in rows)
    f.write_text(SHORT + '[controller]\nlaw = "broyden-pi"\n')
    assert main(["simulate", str(f), "--out", str(tmp_path / "sim"), "--no-figures"]) == 0
    with open(tmp_path / "sim" / "signals.csv") as fh:
        head = fh.readline().strip().split(",")
    assert [c for c in head if c.startswith("jac")] == [f"jac[{i}]" for i in range(4)]


def test_a_law_on_jac_without_an_estimator_of_it_is_refused():
    match = r"^controller\.law: 'broyden-pi' reads jac, which identifier\.form 'paper' does not "
    match += r"put out \(give one that does: broyden\)$"
    with pytest.raises(vc.ScenarioError, match=match):
        vc.Scenario.paper().replace(controller={"law": "broyden-pi"})
    # Changing form and law together is one scenario that can run.
    sc = vc.Scenario.paper().replace(**BROYDEN)
    with pytest.raises(vc.ScenarioError, match=r"^controller\.law: 'broyden-pi' reads jac"):
        sc.replace(identifier={"form": "rls"})


# ----------------------------------------------------------------------------- its parameters
def test_its_parameters_come_from_the_scenario_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + '[controller]\nlaw = "broyden-pi"\n[identifier.params]\ngain = 1000.0\n'
                 "initial = [-400.0, 0.0, 0.0, -400.0]\n")  # fmt: skip
    sc = vc.load_scenario(f)
    assert dict(sc.identifier.params) == {
        "forgetting": 0.5, "gain": 1000.0, "epsilon": 1e-4, "initial": (-400.0, 0.0, 0.0, -400.0),
    }  # fmt: skip
    # The block takes them: its P starts at gain I.
    block = vc.block_of(vc.build_loop(sc).syslist[2])
    x0 = dict(zip(block.states, block.x0, strict=True))
    assert x0["P_00"] == x0["P_11"] == 1000.0 and x0["J_00"] == -400.0
    # The scenario written out loads back equal (the results' scenario.toml).
    from visctrl.tuning.report import scenario_toml

    assert vc.Scenario.from_dict(__import__("tomllib").loads(scenario_toml(sc))) == sc
    # Another form drops them.
    assert dict(sc.replace(controller={"law": "algebraic-pi"}, identifier={"form": "rls"})
                .identifier.params) == {}  # fmt: skip


@pytest.mark.parametrize(
    "table, message",
    [
        ("gamma = 1.0", "identifier.params.gamma: estimator 'broyden' has no such parameter; "
         "it takes forgetting, gain, epsilon, initial"),
        ("forgetting = 2.0", "identifier.params.forgetting: must be in (0, 1], got 2.0"),
        ('gain = "fast"', "identifier.params.gain: expected a real number, got 'fast'"),
        ("initial = [1.0, 2.0, 2.0, 4.0]", "identifier.params.initial: a singular matrix"),
    ],
)  # fmt: skip
def test_a_bad_parameter_in_a_file_is_one_line_naming_its_key(tmp_path, capsys, table, message):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + f"[identifier.params]\n{table}\n")
    assert main(["simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures"]) == 1
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith(f"visctrl: error: {message}"), err


def test_the_per_frame_object_takes_its_parameters():
    est = vc.for_estimator("broyden", 0.01, params={"gain": 1000.0})
    assert est.state["P_00"] == 1000.0 * 0.01  # P(0) over one frame
    with pytest.raises(ValueError, match=r"^params\.gain: must be > 0"):
        vc.for_estimator("broyden", 0.01, params={"gain": -1.0})


def test_tune_sets_its_gains():
    # Its entry declares K1 and K0 as gains: a short tuning meets a command limit.
    sc = _scenario(simulation={"duration": 0.3})
    opts = vc.TuneOptions(baselines=False, jit=False, max_iter=100)
    r = vc.tune(sc, limits={"u": 2.0}, options=opts, bumpless=False)
    assert r.success and r.feasible, r.status
    assert set(r.gains) == {"k1", "k0"}  # one factor on both screen axes
    assert r.before["peaks"]["u"][0] > 3.0  # the given gains break the limit
    run = vc.simulate(r.scenario, backend="compiled")
    assert 2.0 * 0.99 <= run.metrics["u_peak"] <= 2.0 * (1 + opts.recheck_tol)
