"""RK4 sub-steps with rotated stages: exact to rounding, and taken only where the series hold."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from numpy.testing import assert_allclose

import visctrl as vc
from visctrl.backends.compiled import jit_available
from visctrl.run.batch import compiled_for
from visctrl.sampled import rotated
from visctrl.sampled.held import discretise

LINKS = (0.3, 0.21)


def light_arm(duration: float = 6.0) -> vc.Scenario:
    """The paper's dynamic case at 60 Hz on 1 kg uniform links (hundreds of sub-steps a frame)."""
    arm = {
        "masses": (1.0, 1.0),
        "com_lengths": tuple(v / 2 for v in LINKS),
        "inertias": tuple(v**2 / 12 for v in LINKS),
    }
    return vc.Scenario.paper("dynamic").replace(
        camera={"frame_rate": 60.0}, arm=arm, simulation={"duration": duration}
    )


def pendulum(coupled: bool = False) -> vc.Block:
    """A forced pendulum whose ODE takes ``sin(x[0])`` (and ``cos`` where ``coupled``)."""
    t, ts, x, u, p = vc.blocks.block.symbols(2, 1, 1)
    pull = ca.cos(x[0]) * x[1] ** 2 if coupled else 0
    dx = ca.vertcat(x[1], -p[0] * ca.sin(x[0]) - 0.3 * x[1] + pull + ca.cos(40 * t) + u)
    return vc.Block(
        "pendulum", t=t, ts=ts, x=x, u=u, p=p, y=x, dx=dx, inputs=["u[0]"],
        outputs=["q[0]", "q[1]"], states=["q0", "q1"], params=["g"], p_values=[9.81],
        x0=[0.3, 0.0],
    )  # fmt: skip


def frame(block: vc.Block, x0, u0, tk: float = 0.04) -> np.ndarray:
    return np.array(block.dynamics_function(tk, tk, x0, [u0], [9.81])[0]).ravel()


def test_rotation_is_the_sine_and_cosine_of_the_sum_to_rounding():
    rng = np.random.default_rng(0)
    q = rng.uniform(-4, 4, 2000)
    d = rng.uniform(-1, 1, 2000) * rotated.DELTA_MAX
    qs, ds = ca.SX.sym("q"), ca.SX.sym("d")
    f = ca.Function("r", [qs, ds], list(rotated.rotate(ca.sin(qs), ca.cos(qs), ds)))
    s, c = (np.array(v).ravel() for v in f(q, d))
    # Within a few units in the last place of an O(1) value (libm's own
    # error and that of rounding q + d are of that size).
    assert np.abs(s - np.sin(q + d)).max() < 4.5e-16
    assert np.abs(c - np.cos(q + d)).max() < 4.5e-16
    # Beyond the bound the series leave out what matters: that is why a
    # frame that goes there is taken again.
    far = np.abs(np.array(f(1.0, 0.2)[0]).ravel()[0] - np.sin(1.2))
    assert far > 1e-12


def test_the_angles_found_are_those_whose_trigonometry_the_ode_takes():
    xv = ca.SX.sym("x", 2)
    ode = ca.Function("ode", [ca.SX.sym("tau"), xv], [ca.vertcat(xv[1], ca.sin(xv[0]) + 1)])
    assert rotated.direct_angles(ode, 1) == [0]
    plain = ca.Function("ode", [ca.SX.sym("tau"), xv], [ca.vertcat(xv[1], xv[0] ** 2)])
    assert rotated.direct_angles(plain, 1) == []
    both = ca.Function("ode", [xv], [ca.sin(xv[1]) * ca.cos(xv[0])])
    assert rotated.direct_angles(both, 0) == [0, 1]
    # The sine of a sum of entries is not an entry's: it stays a call.
    summed = ca.Function("ode", [xv], [ca.sin(xv[0] + xv[1])])
    assert rotated.direct_angles(summed, 0) == []


# 0.02 s frames of 400 sub-steps: 50 us each, short enough to be rotated.
DT, SUB = 0.02, 400


def both(block: vc.Block, substeps: int = SUB) -> tuple[vc.Block, vc.Block]:
    """``block`` sampled with plain sub-steps, and with rotated ones where they apply."""
    plain = discretise(block, DT, substeps=substeps)
    with rotated.rotated_stages():
        fast = discretise(block, DT, substeps=substeps)
    assert not rotated.active()
    return plain, fast


def substep_names(block: vc.Block) -> set[str]:
    fn = block.dynamics_function
    names = {f"{block.name}_substep", f"{block.name}_substep_rotated"}
    found = set()
    for name in names:
        try:
            fn.find_function(name)
        except RuntimeError:
            continue
        found.add(name)
    return found


@pytest.mark.parametrize("coupled", [False, True])
def test_a_rotated_frame_is_casadis_rk4_integrator_to_rounding(coupled):
    plain, fast = both(pendulum(coupled))
    assert "pendulum_substep_rotated" in substep_names(fast)
    assert substep_names(plain) == {"pendulum_substep"}
    rng = np.random.default_rng(3)
    for _ in range(5):
        x0, u0 = rng.normal(size=2), rng.normal()
        got, want = frame(fast, x0, u0), frame(plain, x0, u0)
        assert_allclose(got, want, rtol=2e-15, atol=2e-15)
        assert np.abs(got - x0).max() > 1e-3  # the frame moved it


def test_an_in_range_frame_is_the_rotated_sub_steps(monkeypatch):
    # With the rotation made wrong on purpose (every stage sees the start's
    # angle) the frame is off: it is the rotated sub-steps that it kept.
    monkeypatch.setattr(rotated, "rotate", lambda S, C, d: (S, C))
    plain, stale = both(pendulum(True))
    x0 = [0.3, 2.0]
    assert np.abs(frame(stale, x0, 0.4) - frame(plain, x0, 0.4)).max() > 1e-9


def test_a_frame_beyond_the_series_range_is_the_plain_frame_bit_for_bit(monkeypatch):
    # Were it kept, the wrong rotation would show: it is the plain frame instead.
    monkeypatch.setattr(rotated, "rotate", lambda S, C, d: (S, C))
    plain, fast = both(pendulum(True))
    # 50 us sub-steps: a joint at 400 rad/s moves 0.02 rad in one, past DELTA_MAX.
    for x0 in ([0.3, 400.0], [-1.0, -550.0]):
        assert np.array_equal(frame(fast, x0, 0.4), frame(plain, x0, 0.4))


def test_longer_sub_steps_stay_plain():
    # 0.5 ms sub-steps: a joint at 15.6 rad/s would send a frame to the plain
    # sub-steps again, so these are not rotated at all.
    assert 0.02 / 40 * rotated.MAX_RATE > rotated.DELTA_MAX
    plain, fast = both(pendulum(True), substeps=40)
    assert substep_names(fast) == substep_names(plain) == {"pendulum_substep"}


STIFF = "ignore:.*sub-steps:RuntimeWarning"


@pytest.mark.filterwarnings(STIFF)
def test_the_compiled_back_ends_own_loops_take_rotated_stages():
    sc = light_arm(0.1)
    substep = "arm_substep_rotated"
    with rotated.rotated_stages():
        assert vc.compile(vc.build_loop(sc), jit=False)._chunk().find_function(substep)
    with pytest.raises(RuntimeError):
        vc.compile(vc.build_loop(sc), jit=False)._chunk().find_function(substep)
    # The virtual machine keeps the plain sub-steps, which cost it less.
    with pytest.raises(RuntimeError):
        compiled_for(sc, jit=False)._run_step().find_function(substep)
    if jit_available():
        assert compiled_for(sc)._run_step().find_function(substep)


@pytest.mark.filterwarnings(STIFF)
@pytest.mark.skipif(not jit_available(), reason="no C compiler")
def test_a_stiff_sampled_loop_agrees_between_back_ends_to_rounding():
    sc = light_arm(1.0)
    a = vc.simulate(sc, backend="compiled")
    b = vc.simulate(sc)
    for key in ("xs[0]", "xs[1]", "tau[0]", "q[1]", "xi[0]"):
        scale = np.abs(b.signals[key]).max()
        assert np.abs(a.signals[key] - b.signals[key]).max() <= 1e-13 * scale, key
    assert np.abs(a.signals["q[0]"] - a.signals["q[0]"][0]).max() > 0.1  # the arm moved
