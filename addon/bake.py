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
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import SceneError
from .core.output_paths import frame_path as output_frame_path
from .core.passes import Pass
from .frame import BACKGROUND_Z, FrameResult, blender_z, frame_settings

Array = npt.NDArray[Any]  # an array of any dtype

# The frame pipeline's helpers (run_sequence, pass_rect, ...) live in ``addon.frame``;
# the bake keeps its public names (``BACKGROUND_Z``, ``blender_z``) from there.
__all__ = ["BACKGROUND_Z", "BakeResult", "bake_frame", "blender_z", "frame_path", "pass_layer_name",
           "update_images", "write_exr"]

MASK_IMAGE = "Stencil Mask"
SHADOW_IMAGE = "Stencil Shadow"
BakeResult = FrameResult  # the bake's buffers are the frame pipeline's
OTHER_IMAGE_EXTENSIONS = frozenset({".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".tga", ".hdr", ".webp", ".jp2"})


def pass_layer_name(index: int, p: Pass) -> str:
    """``Pass03_mirror_mark_Mirror``: an EXR layer name (no dots, which separate the
    layer, pass and channel parts of a multilayer channel name)."""
    label = re.sub(r"[^A-Za-z0-9_\-]+", "_", p.label).strip("_")
    return f"Pass{index:02d}_{label}"


def bake_frame(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer | None = None, *,
               per_pass: bool = False, executor: str = "GPU", sample_count: int | None = None) -> BakeResult:
    """Bake the current frame of ``scene`` (see the module docstring for the buffers);
    ``sample_count``: MSAA samples per pixel (default the scene's MSAA setting).

    The frame goes through Blender's render pipeline with the Stencil Passes engine
    (whatever the scene's engine is; it is set back afterwards), so it is evaluated
    as F12 evaluates it (render levels and visibility) and lines up pixel for pixel
    with F12 of the same frame (Render Region and Crop included).

    Raises ``SceneError`` (a message naming the object or setting and the fix) for a
    scene without camera or rig, or a resolution the GPU cannot hold.
    """
    from .engine import Capture, render_captured
    from .frame import check_camera

    view_layer = view_layer or scene.view_layers[0]
    check_camera(scene)
    settings = frame_settings(scene, executor=executor, sample_count=sample_count)
    return render_captured(scene, view_layer, Capture(scene.name, view_layer.name, settings, per_pass=per_pass,
                                                      require_rig=True, write_result=False))


def write_exr(result: BakeResult, filepath: str) -> str:
    """Write the bake as a multilayer EXR Blender opens with Combined, Depth, Stencil and
    Shadow passes in the view layer's layer (and one layer per pass with ``per_pass``).
    ``//`` is relative to the .blend; folders are created; the write is atomic. Returns
    the absolute path written."""
    from . import exr

    path = bpy.path.abspath(filepath) if filepath.startswith("//") else filepath
    if not path.lower().endswith(".exr"):
        raise SceneError(f"Bake path '{filepath}' does not end in .exr: the bake is an OpenEXR file")
    channels: dict[str, Array] = {}

    def layer(name: str, color: Array | None, depth: Array, stencil: Array,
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
    elif tuple(image.size) != (width, height) or len(image.pixels) != width * height * 4:
        # A generated image takes its size from its generator settings (``scale`` may
        # leave the pixel buffer at the old size until the image is reloaded).
        image.generated_width, image.generated_height = width, height
        if len(image.pixels) != width * height * 4:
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
    """The bake's file for the current frame, by the rules of Blender's output paths
    (``core.output_paths``): the last run of ``#`` is the zero-padded frame number (none:
    4 digits appended), ``//`` is the .blend's folder, ``~`` the home folder, ``.exr``
    appended once. "" → ``stencil_mask_####.exr`` in the scene's output folder."""
    import os

    extension = os.path.splitext(filepath)[1].lower()
    if extension in OTHER_IMAGE_EXTENSIONS:
        raise SceneError(f"Bake path '{filepath}' does not end in .exr: the bake is an OpenEXR file")
    if not filepath:
        base = bpy.path.abspath(scene.render.filepath)
        folder = base if base.endswith(("/", "\\")) or os.path.isdir(base) else os.path.dirname(base)
        filepath = os.path.join(folder or bpy.path.abspath("//") or ".", "stencil_mask_####.exr")
    return output_frame_path(bpy.path.abspath(filepath), scene.frame_current, ".exr")
