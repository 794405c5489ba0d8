"""Figures of a run, a comparison and a sweep.

The figures are drawn with matplotlib's object API (:class:`matplotlib.figure.Figure`,
never pyplot): building and saving them selects no backend and opens no window, so
they save headless and leave a user's (a notebook's) backend as it was.  The
``*_figures`` functions return the figures by file name, to show or to change; the
``plot_*`` functions write them as PNG files.  A figure whose content matches one of
the paper's §5 figures (:data:`FIGURES`, :func:`paper_figure`) says so in its title.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ..model.kinematics import KinematicsFunctions
from ..registry.entries import get_estimator, get_law
from ..result import Result, peaked_axis
from ..run.metrics import tracking_error, xi_error
from ..safedir import Folder, as_folder
from ..scenario.spec import Scenario

__all__ = [
    "FIGURES",
    "comparison_figures",
    "paper_figure",
    "noise_figures",
    "plot_comparison",
    "plot_noise",
    "plot_run",
    "plot_sweep",
    "run_figures",
    "screen_velocity_error",
    "sweep_figures",
    "plot_tune",
    "tune_figures",
]

#: File name of a run's figure -> (the paper figure it matches, or ``None``; caption).
#: Figs. 2 and 3 show the kinematic arm, Figs. 5, 7 and 9 the dynamic arm under the
#: joint PD, all with the paper's controller (:func:`paper_figure`).
FIGURES = {
    "tracking_errors.png": ("Fig. 2", "position and velocity tracking errors in the image"),
    "control_inputs.png": ("Fig. 3", "Cartesian velocity command u"),
    "dynamic_response.png": ("Fig. 5", "joint PD response: joint errors and torques"),
    "screen_tracking.png": ("Fig. 7", "tracking in screen coordinates"),
    "task_tracking.png": ("Fig. 9", "tracking in task coordinates"),
    "xi_identification.png": (None, "identified xi against the truth (the identifier of §4)"),
}

#: The arm model each paper figure shows.
_PAPER_MODEL = {
    "Fig. 2": "kinematic",
    "Fig. 3": "kinematic",
    "Fig. 5": "dynamic",
    "Fig. 7": "dynamic",
    "Fig. 9": "dynamic",
}

_DPI = 110
_FLOOR = 1e-16  # a zero drawn on a log axis
_ZOOM = 0.02  # s: the identification's zoomed window, at least


def paper_figure(name: str, scenario: Scenario) -> str | None:
    """The paper figure that a run's figure ``name`` matches, if any.

    The paper's §5 figures show its controller (law ``algebraic-pi`` on the
    ``paper`` identifier) drawing a circle: Figs. 2 and 3 on the kinematic arm,
    Figs. 5, 7 and 9 on the dynamic arm under the joint PD.  The same figures of
    other runs match none.

    Parameters
    ----------
    name : str
        A file name of :data:`FIGURES`.
    scenario : Scenario
        The scenario that was run.

    Returns
    -------
    str or None
        ``'Fig. 2'``, ..., or ``None``.

    Examples
    --------
    >>> paper_figure("tracking_errors.png", Scenario.paper())
    'Fig. 2'
    >>> paper_figure("screen_tracking.png", Scenario.paper("dynamic"))
    'Fig. 7'
    >>> paper_figure("screen_tracking.png", Scenario.paper()) is None
    True
    """
    if name not in FIGURES:
        raise ValueError(f"name: expected one of {', '.join(FIGURES)}, got {name!r}")
    if not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a Scenario, got {type(scenario).__name__}")
    fig = FIGURES[name][0]
    if fig is None:
        return None
    ours = (
        scenario.controller.law == "algebraic-pi"
        and scenario.identifier.form == "paper"
        and scenario.reference.shape == "circle"
        and not scenario.camera.sampled  # the paper's camera is continuous and fixed
        and not scenario.camera.jump
    )
    return fig if ours and scenario.robot.model == _PAPER_MODEL[fig] else None


def screen_velocity_error(result: Result) -> np.ndarray:
    """``dxs/dt - dxsd`` (px/s), with ``dxs/dt = xi vel`` from the true camera."""
    s = result.signals
    xi = result.scenario.camera.xi_at(result.time)
    dz = xi * (s["vel[0]"] + 1j * s["vel[1]"])
    return np.vstack([dz.real - s["dxsd[0]"], dz.imag - s["dxsd[1]"]])


# ----------------------------------------------------------------------------- helpers
def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _save(figures: Mapping[str, Figure], out) -> list[Path]:
    # Into files the result folder opened: never through a link (visctrl.safedir).
    folder = as_folder(out)
    paths = []
    for name, fig in figures.items():
        with folder.open(name, "wb") as fh:
            fig.savefig(fh, format=Path(name).suffix[1:], dpi=_DPI)
        paths.append(folder.path / name)
    return paths


def _uses_estimate(law: str) -> bool:

    try:
        return get_law(law).uses_estimate
    except (KeyError, ValueError):
        return True


def _exact(form: str) -> bool:

    try:
        return get_estimator(form).exact
    except (KeyError, ValueError):
        return False


def _finite_peak(values) -> float:
    """The largest finite ``|value|`` (0 if none): a run that blew up still bounds an axis."""
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


def _label(combo, result, text: str | None = None) -> str:
    """A comparison run's legend entry; one that stopped early says when."""
    text = combo.label if text is None else text
    end = result.scenario.simulation.duration
    if result.time.size and result.time[-1] < end * (1 - 1e-9):
        text += f" (failed at {result.time[-1]:.2g} s)"
    return text


def _suptitle(fig: Figure, text: str, scenario: Scenario | None, name: str | None = None):
    paper = paper_figure(name, scenario) if name and scenario is not None else None
    if paper:
        text += f" (cf. paper {paper})"
    if scenario is not None:
        text += "\n" + scenario.describe()
    fig.suptitle(text, fontsize="medium")


def _legend(ax, **kw):
    """A legend beside the axes, where it hides no data."""
    return ax.legend(
        loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small", **kw
    )


def _positive(y, floor: float = _FLOOR) -> np.ndarray:
    """``y`` for a log axis: zeros (and values below ``floor``) drawn at ``floor``."""
    return np.maximum(np.asarray(y, dtype=float), floor)


def _limits(ax, *values, margin: float = 0.08):
    """Linear y limits covering ``values`` with margins (a constant gets some too)."""
    v = np.concatenate([np.ravel(np.asarray(x, dtype=float)) for x in values])
    v = v[np.isfinite(v)]
    if not v.size:
        return
    lo, hi = float(v.min()), float(v.max())
    pad = margin * (hi - lo) if hi > lo else max(0.05 * abs(hi), 1e-12)
    ax.set_ylim(lo - pad, hi + pad)


def _styles(n: int, dashed: Sequence[bool] | None = None) -> list[dict]:
    """Line styles that stay distinguishable where curves coincide.

    Each curve its colour, the first drawn widest so a curve under a later one
    still shows at its edges; ``dashed[k]`` draws curve ``k`` dashed.
    """
    dashed = dashed or [False] * n
    return [
        dict(
            color=f"C{k % 10}",
            ls=(0, (5, 2)) if dashed[k] else "-",
            lw=1.1 + 1.8 * (n - 1 - k) / max(n - 1, 1),
        )
        for k in range(n)
    ]


def _time_axes(fig: Figure, rows: int, t: np.ndarray, t_zoom: float):
    """Axes in ``rows`` rows: a column zoomed on ``[t[0], t_zoom]`` (in ms) beside the whole run.

    Returns ``(axes, scales)``: ``axes[row][col]`` and each column's time scale
    (1e3 for the zoomed one, in ms).  When the run is not much longer than the
    zoom, one column of the whole run.
    """
    span = t_zoom - float(t[0])
    zoom = float(t[-1]) > 2.5 * span
    if not zoom:
        grid = fig.subplots(rows, 1, squeeze=False, sharex=True)
        grid[-1][0].set_xlabel("t (s)")
        return grid, [1.0]
    grid = fig.subplots(rows, 2, squeeze=False, sharey="row", width_ratios=[1, 2.2])
    for row in grid[1:]:
        row[0].sharex(grid[0][0])
        row[1].sharex(grid[0][1])
    grid[0][0].set_xlim((t[0] - 0.03 * span) * 1e3, t_zoom * 1e3)
    for c, unit in enumerate(("ms", "s")):
        grid[-1][c].set_xlabel(f"t ({unit})")
        for row in grid[:-1]:
            row[c].tick_params(labelbottom=False)
    grid[0][0].set_title(f"first {span * 1e3:.3g} ms", fontsize="small")
    grid[0][1].set_title("whole run", fontsize="small")
    fig.get_layout_engine().set(wspace=0.06)
    return grid, [1e3, 1.0]


def _zoom_end(scenario: Scenario, t: np.ndarray) -> float:
    spec = scenario.identifier
    return min(float(t[-1]), spec.t0 + max(_ZOOM, 5 * spec.delta))


def _mark_switch(axes_cols, scenario: Scenario, exact: bool):
    """Dotted lines at ``t0`` (if after the start) and, for an exact estimator, ``t0 + delta``."""
    spec = scenario.identifier
    marks = []
    if spec.t0 > 0:
        marks.append((spec.t0, "0.6", f"$t_0$ = {spec.t0 * 1e3:g} ms"))
    if exact:
        marks.append(
            (spec.t0 + spec.delta, "k", f"$t_0 + \\delta$ = {(spec.t0 + spec.delta) * 1e3:g} ms")
        )
    handles = []
    for when, color, label in marks:
        for ax, scale in axes_cols:
            ax.axvline(when * scale, color=color, ls=":", lw=1.2)
        handles.append(Line2D([], [], color=color, ls=":", lw=1.2, label=label))
    return handles


def _alpha_theta_deg(re, im) -> tuple[np.ndarray, np.ndarray]:
    """``alpha = -|xi|`` and ``theta = atan2(-xi2, -xi1)`` (deg, unwrapped), elementwise."""
    alpha = -np.hypot(re, im)
    theta = np.degrees(np.unwrap(np.arctan2(-np.asarray(im), -np.asarray(re))))
    return alpha, theta


# ----------------------------------------------------------------------------- one run
def _tracking_errors(r: Result, name: str) -> Figure:
    s, t = r.signals, r.time
    dv = screen_velocity_error(r)
    fig = _figure(8, 7.5)
    ax = fig.subplots(3, 1, sharex=True)
    for i in range(2):
        ax[0].plot(t, s[f"xs[{i}]"] - s[f"xsd[{i}]"], label=f"$\\Delta x_{{s{i + 1}}}$")
        ax[1].plot(t, dv[i], label=f"$\\Delta \\dot x_{{s{i + 1}}}$")
    ax[0].set_ylabel("position error (px)")
    ax[1].set_ylabel("velocity error (px/s)")
    ax[2].semilogy(t, _positive(tracking_error(s)), color="k", lw=1.2, label="$|\\Delta x_s|$")
    ax[2].set_ylabel("$|\\Delta x_s|$ (px)")
    ax[2].set_xlabel("t (s)")
    for a in ax:
        _legend(a)
        a.grid(True, which="major", alpha=0.3)
    _suptitle(fig, "Tracking errors in the image", r.scenario, name)
    return fig


def _control_inputs(r: Result, name: str) -> Figure:
    fig = _figure(8, 3.8)
    ax = fig.subplots()
    for i in range(2):
        ax.plot(r.time, r.signals[f"u[{i}]"], label=f"$u_{i + 1}$")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("u (m/s)")
    _legend(ax)
    ax.grid(True, alpha=0.3)
    _suptitle(fig, "Control inputs: the Cartesian velocity command", r.scenario, name)
    return fig


def _dynamic_response(r: Result, name: str) -> Figure:
    n = r.scenario.arm.n
    t = r.time
    fig = _figure(8, 7.5)
    ax = fig.subplots(3, 1, sharex=True)
    pd = "joint_pd_qd[0]" in r.states
    taus = []
    for i in range(n):
        if pd:
            y = r.states[f"joint_pd_qd[{i}]"] - r.signals[f"q[{i}]"]
            label = f"$q_{{d{i + 1}}} - q_{i + 1}$"
        else:
            y, label = r.signals[f"dq[{i}]"], f"$\\dot q_{i + 1}$"
        ax[0].plot(t, y, label=label)
        taus.append(r.signals[f"tau[{i}]"])
        ax[1].plot(t, taus[-1], label=f"$\\tau_{i + 1}$")
    ax[1].set_ylabel(peaked_axis(ax[1], "torque (N m)", np.concatenate(taus)))
    ax[2].semilogy(
        t, _positive(tracking_error(r.signals)), color="k", lw=1.2, label="$|\\Delta x_s|$"
    )
    ax[0].set_ylabel("joint error (rad)" if pd else "joint velocity (rad/s)")
    ax[2].set_ylabel("$|\\Delta x_s|$ (px)")
    ax[2].set_xlabel("t (s)")
    for a in ax:
        _legend(a)
        a.grid(True, alpha=0.3)
    _suptitle(fig, "Dynamic response under the joint PD", r.scenario, name)
    return fig


def _desired(ax, desired, **line) -> None:
    """The desired path, or a cross where it is a point (a line of no length shows nothing)."""
    x, y = np.asarray(desired[0], dtype=float), np.asarray(desired[1], dtype=float)
    if np.ptp(x) + np.ptp(y) <= 1e-9 * (1.0 + np.abs(x).max() + np.abs(y).max()):
        ax.plot(x[:1], y[:1], "x", color="k", ms=10, mew=2, label="desired", zorder=7)
    else:
        ax.plot(x, y, color="k", label="desired", **line)


def _plane(desired, actual, *, labels, unit, base=False) -> tuple[Figure, object]:
    fig = _figure(7.2, 5.8)
    ax = fig.subplots()
    _desired(ax, desired, ls="--", lw=1.5)
    ax.plot(actual[0], actual[1], color="C0", lw=1.5, label="end point")
    ax.plot(actual[0][0], actual[1][0], "o", color="C1", label="start")
    ax.plot(actual[0][-1], actual[1][-1], "s", color="C0", mfc="none", label="end")
    if base:
        ax.plot(0, 0, "k^", label="arm base")
    ax.set_xlabel(f"{labels[0]} ({unit})")
    ax.set_ylabel(f"{labels[1]} ({unit})")
    ax.set_aspect("equal", adjustable="datalim")
    _legend(ax)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _screen_tracking(r: Result, name: str) -> Figure:
    s = r.signals
    fig, _ = _plane(
        (s["xsd[0]"], s["xsd[1]"]),
        (s["xs[0]"], s["xs[1]"]),
        labels=("$x_{s1}$", "$x_{s2}$"),
        unit="px",
    )
    _suptitle(fig, "Tracking in screen coordinates", r.scenario, name)
    return fig


def _task_tracking(r: Result, name: str) -> Figure:
    n = r.scenario.arm.n
    q = np.vstack([r.signals[f"q[{i}]"] for i in range(n)])
    p = KinematicsFunctions(r.scenario.arm.link_lengths).positions(q)
    fig, _ = _plane(
        r.scenario.task_path(r.time),
        p,
        labels=("$x_{r1}$", "$x_{r2}$"),
        unit="m",
        base=True,
    )
    _suptitle(fig, "Tracking in task coordinates", r.scenario, name)
    return fig


def _xi_identification(r: Result, name: str) -> Figure:
    s, t, sc = r.signals, r.time, r.scenario
    xi = sc.camera.xi_at(t)  # the truth, which a camera jump changes
    a_hat, th_hat = _alpha_theta_deg(s["xi[0]"], s["xi[1]"])
    a_true, th_true = _alpha_theta_deg(xi.real, xi.imag)
    th_true = th_true + 360.0 * np.round((th_hat[-1] - th_true[-1]) / 360.0)
    rel = _positive(xi_error(s, xi))
    exact = _exact(sc.identifier.form)

    fig = _figure(9, 7.5)
    grid, scales = _time_axes(fig, 3, t, _zoom_end(sc, t))
    rows = [
        (a_hat, a_true, "$\\hat\\alpha$ (px/m)", "$\\hat\\alpha$", "$\\alpha$"),
        (th_hat, th_true, "$\\hat\\theta$ (deg)", "$\\hat\\theta$", "$\\theta$"),
    ]
    for c, scale in enumerate(scales):
        marker = dict(marker=".", ms=4) if scale != 1.0 else {}
        for i, (est, true, ylabel, _, _) in enumerate(rows):
            ax = grid[i][c]
            ax.plot(t * scale, est, color="C0", lw=1.4, **marker)
            ax.plot(t * scale, true, color="k", ls="--", lw=1)
            _limits(ax, est, np.unique(true))
            if c == 0:
                ax.set_ylabel(ylabel)
        ax = grid[2][c]
        ax.semilogy(t * scale, rel, color="C3", lw=1.4, **marker)
        if c == 0:
            ax.set_ylabel("$|\\hat\\xi - \\xi|\\,/\\,|\\xi|$")
        for row in grid:
            row[c].grid(True, alpha=0.3)
    lo, hi = float(rel.min()), float(rel.max())
    grid[2][0].set_ylim(lo / 5, hi * 5 if hi > lo else lo * 10)
    pairs = [(grid[i][0], scales[0]) for i in range(3)]
    handles = [
        Line2D([], [], color="C0", lw=1.4, label="estimate ($\\hat\\alpha$, $\\hat\\theta$)"),
        Line2D([], [], color="k", ls="--", lw=1, label="truth ($\\alpha$, $\\theta$)"),
        Line2D([], [], color="C3", lw=1.4, label="relative error"),
        *_mark_switch(pairs, sc, exact),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=len(handles), fontsize="small")
    text = "Identification of $\\xi = \\alpha\\, e^{j\\theta}$"
    if exact:
        text += ": the prior until $t_0 + \\delta$, then the estimate"
    _suptitle(fig, text, sc, name)
    return fig


def run_figures(result: Result) -> dict[str, Figure]:
    """The figures of a run, by file name (those of :data:`FIGURES` that apply).

    ``control_inputs.png`` needs the command ``u`` and ``dynamic_response.png``
    the dynamic arm.  The figures are not managed by pyplot: save them with
    ``fig.savefig``, or show one in a notebook by leaving it as a cell's value.

    Examples
    --------
    >>> from visctrl import Scenario, simulate
    >>> r = simulate(Scenario.paper().replace(simulation={"duration": 0.05}))
    >>> figs = run_figures(r)
    >>> sorted(figs)  # doctest: +NORMALIZE_WHITESPACE
    ['control_inputs.png', 'screen_tracking.png', 'task_tracking.png',
     'tracking_errors.png', 'xi_identification.png']
    >>> figs["tracking_errors.png"].get_suptitle().splitlines()[0]
    'Tracking errors in the image (cf. paper Fig. 2)'
    """
    if not isinstance(result, Result):
        raise TypeError(f"result: expected a Result, got {type(result).__name__}")
    if result.scenario is None:
        raise ValueError("result: needs its scenario (result.scenario is None)")
    if result.time.size < 2:
        raise ValueError("result: needs at least two output times")
    makers = {
        "tracking_errors.png": _tracking_errors,
        "screen_tracking.png": _screen_tracking,
        "task_tracking.png": _task_tracking,
        "xi_identification.png": _xi_identification,
    }
    if "u[0]" in result.signals:
        makers["control_inputs.png"] = _control_inputs
    if result.scenario.robot.model == "dynamic":
        makers["dynamic_response.png"] = _dynamic_response
    return {name: make(result, name) for name, make in makers.items()}


def plot_run(result: Result, out: str | Path | Folder) -> list[Path]:
    """Write the figures of :func:`run_figures` to the folder ``out``; return their paths."""
    return _save(run_figures(result), out)


# ----------------------------------------------------------------------------- sweep
def _sweep_columns(data) -> dict[str, tuple[np.ndarray | None, np.ndarray]]:
    """``{law: (theta_deg or None, err_final)}`` from rows or from per-law columns.

    NaN (or ``None``) as ``err_final``: the run gave no final error (it failed);
    NaN as ``theta_deg``: the run did not take place (an interrupted sweep).
    """

    def floats(values):
        return np.array([np.nan if v is None else v for v in values], dtype=float)

    out = {}
    if isinstance(data, Mapping):
        for law in sorted(data):
            cols = data[law]
            err = floats(np.ravel(cols["err_final"]))
            theta = cols.get("theta_deg")
            if theta is not None:
                theta = floats(np.ravel(theta))
                if theta.shape != err.shape:
                    raise ValueError(f"data[{law!r}]: theta_deg and err_final differ in length")
                ran = np.isfinite(theta)
                theta, err = theta[ran], err[ran]
            out[law] = (theta, err)
        return out
    for law in sorted({r["law"] for r in data}):
        rs = [r for r in data if r["law"] == law]
        err = floats(r["err_final"] for r in rs)
        theta = None
        if any(r.get("theta_deg") is not None for r in rs):
            theta = floats(r.get("theta_deg") for r in rs)
            ran = np.isfinite(theta)
            theta, err = theta[ran], err[ran]
        out[law] = (theta, err)
    return out


def sweep_figures(data, *, tol: float | None = None, joined: bool = True) -> dict[str, Figure]:
    """The figures of a sweep, by file name.

    ``final_error_vs_theta.png`` (when the sweep varies ``theta_deg``): the final
    error against the camera angle per law, failed runs marked at the top;
    ``final_error_histogram.png``: the runs per bin of final error, per law, on
    common logarithmic bins, failed runs counted in the title.

    Parameters
    ----------
    data : sequence of dict, or dict
        The rows of ``runs.csv`` (``law``, ``err_final``: NaN or ``None`` for a
        failed run, and ``theta_deg`` for the first figure), or by law the
        columns ``{"err_final": array, "theta_deg": array or None}`` (a NaN
        ``theta_deg``: a run that did not take place).
    tol : float, optional
        The convergence tolerance (px), drawn as a line.
    joined : bool
        Join each law's runs by a line across the camera angle (a sweep of
        the angle alone); false: points only, for runs that differ in more
        than the angle (a random sweep).

    Examples
    --------
    >>> rows = [{"law": "algebraic-pi", "theta_deg": th, "err_final": e}
    ...         for th, e in [(0.0, 1e-10), (90.0, 2e-10), (180.0, float("nan"))]]
    >>> figs = sweep_figures(rows, tol=1e-3)
    >>> sorted(figs)
    ['final_error_histogram.png', 'final_error_vs_theta.png']
    >>> cols = {"algebraic-pi": {"theta_deg": None, "err_final": np.array([1e-10, 2e-10])}}
    >>> list(sweep_figures(cols))
    ['final_error_histogram.png']
    """
    columns = _sweep_columns(data)
    if not any(err.size for _, err in columns.values()):
        raise ValueError("data: no runs")
    laws = list(columns)
    styles = dict(zip(laws, _styles(len(laws)), strict=True))
    figs = {}

    if any(theta is not None and theta.size for theta, _ in columns.values()):
        fig = _figure(9, 4.8)
        ax = fig.subplots()
        failed_any = False
        for k, law in enumerate(laws):
            theta, err = columns[law]
            if theta is None or not theta.size:
                continue
            order = np.argsort(theta, kind="stable")
            th, err = theta[order], err[order]
            st = styles[law]
            marker = dict(marker="o", ms=3) if th.size <= 200 else dict(marker=".", ms=2)
            ok = np.isfinite(err)
            # Failed runs break the line rather than join their neighbours.
            y = np.where(ok, _positive(np.where(ok, err, 1.0)), np.nan)
            # Runs that differ in more than the angle, or very many, are a
            # cloud of points: a line between them would draw a trend that is not there.
            many = th.size > 2000
            ls = "none" if many or not joined else st["ls"]
            ax.semilogy(
                th, y, color=st["color"], ls=ls, lw=1.2, label=law, rasterized=many, **marker
            )
            if (~ok).any():
                failed_any = True
                # In axes height, so a failure reads as no value rather than as a large one.
                y = np.full((~ok).sum(), 0.96 - 0.045 * k)
                ax.plot(
                    th[~ok], y, "x", color=st["color"], ms=7, transform=ax.get_xaxis_transform()
                )
        if tol is not None:
            ax.axhline(tol, color="k", ls=":", lw=1, label=f"tolerance {tol:g} px")
        handles, labels = ax.get_legend_handles_labels()
        if failed_any:
            handles.append(Line2D([], [], color="0.3", marker="x", ls="", ms=7))
            labels.append("run failed")
        ax.legend(
            handles,
            labels,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            borderaxespad=0.0,
            fontsize="small",
        )
        ax.set_xlabel("camera angle θ (deg)")
        ax.set_ylabel("final tracking error (px)")
        ax.grid(True, which="major", alpha=0.3)
        ax.margins(y=0.15)
        text = "Final tracking error against the camera angle"
        if failed_any:
            text += "\n× : the run failed (no final error; drawn at the top)"
        fig.suptitle(text, fontsize="medium")
        figs["final_error_vs_theta.png"] = fig

    fig = _figure(8.5, 4.5)
    ax = fig.subplots()
    counts, names, failed = [], [], {}
    for law in laws:
        err = columns[law][1]
        ok = np.isfinite(err)
        if (~ok).any():
            failed[law] = int((~ok).sum())
        if ok.any():
            counts.append(_positive(err[ok]))
            names.append(law)
    if counts:
        lo = math.log10(min(float(d.min()) for d in counts))
        hi = math.log10(max(float(d.max()) for d in counts))
        if hi - lo < 1.0:
            mid = 0.5 * (lo + hi)
            lo, hi = mid - 0.5, mid + 0.5
        bins = np.logspace(lo, hi, int(np.clip(math.ceil(2 * (hi - lo)), 10, 40)) + 1)
        ax.hist(
            counts,
            bins=bins,
            label=names,
            color=[styles[n]["color"] for n in names],
            alpha=0.85,
            rwidth=0.9,
        )
        ax.set_xscale("log")
    if tol is not None:
        ax.axvline(tol, color="k", ls=":", lw=1, label=f"tolerance {tol:g} px")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("final tracking error (px)")
    ax.set_ylabel("runs")
    ax.grid(True, alpha=0.3)
    if counts or tol is not None:
        _legend(ax)
    text = "Histogram of final tracking errors"
    if failed:
        text += "\nfailed runs (not counted): " + ", ".join(f"{k} {v}" for k, v in failed.items())
    fig.suptitle(text, fontsize="medium")
    figs["final_error_histogram.png"] = fig
    return figs


def plot_sweep(
    data, out: str | Path | Folder, *, tol: float | None = None, joined: bool = True
) -> list[Path]:
    """Write the figures of :func:`sweep_figures` to the folder ``out``; return their paths.

    ``data``, ``tol``, ``joined``: as :func:`sweep_figures` takes them.
    """
    return _save(sweep_figures(data, tol=tol, joined=joined), out)


# ----------------------------------------------------------------------------- comparison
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
    """Write the figures of :func:`comparison_figures` to the folder ``out``; return their paths."""
    return _save(comparison_figures(runs), out)


# ----------------------------------------------------------------------------- noise study
def noise_figures(study) -> dict[str, Figure]:
    """The noise study's figure (``noise.png``): RMS relative error of ``xi_hat`` against time.

    ``study`` is a :class:`visctrl.studies.NoiseStudy`.  One curve per estimator
    and the Cramér–Rao bound, on log axes of the time after ``t0``; the
    table's horizons are marked.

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
    """Write the figure of :func:`noise_figures` to the folder ``out``; return its path."""
    return _save(noise_figures(study), out)


# ----------------------------------------------------------------------------- tuning
def tune_figures(result) -> dict[str, Figure]:
    """Before/after figures of a :class:`visctrl.tuning.TuneResult`.

    ``tune_error.png``: the image-error norm at every camera of the set, given
    gains against tuned; ``tune_torque.png`` (or ``tune_command.png`` on the
    kinematic arm): each joint's torque (the command's norm) with its limit,
    at the camera whose tuned run comes closest to (or furthest over) it (the
    first that ran when it has no limit).  With no run completed, the error
    figure says why.
    """
    before, after = result.signals["before"], result.signals["after"]
    limits = result.limits
    fig = _figure(8, 4.2)
    ax = fig.subplots()
    n_each = " (a curve a camera)" if len(after) > 1 else ""
    for runs, text, color, alpha in ((before, "given", "C0", 0.7), (after, "tuned", "C1", 0.9)):
        ran = [r for r in runs if r is not None]
        label = f"{text} gains{n_each}"
        if len(ran) < len(runs):  # a failed run has no curve: say so where the curves are named
            failed = len(runs) - len(ran)
            label += f" (failed at {failed} of {len(runs)})" if len(runs) > 1 else " (failed)"
        if not ran:
            ax.plot([], [], color=color, label=label)
        for r in ran:
            ax.semilogy(r["time"], _positive(tracking_error(r)), color=color, lw=0.8,
                        alpha=alpha, label=label)  # fmt: skip
            label = None
    ax.set_xlabel("t (s)")
    ax.set_ylabel("$|\\Delta x_s|$ (px)")
    ax.grid(True, which="major", alpha=0.3)
    if any(len(line.get_xdata()) for line in ax.lines):
        _legend(ax)
    else:
        failed = [c.get("error") for c in result.after["per_camera"] if c.get("error")]
        reason = ":\n" + textwrap.fill(failed[0], 70) if failed else ""
        ax.text(0.5, 0.5, "no run completed at full resolution" + reason, ha="center",
                va="center", transform=ax.transAxes)  # fmt: skip
        ax.set_yscale("linear")
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlabel("")
        ax.set_ylabel("")
    n_cam = len(after)
    fig.suptitle(
        "Image error, given against tuned gains\n"
        + result.scenario.describe(f"{n_cam} camera(s) of the set"),
        fontsize="medium",
    )
    figures = {"tune_error.png": fig}
    k, by_limit = _binding_camera(after, limits)
    if k is None:
        return figures
    sb, sa = before[k], after[k]
    theta = result.after["per_camera"][k]["camera"]["theta_deg"]
    if len(after) == 1:
        which = ""
    elif by_limit:
        which = f"camera {k + 1} of {len(after)}, the tuned gains' closest to the limit"
    else:
        which = f"camera {k + 1} of {len(after)}" + (", the first" if k == 0 else "")

    where = (f"at {which}: " if which else "") + result.scenario.describe(theta)
    torques = [k for k in sa if k.startswith("tau[")]
    if torques:
        fig = _figure(8, 2.6 * len(torques) + 0.8)
        axes = np.atleast_1d(fig.subplots(len(torques), 1, sharex=True))
        for i, (a, name) in enumerate(zip(axes, torques, strict=True)):
            if sb is not None:
                a.plot(sb["time"], sb[name], color="C0", lw=0.9, label="given gains")
            else:
                a.plot([], [], color="C0", label="given gains (failed)")
            a.plot(sa["time"], sa[name], color="C1", lw=0.9, label="tuned gains")
            lim = limits.get("tau")
            if lim is not None:
                for sign in (-1, 1):
                    a.axhline(sign * lim[i], color="k", ls="--", lw=0.8,
                              label="limit" if sign > 0 else None)  # fmt: skip
            # Linear up to the limit (or the tuned run's peak), logarithmic
            # beyond: the given gains' torques can be a hundred times larger,
            # and so can tuned ones that missed the limit.
            linthresh = float(lim[i]) if lim is not None else _finite_peak(sa[name])
            linthresh = max(linthresh, 1.0)
            # Room for both runs' peaks: a tuned run that missed the limit shows by how much.
            top = max(
                linthresh, _finite_peak(sa[name]), 0.0 if sb is None else _finite_peak(sb[name])
            )
            a.set_yscale("symlog", linthresh=linthresh)
            a.set_ylim(-1.6 * top, 1.6 * top)
            a.axhspan(-linthresh, linthresh, color="0.93", zorder=0)
            # Named as tune.json and the gains name the joints.
            a.set_ylabel(f"{name} (N m)\nlinear within ±{linthresh:.3g}")
            a.grid(True, alpha=0.3)
            _legend(a)
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(
            "Joint torques (commanded), given against tuned gains\n" + where,
            fontsize="medium",
        )
        figures["tune_torque.png"] = fig
    elif "u[0]" in sa:
        fig = _figure(8, 3.8)
        a = fig.subplots()
        if sb is not None:
            a.plot(sb["time"], np.hypot(sb["u[0]"], sb["u[1]"]), color="C0", label="given gains")
        else:
            a.plot([], [], color="C0", label="given gains (failed)")
        a.plot(sa["time"], np.hypot(sa["u[0]"], sa["u[1]"]), color="C1", label="tuned gains")
        if "u" in limits:
            a.axhline(limits["u"][0], color="k", ls="--", lw=0.8, label="limit")
        a.set_xlabel("t (s)")
        a.set_ylabel("|u| (m/s)")
        a.grid(True, alpha=0.3)
        _legend(a)
        fig.suptitle("Command norm, given against tuned gains\n" + where, fontsize="medium")
        figures["tune_command.png"] = fig
    return figures


def _binding_camera(after: list, limits: dict) -> tuple[int, bool] | tuple[None, bool]:
    """The camera the torque (command) figure shows, and whether a limit chose it.

    The one whose tuned run comes closest to (or furthest over) the limit of
    what the figure draws: the torque on the dynamic arm, the command's norm
    on the kinematic one.  The first that ran when that has no limit; None
    when none ran.
    """
    ran = [k for k, s in enumerate(after) if s is not None]
    if not ran:
        return None, False
    s0 = after[ran[0]]
    if "tau[0]" in s0:
        if "tau" not in limits:
            return ran[0], False
        n = len(limits["tau"])

        def nearness(s):
            return max(_finite_peak(s[f"tau[{i}]"]) / limits["tau"][i] for i in range(n))
    else:
        if "u" not in limits or "u[0]" not in s0:
            return ran[0], False

        def nearness(s):
            return _finite_peak(np.hypot(s["u[0]"], s["u[1]"])) / limits["u"][0]

    return max(ran, key=lambda k: (nearness(after[k]), -k)), True


def plot_tune(result, out: str | Path | Folder) -> list[Path]:
    """Write :func:`tune_figures` into the folder ``out``."""
    return _save(tune_figures(result), out)
