"""visctrl compare and the multi-law sweep."""

import csv

import pytest

from visctrl.cli.app import main
from visctrl.studies.compare import COLUMNS, settling_time

SHORT = "[arm]\nlink_lengths = [0.3, 0.21]\n[simulation]\nduration = 1.0\nbackend = 'compiled'\n"


def _rows(path):
    with open(path) as fh:
        return list(csv.DictReader(fh))


@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_compare_writes_every_combination(tmp_path, model):
    f = tmp_path / "s.toml"
    f.write_text(SHORT + f'[robot]\nmodel = "{model}"\n')
    out = tmp_path / "cmp"
    assert main(["compare", str(f), "--out", str(out)]) == 0
    rows = _rows(out / "comparison.csv")
    assert list(rows[0]) == list(COLUMNS)
    labels = [r["combination"] for r in rows]
    for form in ("paper", "double-integral", "gradient", "rls", "least-squares"):
        assert f"algebraic-pi + {form}" in labels
    for law in ("calibrated-pi", "nominal-pi", "transpose-jacobian"):
        assert law in labels
    by = {r["combination"]: r for r in rows}
    # The exact estimators reach 1e-6 (to the compiled RK4's accuracy) before the
    # adaptive ones even reach 1e-3.
    slow = float(by["algebraic-pi + gradient"]["t_xi_1e-3"])
    for form in ("paper", "double-integral", "least-squares"):
        assert float(by[f"algebraic-pi + {form}"]["t_xi_1e-6"]) < min(0.05, slow)
    assert by["nominal-pi"]["t_xi_1e-3"] == ""  # the law uses no estimate
    if model == "dynamic":
        assert by["transpose-jacobian"]["u_peak"] == "" and by["transpose-jacobian"]["tau_peak"]
    md = (out / "comparison.md").read_text()
    assert md.count("\n| ") == len(rows) + 1
    assert "Incomplete" not in md
    for name in (
        "comparison_response.png",
        "comparison_screen_tracking.png",
        "comparison_task_tracking.png",
    ):
        assert (out / name).is_file()
    assert (out / "comparison_identification.png").is_file()


def test_sweep_over_several_laws(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    out = tmp_path / "sw"
    laws = "algebraic-pi,nominal-pi,transpose-jacobian"
    # Some runs of the fixed-camera laws fail at 180 degrees: exit 3, rows kept.
    assert main(["sweep", str(f), "--out", str(out), "--theta=0:180:90", "--law", laws]) == 3
    rows = _rows(out / "runs.csv")
    assert sum(r["error"] != "" for r in rows) > 0
    assert [r["law"] for r in rows] == ["algebraic-pi"] * 3 + ["nominal-pi"] * 3 + [
        "transpose-jacobian"
    ] * 3
    assert [int(r["index"]) for r in rows] == list(range(9))
    alg = [r for r in rows if r["law"] == "algebraic-pi"]
    assert all(r["error"] == "" for r in alg)


def test_sweep_runs_a_law_with_an_estimator_that_gives_what_it_reads(tmp_path):
    # broyden-pi reads the image Jacobian, which the scenario's estimator
    # (paper) does not put out: the sweep pairs it with one that does, as
    # compare does, and the other law keeps the scenario's estimator.
    f = tmp_path / "s.toml"
    f.write_text(SHORT.replace("duration = 1.0", "duration = 2.0"))
    out = tmp_path / "sw"
    laws = "broyden-pi,algebraic-pi"
    assert main(["sweep", str(f), "--out", str(out), "--theta=0:30:30", "--law", laws]) == 0
    rows = _rows(out / "runs.csv")
    assert [r["law"] for r in rows] == ["broyden-pi"] * 2 + ["algebraic-pi"] * 2
    assert all(r["error"] == "" for r in rows)
    # Both track the circle (the PI law's own lag: about 0.06 px at 2 s).
    assert all(float(r["err_final"]) < 0.1 for r in rows), rows


def test_sweep_rejects_an_unknown_law(tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(SHORT)
    assert main(["sweep", str(f), "--out", str(tmp_path / "o"), "--theta=0:0:1", "--law", "x"]) != 0
    assert "--law" in capsys.readouterr().err


def test_settling_time():
    import numpy as np

    t = np.arange(5.0)
    assert settling_time(t, np.array([3.0, 0.5, 2.0, 0.5, 0.1]), 1.0) == 3.0
    assert settling_time(t, np.array([3.0, 0.5, 2.0, 0.5, 1.5]), 1.0) is None
    assert settling_time(t, np.zeros(5), 1.0) == 0.0


def test_an_interrupted_comparison_says_its_table_is_partial(tmp_path, monkeypatch):
    import json

    import visctrl.studies.compare as cmp
    from visctrl.scenario.files import load_scenario

    calls, real = [], cmp._run

    def third_interrupted(combo, backend):
        calls.append(combo)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(combo, backend)

    monkeypatch.setattr(cmp, "_run", third_interrupted)
    f = tmp_path / "s.toml"
    f.write_text(SHORT.replace("1.0", "0.1"))
    out = tmp_path / "cmp"
    assert main(["compare", str(f), "--out", str(out)]) == 130
    assert not list(out.glob("*.png"))  # a stopped command keeps its tables, at once
    total = len(cmp.combinations(load_scenario(f)))
    md = (out / "comparison.md").read_text()
    assert f"**Incomplete: 2 of {total} combinations finished**" in md
    assert len(_rows(out / "comparison.csv")) == 2
    assert json.loads((out / "status.json").read_text())["complete"] is False


def test_a_law_whose_loop_cannot_be_built_fails_alone(tmp_path, capsys):
    # A registered law whose values are not its block's own: its loop is
    # refused, its combination is marked failed, the others run (exit 3).
    import visctrl as vc
    from visctrl.blocks.block import block_of

    def law(scenario):
        return vc.pi_controller()

    def values(scenario):
        p = block_of(vc.pi_controller()).p_values
        return 2 * p, ()

    vc.register_law("test-broken", law, values, inputs=("xs", "xsd", "dxsd", "xi"))
    try:
        f = tmp_path / "s.toml"
        f.write_text(SHORT.replace("duration = 1.0", "duration = 0.2"))
        out = tmp_path / "cmp"
        assert main(["compare", str(f), "--out", str(out), "--no-figures"]) == 3
    finally:
        vc.unregister_law("test-broken")
    rows = _rows(out / "comparison.csv")
    broken = [r for r in rows if r["law"] == "test-broken"]
    assert broken and all(
        r["failed"].startswith("controller.law 'test-broken': its registered") for r in broken
    )
    by = {r["combination"]: r for r in rows}
    assert by["nominal-pi"]["failed"] == "" and float(by["nominal-pi"]["err_final"]) >= 0
    capsys.readouterr()
