"""Closed loops: the error obeys the linear PI dynamics of eq. (13) once xi is identified."""

import copy
import math
import pickle

import control as ct
import numpy as np
import pytest
from conftest import rel_xi_error
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.linalg import expm

import visctrl as vc


def closed_form_error(result, t1):
    """Solution of de/dt + K1 e + K0 int e = 0 from the simulated (e, int e) at t1."""
    k1, k0 = result.scenario.controller.k1, result.scenario.controller.k0
    s, st_ = result.signals, result.states
    i1 = int(np.argmin(np.abs(result.time - t1)))
    t = result.time[i1:]
    out = []
    for i in range(2):
        e1 = s[f"xs[{i}]"][i1] - s[f"xsd[{i}]"][i1]
        w1 = st_[f"controller_int_err_{i}"][i1]
        A = np.array([[-k1[i], -k0[i]], [1.0, 0.0]])
        out.append(np.array([(expm(A * (tk - t[0])) @ [e1, w1])[0] for tk in t]))
    return t, np.vstack(out), i1


def simulated_error(result, i1):
    s = result.signals
    return np.vstack([s[f"xs[{i}]"][i1:] - s[f"xsd[{i}]"][i1:] for i in range(2)])


def test_error_follows_linear_pi_dynamics(paper_kinematic_short):
    r = paper_kinematic_short
    idn = r.scenario.identifier
    t, e_ref, i1 = closed_form_error(r, idn.t0 + idn.delta)
    e = simulated_error(r, i1)
    scale = np.abs(e[:, 0]).max()
    np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-7 * scale)
    # The prior's law before t0 + delta does not obey it: the test can fail.
    t0, e0, j0 = closed_form_error(r, 0.0)
    assert np.abs(simulated_error(r, j0) - e0).max() > 1e-3 * scale


def test_calibrated_law_is_linear_from_the_start():
    sc = vc.Scenario.paper().replace(
        controller={"law": "calibrated-pi"}, simulation={"duration": 1.0}
    )
    r = vc.simulate(sc)
    t, e_ref, i1 = closed_form_error(r, 0.0)
    e = simulated_error(r, i1)
    np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-7 * np.abs(e[:, 0]).max())


@pytest.mark.parametrize("theta_deg", [90.0, -170.0])
def test_dynamic_loop_tracks(theta_deg):
    sc = vc.Scenario.paper("dynamic").replace(
        camera={"theta_deg": theta_deg}, simulation={"duration": 1.5}
    )
    r = vc.simulate(sc)
    err = vc.tracking_error(r.signals)
    assert err[-1] < 0.05 * err[0]
    assert rel_xi_error(r)[r.time >= 0.004].max() < 1e-6


def test_hand_wired_loop_equals_builder():
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.3})
    built = vc.simulate(sc)
    systems = [
        vc.reference(sc.reference, sc.camera),
        vc.camera(sc.camera, sc.arm),
        vc.kinematic_arm(sc.arm),
        vc.algebraic_identifier(
            sc.identifier, z_ref=vc.camera(sc.camera, sc.arm).output(0, [], sc.arm.q0)
        ),
        vc.pi_controller(sc.controller),
    ]
    names = vc.loop_outputs(sc)
    loop = ct.interconnect(systems, inplist=[], outlist=names, outputs=names)
    t, sig, _ = vc.simulate_loop(loop, sc.simulation.time)
    for name in ("xs[0]", "xs[1]", "xi[0]", "u[1]"):
        np.testing.assert_allclose(sig[name], built.signals[name], rtol=1e-7, atol=1e-7)


# ----------------------------------------------------------------- property tests
def _circle_in_workspace(rho, phi, radius):
    return (rho * math.cos(phi), rho * math.sin(phi)), radius


@settings(
    max_examples=8,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow],
)
@given(
    theta=st.floats(-math.pi, math.pi, exclude_min=True),
    scale=st.floats(30_000.0, 120_000.0),
    depth=st.floats(0.3, 3.0),
    rho=st.floats(0.22, 0.36),
    phi=st.floats(math.radians(60.0), math.radians(200.0)),
    radius=st.floats(0.03, 0.1),
)
def test_identification_exact_and_error_converges(theta, scale, depth, rho, phi, radius):
    center, radius = _circle_in_workspace(rho, phi, radius)
    sc = vc.Scenario.paper().replace(
        camera={"theta_deg": math.degrees(theta), "scale": scale, "depth": depth},
        reference={"center": center, "radius": radius},
        simulation={"duration": 1.0, "rtol": 1e-10, "atol": 1e-10},
    )
    # On the fused loop: the interconnect's outputs bit for bit (tests/test_fuse.py), faster.
    r = vc.simulate(sc, backend="fused")
    idn = sc.identifier
    assert rel_xi_error(r)[r.time >= idn.t0 + idn.delta + 1e-3 - 1e-12].max() <= 1e-8
    t, e_ref, i1 = closed_form_error(r, idn.t0 + idn.delta)
    e = simulated_error(r, i1)
    scale_px = np.abs(e[:, 0]).max()
    np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-6 * scale_px)
    # ... and that solution decays: at 1 s the error is below a tenth of its start.
    assert np.hypot(*e[:, -1]) < 0.1 * np.hypot(*e[:, 0])


@pytest.mark.parametrize("shape", ["lemniscate", "circle"])
def test_screen_frame_reference_is_tracked(shape):
    # A path given in pixels on the screen, around the start's image.
    sc = vc.Scenario.paper()
    xs0 = vc.loops.first_measurement(sc)
    sc = sc.replace(
        reference={"shape": shape, "frame": "screen", "center": tuple(xs0 + 10.0), "radius": 20.0},
        simulation={"duration": 1.5, "rtol": 1e-9, "atol": 1e-9},
    )
    r = vc.simulate(sc)
    t = r.time
    # The reference is the path itself, in pixels.
    w = sc.reference.omega
    x_ref = xs0[0] + 10.0 + 20.0 * (np.cos(w * t) if shape == "circle" else np.sin(w * t))
    np.testing.assert_allclose(r.signals["xsd[0]"], x_ref, rtol=0, atol=1e-9)
    err = vc.tracking_error(r.signals)
    assert err[-1] < 0.02 * err[0]


def _response(loop, periods=6):
    T = np.arange(periods) * loop.dt if loop.isdtime(strict=True) else np.linspace(0, 0.02, 5)
    return ct.input_output_response(loop, T, 0, vc.initial_state(loop)).outputs


_SAMPLED = vc.Scenario.paper().replace(camera={"frame_rate": 100.0, "noise_px": 0.3})


@pytest.mark.parametrize(
    "make",
    [
        lambda: vc.kinematic_loop(),
        lambda: vc.dynamic_loop(),
        lambda: vc.kinematic_loop(_SAMPLED),
        lambda: vc.fuse(vc.kinematic_loop()),
    ],
    ids=["kinematic", "dynamic", "sampled", "fused"],
)
def test_a_ready_loop_pickles_to_one_that_runs_the_same(make):
    loop = make()
    twin = pickle.loads(pickle.dumps(loop))
    assert type(twin) is type(loop) and twin.output_labels == loop.output_labels
    np.testing.assert_array_equal(_response(twin), _response(loop))


def test_a_copy_of_a_loop_evaluates_its_own_blocks():
    loop = vc.kinematic_loop()
    ref = _response(loop)
    twins = [copy.copy(loop), copy.deepcopy(loop), pickle.loads(pickle.dumps(loop))]

    def spent(*args):
        raise AssertionError("the original loop was evaluated")

    loop._rhs = loop._out = spent  # python-control's closures would call these
    for twin in twins:
        np.testing.assert_array_equal(_response(twin), ref)
