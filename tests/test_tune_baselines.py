"""The tuning's baselines (grid, SciPy, CMA-ES, TPE) and what its reports say of bounds and limits.

Short horizons and few evaluations; the paper's case is ``benchmarks/bench_baselines.py``.
"""

import dataclasses
import json

import numpy as np
import pytest
from conftest import SHORT, scenario_file

import visctrl as vc
from visctrl.cli.app import main
from visctrl.errors import TuneError
from visctrl.tuning import GainTuner, TuneOptions, TuneProblem, tune, tune_report, write_tune
from visctrl.tuning import baselines as bl
from visctrl.tuning.options import gains_at_bound
from visctrl.tuning.report import limit_excess, tune_failure, tune_warnings

KIN = vc.Scenario.paper().replace(simulation={"duration": 0.2})
DYN = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.3})
OPTIMISERS = {
    "nelder-mead": bl.derivative_free_baseline,
    "powell": lambda t: bl.derivative_free_baseline(t, "Powell"),
    "cma-es": bl.cma_baseline,
    "tpe": bl.tpe_baseline,
}


def _tuner(scenario=DYN, gains=("k1", "kp"), limits=None, **options):
    problem = TuneProblem(scenario, gains=gains, limits=limits or {"tau": 200.0})
    return GainTuner(problem, TuneOptions(**{"jit": False, "max_evals": 40, **options}))


def _penalised_at(tuner, gains):
    # The objective every optimiser minimises, evaluated here from its definition.
    J0, _ = tuner.values(tuner.g0)
    J, Z = tuner.values(np.array([gains[n] for n in tuner.names]))
    value = tuner.objective_value(J) / tuner.objective_value(J0)
    return value + tuner.options.penalty * tuner.violation(Z), tuner.objective_value(J)


def _start(tuner):
    return dict(zip(tuner.names, tuner.g0, strict=True))


@pytest.mark.parametrize("name", list(OPTIMISERS))
def test_each_optimiser_reports_the_penalised_objective_at_its_gains(name):
    tuner = _tuner()
    b = OPTIMISERS[name](tuner)
    penalised, objective = _penalised_at(tuner, b["gains"])
    assert b["penalised"] == pytest.approx(penalised, rel=1e-12)
    assert b["objective"] == pytest.approx(objective, rel=1e-12)
    _, Z = tuner.values(np.array(list(b["gains"].values())))
    assert b["max_violation"] == pytest.approx(tuner.violation(Z), rel=1e-12, abs=1e-300)
    # Its own evaluations (one camera each), each finite one in its trace;
    # its result is the best it saw, no worse than the start's value.
    assert 0 < len(b["trace"]) <= b["loop_evaluations"]
    assert b["loop_evaluations"] <= 40 or name in ("nelder-mead", "powell")
    best = min(v for _, v in b["trace"])
    assert b["penalised"] == pytest.approx(best, rel=1e-12)
    assert b["penalised"] <= _penalised_at(tuner, _start(tuner))[0]
    # Within the bounds, and the same scaled start for all: the given gains' logarithms.
    x = np.array(list(b["gains"].values()))
    assert np.all(x >= tuner.lower * (1 - 1e-12)) and np.all(x <= tuner.upper * (1 + 1e-12))


def test_cma_es_runs_whole_generations_within_its_budget():
    # Three gains: a generation of 7, 3 parents; 36 evaluations leave room for
    # five and one over, which cma refuses as a generation.
    tuner = _tuner(max_evals=36)
    b = bl.cma_baseline(tuner)
    assert b["loop_evaluations"] == 5 * 7 * len(tuner.cameras)


@pytest.mark.parametrize("name", ["nelder-mead", "tpe"])
def test_optimisers_that_evaluate_the_start_evaluate_it_first(name):
    tuner = _tuner()
    b = OPTIMISERS[name](tuner)
    assert b["trace"][0][1] == pytest.approx(_penalised_at(tuner, _start(tuner))[0])


@pytest.mark.parametrize("name", ["cma-es", "tpe"])
def test_the_randomised_optimisers_are_reproducible_with_the_seed(name):
    runs = [OPTIMISERS[name](_tuner(seed=seed)) for seed in (3, 3, 4)]
    assert runs[0]["trace"] == runs[1]["trace"] and runs[0]["gains"] == runs[1]["gains"]
    assert runs[0]["trace"] != runs[2]["trace"]


def test_the_baselines_asked_for_are_run_and_reported(tmp_path):
    problem = TuneProblem(KIN, gains=("k1", "k0"), limits={"u": 1.0})
    opts = TuneOptions(jit=False, max_iter=100, max_evals=30, baselines="tpe,cma-es")
    r = write_tune(problem, opts, tmp_path, figures=False)
    assert list(r.baselines) == ["ipopt", "tpe", "cma-es"]
    data = json.loads((tmp_path / "tune.json").read_text())
    report = (tmp_path / "tune.md").read_text()
    for name in ("tpe", "cma-es"):
        m = data["baselines"][name]
        assert {"objective", "max_violation", "loop_evaluations", "wall_s"} <= set(m)
        row = f"| {name} | {m['objective']:.6g} | {m['max_violation']:.3g} |"
        assert row in report
    # Today's default and no baselines mean what they meant.
    assert TuneOptions().baseline_names() == [("grid", True), ("nelder-mead", True)]
    assert TuneOptions(derivative_free="Powell").baseline_names()[1] == ("powell", True)
    assert TuneOptions(baselines=False).baseline_names() == []


@pytest.mark.parametrize(
    "value, match",
    [
        ("bogus", r"^baselines: unknown 'bogus'; expected grid, nelder-mead, powell, cma-es, tpe"),
        (("grid", "GRID"), r"^baselines: grid is named twice$"),
        (3, r"^baselines: expected True, False, 'all' or names of baselines, got 3$"),
    ],
)
def test_a_bad_baseline_selection_is_a_one_line_error(value, match):
    with pytest.raises(TuneError, match=match):
        TuneOptions(baselines=value)


@pytest.mark.parametrize("seed", [-1, 1.5, True, 2**31])
def test_a_bad_seed_is_refused(seed):
    with pytest.raises(TuneError, match=r"^seed: expected an integer"):
        TuneOptions(seed=seed)


def test_a_missing_package_is_named_with_the_extra_or_skipped_when_not_asked_for(monkeypatch):
    real = bl.importlib.util.find_spec
    monkeypatch.setattr(
        bl.importlib.util, "find_spec", lambda name: None if name == "cma" else real(name)
    )
    extra = r"the cma-es baseline needs the cma package: pip install 'visctrl\[baselines\]'"
    with pytest.raises(TuneError, match=rf"^baselines: {extra}$"):
        TuneOptions(baselines=("grid", "cma-es"))
    tuner = _tuner(KIN, ("k1",), {"u": 1.0}, baselines="all", grid_points=3, max_evals=20)
    done = bl.run_baselines(tuner, {})
    assert list(done) == ["grid", "nelder-mead", "cma-es", "tpe"]
    assert done["cma-es"] == {"skipped": extra.replace("\\", "")}
    r = tune(KIN, gains=("k1",), limits={"u": 1.0}, options=tuner.options)
    assert r.baselines["cma-es"] == done["cma-es"] and "loop_evaluations" in r.baselines["tpe"]
    assert f"- cma-es: skipped, {extra.replace(chr(92), '')}" in tune_report(r, tuner.problem)


def test_a_gain_held_at_its_bound_is_named_everywhere(tmp_path):
    # ISE falls as k1 grows, and a loose command limit lets it: k1 ends at its upper bound.
    problem = TuneProblem(
        KIN, gains=("k1",), limits={"u": 100.0}, bounds={"k1": (5.0, 12.0)}, bumpless=False
    )
    r = write_tune(problem, TuneOptions(jit=False, baselines=False), tmp_path, figures=False)
    assert r.gains["k1"] == pytest.approx(12.0, rel=1e-6)
    assert r.at_bound == {"k1": "upper"}
    assert json.loads((tmp_path / "tune.json").read_text())["at_bound"] == r.at_bound
    text = "k1 (upper)"
    assert (
        f"Gains that end at a bound (a wider one may do better): {text}."
        in (tmp_path / "tune.md").read_text()
    )
    assert any(w.startswith(f"tuned gains at a bound: {text}") for w in tune_warnings(r))


def test_at_a_bound_is_within_its_relative_tolerance():
    from visctrl.tuning.options import AT_BOUND_RTOL as rtol

    lo, hi = np.array([1.0, 1.0, 1.0, 2.0]), np.array([10.0, 10.0, 10.0, 4.0])
    x = np.array([1.0 + 0.9 * rtol, 1.0 + 1.1 * rtol, 10.0 * (1 - 0.9 * rtol), 3.0])
    assert gains_at_bound(["a", "b", "c", "d"], x, lo, hi) == {"a": "lower", "c": "upper"}


def test_an_infeasible_result_names_the_limit_its_excess_and_camera(tmp_path):
    # No k1 makes the command's peak at t = 0 vanish: a limit of 1e-6 m/s cannot be met.
    s = KIN.replace(simulation={"duration": 0.1})
    problem = TuneProblem(s, gains=("k1",), limits={"u": 1e-6}, bounds={"k1": (1.0, 20.0)})
    opts = TuneOptions(baselines=False, jit=False, max_iter=30, recheck_rounds=0)
    r = write_tune(problem, opts, tmp_path, figures=False)
    assert not r.feasible
    peak = r.after["per_camera"][0]["u_peak"][0]
    found = limit_excess(r)
    assert list(found) == ["u"] and found["u"]["excess"] == pytest.approx(peak / 1e-6 - 1)
    assert found["u"]["camera"] == r.after["per_camera"][0]["camera"]
    by = f"\\|u\\| by {100 * (peak / 1e-6 - 1):.3g} % ({peak:.4g} m/s against 1e-06"
    message = str(tune_failure(r, problem, tmp_path / "tune.json"))
    assert by.replace("\\", "") + ", camera theta_deg 30, scale 75000, depth 1.5)" in message
    assert message.endswith(f"the best point found is in {tmp_path / 'tune.json'}")
    report = (tmp_path / "tune.md").read_text()
    assert "The limits are not met by the best point found: |u| by" in report
    data = json.loads((tmp_path / "tune.json").read_text())
    assert data["limit_excess"]["u"]["excess"] == pytest.approx(found["u"]["excess"])


@pytest.mark.parametrize("blend", [0.0, 0.05])
def test_a_torque_kick_at_the_start_is_named_as_a_step_references(tmp_path, blend):
    # The paper's dynamic case: the step reference's first command is a torque
    # kick at t = 0 that no gain within these bounds brings under 100 N m; a
    # blended reference has none, and its peak comes later.
    s = vc.Scenario.paper("dynamic").replace(
        simulation={"duration": 0.1}, reference={"blend": blend}
    )
    problem = TuneProblem(
        s, gains=("k1",), limits={"tau": 100.0}, bounds={"k1": (5.0, 20.0)}, bumpless=False
    )
    opts = TuneOptions(baselines=False, jit=False, max_iter=5, recheck_rounds=0)
    r = write_tune(problem, opts, tmp_path, figures=False)
    at = limit_excess(r)["tau"]["t"]  # missed by far either way
    assert (at == 0.0) if not blend else (at > 0.0)
    message = str(tune_failure(r, problem, tmp_path / "tune.json"))
    kicked = "a step reference's kick ([controller] bumpless or [reference] blend" in message
    assert kicked == (not blend)
    if not blend:
        where = "at t = 0 s against 100, camera theta_deg 30, scale 75000, depth 1.5), a step"
        assert where in message


def test_command_line_selects_the_baselines(tmp_path, capsys):
    f = scenario_file(tmp_path, SHORT)
    args = ["tune", str(f), "--gains", "k1,k0", "--command-max", "1.0", "--no-figures"]
    args += ["--err-final", "none"]  # the command alone, on a short run
    # IPOPT creeps along a flat valley here (about 280 iterations, a count
    # that moves by a tenth with the last digit of the rollout): room for it.
    args += ["--max-iter", "600"]
    assert main([*args, "--out", str(tmp_path / "a"), "--baselines", "grid"]) == 0
    data = json.loads((tmp_path / "a" / "tune.json").read_text())
    assert set(data["baselines"]) == {"ipopt", "grid"}
    assert main([*args, "--out", str(tmp_path / "b"), "--baselines", "grid,bogus"]) == 2
    assert "baselines: unknown 'bogus'" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()


def test_a_camera_range_runs_no_baselines_unless_named():
    # The default set would run on the last working set alone, which the dense
    # check judges; a named baseline still runs there.
    rng = vc.theta_range(0, 10)
    opts = TuneOptions(jit=False, max_iter=50, max_evals=10, grid_points=2)
    tuner = GainTuner(TuneProblem(KIN, gains=("k1",), limits={"u": 1.0}, cameras=rng), opts)
    r = tuner.solve()
    assert set(r.baselines) == {"ipopt"} and r.exchange
    assert tuner.options is opts  # the caller's, as given
    grid = dataclasses.replace(opts, baselines=("grid",))
    named = tune(KIN, gains=("k1",), limits={"u": 1.0}, cameras=rng, options=grid)
    assert set(named.baselines) == {"ipopt", "grid"}
