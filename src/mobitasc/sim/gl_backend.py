"""The offscreen OpenGL backend for rendering: EGL where it works, else OSMesa (software).

MuJoCo reads ``MUJOCO_GL`` once, when ``mujoco`` is imported, to bind ``mujoco.GLContext`` (and
with it ``mujoco.Renderer``); by the time a run asks for a video, :mod:`mobitasc.sim` has long
imported mujoco with no backend chosen. So the choice is made here, when the first video starts,
and the chosen backend's context class is imported directly (``mujoco.egl`` or ``mujoco.osmesa``),
not through ``mujoco.GLContext``. A run without a video never probes, loads OpenGL or pays for it.

PyOpenGL binds its platform on first import for the whole process, so EGL cannot be tried here
and then abandoned: it is tried in a short child process (about half a second, once per process).
``MUJOCO_GL=egl`` or ``MUJOCO_GL=osmesa`` in the environment skips the probe.
"""

from __future__ import annotations

import ctypes.util
import os
import subprocess
import sys

from mobitasc.errors import RenderError

BACKENDS = ("egl", "osmesa")
# A 1x1 EGL context, created and freed: what the renderer will do, in a process of its own.
_EGL_PROBE = "from mujoco.egl import GLContext; GLContext(1, 1).free()"
_PROBE_TIMEOUT = 60.0  # s: a first start of the driver stack on a loaded machine

_chosen: str | None = None


def egl_works() -> bool:
    """Whether an EGL context can be created on this machine (tried in a child process)."""
    env = {**os.environ, "PYOPENGL_PLATFORM": "egl", "MUJOCO_GL": "egl"}
    try:
        probe = subprocess.run(
            [sys.executable, "-c", _EGL_PROBE], env=env, capture_output=True, timeout=_PROBE_TIMEOUT, check=False
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def osmesa_installed() -> bool:
    """Whether the OSMesa library (Debian: libosmesa6) can be found."""
    return ctypes.util.find_library("OSMesa") is not None


def choose_backend() -> str:
    """The backend of this process's renderers: MUJOCO_GL's if it names one, else egl if it works, else osmesa.

    Raises RenderError when MUJOCO_GL names another one, or neither works here. Once chosen it stays
    (PyOpenGL cannot switch platforms within a process), and ``MUJOCO_GL`` and ``PYOPENGL_PLATFORM``
    are set to it for the child processes.
    """
    global _chosen
    if _chosen is None:
        requested = os.environ.get("MUJOCO_GL", "").strip().lower()
        if requested in BACKENDS:
            _chosen = requested
        elif requested not in ("", "glfw"):  # glfw: mujoco's default, it needs a display
            raise RenderError(f"MUJOCO_GL = {requested!r}: offscreen video needs one of {', '.join(BACKENDS)}")
        elif egl_works():
            _chosen = "egl"
        elif osmesa_installed():
            _chosen = "osmesa"
        else:
            raise RenderError(
                "no offscreen OpenGL: EGL does not start and OSMesa is not installed "
                "(Debian: apt-get install libegl1 libgl1-mesa-dri, or libosmesa6)"
            )
        os.environ["MUJOCO_GL"] = os.environ["PYOPENGL_PLATFORM"] = _chosen
    return _chosen


def gl_context(width: int, height: int):
    """A current offscreen OpenGL context of the chosen backend, ``width`` x ``height`` at most."""
    backend = choose_backend()
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        else:
            from mujoco.osmesa import GLContext
        context = GLContext(width, height)
        context.make_current()
    except Exception as error:  # PyOpenGL and the drivers raise their own kinds
        raise RenderError(f"MUJOCO_GL = {backend}: the OpenGL context does not start: {error}") from error
    return context
