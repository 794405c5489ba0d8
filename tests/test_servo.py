"""``FrameServo``: an estimator and a law in one compiled call, frame for frame the two objects."""

from __future__ import annotations

import copy
import pickle
import warnings

import numpy as np
import pytest

import visctrl as vc
from visctrl.backends.compiled import jit_available
from visctrl.realtime import FrameServo
from visctrl.realtime.image import Handedness

XI = 400 * np.exp(1j * np.radians(35))  # an upright camera
BETA = 330 + 250j
DT = 1e-3
XSD, DXSD = 300 + 200j, 2 - 1j
BACKENDS = [False] + ([True] if jit_available() else [])


def _curve(t):
    """A smooth path of the end point (m), moving in two directions."""
    return 0.3 + 0.25j + 0.06 * np.exp(2.1j * t) + 0.02 * np.exp(-5.3j * t + 0.4j) * t


def _frames(n=600, lost=(), nan=()):
    t = DT * np.arange(n)
    w = _curve(t)
    vel = np.concatenate([[0j], np.diff(w) / DT])
    z = [complex(v) for v in XI * w + BETA]
    for k in lost:
        z[k] = None
    for k in nan:
        z[k] = complex(np.nan, np.nan)
    return [float(v) for v in t], z, [complex(v) for v in vel]


def _pair(make_est, make_law):
    return make_est(), make_law()


def _run_objects(est, law, frames):
    return [
        law.update(t, z, XSD, DXSD, est.update(t, z, v)) for t, z, v in zip(*frames, strict=True)
    ]


def _run_servo(servo, frames):
    return [servo.update(t, z, v, XSD, DXSD) for t, z, v in zip(*frames, strict=True)]


CASES = {
    "paper": (
        lambda: vc.AlgebraicIdentifier(prior=-400.0, delta=0.01),
        lambda: vc.PILaw(10.0, 25.0, DT),
    ),
    "least-squares": (
        lambda: vc.LeastSquares(prior=300.0, delta=0.02),
        lambda: vc.PILaw(5.0, 4.0, DT),
    ),
    "given z_ref": (
        lambda: vc.AlgebraicIdentifier(prior=300.0, z_ref=BETA + 1j),
        lambda: vc.PILaw(10.0, 25.0, DT),
    ),
    "gradient": (lambda: vc.GradientEstimator(DT, prior=300.0), lambda: vc.PILaw(10.0, 25.0, DT)),
}  # fmt: skip


@pytest.mark.parametrize("compiled", BACKENDS)
@pytest.mark.parametrize("case", sorted(CASES))
def test_the_servo_is_the_two_objects_frame_for_frame(case, compiled):
    make_est, make_law = CASES[case]
    frames = _frames(lost=(5, 90, 91, 300), nan=(40, 250))
    est, law = make_est(), make_law()
    want = _run_objects(est, law, frames)
    servo = FrameServo(make_est(), make_law(), compiled=compiled)
    assert servo._frames.compiled is compiled
    got = _run_servo(servo, frames)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert servo.estimate == pytest.approx(est.estimate, rel=1e-12)
    assert servo.command == pytest.approx(law.command, rel=1e-12)
    assert (servo.frames, servo.frames_skipped) == (est.frames, est.frames_skipped) == (600, 6)
    assert abs(want[-1]) > 1e-3  # the law commanded something


def test_a_bumpless_law_starts_at_zero_in_the_servo_too():
    frames = _frames(lost=(0, 1))
    est, law = vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT, bumpless=True)
    want = _run_objects(est, law, frames)
    servo = FrameServo(
        vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT, bumpless=True)
    )
    got = _run_servo(servo, frames)
    assert got[2] == want[2] == 0  # the first frame that arrived
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)
    assert abs(want[-1]) > 1e-3


def test_a_late_cameras_law_is_refused():
    # The compensated law reads the end point's motion now and its estimator
    # the frame's: one vel (or position) a call cannot be both.
    law = vc.PILaw(10.0, 25.0, DT, latency_frames=1)
    assert law.inputs == ("xsd", "dxsd", "xi", "vel")
    with pytest.raises(ValueError, match=r"^law: .* compensates a late camera.* two objects$"):
        FrameServo(vc.AlgebraicIdentifier(prior=-400.0), law)


def test_inputs_by_name_and_positions_are_the_objects_own():
    frames = _frames(200)
    t, z, v = frames
    est, law = vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT)
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    w = [complex(c) for c in _curve(np.array(t))]
    for k in range(200):
        a = law.update(t[k], z[k], XSD, DXSD, est.update(t[k], z[k], position=w[k]))
        if k % 3 == 0:
            b = servo.update(t[k], z[k], xsd=XSD, dxsd=DXSD, position=w[k])
        elif k % 3 == 1:
            b = servo.update(t[k], z[k], dxsd=DXSD, xsd=XSD, position=w[k])
        else:
            b = servo.update(t[k], z[k], position=w[k], xsd=(XSD.real, XSD.imag), dxsd=DXSD)
        assert b == pytest.approx(a, rel=1e-12, abs=1e-12), k
    assert est.estimate == pytest.approx(servo.estimate, rel=1e-12)


@pytest.mark.parametrize(
    "args, named, error, match",
    [
        ((0.0, 1 + 1j, 0j, XSD), {}, TypeError, r"^dxsd: missing"),
        ((0.0, 1 + 1j, 0j, XSD, DXSD, 1j), {}, TypeError,
         r"^vel: expected 3 inputs after xs \(vel, xsd, dxsd\)"),
        ((0.0, 1 + 1j, 0j, XSD), {"xsd": XSD, "dxsd": DXSD}, TypeError, r"xsd"),
        ((0.0, 1 + 1j, 0j, XSD, DXSD), {"position": 0j}, TypeError,
         r"^vel: give the velocity or position="),
        ((0.0, 1 + 1j, complex(np.nan, 0), XSD, DXSD), {}, ValueError, r"^vel"),
        ((0.0, 1 + 1j, True, XSD, DXSD), {}, TypeError, r"^vel"),
        ((0.0, complex(np.inf, 0), 0j, XSD, DXSD), {}, ValueError, r"^xs"),
        ((float("nan"), 1 + 1j, 0j, XSD, DXSD), {}, ValueError, r"^t: must be a finite time"),
        ((True, 1 + 1j, 0j, XSD, DXSD), {}, (TypeError, ValueError), r"^t"),
    ],
)  # fmt: skip
def test_bad_frames_are_refused_by_name_and_change_nothing(args, named, error, match):
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    t, z, v = _frames(50)
    for k in range(50):
        servo.update(t[k] - 1.0, z[k], v[k], XSD, DXSD)  # the lean path is on from here
    before = (servo.state, servo.estimate, servo.command, servo.frames, servo._last)
    with pytest.raises(error, match=match):
        servo.update(*args, **named)
    assert (servo.state, servo.estimate, servo.command, servo.frames, servo._last) == before


def test_a_time_that_does_not_increase_is_refused_on_the_lean_path():
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    servo.update(0.0, 1 + 1j, 0j, XSD, DXSD)
    servo.update(0.001, 1 + 1j, 0j, XSD, DXSD)
    with pytest.raises(ValueError, match=r"^t: must be later than the previous frame's"):
        servo.update(0.001, 1 + 1j, 0j, XSD, DXSD)
    with pytest.raises(TypeError, match=r"^foo: not an input of this servo \(vel, xsd, dxsd\)"):
        FrameServo.update(servo, 0.002, 1 + 1j, 0j, XSD, DXSD, foo=1)
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'foo'"):
        servo.update(0.002, 1 + 1j, 0j, XSD, DXSD, foo=1)
    assert servo.frames == 2


def test_what_the_servo_cannot_compose_is_refused():
    with pytest.raises(TypeError, match=r"^estimator: expected a per-frame estimator"):
        FrameServo(vc.PILaw(10.0, 25.0, DT), vc.PILaw(10.0, 25.0, DT))
    with pytest.raises(TypeError, match=r"^law: expected a per-frame law"):
        FrameServo(vc.AlgebraicIdentifier(), vc.AlgebraicIdentifier())
    with pytest.raises(ValueError, match=r"^estimator: .* no estimator of xi"):
        FrameServo(vc.for_estimator("broyden", DT), vc.PILaw(10.0, 25.0, DT))
    with pytest.raises(ValueError, match=r"^law: .* no task-space law reading xi"):
        FrameServo(vc.AlgebraicIdentifier(), vc.for_law("broyden-pi", DT))


def test_the_handedness_sums_are_the_checks_own():
    t, z, v = _frames(400, lost=(7, 8))
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    check = Handedness()
    before = None
    for tk, zk, vk in zip(t, z, v, strict=True):
        servo.update(tk, zk, vk, XSD, DXSD)
        check.add(zk, vk * (tk - before) if before is not None else 0j)
        before = tk
    st = servo.state

    def pair(name):
        return complex(st[f"servo.{name}_0"], st[f"servo.{name}_1"])

    got = [st["servo.n"], pair("sw"), pair("sz"), st["servo.ww"], pair("zcw"), pair("zw"),
           st["servo.zz"], pair("w2")]  # fmt: skip
    np.testing.assert_allclose(got, check._sums, rtol=1e-12)
    assert got[0] == 398


@pytest.mark.parametrize("rate", [1000.0, 60.0, 20.0])
@pytest.mark.parametrize("mirrored", [False, True])
def test_the_verdict_comes_at_the_estimators_frame(rate, mirrored):
    n = int(3 * rate)
    t = [k / rate for k in range(n)]
    w = [complex(c) for c in _curve(np.array(t))]
    z = [complex(c) for c in XI * np.array(w) + BETA + 0.3 * np.sin(np.arange(n))]
    if mirrored:
        z = [c.conjugate() for c in z]
    est = vc.AlgebraicIdentifier(prior=-400.0)
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, 1 / rate))
    at = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        for k in range(n):
            est.update(t[k], z[k], position=w[k])
            servo.update(t[k], z[k], position=w[k], xsd=XSD, dxsd=DXSD)
            for name, obj in (("est", est), ("servo", servo)):
                if obj.handedness is not None and name not in at:
                    at[name] = (k, obj.handedness)
    assert at["servo"] == at["est"]
    assert at["est"][1] == ("mirror" if mirrored else "direct")


def test_a_frozen_camera_is_refused_as_the_law_refuses_a_zero_estimate():
    # The image stuck while the arm moves: the window's estimate is 0.
    est = vc.AlgebraicIdentifier(prior=-400.0, delta=0.01)
    law = vc.PILaw(10.0, 25.0, DT)
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0, delta=0.01), vc.PILaw(10.0, 25.0, DT))
    refused = 0
    for k in range(60):
        t, z, v = k * DT, 320 + 240j, 0.05 + 0.02j
        xi = est.update(t, z, v)
        try:
            want = law.update(t, z, XSD, DXSD, xi)
        except ValueError as err:
            assert str(err).startswith("xi: must be non-zero")
            before = (servo.state, servo.estimate, servo.command, servo.frames)
            with pytest.raises(ValueError, match=r"^xi: the estimate at this frame is zero"):
                servo.update(t, z, v, XSD, DXSD)
            assert (servo.state, servo.estimate, servo.command, servo.frames) == before
            refused += 1
            continue
        assert servo.update(t, z, v, XSD, DXSD) == pytest.approx(want, rel=1e-12, abs=1e-12)
    assert refused > 40


def test_mirrored_frames_are_told_once_at_the_callers_line():
    t, z, v = _frames(1500)
    rows_down = [complex(c.real, -c.imag) for c in z]
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    with pytest.warns(RuntimeWarning, match=r"^xs: the frames follow a mirror image") as told:
        for tk, zk, vk in zip(t, rows_down, v, strict=True):
            servo.update(tk, zk, vk, XSD, DXSD)
    assert len(told) == 1 and told[0].filename == __file__
    assert servo.handedness == "mirror"
    upright = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for tk, zk, vk in zip(t, z, v, strict=True):
            upright.update(tk, zk, vk, XSD, DXSD)
    assert upright.handedness == "direct"


def test_a_copy_and_a_pickle_go_on_alone_and_reset_replays():
    frames = _frames(400, lost=(100,))
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0), vc.PILaw(10.0, 25.0, DT))
    first = _run_servo(servo, [f[:200] for f in frames])
    twins = [copy.copy(servo), copy.deepcopy(servo), pickle.loads(pickle.dumps(servo))]
    rest = _run_servo(servo, [f[200:] for f in frames])
    for twin in twins:
        assert twin.frames == 200 and twin._frames is not servo._frames
        assert _run_servo(twin, [f[200:] for f in frames]) == rest
    servo.reset()
    assert servo.frames == 0 and servo.estimate == -400
    assert _run_servo(servo, frames) == first + rest


def test_restart_begins_a_new_window():
    frames = _frames(300)
    servo = FrameServo(vc.AlgebraicIdentifier(prior=-400.0, delta=0.01), vc.PILaw(10.0, 25.0, DT))
    _run_servo(servo, [f[:150] for f in frames])
    assert servo.estimate == pytest.approx(XI, rel=1e-9)
    servo.restart()
    assert servo.resets == 1
    _run_servo(servo, [f[150:] for f in frames])
    assert servo.estimate == pytest.approx(XI, rel=1e-9)


def test_the_lean_path_takes_only_names_no_local_shares():
    from visctrl.realtime.servo import _lean_names

    assert _lean_names(("vel", "xsd", "dxsd")) and _lean_names(("w", "f", "total"))
    for odd in ("_u", "t", "xs", "position", "more", "self", "class", "ｆ", "a b", "x[0]"):
        assert not _lean_names(("vel", odd)), odd


def test_a_servo_is_freed_without_the_cycle_collector():
    import gc
    import weakref

    servo = FrameServo(vc.AlgebraicIdentifier(), vc.PILaw(10.0, 25.0, DT), compiled=False)
    assert isinstance(servo, FrameServo) and type(servo).__name__ == "FrameServo"
    gone = weakref.ref(servo)
    gc.disable()
    try:
        del servo
        assert gone() is None
    finally:
        gc.enable()
    with pytest.raises(TypeError, match=r"^compiled: expected True, False or None"):
        FrameServo(vc.AlgebraicIdentifier(), vc.PILaw(10.0, 25.0, DT), compiled="no")


@pytest.mark.parametrize("servo", [False, True])
def test_frames_at_another_rate_than_the_laws_dt_are_told_once(servo):
    # PILaw(..., 1e-3) at a 50 Hz camera steps its integral by 1 ms a frame
    # of 20 ms: its K0 is a twentieth of the one asked for.
    def run(fps, dt=1e-3):
        law = vc.PILaw(5.0, 6.0, dt)
        obj = FrameServo(vc.LeastSquares(prior=-400.0), law, compiled=False) if servo else law
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            for k in range(6):
                if servo:
                    obj.update(k / fps, 320 + 240j, 0j, 300 + 200j, 0j)
                else:
                    obj.update(k / fps, 320 + 240j, 300 + 200j, 0j, -400 + 0j)
        return [str(w.message) for w in seen if w.category is RuntimeWarning], seen

    told, seen = run(50.0)
    name = "FrameServo" if servo else "PILaw"
    assert told == [
        f"t: frames 20 ms apart, where {name} was made for dt = 1 ms, by which it steps "
        "each frame; give dt the camera's frame period"
    ]
    assert seen[0].filename == __file__  # the user's line
    assert run(1000.0)[0] == [] and run(50.0, dt=0.02)[0] == []
    assert run(1000.0 * 1.05)[0] == []  # a timestamp's jitter is no other rate


def test_the_interval_is_the_cameras_whatever_the_servo_refuses():
    # The second frame refused (its estimate not finite): it still measured
    # the camera's interval, told at most once, and never against the first
    # frame across the refused one.
    def run(dt):
        servo = FrameServo(vc.LeastSquares(prior=-400.0), vc.PILaw(5.0, 6.0, dt), compiled=False)
        with warnings.catch_warnings(record=True) as seen:
            warnings.simplefilter("always")
            servo.update(0.0, 320 + 240j, 0.01 + 0j, 300 + 200j, 0j)
            with pytest.raises(ValueError, match="^xi: "):  # refused in the compiled map
                servo.update(0.02, 1e307 + 240j, 0.01 + 0j, 300 + 200j, 0j)
            for k in (2, 3, 4):
                servo.update(0.02 * k, 320 + 240j - 0.08 * k, 0.01 + 0j, 300 + 200j, 0j)
        return [str(w.message)[:27] for w in seen if w.category is RuntimeWarning]

    assert run(0.02) == []
    assert run(1e-3) == ["t: frames 20 ms apart, wher"]


def test_an_estimator_made_for_another_dt_than_its_law_is_refused():
    est = vc.for_estimator("gradient", 1e-3, prior=-400.0)
    with pytest.raises(ValueError, match=r"^estimator: made for dt = 0.001 s and the law for 0.02"):
        FrameServo(est, vc.PILaw(5.0, 6.0, 0.02), compiled=False)
    with pytest.warns(RuntimeWarning, match=r"^t: frames 20 ms apart, where RegisteredEstimator"):
        for k in range(3):
            est.update(0.02 * k, 320 + 240j, 0.01j)
