"""A result folder read back as a :class:`~visctrl.Result`."""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import ResultFolderError, ScenarioError
from ..result import Result
from ..scenario.spec import Scenario
from .folders import METRICS_FILE, STATUS_FILE

__all__ = ["ResultFolderError", "load_result", "SIGNALS_FILE", "STATES_FILE", "SCENARIO_FILE"]

#: A run's output signals: a ``time`` column, then one column per signal name.
SIGNALS_FILE = "signals.csv"
#: A run's states, laid out as :data:`SIGNALS_FILE` (one column per state label).
STATES_FILE = "states.csv"
#: The scenario that was run, as :meth:`Scenario.to_dict` has it.
SCENARIO_FILE = "scenario.json"


def load_result(folder: str | os.PathLike) -> Result:
    """The :class:`Result` of the run whose folder ``visctrl simulate`` wrote.

    Reads ``signals.csv``, ``states.csv``, ``metrics.json`` and
    ``scenario.json`` (``visctrl.io.write_run``); the values are those
    of the run exactly (the tables are written to 17 significant digits).  A
    case folder of ``visctrl reproduce`` (``out/kinematic``) is one run too.

    Incomplete results (a run that failed or was interrupted, as
    ``status.json`` or ``metrics.json`` says, or a folder missing one of the
    files other than ``signals.csv``) are loaded as far as they go, with
    ``success = False``, the reason in ``message`` and a ``RuntimeWarning``.
    A folder written before states were kept has no ``states.csv``: its result
    has no states (and is not marked incomplete for that).

    Parameters
    ----------
    folder : str or path
        The run's result folder.

    Returns
    -------
    Result

    Raises
    ------
    ResultFolderError
        If ``folder`` is not a folder, holds no ``signals.csv`` (it is then not
        one run's results: the message names the run folders inside, or why
        the run wrote none), or a file in it cannot be read as a run's.

    Examples
    --------
    >>> import tempfile, visctrl
    >>> from visctrl.io.writers import write_run
    >>> resp = visctrl.simulate(visctrl.Scenario.paper().replace(simulation={"duration": 0.05}))
    >>> out = write_run(resp, tempfile.mkdtemp(), figures=False)
    >>> back = visctrl.load_result(out)
    >>> bool((back.signals["xs[0]"] == resp.signals["xs[0]"]).all()), back.scenario == resp.scenario
    (True, True)
    """
    path = Path(folder)
    if not path.is_dir():
        what = "does not exist" if not path.exists() else "is not a folder"
        raise ResultFolderError(f"{path}: {what}; give a run's result folder")
    status = _status(path)
    if not (path / SIGNALS_FILE).is_file():
        raise ResultFolderError(_not_a_run(path, status))
    time, signals = _table(path / SIGNALS_FILE)
    missing = []
    states = {}
    if (path / STATES_FILE).is_file():
        t_states, states = _table(path / STATES_FILE)
        if not np.array_equal(t_states, time):
            raise ResultFolderError(
                f"{path / STATES_FILE}: its times are not those of {SIGNALS_FILE}"
            )
    metrics = _json(path / METRICS_FILE, missing)
    if not isinstance(metrics, dict):
        raise ResultFolderError(f"{path / METRICS_FILE}: expected a JSON object of metrics")
    data = _json(path / SCENARIO_FILE, missing)
    try:
        scenario = None if data is None else Scenario.from_dict(data)
    except ScenarioError as err:
        raise ResultFolderError(f"{path / SCENARIO_FILE}: {err}") from None
    reasons = []
    if status is not None and not status.get("complete", True):
        reasons.append(str(status.get("reason") or "marked incomplete"))
    elif "failed" in metrics:
        reasons.append(str(metrics["failed"]))
    if missing:
        reasons.append(f"no {' or '.join(missing)}")
    message = "; ".join(reasons) or None
    if message:
        warnings.warn(
            f"{path}: incomplete results ({message}); loaded what is there",
            RuntimeWarning,
            stacklevel=2,
        )
    return Result(time, signals, states, metrics, scenario, success=not message, message=message)


def _status(path: Path) -> dict | None:
    """The folder's ``status.json`` (a case's is its parent's), or None."""
    for where in (path, path.parent):
        if (where / STATUS_FILE).is_file():
            status = _json(where / STATUS_FILE, [])
            return status if isinstance(status, dict) else None
    return None


def _not_a_run(path: Path, status: dict | None) -> str:
    runs = sorted(p.name for p in path.iterdir() if (p / SIGNALS_FILE).is_file())
    if runs:
        return (
            f"{path}: no {SIGNALS_FILE}; it holds several runs, load one of its folders "
            f"({', '.join(runs)})"
        )
    if status is not None and not status.get("complete", True):
        return (
            f"{path}: no {SIGNALS_FILE}; the run kept no signals "
            f"({status.get('reason') or 'incomplete'})"
        )
    return f"{path}: no {SIGNALS_FILE}, so it is not the result folder of a run"


def _json(path: Path, missing: list):
    """``path``'s JSON (None, and its name put in ``missing``, where there is no such file)."""
    if not path.is_file():
        missing.append(path.name)
        return {} if path.name == METRICS_FILE else None
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise ResultFolderError(f"{path}: not readable as JSON ({err})") from None


def _table(path: Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``(time, columns by name)`` of a table :func:`visctrl.io.write_signals` wrote."""
    try:
        with open(path) as fh:
            names = fh.readline().strip().split(",")
            if names[0] != "time" or len(set(names)) != len(names):
                raise ResultFolderError(
                    f"{path}: its first line must name a time column, then each column once"
                )
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # a table of no rows
                data = np.loadtxt(fh, delimiter=",", ndmin=2)
    except (OSError, UnicodeDecodeError, ValueError) as err:
        if isinstance(err, ResultFolderError):
            raise
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ResultFolderError(f"{path}: not a table of numbers ({first})") from None
    if data.size == 0:
        data = np.zeros((0, len(names)))
    if data.shape[1] != len(names):
        raise ResultFolderError(
            f"{path}: {data.shape[1]} columns of numbers under {len(names)} names"
        )
    return data[:, 0].copy(), {n: data[:, i].copy() for i, n in enumerate(names[1:], 1)}
