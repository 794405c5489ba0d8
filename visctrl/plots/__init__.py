"""Figures of a run, a comparison, a sweep, a noise study and a gain tuning.

The figures are drawn with matplotlib's object API (:class:`matplotlib.figure.Figure`,
never pyplot): building and saving them selects no backend and opens no window, so
they save headless and leave a user's (a notebook's) backend as it was.  The
``*_figures`` functions return the figures by file name, to show or to change; the
``plot_*`` functions write them as PNG files.  A figure whose content matches one of
the paper's §5 figures (:data:`FIGURES`, :func:`paper_figure`) says so in its title.
"""

from .compare import *  # noqa: F403
from .noise import *  # noqa: F403
from .runs import *  # noqa: F403
from .sweep import *  # noqa: F403
from .tune import *  # noqa: F403
