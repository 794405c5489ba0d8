"""MuJoCo and the OpenGL it renders offscreen with: found, chosen, or refused in one line.

MuJoCo reads ``MUJOCO_GL`` once, when it is first imported, and PyOpenGL its
platform then too: the back end must be chosen before ``import mujoco``, and
cannot be changed in the same process afterwards.  Where ``MUJOCO_GL`` is set,
it is used as set, once a child process has made a context with it; where a
display is there, MuJoCo's own default (GLFW) is;
otherwise each offscreen back end (``GL_BACKENDS``: EGL, then OSMesa) is
tried in a child process, and the first that makes a context is set in
``MUJOCO_GL``.
"""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

from ..errors import VisctrlError

__all__ = [
    "GL_BACKENDS",
    "MujocoUnavailable",
    "RendererUnavailable",
    "gl_backend",
    "load_mujoco",
]

#: The offscreen OpenGL back ends tried, in order, where ``MUJOCO_GL`` is unset
#: and there is no display: EGL (Mesa's llvmpipe where there is no GPU), then
#: OSMesa.
GL_BACKENDS = ("egl", "osmesa")

#: Seconds a child process may take to make a context (importing MuJoCo included).
PROBE_TIMEOUT = 60.0

# A renderer, not only a context: GLFW without a display makes a "context"
# with nothing but warnings, and fails where MuJoCo's renderer is made.
_PROBE = (
    "import mujoco\n"
    "renderer = mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 16, 16)\n"
    "renderer.close()\n"
)

_INSTALL = (
    "install Mesa's EGL (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) or OSMesa "
    "(libosmesa6), or set MUJOCO_GL (docs/mujoco.md)"
)

_chosen: str | None = None


class MujocoUnavailable(VisctrlError, ImportError):
    """The ``mujoco`` package is not installed (``pip install 'visctrl[mujoco]'``)."""


class RendererUnavailable(VisctrlError, RuntimeError):
    """No OpenGL back end can render offscreen here; the message says what was tried."""


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _probe(name: str) -> str | None:
    """Why ``MUJOCO_GL=name`` cannot make a context, in a child process; None if it can."""
    env = {**os.environ, "MUJOCO_GL": name}
    env.pop("PYOPENGL_PLATFORM", None)  # MuJoCo sets the one that goes with name
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=PROBE_TIMEOUT,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return f"no context within {PROBE_TIMEOUT:g} s"
    except OSError as err:
        return str(err)
    if done.returncode == 0:
        return None
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    return lines[-1].strip()[:200] if lines else f"exit status {done.returncode}"


def gl_backend() -> str:
    """The OpenGL back end MuJoCo renders with in this process; chosen on the first call.

    ``MUJOCO_GL`` as set, if it is (tried first in a child process, if
    ``mujoco`` is not imported yet); ``"glfw"`` (MuJoCo's default) where a
    display is there (``DISPLAY`` or ``WAYLAND_DISPLAY``) and renders;
    otherwise the first of ``GL_BACKENDS`` that makes a renderer, tried in a
    child process and then set in ``MUJOCO_GL`` for this process (and the
    processes it starts).

    Returns
    -------
    str
        ``"egl"``, ``"osmesa"``, ``"glfw"`` or what ``MUJOCO_GL`` says.

    Raises
    ------
    RendererUnavailable
        If none works, or the one ``MUJOCO_GL`` names does not, saying why
        each failed and what to install; or if ``mujoco`` was imported before
        a back end was chosen, with no display.
    MujocoUnavailable
        If ``mujoco`` is not installed.

    Examples
    --------
    >>> gl_backend() in ("egl", "osmesa", "glfw") or bool(os.environ.get("MUJOCO_GL"))
    True
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    given = os.environ.get("MUJOCO_GL", "").strip().lower()
    if given:
        # Tried before MuJoCo reads it: a value it refuses, or one whose
        # library is missing, would otherwise fail at the first frame.
        if "mujoco" not in sys.modules:
            _require_package()
            why = _probe(given)
            if why is not None:
                raise RendererUnavailable(
                    f"MUJOCO_GL={given} does not render offscreen here ({why}): set it to "
                    f"{' or '.join(GL_BACKENDS)}, or unset it to have one chosen (docs/mujoco.md)"
                )
        _chosen = given
        return given
    reasons = []
    if _has_display() and "mujoco" not in sys.modules:
        # A display that does not answer (a stale DISPLAY) leaves the offscreen ones.
        _require_package()
        why = _probe("glfw")
        if why is None:
            _chosen = "glfw"
            return _chosen
        reasons.append(f"glfw: {why}")
    elif _has_display():
        _chosen = "glfw"
        return _chosen
    if "mujoco" in sys.modules:
        raise RendererUnavailable(
            "mujoco was imported with MUJOCO_GL unset and no display, and can no longer "
            "change its OpenGL back end: set MUJOCO_GL=egl (or osmesa) before importing it"
        )
    _require_package()
    for name in GL_BACKENDS:
        why = _probe(name)
        if why is None:
            os.environ["MUJOCO_GL"] = name
            _chosen = name
            return name
        reasons.append(f"{name}: {why}")
    raise RendererUnavailable(
        f"no OpenGL back end renders offscreen here ({'; '.join(reasons)}): {_INSTALL}"
    )


def _require_package() -> None:
    if importlib.util.find_spec("mujoco") is None:
        raise MujocoUnavailable(
            "the MuJoCo back end needs the mujoco package: pip install 'visctrl[mujoco]'"
        )


def load_mujoco():
    """The ``mujoco`` module, imported once an OpenGL back end is chosen.

    :func:`~visctrl.mujoco.gl_backend` chooses it first.

    Returns
    -------
    module
        ``mujoco``.

    Raises
    ------
    MujocoUnavailable
        If ``mujoco`` is not installed: ``pip install 'visctrl[mujoco]'``.
    RendererUnavailable
        If no OpenGL back end renders offscreen here.

    Examples
    --------
    >>> load_mujoco().MjModel.__name__
    'MjModel'
    """
    if "mujoco" not in sys.modules:
        _require_package()
        gl_backend()
    import mujoco

    return mujoco
