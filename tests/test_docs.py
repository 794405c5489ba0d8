"""The README's code and the shipped scenario files work as shown."""

import re
from pathlib import Path

import numpy as np

import visctrl as vc

ROOT = Path(__file__).resolve().parents[1]


def test_readme_block_diagram_snippet_runs():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks
    env: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), env)
    np.testing.assert_allclose(env["xi_hat"], env["cam"].xi, rtol=1e-6)


def test_example_scenarios_load():
    files = sorted((ROOT / "examples").glob("*.toml"))
    assert files
    for f in files:
        assert isinstance(vc.load_scenario(f), vc.Scenario)


def test_schema_doc_example_loads(tmp_path):
    text = (ROOT / "docs" / "scenario.md").read_text()
    sampled, dynamic = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    f = tmp_path / "doc.toml"
    f.write_text(dynamic)
    assert vc.load_scenario(f).robot.model == "dynamic"
    f.write_text(sampled)
    s = vc.load_scenario(f)
    assert s.camera.frame_rate == 1000.0 and s.camera.jump[0].theta_deg == 60.0
