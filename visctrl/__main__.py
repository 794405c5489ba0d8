"""The ``visctrl`` command (and ``python -m visctrl``)."""

import contextlib
import os
import signal
import sys

#: Exit statuses of a command that a signal stopped (``visctrl.cli.app``'s).
_STOPPED = {128 + signal.SIGINT, 128 + signal.SIGTERM, 128 + getattr(signal, "SIGHUP", 1)}


def main() -> int:
    """Run :func:`visctrl.cli.main`; a Ctrl-C while it is imported is told as an interrupt."""
    try:
        from .cli.app import main as run
    except (KeyboardInterrupt, ImportError) as err:
        # An extension module interrupted while it loads raises an ImportError.
        from .interrupts import is_interrupt

        if not is_interrupt(err):
            raise
        print("visctrl: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT  # visctrl.cli's EXIT_INTERRUPTED
    return run()


def console() -> None:
    """The ``visctrl`` command: :func:`main`, ending the process with its status.

    A command that a signal stopped ends with that status (130, 143, 129)
    once its output is flushed: Python itself would end such a process by
    ``SIGINT`` whatever the command said, when the interrupt had passed through
    code that an extension module ran (an import cut short, say).
    """
    code = main()
    if code in _STOPPED:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    console()
