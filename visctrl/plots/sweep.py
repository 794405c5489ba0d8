"""The figures of a sweep: the final error against the camera angle, and its histogram."""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import MaxNLocator

from ..safedir import Folder
from .style import _figure, _legend, _positive, _save, _styles

__all__ = ["plot_sweep", "sweep_figures"]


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


def log_bins(samples) -> np.ndarray:
    """Logarithmic bin edges over every value of ``samples`` (arrays of positive numbers).

    Two to the decade, 10 to 40 bins, at least a decade wide.  The outer
    edges are the smallest and largest value themselves where the decades
    reach no farther: ``10 ** log10(v)`` can round to just inside ``v``, and
    the histogram would leave that run out.

    Parameters
    ----------
    samples : sequence of array_like
        The values of each histogram drawn on the bins.
    """
    smallest = min(float(np.min(d)) for d in samples)
    largest = max(float(np.max(d)) for d in samples)
    lo, hi = math.log10(smallest), math.log10(largest)
    if hi - lo < 1.0:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5, mid + 0.5
    bins = np.logspace(lo, hi, int(np.clip(math.ceil(2 * (hi - lo)), 10, 40)) + 1)
    bins[0], bins[-1] = min(bins[0], smallest), max(bins[-1], largest)
    return bins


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
        bins = log_bins(counts)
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

    Parameters
    ----------
    data : sequence of dict, or dict
        The sweep's rows or columns, as :func:`sweep_figures` takes them.
    out : str, path-like or Folder
        The folder the figures go in (made if missing), or an open
        :class:`~visctrl.safedir.Folder`; a file of the same name is replaced.
    tol : float, optional
        The convergence tolerance (px), drawn as a line.
    joined : bool, default True
        Join each law's runs by a line across the camera angle (false: points
        only), as in :func:`sweep_figures`.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    return _save(sweep_figures(data, tol=tol, joined=joined), out)
