"""A block as CasADi expressions and names only: what a registry entry's factory may return.

A factory may return a python-control system made by visctrl (a
``visctrl.Block``'s system), or a :class:`Definition`: the same fields as a
:class:`visctrl.Block`, without python-control, which every back end turns
into its block.  A plugin that gives definitions registers without importing
python-control, so reading the registry (the command line's ``--help``, the
scenario's checks) stays quick.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = ["Definition"]


@dataclass(frozen=True, eq=False)
class Definition:
    """A block's CasADi definition: the keyword arguments of :class:`visctrl.Block`.

    Attributes
    ----------
    name : str
        System name (``identifier`` or ``controller`` for an entry's block).
    t, ts, x, u, p : casadi.SX
        Symbols of time, of the switching clock, of the state, the input and
        the parameters.
    y : casadi.SX
        The output.
    inputs, outputs : sequence of str
        Labels of ``u`` and ``y`` (``xs[0]``, ...; ``visctrl.signals``).
    dx : casadi.SX, optional
        State derivative, or for a sampled block (``dt``) the next state.
    states, params : sequence of str
        Labels of ``x`` and ``p``.
    p_values, x0 : sequence of float
        Parameter values and initial state.
    switch_times : sequence of float
        Times at which the expressions switch law.
    dt : float, optional
        A sampled block's period (s).
    """

    name: str
    t: Any
    ts: Any
    x: Any
    u: Any
    p: Any
    y: Any
    inputs: Sequence[str]
    outputs: Sequence[str]
    dx: Any = None
    states: Sequence[str] = ()
    params: Sequence[str] = ()
    p_values: Sequence[float] = ()
    x0: Sequence[float] = ()
    switch_times: Sequence[float] = ()
    dt: float | None = None

    def fields(self) -> dict[str, Any]:
        """The fields by name: ``Block(**definition.fields())`` is its block."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
