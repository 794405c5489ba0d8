"""Estimators of ``xi`` that a control engineer would use instead of the algebraic identifier.

All take ``xs`` and the velocity ``v`` and put out ``xi``, like the algebraic
identifier, so any of them plugs into any controller.

- ``least-squares``: least squares of ``z`` on the integrated velocity
  ``w = int_{t0} v`` with a free intercept (``z = xi w + z(t0)``).  Exact
  without noise, and the efficient estimator under white pixel noise; for one
  complex parameter it coincides with DREM.
- ``gradient``: normalized gradient on the swapping filters
  ``z_f' = -a z_f + a z``, ``phi' = -a phi + v``, ``y = z - z_f = xi phi``
  (plus a decaying term): ``xi' = gain conj(phi) (y - xi phi) / (normalization + |phi|^2)``.
- ``rls``: recursive least squares with forgetting on the same filters:
  ``xi' = P conj(phi) (y - xi phi)``, ``P' = -ln(forgetting) P - P^2 |phi|^2``.

The adaptive ones converge only asymptotically, at a rate set by their gains
and the excitation; the algebraic and least-squares ones are exact from
``t0 + delta`` on.
"""

from __future__ import annotations

import math

import casadi as ca
import control as ct
import numpy as np

from ..registry.entries import get_estimator
from ..scenario.checks import check_vector, spec_arg
from ..scenario.sections import IdentifierSpec
from ..signals import labels
from .block import Block, symbols
from .identifier import ALGEBRAIC_PARAMS, guarded_ratio, identifier_parameters, velocity_labels
from .imaging import complex_mul, complex_mul_conj

__all__ = [
    "estimator",
    "estimator_parameters",
    "estimator_initial_state",
    "least_squares_estimator",
    "least_squares_initial_state",
    "gradient_estimator",
    "rls_estimator",
    "adaptive_parameters",
    "adaptive_initial_state",
]

_ADAPTIVE_PARAMS = (
    "t0",
    "filter_rate",
    "gain",
    "normalization",
    "forget_rate",
    "z_ref_0",
    "z_ref_1",
)


def least_squares_initial_state(spec: IdentifierSpec) -> np.ndarray:
    """Initial state of the least-squares block: zero sums, the held value at the prior.

    Its parameters are the algebraic identifier's (:func:`identifier_parameters`).

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings (its prior).
    """
    return np.array([0.0] * 9 + [spec.prior.real, spec.prior.imag])


def adaptive_parameters(spec: IdentifierSpec, z_ref=(0.0, 0.0)) -> tuple[float, ...]:
    """Runtime parameters of the gradient and RLS blocks (names ``_ADAPTIVE_PARAMS``).

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    return (
        spec.t0,
        spec.filter_rate,
        spec.gain,
        spec.normalization,
        -math.log(spec.forgetting),
        *check_vector("z_ref", z_ref, 2),
    )


def adaptive_initial_state(spec: IdentifierSpec, *, rls: bool) -> np.ndarray:
    """Initial state of the gradient and RLS blocks: zero filters, the estimate at the prior.

    RLS (``rls``) adds its gain ``P``, starting at ``p0``.

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings (its prior and ``p0``).
    rls : bool
        The RLS block's state (with its gain ``P``), else the gradient block's.
    """
    x0 = [0.0] * 4 + [spec.prior.real, spec.prior.imag]
    return np.array(x0 + [spec.p0] if rls else x0)


def estimator_parameters(spec: IdentifierSpec, z_ref=(0.0, 0.0)) -> tuple[float, ...]:
    """Runtime parameters of the estimator block of ``spec.form`` (from its registry entry).

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings; ``spec.form`` names its registry entry.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """

    return tuple(get_estimator(spec.form).values(spec, z_ref)[0])


def estimator_initial_state(spec: IdentifierSpec) -> np.ndarray:
    """Initial state of the estimator block of ``spec.form`` (from its registry entry).

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings; ``spec.form`` names its registry entry.
    """

    return np.asarray(get_estimator(spec.form).values(spec, (0.0, 0.0))[1], dtype=float)


def _block(name, velocity_signal, **kw):
    return Block(
        name,
        inputs=labels("xs", 2) + velocity_labels(velocity_signal),
        outputs=labels("xi", 2),
        **kw,
    ).iosys()


def least_squares_estimator(
    spec: IdentifierSpec | None = None,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """Least squares of ``z`` on ``w = int v`` with an intercept: ``xs, vel -> xi``.

    ``xi = (tau S_zw - S_z S_w*) / (tau S_ww - |S_w|^2)`` from running sums of
    ``w``, ``|w|^2``, ``z conj(w)``, ``z`` over ``[t0, t]``; the prior until
    ``t0 + delta``, and the guard and hold of the algebraic identifier (the
    denominator's scale is ``tau S_ww``, so the guard bounds the
    Cauchy-Schwarz ratio).

    Parameters
    ----------
    spec : IdentifierSpec, optional
        The estimator's settings (``docs/estimators.md``).
    z_ref : (float, float)
        The first measurement (px), subtracted from ``xs`` inside the block.
    velocity_signal : {'vel', 'u'}
        The signal read as the end-point velocity.
    name : str
        System name.

    Examples
    --------
    >>> least_squares_estimator(IdentifierSpec(form="least-squares")).output_labels
    ['xi[0]', 'xi[1]']
    """
    spec = spec_arg(spec, IdentifierSpec, "spec", form="least-squares")
    t, ts, x, u, p = symbols(11, 4, len(ALGEBRAIC_PARAMS))
    t0, delta, prior, guard, rate, z_ref_s = p[0], p[1], p[2:4], p[4], p[5], p[6:8]
    z, v = u[0:2] - z_ref_s, u[2:4]
    w, Sw, Sww, Szw, Sz, hold = x[0:2], x[2:4], x[4], x[5:7], x[7:9], x[9:11]
    tau = t - t0
    N = tau * Szw - complex_mul_conj(Sw, Sz)  # tau S_zw - S_z conj(S_w)
    Dr = tau * Sww - (Sw[0] ** 2 + Sw[1] ** 2)
    D = ca.vertcat(Dr, 0)
    xi, dhold = guarded_ratio(N, D, tau * Sww, hold, prior, ts >= t0 + delta, guard, rate)
    rates = ca.vertcat(v, w, w[0] ** 2 + w[1] ** 2, complex_mul_conj(w, z), z)
    on = ts >= t0
    dx = ca.vertcat(ca.if_else(on, rates, ca.DM.zeros(rates.numel())), dhold)
    states = ("w_0", "w_1", "int_w_0", "int_w_1", "int_ww", "int_zw_0", "int_zw_1")
    return _block(
        name,
        velocity_signal,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        dx=dx,
        y=xi,
        states=states + ("int_z_0", "int_z_1", "hold_0", "hold_1"),
        params=ALGEBRAIC_PARAMS,
        p_values=identifier_parameters(spec, z_ref),
        x0=least_squares_initial_state(spec),
        switch_times=(spec.t0, spec.t0 + spec.delta),
    )


def _adaptive(spec, z_ref, velocity_signal, name, rls: bool):
    t, ts, x, u, p = symbols(7 if rls else 6, 4, len(_ADAPTIVE_PARAMS))
    t0, a, gain, norm, forget, z_ref_s = p[0], p[1], p[2], p[3], p[4], p[5:7]
    z, v = u[0:2] - z_ref_s, u[2:4]
    zf, phi, xi = x[0:2], x[2:4], x[4:6]
    err = z - zf - complex_mul(xi, phi)
    phi2 = phi[0] ** 2 + phi[1] ** 2
    if rls:
        P = x[6]
        dxi = P * complex_mul_conj(phi, err)
        extra = ca.vertcat(forget * P - P**2 * phi2)
        states = ("zf_0", "zf_1", "phi_0", "phi_1", "xi_0", "xi_1", "P")
    else:
        dxi = gain * complex_mul_conj(phi, err) / (norm + phi2)
        extra = ca.SX(0, 1)
        states = ("zf_0", "zf_1", "phi_0", "phi_1", "xi_0", "xi_1")
    # The filters run from the start, so that at t0 they are already matched
    # to the measurement; only the adaptation waits for t0.
    adapt = ca.vertcat(dxi, extra)
    dx = ca.vertcat(
        a * (z - zf), -a * phi + v, ca.if_else(ts >= t0, adapt, ca.DM.zeros(adapt.numel()))
    )
    return _block(
        name,
        velocity_signal,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        dx=dx,
        y=xi,
        states=states,
        params=_ADAPTIVE_PARAMS,
        p_values=adaptive_parameters(spec, z_ref),
        x0=adaptive_initial_state(spec, rls=rls),
        switch_times=(spec.t0,),
    )


def gradient_estimator(
    spec: IdentifierSpec | None = None,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """Normalized-gradient estimator on swapping filters: ``xs, vel -> xi``.

    Knobs: ``filter_rate`` ``a`` (1/s), ``gain`` (1/s), ``normalization``
    (m^2); the estimate starts at the prior and adapts from ``t0``.

    Parameters
    ----------
    spec : IdentifierSpec, optional
        The estimator's settings (``docs/estimators.md``).
    z_ref : (float, float)
        The first measurement (px), subtracted from ``xs`` inside the block.
    velocity_signal : {'vel', 'u'}
        The signal read as the end-point velocity.
    name : str
        System name.

    Examples
    --------
    >>> gradient_estimator().state_labels[-2:]
    ['xi_0', 'xi_1']
    """
    spec = spec_arg(spec, IdentifierSpec, "spec", form="gradient")
    return _adaptive(spec, z_ref, velocity_signal, name, rls=False)


def rls_estimator(
    spec: IdentifierSpec | None = None,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """Recursive least squares with forgetting on swapping filters: ``xs, vel -> xi``.

    Knobs: ``filter_rate`` (1/s), ``forgetting`` in (0, 1] (weight kept of data
    one second old), ``p0`` (initial gain, 1/(m^2 s)).

    Parameters
    ----------
    spec : IdentifierSpec, optional
        The estimator's settings (``docs/estimators.md``).
    z_ref : (float, float)
        The first measurement (px), subtracted from ``xs`` inside the block.
    velocity_signal : {'vel', 'u'}
        The signal read as the end-point velocity.
    name : str
        System name.

    Examples
    --------
    >>> rls_estimator().state_labels[-1]
    'P'
    """
    spec = spec_arg(spec, IdentifierSpec, "spec", form="rls")
    return _adaptive(spec, z_ref, velocity_signal, name, rls=True)


def estimator(
    spec: IdentifierSpec | None = None,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """The estimator block of ``spec.form``: the factory of its registry entry.

    Any form of ``visctrl.registry.estimator_names()``, including registered ones.

    Parameters
    ----------
    spec : IdentifierSpec, optional
        The estimator's settings (``docs/estimators.md``).
    z_ref : (float, float)
        The first measurement (px), subtracted from ``xs`` inside the block.
    velocity_signal : {'vel', 'u'}
        The signal read as the end-point velocity.
    name : str
        System name.

    Examples
    --------
    >>> estimator(IdentifierSpec(form="rls")).name
    'identifier'
    """

    spec = spec_arg(spec, IdentifierSpec, "spec")
    entry = get_estimator(spec.form)
    return entry.factory(spec, z_ref=z_ref, velocity_signal=velocity_signal, name=name)
