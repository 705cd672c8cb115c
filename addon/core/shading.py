"""Scene data and Blinn-Phong shading, computed once per vertex for both executors.

Shading happens on the CPU in numpy and is handed to a device as per-vertex colours,
so the reference device and the GPU executor shade identically by construction.
Positions are world space (scene units, metres in Blender); light vectors follow
``matrices.shadow_matrix``: (x, y, z, 0) points toward a sun, (x, y, z, 1) is a position.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

__all__ = ["Material", "MeshData", "Light", "Camera", "SceneData", "shade", "transform_light"]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Material:
    """Linear RGBA base colour, a specular weight 0..1 and a Blinn-Phong exponent."""

    base_color: tuple[float, float, float, float] = (0.8, 0.8, 0.8, 1.0)
    specular: float = 0.25
    shininess: float = 32.0


@dataclass(eq=False)
class MeshData:
    """World-space triangles ``(T, 3, 3)`` with optional corner normals ``(T, 3, 3)``.

    Without normals, every corner gets its face normal (flat shading); face normals
    follow the counter-clockwise winding (right-hand rule), as in Blender.
    """

    name: str
    triangles: FloatArray
    normals: FloatArray | None = None
    material: Material = field(default_factory=Material)

    def __post_init__(self) -> None:
        self.triangles = np.asarray(self.triangles, dtype=np.float64).reshape(-1, 3, 3)
        if self.normals is not None:
            self.normals = np.asarray(self.normals, dtype=np.float64).reshape(-1, 3, 3)
            if self.normals.shape != self.triangles.shape:
                raise ValueError(f"mesh {self.name!r}: normals must match triangles in shape")
        if not np.all(np.isfinite(self.triangles)):
            raise ValueError(f"mesh {self.name!r} has a non-finite vertex")

    def corner_normals(self) -> FloatArray:
        if self.normals is not None:
            return self.normals
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        n = n / np.where(length > 0, length, 1.0)
        return np.repeat(n[:, None, :], 3, axis=1)


@dataclass(frozen=True)
class Light:
    """A light for shading and shadows.

    ``vector``: (dir toward light, 0) for SUN, (position, 1) otherwise. ``direction``
    is the direction a SPOT shines along (travel direction); ``spot_size`` its full cone
    angle in radians and ``spot_blend`` 0..1 the soft fraction of the cone edge. POINT and
    SPOT fall off with the inverse square of the distance; ``intensity`` is in the
    units that make a SUN of intensity 1 give full diffuse.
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
        if self.kind not in ("SUN", "POINT", "SPOT"):
            raise ValueError(f"light {self.name!r}: kind must be SUN, POINT or SPOT")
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
    return Light(
        light.name, light.kind, tuple(float(x) for x in v), light.color, light.intensity,
        tuple(float(x) for x in d), light.spot_size, light.spot_blend, light.casts_shadow,
    )  # type: ignore[arg-type]


@dataclass(frozen=True)
class Camera:
    """``view`` (world → camera) and ``projection`` (camera → D3D clip, z in [0, w])."""

    view: FloatArray
    projection: FloatArray

    @property
    def view_projection(self) -> FloatArray:
        return np.asarray(self.projection, dtype=np.float64) @ np.asarray(self.view, dtype=np.float64)

    @property
    def position(self) -> FloatArray:
        return np.asarray(np.linalg.inv(np.asarray(self.view, dtype=np.float64))[:3, 3])


@dataclass(eq=False)
class SceneData:
    """Everything a pass sequence draws: meshes by name, lights, a camera, ambient light."""

    meshes: dict[str, MeshData]
    lights: list[Light]
    camera: Camera
    ambient: tuple[float, float, float] = (0.15, 0.15, 0.17)
    background: tuple[float, float, float, float] = (0.05, 0.05, 0.06, 1.0)


def shade(
    positions: FloatArray,
    normals: FloatArray,
    material: Material,
    lights: list[Light],
    eye: FloatArray,
    ambient: tuple[float, float, float],
) -> FloatArray:
    """Blinn-Phong colour (linear RGBA) at ``positions`` (..., 3) with unit ``normals``.

    ambient*base + sum over lights of (base*max(n.l, 0) + specular*max(n.h, 0)^shininess)
    * light colour * intensity * falloff; alpha is the material's.
    """
    p = np.asarray(positions, dtype=np.float64)
    n = np.asarray(normals, dtype=np.float64)
    base = np.asarray(material.base_color[:3], dtype=np.float64)
    rgb = np.broadcast_to(np.asarray(ambient) * base, p.shape).copy()
    to_eye = np.asarray(eye, dtype=np.float64) - p
    to_eye /= np.maximum(np.linalg.norm(to_eye, axis=-1, keepdims=True), 1e-12)
    for light in lights:
        v = np.asarray(light.vector, dtype=np.float64)
        if light.kind == "SUN":
            to_light = np.broadcast_to(v[:3] / np.linalg.norm(v[:3]), p.shape)
            falloff = np.ones(p.shape[:-1])
        else:
            delta = v[:3] - p
            dist2 = np.maximum(np.sum(delta * delta, axis=-1), 1e-12)
            to_light = delta / np.sqrt(dist2)[..., None]
            falloff = 1.0 / dist2
            if light.kind == "SPOT":
                axis = np.asarray(light.direction, dtype=np.float64)
                axis = axis / np.linalg.norm(axis)
                cos_angle = -np.sum(to_light * axis, axis=-1)
                outer = np.cos(light.spot_size / 2)
                inner = np.cos(light.spot_size / 2 * (1 - light.spot_blend))
                t = np.clip((cos_angle - outer) / max(inner - outer, 1e-9), 0.0, 1.0)
                falloff = falloff * t * t * (3 - 2 * t)
        ndotl = np.sum(n * to_light, axis=-1)
        diffuse = np.maximum(ndotl, 0.0)
        half = to_light + to_eye
        half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-12)
        ndoth = np.maximum(np.sum(n * half, axis=-1), 0.0)
        spec = np.where(ndotl > 0, ndoth**material.shininess, 0.0) * material.specular
        strength = (light.intensity * falloff)[..., None] * np.asarray(light.color)
        rgb += strength * (diffuse[..., None] * base + spec[..., None])
    alpha = np.full(p.shape[:-1] + (1,), material.base_color[3])
    return np.concatenate([rgb, alpha], axis=-1)
