"""A private, persistent cache of compiled CasADi functions.

CasADi generates C for a function; the system C compiler turns it into a
shared object that is loaded into this process, so whoever can write that
object can run code here.  The cache therefore lives in a folder of the user's
own (``$VISCTRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/visctrl/jit``, else
``~/.cache/visctrl/jit``), created ``0700`` and refused unless it is a real
folder owned by the user and writable by no one else.  Each object is named by
a hash of its C source, the compiler and its flags, so a second process loads
it in milliseconds; it is written under a temporary name in the same folder
and renamed into place, so that a reader never sees half a file.  The compiler
runs without a shell, its arguments a list, so no character of a path is
interpreted.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from .safedir import unsafe_ancestor

__all__ = [
    "CacheError",
    "cache_dir",
    "cache_path",
    "clear_cache",
    "compiled_function",
    "compiled_or_virtual",
    "compiler",
]

#: Flags of every compiled object.
FLAGS = ("-O2", "-shared", "-fPIC")

#: Temporary files older than this (s) are left over from a killed process.
_STALE_S = 3600.0


class CacheError(RuntimeError):
    """The JIT cache folder is not safe to use (the message says why and where)."""


def compiler() -> str | None:
    """The system C compiler (``$CC``, else ``gcc``, else ``cc``), or ``None``."""
    for name in (os.environ.get("CC"), "gcc", "cc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def cache_path() -> Path:
    """Where the cache folder is (``VISCTRL_CACHE_DIR``, or under the user's cache), unchecked.

    :func:`cache_dir` checks it (and makes it); this only says where it is.

    Examples
    --------
    >>> import os
    >>> before = os.environ.get("VISCTRL_CACHE_DIR")
    >>> os.environ["VISCTRL_CACHE_DIR"] = "/nonexistent/visctrl-cache"
    >>> str(cache_path()), os.path.exists("/nonexistent")
    ('/nonexistent/visctrl-cache', False)
    >>> if before is None:
    ...     del os.environ["VISCTRL_CACHE_DIR"]
    ... else:
    ...     os.environ["VISCTRL_CACHE_DIR"] = before
    """
    env = os.environ.get("VISCTRL_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "visctrl" / "jit"


def cache_dir(create: bool = True) -> Path:
    """The cache folder, checked to be private to this user.

    Raises
    ------
    CacheError
        If it is not a folder, is a symbolic link, belongs to another user, or
        is writable by group or others.
    """
    path = cache_path()
    if create and not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        try:
            path.mkdir(mode=0o700)
        except FileExistsError:
            pass
    _check_private(path)
    return path


def _check_ancestors(path: Path) -> None:
    # Whoever can rename entries in a parent folder can swap the cache folder
    # for one of theirs (the rule result folders follow too).
    found = unsafe_ancestor(path)
    if found is not None:
        parent, why = found
        raise CacheError(
            f"JIT cache {path}: its parent {parent} {why}; refusing it "
            f"(set VISCTRL_CACHE_DIR to a folder of yours)"
        )


def _check_private(path: Path) -> None:
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        raise CacheError(f"JIT cache {path}: does not exist") from None
    _check_ancestors(path)
    if stat.S_ISLNK(st.st_mode) or not stat.S_ISDIR(st.st_mode):
        raise CacheError(f"JIT cache {path}: not a folder (or a symbolic link); refusing it")
    if st.st_uid != os.getuid():
        raise CacheError(
            f"JIT cache {path}: owned by uid {st.st_uid}, not by you ({os.getuid()}); "
            f"refusing to load code from it (set VISCTRL_CACHE_DIR to a folder of yours)"
        )
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(
            f"JIT cache {path}: writable by group or others (mode {stat.S_IMODE(st.st_mode):o}); "
            f"refusing to load code from it (chmod 700 it, or set VISCTRL_CACHE_DIR)"
        )


def _check_object(path: Path) -> None:
    st = os.lstat(path)
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
        raise CacheError(f"JIT cache {path}: not a regular file of yours; refusing to load it")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(f"JIT cache {path}: writable by group or others; refusing to load it")


def clear_cache() -> int:
    """Remove every compiled object and temporary file; return how many files went."""
    path = cache_dir(create=False) if _exists() else None
    if path is None:
        return 0
    count = 0
    for entry in path.iterdir():
        if entry.is_file() and (entry.suffix in (".so", ".c") or entry.name.startswith("tmp")):
            entry.unlink()
            count += 1
    return count


def _exists() -> bool:
    try:
        cache_dir(create=False)
    except CacheError as err:
        if "does not exist" in str(err):
            return False
        raise
    return True


def _remove_stale(path: Path) -> None:
    now = time.time()
    for entry in path.glob("tmp*"):
        try:
            if now - entry.lstat().st_mtime > _STALE_S:
                entry.unlink()
        except OSError:  # pragma: no cover - raced by another process
            pass


def compiled_function(
    fn: ca.Function,
    *,
    extra: tuple[ca.Function, ...] = (),
    flags: tuple[str, ...] = FLAGS,
    load: tuple[str, ...] = (),
) -> ca.Function | tuple[ca.Function, ...]:
    """``fn`` compiled through the system C compiler, from the cache if it is there.

    ``extra`` functions go into the same object: ``jac_NAME`` there is the
    Jacobian CasADi's ``external`` uses for ``NAME``.  ``flags`` replace the
    optimisation flag(s) of :data:`FLAGS` (``-shared -fPIC`` are kept).  With
    ``load`` (names of ``extra`` functions) the result is a tuple: ``fn``'s
    external, then theirs, from the same object.

    Raises
    ------
    CacheError
        If the cache folder is not private.
    RuntimeError
        If there is no compiler or it fails (the caller may fall back to
        CasADi's virtual machine); ``KeyboardInterrupt`` is never caught.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found")
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    for other in extra:
        gen.add(other)
    source = gen.dump()
    flags = tuple(dict.fromkeys([*flags, "-shared", "-fPIC"]))
    machine = [sys.platform, platform.machine(), os.path.basename(cc), *flags, ca.__version__]
    key = hashlib.sha256("\0".join([source, *machine]).encode()).hexdigest()[:32]
    folder = cache_dir()
    target = folder / f"{fn.name()}-{key}.so"
    if not target.exists():
        _remove_stale(folder)
        _build(cc, source, folder, target, flags)
    _check_object(target)

    def loaded():
        got = tuple(ca.external(name, str(target)) for name in (fn.name(), *load))
        return got if load else got[0]

    try:
        return loaded()
    except RuntimeError:
        # A damaged object (a half-copied cache, say): build it once more.
        _build(cc, source, folder, target, flags)
        _check_object(target)
        return loaded()


def compiled_or_virtual(
    fn: ca.Function, *, stacklevel: int = 2, **kwargs
) -> tuple[ca.Function, bool]:
    """:func:`compiled_function`, or ``fn`` itself with a warning if the compiler fails.

    Returns the function and whether it is compiled.  An unsafe cache folder
    and an interrupt are not failures of the compiler, and go up.
    """
    try:
        return compiled_function(fn, **kwargs), True
    except CacheError:
        raise
    except (RuntimeError, OSError) as err:
        warnings.warn(
            f"JIT compilation failed ({str(err).splitlines()[0][:80]}); "
            f"using CasADi's virtual machine",
            RuntimeWarning,
            stacklevel=stacklevel + 1,
        )
        return fn, False


def _build(cc: str, source: str, folder: Path, target: Path, flags=FLAGS) -> None:
    fd, src = tempfile.mkstemp(prefix="tmp-", suffix=".c", dir=folder)
    obj = src[:-2] + ".so"
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        proc = subprocess.run(
            [cc, *flags, src, "-o", obj, "-lm"],
            stdin=subprocess.DEVNULL,
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["no message"])[0][:120]
            raise RuntimeError(f"the C compiler failed ({first})")
        os.chmod(obj, 0o700)
        os.replace(obj, target)
    finally:
        for leftover in (src, obj):
            try:
                os.unlink(leftover)
            except FileNotFoundError:
                pass
