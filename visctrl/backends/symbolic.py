"""A loop of visctrl blocks as one symbolic CasADi function, signal by signal.

:class:`Fusion` reads an interconnected system's connection maps, orders the
blocks' output signals by feed-through (single signals, not whole blocks: the
kinematic arm's ``q`` does not depend on its input, its ``vel`` does), and
substitutes them into each other.  The result is the loop's right-hand side,
outputs and checks as CasADi functions of ``(t, ts, x, w, p)``: time, the
switching clock, the loop's state, its external inputs and the blocks'
parameters.  :func:`visctrl.fuse` (one python-control system) and
:func:`visctrl.compile` (fixed-step integration) are both built on it.
"""

from __future__ import annotations

import casadi as ca
import control as ct
import numpy as np

from ..blocks.adapter import connection_maps, loop_params
from ..blocks.block import Block
from ..errors import AlgebraicLoopError

__all__ = ["Fusion", "AlgebraicLoopError", "loop_blocks"]


def largest_rate(J) -> np.ndarray:
    """The largest ``|eigenvalue|`` of each Jacobian in ``J`` (``... x n x n``).

    ``|v|`` in the identifiers' scale integrals has no derivative at ``v = 0``;
    those states feed nothing back, so their (non-finite) entries do not set
    a mode and count as zero.
    """
    J = np.array(J, dtype=float)
    J[~np.isfinite(J)] = 0.0
    return np.abs(np.linalg.eigvals(J)).max(axis=-1)


def _block_function(block: Block) -> ca.Function:
    """``(t, ts, x, u, p) -> (y, dx, c, s)``: a block's outputs, state map and checks at once.

    Its two functions, called on the block's own symbols, with their common
    subexpressions shared, so that a loop evaluating the block at one set of
    inputs builds what its outputs and its state have in common once.
    """
    a = [block.t, block.ts, block.x, block.u, block.p]
    y = block.output_function(*a)
    dx, chk, sgn = block.dynamics_function(*a)
    return ca.Function(f"{block.name}_all", a, ca.cse([y, dx, chk, sgn]))


def loop_blocks(loop: ct.InterconnectedSystem, what: str = "fused") -> list[Block]:
    """The :class:`Block` of every sub-system of ``loop``.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        A flat interconnect of visctrl blocks.
    what : str
        What is to be done with the loop, for the messages (``'fused'``, ``'compiled'``).

    Raises
    ------
    TypeError
        If ``loop`` is not an interconnect, or a sub-system is not a visctrl
        block (named in the message).
    """
    if not isinstance(loop, ct.InterconnectedSystem):
        raise TypeError(f"loop: expected an interconnected system, got {type(loop).__name__}")
    foreign = [s.name for s in loop.syslist if getattr(s, "visctrl_block", None) is None]
    nested = [s.name for s in loop.syslist if isinstance(s, ct.InterconnectedSystem)]
    if nested:
        raise TypeError(
            f"loop: sub-system(s) {', '.join(map(repr, nested))} of {loop.name!r} "
            f"are interconnects; only one flat interconnect of blocks can be {what}: "
            f"wire their systems into the loop itself"
        )
    if foreign:
        raise TypeError(
            f"loop: sub-system(s) {', '.join(map(repr, foreign))} of {loop.name!r} "
            f"are not visctrl blocks and cannot be {what}"
        )
    return [s.visctrl_block for s in loop.syslist]


def _input_dependence(block: Block) -> tuple[list[np.ndarray], np.ndarray]:
    """The block's inputs each of its outputs depends on, and those its state map and checks do."""
    ny, nu = block.y.numel(), block.u.numel()
    if not nu:
        return [np.zeros(0, dtype=int)] * ny, np.zeros(0, dtype=int)
    dense = np.array(ca.DM(ca.jacobian_sparsity(block.y, block.u), 1))
    rest = [block.dx] + [c.expr for c in block.checks]
    rest += [c.signed for c in block.checks if c.signed is not None]
    state = np.array(ca.DM(ca.jacobian_sparsity(ca.vertcat(*rest), block.u), 1))
    return [np.flatnonzero(row) for row in dense], np.flatnonzero(state.any(axis=0))


def _order_outputs(blocks, connect, out_off, in_off, dependence) -> list[int]:
    """Global output indices in feed-through order; raise on an algebraic loop."""
    n_out = out_off[-1]
    owner = np.repeat(np.arange(len(blocks)), np.diff(out_off))
    # needs[j]: global outputs that output j depends on through its block's inputs
    needs: list[list[int]] = []
    for b in range(len(blocks)):
        for inputs in dependence[b][0]:
            deps = []
            for k in inputs:
                deps.extend(np.flatnonzero(connect[in_off[b] + k]).tolist())
            needs.append(deps)
    state = np.zeros(n_out, dtype=int)  # 0 new, 1 on the stack, 2 done
    order: list[int] = []
    # Outputs that need no input first: a block whose outputs are formed later
    # then finds more of its inputs known, and is evaluated fewer times.
    for root in sorted(range(n_out), key=lambda j: bool(needs[j])):
        if state[root]:
            continue
        stack = [(root, iter(needs[root]))]
        state[root] = 1
        while stack:
            j, it = stack[-1]
            nxt = next(it, None)
            if nxt is None:
                stack.pop()
                state[j] = 2
                order.append(j)
            elif state[nxt] == 1:
                cycle = [s for s, _ in stack]
                cycle = cycle[cycle.index(nxt) :]
                names = sorted({blocks[owner[c]].name for c in cycle})
                sigs = [blocks[owner[c]].outputs[c - out_off[owner[c]]] for c in cycle]
                raise AlgebraicLoopError(
                    f"loop: algebraic loop through {', '.join(names)} "
                    f"(signals {' -> '.join(reversed(sigs))})"
                )
            elif state[nxt] == 0:
                state[nxt] = 1
                stack.append((nxt, iter(needs[nxt])))
    return order


class Fusion:
    """A loop of visctrl blocks as CasADi functions of ``(t, ts, x, w, p)``.

    ``w`` are the loop's external inputs (``loop.input_labels``), ``p`` the
    blocks' parameters side by side in ``syslist`` order.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        A flat interconnect of visctrl blocks, all on one time base.
    what : str
        What is to be done with the loop, for the messages (``'fused'``, ``'compiled'``).

    Attributes
    ----------
    name : str
        Name of the interconnected system.
    blocks : tuple of Block
        The blocks, in ``syslist`` order; ``block_names`` their system names.
    input_labels, output_labels, state_labels : tuple of str
        The loop's signals and states, as in the interconnect.
    param_labels : tuple of str
        The parameter of each entry of ``p`` (the blocks' names, which
        python-control's flat namespace shares between blocks that use one).
    x0, p0 : ndarray
        Initial state of the blocks, and the parameters of the loop's systems.
    dt : float or None
        The sampling period of a sampled loop (``rhs`` is then the next state).
    rhs, out, checks : casadi.Function
        ``(t, ts, x, w, p)`` to the state derivative, the loop outputs and the
        blocks' checks (each check's expression, which must stay positive,
        then its signed measure).
    jacobian : casadi.Function
        ``(t, ts, x, w, p)`` to the Jacobian of ``rhs`` in ``x`` (for implicit
        integrators and for the loop's fastest mode).
    block_inputs : casadi.Function
        ``(t, ts, x, w, p)`` to every block's input, stacked.
    switch_times : tuple of float
        Where any block switches law.
    """

    def __init__(self, loop: ct.InterconnectedSystem, what: str = "fused"):
        blocks = loop_blocks(loop, what)
        periods = {b.dt for b in blocks}
        if len(periods) > 1:
            kinds = ", ".join(
                f"{b.name} ({'continuous' if b.dt is None else f'every {b.dt:g} s'})"
                for b in blocks
            )
            raise ValueError(f"loop: {loop.name!r} mixes time bases: {kinds}")
        #: The loop's sampling period (s), or ``None`` for a continuous loop,
        #: whose ``rhs`` is then a derivative rather than the next state.
        self.dt = periods.pop() if periods else None
        self.name = loop.name
        self.blocks = tuple(blocks)
        self.block_names = tuple(s.name for s in loop.syslist)
        self.input_labels = tuple(loop.input_labels)
        self.output_labels = tuple(loop.output_labels)
        self.state_labels = tuple(loop.state_labels)
        self.param_labels = tuple(p for b in blocks for p in b.params)
        self.x0 = np.concatenate([b.x0 for b in blocks])
        # A system's current parameters: its own, or those python-control merged
        # into it from the loop (``interconnect(..., params=)``).
        self.p0 = np.concatenate(
            [
                b.param_vector(loop_params(loop, s))
                for b, s in zip(blocks, loop.syslist, strict=True)
            ]
        )
        self.switch_times = tuple(sorted({s for b in blocks for s in b.switch_times}))
        self._jacobians: dict[int, ca.Function] = {}
        self._build(loop, blocks)

    def _build(self, loop, blocks):
        x_off = np.cumsum([0] + [b.x.numel() for b in blocks])
        p_off = np.cumsum([0] + [b.p.numel() for b in blocks])
        out_off = np.cumsum([0] + [b.y.numel() for b in blocks])
        in_off = np.cumsum([0] + [b.u.numel() for b in blocks])
        C, Win, Wout = connection_maps(loop)
        dependence = [_input_dependence(b) for b in blocks]
        order = _order_outputs(blocks, C, out_off, in_off, dependence)
        owner = np.repeat(np.arange(len(blocks)), np.diff(out_off))

        t, ts = ca.SX.sym("t"), ca.SX.sym("ts")
        X = ca.SX.sym("x", int(x_off[-1]))
        W = ca.SX.sym("w", loop.ninputs)
        P = ca.SX.sym("p", int(p_off[-1]))
        Y: list = [None] * int(out_off[-1])
        sources = [
            [np.flatnonzero(C[in_off[b] + k]) for k in range(blk.u.numel())]
            for b, blk in enumerate(blocks)
        ]

        def block_input(b, known):
            vals = []
            for k, ready in enumerate(known):
                if not ready:
                    # Not yet known, so (by the ordering) not needed by the output
                    # being formed: zero stands in for it without changing it.
                    vals.append(0)
                    continue
                row = C[in_off[b] + k]
                value = sum((row[j] * Y[j] for j in sources[b][k]), ca.SX(0))
                ext = Win[in_off[b] + k]
                for i in np.flatnonzero(ext):
                    value = value + ext[i] * W[i]
                vals.append(value)
            return ca.vertcat(*vals) if vals else ca.SX(0, 1)

        # A block is evaluated (outputs, state map and checks together, so that
        # what they share is built once) with the inputs known when an output
        # of it is needed, and that evaluation serves every later output, and
        # its state, that needs no input it lacked: once for most blocks, twice
        # for one whose first outputs are needed before some of its inputs.
        evaluated: list[list[tuple]] = [[] for _ in blocks]
        functions: dict[int, ca.Function] = {}

        def evaluate(b, needs):
            for known, value in evaluated[b]:
                if all(known[k] for k in needs):
                    return value
            known = [all(Y[j] is not None for j in s) for s in sources[b]]
            if b not in functions:
                functions[b] = _block_function(blocks[b])
            xb, pb = X[x_off[b] : x_off[b + 1]], P[p_off[b] : p_off[b + 1]]
            evaluated[b].append((known, functions[b](t, ts, xb, block_input(b, known), pb)))
            return evaluated[b][-1][1]

        for j in order:
            b = owner[j]
            Y[j] = evaluate(b, dependence[b][0][j - out_off[b]])[0][j - out_off[b]]
        U, DX, CHK, SGN = [], [], [], []
        for b, blk in enumerate(blocks):
            _, dx, chk, sgn = evaluate(b, dependence[b][1])
            U.append(block_input(b, [True] * blk.u.numel()))
            DX.append(dx)
            CHK.append(chk)
            SGN.append(sgn)
        self.check_rows = [(b, i) for b, blk in enumerate(blocks) for i in range(len(blk.checks))]
        Yv, Uv = ca.vertcat(*Y), ca.vertcat(*U)
        out = ca.mtimes(ca.DM(Wout), ca.vertcat(Yv, Uv))
        sym, names = [t, ts, X, W, P], ["t", "ts", "x", "w", "p"]
        dxv = ca.vertcat(*DX)
        self.rhs = ca.Function("rhs", sym, [dxv], names, ["dx"])
        self.jacobian = ca.Function("rhs_jacobian", sym, [ca.jacobian(dxv, X)], names, ["J"])
        self.out = ca.Function("out", sym, [out], names, ["y"])
        self.checks = ca.Function(
            "checks", sym, [ca.vertcat(*CHK), ca.vertcat(*SGN)], names, ["c", "s"]
        )
        self.block_inputs = ca.Function("inputs", sym, [Uv], names, ["u"])
        self.x_off, self.in_off = x_off, in_off

    @property
    def nx(self) -> int:
        """Number of states."""
        return self.x0.size

    @property
    def nw(self) -> int:
        """Number of external inputs."""
        return len(self.input_labels)

    def fastest_rate(self, t: float = 0.0, x=None, w=None, p=None):
        """Largest ``|eigenvalue|`` of the Jacobian of ``rhs`` at ``(t, x)`` (1/s).

        The loop's fastest mode: an explicit fixed step ``h`` must keep
        ``h * rate`` inside the method's stability region.  With ``x`` and
        ``p`` given as columns of many runs (``nx x n``, ``np x n``), one rate
        per run, from one evaluation of the Jacobian for all of them.

        Parameters
        ----------
        t : float
            Time (s).
        x : array_like, optional
            The state (default: :attr:`x0`), or one column per run.
        w : array_like, optional
            The loop's inputs (default: zeros).
        p : array_like, optional
            The parameters (default: :attr:`p0`), or one column per run.
        """
        x = self.x0 if x is None else np.asarray(x, dtype=float)
        p = self.p0 if p is None else np.asarray(p, dtype=float)
        many = x.ndim == 2
        n = x.shape[1] if many else 1
        w = np.zeros((self.nw, n)) if w is None else np.asarray(w, dtype=float).reshape(-1, n)
        if self.nx == 0:
            return np.zeros(n) if many else 0.0
        fn = self._jacobians.get(n)
        if fn is None:
            fn = self._jacobians[n] = self.jacobian if n == 1 else self.jacobian.map(n)
        J = np.array(fn(t, t, x.reshape(self.nx, n), w, np.asarray(p).reshape(-1, n)))
        rates = largest_rate(J.reshape(self.nx, n, self.nx).transpose(1, 0, 2))
        return rates if many else float(rates[0])

    def check_message(self, row: int, t: float, x: np.ndarray, w, p) -> str:
        """The message of check ``row`` (of :attr:`check_rows`) at ``(t, x)``.

        Parameters
        ----------
        row : int
            The check, a row of :attr:`check_rows`.
        t : float
            Time (s).
        x : ndarray
            The loop's state.
        w, p : array_like
            The loop's inputs and parameters.
        """
        b, i = self.check_rows[row]
        u = np.array(self.block_inputs(t, t, x, w, p)).ravel()
        xb = x[self.x_off[b] : self.x_off[b + 1]]
        ub = u[self.in_off[b] : self.in_off[b + 1]]
        return self.blocks[b].checks[i].message(float(t), xb, ub)
