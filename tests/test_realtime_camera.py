"""A real camera's frames in ``visctrl.realtime``: the image convention, positions, handedness."""

import copy
import pickle
import warnings

import numpy as np
import pytest

import visctrl as vc
from visctrl.realtime.image import Handedness

XI = 400 * np.exp(1j * np.radians(35))  # an upright camera: xi ~ +f s / Z
BETA = 330 + 250j


def _curve(t):
    """A smooth planar path of the end point (m) whose velocity varies within a frame."""
    return 0.3 + 0.25j + 0.06 * np.exp(2.1j * t) + 0.02 * np.exp(-5.3j * t + 0.4j) * t


def _frames(rate=60.0, n=150):
    t = np.arange(n) / rate
    return t, _curve(t), XI * _curve(t) + BETA


def test_image_point_takes_the_row_axis_up():
    assert vc.image_point(320.0, 240.0) == 320 - 240j
    np.testing.assert_array_equal(vc.image_point([1.0, 2.0], [3.0, 4.0]), [1 - 3j, 2 - 4j])
    assert vc.image_point(np.int64(3), 4) == 3 - 4j
    with pytest.raises(ValueError, match=r"^column: must be finite \(or NaN"):
        vc.image_point(-np.inf, 1.0)
    with pytest.raises(ValueError, match=r"^row: must be finite"):
        vc.image_point(1.0, [2.0, np.inf])
    with pytest.raises(ValueError, match=r"^row: \(3,\) coordinates against column's \(2,\)"):
        vc.image_point([1.0, 2.0], [1.0, 2.0, 3.0])
    for bad in ("1", None, 1 + 1j, True):
        with pytest.raises(TypeError, match=r"^column: expected a pixel coordinate"):
            vc.image_point(bad, 2.0)


def test_a_marker_not_found_is_a_frame_that_did_not_arrive():
    # A detector's NaN centroid passes through image_point as NaN: a lost frame.
    assert np.isnan(vc.image_point(np.nan, 3.0).real)
    est = vc.AlgebraicIdentifier(prior=-400.0)
    assert est.update(0.0, vc.image_point(np.nan, 3.0), 0j) == -400
    assert est.frames_skipped == 1
    law = vc.PILaw(10.0, 25.0, 1e-3)
    assert law.update(0.0, vc.image_point(float("nan"), np.nan), 0j, 0j, -400 + 0j) == 0
    assert law.frames_skipped == 1


@pytest.mark.parametrize("form", ["paper", "double-integral", "least-squares"])
def test_the_end_points_positions_give_the_exact_mean_velocity(form):
    # The velocity varies within each 60 Hz frame: its displacement over the
    # frame is the mean the identifier is exact with, the instantaneous one is not.
    t, w, z = _frames()
    make = vc.LeastSquares if form == "least-squares" else vc.AlgebraicIdentifier
    keys = {} if form == "least-squares" else {"form": form}
    by_position = make(delta=0.05, prior=300.0, **keys)
    by_rate = make(delta=0.05, prior=300.0, **keys)
    h = 1e-7
    for tk, wk, zk in zip(t, w, z, strict=True):
        exact = by_position.update(tk, zk, position=wk)
        rate = (_curve(tk + h) - _curve(tk - h)) / (2 * h)
        biased = by_rate.update(tk, zk, rate)
    assert abs(exact - XI) / abs(XI) <= 1e-11
    assert abs(biased - XI) / abs(XI) > 1e-4


def test_a_position_is_the_same_as_its_mean_velocity():
    t, w, z = _frames(n=40)
    a, b = vc.AlgebraicIdentifier(delta=0.05), vc.AlgebraicIdentifier(delta=0.05)
    for k in range(t.size):
        mean = 0j if k == 0 else (w[k] - w[k - 1]) / (t[k] - t[k - 1])
        assert a.update(t[k], z[k], position=(w[k].real, w[k].imag)) == b.update(t[k], z[k], mean)


def test_velocity_and_position_are_one_or_the_other():
    obj = vc.AlgebraicIdentifier()
    with pytest.raises(TypeError, match=r"^vel: give the velocity or position=, not both$"):
        obj.update(0.0, 1 + 1j, 0j, position=0.1 + 0.2j)
    with pytest.raises(TypeError, match=r"^vel: expected the end point's velocity .* got None$"):
        obj.update(0.0, 1 + 1j)
    with pytest.raises(TypeError, match=r"^position: expected a complex number"):
        obj.update(0.0, 1 + 1j, position="here")
    obj.update(0.0, 1 + 1j, position=0.1 + 0.2j)
    with pytest.raises(ValueError, match=r"^t: must be later"):
        obj.update(0.0, 1 + 1j, position=0.1 + 0.3j)
    assert obj.frames == 1  # a refused frame leaves no trace


def test_mirrored_frames_are_told_once_and_upright_ones_are_not():
    t, w, z = _frames()
    rows_down = [complex(c.real, -c.imag) for c in z]  # column + j row: x + j y mirrored
    mirrored = vc.AlgebraicIdentifier()
    with pytest.warns(RuntimeWarning, match=r"^xs: the frames follow a mirror image") as told:
        for tk, wk, zk in zip(t, w, rows_down, strict=True):
            mirrored.update(tk, zk, position=wk)
    assert len(told) == 1 and mirrored.handedness == "mirror"
    upright = vc.AlgebraicIdentifier()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for tk, wk, zk in zip(t, w, rows_down, strict=True):
            upright.update(tk, vc.image_point(zk.real, zk.imag), position=wk)
    assert upright.handedness == "direct"


def test_handedness_waits_for_motion_in_two_directions_and_above_the_noise():
    t, w, z = _frames()
    dw = np.diff(w, prepend=w[0])
    line = Handedness()
    for k in range(100):  # along one line a mirror is a rotation: no verdict
        line.add(XI.conjugate() * 0.01 * k * (1 - 1j), 0.01 * (1 + 1j))
    assert line.verdict is None
    small = Handedness(decide_px=50.0)  # beyond the path's spread
    for zk, d in zip(z, dw, strict=True):
        small.add(zk, d)
    assert small.verdict is None
    rng = np.random.default_rng(0)
    noisy = Handedness()
    verdicts = [noisy.add(zk + 0.5 * complex(*rng.normal(size=2)), d)
                for zk, d in zip(z, dw, strict=True)]  # fmt: skip
    assert noisy.verdict == "direct" and verdicts.count("direct") == 1
    lost = Handedness()
    for k, (zk, d) in enumerate(zip(z, dw, strict=True)):  # every third frame lost
        lost.add(None if k % 3 else np.conj(zk), d)
    assert lost.verdict == "mirror"


@pytest.mark.parametrize("how", [copy.copy, copy.deepcopy, lambda o: pickle.loads(pickle.dumps(o))])
def test_a_copy_keeps_the_last_position_and_the_handedness_check(how):
    t, w, z = _frames(n=60)
    obj = vc.AlgebraicIdentifier(delta=0.05)
    for k in range(30):
        obj.update(t[k], z[k], position=w[k])
    twin = how(obj)
    assert twin._hand is not obj._hand
    for k in range(30, 60):
        assert twin.update(t[k], z[k], position=w[k]) == obj.update(t[k], z[k], position=w[k])
    assert twin.handedness == obj.handedness == "direct"


def test_numeric_kinematics_are_exported():
    arm = vc.Scenario.paper().arm
    k = vc.kinematics_functions(arm)
    assert k is vc.kinematics_functions(arm.link_lengths)
    q = (0.4, -1.1)
    x, y = k.position(q)
    l1, l2 = arm.link_lengths
    assert k.point(q) == pytest.approx(
        l1 * np.exp(1j * q[0]) + l2 * np.exp(1j * (q[0] + q[1])), abs=1e-15
    )
    assert complex(x, y) == k.point(q)
    with pytest.raises(ValueError, match=r"^lengths: expected finite link lengths > 0"):
        vc.kinematics_functions((0.3, -0.1))
    with pytest.raises(TypeError, match=r"^lengths: expected link lengths"):
        vc.kinematics_functions("ab")


def _rest_and_move(excitation, form):
    """A 1 kHz loop that moves, rests (restarted there), and moves again, 0.5 px of noise."""
    xi = -400 * np.exp(1j * np.radians(30))
    # The excitation guard alone: no tolerance on the restarted window's predicted error.
    keys = {"noise_px": 0.5, "excitation": excitation, "prior": -400.0, "reset_tolerance": 0.0}
    obj = vc.LeastSquares(**keys) if form == "ls" else vc.AlgebraicIdentifier(form=form, **keys)
    rng = np.random.default_rng(1)
    w, out = 0.3 + 0.2j, {}
    for k in range(3500):
        t = k * 1e-3
        v = 0.05 * np.exp(3j * t) if (t < 0.5 or t > 2.5) else 0j
        if k == 1000:
            obj.restart()  # at rest: the new window has nothing to go on
        out[k] = obj.update(t, xi * w + 320 + 240j + 0.5 * complex(*rng.normal(size=2)), v)
        w += v * 1e-3
    return {k: abs(x - xi) / abs(xi) for k, x in out.items()}, out


@pytest.mark.parametrize("form", ["ls", "double-integral"])
def test_a_window_without_excitation_holds_the_last_good_estimate(form):
    guarded, held = _rest_and_move(5.0, form)
    bare, _ = _rest_and_move(0.0, form)
    # The new window's first tenth of a second of motion: a few pixels, in 0.5 px of noise.
    first = range(2510, 2600)
    assert max(bare[k] for k in first) > 10 * max(guarded[k] for k in first)
    assert all(held[k] == held[999] for k in first)  # the estimate before the restart
    assert guarded[999] < 0.02 and guarded[3499] < 0.02  # then its own, once excited
    assert held[3499] != held[999]


def test_the_excitation_guard_leaves_a_noise_free_camera_exact():
    t, w, z = _frames()
    obj = vc.LeastSquares(delta=0.05, prior=300.0, excitation=1e6)  # noise_px 0: no guard
    for tk, wk, zk in zip(t, w, z, strict=True):
        xi = obj.update(tk, zk, position=wk)
    assert abs(xi - XI) / abs(XI) <= 1e-11
    with pytest.raises(vc.ScenarioError, match=r"^identifier.excitation: "):
        vc.Scenario.paper().replace(identifier={"excitation": -1.0})


def test_a_residual_reset_without_the_cameras_noise_is_warned_of_at_the_callers_line():
    with pytest.warns(RuntimeWarning, match=r"^reset = 'residual' with noise_px = 0") as told:
        vc.LeastSquares(reset="residual")
    assert told[0].filename == __file__
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vc.LeastSquares(reset="residual", noise_px=0.5)
        vc.for_estimator("least-squares", reset="residual", noise_px=0.5)


def test_a_stiff_sampled_loop_is_warned_of_before_the_compiled_back_end_runs_it(monkeypatch):
    from visctrl.run import batch

    s = vc.Scenario.paper().replace(camera={"frame_rate": 100.0}, simulation={"duration": 0.05})
    assert vc.loops.frame_substeps(s) == 10
    monkeypatch.setattr(batch, "_CACHE", {})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        batch.compiled_for(s, jit=False)  # 10 sub-steps: no word
    monkeypatch.setattr(batch, "STIFF_SUBSTEPS", 5)
    monkeypatch.setattr(batch, "_CACHE", {})
    with pytest.warns(RuntimeWarning, match=r"^camera.frame_rate: the arm needs 10 RK4 sub-steps"):
        batch.compiled_for(s, jit=False)
    # Through visctrl.simulate, at the caller's line.
    monkeypatch.setattr(batch, "_CACHE", {})
    with pytest.warns(RuntimeWarning, match=r"^camera.frame_rate: the arm needs 10") as told:
        vc.simulate(s, backend="compiled")
    assert [w.filename for w in told if "sub-steps" in str(w.message)] == [__file__]


def test_the_screen_reference_is_the_sampled_loops():
    s = vc.Scenario.paper().replace(camera={"frame_rate": 100.0}, simulation={"duration": 0.3})
    sig = vc.simulate(s).signals
    ref = vc.ScreenReference(s)
    t = s.simulation.time
    got = np.array([ref.at(float(tk)) for tk in t])
    np.testing.assert_allclose(got[:, 0], sig["xsd[0]"] + 1j * sig["xsd[1]"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[:, 1], sig["dxsd[0]"] + 1j * sig["dxsd[1]"], rtol=0, atol=1e-9)
    with pytest.raises(TypeError, match=r"^dt: required"):
        vc.ScreenReference(vc.Scenario.paper())
    with pytest.raises(TypeError, match=r"^t: expected a time"):
        ref.at("now")
