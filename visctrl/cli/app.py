"""The ``visctrl`` command line: ``reproduce``, ``simulate``, ``compare``, ``sweep``,
``noise``, ``tune``, ``cache``.

Arguments are parsed before the simulation stack (python-control, SciPy,
matplotlib) is imported, so ``--help``, ``--version`` and usage errors answer
at once: each command's module (:mod:`visctrl.cli.simulate`, ...) adds its
parser here and imports that stack only when it runs.  Exit codes: 0 all good,
1 a handled error (a bad scenario, a run that failed, an unusable output
folder, or results that went beside ``--out`` because a folder appeared there
during the run), 2 usage (an option argparse refuses, or a value of one that
the command refuses: a :class:`visctrl.UsageError`), 3 some runs of a sweep or
a comparison failed, 4 an internal error (a bug: please report it), 130
interrupted (Ctrl-C), 143 terminated (``SIGTERM``, as ``timeout`` and job
schedulers send it), 129 hung up (``SIGHUP``, a closed terminal); each of these
three stops the command within a second and keeps what was done, marked
incomplete (:mod:`visctrl.interrupts`).  No traceback is printed unless
``VISCTRL_DEBUG`` is set.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import time
import warnings

from .. import __version__, interrupts
from ..errors import UsageError, VisctrlError
from ..registry.plugins import load_plugin
from . import cache, compare, noise, reproduce, simulate, sweep, tune
from .exits import (
    _EPILOG,
    EXIT_BUG,
    EXIT_ERROR,
    EXIT_HUNG_UP,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_PARTIAL,
    EXIT_TERMINATED,
    EXIT_USAGE,
)
from .options import _join_ranges

#: ``main`` and the exit statuses it returns (defined in :mod:`visctrl.cli.exits`,
#: which the commands share).
__all__ = [
    "main",
    "EXIT_OK",
    "EXIT_ERROR",
    "EXIT_USAGE",
    "EXIT_PARTIAL",
    "EXIT_BUG",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "EXIT_HUNG_UP",
]


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="visctrl",
        description=(
            "Uncalibrated fixed-camera visual servoing of planar arms: an exact algebraic "
            "identifier of the camera's xi = alpha exp(j theta) driving an image-space PI law."
        ),
        epilog=_EPILOG,
    )
    p.add_argument("--version", action="version", version=f"visctrl {__version__}")
    p.add_argument(
        "--plugin",
        action="append",
        default=[],
        metavar="MODULE",
        help="import the module MODULE (a dotted name on the Python path) before the "
        "command, for the laws and estimators it registers; repeatable",
    )
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    # In the order ``--help`` lists them.
    for command in (reproduce, simulate, sweep, compare, noise, tune, cache):
        command.add_parser(sub)
    return p


def _command_parser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices[name]


_COMMANDS = {
    "reproduce": reproduce._reproduce,
    "simulate": simulate._simulate,
    "sweep": sweep._sweep,
    "compare": compare._compare,
    "noise": noise._noise,
    "tune": tune._tune,
    "cache": cache._cache,
}


@contextlib.contextmanager
def _one_line_warnings():
    # Warnings on the way (a JIT fallback, say) as one line each; the
    # process's own warning settings are restored on the way out.
    with warnings.catch_warnings():

        def show(message, category, filename, lineno, file=None, line=None):
            print(f"visctrl: warning: {message}", file=sys.stderr)

        warnings.showwarning = show
        yield


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``visctrl`` command; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        The command line after the program's name (``["simulate",
        "s.toml", "--out", "out"]``); ``sys.argv[1:]`` by default.

    Returns
    -------
    int
        0 all good, 1 an error (one line on standard error), 2 a usage
        error, 3 some runs failed (sweep, compare), 4 an internal error,
        130, 143 or 129 stopped by ``SIGINT``, ``SIGTERM`` or ``SIGHUP``
        (``visctrl.cli.exits``).

    Examples
    --------
    >>> main(["--version"])  # doctest: +ELLIPSIS
    visctrl ...
    0
    """
    start = time.perf_counter()
    try:
        argv = _join_ranges(list(sys.argv[1:] if argv is None else argv))
        try:
            parser = _parser()
            args, extra = parser.parse_known_args(argv)
            if extra:  # told with the usage of what it was given to
                before = argv.index(args.command) if args.command in argv else len(argv)
                given_to = parser if argv.index(extra[0]) < before else None
                given_to = given_to or _command_parser(parser, args.command)
                given_to.error(f"unrecognized arguments: {' '.join(extra)}")
        except SystemExit as exit_:  # --help, --version, usage errors
            return int(exit_.code or 0)
        if not _load_plugins(args.plugin):
            return EXIT_USAGE
        with _one_line_warnings(), interrupts.stop_signals():
            return _dispatch(args, start)
    except KeyboardInterrupt:  # before or after a command's own handling
        return _interrupted()


def _load_plugins(modules: list[str]) -> bool:
    """Import each ``--plugin`` module; a failure is one line naming ``--plugin``."""
    try:
        for module in modules:
            load_plugin(module)
    except UsageError as err:
        print(f"visctrl: error: {_printable(str(err))}", file=sys.stderr)
        return False
    return True


def _dispatch(args, start: float) -> int:
    from ..interrupts import is_interrupt, watching

    try:
        # An interrupt in the first second lands in these imports (NumPy's
        # may turn it into an ImportError): it is an interrupt all the same.
        # The blocks and the compile cache are what every command loads.
        import numpy as np

        from ..backends import jit  # noqa: F401
        from ..blocks import block  # noqa: F401
    except BaseException as err:
        if is_interrupt(err) or interrupts.received() is not None:
            return _interrupted()
        raise

    try:
        # A run that overflows is reported by its SimulationError; NumPy's own
        # floating-point warnings on the way there would only add noise.
        with np.errstate(all="ignore"), watching():
            code = _COMMANDS[args.command](args, start)
        folder = getattr(args, "folder", None)
        if code == EXIT_OK and folder is not None and folder.written != folder.path:
            # A folder appeared at --out during the run: the results went
            # beside it (a warning said where), which is no clean success.
            return EXIT_ERROR
        return code
    except (VisctrlError, OSError) as err:
        print(f"visctrl: error: {_printable(str(err))}", file=sys.stderr)
        # A bad option's value is a usage error, as argparse's own are.
        return EXIT_USAGE if isinstance(err, UsageError) else EXIT_ERROR
    except KeyboardInterrupt:
        return _interrupted(getattr(args, "folder", None))
    except Exception as err:
        if is_interrupt(err):
            # An interrupt inside a call into CasADi's bindings comes out wrapped.
            return _interrupted(getattr(args, "folder", None))
        if os.environ.get("VISCTRL_DEBUG"):
            raise
        where = _outside_frame(err)
        if where is not None:
            # Raised in code of the user's (a --plugin's law or estimator, say), not visctrl's.
            print(
                f"visctrl: error: {type(err).__name__}: {err} (raised at {where}, outside "
                f"visctrl: a plugin's code?); set VISCTRL_DEBUG=1 for the traceback",
                file=sys.stderr,
            )
            return EXIT_ERROR
        print(
            f"visctrl: internal error ({type(err).__name__}: {err}); "
            f"set VISCTRL_DEBUG=1 for the traceback, and please report it",
            file=sys.stderr,
        )
        return EXIT_BUG


def _outside_frame(err: BaseException) -> str | None:
    """``FILE:LINE`` of the frame that raised ``err``, where it is not visctrl's or a library's.

    A frame in the package, the standard library or an installed package
    (``site-packages``) is none: only code of the user's own is named.
    """
    import traceback
    from pathlib import Path

    frames = traceback.extract_tb(err.__traceback__)
    if not frames:
        return None
    last = frames[-1]
    path = Path(last.filename).resolve()
    package = Path(__file__).resolve().parents[1]
    stdlib = Path(os.__file__).resolve().parent
    if path.is_relative_to(package) or path.is_relative_to(stdlib) or "site-packages" in path.parts:
        return None
    if last.filename.startswith("<"):  # exec'd or frozen code
        return None
    return f"{last.filename}:{last.lineno}"


def _printable(text: str, limit: int = 800) -> str:
    """``text`` for a terminal: control characters escaped (keys can hold any), cut short."""
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


#: The exit status of a command stopped by each signal.
_EXIT_BY_SIGNAL = {signal.SIGINT: EXIT_INTERRUPTED, signal.SIGTERM: EXIT_TERMINATED}
if hasattr(signal, "SIGHUP"):
    _EXIT_BY_SIGNAL[signal.SIGHUP] = EXIT_HUNG_UP


def _interrupted(folder=None) -> int:
    said = f"visctrl: {interrupts.interrupt_reason()}"
    if folder is not None and folder.written is not None and not folder.complete:
        # Where what was finished went: the folder, or beside it.
        said += f"; what was finished is in {folder.written}, marked incomplete (status.json)"
    with contextlib.suppress(OSError):  # a hung-up terminal takes no more lines
        print(said, file=sys.stderr)
    return _EXIT_BY_SIGNAL.get(interrupts.received(), EXIT_INTERRUPTED)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
