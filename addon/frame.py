"""The one frame pipeline: settings → depsgraph → extraction → passes → device →
collectors. The render engine (F12, animations, ``blender -b``), the bake and the
viewport composite are thin callers of ``run_frame``; they differ only in the depsgraph
they pass (a render's, or the viewport's), the camera and what they collect.

Collected (``FrameResult``, row 0 = top): colour, Blender Z, the mirror mask (each
visible mirror's index, from the stencil right after its marking pass), the per-light
shadow bits (the stencil change of each shadow pass), optionally every pass's colour,
depth and raw stencil, and anything an ``after_pass`` callback takes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import ExtractedScene, SceneError, extract_scene
from .core.passes import (
    LEVEL_MASK,
    SHADOWED_BIT,
    ClearPass,
    DrawPass,
    Pass,
    PassKind,
    SequenceOptions,
    run_passes,
    scissor_pixels,
    screen_footprint,
    stencil_passes,
)
from .core.shading import Camera

Array = npt.NDArray[Any]  # an array of any dtype

__all__ = ["BACKGROUND_Z", "FrameResult", "FrameSettings", "Rect", "blender_z", "frame_settings", "run_frame",
           "run_sequence"]

BACKGROUND_Z = 1.0e10  # what Blender's Z pass holds where no surface is
Rect = tuple[int, int, int, int]  # (left, top, right, bottom) pixels, row 0 = top
Progress = Callable[[int, int, Pass], None]  # (passes done, total, the pass): may raise to stop


@dataclass
class FrameResult:
    color: npt.NDArray[np.float32]
    depth: npt.NDArray[np.float32]
    mirror_mask: npt.NDArray[np.uint32]
    shadow_mask: npt.NDArray[np.uint32]
    mirrors: list[str]
    lights: list[str]
    passes: list[Pass]
    layer: str
    executor: str
    seconds: float
    per_pass: list[tuple[int, Pass, Array, Array, Array]] = field(default_factory=list)
    sample_count: int = 1  # MSAA: color is the resolve, depth and the masks sample 0's
    receivers: int = 0  # shadow receivers in the frame
    warnings: list[str] = field(default_factory=list)
    stencil: npt.NDArray[np.uint8] | None = None  # with ``raw``: the stencil after the last pass
    raw_depth: npt.NDArray[np.float32] | None = None  # with ``raw``: the device depth in [0, 1]
    device: object = None  # the device that ran it (the viewport draws its colour texture)
    mask_box: Rect | None = None  # holds every nonzero pixel of both masks (None: both are zero)


@dataclass(frozen=True)
class FrameSettings:
    """How a frame is executed (the scene's Stencil Passes settings by default)."""

    executor: str = "GPU"
    depth_format: str = "D24_UNORM_S8_UINT"
    color_format: str = "R32G32B32A32_FLOAT"
    sample_count: int = 1
    options: SequenceOptions = field(default_factory=SequenceOptions)


def scene_sample_count(scene: bpy.types.Scene, viewport: bool = False) -> int:
    """The scene's MSAA samples per pixel for renders and bakes (or the viewport
    composite's), 1 without the extension's settings."""
    s = getattr(scene, "stencil_passes", None)
    name = "viewport_sample_count" if viewport else "sample_count"
    return int(getattr(s, name, "1")) if s is not None else 1


def sequence_options(scene: bpy.types.Scene) -> SequenceOptions:
    """The scene's Stencil Passes settings as ``SequenceOptions`` (defaults without them)."""
    s = getattr(scene, "stencil_passes", None)
    if s is None:
        return SequenceOptions()
    if getattr(s, "book_sequence", False):
        return SequenceOptions.classic()
    teaching: dict[str, Any] = {name: bool(getattr(s, name)) for name in (
        "use_stencil", "flip_winding", "shadow_lift", "prevent_double_blend", "two_sided_mirrors") if hasattr(s, name)}
    return SequenceOptions(
        **teaching,
        clip_at_mirror=s.clip_at_mirror,
        confine_to_receiver=s.confine_to_receiver,
        no_anti_shadows=s.no_anti_shadows,
        shadows_in_mirrors=s.shadows_in_mirrors,
        mirror_depth=int(s.mirror_depth),
        shadow_color=(0.0, 0.0, 0.0, float(s.shadow_alpha)),
        shadow_offset=float(s.shadow_offset),
    )


def frame_settings(scene: bpy.types.Scene, *, viewport: bool = False, executor: str | None = None,
                   depth_format: str | None = None, color_format: str | None = None,
                   sample_count: int | None = None, options: SequenceOptions | None = None) -> FrameSettings:
    """The scene's settings, each overridable; ``viewport``: the composite's MSAA count."""
    s = getattr(scene, "stencil_passes", None)
    executor = (executor or (s.executor if s is not None else "GPU")).upper()
    if executor not in ("GPU", "REFERENCE"):
        raise ValueError(f"executor must be 'GPU' or 'REFERENCE', got {executor!r}")
    return FrameSettings(
        executor,
        depth_format or (s.depth_format if s is not None else "D24_UNORM_S8_UINT"),
        color_format or str(getattr(s, "color_format", "R32G32B32A32_FLOAT")),
        int(sample_count or scene_sample_count(scene, viewport)),
        options or sequence_options(scene),
    )


def check_camera(scene: bpy.types.Scene) -> None:
    """A scene camera the passes can draw from, or a ``SceneError`` saying what to do."""
    cam = scene.camera
    if cam is None:
        raise SceneError(f"Scene '{scene.name}' has no camera: add one and make it active (Stencil Passes "
                         "renders from the scene camera)")
    if cam.type != "CAMERA":
        raise SceneError(f"The active camera '{cam.name}' of scene '{scene.name}' is a {cam.type.lower()}, not a "
                         "camera: make a camera object the scene camera")
    if cam.data.type == "PANO":
        raise SceneError(f"Camera '{cam.name}' is panoramic: the stencil passes rasterize one plane projection; "
                         "set its Type to Perspective or Orthographic")


def check_gpu_size(width: int, height: int) -> None:
    """The GPU can hold a ``width`` × ``height`` target, else a ``SceneError`` naming the limit."""
    from .gpu.context import ensure_gpu

    ensure_gpu()
    import gpu

    limit = int(gpu.capabilities.max_texture_size_get())
    if width > limit or height > limit:
        raise SceneError(f"Resolution {width}×{height} exceeds the GPU's maximum texture size {limit}: "
                         "lower the resolution (or its %) in Output Properties, or use the reference device")


_WARNED: set[str] = set()  # fallback reasons already said in this process


def trusted_settings(settings: FrameSettings) -> tuple[FrameSettings, str]:
    """``settings`` with the reference device instead of the GPU where the GPU must not
    be used, and why: no GPU here (decided without touching it: ``gpu_probe``), or the
    self-test failed every path configuration on this GPU and driver. The self-test
    runs here once per new GPU and driver, quietly. The reason is given once."""
    if settings.executor != "GPU":
        return settings, ""
    from . import gpu_probe

    if not gpu_probe.gpu_available():
        reason = "no GPU here (EGL/OpenGL could not start)"
    else:
        from .gpu import caps, selftest

        selftest.ensure_tested()
        if caps.trusted():
            return settings, ""
        reason = f"the GPU self-test failed every path on {caps.probed().renderer} (see {selftest.report_path()})"
    message = "" if reason in _WARNED else f"Stencil Passes: {reason}: rendering on the reference device, exact but slower"
    _WARNED.add(reason)
    return replace(settings, executor="REFERENCE"), message


def run_frame(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, depsgraph: bpy.types.Depsgraph,
              width: int, height: int, settings: FrameSettings, *, camera: Camera | None = None,
              viewport: bpy.types.SpaceView3D | None = None, skip_bad: bool = False,
              extend: Callable[[ExtractedScene, list[Pass]], list[Pass]] | None = None,
              per_pass: bool = False, after_pass: Callable[[int, Pass, object], None] | None = None,
              depth: bool = True, color_box: ColorBox | None = None, progress: Progress | None = None,
              require_rig: bool = False, raw: bool = False, color_out: Array | None = None) -> FrameResult:
    """One frame of ``scene``'s ``view_layer`` as ``depsgraph`` evaluates it (a render
    depsgraph for renders and bakes, the viewport's for the composite), from the scene
    camera or ``camera``. ``extend(extracted, passes)``: passes appended to the
    sequence (the composite's masks). ``progress(done, total, pass)`` after every pass
    (raise to stop). ``require_rig``: refuse a scene without mirror and receiver (the
    bake). ``color_out``: a (height, width, 4) float32 array the colour is read into (a
    renderer's buffer reused frame after frame: a fresh 1080p array costs page faults).
    Raises ``SceneError`` naming the object or setting and the fix."""
    import time

    started = time.perf_counter()
    if camera is None:
        check_camera(scene)
    settings, fallback = trusted_settings(settings)
    if settings.executor == "GPU":
        check_gpu_size(width, height)
    extracted = extract_scene(scene, view_layer, depsgraph, width, height, camera=camera, viewport=viewport,
                              skip_bad=skip_bad)
    if require_rig and not extracted.mirrors and not extracted.receivers:
        raise SceneError(f"Nothing to bake in scene '{scene.name}': it has no mirror and no shadow receiver "
                         "(select a mirror and the objects it reflects, then Add Mirror)")
    passes = stencil_passes(extracted.scene, extracted.geometry, extracted.mirrors, extracted.casters,
                            extracted.receivers, settings.options, holdout=extracted.holdout)
    if camera is None and scene.render.film_transparent and passes and isinstance(passes[0], ClearPass):
        # Film › Transparent: the background seen by the camera is (0, 0, 0, 0), as in
        # Blender's engines; the world seen in a mirror stays opaque (as Cycles' alpha).
        passes[0] = replace(passes[0], color=(0.0, 0.0, 0.0, 0.0))
        passes = [p for p in passes if not (getattr(p, "kind", None) == PassKind.SKY and getattr(p, "level", 1) == 0)]
    if extend is not None:
        passes += extend(extracted, passes)
    hook = after_pass
    if progress is not None:
        total = len(passes)

        def hook(index: int, p: Pass, dev: object) -> None:
            if after_pass is not None:
                after_pass(index, p, dev)
            progress(index + 1, total, p)

    result = run_sequence(scene, extracted, passes, width, height, settings=settings, per_pass=per_pass,
                          after_pass=hook, depth=depth, color_box=color_box, raw=raw, color_out=color_out)
    result.layer = view_layer.name
    result.receivers = len(extracted.receivers)
    result.warnings = list(extracted.warnings) + ([fallback] if fallback else [])
    result.seconds = time.perf_counter() - started
    return result


ColorBox = Callable[[npt.NDArray[np.uint32], npt.NDArray[np.uint32], "Rect | None"], "Rect | None"]


def blender_z(depth: npt.ArrayLike, projection: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """D3D depth in [0, 1] → distance along the camera axis (Blender's Z pass).

    With the D3D projection P (camera space → clip, z in [0, w]), a view-space point at
    z_v < 0 stores d = (P22 z_v + P23) / (P32 z_v + P33); solved for z_v,
    Z = −z_v = (d P33 − P23) / (d P32 − P22). Works for perspective and orthographic
    cameras. Depth 1 (the clear value) is the background: 1e10 as in Blender. float32
    arithmetic (the stored depth is float32 or 24-bit): a few ms at 1080p.
    """
    d = np.asarray(depth, dtype=np.float32)
    p = np.asarray(projection, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        if p[3, 2] != 0.0 and p[3, 3] == 0.0:  # perspective: Z = P23 / (d·(−P32) + P22)
            z = np.float32(p[2, 3]) / (d * np.float32(-p[3, 2]) + np.float32(p[2, 2]))
        else:
            z = (d * np.float32(p[3, 3]) - np.float32(p[2, 3])) / (d * np.float32(p[3, 2]) - np.float32(p[2, 2]))
    z = np.asarray(z, dtype=np.float32)
    np.copyto(z, np.float32(BACKGROUND_Z), where=d >= 1.0)
    return z


def run_sequence(scene: bpy.types.Scene, extracted: ExtractedScene, passes: list[Pass], width: int, height: int, *,
                 settings: FrameSettings | None = None, per_pass: bool = False,
                 after_pass: Callable[[int, Pass, object], None] | None = None, depth: bool = True,
                 color_box: ColorBox | None = None, raw: bool = False,
                 color_out: Array | None = None) -> FrameResult:
    """Execute ``passes`` and collect the frame's buffers: colour, Blender Z, the mirror
    mask (after each level-0 mark), the per-light shadow bits (after each shadow pass);
    ``after_pass`` sees every pass too (the composite's extra masks, the stencil view).
    ``color_box(mirror_mask, shadow_mask, box)``: the box (left, top, right, bottom)
    whose colour is wanted, None for none, given the box that holds every nonzero mask
    pixel (None: none); only it is read back, the rest of ``color`` is zero (the
    composite). ``settings``: the executor and formats (default the scene's); ``raw``:
    also the device's final depth ([0, 1]) and stencil (sample 0's); ``color_out``: the
    array the colour is read into (``run_frame``)."""
    from . import runtime

    settings = settings or frame_settings(scene)
    executor = settings.executor
    # With MSAA, colour is the resolve; depth, stencil and so both masks are sample 0's.
    sample_count = settings.sample_count
    device = runtime.sequence_device(executor, passes, width, height, settings.depth_format, settings.color_format,
                                     sample_count)
    lights = [light.name for light in extracted.scene.lights]
    light_bit = {name: i for i, name in enumerate(lights) if i < 32}
    mirror_mask = np.zeros((height, width), dtype=np.uint32)
    shadow_mask = np.zeros((height, width), dtype=np.uint32)
    snapshots: list[tuple[int, Pass, Array, Array, Array]] = []
    projection = extracted.scene.camera.projection
    # Read-backs only where the masks need them (a mark at level 0, a shadow pass).
    needs_stencil = {PassKind.MARK, PassKind.SHADOW}
    mask_box: list[Rect] = []  # where the masks may be nonzero

    def after(index: int, p: Pass, dev: object) -> None:
        if per_pass:
            snapshots.append((index, p, dev.color.copy(), blender_z(dev.depth, projection),  # type: ignore[attr-defined]
                              dev.stencil.copy()))  # type: ignore[attr-defined]
        if after_pass is not None:
            after_pass(index, p, dev)
        if not isinstance(p, DrawPass) or p.kind not in needs_stencil:
            return
        is_mark = p.kind == PassKind.MARK and p.level == 0 and bool(p.chain)
        if not is_mark and not (p.kind == PassKind.SHADOW and p.light in light_bit):
            return
        if not is_mark and p.pso.depth_stencil.stencil_write_mask == 0:
            return  # the no-double-blend teaching mode: no stencil record of the shadow
        rect = pass_rect(extracted, p, width, height)
        left, top, right, bottom = rect
        mask_box.append(rect)
        stencil = read_stencil(dev, rect)
        if is_mark:
            region = mirror_mask[top:bottom, left:right]
            region[((stencil & LEVEL_MASK) == 1) & (region == 0)] = extracted.mirror_index(p.chain[-1])
        else:
            if p.pso.depth_stencil.stencil_write_mask == SHADOWED_BIT:
                darkened = (stencil & SHADOWED_BIT) != 0
            else:  # the textbook pass: EQUAL 0 / INCR over the whole stencil, level 0
                darkened = stencil != 0
            shadow_mask[top:bottom, left:right][darkened] |= np.uint32(1 << light_bit[str(p.light)])

    run_passes(device, extracted.scene, passes, after)
    if color_box is not None:
        color = np.zeros((height, width, 4), dtype=np.float32)
        rect = color_box(mirror_mask, shadow_mask, union_rect(mask_box))
        if rect is not None:
            left, top, right, bottom = rect
            read = getattr(device, "read_color", None)
            color[top:bottom, left:right] = read(rect) if read is not None else device.color[top:bottom, left:right]
    elif color_out is not None:
        if executor == "GPU":
            color = device.read_color((0, 0, width, height), out=color_out)
        else:
            np.copyto(color_out, device.color)
            color = color_out
    else:
        color = device.color if executor == "GPU" else device.color.copy()  # the GPU's is a fresh read-back
    device_depth = device.depth if depth or raw else np.zeros((0, 0), dtype=np.float32)
    z = blender_z(device_depth, projection) if depth else np.zeros((0, 0), dtype=np.float32)
    result = FrameResult(color, z, mirror_mask, shadow_mask, list(extracted.mirror_objects), lights,
                         passes, "ViewLayer", executor, 0.0, snapshots, sample_count)
    result.device = device
    result.mask_box = union_rect(mask_box)
    if raw:
        result.raw_depth = np.array(device_depth, dtype=np.float32)
        result.stencil = np.array(device.stencil, dtype=np.uint8)
    return result


def union_rect(rects: list[Rect]) -> Rect | None:
    """The box holding every rect (None for none)."""
    if not rects:
        return None
    return (min(r[0] for r in rects), min(r[1] for r in rects), max(r[2] for r in rects), max(r[3] for r in rects))


def nonzero_box(mask: npt.NDArray[np.bool_], within: Rect) -> Rect | None:
    """The tight box of ``mask``'s True pixels inside ``within`` (None if none)."""
    left, top, right, bottom = within
    part = mask[top:bottom, left:right]
    rows, cols = np.flatnonzero(part.any(axis=1)), np.flatnonzero(part.any(axis=0))
    if rows.size == 0:
        return None
    return (left + int(cols[0]), top + int(rows[0]), left + int(cols[-1]) + 1, top + int(rows[-1]) + 1)


def pass_rect(extracted: ExtractedScene, p: DrawPass, width: int, height: int) -> tuple[int, int, int, int]:
    """The pixel rectangle a pass can have touched: its scissor, or the screen box of
    what it drew (the whole target when there is no such bound)."""
    box = p.scissor if p.scissor is not None else screen_footprint(extracted.scene, p.geometry, p.matrix)
    return scissor_pixels(box, width, height) or (0, 0, width, height)


def read_stencil(dev: object, rect: tuple[int, int, int, int]) -> npt.NDArray[np.uint8]:
    """The device's stencil inside ``rect`` (a small read-back on the GPU)."""
    left, top, right, bottom = rect
    read = getattr(dev, "read_stencil", None)
    if read is not None:
        return read(rect)  # type: ignore[no-any-return]
    return dev.stencil[top:bottom, left:right]  # type: ignore[attr-defined, no-any-return]


