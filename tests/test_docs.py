"""The README and the documentation pages: links resolve, snippets run, figures have one home.

The pages checked are ``README.md``, ``docs/*.md`` and the notebooks'
``docs/notebooks/*.md``. The figure rules (:func:`test_measured_figures_live_in_benchmarks`,
:func:`test_no_figure_is_stated_twice`) read their prose only: code, maths and
link targets are set aside first.
"""

import os
import re
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

import visctrl as vc

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
GUIDES = sorted(DOCS.glob("*.md"))
NOTEBOOKS = sorted((DOCS / "notebooks").glob("*.md"))
PAGES = [README, *GUIDES, *NOTEBOOKS]

#: The first line of a snippet that the tests do not run; it shows on the page.
SKIP_MARK = "# not run by the docs tests:"
#: The longest code line a page may hold: the site's code column shows this many.
CODE_WIDTH = 90

FENCE = re.compile(r"^(`{3,}|~{3,})[^\n]*\n.*?^\1[ \t]*$", re.S | re.M)
PY_SNIPPET = re.compile(r"^```python\n(.*?)^```[ \t]*$", re.S | re.M)
HEADING = re.compile(r"^(#{1,6})\s+(.+?)\s*#*\s*$", re.M)
TARGET = re.compile(r"^\(([\w-]+)\)=\s*$", re.M)  # a MyST label, (name)=
LINK = re.compile(r"!?\[(?:[^\[\]]|\[[^\]]*\])*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
DOC_ROLE = re.compile(r"(?:\{doc\}|:doc:)`(?:[^`<]*<([^`>]+)>|([^`<>]+))`")
INLINE_CODE = re.compile(r"(`+)(?!`).+?(?<!`)\1(?!`)", re.S)
MATH = re.compile(r"\$\$.+?\$\$|(?<![\\$])\$(?!\s)[^$\n]+?(?<![\s\\])\$", re.S)
FRONT_MATTER = re.compile(r"\A---\n.*?\n---\n", re.S)


def strip_code(text: str) -> str:
    """``text`` without its fenced blocks (code, code cells, directives) and front matter."""
    return FENCE.sub("", FRONT_MATTER.sub("", text))


def prose(text: str) -> str:
    """The words of a page: no code (fenced or inline), no maths, no link targets."""
    text = INLINE_CODE.sub(" ", strip_code(text))
    text = MATH.sub(" ", text)
    text = re.sub(r"\]\([^)]*\)", "]", text)
    return re.sub(r"<!--.*?-->", " ", text, flags=re.S)


def rel(path: Path) -> str:
    """``path`` from the repository's root, where it is inside it."""
    path = Path(path).resolve()
    return path.relative_to(ROOT).as_posix() if path.is_relative_to(ROOT) else str(path)


# --------------------------------------------------------------------------- the quick start
QUICK_START = "pip install . && visctrl reproduce --out results\n"
TEST_COMMAND = 'pip install -e ".[test]" && pytest\n'


def test_readme_quick_start_commands_are_those_ci_runs():
    text = README.read_text()
    assert f"```sh\n{QUICK_START}```" in text
    assert f"```sh\n{TEST_COMMAND}```" in text
    ci = (ROOT / ".ci" / "run").read_text().splitlines(keepends=True)
    assert TEST_COMMAND in ci


def test_readme_is_short():
    assert len(README.read_text().splitlines()) <= 120


# --------------------------------------------------------------------------- snippets
def test_readme_block_diagram_snippet_runs():
    blocks = PY_SNIPPET.findall(README.read_text())
    assert blocks
    env: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), env)
    np.testing.assert_allclose(env["xi_hat"], env["cam"].xi, rtol=1e-6)


def _snippets():
    for page in [README, *GUIDES]:
        if page.name == "paper.md":  # a notebook, executed by the site's build
            continue
        for k, code in enumerate(PY_SNIPPET.findall(page.read_text())):
            yield pytest.param(code, id=f"{rel(page)}:{k}")


SNIPPETS = list(_snippets())


def test_there_are_snippets_to_run():
    assert len(SNIPPETS) >= 6


@pytest.mark.parametrize("code", SNIPPETS)
def test_snippet_runs(code, tmp_path):
    if code.startswith(SKIP_MARK):
        pytest.skip(code.splitlines()[0])
    env = dict(os.environ, MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    script = tmp_path / "snippet.py"
    script.write_text(code)
    proc = subprocess.run(
        [sys.executable, str(script)],
        cwd=ROOT,  # snippets name files as the pages do, from the repository's root
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]


def test_code_fits_the_page():
    """Every line of code on a page shows whole in the site's code column."""
    wide = [
        f"{rel(page)}: {line}"
        for page in PAGES
        for block in FENCE.finditer(page.read_text())
        if _is_code(block.group(0))
        for line in block.group(0).splitlines()
        if len(line) > CODE_WIDTH
    ]
    assert not wide, "\n".join(wide)


def _is_code(block: str) -> bool:
    """Whether a fenced block is code (a language or a notebook cell), not a directive."""
    info = block.split("\n", 1)[0].lstrip("`~").strip()
    return not info.startswith("{") or info.startswith("{code-cell}")


# --------------------------------------------------------------------------- links
def _anchors(page: Path) -> set[str]:
    """The anchors MyST gives a page: its headings to level 3 (GitHub slugs), its labels."""
    text = strip_code(page.read_text())
    out = set(TARGET.findall(text))
    for hashes, title in HEADING.findall(text):
        if len(hashes) <= 3:
            words = re.sub(r"`([^`]*)`", r"\1", title)
            words = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", words)
            out.add(re.sub(r"[^\w\u4e00-\u9fff\- ]", "", words.lower().replace(" ", "-")))
    return out


def _link_problem(page: Path, target: str) -> str | None:
    if re.match(r"[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
        return None
    path, _, anchor = target.partition("#")
    dest = (page.parent / path).resolve() if path else page
    if not dest.exists():
        return f"{target}: no file {dest}"
    if anchor and dest.suffix == ".md" and anchor not in _anchors(dest):
        return f"{target}: no heading or label #{anchor} in {rel(dest)}"
    return None


def _doc_problem(page: Path, target: str) -> str | None:
    base = DOCS if target.startswith("/") else page.parent
    stem = base / target.lstrip("/")
    if not any(stem.with_suffix(s).exists() for s in (".md", ".rst", ".ipynb")):
        return f"{{doc}}`{target}`: no page {rel(stem)}"
    return None


def test_every_link_resolves():
    problems = []
    for page in [*PAGES, *DOCS.glob("*.rst")]:
        text = INLINE_CODE.sub(" ", strip_code(page.read_text()))
        for target in LINK.findall(text):
            problems.append(_link_problem(page, target))
        for named, bare in DOC_ROLE.findall(text):
            problems.append(_doc_problem(page, (named or bare).strip()))
    problems = [f"{p}" for p in problems if p]
    assert not problems, "\n".join(problems)


def test_the_link_check_catches_a_broken_link(tmp_path):
    page = tmp_path / "a.md"
    page.write_text("# A page\n\n## Its part\n")
    assert _link_problem(page, "a.md#its-part") is None
    assert _link_problem(page, "#its-part") is None
    assert "no heading" in _link_problem(page, "a.md#elsewhere")
    assert "no file" in _link_problem(page, "b.md")
    assert _doc_problem(DOCS / "index.md", "design") is None
    assert "no page" in _doc_problem(DOCS / "index.md", "nowhere")


# --------------------------------------------------------------------------- figures
#: Pages the figure rules leave alone, and why.
FIGURES_EXEMPT = {
    "docs/benchmarks.md": "the one home of measured figures",
    "docs/errata.md": "quotes the paper's values",
    "docs/paper.md": "quotes the paper's figures beside visctrl's",
}
NUMBER = r"\d+(?:,\d{3})*(?:\.\d+)?(?:e[-−]?\d+)?"
UNIT = r"µs|us|ms|s|min|px² s|px|MiB|MB|GB|frames/s|N m|kHz|Hz|%"
# A figure: a number or a range, then a unit; × (or an x against the number) marks a ratio.
FIGURE = re.compile(
    rf"(?<![\w.,/^−-])({NUMBER})(?:\s?(?:–|to)\s?({NUMBER}))?"
    rf"(?:\s?({UNIT})(?![\w/²])|\s?(×)(?!\s?\d)|(x)(?![\w\d]))"
)
#: Units of what only a benchmark measures: time per call, throughput, ratios.
SPEED_UNITS = {"µs", "frames/s", "×"}
#: Units of memory: a round one is a limit (``1 MiB``), any other was measured.
MEMORY_UNITS = {"MiB", "MB", "GB"}
#: A duration after a verb of time spent is a timing of the code, not of the simulation.
TIMING = re.compile(
    rf"\b(?:takes?|took|taking|answers?(?: in)?|costs?|costing|spends?|spent|in about)\s+"
    rf"(?:(?:about|some|only|under|roughly|just)\s+)?{NUMBER}(?:\s?(?:–|to)\s?{NUMBER})?"
    rf"\s?(?:µs|ms|s|min)\b"
)


def significant(number: str) -> int:
    """Significant digits of a number as written (``0.05``: 1, ``200``: 1, ``23.2``: 3)."""
    mantissa = number.replace(",", "").replace("−", "-").split("e")[0]
    digits = mantissa.replace(".", "").lstrip("0")
    return len(digits if "." in mantissa else digits.rstrip("0"))


def is_result(number: str) -> bool:
    """Whether a figure reads as a result rather than a setting or a bound.

    Settings and bounds are round: one significant digit (``0.5 px``, ``6 s``,
    ``200 N m``, ``1e-3 px``). Results carry more (``2.7e-6 px``, ``23.2 s``),
    and so does a power of ten other than a plain ``1eN`` (``4e-10 px``).
    """
    if "e" in number:
        return not re.fullmatch(r"1e[-−]?\d+", number)
    return significant(number) >= 2


def figures(text: str) -> list[tuple[tuple[str, ...], str, str]]:
    """``(numbers, unit, as written)`` for every figure in ``text``'s prose.

    A range (``2.2–2.4 s``) is one figure of two numbers.
    """
    out = []
    for m in FIGURE.finditer(prose(text)):
        unit = m.group(3) or "×"
        unit = {"us": "µs", "x": "×"}.get(unit, unit)
        out.append((tuple(filter(None, (m.group(1), m.group(2)))), unit, m.group(0)))
    return out


def key(numbers: tuple[str, ...], unit: str) -> tuple[tuple[float, ...], str]:
    return tuple(float(n.replace(",", "").replace("−", "-")) for n in numbers), unit


def any_result(numbers: tuple[str, ...]) -> bool:
    return any(is_result(n) for n in numbers)


def checked_pages() -> list[Path]:
    return [p for p in PAGES if rel(p) not in FIGURES_EXEMPT]


def test_measured_figures_live_in_benchmarks():
    """No page but docs/benchmarks.md states a timing, a speed-up, a throughput or a memory.

    Caught: a ratio written with ``×`` (``0.45×``, ``1.18x``; ``2×2`` is a size),
    any figure in µs or frames/s, a memory that is not round (``1 MiB`` is a
    limit), and a duration after a verb of time spent (``takes 0.3 s``,
    ``answers in about 0.2 s``), whatever its digits.
    The README states no result at all (see :func:`is_result`).
    """
    found = []
    for page in checked_pages():
        text = page.read_text()
        for numbers, unit, written in figures(text):
            result = any_result(numbers)
            measured = unit in SPEED_UNITS or (unit in MEMORY_UNITS and result)
            if measured or (page == README and result):
                found.append(f"{rel(page)}: {written}")
        found += [f"{rel(page)}: {m.group(0)}" for m in TIMING.finditer(prose(text))]
    assert not found, "measured figures outside docs/benchmarks.md:\n" + "\n".join(found)


def _benchmark_results() -> set[tuple[float, str]]:
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import _record
    finally:
        sys.path.pop(0)
    cells = " ; ".join(row["result"] for row in _record.table_rows(DOCS / "benchmarks.md"))
    return {key(n, u) for n, u, _ in figures(cells) if any_result(n)}


def test_no_figure_is_stated_twice():
    """A result figure is in one page only, and not one of docs/benchmarks.md's.

    A result is a figure with two significant digits or more (:func:`is_result`);
    round settings and bounds (``0.5 px``, ``1 kHz``, ``1e-3 px``) may recur. A
    range is one figure (``2.2–2.4 s`` is not ``2.2 s``). A page may repeat its
    own figure; another page links to it instead.
    """
    where: dict[tuple[float, str], set[str]] = defaultdict(set)
    written: dict[tuple[float, str], str] = {}
    for page in checked_pages():
        for numbers, unit, as_written in figures(page.read_text()):
            if any_result(numbers):
                k = key(numbers, unit)
                where[k].add(rel(page))
                written[k] = as_written
    for k in _benchmark_results():
        if k in where:
            where[k].add("docs/benchmarks.md")
    twice = [f"{written[k]!r}: {', '.join(sorted(p))}" for k, p in where.items() if len(p) > 1]
    assert not twice, "figures stated in more than one page:\n" + "\n".join(sorted(twice))


def test_the_figure_rules_tell_results_from_settings():
    found = figures("0.45× (2.27 s vs 5.00 s), 1.18x, a 2×2 matrix, 0.5 px, 4e-10 px at 6 s")
    assert [(n, u) for n, u, _ in found] == [
        (("0.45",), "×"),
        (("2.27",), "s"),
        (("5.00",), "s"),
        (("1.18",), "×"),
        (("0.5",), "px"),
        (("4e-10",), "px"),
        (("6",), "s"),
    ]
    assert [any_result(n) for n, _, _ in found] == [True, True, True, True, False, True, False]
    assert figures("`0.3 s` and $t = 3 s$ are not prose") == []
    assert figures("from 3.1 to 3.7 µs")[0][:2] == (("3.1", "3.7"), "µs")
    assert key(("2.20", "2.4"), "s") == key(("2.2", "2.40"), "s") != key(("2.2",), "s")
    assert TIMING.search("the first run takes about 0.65 s")
    assert not TIMING.search("the arm takes a frame every 0.5 s step")


# --------------------------------------------------------------------------- site and files
def test_example_scenarios_load():
    files = sorted((ROOT / "examples").glob("*.toml"))
    assert files
    for f in files:
        assert isinstance(vc.load_scenario(f), vc.Scenario)


def test_schema_doc_example_loads(tmp_path):
    text = (DOCS / "scenario.md").read_text()
    params, sampled, dynamic = re.findall(r"```toml\n(.*?)```", text, flags=re.S)
    f = tmp_path / "doc.toml"
    f.write_text(params)
    s = vc.load_scenario(f)
    assert s.identifier.params["gain"] == 1000.0 and s.controller.law == "broyden-pi"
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


def test_every_docs_page_is_in_the_site():
    pages = {
        p.relative_to(DOCS).with_suffix("").as_posix()
        for p in [*DOCS.glob("*.md"), *DOCS.glob("*.rst"), *DOCS.glob("notebooks/*.md")]
        if p.stem != "index"
    }
    assert "notebooks/quickstart" in pages
    assert pages == _toctree_entries((DOCS / "index.md").read_text())


def test_notebooks_are_text_without_outputs():
    for nb in NOTEBOOKS:
        text = nb.read_text()
        assert text.startswith("---\nfile_format: mystnb\n"), nb.name
        assert "```{code-cell} ipython3" in text, nb.name
    assert not [*DOCS.glob("*.ipynb"), *DOCS.glob("notebooks/*.ipynb")]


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
    assert tuned.success and tuned.feasible and set(tuned.gains) == {"k1"}
    assert tuned.before["peaks"]["u"][0] > 2.0 >= tuned.after["peaks"]["u"][0] / 1.005
