"""Render the current frame through the stencil passes into PNG and/or OpenEXR files."""

from __future__ import annotations

import bpy

from .output_options import RenderOutputOptions


class STENCIL_PASSES_OT_render_frame(RenderOutputOptions, bpy.types.Operator):
    """Render the current frame with stencil mirrors and planar shadows and write it to disk"""

    bl_idname = "stencil_passes.render_frame"
    bl_label = "Render Stencil Frame"
    bl_options = {"REGISTER"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import render

        if not self.outputs_chosen():
            return {"CANCELLED"}
        scene = context.scene
        base = bpy.path.abspath(self.filepath)
        base = base.replace("####", f"{scene.frame_current:04d}")
        try:
            result = render.render_frame(scene, context.view_layer)
            written = render.write_outputs(
                result,
                png=base + ".png" if self.write_png else None,
                exr=base + ".exr" if self.write_exr else None,
            )
        except (ValueError, OSError, RuntimeError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"Rendered {len(result.passes)} passes in {result.seconds:.2f} s: " + ", ".join(written))
        return {"FINISHED"}
