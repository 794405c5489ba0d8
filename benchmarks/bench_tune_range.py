"""The README's tuning command, and its tuned gains where it did not tune, on python-control.

What is measured
----------------
``visctrl tune examples/paper_dynamic.toml --out DIR --tau-max 200
--theta=-180:180 --starts 3`` (the README's command: the paper's dynamic case,
every camera angle by the exchange method with its dense check every degree,
from the scenario's start and three random ones; the default limits beside
the torque's: the error below 0.05 px over the last second, each joint PD's
damping ratio at least 0.5; the law started bumpless, as tuning does by
default; no baselines, which a camera range leaves out by default,
``benchmarks/bench_baselines.py`` measures them): the whole command's wall
time, first as a command of its own on an empty compile cache (a user's
first run; ``--no-cold`` skips it), then in
this process with that cache full (target: under 3 minutes on the 2-core
machine; past ``--deadline`` seconds, 1800 by default, it is interrupted as
a user would, and keeps its best point), IPOPT's status and iterations over
the exchange rounds, and whether the dense check held.

Then the command's own start check (``tune.json``'s ``start_check``: the
tuned gains from the eight random starts ``--check-starts`` draws by default,
which the tuning did not include, run as ``tuned.toml`` runs them, its drives
saturating at the torque limit): how many hold the limits, the largest
commanded torque's excess, and the runs that failed.

Then the tuned gains at cameras and starts it did not tune, each run on the
python-control back end (``backend="control"``): theta = 75, -135, 12 and 170
degrees, from the scenario's start and from two random starts of another
seed; for each, the peak joint torque against the limit (target: within 2 %),
the largest image error over the last second (target: below 0.1 px) and each
joint PD's least damping ratio along the run (target: at least 0.5).

``--scenario FILE`` tunes another scenario the same way (``--theta``,
``--starts`` and ``--tau-max`` set the range, the starts and the limit);
``--skip-outside`` leaves the python-control runs out.  ``benchmarks/run.py`` writes its rows into
``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _record import Row, report

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default=str(ROOT / "examples" / "paper_dynamic.toml"))
    ap.add_argument("--theta", default="-180:180")
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--tau-max", type=float, default=200.0)
    ap.add_argument("--skip-outside", action="store_true")
    ap.add_argument(
        "--deadline", type=float, default=1800.0, help="seconds before the tuning is interrupted"
    )
    ap.add_argument(
        "--no-cold", action="store_true", help="skip the first run, on an empty compile cache"
    )
    args = ap.parse_args()

    import visctrl
    from visctrl.cli.app import main as visctrl_main
    from visctrl.run.metrics import tracking_error
    from visctrl.tuning import random_starts
    from visctrl.tuning.check import damping_peaks, damping_ratio, settled_error

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "tuned"
        argv = ["tune", args.scenario, "--out", str(out), "--tau-max", f"{args.tau_max:g}"]
        argv += [f"--theta={args.theta}", "--starts", str(args.starts)]
        print("visctrl", " ".join(argv))
        # Both runs on one compile cache of their own: the first, a command of its
        # own, finds it empty (a user's first run); the second, this process, full.
        cache = Path(tmp) / "cache"
        cache.mkdir(mode=0o700)
        os.environ["VISCTRL_CACHE_DIR"] = str(cache)
        cold = None
        if not args.no_cold:
            first = [*argv[:3], str(Path(tmp) / "first"), *argv[4:]]
            t0 = time.perf_counter()
            try:
                done = subprocess.run(
                    [sys.executable, "-m", "visctrl", *first],
                    capture_output=True,
                    text=True,
                    timeout=args.deadline,
                    check=False,
                )
                cold = time.perf_counter() - t0
                print(f"first run, empty compile cache: exit {done.returncode}, {cold:.1f} s")
            except subprocess.TimeoutExpired:
                print(f"first run, empty compile cache: past the {args.deadline:.0f} s deadline")
                cold = float("inf")
        lines = io.StringIO()
        t0 = time.perf_counter()
        # Past the deadline the command is interrupted as a user would (Ctrl-C):
        # it keeps the best point found, and its figures say how far it got.
        signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGINT))
        signal.setitimer(signal.ITIMER_REAL, args.deadline)
        try:
            with contextlib.redirect_stderr(lines):
                code = visctrl_main(argv)
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
        wall = time.perf_counter() - t0
        err = lines.getvalue().splitlines()
        print("\n".join(line for line in err if "iteration" not in line))
        data = json.loads((out / "tune.json").read_text())
        tuned = visctrl.load_scenario(out / "tuned.toml")
    ex = data.get("exchange", {})
    rounds = ex.get("rounds", [])
    print(f"exit {code}, {wall:.1f} s; IPOPT {data['status']}, {data['iterations']} iterations, "
          f"{len(rounds)} exchange round(s), dense check holds: {ex.get('holds')}")  # fmt: skip
    for rec in rounds:
        print(f"  round {rec['round']}: working set {rec['working_set']}, {rec['status']}, "
              f"{rec['iterations']} iterations, dense {rec['dense']}")  # fmt: skip
    print(f"gains: {data['gains']}")
    rows = [
        Row(
            f"the README's tuning command (`{Path(args.scenario).name}`; "
            f"`--tau-max {args.tau_max:g} --theta={args.theta} --starts {args.starts}`, "
            "the default settled error ≤ 0.05 px "
            "over the last second and damping ratio ≥ 0.5; no baselines over a range)",
            f"**{wall:.0f} s** with the compiled objects cached"
            + ("" if cold is None else f" ({cold:.0f} s on a first run, its compile cache empty)")
            + f", exit {code}"
            + (f" (interrupted at the {args.deadline:.0f} s deadline)" if code == 130 else "")
            + f"; IPOPT `{data['status']}`, {data['iterations']} "
            f"iterations over {len(rounds)} exchange round(s); dense check (every 1°, "
            f"{1 + args.starts} starts) holds: {'yes' if ex.get('holds') else 'no'}",
            "< 3 min",
        )
    ]
    checked = data.get("start_check") or {}
    if checked.get("cameras"):
        worst = checked["worst"].get("tau", {})
        failed = {tuple(f["q0"]) for f in checked["failed"]}
        print(f"start check: {checked['held']} of {len(checked['starts'])} starts hold; "
              f"worst torque excess {worst.get('excess')}; {len(checked['failed'])} runs failed "
              f"from {len(failed)} start(s)")  # fmt: skip
        rows.append(
            Row(
                f"the README command's start check: its tuned gains from the "
                f"{len(checked['starts'])} random starts it did not tune for (`--check-starts`' "
                f"default), each at {checked['cameras']} camera angles 5° apart, compiled back "
                "end, run as `tuned.toml` runs them (the drives saturating at the torque limit)",
                f"the limits hold from **{checked['held']} of {len(checked['starts'])}**; "
                f"torque commanded up to **{100 * worst.get('excess', float('nan')):+.0f} %** of "
                f"the limit (of the runs that ran); {len(checked['failed'])} runs failed, from "
                f"{len(failed)} start(s) ("
                + (
                    checked["failed"][0]["error"].split(" between")[0]
                    if checked["failed"]
                    else "none"
                )
                + ")",
                "reported (a start is part of the problem)",
            )
        )
    if not args.skip_outside:
        base = visctrl.load_scenario(args.scenario)
        others = random_starts(base, 2, seed=101)
        taus, errs, zetas = [], [], []
        for theta in (75.0, -135.0, 12.0, 170.0):
            for q0 in (base.arm.q0, *others):
                sc = tuned.replace(camera={"theta_deg": theta}, arm={"q0": q0},
                                   robot={"tau_max": None})  # fmt: skip
                t1 = time.perf_counter()
                try:
                    run = visctrl.simulate(sc, backend="control")
                except visctrl.VisctrlError as e:
                    print(f"theta {theta:+6.1f} q0 {np.round(q0, 3)}: failed: {e}")
                    taus.append(np.inf)
                    errs.append(np.inf)
                    zetas.append(0.0)
                    continue
                sig = run.signals
                t = sig["time"] if "time" in sig else sc.simulation.time
                tau = max(np.abs(sig[k]).max() for k in ("tau[0]", "tau[1]"))
                e = settled_error(t, tracking_error(sig) ** 2, 1.0)
                z = float(damping_ratio(damping_peaks(sc, sig)).min())
                taus.append(tau)
                errs.append(e)
                zetas.append(z)
                print(f"theta {theta:+6.1f} q0 {np.round(q0, 3)}: tau peak {tau:.1f} N m, "
                      f"settled error {e:.3g} px, least damping {z:.4f} "
                      f"({time.perf_counter() - t1:.1f} s)")  # fmt: skip
        rows.append(
            Row(
                "the README command's tuned gains at cameras and starts it did not tune "
                "(θ = 75°, −135°, 12°, 170°; the scenario's start and two random ones, seed "
                "101), python-control back end",
                f"torque peaks up to **{max(taus):.1f} N m** "
                f"({100 * (max(taus) / args.tau_max - 1):+.1f} "
                f"% of the limit); error over the last second up to **{max(errs):.3g} px**; "
                f"least damping ratio **{min(zetas):.4f}**",
                f"within 2 % of {args.tau_max:g} N m, < 0.1 px, ≥ 0.5",
            )
        )
    report(__file__, rows)


if __name__ == "__main__":
    main()
