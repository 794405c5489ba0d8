"""What every figure shares: the figure and its files, line styles, legends and axes.

Drawn with matplotlib's object API (:class:`matplotlib.figure.Figure`, never
pyplot), so that building and saving a figure selects no backend.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..registry.entries import get_estimator
from ..safedir import as_folder
from ..scenario.spec import Scenario

_DPI = 110
_FLOOR = 1e-16  # a zero drawn on a log axis
_ZOOM = 0.02  # s: the identification's zoomed window, at least
_ZOOM_FRAMES = 20  # and at least this many of a sampled camera's frames


def _figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), layout="constrained")


def _save(figures: Mapping[str, Figure], out) -> list[Path]:
    # Into files the result folder opened: never through a link (visctrl.safedir),
    # each whole or not at all (a figure cut short by an interrupt is no figure).
    folder = as_folder(out)
    paths = []
    for name, fig in figures.items():
        with folder.open(name, "wb", atomic=True) as fh:
            fig.savefig(fh, format=Path(name).suffix[1:], dpi=_DPI)
        paths.append(folder.path / name)
    return paths


def _exact(form: str) -> bool:
    """Whether the estimator ``form`` is exact (one not registered is taken as not)."""
    try:
        return get_estimator(form).exact
    except (KeyError, ValueError):
        return False


def _finite_peak(values) -> float:
    """The largest finite ``|value|`` (0 if none): a run that blew up still bounds an axis."""
    v = np.abs(np.asarray(values, dtype=float))
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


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
    spec, cam = scenario.identifier, scenario.camera
    frames = _ZOOM_FRAMES * cam.frame_period if cam.sampled else 0.0
    return min(float(t[-1]), spec.t0 + max(_ZOOM, 5 * spec.delta, frames))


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


def _desired(ax, desired, **line) -> None:
    """The desired path, or a cross where it is a point (a line of no length shows nothing)."""
    x, y = np.asarray(desired[0], dtype=float), np.asarray(desired[1], dtype=float)
    if np.ptp(x) + np.ptp(y) <= 1e-9 * (1.0 + np.abs(x).max() + np.abs(y).max()):
        ax.plot(x[:1], y[:1], "x", color="k", ms=10, mew=2, label="desired", zorder=7)
    else:
        ax.plot(x, y, color="k", label="desired", **line)
