"""The figures: backend left alone, files written, paper figures named, readable axes."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import visctrl as vc
from visctrl import plots
from visctrl.plots.compare import _label
from visctrl.plots.runs import _plane
from visctrl.studies.compare import combinations

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"

PNG = b"\x89PNG\r\n\x1a\n"
RUN_FILES = {
    "kinematic": {
        "tracking_errors.png",
        "control_inputs.png",
        "screen_tracking.png",
        "task_tracking.png",
        "xi_identification.png",
    },
}
RUN_FILES["dynamic"] = RUN_FILES["kinematic"] | {"dynamic_response.png"}
# The paper figure each run's figure matches (paper §5): Figs. 2, 3 kinematic; 5, 7, 9 dynamic.
PAPER = {
    "kinematic": {"tracking_errors.png": "Fig. 2", "control_inputs.png": "Fig. 3"},
    "dynamic": {
        "dynamic_response.png": "Fig. 5",
        "screen_tracking.png": "Fig. 7",
        "task_tracking.png": "Fig. 9",
    },
}


def short(model="kinematic", duration=0.08):
    # 80 ms: long enough for the identification's zoom beside the whole run.
    sc = vc.Scenario.paper(model).replace(simulation={"duration": duration, "backend": "compiled"})
    return vc.simulate(sc)


@pytest.fixture(scope="module")
def runs():
    return {model: short(model) for model in ("kinematic", "dynamic")}


def titles(fig):
    """Every title of a figure: its suptitle and its axes' titles."""
    return " | ".join([fig.get_suptitle()] + [ax.get_title() for ax in fig.axes])


def is_png(path):
    data = path.read_bytes()
    if data[:8] != PNG or data[12:16] != b"IHDR":
        return False
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return 200 < width < 3000 and 200 < height < 3000


@pytest.mark.parametrize("backend", ["svg", "pdf"])
def test_import_and_plotting_keep_the_backend(tmp_path, backend):
    script = f"""
import json, sys
import matplotlib
import visctrl as vc
eager = any(m == "visctrl.plots" or m.startswith("visctrl.plots.") for m in sys.modules)
out = {{"import": matplotlib.get_backend(), "eager": eager}}
import visctrl.plots
out["plots"] = matplotlib.get_backend()
sc = vc.Scenario.paper().replace(simulation={{"duration": 0.02, "backend": "compiled"}})
visctrl.plots.plot_run(vc.simulate(sc), {str(tmp_path)!r})
out["plotted"] = matplotlib.get_backend()
# python-control imports pyplot; the figures are not registered with it.
plt = sys.modules.get("matplotlib.pyplot")
out["pyplot_figures"] = plt.get_fignums() if plt else []
print(json.dumps(out))
"""
    env = {**os.environ, "MPLBACKEND": backend}
    proc = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out == {
        "import": backend,
        "eager": False,
        "plots": backend,
        "plotted": backend,
        "pyplot_figures": [],
    }
    assert sorted(p.name for p in tmp_path.glob("*.png")) == sorted(RUN_FILES["kinematic"])


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_plot_run_writes_every_figure_as_png(tmp_path, runs, model):
    paths = plots.plot_run(runs[model], tmp_path / "figs")
    assert {p.name for p in paths} == RUN_FILES[model]
    assert set(RUN_FILES[model]) <= set(plots.FIGURES)
    for p in paths:
        assert p.parent == tmp_path / "figs"
        assert is_png(p), p


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_titles_name_the_matching_paper_figure(runs, model):
    figs = plots.run_figures(runs[model])
    for name, fig in figs.items():
        text = titles(fig)
        expected = PAPER[model].get(name)
        if expected:
            assert f"cf. paper {expected}" in text, (name, text)
            assert plots.paper_figure(name, runs[model].scenario) == expected
        else:
            assert "paper Fig" not in text, (name, text)


@pytest.mark.parametrize(
    "sections",
    [
        {"controller": {"law": "nominal-pi"}},
        {"identifier": {"form": "gradient"}},
        {"reference": {"shape": "lemniscate"}},
    ],
)
def test_other_runs_claim_no_paper_figure(sections):
    sc = vc.Scenario.paper().replace(**sections)
    assert all(plots.paper_figure(name, sc) is None for name in plots.FIGURES)


def test_paper_figure_checks_its_arguments():
    with pytest.raises(ValueError, match="name: expected one of"):
        plots.paper_figure("nope.png", vc.Scenario.paper())
    with pytest.raises(TypeError, match="scenario: expected a Scenario"):
        plots.paper_figure("tracking_errors.png", {})


def test_xi_identification_shows_truth_jump_and_log_error(runs):
    r = runs["kinematic"]
    fig = plots.run_figures(r)["xi_identification.png"]
    sc = r.scenario
    alpha, theta = vc.alpha_theta(sc.camera.xi)
    jump_ms = (sc.identifier.t0 + sc.identifier.delta) * 1e3
    zoom, whole = fig.axes[0], fig.axes[1]  # first row: alpha_hat, zoomed then whole run
    assert zoom.get_xlabel() == "" and fig.axes[4].get_xlabel() == "t (ms)"
    lo, hi = zoom.get_xlim()
    assert lo <= 0.0 < jump_ms < hi <= 25.0
    assert whole.get_xlim()[1] >= r.time[-1]
    for ax, true in ((fig.axes[0], alpha), (fig.axes[2], np.degrees(theta))):
        lo, hi = ax.get_ylim()
        margin = 0.02 * (hi - lo)
        assert lo + margin < true < hi - margin  # the truth is not on the frame
    err = fig.axes[4]
    assert err.get_yscale() == "log"
    assert "xi" in err.get_ylabel()
    lo, hi = err.get_ylim()
    assert lo > 0 and hi / lo > 1e6
    # The jump is marked at t0 + delta in the zoomed panels.
    xs = [line.get_xdata()[0] for line in zoom.get_lines() if line.get_linestyle() == ":"]
    assert xs and np.allclose(xs, jump_ms)


def test_xi_identification_short_run_is_one_column():
    r = short(duration=0.03)
    fig = plots.run_figures(r)["xi_identification.png"]
    assert len(fig.axes) == 3
    assert fig.axes[-1].get_xlabel() == "t (s)"


def sweep_rows():
    rows = []
    for k, th in enumerate(np.arange(-180.0, 181.0, 30.0)):
        rows.append({"law": "algebraic-pi", "theta_deg": th, "err_final": 5e-11 * (1 + 0.01 * k)})
        bad = abs(th) >= 90
        rows.append(
            {"law": "nominal-pi", "theta_deg": th, "err_final": None if bad else 1e-7 * (k + 1)}
        )
    return rows


def test_sweep_histogram_counts_are_integers(tmp_path):
    figs = plots.sweep_figures(sweep_rows(), tol=1e-3)
    assert set(figs) == {"final_error_vs_theta.png", "final_error_histogram.png"}
    (ax,) = figs["final_error_histogram.png"].axes
    lo, hi = ax.get_ylim()
    ticks = [t for t in ax.get_yticks() if lo <= t <= hi]
    assert len(ticks) >= 2
    np.testing.assert_array_equal(ticks, np.round(ticks))
    # Every law with a final error shows (common bins), the failed runs are reported.
    labels = ax.get_legend_handles_labels()[1]
    assert {"algebraic-pi", "nominal-pi"} <= set(labels)
    assert "nominal-pi 8" in figs["final_error_histogram.png"].get_suptitle()
    assert "paper" not in " ".join(titles(f) for f in figs.values())
    paths = plots.plot_sweep(sweep_rows(), tmp_path, tol=1e-3)
    assert all(is_png(p) for p in paths)


def test_the_histogram_counts_every_run_with_a_final_error():
    # 10 ** log10(v) rounds to either side of v: the outer edges are the
    # extreme values themselves, so that no run falls outside the bins (about
    # half of these sets lost one when the edges were the decades' alone).
    from visctrl.plots.sweep import log_bins

    rng = np.random.default_rng(0)
    missed = None
    for _ in range(300):
        d = np.exp(rng.normal(-3.0, 2.0, 11)).astype(np.float32)
        both = [d, d[:5] * 3]
        bins = log_bins(both)
        assert sum(np.histogram(x, bins)[0].sum() for x in both) == 16
        decades = np.logspace(np.log10(float(d.min())), np.log10(float(d.max())), bins.size)
        if missed is None and np.histogram(d, decades)[0].sum() < d.size:
            missed = d
    assert missed is not None
    rows = [{"law": "algebraic-pi", "err_final": float(v)} for v in missed]
    (ax,) = plots.sweep_figures(rows)["final_error_histogram.png"].axes
    assert sum(p.get_height() for p in ax.patches) == missed.size


def test_sweep_failures_are_drawn_in_axes_height():
    fig = plots.sweep_figures(sweep_rows())["final_error_vs_theta.png"]
    (ax,) = fig.axes
    marks = [line for line in ax.get_lines() if line.get_marker() == "x"]
    assert marks
    for line in marks:
        assert line.get_transform() == ax.get_xaxis_transform()
        assert np.all((0 < line.get_ydata()) & (line.get_ydata() < 1))


def test_sweep_columns_give_the_same_figures_as_rows():
    rows = sweep_rows()
    cols = {}
    for law in ("algebraic-pi", "nominal-pi"):
        rs = [r for r in rows if r["law"] == law]
        cols[law] = {
            # float32 with NaN: how a streamed sweep keeps them; a NaN angle is a run not done
            "theta_deg": np.array([r["theta_deg"] for r in rs] + [np.nan], dtype=np.float32),
            "err_final": np.array(
                [np.nan if r["err_final"] is None else r["err_final"] for r in rs] + [np.nan],
                dtype=np.float32,
            ),
        }
    a, b = plots.sweep_figures(rows, tol=1e-3), plots.sweep_figures(cols, tol=1e-3)
    assert list(a) == list(b)
    for name in a:
        assert a[name].get_suptitle() == b[name].get_suptitle()
    with pytest.raises(ValueError, match="no runs"):
        plots.sweep_figures([])


def test_sweep_without_theta_draws_the_histogram_only():
    rows = [{"law": "algebraic-pi", "err_final": e} for e in (1e-9, 1e-9, 2e-9)]
    assert list(plots.sweep_figures(rows)) == ["final_error_histogram.png"]


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_comparison_names_the_paper_figure_only_for_the_dynamic_case(tmp_path, model):
    base = vc.Scenario.paper(model).replace(simulation={"duration": 0.02, "backend": "compiled"})
    combos = [c for c in combinations(base) if c.label in ("algebraic-pi + paper", "nominal-pi")]
    runs = [(c, vc.simulate(c.scenario)) for c in combos]
    figs = plots.comparison_figures(runs)
    text = {name: titles(fig) for name, fig in figs.items()}
    expected = {
        "comparison_response.png": "Fig. 5",
        "comparison_screen_tracking.png": "Fig. 7",
        "comparison_task_tracking.png": "Fig. 9",
    }
    for name, fig in expected.items():
        if model == "dynamic":
            assert f"algebraic-pi + paper: cf. paper {fig}" in text[name]
        else:
            assert "paper Fig" not in text[name]
    assert "paper Fig" not in text["comparison_identification.png"]
    paths = plots.plot_comparison(runs, tmp_path)
    assert {p.name for p in paths} == set(figs)
    assert all(is_png(p) for p in paths)


def test_a_sweep_of_more_than_the_angle_is_drawn_as_points():
    # A line across theta between runs of other scales and starts draws a trend
    # that is not there.
    for joined, style in ((True, "-"), (False, "None")):
        fig = plots.sweep_figures(sweep_rows(), joined=joined)["final_error_vs_theta.png"]
        (ax,) = fig.axes
        laws = [line for line in ax.get_lines() if line.get_label() == "algebraic-pi"]
        assert laws and all(line.get_linestyle() == style for line in laws)


def test_a_point_reference_is_a_cross_and_a_jump_is_in_the_title():
    fig, ax = _plane(
        ([1.0] * 5, [2.0] * 5), ([0.0, 0.5, 1.0], [0.0, 1.0, 2.0]), labels=("x", "y"), unit="px"
    )
    (desired,) = [line for line in ax.get_lines() if line.get_label() == "desired"]
    assert desired.get_marker() == "x" and len(desired.get_xdata()) == 1
    jump = vc.load_scenario(EXAMPLES / "camera_jump.toml")
    assert "θ = 30° → 60° at 3 s" in jump.describe()


def test_a_comparison_run_that_stopped_says_when_in_its_legend(runs):
    r = runs["kinematic"]
    (combo,) = [c for c in combinations(r.scenario) if c.label == "nominal-pi"]
    assert _label(combo, r) == "nominal-pi"
    cut = vc.simulate(r.scenario.replace(simulation={"duration": 0.04}))
    cut.scenario = r.scenario  # a run of the longer scenario that ended at 0.04 s
    assert _label(combo, cut) == "nominal-pi (failed at 0.04 s)"


def _tune_result(before, after, errors=None, limits=None):
    """A tuning result with runs whose torques peak at ``before``/``after`` (None: failed)."""
    from types import SimpleNamespace

    t = np.linspace(0.0, 1.0, 101)
    zero = np.zeros_like(t)

    def run(peak):
        if peak is None:
            return None
        tau = peak * np.sin(np.pi * t)
        return {"time": t, "xs[0]": zero + 1.0, "xs[1]": zero, "xsd[0]": zero, "xsd[1]": zero,
                "tau[0]": tau, "tau[1]": -tau}  # fmt: skip

    errors = errors or [None] * len(after)
    cams = [{"camera": {"theta_deg": 30.0 * k}, "error": e} for k, e in enumerate(errors)]
    return SimpleNamespace(
        signals={"before": [run(p) for p in before], "after": [run(p) for p in after]},
        limits={"tau": (200.0, 200.0)} if limits is None else limits,
        after={"per_camera": cams},
        scenario=vc.Scenario.paper("dynamic"),
    )


def test_tune_torque_axis_holds_both_runs_peaks():
    # A tuning whose result missed its limit: the tuned peak (500 N m, over the
    # 200 N m limit and the given gains' 50) must be on the axis, not clipped.
    fig = plots.tune_figures(_tune_result([50.0], [500.0]))["tune_torque.png"]
    for ax in fig.axes:
        lo, hi = ax.get_ylim()
        assert lo < -500.0 and hi > 500.0


def test_tune_torque_shows_the_camera_nearest_its_limit():
    # Of three cameras the second's tuned run breaks the limit: that is the one drawn.
    fig = plots.tune_figures(_tune_result([50.0] * 3, [150.0, 260.0, 190.0]))["tune_torque.png"]
    assert "camera 2 of 3" in fig.get_suptitle()
    tuned = [line for line in fig.axes[0].lines if line.get_label() == "tuned gains"]
    assert np.isclose(np.abs(tuned[0].get_ydata()).max(), 260.0)
    # A limit on something else (the joint speed) chooses nothing: the first, and no claim.
    fig = plots.tune_figures(
        _tune_result([50.0] * 3, [150.0, 260.0, 190.0], limits={"dq": (3.0, 3.0)})
    )["tune_torque.png"]
    assert "camera 1 of 3, the first:" in fig.get_suptitle() and "limit" not in fig.get_suptitle()


def test_tune_error_figure_says_why_when_no_run_completed():
    why = "joint_pd: crossed a singular configuration between t = 0.2140 and 0.2150 s"
    figures = plots.tune_figures(_tune_result([None], [None], errors=[why]))
    assert list(figures) == ["tune_error.png"]
    (ax,) = figures["tune_error.png"].axes
    assert ax.get_legend() is None and why in " ".join(ax.texts[0].get_text().split())


def test_the_zoomed_panel_spans_twenty_of_a_sampled_cameras_frames():
    from visctrl.plots.style import _zoom_end

    t = np.linspace(0.0, 6.0, 601)
    ideal = vc.Scenario.paper()
    assert _zoom_end(ideal, t) == pytest.approx(ideal.identifier.t0 + 0.02)
    slow = ideal.replace(camera={"frame_rate": 60.0})
    assert _zoom_end(slow, t) == pytest.approx(slow.identifier.t0 + 20 / 60)


def test_a_figure_cut_short_is_not_left_behind(tmp_path, monkeypatch):
    # An interrupt while a figure is written (Ctrl-C in the last second of a
    # command) leaves neither a part of a PNG nor an entry in the folder's list.
    from matplotlib.figure import Figure

    from visctrl.plots.style import _save
    from visctrl.safedir import Folder

    def cut_short(self, fh, **kwargs):
        fh.write(b"\x89PNG\r\n")
        raise KeyboardInterrupt

    out = Folder(tmp_path / "out")
    _save({"whole.png": Figure()}, out)
    monkeypatch.setattr(Figure, "savefig", cut_short)
    with pytest.raises(KeyboardInterrupt):
        _save({"cut.png": Figure()}, out)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["whole.png"]
    assert list(out.written()) == ["whole.png"]


def test_the_torque_panel_draws_the_drives_limits(runs):
    def limit_lines(result):
        ax = plots.run_figures(result)["dynamic_response.png"].axes[1]
        return sorted(line.get_ydata()[0] for line in ax.get_lines() if line.get_linestyle() == ":")

    assert limit_lines(runs["dynamic"]) == []  # no tau_max: no drive saturates
    sc = vc.Scenario.paper("dynamic").replace(
        simulation={"duration": 0.08, "backend": "compiled"}, robot={"tau_max": (150.0, 80.0)}
    )
    assert limit_lines(vc.simulate(sc)) == [-150.0, -80.0, 80.0, 150.0]
