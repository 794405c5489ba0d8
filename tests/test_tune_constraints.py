"""The tuning's constraint formulations: windowed bounds against the exact per-sample ones.

Short rollouts in CasADi's virtual machine, as in ``tests/test_tune.py``; the
paper's full case is ``benchmarks/bench_tune.py``.
"""

import dataclasses

import casadi as ca
import numpy as np
import pytest
from conftest import assert_nlp_matches, nlp_pair

import visctrl as vc
from visctrl.backends import jit
from visctrl.errors import TuneError
from visctrl.tuning import GainTuner, TuneOptions, TuneProblem, theta_cameras
from visctrl.tuning.nlp import TuneNLP

DYN = vc.Scenario.paper("dynamic").replace(simulation={"duration": 0.1})
FAST = TuneOptions(baselines=False, jit=False, max_iter=200, constraints="windows")
EVERY_ROW = {"tau": 200.0, "dq": 5.0, "u": 50.0, "err_final": 1.0}


def _tuner(scenario=DYN, options=FAST, **kwargs):
    kwargs = {"cameras": theta_cameras(-90, 90, 180), "limits": EVERY_ROW, **kwargs}
    return GainTuner(TuneProblem(scenario, **kwargs), options)


def _parameters(tuner, scale, corrections):
    consts = tuner.program.setup(scale)[0]
    consts["rs"] = 1.0 / corrections
    return tuner.program.parameters(consts)


def test_every_constrained_sample_is_in_one_window_of_its_row():
    tuner = _tuner(options=dataclasses.replace(FAST, windows=5))
    prog, ro = tuner.program, tuner.rollout
    size = ro.nz * ro.cameras * ro.time.size
    for i in range(ro.nz):
        mine = [w for w in prog.windows if w.row == i]
        want = prog._z_rows(i, size)
        # Five windows a camera (a window a sample where it has fewer), of consecutive samples.
        assert len(mine) == min(5, len(want) // ro.cameras) * ro.cameras
        got = np.concatenate([w.index for w in mine])
        np.testing.assert_array_equal(np.sort(got), np.sort(want))
        assert all(np.all(np.diff(w.index) == ro.nz) for w in mine)
    # The settled error's windows cover the tail only; the limits are counted apart.
    tail_row = [i for i, (k, _, _) in enumerate(prog._rows) if k == "err_final"][0]
    samples = np.concatenate([w.index for w in prog.windows if w.row == tail_row])
    assert samples.size == ro.cameras * prog.tail.size < ro.cameras * ro.time.size
    limited = [w for w in prog.windows if w.row < len(prog._rows)]
    assert prog.n_corrections == len(limited) > 0
    assert [w.limit for w in limited] == list(range(prog.n_corrections))
    # A row with fewer samples than windows has a window a sample.
    many = _tuner(options=dataclasses.replace(FAST, windows=10_000)).program
    assert len(many.windows) == sum(len(many._z_rows(i, size)) for i in range(ro.nz))


def test_every_cameras_windows_are_the_firsts_a_camera_on():
    # What lets the NLP map one camera's windows over the cameras.
    tuner = _tuner(cameras=theta_cameras(-90, 90, 60), options=dataclasses.replace(FAST, windows=5))
    prog, ro = tuner.program, tuner.rollout
    per, block = len(prog.windows) // ro.cameras, ro.nz * ro.time.size
    assert per * ro.cameras == len(prog.windows)
    first = prog.windows[:per]
    for c in range(ro.cameras):
        for a, b in zip(first, prog.windows[c * per : (c + 1) * per], strict=True):
            assert a.row == b.row and a.signed == b.signed
            np.testing.assert_array_equal(b.index, a.index + c * block)
            assert (a.limit is None) == (b.limit is None)


def test_the_compiled_windowed_nlps_size_does_not_grow_with_the_cameras():
    def source_size(n):
        tuner = _tuner(cameras=theta_cameras(-90, 90, 180 / (n - 1)))
        assert tuner.rollout.cameras == n
        gen = ca.CodeGenerator("nlp.c", {"with_header": False})
        for f in tuner.program.functions():
            gen.add(f)
        return len(gen.dump())

    two, eight = source_size(2), source_size(8)
    # A few lines a camera (its slices of the Jacobian, about 2 % of the whole),
    # not its windows' constants (which added more than the whole a camera).
    assert (eight - two) / 6 < 0.05 * two


@pytest.mark.parametrize("limits", [{}, {"tau": 200.0}], ids=["checks-only", "limits"])
def test_each_window_row_is_the_ks_bound_of_its_samples(limits):
    # Against NumPy, window by window: a limit's KS bound of its values over
    # the limit (both signs), a check's -KS(-v) of its weighted values; with
    # no limit rows the checks' weights follow the one placeholder limit.
    from visctrl.tuning.windows import ks_values

    tuner = _tuner(scenario=DYN.replace(simulation={"duration": 0.3}), limits=limits)
    prog, ro = tuner.program, tuner.rollout
    nlp, bounds, _ = prog.nlp()
    g = np.array(ca.Function("g", [nlp["x"]], [nlp["g"]])(bounds["x0"])).ravel()[1:]
    zv = np.asarray(ro.values(tuner.g0)[1]).ravel(order="F")
    k, per_row, lim = len(prog._rows), ro.cameras * ro.time.size, prog._divisors()
    want = []
    for w in prog.windows:
        if w.limit is None:
            v = -prog._check_weights[(w.row - k) * per_row + w.where] * zv[w.index]
            want.append(-ks_values([v], prog.rho)[0][0])
        else:
            v = zv[w.index] / lim[w.row]
            want.append(ks_values([np.concatenate([v, -v]) if w.signed else v], prog.rho)[0][0])
    assert any(w.limit is None for w in prog.windows)
    np.testing.assert_allclose(g, want, rtol=1e-12, atol=1e-12)


def test_windowed_constraints_gradients_match_central_differences():
    # Every kind of row (a peak, a squared peak, the settled error, a block's
    # check and sign), with corrections other than one and tightened limits.
    tuner = _tuner(DYN.replace(simulation={"duration": 0.2}))
    scale = {k: 0.9 for k in tuner.limits}
    rng = np.random.default_rng(5)
    corr = 1.0 + rng.uniform(0.0, 0.03, tuner.program.n_corrections)
    par = _parameters(tuner, scale, corr)
    fns = {f.name(): f for f in tuner.program.functions()}
    _, bounds, _ = tuner.program.nlp(scale, corr)
    x = bounds["x0"] + np.append(rng.uniform(-0.2, 0.2, bounds["x0"].size - 1), 0.0)
    _, jac = fns["nlp_jac_g"](x, par)
    jac = np.array(ca.densify(jac))
    h = 1e-4
    fd = np.column_stack(
        [
            (
                np.array(fns["nlp_g"](x + h * e, par)) - np.array(fns["nlp_g"](x - h * e, par))
            ).ravel()
            / (2 * h)
            for e in np.eye(x.size)
        ]
    )
    n_limit = tuner.program.n_corrections
    for block in (slice(1, 1 + n_limit), slice(1 + n_limit, None)):  # limits, then checks
        scale_ = np.abs(jac[block]).max()
        assert scale_ > 0
        np.testing.assert_allclose(jac[block], fd[block], rtol=1e-5, atol=1e-5 * scale_)
    # The window with the largest derivative, row by row.
    k = np.argmax(np.abs(jac[1 : 1 + n_limit]).sum(axis=1)) + 1
    np.testing.assert_allclose(jac[k], fd[k], rtol=1e-5)
    # And the NLP CasADi builds with those corrections has the same values.
    nlp, _, _ = tuner.program.nlp(scale, corr)
    g = ca.Function("g", [nlp["x"]], [nlp["g"]])
    np.testing.assert_allclose(np.array(g(x)), np.array(fns["nlp_g"](x, par)), rtol=1e-14)


@pytest.mark.parametrize(
    "kwargs, compiled",
    [
        ({"worst_case": True}, False),
        ({"limits": {"tau": 200.0, "err_final": 1.0}}, False),
        ({"limits": {"tau": 200.0, "err_final": 1.0}}, True),
    ],
    ids=["windows-worst", "windows-sum", "windows-compiled"],
)
def test_the_compiled_windowed_nlp_is_casadis_own(kwargs, compiled):
    # As tests/test_tune.py compares the exact formulation's (bit for bit when
    # compiled): CasADi's derivatives of GainTuner.nlp() against the NLP of one
    # pass, to rounding, compiled or not: the windows' Jacobian is their softmax
    # weights times the rows of the one pass, where CasADi differentiates their
    # maximum and exponentials.
    if compiled and jit.compiler() is None:
        pytest.skip("no C compiler")
    opts = dataclasses.replace(FAST, jit=compiled, windows=6)
    tuner = _tuner(options=opts, **kwargs)
    scale = {k: 0.9 for k in tuner.limits}
    corr = 1.0 + np.linspace(0.0, 0.02, tuner.program.n_corrections)
    # Each window's sharpness its own, as a retried solve has them.
    tuner.program.sharp = 1.0 + np.linspace(0.0, 1.0, len(tuner.program.windows))
    nlp, bounds, _ = tuner.program.nlp(scale, corr)
    par = _parameters(tuner, scale, corr)
    ref, ours = nlp_pair(nlp, tuner, compiled)
    assert_nlp_matches(ref, ours, par, bounds, bitwise=False, scaled_atol=True)
    # The windows are far fewer rows than the samples.
    exact = TuneNLP(tuner.rollout, tuner.problem, tuner.limits, "exact").setup(scale)[1]
    assert bounds["lbg"].size < exact["lbg"].size / 5


def test_windowed_optimum_is_the_exact_one_and_meets_every_sample():
    problem = TuneProblem(
        DYN.replace(simulation={"duration": 0.3}),
        limits={"tau": 200.0},
        cameras=theta_cameras(-150, 150, 150),
        bumpless=False,
    )
    found = {}
    for form in ("exact", "windows"):
        tuner = GainTuner(problem, dataclasses.replace(FAST, constraints=form))
        r = tuner.solve()
        assert r.success and r.feasible, (form, r.status)
        _, Z = tuner.values(np.array(list(r.gains.values())))
        found[form] = (r, tuner.violation(Z))
    (exact, _), (windowed, excess) = found["exact"], found["windows"]
    assert exact.rounds[0]["constraints"] == {"form": "exact"}
    rec = windowed.rounds[0]["constraints"]
    assert rec["form"] == "windows" and rec["windows"] == 24
    # The conservative first solve, then corrections until every sample holds.
    assert 2 <= len(rec["passes"]) <= 4
    assert rec["passes"][0]["grid_excess"] <= 1e-6 < rec["passes"][0]["moved"]
    assert excess <= 1e-6  # every sample of the tuning grid, not a window's bound
    f_exact = exact.baselines["ipopt"]["objective"]
    f_win = windowed.baselines["ipopt"]["objective"]
    assert f_win <= 1.01 * f_exact
    # Not far below either: both meet the same per-sample limits.
    assert f_win >= 0.99 * f_exact


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"constraints": "ks"}, "constraints"),
        ({"constraints": None}, "constraints"),
        ({"windows": 0}, "windows"),
        ({"windows": 2.5}, "windows"),
        ({"windows": True}, "windows"),
        ({"windows": 10**9}, "windows"),
        ({"ks_rho": 0.0}, "ks_rho"),
        ({"ks_rho": float("inf")}, "ks_rho"),
        ({"ks_rho": "50"}, "ks_rho"),
    ],
)
def test_bad_constraint_options_are_refused_naming_the_key(kwargs, match):
    with pytest.raises(TuneError, match=f"^{match}: "):
        TuneOptions(**kwargs)


def test_the_nlp_refuses_an_unknown_formulation():
    tuner = _tuner(options=dataclasses.replace(FAST, constraints="exact"))
    with pytest.raises(ValueError, match="constraints"):
        TuneNLP(tuner.rollout, tuner.problem, tuner.limits, "sampled")


def test_a_checks_window_reads_its_least_value_after_its_correction():
    # -KS(-v) is below min(v) by up to log(n) / rho; corrected at a point, the
    # row reads min(v) there (less the margin it aims inside by).
    from visctrl.tuning.windows import MARGIN

    tuner = _tuner(limits={"tau": 200.0})
    prog, ro = tuner.program, tuner.rollout
    _, Z = tuner.values(tuner.g0)
    prog.setup(None)  # the checks' weights, from the start
    prog.corrections(Z)
    nlp, bounds, _ = prog.nlp(None, np.ones(prog.n_corrections))
    g = np.array(ca.Function("g", [nlp["x"]], [nlp["g"]])(bounds["x0"])).ravel()
    n_epi = 1
    k, per_row = len(ro.rows), ro.cameras * ro.time.size
    zv = np.asarray(Z).ravel(order="F")
    checked = 0
    for i, w in enumerate(prog.windows):
        if w.limit is not None:
            continue
        v = prog._check_weights[(w.row - k) * per_row + w.where] * zv[w.index]
        bound_gap = prog.add[i] + MARGIN
        if bound_gap > MARGIN:  # the bound was below the least value by more than the margin
            assert g[n_epi + i] == pytest.approx(v.min() - MARGIN, abs=1e-12)
            checked += 1
    assert checked > 0


def test_auto_takes_windows_past_the_exact_rows_it_keeps(monkeypatch):
    import importlib

    small = _tuner(options=dataclasses.replace(FAST, constraints="auto"))
    assert small.program.constraints == "exact"
    rows = small.rollout.nz * small.rollout.cameras * small.time.size
    monkeypatch.setattr(
        importlib.import_module("visctrl.tuning.tuner"), "AUTO_EXACT_ROWS", rows - 1
    )
    large = _tuner(options=dataclasses.replace(FAST, constraints="auto"))
    assert large.program.constraints == "windows" and large.program.windows
    r = large.solve()
    assert r.rounds[0]["constraints"]["form"] == "windows"


@pytest.mark.parametrize("limits", [{"tau": 1e5, "err_final": 1e4}, {"tau": 2e4}])
def test_the_progress_lines_read_each_window_as_the_row_it_bounds(limits):
    # The windows interleave the limits' rows with the blocks' checks camera by
    # camera; each reads as its own kind: at the start a window's excess is the
    # largest over its samples, less than log(n) / rho above it.
    tuner = _tuner(limits=limits, options=dataclasses.replace(FAST, max_iter=1))
    _, Z = tuner.values(tuner.g0)
    exact = tuner.violation(Z)
    rows = []
    tuner.solve(progress=rows.append)
    assert rows[0]["gains"] == pytest.approx(tuner.g0.tolist(), rel=1e-12)
    slack = np.log(tuner.rollout.time.size) / FAST.ks_rho
    assert exact <= rows[0]["max_violation"] <= exact + slack
    kick = tuner.peaks(Z)["tau"].max()  # the start's torque peak, its kick
    assert (exact == 0.0) == (limits["tau"] > kick) and limits["tau"] != kick
