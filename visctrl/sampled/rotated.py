"""RK4 sub-steps whose later stages rotate the first stage's sines and cosines.

An arm's ODE takes the sine and cosine of each joint angle at each of RK4's
four stages.  A later stage's angle is the sub-step's start ``q`` plus a
small increment ``d`` (the stage's ``c h k``: its fraction of the sub-step
times the rate of the stage before; the state's change, before it is rounded
into ``q + d``), so

    sin(q + d) = S + (C sin d + S (cos d - 1)),
    cos(q + d) = C + (C (cos d - 1) - S sin d),

with ``S, C`` the start's, and short series of ``sin d`` and ``cos d - 1``
that are exact to rounding while ``|d| <= DELTA_MAX``.  That takes three
quarters of the calls into libm's trigonometry out of a sub-step: in C, where
a call costs as much as dozens of multiplications, a stiff frame map is faster
(``benchmarks/bench_sampled_compiled.py``); in CasADi's virtual machine, where
each operation is one instruction, the series cost more than the calls they
replace.  So the compiled back end's own loops take these sub-steps
(:func:`rotated_stages`, which ``visctrl.run.batch.compiled_for`` sets while
it builds a loop it compiles), and every other loop takes the plain ones.

A frame in which some stage's ``|d|`` exceeds ``DELTA_MAX`` is taken again
with the plain sub-steps, so that no result rests on a series outside its
range; such a frame costs both.  So only sub-steps of at most
``DELTA_MAX / MAX_RATE`` (78 us: a stiff arm's, 45 us at 60 Hz on 1 kg links)
are rotated, where a frame is taken again only if a joint turns faster than
``MAX_RATE``; longer sub-steps, whose frames cost little in C, stay plain.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator

import casadi as ca

__all__ = ["DELTA_MAX", "MAX_RATE", "rotated_stages"]

#: The largest stage increment (rad) the series take: there the first term
#: they leave out is below half a unit in the last place of the terms kept
#: (``d^6 / 5040`` of ``sin d``'s, ``d^6 / 20160`` of ``cos d - 1``'s).
DELTA_MAX = 2.0**-7

#: The joint rate (rad/s, 16 turns a second) below which a rotated frame is
#: never taken again: the sub-steps rotated are those no longer than
#: ``DELTA_MAX / MAX_RATE``.
MAX_RATE = 100.0

_ROTATED = contextvars.ContextVar("visctrl_rotated_stages", default=False)


@contextlib.contextmanager
def rotated_stages() -> Iterator[None]:
    """Within: sampled blocks built take RK4 sub-steps with rotated stages.

    For loops that are compiled to C; see the module's description.

    Examples
    --------
    >>> with rotated_stages():
    ...     active()
    True
    >>> active()
    False
    """
    token = _ROTATED.set(True)
    try:
        yield
    finally:
        _ROTATED.reset(token)


def active() -> bool:
    """Whether sampled blocks built now take rotated stages."""
    return _ROTATED.get()


def direct_angles(ode: ca.Function, arg: int) -> list[int]:
    """Entries of input ``arg`` whose sine or cosine ``ode`` takes directly.

    Parameters
    ----------
    ode : casadi.Function
        An SX function.
    arg : int
        The input whose entries are looked for (the state).
    """
    source: dict[int, int] = {}  # work slot -> entry of input ``arg`` it holds
    angles = set()
    for k in range(ode.n_instructions()):
        op, ins, out = ode.instruction_id(k), ode.instruction_input(k), ode.instruction_output(k)
        if op == ca.OP_OUTPUT:
            continue
        if op in (ca.OP_SIN, ca.OP_COS) and ins[0] in source:
            angles.add(source[ins[0]])
        source.pop(out[0], None)
        if op == ca.OP_INPUT and ins[0] == arg:
            source[out[0]] = ins[1]
    return sorted(angles)


def rotated_ode(ode: ca.Function, arg: int, angles: list[int], S: ca.SX, C: ca.SX) -> list | None:
    """``ode``'s algorithm on fresh symbols, the sine and cosine of ``angles`` read from ``S, C``.

    Returns the inputs (symbols shaped as ``ode``'s) and outputs, or ``None``
    where ``ode`` holds an operation this does not replay (a call) or an
    input or output that is not dense.

    Parameters
    ----------
    ode : casadi.Function
        An SX function.
    arg : int
        The input whose entries ``angles`` are.
    angles : list of int
        Entries of input ``arg``, as :func:`direct_angles` gives them.
    S, C : casadi.SX
        Their sines and cosines, a column of ``len(angles)`` each.
    """
    dense = [ode.sparsity_in(i) for i in range(ode.n_in())]
    dense += [ode.sparsity_out(i) for i in range(ode.n_out())]
    if not all(sp.is_dense() for sp in dense):
        return None
    ins_sym = [ca.SX.sym(f"i{i}", ode.sparsity_in(i)) for i in range(ode.n_in())]
    flat = [ca.vertsplit(ca.vec(s)) if s.numel() else [] for s in ins_sym]
    outs = [[ca.SX(0)] * ode.nnz_out(i) for i in range(ode.n_out())]
    where = {a: j for j, a in enumerate(angles)}
    work: dict[int, ca.SX] = {}
    source: dict[int, int] = {}
    for k in range(ode.n_instructions()):
        op, ins, out = ode.instruction_id(k), ode.instruction_input(k), ode.instruction_output(k)
        if op == ca.OP_OUTPUT:
            outs[out[0]][out[1]] = work[ins[0]]
            continue
        if op == ca.OP_INPUT:
            value = flat[ins[0]][ins[1]]
        elif op == ca.OP_CONST:
            value = ca.SX(ode.instruction_constant(k))
        elif op in (ca.OP_SIN, ca.OP_COS) and source.get(ins[0]) in where:
            j = where[source[ins[0]]]
            value = S[j] if op == ca.OP_SIN else C[j]
        elif op != ca.OP_CALL and len(ins) == 1:
            value = ca.SX.unary(op, work[ins[0]])
        elif op != ca.OP_CALL and len(ins) == 2:
            value = ca.SX.binary(op, work[ins[0]], work[ins[1]])
        else:
            return None
        source.pop(out[0], None)
        if op == ca.OP_INPUT and ins[0] == arg:
            source[out[0]] = ins[1]
        work[out[0]] = value
    shaped = [
        ca.reshape(ca.vertcat(*o), ode.sparsity_out(i).shape) if o else ca.SX(ode.sparsity_out(i))
        for i, o in enumerate(outs)
    ]
    return [ins_sym, shaped]


def rk4(rate, x: ca.SX, h: float) -> ca.SX:
    """One classical RK4 step of ``h`` from ``x``: the arithmetic of CasADi's RK4 ``integrator``.

    Parameters
    ----------
    rate : callable
        ``rate(c, x)``: the ODE at ``c`` (s) into the step (0 at its first
        stage) and the stage's state ``x``.
    x : casadi.SX
        The state at the step's start.
    h : float
        The step (s).
    """
    k = [rate(0, x)]
    for c in (h / 2, h / 2, h):
        k.append(rate(c, x + c * k[-1]))
    return x + (h / 6) * (k[0] + 2 * k[1] + 2 * k[2] + k[3])


def rotate(S: ca.SX, C: ca.SX, d: ca.SX) -> tuple[ca.SX, ca.SX]:
    """``sin, cos`` of ``q + d`` from ``S, C = sin q, cos q``, exact to rounding for small ``d``.

    ``|d| <= DELTA_MAX``: see the module's description.

    Parameters
    ----------
    S, C : casadi.SX
        ``sin q`` and ``cos q``.
    d : casadi.SX
        The increment of ``q`` (rad).
    """
    d2 = d * d
    # Multiplied by the coefficients, not divided: a division is on the
    # stage's critical path in C, and the coefficients' rounding is far below
    # that of the terms.
    s = d * (1 - d2 * (1 / 6) * (1 - d2 * (1 / 20)))
    cm1 = d2 * -0.5 * (1 - d2 * (1 / 12) * (1 - d2 * (1 / 30)))
    return S + (C * s + S * cm1), C + (C * cm1 - S * s)


def rotated_substep(name: str, ode: ca.Function, nx: int, h: float) -> ca.Function | None:
    """A classical RK4 sub-step of ``ode`` with rotated stages, or ``None`` where none apply.

    ``(z, held) -> z``: ``z`` the state, the sub-step's index and, last, the
    largest stage increment of an angle so far; the time is the index times
    ``h``.  ``None`` where ``h`` is longer than ``DELTA_MAX / MAX_RATE``,
    where ``ode`` takes no angle's trigonometry, or where it holds an
    operation :func:`rotated_ode` does not replay.

    Parameters
    ----------
    name : str
        The block's name, for the functions' names.
    ode : casadi.Function
        ``(tau, x, held) -> dx``, an SX function: the time within the frame,
        the state and what is held over the frame.
    nx : int
        The state's size.
    h : float
        The sub-step (s).
    """
    if h * MAX_RATE > DELTA_MAX:
        return None
    angles = direct_angles(ode, 1)
    if not angles:
        return None
    S, C = ca.SX.sym("S", len(angles)), ca.SX.sym("C", len(angles))
    replayed = rotated_ode(ode, 1, angles, S, C)
    if replayed is None:
        return None
    (tau_r, x_r, held_r), (rate,) = replayed
    odet = ca.Function(f"{name}_ode_rotated", [tau_r, x_r, held_r, S, C], [rate])
    tau, xv, j, m = ca.SX.sym("tau"), ca.SX.sym("xv", nx), ca.SX.sym("j"), ca.SX.sym("m")
    held = ca.SX.sym("held", ode.sparsity_in(2))
    q = ca.vertcat(*[xv[a] for a in angles])
    S1, C1 = ca.sin(q), ca.cos(q)
    worst = [m]

    def rate(c, xs):
        if not c:
            return odet(tau, xs, held, S1, C1)
        d = ca.vertcat(*[xs[a] for a in angles]) - q
        worst.append(ca.fmax(worst[-1], ca.mmax(ca.fabs(d))))
        return odet(tau + c, xs, held, *rotate(S1, C1, d))

    xn = rk4(rate, xv, h)
    out = ca.substitute(ca.vertcat(xn, j + 1, worst[-1]), tau, j * h)
    return ca.Function(f"{name}_substep_rotated", [ca.vertcat(xv, j, m), held], [out])
