"""The table of laws and estimators: what each part of visctrl needs to build one.

The built-in entries are registered on import, then Broyden's estimator and
its law (:mod:`visctrl.registry.broyden`, registered as any plugin would be),
then, when the table is first read, the installed plugins
(:mod:`visctrl.registry.plugins`).
"""

# The order of registration is the order of the tables: the built-ins first.
from . import builtin  # noqa: F401  (it registers as it loads)

# isort: split
from . import (
    broyden,  # noqa: F401  (it registers as it loads)
    definition,
    entries,
    params,
)
from .definition import *  # noqa: F403
from .entries import *  # noqa: F403
from .params import *  # noqa: F403

__all__ = [*definition.__all__, *entries.__all__, *params.__all__]
