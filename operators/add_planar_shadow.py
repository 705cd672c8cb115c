"""Build (or update) a planar-shadow rig from the selection: active object = receiver,
other selected meshes cast, selected lights light (none selected: the visible lights
that cast shadows)."""

from __future__ import annotations

import bpy

from .polls import object_mode_with_active


class STENCIL_PASSES_OT_add_planar_shadow(bpy.types.Operator):
    """Make the active object a shadow receiver of the other selected meshes' planar shadows, one per caster and light"""

    bl_idname = "stencil_passes.add_planar_shadow"
    bl_label = "Add Planar Shadow"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        return object_mode_with_active(cls, context, "Select the casters (and lights), then the receiver last (active)")

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import shadow_rigs
        from ..addon.blender_scene import SceneError

        receiver = context.active_object
        others = [o for o in context.selected_objects if o != receiver]
        lights = [o for o in others if o.type == "LIGHT"]
        casters = [o for o in others if o.type != "LIGHT"]
        try:
            report = shadow_rigs.build_shadow_rig(context.scene, context.view_layer, receiver, casters,
                                                  lights or None)
        except SceneError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, report.message())
        return {"FINISHED"}
