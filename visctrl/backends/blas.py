"""The thread count of the OpenBLAS that CasADi's IPOPT links to.

IPOPT factorises its KKT system with MUMPS, which calls BLAS on the system's
dense fronts.  A tuning's fronts are tiny (the gains' few columns against
thousands of path constraints), so OpenBLAS's worker threads find nothing to
share: they spin between calls, take the second core from the rollout, and
cost a tuning about a sixth of its wall time on two cores (docs/tuning.md).
:func:`one_blas_thread` runs a block with that library on one thread.  Calls
that small are not split across threads anyway, so IPOPT's path does not
change; large fronts (a near-singular KKT system) are, and there one thread
rounds differently and moves the path.

The library is the one CasADi's wheel ships (``libcasadi-tp-openblas``), found
among what the process has already loaded (``RTLD_NOLOAD``): nothing is
loaded here, and a CasADi built against another BLAS is left as it is.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
from collections.abc import Iterator
from pathlib import Path

import casadi as ca

__all__ = ["one_blas_thread"]


def _casadi_openblas() -> ctypes.CDLL | None:
    """CasADi's bundled OpenBLAS if this process has loaded it, else ``None``."""
    noload = getattr(os, "RTLD_NOLOAD", None)
    if noload is None:  # not a POSIX loader
        return None
    for path in sorted(Path(ca.__file__).parent.glob("libcasadi-tp-openblas*")):
        try:
            lib = ctypes.CDLL(str(path), mode=noload | os.RTLD_LAZY)
        except OSError:  # not loaded (or not a library)
            continue
        if hasattr(lib, "openblas_set_num_threads") and hasattr(lib, "openblas_get_num_threads"):
            return lib
    return None


@contextlib.contextmanager
def one_blas_thread() -> Iterator[None]:
    """Run the block with CasADi's OpenBLAS on one thread, and restore its count after.

    Enter it once IPOPT's plugin is loaded (after ``casadi.nlpsol``), which
    is what loads the library.
    """
    lib = _casadi_openblas()
    if lib is None:
        yield
        return
    before = int(lib.openblas_get_num_threads())
    lib.openblas_set_num_threads(1)
    try:
        yield
    finally:
        lib.openblas_set_num_threads(before)
