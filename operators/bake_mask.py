"""Bake the stencil result of the current frame: a multilayer OpenEXR (Combined, Depth,
Stencil = mirror mask, Shadow = per-light bits, optionally every pass) and the Image
datablocks "Stencil Mask" and "Stencil Shadow"."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty


class STENCIL_PASSES_OT_bake_mask(bpy.types.Operator):
    """Bake the mirror mask, shadow mask, colour and depth of the current frame to OpenEXR and to the Stencil Mask image"""

    bl_idname = "stencil_passes.bake_mask"
    bl_label = "Bake Stencil Mask"
    bl_options = {"REGISTER", "UNDO"}  # it changes the Stencil Mask / Stencil Shadow images

    filepath: StringProperty(  # type: ignore[valid-type]
        name="File Path", subtype="FILE_PATH",
        description="OpenEXR file; # runs are the frame number; // is the .blend's folder; "
        "empty: stencil_mask_####.exr in the scene's output folder",
        default="",
    )
    per_pass: BoolProperty(  # type: ignore[valid-type]
        name="Every Pass", description="Also write one layer per pass (colour, depth, raw stencil)", default=False,
    )
    use_reference: BoolProperty(  # type: ignore[valid-type]
        name="Reference Device", description="Bake with the exact CPU reference device (slow) instead of the GPU",
        default=False,
    )

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if context.scene is None or context.scene.camera is None:
            cls.poll_message_set("The scene needs an active camera: the bake renders from it")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        import time

        from ..addon import bake
        from ..addon.blender_scene import SceneError

        started = time.perf_counter()
        scene = context.scene
        try:
            path = bake.frame_path(self.filepath, scene)
        except SceneError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, 2)
        try:
            result = bake.bake_frame(scene, context.view_layer, per_pass=self.per_pass,
                                     executor="REFERENCE" if self.use_reference else "GPU")
            wm.progress_update(1)
            written = bake.write_exr(result, path)
            bake.update_images(result)
        except SceneError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        covered = int((result.mirror_mask > 0).sum())
        shadowed = int((result.shadow_mask > 0).sum())
        self.report({"INFO"}, f"Baked {len(result.passes)} passes ({result.executor}) in "
                    f"{time.perf_counter() - started:.2f} s: {len(result.mirrors)} mirror(s) on {covered} px, "
                    f"shadows on {shadowed} px → {written}")
        bake.progress_line(f"baked frame {scene.frame_current} → {written}")
        return {"FINISHED"}
