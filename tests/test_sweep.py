"""Sweeps: the theta grid converges everywhere; random cameras; Dask gives the same rows."""

import csv
import json
import math

import numpy as np
import pytest

import visctrl as vc
from visctrl.cli import main
from visctrl.kinematics import reach_annulus
from visctrl.sweep import random_cases, random_start, run_sweep, theta_grid


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def test_theta_sweep_converges_on_the_whole_circle(tmp_path):
    base = vc.Scenario.paper()
    grid = theta_grid(-175.0, 180.0, 5.0)
    assert grid[0] == -175.0 and grid[-1] == 180.0 and grid.size == 72
    overrides = [{"camera": {"theta_deg": float(t)}} for t in grid]
    summary = run_sweep(base, overrides, ["theta_deg"], tmp_path, tol=1e-3)
    rows = _rows(tmp_path / "runs.csv")
    assert len(rows) == 72
    assert all(r["converged"] == "yes" for r in rows)
    assert max(float(r["err_final"]) for r in rows) <= 1e-3
    assert max(float(r["xi_rel_err_final"]) for r in rows) <= 1e-6
    assert summary["converged"] == 72 and summary["failed"] == 0
    assert json.loads((tmp_path / "summary.json").read_text())["runs"] == 72
    assert (tmp_path / "final_error_vs_theta.png").is_file()
    assert (tmp_path / "final_error_histogram.png").is_file()


def test_random_cases_are_reproducible_and_reachable():
    base = vc.Scenario.paper()
    varied, a = random_cases(base, 20, seed=3)
    _, b = random_cases(base, 20, seed=3)
    _, c = random_cases(base, 20, seed=4)
    assert a == b and a != c
    assert varied == ["theta_deg", "scale", "depth", "q0_0", "q0_1"]
    for o in a:
        cam = o["camera"]
        assert -180.0 < cam["theta_deg"] <= 180.0
        assert 50_000.0 <= cam["scale"] <= 100_000.0 and 1.0 <= cam["depth"] <= 2.0
        base.replace(**o)  # a valid scenario


def test_random_start_clears_the_inner_rim():
    base = vc.Scenario.paper()
    rng = np.random.default_rng(0)
    inner, outer = reach_annulus(base.arm.link_lengths)
    clearance = inner + 2 * vc.scenario.REACH_MARGIN * outer
    kin = vc.kinematics.kinematics_functions(base.arm.link_lengths)
    goals = base.task_path(np.linspace(0.0, base.reference.period, 16, endpoint=False))
    s = np.linspace(0.0, 1.0, 401)
    for _ in range(50):
        q = random_start(base, rng)
        a = kin.position(q)
        assert np.hypot(*a) <= outer
        for g in goals.T:
            path = a[:, None] + (g - a)[:, None] * s
            assert np.hypot(*path).min() >= clearance - 1e-3


def test_random_sweep_keeps_failed_runs(tmp_path):
    base = vc.Scenario.paper().replace(simulation={"duration": 1.0})
    varied, overrides = random_cases(base, 6, seed=1)
    overrides[2] = {"arm": {"q0": (1.0, 0.0)}}  # a singular start
    summary = run_sweep(base, overrides, varied, tmp_path, tol=10.0, chunk=4, figures=False)
    rows = _rows(tmp_path / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(6))
    assert rows[2]["converged"] == "no" and "singular" in rows[2]["error"]
    assert summary["failed"] >= 1
    assert sum(r["error"] == "" for r in rows) == 5


def test_distributed_sweep_gives_identical_rows(tmp_path):
    from dask import distributed  # the test extra installs it

    base = vc.Scenario.paper().replace(simulation={"duration": 0.5})
    varied, overrides = random_cases(base, 10, seed=7)
    run_sweep(base, overrides, varied, tmp_path / "local", chunk=3, figures=False)
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        run_sweep(
            base,
            overrides,
            varied,
            tmp_path / "dask",
            chunk=3,
            figures=False,
            scheduler=cluster.scheduler_address,
        )
    local, remote = _rows(tmp_path / "local" / "runs.csv"), _rows(tmp_path / "dask" / "runs.csv")
    assert len(local) == 10
    assert local == remote


def test_cli_sweep_and_compiled_backend(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.5\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "a"), "--theta=-90:90:45"]) == 0
    rows = _rows(tmp_path / "a" / "runs.csv")
    assert [float(r["theta_deg"]) for r in rows] == [-90.0, -45.0, 0.0, 45.0, 90.0]
    assert (
        main(["sweep", str(f), "--out", str(tmp_path / "b"), "--random", "3", "--seed", "2"]) == 0
    )
    assert len(_rows(tmp_path / "b" / "runs.csv")) == 3
    out = tmp_path / "c"
    assert (
        main(["simulate", str(f), "--out", str(out), "--no-figures", "--backend", "compiled"]) == 0
    )
    m = json.loads((out / "metrics.json").read_text())
    assert m["backend"] == "compiled" and m["xi_rel_err_final"] < 1e-6


@pytest.mark.parametrize(
    "args, key",
    [
        (["--random", "2", "--seed", "-1"], "--seed"),
        (["--random", "2", "--tol", "nan"], "--tol"),
        (["--random", "2", "--scheduler", "not an address"], "--scheduler"),
        (["--theta", "1:2"], "--theta"),
        (["--theta=10:0:5"], "--theta"),
        (["--random", "0"], "--random"),
        (["--random", "2", "--depth-range", "0.001:1"], "--depth-range"),
        (["--random", "2", "--scale-range", "x:y"], "--scale-range"),
    ],
)
def test_cli_sweep_bad_options(tmp_path, capsys, args, key):
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), *args]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]


def test_theta_grid_rejects_bad_ranges():
    with pytest.raises(vc.ScenarioError, match="--theta"):
        theta_grid(0.0, 10.0, 0.0)
    assert theta_grid(0.0, 10.0, 3.0).tolist() == [0.0, 3.0, 6.0, 9.0]
    assert math.isclose(theta_grid(-180.0, 180.0, 0.1)[-1], 180.0)


def test_random_sweep_needs_a_physical_camera(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[camera]\nalpha = -400.0\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--random", "2"]) != 0
    assert "--random" in capsys.readouterr().err
