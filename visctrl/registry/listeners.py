"""Whatever keeps something built from a registry entry hears when the entry changes.

A compiled loop, a cached block definition or a plant's Jacobian is built
from the entries its scenario names; when an entry is registered again or
removed, the registry calls each listener, which drops what it built from it
(:func:`~visctrl.registry.on_change`).  The registry reaches into no other module to do so.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["on_change", "off_change", "forget"]

_LISTENERS: list[Callable[[str, str], None]] = []


def on_change(callback: Callable[[str, str], None]) -> Callable[[str, str], None]:
    """Call ``callback(kind, name)`` after every registration or removal.

    ``kind`` is ``"law"`` or ``"estimator"``.  What keeps something built
    from an entry (the compiled loops of ``visctrl.run.batch``) drops it
    there, so that a name registered again is built again.  Returns
    ``callback`` (it can decorate).

    Parameters
    ----------
    callback : callable
        Called with the kind and the name.

    Examples
    --------
    >>> seen = []
    >>> listener = on_change(lambda kind, name: seen.append((kind, name)))
    >>> from visctrl.registry import register_law, unregister_law
    >>> _ = register_law("my-law", "x:y", "x:z", inputs=("xs",))
    >>> unregister_law("my-law")
    >>> off_change(listener)
    >>> seen
    [('law', 'my-law'), ('law', 'my-law')]
    """
    if not callable(callback):
        raise TypeError(f"callback: expected a callable, got {callback!r}")
    if callback not in _LISTENERS:
        _LISTENERS.append(callback)
    return callback


def off_change(callback: Callable[[str, str], None]) -> None:
    """Stop calling ``callback`` (:func:`~visctrl.registry.on_change`); one never added is ignored.

    Parameters
    ----------
    callback : callable
        A listener given to :func:`~visctrl.registry.on_change`.
    """
    if callback in _LISTENERS:
        _LISTENERS.remove(callback)


def forget(cache: dict, name: str) -> None:
    """Drop from ``cache`` every key that holds ``name`` (in tuples, at any depth).

    For a listener of :func:`~visctrl.registry.on_change` whose cache is keyed by scenario
    structures, which hold the law's and the estimator's names.

    Parameters
    ----------
    cache : dict
        The cache, changed in place.
    name : str
        A law's or an estimator's name.

    Examples
    --------
    >>> cache = {(("a", 1), "my-law"): 1, ("a", "rls"): 2}
    >>> forget(cache, "my-law")
    >>> cache
    {('a', 'rls'): 2}
    """

    def holds(key) -> bool:
        if isinstance(key, tuple):
            return any(holds(k) for k in key)
        return isinstance(key, str) and key == name

    for key in [k for k in cache if holds(k)]:
        cache.pop(key, None)


def changed(kind: str, name: str) -> None:
    """Tell every listener that the ``kind`` entry ``name`` was registered or removed.

    Parameters
    ----------
    kind : {'law', 'estimator'}
        The table.
    name : str
        The entry's name.
    """
    for callback in tuple(_LISTENERS):
        callback(kind, name)
