"""Algebraic on-line identifier of ``xi = alpha exp(j theta)`` (paper §4, ``docs/design.md`` §2).

From ``dz/dt = xi v`` (``z = xs[0] + j xs[1]``, ``v = vel[0] + j vel[1]``)::

    paper form:            xi = [(t - t0) z - int z] / int (s - t0) v
    double-integral form:  xi = int (2s - t - t0) z / int (t - s)(s - t0) v

Both are exact for every ``t > t0`` at which the denominator is non-zero: the
initial condition and ``beta`` are annihilated.  The running integrals are the
block's states.  A constant ``z_ref`` is subtracted from ``z`` inside the
integrals; both numerators are invariant to it, and taking it near the first
measurement removes the cancellation between ``(t - t0) z`` and ``int z`` at
small ``t - t0``.
"""

from __future__ import annotations

import math

import casadi as ca
import control as ct
import numpy as np

from ..scenario.checks import check_vector, spec_arg
from ..scenario.sections import IdentifierSpec
from ..signals import labels
from .block import Block, symbols
from .imaging import complex_div

__all__ = [
    "algebraic_identifier",
    "guarded_ratio",
    "alpha_theta",
    "identifier_parameters",
    "identifier_initial_state",
    "xi_from_alpha_theta",
    "velocity_labels",
    "VELOCITY_SIGNALS",
]

ALGEBRAIC_FORMS = ("paper", "double-integral")

ALGEBRAIC_PARAMS = (
    "t0",
    "delta",
    "prior_re",
    "prior_im",
    "guard",
    "hold_rate",
    "z_ref_0",
    "z_ref_1",
)


def alpha_theta(xi) -> tuple[float, float]:
    """``(alpha, theta)`` of ``xi`` by the errata's convention (``alpha < 0``).

    Eq. (16) of the paper, ``alpha = |xi|``, ``theta = arctan(xi2 / xi1)``, contradicts
    ``alpha < 0`` and loses the quadrant; the sign of ``alpha`` is known from
    ``depth > focal_length``, so ``alpha = -|xi|`` and ``theta = atan2(-xi2, -xi1)``.

    Parameters
    ----------
    xi : complex or pair
        ``xi`` as a complex number or ``(re, im)``.

    Returns
    -------
    alpha : float
        Scale (px/m), negative.
    theta : float
        Rotation (rad) in ``(-pi, pi]``.

    Examples
    --------
    >>> a, th = alpha_theta(xi_from_alpha_theta(-402.0, math.radians(135)))
    >>> round(a, 6), round(math.degrees(th), 6)
    (-402.0, 135.0)
    >>> alpha_theta(400.0)  # theta = pi, not -pi (a signed zero would give that)
    (-400.0, 3.141592653589793)

    Raises
    ------
    ValueError
        If ``xi`` is zero (it has no rotation).
    """
    xi = complex(*xi) if not isinstance(xi, (complex, float, int)) else complex(xi)
    if xi == 0:
        raise ValueError("xi: zero has no scale or rotation")
    # + 0.0 turns a negative zero positive, which keeps theta in (-pi, pi].
    return -abs(xi), math.atan2(-xi.imag + 0.0, -xi.real + 0.0)


def xi_from_alpha_theta(alpha: float, theta: float) -> complex:
    """``xi = alpha exp(j theta)``, the inverse of :func:`alpha_theta`.

    Parameters
    ----------
    alpha : float
        Scale (px/m), negative for a camera above the plane.
    theta : float
        Rotation about the optical axis (rad; a scenario's ``theta_deg`` is
        in degrees: ``math.radians`` it).

    Returns
    -------
    complex

    Examples
    --------
    >>> import math
    >>> import visctrl
    >>> cam = visctrl.CameraSpec(theta_deg=30.0)
    >>> alpha, theta = alpha_theta(cam.xi)
    >>> round(math.degrees(theta), 9), abs(xi_from_alpha_theta(alpha, theta) - cam.xi) < 1e-9
    (30.0, True)
    """
    return alpha * complex(math.cos(theta), math.sin(theta))


def guarded_ratio(N, D, scale, hold, prior, active, guard, rate):
    """Output and hold dynamics of an estimate ``N / D`` (complex pairs).

    Before ``active`` the prior; then ``N / D`` while ``|D| > guard * scale``,
    else the held value, which tracks the estimate at ``rate`` while it is
    good.  ``guard = 0`` switches the guard off; the hold is then not tracked
    either, so an estimate that runs away where ``D`` crosses zero does not
    drive a state.

    Parameters
    ----------
    N, D : casadi.SX
        Numerator and denominator of the estimate, complex pairs ``(re, im)``.
    scale : casadi.SX
        The size of ``D`` that counts as large (``|D|`` is compared with ``guard * scale``).
    hold : casadi.SX
        The held value (a state of the block).
    prior : casadi.SX
        The estimate before ``active``.
    active : casadi.SX
        True from ``t0 + delta`` on.
    guard : casadi.SX
        The guard's relative threshold; 0 switches it off.
    rate : casadi.SX
        How fast the hold tracks a good estimate (1/s).
    """
    good = ca.logic_and(ca.sqrt(D[0] ** 2 + D[1] ** 2) > guard * scale, scale > 0)
    estimate = complex_div(N, D, safe=True)
    xi = ca.if_else(active, ca.if_else(good, estimate, hold), prior)
    tracking = ca.logic_and(ca.logic_and(active, good), guard > 0)
    dhold = ca.if_else(tracking, rate * (estimate - hold), ca.DM.zeros(2))
    return xi, dhold


#: The velocity signals an estimator reads: the measured ``J(q) dq``, or the command ``u``.
VELOCITY_SIGNALS = ("vel", "u")


def velocity_labels(velocity_signal: str) -> list[str]:
    """The labels of an estimator's velocity input; another signal is a ``ValueError``.

    Parameters
    ----------
    velocity_signal : {'vel', 'u'}
        The measured end-point velocity or the command.

    Examples
    --------
    >>> velocity_labels("u")
    ['u[0]', 'u[1]']
    """
    if not isinstance(velocity_signal, str) or velocity_signal not in VELOCITY_SIGNALS:
        raise ValueError(
            f"velocity_signal: expected one of {', '.join(VELOCITY_SIGNALS)}, "
            f"got {velocity_signal!r:.60}"
        )
    return labels(velocity_signal, 2)


def identifier_parameters(spec: IdentifierSpec, z_ref=(0.0, 0.0)) -> tuple[float, ...]:
    """Runtime parameters of the identifier block (names in ``block_of(sys).params``).

    Parameters
    ----------
    spec : IdentifierSpec
        The identifier's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    prior = spec.prior
    return (
        spec.t0,
        spec.delta,
        prior.real,
        prior.imag,
        spec.guard,
        spec.hold_rate,
        *check_vector("z_ref", z_ref, 2),
    )


def identifier_initial_state(spec: IdentifierSpec) -> np.ndarray:
    """Initial state: zero integrals, the held value at the prior.

    Parameters
    ----------
    spec : IdentifierSpec
        The identifier's settings (its prior).
    """
    x0 = np.zeros(7 if spec.form == "paper" else 12)
    x0[-2:] = (spec.prior.real, spec.prior.imag)
    return x0


def algebraic_identifier(
    spec: IdentifierSpec | None = None,
    *,
    z_ref=(0.0, 0.0),
    velocity_signal: str = "vel",
    name: str = "identifier",
) -> ct.NonlinearIOSystem:
    """Algebraic identifier block ``xs, vel -> xi``.

    Before ``t0 + delta`` the output is the prior; afterwards the estimate,
    except while the denominator is small (``|D| <= guard * int |w v|``, with
    ``w`` the form's weight), when it holds the last good value.  The held
    value is a state that tracks the estimate at ``hold_rate`` while it is good.
    ``guard = 0`` switches the guard off.

    Parameters
    ----------
    spec : IdentifierSpec, optional
        Form, ``t0``, ``delta``, prior, guard and hold rate.
    z_ref : pair, optional
        Constant subtracted from ``xs`` inside the integrals (px); the estimate
        does not depend on it, its rounding error does.  The loop builders use
        the first measurement.
    velocity_signal : str
        Name of the velocity input: ``vel`` (measured ``J(q) dq``) or ``u`` (command).
    name : str
        System name.

    Returns
    -------
    control.NonlinearIOSystem
        Inputs ``xs[0..1]``, ``vel[0..1]`` (or ``u[0..1]``); outputs ``xi[0..1]``.

    Examples
    --------
    >>> ident = algebraic_identifier()
    >>> ident.input_labels, ident.output_labels
    (['xs[0]', 'xs[1]', 'vel[0]', 'vel[1]'], ['xi[0]', 'xi[1]'])
    """
    spec = spec_arg(spec, IdentifierSpec, "spec")
    velocity = velocity_labels(velocity_signal)
    if spec.form not in ALGEBRAIC_FORMS:
        raise ValueError(
            f"form: {spec.form!r} is not an algebraic form ({', '.join(ALGEBRAIC_FORMS)}); "
            f"see visctrl.estimator()"
        )
    paper = spec.form == "paper"
    nx = 7 if paper else 12
    t, ts, x, u, p = symbols(nx, 4, len(ALGEBRAIC_PARAMS))
    t0, delta, prior, guard, rate, z_ref_s = p[0], p[1], p[2:4], p[4], p[5], p[6:8]
    z, v = u[0:2] - z_ref_s, u[2:4]
    tau = t - t0
    on = ts >= t0
    active = ts >= t0 + delta
    speed = ca.sqrt(v[0] ** 2 + v[1] ** 2)
    if paper:
        Z, V, E, hold = x[0:2], x[2:4], x[4], x[5:7]
        N = tau * z - Z
        D = V
        scale = E
        rates = ca.vertcat(z, tau * v, tau * speed)
        states = ("int_z_0", "int_z_1", "int_tv_0", "int_tv_1", "int_t_speed")
    else:
        Z, Zt, V, Vt, E, Et, hold = x[0:2], x[2:4], x[4:6], x[6:8], x[8], x[9], x[10:12]
        N = 2 * Zt - tau * Z
        D = tau * V - Vt
        scale = tau * E - Et
        rates = ca.vertcat(z, tau * z, tau * v, tau**2 * v, tau * speed, tau**2 * speed)
        states = (
            "int_z_0",
            "int_z_1",
            "int_tz_0",
            "int_tz_1",
            "int_tv_0",
            "int_tv_1",
            "int_t2v_0",
            "int_t2v_1",
            "int_t_speed",
            "int_t2_speed",
        )
    xi, dhold = guarded_ratio(N, D, scale, hold, prior, active, guard, rate)
    dx = ca.vertcat(ca.if_else(on, rates, ca.DM.zeros(rates.numel())), dhold)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        dx=dx,
        y=xi,
        states=states + ("hold_0", "hold_1"),
        inputs=labels("xs", 2) + velocity,
        outputs=labels("xi", 2),
        params=ALGEBRAIC_PARAMS,
        p_values=identifier_parameters(spec, z_ref),
        x0=identifier_initial_state(spec),
        switch_times=(spec.t0, spec.t0 + spec.delta),
    )
    return block.iosys()
