"""Figures in the style of the paper's Figs. 2, 3, 5, 7 and 9, plus the identification."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .kinematics import KinematicsFunctions  # noqa: E402
from .metrics import tracking_error, xi_error  # noqa: E402
from .simulate import Result  # noqa: E402

__all__ = ["FIGURES", "plot_comparison", "plot_run", "plot_sweep", "screen_velocity_error"]

#: File name -> (paper figure it corresponds to, caption).
FIGURES = {
    "tracking_errors.png": ("Fig. 2", "position and velocity tracking errors in the image"),
    "control_inputs.png": ("Fig. 3", "Cartesian velocity command u"),
    "dynamic_response.png": ("Fig. 5", "joint PD response: joint errors and torques"),
    "screen_tracking.png": ("Fig. 7", "tracking in screen coordinates"),
    "task_tracking.png": ("Fig. 9", "tracking in task coordinates"),
    "xi_identification.png": ("§4", "identified xi against the truth"),
}


def screen_velocity_error(result: Result) -> np.ndarray:
    """``dxs/dt - dxsd`` (px/s), with ``dxs/dt = xi vel`` from the true camera."""
    s = result.signals
    xi = result.scenario.camera.xi
    dz = xi * (s["vel[0]"] + 1j * s["vel[1]"])
    return np.vstack([dz.real - s["dxsd[0]"], dz.imag - s["dxsd[1]"]])


def _save(fig, path: Path):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _tracking_errors(r: Result, path: Path):
    s, t = r.signals, r.time
    dv = screen_velocity_error(r)
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for i in range(2):
        ax[0].plot(t, s[f"xs[{i}]"] - s[f"xsd[{i}]"], label=f"$\\Delta x_{{s{i + 1}}}$")
        ax[1].plot(t, dv[i], label=f"$\\Delta \\dot x_{{s{i + 1}}}$")
    ax[0].set_ylabel("position error (px)")
    ax[1].set_ylabel("velocity error (px/s)")
    ax[2].semilogy(t, np.maximum(tracking_error(s), 1e-16))
    ax[2].set_ylabel("$|\\Delta x_s|$ (px)")
    ax[2].set_xlabel("t (s)")
    for a in ax[:2]:
        a.legend(loc="upper right")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title(f"Tracking errors ({r.scenario.robot.model} arm)")
    _save(fig, path)


def _control_inputs(r: Result, path: Path):
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for i in range(2):
        ax.plot(r.time, r.signals[f"u[{i}]"], label=f"$u_{i + 1}$")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("u (m/s)")
    ax.set_title("Control inputs")
    ax.legend()
    ax.grid(True, alpha=0.3)
    _save(fig, path)


def _dynamic_response(r: Result, path: Path):
    n = r.scenario.arm.n
    t = r.time
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    pd = "joint_pd_qd[0]" in r.states
    for i in range(n):
        if pd:
            y, label = (
                r.states[f"joint_pd_qd[{i}]"] - r.signals[f"q[{i}]"],
                f"$q_{{d{i + 1}}} - q_{i + 1}$",
            )
        else:
            y, label = r.signals[f"dq[{i}]"], f"$\\dot q_{i + 1}$"
        ax[0].plot(t, y, label=label)
        ax[1].plot(t, r.signals[f"tau[{i}]"], label=f"$\\tau_{i + 1}$")
    ax[2].semilogy(t, np.maximum(tracking_error(r.signals), 1e-16))
    ax[0].set_ylabel("joint error (rad)" if pd else "joint velocity (rad/s)")
    ax[1].set_ylabel("torque (N m)")
    ax[2].set_ylabel("$|\\Delta x_s|$ (px)")
    ax[2].set_xlabel("t (s)")
    for a in ax[:2]:
        a.legend(loc="upper right")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title("Dynamic response under the joint PD")
    _save(fig, path)


def _plane(path: Path, desired, actual, *, labels, unit, title, base=False):
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    ax.plot(desired[0], desired[1], "k--", label="desired")
    ax.plot(actual[0], actual[1], label="end point")
    ax.plot(actual[0][0], actual[1][0], "o", label="start")
    if base:
        ax.plot(0, 0, "ks", label="base")
    ax.set_xlabel(f"{labels[0]} ({unit})")
    ax.set_ylabel(f"{labels[1]} ({unit})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_title(title)
    ax.legend()
    ax.grid(True, alpha=0.3)
    _save(fig, path)


def _screen_tracking(r: Result, path: Path):
    s = r.signals
    _plane(
        path,
        (s["xsd[0]"], s["xsd[1]"]),
        (s["xs[0]"], s["xs[1]"]),
        labels=("$x_{s1}$", "$x_{s2}$"),
        unit="px",
        title="Tracking in screen coordinates",
    )


def _task_tracking(r: Result, path: Path):
    n = r.scenario.arm.n
    q = np.vstack([r.signals[f"q[{i}]"] for i in range(n)])
    p = KinematicsFunctions(r.scenario.arm.link_lengths).positions(q)
    _plane(
        path,
        r.scenario.task_path(r.time),
        p,
        labels=("$x_{r1}$", "$x_{r2}$"),
        unit="m",
        title="Tracking in task coordinates",
        base=True,
    )


def _xi_identification(r: Result, path: Path):
    s, t = r.signals, r.time
    xi = r.scenario.camera.xi
    fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for i, (name, true) in enumerate((("Re", xi.real), ("Im", xi.imag))):
        ax[i].plot(t, s[f"xi[{i}]"], label=f"{name} $\\hat\\xi$")
        ax[i].axhline(true, color="k", ls="--", lw=1, label=f"{name} $\\xi$")
        ax[i].set_ylabel("px/m")
        ax[i].legend(loc="lower right")
    ax[2].semilogy(t, np.maximum(xi_error(s, xi), 1e-17))
    ax[2].set_ylabel("$|\\hat\\xi - \\xi| / |\\xi|$")
    ax[2].set_xlabel("t (s)")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title("Identified $\\xi$")
    _save(fig, path)


def plot_run(result: Result, out: str | Path) -> list[Path]:
    """Write the figures of a run to the folder ``out``; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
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
    paths = []
    for name, make in makers.items():
        make(result, out / name)
        paths.append(out / name)
    return paths


def plot_sweep(rows: list[dict], out: str | Path, *, tol: float | None = None) -> list[Path]:
    """Final error against theta (per law) and the histogram of final errors."""
    out = Path(out)
    laws = sorted({r["law"] for r in rows})
    paths = []
    if any(r.get("theta_deg") is not None for r in rows):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        finite = np.array([r["err_final"] for r in rows], dtype=float)
        finite = finite[np.isfinite(finite)]
        top = 10 * finite.max() if finite.size else 1.0
        for k, law in enumerate(laws):
            rs = sorted((r for r in rows if r["law"] == law), key=lambda r: r["theta_deg"])
            th = np.array([r["theta_deg"] for r in rs], dtype=float)
            err = np.array([r["err_final"] for r in rs], dtype=float)
            style = "o-" if len(rs) <= 200 else "."
            (line,) = ax.semilogy(th, np.maximum(err, 1e-16), style, ms=3, label=law)
            bad = ~np.isfinite(err)
            if bad.any():
                y = np.full(bad.sum(), top * 3.0**k)
                ax.plot(th[bad], y, "x", color=line.get_color())
        if tol is not None:
            ax.axhline(tol, color="k", ls=":", lw=1, label=f"tolerance {tol:g} px")
        ax.set_xlabel("camera angle theta (deg)")
        ax.set_ylabel("final tracking error (px)")
        ax.set_title("Final error against the camera angle (x: run failed)")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
        paths.append(out / "final_error_vs_theta.png")
        _save(fig, paths[-1])
    fig, ax = plt.subplots(figsize=(7, 4))
    for law in laws:
        err = np.array([r["err_final"] for r in rows if r["law"] == law], dtype=float)
        err = err[np.isfinite(err)]
        if err.size:
            ax.hist(np.log10(np.maximum(err, 1e-16)), bins=40, alpha=0.6, label=law)
    ax.set_xlabel("log10 final tracking error (px)")
    ax.set_ylabel("runs")
    ax.set_title("Histogram of final errors")
    ax.legend()
    ax.grid(True, alpha=0.3)
    paths.append(out / "final_error_histogram.png")
    _save(fig, paths[-1])
    return paths


def plot_comparison(runs, out: str | Path) -> list[Path]:
    """Overlaid figures of a comparison, in the style of the paper's Figs. 4-9.

    ``runs`` holds ``(combination, result)`` pairs; a failed run is drawn up
    to where it stopped.
    """
    out = Path(out)
    runs = [(c, r) for c, r in runs if r is not None and r.time.size > 1]
    if not runs:
        return []
    paths = []
    dynamic = runs[0][1].scenario.robot.model == "dynamic"

    fig, ax = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for combo, r in runs:
        ax[0].semilogy(r.time, np.maximum(tracking_error(r.signals), 1e-16), label=combo.label)
        if dynamic:
            tau = np.sqrt(sum(v**2 for k, v in r.signals.items() if k.startswith("tau[")))
            ax[1].semilogy(r.time, np.maximum(tau, 1e-16))
        elif "u[0]" in r.signals:
            ax[1].plot(r.time, np.hypot(r.signals["u[0]"], r.signals["u[1]"]))
    ax[0].set_ylabel("$|x_s - x_{sd}|$ (px)")
    ax[1].set_ylabel("$|\\tau|$ (N m)" if dynamic else "$|u|$ (m/s)")
    ax[1].set_xlabel("t (s)")
    ax[0].set_title("Response of each law (cf. Figs. 4 and 5)")
    ax[0].legend(fontsize=7, ncol=2)
    for a in ax:
        a.grid(True, which="both", alpha=0.3)
    paths.append(out / "comparison_response.png")
    _save(fig, paths[-1])

    ref = runs[0][1]
    kin = KinematicsFunctions(ref.scenario.arm.link_lengths)
    n = ref.scenario.arm.n
    planes = {
        "comparison_screen_tracking.png": (
            (ref.signals["xsd[0]"], ref.signals["xsd[1]"]),
            lambda r: (r.signals["xs[0]"], r.signals["xs[1]"]),
            ("$x_{s1}$ (px)", "$x_{s2}$ (px)", "Tracking in screen coordinates (cf. Figs. 6, 7)"),
        ),
        "comparison_task_tracking.png": (
            ref.scenario.task_path(ref.time),
            lambda r: kin.positions(np.vstack([r.signals[f"q[{i}]"] for i in range(n)])),
            ("$x_{r1}$ (m)", "$x_{r2}$ (m)", "Tracking in task coordinates (cf. Figs. 8, 9)"),
        ),
    }
    for name, (desired, actual, (xl, yl, title)) in planes.items():
        fig, ax = plt.subplots(figsize=(7, 6))
        ax.plot(desired[0], desired[1], "k--", lw=2, label="desired")
        for combo, r in runs:
            ax.plot(*actual(r), lw=1, label=combo.label)
        ax.set(xlabel=xl, ylabel=yl, title=title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        paths.append(out / name)
        _save(fig, paths[-1])

    fig, ax = plt.subplots(figsize=(8, 4.5))
    estimating = [(c, r) for c, r in runs if c.estimator is not None]
    laws = list(dict.fromkeys(c.law for c, _ in estimating))
    for combo, r in estimating:
        rel = xi_error(r.signals, r.scenario.camera.xi)
        label = combo.estimator if len(laws) == 1 else combo.label
        ax.semilogy(r.time, np.maximum(rel, 1e-17), label=label)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("$|\\hat\\xi - \\xi| / |\\xi|$")
    where = f" ({laws[0]} loop)" if len(laws) == 1 else ""
    ax.set_title(f"Identification error of each estimator{where}")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    paths.append(out / "comparison_identification.png")
    _save(fig, paths[-1])
    return paths
