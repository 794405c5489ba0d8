"""The figures of a camera range's tuning: the dense check's peaks and its worst case."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from matplotlib.figure import Figure

import visctrl as vc
from visctrl.plots.tune import _symlog_ticks, tune_figures
from visctrl.tuning import TuneOptions

DYN = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.3})
TAU = 200.0


@pytest.fixture(scope="module")
def ranged():
    # One exchange round, cut short: its dense check misses the limit somewhere.
    opts = TuneOptions(baselines=False, jit=False, max_iter=15)
    cams = vc.theta_range(0, 20, resolution=1.0, max_rounds=1)
    return vc.tune(DYN, limits={"tau": TAU}, cameras=cams, options=opts, bumpless=False)


def _peak(run, n=2):
    return np.array([np.max(np.abs(run.signals[f"tau[{j}]"])) for j in range(n)])


def test_the_range_keeps_every_cases_peaks_before_and_after(ranged):
    r = ranged
    theta = r.dense["theta_deg"]
    assert np.array_equal(theta, np.arange(21.0))
    assert r.dense["peaks"]["tau"].shape == r.dense_before["peaks"]["tau"].shape == (2, 21)
    # The given gains' peaks are those of a run of the given scenario at that angle.
    given = vc.simulate(DYN.replace(camera={"theta_deg": 7.0}), backend="compiled")
    assert np.allclose(r.dense_before["peaks"]["tau"][:, 7], _peak(given), rtol=1e-9)
    # The tuned peaks are those the exchange's excess came from.
    worst = r.exchange["dense"]["tau"]
    assert np.isclose(np.max(r.dense["peaks"]["tau"]) / TAU - 1.0, worst["excess"], rtol=1e-9)
    w = r.worst
    assert w["theta_deg"] == worst["theta_deg"] == theta[w["index"]]
    sig = w["signals"]["after"]
    peak = [np.max(np.abs(sig[f"tau[{j}]"])) for j in range(2)]
    assert np.allclose(peak, r.dense["peaks"]["tau"][:, w["index"]], rtol=1e-9)
    cases = r.to_dict()["dense_cases"]
    assert cases["theta_deg"] == theta.tolist() and len(cases["before"]["tau"][0]) == 21


def test_the_range_figure_draws_the_peaks_the_limit_and_the_working_set(ranged):
    figs = tune_figures(ranged)
    assert {"tune_range.png", "tune_worst.png"} <= set(figs)
    (ax,) = figs["tune_range.png"].axes  # one limit: one panel
    lo, hi = ax.get_xlim()
    assert lo <= 0.0 and hi >= 20.0
    lines = {line.get_label(): line for line in ax.lines}
    assert list(lines["limit"].get_ydata()) == [TAU, TAU]
    for text, d in (("tuned", ranged.dense), ("given", ranged.dense_before)):
        for j in range(2):
            line = lines[f"{text} gains, joint {j}"]
            assert np.array_equal(line.get_xdata(), d["theta_deg"])
            assert np.array_equal(line.get_ydata(), d["peaks"]["tau"][j])
    working = [line.get_xdata()[0] for line in ax.lines if line.get_color() == "0.55"]
    assert working == ranged.exchange["rounds"][-1]["working_set"]
    assert ax.get_yscale() == "log"  # the given gains' peaks are far above the limit


def test_the_worst_figure_is_the_worst_case_with_the_limit(ranged):
    fig = tune_figures(ranged)["tune_worst.png"]
    err, tau0, tau1 = fig.axes
    assert f"θ = {ranged.worst['theta_deg']:g}°" in fig.get_suptitle()
    for i, a in enumerate((tau0, tau1)):
        ys = sorted(line.get_ydata()[0] for line in a.lines if line.get_linestyle() == "--")
        assert ys == [-TAU, TAU]
        tuned = next(line for line in a.lines if line.get_label() == "tuned gains")
        sig = ranged.worst["signals"]["after"][f"tau[{i}]"]
        assert np.array_equal(tuned.get_ydata(), sig)


def test_a_failed_case_is_named_and_a_set_of_cameras_gets_no_range_figure(ranged):
    peaks = ranged.dense["peaks"]["tau"].copy()
    peaks[:, 3] = np.nan
    r = dataclasses.replace(ranged, dense={**ranged.dense, "peaks": {"tau": peaks}})
    (ax,) = tune_figures(r)["tune_range.png"].axes
    labels = [line.get_label() for line in ax.lines]
    assert "tuned gains, joint 0 (failed at 1 of 21)" in labels
    assert r.to_dict()["dense_cases"]["after"]["tau"][0][3] is None
    r = dataclasses.replace(ranged, dense={}, dense_before={}, worst={})
    assert not {"tune_range.png", "tune_worst.png"} & set(tune_figures(r))


def test_an_interrupt_in_the_given_gains_check_keeps_the_tuned_one(monkeypatch):
    from visctrl.tuning import exchange

    real, calls = exchange.dense_check, []

    def stops_second(*args, **kw):
        calls.append(1)
        if len(calls) == 2:  # the given gains' check, after the tuned gains'
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(exchange, "dense_check", stops_second)
    opts = TuneOptions(baselines=False, jit=False, max_iter=5)
    cams = vc.theta_range(0, 4, resolution=1.0, max_rounds=1)
    with pytest.raises(KeyboardInterrupt) as info:
        vc.tune(DYN, limits={"tau": TAU}, cameras=cams, options=opts)
    r = info.value.partial
    assert r.interrupted and len(calls) == 2
    assert np.array_equal(r.dense["theta_deg"], np.arange(5.0)) and not r.dense_before
    assert set(tune_figures(r)) >= {"tune_range.png"} and "tune_worst.png" not in tune_figures(r)


@pytest.mark.parametrize(
    ("lim", "top"), [(500.0, 3.5e4), (200.0, 3.5e4), (1.0, 50.0), (37.0, 40.0)]
)
def test_torque_ticks_stand_apart_with_the_limit_labelled(lim, top):
    # Matplotlib's own symlog ticks put decades in the linear band, on each other.
    a = Figure().subplots()
    a.set_yscale("symlog", linthresh=lim)
    a.set_ylim(-top, top)
    _symlog_ticks(a, lim, top)
    ticks = np.array(a.get_yticks())
    assert {0.0, lim, -lim} <= set(ticks) and np.all(np.abs(ticks) <= top)
    at = a.yaxis.get_transform().transform(ticks)
    gaps = np.diff(at) / (at[-1] - at[0])
    assert gaps.min() > 0.08  # of the axis: labels of a 3 cm axis 2.4 mm apart or more
    labels = [a.yaxis.get_major_formatter()(v, i) for i, v in enumerate(ticks)]
    assert f"{lim:.3g}" in labels and "0" in labels
