"""A stiff sampled loop compiled: compile time, cached runs and code size against python-control.

What is measured
----------------
The paper's two links made 1 kg uniform rods (centres of mass at half length,
inertias ``m l^2 / 12``: ``ArmSpec``'s defaults for links other than Table
1's), the dynamic model under the joint PD with the paper's gains, a 60 Hz
camera, the paper's circle for 6 s.  The joint loop is stiff against these
light links: the arm takes hundreds of RK4 sub-steps a frame
(``visctrl.loops.frame_substeps``), where the frame alone would need one a
millisecond.  The paper's own dynamic arm at 60 Hz, which needs no more, is
measured alike.

- compile: building and compiling the loop (``compiled_for(...).prepare()``)
  into an empty private compile cache (``VISCTRL_CACHE_DIR``, a temporary
  folder) (target: under 20 s);
- cached: ``visctrl.simulate(scenario, backend="compiled")``, whole calls, best
  of ``--repeats``: with the compiled loop kept in the process, and with the
  process's loops forgotten (the loop built again and its object loaded from
  the disk cache, as a new process does);
- python-control: ``visctrl.simulate(scenario)``, whole calls, best of
  ``--repeats``; its ratio to the cached run (target: at least 10);
- the generated C of the compiled chunk (CasADi's code generator), for the
  case's sub-steps and for twice as many (``simulation.substeps``; the
  sub-steps shorter still, so rotated alike);
- the largest distance between the two back ends' ``xs``;
- the arm's frame map alone (its RK4 sub-steps folded over one frame, the
  function each back end calls once a frame), in CasADi's virtual machine as
  python-control's run calls it (plain sub-steps) and compiled as the
  compiled chunk's C (sub-steps with rotated stages,
  ``visctrl.sampled.rotated``), and the plain sub-steps compiled beside
  them, best of ``--repeats`` passes of 200 calls: what the sub-steps cost
  each back end, what the rotation saves, and what is left of the
  python-control run beside them (python-control's own work over the frames
  and the other blocks).

Run with ``python benchmarks/bench_sampled_compiled.py [--repeats N]``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
import warnings

import casadi as ca
import numpy as np
from _record import Row, report, sci

import visctrl as vc
from visctrl.backends import jit
from visctrl.loops import frame_substeps
from visctrl.run import batch
from visctrl.sampled.rotated import rotated_stages

LENGTHS = (0.3, 0.21)


def light_arm() -> vc.Scenario:
    """The paper's dynamic case at 60 Hz on 1 kg uniform links."""
    arm = {
        "masses": (1.0, 1.0),
        "com_lengths": tuple(v / 2 for v in LENGTHS),
        "inertias": tuple(v**2 / 12 for v in LENGTHS),
    }
    return vc.Scenario.paper("dynamic").replace(camera={"frame_rate": 60.0}, arm=arm)


def paper_arm() -> vc.Scenario:
    """The paper's dynamic case at 60 Hz."""
    return vc.Scenario.paper("dynamic").replace(camera={"frame_rate": 60.0})


def symbolic_chunk(sc: vc.Scenario, rotated: bool = True) -> ca.Function:
    """The compiled chunk of ``sc``'s loop before compiling, as the compiled back end builds it."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the sub-steps' warning, seen once
        if not rotated:
            return vc.compile(vc.build_loop(sc), jit=False)._chunk()
        with rotated_stages():
            return vc.compile(vc.build_loop(sc), jit=False)._chunk()


def source_bytes(sc: vc.Scenario) -> int:
    """Bytes of the C generated for the compiled chunk of ``sc``'s loop."""
    chunk = symbolic_chunk(sc)
    gen = ca.CodeGenerator("chunk.c", {"with_header": False})
    gen.add(chunk)
    return len(gen.dump())


def frame_map_s(sc: vc.Scenario, repeats: int) -> tuple[float, float, float, int]:
    """One call of the arm's frame map (s): virtual machine, compiled, compiled plain; frames."""
    vm = symbolic_chunk(sc, rotated=False).find_function("arm_frame")
    c = jit.compiled_function(symbolic_chunk(sc).find_function("arm_frame"), flags=jit.LOOP_FLAGS)
    c_plain = jit.compiled_function(vm, flags=jit.LOOP_FLAGS)
    x0 = np.concatenate([np.asarray(sc.arm.q0, dtype=float)] * 2 + [np.zeros(sc.arm.n + 1)])
    calls, kept = {}, []
    for name, fn in (("vm", vm), ("c", c), ("c_plain", c_plain)):
        held = np.full(fn.size1_in(1), 0.5)  # time, command, gains: any finite values
        arrays = [x0[: fn.size1_in(0)].copy(), held, np.zeros(fn.size1_out(0))]
        buf, trigger = fn.buffer()
        buf.set_arg(0, memoryview(arrays[0]))
        buf.set_arg(1, memoryview(arrays[1]))
        buf.set_res(0, memoryview(arrays[2]))
        calls[name] = trigger
        kept.append((buf, arrays))  # the buffers' arrays live while they are called
    # Interleaved, so that the three see the same machine.
    out = dict.fromkeys(calls, math.inf)
    for _ in range(repeats):
        for name, trigger in calls.items():
            took, _ = best(lambda trigger=trigger: [trigger() for _ in range(200)], 1)
            out[name] = min(out[name], took)
    frames = round(sc.simulation.duration * sc.camera.frame_rate)
    return out["vm"] / 200, out["c"] / 200, out["c_plain"] / 200, frames


def best(fn, repeats: int) -> tuple[float, object]:
    """The shortest of ``repeats`` timed calls of ``fn``, and the last result."""
    times, out = [], None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return min(times), out


def measure(name: str, sc: vc.Scenario, repeats: int) -> dict:
    """Every figure of one case, each back end timed in this process."""
    sub = frame_substeps(sc)
    batch._CACHE.clear()
    with warnings.catch_warnings(record=True) as said:
        warnings.simplefilter("always", RuntimeWarning)
        start = time.perf_counter()
        batch.compiled_for(sc).prepare()
        compile_s = time.perf_counter() - start
    for w in said:
        print(f"  warning: {w.message}")

    def reloaded():
        batch._CACHE.clear()
        return vc.simulate(sc, backend="compiled")

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the sub-steps' again, on each build
        vc.simulate(sc, backend="compiled")  # the first call's one-off costs (buffers)
        kept_s, comp = best(lambda: vc.simulate(sc, backend="compiled"), repeats)
        loaded_s, _ = best(reloaded, repeats)
        ctrl_s, ctrl = best(lambda: vc.simulate(sc), repeats)
    vm_s, c_s, plain_s, frames = frame_map_s(sc, repeats)
    gap = np.hypot(
        comp.signals["xs[0]"] - ctrl.signals["xs[0]"], comp.signals["xs[1]"] - ctrl.signals["xs[1]"]
    ).max()
    more = 2 * sub
    size = source_bytes(sc.replace(simulation={"substeps": sub}))
    size_more = source_bytes(sc.replace(simulation={"substeps": more}))
    out = {
        "name": name,
        "sub": sub,
        "more": more,
        "compile_s": compile_s,
        "kept_s": kept_s,
        "loaded_s": loaded_s,
        "ctrl_s": ctrl_s,
        "ratio": ctrl_s / kept_s,
        "ratio_loaded": ctrl_s / loaded_s,
        "size": size,
        "size_more": size_more,
        "gap": gap,
        "err_final": comp.metrics["err_final"],
        "vm_s": vm_s,
        "c_s": c_s,
        "plain_s": plain_s,
        "frames": frames,
    }
    print(
        f"{name}: {sub} RK4 sub-steps a frame, {len(comp.time)} frames\n"
        f"  compile into an empty cache: {compile_s:.2f} s (target < 20 s)\n"
        f"  compiled, cached: {kept_s * 1e3:.1f} ms (loop kept), {loaded_s * 1e3:.1f} ms "
        f"(built again, loaded from the disk cache)\n"
        f"  python-control: {ctrl_s * 1e3:.1f} ms; ratio {out['ratio']:.1f}x "
        f"({out['ratio_loaded']:.1f}x against the reloaded run) (target >= 10x)\n"
        f"  generated C: {size / 1e3:.1f} kB ({size_more / 1e3:.1f} kB at {more} sub-steps)\n"
        f"  largest |xs_compiled - xs_control|: {gap:.2e} px; "
        f"final error {out['err_final']:.3g} px\n"
        f"  the arm's frame map: {vm_s * 1e6:.0f} us in the virtual machine, {c_s * 1e6:.0f} us "
        f"compiled ({vm_s / c_s:.1f}x; {plain_s * 1e6:.0f} us with plain sub-steps, "
        f"{plain_s / c_s:.2f}x); over {frames} frames {vm_s * frames * 1e3:.0f} ms of "
        f"python-control's {ctrl_s * 1e3:.0f} ms"
    )
    return out


def row(m: dict, what: str) -> Row:
    return Row(
        f"{what}, 60 Hz, paper PD gains, 6 s ({m['sub']} RK4 sub-steps a frame): compiled back "
        "end (empty compile cache, then cached) against python-control",
        f"compile **{m['compile_s']:.2f} s**; a cached run **{m['kept_s'] * 1e3:.0f} ms** "
        f"({m['loaded_s'] * 1e3:.0f} ms built again and loaded from the cache) against "
        f"{m['ctrl_s'] * 1e3:.0f} ms: **{m['ratio']:.1f}×** ({m['ratio_loaded']:.1f}×); generated "
        f"C {m['size'] / 1e3:.0f} kB ({m['size_more'] / 1e3:.0f} kB at {m['more']} sub-steps); "
        f"`xs` agree to {sci(m['gap'])} px; the arm's frame map alone {m['vm_s'] * 1e6:.0f} µs "
        f"in the virtual machine against {m['c_s'] * 1e6:.0f} µs compiled "
        f"({m['vm_s'] / m['c_s']:.1f}×; {m['plain_s'] * 1e6:.0f} µs compiled with plain sub-steps, "
        f"{m['plain_s'] / m['c_s']:.2f}×), {m['vm_s'] * m['frames'] * 1e3:.0f} ms of "
        f"python-control's {m['ctrl_s'] * 1e3:.0f} ms",
        "compile < 20 s, ≥ 10×",
    )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    with tempfile.TemporaryDirectory(prefix="bench_sampled_compiled_") as tmp:
        os.environ["VISCTRL_CACHE_DIR"] = os.path.join(tmp, "jit")
        light = measure("dynamic arm, 1 kg uniform links", light_arm(), args.repeats)
        paper = measure("paper dynamic arm", paper_arm(), args.repeats)
    report(
        __file__,
        [row(light, "dynamic arm on 1 kg uniform links"), row(paper, "paper dynamic arm")],
    )


if __name__ == "__main__":
    main()
