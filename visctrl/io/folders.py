"""Result folders handled like data: new or refused, written aside, marked complete.

A command's results are written into a staging folder beside the target
(``.NAME.partial-XXXX``, created private), which is also the check that the
target's parent is writable, and one that no one else could change (see
``visctrl.safedir``), before any work starts.  Every file is made inside
the open staging folder, never through a link.  When the command ends,
``status.json`` says whether the results are complete (and, if not, why) and
lists every file written with its size and SHA-256, and the staging folder is
renamed into place without replacing anything: a folder that appeared there
meanwhile is left alone and the results go beside it (``NAME.new``, or
``NAME.incomplete`` for a run that did not finish).

An existing folder with files is refused unless the command is told to
overwrite it, and then only if it holds nothing but what visctrl wrote there,
as its ``status.json`` lists it (or its parent's, for a case of
``reproduce``): only those files are removed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import hashlib
import json
import os
import secrets
import stat
import time
import warnings
import weakref
from dataclasses import dataclass
from pathlib import Path

from .. import __version__
from ..interrupts import interrupt_reason, interrupts_held, is_interrupt
from ..safedir import DIR_FLAGS, READ_FLAGS, Folder, OutputError, open_dir, rename_noreplace

__all__ = [
    "OutputError",
    "ResultFolder",
    "METRICS_FILE",
    "STATUS_FILE",
]

#: The file that says whether a result folder is complete.
STATUS_FILE = "status.json"

#: Its reason from the start of a run until the run says how it ended.
UNFINISHED = "not finished: the run stopped before it could say why (killed, or the disk full)"

#: A run's figures of merit, in every folder of one run (a case of ``reproduce`` too).
METRICS_FILE = "metrics.json"


#: Longest part of the target's name kept in the names of its staging folders.
_STEM = 64

#: A status.json larger than this (bytes) is no result folder's.
_STATUS_MAX = 16 << 20


@dataclass(frozen=True)
class _Earlier:
    """Results that ``--overwrite`` replaces: which folder, and the manifest that lists them."""

    identity: tuple[int, int]
    manifest: dict
    prefix: str  # of its files in the manifest: "" for a result folder, "NAME/" for a case


class ResultFolder:
    """A result folder being written: ``with ResultFolder(out) as work: ...``.

    Inside the block, write through ``work`` (a ``visctrl.safedir.Folder``
    on the staging folder).  On leaving it, the folder is marked complete, or,
    if the block raised (an error, Ctrl-C), marked incomplete with the reason,
    and moved to ``out`` all the same, so that what was computed is kept.

    Parameters
    ----------
    out : path
        The result folder.
    overwrite : bool
        Replace an existing folder that holds files (refused otherwise): only
        one that holds nothing but the files visctrl wrote there.
    option : str
        How the folder was given, for messages (``--out``).

    Attributes
    ----------
    written : Path
        Where the results went (after the block): ``out``, or beside it when
        a folder appeared there during the run (a warning says so).

    Raises
    ------
    OutputError
        Before any work is done: if ``out`` holds files and ``overwrite`` is
        false, or it holds files but is no result folder (no ``status.json``
        of visctrl's listing them, its own or, for a case of ``reproduce``,
        its parent's) or also files visctrl did not write; if it is not a
        folder, is a symbolic link, the current folder or holds it, is a mount
        point, has a name too long for the file system, or its parent is not
        writable or could be changed by others.
    """

    def __init__(self, out: str | os.PathLike, *, overwrite: bool = False, option: str = "--out"):
        self.path = Path(out)
        self.option = option
        self.complete: bool | None = None
        self.written: Path | None = None
        self._noted: dict = {}
        try:
            self._check_place(str(out))
        except OutputError:
            raise
        except OSError as err:
            raise OutputError(f"{option}: {self.path} ({err.strerror or err})") from None
        self._parent_path = self.path.absolute().parent
        self._parent = open_dir(self._parent_path, label=option, create=True, check_last=True)
        self._close_parent = weakref.finalize(self, os.close, self._parent)
        try:
            self._earlier = self._earlier_results(overwrite)
            self._staged = self._new_name(f".{self.path.name[:_STEM]}.partial-")
            fd = os.open(self._staged, DIR_FLAGS, dir_fd=self._parent)
        except OSError as err:
            self._close_parent()
            if isinstance(err, OutputError):
                raise
            raise OutputError(
                f"{option}: cannot write into {self._parent_path} ({err.strerror or err})"
            ) from None
        self.work = Folder._opened(fd, self._parent_path / self._staged, self.path, option, {}, "")
        # Unfinished from the start: a run killed outright, or one whose last
        # status cannot be written (a full disk), leaves a folder that says so.
        try:
            self._write_status({"complete": False, "reason": UNFINISHED})
        except BaseException:
            self.work.close()
            self._close_parent()
            raise

    def _write_status(self, status: dict) -> None:
        files = {k: v for k, v in self.work.written().items() if k != STATUS_FILE}
        status = {**status, "written_by": f"visctrl {__version__}", "files": files}
        self.work.write_text(STATUS_FILE, json.dumps(status, indent=2) + "\n", atomic=True)

    def _check_place(self, given: str) -> None:
        option = self.option
        if given == "":
            raise OutputError(f"{option}: empty; give a folder")
        _check_length(self.path, option)
        if self.path.is_symlink():
            raise OutputError(f"{option}: {self.path} is a symbolic link; give the folder itself")
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{option}: {self.path} exists and is not a folder")
        here, full = Path.cwd().resolve(), self.path.resolve()
        if full == here or full in here.parents:
            raise OutputError(
                f"{option}: {self.path} is the current folder or holds it; give a folder inside it"
            )
        if self.path.name in ("", ".", ".."):
            raise OutputError(f"{option}: {self.path}: give the folder by its own name")
        if full.is_dir() and os.path.ismount(full):
            raise OutputError(f"{option}: {self.path} is a mount point; give a folder inside it")

    def _earlier_results(self, overwrite: bool) -> _Earlier | None:
        """What an ``--overwrite`` replaces (``None`` for a new or empty folder); refused else."""
        option, name = self.option, self.path.name
        try:
            fd = os.open(name, DIR_FLAGS, dir_fd=self._parent)
        except FileNotFoundError:
            return None
        try:
            if not os.listdir(fd):
                return None
            if not overwrite and not self._lists(fd):
                raise OutputError(
                    f"{option}: {self.path} is not empty and holds no results visctrl wrote "
                    f"(no {STATUS_FILE}); choose a new or empty folder"
                )
            if not overwrite:
                raise OutputError(
                    f"{option}: {self.path} already holds results; choose a new folder or pass "
                    f"--overwrite"
                )
            manifest, prefix = self._manifest_of(fd)
            foreign = _unwritten(fd, manifest, prefix)
            if foreign:
                raise OutputError(
                    f"{option}: {self.path} holds files visctrl did not write ({_names(foreign)}); "
                    f"--overwrite removes only what it wrote: move them away or choose another "
                    f"folder"
                )
            st = os.fstat(fd)
            return _Earlier((st.st_dev, st.st_ino), manifest, prefix)
        finally:
            os.close(fd)

    def _lists(self, fd: int) -> bool:
        """Whether the open folder ``fd`` has a status file, or is a case its parent's lists."""
        return _has(fd, STATUS_FILE) or _lists_case(_manifest(self._parent), self.path.name)

    def _manifest_of(self, fd: int) -> tuple[dict, str]:
        """The manifest that lists the results in the open folder ``fd``, and their prefix there."""
        own = _manifest(fd)
        if own is not None:
            return own, ""
        name = self.path.name
        parent = _manifest(self._parent)
        exists = _has(fd, STATUS_FILE)
        # A case of reproduce (results/kinematic) is listed in its parent's manifest.
        if not exists and _lists_case(parent, name):
            return parent, f"{name}/"
        what = f"a {STATUS_FILE} visctrl did not write" if exists else f"no {STATUS_FILE}"
        raise OutputError(
            f"{self.option}: {self.path} holds files but {what}, so it is not a result folder "
            f"(one whose {STATUS_FILE} lists the files visctrl wrote); --overwrite replaces only "
            f"those"
        )

    def _new_name(self, prefix: str) -> str:
        """A new private folder ``PREFIX`` + random characters in the parent; its name."""
        for _ in range(100):
            name = f"{prefix}{secrets.token_hex(4)}"
            try:
                os.mkdir(name, 0o700, dir_fd=self._parent)
            except FileExistsError:
                continue
            return name
        raise FileExistsError(f"no free name {prefix}XXXXXXXX")

    def note(self, **fields) -> None:
        """Fields for ``status.json`` beside ``complete`` and ``reason`` (how much was done).

        Parameters
        ----------
        **fields
            Values by name, written to ``status.json`` as they are (any name).
        """
        self._noted.update(fields)

    def __enter__(self) -> Folder:
        return self.work

    def __exit__(self, kind, value, tb) -> bool:
        if kind is None:
            self.finish(True)
            return False
        reason = interrupt_reason() if is_interrupt(value) else str(value) or kind.__name__
        try:
            self.finish(False, reason)
        except OutputError as err:
            if err is not self._status_error:
                raise
            # status.json not written (a full disk): the error that stopped the run goes up.
        return False

    def finish(self, complete: bool, reason: str | None = None, **extra) -> Path:
        """Mark the results (in)complete and move them into place; return where they went.

        Complete results replace the target folder if it is new (or empty),
        or holds the earlier results that ``overwrite`` replaces: those are
        removed then, only the files visctrl wrote.  Otherwise they go beside
        it as ``NAME.new`` (``NAME.incomplete`` for a run that did not
        complete; ``-XXXXXXXX`` added if that is taken), with a warning: a
        folder with files in it that appeared there during the run, or the
        earlier results of a run that did not complete, are kept.
        Nothing is replaced by the move itself.

        Parameters
        ----------
        complete : bool
            Whether the run finished.
        reason : str, optional
            Why it did not.
        **extra
            More fields for ``status.json``, after those of :meth:`note` (any name).
        """
        self._status_error = None
        try:
            fields = {**self._noted, **extra}
            self._write_status({"complete": bool(complete), "reason": reason, **fields})
        except OutputError as err:
            # The results are moved into place all the same, still marked unfinished.
            self._status_error = err
        os.fchmod(self.work.fileno(), 0o755)
        # Between the moves the target is gone, or the earlier results half
        # removed: an interrupt waits for them.
        with interrupts_held():
            target, why = self._move(complete)
        self.work.close()
        self._close_parent()
        self.complete = bool(complete)
        self.written = target
        if why is not None:
            warnings.warn(f"{self.option}: {why}; the results are in {target}", stacklevel=2)
        if self._status_error is not None:
            raise self._status_error
        return target

    # ---------------------------------------------------------------- the moves
    def _move(self, complete: bool) -> tuple[Path, str | None]:
        name = self.path.name
        try:
            st = os.stat(self._staged, dir_fd=self._parent, follow_symlinks=False)
        except OSError:
            st = None
        if st is None or not os.path.samestat(st, os.fstat(self.work.fileno())):
            # Only whoever can change the parent could have done it (refused at the start).
            raise OutputError(
                f"{self.option}: the staging folder {self._parent_path / self._staged} was "
                f"moved or replaced during the run; the results are not moved into place"
            )
        if self._earlier is not None and not complete:
            return self._beside(self._staged, ".incomplete"), (
                f"the earlier results in {self.path} are kept"
            )
        aside, why = None, None
        if self._earlier is not None:
            aside, why = self._set_aside()
        if why is None:
            try:
                self._rename(self._staged, name, empty_ok=aside is None)
            except FileExistsError:
                why = f"{self.path} was made or filled during the run, and is left as it is"
                if aside is not None:
                    self._keep(aside, "the earlier results")
            except OutputError as err:
                raise self._put_back(aside, err) from None
            else:
                if aside is not None:
                    self._remove_earlier(aside)
                self._unlist_case(name)
                return self.path, None
        return self._beside(self._staged, ".new" if complete else ".incomplete"), why

    def _rename(self, src: str, dst: str, *, empty_ok: bool = False) -> None:
        """Rename ``src`` to ``dst`` in the parent, replacing nothing but an empty folder."""
        if empty_ok:
            with contextlib.suppress(OSError):  # never a folder with files in it
                os.rmdir(dst, dir_fd=self._parent)
        try:
            rename_noreplace(src, dst, self._parent)
        except FileExistsError:
            raise
        except OSError as err:
            if err.errno == errno.ENOTEMPTY:
                raise FileExistsError(err.errno, err.strerror) from None
            raise OutputError(
                f"{self.option}: cannot move the results into {self._parent_path / dst} "
                f"({err.strerror or err}); they are in {self._parent_path / src}"
            ) from None

    def _beside(self, src: str, suffix: str) -> Path:
        """Move ``src`` to ``NAME + suffix``, or to a new name from it if taken; return where."""
        base = _fitting(self.path.name, suffix, self._parent)
        for name in [base, *(f"{base}-{secrets.token_hex(4)}" for _ in range(20))]:
            try:
                self._rename(src, name)
            except FileExistsError:
                continue
            return self.path.with_name(name)
        raise OutputError(
            f"{self.option}: no free name beside {self.path}; the results are in "
            f"{self._parent_path / src}"
        )

    def _set_aside(self) -> tuple[str | None, str | None]:
        """Move the earlier results to a hidden name; return it, or why they are left alone."""
        earlier, name = self._earlier, self.path.name
        try:
            fd = os.open(name, DIR_FLAGS, dir_fd=self._parent)
        except FileNotFoundError:  # removed during the run: the results take its place
            return None, None
        except OSError:
            return None, f"{self.path} was changed during the run, and is left as it is"
        try:
            st = os.fstat(fd)
            if (st.st_dev, st.st_ino) != earlier.identity:
                return None, f"{self.path} was replaced during the run, and is left as it is"
            # Names only here: each file's content is checked as it is removed.
            foreign = _unwritten(fd, earlier.manifest, earlier.prefix, hashes=False)
        finally:
            os.close(fd)
        if foreign:
            return None, (
                f"{self.path} gained or changed files during the run ({_names(foreign)}), and is "
                f"left as it is"
            )
        aside = f".{name[:_STEM]}.old-{secrets.token_hex(4)}"
        try:
            rename_noreplace(name, aside, self._parent)
        except OSError as err:
            return None, f"{self.path} could not be moved aside ({err.strerror or err})"
        return aside, None

    def _put_back(self, aside: str | None, err: OutputError) -> OutputError:
        """The earlier results back in place after a failed move; the error that says where."""
        message = str(err)
        if aside is not None:
            try:
                rename_noreplace(aside, self.path.name, self._parent)
            except OSError:
                message += f", the earlier ones in {self._parent_path / aside}"
        return OutputError(message)

    def _remove_earlier(self, aside: str) -> None:
        """Remove what visctrl wrote of the earlier results, set aside; keep anything else."""
        earlier = self._earlier
        try:
            fd = os.open(aside, DIR_FLAGS, dir_fd=self._parent)
            try:
                kept = _unwritten(fd, earlier.manifest, earlier.prefix, remove=True)
            finally:
                os.close(fd)
            if not kept:
                os.rmdir(aside, dir_fd=self._parent)
                return
        except OSError as err:
            kept = [f"({err.strerror or err})"]
        self._keep(aside, f"files visctrl did not write or that changed since ({_names(kept)})")

    def _unlist_case(self, case: str) -> None:
        """Drop a replaced case's files from its parent's ``status.json``; its own lists them.

        The parent's listing would name files that are gone, with their old
        sums.  Written whole under a new name, then moved over the old one.
        """
        if not _lists_case(_manifest(self._parent), case):
            return  # not a case of a result folder (or one already dropped)
        # Two cases written again at once each read, edit and replace the
        # listing: one at a time, or one's edit is lost.  (A short wait: the
        # move it follows holds interrupts back.)
        if not _locked(self._parent, _LISTING_WAIT_S):
            self._still_listed(case, f"another run held it for {_LISTING_WAIT_S:g} s")
            return
        try:
            self._rewrite_listing(case)
        finally:
            fcntl.flock(self._parent, fcntl.LOCK_UN)

    def _still_listed(self, case: str, why: str) -> None:
        warnings.warn(
            f"{self.option}: the parent's {STATUS_FILE} still lists the replaced {case} ({why})",
            stacklevel=6,
        )

    def _rewrite_listing(self, case: str) -> None:
        status = _manifest(self._parent)
        if not _lists_case(status, case):
            return  # dropped by another run meanwhile
        prefix = f"{case}/"
        status["files"] = {k: v for k, v in status["files"].items() if not k.startswith(prefix)}
        status["replaced_cases"] = sorted({*status.get("replaced_cases", ()), case})
        tmp = f"{_LISTING_TMP}{secrets.token_hex(4)}"
        try:
            mode = stat.S_IMODE(os.stat(STATUS_FILE, dir_fd=self._parent).st_mode)
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600,
                         dir_fd=self._parent)  # fmt: skip
            with open(fd, "w") as fh:
                os.fchmod(fd, mode)  # the file's own mode, as it was
                fh.write(json.dumps(status, indent=2) + "\n")
            os.replace(tmp, STATUS_FILE, src_dir_fd=self._parent, dst_dir_fd=self._parent)
        except OSError as err:
            with contextlib.suppress(OSError):
                os.unlink(tmp, dir_fd=self._parent)
            self._still_listed(case, str(err.strerror or err))

    def _keep(self, aside: str, what: str) -> None:
        """Give what is left of the earlier results, set aside, a name beside the target."""
        try:
            where = self._beside(aside, ".previous")
        except OutputError:
            where = self._parent_path / aside
        warnings.warn(
            f"{self.option}: {what} of the earlier {self.path} are kept in {where}", stacklevel=5
        )


#: The longest wait (s) for another run's rewrite of a parent's listing, which
#: takes milliseconds.
_LISTING_WAIT_S = 0.5

#: A parent's listing being rewritten: the name, then eight hex digits.
_LISTING_TMP = f".{STATUS_FILE}."


def _locked(fd: int, wait_s: float) -> bool:
    """An exclusive lock on the open folder ``fd`` within ``wait_s`` seconds (advisory)."""
    deadline = time.monotonic() + wait_s
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)


def _lists_case(status: dict | None, case: str) -> bool:
    """Whether a result folder's ``status`` lists files of its case folder ``case``."""
    return status is not None and any(k.startswith(f"{case}/") for k in status["files"])


def _leftover_listing(name: str) -> bool:
    """A parent's listing whose rewrite a killed run left behind."""
    tail = name[len(_LISTING_TMP) :]
    return (
        name.startswith(_LISTING_TMP)
        and len(tail) == 8
        and all(c in "0123456789abcdef" for c in tail)
    )


# -------------------------------------------------------------------- manifests
def _has(fd: int, name: str) -> bool:
    try:
        os.stat(name, dir_fd=fd, follow_symlinks=False)
    except FileNotFoundError:
        return False
    return True


def _manifest(fd: int) -> dict | None:
    """The ``status.json`` visctrl wrote in the open folder ``fd``; ``None`` if none is."""
    try:
        f = os.open(STATUS_FILE, READ_FLAGS, dir_fd=fd)
    except OSError:
        return None
    with open(f, "rb") as fh:
        if not stat.S_ISREG(os.fstat(f).st_mode):  # a FIFO, a device
            return None
        data = fh.read(_STATUS_MAX + 1)
    try:
        status = json.loads(data) if len(data) <= _STATUS_MAX else None
    except (ValueError, RecursionError):
        return None
    if not isinstance(status, dict) or not str(status.get("written_by", "")).startswith("visctrl"):
        return None
    files = status.get("files")
    if not isinstance(files, dict) or not all(_entry(e) for e in files.values()):
        return None
    return status


def _entry(e) -> bool:
    return (
        isinstance(e, dict) and isinstance(e.get("size"), int) and isinstance(e.get("sha256"), str)
    )


def _same(fd: int, name: str, entry: dict | None, hashes: bool) -> bool:
    """Whether the file ``name`` in ``fd`` is the one ``entry`` lists (size and SHA-256)."""
    if entry is None:
        return False
    try:
        f = os.open(name, READ_FLAGS, dir_fd=fd)
    except OSError:
        return False
    with open(f, "rb") as fh:
        st = os.fstat(f)
        if not stat.S_ISREG(st.st_mode) or st.st_size != entry["size"]:
            return False
        return not hashes or hashlib.file_digest(fh, "sha256").hexdigest() == entry["sha256"]


def _unwritten(
    fd: int, manifest: dict, prefix: str, *, hashes: bool = True, remove: bool = False
) -> list[str]:
    """The entries of the open folder ``fd`` visctrl did not write, as ``manifest`` lists them.

    ``prefix`` is the folder's in the manifest (``""`` where it lies).  A
    subfolder with a ``status.json`` of its own (a case written again on its
    own) is judged by that one; an empty folder holds nothing to lose.  With
    ``remove`` the others are removed: each file checked just before, folders
    once empty, the manifest last.
    """
    files, kept = manifest["files"], []
    for name in sorted(os.listdir(fd)):
        mode = os.stat(name, dir_fd=fd, follow_symlinks=False).st_mode
        if stat.S_ISDIR(mode):
            sub = os.open(name, DIR_FLAGS, dir_fd=fd)
            try:
                own = _manifest(sub)
                inner = _unwritten(
                    sub,
                    own or manifest,
                    "" if own else f"{prefix}{name}/",
                    hashes=hashes,
                    remove=remove,
                )
            finally:
                os.close(sub)
            kept += [f"{name}/{k}" for k in inner]
            if remove and not inner:
                with contextlib.suppress(OSError):
                    os.rmdir(name, dir_fd=fd)
        elif name == STATUS_FILE and not prefix:
            continue  # the manifest itself
        elif not prefix and _leftover_listing(name):
            if remove:  # visctrl's own, from a run killed as it rewrote the listing
                os.unlink(name, dir_fd=fd)
        elif _same(fd, name, files.get(prefix + name), hashes or remove):
            if remove:
                os.unlink(name, dir_fd=fd)
        else:
            kept.append(name)
    if remove and not kept and not prefix:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(STATUS_FILE, dir_fd=fd)
    return kept


def _names(names: list[str], most: int = 3) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


# --------------------------------------------------------------------- names
def _name_max(path: Path) -> int:
    """The longest name (bytes) the file system of ``path``'s nearest existing folder takes."""
    where = os.path.abspath(path)
    while not os.path.isdir(where):
        where = os.path.dirname(where)
    try:
        return os.pathconf(where, "PC_NAME_MAX")
    except (OSError, ValueError):
        return 255


def _check_length(path: Path, option: str) -> None:
    """A name in ``path`` too long for the file system, refused before any work."""
    limit = _name_max(path)
    for part in path.parts:
        n = len(os.fsencode(part))
        if n > limit:
            raise OutputError(
                f"{option}: the name {part[:20]}... is {n} bytes long; the file system takes at "
                f"most {limit}"
            )
    total = len(os.fsencode(os.path.abspath(path)))
    if total >= 4096:
        raise OutputError(
            f"{option}: the path is {total} bytes long in all; the system takes at most 4095"
        )


def _fitting(name: str, suffix: str, dir_fd: int) -> str:
    """``name + suffix``, ``name`` cut short so that it and a ``-XXXXXXXX`` fit in ``dir_fd``."""
    try:
        limit = os.fpathconf(dir_fd, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    room = limit - len(os.fsencode(suffix)) - 9
    while len(os.fsencode(name)) > room:
        name = name[:-1]
    return name + suffix
