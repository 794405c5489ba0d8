"""One registry of control laws and one of estimators of ``xi`` (``docs/estimators.md``).

A law or an estimator is one entry: its name, the factory of its block, the
function that gives the block's runtime values (parameters in the block's
order, and initial state), and the flags that the loop builders, the
comparison, the command line and the scenario checks read.  The values
function calls the same ``*_parameters`` and ``*_initial_state`` functions as
the factory, so a block's layout is declared once; ``tests/test_registry.py``
holds every entry's values against its built block.

A user adds a law or an estimator with :func:`register_law` or
:func:`register_estimator`, without touching the package; the scenario then
accepts its name (``[controller] law`` or ``[identifier] form``) and every
loop, comparison and sweep runs it.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import TYPE_CHECKING, Any

from ..signals import MODELS, SIGNALS

if TYPE_CHECKING:  # the registry is read before the simulation stack is imported
    import control as ct

    from ..scenario.sections import IdentifierSpec
    from ..scenario.spec import Scenario

__all__ = [
    "Law",
    "Estimator",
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
]

#: What a law's block returns from a scenario: ``(params, x0)``.
Values = tuple[Sequence[float], Sequence[float]]


@dataclass(frozen=True)
class Law:
    """A control law: the ``controller`` block of a loop.

    Attributes
    ----------
    name : str
        The value of ``[controller] law``.
    factory : callable
        ``factory(scenario)`` returns the block, a python-control system named
        ``controller`` (for ``scenario.robot.model``).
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
    gains : mapping of str to tuple of str, or None
        The gains a tuning may set (``visctrl.tune``): each ``[controller]``
        key to the block's parameters it gives, one a value, in order
        (``{"k1": ("k1_0", "k1_1")}``); ``None`` where the law declares none.
    """

    name: str
    factory: Callable[[Scenario], ct.InputOutputSystem]
    values: Callable[[Scenario], Values]
    inputs: Mapping[str, tuple[str, ...]]
    outputs: Mapping[str, tuple[str, ...]]
    joint_space: bool = False
    models: tuple[str, ...] = MODELS
    summary: str = ""
    gains: Mapping[str, tuple[str, ...]] | None = None

    @property
    def uses_estimate(self) -> bool:
        """The law reads the estimate ``xi`` of the identifier."""
        return any("xi" in signals for signals in self.inputs.values())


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
        and putting out ``xi``; ``z_ref`` is the first measurement.
    values : callable
        ``values(spec, z_ref)`` returns ``(params, x0)``, the values the
        factory gives the block.
    exact : bool
        A ratio estimate that is exact from ``t0 + delta`` on (without noise);
        otherwise it converges asymptotically.
    summary : str
        One line for the command line's help and the docs.
    """

    name: str
    factory: Callable[..., ct.InputOutputSystem]
    values: Callable[[IdentifierSpec, Sequence[float]], Values]
    exact: bool = False
    summary: str = ""


_LAWS: dict[str, Law] = {}
_ESTIMATORS: dict[str, Estimator] = {}


def _check_name(kind: str, name: Any, table: Mapping, replace: bool) -> str:
    if not isinstance(name, str) or not name or name != name.strip() or "," in name:
        raise ValueError(
            f"name: a {kind} name is a non-empty string without commas or surrounding "
            f"spaces, got {name!r}"
        )
    if name in table and not replace:
        raise ValueError(f"name: {kind} {name!r} is already registered (pass replace=True)")
    return name


def _check_callable(key: str, value: Any) -> None:
    if not callable(value):
        raise TypeError(f"{key}: expected a callable, got {value!r}")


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


def _forget_compiled(name: str) -> None:
    # Compiled loops are cached by the scenario's structure, which holds the
    # law's and the form's names: a name registered again with another
    # definition must be compiled again.  Dropping more than needed only
    # costs a compilation.
    batch = sys.modules.get("visctrl.run.batch")
    # The compiled loops, and the block definitions scenarios are checked against.
    for cache in (getattr(batch, "_CACHE", None), getattr(batch, "_DEFINITIONS", None)):
        if isinstance(cache, dict):
            for key in [k for k in cache if _mentions(k, name)]:
                cache.pop(key, None)


def _mentions(key: Any, name: str) -> bool:
    if isinstance(key, tuple):
        return any(_mentions(k, name) for k in key)
    return isinstance(key, str) and key == name


def register_law(
    name: str,
    factory: Callable[[Scenario], ct.InputOutputSystem],
    values: Callable[[Scenario], Values],
    *,
    inputs: Sequence[str] | Mapping[str, Sequence[str]],
    outputs: Sequence[str] | Mapping[str, Sequence[str]] | None = None,
    joint_space: bool = False,
    models: Sequence[str] = MODELS,
    summary: str = "",
    gains: Mapping[str, Sequence[str]] | None = None,
    replace: bool = False,
) -> Law:
    """Register a control law under ``name`` (see :class:`~visctrl.registry.Law` for the fields).

    Parameters
    ----------
    name : str
        The value of ``[controller] law``.
    factory : callable
        ``factory(scenario)``: the block, named ``controller``.
    values : callable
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
    gains : mapping of str to sequence of str, optional
        The tunable gains: each ``[controller]`` key the law reads to the
        block's parameter labels it sets, one a value (see :class:`~visctrl.registry.Law`);
        without it a tuning of the law is refused.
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
    _check_callable("factory", factory)
    _check_callable("values", values)
    if not isinstance(joint_space, bool):
        raise TypeError(f"joint_space: expected a bool, got {joint_space!r}")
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
        gains=gains,
    )
    _forget_compiled(name)
    _LAWS[name] = law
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
    factory: Callable[..., ct.InputOutputSystem],
    values: Callable[[IdentifierSpec, Sequence[float]], Values],
    *,
    exact: bool = False,
    summary: str = "",
    replace: bool = False,
) -> Estimator:
    """Register an estimator of ``xi`` under ``name`` (see :class:`~visctrl.registry.Estimator`).

    Parameters
    ----------
    name : str
        The value of ``[identifier] form``.
    factory : callable
        ``factory(spec, *, z_ref, velocity_signal, name)``: the block.
    values : callable
        ``values(spec, z_ref)``: ``(params, x0)`` of the block, in its order.
    exact : bool
        Exact from ``t0 + delta`` on.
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
    _check_callable("factory", factory)
    _check_callable("values", values)
    if not isinstance(exact, bool):
        raise TypeError(f"exact: expected a bool, got {exact!r}")
    est = Estimator(name=name, factory=factory, values=values, exact=exact, summary=str(summary))
    _forget_compiled(name)
    _ESTIMATORS[name] = est
    return est


def unregister_law(name: str) -> None:
    """Remove the law ``name`` (a registered one, or a built-in).

    Parameters
    ----------
    name : str
        The law's name; an unknown one is a ``ValueError``.
    """
    get_law(name)
    _forget_compiled(name)
    del _LAWS[name]


def unregister_estimator(name: str) -> None:
    """Remove the estimator ``name``.

    Parameters
    ----------
    name : str
        The estimator's name; an unknown one is a ``ValueError``.
    """
    get_estimator(name)
    _forget_compiled(name)
    del _ESTIMATORS[name]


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
    try:
        return _ESTIMATORS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"form: unknown estimator {name!r}; expected one of {', '.join(_ESTIMATORS)}"
        ) from None


def laws() -> tuple[Law, ...]:
    """Every law, in registration order (the built-ins first)."""
    return tuple(_LAWS.values())


def estimators() -> tuple[Estimator, ...]:
    """Every estimator, in registration order (the built-ins first)."""
    return tuple(_ESTIMATORS.values())


def law_names() -> tuple[str, ...]:
    """Names of every law (the choices of ``controller.law``).

    Examples
    --------
    >>> law_names()[:2]
    ('algebraic-pi', 'calibrated-pi')
    """
    return tuple(_LAWS)


def estimator_names() -> tuple[str, ...]:
    """Names of every estimator (the choices of ``identifier.form``).

    Examples
    --------
    >>> estimator_names()
    ('paper', 'double-integral', 'gradient', 'rls', 'least-squares')
    """
    return tuple(_ESTIMATORS)


class _Lazy:
    """A built-in entry's function, imported when first called.

    The registry is read by the command line's help and by the scenario
    checks, which must not wait for the blocks' modules (python-control and
    CasADi) to import.
    """

    def __init__(self, name: str):
        self.name = name
        self._fn = None

    def __call__(self, *args, **kwargs):
        if self._fn is None:
            self._fn = getattr(importlib.import_module("visctrl.blocks.builtins"), self.name)
        return self._fn(*args, **kwargs)

    def __repr__(self) -> str:
        return f"visctrl.builtins.{self.name}"


# ----------------------------------------------------------------------------- built-in entries
_PI_INPUTS = ("xs", "xsd", "dxsd")
#: Eq. (12)'s gains, ``controller.k1`` and ``controller.k0``, a pair each.
_PI_GAINS = {"k1": ("k1_0", "k1_1"), "k0": ("k0_0", "k0_1")}

register_law(
    "algebraic-pi",
    _Lazy("algebraic_pi"),
    _Lazy("algebraic_pi_values"),
    inputs=_PI_INPUTS + ("xi",),
    summary="eq. (12) on the estimate of xi",
    gains=_PI_GAINS,
)
register_law(
    "calibrated-pi",
    _Lazy("calibrated_pi"),
    _Lazy("calibrated_pi_values"),
    inputs=_PI_INPUTS,
    summary="eq. (12) on the true xi (a reference)",
    gains=_PI_GAINS,
)
register_law(
    "nominal-pi",
    _Lazy("nominal_pi"),
    _Lazy("nominal_pi_values"),
    inputs=_PI_INPUTS,
    summary="eq. (12) on the prior xi0 for ever",
    gains=_PI_GAINS,
)
register_law(
    "transpose-jacobian",
    _Lazy("transpose_jacobian"),
    _Lazy("transpose_jacobian_values"),
    inputs={"kinematic": ("xs", "xsd", "q"), "dynamic": ("xs", "xsd", "q", "dq")},
    joint_space=True,
    summary="Kelly's fixed-camera regulator on the prior's angle",
    # None declared: its gains differ by model, and the dynamic law's Kv has
    # one a joint, which labels fixed at registration cannot name.
    gains={},
)
register_estimator(
    "paper",
    _Lazy("algebraic_identifier"),
    _Lazy("algebraic_values"),
    exact=True,
    summary="the paper's algebraic identifier",
)
register_estimator(
    "double-integral",
    _Lazy("algebraic_identifier"),
    _Lazy("algebraic_values"),
    exact=True,
    summary="the algebraic identifier, measurement under integrals only",
)
register_estimator(
    "gradient",
    _Lazy("gradient_estimator"),
    _Lazy("gradient_values"),
    summary="normalized gradient on swapping filters",
)
register_estimator(
    "rls",
    _Lazy("rls_estimator"),
    _Lazy("rls_values"),
    summary="recursive least squares with forgetting on swapping filters",
)
register_estimator(
    "least-squares",
    _Lazy("least_squares_estimator"),
    _Lazy("least_squares_values"),
    exact=True,
    summary="least squares of z on the integrated velocity",
)
