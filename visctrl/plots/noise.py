"""The noise study's figure: the estimators' RMS error against the Cramér–Rao bound."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..safedir import Folder
from .style import _figure, _legend, _positive, _save, _styles

__all__ = ["noise_figures", "plot_noise"]


def noise_figures(study) -> dict[str, Figure]:
    """The noise study's figure (``noise.png``): RMS relative error of ``xi_hat`` against time.

    ``study`` is a :class:`visctrl.studies.NoiseStudy`.  One curve per estimator
    and the Cramér–Rao bound, on log axes of the time after ``t0``; the
    table's horizons are marked.

    Parameters
    ----------
    study : NoiseStudy
        The study (:func:`visctrl.studies.noise.noise_study`), complete or
        interrupted (the title says so).

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``{"noise.png": figure}``.

    Examples
    --------
    >>> from visctrl import Scenario
    >>> from visctrl.studies.noise import noise_study
    >>> s = Scenario.paper().replace(camera={"frame_rate": 1000.0})
    >>> st = noise_study(s, runs=2, horizons=[0.01], estimators=["least-squares"])
    >>> list(noise_figures(st))
    ['noise.png']
    """
    sc = study.scenario
    after = study.time - study.t0
    k = after > 0
    fig = _figure(9.5, 5.2)
    ax = fig.subplots()
    finite = k & np.isfinite(study.bound)
    # A wide band under the curves: one that sits on the bound still shows.
    ax.loglog(
        after[finite], study.bound[finite], color="0.6", lw=7, alpha=0.55, solid_capstyle="butt",
        label="Cramér–Rao bound",
    )  # fmt: skip
    styles = _styles(len(study.estimators))
    for name, st in zip(study.estimators, styles, strict=True):
        ax.loglog(after[k], _positive(study.rms[name][k]), label=name, **st)
    for h in study.horizons:
        ax.axvline(h, color="0.5", lw=0.8, ls=":", zorder=0)
    ax.set_xlabel("time after $t_0$ (s)")
    ax.set_ylabel("RMS of $|\\hat\\xi - \\xi|\\,/\\,|\\xi|$")
    ax.grid(True, which="major", alpha=0.3)
    _legend(ax)
    runs = f"{study.runs} runs" + ("" if study.complete else " (interrupted)")
    text = (
        f"Estimators under pixel noise: σ = {study.sigma:g} px per axis, "
        f"{sc.camera.frame_rate:g} Hz, {runs}; dotted: the table's horizons"
    )
    fig.suptitle(f"{text}\nopen loop on the frames of the noise-free loop: {sc.describe()}",
                 fontsize="medium")  # fmt: skip
    return {"noise.png": fig}


def plot_noise(study, out: str | Path | Folder) -> list[Path]:
    """Write the figure of :func:`noise_figures` to the folder ``out``; return its path.

    Parameters
    ----------
    study : NoiseStudy
        As :func:`noise_figures` takes it.
    out : str, path-like or Folder
        The folder the figures go in (made if missing), or an open
        :class:`~visctrl.safedir.Folder`; a file of the same name is replaced.

    Returns
    -------
    list of pathlib.Path
        The file written (``noise.png``).
    """
    return _save(noise_figures(study), out)
