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
        obj = context.object
        if obj is not None and obj.type == "MESH":
            box = layout.box()
            box.label(text=obj.name, icon="OBJECT_DATA")
            box.prop(obj.stencil_passes, "role")
            if obj.stencil_passes.role == "MIRROR":
                box.prop(obj.stencil_passes, "mirror_alpha")
            if obj.stencil_passes.role != "NONE":
                box.prop(obj.stencil_passes, "planarity_tolerance")
            box.prop(obj.stencil_passes, "cast_shadow")
        row = layout.row(align=True)
        row.operator("stencil_passes.set_role", text="Mirror").role = "MIRROR"
        row.operator("stencil_passes.set_role", text="Receiver").role = "RECEIVER"
        row.operator("stencil_passes.set_role", text="Regular").role = "NONE"
        layout.operator("stencil_passes.render_frame", icon="RENDER_STILL")
        layout.operator("stencil_passes.render_animation", icon="RENDER_ANIMATION")


classes = (VIEW3D_PT_stencil_passes,)


# Registered in order, unregistered in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)
