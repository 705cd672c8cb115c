"""Planes, reflection and planar-shadow matrices.

A plane is a float64 array ``(a, b, c, d)`` with unit normal ``n = (a, b, c)``; a point
``p`` lies on it when ``n . p + d = 0`` and is in front of it when ``n . p + d > 0``.
All matrices use the column-vector convention (``M @ (x, y, z, 1)``), so they are the
transposes of DirectXMath's row-vector ``XMMatrixReflect`` and ``XMMatrixShadow``.
Lengths are in scene units (metres in Blender).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

ArrayLike = npt.ArrayLike
Float64Array = npt.NDArray[np.float64]

__all__ = [
    "NonPlanarError",
    "fit_plane",
    "normalize_plane",
    "plane_from_point_normal",
    "reflection_matrix",
    "shadow_matrix",
]

# Relative size below which a vector counts as zero (normals, light directions).
_DEGENERATE = 1e-12


class NonPlanarError(ValueError):
    """The points do not lie on one plane within the tolerance.

    ``deviation`` is the largest distance of a point from the best-fit plane (scene
    units) and ``index`` the index of that point.
    """

    def __init__(self, message: str, deviation: float, index: int, plane: Float64Array):
        super().__init__(message)
        self.deviation = deviation
        self.index = index
        self.plane = plane


def _finite_vector(value: ArrayLike, size: int, what: str) -> Float64Array:
    array = np.asarray(value, dtype=np.float64)
    if array.shape != (size,):
        raise ValueError(f"{what} must have {size} components, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{what} has a non-finite component: {array.tolist()}")
    return array


def plane_from_point_normal(point: ArrayLike, normal: ArrayLike) -> Float64Array:
    """The plane through ``point`` with the direction of ``normal`` (any length > 0)."""
    p = _finite_vector(point, 3, "point")
    n = _finite_vector(normal, 3, "normal")
    length = float(np.linalg.norm(n))
    if length <= _DEGENERATE:
        raise ValueError("normal is zero: a plane needs a direction")
    n = n / length
    return np.array([n[0], n[1], n[2], -float(n @ p)], dtype=np.float64)


def normalize_plane(plane: ArrayLike) -> Float64Array:
    """``plane`` scaled so that its normal has unit length; ValueError for a zero normal."""
    p = _finite_vector(plane, 4, "plane")
    length = float(np.linalg.norm(p[:3]))
    if length <= _DEGENERATE:
        raise ValueError("plane normal is zero")
    return p / length


def fit_plane(
    points: ArrayLike, tolerance: float = 1e-4, up: ArrayLike | None = None
) -> Float64Array:
    """Least-squares plane through ``points`` (N, 3), N >= 3.

    The normal is the direction of least variance (SVD of the centred points). Its sign
    follows ``up`` when given (``n . up >= 0``), else the largest component of the normal
    is made positive, so the result is deterministic. Raises ``NonPlanarError`` when a
    point is farther than ``tolerance`` from the plane and ``ValueError`` for fewer than
    three points, non-finite input or collinear points.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if pts.shape[0] < 3:
        raise ValueError(f"a plane needs at least 3 points, got {pts.shape[0]}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points contain a non-finite coordinate")
    centre = pts.mean(axis=0)
    centred = pts - centre
    _, singular, vt = np.linalg.svd(centred, full_matrices=False)
    scale = max(float(singular[0]), _DEGENERATE)
    if singular[1] <= 1e-9 * scale:
        raise ValueError("points are collinear (or all equal): they span no plane")
    normal = vt[2]
    if up is not None:
        up_v = _finite_vector(up, 3, "up")
        if float(normal @ up_v) < 0.0:
            normal = -normal
    elif normal[int(np.argmax(np.abs(normal)))] < 0.0:
        normal = -normal
    plane = plane_from_point_normal(centre, normal)
    deviations = np.abs(pts @ plane[:3] + plane[3])
    index = int(np.argmax(deviations))
    deviation = float(deviations[index])
    if deviation > tolerance:
        raise NonPlanarError(
            f"points are not planar: point {index} is {deviation * 1000:.3g} mm off the "
            f"best-fit plane (tolerance {tolerance * 1000:.3g} mm)",
            deviation,
            index,
            plane,
        )
    return plane


def reflection_matrix(plane: ArrayLike) -> Float64Array:
    """Reflection about ``plane``: ``R = I - 2 n P^T`` with n = (nx, ny, nz, 0).

    ``R @ (p, 1) = (p - 2 n (n . p + d), 1)``; ``R @ R = I`` and ``det R = -1`` (winding flips).
    """
    p = normalize_plane(plane)
    n4 = np.array([p[0], p[1], p[2], 0.0])
    return np.asarray(np.eye(4) - 2.0 * np.outer(n4, p), dtype=np.float64)


def shadow_matrix(plane: ArrayLike, light: ArrayLike) -> Float64Array:
    """Projection onto ``plane`` along rays from ``light``: ``S = (P . L) I - L P^T``.

    ``light = (x, y, z, w)``: w = 0 is a direction pointing *toward* the light (the
    opposite of the direction light travels), w = 1 a position. Apply as ``S @ (p, 1)``
    and divide by w. Raises ``ValueError`` for a zero plane normal, a zero or non-finite
    light, a point light lying in the plane or a directional light parallel to it.
    """
    p = normalize_plane(plane)
    lv = _finite_vector(light, 4, "light")
    if lv[3] == 0.0:
        direction_length = float(np.linalg.norm(lv[:3]))
        if direction_length <= _DEGENERATE:
            raise ValueError("directional light has a zero direction")
        lv = lv / direction_length
        if abs(float(p @ lv)) <= 1e-9:
            raise ValueError("directional light is parallel to the plane: no shadow exists")
    else:
        lv = lv / lv[3]
        if abs(float(p @ lv)) <= 1e-9:
            raise ValueError("point light lies in the plane: no shadow exists")
    dot = float(p @ lv)
    return np.asarray(dot * np.eye(4) - np.outer(lv, p), dtype=np.float64)
