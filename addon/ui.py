"""The sidebar tab of the 3D viewport (N panel › Stencil) and the Object › Stencil menu."""

from __future__ import annotations

import bpy


def _rig_role(obj: bpy.types.Object) -> str:
    s = getattr(obj, "stencil_passes", None)
    if s is None or s.rig_kind != "NONE":
        return ""
    return s.role if s.role in ("MIRROR", "RECEIVER") else ""


class STENCIL_PASSES_UL_rigs(bpy.types.UIList):
    """The scene's mirrors and shadow receivers: role, mask index, sources, lights."""

    def draw_item(self, context: bpy.types.Context, layout: bpy.types.UILayout, data: object, item: object,
                  icon: int, active_data: object, active_property: str, index: int = 0, flt_flag: int = 0) -> None:
        from . import rigs

        obj = item
        role = _rig_role(obj)
        row = layout.row(align=True)
        if role == "MIRROR":
            mirrors = rigs.mirror_objects(context.scene)
            mask = mirrors.index(obj) + 1 if obj in mirrors else 0
            sources = len(rigs.rig_objects(obj, ("REFLECTION",), context.scene))
            lights = len(rigs.rig_objects(obj, ("REFLECTED_LIGHT",), context.scene))
            row.label(text=obj.name, icon="MOD_MIRROR")  # type: ignore[attr-defined]
            rigged = rigs.rig_collection_of(obj, context.scene) is not None
            row.label(text=f"mask {mask} · {sources} src · {lights} lights" if rigged else f"mask {mask} · all")
        else:
            shadows = rigs.rig_objects(obj, ("SHADOW",), context.scene)
            casters = len({o.stencil_passes.rig_source for o in shadows})
            lights = len({o.stencil_passes.rig_light for o in shadows})
            row.label(text=obj.name, icon="LIGHT_SUN")  # type: ignore[attr-defined]
            row.label(text=f"receiver · {casters} casters · {lights} lights")

    def filter_items(self, context: bpy.types.Context, data: object, propname: str) -> tuple[list[int], list[int]]:
        objects = getattr(data, propname)
        flags = [self.bitflag_filter_item if _rig_role(o) else 0 for o in objects]
        return flags, []


class VIEW3D_PT_stencil_passes(bpy.types.Panel):
    bl_label = "Stencil Passes"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Stencil"

    def draw(self, context: bpy.types.Context) -> None:
        from . import rigs, runtime

        layout = self.layout
        scene = context.scene
        settings = scene.stencil_passes
        layout.label(text="Rigs")
        layout.template_list("STENCIL_PASSES_UL_rigs", "", scene, "objects", settings, "active_rig_index", rows=3)
        row = layout.row(align=True)
        row.operator("stencil_passes.add_mirror", icon="ADD", text="Mirror")
        row.operator("stencil_passes.add_planar_shadow", icon="LIGHT_SUN", text="Shadow")
        row.operator("stencil_passes.remove_rig", icon="REMOVE", text="Remove")
        broken = rigs.problems(scene)
        if broken:
            box = layout.box()
            box.label(text="Broken rigs", icon="ERROR")
            for name, what in broken[:8]:
                box.label(text=f"{name}: {what}")
            box.operator("stencil_passes.repair_rigs", icon="TOOL_SETTINGS", text="Repair")
        if runtime.last_viewport_error:
            layout.label(text=runtime.last_viewport_error, icon="ERROR")
        col = layout.column(heading="Viewport")
        col.prop(settings, "viewport_composite")
        sub = col.row(align=True)
        sub.active = settings.viewport_composite
        sub.prop(settings, "stencil_view")
        sub = col.row(align=True)
        sub.active = settings.viewport_composite
        sub.prop(settings, "viewport_sample_count")
        if settings.stencil_view:
            box = layout.box()
            box.active = settings.viewport_composite
            box.prop(settings, "stencil_view_pass", text="After")
            row = box.row(align=True)
            row.prop(settings, "stencil_view_level")
            row.prop(settings, "stencil_view_occurrence", text="#")
            if runtime.stencil_view_note:
                box.label(text=runtime.stencil_view_note, icon="INFO")
            box.label(text="Legend: value (bits) colour RGB, pixels")
            grid = box.grid_flow(columns=2, align=True)
            for value, colour, count in runtime.stencil_legend[:32]:
                grid.label(text=f"{value:3d} ({value:08b})  {colour[0]:.2f} {colour[1]:.2f} {colour[2]:.2f}  {count}")
        layout.use_property_split = True
        col = layout.column()
        col.prop(settings, "executor")
        col.prop(settings, "depth_format")
        col.prop(settings, "color_format")
        col.prop(settings, "sample_count")
        col.prop(settings, "mirror_depth")
        col.prop(settings, "no_anti_shadows")
        col.prop(settings, "shadows_in_mirrors")
        col.prop(settings, "shadow_alpha")
        col.prop(settings, "shadow_offset")
        teach = layout.column(heading="Teaching")
        for name in ("book_sequence", "use_stencil", "flip_winding", "clip_at_mirror", "two_sided_mirrors",
                     "shadow_lift", "prevent_double_blend", "confine_to_receiver"):
            teach.prop(settings, name)
        obj = context.object
        if obj is not None and obj.type in rigs.MESH_LIKE:
            box = layout.box()
            box.label(text=obj.name, icon="OBJECT_DATA")
            s = obj.stencil_passes
            if s.rig_kind != "NONE":
                box.label(text=f"Generated {s.rig_kind.lower().replace('_', ' ')}")
                box.prop(s, "rig_source")
                box.prop(s, "rig_plane")
            else:
                box.prop(s, "role")
                if s.role == "MIRROR":
                    box.prop(s, "mirror_surface")
                    if s.mirror_surface == "OPACITY":
                        box.prop(s, "mirror_alpha")
                    box.prop(s, "mirror_two_sided")
                if s.role == "RECEIVER":
                    box.prop(s, "shadow_model")
                    box.prop(s, "shadow_color")
                    box.prop(s, "shadow_opacity")
                    box.prop(s, "shadow_offset")
                if s.role != "NONE":
                    box.prop(s, "planarity_tolerance")
                box.prop(s, "cast_shadow")
        self.draw_self_test(layout)
        layout.operator("stencil_passes.bake_mask", icon="IMAGE_RGB_ALPHA")
        layout.operator("stencil_passes.render_frame", icon="RENDER_STILL")
        layout.operator("stencil_passes.render_animation", icon="RENDER_ANIMATION")

    @staticmethod
    def draw_self_test(layout: bpy.types.UILayout) -> None:
        """The GPU self-test's last outcome on this GPU (without probing anything) and
        its button."""
        from . import gpu_probe
        from .gpu import caps, selftest

        box = layout.box()
        row = box.row()
        row.label(text="GPU Self-Test", icon="CHECKMARK")
        row.operator("stencil_passes.self_test", text="Run")
        probed = caps.known()
        if not gpu_probe.gpu_available():
            box.label(text="No GPU here: renders use the reference device", icon="ERROR")
        elif probed is None:
            box.label(text="Not run yet (it runs once on first GPU use)")
        else:
            last = selftest.last_result(probed.gpu_key)
            if not last:
                box.label(text=f"Not run yet on {probed.renderer}")
            else:
                usable = last.get("usable")
                box.label(text=f"{probed.renderer}: " + (f"paths '{usable}'" if usable else "no path passed"),
                          icon="INFO" if usable == "default" else "ERROR")
                for name, outcome in last.get("outcome", {}).items():
                    box.label(text=f"{'pass' if outcome['passed'] else 'FAIL'}  {name}  "
                                   f"{outcome['agreement'] * 100:.2f} %")


class VIEW3D_MT_stencil_passes(bpy.types.Menu):
    """Stencil mirrors and planar shadows"""

    bl_label = "Stencil"
    bl_idname = "VIEW3D_MT_stencil_passes"

    def draw(self, context: bpy.types.Context) -> None:
        layout = self.layout
        layout.operator("stencil_passes.add_mirror", icon="MOD_MIRROR")
        layout.operator("stencil_passes.add_planar_shadow", icon="LIGHT_SUN")
        layout.operator("stencil_passes.remove_rig", icon="REMOVE")
        layout.separator()
        layout.operator("stencil_passes.bake_mask", icon="IMAGE_RGB_ALPHA")
        layout.operator("stencil_passes.self_test", icon="CHECKMARK")
        layout.operator("stencil_passes.render_frame", icon="RENDER_STILL")
        layout.operator("stencil_passes.render_animation", icon="RENDER_ANIMATION")


def _object_menu(self: bpy.types.Menu, context: bpy.types.Context) -> None:
    self.layout.menu(VIEW3D_MT_stencil_passes.bl_idname)


classes = (STENCIL_PASSES_UL_rigs, VIEW3D_PT_stencil_passes, VIEW3D_MT_stencil_passes)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.VIEW3D_MT_object.append(_object_menu)


def unregister() -> None:
    bpy.types.VIEW3D_MT_object.remove(_object_menu)
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
