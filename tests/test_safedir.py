"""Folders others cannot change, written without following a link."""

from __future__ import annotations

import os

import pytest

from visctrl import safedir
from visctrl.safedir import Folder, OutputError, rename_noreplace


def test_a_plain_folder_replaces_a_link_rather_than_follow_it(tmp_path):
    victim = tmp_path / "victim.csv"
    victim.write_text("keep")
    out = tmp_path / "api"
    out.mkdir()
    (out / "signals.csv").symlink_to(victim)
    with Folder(out) as folder:
        folder.write_text("signals.csv", "new")
    assert victim.read_text() == "keep"
    assert not (out / "signals.csv").is_symlink() and (out / "signals.csv").read_text() == "new"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left


@pytest.mark.parametrize("native", [True, False], ids=["renameat2", "fallback"])
def test_a_rename_never_replaces(tmp_path, monkeypatch, native):
    if not native:
        monkeypatch.setattr(safedir, "_RENAMEAT2", None)
    elif safedir._RENAMEAT2 is None:
        pytest.skip("no renameat2 here")
    for name in ("src", "empty", "full"):
        (tmp_path / name).mkdir()
    (tmp_path / "full" / "mine").write_text("keep")
    (tmp_path / "file").write_text("keep")
    fd = os.open(tmp_path, os.O_RDONLY)
    try:
        for taken in ("empty", "full", "file"):
            with pytest.raises(FileExistsError):
                rename_noreplace("src", taken, fd)
        rename_noreplace("src", "new", fd)
    finally:
        os.close(fd)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file", "full", "new"]
    assert (tmp_path / "full" / "mine").read_text() == "keep"


def test_a_failed_write_names_the_folder_and_file(tmp_path, monkeypatch):
    def full(fd, data):
        raise OSError(28, os.strerror(28))

    folder = Folder(tmp_path / "made" / "here", label="out")
    monkeypatch.setattr(os, "write", full)
    with pytest.raises(OutputError, match=r"^out: cannot write .*here/a.csv \(No space left"):
        folder.write_text("a.csv", "x")
    with pytest.raises(ValueError, match="name: expected a file name"):
        folder.write_text("../escape", "x")
