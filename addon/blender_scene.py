"""From Blender data to the core's pure data: lights, planes, meshes, camera, scene.

Every function reads; none changes a Blender ID. Matrices are copied into numpy at
once, no Python reference to an ID is kept.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from . import material_reader, runtime
from .core.errors import StencilPassesError
from .core.material_graph import MAX_OBJECT_ATTRIBUTES, hash_uints
from .core.matrices import NonPlanarError, fit_plane, reflection_matrix
from .core.passes import MirrorSpec, ReceiverSpec, d3d_from_gl_projection
from .core.primitives import uv_sphere
from .core.shading import Camera, IndexedMesh, Light, Material, MeshData, SceneData, is_closed
from .material_reader import read_material

FloatArray = npt.NDArray[np.float64]

__all__ = [
    "ExtractedScene",
    "SceneError",
    "camera_data",
    "extract_scene",
    "light_data",
    "light_vector",
    "mesh_world_plane",
    "world_triangles",
]


class SceneError(StencilPassesError, ValueError):
    """Bad input in the scene, with a message that names the object and the fix."""


# Object types whose evaluated geometry is a mesh (text and filled curves too).
MESH_LIKE = frozenset({"MESH", "CURVE", "FONT", "SURFACE", "META"})


def _matrix(m: object) -> FloatArray:
    return np.array(m, dtype=np.float64)


def light_vector(obj: bpy.types.Object, matrix: FloatArray | None = None) -> FloatArray:
    """The light as the 4-vector of ``shadow_matrix``: SUN → (unit direction toward the
    light, 0) (a sun shines along its local −Z); POINT, SPOT, AREA → (position, 1).
    ``matrix``: another world matrix than the object's (an instance's)."""
    if obj.type != "LIGHT":
        raise SceneError(f"'{obj.name}' is not a light (it is a {obj.type.lower()} object)")
    m = _matrix(obj.matrix_world) if matrix is None else np.asarray(matrix, dtype=np.float64)
    if obj.data.type == "SUN":
        toward = m[:3, :3] @ np.array([0.0, 0.0, 1.0])
        length = float(np.linalg.norm(toward))
        if length < 1e-12:
            raise SceneError(f"Sun '{obj.name}' has a zero scale: it points nowhere")
        return np.array([*(toward / length), 0.0])
    return np.array([*m[:3, 3], 1.0])


def light_intensity(light: bpy.types.Light) -> float:
    """``shading.Light.intensity`` of a Blender light, in Blender's units (checked against
    Cycles' direct light): SUN strength E (W/m²) → E/π; POINT and SPOT power P (W) →
    P/(4π²); AREA power P → P/π² (with the cosine lobe of ``shading.shade``)."""
    energy = float(light.energy)
    if light.type == "SUN":
        return energy / math.pi
    if light.type == "AREA":
        return energy / math.pi**2
    return energy / (4 * math.pi**2)


def light_data(obj: bpy.types.Object, matrix: FloatArray | None = None) -> Light:
    """A Blender light as a shading ``Light`` (units: ``light_intensity``); ``matrix``:
    an instance's world matrix instead of the object's."""
    light = obj.data
    m = _matrix(obj.matrix_world) if matrix is None else np.asarray(matrix, dtype=np.float64)
    vector = light_vector(obj, m)
    shines = m[:3, :3] @ np.array([0.0, 0.0, -1.0])
    norm = float(np.linalg.norm(shines)) or 1.0
    kind = light.type if light.type in ("SUN", "SPOT", "AREA") else "POINT"
    return Light(
        name=obj.name,
        kind=kind,
        vector=tuple(float(v) for v in vector),  # type: ignore[arg-type]
        color=tuple(float(c) for c in light.color),  # type: ignore[arg-type]
        intensity=light_intensity(light),
        direction=tuple(float(v) for v in shines / norm),  # type: ignore[arg-type]
        spot_size=float(getattr(light, "spot_size", math.pi / 4)),
        spot_blend=float(getattr(light, "spot_blend", 0.15)),
        # A light of energy 0 lights nothing, so nothing is in its shadow (as Cycles,
        # and as the shadow rigs' drivers have it).
        casts_shadow=bool(getattr(light, "use_shadow", True)) and float(light.energy) > 0.0,
    )


@dataclass(eq=False)
class WorldMesh:
    """An evaluated mesh in world space: shared corners (``indexed``), the material slot
    of each triangle, and whether it is closed; its triangles and corner normals
    (T, 3, 3) are made from ``indexed`` when first asked for."""

    indexed: IndexedMesh | None
    material_index: npt.NDArray[np.int32]
    closed: bool = False

    @cached_property
    def triangles(self) -> FloatArray:
        ix = self.indexed
        return np.asarray(ix.vertices[ix.indices]) if ix is not None else np.zeros((0, 3, 3))

    @cached_property
    def normals(self) -> FloatArray:
        ix = self.indexed
        return np.asarray(ix.normals[ix.indices]) if ix is not None else np.zeros((0, 3, 3))

    @property
    def triangle_count(self) -> int:
        return int(self.indexed.indices.shape[0]) if self.indexed is not None else 0


def _int_attribute(mesh: bpy.types.Mesh, name: str, size: int) -> npt.NDArray[np.int32] | None:
    """An integer attribute read through the fast attribute API (None when absent)."""
    attr = mesh.attributes.get(name)
    if attr is None or attr.data_type != "INT" or len(attr.data) != size:
        return None
    out = np.empty(size, dtype=np.int32)
    attr.data.foreach_get("value", out)
    return out


def _shared_corners(
    loop_vert: npt.NDArray[np.int32], corner: FloatArray, n_vert: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """One slot per vertex whose corners all have the same normal (smooth), one per
    corner elsewhere (sharp edges, flat faces). Returns the slot of every corner and a
    representative corner of every slot."""
    n_loop = loop_vert.shape[0]
    first = np.zeros(n_vert, dtype=np.int64)
    first[loop_vert[::-1]] = np.arange(n_loop - 1, -1, -1)  # first corner of each vertex
    same = np.all(corner == corner[first[loop_vert]], axis=1)
    if same.all():  # smooth everywhere: one slot per vertex (no sort needed)
        used = np.zeros(n_vert, dtype=bool)
        used[loop_vert] = True
        slot_of_vertex = np.cumsum(used) - 1
        return slot_of_vertex[loop_vert].astype(np.int64), first[np.nonzero(used)[0]]
    split = np.zeros(n_vert, dtype=bool)
    split[loop_vert[~same]] = True
    # At a split vertex, one slot per distinct (vertex, normal, UV) among its corners.
    at_split = np.nonzero(split[loop_vert])[0]
    rows = np.concatenate([loop_vert[at_split, None].astype(np.float64), corner[at_split]], axis=1)
    _, distinct = np.unique(rows, axis=0, return_inverse=True)
    key = loop_vert.astype(np.int64)
    key[at_split] = n_vert + distinct.ravel()
    _, slot = np.unique(key, return_inverse=True)
    rep = np.empty(int(slot.max()) + 1 if n_loop else 0, dtype=np.int64)
    rep[slot] = np.arange(n_loop)
    return slot, rep


def _split_quads(mesh: bpy.types.Mesh, positions: npt.NDArray[np.float32], corner_vert: npt.NDArray[np.int32]
                 ) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]] | None:
    """Triangles (corner indices, face of each) of a mesh of triangles and quads, as
    Blender splits them: a quad 0 1 2 3 into (0 1 2) (0 2 3), or (0 1 3) (1 2 3) when the
    0-2 diagonal folds it (``is_quad_flip_v3_first_third_fast``); None with a larger face
    (Blender's own triangulation is read then). Reading ``loop_triangles`` costs ~20 ms
    per 100k triangles; this, a few. Only where the fold test sits on a rounding tie
    (a quad degenerate along a diagonal) could the split differ from Blender's."""
    n_poly = len(mesh.polygons)
    sizes = np.empty(n_poly, dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    if int(sizes.max()) > 4:
        return None
    starts = np.empty(n_poly, dtype=np.int32)
    mesh.polygons.foreach_get("loop_start", starts)
    tris = sizes == 3
    quads = np.nonzero(~tris)[0]
    q = starts[quads][:, None] + np.arange(4, dtype=np.int32)
    v1, v2, v3, v4 = (positions[corner_vert[q[:, i]]] for i in range(4))
    d13 = v3 - v1
    folded = np.einsum("ij,ij->i", np.cross(v2 - v1, d13), np.cross(v4 - v1, d13)) > 0.0
    a = np.where(folded[:, None], q[:, [0, 1, 3]], q[:, [0, 1, 2]])
    b = np.where(folded[:, None], q[:, [1, 2, 3]], q[:, [0, 2, 3]])
    count = np.where(tris, 1, 2)
    first = np.cumsum(count) - count  # a face's first triangle, faces in order
    tri_loop = np.empty((int(count.sum()), 3), dtype=np.int32)
    t = np.nonzero(tris)[0]
    tri_loop[first[t]] = starts[t][:, None] + np.arange(3, dtype=np.int32)
    tri_loop[first[quads]] = a
    tri_loop[first[quads] + 1] = b
    return tri_loop.ravel(), np.repeat(np.arange(n_poly, dtype=np.int32), count)


def _loop_triangles(mesh: bpy.types.Mesh) -> tuple[npt.NDArray[np.int32], npt.NDArray[np.int32]]:
    """Blender's own triangulation: triangles' corner indices and the face of each."""
    mesh.calc_loop_triangles()
    n_tri = len(mesh.loop_triangles)
    tri_loop = np.empty(n_tri * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("loops", tri_loop)
    tri_poly = np.empty(n_tri, dtype=np.int32)
    mesh.loop_triangle_polygons.foreach_get("value", tri_poly)
    return tri_loop, tri_poly


def world_triangles(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph,
                    matrix: FloatArray | None = None) -> WorldMesh:
    """The evaluated mesh of ``obj`` (all modifiers applied) as world-space triangles;
    ``matrix``: another world matrix than the object's (an instance's)."""
    return _evaluated_triangles(obj.evaluated_get(depsgraph), matrix)


def _corner_attribute(mesh: bpy.types.Mesh, name: str, loop_vert: npt.NDArray[np.int32], n_loop: int
                      ) -> FloatArray | None:
    """A material graph's per-corner attribute (L, 4) from the mesh (``core.material_graph``
    names: ``uv:<map>``, ``color:<name>`` ('' the render colour attribute), ``attr:<name>``
    any attribute or UV map); None when the mesh has no such attribute."""
    kind, _, key = name.partition(":")
    if kind == "uv":
        layer = mesh.uv_layers.get(key) if key else next((u for u in mesh.uv_layers if u.active_render), None)
        if layer is None:
            return None
        key, kind = layer.name, "attr"
    if kind == "color":
        colors = mesh.color_attributes
        if not key:
            index = int(getattr(colors, "render_color_index", -1))
            attr = colors[index] if 0 <= index < len(colors) else (colors[0] if len(colors) else None)
        else:
            attr = colors.get(key)
    else:
        attr = mesh.attributes.get(key)
    if attr is None:
        return None
    widths = {"FLOAT": 1, "INT": 1, "BOOLEAN": 1, "INT8": 1, "FLOAT2": 2, "INT32_2D": 2, "FLOAT_VECTOR": 3,
              "FLOAT_COLOR": 4, "BYTE_COLOR": 4}
    width = widths.get(attr.data_type)
    if width is None or attr.domain not in ("POINT", "CORNER", "FACE"):
        return None
    field_name = {1: "value", 2: "vector", 3: "vector", 4: "color"}[width]
    n = len(attr.data)
    raw = np.empty(n * width, dtype=np.bool_ if attr.data_type == "BOOLEAN" else
                   np.int32 if attr.data_type in ("INT", "INT8", "INT32_2D") else np.float32)
    attr.data.foreach_get(field_name, raw)
    values = raw.astype(np.float64).reshape(n, width)
    out = np.zeros((n, 4))
    out[:, 3] = 1.0
    if width == 1:
        out[:, :3] = values
    else:
        out[:, :width] = values
    if attr.domain == "POINT":
        return out[loop_vert]
    if attr.domain == "FACE":
        sizes = np.empty(len(mesh.polygons), dtype=np.int32)
        mesh.polygons.foreach_get("loop_total", sizes)
        return out[np.repeat(np.arange(len(sizes)), sizes)]
    return out if out.shape[0] == n_loop else None


def _tangents(mesh: bpy.types.Mesh, uv_map: str, n_loop: int) -> FloatArray | None:
    """Corner tangents and bitangent signs (L, 4) of a UV map (the render one for ''),
    MikkTSpace as Blender computes them; None without the map or for faces of more
    than 4 corners (Blender computes tangents for triangles and quads only)."""
    layer = mesh.uv_layers.get(uv_map) if uv_map else next((u for u in mesh.uv_layers if u.active_render), None)
    if layer is None:
        return None
    try:
        mesh.calc_tangents(uvmap=layer.name)
    except RuntimeError:
        return None
    out = np.empty((n_loop, 4))
    tangent = np.empty(n_loop * 3, dtype=np.float32)
    sign = np.empty(n_loop, dtype=np.float32)
    mesh.loops.foreach_get("tangent", tangent)
    mesh.loops.foreach_get("bitangent_sign", sign)
    out[:, :3] = tangent.reshape(-1, 3)
    out[:, 3] = sign
    return out


def _turned(tangents: FloatArray, lin: FloatArray) -> FloatArray:
    """Tangents and signs (N, 4) carried by the linear map ``lin`` (a mirroring map flips
    the sign, as it flips the frame)."""
    out = np.array(tangents, dtype=np.float64)
    t = out[:, :3] @ lin.T
    out[:, :3] = t / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
    if np.linalg.det(lin) < 0:
        out[:, 3] = -out[:, 3]
    return out


def _evaluated_triangles(evaluated: bpy.types.Object, matrix: FloatArray | None = None,
                         shading: bool = True, names: tuple[str, ...] = (),
                         object_space: FloatArray | None = None,
                         texspace: tuple[FloatArray, FloatArray] | None = None) -> WorldMesh:
    """``world_triangles`` of an already evaluated object (e.g. a depsgraph instance).
    ``shading`` False skips normals and UVs (left zero): a mesh only ever drawn in one
    flat colour (a rig's shadow) reads faster and shares every corner of a vertex.
    ``names``: the material graphs' attributes to read as ``IndexedMesh.extras``; the
    object and generated coordinates are the mesh's own positions (carried by
    ``object_space`` when they are another object's: a rig's reflection shows its
    source's) and those in the texture space (``texspace``: location and size, else the
    mesh's)."""
    mesh = evaluated.to_mesh()
    try:
        n_vert, n_loop, n_poly = len(mesh.vertices), len(mesh.loops), len(mesh.polygons)
        # Every face a triangle (each has >= 3 corners): its corners are its triangle, in
        # order, and the slow triangulation read (~20 ms/100k) is not needed.
        all_triangles = n_loop == 3 * n_poly
        if n_poly == 0:
            return WorldMesh(None, np.zeros(0, dtype=np.int32))
        pos = np.empty(n_vert * 3, dtype=np.float32)
        mesh.attributes["position"].data.foreach_get("vector", pos)
        loop_vert = _int_attribute(mesh, ".corner_vert", n_loop)
        if loop_vert is None:
            loop_vert = np.empty(n_loop, dtype=np.int32)
            mesh.loops.foreach_get("vertex_index", loop_vert)
        if all_triangles:
            tri_loop, tri_poly = np.arange(n_loop, dtype=np.int32), np.arange(n_poly, dtype=np.int32)
        else:
            tri_loop, tri_poly = _split_quads(mesh, pos.reshape(-1, 3), loop_vert) or _loop_triangles(mesh)
        corner = np.empty(n_loop * 3 if shading else 0, dtype=np.float32)
        if shading:
            mesh.corner_normals.foreach_get("vector", corner)
        poly_mat = _int_attribute(mesh, "material_index", len(mesh.polygons))
        mat = np.zeros(tri_poly.size, dtype=np.int32) if poly_mat is None else poly_mat[tri_poly]
        uv = _render_uvs(mesh, n_loop) if shading else None
        m = _matrix(evaluated.matrix_world) if matrix is None else np.asarray(matrix, dtype=np.float64)
        corner_extras: dict[str, FloatArray] = {}
        for name in names if shading else ():
            if name.partition(":")[0] in ("uv", "color", "attr"):
                value = _corner_attribute(mesh, name, loop_vert, n_loop)
                if value is not None:
                    corner_extras[name] = value
            elif name.startswith(("tangent:", "otangent:")):  # (otangent: in the object's space)
                value = _tangents(mesh, name.partition(":")[2], n_loop)
                if value is not None:
                    corner_extras[name] = value
        if texspace is None and ("generated" in names):
            texspace = (np.array(mesh.texspace_location, dtype=np.float64),
                        np.array(mesh.texspace_size, dtype=np.float64))
    finally:
        evaluated.to_mesh_clear()
    det = float(np.linalg.det(m[:3, :3]))
    tri_vert = loop_vert[tri_loop].reshape(-1, 3)
    closed = _closed(evaluated, tri_vert)
    if not shading:
        # One flat colour: every corner of a vertex shares its slot, normals stay zero.
        shared_pos = pos.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]
        indices = np.ascontiguousarray(tri_vert[:, ::-1] if det < 0 else tri_vert, dtype=np.int32)
        return WorldMesh(IndexedMesh(shared_pos, np.zeros_like(shared_pos), indices, None), mat, closed)
    normal_matrix = np.linalg.inv(m[:3, :3]).T if abs(det) > 1e-12 else np.eye(3)
    corner_n = corner.reshape(-1, 3).astype(np.float64)
    # Corners share a slot when normal, UV and every other corner attribute agree (a UV
    # seam splits like a sharp edge).
    features = np.concatenate([corner_n, *([uv] if uv is not None else []), *corner_extras.values()], axis=1)
    slot, rep = _shared_corners(loop_vert, features, n_vert)
    shared_pos = pos.reshape(-1, 3).astype(np.float64)[loop_vert[rep]] @ m[:3, :3].T + m[:3, 3]
    shared_n = corner_n[rep] @ normal_matrix.T
    shared_n /= np.maximum(np.linalg.norm(shared_n, axis=-1, keepdims=True), 1e-12)
    indices = slot[tri_loop.reshape(-1, 3)].astype(np.int32)
    if det < 0:
        # A negative scale mirrors the mesh: keep the winding counter-clockwise outside.
        indices = indices[:, ::-1]
    indices = np.ascontiguousarray(indices)
    # Corners sharing a slot have the same position, normal and UV, so this is exact.
    shared_uv = uv[rep] if uv is not None else None
    extras = {name: value[rep] for name, value in corner_extras.items()}
    for name in extras:
        if name.startswith("tangent:"):  # tangents in world space, as the normals
            extras[name] = _turned(extras[name], m[:3, :3])
    if "object" in names or "generated" in names:
        local = pos.reshape(-1, 3).astype(np.float64)[loop_vert[rep]]
        if object_space is not None:
            local = local @ object_space[:3, :3].T + object_space[:3, 3]
        ones = np.ones((local.shape[0], 1))
        if "object" in names:
            extras["object"] = np.concatenate([local, ones], axis=1)
        if "generated" in names and texspace is not None:
            loc, size = texspace
            size = np.where(size != 0.0, size, 1.0)
            extras["generated"] = np.concatenate([(local - (loc - size)) / (2.0 * size), ones], axis=1)
    return WorldMesh(IndexedMesh(shared_pos, shared_n, indices, shared_uv, extras=extras or None), mat, closed)


# Per object name: a digest of the last triangles' vertex indices read, and whether they
# were closed. ``is_closed`` sorts every edge; an unchanged topology (a re-evaluated rig
# shadow, whose geometry nodes only move vertices) hashes in a fraction of that, and the
# digest keeps no copy of the indices.
_CLOSED: dict[str, tuple[bytes, bool]] = {}


def _closed(evaluated: bpy.types.Object, tri_vert: npt.NDArray[np.int32]) -> bool:
    name = evaluated.original.name if evaluated.original is not None else evaluated.name
    digest = hashlib.blake2b(np.ascontiguousarray(tri_vert, dtype=np.int32).data, digest_size=16).digest()
    known = _CLOSED.get(name)
    if known is not None and known[0] == digest:
        return known[1]
    closed = is_closed(tri_vert)
    _CLOSED[name] = (digest, closed)
    if len(_CLOSED) > 256:
        _CLOSED.pop(next(iter(_CLOSED)))
    return closed


def _render_uvs(mesh: bpy.types.Mesh, n_loop: int) -> FloatArray | None:
    """The corner UVs (L, 2) of the mesh's active render UV map (what an Image Texture
    with an unlinked Vector samples), None without a UV map."""
    layer = next((u for u in mesh.uv_layers if u.active_render), None)
    if layer is None:
        return None
    attr = mesh.attributes.get(layer.name)
    out = np.empty(n_loop * 2, dtype=np.float32)
    if attr is not None and attr.domain == "CORNER" and attr.data_type == "FLOAT2":
        attr.data.foreach_get("vector", out)
    else:
        layer.data.foreach_get("uv", out)
    return out.reshape(-1, 2).astype(np.float64)


def rig_collection_of(owner: bpy.types.Object, scene: bpy.types.Scene) -> bpy.types.Collection | None:
    """The collection of ``owner``'s rig (a mirror's or a receiver's) in ``scene``, found by
    its pointers: each scene has its own (Linked Copy scenes share the owner, not the rig).
    A rig of an older version, whose collection names no scene, counts for every scene."""
    for coll in bpy.data.collections:
        if (coll.get(RIG_TAG) == "RIG" and coll.get("stencil_passes_owner") == owner
                and coll.get("stencil_passes_scene") == scene):
            return coll
    settings = getattr(owner, "stencil_passes", None)
    legacy = getattr(settings, "rig_collection", None)
    if legacy is not None and legacy.get("stencil_passes_scene") is None:
        return legacy
    return None


RIG_TAG = "stencil_passes_group"


def camera_eye(scene: bpy.types.Scene, depsgraph: bpy.types.Depsgraph) -> tuple[float, float, float, float] | None:
    """The scene camera as a homogeneous eye: its position (x, y, z, 1) as ``depsgraph``
    evaluates it, or for an orthographic camera its axis toward the viewer (x, y, z, 0);
    None without a camera. (A plane (n, d) · eye > 0: the camera is on its front. Where a
    shadow rig's relief points: ``shadow_nodes.RELIEF``.)"""
    cam = scene.camera
    if cam is None:
        return None
    m = cam.evaluated_get(depsgraph).matrix_world
    if getattr(cam.data, "type", "PERSP") == "ORTHO":
        z = m.to_3x3().col[2].normalized()
        return (float(z.x), float(z.y), float(z.z), 0.0)
    t = m.translation
    return (float(t.x), float(t.y), float(t.z), 1.0)


def article(word: str) -> str:
    """``word`` with its indefinite article: "an empty", "a mesh"."""
    return ("an " if word[:1] in "aeiou" else "a ") + word


def mesh_world_plane(
    obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, tolerance: float = 1e-3, role: str = "Mirror"
) -> FloatArray:
    """The world-space plane of a flat mesh (evaluated, all modifiers applied), its normal
    on the side the faces point to. ``SceneError`` names the object and the fix."""
    if obj.type not in MESH_LIKE:
        raise SceneError(f"{role} '{obj.name}' is {article(obj.type.lower())}, not a surface: use a flat mesh "
                         "(a plane), or a filled curve or text")
    return world_plane(obj.name, world_triangles(obj, depsgraph), tolerance, role)


def world_plane(name: str, data: WorldMesh, tolerance: float, role: str) -> FloatArray:
    """``mesh_world_plane`` of an already read mesh."""
    if data.triangle_count == 0:
        raise SceneError(f"{role} '{name}' has no faces: give it at least one face")
    t = data.triangles
    area_normals = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
    area = float(np.linalg.norm(area_normals, axis=1).sum()) / 2
    extent = float(np.ptp(t.reshape(-1, 3), axis=0).max())
    if area <= 1e-12 * max(extent * extent, 1e-12) or area < 1e-12:
        points = t.reshape(-1, 3)
        if np.allclose(points, points[0], atol=1e-9):
            raise SceneError(f"{role} '{name}' has zero area: all its vertices are at one point; "
                             "scale it up or give it real faces")
        raise SceneError(f"{role} '{name}' has zero area: its vertices lie on a line; "
                         "give it faces that span a plane")
    up = area_normals.sum(axis=0)
    if np.linalg.norm(up) < 1e-9 * 2 * area:
        try:  # a closed solid (a cube, a sphere) is not planar: say so, with its deviation
            fit_plane(t.reshape(-1, 3), tolerance=tolerance)
        except NonPlanarError as exc:
            raise SceneError(
                f"{role} '{name}' is not planar: {exc.deviation * 1000:.1f} mm off its best-fit "
                f"plane (tolerance {tolerance * 1000:.1f} mm): use a flat mesh (a plane)") from None
        raise SceneError(f"{role} '{name}' has faces pointing both ways: recalculate its normals "
                         "(Mesh › Normals › Recalculate Outside) so they all face its front")
    try:
        return fit_plane(t.reshape(-1, 3), tolerance=tolerance, up=up)
    except NonPlanarError as exc:
        raise SceneError(
            f"{role} '{name}' is not planar: {exc.deviation * 1000:.1f} mm off its best-fit "
            f"plane (tolerance {tolerance * 1000:.1f} mm): flatten it or raise the tolerance"
        ) from None
    except ValueError:
        raise SceneError(f"{role} '{name}' has zero area: its vertices lie on a line") from None


def camera_data(scene: bpy.types.Scene, depsgraph: bpy.types.Depsgraph, width: int, height: int) -> Camera:
    """The scene camera as view and D3D projection matrices for ``width`` x ``height``."""
    cam = scene.camera
    if cam is None:
        raise SceneError(f"Scene '{scene.name}' has no camera: add one and make it active")
    render = scene.render
    cam = cam.evaluated_get(depsgraph)  # animated, constrained, parented: as this depsgraph has it
    gl = cam.calc_matrix_camera(
        depsgraph, x=width, y=height, scale_x=render.pixel_aspect_x, scale_y=render.pixel_aspect_y
    )
    view = np.linalg.inv(_matrix(cam.matrix_world))
    return Camera(view, d3d_from_gl_projection(_matrix(gl)))


def _warner(mat: bpy.types.Material | None, warnings: list[str] | None) -> Callable[[str], None]:
    """Adds a reader's warning to ``warnings`` once per frame, naming the material."""
    def warn(reason: str) -> None:
        line = f"Material '{mat.name if mat is not None else ''}': {reason}"
        if warnings is not None and line not in warnings:  # once per material and reason per frame
            warnings.append(line)

    return warn


def _mirror_materials(mat: bpy.types.Material | None, warnings: list[str]) -> tuple[Material, Material]:
    """A mirror's surface and reflectance shaded from its material (``read_mirror``)."""
    return material_reader.read_mirror(mat, _warner(mat, warnings))


def _material(mat: bpy.types.Material | None, alpha: float | None = None,
              warnings: list[str] | None = None) -> Material:
    """What the stencil render draws of a Blender material (``material_reader``);
    ``warnings`` gets each line once per frame, naming the material."""
    return read_material(mat, alpha, _warner(mat, warnings))


MeshParts = dict[int, IndexedMesh]  # material slot -> its triangles (sharing the mesh's corners)
# A multi-material object is closed as a whole; its parts are always drawn together.


def _read_parts(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, shading: bool = True,
                names: tuple[str, ...] = (), object_space: FloatArray | None = None,
                texspace: tuple[FloatArray, FloatArray] | None = None) -> tuple[WorldMesh, MeshParts]:
    """The evaluated mesh and its triangles split by material slot (``shading``,
    ``names``, ``object_space``, ``texspace``: see ``_evaluated_triangles``)."""
    return _split_parts(_evaluated_triangles(obj.evaluated_get(depsgraph), None, shading, names, object_space,
                                             texspace))


def _split_parts(data: WorldMesh) -> tuple[WorldMesh, MeshParts]:
    """``data`` and its triangles split by material slot."""
    parts: MeshParts = {}
    ix = data.indexed
    if ix is None:
        return data, parts
    slots = np.unique(data.material_index)
    for index in slots:
        indices = ix.indices if slots.size == 1 else ix.indices[data.material_index == index]
        parts[int(index)] = IndexedMesh(ix.vertices, ix.normals, indices, ix.uvs, ix.placed, ix.extras)
    return data, parts


def _fingerprint(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph) -> tuple[tuple[object, ...], tuple[float, ...]]:
    """Cheap facts that change with the evaluated mesh (the change tracker does the
    rest), and the world matrix apart: a moved object's mesh is moved, not read again."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.data
    matrix = tuple(float(v) for row in evaluated.matrix_world for v in row)
    if depsgraph.mode == "RENDER":
        # A render depsgraph is new for every render: its meshes are new objects, and a
        # render-only setting (a modifier's render level or toggle) changes them without
        # any viewport update. Its content says whether a cached reading still holds.
        return _content_key(obj, evaluated), matrix
    if not isinstance(mesh, bpy.types.Mesh):  # a curve, text, metaball: the tracker decides
        return (obj.type, mesh.as_pointer() if mesh is not None else 0), matrix
    return (mesh.as_pointer(), len(mesh.vertices), len(mesh.loops), len(mesh.polygons)), matrix


_NEVER_AGAIN = itertools.count()  # keys that match no earlier reading


def _content_key(obj: bpy.types.Object, evaluated: bpy.types.Object) -> tuple[object, ...]:
    """What an evaluated mesh holds, cheaply: its sizes, a checksum of its positions and
    corner vertices (~10 ms per million vertices), its materials and smooth flags' sum.
    Other object types get a key that matches nothing (they are read again)."""
    mesh = evaluated.data
    if not isinstance(mesh, bpy.types.Mesh):  # a curve, text, metaball: read every render
        return ("RENDER", obj.type, next(_NEVER_AGAIN))
    return ("RENDER", *_mesh_content(mesh))


def _mesh_content(mesh: bpy.types.Mesh) -> tuple[object, ...]:
    positions = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    if positions.size:
        mesh.attributes["position"].data.foreach_get("vector", positions)
    corners = _int_attribute(mesh, ".corner_vert", len(mesh.loops))
    if corners is None:
        corners = np.empty(len(mesh.loops), dtype=np.int32)
        mesh.loops.foreach_get("vertex_index", corners)
    digest = zlib.crc32(corners.tobytes(), zlib.crc32(positions.tobytes()))
    sharp = mesh.attributes.get("sharp_face")
    flat = np.zeros(len(sharp.data), dtype=bool) if sharp is not None else None
    if sharp is not None and flat is not None and flat.size:
        sharp.data.foreach_get("value", flat)
    return (len(mesh.vertices), len(mesh.loops), len(mesh.polygons), digest,
            int(flat.sum()) if flat is not None else -1, tuple(m.name if m else "" for m in mesh.materials))


def _moved(value: tuple[WorldMesh, MeshParts], old: tuple[float, ...], new: tuple[float, ...]
           ) -> tuple[WorldMesh, MeshParts]:
    """A cached mesh carried from world matrix ``old`` to ``new`` (positions, normals,
    and the winding when the new matrix mirrors differently): what reading it again at
    the new transform gives, without reading it."""
    data, parts = value
    if data.indexed is None or data.triangle_count == 0:
        return value
    m_old, m_new = np.array(old).reshape(4, 4), np.array(new).reshape(4, 4)
    t = m_new @ np.linalg.inv(m_old)
    lin = t[:3, :3]
    flip = bool(np.linalg.det(lin) < 0)
    normal_matrix = np.linalg.inv(lin).T if abs(np.linalg.det(lin)) > 1e-12 else np.eye(3)
    ix = data.indexed
    vertices = ix.vertices @ lin.T + t[:3, 3]
    normals = ix.normals @ normal_matrix.T
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)

    def wound(indices: npt.NDArray[np.int32]) -> npt.NDArray[np.int32]:
        return np.ascontiguousarray(indices[:, ::-1]) if flip else indices

    def placed(old: IndexedMesh) -> tuple[IndexedMesh, FloatArray] | None:
        """Where the GPU may draw the moved mesh from: the mesh first read, and the
        whole motion since (not for a mirroring move: its winding changes)."""
        if flip:
            return None
        if old.placed is not None:
            return old.placed[0], np.asarray(t @ old.placed[1], dtype=np.float64)
        return old, np.asarray(t, dtype=np.float64)

    # Object-space attributes (UVs, colours, object and generated coordinates) move with
    # it; world-space tangents turn.
    extras = ix.extras
    if extras is not None and any(name.startswith("tangent:") for name in extras):
        extras = {name: _turned(value, np.asarray(lin, dtype=np.float64)) if name.startswith("tangent:") else value
                  for name, value in extras.items()}
    moved_parts: MeshParts = {
        key: IndexedMesh(vertices, normals, wound(part.indices), ix.uvs, placed(part), extras)
        for key, part in parts.items()}
    return WorldMesh(IndexedMesh(vertices, normals, wound(ix.indices), ix.uvs, placed(ix), extras),
                     data.material_index, data.closed), moved_parts


def _mirror_reading(mirror: bpy.types.Object, depsgraph: bpy.types.Depsgraph) -> WorldMesh:
    """A mirror's evaluated mesh, from the mesh cache as ``_extract`` reads it."""
    fingerprint, matrix = _fingerprint(mirror, depsgraph)
    names = _graph_attributes(_slot_materials(mirror, depsgraph))
    data, _ = runtime.cached_mesh(mirror.name, _keyed(fingerprint, names),
                                  lambda: _read_parts(mirror, depsgraph, True, names),
                                  matrix, _moved, render=depsgraph.mode == "RENDER")
    return data


def _reflection_key(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, fingerprint: tuple[object, ...],
                    matrix: tuple[float, ...]) -> tuple[tuple[object, ...], tuple[float, ...]]:
    """The cache key of a rig reflection: its world mesh is R · M_source · (source mesh),
    so (R · M_source) plays the part of its world matrix, and a moved source or mirror
    moves the cached mesh instead of reading it again (``handlers.rigid_rig_updates``
    keeps such a change a move). Its evaluated mesh is new after every evaluation, so
    the fingerprint keeps only its sizes. Falls back to the plain key when the mirror
    has no plane."""
    settings = obj.stencil_passes
    source, mirror = settings.rig_source, settings.rig_plane
    if source is None or mirror is None or mirror.type not in MESH_LIKE:
        return fingerprint, matrix
    render = depsgraph.mode == "RENDER"
    mirror_data = _mirror_reading(mirror, depsgraph)
    try:
        plane = world_plane(mirror.name, mirror_data, float(mirror.stencil_passes.planarity_tolerance), "Mirror")
    except SceneError:
        return fingerprint, matrix
    evaluated_source = source.evaluated_get(depsgraph)
    m = reflection_matrix(plane) @ _matrix(evaluated_source.matrix_world)
    if render:
        portal = obj.modifiers.get("Stencil Portal")
        if portal is not None and portal.show_render:
            # Cut to what the camera sees through the mirror (``portal_nodes``): its own
            # content says what it is, whatever moved (the camera included).
            return fingerprint, matrix
        # A render's reflection is keyed by what it is made of: the source's content
        # (the reflection's own positions change with every move of the source).
        if source.type not in MESH_LIKE:
            return fingerprint, matrix
        return ("REFLECTION", _content_key(source, evaluated_source), fingerprint[1:4]), tuple(
            float(v) for v in m.ravel())
    return fingerprint[1:], tuple(float(v) for v in m.ravel())


@dataclass
class ExtractedScene:
    """A Blender scene as pass-sequence input: the pure scene and its layout.

    ``objects`` maps an object's name to its mesh parts (one per material slot);
    ``mirror_objects`` lists the mirrors' object names in mask order (index 1, 2, ...)."""

    scene: SceneData
    geometry: tuple[str, ...]
    mirrors: list[MirrorSpec]
    casters: tuple[str, ...]
    receivers: list[ReceiverSpec]
    objects: dict[str, tuple[str, ...]] = field(default_factory=dict)
    mirror_objects: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    holdout: tuple[str, ...] = ()  # parts drawn as transparent holes (Holdout)

    def mirror_index(self, mesh: str) -> int:
        """The mask index (1, 2, ...) of the mirror a mesh part belongs to; 0 if none."""
        for index, name in enumerate(self.mirror_objects, 1):
            if mesh in self.objects.get(name, ()):
                return index
        return 0


def _slot_materials(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph) -> list[bpy.types.Material | None]:
    """The material of each slot as a renderer sees it: an object-linked slot's own
    material, else the evaluated geometry's (geometry nodes carry the materials of what
    they output, e.g. a rig's reflection shows its source's materials)."""
    evaluated = obj.evaluated_get(depsgraph)
    data = getattr(evaluated, "data", None)
    data_materials = list(getattr(data, "materials", None) or [])
    count = max(len(obj.material_slots), len(data_materials))
    slots: list[bpy.types.Material | None] = []
    for i in range(count):
        slot = obj.material_slots[i] if i < len(obj.material_slots) else None
        if slot is not None and slot.link == "OBJECT":
            slots.append(slot.material)
        elif i < len(data_materials):
            slots.append(data_materials[i])
        else:
            slots.append(slot.material if slot is not None else None)
    return slots or [None]


def _reflected_slots(reflection: bpy.types.Object, source: bpy.types.Object,
                     slots: list[bpy.types.Material | None]) -> list[bpy.types.Material | None]:
    """A rig reflection's slot materials: its geometry carries its source mesh's, so a
    slot the source links to the object takes the source's material there, slot by slot
    (unless the reflection's own slot is object-linked: what the user gave it wins)."""
    out = list(slots)
    for i, slot in enumerate(source.material_slots):
        own = reflection.material_slots[i] if i < len(reflection.material_slots) else None
        if slot.link == "OBJECT" and not (own is not None and own.link == "OBJECT") and i < len(out):
            out[i] = slot.material
    return out


def _keyed(fingerprint: tuple[object, ...], names: tuple[str, ...]) -> tuple[object, ...]:
    """A mesh cache key: the object's fingerprint and the attributes read with it."""
    return (*fingerprint, ("attributes", names)) if names else fingerprint


# The graph operations that read the mesh's object: its linear map (an Object- or
# Tangent-space displacement) or its Object Info.
OBJECT_SPACE_OPS = ("obj_dir", "obj_vec", "vdisp_tangent", "obj_normal", "vtransform")
OBJECT_INFO_OPS = ("obj_info", "vtransform")


def _reads(materials: list[bpy.types.Material | None], kinds: tuple[str, ...]) -> bool:
    """Whether a material graph of these has an operation of these ``kinds``."""
    for mat in materials:
        graph = read_material(mat).graph if mat is not None else None
        if graph is not None and any(op.kind in kinds for op in graph.ops):
            return True
    return False


def _object_linear(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, reflection: bool) -> FloatArray:
    """The linear part of ``obj``'s world matrix (3, 3); a rig reflection's is R · its
    source's (its own geometry is built in the world)."""
    evaluated = obj.evaluated_get(depsgraph)
    linear = np.array(evaluated.matrix_world, dtype=np.float64)[:3, :3]
    settings = obj.stencil_passes
    source, mirror = settings.rig_source, settings.rig_plane
    if not reflection or source is None or mirror is None or mirror.type not in MESH_LIKE:
        return linear
    try:
        plane = world_plane(mirror.name, _mirror_reading(mirror, depsgraph),
                            float(mirror.stencil_passes.planarity_tolerance), "Mirror")
    except SceneError:
        return linear
    source_linear = np.array(source.evaluated_get(depsgraph).matrix_world, dtype=np.float64)[:3, :3]
    return np.asarray(reflection_matrix(plane)[:3, :3] @ source_linear)


def _property_value(owner: Any, name: str) -> tuple[float, float, float, float] | None:
    """Cycles' lookup_property: the custom property ``["name"]``, else the RNA path
    ``name``, of ``owner``, as a float4 (a float or int as (v, v, v, 1), a float array of
    up to 4 over (0, 0, 0, 1)); None when neither is such a value."""
    if owner is None:
        return None
    for path in (f'["{name}"]', name):
        try:
            value = owner.path_resolve(path)
        except (ValueError, TypeError, AttributeError):
            continue
        if isinstance(value, bool):
            continue
        if isinstance(value, (int, float)):
            v = float(value)
            return (v, v, v, 1.0)
        typecode = getattr(value, "typecode", "f")  # (an ID property array's)
        try:
            items = [float(x) for x in value] if typecode in ("f", "d") and not isinstance(value, str) else None
        except TypeError:
            items = None
        if items is not None and 0 < len(items) <= 4 and all(not isinstance(x, bool) for x in value):
            return (*items, *(0.0, 0.0, 0.0, 1.0)[len(items):])  # type: ignore[return-value]
    return None


def view_layer_attribute(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer | None,
                         name: str) -> tuple[float, float, float, float] | None:
    """An Attribute node of type View Layer as Cycles looks it up
    (``BKE_view_layer_find_rgba_attribute``): the view layer's property or RNA path of
    that name, else the scene's, else its world's; None when none has it."""
    for owner in (view_layer, scene, scene.world):
        value = _property_value(owner, name)
        if value is not None:
            return value
    return None


def object_attributes(graph_attributes: tuple[tuple[str, str], ...], ob: bpy.types.Object,
                      instancer: bpy.types.Object | None = None, particles: Any = None) -> FloatArray | None:
    """``MeshData.object_attributes`` for a graph's ``object_attributes`` on ``ob`` (an
    instance's: its ``instancer`` and ``particles`` settings first for an Instancer
    attribute), as Cycles' lookup_instance_property: the object, then its data; zeros
    where nothing is found."""
    if not graph_attributes:
        return None
    out = np.zeros(4 * MAX_OBJECT_ATTRIBUTES)
    for slot, (kind, name) in enumerate(graph_attributes[:MAX_OBJECT_ATTRIBUTES]):
        owners = ([particles, instancer] if kind == "INSTANCER" and instancer is not None else []) + [ob, ob.data]
        value = next((v for v in (_property_value(o, name) for o in owners) if v is not None), None)
        if value is not None:
            out[4 * slot:4 * slot + 4] = value
    return out


def _entry_info(obj: bpy.types.Object, depsgraph: bpy.types.Depsgraph, reflection: bool) -> FloatArray:
    """``object_info`` of an object entry; a rig reflection's is its source's (what a
    real mirror shows)."""
    source = obj.stencil_passes.rig_source if reflection else None
    shown = source if source is not None else obj
    matrix = np.array(shown.evaluated_get(depsgraph).matrix_world, dtype=np.float64)
    return object_info(shown, matrix, cycles_random_id(shown.name))


def _object_attribute_names(mat: bpy.types.Material | None) -> tuple[tuple[str, str], ...]:
    """The object attributes (type, name) the material's graph reads."""
    graph = read_material(mat).graph if mat is not None else None
    return graph.object_attributes if graph is not None else ()


def _particle_settings(inst: Any) -> Any:
    """The particle settings an instance comes from (None otherwise)."""
    system = getattr(inst, "particle_system", None)
    return system.settings if system is not None else None


def cycles_random_id(name: str) -> int:
    """Cycles' random id of an object that is no instance: hash_uint2(hash_string(name), 0)
    (hash_string: i · 37 + c over the name's UTF-8 bytes, as unsigned values: measured
    against Cycles with a non-ASCII name)."""
    i = 0
    for byte in name.encode("utf-8"):
        i = (i * 37 + byte) & 0xFFFFFFFF
    return hash_uints(i, 0)


def object_info(obj: bpy.types.Object, matrix: FloatArray, random_id: int) -> FloatArray:
    """``MeshData.object_info`` of ``obj`` at world ``matrix`` (its location) with
    Cycles' ``random_id``: its random number is random_id / 0xFFFFFFFF in float32."""
    colour = [float(c) for c in obj.color]
    random = float(np.float32(random_id) * (np.float32(1.0) / np.float32(0xFFFFFFFF)))
    return np.array([*colour, *np.asarray(matrix, dtype=np.float64)[:3, 3], random, float(obj.pass_index),
                     0.0, 0.0, 0.0])


def _graph_attributes(materials: list[bpy.types.Material | None]) -> tuple[str, ...]:
    """The vertex attributes the material graphs of these materials read."""
    names: list[str] = []
    for mat in materials:
        graph = read_material(mat).graph if mat is not None else None
        for name in graph.attributes if graph is not None else ():
            if name not in names:
                names.append(name)
    return tuple(names)


def _source_space(reflection: bpy.types.Object, depsgraph: bpy.types.Depsgraph
                  ) -> tuple[FloatArray | None, tuple[FloatArray, FloatArray] | None]:
    """A rig reflection's object coordinates are its source's: the map from the
    reflection's mesh to the source's object space (inverse(R · M_source) · M_reflection)
    and the source's texture space; (None, None) without a mirror plane."""
    settings = reflection.stencil_passes
    source, mirror = settings.rig_source, settings.rig_plane
    if source is None or mirror is None or mirror.type not in MESH_LIKE:
        return None, None
    try:
        mirror_data = _mirror_reading(mirror, depsgraph)
        plane = world_plane(mirror.name, mirror_data, float(mirror.stencil_passes.planarity_tolerance), "Mirror")
    except SceneError:
        return None, None
    evaluated_source = source.evaluated_get(depsgraph)
    m = reflection_matrix(plane) @ _matrix(evaluated_source.matrix_world)
    space = np.linalg.inv(m) @ _matrix(reflection.evaluated_get(depsgraph).matrix_world)
    data = getattr(evaluated_source, "data", None)
    texspace = None
    if data is not None and hasattr(data, "texspace_location"):
        texspace = (np.array(data.texspace_location, dtype=np.float64), np.array(data.texspace_size,
                                                                                   dtype=np.float64))
    return space, texspace


def _instance_materials(evaluated: bpy.types.Object) -> list[bpy.types.Material | None]:
    """The slot materials of an instance's (evaluated) object."""
    slots = [slot.material for slot in evaluated.material_slots]
    if not slots:
        slots = list(getattr(getattr(evaluated, "data", None), "materials", None) or [])
    return slots or [None]


def world_background(world: bpy.types.World | None, fallback: tuple[float, ...],
                     warnings: list[str] | None = None) -> tuple[tuple[float, float, float], Material | None]:
    """The clear colour and the sky, read once (``material_reader.world_color``): the
    World's Background node (colour × strength) when it folds to one colour, as
    Blender's renders show it, and no sky; else ``fallback`` (the world colour, which is
    also the ambient light) and the sky's material when it varies across the sky (None
    for a background the reader cannot draw: a line in ``warnings``)."""
    def warn(line: str) -> None:
        if warnings is not None and line not in warnings:
            warnings.append(line)

    colour = material_reader.world_color(world, warn) if world is not None else None
    if isinstance(colour, tuple):
        return colour, None
    return (float(fallback[0]), float(fallback[1]), float(fallback[2])), colour


_SKY_NAME = "Stencil Passes sky"
_SKIES: dict[tuple[float, ...], IndexedMesh] = {}


def sky_mesh(material: Material, camera: Camera, clip_end: float) -> MeshData:
    """A world that varies across the sky as a mesh the sequence draws behind everything
    (``SceneData.sky``): a sphere around the eye, inside the far clip, facing in, with the
    World's sky ``material`` (``world_background``). The sphere is kept while the eye and
    the clip stay (a GPU keeps its buffer)."""
    eye = camera.position
    radius = 0.45 * float(clip_end)
    key = (*(round(float(v), 6) for v in eye), round(radius, 6))
    indexed = _SKIES.get(key)
    if indexed is None:
        triangles, normals = uv_sphere(eye, radius, 48, 24)
        triangles, normals = triangles[:, ::-1], -normals[:, ::-1]  # facing in
        vertices = triangles.reshape(-1, 3)
        indexed = IndexedMesh(vertices, normals.reshape(-1, 3), np.arange(vertices.shape[0], dtype=np.int32)
                              .reshape(-1, 3))
        if len(_SKIES) > 8:
            _SKIES.clear()
        _SKIES[key] = indexed
    return MeshData(_SKY_NAME, None, None, material, indexed)  # type: ignore[arg-type]


def _part_name(base: str, index: int, taken: set[str]) -> str:
    """The mesh name of material slot ``index`` of the object (or instance) named
    ``base``: ``base`` itself for slot 0, else ``base#index``, made unique against the
    names in ``taken`` (an object may be called "Box#1"); the name joins ``taken``."""
    if index == 0:
        return base
    name = f"{base}#{index}"
    while name in taken:
        name += "'"
    taken.add(name)
    return name


def _mirror_order(obj: bpy.types.Object) -> tuple[int, str]:
    order = int(getattr(obj.stencil_passes, "rig_order", 0) or 1 << 30)
    return (order, obj.name)


def render_visible_objects(view_layer: bpy.types.ViewLayer) -> set[int]:
    """Pointers of the objects a render of ``view_layer`` shows, by the rules of
    Blender's render engines: an object is in when it is not ``hide_render`` and some
    collection path to it is neither excluded from the view layer nor ``hide_render``.
    Viewport hiding (the eye, the monitor, local view) does not matter."""
    visible: set[int] = set()

    def walk(layer: bpy.types.LayerCollection, hidden: bool) -> None:
        if layer.exclude:
            return
        hidden = hidden or bool(getattr(layer.collection, "hide_render", False))
        if not hidden:
            visible.update(o.as_pointer() for o in layer.collection.objects if not o.hide_render)
        for child in layer.children:
            walk(child, hidden)

    walk(view_layer.layer_collection, False)
    return visible


@dataclass
class _Entry:
    """One thing the depsgraph draws: an object, or an instance of one."""

    evaluated: bpy.types.Object
    original: bpy.types.Object | None  # the object itself; None for an instance
    matrix: tuple[float, ...]
    base: str  # the unique name its mesh parts are named after
    holdout: bool = False  # a transparent hole (alpha 0) where it is the nearest surface
    camera: bool = True  # seen by camera rays (off: camera visibility off, Indirect Only)
    # An instance's evaluated object lives only while the depsgraph iterates: what is
    # needed of it is read then (its light, or its mesh parts and slot materials).
    instance: tuple[Any, ...] | None = None

    @property
    def type(self) -> str:
        return self.instance[0] if self.instance is not None else str(self.evaluated.type)

    @property
    def source(self) -> bpy.types.Object:
        """The original object (an instance's instanced object)."""
        return self.instance[1] if self.instance is not None else self.evaluated.original


def _read_instance(ob: bpy.types.Object, matrix: tuple[float, ...], random_id: int = 0,
                   instancer: bpy.types.Object | None = None, particles: Any = None) -> tuple[Any, ...]:
    """(type, original object, light or (mesh, parts), slot materials, object linear map,
    Object Info, object attributes per slot) of an instance (Cycles' ``random_id`` its
    depsgraph's; ``instancer`` and ``particles`` settings for Instancer attributes), read
    while its evaluated object exists."""
    m = np.array(matrix).reshape(4, 4)
    original = ob.original
    if ob.type == "LIGHT":
        return ("LIGHT", original, light_data(ob, m), [])
    settings = getattr(original, "stencil_passes", None)
    if settings is not None and settings.rig_kind != "NONE":
        return (str(ob.type), original, None, [])  # an instanced copy of a generated object: skipped
    materials = _instance_materials(ob)
    names = _graph_attributes(materials)
    return (str(ob.type), original, _split_parts(_evaluated_triangles(ob, m, True, names)), materials,
            m[:3, :3].copy() if _reads(materials, OBJECT_SPACE_OPS) else None,
            # (the depsgraph's copy: an instance has its instancer's colour, as in Cycles)
            object_info(ob, m, random_id) if _reads(materials, OBJECT_INFO_OPS) else None,
            [object_attributes(_object_attribute_names(mat), ob, instancer, particles) for mat in materials])


def layer_collection_flags(view_layer: bpy.types.ViewLayer) -> tuple[set[int], set[int]]:
    """Pointers of the objects in a Holdout and in an Indirect Only layer collection
    of ``view_layer`` (the flags hold for everything below such a collection)."""
    holdout: set[int] = set()
    indirect: set[int] = set()

    def walk(layer: bpy.types.LayerCollection, hold: bool, ind: bool) -> None:
        if layer.exclude:
            return
        hold = hold or bool(getattr(layer, "holdout", False))
        ind = ind or bool(getattr(layer, "indirect_only", False))
        pointers = [o.as_pointer() for o in layer.collection.objects] if hold or ind else []
        if hold:
            holdout.update(pointers)
        if ind:
            indirect.update(pointers)
        for child in layer.children:
            walk(child, hold, ind)

    walk(view_layer.layer_collection, False, False)
    return holdout, indirect


def _ray_flags(obj: bpy.types.Object, holdout: set[int], indirect: set[int], render: bool) -> tuple[bool, bool]:
    """An entry's (Holdout, seen by the camera) (render only: the viewport draws both)."""
    if not render:
        return False, True
    pointer = obj.as_pointer()
    return (bool(getattr(obj, "is_holdout", False)) or pointer in holdout,
            bool(getattr(obj, "visible_camera", True)) and pointer not in indirect)


def _drawn_entries(view_layer: bpy.types.ViewLayer, depsgraph: bpy.types.Depsgraph,
                   shown: Callable[[bpy.types.Object], bool], render: bool) -> list[_Entry]:
    """Every object and instance ``depsgraph`` draws whose (original) object is
    ``shown``, lights included, with unique part names (an object's own name when it is
    free, else one made unique); ``render``: objects hidden for render are left out of
    instances too."""
    taken = {o.name for o in view_layer.objects}
    holdout, indirect = layer_collection_flags(view_layer) if render else (set(), set())
    entries: list[_Entry] = []
    used: set[str] = set()
    counts: dict[str, int] = {}
    for inst in depsgraph.object_instances:
        ob = inst.object
        original = ob.original
        if not inst.is_instance:
            if not shown(original):
                continue
            base = original.name if original.name not in used else f"{original.name}@{original.as_pointer():x}"
            hold, seen = _ray_flags(original, holdout, indirect, render)
            entries.append(_Entry(ob, original, tuple(float(v) for row in inst.matrix_world for v in row), base,
                                  holdout=hold, camera=seen))
            used.add(base)
            continue
        parent = inst.parent.original if inst.parent is not None else None
        if parent is not None and not shown(parent):
            continue
        if render and original.hide_render:
            continue
        if parent is not None and original == parent and original.type != "MESH":
            continue  # a text's or curve's own mesh, which its object entry reads
        if ob.type not in MESH_LIKE and ob.type != "LIGHT":
            continue
        k = counts[original.name] = counts.get(original.name, 0) + 1
        base = f"{original.name} [{parent.name if parent is not None else 'instance'} {k}]"
        while base in used or base in taken:
            base += "'"
        used.add(base)
        hold, seen = _ray_flags(original, holdout, indirect, render)
        if parent is not None and render:  # the instancer's collections decide too
            outer_hold, outer_seen = _ray_flags(parent, holdout, indirect, render)
            hold, seen = hold or outer_hold, seen and outer_seen
        matrix = tuple(float(v) for row in inst.matrix_world for v in row)
        entries.append(_Entry(ob, None, matrix, base, holdout=hold, camera=seen,
                              instance=_read_instance(ob, matrix, int(inst.random_id) & 0xFFFFFFFF, inst.parent,
                                                      _particle_settings(inst))))
    return entries


def extract_scene(
    scene: bpy.types.Scene,
    view_layer: bpy.types.ViewLayer,
    depsgraph: bpy.types.Depsgraph,
    width: int,
    height: int,
    camera: Camera | None = None,
    viewport: bpy.types.SpaceView3D | None = None,
    skip_bad: bool = False,
) -> ExtractedScene:
    """Read every visible mesh and light of ``view_layer`` (objects hidden for render
    are left out, as a render engine leaves them out). ``camera``: another view than the
    scene camera's (the viewport composite); ``viewport``: a 3D view whose visibility
    rules apply instead of the render's (its hidden objects, its local view).
    ``skip_bad``: a mirror or receiver that is not planar is left out (its message in
    ``warnings``) instead of stopping the whole scene (the viewport composite).

    An object's role comes from its Stencil Passes settings (``obj.stencil_passes``):
    MIRROR objects become mirrors (drawn blended over their reflection), RECEIVER objects
    receive planar shadows; every other visible mesh is drawn normally and casts shadows
    unless its ``cast_shadow`` is off. Multi-material meshes become one entry per slot.

    Rigs: a mirror with a rig (``rig_collection``) reflects exactly its rig's visible
    REFLECTION objects, as they are (their geometry already is R · source); a mirror
    without one reflects every mesh (computed). Generated objects are never drawn in the
    real world, and REFLECTED_LIGHT objects are not real lights (the sequence reflects
    the lights itself, level by level).

    Without ``viewport``, ``depsgraph`` should be a render one (mode ``RENDER``, as a
    render engine receives it: render levels, render visibility, instances); everything
    it lists is read. With a viewport depsgraph and no 3D view (a script), the objects a
    render would show among those it evaluated are read (``render_visible_objects``).
    No setting is changed to get there.
    """
    # Materials are read once per frame, with this view layer's attributes.
    with material_reader.one_frame(lambda name: view_layer_attribute(scene, view_layer, name)):
        if viewport is not None:
            entries = _drawn_entries(view_layer, depsgraph,
                                     lambda obj: bool(obj.visible_get(view_layer=view_layer, viewport=viewport)),
                                     False)
        elif depsgraph.mode == "RENDER":
            entries = _drawn_entries(view_layer, depsgraph, lambda obj: True, True)
        else:
            wanted = render_visible_objects(view_layer)
            entries = _drawn_entries(view_layer, depsgraph, lambda obj: obj.as_pointer() in wanted, True)
        return _extract(scene, view_layer, depsgraph, width, height, camera, entries, skip_bad)


def _seen(entry: _Entry, names: list[str], geometry: list[str], holdout: list[str]) -> None:
    """Add a drawn entry's parts to what the camera sees (and to the holdouts)."""
    if entry.camera:
        geometry.extend(names)
        if entry.holdout:
            holdout.extend(names)


def _extract(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, depsgraph: bpy.types.Depsgraph,
             width: int, height: int, camera: Camera | None, entries: list[_Entry],
             skip_bad: bool) -> ExtractedScene:
    meshes: dict[str, MeshData] = {}
    objects: dict[str, tuple[str, ...]] = {}
    geometry: list[str] = []
    casters: list[str] = []
    holdout: list[str] = []
    mirror_objs: list[tuple[bpy.types.Object, str, WorldMesh, tuple[str, ...]]] = []
    receivers: list[ReceiverSpec] = []
    lights: list[Light] = []
    # Per mirror object name: its rig's reflected parts, and receiver part -> reflected part.
    # Keyed by object pointer: a mirror's rig reflections, and receiver part -> reflected part.
    reflected: dict[int, list[str]] = {}
    reflected_receivers: dict[int, dict[str, str]] = {}
    reflected_sources: dict[int, dict[str, str]] = {}  # a rig's reflection part -> its source's
    cut_sources: dict[int, list[str]] = {}  # sources of reflections a render's portal cut whole
    reflection_sources: list[tuple[int, int, str]] = []  # (mirror, source, reflection's name)
    part_slot: dict[str, int] = {}  # mesh part -> its material slot
    mirror_tints: dict[str, str] = {}  # a mirror part shaded from its material -> its reflectance mesh
    warnings: list[str] = []
    rig_shadows: dict[int, dict[int, list[str]]] = {}  # receiver -> light -> shadow parts (pointers)
    rigged_receivers: dict[str, tuple[float, float, float, float]] = {}  # receiver -> shadow RGBA
    rig_lifts: dict[str, float] = {}
    runtime.note_meshes_read(scene.name, (scene.frame_current, scene.frame_subframe))
    taken = {e.base for e in entries}
    # Objects are known by pointer; names are only what the parts are called.
    base_of = {e.original.as_pointer(): e.base for e in entries if e.original is not None}
    for entry in entries:
        obj = entry.original
        source = entry.source  # an instance's object (its settings say if it is generated)
        settings: Any = getattr(source, "stencil_passes", None)
        kind = settings.rig_kind if settings is not None else "NONE"
        if entry.type == "LIGHT":
            if kind == "NONE":
                light = entry.instance[2] if entry.instance is not None else light_data(entry.evaluated)
                lights.append(replace(light, name=entry.base))
            continue
        if entry.type not in MESH_LIKE or kind in ("FRAME", "REFLECTED_LIGHT"):
            continue
        if obj is None:
            if kind != "NONE":
                continue  # an instanced copy of a generated object: the rigs draw theirs
            settings = None
            assert entry.instance is not None
            data, parts = entry.instance[2]
            slots = entry.instance[3]
            linear, info, slot_attributes = entry.instance[4], entry.instance[5], entry.instance[6]
        else:
            fingerprint, matrix = _fingerprint(obj, depsgraph)
            if kind == "REFLECTION":
                fingerprint, matrix = _reflection_key(obj, depsgraph, fingerprint, matrix)
            shading = kind != "SHADOW"  # a rig's shadow is drawn in one colour, unlit
            slots = _slot_materials(obj, depsgraph)
            if kind == "REFLECTION" and settings is not None and settings.rig_source is not None:
                slots = _reflected_slots(obj, settings.rig_source, slots)
            # The attributes the slots' material graphs read come with the mesh.
            attribute_names = _graph_attributes(slots) if shading else ()
            reflection = kind == "REFLECTION"

            def read(obj: bpy.types.Object = obj, shading: bool = shading, names: tuple[str, ...] = attribute_names,
                     reflection: bool = reflection) -> tuple[WorldMesh, MeshParts]:
                # A reflection's object coordinates are its source's (only worked out
                # when the mesh is read, not on every frame the cache answers).
                space = _source_space(obj, depsgraph) if reflection and names else (None, None)
                return _read_parts(obj, depsgraph, shading, names, *space)

            data, parts = runtime.cached_mesh(obj.name, _keyed(fingerprint, attribute_names), read, matrix, _moved,
                                              render=depsgraph.mode == "RENDER")
            linear = _object_linear(obj, depsgraph, reflection) if shading and _reads(slots, OBJECT_SPACE_OPS) else None
            info = _entry_info(obj, depsgraph, reflection) if shading and _reads(slots, OBJECT_INFO_OPS) else None
            owner = settings.rig_source if reflection and settings.rig_source is not None else obj
            slot_attributes = [object_attributes(_object_attribute_names(mat), owner) if shading else None
                               for mat in slots]
        role = settings.role if settings is not None else "NONE"
        names = []
        for index, indexed in parts.items():
            mat = slots[min(index, len(slots) - 1)]
            alpha = float(settings.mirror_alpha) if role == "MIRROR" and settings is not None else None
            name = _part_name(entry.base, index, taken)
            part_slot[name] = index
            if kind == "SHADOW":
                # A rig's shadow is drawn in the rig's flat colour: its material (made
                # for Blender's own renders) is not read.
                material = Material(cull_backfaces=bool(getattr(mat, "use_backface_culling", False)))
            elif role == "MIRROR" and getattr(settings, "mirror_surface", "OPACITY") == "MATERIAL":
                # Shaded from its material: the surface, and the reflectance its reflection
                # is multiplied by (drawn from the same corners).
                material, tint = _mirror_materials(mat, warnings)
                tint_name = f"{name} (reflectance)"
                meshes[tint_name] = MeshData(tint_name, None, None, tint, indexed, data.closed)  # type: ignore[arg-type]
                mirror_tints[name] = tint_name
            else:
                material = _material(mat, alpha, warnings)
            meshes[name] = MeshData(name, None, None, material, indexed, data.closed,  # type: ignore[arg-type]
                                    object_linear=linear, object_info=info,
                                    object_attributes=slot_attributes[min(index, len(slots) - 1)] if slots else None)
            names.append(name)
        objects[entry.base] = tuple(names)
        if not names:
            if kind == "REFLECTION" and settings is not None and settings.rig_plane is not None \
                    and settings.rig_source is not None:
                # All of it cut by a render's portal (seen through the mirror from the
                # camera, nothing of it is): its source still counts where the whole
                # reflected world is drawn (MirrorSpec.reflected_sources).
                reflection_sources.append((settings.rig_plane.as_pointer(), settings.rig_source.as_pointer(),
                                           entry.base))
            continue
        if obj is None:
            _seen(entry, names, geometry, holdout)
            if bool(getattr(source, "visible_shadow", True)):
                casters.extend(names)
            continue
        if kind == "SHADOW":
            receiver, light = settings.rig_plane, settings.rig_light
            if receiver is not None and light is not None:
                rig_shadows.setdefault(receiver.as_pointer(), {}).setdefault(light.as_pointer(), []).extend(names)
            continue
        if kind == "REFLECTION":
            mirror = settings.rig_plane
            source = settings.rig_source
            if mirror is not None:
                reflected.setdefault(mirror.as_pointer(), []).extend(names)
                if source is not None:
                    reflection_sources.append((mirror.as_pointer(), source.as_pointer(), entry.base))
            continue
        if role == "MIRROR":
            mirror_objs.append((obj, entry.base, data, tuple(names)))
            continue
        _seen(entry, names, geometry, holdout)
        if role == "RECEIVER":
            tol = float(settings.planarity_tolerance)
            try:
                plane = world_plane(entry.base, data, tol, "Shadow receiver")
            except SceneError as exc:
                if not skip_bad:
                    raise
                warnings.append(str(exc))
                continue
            model = str(getattr(settings, "shadow_model", "CLASSIC"))
            two_sided = not any(meshes[n].material.cull_backfaces for n in names)
            receivers.extend(ReceiverSpec(n, plane, tuple(names), model=model, two_sided=two_sided) for n in names)
            if rig_collection_of(obj, scene) is not None:
                rigged_receivers[entry.base] = (*(float(c) for c in settings.shadow_color),
                                                float(settings.shadow_opacity))  # type: ignore[assignment]
                rig_lifts[entry.base] = float(settings.shadow_offset)
        if (settings is None or settings.cast_shadow) and bool(getattr(obj, "visible_shadow", True)):
            casters.extend(names)
    # A rigged receiver shows its rig's shadows (each part the shadows of the whole object).
    owner = {n: name for name, parts in objects.items() for n in parts}
    shadows_of = {base_of[r]: {base_of[light]: parts for light, parts in by_light.items() if light in base_of}
                  for r, by_light in rig_shadows.items() if r in base_of}
    eye = camera_eye(scene, depsgraph)
    receivers = [
        replace(r, shadows={light: tuple(parts) for light, parts in shadows_of.get(owner[r.mesh], {}).items()},
                color=rigged_receivers[owner[r.mesh]], lift=rig_lifts[owner[r.mesh]], relief_eye=eye)
        if owner.get(r.mesh) in rigged_receivers else r
        for r in receivers
    ]
    receiver_parts = {r.mesh for r in receivers}
    for mirror_ptr, source_ptr, reflection_name in reflection_sources:
        source_name = base_of.get(source_ptr)
        if source_name is None:
            continue
        # Part k of a reflection is part k of its source (the same material slots).
        if not objects[reflection_name]:
            cut_sources.setdefault(mirror_ptr, []).extend(objects.get(source_name, ()))
        for part, source_part in zip(objects[reflection_name], objects.get(source_name, ()), strict=False):
            if part_slot[part] != part_slot[source_part]:
                continue
            reflected_sources.setdefault(mirror_ptr, {})[part] = source_part
            if source_part in receiver_parts:
                reflected_receivers.setdefault(mirror_ptr, {})[source_part] = part
    mirrors: list[MirrorSpec] = []
    mirror_names: list[str] = []
    for obj, base, data, part_names in sorted(mirror_objs, key=lambda item: _mirror_order(item[0])):
        settings = obj.stencil_passes
        try:
            plane = world_plane(base, data, float(settings.planarity_tolerance), "Mirror")
        except SceneError as exc:
            if not skip_bad:
                raise
            warnings.append(str(exc))
            continue
        rigged = rig_collection_of(obj, scene) is not None
        two_sided = bool(getattr(settings, "mirror_two_sided", False))
        for n in part_names:
            if rigged:
                mirrors.append(MirrorSpec(n, plane, float(settings.mirror_alpha), sources=(),
                                          reflected=tuple(reflected.get(obj.as_pointer(), ())),
                                          reflected_receivers=reflected_receivers.get(obj.as_pointer(), {}),
                                          reflected_sources=reflected_sources.get(obj.as_pointer(), {}),
                                          cut_sources=tuple(cut_sources.get(obj.as_pointer(), ())),
                                          two_sided=two_sided, tint=mirror_tints.get(n)))
            else:
                mirrors.append(MirrorSpec(n, plane, float(settings.mirror_alpha), two_sided=two_sided,
                                          tint=mirror_tints.get(n)))
        mirror_names.append(base)
    world = scene.world
    # The ambient light is a setting of its own: the World's Viewport Display colour
    # (world.color), added as ambient · base colour (no occlusion); the background is
    # what Blender's renders show, the Background node's colour × strength.
    # No world: black, and no ambient light (as Cycles: nothing lights the scene but its lights).
    ambient = tuple(float(c) for c in world.color) if world is not None else (0.0, 0.0, 0.0)
    runtime.evict_missing({o.name for o in bpy.data.objects})
    camera = camera if camera is not None else camera_data(scene, depsgraph, width, height)
    colour, sky_material = world_background(world, ambient, warnings)
    background = (*colour, 1.0)
    sky = None
    if sky_material is not None:
        clip_end = float(scene.camera.data.clip_end) if scene.camera is not None and scene.camera.type == "CAMERA" \
            else 1000.0
        sky = sky_mesh(sky_material, camera, clip_end)
        meshes[sky.name] = sky
    projection = np.asarray(camera.projection, dtype=np.float64)
    pixel = 0.5 * (2.0 / (abs(projection[0, 0]) * max(width, 1)) + 2.0 / (abs(projection[1, 1]) * max(height, 1)))
    pure = SceneData(meshes, lights, camera, ambient, background,  # type: ignore[arg-type]
                     sky.name if sky is not None else None, pixel)
    # A material whose surface is a Holdout shader holds out as the object's setting does.
    holdout += [n for n in geometry if n in meshes and meshes[n].material.holdout and n not in holdout]
    return ExtractedScene(pure, tuple(geometry), mirrors, tuple(casters), receivers, objects, mirror_names, warnings,
                          tuple(holdout))
