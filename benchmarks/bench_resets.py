"""Residual resets under pixel noise: false alarms, detection, and the recovery after a reset.

What is measured
----------------
The paper's camera (θ = 30°, α = −402 px/m) watching the end point on the
paper's circle (radius 0.1 m about (−0.3, 0.1) m, 6 s a turn), at 1 kHz, with
white Gaussian pixel noise σ per axis, the identifier given σ as ``noise_px``
and ``reset = "residual"`` (``reset_window`` 0.5 s).  Every figure comes from
the one CasADi definition of the sampled identifier
(:func:`visctrl.sampled_identifier`): its frame step compiled, rolled over a
run's frames and mapped over runs (the fastest faithful path, checked
against the per-frame object ``visctrl.LeastSquares`` on the same frames), or
the per-frame objects themselves.

- **False alarms** (``least-squares``): runs of 60 s without a jump, the
  resets counted over the frames the test reads (a window ``reset_window``
  old whose own estimate is in use), for thresholds 3 to 6 noise levels at
  σ = 0.5, 1, 2 px, each σ with noise of its own; stated per hour of frames
  at 1 kHz with a 95 % Poisson interval (an upper bound where none
  occurred).  The least-squares form is measured: the test reads the
  one-step residual, in which the estimate's error enters times one frame's
  motion.
- **Detection** (``least-squares``): the camera turned by 5° or 30° about its
  optical axis, or its scale up 10 %, at 0.7 s, the circle started at a
  random angle; a run detects the jump if a reset follows within 20 ms;
  200 runs a case.
- **Recovery** (σ = 1 px, each form, the per-frame objects): after the 30°
  jump, the time until the estimate in use is within 10 % and within 1 % of
  the new ξ for good (10 s observed after the jump), and the largest
  ``|ξ̂/ξ − 1|`` of the new window's estimates used (the one held from
  before the jump is 0.52 off), with the default ``reset_tolerance`` and
  with it off (0); 20 runs.
- **In the loop**: ``examples/camera_jump.toml`` (30° at 3 s, gains K1 = 40,
  K0 = 400) at σ = 1 px, each form: the image point's largest departure from
  the noise-free loop's after the jump and the largest ``|ξ̂/ξ − 1|``, 5 seeds.

Run with ``python benchmarks/bench_resets.py [--hours H]`` (hours of frames
per σ at the default threshold; default 24, the others 1 or 4 h);
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import casadi as ca
import numpy as np
from _record import Row, report, sci
from scipy import stats

import visctrl
from visctrl.backends import jit
from visctrl.sampled.identifier import sampled_identifier

RATE = 1000.0
T = 1.0 / RATE
SIGMAS = (0.5, 1.0, 2.0)
THRESHOLDS = (3.0, 3.5, 4.0, 4.5, 5.0, 6.0)
#: Hours of frames per sigma for a threshold other than the default (``--hours``):
#: enough for tens of false alarms below 4, and an upper bound above.
HOURS = {3.0: 1.0, 3.5: 1.0, 4.0: 4.0, 4.5: 4.0, 5.0: 4.0, 6.0: 4.0}
JUMPS = {"5°": ("theta_deg", 35.0), "30°": ("theta_deg", 60.0), "10 % scale": ("scale", 82500.0)}
FORMS = ("paper", "double-integral", "least-squares")
RUN_S = 60.0
JUMP_AT = 0.7
DETECT_S = 0.02
DETECT_RUNS = 200
RECOVERY_RUNS = 20
RECOVERY_S = 10.0
LOOP_SEEDS = 5
HOUR = 3600.0 * RATE  # frames in an hour at 1 kHz
SCENARIO = visctrl.Scenario.paper()
CAMERA = SCENARIO.camera
ROOT = Path(__file__).resolve().parent.parent


def path(t, phase=0.0):
    """The end point (m) on the paper's circle, started ``phase`` rad along it."""
    ref = SCENARIO.reference
    centre = complex(*ref.center)
    return centre + ref.radius * np.exp(1j * (2 * np.pi * t / ref.period + phase))


def cameras(change=None):
    """``(xi, beta)`` before and after a jump of ``change`` (a key and a value)."""
    cam = CAMERA
    if change is not None:
        key, value = change
        cam = dataclasses.replace(CAMERA, jump=[{"at": JUMP_AT, key: value}])
    return [(c.xi, c.beta_value) for _, c in cam.segments()]


def motion(t, phase=0.0):
    """The end point (m) and its mean velocity over each frame (m/s; 0 at the first)."""
    w = path(t, phase)
    v = np.zeros_like(w)
    v[..., 1:] = np.diff(w, axis=-1) / T
    return w, v


def frames(t, phase, sigma, rng, change=None):
    """The frames ``xi w + beta + noise`` (a jump at ``JUMP_AT``) and the mean velocities."""
    w, v = motion(t, phase)
    segs = cameras(change)
    xi = np.where(t >= JUMP_AT, segs[-1][0], segs[0][0])
    beta = np.where(t >= JUMP_AT, segs[-1][1], segs[0][1])
    noise = rng.standard_normal((2, *np.shape(w)))
    return xi * w + beta + sigma * (noise[0] + 1j * noise[1]), v


class Runs:
    """The identifier's frame step compiled, rolled over ``K`` frames, mapped over ``B`` runs."""

    def __init__(self, form: str, K: int, B: int):
        spec = visctrl.IdentifierSpec(form=form, reset="residual")
        b = visctrl.block_of(sampled_identifier(spec, visctrl.CameraSpec(frame_rate=RATE)))
        self.block, self.K, self.B = b, K, B
        t, x, u, p = b.t, b.x, b.u, b.p
        xn = ca.substitute(b.dx, b.ts, t)
        # The frames the residual test reads: a window reset_window old, its own estimate in use.
        S = {s: x[b.states.index(s)] for s in ("tw", "own")}
        win = p[b.params.index("reset_window")]
        read = ca.logic_and(t - S["tw"] >= win - 1e-9 * T, S["own"] > 0.5)
        step = ca.Function("reset_step", [x, t, u, p], [xn, read])
        roll = step.mapaccum("reset_frames", K, [0], [0])
        x0, tk = ca.MX.sym("x0", x.numel()), ca.MX.sym("t", 1, K)
        U, P = ca.MX.sym("u", u.numel(), K), ca.MX.sym("p", p.numel())
        X, R = roll(x0, tk, U, ca.repmat(P, 1, K))
        one = ca.Function("reset_run", [x0, tk, U, P], [X[:, -1], ca.sum2(R)])
        self.fn = jit.compiled_function(
            one.map(f"reset_runs_{form.replace('-', '_')}_{K}_{B}", "serial", B, [1], [])
        )

    def params(self, sigma, threshold, z_ref):
        """The runs' parameters: noise level ``sigma`` (px) and ``threshold``, per run."""
        b = self.block
        P = np.tile(b.p_values[:, None], (1, self.B))
        sigma = np.broadcast_to(sigma, self.B)
        P[b.params.index("reset_level")] = np.asarray(threshold) * math.sqrt(2.0) * sigma
        P[b.params.index("noise_level")] = sigma
        P[b.params.index("excitation_level")] = visctrl.IdentifierSpec().excitation * sigma
        P[b.params.index("z_ref_0")] = np.real(z_ref)
        P[b.params.index("z_ref_1")] = np.imag(z_ref)
        return P

    def __call__(self, z, v, P):
        """Final states by label and frames tested, of runs with frames ``z``, velocities ``v``."""
        U = np.stack([z.real, z.imag, v.real, v.imag, np.ones(z.shape)], axis=1)
        U = U.transpose(1, 0, 2).reshape(5, -1)
        x0 = np.tile(self.block.x0[:, None], (1, self.B))
        t = np.arange(self.K)[None, :] * T
        X, R = self.fn(x0, t, U, P)
        X = np.array(X)
        return {s: X[i] for i, s in enumerate(self.block.states)}, np.array(R).ravel()


def per_hour(events: int, frames: float) -> tuple[float, float, float]:
    """The rate per hour of frames at 1 kHz and its 95 % Poisson interval."""
    lo = stats.chi2.ppf(0.025, 2 * events) / 2 if events else 0.0
    hi = stats.chi2.ppf(0.975, 2 * events + 2) / 2 if events else -math.log(0.05)
    return tuple(k / frames * HOUR for k in (events, lo, hi))


def rate_text(events: int, frames: float) -> str:
    rate, lo, hi = per_hour(events, frames)
    if events == 0:
        return f"0 in {frames / HOUR:.3g} h: < {sci(hi)}/h"
    return f"{events} in {frames / HOUR:.3g} h: {sci(rate)}/h ({sci(lo)}–{sci(hi)})"


def _held_apart(xi, jump: int):
    """The estimates after ``jump`` that are not the one held from before it."""
    held = xi[jump - 1]
    return xi[jump:] != held


def false_alarms(hours: dict, rng) -> dict:
    """Resets and frames tested, by (sigma, threshold), over ``hours[threshold]`` per sigma."""
    K = int(RUN_S * RATE)
    t = np.arange(K) * T
    out = {}
    for reach in sorted(set(hours.values())):
        group = [th for th in THRESHOLDS if hours[th] == reach]
        cols = [(s, th) for s in SIGMAS for th in group]
        runs = Runs("least-squares", K, len(cols))
        n_runs = max(1, math.ceil(reach * HOUR / K))
        counts = {c: [0, 0.0] for c in cols}
        for _ in range(n_runs):
            # Each sigma its own noise; the thresholds of one sigma read the same frames.
            zs = {s: frames(t, 0.0, s, rng)[0] for s in SIGMAS}
            v = motion(t)[1]
            z = np.array([zs[s] for s, _ in cols])
            P = runs.params([s for s, _ in cols], [th for _, th in cols], z[:, 0])
            X, read = runs(z, np.tile(v, (len(cols), 1)), P)
            for i, c in enumerate(cols):
                counts[c][0] += int(X["resets"][i])
                counts[c][1] += read[i]
        out.update(counts)
    return out


def check_faithful(rng) -> int:
    """The compiled runs against the per-frame object on the same frames: the resets, equal."""
    K = 20000
    t = np.arange(K) * T
    z, v = frames(t, 0.3, 1.0, rng)
    runs = Runs("least-squares", K, 1)
    X, _ = runs(z[None], v[None], runs.params([1.0], [2.5], z[:1]))
    obj = visctrl.LeastSquares(
        prior=SCENARIO.identifier.prior,
        reset="residual",
        reset_threshold=2.5,
        noise_px=1.0,
        z_ref=z[0],
    )
    for tk, zk, vk in zip(t.tolist(), z.tolist(), v.tolist(), strict=True):
        obj.update(tk, zk, vk)
    last = complex(X["hold_0"][0], X["hold_1"][0])
    if obj.resets != int(X["resets"][0]) or abs(obj.estimate - last) > 1e-9 * abs(last):
        raise RuntimeError(f"compiled runs: {int(X['resets'][0])} resets, per frame {obj.resets}")
    return obj.resets


def detection(rng) -> dict:
    """The share of runs whose jump is followed by a reset within ``DETECT_S``."""
    K = int(round((JUMP_AT + DETECT_S) * RATE))
    t = np.arange(K) * T
    runs = Runs("least-squares", K, DETECT_RUNS * len(THRESHOLDS))
    out = {}
    for sigma in SIGMAS:
        for name, change in JUMPS.items():
            z, v = frames(t, rng.uniform(0, 2 * np.pi, (DETECT_RUNS, 1)), sigma, rng, change)
            z, v = np.tile(z, (len(THRESHOLDS), 1)), np.tile(v, (len(THRESHOLDS), 1))
            th = np.repeat(THRESHOLDS, DETECT_RUNS)
            X, _ = runs(z, v, runs.params(sigma, th, z[:, 0]))
            hit = X["resets"].reshape(len(THRESHOLDS), DETECT_RUNS) > 0
            out[sigma, name] = dict(zip(THRESHOLDS, hit.mean(axis=1), strict=True))
    return out


def _windowed(form, **keys):
    if form == "least-squares":
        return visctrl.LeastSquares(**keys)
    return visctrl.AlgebraicIdentifier(form=form, **keys)


def recovery(form: str, tolerance: float, rng) -> dict:
    """After the 30° jump at sigma = 1 px: times to 10 % and 1 % for good, the worst error.

    ``worst``: of the estimates after the jump other than the one held from before it.
    """
    K = int(round((JUMP_AT + RECOVERY_S) * RATE))
    t = np.arange(K) * T
    new = cameras(JUMPS["30°"])[-1][0]
    after = t >= JUMP_AT
    jump = int(np.argmax(after))
    t10, t1, worst, resets = [], [], [], []
    for _ in range(RECOVERY_RUNS):
        z, v = frames(t, rng.uniform(0, 2 * np.pi), 1.0, rng, JUMPS["30°"])
        obj = _windowed(
            form,
            prior=SCENARIO.identifier.prior,
            reset="residual",
            noise_px=1.0,
            reset_tolerance=tolerance,
        )
        xi = np.array(
            [obj.update(*f) for f in zip(t.tolist(), z.tolist(), v.tolist(), strict=True)]
        )
        err = np.abs(xi[after] / new - 1)
        for within, times in ((0.1, t10), (0.01, t1)):
            out = np.flatnonzero(err > within)
            last = out[-1] + 1 if out.size else 0
            times.append(np.inf if last >= err.size else last * T)
        fresh = _held_apart(xi, jump)
        worst.append(err[fresh].max() if fresh.any() else 0.0)
        resets.append(obj.resets)
    out = {"t10": t10, "t1": t1, "worst": worst, "resets": resets}
    return {k: np.array(v) for k, v in out.items()}


def in_the_loop(form: str, tolerance: float) -> dict:
    """``examples/camera_jump.toml`` at 1 px: departures from the noise-free loop, errors of ξ̂."""
    base = visctrl.load_scenario(ROOT / "examples" / "camera_jump.toml").replace(
        identifier={"form": form, "reset_tolerance": tolerance},
        simulation={"duration": 6.0, "backend": "compiled"},
    )
    clean = visctrl.simulate(base)
    at = base.camera.jump[0].at
    new = base.camera.segments()[1][1].xi
    depart, worst = [], []
    for seed in range(LOOP_SEEDS):
        s = base.replace(camera={"noise_px": 1.0, "seed": seed})
        try:
            r = visctrl.simulate(s)
        except visctrl.SimulationError as err:  # a run that failed counts as far off
            r = err.partial
        n = r.time.size
        after = r.time >= at
        xs = r.signals["xs[0]"] + 1j * r.signals["xs[1]"]
        xs0 = clean.signals["xs[0]"][:n] + 1j * clean.signals["xs[1]"][:n]
        xi = r.signals["xi[0]"] + 1j * r.signals["xi[1]"]
        depart.append(np.abs(xs - xs0)[after].max())
        fresh = _held_apart(xi, int(np.argmax(after)))
        worst.append(np.abs(xi[after][fresh] / new - 1).max() if fresh.any() else 0.0)
    return {"depart": np.array(depart), "worst": np.array(worst)}


def _times(x) -> str:
    finite = x[np.isfinite(x)]
    if finite.size == x.size:
        return f"median {np.median(x):.3g} s, max {x.max():.3g} s"
    text = f"{x.size - finite.size}/{x.size} runs not within {RECOVERY_S:g} s"
    return text + (f", the others median {np.median(finite):.3g} s" if finite.size else "")


def bound(tolerance: float, k: float = 4.5) -> float:
    """The largest ``|xi_hat / xi - 1|`` of a new window's estimate used, but once in 6e8 frames.

    Its error is Gaussian with an RMS at most ``tolerance |xi_held|``, and
    ``|xi_held| = |xi|`` after a turn of the camera: beyond ``k`` times that
    once in ``exp(k^2)`` frames.
    """
    return k * tolerance


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--hours", type=float, default=24.0, help="hours of frames per σ at the default threshold"
    )
    args = parser.parse_args(argv)
    rng = np.random.default_rng(2025)
    rows = []
    tol = visctrl.IdentifierSpec().reset_tolerance
    default = visctrl.IdentifierSpec().reset_threshold

    start = time.perf_counter()
    same = check_faithful(rng)
    alarms = false_alarms({**HOURS, default: args.hours}, rng)
    took = time.perf_counter() - start
    print(f"false alarms: {took:.0f} s; per frame and compiled agree ({same} resets)")
    for th in THRESHOLDS:
        cells = [f"σ = {s:g} px: {rate_text(*alarms[s, th])}" for s in SIGMAS]
        pooled = [sum(alarms[s, th][i] for s in SIGMAS) for i in (0, 1)]
        mark = " (the default)" if th == default else ""
        text = "; ".join(cells) + f"; pooled **{rate_text(*pooled)}**"
        text += f"; model {sci(visctrl.reset_false_alarm_rate(th) * HOUR)}/h"
        print(f"threshold {th:g}: {text}")
        rows.append(
            Row(
                f"residual reset's false alarms per hour of frames at 1 kHz, threshold {th:g} "
                f"noise levels{mark}: no jump, least-squares on the paper's circle, 95 % "
                "Poisson interval; the model `visctrl.reset_false_alarm_rate`",
                text,
                "≤ 0.1/h" if th == default else "—",
            )
        )

    det = detection(rng)
    for name in JUMPS:
        text = "; ".join(
            f"σ = {s:g} px: "
            + ", ".join(
                (f"**{th:g}: {det[s, name][th]:.2f}**" if th == default else f"{th:g}: "
                 f"{det[s, name][th]:.2f}")
                for th in THRESHOLDS
            )
            for s in SIGMAS
        )  # fmt: skip
        print(f"detection {name}: {text}")
        rows.append(
            Row(
                f"residual reset's detection rate of a {name} camera jump (a reset within "
                f"{DETECT_S * 1e3:g} ms), by threshold (the default in bold), "
                f"{DETECT_RUNS} runs a case, least-squares, 1 kHz",
                text,
            )
        )

    for form in FORMS:
        on, off = recovery(form, tol, rng), recovery(form, 0.0, rng)
        for name, c in (("default", on), ("off", off)):
            print(form, name, {k: np.round(v, 3).tolist() for k, v in c.items()})
        text = (
            f"reset_tolerance {tol:g}: within 10 % {_times(on['t10'])}; within 1 % "
            f"{_times(on['t1'])}; new window's worst **{np.max(on['worst']):.3g}**. Off (0): "
            f"within 10 % {_times(off['t10'])}; within 1 % {_times(off['t1'])}; new window's "
            f"worst {np.max(off['worst']):.3g}"
        )
        rows.append(
            Row(
                f"recovery after a reset ({form}): the 30° jump at σ = 1 px, 1 kHz, time until "
                "the estimate in use is within 10 % and 1 % of the new ξ for good (10 s "
                "observed), and the worst |ξ̂/ξ − 1| of the new window's estimates used (the "
                f"one held meanwhile is 0.52 off), {RECOVERY_RUNS} runs",
                text,
                f"worst ≤ {bound(tol):.2f} (`bound`)",
            )
        )

    for form in FORMS:
        on, off = in_the_loop(form, tol), in_the_loop(form, 0.0)
        text = (
            f"reset_tolerance {tol:g}: departure median {np.median(on['depart']):.3g} px, max "
            f"**{on['depart'].max():.3g} px**, new window's worst |ξ̂/ξ − 1| "
            f"{on['worst'].max():.3g}; off (0): median {np.median(off['depart']):.3g} px, max "
            f"{off['depart'].max():.3g} px, worst {off['worst'].max():.3g}"
        )
        print(form, text)
        rows.append(
            Row(
                f"examples/camera_jump.toml at σ = 1 px ({form}): the image point's largest "
                f"departure after the jump from the noise-free loop's, {LOOP_SEEDS} seeds",
                text,
            )
        )
    report(__file__, rows)


if __name__ == "__main__":
    main()
