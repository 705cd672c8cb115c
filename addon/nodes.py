"""A small expression builder for geometry-nodes trees made from Python.

``Expr`` wraps an output socket; arithmetic on it adds Math / Vector Math nodes, so a
formula reads as a formula (``p - n * (2.0 * dot(p - c, n))``) instead of fifty lines
of ``nodes.new`` and ``links.new``. Works on Blender 4.2 to 5.x (only nodes and
properties those versions share).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Union

import bpy

Operand = Union["Expr", float, int, Sequence[float]]

__all__ = ["Builder", "Expr", "tagged_group"]

GROUP_TAG = "stencil_passes_group"


def tagged_group(label: str, version: str, inputs: Sequence[tuple[str, str]]
                 ) -> tuple[bpy.types.NodeTree, bool]:
    """The geometry-nodes group tagged ``version`` (found by its tag, so a rename keeps
    it), or a new one named ``label`` with ``inputs`` (name, socket type) and a Geometry
    output; True when it is new (its nodes are still to be built)."""
    for group in bpy.data.node_groups:
        if group.get(GROUP_TAG) == version:
            return group, False
    ng = bpy.data.node_groups.new(label, "GeometryNodeTree")
    ng[GROUP_TAG] = version
    for name, socket_type in inputs:
        ng.interface.new_socket(name, in_out="INPUT", socket_type=socket_type)
    ng.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    return ng, True


class Expr:
    """An output socket of kind ``"FLOAT"``, ``"VECTOR"`` or ``"BOOLEAN"`` in ``builder``."""

    def __init__(self, builder: Builder, socket: bpy.types.NodeSocket, kind: str) -> None:
        self.b, self.socket, self.kind = builder, socket, kind

    def __add__(self, other: Operand) -> Expr:
        return self.b.arith("ADD", self, other)

    def __radd__(self, other: Operand) -> Expr:
        return self.b.arith("ADD", other, self)

    def __sub__(self, other: Operand) -> Expr:
        return self.b.arith("SUBTRACT", self, other)

    def __rsub__(self, other: Operand) -> Expr:
        return self.b.arith("SUBTRACT", other, self)

    def __mul__(self, other: Operand) -> Expr:
        return self.b.arith("MULTIPLY", self, other)

    def __rmul__(self, other: Operand) -> Expr:
        return self.b.arith("MULTIPLY", other, self)

    def __truediv__(self, other: Operand) -> Expr:
        return self.b.arith("DIVIDE", self, other)

    def __neg__(self) -> Expr:
        return self.b.arith("MULTIPLY", self, -1.0)

    def __lt__(self, other: Operand) -> Expr:
        return self.b.compare("LESS_THAN", self, other)

    def __ge__(self, other: Operand) -> Expr:
        return self.b.compare("GREATER_EQUAL", self, other)

    def __gt__(self, other: Operand) -> Expr:
        return self.b.compare("GREATER_THAN", self, other)

    def __and__(self, other: Expr) -> Expr:
        return self.b.boolean("AND", self, other)

    def __or__(self, other: Expr) -> Expr:
        return self.b.boolean("OR", self, other)

    def __invert__(self) -> Expr:
        return self.b.boolean("NOT", self)


class Builder:
    """Adds nodes to ``tree`` (a GeometryNodeTree) and links them."""

    def __init__(self, tree: bpy.types.NodeTree) -> None:
        self.tree = tree
        self.count = 0

    def node(self, kind: str, **props: object) -> bpy.types.Node:
        node = self.tree.nodes.new(kind)
        for name, value in props.items():
            setattr(node, name, value)
        node.location = (180 * (self.count % 12), -160 * (self.count // 12))
        self.count += 1
        return node

    def link(self, socket: bpy.types.NodeSocket, target: bpy.types.NodeSocket) -> None:
        self.tree.links.new(socket, target)

    def feed(self, target: bpy.types.NodeSocket, value: Operand) -> None:
        """Link ``value`` into ``target``, or set it as the socket's constant."""
        if isinstance(value, Expr):
            self.link(value.socket, target)
        elif isinstance(value, (int, float)):
            target.default_value = float(value) if target.type == "VALUE" else value
        else:
            target.default_value = tuple(float(v) for v in value)

    # -- values -------------------------------------------------------------------------
    def expr(self, socket: bpy.types.NodeSocket) -> Expr:
        kind = {"VALUE": "FLOAT", "VECTOR": "VECTOR", "BOOLEAN": "BOOLEAN", "INT": "FLOAT"}.get(socket.type, socket.type)
        return Expr(self, socket, kind)

    def const(self, value: Operand) -> Expr:
        if isinstance(value, Expr):
            return value
        if isinstance(value, (int, float)):
            node = self.node("ShaderNodeValue")
            node.outputs[0].default_value = float(value)
            return Expr(self, node.outputs[0], "FLOAT")
        node = self.node("FunctionNodeInputVector")
        node.vector = tuple(float(v) for v in value)
        return Expr(self, node.outputs[0], "VECTOR")

    def position(self) -> Expr:
        return Expr(self, self.node("GeometryNodeInputPosition").outputs[0], "VECTOR")

    def attribute(self, name: str, kind: str = "VECTOR") -> Expr:
        node = self.node("GeometryNodeInputNamedAttribute", data_type="FLOAT_VECTOR" if kind == "VECTOR" else "FLOAT")
        node.inputs["Name"].default_value = name
        return Expr(self, node.outputs["Attribute"], kind)

    # -- arithmetic ---------------------------------------------------------------------
    def arith(self, op: str, a: Operand, b: Operand) -> Expr:
        ea, eb = self.const(a), self.const(b)
        if ea.kind == "FLOAT" and eb.kind == "FLOAT":
            node = self.node("ShaderNodeMath", operation=op)
            self.link(ea.socket, node.inputs[0])
            self.link(eb.socket, node.inputs[1])
            return Expr(self, node.outputs[0], "FLOAT")
        if op in ("MULTIPLY", "DIVIDE") and (ea.kind == "FLOAT" or eb.kind == "FLOAT"):
            vector, scalar = (eb, ea) if ea.kind == "FLOAT" else (ea, eb)
            if op == "DIVIDE":
                if ea.kind == "FLOAT":
                    raise TypeError("float / vector is not defined")
                scalar = self.arith("DIVIDE", 1.0, scalar)
            node = self.node("ShaderNodeVectorMath", operation="SCALE")
            self.link(vector.socket, node.inputs[0])
            self.link(scalar.socket, node.inputs["Scale"])
            return Expr(self, node.outputs["Vector"], "VECTOR")
        if ea.kind == "FLOAT" or eb.kind == "FLOAT":
            raise TypeError(f"{op} of a vector and a float")
        node = self.node("ShaderNodeVectorMath", operation=op)
        self.link(ea.socket, node.inputs[0])
        self.link(eb.socket, node.inputs[1])
        return Expr(self, node.outputs["Vector"], "VECTOR")

    def dot(self, a: Operand, b: Operand) -> Expr:
        node = self.node("ShaderNodeVectorMath", operation="DOT_PRODUCT")
        self.link(self.const(a).socket, node.inputs[0])
        self.link(self.const(b).socket, node.inputs[1])
        return Expr(self, node.outputs["Value"], "FLOAT")

    def normalize(self, a: Expr) -> Expr:
        node = self.node("ShaderNodeVectorMath", operation="NORMALIZE")
        self.link(a.socket, node.inputs[0])
        return Expr(self, node.outputs["Vector"], "VECTOR")

    def compare(self, op: str, a: Operand, b: Operand) -> Expr:
        node = self.node("FunctionNodeCompare", data_type="FLOAT", operation=op)
        self.link(self.const(a).socket, node.inputs[0])
        self.link(self.const(b).socket, node.inputs[1])
        return Expr(self, node.outputs["Result"], "BOOLEAN")

    def boolean(self, op: str, a: Expr, b: Expr | None = None) -> Expr:
        node = self.node("FunctionNodeBooleanMath", operation=op)
        self.link(a.socket, node.inputs[0])
        if b is not None:
            self.link(b.socket, node.inputs[1])
        return Expr(self, node.outputs[0], "BOOLEAN")

    def select(self, condition: Expr, if_true: Operand, if_false: Operand) -> Expr:
        t, f = self.const(if_true), self.const(if_false)
        kind = "VECTOR" if "VECTOR" in (t.kind, f.kind) else "FLOAT"
        node = self.node("GeometryNodeSwitch", input_type=kind)
        self.link(condition.socket, node.inputs["Switch"])
        self.link(f.socket, node.inputs["False"])
        self.link(t.socket, node.inputs["True"])
        return Expr(self, node.outputs["Output"], kind)

    def as_float(self, condition: Expr) -> Expr:
        return self.select(condition, 1.0, 0.0)

    def on_domain(self, value: Expr, domain: str) -> Expr:
        """``value`` evaluated on ``domain`` (then interpolated to where it is used)."""
        node = self.node("GeometryNodeFieldOnDomain", domain=domain,
                         data_type="FLOAT_VECTOR" if value.kind == "VECTOR" else
                         ("BOOLEAN" if value.kind == "BOOLEAN" else "FLOAT"))
        self.link(value.socket, node.inputs[0])
        return Expr(self, node.outputs[0], value.kind)

    def statistic(self, geometry: bpy.types.NodeSocket, value: Expr, domain: str, output: str) -> Expr:
        node = self.node("GeometryNodeAttributeStatistic", domain=domain,
                         data_type="FLOAT_VECTOR" if value.kind == "VECTOR" else "FLOAT")
        self.link(geometry, node.inputs["Geometry"])
        self.link(value.socket, node.inputs["Attribute"])
        return Expr(self, node.outputs[output], value.kind)

    def active_camera(self) -> tuple[Expr, Expr]:
        """The scene's active camera as (its position, its axis toward the viewer: local
        +Z), relative to the object the group runs on."""
        camera = self.node("GeometryNodeObjectInfo", transform_space="RELATIVE")
        self.link(self.node("GeometryNodeInputActiveCamera").outputs[0], camera.inputs["Object"])
        rotate = self.node("ShaderNodeVectorRotate", rotation_type="EULER_XYZ")
        rotate.inputs["Vector"].default_value = (0.0, 0.0, 1.0)
        self.link(camera.outputs["Rotation"], rotate.inputs["Rotation"])
        return self.expr(camera.outputs["Location"]), self.normalize(self.expr(rotate.outputs["Vector"]))

    def geometry_switch(self, condition: Expr, if_true: bpy.types.NodeSocket,
                        if_false: bpy.types.NodeSocket) -> bpy.types.NodeSocket:
        node = self.node("GeometryNodeSwitch", input_type="GEOMETRY")
        self.link(condition.socket, node.inputs["Switch"])
        self.link(if_false, node.inputs["False"])
        self.link(if_true, node.inputs["True"])
        return node.outputs["Output"]
