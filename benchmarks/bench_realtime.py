"""Speed of the per-frame objects, and of the compiled sampled loop against python-control's.

What is measured
----------------
1. ``visctrl.realtime.objects``: one frame of a robot's control loop is one
   ``AlgebraicIdentifier.update`` (paper form) and one ``PILaw.update`` on its
   estimate, as a user's loop would call them.  The frames are those of an
   end point driven by held velocities (``z = c + xi w``), made beforehand as
   Python complex numbers, with one frame in ten lost (``None``), so only the
   ``update`` calls are timed.  The rate is frames per second, each frame two
   calls (target: >= 100,000 frames/s); the best of ``--passes`` passes over
   the same ``--frames`` frames is kept (many short passes: the machine is
   shared), the objects ``reset()`` before each.  The identifier's final
   estimate is checked against the true ``xi``.
2. The paper's kinematic case with a sampled camera (1 kHz, 0.5 px noise,
   10 % lost frames, ``--duration`` s) run by :func:`visctrl.run.simulation` on the
   compiled back end and on python-control's ``input_output_response`` (the
   discrete-time interconnect).  A first run of each, which builds the loop
   (and fills the JIT cache), is printed apart; then ``--repeats`` runs of
   each, interleaved so that they share the machine's noise, and the best of
   each is kept.  The script prints both wall times, their ratio and the
   largest difference between the two runs' ``xi`` (the same discrete maps,
   so it should be at rounding level).

3. The same pair on frames without losses against plain-Python classes
   doing the same sums (the paper form's trapezoid and closed-form sums, the
   prior until ``delta``, the guard; the PI law of eq. (12)), interleaved,
   best of ``--passes``; their commands are checked to agree.  Beside them
   ``visctrl.FrameServo``, the two in one compiled call a frame with every
   check (the handedness check included, which these frames, whose image
   spreads little, never let end) (target: at most 1.5×), and the floor of
   any per-frame object built on the blocks' CasADi functions: a class that
   writes the frame into the same buffers and makes the same two calls, with
   no check, no lost frame and no counter, its functions in CasADi's virtual machine (as the objects
   run them) and compiled through the system C compiler.

Run with ``python benchmarks/bench_realtime.py [--frames N] [--passes N] [--repeats N]
[--duration S]``; ``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from _record import Row, report, sci

import visctrl
from visctrl.backends import jit
from visctrl.realtime import FrameServo
from visctrl.realtime.objects import AlgebraicIdentifier, PILaw

TARGET = 100_000.0  # frames/s, identifier + PI law


def _frames(n: int, dt: float, xi: complex, seed: int = 0):
    rng = np.random.default_rng(seed)
    v = 0.1 * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
    w = np.concatenate([[0.0], np.cumsum(dt * v[1:])])
    z = 320.0 + 240.0j + xi * w
    lost = rng.random(n) < 0.1
    lost[0] = False
    t = [dt * k for k in range(n)]
    xs = [None if a else complex(b) for a, b in zip(lost, z, strict=True)]
    return t, xs, [complex(a) for a in v]


def bench_updates(frames: int, passes: int) -> Row:
    dt, xi = 1e-3, -400.0 * complex(np.cos(0.5), np.sin(0.5))
    t, xs, vel = _frames(frames, dt, xi)
    xsd, dxsd = 300.0 + 200.0j, 0j
    ident = AlgebraicIdentifier(prior=-400.0)
    law = PILaw(10.0, 25.0, dt)
    best = np.inf
    for _ in range(passes):
        ident.reset()
        law.reset()
        update_xi, update_u = ident.update, law.update
        start = time.perf_counter()
        for tk, zk, vk in zip(t, xs, vel, strict=True):
            update_u(tk, zk, xsd, dxsd, update_xi(tk, zk, vk))
        best = min(best, time.perf_counter() - start)
    rate = frames / best
    err = abs(ident.estimate - xi) / abs(xi)
    print(f"1. realtime: {frames} frames (identifier 'paper' + PI law), best of {passes} passes")
    print(
        f"   {1e6 * best / frames:.2f} us/frame   {rate:,.0f} frames/s   ({2 * rate:,.0f} calls/s)"
    )
    print(f"   ratio to the target ({TARGET:,.0f} frames/s): {rate / TARGET:.2f}")
    print(f"   skipped frames: {ident.frames_skipped}   final |xi_hat - xi|/|xi| = {err:.1e}")
    return Row(
        "`update` of the real-time identifier (`paper`) and PI law, one each a frame, "
        "10 % of the frames lost",
        f"**{round(rate, -3):,.0f} frames/s** ({1e6 * best / frames:.1f} µs a frame; best of "
        f"{passes} passes of {frames:,} frames)",
        f"≥ {TARGET:,.0f} frames/s",
    )


class PurePaper:
    """The paper form's sums in plain Python: the floor a per-frame object is held to.

    ``int z`` by the trapezoid, ``int (s - t0) v`` in closed form under held
    velocities, the prior until ``t0 + delta``, the guard on the denominator;
    no lost frames, resets, checks or handedness.
    """

    def __init__(self, prior: complex, delta: float = 0.003, guard: float = 1e-6):
        self.prior, self.delta, self.guard = prior, delta, guard
        self.reset()

    def reset(self) -> None:
        self.t_prev = self.z_ref = None
        self.z_last, self.Zc, self.V1, self.E1, self.est = 0j, 0j, 0j, 0.0, self.prior

    def update(self, t: float, xs: complex, vel: complex) -> complex:
        if self.t_prev is None:
            self.z_ref, self.t_prev = xs, t
            return self.est
        a, b = self.t_prev, t
        z = xs - self.z_ref
        self.Zc += (b - a) * (self.z_last + z) / 2
        rise = (b * b - a * a) / 2
        self.V1 += vel * rise
        self.E1 += abs(vel) * rise
        if b >= self.delta and abs(self.V1) > self.guard * self.E1:
            self.est = (b * z - self.Zc) / self.V1
        self.z_last, self.t_prev = z, t
        return self.est


class PurePI:
    """Eq. (12) in plain Python, one frame of ``dt`` at a time."""

    def __init__(self, k1: float, k0: float, dt: float):
        self.k1, self.k0, self.dt = k1, k0, dt
        self.reset()

    def reset(self) -> None:
        self.integral = self.u = 0j

    def update(self, t, xs, xsd, dxsd, xi) -> complex:
        e = xs - xsd
        v = dxsd - self.k1 * e - self.k0 * self.integral
        self.integral += self.dt * e
        self.u = v / xi
        return self.u


class BufferFloor:
    """A per-frame object's floor: its frame written into the buffers, one call, no check.

    The frame function of ``obj`` (a :class:`~visctrl.realtime.FrameObject`),
    compiled where ``compiled``, in the inputs' usual layout (``xm``, the
    pairs, then the flag, which stays 1: no frame is lost); ``z_ref`` is what
    ``obj`` takes from the first frame, where it takes one.  Each subclass's
    ``update`` writes its inputs and calls inline: a helper shared by the two
    would add a call to the floor.
    """

    def __init__(self, obj, compiled: bool, z_ref: complex):
        frames = obj._frames
        fn = jit.compiled_function(frames.function) if compiled else frames.function
        p = np.array(frames._arrays[2])
        if obj._z_at is not None:
            p[obj._z_at : obj._z_at + 2] = z_ref.real, z_ref.imag
        self.x0, t, u = frames.x0, np.zeros(1), np.zeros(fn.nnz_in(2))
        self.x = [self.x0.copy(), self.x0.copy()]
        u[-1] = 1.0
        self.t, self.u, self.out = memoryview(t), memoryview(u), memoryview(np.zeros(fn.nnz_out(0)))
        self.triggers, self._kept = [], [t, u, p]
        for k in (0, 1):
            buf, trigger = fn.buffer()
            for i, a in enumerate((t, self.x[k], u, p)):
                buf.set_arg(i, memoryview(a))
            buf.set_res(0, self.out)
            buf.set_res(1, memoryview(self.x[1 - k]))
            self.triggers.append(trigger)
            self._kept.append(buf)
        self.reset()

    def reset(self) -> None:
        self.x[0][:] = self.x0
        self.k = 0


class FloorPaper(BufferFloor):
    def update(self, t, xs, vel):
        u = self.u
        self.t[0] = t
        u[0], u[1], u[2], u[3] = xs.real, xs.imag, vel.real, vel.imag
        k = self.k
        self.triggers[k]()
        self.k = 1 - k
        y = self.out
        return complex(y[0], y[1])


class FloorPI(BufferFloor):
    def update(self, t, xs, xsd, dxsd, xi):
        u = self.u
        self.t[0] = t
        u[0], u[1], u[2], u[3] = xs.real, xs.imag, xsd.real, xsd.imag
        u[4], u[5], u[6], u[7] = dxsd.real, dxsd.imag, xi.real, xi.imag
        k = self.k
        self.triggers[k]()
        self.k = 1 - k
        y = self.out
        return complex(y[0], y[1])


def bench_pure(frames: int, passes: int) -> Row:
    """The per-frame objects against plain Python doing the same sums, interleaved."""
    dt, xi = 1e-3, -400.0 * complex(np.cos(0.5), np.sin(0.5))
    rng = np.random.default_rng(1)
    v = [complex(a) for a in 0.1 * (rng.standard_normal(frames) + 1j * rng.standard_normal(frames))]
    w = np.concatenate([[0.0], np.cumsum(dt * np.array(v[1:]))])
    xs = [complex(z) for z in 320.0 + 240.0j + xi * w]
    t = [dt * k for k in range(frames)]
    xsd, dxsd = 300.0 + 200.0j, 0j
    ours = (AlgebraicIdentifier(prior=-400.0), PILaw(10.0, 25.0, dt))
    pairs = {"visctrl": ours, "plain Python": (PurePaper(-400.0), PurePI(10.0, 25.0, dt))}
    if jit.compiler() is not None:  # the floors, where their functions compile
        for name, compiled in (("floor, virtual machine", False), ("floor, compiled", True)):
            pairs[name] = (FloorPaper(ours[0], compiled, xs[0]), FloorPI(ours[1], compiled, 0j))
    servo = FrameServo(AlgebraicIdentifier(prior=-400.0), PILaw(10.0, 25.0, dt))
    pairs["servo"] = (servo,)
    best, commands = dict.fromkeys(pairs, np.inf), {}
    for _ in range(passes):
        for name, objects in pairs.items():
            for obj in objects:
                obj.reset()
            out = []
            if len(objects) == 1:  # the servo: one call a frame
                update = objects[0].update
                start = time.perf_counter()
                for tk, zk, vk in zip(t, xs, v, strict=True):
                    out.append(update(tk, zk, vk, xsd, dxsd))
            else:
                update_xi, update_u = objects[0].update, objects[1].update
                start = time.perf_counter()
                for tk, zk, vk in zip(t, xs, v, strict=True):
                    out.append(update_u(tk, zk, xsd, dxsd, update_xi(tk, zk, vk)))
            best[name] = min(best[name], time.perf_counter() - start)
            commands[name] = np.array(out)
    b = commands["plain Python"]
    agree = max(float(np.max(np.abs(a - b)) / np.max(np.abs(b))) for a in commands.values())
    us = {k: 1e6 * v / frames for k, v in best.items()}
    ours, floor, one = us["visctrl"], us["plain Python"], us["servo"]
    print(f"3. the same frames, no losses: visctrl {ours:.2f} us/frame, plain Python "
          f"{floor:.2f} us/frame: {ours / floor:.2f}x; commands agree to {agree:.1e}\n"
          f"   FrameServo (the two in one compiled call, every check): {one:.2f} us/frame, "
          f"{one / floor:.2f}x plain Python (target <= 1.5x); its handedness check "
          f"{'ran throughout' if servo.handedness is None else 'ended'}")  # fmt: skip
    floors = [k for k in us if k.startswith("floor")]
    for k in floors:
        print(f"   {k} (buffers written, one call each, no check): {us[k]:.2f} us/frame, "
              f"{us[k] / floor:.2f}x plain Python")  # fmt: skip
    beside = ""
    if floors:
        vm, compiled = (us[k] for k in floors)
        beside = (f"; the buffers' floor (the frame written, one call each, no check) "
                  f"{vm:.2f} µs in the virtual machine ({vm / floor:.2f}×), {compiled:.2f} µs "
                  f"compiled ({compiled / floor:.2f}×)")  # fmt: skip
    check = "ran throughout" if servo.handedness is None else "ended"
    return Row(
        "`update` of the real-time identifier (`paper`) and PI law against plain Python "
        "doing the same sums (the prior, the guard; no lost frames), interleaved",
        f"`FrameServo` (the two in one compiled call, every check; the handedness check "
        f"{check}) {one:.2f} µs a frame against {floor:.2f} µs: **{one / floor:.2f}×**; the "
        f"two objects {ours:.2f} µs ({ours / floor:.2f}×) (best of {passes} passes of "
        f"{frames:,} frames; the commands agree to {sci(agree)}){beside}",
        "≤ 1.5×",
    )


def bench_loops(duration: float, repeats: int) -> Row:
    sc = visctrl.Scenario.paper("kinematic").replace(
        camera={"frame_rate": 1000.0, "noise_px": 0.5, "drop_rate": 0.1, "seed": 0},
        simulation={"duration": duration},
    )
    backends = ("compiled", "control")
    runs, first = {}, {}
    for b in backends:  # not in the best: building the loop, the JIT cache
        start = time.perf_counter()
        runs[b] = visctrl.simulate(sc, backend=b)
        first[b] = time.perf_counter() - start
    best = dict.fromkeys(backends, np.inf)
    for _ in range(repeats):
        for b in backends:
            start = time.perf_counter()
            runs[b] = visctrl.simulate(sc, backend=b)
            best[b] = min(best[b], time.perf_counter() - start)
    dxi = max(
        np.max(np.abs(runs["compiled"].signals[s] - runs["control"].signals[s]))
        for s in ("xi[0]", "xi[1]")
    )
    frames = round(duration * sc.camera.frame_rate)
    print(f"2. sampled loop: paper kinematic, 1 kHz, 0.5 px, 10 % lost, {frames} frames")
    print(
        f"   best of {repeats}: compiled {best['compiled']:.3f} s   control {best['control']:.3f} s"
    )
    print(f"   speed-up control/compiled: {best['control'] / best['compiled']:.1f}x")
    print(
        f"   first runs (building included, not in the best): compiled {first['compiled']:.3f} s"
        f"   control {first['control']:.3f} s"
    )
    print(f"   max |xi_compiled - xi_control| = {dxi:.2e} px/m")
    c, p = best["compiled"], best["control"]
    return Row(
        "compiled sampled loop vs python-control's discrete-time interconnect, paper "
        f"kinematic case, 1 kHz camera, 0.5 px noise, 10 % lost, {frames} frames",
        f"{1e3 * c:.0f} ms vs {p:.2f} s: **{p / c:.0f}×** (best of {repeats}; `xi` agrees to "
        f"{sci(dxi)} px/m)",
    )


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000, help="frames per pass of 1")
    parser.add_argument("--passes", type=int, default=20, help="passes of 1 (best kept)")
    parser.add_argument("--repeats", type=int, default=3, help="runs of 2 (best kept)")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated time of 2 (s)")
    args = parser.parse_args(argv)
    if args.frames < 1:
        parser.error("--frames must be at least 1")
    if args.passes < 1 or args.repeats < 1:
        parser.error("--passes and --repeats must be at least 1")
    if not args.duration > 0:
        parser.error("--duration must be > 0")
    report(
        __file__,
        [
            bench_updates(args.frames, args.passes),
            bench_pure(args.frames, args.passes),
            bench_loops(args.duration, args.repeats),
        ],
    )


if __name__ == "__main__":
    main()
