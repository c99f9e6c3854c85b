"""Choosing the off-screen OpenGL platform before MuJoCo is imported.

MuJoCo reads ``MUJOCO_GL`` once, at ``import mujoco``, and a headless machine has no default
platform, so every process that renders calls :func:`configure_gl` first.
"""

import ctypes.util
import os

from eventsim.errors import GLUnavailableError

__all__ = ["configure_gl", "check_gl", "GL_PACKAGES_HINT"]

GL_PACKAGES_HINT = (
    "install the Mesa off-screen libraries: "
    "`sudo apt-get install -y libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0` (EGL) "
    "or `sudo apt-get install -y libosmesa6` and set MUJOCO_GL=osmesa"
)

_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa"}


def configure_gl() -> str:
    """Set ``MUJOCO_GL`` (EGL preferred, then OSMesa) and one llvmpipe thread per process.

    One rasteriser thread per process is the fastest setting when there is one render process
    per core (docs/PERFORMANCE.md). Returns the platform chosen. Raises GLUnavailableError, naming
    the Debian packages to install, when neither library is present.
    """
    os.environ.setdefault("LP_NUM_THREADS", "1")
    platform = os.environ.get("MUJOCO_GL")
    if platform is None:
        platform = next((p for p, lib in _LIBRARY.items() if ctypes.util.find_library(lib)), None)
        if platform is None:
            raise GLUnavailableError(f"no off-screen OpenGL library found (libEGL, libOSMesa): {GL_PACKAGES_HINT}")
        os.environ["MUJOCO_GL"] = platform
    elif platform in _LIBRARY and not ctypes.util.find_library(_LIBRARY[platform]):
        raise GLUnavailableError(f"MUJOCO_GL={platform} but lib{_LIBRARY[platform]} is not installed: {GL_PACKAGES_HINT}")
    return platform


def check_gl() -> None:
    """Create and free a 1x1 off-screen context; raise GLUnavailableError if that fails."""
    platform = configure_gl()
    try:
        import mujoco

        ctx = mujoco.GLContext(1, 1)
        try:
            ctx.make_current()
        finally:
            ctx.free()
    except Exception as exc:  # the GL stack raises anything from ImportError to ctypes errors
        raise GLUnavailableError(f"cannot create an off-screen OpenGL context with MUJOCO_GL={platform} ({exc}): {GL_PACKAGES_HINT}") from exc
