"""Figures of merit of a run, as written to ``metrics.json``.

The reductions over a run (errors, integrals, peaks) are one streaming
computation over the loop's outputs, :class:`Reductions`: a single run passes
its signals at once, a compiled batch passes each chunk of output times of many
runs as it comes, so only these few numbers per run are kept.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ..blocks.block import SimulationError
from ..blocks.identifier import alpha_theta
from ..scenario.spec import Scenario

__all__ = [
    "ERR_TIMES",
    "JOINT_PEAK",
    "Reductions",
    "compute_metrics",
    "metrics_from_values",
    "reduce_run",
    "tracking_error",
    "xi_error",
]

#: Times (s) at which ``err_px_at`` reports the tracking-error norm.
ERR_TIMES = (0.5, 1.0, 2.0, 3.0)

#: Each joint's largest ``|tau_i|`` (N m), a list in ``metrics.json``.
JOINT_PEAK = "tau_joint_peak"


def tracking_error(signals: dict[str, np.ndarray]) -> np.ndarray:
    """Norm of ``xs - xsd`` (px) at every output time.

    Parameters
    ----------
    signals : dict of str to ndarray
        Signals by name, with ``xs[0..1]`` and ``xsd[0..1]`` (``Result.signals``).

    Returns
    -------
    ndarray
    """
    return np.hypot(signals["xs[0]"] - signals["xsd[0]"], signals["xs[1]"] - signals["xsd[1]"])


def xi_error(signals: dict[str, np.ndarray], xi: complex) -> np.ndarray:
    """``|xi_hat - xi| / |xi|`` at every output time.

    Parameters
    ----------
    signals : dict of str to ndarray
        Signals by name, with the estimate ``xi[0..1]`` (px/m,
        ``Result.signals``).
    xi : complex
        The true ``xi`` (px/m), not zero.

    Returns
    -------
    ndarray
        The relative error (dimensionless) at each output time.

    Examples
    --------
    >>> xi_error({"xi[0]": np.array([-400.0, -300.0]), "xi[1]": np.zeros(2)}, -400 + 0j)
    array([0.  , 0.25])
    """
    return np.abs(signals["xi[0]"] + 1j * signals["xi[1]"] - xi) / abs(xi)


class Reductions:
    """The metrics' reductions of ``n`` runs, fed output times in order.

    Parameters
    ----------
    labels : sequence of str
        The rows of the outputs passed to :meth:`update`.
    time : ndarray
        The runs' output times.
    n : int
        Number of runs side by side.
    joint_peaks : sequence of str
        Signals whose largest ``|name_i|`` is reduced joint by joint, as
        ``NAME_joint_peak:i`` (``tau`` gives :data:`JOINT_PEAK`, the one
        ``metrics.json`` holds).

    Examples
    --------
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> zero = np.zeros_like(t)
    >>> sig = {"xs[0]": t, "xs[1]": zero, "xsd[0]": zero, "xsd[1]": zero,
    ...        "xi[0]": zero - 400, "xi[1]": zero}
    >>> r = Reductions(list(sig), t, 1)
    >>> r.update(np.arange(11), np.vstack(list(sig.values()))[:, None, :])
    >>> round(float(r.values()["ise"][0]), 4)  # trapezoid of t^2 on [0, 1]
    0.335
    """

    def __init__(
        self, labels: Sequence[str], time: np.ndarray, n: int, joint_peaks: Sequence[str] = ("tau",)
    ):
        self.labels = tuple(labels)
        self.time = np.asarray(time, dtype=float)
        row = {name: i for i, name in enumerate(self.labels)}
        self._rows = row
        self._taus = [row[k] for k in self.labels if k.startswith("tau[")]
        joints = {name: [row[k] for k in self.labels if k.startswith(f"{name}[")]
                  for name in joint_peaks}  # fmt: skip
        self._joint_rows = [i for rows in joints.values() for i in rows]
        self._joint_keys = tuple(
            f"{name}_joint_peak:{j}" for name, rows in joints.items() for j in range(len(rows))
        )
        self._u = "u[0]" in row
        t = self.time
        self._at = {
            f"err_at:{tk:g}": int(np.argmin(np.abs(t - tk)))
            for tk in ERR_TIMES
            if tk <= t[-1] + 1e-12
        }
        nan = np.full(n, np.nan)
        self._v = {key: nan.copy() for key in self.keys}
        for key in ("err_max", "ise", "u_peak", "tau_peak", *self._joint_keys):
            if key in self._v:
                self._v[key][:] = 0.0 if key == "ise" else -np.inf
        self._last_e2 = nan.copy()
        self._last_k = -1

    @property
    def keys(self) -> tuple[str, ...]:
        """The names of the reduced values, in order."""
        keys = [*self._at, "err_final", "err_max", "ise", "xi_final_re", "xi_final_im"]
        if self._u:
            keys.append("u_peak")
        if self._taus:
            keys.append("tau_peak")
        return (*keys, *self._joint_keys)

    def update(self, index: np.ndarray, Y: np.ndarray) -> None:
        """Take the outputs ``Y`` (rows x n x m) at output indices ``index`` (m,), in order.

        Parameters
        ----------
        index : ndarray of int
            The ``m`` output times' indices into ``time``, increasing and
            following those of the previous call.
        Y : ndarray
            The outputs there, shape ``(len(labels), n, m)``: each row a
            signal of ``labels``, each column of the middle axis a run.
        """
        r, v = self._rows, self._v
        index = np.asarray(index)
        e2 = (Y[r["xs[0]"]] - Y[r["xsd[0]"]]) ** 2 + (Y[r["xs[1]"]] - Y[r["xsd[1]"]]) ** 2
        err = np.sqrt(e2)
        for key, k in self._at.items():
            hit = np.flatnonzero(index == k)
            if hit.size:
                v[key] = err[:, hit[0]]
        v["err_max"] = np.maximum(v["err_max"], err.max(axis=1))
        ends = np.concatenate([self._last_e2[:, None], e2], axis=1)
        if self._last_k < 0:
            ends, steps = e2, np.diff(self.time[index])
        else:
            steps = np.diff(self.time[np.concatenate([[self._last_k], index])])
        area = 0.5 * (ends[:, 1:] + ends[:, :-1]) * steps
        # Row by row: numpy sums a single row and the rows of a block in
        # different orders, and a run must not depend on its batch-mates.
        v["ise"] = v["ise"] + np.array([row.sum() for row in area])
        self._last_e2, self._last_k = e2[:, -1], int(index[-1])
        v["err_final"] = err[:, -1]
        v["xi_final_re"], v["xi_final_im"] = Y[r["xi[0]"], :, -1], Y[r["xi[1]"], :, -1]
        if self._u:
            u = np.hypot(Y[r["u[0]"]], Y[r["u[1]"]]).max(axis=1)
            v["u_peak"] = np.maximum(v["u_peak"], u)
        if self._taus:
            tau = np.sqrt(sum(Y[i] ** 2 for i in self._taus)).max(axis=1)
            v["tau_peak"] = np.maximum(v["tau_peak"], tau)
        for key, i in zip(self._joint_keys, self._joint_rows, strict=True):
            v[key] = np.maximum(v[key], np.abs(Y[i]).max(axis=1))

    def values(self) -> dict[str, np.ndarray]:
        """The reduced values by key, one entry per run."""
        return {key: self._v[key].copy() for key in self.keys}


def reduce_run(
    time: np.ndarray, signals: dict[str, np.ndarray], *, joint_peaks: Sequence[str] = ("tau",)
) -> dict[str, float]:
    """The reductions of one run (:class:`Reductions`) over all its output times.

    Parameters
    ----------
    time : ndarray
        Output times (s).
    signals : dict of str to ndarray
        Signals by name (``Result.signals``).
    joint_peaks : sequence of str
        As in :class:`Reductions`.

    Returns
    -------
    dict
        Each reduced value by key (``err_final``, ``u_peak``, ``tau_joint_peak:0``, ...).
    """
    labels = list(signals)
    red = Reductions(labels, time, 1, joint_peaks)
    red.update(np.arange(len(time)), np.vstack([signals[k] for k in labels])[:, None, :])
    return {k: float(v[0]) for k, v in red.values().items()}


def metrics_from_values(values: dict, scenario: Scenario, *, wall_s: float, backend: str) -> dict:
    """The ``metrics.json`` dict from the reductions of a run (key -> number).

    Parameters
    ----------
    values : dict
        The run's reductions by key (:func:`reduce_run`, or one run's entry
        of :meth:`Reductions.values`).
    scenario : Scenario
        The run's scenario, for the true ``xi`` (after the last camera jump).
    wall_s : float
        The run's wall-clock time (s), written as ``wall_s``.
    backend : str
        The back end that ran it (``control``, ``fused``, ``compiled``),
        written as ``backend``.

    Returns
    -------
    dict
        The metrics by name: ``xi_true``, ``xi_final``, ``xi_rel_err_final``,
        ``alpha_hat`` (px/m), ``theta_hat_deg`` (deg), ``err_px_at`` (px by
        time), ``err_final``, ``err_max`` (px), ``ise`` (px^2 s) and, where
        the loop has them, ``u_peak``, ``tau_peak`` and :data:`JOINT_PEAK`.
    """
    v = {k: float(x) for k, x in values.items()}
    keys = list(v)
    xi_true = scenario.camera.segments()[-1][1].xi  # after the last jump, if any
    xi_final = complex(v["xi_final_re"], v["xi_final_im"])
    a_hat, th_hat = alpha_theta(xi_final) if xi_final != 0 else (math.nan, math.nan)
    m = {
        "xi_true": [xi_true.real, xi_true.imag],
        "xi_final": [xi_final.real, xi_final.imag],
        "xi_rel_err_final": abs(xi_final - xi_true) / abs(xi_true),
        "alpha_hat": a_hat,
        "theta_hat_deg": math.degrees(th_hat),
        "err_px_at": {k.split(":", 1)[1]: float(v[k]) for k in keys if k.startswith("err_at:")},
        "err_final": float(v["err_final"]),
        "err_max": float(v["err_max"]),
        "ise": float(v["ise"]),
    }
    for key in ("u_peak", "tau_peak"):
        if key in v:
            m[key] = float(v[key])
    joints = [v[k] for k in keys if k.startswith(JOINT_PEAK + ":")]
    if joints:
        m[JOINT_PEAK] = joints
    m["wall_s"] = wall_s
    m["backend"] = backend
    return m


#: The signals the metrics are computed from.
_USED = ("xs[", "xsd[", "xi[", "u[", "tau[")


def _require_finite(time: np.ndarray, signals: dict[str, np.ndarray]) -> None:
    first = None
    for name, values in signals.items():
        if not name.startswith(_USED):
            continue
        bad = np.flatnonzero(~np.isfinite(np.asarray(values, dtype=float)))
        if bad.size and (first is None or bad[0] < first[0]):
            first = (int(bad[0]), name)
    if first is not None:
        k, name = first
        raise SimulationError(
            f"metrics: {name} is NaN or infinite from t = {float(time[k]):.4f} s; "
            f"a run with such values has no figures"
        )


def compute_metrics(
    time: np.ndarray,
    signals: dict[str, np.ndarray],
    scenario: Scenario,
    *,
    wall_s: float,
    backend: str,
) -> dict:
    """Metrics of a run.

    ``err_max`` and ``ise`` (integral of the squared error norm, px^2 s) cover
    the whole run; ``u_peak`` and ``tau_peak`` are the largest norms of the
    command and of the torque vector, where the loop has them, and
    ``tau_joint_peak`` each joint's largest ``|tau_i|`` (what a per-joint
    torque limit such as ``visctrl tune --tau-max`` bounds).

    Parameters
    ----------
    time : ndarray
        Output times (s).
    signals : dict of str to ndarray
        Signals by name (``Result.signals``).
    scenario : Scenario
        The scenario run (its true ``xi``, switch times and settings).
    wall_s : float
        Wall-clock time of the run (s), recorded as it is.
    backend : str
        The back end that ran it, recorded as it is.

    Returns
    -------
    dict
        The figures written to ``metrics.json``.

    Raises
    ------
    SimulationError
        If a signal the metrics use (``xs``, ``xsd``, ``xi``, ``u``, ``tau``)
        is NaN or infinite somewhere: such a run has no figures.  The message
        says which and from when.
    """
    _require_finite(time, signals)
    values = reduce_run(time, signals)
    return metrics_from_values(values, scenario, wall_s=wall_s, backend=backend)
