"""Writing a run to a folder: ``signals.csv``, ``states.csv``, ``metrics.json``, figures, ...

:func:`visctrl.load_result` reads such a folder back.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from ..run.simulation import Result
from ..safedir import Folder, as_folder, file_in
from .folders import METRICS_FILE

__all__ = ["write_run", "write_signals", "summary_table"]


def write_signals(
    result: Result,
    path: str | os.PathLike | Folder,
    columns: dict | None = None,
    *,
    name: str = "signals.csv",
) -> Path:
    """``signals.csv``: a ``time`` column, then one column per signal name (or of ``columns``).

    ``path`` is the file, or a ``visctrl.safedir.Folder`` to write ``name``
    in; ``columns`` (name to array) replaces the signals, as the states do
    in ``states.csv``.  Returns the file's path.

    Parameters
    ----------
    result : Result
        The run.
    path : str, os.PathLike or Folder
        The file, or the folder to write ``name`` in.
    columns : dict, optional
        Columns by name in place of the signals.
    name : str
        The file's name in a folder.
    """
    folder, name = file_in(path, name)
    columns = result.signals if columns is None else columns
    names = list(columns)
    data = np.column_stack([result.time] + [columns[k] for k in names])
    with folder.open(name) as fh:
        np.savetxt(
            fh, data, delimiter=",", header=",".join(["time"] + names), comments="", fmt="%.17g"
        )
    return folder.path / name


def write_run(result: Result, out: str | os.PathLike | Folder, *, figures: bool = True) -> Path:
    """Write a run's outputs to the folder ``out`` (created if needed); return its path.

    ``out`` is a path, or a ``visctrl.safedir.Folder`` (a result folder's).

    Parameters
    ----------
    result : Result
        The run.
    out : str, os.PathLike or Folder
        The folder.
    figures : bool
        Draw the run's figures too.
    """
    out = as_folder(out)
    write_signals(result, out)
    write_signals(result, out, result.states, name="states.csv")
    out.write_text(METRICS_FILE, json.dumps(result.metrics, indent=2) + "\n")
    out.write_text("scenario.json", json.dumps(result.scenario.to_dict(), indent=2) + "\n")
    if figures:
        from ..plots.runs import plot_run

        plot_run(result, out)
    return out.path


def _cell(value, spec: str) -> str:
    return "—" if value is None else format(value, spec)


def summary_table(rows: dict[str, dict]) -> str:
    """A Markdown table of the main metrics of several runs, keyed by case name.

    Parameters
    ----------
    rows : dict of str to dict
        Each run's metrics (as in ``metrics.json``) by case name.
    """
    head = (
        "| case | xi rel. error (final) | alpha_hat | theta_hat (deg) | err @1 s (px) "
        "| err @3 s (px) | err final (px) | err max (px) | ISE (px² s) | \\|u\\| peak (m/s) "
        "| \\|tau\\| peak (N m) | run (s) |"
    )
    # The escaped bars (norms) are no column borders.
    lines = [head, "|" + "---|" * (head.replace("\\|", "").count("|") - 1)]
    for case, m in rows.items():
        at = m.get("err_px_at", {})
        cells = [
            _cell(m["xi_rel_err_final"], ".2e"),
            _cell(m["alpha_hat"], ".2f"),
            _cell(m["theta_hat_deg"], ".4f"),
            _cell(at.get("1"), ".3g"),
            _cell(at.get("3"), ".3g"),
            _cell(m["err_final"], ".3g"),
            _cell(m["err_max"], ".4g"),
            _cell(m["ise"], ".4g"),
            _cell(m.get("u_peak"), ".3g"),
            _cell(m.get("tau_peak"), ".4g"),
            _cell(m["wall_s"], ".2f"),
        ]
        lines.append(f"| {case} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
