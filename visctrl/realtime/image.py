"""Image points as visctrl reads them, and a check of their handedness.

visctrl's image plane is right-handed, as its model ``xs = xi w + beta`` is:
``xs = x + j y`` with ``x`` to the right and ``y`` up, in pixels.  An image
array gives a point as a column ``u`` to the right and a row ``v`` down, so the
point visctrl reads is ``u - j v`` (:func:`image_point`).  Taken as ``u + j v``
the camera map is a mirror image, ``xi conj(w) + beta``, which no ``xi``
represents: an identifier then estimates nonsense and the loop diverges.
:class:`Handedness` compares the two fits from the frames' displacements and
the arm's, and says which one the frames follow.
"""

from __future__ import annotations

import numpy as np

from ..errors import brief as _brief

__all__ = ["image_point", "Handedness"]


def image_point(column, row) -> complex:
    """The image point visctrl reads from an image's ``(column, row)`` pixel coordinates.

    ``column - 1j * row``: the row index grows downward in an image array,
    visctrl's ``y`` upward.  Arrays of coordinates give an array of points.

    Parameters
    ----------
    column, row : float or array_like
        Pixel coordinates as an image array indexes them (``image[row, column]``),
        a detected marker's centroid say.

    Returns
    -------
    complex or ndarray of complex

    Raises
    ------
    TypeError, ValueError
        Naming the coordinate that is not real (a string, a complex number,
        ``None``) or infinite, or arrays of shapes that do not match.  NaN
        (a marker the detector did not find) gives NaN, which the per-frame
        objects take as a frame that did not arrive.

    Examples
    --------
    >>> image_point(320.0, 240.0)
    (320-240j)
    """
    u, v = (_coordinates(name, c) for name, c in (("column", column), ("row", row)))
    try:
        np.broadcast_shapes(u.shape, v.shape)
    except ValueError:
        raise ValueError(
            f"row: {v.shape} coordinates against column's {u.shape}; give as many of each"
        ) from None
    z = u - 1j * v
    return complex(z) if z.ndim == 0 else z


def _coordinates(name: str, value) -> np.ndarray:
    """Real pixel coordinates, one or an array of them; refused naming ``name``."""
    a = np.asarray(value)
    if a.dtype.kind not in "iuf":  # strings, complex numbers, None, bools are no coordinates
        what = "a pixel coordinate or an array of them"
        raise TypeError(f"{name}: expected {what}, got {_brief(value)}")
    a = a.astype(float)
    if np.isinf(a).any():
        raise ValueError(
            f"{name}: must be finite (or NaN, a marker not found), got {_brief(value)}"
        )
    return a


#: Frames between two looks for a verdict.
_DECIDE_EVERY = 8


class Handedness:
    """Which of ``xs = xi w + beta`` and its mirror image the frames follow.

    Fed each arrived frame's point and the arm's displacement since the
    previous call, it fits ``xs = xi w + b`` and ``xs = xi conj(w) + b`` (``w``
    the arm's displacement since the first call) by least squares, and decides
    once the image points spread ``decide_px`` about their mean and the arm
    has moved in more than one direction: the fit whose residual is at most
    ``ratio`` times the other's.  Until then ``verdict`` is ``None``.

    Parameters
    ----------
    decide_px : float
        The image points' spread (the root of their mean squared distance
        from their mean, px) before a verdict: well above the noise.
    ratio : float
        How much better (in residual) a fit must be, < 1.
    spread : float
        The least share of the arm's motion across its main direction (0: all
        along one line, where a mirror is a rotation; 1: evenly spread).
    """

    def __init__(self, decide_px: float = 10.0, ratio: float = 0.25, spread: float = 0.05):
        self.decide_px, self.ratio, self.spread = decide_px, ratio, spread
        self.reset()

    def reset(self) -> None:
        """Forget every frame."""
        self.verdict: str | None = None
        self._w = 0j  # the arm's displacement since the first call
        # n, sum w, sum z, sum |w|^2, sum z conj(w), sum z w, sum |z|^2, sum w^2
        self._sums = [0, 0j, 0j, 0.0, 0j, 0j, 0.0, 0j]

    def add(self, xs: complex | None, dw: complex) -> str | None:
        """Take a frame (``None`` if lost) and the arm's displacement since the previous call.

        Returns the verdict when it is made at this frame (``"direct"`` or
        ``"mirror"``), else ``None``.

        Parameters
        ----------
        xs : complex or None
            The frame's point (px).
        dw : complex
            The end point's displacement (m) since the previous call.
        """
        if self.verdict is not None:
            return None
        w = self._w = self._w + dw
        if xs is None:
            return None
        s = self._sums
        s[0] += 1
        s[1] += w
        s[2] += xs
        s[3] += w.real * w.real + w.imag * w.imag
        s[4] += xs * w.conjugate()
        s[5] += xs * w
        s[6] += xs.real * xs.real + xs.imag * xs.imag
        s[7] += w * w
        # The verdict needs the spread of many frames: looked for every few.
        return None if s[0] % _DECIDE_EVERY else self._decide()

    def _decide(self) -> str | None:
        n, sw, sz, ww, zw, zwm, zz, w2 = self._sums
        czz = zz - abs(sz) ** 2 / n
        cww = ww - abs(sw) ** 2 / n
        if czz < n * self.decide_px**2 or cww <= 0.0:
            return None
        # |sum (w - mean)^2| = sum |w - mean|^2 where every w lies on one line.
        if 1.0 - abs(w2 - sw * sw / n) / cww < self.spread:
            return None
        direct = max(czz - abs(zw - sz * sw.conjugate() / n) ** 2 / cww, 0.0)
        mirror = max(czz - abs(zwm - sz * sw / n) ** 2 / cww, 0.0)
        if mirror <= self.ratio * direct:
            self.verdict = "mirror"
        elif direct <= self.ratio * mirror:
            self.verdict = "direct"
        return self.verdict
