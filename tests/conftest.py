"""Shared helpers for the tests."""

import numpy as np
import pytest

import visctrl as vc

#: A short kinematic scenario file's text (the paper's arm, 0.2 s).
SHORT = "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n"


def scenario_file(folder, text=SHORT):
    """``folder/s.toml`` holding ``text``."""
    f = folder / "s.toml"
    f.write_text(text)
    return f


def xi_hat(result):
    """Identified xi as a complex array."""
    return result.signals["xi[0]"] + 1j * result.signals["xi[1]"]


def rel_xi_error(result):
    """|xi_hat - xi| / |xi| at every output time."""
    xi = result.scenario.camera.xi
    return np.abs(xi_hat(result) - xi) / abs(xi)


@pytest.fixture(scope="session")
def paper_kinematic_short():
    """The paper's kinematic case over 2 s."""
    return vc.simulate(vc.Scenario.paper().replace(simulation={"duration": 2.0}))
