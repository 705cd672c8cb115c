"""The Python API for scripted renders: render a frame through the stencil passes,
write PNG and OpenEXR. Works in the UI and in ``blender -b`` / the ``bpy`` module.

    from stencil_passes.addon import render          # or bl_ext.user_default.stencil_passes
    result = render.render_frame(bpy.context.scene)
    render.write_outputs(result, png="out/frame.png", exr="out/frame.exr")
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import ExtractedScene, SceneError, extract_scene
from .core.image_io import write_png
from .core.passes import ClearPass, Pass, SequenceOptions, run_passes, stencil_passes
from .core.raster import ReferenceDevice

__all__ = ["RenderResult", "SceneError", "render_frame", "render_frames", "sequence_options", "write_outputs"]


@dataclass
class RenderResult:
    """Buffers after the last pass (row 0 = top): linear RGBA float32, depth in [0, 1]
    (float32) and the 8-bit stencil; ``snapshots`` holds them after chosen passes."""

    color: npt.NDArray[np.float32]
    depth: npt.NDArray[np.float32]
    stencil: npt.NDArray[np.uint8]
    passes: list[Pass]
    executor: str
    seconds: float
    layer: str = "ViewLayer"
    snapshots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)


def sequence_options(scene: bpy.types.Scene) -> SequenceOptions:
    """The scene's Stencil Passes settings as ``SequenceOptions`` (defaults without them)."""
    s = getattr(scene, "stencil_passes", None)
    if s is None:
        return SequenceOptions()
    if getattr(s, "book_sequence", False):
        return SequenceOptions.classic()
    teaching = {name: bool(getattr(s, name)) for name in ("use_stencil", "flip_winding", "shadow_lift",
                                                           "prevent_double_blend", "two_sided_mirrors")
                if hasattr(s, name)}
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


def render_frame(
    scene: bpy.types.Scene,
    view_layer: bpy.types.ViewLayer | None = None,
    *,
    width: int | None = None,
    height: int | None = None,
    executor: str | None = None,
    depth_format: str | None = None,
    options: SequenceOptions | None = None,
    snapshot_passes: tuple[int, ...] = (),
) -> RenderResult:
    """Render the current frame of ``scene`` through the mirror and shadow passes.

    Size defaults to the scene's render resolution (with its percentage); ``executor``
    is "GPU" or "REFERENCE" (default: the scene setting). Raises ``SceneError`` with a
    message naming the object and the fix for bad input.
    """
    settings = getattr(scene, "stencil_passes", None)
    view_layer = view_layer or scene.view_layers[0]
    pct = scene.render.resolution_percentage / 100.0
    w = int(width or max(1, round(scene.render.resolution_x * pct)))
    h = int(height or max(1, round(scene.render.resolution_y * pct)))
    executor = (executor or (settings.executor if settings else "GPU")).upper()
    depth_format = depth_format or (settings.depth_format if settings else "D24_UNORM_S8_UINT")
    if executor not in ("GPU", "REFERENCE"):
        raise ValueError(f"executor must be 'GPU' or 'REFERENCE', got {executor!r}")
    options = options or sequence_options(scene)
    # An evaluated, up-to-date depsgraph (this also runs the change tracker's handler).
    if view_layer == bpy.context.view_layer:
        depsgraph = bpy.context.evaluated_depsgraph_get()
    else:
        depsgraph = view_layer.depsgraph
        depsgraph.update()
    extracted: ExtractedScene = extract_scene(scene, view_layer, depsgraph, w, h)
    passes = stencil_passes(
        extracted.scene, extracted.geometry, extracted.mirrors, extracted.casters,
        extracted.receivers, options,
    )
    start = time.perf_counter()
    if executor == "GPU":
        from . import runtime

        first = passes[0]
        whole_clear = (isinstance(first, ClearPass) and first.color is not None and first.depth
                       and first.stencil and first.rects is None)
        device = runtime.gpu_device(w, h, depth_format, clear=not whole_clear)
    else:
        device = ReferenceDevice(w, h, depth_format)
    snapshots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def keep(index: int, _pass: Pass, dev: object) -> None:
        if index in snapshot_passes:
            snapshots[index] = (dev.color.copy(), dev.depth.copy(), dev.stencil.copy())  # type: ignore[attr-defined]

    run_passes(device, extracted.scene, passes, keep if snapshot_passes else None)
    color, depth, stencil = device.color, device.depth, device.stencil
    return RenderResult(color, depth, stencil, passes, executor, time.perf_counter() - start,
                        view_layer.name, snapshots)


def write_outputs(result: RenderResult, png: str | None = None, exr: str | None = None, half: bool = False) -> list[str]:
    """Write the result: PNG (sRGB, 8-bit) and/or multilayer EXR
    (``<layer>.Combined.RGBA``, ``<layer>.Depth.Z``, ``<layer>.Stencil.X``). Paths may be
    Blender-relative (``//`` = the .blend's folder). Returns the absolute paths written."""
    written = []
    png = bpy.path.abspath(png) if png else None
    exr = bpy.path.abspath(exr) if exr else None
    if png:
        os.makedirs(os.path.dirname(os.path.abspath(png)), exist_ok=True)
        write_png(png, result.color)
        written.append(png)
    if exr:
        from . import exr as exr_io

        exr_io.write_frame(exr, result.color, result.depth, result.stencil, result.layer, half)
        written.append(exr)
    return written


def render_frames(
    scene: bpy.types.Scene,
    frames: range,
    exr_pattern: str | None = None,
    png_pattern: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    **kwargs: object,
) -> list[str]:
    """Render ``frames`` (``scene.frame_set`` each), writing ``pattern % frame`` files.

    Progress goes to ``window_manager.progress_*`` in the UI and to a console line in
    background mode; ``progress(done, total)`` is called too when given.
    """
    written: list[str] = []
    wm = bpy.context.window_manager if not bpy.app.background else None
    total = len(frames)
    current = scene.frame_current
    if wm is not None:
        wm.progress_begin(0, total)
    try:
        for i, frame in enumerate(frames):
            scene.frame_set(frame)
            result = render_frame(scene, **kwargs)  # type: ignore[arg-type]
            written += write_outputs(
                result,
                png=png_pattern % frame if png_pattern else None,
                exr=exr_pattern % frame if exr_pattern else None,
            )
            if wm is not None:
                wm.progress_update(i + 1)
            else:
                sys.stdout.write(f"\rStencil Passes: frame {frame} ({i + 1}/{total})")
                sys.stdout.flush()
            if progress is not None:
                progress(i + 1, total)
    finally:
        if wm is not None:
            wm.progress_end()
        else:
            sys.stdout.write("\n")
        scene.frame_set(current)
    return written
