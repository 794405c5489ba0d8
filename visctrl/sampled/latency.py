"""Latency compensation: the law sees the point predicted for now, not the late frame.

A frame ``L`` frames late shows the point where it was at ``t_{k-L}``.  Over
those frames the end point has moved by ``w_k - w_{k-L}``, which the arm's
``vel`` (its mean velocity over each frame, ``docs/design.md`` §8) gives as
``T * (vel_k + ... + vel_{k-L+1})``; with the estimate ``xi_hat`` the point
now is predicted as ``xm + xi_hat (w_k - w_{k-L})`` (complex product).  With
``xi_hat = xi`` and no noise the prediction is the point itself, so the law's
error obeys the latency-free dynamics: no lag on a moving reference, and the
stability limit ``K1 T < 2`` of a law without latency.
"""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np

from ..blocks.block import Block, Check, block_transform
from ..blocks.imaging import complex_mul
from ..scenario.bounds import check_count
from ..signals import labels

__all__ = ["compensated"]

#: The parameters of a law that divides by a fixed xi (``calibrated-pi``, ``nominal-pi``).
_LAW_XI = ("law_xi_re", "law_xi_im")


@block_transform
def compensated(
    block: Block | ct.InputOutputSystem, latency_frames: int
) -> Block | ct.InputOutputSystem:
    """A per-frame law that predicts the current point from a frame ``latency_frames`` late.

    The law's ``xm`` becomes ``xm + xi * T (vel_k + ... + vel_{k-L+1})``, with
    the ``xi`` the law divides by: its input ``xi`` (the estimate), or its
    fixed one (the calibrated law's true ``xi``, the nominal law's prior),
    or else a new input ``xi`` (the identifier's estimate, px/m).  The block
    gets the input ``vel`` (the end point's mean velocity over the last
    frame, m/s) before its ``frame[0]``, and the states ``vel_line_*``: the
    ``L - 1`` velocities before.
    A lost frame is held as before (the prediction is of the frame that
    arrived).

    Parameters
    ----------
    block : Block or BlockSystem
        A sampled law (``dt`` set) that reads the measured point ``xm``, or
        its python-control system.
    latency_frames : int
        Frames between a frame's exposure and its arrival (``L``); 0 returns
        ``block`` itself.

    Returns
    -------
    Block or BlockSystem
        The law with its prediction, of the same name and period: a system
        for a system (its parameters kept), a block for a block.

    Raises
    ------
    TypeError
        For a ``block`` that is neither.
    ValueError
        For a block that is not sampled, does not read ``xm``, or already
        reads ``vel``; or a negative ``latency_frames``, or one above
        ``limits().max_latency_frames`` (a camera's own bound).

    Examples
    --------
    >>> import visctrl
    >>> from visctrl.sampled.held import held_options
    >>> law = visctrl.discretise(visctrl.pi_controller(), 0.01, **held_options(0.01))
    >>> late = compensated(law, 2)
    >>> late.input_labels[-3:], late.state_labels[-2:]
    (['vel[0]', 'vel[1]', 'frame[0]'], ['vel_line_0_0', 'vel_line_0_1'])
    """
    if isinstance(latency_frames, bool) or not isinstance(latency_frames, (int, np.integer)):
        raise TypeError(
            f"latency_frames: expected a whole number of frames, got {latency_frames!r}"
        )
    if latency_frames < 0:
        raise ValueError(f"latency_frames: expected a number of frames >= 0, got {latency_frames}")
    check_count("latency_frames", int(latency_frames), "max_latency_frames", "frames")
    if block.dt is None:
        raise ValueError(f"block {block.name!r}: not sampled (no frame period to predict over)")
    inputs = list(block.inputs)
    missing = [s for s in labels("xm", 2) if s not in inputs]
    if missing:
        raise ValueError(f"block {block.name!r}: does not read {missing[0]}, nothing to predict")
    if "vel[0]" in inputs:
        raise ValueError(f"block {block.name!r}: reads vel already")
    if latency_frames == 0:
        return block
    L, T = int(latency_frames), block.dt
    vel = ca.SX.sym("vel", 2)
    added, new = labels("vel", 2), [vel]
    if "xi[0]" in inputs:
        xi = ca.vertcat(*[block.u[inputs.index(s)] for s in labels("xi", 2)])
    elif all(s in block.params for s in _LAW_XI):
        # The calibrated law's true xi, the nominal law's prior: the one it divides by.
        xi = ca.vertcat(*[block.p[block.params.index(s)] for s in _LAW_XI])
    else:
        xi = ca.SX.sym("xi", 2)
        added, new = added + labels("xi", 2), new + [xi]
    # Before the frame flag, which a per-frame block's inputs end with.
    at = len(inputs) - 1 if inputs[-1] == "frame[0]" else len(inputs)
    u = block.u
    u_new = ca.vertcat(u[:at], *new, u[at:]) if at < len(inputs) else ca.vertcat(u, *new)
    inputs_new = tuple(inputs[:at]) + tuple(added) + tuple(inputs[at:])
    # The velocities of the L - 1 frames before this one, newest first.
    line = ca.SX.sym("vel_line", 2 * (L - 1))
    moved = vel
    for j in range(L - 1):
        moved = moved + line[2 * j : 2 * j + 2]
    xm = ca.vertcat(*[block.u[inputs.index(s)] for s in labels("xm", 2)])
    now = xm + complex_mul(xi, T * moved)

    def predicted(e):
        return None if e is None else ca.substitute(e, xm, now)

    shifted = ca.vertcat(vel, line[0 : 2 * (L - 2)]) if L > 1 else ca.SX(0, 1)
    dx = block.dx if block.dx is not None else ca.SX(0, 1)
    states = tuple(block.states) + tuple(f"vel_line_{j}_{c}" for j in range(L - 1) for c in (0, 1))
    return Block(
        block.name,
        t=block.t,
        ts=block.ts,
        x=ca.vertcat(block.x, line),
        u=u_new,
        p=block.p,
        y=predicted(block.y),
        dx=ca.vertcat(predicted(dx), shifted) if states else None,
        inputs=inputs_new,
        outputs=block.outputs,
        states=states,
        params=block.params,
        p_values=block.p_values,
        x0=np.concatenate([block.x0, np.zeros(line.numel())]),
        checks=[Check(predicted(c.expr), c.message, predicted(c.signed)) for c in block.checks],
        dt=T,
    )
