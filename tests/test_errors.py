"""visctrl.errors: one exception per kind of failure, each also the built-in a caller catches."""

import inspect

import pytest

import visctrl
from visctrl import errors

#: Each exception and the built-in exception it also is.
BUILTIN = {
    "ScenarioError": ValueError,
    "UsageError": ValueError,
    "SimulationError": RuntimeError,
    "TuneError": ValueError,
    "SolverError": RuntimeError,
    "OutputError": OSError,
    "CacheError": RuntimeError,
    "ClusterError": ConnectionError,
    "ResultFolderError": ValueError,
    "AlgebraicLoopError": ValueError,
}


def _classes() -> dict[str, type]:
    return {
        name: obj
        for name, obj in vars(errors).items()
        if inspect.isclass(obj) and obj.__module__ == errors.__name__
    }


def test_every_exception_of_the_module_is_checked_here_and_exported():
    # A new kind of error gets its built-in here, or this fails.
    assert set(_classes()) == set(BUILTIN) | {"VisctrlError"}
    assert set(_classes()) <= set(errors.__all__)


@pytest.mark.parametrize("name", sorted(BUILTIN))
def test_every_exception_is_a_visctrl_error_and_its_builtin(name):
    cls = getattr(errors, name)
    assert issubclass(cls, errors.VisctrlError)
    assert issubclass(cls, BUILTIN[name])
    err = cls("key: bad value")
    assert isinstance(err, errors.VisctrlError) and isinstance(err, BUILTIN[name])
    assert str(err) == "key: bad value"
    assert getattr(visctrl, name) is cls  # importable as visctrl.X


def test_the_base_is_an_exception_of_no_builtin_kind():
    assert errors.VisctrlError.__mro__ == (errors.VisctrlError, Exception, BaseException, object)
    assert visctrl.VisctrlError is errors.VisctrlError


def test_only_usage_errors_are_usage_errors():
    # The command line exits 2 for these, 1 for the rest (visctrl.cli).
    usage = {name for name in BUILTIN if issubclass(getattr(errors, name), errors.UsageError)}
    assert usage == {"UsageError", "TuneError"}
