"""Folders that others cannot turn against their user, and files written only inside them.

Whoever can rename entries in a folder can swap what lies below it for a link
to a place of their choosing.  So a folder is trusted as a place to write
(or, for the compile cache, to load code from) only if every folder above it
belongs to the user or to root and is writable by no one else, unless it is
sticky as ``/tmp`` is (:func:`unsafe_folder`).

A :class:`Folder` is opened once, each folder on the way opened without
following a link and checked as it is opened, and every file and subfolder is
then made relative to the open folder: created new (``O_CREAT|O_EXCL``)
without following a link, its mode changed on the open descriptor.  What is
written is counted and hashed as it goes, so the folder can list what it
wrote (:meth:`Folder.written`), which is how a result folder later tells its
own files from its user's.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import hashlib
import io
import os
import secrets
import stat
import sys
import weakref
from pathlib import Path

from .errors import OutputError

__all__ = [
    "Folder",
    "OutputError",
    "as_folder",
    "file_in",
    "open_dir",
    "resolved",
    "UnsafePath",
    "rename_noreplace",
    "unsafe_ancestor",
    "unsafe_folder",
]

_O = {name: getattr(os, name, 0) for name in ("O_DIRECTORY", "O_NOFOLLOW", "O_CLOEXEC")}
#: A folder opened to work in, never through a link.
DIR_FLAGS = os.O_RDONLY | _O["O_DIRECTORY"] | _O["O_NOFOLLOW"] | _O["O_CLOEXEC"]
#: A file made new, never through a link.
NEW_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_EXCL | _O["O_NOFOLLOW"] | _O["O_CLOEXEC"]
#: A file read, never through a link, and without waiting on a FIFO.
READ_FLAGS = os.O_RDONLY | _O["O_NOFOLLOW"] | _O["O_CLOEXEC"] | getattr(os, "O_NONBLOCK", 0)


def unsafe_folder(st: os.stat_result) -> str | None:
    """Why others could swap the entries of a folder with this status, or ``None``.

    It must belong to root or to this user and be writable by no one else,
    unless it is sticky (then only an entry's owner may rename it).

    Parameters
    ----------
    st : os.stat_result
        The folder's status (``os.stat``, ``os.fstat``).

    Examples
    --------
    >>> import os
    >>> unsafe_folder(os.stat("/")) is None
    True
    """
    if st.st_uid not in (0, os.getuid()):
        return f"belongs to uid {st.st_uid}, not to you or root"
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH) and not st.st_mode & stat.S_ISVTX:
        return f"is writable by others and not sticky (mode {stat.S_IMODE(st.st_mode):o})"
    return None


#: Links followed on the way to one path at most, as the system's own limit.
_MAX_LINKS = 40


class UnsafePath(OSError):
    """A path that others could redirect: ``where`` and ``why`` say how.

    Parameters
    ----------
    where : pathlib.Path
        The place.
    why : str
        What others could do there.
    """

    def __init__(self, where: Path, why: str):
        super().__init__(f"{where} {why}")
        self.where, self.why = where, why


def resolved(path: str | os.PathLike) -> Path:
    """``path`` made absolute with its links followed, as the system would follow them.

    A link is followed only if it belongs to this user or to root: one that
    another user made (in a sticky folder such as ``/tmp``, where anyone may
    add an entry) could send what is written to a place of theirs choosing.
    The system refuses such links only where ``fs.protected_symlinks`` is on.
    A part that does not exist yet ends the resolution (it is made later).

    Parameters
    ----------
    path : str or os.PathLike
        The path.

    Raises
    ------
    UnsafePath
        For a link of another user's, or too many links on the way.

    Examples
    --------
    >>> str(resolved("/"))
    '/'
    """
    done = Path("/")
    todo = list(reversed(Path(os.getcwd(), path).parts[1:]))
    links = 0
    while todo:
        name = todo.pop()
        if name == "..":
            done = done.parent
            continue
        here = done / name
        try:
            st = os.lstat(here)
        except (FileNotFoundError, NotADirectoryError):
            return Path(here, *reversed(todo))
        if not stat.S_ISLNK(st.st_mode):
            done = here
            continue
        if st.st_uid not in (0, os.getuid()):
            raise UnsafePath(here, f"is a link of uid {st.st_uid}'s, not yours or root's")
        links += 1
        if links > _MAX_LINKS:
            raise UnsafePath(here, f"leads through more than {_MAX_LINKS} links")
        target = Path(os.readlink(here))
        if target.is_absolute():
            done = Path("/")
        todo.extend(reversed(target.parts[1:] if target.is_absolute() else target.parts))
    return done


def unsafe_ancestor(path: str | os.PathLike) -> tuple[Path, str] | None:
    """The first folder above ``path`` that others could change, and why; ``None`` if none.

    The folders are those that ``path`` leads through (:func:`resolved`); a
    link of another user's on the way is such a place too.

    Parameters
    ----------
    path : str or os.PathLike
        The path.

    Examples
    --------
    >>> unsafe_ancestor("/")  # nothing above it
    """
    try:
        real = resolved(path)
    except UnsafePath as err:
        return err.where, err.why
    for parent in real.parents:
        try:
            why = unsafe_folder(os.stat(parent))
        except FileNotFoundError:  # made later, by whoever asked for it, below a checked one
            continue
        if why is not None:
            return parent, why
    return None


def open_dir(
    path: str | os.PathLike, *, label: str, create: bool = False, check_last: bool = False
) -> int:
    """An open descriptor of the folder ``path``, reached without following a link.

    The path is resolved (:func:`resolved`: a link of the user's or root's on
    the way is taken, another user's refused), then each folder on it is
    opened from the one above (``O_NOFOLLOW``), so that what is checked is
    what is used: every folder above ``path`` (and ``path`` itself with
    ``check_last``) must pass :func:`unsafe_folder`.  With ``create``, missing
    folders are made.

    Parameters
    ----------
    path : str or os.PathLike
        The folder.
    label : str
        What the folder is for the user (an option's name), for the messages.
    create : bool
        Make missing folders (0700).
    check_last : bool
        Check ``path`` itself too, not only the folders above it.

    Raises
    ------
    OutputError
        Naming ``label``: a folder on the way others could change, or one that
        cannot be opened or made (the system's reason).

    Examples
    --------
    >>> import os
    >>> fd = open_dir("/", label="out")
    >>> os.path.samestat(os.fstat(fd), os.stat("/"))
    True
    >>> os.close(fd)
    """
    shown = Path(path)
    try:
        parts = resolved(path).parts
        fd = os.open(parts[0], DIR_FLAGS)
    except UnsafePath as err:
        raise OutputError(
            f"{label}: {err.where} {err.why}, so others could send what is written elsewhere; "
            f"refusing it (give the folder itself)"
        ) from None
    except OSError as err:
        raise OutputError(f"{label}: cannot write into {shown} ({err.strerror or err})") from None
    try:
        for i, name in enumerate(parts[1:], start=1):
            _refuse_unsafe(fd, Path(*parts[:i]), label)
            try:
                below = os.open(name, DIR_FLAGS, dir_fd=fd)
            except FileNotFoundError:
                if not create:
                    raise
                with contextlib.suppress(FileExistsError):
                    os.mkdir(name, dir_fd=fd)
                below = os.open(name, DIR_FLAGS, dir_fd=fd)
            os.close(fd)
            fd = below
        if check_last:
            _refuse_unsafe(fd, Path(*parts), label)
    except OSError as err:
        os.close(fd)
        if isinstance(err, OutputError):
            raise
        raise OutputError(f"{label}: cannot write into {shown} ({err.strerror or err})") from None
    except BaseException:
        os.close(fd)
        raise
    return fd


def _refuse_unsafe(fd: int, where: Path, label: str) -> None:
    why = unsafe_folder(os.fstat(fd))
    if why is not None:
        raise OutputError(
            f"{label}: {where} {why}, so others could swap what is written below it; "
            f"refusing it (choose a folder of yours)"
        )


def _load_renameat2():
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (OSError, AttributeError):  # an old C library
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    return fn


_RENAMEAT2 = _load_renameat2()
_RENAME_NOREPLACE = 1


def rename_noreplace(src: str, dst: str, dir_fd: int) -> None:
    """Rename the folder ``src`` to ``dst``, both in the open folder ``dir_fd``, replacing nothing.

    Linux's ``renameat2(RENAME_NOREPLACE)``; elsewhere (or on a file system
    without it) ``dst`` is made as an empty folder first, which fails if
    anything is there, and renamed over: a rename replaces neither a file nor
    a folder that holds one.

    Parameters
    ----------
    src, dst : str
        The folder's name and its new name.
    dir_fd : int
        The open folder both are in.

    Raises
    ------
    FileExistsError
        If ``dst`` exists (or appears meanwhile).
    OSError
        As the rename fails otherwise.

    Examples
    --------
    >>> import os, tempfile
    >>> fd = os.open(tempfile.mkdtemp(), os.O_RDONLY)
    >>> os.mkdir("a", dir_fd=fd); os.mkdir("b", dir_fd=fd)
    >>> try:
    ...     rename_noreplace("a", "b", fd)
    ... except FileExistsError:
    ...     print("b is kept")
    b is kept
    >>> rename_noreplace("a", "c", fd); sorted(os.listdir(fd))
    ['b', 'c']
    >>> os.close(fd)
    """
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(dir_fd, os.fsencode(src), dir_fd, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP):
            raise OSError(code, os.strerror(code), dst)
    os.mkdir(dst, 0o700, dir_fd=dir_fd)
    try:
        os.rename(src, dst, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
    except BaseException:
        with contextlib.suppress(OSError):
            os.rmdir(dst, dir_fd=dir_fd)
        raise


def _check_name(name: str) -> str:
    if not isinstance(name, str) or name in ("", ".", "..") or "/" in name or "\0" in name:
        raise ValueError(f"name: expected a file name without '/', got {name!r}")
    return name


class _File(io.FileIO):
    """A file made in a :class:`Folder`: counts and hashes what reaches it, names it on failure."""

    def __init__(self, fd: int, where: str):
        super().__init__(fd, "wb", closefd=True)
        self.where = where
        self.size = 0
        self.sha256 = hashlib.sha256()

    def write(self, data) -> int:
        try:
            n = os.write(self.fileno(), data)
        except OSError as err:
            raise OutputError(f"{self.where} ({err.strerror or err})") from None
        self.sha256.update(memoryview(data).cast("B")[:n])
        self.size += n
        return n


class Folder:
    """A folder open for writing, into which nothing is written through a link.

    Files and subfolders are made relative to the open folder, new
    (``O_CREAT|O_EXCL|O_NOFOLLOW``).  A name that exists already is replaced
    whole when its file is closed: written under a temporary name and renamed
    over it (which replaces a link rather than following it), as is a new
    name with ``atomic=True``.

    Parameters
    ----------
    path : path
        The folder, made with its parents if missing.  Every folder above it
        must belong to you or to root and be writable by no one else unless
        it is sticky.
    label : str
        How the folder was given, for messages (``--out``).

    Raises
    ------
    OutputError
        If the folder cannot be opened or made, or a folder above it is
        refused.

    Examples
    --------
    >>> import tempfile
    >>> out = Folder(tempfile.mkdtemp())
    >>> with out.open("a.csv", newline="") as fh:
    ...     _ = fh.write("x\\n1\\n")
    >>> _ = out.sub("case").write_text("b.txt", "two")
    >>> sorted(out.written()), out.written()["a.csv"]["size"]
    (['a.csv', 'case/b.txt'], 4)
    >>> out.close()
    """

    def __init__(self, path: str | os.PathLike, *, label: str = "out"):
        fd = open_dir(path, label=label, create=True)
        self._setup(fd, Path(path), Path(path), label, {}, "")

    @classmethod
    def _opened(cls, fd: int, path: Path, shown: Path, label: str, files: dict, prefix: str):
        """A folder already open at ``fd`` (which it now owns)."""
        folder = cls.__new__(cls)
        folder._setup(fd, path, shown, label, files, prefix)
        return folder

    def _setup(self, fd, path, shown, label, files, prefix) -> None:
        self._fd = fd
        #: Where the folder is now.
        self.path = path
        #: Where it is meant to be, for messages (a staging folder's target).
        self.shown = shown
        self.label = label
        self._files = files  # shared with its subfolders: relative name -> _File
        self._prefix = prefix
        self._close = weakref.finalize(self, os.close, fd)

    def fileno(self) -> int:
        """The open folder's descriptor."""
        if not self._close.alive:
            raise ValueError(f"{self.label}: {self.path} is closed")
        return self._fd

    def close(self) -> None:
        """Close the folder (its files stay as written)."""
        self._close()

    def __enter__(self) -> Folder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Folder({str(self.path)!r})"

    def _where(self, name: str) -> str:
        return f"{self.label}: cannot write {self.shown / name}"

    @contextlib.contextmanager
    def open(self, name: str, mode: str = "w", *, newline: str | None = None, atomic=False):
        """``with folder.open(name) as fh``: a new file ``name``, text (UTF-8) or ``"wb"``.

        A failure while it is written keeps what reached it, except a file
        that replaces another (or ``atomic``): that one is dropped and the
        earlier file kept.

        Parameters
        ----------
        name : str
            The file's name (no folder in it).
        mode : {'w', 'wb'}
            Text (UTF-8) or bytes.
        newline : str, optional
            As for :func:`open` in text mode.
        atomic : bool
            Write to a temporary file renamed into place at the end, even for a new file.
        """
        _check_name(name)
        if mode not in ("w", "wb"):
            raise ValueError(f"mode: expected 'w' or 'wb', got {mode!r}")
        dir_fd = self.fileno()
        try:
            os.stat(name, dir_fd=dir_fd, follow_symlinks=False)
            replace = True
        except FileNotFoundError:
            replace = atomic
        except OSError as err:
            raise OutputError(f"{self._where(name)} ({err.strerror or err})") from None
        temp = f".{name[:64]}.{secrets.token_hex(4)}.tmp" if replace else name
        try:
            fd = os.open(temp, NEW_FLAGS, 0o666, dir_fd=dir_fd)
        except OSError as err:
            raise OutputError(f"{self._where(name)} ({err.strerror or err})") from None
        raw = _File(fd, self._where(name))
        fh = io.BufferedWriter(raw)
        if mode == "w":
            fh = io.TextIOWrapper(fh, encoding="utf-8", newline=newline)
        rel = self._prefix + name
        if not replace:
            self._files[rel] = raw
        try:
            yield fh
            fh.close()
        except BaseException:
            with contextlib.suppress(OSError):
                fh.close()
            if replace:
                with contextlib.suppress(OSError):
                    os.unlink(temp, dir_fd=dir_fd)
            raise
        if replace:
            try:
                os.replace(temp, name, src_dir_fd=dir_fd, dst_dir_fd=dir_fd)
            except OSError as err:
                with contextlib.suppress(OSError):
                    os.unlink(temp, dir_fd=dir_fd)
                raise OutputError(f"{self._where(name)} ({err.strerror or err})") from None
            self._files[rel] = raw

    def write_text(self, name: str, text: str, *, atomic: bool = False) -> Path:
        """Write ``text`` (UTF-8) to the file ``name``; return its path.

        Parameters
        ----------
        name : str
            The file's name (no folder in it).
        text : str
            What to write.
        atomic : bool
            As for :meth:`open`.
        """
        with self.open(name, atomic=atomic) as fh:
            fh.write(text)
        return self.path / name

    def sub(self, name: str) -> Folder:
        """The subfolder ``name``, made if missing (never through a link).

        Parameters
        ----------
        name : str
            The subfolder's name (no folder in it).
        """
        _check_name(name)
        dir_fd = self.fileno()
        try:
            with contextlib.suppress(FileExistsError):
                os.mkdir(name, dir_fd=dir_fd)
            fd = os.open(name, DIR_FLAGS, dir_fd=dir_fd)
        except OSError as err:
            raise OutputError(f"{self._where(name)} ({err.strerror or err})") from None
        return Folder._opened(
            fd,
            self.path / name,
            self.shown / name,
            self.label,
            self._files,
            f"{self._prefix}{name}/",
        )

    def written(self) -> dict[str, dict]:
        """What was written through this folder and its subfolders, by relative name.

        Each entry is ``{"size": bytes, "sha256": hex digest}`` of what
        reached the file.
        """
        return {
            rel: {"size": raw.size, "sha256": raw.sha256.hexdigest()}
            for rel, raw in sorted(self._files.items())
        }


def as_folder(out: str | os.PathLike | Folder, *, label: str = "out") -> Folder:
    """``out`` itself if it is a :class:`Folder`, else the folder at that path, opened.

    Parameters
    ----------
    out : str, os.PathLike or Folder
        The folder.
    label : str
        What the folder is for the user (an option's name), for the messages.
    """
    return out if isinstance(out, Folder) else Folder(out, label=label)


def file_in(target: str | os.PathLike | Folder, name: str) -> tuple[Folder, str]:
    """Where a file goes: ``name`` in a :class:`Folder`, or a path's own folder and name.

    Parameters
    ----------
    target : str, os.PathLike or Folder
        A file's path, or the folder to put ``name`` in.
    name : str
        The file's name in a folder.

    Examples
    --------
    >>> import tempfile
    >>> folder, name = file_in(f"{tempfile.mkdtemp()}/table.csv", "noise.csv")
    >>> name
    'table.csv'
    """
    if isinstance(target, Folder):
        return target, name
    path = Path(target)
    return as_folder(path.parent), path.name
