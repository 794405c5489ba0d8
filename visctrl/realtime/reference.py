"""A scenario's screen reference one frame at a time, for a robot's own loop."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..blocks.block import block_of
from ..blocks.references import reference, reference_parameters
from ..sampled.held import sampled_reference
from ..scenario.spec import Scenario
from .base import period

__all__ = ["ScreenReference"]


class ScreenReference:
    """A scenario's screen reference one frame at a time: ``(xsd, dxsd)`` at a frame.

    As the sampled loop reads it (``visctrl.sampled.held.sampled_reference``):
    ``xsd`` at the frame's time and ``dxsd`` its mean rate over the next frame,
    ``(xsd(t + dt) - xsd(t)) / dt``, the feedforward with which the PI law's
    error obeys its linear error dynamics under a held command; give both to
    :class:`visctrl.PILaw` with the frame.

    Parameters
    ----------
    scenario : Scenario, optional
        Its ``[reference]`` (and the camera a task-frame path is imaged by,
        the arm a blended one starts from); default the paper's.
    dt : float, optional
        The frame period (s); default the scenario's camera's.

    Examples
    --------
    >>> import visctrl
    >>> ref = visctrl.ScreenReference(dt=0.01)
    >>> xsd, dxsd = ref.at(0.0)
    >>> isinstance(xsd, complex), isinstance(dxsd, complex)
    (True, True)
    """

    def __init__(self, scenario=None, dt: float | None = None):
        sc = Scenario.paper() if scenario is None else scenario
        if not isinstance(sc, Scenario):
            raise TypeError(f"scenario: expected a Scenario, got {type(sc).__name__}")
        if dt is None:
            dt = sc.camera.frame_period
            if dt is None:
                raise TypeError("dt: required where the scenario's camera has no frame_rate")
        self.dt = period(dt)
        b = block_of(sampled_reference(reference(sc.reference, sc.camera, arm=sc.arm), self.dt))
        if b.x.numel() or b.u.numel():  # pragma: no cover - the reference is a function of t
            raise TypeError("scenario: its reference has states or inputs")
        y = ca.substitute(b.y, b.ts, b.t)
        self._f = ca.Function("screen_reference", [b.t, b.p], [y])
        self._p = np.asarray(reference_parameters(sc.reference, sc.camera, sc.arm), dtype=float)
        out = list(b.outputs)
        self._at = [out.index(k) for k in ("xsd[0]", "xsd[1]", "dxsd[0]", "dxsd[1]")]

    def at(self, t: float) -> tuple[complex, complex]:
        """``(xsd, dxsd)`` at the frame of time ``t`` (s): px and px/s.

        Parameters
        ----------
        t : float
            The frame's time (s).
        """
        if isinstance(t, bool) or not isinstance(t, (int, float, np.integer, np.floating)):
            raise TypeError(f"t: expected a time (s), got {t!r}")
        if not np.isfinite(t):
            raise ValueError(f"t: must be finite, got {t!r}")
        y = np.asarray(self._f(float(t), self._p)).ravel()[self._at]
        return complex(y[0], y[1]), complex(y[2], y[3])
