"""Render the current frame with Stencil Passes through Blender's render pipeline:
the Render Result shows it, Output Properties decide the file (``write_still``)."""

from __future__ import annotations

import bpy

from .output_options import camera_poll


class STENCIL_PASSES_OT_render_frame(bpy.types.Operator):
    """Render the current frame with stencil mirrors and planar shadows (Blender's render, written to the Output Properties path)"""

    bl_idname = "stencil_passes.render_frame"
    bl_label = "Render Stencil Frame"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return camera_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        return self._render(context, invoke=False)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return self._render(context, invoke=not bpy.app.background)

    def _render(self, context: bpy.types.Context, invoke: bool) -> set[str]:
        from ..addon import render

        try:
            outcome = render.render_with_engine(context.scene, invoke=invoke)
        except RuntimeError as exc:  # Blender's render reported the frame's error
            self.report({"ERROR"}, str(exc).removeprefix("Error: ").strip())
            return {"CANCELLED"}
        return {"FINISHED"} if outcome & {"FINISHED", "RUNNING_MODAL"} else {"CANCELLED"}
