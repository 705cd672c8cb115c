"""Repair the scene's rigs after hand edits: collections and generated objects linked
back, generated objects whose mirror, receiver, source or light is gone removed."""

from __future__ import annotations

import bpy


class STENCIL_PASSES_OT_repair_rigs(bpy.types.Operator):
    """Put right what hand edits broke in this scene's mirror and shadow rigs (the user's own objects are never touched)"""

    bl_idname = "stencil_passes.repair_rigs"
    bl_label = "Repair Stencil Rigs"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if context.scene is None:
            cls.poll_message_set("No scene")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import rigs

        if not rigs.problems(context.scene):
            self.report({"INFO"}, f"Scene '{context.scene.name}': every rig is whole, nothing to repair")
            return {"CANCELLED"}
        report = rigs.repair(context.scene)
        context.view_layer.update()
        self.report({"INFO"}, report.message())
        return {"FINISHED"}
