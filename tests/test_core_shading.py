"""Blinn-Phong shading, checked against values computed by hand."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.matrices import plane_from_point_normal, reflection_matrix
from addon.core.shading import Light, Material, shade, transform_light

UP = np.array([[0.0, 0.0, 1.0]])
ORIGIN = np.array([[0.0, 0.0, 0.0]])
MAT = Material((0.5, 0.4, 0.2, 0.7), specular=0.5, shininess=10.0)


def test_sun_diffuse_specular_and_ambient():
    toward = np.array([0.0, 0.6, 0.8])
    sun = Light("sun", "SUN", (*toward, 0.0), color=(1.0, 0.5, 0.25), intensity=2.0)
    eye = np.array([0.0, -3.0, 4.0])  # direction (0, -0.6, 0.8)
    c = shade(ORIGIN, UP, MAT, [sun], eye, (0.1, 0.1, 0.1))[0]
    ndotl = 0.8
    half = toward + np.array([0.0, -0.6, 0.8])
    half /= np.linalg.norm(half)  # (0, 0, 1): n.h = 1
    spec = 0.5 * (half @ UP[0]) ** 10
    strength = 2.0 * np.array([1.0, 0.5, 0.25])
    expected = 0.1 * np.array(MAT.base_color[:3]) + strength * (ndotl * np.array(MAT.base_color[:3]) + spec)
    assert np.allclose(c[:3], expected)
    assert c[3] == pytest.approx(0.7)


def test_point_light_falls_off_with_the_square_of_distance():
    near = Light("p", "POINT", (0.0, 0.0, 2.0, 1.0), intensity=8.0)
    far = Light("p", "POINT", (0.0, 0.0, 4.0, 1.0), intensity=8.0)
    mat = Material((1.0, 1.0, 1.0, 1.0), 0.0, 1.0)
    a = shade(ORIGIN, UP, mat, [near], np.array([0, 0, 10.0]), (0, 0, 0))[0, 0]
    b = shade(ORIGIN, UP, mat, [far], np.array([0, 0, 10.0]), (0, 0, 0))[0, 0]
    assert a == pytest.approx(8.0 / 4.0) and b == pytest.approx(8.0 / 16.0)


def test_spot_cone_and_back_faces():
    spot = Light("s", "SPOT", (0.0, 0.0, 1.0, 1.0), direction=(0.0, 0.0, -1.0),
                 spot_size=np.radians(60), spot_blend=0.0, intensity=1.0)
    mat = Material((1.0, 1.0, 1.0, 1.0), 0.0, 1.0)
    pts = np.array([[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.7, 0.0, 0.0]])  # 0, 26.6, 35 degrees off axis
    c = shade(pts, np.repeat(UP, 3, axis=0), mat, [spot], np.array([0, 0, 5.0]), (0, 0, 0))[:, 0]
    assert c[0] == pytest.approx(1.0)
    assert c[1] > 0 and c[2] == 0.0  # outside the 30-degree half angle: dark
    down = shade(ORIGIN, -UP, mat, [spot], np.array([0, 0, 5.0]), (0, 0, 0))[0, 0]
    assert down == 0.0  # facing away from the light


def test_reflected_lights():
    mirror = plane_from_point_normal((0, 1, 0), (0, -1, 0))
    r = reflection_matrix(mirror)
    spot = Light("s", "SPOT", (0.0, -1.0, 2.0, 1.0), direction=(0.0, 1.0, 0.0))
    out = transform_light(spot, r)
    assert np.allclose(out.vector, (0.0, 3.0, 2.0, 1.0))
    assert np.allclose(out.direction, (0.0, -1.0, 0.0))
    sun = transform_light(Light("sun", "SUN", (0.0, 0.6, 0.8, 0.0)), r)
    assert np.allclose(sun.vector, (0.0, -0.6, 0.8, 0.0))
    with pytest.raises(ValueError):
        Light("bad", "SUN", (0, 0, 1, 1))
    with pytest.raises(ValueError):
        Light("bad", "SPHERE", (0, 0, 1, 1))


def test_normal_matrix_is_the_inverse_transpose():
    from addon.core.passes import normal_matrix

    rng = np.random.default_rng(3)
    for _ in range(50):
        m = np.eye(4)
        m[:3, :] = rng.normal(size=(3, 4))
        assert np.allclose(normal_matrix(m), np.linalg.inv(m[:3, :3]).T, rtol=1e-9, atol=1e-9)
    mirror = reflection_matrix(plane_from_point_normal((0, 1, 0), (0, 1, 0)))
    assert np.allclose(normal_matrix(mirror), mirror[:3, :3])  # a reflection is orthogonal
    flatten = np.diag([1.0, 1.0, 0.0, 1.0])
    assert np.array_equal(normal_matrix(flatten), np.eye(3))  # singular: unused


def test_bounding_corners_hold_every_vertex():
    from addon.core.primitives import uv_sphere
    from addon.core.shading import MeshData

    sphere = MeshData("s", *uv_sphere((1.0, -2.0, 0.5), 0.75, 16, 8))
    corners = sphere.bounding_corners
    assert corners.shape == (8, 4) and np.all(corners[:, 3] == 1)
    lo, hi = corners[:, :3].min(axis=0), corners[:, :3].max(axis=0)
    assert np.allclose(lo, (0.25, -2.75, -0.25)) and np.allclose(hi, (1.75, -1.25, 1.25))
    assert len({tuple(c) for c in corners}) == 8
