"""Offscreen rendering of the worlds: the OpenGL backend and MuJoCo's Renderer.

Rendering needs an OpenGL context without a display. MuJoCo chooses its backend from
`MUJOCO_GL` when it is imported. A value the user set is kept. When it is unset, the
first backend that can make a context is chosen the first time something is rendered:
`egl` (a GPU, or Mesa's software EGL), then `osmesa` (software). Each is tried in a
short subprocess, since a failed attempt leaves PyOpenGL bound to that backend in this
process. The choice is written to `MUJOCO_GL` and `PYOPENGL_PLATFORM`, so processes
started from this one inherit it. Importing this module needs no GL, so training
runs on a machine without it. Only rendering fails there, with a
`RenderingUnavailableError` that names the missing system library.
"""

from __future__ import annotations

import atexit
import copy
import ctypes.util
import importlib
import os
import subprocess
import sys
import weakref

import mujoco
import numpy as np

from torchrl_actionspaces.errors import InputError

HEADLESS_BACKENDS = ("egl", "osmesa")
# shared library looked up, and what provides it on Debian / Ubuntu
SYSTEM_LIBRARIES = {
    "egl": ("EGL", "libegl1 with a GPU driver, or libegl-mesa0 for software EGL"),
    "osmesa": ("OSMesa", "libosmesa6"),
}
_PROBE = (
    "import mujoco\n"
    'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><geom size="1"/></worldbody>'
    "</mujoco>')\n"
    "r = mujoco.Renderer(m, 8, 8)\n"
    "r.update_scene(mujoco.MjData(m))\n"
    "r.render()\n"
    "r.close()\n"
)
_PROBE_TIMEOUT_S = 120
SHADOW_SIZE = 1024  # pixels per side of the shadow map
_open_renderers: weakref.WeakSet = weakref.WeakSet()


class RenderingUnavailableError(RuntimeError):
    """No OpenGL backend can render offscreen here; the message says what to install."""


def _library_note(backend: str) -> str:
    library, package = SYSTEM_LIBRARIES.get(backend, (None, None))
    if library is None:
        return f"MUJOCO_GL={backend} needs a display (an X server)"
    found = ctypes.util.find_library(library)
    state = "is not installed" if found is None else f"is installed ({found})"
    return (
        f"MUJOCO_GL={backend} needs the system library lib{library}, which {state} "
        f"(Debian/Ubuntu package: {package})"
    )


def _probe(backend: str) -> str | None:
    """None if `backend` renders a frame in a fresh process, else its last error line."""
    env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend}
    try:
        result = subprocess.run(
            [sys.executable, "-c", _PROBE],
            env=env,
            capture_output=True,
            text=True,
            timeout=_PROBE_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return f"timed out after {_PROBE_TIMEOUT_S} s"
    if result.returncode == 0:
        return None
    lines = result.stderr.strip().splitlines()
    return lines[-1] if lines else f"exit code {result.returncode}"


def gl_backend() -> str:
    """The MUJOCO_GL backend in force. Unset: the first of egl, osmesa that works here
    (made current in this process for mujoco.Renderer). Raises RenderingUnavailableError
    naming the system libraries when neither works."""
    chosen = os.environ.get("MUJOCO_GL", "").strip().lower()
    if chosen:
        return chosen
    errors = {}
    for backend in HEADLESS_BACKENDS:
        errors[backend] = _probe(backend)
        if errors[backend] is None:
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            # mujoco read the (unset) MUJOCO_GL when it was imported: load the chosen one
            importlib.reload(importlib.import_module("mujoco.rendering.classic.gl_context"))
            return backend
    raise RenderingUnavailableError(
        "offscreen rendering needs EGL or OSMesa, and neither works here:\n"
        + "\n".join(f"- {b}: {errors[b]}. {_library_note(b)}" for b in HEADLESS_BACKENDS)
        + "\nInstall one (e.g. `apt-get install -y libosmesa6`), or set MUJOCO_GL."
    )


class SceneRenderer:
    """Renders states of one MjModel from its named cameras, as uint8 (height, width, 3).

    Holds its own copy of the model (offscreen buffer enlarged to the largest image
    asked for, shadow map at most SHADOW_SIZE) and one mujoco.Renderer per image size,
    closed by `close` or at exit.
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = copy.copy(model)
        # MuJoCo's default 4096 x 4096 shadow map costs about 4x per frame in software GL
        self.model.vis.quality.shadowsize = min(self.model.vis.quality.shadowsize, SHADOW_SIZE)
        self.cameras = tuple(self.model.camera(i).name for i in range(self.model.ncam))
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}

    def __call__(self, data: mujoco.MjData, camera: str, height: int, width: int) -> np.ndarray:
        """The frame of `data` seen from the model's camera named `camera`."""
        if camera not in self.cameras:
            raise InputError(f"unknown camera {camera!r}; valid cameras: {', '.join(self.cameras)}")
        renderer = self._renderer(height, width)
        renderer.update_scene(data, camera=camera)
        return renderer.render()

    def _renderer(self, height: int, width: int) -> mujoco.Renderer:
        for name, value in (("height", height), ("width", width)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise InputError(f"{name} must be a positive integer, got {value!r}")
        renderer = self._renderers.get((height, width))
        if renderer is not None:
            return renderer
        backend = gl_backend()
        visual = self.model.vis.global_
        visual.offwidth, visual.offheight = (
            max(width, visual.offwidth),
            max(height, visual.offheight),
        )
        try:
            renderer = mujoco.Renderer(self.model, height, width)
        except Exception as error:  # the backend's import or context error, reworded
            raise RenderingUnavailableError(
                f"cannot render offscreen with MUJOCO_GL={backend}: {type(error).__name__}: "
                f"{error}. {_library_note(backend)}"
            ) from error
        self._renderers[height, width] = renderer
        _open_renderers.add(self)
        return renderer

    def close(self) -> None:
        """Free the GL contexts."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()


@atexit.register
def _close_all() -> None:
    # closed before interpreter teardown, when OSMesa's context can no longer be freed
    for scene_renderer in list(_open_renderers):
        scene_renderer.close()
