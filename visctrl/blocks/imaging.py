"""Fixed camera block: ``x_s = alpha R(theta) f(q) + beta`` (eq. 4)."""

from __future__ import annotations

import casadi as ca
import control as ct

from ..model.kinematics import forward_kinematics
from ..scenario.camera import CameraSpec
from ..scenario.checks import spec_arg
from ..scenario.sections import ArmSpec
from ..signals import labels
from .block import Block, symbols

__all__ = [
    "camera",
    "camera_parameters",
    "camera_parameter_names",
    "image_point",
    "complex_mul",
    "complex_mul_conj",
    "complex_div",
]


def complex_mul(a, b):
    """Product of two complex numbers stored as pairs ``(re, im)``.

    Parameters
    ----------
    a, b : casadi.SX
        Complex numbers as columns ``(re, im)``.
    """
    return ca.vertcat(a[0] * b[0] - a[1] * b[1], a[0] * b[1] + a[1] * b[0])


def complex_mul_conj(a, b):
    """``conj(a) * b`` of pairs.

    Parameters
    ----------
    a, b : casadi.SX
        Complex numbers as columns ``(re, im)``.
    """
    return ca.vertcat(a[0] * b[0] + a[1] * b[1], a[0] * b[1] - a[1] * b[0])


def complex_div(a, b, *, safe: bool = False):
    """Quotient ``a / b`` of pairs; with ``safe`` a zero divisor gives zero, not NaN.

    python-control evaluates every output once with zero inputs, so a division
    by an input must survive ``b = 0``.

    Parameters
    ----------
    a, b : casadi.SX
        Dividend and divisor as columns ``(re, im)``.
    safe : bool
        Give zero for a zero divisor (default: NaN, as the division does).
    """
    den = b[0] ** 2 + b[1] ** 2
    if safe:
        den = ca.if_else(den > 0, den, ca.inf)
    return complex_mul_conj(b, a) / den


def camera_parameter_names(spec: CameraSpec) -> tuple[str, ...]:
    """Names of :func:`camera_parameters`: ``xi``, ``beta``, then each jump's.

    Parameters
    ----------
    spec : CameraSpec
        The camera.
    """
    names = ["xi_re", "xi_im", "beta_0", "beta_1"]
    for i in range(len(spec.jump)):
        names += [f"jump{i}_{k}" for k in ("at", "xi_re", "xi_im", "beta_0", "beta_1")]
    return tuple(names)


def camera_parameters(spec: CameraSpec) -> tuple[float, ...]:
    """The camera block's runtime parameters: ``xi``, ``beta``, then each jump's.

    Parameters
    ----------
    spec : CameraSpec
        The camera.
    """
    out = []
    for k, (at, cam) in enumerate(spec.segments()):
        xi, beta = cam.xi, cam.beta_value
        out += ([at] if k else []) + [xi.real, xi.imag, beta.real, beta.imag]
    return tuple(out)


def image_point(p, q, lengths, clock):
    """``xi f(q) + beta`` with the camera parameters ``p`` of :func:`camera_parameters`.

    Each jump's values hold from its time on (``clock >= at``).

    Parameters
    ----------
    p : casadi.SX
        The camera's parameters, as :func:`camera_parameters` orders them.
    q : casadi.SX
        Joint angles (rad).
    lengths : sequence of float
        Link lengths (m).
    clock : casadi.SX
        The time the jumps are compared with (the switching clock ``ts``).
    """
    xi, beta = p[0:2], p[2:4]
    for j in range(4, p.numel() - 4, 5):
        after = clock >= p[j]
        xi = ca.if_else(after, p[j + 1 : j + 3], xi)
        beta = ca.if_else(after, p[j + 3 : j + 5], beta)
    return complex_mul(xi, forward_kinematics(q, lengths)) + beta


def camera(
    spec: CameraSpec | None = None,
    arm: ArmSpec | None = None,
    *,
    noise_input: bool = False,
    name: str = "camera",
) -> ct.NonlinearIOSystem:
    """Camera block ``q -> xs`` for the end point of ``arm``.

    The parameters ``xi = alpha exp(j theta)`` and ``beta`` are the block's
    runtime parameters (``xi_re, xi_im, beta_0, beta_1``), and for each
    ``[[camera.jump]]`` its time and the values from then on (``jump0_at``, ...).

    Parameters
    ----------
    spec : CameraSpec, optional
        Physical or direct camera parameters (default: the paper's camera).
    arm : ArmSpec, optional
        The arm whose end point is imaged (default: the paper's arm).
    noise_input : bool
        Add inputs ``noise[0..1]`` (px) to the measured point, for disturbances
        and pixel noise given as signals; the loop builders expose them as
        the loop's inputs.
    name : str
        System name.

    Examples
    --------
    >>> import numpy as np
    >>> cam = camera()
    >>> xs = cam.output(0, [], [2.0, -1.5])
    >>> xs.shape
    (2,)
    """
    spec = spec_arg(spec, CameraSpec, "spec")
    arm = spec_arg(arm, ArmSpec, "arm")
    n = arm.n
    names = camera_parameter_names(spec)
    t, ts, x, u, p = symbols(0, n + (2 if noise_input else 0), len(names))
    q = u[:n]
    # A jump switches the law: decided on the switching clock, like the others.
    xs = image_point(p, q, arm.link_lengths, ts)
    if noise_input:
        xs = xs + u[n:]
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=xs,
        inputs=labels("q", n) + (labels("noise", 2) if noise_input else []),
        outputs=labels("xs", 2),
        params=names,
        p_values=camera_parameters(spec),
        switch_times=[j.at for j in spec.jump],
    )
    return block.iosys()
