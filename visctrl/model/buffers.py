"""CasADi functions bound to NumPy arrays: numeric calls without DM conversion, per thread."""

from __future__ import annotations

import threading
import weakref

import casadi as ca
import numpy as np

__all__ = ["BufferedFunction", "buffered"]


class BufferedFunction:
    """A CasADi function bound to preallocated NumPy arrays (no DM conversion).

    CasADi stores matrices column-major, so an ``(n, m)`` result is written
    into a C-ordered ``(m, n)`` array and read back transposed.  The buffer is
    kept alive with the arrays it points into.

    Parameters
    ----------
    fn : casadi.Function
        The function to bind.
    keep : bool
        Hold ``fn`` as ``self.fn`` (the buffer itself keeps what it evaluates
        alive either way); :func:`buffered`'s bindings do not, so that their
        cache, weak in its keys, lets ``fn`` go.
    """

    def __init__(self, fn: ca.Function, *, keep: bool = True):
        self.fn = fn if keep else None
        self.buffer, self.trigger = fn.buffer()
        self.args = [np.zeros(fn.nnz_in(i)) for i in range(fn.n_in())]
        self.res = [np.zeros((fn.size2_out(i), fn.size1_out(i))) for i in range(fn.n_out())]
        for i, a in enumerate(self.args):
            self.buffer.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            if r.size:
                self.buffer.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        return [r.copy() for r in self.views(*args)]

    def views(self, *args) -> list[np.ndarray]:
        """Like calling, but the results are views of the buffers, valid until the next call.

        Parameters
        ----------
        *args : array_like
            The function's inputs, one per input of ``fn``, in order.
        """
        for dst, src in zip(self.args, args, strict=True):
            dst[:] = np.asarray(src, dtype=float).reshape(-1, order="F")
        self.trigger()
        return [r.T for r in self.res]


_LOCAL = threading.local()


def buffered(fn: ca.Function) -> BufferedFunction:
    """This thread's :class:`BufferedFunction` of ``fn`` (buffers are not shared).

    Parameters
    ----------
    fn : casadi.Function
        The function to bind (one binding per thread, dropped with ``fn``).
    """
    cache = getattr(_LOCAL, "cache", None)
    if cache is None:
        # Weak keys: a binding holds its function, which must not live on
        # for it (an arm's functions, per geometry of a batch, per thread).
        cache = _LOCAL.cache = weakref.WeakKeyDictionary()
    entry = cache.get(fn)
    if entry is None:
        entry = cache[fn] = BufferedFunction(fn, keep=False)
    return entry
