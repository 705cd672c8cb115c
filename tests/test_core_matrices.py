"""Planes, reflection and shadow matrices against geometry derived independently."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.matrices import (
    NonPlanarError,
    fit_plane,
    plane_from_point_normal,
    reflection_matrix,
    shadow_matrix,
)

RNG = np.random.default_rng(1234)


def random_unit(rng: np.random.Generator, n: int = 1) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def random_planes(count: int = 20):
    for _ in range(count):
        n = random_unit(RNG)[0]
        p = RNG.uniform(-5, 5, 3)
        yield plane_from_point_normal(p, n), p, n


def apply(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    h = np.concatenate([points, np.ones((len(points), 1))], axis=1) @ m.T
    return h[:, :3] / h[:, 3:4]


def xm_matrix_reflect(plane: np.ndarray) -> np.ndarray:
    """DirectXMath's XMMatrixReflect (row-vector form), coded from its definition."""
    a, b, c, d = plane / np.linalg.norm(plane[:3])
    return np.array([
        [1 - 2 * a * a, -2 * b * a, -2 * c * a, 0],
        [-2 * a * b, 1 - 2 * b * b, -2 * c * b, 0],
        [-2 * a * c, -2 * b * c, 1 - 2 * c * c, 0],
        [-2 * a * d, -2 * b * d, -2 * c * d, 1],
    ])


def xm_matrix_shadow(plane: np.ndarray, light: np.ndarray) -> np.ndarray:
    """DirectXMath's XMMatrixShadow (row-vector form): P normalised, dot = P.L,
    rows r_i = -P_i * L, then dot added on the diagonal."""
    p = plane / np.linalg.norm(plane[:3])
    dot = float(p @ light)
    m = -np.outer(p, light)
    return m + dot * np.eye(4)


def test_plane_from_point_normal_is_unit_and_contains_point():
    for plane, p, n in random_planes():
        assert np.isclose(np.linalg.norm(plane[:3]), 1.0)
        assert abs(plane[:3] @ p + plane[3]) < 1e-12
        assert np.allclose(plane[:3], n)
    scaled = plane_from_point_normal((0, 0, 2), (0, 0, 7.5))
    assert np.allclose(scaled, [0, 0, 1, -2])


@pytest.mark.parametrize("bad", [(0, 0, 0), (np.nan, 0, 1), (np.inf, 1, 0)])
def test_plane_from_point_normal_refuses_degenerate_normals(bad):
    with pytest.raises(ValueError):
        plane_from_point_normal((0, 0, 0), bad)


def test_fit_plane_recovers_any_orientation():
    for plane, p, n in random_planes():
        u = np.cross(n, random_unit(RNG)[0])
        u /= np.linalg.norm(u)
        v = np.cross(n, u)
        coeffs = RNG.uniform(-3, 3, size=(50, 2))
        pts = p + coeffs[:, :1] * u + coeffs[:, 1:] * v + RNG.normal(scale=1e-6, size=(50, 1)) * n
        fitted = fit_plane(pts, tolerance=1e-4, up=n)
        assert np.allclose(fitted, plane, atol=1e-5)
        flipped = fit_plane(pts, tolerance=1e-4, up=-n)
        assert np.allclose(flipped, -plane, atol=1e-5)


def test_fit_plane_names_the_largest_deviation():
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0.5, 0.5, 0.0]], dtype=float)
    pts[4, 2] = 0.004  # 4 mm bump
    with pytest.raises(NonPlanarError) as info:
        fit_plane(pts, tolerance=1e-3)
    assert info.value.index == 4
    # Least squares spreads the bump: the centre point is 4 * 4/5 = 3.2 mm off the fit.
    assert info.value.deviation == pytest.approx(0.0032, rel=1e-6)
    assert "3.2 mm" in str(info.value)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize("pts", [
    [[0, 0, 0], [1, 1, 1]],
    [[0, 0, 0], [1, 1, 1], [2, 2, 2], [3, 3, 3]],
    [[0, 0, 0], [0, 0, 0], [0, 0, 0]],
    [[0, 0, 0], [1, 0, np.nan], [0, 1, 0]],
])
def test_fit_plane_refuses_degenerate_points(pts):
    with pytest.raises(ValueError):
        fit_plane(np.array(pts, dtype=float))


def test_reflection_gives_mirror_images():
    for plane, _, n in random_planes():
        r = reflection_matrix(plane)
        pts = RNG.uniform(-10, 10, size=(100, 3))
        img = apply(r, pts)
        mid = (pts + img) / 2
        assert np.allclose(mid @ plane[:3] + plane[3], 0, atol=1e-9)  # midpoint on the plane
        diff = img - pts
        assert np.allclose(np.cross(diff, n), 0, atol=1e-9)  # segment along the normal
        assert np.allclose(r @ r, np.eye(4), atol=1e-12)
        assert np.isclose(np.linalg.det(r), -1.0)
        assert np.allclose(r, xm_matrix_reflect(plane).T, atol=1e-12)
        assert r.dtype == np.float64


@pytest.mark.parametrize("kind", ["directional", "point"])
def test_shadow_points_lie_on_plane_and_on_the_light_ray(kind):
    for plane, p, n in random_planes():
        if kind == "directional":
            toward = random_unit(RNG)[0]
            if abs(toward @ n) < 0.1:
                continue
            light = np.array([*toward, 0.0])
        else:
            pos = p + n * RNG.uniform(1, 5) + RNG.uniform(-2, 2, 3)
            light = np.array([*pos, 1.0])
        s = shadow_matrix(plane, light)
        pts = RNG.uniform(-4, 4, size=(100, 3))
        proj = apply(s, pts)
        assert np.allclose(proj @ plane[:3] + plane[3], 0, atol=1e-8)
        ray = (pts - proj) if kind == "directional" else (light[:3] - proj)
        ref = light[:3] if kind == "directional" else (light[:3] - pts)
        assert np.allclose(np.cross(ray, ref), 0, atol=1e-6 * np.abs(ref).max())
        # Idempotent up to scale: S·S ∝ S.
        ss = s @ s
        k = ss.ravel()[np.argmax(np.abs(s))] / s.ravel()[np.argmax(np.abs(s))]
        assert np.allclose(ss, k * s, atol=1e-9 * np.abs(ss).max())
        assert np.allclose(s, xm_matrix_shadow(plane, light / (light[3] if light[3] else np.linalg.norm(light[:3]))).T, atol=1e-12)


def test_shadow_matrix_refuses_degenerate_lights():
    floor = plane_from_point_normal((0, 0, 0), (0, 0, 1))
    with pytest.raises(ValueError, match="parallel"):
        shadow_matrix(floor, (1, 0, 0, 0))
    with pytest.raises(ValueError, match="lies in the plane"):
        shadow_matrix(floor, (3, 2, 0, 1))
    with pytest.raises(ValueError, match="zero direction"):
        shadow_matrix(floor, (0, 0, 0, 0))
    with pytest.raises(ValueError, match="non-finite"):
        shadow_matrix(floor, (0, np.nan, 1, 0))
    with pytest.raises(ValueError, match="zero"):
        shadow_matrix((0, 0, 0, 1), (0, 0, 1, 0))
    with pytest.raises(ValueError):
        reflection_matrix((0, 0, 0, 0))
    with pytest.raises(ValueError):
        reflection_matrix((0, 0, np.inf, 0))
