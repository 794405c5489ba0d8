"""What a real camera's frames ask of the per-frame identifier: the velocity it is given.

What is measured
----------------
An end point moving on a smooth path whose velocity changes within a frame
(a circle of 6 cm at 2.1 rad/s plus a slower drift, as an arm under a joint
PD moves), seen by a camera of ``xi = 400 e^{35° j}`` px/m (an upright
camera, ``xi ~ +f s / Z``), noise-free, at 60 Hz and 1 kHz for 2 s. The
estimate of ``xi`` at 2 s, relative to the true one, of ``LeastSquares`` and
of the ``paper`` form (``AlgebraicIdentifier``) given

- the end point's position with each frame (``update(t, xs,
  position=w)``): the mean velocity over each frame, with which the
  identifier is exact (target: rounding, 1e-12);
- the end point's instantaneous velocity at each frame (as encoders give
  it);
- the position read 1 ms and 5 ms after the frame was taken (a camera and
  encoders sampled apart).

Run with ``python benchmarks/bench_realtime_camera.py``;
``benchmarks/run.py`` writes its rows into ``docs/benchmarks.md``.
"""

from __future__ import annotations

import numpy as np
from _record import Row, report, sci

import visctrl

XI = 400 * np.exp(1j * np.radians(35))
BETA = 330 + 250j


def path(t):
    """The end point (m): its velocity turns within each frame."""
    return 0.3 + 0.25j + 0.06 * np.exp(2.1j * t) + 0.02 * np.exp(-5.3j * t + 0.4j) * t


def error(make, rate: float, *, offset: float = 0.0, instantaneous: bool = False) -> float:
    """The estimate's relative error at 2 s."""
    ident = make(delta=0.05, prior=300.0)
    h = 1e-7
    for t in np.arange(int(2 * rate)) / rate:
        frame = XI * path(t) + BETA
        if instantaneous:
            xi = ident.update(t, frame, (path(t + h) - path(t - h)) / (2 * h))
        else:
            xi = ident.update(t, frame, position=path(t + offset))
    return abs(xi - XI) / abs(XI)


def main() -> None:
    rows = []
    for name, make in (("LeastSquares", visctrl.LeastSquares),
                       ("paper form", visctrl.AlgebraicIdentifier)):  # fmt: skip
        cells = {}
        for rate in (60.0, 1000.0):
            cells[rate] = {
                "position": error(make, rate),
                "instantaneous": error(make, rate, instantaneous=True),
                "1 ms": error(make, rate, offset=1e-3),
                "5 ms": error(make, rate, offset=5e-3),
            }
            print(name, f"{rate:g} Hz", {k: f"{v:.2e}" for k, v in cells[rate].items()})
        text = "; ".join(
            f"{rate:g} Hz: position **{sci(c['position'])}**, instantaneous velocity "
            f"{sci(c['instantaneous'])}, position 1 ms late {sci(c['1 ms'])}, 5 ms late "
            f"{sci(c['5 ms'])}"
            for rate, c in cells.items()
        )
        rows.append(
            Row(
                f"the per-frame identifier's relative error of ξ̂ at 2 s ({name}), noise-free, "
                "an end point whose velocity turns within each frame, by what it is given",
                text,
                "position: ≤ 1e-12",
            )
        )
    report(__file__, rows)


if __name__ == "__main__":
    main()
