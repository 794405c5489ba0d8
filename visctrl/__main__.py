"""The ``visctrl`` command (and ``python -m visctrl``)."""

import signal
import sys


def main() -> int:
    """Run :func:`visctrl.cli.main`; a Ctrl-C while it is imported is told as an interrupt."""
    try:
        from .cli import main as run
    except (KeyboardInterrupt, ImportError) as err:
        # An extension module interrupted while it loads raises an ImportError.
        from .interrupts import is_interrupt

        if not is_interrupt(err):
            raise
        print("visctrl: interrupted", file=sys.stderr)
        return 128 + signal.SIGINT  # visctrl.cli's EXIT_INTERRUPTED
    return run()


if __name__ == "__main__":
    sys.exit(main())
