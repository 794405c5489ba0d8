"""The comparison study: every controller and estimator on one scenario, side by side."""

from __future__ import annotations

import csv
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..blocks.block import SimulationError
from ..errors import ScenarioError
from ..interrupts import is_interrupt
from ..registry.entries import laws, pairs
from ..run.metrics import tracking_error, xi_error
from ..run.simulation import Result, simulate
from ..safedir import Folder, as_folder
from ..scenario.spec import Scenario

__all__ = ["Combination", "combinations", "settling_time", "run_compare", "COLUMNS"]

#: Columns of ``comparison.csv``.
COLUMNS = (
    "combination",
    "law",
    "estimator",
    "t_xi_1e-3",
    "t_xi_1e-6",
    "err_final",
    "err_max",
    "settle_1px",
    "ise",
    "u_peak",
    "tau_peak",
    "failed",
)


@dataclass(frozen=True)
class Combination:
    """One controller with one estimator (``None`` where the law uses none).

    Attributes
    ----------
    label : str
        The combination's name in the table (``law + estimator``).
    law : str
        The control law's registry name.
    estimator : str or None
        The estimator's registry name (``None`` where the law uses none).
    scenario : Scenario or ScenarioError
        The scenario it runs, or why it cannot run.
    """

    label: str
    law: str
    estimator: str | None
    scenario: Scenario | ScenarioError


def combinations(scenario: Scenario) -> list[Combination]:
    """Every law and estimator combination that applies to ``scenario``.

    The registry's laws in order, each law that uses an estimate with every
    estimator that puts it out (``law + form``; :func:`visctrl.registry.pairs`),
    each other law once (the identifier of ``scenario`` still runs beside it);
    laws that do not run on ``scenario.robot.model`` are left out.

    Parameters
    ----------
    scenario : Scenario
        The problem; its law and estimator are replaced in each combination.

    Examples
    --------
    >>> [c.label for c in combinations(Scenario.paper())][:2]
    ['algebraic-pi + paper', 'algebraic-pi + double-integral']
    """
    out = []
    for law in laws():
        if scenario.robot.model not in law.models:
            continue
        if not law.uses_estimate:
            sc = _variant(scenario, controller={"law": law.name})
            out.append(Combination(law.name, law.name, None, sc))
            continue
        for est in pairs(law):
            # A reset restarts a window, which only the windowed estimators have.
            reset = scenario.identifier.reset if est.windowed else "never"
            ident = {"form": est.name, "reset": reset}
            sc = _variant(scenario, controller={"law": law.name}, identifier=ident)
            out.append(Combination(f"{law.name} + {est.name}", law.name, est.name, sc))
    return out


def _variant(scenario: Scenario, **sections) -> Scenario | ScenarioError:
    # A combination the scenario cannot take (gains of the wrong length, say)
    # is reported in its row rather than stopping the comparison.
    try:
        return scenario.replace(**sections)
    except ScenarioError as err:
        return err


def settling_time(time: np.ndarray, value: np.ndarray, threshold: float) -> float | None:
    """First time from which ``value`` stays at or below ``threshold``; ``None`` if it ends above.

    Parameters
    ----------
    time : ndarray
        Sample times (s).
    value : ndarray
        The values at those times.
    threshold : float
        The bound to stay at or below.

    Examples
    --------
    >>> settling_time(np.array([0.0, 1.0, 2.0, 3.0]), np.array([5.0, 0.5, 2.0, 0.1]), 1.0)
    3.0
    """
    above = np.flatnonzero(~(np.asarray(value) <= threshold))
    if above.size == 0:
        return float(time[0])
    if above[-1] == len(time) - 1:
        return None
    return float(time[above[-1] + 1])


def _row(combo: Combination, result: Result | None, error: str | None) -> dict:
    row = dict.fromkeys(COLUMNS)
    row.update(
        combination=combo.label, law=combo.law, estimator=combo.estimator or "", failed=error or ""
    )
    if result is None or result.time.size < 2:
        return row
    m, s, t = result.metrics, result.signals, result.time
    if combo.estimator is not None:
        rel = xi_error(s, combo.scenario.camera.xi_at(t))
        row["t_xi_1e-3"] = settling_time(t, rel, 1e-3)
        row["t_xi_1e-6"] = settling_time(t, rel, 1e-6)
    row["settle_1px"] = settling_time(t, tracking_error(s), 1.0)
    for key in ("err_final", "err_max", "ise", "u_peak", "tau_peak"):
        row[key] = m.get(key)
    return row


def _run(combo: Combination, backend: str | None) -> tuple[Result | None, str | None]:
    if isinstance(combo.scenario, ScenarioError):
        return None, str(combo.scenario)
    try:
        return simulate(combo.scenario, backend=backend), None
    except SimulationError as err:
        return getattr(err, "partial", None), str(err)
    except ScenarioError as err:
        # Its loop cannot be built (a registered law whose block and values
        # disagree, say): that combination fails, the others run.
        return None, str(err)


def _fmt(value, spec=".3g") -> str:
    if value is None or value == "":
        return "—"
    if isinstance(value, str):
        return value
    return format(value, spec)


def markdown(rows: Sequence[dict], scenario: Scenario, total: int | None = None) -> str:
    """``comparison.md``: the rows as a Markdown table, with the scenario stated.

    With ``total`` (the combinations of the comparison) and fewer rows, it
    says that the table holds only those finished so far.
    """
    cam = scenario.camera
    head = (
        f"# Comparison: {scenario.robot.model} arm, theta = {cam.theta_deg:g} deg, "
        f"prior theta = {scenario.identifier.prior_theta_deg:g} deg, "
        f"{scenario.reference.shape} reference\n\n"
        "Times in s, errors in px (`settle 1 px`: from when the error stays below 1 px; "
        "`t xi 1e-3`: from when |xi_hat - xi|/|xi| stays below 1e-3; — : never, or not "
        "applicable). `u peak` (m/s) and `tau peak` (N m) are the largest norms of the "
        "command and of the torque vector, not a joint's torque (`tau_joint_peak` in a "
        "run's `metrics.json`).\n\n"
    )
    cols = [c for c in COLUMNS if c not in ("law", "estimator")]
    lines = ["| " + " | ".join(c.replace("_", " ") for c in cols) + " |"]
    lines.append("|" + "---|" * len(cols))
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[c]) for c in cols) + " |")
    if total is not None and len(rows) < total:
        head += f"**Incomplete: {len(rows)} of {total} combinations finished** (`status.json`).\n\n"
    return head + "\n".join(lines) + "\n"


def run_compare(
    scenario: Scenario,
    out: str | Path | Folder,
    *,
    backend: str | None = None,
    figures: bool = True,
    progress: bool = False,
) -> list[dict]:
    """Run every combination of :func:`combinations` and write the comparison.

    Writes ``comparison.csv`` and ``comparison.md`` after every combination
    (so an interrupted comparison keeps the ones it finished) and, with
    ``figures``, the overlaid figures of the finished ones (``docs/estimators.md``).
    A combination that fails (a singular Jacobian, say) keeps its row with the
    reason, and what it ran.

    Parameters
    ----------
    scenario : Scenario
        The problem; its law and estimator are replaced in each combination.
    out : str, pathlib.Path or Folder
        Output folder (made if missing).
    backend : str, optional
        The back end of every run (default: the scenario's), as for
        :func:`visctrl.simulate`.
    figures : bool
        Draw the overlaid figures too.
    progress : bool
        Report progress on standard error: a bar on a terminal, a line per
        combination otherwise.

    Returns
    -------
    list of dict
        The rows of ``comparison.csv``.
    """
    out = as_folder(out)
    combos = combinations(scenario)
    iterator = combos
    bar = progress and sys.stderr.isatty()
    if bar:
        from tqdm.auto import tqdm

        iterator = tqdm(combos, unit="run", desc="compare")
    runs, rows = [], []
    try:
        for k, combo in enumerate(iterator):
            result, error = _run(combo, backend)
            runs.append((combo, result))
            rows.append(_row(combo, result, error))
            _write_tables(out, rows, scenario, len(combos))
            if progress and not bar:
                state = f"failed: {error}" if error else "done"
                print(f"compare [{k + 1}/{len(combos)}] {combo.label}: {state}", file=sys.stderr)
    except BaseException as err:
        # Stopped (or failed): the tables of the runs finished are written;
        # a stopped command draws no figures, so that it stops at once.
        if figures and runs and not is_interrupt(err):
            _figures(runs, out)
        raise
    if figures and runs:
        _figures(runs, out)
    return rows


def _figures(runs, out: Folder) -> None:
    from ..plots.compare import plot_comparison

    plot_comparison(runs, out)


def _write_tables(out: Folder, rows: list[dict], scenario: Scenario, total: int) -> None:
    with out.open("comparison.csv", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(COLUMNS))
        writer.writeheader()
        writer.writerows(rows)
    out.write_text("comparison.md", markdown(rows, scenario, total))
