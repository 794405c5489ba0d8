"""Result folders handled like data: new or refused, written aside, marked complete.

A command's results are written into a staging folder beside the target
(``.NAME.partial-XXXX``, created private), which is also the check that the
target's parent is writable, before any work starts.  When the command ends,
``status.json`` says whether the results are complete (and, if not, why) and
the staging folder is renamed into place, so a folder never holds figures or
summaries of an earlier run beside new data.  An existing folder with files is
refused unless the command is told to overwrite it; it is then replaced whole.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

from .interrupts import interrupt_reason, interrupts_held, is_interrupt

__all__ = [
    "OutputError",
    "ResultFolder",
    "METRICS_FILE",
    "STATUS_FILE",
]

#: The file that says whether a result folder is complete.
STATUS_FILE = "status.json"

#: A run's figures of merit, in every folder of one run (a case of ``reproduce`` too).
METRICS_FILE = "metrics.json"


class OutputError(OSError):
    """The output folder cannot be used (the message names it and says why)."""


class ResultFolder:
    """A result folder being written: ``with ResultFolder(out) as work: ...``.

    Inside the block, write into ``work`` (the staging folder).  On leaving it,
    the folder is moved to ``out`` and marked complete, or, if the block
    raised (an error, Ctrl-C), marked incomplete with the reason and moved to
    ``out`` all the same, so that what was computed is kept.

    Parameters
    ----------
    out : path
        The result folder.
    overwrite : bool
        Replace an existing folder that holds files (refused otherwise).
    option : str
        How the folder was given, for messages (``--out``).

    Raises
    ------
    OutputError
        Before any work is done: if ``out`` holds files and ``overwrite`` is
        false, or it holds files but is no result folder (neither a
        ``status.json`` of its own nor a run's ``metrics.json`` in a folder
        that has one, as a case of ``reproduce``); if it is not a folder, is
        the current folder or holds it, is a mount point, or its parent is not
        writable.
    """

    def __init__(self, out: str | os.PathLike, *, overwrite: bool = False, option: str = "--out"):
        self.path = Path(out)
        self.option = option
        if self.path.is_symlink():
            raise OutputError(f"{option}: {self.path} is a symbolic link; give the folder itself")
        if self.path.exists() and not self.path.is_dir():
            raise OutputError(f"{option}: {self.path} exists and is not a folder")
        if str(out) == "":
            raise OutputError(f"{option}: empty; give a folder")
        here, full = Path.cwd().resolve(), self.path.resolve()
        if full == here or full in here.parents:
            raise OutputError(
                f"{option}: {self.path} is the current folder or holds it; give a folder inside it"
            )
        if full.is_dir() and os.path.ismount(full):
            raise OutputError(f"{option}: {self.path} is a mount point; give a folder inside it")
        if self.path.is_dir() and any(self.path.iterdir()):
            if not overwrite:
                raise OutputError(
                    f"{option}: {self.path} already holds results; choose a new folder or pass "
                    f"--overwrite"
                )
            # --overwrite replaces results (a result folder, or a case of
            # one such as reproduce's), never a folder of something else.
            case = (self.path.parent / STATUS_FILE).is_file() and (
                self.path / METRICS_FILE
            ).is_file()
            if not ((self.path / STATUS_FILE).is_file() or case):
                raise OutputError(
                    f"{option}: {self.path} holds files but no {STATUS_FILE}, so it is not a "
                    f"result folder; --overwrite replaces only those"
                )
        parent = self.path.absolute().parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
            self.work = Path(tempfile.mkdtemp(prefix=f".{self.path.name}.partial-", dir=parent))
        except OSError as err:
            raise OutputError(
                f"{option}: cannot write into {parent} ({err.strerror or err})"
            ) from None
        self.complete: bool | None = None

    def __enter__(self) -> Path:
        return self.work

    def __exit__(self, kind, value, tb) -> bool:
        if kind is None:
            self.finish(True)
        elif is_interrupt(value):
            self.finish(False, interrupt_reason())
        else:
            self.finish(False, str(value) or kind.__name__)
        return False

    def finish(self, complete: bool, reason: str | None = None, **extra) -> Path:
        """Mark the results (in)complete and move them into place; return where they went.

        Complete results replace the target folder.  Incomplete ones do too,
        unless the target holds earlier results (an ``--overwrite`` run that
        failed): those are kept, and the new ones go beside them as
        ``NAME.incomplete``.
        """
        status = {"complete": bool(complete), "reason": reason, **extra}
        (self.work / STATUS_FILE).write_text(json.dumps(status, indent=2) + "\n")
        self.work.chmod(0o755)
        target = self.path
        if not complete and self.path.is_dir() and any(self.path.iterdir()):
            target = self.path.with_name(self.path.name + ".incomplete")
            if target.exists() and not (target / STATUS_FILE).is_file():
                target = Path(tempfile.mkdtemp(prefix=f"{target.name}-", dir=target.parent))
        # Between the two moves the target is gone: an interrupt waits for both.
        with interrupts_held():
            self._move_into(target)
        self.complete = bool(complete)
        self.written = target
        return target

    def _move_into(self, target: Path) -> None:
        old = None
        try:
            if target.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=self.work.parent))
                os.replace(target, old / "previous")
            os.replace(self.work, target)
        except OSError as err:
            kept = ""
            if old is not None and (old / "previous").exists():
                try:
                    os.replace(old / "previous", target)  # put the earlier results back
                    shutil.rmtree(old, ignore_errors=True)
                except OSError:
                    kept = f", the earlier ones in {old / 'previous'}"
            elif old is not None:
                shutil.rmtree(old, ignore_errors=True)
            raise OutputError(
                f"{self.option}: cannot move the results into {target} "
                f"({err.strerror or err}); they are in {self.work}{kept}"
            ) from None
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
