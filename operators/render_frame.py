"""Render the current frame through the stencil passes: the "Stencil Render" image, and
PNG and/or OpenEXR files."""

from __future__ import annotations

import time

import bpy

from .output_options import RenderOutputOptions


class STENCIL_PASSES_OT_render_frame(RenderOutputOptions, bpy.types.Operator):
    """Render the current frame with stencil mirrors and planar shadows, show it in the "Stencil Render" image and write it to disk"""

    bl_idname = "stencil_passes.render_frame"
    bl_label = "Render Stencil Frame"
    bl_options = {"REGISTER"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import render

        started = time.perf_counter()
        if not self.outputs_chosen():
            return {"CANCELLED"}
        scene = context.scene
        outputs = render.frame_outputs(scene, scene.frame_current, self.output_path(), self.write_png, self.write_exr)
        try:
            result = render.render_frame(scene, context.view_layer)
            render.show_result(result)
            written = render.write_outputs(result, png=outputs.png, exr=outputs.exr, scene=scene)
        except render.StencilPassesError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        seconds = time.perf_counter() - started  # the whole operator, files included
        self.report({"INFO"}, f"Rendered {len(result.passes)} passes in {seconds:.2f} s: " + ", ".join(written))
        return {"FINISHED"}
