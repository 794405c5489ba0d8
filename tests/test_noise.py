"""The noise study: the Cramér–Rao bound, the estimators against it, the command line."""

import csv
import json
import time

import numpy as np
import pytest
from scipy import stats

import visctrl.studies.noise as noise
from visctrl import Scenario, ScenarioError, UsageError, load_scenario, simulate
from visctrl.cli.app import main
from visctrl.registry.entries import estimator_names
from visctrl.run.metrics import xi_error
from visctrl.studies.noise import COLUMNS, check_options, crlb, noise_study

SAMPLED = Scenario.paper().replace(camera={"frame_rate": 1000.0}, simulation={"duration": 0.05})


def _fisher_bound(w, sigma, xi):
    """The bound from the Fisher information of (Re xi, Im xi, Re c, Im c), inverted."""
    F = np.zeros((4, 4))
    for wk in w:
        # d[Re z, Im z]/d(Re xi, Im xi, Re c, Im c) for z = xi w + c
        H = np.array([[wk.real, -wk.imag, 1.0, 0.0], [wk.imag, wk.real, 0.0, 1.0]])
        F += H.T @ H / sigma**2
    cov = np.linalg.inv(F)
    return np.sqrt(np.trace(cov[:2, :2])) / abs(xi)


def test_crlb_is_the_inverse_fisher_information():
    rng = np.random.default_rng(3)
    w = 0.01 * np.cumsum(rng.standard_normal(30) + 1j * rng.standard_normal(30))
    sigma, xi = 0.7, -380.0 * np.exp(0.4j)
    b = crlb(w, sigma, xi)
    assert b[0] == np.inf
    direct = [_fisher_bound(w[: k + 1], sigma, xi) for k in range(1, w.size)]
    np.testing.assert_allclose(b[1:], direct, rtol=1e-9)
    # Real pairs give the same, and an offset of every w changes nothing (c is free).
    np.testing.assert_allclose(crlb(np.c_[w.real, w.imag], sigma, xi), b, rtol=1e-12)
    np.testing.assert_allclose(crlb(w + (3 - 2j), sigma, xi), b, rtol=1e-12)


def _weights(form, w, T):
    """The frames' weights ``c`` of a windowed estimator: ``xi_hat = sum c z / sum c w``.

    From the discrete forms' sums on a window of frames ``0 .. k`` a frame
    apart (:func:`visctrl.sampled.identifier.sampled_identifier`): the trapezoid for
    ``int z``, the exact integral of the interpolated ``sigma z`` for
    ``int sigma z``.
    """
    k = w.size - 1
    s = T * np.arange(k + 1)
    trap = np.full(k + 1, T)
    trap[[0, -1]] = T / 2
    if form == "least-squares":
        return np.conj(w - w.mean())
    if form == "paper":  # (t - t0) z(t) - int z
        c = -trap
        c[-1] += s[-1]
        return c
    lin = T * s  # int sigma z: the interpolated z's exact weights
    lin[0], lin[-1] = T * T / 6, T / 6 * (s[-2] + 2 * s[-1])
    return 2 * lin - s[-1] * trap  # int (2 sigma - t - t0) z


def test_the_efficient_band_holds_an_efficient_estimators_ratio_as_often_as_it_says():
    # An efficient estimator's error: circular complex Gaussian of E|e|^2 = bound^2.
    st = noise.NoiseStudy(
        estimators=("least-squares",), sigma=0.5, runs=200, seed=0, horizons=(0.01,), t0=0.0,
        time=np.zeros(1), rms={}, bound=np.ones(1), scenario=SAMPLED,
    )  # fmt: skip
    lo, hi = st.efficient_band()
    assert (lo, hi) == pytest.approx(np.sqrt(stats.gamma.ppf([0.025, 0.975], 200) / 200))
    rng = np.random.default_rng(5)
    e = (rng.standard_normal((4000, 200)) + 1j * rng.standard_normal((4000, 200))) / np.sqrt(2)
    ratio = np.sqrt(np.mean(np.abs(e) ** 2, axis=1))
    inside = np.mean((lo <= ratio) & (ratio <= hi))
    assert abs(inside - 0.95) < 4 * np.sqrt(0.95 * 0.05 / 4000)
    assert st.efficient_band(0.5)[1] < hi
    with pytest.raises(ValueError, match=r"^level: expected a probability in \(0, 1\)"):
        st.efficient_band(1.0)


def test_linear_estimators_have_their_analytic_error():
    # The windowed estimators are linear in the noise: xi_hat - xi =
    # sum c n / sum c w, circular complex Gaussian with E|e|^2 =
    # 2 sigma^2 |c|^2 / |sum c w|^2, so runs * mean(|e|^2) / that is
    # Gamma(runs).  Least squares' weights make it the bound.  Two-sided, 1e-6 in all.
    runs, sigma, horizons = 1000, 0.5, (0.005, 0.01, 0.03)
    forms = ("least-squares", "paper", "double-integral")
    st = noise_study(SAMPLED, sigma=sigma, runs=runs, seed=11, horizons=horizons, estimators=forms)
    assert st.complete and st.runs == runs
    loop = simulate(st.scenario)
    T = st.scenario.camera.frame_period
    w = T * np.cumsum(loop.signals["vel[0]"] + 1j * loop.signals["vel[1]"])
    p = 1e-6 / (2 * len(horizons) * len(forms))
    lo, hi = stats.gamma.ppf([p, 1 - p], runs) / runs
    xi = abs(st.scenario.camera.xi)
    for row in st.rows:
        k = st.index(row["horizon_s"])
        c = _weights(row["estimator"], w[: k + 1], T)
        expected = np.sqrt(2) * sigma * np.linalg.norm(c) / abs(np.sum(c * w[: k + 1])) / xi
        assert lo <= (row["rms_rel_err"] / expected) ** 2 <= hi, row
        if row["estimator"] == "least-squares":
            assert expected == pytest.approx(row["crlb_rel_err"], rel=1e-9)
        assert row["ratio"] == pytest.approx(row["rms_rel_err"] / row["crlb_rel_err"])


def test_the_same_seed_gives_the_same_study():
    kw = dict(sigma=0.5, runs=6, horizons=[0.01], estimators=["paper", "rls"])
    a = noise_study(SAMPLED, seed=4, **kw)
    b = noise_study(SAMPLED, seed=4, **kw)
    c = noise_study(SAMPLED, seed=5, **kw)
    assert a.rows == b.rows
    assert a.rows[0]["rms_rel_err"] != c.rows[0]["rms_rel_err"]
    np.testing.assert_array_equal(a.bound, c.bound)


@pytest.mark.parametrize(("form", "latency"), [("rls", 0), ("rls", 1), ("paper", 2)])
def test_without_noise_the_blocks_repeat_the_loop(form, latency):
    # The study's open-loop block, fed the loop's own frames (late by the
    # latency, the velocity delayed with them), puts out what the loop's
    # identifier did: the prior until its switch, then its estimate.
    sc = SAMPLED.replace(camera={"latency_frames": latency}, identifier={"form": form})
    st = noise_study(sc, sigma=1e-12, runs=2, horizons=[0.04], estimators=[form])
    loop = simulate(st.scenario)
    expected = xi_error(loop.signals, sc.camera.xi)
    np.testing.assert_allclose(st.rms[form], expected, rtol=0, atol=1e-9)
    assert expected.max() > 0.1 and expected[-1] < 0.1  # a curve to compare
    # The bound at frame k has the frames taken up to k - latency.
    T = st.scenario.camera.frame_period
    w = T * np.cumsum(loop.signals["vel[0]"] + 1j * loop.signals["vel[1]"])
    assert np.all(np.isinf(st.bound[: latency + 1]))
    for k in (latency + 1, 10, w.size - 1):
        assert st.bound[k] == pytest.approx(crlb(w[: k - latency + 1], 1e-12, sc.camera.xi)[-1])


def test_a_scenario_with_resets_runs_every_estimator():
    # The windowed forms keep the scenario's reset (at the study's noise
    # level); the others, which have no window, run without.
    sc = SAMPLED.replace(identifier={"reset": "residual", "reset_window": 0.01})
    st = noise_study(sc, runs=4, horizons=[0.04])
    assert st.estimators == tuple(estimator_names())
    for row in st.rows:
        assert np.isfinite(row["ratio"]) and row["ratio"] > 0.1, row


def test_options_are_checked():
    with pytest.raises(ValueError, match="^sigma:"):
        noise_study(SAMPLED, sigma=0.0)
    with pytest.raises(ValueError, match="^runs:"):
        noise_study(SAMPLED, runs=0)
    with pytest.raises(ValueError, match="^horizons:.*past simulation.duration"):
        noise_study(SAMPLED, horizons=[1.0])
    with pytest.raises(ValueError, match="^estimators: unknown estimator 'kalman'"):
        noise_study(SAMPLED, horizons=[0.01], estimators=["kalman"])
    with pytest.raises(ValueError, match="^camera.frame_rate:"):
        noise_study(Scenario.paper())
    with pytest.raises(TypeError, match="^scenario:"):
        noise_study(3)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"sigma": 1e13},
            r"^sigma: 1e\+13 px is beyond 1e\+12 px, not a physical value \(limits\.max_pixels",
        ),
        ({"sigma": 1e-300}, r"^sigma: 1e-300 px is below 1e-150 px"),
        ({"runs": 10**9}, r"^runs: 1000000000 runs, more than 1000000 \(limits\.max_runs"),
        ({"runs": 10**400}, r"^runs: too many runs, more than 1000000"),
        ({"horizons": [0.001]}, r"^horizons: the run up to 0.001 s: identifier\.delta"),
    ],
)
def test_options_are_bounded_before_any_run(monkeypatch, kwargs, match):
    def forbidden(*args, **kwargs):
        raise AssertionError("the study started before its options were checked")

    monkeypatch.setattr(noise, "simulate", forbidden)
    start = time.perf_counter()
    with pytest.raises(UsageError, match=match) as err:
        noise_study(SAMPLED, **{"horizons": [0.01], **kwargs})
    assert time.perf_counter() - start < 5.0 and "\n" not in str(err.value)


def test_the_runs_limit_can_be_raised(monkeypatch):
    monkeypatch.setenv("VISCTRL_LIMITS", "max_runs=2000000")
    assert noise.check_options(SAMPLED, runs=1_500_000, horizons=[0.01])[1] == 1_500_000


@pytest.fixture
def interrupt_second_batch(monkeypatch):
    """Ctrl-C during the second batch of runs, of ``size`` runs each."""

    def arm(size):
        calls = []
        real = noise._run_batch

        def flaky(*args):
            calls.append(1)
            if len(calls) == 2:
                raise KeyboardInterrupt
            return real(*args)

        monkeypatch.setattr(noise, "RUN_BATCH", size)
        monkeypatch.setattr(noise, "_run_batch", flaky)

    return arm


def test_interrupted_study_keeps_the_finished_runs(interrupt_second_batch):
    interrupt_second_batch(3)
    with pytest.raises(KeyboardInterrupt) as info:
        noise_study(SAMPLED, runs=9, horizons=[0.01], estimators=["paper"])
    partial = info.value.partial
    assert partial.runs == 3 and not partial.complete
    assert np.isfinite(partial.rows[0]["ratio"])


def test_a_study_stopped_in_its_noise_free_run_has_no_partial_study(monkeypatch):
    def stopped(scenario):
        err = KeyboardInterrupt()
        err.partial = simulate(scenario.replace(simulation={"duration": 0.01}))
        raise err

    monkeypatch.setattr(noise, "simulate", stopped)
    with pytest.raises(KeyboardInterrupt) as info:
        noise_study(SAMPLED, runs=9, horizons=[0.01], estimators=["paper"])
    assert info.value.partial is None


# ------------------------------------------------------------------------ command line
SCENARIO = """
[arm]
link_lengths = [0.3, 0.21]
[camera]
frame_rate = 1000.0
[simulation]
duration = 0.03
"""


@pytest.fixture
def scenario_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SCENARIO)
    return f


def test_cli_writes_the_table_the_figure_and_the_status(tmp_path, scenario_file, capsys):
    out = tmp_path / "out"
    args = ["noise", scenario_file, "--runs", "20", "--horizons", "0.01,0.02", "--out", out]
    code = main([str(a) for a in [*args, "--estimators", "least-squares,paper"]])
    assert code == 0, capsys.readouterr().err
    with open(out / "noise.csv") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == COLUMNS
    assert [(r[0], float(r[1])) for r in rows[1:]] == [
        ("least-squares", 0.01),
        ("least-squares", 0.02),
        ("paper", 0.01),
        ("paper", 0.02),
    ]
    for r in rows[1:]:
        assert float(r[4]) == pytest.approx(float(r[2]) / float(r[3]), rel=1e-5)
    assert (out / "noise.png").stat().st_size > 10_000
    status = json.loads((out / "status.json").read_text())
    assert status["complete"] is True
    # What the table was measured under, for a study run without its figure too.
    sc = load_scenario(scenario_file)
    assert status["sigma_px"] == noise.default_sigma(sc) and status["seed"] == 0
    assert status["frame_rate"] == sc.camera.frame_rate and status["runs"] == 20
    assert status["horizons_s"] == [0.01, 0.02]
    assert status["estimators"] == ["least-squares", "paper"]
    assert status["efficient_ratio_95"] == pytest.approx(
        np.sqrt(stats.gamma.ppf([0.025, 0.975], 20) / 20)
    )
    assert "best least-squares" in capsys.readouterr().out


def test_cli_frame_rate_makes_a_scenario_sampled(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.02\n")
    out = tmp_path / "out"
    argv = ["noise", f, "--frame-rate", "500", "--runs", "3", "--horizons", "0.01", "--out", out]
    assert main([str(a) for a in [*argv, "--estimators", "paper", "--no-figures"]]) == 0
    assert len((out / "noise.csv").read_text().splitlines()) == 2
    assert not (out / "noise.png").exists()


@pytest.mark.parametrize(
    ("extra", "starts", "code"),
    [
        (["--sigma", "0"], "--sigma:", 2),
        (["--sigma", "nan"], "--sigma:", 2),
        (["--runs", "0"], "--runs:", 2),
        (["--seed", "-1"], "--seed:", 2),
        (["--horizons", "0.01,x"], "--horizons:", 2),
        (["--horizons", "0.01,,0.02"], "--horizons:", 2),
        (["--horizons", "5"], "--horizons:", 2),
        (["--horizons", "0.0001"], "--horizons:", 2),
        (["--horizons", "0.01", "--estimators", "paper,kalman"], "--estimators:", 2),
        (["--horizons", "0.02,0.01,0.02"], "--horizons: 0.02 given twice", 2),
        (["--horizons", "0.01", "--estimators", "paper,paper"], "--estimators: 'paper' named", 2),
        (["--frame-rate", "-5"], "--frame-rate:", 2),
        # Found before the folder is made, and by the option that was given.
        (["--sigma", "1e300"], "--sigma: 1e+300 px is beyond 1e+12 px", 2),
        (["--sigma", "1e-300"], "--sigma: 1e-300 px is below 1e-150 px", 2),
        (
            ["--runs", "1000000000"],
            "--runs: 1000000000 runs, more than 1000000 (limits.max_runs",
            2,
        ),
        (["--horizons", "0.002"], "--horizons: the run up to 0.002 s: identifier.delta", 2),
        (["--frame-rate", "1e9"], "--frame-rate: 1e+09 Hz: 3e+07 frames, more than 2000000", 2),
        (["--frame-rate", "1e-300"], "--frame-rate: 1e-300 Hz: a frame of 1e+300 s is longer", 2),
        (["--frame-rate", "0.001"], "--frame-rate: 0.001 Hz: a frame of 1000 s is longer", 2),
    ],
)
def test_cli_bad_options_are_one_line_errors(tmp_path, scenario_file, capsys, extra, starts, code):
    out = tmp_path / "out"
    status = main([str(a) for a in ["noise", scenario_file, "--out", out, *extra]])
    err = capsys.readouterr().err
    assert status == code
    assert err.startswith(f"visctrl: error: {starts}") and err.count("\n") == 1, err
    assert not out.exists()


def test_cli_refuses_a_continuous_scenario(tmp_path, capsys):
    f = tmp_path / "c.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.02\n")
    assert main(["noise", str(f), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err
    assert "camera.frame_rate" in err and "--frame-rate" in err and "Traceback" not in err


def test_cli_interrupt_keeps_what_it_had(tmp_path, scenario_file, interrupt_second_batch):
    interrupt_second_batch(2)
    out = tmp_path / "out"
    argv = ["noise", scenario_file, "--runs", "6", "--horizons", "0.01", "--out", out]
    assert main([str(a) for a in [*argv, "--estimators", "paper"]]) == 130
    status = json.loads((out / "status.json").read_text())
    assert (status["complete"], status["reason"]) == (False, "interrupted")
    rows = list(csv.DictReader((out / "noise.csv").open()))
    assert len(rows) == 1 and 0 < status["runs"] < status["runs_planned"] == 6
    assert not (out / "noise.png").exists()  # a stopped command keeps its numbers, at once


def test_scenario_errors_name_their_key():
    jumped = SAMPLED.replace(camera={"jump": ({"at": 0.01, "theta_deg": 40.0},)})
    with pytest.raises(ScenarioError, match="^camera.jump:"):
        noise_study(jumped)


def test_cli_help_states_the_api_defaults(capsys):
    assert main(["noise", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for option, value in (("runs", noise.RUNS), ("seed", noise.SEED)):
        assert f"(default: {value:g})" in text, option
    assert f"camera.noise_px, or {noise.SIGMA:g} where it is 0)" in text
    *first, last = noise.HORIZON_FRAMES
    assert f"(default: {', '.join(map(str, first))} and {last} frames" in text


def test_the_defaults_are_the_cameras_own():
    # A 60 Hz camera with 1.5 px of noise: the study's noise and its horizons in frames.
    cam = SAMPLED.replace(camera={"frame_rate": 60.0, "noise_px": 1.5},
                          simulation={"duration": 2.0})  # fmt: skip
    sigma, _, _, horizons, _ = check_options(cam, estimators=["least-squares"])
    T, room = 1 / 60, cam.simulation.duration - cam.identifier.t0
    # 10 and 100 frames, then the run's end where 1000 frames would be past it.
    assert sigma == 1.5 and list(horizons) == pytest.approx([10 * T, 100 * T, room])
    quiet = SAMPLED.replace(camera={"noise_px": 0.0})
    assert check_options(quiet, estimators=["paper"])[0] == noise.SIGMA
    assert check_options(quiet, estimators=["paper"])[3][0] == pytest.approx(
        10 * quiet.camera.frame_period
    )
