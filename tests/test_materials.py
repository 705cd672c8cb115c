"""Materials and worlds as Cycles shades them (part of #19): the Emission shader and the
Principled BSDF's emission, a world-less scene black, a World Background fed by RGB and
Value nodes. Each compared with a Cycles render of the same scene (1 sample, pixel
centres, Standard view, scene-linear EXR)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext, node_material, node_world
from test_mirror_rigs import plane_object
from test_shadow_rigs import render_linear


def emission(tree, rgb, strength):
    node = tree.nodes.new("ShaderNodeEmission")
    node.inputs["Color"].default_value = (*rgb, 1.0)
    node.inputs["Strength"].default_value = strength
    return node.outputs[0]


def principled_glow(tree, rgb, strength):
    node = tree.nodes.new("ShaderNodeBsdfPrincipled")
    node.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    (node.inputs.get("Emission Color") or node.inputs["Emission"]).default_value = (*rgb, 1.0)
    node.inputs["Emission Strength"].default_value = strength
    return node.outputs[0]


@pytest.fixture
def stage(fresh, gpu_ready):
    """Two planes seen from straight above, no light, no world."""
    bpy = fresh
    scene = bpy.context.scene
    scene.world = None
    left = plane_object(bpy, "Glow", 1.2, (-0.9, 0.0, 0.0))
    left.data.materials.append(node_material(bpy, "Emission", lambda t: emission(t, (0.2, 0.5, 1.0), 2.0)))
    right = plane_object(bpy, "Principled glow", 1.2, (0.9, 0.0, 0.0))
    right.data.materials.append(node_material(bpy, "Principled", lambda t: principled_glow(t, (1.0, 0.3, 0.1), 1.5)))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, 0.0, 5.0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 96, 48
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return bpy


def rgb_of(bpy, scene, path):
    render_linear(bpy, scene, path)
    channels = ext("addon.exr").read_channels(str(path))
    return np.stack([next(v for k, v in channels.items() if k.endswith(f".{c}") or k == c) for c in "RGB"], axis=-1)


def both(bpy, tmp_path):
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    cycles = rgb_of(bpy, scene, tmp_path / "cycles.exr")
    scene.render.engine = "STENCIL_PASSES"
    ours = rgb_of(bpy, scene, tmp_path / "ours.exr")
    return cycles, ours


def test_emission_and_no_world_as_cycles(stage, tmp_path):
    bpy = stage
    cycles, ours = both(bpy, tmp_path)
    glow = cycles.max(axis=2) > 0.05
    assert glow.sum() > 700
    # The Emission shader (0.2, 0.5, 1) × 2 is (0.4, 1, 2); the Principled's (1, 0.3, 0.1) × 1.5.
    left, right = glow.copy(), glow.copy()
    left[:, 48:] = False
    right[:, :48] = False
    assert np.allclose(np.median(cycles[left], axis=0), (0.4, 1.0, 2.0), rtol=0.01)
    assert np.allclose(np.median(cycles[right], axis=0), (1.5, 0.45, 0.15), rtol=0.01)
    assert np.abs(ours[glow] - cycles[glow]).max() < 0.01 * 2.0
    # No world: black around them, as Cycles (it was 0.05 grey).
    assert np.abs(ours[~glow]).max() < 1e-6 and np.abs(cycles[~glow]).max() < 1e-6
    # The same on the reference device.
    scene = bpy.context.scene
    scene.stencil_passes.executor = "REFERENCE"
    reference = rgb_of(bpy, scene, tmp_path / "reference.exr")
    assert np.abs(reference - ours).max() < 1e-5


def _background_beside(bpy, tmp_path, world):
    """``stage`` under ``world`` (its Viewport Display colour 0.9 grey: what a fallback
    would show), Cycles and ours: the background pixels beside the planes of each."""
    world.color = (0.9, 0.9, 0.9)
    bpy.context.scene.world = world
    cycles, ours = both(bpy, tmp_path)
    sky = np.zeros(cycles.shape[:2], dtype=bool)
    sky[:, :2] = sky[:, -2:] = True
    return cycles[sky], ours[sky]


def test_a_node_fed_world_background_as_cycles(stage, tmp_path):
    bpy = stage
    world, tree, background = node_world(bpy, "Fed")
    rgb = tree.nodes.new("ShaderNodeRGB")
    rgb.outputs[0].default_value = (0.1, 0.2, 0.3, 1.0)
    value = tree.nodes.new("ShaderNodeValue")
    value.outputs[0].default_value = 2.0
    tree.links.new(rgb.outputs[0], background.inputs["Color"])
    tree.links.new(value.outputs[0], background.inputs["Strength"])
    cycles, ours = _background_beside(bpy, tmp_path, world)
    assert np.allclose(cycles, (0.2, 0.4, 0.6), rtol=0.01)
    assert np.abs(ours - cycles).max() < 0.005


def test_a_light_of_energy_0_casts_no_shadow_on_a_role_receiver(fresh, gpu_ready):
    """#19 point 5: as in Cycles (and in the shadow rigs), a light of energy 0 darkens
    nothing on a receiver given the role (it darkened 1270 px)."""
    from test_bake import add_sun, build_wall_room

    bpy = build_wall_room(fresh)
    objs = bpy.data.objects
    sun = add_sun(bpy, 1.0)
    objs["Floor"].stencil_passes.role = "RECEIVER"
    bake = ext("addon.bake")
    assert (bake.bake_frame(bpy.context.scene).shadow_mask > 0).sum() > 200
    sun.data.energy = 0.0
    bpy.context.view_layer.update()
    assert (bake.bake_frame(bpy.context.scene).shadow_mask > 0).sum() == 0


def lit_plane(bpy, material):
    """One plane under a sun straight above, a camera above it, no world."""
    scene = bpy.context.scene
    scene.world = None
    plane = plane_object(bpy, "Plane", 1.6)
    plane.data.materials.append(material)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 3.0
    scene.collection.objects.link(sun)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, 0.0, 5.0)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 48, 48
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return plane


def diffuse(tree, rgb=(0.8, 0.8, 0.8), image=None):
    node = tree.nodes.new("ShaderNodeBsdfDiffuse")
    node.inputs["Color"].default_value = (*rgb, 1.0)
    if image is not None:
        tex = tree.nodes.new("ShaderNodeTexImage")
        tex.image = image
        tree.links.new(tex.outputs["Color"], node.inputs["Color"])
    return node.outputs[0]


def test_a_mix_shader_as_cycles(fresh, gpu_ready, tmp_path):
    """#19 point 1: Mix Shader (0.3) of an Emission (red) and a Diffuse (0.8 grey) lit by a
    sun: within 3 % of Cycles on every lit pixel (0.7 of the glow, 0.3 of the diffuse)."""
    bpy = fresh

    def mixed(tree):
        mix = tree.nodes.new("ShaderNodeMixShader")
        mix.inputs[0].default_value = 0.3
        tree.links.new(emission(tree, (1.0, 0.0, 0.0), 1.0), mix.inputs[1])
        tree.links.new(diffuse(tree), mix.inputs[2])
        return mix.outputs[0]

    lit_plane(bpy, node_material(bpy, "Mixed", mixed))
    cycles, ours = both(bpy, tmp_path)
    lit = cycles.max(axis=2) > 0.05
    assert lit.sum() > 300
    assert np.allclose(np.median(ours[lit], axis=0), np.median(cycles[lit], axis=0), rtol=0.03)
    assert np.mean(np.abs(ours[lit] - cycles[lit]).max(axis=1) <= 0.05 * cycles[lit].max(axis=1)) > 0.95
    assert np.median(cycles[lit][:, 0]) > 2 * np.median(cycles[lit][:, 1])  # the glow shows: it is red


def test_a_missing_image_is_magenta_with_a_warning(fresh, gpu_ready, tmp_path):
    bpy = fresh
    image = bpy.data.images.new("Gone", 4, 4)
    image.source = "FILE"
    image.filepath = str(tmp_path / "no such file.png")
    lit_plane(bpy, node_material(bpy, "Lost", lambda t: diffuse(t, image=image)))
    cycles, ours = both(bpy, tmp_path)
    lit = cycles.max(axis=2) > 0.05
    assert lit.sum() > 300
    assert np.median(cycles[lit][:, 1]) < 0.01 < np.median(cycles[lit][:, 0])  # Cycles: magenta
    assert np.allclose(np.median(ours[lit], axis=0), np.median(cycles[lit], axis=0), rtol=0.03, atol=0.005)
    scene = bpy.context.scene
    scene.stencil_passes.executor = "GPU"
    with_role = bpy.data.objects["Plane"]
    with_role.stencil_passes.role = "RECEIVER"  # (the bake needs a receiver or a mirror)
    baked = ext("addon.bake").bake_frame(scene)
    assert "Material 'Lost': image 'Gone' of node 'Image Texture' is missing: shown magenta, as Blender does" \
        in baked.warnings


def test_a_node_outside_the_set_shows_the_display_colour_with_a_warning(fresh, gpu_ready):
    bpy = fresh

    def toon(tree):
        return tree.nodes.new("ShaderNodeBsdfToon").outputs[0]

    mat = node_material(bpy, "Cartoon", toon)
    mat.diffuse_color = (0.1, 0.6, 0.2, 1.0)
    plane = lit_plane(bpy, mat)
    plane.stencil_passes.role = "RECEIVER"
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    assert baked.warnings.count("Material 'Cartoon': node 'Toon BSDF' (Toon BSDF) is not one the stencil render "
                                "reads") == 1
    centre = baked.color[24, 24, :3]
    assert centre[1] > 1.5 * centre[0] and centre[1] > 1.5 * centre[2]  # its display colour (and a highlight)


def test_principled_layers_not_drawn_are_named_once(fresh, gpu_ready):
    """A Principled BSDF with Coat and Transmission weights (one of them fed by a node)
    draws its base layers and names the others once; the default Principled names none."""
    bpy = fresh
    mat = bpy.data.materials.new("Lacquer")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    warnings: list[str] = []
    ext("addon.blender_scene")._material(mat, None, warnings)
    assert warnings == []
    bsdf.inputs["Coat Weight"].default_value = 0.6
    value = mat.node_tree.nodes.new("ShaderNodeMath")
    mat.node_tree.links.new(value.outputs[0], bsdf.inputs["Transmission Weight"])
    material = ext("addon.blender_scene")._material(mat, None, warnings)
    assert warnings == ["Material 'Lacquer': the Coat, Transmission layers of 'Principled BSDF' are not drawn "
                        "(the stencil render draws its base, specular and emission)"], warnings
    assert material.base_color[:3] == pytest.approx((0.8, 0.8, 0.8), abs=1e-6)  # its base layer, still drawn


@pytest.mark.parametrize("rigged", [False, True])
def test_a_glass_pane_in_a_mirror_as_seen_directly(fresh, gpu_ready, tmp_path, rigged):
    """#19 point 4: a 50 % pane in front of a box, seen in a mirror from camera B, equals
    the pane seen directly from A, the reflection of B (mirror hidden), flipped left to
    right: blended over the box (0.5, 0.5, 0), not drawn opaque; within 1/255 on the
    mirror's pixels, on both devices; a mirror given the role and a mirror rig."""
    import math

    from test_mirror_rigs import select

    bpy = fresh
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("White")
    scene.world.color = (1.0, 1.0, 1.0)  # ambient 1: every surface shows its base colour
    mirror = plane_object(bpy, "Mirror", 4.0, (0.0, 0.0, 1.0), (math.radians(90), 0, 0))
    mirror.stencil_passes.role = "MIRROR"
    mirror.stencil_passes.mirror_alpha = 0.0
    box = plane_object(bpy, "Box", 1.2, (-2.0, -1.5, 1.0), (math.radians(90), 0, 0))
    box.data.materials.append(node_material(bpy, "Green", lambda t: diffuse(t, (0.0, 1.0, 0.0))))

    def glass(tree):
        mix = tree.nodes.new("ShaderNodeMixShader")
        mix.inputs[0].default_value = 0.5
        tree.links.new(tree.nodes.new("ShaderNodeBsdfTransparent").outputs[0], mix.inputs[1])
        tree.links.new(diffuse(tree, (1.0, 0.0, 0.0)), mix.inputs[2])
        return mix.outputs[0]

    pane = plane_object(bpy, "Pane", 0.8, (-2.0, -0.8, 1.0), (math.radians(90), 0, 0))
    pane.data.materials.append(node_material(bpy, "Glass", glass))
    for obj in (box, pane):
        obj.data.materials[0].use_backface_culling = False
    cams = {}
    for name, y, yaw in (("B", -4.0, 31.0), ("A", 4.0, 180.0 - 31.0)):
        cam = bpy.data.objects.new(name, bpy.data.cameras.new(name))
        scene.collection.objects.link(cam)
        cam.location, cam.rotation_euler = (2.0, y, 1.0), (math.radians(90), 0.0, math.radians(yaw))
        cams[name] = cam
    scene.render.resolution_x, scene.render.resolution_y = 120, 80
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    if rigged:
        select(bpy, mirror, box, pane)
        assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    bake = ext("addon.bake")
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("GPU", "REFERENCE"):
        scene.stencil_passes.executor = executor
        scene.camera = cams["B"]
        bpy.context.view_layer.update()
        inside = bake.bake_frame(scene, executor=executor).mirror_mask > 0
        through = rgb_of(bpy, scene, tmp_path / f"through_{executor}.exr")
        scene.camera = cams["A"]
        mirror.hide_render = True
        bpy.context.view_layer.update()
        try:
            direct = rgb_of(bpy, scene, tmp_path / f"direct_{executor}.exr")
        finally:
            mirror.hide_render = False
        assert inside.sum() > 2000, executor
        blended = np.all(np.abs(through - (0.5, 0.5, 0.0)) < 1 / 255, axis=2) & inside
        assert blended.sum() > 100, (executor, int(blended.sum()))
        flipped = direct[:, ::-1]
        # Away from silhouettes (a pixel centre on an edge goes to one side by the fill
        # rule, which a left-right flip does not keep).
        flat = inside.copy()
        for axis in (0, 1):
            for step in (-1, 1):
                flat &= np.abs(np.roll(flipped, step, axis) - flipped).max(axis=2) < 1e-6
        close = np.abs(through[flat] - flipped[flat]).max(axis=1) <= 1 / 255
        assert flat.sum() > 0.8 * inside.sum() and close.mean() > 0.999, (executor, float(close.mean()))


def test_a_reflection_takes_its_sources_object_linked_material(fresh, gpu_ready):
    """#19 point 5: a source whose slot is linked to the object (red) over its mesh's
    material (green): its rig reflection shows red in the bake, slot by slot; a material
    the user links on the reflection itself still wins."""
    from test_bake import build_wall_room
    from test_mirror_rigs import select

    bpy = build_wall_room(fresh)
    objs = bpy.data.objects
    cube = objs["Cube"]  # green through its mesh
    red = node_material(bpy, "Red", lambda t: diffuse(t, (1.0, 0.0, 0.0)))
    cube.material_slots[0].link = "OBJECT"
    cube.material_slots[0].material = red
    bpy.data.objects.remove(objs["Suzanne"])  # (red too: only the cube is red now)
    bpy.context.view_layer.update()
    select(bpy, objs["Mirror"], cube)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    inside = baked.mirror_mask == 1
    is_red = np.all(np.abs(baked.color[..., :3] - (1, 0, 0)) < 1e-3, axis=2)
    is_green = np.all(np.abs(baked.color[..., :3] - (0, 1, 0)) < 1e-3, axis=2)
    assert (is_red & inside).sum() > 20 and not (is_green & inside).any()
    assert (is_red & ~inside).sum() > 20  # the cube itself, seen directly
    reflection = objs["Cube (reflected in Mirror)"]
    blue = node_material(bpy, "Blue", lambda t: diffuse(t, (0.0, 0.0, 1.0)))
    if not reflection.material_slots:
        reflection.data.materials.append(None)
    reflection.material_slots[0].link = "OBJECT"
    reflection.material_slots[0].material = blue
    bpy.context.view_layer.update()
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    is_blue = np.all(np.abs(baked.color[..., :3] - (0, 0, 1)) < 1e-3, axis=2)
    assert (is_blue & (baked.mirror_mask == 1)).sum() > 20


def principled(tree, base=(0.8, 0.8, 0.8), metallic=0.0, roughness=0.5):
    node = tree.nodes.new("ShaderNodeBsdfPrincipled")
    node.inputs["Base Color"].default_value = (*base, 1.0)
    node.inputs["Metallic"].default_value = metallic
    node.inputs["Roughness"].default_value = roughness
    return node.outputs[0]


@pytest.mark.parametrize("kind, tilt", [("default", 0.0), ("default", 30.0), ("metallic", 0.0),
                                        ("metallic", 30.0), ("glossy mix", 20.0)])
def test_a_principled_bsdf_shares_its_energy_as_cycles(fresh, gpu_ready, tmp_path, kind, tilt):
    """#19 point 2: a default Principled BSDF (its specular layer takes its share of the
    light from the diffuse), a gold-like metal, and a Mix of Diffuse and Glossy, lit by
    a sun straight above or tilted, seen from above: the median ratio to Cycles within
    3 % and 95 % of the lit pixels within 5 % (both devices)."""
    bpy = fresh
    if kind == "default":
        build = principled
    elif kind == "metallic":
        def build(tree):
            return principled(tree, (0.9, 0.6, 0.3), 1.0, 0.4)
    else:
        def build(tree):
            mix = tree.nodes.new("ShaderNodeMixShader")
            mix.inputs[0].default_value = 0.25
            glossy = tree.nodes.new("ShaderNodeBsdfAnisotropic" if bpy.app.version < (4, 0, 0)
                                    else "ShaderNodeBsdfGlossy")
            glossy.inputs["Roughness"].default_value = 0.5
            tree.links.new(diffuse(tree), mix.inputs[1])
            tree.links.new(glossy.outputs[0], mix.inputs[2])
            return mix.outputs[0]
    lit_plane(bpy, node_material(bpy, kind, build))
    sun = bpy.data.objects["Sun"]
    sun.rotation_euler = (np.radians(tilt), 0.0, 0.0)
    sun.data.angle = 0.0
    scene = bpy.context.scene
    cycles, _ = both(bpy, tmp_path)
    lit = cycles.max(axis=2) > 0.02
    assert lit.sum() > 300
    lit_as_cycles(bpy, scene, tmp_path, cycles, lit)


def lit_as_cycles(bpy, scene, tmp_path, cycles, lit):
    """#19 point 2's measure, on both devices: over the ``lit`` pixels, the median ratio
    to Cycles within 3 % and 95 % of the pixels within 5 %."""
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours = rgb_of(bpy, scene, tmp_path / f"{executor}.exr")
        ratio = ours[lit].sum(axis=1) / cycles[lit].sum(axis=1)
        assert abs(np.median(ratio) - 1.0) < 0.03, (executor, np.median(ratio))
        assert np.mean(np.abs(ratio - 1.0) <= 0.05) > 0.95, (executor, np.quantile(np.abs(ratio - 1), 0.95))


def test_the_view_transforms_curves_as_cycles(stage, tmp_path):
    """#19 point 3: the view transform's Use Curves (a lifted curve) applies to the
    stencil render's PNG as to Cycles': Blender's colour management writes both."""
    from test_render_like_blender import _png_pixels

    bpy = stage
    scene = bpy.context.scene
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.use_curve_mapping = True
    curve = scene.view_settings.curve_mapping.curves[3]
    curve.points.new(0.35, 0.6)
    scene.view_settings.curve_mapping.update()
    scene.render.image_settings.file_format = "PNG"
    if hasattr(scene.render.image_settings, "media_type"):
        scene.render.image_settings.media_type = "IMAGE"
    scene.render.dither_intensity = 0.0
    pixels = {}
    for engine in ("CYCLES", "STENCIL_PASSES"):
        scene.render.engine = engine
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
        scene.cycles.filter_width = 0.01
        scene.render.filepath = str(tmp_path / f"{engine}.png")
        bpy.ops.render.render(write_still=True)
        pixels[engine] = _png_pixels(bpy, scene.render.filepath)
    ours, theirs = pixels["STENCIL_PASSES"], pixels["CYCLES"]
    glow = theirs[..., :3].max(axis=2) > 10
    for axis in (0, 1):  # inside the planes: no edge pixel
        for shift in (-1, 1):
            glow &= np.roll(glow, shift, axis)
    assert glow.sum() > 500
    assert np.abs(ours[glow] - theirs[glow]).max() <= 1
    scene.view_settings.use_curve_mapping = False  # the curve changes the picture: a test that can fail
    bpy.ops.render.render(write_still=True)
    flat = _png_pixels(bpy, scene.render.filepath)
    assert np.abs(flat[glow] - ours[glow]).max() > 10


def test_a_world_background_through_a_node_chain_as_cycles(stage, tmp_path):
    """#19 point 3: the Background colour through the reader's node set (a Mix of two RGB
    nodes, then a Hue/Saturation; the strength a Math node): as Cycles."""
    bpy = stage
    world, tree, background = node_world(bpy, "Chain")
    a, b = tree.nodes.new("ShaderNodeRGB"), tree.nodes.new("ShaderNodeRGB")
    a.outputs[0].default_value = (0.6, 0.1, 0.05, 1.0)
    b.outputs[0].default_value = (0.05, 0.2, 0.5, 1.0)
    mix = tree.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.inputs["Factor"].default_value = 0.3
    tree.links.new(a.outputs[0], mix.inputs[6])
    tree.links.new(b.outputs[0], mix.inputs[7])
    hsv = tree.nodes.new("ShaderNodeHueSaturation")
    hsv.inputs["Hue"].default_value = 0.6
    tree.links.new(mix.outputs[2], hsv.inputs["Color"])
    strength = tree.nodes.new("ShaderNodeMath")
    strength.operation = "MULTIPLY"
    strength.inputs[0].default_value, strength.inputs[1].default_value = 0.5, 3.0
    tree.links.new(hsv.outputs[0], background.inputs["Color"])
    tree.links.new(strength.outputs[0], background.inputs["Strength"])
    cycles, ours = _background_beside(bpy, tmp_path, world)
    assert np.abs(cycles - 0.9 * 1.5).max() > 0.1  # not the fallback
    assert np.abs(ours - cycles).max() < 0.005
