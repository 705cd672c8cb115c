"""The Python API for scripted renders. Renders are Blender renders: set the scene's
engine to Stencil Passes (``scene.render.engine = "STENCIL_PASSES"``) and use F12,
``bpy.ops.render.render(write_still=True)``, ``animation=True`` or ``blender -b -a``;
Blender writes the files of Output Properties. This module adds the frame's arrays for
scripts:

    from bl_ext.user_default.stencil_passes.addon import render
    result = render.render_frame(bpy.context.scene)   # through the engine, any scene engine
    result.color, result.depth, result.stencil        # row 0 = top

and the operators' helpers (``render_with_engine``).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from .blender_scene import SceneError
from .core.errors import StencilPassesError
from .core.passes import Pass, SequenceOptions
from .frame import frame_settings, scene_sample_count, sequence_options

Array = npt.NDArray[Any]  # an array of any dtype

__all__ = [
    "RenderResult",
    "SceneError",
    "StencilPassesError",
    "render_frame",
    "render_with_engine",
    "scene_sample_count",
    "sequence_options",
]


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
    snapshots: dict[int, tuple[Array, Array, Array]] = field(default_factory=dict)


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
    """Render the current frame of ``scene`` through Blender's render pipeline with the
    Stencil Passes engine (whatever the scene's engine; it is set back afterwards) and
    return its buffers. The Render Result shows the frame; no file is written.

    ``executor`` "GPU" or "REFERENCE", ``depth_format``, ``color_format``
    (``core.raster.COLOR_FORMATS``), ``sample_count`` (MSAA 1, 2, 4, 8) and ``options``
    default to the scene's settings. ``width``/``height``: another size than Output
    Properties' (the arrays only: the Render Result then stays empty).
    ``snapshot_passes``: pass indices after which colour, depth and stencil are kept.
    Raises ``StencilPassesError`` (e.g. ``SceneError``) naming the object and the fix.
    """
    from .engine import Capture, render_captured
    from .frame import check_camera

    view_layer = view_layer or scene.view_layers[0]
    check_camera(scene)
    settings = frame_settings(scene, executor=executor, depth_format=depth_format, color_format=color_format,
                              sample_count=sample_count, options=options)
    size = None
    if width or height:
        w, h = _output_size(scene)
        size = (int(width or w), int(height or h))
    capture = Capture(scene.name, view_layer.name, settings, size=size, snapshot_passes=tuple(snapshot_passes))
    result = render_captured(scene, view_layer, capture)
    assert result.raw_depth is not None and result.stencil is not None
    return RenderResult(result.color, result.raw_depth, result.stencil, result.passes, result.executor,
                        result.seconds, result.layer, capture.snapshots)


def _output_size(scene: bpy.types.Scene) -> tuple[int, int]:
    """Output Properties' size as Blender computes it (resolution × % / 100, truncated)."""
    r = scene.render
    return max(1, r.resolution_x * r.resolution_percentage // 100), max(1, r.resolution_y * r.resolution_percentage // 100)


@contextlib.contextmanager
def _frame_range(scene: bpy.types.Scene, frames: range | None) -> Iterator[None]:
    if frames is None:
        yield
        return
    kept = scene.frame_start, scene.frame_end, scene.frame_step
    scene.frame_start, scene.frame_end, scene.frame_step = frames.start, frames.stop - 1, frames.step
    try:
        yield
    finally:
        scene.frame_start, scene.frame_end, scene.frame_step = kept


def render_with_engine(scene: bpy.types.Scene, *, animation: bool = False, frames: range | None = None,
                       invoke: bool = False) -> set[str]:
    """Blender's own render (``bpy.ops.render.render``) of ``scene`` through this engine,
    written to Output Properties (``write_still`` for one frame). A scene set to another
    engine renders through this one for the call and keeps its setting; ``frames``:
    another range than the scene's (likewise restored). ``invoke``: in the UI, Blender's
    render job (progress in the status bar, Esc), possible only when the scene already
    renders with this engine and no range is given."""
    from .engine import ENGINE_ID, engine_of

    if invoke and scene.render.engine == ENGINE_ID and frames is None:
        return set(bpy.ops.render.render("INVOKE_DEFAULT", animation=animation, write_still=not animation))
    with engine_of(scene), _frame_range(scene, frames):
        return set(bpy.ops.render.render(animation=animation, write_still=not animation, scene=scene.name))
