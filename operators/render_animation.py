"""Render a frame range with Stencil Passes through Blender's render pipeline: Blender's
animation loop writes each frame to Output Properties (format, paths, Overwrite,
Placeholders), shows progress and stops on Esc."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, IntProperty

from .output_options import camera_poll


class STENCIL_PASSES_OT_render_animation(bpy.types.Operator):
    """Render every frame of the range with stencil mirrors and planar shadows (Blender's animation render)"""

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

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return camera_poll(cls, context)

    def execute(self, context: bpy.types.Context) -> set[str]:
        return self._render(context, invoke=False)

    def invoke(self, context: bpy.types.Context, event: bpy.types.Event) -> set[str]:
        return self._render(context, invoke=not bpy.app.background)

    def _render(self, context: bpy.types.Context, invoke: bool) -> set[str]:
        from ..addon import render

        if not self.use_scene_range and self.frame_end < self.frame_start:
            self.report({"ERROR"}, f"End frame {self.frame_end} is before start frame {self.frame_start}: "
                                   "swap them")
            return {"CANCELLED"}
        frames = None if self.use_scene_range else range(self.frame_start, self.frame_end + 1, self.frame_step)
        try:
            outcome = render.render_with_engine(context.scene, animation=True, frames=frames, invoke=invoke)
        except RuntimeError as exc:
            self.report({"ERROR"}, str(exc).removeprefix("Error: ").strip())
            return {"CANCELLED"}
        return {"FINISHED"} if outcome & {"FINISHED", "RUNNING_MODAL"} else {"CANCELLED"}
