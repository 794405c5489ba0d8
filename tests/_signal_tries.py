"""Signals sent to a running ``visctrl`` command, in this process: honoured, and what was kept.

``python tests/_signal_tries.py COMMAND[,COMMAND...] SIGNAL[,SIGNAL...] TRIES [SEED]``
runs each command TRIES times through :func:`visctrl.cli.app.main`, the signals
taken in turn, and sends the signal from a thread at a random moment of a
phase of the command's work (its setup, its runs, for ``tune`` IPOPT's
iterations and the baselines after).  It prints one JSON line per try: the
exit status, the seconds from the signal to the command's return, and what
the result folder kept.  A command that has not returned :data:`DEADLINE_S`
after the signal ends this process (the signal was not honoured).

``tests/test_interrupts.py`` runs it in a process of its own, since a signal
that arrives when no command takes it stops the process that gets it;
``benchmarks/stress_signals.py`` runs it many times over.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

#: A command that has not returned this long after the signal has not honoured it.
DEADLINE_S = 20.0

#: The exit status and the reason of a command stopped by each signal.
EXIT = {"SIGINT": 130, "SIGTERM": 143, "SIGHUP": 129}
REASON = {"SIGINT": "interrupted", "SIGTERM": "terminated", "SIGHUP": "hung up"}

#: A sampled kinematic scenario: the paper's arm seen at 1 kHz with noise.
SAMPLED = """
[camera]
frame_rate = 1000.0
noise_px = 0.5
[arm]
link_lengths = [0.3, 0.21]
[simulation]
duration = 1.5
"""

#: The paper's arm over a short run.
SHORT = "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = {duration}\n"

#: Where in a command's work a signal is sent: the function whose ``n``-th
#: call starts the phase (``None``: from the command's start).  The runs'
#: phases start once some runs are done, which the folder must then keep.
PHASES = {
    "noise": {"setup": None, "runs": ("visctrl.studies.noise", "_run_batch", 2)},
    "sweep": {"setup": None, "runs": ("visctrl.studies.sweep", "_tally_chunk", 3)},
    "tune": {
        "setup": None,
        "ipopt": ("visctrl.tuning.rounds", "_Progress.eval", 1),
        "baselines": ("visctrl.tuning.tuner", "GainTuner.grid_baseline", 1),
    },
}


def _arguments(command: str, folder: Path, out: Path) -> list[str]:
    """Arguments of a run of ``command`` that lasts far longer than the delays."""
    f = folder / f"{command}.toml"
    if command == "noise":
        f.write_text(SAMPLED)
        return ["noise", str(f), "--out", str(out), "--runs", "100000", "--horizons", "0.1,1"]
    if command == "sweep":
        f.write_text(SHORT.format(duration=0.2))
        return ["sweep", str(f), "--out", str(out), "--theta=0:359.9:0.1", "--chunk", "8"]
    if command == "tune":
        f.write_text(SHORT.format(duration=0.5))
        return ["tune", str(f), "--out", str(out), "--command-max", "0.5", "--theta=0:90:45"]
    raise ValueError(f"command: unknown {command!r}")


def kept(command: str, out: Path) -> dict:
    """What a stopped command left in its result folder."""
    status = json.loads((out / "status.json").read_text())
    status = {k: status[k] for k in ("complete", "reason")}  # beside the manifest
    got = {"status": status, "files": sorted(p.name for p in out.iterdir())}
    if command == "noise" and (out / "noise.csv").exists():
        with open(out / "noise.csv") as fh:
            got["rows"] = len(list(csv.DictReader(fh)))
    if command == "sweep" and (out / "runs.csv").exists():
        with open(out / "runs.csv") as fh:
            got["rows"] = len(list(csv.DictReader(fh)))
        summary = json.loads((out / "summary.json").read_text())
        got["summary_runs"] = summary["runs"]
        got["summary_complete"] = summary["complete"]
    if command == "tune" and (out / "tune.json").exists():
        got["tune_status"] = json.loads((out / "tune.json").read_text())["status"]
    return got


class _Phase:
    """An event set at the ``n``-th call of a function (a class's method as ``Class.name``)."""

    def __init__(self, where):
        self.event = threading.Event()
        self.undo = None
        if where is None:
            self.event.set()
            return
        module, name, n = where
        calls = []
        owner = sys.modules[module]
        *path, attr = name.split(".")
        for part in path:
            owner = getattr(owner, part)
        original = getattr(owner, attr)
        event = self.event

        def marked(*args, **kwargs):
            calls.append(1)
            if len(calls) >= n:
                event.set()
            return original(*args, **kwargs)

        setattr(owner, attr, marked)
        self.undo = lambda: setattr(owner, attr, original)


def one_try(command: str, name: str, phase: str, delay: float, folder: Path) -> dict:
    """Run ``command``; send signal ``name`` ``delay`` s into ``phase``; what happened."""
    from visctrl.cli.app import main

    out = folder / f"out-{command}-{name}-{time.monotonic_ns()}"
    argv = _arguments(command, folder, out)
    signum = getattr(signal, name)
    sent = {}
    running = threading.Event()
    running.set()
    started = _Phase(PHASES[command][phase])

    def send():
        # From when the command line takes the signal (before that it is
        # Python's, or for SIGTERM and SIGHUP the system's) and the phase began.
        while running.is_set() and not getattr(signal.getsignal(signum), "notes", False):
            time.sleep(0.001)
        while running.is_set() and not started.event.wait(0.01):
            pass
        time.sleep(delay)
        if running.is_set():
            sent["at"] = time.monotonic()
            os.kill(os.getpid(), signum)

    def deadline():
        # Taken and gone on with: this process says so and ends, so that
        # nothing waits on it for ever.
        while running.is_set() and "at" not in sent:
            time.sleep(0.01)
        if "at" in sent and not done.wait(DEADLINE_S):
            print(json.dumps({"command": command, "signal": name, "phase": phase, "hung": True}))
            sys.stdout.flush()
            os._exit(3)

    done = threading.Event()
    threads = [threading.Thread(target=f, daemon=True) for f in (send, deadline)]
    for t in threads:
        t.start()
    try:
        code = main(argv)
    finally:
        running.clear()
        done.set()
        if started.undo is not None:
            started.undo()
    returned = time.monotonic()
    for t in threads:
        t.join(timeout=1.0)
    row = {
        "command": command,
        "signal": name,
        "phase": phase,
        "delay": round(delay, 3),
        "code": code,
        "expected": EXIT[name],
        "stop_s": None if "at" not in sent else round(returned - sent["at"], 3),
    }
    row["kept"] = kept(command, out) if (out / "status.json").exists() else None
    return row


def main(argv: list[str]) -> int:
    # Imported first: a signal that cuts an import short leaves a module half
    # made for the next try in this process, as no real command ever sees.
    import visctrl.cli.app  # noqa: F401
    import visctrl.plots  # noqa: F401
    import visctrl.run.simulation  # noqa: F401
    import visctrl.studies.noise  # noqa: F401
    import visctrl.studies.sweep  # noqa: F401
    import visctrl.tuning.rounds  # noqa: F401
    import visctrl.tuning.tuner  # noqa: F401

    commands, names = argv[0].split(","), argv[1].split(",")
    tries = int(argv[2])
    rng = random.Random(int(argv[3]) if len(argv) > 3 else 0)
    for name in names:
        # The command line takes SIGTERM and SIGHUP only where they would stop it.
        handler = signal.default_int_handler if name == "SIGINT" else signal.SIG_DFL
        signal.signal(getattr(signal, name), handler)
    with tempfile.TemporaryDirectory() as tmp:
        for command in commands:
            phases = list(PHASES[command])
            for i in range(tries):
                # Every signal in every phase.
                name = names[i % len(names)]
                phase = phases[(i // len(names)) % len(phases)]
                delay = rng.uniform(0.0, 0.4)
                for _ in range(4):
                    row = one_try(command, name, phase, delay, Path(tmp))
                    if row["stop_s"] is not None:
                        break
                    delay /= 4  # the phase ended, and the command, before the signal: sooner
                print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
