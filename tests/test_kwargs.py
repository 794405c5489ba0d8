"""Every public function that takes ``**kwargs`` refuses a keyword it does not know.

As python-control's ``control/tests/kwargs_test.py`` does for its own
package: a misspelt keyword that is swallowed silently leaves the caller
thinking an option took effect.  Each public function, constructor and
method that takes ``**kwargs`` (``tests/_public.py`` says which are public)
has a call here that passes an unknown keyword and must raise a
``TypeError`` naming it, unless its keywords are data, any name being valid
(:data:`FREE`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from _public import public_objects, takes_keywords

import visctrl
from visctrl.backends.jit import compiled_or_virtual
from visctrl.sampled import sampled
from visctrl.scenario import limits, set_limits, spec_arg

#: An unknown keyword, as a caller might misspell one.
UNKNOWN = {"not_a_keyword": 1}


def _result() -> visctrl.Result:
    return visctrl.Result(np.array([0.0, 1.0]), {"xs[0]": np.array([0.0, 1.0])})


def _function() -> ca.Function:
    x = ca.SX.sym("x")
    return ca.Function("f", [x], [2 * x])


def _limits_unchanged():
    before = limits()
    try:
        set_limits(**UNKNOWN)
    finally:
        assert limits() == before, "a refused change changed the limits"


#: One call per function with ``**kwargs``, passing :data:`UNKNOWN`.
CALLS = {
    "Result.plot": lambda: _result().plot(**UNKNOWN),
    "compiled_or_virtual": lambda: compiled_or_virtual(_function(), **UNKNOWN),
    "sampled": lambda: sampled(visctrl.reference(), 0.01, **UNKNOWN),
    "set_limits": _limits_unchanged,
    "spec_arg": lambda: spec_arg(None, visctrl.ArmSpec, "arm", **UNKNOWN),
    "Scenario.replace": lambda: visctrl.Scenario().replace(**UNKNOWN),
    "FrameLaw.update": lambda: visctrl.PILaw(10.0, 25.0, 0.01).update(0.0, 0j, **UNKNOWN),
    # The class's update (a servo whose inputs are identifiers takes a generated one).
    "FrameServo.update": lambda: visctrl.FrameServo.update(
        visctrl.FrameServo(visctrl.AlgebraicIdentifier(), visctrl.PILaw(1.0, 1.0, 0.01)),
        0.0,
        0j,
        **UNKNOWN,
    ),
    "RegisteredEstimator": lambda: visctrl.realtime.RegisteredEstimator("paper", **UNKNOWN),
    "RegisteredLaw": lambda: visctrl.realtime.RegisteredLaw("algebraic-pi", 0.01, **UNKNOWN),
    "for_estimator": lambda: visctrl.for_estimator("rls", 0.01, **UNKNOWN),
    "for_law": lambda: visctrl.for_law("broyden-pi", 0.01, **UNKNOWN),
    "MujocoSpec.replace": lambda: visctrl.MujocoSpec().replace(**UNKNOWN),
    "MujocoResult": lambda: visctrl.MujocoResult(
        np.array([0.0, 1.0]), {"xs[0]": np.array([0.0, 1.0])}, run=None, **UNKNOWN
    ),
}

#: Functions whose keywords are data: any name is valid.
FREE = {
    "ResultFolder.note": "the fields written to status.json",
    "ResultFolder.finish": "the fields written to status.json",
}


@pytest.mark.parametrize("name", sorted(CALLS))
def test_an_unknown_keyword_is_a_type_error_naming_it(name):
    with pytest.raises(TypeError, match="not_a_keyword"):
        CALLS[name]()


def test_every_function_with_kwargs_has_a_call_here():
    public = {name for name, obj in public_objects().items() if takes_keywords(obj)}
    assert sorted(public - set(CALLS) - set(FREE)) == [], "no call here for these"
    assert sorted((set(CALLS) | set(FREE)) - public) == [], "not public, or no **kwargs any more"
    assert set(CALLS).isdisjoint(FREE)
