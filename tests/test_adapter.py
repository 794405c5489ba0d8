"""What visctrl assumes of python-control's internals: one test per assumption.

Every use of a python-control internal is in ``visctrl/blocks/adapter.py``;
each test here is named after one thing that module takes for granted, on a
system of two or three states, so a python-control release that changes it
fails the test that says what changed.  The last test keeps the internals
inside the adapter.
"""

from __future__ import annotations

import ast
import pickle
from pathlib import Path

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import visctrl
from visctrl.blocks import adapter


class Probe(adapter.HookedSystem):
    """``dx = -x + k u``, ``y = x + k u``: records what python-control hands it."""

    def __init__(self, name: str, k: float = 2.0):
        self.log: list = []
        super().__init__(
            self._update,
            self._output,
            inputs=["u"],
            outputs=["y"],
            states=["x"],
            name=name,
            params={f"k_{name}": k},
        )
        self.key = f"k_{name}"
        self.k = k

    @staticmethod
    def _update(t, x, u, params):  # python-control's documented form, unused by runs
        raise AssertionError("updfcn called: the run did not go through the hooks")

    @staticmethod
    def _output(t, x, u, params):
        raise AssertionError("outfcn called: the run did not go through the hooks")

    def _params_given(self, params, caller):
        # What the frame tells, not the frame: a frame kept alive pins the stack.
        self.log.append(
            (
                "given",
                params,
                adapter.is_parameter_update(caller),
                adapter.parameter_update_call(caller),
                adapter.outermost_parameter_update(caller),
            )
        )

    def _params_current(self, current):
        self.k = current[self.key]
        self.log.append(("current", dict(current)))

    def _dynamics_now(self, t, x, u):
        self.log.append(("rhs",))
        return -np.asarray(x) + self.k * np.asarray(u)

    def _output_now(self, t, x, u):
        self.log.append(("out",))
        return np.asarray(x) + self.k * np.asarray(u)

    def kinds(self) -> list[str]:
        return [entry[0] for entry in self.log]


def _pair(name: str = "pair", **kwargs) -> tuple[ct.InterconnectedSystem, Probe, Probe]:
    """``a`` feeding ``b``, the loop's input into ``a``, both outputs out."""
    a, b = Probe("a", 2.0), Probe("b", 3.0)
    loop = ct.interconnect(
        [a, b],
        connections=[["b.u", "a.y"]],
        inplist=["a.u"],
        outlist=["a.y", "b.y"],
        inputs=["w"],
        outputs=["ya", "yb"],
        name=name,
        **kwargs,
    )
    return loop, a, b


T = np.linspace(0.0, 0.1, 3)


def test_a_run_hands_parameters_over_once_through_update_params():
    sys = Probe("a")
    ct.input_output_response(sys, T, 1.0, [0.5], params={"k_a": 4.0})
    kinds = sys.kinds()
    assert kinds.count("given") == 1 and kinds.count("current") == 1
    assert kinds.index("current") < kinds.index("rhs") and kinds.index("current") < kinds.index(
        "out"
    )
    assert sys.log[0][1] == {"k_a": 4.0}


def test_a_run_evaluates_through_rhs_and_out():
    sys = Probe("a")
    resp = ct.input_output_response(sys, T, 1.0, [0.5], params={"k_a": 4.0})
    assert {"rhs", "out"} <= set(sys.kinds())
    # y = x + k u with the call's k, so the hooks saw the parameters handed over
    assert_allclose(resp.outputs - resp.states[0], 4.0, rtol=1e-12)


def test_update_params_leaves_the_merged_values_in_current_params():
    sys = Probe("a", 2.0)
    sys._update_params({"other": 1.0})
    assert sys._current_params == {"k_a": 2.0, "other": 1.0}
    assert sys.log[-1] == ("current", {"k_a": 2.0, "other": 1.0})


def test_hooked_methods_are_python_controls_hooks_themselves():
    assert Probe._rhs is Probe.__dict__["_dynamics_now"]
    assert Probe._out is Probe.__dict__["_output_now"]
    assert "_rhs" in ct.NonlinearIOSystem.__dict__ and "_out" in ct.NonlinearIOSystem.__dict__


def test_an_interconnect_evaluates_its_systems_through_rhs_and_out():
    loop, a, b = _pair()
    resp = ct.input_output_response(loop, T, 1.0, [0.5, 0.0])
    for sys in (a, b):
        assert {"rhs", "out"} <= set(sys.kinds())
    assert_allclose(resp.outputs[0], resp.states[0] + 2.0, rtol=1e-12)


def test_an_interconnect_hands_parameters_from_update_params():
    loop, a, _ = _pair()
    ct.input_output_response(loop, T, 1.0, [0.0, 0.0], params={"k_a": 5.0})
    (_, given, is_update, _, _) = next(e for e in a.log if e[0] == "given")
    assert is_update
    assert given["k_a"] == 5.0


def test_a_direct_call_is_not_a_parameter_update():
    sys = Probe("a")
    ct.input_output_response(sys, T, 1.0, [0.0], params={"k_a": 5.0})
    (_, _, is_update, call, outermost) = sys.log[0]
    assert not is_update and call is None and outermost is None
    assert not adapter.is_parameter_update(None)


def test_update_params_frame_names_the_interconnect_self_and_the_call_params():
    loop, a, _ = _pair()
    call = {"k_b": 7.0}
    ct.input_output_response(loop, T, 1.0, [0.0, 0.0], params=call)
    (_, _, _, (system, params), _) = next(e for e in a.log if e[0] == "given")
    assert system is loop and params == call


def test_a_nested_interconnect_hands_down_the_outermost_call():
    inner, a, _ = _pair("inner")
    c = Probe("c", 1.0)
    outer = ct.interconnect(
        [inner, c],
        connections=[["c.u", "inner.yb"]],
        inplist=["inner.w"],
        outlist=["c.y"],
        inputs=["w"],
        outputs=["y"],
        name="outer",
        check_unused=False,
    )
    call = {"k_c": 9.0}
    ct.input_output_response(outer, T, 1.0, [0.0, 0.0, 0.0], params=call)
    (_, _, _, inner_call, (system, params)) = next(e for e in a.log if e[0] == "given")
    assert inner_call[0] is inner and inner_call[1] != call  # the outer's merged values
    assert system is outer and params == call


def test_an_interconnect_merges_system_then_loop_then_call_params():
    loop, a, b = _pair(params={"k_a": 20.0, "k_b": 30.0})
    call = {"k_b": 300.0}
    loop._update_params(call)
    for sys in (a, b):
        assert sys.log[-1] == ("current", adapter.loop_params(loop, sys, call))
    assert (a.k, b.k) == (20.0, 300.0)


def test_interconnect_merges_its_systems_params_unless_given():
    loop, a, b = _pair()
    assert loop.params == {**a.params, **b.params}


def test_interconnect_evaluates_through_closures_over_itself():
    loop, _, _ = _pair()
    assert {"updfcn", "outfcn"} <= set(vars(loop))
    for fn in (loop.updfcn, loop.outfcn):
        cells = [c.cell_contents for c in fn.__closure__ or ()]
        assert any(c is loop for c in cells)
    x, u = np.array([0.5, -0.25]), np.array([1.0])
    loop._update_params({})
    assert_array_equal(loop.updfcn(0.0, x, u, {}), loop._rhs(0.0, x, u))
    assert_array_equal(loop.outfcn(0.0, x, u, {}), loop._out(0.0, x, u))


def test_an_interconnects_closures_do_not_pickle():
    loop, _, _ = _pair()
    with pytest.raises((pickle.PicklingError, AttributeError, TypeError)):
        pickle.dumps(loop)


def test_an_interconnect_of_nonlinear_systems_is_a_plain_interconnected_system():
    loop, _, _ = _pair()
    assert type(loop) is ct.InterconnectedSystem


def test_a_recast_interconnect_keeps_its_state_and_copies_whole():
    loop, _, _ = _pair()
    ref = ct.input_output_response(loop, T, 1.0, [0.5, 0.0])
    state = dict(vars(loop))
    recast = adapter.HookedInterconnect.adopt(loop)
    for sys in recast.syslist:
        sys.log.clear()
    assert recast is loop and vars(loop) == state
    twin = pickle.loads(pickle.dumps(recast))
    assert type(twin) is adapter.HookedInterconnect
    assert_array_equal(ct.input_output_response(twin, T, 1.0, [0.5, 0.0]).outputs, ref.outputs)
    with pytest.raises(TypeError, match="loop: expected a control.InterconnectedSystem"):
        g = ct.ss(-1, 1, 1, 0, name="g")
        adapter.HookedInterconnect.adopt(
            ct.interconnect([g], inplist=["g.u[0]"], outlist=["g.y[0]"])
        )


def test_connect_map_routes_system_outputs_to_system_inputs():
    loop, _, _ = _pair()
    maps = adapter.connection_maps(loop)
    # rows: a.u, b.u; columns: a.y, b.y
    assert_array_equal(maps.connect, [[0.0, 0.0], [1.0, 0.0]])


def test_input_map_routes_loop_inputs_to_system_inputs():
    loop, _, _ = _pair()
    assert_array_equal(adapter.connection_maps(loop).inputs, [[1.0], [0.0]])


def test_output_map_reads_system_outputs_then_system_inputs():
    loop, _, _ = _pair()
    maps = adapter.connection_maps(loop)
    # columns: a.y, b.y, then a.u, b.u
    assert_array_equal(maps.outputs, [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])
    wired = ct.interconnect(
        [Probe("a"), Probe("b")],
        connections=[["b.u", "a.y"]],
        inplist=["a.u"],
        outlist=["b.u"],
        inputs=["w"],
        outputs=["ub"],
        check_unused=False,
    )
    assert_array_equal(adapter.connection_maps(wired).outputs, [[0.0, 0.0, 0.0, 1.0]])


def test_connection_maps_refuse_what_is_not_an_interconnect():
    with pytest.raises(TypeError, match="loop: expected an interconnected system, got Probe"):
        adapter.connection_maps(Probe("a"))


def _settled(loop, x):
    return adapter.settle_static(loop, 0.0, x, skip=lambda u: False)


def test_compute_static_io_settles_the_inputs_as_settle_static_does():
    loop, _, _ = _pair()
    x = np.array([0.5, -0.25])
    loop._update_params({})
    ulist, ylist = loop._compute_static_io(0.0, x, np.zeros(loop.ninputs))
    settled = _settled(loop, x)
    assert_allclose(np.concatenate([s.input for s in settled]), ulist, rtol=0, atol=0)
    assert_allclose(np.concatenate([s.output for s in settled]), ylist[:2], rtol=0, atol=0)
    # b is fed a's output y = x + k u with u = 0
    assert settled[1].input.tolist() == [0.5]


def test_compute_static_io_takes_a_nan_for_an_algebraic_loop():
    loop, _, _ = _pair()
    x = np.array([np.nan, 0.0])
    loop._update_params({})
    with pytest.raises(RuntimeError, match="algebraic loop"):
        loop._compute_static_io(0.0, x, np.zeros(loop.ninputs))
    settled = _settled(loop, x)  # the reason settle_static has its own passes
    assert np.isnan(settled[1].input).all() and np.isnan(settled[1].rate).all()


def test_settle_static_leaves_out_what_skip_refuses():
    loop, _, _ = _pair()
    huge = lambda u: bool(np.any(np.abs(u) > 1e150))  # noqa: E731
    settled = adapter.settle_static(loop, 0.0, np.array([1e200, 0.0]), skip=huge)
    assert settled[0].output is not None and settled[1].output is None
    assert settled[1].rate is None and settled[1].system.name == "b"


#: python-control's internals: attributes read, methods defined or called.
INTERNALS = {
    "_update_params",
    "_rhs",
    "_out",
    "_current_params",
    "_compute_static_io",
    "connect_map",
    "input_map",
    "output_map",
    "set_connect_map",
    "set_input_map",
    "set_output_map",
    "_getframe",
    "__code__",
    "f_locals",
}


def _internal_uses(path: Path) -> list[str]:
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Attribute) and node.attr in INTERNALS:
            found.append(f"{path.name}:{node.lineno}: .{node.attr}")
        elif isinstance(node, (ast.FunctionDef, ast.arg)):
            name = node.name if isinstance(node, ast.FunctionDef) else node.arg
            if name in INTERNALS:
                found.append(f"{path.name}:{node.lineno}: {name}")
        elif isinstance(node, ast.Assign):
            for target in node.targets:
                if isinstance(target, ast.Attribute) and target.attr == "__class__":
                    found.append(f"{path.name}:{node.lineno}: __class__ =")
    return found


def test_no_module_but_the_adapter_touches_python_control_internals():
    root = Path(visctrl.__file__).parent
    here = root / "blocks" / "adapter.py"
    uses = [u for p in sorted(root.rglob("*.py")) if p != here for u in _internal_uses(p)]
    assert uses == []
    assert _internal_uses(here), "the check finds nothing even in the adapter"
