"""The joint PD loop one step at a time, for a robot's own joint servo (``docs/realtime.md``).

:class:`JointPD` runs the joint PD block's one definition
(:func:`visctrl.joint_pd`, ``docs/design.md`` §1) discretised at the servo's
period (:func:`visctrl.discretise`): at each step it takes the joint angles and
velocities read then and the task-space command ``u`` held since the frame,
and returns the torques to hold until the next step.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..blocks.block import block_of
from ..blocks.controllers import joint_pd, joint_pd_initial_state
from ..errors import brief as _brief
from ..errors import user_stacklevel
from ..model.kinematics import SINGULARITY_TOL
from ..sampled.held import discretise
from ..scenario.checks import is_number
from ..scenario.sections import ArmSpec, RobotSpec
from .base import _Frames, _point, _rebuilt, _vector, period, remember, spec_of

__all__ = ["JointPD"]

_ROBOT = {f.name: f.default for f in dataclasses.fields(RobotSpec)}


class JointPD:
    """The resolved-rate joint PD loop, one servo step of ``dt`` at a time.

    ``dqd = J(q)^-1 u``, ``tau = Kp (qd - q) + Kv (dqd - dq)``, and the desired
    angles ``qd`` integrate ``dqd`` from the first ``q`` read (after
    construction or :meth:`reset`), where the robot is: the joint PD block
    (:func:`visctrl.joint_pd`) with its inputs held over each step
    (:func:`visctrl.discretise`), so ``qd[k+1] = qd[k] + dt dqd[k]``.  Each
    :meth:`update` is one call of its CasADi function on preallocated arrays.
    Run it at the joint servo's rate (a physics step), with ``u`` the image
    law's command held from frame to frame.

    Parameters
    ----------
    dt : float
        The servo's period (s).
    kp, kv : float or sequence of float
        The gains, one per joint or one for every joint (N m/rad, N m s/rad);
        default the scenario's (:class:`~visctrl.RobotSpec`).
    arm : ArmSpec, optional
        The arm, whose geometry gives ``J``; default the paper's.

    Examples
    --------
    >>> pd = JointPD(0.001)
    >>> tau = pd.update((2.0, -1.5), (0.0, 0.0), 0.01 + 0j)  # q, dq, u
    >>> tau.shape, bool(abs(pd.dqd).max() > 0)
    ((2,), True)
    >>> bool(np.allclose(pd.qd, np.array([2.0, -1.5]) + 0.001 * pd.dqd))  # qd moves by dt dqd
    True
    >>> pd.reset()
    >>> pd.update((0.5, 1.2), (0.0, 0.0), 0j)  # at rest where it is read: no pull
    array([0., 0.])
    """

    @remember
    def __init__(
        self,
        dt: float,
        kp=_ROBOT["kp"],
        kv=_ROBOT["kv"],
        arm: ArmSpec | None = None,
    ):
        self.dt = period(dt)
        if arm is None:
            arm = ArmSpec()
        if not isinstance(arm, ArmSpec):
            raise TypeError(f"arm: expected a visctrl.ArmSpec, got {_brief(arm)}")
        n = arm.n
        gains = {
            name: tuple(_vector(name, (v,) * n if is_number(v) else v, n).tolist())
            for name, v in (("kp", kp), ("kv", kv))
        }
        robot = spec_of(lambda: RobotSpec(model="dynamic", **gains))
        block = discretise(block_of(joint_pd(robot, arm)), self.dt)
        self.n = n
        self.arm = arm
        self._block = block
        self._frames = _Frames(block, block.p_values, joint_pd_initial_state(arm))
        # No torque before the first step (the block's output at zero inputs
        # would be the PD's pull from q = 0 to q0).
        self._frames.y0[:] = 0.0
        self._frames.reset()
        self._inputs = np.asarray(self._frames.u)  # a view: what the function reads
        # qd starts where the robot is first read, not at the arm's nominal q0,
        # which a real robot need not be at: that would be a pull towards it.
        self._started = False
        self._told = False  # of a singular configuration

    def reset(self) -> None:
        """Back to the state at construction: ``qd`` from the next ``q`` read."""
        self._frames.reset()
        self._started = self._told = False

    def update(self, q, dq, u) -> np.ndarray:
        """Take the joints read at this step and the command; return the torques.

        Parameters
        ----------
        q, dq : sequence of float
            Joint angles (rad) and velocities (rad/s), one per joint.
        u : complex or pair of float
            The task-space velocity command (m/s), held since the frame.

        Returns
        -------
        numpy.ndarray
            ``tau`` (N m), one per joint, to hold until the next step.

        Raises
        ------
        TypeError, ValueError
            Naming the argument that is not ``n`` finite numbers or a point.
        """
        f, n = self._frames, self.n
        qa, dqa = _joints("q", q, n), _joints("dq", dq, n)
        if not (np.isfinite(qa).all() and np.isfinite(dqa).all()):
            _vector("q", q, n)
            _vector("dq", dq, n)
        z = u if u.__class__ is complex else _point("u", u)
        if not (z.real - z.real == 0.0 and z.imag - z.imag == 0.0):
            _point("u", u)
        x = self._inputs
        x[:n] = qa
        x[n : 2 * n] = dqa
        x[2 * n] = z.real
        x[2 * n + 1] = z.imag
        k = f.k
        if not self._started:
            np.asarray(f.x[k])[:n] = qa
            self._started = True
        f.triggers[k]()
        f.k = 1 - k
        y = f.y
        # J^-1 u is set to zero where J is singular (a run stops there): a
        # command that moves nothing is told, once until reset.
        if y[n] == 0.0 and y[n + 1] == 0.0 and (z.real or z.imag) and not self._told:
            self._told = True
            warnings.warn(
                f"q: ({', '.join(f'{v:g}' for v in qa)}) is a singular configuration "
                f"(scale-free manipulability at most {SINGULARITY_TOL:g}): the desired joint "
                f"velocity J^-1 u is held at zero there, and a simulated run stops",
                RuntimeWarning,
                stacklevel=user_stacklevel(),
            )
        return np.array(y[:n])

    @property
    def tau(self) -> np.ndarray:
        """The last torques (N m); zero before the first step."""
        return np.array(self._frames.y[: self.n])

    @property
    def dqd(self) -> np.ndarray:
        """The last desired joint velocities ``J(q)^-1 u`` (rad/s); zero before the first step."""
        return np.array(self._frames.y[self.n : 2 * self.n])

    @property
    def qd(self) -> np.ndarray:
        """The desired joint angles for the next step (rad); before the first, the arm's ``q0``."""
        f = self._frames
        return np.array(f.x[f.k][: self.n])

    def __reduce__(self):
        f = self._frames
        kept = {"started": self._started, "told": self._told}
        state = {"x": np.array(f.x[f.k]), "p": np.array(f.p), "y": np.array(f.y), "kept": kept}
        args, kwargs = self._given
        return (_rebuilt, (type(self), args, kwargs, state))

    def _restore(self, kept: dict) -> None:
        self._started, self._told = kept["started"], kept["told"]

    def __repr__(self) -> str:
        return f"<JointPD of {self.n} joints, dt = {self.dt:g} s>"


def _joints(name: str, value, n: int) -> np.ndarray:
    # An array of n floats (the usual case) as it is; anything else checked.
    if value.__class__ is np.ndarray and value.dtype == np.float64 and value.shape == (n,):
        return value
    return _vector(name, value, n)
