"""The overlaid figures of a comparison of laws and estimators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..model.kinematics import KinematicsFunctions
from ..run.metrics import tracking_error, xi_error
from ..safedir import Folder
from .runs import paper_figure
from .style import (
    _desired,
    _exact,
    _figure,
    _legend,
    _mark_switch,
    _positive,
    _save,
    _styles,
    _time_axes,
    _zoom_end,
)

__all__ = ["comparison_figures", "plot_comparison"]


def _label(combo, result, text: str | None = None) -> str:
    """A comparison run's legend entry; one that stopped early says when."""
    text = combo.label if text is None else text
    end = result.scenario.simulation.duration
    if result.time.size and result.time[-1] < end * (1 - 1e-9):
        text += f" (failed at {result.time[-1]:.2g} s)"
    return text


def _ours(runs, name: str) -> str:
    """`` (<label>: cf. paper Fig. N)`` when one of ``runs`` is the paper's case for ``name``."""
    for combo, r in runs:
        fig = paper_figure(name, r.scenario)
        if fig:
            return f" ({combo.label}: cf. paper {fig})"
    return ""


def comparison_figures(runs) -> dict[str, Figure]:
    """The overlaid figures of a comparison, by file name.

    ``runs`` holds ``(combination, result)`` pairs (:func:`visctrl.studies.combinations`);
    a failed run is drawn up to where it stopped, one without output is left out.
    ``comparison_response.png``: the tracking error and the command (or torque)
    norm; ``comparison_screen_tracking.png``, ``comparison_task_tracking.png``: the
    paths; ``comparison_identification.png``: the estimators' relative errors.

    Parameters
    ----------
    runs : sequence of (Combination, Result or None)
        Each law (and estimator) combination with its run; the first run
        drawn gives the scenario the titles and the desired paths are of.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        The figures by file name; empty when no run has output.

    Examples
    --------
    >>> from visctrl import Scenario, simulate
    >>> from visctrl.studies.compare import combinations
    >>> combo = combinations(Scenario.paper().replace(simulation={"duration": 0.05}))[0]
    >>> figs = comparison_figures([(combo, simulate(combo.scenario))])
    >>> sorted(figs)  # doctest: +NORMALIZE_WHITESPACE
    ['comparison_identification.png', 'comparison_response.png',
     'comparison_screen_tracking.png', 'comparison_task_tracking.png']
    """
    runs = [(c, r) for c, r in runs if r is not None and r.time.size > 1]
    if not runs:
        return {}
    figs = {}
    ref = runs[0][1]
    sc = ref.scenario
    dynamic = sc.robot.model == "dynamic"
    styles = _styles(len(runs), [c.estimator is None for c, _ in runs])
    where = f"{sc.robot.model} arm{', joint PD' if dynamic else ''}, {sc.camera.describe_angle()}"

    fig = _figure(9.5, 7)
    ax = fig.subplots(2, 1, sharex=True)
    for (combo, r), st in zip(runs, styles, strict=True):
        ax[0].semilogy(r.time, _positive(tracking_error(r.signals)), label=_label(combo, r), **st)
        if dynamic:
            tau = np.sqrt(sum(v**2 for k, v in r.signals.items() if k.startswith("tau[")))
            ax[1].semilogy(r.time, _positive(tau), **st)
        elif "u[0]" in r.signals:
            ax[1].plot(r.time, np.hypot(r.signals["u[0]"], r.signals["u[1]"]), **st)
    ax[0].set_ylabel("$|x_s - x_{sd}|$ (px)")
    ax[1].set_ylabel("$|\\tau|$ (N m)" if dynamic else "$|u|$ (m/s)")
    ax[1].set_xlabel("t (s)")
    _legend(ax[0])
    for a in ax:
        a.grid(True, which="major", alpha=0.3)
    ours = _ours(runs, "dynamic_response.png") if dynamic else ""
    fig.suptitle(f"Response of each law{ours}\n{where}", fontsize="medium")
    figs["comparison_response.png"] = fig

    kin = KinematicsFunctions(sc.arm.link_lengths)
    n = sc.arm.n
    planes = {
        "comparison_screen_tracking.png": (
            (ref.signals["xsd[0]"], ref.signals["xsd[1]"]),
            lambda r: (r.signals["xs[0]"], r.signals["xs[1]"]),
            ("$x_{s1}$ (px)", "$x_{s2}$ (px)", "Tracking in screen coordinates"),
            "screen_tracking.png",
        ),
        "comparison_task_tracking.png": (
            sc.task_path(ref.time),
            lambda r: kin.positions(np.vstack([r.signals[f"q[{i}]"] for i in range(n)])),
            ("$x_{r1}$ (m)", "$x_{r2}$ (m)", "Tracking in task coordinates"),
            "task_tracking.png",
        ),
    }
    for name, (desired, actual, (xl, yl, title), single) in planes.items():
        fig = _figure(9, 6.2)
        ax = fig.subplots()
        _desired(ax, desired, ls=(0, (4, 3)), lw=1.2, zorder=5)
        for (combo, r), st in zip(runs, styles, strict=True):
            x, y = actual(r)
            ax.plot(x, y, label=_label(combo, r), **st)
        x0, y0 = actual(ref)
        ax.plot(x0[0], y0[0], "o", color="0.2", label="start", zorder=6)
        ax.set(xlabel=xl, ylabel=yl)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        _legend(ax)
        fig.suptitle(f"{title}{_ours(runs, single)}\n{where}", fontsize="medium")
        figs[name] = fig

    estimating = [(c, r) for c, r in runs if c.estimator is not None]
    laws = list(dict.fromkeys(c.law for c, _ in estimating))
    fig = _figure(9.5, 4.8)
    grid, scales = _time_axes(fig, 1, ref.time, _zoom_end(sc, ref.time))
    st_of = {c.label: st for (c, _), st in zip(runs, styles, strict=True)}
    for c, scale in enumerate(scales):
        ax = grid[0][c]
        for combo, r in estimating:
            rel = _positive(xi_error(r.signals, r.scenario.camera.xi_at(r.time)))
            label = _label(combo, r, combo.estimator if len(laws) == 1 else combo.label)
            st = {**st_of[combo.label], "lw": 1.0}  # thin: the floor of rounding is dense
            ax.semilogy(r.time * scale, rel, label=label, **st)
        ax.grid(True, which="major", alpha=0.3)
    grid[0][0].set_ylabel("$|\\hat\\xi - \\xi|\\,/\\,|\\xi|$")
    exact = any(_exact(c.estimator) for c, _ in estimating)
    handles = _mark_switch([(grid[0][0], scales[0])], sc, exact)
    h, lab = grid[0][-1].get_legend_handles_labels()
    if h or handles:
        grid[0][-1].legend(
            h + handles,
            lab + [x.get_label() for x in handles],
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize="small",
        )
    loop = f" ({laws[0]} loop)" if len(laws) == 1 else ""
    fig.suptitle(f"Identification error of each estimator{loop}\n{where}", fontsize="medium")
    figs["comparison_identification.png"] = fig
    return figs


def plot_comparison(runs, out: str | Path | Folder) -> list[Path]:
    """Write the figures of :func:`comparison_figures` to the folder ``out``; return their paths.

    Parameters
    ----------
    runs : sequence of (Combination, Result or None)
        As :func:`comparison_figures` takes them.
    out : str, path-like or Folder
        The folder the figures go in (made if missing), or an open
        :class:`~visctrl.safedir.Folder`; a file of the same name is replaced.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    return _save(comparison_figures(runs), out)
