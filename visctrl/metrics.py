"""Figures of merit of a run, as written to ``metrics.json``."""

from __future__ import annotations

import math

import numpy as np

from .identifier import alpha_theta
from .scenario import Scenario

__all__ = ["ERR_TIMES", "compute_metrics", "tracking_error"]

#: Times (s) at which ``err_px_at`` reports the tracking-error norm.
ERR_TIMES = (0.5, 1.0, 2.0, 3.0)


def tracking_error(signals: dict[str, np.ndarray]) -> np.ndarray:
    """Norm of ``xs - xsd`` (px) at every output time."""
    return np.hypot(signals["xs[0]"] - signals["xsd[0]"], signals["xs[1]"] - signals["xsd[1]"])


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
    command and of the torque vector.
    """
    xi_true = scenario.camera.xi
    xi_final = complex(signals["xi[0]"][-1], signals["xi[1]"][-1])
    err = tracking_error(signals)
    a_hat, th_hat = alpha_theta(xi_final)
    m = {
        "xi_true": [xi_true.real, xi_true.imag],
        "xi_final": [xi_final.real, xi_final.imag],
        "xi_rel_err_final": abs(xi_final - xi_true) / abs(xi_true),
        "alpha_hat": a_hat,
        "theta_hat_deg": math.degrees(th_hat),
        "err_px_at": {
            f"{t:g}": float(err[int(np.argmin(np.abs(time - t)))])
            for t in ERR_TIMES
            if t <= time[-1] + 1e-12
        },
        "err_final": float(err[-1]),
        "err_max": float(err.max()),
        "ise": float(np.trapezoid(err**2, time)),
        "u_peak": float(np.hypot(signals["u[0]"], signals["u[1]"]).max()),
    }
    taus = [k for k in signals if k.startswith("tau[")]
    if taus:
        m["tau_peak"] = float(np.sqrt(sum(signals[k] ** 2 for k in taus)).max())
    m["wall_s"] = wall_s
    m["backend"] = backend
    return m
