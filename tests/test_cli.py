"""The command line: outputs, and one-line errors with a non-zero exit.

The commands run in this process through ``visctrl.cli.app.main(argv)``; one test
starts the installed command as a user would.
"""

import argparse
import csv
import importlib
import json
import os
import re
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest

from visctrl import Scenario, errors, load_scenario
from visctrl.backends import jit
from visctrl.cli.app import main
from visctrl.io.folders import ResultFolder

SHORT = """
[arm]
link_lengths = [0.3, 0.21]
[simulation]
duration = 0.2
rtol = 1e-8
atol = 1e-8
"""


@pytest.fixture
def run_cli(capsys):
    """``visctrl ARGS`` in this process: exit code and what it printed."""

    def run(*args):
        try:
            code = main([str(a) for a in args])
        except SystemExit as exit_:  # argparse's own exits
            code = exit_.code
        out = capsys.readouterr()
        return SimpleNamespace(returncode=code, stdout=out.out, stderr=out.err)

    return run


def test_simulate_writes_signals_and_metrics(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + '[robot]\nmodel = "dynamic"\n')
    assert main(["simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures"]) == 0
    with open(tmp_path / "out" / "signals.csv") as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert header[0] == "time"
    for name in ("xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "xi[0]", "xi[1]", "u[0]", "u[1]"):
        assert name in header
    for name in ("q[0]", "q[1]", "dq[0]", "dq[1]", "tau[0]", "tau[1]"):
        assert name in header
    assert len(rows) == 1 + 201
    assert float(rows[-1][0]) == pytest.approx(0.2)
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    for key in (
        "xi_true",
        "xi_final",
        "xi_rel_err_final",
        "alpha_hat",
        "theta_hat_deg",
        "err_px_at",
        "err_final",
        "err_max",
        "ise",
        "u_peak",
        "tau_peak",
        "wall_s",
        "backend",
    ):
        assert key in m
    assert m["xi_rel_err_final"] < 1e-6
    assert not list((tmp_path / "out").glob("*.png"))
    # The torque's peaks from the signals: the vector's norm, and each joint's |tau_i|.
    tau = np.array([[float(r[header.index(f"tau[{j}]")]) for r in rows[1:]] for j in (0, 1)])
    assert m["tau_peak"] == pytest.approx(np.hypot(*tau).max(), rel=1e-12)
    assert m["tau_joint_peak"] == pytest.approx(np.abs(tau).max(axis=1), rel=1e-12)
    assert max(m["tau_joint_peak"]) < m["tau_peak"]


def test_reproduce_writes_both_cases_with_figures(tmp_path):
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--duration", "0.1"]) == 0
    for case in ("kinematic", "dynamic"):
        d = out / case
        assert (d / "signals.csv").is_file() and (d / "metrics.json").is_file()
        pngs = {p.name for p in d.glob("*.png")}
        assert {
            "tracking_errors.png",
            "control_inputs.png",
            "screen_tracking.png",
            "task_tracking.png",
            "xi_identification.png",
        } <= pngs
    assert "dynamic_response.png" in {p.name for p in (out / "dynamic").glob("*.png")}
    summary = (out / "summary.md").read_text()
    assert "| kinematic |" in summary and "| dynamic |" in summary
    assert "Incomplete" not in summary


def test_an_interrupted_reproduce_says_its_summary_is_partial(tmp_path, monkeypatch, capsys):
    cli = importlib.import_module("visctrl.cli.reproduce")
    real = cli._run_one

    def second_interrupted(scenario, out, figures):
        if scenario.robot.model == "dynamic":
            raise KeyboardInterrupt
        return real(scenario, out, figures)

    monkeypatch.setattr(cli, "_run_one", second_interrupted)
    out = tmp_path / "rep"
    assert main(["reproduce", "--out", str(out), "--duration", "0.05", "--no-figures"]) == 130
    summary = (out / "summary.md").read_text()
    assert "**Incomplete: 1 of 2 cases finished**" in summary and "| kinematic |" in summary


@pytest.mark.parametrize(
    "body, key",
    [
        ("[camera]\ndepth = 0.005\n", "camera.depth"),
        ("[camera]\nscale = -1.0\n", "camera.scale"),
        ("[identifier]\ndelta = 0.0\n", "identifier.delta"),
        ("[camera]\ndepth = nan\n", "camera.depth"),
        ("[arm]\nq0 = [1.0, 2.0, 3.0]\n", "arm.q0"),
        ("[camera]\nzoom = 2.0\n", "camera.zoom"),
        ('[reference]\nshape = "square"\n', "reference.shape"),
        ("[reference]\nradius = 0.4\n", "reference"),
        ("[arm]\nq0 = [1.0, 0.0]\n", "arm.q0"),
        ("[reference]\nperiod = 1e-320\n", "reference.period"),
        ("[arm]\ndq0 = [1e300, 0.0]\n[robot]\nmodel = 'dynamic'\n", "integration failed"),
    ],
)
def test_bad_scenario_is_one_line_error(tmp_path, run_cli, body, key):
    f = tmp_path / "bad.toml"
    text = SHORT.replace("[arm]\nlink_lengths = [0.3, 0.21]\n", "")
    if "[arm]" in body:
        body = body.replace("[arm]\n", "[arm]\nlink_lengths = [0.3, 0.21]\n")
    else:
        text = "[arm]\nlink_lengths = [0.3, 0.21]\n" + text
    f.write_text(text + body)
    proc = run_cli("simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures")
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert key in lines[0]


def test_missing_file_and_bad_toml(tmp_path, run_cli):
    proc = run_cli("simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o"))
    assert proc.returncode != 0 and "nope.toml" in proc.stderr and "Traceback" not in proc.stderr
    f = tmp_path / "broken.toml"
    f.write_text("[camera\n")
    proc = run_cli("simulate", str(f), "--out", str(tmp_path / "o"))
    assert proc.returncode != 0 and "TOML" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_singular_during_run_says_when_and_where(tmp_path, run_cli):
    # A point across the base: the end point's path runs through the inner
    # rim of the workspace, where q2 passes pi.
    f = tmp_path / "sing.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n"
        '[reference]\nshape = "point"\ncenter = [-0.05, -0.35]\n'
        "[simulation]\nduration = 1.0\nrtol = 1e-8\natol = 1e-8\n"
    )
    out = tmp_path / "o"
    proc = run_cli("simulate", str(f), "--out", str(out), "--no-figures")
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert re.search(r"singular at t = 0\.\d+ s, q = \[", proc.stderr)
    # What was integrated before the failure is kept.
    with open(out / "signals.csv") as fh:
        rows = list(csv.reader(fh))
    assert len(rows) > 2
    m = json.loads((out / "metrics.json").read_text())
    assert "singular" in m["failed"]


def test_the_installed_command_answers_help():
    proc = subprocess.run(
        [sys.executable, "-m", "visctrl", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0
    assert "reproduce" in proc.stdout and "simulate" in proc.stdout


@pytest.mark.parametrize(
    "text, key",
    [
        ("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 1e9\n", "simulation.dt"),
        ("[arm]\nlink_lengths = [1e308, 1e308]\n", "arm.link_lengths"),
    ],
)
def test_values_too_large_are_one_line_errors(tmp_path, run_cli, text, key):
    f = tmp_path / "big.toml"
    f.write_text(text)
    proc = run_cli("simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures")
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode != 0 and len(lines) == 1 and key in lines[0], proc.stderr


def test_version_and_help_answer_without_the_simulation_stack(run_cli):
    import visctrl

    proc = run_cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"visctrl {visctrl.__version__}"
    code = (
        "import sys; from visctrl.cli.app import main; main(['--help']); "
        "print(sorted(m for m in ('control', 'matplotlib', 'scipy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_theta_with_a_space_is_read_as_a_range(tmp_path, run_cli, monkeypatch):
    import visctrl.studies.sweep

    seen = {}

    def fake_sweep(base, overrides, varied, out, **kw):
        seen["thetas"] = [o["camera"]["theta_deg"] for o in overrides]
        n = len(seen["thetas"])
        return {
            "runs": n, "converged": n, "unconverged": 0, "failed": 0, "complete": True,
            "tol_px": kw["tol"], "by_law": {}, "wall_s": 0.0,
        }  # fmt: skip

    monkeypatch.setattr(visctrl.studies.sweep, "run_sweep", fake_sweep)
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    proc = run_cli("sweep", f, "--out", tmp_path / "o", "--theta", "-90:90:90")
    assert proc.returncode == 0, proc.stderr
    assert seen["thetas"] == [-90.0, 0.0, 90.0]
    # The random sweep's ranges too: a value that starts with '-' is the option's
    # (its own check then names it), not argparse's "expected one argument".
    for option in ("--scale-range", "--depth-range"):
        proc = run_cli("sweep", f, "--out", tmp_path / "r", "--random", "3", option, "-1:5")
        assert proc.returncode == 2 and f"{option}: need " in proc.stderr, option
        assert "got -1.0:5.0" in proc.stderr, option


def test_a_used_output_folder_is_refused_before_any_work(tmp_path, run_cli, monkeypatch):
    simulation = importlib.import_module("visctrl.run.simulation")

    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    out = tmp_path / "o"
    assert run_cli("simulate", f, "--out", out, "--no-figures").returncode == 0
    first = (out / "signals.csv").read_text()

    def no_work(*args, **kwargs):
        raise AssertionError("simulated although the folder is refused")

    monkeypatch.setattr(simulation, "simulate", no_work)
    proc = run_cli("simulate", f, "--out", out)
    assert proc.returncode == 1 and "--overwrite" in proc.stderr
    assert (out / "signals.csv").read_text() == first
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = run_cli("simulate", f, "--out", blocker / "o")
    assert proc.returncode == 1 and "cannot write into" in proc.stderr


def test_overwrite_replaces_the_whole_folder(tmp_path, run_cli):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    out = tmp_path / "o"
    with ResultFolder(out) as work:  # an earlier result folder, with a figure
        work.write_text("tracking_errors.png", "stale")
    assert run_cli("simulate", f, "--out", out, "--no-figures", "--overwrite").returncode == 0
    assert not (out / "tracking_errors.png").exists()
    assert json.loads((out / "status.json").read_text())["complete"] is True
    # A folder of anything else is not replaced: one line, exit 1, its files kept.
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    proc = run_cli("simulate", f, "--out", mine, "--no-figures", "--overwrite")
    assert proc.returncode == 1 and "is not a result folder" in proc.stderr
    assert (mine / "notes.txt").read_text() == "keep"


def test_interrupt_and_internal_errors_are_told_as_such(tmp_path, run_cli, monkeypatch):
    simulation = importlib.import_module("visctrl.run.simulation")

    f = tmp_path / "s.toml"
    f.write_text(SHORT)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(simulation, "simulate", interrupted)
    proc = run_cli("simulate", f, "--out", tmp_path / "a")
    assert proc.returncode == 130 and "interrupted" in proc.stderr
    status = json.loads((tmp_path / "a" / "status.json").read_text())
    assert (status["complete"], status["reason"]) == (False, "interrupted")

    # A bug of visctrl's: raised with no frame of the test's own above visctrl's
    # (one raised in a function of the user's is told as theirs, test_plugins.py).
    import functools
    import operator

    # (A C function taking no keywords: the call itself fails, in visctrl's frame.)
    monkeypatch.setattr(simulation, "simulate", functools.partial(operator.truediv, 1, 0))
    proc = run_cli("simulate", f, "--out", tmp_path / "b")
    assert proc.returncode == 4 and "internal error (TypeError: " in proc.stderr
    assert "please report it" in proc.stderr
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_cache_command(tmp_path, run_cli, monkeypatch):
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(tmp_path / "new"))
    assert run_cli("cache", "clear").returncode == 0  # nothing there yet
    # Asking where it is does not make it.
    proc = run_cli("cache", "path")
    assert proc.stdout.strip() == str(tmp_path / "new") and "not made yet" in proc.stderr
    assert not (tmp_path / "new").exists()
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(tmp_path / "no" / "such" / "place"))
    assert run_cli("cache", "clear").returncode == 0  # nor do its parents need to exist
    assert not (tmp_path / "no").exists()
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(tmp_path / "jit"))
    (tmp_path / "jit").mkdir(mode=0o700)
    (tmp_path / "jit" / "chunk-x.so").write_text("")
    assert run_cli("cache", "path").stdout.strip() == str(tmp_path / "jit")
    proc = run_cli("cache", "clear")
    assert proc.returncode == 0 and "removed 1 file" in proc.stdout


def test_ctrl_c_while_compiling_stops_the_command(tmp_path, run_cli, monkeypatch):
    # Ctrl-C while the compiler runs (it is stopped with its process group)
    # must not read as "no compiler".
    import subprocess as sp

    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(tmp_path / "jit"))  # nothing cached
    monkeypatch.setattr(importlib.import_module("visctrl.run.batch"), "_CACHE", {})

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sp, "Popen", interrupted)
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    proc = run_cli("simulate", f, "--out", tmp_path / "o", "--backend", "compiled")
    assert proc.returncode == 130 and "interrupted" in proc.stderr
    assert "virtual machine" not in proc.stderr


def test_ctrl_c_in_a_long_run_keeps_what_was_integrated(tmp_path, run_cli, monkeypatch):
    import control as ct

    real, calls = ct.input_output_response, []

    def interrupted_later(*args, **kwargs):
        calls.append(1)
        if len(calls) > 3:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(ct, "input_output_response", interrupted_later)
    f = tmp_path / "s.toml"
    f.write_text(SHORT.replace("duration = 0.2", "duration = 2.0"))
    out = tmp_path / "o"
    proc = run_cli("simulate", f, "--out", out, "--backend", "control")
    assert proc.returncode == 130
    rows = (out / "signals.csv").read_text().splitlines()
    assert 2 < len(rows) < 2002  # some of the run, not all of it
    assert json.loads((out / "status.json").read_text())["reason"] == "interrupted"
    assert json.loads((out / "metrics.json").read_text())["failed"] == "interrupted"


def test_an_error_line_escapes_control_characters_and_is_cut_short(tmp_path, run_cli):
    # A file's keys and values reach the message: no escape sequence reaches
    # the terminal, and a huge value is not echoed whole.
    f = tmp_path / "s.toml"
    f.write_text(SHORT + '["came\\u001b[31mra"]\nx = 1\n')
    proc = run_cli("simulate", f, "--out", tmp_path / "a")
    assert proc.returncode == 1 and "\x1b" not in proc.stderr
    assert "came\\x1b[31mra: unknown section" in proc.stderr
    g = tmp_path / "t.toml"
    g.write_text(SHORT + '[camera]\ntheta_deg = "' + "a" * 100_000 + '"\n')
    proc = run_cli("simulate", g, "--out", tmp_path / "b")
    line = proc.stderr.strip()
    assert proc.returncode == 1 and "\n" not in line and len(line) < 600
    assert line.startswith("visctrl: error: camera.theta_deg: expected a number")


@pytest.mark.parametrize("wrapped", [False, True])
def test_a_ctrl_c_while_the_command_starts_is_an_interrupt(monkeypatch, capsys, wrapped):
    # The command line's own imports take a moment; a Ctrl-C then (or one an
    # extension module turns into an ImportError while it loads) is no traceback.
    import types

    from visctrl.__main__ import main as entry

    class Interrupted(types.ModuleType):
        def __getattr__(self, name):
            if not wrapped:
                raise KeyboardInterrupt
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt:
                raise ImportError("initialization failed") from None

    monkeypatch.setitem(sys.modules, "visctrl.cli.app", Interrupted("visctrl.cli.app"))
    assert entry() == 130
    assert capsys.readouterr().err.strip() == "visctrl: interrupted"


# ----------------------------------------------------------------------------- bounds
def _refused_before_the_folder(run_cli, tmp_path, args, starts: str, code: int = 1):
    """``visctrl ARGS --out o`` refused at once with one line ``starts``, exit ``code``, no ``o``.

    ``code`` 1 for a value the scenario or the library refuses, 2 for an
    option's value the command refuses (a usage error).
    """
    out = tmp_path / "o"
    start = time.perf_counter()
    proc = run_cli(*args, "--out", out, "--no-figures")
    assert time.perf_counter() - start < 5.0  # a guard: checked before any work
    line = proc.stderr.strip()
    assert proc.returncode == code and "\n" not in line, proc.stderr
    assert line.startswith(f"visctrl: error: {starts}"), line
    assert not out.exists()
    return line


@pytest.mark.parametrize(
    ("rate", "duration", "starts"),
    [
        (0.001, 2000.0, "camera.frame_rate: 1000000 RK4 sub-steps a frame, more than 1000"),
        (1e-6, 2e6, "camera.frame_rate: 1000000000 RK4 sub-steps a frame, more than 1000"),
        (1.0, 2e5, "camera.frame_rate: 200000000 RK4 steps in all, more than 100000000"),
    ],
)
def test_a_sampled_camera_with_long_frames_is_refused_at_once(
    tmp_path, run_cli, rate, duration, starts
):
    # Its sub-steps, 1 ms each, are unrolled into the frame map: a million of
    # them is more than memory holds.
    f = tmp_path / "slow.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n[reference]\nshape = 'point'\n"
        f"[camera]\nframe_rate = {rate}\n[simulation]\nduration = {duration}\n"
    )
    line = _refused_before_the_folder(run_cli, tmp_path, ["simulate", f], starts)
    assert "VISCTRL_LIMITS" in line


@pytest.mark.parametrize(
    ("limits", "starts"),
    [
        ("max_steps=-1", "VISCTRL_LIMITS: max_steps: expected a whole number > 0, got -1"),
        ("max_cameras=2.5", "VISCTRL_LIMITS: max_cameras: expected a whole number > 0"),
        ("max_gain=nan", "VISCTRL_LIMITS: max_gain: expected a number > 0, got nan"),
        ("max_iterations=1e10", "VISCTRL_LIMITS: max_iterations: at most 2147483647"),
    ],
)
def test_a_bad_limit_names_itself(tmp_path, run_cli, monkeypatch, limits, starts):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    monkeypatch.setenv("VISCTRL_LIMITS", limits)
    _refused_before_the_folder(run_cli, tmp_path, ["simulate", f], starts)


def test_an_integer_of_too_many_digits_is_named_by_its_key(tmp_path, run_cli):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + "[camera]\nseed = " + "7" * 5000 + "\n")
    starts = "camera.seed: an integer of 5000 digits, more than the 4300 that Python reads"
    _refused_before_the_folder(run_cli, tmp_path, ["simulate", f], starts)


@pytest.mark.parametrize(
    ("extra", "starts", "code"),
    [
        (["--depth-range", "1:1e300"], "--depth-range: the camera at scale 50000 px/m and depth",
         2),
        (["--scale-range", "1e-300:1"], "--scale-range: the camera at scale 1e-300 px/m", 2),
        (["--scale-range", "1:1e300"], "--scale-range: the camera at scale 1e+300 px/m", 2),
        (["--random", "1000000000"], "--random: 1000000000 runs per law, more than 1000000 (",
         2),
    ],
)  # fmt: skip
def test_random_cameras_no_run_can_take_are_refused_before_the_sweep(
    tmp_path, run_cli, extra, starts, code
):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    args = ["sweep", f, *(["--random", "2"] if "--random" not in extra else []), *extra]
    _refused_before_the_folder(run_cli, tmp_path, args, starts, code)


@pytest.mark.parametrize(
    "value, message",
    [
        ("-1", "visctrl: error: --duration: must be > 0, got -1"),
        ("1e9", "visctrl: error: --duration: 1e+09: simulation.dt: 1e+12 output steps, more"),
    ],
)
def test_reproduce_names_its_duration_option(tmp_path, run_cli, value, message):
    out = tmp_path / "o"
    proc = run_cli("reproduce", "--out", out, "--duration", value)
    assert proc.returncode == 2 and proc.stderr.startswith(message), proc.stderr
    assert proc.stderr.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize(
    "args, starts, code",
    [
        (["tune", "{f}", "--random", "0"], "--random: need at least one camera, got 0", 2),
        (["sweep", "{f}", "--theta=0:10:5", "--law", "algebraic-pi,,nominal-pi"],
         "--law: an empty name in 'algebraic-pi,,nominal-pi'", 2),
    ],
)  # fmt: skip
def test_counts_and_lists_are_named_as_given(tmp_path, run_cli, args, starts, code):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    _refused_before_the_folder(run_cli, tmp_path, [a.format(f=f) for a in args], starts, code)


def test_an_empty_out_is_a_usage_error(tmp_path, run_cli):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    proc = run_cli("simulate", f, "--out", "")
    assert proc.returncode == 2 and "argument --out: empty; give a folder" in proc.stderr


@pytest.mark.skipif(jit.compiler() is None, reason="no C compiler: nothing is compiled")
@pytest.mark.parametrize(
    "cache, starts",
    [
        ("relative/jit", "VISCTRL_CACHE_DIR: 'relative/jit' is not an absolute path"),
        ("{tmp}/open/jit", "JIT cache {tmp}/open/jit: its parent {tmp}/open is writable by"),
    ],
)
def test_an_unsafe_cache_is_refused_before_the_folder_is_made(
    tmp_path, run_cli, monkeypatch, cache, starts
):
    (tmp_path / "open").mkdir()
    os.chmod(tmp_path / "open", 0o777)
    monkeypatch.setenv("VISCTRL_CACHE_DIR", cache.format(tmp=tmp_path))
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    args = ["simulate", f, "--backend", "compiled"]
    _refused_before_the_folder(run_cli, tmp_path, args, starts.format(tmp=tmp_path))


# ----------------------------------------------------------------------------- error kinds
def test_a_bad_scenario_key_is_a_scenario_error_and_exits_1(tmp_path, run_cli):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + "[camera]\nnope = 1\n")
    with pytest.raises(errors.ScenarioError, match=r"^camera\.nope: unknown key$") as info:
        load_scenario(f)
    assert not isinstance(info.value, errors.UsageError)
    proc = run_cli("simulate", f, "--out", tmp_path / "o", "--no-figures")
    assert proc.returncode == 1 and proc.stderr == f"visctrl: error: {info.value}\n"
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    "args, starts",
    [
        (["sweep", "{f}", "--random", "2", "--tol", "nan"],
         "--tol: must be a finite number > 0, got nan"),
        (["sweep", "{f}", "--random", "2", "--chunk", "0"], "--chunk: must be >= 1, got 0"),
        (["sweep", "{f}", "--theta=0:10:5", "--seed", "7"], "--seed: applies only with --random"),
        (["noise", "{f}", "--frame-rate", "-5"], "--frame-rate: must be a finite number > 0"),
        (["noise", "{f}", "--frame-rate", "500", "--horizons", "0.1,"],
         "--horizons: expected a comma-separated list, got '0.1,'"),
        (["reproduce", "--duration", "-1"], "--duration: must be > 0, got -1"),
    ],
)  # fmt: skip
def test_a_bad_option_is_a_usage_error_and_exits_2(tmp_path, run_cli, args, starts):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    _refused_before_the_folder(run_cli, tmp_path, [a.format(f=f) for a in args], starts, 2)


def test_an_unknown_option_is_told_with_the_commands_usage(tmp_path, run_cli):
    proc = run_cli("simulate", tmp_path / "s.toml", "--out", tmp_path / "o", "--bogus", "1")
    assert proc.returncode == 2 and proc.stderr.startswith("usage: visctrl simulate ")
    told = proc.stderr.strip().splitlines()[-1]
    assert told == "visctrl simulate: error: unrecognized arguments: --bogus 1"
    assert not (tmp_path / "o").exists()


def test_the_commands_option_checks_raise_usage_errors():
    from visctrl.cli import options

    with pytest.raises(errors.UsageError, match=r"^--seed: applies only with --random$") as info:
        options._only_with(argparse.Namespace(random=None, seed=7), "--random", "--seed")
    assert not isinstance(info.value, errors.ScenarioError)
    options._only_with(argparse.Namespace(random=2, seed=7), "--random", "--seed")  # meant
    # What the scenario refuses, once an option put it there, is said of the option.
    with pytest.raises(errors.UsageError, match=r"^--duration: must be > 0, got -1"):
        options._set_by_option(Scenario.paper(), "--duration", "simulation.duration", -1.0)
    with pytest.raises(errors.UsageError, match=r"^--horizons: expected comma-separated numbers"):
        options._csv_list("0.1,x", "--horizons", float)
    with pytest.raises(errors.UsageError, match=r"^--tol: must be a finite number > 0, got inf"):
        options._finite_positive("--tol", float("inf"))
    with pytest.raises(errors.UsageError, match=r"^--seed: must be >= 0, got -1$"):
        options._at_least("--seed", -1, 0)
    assert options._finite_positive("--tol", 0.5) == 0.5
    assert options._at_least("--seed", 0, 0) == 0


def test_an_unsafe_output_folder_is_an_output_error_and_exits_1(tmp_path, run_cli):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real)
    with pytest.raises(errors.OutputError, match="is a symbolic link") as info:
        ResultFolder(link)
    assert isinstance(info.value, OSError) and not isinstance(info.value, errors.UsageError)
    proc = run_cli("simulate", f, "--out", link, "--no-figures")
    assert proc.returncode == 1
    assert (
        proc.stderr == f"visctrl: error: --out: {link} is a symbolic link; give the folder itself\n"
    )
    assert not any(real.iterdir())


@pytest.mark.parametrize("name", sorted(n for n in errors.__all__ if n[0].isupper()))
def test_every_visctrl_error_has_its_exit_status(monkeypatch, run_cli, name):
    # Raised by a command: usage errors exit 2, as argparse's own; the others 1.
    cls = getattr(errors, name)
    cli = importlib.import_module("visctrl.cli.app")

    def command(args, start):
        raise cls("key: bad value\x1b[31m")

    monkeypatch.setitem(cli._COMMANDS, "cache", command)
    proc = run_cli("cache", "path")
    assert proc.returncode == (2 if issubclass(cls, errors.UsageError) else 1)
    assert proc.stderr == "visctrl: error: key: bad value\\x1b[31m\n"
