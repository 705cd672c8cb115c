"""#19 point 3: a World whose Background varies across the sky (a texture of the camera
ray's direction) is drawn behind everything, and a mirror shows the sky its reflection
sees. Against Cycles (1 sample at pixel centres, no world lighting in play: the scene
is the sky and a perfect mirror floor)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext, node_material, node_world
from test_mirror_surface import _render, camera_with_index_pass, mirror_material


def _sky_world(bpy, kind):
    world, tree, background = node_world(bpy, "Sky")
    coords = tree.nodes.new("ShaderNodeTexCoord")
    if kind == "gradient":
        sep = tree.nodes.new("ShaderNodeSeparateXYZ")
        tree.links.new(coords.outputs["Generated"], sep.inputs[0])
        ramp = tree.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].position = 0.4
        ramp.color_ramp.elements[0].color = (0.9, 0.45, 0.1, 1.0)
        ramp.color_ramp.elements[1].position = 0.7
        ramp.color_ramp.elements[1].color = (0.05, 0.2, 0.9, 1.0)
        to_unit = tree.nodes.new("ShaderNodeMath")
        to_unit.operation = "MULTIPLY_ADD"
        to_unit.inputs[1].default_value, to_unit.inputs[2].default_value = 0.5, 0.5
        tree.links.new(sep.outputs["Z"], to_unit.inputs[0])
        tree.links.new(to_unit.outputs[0], ramp.inputs["Fac"])
        tree.links.new(ramp.outputs["Color"], background.inputs["Color"])
    else:
        image = bpy.data.images.new("Panorama", 16, 8, float_buffer=True)
        texels = np.random.default_rng(11).random((8, 16, 4)).astype(np.float32)
        texels[..., 3] = 1.0
        image.pixels.foreach_set(texels.ravel())
        env = tree.nodes.new("ShaderNodeTexEnvironment")
        env.image, env.interpolation = image, "Closest"
        tree.links.new(env.outputs["Color"], background.inputs["Color"])
    background.inputs["Strength"].default_value = 1.5
    return world


@pytest.mark.parametrize("kind", ["gradient", "environment"])
def test_a_textured_sky_and_its_reflection_as_cycles(fresh, gpu_ready, tmp_path, kind):
    bpy = fresh
    scene = bpy.context.scene
    scene.world = _sky_world(bpy, kind)
    mesh = bpy.data.meshes.new("Floor")
    mesh.from_pydata([(-6, -2, 0), (6, -2, 0), (6, 10, 0), (-6, 10, 0)], [], [(0, 1, 2, 3)])
    mesh.materials.append(node_material(bpy, "Perfect", mirror_material))
    floor = bpy.data.objects.new("Floor", mesh)
    scene.collection.objects.link(floor)
    floor.pass_index = 1
    floor.stencil_passes.role = "MIRROR"
    floor.stencil_passes.mirror_surface = "MATERIAL"
    camera_with_index_pass(bpy, scene, (0.0, -1.5, 1.2), (80, 0, 10), angle=75)
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    scene.cycles.max_bounces = 1
    theirs, index = _render(bpy, scene, tmp_path / "cycles.exr")
    assert index is not None
    sky, mirror = index == 0, index == 1
    assert sky.mean() > 0.2 and mirror.mean() > 0.2
    assert np.ptp(theirs[sky].sum(axis=1)) > 0.3  # the sky varies: a test that can fail
    edge = np.zeros_like(sky)
    for axis in (0, 1):
        for shift in (-1, 1):
            edge |= np.roll(index, shift, axis) != index
            if kind == "environment":  # texel edges
                edge |= np.abs(np.roll(theirs, shift, axis) - theirs).max(axis=2) > 0.01
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours, _ = _render(bpy, scene, tmp_path / f"{executor}.exr")
        for where, what in ((sky & ~edge, "sky"), (mirror & ~edge, "the sky in the mirror")):
            error = np.abs(ours[where] - theirs[where]).max(axis=1)
            assert np.mean(error < 0.02) > 0.97, (kind, executor, what, np.quantile(error, 0.97))
    warnings: list[str] = []
    sky = ext("addon.material_reader").world_color(scene.world, warnings.append)
    assert sky is not None and not isinstance(sky, tuple) and sky.graph is not None and not warnings, warnings
