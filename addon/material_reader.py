"""Blender materials as the stencil render draws them (README › Materials): the shader
feeding the active Material Output read into one ``core.material_graph`` description,
per pixel on both devices.

Shaders: Principled BSDF, Diffuse, Emission, Glossy, Transparent, Mix Shader and Add
Shader (a Mix factor may vary per pixel). Inputs: constants and the node set below,
through reroutes and node groups. A node outside the set, or an input the reader cannot
draw, gives one warning naming the material and the node, and the material's viewport
Display colour; a missing image shows magenta, as Blender.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from .core.material_graph import MATH_OPS, MAX_OBJECT_ATTRIBUTES, MIX_BLENDS, NOISE_TYPES, VECTOR_OPS, Builder
from .core.raster import srgb_decode
from .core.shading import LIGHT_PATH_OUTPUTS, OBJECT_INFO_FIELDS, Material, Texture

__all__ = ["MAGENTA", "constant", "image_texture", "one_frame", "read_material", "read_mirror", "shininess",
           "world_color"]

MAGENTA = (1.0, 0.0, 1.0)  # what Blender shows for a missing image
LUT_SIZE = 256  # Cycles' RAMP_TABLE_SIZE: ramps and curves are tables of this many entries

_TEXTURES: dict[tuple[object, ...], Texture] = {}
_TABLES: dict[bytes, Texture] = {}


def image_texture(image: bpy.types.Image) -> Texture | None:
    """An Image as a scene-linear ``Texture`` (sRGB images decoded with the sRGB curve,
    float, Linear and Non-Color ones as they are), kept while the image's pointer, size,
    colour space and file stay the same; None for an image without pixels."""
    w, h = (int(v) for v in image.size)
    if w == 0 or h == 0:
        return None
    space = image.colorspace_settings.name
    key = (image.as_pointer(), w, h, space, image.filepath_raw, image.source, bool(image.is_float))
    cached = _TEXTURES.get(key)
    if cached is not None:
        return cached
    texels = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(texels)
    texels = texels.reshape(h, w, 4)
    if space == "sRGB" and not image.is_float:
        texels[..., :3] = srgb_decode(texels[..., :3])
    if len(_TEXTURES) > 32:
        _TEXTURES.clear()
    texture = _TEXTURES[key] = Texture(np.ascontiguousarray(texels))
    return texture


def _table(rows: npt.NDArray[np.float32]) -> Texture:
    """A lookup table (N, 4) as a 1-row texture, the same ``Texture`` for the same
    values (so a GPU uploads it once)."""
    data = np.ascontiguousarray(rows, dtype=np.float32).reshape(1, -1, 4)
    key = hashlib.blake2b(data.tobytes(), digest_size=16).digest()
    cached = _TABLES.get(key)
    if cached is None:
        if len(_TABLES) > 256:
            _TABLES.clear()
        cached = _TABLES[key] = Texture(data)
    return cached


_RAMPS: dict[tuple[object, ...], Texture] = {}
_CURVES: dict[tuple[object, ...], Texture] = {}  # RGB Curves' tables, by their points


def _ramp_table(ramp: bpy.types.ColorRamp) -> Texture:
    """A Color Ramp's table (Cycles': ``LUT_SIZE`` samples of ``evaluate``), made again
    only when its stops or modes change (256 evaluations per frame cost ~1 ms)."""
    key = (ramp.interpolation, ramp.color_mode, ramp.hue_interpolation,
           tuple((float(e.position), tuple(float(c) for c in e.color)) for e in ramp.elements))
    found = _RAMPS.get(key)
    if found is None:
        rows = np.array([tuple(ramp.evaluate(i / (LUT_SIZE - 1))) for i in range(LUT_SIZE)], dtype=np.float32)
        if len(_RAMPS) > 256:
            _RAMPS.clear()
        found = _RAMPS[key] = _table(rows)
    return found


def shininess(roughness: float) -> float:
    """The Blinn-Phong exponent of a roughness (Beckmann's α = roughness²)."""
    return float(np.clip(2.0 / max(roughness, 0.05) ** 4 - 2.0, 1.0, 512.0))


def constant(socket: bpy.types.NodeSocket | None) -> tuple[float, float, float] | float | None:
    """A node input's value when it is a constant: its own value, or an RGB or Value
    node's feeding it (through reroutes); a colour as linear RGB. None when something
    else feeds it (a texture, a chain of nodes) or there is no such input."""
    if socket is None:
        return None
    while socket.is_linked:
        node = socket.links[0].from_node
        if node.type == "REROUTE":
            socket = node.inputs[0]
            continue
        if node.type in ("RGB", "VALUE"):
            value = node.outputs[0].default_value
            break
        return None
    else:
        value = socket.default_value
    if isinstance(value, float):
        return float(value)
    try:
        items = tuple(float(v) for v in value)
    except TypeError:
        return float(value)
    return (items[0], items[1], items[2]) if len(items) >= 3 else None


class Unsupported(Exception):
    """A node or input the reader cannot draw; the message says which."""


@dataclass
class _Closure:
    """A surface shader as graph values, linear in its weight so Mix and Add Shader
    combine closures: ``albedo`` (diffuse colour × opaque weight), ``specular`` (the
    highlight's colour × weight), ``roughness``, ``emission``, ``opacity`` (1 minus the
    Transparent share)."""

    albedo: int
    specular: int
    roughness: int
    emission: int
    opacity: int
    dielectric: int = -1  # a mirror's reflectance: the dielectric Fresnel's weight (tint × share)
    metal: int = -1  # ... and Schlick's F0 of its metallic (or Glossy) share


# How Voronoi hashes its cells: PCG on integer cells since Blender 5.0 (lookup3 on float
# bits before).
_CELL_HASH = "pcg" if bpy.app.version >= (5, 0, 0) else "lookup3"
_TEXCOORD_ATTRIBUTES = {"UV": "uv", "Generated": "generated", "Object": "object"}


class _Reader:
    """Reads one material's node tree into a ``Builder``."""

    def __init__(self, world: bool = False) -> None:
        self.world = world  # a World's tree: coordinates are the camera ray's direction
        self.b = Builder()
        self.memo: dict[tuple[Any, ...], int] = {}
        self.groups: list[bpy.types.Node] = []  # the group nodes being read, outermost first
        self.zero3 = self.b.const((0.0, 0.0, 0.0))
        self.warnings: list[str] = []
        self.layer_f0 = 0.0  # the F0 of a Principled's dielectric layer over its diffuse
        self.normal = -1  # a shader's Normal input (a Normal Map): the material's shading normal
        self.layer_ior = 1.5  # the IOR that gives a Principled's F0 (its level applied), for mirrors
        # While a Bump node's height is read beside the shaded point: (axis, Filter Width op).
        self.shift: tuple[int, int] | None = None
        # The normal the surface's nodes see by default: the mesh's, or the one the
        # Material Output's Displacement bumps (Cycles' bump_from_displacement).
        self.base_normal = -1
        self.pass_index = 0.0  # the material's, for an Object Info's Material Index

    # -- values ------------------------------------------------------------------------
    def surface_normal(self) -> int:
        """The default normal of the surface's nodes (``base_normal``, else the mesh's)."""
        return self.base_normal if self.base_normal >= 0 else self.b.op("normal", [], (), 3)

    def attribute(self, name: str) -> int:
        """An attribute at the shaded point, or beside it while a Bump's height is read."""
        if self.shift is None:
            return self.b.attribute(name)
        axis, fw = self.shift
        return self.b.attribute_at(name, fw, axis)

    def default(self, socket: bpy.types.NodeSocket) -> int:
        value = getattr(socket, "default_value", 0.0)
        if isinstance(value, (int, float)):
            return self.b.const(float(value))
        items = [float(v) for v in value]
        return self.b.const(items[:3] if len(items) >= 3 else items + [0.0] * (3 - len(items)))

    def link_of(self, socket: bpy.types.NodeSocket) -> bpy.types.NodeLink | None:
        if not socket.is_linked:
            return None
        link = socket.links[0]
        if getattr(link, "is_muted", False) or not getattr(link, "is_valid", True):
            return None
        return link

    def value(self, socket: bpy.types.NodeSocket | None, size: int, implicit: str | None = None) -> int:
        """The value an input socket receives, as ``size`` (1: float, 3: vector or
        colour); ``implicit``: the attribute an unlinked vector input of a texture reads."""
        if socket is None:
            return self.b.const(0.0) if size == 1 else self.zero3
        link = self.link_of(socket)
        if link is None:
            if implicit is not None and self.world:
                return self.b.op("sky_dir", [], (), 3)
            if implicit is not None:
                return self.b.as_vector(self.attribute(implicit))
            return self.convert(self.default(socket), socket.type, size)
        index = self.output(link.from_node, link.from_socket)
        return self.convert(index, link.from_socket.type, size)

    def convert(self, index: int, kind: str, size: int) -> int:
        """A value of socket type ``kind`` converted as Blender converts between sockets."""
        have = self.b.size(index)
        if size == have:
            return index
        if size == 1:
            if kind == "RGBA":
                return self.b.as_float(index)
            return self.b.vector_as_float(self.b.as_vector(index))
        if have == 4:
            return self.b.op("swz", [index], (0, 1, 2), 3)
        return self.b.as_vector(index)

    def output(self, node: bpy.types.Node, socket: bpy.types.NodeSocket) -> int:
        key = (tuple(g.as_pointer() for g in self.groups), node.as_pointer(), socket.identifier, self.shift)
        known = self.memo.get(key)
        if known is None:
            if getattr(node, "mute", False):
                known = self.muted(node, socket)
            else:
                known = self.read_output(node, socket)
            self.memo[key] = known
        return known

    def muted(self, node: bpy.types.Node, socket: bpy.types.NodeSocket) -> int:
        """A muted node passes its first input of the output's type through."""
        for inp in node.inputs:
            if inp.type == socket.type or (inp.type in ("RGBA", "VECTOR") and socket.type in ("RGBA", "VECTOR")):
                return self.value(inp, 1 if socket.type == "VALUE" else 3)
        return self.b.const(0.0) if socket.type == "VALUE" else self.zero3

    def inp(self, node: bpy.types.Node, name: str, size: int, implicit: str | None = None) -> int:
        socket = node.inputs.get(name)
        if socket is None:
            raise Unsupported(f"node '{node.name}' has no input '{name}' here")
        return self.value(socket, size, implicit)

    def by_identifier(self, node: bpy.types.Node, identifier: str, size: int) -> int:
        socket = next((s for s in node.inputs if s.identifier == identifier), None)
        return self.value(socket, size)

    def read_output(self, node: bpy.types.Node, socket: bpy.types.NodeSocket) -> int:
        b = self.b
        kind = node.type
        out = socket.identifier  # names change between versions ("Fac" shows as "Factor")
        out = "Fac" if out == "Factor" else out
        if kind == "REROUTE":
            return self.value(node.inputs[0], 3 if socket.type != "VALUE" else 1)
        if kind in ("RGB", "VALUE"):
            return self.default(node.outputs[0])
        if kind == "GROUP":
            return self.group_output(node, socket)
        if kind == "GROUP_INPUT":
            if not self.groups:
                raise Unsupported(f"node '{node.name}' is a group input outside a group")
            outer = self.groups.pop()
            try:
                target = next((s for s in outer.inputs if s.identifier == socket.identifier), None)
                return self.value(target, 1 if socket.type == "VALUE" else 3)
            finally:
                self.groups.append(outer)
        if kind == "TEX_COORD" and self.world:
            if out not in ("Generated", "Normal", "Object"):
                raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads in a world")
            return b.op("sky_dir", [], (), 3)
        if kind == "TEX_ENVIRONMENT":
            if node.projection != "EQUIRECTANGULAR":
                raise Unsupported(f"the {node.projection.title()} projection of '{node.name}' is not one the "
                                  "stencil render reads")
            uv = b.op("equirect", [self.inp(node, "Vector", 3, "generated")], (), 3)
            return self.image(node, uv, out, "REPEAT")
        if kind == "TEX_COORD" and out in ("Normal", "Camera", "Window", "Reflection"):
            return self.texture_coordinate(out)
        if kind == "NORMAL":
            # Cycles' svm_node_normal: the node's direction (normalised), and its dot
            # product with the normalised input.
            direction = np.asarray(node.outputs["Normal"].default_value, dtype=np.float64)
            length = float(np.linalg.norm(direction))
            unit = b.const(tuple(float(c) for c in (direction / length if length > 0.0 else direction)))
            if out == "Normal":
                return unit
            zero = self.zero3
            normal = b.op("vmath", [self.inp(node, "Normal", 3), zero, zero, b.const(1.0)], ("NORMALIZE",), 3)
            return b.op("vmath", [unit, normal, zero, b.const(1.0)], ("DOT_PRODUCT",), 1)
        if kind == "VECT_TRANSFORM" and not self.world:
            # Cycles' svm_node_vector_transform between World (the real world inside a
            # mirror), Object and Camera space, of a Point, Vector or Normal.
            return b.op("vtransform", [self.inp(node, "Vector", 3)],
                        (node.vector_type, node.convert_from, node.convert_to), 3)
        if kind == "CAMERA" and not self.world:
            # Cycles' svm_node_camera: the point in camera space (+Z forward), normalised,
            # its z and its length; the real point inside a mirror.
            point = b.op("texco_camera", [], (), 3)
            if out not in ("View Vector", "View Z Depth", "View Distance"):
                raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads")
            if out == "View Z Depth":
                return b.op("swz", [point], (2,), 1)
            zero = self.zero3
            return b.op("vmath", [point, zero, zero, b.const(1.0)], ("NORMALIZE" if out == "View Vector" else "LENGTH",),
                        3 if out == "View Vector" else 1)
        if kind == "TEX_COORD":
            name = _TEXCOORD_ATTRIBUTES.get(out)
            if name is None or (out == "Object" and node.object is not None):
                raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads")
            return b.as_vector(self.attribute(name))
        if kind == "UVMAP":
            if getattr(node, "from_instancer", False):
                raise Unsupported(f"'{node.name}' reads the instancer's UVs, which the stencil render does not")
            return b.as_vector(self.attribute(f"uv:{node.uv_map}" if node.uv_map else "uv"))
        if kind == "VERTEX_COLOR":
            attr = self.attribute(f"color:{node.layer_name}")
            return b.op("swz", [attr], (3,), 1) if out == "Alpha" else b.as_vector(attr)
        if kind == "ATTRIBUTE":
            if node.attribute_type in ("OBJECT", "INSTANCER") and not self.world:
                # The object's (or instancer's) property of that name or path, as Cycles
                # looks it up; one value for the whole object.
                if (node.attribute_type, node.attribute_name) not in b.object_attributes \
                        and len(b.object_attributes) >= MAX_OBJECT_ATTRIBUTES:
                    raise Unsupported(f"'{node.name}' reads a {MAX_OBJECT_ATTRIBUTES + 1}th object attribute; the "
                                      f"stencil render reads {MAX_OBJECT_ATTRIBUTES} per material")
                attr = b.object_attribute(node.attribute_type, node.attribute_name)
            elif node.attribute_type == "VIEW_LAYER":
                # The view layer's, scene's or world's property, one value for the frame:
                # folded into the graph (Cycles' resolve_view_layer_attributes); 0 when
                # not found, as there.
                lookup = _LAYER_ATTRIBUTE[0]
                found = lookup(node.attribute_name) if lookup is not None else None
                attr = b.const(found if found is not None else (0.0, 0.0, 0.0, 0.0))
            elif node.attribute_type != "GEOMETRY":
                raise Unsupported(f"'{node.name}' reads a {node.attribute_type.lower()} attribute, which the "
                                  "stencil render does not")
            else:
                attr = self.attribute(f"attr:{node.attribute_name}")
            if out == "Alpha":
                return b.op("swz", [attr], (3,), 1)
            if out == "Fac":
                return b.op("avg", [attr], size=1)
            return b.as_vector(attr)
        if kind in ("TEX_CHECKER", "TEX_BRICK", "TEX_GRADIENT", "TEX_WAVE", "TEX_IMAGE", "TEX_VORONOI", "TEX_NOISE",
                    "TEX_MAGIC", "TEX_WHITE_NOISE"):
            return self.texture(node, out)
        if kind == "MAPPING":
            v = self.inp(node, "Vector", 3)
            loc = self.value(node.inputs.get("Location"), 3) if node.vector_type in ("POINT", "TEXTURE") \
                else self.zero3
            rot = self.inp(node, "Rotation", 3)
            scale = self.inp(node, "Scale", 3)
            return b.op("mapping", [v, loc, rot, scale], (node.vector_type,), 3)
        if kind == "VECTOR_ROTATE":
            return self.vector_rotate(node)
        if kind == "MAP_RANGE":
            return self.map_range(node)
        if kind == "CLAMP":
            value, low, high = (self.inp(node, n, 1) for n in ("Value", "Min", "Max"))
            if node.clamp_type == "RANGE":  # either way round
                low, high = (b.op("math", [low, high, b.const(0.0)], (name, False), 1)
                             for name in ("MINIMUM", "MAXIMUM"))
            raised = b.op("math", [value, low, b.const(0.0)], ("MAXIMUM", False), 1)
            return b.op("math", [raised, high, b.const(0.0)], ("MINIMUM", False), 1)
        if kind == "RGBTOBW":
            return b.op("lum", [self.inp(node, "Color", 3)], size=1)
        if kind == "BLACKBODY":
            return b.op("blackbody", [self.inp(node, "Temperature", 1)], size=3)
        if kind == "GAMMA":
            return b.op("gamma", [self.inp(node, "Color", 3), self.inp(node, "Gamma", 1)], size=3)
        if kind == "LIGHT_PATH":
            return self.light_path(node, out)
        if kind in ("FRESNEL", "LAYER_WEIGHT", "NEW_GEOMETRY", "OBJECT_INFO") and self.world:
            raise Unsupported(f"'{node.name}' reads a surface, which a world has not")
        if kind == "FRESNEL":
            eta = b.op("math", [self.inp(node, "IOR", 1), b.const(1e-5), b.const(0.0)], ("MAXIMUM", False), 1)
            back = b.arith("/", b.const(1.0), eta)
            return b.op("fresnel_cos", [eta, back, self.normal_input(node), b.op("view", [], (), 3)], size=1)
        if kind == "LAYER_WEIGHT":
            blend = self.inp(node, "Blend", 1)
            normal, view = self.normal_input(node), b.op("view", [], (), 3)
            if out == "Facing":
                return b.op("facing", [blend, normal, view], size=1)
            eta = b.op("math", [b.arith("-", b.const(1.0), blend), b.const(1e-5), b.const(0.0)], ("MAXIMUM", False), 1)
            return b.op("fresnel_cos", [b.arith("/", b.const(1.0), eta), eta, normal, view], size=1)
        if kind == "OBJECT_INFO":
            if out == "Material Index":
                return b.const(self.pass_index)
            field = OBJECT_INFO_FIELDS.get(out)
            if field is None:
                raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads")
            return b.op("obj_info", [], (field[0],), field[1])
        if kind == "NEW_GEOMETRY":
            # Where Cycles' ray meets the surface: inside a mirror, the real object's point,
            # normal and incoming direction, not the reflection's (``real_pos``).
            if out == "Position":
                return b.op("real_pos", [], (), 3)
            if out == "Normal":
                return b.op("real_dir", [self.surface_normal()], (), 3)
            if out == "Incoming":
                return b.op("real_dir", [b.op("view", [], (), 3)], (), 3)
            if out == "Backfacing":
                return b.op("backfacing", [], (), 1)
            raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads")
        if kind == "BUMP":
            return self.bump(node)
        if kind == "DISPLACEMENT":
            return self.displacement(node)
        if kind == "VECTOR_DISPLACEMENT":
            return self.vector_displacement(node)
        if kind == "NORMAL_MAP":
            space = node.space
            if space not in ("TANGENT", "WORLD"):
                raise Unsupported(f"the {space.title()} space of normal map '{node.name}' is not one the stencil "
                                  "render reads")
            tangent = b.attribute(f"tangent:{node.uv_map}")
            return b.op("normal_map", [self.inp(node, "Color", 3), self.inp(node, "Strength", 1), tangent,
                                       self.surface_normal()], (space,), 3)
        if kind == "MIX":
            return self.mix(node)
        if kind == "MIX_RGB":
            t = b.op("clamp", [self.inp(node, "Fac", 1), b.const(0.0), b.const(1.0)], size=1)
            blend = node.blend_type
            if blend not in MIX_BLENDS:
                raise Unsupported(f"the {blend.title()} blend of '{node.name}' is not one the stencil render reads")
            return b.op("mix", [t, self.inp(node, "Color1", 3), self.inp(node, "Color2", 3)],
                        (blend, bool(node.use_clamp)), 3)
        if kind == "VALTORGB":
            ramp = node.color_ramp
            table = b.texture(_ramp_table(ramp))
            looked = b.op("lut", [self.inp(node, "Fac", 1)],
                          (table, ramp.interpolation != "CONSTANT", False, 0.0, 1.0, "ramp"), 4)
            return b.op("swz", [looked], (3,), 1) if out == "Alpha" else b.op("swz", [looked], (0, 1, 2), 3)
        if kind in ("CURVE_RGB", "CURVE_VEC", "CURVE_FLOAT"):
            return self.curves(node)
        if kind == "HUE_SAT":
            return b.op("hsv", [self.inp(node, "Hue", 1), self.inp(node, "Saturation", 1), self.inp(node, "Value", 1),
                                self.inp(node, "Fac", 1), self.inp(node, "Color", 3)], size=3)
        if kind == "INVERT":
            return b.op("invert", [self.inp(node, "Fac", 1), self.inp(node, "Color", 3)], size=3)
        if kind == "BRIGHTCONTRAST":
            return b.op("bc", [self.inp(node, "Color", 3), self.inp(node, "Bright", 1), self.inp(node, "Contrast", 1)],
                        size=3)
        if kind == "MATH":
            op = node.operation
            if op not in MATH_OPS:
                raise Unsupported(f"the {op.replace('_', ' ').title()} operation of '{node.name}' is not one the "
                                  "stencil render reads")
            args = [self.value(node.inputs[i], 1) if i < len(node.inputs) else b.const(0.0) for i in range(3)]
            return b.op("math", args, (op, bool(node.use_clamp)), 1)
        if kind == "VECT_MATH":
            op = node.operation
            if op not in VECTOR_OPS:
                raise Unsupported(f"the {op.replace('_', ' ').title()} operation of '{node.name}' is not one the "
                                  "stencil render reads")
            vectors = [s for s in node.inputs if s.type == "VECTOR"]
            args = [self.value(vectors[i], 3) if i < len(vectors) else self.zero3 for i in range(3)]
            scale = self.value(node.inputs.get("Scale"), 1)
            result = b.op("vmath", [*args, scale], (op,), VECTOR_OPS[op][2])
            if out == "Value":
                return result if b.size(result) == 1 else b.vector_as_float(result)
            return result if b.size(result) == 3 else b.as_vector(result)
        if kind in ("SEPARATE_COLOR", "SEPRGB", "SEPHSV", "SEPXYZ"):
            mode = getattr(node, "mode", "HSV" if kind == "SEPHSV" else "RGB")
            source = node.inputs[0]
            c = self.value(source, 3)
            if mode in ("HSV", "HSL"):
                c = b.op("rgb2hsv" if mode == "HSV" else "rgb2hsl", [c], size=3)
            elif mode != "RGB":
                raise Unsupported(f"the {mode} mode of '{node.name}' is not one the stencil render reads")
            index = [s.identifier for s in node.outputs if s.enabled].index(socket.identifier)
            return b.op("swz", [c], (index,), 1)
        if kind in ("COMBINE_COLOR", "COMBRGB", "COMBHSV", "COMBXYZ"):
            mode = getattr(node, "mode", "HSV" if kind == "COMBHSV" else "RGB")
            parts = [self.value(s, 1) for s in node.inputs if s.enabled][:3]
            c = b.op("vec", parts, size=3)
            if mode in ("HSV", "HSL"):
                return b.op("hsv2rgb" if mode == "HSV" else "hsl2rgb", [c], size=3)
            if mode != "RGB":
                raise Unsupported(f"the {mode} mode of '{node.name}' is not one the stencil render reads")
            return c
        raise Unsupported(f"node '{node.name}' ({node.bl_label}) is not one the stencil render reads")

    def group_output(self, node: bpy.types.Node, socket: bpy.types.NodeSocket) -> int:
        tree = node.node_tree
        if tree is None or node in self.groups or len(self.groups) > 16:
            raise Unsupported(f"group node '{node.name}' has no node group the stencil render can read")
        output = next((n for n in tree.nodes if n.type == "GROUP_OUTPUT" and n.is_active_output), None)
        if output is None:
            output = next((n for n in tree.nodes if n.type == "GROUP_OUTPUT"), None)
        target = next((s for s in output.inputs if s.identifier == socket.identifier), None) if output else None
        if target is None:
            raise Unsupported(f"group node '{node.name}' has no output '{socket.name}' inside")
        if socket.type == "SHADER":
            raise Unsupported(f"group node '{node.name}' outputs a shader, which the stencil render does not read")
        self.groups.append(node)
        try:
            return self.value(target, 1 if socket.type == "VALUE" else 3)
        finally:
            self.groups.pop()

    def texture(self, node: bpy.types.Node, out: str) -> int:
        b = self.b
        kind = node.type
        implicit = "uv" if kind == "TEX_IMAGE" else "generated"
        if kind in ("TEX_NOISE", "TEX_WHITE_NOISE") and getattr(node, "noise_dimensions", "3D") == "1D":
            vector = b.const((0.0, 0.0, 0.0))  # a noise of W alone (Blender 5 shows no Vector)
        else:
            vector = self.inp(node, "Vector", 3, implicit)
        if kind == "TEX_CHECKER":
            result = b.op("checker", [vector, self.inp(node, "Color1", 3), self.inp(node, "Color2", 3),
                                      self.inp(node, "Scale", 1)], size=4)
        elif kind == "TEX_BRICK":
            names = ("Color1", "Color2", "Mortar")
            floats = ("Scale", "Mortar Size", "Mortar Smooth", "Bias", "Brick Width", "Row Height")
            args = [vector, *(self.inp(node, n, 3) for n in names), *(self.inp(node, n, 1) for n in floats)]
            result = b.op("brick", args, (float(node.offset), int(node.offset_frequency), float(node.squash),
                                          int(node.squash_frequency)), 4)
        elif kind == "TEX_VORONOI":
            return self.voronoi(node, vector, out)
        elif kind == "TEX_NOISE":
            return self.noise(node, vector, out)
        elif kind == "TEX_WHITE_NOISE":
            dims = getattr(node, "noise_dimensions", "3D")
            w = self.inp(node, "W", 1) if node.inputs.get("W") is not None else b.const(0.0)
            result = b.op("white_noise", [vector, w], (int(dims[0]),), 3)
            return b.op("swz", [result], (0,), 1) if out == "Value" else result
        elif kind == "TEX_MAGIC":
            colour = b.op("magic", [vector, self.inp(node, "Scale", 1), self.inp(node, "Distortion", 1)],
                          (int(node.turbulence_depth),), 3)
            return b.op("avg", [colour], size=1) if out == "Fac" else colour
        elif kind == "TEX_GRADIENT":
            f = b.op("gradient", [vector], (node.gradient_type,), 1)
            return f if out == "Fac" else b.as_vector(f)
        elif kind == "TEX_WAVE":
            values = [b.constant_of(self.inp(node, n, 1))
                      for n in ("Distortion", "Detail", "Detail Scale", "Detail Roughness")]
            if any(v is None for v in values):
                raise Unsupported(f"wave texture '{node.name}' is read with constant Distortion, Detail, Detail "
                                  "Scale and Detail Roughness only")
            distortion = tuple(float(v[0]) for v in values if v is not None)
            direction = node.bands_direction if node.wave_type == "BANDS" else node.rings_direction
            f = b.op("wave", [vector, self.inp(node, "Scale", 1), self.inp(node, "Phase Offset", 1)],
                     (node.wave_type, direction, node.wave_profile, *distortion), 1)
            return f if out == "Fac" else b.as_vector(f)
        else:
            if node.projection != "FLAT":
                raise Unsupported(f"the {node.projection.title()} projection of '{node.name}' is not one the "
                                  "stencil render reads")
            return self.image(node, vector, out, node.extension)
        return b.op("swz", [result], (3,), 1) if out == "Fac" else b.op("swz", [result], (0, 1, 2), 3)

    def image(self, node: bpy.types.Node, uv: int, out: str, extension: str) -> int:
        """An Image or Environment Texture's output at ``uv``: its image's colour or alpha,
        magenta (and a warning) for a missing image, as Blender shows it."""
        b = self.b
        image = node.image
        texture = image_texture(image) if image is not None else None
        if texture is None:
            self.warnings.append(f"image '{image.name if image is not None else '(none)'}' of node '{node.name}' "
                                 "is missing: shown magenta, as Blender does")
            return b.const(1.0) if out == "Alpha" else b.const(MAGENTA)
        # Smart is Cycles' Cubic (its kernel filters every mode but Closest and Linear as
        # the B-spline); EEVEE's Smart picks by magnification, which a render does not.
        interpolation = "Cubic" if node.interpolation == "Smart" else node.interpolation
        result = b.op("image", [uv], (b.texture(texture), interpolation, extension), 4)
        return b.op("swz", [result], (3,), 1) if out == "Alpha" else b.op("swz", [result], (0, 1, 2), 3)

    def voronoi(self, node: bpy.types.Node, vector: int, out: str) -> int:
        """Voronoi in 3D: F1, F2, Smooth F1, Distance to Edge or N-Sphere Radius, any
        metric (Minkowski's Exponent), constant Detail, Roughness and Lacunarity (the
        octaves of Cycles' fractal Voronoi), Normalize: as Cycles (randomness clamped to
        [0, 1], smoothness halved and clamped to [0, 0.5])."""
        b = self.b
        octaves = [constant(node.inputs.get(n)) for n in ("Detail", "Roughness", "Lacunarity")]
        feature = node.feature
        if (getattr(node, "voronoi_dimensions", "3D") != "3D"
                or feature not in ("F1", "F2", "SMOOTH_F1", "DISTANCE_TO_EDGE", "N_SPHERE_RADIUS")
                or any(v is None and n in node.inputs for v, n in zip(octaves, ("Detail", "Roughness", "Lacunarity"),
                                                                      strict=True))):
            raise Unsupported(f"voronoi texture '{node.name}' is read in 3D with constant Detail, Roughness and "
                              "Lacunarity only")
        detail, roughness, lacunarity = (float(v) if isinstance(v, float) else d
                                         for v, d in zip(octaves, (0.0, 0.5, 2.0), strict=True))
        if feature == "N_SPHERE_RADIUS":
            detail = 0.0  # (one octave, as Cycles)
        metric = node.distance if feature not in ("DISTANCE_TO_EDGE", "N_SPHERE_RADIUS") else "EUCLIDEAN"
        exponent = self.value(node.inputs.get("Exponent"), 1) if node.inputs.get("Exponent") else b.const(1.0)
        smoothness = self.value(node.inputs.get("Smoothness"), 1) if node.inputs.get("Smoothness") else b.const(1.0)
        args = [vector, self.inp(node, "Scale", 1), self.inp(node, "Randomness", 1), exponent, smoothness]
        params = (metric, _CELL_HASH, feature, bool(getattr(node, "normalize", False)), detail, roughness, lacunarity)
        wanted = {"DISTANCE_TO_EDGE": "Distance", "N_SPHERE_RADIUS": "Radius"}.get(feature)
        if wanted is not None:
            if out != wanted:
                return b.const((0.0, 0.0, 0.0))  # (Cycles' other outputs of it are zero)
            return b.op("swz", [b.op("voronoi", args, (metric, "color", *params[1:]), 4)], (3,), 1)
        if out == "Position":
            return b.op("voronoi", args, (metric, "position", *params[1:]), 3)
        if out not in ("Distance", "Color"):
            raise Unsupported(f"the {out} output of voronoi texture '{node.name}' is not one the stencil render reads")
        result = b.op("voronoi", args, (metric, "color", *params[1:]), 4)
        return b.op("swz", [result], (3,), 1) if out == "Distance" else b.op("swz", [result], (0, 1, 2), 3)

    def noise(self, node: bpy.types.Node, vector: int, out: str) -> int:
        """Noise in 1D (of W), 2D, 3D or 4D (the vector and W), of any type, with
        constant Detail, Roughness, Lacunarity, Offset, Gain and Distortion (Cycles
        clamps Detail to [0, 15] and Roughness to >= 0)."""
        b = self.b
        names = ("Detail", "Roughness", "Lacunarity", "Offset", "Gain", "Distortion")
        values = [constant(node.inputs.get(n)) for n in names]
        defaults = (2.0, 0.5, 2.0, 0.0, 1.0, 0.0)  # (older Blenders lack some inputs)
        kind = getattr(node, "noise_dimensions", "3D"), getattr(node, "noise_type", "FBM")
        if kind[0] not in ("1D", "2D", "3D", "4D") or kind[1] not in NOISE_TYPES or any(
                not isinstance(v, float) for v, n in zip(values, names, strict=True) if node.inputs.get(n) is not None):
            raise Unsupported(f"noise texture '{node.name}' is read with constant Detail, Roughness, "
                              "Lacunarity, Offset, Gain and Distortion only")
        detail, roughness, lacunarity, offset, gain, distortion = (
            float(v) if isinstance(v, float) else d for v, d in zip(values, defaults, strict=True))
        normalize = bool(getattr(node, "normalize", True))
        dims = int(kind[0][0])
        w = self.inp(node, "W", 1) if node.inputs.get("W") is not None else b.const(0.0)
        result = b.op("noise", [vector, self.inp(node, "Scale", 1), w],
                      (min(max(detail, 0.0), 15.0), max(roughness, 0.0), lacunarity, normalize, kind[1], offset, gain,
                       distortion, dims), 3)
        return b.op("swz", [result], (0,), 1) if out == "Fac" else result

    def bump(self, node: bpy.types.Node) -> int:
        """A Bump node as Cycles': its height read at the point and beside it (Filter
        Width × the pixel footprint along the orthonormals of the geometric normal),
        the normal tilted by the height's gradient times Distance (inverted with Invert),
        mixed with the input normal by Strength."""
        b = self.b
        if self.shift is not None:
            raise Unsupported(f"bump '{node.name}' reads the height of another bump, which the stencil render does not")
        normal = self.normal_input(node)
        height = node.inputs.get("Height")
        if height is None or self.link_of(height) is None:
            return normal  # a constant height tilts nothing
        width = node.inputs.get("Filter Width")  # (Blender 4.3+; 0.1 before, as Cycles' BUMP_DX)
        fw = self.value(width, 1) if width is not None else b.const(0.1)
        heights = self.beside(lambda: self.value(height, 1), fw)
        return b.op("bump", [*heights, self.inp(node, "Strength", 1), self.inp(node, "Distance", 1), normal, fw],
                    (bool(node.invert),), 3)

    def beside(self, read: Callable[[], int], fw: int) -> list[int]:
        """What ``read`` gives at the shaded point and beside it along both axes (a Bump's
        three taps: every attribute moved by Filter Width ``fw`` × the footprint)."""
        taps = [read()]
        for axis in (1, 2):
            self.shift = (axis, fw)
            try:
                taps.append(read())
            finally:
                self.shift = None
        return taps

    def displacement_bump(self, socket: bpy.types.NodeSocket) -> int:
        """The normal a Material Output's Displacement gives as Cycles' Bump Only: the
        displacement vector at three taps, each dotted with the normal, into a Bump of
        Distance 1, Strength 1 and Filter Width 0.1 (``bump_from_displacement``). (Cycles
        takes these taps along the surface's screen differentials, this along the
        orthonormals of its normal: the same to first order, about 1 % apart on a noise
        of a few pixels.)"""
        b = self.b
        normal = b.op("normal", [], (), 3)
        fw = b.const(0.1)
        heights = self.beside(lambda: b.op("vmath", [self.value(socket, 3), normal, self.zero3, b.const(1.0)],
                                            ("DOT_PRODUCT",), 1), fw)
        return b.op("bump", [*heights, b.const(1.0), b.const(1.0), normal, fw], (False,), 3)

    def displacement(self, node: bpy.types.Node) -> int:
        """A Displacement node's vector, as Cycles' ``svm_node_displacement``: its Normal ×
        (Height − Midlevel) × Scale in World space; in Object space the normal is taken
        into the object's space (normalised there) and the vector brought back, so it
        scales with the object (``MeshData.object_linear``)."""
        b = self.b
        normal_socket = node.inputs.get("Normal")
        normal = self.in_pass_world(self.value(normal_socket, 3)) if normal_socket is not None and \
            self.link_of(normal_socket) else b.op("normal", [], (), 3)
        amount = b.arith("*", b.arith("-", self.inp(node, "Height", 1), self.inp(node, "Midlevel", 1)),
                         self.inp(node, "Scale", 1))
        if node.space == "OBJECT":  # the normal into the object's space, the vector back out
            normal = b.op("obj_dir", [normal], (), 3)
        return b.arith("*", normal, amount)

    def texture_coordinate(self, out: str) -> int:
        """A Texture Coordinate output Cycles computes from the shaded point
        (``svm_node_tex_coord``), at the real point inside a mirror (``real_pos``): Normal,
        the shading normal in object space (normalize(Lᵀ N)); Camera, the point in
        camera space; Window, its place in the frame (0 to 1, z 0); Reflection, the
        incoming direction mirrored about the normal, in world space."""
        b = self.b
        normal = self.surface_normal()
        if out == "Normal":
            return b.op("obj_normal", [normal], (), 3)
        if out == "Reflection":
            return b.op("reflect_dir", [b.op("real_dir", [normal], (), 3),
                                        b.op("real_dir", [b.op("view", [], (), 3)], (), 3)], (), 3)
        return b.op("texco_camera" if out == "Camera" else "texco_window", [], (), 3)

    def light_path(self, node: bpy.types.Node, out: str) -> int:
        """A Light Path output as the ray that sees the surface (``LIGHT_PATH_OUTPUTS``):
        a camera ray, or inside a mirror the glossy, singular reflection Cycles traces
        off a perfect mirror, one bounce per mirror level."""
        b = self.b
        what = LIGHT_PATH_OUTPUTS.get(out)
        if what is None:
            raise Unsupported(f"the {out} output of '{node.name}' is not one the stencil render reads")
        if what == "length" and self.world:
            raise Unsupported(f"'{node.name}' reads the Ray Length of a world, which the stencil render does not")
        if out == "Is Shadow Ray":
            note = (f"'{node.name}' reads Is Shadow Ray: the surface is drawn as camera and mirror rays see it "
                    "(0), and its planar shadows are cast whatever the material gives shadow rays")
            if note not in self.warnings:
                self.warnings.append(note)
        return b.const(0.0) if what == "zero" else b.op("light_path", [], (what,), 1)

    def _weighs(self, socket: bpy.types.NodeSocket | None) -> bool:
        """Whether a layer's weight is linked or not 0."""
        if socket is None:
            return False
        value = constant(socket)
        return not isinstance(value, float) or value != 0.0

    def normal_input(self, node: bpy.types.Node) -> int:
        """A node's Normal input where linked, else the surface's normal (Cycles' sd->N).
        Shading is done in the pass's world (inside a mirror, the reflection's): a normal
        made of the real world's vectors alone (a Geometry node's) is carried back there."""
        socket = node.inputs.get("Normal")
        if socket is None or not self.link_of(socket):
            return self.surface_normal()
        return self.in_pass_world(self.value(socket, 3))

    def in_pass_world(self, normal: int) -> int:
        """``normal`` carried back to the pass's world when it is made of real-world
        vectors alone (``_real_only``), else as it is."""
        return self.b.op("virtual_dir", [normal], (), 3) if self._real_only(normal) else normal

    def _real_only(self, index: int) -> bool:
        """Whether the value ``index`` is made of real-world vectors (``real_pos``,
        ``real_dir``) and of no vector of the pass's own world."""
        ops, seen, todo, real = self.b.ops, set(), [index], False
        while todo:
            i = todo.pop()
            if i in seen:
                continue
            seen.add(i)
            op = ops[i]
            if op.kind == "vtransform":  # its result is in the space it converts to
                real = real or op.params[2] == "WORLD"
            elif op.kind in ("real_pos", "real_dir"):
                real = True
            elif op.kind in _PASS_WORLD_OPS:
                return False
            else:
                todo.extend(op.args)
        return real

    def vector_rotate(self, node: bpy.types.Node) -> int:
        """Vector Rotate about its Center, as Cycles' svm_node_vector_rotate: by an Euler
        XYZ rotation (its transpose with Invert), or about an axis (X, Y, Z or the Axis
        input, normalised; the vector unchanged for an axis of no length) by the Angle
        (negated with Invert)."""
        b = self.b
        kind, invert = node.rotation_type, bool(node.invert)
        vector, centre = self.inp(node, "Vector", 3), self.inp(node, "Center", 3)
        moved = b.arith("-", vector, centre)
        one = b.const((1.0, 1.0, 1.0))
        if kind == "EULER_XYZ":  # (Mapping's rotation: Point turns, Texture the transpose)
            rotation = self.inp(node, "Rotation", 3)
            if invert:
                return b.arith("+", b.op("mapping", [moved, self.zero3, rotation, one], ("TEXTURE",), 3), centre)
            return b.op("mapping", [moved, centre, rotation, one], ("POINT",), 3)
        axis = {"X_AXIS": b.const((1.0, 0.0, 0.0)), "Y_AXIS": b.const((0.0, 1.0, 0.0)),
                "Z_AXIS": b.const((0.0, 0.0, 1.0))}.get(kind)
        if axis is None:
            if kind != "AXIS_ANGLE":
                raise Unsupported(f"the {kind.title()} rotation of '{node.name}' is not one the stencil render reads")
            axis = self.inp(node, "Axis", 3)
        angle = self.inp(node, "Angle", 1)
        if invert:
            angle = b.arith("-", b.const(0.0), angle)
        return b.arith("+", b.op("axis_rotate", [moved, axis, angle], (), 3), centre)

    def map_range(self, node: bpy.types.Node) -> int:
        """Map Range of a float or a vector (Linear, Stepped, Smooth Step, Smoother Step;
        Clamp), as Cycles' svm_node_map_range and svm_node_vector_map_range."""
        b = self.b
        kind = node.interpolation_type
        if node.data_type not in ("FLOAT", "FLOAT_VECTOR") or kind not in (
                "LINEAR", "STEPPED", "SMOOTHSTEP", "SMOOTHERSTEP"):
            raise Unsupported(f"map range '{node.name}' ({node.data_type.title()}, {kind.title()}) is not one the "
                              "stencil render reads")
        if node.data_type == "FLOAT":
            names, size = ("Value", "From Min", "From Max", "To Min", "To Max", "Steps"), 1
        else:
            names, size = ("Vector", "From_Min_FLOAT3", "From_Max_FLOAT3", "To_Min_FLOAT3", "To_Max_FLOAT3",
                           "Steps_FLOAT3"), 3
        args = [self.by_identifier(node, n, size) for n in names]
        return b.op("map_range", [*args, b.const(1.0 if node.clamp else 0.0)], (kind,), size)

    def vector_displacement(self, node: bpy.types.Node) -> int:
        """A Vector Displacement node's vector, as Cycles' ``svm_node_vector_displacement``:
        (Vector − Midlevel) × Scale, in World space as it is (inside a mirror, carried into
        the reflection's world: ``virtual_vec``), in Object space through the
        object's linear map L (it scales with the object); in Tangent space along the
        render UV map's object-space tangent T, the normal in the object's space N and
        the bitangent normalize(N × T) × sign, then through L."""
        b = self.b
        if node.space not in ("WORLD", "OBJECT", "TANGENT"):
            raise Unsupported(f"the {node.space.title()} space of vector displacement '{node.name}' is not one the "
                              "stencil render reads")
        midlevel = self.inp(node, "Midlevel", 1)
        vector = b.arith("*", b.arith("-", self.inp(node, "Vector", 3), midlevel), self.inp(node, "Scale", 1))
        if node.space == "TANGENT":
            return b.op("vdisp_tangent", [vector, self.attribute("otangent:"), b.op("normal", [], (), 3)], (), 3)
        if node.space == "OBJECT":
            return b.op("obj_vec", [vector], (), 3)
        return b.op("virtual_vec", [vector], (), 3)  # a real-world vector, in the pass's world

    def mix(self, node: bpy.types.Node) -> int:
        b = self.b
        data = node.data_type
        if data not in ("FLOAT", "VECTOR", "RGBA"):
            raise Unsupported(f"the {data.title()} mix of '{node.name}' is not one the stencil render reads")
        size = 1 if data == "FLOAT" else 3
        suffix = {"FLOAT": "Float", "VECTOR": "Vector", "RGBA": "Color"}[data]
        if data == "VECTOR" and node.factor_mode == "NON_UNIFORM":
            t = self.by_identifier(node, "Factor_Vector", 3)
        else:
            t = self.by_identifier(node, "Factor_Float", 1)
        if node.clamp_factor:
            t = b.op("clamp", [t, b.const(0.0), b.const(1.0)], size=b.size(t))
        blend = node.blend_type if data == "RGBA" else "MIX"
        if blend not in MIX_BLENDS:
            raise Unsupported(f"the {blend.title()} blend of '{node.name}' is not one the stencil render reads")
        x, y = self.by_identifier(node, f"A_{suffix}", size), self.by_identifier(node, f"B_{suffix}", size)
        return b.op("mix", [t, x, y], (blend, data == "RGBA" and bool(node.clamp_result)), size)

    def curves(self, node: bpy.types.Node) -> int:
        """RGB, Vector and Float Curves as Cycles' svm_node_curves / svm_node_curve: each
        channel looked up in a 256-entry table of its curve (after the combined curve for
        RGB) over the curves' x range, extrapolated or not as the mapping says, mixed with
        the input by Factor."""
        b = self.b
        mapping = node.mapping
        curves = list(mapping.curves)
        xs = [p.location[0] for c in curves for p in c.points]
        lo, hi = (min(xs), max(xs)) if xs else (0.0, 1.0)
        span = hi - lo if hi > lo else 1.0
        key = (node.type, mapping.extend, tuple(tuple((tuple(p.location), p.handle_type) for p in c.points)
                                                for c in curves),
               tuple(mapping.black_level), tuple(mapping.white_level))
        texture = _CURVES.get(key)
        if texture is None:
            mapping.initialize()
            rows = np.ones((LUT_SIZE, 4), dtype=np.float32)
            combined = curves[3] if node.type == "CURVE_RGB" and len(curves) > 3 else None
            for i in range(LUT_SIZE):
                t = lo + i / (LUT_SIZE - 1) * span
                c = mapping.evaluate(combined, t) if combined is not None else t
                for ch in range(3):  # (a Float Curve's one curve in every channel)
                    rows[i, ch] = mapping.evaluate(curves[min(ch, len(curves) - 1)], c)
            if len(_CURVES) > 256:
                _CURVES.clear()
            texture = _CURVES[key] = _table(rows)
        table = b.texture(texture)
        extend = mapping.extend == "EXTRAPOLATED"
        fac = self.inp(node, next((s.identifier for s in node.inputs if s.identifier in ("Fac", "Factor")), "Fac"), 1)
        if node.type == "CURVE_FLOAT":
            value = self.inp(node, "Value", 1)
            looked = b.op("swz", [b.op("lut", [value], (table, True, extend, lo, span, "ramp"), 4)], (0,), 1)
            return b.arith("+", value, b.arith("*", fac, b.arith("-", looked, value)))
        vector = self.inp(node, "Color" if node.type == "CURVE_RGB" else "Vector", 3)
        looked = b.op("lut", [vector], (table, True, extend, lo, span, "rgb"), 3)
        return b.op("mix", [fac, vector, looked], ("MIX", False), 3)

    # -- closures ----------------------------------------------------------------------
    def closure(self, node: bpy.types.Node, depth: int = 0) -> _Closure:
        b = self.b
        if depth > 32:
            raise Unsupported("shaders nest too deep")
        kind = node.type
        one, zero = b.const(1.0), b.const(0.0)
        normal = node.inputs.get("Normal")
        if normal is not None and self.link_of(normal) is not None and self.normal < 0:
            self.normal = self.in_pass_world(self.value(normal, 3))  # the shading normal (one for the material)
        if kind in ("BSDF_PRINCIPLED", "BSDF_DIFFUSE"):
            colour = node.inputs.get("Base Color") or node.inputs.get("Color")
            base = self.value(colour, 3)
            roughness = self.value(node.inputs.get("Roughness"), 1)
            if kind == "BSDF_DIFFUSE":
                return _Closure(base, self.zero3, roughness, self.zero3, one)
            metallic = self.value(node.inputs.get("Metallic"), 1)
            # Layers the stencil render does not draw: named, once per node, when they weigh.
            layers = [name for name in ("Coat", "Sheen", "Subsurface", "Transmission", "Thin Film")
                      if self._weighs(node.inputs.get(f"{name} Weight" if name != "Thin Film" else "Thin Film Thickness"))]
            if layers:
                many = len(layers) > 1
                self.warnings.append(f"the {', '.join(layers)} layer{'s' if many else ''} of '{node.name}' "
                                     f"{'are' if many else 'is'} not drawn (the stencil render draws its base, "
                                     "specular and emission)")
            level_socket = node.inputs.get("Specular IOR Level") or node.inputs.get("Specular")
            level = constant(level_socket)
            ior = constant(node.inputs.get("IOR"))
            if level_socket is not None and not isinstance(level, float):
                self.warnings.append(f"a Specular IOR Level fed by nodes ('{node.name}') is drawn at 0.5")
            # The dielectric layer's F0, as Cycles: from the IOR, scaled by 2 × the level.
            ior_value = float(ior) if isinstance(ior, float) else 1.5
            f0 = ((ior_value - 1.0) / (ior_value + 1.0)) ** 2 * 2.0 * (float(level) if isinstance(level, float)
                                                                       else 0.5)
            self.layer_f0 = max(self.layer_f0, f0)
            tint = node.inputs.get("Specular Tint")
            tint_value = self.value(tint, 3) if tint is not None and tint.type == "RGBA" else b.const((1.0, 1.0, 1.0))
            dielectric = b.arith("-", one, metallic)
            albedo = b.arith("*", base, dielectric)
            # The highlight's F0: the layer's (× tint) on the dielectric share, the base
            # colour on the metallic share.
            specular = b.arith("+", b.arith("*", b.arith("*", tint_value, b.const(f0)), dielectric),
                               b.arith("*", base, metallic))
            self.layer_ior = _ior_of(f0)
            glow = self.value(node.inputs.get("Emission Color") or node.inputs.get("Emission"), 3)
            strength = node.inputs.get("Emission Strength")
            emission = b.arith("*", glow, self.value(strength, 1)) if strength is not None else glow
            closure = _Closure(albedo, specular, roughness, emission, one, b.arith("*", tint_value, dielectric),
                               b.arith("*", base, metallic))
            alpha = self.value(node.inputs.get("Alpha"), 1)
            if b.constant_of(alpha) is None or float(b.constant_of(alpha)[0]) < 1.0:  # type: ignore[index]
                closure = self.scaled(closure, alpha)  # the Alpha: a Transparent share
            return closure
        if kind == "EMISSION":
            glow = b.arith("*", self.inp(node, "Color", 3), self.inp(node, "Strength", 1))
            return _Closure(self.zero3, self.zero3, b.const(0.5), glow, one)
        if kind in ("BSDF_GLOSSY", "BSDF_ANISOTROPIC"):
            colour = self.inp(node, "Color", 3)
            return _Closure(self.zero3, colour, self.value(node.inputs.get("Roughness"), 1), self.zero3, one,
                            self.zero3, colour)
        if kind == "BSDF_TRANSPARENT":
            return _Closure(self.zero3, self.zero3, b.const(0.5), self.zero3, zero)
        if kind in ("MIX_SHADER", "ADD_SHADER"):
            shaders = [s for s in node.inputs if s.type == "SHADER"]
            parts = []
            for socket in shaders[:2]:
                link = self.link_of(socket)
                if link is not None:
                    parts.append(self.closure_of(link, depth + 1))
                else:  # an empty shader socket: nothing (transparent)
                    parts.append(_Closure(self.zero3, self.zero3, b.const(0.5), self.zero3, zero))
            if kind == "ADD_SHADER":
                return self.plus(parts[0], parts[1])
            f = b.op("clamp", [self.value(node.inputs[0], 1), zero, one], size=1)
            return self.plus(self.scaled(parts[0], b.arith("-", one, f)), self.scaled(parts[1], f))
        if kind == "REROUTE":
            link = self.link_of(node.inputs[0])
            if link is None:
                raise Unsupported(f"reroute '{node.name}' leads to no shader")
            return self.closure_of(link, depth + 1)
        raise Unsupported(f"node '{node.name}' ({node.bl_label}) is not one the stencil render reads")

    def closure_of(self, link: bpy.types.NodeLink, depth: int) -> _Closure:
        node = link.from_node
        if node.type == "GROUP":
            raise Unsupported(f"group node '{node.name}' outputs a shader, which the stencil render does not read")
        return self.closure(node, depth)

    def scaled(self, c: _Closure, k: int) -> _Closure:
        b = self.b
        return _Closure(b.arith("*", c.albedo, k), b.arith("*", c.specular, k), c.roughness,
                        b.arith("*", c.emission, k), b.arith("*", c.opacity, k),
                        b.arith("*", self.part(c.dielectric), k), b.arith("*", self.part(c.metal), k))

    def part(self, index: int) -> int:
        return self.zero3 if index < 0 else index

    def plus(self, x: _Closure, y: _Closure) -> _Closure:
        b = self.b
        weight = b.arith("+", x.opacity, y.opacity)
        # The highlight's roughness: each part's, weighted by its highlight.
        wx, wy = b.vector_as_float(x.specular), b.vector_as_float(y.specular)
        shine = b.arith("+", wx, wy)
        roughness = b.arith("/", b.arith("+", b.arith("*", x.roughness, wx), b.arith("*", y.roughness, wy)), shine)
        zero_weight = b.constant_of(shine)
        if zero_weight is not None and float(zero_weight[0]) == 0.0:
            roughness = b.const(0.5)
        return _Closure(b.arith("+", x.albedo, y.albedo), b.arith("+", x.specular, y.specular), roughness,
                        b.arith("+", x.emission, y.emission),
                        b.op("math", [weight, b.const(1.0), b.const(0.0)], ("MINIMUM", False), 1),
                        b.arith("+", self.part(x.dielectric), self.part(y.dielectric)),
                        b.arith("+", self.part(x.metal), self.part(y.metal)))


def world_color(world: bpy.types.World, warn: Callable[[str], None]
                ) -> tuple[float, float, float] | Material | None:
    """The World's Background colour × strength when its Surface is a Background node:
    a colour when its inputs fold to constants through the node set (an RGB node, a Mix,
    a Hue/Saturation, a node group...), else the sky's material (its emission a graph
    of the camera ray's direction: a Gradient, an Environment Texture...); None for
    another shader or a node the reader cannot draw (one warning)."""
    tree = getattr(world, "node_tree", None)
    uses_nodes = bpy.app.version >= (5, 0, 0) or world.use_nodes
    if tree is None or not uses_nodes:
        return None
    output = next((n for n in tree.nodes if n.type == "OUTPUT_WORLD" and n.is_active_output), None)
    surface = output.inputs.get("Surface") if output is not None else None
    link = surface.links[0] if surface is not None and surface.is_linked else None
    node = link.from_node if link is not None else None
    if node is None or node.type != "BACKGROUND":
        return None
    reader = _Reader(world=True)
    try:
        colour = reader.b.arith("*", reader.inp(node, "Color", 3), reader.inp(node, "Strength", 1))
    except Unsupported as exc:
        warn(f"World '{world.name}': {exc}")
        return None
    for line in reader.warnings:
        warn(f"World '{world.name}': {line}")
    value = reader.b.constant_of(colour)
    if value is None:
        b = reader.b
        zero = b.const((0.0, 0.0, 0.0))
        return Material((0.0, 0.0, 0.0, 1.0), 0.0, 1.0, None, False, (0.0, 0.0, 0.0),
                        b.graph(zero, b.const(1.0), colour, zero))
    rgb = np.asarray(value, dtype=np.float64).reshape(-1)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]))


def _ior_of(f0: float) -> float:
    """The IOR whose head-on Fresnel reflectance is ``f0`` (Cycles' ior_from_F0)."""
    root = float(np.sqrt(min(max(f0, 0.0), 0.999)))
    return (1.0 + root) / (1.0 - root)


def _displacement_socket(tree: bpy.types.NodeTree) -> bpy.types.NodeSocket | None:
    """The active Material Output's Displacement input, when something feeds it."""
    output = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    socket = output.inputs.get("Displacement") if output is not None else None
    if socket is None or not socket.is_linked or getattr(socket.links[0], "is_muted", False):
        return None
    return socket


def _surface_node(tree: bpy.types.NodeTree) -> bpy.types.Node | None:
    """The shader feeding the active Material Output's Surface (or the first Principled
    BSDF of a tree without one)."""
    output = next((n for n in tree.nodes if n.type == "OUTPUT_MATERIAL" and n.is_active_output), None)
    if output is not None:
        surface = output.inputs.get("Surface")
        if surface is not None and surface.is_linked:
            return surface.links[0].from_node
        return None
    return next((n for n in tree.nodes if n.type == "BSDF_PRINCIPLED"), None)


_MEMO: dict[tuple[int, float | None, bool], tuple[tuple[Material, ...], list[str]]] = {}
_FRAME = [False]  # a frame's extraction is under way: materials are read once in it
# Graph operations whose vectors are in the pass's world (inside a mirror, the reflection's).
# (Attributes are not: a tangent is read only by a Normal Map, listed.)
_PASS_WORLD_OPS = frozenset({"normal", "view", "position", "bump", "normal_map", "vdisp_tangent", "obj_dir",
                             "obj_vec", "virtual_dir", "virtual_vec"})
# The frame's View Layer attribute lookup (``one_frame``): a name's RGBA, or None.
_LAYER_ATTRIBUTE: list[Callable[[str], tuple[float, float, float, float] | None] | None] = [None]


def bump_shadowing_of(mat: bpy.types.Material) -> str:
    """``Material.bump_shadowing``: as the material's Bump Map Correction says (Cycles'
    softening of a moved normal as Blender 4.5 and later have it; 4.2's differs)."""
    return "GGX" if getattr(getattr(mat, "cycles", None), "use_bump_map_correction", True) else "GGX_OFF"


@contextmanager
def one_frame(view_layer_attribute: Callable[[str], tuple[float, float, float, float] | None] | None = None
              ) -> Iterator[None]:
    """While a frame is read, each material is read once (a material's pointer says
    nothing once the frame is over: a new material may reuse it). ``view_layer_attribute``:
    the frame's lookup of an Attribute node of type View Layer (its RGBA, None when not
    found), whose values the graphs fold in, as Cycles does."""
    _MEMO.clear()
    _FRAME[0] = True
    _LAYER_ATTRIBUTE[0] = view_layer_attribute
    try:
        yield
    finally:
        _FRAME[0] = False
        _LAYER_ATTRIBUTE[0] = None
        _MEMO.clear()


def read_material(mat: bpy.types.Material | None, alpha: float | None = None,
                  warn: Callable[[str], None] | None = None) -> Material:
    """What the stencil render draws of a Blender material (module docstring): a
    constant material when nothing varies per pixel, else one with a ``graph``.
    ``alpha`` overrides the opacity (a mirror's); ``warn`` gets each warning line
    (without the material's name). Read once per frame (``one_frame``)."""
    return _memoised(mat, alpha, False, warn)[0]


def read_mirror(mat: bpy.types.Material | None, warn: Callable[[str], None] | None = None
                ) -> tuple[Material, Material]:
    """A mirror shaded from its material (``MirrorSpec.tint``), as a perfect mirror
    (roughness 0): its surface, whose alpha is 1 − the mean Fresnel reflectance, and
    the tint, whose colour is the reflectance (Schlick's, from the highlight's F0: the
    IOR's on a dielectric, the base colour on a metal) that multiplies the reflection."""
    return _memoised(mat, None, True, warn)  # type: ignore[return-value]


def _memoised(mat: bpy.types.Material | None, alpha: float | None, mirror: bool,
              warn: Callable[[str], None] | None) -> tuple[Material, ...]:
    key = (mat.as_pointer() if mat is not None else 0, alpha, mirror)
    known = _MEMO.get(key) if _FRAME[0] else None
    if known is None:
        lines: list[str] = []
        known = (_read(mat, alpha, lines.append, mirror), lines)
        if _FRAME[0]:
            _MEMO[key] = known
    for line in known[1]:
        if warn is not None:
            warn(line)
    return known[0]


# The reflectance of a mirror whose material cannot be read: the book's 0.7 of the reflection.
_FALLBACK_TINT = Material((0.0, 0.0, 0.0, 1.0), 0.0, 1.0, None, False, (0.7, 0.7, 0.7))


def _read(mat: bpy.types.Material | None, alpha: float | None, warn: Callable[[str], None],
          mirror: bool = False) -> tuple[Material, ...]:
    material = _read_one(mat, alpha, warn, mirror)
    return material if isinstance(material, tuple) else (material,)


def _read_one(mat: bpy.types.Material | None, alpha: float | None, warn: Callable[[str], None],
              mirror: bool = False) -> Material | tuple[Material, Material]:
    if mat is None:
        plain = Material((0.8, 0.8, 0.8, 1.0 if alpha is None else alpha), cull_backfaces=False)
        return (replace(plain, base_color=(0.8, 0.8, 0.8, 0.3)), _FALLBACK_TINT) if mirror else plain
    cull = bool(getattr(mat, "use_backface_culling", False))
    display_roughness = float(getattr(mat, "roughness", 0.5))
    display = Material((*(float(c) for c in mat.diffuse_color[:3]),
                        float(mat.diffuse_color[3]) if alpha is None else alpha),  # type: ignore[arg-type]
                       0.5 * (1.0 - display_roughness), shininess(display_roughness), None, cull)
    # Blender 5.0 always uses nodes (and deprecates Material.use_nodes).
    uses_nodes = bpy.app.version >= (5, 0, 0) or mat.use_nodes
    tree = mat.node_tree if uses_nodes else None
    node = _surface_node(tree) if tree else None
    fallback = (replace(display, base_color=(*display.base_color[:3], 0.3)), _FALLBACK_TINT) if mirror else display
    if node is None:
        return fallback
    if node.type == "HOLDOUT" and not mirror:
        return Material((0.0, 0.0, 0.0, 1.0), 0.0, cull_backfaces=cull, holdout=True)
    reader = _Reader()
    reader.pass_index = float(mat.pass_index)
    try:
        displacement = _displacement_socket(tree) if tree is not None else None
        method = getattr(mat, "displacement_method", None) or getattr(getattr(mat, "cycles", None),
                                                                     "displacement_method", "BUMP")
        if displacement is not None and method in ("BUMP", "BOTH"):
            if method == "BOTH":
                warn(f"material '{mat.name}' displaces its geometry too (Displacement and Bump): the stencil "
                     "render draws its bump only")
            reader.base_normal = reader.displacement_bump(displacement)
        elif displacement is not None:
            warn(f"material '{mat.name}' displaces its geometry (Displacement Only), which the stencil render "
                 "does not: drawn undisplaced")
        closure = reader.closure(node)
        if reader.normal < 0 and reader.base_normal >= 0:
            reader.normal = reader.base_normal
    except Unsupported as exc:
        warn(str(exc))
        return fallback
    for line in reader.warnings:
        warn(line)
    b = reader.b
    opacity = closure.opacity
    # The render blends the surface over what is behind with its alpha: colour, emission
    # and highlight are divided by it so that alpha × (them) is the closure's.
    diffuse = b.arith("/", closure.albedo, opacity)
    emission = b.arith("/", closure.emission, opacity)
    rough = b.constant_of(closure.roughness)
    roughness = float(rough[0]) if rough is not None else 0.5  # else per pixel, in the graph
    # The highlight: a GGX lobe whose F0 is the closure's highlight colour (module
    # docstring); the diffuse keeps what the Principled's layer does not reflect.
    specular = b.arith("/", closure.specular, opacity)
    if mirror:
        normal = reader.normal if reader.normal >= 0 else b.op("normal", [], (), 3)
        dielectric = b.arith("/", reader.part(closure.dielectric), opacity)
        metal = b.arith("/", reader.part(closure.metal), opacity)
        reflectance = b.op("fresnel", [dielectric, metal, normal, b.op("view", [], (), 3)], (reader.layer_ior,), 3)
        surface_alpha = b.arith("-", b.const(1.0), b.vector_as_float(reflectance))
        surface = b.graph(diffuse, surface_alpha, emission, specular, -1, reader.normal)
        zero = b.const((0.0, 0.0, 0.0))
        tint = b.graph(zero, b.const(1.0), reflectance, zero, -1, reader.normal)
        return (Material(display.base_color, reader.layer_f0, shininess(0.0), None, False, (0.0, 0.0, 0.0), surface,
                         "GGX", 0.0),
                Material((0.0, 0.0, 0.0, 1.0), 0.0, 1.0, None, False, (0.0, 0.0, 0.0), tint))
    if alpha is not None:
        opacity = b.const(alpha)
    values = [b.constant_of(i) for i in (diffuse, opacity, emission, specular)]
    if all(v is not None for v in values) and reader.normal < 0:
        d, a, e, s = (np.asarray(v, dtype=np.float64).reshape(-1) for v in values)
        if s[0] == s[1] == s[2] and s[0] == reader.layer_f0:
            return Material((float(d[0]), float(d[1]), float(d[2]), float(a[0])), float(s[0]),
                            shininess(roughness), None, cull, (float(e[0]), float(e[1]), float(e[2])), None,
                            "GGX", roughness)
    graph = b.graph(diffuse, opacity, emission, specular, closure.roughness if rough is None else -1, reader.normal)
    return Material(display.base_color, reader.layer_f0, shininess(roughness), None, cull, (0.0, 0.0, 0.0), graph,
                    "GGX", roughness, bump_shadowing_of(mat))
