"""Interrupts: Ctrl-C, ``SIGTERM`` and ``SIGHUP`` stop a run within a second, keeping its work.

A signal that stops the program raises :class:`KeyboardInterrupt` in the main
thread, wherever it is.  Where that is decides what becomes of it: CasADi's
bindings convert each argument of a call in Python, try the call's overloads in
turn, and take an exception raised while an argument converts for a type that
does not fit; the interrupt is then lost and the call goes on (or, once every
overload has failed so, becomes a ``NotImplementedError``).  So every such
signal is also *noted* here, and a noted interrupt stays pending until it has
left a :func:`watching` block, the way long work runs:

- :func:`check` raises it from any thread (a batch's worker threads stop too);
- while the main thread is inside a watched block, the signal is raised there
  again every :data:`REPEAT_S` seconds until it gets out;
- an exception that leaves a watched block while an interrupt is pending is
  that interrupt, and leaves as a ``KeyboardInterrupt`` from it; a block that
  ends normally with one pending raises it.

Code that catches an interrupt to keep what was done, and then works on
(writing what was kept), is outside the block it left: the interrupt is no
longer pending there, and only a new signal stops that work.

The command line stops so on ``SIGINT``, ``SIGTERM`` (as ``timeout`` and job
schedulers send it) and ``SIGHUP`` (a closed terminal); from Python, a watched
block notes whatever stops the program with ``KeyboardInterrupt`` (Ctrl-C).
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time

__all__ = [
    "REASONS",
    "REPEAT_S",
    "check",
    "deferred",
    "forget",
    "interrupt_handlers",
    "interrupt_reason",
    "interrupt_signals",
    "interrupts_held",
    "is_interrupt",
    "as_interrupt",
    "note",
    "pending",
    "raises_interrupt",
    "received",
    "stop_signals",
    "watching",
]

#: What a command stopped by each signal says it was, in ``status.json`` and on exit.
REASONS = {signal.SIGINT: "interrupted", signal.SIGTERM: "terminated"}
if hasattr(signal, "SIGHUP"):
    REASONS[signal.SIGHUP] = "hung up"

#: Seconds after which a pending interrupt that is still inside a watched block
#: is raised there again (it was lost on the way).
REPEAT_S = 0.5

_lock = threading.Lock()
_pending: int | None = None  # noted and not yet out of a watched block
_received: int | None = None  # the last one noted since :func:`forget`
_raised_at = 0.0  # when the pending one was last raised
_depth = 0  # watched blocks the main thread is in
_watchdog: threading.Thread | None = None


def note(signum: int) -> None:
    """Note that ``signum`` is stopping the program (a signal handler calls this).

    It only assigns: a second signal runs its handler inside the first one's,
    between any two of its steps, so a handler that took a lock (or started a
    thread, which waits on one) could wait for itself for ever.  The watchdog
    that raises it again is started with the watched block.

    Parameters
    ----------
    signum : int
        The signal's number.
    """
    global _pending, _received, _raised_at
    _raised_at = time.monotonic()
    _pending = _received = int(signum)


def pending() -> int | None:
    """The signal of an interrupt that has not yet left a watched block, or ``None``."""
    return _pending


def received() -> int | None:
    """The last interrupting signal noted since :func:`forget` (it may be dealt with)."""
    return _received


def forget() -> None:
    """Clear what was noted: a new command starts."""
    global _pending, _received
    with _lock:
        _pending = _received = None


def _acknowledge() -> None:
    global _pending
    with _lock:
        _pending = None


def check() -> None:
    """Raise :class:`KeyboardInterrupt` if an interrupt is pending; from any thread.

    Examples
    --------
    >>> check()  # nothing pending
    """
    if _pending is not None:
        raise KeyboardInterrupt(interrupt_reason())


def interrupt_reason() -> str:
    """``"interrupted"``, ``"terminated"`` or ``"hung up"``: what the last signal noted was.

    Examples
    --------
    >>> forget()
    >>> interrupt_reason()
    'interrupted'
    """
    return REASONS.get(_received, "interrupted")


def _repeat() -> None:
    # The watchdog, alive while the main thread is inside a watched block:
    # raises a pending interrupt again there until it gets out.
    global _watchdog
    while True:
        time.sleep(REPEAT_S / 5)
        with _lock:
            if _depth == 0:
                _watchdog = None
                return
            signum = _pending
            due = signum is not None and time.monotonic() - _raised_at >= REPEAT_S
        # Sent only to a handler in Python, never to a default action.
        if due and callable(signal.getsignal(signum)):
            _mark_raised()
            signal.pthread_kill(threading.main_thread().ident, signum)


def _start_watchdog() -> None:
    # From the main thread entering a watched block, never from a handler.
    global _watchdog
    with _lock:
        if _watchdog is None or not _watchdog.is_alive():
            _watchdog = threading.Thread(target=_repeat, name="visctrl-interrupts", daemon=True)
            _watchdog.start()


def _mark_raised() -> None:
    global _raised_at
    with _lock:
        _raised_at = time.monotonic()


def raises_interrupt(handler) -> bool:
    """Whether a signal handler stops the program with ``KeyboardInterrupt``.

    Python's own Ctrl-C handler does, and so does one marked
    ``raises_interrupt = True`` (the command line's).

    Parameters
    ----------
    handler : callable or int
        A signal handler, as ``signal.getsignal`` returns it.

    Examples
    --------
    >>> import signal
    >>> raises_interrupt(signal.default_int_handler), raises_interrupt(signal.SIG_IGN)
    (True, False)
    """
    return handler is signal.default_int_handler or getattr(handler, "raises_interrupt", False)


def interrupt_signals() -> list[int]:
    """The signals that stop this program with ``KeyboardInterrupt`` now.

    ``SIGINT`` unless it is ignored (a background job) or handled otherwise,
    and ``SIGTERM`` and ``SIGHUP`` under the command line.  Code that must
    note or hold back an interrupt replaces these handlers and only these; off
    the main thread there are none (handlers run there only).

    Examples
    --------
    >>> import signal
    >>> previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job
    >>> signal.SIGINT in interrupt_signals()
    False
    >>> _ = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> signal.SIGINT in interrupt_signals()
    True
    >>> _ = signal.signal(signal.SIGINT, previous)
    """
    if threading.current_thread() is not threading.main_thread():
        return []
    return [s for s in REASONS if raises_interrupt(signal.getsignal(s))]


@contextlib.contextmanager
def interrupt_handlers(handler):
    """Within the block, :func:`interrupt_signals` call ``handler(signum, frame, previous)``.

    ``previous`` is the handler it replaced (calling it raises the interrupt
    as it would have been raised); every one is put back at the end.

    Parameters
    ----------
    handler : callable
        ``handler(signum, frame, previous)``, called for each interrupt signal.

    Examples
    --------
    >>> import os, signal
    >>> previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> seen = []
    >>> with interrupt_handlers(lambda s, f, old: seen.append(old)):
    ...     os.kill(os.getpid(), signal.SIGINT)
    >>> seen == [signal.default_int_handler]
    True
    >>> _ = signal.signal(signal.SIGINT, previous)
    """
    previous = {}
    try:
        for s in interrupt_signals():
            # Known before the handler is in place, for a signal on the way.
            previous[s] = signal.getsignal(s)
            signal.signal(s, lambda signum, frame: handler(signum, frame, previous[signum]))
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)


def _marked(handler):
    # An interrupt to whatever looks, and one already noted.
    handler.raises_interrupt = handler.notes = True
    return handler


@contextlib.contextmanager
def interrupts_held():
    """Hold an interrupt back until the block ends; then it is raised as it would have been.

    For work that must not stop half done (a chunk of rows and its counts, a
    folder's two moves).

    Examples
    --------
    >>> import os, signal
    >>> previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> done = []
    >>> try:
    ...     with interrupts_held():
    ...         os.kill(os.getpid(), signal.SIGINT)
    ...         done.append("the rest of the block")
    ... except KeyboardInterrupt:
    ...     done.append("then the interrupt")
    >>> done
    ['the rest of the block', 'then the interrupt']
    >>> _ = signal.signal(signal.SIGINT, previous)
    """
    caught = []
    with interrupt_handlers(lambda s, frame, old: caught.append((s, frame, old))):
        yield
    if caught:
        s, frame, old = caught[0]
        old(s, frame)  # raises, as it would have


@contextlib.contextmanager
def deferred():
    """Hold an interrupt back until the block ends, and hand it over instead of raising it.

    Yields a list that, once the block has ended, holds the signals that came
    (or one that was pending): for work that keeps what is already done (a
    tuning's best point) and then stops itself.  They are noted (the
    command's reason and exit status are theirs) and dealt with.

    Examples
    --------
    >>> import os, signal
    >>> previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> with deferred() as came:
    ...     os.kill(os.getpid(), signal.SIGINT)
    ...     done = "the rest of the block"
    >>> came == [signal.SIGINT], done, pending()
    (True, 'the rest of the block', None)
    >>> _ = signal.signal(signal.SIGINT, previous)
    """
    came: list[int] = []

    def hold(signum, frame, previous):
        note(signum)
        came.append(signum)

    with interrupt_handlers(hold):
        yield came
    if _pending is not None:
        if not came:
            came.append(_pending)
        _acknowledge()


def _noting(previous):
    def handler(signum, frame):
        note(signum)
        previous(signum, frame)

    return _marked(handler)


@contextlib.contextmanager
def watching():
    """Run long work so that an interrupt stops it within a second, wherever it lands.

    The outermost block on the main thread notes every signal of
    :func:`interrupt_signals`; a pending interrupt is raised again while the
    block runs and leaves it as a ``KeyboardInterrupt``, whatever exception it
    became on the way (see the module's notes).  Blocks nest; off the main
    thread a block changes nothing.

    Examples
    --------
    >>> import os, signal
    >>> previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    >>> try:
    ...     with watching():
    ...         try:
    ...             os.kill(os.getpid(), signal.SIGINT)
    ...         except KeyboardInterrupt:
    ...             pass  # lost on the way, as a library might lose it
    ...         check()
    ... except KeyboardInterrupt:
    ...     print("stopped")
    stopped
    >>> pending() is None
    True
    >>> _ = signal.signal(signal.SIGINT, previous)
    """
    global _depth
    main = threading.current_thread() is threading.main_thread()
    previous, counted = {}, False
    try:
        # Inside the try: a signal as the block starts undoes what was set up.
        if main and _depth == 0:
            for s in interrupt_signals():
                if not getattr(signal.getsignal(s), "notes", False):
                    previous[s] = signal.getsignal(s)
                    signal.signal(s, _noting(previous[s]))
        if main:
            with _lock:
                # No call between them, so no handler can run between them.
                _depth += 1
                counted = True
            _start_watchdog()
        yield
        if main:
            check()  # one that got lost and let the block end
    except BaseException as err:
        if not main or not is_interrupt(err):
            raise
        _acknowledge()
        raise as_interrupt(err) from (None if isinstance(err, KeyboardInterrupt) else err)
    finally:
        if counted:
            with _lock:
                _depth -= 1
        for s, old in previous.items():
            signal.signal(s, old)


def is_interrupt(err: BaseException | None) -> bool:
    """An interrupt, one wrapped on its way up, or any error while an interrupt is pending.

    CasADi's bindings wrap it in a ``SystemError`` (or lose it and fail with a
    ``NotImplementedError``); an extension module interrupted while it is
    imported (NumPy's) raises an ``ImportError`` from it.

    Parameters
    ----------
    err : BaseException or None
        The error (None: no error).

    Examples
    --------
    >>> is_interrupt(KeyboardInterrupt()), is_interrupt(ValueError())
    (True, False)
    """
    if err is not None and _pending is not None:
        return True
    while err is not None:
        if isinstance(err, KeyboardInterrupt):
            return True
        wrapped = isinstance(err, (SystemError, ImportError))
        err = (err.__cause__ or err.__context__) if wrapped else None
    return False


def as_interrupt(err: BaseException) -> KeyboardInterrupt:
    """``err`` if it is a ``KeyboardInterrupt``, else a new one saying why (raise it ``from err``).

    Parameters
    ----------
    err : BaseException
        The error an interrupt came as.

    Examples
    --------
    >>> as_interrupt(SystemError("wrapped")).args
    ('interrupted',)
    """
    if isinstance(err, KeyboardInterrupt):
        return err
    return KeyboardInterrupt(interrupt_reason())


@contextlib.contextmanager
def stop_signals():
    """The command line's handlers: ``SIGINT``, ``SIGTERM`` and ``SIGHUP`` stop it, noted.

    Only a signal that would stop the program is taken (``SIGINT`` raising
    ``KeyboardInterrupt``, the others by default); one that whoever started
    the program ignores (``nohup``, a background job) or handles otherwise is
    left so.  Every handler is put back at the end.
    """
    forget()  # of an earlier command in this process
    global _terminals
    outer = _terminals
    previous = {}
    if threading.current_thread() is threading.main_thread():
        # Which of standard output and error are a terminal, asked now: once
        # the terminal hangs up, asking fails (a hung-up terminal answers
        # every request with EIO), and the race between the hang-up and the
        # handler would decide whether the writes still go to it.
        _terminals = _tty_fds()
        for s in REASONS:
            old = signal.getsignal(s)
            if old is signal.default_int_handler or (s != signal.SIGINT and old is signal.SIG_DFL):
                previous[s] = old
                signal.signal(s, _marked(_stop))
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
        _terminals = outer


#: Standard output and error that were a terminal when the command started.
_terminals: tuple[int, ...] | None = None


def _tty_fds() -> tuple[int, ...]:
    out = []
    for fd in (1, 2):
        with contextlib.suppress(OSError):
            if os.isatty(fd):
                out.append(fd)
    return tuple(out)


def _stop(signum, frame):
    note(signum)
    if signum == getattr(signal, "SIGHUP", None):
        _leave_terminal()
    raise KeyboardInterrupt(REASONS.get(signum, "interrupted"))


def _leave_terminal() -> None:
    # A hung-up terminal fails every write (EIO), and a progress bar or the
    # last message would turn the stop into an error: what went to it goes
    # nowhere now.  Standard output and error that are files or pipes stay.
    fds = _terminals if _terminals is not None else _tty_fds()
    for fd in fds:
        with contextlib.suppress(OSError):
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)
