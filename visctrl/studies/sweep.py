"""Sweeps of a scenario on the compiled back end: a grid of camera angles or random cameras.

A sweep streams: its runs are generated as they are needed
(:func:`theta_cases`, :func:`random_cases`), evaluated a chunk at a time,
locally or on a Dask cluster, and written to ``runs.csv`` as each chunk
finishes.  What is kept in memory besides one chunk is the running summary:
counts per law, maxima, and the final error (and camera angle) of each run as
``float32``, for the median and the figures, which is 4 to 8 bytes per run.
"""

from __future__ import annotations

import csv
import json
import math
import sys
import time as _time
from collections.abc import Iterable, Mapping, Sequence
from itertools import islice
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..interrupts import interrupt_reason, interrupts_held, is_interrupt, watching
from ..registry.entries import get_law, law_names
from ..run.batch import BatchRun, compiled_for, run_batch
from ..safedir import Folder, as_folder
from ..scenario.bounds import check_count, check_seconds
from ..scenario.camera import SETTLED_PX
from ..scenario.spec import Scenario
from .cases import (
    LIMIT,
    RANGE_THIRDS,
    SweepCases,
    camera_ranges,
    random_cases,
    random_start,
    run_seed,
    theta_cases,
    theta_count,
    theta_grid,
)
from .cluster import CONNECT_TIMEOUT, WORKER_TIMEOUT, TaskStalled, WorkerTimeout, connect, run_tasks
from .cluster import close as _close_client

__all__ = [
    "parse_laws",
    "parse_range",
    "theta_count",
    "theta_grid",
    "theta_cases",
    "random_cases",
    "run_seed",
    "RANGE_THIRDS",
    "camera_ranges",
    "random_start",
    "SweepCases",
    "connect",
    "run_sweep",
    "default_tol",
    "TOL",
    "WorkerTimeout",
    "ROW_FIELDS",
    "FRAME_FIELDS",
    "LIMIT",
]

#: A run seen by a camera without noise has converged when its final error is
#: at most this (px): the tuning's settled error by default.
TOL = SETTLED_PX


def default_tol(scenario: Scenario) -> float:
    """A sweep's tolerance by default: the camera's ``settled_px``.

    That is :data:`TOL`, or ``NOISE_BAND`` times a noisy camera's spread (its
    noise and rounding), whose error settles to a band set by them rather than
    to zero; the same band as the tuning's settled error by default.

    Parameters
    ----------
    scenario : Scenario
        The sweep's base scenario.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper()
    >>> default_tol(s), default_tol(s.replace(camera={"frame_rate": 60.0, "noise_px": 0.5}))
    (0.05, 1.5)
    """
    return scenario.camera.settled_px


#: Columns of ``runs.csv`` after the index and the varied parameters.
ROW_FIELDS = ("law", "xi_rel_err_final", "err_final", "err_max", "ise", "converged", "error")

#: Further columns of a sampled sweep: the frames each run lost and refused.
FRAME_FIELDS = ("frames_dropped", "frames_rejected")


#: Times a Dask chunk that raised is run again before its runs are reported failed.
RETRIES = 2

#: Seconds between progress lines when standard error is not a terminal.
PROGRESS_EVERY = 10.0


def parse_range(text: str, option: str, *, parts: int = 3) -> tuple[float, ...]:
    """``'A:B[:C]'`` as floats; a clear error naming ``option`` otherwise.

    Parameters
    ----------
    text : str
        ``'A:B:C'`` (or ``'A:B'`` with ``parts=2``).
    option : str
        The option's name, for the message.
    parts : int
        How many numbers to expect.
    """
    try:
        values = tuple(float(v) for v in text.split(":"))
    except ValueError:
        values = ()
    if len(values) != parts or not all(math.isfinite(v) for v in values):
        shape = ":".join(["START", "STOP", "STEP"][:parts] if parts == 3 else ["LO", "HI"])
        raise UsageError(f"{option}: expected {shape}, got {text!r}")
    return values


def parse_laws(text: str, option: str = "--law") -> list[str]:
    """``'LAW[,LAW...]'`` as a list of registered law names; a clear error naming ``option``.

    Parameters
    ----------
    text : str
        Law names separated by commas.
    option : str
        The option's name, for the message.

    Examples
    --------
    >>> parse_laws("algebraic-pi, nominal-pi")
    ['algebraic-pi', 'nominal-pi']
    """
    laws = [law.strip() for law in text.split(",")]
    if "" in laws and laws != [""]:
        raise UsageError(f"{option}: an empty name in {text!r}; separate laws by one comma")
    twice = sorted({law for law in laws if laws.count(law) > 1})
    if twice:
        raise UsageError(f"{option}: {', '.join(map(repr, twice))} named twice")
    known = law_names()
    unknown = [law for law in laws if law not in known]
    if unknown or not laws:
        raise UsageError(
            f"{option}: unknown law {', '.join(map(repr, unknown)) or repr(text)}; "
            f"expected {', '.join(known)}"
        )
    return laws


# ----------------------------------------------------------------------------- rows
def _varied_values(override: Mapping, varied: Sequence[str]) -> dict:
    flat = {}
    for section in override.values():
        for k, v in section.items():
            if k == "q0":
                flat.update({f"q0_{i}": x for i, x in enumerate(v)})
            else:
                flat[k] = v
    return {k: flat.get(k) for k in varied}


def _row(
    run, override: Mapping, varied, law: str, tol: float, frames: bool = False, xi: bool = True
) -> dict:
    row = {"index": run.index, **_varied_values(override, varied), "law": law}
    m = run.metrics or {}
    for key in ("xi_rel_err_final", "err_final", "err_max", "ise"):
        row[key] = m.get(key, float("nan"))
    if not xi:  # a law that uses no estimate: the identifier's error is not the law's
        row["xi_rel_err_final"] = ""
    if frames:
        row.update({key: m.get(key, "") for key in FRAME_FIELDS})
    good = run.ok and math.isfinite(row["err_final"]) and row["err_final"] <= tol
    row["converged"] = "yes" if good else "no"
    row["error"] = run.error or ""
    return row


class _LawTally:
    """The running figures of one law: counts, maxima, and float32 final errors by run."""

    def __init__(self, n: int, theta: bool):
        self.runs = self.converged = self.failed = 0
        self.err_max = self.xi_max = -math.inf
        self.err = np.full(n, np.nan, dtype=np.float32)
        self.theta = np.full(n, np.nan, dtype=np.float32) if theta else None

    def add(self, i: int, row: dict) -> None:
        self.runs += 1
        self.converged += row["converged"] == "yes"
        self.failed += bool(row["error"])
        err, xi = row["err_final"], row["xi_rel_err_final"]
        if math.isfinite(err):
            self.err[i] = err
            self.err_max = max(self.err_max, err)
        if xi != "" and math.isfinite(xi):
            self.xi_max = max(self.xi_max, xi)
        if self.theta is not None and row["theta_deg"] is not None:
            self.theta[i] = row["theta_deg"]

    def summary(self) -> dict:
        finite = self.err[np.isfinite(self.err)]
        return {
            "runs": self.runs,
            "converged": self.converged,
            "unconverged": self.runs - self.converged - self.failed,
            "failed": self.failed,
            "err_final_max": self.err_max if finite.size else None,
            "err_final_median": float(np.median(finite)) if finite.size else None,
            "xi_rel_err_final_max": self.xi_max if self.xi_max > -math.inf else None,
        }


class _Tally:
    """``runs.csv`` written as chunks finish, and the summary kept as running figures."""

    def __init__(self, fh, fields, laws, n, varied, tol, estimators=None):
        self.fh = fh
        # Each law's estimator: the scenario's, or the one that gives what the law reads.
        self.estimators = dict(estimators or {})
        self.writer = csv.DictWriter(fh, fieldnames=fields)
        self.writer.writeheader()
        fh.flush()
        self.n, self.varied, self.tol = n, varied, tol
        self.frames = FRAME_FIELDS[0] in fields
        self.by_law = {law: _LawTally(n, "theta_deg" in varied) for law in laws}

    @property
    def runs(self) -> int:
        return sum(t.runs for t in self.by_law.values())

    def add(self, k: int, law: str, start: int, part: list, runs: list) -> None:
        """Write and count the runs of a chunk: ``part[j]`` is run ``start + j`` of law ``k``."""
        rows = []
        xi = get_law(law).uses_estimate
        for r in runs:
            j = r.index
            r.index = k * self.n + start + j
            rows.append(_row(r, part[j], self.varied, law, self.tol, self.frames, xi))
        with interrupts_held():  # so that runs.csv and the counts agree
            self.writer.writerows(rows)
            self.fh.flush()
            tally = self.by_law[law]
            for r in rows:
                tally.add(r["index"] - k * self.n, r)

    def summary(self, *, wall_s: float, complete: bool, reason: str | None) -> dict:
        by_law = {law: t.summary() for law, t in self.by_law.items()}
        for law, form in self.estimators.items():
            by_law[law]["estimator"] = form
        out: dict = {
            "complete": complete,
            "reason": reason,
            "runs": self.runs,
            "planned": self.n * len(by_law),
        }
        for key in ("converged", "unconverged", "failed"):
            out[key] = sum(v[key] for v in by_law.values())
        out.update({"tol_px": self.tol, "wall_s": wall_s, "backend": "compiled"})
        out["by_law"] = by_law
        return out

    def figure_data(self) -> dict:
        return {law: {"theta_deg": t.theta, "err_final": t.err} for law, t in self.by_law.items()}


class _Progress:
    """A bar on a terminal; otherwise a line every :data:`PROGRESS_EVERY` seconds."""

    def __init__(self, total: int, enabled: bool):
        self.total, self.done = total, 0
        self.start = self.last = _time.monotonic()
        self.bar = None
        self.lines = enabled and not sys.stderr.isatty()
        if enabled and not self.lines:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="run", desc="sweep")

    def update(self, k: int) -> None:
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
        elif self.lines and _time.monotonic() - self.last >= PROGRESS_EVERY:
            self.last = now = _time.monotonic()
            rate = self.done / max(now - self.start, 1e-9)
            left = (self.total - self.done) / rate if rate > 0 else math.inf
            self.note(
                f"{self.done}/{self.total} runs ({100 * self.done / self.total:.0f}%), "
                f"{now - self.start:.0f} s, about {left:.0f} s left"
            )

    def note(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(f"visctrl sweep: {text}", file=sys.stderr)
        else:
            print(f"visctrl sweep: {text}", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ----------------------------------------------------------------------------- running
def _chunks(bases: Sequence[Scenario], laws, overrides: Iterable, chunk: int):
    """``(k, law, law_base, start, part)`` for each chunk, law after law, generated lazily."""
    for k, (law, law_base) in enumerate(zip(laws, bases, strict=True)):
        items = iter(overrides)
        start = 0
        while part := list(islice(items, chunk)):
            yield k, law, law_base, start, part
            start += len(part)


def _remote_chunk(base: Scenario, part: list) -> list:
    """Run one chunk on a Dask worker (one compiled loop per worker process, one thread).

    The runs are indexed from 0 within the chunk and come back without their
    scenarios.
    """
    runs = run_batch(compiled_for(base), part, base=base, chunk=len(part), threads=1)
    for r in runs:
        r.scenario = None
    return runs


def _tally_chunk(tally: _Tally, bar: _Progress, k: int, law: str, read: dict, runs: list) -> None:
    """Write and count a chunk of law ``k``'s batch (``runs``, indexed in the batch).

    ``read`` holds the overrides read so far by index; the chunk's are taken out.
    """
    start = runs[0].index
    part = [read.pop(r.index) for r in runs]
    for r in runs:
        r.index -= start
        r.scenario = None
    tally.add(k, law, start, part, runs)
    bar.update(len(runs))


def _run_local(bases, laws, overrides, chunk: int, tally: _Tally, bar: _Progress) -> None:
    """Each law's runs as one batch: its per-run work overlaps the runs of the chunk before."""
    for k, (law, law_base) in enumerate(zip(laws, bases, strict=True)):
        read: dict[int, Mapping] = {}

        def cases(read=read):
            for i, override in enumerate(overrides):
                read[i] = override  # for the row of runs.csv, once the run is done
                yield override

        def done(runs, k=k, law=law, read=read):
            _tally_chunk(tally, bar, k, law, read, runs)

        run_batch(
            compiled_for(law_base),
            cases(),
            base=law_base,
            chunk=chunk,
            on_chunk=done,
            collect=False,
        )


def _failed_chunk(part: list, err: BaseException) -> list:

    if type(err).__name__ == "KilledWorker":
        reason = f"a Dask worker died running this chunk, on every try (KilledWorker: {err})"
    elif isinstance(err, TaskStalled):
        reason = f"this chunk was not run: {err}"
    else:
        reason = f"the Dask task of this chunk failed ({type(err).__name__}: {err})"
    reason = " ".join(reason.split())
    return [BatchRun(j, None, None, reason) for j in range(len(part))]


def _run_dask(chunks, tally: _Tally, bar: _Progress, client, *, retries, worker_timeout) -> None:
    def tasks():
        for k, law, law_base, start, part in chunks:
            yield (k, law, start, part), (law_base, part)

    def done(tag, runs, err):
        k, law, start, part = tag
        tally.add(k, law, start, part, runs if err is None else _failed_chunk(part, err))
        bar.update(len(part))

    def name(tag):  # by the index column of runs.csv
        k, law, start, part = tag
        first = k * tally.n + start
        return f"the chunk of runs {first}-{first + len(part) - 1} ({law})"

    try:
        run_tasks(
            client,
            _remote_chunk,
            tasks(),
            done,
            retries=retries,
            worker_timeout=worker_timeout,
            name=name,
            note=bar.note,
        )
    except WorkerTimeout as err:
        kept = " (their rows are in runs.csv)" if tally.runs else ""
        stopped = f"stopped after {tally.runs} of {bar.total} runs{kept}"
        raise WorkerTimeout(f"{err}; {stopped}") from None


def run_sweep(
    base: Scenario,
    overrides: Iterable[Mapping],
    varied: Sequence[str],
    out: str | Path | Folder,
    *,
    tol: float | None = None,
    chunk: int = 64,
    scheduler=None,
    progress: bool = False,
    figures: bool = True,
    describe: Mapping | None = None,
    laws: Sequence[str] | None = None,
    worker_timeout: float = WORKER_TIMEOUT,
    retries: int = RETRIES,
    connect_timeout: float = CONNECT_TIMEOUT,
) -> dict:
    """Run every override of ``base`` on the compiled back end and write the sweep.

    Writes ``runs.csv``, one row per run, appended and flushed as each chunk
    finishes: in index order when run locally, in the order chunks finish on
    a Dask cluster (the ``index`` column gives each row's place; sort on it).
    Then ``summary.json`` and, unless ``figures`` is false, the final error
    against ``theta`` and the histogram of final errors.

    Memory does not grow with the number of runs apart from the running
    summary's ``float32`` final error (and ``theta``) of each run, from which
    the median and the figures come (the median is that of these ``float32``
    values, so within 1e-7 relative of the exact one).

    A sweep cut short (Ctrl-C, an error, no Dask worker left) still writes
    ``summary.json``, with ``"complete": false``, the reason and the counts of
    the runs finished, which are those of ``runs.csv``; then the exception is
    raised again.

    Parameters
    ----------
    base : Scenario
        The scenario varied.
    overrides : iterable of mapping
        Section overrides, one per run, with a length: a list, or the cases
        of :func:`theta_cases` or :func:`random_cases`, read as the runs go.
        With several laws it is read once per law.
    varied : sequence of str
        Names of the varied parameters (columns of ``runs.csv``).
    out : path or visctrl.safedir.Folder
        Output folder (made if missing).
    tol : float, optional
        A run has converged when its final error is at most ``tol`` px;
        default :func:`default_tol` of ``base``.
    chunk : int
        Runs per batch call (and per Dask task).
    scheduler : str or dask.distributed.Client, optional
        Send chunks to this Dask cluster instead of running locally; an
        address is connected to (within ``connect_timeout`` seconds) before
        anything is written.
    progress : bool
        Report progress on standard error: a bar on a terminal, else a line
        every ten seconds.
    figures : bool
        Write the figures (not for a sweep cut short).
    describe : mapping, optional
        Added to the summary (the options of the sweep).
    laws : sequence of str, optional
        Run the whole sweep once per control law (default: the scenario's);
        rows are numbered law after law.
    worker_timeout : float
        With Dask: stop (:class:`WorkerTimeout`) when no worker has been
        connected for this many seconds; and submit again a chunk that no
        live worker computed for this long (held by the scheduler where
        nothing runs it, or its result lost and not to be fetched), see
        :func:`visctrl.studies.run_tasks`.
    retries : int
        With Dask: times a chunk whose task raised, or that no worker
        computed, is run again.  A chunk whose worker died is run again on
        another one by the scheduler, up to its
        ``distributed.scheduler.allowed-failures``; a chunk that fails any of
        these ways is reported as failed runs, with the reason.
    connect_timeout : float
        With a scheduler's address: seconds to wait for the connection.

    Returns
    -------
    dict
        The summary written to ``summary.json``: ``runs`` (finished) =
        ``converged`` + ``unconverged`` + ``failed``, overall and in
        ``by_law``.

    Raises
    ------
    WorkerTimeout
        If no Dask worker was left for ``worker_timeout`` seconds.

    Examples
    --------
    >>> import tempfile, visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.2})
    >>> varied, cases = theta_cases(0, 90, 45)
    >>> out = tempfile.mkdtemp()
    >>> run_sweep(s, cases, varied, out, tol=10.0, figures=False)["runs"]
    3
    """
    if not hasattr(overrides, "__len__"):
        raise TypeError("overrides: needs a length (a list, or the cases of theta_cases)")
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk: must be an int >= 1, got {chunk!r}")
    check_count("chunk", chunk, "max_batch", "runs in one call")
    tol = default_tol(base) if tol is None else tol
    check_seconds("--worker-timeout", worker_timeout, error=UsageError)
    laws = list(laws) if laws else [base.controller.law]
    if len(laws) > 1 and iter(overrides) is overrides:
        raise TypeError("overrides: an iterator is read once; pass a list for several laws")
    # Every law's scenario before the folder: a law that cannot run makes none.
    bases = [base.with_law(law) for law in laws]
    n = len(overrides)
    client = scheduler
    if isinstance(scheduler, str):
        client = connect(scheduler, timeout=connect_timeout)
    try:
        out = as_folder(out)
        fields = ["index", *varied, *ROW_FIELDS]
        if base.camera.sampled:
            fields += FRAME_FIELDS
        start = _time.perf_counter()
        bar = _Progress(n * len(laws), progress)
        with out.open("runs.csv", newline="") as fh:
            forms = {
                law: b.identifier.form
                for law, b in zip(laws, bases, strict=True)
                if get_law(law).uses_estimate  # a law that reads no estimate runs with none
            }
            tally = _Tally(fh, fields, laws, n, list(varied), tol, forms)
            try:
                # Out of the watched block before the summary is written: an
                # interrupt stops the runs, not the writing of what they did.
                with watching():
                    if client is None:
                        _run_local(bases, laws, overrides, chunk, tally, bar)
                    else:
                        _run_dask(
                            _chunks(bases, laws, overrides, chunk),
                            tally,
                            bar,
                            client,
                            retries=retries,
                            worker_timeout=worker_timeout,
                        )
            except BaseException as err:
                reason = interrupt_reason() if is_interrupt(err) else str(err)
                _write_summary(out, tally, start, describe, False, reason or type(err).__name__)
                raise
            finally:
                bar.close()
    finally:
        if isinstance(scheduler, str):
            _close_client(client)
    summary = _write_summary(out, tally, start, describe, True, None)
    if figures and tally.runs:
        from ..plots.sweep import plot_sweep

        plot_sweep(tally.figure_data(), out, tol=tol, joined=list(varied) == ["theta_deg"])
    return summary


def _write_summary(out: Folder, tally: _Tally, start, describe, complete, reason) -> dict:
    summary = tally.summary(wall_s=_time.perf_counter() - start, complete=complete, reason=reason)
    summary.update(describe or {})
    out.write_text("summary.json", json.dumps(_json_safe(summary), indent=2) + "\n")
    return summary


def _json_safe(value):
    """NaN and infinities are not JSON: write them as null."""
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
