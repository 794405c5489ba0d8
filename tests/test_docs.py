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


def _toctree_entries(index: str) -> set[str]:
    blocks = re.findall(r"```\{toctree\}\n(.*?)```", index, flags=re.S)
    return {
        line.strip()
        for block in blocks
        for line in block.splitlines()
        if line.strip() and not line.startswith(":")
    }


def test_every_docs_page_is_in_the_site_and_every_notebook_in_the_readme():
    docs = ROOT / "docs"
    pages = {
        p.relative_to(docs).with_suffix("").as_posix()
        for p in [*docs.glob("*.md"), *docs.glob("*.rst"), *docs.glob("notebooks/*.md")]
        if p.stem != "index"
    }
    assert "notebooks/quickstart" in pages
    assert pages == _toctree_entries((docs / "index.md").read_text())
    readme = (ROOT / "README.md").read_text()
    for page in pages:
        suffix = ".rst" if (docs / f"{page}.rst").exists() else ".md"
        assert f"(docs/{page}{suffix})" in readme, page
        assert f"docs/_build/html/{page}.html" in readme, page


def test_notebooks_are_text_without_outputs():
    for nb in (ROOT / "docs" / "notebooks").glob("*.md"):
        text = nb.read_text()
        assert text.startswith("---\nfile_format: mystnb\n"), nb.name
        assert "```{code-cell} ipython3" in text, nb.name
    docs = ROOT / "docs"
    assert not [*docs.glob("*.ipynb"), *docs.glob("notebooks/*.ipynb")]


def test_estimators_doc_registers_a_law_that_tunes():
    # The registering example: a law from outside the package, simulated and
    # tuned through the gains its entry declares.
    text = (ROOT / "docs" / "estimators.md").read_text()
    (block,) = [
        b for b in re.findall(r"```python\n(.*?)```", text, flags=re.S) if "register_law" in b
    ]
    env: dict = {}
    try:
        exec(compile(block, "estimators.md", "exec"), env)
    finally:
        vc.unregister_law("proportional")
    tuned = env["tuned"]
    assert env["r"].metrics["err_final"] < 1e-3
    assert tuned.success and tuned.feasible and set(tuned.gains) == {"k1_0", "k1_1"}
    assert tuned.before["peaks"]["u"][0] > 2.0 >= tuned.after["peaks"]["u"][0] / 1.005
