"""Before/after figures of a gain tuning: the image error, and the torque or command."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ..run.metrics import tracking_error
from ..safedir import Folder
from .style import _figure, _finite_peak, _legend, _positive, _save

__all__ = ["plot_tune", "tune_figures"]


def tune_figures(result) -> dict[str, Figure]:
    """Before/after figures of a :class:`visctrl.tuning.TuneResult`.

    ``tune_error.png``: the image-error norm at every camera of the set, given
    gains against tuned; ``tune_torque.png`` (or ``tune_command.png`` on the
    kinematic arm): each joint's torque (the command's norm) with its limit,
    at the camera whose tuned run comes closest to (or furthest over) it (the
    first that ran when it has no limit).  With no run completed, the error
    figure says why.

    Parameters
    ----------
    result : TuneResult
        A tuning's result (:func:`~visctrl.tune`), with the full-resolution
        runs before and after (``signals``) and the limits they were held to.

    Returns
    -------
    dict of str to matplotlib.figure.Figure
        ``tune_error.png``, and ``tune_torque.png`` or ``tune_command.png``
        where a run has the signals.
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
    """Write :func:`tune_figures` into the folder ``out``; return the paths written.

    Parameters
    ----------
    result : TuneResult
        As :func:`tune_figures` takes it.
    out : str, path-like or Folder
        The folder the figures go in (made if missing), or an open
        :class:`~visctrl.safedir.Folder`; a file of the same name is replaced.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    return _save(tune_figures(result), out)
