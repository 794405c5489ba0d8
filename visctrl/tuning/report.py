"""What a tuning writes and says: ``tuned.toml``, ``tune.json``, ``tune.md`` and its diagnostics.

:func:`write_tune` tunes and writes the result folder; :func:`tune_report` is
``tune.md``; :func:`scenario_toml` writes a scenario that loads back equal.
:func:`tune_summary`, :func:`tune_warnings` and :func:`tune_failure` read a
result as the ``visctrl tune`` command reports it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from ..errors import SolverError
from ..interrupts import interrupts_held
from ..safedir import as_folder
from ..scenario.spec import Scenario
from .check import PEAK_KEYS
from .options import TuneOptions, TuneResult
from .problem import DEFAULT_ERR_FINAL, NOISE_ERR_FACTOR, TuneProblem
from .tuner import GainTuner

__all__ = [
    "write_tune",
    "tune_report",
    "exchange_section",
    "scenario_toml",
    "tune_summary",
    "tune_warnings",
    "tune_failure",
    "limit_excess",
    "unbounded",
    "RUNAWAY_STATUS",
    "SETTLED_PX",
]

#: How ``tune.md`` writes each limited quantity (escaped for a table) and its unit.
_LIMIT_TEXT = {
    "tau": ("\\|τ_i\\|", "N m"),
    "dq": ("\\|dq_i\\|", "rad/s"),
    "u": ("\\|u\\|", "m/s"),
    "err_final": ("settled error", "px"),
    "damping": ("damping ratio ζ_i", ""),
}

#: Limits that bound their quantity from below (a damping ratio): the excess
#: is how far short of it the quantity falls.
_LOWER_BOUNDS = ("damping",)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    if isinstance(value, (tuple, list)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, Mapping):  # a camera jump: an inline table, unset keys left out
        items = (f"{k} = {_toml_value(v)}" for k, v in value.items() if v is not None)
        return "{" + ", ".join(items) + "}"
    raise TypeError(f"no TOML form for {type(value).__name__}")


def scenario_toml(scenario: Scenario, header: str = "") -> str:
    """``scenario`` as a TOML file that :func:`visctrl.load_scenario` reads back equal.

    Every value is written resolved; unset optional keys (``None``) are left out.

    Parameters
    ----------
    scenario : Scenario
        The scenario to write.
    header : str
        Comment lines at the top of the file.

    Examples
    --------
    >>> import tomllib, visctrl
    >>> s = visctrl.Scenario.paper("dynamic")
    >>> visctrl.Scenario.from_dict(tomllib.loads(scenario_toml(s))) == s
    True
    >>> j = s.replace(camera={"jump": [{"at": 3.0, "theta_deg": 60.0}], "alpha": -400.0})
    >>> visctrl.Scenario.from_dict(tomllib.loads(scenario_toml(j))) == j
    True
    """
    lines = [f"# {line}" for line in header.splitlines()]
    for section, table in scenario.to_dict().items():
        lines += ["", f"[{section}]"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in table.items() if v is not None]
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(result: TuneResult) -> str:
    b = result.baselines
    rows = [
        "| method | objective | worst limit excess | limits met | loop evaluations | wall (s) |",
        "|---|---|---|---|---|---|",
    ]
    skipped = []
    for name, m in b.items():
        if "skipped" in m:
            skipped.append(f"- {name}: skipped, {m['skipped']}")
            continue
        obj = "—" if m.get("objective") is None else f"{m['objective']:.6g}"
        met = m.get("feasible", (m.get("max_violation") or 0.0) <= 1e-3)
        excess = m.get("max_violation")
        excess = "—" if excess is None else f"{excess:.3g}"
        rows.append(
            f"| {name} | {obj} | {excess} | {'yes' if met else 'no'} | {m['loop_evaluations']} "
            f"| {m['wall_s']:.2f} |"
        )
    return "\n".join(rows) + "\n" + ("\n" + "\n".join(skipped) + "\n" if skipped else "")


def limit_excess(result: TuneResult) -> dict[str, dict]:
    """Each limit's worst excess at full resolution: how far over, at which camera and joint.

    Parameters
    ----------
    result : TuneResult
        The tuning's result (its ``after`` and ``limits``).

    Returns
    -------
    dict
        ``{kind: {"excess", "peak", "limit", "joint", "camera"}}`` for each
        limit its worst camera's peak exceeds: ``excess`` the relative
        excess (0.1 is 10 % over), ``joint`` ``None`` for ``u`` and
        ``err_final``, ``camera`` the camera's entry of ``per_camera``; the
        torque's also ``t``, when its peak was (s).  A
        camera whose run failed, or whose figures are missing, is left out.
    """
    out: dict[str, dict] = {}
    for kind, bounds in result.limits.items():
        for cam in result.after.get("per_camera", []):
            peaks = cam.get(PEAK_KEYS.get(kind, kind))
            if peaks is None:
                continue
            peaks = [peaks] if kind == "err_final" else list(peaks)
            bounds_ = np.broadcast_to(bounds, len(peaks))
            for j, (peak, bound) in enumerate(zip(peaks, bounds_, strict=True)):
                excess = (bound / peak if kind in _LOWER_BOUNDS else peak / bound) - 1.0
                if excess > 0 and excess > out.get(kind, {}).get("excess", 0.0):
                    out[kind] = {
                        "excess": float(excess),
                        "peak": float(peak),
                        "limit": float(bound),
                        "joint": j if kind in ("tau", "dq", "damping") else None,
                        "camera": cam["camera"],
                    }
                    at = cam.get(f"{PEAK_KEYS[kind]}_t") if kind == "tau" else None
                    if at is not None:
                        out[kind]["t"] = float(at[j])
    return out


def _excess_text(result: TuneResult, problem: TuneProblem) -> str:
    """``|τ_i| by 12 % (224 N m at joint 1 against 200, camera theta_deg 60)``: each missed."""
    found = limit_excess(result)
    if not found:
        grid = (result.baselines.get("ipopt") or {}).get("max_violation")
        return "" if grid is None else f"the largest excess on the tuning grid is {grid:.3g}"
    names = _camera_names([c["camera"] for c in result.after["per_camera"]])
    label = {repr(c["camera"]): n for c, n in zip(result.after["per_camera"], names, strict=True)}
    parts = []
    for kind, e in found.items():
        what, unit = _LIMIT_TEXT[kind]
        joint = "" if e["joint"] is None else f" at joint {e['joint']}"
        when = "" if e.get("t") is None else f" at t = {e['t']:.3g} s"
        parts.append(
            f"{what.replace(chr(92), '')} by {100 * e['excess']:.3g} % "
            f"({e['peak']:.4g}{' ' + unit if unit else ''}"
            f"{joint}{when} against {e['limit']:.4g}, camera {label[repr(e['camera'])]})"
        )
        if e.get("t") is not None and _kicked(problem, e["t"]):
            parts[-1] += (
                ", a step reference's kick ([controller] bumpless or [reference] blend removes it)"
            )
    return "; ".join(parts)


def _kicked(problem: TuneProblem, t: float) -> bool:
    """Whether a torque peak at ``t`` is a step's kick: unblended, not bumpless, at the start."""
    sc = problem.scenario
    step = not (sc.reference.blend or sc.controller.bumpless)
    return step and t <= _KICK_WINDOW * sc.simulation.duration


def _start_text(problem: TuneProblem) -> str:
    """How the law starts, where a tuning set it bumpless."""
    if not problem.scenario.controller.bumpless:
        return ""
    text = (
        " The law starts bumpless (`[controller] bumpless`, in the tuned scenario too): its"
        " first command is zero"
    )
    if problem.scenario.robot.model == "dynamic":  # a kinematic arm has no joint PD to kick
        text += ", not the step that a joint PD turns into a torque kick"
    return text + "."


#: The start of a run (of its duration) where a step reference's kick peaks:
#: the joint PD's torque is largest a few steps in, before the arm has moved.
_KICK_WINDOW = 0.01


def tune_report(result: TuneResult, problem: TuneProblem) -> str:
    """``tune.md``: gains, objective and limits before and after, per camera; the baselines.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.
    problem : TuneProblem
        Its request.
    """
    unit = "px² s" if problem.objective == "ise" else "px s²"
    out = [
        "# Gain tuning",
        "",
        f"Objective: {problem.objective.upper()} of the image error ({unit})"
        + (f" + {problem.effort:g} × effort" if problem.effort else "")
        + f", {'worst case' if problem.worst_case else 'sum'} over "
        f"{len(result.after['per_camera'])} camera(s). Limits: "
        + (", ".join(_limit_text(k, v) for k, v in result.limits.items()) or "none")
        + "."
        + (
            f" The settled error is the largest over the last {_settle(result):.3g} s of the run."
            if result.limits
            else ""
        )
        + (
            " A damping ratio is each joint PD's, kv / (2 sqrt(kp M_jj(q))), at its least"
            " over the run."
            if "damping" in result.limits
            else ""
        )
        + _noise_text(problem)
        + _start_text(problem),
        "",
        f"IPOPT: {result.status}, {result.iterations} iterations "
        f"({result.baselines['ipopt']['wall_s']:.1f} s); the whole tuning (building the "
        f"rollout, IPOPT and the full-resolution checks, not the baselines) "
        f"{result.wall_s:.1f} s; limits met at full resolution: {_met_text(result)}.",
        "",
    ]
    at_bound = getattr(result, "at_bound", None) or {}
    if at_bound:
        ends = _bound_text(at_bound)
        out += [f"Gains that end at a bound (a wider one may do better): {ends}.", ""]
    if not result.feasible and not _range_unchecked(result):
        missed = _excess_text(result, problem)
        out += [f"The limits are not met by the best point found: {missed or 'see below'}.", ""]
    grid = result.baselines.get("grid") or {}
    if not result.feasible and grid.get("feasible"):
        out += [
            f"The grid baseline has a point that meets the limits on the tuning grid "
            f"(objective {grid['objective']:.6g}): `baselines.grid.gains` in tune.json.",
            "",
        ]
    if getattr(result, "interrupted", False):
        out += [f"The tuning was interrupted in {_interrupted_in(result, problem)}.", ""]
    out += [
        "| gain | given | tuned |",
        "|---|---|---|",
    ]
    out += [f"| {k} | {result.start[k]:.6g} | {v:.6g} |" for k, v in result.gains.items()]
    out += [
        "",
        "## Before and after (full resolution, compiled back end)",
        "",
        f"Objective: {result.before['objective']:.6g} → {result.after['objective']:.6g} {unit}.",
        "",
    ]
    kinds = [k for k in result.limits if k in PEAK_KEYS and k != "err_final"]
    settle = f"settled error, last {_settle(result):.3g} s"
    head = f"| camera | objective before | after | {settle}, before (px) | after |"
    head += "".join(
        f" {'min' if k in _LOWER_BOUNDS else 'max'} {_LIMIT_TEXT[k][0]}"
        f"{f' ({_LIMIT_TEXT[k][1]})' if _LIMIT_TEXT[k][1] else ''} before | after |"
        for k in kinds
    )
    out += [head, "|" + "---|" * (head.replace("\\|", "").count("|") - 1)]
    names = _camera_names([c["camera"] for c in result.before["per_camera"]])
    pairs = list(zip(result.before["per_camera"], result.after["per_camera"], strict=True))
    for cam, (cb, ca_) in zip(names, pairs, strict=True):
        cells = [cam]
        for key in ("objective", "err_settled"):
            cells += [_num(cb.get(key)), _num(ca_.get(key))]
        for k in kinds:
            cells += [_num(_worst(k, cb.get(PEAK_KEYS[k], [math.nan]))),
                      _num(_worst(k, ca_.get(PEAK_KEYS[k], [math.nan])))]  # fmt: skip
        out.append("| " + " | ".join(cells) + " |")
    failed = [
        f"- {cam}, {which} gains: {c['error']}"
        for cam, pair in zip(names, pairs, strict=True)
        for which, c in zip(("given", "tuned"), pair, strict=True)
        if c.get("error")
    ]
    if failed:
        out += ["", "Runs that failed (their figures are dashes):", "", *failed]
    out += [
        "",
        "## Baselines (objective on the tuning grid)" if len(result.baselines) > 1 else
        "## IPOPT's solve (objective on the tuning grid; no baselines were run)",
        "",
        "A loop evaluation is one rollout of one camera; IPOPT's count includes the "
        "rollouts with derivatives.",
        "",
        _table(result),
    ]  # fmt: skip
    out += exchange_section(result)
    out += start_check_section(result)
    return "\n".join(out)


def _range_unchecked(result: TuneResult) -> bool:
    """Whether a camera range's dense check did not finish (an interrupt came first)."""
    ex = getattr(result, "exchange", None)
    return bool(ex) and ex["dense"] is None and getattr(result, "interrupted", False)


def _met_text(result: TuneResult) -> str:
    if not _range_unchecked(result):
        return "yes" if result.feasible else "no"
    working = (
        result.exchange["rounds"][-1]["feasible_on_working_set"]
        if result.exchange["rounds"]
        else False
    )
    return (
        f"{'yes' if working else 'no'} at the working set's cameras; over the range not known "
        "(its dense check did not finish)"
    )


#: What ``tune.md`` says an interrupt left, by the stage it stopped (``TuneResult.interrupted_in``).
_STOPPED = {
    "ipopt": "IPOPT: the gains are the best point it had found, and no baselines were run",
    "full-resolution check": (
        "the full-resolution check of IPOPT's point: the gains are the best point checked"
    ),
    "dense check": (
        "the dense check over the angles: the gains are IPOPT's, and whether they hold "
        "the limits between the working set's cameras is not known"
    ),
    "next round": (
        "building the next exchange round: the gains are the last round's, whose dense "
        "check found cameras to add"
    ),
    "figures": "the worst case's figures: the gains and the dense check stand",
    "baselines": "the baselines: those it had not finished are left out",
    "start check": "the start check: the gains are IPOPT's, checked at the cameras tuned for",
}


def _interrupted_in(result: TuneResult, problem: TuneProblem) -> str:
    """The stage an interrupt stopped, and what it left, as ``tune.md`` says it."""
    stage = getattr(result, "interrupted_in", None)
    if stage in _STOPPED:
        return _STOPPED[stage]
    # A result made without the stage (a caller's own): what its fields say.
    if result.status == "Interrupted":
        return _STOPPED["ipopt"]
    return _STOPPED["dense check" if _range_unchecked(result) else "baselines"]


def start_check_text(result: TuneResult, markdown: bool = False) -> str | None:
    """One sentence on the start check: how many of the starts not tuned for hold, the worst.

    ``None`` where none ran.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.
    markdown : bool
        Whether the limits' names keep their Markdown escapes.
    """
    sc = getattr(result, "start_check", None) or {}
    if not sc.get("cameras"):
        return None
    n = len(sc["starts"])
    text = (
        f"the limits hold from {sc['held']} of {n} start(s) it was not tuned for "
        f"(each at {sc['cameras']} camera(s))"
    )
    if sc["worst"]:
        k, w = max(sc["worst"].items(), key=lambda kw: kw[1]["excess"])
        name = _LIMIT_TEXT[k][0] if markdown else _LIMIT_TEXT[k][0].replace("\\", "")
        q0 = ", ".join(f"{v:.3g}" for v in w["q0"])
        text += f"; the largest excess {w['excess']:+.3g} on {name}"
        text += f" at {w['theta_deg']:g}°, q0 ({q0})"
    if sc["failed"]:
        text += f"; {len(sc['failed'])} run(s) failed ({sc['failed'][0]['error']})"
    return text


def start_check_section(result: TuneResult) -> list[str]:
    """``tune.md``'s lines on the start check (none where it did not run).

    Each start's largest excess over each limit at any camera, and whether it holds.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.
    """
    text = start_check_text(result, markdown=True)
    if text is None:
        return []
    sc = result.start_check
    tol = sc["tolerance"]
    kinds = list(sc["excess"])
    head = "| start q0 (rad) | holds |" + "".join(f" {_LIMIT_TEXT[k][0]}: excess |" for k in kinds)
    out = [
        "## Starts not tuned for",
        "",
        "The tuned gains from starts the tuning did not include (`TuneProblem.check_starts`, "
        "`visctrl tune --check-starts`), at full resolution on the compiled back end: a start "
        "holds where no excess (its largest peak over a limit, less one, at any camera) is "
        f"above {tol:g} and no run failed. A start farther from the reference asks more of "
        "the loop; the limits are guaranteed only from the starts tuned for.",
        "",
        text[0].upper() + text[1:] + ".",
        "",
        head,
        "|" + "---|" * (head.replace("\\|", "").count("|") - 1),
    ]
    for i, q in enumerate(sc["starts"]):
        cells = [", ".join(f"{v:.4g}" for v in q), "yes" if sc["holds"][i] else "no"]
        excess = [sc["excess"][k][i] for k in kinds]
        cells += ["failed" if math.isinf(e) else f"{e:+.3g}" for e in excess]
        out.append("| " + " | ".join(cells) + " |")
    return out + [""]


def _bound_text(at_bound: Mapping[str, str]) -> str:
    """``k0_0 (lower), kp_1 (upper)``."""
    return ", ".join(f"{name} ({side})" for name, side in at_bound.items())


def exchange_section(result: TuneResult) -> list[str]:
    """``tune.md``'s lines on a camera range's exchange rounds (none for a set of cameras).

    Each round's working set, IPOPT's status, the dense check's worst excess
    over each limit and its angle, and the angles it added; then the final
    dense check.

    Parameters
    ----------
    result : TuneResult
        The tuning's result (a :class:`~visctrl.tuning.RangeTuneResult` has rounds).
    """
    ex = getattr(result, "exchange", None)
    if not ex:
        return []
    rng = ex["range"]
    kinds = list(result.limits)
    out = [
        "## Exchange rounds (camera range)",
        "",
        f"Every camera angle in [{rng['start']:g}°, {rng['stop']:g}°], checked at "
        f"{rng['cameras']} angles at most {rng['resolution']:g}° apart (full resolution, "
        f"compiled back end); at most {rng['per_round']} angle(s) added a round, at most "
        f"{rng['max_rounds']} round(s). Excess: the largest peak over its limit, less one "
        f"(> 0: exceeded); a check holds where no excess is above {rng['tolerance']:g}.",
        "",
    ]
    head = "| round | working set (°) | IPOPT | " + "".join(
        f"dense {_LIMIT_TEXT[k][0]}: worst excess | at (°) | " for k in kinds
    )
    head += "added (°) |"
    out += [head, "|" + "---|" * (head.replace("\\|", "").count("|") - 1)]
    for rec in ex["rounds"]:
        cells = [str(rec["round"]), ", ".join(f"{t:g}" for t in rec["working_set"]), rec["status"]]
        for k in kinds:
            worst = (rec["dense"] or {}).get(k)
            cells += ["—", "—"] if worst is None else [
                f"{worst['excess']:+.3g}", f"{worst['theta_deg']:g}"]  # fmt: skip
        cells.append(", ".join(f"{t:g}" for t in rec["added"]) or "—")
        out.append("| " + " | ".join(cells) + " |")
    if ex["dense"] is None:
        out += ["", "The final dense check did not run (the tuning was interrupted)."]
    else:
        worst = "; ".join(
            f"{_LIMIT_TEXT[k][0]} {w['excess']:+.3g} at {w['theta_deg']:g}°"
            for k, w in ex["dense"].items()
        )
        verdict = "holds" if ex["holds"] else "does not hold"
        out += ["", f"Final dense check: {verdict} ({worst or 'no limits'})."]
    failed = ex["rounds"][-1]["dense_failed"] if ex["rounds"] else []
    if failed:
        out += [f"Runs that failed in it: {', '.join(f'{t:g}° ({why})' for t, why in failed)}."]
    return out + [""]


def _noise_text(problem: TuneProblem) -> str:
    # On a noisy camera the settled error's default follows the noise: say so.
    cam = problem.scenario.camera
    if not (cam.sampled and cam.noise_level):
        return ""
    return (
        f" The camera's measurement spreads by {cam.noise_level:.3g} px (noise and rounding); "
        f"the settled error's default bound is {NOISE_ERR_FACTOR:g} times it where that is "
        f"above {DEFAULT_ERR_FINAL:g} px."
    )


def _limit_text(kind: str, bounds) -> str:
    """``tau ≤ [200, 200] N m``: a limit as ``tune.md`` states it."""
    values = ", ".join(f"{v:g}" for v in bounds)
    what, unit = _LIMIT_TEXT[kind]
    sign = "≥" if kind in _LOWER_BOUNDS else "≤"
    text = f"{what} {sign} {values if len(bounds) == 1 else '[' + values + ']'} {unit}"
    return text.rstrip()


def _num(v) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.4g}"


def write_tune(
    problem: TuneProblem,
    options: TuneOptions | None,
    out,
    *,
    figures: bool = True,
    progress: Callable[[dict], None] | None = None,
) -> TuneResult:
    """Tune and write ``tuned.toml``, ``tune.json``, ``tune.md`` and the figures into ``out``.

    ``tuned.toml`` is the result's scenario (:meth:`GainTuner.tuned_scenario`).  An
    interrupt writes the best point found so far (status ``Interrupted``,
    no figures) and goes up.

    Parameters
    ----------
    problem : TuneProblem
        What to tune.
    options : TuneOptions or None
        How (default ``TuneOptions()``).
    out : path or folder
        The result folder (:func:`visctrl.safedir.as_folder`).
    figures : bool
        Also draw the before-and-after figures.
    progress : callable, optional
        Called with each history row after each IPOPT iteration.
    """

    out = as_folder(out)
    try:
        result = GainTuner(problem, options).solve(progress)
    except KeyboardInterrupt as err:  # keep the best point found so far
        partial = getattr(err, "partial", None)
        if partial is not None:
            _write_result(partial, problem, out, figures=False)
        raise
    _write_result(result, problem, out, figures=figures)
    return result


def _write_result(result: TuneResult, problem: TuneProblem, out, *, figures: bool) -> None:
    # The numbers first: what a later file fails on does not take them along.
    # A signal that comes while they are written waits for the last of them
    # (a fraction of a second): a stop never leaves one of them half written.
    data = result.to_dict()
    data["limit_excess"] = limit_excess(result)
    how = result.status
    if getattr(result, "interrupted", False) and how != "Interrupted":
        how += ", then interrupted"  # IPOPT finished; a check after it did not
    toml = scenario_toml(result.scenario, f"Tuned by visctrl tune ({how}); see tune.md.")
    report = tune_report(result, problem)
    with interrupts_held():
        out.write_text("tune.json", json.dumps(data, indent=2, default=_json) + "\n")
        out.write_text("tuned.toml", toml)
        out.write_text("tune.md", report)
    if figures:
        from ..plots.tune import plot_tune

        plot_tune(result, out)


def _json(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    raise TypeError(f"not JSON: {type(value).__name__}")


def _camera_names(cameras: Sequence[dict]) -> list[str]:
    """A table's name of each camera: the keys that tell the set apart (all but ``q0`` for one)."""
    keys = list(dict.fromkeys(k for c in cameras for k in c))
    differ = [k for k in keys if len({repr(c.get(k)) for c in cameras}) > 1]
    shown = differ or [k for k in keys if k != "q0"]
    return [", ".join(f"{k} {_num_text(c.get(k))}" for k in shown) for c in cameras]


def _num_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return "(" + ", ".join(_num(v) for v in value) + ")"
    return f"{value:g}" if isinstance(value, (int, float)) else str(value)


# ----------------------------------------------------------------------------- diagnostics
#: IPOPT's ends of a run whose gains grew until the rollout turned unstable
#: (not a cap on the iterations or the time).
RUNAWAY_STATUS = ("Invalid_Number_Detected", "Restoration_Failed", "Error_In_Step_Computation")

#: A final error (px) below which tuned gains count as settled, whatever the
#: given ones reached: the tuning's sense of converged (docs/tuning.md).
SETTLED_PX = 0.1


def unbounded(problem: TuneProblem) -> bool:
    """Whether nothing but the gains' bounds holds them: no limit on what grows, no effort.

    Parameters
    ----------
    problem : TuneProblem
        The tuning request.
    """
    return not set(problem.limits) & {"tau", "dq", "u"} and not problem.effort


def _final_errors(result: TuneResult) -> tuple[float, float]:
    # The worst camera's settled error, tuned and given (inf where a run failed).
    worst = max(c.get("err_settled", float("inf")) for c in result.after["per_camera"])
    given = max(c.get("err_settled", float("inf")) for c in result.before["per_camera"])
    return worst, given


def _settle(result: TuneResult) -> float:
    # The seconds the settled error is taken over (older results: the last sample).
    return float(getattr(result, "settle", 0.0) or 0.0)


def tune_warnings(result: TuneResult) -> list[str]:
    """What a tuning's result warns of: runs that failed, tuned gains that settle far worse.

    An integral objective under a peak limit can trade the end of the run for
    its start; only an ``err_final`` limit asks the loop to settle.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.

    Returns
    -------
    list of str
        One line each, in the order ``visctrl tune`` gives them.
    """
    worst, given = _final_errors(result)
    out = []
    for which, summary in (("given", result.before), ("tuned", result.after)):
        failed = [c["error"] for c in summary["per_camera"] if c.get("error")]
        if failed:
            # Its figures are then inf; say why.
            out.append(
                f"the {which} gains' run fails at {len(failed)} of "
                f"{len(summary['per_camera'])} camera(s): {failed[0]}"
            )
    at_bound = getattr(result, "at_bound", None) or {}
    if at_bound:
        out.append(
            f"tuned gains at a bound: {_bound_text(at_bound)}; a wider bound may do "
            f"better (in Python: TuneProblem(bounds=..., span=...), span 100 by default, "
            f"or given gains nearer the optimum in the scenario file)"
        )
    sc = getattr(result, "start_check", None) or {}
    if sc.get("cameras") and sc["held"] < len(sc["starts"]):
        out.append(
            f"{start_check_text(result)}; they hold only from the starts tuned for: "
            "tune from those that matter ([arm] starts) or blend the reference in "
            "([reference] blend)"
        )
    if "err_final" not in result.limits and worst > max(10 * given, SETTLED_PX):
        out.append(
            f"the tuned gains end {worst:.3g} px off at their worst camera (the given ones "
            f"{given:.3g} px); --err-final PX requires them to settle"
        )
    return out


def tune_summary(result: TuneResult) -> str:
    """One line of a tuning's outcome: its status, objective and peaks before and after.

    The given gains' peaks stand beside the tuned ones: a higher objective is
    the limits' price.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.
    """
    worst, _ = _final_errors(result)
    after = result.after
    # "Before" is the given gains in the tuned problem: started bumpless where it is.
    tuned = getattr(result, "scenario", None)
    bumpless = tuned is not None and tuned.controller.bumpless
    given = "given gains, started bumpless" if bumpless else "given gains"
    figures = [f"objective ({given}) {result.before['objective']:.4g} -> {after['objective']:.4g}"]
    before = result.before.get("peaks", {})
    figures += [
        f"{PEAK_KEYS[k]} {_worst(k, before[k]):.4g} -> {_worst(k, v):.4g}" if k in before
        else f"{PEAK_KEYS[k]} {_worst(k, v):.4g}"
        for k, v in after["peaks"].items() if k in PEAK_KEYS and k != "err_final"
    ]  # fmt: skip
    figures.append(f"worst settled error (last {_settle(result):.3g} s) {worst:.3g} px")
    return f"{result.status} after {result.iterations} iterations: {', '.join(figures)}"


def _worst(kind: str, values) -> float:
    # The worst of a limited quantity: the largest peak, the least damping ratio.
    return min(values) if kind in _LOWER_BOUNDS else max(values)


def tune_failure(result: TuneResult, problem: TuneProblem, where) -> SolverError | None:
    """The error a tuning that did not succeed ends with, or ``None`` where it did.

    Gains that miss the limits at full resolution, or IPOPT's solve that did
    not converge; where nothing but the bounds held the gains and IPOPT ended
    as a rollout that turned unstable does, the message says to give a limit.

    Parameters
    ----------
    result : TuneResult
        The tuning's result.
    problem : TuneProblem
        Its request.
    where : path
        The ``tune.json`` that holds the best point found.
    """
    best = f"the best point found is in {where}"
    if not result.feasible:
        if (result.baselines.get("grid") or {}).get("feasible"):
            best += "; the grid baseline's best point meets them on the tuning grid: "
            best += "baselines.grid.gains there"
        missed = _excess_text(result, problem)
        return SolverError(
            f"tune: the optimiser could not meet the limits ({result.status})"
            f"{': ' + missed if missed else ''}; {best}"
        )
    if not result.success:
        hint = ""
        if unbounded(problem) and result.status in RUNAWAY_STATUS:
            # The rollout's derivatives overflowed, or its KKT systems turned
            # singular: with nothing but the bounds to stop them, the gains
            # grew until the rollout left its stability region.
            hint = " (with no torque, speed or command limit and no --effort, the objective "
            hint += "falls as the gains grow until the rollout is unstable: give one)"
        return SolverError(f"tune: IPOPT did not converge ({result.status}){hint}; {best}")
    return None
