"""The fused back end against a hand-written NumPy right-hand side under ``solve_ivp``.

What is measured
----------------
The paper's kinematic and dynamic cases (``visctrl.Scenario.paper(case)``, 6 s,
output step 1 ms, ``rtol = atol = 1e-10``, DOP853, as ``method = "auto"``
chooses for both) are run three ways, interleaved a/b/c/a/b/c/... so that all
share the machine's noise, and the best of ``--repeats`` is kept for each:

(a) ``visctrl.simulate(scenario, backend="fused")``: the whole call, building
    and fusing the loop, the run and its metrics included;
(b) the same loop written here by hand as one NumPy function ``f(t, x)``
    (scalar ``math`` where the loop is scalar, the two-link ``H``, ``C`` in
    closed form), integrated by ``scipy.integrate.solve_ivp`` with DOP853 and
    the same tolerances over the same pieces (cut at the identifier's switch
    times and every 0.5 s, the switching clock pinned in each, as
    ``visctrl.run.piecewise`` cuts them), so that both sides make the same
    number of right-hand-side calls; its outputs computed afterwards from the
    states, vectorised;
(c) for the figure before the fused back end bypassed python-control:
    :func:`visctrl.simulate_loop` of ``visctrl.fuse(loop)``, which runs each
    piece through ``control.input_output_response`` (its per-call input
    interpolation and one output call a time).

Only (b)'s integration and outputs are timed, not the writing of its
function.  The script prints the times, the ratios (a)/(b) (target <= 1.2)
and (c)/(b), the right-hand-side calls of (a) and (b) (counted in an extra,
untimed run of (a)), and the largest differences of (a)'s outputs from (b)'s
(``xs`` in px; ``xi`` relative), which check that (b) is the same loop (two
codes of the same equations, so to the solver's tolerance at worst; where
they take the same steps, to much less).

Run with ``python benchmarks/bench_fused_ivp.py [--repeats N] [--duration S]``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import scipy.integrate
from _record import Row, report, sci

import visctrl
from visctrl.model.kinematics import SINGULARITY_TOL
from visctrl.run.piecewise import _segments, switch_times_of

CASES = ("kinematic", "dynamic")


# ----------------------------------------------------------------------------- by hand
class HandLoop:
    """The paper's kinematic or dynamic loop (paper-form identifier, PI law) in NumPy.

    States in the fused loop's order: the identifier's seven, the law's two,
    then the joint PD's ``qd`` (dynamic) and the arm's ``q`` (and ``dq``).
    """

    def __init__(self, s: visctrl.Scenario):
        if s.arm.n != 2 or s.identifier.form != "paper" or s.reference.shape != "circle":
            raise ValueError("scenario: the hand-written loop is the paper's two-link circle")
        self.dynamic = s.robot.model == "dynamic"
        self.l1, self.l2 = s.arm.link_lengths
        self.reach2 = (self.l1 + self.l2) ** 2
        self.xi, self.beta = s.camera.xi, s.camera.beta_value
        ref = s.reference
        self.center, self.radius, self.omega = complex(*ref.center), ref.radius, ref.omega
        idn = s.identifier
        self.t0, self.delta, self.prior = idn.t0, idn.delta, idn.prior
        self.guard, self.rate = idn.guard, idn.hold_rate
        self.k1, self.k0 = s.controller.k1, s.controller.k0
        q1, q2 = s.arm.q0
        self.z_ref = self.xi * self._point(q1, q2) + self.beta
        self.iq = 11 if self.dynamic else 9
        if self.dynamic:
            (m1, m2), (c1, c2), (i1, i2) = s.arm.masses, s.arm.com_lengths, s.arm.inertias
            # H = [[a + 2b cos q2, c + b cos q2], [c + b cos q2, c]]; C from its Christoffels.
            self.a = m1 * c1**2 + i1 + m2 * (self.l1**2 + c2**2) + i2
            self.b = m2 * self.l1 * c2
            self.c = m2 * c2**2 + i2
            self.kp, self.kv = s.robot.kp, s.robot.kv

    def _point(self, q1, q2):
        return complex(
            self.l1 * math.cos(q1) + self.l2 * math.cos(q1 + q2),
            self.l1 * math.sin(q1) + self.l2 * math.sin(q1 + q2),
        )

    def rhs(self, t: float, x: np.ndarray, ts: float) -> np.ndarray:
        """The state derivative; ``ts`` is the switching clock."""
        l1, l2, iq = self.l1, self.l2, self.iq
        q1, q2 = x[iq], x[iq + 1]
        s1, c1 = math.sin(q1), math.cos(q1)
        s12, c12 = math.sin(q1 + q2), math.cos(q1 + q2)
        j11, j12 = -l1 * s1 - l2 * s12, -l2 * s12
        j21, j22 = l1 * c1 + l2 * c12, l2 * c12
        det = j11 * j22 - j12 * j21
        if not abs(det) / self.reach2 > SINGULARITY_TOL:
            raise visctrl.SimulationError(f"arm: Jacobian singular at t = {t:.4f} s")
        e = complex(math.cos(self.omega * t), math.sin(self.omega * t))
        xsd = self.xi * (self.center + self.radius * e) + self.beta
        dxsd = self.xi * (1j * self.omega * self.radius * e)
        xs = self.xi * complex(l1 * c1 + l2 * c12, l1 * s1 + l2 * s12) + self.beta
        z = xs - self.z_ref
        Z, D, E, hold = complex(x[0], x[1]), complex(x[2], x[3]), x[4], complex(x[5], x[6])
        tau = t - self.t0
        active = ts >= self.t0 + self.delta
        good = abs(D) > self.guard * E and E > 0
        est = (tau * z - Z) / D if D != 0 else 0j
        xi_hat = (est if good else hold) if active else self.prior
        err = xs - xsd
        v = dxsd - complex(
            self.k1[0] * err.real + self.k0[0] * x[7], self.k1[1] * err.imag + self.k0[1] * x[8]
        )
        u = v / xi_hat if xi_hat != 0 else 0j
        dq1 = (j22 * u.real - j12 * u.imag) / det
        dq2 = (-j21 * u.real + j11 * u.imag) / det
        dx = np.empty(x.size)
        if self.dynamic:
            w1, w2 = x[13], x[14]
            tau1 = self.kp[0] * (x[9] - q1) + self.kv[0] * (dq1 - w1)
            tau2 = self.kp[1] * (x[10] - q2) + self.kv[1] * (dq2 - w2)
            h = -self.b * math.sin(q2)
            h11 = self.a + 2 * self.b * math.cos(q2)
            h12 = self.c + self.b * math.cos(q2)
            r1 = tau1 - (h * w2 * w1 + h * (w1 + w2) * w2)
            r2 = tau2 + h * w1 * w1
            dh = h11 * self.c - h12 * h12
            dx[9], dx[10], dx[11], dx[12] = dq1, dq2, w1, w2
            dx[13] = (self.c * r1 - h12 * r2) / dh
            dx[14] = (-h12 * r1 + h11 * r2) / dh
            vel = complex(j11 * w1 + j12 * w2, j21 * w1 + j22 * w2)
        else:
            dx[9], dx[10] = dq1, dq2
            vel = complex(j11 * dq1 + j12 * dq2, j21 * dq1 + j22 * dq2)
        if ts >= self.t0:
            dx[0], dx[1] = z.real, z.imag
            dx[2], dx[3], dx[4] = tau * vel.real, tau * vel.imag, tau * abs(vel)
        else:
            dx[0:5] = 0.0
        if active and good and self.guard > 0:
            dhold = self.rate * (est - hold)
            dx[5], dx[6] = dhold.real, dhold.imag
        else:
            dx[5] = dx[6] = 0.0
        dx[7], dx[8] = err.real, err.imag
        return dx

    def outputs(self, t: np.ndarray, X: np.ndarray, ts: np.ndarray) -> dict:
        """``xs``, ``xi``, ``u`` ... at the times ``t`` (states ``X``, clocks ``ts``), at once."""
        l1, l2, iq = self.l1, self.l2, self.iq
        q1, q2 = X[iq], X[iq + 1]
        s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
        j11, j12, j21, j22 = -l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12
        det = j11 * j22 - j12 * j21
        e = np.exp(1j * self.omega * t)
        xsd = self.xi * (self.center + self.radius * e) + self.beta
        dxsd = self.xi * (1j * self.omega * self.radius * e)
        xs = self.xi * (l1 * c1 + l2 * c12 + 1j * (l1 * s1 + l2 * s12)) + self.beta
        Z, D, E, hold = X[0] + 1j * X[1], X[2] + 1j * X[3], X[4], X[5] + 1j * X[6]
        good = (np.abs(D) > self.guard * E) & (E > 0)
        with np.errstate(divide="ignore", invalid="ignore"):
            est = np.where(D != 0, ((t - self.t0) * (xs - self.z_ref) - Z) / D, 0)
        xi_hat = np.where(ts >= self.t0 + self.delta, np.where(good, est, hold), self.prior)
        err = xs - xsd
        v = dxsd - (self.k1[0] * err.real + self.k0[0] * X[7])
        v = v - 1j * (self.k1[1] * err.imag + self.k0[1] * X[8])
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(xi_hat != 0, v / xi_hat, 0)
        regular = np.abs(det) / self.reach2 > SINGULARITY_TOL
        dq1 = np.where(regular, (j22 * u.real - j12 * u.imag) / det, 0.0)
        dq2 = np.where(regular, (-j21 * u.real + j11 * u.imag) / det, 0.0)
        out = {"xs": xs, "xsd": xsd, "dxsd": dxsd, "xi": xi_hat, "u": u}
        if self.dynamic:
            w1, w2 = X[13], X[14]
            out["vel"] = j11 * w1 + j12 * w2 + 1j * (j21 * w1 + j22 * w2)
            out["tau"] = (
                self.kp[0] * (X[9] - q1) + self.kv[0] * (dq1 - w1)
                + 1j * (self.kp[1] * (X[10] - q2) + self.kv[1] * (dq2 - w2))
            )  # fmt: skip
        else:
            out["vel"] = j11 * dq1 + j12 * dq2 + 1j * (j21 * dq1 + j22 * dq2)
        signals = {}
        for name, z in out.items():
            signals[f"{name}[0]"], signals[f"{name}[1]"] = z.real, z.imag
        return signals


def run_hand(loop: HandLoop, pieces, x0, rtol: float, atol: float):
    """``(time, signals, rhs calls)`` of the hand-written loop over the pieces."""
    x, ts_, xs_, clocks, calls = np.asarray(x0, dtype=float), [], [], [], 0
    for seg, keep in pieces:
        mode = 0.5 * (seg[0] + seg[-1])
        sol = scipy.integrate.solve_ivp(
            lambda t, y, m=mode: loop.rhs(t, y, m),
            (seg[0], seg[-1]),
            x,
            method="DOP853",
            t_eval=seg,
            rtol=rtol,
            atol=atol,
        )
        if not sol.success:
            raise RuntimeError(f"hand-written loop: {sol.message}")
        calls += sol.nfev
        ts_.append(sol.t[keep])
        xs_.append(sol.y[:, keep])
        clocks.append(np.full(int(keep.sum()), mode))
        x = sol.y[:, -1]
    t = np.concatenate(ts_)
    return t, loop.outputs(t, np.concatenate(xs_, axis=1), np.concatenate(clocks)), calls


def fused_calls(scenario: visctrl.Scenario) -> int:
    """Right-hand-side calls of ``simulate(scenario, backend="fused")`` (an untimed run)."""
    real, calls = scipy.integrate.solve_ivp, []

    def counted(*args, **kwargs):
        sol = real(*args, **kwargs)
        calls.append(sol.nfev)
        return sol

    scipy.integrate.solve_ivp = counted
    try:
        visctrl.simulate(scenario, backend="fused")
    finally:
        scipy.integrate.solve_ivp = real
    return sum(calls)


def _timed(fn):
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def _runs(values) -> str:
    return ", ".join(f"{1e3 * v:.0f}" for v in values)


def bench_case(case: str, duration: float, repeats: int) -> Row:
    s = visctrl.Scenario.paper(case).replace(simulation={"duration": duration})
    sim = s.simulation
    T = sim.time
    fused = visctrl.fuse(visctrl.build_loop(s))
    x0 = visctrl.initial_state(fused)
    pieces = _segments(T, switch_times_of(fused))
    hand = HandLoop(s)
    ctl = {"method": "DOP853", "rtol": sim.rtol, "atol": sim.atol}

    def a():
        return visctrl.simulate(s, backend="fused")

    def b():
        return run_hand(hand, pieces, x0, sim.rtol, sim.atol)

    def c():
        return visctrl.simulate_loop(visctrl.fuse(visctrl.build_loop(s)), T, **ctl)

    for f in (a, b, c):  # warm-up: the blocks' CasADi functions are built once a process
        f()
    times = {"a": [], "b": [], "c": []}
    out = {}
    for _ in range(repeats):
        for key, f in (("a", a), ("b", b), ("c", c)):
            wall, out[key] = _timed(f)
            times[key].append(wall)
    best = {k: min(v) for k, v in times.items()}
    ra, rc = best["a"] / best["b"], best["c"] / best["b"]
    res, (th, sig, hand_calls), ctl_res = out["a"], out["b"], out["c"]
    if not np.array_equal(res.time, th):
        raise RuntimeError("the fused run and the hand-written one kept different times")
    dxs = max(float(np.max(np.abs(res.signals[k] - sig[k]))) for k in ("xs[0]", "xs[1]"))
    xi_a = res.signals["xi[0]"] + 1j * res.signals["xi[1]"]
    xi_b = sig["xi[0]"] + 1j * sig["xi[1]"]
    dxi = float(np.max(np.abs(xi_a - xi_b) / np.abs(xi_b)))
    dctl = max(float(np.max(np.abs(res.signals[k] - ctl_res.signals[k]))) for k in res.signals)
    calls = fused_calls(s)
    print(
        f"{case} paper case: {duration:g} s, {T.size} output points, DOP853 "
        f"rtol = atol = {sim.rtol:g}, {len(pieces)} pieces, best of {repeats} (interleaved)"
    )
    print(f"   (a) simulate(backend='fused'):      {best['a'] * 1e3:7.1f} ms   runs [ms]: "
          f"{_runs(times['a'])}   rhs calls {calls}")  # fmt: skip
    print(f"   (b) hand-written NumPy, solve_ivp:  {best['b'] * 1e3:7.1f} ms   runs [ms]: "
          f"{_runs(times['b'])}   rhs calls {hand_calls}")  # fmt: skip
    print(f"   (c) fused, input_output_response:   {best['c'] * 1e3:7.1f} ms   runs [ms]: "
          f"{_runs(times['c'])}")  # fmt: skip
    print(f"   ratio (a)/(b): {ra:.2f}   (target <= 1.2);   (c)/(b): {rc:.2f}")
    print(f"   (a) vs (b): max |xs| {dxs:.2e} px, max |xi| relative {dxi:.2e}")
    print(f"   (a) vs (c): every output, max {dctl:.2e}")
    return Row(
        f'`simulate(..., backend="fused")` vs a hand-written NumPy right-hand side under '
        f"`solve_ivp` (DOP853, same tolerances and pieces), {case} paper case ({duration:g} s)",
        f"**{ra:.2f}×** ({best['a'] * 1e3:.0f} ms vs {best['b'] * 1e3:.0f} ms, best of "
        f"{repeats}; {calls:,} vs {hand_calls:,} calls; `xs` {sci(dxs)} px apart, `xi` "
        f"{sci(dxi)} relative); through `input_output_response` {rc:.2f}×",
        "≤ 1.2×",
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="runs of each side (best kept)")
    parser.add_argument("--duration", type=float, default=6.0, help="simulated time (s)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    report(__file__, [bench_case(case, args.duration, args.repeats) for case in CASES])


if __name__ == "__main__":
    main()
