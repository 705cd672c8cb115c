"""Blender glue: light vectors, world planes of evaluated meshes, lazy GPU start-up."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ext


def _plane_object(bpy, name="Glass", size=2.0):
    mesh = bpy.data.meshes.new(name)
    s = size / 2
    mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_light_vectors(fresh):
    bpy = fresh
    glue = ext("addon.blender_scene")
    from mathutils import Euler, Matrix

    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    sun.rotation_euler = Euler((math.radians(30), math.radians(-20), math.radians(70)))
    sun.location = (5, 6, 7)  # irrelevant for a sun
    bpy.context.view_layer.update()
    rot = np.array(sun.matrix_world.to_3x3())
    shines = rot @ np.array([0, 0, -1.0])  # a sun shines along its local -Z
    v = glue.light_vector(sun)
    assert v[3] == 0.0
    assert np.allclose(v[:3], -shines / np.linalg.norm(shines), atol=1e-6)
    for kind in ("POINT", "SPOT", "AREA"):
        lamp = bpy.data.objects.new(kind, bpy.data.lights.new(kind, kind))
        bpy.context.scene.collection.objects.link(lamp)
        parent = bpy.data.objects.new(kind + "_parent", None)
        bpy.context.scene.collection.objects.link(parent)
        parent.matrix_world = Matrix.Translation((1, 2, 3))
        lamp.parent = parent
        lamp.location = (0.5, 0, 1)
        bpy.context.view_layer.update()
        assert np.allclose(glue.light_vector(lamp), [1.5, 2, 4, 1], atol=1e-6), kind
    cube = _plane_object(bpy, "NotALight")
    with pytest.raises(glue.SceneError, match="'NotALight' is not a light"):
        glue.light_vector(cube)


def test_world_plane_of_an_evaluated_mesh(fresh):
    bpy = fresh
    glue = ext("addon.blender_scene")
    obj = _plane_object(bpy)
    obj.modifiers.new("Subdivide", "SUBSURF").levels = 2
    obj.rotation_euler = (math.radians(90), 0, math.radians(30))
    obj.location = (1, 2, 3)
    obj.scale = (2, 1, 3)  # non-uniform: the normal must come out right anyway
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    plane = glue.mesh_world_plane(obj, depsgraph)
    m = np.array(obj.matrix_world)
    normal = np.linalg.inv(m[:3, :3]).T @ np.array([0, 0, 1.0])
    normal /= np.linalg.norm(normal)
    assert np.allclose(plane[:3], normal, atol=1e-6)
    assert abs(plane[:3] @ np.array([1, 2, 3]) + plane[3]) < 1e-6
    # Modifiers are applied: a displaced copy is not planar, and the message says by how much.
    disp = obj.modifiers.new("Bump", "DISPLACE")
    tex = bpy.data.textures.new("noise", "CLOUDS")
    disp.texture = tex
    disp.strength = 0.05
    bpy.context.view_layer.update()
    with pytest.raises(glue.SceneError, match=r"Mirror 'Glass' is not planar: \d+\.\d mm off its best-fit plane"):
        glue.mesh_world_plane(obj, bpy.context.evaluated_depsgraph_get())
    empty = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    bpy.context.scene.collection.objects.link(empty)
    with pytest.raises(glue.SceneError, match="'Hollow' has no faces"):
        glue.mesh_world_plane(empty, bpy.context.evaluated_depsgraph_get())


def test_first_gpu_start_leaves_no_trace(tmp_path):
    # A fresh process, so this is the call that really starts the GPU.
    import subprocess
    import sys

    from conftest import PACKAGE, built_zip

    script = f"""
import os
os.environ["BLENDER_USER_RESOURCES"] = {str(tmp_path)!r}
import bpy
bpy.ops.extensions.package_install_files(filepath={built_zip()!r}, repo="user_default", enable_on_install=True)
from {PACKAGE}.addon.gpu import context
def data():
    return {{c: sorted(x.name for x in getattr(bpy.data, c)) for c in ("scenes", "objects", "cameras", "images")}}
scene = bpy.context.scene.name
before = data()
assert not context.gpu_ready()
context.ensure_gpu()
assert context.gpu_ready()
print("SAME", data() == before and bpy.context.scene.name == scene)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert "SAME True" in out.stdout, out.stdout + out.stderr


def test_offscreen_draw_reads_back(gpu_ready, bpy_module):
    import gpu
    from gpu_extras.batch import batch_for_shader

    gpu_ready.ensure_gpu()  # idempotent
    off = gpu.types.GPUOffScreen(16, 16)
    shader = gpu.shader.from_builtin("UNIFORM_COLOR")
    batch = batch_for_shader(shader, "TRIS", {"pos": [(-1, -1, 0), (1, -1, 0), (1, 1, 0)]})
    with off.bind():
        fb = gpu.state.active_framebuffer_get()
        fb.clear(color=(0, 0, 0, 0))
        gpu.state.depth_test_set("NONE")  # 4.2 leaves LESS_EQUAL on here
        with gpu.matrix.push_pop():
            gpu.matrix.load_identity()
            from mathutils import Matrix

            gpu.matrix.load_projection_matrix(Matrix.Identity(4))
            shader.uniform_float("color", (1, 0.5, 0.25, 1))
            batch.draw(shader)
        out = np.zeros(16 * 16 * 4, dtype=np.float32)
        fb.read_color(0, 0, 16, 16, 4, 0, "FLOAT", data=gpu.types.Buffer("FLOAT", out.size, out))
    off.free()
    red = out.reshape(16, 16, 4)[..., 0]
    # Lower-right half of the square: 16*15/2 strictly inside plus the diagonal's 16
    # centres on one side of the rule or the other: 120 or 136.
    assert int((red > 0.5).sum()) in (120, 136)
    # The offscreen is RGBA8: one 8-bit step of tolerance.
    assert np.allclose(out.reshape(16, 16, 4)[red > 0.5][0], (1, 0.5, 0.25, 1), atol=1 / 255)


def test_extracted_meshes_share_corners_exactly(fresh):
    bpy = fresh
    glue = ext("addon.blender_scene")
    bpy.ops.mesh.primitive_uv_sphere_add(segments=16, ring_count=8, location=(1, 2, 3))
    smooth = bpy.context.active_object
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_cube_add(size=2.0, location=(-2, 0, 0), rotation=(0.3, 0.2, 0.1))
    flat = bpy.context.active_object  # flat faces, and a negative object scale
    flat.scale = (1, 2, -1)
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()

    def vertex_uv_pairs(obj):
        """Distinct (vertex, UV) pairs: a UV seam splits a smooth vertex like a sharp edge."""
        uv = np.array([tuple(d.uv) for d in obj.data.uv_layers.active.data])
        return len({(lp.vertex_index, *uv[i]) for i, lp in enumerate(obj.data.loops)})

    assert vertex_uv_pairs(smooth) > len(smooth.data.vertices)  # the sphere has a seam
    for obj, expected_vertices in ((smooth, vertex_uv_pairs(smooth)), (flat, 24)):
        data = glue.world_triangles(obj, depsgraph)
        ix = data.indexed
        assert ix.vertices.shape[0] == expected_vertices  # smooth: one per vertex and UV; flat: one per corner
        assert ix.uvs is not None and ix.uvs.shape == (expected_vertices, 2)
        assert np.array_equal(ix.vertices[ix.indices], data.triangles)
        assert np.array_equal(ix.normals[ix.indices], data.normals)
        # Counter-clockwise seen from outside even under the negative scale.
        t = data.triangles
        face_n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        centre = np.array(obj.matrix_world.translation)
        assert np.all(np.einsum("ij,ij->i", face_n, t.mean(axis=1) - centre) > 0)


def test_an_all_triangle_mesh_reads_the_same_without_triangulating(fresh):
    """The fast read of a mesh whose faces are all triangles (its corners are its
    triangles) equals Blender's own triangulation of it."""
    bpy = fresh
    glue = ext("addon.blender_scene")
    bpy.ops.mesh.primitive_ico_sphere_add(subdivisions=2, location=(0.5, 0, 1))
    ico = bpy.context.active_object  # triangles only
    bpy.ops.object.shade_smooth()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    data = glue.world_triangles(ico, depsgraph)
    mesh = ico.evaluated_get(depsgraph).to_mesh()
    mesh.calc_loop_triangles()
    m = np.array(ico.matrix_world)
    expected = np.array([[m[:3, :3] @ mesh.vertices[mesh.loops[i].vertex_index].co + m[:3, 3] for i in tri.loops]
                         for tri in mesh.loop_triangles])
    ico.evaluated_get(depsgraph).to_mesh_clear()
    assert data.triangles.shape == expected.shape == (80, 3, 3)
    assert np.abs(data.triangles - expected).max() < 1e-6


def test_quads_split_as_blender_splits_them(fresh):
    """``_split_quads`` gives Blender's own loop triangles (corners and faces, in order)
    for a mesh of triangles, bent quads and darts (a reflex corner at 1 or at 3 puts
    the 0-2 diagonal outside: Blender uses 1-3); a pentagon makes it decline."""
    bpy = fresh
    glue = ext("addon.blender_scene")
    rng = np.random.default_rng(3)
    verts, faces = [], []

    def add(points):
        faces.append(tuple(range(len(verts), len(verts) + len(points))))
        verts.extend(points)

    for i in range(40):  # bent quads and triangles
        base = np.array([(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0)], dtype=float) + (2 * i, 0, 0)
        base += rng.normal(0, 0.2, base.shape)
        add([tuple(p) for p in (base if i % 3 else base[:3])])
    dart = [(0, 8, 0), (1, 8.8, 0), (2, 8, 0), (1, 10, 0)]  # B = (1, 8.8) lies inside A C D
    add(dart)                                                # reflex at 1
    add([tuple(np.add(p, (4, 0, 0))) for p in dart[2:] + dart[:2]])  # the same dart, reflex at 3
    mesh = bpy.data.meshes.new("Quads")
    mesh.from_pydata(verts, [], faces)
    mesh.calc_loop_triangles()
    theirs = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("loops", theirs)
    faces_of = np.empty(len(mesh.loop_triangles), dtype=np.int32)
    mesh.loop_triangle_polygons.foreach_get("value", faces_of)
    pos = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", pos)
    corner_vert = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", corner_vert)
    tri_loop, tri_poly = glue._split_quads(mesh, pos.reshape(-1, 3), corner_vert)
    assert np.array_equal(tri_loop, theirs) and np.array_equal(tri_poly, faces_of)
    folded = [len(faces) - 2, len(faces) - 1]
    split = tri_loop.reshape(-1, 3)[np.isin(tri_poly, folded)]
    starts = [faces[f][0] for f in folded]
    assert [tuple(t - s) for t, s in zip(split, np.repeat(starts, 2), strict=True)] == [(0, 1, 3), (1, 2, 3)] * 2
    penta = bpy.data.meshes.new("Pentagon")
    penta.from_pydata([(0, 0, 0), (1, 0, 0), (1.3, 1, 0), (0.5, 1.6, 0), (-0.3, 1, 0)], [], [(0, 1, 2, 3, 4)])
    assert glue._split_quads(penta, np.zeros((5, 3), np.float32), np.arange(5, dtype=np.int32)) is None
