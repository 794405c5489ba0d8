"""Interrupts: SIGINT, SIGTERM and SIGHUP stop every command within a second, keeping its work.

An interrupt that lands while CasADi's bindings convert an argument is taken
for a type mismatch and lost (the call goes on); these tests make one land
there and hold the watched block to stopping all the same.  The commands are
signalled as they run, in a process of their own (``tests/_signal_tries.py``),
at random moments of their setup and their work.
"""

import importlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import visctrl as vc
from visctrl import interrupts
from visctrl.cli.app import main

HERE = Path(__file__).parent


class _Trap(np.ndarray):
    """An array whose conversion by CasADi's bindings sends this process a SIGINT once.

    The bindings call ``astype`` while they convert it, inside the overload
    resolution that takes an exception for a type that does not fit.
    """

    armed = False

    def astype(self, *args, **kwargs):
        if _Trap.armed:
            _Trap.armed = False
            os.kill(os.getpid(), signal.SIGINT)
        return np.asarray(self).astype(*args, **kwargs)


@pytest.fixture
def trap():
    """Arrays that lose an interrupt in CasADi's conversion, with Ctrl-C raising."""
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    _Trap.armed = True
    yield lambda values: np.asarray(values, dtype=float).view(_Trap)
    _Trap.armed = False
    signal.signal(signal.SIGINT, previous)
    interrupts.forget()


def _double():
    x = ca.SX.sym("x", 3)
    return ca.Function("double", [x], [2 * x])


def test_casadis_argument_conversion_loses_an_interrupt(trap):
    # What the rest is about: the call goes on as if nothing had happened.
    out = _double()(trap([0.0, 1.0, 2.0]))
    np.testing.assert_array_equal(np.array(out).ravel(), [0.0, 2.0, 4.0])
    assert not _Trap.armed  # the signal was sent, inside the conversion


def test_a_watched_block_stops_on_an_interrupt_casadi_lost(trap):
    f = _double()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt), interrupts.watching():
        f(trap([0.0, 1.0, 2.0]))  # the interrupt is lost here
        while time.monotonic() - start < 10:
            f(np.zeros(3))  # and the work goes on
    assert time.monotonic() - start < 1.0
    assert interrupts.pending() is None  # dealt with once it left the block


def test_an_error_while_an_interrupt_is_pending_leaves_as_that_interrupt(trap):
    with pytest.raises(KeyboardInterrupt) as info, interrupts.watching():
        _double()(trap([1.0, 2.0, 3.0]))
        raise NotImplementedError("Wrong number or type of arguments for 'Function_call'")
    assert isinstance(info.value.__cause__, NotImplementedError)


def test_a_block_that_ends_with_an_interrupt_pending_raises_it(trap):
    with pytest.raises(KeyboardInterrupt), interrupts.watching():
        _double()(trap([1.0, 2.0, 3.0]))


def test_check_stops_a_worker_thread(trap):
    # A batch's threads integrate side by side; an interrupt stops them too.
    raised = []

    def work():
        try:
            while True:
                interrupts.check()
                time.sleep(0.001)
        except KeyboardInterrupt:
            raised.append(time.monotonic())

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt), interrupts.watching():
        _double()(trap([1.0, 2.0, 3.0]))
        worker.join(timeout=5)
    assert raised and raised[0] - start < 1.0


def test_a_noise_study_stops_on_a_lost_interrupt_and_keeps_its_runs(trap, monkeypatch):
    import visctrl.studies.noise as noise

    s = vc.Scenario.paper().replace(camera={"frame_rate": 1000.0})
    batches = []
    run_batch = noise._run_batch

    def lost_on_the_third(models, *args):
        batches.append(1)
        if len(batches) == 3:
            for m in models:
                m.p = np.asarray(m.p, dtype=float).view(_Trap)  # the next chunk's conversion
        return run_batch(models, *args)

    monkeypatch.setattr(noise, "_run_batch", lost_on_the_third)
    monkeypatch.setattr(noise, "RUN_BATCH", 4)
    start = time.monotonic()
    with pytest.raises(KeyboardInterrupt) as info:
        noise.noise_study(s, runs=400, horizons=[0.02], estimators=["least-squares"])
    assert time.monotonic() - start < 30
    assert info.value.partial.runs == 8  # the two batches before, whole
    assert not info.value.partial.complete


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
@pytest.mark.parametrize("before", ["default", "ignored"])
def test_the_command_line_takes_a_signal_only_where_it_would_stop_it(monkeypatch, name, before):
    # Ignored by whoever started us (nohup, a background job): left so.
    import visctrl.cli.app as cli

    signum = getattr(signal, name)
    seen = []

    def command(args, start):
        seen.append(signal.getsignal(signum))
        return 0

    monkeypatch.setitem(cli._COMMANDS, "cache", command)
    handler = signal.SIG_DFL if before == "default" else signal.SIG_IGN
    previous = signal.signal(signum, handler)
    try:
        assert main(["cache", "path"]) == 0
        assert signal.getsignal(signum) is handler
    finally:
        signal.signal(signum, previous)
    assert interrupts.raises_interrupt(seen[0]) is (before == "default")


@pytest.mark.parametrize(
    "name, code, line",
    [("SIGINT", 130, "interrupted"), ("SIGTERM", 143, "terminated"), ("SIGHUP", 129, "hung up")],
)
def test_each_signal_has_its_exit_status_and_reason(
    tmp_path, monkeypatch, capsys, name, code, line
):
    simulation = importlib.import_module("visctrl.run.simulation")  # the module, not the function

    signum = getattr(signal, name)
    real = simulation.simulate

    def signalled(*args, **kwargs):
        os.kill(os.getpid(), signum)
        return real(*args, **kwargs)

    monkeypatch.setattr(simulation, "simulate", signalled)
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n")
    # Taken by the command line only where it would stop the program.
    default = signal.default_int_handler if name == "SIGINT" else signal.SIG_DFL
    previous = signal.signal(signum, default)
    out = tmp_path / "o"
    try:
        assert main(["simulate", str(f), "--out", str(out), "--no-figures"]) == code
    finally:
        signal.signal(signum, previous)
    kept = f"; what was finished is in {out}, marked incomplete (status.json)"
    assert capsys.readouterr().err.strip().splitlines()[-1] == f"visctrl: {line}{kept}"
    status = json.loads((out / "status.json").read_text())
    assert (status["complete"], status["reason"]) == (False, line)


def _tries(commands: str, tries: int, seed: int) -> list[dict]:
    proc = subprocess.run(
        [sys.executable, str(HERE / "_signal_tries.py"), commands, "SIGINT,SIGTERM,SIGHUP"]
        + [str(tries), str(seed)],
        capture_output=True,
        text=True,
        timeout=240,
        env={**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), *sys.path])},
    )
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, (proc.returncode, rows[-1:], proc.stderr[-2000:])
    return rows


@pytest.mark.parametrize("command", ["noise", "sweep", "tune"])
def test_every_signal_stops_a_running_command_within_a_second(command):
    rows = _tries(command, 10, seed={"noise": 1, "sweep": 2, "tune": 3}[command])
    assert len(rows) == 10
    from _signal_tries import REASON

    for r in rows:
        where = f"{r['signal']} {r['delay']} s into {command}'s {r['phase']}: {r}"
        assert r["code"] == r["expected"], where
        assert r["stop_s"] is not None and r["stop_s"] < 1.0, where
        kept = r["kept"]
        if r["phase"] != "setup":
            assert kept is not None, where  # the folder was made before the work
        if kept is None:
            continue
        if kept["status"]["complete"]:
            # The signal came as the finished results were put in place (a move
            # holds it back): complete they are.
            assert kept["status"]["reason"] is None, where
            continue
        assert kept["status"] == {"complete": False, "reason": REASON[r["signal"]]}, where
        if command == "sweep":
            # Whole chunks, as many rows as the summary counts.
            assert kept["rows"] == kept["summary_runs"] and kept["rows"] % 8 == 0, where
            assert kept["summary_complete"] is False, where
            if r["phase"] == "runs":
                assert kept["rows"] >= 16, where
        if command == "noise" and r["phase"] == "runs":
            assert kept["rows"] > 0, where  # the runs finished are in noise.csv
        if command == "tune" and r["phase"] != "setup":
            assert "tune_status" in kept, where  # the best point found so far
        if command == "tune" and r["phase"] == "baselines":
            assert kept["tune_status"] != "Interrupted", where  # the tuned point stands


def _on_a_terminal(argv: list[str]) -> tuple[int, int]:
    """``argv`` run on a terminal of its own (a pty): the child's pid and the terminal's fd."""
    pty = pytest.importorskip("pty")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE.parent), *sys.path])}
    pid, fd = pty.fork()
    if pid == 0:  # pragma: no cover - the child
        # As a shell starts it, whoever started the tests (nohup ignores SIGHUP).
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
        os.execve(sys.executable, argv, env)
    return pid, fd


def _exit_code(pid: int, seconds: float, what: str) -> int:
    """The child's exit code once it ends within ``seconds``; killed and failed otherwise."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        time.sleep(0.05)
    os.kill(pid, signal.SIGKILL)
    os.waitpid(pid, 0)
    pytest.fail(f"{what} went on after its terminal closed")


def test_a_closed_terminal_stops_a_sweep_and_keeps_its_rows(tmp_path):
    # SIGHUP as a terminal sends it: the command's terminal is gone, and so is
    # every write to it.
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n")
    out = tmp_path / "o"
    argv = [sys.executable, "-m", "visctrl", "sweep", str(f), "--out", str(out)]
    pid, fd = _on_a_terminal(argv + ["--theta=0:359.9:0.1", "--chunk", "8"])
    try:
        # Until the staging folder holds some rows; the terminal reads what comes.
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            staged = list(tmp_path.glob(".o.partial-*/runs.csv"))
            if staged and len(staged[0].read_text().splitlines()) > 16:
                break
            if select.select([fd], [], [], 0.05)[0]:
                os.read(fd, 4096)  # a full terminal would hold the command up
    finally:
        os.close(fd)  # the terminal hangs up
    closed = time.monotonic()
    code = _exit_code(pid, 15, "the sweep")
    assert time.monotonic() - closed < 5
    assert code == 129
    status = json.loads((out / "status.json").read_text())
    assert (status["complete"], status["reason"]) == (False, "hung up")
    rows = (out / "runs.csv").read_text().splitlines()[1:]
    summary = json.loads((out / "summary.json").read_text())
    assert len(rows) == summary["runs"] > 0 and summary["complete"] is False


_AFTER_HANGUP = """
import os, signal, sys, time
from visctrl import interrupts
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGHUP})
with interrupts.stop_signals():
    os.write(1, b"ready\\n")  # one write, which the terminal takes whole
    deadline = time.monotonic() + 60
    while os.isatty(1) and time.monotonic() < deadline:
        time.sleep(0.01)  # until the terminal has hung up; its SIGHUP waits
    try:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGHUP})
        time.sleep(60)
    except KeyboardInterrupt:
        print("stopped after the hang-up", flush=True)  # to the terminal that is gone
        os._exit(7)
os._exit(1)
"""


def test_a_hang_up_handled_after_the_terminal_is_gone_still_leaves_it(tmp_path):
    # Once a terminal has hung up it no longer reads as one (every request
    # to it fails with EIO): the handler, which may run only after that,
    # still sends the writes that went to it nowhere.
    pid, fd = _on_a_terminal([sys.executable, "-c", _AFTER_HANGUP])
    try:
        seen, deadline = b"", time.monotonic() + 30
        while b"\n" not in seen and time.monotonic() < deadline:
            if select.select([fd], [], [], 0.05)[0]:
                seen += os.read(fd, 4096)
    finally:
        os.close(fd)  # the terminal hangs up
    code = _exit_code(pid, 10, "the child")
    assert b"ready" in seen
    assert code == 7


@pytest.mark.parametrize("where", ["_rank", "tuned_scenario"])
def test_a_tuning_stopped_while_it_keeps_its_best_point_still_keeps_it(
    tmp_path, monkeypatch, capsys, where
):
    # After IPOPT, a round's point is ranked and the result assembled: an
    # interrupt then waits for them, and the point is written.
    tune = importlib.import_module("visctrl.tuning.tuner")  # the module, not the function

    real = getattr(tune.GainTuner, where)
    sent = []

    def signalled(self, *args, **kwargs):
        if not sent:
            sent.append(1)
            os.kill(os.getpid(), signal.SIGINT)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(tune.GainTuner, where, signalled)
    f = tmp_path / "s.toml"
    f.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.3\n")
    out = tmp_path / "o"
    argv = ["tune", str(f), "--out", str(out), "--command-max", "0.5", "--max-iter", "5"]
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        assert main(argv) == 130
    finally:
        signal.signal(signal.SIGINT, previous)
    assert sent
    assert json.loads((out / "tune.json").read_text())["status"] == "Interrupted"
    assert (out / "tuned.toml").is_file()
    assert json.loads((out / "status.json").read_text())["reason"] == "interrupted"


def test_a_solve_left_behind_keeps_its_callback_alive():
    # IPOPT calls its iteration callback, a Python object, until it stops; a
    # caller that leaves on an interrupt drops its reference, and a callback
    # collected meanwhile is a crash in IPOPT's thread.
    import _thread
    import gc
    import weakref

    from visctrl.tuning.rounds import _solve_waiting

    class Callback:
        abandoned = False

    release, calls = threading.Event(), []

    def solver(cb_ref):
        _thread.interrupt_main()  # the caller leaves while the solve runs
        assert release.wait(timeout=10.0)
        calls.append(cb_ref() is not None)  # the solve's next call into its callback
        return {}

    cb = Callback()
    ref = weakref.ref(cb)
    with pytest.raises(KeyboardInterrupt):
        _solve_waiting(lambda **kw: solver(ref), {}, cb)
    assert cb.abandoned
    del cb
    gc.collect()
    release.set()
    worker = next(t for t in threading.enumerate() if t.name == "visctrl-ipopt")
    worker.join(timeout=10.0)
    assert calls == [True] and not worker.is_alive()
    del worker
    gc.collect()
    assert ref() is None  # let go once the solve is done


_TWICE = """
import os, signal, sys, threading, time, types
from visctrl import interrupts

def monotonic(fired=[]):
    # The second signal, as it lands in the first one's handler: where that
    # handler reads the clock.
    if threading.current_thread() is threading.main_thread() and not fired:
        fired.append(1)
        os.kill(os.getpid(), signal.SIGINT)
    return time.monotonic()

with interrupts.stop_signals():
    try:
        with interrupts.watching():
            interrupts.time = types.SimpleNamespace(monotonic=monotonic, sleep=time.sleep)
            print("ready", flush=True)
            end = time.monotonic() + 30
            while time.monotonic() < end:
                pass
    except KeyboardInterrupt:
        sys.exit(130)
sys.exit(3)
"""


def test_a_signal_inside_the_handler_of_another_stops_the_program():
    # A second signal runs its handler inside the first one's, between any two
    # of its steps: a handler that took a lock (or started a thread, which
    # waits on one) waited for itself for ever.
    env = dict(os.environ, PYTHONPATH=str(HERE.parent))
    proc = subprocess.Popen(
        [sys.executable, "-c", _TWICE], stdout=subprocess.PIPE, env=env, text=True
    )
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        assert ready and proc.stdout.readline().strip() == "ready"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=10) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        proc.stdout.close()


class _SignallingLock:
    """A lock that sends this process a SIGINT as it is first released."""

    def __init__(self, lock):
        self.lock, self.armed = lock, True

    def __enter__(self):
        return self.lock.__enter__()

    def __exit__(self, *exc):
        out = self.lock.__exit__(*exc)
        if self.armed:
            self.armed = False
            os.kill(os.getpid(), signal.SIGINT)
        return out


def test_a_signal_as_a_watched_block_starts_leaves_nothing_set(monkeypatch):
    # Raised while the block sets up (its depth counted, its handlers in place):
    # the depth, the handlers and the pending interrupt are all undone.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        monkeypatch.setattr(interrupts, "_lock", _SignallingLock(interrupts._lock))
        with pytest.raises(KeyboardInterrupt):
            with interrupts.watching():
                pytest.fail("the block ran")
        assert interrupts._depth == 0 and interrupts.pending() is None
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        monkeypatch.undo()
        with interrupts.watching():  # the next block is not stopped by it
            done = True
        assert done
    finally:
        signal.signal(signal.SIGINT, previous)
        interrupts.forget()
