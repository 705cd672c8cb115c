"""The Python API for scripted renders: render a frame through the stencil passes,
write PNG and OpenEXR. Works in the UI and in ``blender -b`` / the ``bpy`` module.

    from stencil_passes.addon import render          # or bl_ext.user_default.stencil_passes
    result = render.render_frame(bpy.context.scene)
    render.write_outputs(result, png="out/frame.png", exr="out/frame.exr")
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import ExtractedScene, SceneError, extract_scene
from .core.errors import StencilPassesError
from .core.output_paths import frame_path
from .core.passes import Pass, SequenceOptions, run_passes, stencil_passes

__all__ = [
    "RENDER_IMAGE",
    "RenderResult",
    "SceneError",
    "StencilPassesError",
    "claim_frame",
    "frame_outputs",
    "render_frame",
    "render_frames",
    "sequence_options",
    "show_result",
    "write_outputs",
]

RENDER_IMAGE = "Stencil Render"  # the Image datablock showing the last render, like Render Result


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
    color_format: str | None = None,
    sample_count: int | None = None,
    options: SequenceOptions | None = None,
    snapshot_passes: tuple[int, ...] = (),
) -> RenderResult:
    """Render the current frame of ``scene`` through the mirror and shadow passes.

    ``color_format``: the render target's D3D12 format (``core.raster.COLOR_FORMATS``;
    default the scene setting, R32G32B32A32_FLOAT; the book's is R8G8B8A8_UNORM).
    ``sample_count``: MSAA samples per pixel, 1, 2, 4 or 8 (default the scene setting):
    coverage, depth and stencil per sample at D3D12's standard positions, colour shaded
    once per pixel, the result resolved (the mean of the samples).
    Size defaults to the scene's render resolution (with its percentage); ``executor``
    is "GPU" or "REFERENCE" (default: the scene setting). Any scene and any of its view
    layers (default: the first). What is drawn is what a render engine draws
    (``extract_scene``); Film › Transparent makes the background (0, 0, 0, 0). Raises
    ``StencilPassesError`` (e.g. ``SceneError``) with a message naming the object and
    the fix for bad input.
    """
    settings = getattr(scene, "stencil_passes", None)
    view_layer = view_layer or scene.view_layers[0]
    pct = scene.render.resolution_percentage / 100.0
    w = int(width or max(1, round(scene.render.resolution_x * pct)))
    h = int(height or max(1, round(scene.render.resolution_y * pct)))
    executor = (executor or (settings.executor if settings else "GPU")).upper()
    depth_format = depth_format or (settings.depth_format if settings else "D24_UNORM_S8_UINT")
    color_format = color_format or str(getattr(settings, "color_format", "R32G32B32A32_FLOAT"))
    sample_count = int(sample_count or scene_sample_count(scene))
    if executor not in ("GPU", "REFERENCE"):
        raise ValueError(f"executor must be 'GPU' or 'REFERENCE', got {executor!r}")
    options = options or sequence_options(scene)
    # An evaluated, up-to-date depsgraph of that scene and layer (a layer never shown has
    # none until asked this way; this also runs the change tracker's handler).
    with bpy.context.temp_override(scene=scene, view_layer=view_layer):
        depsgraph = bpy.context.evaluated_depsgraph_get()
    extracted: ExtractedScene = extract_scene(scene, view_layer, depsgraph, w, h)
    if scene.render.film_transparent:
        extracted.scene.background = (0.0, 0.0, 0.0, 0.0)
    passes = stencil_passes(
        extracted.scene, extracted.geometry, extracted.mirrors, extracted.casters,
        extracted.receivers, options,
    )
    start = time.perf_counter()
    from . import runtime

    device = runtime.sequence_device(executor, passes, w, h, depth_format, color_format, sample_count)
    snapshots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def keep(index: int, _pass: Pass, dev: object) -> None:
        if index in snapshot_passes:
            snapshots[index] = (dev.color.copy(), dev.depth.copy(), dev.stencil.copy())  # type: ignore[attr-defined]

    run_passes(device, extracted.scene, passes, keep if snapshot_passes else None)
    color, depth, stencil = device.color, device.depth, device.stencil
    return RenderResult(color, depth, stencil, passes, executor, time.perf_counter() - start,
                        view_layer.name, snapshots)


@contextlib.contextmanager
def _display_scene(scene: bpy.types.Scene | None) -> Iterator[bpy.types.Scene]:
    """A temporary scene with ``scene``'s colour management and PNG RGBA 8-bit output:
    ``Image.save_render`` then writes what Blender's own render saves, without touching
    the user's output format. (A custom curve mapping is not carried over.)"""
    temp = bpy.data.scenes.new("Stencil Passes PNG")
    try:
        if scene is not None:
            temp.display_settings.display_device = scene.display_settings.display_device
            # The view transform first: it decides which looks exist.
            for name in ("view_transform", "look", "exposure", "gamma"):
                setattr(temp.view_settings, name, getattr(scene.view_settings, name))
        settings = temp.render.image_settings
        settings.file_format = "PNG"
        settings.color_mode = "RGBA"
        settings.color_depth = "8"
        yield temp
    finally:
        bpy.data.scenes.remove(temp)


def _float_image(name: str, color: npt.NDArray[np.float32]) -> bpy.types.Image:
    """The float Image ``name`` (made or resized) holding ``color`` (row 0 = top; Blender's
    row 0 is the bottom), scene-linear."""
    h, w = color.shape[:2]
    image = bpy.data.images.get(name)
    if image is not None and (tuple(image.size) != (w, h) or not image.is_float):
        bpy.data.images.remove(image)
        image = None
    if image is None:
        image = bpy.data.images.new(name, w, h, alpha=True, float_buffer=True)
    image.pixels.foreach_set(np.ascontiguousarray(color[::-1], dtype=np.float32).ravel())
    image.update()
    return image


def write_png(path: str, color: npt.NDArray[np.float32], scene: bpy.types.Scene | None = None) -> None:
    """Write linear ``color`` as an 8-bit RGBA PNG through ``scene``'s colour management
    (view transform, look, exposure, gamma, display device), as Blender saves its own
    renders; without a scene, the default (AgX in 4.x/5.x) of a new scene."""
    image = _float_image("Stencil Passes PNG", color)
    try:
        with _display_scene(scene) as temp:
            image.save_render(path, scene=temp)
    finally:
        bpy.data.images.remove(image)


def write_outputs(result: RenderResult, png: str | None = None, exr: str | None = None, half: bool = False,
                  scene: bpy.types.Scene | None = None) -> list[str]:
    """Write the result: PNG (8-bit, through ``scene``'s colour management, as Blender
    saves renders) and/or multilayer EXR (scene-linear: ``<layer>.Combined.RGBA``,
    ``<layer>.Depth.Z``, ``<layer>.Stencil.X``). Paths may be Blender-relative (``//`` =
    the .blend's folder). Both files or neither: a failed write leaves no file of the
    frame behind (each is written to a temporary name and renamed when all are done).
    Returns the absolute paths written; ``StencilPassesError`` names a path that
    cannot be written."""
    targets = [(kind, os.path.abspath(bpy.path.abspath(path))) for kind, path in (("png", png), ("exr", exr)) if path]
    for _, path in targets:
        if os.path.isdir(path):
            raise StencilPassesError(f"Cannot write '{path}': a folder of that name is in the way: "
                                     "choose another output path")
    temps: list[tuple[str, str]] = []
    try:
        for kind, path in targets:
            folder = os.path.dirname(path)
            try:
                os.makedirs(folder, exist_ok=True)
                fd, temp = tempfile.mkstemp(prefix=".stencil_", suffix="." + kind, dir=folder)
                os.close(fd)
            except OSError as exc:
                raise StencilPassesError(f"Cannot write '{path}': {exc.strerror or exc}: choose a folder you can "
                                         "write to in the output path") from None
            temps.append((temp, path))
            if kind == "png":
                write_png(temp, result.color, scene)
            else:
                from . import exr as exr_io

                exr_io.write_frame(temp, result.color, result.depth, result.stencil, result.layer, half)
        done: list[str] = []
        for temp, path in temps:
            try:
                os.replace(temp, path)
            except OSError as exc:
                for written in done:  # this frame's files: all or none
                    with contextlib.suppress(OSError):
                        os.remove(written)
                raise StencilPassesError(f"Cannot write '{path}': {exc.strerror or exc}") from None
            done.append(path)
    finally:
        for temp, _ in temps:
            with contextlib.suppress(OSError):
                os.remove(temp)
    return [path for _, path in targets]


def show_result(result: RenderResult) -> bpy.types.Image:
    """Put the frame into the "Stencil Render" image (float, scene-linear, displayed with
    the scene's view transform like a Render Result) and show it in the Image Editors
    that show a render or nothing."""
    image = _float_image(RENDER_IMAGE, result.color)
    image.use_view_as_render = True
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", ()):
        for area in window.screen.areas:
            if area.type != "IMAGE_EDITOR":
                continue
            space = area.spaces.active
            if space.image is None or space.image.type == "RENDER_RESULT" or space.image.name == RENDER_IMAGE:
                space.image = image
                area.tag_redraw()
    return image


@dataclass(frozen=True)
class FrameOutputs:
    """The files of one frame: ``png`` and ``exr`` paths (None: not written)."""

    frame: int
    png: str | None
    exr: str | None

    @property
    def paths(self) -> list[str]:
        return [p for p in (self.png, self.exr) if p]


def frame_outputs(scene: bpy.types.Scene, frame: int, path: str | None = None, png: bool = True,
                  exr: bool = True) -> FrameOutputs:
    """The output files of ``frame`` by Blender's rules (``core.output_paths``): ``path``
    (default: the scene's Output Properties path), ``//`` relative to the .blend."""
    base = bpy.path.abspath(scene.render.filepath if path is None else path)
    if base == "":
        base = bpy.path.abspath("//")
    return FrameOutputs(frame, frame_path(base, frame, ".png") if png else None,
                        frame_path(base, frame, ".exr") if exr else None)


def claim_frame(outputs: FrameOutputs, overwrite: bool, placeholder: bool) -> bool:
    """Whether to render this frame: not when a file of it exists and Overwrite is off
    (another machine may be rendering it: its placeholder). With Placeholders on, empty
    files are made first, as Blender does, so other machines skip the frame."""
    if not overwrite and any(os.path.exists(p) for p in outputs.paths):
        return False
    if placeholder:
        for p in outputs.paths:
            os.makedirs(os.path.dirname(p) or ".", exist_ok=True)
            if not os.path.exists(p):
                open(p, "wb").close()
    return True


def render_frames(
    scene: bpy.types.Scene,
    frames: Iterable[int] | None = None,
    exr_pattern: str | None = None,
    png_pattern: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    path: str | None = None,
    png: bool = True,
    exr: bool = True,
    overwrite: bool | None = None,
    placeholders: bool | None = None,
    **kwargs: object,
) -> list[str]:
    """Render ``frames`` (default: the scene's start..end by step; ``scene.frame_set``
    each) and write each frame's files; returns the paths written.

    Files: ``path`` by Blender's rules (default: the scene's Output Properties path;
    ``png``/``exr`` choose the formats), or the older ``exr_pattern``/``png_pattern``
    with ``%04d``. ``overwrite``/``placeholders`` default to Output Properties'
    Overwrite and Placeholders: a frame whose file exists is skipped without
    Overwrite, so machines sharing a folder split the work.

    Progress goes to ``window_manager.progress_*`` in the UI and one console line per
    frame in background mode; ``progress(done, total)`` is called too when given.
    """
    if frames is None:
        frames = range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step))
    frames = list(frames)
    overwrite = scene.render.use_overwrite if overwrite is None else overwrite
    placeholders = scene.render.use_placeholder if placeholders is None else placeholders
    written: list[str] = []
    wm = bpy.context.window_manager if not bpy.app.background else None
    total = len(frames)
    current = scene.frame_current, scene.frame_subframe
    if wm is not None:
        wm.progress_begin(0, total)
    try:
        for i, frame in enumerate(frames):
            if exr_pattern or png_pattern:
                outputs = FrameOutputs(frame, png_pattern % frame if png_pattern else None,
                                       exr_pattern % frame if exr_pattern else None)
            else:
                outputs = frame_outputs(scene, frame, path, png, exr)
            if not claim_frame(outputs, overwrite, placeholders):
                line = f"Stencil Passes: frame {frame} ({i + 1}/{total}) skipped: {outputs.paths[0]} exists"
            else:
                written += render_one(scene, frame, outputs, **kwargs)
                line = f"Stencil Passes: frame {frame} ({i + 1}/{total}) " + ", ".join(outputs.paths)
            if wm is not None:
                wm.progress_update(i + 1)
            else:
                print(line, flush=True)
            if progress is not None:
                progress(i + 1, total)
    finally:
        if wm is not None:
            wm.progress_end()
        scene.frame_set(current[0], subframe=current[1])
    return written


def render_one(scene: bpy.types.Scene, frame: int, outputs: FrameOutputs, **kwargs: object) -> list[str]:
    """Render ``frame`` of ``scene`` (``scene.frame_set``) and write ``outputs``; a
    placeholder of this frame is removed if the render fails."""
    try:
        scene.frame_set(frame)
        result = render_frame(scene, **kwargs)  # type: ignore[arg-type]
        return write_outputs(result, png=outputs.png, exr=outputs.exr, scene=scene)
    except BaseException:
        for p in outputs.paths:
            if os.path.exists(p) and os.path.getsize(p) == 0:
                os.remove(p)  # our placeholder: the frame is free again
        raise
