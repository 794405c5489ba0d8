"""Reference generator block: desired screen trajectory ``xsd`` and its derivative ``dxsd``."""

from __future__ import annotations

import casadi as ca
import control as ct

from ..model.kinematics import kinematics_functions
from ..model.shapes import blended_point, path_point
from ..scenario.camera import CameraSpec
from ..scenario.checks import spec_arg
from ..scenario.sections import ArmSpec, ReferenceSpec
from ..signals import labels
from .block import Block, symbols
from .imaging import complex_mul

__all__ = ["reference", "reference_parameters", "REFERENCE_PARAMS"]

#: Runtime parameters of the reference block: path centre, radius, rate, the
#: imaging ``xsd = xi p + beta`` of a task-frame path, and the start and time
#: of the blend into the path (``reference.blend``).  Prefixed, because
#: python-control merges a loop's parameters into one namespace and the
#: camera's own ``xi_re`` ... may differ (a screen-frame path is not imaged).
REFERENCE_PARAMS = (
    "ref_center_0",
    "ref_center_1",
    "ref_radius",
    "ref_omega",
    "ref_xi_re",
    "ref_xi_im",
    "ref_beta_0",
    "ref_beta_1",
    "ref_start_0",
    "ref_start_1",
    "ref_blend",
)


def reference_parameters(
    spec: ReferenceSpec, camera: CameraSpec, arm: ArmSpec | None = None
) -> tuple[float, ...]:
    """Runtime parameters of the reference block (:data:`REFERENCE_PARAMS`).

    Parameters
    ----------
    spec : ReferenceSpec
        The reference.
    camera : CameraSpec
        The camera that images a robot-frame reference into the screen.
    arm : ArmSpec, optional
        The arm whose start ``q0`` a blended reference starts from (default:
        the paper's arm).
    """
    arm = spec_arg(arm, ArmSpec, "arm")
    start = kinematics_functions(arm.link_lengths).position(arm.q0)
    if spec.frame == "task":
        xi, beta = camera.xi, camera.beta_value
    else:
        xi, beta = 1.0 + 0j, 0j
        # A screen-frame path joins from the start as the true camera sees it.
        z = camera.xi * complex(*start) + camera.beta_value
        start = (z.real, z.imag)
    return (
        *spec.center,
        spec.radius,
        spec.omega,
        xi.real,
        xi.imag,
        beta.real,
        beta.imag,
        *map(float, start),
        spec.blend,
    )


def reference(
    spec: ReferenceSpec | None = None,
    camera: CameraSpec | None = None,
    *,
    arm: ArmSpec | None = None,
    name: str = "reference",
) -> ct.NonlinearIOSystem:
    """Reference generator with outputs ``xsd[0..1]`` (px) and ``dxsd[0..1]`` (px/s).

    A path given in the task frame (metres, robot frame) is imaged by the true
    camera, ``xsd = xi p(t) + beta``; one given in the screen frame is used as
    it is.  With ``spec.blend > 0`` the path is joined from the arm's start
    over the first ``blend`` seconds (:class:`visctrl.ReferenceSpec`).
    ``dxsd`` is CasADi's derivative of ``xsd`` in time.

    Parameters
    ----------
    spec : ReferenceSpec, optional
        Shape, frame, centre, radius and period (default: the paper's circle).
    camera : CameraSpec, optional
        True camera that images a task-frame path (default: the paper's camera).
    arm : ArmSpec, optional
        The arm whose start a blended path joins from (default: the paper's
        arm); the parameters ``ref_start_0``, ``ref_start_1`` carry it.
    name : str
        System name.

    Examples
    --------
    >>> ref = reference()
    >>> ref.output_labels
    ['xsd[0]', 'xsd[1]', 'dxsd[0]', 'dxsd[1]']
    """
    spec = spec_arg(spec, ReferenceSpec, "spec")
    camera = spec_arg(camera, CameraSpec, "camera")
    t, ts, x, u, p = symbols(0, 0, len(REFERENCE_PARAMS))
    center, radius, omega, xi, beta = p[0:2], p[2], p[3], p[4:6], p[6:8]
    start, blend = p[8:10], p[10]
    point = path_point(spec.shape, t, center, radius, omega)
    path = ca.vertcat(*blended_point(point, start, t, blend))
    xsd = complex_mul(xi, path) + beta
    dxsd = ca.jacobian(xsd, t)
    block = Block(
        name,
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=ca.vertcat(xsd, dxsd),
        inputs=(),
        outputs=labels("xsd", 2) + labels("dxsd", 2),
        params=REFERENCE_PARAMS,
        p_values=reference_parameters(spec, camera, arm),
    )
    return block.iosys()
