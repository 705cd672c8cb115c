"""Give the selected objects a stencil role (mirror, shadow receiver, regular)."""

from __future__ import annotations

import bpy
from bpy.props import EnumProperty

from ..addon.properties import ROLE_ITEMS


class STENCIL_PASSES_OT_set_role(bpy.types.Operator):
    """Make the selected meshes mirrors, shadow receivers or regular objects"""

    bl_idname = "stencil_passes.set_role"
    bl_label = "Set Stencil Role"
    bl_options = {"REGISTER", "UNDO"}

    role: EnumProperty(name="Role", items=ROLE_ITEMS, default="MIRROR")  # type: ignore[valid-type]

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not any(o.type == "MESH" for o in context.selected_objects):
            cls.poll_message_set("Select one or more meshes")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon.blender_scene import SceneError, mesh_world_plane

        meshes = [o for o in context.selected_objects if o.type == "MESH"]
        depsgraph = context.evaluated_depsgraph_get()
        if self.role != "NONE":
            label = "Mirror" if self.role == "MIRROR" else "Shadow receiver"
            for obj in meshes:  # validate all first: never a half-applied change
                try:
                    mesh_world_plane(obj, depsgraph, obj.stencil_passes.planarity_tolerance, label)
                except SceneError as exc:
                    self.report({"ERROR"}, str(exc))
                    return {"CANCELLED"}
        for obj in meshes:
            obj.stencil_passes.role = self.role
        names = ", ".join(f"'{o.name}'" for o in meshes)
        self.report({"INFO"}, f"{names}: role {self.role.lower()}")
        return {"FINISHED"}
