"""Result folders: new or refused, checked before work, marked complete, never mixed or lost."""

from __future__ import annotations

import errno
import hashlib
import importlib
import json
import os
import re
from pathlib import Path

import pytest

from visctrl import safedir
from visctrl.cli.app import main
from visctrl.io import folders
from visctrl.io.folders import STATUS_FILE, OutputError, ResultFolder
from visctrl.safedir import Folder

NOBODY = 65534


def _status(path):
    return json.loads((path / STATUS_FILE).read_text())


def _results(tmp_path, name="res", files=None):
    """A result folder visctrl wrote at ``tmp_path / name``: ``files`` maps names to text."""
    with ResultFolder(tmp_path / name) as work:
        for rel, text in (files or {"runs.csv": "earlier\n"}).items():
            *case, leaf = rel.split("/")
            (work.sub(case[0]) if case else work).write_text(leaf, text)
    return tmp_path / name


def test_a_new_folder_is_written_aside_and_marked_complete(tmp_path):
    out = tmp_path / "res"
    with ResultFolder(out) as work:
        assert work.path != out and not out.exists()
        work.write_text("a.txt", "1")
    assert (out / "a.txt").read_text() == "1"
    status = _status(out)
    assert (status["complete"], status["reason"]) == (True, None)
    # The manifest: every file written, with what reached it.
    assert status["files"] == {"a.txt": {"size": 1, "sha256": hashlib.sha256(b"1").hexdigest()}}
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # no staging left
    assert oct(out.stat().st_mode & 0o777) == "0o755"


def test_a_folder_of_ones_own_files_is_not_said_to_hold_results(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"^--out: .*mine is not empty and holds no results"):
        ResultFolder(out)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_a_folder_with_results_is_refused_unless_overwritten(tmp_path):
    out = _results(tmp_path, files={"old.png": "stale"})
    with pytest.raises(OutputError, match=r"^--out: .*already holds results.*--overwrite"):
        ResultFolder(out)
    with ResultFolder(out, overwrite=True) as work:
        work.write_text("new.csv", "x")
    assert sorted(p.name for p in out.iterdir()) == ["new.csv", STATUS_FILE]
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # the earlier results removed


def test_overwrite_replaces_only_a_result_folder(tmp_path):
    # A folder of something else (no status.json) is never deleted.
    out = tmp_path / "thesis"
    out.mkdir()
    (out / "chapter1.tex").write_text("precious")
    with pytest.raises(OutputError, match=r"^--out: .*no status.json, so it is not a result"):
        ResultFolder(out, overwrite=True)
    assert (out / "chapter1.tex").read_text() == "precious"


def test_a_status_json_visctrl_did_not_write_is_no_result_folder(tmp_path, capsys):
    # mkdir proj; echo '{}' > proj/status.json; echo x > proj/thesis.tex
    proj = tmp_path / "proj"
    proj.mkdir()
    (proj / STATUS_FILE).write_text("{}\n")
    (proj / "thesis.tex").write_text("x\n")
    scenario = tmp_path / "k.toml"
    scenario.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n")
    assert main(["simulate", str(scenario), "--out", str(proj), "--overwrite"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "a status.json visctrl did not write" in err[0]
    assert (proj / "thesis.tex").read_text() == "x\n"
    # Nor does a folder with metrics.json under a parent with any status.json count as a case.
    case = proj / "case"
    case.mkdir()
    (case / "metrics.json").write_text("{}")
    (case / "notes.md").write_text("mine")
    with pytest.raises(OutputError, match="no status.json, so it is not a result folder"):
        ResultFolder(case, overwrite=True)
    assert sorted(p.name for p in case.iterdir()) == ["metrics.json", "notes.md"]


def test_overwrite_keeps_a_result_folder_that_holds_a_file_of_its_user(tmp_path):
    out = _results(tmp_path, files={"runs.csv": "earlier\n", "case/metrics.json": "{}"})
    (out / "case" / "notes.md").write_text("mine")
    with pytest.raises(OutputError, match=r"holds files visctrl did not write \(case/notes.md\)"):
        ResultFolder(out, overwrite=True)
    (out / "case" / "notes.md").unlink()
    # A file visctrl wrote that changed since is the user's too.
    (out / "runs.csv").write_text("edited\n")
    with pytest.raises(OutputError, match=r"did not write \(runs.csv\)"):
        ResultFolder(out, overwrite=True)
    assert (out / "runs.csv").read_text() == "edited\n"


def test_files_added_to_the_earlier_results_during_an_overwrite_are_kept(tmp_path):
    out = _results(tmp_path)
    with pytest.warns(
        UserWarning, match=r"gained or changed files during the run \(notes.md\).*res.new$"
    ):
        with ResultFolder(out, overwrite=True) as work:
            work.write_text("runs.csv", "new\n")
            (out / "notes.md").write_text("mine")
    assert (out / "runs.csv").read_text() == "earlier\n" and (out / "notes.md").exists()
    assert (tmp_path / "res.new" / "runs.csv").read_text() == "new\n"
    assert json.loads((tmp_path / "res.new" / "status.json").read_text())["complete"] is True


def test_a_file_of_the_earlier_results_edited_during_an_overwrite_is_kept(tmp_path):
    out = _results(tmp_path, files={"runs.csv": "earlier\n", "summary.json": "{}"})
    kept = r"runs.csv\) of the earlier .*res are kept in .*res.previous$"
    with pytest.warns(UserWarning, match=kept):
        with ResultFolder(out, overwrite=True) as work:
            work.write_text("runs.csv", "new\n")
            # The same name and size: found as it is removed.
            (out / "runs.csv").write_text("EARLIER\n")
    assert (out / "runs.csv").read_text() == "new\n"
    previous = tmp_path / "res.previous"
    assert sorted(p.name for p in previous.iterdir()) == ["runs.csv", STATUS_FILE]
    assert (previous / "runs.csv").read_text() == "EARLIER\n"


def test_the_current_folder_and_its_parents_are_refused_before_any_work(tmp_path, monkeypatch):
    inner = _results(tmp_path / "a", name="b", files={"x.csv": "x"})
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
    results = _results(tmp_path, "results", {"kinematic/metrics.json": "{}", "summary.md": "s"})
    with ResultFolder(results / "kinematic", overwrite=True) as work:
        work.write_text("metrics.json", '{"new": 1}')
    assert (results / "kinematic" / STATUS_FILE).is_file()
    assert (results / "kinematic" / "metrics.json").read_text() == '{"new": 1}'
    # The parent lists the case no more (its sums were the old files'); the case lists itself.
    parent = json.loads((results / STATUS_FILE).read_text())
    assert list(parent["files"]) == ["summary.md"] and parent["replaced_cases"] == ["kinematic"]
    assert parent["complete"] is True
    # The case now has a manifest of its own, by which the whole folder is still visctrl's.
    with ResultFolder(results, overwrite=True) as work:
        work.write_text("summary.md", "again")
    assert sorted(p.name for p in results.iterdir()) == [STATUS_FILE, "summary.md"]


def test_a_case_written_anew_where_it_was_removed_leaves_its_parents_listing(tmp_path):
    results = _results(tmp_path, "results", {"dynamic/metrics.json": "{}", "summary.md": "s"})
    (results / STATUS_FILE).chmod(0o640)
    (results / "dynamic" / "metrics.json").unlink()
    (results / "dynamic").rmdir()  # the user removed the case; a run writes it again
    with ResultFolder(results / "dynamic") as work:
        work.write_text("metrics.json", '{"new": 1}')
    parent = json.loads((results / STATUS_FILE).read_text())
    assert list(parent["files"]) == ["summary.md"] and parent["replaced_cases"] == ["dynamic"]
    assert oct((results / STATUS_FILE).stat().st_mode & 0o777) == "0o640"  # its mode kept
    assert sorted(p.name for p in results.iterdir()) == ["dynamic", STATUS_FILE, "summary.md"]


def _refusing(monkeypatch, refused):
    """Make ``rename_noreplace(src, dst, fd)`` fail where ``refused(src, dst)``."""
    real = folders.rename_noreplace

    def rename(src, dst, dir_fd):
        if refused(src, dst):
            raise OSError(errno.EBUSY, "Device or resource busy")
        return real(src, dst, dir_fd)

    monkeypatch.setattr(folders, "rename_noreplace", rename)


def test_a_failed_move_says_where_the_results_are(tmp_path, monkeypatch):
    out = tmp_path / "res"
    folder = ResultFolder(out)
    _refusing(monkeypatch, lambda src, dst: dst == "res")
    with pytest.raises(OutputError, match=r"^--out: cannot move the results into .*they are in "):
        folder.finish(True)
    assert (folder.work.path / STATUS_FILE).is_file()


def test_a_failed_move_puts_the_earlier_results_back(tmp_path, monkeypatch):
    out = _results(tmp_path)
    folder = ResultFolder(out, overwrite=True)
    _refusing(monkeypatch, lambda src, dst: "partial" in src)
    with pytest.raises(OutputError, match=r"they are in .*partial"):
        folder.finish(True)
    assert (out / "runs.csv").read_text() == "earlier\n"
    assert not list(tmp_path.glob(".res.old-*"))


def test_a_failed_move_and_put_back_keeps_the_earlier_results_and_says_where(tmp_path, monkeypatch):
    # Neither the new results nor the earlier ones get back into place.
    out = _results(tmp_path)
    folder = ResultFolder(out, overwrite=True)
    _refusing(monkeypatch, lambda src, dst: dst == "res")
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
            work.write_text("runs.csv", "index\n0\n")
            raise error("boom") if error is RuntimeError else error()
    assert (out / "runs.csv").read_text() == "index\n0\n"
    status = _status(out)
    assert (status["complete"], status["reason"]) == (False, reason)
    assert list(status["files"]) == ["runs.csv"]


def test_a_failed_overwrite_keeps_the_earlier_results(tmp_path):
    out = _results(tmp_path, files={"signals.csv": "good"})
    with pytest.raises(KeyboardInterrupt), pytest.warns(UserWarning, match="earlier results"):
        with ResultFolder(out, overwrite=True) as work:
            work.write_text("signals.csv", "partial")
            raise KeyboardInterrupt
    assert (out / "signals.csv").read_text() == "good" and _status(out)["complete"]
    beside = tmp_path / "res.incomplete"
    assert (beside / "signals.csv").read_text() == "partial"
    assert _status(beside)["reason"] == "interrupted"
    # A second one never replaces the first one's: it takes a name of its own.
    with pytest.raises(KeyboardInterrupt), pytest.warns(UserWarning, match=r"res.incomplete-"):
        with ResultFolder(out, overwrite=True) as work:
            raise KeyboardInterrupt
    assert (beside / "signals.csv").read_text() == "partial"
    assert len(list(tmp_path.glob("res.incomplete-*"))) == 1


def test_a_symbolic_link_as_the_folder_is_refused(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for name in ("link", "dangling"):
        with pytest.raises(OutputError, match="symbolic link"):
            ResultFolder(tmp_path / name)


def test_an_empty_folder_at_out_is_taken(tmp_path):
    (tmp_path / "res").mkdir()
    with ResultFolder(tmp_path / "res") as work:
        work.write_text("a.txt", "1")
    assert (tmp_path / "res" / "a.txt").read_text() == "1"


# ------------------------------------------------------------ others' folders
def test_a_parent_others_can_change_is_refused_unless_sticky(tmp_path):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # anyone may swap the staging folder for a link
    with pytest.raises(OutputError, match=r"^--out: .*shared is writable by others and not st"):
        ResultFolder(shared / "res")
    os.chmod(shared, 0o1777)  # sticky, as /tmp is: only we may rename our entries
    with ResultFolder(shared / "res") as work:
        work.write_text("a.txt", "1")
    assert (shared / "res" / "a.txt").is_file()
    # The Python API's plain paths are held to the same rule.
    os.chmod(shared, 0o777)
    with pytest.raises(OutputError, match=r"^out: .*shared is writable by others"):
        Folder(shared / "api")


def _snapshot(folder):
    """The modes of ``folder`` and its files, and the files' contents."""
    files = {p.name: (p.stat().st_mode, p.read_bytes()) for p in folder.iterdir()}
    return folder.stat().st_mode, files


def _swap_on_second_write(monkeypatch, staging, victim):
    """After the first file is written, ``staging`` becomes a link to ``victim``.

    As its parent's owner could do: the staging folder renamed away and a
    link left in its place, between two writes.
    """
    real, seen = os.write, []

    def write(fd, data):
        if len(seen) == 1 and not (staging.is_symlink()):
            staging.rename(staging.with_name("moved-away"))
            staging.symlink_to(victim)
        seen.append(fd)
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to give a folder to another user")
def test_a_parent_of_another_user_is_refused_and_a_swapped_staging_folder_is_not_followed(
    tmp_path, monkeypatch
):
    parent = tmp_path / "theirs"
    parent.mkdir(mode=0o755)
    os.chown(parent, NOBODY, NOBODY)
    with pytest.raises(OutputError, match=r"theirs belongs to uid 65534, not to you or root"):
        ResultFolder(parent / "res")
    assert list(parent.iterdir()) == []
    # Past the check (as if it were not there), the swap still reaches nothing of root's.
    victim = tmp_path / "root-only"
    victim.mkdir(mode=0o700)
    (victim / "metrics.json").write_text("root's own\n")
    (victim / "secret").write_text("s")
    os.chmod(victim / "secret", 0o600)
    before = _snapshot(victim)
    monkeypatch.setattr(safedir, "unsafe_folder", lambda st: None)
    folder = ResultFolder(parent / "res")
    _swap_on_second_write(monkeypatch, folder.work.path, victim)
    with pytest.raises(OutputError, match="staging folder .* was moved or replaced during the run"):
        with folder as work:
            work.write_text("signals.csv", "1\n")
            work.write_text("metrics.json", "{}\n")
            work.sub("kinematic").write_text("metrics.json", "{}\n")
    assert _snapshot(victim) == before  # nothing written there, no mode changed
    moved = parent / "moved-away"  # the folder visctrl opened holds all it wrote
    assert sorted(p.name for p in moved.iterdir()) == [
        "kinematic", "metrics.json", "signals.csv", STATUS_FILE,
    ]  # fmt: skip
    assert not (parent / "res").exists()


@pytest.mark.skipif(os.geteuid() != 0, reason="needs root to make a link of another user's")
def test_a_link_of_another_users_on_the_way_is_not_followed(tmp_path, monkeypatch):
    # In a sticky folder anyone may add an entry: a link there, made by
    # another user, to a folder of root's would take the results there.
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o1777)
    victim = tmp_path / "root-only"
    victim.mkdir(mode=0o700)
    link = shared / "theirs"
    link.symlink_to(victim)
    os.chown(link, NOBODY, NOBODY, follow_symlinks=False)
    with pytest.raises(OutputError, match=r"theirs is a link of uid 65534's, not yours or root's"):
        ResultFolder(link / "out")
    assert list(victim.iterdir()) == []
    # The compile cache is refused through it too.
    from visctrl.backends import jit

    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(link / "jit"))
    with pytest.raises(jit.CacheError, match=r"theirs is a link of uid 65534's"):
        jit.cache_dir()
    assert list(victim.iterdir()) == []
    # A link of one's own is taken, as the system takes it.
    own = shared / "mine"
    own.symlink_to(victim)
    assert safedir.resolved(own / "out") == victim / "out"


# ------------------------------------------------------- results never destroyed
def test_two_runs_started_into_one_new_folder_keep_both(tmp_path):
    out = tmp_path / "res"
    first, second = ResultFolder(out), ResultFolder(out)  # both see a new folder
    with first as work:
        work.write_text("runs.csv", "first\n")
    with pytest.warns(UserWarning, match=r"res was made or filled during the run.*res.new$"):
        with second as work:
            work.write_text("runs.csv", "second\n")
    assert (out / "runs.csv").read_text() == "first\n"
    assert (tmp_path / "res.new" / "runs.csv").read_text() == "second\n"
    assert second.written == tmp_path / "res.new"


def _cli_run(tmp_path, monkeypatch, during):
    """``visctrl simulate`` whose run writes two files and calls ``during(out)``."""
    cli = importlib.import_module("visctrl.cli.simulate")

    def run(scenario, work, figures, backend=None):
        work.write_text("signals.csv", "time\n0\n")
        during(tmp_path / "res")
        work.write_text("metrics.json", "FULL\n")
        return {"xi_rel_err_final": 0.0, "err_final": 0.0, "wall_s": 0.0}

    monkeypatch.setattr(cli, "_run_one", run)
    scenario = tmp_path / "k.toml"
    scenario.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n")
    return main(["simulate", str(scenario), "--out", str(tmp_path / "res")])


def test_a_folder_made_at_out_during_the_run_is_kept_and_the_command_says_so(
    tmp_path, monkeypatch, capsys
):
    def user_makes_it(out):
        out.mkdir()
        (out / "notes.txt").write_text("mine")

    assert _cli_run(tmp_path, monkeypatch, user_makes_it) == 1
    captured = capsys.readouterr()
    warning = [line for line in captured.err.splitlines() if "warning" in line]
    assert len(warning) == 1 and warning[0].endswith(f"the results are in {tmp_path}/res.new")
    assert captured.out.strip().endswith(f"-> {tmp_path}/res.new")
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == ["notes.txt"]
    assert (tmp_path / "res.new" / "metrics.json").read_text() == "FULL\n"


def test_a_full_disk_is_one_line_naming_out_and_keeps_what_was_written(
    tmp_path, monkeypatch, capsys
):
    real = os.write

    def full(fd, data):
        if bytes(data).startswith(b"FULL"):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(os, "write", full)
    assert _cli_run(tmp_path, monkeypatch, lambda out: None) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [
        f"visctrl: error: --out: cannot write {tmp_path}/res/metrics.json (No space left on device)"
    ]
    out = tmp_path / "res"
    assert (out / "signals.csv").read_text() == "time\n0\n"
    status = _status(out)
    assert status["complete"] is False and "No space left on device" in status["reason"]
    assert status["files"]["metrics.json"]["size"] == 0  # created, nothing reached it


def test_a_disk_too_full_for_status_json_still_moves_what_was_written(tmp_path, monkeypatch):
    real, full = os.write, []

    def write(fd, data):
        if full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return real(fd, data)

    monkeypatch.setattr(os, "write", write)
    out = tmp_path / "res"
    with pytest.raises(OutputError, match=r"cannot write .*b.csv \(No space left on device\)$"):
        with ResultFolder(out) as work:
            work.write_text("a.csv", "1\n")
            full.append(True)
            work.write_text("b.csv", "2\n")
    assert (out / "a.csv").read_text() == "1\n"
    # Marked unfinished since it was made: what stopped it could not be written.
    assert _status(out) == {
        "complete": False,
        "reason": folders.UNFINISHED,
        "written_by": _status(out)["written_by"],
        "files": {},
    }
    assert [p.name for p in tmp_path.iterdir()] == ["res"]  # no staging or temporary file left


def test_a_name_too_long_is_one_line_naming_out(tmp_path, capsys):
    scenario = tmp_path / "k.toml"
    scenario.write_text("[arm]\nlink_lengths = [0.3, 0.21]\n")
    long = tmp_path / ("r" * 300)
    assert main(["simulate", str(scenario), "--out", str(long)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.match(
        r"visctrl: error: --out: the name r+\.\.\. is 300 bytes", err[0]
    )
    assert "Errno" not in err[0] and sorted(p.name for p in tmp_path.iterdir()) == ["k.toml"]
    # The longest name the file system takes is fine, and so is a folder beside it.
    longest = tmp_path / ("r" * 255)
    first, second = ResultFolder(longest), ResultFolder(longest)
    with first as work:
        work.write_text("a.txt", "1")
    with pytest.warns(UserWarning, match="during the run"), second as work:
        work.write_text("a.txt", "2")
    assert first.written == longest and second.written.name.endswith(".new")
    assert (second.written / "a.txt").read_text() == "2"


def test_a_staging_folder_says_it_is_unfinished_from_the_start(tmp_path):
    # Killed outright, a run leaves its hidden staging folder saying so.
    folder = ResultFolder(tmp_path / "res")
    status = json.loads((folder.work.path / STATUS_FILE).read_text())
    assert status["complete"] is False and status["reason"] == folders.UNFINISHED
    with folder as work:
        work.write_text("a.csv", "1\n")
    assert _status(tmp_path / "res")["complete"] is True


def test_two_cases_written_again_at_once_both_leave_the_listing(tmp_path, monkeypatch):
    # Each reads, edits and replaces the parent's listing, one at a time (a lock
    # on the parent): one that cannot wait its turn says so and edits nothing,
    # so no edit is written over another.
    files = {"kinematic/metrics.json": "{}", "dynamic/metrics.json": "{}", "summary.md": "s"}
    results = _results(tmp_path, "results", files)
    kin = ResultFolder(results / "kinematic", overwrite=True)
    dyn = ResultFolder(results / "dynamic", overwrite=True)
    real = folders.ResultFolder._rewrite_listing

    def meanwhile(self, prefix):
        if prefix == "kinematic/":  # the other run finishes while this one holds the lock
            with pytest.warns(UserWarning, match=r"still lists the replaced dynamic \(another"):
                dyn.finish(True)
        return real(self, prefix)

    monkeypatch.setattr(folders.ResultFolder, "_rewrite_listing", meanwhile)
    kin.finish(True)
    monkeypatch.undo()
    parent = json.loads((results / STATUS_FILE).read_text())
    # The one that could not wait said so, and left its case listed; the next write drops it.
    assert parent["replaced_cases"] == ["kinematic"] and "dynamic/metrics.json" in parent["files"]
    with ResultFolder(results / "dynamic", overwrite=True) as work:
        work.write_text("metrics.json", "{}")
    parent = json.loads((results / STATUS_FILE).read_text())
    assert list(parent["files"]) == ["summary.md"]
    assert parent["replaced_cases"] == ["dynamic", "kinematic"]


def test_a_listing_left_by_a_killed_rewrite_is_visctrls_own(tmp_path):
    results = _results(tmp_path, "results", {"summary.md": "s"})
    (results / ".status.json.0123abcd").write_text("{}")  # killed between write and move
    with ResultFolder(results, overwrite=True) as work:
        work.write_text("summary.md", "again")
    assert sorted(p.name for p in results.iterdir()) == [STATUS_FILE, "summary.md"]
