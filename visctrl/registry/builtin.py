"""The built-in laws and estimators, registered by reference (nothing heavy is imported).

Their functions live in :mod:`visctrl.blocks.builtins` and, for the windowed
estimators' per-frame form, :mod:`visctrl.sampled.identifier`; the registry
imports them when one is first called.
"""

from __future__ import annotations

from .entries import register_estimator, register_law

__all__: list[str] = []

_BLOCKS = "visctrl.blocks.builtins:"
_FRAMES = "visctrl.sampled.identifier:"
_PI_INPUTS = ("xs", "xsd", "dxsd")
#: Eq. (12)'s gains, ``controller.k1`` and ``controller.k0``, a pair each.
_PI_GAINS = {"k1": ("k1_0", "k1_1"), "k0": ("k0_0", "k0_1")}

register_law(
    "algebraic-pi",
    _BLOCKS + "algebraic_pi",
    _BLOCKS + "algebraic_pi_values",
    inputs=_PI_INPUTS + ("xi",),
    summary="eq. (12) on the estimate of xi",
    gains=_PI_GAINS,
    bumpless=True,
)
register_law(
    "calibrated-pi",
    _BLOCKS + "calibrated_pi",
    _BLOCKS + "calibrated_pi_values",
    inputs=_PI_INPUTS,
    summary="eq. (12) on the true xi (a reference)",
    gains=_PI_GAINS,
    bumpless=True,
)
register_law(
    "nominal-pi",
    _BLOCKS + "nominal_pi",
    _BLOCKS + "nominal_pi_values",
    inputs=_PI_INPUTS,
    summary="eq. (12) on the prior xi0 for ever",
    gains=_PI_GAINS,
    bumpless=True,
)
register_law(
    "transpose-jacobian",
    _BLOCKS + "transpose_jacobian",
    _BLOCKS + "transpose_jacobian_values",
    inputs={"kinematic": ("xs", "xsd", "q"), "dynamic": ("xs", "xsd", "q", "dq")},
    joint_space=True,
    summary="Kelly's fixed-camera regulator on the prior's angle",
    # None declared: its gains differ by model, and the dynamic law's Kv has
    # one a joint, which labels fixed at registration cannot name.
    gains={},
)

# The windowed estimators' per-frame form is the exact discrete identifier.
_WINDOWED = dict(
    windowed=True,
    frame=_FRAMES + "sampled_identifier",
    frame_values=_FRAMES + "sampled_identifier_values",
)
register_estimator(
    "paper",
    _BLOCKS + "algebraic_identifier",
    _BLOCKS + "algebraic_values",
    exact=True,
    summary="the paper's algebraic identifier",
    **_WINDOWED,
)
register_estimator(
    "double-integral",
    _BLOCKS + "algebraic_identifier",
    _BLOCKS + "algebraic_values",
    exact=True,
    summary="the algebraic identifier, measurement under integrals only",
    **_WINDOWED,
)
register_estimator(
    "gradient",
    _BLOCKS + "gradient_estimator",
    _BLOCKS + "gradient_values",
    summary="normalized gradient on swapping filters",
)
register_estimator(
    "rls",
    _BLOCKS + "rls_estimator",
    _BLOCKS + "rls_values",
    summary="recursive least squares with forgetting on swapping filters",
)
register_estimator(
    "least-squares",
    _BLOCKS + "least_squares_estimator",
    _BLOCKS + "least_squares_values",
    exact=True,
    summary="least squares of z on the integrated velocity",
    **_WINDOWED,
)
