"""Render a frame range through the stencil passes, one PNG/EXR per frame.

In the UI the operator is modal: one frame per timer tick, progress in the status bar,
Esc cancels after the current frame, the UI stays responsive. From scripts and in
background (``execute``) it renders every frame and prints one line each.
"""

from __future__ import annotations

import time

import bpy
from bpy.props import BoolProperty, IntProperty

from .output_options import RenderOutputOptions


class STENCIL_PASSES_OT_render_animation(RenderOutputOptions, bpy.types.Operator):
    """Render every frame of the range with stencil mirrors and planar shadows (Esc cancels after the current frame)"""

    bl_idname = "stencil_passes.render_animation"
    bl_label = "Render Stencil Animation"
    bl_options = {"REGISTER"}

    use_scene_range: BoolProperty(  # type: ignore[valid-type]
        name="Scene Range", default=True,
        description="Render the scene's Frame Start to End by Step; off: the range given here (a render farm's chunk)")
    frame_start: IntProperty(name="Start", description="First frame (without Scene Range)", default=1)  # type: ignore[valid-type]
    frame_end: IntProperty(name="End", description="Last frame, included (without Scene Range)", default=250)  # type: ignore[valid-type]
    frame_step: IntProperty(name="Step", description="Frames advanced per render (without Scene Range)",  # type: ignore[valid-type]
                            default=1, min=1)

    def frames(self, scene: bpy.types.Scene) -> range:
        if self.use_scene_range:
            return range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step))
        return range(self.frame_start, self.frame_end + 1, max(1, self.frame_step))

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import render

        started = time.perf_counter()
        if not self.outputs_chosen():
            return {"CANCELLED"}
        scene = context.scene
        frames = self.frames(scene)
        try:
            written = render.render_frames(scene, frames, path=self.output_path(), png=self.write_png,
                                           exr=self.write_exr, view_layer=context.view_layer)
        except render.StencilPassesError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Rendered {len(frames)} frames ({len(written)} files) in "
                              f"{time.perf_counter() - started:.1f} s")
        return {"FINISHED"}

    # -- modal (UI) -------------------------------------------------------------------
    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        if context.window is None or bpy.app.background:
            return self.execute(context)
        if not self.outputs_chosen():
            return {"CANCELLED"}
        scene = context.scene
        self._queue = list(self.frames(scene))
        self._total = len(self._queue)
        self._written: list[str] = []
        self._restore = (scene.frame_current, scene.frame_subframe)
        self._started = time.perf_counter()
        self._cancelled = False
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.progress_begin(0, max(1, self._total))
        wm.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def _finish(self, context: bpy.types.Context, cancelled: bool) -> set[str]:
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)
        context.scene.frame_set(self._restore[0], subframe=self._restore[1])
        done = self._total - len(self._queue)
        state = "Cancelled after" if cancelled else "Rendered"
        self.report({"WARNING" if cancelled else "INFO"},
                    f"{state} {done}/{self._total} frames ({len(self._written)} files) in "
                    f"{time.perf_counter() - self._started:.1f} s")
        return {"CANCELLED"} if cancelled else {"FINISHED"}

    def modal(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        from ..addon import render

        if event.type == "ESC":
            self._cancelled = True  # the current frame is complete: stop before the next
        if event.type != "TIMER" or event.timer is not self._timer:
            return {"PASS_THROUGH"}
        if self._cancelled or not self._queue:
            return self._finish(context, self._cancelled)
        scene = context.scene
        frame = self._queue.pop(0)
        done = self._total - len(self._queue)
        context.workspace.status_text_set(f"Stencil Passes: rendering frame {frame} ({done}/{self._total}), "
                                          "Esc to stop after it")
        try:
            outputs = render.frame_outputs(scene, frame, self.output_path(), self.write_png, self.write_exr)
            if render.claim_frame(outputs, scene.render.use_overwrite, scene.render.use_placeholder):
                self._written += render.render_one(scene, frame, outputs, view_layer=context.view_layer)
        except render.StencilPassesError as exc:
            self.report({"ERROR"}, str(exc))
            self._queue.clear()
            self._finish(context, True)
            return {"CANCELLED"}
        context.window_manager.progress_update(done)
        return {"RUNNING_MODAL"}
