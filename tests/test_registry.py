"""The registry of laws and estimators: each block's layout declared once, and a law added
from outside the package."""

import numpy as np
import pytest

import visctrl as vc
from visctrl.blocks.block import Block, as_system, block_of, symbols
from visctrl.blocks.imaging import complex_div
from visctrl.cli.app import main
from visctrl.registry.entries import (
    estimator_names,
    estimators,
    get_estimator,
    get_law,
    laws,
    pairs,
)
from visctrl.signals import labels
from visctrl.studies.compare import combinations

# Every value away from its default, and no two alike, so that a parameter
# or state put in the wrong place shows.
_BASE = dict(
    camera={"theta_deg": 70.0, "depth": 1.3},
    arm={"dq0": (0.1, -0.2)},
    controller={
        "k1": (7.0, 9.0),
        "k0": (20.0, 30.0),
        "transpose_gain": 0.7,
        "transpose_kp": (2.5, 3.0),
        "transpose_kv": (41.0, 11.0),
    },
    identifier={
        "t0": 0.01,
        "delta": 0.004,
        "prior_alpha": -380.0,
        "prior_theta_deg": 10.0,
        "guard": 2e-6,
        "hold_rate": 50.0,
        "filter_rate": 7.0,
        "gain": 15.0,
        "normalization": 2e-4,
        "forgetting": 0.1,
        "p0": 1e5,
    },
    robot={"kp": (21000.0, 5100.0), "kv": (2100.0, 510.0)},
)

_COMBOS = [
    (law.name, form, model)
    for law in laws()
    for form in estimator_names()
    for model in ("kinematic", "dynamic")
    if model in law.models and get_estimator(form).serves(law)
]


def _scenario(law, form, model):
    sc = vc.Scenario.paper().replace(**_BASE)
    return sc.replace(controller={"law": law}, identifier={"form": form}, robot={"model": model})


def _assert_values_match(sc):
    loop = vc.build_loop(sc)
    values = vc.loop_values(sc)
    assert list(values) == [s.name for s in loop.syslist]
    for sys in loop.syslist:
        block = block_of(sys)
        p, x0 = values[sys.name]
        assert p.shape == block.p_values.shape, sys.name
        assert x0.shape == block.x0.shape, sys.name
        np.testing.assert_array_equal(p, block.param_vector(sys.params), err_msg=sys.name)
        np.testing.assert_array_equal(p, block.p_values, err_msg=sys.name)
        np.testing.assert_array_equal(x0, block.x0, err_msg=sys.name)
    assert loop.output_labels == vc.loop_outputs(sc)


@pytest.mark.parametrize("law, form, model", _COMBOS)
def test_loop_values_are_the_built_blocks_values(law, form, model):
    _assert_values_match(_scenario(law, form, model))


def test_every_builtin_combination_is_covered():
    # Every registered law on each of its models, with each estimator that
    # gives what it reads (counted by the registry's own pairing; a law that
    # reads no estimate runs with any), and the built-in pairs among them:
    # adding an entry adds its combinations here without a count to edit.
    expected = sum(
        len(law.models) * (len(pairs(law)) if law.uses_estimate else len(estimators()))
        for law in laws()
    )
    assert len(_COMBOS) == expected
    for combo in [
        ("algebraic-pi", "paper", "kinematic"),
        ("algebraic-pi", "rls", "dynamic"),
        ("broyden-pi", "broyden", "kinematic"),
        ("transpose-jacobian", "paper", "dynamic"),
    ]:
        assert combo in _COMBOS


def test_flags_of_the_builtin_laws():
    estimating = {law.name for law in laws() if law.uses_estimate}
    assert {"algebraic-pi", "broyden-pi"} <= estimating
    assert not estimating & {"calibrated-pi", "nominal-pi", "transpose-jacobian"}
    assert get_law("broyden-pi").estimates == ("jac",)
    jt = get_law("transpose-jacobian")
    assert jt.joint_space and jt.outputs["kinematic"] == ("dqd",)
    assert jt.outputs["dynamic"] == ("tau",)
    assert [e.name for e in vc.registry.estimators() if e.exact] == [
        "paper",
        "double-integral",
        "least-squares",
    ]


# ----------------------------------------------------------------------------- a law from outside
LAW = "test-proportional"
K = (8.0, 12.0)


def _proportional_values(scenario):
    return tuple(scenario.controller.k1), ()


def _proportional(scenario):
    """``u = (dxsd - k (xs - xsd)) / xi_hat``: with ``xi_hat = xi``, ``e' = -k e``."""
    t, ts, x, u, p = symbols(0, 8, 2)
    xs, xsd, dxsd, xi = u[0:2], u[2:4], u[4:6], u[6:8]
    return Block(
        "controller",
        t=t,
        ts=ts,
        x=x,
        u=u,
        p=p,
        y=complex_div(dxsd - p * (xs - xsd), xi, safe=True),
        inputs=labels("xs", 2) + labels("xsd", 2) + labels("dxsd", 2) + labels("xi", 2),
        outputs=labels("u", 2),
        params=("tp_k_0", "tp_k_1"),
        p_values=_proportional_values(scenario)[0],
    ).iosys()


@pytest.fixture
def proportional_law():
    entry = vc.register_law(
        LAW,
        _proportional,
        _proportional_values,
        inputs=("xs", "xsd", "dxsd", "xi"),
        models=("kinematic",),
        summary="proportional image-space law (test)",
    )
    yield entry
    vc.unregister_law(LAW)


def _error(result):
    s = result.signals
    return np.vstack([s[f"xs[{i}]"] - s[f"xsd[{i}]"] for i in range(2)])


def test_registered_law_runs_on_both_back_ends(proportional_law):
    sc = vc.Scenario.paper().replace(
        controller={"law": LAW, "k1": K}, simulation={"duration": 0.2, "dt": 1e-3}
    )
    _assert_values_match(sc)
    ctl = vc.simulate(sc, backend="control")
    cmp_ = vc.simulate(sc, backend="compiled")
    e_ctl, e_cmp, t = _error(ctl), _error(cmp_), ctl.time
    scale = np.abs(e_ctl[:, 0]).max()  # about 150 px
    # From t0 + delta on xi_hat = xi and e' = -k e, per coordinate.
    idn = sc.identifier
    i1 = int(np.flatnonzero(t >= idn.t0 + idn.delta - 1e-12)[0])
    k = np.array(K)[:, None]
    predicted = e_ctl[:, [i1]] * np.exp(-k * (t[i1:] - t[i1]))
    # python-control integrates at rtol = atol = 1e-10 (measured: 1e-10 px).
    np.testing.assert_allclose(e_ctl[:, i1:], predicted, rtol=0, atol=1e-8 * scale)
    # The compiled loop's RK4 at h = 1 ms leaves xi_hat about 1e-5 off just after
    # t0 + delta; through e' = -k e + (1 - xi/xi_hat)(dxsd - k e), |k e| ~ 2e3 px/s,
    # that moves xs by about 5e-4 px (measured) before it dies out.
    for i in range(2):
        np.testing.assert_allclose(
            cmp_.signals[f"xs[{i}]"], ctl.signals[f"xs[{i}]"], rtol=0, atol=2e-3
        )
    np.testing.assert_allclose(e_cmp[:, i1:], predicted, rtol=0, atol=2e-3)
    # Under the prior (30 degrees off) the law does not follow e' = -k e: the
    # test can fail.
    from_start = e_ctl[:, [0]] * np.exp(-k * t)
    assert np.abs(e_ctl - from_start).max() > 1.0


def test_registered_law_is_everywhere(proportional_law, capsys):
    assert LAW in vc.scenario.spec.LAWS
    kinematic = [c.label for c in combinations(vc.Scenario.paper())]
    assert [f"{LAW} + {form}" for form in estimator_names()] == [
        c for c in kinematic if c.startswith(LAW)
    ]
    # It declares the kinematic model only.
    assert not any(c.law == LAW for c in combinations(vc.Scenario.paper("dynamic")))
    with pytest.raises(vc.ScenarioError, match=r"^controller\.law: .*robot\.model 'dynamic'"):
        vc.Scenario.paper("dynamic").replace(controller={"law": LAW})
    assert main(["sweep", "--help"]) == 0
    assert LAW in capsys.readouterr().out.replace("\n", " ")


def test_unregistered_law_is_unknown():
    vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs", "xsd", "dxsd", "xi"))
    try:
        assert vc.ControllerSpec(law=LAW).law == LAW
        with pytest.raises(ValueError, match="already registered"):
            vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs",))
    finally:
        vc.unregister_law(LAW)
    with pytest.raises(
        vc.ScenarioError,
        match=rf"^controller\.law: unknown value '{LAW}'; expected one of algebraic-pi, ",
    ):
        vc.ControllerSpec(law=LAW)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"inputs": ("xs", "nope")}, r"^inputs: unknown signal 'nope'"),
        ({"inputs": ("xs",), "outputs": ("dqd",)}, r"^outputs: a Cartesian law puts out 'u'"),
        ({"inputs": ("xs",), "joint_space": True, "outputs": ("u",)}, r"^outputs: a joint-space"),
        ({"inputs": ("xs",), "models": ("static",)}, r"^models: unknown model 'static'"),
        ({"inputs": {"kinematic": ("xs",)}}, r"^inputs: expected an entry for each model"),
        (
            {"inputs": ("xs",), "gains": {"k1_0": ("tp_k_0",)}},
            r"^gains: a name is a \[controller\]",
        ),
        (
            {"inputs": ("xs",), "gains": {"k1": ("tp_k_0",), "k0": ("tp_k_0",)}},
            r"^gains\['k0'\]: 'tp_k_0' is no label, or one named twice",
        ),
    ],
)
def test_bad_registrations_name_the_argument(kwargs, match):
    with pytest.raises(ValueError, match=match):
        vc.register_law(LAW, _proportional, _proportional_values, **kwargs)
    assert LAW not in vc.scenario.spec.LAWS


@pytest.mark.parametrize(
    "gains, match",
    [
        (("k1",), r"^gains: expected a mapping of gain names"),
        ({"k1": "tp_k_0"}, r"^gains\['k1'\]: expected a sequence of labels"),
        ({"k1": ()}, r"^gains\['k1'\]: expected a sequence of labels"),
    ],
)
def test_gains_of_the_wrong_type_are_refused(gains, match):
    with pytest.raises(TypeError, match=match):
        vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs",), gains=gains)
    assert LAW not in vc.scenario.spec.LAWS


def test_a_block_unlike_its_entry_is_refused():
    # The entry says the law reads no estimate; its block does.
    vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs", "xsd", "dxsd"))
    try:
        sc = vc.Scenario.paper().replace(controller={"law": LAW})
        with pytest.raises(ValueError, match=rf"law '{LAW}': its block reads .*xi"):
            vc.build_loop(sc)
    finally:
        vc.unregister_law(LAW)


def test_a_law_reading_a_signal_the_loop_lacks_is_refused():
    vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs", "dq"))
    try:
        with pytest.raises(ValueError, match=r"reads dq, which the kinematic loop does not"):
            vc.build_loop(vc.Scenario.paper().replace(controller={"law": LAW}))
    finally:
        vc.unregister_law(LAW)


def test_a_law_registered_again_is_checked_against_its_new_definition(proportional_law):
    # The block definitions a batch checks scenarios against go with the law.
    from visctrl.run.batch import run_batch

    sc = vc.Scenario.paper().replace(controller={"law": LAW}, simulation={"duration": 0.01})
    (run,) = run_batch(vc.compile(vc.build_loop(sc), jit=False), [sc])
    assert run.ok

    def doubled(scenario):  # another law under the same name: twice the gain
        sys = _proportional(scenario)
        block = block_of(sys)
        return Block(
            "controller", t=block.t, ts=block.ts, x=block.x, u=block.u, p=block.p,
            y=2 * block.y, inputs=block.inputs, outputs=block.outputs, params=block.params,
            p_values=block.p_values,
        ).iosys()  # fmt: skip

    vc.register_law(
        LAW, doubled, _proportional_values, inputs=("xs", "xsd", "dxsd", "xi"),
        models=("kinematic",), replace=True,
    )  # fmt: skip
    (again,) = run_batch(vc.compile(vc.build_loop(sc), jit=False), [sc])
    assert again.ok, again.error


# ----------------------------------------------------------------------------- tuning a law
@pytest.mark.parametrize("law", [law for law in laws() if law.gains])
def test_builtin_gains_set_parameters_of_their_blocks(law):
    # Each declared gain names a [controller] key and, in order, the block's
    # parameters that take its values.
    form = next(e.name for e in estimators() if e.serves(law))
    for model in law.models:
        sc = _scenario(law.name, form, model)
        block = block_of(as_system(law.factory(sc)))
        params = dict(zip(block.params, law.values(sc)[0], strict=True))
        for key, names in law.gains.items():
            assert [params[p] for p in names] == list(getattr(sc.controller, key)), (key, model)


def test_a_law_registered_with_gains_is_tuned(proportional_law):
    vc.register_law(
        LAW, _proportional, _proportional_values, inputs=("xs", "xsd", "dxsd", "xi"),
        models=("kinematic",), gains={"k1": ("tp_k_0", "tp_k_1")}, replace=True,
    )  # fmt: skip
    sc = vc.Scenario.paper().replace(controller={"law": LAW}, simulation={"duration": 0.3})
    opts = vc.TuneOptions(baselines=False, jit=False, max_iter=100)
    r = vc.tune(sc, limits={"u": 2.0}, options=opts)
    assert r.success and r.feasible, r.status
    assert set(r.gains) == {"k1"} and r.start == {"k1": 10.0}
    # The given gains break the limit; the tuned ones are lower, at it.
    assert r.before["peaks"]["u"][0] > 3.0 and max(r.gains.values()) < 10.0
    assert r.scenario.controller.k1 == pytest.approx((r.gains["k1"], r.gains["k1"]))
    run = vc.simulate(r.scenario, backend="compiled")
    assert 2.0 * 0.99 <= run.metrics["u_peak"] <= 2.0 * (1 + opts.recheck_tol)


def test_a_law_that_declares_no_gains_is_not_tuned(proportional_law):
    sc = vc.Scenario.paper().replace(controller={"law": LAW})
    with pytest.raises(vc.TuneError, match=rf"^gains: the '{LAW}' law declares no tunable gains"):
        vc.TuneProblem(sc)
    with pytest.raises(vc.TuneError, match=r"^gains: 'k1' is not a gain .*declares no tunable"):
        vc.TuneProblem(sc, gains=("k1",))


def test_gains_that_name_no_parameter_of_the_block_are_told(proportional_law):
    vc.register_law(
        LAW, _proportional, _proportional_values, inputs=("xs", "xsd", "dxsd", "xi"),
        models=("kinematic",), gains={"k1": ("tp_k_0", "tp_q_1")}, replace=True,
    )  # fmt: skip
    sc = vc.Scenario.paper().replace(controller={"law": LAW})
    with pytest.raises(vc.TuneError, match=r"gain 'k1' sets 'tp_q_1', which its block has no"):
        vc.TuneProblem(sc)


def test_listeners_hear_every_change_and_the_batch_cache_listens(proportional_law):
    # The compiled loops of a law go when it is registered again (batch listens;
    # the registry reaches into no other module).
    from visctrl.run import batch

    heard = []
    listener = vc.registry.on_change(lambda kind, name: heard.append((kind, name)))
    try:
        sc = vc.Scenario.paper().replace(controller={"law": LAW}, simulation={"duration": 0.01})
        batch.compiled_for(sc, jit=False)
        assert any(LAW in key[0] for key in batch._CACHE)
        vc.register_law(
            LAW, _proportional, _proportional_values, inputs=("xs", "xsd", "dxsd", "xi"),
            models=("kinematic",), replace=True,
        )  # fmt: skip
        assert not any(LAW in key[0] for key in batch._CACHE)
        vc.unregister_law(LAW)
        vc.register_law(LAW, _proportional, _proportional_values, inputs=("xs",))
    finally:
        vc.registry.off_change(listener)
    assert heard == [("law", LAW)] * 3
    assert "sys.modules" not in open(vc.registry.entries.__file__).read()


def test_functions_may_be_named_by_reference():
    # Registering by "module:attribute" imports nothing until the first call.
    entry = vc.register_law(
        LAW,
        "visctrl.blocks.builtins:algebraic_pi",
        "visctrl.blocks.builtins:algebraic_pi_values",
        inputs=("xs", "xsd", "dxsd", "xi"),
    )
    try:
        assert isinstance(entry.factory, vc.registry.Lazy)
        sc = vc.Scenario.paper().replace(controller={"law": LAW})
        _assert_values_match(sc)
    finally:
        vc.unregister_law(LAW)
    with pytest.raises(TypeError, match=r"^factory: expected a callable or a 'module:attribute'"):
        vc.register_law(LAW, 3, _proportional_values, inputs=("xs",))
    with pytest.raises(ValueError, match=r"^reference: expected 'module:attribute'"):
        vc.register_law(LAW, "no-colon", _proportional_values, inputs=("xs",))
