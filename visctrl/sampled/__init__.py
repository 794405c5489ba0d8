"""A real camera: frames, latency, noise, rounding, lost frames and jumps (``docs/design.md`` §3).

A sampled loop is a discrete-time interconnect whose step is the camera's
frame period ``T``.  Each block is a map from one frame to the next, built
from the continuous blocks' own CasADi definitions:

- the arm (with the joint PD on the dynamic arm) is integrated over one frame
  under the zero-order-held command in RK4 sub-steps (a loop over them);
  its ``vel`` output is the end point's mean velocity over the last frame,
  from the joint angles, i.e. the velocity held since the previous frame;
- the camera samples ``xi f(q) + beta`` (the true ``xs``) and delivers ``xm``:
  plus the noise input, rounded to whole pixels if asked, ``latency_frames``
  frames late, NaN where the ``drop`` input says the frame is lost;
- an estimator or a law with a per-frame form of its own (its registry
  entry's ``frame``: the windowed estimators' is the exact discrete
  identifier, :func:`sampled_identifier`) runs it; any other is its
  continuous block with its inputs held over the frame, integrated the
  same way;
- a frame that does not arrive (NaN) is skipped: estimators bridge it, laws
  hold their last command.

States stay finite (a lost frame is a flag, not a NaN in a state), so a
diverging run is still told from a lost frame.

- :mod:`~visctrl.sampled.held`: :func:`discretise`, a block over one frame
  under held inputs, and the reference and arm so sampled;
- :mod:`~visctrl.sampled.camera`: :func:`sampled_camera`, its noise and
  lost-frame inputs, and a run's frame counts;
- :mod:`~visctrl.sampled.identifier`: :func:`sampled_identifier`, the exact
  discrete identifier;
- :mod:`~visctrl.sampled.latency`: :func:`compensated`, a law that predicts
  the current point from a late frame.
"""

from .camera import *  # noqa: F403
from .held import *  # noqa: F403
from .identifier import *  # noqa: F403
from .latency import *  # noqa: F403
