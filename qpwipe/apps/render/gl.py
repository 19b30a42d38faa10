"""A headless OpenGL context for MuJoCo's offscreen renderer: EGL first, OSMesa as fallback.

MuJoCo picks its OpenGL platform from ``MUJOCO_GL`` when ``mujoco`` is imported, and PyOpenGL
fixes its own (``PYOPENGL_PLATFORM``) when ``OpenGL`` is first imported. A process that already
imported ``OpenGL`` for another platform cannot switch: :func:`usable_here` says whether this
process can still open a context of a given platform, and :mod:`qpwipe.apps.render.video` renders in
a child process (``MUJOCO_GL`` and ``PYOPENGL_PLATFORM`` set before anything is imported) when it
cannot. The contexts are opened from ``mujoco.egl`` / ``mujoco.osmesa`` directly, so a process that
imported ``mujoco`` without ``MUJOCO_GL`` (the simulation backend does) can still render.

EGL with Mesa renders on the CPU (llvmpipe) where there is no GPU; OSMesa is the older
software-only path.
"""

from __future__ import annotations

import ctypes.util
import os
import sys
from typing import Any

from qpwipe.errors import QpwipeError

GL_PLATFORMS = ("egl", "osmesa")
"""Headless platforms tried, in order."""

_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}
_INSTALL_HINT = {
    "egl": "libEGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri)",
    "osmesa": "libOSMesa (Debian/Ubuntu: apt-get install libosmesa6)",
}


class RenderError(QpwipeError):
    """A video or recording could not be rendered; the message names the missing piece."""


class GLUnavailable(RenderError):
    """One headless OpenGL platform cannot give a context in this process or on this machine."""


def platforms(requested: str | None = None) -> tuple[str, ...]:
    """The platforms to try: ``requested``, else ``MUJOCO_GL`` if it names a headless one,
    else :data:`GL_PLATFORMS`.

    Raises:
        RenderError: ``requested`` is not a headless platform.
    """
    if requested is None:
        env = os.environ.get("MUJOCO_GL", "").strip().lower()
        return (env,) if env in GL_PLATFORMS else GL_PLATFORMS
    name = requested.strip().lower()
    if name not in GL_PLATFORMS:
        raise RenderError(f"gl must be one of {GL_PLATFORMS} (headless), got {requested!r}")
    return (name,)


def library_found(platform: str) -> bool:
    """True when the platform's shared library (libEGL / libOSMesa) is on the loader's path."""
    return ctypes.util.find_library(_LIBRARY[platform]) is not None


def install_hint(platform: str) -> str:
    """The library a platform needs and the Debian packages that bring it."""
    return _INSTALL_HINT[platform]


def usable_here(platform: str) -> bool:
    """True when this process can still open a ``platform`` context: PyOpenGL not imported
    yet with another ``PYOPENGL_PLATFORM``."""
    chosen = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if "OpenGL" in sys.modules:
        return chosen == platform
    return chosen in ("", platform)


def child_environment(platform: str) -> dict[str, str]:
    """The environment of a child process that renders with ``platform``."""
    env = dict(os.environ)
    env["MUJOCO_GL"] = platform
    env["PYOPENGL_PLATFORM"] = platform
    return env


def open_context(platform: str, width: int, height: int) -> Any:
    """Open and make current a headless ``platform`` context of ``width`` x ``height`` pixels.

    Returns:
        The ``mujoco.egl.GLContext`` / ``mujoco.osmesa.GLContext`` (call ``free()`` when done).

    Raises:
        GLUnavailable: the library is missing, this process is bound to another platform, or
            the context cannot be created (the message says which).
    """
    if platform not in GL_PLATFORMS:
        raise GLUnavailable(f"unknown headless platform {platform!r}; use one of {GL_PLATFORMS}")
    if not library_found(platform):
        raise GLUnavailable(f"MUJOCO_GL={platform}: {install_hint(platform)} not found")
    if not usable_here(platform):
        raise GLUnavailable(
            f"MUJOCO_GL={platform}: this process already loaded PyOpenGL for "
            f"PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM', '') or 'its default'}"
        )
    try:
        if platform == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        context = GLContext(width, height)
        context.make_current()
    except Exception as exc:  # PyOpenGL and ctypes raise many kinds on a missing driver
        raise GLUnavailable(
            f"MUJOCO_GL={platform}: cannot create a context: {type(exc).__name__}: {exc}"
        ) from exc
    return context


def missing_message(errors: list[str]) -> str:
    """The error text when no platform gave a context."""
    tried = "; ".join(errors) if errors else "no platform tried"
    return (
        "no headless OpenGL context for MuJoCo's renderer (" + tried + "). Install "
        + " or ".join(_INSTALL_HINT[p] for p in GL_PLATFORMS)
        + ", or set MUJOCO_GL to a platform that works here"
    )
