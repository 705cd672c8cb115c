"""The sidebar tab of the 3D viewport (N panel › Stencil)."""

from __future__ import annotations

import bpy


class VIEW3D_PT_stencil_passes(bpy.types.Panel):
    bl_label = "Stencil Passes"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Stencil"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.use_property_split = True
        settings = context.scene.stencil_passes
        col = layout.column()
        col.prop(settings, "executor")
        col.prop(settings, "depth_format")
        col.prop(settings, "mirror_depth")
        col.prop(settings, "clip_at_mirror")
        col.prop(settings, "confine_to_receiver")
        col.prop(settings, "no_anti_shadows")
        col.prop(settings, "shadows_in_mirrors")
        col.prop(settings, "shadow_alpha")
        col.prop(settings, "shadow_offset")
        from . import rigs

        rigs_box = layout.box()
        rigs_box.label(text="Mirrors", icon="MOD_MIRROR")
        mirrors = rigs.mirror_objects(context.scene)
        for index, mirror in enumerate(mirrors, 1):
            row = rigs_box.row()
            count = len(rigs.rig_objects(mirror, ("REFLECTION",)))
            rigged = mirror.stencil_passes.rig_collection is not None
            row.label(text=f"{index}. {mirror.name}", icon="MOD_MIRROR")
            row.label(text=f"{count} reflections" if rigged else "reflects everything")
        if not mirrors:
            rigs_box.label(text="Select a mirror (active) and what it reflects")
        row = rigs_box.row(align=True)
        row.operator("stencil_passes.add_mirror", icon="ADD")
        row.operator("stencil_passes.add_planar_shadow", icon="LIGHT_SUN", text="Add Shadow")
        row.operator("stencil_passes.remove_rig", icon="REMOVE", text="Remove Rig")
        obj = context.object
        if obj is not None and obj.type in rigs.MESH_LIKE:
            box = layout.box()
            box.label(text=obj.name, icon="OBJECT_DATA")
            settings = obj.stencil_passes
            if settings.rig_kind != "NONE":
                box.label(text=f"Generated {settings.rig_kind.lower().replace('_', ' ')}")
                box.prop(settings, "rig_source")
                box.prop(settings, "rig_plane")
            else:
                box.prop(settings, "role")
                if settings.role == "MIRROR":
                    box.prop(settings, "mirror_alpha")
                    box.prop(settings, "mirror_two_sided")
                if settings.role == "RECEIVER":
                    box.prop(settings, "shadow_model")
                    box.prop(settings, "shadow_color")
                    box.prop(settings, "shadow_opacity")
                    box.prop(settings, "shadow_offset")
                if settings.role != "NONE":
                    box.prop(settings, "planarity_tolerance")
                box.prop(settings, "cast_shadow")
        row = layout.row(align=True)
        row.operator("stencil_passes.set_role", text="Mirror").role = "MIRROR"
        row.operator("stencil_passes.set_role", text="Receiver").role = "RECEIVER"
        row.operator("stencil_passes.set_role", text="Regular").role = "NONE"
        layout.operator("stencil_passes.bake_mask", icon="IMAGE_RGB_ALPHA")
        layout.operator("stencil_passes.render_frame", icon="RENDER_STILL")
        layout.operator("stencil_passes.render_animation", icon="RENDER_ANIMATION")


classes = (VIEW3D_PT_stencil_passes,)


# Registered in order, unregistered in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)
