"""Sweeps of a scenario on the compiled back end: a grid of camera angles or random cameras."""

from __future__ import annotations

import csv
import json
import math
import time as _time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from .batch import BatchRun, compiled_for, run_batch
from .kinematics import SINGULARITY_TOL, kinematics_functions, reach_annulus
from .registry import law_names
from .scenario import REACH_MARGIN, Scenario, ScenarioError

__all__ = [
    "parse_laws",
    "parse_range",
    "theta_grid",
    "random_cases",
    "random_start",
    "run_sweep",
    "ROW_FIELDS",
]

#: Columns of ``runs.csv`` after the varied parameters.
ROW_FIELDS = ("law", "xi_rel_err_final", "err_final", "err_max", "ise", "converged", "error")


def parse_range(text: str, option: str, *, parts: int = 3) -> tuple[float, ...]:
    """``'A:B[:C]'`` as floats; a clear error naming ``option`` otherwise."""
    try:
        values = tuple(float(v) for v in text.split(":"))
    except ValueError:
        values = ()
    if len(values) != parts or not all(math.isfinite(v) for v in values):
        shape = ":".join(["START", "STOP", "STEP"][:parts] if parts == 3 else ["LO", "HI"])
        raise ScenarioError(f"{option}: expected {shape}, got {text!r}")
    return values


def parse_laws(text: str, option: str = "--law") -> list[str]:
    """``'LAW[,LAW...]'`` as a list of registered law names; a clear error naming ``option``.

    Examples
    --------
    >>> parse_laws("algebraic-pi, nominal-pi")
    ['algebraic-pi', 'nominal-pi']
    """
    laws = [law.strip() for law in text.split(",") if law.strip()]
    known = law_names()
    unknown = [law for law in laws if law not in known]
    if unknown or not laws:
        raise ScenarioError(
            f"{option}: unknown law {', '.join(map(repr, unknown)) or repr(text)}; "
            f"expected {', '.join(known)}"
        )
    return laws


def theta_grid(start: float, stop: float, step: float) -> np.ndarray:
    """Angles ``start, start + step, ...`` up to ``stop`` inclusive (degrees).

    Examples
    --------
    >>> theta_grid(-175, 180, 5).size
    72
    """
    if step <= 0 or stop < start:
        raise ScenarioError(f"--theta: need STOP >= START and STEP > 0, got {start}:{stop}:{step}")
    n = int(math.floor((stop - start) / step + 1e-9)) + 1
    return start + step * np.arange(n)


def random_start(scenario: Scenario, rng: np.random.Generator, *, tries: int = 10000) -> tuple:
    """A random start configuration from which the reference is reachable.

    Joint angles are uniform; a draw is kept when it is not near a singular
    configuration and the straight paths from its end point to every point of
    the reference path clear the workspace's inner rim by twice the reach
    margin (the image-space laws move the end point along near-straight
    paths, so one through the rim would cross a singular configuration).
    """
    arm = scenario.arm
    kin = kinematics_functions(arm.link_lengths)
    inner, outer = reach_annulus(arm.link_lengths)
    clearance = inner + 2 * REACH_MARGIN * outer
    period = scenario.reference.period
    goals = scenario.task_path(np.linspace(0.0, period, 64, endpoint=False))
    for _ in range(tries):
        q = rng.uniform(-math.pi, math.pi, arm.n)
        if kin.manipulability(q) < 100 * SINGULARITY_TOL:
            continue
        a = kin.position(q)
        if np.hypot(*a) > outer * (1 - 2 * REACH_MARGIN):
            continue
        d = goals - a[:, None]
        s = np.clip(-(a @ d) / np.maximum((d * d).sum(axis=0), 1e-300), 0.0, 1.0)
        nearest = a[:, None] + s * d
        if np.hypot(*nearest).min() >= clearance:
            return tuple(float(v) for v in q)
    raise ScenarioError("arm.q0: no reachable random start found")  # pragma: no cover


def random_cases(
    base: Scenario,
    n: int,
    seed: int,
    *,
    scale_range: tuple[float, float] = (50_000.0, 100_000.0),
    depth_range: tuple[float, float] = (1.0, 2.0),
) -> tuple[list[str], list[dict]]:
    """``n`` random cameras and start configurations of ``base``.

    ``theta`` is uniform on ``(-180, 180]`` degrees, ``scale`` and ``depth``
    uniform on their ranges, the start from :func:`random_start`.

    Returns
    -------
    varied, overrides
        The names of the varied parameters and one override mapping per run.
    """
    if n < 1:
        raise ScenarioError(f"--random: need at least one run, got {n}")
    if base.camera.alpha is not None:
        raise ScenarioError(
            "--random: varies scale and depth, so the scenario's camera must be given by its "
            "physical parameters, not alpha"
        )
    lo, hi = scale_range
    if not 0 < lo <= hi:
        raise ScenarioError(f"--scale-range: need 0 < LO <= HI, got {lo}:{hi}")
    dlo, dhi = depth_range
    if not base.camera.focal_length < dlo <= dhi:
        raise ScenarioError(
            f"--depth-range: need focal_length ({base.camera.focal_length:g} m) < LO <= HI, "
            f"got {dlo}:{dhi}"
        )
    rng = np.random.default_rng(seed)
    varied = ["theta_deg", "scale", "depth"] + [f"q0_{i}" for i in range(base.arm.n)]
    overrides = []
    for _ in range(n):
        theta = 180.0 - 360.0 * rng.random()  # (-180, 180]
        scale, depth = rng.uniform(lo, hi), rng.uniform(dlo, dhi)
        q0 = random_start(base, rng)
        overrides.append(
            {
                "camera": {"theta_deg": theta, "scale": scale, "depth": depth},
                "arm": {"q0": q0},
            }
        )
    return varied, overrides


def _varied_values(override: Mapping, varied: Sequence[str]) -> dict:
    flat = {}
    for section in override.values():
        for k, v in section.items():
            if k == "q0":
                flat.update({f"q0_{i}": x for i, x in enumerate(v)})
            else:
                flat[k] = v
    return {k: flat.get(k) for k in varied}


def _row(run: BatchRun, override: Mapping, varied, law: str, tol: float) -> dict:
    row = {"index": run.index, **_varied_values(override, varied), "law": law}
    m = run.metrics or {}
    for key in ("xi_rel_err_final", "err_final", "err_max", "ise"):
        row[key] = m.get(key, float("nan"))
    good = run.ok and math.isfinite(row["err_final"]) and row["err_final"] <= tol
    row["converged"] = "yes" if good else "no"
    row["error"] = run.error or ""
    return row


def _run_local(base, overrides, *, chunk, progress, on_rows, row_of):
    rows = []

    def emit(done):
        new = [row_of(r, overrides[r.index]) for r in done]
        rows.extend(new)
        on_rows(new)

    run_batch(
        compiled_for(base), overrides, base=base, chunk=chunk, progress=progress, on_chunk=emit
    )
    return sorted(rows, key=lambda r: r["index"])


def _remote_chunk(base: Scenario, start: int, overrides: list, chunk: int) -> list[BatchRun]:
    """Run part of a sweep on a Dask worker (one compiled loop per worker process)."""
    compiled = compiled_for(base)
    runs = run_batch(compiled, overrides, base=base, chunk=chunk, threads=1)
    for r in runs:
        r.index += start
        r.scenario = None
    return runs


def _run_dask(base, overrides, *, chunk, progress, on_rows, row_of, scheduler):
    try:
        from dask.distributed import Client, as_completed
    except ImportError:
        raise ScenarioError(
            "--scheduler: needs Dask distributed (pip install 'visctrl[dask]')"
        ) from None
    try:
        client = scheduler if not isinstance(scheduler, str) else Client(scheduler)
    except (OSError, ValueError, TypeError) as err:
        raise ScenarioError(f"--scheduler: cannot connect to {scheduler!r} ({err})") from None
    try:
        futures = [
            client.submit(_remote_chunk, base, s, overrides[s : s + chunk], chunk, pure=False)
            for s in range(0, len(overrides), chunk)
        ]
        bar = None
        if progress:
            from tqdm.auto import tqdm

            bar = tqdm(total=len(overrides), unit="run", desc="sweep")
        rows = []
        for fut in as_completed(futures):
            runs = fut.result()
            chunk_rows = [row_of(r, overrides[r.index]) for r in runs]
            rows.extend(chunk_rows)
            on_rows(chunk_rows)
            if bar is not None:
                bar.update(len(runs))
        if bar is not None:
            bar.close()
    finally:
        if isinstance(scheduler, str):
            client.close()
    return sorted(rows, key=lambda r: r["index"])


def run_sweep(
    base: Scenario,
    overrides: Sequence[Mapping],
    varied: Sequence[str],
    out: str | Path,
    *,
    tol: float = 1e-3,
    chunk: int = 64,
    scheduler=None,
    progress: bool = False,
    figures: bool = True,
    describe: Mapping | None = None,
    laws: Sequence[str] | None = None,
) -> dict:
    """Run every override of ``base`` on the compiled back end and write the sweep.

    Writes ``runs.csv`` (one row per run, appended as chunks finish, then
    sorted), ``summary.json`` and, unless ``figures`` is false, the final error
    against ``theta`` and the histogram of final errors.

    Parameters
    ----------
    base : Scenario
        The scenario varied.
    overrides : sequence of mapping
        Section overrides, one per run.
    varied : sequence of str
        Names of the varied parameters (columns of ``runs.csv``).
    out : path
        Output folder.
    tol : float
        A run has converged when its final error is at most ``tol`` px.
    chunk : int
        Runs per batch call (and per Dask task).
    scheduler : str or dask.distributed.Client, optional
        Send chunks to this Dask cluster instead of running locally.
    laws : sequence of str, optional
        Run the whole sweep once per control law (default: the scenario's);
        rows are numbered law after law.

    Returns
    -------
    dict
        The summary written to ``summary.json``.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fields = ["index", *varied, *ROW_FIELDS]
    path = out / "runs.csv"
    laws = list(laws) if laws else [base.controller.law]
    fh = path.open("w", newline="")
    writer = csv.DictWriter(fh, fieldnames=fields)
    writer.writeheader()

    def on_rows(rows):
        writer.writerows(rows)
        fh.flush()

    start = _time.perf_counter()
    rows = []
    try:
        for k, law in enumerate(laws):
            law_base = base.replace(controller={"law": law})
            offset = k * len(overrides)

            def row_of(run, override, law=law, offset=offset):
                row = _row(run, override, varied, law, tol)
                row["index"] += offset
                return row

            kwargs = dict(chunk=chunk, progress=progress, on_rows=on_rows, row_of=row_of)
            if scheduler is None:
                rows += _run_local(law_base, overrides, **kwargs)
            else:
                rows += _run_dask(law_base, overrides, scheduler=scheduler, **kwargs)
    finally:
        fh.close()
    wall = _time.perf_counter() - start
    write_rows(path, rows, fields)
    summary = summarize(rows, tol=tol, wall_s=wall)
    summary.update(describe or {})
    (out / "summary.json").write_text(json.dumps(_json_safe(summary), indent=2) + "\n")
    if figures:
        from .plots import plot_sweep

        plot_sweep(rows, out, tol=tol)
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


def write_rows(path: Path, rows: list[dict], fields: Sequence[str]) -> None:
    """Write ``runs.csv`` in run order."""
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(fields))
        writer.writeheader()
        writer.writerows(sorted(rows, key=lambda r: r["index"]))


def summarize(rows: list[dict], *, tol: float, wall_s: float) -> dict:
    """Counts and spreads of a sweep, by law."""
    out: dict = {"runs": len(rows), "tol_px": tol, "wall_s": wall_s, "backend": "compiled"}
    by_law: dict = {}
    for law in sorted({r["law"] for r in rows}):
        rs = [r for r in rows if r["law"] == law]
        errs = np.array([r["err_final"] for r in rs], dtype=float)
        ok = np.isfinite(errs)
        by_law[law] = {
            "runs": len(rs),
            "converged": sum(r["converged"] == "yes" for r in rs),
            "failed": sum(bool(r["error"]) for r in rs),
            "err_final_max": float(errs[ok].max()) if ok.any() else None,
            "err_final_median": float(np.median(errs[ok])) if ok.any() else None,
            "xi_rel_err_final_max": float(
                np.nanmax([r["xi_rel_err_final"] for r in rs]) if ok.any() else float("nan")
            ),
        }
    out["by_law"] = by_law
    out["converged"] = sum(v["converged"] for v in by_law.values())
    out["failed"] = sum(v["failed"] for v in by_law.values())
    return out
