"""Figures of merit of a run, as written to ``metrics.json``.

The reductions over a run (errors, integrals, peaks) are one CasADi function
of the loop's outputs, used on the NumPy signals of a single run and inside
the compiled batch, where only these few numbers leave each run.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import casadi as ca
import numpy as np

from .block import buffered
from .identifier import alpha_theta
from .scenario import Scenario

__all__ = [
    "ERR_TIMES",
    "compute_metrics",
    "metrics_from_values",
    "reductions",
    "tracking_error",
    "xi_error",
]

#: Times (s) at which ``err_px_at`` reports the tracking-error norm.
ERR_TIMES = (0.5, 1.0, 2.0, 3.0)


def tracking_error(signals: dict[str, np.ndarray]) -> np.ndarray:
    """Norm of ``xs - xsd`` (px) at every output time."""
    return np.hypot(signals["xs[0]"] - signals["xsd[0]"], signals["xs[1]"] - signals["xsd[1]"])


def xi_error(signals: dict[str, np.ndarray], xi: complex) -> np.ndarray:
    """``|xi_hat - xi| / |xi|`` at every output time."""
    return np.abs(signals["xi[0]"] + 1j * signals["xi[1]"] - xi) / abs(xi)


@functools.lru_cache(maxsize=32)
def _reductions(labels: tuple[str, ...], time: tuple[float, ...]) -> tuple[ca.Function, tuple]:
    t = np.asarray(time)
    Y = ca.MX.sym("Y", len(labels), t.size)
    row = {name: i for i, name in enumerate(labels)}

    def sig(name):
        return Y[row[name], :]

    e2 = (sig("xs[0]") - sig("xsd[0]")) ** 2 + (sig("xs[1]") - sig("xsd[1]")) ** 2
    err = ca.sqrt(e2)
    keys, vals = [], []
    for tk in ERR_TIMES:
        if tk <= t[-1] + 1e-12:
            keys.append(f"err_at:{tk:g}")
            vals.append(err[int(np.argmin(np.abs(t - tk)))])
    keys += ["err_final", "err_max", "ise", "xi_final_re", "xi_final_im"]
    dt = ca.DM(np.diff(t)).T
    ise = ca.sum2(0.5 * (e2[:, 1:] + e2[:, :-1]) * dt) if t.size > 1 else ca.MX(0)
    vals += [err[-1], ca.mmax(err), ise, sig("xi[0]")[-1], sig("xi[1]")[-1]]
    if "u[0]" in row:
        keys.append("u_peak")
        vals.append(ca.mmax(ca.sqrt(sig("u[0]") ** 2 + sig("u[1]") ** 2)))
    taus = [name for name in labels if name.startswith("tau[")]
    if taus:
        keys.append("tau_peak")
        vals.append(ca.mmax(ca.sqrt(sum(sig(name) ** 2 for name in taus))))
    return ca.Function("metrics", [Y], [ca.vertcat(*vals)]), tuple(keys)


def reductions(labels: Sequence[str], time: np.ndarray) -> tuple[ca.Function, tuple[str, ...]]:
    """``f(Y) -> values`` of a run's outputs ``Y`` (rows ``labels``) and the values' keys."""
    return _reductions(tuple(labels), tuple(float(v) for v in np.asarray(time)))


def metrics_from_values(
    keys: Sequence[str], values: np.ndarray, scenario: Scenario, *, wall_s: float, backend: str
) -> dict:
    """The ``metrics.json`` dict from the reductions of a run."""
    v = dict(zip(keys, np.asarray(values, dtype=float).ravel(), strict=True))
    xi_true = scenario.camera.xi
    xi_final = complex(v["xi_final_re"], v["xi_final_im"])
    a_hat, th_hat = alpha_theta(xi_final)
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
    m["wall_s"] = wall_s
    m["backend"] = backend
    return m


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
    command and of the torque vector, where the loop has them.
    """
    labels = list(signals)
    fn, keys = reductions(labels, time)
    (values,) = buffered(fn)(np.vstack([signals[k] for k in labels]))
    return metrics_from_values(keys, values, scenario, wall_s=wall_s, backend=backend)
