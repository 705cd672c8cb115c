"""Mirror rigs as real Blender objects (README › Mirror rigs).

A mirror rig is a collection ``Mirror <name>`` inside the scene's ``Stencil Passes``
collection, holding:

- one **reflection** per source: a mesh object at the world origin whose geometry
  nodes modifier reads the source's evaluated geometry (Object Info, Relative) and the
  mirror's evaluated geometry, fits the mirror plane (mean position, mean face normal),
  reflects every point about it and flips the faces, so the result is world geometry
  R · source with outward normals: real geometry (not instances) that follows moves,
  rotations, scale, parenting, constraints, modifiers and animation of the source and
  the mirror with no Python at all (a file keeps working where the extension is off);
- one **reflected light** per scene light: a light object sharing the source's light
  data, placed by constraints only: an Empty ``F`` parented to the mirror, whose XY
  plane is the mirror plane, a child Empty ``Fs`` scaled (1, 1, −1), and the light
  parented to ``Fs`` with a Copy Transforms constraint (target the source light, target
  space Custom = ``F``, owner space Local): its world matrix is F·S·F⁻¹·M = R·M. Its
  light linking lights only the rig's reflections, so it never lights the real scene.

Every generated object carries ``obj.stencil_passes`` pointers (``rig_kind``,
``rig_source``, ``rig_plane``): the pass sequences read the rig from these, so hiding
a reflection or giving it another material changes the bake. No function here keeps a
Python reference to an ID past its call.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt
from mathutils import Matrix, Vector

from .blender_scene import MESH_LIKE, SceneError, article, camera_eye, mesh_world_plane, rig_collection_of
from .gn_inputs import drive_orthographic, driver_path, set_input

Array = npt.NDArray[Any]  # an array of any dtype

__all__ = [
    "MESH_LIKE",
    "RigReport",
    "build_mirror_rig",
    "default_sources",
    "instances_faces",
    "mirror_objects",
    "reflection_node_group",
    "remove_rigs",
    "rig_collection_of",
    "rig_objects",
]

ROOT_COLLECTION = "Stencil Passes"
GROUP_TAG = "stencil_passes_group"
REFLECTION_GROUP_VERSION = "REFLECTION_2"  # 2: nothing without the mirror's faces
OLD_GROUP_VERSIONS = ("REFLECTION_1",)


@dataclass
class RigReport:
    """What a rig operation did, in words an artist reads in the status bar."""

    mirror: str
    created: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    repaired: list[str] = field(default_factory=list)  # what a hand edit broke and this put right
    removed: list[str] = field(default_factory=list)  # generated objects whose input is gone
    notes: list[str] = field(default_factory=list)  # made, but worth knowing

    kind: str = "Mirror"

    def message(self) -> str:
        parts = [f"{self.kind} '{self.mirror}':"]
        parts.append(f"{len(self.created)} created" + (f" ({', '.join(self.created)})" if self.created else ""))
        parts.append(f"{len(self.kept)} kept")
        for label, items in (("repaired", self.repaired), ("removed", self.removed), ("skipped", self.skipped)):
            if items:
                parts.append(f"; {label}: " + "; ".join(items))
        if self.notes:
            parts.append("; note: " + "; ".join(self.notes))
        return " ".join(parts).replace(" ;", ";")


# -- lookup -----------------------------------------------------------------------------


def _settings(obj: bpy.types.Object) -> bpy.types.PropertyGroup | None:
    return getattr(obj, "stencil_passes", None)


def rig_kind(obj: bpy.types.Object) -> str:
    s = _settings(obj)
    return str(s.rig_kind) if s is not None else "NONE"


def rig_objects(mirror: bpy.types.Object, kinds: Iterable[str] | None = None,
                scene: bpy.types.Scene | None = None) -> list[bpy.types.Object]:
    """Generated objects whose ``rig_plane`` is ``mirror`` (or receiver): of its rig in
    ``scene`` (those of an older version, which name no scene, count for every scene),
    or in every scene."""
    wanted = set(kinds) if kinds is not None else {"REFLECTION", "REFLECTED_LIGHT", "FRAME", "SHADOW"}
    return [o for o in bpy.data.objects
            if rig_kind(o) in wanted and o.stencil_passes.rig_plane == mirror
            and (scene is None or o.stencil_passes.rig_scene in (None, scene))]


def mirror_objects(scene: bpy.types.Scene) -> list[bpy.types.Object]:
    """The scene's mirrors in the sidebar's order (rig order, then name): the baked
    mirror mask gives the n-th of them the index n (1, 2, ...)."""
    mirrors = [o for o in scene.objects if (s := _settings(o)) is not None and s.role == "MIRROR"]
    return sorted(mirrors, key=lambda o: (o.stencil_passes.rig_order or 1 << 30, o.name))


def _editable(obj: bpy.types.Object, what: str) -> None:
    if obj.library is not None or (obj.override_library is not None and obj.override_library.is_system_override):
        lib = obj.library.filepath if obj.library is not None else "a library override"
        raise SceneError(f"{what} '{obj.name}' is linked from {lib} and cannot be rigged: make it local "
                         "(Object › Relations › Make Local) or override it first")


def default_sources(view_layer: bpy.types.ViewLayer, mirror: bpy.types.Object,
                    plane: Array) -> list[bpy.types.Object]:
    """Every visible renderable object with a point of its bounding box on the
    mirror's front side: what a mirror reflects when no source is selected. Other
    mirrors and generated objects are left out (mirrors see each other through the
    recursion setting)."""
    found = []
    for obj in view_layer.objects:
        if obj == mirror or obj.type not in MESH_LIKE or rig_kind(obj) != "NONE":
            continue
        s = _settings(obj)
        if s is not None and s.role == "MIRROR":
            continue
        if not obj.visible_get(view_layer=view_layer) or obj.hide_render:
            continue
        corners = np.array([obj.matrix_world @ Vector(c) for c in obj.bound_box], dtype=np.float64)
        if np.any(corners @ plane[:3] + plane[3] > 1e-6):
            found.append(obj)
    return found


# -- the reflection node group ----------------------------------------------------------


def reflection_node_group() -> bpy.types.NodeTree:
    """The geometry-nodes group that reflects a source about a mirror's fitted plane
    (one, shared by every reflection; found by its tag, so a rename keeps it)."""
    for group in bpy.data.node_groups:
        if group.get(GROUP_TAG) == REFLECTION_GROUP_VERSION:
            return group
    ng = bpy.data.node_groups.new("Stencil Passes Reflection", "GeometryNodeTree")
    ng[GROUP_TAG] = REFLECTION_GROUP_VERSION
    ng.interface.new_socket("Source", in_out="INPUT", socket_type="NodeSocketObject")
    ng.interface.new_socket("Mirror", in_out="INPUT", socket_type="NodeSocketObject")
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = ng.nodes, ng.links
    group_in = nodes.new("NodeGroupInput")
    group_out = nodes.new("NodeGroupOutput")

    def object_geometry(socket: str) -> bpy.types.NodeSocket:
        info = nodes.new("GeometryNodeObjectInfo")
        info.transform_space = "RELATIVE"  # world space: the reflection sits at the origin
        links.new(group_in.outputs[socket], info.inputs["Object"])
        realize = nodes.new("GeometryNodeRealizeInstances")
        links.new(info.outputs["Geometry"], realize.inputs["Geometry"])
        return realize.outputs["Geometry"]

    source = object_geometry("Source")
    mirror = object_geometry("Mirror")

    def statistic(domain: str, attribute: bpy.types.NodeSocket) -> bpy.types.NodeSocket:
        stat = nodes.new("GeometryNodeAttributeStatistic")
        stat.data_type = "FLOAT_VECTOR"
        stat.domain = domain
        links.new(mirror, stat.inputs["Geometry"])
        links.new(attribute, stat.inputs["Attribute"])
        return stat.outputs["Mean"]

    def vector_math(op: str, *inputs: bpy.types.NodeSocket | None) -> bpy.types.Node:
        node = nodes.new("ShaderNodeVectorMath")
        node.operation = op
        for i, socket in enumerate(inputs):
            if socket is not None:
                links.new(socket, node.inputs[i])
        return node

    # The plane: mean of the mirror's points and mean of its face normals (a planar
    # mirror's faces all share the normal; the extension refuses other mirrors).
    centre = statistic("POINT", nodes.new("GeometryNodeInputPosition").outputs["Position"])
    mean_normal = statistic("FACE", nodes.new("GeometryNodeInputNormal").outputs["Normal"])
    normal = vector_math("NORMALIZE", mean_normal).outputs["Vector"]
    # p' = p - 2 ((p - c) . n) n
    position = nodes.new("GeometryNodeInputPosition").outputs["Position"]
    offset_from_plane = vector_math("SUBTRACT", position, centre).outputs["Vector"]
    distance = vector_math("DOT_PRODUCT", offset_from_plane, normal).outputs["Value"]
    twice = nodes.new("ShaderNodeMath")
    twice.operation = "MULTIPLY"
    links.new(distance, twice.inputs[0])
    twice.inputs[1].default_value = -2.0
    move = vector_math("SCALE", normal)
    links.new(twice.outputs["Value"], move.inputs["Scale"])
    set_position = nodes.new("GeometryNodeSetPosition")
    links.new(source, set_position.inputs["Geometry"])
    links.new(move.outputs["Vector"], set_position.inputs["Offset"])
    # A reflection turns a surface inside out: flip the faces back so they face outward.
    flip = nodes.new("GeometryNodeFlipFaces")
    links.new(set_position.outputs["Geometry"], flip.inputs["Mesh"])
    # No mirror (deleted by hand, or without faces): nothing, rather than the source
    # turned inside out in place, visible to the camera.
    faces = nodes.new("GeometryNodeAttributeDomainSize")
    faces.component = "MESH"
    links.new(mirror, faces.inputs["Geometry"])
    has_mirror = nodes.new("FunctionNodeCompare")
    has_mirror.data_type = "INT"
    has_mirror.operation = "GREATER_THAN"
    # The INT sockets by name and type (4.x lists every type's A and B; 5.3 only one pair).
    a_in, b_in = (next(sock for sock in has_mirror.inputs if sock.name == name and sock.type == "INT")
                  for name in ("A", "B"))
    links.new(faces.outputs["Face Count"], a_in)
    b_in.default_value = 0
    switch = nodes.new("GeometryNodeSwitch")
    switch.input_type = "GEOMETRY"
    links.new(has_mirror.outputs["Result"], switch.inputs[0])
    links.new(flip.outputs["Mesh"], switch.inputs[2])  # True: the reflection (False: nothing)
    links.new(switch.outputs[0], group_out.inputs["Geometry"])
    for i, node in enumerate(nodes):
        node.location = (200 * (i % 8), -200 * (i // 8))
    return ng


def _group_input(group: bpy.types.NodeTree, name: str) -> str:
    return next(str(item.identifier) for item in group.interface.items_tree
                if getattr(item, "in_out", None) == "INPUT" and item.name == name)


# -- building ---------------------------------------------------------------------------


def _rig_collection(scene: bpy.types.Scene, mirror: bpy.types.Object, prefix: str = "Mirror",
                    report: RigReport | None = None) -> bpy.types.Collection:
    """The rig's collection in ``scene`` (made, or linked back under the scene's own
    ``Stencil Passes``), with every generated object of the rig linked in it again: a
    collection deleted or unlinked by hand, or an object moved out of it, is repaired
    (and said in ``report``). Each scene has its own: a mirror shared by Linked Copy
    scenes gets one rig per scene."""
    settings = mirror.stencil_passes
    coll = rig_collection_of(mirror, scene)
    if coll is None:
        coll = bpy.data.collections.new(f"{prefix} {mirror.name}")
    coll[GROUP_TAG] = "RIG"
    coll["stencil_passes_owner"] = mirror
    coll["stencil_passes_scene"] = scene  # (a rig of an older version is adopted here)
    settings.rig_collection = coll
    root = _root(scene, report)
    if coll not in scene.collection.children_recursive:
        root.children.link(coll)
        if report is not None and rig_objects(mirror, scene=scene):
            report.repaired.append(f"the rig collection '{coll.name}' linked into scene '{scene.name}'")
    for obj in rig_objects(mirror, scene=scene):
        obj.stencil_passes.rig_scene = scene
        if coll not in obj.users_collection:
            coll.objects.link(obj)
            if report is not None:
                report.repaired.append(f"'{obj.name}' linked back into '{coll.name}'")
    return coll


def foreign_roots(scene: bpy.types.Scene) -> list[bpy.types.Collection]:
    """Other scenes' ``Stencil Passes`` or rig collections linked into ``scene`` (a Linked
    Copy links every collection of the scene it copies; a rig collection may be linked
    by hand): their generated objects would show here."""
    foreign: list[bpy.types.Collection] = []
    for coll in scene.collection.children_recursive:
        if (coll.get(GROUP_TAG) in ("ROOT", "RIG") and coll.get("stencil_passes_scene") not in (None, scene)
                and coll not in foreign):
            foreign.append(coll)
    # A rig collection inside a foreign root goes with it.
    return [c for c in foreign if not any(c in other.children_recursive for other in foreign if other != c)]


def _unlink_foreign(scene: bpy.types.Scene, report: RigReport | None) -> None:
    foreign = foreign_roots(scene)
    for parent in [scene.collection, *scene.collection.children_recursive]:
        for child in list(parent.children):
            if child in foreign:
                parent.children.unlink(child)
                if report is not None:
                    what, verb = (("rigs", "show") if child.get(GROUP_TAG) == "ROOT"
                                  else (f"rig '{child.name}'", "shows"))
                    report.repaired.append(f"the {what} of scene '{child['stencil_passes_scene'].name}' no "
                                           f"longer {verb} in scene '{scene.name}'")


def orphans() -> list[bpy.types.Object]:
    """Generated objects whose rig is gone: the mirror or receiver deleted (its pointer
    cleared), or no longer a mirror or receiver, or the object it was made from deleted."""
    out = []
    for obj in bpy.data.objects:
        kind = rig_kind(obj)
        if kind == "NONE":
            continue
        s = obj.stencil_passes
        owner = s.rig_plane
        gone = owner is None or _settings(owner) is None or owner.stencil_passes.role == "NONE"
        if kind in ("REFLECTION", "REFLECTED_LIGHT", "SHADOW") and s.rig_source is None:
            gone = True
        if kind == "SHADOW" and s.rig_light is None:
            gone = True
        if gone:
            out.append(obj)
    return out


def _owners(scene: bpy.types.Scene) -> dict[bpy.types.Object, list[bpy.types.Object]]:
    """The scene's mirrors and receivers that have a rig in it (a rig collection, or
    generated objects whose collection may have been deleted by hand), each with its
    generated objects of this scene: one pass over the file's objects (the sidebar asks
    at every redraw)."""
    generated: dict[int, list[bpy.types.Object]] = {}
    for obj in bpy.data.objects:
        s = _settings(obj)
        if s is not None and s.rig_kind != "NONE" and s.rig_plane is not None and s.rig_scene in (None, scene):
            generated.setdefault(s.rig_plane.as_pointer(), []).append(obj)
    return {o: generated.get(o.as_pointer(), []) for o in scene.objects
            if (s := _settings(o)) is not None and s.rig_kind == "NONE" and s.role in ("MIRROR", "RECEIVER")
            and (o.as_pointer() in generated or rig_collection_of(o, scene) is not None)}


def problems(scene: bpy.types.Scene) -> list[tuple[str, str]]:
    """What hand edits broke in ``scene``'s rigs, as (rig or object, what is wrong): a
    rig collection missing from the scene, generated objects outside their collection,
    generated objects whose mirror, receiver, source or light is gone, another scene's
    rigs linked into this one (by a Linked Copy)."""
    found: list[tuple[str, str]] = []
    for root in foreign_roots(scene):
        what = "rigs" if root.get(GROUP_TAG) == "ROOT" else f"rig '{root.name}'"
        verb = "show" if root.get(GROUP_TAG) == "ROOT" else "shows"
        found.append((root.name, f"the {what} of scene '{root['stencil_passes_scene'].name}' {verb} in this scene "
                                 "(linked here, by a Linked Copy or by hand): Repair unlinks them, Add Mirror here "
                                 "makes this scene's own"))
    for owner, made in _owners(scene).items():
        coll = rig_collection_of(owner, scene)
        if coll is None:
            lost = [o.name for o in made if not o.users_collection]
            found.append((owner.name, f"its rig collection was deleted: {len(lost)} generated object(s) in no "
                                      "collection (lost on save)"))
            continue
        if coll not in scene.collection.children_recursive:
            found.append((owner.name, f"its rig collection '{coll.name}' is not in this scene"))
        stray = [o.name for o in made if coll not in o.users_collection]
        if stray:
            found.append((owner.name, f"{len(stray)} generated object(s) outside '{coll.name}': "
                                      + ", ".join(f"'{n}'" for n in stray)))
    in_scene = set(scene.objects)
    for obj in orphans():
        owner = obj.stencil_passes.rig_plane
        if obj in in_scene or not obj.users_collection or (owner is not None and owner in in_scene):
            found.append((obj.name, "its mirror, receiver, source or light is gone"))
    return found


def repair(scene: bpy.types.Scene) -> RigReport:
    """Put right what ``problems`` finds: rig collections and objects linked back,
    generated objects without their inputs removed, other scenes' rigs unlinked from
    this one. The user's objects are untouched."""
    report = RigReport(scene.name, kind="Scene")
    if foreign_roots(scene):
        _root(scene, report)
    for owner in _owners(scene):
        prefix = "Shadows" if owner.stencil_passes.role == "RECEIVER" else "Mirror"
        _rig_collection(scene, owner, prefix, report)
    stray = orphans()
    report.removed += [f"'{name}' (its rig's input is gone)" for name in remove_objects(stray)]
    if stray:
        remove_rigs(())  # the emptied collections, node groups and materials
    return report


def remove_objects(objects: Iterable[bpy.types.Object]) -> list[str]:
    """Delete generated objects (and their meshes when nothing else uses them)."""
    removed = []
    for obj in list(objects):
        mesh = obj.data if obj.type == "MESH" else None
        removed.append(obj.name)
        bpy.data.objects.remove(obj)
        if mesh is not None and mesh.users == 0:
            bpy.data.meshes.remove(mesh)
    return removed


def _root(scene: bpy.types.Scene, report: RigReport | None = None) -> bpy.types.Collection:
    """The scene's own ``Stencil Passes`` collection (made if missing). Another scene's,
    linked here by a Linked Copy, is unlinked from this scene (its rigs are that scene's);
    one of an older version, which names no scene, becomes this scene's."""
    _unlink_foreign(scene, report)
    for coll in scene.collection.children:
        if coll.get(GROUP_TAG) == "ROOT":
            if coll.get("stencil_passes_scene") is None:
                coll["stencil_passes_scene"] = scene
            return coll
    root = bpy.data.collections.new(ROOT_COLLECTION)
    root[GROUP_TAG] = "ROOT"
    root["stencil_passes_scene"] = scene
    scene.collection.children.link(root)
    return root


def _mark(obj: bpy.types.Object, kind: str, source: bpy.types.Object | None, mirror: bpy.types.Object,
          scene: bpy.types.Scene) -> None:
    s = obj.stencil_passes
    s.rig_scene = scene
    s.rig_kind = kind
    s.rig_source = source
    s.rig_plane = mirror
    obj.hide_select = True  # generated: not selectable by default (the outliner can change it)


def plane_frame(plane: Array, near: Array) -> Matrix:
    """A rigid frame whose XY plane is ``plane`` and whose Z is its normal, with its
    origin at the point of the plane nearest to ``near``."""
    n = plane[:3] / np.linalg.norm(plane[:3])
    origin = near - (near @ n + plane[3]) * n
    helper = np.array([0.0, 0.0, 1.0]) if abs(n[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = np.cross(helper, n)
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, n, origin
    return Matrix(m.tolist())


def _frames(coll: bpy.types.Collection, mirror: bpy.types.Object, plane: Array,
            centre: Array, scene: bpy.types.Scene) -> tuple[bpy.types.Object, bpy.types.Object]:
    """The mirror's frame ``F`` (parented to the mirror) and its flip ``Fs``, made or updated."""
    frames = {o.get(GROUP_TAG): o for o in rig_objects(mirror, ("FRAME",), scene)}
    frame = frames.get("FRAME")
    if frame is None:
        frame = bpy.data.objects.new(f"{mirror.name} Frame", None)
        frame.empty_display_type = "SINGLE_ARROW"  # shows the mirror's front
        frame[GROUP_TAG] = "FRAME"
        coll.objects.link(frame)
        _mark(frame, "FRAME", mirror, mirror, scene)
    flip = frames.get("FLIP")
    if flip is None:
        flip = bpy.data.objects.new(f"{mirror.name} Frame Flip", None)
        flip.empty_display_size = 0.01
        flip[GROUP_TAG] = "FLIP"
        coll.objects.link(flip)
        _mark(flip, "FRAME", mirror, mirror, scene)
    size = float(np.ptp(np.array([mirror.matrix_world @ Vector(c) for c in mirror.bound_box]), axis=0).max())
    frame.empty_display_size = max(size * 0.25, 0.01)
    frame.parent = mirror
    frame.matrix_parent_inverse = mirror.matrix_world.inverted()
    frame.matrix_basis = plane_frame(plane, centre)
    flip.parent = frame
    flip.matrix_parent_inverse = Matrix.Identity(4)
    flip.matrix_basis = Matrix.Diagonal((1.0, 1.0, -1.0, 1.0))
    return frame, flip


def _portal(reflection: bpy.types.Object, mirror: bpy.types.Object, scene: bpy.types.Scene) -> bool:
    """Give ``reflection`` the render-only portal (``portal_nodes``), after its
    reflection modifier: seen only through ``mirror`` from ``scene``'s camera in
    Blender's renders. True if it had none (a rig of an older version)."""
    from .portal_nodes import PORTAL_MODIFIER, portal_node_group

    group = portal_node_group()
    mod = reflection.modifiers.get(PORTAL_MODIFIER)
    added = mod is None
    if mod is None:
        mod = reflection.modifiers.new(PORTAL_MODIFIER, "NODES")
    mod.node_group = group
    mod.show_viewport = False  # the composite draws from any view: the whole reflection
    mod.show_render = True
    mod.show_in_editmode = False
    set_input(mod, _group_input(group, "Mirror"), mirror)
    drive_orthographic(reflection, driver_path(mod, _group_input(group, "Orthographic")), scene)
    mod.node_group = mod.node_group  # relations are rebuilt on a re-assignment
    return added


def _add_reflection(coll: bpy.types.Collection, source: bpy.types.Object, mirror: bpy.types.Object,
                    group: bpy.types.NodeTree, scene: bpy.types.Scene) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(f"{source.name} Reflection")
    obj = bpy.data.objects.new(f"{source.name} (reflected in {mirror.name})", mesh)
    coll.objects.link(obj)
    _mark(obj, "REFLECTION", source, mirror, scene)
    mod = obj.modifiers.new("Stencil Reflection", "NODES")
    mod.node_group = group
    set_input(mod, _group_input(group, "Source"), source)
    set_input(mod, _group_input(group, "Mirror"), mirror)
    # Blender rebuilds depsgraph relations of a modifier only when its group is assigned again.
    mod.node_group = mod.node_group
    _portal(obj, mirror, scene)
    # The geometry lives in the virtual world behind the mirror: keep it out of the
    # real scene's lighting in EEVEE and Cycles (camera rays only).
    for attr in ("visible_diffuse", "visible_glossy", "visible_transmission",
                 "visible_volume_scatter", "visible_shadow"):
        if hasattr(obj, attr):
            setattr(obj, attr, False)
    obj.lock_location = obj.lock_rotation = obj.lock_scale = (True, True, True)
    obj.update_tag()
    return obj


def _add_reflected_light(coll: bpy.types.Collection, light: bpy.types.Object, mirror: bpy.types.Object,
                         frame: bpy.types.Object, flip: bpy.types.Object, scene: bpy.types.Scene) -> bpy.types.Object:
    obj = bpy.data.objects.new(f"{light.name} (reflected in {mirror.name})", light.data)
    coll.objects.link(obj)
    _mark(obj, "REFLECTED_LIGHT", light, mirror, scene)
    obj.parent = flip
    con = obj.constraints.new("COPY_TRANSFORMS")
    con.name = "Stencil Reflect"
    con.target = light
    con.target_space = "CUSTOM"
    con.space_object = frame
    con.owner_space = "LOCAL"
    linking = getattr(obj, "light_linking", None)
    if linking is not None:  # it lights the mirror's world only
        linking.receiver_collection = coll
    return obj


def _validate_sources(mirror: bpy.types.Object, sources: Sequence[bpy.types.Object]) -> list[str]:
    """Refuse what cannot be a source (raises), return notes for what is skipped."""
    notes = []
    for src in sources:
        if src == mirror:
            raise SceneError(f"Mirror '{mirror.name}' cannot reflect itself: deselect it as a source "
                             "(the active object is the mirror, the other selected objects are reflected)")
        kind = rig_kind(src)
        if kind != "NONE":
            owner = src.stencil_passes.rig_plane
            raise SceneError(f"'{src.name}' is a generated {kind.lower().replace('_', ' ')} of "
                             f"'{owner.name if owner else '?'}'s rig, not a source: select the object it was made from")
        _editable(src, "Source")
    for src in sources:
        if src.type not in MESH_LIKE and src.type != "LIGHT" and not is_instancer(src):
            what = "an empty instancing nothing" if src.type == "EMPTY" else article(src.type.lower())
            notes.append(f"'{src.name}' ({what}: nothing to reflect)")
    return notes


def is_instancer(obj: bpy.types.Object) -> bool:
    """An Empty instancing a collection: its rig reflects (or casts) what it instances
    (the rig's Object Info realizes the instances; geometry-nodes instancers are meshes
    and work as they are)."""
    return (obj.type == "EMPTY" and obj.instance_type == "COLLECTION"
            and obj.instance_collection is not None)


def instances_faces(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph) -> bool:
    """Whether ``obj`` instances geometry with faces (a geometry-nodes instancer whose own
    mesh may have none): what its rig realizes."""
    for inst in depsgraph.object_instances:
        parent = inst.parent
        if (inst.is_instance and parent is not None and parent.original == obj
                and inst.object.type == "MESH" and len(inst.object.data.polygons)):
            return True
    return False


def _facing_notes(scene: bpy.types.Scene, depsgraph: bpy.types.Depsgraph, mirror: bpy.types.Object, plane: Array,
                  sources: Sequence[bpy.types.Object]) -> list[str]:
    """Notes for a rig that will show nothing: the mirror seen from behind by the scene
    camera, a source wholly behind the mirror plane (its reflection is in front of the
    mirror, never seen in it)."""
    notes = []
    cam = scene.camera
    eye = camera_eye(scene, depsgraph)
    two_sided = bool(getattr(mirror.stencil_passes, "mirror_two_sided", False))
    facing = eye is not None and float(np.asarray(plane, dtype=np.float64) @ np.asarray(eye)) >= 0
    if cam is not None and eye is not None and not two_sided and not facing:
        notes.append(f"mirror '{mirror.name}' faces away from camera '{cam.name}', which sees its back and no "
                     "reflection: turn the mirror, flip its normals or make it Two-Sided")
    for src in sources:
        corners = np.array([src.matrix_world @ Vector(c) for c in src.bound_box], dtype=np.float64)
        if np.all(corners @ plane[:3] + plane[3] <= 1e-6):
            notes.append(f"'{src.name}' lies behind the plane of mirror '{mirror.name}': its reflection is in "
                         "front of the mirror and never seen in it")
    return notes


# A material reflecting at least this much head-on is a mirror's: Add Mirror shades it
# from its material (a default Principled BSDF reflects 4 %, a metal or Glossy far more).
MIRROR_REFLECTANCE = 0.2


def new_mirror_surface(mirror: bpy.types.Object) -> str:
    """The Mirror Surface Add Mirror gives a new mirror: From Material when its material
    is a mirror's (a head-on reflectance of at least ``MIRROR_REFLECTANCE``, or one that
    varies per pixel), else the book's Opacity (a plain material is the book's mirror
    surface, blended with Mirror Alpha)."""
    from .core.material_graph import evaluate
    from .material_reader import read_mirror

    mat = next((slot.material for slot in mirror.material_slots if slot.material is not None), None)
    if mat is None:
        return "OPACITY"
    _surface, tint = read_mirror(mat)
    reflectance = np.asarray(tint.emission, dtype=np.float64)
    if tint.graph is not None:  # the Fresnel reflectance: at normal incidence, at the mesh's UV origin
        g = tint.graph
        up = np.array([[0.0, 0.0, 1.0]])
        inputs = {f"attr{i}": np.zeros((1, 4)) for i in range(len(g.attributes))}
        inputs.update(normal=up, view=up, sky_dir=-up, ng=up, footprint=np.full(1, 1e-3))
        inputs.update({f"grad{i}": np.zeros((1, 4, 3)) for i in g.shifted})
        try:
            reflectance = evaluate(g, inputs)["emission"]
        except (KeyError, ValueError, IndexError):  # an input this point cannot give: a mirror's material
            return "MATERIAL"
    return "MATERIAL" if float(np.mean(reflectance)) >= MIRROR_REFLECTANCE else "OPACITY"


def build_mirror_rig(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, mirror: bpy.types.Object,
                     sources: Sequence[bpy.types.Object] | None = None) -> RigReport:
    """Make or update the rig of ``mirror``: a reflection per source (None: every
    visible renderable object on its front side), a reflected light per scene light.

    Everything is validated before anything changes: a ``SceneError`` (non-planar or
    degenerate mirror, a library-linked mirror or source, the mirror as its own source)
    leaves the file as it was. Running it again adds new sources and updates the
    mirror's frame; it never duplicates a reflection.
    """
    report = RigReport(mirror.name)
    if mirror.type not in MESH_LIKE:
        raise SceneError(f"Mirror '{mirror.name}' is {article(mirror.type.lower())}, not a surface: make the "
                         "mirror the active object (a flat mesh, or a filled curve or text)")
    _editable(mirror, "Mirror")
    if mirror.stencil_passes.role == "RECEIVER":
        raise SceneError(f"'{mirror.name}' is a shadow receiver: it cannot also be a mirror (Remove Rig on it "
                         "first, or make another object the mirror)")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    settings = mirror.stencil_passes
    plane = mesh_world_plane(mirror, depsgraph, float(settings.planarity_tolerance), "Mirror")
    if sources is None:
        chosen = default_sources(view_layer, mirror, plane)
    else:
        report.skipped += _validate_sources(mirror, sources)
        chosen = [s for s in sources if s.type in MESH_LIKE or is_instancer(s)]
    for src in sources or ():
        s = _settings(src)
        if s is not None and s.role == "MIRROR" and src in chosen:
            chosen.remove(src)
            report.skipped.append(f"'{src.name}' (a mirror: mirrors see each other through Mirror Recursion)")
    lights = [o for o in view_layer.objects if o.type == "LIGHT" and rig_kind(o) == "NONE"]
    report.notes += _facing_notes(scene, depsgraph, mirror, plane, chosen)
    # -- from here on, changes --
    # What has no input any more goes: reflections of deleted sources.
    gone = [o for o in rig_objects(mirror, ("REFLECTION", "REFLECTED_LIGHT"), scene)
            if o.stencil_passes.rig_source is None]
    report.removed += [f"'{name}' (its source was deleted)" for name in remove_objects(gone)]
    coll = _rig_collection(scene, mirror, report=report)
    if settings.rig_order == 0:
        settings.rig_order = 1 + max((o.stencil_passes.rig_order for o in bpy.data.objects
                                      if _settings(o) is not None), default=0)
    if settings.role != "MIRROR" and not settings.is_property_set("mirror_surface"):
        settings.mirror_surface = new_mirror_surface(mirror)
    settings.role = "MIRROR"
    corners = np.array([mirror.matrix_world @ Vector(c) for c in mirror.bound_box], dtype=np.float64)
    frame, flip = _frames(coll, mirror, plane, corners.mean(axis=0), scene)
    group = reflection_node_group()
    have = {o.stencil_passes.rig_source: o for o in rig_objects(mirror, ("REFLECTION",), scene)}
    for reflection in have.values():  # a rig made by an older version: today's group
        mod = reflection.modifiers.get("Stencil Reflection")
        if mod is not None and mod.node_group is not None and mod.node_group.get(GROUP_TAG) in OLD_GROUP_VERSIONS:
            mod.node_group = group
            set_input(mod, _group_input(group, "Source"), reflection.stencil_passes.rig_source)
            set_input(mod, _group_input(group, "Mirror"), mirror)
            report.repaired.append(f"'{reflection.name}' updated to the current reflection nodes")
        if _portal(reflection, mirror, scene):
            report.repaired.append(f"'{reflection.name}' given its portal: seen only through the mirror in renders")
    for src in chosen:
        if src in have:
            report.kept.append(src.name)
            continue
        report.created.append(_add_reflection(coll, src, mirror, group, scene).name)
    have_lights = {o.stencil_passes.rig_source for o in rig_objects(mirror, ("REFLECTED_LIGHT",), scene)}
    for light in lights:
        if light in have_lights:
            report.kept.append(light.name)
            continue
        report.created.append(_add_reflected_light(coll, light, mirror, frame, flip, scene).name)
    view_layer.update()
    return report


def remove_rigs(mirrors: Iterable[bpy.types.Object], scene: bpy.types.Scene | None = None) -> list[str]:
    """Delete the generated objects of each mirror's (or receiver's) rig in ``scene``
    (None: in every scene), and the rig's collection and meshes when nothing else uses
    them; a mirror with no rig left in any scene is a regular object again. Nothing of
    the user's is removed. Returns the names of the deleted objects."""
    removed: list[str] = []
    for mirror in list(mirrors):
        scenes = [scene] if scene is not None else list(bpy.data.scenes)
        for here in scenes:
            coll = rig_collection_of(mirror, here)
            removed += remove_objects(rig_objects(mirror, scene=here))
            if coll is not None and not coll.all_objects:
                bpy.data.collections.remove(coll)
        left = [c for c in bpy.data.collections if c.get(GROUP_TAG) == "RIG"
                and c.get("stencil_passes_owner") == mirror]
        if left and rig_objects(mirror):
            mirror.stencil_passes.rig_collection = left[0]  # another scene's rig stays
            continue
        mirror.stencil_passes.rig_collection = None
        mirror.stencil_passes.rig_order = 0
        mirror.stencil_passes.role = "NONE"
    for coll in list(bpy.data.collections):
        if coll.get(GROUP_TAG) == "ROOT" and not coll.children and not coll.objects:
            bpy.data.collections.remove(coll)
    for group in list(bpy.data.node_groups):
        if (group.get(GROUP_TAG) in (REFLECTION_GROUP_VERSION, *OLD_GROUP_VERSIONS, "SHADOW_1", "SHADOW_2",
                                      "SHADOW_3", "SHADOW_4", "PORTAL_1") and group.users == 0):
            bpy.data.node_groups.remove(group)
    for material in list(bpy.data.materials):
        if material.get(GROUP_TAG) == "SHADOW_MATERIAL" and material.users == 0:
            bpy.data.materials.remove(material)
    return removed


def rig_owner(obj: bpy.types.Object) -> bpy.types.Object | None:
    """The mirror or receiver whose rig ``obj`` belongs to, or ``obj`` itself if it is
    a mirror or a rigged receiver."""
    if rig_kind(obj) != "NONE":
        return obj.stencil_passes.rig_plane
    s = _settings(obj)
    if s is not None and (s.role == "MIRROR" or (s.role == "RECEIVER" and s.rig_collection is not None)):
        return obj
    return None
