"""A MuJoCo arm seen by a rendered camera, its loop closed through ``visctrl.realtime``.

Nothing here imports MuJoCo until it is used (``pip install 'visctrl[mujoco]'``;
``docs/mujoco.md``).
"""

from .gl import *  # noqa: F403
from .loop import *  # noqa: F403
from .scene import *  # noqa: F403
