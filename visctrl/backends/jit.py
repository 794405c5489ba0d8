"""A private, persistent cache of compiled CasADi functions.

CasADi generates C for a function; the system C compiler turns it into a
shared object that is loaded into this process, so whoever can write that
object can run code here.  The cache therefore lives in a folder of the user's
own (``$VISCTRL_CACHE_DIR``, else ``$XDG_CACHE_HOME/visctrl/jit``, else
``~/.cache/visctrl/jit``), created ``0700`` and refused unless it is a real
folder owned by the user and writable by no one else.  Each object is named by
a hash of its C source, the compiler and its flags, so a second process loads
it in milliseconds, and by a hash of its own bytes, taken when it was built
and checked before it is loaded: an object cut short or changed since (a disk
that filled, a half-copied cache) would crash the process that maps it, so it
is removed and built again.  It is written under a temporary name in the same
folder and renamed into place, so that a reader never sees half a file.  The
compiler runs without a shell, its arguments a list, so no character of a path
is interpreted, in a process group of its own that is stopped whole after
:data:`COMPILE_TIMEOUT_S` or an interrupt.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

from ..errors import CacheError
from ..safedir import unsafe_ancestor

__all__ = [
    "COMPILE_TIMEOUT_S",
    "CacheError",
    "cache_dir",
    "cache_path",
    "clear_cache",
    "compiled_function",
    "compiled_or_virtual",
    "compiler",
]

#: Flags of every compiled object whose caller asks for none of its own.
FLAGS = ("-O2", "-shared", "-fPIC")

#: Flags every object is compiled with, whatever the optimisation asked for:
#: a shared object, and no multiply-adds fused that the code does not write,
#: so that the results do not depend on the optimisation level or on the
#: machine (a compiler may fuse them where the instruction set has them).
KEPT_FLAGS = ("-ffp-contract=off", "-shared", "-fPIC")

#: Flags that only make an object faster, left out for a compiler that refuses
#: them: the generated code's own helpers (``casadi_sq``, ``casadi_fmax``, ...)
#: are functions an object exports, which ``-fPIC`` alone calls through the
#: symbol table at every use, and this lets the compiler inline them.
FAST_FLAGS = ("-fno-semantic-interposition",)

#: The optimisation of the compiled loops' chunks: ``-O3`` against ``-O2``,
#: the same results bit for bit, is measured by ``benchmarks/bench_numba.py``.
#: Not ``-march=native``: an object so built runs only on processors like the
#: one that built it, while the cache, which machines may share (a home
#: folder on a network), keys an object by the platform and machine type
#: alone; and it changes results in the last digits.
LOOP_FLAGS = ("-O3",)

#: Put before a generated source with CasADi's ``thread`` map (the tuning's
#: rollouts over the cameras): CasADi's code starts a POSIX thread a share,
#: ignores a start that fails and then joins the handle it never got.  Here a
#: share whose thread cannot start (a process at its thread limit) runs in
#: the caller instead, and only the threads that started are joined.
THREAD_PRELUDE = """#include <pthread.h>
#define CASADI_THREAD_CREATE(t, f, a) \\
  do { if (pthread_create(&(t), NULL, f, a)) { (t) = pthread_self(); (void)f(a); } } while (0)
#define CASADI_THREAD_JOIN(t) \\
  do { if (!pthread_equal((t), pthread_self())) pthread_join((t), NULL); } while (0)
"""

#: Temporary files older than this (s) are left over from a killed process.
_STALE_S = 3600.0

#: Longest one compile may take (s); the compiler is then stopped, and the
#: caller falls back to CasADi's virtual machine.  The largest object of the
#: package (the tuning NLP) compiles in seconds.
COMPILE_TIMEOUT_S = 600.0

#: Hex digits of an object's own hash in its name.
_DIGEST_CHARS = 32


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
        if not os.path.isabs(env):
            # Else where code is loaded from would follow the current folder.
            raise CacheError(f"VISCTRL_CACHE_DIR: {env!r} is not an absolute path; give one")
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "visctrl" / "jit"


def cache_dir(create: bool = True) -> Path:
    """The cache folder, checked to be private to this user.

    Parameters
    ----------
    create : bool
        Make the folder (0700) if it is not there yet.

    Raises
    ------
    CacheError
        If it is not a folder, is a symbolic link, belongs to another user, or
        is writable by group or others.
    """
    path = cache_path()
    if create and not path.exists():
        _check_ancestors(path)  # before anything is made on the way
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


def _check_object(path: Path, st: os.stat_result) -> None:
    if not stat.S_ISREG(st.st_mode) or st.st_uid != os.getuid():
        raise CacheError(f"JIT cache {path}: not a regular file of yours; refusing to load it")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise CacheError(f"JIT cache {path}: writable by group or others; refusing to load it")


def _digest(path: Path) -> str:
    """The hash of the object at ``path``, read without following a link.

    ``O_NONBLOCK``: a FIFO put there does not hold the open; it is refused.
    """
    flags = os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC
    try:
        fd = os.open(path, flags)
    except OSError as err:  # ELOOP: a symbolic link
        raise CacheError(
            f"JIT cache {path}: not a regular file of yours ({err.strerror}); refusing to load it"
        ) from None
    with os.fdopen(fd, "rb") as fh:
        _check_object(path, os.fstat(fh.fileno()))
        return hashlib.file_digest(fh, "sha256").hexdigest()[:_DIGEST_CHARS]


def _cached(folder: Path, prefix: str) -> Path | None:
    """The object named ``prefix + DIGEST.so`` whose bytes hash to ``DIGEST``, if any.

    One that does not (cut short, changed) is removed, with a warning.
    """
    for entry in sorted(folder.iterdir()):
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(".so")):
            continue
        if _digest(entry) == name[len(prefix) : -len(".so")]:
            return entry
        warnings.warn(
            f"JIT cache {entry}: damaged (its bytes do not match the hash it was built "
            f"with); compiling it again",
            RuntimeWarning,
            stacklevel=3,
        )
        _unlink(entry)
    return None


def _unlink(path: Path | str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:  # raced by another process
        pass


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
    optimisation flag(s) of :data:`FLAGS` (:data:`KEPT_FLAGS` are kept, and
    :data:`FAST_FLAGS` added where the compiler takes them).  With
    ``load`` (names of ``extra`` functions) the result is a tuple: ``fn``'s
    external, then theirs, from the same object.

    An object in the cache whose bytes no longer match the hash it was built
    with is removed and built again, with a :class:`RuntimeWarning`.

    Parameters
    ----------
    fn : casadi.Function
        The function to compile.
    extra : tuple of casadi.Function
        More functions for the same object.
    flags : tuple of str
        The compiler's optimisation flags.
    load : tuple of str
        Names of ``extra`` functions to load from the object too.

    Raises
    ------
    CacheError
        If the cache folder is not private, or an object in it is not a
        regular file of the user's.
    RuntimeError
        If there is no compiler, it fails or runs past
        :data:`COMPILE_TIMEOUT_S` (the caller may fall back to CasADi's
        virtual machine); ``KeyboardInterrupt`` is never caught.
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler found")
    gen = ca.CodeGenerator(f"{fn.name()}.c", {"with_header": False})
    gen.add(fn)
    for other in extra:
        gen.add(other)
    source = gen.dump()
    if os.name == "posix" and "CASADI_THREAD_CREATE" in source:
        source = THREAD_PRELUDE + source
    flags = tuple(dict.fromkeys([*flags, *KEPT_FLAGS, *FAST_FLAGS]))
    machine = [sys.platform, platform.machine(), os.path.basename(cc), *flags, ca.__version__]
    key = hashlib.sha256("\0".join([source, *machine]).encode()).hexdigest()[:32]
    folder = cache_dir()
    prefix = f"{fn.name()}-{key}-"
    target = _cached(folder, prefix)
    if target is None:
        _remove_stale(folder)
        _unlink(folder / f"{fn.name()}-{key}.so")  # named before objects carried their hash
        target = _build(cc, source, folder, prefix, flags)
    got = tuple(ca.external(name, str(target)) for name in (fn.name(), *load))
    return got if load else got[0]


def compiled_or_virtual(
    fn: ca.Function, *, stacklevel: int = 2, **kwargs
) -> tuple[ca.Function, bool]:
    """:func:`compiled_function`, or ``fn`` itself with a warning if the compiler fails.

    Returns the function and whether it is compiled.  An unsafe cache folder
    and an interrupt are not failures of the compiler, and go up.

    Parameters
    ----------
    fn : casadi.Function
        The function to compile.
    stacklevel : int
        Where the warning points, counted from the caller.
    **kwargs
        The keywords of :func:`compiled_function` (``extra``, ``flags``, ``load``).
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


def _build(cc: str, source: str, folder: Path, prefix: str, flags=FLAGS) -> Path:
    """Compile ``source`` into ``folder`` as ``prefix + DIGEST.so``; return its path.

    ``DIGEST`` is the hash of the object's bytes.  The compiler writes the
    temporary source's name into the object, so a rebuilt object has a name of
    its own: a process that still has a damaged one loaded (the dynamic loader
    knows a library by its path) loads the new one.
    """
    fd, src = tempfile.mkstemp(prefix="tmp-", suffix=".c", dir=folder)
    obj = src[:-2] + ".so"
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        try:
            _run_compiler([cc, *flags, src, "-o", obj, "-lm"])
        except _Refused:
            fewer = [f for f in flags if f not in FAST_FLAGS]
            if len(fewer) == len(flags):
                raise
            _run_compiler([cc, *fewer, src, "-o", obj, "-lm"])  # a compiler without them
        os.chmod(obj, 0o700)
        target = folder / f"{prefix}{_digest(Path(obj))}.so"
        os.replace(obj, target)
        return target
    finally:
        for leftover in (src, obj):
            _unlink(leftover)


def _run_compiler(argv: list[str]) -> None:
    """Run the compiler, in a process group of its own that is killed whole if it must stop.

    Raises
    ------
    RuntimeError
        If it fails (its first line of error), or runs past :data:`COMPILE_TIMEOUT_S`.
    """
    proc = subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        process_group=0,
    )
    try:
        _, stderr = proc.communicate(timeout=COMPILE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        _kill(proc)
        raise RuntimeError(
            f"the C compiler ran past {COMPILE_TIMEOUT_S:g} s and was stopped "
            f"(visctrl.backends.COMPILE_TIMEOUT_S)"
        ) from None
    except BaseException:  # an interrupt: the compiler's whole group goes too
        _kill(proc)
        raise
    if proc.returncode != 0:
        first = (stderr.strip().splitlines() or ["no message"])[0][:120]
        raise _Refused(f"the C compiler failed ({first})")


class _Refused(RuntimeError):
    """The compiler ran and failed (not stopped for running too long)."""


def _kill(proc: subprocess.Popen) -> None:
    """Kill ``proc``'s process group (the compiler driver and its passes) and reap it."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:  # already gone
        pass
    for pipe in (proc.stdout, proc.stderr):
        if pipe is not None:
            pipe.close()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:  # pragma: no cover - SIGKILL is not refused
        pass
