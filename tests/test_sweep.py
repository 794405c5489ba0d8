"""Sweeps: the theta grid converges everywhere; random cameras; Dask gives the same rows.

Sweeps stream: the cases are generated as they are read, rows are written as
chunks finish, and a sweep cut short (Ctrl-C, its Dask worker gone) keeps every
finished run and says so; grids too large are refused before anything runs.
"""

import csv
import json
import math
import os
import time

import numpy as np
import pytest
from conftest import SHORT, scenario_file, send_astray

import visctrl as vc
import visctrl.studies.sweep as sweep
from visctrl.cli.app import main
from visctrl.model.kinematics import reach_annulus
from visctrl.sampled.camera import camera_inputs
from visctrl.studies.cluster import local_cluster
from visctrl.studies.sweep import random_cases, random_start, run_sweep, theta_cases, theta_grid


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


def _adds_up(summary):
    for s in (summary, *summary["by_law"].values()):
        assert s["runs"] == s["converged"] + s["unconverged"] + s["failed"]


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
    assert summary["converged"] == 72 and summary["failed"] == 0 and summary["unconverged"] == 0
    assert summary["complete"] is True and summary["planned"] == 72
    assert json.loads((tmp_path / "summary.json").read_text())["runs"] == 72
    assert (tmp_path / "final_error_vs_theta.png").is_file()
    assert (tmp_path / "final_error_histogram.png").is_file()


def test_random_cases_are_reproducible_and_reachable():
    base = vc.Scenario.paper()
    varied, cases = random_cases(base, 20, seed=3)
    a = list(cases)
    _, b = random_cases(base, 20, seed=3)
    _, c = random_cases(base, 20, seed=4)
    assert len(cases) == 20 and len(a) == 20
    assert a == list(cases) == list(b) and a != list(c)  # the same on every reading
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
    kin = vc.model.kinematics_functions(base.arm.link_lengths)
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
    varied, cases = random_cases(base, 6, seed=1)
    overrides = list(cases)
    overrides[2] = {"arm": {"q0": (1.0, 0.0)}}  # a singular start
    summary = run_sweep(base, overrides, varied, tmp_path, tol=10.0, chunk=4, figures=False)
    rows = _rows(tmp_path / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(6))
    assert rows[2]["converged"] == "no" and "singular" in rows[2]["error"]
    assert summary["failed"] >= 1
    assert sum(r["error"] == "" for r in rows) == 5
    _adds_up(summary)


def test_theta_cases_are_the_grid_without_building_it():
    varied, cases = theta_cases(-180.0, 180.0, 0.1)
    assert varied == ["theta_deg"] and len(cases) == theta_grid(-180.0, 180.0, 0.1).size
    assert [o["camera"]["theta_deg"] for o in cases] == theta_grid(-180.0, 180.0, 0.1).tolist()
    start = time.perf_counter()
    _, huge = theta_cases(0.0, 360.0, 1e-9, max_runs=None)  # counted, not built
    assert len(huge) == 360 * 10**9 + 1 and next(iter(huge)) == {"camera": {"theta_deg": 0.0}}
    assert time.perf_counter() - start < 0.1


def test_runs_are_counted_as_converged_unconverged_or_failed(tmp_path, capsys):
    f = scenario_file(tmp_path)
    # At 0.2 s some runs are within the tolerance and some not yet; the nominal
    # law, which assumes theta = 0, fails for cameras turned far enough.
    args = ["sweep", str(f), "--out", str(tmp_path / "o"), "--theta=-180:180:45", "--tol", "0.012"]
    assert main([*args, "--law", "algebraic-pi,nominal-pi", "--no-figures"]) == 3
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["runs"] == summary["planned"] == 18 and summary["complete"] is True
    assert summary["converged"] and summary["unconverged"] and summary["failed"]
    _adds_up(summary)
    out = capsys.readouterr().out
    # The largest final error of the runs that did not converge, for choosing --tol.
    rows = _rows(tmp_path / "o" / "runs.csv")
    largest = max(float(r["err_final"]) for r in rows if r["converged"] == "no" and not r["error"])
    assert largest > 0.012
    assert (
        f"18 runs: {summary['converged']} converged (final error <= 0.012 px), "
        f"{summary['unconverged']} did not (largest final error {largest:.3g} px; see --tol), "
        f"{summary['failed']} failed" in out
    )


def test_a_sweep_that_converges_names_no_largest_error(tmp_path, capsys):
    f = scenario_file(tmp_path)
    args = ["sweep", str(f), "--out", str(tmp_path / "o"), "--theta=0:90:90", "--tol", "1e3"]
    assert main([*args, "--no-figures"]) == 0
    out = capsys.readouterr().out
    assert "2 runs: 2 converged (final error <= 1000 px), 0 did not, 0 failed" in out
    assert "largest" not in out
    # The command's wall time, and the runs' own as summary.json gives it.
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert f"(runs {summary['wall_s']:.2f} s)" in out


def test_a_sweep_whose_runs_all_fail_exits_3(tmp_path):
    # A small circle across the base: every way there crosses a singular configuration.
    f = scenario_file(tmp_path, SHORT + "[reference]\ncenter = [-0.05, -0.35]\nradius = 0.02\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--theta=0:90:30"]) == 3
    rows = _rows(tmp_path / "o" / "runs.csv")
    assert len(rows) == 4 and all("singular" in r["error"] for r in rows)
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["failed"] == 4 and summary["complete"] is True
    _adds_up(summary)
    assert (tmp_path / "o" / "final_error_histogram.png").is_file()


def test_interrupted_sweep_keeps_every_finished_run(tmp_path, monkeypatch, capsys):
    add = sweep._Tally.add
    calls = []

    def add_then_interrupt(self, *args):
        add(self, *args)
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt  # Ctrl-C after the second chunk

    monkeypatch.setattr(sweep._Tally, "add", add_then_interrupt)
    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out), "--theta=0:90:10", "--chunk", "3"]) == 130
    rows = _rows(out / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(6))
    assert [float(r["theta_deg"]) for r in rows] == [0.0, 10.0, 20.0, 30.0, 40.0, 50.0]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["reason"] == "interrupted"
    assert summary["runs"] == 6 and summary["planned"] == 10
    _adds_up(summary)
    assert json.loads((out / "status.json").read_text())["complete"] is False
    said = f"visctrl: interrupted; what was finished is in {out}, marked incomplete (status.json)"
    assert capsys.readouterr().err.strip() == said


@pytest.fixture
def background():
    """SIGINT ignored, as a shell starts a background job; SIGTERM is then the way to stop it."""
    import signal

    previous = signal.signal(signal.SIGINT, signal.SIG_IGN), signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGINT, previous[0])
    assert signal.getsignal(signal.SIGTERM) is previous[1]  # the command put it back


def test_sigterm_stops_a_sweep_as_ctrl_c_does_after_the_chunk_it_was_writing(
    tmp_path, monkeypatch, capsys, background
):
    import os
    import signal

    add = sweep._LawTally.add
    seen = []

    def add_and_terminate(self, i, row):
        seen.append(i)
        if len(seen) == 4:  # the first run of the second chunk, while the chunk is written
            os.kill(os.getpid(), signal.SIGTERM)
        add(self, i, row)

    monkeypatch.setattr(sweep._LawTally, "add", add_and_terminate)
    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out), "--theta=0:90:10", "--chunk", "3"]) == 143
    assert (
        capsys.readouterr().err.strip()
        == f"visctrl: terminated; what was finished is in {out}, marked incomplete (status.json)"
    )
    # The chunk it was counting was finished: the file and the counts agree.
    rows = _rows(out / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(6)) == seen
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is False and summary["reason"] == "terminated"
    assert json.loads((out / "status.json").read_text())["reason"] == "terminated"
    assert summary["runs"] == 6
    _adds_up(summary)


@pytest.mark.parametrize(
    "args, key, code",
    [
        (["--theta=0:360:1e-300"], "--theta: 0:360:1e-300 gives 3.6e+302 runs per law", 2),
        (["--theta=0:360:1e-5"], "--theta: 0:360:1e-05 gives 36000001 runs per law", 2),
        (["--theta=0:1000000:1"], "--theta: 0 to 1e+06 spans 1e+06 degrees, more than a turn", 2),
        (["--theta=0:10:1", "--max-runs", "10"], "--theta", 2),
        (["--random", "1000001"], "--random", 2),
        (["--random", "11", "--max-runs", "10"], "--random", 2),
        (["--theta=0:10:1", "--max-runs", "0"], "--max-runs", 2),
        (["--random", "2", "--worker-timeout", "0"], "--worker-timeout", 2),
        (["--random", "2", "--chunk", "100000"], "--chunk: 100000 runs in one call, more than", 2),
        (["--random", "2", "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "1e300"],
         "--connect-timeout: 1e+300 s, more than 86400 s (limits.max_wait_s", 2),
        (["--random", "2", "--scheduler", "tcp://127.0.0.1:1", "--worker-timeout", "1e300"],
         "--worker-timeout: 1e+300 s", 2),
    ],
)  # fmt: skip
def test_grids_too_large_are_refused_at_once(tmp_path, capsys, monkeypatch, args, key, code):
    def no_work(*args, **kwargs):
        raise AssertionError("the sweep started")

    # Refused before a run or a case is made (the cases come lazily, as the sweep reads them).
    monkeypatch.setattr(sweep, "run_sweep", no_work)
    f = scenario_file(tmp_path)
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), *args]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and key in err[0]
    assert not (tmp_path / "o").exists()


@pytest.mark.dask
@pytest.mark.timeout(120)
def test_bad_scheduler_writes_nothing(tmp_path, capsys):
    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    out.mkdir()
    (out / "runs.csv").write_text("earlier results\n")
    (out / "status.json").write_text('{"complete": true}\n')  # a result folder
    args = ["sweep", str(f), "--out", str(out), "--random", "2", "--overwrite"]
    code = main([*args, "--scheduler", "tcp://127.0.0.1:1", "--connect-timeout", "0.5"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--scheduler" in err[0] and "127.0.0.1:1" in err[0]
    assert (out / "runs.csv").read_text() == "earlier results\n"  # not replaced
    assert sorted(p.name for p in tmp_path.iterdir()) == ["o", "s.toml"]


@pytest.mark.dask
@pytest.mark.timeout(120)
def test_distributed_sweep_gives_identical_rows(tmp_path):
    base = vc.Scenario.paper().replace(simulation={"duration": 0.5})
    varied, overrides = random_cases(base, 10, seed=7)
    run_sweep(base, overrides, varied, tmp_path / "local", chunk=3, figures=False)
    with local_cluster(2) as cluster:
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
    # Dask writes rows as chunks finish: in any order, each with its index.
    assert local == sorted(remote, key=lambda r: int(r["index"]))


def _kill_worker_after_first_chunk(monkeypatch, cluster, restart: bool):
    """Kill the only worker once the first chunk is counted.

    With ``restart``, once it runs the next chunk, which dies with it; without,
    once it holds a computed chunk not yet fetched, whose result goes with it
    (its nanny does not start a new worker).
    """
    import signal

    add = sweep._Tally.add
    calls = []

    def ready():
        tasks = list(cluster.scheduler.tasks.values())
        if restart:
            # What the scheduler counts against a task when its worker dies: that
            # it was sent there (its heartbeat's ``executing`` may lag for seconds).
            return any(ws.processing for ws in list(cluster.scheduler.workers.values()))
        # The chunk just counted may still be in memory: another is too.
        return sum(ts.state == "memory" for ts in tasks) >= 2

    def add_then_kill(self, *args):
        add(self, *args)
        calls.append(1)
        if len(calls) == 1:
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not ready():
                time.sleep(0.005)
            (nanny,) = cluster.workers.values()
            if not restart:
                nanny.close_gracefully()  # no new worker in its place
            os.kill(nanny.pid, signal.SIGKILL)

    monkeypatch.setattr(sweep._Tally, "add", add_then_kill)


@pytest.mark.dask
@pytest.mark.timeout(120)
def test_sweep_whose_only_dask_worker_dies_keeps_its_finished_chunks(tmp_path, monkeypatch, capsys):
    f = scenario_file(tmp_path)
    out = tmp_path / "o"
    with local_cluster(1) as cluster:
        _kill_worker_after_first_chunk(monkeypatch, cluster, restart=False)
        args = ["sweep", str(f), "--out", str(out), "--theta=0:350:10", "--chunk", "4"]
        start = time.perf_counter()
        code = main([*args, "--scheduler", cluster.scheduler_address, "--worker-timeout", "1"])
        assert time.perf_counter() - start < 30
    assert code == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith("visctrl: error: --worker-timeout: no Dask ")
    rows = _rows(out / "runs.csv")
    summary = json.loads((out / "summary.json").read_text())
    assert 4 <= len(rows) == summary["runs"] < 36 and len(rows) % 4 == 0  # whole chunks
    assert len({r["index"] for r in rows}) == len(rows) and all(r["error"] == "" for r in rows)
    assert summary["complete"] is False and "--worker-timeout" in summary["reason"]
    assert json.loads((out / "status.json").read_text())["complete"] is False


@pytest.mark.dask
@pytest.mark.timeout(120)
def test_chunk_whose_dask_worker_dies_is_reported_failed(tmp_path, monkeypatch, capsys):
    f = scenario_file(tmp_path, SHORT.replace("duration = 0.2", "duration = 3.0"))
    out = tmp_path / "o"
    with local_cluster(1) as cluster:
        cluster.scheduler.allowed_failures = 0  # no second try: report the chunk failed
        _kill_worker_after_first_chunk(monkeypatch, cluster, restart=True)
        args = ["sweep", str(f), "--out", str(out), "--theta=0:350:10", "--chunk", "6"]
        code = main([*args, "--scheduler", cluster.scheduler_address, "--no-figures"])
    assert code == 3
    assert "Traceback" not in capsys.readouterr().err
    rows = _rows(out / "runs.csv")
    assert sorted(int(r["index"]) for r in rows) == list(range(36))  # the others ran on
    failed = [r for r in rows if r["error"]]
    assert failed and len(failed) % 6 == 0
    assert all("Dask worker died" in r["error"] for r in failed)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["complete"] is True and summary["failed"] == len(failed)
    _adds_up(summary)


@pytest.mark.dask
@pytest.mark.timeout(120)
def test_chunk_that_no_dask_worker_runs_is_tried_again_then_reported_failed(
    tmp_path, monkeypatch, capsys
):
    from visctrl.studies.cluster import connect

    base = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    varied, cases = theta_cases(0, 80, 10)
    send_astray(monkeypatch, lambda tag, tries: tag[2] == 3)  # the chunk of runs 3-5, always
    with local_cluster(1, processes=False) as cluster:
        client = connect(cluster.scheduler_address, timeout=10)
        try:
            summary = run_sweep(
                base,
                cases,
                varied,
                tmp_path,
                chunk=3,
                figures=False,
                tol=10.0,
                scheduler=client,
                worker_timeout=0.3,
            )
        finally:
            client.close(timeout=10)
    rows = sorted(_rows(tmp_path / "runs.csv"), key=lambda r: int(r["index"]))
    assert [int(r["index"]) for r in rows] == list(range(9))
    failed = [int(r["index"]) for r in rows if r["error"]]
    assert failed == [3, 4, 5]
    assert rows[3]["error"] == (
        "this chunk was not run: no live Dask worker computed it (the scheduler held it as "
        "'no-worker' for 0.3 s, on each of 3 tries)"
    )
    assert summary["complete"] is True and summary["failed"] == 3
    _adds_up(summary)
    err = capsys.readouterr().err.splitlines()
    assert err == [
        f"visctrl sweep: the chunk of runs 3-5 (algebraic-pi): the scheduler held it as "
        f"'no-worker' for 0.3 s; submitted again (try {n} of 3)"
        for n in (2, 3)
    ]


def test_cli_sweep_and_compiled_backend(tmp_path):
    f = scenario_file(tmp_path, SHORT.replace("duration = 0.2", "duration = 0.5"))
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


def test_the_runs_of_a_sweep_are_bounded_by_the_limit_in_force(tmp_path, capsys, monkeypatch):
    # One bound for the runs of a sweep and of a noise study: limits.max_runs,
    # which --max-runs overrides for a sweep.
    monkeypatch.setenv("VISCTRL_LIMITS", "max_runs=10")
    f = scenario_file(tmp_path)
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--theta=0:90:1"]) == 2
    err = capsys.readouterr().err
    assert "gives 91 runs per law, more than 10 (limits.max_runs;" in err
    with pytest.raises(vc.UsageError, match=r"^--random: 11 runs per law, more than 10 \("):
        random_cases(vc.Scenario.paper(), 11, 0)
    assert len(theta_cases(0, 90, 1, max_runs=100)[1]) == 91  # an explicit bound instead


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
    with pytest.raises(vc.UsageError, match="--theta"):
        theta_grid(0.0, 10.0, 0.0)
    assert theta_grid(0.0, 10.0, 3.0).tolist() == [0.0, 3.0, 6.0, 9.0]
    assert math.isclose(theta_grid(-180.0, 180.0, 0.1)[-1], 180.0)


def test_random_sweep_needs_a_physical_camera(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[camera]\nalpha = -400.0\n")
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--random", "2"]) != 0
    assert "--random" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message, code",
    [
        # Options that mean something only beside another are not ignored.
        (["--theta=0:10:5", "--seed", "7"], "--seed: applies only with --random", 2),
        (
            ["--theta=0:10:5", "--scale-range", "1:2"],
            "--scale-range: applies only with --random",
            2,
        ),
        (["--random", "2", "--connect-timeout", "3"], "--connect-timeout: applies only with", 2),
        (["--random", "2", "--law", "algebraic-pi,algebraic-pi"], "'algebraic-pi' named twice", 2),
    ],
)
def test_options_without_what_gives_them_meaning_are_refused(tmp_path, capsys, args, message, code):
    f = scenario_file(tmp_path)
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), *args]) == code
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "o").exists()


def test_a_random_sweep_records_the_ranges_it_drew_from(tmp_path):
    f = scenario_file(tmp_path)
    args = ["sweep", str(f), "--out", str(tmp_path / "o"), "--random", "2", "--no-figures"]
    assert main([*args, "--depth-range", "1.2:1.8"]) == 0
    summary = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert summary["scale_range"] == [50_000.0, 100_000.0]  # the default: the paper's ± a third
    assert summary["depth_range"] == [1.2, 1.8]
    rows = _rows(tmp_path / "o" / "runs.csv")
    assert all(1.2 <= float(r["depth"]) <= 1.8 for r in rows)


def test_a_random_sweeps_cameras_are_like_the_scenarios_own():
    small = vc.Scenario.paper().replace(camera={"scale": 20_000.0, "depth": 3.0})
    assert sweep.camera_ranges(small) == {
        "scale_range": (20_000.0 * 2 / 3, 20_000.0 * 4 / 3),
        "depth_range": (2.0, 4.0),
    }
    cams = [c["camera"] for c in random_cases(small, 40, seed=3)[1]]
    scales, depths = [c["scale"] for c in cams], [c["depth"] for c in cams]
    assert 20_000 * 2 / 3 <= min(scales) < 20_000 < max(scales) <= 20_000 * 4 / 3
    assert 2.0 <= min(depths) < 3.0 < max(depths) <= 4.0


def test_a_sampled_random_sweep_gives_each_run_its_own_noise_seed():
    base = vc.Scenario.paper().replace(camera={"frame_rate": 200.0, "noise_px": 0.5})
    varied, cases = random_cases(base, 12, seed=3)
    assert varied[-1] == "seed"
    seeds = [o["camera"]["seed"] for o in cases]
    assert len(set(seeds)) == 12 and seeds == [sweep.run_seed(3, i) for i in range(12)]
    assert seeds != [o["camera"]["seed"] for o in random_cases(base, 12, seed=4)[1]]
    # The other draws are those of an ideal camera's sweep of the same seed.
    ideal = list(random_cases(vc.Scenario.paper(), 12, seed=3)[1])
    for o, p in zip(cases, ideal, strict=True):
        assert {k: v for k, v in o["camera"].items() if k != "seed"} == p["camera"]
        assert o["arm"] == p["arm"]
    draws = [camera_inputs(base.replace(**o).camera, 50) for o in list(cases)[:3]]
    assert not np.array_equal(draws[0], draws[1]) and not np.array_equal(draws[1], draws[2])


def test_the_default_tolerance_is_the_cameras_noise_band(tmp_path, capsys):
    assert sweep.default_tol(vc.Scenario.paper()) == sweep.TOL
    noisy = vc.Scenario.paper().replace(camera={"frame_rate": 100.0, "noise_px": 0.4})
    assert sweep.default_tol(noisy) == pytest.approx(3 * 0.4)
    f = scenario_file(tmp_path, SHORT + "[camera]\nframe_rate = 100.0\nnoise_px = 0.4\n")
    out = tmp_path / "o"
    assert main(["sweep", str(f), "--out", str(out), "--theta=0:10:10", "--no-figures"]) == 0
    assert json.loads((out / "summary.json").read_text())["tol_px"] == pytest.approx(1.2)
    # The paper's identifier form under noise is hinted at.
    assert "identifier.form = 'paper' on a camera with noise_px = 0.4" in capsys.readouterr().err
    # A usage error is its one line, without the hint before it.
    for extra, option in ((["--theta", "0:10"], "--theta"), (["--theta=0:10:10"], "--out")):
        args = ["sweep", str(f), "--out", str(tmp_path / "o"), *extra]  # o holds a sweep
        assert main(args) != 0
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(f"visctrl: error: {option}"), err


def test_the_default_tolerance_is_the_tunings_settled_error_and_fits_the_paper_cases(tmp_path):
    # One band for "settled": a sweep's default and the tuning's err_final.
    from visctrl.tuning.problem import default_err_final

    for cam in ({}, {"frame_rate": 60.0}, {"frame_rate": 60.0, "noise_px": 0.01},
                {"frame_rate": 60.0, "noise_px": 2.0}):  # fmt: skip
        s = vc.Scenario.paper("dynamic").replace(camera=cam)
        assert sweep.default_tol(s) == default_err_final(s) == s.camera.settled_px
    # The paper's dynamic case ends a few thousandths of a pixel behind its
    # moving reference (the joint loop's lag), which the default calls settled.
    for model in ("kinematic", "dynamic"):
        base = vc.Scenario.paper(model)
        varied, cases = theta_cases(-120, 120, 120)
        summary = run_sweep(base, cases, varied, tmp_path / model, figures=False)
        rows = _rows(tmp_path / model / "runs.csv")
        assert summary["converged"] == summary["runs"] == 3, (model, rows)
        final = max(float(r["err_final"]) for r in rows)
        assert final <= sweep.TOL and (model == "kinematic" or final > 1e-3)


def test_a_sweeps_rows_are_its_runs_as_one_batch_a_law(tmp_path):
    base = vc.Scenario.paper().replace(simulation={"duration": 0.3})
    varied, cases = random_cases(base, 7, seed=5)
    laws = ["algebraic-pi", "nominal-pi"]
    run_sweep(base, cases, varied, tmp_path, chunk=3, laws=laws, figures=False)
    rows = _rows(tmp_path / "runs.csv")
    assert [int(r["index"]) for r in rows] == list(range(14))
    for k, law in enumerate(laws):
        law_base = base.with_law(law)
        runs = vc.run_batch(vc.run.compiled_for(law_base), list(cases), base=law_base)
        for i, (run, override) in enumerate(zip(runs, cases, strict=True)):
            row = rows[k * 7 + i]
            assert row["law"] == law and float(row["theta_deg"]) == override["camera"]["theta_deg"]
            assert float(row["q0_1"]) == override["arm"]["q0"][1]
            if run.ok:
                assert float(row["err_final"]) == run.metrics["err_final"]  # written to 17 digits
            else:
                assert row["error"] == run.error


def test_a_sweep_reads_its_cases_as_the_runs_go(tmp_path, monkeypatch):
    base = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    _, drawn = random_cases(base, 20, seed=2)
    read = []

    def generate():
        for override in drawn:
            read.append(1)
            yield override

    cases = sweep.SweepCases(20, generate)
    add, at_add = sweep._Tally.add, []

    def counted(self, *args):
        at_add.append(len(read))
        add(self, *args)

    monkeypatch.setattr(sweep._Tally, "add", counted)
    run_sweep(base, cases, ["theta_deg"], tmp_path, chunk=3, figures=False)
    # When chunk j is written, the batch has read up to chunk j + 2: the one it
    # queued behind the running one, and the one it was resolving meanwhile.
    assert len(at_add) == 7
    assert all(n <= min(20, 3 * (j + 3)) for j, n in enumerate(at_add)), at_add


def test_a_law_without_an_estimate_has_no_identification_error_in_its_rows(tmp_path):
    # The identifier's error is not nominal-pi's (which uses the prior for ever),
    # as compare leaves it out.
    base = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    cases = [{"camera": {"theta_deg": t}} for t in (0.0, 90.0)]
    laws = ["algebraic-pi", "nominal-pi"]
    summary = run_sweep(base, cases, ["theta_deg"], tmp_path, laws=laws, figures=False)
    rows = _rows(tmp_path / "runs.csv")
    own = [r["xi_rel_err_final"] for r in rows if r["law"] == "nominal-pi"]
    assert own == ["", ""]
    assert all(float(r["xi_rel_err_final"]) < 1e-6 for r in rows if r["law"] == "algebraic-pi")
    assert summary["by_law"]["nominal-pi"]["xi_rel_err_final_max"] is None
    assert summary["by_law"]["algebraic-pi"]["xi_rel_err_final_max"] < 1e-6


def test_each_laws_summary_names_the_estimator_it_ran_with(tmp_path):
    # broyden-pi reads the image Jacobian, which the paper form does not give:
    # its runs take the estimator that does, and the summary says so.
    base = vc.Scenario.paper().replace(simulation={"duration": 0.2})
    cases = [{"camera": {"theta_deg": 0.0}}]
    laws = ["algebraic-pi", "broyden-pi"]
    summary = run_sweep(base, cases, ["theta_deg"], tmp_path, laws=laws, figures=False)
    assert summary["by_law"]["algebraic-pi"]["estimator"] == "paper"
    assert (
        summary["by_law"]["broyden-pi"]["estimator"] == base.with_law("broyden-pi").identifier.form
    )
    assert summary["by_law"]["broyden-pi"]["estimator"] != "paper"
    # A law that reads no estimate runs with none.
    one = run_sweep(base, cases, ["theta_deg"], tmp_path / "n", laws=["nominal-pi"], figures=False)
    assert "estimator" not in one["by_law"]["nominal-pi"]


def test_a_random_sweeps_depths_stay_beyond_the_lens():
    near = vc.Scenario.paper().replace(camera={"depth": 0.011})  # 3 mm beyond f = 8 mm
    lo, hi = sweep.camera_ranges(near)["depth_range"]
    assert lo == pytest.approx((0.008 + 0.011) / 2) and hi == pytest.approx(0.011 * 4 / 3)
    depths = [c["camera"]["depth"] for c in random_cases(near, 20, seed=1)[1]]
    assert min(depths) > 0.008


def test_a_quantised_cameras_band_is_its_rounding():
    from visctrl.tuning.problem import default_err_final

    s = vc.Scenario.paper().replace(camera={"frame_rate": 200.0, "quantize": True})
    assert sweep.default_tol(s) == default_err_final(s) == pytest.approx(3 / math.sqrt(12))
