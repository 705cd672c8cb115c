"""Remove the generated objects of the selected mirrors' rigs (or of the rigs the
selected generated objects belong to), and nothing else."""

from __future__ import annotations

import bpy


class STENCIL_PASSES_OT_remove_rig(bpy.types.Operator):
    """Delete the generated objects of the selected mirrors' rigs; the mirrors and sources stay as they are"""

    bl_idname = "stencil_passes.remove_rig"
    bl_label = "Remove Stencil Rig"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if not context.selected_objects and context.active_object is None:
            cls.poll_message_set("Select a mirror or receiver (or one of its generated objects)")
            return False
        return True

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import rigs

        chosen = list(context.selected_objects)
        if context.active_object is not None and context.active_object not in chosen:
            chosen.append(context.active_object)
        owners = []
        for obj in chosen:
            owner = rigs.rig_owner(obj)
            if owner is not None and owner not in owners:
                owners.append(owner)
        # Generated objects whose rig is gone (their mirror or source deleted) go too,
        # selected or not: nothing else could clean them up.
        stray = [o for o in rigs.orphans() if rigs.rig_owner(o) not in owners]
        if not owners and not stray:
            self.report({"ERROR"}, "No rig selected: select a mirror (or one of its generated objects)")
            return {"CANCELLED"}
        names = [o.name for o in owners]
        removed = rigs.remove_rigs(owners, context.scene)
        orphaned = rigs.remove_objects(stray)
        rigs.remove_rigs(())  # the emptied collections, node groups and materials of the rigs
        parts = [f"Removed {len(removed)} generated objects of {', '.join(repr(n) for n in names)}"] if owners else []
        if orphaned:
            parts.append(f"{len(orphaned)} whose rig was gone ({', '.join(repr(n) for n in orphaned)})")
        self.report({"INFO"}, ("; " if owners else "Removed ").join(parts))
        return {"FINISHED"}
