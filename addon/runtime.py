"""Process-wide caches, freed on unregister and before a file loads:

- GPU devices by (size, depth format);
- evaluated meshes read from Blender, by object name. An entry is reused only while
  the change tracker (``addon.handlers``: depsgraph updates, frame changes) has seen no
  change to that object and its cheap fingerprint (evaluated mesh, sizes, matrix) still
  matches. Without the tracker (handlers not registered) nothing is cached.

No Blender ID is held here: objects are known by name.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")

_DEVICES: dict[tuple[int, int, str], Any] = {}
_MESHES: dict[str, tuple[Hashable, Any]] = {}
_OBJECT_STAMPS: dict[str, int] = {}
_READ_AT: dict[str, tuple[int, float]] = {}  # the frame meshes were last read at, per scene
_generation = 0
tracking = False  # set while the change handlers are registered
mesh_cache_hits = 0
mesh_cache_misses = 0


def gpu_device(width: int, height: int, depth_format: str, clear: bool = True) -> Any:
    """A ``GPUDevice`` of that size (reused between renders of one size), its counters
    reset; its buffers cleared too unless ``clear`` is False (the caller's first pass
    clears them anyway: a 1080p clear costs milliseconds on a software rasterizer)."""
    from .gpu.executor import GPUDevice

    key = (width, height, depth_format)
    device = _DEVICES.get(key)
    if device is None:
        device = GPUDevice(width, height, depth_format)
        _DEVICES[key] = device
    else:
        device.reset(clear=clear)
    return device


def note_object_changed(name: str) -> None:
    _OBJECT_STAMPS[name] = _OBJECT_STAMPS.get(name, 0) + 1


def note_everything_changed() -> None:
    global _generation
    _generation += 1


def note_frame(scene: str, frame: tuple[int, float], changed: list[str] | None = None) -> None:
    """The frame of scene ``scene`` is now ``frame``. ``changed``: the objects the frame
    change re-evaluated (from its depsgraph); only they are stale. Without that list,
    everything is, unless the cached meshes were read at that frame (a render re-sets
    the current frame)."""
    if _READ_AT.get(scene) == frame:
        return  # the meshes were read at this very frame (a render re-setting it)
    if changed is not None:
        for name in changed:
            note_object_changed(name)
        return
    _READ_AT.pop(scene, None)
    note_everything_changed()


def note_meshes_read(scene: str, frame: tuple[int, float]) -> None:
    """Meshes of scene ``scene`` are being read at ``frame``."""
    _READ_AT[scene] = frame


def cached_mesh(name: str, fingerprint: Hashable, build: Callable[[], T]) -> T:
    """``build()``, or its earlier result for object ``name`` when nothing changed."""
    global mesh_cache_hits, mesh_cache_misses
    if not tracking:
        return build()
    key = (fingerprint, _generation, _OBJECT_STAMPS.get(name, 0))
    hit = _MESHES.get(name)
    if hit is not None and hit[0] == key:
        mesh_cache_hits += 1
        return hit[1]  # type: ignore[no-any-return]
    mesh_cache_misses += 1
    value = build()
    _MESHES[name] = (key, value)
    return value


def free_meshes() -> None:
    _MESHES.clear()
    _READ_AT.clear()
    note_everything_changed()


def free_devices() -> None:
    for device in _DEVICES.values():
        device.free()
    _DEVICES.clear()
    try:
        from .gpu import shaders
    except ImportError:  # pragma: no cover
        return
    shaders.free_shaders()
