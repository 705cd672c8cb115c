"""The bake (README › The bake): the full pass sequence from the scene camera at the render
resolution, as arrays for scripts, as a multilayer OpenEXR and as Image datablocks.

    from bl_ext.user_default.stencil_passes.addon import bake
    result = bake.bake_frame(bpy.context.scene)            # arrays, row 0 = top
    bake.write_exr(result, "//masks/frame_0001.exr")       # Blender-readable multilayer
    bake.update_images(result)                              # "Stencil Mask", "Stencil Shadow"

Buffers:
- ``color`` (H, W, 4) float32, scene-linear RGBA after the last pass;
- ``depth`` (H, W) float32 in Blender's Z-pass convention: distance from the camera
  along its viewing axis in scene units, 1e10 where nothing was drawn;
- ``mirror_mask`` (H, W) uint32: on each pixel where a mirror's front is visible, that
  mirror's index (1, 2, ... in ``mirrors`` order, the sidebar's), else 0; taken from the
  stencil right after each mirror's marking pass (level 0 → 1);
- ``shadow_mask`` (H, W) uint32: bit i set where light ``lights[i]``'s planar shadow
  darkened the pixel, seen directly or in a mirror (the stencil change of each shadow
  pass: every darkened pixel is darkened exactly once);
- ``per_pass``: with ``per_pass=True``, (colour, depth, raw stencil) after every pass.

With MSAA (the scene's Sidebar › MSAA, ``sample_count``), ``color`` is the resolve (the
mean of the samples); ``depth``, both masks and the raw stencil are sample 0's.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import ExtractedScene, SceneError, extract_scene
from .core.passes import (
    LEVEL_MASK,
    SHADOWED_BIT,
    DrawPass,
    Pass,
    PassKind,
    run_passes,
    scissor_pixels,
    screen_footprint,
    stencil_passes,
)

__all__ = ["BACKGROUND_Z", "BakeResult", "bake_frame", "blender_z", "frame_path", "pass_layer_name",
           "update_images", "write_exr"]

BACKGROUND_Z = 1.0e10  # what Blender's Z pass holds where no surface is
MASK_IMAGE = "Stencil Mask"
SHADOW_IMAGE = "Stencil Shadow"


Rect = tuple[int, int, int, int]  # (left, top, right, bottom) pixels, row 0 = top

@dataclass
class BakeResult:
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
    per_pass: list[tuple[int, Pass, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    sample_count: int = 1  # MSAA: color is the resolve, depth and the masks sample 0's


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


def pass_layer_name(index: int, p: Pass) -> str:
    """``Pass03_mirror_mark_Mirror``: an EXR layer name (no dots, which separate the
    layer, pass and channel parts of a multilayer channel name)."""
    label = re.sub(r"[^A-Za-z0-9_\-]+", "_", p.label).strip("_")
    return f"Pass{index:02d}_{label}"


def _resolution(scene: bpy.types.Scene) -> tuple[int, int]:
    pct = scene.render.resolution_percentage / 100.0
    return max(1, round(scene.render.resolution_x * pct)), max(1, round(scene.render.resolution_y * pct))


def _check_gpu_size(width: int, height: int) -> None:
    from .gpu.context import ensure_gpu

    ensure_gpu()
    import gpu

    limit = int(gpu.capabilities.max_texture_size_get())
    if width > limit or height > limit:
        raise SceneError(f"Resolution {width}×{height} exceeds the GPU's maximum texture size {limit}: "
                         "lower the resolution (or its %) in Output Properties, or bake with the reference device")


def bake_frame(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer | None = None, *,
               per_pass: bool = False, executor: str = "GPU", sample_count: int | None = None) -> BakeResult:
    """Bake the current frame of ``scene`` (see the module docstring for the buffers);
    ``sample_count``: MSAA samples per pixel (default the scene's MSAA setting).

    Raises ``SceneError`` (a message naming the object or setting and the fix) for a
    scene without camera or rig, or a resolution the GPU cannot hold.
    """
    from .render import sequence_options

    executor = executor.upper()
    if executor not in ("GPU", "REFERENCE"):
        raise ValueError(f"executor must be 'GPU' or 'REFERENCE', got {executor!r}")
    view_layer = view_layer or scene.view_layers[0]
    if scene.camera is None:
        raise SceneError(f"Scene '{scene.name}' has no camera: add one and make it active (the bake "
                         "renders from the scene camera)")
    width, height = _resolution(scene)
    if executor == "GPU":
        _check_gpu_size(width, height)
    started = time.perf_counter()
    with bpy.context.temp_override(scene=scene, view_layer=view_layer):
        depsgraph = bpy.context.evaluated_depsgraph_get()
    extracted: ExtractedScene = extract_scene(scene, view_layer, depsgraph, width, height)
    if not extracted.mirrors and not extracted.receivers:
        raise SceneError(f"Nothing to bake in scene '{scene.name}': it has no mirror and no shadow receiver "
                         "(select a mirror and the objects it reflects, then Add Mirror)")
    passes = stencil_passes(extracted.scene, extracted.geometry, extracted.mirrors, extracted.casters,
                            extracted.receivers, sequence_options(scene))
    result = run_sequence(scene, extracted, passes, width, height, executor=executor, per_pass=per_pass,
                          sample_count=sample_count)
    result.layer = view_layer.name
    result.seconds = time.perf_counter() - started
    return result


def run_sequence(scene: bpy.types.Scene, extracted: ExtractedScene, passes: list[Pass], width: int, height: int, *,
                 executor: str = "GPU", per_pass: bool = False,
                 after_pass: Callable[[int, Pass, object], None] | None = None, depth: bool = True,
                 color_box: Callable[[npt.NDArray[np.uint32], npt.NDArray[np.uint32], Rect | None], Rect | None]
                 | None = None, sample_count: int | None = None) -> BakeResult:
    """Execute ``passes`` and collect the bake's buffers: colour, Blender Z, the mirror
    mask (after each level-0 mark), the per-light shadow bits (after each shadow pass);
    ``after_pass`` sees every pass too (the composite's extra masks, the stencil view).
    ``color_box(mirror_mask, shadow_mask, box)``: the box (left, top, right, bottom)
    whose colour is wanted, None for none, given the box that holds every nonzero mask
    pixel (None: none); only it is read back, the rest of ``color`` is zero (the
    composite). ``sample_count``: MSAA samples (default the scene's render setting)."""
    settings = getattr(scene, "stencil_passes", None)
    depth_format = settings.depth_format if settings is not None else "D24_UNORM_S8_UINT"
    color_format = str(getattr(settings, "color_format", "R32G32B32A32_FLOAT"))
    from . import runtime
    from .render import scene_sample_count

    # With MSAA, colour is the resolve; depth, stencil and so both masks are sample 0's.
    sample_count = sample_count or scene_sample_count(scene)
    device = runtime.sequence_device(executor, passes, width, height, depth_format, color_format, sample_count)
    lights = [light.name for light in extracted.scene.lights]
    light_bit = {name: i for i, name in enumerate(lights) if i < 32}
    mirror_mask = np.zeros((height, width), dtype=np.uint32)
    shadow_mask = np.zeros((height, width), dtype=np.uint32)
    snapshots: list[tuple[int, Pass, np.ndarray, np.ndarray, np.ndarray]] = []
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
            shadow_mask[top:bottom, left:right][darkened] |= np.uint32(1 << light_bit[p.light])

    run_passes(device, extracted.scene, passes, after)
    if color_box is not None:
        color = np.zeros((height, width, 4), dtype=np.float32)
        rect = color_box(mirror_mask, shadow_mask, union_rect(mask_box))
        if rect is not None:
            left, top, right, bottom = rect
            read = getattr(device, "read_color", None)
            color[top:bottom, left:right] = read(rect) if read is not None else device.color[top:bottom, left:right]
    else:
        color = device.color if executor == "GPU" else device.color.copy()  # the GPU's is a fresh read-back
    z = blender_z(device.depth, projection) if depth else np.zeros((0, 0), dtype=np.float32)
    return BakeResult(color, z, mirror_mask, shadow_mask, list(extracted.mirror_objects), lights,
                      passes, "ViewLayer", executor, 0.0, snapshots, sample_count)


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


def write_exr(result: BakeResult, filepath: str) -> str:
    """Write the bake as a multilayer EXR Blender opens with Combined, Depth, Stencil and
    Shadow passes in the view layer's layer (and one layer per pass with ``per_pass``).
    ``//`` is relative to the .blend; folders are created; the write is atomic. Returns
    the absolute path written."""
    from . import exr

    path = bpy.path.abspath(filepath) if filepath.startswith("//") else filepath
    if not path.lower().endswith(".exr"):
        raise SceneError(f"Bake path '{filepath}' does not end in .exr: the bake is an OpenEXR file")
    channels: dict[str, np.ndarray] = {}

    def layer(name: str, color: np.ndarray | None, depth: np.ndarray, stencil: np.ndarray,
              stencil_pass: str = "Stencil") -> None:
        if color is not None:
            for i, c in enumerate("RGBA"):
                channels[f"{name}.Combined.{c}"] = np.ascontiguousarray(color[..., i], dtype=np.float32)
        channels[f"{name}.Depth.Z"] = np.ascontiguousarray(depth, dtype=np.float32)
        channels[f"{name}.{stencil_pass}.X"] = np.ascontiguousarray(stencil, dtype=np.uint32)

    layer(result.layer, result.color, result.depth, result.mirror_mask)
    channels[f"{result.layer}.Shadow.X"] = np.ascontiguousarray(result.shadow_mask, dtype=np.uint32)
    for index, p, color, depth, stencil in result.per_pass:
        layer(pass_layer_name(index, p), color, depth, stencil)
    # How to read the file without this code: the MSAA count and the per-pixel rule.
    attributes = {"stencilPasses/sampleCount": str(result.sample_count),
                  "stencilPasses/perPixel": "Combined: the resolve (mean of the samples); Depth, Stencil, Shadow: "
                                            "sample 0"}
    try:
        exr.write_channels(path, channels, attributes)
    except OSError as exc:
        raise SceneError(f"Cannot write the bake to '{path}': {exc.strerror or exc}: choose a folder "
                         "you can write to") from None
    return path


def _image(name: str, width: int, height: int) -> bpy.types.Image:
    image = bpy.data.images.get(name)
    if image is not None and (image.source != "GENERATED" or not image.is_float):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, width, height, alpha=True, float_buffer=True)
    elif tuple(image.size) != (width, height):
        image.scale(width, height)
    image.colorspace_settings.name = "Non-Color"  # values, not colours: never transformed
    return image


def update_images(result: BakeResult) -> tuple[str, str]:
    """Fill the Image datablocks ``Stencil Mask`` (the mirror mask as float values 1.0,
    2.0, ...: the compositor's ID Mask node picks one mirror) and ``Stencil Shadow``
    (the shadow bits as float values). Returns their names."""
    height, width = result.mirror_mask.shape
    for name, values in ((MASK_IMAGE, result.mirror_mask), (SHADOW_IMAGE, result.shadow_mask)):
        image = _image(name, width, height)
        rgba = np.ones((height, width, 4), dtype=np.float32)
        rgba[..., :3] = values[::-1, :, None]  # Blender images store the bottom row first
        image.pixels.foreach_set(rgba.ravel())
        image.update()
    return MASK_IMAGE, SHADOW_IMAGE


def progress_line(text: str) -> None:
    """A console line in background mode (the UI shows reports instead)."""
    if bpy.app.background:
        sys.stdout.write(f"Stencil Passes: {text}\n")
        sys.stdout.flush()


def frame_path(filepath: str, scene: bpy.types.Scene) -> str:
    """The bake's file for the current frame: "" → the scene's output folder +
    ``stencil_mask_####.exr``; every run of ``#`` becomes the zero-padded frame number."""
    path = filepath or bpy.path.abspath(scene.render.filepath)
    if not filepath:
        import os

        folder = path if path.endswith(("/", "\\")) or os.path.isdir(path) else os.path.dirname(path)
        path = os.path.join(folder or ".", "stencil_mask_####.exr")
    frame = scene.frame_current
    return re.sub(r"#+", lambda m: f"{frame:0{len(m.group(0))}d}", path)
