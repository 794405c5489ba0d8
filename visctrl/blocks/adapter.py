"""Every use of a python-control internal, in one place.

visctrl's blocks and loops are ordinary python-control systems, but a few
things they need have no public python-control API:

- evaluating a system fast, with its parameters handed over once per run
  rather than with every call: the private hooks ``_update_params``,
  ``_rhs`` and ``_out`` that ``input_output_response`` and
  :class:`control.InterconnectedSystem` call (:class:`HookedSystem`,
  :class:`HookedInterconnect`);
- telling the parameters an interconnect hands down to its systems from a
  call's own (:func:`parameter_update_call`,
  :func:`outermost_parameter_update`);
- every system of a loop evaluated at one instant on the loop's settled
  static signals, where a value may be NaN (:func:`settle_static`).

The connection matrices (:func:`connection_maps`) and the parameters a
system of a loop runs with (:func:`loop_params`) are read here too: the
first are documented attributes of :class:`control.InterconnectedSystem`,
the second follows the merge order of its private ``_update_params``.
Each function says what it relies on, checked on python-control 0.10.2;
``tests/test_adapter.py`` has one test per assumption, so a release that
changes one fails the test named after it.
"""

from __future__ import annotations

import dataclasses
import sys
import types
from collections.abc import Callable, Mapping
from typing import NamedTuple

import control as ct
import numpy as np

from ..errors import SimulationError

__all__: list[str] = []

#: The code of python-control's ``InterconnectedSystem._update_params``: a
#: frame running it is an interconnect handing its systems their parameters.
_INTERCONNECT_UPDATE = ct.InterconnectedSystem._update_params.__code__

#: The private evaluation hooks python-control calls, and the methods of a
#: :class:`HookedSystem` subclass that serve them.
_HOOKS = (("_rhs", "_dynamics_now"), ("_out", "_output_now"))


def is_parameter_update(frame: types.FrameType | None) -> bool:
    """Whether ``frame`` runs ``InterconnectedSystem._update_params``.

    Relies on python-control's private ``InterconnectedSystem._update_params``
    (in ``control/nlsys.py`` since 0.10.0): an interconnect hands each of its
    systems the merged parameters of all of them through it, so names from
    elsewhere are expected there.  python-control has no public way to tell
    such a call from a user's own ``params=``.

    Parameters
    ----------
    frame : frame or None
        A frame of the call stack (``None`` past the outermost).

    Returns
    -------
    bool
        True if the frame runs that method.
    """
    return frame is not None and frame.f_code is _INTERCONNECT_UPDATE


def parameter_update_call(
    frame: types.FrameType | None,
) -> tuple[ct.InterconnectedSystem, Mapping | None] | None:
    """The interconnect and the parameters of an ``_update_params`` frame.

    Relies on the local names of python-control's private
    ``InterconnectedSystem._update_params(self, params)`` (0.10.0 on): ``self``
    is the interconnect, ``params`` the call's own parameters (``None`` or
    empty when the call named none).

    Parameters
    ----------
    frame : frame or None
        A frame of the call stack.

    Returns
    -------
    tuple or None
        ``(interconnect, params)`` if ``frame`` runs that method, else None.
    """
    if not is_parameter_update(frame):
        return None
    return frame.f_locals["self"], frame.f_locals["params"]


def outermost_parameter_update(
    frame: types.FrameType | None,
) -> tuple[ct.InterconnectedSystem, Mapping | None] | None:
    """The outermost interconnect handing out parameters, from ``frame`` outwards.

    An interconnect inside another is handed the outer one's merged
    parameters; the names a user's call gave are those of the outermost.
    Relies on what :func:`parameter_update_call` does.

    Parameters
    ----------
    frame : frame or None
        Where to start walking the stack outwards.

    Returns
    -------
    tuple or None
        ``(interconnect, params)`` of the outermost such frame, or None if
        no interconnect is handing out parameters.
    """
    found = None
    while frame is not None:
        if is_parameter_update(frame):
            found = frame
        frame = frame.f_back
    return parameter_update_call(found)


class HookedSystem(ct.NonlinearIOSystem):
    """A :class:`control.NonlinearIOSystem` evaluated through methods of its own.

    python-control evaluates a system in ``input_output_response``, in an
    interconnect and in ``find_eqpt`` through its private methods
    ``_rhs(t, x, u)`` and ``_out(t, x, u)`` (since 0.8), after handing it its
    parameters once through ``_update_params(params)``, which stores the
    merged values in ``_current_params`` (0.9 on; 0.10.0 has an extra
    ``warning=`` argument that python-control never passes).  The public
    ``dynamics(t, x, u, params)`` and ``output(...)`` merge the parameters on
    every call, which a block evaluated thousands of times a run cannot
    afford.

    A subclass defines ``_dynamics_now(t, x, u)`` and ``_output_now(t, x, u)``
    (they become the class's ``_rhs`` and ``_out`` themselves, not wrappers,
    so a call costs nothing more), and may define
    ``_params_given(params, caller)``, called before python-control merges
    the parameters (``caller`` is the frame that handed them over, for
    :func:`parameter_update_call`), and ``_params_current(current)``, called
    with the merged values after.  It is built as a
    :class:`control.NonlinearIOSystem` is.
    """

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        for hook, own in _HOOKS:
            if own in cls.__dict__:
                setattr(cls, hook, cls.__dict__[own])

    def _update_params(self, params):
        self._params_given(params, sys._getframe(1))
        super()._update_params(params)
        self._params_current(self._current_params)

    def _params_given(self, params, caller) -> None:
        """Check the parameters a call hands over (nothing by default)."""

    def _params_current(self, current) -> None:
        """Take the merged parameters a run evaluates with (nothing by default)."""


class HookedInterconnect(ct.InterconnectedSystem):
    """A :class:`control.InterconnectedSystem` that checks parameters and copies whole.

    python-control's ``InterconnectedSystem.__init__`` makes its
    ``updfcn``/``outfcn`` as two closures over the new system (0.10.0 on):
    they do not pickle, and a deep copy shares them, so the copy would
    evaluate the original's systems.  Here a copy or an unpickled system gets
    its own, as methods calling the private ``_update_params``, ``_rhs`` and
    ``_out`` as those closures do.  ``_update_params`` first calls
    ``_params_given(params, caller)`` as :class:`HookedSystem` does.

    Instances are made by :func:`control.interconnect` and then recast with
    :meth:`adopt`, which keeps python-control's own construction.
    """

    @classmethod
    def adopt(cls, loop: ct.InterconnectedSystem) -> HookedInterconnect:
        """Recast an interconnect made by :func:`control.interconnect` as this class.

        Relies on an interconnect of nonlinear systems being a plain
        :class:`control.InterconnectedSystem` whose state is all in its
        ``__dict__`` (0.10.0 on), so that changing its class keeps it whole.

        Parameters
        ----------
        loop : control.InterconnectedSystem
            The system :func:`control.interconnect` returned.

        Returns
        -------
        HookedInterconnect
            ``loop`` itself, now of this class.

        Raises
        ------
        TypeError
            If ``loop`` is of another class (a ``LinearICSystem``, say).
        """
        if type(loop) is not ct.InterconnectedSystem:
            raise TypeError(
                f"loop: expected a control.InterconnectedSystem, got {type(loop).__name__}"
            )
        loop.__class__ = cls
        return loop

    def _update_params(self, params):
        self._params_given(params, sys._getframe(1))
        super()._update_params(params)

    def _params_given(self, params, caller) -> None:
        """Check the parameters a call hands over (nothing by default)."""

    def __getstate__(self):
        state = self.__dict__.copy()
        del state["updfcn"], state["outfcn"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self.updfcn, self.outfcn = self._updfcn, self._outfcn

    def _updfcn(self, t, x, u, params):
        self._update_params(params)
        return self._rhs(t, x, u)

    def _outfcn(self, t, x, u, params):
        self._update_params(params)
        return self._out(t, x, u)


def loop_params(
    loop: ct.InterconnectedSystem, system: ct.InputOutputSystem, params: Mapping | None = None
) -> dict:
    """The parameters ``system`` runs with inside ``loop``.

    Follows python-control's private ``InterconnectedSystem._update_params``
    (0.10.0 on): the system's own ``params``, then the loop's (which
    :func:`control.interconnect` makes the merge of its systems' unless it is
    given ``params=``), then the call's.  The ``params`` attributes are
    public; the order is not documented.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        The loop.
    system : control.InputOutputSystem
        One of ``loop.syslist``.
    params : mapping, optional
        A call's parameters (``input_output_response(..., params=)``).

    Returns
    -------
    dict
        Parameter values by name.
    """
    return {**system.params, **loop.params, **(params or {})}


class ConnectionMaps(NamedTuple):
    """The matrices of an interconnect, as python-control documents them.

    Attributes
    ----------
    connect : ndarray
        Sub-system outputs to sub-system inputs, ``(n inputs, n outputs)`` of
        the sub-systems side by side in ``syslist`` order.
    inputs : ndarray
        Loop inputs to sub-system inputs, ``(n inputs, loop.ninputs)``.
    outputs : ndarray
        Sub-system outputs, then sub-system inputs, to loop outputs,
        ``(loop.noutputs, n outputs + n inputs)``.
    """

    connect: np.ndarray
    inputs: np.ndarray
    outputs: np.ndarray


def connection_maps(loop: ct.InterconnectedSystem) -> ConnectionMaps:
    """The connection matrices of ``loop``.

    Relies on the attributes ``connect_map``, ``input_map`` and
    ``output_map`` of :class:`control.InterconnectedSystem` (since 0.8),
    which its docstring lists as public attributes; python-control's
    ``connection_table`` only prints them, and ``unused_signals`` reports
    only what they leave out.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        The interconnect.

    Returns
    -------
    ConnectionMaps
        Float copies of the three matrices.

    Raises
    ------
    TypeError
        If ``loop`` is not an interconnect.
    ValueError
        If a matrix's shape does not fit the loop's systems (a python-control
        whose maps mean something else).
    """
    if not isinstance(loop, ct.InterconnectedSystem):
        raise TypeError(f"loop: expected an interconnected system, got {type(loop).__name__}")
    n_in = sum(s.ninputs for s in loop.syslist)
    n_out = sum(s.noutputs for s in loop.syslist)
    maps = ConnectionMaps(
        np.array(loop.connect_map, dtype=float),
        np.array(loop.input_map, dtype=float),
        np.array(loop.output_map, dtype=float),
    )
    expected = ((n_in, n_out), (n_in, loop.ninputs), (loop.noutputs, n_out + n_in))
    for name, m, shape in zip(ConnectionMaps._fields, maps, expected, strict=True):
        if m.shape != shape:
            raise ValueError(
                f"loop: {loop.name!r}'s {name} map is {m.shape}, expected {shape} "
                f"from its systems (python-control {ct.__version__})"
            )
    return maps


@dataclasses.dataclass(frozen=True)
class SystemAt:
    """A system of a loop evaluated at one time and state (:func:`settle_static`).

    Attributes
    ----------
    system : control.InputOutputSystem
        The system.
    state, input : ndarray
        Its part of the loop's state, and its input once the feed-through
        has settled.
    output : ndarray or None
        Its output; None where it was skipped.
    rate : ndarray, SimulationError or None
        Its state's rate, or the error its check raised; None without a
        state, or where it was skipped.
    """

    system: ct.InputOutputSystem
    state: np.ndarray
    input: np.ndarray
    output: np.ndarray | None
    rate: np.ndarray | SimulationError | None


def settle_static(
    loop: ct.InputOutputSystem,
    t: float,
    x: np.ndarray,
    skip: Callable[[np.ndarray], bool],
) -> list[SystemAt]:
    """Each system of ``loop`` at time ``t`` and loop state ``x``, zero loop inputs.

    The systems' inputs are those the loop's connections give once the
    feed-through has settled: one pass of every output per system, and one
    more, as python-control's private ``InterconnectedSystem._compute_static_io``
    does, but without its algebraic-loop error, which a NaN (never equal to
    itself) would raise, and without reading the loop's inputs.  A system
    whose input ``skip`` refuses is not evaluated.  python-control's public
    ``output()`` of an interconnect gives only the loop's outputs.

    Relies on the private ``_update_params(params)`` of the interconnect
    (which hands each system its merged parameters, 0.10.0 on), the private
    ``_out(t, x, u)`` and ``_rhs(t, x, u)`` of each system (since 0.8), and
    :func:`connection_maps`.

    Parameters
    ----------
    loop : control.InputOutputSystem
        An interconnect, or a single system (evaluated with the parameters
        it last had).
    t : float
        Time (s).
    x : ndarray
        The loop's state.
    skip : callable
        ``skip(u)``: whether to leave out a system fed the input ``u``.

    Returns
    -------
    list of SystemAt
        One per system, in ``syslist`` order.
    """
    systems = loop.syslist if isinstance(loop, ct.InterconnectedSystem) else [loop]
    offsets, si, ui, yi = [], 0, 0, 0
    for system in systems:
        offsets.append((si, ui, yi))
        si, ui, yi = si + system.nstates, ui + system.ninputs, yi + system.noutputs
    if isinstance(loop, ct.InterconnectedSystem):
        connect = connection_maps(loop).connect
        loop._update_params({})
        u = np.zeros(ui)
        y = np.zeros(yi)
        for _ in range(len(systems) + 1):  # the feed-through settles
            for system, (s0, u0, y0) in zip(systems, offsets, strict=True):
                y[y0 : y0 + system.noutputs] = system._out(
                    t, x[s0 : s0 + system.nstates], u[u0 : u0 + system.ninputs]
                )
            u = connect @ y
    else:
        u = np.zeros(loop.ninputs)
    found = []
    for system, (s0, u0, _) in zip(systems, offsets, strict=True):
        us, xs = u[u0 : u0 + system.ninputs], x[s0 : s0 + system.nstates]
        output = rate = None
        if not skip(us):
            output = np.asarray(system._out(t, xs, us), dtype=float)
            if system.nstates:
                try:
                    rate = np.asarray(system._rhs(t, xs, us), dtype=float)
                except SimulationError as err:
                    rate = err
        found.append(SystemAt(system, xs, us, output, rate))
    return found
