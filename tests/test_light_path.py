"""#19: the Light Path node as Cycles evaluates it for the rays the stencil render draws:
camera rays directly, and inside a mirror the glossy, singular reflection rays of a
perfect mirror (one bounce per mirror level), on both devices, against a Cycles render of
the same scene (1 sample at pixel centres, the rig's reflections hidden from Cycles, which
sees the real objects through its glossy mirror)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ext, node_material
from test_materials import both, lit_as_cycles, rgb_of
from test_mirror_rigs import glossy_mirror, select
from test_textures import _compare


def _light_path_glow(tree):
    """Emission of (Is Camera Ray, 0.5 · Is Glossy Ray + 0.25 · Ray Depth, 0.1 · Ray Length)."""
    path = tree.nodes.new("ShaderNodeLightPath")

    def math_node(operation, a, b, c=None):
        node = tree.nodes.new("ShaderNodeMath")
        node.operation = operation
        for i, value in enumerate((a, b, c)):
            if value is None:
                continue
            if isinstance(value, float):
                node.inputs[i].default_value = value
            else:
                tree.links.new(value, node.inputs[i])
        return node.outputs[0]

    glossy = math_node("MULTIPLY_ADD", path.outputs["Is Glossy Ray"], 0.5,
                       math_node("MULTIPLY", path.outputs["Ray Depth"], 0.25))
    combine = tree.nodes.new("ShaderNodeCombineXYZ")
    tree.links.new(path.outputs["Is Camera Ray"], combine.inputs[0])
    tree.links.new(glossy, combine.inputs[1])
    tree.links.new(math_node("MULTIPLY", path.outputs["Ray Length"], 0.1), combine.inputs[2])
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(combine.outputs[0], emit.inputs["Color"])
    return emit.outputs[0]


def _world_by_ray(bpy):
    """A world the camera sees dark red and a mirror shows blue (Is Camera Ray mixes them)."""
    world = bpy.data.worlds.new("By ray")
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    mix = nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs[6].default_value = (0.0, 0.0, 0.3, 1.0)
    mix.inputs[7].default_value = (0.02, 0.0, 0.0, 1.0)
    links.new(nodes.new("ShaderNodeLightPath").outputs["Is Camera Ray"], mix.inputs["Factor"])
    links.new(mix.outputs[2], nodes["Background"].inputs["Color"])
    return world


def mirror_rig_scene(bpy, mat):
    """Three cubes of ``mat`` (one scaled) before a perfect glossy mirror with a mirror rig, seen by a
    camera whose clip start is 0.5; the rig's reflections hidden from Cycles, which sees
    the cubes through its glossy mirror."""
    scene = bpy.context.scene
    cubes = []
    for name, place in (("Near", (-0.8, -0.5, 1.0)), ("Far", (0.6, -1.5, 0.6)), ("High", (0.2, 0.5, 1.6))):
        bpy.ops.mesh.primitive_cube_add(size=0.7, location=place, rotation=(0.3, 0.2, 0.5))
        cube = bpy.context.active_object
        cube.name = name
        cube.data.materials.append(mat)
        cubes.append(cube)
    cubes[1].scale = (1.3, 0.8, 1.0)  # an object-space normal is not a unit vector then
    mirror = glossy_mirror(bpy)
    bpy.ops.object.camera_add(location=(0.4, -6.0, 1.8), rotation=(math.radians(86), 0, math.radians(3)))
    scene.camera = bpy.context.active_object
    scene.camera.data.clip_start = 0.5  # a camera ray's length starts there, as Cycles measures it
    scene.world = None
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    select(bpy, mirror, *cubes)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    for obj in bpy.data.objects:  # Cycles sees the cubes through its glossy mirror
        if obj.stencil_passes.rig_kind == "REFLECTION":
            obj.visible_camera = obj.visible_glossy = False
    return scene


def test_light_path_as_cycles_directly_and_in_a_mirror(fresh, gpu_ready, tmp_path):
    bpy = fresh
    scene = mirror_rig_scene(bpy, node_material(bpy, "By ray", _light_path_glow))
    scene.world = _world_by_ray(bpy)
    mat = bpy.data.materials["By ray"]
    cycles, _ = both(bpy, tmp_path)
    # The test can fail: each ray kind shows on enough pixels, and the lengths vary.
    camera_seen = cycles[..., 0] > 0.5
    mirrored = np.abs(cycles[..., 1] - 0.75) < 0.01
    assert camera_seen.sum() > 500 and mirrored.sum() > 200, (camera_seen.sum(), mirrored.sum())
    assert np.ptp(cycles[camera_seen][:, 2]) > 0.05 and np.ptp(cycles[mirrored][:, 2]) > 0.05
    # A reflected ray's length is from the mirror, a camera ray's from the near clip plane.
    assert np.median(cycles[mirrored][:, 2]) < 0.35 < np.median(cycles[camera_seen][:, 2])
    sky = np.isclose(cycles, (0.0, 0.0, 0.3), atol=1e-3).all(axis=2)
    assert sky.sum() > 300  # the world as a mirror shows it
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        _compare(cycles, ours, f"light path on {executor}")
        inside = camera_seen | mirrored
        assert np.mean(np.abs(ours[inside] - cycles[inside]).max(axis=1) < 0.005) > 0.95, executor
    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert material.graph is not None and not warnings, warnings


def test_is_shadow_ray_reads_zero_with_a_warning(fresh):
    """Is Shadow Ray is 0 for the rays drawn; a material that reads it is told that its
    planar shadows do not follow it."""
    bpy = fresh

    def build(tree):
        path = tree.nodes.new("ShaderNodeLightPath")
        mix = tree.nodes.new("ShaderNodeMixShader")
        tree.links.new(path.outputs["Is Shadow Ray"], mix.inputs[0])
        tree.links.new(tree.nodes.new("ShaderNodeBsdfDiffuse").outputs[0], mix.inputs[1])
        tree.links.new(tree.nodes.new("ShaderNodeBsdfTransparent").outputs[0], mix.inputs[2])
        return mix.outputs[0]

    mat = node_material(bpy, "No shadow", build)
    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert material.base_color[3] == 1.0  # the diffuse side: opaque
    assert any("Is Shadow Ray" in w and "planar shadows" in w for w in warnings), warnings


def _glow_of(tree, socket):
    """Emission of 0.3 · the vector ``socket`` + 0.5 (a vector of a few units stays visible)."""
    scaled = tree.nodes.new("ShaderNodeVectorMath")
    scaled.operation = "MULTIPLY_ADD"
    tree.links.new(socket, scaled.inputs[0])
    scaled.inputs[1].default_value = (0.3, 0.3, 0.3)
    scaled.inputs[2].default_value = (0.5, 0.5, 0.5)
    emit = tree.nodes.new("ShaderNodeEmission")
    tree.links.new(scaled.outputs[0], emit.inputs["Color"])
    return emit.outputs[0]


def _vector_glow(kind, output):
    """``_glow_of`` the ``output`` of a ``kind`` node (Geometry, Texture Coordinate, Camera Data)."""
    return lambda tree: _glow_of(tree, tree.nodes.new(kind).outputs[output])


def _as_cycles_directly_and_in_the_mirror(bpy, scene, tmp_path, what):
    """``mirror_rig_scene``'s render against Cycles' on both devices: ``_compare``'s
    measure, and 95 % of the pixels within 0.005, both inside the mirror and outside."""
    cycles, _ = both(bpy, tmp_path)
    mirrored = ext("addon.bake").bake_frame(scene).mirror_mask > 0
    seen = cycles.max(axis=2) > 0.01
    assert (seen & mirrored).sum() > 300 and (seen & ~mirrored).sum() > 2000
    assert np.ptp(cycles[seen & mirrored], axis=0).max() > 0.05  # the values vary there (a test that can fail)
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        _compare(cycles, ours, f"{what} on {executor}")
        for where in (seen & mirrored, seen & ~mirrored):
            assert np.mean(np.abs(ours[where] - cycles[where]).max(axis=1) < 0.005) > 0.95, executor


@pytest.mark.parametrize("kind, output", [
    ("ShaderNodeNewGeometry", "Position"), ("ShaderNodeNewGeometry", "Normal"), ("ShaderNodeNewGeometry", "Incoming"),
    ("ShaderNodeTexCoord", "Camera"), ("ShaderNodeTexCoord", "Window"), ("ShaderNodeTexCoord", "Reflection"),
    ("ShaderNodeTexCoord", "Normal"), ("ShaderNodeCameraData", "View Vector"), ("ShaderNodeCameraData", "View Z Depth"),
    ("ShaderNodeCameraData", "View Distance")])
def test_vectors_of_the_shaded_point_as_cycles_directly_and_in_a_mirror(fresh, gpu_ready, tmp_path, kind, output):
    """The Geometry node's Position, Normal and Incoming, the Texture Coordinate's Camera,
    Window, Reflection and Normal and the Camera Data, as Cycles computes them, seen directly and
    inside a mirror, where they are what Cycles' reflected ray meets: the real cube's
    point, normal and incoming direction, not its reflection's (the Geometry outputs were
    the reflection's: no mirrored pixel matched)."""
    bpy = fresh
    scene = mirror_rig_scene(bpy, node_material(bpy, output, _vector_glow(kind, output)))
    _as_cycles_directly_and_in_the_mirror(bpy, scene, tmp_path, output)


def _sunlit_reflection(bpy, scene, tmp_path):
    """``mirror_rig_scene`` lit by a sun onto the faces the mirror shows: Cycles' render and
    the mirror's lit pixels (enough to compare), the engine set back to Stencil Passes."""
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(-55), 0.0, math.radians(25))
    scene.collection.objects.link(sun)
    cycles, _ = both(bpy, tmp_path)
    lit = (cycles.max(axis=2) > 0.05) & (ext("addon.bake").bake_frame(scene).mirror_mask > 0)
    assert lit.sum() > 150
    scene.render.engine = "STENCIL_PASSES"
    return cycles, lit


def test_a_normal_of_the_geometry_node_lights_a_reflection_as_cycles(fresh, gpu_ready, tmp_path):
    """A Diffuse BSDF whose Normal is the Geometry node's (normalised: a link) under a sun:
    lit inside the mirror as Cycles lights the real cube (the real normal is carried back
    to the reflection's world, where the reflected sun lights it)."""
    bpy = fresh

    def build(tree):
        geometry = tree.nodes.new("ShaderNodeNewGeometry")
        unit = tree.nodes.new("ShaderNodeVectorMath")
        unit.operation = "NORMALIZE"
        tree.links.new(geometry.outputs["Normal"], unit.inputs[0])
        diffuse = tree.nodes.new("ShaderNodeBsdfDiffuse")
        diffuse.inputs["Color"].default_value = (0.8, 0.8, 0.8, 1.0)
        tree.links.new(unit.outputs[0], diffuse.inputs["Normal"])
        return diffuse.outputs[0]

    scene = mirror_rig_scene(bpy, node_material(bpy, "Lit", build))
    cycles, lit = _sunlit_reflection(bpy, scene, tmp_path)
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)


def test_a_world_space_vector_displacement_in_a_mirror_as_cycles(fresh, gpu_ready, tmp_path):
    """A World-space Vector Displacement (a noise colour) drawn as its bump: inside the
    mirror its vector is the real world's, carried into the reflection's, so the
    reflection is lit as Cycles lights the real cube (4.5 and later, as every bump test)."""
    from test_textures import _bumps_as_cycles, _coord, _displaced, _tex

    bpy = _bumps_as_cycles(fresh)
    mat = _displaced(bpy, "ShaderNodeVectorDisplacement", "WORLD", 0.45, 0.4, lambda tree: (
        _tex(tree, "ShaderNodeTexNoise", _coord(tree, "Generated"), Scale=2.5, Detail=1.0).outputs["Color"], "Vector"))
    scene = mirror_rig_scene(bpy, mat)
    cycles, lit = _sunlit_reflection(bpy, scene, tmp_path)
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)


def _transformed_glow(kind, source, target, feed):
    """``_glow_of`` a Vector Transform (``kind`` from ``source`` to ``target``) of
    ``feed(tree)`` (a socket, or a constant vector)."""
    def build(tree):
        node = tree.nodes.new("ShaderNodeVectorTransform")
        node.vector_type, node.convert_from, node.convert_to = kind, source, target
        fed = feed(tree)
        if isinstance(fed, tuple):
            node.inputs["Vector"].default_value = fed
        else:
            tree.links.new(fed, node.inputs["Vector"])
        return _glow_of(tree, node.outputs[0])

    return build


@pytest.mark.parametrize("kind, source, target, feed", [
    ("NORMAL", "WORLD", "CAMERA", ("ShaderNodeNewGeometry", "Normal")),
    ("POINT", "WORLD", "OBJECT", ("ShaderNodeNewGeometry", "Position")),
    ("VECTOR", "OBJECT", "WORLD", (0.6, 0.2, -0.4)),
    ("POINT", "CAMERA", "WORLD", ("ShaderNodeTexCoord", "Camera")),
    ("NORMAL", "OBJECT", "CAMERA", ("ShaderNodeTexCoord", "Normal")),
    ("VECTOR", "CAMERA", "OBJECT", ("ShaderNodeNewGeometry", "Incoming"))],
    ids=lambda v: v if isinstance(v, str) else (v[1] if isinstance(v[0], str) else "constant"))
def test_vector_transform_as_cycles_directly_and_in_a_mirror(fresh, gpu_ready, tmp_path, kind, source, target, feed):
    """Vector Transform between World, Object and Camera space, of a Point, Vector or
    Normal, as Cycles' svm_node_vector_transform, on the cubes (one scaled) seen directly
    and in a mirror (World: the real world there)."""
    bpy = fresh

    def fed(tree):
        if isinstance(feed[0], float):
            return feed
        return tree.nodes.new(feed[0]).outputs[feed[1]]

    scene = mirror_rig_scene(bpy, node_material(bpy, "Transformed", _transformed_glow(kind, source, target, fed)))
    _as_cycles_directly_and_in_the_mirror(bpy, scene, tmp_path, f"{kind} {source} to {target}")
