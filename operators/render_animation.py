"""Render the scene's frame range through the stencil passes, one PNG/EXR per frame."""

from __future__ import annotations

import bpy

from .output_options import RenderOutputOptions


class STENCIL_PASSES_OT_render_animation(RenderOutputOptions, bpy.types.Operator):
    """Render every frame of the scene's range with stencil mirrors and planar shadows"""

    bl_idname = "stencil_passes.render_animation"
    bl_label = "Render Stencil Animation"
    bl_options = {"REGISTER"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import render

        scene = context.scene
        if not self.outputs_chosen():
            return {"CANCELLED"}
        # '####' becomes the frame number, as in Blender's own output paths.
        pattern = bpy.path.abspath(self.filepath).replace("%", "%%").replace("####", "%04d")
        if "%04d" not in pattern:
            pattern += "_%04d"
        frames = range(scene.frame_start, scene.frame_end + 1, max(1, scene.frame_step))
        try:
            written = render.render_frames(
                scene, frames,
                exr_pattern=pattern + ".exr" if self.write_exr else None,
                png_pattern=pattern + ".png" if self.write_png else None,
                view_layer=context.view_layer,
            )
        except (ValueError, OSError, RuntimeError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Rendered {len(frames)} frames ({len(written)} files) to {pattern}")
        return {"FINISHED"}
