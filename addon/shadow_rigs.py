"""Planar-shadow rigs as real Blender objects (README › Planar-shadow rigs).

A shadow rig is a collection ``Shadows <receiver>`` inside ``Stencil Passes``, holding
one **shadow** per caster × light: a mesh at the world origin whose geometry nodes
modifier (``shadow_nodes``) projects the caster's evaluated geometry onto the receiver's
fitted plane along the light (``shadow_matrix``), clipped exactly to what can cast, and
lifted by the rig's offset. It follows the light, the caster, the receiver, their
modifiers and animation without Python. Drivers without expressions (single property
reads) feed it the light's energy and "cast shadow" switch and the caster's shadow ray
visibility, so a light of energy 0, a light that casts no shadow or a caster invisible
to shadow rays casts nothing, live, also where the extension is disabled.

Its material darkens what is behind it once per shadow object, however the projected
triangles overlap: EEVEE blends only its front-most layer (Transparency Overlap off),
Cycles turns it fully transparent behind the first transparent layer (Light Path ›
Transparent Depth). The pass sequences draw the shadow objects themselves (stencil
EQUAL / INVERT per light: each pixel darkened once), confined to the receiver.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt
from mathutils import Vector

from .blender_scene import MESH_LIKE, SceneError, light_vector, mesh_world_plane, world_triangles
from .gn_inputs import drive, drive_orthographic, driver_path, set_input
from .rigs import (
    GROUP_TAG,
    RigReport,
    _editable,
    _mark,
    _rig_collection,
    instances_faces,
    is_instancer,
    rig_kind,
    rig_objects,
)
from .shadow_nodes import SHADOW_GROUP_VERSION, shadow_node_group

Array = npt.NDArray[Any]  # an array of any dtype

__all__ = ["build_shadow_rig", "default_lights", "refresh_offsets", "rig_objects", "shadow_material",
           "update_material"]


def _inputs(group: bpy.types.NodeTree) -> dict[str, str]:
    return {item.name: item.identifier for item in group.interface.items_tree
            if getattr(item, "in_out", None) == "INPUT"}


def default_lights(view_layer: bpy.types.ViewLayer) -> list[bpy.types.Object]:
    """The view layer's visible lights that cast shadows (the user's, not generated)."""
    return [o for o in view_layer.objects if o.type == "LIGHT" and rig_kind(o) == "NONE"
            and o.visible_get(view_layer=view_layer) and not o.hide_render
            and bool(getattr(o.data, "use_shadow", True))]


def _spot_fade(mat: bpy.types.Material, light: bpy.types.Object) -> bpy.types.NodeSocket:
    """Nodes computing a spot's cone falloff at the shading point (``core.shading.
    spot_cone``): the point in the light's own space (Texture Coordinate › Object,
    the spot shining along its −Z), its cone read from the light by drivers."""
    tree = mat.node_tree
    nodes, links = tree.nodes, tree.links

    def math(op: str, a: bpy.types.NodeSocket | float, b: bpy.types.NodeSocket | float = 0.0) -> bpy.types.NodeSocket:
        node = nodes.new("ShaderNodeMath")
        node.operation = op
        for socket, value in zip(node.inputs, (a, b), strict=False):
            if isinstance(value, float):
                socket.default_value = value
            else:
                links.new(value, socket)
        return node.outputs[0]

    def driven(name: str, prop: str) -> bpy.types.NodeSocket:
        node = nodes.new("ShaderNodeValue")
        node.name = name
        drive(tree, f'nodes["{name}"].outputs[0].default_value', "LIGHT", light.data, prop)
        return node.outputs[0]

    coords = nodes.new("ShaderNodeTexCoord")
    coords.object = light
    length = nodes.new("ShaderNodeVectorMath")
    length.operation = "LENGTH"
    links.new(coords.outputs["Object"], length.inputs[0])
    xyz = nodes.new("ShaderNodeSeparateXYZ")
    links.new(coords.outputs["Object"], xyz.inputs[0])
    cos_angle = math("MULTIPLY", math("DIVIDE", xyz.outputs["Z"], length.outputs["Value"]), -1.0)
    half = math("MULTIPLY", driven("Spot Size", "spot_size"), 0.5)
    outer = math("COSINE", half)
    # Cycles' cone: smoothstep from cos(size / 2) over (1 - cos(size / 2)) · blend.
    inner = math("ADD", outer, math("MULTIPLY", math("SUBTRACT", 1.0, outer), driven("Spot Blend", "spot_blend")))
    fade = nodes.new("ShaderNodeMapRange")
    fade.interpolation_type = "SMOOTHSTEP"
    fade.clamp = True
    links.new(cos_angle, fade.inputs["Value"])
    links.new(outer, fade.inputs["From Min"])
    links.new(inner, fade.inputs["From Max"])
    return fade.outputs["Result"]


def shadow_material(receiver: bpy.types.Object, light: bpy.types.Object | None = None,
                    closed: bool = False) -> bpy.types.Material:
    """The receiver rig's shadow material (made once, tagged; colour and opacity from
    the receiver's settings). A spot gets its own, faded by its cone. ``closed``: for
    the shadows of closed casters, with backface culling: the flattened faces turned
    away from the light then face away from a camera on the lit side, so EEVEE draws
    one layer (the light-facing faces cover the whole shadow)."""
    spot = light if light is not None and light.data.type == "SPOT" else None
    spot_name = spot.name if spot is not None else ""
    # Owned by pointer (ID custom properties), never found by name: a receiver renamed,
    # and another given its old name, each keep their own material.
    for mat in bpy.data.materials:
        if (mat.get(GROUP_TAG) == "SHADOW_MATERIAL" and mat.get("stencil_passes_receiver") == receiver
                and mat.get("stencil_passes_spot") == spot
                and bool(mat.get("stencil_passes_closed", False)) == closed):
            break
    else:
        suffix = (f", {spot_name}" if spot is not None else "") + (", closed" if closed else "")
        mat = bpy.data.materials.new(f"Stencil Shadow ({receiver.name}{suffix})")
        mat[GROUP_TAG] = "SHADOW_MATERIAL"
        mat["stencil_passes_receiver"] = receiver
        if spot is not None:  # (an ID property cannot hold None: absent means no spot)
            mat["stencil_passes_spot"] = spot
        mat["stencil_passes_closed"] = closed
        if bpy.app.version < (5, 0, 0):
            mat.use_nodes = True
        nodes, links = mat.node_tree.nodes, mat.node_tree.links
        nodes.clear()
        out = nodes.new("ShaderNodeOutputMaterial")
        dark = nodes.new("ShaderNodeEmission")
        dark.name = "Shadow Colour"
        clear = nodes.new("ShaderNodeBsdfTransparent")
        mix = nodes.new("ShaderNodeMixShader")
        mix.name = "Shadow Opacity"
        links.new(clear.outputs[0], mix.inputs[1])
        links.new(dark.outputs[0], mix.inputs[2])
        # Cycles: behind a first transparent layer (the same shadow's other triangles),
        # fully transparent, so overlaps darken once.
        path = nodes.new("ShaderNodeLightPath")
        deeper = nodes.new("ShaderNodeMath")
        deeper.operation = "GREATER_THAN"
        deeper.inputs[1].default_value = 0.5
        links.new(path.outputs["Transparent Depth"], deeper.inputs[0])
        opacity = nodes.new("ShaderNodeMath")
        opacity.name = "Opacity"
        opacity.operation = "MULTIPLY"
        opacity.inputs[1].default_value = 1.0
        links.new(opacity.outputs[0], mix.inputs[0])
        if spot is not None:
            links.new(_spot_fade(mat, spot), opacity.inputs[1])
        once = nodes.new("ShaderNodeMixShader")
        links.new(deeper.outputs[0], once.inputs[0])
        links.new(mix.outputs[0], once.inputs[1])
        links.new(clear.outputs[0], once.inputs[2])
        links.new(once.outputs[0], out.inputs["Surface"])
        for i, node in enumerate(nodes):
            node.location = (200 * i, 0)
        if hasattr(mat, "surface_render_method"):
            mat.surface_render_method = "BLENDED"
        if hasattr(mat, "use_transparency_overlap"):
            mat.use_transparency_overlap = False  # EEVEE: the front-most layer only
        if hasattr(mat, "blend_method"):
            try:
                mat.blend_method = "BLEND"
            except TypeError:
                pass
        mat.use_backface_culling = closed
    update_material(mat, receiver)
    return mat


def update_material(mat: bpy.types.Material, receiver: bpy.types.Object) -> None:
    """The receiver's shadow colour and opacity into one of its shadow materials."""
    settings = receiver.stencil_passes
    rgb = tuple(settings.shadow_color)
    nodes = mat.node_tree.nodes
    nodes["Shadow Colour"].inputs["Color"].default_value = (*rgb, 1.0)
    nodes["Opacity"].inputs[0].default_value = float(settings.shadow_opacity)
    mat.diffuse_color = (*rgb, float(settings.shadow_opacity))  # Workbench and the viewport


def _configure(obj: bpy.types.Object, caster: bpy.types.Object, receiver: bpy.types.Object,
               light: bpy.types.Object, group: bpy.types.NodeTree, material: bpy.types.Material,
               scene: bpy.types.Scene) -> None:
    ids = _inputs(group)
    mod = obj.modifiers.get("Stencil Shadow") or obj.modifiers.new("Stencil Shadow", "NODES")
    mod.node_group = group
    for name, value in (("Caster", caster), ("Receiver", receiver), ("Light", light),
                        ("Is Sun", light.data.type == "SUN"), ("Offset", float(receiver.stencil_passes.shadow_offset)),
                        ("Energy", float(light.data.energy)),
                        ("Light Casts Shadow", bool(getattr(light.data, "use_shadow", True))),
                        ("Caster Casts Shadow", bool(getattr(caster, "visible_shadow", True))),
                        ("Material", material)):
        set_input(mod, ids[name], value)
    # Read through the light object: with the light deleted by hand the driver has no
    # target and gives 0, so the shadow of a light that is gone shows nothing.
    drive(obj, driver_path(mod, ids["Energy"]), "OBJECT", light, "data.energy")
    drive(obj, driver_path(mod, ids["Light Casts Shadow"]), "LIGHT", light.data, "use_shadow")
    drive(obj, driver_path(mod, ids["Caster Casts Shadow"]), "OBJECT", caster, "visible_shadow")
    drive_orthographic(obj, driver_path(mod, ids["Orthographic"]), scene)
    mod.node_group = mod.node_group  # relations are rebuilt on a re-assignment (a Blender behaviour: see rigs.py)
    obj.update_tag()


def _add_shadow(coll: bpy.types.Collection, caster: bpy.types.Object, receiver: bpy.types.Object,
                light: bpy.types.Object, group: bpy.types.NodeTree, material: bpy.types.Material,
                scene: bpy.types.Scene) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(f"{caster.name} Shadow")
    obj = bpy.data.objects.new(f"{caster.name} shadow of {light.name} on {receiver.name}", mesh)
    coll.objects.link(obj)
    _mark(obj, "SHADOW", caster, receiver, scene)
    obj.stencil_passes.rig_light = light
    # A shadow must not cast shadows itself nor light anything; mirrors may see it.
    for attr in ("visible_diffuse", "visible_shadow", "visible_transmission", "visible_volume_scatter"):
        if hasattr(obj, attr):
            setattr(obj, attr, False)
    obj.lock_location = obj.lock_rotation = obj.lock_scale = (True, True, True)
    _configure(obj, caster, receiver, light, group, material, scene)
    # An object-linked slot: the caster's own materials are not the shadow's.
    mesh.materials.append(None)
    obj.material_slots[0].link = "OBJECT"
    obj.material_slots[0].material = material
    return obj


def _check_light(light: bpy.types.Object, receiver: bpy.types.Object, plane: Array) -> None:
    lv = light_vector(light)
    side = float(plane[:3] @ lv[:3] + plane[3] * lv[3])
    if light.data.type == "SUN":
        if abs(side) < 1e-6:
            raise SceneError(f"Sun '{light.name}' is parallel to receiver '{receiver.name}': its light grazes "
                             "the plane and casts no shadow on it: tilt the sun or the receiver")
    elif abs(side) < 1e-6:
        raise SceneError(f"Light '{light.name}' lies in the plane of receiver '{receiver.name}': it casts "
                         "no shadow on it: move the light off the plane")


def _notes(casters: Sequence[bpy.types.Object], lights: Sequence[bpy.types.Object],
           depsgraph: bpy.types.Depsgraph, caster_closed: dict[str, bool]
           ) -> tuple[list[bpy.types.Object], list[str], list[str]]:
    """(the casters kept, what is skipped and why, notes on what is made)."""
    kept, skipped, notes = [], [], []
    for caster in casters:
        if is_instancer(caster):  # what it instances casts (open: no culling assumed)
            caster_closed[caster.name] = False
            if any(o.type in MESH_LIKE and (o.type != "MESH" or len(o.data.polygons))
                   for o in caster.instance_collection.all_objects):
                kept.append(caster)
            else:
                skipped.append(f"'{caster.name}' (its collection has no faces: nothing to cast)")
            continue
        data = world_triangles(caster, depsgraph)
        faces = data.triangle_count
        caster_closed[caster.name] = data.closed
        if faces == 0 and instances_faces(caster, depsgraph):
            faces, caster_closed[caster.name] = 1, False  # a geometry-nodes instancer: its instances cast
        if faces == 0:
            skipped.append(f"'{caster.name}' (no faces: nothing to cast)")
            continue
        kept.append(caster)
        if np.linalg.det(np.array(caster.matrix_world)[:3, :3]) < 0:
            notes.append(f"'{caster.name}' has a negative scale (its shadow keeps the right winding)")
        corners = np.array([caster.matrix_world @ Vector(c) for c in caster.bound_box])
        lo, hi = corners.min(axis=0), corners.max(axis=0)
        for light in lights:
            at = np.array(light.matrix_world.translation)  # where it is, parented or not
            if light.data.type != "SUN" and np.all(lo <= at) and np.all(at <= hi):
                notes.append(f"light '{light.name}' is inside '{caster.name}''s bounds: only what lies "
                             "between the light and the receiver casts")
    for light in lights:
        if float(light.data.energy) <= 0.0:
            notes.append(f"light '{light.name}' has energy 0: its shadows appear when it rises")
    return kept, skipped, notes


def build_shadow_rig(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, receiver: bpy.types.Object,
                     casters: Sequence[bpy.types.Object], lights: Sequence[bpy.types.Object] | None = None) -> RigReport:
    """Make or update the shadow rig of ``receiver``: one shadow per caster × light
    (lights None: the visible lights that cast shadows). Validated before anything
    changes; ``SceneError`` names the object and the fix."""
    report = RigReport(receiver.name, kind="Receiver")
    if receiver.type not in MESH_LIKE:
        raise SceneError(f"Receiver '{receiver.name}' is a {receiver.type.lower()}, not a surface: make the "
                         "receiver the active object (a flat mesh, or a filled curve or text)")
    _editable(receiver, "Receiver")
    settings = receiver.stencil_passes
    if settings.role == "MIRROR":
        raise SceneError(f"'{receiver.name}' is a mirror: a mirror cannot also receive planar shadows "
                         "(remove its mirror rig first)")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    plane = mesh_world_plane(receiver, depsgraph, float(settings.planarity_tolerance), "Shadow receiver")
    for caster in casters:
        if caster == receiver:
            raise SceneError(f"Receiver '{receiver.name}' cannot cast a shadow onto itself: deselect it as a "
                             "caster (the active object receives, the other selected meshes cast)")
        if rig_kind(caster) != "NONE":
            raise SceneError(f"'{caster.name}' is a generated object, not a caster: select the object it was made from")
    meshes = [c for c in casters if c.type in MESH_LIKE or is_instancer(c)]
    report.skipped += [f"'{c.name}' ({c.type.lower()}: casts nothing)" for c in casters
                       if c.type not in MESH_LIKE and c.type != "LIGHT" and not is_instancer(c)]
    if not meshes:
        raise SceneError(f"No caster selected for receiver '{receiver.name}': select the meshes that cast, "
                         "then the receiver last (active)")
    chosen_lights = list(lights) if lights else default_lights(view_layer)
    if not chosen_lights:
        raise SceneError(f"No light casts a shadow onto '{receiver.name}': add a light with Cast Shadow on, "
                         "or select one")
    for light in chosen_lights:
        _check_light(light, receiver, plane)
    closed: dict[str, bool] = {}
    meshes, skipped, notes = _notes(meshes, chosen_lights, depsgraph, closed)
    report.skipped += skipped
    report.notes += notes
    if not meshes:  # nothing would be made: refuse before anything is
        raise SceneError(f"No caster of receiver '{receiver.name}' has faces ({'; '.join(skipped)}): select "
                         "meshes with faces as casters")
    # -- from here on, changes --
    coll = _rig_collection(scene, receiver, "Shadows", report)
    settings.role = "RECEIVER"
    group = shadow_node_group()
    have = {(o.stencil_passes.rig_source, o.stencil_passes.rig_light): o
            for o in rig_objects(receiver, ("SHADOW",), scene)}
    for caster in meshes:
        for light in chosen_lights:
            existing = have.get((caster, light))
            if existing is not None:
                material = shadow_material(receiver, light, closed[caster.name])
                _configure(existing, caster, receiver, light, group, material, scene)  # the light may have changed
                existing.material_slots[0].material = material
                report.kept.append(existing.name)
                continue
            report.created.append(_add_shadow(coll, caster, receiver, light, group,
                                              shadow_material(receiver, light, closed[caster.name]), scene).name)
    view_layer.update()
    return report


def refresh_offsets(receiver: bpy.types.Object) -> None:
    """Push the receiver's shadow offset (and colour, opacity) to its rig's shadows."""
    group = next((g for g in bpy.data.node_groups if g.get(GROUP_TAG) == SHADOW_GROUP_VERSION), None)
    if group is None:
        return
    offset_id = _inputs(group)["Offset"]
    for obj in rig_objects(receiver, ("SHADOW",)):
        mod = obj.modifiers.get("Stencil Shadow")
        if mod is not None:
            set_input(mod, offset_id, float(receiver.stencil_passes.shadow_offset))
            obj.update_tag()
