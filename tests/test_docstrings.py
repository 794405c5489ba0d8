"""Every public function and class documents each of its parameters (numpydoc).

As python-control's ``control/tests/docstrings_test.py`` does for its own
package: for each public function, class (its constructor) and public method
of a public class (``tests/_public.py`` says which those are), every
parameter of the signature has an entry in the docstring's numpydoc
``Parameters`` section, ``*args`` and ``**kwargs`` under those names (a
dataclass's fields in its ``Attributes`` section, as ``docs/conf.py`` reads
them for the API reference).
Docstrings are parsed with ``numpydoc.docscrape``, the parser of the Sphinx
extension that renders the API reference, so what passes here renders there.
"""

from __future__ import annotations

import dataclasses

import pytest
from _public import missing, public_objects, signature, spelled

PUBLIC = public_objects()


@pytest.mark.parametrize("name", sorted(PUBLIC))
def test_every_parameter_is_documented(name):
    obj = PUBLIC[name]
    gaps = missing(obj)
    params = [spelled(p) for p in signature(obj)]
    assert gaps is not None, f"{name}: no Parameters section for {params}"
    assert gaps == [], f"{name}: parameters not in its Parameters section: {gaps}"


def test_the_check_finds_an_undocumented_parameter():
    def documented(a: int, *args, b: int = 0, **kwargs) -> None:
        """Do nothing.

        Parameters
        ----------
        a, b : int
            Numbers.
        *args
            More numbers.
        **kwargs
            Options.
        """

    def half(a: int, b: int, **kwargs) -> None:
        """Do nothing.

        Parameters
        ----------
        a : int
            A number.
        kwargs : dict
            Options, not named as they are passed.
        """

    def bare(a: int) -> None:
        """Do nothing."""

    def none() -> None:
        """Do nothing."""

    @dataclasses.dataclass
    class Fields:
        """Two numbers.

        Attributes
        ----------
        a : int
            A number.
        """

        a: int
        b: int = 0

    assert missing(documented) == []
    assert missing(Fields) == ["b"]
    assert missing(half) == ["b", "**kwargs"]
    assert missing(bare) is None
    assert missing(none) == []
    assert len(PUBLIC) > 100 and {"simulate", "Scenario.replace", "Block.iosys"} <= set(PUBLIC)
