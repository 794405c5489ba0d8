"""The per-frame objects against the sampled blocks they run, and against the mathematics."""

import dataclasses
import re
import time

import control as ct
import numpy as np
import pytest

import visctrl as vc
from visctrl.loops import first_measurement, sampled_estimator
from visctrl.realtime.objects import (
    AlgebraicIdentifier,
    GradientEstimator,
    LeastSquares,
    PILaw,
    RLSEstimator,
)
from visctrl.sampled.camera import camera_inputs
from visctrl.sampled.held import sampled

RATE, NOISE, JUMP_AT = 1000.0, 0.5, 0.15
NAN_FRAME = 57


@pytest.fixture(scope="module")
def run():
    """A noisy sampled loop with lost frames, one NaN frame and a camera jump (0.3 s)."""
    sc = vc.Scenario.paper().replace(
        camera={
            "frame_rate": RATE,
            "noise_px": NOISE,
            "drop_rate": 0.1,
            "seed": 4,
            "jump": [{"at": JUMP_AT, "theta_deg": 60.0}],
        },
        simulation={"duration": 0.3},
    )
    n = round(sc.simulation.duration * RATE) + 1
    w = camera_inputs(sc.camera, n)
    w[0, NAN_FRAME] = np.nan  # the detector gave NaN
    inputs = dict(zip(("noise[0]", "noise[1]", "drop[0]"), w, strict=True))
    res = vc.simulate(sc, backend="compiled", inputs=inputs)
    return sc, res


def _c(res, name):
    return res.signals[f"{name}[0]"] + 1j * res.signals[f"{name}[1]"]


def _block_run(sys, time, u):
    resp = ct.input_output_response(sys, time, u, vc.block_of(sys).x0, return_x=True)
    y = resp.outputs[0] + 1j * resp.outputs[1]
    return y, dict(zip(sys.state_labels, resp.states[:, -1], strict=True))


def _estimator_inputs(res):
    xm, vel = _c(res, "xm"), _c(res, "vel")
    ok = np.isfinite(xm)
    assert (~ok).sum() > 10 and not ok[NAN_FRAME]  # the run has lost frames to bridge
    u = np.vstack([np.where(ok, xm.real, 0), np.where(ok, xm.imag, 0), vel.real, vel.imag, ok])
    return xm, vel, u


def _drive(obj, time, xm, vel):
    # Lost frames as None and as NaN, both.
    out = []
    for k, (t, z, v) in enumerate(zip(time, xm, vel, strict=True)):
        if not np.isfinite(z) and k % 2:
            z = None
        out.append(obj.update(t, z, (v.real, v.imag) if k % 3 else v))
    return np.array(out)


def _windowed(form, **keys):
    if form == "least-squares":
        return LeastSquares(**keys)
    return AlgebraicIdentifier(form=form, **keys)


def _close(a, b, rtol=1e-12):
    # Elementwise relative agreement (the estimates are ~400 px/m, never near 0).
    assert np.all(np.abs(a - b) <= rtol * np.abs(b)), np.max(np.abs(a - b) / np.abs(b))


WINDOWED = [
    ("paper", "never"),
    ("paper", "residual"),
    ("double-integral", "periodic"),
    ("double-integral", "residual"),
    ("least-squares", "periodic"),
]


@pytest.mark.parametrize(("form", "reset"), WINDOWED)
def test_windowed_match_the_sampled_identifier(run, form, reset):
    sc, res = run
    sc = sc.replace(identifier={"form": form, "reset": reset, "reset_window": 0.05})
    xm, vel, u = _estimator_inputs(res)
    ref, states = _block_run(sampled_estimator(sc), res.time, u)
    idn = sc.identifier
    keys = dict(
        t0=idn.t0,
        delta=idn.delta,
        prior=idn.prior,
        guard=idn.guard,
        reset=reset,
        reset_window=idn.reset_window,
        reset_threshold=idn.reset_threshold,
        noise_px=NOISE,
        z_ref=first_measurement(sc),
    )
    obj = _windowed(form, **keys)
    _close(_drive(obj, res.time, xm, vel), ref)
    assert obj.frames == res.time.size
    assert obj.frames_skipped == states["skipped"] == (~np.isfinite(xm)).sum()
    assert obj.resets == states["resets"]
    if reset != "never":
        assert obj.resets >= 1  # the comparison covers restarts
    assert obj.estimate == ref[-1]


def test_identifier_reproduces_the_compiled_loop(run):
    sc, res = run
    xm, vel, _ = _estimator_inputs(res)
    obj = AlgebraicIdentifier(prior=sc.identifier.prior, z_ref=first_measurement(sc))
    _close(_drive(obj, res.time, xm, vel), _c(res, "xi"))


def test_z_ref_defaults_to_the_first_frame_that_arrives(run):
    # Where z_ref matters (the swapping filters start at zero), not only for rounding.
    sc, res = run
    sc = sc.replace(identifier={"form": "gradient", "gain": 200.0})
    xm, vel, u = _estimator_inputs(res)
    xm, vel, u = xm[1:], vel[1:], u[:, 1:]
    xm[0] = np.nan  # the first frame is lost: the second sets z_ref
    u[4, 0] = 0.0
    time = res.time[1:] - res.time[1]
    block = vc.block_of(sampled_estimator(sc))
    obj = GradientEstimator(sc.camera.frame_period, prior=sc.identifier.prior, gain=200.0)
    out = _drive(obj, time, xm, vel)
    for z_ref, same in ((xm[1], True), (0j, False)):
        sys = block.iosys(params={"z_ref_0": z_ref.real, "z_ref_1": z_ref.imag})
        ref, _ = _block_run(sys, time, u)
        assert np.all(np.abs(out - ref) <= 1e-12 * np.abs(ref)) == same


@pytest.mark.parametrize("form", ["gradient", "rls"])
def test_adaptive_match_their_sampled_blocks(run, form):
    sc, res = run
    sc = sc.replace(identifier={"form": form, "gain": 200.0, "forgetting": 0.5})
    xm, vel, u = _estimator_inputs(res)
    ref, _ = _block_run(sampled_estimator(sc), res.time, u)
    idn = sc.identifier
    keys = dict(t0=idn.t0, prior=idn.prior, filter_rate=idn.filter_rate)
    keys["z_ref"] = first_measurement(sc)
    if form == "gradient":
        obj = GradientEstimator(
            sc.camera.frame_period, gain=idn.gain, normalization=idn.normalization, **keys
        )
    else:
        obj = RLSEstimator(sc.camera.frame_period, forgetting=idn.forgetting, p0=idn.p0, **keys)
    out = _drive(obj, res.time, xm, vel)
    _close(out, ref)
    assert np.ptp(out.real) > 1.0  # it adapted: the comparison is not of constants
    assert obj.frames_skipped == (~np.isfinite(xm)).sum()


def test_pi_law_matches_the_sampled_law_and_the_loop(run):
    sc, res = run
    T = sc.camera.frame_period
    xm, xsd, dxsd, xi = (_c(res, s) for s in ("xm", "xsd", "dxsd", "xi"))
    ok = np.isfinite(xm)
    cols = [np.where(ok, xm.real, 0), np.where(ok, xm.imag, 0)]
    for z in (xsd, dxsd, xi):
        cols += [z.real, z.imag]
    sys = sampled(vc.pi_controller(sc.controller), T, rename={"xs": "xm"}, measured="xm")
    ref, _ = _block_run(sys, res.time, np.vstack([*cols, ok]))
    law = PILaw(sc.controller.k1, sc.controller.k0, T)
    out = np.array(
        [
            law.update(t, None if not np.isfinite(a) else a, b, (c.real, c.imag), d)
            for t, a, b, c, d in zip(res.time, xm, xsd, dxsd, xi, strict=True)
        ]
    )
    _close(out, ref)
    _close(out, _c(res, "u"), rtol=1e-11)
    assert law.frames_skipped == (~ok).sum()
    lost = np.flatnonzero(~ok[1:]) + 1
    np.testing.assert_array_equal(out[lost], out[lost - 1])  # the command is held
    assert law.command == out[-1]


# ----------------------------------------------------------------------------- mathematics
XI = -400.0 * np.exp(1j * np.radians(35.0))
C = 300.0 - 150.0j


def _linear_motion(n, seed=0, gaps=True):
    """Frames of ``z = C + XI w`` at uneven times, ``w`` integrating held velocities."""
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.4e-3, 2.5e-3, n)
    t = np.concatenate([[0.0], np.cumsum(h[1:])])
    v = 0.2 * (rng.standard_normal(n) + 1j * rng.standard_normal(n))  # held over (t[k-1], t[k]]
    w = np.concatenate([[0.0], np.cumsum(h[1:] * v[1:])])
    z = C + XI * w
    lost = rng.random(n) < 0.15 if gaps else np.zeros(n, bool)
    lost[0] = False
    return t, [None if a else b for a, b in zip(lost, z, strict=True)], v, lost


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
@pytest.mark.parametrize("t0", [0.0, 0.02])
def test_exact_on_linear_motion_with_uneven_frames_and_gaps(form, t0):
    t, z, v, lost = _linear_motion(120)
    prior = -380.0 + 40j
    keys = dict(t0=t0, delta=0.005, prior=prior)
    obj = _windowed(form, **keys)
    out = np.array([obj.update(*a) for a in zip(t, z, v, strict=True)])
    assert obj.frames_skipped == lost.sum()
    start = np.flatnonzero((t >= t0) & ~lost)[0]
    ready = t - t[start] >= 0.005
    assert np.all(out[~ready] == prior)
    err = np.abs(out[ready] - XI) / abs(XI)
    assert err.max() <= 1e-12, err.max()


def test_periodic_restarts_stay_exact():
    t, z, v, _ = _linear_motion(200, seed=1, gaps=False)
    obj = AlgebraicIdentifier(delta=0.004, prior=-400.0, reset="periodic", reset_window=0.05)
    out = np.array([obj.update(*a) for a in zip(t, z, v, strict=True)])
    # A window restarts at the first frame at least reset_window after its own start.
    starts, k = [0], 0
    while True:
        later = np.flatnonzero(t >= t[k] + 0.05 - 1e-12)
        if not later.size:
            break
        k = later[0]
        starts.append(k)
    assert obj.resets == len(starts) - 1 >= 3
    err = np.abs(out - XI) / abs(XI)
    assert err[t >= 0.004 + t[1]].max() <= 1e-10  # held, then the new window's


def test_restart_holds_then_identifies_again():
    t, z, v, _ = _linear_motion(80, seed=2, gaps=False)
    obj = AlgebraicIdentifier(delta=0.005, prior=-400.0)
    for a in zip(t[:40], z[:40], v[:40], strict=True):
        before = obj.update(*a)
    assert abs(before - XI) <= 1e-10 * abs(XI)
    obj.restart()
    assert obj.resets == 1
    out = np.array([obj.update(*a) for a in zip(t[40:], z[40:], v[40:], strict=True)])
    filling = t[40:] - t[40] < 0.005
    assert np.all(out[filling] == before) and filling.sum() >= 2
    assert np.abs(out[~filling] - XI).max() <= 1e-10 * abs(XI)


def test_reset_replays_from_the_start(run):
    sc, res = run
    xm, vel, _ = _estimator_inputs(res)
    objs = [
        AlgebraicIdentifier(prior=sc.identifier.prior, reset="residual", noise_px=NOISE),
        RLSEstimator(sc.camera.frame_period, prior=sc.identifier.prior),
    ]
    for obj in objs:
        first = _drive(obj, res.time, xm, vel)
        obj.reset()
        assert (obj.frames, obj.frames_skipped, obj.estimate) == (0, 0, sc.identifier.prior)
        np.testing.assert_array_equal(_drive(obj, res.time, xm, vel), first)
    law = PILaw(10.0, 25.0, 0.001)
    a = [law.update(0.001 * k, 1 + 1j * k, 0j, 0j, -400.0) for k in range(5)]
    law.reset()
    assert law.command == 0
    assert [law.update(0.001 * k, 1 + 1j * k, 0j, 0j, -400.0) for k in range(5)] == a


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    ("make", "error", "name"),
    [
        (lambda: AlgebraicIdentifier(delta=-1.0), ValueError, "delta"),
        (lambda: AlgebraicIdentifier(delta="3 ms"), TypeError, "delta"),
        (lambda: AlgebraicIdentifier(form="least-squares"), ValueError, "form"),
        (lambda: AlgebraicIdentifier(prior=0), ValueError, "prior"),
        (lambda: AlgebraicIdentifier(prior="-400"), TypeError, "prior"),
        (lambda: AlgebraicIdentifier(prior=-1e-9j), ValueError, "prior"),
        (lambda: AlgebraicIdentifier(reset="sometimes"), ValueError, "reset"),
        (lambda: AlgebraicIdentifier(noise_px=-0.5), ValueError, "noise_px"),
        (lambda: AlgebraicIdentifier(z_ref=(1.0,)), TypeError, "z_ref"),
        (lambda: LeastSquares(reset_window=0), ValueError, "reset_window"),
        (lambda: GradientEstimator(0.0), ValueError, "dt"),
        (lambda: GradientEstimator(None), TypeError, "dt"),
        (lambda: GradientEstimator(0.001, gain=-1.0), ValueError, "gain"),
        (lambda: RLSEstimator(0.001, forgetting=2.0), ValueError, "forgetting"),
        (lambda: PILaw(-1.0, 25.0, 0.001), ValueError, "k1"),
        (lambda: PILaw(10.0, "x", 0.001), TypeError, "k0"),
        (lambda: PILaw(10.0, 25.0, float("nan")), ValueError, "dt"),
        (lambda: PILaw(10.0, 25.0, True), TypeError, "dt"),
        (lambda: PILaw({10.0: 1, 20.0: 2}, 25.0, 0.001), TypeError, "k1"),  # no order
        (lambda: AlgebraicIdentifier(z_ref={320.0: 1, 240.0: 2}), TypeError, "z_ref"),
        (lambda: AlgebraicIdentifier(z_ref={320.0, 240.0}), TypeError, "z_ref"),
        # A window restarted before it is delta old never gives an estimate.
        (
            lambda: AlgebraicIdentifier(reset="periodic", reset_window=1e-4),
            ValueError,
            "reset_window",
        ),
        (lambda: LeastSquares(reset="residual", reset_window=0.003), ValueError, "reset_window"),
    ],
)
def test_bad_arguments_are_refused_by_name(make, error, name):
    with pytest.raises(error) as err:
        make()
    msg = str(err.value)
    assert msg.startswith(f"{name}") and "\n" not in msg, msg


@pytest.mark.parametrize(
    ("args", "error", "name"),
    [
        ((0.001, 1 + 1j, 0j), ValueError, "t"),  # not later than the previous frame
        (("now", 1 + 1j, 0j), TypeError, "t"),
        ((0.003, "1+1j", 0j), TypeError, "xs"),
        ((0.003, (1.0, 2.0, 3.0), 0j), TypeError, "xs"),
        ((0.003, 1 + 1j, (1.0,)), TypeError, "vel"),
        ((0.003, 1 + 1j, complex("nan")), ValueError, "vel"),
        ((0.003, np.array([[1.0], [2.0]]), 0j), TypeError, "xs"),  # not a pair of numbers
        ((0.003, True, 0j), TypeError, "xs"),
        ((0.003, (True, False), 0j), TypeError, "xs"),
        ((0.003, 1 + 1j, True), TypeError, "vel"),  # the same rule for every point
        ((0.003, 1 + 1j, (1.0, True)), TypeError, "vel"),
        ((0.003, complex("inf"), 0j), ValueError, "xs"),  # lost is None or NaN, not inf
        ((0.003, (np.inf, 1.0), 0j), ValueError, "xs"),
        ((True, 1 + 1j, 0j), TypeError, "t"),  # later than 0.002 as a number, but no time
        ((np.True_, 1 + 1j, 0j), TypeError, "t"),
        ((0.003, {1.0: 0, 2.0: 0}, 0j), TypeError, "xs"),  # two numbers, in no order
        ((0.003, 1 + 1j, {0.1, 0.2}), TypeError, "vel"),
    ],
)
def test_bad_frames_are_refused_by_name(args, error, name):
    obj = AlgebraicIdentifier()
    obj.update(0.002, 1 + 1j, 0j)
    with pytest.raises(error) as err:
        obj.update(*args)
    msg = str(err.value)
    assert msg.startswith(f"{name}:") and "\n" not in msg, msg
    assert obj.frames == 1  # a refused frame leaves no trace
    obj.update(0.003, 2 + 1j, 0.1j)
    assert obj.frames == 2


def test_a_window_longer_than_delta_by_a_few_frames_is_taken():
    ident = AlgebraicIdentifier(reset="periodic", reset_window=0.01)
    assert ident.update(0.0, 1 + 1j, 0.1j) == ident.estimate


@pytest.mark.parametrize("cls", [GradientEstimator, RLSEstimator])
@pytest.mark.parametrize("dt", [10.0, 1e6, 1e300])
def test_a_long_frame_is_refused_before_its_sub_steps_are_built(cls, dt, monkeypatch):
    # Each sub-step is unrolled into the frame's map: a 10 s frame in 1 ms
    # sub-steps would take most of a minute to build.
    from visctrl.realtime import objects as realtime

    def forbidden(*args, **kwargs):
        raise AssertionError("the frame was built before its sub-steps were counted")

    monkeypatch.setattr(realtime, "discretise", forbidden)
    start = time.perf_counter()
    refusal = r"^dt: \d.* RK4 sub-steps a frame, more than 1000 .*limits\.max_frame_substeps"
    with pytest.raises(ValueError, match=refusal) as err:
        cls(dt)
    assert time.perf_counter() - start < 5.0 and "\n" not in str(err.value)


def test_a_frame_of_a_second_is_built():
    est = GradientEstimator(1.0, prior=-400)
    assert est.update(0.0, (320.0, 240.0), 0j) == -400


@pytest.mark.parametrize("name", ["xsd", "dxsd", "xi"])
def test_bad_law_inputs_are_refused_by_name(name):
    law = PILaw(10.0, 25.0, 0.001)
    args = {"xs": 1 + 1j, "xsd": 0j, "dxsd": 0j, "xi": -400 + 0j}
    args[name] = float("inf") + 0j
    with pytest.raises(ValueError, match=f"^{name}:"):
        law.update(0.0, **args)
    args[name] = None
    with pytest.raises(TypeError, match=f"^{name}:"):
        law.update(0.0, **args)
    args[name] = True
    with pytest.raises(TypeError, match=f"^{name}:"):
        law.update(0.0, **args)


def test_every_law_that_reads_xi_refuses_a_zero_and_an_input_given_twice():
    for law in (PILaw(10.0, 25.0, 0.001), vc.for_law("algebraic-pi", 0.001)):
        for zero in (0j, (0.0, 0.0), 0):
            with pytest.raises(ValueError, match=r"^xi: must be non-zero"):
                law.update(0.0, 1 + 1j, 0j, 0j, zero)
        with pytest.raises(TypeError, match=r"xi"):  # PILaw's own signature says it too
            law.update(0.0, 1 + 1j, 0j, 0j, -400 + 0j, xi=-1 + 0j)
        assert law.frames == 0
        assert law.update(0.0, 1 + 1j, 0j, 0j, xi=-400 + 0j) == 10 / 400 * (1 + 1j)


def test_an_input_given_in_order_and_by_name_is_refused():
    law = vc.for_law("algebraic-pi", 0.001)
    with pytest.raises(TypeError, match=r"^xi: given twice, in order and by name"):
        law.update(0.0, 1 + 1j, 0j, 0j, -400 + 0j, xi=-1 + 0j)
    with pytest.raises(TypeError, match=r"^xsd: given twice"):
        law.update(0.0, 1 + 1j, 0j, xsd=0j, xi=-1 + 0j)
    assert law.frames == 0


def test_a_joint_laws_command_is_an_array_whatever_its_joints():
    # Two joints give two numbers, which are joint rates, not a point of the plane.
    law = vc.for_law("transpose-jacobian", 0.001)
    assert law.inputs == ("xsd", "q")
    u = law.update(0.0, 101 + 50j, 100 + 50j, (2.0, -1.5))
    assert isinstance(u, np.ndarray) and u.shape == (2,)
    np.testing.assert_array_equal(law.command, u)
    assert isinstance(PILaw(10.0, 25.0, 0.001).command, complex)


def test_the_clock_is_the_time_given_not_the_callers_array():
    est = AlgebraicIdentifier(prior=-400)
    t = np.array(0.0)
    est.update(t, 1 + 1j, 0j)
    t[...] = 0.5  # the caller's buffer, reused
    est.update(0.1, 2 + 1j, 0.1j)
    assert est.frames == 2


def test_link_lengths_are_numbers():
    for bad in ("12", (True, True), 5, None):
        with pytest.raises(TypeError, match=r"^lengths: expected link lengths \(m\)"):
            vc.kinematics_functions(bad)
    assert vc.kinematics_functions(np.array([0.3, 0.21])).lengths == (0.3, 0.21)


def _docs_loop(substitutions: dict[str, str]) -> dict:
    """The loop of docs/realtime.md's example, run with its lines replaced as given."""
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "docs" / "realtime.md").read_text()
    (block,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    for old, new in substitutions.items():
        assert old in block, old
        block = block.replace(old, new)
    env: dict = {}
    exec(compile(block, "docs/realtime.md", "exec"), env)
    return env


def test_docs_noisy_loop_ranks_the_estimators():
    # docs/realtime.md: with 0.5 px of noise on each axis, least squares ends
    # an order of magnitude closer than the double integral, and the paper's
    # form far off; the median of seeds 0-4, each frame's noise drawn before
    # its loss from the example's generator.
    makers = {
        "least-squares": "visctrl.LeastSquares(prior=-400)",
        "double-integral": 'visctrl.AlgebraicIdentifier(prior=-400, form="double-integral")',
        "paper": "visctrl.AlgebraicIdentifier(prior=-400)",
    }
    median = {}
    for name, maker in makers.items():
        errors = []
        for seed in range(5):
            env = _docs_loop(
                {
                    "ident = visctrl.AlgebraicIdentifier(prior=-400)": f"ident = {maker}",
                    "rng = np.random.default_rng(0)": f"rng = np.random.default_rng({seed})",
                    "frame = xi * w + beta\n": (
                        "frame = xi * w + beta + 0.5 * complex(*rng.standard_normal(2))\n"
                    ),
                }
            )
            errors.append(abs(env["xi_hat"] - env["xi"]) / abs(env["xi"]))
        median[name] = float(np.median(errors))
    assert median["least-squares"] < median["double-integral"] / 5
    assert median["double-integral"] < 0.1
    assert median["paper"] > 1.0


def test_docs_example_runs():
    env = _docs_loop({})
    xi, w = env["xi"], env["w"]
    assert env["ident"].frames_skipped > 100
    assert abs(env["xi_hat"] - xi) <= 1e-10 * abs(xi)
    # With xi known, e'' + 10 e' + 25 e = 0: e(t) = e0 (1 - 5 t) exp(-5 t), 14 e0 exp(-15)
    # at 3 s; the prior's first 3 ms, the frames and the lost ones add a few times that.
    e0 = abs(xi * (0.1 + 0.2j) + env["beta"] - env["target"])
    assert abs(xi * w + env["beta"] - env["target"]) < 10 * 14 * e0 * np.exp(-15.0)


@pytest.mark.parametrize("how", ["copy", "deepcopy", "pickle"])
def test_a_copy_goes_on_alone_from_the_same_state(run, how):
    import copy
    import pickle

    sc, res = run
    xm, vel, _ = _estimator_inputs(res)
    half = res.time.size // 2
    objs = [
        AlgebraicIdentifier(prior=sc.identifier.prior, reset="residual", noise_px=NOISE),
        GradientEstimator(sc.camera.frame_period, prior=sc.identifier.prior, gain=200.0),
    ]
    for obj in objs:
        _drive(obj, res.time[:half], xm[:half], vel[:half])
        twin = {
            "copy": copy.copy,
            "deepcopy": copy.deepcopy,
            "pickle": lambda o: pickle.loads(pickle.dumps(o)),
        }[how](obj)
        assert (twin.frames, twin.frames_skipped, twin.estimate) == (
            obj.frames,
            obj.frames_skipped,
            obj.estimate,
        )
        rest = (res.time[half:], xm[half:], vel[half:])
        a = _drive(obj, *rest)
        assert twin.frames == half  # the original's frames did not reach the copy
        np.testing.assert_array_equal(_drive(twin, *rest), a)


def test_numpy_complex_scalars_are_points():
    a, b = AlgebraicIdentifier(), AlgebraicIdentifier()
    for k, z in enumerate((1 + 1j, 2 + 1j, 3 + 2j)):
        t = 0.001 * (k + 2)
        ea = a.update(t, np.complex64(z), np.complex64(0.1j))
        assert ea == b.update(t, complex(np.complex64(z)), complex(np.complex64(0.1j)))
    assert a.frames == 3 and a.frames_skipped == 0


# ----------------------------------------------------------------------------- resets under noise
def _circle_frames(n, sigma, seed, jump_at=None, turn_deg=30.0):
    """1 kHz frames of the paper's circle and camera, a turn of the camera at ``jump_at``."""
    cam = vc.Scenario.paper().camera
    if jump_at is not None:
        cam = dataclasses.replace(cam, jump=[{"at": jump_at, "theta_deg": 30.0 + turn_deg}])
    segs = [(at, c.xi, c.beta_value) for at, c in cam.segments()]
    t = np.arange(n) * 1e-3
    w = -0.3 + 0.1j + 0.1 * np.exp(1j * (2 * np.pi * t / 6 + 1.0))
    v = np.concatenate([[0j], np.diff(w) / 1e-3])
    xi = np.full(n, segs[0][1])
    beta = np.full(n, segs[0][2])
    for at, x, b in segs[1:]:
        xi[t >= at], beta[t >= at] = x, b
    rng = np.random.default_rng(seed)
    noise = sigma * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
    return t, xi * w + beta + noise, v, xi


def _run_frames(obj, t, z, v):
    return np.array([obj.update(*a) for a in zip(t.tolist(), z.tolist(), v.tolist(), strict=True)])


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_after_a_reset_under_noise_the_estimate_held_until_its_predicted_error_is_small(form):
    # A new window's estimate is used once its predicted RMS error is below
    # tol |xi_held|.  The error, linear in the noise, is Gaussian: beyond
    # k tol |xi_held| once in exp(k^2) frames (k = 4.5: 6e8); and at the frame
    # it is first used, |e|^2 / (tol |xi_held|)^2 is exponential of mean 1
    # (the prediction falls by about 1 % a frame): over 20 runs, a mean of
    # standard deviation 0.22, within [1 - 3 x 0.22, 1 + 4 x 0.22].
    sigma, jump, tol = 1.0, 0.7, vc.IdentifierSpec().reset_tolerance
    keys = dict(prior=-400.0, reset="residual", noise_px=sigma)
    firsts = []
    for seed in range(20):
        t, z, v, xi = _circle_frames(2200 if form == "paper" else 1200, sigma, seed, jump)
        obj = _windowed(form, **keys)
        out = _run_frames(obj, t, z, v)
        assert obj.resets == 1
        k = int(np.argmax(t >= jump))
        held = out[k - 1]
        fresh = out[k:] != held
        start = int(np.argmax(fresh))
        assert fresh[-1] and np.all(fresh[start:])  # held, then the new window's
        err = np.abs(out[k:] - xi[k:])
        assert err[fresh].max() <= 4.5 * tol * abs(held)
        firsts.append((err[start] / (tol * abs(held))) ** 2)
    assert 1 - 3 * 0.22 <= np.mean(firsts) <= 1 + 4 * 0.22
    # Without the tolerance the paper form's first estimates are far off under noise.
    if form == "paper":
        bare = _run_frames(_windowed(form, **keys, reset_tolerance=0.0), t, z, v)
        assert np.abs(bare[k:] / xi[k:] - 1).max() > 1.0


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_a_noise_free_camera_is_exact_again_delta_after_a_reset(form):
    # noise_px = 0: the predicted error is 0, the tolerance delays nothing.
    t, z, v, xi = _circle_frames(600, 0.0, seed=0, jump_at=0.5)
    runs = []
    for tol in (vc.IdentifierSpec().reset_tolerance, 0.0):
        with pytest.warns(RuntimeWarning, match=r"^reset = 'residual' with noise_px = 0"):
            obj = _windowed(form, prior=-400.0, reset="residual", reset_tolerance=tol)
        runs.append(_run_frames(obj, t, z, v))
        assert obj.resets == 1
    np.testing.assert_array_equal(runs[0], runs[1])
    # The reset three frames after the jump, then delta (3 ms) of the old estimate.
    exact = t >= 0.5 + 0.002 + vc.IdentifierSpec().delta - 1e-12
    assert np.abs(runs[0][exact] / xi[exact] - 1).max() <= 1e-9


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.0])
def test_the_noise_estimate_reads_the_cameras_noise(sigma):
    # sigma_hat^2 averages |r_k|^2 / 4 (mean sigma^2, variance sigma^4, lag-one
    # correlation 1/4: long-run variance 1.5 sigma^4) over the last 1000
    # frames: a relative spread of sigma_hat of sqrt(1.5 / 2000) / 2 = 1.4 %;
    # five of them, 7 %.
    t, z, v, _ = _circle_frames(3000, sigma, seed=int(10 * sigma), jump_at=1.5)
    obj = LeastSquares(prior=-400.0, reset="residual", noise_px=sigma)
    assert obj.noise_estimate is None
    _run_frames(obj, t, z, v)
    assert obj.resets == 1  # the jump's residuals are left out
    assert abs(obj.noise_estimate / sigma - 1) <= 0.07
    # Told no noise and no reset, it reads the frames' noise all the same.
    blind = AlgebraicIdentifier(form="double-integral", prior=-400.0)
    _run_frames(blind, t[:1400], z[:1400], v[:1400])
    assert abs(blind.noise_estimate / sigma - 1) <= 0.07
    assert GradientEstimator(0.001).noise_estimate is None


def test_the_default_threshold_gives_no_false_alarm_where_a_low_one_does():
    from scipy import stats

    n, default = 60000, vc.IdentifierSpec().reset_threshold
    # 60 s at 1 kHz and three noise levels: the model expects under 0.05 false alarms.
    assert vc.reset_false_alarm_rate(default) * 3 * n < 0.05
    t, _, v, xi = _circle_frames(n, 0.0, seed=0)
    clean = xi * (-0.3 + 0.1j + 0.1 * np.exp(1j * (2 * np.pi * t / 6 + 1.0)))
    rng = np.random.default_rng(11)
    for sigma in (0.5, 1.0, 2.0):
        z = clean + sigma * (rng.standard_normal(n) + 1j * rng.standard_normal(n))
        obj = LeastSquares(prior=-400.0, reset="residual", noise_px=sigma)
        _run_frames(obj, t, z, v)
        assert obj.resets == 0
    # At 3 noise levels the same frames do reset, no more often than the model allows.
    low = LeastSquares(prior=-400.0, reset="residual", noise_px=sigma, reset_threshold=3.0)
    _run_frames(low, t, z, v)
    assert 1 <= low.resets <= stats.poisson.ppf(1 - 1e-4, vc.reset_false_alarm_rate(3.0) * n)
