"""Inputs that would hang or lie are refused at once, and failures are told as they are.

Each refusal is checked to come before any simulation work (the integrators
are replaced by ones that fail the test if called) and within a wall-clock
bound generous for a loaded machine.
"""

from __future__ import annotations

import importlib
import math
import os
import re
import time

import numpy as np
import pytest

import visctrl as vc
from visctrl import ArmSpec, Scenario, ScenarioError, SimulationError, load_scenario
from visctrl.run.metrics import compute_metrics
from visctrl.scenario import bounds as bounds_module
from visctrl.scenario import sections as sections_module

simulate_module = importlib.import_module("visctrl.run.simulation")
piecewise = importlib.import_module("visctrl.run.piecewise")

PAPER_ARM = "[arm]\nlink_lengths = [0.3, 0.21]\n"

#: Wall-clock bound of a refusal (s): far above what it takes, for a loaded 2-core machine.
QUICK = 1.0


class _Timer:
    def __enter__(self):
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.elapsed = time.perf_counter() - self.start
        return False


def _forbidden(*args, **kwargs):
    raise AssertionError("work started before the input was refused")


@pytest.fixture
def no_work(monkeypatch):
    """Any integration or compiled run fails the test."""
    monkeypatch.setattr(simulate_module.ct, "input_output_response", _forbidden)
    monkeypatch.setattr(simulate_module, "_integrate", _forbidden)
    monkeypatch.setattr(vc.CompiledLoop, "run", _forbidden)


@pytest.fixture
def no_link_work(monkeypatch, no_work):
    """Building an arm's kinematics fails the test too."""
    monkeypatch.setattr(sections_module, "kinematics_functions", _forbidden)


def _refused(call, key: str, *args, **kwargs) -> str:
    with _Timer() as timer, pytest.raises(ScenarioError) as info:
        call(*args, **kwargs)
    message = str(info.value)
    assert message.startswith(key), message
    assert "\n" not in message
    assert timer.elapsed < QUICK, f"refused after {timer.elapsed:.2f} s"
    return message


def _write(tmp_path, text: str, name: str = "scenario.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- files
@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_dev_zero_is_not_read(no_work):
    message = _refused(load_scenario, "/dev/zero:", "/dev/zero")
    assert "not a regular file" in message


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs here")
def test_fifo_is_not_waited_on(tmp_path, no_work):
    fifo = tmp_path / "scenario.toml"
    os.mkfifo(fifo)
    message = _refused(load_scenario, f"{fifo}:", fifo)
    assert "FIFO" in message


def test_directory_is_not_a_regular_file(tmp_path, no_work):
    assert "directory" in _refused(load_scenario, f"{tmp_path}:", tmp_path)


def test_oversized_file(tmp_path, no_work):
    path = _write(tmp_path, PAPER_ARM + "# padding\n" * 200_000)
    assert "larger than" in _refused(load_scenario, f"{path}:", path)


def test_file_size_limit_can_be_raised(tmp_path, monkeypatch):
    path = _write(tmp_path, PAPER_ARM + "# padding\n" * 200_000)
    monkeypatch.setenv("VISCTRL_LIMITS", "max_file_bytes=4e6")
    assert load_scenario(path).arm.link_lengths == (0.3, 0.21)


@pytest.mark.parametrize(
    "value",
    [
        pytest.param("[" * 5000 + "]" * 5000, id="arrays"),
        pytest.param("{a = " * 5000 + "1" + "}" * 5000, id="inline-tables"),
    ],
)
def test_deep_nesting_that_tomllib_cannot_read(tmp_path, no_work, value):
    path = _write(tmp_path, f"x = {value}\n" + PAPER_ARM)
    assert "nested too deep" in _refused(load_scenario, f"{path}:", path)


def test_nesting_beyond_the_depth_limit(tmp_path, no_work):
    path = _write(tmp_path, "[arm]\nlink_lengths = " + "[" * 30 + "0.3" + "]" * 30 + "\n")
    assert "nested more than" in _refused(load_scenario, f"{path}:", path)


_DIGITS = "1" * 5000  # Python reads at most 4300 digits of a decimal integer


@pytest.mark.parametrize(
    ("text", "key"),
    [
        (PAPER_ARM + f"[camera]\nseed = {_DIGITS}\n", "camera.seed"),
        (f"[arm]\nlink_lengths = [0.3, 0.21]\nq0 = [\n  2.0,\n  {_DIGITS},\n]\n", "arm.q0"),
        (PAPER_ARM + f"# {_DIGITS}\n[camera]\nseed = 1{'0_' * 4400}0\n", "camera.seed"),
    ],
    ids=["a key", "a list over lines", "after a comment"],
)
def test_an_integer_longer_than_python_reads_is_named_by_its_key(tmp_path, no_work, text, key):
    path = _write(tmp_path, text)
    message = _refused(load_scenario, f"{key}: an integer of ", path)
    assert "digits, more than the 4300 that Python reads" in message and "line " in message


def test_long_values_are_cut_in_messages(no_work):
    message = _refused(ArmSpec, "arm.q0[0]:", q0=([[0.1] * 10_000], 0.5))
    assert len(message) < 200


# ----------------------------------------------------------------------------- limits
def test_too_many_output_steps(tmp_path, no_work):
    path = _write(tmp_path, PAPER_ARM + "[simulation]\nduration = 1e9\n")
    message = _refused(load_scenario, "simulation.dt:", path)
    assert "max_steps" in message and "VISCTRL_LIMITS" in message


@pytest.mark.parametrize("links", [1000, 2_000_000])
def test_too_many_links_refused_before_per_link_work(no_link_work, links):
    lengths = [0.1] * links
    message = _refused(ArmSpec, "arm.link_lengths:", link_lengths=lengths, q0=lengths)
    assert f"{links} links" in message and "max_links" in message


def test_too_many_links_in_a_file(tmp_path, no_link_work):
    text = "[arm]\nlink_lengths = [" + ", ".join(["0.01"] * 1000) + "]\n"
    _refused(load_scenario, "arm.link_lengths:", _write(tmp_path, text))


def test_too_many_values_of_any_list(no_work):
    _refused(vc.RobotSpec, "robot.kp:", kp=[1.0] * 100_000)


@pytest.mark.parametrize("period", [1e-6, 1e-300, 0.009])
def test_reference_faster_than_the_output_step(no_work, period):
    message = _refused(Scenario.paper().replace, "reference.period:", reference={"period": period})
    assert "simulation.dt" in message


def test_reference_period_of_ten_steps_is_accepted():
    assert Scenario.paper().replace(reference={"period": 0.01}).reference.period == 0.01


@pytest.mark.parametrize("lengths", [(1e300, 1e300), (1e308, 1e308), (2e3, 0.21)])
def test_non_physical_link_lengths(no_link_work, lengths):
    message = _refused(ArmSpec, "arm.link_lengths[0]:", link_lengths=lengths)
    assert "max_length" in message


def test_limits_raised_from_python():
    previous = bounds_module.set_limits(max_steps=10_000_000)
    try:
        assert bounds_module.limits().max_steps == 10_000_000
        assert vc.SimulationSpec(duration=5000.0).duration == 5000.0
    finally:
        bounds_module.set_limits(previous)
    with pytest.raises(ScenarioError, match=r"^simulation\.dt:"):
        vc.SimulationSpec(duration=5000.0)


def test_limits_raised_from_the_environment(monkeypatch):
    monkeypatch.setenv("VISCTRL_LIMITS", "max_links=30, max_steps=1e7")
    lim = bounds_module.limits()
    assert lim.max_links == 30 and lim.max_steps == 10_000_000
    assert isinstance(lim.max_steps, int)
    n = 25
    arm = ArmSpec(link_lengths=(0.04,) * n, q0=tuple(np.linspace(0.3, 0.5, n)))
    assert arm.n == n


def test_a_block_of_checks_reads_the_limits_once(monkeypatch):
    import threading

    monkeypatch.setenv("VISCTRL_LIMITS", "max_links=30")
    with bounds_module.limits_read_once():
        monkeypatch.setenv("VISCTRL_LIMITS", "max_links=40")
        with bounds_module.limits_read_once():  # nested: the outer reading
            assert bounds_module.limits().max_links == 30
        other = []
        thread = threading.Thread(target=lambda: other.append(bounds_module.limits().max_links))
        thread.start()
        thread.join(timeout=10.0)
        assert other == [40]  # another thread reads for itself
        assert bounds_module.limits().max_links == 30
    assert bounds_module.limits().max_links == 40  # read again after the block
    # A scenario's replace is such a block; its checks see the limits in force.
    monkeypatch.setenv("VISCTRL_LIMITS", "max_links=3")
    with pytest.raises(ScenarioError, match=r"^arm\.link_lengths: .*more than 3"):
        Scenario.paper().replace(arm={"link_lengths": (0.1,) * 4, "q0": (0.5,) * 4})


@pytest.mark.parametrize("text", ["max_links", "max_links=many", "speed=3", "max_links=-1"])
def test_malformed_limits_variable(monkeypatch, text):
    monkeypatch.setenv("VISCTRL_LIMITS", text)
    with pytest.raises(ScenarioError, match=r"^VISCTRL_LIMITS:"):
        Scenario.paper()


# ----------------------------------------------------------------------------- types
@pytest.mark.parametrize(
    "value, kind",
    [({0.3, 0.21}, "set"), (frozenset({0.3, 0.21}), "set"), ({0.3: 1, 0.21: 2}, "mapping")],
)
def test_unordered_lengths_are_refused(no_link_work, value, kind):
    assert kind in _refused(ArmSpec, "arm.link_lengths:", link_lengths=value)


def test_set_of_gains_is_refused(no_work):
    _refused(vc.ControllerSpec, "controller.k1:", k1={10.0, 20.0})


def test_simulate_takes_a_path(tmp_path):
    path = _write(tmp_path, PAPER_ARM + "[simulation]\nduration = 0.05\n")
    for given in (path, str(path)):
        r = vc.simulate(given)
        assert r.time.size == 51 and r.scenario.simulation.duration == 0.05


def test_simulate_refuses_other_types(no_work):
    with pytest.raises(TypeError, match=r"^scenario: expected a Scenario or the path"):
        vc.simulate({"arm": {"link_lengths": [0.3, 0.21]}})


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"inputs": [np.zeros(6)]}, TypeError, r"^inputs: expected a mapping of input labels"),
        ({"inputs": "noise[0]"}, TypeError, r"^inputs: expected a mapping"),
        ({"inputs": {"noise[0]": ["a"] * 6}}, TypeError, r"^inputs: 'noise\[0\]' needs numbers"),
        ({"inputs": {"noise[0]": [[1.0, 2.0], 3.0]}}, TypeError, r"^inputs: 'noise\[0\]' needs"),
        ({"backend": 5}, ValueError, r"^backend: expected one of control, fused, compiled, got 5"),
        ({"backend": "fast"}, ValueError, r"^backend: expected one of"),
    ],
)
def test_simulate_names_the_argument_it_refuses(no_work, kwargs, error, match):
    s = Scenario.paper().replace(camera={"frame_rate": 100.0}, simulation={"duration": 0.05})
    with pytest.raises(error, match=match) as info:
        vc.simulate(s, **kwargs)
    assert "\n" not in str(info.value)


def test_a_continuous_loop_takes_no_inputs_of_any_kind(no_work):
    with pytest.raises(TypeError, match=r"^inputs: expected a mapping"):
        vc.simulate(Scenario.paper(), inputs=[1.0])


def test_simulate_of_a_bad_file_is_a_scenario_error(tmp_path, no_work):
    with pytest.raises(ScenarioError, match=r"^arm\.link_lengths\[0\]:"):
        vc.simulate(_write(tmp_path, "[arm]\nlink_lengths = [1e300, 1e300]\n"))


# ----------------------------------------------------------------------------- overflow
@pytest.mark.parametrize(
    "changes, key",
    [
        ({"camera": {"image_center": (1e300, 1e300)}}, r"camera\.image_center\[0\]"),
        ({"camera": {"image_center": (1e12, 1e12)}}, r"camera\.image_center"),
        ({"camera": {"scale": 1e-300}}, r"camera\.scale"),
        ({"camera": {"scale": 1e300}}, r"camera\.scale"),
        ({"camera": {"scale": 1e12, "optical_axis": (1e3, 0.0)}}, r"camera\.optical_axis"),
        ({"camera": {"scale": 1e15}}, r"camera\.scale"),
        ({"reference": {"period": 1e-300}}, r"reference\.period"),
        ({"controller": {"k1": (1e300, 1e300)}}, r"controller\.k1\[0\]"),
        ({"controller": {"k0": (1.0, 1e10)}}, r"controller\.k0\[1\]"),
        ({"robot": {"kp": (1e300, 1.0)}}, r"robot\.kp\[0\]"),
        ({"identifier": {"prior_alpha": -1e300}}, r"identifier\.prior_alpha"),
        ({"identifier": {"prior_alpha": -1e-300}}, r"identifier\.prior_alpha"),
        ({"identifier": {"p0": 1e300}}, r"identifier\.p0"),
        ({"arm": {"masses": (1e300, 1.0)}}, r"arm\.masses\[0\]"),
    ],
)
def test_values_that_overflow_a_run_are_refused(no_work, changes, key):
    with _Timer() as timer, pytest.raises(ScenarioError, match=rf"^{key}:") as info:
        Scenario.paper().replace(**changes)
    assert "\n" not in str(info.value)
    assert timer.elapsed < QUICK


def test_direct_camera_bounds(no_work):
    _refused(vc.CameraSpec, "camera.alpha:", alpha=-1e300)
    _refused(vc.CameraSpec, "camera.alpha:", alpha=-1e-300)
    _refused(vc.CameraSpec, "camera.beta[1]:", alpha=-400.0, beta=(0.0, 1e300))
    # |alpha| and beta each within bounds, the image of the reach beyond them.
    camera = vc.CameraSpec(alpha=-1e12, beta=(0.0, 9e11))
    assert "reach" in _refused(Scenario, "camera.alpha:", camera=camera)


def test_screen_reference_bounds(no_work):
    ref = sections_module.ReferenceSpec
    _refused(ref, "reference.center[0]:", frame="screen", center=(1e300, 0.0), radius=1.0)
    _refused(ref, "reference.radius:", frame="screen", center=(0.0, 0.0), radius=1e300)


def _message_key(err: Exception) -> str:
    return str(err).split(":", 1)[0]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the overflow, in solve_ivp
@pytest.mark.parametrize("backend", ["control", "compiled"])
@pytest.mark.parametrize(
    "changes, key",
    [
        ({"arm": {"masses": (1e-300, 1e-300), "inertias": (0.0, 0.0)}}, "arm.masses[0]"),
        ({"arm": {"dq0": (1e200, 0.0)}}, "arm.dq0[0]"),
    ],
)
def test_failure_at_the_start_names_the_key(backend, changes, key):
    s = Scenario.paper("dynamic").replace(simulation={"duration": 0.1}, **changes)
    with pytest.raises((SimulationError, ScenarioError)) as info:
        vc.simulate(s, backend=backend)
    message = str(info.value)
    assert _message_key(info.value) == key, message
    assert "at t = 0" in message and "arm block" in message
    assert "\n" not in message
    partial = getattr(info.value, "partial", None)
    if partial is not None:
        assert partial.time.size <= 1


def test_compiled_run_too_stiff_for_its_steps_is_refused_before_it_runs(no_work):
    s = Scenario.paper(backend="compiled").replace(
        controller={"k1": (1e9, 1e9)}, simulation={"duration": 0.2}
    )
    with pytest.raises(ScenarioError, match=r"^simulation\.substeps:.*max_rk4_steps"):
        vc.simulate(s)


def test_explicit_substeps_beyond_the_limit(no_work):
    _refused(vc.SimulationSpec, "simulation.substeps:", substeps=10**6)


def _signals(n: int = 11) -> tuple[np.ndarray, dict]:
    t = np.linspace(0.0, 1.0, n)
    zero = np.zeros_like(t)
    sig = {
        "xs[0]": t.copy(),
        "xs[1]": zero.copy(),
        "xsd[0]": zero.copy(),
        "xsd[1]": zero.copy(),
        "xi[0]": zero - 400,
        "xi[1]": zero.copy(),
    }
    return t, sig


@pytest.mark.parametrize("name, value", [("xs[0]", np.inf), ("xi[1]", np.nan)])
def test_metrics_of_non_finite_signals_are_not_results(name, value):
    t, sig = _signals()
    sig[name][7:] = value
    with pytest.raises(SimulationError, match=rf"^metrics: {re.escape(name)} .* t = 0\.7000 s"):
        compute_metrics(t, sig, Scenario.paper(), wall_s=0.0, backend="control")
    t, sig = _signals()
    m = compute_metrics(t, sig, Scenario.paper(), wall_s=0.0, backend="control")
    assert math.isfinite(m["err_final"])


def test_non_finite_signals_of_a_run_end_it(monkeypatch):
    real = simulate_module._integrate

    def overflowing(*args, **kwargs):
        t, signals, states = real(*args, **kwargs)
        signals["u[0]"] = signals["u[0]"].copy()
        signals["u[0]"][30:] = np.inf
        return t, signals, states

    monkeypatch.setattr(simulate_module, "_integrate", overflowing)
    s = Scenario.paper().replace(simulation={"duration": 0.05})
    with pytest.raises(SimulationError, match=r"^u\[0\] became NaN or infinite at t = 0\.0300 s"):
        vc.simulate(s)


# ----------------------------------------------------------------------------- partial runs
SINGULAR = {"reference": {"shape": "point", "center": (-0.05, -0.35)}}


def _failure_time(message: str) -> float:
    found = re.search(r"(?:at|between) t = (\d+\.\d+)", message)
    assert found, message
    return float(found.group(1))


@pytest.mark.parametrize("backend", ["control", "fused", "compiled"])
def test_failed_run_keeps_its_signals_up_to_the_failure(backend):
    s = Scenario.paper().replace(simulation={"duration": 1.0}, **SINGULAR)
    dt = s.simulation.dt
    with pytest.raises(SimulationError, match="singular") as info:
        vc.simulate(s, backend=backend)
    failed = _failure_time(str(info.value))
    partial = info.value.partial
    assert 0.02 < failed < 0.5
    assert partial.time[-1] <= failed + 1e-12
    assert failed - partial.time[-1] <= 2 * dt + 1e-12
    assert_on_grid = np.allclose(partial.time, np.arange(partial.time.size) * dt, atol=1e-12)
    assert assert_on_grid
    assert partial.signals["xs[0]"].size == partial.time.size
    assert np.all(np.isfinite(partial.signals["xs[0]"]))
    # The metrics speak of the stretch that was run, to the failure.
    err = vc.tracking_error(partial.signals)
    assert partial.metrics["err_final"] == pytest.approx(err[-1], rel=1e-12)


def test_the_halves_of_a_failed_piece_join_the_first_run():
    s = Scenario.paper().replace(simulation={"duration": 1.0}, **SINGULAR)
    with pytest.raises(SimulationError) as info:
        vc.simulate(s)
    partial = info.value.partial
    k = partial.time.size
    good = vc.simulate(s.replace(simulation={"duration": round((k - 1) * 1e-3, 6)}))
    assert good.time.size == k
    np.testing.assert_allclose(
        partial.signals["xs[0]"], good.signals["xs[0]"], rtol=1e-6, atol=1e-6
    )


# ----------------------------------------------------------------------------- segments
def _old_segments(grid, switches, chunk=0.5):
    """The quadratic splitting the linear one replaced, as the reference."""
    tol = 1e-9 * max(1.0, abs(grid[-1]))

    def snap(t):
        k = int(np.argmin(np.abs(grid - t)))
        return grid[k] if abs(grid[k] - t) <= tol else t

    cuts = {grid[0], grid[-1]}
    cuts.update(snap(s) for s in switches if grid[0] + tol < s < grid[-1] - tol)
    edge = grid[0] + chunk
    while edge < grid[-1] - tol:
        cuts.add(snap(grid[int(np.argmin(np.abs(grid - edge)))]))
        edge += chunk
    cuts = sorted(cuts)
    pieces = []
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:], strict=True)):
        inner = grid[(grid > a + tol) & (grid < b - tol)]
        times = np.concatenate([[a], inner, [b]])
        keep = np.ones(times.size, dtype=bool)
        keep[0] = bool(np.any(np.abs(grid - a) <= tol))
        keep[-1] = i == len(cuts) - 2
        pieces.append((times, keep))
    return pieces


GRIDS = [(6.0, 1e-3), (1.0, 0.1), (3.0, 0.7), (0.1, 1e-3), (5.0, 0.25), (10.0, 0.5), (1.3, 0.01)]


@pytest.mark.parametrize("duration, dt", GRIDS)
@pytest.mark.parametrize(
    "switches",
    [[], [0.0, 0.003], [0.5, 1.0], [0.25 + 1e-12, 0.0035, 0.0035, 100.0], [0.1234567, 0.77]],
)
def test_segments_as_before(duration, dt, switches):
    grid = np.linspace(0.0, duration, round(duration / dt) + 1)
    new, old = piecewise._segments(grid, switches), _old_segments(grid, switches)
    assert len(new) == len(old)
    for (t_new, k_new), (t_old, k_old) in zip(new, old, strict=True):
        np.testing.assert_array_equal(t_new, t_old)
        np.testing.assert_array_equal(k_new, k_old)


def test_segments_of_random_grids_as_before():
    rng = np.random.default_rng(7)
    for _ in range(100):
        grid = np.sort(rng.uniform(0.0, rng.uniform(0.01, 5.0), rng.integers(2, 300)))
        switches = [*rng.choice(grid, 2), *rng.uniform(grid[0], grid[-1], 2)]
        new, old = piecewise._segments(grid, switches), _old_segments(grid, switches)
        assert [len(t) for t, _ in new] == [len(t) for t, _ in old]
        for (t_new, k_new), (t_old, k_old) in zip(new, old, strict=True):
            np.testing.assert_array_equal(t_new, t_old)
            np.testing.assert_array_equal(k_new, k_old)


def test_segments_of_long_steps_end():
    # duration = 1e9, dt = 1e3 once looped for ever (0.5 s added to 1e9); here 1e5 steps.
    grid = np.linspace(0.0, 1e8, 100_001)
    with _Timer() as timer:
        pieces = piecewise._segments(grid, [0.0, 0.003])
    assert len(pieces) == 100_000
    assert timer.elapsed < 5 * QUICK


def test_segments_are_linear():
    # 30,000 one-step pieces once took seconds (every piece scanned the grid).
    grid = np.linspace(0.0, 30_000.0, 30_001)
    with _Timer() as timer:
        pieces = piecewise._segments(grid, [0.0, 0.003])
    assert len(pieces) == 30_001  # and the switch at 0.003 s
    assert timer.elapsed < QUICK
    np.testing.assert_array_equal(np.concatenate([t[k] for t, k in pieces]), grid)


def test_segments_of_a_single_time():
    assert piecewise._segments(np.array([0.0]), [0.0]) == []


_SHORT_T = np.linspace(0.0, 0.01, 11)


@pytest.mark.parametrize(
    "call, error, match",
    [
        # The factories name the argument given the wrong thing (swapped, say).
        (
            lambda: vc.camera(vc.ArmSpec(), vc.CameraSpec()),
            TypeError,
            r"^spec: expected a CameraSpec",
        ),
        (lambda: vc.pi_controller("fast"), TypeError, r"^spec: expected a ControllerSpec"),
        (lambda: vc.joint_pd(vc.ArmSpec()), TypeError, r"^robot: expected a RobotSpec"),
        (lambda: vc.reference(None, vc.ArmSpec()), TypeError, r"^camera: expected a CameraSpec"),
        (lambda: vc.estimator("rls"), TypeError, r"^spec: expected an IdentifierSpec"),
        (lambda: vc.algebraic_identifier(z_ref=(1, 2, 3)), ScenarioError, r"^z_ref: expected 2"),
        (lambda: vc.kinematic_loop("paper"), ScenarioError, r"^paper: no such scenario file"),
        (
            lambda: vc.initial_state(vc.kinematic_loop(), [1, 2]),
            TypeError,
            r"^x0: expected a mapping",
        ),
        (lambda: vc.initial_state(vc.kinematic_loop(), {"arm": "abc"}), TypeError, r"^x0: 'arm'"),
        # A compiled run's vectors and a simulation's settings are checked first.
        (lambda: _compiled().run(_SHORT_T, p=np.zeros(3)), ValueError, r"^p: expected \d+ values"),
        (
            lambda: _compiled().run(_SHORT_T, x0=[math.nan] * 11),
            ValueError,
            r"^x0: expected finite",
        ),
        (
            lambda: _compiled().run(_SHORT_T, inputs=np.zeros((2, 3))),
            ValueError,
            r"^inputs: expected shape",
        ),
        (lambda: _compiled().run(_SHORT_T[None]), ValueError, r"^time: expected a 1-D array"),
        (
            lambda: vc.simulate_loop(vc.kinematic_loop(), _SHORT_T, method="foo"),
            ValueError,
            r"^method:",
        ),
        (lambda: vc.simulate_loop(vc.kinematic_loop(), _SHORT_T, rtol=-1), ValueError, r"^rtol:"),
        (
            lambda: vc.simulate_loop(vc.kinematic_loop(), _SHORT_T[::-1]),
            ValueError,
            r"^time: expected increasing",
        ),
        (
            lambda: vc.simulate_loop(vc.kinematic_loop(), _SHORT_T, x0=[0.0]),
            ValueError,
            r"^x0: expected 11",
        ),
    ],
)
def test_bad_arguments_to_the_library_name_themselves(call, error, match):
    with pytest.raises(error, match=match):
        call()


def _compiled():
    from visctrl.run.batch import compiled_for

    return compiled_for(Scenario.paper().replace(simulation={"duration": 0.01}))


def test_one_gain_is_every_axis_where_their_count_is_known():
    # As PILaw(10.0, 25.0, dt) takes it: the scenario, for_law and JointPD alike.
    assert vc.ControllerSpec(k1=4.0, k0=0).k1 == (4.0, 4.0)
    assert vc.ControllerSpec(k1=4.0, k0=0).k0 == (0.0, 0.0)
    a = vc.for_law("algebraic-pi", 1e-3, k1=4.0, k0=2.0)
    b = vc.for_law("algebraic-pi", 1e-3, k1=[4.0, 4.0], k0=[2.0, 2.0])
    pi = vc.PILaw(4.0, 2.0, 1e-3)
    args = (0.0, 101 + 52j, 100 + 50j, 0j, -400 + 30j)
    assert a.update(*args) == b.update(*args) == pi.update(*args) != 0
    one, each = vc.JointPD(1e-3, kp=90.0, kv=9.0), vc.JointPD(1e-3, kp=(90, 90), kv=(9, 9))
    np.testing.assert_array_equal(
        one.update((2.0, -1.5), (0.1, 0.0), 0.01 + 0j),
        each.update((2.0, -1.5), (0.1, 0.0), 0.01 + 0j),
    )
    # Checked as one: its key, not an axis.
    with pytest.raises(vc.ScenarioError, match=r"^controller\.k1: must be > 0, got -1"):
        vc.ControllerSpec(k1=-1.0)
    with pytest.raises(vc.ScenarioError, match=r"^controller\.k1: .*got True"):
        vc.ControllerSpec(k1=True)
    # The robot's gains are per joint, whose count the arm gives.
    with pytest.raises(vc.ScenarioError, match=r"^robot\.kp: expected a list of numbers, one per"):
        vc.RobotSpec(kp=100.0)
