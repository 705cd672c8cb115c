"""Small procedural meshes and the classic mirror/shadow scene, as pure data.

Used by the tests and benchmarks so they do not need Blender; the Blender sample scene
(`samples/classic_scene.py`) has the same layout. Z is up, units are metres, triangles
are counter-clockwise seen from outside (Blender's convention).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from .matrices import plane_from_point_normal
from .passes import MirrorSpec, ReceiverSpec, look_at, perspective_projection
from .shading import Camera, Light, Material, MeshData, SceneData, is_closed

FloatArray = npt.NDArray[np.float64]

__all__ = ["ClassicLayout", "box", "classic_scene", "quad", "uv_sphere"]


def quad(corner: npt.ArrayLike, u: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
    """Two triangles of the parallelogram corner, corner+u, corner+u+v, corner+v (normal u×v)."""
    c, a, b = (np.asarray(x, dtype=np.float64) for x in (corner, u, v))
    return np.array([[c, c + a, c + a + b], [c, c + a + b, c + b]])


def box(center: npt.ArrayLike, size: npt.ArrayLike) -> FloatArray:
    """An axis-aligned box: 12 triangles, outward normals, corners shared exactly."""
    c = np.asarray(center, dtype=np.float64)
    h = np.asarray(size, dtype=np.float64) / 2
    corners = np.array([[c[i] + (h[i] if (k >> i) & 1 else -h[i]) for i in range(3)] for k in range(8)])
    # Corner k has x, y, z bits (k & 1, k & 2, k & 4); faces counter-clockwise from outside.
    faces = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    tris = [(a, b, cc) for a, b, cc, d in faces] + [(a, cc, d) for a, b, cc, d in faces]
    return np.asarray(corners[np.array(tris)], dtype=np.float64)


def uv_sphere(
    center: npt.ArrayLike, radius: float, segments: int = 32, rings: int = 16
) -> tuple[FloatArray, FloatArray]:
    """A UV sphere: triangles (T, 3, 3) and smooth corner normals (T, 3, 3)."""
    c = np.asarray(center, dtype=np.float64)
    theta = np.linspace(0, np.pi, rings + 1)
    phi = np.linspace(0, 2 * np.pi, segments + 1)
    st, ct = np.sin(theta)[:, None], np.cos(theta)[:, None]
    n = np.stack([st * np.cos(phi)[None, :], st * np.sin(phi)[None, :], np.broadcast_to(ct, (rings + 1, segments + 1))], axis=-1)
    # Exact seam and poles, so the surface is closed by vertex position.
    n[:, -1] = n[:, 0]
    n[0] = (0.0, 0.0, 1.0)
    n[-1] = (0.0, 0.0, -1.0)
    a = n[:-1, :-1]
    b = n[1:, :-1]
    cc = n[1:, 1:]
    d = n[:-1, 1:]
    tri_n = np.concatenate([np.stack([a, b, cc], axis=2).reshape(-1, 3, 3), np.stack([a, cc, d], axis=2).reshape(-1, 3, 3)])
    # Drop the degenerate triangles at the poles.
    p = tri_n
    area = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    tri_n = tri_n[area > 1e-12]
    return c + radius * tri_n, tri_n


def closed_by_position(triangles: FloatArray) -> bool:
    """``is_closed`` for triangles given by positions (vertices identified exactly)."""
    _, ids = np.unique(np.asarray(triangles).reshape(-1, 3), axis=0, return_inverse=True)
    return is_closed(ids.reshape(-1, 3))


class ClassicLayout:
    """Names of the classic scene's parts, for building pass sequences."""

    opaque = ("floor", "wall", "object")
    casters = ("object",)
    mirror = "mirror"
    receiver = "floor"


def classic_scene(
    width: int, height: int, sphere_segments: int = 48, sphere_rings: int = 24
) -> tuple[SceneData, tuple[str, ...], list[MirrorSpec], tuple[str, ...], list[ReceiverSpec]]:
    """Floor, a back wall with a mirror, a sphere on a pedestal, one sun.

    Returns (scene, opaque geometry, mirrors, casters, receivers).
    """
    floor = quad((-4, -4, 0), (8, 0, 0), (0, 8, 0))
    wall = quad((-4, 2, 0), (8, 0, 0), (0, 0, 3))  # faces -y
    mirror = quad((-1.5, 1.98, 0.5), (3, 0, 0), (0, 0, 2))
    sphere, sphere_n = uv_sphere((0.3, 0.0, 1.1), 0.5, sphere_segments, sphere_rings)
    pedestal = box((0.3, 0.0, 0.3), (0.5, 0.5, 0.6))
    obj_tris = np.concatenate([sphere, pedestal])
    ped_n = np.repeat(
        (np.cross(pedestal[:, 1] - pedestal[:, 0], pedestal[:, 2] - pedestal[:, 0])
         / np.linalg.norm(np.cross(pedestal[:, 1] - pedestal[:, 0], pedestal[:, 2] - pedestal[:, 0]), axis=1, keepdims=True))[:, None, :],
        3, axis=1,
    )
    obj_n = np.concatenate([sphere_n, ped_n])
    meshes = {
        "floor": MeshData("floor", floor, material=Material((0.55, 0.5, 0.45, 1.0), 0.1, 16)),
        "wall": MeshData("wall", wall, material=Material((0.35, 0.45, 0.6, 1.0), 0.05, 8)),
        "mirror": MeshData("mirror", mirror, material=Material((0.7, 0.8, 0.9, 0.3), 0.5, 64)),
        "object": MeshData("object", obj_tris, obj_n, Material((0.8, 0.25, 0.2, 1.0), 0.6, 48),
                           closed=closed_by_position(sphere) and closed_by_position(pedestal)),
    }
    sun = Light("sun", "SUN", (-0.4, -0.5, 1.0, 0.0), (1.0, 0.97, 0.9), 1.0)
    view = look_at((2.2, -5.5, 2.6), (0.0, 0.8, 1.0))
    projection = perspective_projection(np.radians(50), width / height, 0.1, 50.0)
    scene = SceneData(meshes, [sun], Camera(view, projection))
    mirrors = [MirrorSpec("mirror", plane_from_point_normal((0, 1.98, 0), (0, -1, 0)), 0.3)]
    receivers = [ReceiverSpec("floor", plane_from_point_normal((0, 0, 0), (0, 0, 1)))]
    return scene, ClassicLayout.opaque, mirrors, ClassicLayout.casters, receivers
