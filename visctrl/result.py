"""A run's outcome as python-control data.

:class:`Result` is a :class:`control.TimeResponseData`: ``resp.outputs['xs[0]']``,
``resp.to_pandas()`` and the rest of python-control's interface work on it,
and it keeps what visctrl adds: the signals and states as mappings by name, the
metrics and the scenario.  :func:`visctrl.load_result` gives it back from the
folder that ``visctrl simulate`` wrote.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import control as ct
import numpy as np

from .scenario.spec import Scenario
from .signals import SIGNALS

__all__ = ["Result", "peaked_axis"]

#: The panels of :meth:`Result.plot` by default: the signal kinds drawn
#: together (the second dashed, in the colours of the first), where the run has them.
_PANELS = (("xs", "xsd"), ("xi",), ("u",), ("q",), ("tau",), ("dq",))


class Result(ct.TimeResponseData):
    """Outcome of a run: a :class:`control.TimeResponseData` with its metrics and scenario.

    The signals are its outputs and the states its states, both by name:
    ``resp.outputs['xs[0]']`` as in python-control, and ``resp.signals`` and
    ``resp.states`` as mappings of name to array.  ``resp.to_pandas()`` is a
    table of time, signals and states (it needs pandas); :meth:`plot` draws the
    main signals.  For visctrl's own interface it unpacks as
    ``time, signals, states = resp`` (python-control's legacy ``t, y = resp``
    does not apply).

    Parameters
    ----------
    time : array_like
        Output times (s).
    signals : mapping of str to array_like
        Every output signal by name, a value per output time.
    states : mapping of str to array_like, optional
        Every state by its interconnect label.
    metrics : dict, optional
        The figures written to ``metrics.json``.
    scenario : Scenario, optional
        The scenario that was run.
    success : bool
        False where the run did not finish (python-control's meaning).
    message : str, optional
        Why it did not.
    sysname : str, optional
        Name of the system that ran.

    Attributes
    ----------
    time : ndarray
        Output times (s).
    signals : dict of str to ndarray
        Every output signal by its name (``'xs[0]'``, ``'q[1]'``, ...), a new
        dict of views of ``y`` at each access.
    states : dict of str to ndarray
        Every state by its interconnect label (``'controller_int_err_0'``, ...),
        views of ``x``.
    metrics : dict
        The figures written to ``metrics.json``.
    scenario : Scenario or None
        The scenario that was run.

    Examples
    --------
    >>> import visctrl
    >>> s = visctrl.Scenario.paper().replace(simulation={"duration": 0.05})
    >>> resp = visctrl.simulate(s)
    >>> resp.outputs["xs[0]"].shape, resp.signals["xs[0]"].shape
    ((51,), (51,))
    >>> t, signals, states = resp
    >>> "controller_int_err_0" in states, resp.success
    (True, True)
    """

    def __init__(
        self,
        time,
        signals: Mapping[str, np.ndarray],
        states: Mapping[str, np.ndarray] | None = None,
        metrics: dict | None = None,
        scenario: Scenario | None = None,
        *,
        success: bool = True,
        message: str | None = None,
        sysname: str | None = None,
    ):
        t = np.asarray(time, dtype=float).reshape(-1)
        states = {} if states is None else states
        self._keep(
            t,
            list(signals),
            _rows(signals, t.size, "signals"),
            list(states),
            _rows(states, t.size, "states"),
            metrics=metrics,
            scenario=scenario,
            success=success,
            message=message,
            sysname=sysname,
        )

    @classmethod
    def _of_rows(cls, time, output_labels, Y, state_labels, X, **kwargs) -> Result:
        """A result that keeps ``Y`` and ``X`` (a row a signal, a state) themselves, uncopied.

        For a back end whose run has written them for this result alone;
        ``kwargs`` are :class:`Result`'s keywords.
        """
        self = cls.__new__(cls)
        t = np.asarray(time, dtype=float).reshape(-1)
        self._keep(t, list(output_labels), Y, list(state_labels), X, **kwargs)
        return self

    def _keep(
        self,
        t,
        output_labels,
        Y,
        state_labels,
        X,
        *,
        metrics=None,
        scenario=None,
        success=True,
        message=None,
        sysname=None,
    ) -> None:
        super().__init__(
            t,
            _Given(Y),
            _Given(X),
            issiso=False,
            output_labels=output_labels,
            state_labels=state_labels,
            sysname=sysname,
            success=success,
            message=message,
        )
        # python-control keeps no labels (None) for no signals; a run's are always lists.
        self.output_labels, self.state_labels = output_labels, state_labels
        self.metrics = {} if metrics is None else metrics
        self.scenario = scenario

    @classmethod
    def from_response(cls, resp: ct.TimeResponseData, scenario: Scenario | None = None) -> Result:
        """A python-control response of a visctrl loop as a :class:`Result`.

        For a loop run with python-control's own ``input_output_response``:
        its outputs become the signals and its states the states, by their
        labels, and :meth:`plot` draws them readably.

        Parameters
        ----------
        resp : control.TimeResponseData
            A response with one trace (``ct.input_output_response``'s).
        scenario : Scenario, optional
            The scenario the loop was built from, if any.

        Raises
        ------
        TypeError
            If ``resp`` is not a ``control.TimeResponseData``.
        ValueError
            If it has several traces or no output labels.

        Examples
        --------
        >>> import control as ct, numpy as np, visctrl
        >>> loop = visctrl.kinematic_loop()
        >>> T = np.linspace(0.0, 0.05, 51)
        >>> resp = ct.input_output_response(loop, T, 0, visctrl.initial_state(loop))
        >>> r = visctrl.Result.from_response(resp)
        >>> r.signals["xs[0]"].shape, r.sysname
        ((51,), 'kinematic_loop')
        """
        if not isinstance(resp, ct.TimeResponseData):
            raise TypeError(f"resp: expected a control.TimeResponseData, got {type(resp).__name__}")
        if resp.ntraces > 1 or not resp.output_labels:
            raise ValueError("resp: expected one trace with labelled outputs")
        y = np.atleast_2d(np.asarray(resp.y, dtype=float).reshape(resp.noutputs, -1))
        labels = list(resp.state_labels or [])
        x = np.asarray(resp.x, dtype=float).reshape(len(labels), -1) if labels else None
        return cls(
            resp.time,
            dict(zip(resp.output_labels, y, strict=True)),
            {} if x is None else dict(zip(labels, x, strict=True)),
            scenario=scenario,
            success=bool(getattr(resp, "success", True)),
            message=getattr(resp, "message", None),
            sysname=resp.sysname,
        )

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """Every output signal by name: a new dict of views of ``y``."""
        return dict(zip(self.output_labels, self.y, strict=True))

    @property
    def states(self) -> dict[str, np.ndarray]:
        """Every state by label: a new dict of views of ``x``."""
        return dict(zip(self.state_labels, self.x, strict=True))

    # visctrl's own unpacking (simulate_loop's and CompiledLoop.run's tuple).
    def __iter__(self):
        return iter((self.time, self.signals, self.states))

    def __getitem__(self, index):
        return tuple(self)[index]

    def __len__(self) -> int:
        return 3

    def __repr__(self) -> str:
        span = f"{self.time[0]:g}..{self.time[-1]:g} s" if self.time.size else "no times"
        done = "" if self.success else f", incomplete: {self.message}"
        return (
            f"<Result {self.sysname or 'run'}: {self.time.size} times, {span}, "
            f"{self.noutputs} signals, {self.nstates} states{done}>"
        )

    def plot(self, signals=None, *, ax=None, title: str | None = None, **kwargs) -> ct.ControlPlot:
        """Draw the run's main signals against time, a few to a panel.

        By default: the screen point ``xs`` with the desired ``xsd`` (dashed,
        same colours), the estimate ``xi``, the command ``u`` and the joint
        angles ``q``, and for a dynamic arm the torques ``tau`` and the joint
        velocities ``dq``, two panels a row.  python-control's own plot of
        every output, one to a row, is ``control.time_response_plot(resp)``.

        Parameters
        ----------
        signals : sequence, optional
            The panels: each a signal name or a list of names drawn together.
        ax : array of matplotlib Axes, optional
            Axes to draw on, one per panel (another run's ``cplt.axes``, to
            overlay it); by default the current figure if it is empty, else
            a new one (pyplot's).
        title : str, optional
            The figure's title (default: the scenario in one line, or the
            system's name).
        **kwargs
            Line properties for every line (``lw=1``, ...).

        Returns
        -------
        control.ControlPlot
            The lines (an array of lists, one per panel), axes and figure.

        Raises
        ------
        TypeError
            Naming a keyword that is not a line property.
        ValueError
            If a signal named is not one of the result's, or there is none to draw.

        Examples
        --------
        >>> import matplotlib.pyplot as plt
        >>> import visctrl
        >>> resp = visctrl.simulate(visctrl.Scenario.paper().replace(simulation={"duration": 0.1}))
        >>> cplt = resp.plot()
        >>> cplt.lines.shape, [line.get_label() for line in cplt.lines[0, 0]][:2]
        ((2, 2), ['xs[0]', 'xs[1]'])
        >>> cplt = resp.plot(["xs[0]", ["u[0]", "u[1]"]])
        >>> cplt.lines.shape
        (2, 1)
        >>> plt.close("all")
        """
        from matplotlib import pyplot as plt
        from matplotlib.lines import Line2D

        # Refused before anything is drawn (matplotlib would stop half-way, on
        # the first line, with an AttributeError).
        unknown = [k for k in kwargs if not callable(getattr(Line2D, f"set_{k}", None))]
        if unknown:
            import inspect

            # One of python-control's own plot's keywords: say where it goes.
            theirs = inspect.signature(ct.time_response_plot).parameters
            where = (
                "; python-control's plot of every output takes it: "
                f"control.time_response_plot(resp, {unknown[0]}=...)"
                if unknown[0] in theirs
                else ""
            )
            raise TypeError(
                f"plot: unrecognized keyword {unknown[0]!r} (not a line property){where}"
            )
        panels = self._panels(signals)
        ncols = 2 if len(panels) > 2 else 1
        nrows = math.ceil(len(panels) / ncols)
        with plt.rc_context(ct.config.defaults["ctrlplot.rcParams"]):
            if ax is None:
                fig = plt.gcf() if not plt.gcf().axes else plt.figure()
                fig.set_layout_engine("constrained")
                axes = fig.subplots(nrows, ncols, sharex=True, squeeze=False)
            else:
                axes = np.asarray(ax, dtype=object).reshape(-1)
                if axes.size < len(panels):
                    raise ValueError(f"ax: {len(panels)} panels to draw, {axes.size} axes given")
                axes = axes[: nrows * ncols].reshape(nrows, ncols)
                fig = axes.flat[0].figure
            lines = np.empty(axes.shape, dtype=object)
            for k, a in enumerate(axes.flat):
                lines.flat[k] = []
                if k >= len(panels):
                    a.set_axis_off()  # an odd panel out: its neighbour keeps the time labels
                    axes.flat[k - ncols].xaxis.set_tick_params(labelbottom=True)
                    axes.flat[k - ncols].set_xlabel("t (s)")
                    continue
                label, curves = panels[k]
                rows = [self.y[self.output_labels.index(name)] for name, _ in curves]
                for row, (_, style) in zip(rows, curves, strict=True):
                    (line,) = a.plot(self.time, row, **style)
                    if kwargs:
                        line.set(**kwargs)
                    lines.flat[k].append(line)
                a.set_ylabel(peaked_axis(a, label, rows))
                a.grid(True, alpha=0.3)
                a.legend(ncols=2 if len(curves) > 2 else 1, fontsize="x-small", loc="best")
            for a in axes[-1]:
                a.set_xlabel("t (s)")
            fig.suptitle(self._title() if title is None else title)
        return ct.ControlPlot(lines, axes, fig)

    def _title(self) -> str:
        if self.scenario is None:
            return self.sysname or "visctrl run"
        text = self.scenario.describe()
        return text if self.success else f"{text} (incomplete)"

    def _panels(self, signals) -> list[tuple[str, list[tuple[str, dict]]]]:
        """``(y label, [(signal, line style), ...])`` per panel."""
        names = self.output_labels
        if signals is None:
            panels = []
            for kinds in _PANELS:
                first = [n for n in names if _kind(n) == kinds[0]]
                if not first:
                    continue
                curves = [(n, {"color": f"C{i}", "label": n}) for i, n in enumerate(first)]
                for kind in kinds[1:]:
                    others = [n for n in names if _kind(n) == kind]
                    curves += [
                        (n, {"color": f"C{i}", "ls": "--", "label": n})
                        for i, n in enumerate(others)
                    ]
                panels.append((_axis_label(kinds), curves))
            if not panels:
                raise ValueError("signals: the result has none of xs, xi, u, q; name some")
            return panels
        if isinstance(signals, str) or not isinstance(signals, Sequence) or not signals:
            raise ValueError(
                f"signals: expected a list of panels (a name or a list of names each), "
                f"got {signals!r}"
            )
        panels = []
        for panel in signals:
            group = [panel] if isinstance(panel, str) else list(panel)
            for n in group:
                if n not in names:
                    raise ValueError(
                        f"signals: {n!r} is not a signal of this result ({', '.join(names)})"
                    )
            curves = [(n, {"color": f"C{i}", "label": n}) for i, n in enumerate(group)]
            panels.append((_axis_label(dict.fromkeys(_kind(n) for n in group)), curves))
        return panels


class _Given:
    """Rows made for one result alone, kept by it as they are.

    python-control copies the arrays it is given (``np.array``); NumPy 2
    takes the word of an ``__array__`` that accepts ``copy`` that what it
    returns is a copy, so these rows are not copied again (an older NumPy
    copies them).
    """

    __slots__ = ("rows",)

    def __init__(self, rows: np.ndarray):
        self.rows = rows

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        return self.rows if dtype is None else self.rows.astype(dtype)


def _rows(values: Mapping[str, np.ndarray], n: int, what: str) -> np.ndarray:
    if not values:
        return np.zeros((0, n))
    rows = np.array([np.asarray(v, dtype=float).reshape(-1) for v in values.values()])
    if rows.ndim != 2 or rows.shape[1] != n:
        raise ValueError(f"{what}: expected {n} values each (one per output time)")
    return rows


def _kind(name: str) -> str:
    return name.split("[", 1)[0]


def _axis_label(kinds) -> str:
    """``xs, xsd (px)``: the kinds of a panel, and their unit where they share one."""
    kinds = list(kinds)
    units = {SIGNALS[k][1] for k in kinds if k in SIGNALS}
    unit = f" ({units.pop()})" if len(units) == 1 and all(k in SIGNALS for k in kinds) else ""
    return ", ".join(kinds) + unit


def peaked_axis(ax, label: str, values) -> str:
    """A symmetric-log y axis where a few values (the first milliseconds) dwarf the rest.

    A torque's start can be a hundred times what follows: beyond 20 times the
    90th percentile of ``|values|``, the axis is linear only within
    ``+-linthresh`` (shaded), the power of ten below that percentile.  Returns
    ``label``, with the linear range where the axis is not linear.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        The axes the values are drawn on.
    label : str
        The axis' label.
    values : array_like
        The values drawn.
    """
    v = np.abs(np.asarray(values, dtype=float)).ravel()
    v = v[np.isfinite(v)]
    typical = float(np.percentile(v, 90)) if v.size else 0.0
    if not (typical > 0 and v.max() > 20 * typical):
        return label
    linthresh = 10 ** math.floor(math.log10(typical))
    ax.set_yscale("symlog", linthresh=linthresh)
    ax.axhspan(-linthresh, linthresh, color="0.93", zorder=0)
    return f"{label}\nlinear within ±{linthresh:g}"
