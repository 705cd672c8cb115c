"""Rectangles and cameras: a pass's scissor in pixels, the screen box of meshes, and
the projection helpers (D3D clip space: -w <= x, y <= w, 0 <= z <= w; column vectors;
row 0 = top)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from .shading import SceneData

__all__ = ["d3d_from_gl_projection", "look_at", "perspective_projection", "scissor_pixels", "screen_footprint"]

FloatArray = npt.NDArray[np.float64]


def scissor_pixels(scissor: tuple[float, float, float, float] | None, width: int,
                   height: int) -> tuple[int, int, int, int] | None:
    """A pass's fractional scissor as a pixel D3D12_RECT, rounded outward by one more
    pixel (a conservative bound stays one); None stays None (no scissor)."""
    if scissor is None:
        return None
    left, top, right, bottom = scissor
    return (max(int(np.floor(left * width)) - 1, 0), max(int(np.floor(top * height)) - 1, 0),
            min(int(np.ceil(right * width)) + 1, width), min(int(np.ceil(bottom * height)) + 1, height))


def screen_footprint(scene: SceneData, meshes: Sequence[str],
                     matrix: FloatArray | None = None) -> tuple[float, float, float, float] | None:
    """A fractional rectangle (as ``DrawPass.scissor``) holding every fragment of
    ``meshes`` drawn with ``matrix`` (None = identity), or None when there is no such
    bound (a bounding-box corner at or behind the eye plane).

    The bound is the screen box of the meshes' bounding-box corners: with every corner
    in front of the eye (clip w > 0), every point of the box is, and the projection of
    the box lies in the convex hull of the projected corners. ``matrix`` may be any
    projective map (a shadow matrix S for example): the test is on the final w.
    """
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=np.float64)
    corners = [scene.meshes[name].bounding_corners for name in meshes
               if name in scene.meshes and scene.meshes[name].triangle_count]
    if not corners:
        return (0.0, 0.0, 0.0, 0.0)
    clip = np.concatenate(corners) @ (scene.camera.view_projection @ m).T
    w = clip[:, 3]
    if not np.all(w > 1e-9):
        return None
    u = (clip[:, 0] / w + 1.0) * 0.5
    v = (1.0 - clip[:, 1] / w) * 0.5
    return (float(np.clip(u.min(), 0, 1)), float(np.clip(v.min(), 0, 1)),
            float(np.clip(u.max(), 0, 1)), float(np.clip(v.max(), 0, 1)))


def d3d_from_gl_projection(projection: npt.ArrayLike) -> FloatArray:
    """A GL projection (clip z in [-w, w], e.g. Blender's) remapped to D3D's z in [0, w]."""
    remap = np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0.5, 0.5], [0, 0, 0, 1]], dtype=np.float64)
    return np.asarray(remap @ np.asarray(projection, dtype=np.float64))


def perspective_projection(fov_y: float, aspect: float, near: float, far: float) -> FloatArray:
    """Right-handed perspective (camera looks down −Z) into D3D clip space; radians."""
    f = 1.0 / np.tan(fov_y / 2)
    return np.array(
        [
            [f / aspect, 0, 0, 0],
            [0, f, 0, 0],
            [0, 0, far / (near - far), near * far / (near - far)],
            [0, 0, -1, 0],
        ],
        dtype=np.float64,
    )


def look_at(eye: npt.ArrayLike, target: npt.ArrayLike, up: npt.ArrayLike = (0, 0, 1)) -> FloatArray:
    """World → camera matrix of a camera at ``eye`` looking at ``target`` (Blender: −Z forward, +Y up)."""
    e = np.asarray(eye, dtype=np.float64)
    forward = np.asarray(target, dtype=np.float64) - e
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, dtype=np.float64))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    rot = np.stack([right, true_up, -forward])
    view = np.eye(4)
    view[:3, :3] = rot
    view[:3, 3] = -rot @ e
    return view

