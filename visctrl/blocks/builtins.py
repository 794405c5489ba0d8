"""The built-in laws and estimators of :mod:`visctrl.registry.entries`: their blocks and values.

Each law has ``NAME(scenario)``, the block, and ``NAME_values(scenario)``,
its ``(params, x0)``; each estimator the factory and ``NAME_values(spec,
z_ref)``.  Both call the same ``*_parameters`` and ``*_initial_state``
functions, so a block's layout is declared once.
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct
import numpy as np

from ..scenario.sections import IdentifierSpec
from ..scenario.spec import Scenario
from .controllers import (
    calibrated_pi_controller,
    nominal_pi_controller,
    pi_controller,
    pi_values,
    transpose_jacobian_controller,
    transpose_parameters,
)
from .estimators import (
    adaptive_initial_state,
    adaptive_parameters,
    gradient_estimator,
    least_squares_estimator,
    least_squares_initial_state,
    rls_estimator,
)
from .identifier import algebraic_identifier, identifier_initial_state, identifier_parameters

__all__ = [
    "algebraic_pi",
    "algebraic_pi_values",
    "calibrated_pi",
    "calibrated_pi_values",
    "nominal_pi",
    "nominal_pi_values",
    "transpose_jacobian",
    "transpose_jacobian_values",
    "algebraic_identifier",
    "algebraic_values",
    "gradient_estimator",
    "gradient_values",
    "rls_estimator",
    "rls_values",
    "least_squares_estimator",
    "least_squares_values",
]

Values = tuple[Sequence[float], Sequence[float]]


def algebraic_pi(scenario: Scenario) -> ct.InputOutputSystem:
    """The ``algebraic-pi`` law's block: the PI law (12) on the estimate of ``xi``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    return pi_controller(scenario.controller, start=scenario.law_start())


def algebraic_pi_values(scenario: Scenario) -> Values:
    """The ``algebraic-pi`` block's ``(params, x0)`` for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    return pi_values(scenario)


def calibrated_pi(scenario: Scenario) -> ct.InputOutputSystem:
    """The ``calibrated-pi`` law's block: the PI law (12) on the true ``xi``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    c = scenario.controller
    return calibrated_pi_controller(scenario.camera.xi, c, start=scenario.law_start())


def calibrated_pi_values(scenario: Scenario) -> Values:
    """The ``calibrated-pi`` block's ``(params, x0)`` for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    return pi_values(scenario, scenario.camera.xi)


def nominal_pi(scenario: Scenario) -> ct.InputOutputSystem:
    """The ``nominal-pi`` law's block: the PI law (12) on the prior ``xi0`` for ever.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    c = scenario.controller
    return nominal_pi_controller(scenario.identifier.prior, c, start=scenario.law_start())


def nominal_pi_values(scenario: Scenario) -> Values:
    """The ``nominal-pi`` block's ``(params, x0)`` for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    return pi_values(scenario, scenario.identifier.prior)


def transpose_jacobian(scenario: Scenario) -> ct.InputOutputSystem:
    """The ``transpose-jacobian`` law's block: Kelly's regulator on the prior's angle.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    return transpose_jacobian_controller(
        scenario.identifier.prior, scenario.controller, scenario.arm, model=scenario.robot.model
    )


def transpose_jacobian_values(scenario: Scenario) -> Values:
    """The ``transpose-jacobian`` block's ``(params, x0)`` for ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The problem: its controller, camera, identifier prior and arm.
    """
    c, model = scenario.controller, scenario.robot.model
    return transpose_parameters(c, scenario.identifier.prior, model), np.zeros(0)


def algebraic_values(spec: IdentifierSpec, z_ref) -> Values:
    """The algebraic identifier's ``(params, x0)`` (the ``paper`` and ``double-integral`` forms).

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    return identifier_parameters(spec, z_ref), identifier_initial_state(spec)


def least_squares_values(spec: IdentifierSpec, z_ref) -> Values:
    """The ``least-squares`` estimator's ``(params, x0)``.

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    return identifier_parameters(spec, z_ref), least_squares_initial_state(spec)


def gradient_values(spec: IdentifierSpec, z_ref) -> Values:
    """The ``gradient`` estimator's ``(params, x0)``.

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    return adaptive_parameters(spec, z_ref), adaptive_initial_state(spec, rls=False)


def rls_values(spec: IdentifierSpec, z_ref) -> Values:
    """The ``rls`` estimator's ``(params, x0)``.

    Parameters
    ----------
    spec : IdentifierSpec
        The estimator's settings.
    z_ref : array_like
        Constant subtracted from ``xs`` inside the integrals (px; the loops
        use the first measurement).
    """
    return adaptive_parameters(spec, z_ref), adaptive_initial_state(spec, rls=True)
