"""Per-object and per-scene settings (stored in the .blend as ID properties, so a file
keeps them even where the extension is disabled)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty

ROLE_ITEMS = (
    ("NONE", "Regular", "Drawn normally; casts shadows when enabled"),
    ("MIRROR", "Mirror", "A planar mirror: shows the scene reflected, blended with its alpha"),
    ("RECEIVER", "Shadow Receiver", "A planar surface that receives planar shadows"),
)


RIG_KIND_ITEMS = (
    ("NONE", "None", "An object of the user's (not generated)"),
    ("REFLECTION", "Reflection", "The reflection of rig_source in the mirror rig_plane"),
    ("REFLECTED_LIGHT", "Reflected Light", "The light rig_source reflected in the mirror rig_plane"),
    ("SHADOW", "Shadow", "The planar shadow of rig_source cast by rig_light on rig_plane"),
    ("FRAME", "Frame", "A helper empty of a rig: the mirror's plane frame and its flip"),
)


def _on_shadow_setting(settings: bpy.types.PropertyGroup, _context: bpy.types.Context) -> None:
    # The shadows' geometry nodes take the offset as an input: refresh them (a file
    # opened without the extension keeps the last value). (A named function: with
    # postponed annotations Blender evaluates the property from a string, where a
    # lambda would not see this module.)
    from . import shadow_rigs

    receiver = settings.id_data
    shadow_rigs.refresh_offsets(receiver)
    if receiver.stencil_passes.rig_collection is not None and receiver.stencil_passes.role == "RECEIVER":
        for obj in shadow_rigs.rig_objects(receiver, ("SHADOW",)):
            if obj.material_slots and obj.material_slots[0].material is not None:
                shadow_rigs.update_material(obj.material_slots[0].material, receiver)


class StencilPassesObjectSettings(bpy.types.PropertyGroup):
    rig_kind: EnumProperty(  # type: ignore[valid-type]
        name="Rig Kind", description="What the extension generated this object as (None: the user's own)",
        items=RIG_KIND_ITEMS, default="NONE",
    )
    # Pointers, not names: renames keep the rig, and nothing holds a Python reference.
    rig_source: PointerProperty(  # type: ignore[valid-type]
        name="Source", description="The object this one was generated from", type=bpy.types.Object,
    )
    rig_plane: PointerProperty(  # type: ignore[valid-type]
        name="Plane", description="The mirror or receiver whose plane this object uses", type=bpy.types.Object,
    )
    rig_light: PointerProperty(  # type: ignore[valid-type]
        name="Light", description="The light of a generated shadow", type=bpy.types.Object,
    )
    rig_collection: PointerProperty(  # type: ignore[valid-type]
        name="Rig Collection", description="The collection holding this mirror's generated objects (in the "
        "scene its rig was last made in: each scene has its own, see rig_scene)",
        type=bpy.types.Collection,
    )
    rig_scene: PointerProperty(  # type: ignore[valid-type]
        name="Rig Scene", description="The scene whose rig this generated object belongs to (scenes that "
        "share objects through Linked Copy each have their own rigs)", type=bpy.types.Scene,
    )
    rig_order: IntProperty(  # type: ignore[valid-type]
        name="Rig Order", description="Position of this mirror in the sidebar's list; its index in the "
        "baked mirror mask is its rank in that order (1, 2, ...)", default=0, min=0,
    )
    mirror_surface: EnumProperty(  # type: ignore[valid-type]
        name="Mirror Surface", description="How the mirror's surface lies over its reflection",
        items=(
            ("OPACITY", "Opacity", "The book's way: the surface blended over the reflection with one opacity "
             "(Mirror Alpha)"),
            ("MATERIAL", "From Material", "As a perfect mirror of its material: the reflection times the Fresnel "
             "reflectance of its IOR, tinted by the base colour where metallic; the surface over it with 1 minus "
             "that reflectance"),
        ),
        default="OPACITY",
    )
    mirror_two_sided: BoolProperty(  # type: ignore[valid-type]
        name="Two-Sided", description="Reflect when seen from behind too (a one-sided mirror shows its "
        "material from behind)", default=False,
    )
    shadow_offset: FloatProperty(  # type: ignore[valid-type]
        name="Shadow Offset", description="Lift of this receiver's rig shadows along its normal, against "
        "z-fighting", default=0.001, min=0.0, max=0.01, unit="LENGTH", precision=4,
        update=_on_shadow_setting,
    )
    shadow_color: FloatVectorProperty(  # type: ignore[valid-type]
        name="Shadow Colour", description="Colour of this receiver's rig shadows", subtype="COLOR",
        size=3, min=0.0, max=1.0, default=(0.0, 0.0, 0.0), update=_on_shadow_setting,
    )
    shadow_opacity: FloatProperty(  # type: ignore[valid-type]
        name="Shadow Opacity", description="How much a rig shadow darkens its receiver (once per light)",
        default=0.5, min=0.0, max=1.0, subtype="FACTOR", update=_on_shadow_setting,
    )
    shadow_model: EnumProperty(  # type: ignore[valid-type]
        name="Shadow Model", description="How planar shadows darken this receiver",
        items=(
            ("CLASSIC", "Classic", "The shadow colour blended once per light (the book's)"),
            ("LIGHT_REMOVED", "Light Removed", "A shadowed pixel is shaded without that light: no highlight "
             "inside a shadow; where two lights' shadows overlap only the ambient is left"),
        ),
        default="CLASSIC",
    )
    role: EnumProperty(  # type: ignore[valid-type]
        name="Role", description="What this object is in the stencil passes", items=ROLE_ITEMS, default="NONE",
    )
    mirror_alpha: FloatProperty(  # type: ignore[valid-type]
        name="Mirror Alpha", description="Opacity of the mirror surface over its reflection",
        default=0.3, min=0.0, max=1.0, subtype="FACTOR",
    )
    cast_shadow: BoolProperty(  # type: ignore[valid-type]
        name="Cast Planar Shadow", description="Project this object onto shadow receivers", default=True,
    )
    planarity_tolerance: FloatProperty(  # type: ignore[valid-type]
        name="Planarity Tolerance", description="Largest distance of a vertex from the fitted plane",
        default=0.001, min=0.0, soft_max=0.1, unit="LENGTH", precision=4,
    )


def _redraw_views(_settings: bpy.types.PropertyGroup, context: bpy.types.Context) -> None:
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


STENCIL_VIEW_PASSES = (
    ("clear", "After the Clear", "The stencil after the first clear (all zero)"),
    ("opaque", "After the Opaque Scene", "The stencil after the real world's opaque pass"),
    ("mark", "After Mirror Marks", "The stencil right after a mirror's mark (level → level + 1)"),
    ("reset", "After Mirror Resets", "The stencil after a marked mirror's depth and colour reset"),
    ("reflect", "After Reflections", "The stencil after a mirror's reflection pass"),
    ("shadow_mark", "After Receiver Marks", "The stencil after a shadow receiver's mark"),
    ("shadow", "After Shadows", "The stencil after a shadow pass (the per-light shadow bit)"),
    ("shadow_unmark", "After Receiver Unmarks", "The stencil after a receiver's bits are cleared again"),
    ("unlight", "After Light Removal", "The stencil after a light-removed receiver redraw"),
    ("surface", "After Mirror Surfaces", "The stencil after a mirror surface is blended"),
    ("unwind", "After Mirror Unwinds", "The stencil after a mirror's level is taken back (DECR)"),
    ("transparent", "After Transparent Objects", "The stencil after the see-through objects are blended"),
)


_SAMPLE_COUNTS = (
    ("1", "Off", "One sample per pixel, at its centre"),
    ("2", "2×", "Two samples per pixel"),
    ("4", "4×", "Four samples per pixel"),
    ("8", "8×", "Eight samples per pixel"),
)


class StencilPassesSceneSettings(bpy.types.PropertyGroup):
    active_rig_index: IntProperty(  # type: ignore[valid-type]
        name="Active Rig", description="The rig selected in the sidebar's list", default=0, min=0,
    )
    viewport_composite: BoolProperty(  # type: ignore[valid-type]
        name="Viewport Composite", description="Show the stencil result (reflections in mirrors, shadows on "
        "receivers) over the 3D views; generated objects outside their mirror or receiver are masked",
        default=False, update=_redraw_views,
    )
    stencil_view: BoolProperty(  # type: ignore[valid-type]
        name="Stencil View", description="Show the composite's stencil buffer as false colours instead "
        "(legend in the sidebar)", default=False, update=_redraw_views,
    )
    stencil_view_pass: EnumProperty(  # type: ignore[valid-type]
        name="After Pass", description="Which pass of the sequence the stencil view shows the stencil after "
        "(with Level and Occurrence: passes are picked by what they are, not by their labels)",
        items=STENCIL_VIEW_PASSES, default="mark", update=_redraw_views,
    )
    stencil_view_level: IntProperty(  # type: ignore[valid-type]
        name="Level", description="The stencil recursion level of the pass: 0 = the real world, 1 = seen in a "
        "mirror, 2 = in a mirror in a mirror", default=0, min=0, max=15, update=_redraw_views,
    )
    stencil_view_occurrence: IntProperty(  # type: ignore[valid-type]
        name="Occurrence", description="Which pass of that kind and level, in sequence order (0 = the first; "
        "one per mirror, light or receiver)", default=0, min=0, max=255, update=_redraw_views,
    )
    executor: EnumProperty(  # type: ignore[valid-type]
        name="Executor", description="Which device runs the pass sequences",
        items=(
            ("GPU", "GPU", "Blender's gpu module, stencil emulated with integer images (fast)"),
            ("REFERENCE", "Reference", "The exact CPU reference device (slow, the oracle)"),
        ),
        default="GPU",
    )
    color_format: EnumProperty(  # type: ignore[valid-type]
        name="Render Target", description="The D3D12 format of the colour target the passes draw into (blending "
        "sees what it stores)",
        items=(
            ("R32G32B32A32_FLOAT", "RGBA 32F", "32-bit float per channel: nothing is rounded"),
            ("R16G16B16A16_FLOAT", "RGBA 16F", "Half floats: every write rounded to half precision"),
            ("R8G8B8A8_UNORM", "RGBA 8 UNORM", "8 bits per channel, as the book's back buffer: every blend "
             "rounds to 1/255 and clamps to [0, 1]"),
            ("R8G8B8A8_UNORM_SRGB", "RGBA 8 sRGB", "8 bits per channel sRGB-encoded: blending in linear, "
             "stored through the sRGB curve"),
        ),
        default="R32G32B32A32_FLOAT",
    )
    sample_count: EnumProperty(  # type: ignore[valid-type]
        name="MSAA", description="Samples per pixel of renders and bakes (D3D12 MSAA at the standard sample "
        "positions): coverage, depth and stencil per sample, colour shaded once per pixel and resolved to the "
        "mean; bakes' masks, stencil and Z are sample 0's. Each sample costs about one more render",
        items=_SAMPLE_COUNTS, default="1",
    )
    viewport_sample_count: EnumProperty(  # type: ignore[valid-type]
        name="Viewport MSAA", description="Samples per pixel of the viewport composite (as MSAA; each sample "
        "costs about one more composite after a change)",
        items=_SAMPLE_COUNTS, default="1", update=_redraw_views,
    )
    depth_format: EnumProperty(  # type: ignore[valid-type]
        name="Depth Format", description="The D3D12 depth/stencil format the passes run in",
        items=(
            ("D24_UNORM_S8_UINT", "D24 UNORM S8", "24-bit normalised depth, 8-bit stencil"),
            ("D32_FLOAT_S8X24_UINT", "D32 FLOAT S8", "32-bit float depth, 8-bit stencil"),
        ),
        default="D24_UNORM_S8_UINT",
    )
    mirror_depth: IntProperty(  # type: ignore[valid-type]
        name="Mirror Recursion", description="Mirrors seen in mirrors, to this depth", default=1, min=0, max=3,
    )
    use_stencil: BoolProperty(  # type: ignore[valid-type]
        name="Stencil Test", description="Teaching: off draws reflections without the stencil test, so they "
        "spill past the mirror", default=True, update=_redraw_views)
    flip_winding: BoolProperty(  # type: ignore[valid-type]
        name="Flip Winding", description="Teaching: off keeps the winding of reflected triangles, so back-face "
        "culling removes their front faces (the reflection is inside out)", default=True, update=_redraw_views)
    shadow_lift: BoolProperty(  # type: ignore[valid-type]
        name="Shadow Lift", description="Teaching: off draws shadows on the receiver plane itself (z-fighting)",
        default=True, update=_redraw_views)
    prevent_double_blend: BoolProperty(  # type: ignore[valid-type]
        name="Darken Once", description="Teaching: off lets every overlapping shadow triangle blend again "
        "(dark overlaps)", default=True, update=_redraw_views)
    two_sided_mirrors: BoolProperty(  # type: ignore[valid-type]
        name="Two-Sided Mirrors", description="Teaching: every mirror reflects from behind too",
        default=False, update=_redraw_views)
    book_sequence: BoolProperty(  # type: ignore[valid-type]
        name="The Book's Sequence", description="the draw list of the book's stencil demo exactly, instead of the "
        "improved one", default=False, update=_redraw_views)
    clip_at_mirror: BoolProperty(  # type: ignore[valid-type]
        name="Clip at Mirror", description="Nothing behind a mirror's plane shows in it", default=True)
    confine_to_receiver: BoolProperty(  # type: ignore[valid-type]
        name="Confine to Receiver", description="No shadow past the receiver's edge", default=True)
    no_anti_shadows: BoolProperty(  # type: ignore[valid-type]
        name="No Anti-Shadows", description="What lies below a receiver or beyond a point light casts nothing",
        default=True)
    shadows_in_mirrors: BoolProperty(  # type: ignore[valid-type]
        name="Shadows in Mirrors", description="Mirrors show the planar shadows too", default=True)
    shadow_alpha: FloatProperty(  # type: ignore[valid-type]
        name="Shadow Alpha", description="Opacity of shadows on receivers without a shadow rig",
        default=0.5, min=0.0, max=1.0, subtype="FACTOR",
    )
    shadow_offset: FloatProperty(  # type: ignore[valid-type]
        name="Shadow Offset", description="Lift of the shadow along the receiver normal (against z-fighting)",
        default=0.002, min=0.0, soft_max=0.05, unit="LENGTH", precision=4,
    )


class StencilPassesViewLayerSettings(bpy.types.PropertyGroup):
    """Render passes of the Stencil Passes engine that a view layer opts into."""

    per_pass_snapshots: BoolProperty(  # type: ignore[valid-type]
        name="Per-Pass Snapshots",
        description="Also write the colour and raw stencil after every pass as render passes "
        "(PassNN_<label>, PassNN_<label>_Stencil): costs a read-back per pass",
        default=False,
    )


classes = (StencilPassesObjectSettings, StencilPassesSceneSettings, StencilPassesViewLayerSettings)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.stencil_passes = PointerProperty(type=StencilPassesObjectSettings)
    bpy.types.Scene.stencil_passes = PointerProperty(type=StencilPassesSceneSettings)
    bpy.types.ViewLayer.stencil_passes = PointerProperty(type=StencilPassesViewLayerSettings)


def unregister() -> None:
    del bpy.types.ViewLayer.stencil_passes
    del bpy.types.Scene.stencil_passes
    del bpy.types.Object.stencil_passes
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
