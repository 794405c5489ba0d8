"""The problem's description: limits, sections, the Scenario and its TOML files.

- :mod:`~visctrl.scenario.bounds`: :class:`Limits`, the bounds on a
  scenario's sizes, and the counts checked against them;
- :mod:`~visctrl.scenario.checks`: the checks of a section's values;
- :mod:`~visctrl.scenario.camera`: :class:`CameraSpec` and its jumps;
- :mod:`~visctrl.scenario.sections`: the arm, reference, controller,
  identifier, robot and simulation sections;
- :mod:`~visctrl.scenario.spec`: the :class:`Scenario`, its sections checked
  together;
- :mod:`~visctrl.scenario.files`: :func:`load_scenario`, the TOML reader.
"""

from .bounds import *  # noqa: F403
from .camera import *  # noqa: F403
from .checks import *  # noqa: F403
from .files import *  # noqa: F403
from .sections import *  # noqa: F403
from .spec import *  # noqa: F403
