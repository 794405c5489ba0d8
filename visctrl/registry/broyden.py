"""Broyden's estimator of the whole image Jacobian, and a PI law on it (``docs/estimators.md``).

Registered through the public registry only, as a plugin would be: the
estimator ``broyden`` (Jägersand 1997; the dynamic Broyden update of
Piepmeier, McMurray and Lipkin 2004) and the law ``broyden-pi``.  The blocks
are given as :class:`~visctrl.registry.Definition` (CasADi alone), so this
module registers without python-control.

The model.  The image point moves as ``d xs/dt = J vel``, ``vel = J(q) dq``
the end point's velocity, with ``J`` a constant 2 x 2 matrix.  The paper's
camera has ``J = alpha R(theta)``, a similarity (``xi``); a mirrored image
(``det J < 0``) or a tilted camera is not one.  ``broyden`` estimates the
whole ``J`` and puts it out as ``jac`` (by rows), and as ``xi`` its nearest
similarity, ``((J00 + J11) + j (J10 - J01)) / 2``, so that any law on ``xi``
runs on it too.

The secant update (sampled loop, per frame).  Between two frames that
arrived, ``z`` moved by ``dz = z_k - z_g`` while the end point moved by
``dw = sum h vel`` (the velocities held over the frames since; exact, as
``vel`` is a frame's mean velocity, ``docs/design.md`` §8), and ``dz = J dw``
exactly without noise.  With the normalised step ``q = dw / n``,
``n^2 = epsilon h^2 + |dw|^2`` (``h`` the time between the two frames;
``epsilon``, a speed squared, keeps a still arm from dividing noise by a
vanishing ``dw``), the update is rank one, along the secant's error::

    g = P q / (1 + q^T P q)
    J_hat <- J_hat + (dz - J_hat dw) g^T / n
    P <- (P - P q q^T P / (1 + q^T P q)) / lambda_h

Broyden's own update is ``P = I`` with ``lambda_h = 1``: the smallest change
of ``J_hat`` that meets ``J_hat dw = dz``, which forgets, along each new
direction, what the old ones taught.  The 2 x 2 ``P`` (the dynamic Broyden
update) keeps it: ``J_hat`` is the least-squares fit of the secants, each
weighted by ``lambda`` per second of its age (``lambda_h = lambda^h``;
``forgetting``), from ``J_hat(0)`` weighted by ``1 / gain``; without noise it
is exact, to the prior's fading weight, once the arm has moved in two
directions, and a camera that moves is followed at the rate ``-ln lambda``.
The forgetting stops where ``P`` is back at its start (``trace P`` at most
``2 gain T``, ``T`` the frame period), so that a still arm does not wind it
up.  Lost frames are bridged: ``dw`` accumulates over them.

The continuous form (python-control, fused, compiled).  As ``h -> 0``, with
``P = h P_c``, the update becomes ``dJ_hat/dt = (dxs/dt - J_hat vel)
(P_c vel)^T / (epsilon + |vel|^2)``.  ``dxs/dt`` is not measured, so both
signals go through the same stable filter ``1/(s + a)`` (``a =
identifier.filter_rate``), the gradient estimator's swapping filters:
``zf' = a (z - zf)``, ``phi' = -a phi + vel``, and ``y = z - zf`` obeys
``y = J phi`` exactly for a constant ``J`` (both start at zero, ``z`` taken
from the first measurement).  On the filtered pair, with
``m^2 = epsilon / a^2 + |phi|^2`` (``a phi`` is the filtered ``vel``)::

    dJ_hat/dt = (y - J_hat phi) (P phi)^T / m^2
    dP/dt = beta P (1 - trace P / (2 gain)) - P phi phi^T P / m^2

with ``beta = -ln lambda`` and ``P(0) = gain I`` (1/s).  The two forms are
one estimator sampled two ways, not one discretised into the other: each
back end runs its own, and the per-frame objects (:mod:`visctrl.realtime`)
the secant one.

The law ``broyden-pi``: the PI law of eq. (12) with ``J_hat`` in place of
``xi``, ``u = J_hat^-1 (dxsd - K1 e - K0 int e)``, ``e = xs - xsd``; with
``J_hat = J`` the error obeys ``e' + K1 e + K0 int e = 0`` as with the exact
``xi``.  It reads ``jac``, which only an estimator of the whole matrix puts
out.

Parameters (``[identifier.params]``): ``forgetting`` (``lambda``, in (0, 1]),
``gain`` (1/s), ``epsilon`` ((m/s)^2) and ``initial``, the starting
``J_hat`` by rows (px/m); empty, the prior's similarity
``alpha_prior R(theta_prior)``.  The law's gains ``controller.k1`` and
``controller.k0`` are declared tunable (``visctrl tune``).
"""

from __future__ import annotations

import math

import casadi as ca

from .definition import Definition
from .entries import PI_START_PARAMS, Param, register_estimator, register_law

__all__ = ["similarity"]

_ESTIMATOR, _LAW = "broyden", "broyden-pi"
_PARAMS = ("t0", "filter_rate", "broyden_beta", "broyden_gain", "broyden_epsilon")
_PARAMS += ("z_ref_0", "z_ref_1")
_FRAME_PARAMS = ("t0", "broyden_beta", "broyden_gain", "broyden_epsilon")
_LAW_PARAMS = ("k1_0", "k1_1", "k0_0", "k0_1", *PI_START_PARAMS)


def _positive(value: float) -> None:
    if not value > 0:
        raise ValueError(f"must be > 0, got {value!r}")


def _fraction(value: float) -> None:
    if not 0 < value <= 1:
        raise ValueError(f"must be in (0, 1], got {value!r}")


def _initial(value: tuple) -> None:
    if len(value) not in (0, 4):
        raise ValueError(f"expected 4 numbers (J by rows, px/m) or none, got {len(value)}")
    if value and value[0] * value[3] - value[1] * value[2] == 0:
        raise ValueError(f"a singular matrix cannot start the law, got {list(value)}")


def _params(spec):
    # The scenario's [identifier.params], checked against the schema of the
    # entry it names (these functions may serve under another name).
    return spec.params


def _start(spec) -> tuple[float, ...]:
    """The starting ``J_hat`` by rows: ``initial``, or the prior's similarity."""
    initial = _params(spec)["initial"]
    return tuple(initial) if initial else similarity(spec.prior)


def _velocity(velocity_signal: str) -> list[str]:
    if velocity_signal not in ("vel", "u"):
        raise ValueError(f"velocity_signal: expected vel or u, got {velocity_signal!r:.60}")
    return [f"{velocity_signal}[{i}]" for i in range(2)]


def _estimates(J) -> ca.SX:
    """``xi`` (the nearest similarity) and ``jac`` of ``J`` by rows."""
    xi = ca.vertcat(0.5 * (J[0] + J[3]), 0.5 * (J[2] - J[1]))
    return ca.vertcat(xi, J)


def _times(J, w) -> ca.SX:
    """``J w`` for ``J`` by rows."""
    return ca.vertcat(J[0] * w[0] + J[1] * w[1], J[2] * w[0] + J[3] * w[1])


def _outer(r, w) -> ca.SX:
    """``r w^T`` by rows."""
    return ca.vertcat(r[0] * w[0], r[0] * w[1], r[1] * w[0], r[1] * w[1])


def _gain(P, q) -> ca.SX:
    """``P q`` for the symmetric ``P = (P00, P01, P11)``."""
    return ca.vertcat(P[0] * q[0] + P[1] * q[1], P[1] * q[0] + P[2] * q[1])


def _rank_one(g) -> ca.SX:
    """``g g^T`` as ``(00, 01, 11)``."""
    return ca.vertcat(g[0] ** 2, g[0] * g[1], g[1] ** 2)


_OUTPUTS = ["xi[0]", "xi[1]"] + [f"jac[{i}]" for i in range(4)]
_J_STATES = ("J_00", "J_01", "J_10", "J_11", "P_00", "P_01", "P_11")


def _common(spec) -> tuple[float, float, float]:
    par = _params(spec)
    return -math.log(par["forgetting"]), par["gain"], par["epsilon"]


# ----------------------------------------------------------------------------- continuous
def values(spec, z_ref=(0.0, 0.0)):
    """``(params, x0)`` of :func:`estimator`: filters at zero, ``J_hat`` at its start."""
    beta, gain, eps = _common(spec)
    p = (spec.t0, spec.filter_rate, beta, gain, eps, *map(float, z_ref))
    return p, (0.0, 0.0, 0.0, 0.0, *_start(spec), gain, 0.0, gain)


def estimator(spec, *, z_ref=(0.0, 0.0), velocity_signal="vel", name="identifier") -> Definition:
    """The continuous dynamic Broyden estimator on swapping filters: ``xs, vel -> xi, jac``."""
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    x, u, p = ca.SX.sym("x", 11), ca.SX.sym("u", 4), ca.SX.sym("p", len(_PARAMS))
    t0, a, beta, gain, eps, z_ref_s = p[0], p[1], p[2], p[3], p[4], p[5:7]
    z, v = u[0:2] - z_ref_s, u[2:4]
    zf, phi, J, P = x[0:2], x[2:4], x[4:8], x[8:11]
    m2 = eps / a**2 + phi[0] ** 2 + phi[1] ** 2
    Pphi = _gain(P, phi)
    dJ = _outer(z - zf - _times(J, phi), Pphi) / m2
    dP = beta * (1 - (P[0] + P[2]) / (2 * gain)) * P - _rank_one(Pphi) / m2
    adapt = ca.vertcat(dJ, dP)
    # The filters run from the start, so that at t0 they are matched to the
    # measurement; only the adaptation waits for t0.
    dx = ca.vertcat(a * (z - zf), -a * phi + v, ca.if_else(ts >= t0, adapt, ca.DM.zeros(7)))
    p_values, x0 = values(spec, z_ref)
    return Definition(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=_estimates(J),
        dx=dx,
        inputs=["xs[0]", "xs[1]", *_velocity(velocity_signal)],
        outputs=_OUTPUTS,
        states=("zf_0", "zf_1", "phi_0", "phi_1", *_J_STATES),
        params=_PARAMS,
        p_values=p_values,
        x0=x0,
        switch_times=(spec.t0,),
    )


# ----------------------------------------------------------------------------- per frame
def _delay(camera, velocity_signal: str) -> int:
    # Frames between the velocity of an interval and the frame that ends it
    # arriving: the latency, and one more for the command, held a frame earlier.
    return camera.latency_frames + (1 if velocity_signal == "u" else 0)


def frame_values(spec, camera, z_ref=(0.0, 0.0), *, velocity_signal="vel"):
    """``(params, x0)`` of :func:`frame`: no frame seen yet, ``J_hat`` at its start.

    ``P`` starts at ``gain T`` (``T`` the frame period), the continuous
    ``P(0)`` over one frame.
    """
    beta, gain, eps = _common(spec)
    d = _delay(camera, velocity_signal)
    start = gain * camera.frame_period
    x0 = (0.0,) * 7 + (*_start(spec), start, 0.0, start) + (0.0,) * (2 * d)
    return (spec.t0, beta, start, eps), x0


def frame(spec, camera, *, z_ref=(0.0, 0.0), velocity_signal="vel", name="identifier"):
    """The secant update once a frame: ``xm, vel, frame -> xi, jac`` (period ``camera``'s)."""
    d = _delay(camera, velocity_signal)
    T = camera.frame_period
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    x, u, p = ca.SX.sym("x", 14 + 2 * d), ca.SX.sym("u", 5), ca.SX.sym("p", 4)
    t0, beta, start, eps = p[0], p[1], p[2], p[3]
    t_prev, t_last, seen, z_last, w_acc = x[0], x[1], x[2], x[3:5], x[5:7]
    J, P = x[7:11], x[11:14]
    line = ca.reshape(x[14:], 2, d) if d else None
    v = line[:, 0] if d else u[2:4]
    finite = ca.logic_and(
        ca.logic_and(u[0] == u[0], ca.fabs(u[0]) < ca.inf),
        ca.logic_and(u[1] == u[1], ca.fabs(u[1]) < ca.inf),
    )
    ok = ca.logic_and(u[4] > 0.5, finite)
    z = ca.if_else(ok, u[0:2], z_last)  # a lost frame's value is not used
    dw = w_acc + (t - t_prev) * v
    h = t - t_last
    n2 = eps * h**2 + dw[0] ** 2 + dw[1] ** 2
    taken = t - camera.latency_frames * T  # when the frame now delivered was taken
    active = ca.logic_and(ca.logic_and(ok, seen > 0.5), ca.logic_and(taken >= t0, n2 > 0))
    n = ca.sqrt(ca.if_else(n2 > 0, n2, 1))
    q = dw / n
    Pq = _gain(P, q)
    s = 1 + q[0] * Pq[0] + q[1] * Pq[1]
    J_new = J + _outer(z - z_last - _times(J, dw), Pq) / (n * s)
    P_post = P - _rank_one(Pq) / s
    # Forgotten at lambda per second, up to where P started.
    grow = (ca.exp(beta * h) - 1) * (1 - (P_post[0] + P_post[2]) / (2 * start))
    P_new = P_post * (1 + ca.fmax(grow, 0))
    J_next = ca.if_else(active, J_new, J)
    nxt = [
        t,
        ca.if_else(ok, t, t_last),
        ca.if_else(ok, 1, seen),
        ca.if_else(ok, z, z_last),
        ca.if_else(ok, ca.DM.zeros(2), dw),
        J_next,
        ca.if_else(active, P_new, P),
    ]
    if d:
        nxt.append(ca.vec(ca.horzcat(line[:, 1:], u[2:4])))
    p_values, x0 = frame_values(spec, camera, z_ref, velocity_signal=velocity_signal)
    states = ("t_prev", "t_last", "seen", "z_last_0", "z_last_1", "w_0", "w_1", *_J_STATES)
    return Definition(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=_estimates(J_next),
        dx=ca.vertcat(*nxt),
        inputs=["xm[0]", "xm[1]", *_velocity(velocity_signal), "frame[0]"],
        outputs=_OUTPUTS,
        states=states + tuple(f"v_line{j}_{i}" for j in range(d) for i in range(2)),
        params=_FRAME_PARAMS,
        p_values=p_values,
        x0=x0,
        dt=T,
    )


# ----------------------------------------------------------------------------- the law
def law_values(scenario):
    """``(params, x0)`` of :func:`law`: the gains, the start offsets, and a zero integral."""
    c = scenario.controller
    return (*c.k1, *c.k0, *scenario.law_start()), (0.0, 0.0)


def law(scenario) -> Definition:
    """``u = J_hat^-1 (dxsd - K1 e - K0 int e)``: ``xs, xsd, dxsd, jac -> u``."""
    t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 10), ca.SX.sym("p", 8)
    xs, xsd, dxsd, J = u[0:2], u[2:4], u[4:6], u[6:10]
    err = xs - xsd
    v = (dxsd - p[6:8]) - p[0:2] * (err - p[4:6]) - p[2:4] * x
    det = J[0] * J[3] - J[1] * J[2]
    # python-control first calls every output with zero inputs: a singular
    # estimate gives no command rather than NaN.
    det = ca.if_else(det != 0, det, ca.inf)
    cmd = ca.vertcat(J[3] * v[0] - J[1] * v[1], -J[2] * v[0] + J[0] * v[1]) / det
    p_values, x0 = law_values(scenario)
    inputs = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]"]
    return Definition(
        "controller",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=cmd,
        dx=err,
        inputs=inputs + [f"jac[{i}]" for i in range(4)],
        outputs=["u[0]", "u[1]"],
        states=("int_err_0", "int_err_1"),
        params=_LAW_PARAMS,
        p_values=p_values,
        x0=x0,
    )


def similarity(xi: complex) -> tuple[float, float, float, float]:
    """The Jacobian ``alpha R(theta)`` of ``xi = alpha exp(j theta)``, by rows.

    Parameters
    ----------
    xi : complex
        ``alpha exp(j theta)`` (px/m).

    Examples
    --------
    >>> similarity(-400 + 0j)
    (-400.0, -0.0, 0.0, -400.0)
    """
    xi = complex(xi)
    return (xi.real, -xi.imag, xi.imag, xi.real)


register_estimator(
    _ESTIMATOR,
    estimator,
    values,
    outputs=("xi", "jac"),
    frame=frame,
    frame_values=frame_values,
    params={
        "forgetting": Param(0.5, _fraction, "weight kept of a secant one second old"),
        "gain": Param(100.0, _positive, "initial gain P(0) / I, 1 / the prior's weight (1/s)"),
        "epsilon": Param(1e-4, _positive, "speed squared below which it slows ((m/s)^2)"),
        "initial": Param((), _initial, "starting J by rows (px/m); none: the prior's"),
    },
    summary="Broyden's secant estimate of the whole image Jacobian (jac), and xi from it",
)
register_law(
    _LAW,
    law,
    law_values,
    inputs=("xs", "xsd", "dxsd", "jac"),
    summary="eq. (12) on the estimated image Jacobian (reads jac)",
    gains={"k1": ("k1_0", "k1_1"), "k0": ("k0_0", "k0_1")},
    bumpless=True,
)
