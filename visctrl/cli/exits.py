"""The command line's exit statuses, which every command returns and its help lists."""

from __future__ import annotations

import signal

EXIT_OK, EXIT_ERROR, EXIT_USAGE, EXIT_PARTIAL, EXIT_BUG = 0, 1, 2, 3, 4
#: A command stopped by a signal exits with 128 plus its number, as a shell reports it.
EXIT_INTERRUPTED, EXIT_TERMINATED = 128 + signal.SIGINT, 128 + signal.SIGTERM
EXIT_HUNG_UP = 128 + getattr(signal, "SIGHUP", 1)

_EPILOG = (
    "exit codes: 0 all good, 1 error, 2 usage, 3 some runs failed (sweep, compare), "
    "4 internal error, 130 interrupted, 143 terminated, 129 hung up"
)
