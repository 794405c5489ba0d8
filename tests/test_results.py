"""Results as python-control data: a TimeResponseData by name, plotted, and read back."""

from __future__ import annotations

import pickle

import control as ct
import matplotlib
import numpy as np
import pytest
from matplotlib import pyplot as plt

import visctrl as vc
from visctrl import Result, ResultFolderError, load_result
from visctrl import result as result_module
from visctrl.cli.app import main
from visctrl.io.writers import write_run

matplotlib.use("Agg")

#: The paper's arm over 0.2 s.
SHORT = "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n"

#: Metrics that time the run: a second run of the same scenario differs in them only.
_TIMINGS = {"wall_s", "setup_s"}


@pytest.fixture(scope="module")
def kinematic():
    return vc.simulate(vc.Scenario.paper().replace(simulation={"duration": 0.2}))


@pytest.fixture(scope="module")
def dynamic():
    return vc.simulate(vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.2}))


@pytest.fixture(autouse=True)
def _close_figures():
    yield
    plt.close("all")


def assert_same(a: Result, b: Result, *, timings: bool = True) -> None:
    """``a`` and ``b`` are one run: times, signals, states bit for bit, metrics, scenario."""
    np.testing.assert_array_equal(a.time, b.time)
    assert list(a.signals) == list(b.signals) and list(a.states) == list(b.states)
    for name in a.signals:
        np.testing.assert_array_equal(a.signals[name], b.signals[name], err_msg=name)
    for name in a.states:
        np.testing.assert_array_equal(a.states[name], b.states[name], err_msg=name)
    if timings:
        assert a.metrics == b.metrics
    else:
        drop = lambda m: {k: v for k, v in m.items() if k not in _TIMINGS}  # noqa: E731
        assert drop(a.metrics) == drop(b.metrics)
    assert a.scenario == b.scenario
    assert a.success == b.success


def test_simulate_returns_python_control_data_by_name(kinematic):
    r = kinematic
    assert isinstance(r, ct.TimeResponseData)
    assert r.output_labels == list(r.signals) and "xs[0]" in r.output_labels
    np.testing.assert_array_equal(r.outputs["xs[0]"], r.signals["xs[0]"])
    np.testing.assert_array_equal(r.outputs[["xi[0]", "xi[1]"]][1], r.signals["xi[1]"])
    assert r.x.shape == (len(r.states), r.time.size) and r.y.shape == (14, 201)
    np.testing.assert_array_equal(r.x[r.state_labels.index("arm_q[1]")], r.states["arm_q[1]"])
    t, signals, states = r
    assert t is r.time and set(signals) == set(r.signals) and set(states) == set(r.states)
    assert r[1].keys() == r.signals.keys() and len(r) == 3
    assert r.success and r.metrics["method"] == "DOP853" and r.scenario.simulation.duration == 0.2


def test_to_pandas_has_time_signals_and_states(kinematic):
    pytest.importorskip("pandas")
    df = kinematic.to_pandas()
    assert list(df.columns) == ["time", *kinematic.signals, *kinematic.states]
    np.testing.assert_array_equal(df["q[1]"], kinematic.signals["q[1]"])
    np.testing.assert_array_equal(df["time"], kinematic.time)


def test_a_result_pickles(kinematic):
    assert_same(pickle.loads(pickle.dumps(kinematic)), kinematic)


def test_compiled_and_hand_wired_runs_are_results_that_unpack_as_before():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    c = vc.compile(vc.kinematic_loop(sc), jit=False)
    got = c.run(sc.simulation.time)
    assert isinstance(got, Result) and got.sysname == "kinematic_loop"
    t, sig, _ = got
    np.testing.assert_array_equal(got.outputs["xs[0]"], sig["xs[0]"])
    assert got.state_labels == list(c.state_labels) and t.size == 11
    loop = vc.simulate_loop(vc.kinematic_loop(sc), sc.simulation.time)
    assert isinstance(loop, Result) and loop.output_labels == list(c.output_labels)
    np.testing.assert_allclose(loop.signals["xs[0]"], sig["xs[0]"], rtol=0, atol=1e-6)


def test_a_result_owns_a_copy_of_what_it_is_given_and_a_compiled_run_its_rows():
    t, a = np.linspace(0.0, 1.0, 5), np.arange(5.0)
    r = Result(t, {"a": a}, {"s": 2 * a})
    a[:] = -1.0  # the caller's array stays the caller's
    np.testing.assert_array_equal(r.signals["a"], np.arange(5.0))
    np.testing.assert_array_equal(r.states["s"], 2 * np.arange(5.0))
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    c = vc.compile(vc.kinematic_loop(sc), jit=False)
    got = c.run(sc.simulation.time)
    again = Result(*got)  # the same rows through the public constructor, copied
    for name in got.output_labels:
        np.testing.assert_array_equal(got.signals[name], again.signals[name])
    for name in got.state_labels:
        np.testing.assert_array_equal(got.states[name], again.states[name])
    probe = np.zeros(2)
    if np.shares_memory(np.array(result_module._Given(probe)), probe):  # NumPy 2
        # The rows the chunks wrote, a step a row, kept: a signal is a strided view.
        assert not got.y.flags.owndata and got.y.flags.f_contiguous
        assert not got.x.flags.owndata


def test_a_run_stopped_at_its_start_is_an_empty_result():
    r = Result(np.zeros(0), {}, {}, success=False, message="interrupted")
    assert r.signals == {} and r.states == {} and r.output_labels == [] and len(r.time) == 0
    assert "incomplete: interrupted" in repr(r)
    with pytest.raises(ValueError, match=r"signals: the result has none of xs, xi, u, q"):
        r.plot()


def test_the_signals_must_match_the_times():
    with pytest.raises(ValueError, match=r"signals: expected 3 values each"):
        Result([0.0, 1.0, 2.0], {"a": [1.0, 2.0]})


# ------------------------------------------------------------------- the plot
def test_the_default_plot_groups_the_main_signals(kinematic):
    cplt = kinematic.plot()
    assert isinstance(cplt, ct.ControlPlot) and cplt.lines.shape == (2, 2)
    labels = [[line.get_label() for line in cell] for cell in cplt.lines.flat]
    assert labels == [
        ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]"],
        ["xi[0]", "xi[1]"],
        ["u[0]", "u[1]"],
        ["q[0]", "q[1]"],
    ]
    xs, xsd = cplt.lines[0, 0][0], cplt.lines[0, 0][2]
    assert xsd.get_linestyle() == "--" and xsd.get_color() == xs.get_color()
    assert [a.get_ylabel() for a in cplt.axes[0]] == ["xs, xsd (px)", "xi (px/m)"]
    # At matplotlib's default size, as python-control draws.
    assert tuple(cplt.figure.get_size_inches()) == tuple(plt.rcParams["figure.figsize"])
    assert "kinematic arm" in cplt.figure.get_suptitle()


def test_a_keyword_that_is_no_line_property_is_refused_naming_where_it_goes(kinematic):
    with pytest.raises(TypeError, match=r"^plot: unrecognized keyword 'bogus' \(not a line pr"):
        kinematic.plot(bogus=1)
    # python-control's own plot's keyword: its plot of every output takes it.
    with pytest.raises(TypeError, match=r"control.time_response_plot\(resp, plot_inputs=...\)$"):
        kinematic.plot(plot_inputs=False)
    assert isinstance(ct.time_response_plot(kinematic, plot_inputs=False), ct.ControlPlot)
    plt.close("all")


def test_a_dynamic_run_adds_torques_and_joint_velocities(dynamic):
    cplt = dynamic.plot()
    assert cplt.lines.shape == (3, 2)
    assert [line.get_label() for line in cplt.lines[2, 0]] == ["tau[0]", "tau[1]"]
    assert [a.get_ylabel().split("\n")[0] for a in cplt.axes[2]] == ["tau (N m)", "dq (rad/s)"]


def test_a_start_that_dwarfs_the_rest_gets_an_axis_that_shows_both():
    t = np.linspace(0.0, 1.0, 1001)
    smooth = np.sin(2 * np.pi * t)
    start = smooth + 1e4 * np.exp(-t / 1e-3)  # a torque's first milliseconds
    r = Result(t, {"tau[0]": start, "tau[1]": smooth})
    cplt = r.plot(["tau[0]", "tau[1]"])
    peaked, plain = cplt.axes[:, 0]
    assert peaked.get_yscale() == "symlog" and peaked.get_ylabel() == (
        "tau (N m)\nlinear within ±0.1"
    )
    assert plain.get_yscale() == "linear" and plain.get_ylabel() == "tau (N m)"


def test_panels_can_be_chosen_and_another_run_overlaid(kinematic, tmp_path):
    cplt = kinematic.plot(["xs[0]", ["u[0]", "vel[0]"]], lw=0.8, title="two panels")
    assert cplt.lines.shape == (2, 1) and cplt.figure.get_suptitle() == "two panels"
    assert [line.get_label() for line in cplt.lines[1, 0]] == ["u[0]", "vel[0]"]
    assert cplt.lines[1, 0][1].get_linewidth() == 0.8
    assert cplt.axes[1, 0].get_ylabel() == "u, vel (m/s)"
    again = kinematic.plot(["xs[0]", ["u[0]", "vel[0]"]], ax=cplt.axes)
    assert again.figure is cplt.figure and len(cplt.axes[0, 0].lines) == 2
    cplt.figure.savefig(tmp_path / "two.png")
    assert (tmp_path / "two.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("signals", "match"),
    [
        (["xs[9]"], r"signals: 'xs\[9\]' is not a signal of this result \(xs\[0\], "),
        ("xs[0]", r"signals: expected a list of panels"),
        ([], r"signals: expected a list of panels"),
    ],
)
def test_a_bad_panel_is_named(kinematic, signals, match):
    with pytest.raises(ValueError, match=match):
        kinematic.plot(signals)


def test_too_few_axes_are_refused(kinematic):
    _, axes = plt.subplots(1, 2)
    with pytest.raises(ValueError, match=r"ax: 4 panels to draw, 2 axes given"):
        kinematic.plot(ax=axes)


# ------------------------------------------------------------ load_result
def test_a_written_run_loads_back_the_same(kinematic, tmp_path):
    out = write_run(kinematic, tmp_path / "run", figures=False)
    assert (out / "states.csv").is_file()
    assert_same(load_result(out), kinematic)


def test_a_sampled_run_with_lost_frames_loads_back_the_same(tmp_path):
    sc = vc.Scenario.paper().replace(
        camera={"frame_rate": 100.0, "noise_px": 0.5, "drop_rate": 0.3, "seed": 3},
        simulation={"duration": 0.3},
    )
    r = vc.simulate(sc)
    assert np.isnan(r.signals["xm[0]"]).any()  # NaN where no frame arrived
    assert_same(load_result(write_run(r, tmp_path / "s", figures=False)), r)


def test_the_folder_visctrl_simulate_wrote_loads_as_the_run(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    assert main(["simulate", str(f), "--out", str(tmp_path / "out"), "--no-figures"]) == 0
    back = load_result(tmp_path / "out")
    assert_same(back, vc.simulate(f), timings=False)
    assert back.success and back.message is None


def test_a_failed_run_loads_what_it_kept_marked_incomplete(tmp_path):
    f = tmp_path / "sing.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n"
        '[reference]\nshape = "point"\ncenter = [-0.05, -0.35]\n'
        '[simulation]\nduration = 1.0\nbackend = "compiled"\n'
    )
    with pytest.raises(vc.SimulationError, match="singular") as info:
        vc.simulate(f)
    partial = info.value.partial
    assert isinstance(partial, Result) and not partial.success and "singular" in partial.message
    assert main(["simulate", str(f), "--out", str(tmp_path / "o"), "--no-figures"]) != 0
    with pytest.warns(RuntimeWarning, match=r"incomplete results \(.*singular"):
        back = load_result(tmp_path / "o")
    assert not back.success and "singular" in back.message
    assert 1 < back.time.size < 1001 and back.states and back.scenario == vc.load_scenario(f)


def test_a_folder_missing_its_metrics_or_scenario_is_incomplete(kinematic, tmp_path):
    out = write_run(kinematic, tmp_path / "run", figures=False)
    (out / "scenario.json").unlink()
    (out / "metrics.json").unlink()
    with pytest.warns(RuntimeWarning, match=r"no metrics.json or scenario.json"):
        back = load_result(out)
    assert back.scenario is None and back.metrics == {} and not back.success
    np.testing.assert_array_equal(back.signals["xs[1]"], kinematic.signals["xs[1]"])


def test_a_folder_without_states_loads_without_them(kinematic, tmp_path):
    out = write_run(kinematic, tmp_path / "run", figures=False)
    (out / "states.csv").unlink()  # as an earlier visctrl wrote it
    back = load_result(out)
    assert back.states == {} and back.success and back.nstates == 0
    assert list(back.signals) == list(kinematic.signals)


def test_a_case_of_reproduce_is_a_run_and_the_folder_of_cases_names_them(kinematic, tmp_path):
    for case in ("kinematic", "dynamic"):
        write_run(kinematic, tmp_path / "all" / case, figures=False)
    (tmp_path / "all" / "status.json").write_text('{"complete": false, "reason": "interrupted"}')
    with pytest.warns(RuntimeWarning, match=r"incomplete results \(interrupted\)"):
        assert load_result(tmp_path / "all" / "dynamic").message == "interrupted"
    with pytest.raises(ResultFolderError, match=r"several runs, load one of its folders "):
        load_result(tmp_path / "all")


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda d: None, r"does not exist; give a run's result folder"),
        (lambda d: d.write_text("x"), r"is not a folder"),
        (lambda d: d.mkdir(), r"no signals.csv, so it is not the result folder of a run$"),
        (
            lambda d: (d.mkdir(), (d / "status.json").write_text('{"complete": false}')),
            r"no signals.csv; the run kept no signals \(incomplete\)",
        ),
    ],
)
def test_what_is_not_a_run_folder_is_said_in_one_line(tmp_path, make, match):
    make(tmp_path / "f")
    with pytest.raises(ResultFolderError, match=match):
        load_result(tmp_path / "f")


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("signals.csv", "time,a\n0,zero\n", r"signals.csv: not a table of numbers"),
        ("signals.csv", "a,b\n0,1\n", r"signals.csv: its first line must name a time column"),
        ("signals.csv", "time,a,b\n0,1\n", r"signals.csv: 2 columns of numbers under 3 names"),
        ("states.csv", "time,s\n5,1\n", r"states.csv: its times are not those of signals.csv"),
        ("metrics.json", "{", r"metrics.json: not readable as JSON"),
        ("metrics.json", "[1]", r"metrics.json: expected a JSON object of metrics"),
        ("scenario.json", '{"arm": {"links": 3}}', r"scenario.json: arm.links: unknown key"),
    ],
)
def test_a_damaged_file_is_named(kinematic, tmp_path, name, text, match):
    out = write_run(kinematic, tmp_path / "run", figures=False)
    (out / name).write_text(text)
    with pytest.raises(ResultFolderError, match=match):
        load_result(out)


def test_load_result_is_public():
    assert vc.load_result is load_result and vc.Result is Result
    assert {"load_result", "Result", "ResultFolderError"} <= set(vc.__all__)


def test_python_controls_own_run_of_a_ready_loop_becomes_a_result(kinematic):
    # The same loop through control.input_output_response: the same signals,
    # and the same readable figure, from its response.
    sc = kinematic.scenario
    loop = vc.kinematic_loop(sc)
    resp = ct.input_output_response(
        loop,
        kinematic.time,
        0,
        vc.initial_state(loop),
        solve_ivp_method="DOP853",
        solve_ivp_kwargs={"rtol": sc.simulation.rtol, "atol": sc.simulation.atol},
    )
    r = Result.from_response(resp, sc)
    assert r.sysname == "kinematic_loop" and r.scenario is sc
    np.testing.assert_allclose(r.signals["xs[0]"], kinematic.signals["xs[0]"], atol=1e-6)
    assert list(r.states) == list(resp.state_labels)
    labels = [[line.get_label() for line in cell] for cell in r.plot().lines.flat]
    assert labels[0] == ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]"]


@pytest.mark.parametrize(
    "resp, error, match",
    [(None, TypeError, "^resp: expected a control.TimeResponseData")],
)
def test_from_response_refuses_what_is_not_a_response(resp, error, match):
    with pytest.raises(error, match=match):
        Result.from_response(resp)
