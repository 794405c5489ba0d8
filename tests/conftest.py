"""Shared helpers for the tests."""

import numpy as np
import pytest

import visctrl as vc

#: A short kinematic scenario file's text (the paper's arm, 0.2 s).
SHORT = "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n"


def scenario_file(folder, text=SHORT):
    """``folder/s.toml`` holding ``text``."""
    f = folder / "s.toml"
    f.write_text(text)
    return f


def xi_hat(result):
    """Identified xi as a complex array."""
    return result.signals["xi[0]"] + 1j * result.signals["xi[1]"]


def rel_xi_error(result):
    """|xi_hat - xi| / |xi| at every output time."""
    xi = result.scenario.camera.xi
    return np.abs(xi_hat(result) - xi) / abs(xi)


@pytest.fixture(scope="session")
def paper_kinematic_short():
    """The paper's kinematic case over 2 s."""
    return vc.simulate(vc.Scenario.paper().replace(simulation={"duration": 2.0}))


def send_astray(monkeypatch, astray):
    """Dask tasks whose ``astray(tag, tries so far)`` is true go to a worker that is not there.

    The scheduler then holds them as ``no-worker`` while a worker is there: a
    task that no live worker will compute.
    """
    from visctrl.studies.cluster import _Driver

    def where(self, task):
        return {"workers": ["tcp://127.0.0.1:1"]} if astray(task.tag, task.tries) else {}

    monkeypatch.setattr(_Driver, "where", where)


def nlp_pair(nlp, tuner, compiled: bool):
    """IPOPT on CasADi's own NLP ``nlp``, and a getter of the tuner's NLP functions to compare.

    The compiled oracle's (as IPOPT calls them) where ``compiled``, else
    those :meth:`TuneNLP.functions` builds.
    """
    import casadi as ca

    opts = {"ipopt.hessian_approximation": "limited-memory", "print_time": False}
    ref = ca.nlpsol("ref", "ipopt", nlp, opts)
    if compiled:
        return ref, ca.nlpsol("ours", "ipopt", tuner.oracle, opts).get_function
    return ref, {f.name(): f for f in tuner.program.functions()}.get


def assert_nlp_matches(ref, ours, par, bounds, *, bitwise: bool, scaled_atol: bool = False):
    """CasADi's own NLP solver ``ref`` against ``ours`` (a getter of its functions, on ``par``).

    At the start and a point near it: ``nlp_f``, ``nlp_g``, ``nlp_grad_f``,
    ``nlp_jac_g`` (bit for bit, sparsity included, where ``bitwise``; else to
    1e-12, ``ref``'s sparsity within ours) and ``nlp_grad``'s gradient;
    ``scaled_atol``: the absolute tolerance relative to the largest entry.
    """
    import casadi as ca

    def close(got, want):
        atol = 1e-12 * np.abs(want).max() if scaled_atol else 1e-12
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=atol)

    rng = np.random.default_rng(3)
    for x in (bounds["x0"], bounds["x0"] + rng.uniform(-0.3, 0.3, bounds["x0"].size)):
        for name in ("nlp_f", "nlp_g", "nlp_grad_f", "nlp_jac_g"):
            want = ref.get_function(name).call([x, ca.DM()])
            got = ours(name).call([x, par])
            for w, v in zip(want, got, strict=True):
                if bitwise:
                    assert w.sparsity() == v.sparsity(), name
                    np.testing.assert_array_equal(np.array(v.nonzeros()), np.array(w.nonzeros()))
                else:
                    # CasADi's own rules give a finer sparsity and other rounding.
                    assert w.sparsity().is_subset(v.sparsity()), name
                    close(np.array(ca.densify(v)), np.array(ca.densify(w)))
        lam_f, lam_g = 0.7, rng.normal(size=bounds["lbg"].size)
        want = np.array(ref.get_function("nlp_grad")(x, ca.DM(), lam_f, lam_g)[2])
        got = np.array(ours("nlp_grad")(x, par, lam_f, lam_g)[2])
        close(got, want)
