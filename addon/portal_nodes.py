"""The portal of a mirror rig's reflections in Blender's own renders: the geometry-nodes
group of the render-only ``Stencil Portal`` modifier every reflection carries.

A reflection is real geometry behind the mirror plane. EEVEE and Cycles would show it
wherever nothing hides it, also beyond the mirror's edges (a ghost of the reflected
world around a free-standing mirror). The stencil passes show it only through the
mirror's pixels; so does this group, for F12 in every engine: the reflection is clipped
exactly to the pyramid from the scene camera through the mirror, the half-spaces through
the camera and each edge of the mirror's outline (its convex hull in its plane), and to
the far side of the mirror plane. For an orthographic camera the planes run along its
axis. Every plane is a field of the active camera and the mirror, so the clip follows
their animation with no Python.

Only renders evaluate it (the modifier is off in the viewport): the viewport composite,
which draws from any view, reads the whole reflection. The stencil passes of a render
see the clipped one from the same camera, so nothing they show is cut (the planes are
widened by ``PORTAL_MARGIN`` of the camera's distance to the mirror, a fraction of a
pixel); deeper mirror levels, seen through another mirror, draw the sources instead.
A mirror whose outline is not convex clips to its hull: what lies in a notch of the
outline still shows there.
"""

from __future__ import annotations

import bpy

from .nodes import Builder, Expr, tagged_group
from .shadow_nodes import clip_at_plane, realized_object

__all__ = ["PORTAL_GROUP_VERSION", "PORTAL_MODIFIER", "portal_node_group"]

PORTAL_GROUP_VERSION = "PORTAL_1"
PORTAL_MODIFIER = "Stencil Portal"
PORTAL_MARGIN = 1e-5  # radians, about 1/50 of a 1080p pixel at a 50° field of view


def _clip_dropping(b: Builder, geometry: bpy.types.NodeSocket, a: Expr, offset: Expr) -> bpy.types.NodeSocket:
    """``geometry`` clipped exactly to a·p + offset ≥ 0, the faces wholly outside deleted
    first (most of a reflected world is outside the pyramid: it is not subdivided)."""
    # Evaluated on the points, then read on the faces: their corners' mean, 0 when none
    # is inside (evaluated on the faces it would test their centres).
    any_inside = b.on_domain(b.as_float(b.dot(a, b.position()) + offset >= 0.0), "POINT")
    delete = b.node("GeometryNodeDeleteGeometry", domain="FACE")
    b.link(geometry, delete.inputs["Geometry"])
    b.link((any_inside < 1e-6).socket, delete.inputs["Selection"])
    return clip_at_plane(b, delete.outputs["Geometry"], a, offset)


def portal_node_group() -> bpy.types.NodeTree:
    """The shared portal group (found by its tag, so a rename keeps it)."""
    ng, new = tagged_group("Stencil Passes Portal", PORTAL_GROUP_VERSION, (
        ("Geometry", "NodeSocketGeometry"), ("Mirror", "NodeSocketObject"), ("Orthographic", "NodeSocketBool")))
    if not new:
        return ng
    b = Builder(ng)
    group_in = b.node("NodeGroupInput")
    group_out = b.node("NodeGroupOutput")
    _, mirror = realized_object(b, group_in.outputs["Mirror"])
    eye, axis = b.active_camera()
    ortho = b.expr(group_in.outputs["Orthographic"])
    centre = b.statistic(mirror, b.position(), "POINT", "Mean")
    normal_node = b.node("GeometryNodeInputNormal")
    n = b.normalize(b.statistic(mirror, b.expr(normal_node.outputs["Normal"]), "FACE", "Mean"))
    # The far side of the mirror plane, seen from the camera.
    toward_eye = b.select(ortho, axis, eye - centre)
    away = b.select(b.dot(n, toward_eye) > 0.0, n * -1.0, n)
    geometry = _clip_dropping(b, group_in.outputs["Geometry"], away, -b.dot(away, centre))
    # The pyramid: one half-space per edge of the outline's hull.
    hull = b.node("GeometryNodeConvexHull")
    b.link(mirror, hull.inputs["Geometry"])
    size = b.node("GeometryNodeAttributeDomainSize", component="MESH")
    b.link(hull.outputs["Convex Hull"], size.inputs["Geometry"])
    repeat_in = b.node("GeometryNodeRepeatInput")
    repeat_out = b.node("GeometryNodeRepeatOutput")
    repeat_in.pair_with_output(repeat_out)
    repeat_out.repeat_items.new("INT", "Edge")
    b.link(size.outputs["Edge Count"], repeat_in.inputs["Iterations"])
    b.link(geometry, repeat_in.inputs["Geometry"])
    repeat_in.inputs["Edge"].default_value = 0
    edge = repeat_in.outputs["Edge"]
    ends = b.node("GeometryNodeInputMeshEdgeVertices")
    corners = []
    for end in ("Position 1", "Position 2"):
        sample = b.node("GeometryNodeSampleIndex", data_type="FLOAT_VECTOR", domain="EDGE")
        b.link(hull.outputs["Convex Hull"], sample.inputs["Geometry"])
        b.link(ends.outputs[end], sample.inputs["Value"])
        b.link(edge, sample.inputs["Index"])
        corners.append(b.expr(sample.outputs[0]))
    e1, e2 = corners
    across = b.select(ortho, b.arith("CROSS_PRODUCT", e2 - e1, axis),
                      b.arith("CROSS_PRODUCT", e1 - eye, e2 - eye))
    unit = b.normalize(across)
    inward = b.select(b.dot(unit, centre - e1) < 0.0, unit * -1.0, unit)
    distance = b.node("ShaderNodeVectorMath", operation="LENGTH")
    b.link((eye - centre).socket, distance.inputs[0])
    margin = b.expr(distance.outputs["Value"]) * PORTAL_MARGIN
    clipped = _clip_dropping(b, repeat_in.outputs["Geometry"], inward, margin - b.dot(inward, e1))
    b.link(clipped, repeat_out.inputs["Geometry"])
    b.link((b.expr(edge) + 1.0).socket, repeat_out.inputs["Edge"])
    b.link(repeat_out.outputs["Geometry"], group_out.inputs["Geometry"])
    return ng
