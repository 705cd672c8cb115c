"""Stencil Passes as a Blender render engine (``scene.render.engine = "STENCIL_PASSES"``).

A thin dispatcher, as render engines of the field are: ``render`` hands the frame to
``final_render`` (F12, Ctrl-F12, ``bpy.ops.render.render``, ``blender -b -f/-a``),
``view_update``/``view_draw`` to ``viewport_render`` (Rendered shading). Blender owns
the rest: the render depsgraph (render levels and visibility), the size, border and
crop, the animation loop, Output Properties (format, depth, codec, paths, overwrite,
placeholders, colour management), Post Processing, progress and Esc.

Passes (``update_render_passes``, so the compositor's Render Layers node has their
sockets and Blender's multilayer EXR writer their layers): ``Combined``; ``Depth``
(Blender's Z) when the view layer's Z pass is on; ``Stencil`` (the mirror mask: each
visible mirror's index); ``Shadow`` (the light bits); with the view layer's Per-Pass
Snapshots, ``PassNN_<label>`` (colour) and ``PassNN_<label>_Stencil`` after every pass.

Scripts and the bake get the frame's arrays too: ``render_captured`` runs
``bpy.ops.render.render`` through this engine (switching the scene's engine for the
call and back) and returns what the frame pipeline collected.
"""

from __future__ import annotations

import contextlib
import traceback
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from . import runtime
from .core.errors import StencilPassesError
from .frame import FrameResult, FrameSettings, frame_settings, run_frame

Array = npt.NDArray[Any]  # an array of any dtype

ENGINE_ID = "STENCIL_PASSES"
ENGINE_LABEL = "Stencil Passes"
PASSES = (("Stencil", 1, "X", "VALUE"), ("Shadow", 1, "X", "VALUE"))

__all__ = ["ENGINE_ID", "Capture", "StencilPassesRenderEngine", "border_region", "render_captured"]


class RenderCancelled(Exception):
    """Esc (``test_break``) during a frame: stop without a result."""


@dataclass
class Capture:
    """A script's request for the arrays of the next render of ``scene``/``layer``:
    executed with ``settings``, at ``size`` (None: Blender's), with every pass's
    buffers if ``per_pass``; ``result`` or ``error`` afterwards."""

    scene: str
    layer: str
    settings: FrameSettings
    size: tuple[int, int] | None = None
    per_pass: bool = False
    require_rig: bool = False
    result: FrameResult | None = None
    error: BaseException | None = None
    snapshot_passes: tuple[int, ...] = ()
    snapshots: dict[int, tuple[Array, Array, Array]] = field(default_factory=dict)
    write_result: bool = True  # fill Blender's Render Result too (a bake needs only its arrays)


_CAPTURES: list[Capture] = []


@contextlib.contextmanager
def engine_of(scene: bpy.types.Scene) -> Iterator[None]:
    """The scene renders through this engine while inside (its own setting restored)."""
    previous = scene.render.engine
    if previous != ENGINE_ID:
        scene.render.engine = ENGINE_ID
    try:
        yield
    finally:
        if scene.render.engine != previous:
            scene.render.engine = previous


def render_captured(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, capture: Capture) -> FrameResult:
    """Render the current frame of ``scene``'s ``view_layer`` through Blender's render
    pipeline with this engine (``bpy.ops.render.render``: the render depsgraph, Post
    Processing, the Render Result; no file written) and return the frame's arrays.
    Raises the frame's ``StencilPassesError`` (a message naming the object and fix)."""
    _CAPTURES.append(capture)
    try:
        with engine_of(scene):
            try:
                bpy.ops.render.render(write_still=False, layer=view_layer.name, scene=scene.name)
            except RuntimeError:
                if capture.error is None:
                    raise
    finally:
        _CAPTURES.remove(capture)
    if capture.error is not None:
        raise capture.error
    if capture.result is None:
        raise StencilPassesError(f"Rendering scene '{scene.name}' was cancelled: nothing was rendered")
    return capture.result


def _capture_for(scene: bpy.types.Scene, layer: str) -> Capture | None:
    for capture in reversed(_CAPTURES):
        if capture.scene == scene.name and capture.layer == layer:
            return capture
    return None


def border_region(render: bpy.types.RenderSettings, width: int, height: int) -> tuple[int, int, int, int]:
    """The pixels Blender renders of a ``width`` × ``height`` frame, as (x, y, w, h) with
    y from the bottom: the whole frame, or the Render Region as Blender rounds it
    (``border * size`` truncated, in float32)."""
    if not render.use_border:
        return 0, 0, width, height
    f = np.float32
    x0, x1 = int(f(render.border_min_x) * f(width)), int(f(render.border_max_x) * f(width))
    y0, y1 = int(f(render.border_min_y) * f(height)), int(f(render.border_max_y) * f(height))
    return x0, y0, max(0, x1 - x0), max(0, y1 - y0)


# Buffers reused frame after frame (a render's colour read-back, the rows handed to
# Blender): a fresh 1080p RGBA float array is 33 MB of new pages, whose faults cost more
# than the copy into them. Dropped on unregister.
_STAGING: dict[str, npt.NDArray[Any]] = {}


def _staging(name: str, shape: tuple[int, ...], dtype: Any = np.float32) -> npt.NDArray[Any]:
    found = _STAGING.get(name)
    if found is None or found.shape != shape or found.dtype != dtype:
        found = _STAGING[name] = np.empty(shape, dtype=dtype)
    return found


def _rows(image: npt.NDArray[Any], region: tuple[int, int, int, int]) -> npt.NDArray[np.float32]:
    """``image`` (row 0 = top) cut to ``region`` and flattened bottom row first, as a
    RenderPass ``rect`` holds it (float32, in a reused buffer: valid until the next call
    for as many channels)."""
    x, y, w, h = region
    height = image.shape[0]
    part = image[height - y - h:height - y, x:x + w][::-1]
    out = _staging(f"rows{part.shape[2:]}", part.shape)
    np.copyto(out, part, casting="unsafe")  # the flip and the cast to float32 in one pass
    return out.reshape(-1)


def _box_rows(mask: npt.NDArray[Any], region: tuple[int, int, int, int],
              box: tuple[int, int, int, int]) -> npt.NDArray[np.float32]:
    """``_rows`` of a (height, width) ``mask`` that is zero outside ``box`` (left, top,
    right, bottom; row 0 = top): only the box is flipped and converted, into a reused
    buffer zeroed first (valid until the next call)."""
    x, y, w, h = region
    height = mask.shape[0]
    known = _STAGING.get("box_rows")
    out = _staging("box_rows", (h, w))
    if out is not known:
        out.fill(0.0)
    else:  # only the part the last call wrote is not zero
        rows, cols = _BOX_WRITTEN.get("box_rows", (slice(0, h), slice(0, w)))
        out[rows, cols] = 0.0
    left, top, right, bottom = box
    r0, r1 = max(top, height - y - h), min(bottom, height - y)  # region rows, row 0 = top
    c0, c1 = max(left, x), min(right, x + w)
    written = (slice(0, 0), slice(0, 0))
    if r0 < r1 and c0 < c1:
        # Row r (from the top) is row height - y - 1 - r of the region counted from its bottom.
        written = (slice(height - y - r1, height - y - r0), slice(c0 - x, c1 - x))
        np.copyto(out[written], mask[r0:r1, c0:c1][::-1], casting="unsafe")
    _BOX_WRITTEN["box_rows"] = written
    return out.reshape(-1)


_BOX_WRITTEN: dict[str, tuple[slice, slice]] = {}  # where each box staging buffer is not zero


def final_render(engine: bpy.types.RenderEngine, depsgraph: bpy.types.Depsgraph) -> None:
    """One frame of ``depsgraph``'s view layer into Blender's render result."""
    scene, view_layer = depsgraph.scene, depsgraph.view_layer
    capture = _capture_for(scene, view_layer.name)
    settings = capture.settings if capture is not None else frame_settings(scene)
    width, height = capture.size if capture is not None and capture.size else (engine.resolution_x,
                                                                                 engine.resolution_y)
    per_pass = bool(capture.per_pass) if capture is not None else _snapshots_wanted(view_layer)

    def progress(done: int, total: int, p: object) -> None:
        engine.update_progress(done / max(1, total))
        engine.update_stats("", f"Stencil Passes | {view_layer.name} | pass {done}/{total}: {getattr(p, 'label', '')}")
        if engine.test_break():
            raise RenderCancelled

    keep = None
    if capture is not None and capture.snapshot_passes:
        wanted, kept = capture.snapshot_passes, capture.snapshots

        def keep(index: int, _pass: object, dev: Any) -> None:
            if index in wanted:
                kept[index] = (dev.color.copy(), dev.depth.copy(), dev.stencil.copy())

    previous = runtime.gpu_context
    runtime.gpu_context = "render"
    try:
        result = run_frame(scene, view_layer, depsgraph, width, height, settings, per_pass=per_pass,
                           after_pass=keep, progress=progress,
                           require_rig=capture.require_rig if capture is not None else False,
                           raw=capture is not None, depth=capture is not None or view_layer.use_pass_z,
                           # F12 hands the colour to Blender at once: read into a reused
                           # buffer (a script's capture keeps its own arrays).
                           color_out=None if capture is not None else _staging("color", (height, width, 4)))
        for warning in result.warnings:
            engine.report({"WARNING"}, warning)
        if capture is not None:
            capture.result = result
            if not capture.write_result or (capture.size and capture.size != (engine.resolution_x,
                                                                              engine.resolution_y)):
                return  # a script's own size, or a bake: its arrays only
        _write_result(engine, scene, view_layer, result)
    except RenderCancelled:
        return
    except Exception as exc:
        # Through Blender's render error path, never out of render(): Blender would go
        # on to write the frame's file from a result with no pixels (a crash for EXR).
        error = exc if isinstance(exc, StencilPassesError) else StencilPassesError(
            f"Stencil Passes stopped on an internal error ({type(exc).__name__}: {exc}); nothing was written. "
            "Please report this with the traceback printed in the console")
        if not isinstance(exc, StencilPassesError):
            traceback.print_exc()
        if capture is not None:
            capture.error = error
        engine.report({"ERROR"}, str(error))
        engine.error_set(str(error))
    finally:
        runtime.gpu_context = previous


def _write_result(engine: bpy.types.RenderEngine, scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer,
                  result: FrameResult) -> None:
    from .bake import pass_layer_name

    height, width = result.mirror_mask.shape
    region = border_region(scene.render, width, height)
    for index, p, _color, _depth, _stencil in result.per_pass:
        name = pass_layer_name(index, p)
        engine.add_pass(name, 4, "RGBA", layer=view_layer.name)
        engine.add_pass(f"{name}_Stencil", 1, "X", layer=view_layer.name)
    buffers: dict[str, npt.NDArray[Any]] = {"Combined": result.color, "Depth": result.depth}
    for index, p, color, _depth, stencil in result.per_pass:
        name = pass_layer_name(index, p)
        buffers[name] = color
        buffers[f"{name}_Stencil"] = stencil
    if WRITE_IN_PLACE and bpy.app.background:
        # No Image Editor to update: the frame's own result is written in place. A 1×1
        # result merged first is Blender's way to allocate its passes (those added just
        # now too); the full-frame result and its merge (a copy of every pass) are saved.
        tiny = engine.begin_result(0, 0, 1, 1, layer=view_layer.name)
        engine.end_result(tiny)
        main = engine.get_result()
        layer = main.layers.get(view_layer.name) if main is not None else None
        if layer is not None:
            _fill_passes(layer, buffers, result, region)
            return
    # The whole frame is asked for: Blender answers with the Render Region (cropped or
    # not), whose pixels ``region`` locates in our frame. Its merge into the frame's
    # result updates the Image Editor.
    render_result = engine.begin_result(0, 0, width, height, layer=view_layer.name)
    try:
        _fill_passes(render_result.layers[0], buffers, result, region)
    except BaseException:
        engine.end_result(render_result, cancel=True)
        raise
    engine.end_result(render_result)


# Background renders write the frame's result in place (False: through a full-frame
# begin_result and its merge, as the UI does).
WRITE_IN_PLACE = True


def _fill_passes(layer: bpy.types.RenderLayer, buffers: dict[str, npt.NDArray[Any]], result: FrameResult,
                 region: tuple[int, int, int, int]) -> None:
    """Every pass of ``layer`` (a new result's: zero) that the frame has pixels for."""
    # Masks that are zero everywhere are not written, the others only inside the box
    # that holds their nonzero pixels.
    masks = {} if result.mask_box is None else {"Stencil": result.mirror_mask, "Shadow": result.shadow_mask}
    for render_pass in layer.passes:
        mask = masks.get(render_pass.name)
        data = buffers.get(render_pass.name)
        if mask is not None:
            assert result.mask_box is not None
            rows = _box_rows(mask, region, result.mask_box)
        elif data is None or not data.size:
            continue
        else:
            rows = _rows(data, region)
        # foreach_set does not check the length of a pass's pixels: a mismatch would
        # write past them.
        if rows.size != len(render_pass.rect) * render_pass.channels:
            raise StencilPassesError(
                f"Render Region {region[2]}×{region[3]} does not match Blender's result "
                f"({len(render_pass.rect)} pixels of pass {render_pass.name}): please report this")
        render_pass.rect.foreach_set(rows)


def _snapshots_wanted(view_layer: bpy.types.ViewLayer) -> bool:
    settings = getattr(view_layer, "stencil_passes", None)
    return bool(getattr(settings, "per_pass_snapshots", False))


def register_passes(engine: bpy.types.RenderEngine, scene: bpy.types.Scene,
                    view_layer: bpy.types.ViewLayer) -> None:
    engine.register_pass(scene, view_layer, "Combined", 4, "RGBA", "COLOR")
    if view_layer.use_pass_z:
        engine.register_pass(scene, view_layer, "Depth", 1, "Z", "VALUE")
    for name, channels, ids, kind in PASSES:
        engine.register_pass(scene, view_layer, name, channels, ids, kind)


class StencilPassesRenderEngine(bpy.types.RenderEngine):
    """Stencil mirrors and planar shadows on an exact D3D12 depth/stencil model."""

    bl_idname = ENGINE_ID
    bl_label = ENGINE_LABEL
    bl_use_gpu_context = True
    bl_use_postprocess = True
    bl_use_preview = False
    bl_use_shading_nodes_custom = False

    def render(self, depsgraph: bpy.types.Depsgraph) -> None:
        final_render(self, depsgraph)

    def update_render_passes(self, scene: bpy.types.Scene | None = None,
                             renderlayer: bpy.types.ViewLayer | None = None) -> None:
        if scene is not None and renderlayer is not None:
            register_passes(self, scene, renderlayer)

    def view_update(self, context: bpy.types.Context, depsgraph: bpy.types.Depsgraph) -> None:
        from . import viewport

        viewport.rendered_update(self, context, depsgraph)

    def view_draw(self, context: bpy.types.Context, depsgraph: bpy.types.Depsgraph) -> None:
        from . import viewport

        viewport.rendered_draw(self, context, depsgraph)


# Blender's own property panels show for the engines listed in their COMPAT_ENGINES:
# Output Properties (format, frame range, output), Render (colour management, film).
_COMPAT_WITH = "BLENDER_WORKBENCH"
_panels: list[Any] = []


def _compatible_panels() -> list[Any]:
    found = []
    for name in dir(bpy.types):
        panel = getattr(bpy.types, name, None)
        engines = getattr(panel, "COMPAT_ENGINES", None)
        if isinstance(engines, set) and _COMPAT_WITH in engines:
            found.append(panel)
    return found


def register() -> None:
    from . import gpu_probe

    # A render engine with a GPU context aborts Blender where EGL cannot initialise (a
    # farm node without a GPU): decided beforehand, without touching the GPU here.
    StencilPassesRenderEngine.bl_use_gpu_context = gpu_probe.gpu_available()
    bpy.utils.register_class(StencilPassesRenderEngine)
    for panel in _compatible_panels():
        if ENGINE_ID not in panel.COMPAT_ENGINES:
            panel.COMPAT_ENGINES.add(ENGINE_ID)
            _panels.append(panel)


def unregister() -> None:
    _STAGING.clear()
    _BOX_WRITTEN.clear()
    for panel in _panels:
        panel.COMPAT_ENGINES.discard(ENGINE_ID)
    _panels.clear()
    bpy.utils.unregister_class(StencilPassesRenderEngine)

