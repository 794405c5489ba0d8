"""Latency compensation: the lag on the paper's circle and the stability limit in K1 T.

What is measured
----------------
The kinematic paper case at 60 Hz, identifier ``least-squares``, noise-free,
with ``camera.latency_frames`` L = 0, 1, 2, ``[controller]
latency_compensation`` off and on, on three paths: the sampled loop on
python-control (``visctrl.simulate``), on the compiled back end
(``backend="compiled"``), and per frame (``visctrl.LeastSquares`` and
``visctrl.PILaw(..., latency_frames=L)`` in a Python loop around the
kinematic end point, which moves by ``u T`` over a frame, and a camera that
delivers ``xi w + beta`` L frames late).

- lag: the largest image error over the last second of an 8 s run on the
  circle (target with compensation: 1e-6 px; without, about 0.73 px at one
  frame);
- stability limit: the largest ``K1 T`` (``K0 = 0``) for which the error to a
  fixed point 0.2 px from the start decays (from frames 100-150 to 250-300
  and below its start, or to rounding), by bisection to 0.5 %.  The analytic limits
  are 2 without latency, 1 with one frame and 0.618 with two (roots of
  ``z^{L+1} - z^L + K1 T``); with compensation 2 at every L.

Run with ``python benchmarks/bench_latency.py``; ``benchmarks/run.py``
writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import numpy as np
from _record import Row, report, sci

import visctrl

RATE = 60.0
T = 1.0 / RATE


def scenario(latency: int, compensate: bool, **sections) -> visctrl.Scenario:
    """The kinematic paper case at 60 Hz, ``latency`` frames late."""
    base = {
        "camera": {"frame_rate": RATE, "latency_frames": latency},
        "identifier": {"form": "least-squares"},
        "controller": {"latency_compensation": compensate},
    }
    for key, value in sections.items():
        base[key] = {**base.get(key, {}), **value}
    return visctrl.Scenario.paper().replace(**base)


def per_frame(s: visctrl.Scenario) -> np.ndarray:
    """The image error of a per-frame loop around the kinematic end point."""
    L, n = s.camera.latency_frames, round(s.simulation.duration * RATE) + 1
    xi, beta = s.camera.xi, s.camera.beta_value
    est = visctrl.LeastSquares(delta=s.identifier.delta, prior=s.identifier.prior)
    late = L if s.controller.latency_compensation else 0
    law = visctrl.PILaw(s.controller.k1, s.controller.k0, T, latency_frames=late)
    ref = visctrl.ScreenReference(s)
    arm = s.arm
    w = np.empty(n, dtype=complex)
    w[0] = visctrl.kinematics_functions(arm).point(arm.q0)
    u, err, xi_hat = 0j, np.empty(n, dtype=complex), s.identifier.prior
    for k in range(n):
        t = k * T
        xsd, dxsd = ref.at(t)
        err[k] = xi * w[k] + beta - xsd
        # The frame exposed L frames ago, and the velocity that went with it.
        if k >= L:
            j = k - L
            xi_hat = est.update(j * T, xi * w[j] + beta, position=w[j])
            xm = xi * w[j] + beta
        else:
            xm = None
        vel = 0j if k == 0 else (w[k] - w[k - 1]) / T
        args = (t, xm, xsd, dxsd, xi_hat) + ((vel,) if late else ())
        u = law.update(*args)
        if k + 1 < n:
            w[k + 1] = w[k] + T * u
    return err


def error(s: visctrl.Scenario, path: str) -> np.ndarray:
    """The image error ``xs - xsd`` at each frame on ``path``."""
    if path == "per frame":
        return per_frame(s)
    backend = "compiled" if path == "compiled" else None
    try:
        sig = visctrl.simulate(s, backend=backend).signals
    except visctrl.SimulationError:
        return np.array([np.inf])  # diverged into a singular configuration
    return (sig["xs[0]"] - sig["xsd[0]"]) + 1j * (sig["xs[1]"] - sig["xsd[1]"])


def decays(latency: int, compensate: bool, k1t: float, path: str) -> bool:
    """Whether the error to a point 0.2 px away decays under ``K1 T = k1t``, ``K0 = 0``."""
    arm = visctrl.Scenario.paper().arm
    end = visctrl.kinematics_functions(arm).point(arm.q0)
    s = scenario(
        latency,
        compensate,
        controller={"k1": (k1t * RATE,) * 2, "k0": (0.0, 0.0)},
        reference={"shape": "point", "center": (end.real + 5e-4, end.imag)},
        simulation={"duration": 300 * T},
    )
    with np.errstate(all="ignore"):
        e = np.abs(error(s, path))
    if e.size < 301 or not np.all(np.isfinite(e)):
        return False
    late = e[250:].max()
    # Down to rounding (K1 T = 1 without latency is dead-beat) is decayed too.
    # Below its start too: an unstable loop can swing on, bounded by the arm's reach.
    return bool((late < e[100:150].max() and late < e[0]) or late < 1e-9 * e[0])


def limit(latency: int, compensate: bool, path: str) -> float:
    """The stability limit in ``K1 T``, by bisection."""
    lo, hi = 0.3, 2.3
    while hi - lo > 0.005 * lo:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if decays(latency, compensate, mid, path) else (lo, mid)
    return 0.5 * (lo + hi)


def main() -> None:
    paths = ("python-control", "compiled", "per frame")
    rows = []
    for compensate in (False, True):
        lags, limits = {}, {}
        for L in (0, 1, 2):
            long = scenario(L, compensate, simulation={"duration": 8.0})
            lags[L] = [np.abs(error(long, p)[-int(RATE) :]).max() for p in paths]
            limits[L] = [limit(L, compensate, p) for p in paths]
            print(f"compensation {compensate} L={L} lag", lags[L], "limit", limits[L])
        what = "with" if compensate else "without"
        lag_text = "; ".join(
            f"L = {L}: " + ", ".join(f"{p} {sci(v)} px" for p, v in zip(paths, got, strict=True))
            for L, got in lags.items()
        )
        limit_text = "; ".join(
            f"L = {L}: " + ", ".join(f"{p} {v:.3f}" for p, v in zip(paths, limits[L], strict=True))
            for L in limits
        )
        target = "1e-6 px at every L" if compensate else "(0.73 px at L = 1)"
        rows.append(
            Row(
                f"the image error over the last second of the paper's circle at 60 Hz, "
                f"L frames late, {what} latency compensation",
                lag_text,
                target,
            )
        )
        target = "2 at every L" if compensate else "analytic 2, 1, 0.618"
        rows.append(
            Row(
                f"the stability limit in K1·T (K0 = 0) at 60 Hz, L frames late, {what} "
                "latency compensation",
                limit_text,
                target,
            )
        )
    report(__file__, rows)


if __name__ == "__main__":
    main()
