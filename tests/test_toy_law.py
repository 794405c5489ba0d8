"""A law defined here, outside the package, on every back end and frame by frame.

The toy law is proportional on the estimate of ``xi``:
``u = (dxsd - k (xs - xsd)) / xi_hat`` with ``k`` its own parameter (one per
axis).  With ``xi_hat = xi`` the image error obeys ``e' = -k e``; sampled
with a frame every ``T``, ``e[j+1] = (1 - k T) e[j]`` (the reference's
feed-forward is its mean rate over the frame).  It gives its per-frame form
of its own (the law at the frame, its command held over a lost one), which
the sampled loop and the per-frame object run.
"""

import contextlib

import casadi as ca
import numpy as np
import pytest

import visctrl as vc
from visctrl.blocks.block import Block, symbols
from visctrl.blocks.imaging import complex_div
from visctrl.signals import labels

LAW = "test-toy"
K = (8.0, 12.0)
INPUTS = ("xs", "xsd", "dxsd", "xi")


def _gains(scenario):
    return scenario.controller.params["k"]  # [controller.params] k, checked by the scenario


def toy_values(scenario):
    return _gains(scenario), ()


def _toy(scenario, xs: str, frame: bool):
    t, ts, x, u, p = symbols(2 if frame else 0, 9 if frame else 8, 2)
    z, xsd, dxsd, xi = u[0:2], u[2:4], u[4:6], u[6:8]
    y = complex_div(dxsd - p * (z - xsd), xi, safe=True)
    inputs = labels(xs, 2) + labels("xsd", 2) + labels("dxsd", 2) + labels("xi", 2)
    keys = {}
    if frame:  # the command held over a frame that did not arrive
        y = ca.if_else(u[8] > 0.5, y, x)
        T = scenario.camera.frame_period
        keys = dict(dx=y, states=("held_0", "held_1"), x0=(0.0, 0.0), dt=T)
        inputs += ["frame[0]"]
    return Block(
        "controller", t=t, ts=ts, x=x, u=u, p=p, y=y, inputs=inputs, outputs=labels("u", 2),
        params=("toy_k_0", "toy_k_1"), p_values=toy_values(scenario)[0], **keys,
    ).iosys()  # fmt: skip


def toy(scenario):
    return _toy(scenario, "xs", frame=False)


def toy_frame(scenario):
    return _toy(scenario, "xm", frame=True)


def _positive(k):
    if not min(k) > 0:
        raise ValueError(f"must be > 0, got {list(k)}")


def toy_frame_values(scenario):
    return _gains(scenario), (0.0, 0.0)


@pytest.fixture(params=["held", "own"])
def toy_law(request):
    """The toy law, with its own per-frame form or the held continuous block."""
    own = request.param == "own"
    entry = vc.register_law(
        LAW,
        toy,
        toy_values,
        inputs=INPUTS,
        frame=toy_frame if own else None,
        frame_values=toy_frame_values if own else None,
        params={
            "k": vc.registry.Param(K, _positive, "gains per axis (1/s)"),
            "mode": vc.registry.Param("proportional", summary="a choice (structure)"),
        },
        gains={"k": ("toy_k_0", "toy_k_1")},
        summary="a proportional law (test)",
    )
    yield entry
    vc.unregister_law(LAW)


def _error(result):
    s = result.signals
    return np.vstack([s[f"xs[{i}]"] - s[f"xsd[{i}]"] for i in range(2)])


def test_every_continuous_back_end_follows_the_error_dynamics(toy_law):
    sc = vc.Scenario.paper().replace(
        controller={"law": LAW}, simulation={"duration": 0.3, "substeps": 4}
    )
    runs = {b: vc.simulate(sc, backend=b) for b in ("control", "fused", "compiled")}
    e, t = _error(runs["control"]), runs["control"].time
    idn = sc.identifier
    i1 = int(np.flatnonzero(t >= idn.t0 + idn.delta - 1e-12)[0])
    k = np.array(K)[:, None]
    predicted = e[:, [i1]] * np.exp(-k * (t[i1:] - t[i1]))
    np.testing.assert_allclose(e[:, i1:], predicted, rtol=0, atol=1e-7 * np.abs(e).max())
    for b in ("fused", "compiled"):
        # RK4 steps over the switch at t0 + delta within a step: 1e-3 px.
        np.testing.assert_allclose(_error(runs[b]), e, rtol=0, atol=2e-3, err_msg=b)
    assert np.abs(e[:, :i1] - e[:, [0]] * np.exp(-k * t[:i1])).max() > 1.0  # the prior is off


@pytest.fixture
def sampled_scenario():
    return vc.Scenario.paper().replace(
        controller={"law": LAW},
        camera={"frame_rate": 200.0, "drop_rate": 0.1, "seed": 2},
        simulation={"duration": 0.5},
    )


def test_the_sampled_loop_follows_the_discrete_error_dynamics(toy_law, sampled_scenario):
    sc = sampled_scenario
    runs = {b: vc.simulate(sc, backend=b) for b in ("control", "compiled")}
    s, T = runs["compiled"].signals, sc.camera.frame_period
    np.testing.assert_allclose(_error(runs["control"]), _error(runs["compiled"]), atol=1e-9)
    e = _error(runs["compiled"])
    arrived = s["frame[0]"] > 0.5
    k = np.array(K)
    # Between two frames that arrived, once xi_hat is exact: e[j+1] = (1 - k T) e[j].
    ready = runs["compiled"].time >= sc.identifier.t0 + sc.identifier.delta + T
    both = np.flatnonzero(arrived[:-1] & ready[:-1])
    np.testing.assert_allclose(e[:, both + 1], (1 - k * T)[:, None] * e[:, both], atol=1e-8)
    # Over a lost frame the command is held: the error moves on its old command.
    lost = np.flatnonzero(~arrived[1:-1] & ready[1:-1]) + 1
    assert lost.size > 3
    np.testing.assert_array_equal(s["u[0]"][lost], s["u[0]"][lost - 1])


def test_frame_by_frame_it_matches_the_sampled_loop(toy_law, sampled_scenario):
    sc = sampled_scenario
    run = vc.simulate(sc, backend="compiled")
    s = run.signals
    law = vc.for_law(LAW, sc.camera.frame_period)
    assert law.inputs == ("xsd", "dxsd", "xi")
    c = {n: s[f"{n}[0]"] + 1j * s[f"{n}[1]"] for n in ("xm", "xsd", "dxsd", "xi", "u")}
    u = [
        law.update(t, z if np.isfinite(z) else None, a, b, xi)
        for t, z, a, b, xi in zip(run.time, c["xm"], c["xsd"], c["dxsd"], c["xi"], strict=True)
    ]
    np.testing.assert_allclose(np.array(u), c["u"], rtol=0, atol=1e-12)
    assert law.frames_skipped == run.metrics["frames_dropped"] > 0


def test_its_own_parameters_are_checked_by_name(toy_law):
    assert toy_law.param_values() == {"k": K, "mode": "proportional"}
    assert toy_law.param_values({"k": [1, 2]})["k"] == (1.0, 2.0)
    with pytest.raises(vc.ScenarioError, match=r"^controller\.params\.k: expected 2 numbers"):
        toy_law.param_values({"k": [1.0]})
    with pytest.raises(vc.ScenarioError, match=r"^controller\.params\.k: must be > 0"):
        vc.Scenario.paper().replace(controller={"law": LAW, "params": {"k": [1.0, -2.0]}})
    with pytest.raises(vc.ScenarioError, match=r"^controller\.params\.kk: law 'test-toy' has no"):
        vc.Scenario.paper().replace(controller={"law": LAW, "params": {"kk": 1.0}})


def test_its_gains_come_from_the_scenario_file(toy_law, tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.3\n"
        f'[controller]\nlaw = "{LAW}"\n[controller.params]\nk = [5.0, 20.0]\n'
    )
    sc = vc.load_scenario(f)
    run = vc.simulate(sc, backend="fused")
    e, t = _error(run), run.time
    i1 = int(np.flatnonzero(t >= sc.identifier.t0 + sc.identifier.delta - 1e-12)[0])
    k = np.array([5.0, 20.0])[:, None]
    predicted = e[:, [i1]] * np.exp(-k * (t[i1:] - t[i1]))
    np.testing.assert_allclose(e[:, i1:], predicted, rtol=0, atol=1e-7 * np.abs(e).max())


def test_a_choice_among_its_parameters_is_part_of_the_structure(toy_law):
    # A number is a runtime value of the block; a string may change its equations.
    sc = vc.Scenario.paper().replace(controller={"law": LAW})
    assert sc.replace(controller={"params": {"k": [1.0, 2.0]}}).structure() == sc.structure()
    assert sc.replace(controller={"params": {"mode": "other"}}).structure() != sc.structure()


def test_it_is_tuned(toy_law):
    # Its gain k is its own parameter, which its entry declares tunable.
    sc = vc.Scenario.paper().replace(controller={"law": LAW}, simulation={"duration": 0.3})
    opts = vc.TuneOptions(baselines=False, jit=False, max_iter=100)
    r = vc.tune(sc, limits={"u": 2.0}, options=opts)
    assert r.success and r.feasible, r.status
    assert set(r.gains) == {"k_0", "k_1"} and r.start == {"k_0": K[0], "k_1": K[1]}
    assert r.before["peaks"]["u"][0] > 2.5 and max(r.gains.values()) < max(K)
    assert r.scenario.controller.params["k"] == pytest.approx((r.gains["k_0"], r.gains["k_1"]))
    run = vc.simulate(r.scenario, backend="compiled")
    assert 2.0 * 0.99 <= run.metrics["u_peak"] <= 2.0 * (1 + opts.recheck_tol)


@contextlib.contextmanager
def _registered(name, factory, values, **keys):
    """A law like the toy one (its ``k``, its inputs) registered for the block's time."""
    keys.setdefault("params", {"k": vc.registry.Param(K, _positive, "gains per axis (1/s)")})
    vc.register_law(name, factory, values, inputs=INPUTS, summary="(test)", **keys)
    try:
        yield vc.Scenario.paper().replace(controller={"law": name})
    finally:
        vc.unregister_law(name)


def test_a_parameter_named_as_another_blocks_is_refused():
    # python-control sets a loop's parameters by name: a law's own "t0" would
    # take the identifier's value (or move its window) on python-control and
    # not on the compiled back end, which names them by block.
    def clash(scenario):
        block = vc.block_of(toy(scenario))
        return Block(
            "controller", t=block.t, ts=block.ts, x=block.x, u=block.u, p=block.p, y=block.y,
            inputs=block.inputs, outputs=block.outputs, params=("t0", "toy_k_1"),
            p_values=block.p_values,
        ).iosys()  # fmt: skip

    with _registered("test-clash", clash, toy_values) as sc:
        with pytest.raises(vc.ScenarioError, match=r"^params: 't0' is a parameter of both 'ide"):
            vc.build_loop(sc)


def test_a_gain_named_as_the_joint_pds_is_refused_by_a_tuning():
    # A tuning names the joint PD's gains kp and kv: a law's own "kp" would go
    # untuned while the joint PD's took its place.
    params = {
        "k": vc.registry.Param(K, _positive, "gains per axis (1/s)"),
        "kp": vc.registry.Param(K, _positive, "the same, named as the joint PD's"),
    }
    gains = {"kp": ("toy_k_0", "toy_k_1")}
    with _registered("test-kp", toy, toy_values, params=params, gains=gains) as sc:
        sc = sc.replace(robot={"model": "dynamic"}, simulation={"duration": 0.2})
        with pytest.raises(vc.TuneError, match=r"^gains: the 'test-kp' law's gain 'kp' is named"):
            vc.TuneProblem(sc, limits={"tau": 200.0})


def test_values_that_are_not_the_blocks_own_are_refused():
    # python-control runs the block's own parameters, the compiled back end the
    # entry's values: two different numbers would be two different loops.
    def other(scenario):
        return tuple(2 * k for k in _gains(scenario)), ()

    with _registered("test-values", toy, other) as sc:
        with pytest.raises(vc.ScenarioError, match=r"^controller.law 'test-values': its regis"):
            vc.build_loop(sc)
