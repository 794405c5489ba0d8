"""SIGINT, SIGTERM and SIGHUP sent to running ``noise``, ``sweep`` and ``tune`` commands.

What is measured
----------------
For each command and each signal, ``--tries`` runs of the command (in a
process of its own, through ``tests/_signal_tries.py``), each sent the signal
at a random moment of its setup or of its work (for ``tune``: IPOPT's
iterations and the baselines after), optionally with every core kept busy by
burner processes (``--load``).  A try is honoured when the command returns
within a second of the signal with the signal's exit status (130, 143, 129)
and a result folder, where it had made one, marked incomplete with the
signal's reason and holding what was finished (for ``sweep`` as many rows as
its summary counts, whole chunks), or marked complete where the signal came
as the finished results were being put in place.

Prints a table of honoured tries and the slowest stop, per command and signal;
``benchmarks/run.py`` writes the totals into ``docs/benchmarks.md``.

Run with ``python benchmarks/stress_signals.py [--tries N] [--load]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import subprocess
import sys
import time
from pathlib import Path

from _record import Row, report

ROOT = Path(__file__).resolve().parent.parent
TRIES = ROOT / "tests" / "_signal_tries.py"
COMMANDS = ("noise", "sweep", "tune")
SIGNALS = ("SIGINT", "SIGTERM", "SIGHUP")
REASON = {"SIGINT": "interrupted", "SIGTERM": "terminated", "SIGHUP": "hung up"}


def _burn(stop) -> None:  # pragma: no cover - a load process
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def honoured(row: dict) -> bool:
    """Whether one try's command stopped as it should, keeping what it had."""
    if row.get("hung") or row["code"] != row["expected"]:
        return False
    if row["stop_s"] is None or row["stop_s"] >= 1.0:
        return False
    kept = row["kept"]
    if kept is None:
        return row["phase"] == "setup"  # stopped before it made its folder
    if kept["status"] == {"complete": True, "reason": None}:
        return True  # the signal came as the finished results were put in place
    if kept["status"] != {"complete": False, "reason": REASON[row["signal"]]}:
        return False
    if row["command"] == "sweep":
        return kept["rows"] == kept["summary_runs"] and kept["rows"] % 8 == 0
    if row["command"] == "tune" and row["phase"] != "setup":
        return "tune_status" in kept
    return True


def run(command: str, signal: str, tries: int, seed: int) -> list[dict]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), *sys.path])}
    proc = subprocess.run(
        [sys.executable, str(TRIES), command, signal, str(tries), str(seed)],
        capture_output=True,
        text=True,
        timeout=60 * tries,
        env=env,
    )
    rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    if proc.returncode != 0 and not any(r.get("hung") for r in rows):
        rows.append({"command": command, "signal": signal, "hung": True})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tries", type=int, default=10, help="tries per command and signal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--load", action="store_true", help="keep every core busy meanwhile")
    args = ap.parse_args()
    stop = multiprocessing.Event()
    burners = []
    if args.load:
        burners = [
            multiprocessing.Process(target=_burn, args=(stop,), daemon=True)
            for _ in range(os.cpu_count() or 1)
        ]
        for b in burners:
            b.start()
    start = time.monotonic()
    totals, slowest = 0, 0.0
    print(f"{'command':8} {'signal':8} honoured  slowest stop (s)")
    try:
        for k, command in enumerate(COMMANDS):
            for j, signal in enumerate(SIGNALS):
                rows = run(command, signal, args.tries, args.seed + 10 * k + j)
                good = sum(honoured(r) for r in rows if not r.get("hung"))
                stops = [r["stop_s"] for r in rows if r.get("stop_s") is not None]
                worst = max(stops, default=float("nan"))
                totals += good
                slowest = max(slowest, worst)
                print(f"{command:8} {signal:8} {good:2d}/{args.tries}     {worst:.3f}", flush=True)
    finally:
        stop.set()
        for b in burners:
            b.join(timeout=5)
    n = len(COMMANDS) * len(SIGNALS) * args.tries
    load = ", every core kept busy" if args.load else ""
    result = (
        f"**{totals}/{n} honoured**; slowest stop {slowest:.2f} s; "
        f"{time.monotonic() - start:.0f} s in all"
    )
    print(result)
    what = (
        "SIGINT, SIGTERM and SIGHUP sent at random moments of a running `noise`, `sweep` and "
        "`tune` (setup, runs, IPOPT's iterations, the baselines), "
        f"{args.tries} tries per command and signal{load}"
    )
    report(
        __file__,
        [Row(what, result, "every try stops within a second, keeping what was finished")],
    )


if __name__ == "__main__":
    main()
