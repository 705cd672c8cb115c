"""Build (or update) a mirror rig from the selection: active object = mirror, other
selected objects = what it reflects (none: everything on its front side)."""

from __future__ import annotations

import bpy

from .polls import object_mode_with_active


class STENCIL_PASSES_OT_add_mirror(bpy.types.Operator):
    """Make the active object a stencil mirror reflecting the other selected objects (none selected: everything in front of it)"""

    bl_idname = "stencil_passes.add_mirror"
    bl_label = "Add Stencil Mirror"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return object_mode_with_active(cls, context, "Select what the mirror reflects, then the mirror last (active)")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import rigs
        from ..addon.blender_scene import SceneError

        mirror = context.active_object
        others = [o for o in context.selected_objects if o != mirror]
        try:
            report = rigs.build_mirror_rig(context.scene, context.view_layer, mirror, others or None)
        except SceneError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, report.message())
        return {"FINISHED"}
