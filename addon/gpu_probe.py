"""Whether this process can use Blender's ``gpu`` module, decided without touching it.

On a machine where EGL cannot initialise (a render-farm node without a GPU), the first
use of ``gpu`` (or a render engine with ``bl_use_gpu_context``) aborts the whole process
in libepoxy: no Python exception to catch. So the question is asked once of a child
process (a 1x1 Workbench render in ``blender -b`` or a ``bpy``-module interpreter) and the
answer cached in a file per machine, Blender version and graphics environment. Blender's
UI always has a GPU context; ``STENCIL_PASSES_GPU=0`` (or ``1``) forces the answer.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile

import bpy

__all__ = ["gpu_available", "probe_command", "reset"]

_ENVIRONMENT = ("LIBGL_DRIVERS_PATH", "LIBGL_ALWAYS_SOFTWARE", "__EGL_VENDOR_LIBRARY_FILENAMES",
                "__EGL_VENDOR_LIBRARY_DIRS", "EGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY", "GALLIUM_DRIVER",
                "MESA_LOADER_DRIVER_OVERRIDE", "CUDA_VISIBLE_DEVICES")
_PROBE = ("import bpy\n"
          "s = bpy.context.scene\n"
          "c = bpy.data.objects.new('c', bpy.data.cameras.new('c'))\n"
          "s.collection.objects.link(c); s.camera = c\n"
          "s.render.engine = 'BLENDER_WORKBENCH'\n"
          "s.render.resolution_x = s.render.resolution_y = 1\n"
          "bpy.ops.render.render()\n"
          "import gpu\n"
          "gpu.types.GPUTexture((1, 1), format='R8')\n"
          "print('STENCIL_PASSES_GPU_OK', gpu.platform.renderer_get())\n")
_answer: bool | None = None
last_renderer = ""  # what the probe's GPU called itself ("" without a GPU)


def _key() -> str:
    facts = [platform.node(), bpy.app.version_string, sys.executable, bpy.app.binary_path or ""]
    facts += [f"{name}={os.environ.get(name, '')}" for name in _ENVIRONMENT]
    return hashlib.sha256("\n".join(facts).encode()).hexdigest()[:16]


def _cache_path() -> str:
    return os.path.join(tempfile.gettempdir(), f"stencil_passes_gpu_{_key()}.json")


def probe_command() -> list[str]:
    """The child process that answers: Blender itself in background, or this Python
    with the ``bpy`` module."""
    binary = bpy.app.binary_path or ""
    if binary and os.path.basename(binary).lower().startswith("blender"):
        return [binary, "-b", "--factory-startup", "--python-expr", _PROBE]
    return [sys.executable, "-c", _PROBE]


def _probe() -> tuple[bool, str]:
    env = dict(os.environ)
    env.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="stencil_passes_probe_"))
    try:
        done = subprocess.run(probe_command(), capture_output=True, text=True, timeout=120, env=env)
    except (OSError, subprocess.SubprocessError):
        return False, ""
    for line in done.stdout.splitlines():
        if line.startswith("STENCIL_PASSES_GPU_OK"):
            return done.returncode == 0, line.removeprefix("STENCIL_PASSES_GPU_OK").strip()
    return False, ""


def gpu_available() -> bool:
    """True when ``gpu`` (and a render engine's GPU context) can be used here."""
    global _answer, last_renderer
    if _answer is not None:
        return _answer
    forced = os.environ.get("STENCIL_PASSES_GPU")
    if forced in ("0", "1"):
        _answer = forced == "1"
        return _answer
    if not bpy.app.background:
        _answer = True  # Blender's UI draws with the GPU: there is one
        return _answer
    path = _cache_path()
    try:
        with open(path, encoding="utf-8") as f:
            cached = json.load(f)
        _answer, last_renderer = bool(cached["gpu"]), str(cached.get("renderer", ""))
        return _answer
    except (OSError, ValueError, KeyError, TypeError):
        pass
    _answer, last_renderer = _probe()
    try:
        with open(path, "w", encoding="utf-8") as f:
            json.dump({"gpu": _answer, "renderer": last_renderer}, f)
    except OSError:
        pass  # asked again next time
    return _answer


def reset() -> None:
    """Forget the answer of this process (the cache file stays)."""
    global _answer
    _answer = None
