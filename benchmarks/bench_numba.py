"""The compiled back end against hand-written numba loops of the same equations, step for step.

What is measured
----------------
Three loops, each run by visctrl's compiled back end and by a numba loop
written by hand from the equations of ``docs/design.md`` (and the blocks'
docstrings), with the same steps and the same outputs kept:

1. the paper's kinematic case (``visctrl.Scenario.paper("kinematic")``, 6 s,
   output step 1 ms, one RK4 step an output step and eight over the 16 output
   steps after each of the identifier's switch times, as the compiled back end
   refines them);
2. the paper's dynamic case (``Scenario.paper("dynamic")``: the joint PD and
   the two-link rigid-body arm, its ``H`` and ``C`` typed in closed form here);
3. the paper's kinematic case with a 1 kHz camera (``camera.frame_rate =
   1000``): frame by frame, the exact discrete identifier (paper form), the PI
   law held over each frame, the arm's RK4 step over the frame and its
   velocity over the last frame, the camera's noise and lost-frame inputs.

Compiled: ``CompiledLoop.run`` with the arguments ``visctrl.simulate(...,
backend="compiled")`` gives it (``compiled_for``, ``scenario_vectors``, the
sub-steps, the switch times, a sampled loop's camera inputs), the compiled
object built and warmed up before the timed calls; the whole ``simulate``
call is reported beside it.  numba: one ``@njit`` call (its helpers inlined,
no fast-math) that allocates the outputs and states at every output time,
integrates (each RK4 stage evaluates the whole loop; the outputs at an output
time are the first stage's signals there), and at each step checks what the
compiled loop checks (the arm's manipulability, the sign of ``det J`` between
steps, a finite state); its compile is a warm-up.  Both keep every output
signal and every state at every output time.

The calls are interleaved compiled/numba/compiled/..., the best of
``--repeats`` kept for each; the script prints both, their ratio
compiled/numba (targets: at most 1.3 on the paper cases, 1.5 on the 1 kHz
loop) and the largest difference of the outputs (held to 1e-9 px, and every
signal to 1e-9 relative to its size).

Compiler flags: each case's 512-step chunk compiled (into a private temporary
cache) with ``-O2`` (the flags before), ``-O2 -fno-semantic-interposition``,
the chosen ``-O3 -fno-semantic-interposition`` and that with
``-march=native`` (rejected: not portable), ``-ffp-contract=off`` with all;
the chunk alone timed per step (eight calls a sample), interleaved, best of
``--repeats``, and its results compared with ``-O2``'s.

numba is needed for this script alone (``pip install numba``); visctrl does
not depend on it.  Run with ``python benchmarks/bench_numba.py [--repeats N]``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time

import numba
import numpy as np
from _record import Row, report, sci

import visctrl as vc
from visctrl.backends import jit
from visctrl.blocks.block import buffered
from visctrl.blocks.identifier import ALGEBRAIC_PARAMS
from visctrl.blocks.references import REFERENCE_PARAMS
from visctrl.run import batch
from visctrl.run.simulation import _compiled_substeps, _sampled_inputs
from visctrl.sampled.identifier import _ID_PARAMS

TOL = 1e-4  # visctrl.model.kinematics.SINGULARITY_TOL
njit = numba.njit(cache=False, fastmath=False, boundscheck=False, inline="always")

# The parameters the kernels read, by index: the blocks' own orders (and the
# loop's, checked against its labels); the outputs' agreement is the proof.
REFERENCE = list(REFERENCE_PARAMS)
CAMERA = ["xi_re", "xi_im", "beta_0", "beta_1"]
PI = ["k1_0", "k1_1", "k0_0", "k0_1"]
CONTINUOUS_ID = list(ALGEBRAIC_PARAMS)
SAMPLED_ID = list(_ID_PARAMS)
LAYOUT = {
    "kinematic": {
        "params": REFERENCE + CAMERA + CONTINUOUS_ID + PI,
        "outputs": "xs xsd dxsd xi u vel q",
    },
    "dynamic": {
        "params": REFERENCE + CAMERA + CONTINUOUS_ID + PI + ["kp_0", "kp_1", "kv_0", "kv_1"],
        "outputs": "xs xsd dxsd xi u vel q dq tau dqd",
    },
    "sampled": {
        "params": REFERENCE + CAMERA + ["quantize"] + SAMPLED_ID + PI,
        "outputs": "xs xm frame xsd dxsd xi u vel q",
    },
}


def check_layout(case: str, c) -> None:
    """The compiled loop's parameters and outputs in the order the kernels take them."""
    params = [label.split(".", 1)[1] for label in c.param_labels]
    outputs = " ".join(dict.fromkeys(s.split("[", 1)[0] for s in c.output_labels))
    if params != LAYOUT[case]["params"] or outputs != LAYOUT[case]["outputs"]:
        raise RuntimeError(f"{case}: the loop's layout is not the one the numba kernel reads")


# ----------------------------------------------------------------------------- kernels
@njit
def finite(x):
    """Whether every entry of ``x`` is a finite number."""
    for v in x:
        if not math.isfinite(v):
            return False
    return True


@njit
def reference(t, p, out):
    """``xsd`` and ``dxsd`` at ``t`` into ``out[0:4]`` (the blended path, imaged)."""
    wt = p[3] * t
    cw, sw = math.cos(wt), math.sin(wt)
    px, py = p[0] + p[2] * cw, p[1] + p[2] * sw
    dpx, dpy = -p[2] * p[3] * sw, p[2] * p[3] * cw
    blend = p[10]
    sb, dsb = 1.0, 0.0
    if blend > 0:
        r = min(max(t, 0.0) / blend, 1.0)
        sb = r**3 * (10.0 - 15.0 * r + 6.0 * r * r)
        if 0.0 < t < blend:
            dsb = 30.0 * r * r * (1.0 - r) ** 2 / blend
    gx = p[8] + sb * (px - p[8])
    gy = p[9] + sb * (py - p[9])
    dgx = dsb * (px - p[8]) + sb * dpx
    dgy = dsb * (py - p[9]) + sb * dpy
    out[0] = p[4] * gx - p[5] * gy + p[6]
    out[1] = p[4] * gy + p[5] * gx + p[7]
    out[2] = p[4] * dgx - p[5] * dgy
    out[3] = p[4] * dgy + p[5] * dgx


def make_kernels(l1: float, l2: float, com=(0.0, 0.0), mass=(0.0, 0.0), inertia=(0.0, 0.0)):
    """The three loops' kernels for an arm of links ``l1``, ``l2`` (constants of the code)."""
    reach2 = (l1 + l2) ** 2
    lc1, lc2 = com
    m1, m2 = mass
    i1, i2 = inertia
    h22 = i2 + m2 * lc2 * lc2
    h11c = i1 + m1 * lc1 * lc1 + h22 + m2 * l1 * l1
    hq = m2 * l1 * lc2

    @njit
    def arm(q0, q1):
        """End point, Jacobian, ``det J`` and the manipulability check of ``q``."""
        c1, s1 = math.cos(q0), math.sin(q0)
        c12, s12 = math.cos(q0 + q1), math.sin(q0 + q1)
        fx, fy = l1 * c1 + l2 * c12, l1 * s1 + l2 * s12
        j00, j01, j10, j11 = -fy, -l2 * s12, fx, l2 * c12
        det = j00 * j11 - j01 * j10
        a = j00 * j00 + j01 * j01
        b = j00 * j10 + j01 * j11
        d = j10 * j10 + j11 * j11
        man = math.sqrt(max(a * d - b * b, 0.0)) / reach2
        return fx, fy, j00, j01, j10, j11, det, man

    @njit
    def joint_rate(j00, j01, j10, j11, det, man, u0, u1):
        """``J^-1 u``, zero where ``J`` is singular."""
        if man > TOL:
            return (j11 * u0 - j01 * u1) / det, (j00 * u1 - j10 * u0) / det
        return 0.0, 0.0

    @njit
    def divide(n0, n1, d0, d1):
        """``n / d`` of complex pairs, zero for a zero divisor."""
        den = d0 * d0 + d1 * d1
        if not den > 0:
            den = math.inf
        return (d0 * n0 + d1 * n1) / den, (d0 * n1 - d1 * n0) / den

    @njit
    def estimate(t, ts, x, xs0, xs1, p):
        """The continuous paper-form identifier's output and whether its hold tracks."""
        z0, z1 = xs0 - p[21], xs1 - p[22]
        tau = t - p[15]
        n0, n1 = tau * z0 - x[0], tau * z1 - x[1]
        good = math.sqrt(x[2] * x[2] + x[3] * x[3]) > p[19] * x[4] and x[4] > 0
        e0, e1 = divide(n0, n1, x[2], x[3])
        active = ts >= p[15] + p[16]
        if not active:
            xi0, xi1 = p[17], p[18]
        elif good:
            xi0, xi1 = e0, e1
        else:
            xi0, xi1 = x[5], x[6]
        return z0, z1, tau, xi0, xi1, e0, e1, active and good and p[19] > 0

    @njit
    def identifier_rates(ts, x, p, z0, z1, tau, e0, e1, tracking, v0, v1, dx):
        if ts >= p[15]:
            dx[0], dx[1] = z0, z1
            dx[2], dx[3] = tau * v0, tau * v1
            dx[4] = tau * math.sqrt(v0 * v0 + v1 * v1)
        else:
            dx[0] = dx[1] = dx[2] = dx[3] = dx[4] = 0.0
        if tracking:
            dx[5], dx[6] = p[20] * (e0 - x[5]), p[20] * (e1 - x[6])
        else:
            dx[5] = dx[6] = 0.0

    @njit
    def law(y, x, p, xi0, xi1, i0):
        """The PI law's ``u`` from ``xs``, ``xsd``, ``dxsd`` in ``y``; its error."""
        e0, e1 = y[0] - y[2], y[1] - y[3]
        v0 = y[4] - p[23] * e0 - p[25] * x[i0]
        v1 = y[5] - p[24] * e1 - p[26] * x[i0 + 1]
        u0, u1 = divide(v0, v1, xi0, xi1)
        return u0, u1, e0, e1

    # The two loops' signals are written out in full, each: through a shared
    # helper returning them, numba's loops took a third longer.
    @njit
    def kinematic(t, ts, x, p, y, dx):
        """Signals ``y`` and derivative ``dx`` of the kinematic loop; its check and sign."""
        fx, fy, j00, j01, j10, j11, det, man = arm(x[9], x[10])
        y[0] = p[11] * fx - p[12] * fy + p[13]
        y[1] = p[11] * fy + p[12] * fx + p[14]
        reference(t, p, y[2:6])
        z0, z1, tau, xi0, xi1, e0, e1, tracking = estimate(t, ts, x, y[0], y[1], p)
        y[6], y[7] = xi0, xi1
        u0, u1, r0, r1 = law(y, x, p, xi0, xi1, 7)
        dq0, dq1 = joint_rate(j00, j01, j10, j11, det, man, u0, u1)
        v0, v1 = j00 * dq0 + j01 * dq1, j10 * dq0 + j11 * dq1
        y[8], y[9], y[10], y[11], y[12], y[13] = u0, u1, v0, v1, x[9], x[10]
        identifier_rates(ts, x, p, z0, z1, tau, e0, e1, tracking, v0, v1, dx)
        dx[7], dx[8], dx[9], dx[10] = r0, r1, dq0, dq1
        return man - TOL, det

    @njit
    def dynamic(t, ts, x, p, y, dx):
        """Signals and derivative of the dynamic loop (joint PD, rigid-body arm)."""
        q0, q1, w0, w1 = x[11], x[12], x[13], x[14]
        fx, fy, j00, j01, j10, j11, det, man = arm(q0, q1)
        y[0] = p[11] * fx - p[12] * fy + p[13]
        y[1] = p[11] * fy + p[12] * fx + p[14]
        reference(t, p, y[2:6])
        z0, z1, tau, xi0, xi1, e0, e1, tracking = estimate(t, ts, x, y[0], y[1], p)
        y[6], y[7] = xi0, xi1
        u0, u1, r0, r1 = law(y, x, p, xi0, xi1, 7)
        d0, d1 = joint_rate(j00, j01, j10, j11, det, man, u0, u1)
        t0 = p[27] * (x[9] - q0) + p[29] * (d0 - w0)
        t1 = p[28] * (x[10] - q1) + p[30] * (d1 - w1)
        v0, v1 = j00 * w0 + j01 * w1, j10 * w0 + j11 * w1
        c2, s2 = math.cos(q1), math.sin(q1)
        h12 = h22 + hq * c2
        h11 = h11c + 2.0 * hq * c2
        b0 = t0 + hq * s2 * (2.0 * w0 * w1 + w1 * w1)
        b1 = t1 - hq * s2 * w0 * w0
        dh = h11 * h22 - h12 * h12
        y[8], y[9], y[10], y[11], y[12], y[13] = u0, u1, v0, v1, q0, q1
        y[14], y[15], y[16], y[17], y[18], y[19] = w0, w1, t0, t1, d0, d1
        identifier_rates(ts, x, p, z0, z1, tau, e0, e1, tracking, v0, v1, dx)
        dx[7], dx[8], dx[9], dx[10], dx[11], dx[12] = r0, r1, d0, d1, w0, w1
        dx[13] = (h22 * b0 - h12 * b1) / dh
        dx[14] = (h11 * b1 - h12 * b0) / dh
        return man - TOL, det

    def rk4_run(signals, nx, ny):
        @njit
        def run(t_first, dt, n_out, segments, x0, p):
            """The run over ``segments`` (first, end, sub-steps): outputs, states, times reached."""
            Y, X = np.empty((ny, n_out)), np.empty((nx, n_out))
            x, xt = x0.copy(), np.empty(nx)
            k1, k2, k3, k4 = np.empty(nx), np.empty(nx), np.empty(nx), np.empty(nx)
            y, scratch = np.empty(ny), np.empty(ny)
            s_prev = math.nan
            hs = dt
            for g in range(segments.shape[0]):
                hs = dt / segments[g, 2]
                for k in range(segments[g, 0], segments[g, 1]):
                    tk = t_first + k * dt
                    for j in range(segments[g, 2]):
                        t = tk + j * hs
                        ts = t + 0.5 * hs
                        c, s = signals(t, ts, x, p, y, k1)
                        if j == 0:
                            Y[:, k] = y
                            X[:, k] = x
                        if not (c > 0) or s * s_prev < 0 or not finite(x):
                            return Y, X, k
                        s_prev = s
                        for i in range(nx):
                            xt[i] = x[i] + 0.5 * hs * k1[i]
                        signals(t + 0.5 * hs, ts, xt, p, scratch, k2)
                        for i in range(nx):
                            xt[i] = x[i] + 0.5 * hs * k2[i]
                        signals(t + 0.5 * hs, ts, xt, p, scratch, k3)
                        for i in range(nx):
                            xt[i] = x[i] + hs * k3[i]
                        signals(t + hs, ts, xt, p, scratch, k4)
                        for i in range(nx):
                            x[i] = x[i] + (hs / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
            t = t_first + (n_out - 1) * dt
            c, s = signals(t, t + 0.5 * hs, x, p, y, k1)
            Y[:, n_out - 1] = y
            X[:, n_out - 1] = x
            if not (c > 0) or s * s_prev < 0 or not finite(x):
                return Y, X, n_out - 1
            return Y, X, n_out

        return run

    @njit
    def sampled_frame(t, T, x, w, p, y, xn):
        """One frame of the 1 kHz loop: the signals ``y`` at ``t``, the next state ``xn``."""
        fx, fy, j00, j01, j10, j11, det, man = arm(x[36], x[37])
        # The camera: the true point, the measured one, whether the frame arrived.
        xs0 = p[11] * fx - p[12] * fy + p[13]
        xs1 = p[11] * fy + p[12] * fx + p[14]
        m0, m1 = xs0 + w[0], xs1 + w[1]
        if p[15] > 0.5:
            m0, m1 = math.floor(m0 + 0.5), math.floor(m1 + 0.5)
        arrived = w[2] <= 0.5 and math.isfinite(m0) and math.isfinite(m1)
        if not arrived:
            m0 = m1 = 0.0
        # The reference at the frame, and its mean rate over the next.
        reference(t + T, p, y[5:9])
        xb0, xb1 = y[5], y[6]
        reference(t, p, y[5:9])
        xa0, xa1 = y[5], y[6]
        d0, d1 = (xb0 - xa0) / T, (xb1 - xa1) / T
        y[7], y[8] = d0, d1
        # The arm's velocity over the last frame.
        v0, v1 = (fx - x[38]) / T, (fy - x[39]) / T
        # The exact discrete identifier (paper form, no resets).
        ok = arrived
        z0, z1 = (m0 - p[19], m1 - p[20]) if ok else (0.0, 0.0)
        on = x[2] > 0.5
        tau_b = t - x[1]
        a, b = x[0] - x[1], tau_b
        h = b - a
        wb0, wb1 = x[3] + h * v0, x[4] + h * v1
        g0, g1 = x[25], x[26]
        dw0, dw1 = wb0 - x[7], wb1 - x[8]
        r0 = z0 - (x[5] + g0 * dw0 - g1 * dw1)
        r1 = z1 - (x[6] + g0 * dw1 + g1 * dw0)
        r2 = r0 * r0 + r1 * r1
        tested = ok and on and x[29] > 0.5
        begin = ok and t >= p[16] - 1e-9 * T and not on
        going = on
        if ok:
            zc0, zc1, zx0, zx1 = z0, z1, 0.0, 0.0
        else:
            zc0, zc1, zx0, zx1 = x[16], x[17], x[18] + h * v0, x[19] + h * v1
        speed = math.sqrt(v0 * v0 + v1 * v1)
        b2a2 = h * (a + b)
        Zc0, Zc1 = x[9] + 0.5 * h * (x[16] + zc0), x[10] + 0.5 * h * (x[17] + zc1)
        Zx0, Zx1 = x[11] + 0.5 * h * (x[18] + zx0), x[12] + 0.5 * h * (x[19] + zx1)
        V0, V1 = x[13] + 0.5 * b2a2 * v0, x[14] + 0.5 * b2a2 * v1
        E1 = x[15] + 0.5 * b2a2 * speed
        gn = 0.5 * h if ok else 0.0
        dg = h - gn
        gg = x[21] + (x[20] + dg) ** 2 - x[20] ** 2 + gn * gn
        gl = gn if ok else x[20] + dg
        nc0, nc1 = b * zc0 - Zc0, b * zc1 - Zc1
        den0, den1 = V0 - (b * zx0 - Zx0), V1 - (b * zx1 - Zx1)
        c2 = b * b - 2.0 * b * gl + gg
        e0, e1 = divide(nc0, nc1, den0, den1)
        dd = den0 * den0 + den1 * den1
        good = math.sqrt(dd) > p[18] * E1 and E1 > 0
        nc = math.sqrt(nc0 * nc0 + nc1 * nc1)
        moved = 2.0 * nc / b if b > 0 else 0.0
        good = good and (p[23] <= 0 or moved >= p[23])
        precise = 2.0 * p[24] ** 2 * max(c2, 0.0) <= p[25] ** 2 * ((g0 * g0 + g1 * g1) * dd)
        gated = x[28] > 0.5 and p[25] > 0
        good = good and (not gated or precise)
        active = going and b >= p[17] - 1e-9 * T and good
        xi0, xi1 = (e0, e1) if active else (x[23], x[24])
        # The next state of the identifier.
        if begin:
            xn[9:16] = 0.0
            xn[16], xn[17], xn[18], xn[19], xn[20], xn[21] = z0, z1, 0.0, 0.0, 0.0, 0.0
        elif going:
            xn[9], xn[10], xn[11], xn[12], xn[13], xn[14], xn[15] = Zc0, Zc1, Zx0, Zx1, V0, V1, E1
            xn[16], xn[17], xn[18], xn[19], xn[20], xn[21] = zc0, zc1, zx0, zx1, gl, gg
        else:
            xn[9:22] = x[9:22]
        xn[0] = t if begin or going else x[0]
        xn[1] = t if begin else x[1]
        xn[2] = 1.0 if begin else x[2]
        if begin:
            xn[3] = xn[4] = 0.0
        elif going:
            xn[3], xn[4] = wb0, wb1
        else:
            xn[3], xn[4] = x[3], x[4]
        if begin or (going and ok):
            xn[5], xn[6] = z0, z1
        else:
            xn[5], xn[6] = x[5], x[6]
        if begin:
            xn[7] = xn[8] = 0.0
        elif going and ok:
            xn[7], xn[8] = wb0, wb1
        else:
            xn[7], xn[8] = x[7], x[8]
        bad = 0.0 if ok else x[22]
        xn[22] = 0.0 if begin else (bad if going else x[22])
        xn[23], xn[24] = xi0, xi1
        xn[25], xn[26] = (e0, e1) if active else (x[25], x[26])
        xn[27] = x[27] + (0.0 if ok else 1.0)
        xn[28] = x[28]
        xn[29] = 0.0 if begin else (1.0 if active else x[29])
        count = x[30]
        sample = tested and not begin and (count < 0.5 or r2 <= 64.0 * x[31])
        count_n = min(count + 1.0, 1000.0)
        xn[30] = count_n if sample else count
        xn[31] = x[31] + (0.25 * r2 - x[31]) / count_n if sample else x[31]
        # The PI law, held over a frame that did not arrive.
        seen = arrived and math.isfinite(m0) and math.isfinite(m1)
        c0, c1 = (m0, m1) if seen else (0.0, 0.0)
        er0, er1 = c0 - xa0, c1 - xa1
        q0 = d0 - p[26] * er0 - p[28] * x[32]
        q1 = d1 - p[27] * er1 - p[29] * x[33]
        if seen:
            u0, u1 = divide(q0, q1, xi0, xi1)
            xn[32] = x[32] + T / 6.0 * (er0 + 2.0 * er0 + 2.0 * er0 + er0)
            xn[33] = x[33] + T / 6.0 * (er1 + 2.0 * er1 + 2.0 * er1 + er1)
        else:
            u0, u1 = x[34], x[35]
            xn[32], xn[33] = x[32], x[33]
        xn[34], xn[35] = u0, u1
        # The arm over the frame under the held command: one RK4 step.
        qa0, qa1 = x[36], x[37]
        a0, a1 = joint_rate(j00, j01, j10, j11, det, man, u0, u1)
        _, _, jj00, jj01, jj10, jj11, dj, mj = arm(qa0 + 0.5 * T * a0, qa1 + 0.5 * T * a1)
        b0, b1 = joint_rate(jj00, jj01, jj10, jj11, dj, mj, u0, u1)
        _, _, jj00, jj01, jj10, jj11, dj, mj = arm(qa0 + 0.5 * T * b0, qa1 + 0.5 * T * b1)
        c0, c1 = joint_rate(jj00, jj01, jj10, jj11, dj, mj, u0, u1)
        _, _, jj00, jj01, jj10, jj11, dj, mj = arm(qa0 + T * c0, qa1 + T * c1)
        f0, f1 = joint_rate(jj00, jj01, jj10, jj11, dj, mj, u0, u1)
        xn[36] = qa0 + T / 6.0 * (a0 + 2.0 * b0 + 2.0 * c0 + f0)
        xn[37] = qa1 + T / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + f1)
        xn[38], xn[39] = fx, fy
        y[0], y[1], y[2], y[3], y[4] = xs0, xs1, m0, m1, 1.0 if arrived else 0.0
        y[9], y[10], y[11], y[12] = xi0, xi1, u0, u1
        y[13], y[14], y[15], y[16] = v0, v1, qa0, qa1
        return man - TOL, det

    @njit
    def run_sampled(t_first, T, n_out, x0, W, p):
        """Frame by frame: outputs and states at every frame, frames reached."""
        nx, ny = x0.size, 17
        Y, X = np.empty((ny, n_out)), np.empty((nx, n_out))
        x, xn, y = x0.copy(), np.empty(nx), np.empty(ny)
        s_prev = math.nan
        for k in range(n_out):
            c, s = sampled_frame(t_first + k * T, T, x, W[:, k], p, y, xn)
            Y[:, k] = y
            X[:, k] = x
            if not (c > 0) or s * s_prev < 0 or not finite(x):
                return Y, X, k
            s_prev = s
            x, xn = xn, x
        return Y, X, n_out

    return {
        "kinematic": rk4_run(kinematic, 11, 14),
        "dynamic": rk4_run(dynamic, 15, 20),
        "sampled": run_sampled,
    }


# ----------------------------------------------------------------------------- measuring
CASES = {
    "kinematic": ("kinematic paper case", lambda: vc.Scenario.paper("kinematic")),
    "dynamic": ("dynamic paper case", lambda: vc.Scenario.paper("dynamic")),
    "sampled": (
        "kinematic paper case, 1 kHz camera",
        lambda: vc.Scenario.paper("kinematic").replace(camera={"frame_rate": 1000.0}),
    ),
}
TARGETS = {"kinematic": 1.3, "dynamic": 1.3, "sampled": 1.5}


def measure(case: str, repeats: int) -> dict:
    """Both sides of one case, timed interleaved; their agreement."""
    what, build = CASES[case]
    sc = build()
    T = sc.simulation.time
    c = batch.compiled_for(sc)
    check_layout(case, c)
    c.prepare()
    x0, p = batch.scenario_vectors(c, sc)
    substeps = _compiled_substeps(c, sc, x0, p)
    switches = batch.switch_times(sc)
    W = _sampled_inputs(sc, None)
    arm = sc.arm
    kernels = make_kernels(
        *arm.link_lengths, com=arm.com_lengths, mass=arm.masses, inertia=arm.inertias
    )
    run = kernels[case]
    dt = float(T[1] - T[0])
    if case == "sampled":
        Wn = np.ascontiguousarray(W)

        def numba_call():
            return run(float(T[0]), dt, T.size, x0, Wn, p)

        steps = T.size - 1
    else:
        segments = np.array(c._segments(T, substeps, switches), dtype=np.int64)

        def numba_call():
            return run(float(T[0]), dt, T.size, segments, x0, p)

        steps = int(sum((b - a) * s for a, b, s in segments))

    def compiled_call():
        return c.run(T, x0=x0, p=p, substeps=substeps, switch_times=switches, inputs=W)

    numba_call()  # numba's compile
    compiled_call()  # the first call's buffers
    t_c, t_n, t_s = [], [], []
    out_c = out_n = None
    for _ in range(repeats):
        start = time.perf_counter()
        out_c = compiled_call()
        t_c.append(time.perf_counter() - start)
        start = time.perf_counter()
        out_n = numba_call()
        t_n.append(time.perf_counter() - start)
        start = time.perf_counter()
        vc.simulate(sc, backend="compiled")
        t_s.append(time.perf_counter() - start)
    Y, X, reached = out_n
    if reached != T.size:
        raise RuntimeError(f"{case}: the numba loop stopped at output {reached}")
    _, signals, states = out_c
    px = max(
        float(np.max(np.abs(signals[k] - Y[i])))
        for i, k in enumerate(c.output_labels)
        if k.startswith(("xs", "xsd", "xm"))
    )
    rel = max(
        float(np.max(np.abs(signals[k] - Y[i])) / max(1.0, np.max(np.abs(Y[i]))))
        for i, k in enumerate(c.output_labels)
    )
    rel_x = max(
        float(np.max(np.abs(states[k] - X[i])) / max(1.0, np.max(np.abs(X[i]))))
        for i, k in enumerate(c.state_labels)
    )
    if px > 1e-9 or rel > 1e-9 or rel_x > 1e-9:
        raise RuntimeError(
            f"{case}: the loops differ: {px:.3e} px, outputs {rel:.3e}, states {rel_x:.3e}"
        )
    best_c, best_n, best_s = min(t_c), min(t_n), min(t_s)
    m = {
        "case": case,
        "what": what,
        "steps": steps,
        "compiled": best_c,
        "numba": best_n,
        "simulate": best_s,
        "ratio": best_c / best_n,
        "px": px,
        "rel": max(rel, rel_x),
        "repeats": repeats,
    }
    print(
        f"{what}: {T.size} output times, {steps} steps, best of {repeats} (interleaved)\n"
        f"  compiled run {best_c * 1e3:.3f} ms ({best_c / steps * 1e9:.0f} ns a step; "
        f"whole simulate {best_s * 1e3:.3f} ms)\n"
        f"  numba        {best_n * 1e3:.3f} ms ({best_n / steps * 1e9:.0f} ns a step)\n"
        f"  compiled/numba {m['ratio']:.2f} (target <= {TARGETS[case]}); outputs agree to "
        f"{px:.1e} px, every signal and state to {m['rel']:.1e} relative"
    )
    return m


# ----------------------------------------------------------------------------- flags
#: The flag sets measured: the optimisation, and whether the generated code's
#: helpers may be inlined (``jit.FAST_FLAGS``).
FLAG_SETS = {
    "-O2": (("-O2",), False),
    "-O2 -fno-semantic-interposition": (("-O2",), True),
    "-O3 -fno-semantic-interposition": (jit.LOOP_FLAGS, True),
    "-O3 -fno-semantic-interposition -march=native": ((*jit.LOOP_FLAGS, "-march=native"), True),
}
FLAG_SETS_NATIVE = "-O3 -fno-semantic-interposition -march=native"
#: Calls of a chunk in one timed sample (a chunk is a fraction of a millisecond).
FLAG_CALLS = 8


def measure_flags(case: str, repeats: int) -> dict:
    """A chunk of the case's loop compiled with each flag set: ns a step, results against -O2."""
    sc = CASES[case][1]()
    c = batch.compiled_for(sc)
    x0, p = batch.scenario_vectors(c, sc)
    K = c._sizes()[0]
    fn = vc.compile(vc.build_loop(sc), jit=False)._chunk_functions()[K]
    fast = jit.FAST_FLAGS
    calls = {}
    try:
        for name, (flags, with_fast) in FLAG_SETS.items():
            jit.FAST_FLAGS = fast if with_fast else ()
            calls[name] = buffered(jit.compiled_function(fn, flags=flags))
    finally:
        jit.FAST_FLAGS = fast
    args = (
        x0,
        np.full(fn.size1_in(1), np.nan),
        1e-3 * np.arange(K),
        np.full(K, 1e-3),
        np.zeros((fn.size1_in(4), K)),
        np.repeat(p[:, None], K, axis=1),
    )
    outs = {name: [np.array(a) for a in call.views(*args)] for name, call in calls.items()}
    best = dict.fromkeys(calls, math.inf)
    for _ in range(repeats):
        for name, call in calls.items():
            start = time.perf_counter()
            for _ in range(FLAG_CALLS):
                call.trigger()
            best[name] = min(best[name], (time.perf_counter() - start) / FLAG_CALLS)
    ref = outs["-O2"]
    m = {"case": case, "what": CASES[case][0], "ns": {}, "diff": {}}
    for name in calls:
        m["ns"][name] = best[name] / K * 1e9
        pairs = zip(outs[name], ref, strict=True)
        m["diff"][name] = max(float(np.max(np.abs(a - b))) for a, b in pairs)
    print(f"{m['what']}: a chunk of {K} steps, best of {repeats} (interleaved)")
    for name in calls:
        print(
            f"  {name:48s} {m['ns'][name]:6.0f} ns a step; largest difference from -O2 "
            f"{m['diff'][name]:.1e}"
        )
    return m


def flags_row(found: list[dict]) -> Row:
    chosen, native = "-O3 -fno-semantic-interposition", FLAG_SETS_NATIVE
    parts = [
        f"{m['what']}: {m['ns']['-O2']:.0f} → {m['ns'][chosen]:.0f} ns a step "
        f"(**{m['ns']['-O2'] / m['ns'][chosen]:.2f}×**; -march=native "
        f"{m['ns'][chosen] / m['ns'][native]:.2f}× more, results {sci(m['diff'][native])} apart)"
        for m in found
    ]
    same = max(m["diff"][name] for m in found for name in FLAG_SETS if name != native)
    return Row(
        "compiled chunk of each loop by compiler flags: `-O2` (as before) against the chosen "
        "`-O3 -fno-semantic-interposition` (`-ffp-contract=off` with both)",
        "; ".join(parts) + f"; the chosen flags' results {sci(same)} from `-O2`'s",
        "faster, results the same",
    )


def row(m: dict) -> Row:
    return Row(
        f"compiled back end vs a hand-written numba RK4 loop of the same equations, {m['what']} "
        f"(6 s, {m['steps']} steps, every output and state kept)",
        f"**{m['ratio']:.2f}×** ({m['compiled'] * 1e3:.2f} ms vs {m['numba'] * 1e3:.2f} ms, "
        f"best of {m['repeats']}; whole `simulate` {m['simulate'] * 1e3:.2f} ms; outputs "
        f"{sci(m['px'])} px apart)",
        f"≤ {TARGETS[m['case']]}×",
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed calls of each (best kept)")
    parser.add_argument("--only", choices=sorted(CASES), action="append", help="a case to run")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be at least 1")
    cases = args.only or list(CASES)
    with tempfile.TemporaryDirectory(prefix="bench_numba_") as tmp:
        # The loops compiled here, with the flags they are compiled with now.
        os.environ["VISCTRL_CACHE_DIR"] = os.path.join(tmp, "jit")
        rows = [row(measure(case, args.repeats)) for case in cases]
        rows.append(flags_row([measure_flags(case, args.repeats) for case in cases]))
    report(__file__, rows)


if __name__ == "__main__":
    main()
