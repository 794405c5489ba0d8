"""The figures of one run, and the paper figures they match."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..model.kinematics import KinematicsFunctions
from ..result import Result, peaked_axis
from ..run.metrics import tracking_error, xi_error
from ..safedir import Folder
from ..scenario.spec import Scenario
from .style import (
    _desired,
    _exact,
    _figure,
    _legend,
    _limits,
    _mark_switch,
    _positive,
    _save,
    _time_axes,
    _zoom_end,
)

__all__ = ["FIGURES", "paper_figure", "plot_run", "run_figures", "screen_velocity_error"]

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
    """``dxs/dt - dxsd`` (px/s), with ``dxs/dt = xi vel`` from the true camera.

    Parameters
    ----------
    result : Result
        A run with its scenario and the signals ``vel[0..1]`` (m/s) and
        ``dxsd[0..1]`` (px/s); the camera's jumps are followed.

    Returns
    -------
    numpy.ndarray
        Shape ``(2, len(result.time))``: the two screen axes.
    """
    s = result.signals
    xi = result.scenario.camera.xi_at(result.time)
    dz = xi * (s["vel[0]"] + 1j * s["vel[1]"])
    return np.vstack([dz.real - s["dxsd[0]"], dz.imag - s["dxsd[1]"]])


def _suptitle(fig: Figure, text: str, scenario: Scenario | None, name: str | None = None):
    paper = paper_figure(name, scenario) if name and scenario is not None else None
    if paper:
        text += f" (cf. paper {paper})"
    if scenario is not None:
        text += "\n" + scenario.describe()
    fig.suptitle(text, fontsize="medium")


def _alpha_theta_deg(re, im) -> tuple[np.ndarray, np.ndarray]:
    """``alpha = -|xi|`` and ``theta = atan2(-xi2, -xi1)`` (deg, unwrapped), elementwise."""
    alpha = -np.hypot(re, im)
    theta = np.degrees(np.unwrap(np.arctan2(-np.asarray(im), -np.asarray(re))))
    return alpha, theta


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
    limits = r.scenario.robot.tau_max  # the drives saturate there
    for i, limit in enumerate(limits or ()):
        label = f"$\\pm\\tau_{{\\max,{i + 1}}}$"
        ax[1].axhline(limit, color=f"C{i}", ls=":", lw=1, label=label)
        ax[1].axhline(-limit, color=f"C{i}", ls=":", lw=1)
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

    Parameters
    ----------
    result : Result
        A run (:func:`~visctrl.simulate`) with its scenario and at least two
        output times; one that failed is drawn up to where it stopped.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        The figures by file name.

    Raises
    ------
    TypeError
        If ``result`` is not a :class:`~visctrl.Result`.
    ValueError
        If it has no scenario or fewer than two output times.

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
    """Write the figures of :func:`run_figures` to the folder ``out``; return their paths.

    Parameters
    ----------
    result : Result
        As :func:`run_figures` takes it.
    out : str, path-like or Folder
        The folder the figures go in (made if missing), or an open
        :class:`~visctrl.safedir.Folder`; a file of the same name is replaced.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    return _save(run_figures(result), out)
