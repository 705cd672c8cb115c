"""Process-wide caches, freed on unregister and before a file loads:

- GPU devices by (size, depth format);
- evaluated meshes read from Blender, by object name. An entry is reused only while
  the change tracker (``addon.handlers``: depsgraph updates, frame changes) has seen no
  change to that object and its cheap fingerprint (evaluated mesh, sizes, matrix) still
  matches. Without the tracker (handlers not registered) nothing is cached.

No Blender ID is held here: objects are known by name.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence
from typing import Any, TypeVar

T = TypeVar("T")

# (width, height, depth format, colour format, samples, GPU context, DriverCaps choices)
_DEVICES: dict[tuple[Any, ...], Any] = {}
# (object name, render evaluation) -> ((key, matrix), reading)
_MESHES: dict[tuple[str, bool], tuple[tuple[Hashable, Hashable], Any]] = {}
_OBJECT_STAMPS: dict[str, int] = {}
_READ_AT: dict[str, tuple[int, float]] = {}  # the frame meshes were last read at, per scene
_generation = 0
revision = 0  # bumped by every change the tracker sees: the composite's cache key
last_viewport_error = ""  # the composite's last bad-input message, for the sidebar
stencil_legend: list[tuple[int, tuple[float, float, float], int]] = []  # the stencil view's values present
stencil_view_note = ""  # why the stencil view shows something else than asked
tracking = False  # set while the change handlers are registered
mesh_cache_hits = 0
mesh_cache_misses = 0
mesh_cache_moves = 0  # cached meshes moved to a new transform instead of read again


# Which GPU context devices are made in: a render engine's own ("render") or the one
# drawing windows and offscreens ("draw"). Framebuffers and vertex arrays belong to the
# context they were made in, so each keeps its own devices.
gpu_context = "draw"

MAX_DEVICES = 3  # a 1080p device holds ~75 MB: keep the latest few sizes
MAX_PLANES = 8  # and at most this many sample planes in all (an 8x MSAA device is 8)


def pooled_device(width: int, height: int, depth_format: str = "D24_UNORM_S8_UINT",
                  color_format: str = "R32G32B32A32_FLOAT", sample_count: int = 1,
                  context: str | None = None) -> Any:
    """The pooled ``GPUDevice`` of these settings as the last render left it, or None;
    ``context``: of that GPU context only (default: a render's first, then the draw one)."""
    for tag in (context,) if context else ("render", "draw"):
        for key in reversed(_DEVICES):  # the most recently used first
            if key[:6] == (width, height, depth_format, color_format, sample_count, tag):
                return _DEVICES[key]
    return None


def gpu_device(width: int, height: int, depth_format: str, clear: bool = True,
               color_format: str = "R32G32B32A32_FLOAT", sample_count: int = 1) -> Any:
    """A ``GPUDevice`` of that size (reused between renders of one size), its counters
    reset; its buffers cleared too unless ``clear`` is False (the caller's first pass
    clears them anyway: a 1080p clear costs milliseconds on a software rasterizer).
    At most ``MAX_DEVICES`` are kept, holding at most ``MAX_PLANES`` sample planes in
    all (MSAA devices hold one per sample), the least recently used freed first."""
    from .gpu.caps import current
    from .gpu.executor import GPUDevice

    caps = current()
    key = (width, height, depth_format, color_format, sample_count, gpu_context, caps.choices)
    device = _DEVICES.pop(key, None)
    if device is None:
        planes = min(MAX_PLANES, caps.max_sample_planes)
        while _DEVICES and (len(_DEVICES) >= MAX_DEVICES
                            or sum(d.sample_count for d in _DEVICES.values()) + sample_count > planes):
            _DEVICES.pop(next(iter(_DEVICES))).free()
        device = GPUDevice(width, height, depth_format, color_format, sample_count, caps)
    else:
        device.reset(clear=clear)
    device.content_key = None  # what a caller left in it (the Rendered view's frame) is gone
    _DEVICES[key] = device  # most recently used last
    return device


def sequence_device(executor: str, passes: Sequence[Any], width: int, height: int, depth_format: str,
                    color_format: str = "R32G32B32A32_FLOAT", sample_count: int = 1) -> Any:
    """The device a pass sequence runs on: a pooled ``GPUDevice`` (not cleared when the
    sequence's first pass clears every buffer anyway: a 1080p clear costs milliseconds on
    a software rasterizer) or a new ``ReferenceDevice``; ``sample_count`` samples per
    pixel (MSAA)."""
    if executor != "GPU":
        from .core.raster import ReferenceDevice

        return ReferenceDevice(width, height, depth_format, color_format, sample_count)
    from .core.passes import ClearPass

    first = passes[0] if passes else None
    whole_clear = (isinstance(first, ClearPass) and first.color is not None and first.depth
                   and first.stencil and first.rects is None)
    return gpu_device(width, height, depth_format, clear=not whole_clear, color_format=color_format,
                      sample_count=sample_count)


def note_object_changed(name: str, geometry: bool = True) -> None:
    """Object ``name`` changed: its geometry (re-read it), or only its transform (its
    cached mesh is moved, not read again: ``cached_mesh``'s ``move``)."""
    global revision
    if geometry:
        _OBJECT_STAMPS[name] = _OBJECT_STAMPS.get(name, 0) + 1
    revision += 1


def note_everything_changed() -> None:
    global _generation, revision
    _generation += 1
    revision += 1


def note_any_change() -> None:
    """Something changed (a depsgraph update of any kind): cached composites are stale."""
    global revision
    revision += 1


def revision_key(scene: Any) -> tuple[int, int, float, bool]:
    """What a cached composite of ``scene`` is valid for (without the change tracker,
    nothing is cached: a fresh object each call)."""
    if not tracking:
        return (-1, id(object()), 0.0, False)  # never equal
    return (revision, int(scene.frame_current), float(scene.frame_subframe), True)


def note_frame(scene: str, frame: tuple[int, float], changed: list[tuple[str, bool]] | None = None) -> None:
    """The frame of scene ``scene`` is now ``frame``. ``changed``: the objects the frame
    change re-evaluated (from its depsgraph); only they are stale. Without that list,
    everything is, unless the cached meshes were read at that frame (a render re-sets
    the current frame)."""
    if _READ_AT.get(scene) == frame:
        return  # the meshes were read at this very frame (a render re-setting it)
    if changed is not None:
        for name, geometry in changed:
            note_object_changed(name, geometry)
        return
    _READ_AT.pop(scene, None)
    note_everything_changed()


def note_meshes_read(scene: str, frame: tuple[int, float]) -> None:
    """Meshes of scene ``scene`` are being read at ``frame``."""
    _READ_AT[scene] = frame


def cached_mesh(name: str, fingerprint: Hashable, build: Callable[[], T], matrix: Hashable = None,
                move: Callable[[T, Any, Any], T] | None = None, render: bool = False) -> T:
    """``build()``, or its earlier result for object ``name`` when its geometry did not
    change: as it was when ``matrix`` (the object's world matrix) is the same too, else
    ``move(value, old matrix, new matrix)`` (a moved object is not read again).
    ``render``: read from a render depsgraph (render levels), kept apart from the
    viewport's reading of the same object."""
    global mesh_cache_hits, mesh_cache_misses, mesh_cache_moves
    if not tracking:
        return build()
    # A render's reading is keyed by its content (``blender_scene._content_key``), which
    # no frame change or edit can leave stale; a viewport reading by the change tracker.
    key = (fingerprint, 0, 0) if render else (fingerprint, _generation, _OBJECT_STAMPS.get(name, 0))
    slot = (name, render)
    hit = _MESHES.get(slot)
    if hit is not None and hit[0][0] == key:
        if hit[0][1] == matrix:
            mesh_cache_hits += 1
            return hit[1]  # type: ignore[no-any-return]
        if move is not None:
            mesh_cache_moves += 1
            value = move(hit[1], hit[0][1], matrix)
            _MESHES[slot] = ((key, matrix), value)
            return value
    mesh_cache_misses += 1
    value = build()
    _MESHES[slot] = ((key, matrix), value)
    return value


def evict_missing(existing: set[str]) -> None:
    """Forget cached meshes of objects that no longer exist (deleted, renamed)."""
    for slot in [k for k in _MESHES if k[0] not in existing]:
        del _MESHES[slot]
        _OBJECT_STAMPS.pop(slot[0], None)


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
