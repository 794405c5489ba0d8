"""Before/after figures of a gain tuning: the image error, and the torque or command."""

from __future__ import annotations

import math
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator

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
        lim = limits.get("tau")
        for i, (a, name) in enumerate(zip(axes, torques, strict=True)):
            _torque_axes(a, name, sb, sa, None if lim is None else float(lim[i]))
        axes[-1].set_xlabel("t (s)")
        fig.suptitle(
            "Joint torques (commanded), given against tuned gains\n" + where,
            fontsize="medium",
        )
        figures["tune_torque.png"] = fig
    elif "u[0]" in sa:
        fig = _figure(8, 3.8)
        a = fig.subplots()
        _command_axes(a, sb, sa, limits)
        a.set_xlabel("t (s)")
        fig.suptitle("Command norm, given against tuned gains\n" + where, fontsize="medium")
        figures["tune_command.png"] = fig
    return figures | _range_figures(result)


def _given_tuned(a, sb, sa, value, **line) -> None:
    """``value(signals)`` against time, given (``sb``) and tuned (``sa``) gains.

    A run that failed (None) is named in the legend, without a curve.
    """
    for sig, color, text in ((sb, "C0", "given gains"), (sa, "C1", "tuned gains")):
        if sig is None:
            a.plot([], [], color=color, label=f"{text} (failed)")
        else:
            a.plot(sig["time"], value(sig), color=color, lw=0.9, label=text, **line)


def _command_axes(a, sb, sa, limits: dict) -> None:
    """The command's norm, given against tuned gains, with its limit."""
    _given_tuned(a, sb, sa, lambda s: np.hypot(s["u[0]"], s["u[1]"]))
    if "u" in limits:
        a.axhline(limits["u"][0], color="k", ls="--", lw=0.8, label="limit")
    a.set_ylabel("|u| (m/s)")
    a.grid(True, alpha=0.3)
    _legend(a)


def _torque_axes(a, name: str, sb, sa, lim: float | None) -> None:
    """One joint's torque, given (``sb``) against tuned (``sa``) gains, with its limit ``lim``.

    A run that failed (None) is named in the legend, without a curve.
    """
    _given_tuned(a, sb, sa, lambda s: s[name])
    if lim is not None:
        for sign in (-1, 1):
            a.axhline(sign * lim, color="k", ls="--", lw=0.8, label="limit" if sign > 0 else None)
    ran = [sig[name] for sig in (sb, sa) if sig is not None]
    # Linear up to the limit (or the tuned run's peak), logarithmic beyond:
    # the given gains' torques can be a hundred times larger, and so can
    # tuned ones that missed the limit.
    peak_a = 0.0 if sa is None else _finite_peak(sa[name])
    linthresh = max(lim if lim is not None else peak_a, 1.0)
    # Room for both runs' peaks: a tuned run that missed the limit shows by how much.
    top = max([linthresh] + [_finite_peak(v) for v in ran])
    a.set_yscale("symlog", linthresh=linthresh)
    a.set_ylim(-1.6 * top, 1.6 * top)
    _symlog_ticks(a, linthresh, 1.6 * top)
    a.axhspan(-linthresh, linthresh, color="0.93", zorder=0)
    # Named as tune.json and the gains name the joints.
    a.set_ylabel(f"{name} (N m)\nlinear within ±{linthresh:.3g}")
    a.grid(True, alpha=0.3)
    _legend(a)


def _symlog_ticks(a, linthresh: float, top: float) -> None:
    """0 and the limit inside the linear band, whole decades beyond it, none crowded.

    Matplotlib's symlog ticks put decades inside the band too, where they
    stand on each other.
    """
    ticks = [0.0, linthresh]
    k = math.floor(math.log10(linthresh)) + 1
    while 10.0**k <= top:
        if 10.0**k >= 4 * linthresh:  # a decade this close to the limit would crowd it
            ticks.append(10.0**k)
        k += 1
    ticks += [-v for v in ticks if v]

    def label(v, _pos) -> str:
        sign = "\u2212" if v < 0 else ""
        if v == 0 or abs(v) == linthresh:
            return f"{sign}{abs(v):.3g}"
        return f"{sign}$10^{{{round(math.log10(abs(v)))}}}$"

    a.yaxis.set_major_locator(FixedLocator(sorted(ticks)))
    a.yaxis.set_major_formatter(FuncFormatter(label))
    a.yaxis.set_minor_locator(NullLocator())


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


#: The range figure's panels: a dense check's peaks, the limit each is held
#: to, its axis label and whether the limit bounds it from below.
_PANELS = (
    ("tau", "tau", "peak $|\\tau_i|$ (N m)", False),
    ("err_settled", "err_final", "settled $|\\Delta x_s|$ (px)", False),
    ("zeta_min", "damping", "least damping\nratio $\\zeta_i$", True),
)
#: Each joint's line style on the range figure (the colour tells the gains apart).
_JOINT_LS = ("-", (0, (1, 1.5)), "-.", (0, (4, 1, 1, 1, 1, 1)))


def _range_figures(result) -> dict[str, Figure]:
    """``tune_range.png`` and ``tune_worst.png`` of a camera range's tuning (none otherwise).

    ``tune_range.png``: each limited peak of the last dense check at every
    angle and start, given against tuned gains, with the limits and the
    working set's angles; ``tune_worst.png``: the runs at its worst case.
    """
    dense = getattr(result, "dense", None)
    if not dense:
        return {}
    before = getattr(result, "dense_before", None) or {}
    panels = [p for p in _PANELS if p[0] in dense["peaks"]]
    if not panels:
        return {}
    theta = np.asarray(dense["theta_deg"], dtype=float)
    q0 = np.asarray(dense["q0"], dtype=float).reshape(theta.size, -1)
    starts = [np.all(np.isclose(q0, s), axis=1) for s in np.unique(q0, axis=0)]
    rng = result.exchange.get("range", {})
    working = result.exchange["rounds"][-1]["working_set"] if result.exchange.get("rounds") else []
    worst = getattr(result, "worst", None) or {}

    fig = _figure(9, 2.3 * len(panels) + 1.1)
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True))
    per_start = {"title": "a line a start", "title_fontsize": "small"} if len(starts) > 1 else {}
    for a, (key, limit, label, lower) in zip(axes, panels, strict=True):
        lim = result.limits.get(limit)
        drawn = []
        for peaks, color, text in ((before, "C0", "given"), (dense, "C1", "tuned")):
            if not peaks:
                a.plot([], [], color=color, label=f"{text} gains (not checked)")
                continue
            rows = np.atleast_2d(np.asarray(peaks["peaks"][key], dtype=float))
            for j, row in enumerate(rows):
                name = f"{text} gains" + (f", joint {j}" if len(rows) > 1 else "")
                failed = int(np.sum(np.isnan(row)))
                if failed:
                    name += f" (failed at {failed} of {row.size})"
                ls = _JOINT_LS[j % len(_JOINT_LS)]
                for n, mask in enumerate(starts):
                    label_n = name if n == 0 else None
                    # Over the limit line, which tuned peaks often run along.
                    a.plot(theta[mask], row[mask], color=color, ls=ls, lw=1.4, label=label_n,
                           zorder=3)  # fmt: skip
                drawn.append(row)
        if lim is not None:
            lim = np.atleast_1d(np.asarray(lim, dtype=float))
            bound = "lower limit" if lower else "limit"
            for v in np.unique(lim):
                which = "" if np.unique(lim).size == 1 else f", joint {int(np.argmax(lim == v))}"
                a.axhline(v, color="k", ls="--", lw=0.9, label=bound + which, zorder=2)
            drawn.append(lim)
        if worst and key in dense["peaks"]:
            at = np.atleast_2d(np.asarray(dense["peaks"][key], dtype=float))[:, worst["index"]]
            a.plot(np.full(at.size, worst["theta_deg"]), at, "o", mfc="none", mec="k", ms=7,
                   label="worst case (tune_worst.png)")  # fmt: skip
        v = np.concatenate([np.ravel(x) for x in drawn]) if drawn else np.array([])
        v = v[np.isfinite(v) & (v > 0)]
        # The settled error falls by decades; the given gains' peaks can be
        # far above the tuned ones: a log axis keeps both readable.
        if key == "err_settled" or (v.size and v.max() > 30 * v.min()):
            a.set_yscale("log")
            a.set_ylim(v.min() / 1.6, v.max() * 1.6)
        a.set_ylabel(label)
        a.grid(True, which="major", alpha=0.3)
    for a in axes:
        for n, w in enumerate(working):
            a.axvline(w, color="0.55", ls=":", lw=1.0,
                      label=f"working set ({len(working)} angles)" if n == 0 else None)  # fmt: skip
        _legend(a, **per_start)
    if "start" in rng and rng["stop"] > rng["start"]:
        span = rng["stop"] - rng["start"]
        axes[-1].set_xlim(rng["start"] - 0.01 * span, rng["stop"] + 0.01 * span)
    axes[-1].set_xlabel("camera angle θ (°)")
    where = f"θ = {theta.min():g}° to {theta.max():g}°"
    if len(starts) > 1:
        where += f", {len(starts)} starts"
    fig.suptitle(
        "Dense check over the camera range, given against tuned gains\n"
        + result.scenario.describe(where),
        fontsize="medium",
    )
    figures = {"tune_range.png": fig}
    if worst:
        figures["tune_worst.png"] = _worst_figure(result, worst)
    return figures


def _excess_text(limit: str, excess: float) -> str:
    """How far a case's peak is from ``limit``, from its excess (internal units) as words."""
    if not np.isfinite(excess):
        return "a run failed"
    if limit == "damping":  # the bound is on 1 / (4 zeta^2)
        return f"least ζ {1.0 / np.sqrt(1.0 + excess):.3g} times its lower limit"
    if excess > 1.0:
        return f"peak {1.0 + excess:.3g} times its limit"
    return f"peak {abs(excess) * 100:.3g}% {'over' if excess > 0 else 'under'} its limit"


def _worst_figure(result, worst: dict) -> Figure:
    """The image error and torques (command) at a dense check's worst case."""
    sb, sa = worst["signals"]["before"], worst["signals"]["after"]
    ran = sa if sa is not None else sb
    torques = [] if ran is None else [k for k in ran if k.startswith("tau[")]
    command = ran is not None and not torques and "u[0]" in ran
    rows = 1 + (len(torques) or int(command))
    fig = _figure(8, 2.4 * rows + 1.0)
    axes = np.atleast_1d(fig.subplots(rows, 1, sharex=True))
    _given_tuned(axes[0], sb, sa, lambda s: _positive(tracking_error(s)))
    axes[0].set_yscale("log")
    lim = result.limits.get("err_final")
    if lim is not None:
        settle = getattr(result, "settle", 0.0)
        t_end = float(ran["time"][-1]) if ran is not None else 0.0
        axes[0].hlines(float(lim[0]), t_end - settle, t_end, color="k", ls="--", lw=0.9,
                       label=f"limit (last {settle:.3g} s)")  # fmt: skip
    axes[0].set_ylabel("$|\\Delta x_s|$ (px)")
    axes[0].grid(True, which="major", alpha=0.3)
    _legend(axes[0])
    tau = result.limits.get("tau")
    for i, (a, name) in enumerate(zip(axes[1:], torques, strict=False)):
        _torque_axes(a, name, sb, sa, None if tau is None else float(tau[i]))
    if command:
        _command_axes(axes[1], sb, sa, result.limits)
    axes[-1].set_xlabel("t (s)")
    over = max(worst["excess"], key=lambda k: worst["excess"][k])
    e = worst["excess"][over]
    how = _excess_text(over, e)
    start = ", ".join(f"{v:.3g}" for v in worst["q0"])
    fig.suptitle(
        f"The dense check's worst case ({over}: {how}), given against tuned gains\n"
        + result.scenario.describe(f"θ = {worst['theta_deg']:g}°, start q0 = ({start}) rad"),
        fontsize="medium",
    )
    return fig
