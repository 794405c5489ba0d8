"""Result folders: new or refused, checked before work, marked complete, never mixed."""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import pytest

from visctrl.folders import STATUS_FILE, OutputError, ResultFolder


def _status(path):
    return json.loads((path / STATUS_FILE).read_text())


def test_a_new_folder_is_written_aside_and_marked_complete(tmp_path):
    out = tmp_path / "res"
    with ResultFolder(out) as work:
        assert work != out and not out.exists()
        (work / "a.txt").write_text("1")
    assert (out / "a.txt").read_text() == "1"
    assert _status(out) == {"complete": True, "reason": None}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # no staging left


def test_a_folder_with_results_is_refused_unless_overwritten(tmp_path):
    out = tmp_path / "res"
    with ResultFolder(out) as work:
        (work / "old.png").write_text("stale")
    with pytest.raises(OutputError, match=r"^--out: .*already holds results.*--overwrite"):
        ResultFolder(out)
    with ResultFolder(out, overwrite=True) as work:
        (work / "new.csv").write_text("x")
    assert sorted(p.name for p in out.iterdir()) == ["new.csv", STATUS_FILE]


def test_overwrite_replaces_only_a_result_folder(tmp_path):
    # A folder of something else (no status.json) is never deleted.
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    with pytest.raises(OutputError, match=r"^--out: .*no status.json, so it is not a result"):
        ResultFolder(out, overwrite=True)
    assert (out / "chapter1.tex").read_text() == "precious"


def test_the_current_folder_and_its_parents_are_refused_before_any_work(tmp_path, monkeypatch):
    inner = tmp_path / "a" / "b"
    inner.mkdir(parents=True)
    with ResultFolder(inner) as work:  # a result folder, so only the place is wrong
        (work / "x.csv").write_text("x")
    monkeypatch.chdir(inner)
    with pytest.raises(OutputError, match=r"^--out: empty"):
        ResultFolder("", overwrite=True)
    for out in (".", str(inner), "..", str(tmp_path)):
        with pytest.raises(OutputError, match=r"^--out: .* is the current folder or holds it"):
            ResultFolder(out, overwrite=True)
    assert not [p for p in tmp_path.rglob("*partial*")]


@pytest.mark.skipif(not os.path.ismount("/proc"), reason="needs /proc mounted")
def test_a_mount_point_is_refused():
    with pytest.raises(OutputError, match=r"^--out: /proc is a mount point"):
        ResultFolder("/proc", overwrite=True)


def test_a_case_folder_of_a_result_folder_can_be_overwritten(tmp_path):
    # reproduce writes one status.json for results/kinematic and results/dynamic.
    with ResultFolder(tmp_path / "results") as work:
        (work / "kinematic").mkdir()
        (work / "kinematic" / "metrics.json").write_text("{}")
    with ResultFolder(tmp_path / "results" / "kinematic", overwrite=True) as work:
        (work / "metrics.json").write_text('{"new": 1}')
    assert (tmp_path / "results" / "kinematic" / STATUS_FILE).is_file()


def test_a_failed_move_says_where_the_results_are(tmp_path, monkeypatch):
    out = tmp_path / "res"
    folder = ResultFolder(out)
    real = os.replace

    def refuse(src, dst):
        if Path(dst) == out:
            raise OSError(16, "Device or resource busy")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", refuse)
    with pytest.raises(OutputError, match=r"^--out: cannot move the results into .*they are in "):
        folder.finish(True)
    assert (folder.work / STATUS_FILE).is_file()


def _overwrite_refused(tmp_path, monkeypatch, refused):
    """An --overwrite of earlier results whose moves ``refused(src, dst)`` fail."""
    out = tmp_path / "res"
    with ResultFolder(out) as work:
        (work / "runs.csv").write_text("earlier\n")
    folder = ResultFolder(out, overwrite=True)
    real = os.replace

    def replace(src, dst):
        if refused(Path(src), Path(dst), folder):
            raise OSError(16, "Device or resource busy")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    return out, folder


def test_a_failed_move_puts_the_earlier_results_back(tmp_path, monkeypatch):
    out, folder = _overwrite_refused(tmp_path, monkeypatch, lambda s, d, f: s == f.work)
    with pytest.raises(OutputError, match=r"they are in .*partial"):
        folder.finish(True)
    assert (out / "runs.csv").read_text() == "earlier\n"
    assert not list(tmp_path.glob(".res.old-*"))


def test_a_failed_move_and_put_back_keeps_the_earlier_results_and_says_where(tmp_path, monkeypatch):
    # Neither the new results nor the earlier ones get back into place.
    out, folder = _overwrite_refused(tmp_path, monkeypatch, lambda s, d, f: d == f.path)
    with pytest.raises(OutputError, match=r"the earlier ones in (\S+)$") as err:
        folder.finish(True)
    kept = Path(re.search(r"the earlier ones in (\S+)$", str(err.value)).group(1))
    assert (kept / "runs.csv").read_text() == "earlier\n"


def test_an_unwritable_place_is_found_before_any_work(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OutputError, match=r"^--out: cannot write into"):
        ResultFolder(blocker / "res")


@pytest.mark.parametrize(
    "error, reason", [(KeyboardInterrupt, "interrupted"), (RuntimeError, "boom")]
)
def test_a_run_cut_short_keeps_what_it_had_and_says_so(tmp_path, error, reason):
    out = tmp_path / "res"
    with pytest.raises(error):
        with ResultFolder(out) as work:
            (work / "runs.csv").write_text("index\n0\n")
            raise error("boom") if error is RuntimeError else error()
    assert (out / "runs.csv").read_text() == "index\n0\n"
    assert _status(out) == {"complete": False, "reason": reason}


def test_a_failed_overwrite_keeps_the_earlier_results(tmp_path):
    out = tmp_path / "res"
    with ResultFolder(out) as work:
        (work / "signals.csv").write_text("good")
    with pytest.raises(KeyboardInterrupt):
        with ResultFolder(out, overwrite=True) as work:
            (work / "signals.csv").write_text("partial")
            raise KeyboardInterrupt
    assert (out / "signals.csv").read_text() == "good" and _status(out)["complete"]
    beside = tmp_path / "res.incomplete"
    assert (beside / "signals.csv").read_text() == "partial"
    assert _status(beside) == {"complete": False, "reason": "interrupted"}


def test_a_symbolic_link_as_the_folder_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for name in ("link", "dangling"):
        with pytest.raises(OutputError, match="symbolic link"):
            ResultFolder(tmp_path / name)
