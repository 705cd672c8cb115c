"""The geometry-nodes group of a planar-shadow rig: a caster's evaluated geometry,
clipped exactly to the part that can cast (above the receiver plane and, for a point
light, below the light), projected onto the receiver plane along the light with
``shadow_matrix`` and lifted by the rig's offset. Live without Python.

The projection (column vectors, P = (n, d) the receiver plane, L = (l, w) the light):
``S·(p, 1) = ((P·L) p − (n·p + d) l, (P·L) − (n·p + d) w)``, divided by its w.

Exact clipping at a plane (a·p + b ≥ 0 is kept), in geometry nodes that cannot cut a
triangle: the faces that cross the plane are separated, triangulated, split apart and
subdivided once (each triangle into 4 by its edge midpoints, which carry the triangle's
corners and their barycentric weights as attributes); then every corner below the plane
moves to where an edge toward a corner above crosses the plane, and every midpoint to
the crossing of its edge (or onto the segment between the crossings, or the triangle's
centre when all is below). The 4 sub-triangles then cover exactly the clipped polygon
(at most a quad) and the rest is degenerate: same orientation, zero-area leftovers. A
caster that does not cross the plane passes untouched (a Switch on its minimum distance).
"""

from __future__ import annotations

import bpy

from .nodes import Builder, Expr, tagged_group

__all__ = ["SHADOW_GROUP_VERSION", "clip_at_plane", "realized_object", "shadow_node_group"]

SHADOW_GROUP_VERSION = "SHADOW_4"
# Each flattened point moves toward the scene camera by RELIEF × its caster point's
# height above the receiver: overlapping layers of one shadow (a caster's parts that
# interpenetrate, a surface through itself) no longer share a depth, so EEVEE's
# front-most-layer-only draw keeps one of them, while the camera sees every point
# exactly where the flat shadow has it (moved along its own camera ray).
RELIEF = 0.01
INPUTS = (
    ("Caster", "NodeSocketObject"),
    ("Receiver", "NodeSocketObject"),
    ("Light", "NodeSocketObject"),
    ("Is Sun", "NodeSocketBool"),
    ("Offset", "NodeSocketFloat"),
    ("Energy", "NodeSocketFloat"),
    ("Light Casts Shadow", "NodeSocketBool"),
    ("Caster Casts Shadow", "NodeSocketBool"),
    ("Material", "NodeSocketMaterial"),
    ("Orthographic", "NodeSocketBool"),  # the scene camera's (a driver): relief along its axis
)


def realized_object(b: Builder, socket: bpy.types.NodeSocket) -> tuple[bpy.types.Node, bpy.types.NodeSocket]:
    info = b.node("GeometryNodeObjectInfo", transform_space="RELATIVE")
    b.link(socket, info.inputs["Object"])
    realize = b.node("GeometryNodeRealizeInstances")
    b.link(info.outputs["Geometry"], realize.inputs["Geometry"])
    return info, realize.outputs["Geometry"]


def _store(b: Builder, geometry: bpy.types.NodeSocket, name: str, value: Expr) -> bpy.types.NodeSocket:
    node = b.node("GeometryNodeStoreNamedAttribute", data_type="FLOAT_VECTOR", domain="POINT")
    b.link(geometry, node.inputs["Geometry"])
    node.inputs["Name"].default_value = name
    b.link(value.socket, node.inputs["Value"])
    return node.outputs["Geometry"]


def _clip_faces(b: Builder, geometry: bpy.types.NodeSocket, a: Expr, offset: Expr) -> bpy.types.NodeSocket:
    """Faces that cross the plane a·p + offset = 0, clipped to a·p + offset ≥ 0."""
    tri = b.node("GeometryNodeTriangulate")
    b.link(geometry, tri.inputs["Mesh"])
    split = b.node("GeometryNodeSplitEdges")
    b.link(tri.outputs["Mesh"], split.inputs["Mesh"])
    mesh = split.outputs["Mesh"]
    # Each vertex now has one corner: its face, its place in it, the face's corners.
    index = b.node("GeometryNodeInputIndex").outputs[0]
    corner_of_vertex = b.node("GeometryNodeCornersOfVertex")
    b.link(index, corner_of_vertex.inputs["Vertex Index"])
    face_of_corner = b.node("GeometryNodeFaceOfCorner")
    b.link(corner_of_vertex.outputs["Corner Index"], face_of_corner.inputs["Corner Index"])
    place = b.expr(face_of_corner.outputs["Index in Face"])
    corners = []
    for j in range(3):
        corners_of_face = b.node("GeometryNodeCornersOfFace")
        b.link(face_of_corner.outputs["Face Index"], corners_of_face.inputs["Face Index"])
        corners_of_face.inputs["Sort Index"].default_value = j
        vertex_of_corner = b.node("GeometryNodeVertexOfCorner")
        b.link(corners_of_face.outputs["Corner Index"], vertex_of_corner.inputs["Corner Index"])
        at = b.node("GeometryNodeFieldAtIndex", domain="POINT", data_type="FLOAT_VECTOR")
        b.link(b.position().socket, at.inputs["Value"])
        b.link(vertex_of_corner.outputs["Vertex Index"], at.inputs["Index"])
        corners.append(b.expr(at.outputs["Value"]))
    combine = b.node("ShaderNodeCombineXYZ")
    for j, axis in enumerate("XYZ"):
        b.link(b.as_float(b.compare("EQUAL", place, float(j))).socket, combine.inputs[axis])
    beta = b.expr(combine.outputs["Vector"])
    for name, value in (("sp_clip_a", corners[0]), ("sp_clip_b", corners[1]), ("sp_clip_c", corners[2]),
                        ("sp_clip_w", beta)):
        mesh = _store(b, mesh, name, value)
    subdivide = b.node("GeometryNodeSubdivideMesh")
    b.link(mesh, subdivide.inputs["Mesh"])
    subdivide.inputs["Level"].default_value = 1
    # After subdivision: the corners (interpolated, so the same on a triangle's pieces)
    # and each vertex's barycentric weights (one-hot at corners, halves at midpoints).
    x = [b.attribute("sp_clip_a"), b.attribute("sp_clip_b"), b.attribute("sp_clip_c")]
    w = b.attribute("sp_clip_w")
    separate = b.node("ShaderNodeSeparateXYZ")
    b.link(w.socket, separate.inputs[0])
    wa, wb, wc = (b.expr(separate.outputs[axis]) for axis in "XYZ")
    dist = [b.dot(a, xi) + offset for xi in x]
    above = [di >= 0.0 for di in dist]
    centre = (x[0] + x[1] + x[2]) * (1.0 / 3.0)

    crossings: dict[frozenset[int], Expr] = {}

    def crossing(i: int, j: int) -> Expr:
        """Where edge i–j meets the plane (used only where its ends are on both sides)."""
        key = frozenset((i, j))
        if key not in crossings:
            t = dist[i] / (dist[i] - dist[j])  # Blender's Math divide returns 0 for / 0
            crossings[key] = x[i] + (x[j] - x[i]) * t
        return crossings[key]

    def corner(i: int) -> Expr:
        j, k = (i + 1) % 3, (i + 2) % 3
        return b.select(above[i], x[i], b.select(above[j], crossing(i, j), b.select(above[k], crossing(i, k), centre)))

    def midpoint(i: int, j: int) -> Expr:
        k = 3 - i - j
        both = above[i] & above[j]
        one = b.boolean("XOR", above[i], above[j])
        neither = b.select(above[k], (crossing(k, i) + crossing(k, j)) * 0.5, centre)
        return b.select(both, (x[i] + x[j]) * 0.5, b.select(one, crossing(i, j), neither))

    target = b.select(wa > 0.75, corner(0), b.select(wb > 0.75, corner(1), b.select(wc > 0.75, corner(2),
                      b.select(wc < 0.25, midpoint(0, 1), b.select(wa < 0.25, midpoint(1, 2), midpoint(2, 0))))))
    set_position = b.node("GeometryNodeSetPosition")
    b.link(subdivide.outputs["Mesh"], set_position.inputs["Geometry"])
    b.link(target.socket, set_position.inputs["Position"])
    out = set_position.outputs["Geometry"]
    for name in ("sp_clip_a", "sp_clip_b", "sp_clip_c", "sp_clip_w"):
        remove = b.node("GeometryNodeRemoveAttribute")
        b.link(out, remove.inputs["Geometry"])
        remove.inputs["Name"].default_value = name
        out = remove.outputs["Geometry"]
    return out


def clip_at_plane(b: Builder, geometry: bpy.types.NodeSocket, a: Expr, offset: Expr) -> bpy.types.NodeSocket:
    """``geometry`` clipped exactly to a·p + offset ≥ 0 (untouched when its bounding
    box is all on the kept side: one min/max pass, no field evaluated per point)."""
    box = b.node("GeometryNodeBoundBox")
    b.link(geometry, box.inputs["Geometry"])
    lo, hi = b.expr(box.outputs["Min"]), b.expr(box.outputs["Max"])
    magnitude = b.node("ShaderNodeVectorMath", operation="ABSOLUTE")
    b.link(a.socket, magnitude.inputs[0])
    # The lowest corner of the box: a·centre + offset − |a|·half-extent.
    lowest = b.dot(a, (lo + hi) * 0.5) + offset - b.dot(b.expr(magnitude.outputs["Vector"]), (hi - lo) * 0.5)
    dist = b.dot(a, b.position()) + offset
    below_point = b.on_domain(b.as_float(dist < 0.0), "POINT")
    separate = b.node("GeometryNodeSeparateGeometry", domain="FACE")
    b.link(geometry, separate.inputs["Geometry"])
    b.link((below_point > 0.0).socket, separate.inputs["Selection"])  # a corner below: clip it
    clipped = _clip_faces(b, separate.outputs["Selection"], a, offset)
    join = b.node("GeometryNodeJoinGeometry")
    b.link(clipped, join.inputs["Geometry"])
    b.link(separate.outputs["Inverted"], join.inputs["Geometry"])
    return b.geometry_switch(lowest < 0.0, join.outputs["Geometry"], geometry)


def shadow_node_group() -> bpy.types.NodeTree:
    """The shared shadow group (found by its tag, so a rename keeps it)."""
    ng, new = tagged_group("Stencil Passes Shadow", SHADOW_GROUP_VERSION, INPUTS)
    if not new:
        return ng
    b = Builder(ng)
    group_in = b.node("NodeGroupInput")
    group_out = b.node("NodeGroupOutput")
    _, caster = realized_object(b, group_in.outputs["Caster"])
    _, receiver = realized_object(b, group_in.outputs["Receiver"])
    light_info, _ = realized_object(b, group_in.outputs["Light"])
    # The receiver plane (n, d) from its evaluated geometry: mean point, mean face normal.
    centre = b.statistic(receiver, b.position(), "POINT", "Mean")
    normal_node = b.node("GeometryNodeInputNormal")
    n = b.normalize(b.statistic(receiver, b.expr(normal_node.outputs["Normal"]), "FACE", "Mean"))
    d = -b.dot(n, centre)
    # The light as (l, w): a sun's direction toward it (its local +Z), else its position.
    rotate = b.node("ShaderNodeVectorRotate", rotation_type="EULER_XYZ")
    rotate.inputs["Vector"].default_value = (0.0, 0.0, 1.0)
    b.link(light_info.outputs["Rotation"], rotate.inputs["Rotation"])
    is_sun = b.expr(group_in.outputs["Is Sun"])
    l_xyz = b.select(is_sun, b.normalize(b.expr(rotate.outputs["Vector"])), b.expr(light_info.outputs["Location"]))
    l_w = b.select(is_sun, 0.0, 1.0)
    pl = b.dot(n, l_xyz) + d * l_w
    # No anti-shadows: cast only what is above the plane and (point light) below the light.
    above_plane = clip_at_plane(b, caster, n, d)
    # Below a point light: w' = P·L − (n·p + d) w > 0. Kept from a hair under the light's
    # plane (w' ≥ 1e-4 · P·L): a point on it would cast to infinity. (A sun: w = 0.)
    below_light = clip_at_plane(b, above_plane, n * (-1.0), pl * (1.0 - 1e-4) - d)
    toward_light = b.geometry_switch(is_sun, above_plane, below_light)
    p = b.position()
    dist = b.dot(n, p) + d
    projected = (p * pl - l_xyz * dist) / (pl - dist * l_w) + n * b.expr(group_in.outputs["Offset"])
    # The relief toward the scene camera (see RELIEF): its position, or for an
    # orthographic camera its axis (local +Z, toward the viewer).
    eye, axis = b.active_camera()
    toward = b.select(b.expr(group_in.outputs["Orthographic"]), axis, b.normalize(eye - projected))
    projected = projected + toward * (dist * RELIEF)
    set_position = b.node("GeometryNodeSetPosition")
    b.link(toward_light, set_position.inputs["Geometry"])
    b.link(projected.socket, set_position.inputs["Position"])
    casts = ((pl > 1e-6) & (b.expr(group_in.outputs["Energy"]) > 0.0)
             & b.expr(group_in.outputs["Light Casts Shadow"]) & b.expr(group_in.outputs["Caster Casts Shadow"]))
    empty = b.node("GeometryNodeDeleteGeometry", domain="POINT")
    b.link(caster, empty.inputs["Geometry"])  # a light that casts nothing: no geometry at all
    out = b.geometry_switch(casts, set_position.outputs["Geometry"], empty.outputs["Geometry"])
    # The shadow's own material on every face (not the caster's).
    material = b.node("GeometryNodeSetMaterial")
    b.link(out, material.inputs["Geometry"])
    b.link(group_in.outputs["Material"], material.inputs["Material"])
    b.link(material.outputs["Geometry"], group_out.inputs["Geometry"])
    return ng
