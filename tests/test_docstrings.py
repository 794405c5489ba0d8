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
from _public import cases, defined_under, missing, public_objects, signature, spelled

#: Subpackages being split or extended right now: their names are reported
#: through :data:`PENDING` rather than fixed here.
REORGANISED = ("scenario", "sampled", "plots", "cli", "run", "tuning", "realtime", "registry")

#: Temporary: public names defined in the subpackages being reorganised whose
#: docstrings leave out a parameter.  Their modules are being split and
#: extended; the docstrings are fixed, and this list cleared, once that has landed.
PENDING: set[str] = {
    "CameraSpec.xi_at",
    "Reductions.update",
    "Scenario.from_dict",
    "Scenario.paper",
    "Scenario.replace",
    "Scenario.task_path",
    "TuneProblem.objective_value",
    "TuneProblem.with_gains",
    "as_scenario",
    "camera_inputs",
    "check_seconds",
    "comparison_figures",
    "compiled_for",
    "frame_arrivals",
    "frame_counts",
    "frame_metrics",
    "held_options",
    "held_substeps",
    "limit_hint",
    "main",
    "metrics_from_values",
    "noise_figures",
    "plot_comparison",
    "plot_noise",
    "plot_run",
    "plot_sweep",
    "plot_tune",
    "run_figures",
    "sampled",
    "sampled_camera_values",
    "sampled_identifier_values",
    "sampled_plant",
    "sampled_reference",
    "scenario_vectors",
    "screen_velocity_error",
    "set_limits",
    "show_lost_frames",
    "spec_arg",
    "switch_times_of",
    "trapezoid",
    "tune_figures",
    "velocity_delay",
    "xi_error",
}
WHY_PENDING = "module being reorganised: its docstring is fixed after"

PUBLIC = public_objects()


@pytest.mark.parametrize("name", cases(PUBLIC, PENDING, WHY_PENDING))
def test_every_parameter_is_documented(name):
    obj = PUBLIC[name]
    gaps = missing(obj)
    params = [spelled(p) for p in signature(obj)]
    assert gaps is not None, f"{name}: no Parameters section for {params}"
    assert gaps == [], f"{name}: parameters not in its Parameters section: {gaps}"


def test_pending_lists_only_names_being_reorganised():
    unknown = sorted(PENDING - set(PUBLIC))
    assert unknown == [], f"PENDING names that are not public any more: {unknown}"
    elsewhere = sorted(n for n in PENDING if not defined_under(PUBLIC[n], REORGANISED))
    assert elsewhere == [], f"PENDING names outside the modules being reorganised: {elsewhere}"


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
