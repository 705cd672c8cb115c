"""Scene data and the shading model: Lambert diffuse plus a Blinn-Phong highlight,
evaluated per pixel (the reference device's pixel shader calls ``shade`` on
interpolated world positions, normals and UVs; the GPU executor runs the same formulas
in float32 in its fragment shader).

Units are Blender's, so that a white diffuse surface matches Cycles' direct light:
``Light.intensity`` is scaled so that radiance = albedo · intensity · cos θ · falloff
(a SUN of strength E W/m² has intensity E/π; a POINT or SPOT of power P W has P/(4π²)
with falloff 1/d²; an AREA light of power P has P/π² with falloff cos θ_light/d²).
Positions are world space (scene units, metres in Blender); light vectors follow
``matrices.shadow_matrix``: (x, y, z, 0) points toward a sun, (x, y, z, 1) is a position.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import numpy.typing as npt

from .material_graph import RAY_PARTS, RAY_STATE_SIZE, Graph, evaluate

__all__ = [
    "LIGHT_PATH_OUTPUTS", "Camera", "IndexedMesh", "Light", "Material", "MeshData", "SceneData", "Texture",
    "corner_attributes", "ggx_albedo", "ggx_highlight", "is_closed", "ray_state", "shade", "spot_cone",
    "transform_light", "vertex_attributes",
]

FloatArray = npt.NDArray[np.float64]


# ``MeshData.object_info``: colour (RGBA), location (xyz), random, pass index, 0 × 3.
OBJECT_INFO_SIZE = 12
OBJECT_INFO_FIELDS = {"Color": (0, 3), "Alpha": (3, 1), "Location": (4, 3), "Random": (7, 1), "Object Index": (8, 1)}

# A Light Path node's outputs as the ray that sees a surface: a camera ray, or inside a
# mirror (``DrawPass.level`` > 0) the glossy, singular reflection ray Cycles traces off a
# perfect mirror, one bounce per level. "camera": 1 for camera rays; "mirror": 1 for
# reflections; "depth": the level; "length": Ray Length (``ray_state``); "zero": no such
# ray here (no shadow, diffuse, transmission or volume rays are traced; a surface behind
# a transparent one is drawn as seen directly, Transparent Depth 0).
LIGHT_PATH_OUTPUTS = {
    "Is Camera Ray": "camera", "Is Shadow Ray": "zero", "Is Diffuse Ray": "zero", "Is Glossy Ray": "mirror",
    "Is Singular Ray": "mirror", "Is Reflection Ray": "mirror", "Is Transmission Ray": "zero",
    "Is Volume Scatter Ray": "zero", "Ray Length": "length", "Ray Depth": "depth", "Diffuse Depth": "zero",
    "Glossy Depth": "depth", "Transparent Depth": "zero", "Transmission Depth": "zero", "Portal Depth": "zero",
}

def ray_state(camera: Camera, level: int, plane: FloatArray | None,
              light_matrix: FloatArray | None = None) -> FloatArray:
    """What a graph reads of a pass's rays (``RAY_STATE_SIZE`` floats, 15 rows): the plane
    they last left (``DrawPass.ray_plane``, zero for camera rays); (level, the camera's
    clip start, 1 for a reflection, 0); the camera's axis as a row, whose dot with (p, 1)
    is p's depth in front of the camera; and (rows 3-6, row-major) the map from the
    pass's world to the real one, where Cycles' rays meet the surface: inside a mirror
    the inverse of the pass's ``light_matrix`` (orthogonal), else the identity
    (``material_graph`` "real_pos", "real_dir"); then (rows 7-10 and 11-14, row-major) the
    camera's view (world to camera) and view-projection (world to D3D clip space).

    Ray Length as Cycles measures it: a camera ray starts on the near clip plane (at
    clip start / cos θ along it: ``camera_sample_perspective``), so it is
    |p − eye| · (1 − clip start / depth), or depth − clip start for an orthographic
    camera; a reflected ray starts on its mirror: the part of the straight line from the
    eye to the mirrored point beyond ``plane``."""
    projection = np.asarray(camera.projection, dtype=np.float64)
    near = float(projection[2, 3] / projection[2, 2]) if projection[2, 2] != 0.0 else 0.0  # D3D z in [0, w]
    reflected = plane is not None and level > 0
    view = np.asarray(camera.view, dtype=np.float64)
    parts = {
        "plane": plane if reflected else np.zeros(4),
        "info": (float(level), near, 1.0 if reflected else 0.0, 0.0),
        "axis": -view[2],  # the camera looks along −Z
        "real": np.linalg.inv(np.asarray(light_matrix, dtype=np.float64)) if level > 0 and light_matrix is not None
        else np.eye(4),
        "view": view,
        "clip": np.asarray(camera.view_projection, dtype=np.float64),
    }
    out = np.zeros(RAY_STATE_SIZE)
    for name, (start, shape) in RAY_PARTS.items():
        out[start:start + int(np.prod(shape))] = np.asarray(parts[name], dtype=np.float64).reshape(-1)
    return out


@dataclass(frozen=True, eq=False)
class Texture:
    """A base-colour image: ``texels`` (H, W, 4) float32, scene-linear RGBA, row 0 = the
    image's bottom row (Blender's and OpenGL's order, v = 0 at the bottom). Sampled
    bilinearly between texel centres ((i + 0.5) / W), wrapping around (Repeat)."""

    texels: npt.NDArray[np.float32]

    def sample(self, uv: FloatArray) -> FloatArray:
        """Bilinear samples (M, 4) at texture coordinates ``uv`` (M, 2)."""
        h, w = self.texels.shape[:2]
        x = np.asarray(uv[:, 0], dtype=np.float64) * w - 0.5
        y = np.asarray(uv[:, 1], dtype=np.float64) * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        i0, j0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
        i1, j1 = (i0 + 1) % w, (j0 + 1) % h
        t = self.texels.astype(np.float64)
        top = t[j0, i0] * (1 - fx) + t[j0, i1] * fx
        bottom = t[j1, i0] * (1 - fx) + t[j1, i1] * fx
        return np.asarray(top * (1 - fy) + bottom * fy)


@dataclass(frozen=True)
class Material:
    """Linear RGBA base colour, a specular weight 0..1 and a Blinn-Phong exponent;
    ``texture`` (optional) replaces the base colour by its samples at the mesh's UVs
    (times ``base_color``'s alpha); ``cull_backfaces``: Blender's Backface Culling
    (off: both sides of a face show, lit from the side they face); ``emission``: light
    the surface emits (linear RGB, colour × strength), added unlit. ``graph``: a node
    graph evaluated per pixel (``material_graph``) that gives the diffuse colour, alpha,
    emission and highlight colour instead of ``base_color``, ``emission`` and
    ``specular`` (the Blinn-Phong exponent stays ``shininess``)."""

    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    specular: float = 0.25
    shininess: float = 32.0
    texture: Texture | None = None
    cull_backfaces: bool = True
    emission: tuple[float, float, float] = (0.0, 0.0, 0.0)  # emitted linear RGB (colour × strength), unlit
    graph: Graph | None = None
    # "GGX": the highlight is a GGX microfacet lobe of ``roughness`` with Schlick's
    # Fresnel from F0 = ``specular`` (or the graph's highlight colour), and the diffuse
    # under it keeps 1 − its directional albedo (``ggx_albedo``), as Cycles' Principled
    # BSDF layers them; "BLINN_PHONG": ``specular`` · (n·h)^``shininess``.
    model: str = "BLINN_PHONG"
    roughness: float = 0.5
    # Where a graph's normal differs from the smooth one, how the light is softened near
    # the terminator, as Cycles does (``bump_shadowing``): "GGX" (the material's Bump Map
    # Correction on), "GGX_OFF" (off).
    bump_shadowing: str = "GGX"
    # A Holdout shader as the whole surface: a transparent hole (alpha 0) where it is the
    # nearest surface the camera sees, as Cycles (``passes.holdout_pass``).
    holdout: bool = False


BUMP_SHADOWING = ("GGX_OFF", "GGX")  # (their codes on the GPU: the index)


def bump_shadowing(smooth: FloatArray, normal: FloatArray, to_light: FloatArray,
                   model: str = "GGX") -> tuple[FloatArray, FloatArray]:
    """Cycles' bump_shadowing_term for a light direction (M, 3) and a shading normal that
    a graph moved away from the ``smooth`` one: (the diffuse factor, the glossy factor).
    "GGX": both 0 where the light is on the other side of the smooth surface than the
    normal says, the diffuse softened by Smith's GGX masking of the light over the
    normal's deviation (alpha² = tan² / 8); "GGX_OFF": that test only."""
    cos_si = np.einsum("ij,ij->i", smooth, to_light)
    cos_sn = np.einsum("ij,ij->i", smooth, normal)
    cos_ni = np.einsum("ij,ij->i", normal, to_light)
    same = np.all(smooth == normal, axis=1)
    wrong = (cos_si * cos_sn * cos_ni < 0.0) & ~same
    glossy = np.where(wrong, 0.0, 1.0)
    if model == "GGX_OFF":
        return glossy, glossy
    ci, cd = np.abs(cos_si), np.abs(cos_sn)
    with np.errstate(divide="ignore", invalid="ignore"):
        a2 = np.clip(0.125 * (1.0 / (cd * cd) - 1.0), 0.0, 1.0)
        g = 2.0 / (1.0 + np.sqrt(1.0 + a2 * (1.0 - ci * ci) / (ci * ci)))
    g = np.where((cd >= 1.0) | (ci >= 1.0) | same, 1.0, np.where(ci < 1e-6, 0.0, g))
    return np.where(wrong, 0.0, g), glossy


@dataclass(eq=False)
class IndexedMesh:
    """The same triangles sharing corners: ``vertices`` (V, 3), ``normals`` (V, 3),
    ``indices`` (T, 3) int32 with ``vertices[indices] == triangles``. Lets a GPU shade
    each distinct corner once."""

    vertices: FloatArray
    normals: FloatArray
    indices: npt.NDArray[np.int32]
    uvs: FloatArray | None = None  # (V, 2) texture coordinates, when the mesh has a UV map
    # (base, t): this mesh is ``base`` moved by the affine 4x4 ``t`` (vertices = t · base
    # vertices, normals carried by t's normal matrix, the same indices): a device that
    # holds ``base`` may draw it with t instead of taking these arrays anew.
    placed: tuple[IndexedMesh, FloatArray] | None = None
    # Per-vertex attributes a material graph reads, by name (``material_graph``): (V, 4).
    extras: dict[str, FloatArray] | None = None

    @cached_property
    def bounding_corners(self) -> FloatArray:
        """As ``MeshData.bounding_corners``."""
        return _box_corners(self.vertices)

    @cached_property
    def closed_outward(self) -> bool:
        """Whether these triangles alone form closed surfaces (``is_closed``, on shared
        positions) enclosing a positive volume: counter-clockwise seen from outside. A
        rigid move keeps it (``placed``)."""
        if self.placed is not None:
            return self.placed[0].closed_outward
        v = self.vertices
        i = self.indices
        # Corners split by normals or UVs still share positions: close over positions.
        _, position_id = np.unique(v, axis=0, return_inverse=True)
        if not is_closed(position_id.ravel()[i]):
            return False
        return _signed_volume(v[i[:, 0]], v[i[:, 1]], v[i[:, 2]]) > 0.0


def _signed_volume(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """Six times the signed volume the triangles (a, b, c) enclose with the origin."""
    return float(np.einsum("ij,ij->", a, np.cross(b, c)))


def _box_corners(points: FloatArray) -> FloatArray:
    lo, hi = points.min(axis=0), points.max(axis=0)
    bits = (np.arange(8)[:, None] >> np.arange(3)) & 1
    return np.concatenate([np.where(bits == 1, hi, lo), np.ones((8, 1))], axis=1)


@dataclass(eq=False)
class MeshData:
    """World-space triangles ``(T, 3, 3)`` with optional corner normals ``(T, 3, 3)``.

    Without normals, every corner gets its face normal (flat shading); face normals
    follow the counter-clockwise winding (right-hand rule), as in Blender. ``indexed``
    optionally holds the same geometry with shared corners (see ``IndexedMesh``).
    """

    name: str
    triangles: FloatArray  # None with ``indexed``: made from it on first use (a GPU never needs it)
    normals: FloatArray | None = None
    material: Material = field(default_factory=Material)
    indexed: IndexedMesh | None = None
    closed: bool = False  # a watertight, consistently wound surface (see is_closed)
    uvs: FloatArray | None = None  # (T, 3, 2) texture coordinates per corner
    extras: dict[str, FloatArray] | None = None  # per-corner graph attributes by name: (T, 3, 4)
    # The linear part of its object's world matrix (3, 3), for an Object-space displacement
    # (a rig reflection's: R · its source's); None: the identity.
    object_linear: FloatArray | None = None
    # Its object's Object Info (``OBJECT_INFO``: colour RGBA, location, random, pass
    # index; a rig reflection's are its source's); None: zeros.
    object_info: FloatArray | None = None
    # The values (4 each, MAX_OBJECT_ATTRIBUTES slots) of its material graph's
    # ``object_attributes``, looked up on its object as Cycles does; None: zeros.
    object_attributes: FloatArray | None = None

    def __post_init__(self) -> None:
        lazy = self.__dict__.get("_triangles") is None
        if lazy and self.indexed is None:
            raise ValueError(f"mesh {self.name!r}: give triangles, or an indexed mesh to make them from")
        if self.uvs is not None:
            self.uvs = np.asarray(self.uvs, dtype=np.float64).reshape(-1, 3, 2)
        if lazy:
            # Triangles and corner normals both from the indexed mesh, when first asked for.
            if not np.all(np.isfinite(self.indexed.vertices)):  # type: ignore[union-attr]
                raise ValueError(f"mesh {self.name!r} has a non-finite vertex")
            return
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3, 3)
            if self.normals.shape != self.triangles.shape:
                raise ValueError(f"mesh {self.name!r}: normals must match triangles in shape")
        if not np.all(np.isfinite(self.triangles)):
            raise ValueError(f"mesh {self.name!r} has a non-finite vertex")

    @property
    def triangle_count(self) -> int:
        """The number of triangles, without making them."""
        t = self.__dict__.get("_triangles")
        if t is None and self.indexed is not None:
            return int(self.indexed.indices.shape[0])
        return int(self.triangles.shape[0])

    @cached_property
    def bounding_corners(self) -> FloatArray:
        """The 8 corners of the axis-aligned bounding box, homogeneous (8, 4): every
        point of the mesh is a convex combination of them."""
        if self.indexed is not None:
            return self.indexed.bounding_corners  # kept across frames with the mesh cache
        return _box_corners(self.triangles.reshape(-1, 3))

    @cached_property
    def closed_outward(self) -> bool:
        """Closed (``closed``, or these triangles themselves) and outward-wound."""
        if self.indexed is not None:
            return self.indexed.closed_outward
        t = self.triangles
        return self.closed and _signed_volume(t[:, 0], t[:, 1], t[:, 2]) > 0.0

    def corner_normals(self) -> FloatArray:
        if self.normals is not None:
            return self.normals
        if self.__dict__.get("_lazy") and self.indexed is not None:
            normals = np.asarray(self.indexed.normals[self.indexed.indices])
            self.normals = normals
            return normals
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = n / np.where(length > 0, length, 1.0)
        return np.repeat(n[:, None, :], 3, axis=1)


def _get_triangles(self: MeshData) -> FloatArray:
    t = self.__dict__.get("_triangles")
    if t is None:
        ix = self.indexed
        t = np.asarray(ix.vertices[ix.indices]) if ix is not None else np.zeros((0, 3, 3))
        self.__dict__["_triangles"] = t
    return t


def _set_triangles(self: MeshData, value: npt.ArrayLike | None) -> None:
    if value is None:
        self.__dict__["_triangles"] = None
        self.__dict__["_lazy"] = True  # normals too come from the indexed mesh
    else:
        self.__dict__["_triangles"] = np.asarray(value, dtype=np.float64).reshape(-1, 3, 3)


# ``triangles`` as a property over the dataclass field: None given with ``indexed`` is
# made on first use (the dataclass __init__ assigns through the setter).
MeshData.triangles = property(_get_triangles, _set_triangles)  # type: ignore[assignment]


def _fallback_attribute(name: str, points: FloatArray, uvs: FloatArray | None) -> FloatArray:
    """An attribute a mesh does not carry, at ``points`` (..., 3): ``uv`` from the UVs
    (u, v, 0, 1), ``object`` the positions, ``generated`` the positions in their bounding
    box (0..1); 0 otherwise."""
    value = np.zeros(points.shape[:-1] + (4,))
    value[..., 3] = 1.0
    if name == "uv" or name.startswith("uv:"):
        if uvs is not None:
            value[..., :2] = uvs
    elif name == "object":
        value[..., :3] = points
    elif name == "generated" and points.size:
        flat = points.reshape(-1, 3)
        lo, hi = flat.min(axis=0), flat.max(axis=0)
        value[..., :3] = np.where(hi > lo, (points - lo) / np.where(hi > lo, hi - lo, 1.0), 0.5)
    else:
        value[..., 3] = 0.0
    return value


def vertex_attributes(mesh: IndexedMesh, names: tuple[str, ...]) -> FloatArray:
    """The per-vertex values (V, 4 · len(names)) of the attributes a material graph
    reads (``IndexedMesh.extras``, else as ``corner_attributes``)."""
    parts = []
    for name in names:
        if mesh.extras is not None and name in mesh.extras:
            parts.append(np.asarray(mesh.extras[name], dtype=np.float64).reshape(-1, 4))
        else:
            parts.append(_fallback_attribute(name, np.asarray(mesh.vertices, dtype=np.float64), mesh.uvs))
    return np.concatenate(parts, axis=1) if parts else np.zeros((mesh.vertices.shape[0], 0))


def corner_attributes(mesh: MeshData, names: tuple[str, ...]) -> FloatArray:
    """The per-corner values (T, 3, 4 · len(names)) of the attributes a material graph
    reads: the mesh's own (``extras``, per corner or, indexed, per vertex), else ``uv``
    from the UVs (u, v, 0, 1), ``object`` from the positions, ``generated`` from the
    positions in the bounding box (0..1), and 0 for an attribute the mesh lacks."""
    if mesh.indexed is not None and mesh.extras is None:
        return np.asarray(vertex_attributes(mesh.indexed, names)[mesh.indexed.indices])
    t = mesh.triangles
    parts = []
    for name in names:
        if mesh.extras is not None and name in mesh.extras:
            parts.append(np.asarray(mesh.extras[name], dtype=np.float64).reshape(t.shape[0], 3, 4))
        else:
            parts.append(_fallback_attribute(name, t, mesh.uvs))
    return np.concatenate(parts, axis=2) if parts else np.zeros(t.shape[:2] + (0,))


def is_closed(vertex_indices: npt.ArrayLike) -> bool:
    """True when triangles (T, 3) of vertex indices form closed, consistently oriented
    surfaces: every directed edge occurs once and its reverse occurs once too.

    A closed caster's shadow is covered entirely by its light-facing triangles, so its
    light-back-facing ones may be culled without changing a pixel.
    """
    tri = np.asarray(vertex_indices, dtype=np.int64).reshape(-1, 3)
    if tri.shape[0] == 0:
        return False
    start, end = tri.ravel(), np.roll(tri, -1, axis=1).ravel()
    if np.any(start == end):
        return False
    n = int(tri.max()) + 1
    forward = np.sort(start * n + end)
    if np.any(forward[1:] == forward[:-1]):
        return False  # an edge used twice the same way: non-manifold or flipped faces
    backward = np.sort(end * n + start)
    return bool(np.array_equal(forward, backward))


@dataclass(frozen=True)
class Light:
    """A light for shading and shadows.

    ``vector``: (dir toward light, 0) for SUN, (position, 1) otherwise. ``direction``
    is the direction a SPOT or AREA light shines along (travel direction); ``spot_size``
    a spot's full cone angle in radians and ``spot_blend`` 0..1 the soft part of its edge
    (``spot_cone``). POINT, SPOT and AREA fall off with the inverse square of the
    distance, AREA also with the cosine of the emission angle (a one-sided Lambertian
    emitter, seen from afar); ``intensity`` is in the units that make a SUN of
    intensity 1 give full diffuse (module docstring: Blender's units).
    """

    name: str
    kind: str
    vector: tuple[float, float, float, float]
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 1.0
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)
    spot_size: float = np.pi / 4
    spot_blend: float = 0.15
    casts_shadow: bool = True

    def __post_init__(self) -> None:
        if self.kind not in ("SUN", "POINT", "SPOT", "AREA"):
            raise ValueError(f"light {self.name!r}: kind must be SUN, POINT, SPOT or AREA")
        v = np.asarray(self.vector, dtype=np.float64)
        if v.shape != (4,) or not np.all(np.isfinite(v)):
            raise ValueError(f"light {self.name!r}: vector must be 4 finite numbers")
        if (self.kind == "SUN") != (v[3] == 0.0):
            raise ValueError(f"light {self.name!r}: a SUN has w = 0, other lights w = 1")


def transform_light(light: Light, matrix: FloatArray) -> Light:
    """``light`` carried by ``matrix`` (e.g. a reflection): vector and spot direction."""
    m = np.asarray(matrix, dtype=np.float64)
    v = m @ np.asarray(light.vector, dtype=np.float64)
    if light.kind != "SUN":
        v = v / v[3]
    d = m[:3, :3] @ np.asarray(light.direction, dtype=np.float64)
    vector = (float(v[0]), float(v[1]), float(v[2]), float(v[3]))
    direction = (float(d[0]), float(d[1]), float(d[2]))
    return Light(
        light.name, light.kind, vector, light.color, light.intensity,
        direction, light.spot_size, light.spot_blend, light.casts_shadow,
    )


@dataclass(frozen=True)
class Camera:
    """``view`` (world → camera) and ``projection`` (camera → D3D clip, z in [0, w])."""

    view: FloatArray
    projection: FloatArray

    # Computed once: every pass asks for them.
    @cached_property
    def view_projection(self) -> FloatArray:
        return np.asarray(self.projection, dtype=np.float64) @ np.asarray(self.view, dtype=np.float64)

    @cached_property
    def position(self) -> FloatArray:
        return np.asarray(np.linalg.inv(np.asarray(self.view, dtype=np.float64))[:3, 3])

    @cached_property
    def shading_eye(self) -> FloatArray:
        """Where the shading looks from, homogeneous: (position, 1), or for an
        orthographic camera (every ray parallel) the direction toward it, (backward, 0)."""
        projection = np.asarray(self.projection, dtype=np.float64)
        if np.allclose(projection[3], (0.0, 0.0, 0.0, 1.0)):
            back = np.linalg.inv(np.asarray(self.view, dtype=np.float64))[:3, 2]
            return np.array([*(back / np.linalg.norm(back)), 0.0])
        return np.array([*self.position, 1.0])


@dataclass(eq=False)
class SceneData:
    """Everything a pass sequence draws: meshes by name, lights, a camera, ambient light."""

    meshes: dict[str, MeshData]
    lights: list[Light]
    camera: Camera
    ambient: tuple[float, float, float] = (0.15, 0.15, 0.17)
    background: tuple[float, float, float, float] = (0.05, 0.05, 0.06, 1.0)
    # A world that varies across the sky: the mesh (a sphere around the eye whose
    # material's graph reads ``sky_dir``) drawn behind everything, at every mirror level.
    sky: str | None = None
    # A pixel's size at unit distance from the eye (an orthographic camera: in world
    # units), for the footprint a Bump node reads its height over, as Cycles' ray
    # differentials: 2 / (P[0][0] · width) of the frame's projection.
    pixel_size: float = 1e-3


def spot_cone(light: Light, to_light: FloatArray) -> FloatArray:
    """A spot's cone mask at points seen along unit vectors ``to_light`` (..., 3) (from
    the point toward the light), as Cycles has it: with c = cos(spot_size / 2) and the
    cosine x of the angle off the axis, smoothstep((x − c) / ((1 − c) · spot_blend)),
    0 outside the cone, a hard edge at blend 0."""
    axis = np.asarray(light.direction, dtype=np.float64)
    x = -(np.asarray(to_light, dtype=np.float64) @ (axis / np.linalg.norm(axis)))
    outer = np.cos(light.spot_size / 2)
    soft = (1.0 - outer) * light.spot_blend
    if soft <= 0.0:
        return np.asarray((x > outer).astype(np.float64))
    t = np.clip((x - outer) / soft, 0.0, 1.0)
    return np.asarray(t * t * (3 - 2 * t))


def ggx_albedo(f0: FloatArray | float, roughness: FloatArray | float, n_dot_v: FloatArray) -> FloatArray:
    """The directional albedo of a GGX lobe with Schlick's Fresnel from ``f0`` (the
    share of light its layer reflects, which the diffuse under it does not get): Karis'
    fit of the split-sum table (Unreal Engine 4, mobile), F90 = 1 unless F0 is 0 (a
    Specular IOR Level of 0 removes all reflection)."""
    rough = np.asarray(roughness, dtype=np.float64)[..., None]
    r = np.moveaxis(np.array([-1.0, -0.0275, -0.572, 0.022]) * rough + np.array([1.0, 0.0425, 1.04, -0.04]), -1, 0)
    a004 = np.minimum(r[0] * r[0], np.exp2(-9.28 * n_dot_v)) * r[0] + r[1]
    scale, bias = -1.04 * a004 + r[2], 1.04 * a004 + r[3]
    f0 = np.asarray(f0, dtype=np.float64)
    f90 = np.clip(50.0 * f0, 0.0, 1.0)
    return np.asarray(f0 * scale + f90 * bias)


def ggx_highlight(n: FloatArray, to_eye: FloatArray, to_light: FloatArray, f0: FloatArray,
                  roughness: FloatArray | float) -> FloatArray:
    """π · D · G · F / (4 n·v) of a GGX lobe (α = roughness², height-correlated Smith
    masking, Schlick's Fresnel): what a light of intensity 1 (``shading`` units) adds
    through it, per RGB channel (f0 (M, 3) or (3,); roughness one or (M,))."""
    r = np.asarray(roughness, dtype=np.float64)
    alpha2 = np.maximum(r * r, 1e-3) ** 2
    h = to_eye + to_light
    h = h / np.maximum(np.sqrt(np.einsum("ij,ij->i", h, h)), 1e-12)[:, None]
    nh = np.clip(np.einsum("ij,ij->i", n, h), 0.0, 1.0)
    vh = np.clip(np.einsum("ij,ij->i", to_eye, h), 0.0, 1.0)
    nl = np.clip(np.einsum("ij,ij->i", n, to_light), 1e-4, 1.0)
    nv = np.clip(np.einsum("ij,ij->i", n, to_eye), 1e-4, 1.0)
    d = alpha2 / (np.pi * (nh * nh * (alpha2 - 1.0) + 1.0) ** 2)

    def smith(mu: FloatArray) -> FloatArray:
        return np.asarray(0.5 * (-1.0 + np.sqrt(1.0 + alpha2 * (1.0 - mu * mu) / (mu * mu))))

    g = 1.0 / (1.0 + smith(nl) + smith(nv))
    f0 = np.asarray(f0, dtype=np.float64)
    f90 = np.clip(50.0 * f0, 0.0, 1.0)
    fresnel = f0 + (f90 - f0) * ((1.0 - vh) ** 5)[:, None]
    return np.asarray(fresnel * (np.pi * d * g / (4.0 * nv))[:, None])


def _toward_eye(eye: FloatArray, p: FloatArray) -> FloatArray:
    """Unit vectors from points ``p`` (M, 3) toward ``eye``: (3,) a position, or (4,)
    homogeneous, w = 0 a direction (an orthographic view)."""
    e = np.asarray(eye, dtype=np.float64)
    to_eye = np.broadcast_to(e[:3], p.shape).copy() if e.shape == (4,) and e[3] == 0.0 else e[:3] - p
    return np.asarray(to_eye / np.maximum(np.sqrt(np.einsum("ij,ij->i", to_eye, to_eye)), 1e-12)[:, None])


def shade(
    positions: FloatArray,
    normals: FloatArray,
    material: Material,
    lights: list[Light],
    eye: FloatArray,
    ambient: tuple[float, float, float],
    uvs: FloatArray | None = None,
    front: npt.NDArray[np.bool_] | None = None,
    attributes: FloatArray | None = None,
    matrix: FloatArray | None = None,
    pixel_size: float = 1e-3,
    object_linear: FloatArray | None = None,
    object_info: FloatArray | None = None,
    object_attributes: FloatArray | None = None,
    ray: FloatArray | None = None,
) -> FloatArray:
    """Colour (linear RGBA) at ``positions`` (..., 3) with ``normals`` (normalised here).

    ambient·base + Σ lights (base·max(n·l, 0) + specular·max(n·h, 0)^shininess) · colour
    · intensity · falloff + emission; alpha is the material's. ``base`` is the texture's sample at
    ``uvs`` when the material has a texture and the mesh UVs. ``front`` False flips the
    normal (the back of a two-sided face is lit from the side it faces, as in Blender).
    With a ``material.graph``, base, alpha, emission and the highlight's colour are the
    graph's at each point (``attributes``: (..., 4 · k) the values of its attributes; for a
    graph with ``derivatives``, then the gradients (4 × 3 each) of its ``shifted``
    attributes and the geometric normal (3), as ``execution.draw_calls`` appends them;
    ``pixel_size``: ``SceneData.pixel_size``; ``ray``: the pass's ``ray_state``, for a
    Light Path).
    """
    shape = np.shape(positions)
    p = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    n = n / np.maximum(np.sqrt(np.einsum("ij,ij->i", n, n)), 1e-12)[:, None]
    if front is not None:
        n = np.where(np.asarray(front).reshape(-1, 1), n, -n)
    spec_rgb: FloatArray | None = None
    smooth: FloatArray | None = None  # the normal before a graph moved it
    emission: FloatArray = np.asarray(material.emission, dtype=np.float64)
    roughness: FloatArray | float = material.roughness
    if material.graph is not None:
        g = material.graph
        values = np.zeros((p.shape[0], 4 * len(g.attributes))) if attributes is None else (
            np.asarray(attributes, dtype=np.float64).reshape(p.shape[0], -1))
        k = len(g.attributes)
        inputs = {f"attr{i}": values[:, 4 * i:4 * i + 4] for i in range(k)}
        inputs["normal"], inputs["view"] = n, _toward_eye(eye, p)
        inputs["position"] = p
        inputs["eye"] = np.asarray(eye, dtype=np.float64)
        if ray is not None:
            inputs["ray"] = np.asarray(ray, dtype=np.float64)
        info = np.zeros(OBJECT_INFO_SIZE) if object_info is None else np.asarray(object_info, dtype=np.float64)
        inputs["object_info"] = info.reshape(1, -1)
        if object_attributes is not None:
            inputs["object_attrs"] = np.asarray(object_attributes, dtype=np.float64).reshape(1, -1)
        inputs["backfacing"] = np.zeros(p.shape[0]) if front is None else (~np.asarray(front).reshape(-1)).astype(float)
        if g.derivatives:
            at = 4 * k
            for i in g.shifted:
                inputs[f"grad{i}"] = values[:, at:at + 12].reshape(-1, 4, 3)
                at += 12
            ng = values[:, at:at + 3]
            ng = ng / np.maximum(np.linalg.norm(ng, axis=1, keepdims=True), 1e-30)
            # Toward the eye, as Cycles turns the geometric normal of a back face.
            inputs["ng"] = np.where((np.einsum("ij,ij->i", ng, inputs["view"]) < 0.0)[:, None], -ng, ng)
            e = np.asarray(eye, dtype=np.float64)
            inputs["footprint"] = (np.linalg.norm(p - e[:3], axis=1) * pixel_size if e.shape == (3,) or e[3] != 0.0
                                   else np.full(p.shape[0], pixel_size))
        # The camera ray's direction in the real world (``matrix``: this draw's, which
        # maps it into a mirror's world; its linear part is orthogonal).
        lin = np.eye(3) if matrix is None else np.asarray(matrix, dtype=np.float64)[:3, :3]
        inputs["sky_dir"] = -inputs["view"] @ lin
        # The object's linear map as this draw carries it (``material_graph`` "obj_dir").
        inputs["object_linear"] = lin @ (np.eye(3) if object_linear is None else np.asarray(object_linear, float))
        out = evaluate(g, inputs)
        base, alpha, emission, spec_rgb = out["diffuse"], out["alpha"], out["emission"], out["specular"]
        if "roughness" in out:
            roughness = np.clip(out["roughness"], 0.0, 1.0)
        if "normal" in out:
            smooth = n
            n = out["normal"] / np.maximum(np.linalg.norm(out["normal"], axis=1, keepdims=True), 1e-12)
    elif material.texture is not None and uvs is not None:
        sampled = material.texture.sample(np.asarray(uvs, dtype=np.float64).reshape(-1, 2))
        base = sampled[:, :3]
        alpha = sampled[:, 3] * material.base_color[3]
    else:
        base = np.broadcast_to(np.asarray(material.base_color[:3], dtype=np.float64), p.shape)
        alpha = np.full(p.shape[0], material.base_color[3])
    rgb = np.empty((p.shape[0], 4))
    to_eye = _toward_eye(eye, p)
    rgb[:, :3] = np.asarray(ambient) * base  # the ambient light: ambient × base colour
    rgb[:, 3] = alpha
    ggx = material.model == "GGX"
    if ggx:
        # The lights' diffuse under the highlight's layer gets what that layer does not reflect.
        nv = np.clip(np.einsum("ij,ij->i", n, to_eye), 1e-4, 1.0)
        base = base * (1.0 - ggx_albedo(material.specular, roughness, nv))[:, None]
        f0 = spec_rgb if spec_rgb is not None else np.full(3, material.specular)
    for light in lights:
        v = np.asarray(light.vector, dtype=np.float64)
        if light.kind == "SUN":
            direction = v[:3] / np.linalg.norm(v[:3])
            ndotl = n @ direction
            half = to_eye + direction
            falloff: FloatArray | float = 1.0
        else:
            to_light = v[:3] - p
            dist2 = np.maximum(np.einsum("ij,ij->i", to_light, to_light), 1e-12)
            to_light /= np.sqrt(dist2)[:, None]
            falloff = 1.0 / dist2
            if light.kind == "SPOT":
                falloff = falloff * spot_cone(light, to_light)
            elif light.kind == "AREA":
                axis = np.asarray(light.direction, dtype=np.float64)
                falloff = falloff * np.maximum(-(to_light @ (axis / np.linalg.norm(axis))), 0.0)
            ndotl = np.einsum("ij,ij->i", n, to_light)
            half = to_eye + to_light
        lit = ndotl > 0
        diffuse = np.where(lit, ndotl, 0.0)
        glossy: FloatArray | float = 1.0
        if smooth is not None:
            shadowing, glossy = bump_shadowing(smooth, n, np.broadcast_to(direction, p.shape) if light.kind == "SUN"
                                               else to_light, material.bump_shadowing)
            diffuse = diffuse * shadowing
        if ggx:
            strength = light.intensity * falloff * np.ones(p.shape[0])
            colour = np.asarray(light.color)
            rgb[:, :3] += colour * (strength * diffuse)[:, None] * base
            if np.any(lit):
                to_light_dir = np.broadcast_to(direction, p.shape) if light.kind == "SUN" else to_light
                lobe = ggx_highlight(n[lit], to_eye[lit], to_light_dir[lit], f0 if np.ndim(f0) == 1 else f0[lit],
                                     roughness if np.ndim(roughness) == 0 else np.asarray(roughness)[lit])
                rgb[lit, :3] += colour * (strength * glossy)[lit, None] * lobe
            continue
        spec = np.zeros_like(diffuse)
        weight = material.specular if spec_rgb is None else 1.0
        if weight > 0 and np.any(lit):
            h = half[lit]
            ndoth = np.einsum("ij,ij->i", n[lit], h) / np.maximum(np.sqrt(np.einsum("ij,ij->i", h, h)), 1e-12)
            spec[lit] = np.maximum(ndoth, 0.0) ** material.shininess * weight
        strength = light.intensity * falloff * np.ones(p.shape[0])
        colour = np.asarray(light.color)
        rgb[:, :3] += colour * (strength * diffuse)[:, None] * base
        highlight = (strength * spec * glossy)[:, None]
        rgb[:, :3] += colour * (highlight if spec_rgb is None else highlight * spec_rgb)
    rgb[:, :3] += emission
    return rgb.reshape(*shape[:-1], 4)
