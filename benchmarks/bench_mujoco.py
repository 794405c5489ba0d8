"""The MuJoCo back end: the paper's cases through a rendered camera, against visctrl's own.

What is measured
----------------
The paper's kinematic and dynamic cases (its arm, gains, prior and ``paper``
identifier form) on a MuJoCo arm seen by a 320 x 240 camera right above the
task (``camera.optical_axis = (-0.16, 0.21)`` m, ``camera.image_center =
(159.5, -119.5)`` px, ``docs/mujoco.md``), at 30, 60 and 120 Hz for 2 s,
closed through ``visctrl.realtime`` (``visctrl.simulate(s,
backend="mujoco")``):

- ``xi_hat`` against MuJoCo's own camera map: the worst relative error from
  0.1 s on and the error at 2 s (targets 1e-2 and 1e-3), and the image error
  ``|xs - xsd|`` at 2 s (target below 0.2 px);
- fed the marker's exact projection instead of the detection, the worst
  relative error of ``xi_hat`` from the first estimate on (target 1e-12);
- the image error at 1 s against ``visctrl.simulate`` of the same scenario
  with the detection's noise (``camera.noise_px`` its RMS per axis; target
  within 5 %);
- the detection's error against the exact projection (RMS per axis, worst);
- frames a second of the whole loop and of each part (rendering, finding
  the marker, visctrl's per-frame objects, MuJoCo's physics) over the paper's
  6 s at 60 Hz, with the OpenGL back end this machine has.

Run with ``python benchmarks/bench_mujoco.py``; ``benchmarks/run.py`` writes
its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import numpy as np
from _record import Row, report, sci

import visctrl as vc
from visctrl.mujoco import MujocoSpec, gl_backend
from visctrl.run.metrics import tracking_error, xi_error

VIEW = {"optical_axis": (-0.16, 0.21), "image_center": (159.5, -119.5)}
RATES = (30.0, 60.0, 120.0)
QUIET = MujocoSpec(video_frames=0)


def scenario(model: str, rate: float, duration: float):
    return vc.Scenario.paper(model).replace(
        camera={**VIEW, "frame_rate": rate}, simulation={"duration": duration}
    )


def at(r, t: float) -> int:
    return int(np.searchsorted(r.time, t - 1e-9))


def case(model: str, rate: float) -> dict:
    s = scenario(model, rate, 2.0)
    r = vc.simulate(s, backend="mujoco", mujoco=QUIET)
    xi = xi_error(r.signals, r.camera.xi)
    err = tracking_error(r.signals)
    sigma = r.metrics["mujoco"]["detection_rms_px"]
    own = vc.simulate(s.replace(camera={"noise_px": sigma}))
    own_err = tracking_error(own.signals)
    truth = vc.simulate(s, backend="mujoco", mujoco=QUIET.replace(measure="truth"))
    out = {
        "xi_from_0.1": float(xi[at(r, 0.1) :].max()),
        "xi_2": float(xi[-1]),
        "err_2": float(err[-1]),
        "err_1": float(err[at(r, 1.0)]),
        "own_err_1": float(own_err[at(own, 1.0)]),
        "truth_xi": float(xi_error(truth.signals, truth.camera.xi)[2:].max()),
        "sigma": sigma,
        "worst": r.metrics["mujoco"]["detection_max_px"],
    }
    out["vs_own"] = out["err_1"] / out["own_err_1"] - 1
    print(model, f"{rate:g} Hz", {k: f"{v:.3g}" for k, v in out.items()})
    return out


def speed(model: str) -> dict:
    r = vc.simulate(scenario(model, 60.0, 6.0), backend="mujoco", mujoco=QUIET)
    m = r.metrics["mujoco"]
    print(model, "fps", m["fps"], m["fps_parts"])
    return {"fps": m["fps"], **m["fps_parts"]}


def main() -> None:
    backend = gl_backend()
    rows = []
    models = ("kinematic", "dynamic")
    results = {model: {rate: case(model, rate) for rate in RATES} for model in models}
    for model, cases in results.items():
        text = "; ".join(
            f"{rate:g} Hz: from 0.1 s **{sci(c['xi_from_0.1'])}**, at 2 s **{sci(c['xi_2'])}**, "
            f"image error at 2 s **{c['err_2']:.2g} px**"
            for rate, c in cases.items()
        )
        rows.append(
            Row(
                f"MuJoCo back end, paper {model} case, 320×240 rendered camera ({backend}), "
                "marker found by its centroid: relative error of ξ̂ against MuJoCo's camera, "
                "image error |xs − xsd|",
                text,
                "ξ̂ ≤ 1e-2 from 0.1 s, ≤ 1e-3 at 2 s; image error < 0.2 px at 2 s",
            )
        )
    text = "; ".join(
        f"{model} {rate:g} Hz **{sci(c['truth_xi'])}**"
        for model, cases in results.items()
        for rate, c in cases.items()
    )
    rows.append(
        Row(
            "MuJoCo back end fed the marker's exact projection instead of the detection: "
            "worst relative error of ξ̂ from the first estimate on",
            text,
            "≤ 1e-12",
        )
    )
    text = "; ".join(
        f"{model} {rate:g} Hz {c['err_1']:.4g} px against {c['own_err_1']:.4g} px "
        f"(**{100 * c['vs_own']:+.2g} %**)"
        for model, cases in results.items()
        for rate, c in cases.items()
    )
    rows.append(
        Row(
            "image error at 1 s, MuJoCo back end against `visctrl simulate` of the same scenario "
            "with the detection's noise (`camera.noise_px` its RMS)",
            text,
            "within 5 %",
        )
    )
    found = [c for cases in results.values() for c in cases.values()]
    rms = np.sqrt(np.mean([c["sigma"] ** 2 for c in found]))
    worst = max(c["worst"] for c in found)
    rows.append(
        Row(
            "the marker's centroid in the 320×240 image (4× multisampled) against its exact "
            "projection, over the runs above",
            f"RMS per axis **{rms:.2g} px**, worst {worst:.2g} px",
            "about 0.1 px",
        )
    )
    for model in models:
        f = speed(model)
        rows.append(
            Row(
                f"MuJoCo back end, paper {model} case at 60 Hz for 6 s, 320×240, {backend}: "
                "frames a second of the whole loop and of each part",
                f"loop **{f['fps']:.0f} frames/s**; render {f['render']:.0f}, detect "
                f"{f['detect']:.0f}, visctrl {f['visctrl']:.0f}, physics {f['physics']:.0f} "
                "frames/s",
            )
        )
    report(__file__, rows)


if __name__ == "__main__":
    main()
