"""The full-resolution check of a tuning: each camera's run on the compiled back end.

The tuning grid is coarser than the scenario's; gains are checked at the
scenario's own step (and a sampled scenario with its whole-pixel rounding),
and the figures of each run are those of ``metrics.json``
(:mod:`visctrl.run.metrics`), its joint speeds' peaks beside.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from ..loops import frame_substeps
from ..model.kinematics import joint_inertias
from ..run.batch import compiled_for, run_batch
from ..run.metrics import JOINT_PEAK, reduce_run, tracking_error
from ..scenario.spec import Scenario
from .problem import TuneProblem
from .rollout import integrand, trapezoid

__all__ = [
    "full_resolution",
    "dense_check",
    "start_check",
    "public_summary",
    "settled_error",
    "damping_peaks",
    "damping_ratio",
    "PEAK_KEYS",
    "DENSE_PEAKS",
]

#: Where a camera's peak of each limited signal is in ``tune.json``:
#: ``tau_joint_peak`` and ``u_peak`` as ``metrics.json`` names them (each
#: joint's largest ``|tau_i|``, not ``tau_peak``, the torque vector's norm; the
#: command's largest norm), ``dq_joint_peak`` each joint's largest ``|dq_i|``.
#: The ``err_final`` limit reads ``err_settled``, the error's largest norm over
#: the last ``settle`` seconds (``err_final`` is its norm at the end, as
#: ``metrics.json`` has it).
#: A ``damping`` limit's is ``zeta_min``, each joint PD's least damping ratio.
PEAK_KEYS = {
    "tau": JOINT_PEAK,
    "dq": "dq_joint_peak",
    "u": "u_peak",
    "err_final": "err_settled",
    "damping": "zeta_min",
}


def full_resolution(
    problem: TuneProblem, checked: Sequence[Scenario], gains: np.ndarray, limits: dict
) -> dict:
    """Objective, peaks and final errors at the scenario's own step on the compiled back end.

    A sampled scenario runs as given: with whole-pixel rounding if it asks
    for it, and with its own arm sub-steps (``frame_substeps`` at these
    gains, unless ``simulation.substeps`` sets them).

    Parameters
    ----------
    problem : TuneProblem
        The problem.
    checked : sequence of Scenario
        Each camera's scenario as the check runs it.
    gains : ndarray
        A value for each tuned gain.
    limits : dict
        Each limit, one bound per joint.

    Returns
    -------
    dict
        ``objective``, ``per_camera`` (each camera's figures, or why its run
        failed), ``peaks`` (each limited signal, joints by cameras) and each
        camera's ``signals``.
    """
    cams = [problem.with_gains(gains, s) for s in checked]
    sampled = problem.scenario.camera.sampled
    groups: dict = {}
    if sampled:
        own = problem.scenario.simulation.substeps
        cams = [c.replace(simulation={"substeps": own}) for c in cams]
    for i, c in enumerate(cams):
        groups.setdefault(frame_substeps(c) if sampled else None, []).append(i)
    runs: list = [None] * len(cams)
    for idx in groups.values():
        part = [cams[i] for i in idx]
        done = run_batch(compiled_for(part[0]), part, keep_signals=True, chunk=len(part))
        for i, run in zip(idx, done, strict=True):
            runs[i] = run
    return _summarise(problem, limits, runs, cams)


def dense_check(
    problem: TuneProblem,
    checked: Sequence[Scenario],
    gains: np.ndarray,
    limits: dict,
    *,
    chunk: int = 32,
) -> dict:
    """Each camera's largest excess over each limit, at full resolution (a range's dense check).

    The cameras run as :func:`full_resolution` runs them, ``chunk`` at a
    time, and only their peaks are kept, so that memory does not grow with
    the number of cameras.

    Parameters
    ----------
    problem : TuneProblem
        The problem.
    checked : sequence of Scenario
        Each camera's scenario as the check runs it.
    gains : ndarray
        A value for each tuned gain.
    limits : dict
        Each limit, one bound per joint.
    chunk : int
        Cameras run together.

    Returns
    -------
    dict
        ``theta_deg`` (each case's camera angle), ``q0`` (its start),
        ``excess`` (for each limit, each case's largest peak over its
        bound, less one: > 0 where it is exceeded, ``inf`` where the run
        failed), ``peaks`` (each limited signal's peaks in the limits' own
        units, as :data:`DENSE_PEAKS` names them: joints by cases, or one a
        case; NaN where the run failed) and ``failed`` (the angles whose run
        failed, and why).
    """
    if isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk: expected an integer >= 1, got {chunk!r}")
    excess: dict = {k: [] for k in limits}
    peaks: dict = {DENSE_PEAKS[k]: [] for k in limits}
    failed = []
    for i in range(0, len(checked), chunk):
        part = full_resolution(problem, checked[i : i + chunk], gains, limits)
        ran = np.array(["error" not in row for row in part["per_camera"]])
        for k in limits:
            excess[k].extend(np.max(part["peaks"][k] / limits[k][:, None], axis=0) - 1.0)
            peaks[DENSE_PEAKS[k]].append(np.where(ran, _user_peaks(k, part["peaks"][k]), np.nan))
        failed += [
            (row["camera"]["theta_deg"], row["error"])
            for row in part["per_camera"]
            if "error" in row
        ]
    return {
        "theta_deg": np.array([s.camera.theta_deg for s in checked]),
        "q0": np.array([s.arm.q0 for s in checked]),
        "excess": {k: np.array(v) for k, v in excess.items()},
        "peaks": {k: np.concatenate(v, axis=-1) for k, v in peaks.items()},
        "failed": failed,
    }


def start_check(
    problem: TuneProblem, checked: Sequence[Scenario], gains: np.ndarray, limits: dict, tol: float
) -> dict:
    """The tuned gains from starts they were not tuned for: which hold the limits.

    Each of ``checked`` (:meth:`TuneProblem.check_scenarios`, as the
    full-resolution check runs them) is run as :func:`dense_check` runs its
    cases; a start holds where at every camera no limit is exceeded by more
    than ``tol`` and no run failed.

    Parameters
    ----------
    problem : TuneProblem
        The problem, its ``check_starts`` the starts.
    checked : sequence of Scenario
        The cases, camera by camera, each from every check start.
    gains : ndarray
        A value for each tuned gain.
    limits : dict
        Each limit, one bound per joint.
    tol : float
        The relative excess accepted (``TuneOptions.recheck_tol``).

    Returns
    -------
    dict
        ``starts`` (each start, rad), ``cameras`` (cases a start), ``holds``
        (whether each holds), ``held`` (how many), ``tolerance`` (``tol``),
        ``excess`` (each start's largest excess over each limit at any
        camera, ``inf`` where a run failed), ``worst`` (each limit's largest
        excess of the runs that ran, its angle and start) and ``failed``
        (each failed run's angle, start and why), as JSON takes them.
    """
    starts = [list(map(float, q)) for q in problem.check_starts]
    out = {"starts": starts, "cameras": 0, "holds": [], "held": 0, "tolerance": float(tol),
           "excess": {}, "worst": {}, "failed": []}  # fmt: skip
    if not starts or not checked or not limits:  # nothing to hold
        return out
    check = dense_check(problem, checked, gains, limits)
    n = len(starts)
    out["cameras"] = len(checked) // n
    bad = np.zeros(len(checked), bool)  # a run that fails has every excess inf
    for e in check["excess"].values():
        bad |= np.isinf(e)
    # Cases camera by camera, each from every start: a start is a column.
    per_start = {k: np.max(np.reshape(e, (-1, n)), axis=0) for k, e in check["excess"].items()}
    holds = np.max(np.vstack(list(per_start.values())), axis=0) <= tol  # inf where one failed
    out["holds"] = holds.tolist()
    out["held"] = int(np.sum(holds))
    out["excess"] = {k: [float(v) for v in e] for k, e in per_start.items()}
    for k, e in check["excess"].items():
        if bad.all():  # no run ran: no worst of them
            break
        i = int(np.argmax(np.where(bad, -np.inf, e)))  # of the runs that ran
        out["worst"][k] = {
            "excess": float(e[i]),
            "theta_deg": float(check["theta_deg"][i]),
            "q0": [float(v) for v in check["q0"][i]],
        }
    out["failed"] = [
        {"theta_deg": float(check["theta_deg"][i]), "q0": [float(v) for v in check["q0"][i]],
         "error": why}
        for i, (_, why) in zip(np.flatnonzero(bad), check["failed"], strict=False)
    ]  # fmt: skip
    return out


#: A dense check's ``peaks``' name for each limit's: ``err_settled`` and
#: ``zeta_min`` as each camera's row names them, the others as the limits.
DENSE_PEAKS = {
    "tau": "tau",
    "dq": "dq",
    "u": "u",
    "err_final": "err_settled",
    "damping": "zeta_min",
}


def _user_peaks(limit: str, peaks: np.ndarray) -> np.ndarray:
    """A check's ``peaks[limit]`` (limits by cameras) in the limit's own units.

    One a camera for the one-bound limits; the least damping ratio for
    ``damping``, whose internal bound is on ``1 / (4 zeta^2)``.
    """
    if limit == "damping":
        return damping_ratio(peaks)
    return peaks[0] if limit in ("u", "err_final") else peaks


def _summarise(problem: TuneProblem, limits: dict, runs, cams) -> dict:
    per_camera, peaks, objectives, signals = [], {k: [] for k in limits}, [], []
    n = problem.scenario.arm.n
    for run, sc in zip(runs, cams, strict=True):
        if not run.ok:
            per_camera.append({"camera": _camera_label(sc), "error": run.error})
            objectives.append(math.inf)
            for k in peaks:
                peaks[k].append(np.full(limits[k].size, math.inf))
            signals.append(None)
            continue
        sig = run.signals
        t = sc.simulation.time
        effort = 0.0
        if problem.effort:
            kind = "tau" if "tau[0]" in sig else "u"
            effort = sum(v**2 for k, v in sig.items() if k.startswith(kind + "["))
        e2 = tracking_error(sig) ** 2
        value = float(integrand(problem.objective, t, e2, effort, problem.effort) @ trapezoid(t))
        figures = reduce_run(t, sig, joint_peaks=[k for k in ("tau", "dq") if k in limits])
        figures["err_settled"] = settled_error(t, e2, problem.settle)
        row = {
            "camera": _camera_label(sc),
            "objective": value,
            "err_final": figures["err_final"],
            "err_settled": figures["err_settled"],
            "err_max": figures["err_max"],
        }
        for k in peaks:
            if k == "damping":
                v = damping_peaks(sc, sig)
                row["zeta_min"] = damping_ratio(v).tolist()
            elif k in ("u", "err_final"):
                v = np.array([figures[PEAK_KEYS.get(k, k)]])
            else:
                v = np.array([figures[f"{PEAK_KEYS[k]}:{j}"] for j in range(n)])
            peaks[k].append(v)
            if k in PEAK_KEYS and k not in ("err_final", "damping"):  # in the row already
                row[PEAK_KEYS[k]] = v.tolist()
            if k == "tau":  # when: a peak at the start is a step reference's kick
                at = [int(np.argmax(np.abs(sig[f"tau[{j}]"]))) for j in range(n)]
                row[f"{JOINT_PEAK}_t"] = [float(t[i]) for i in at]
        per_camera.append(row)
        objectives.append(value)
        signals.append({"time": t, **sig})
    J = np.array(objectives)
    return {
        "objective": problem.objective_value(J),
        "per_camera": per_camera,
        "peaks": {k: np.array(v).T for k, v in peaks.items()},
        "signals": signals,
    }


def settled_error(t: np.ndarray, e2: np.ndarray, settle: float) -> float:
    """The image error's largest norm over the last ``settle`` seconds (px).

    Parameters
    ----------
    t : numpy.ndarray
        The run's times (s).
    e2 : numpy.ndarray
        The squared error norm at them (px^2).
    settle : float
        The window at the end of the run (s); 0: the last sample only.

    Examples
    --------
    >>> t = np.linspace(0.0, 2.0, 5)
    >>> settled_error(t, np.array([4.0, 1.0, 0.25, 0.0, 0.01]), 1.0)
    0.5
    """
    tail = t >= t[-1] - settle - 1e-9 * max(float(t[-1]), 1.0)
    return float(np.sqrt(np.max(e2[tail])))


def public_summary(summary: dict) -> dict:
    """A check's figures as the result's ``before`` and ``after`` hold them (no signals).

    Parameters
    ----------
    summary : dict
        :func:`full_resolution`'s.
    """
    peaks = {k: v.max(axis=1) for k, v in summary["peaks"].items()}
    if "damping" in peaks:  # the least damping ratio, as the rows give it
        peaks["damping"] = damping_ratio(peaks["damping"])
    return {
        "objective": summary["objective"],
        "peaks": {k: v.tolist() for k, v in peaks.items()},
        "per_camera": summary["per_camera"],
    }


def damping_peaks(scenario: Scenario, signals: dict) -> np.ndarray:
    """Each joint's largest ``kp M_jj(q) / kv^2`` over a run, ``1 / (4 zeta^2)`` at its least.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (its arm and joint PD gains).
    signals : dict
        The run's signals, ``q[j]`` among them.
    """
    arm, robot = scenario.arm, scenario.robot
    q = np.vstack([np.asarray(signals[f"q[{j}]"], dtype=float) for j in range(arm.n)])
    links = (arm.link_lengths, arm.com_lengths, arm.masses, arm.inertias)
    M = np.array(_mapped_inertias(links, q.shape[1])(q))
    ratio = np.asarray(robot.kp)[:, None] * M / np.asarray(robot.kv)[:, None] ** 2
    return ratio.max(axis=1)


@functools.lru_cache(maxsize=16)
def _mapped_inertias(links: tuple, samples: int):
    # A dense check runs every case on one grid: one mapped function serves them all.
    return joint_inertias(*links).map(samples)


def damping_ratio(peak: np.ndarray) -> np.ndarray:
    """The damping ratio ``zeta`` from the peak of ``kp M / kv^2 = 1 / (4 zeta^2)``.

    Parameters
    ----------
    peak : numpy.ndarray
        :func:`damping_peaks`' (or the rollout's) values.

    Examples
    --------
    >>> damping_ratio(np.array([1.0, 0.25]))
    array([0.5, 1. ])
    """
    return 0.5 / np.sqrt(np.asarray(peak, dtype=float))


def _camera_label(sc: Scenario) -> dict:
    cam = sc.camera
    out = {"theta_deg": cam.theta_deg}
    if cam.alpha is None:
        out.update(scale=cam.scale, depth=cam.depth)
    else:
        out["alpha"] = cam.alpha
    if cam.noise_px or cam.drop_rate:
        out["seed"] = cam.seed  # draws its noise and lost frames
    out["q0"] = list(sc.arm.q0)
    return out
