"""Render the scene's frame range through the stencil passes, one PNG/EXR per frame."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty


class STENCIL_PASSES_OT_render_animation(bpy.types.Operator):
    """Render every frame of the scene's range with stencil mirrors and planar shadows"""

    bl_idname = "stencil_passes.render_animation"
    bl_label = "Render Stencil Animation"
    bl_options = {"REGISTER"}

    filepath: StringProperty(  # type: ignore[valid-type]
        name="File Path", description="Output path without extension; #### is the frame number",
        default="//stencil_passes/frame_####", subtype="FILE_PATH",
    )
    write_png: BoolProperty(name="PNG", default=True)  # type: ignore[valid-type]
    write_exr: BoolProperty(name="OpenEXR", default=True)  # type: ignore[valid-type]

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return context.scene is not None and context.scene.camera is not None

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import render

        scene = context.scene
        if not (self.write_png or self.write_exr):
            self.report({"ERROR"}, "Nothing to write: enable PNG or OpenEXR")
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
