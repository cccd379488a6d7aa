"""The one place that chooses MuJoCo's headless OpenGL backend.

dm_control reads ``MUJOCO_GL`` when it is first imported and, left unset, tries GLFW, which fails
without a display. :func:`ensure_backend` must therefore run before ``dm_control`` is imported; the
env module calls it. A backend set by the user is respected; otherwise ``egl`` then ``osmesa`` are
tried, each in a short subprocess (a failed GL init can abort the process that tries it).
"""
from __future__ import annotations

import os
import subprocess
import sys

CANDIDATES = ("egl", "osmesa")
DEBIAN_PACKAGES = {"egl": "libegl1 libgl1-mesa-dri", "osmesa": "libosmesa6"}
_PROBE = "import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); c.free()"


class RenderBackendError(RuntimeError):
    """No headless OpenGL backend works on this machine."""


def _env_for(backend: str) -> dict:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.setdefault("PYOPENGL_PLATFORM", backend)
    return env


def backend_works(backend: str) -> bool:
    """True if MuJoCo can create a ``backend`` GL context (checked in a subprocess)."""
    try:
        result = subprocess.run([sys.executable, "-c", _PROBE], env=_env_for(backend),
                                capture_output=True, timeout=60)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return result.returncode == 0


def ensure_backend() -> str:
    """Set ``MUJOCO_GL`` (and ``PYOPENGL_PLATFORM``) to a working backend and return its name."""
    chosen = os.environ.get("MUJOCO_GL")
    if chosen:
        os.environ.setdefault("PYOPENGL_PLATFORM", chosen)
        return chosen
    for backend in CANDIDATES:
        if backend_works(backend):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    hint = " or ".join(f"'apt-get install {pkgs}' ({b})" for b, pkgs in DEBIAN_PACKAGES.items())
    raise RenderBackendError(f"no headless OpenGL backend works for MuJoCo (tried {', '.join(CANDIDATES)}); "
                             f"install one with {hint}, or set MUJOCO_GL yourself")
