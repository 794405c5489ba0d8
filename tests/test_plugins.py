"""Laws from other packages: entry points read when the registry is first read, and --plugin."""

import importlib.metadata
import sys
import textwrap
import warnings

import pytest

import visctrl as vc
from visctrl.cli.app import main
from visctrl.registry import entries, plugins

#: A plugin as another package would ship it: it registers a law as it is
#: imported, its block a Definition (CasADi alone, no python-control);
#: ``register_twin``, a callable an entry point may name, registers a second.
PLUGIN = textwrap.dedent(
    '''
    import casadi as ca

    from visctrl.registry import Definition, register_law

    NAME, TWIN = "test-plugin-law", "test-plugin-twin"
    LOADS = []


    def law(scenario):
        """u = (dxsd - k (xs - xsd)) / xi_hat, k = controller.k1."""
        t, ts, u, p = ca.SX.sym("t"), ca.SX.sym("ts"), ca.SX.sym("u", 8), ca.SX.sym("p", 2)
        xs, xsd, dxsd, xi = u[0:2], u[2:4], u[4:6], u[6:8]
        v = dxsd - p * (xs - xsd)
        n2 = xi[0] ** 2 + xi[1] ** 2
        y = ca.vertcat(xi[0] * v[0] + xi[1] * v[1], xi[0] * v[1] - xi[1] * v[0])
        names = ["xs[0]", "xs[1]", "xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]", "xi[0]", "xi[1]"]
        return Definition(
            "controller", t=t, ts=ts, x=ca.SX(0, 1), u=u, p=p,
            y=y / ca.if_else(n2 > 0, n2, ca.inf), inputs=names, outputs=["u[0]", "u[1]"],
            params=("plugin_k_0", "plugin_k_1"), p_values=values(scenario)[0],
        )


    def values(scenario):
        return tuple(scenario.controller.k1), ()


    def register_twin():
        LOADS.append("twin")
        register_law(TWIN, law, values, inputs=("xs", "xsd", "dxsd", "xi"))


    LOADS.append("module")
    register_law(NAME, law, values, inputs=("xs", "xsd", "dxsd", "xi"), summary="(test)")
    '''
)
NAME, TWIN = "test-plugin-law", "test-plugin-twin"


@pytest.fixture
def plugin(tmp_path, monkeypatch):
    """The plugin's module ``visctrl_test_plugin`` on the path; its laws gone afterwards."""
    (tmp_path / "visctrl_test_plugin.py").write_text(PLUGIN)
    (tmp_path / "visctrl_test_broken.py").write_text("raise RuntimeError('no camera here')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "visctrl_test_plugin"
    for name in (NAME, TWIN):
        if name in vc.registry.law_names():
            vc.unregister_law(name)
    for module in ("visctrl_test_plugin", "visctrl_test_broken"):
        sys.modules.pop(module, None)


def _entry_points(monkeypatch, points):
    """``importlib.metadata.entry_points`` as the registry reads it, giving ``points``."""
    seen = []

    def fake(*, group):
        seen.append(group)
        return [
            importlib.metadata.EntryPoint(name=name, value=value, group=group)
            for g, name, value in points
            if g == group
        ]

    monkeypatch.setattr(importlib.metadata, "entry_points", fake)
    monkeypatch.setitem(entries._PLUGINS, "loaded", False)  # as before the first read
    return seen


def test_entry_points_load_once_when_the_registry_is_first_read(plugin, monkeypatch):
    seen = _entry_points(
        monkeypatch,
        [
            ("visctrl.laws", "toy", plugin),
            ("visctrl.laws", "twin", f"{plugin}:register_twin"),
            ("visctrl.estimators", "broken", "visctrl_test_broken"),
        ],
    )
    assert NAME not in entries._LAWS  # nothing is loaded before a read
    with pytest.warns(RuntimeWarning, match=r"plugin 'broken' .* failed to load: RuntimeError"):
        names = vc.registry.law_names()
    assert names[-2:] == (NAME, TWIN) and seen == list(plugins.GROUPS)
    module = sys.modules[plugin]
    assert module.LOADS == ["module", "twin"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        vc.registry.laws()
        vc.get_law(NAME)
    assert module.LOADS == ["module", "twin"] and seen == list(plugins.GROUPS)  # once
    sc = vc.Scenario.paper().replace(
        controller={"law": NAME, "k1": (8.0, 12.0)}, simulation={"duration": 0.2}
    )
    run = vc.simulate(sc, backend="compiled")
    assert abs(run.signals["xs[0]"][-1] - run.signals["xsd[0]"][-1]) < 20.0
    assert run.metrics["err_final"] < run.metrics["err_max"] / 5


def test_an_installed_plugin_is_read_with_the_real_metadata():
    # Whatever is installed loads without error (none of ours is).
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert plugins.load_entry_points() == []


def test_plugin_option_loads_the_module_before_the_command(plugin, tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n"
        f'[controller]\nlaw = "{NAME}"\n'
    )
    out = tmp_path / "o"
    assert main(["--plugin", plugin, "simulate", str(f), "--out", str(out), "--no-figures"]) == 0
    assert (out / "signals.csv").is_file()
    capsys.readouterr()
    vc.unregister_law(NAME)
    sys.modules.pop(plugin)
    # Without it, the law is unknown.
    assert main(["simulate", str(f), "--out", str(tmp_path / "o2"), "--no-figures"]) == 1
    assert f"controller.law: unknown value '{NAME}'" in capsys.readouterr().err


@pytest.mark.parametrize(
    "module, match",
    [
        ("visctrl_test_absent", r"^visctrl: error: --plugin: visctrl_test_absent failed to "
         r"import: ModuleNotFoundError: No module named 'visctrl_test_absent'$"),
        ("visctrl_test_broken", r"^visctrl: error: --plugin: visctrl_test_broken failed to "
         r"import: RuntimeError: no camera here$"),
        ("./plugin.py", r"^visctrl: error: --plugin: './plugin.py' is not a module name"),
        ("os; print(1)", r"^visctrl: error: --plugin: 'os; print\(1\)' is not a module name"),
    ],
)  # fmt: skip
def test_a_plugin_that_fails_is_one_line_naming_the_option(plugin, module, match, capsys):
    assert main(["--plugin", module, "simulate", "x.toml", "--out", "o"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1
    assert __import__("re").match(match, err.strip()), err


def test_an_error_in_a_plugins_law_is_named_where_it_was_raised(tmp_path, monkeypatch, capsys):
    # Not "internal error ... please report it": visctrl's own code did not raise.
    (tmp_path / "visctrl_test_raising.py").write_text(
        "import visctrl\n\n"
        "def boom(scenario):\n"
        "    return 1 / 0\n\n"
        "visctrl.register_law('test-raising', boom, lambda s: ((), ()),\n"
        "                     inputs=('xs', 'xsd', 'dxsd', 'xi'))\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    f = tmp_path / "s.toml"
    f.write_text(
        "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 0.2\n"
        '[controller]\nlaw = "test-raising"\n'
    )
    try:
        args = [
            "--plugin",
            "visctrl_test_raising",
            "simulate",
            str(f),
            "--out",
            str(tmp_path / "o"),
        ]
        assert main(args) == 1
    finally:
        vc.unregister_law("test-raising")
        sys.modules.pop("visctrl_test_raising", None)
    (line,) = capsys.readouterr().err.strip().splitlines()
    where = f"{tmp_path / 'visctrl_test_raising.py'}:4"
    assert line.startswith("visctrl: error: ZeroDivisionError: division by zero (raised at ")
    assert where in line and "internal error" not in line


def test_plugin_option_is_repeatable(plugin, tmp_path, capsys):
    (tmp_path / "visctrl_test_second.py").write_text(
        "import visctrl_test_plugin\nvisctrl_test_plugin.register_twin()\n"
    )
    options = ["--plugin", plugin, "--plugin", "visctrl_test_second"]
    try:
        assert main([*options, "sweep", "--help"]) == 0
        # --help answers before any plugin loads.
        assert NAME not in vc.registry.law_names()
        # A command loads them all, in order, before it starts (this one then fails).
        missing = ["simulate", str(tmp_path / "none.toml"), "--out", str(tmp_path / "o")]
        assert main([*options, *missing]) == 1
        assert "none.toml" in capsys.readouterr().err
        assert vc.registry.law_names()[-2:] == (NAME, TWIN)
    finally:
        sys.modules.pop("visctrl_test_second", None)
