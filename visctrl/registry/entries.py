"""One registry of control laws and one of estimators of ``xi`` (``docs/estimators.md``).

A law or an estimator is one entry: its name, the factory of its block, the
function that gives the block's runtime values (parameters in the block's
order, and initial state), its per-frame form, the schema of its own
parameters, and the flags that the loop builders, the comparison, the command
line and the scenario checks read.  The values function calls the same
``*_parameters`` and ``*_initial_state`` functions as the factory, so a
block's layout is declared once; ``tests/test_registry.py`` holds every
entry's values against its built block.

A user adds a law or an estimator with :func:`register_law` or
:func:`register_estimator`, without touching the package, or from another
package by an entry point (:mod:`visctrl.registry.plugins`); the scenario
then accepts its name (``[controller] law`` or ``[identifier] form``) and
every loop, comparison, sweep and per-frame object runs it.  Whatever keeps
something built from an entry (a compiled loop) listens to the changes
(:func:`~visctrl.registry.on_change`).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from ..signals import ESTIMATES, MODELS, SIGNALS
from . import plugins
from .listeners import changed as _changed
from .listeners import forget, off_change, on_change
from .params import Param, resolve, schema

if TYPE_CHECKING:  # the registry is read before the simulation stack is imported
    import control as ct

    from ..scenario.camera import CameraSpec
    from ..scenario.sections import IdentifierSpec
    from ..scenario.spec import Scenario

__all__ = [
    "Law",
    "Estimator",
    "Param",
    "Lazy",
    "register_law",
    "register_estimator",
    "unregister_law",
    "unregister_estimator",
    "get_law",
    "get_estimator",
    "laws",
    "estimators",
    "law_names",
    "estimator_names",
    "pairs",
    "on_change",
    "off_change",
    "forget",
    "PI_START_PARAMS",
]

#: What a law's block returns from a scenario: ``(params, x0)``.
Values = tuple[Sequence[float], Sequence[float]]

_NO_PARAMS: Mapping[str, Param] = MappingProxyType({})

#: The parameters a bumpless PI law starts from (``Law.bumpless``): the image
#: error and ``dxsd`` at t = 0, ``Scenario.law_start()`` (zeros: the plain law).
PI_START_PARAMS = ("law_dx0_0", "law_dx0_1", "law_dxsd0_0", "law_dxsd0_1")


@dataclass(frozen=True)
class Law:
    """A control law: the ``controller`` block of a loop.

    Attributes
    ----------
    name : str
        The value of ``[controller] law``.
    factory : callable
        ``factory(scenario)`` returns the block, a python-control system named
        ``controller`` (for ``scenario.robot.model``) or a
        :class:`~visctrl.registry.Definition` of it.
    values : callable
        ``values(scenario)`` returns ``(params, x0)``: the block's runtime
        parameters in its parameter order and its initial state, the values
        the factory gives it (a compiled loop takes them as inputs).
    inputs, outputs : mapping of str to tuple of str
        Per robot model, the signals (names of ``visctrl.signals.SIGNALS``)
        the block reads and puts out.
    joint_space : bool
        The command is a joint-space one: the kinematic arm takes ``dqd``
        from the law directly, and in the dynamic loop the law puts out
        ``tau`` in place of the joint PD.  Otherwise the law puts out the
        Cartesian command ``u``.
    models : tuple of str
        The robot models the law runs on.
    summary : str
        One line for the command line's help and the docs.
    frame, frame_values : callable or None
        The per-frame form, for a sampled loop and for
        :func:`visctrl.realtime.for_law`: ``frame(scenario)`` the sampled block
        (period ``scenario.camera.frame_period``; it reads ``xm`` and
        ``frame[0]`` in place of ``xs``) and ``frame_values(scenario)`` its
        ``(params, x0)``.  ``None``: the block with its inputs held over each
        frame (:func:`visctrl.discretise`), holding its command over a lost frame.
    params : mapping of str to Param
        The law's own parameters (``[controller.params]``): name to
        :class:`~visctrl.registry.Param` (default, check).
    gains : mapping of str to tuple of str, or None
        The gains a tuning may set (``visctrl.tune``): each ``[controller]``
        key to the block's parameters it gives, one a value, in order
        (``{"k1": ("k1_0", "k1_1")}``); ``None`` where the law declares none.
    bumpless : bool
        The law honours ``[controller] bumpless``: its values give the
        parameters ``visctrl.registry.PI_START_PARAMS`` from ``Scenario.law_start()``, and
        its per-frame form takes them from its first frame.
    """

    name: str
    factory: Callable[[Scenario], Any]
    values: Callable[[Scenario], Values]
    inputs: Mapping[str, tuple[str, ...]]
    outputs: Mapping[str, tuple[str, ...]]
    joint_space: bool = False
    models: tuple[str, ...] = MODELS
    summary: str = ""
    frame: Callable[[Scenario], Any] | None = None
    frame_values: Callable[[Scenario], Values] | None = None
    params: Mapping[str, Param] = field(default_factory=lambda: _NO_PARAMS)
    gains: Mapping[str, tuple[str, ...]] | None = None
    bumpless: bool = False

    @property
    def estimates(self) -> tuple[str, ...]:
        """The estimates (``visctrl.signals.ESTIMATES``) the law reads, in any model."""
        return tuple(e for e in ESTIMATES if any(e in s for s in self.inputs.values()))

    @property
    def uses_estimate(self) -> bool:
        """The law reads an estimate of the identifier (``xi``, or ``jac``)."""
        return bool(self.estimates)

    def param_values(self, given: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
        """Every parameter's value: ``given`` (checked against ``params``) and the defaults.

        Parameters
        ----------
        given : mapping, optional
            Values by name (``[controller.params]``).

        Raises
        ------
        ScenarioError
            Naming ``controller.params.NAME`` for an unknown name or a bad value.
        """
        return resolve(self.params, given, "controller.params", f"law {self.name!r}")


@dataclass(frozen=True)
class Estimator:
    """An estimator of ``xi``: the ``identifier`` block of a loop (ports ``xs, vel -> xi``).

    Attributes
    ----------
    name : str
        The value of ``[identifier] form``.
    factory : callable
        ``factory(spec, *, z_ref, velocity_signal, name)`` returns the block
        for the :class:`~visctrl.scenario.IdentifierSpec` ``spec``, reading
        ``xs`` and the velocity signal ``velocity_signal`` (``vel`` or ``u``)
        and putting out ``outputs``; ``z_ref`` is the first measurement.
        A python-control system made by visctrl, or a
        :class:`~visctrl.registry.Definition`.
    values : callable
        ``values(spec, z_ref)`` returns ``(params, x0)``, the values the
        factory gives the block.
    exact : bool
        A ratio estimate that is exact from ``t0 + delta`` on (without noise);
        otherwise it converges asymptotically.
    summary : str
        One line for the command line's help and the docs.
    outputs : tuple of str
        The estimates it puts out: ``xi``, and optionally ``jac``, the whole
        image Jacobian (``visctrl.signals.ESTIMATES``).
    windowed : bool
        It estimates from a window of data, which a reset
        (``identifier.reset``, ``FrameEstimator.restart()``)
        restarts.
    frame, frame_values : callable or None
        The per-frame form, for a sampled loop and for
        :func:`visctrl.realtime.for_estimator`: ``frame(spec, camera, *, z_ref,
        velocity_signal, name)`` the sampled block (period
        ``camera.frame_period``; inputs ``xm``, the velocity, ``frame[0]``;
        it undoes ``camera.latency_frames`` itself) and ``frame_values(spec,
        camera, z_ref, *, velocity_signal)`` its ``(params, x0)``.  ``None``:
        the block with its inputs held over each frame
        (:func:`visctrl.discretise`), holding its estimate over a lost frame.
    params : mapping of str to Param
        The estimator's own parameters (``[identifier.params]``).
    """

    name: str
    factory: Callable[..., Any]
    values: Callable[[IdentifierSpec, Sequence[float]], Values]
    exact: bool = False
    summary: str = ""
    outputs: tuple[str, ...] = ("xi",)
    windowed: bool = False
    frame: Callable[..., Any] | None = None
    frame_values: Callable[[IdentifierSpec, CameraSpec, Sequence[float]], Values] | None = None
    params: Mapping[str, Param] = field(default_factory=lambda: _NO_PARAMS)

    def param_values(self, given: Mapping[str, Any] | None = None) -> Mapping[str, Any]:
        """Every parameter's value: ``given`` (checked against ``params``) and the defaults.

        Parameters
        ----------
        given : mapping, optional
            Values by name (``[identifier.params]``).

        Raises
        ------
        ScenarioError
            Naming ``identifier.params.NAME`` for an unknown name or a bad value.
        """
        return resolve(self.params, given, "identifier.params", f"estimator {self.name!r}")

    def serves(self, law: Law) -> bool:
        """It puts out every estimate ``law`` reads.

        Parameters
        ----------
        law : Law
            A law's entry.
        """
        return set(law.estimates) <= set(self.outputs)


_LAWS: dict[str, Law] = {}
_ESTIMATORS: dict[str, Estimator] = {}
_PLUGINS = {"loaded": False}


# ----------------------------------------------------------------------------- lazy references
class Lazy:
    """A function named ``"module:attribute"``, imported when first called.

    Registering with references instead of functions imports nothing: the
    registry is read by the command line's help and by the scenario checks,
    which must not wait for python-control to import.  :func:`register_law`
    and :func:`register_estimator` take such strings for any of their
    functions.

    Parameters
    ----------
    reference : str
        ``"module:attribute"``: the module's dotted name and the function's.

    Examples
    --------
    >>> Lazy("math:hypot")(3.0, 4.0)
    5.0
    """

    def __init__(self, reference: str):
        module, sep, attr = str(reference).partition(":")
        if not (sep and module and attr):
            raise ValueError(f"reference: expected 'module:attribute', got {reference!r}")
        self.reference = reference
        self._module, self._attr = module, attr
        self._fn = None

    def __call__(self, *args, **kwargs):
        if self._fn is None:
            self._fn = getattr(importlib.import_module(self._module), self._attr)
        return self._fn(*args, **kwargs)

    def __repr__(self) -> str:
        return f"Lazy({self.reference!r})"

    def __eq__(self, other) -> bool:
        return isinstance(other, Lazy) and other.reference == self.reference

    def __hash__(self) -> int:
        return hash(self.reference)


def _function(key: str, value: Any, *, optional: bool = False) -> Callable | None:
    if value is None and optional:
        return None
    if isinstance(value, str):
        return Lazy(value)
    if not callable(value):
        raise TypeError(f"{key}: expected a callable or a 'module:attribute' string, got {value!r}")
    return value


# ----------------------------------------------------------------------------- checks
def _check_name(kind: str, name: Any, table: Mapping, replace: bool) -> str:
    if not isinstance(name, str) or not name or name != name.strip() or "," in name:
        raise ValueError(
            f"name: a {kind} name is a non-empty string without commas or surrounding "
            f"spaces, got {name!r}"
        )
    if name in table and not replace:
        raise ValueError(f"name: {kind} {name!r} is already registered (pass replace=True)")
    return name


def _bool(key: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise TypeError(f"{key}: expected a bool, got {value!r}")
    return value


def _signals(key: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, Sequence):
        raise TypeError(f"{key}: expected a sequence of signal names, got {value!r}")
    for s in value:
        if s not in SIGNALS:
            raise ValueError(f"{key}: unknown signal {s!r}; known: {', '.join(SIGNALS)}")
    if len(set(value)) != len(value):
        raise ValueError(f"{key}: names a signal twice, got {list(value)}")
    return tuple(value)


def _per_model(key: str, value: Any, models: tuple[str, ...]) -> Mapping[str, tuple[str, ...]]:
    if isinstance(value, Mapping):
        if set(value) != set(models):
            raise ValueError(
                f"{key}: expected an entry for each model ({', '.join(models)}), "
                f"got {', '.join(map(str, value)) or 'none'}"
            )
        out = {m: _signals(f"{key}[{m!r}]", value[m]) for m in models}
    else:
        signals = _signals(key, value)
        out = dict.fromkeys(models, signals)
    return MappingProxyType(out)


def _frame_pair(frame: Any, frame_values: Any) -> tuple[Callable | None, Callable | None]:
    frame = _function("frame", frame, optional=True)
    frame_values = _function("frame_values", frame_values, optional=True)
    if (frame is None) != (frame_values is None):
        raise ValueError("frame_values: give the per-frame form's values with it (frame)")
    return frame, frame_values


# ----------------------------------------------------------------------------- registration
def register_law(
    name: str,
    factory: Callable[[Scenario], ct.InputOutputSystem] | str,
    values: Callable[[Scenario], Values] | str,
    *,
    inputs: Sequence[str] | Mapping[str, Sequence[str]],
    outputs: Sequence[str] | Mapping[str, Sequence[str]] | None = None,
    joint_space: bool = False,
    models: Sequence[str] = MODELS,
    summary: str = "",
    frame: Callable | str | None = None,
    frame_values: Callable | str | None = None,
    params: Mapping[str, Any] | None = None,
    gains: Mapping[str, Sequence[str]] | None = None,
    bumpless: bool = False,
    replace: bool = False,
) -> Law:
    """Register a control law under ``name`` (see :class:`~visctrl.registry.Law` for the fields).

    Parameters
    ----------
    name : str
        The value of ``[controller] law``.
    factory : callable or str
        ``factory(scenario)``: the block, named ``controller``; or
        ``"module:attribute"`` naming it (imported when first called).
    values : callable or str
        ``values(scenario)``: ``(params, x0)`` of the block, in its order.
    inputs : sequence of str, or mapping of model to sequence of str
        Signals the block reads (the same for every model, or per model).
    outputs : sequence of str, or mapping of model to sequence of str, optional
        Signals the block puts out; by default ``u``, or for a joint-space
        law ``dqd`` (kinematic) and ``tau`` (dynamic).
    joint_space : bool
        The law commands the joints (see :class:`~visctrl.registry.Law`).
    models : sequence of str
        Robot models the law runs on (default: both).
    summary : str
        One line for the help text.
    frame, frame_values : callable or str, optional
        The per-frame form and its values (see :class:`~visctrl.registry.Law`), both or neither.
    params : mapping, optional
        The law's own parameters: name to default, or to a :class:`~visctrl.registry.Param`
        (default and check).
    gains : mapping of str to sequence of str, optional
        The tunable gains: each ``[controller]`` key the law reads to the
        block's parameter labels it sets, one a value (see :class:`~visctrl.registry.Law`);
        without it a tuning of the law is refused.
    bumpless : bool
        The law honours ``[controller] bumpless`` (see
        :class:`~visctrl.registry.Law`); a scenario that asks it of another is refused.
    replace : bool
        Replace an entry of the same name instead of refusing it.

    Returns
    -------
    Law
        The entry.

    Raises
    ------
    ValueError, TypeError
        For a bad argument; the message names it.

    Examples
    --------
    >>> from visctrl.blocks.controllers import pi_controller, pi_initial_state, pi_parameters
    >>> law = register_law(
    ...     "my-pi",
    ...     lambda s: pi_controller(s.controller),
    ...     lambda s: (pi_parameters(s.controller), pi_initial_state(s.controller)),
    ...     inputs=("xs", "xsd", "dxsd", "xi"),
    ... )
    >>> law.uses_estimate, law.outputs["dynamic"]
    (True, ('u',))
    >>> from visctrl import Scenario
    >>> Scenario.paper().replace(controller={"law": "my-pi"}).controller.law
    'my-pi'
    >>> unregister_law("my-pi")
    """
    _check_name("law", name, _LAWS, replace)
    factory, values = _function("factory", factory), _function("values", values)
    frame, frame_values = _frame_pair(frame, frame_values)
    _bool("joint_space", joint_space)
    _bool("bumpless", bumpless)
    if isinstance(models, str) or not isinstance(models, Sequence) or not models:
        raise TypeError(f"models: expected a non-empty sequence of models, got {models!r}")
    for m in models:
        if m not in MODELS:
            raise ValueError(f"models: unknown model {m!r}; expected one of {', '.join(MODELS)}")
    models = tuple(dict.fromkeys(models))
    if outputs is None:
        outputs = {"kinematic": ("dqd",), "dynamic": ("tau",)} if joint_space else ("u",)
        if isinstance(outputs, Mapping):
            outputs = {m: outputs[m] for m in models}
    ins = _per_model("inputs", inputs, models)
    outs = _per_model("outputs", outputs, models)
    gains = None if gains is None else _gain_labels(gains)
    for m in models:
        command = ("dqd" if m == "kinematic" else "tau") if joint_space else "u"
        if command not in outs[m]:
            raise ValueError(
                f"outputs: a {'joint-space' if joint_space else 'Cartesian'} law puts out "
                f"{command!r} in the {m} loop, got {list(outs[m])}"
            )
        if joint_space and "u" in outs[m]:
            raise ValueError("outputs: a joint-space law does not put out 'u'")
    law = Law(
        name=name,
        factory=factory,
        values=values,
        inputs=ins,
        outputs=outs,
        joint_space=joint_space,
        models=models,
        summary=str(summary),
        frame=frame,
        frame_values=frame_values,
        params=schema(params, f"law {name!r}"),
        gains=gains,
        bumpless=bumpless,
    )
    _LAWS[name] = law
    _changed("law", name)
    return law


def _gain_labels(gains: Any) -> Mapping[str, tuple[str, ...]]:
    """``register_law``'s ``gains``, checked: names (not ``NAME_0``, a joint's) to unique labels."""
    if not isinstance(gains, Mapping):
        raise TypeError(f"gains: expected a mapping of gain names to labels, got {gains!r}")
    out, seen = {}, set()
    for key, labels in gains.items():
        stem, _, last = str(key).rpartition("_")
        if not isinstance(key, str) or not key.isidentifier() or (stem and last.isdigit()):
            raise ValueError(f"gains: a name is a [controller] key such as 'k1', got {key!r}")
        if isinstance(labels, str) or not isinstance(labels, Sequence) or not labels:
            raise TypeError(f"gains[{key!r}]: expected a sequence of labels, got {labels!r}")
        for label in labels:
            if not isinstance(label, str) or not label or label in seen:
                raise ValueError(f"gains[{key!r}]: {label!r} is no label, or one named twice")
            seen.add(label)
        out[key] = tuple(labels)
    return MappingProxyType(out)


def register_estimator(
    name: str,
    factory: Callable[..., ct.InputOutputSystem] | str,
    values: Callable[[IdentifierSpec, Sequence[float]], Values] | str,
    *,
    exact: bool = False,
    outputs: Sequence[str] = ("xi",),
    windowed: bool = False,
    frame: Callable | str | None = None,
    frame_values: Callable | str | None = None,
    params: Mapping[str, Any] | None = None,
    summary: str = "",
    replace: bool = False,
) -> Estimator:
    """Register an estimator of ``xi`` under ``name`` (see :class:`~visctrl.registry.Estimator`).

    Parameters
    ----------
    name : str
        The value of ``[identifier] form``.
    factory : callable or str
        ``factory(spec, *, z_ref, velocity_signal, name)``: the block; or
        ``"module:attribute"`` naming it.
    values : callable or str
        ``values(spec, z_ref)``: ``(params, x0)`` of the block, in its order.
    exact : bool
        Exact from ``t0 + delta`` on.
    outputs : sequence of str
        The estimates it puts out: ``xi`` first, then optionally ``jac``.
    windowed : bool
        A reset restarts its window of data.
    frame, frame_values : callable or str, optional
        The per-frame form and its values (see :class:`~visctrl.registry.Estimator`),
        both or neither.
    params : mapping, optional
        The estimator's own parameters: name to default, or to a :class:`~visctrl.registry.Param`.
    summary : str
        One line for the help text.
    replace : bool
        Replace an entry of the same name instead of refusing it.

    Returns
    -------
    Estimator
        The entry.

    Examples
    --------
    >>> from visctrl.blocks.estimators import least_squares_estimator, least_squares_initial_state
    >>> from visctrl.blocks.identifier import identifier_parameters
    >>> est = register_estimator(
    ...     "my-least-squares",
    ...     least_squares_estimator,
    ...     lambda spec, z_ref: (
    ...         identifier_parameters(spec, z_ref),
    ...         least_squares_initial_state(spec),
    ...     ),
    ...     exact=True,
    ... )
    >>> from visctrl import IdentifierSpec
    >>> IdentifierSpec(form="my-least-squares").form
    'my-least-squares'
    >>> unregister_estimator("my-least-squares")
    """
    _check_name("estimator", name, _ESTIMATORS, replace)
    factory, values = _function("factory", factory), _function("values", values)
    frame, frame_values = _frame_pair(frame, frame_values)
    _bool("exact", exact)
    _bool("windowed", windowed)
    outs = _signals("outputs", outputs)
    if not outs or outs[0] != "xi" or not set(outs) <= set(ESTIMATES):
        raise ValueError(
            f"outputs: an estimator puts out 'xi' first, then any of "
            f"{', '.join(ESTIMATES[1:])}; got {list(outs)}"
        )
    est = Estimator(
        name=name,
        factory=factory,
        values=values,
        exact=exact,
        summary=str(summary),
        outputs=outs,
        windowed=windowed,
        frame=frame,
        frame_values=frame_values,
        params=schema(params, f"estimator {name!r}"),
    )
    _ESTIMATORS[name] = est
    _changed("estimator", name)
    return est


def unregister_law(name: str) -> None:
    """Remove the law ``name`` (a registered one, or a built-in).

    Parameters
    ----------
    name : str
        The law's name; an unknown one is a ``ValueError``.
    """
    get_law(name)
    del _LAWS[name]
    _changed("law", name)


def unregister_estimator(name: str) -> None:
    """Remove the estimator ``name``.

    Parameters
    ----------
    name : str
        The estimator's name; an unknown one is a ``ValueError``.
    """
    get_estimator(name)
    del _ESTIMATORS[name]
    _changed("estimator", name)


# ----------------------------------------------------------------------------- reading
def _read() -> None:
    # The installed plugins join the table when it is first read; a plugin
    # that reads the registry while it loads finds it as it stands.
    if not _PLUGINS["loaded"]:
        _PLUGINS["loaded"] = True
        plugins.load_entry_points()


def get_law(name: str) -> Law:
    """The entry of the law ``name``.

    Parameters
    ----------
    name : str
        The law's name; an unknown one is a ``ValueError`` that lists the known ones.

    Examples
    --------
    >>> get_law("transpose-jacobian").outputs["kinematic"]
    ('dqd',)
    """
    _read()
    try:
        return _LAWS[name]
    except (KeyError, TypeError):
        raise ValueError(f"law: unknown law {name!r}; expected one of {', '.join(_LAWS)}") from None


def get_estimator(name: str) -> Estimator:
    """The entry of the estimator ``name``.

    Parameters
    ----------
    name : str
        The estimator's name (``[identifier] form``); an unknown one is a
        ``ValueError`` that lists the known ones.

    Examples
    --------
    >>> get_estimator("rls").exact
    False
    """
    _read()
    try:
        return _ESTIMATORS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"form: unknown estimator {name!r}; expected one of {', '.join(_ESTIMATORS)}"
        ) from None


def laws() -> tuple[Law, ...]:
    """Every law, in registration order (the built-ins first)."""
    _read()
    return tuple(_LAWS.values())


def estimators() -> tuple[Estimator, ...]:
    """Every estimator, in registration order (the built-ins first)."""
    _read()
    return tuple(_ESTIMATORS.values())


def law_names() -> tuple[str, ...]:
    """Names of every law (the choices of ``controller.law``).

    Examples
    --------
    >>> law_names()[:2]
    ('algebraic-pi', 'calibrated-pi')
    """
    _read()
    return tuple(_LAWS)


def estimator_names() -> tuple[str, ...]:
    """Names of every estimator (the choices of ``identifier.form``).

    Examples
    --------
    >>> estimator_names()[:5]
    ('paper', 'double-integral', 'gradient', 'rls', 'least-squares')
    """
    _read()
    return tuple(_ESTIMATORS)


def pairs(law: Law | str) -> tuple[Estimator, ...]:
    """The estimators that put out every estimate ``law`` reads (none if it reads none).

    Parameters
    ----------
    law : Law or str
        An entry, or a law's name.

    Examples
    --------
    >>> [e.name for e in pairs("broyden-pi")]
    ['broyden']
    >>> pairs("nominal-pi")
    ()
    """
    law = get_law(law) if isinstance(law, str) else law
    if not law.uses_estimate:
        return ()
    return tuple(e for e in estimators() if e.serves(law))
