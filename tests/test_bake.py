"""The bake (DESIGN.md §5): mirror mask, shadow bits, Blender-convention depth, the EXR
layers Blender opens, the Image datablocks, the compositor's ID Mask on them; held to
independent numbers (projected areas, Cycles' own Z pass) and to the reference device."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from conftest import ext, reported
from test_mirror_rigs import plane_object, select


def flat_material(bpy, name, rgb):
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = (*rgb, 1.0)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    return mat


def give(bpy, obj, rgb):
    obj.data.materials.clear()
    obj.data.materials.append(flat_material(bpy, obj.name, rgb))


@pytest.fixture
def wall_room(fresh, gpu_ready):
    return build_wall_room(fresh)


def build_wall_room(bpy):
    """A mirror on a wall (y = 2, both facing −y), a floor, a red Suzanne and a green cube
    in front, a blue cone behind the wall; no lights and a white world, so every
    surface shows exactly its base colour (ambient 1)."""
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)
    wall = plane_object(bpy, "Wall", 8.0, (0, 2.0, 2), (math.radians(90), 0, 0))
    give(bpy, wall, (0.5, 0.5, 0.0))
    mirror = plane_object(bpy, "Mirror", 2.0, (0, 1.99, 1.15), (math.radians(90), 0, 0))
    mirror.scale = (1.5, 1.0, 1.0)
    give(bpy, mirror, (0.0, 0.0, 0.0))
    floor = plane_object(bpy, "Floor", 8.0, (0, -2, 0))
    give(bpy, floor, (0.3, 0.3, 0.3))
    bpy.ops.mesh.primitive_monkey_add(size=0.8, location=(-1.0, 0.3, 1.0))
    monkey = bpy.context.active_object
    monkey.name = "Suzanne"
    give(bpy, monkey, (1.0, 0.0, 0.0))
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(-1.2, -0.2, 0.5))
    cube = bpy.context.active_object
    cube.name = "Cube"
    give(bpy, cube, (0.0, 1.0, 0.0))
    bpy.ops.mesh.primitive_cone_add(location=(0.0, 3.0, 1.5))
    cone = bpy.context.active_object
    cone.name = "Cone"
    give(bpy, cone, (0.0, 0.0, 1.0))
    bpy.ops.object.camera_add(location=(0.6, -5.0, 1.7), rotation=(math.radians(87), 0, math.radians(4)))
    scene.camera = bpy.context.active_object
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    mirror.stencil_passes.mirror_alpha = 0.0
    bpy.context.view_layer.update()
    return bpy


def add_sun(bpy, energy, rotation=(-0.7, 0.4, 0.0), name="Sun"):
    """A sun (its local +Z toward it) and the floor and wall as non-casters."""
    sun = bpy.data.objects.new(name, bpy.data.lights.new(name, "SUN"))
    sun.data.energy = energy
    sun.rotation_euler = rotation
    bpy.context.scene.collection.objects.link(sun)
    for receiver in ("Floor", "Wall"):
        bpy.data.objects[receiver].stencil_passes.cast_shadow = False
    return sun


def multilayer(scene):
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):  # Blender 5.0: the format, then multilayer
        settings.file_format = "OPEN_EXR"
        settings.media_type = "MULTI_LAYER_IMAGE"
    else:
        settings.file_format = "OPEN_EXR_MULTILAYER"


def add_mirror(bpy, mirror, *sources):
    select(bpy, bpy.data.objects[mirror], *(bpy.data.objects[s] for s in sources))
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}


def colour_pixels(color, rgb, tol=1e-4):
    return np.all(np.abs(color[..., :3] - np.asarray(rgb)) < tol, axis=2)


def test_bake_operator_writes_the_layers_blender_opens(wall_room, tmp_path):
    bpy = wall_room
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    path = str(tmp_path / "masks" / "bake_##.exr")  # the folder does not exist yet
    bpy.context.scene.frame_set(7)
    assert bpy.ops.stencil_passes.bake_mask(filepath=path, per_pass=True) == {"FINISHED"}
    written = str(tmp_path / "masks" / "bake_07.exr")
    assert os.listdir(tmp_path / "masks") == ["bake_07.exr"]  # atomic: no temporary left
    channels = ext("addon.exr").read_channels(written)
    layer = bpy.context.view_layer.name
    for c in "RGBA":
        assert channels[f"{layer}.Combined.{c}"].dtype == np.float32
    assert channels[f"{layer}.Depth.Z"].dtype == np.float32
    assert channels[f"{layer}.Stencil.X"].dtype == np.uint32
    assert channels[f"{layer}.Shadow.X"].dtype == np.uint32
    per_pass = sorted({name.split(".")[0] for name in channels if name.startswith("Pass")})
    assert per_pass[0] == "Pass00_clear" and "Pass02_mirror_mark_Mirror" in per_pass
    assert channels["Pass02_mirror_mark_Mirror.Stencil.X"].max() == 1  # raw stencil after the mark
    assert set(np.unique(channels[f"{layer}.Stencil.X"])) == {0, 1}
    # Blender reads it as a multilayer image with our passes.
    image = bpy.data.images.load(written)
    len(image.pixels)  # loads it
    assert image.type == "MULTILAYER"
    # The Image datablocks hold the masks (bottom row first, as Blender stores images).
    mask = bpy.data.images["Stencil Mask"]
    px = np.empty(len(mask.pixels), dtype=np.float32)
    mask.pixels.foreach_get(px)
    px = px.reshape(mask.size[1], mask.size[0], 4)[::-1]
    assert np.array_equal(px[..., 0], channels[f"{layer}.Stencil.X"].astype(np.float32))


def test_depth_is_blenders_z_pass(wall_room, tmp_path):
    """Depth.Z against Cycles' own Z pass of the same frame (independent renderer)."""
    bpy = wall_room
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    result = ext("addon.bake").bake_frame(bpy.context.scene)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.view_layers[0].use_pass_z = True
    multilayer(scene)
    scene.render.filepath = str(tmp_path / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(str(tmp_path / "cycles.exr"))
    z = channels[f"{scene.view_layers[0].name}.Depth.Z"]
    ours = result.depth
    both = (z < 1e9) & (ours < 1e9)
    assert both.mean() > 0.9
    assert np.mean((z >= 1e9) == (ours >= 1e9)) > 0.99  # background where Cycles has none
    # Away from silhouettes (neighbours within 1 %), the distances agree closely.
    smooth = both.copy()
    for axis in (0, 1):
        for shift in (-1, 1):
            smooth &= np.abs(np.roll(z, shift, axis) - z) < 0.01 * z
    rel = np.abs(ours[smooth] - z[smooth]) / z[smooth]
    assert smooth.sum() > 0.7 * both.sum()
    assert np.median(rel) < 1e-4 and np.quantile(rel, 0.99) < 2e-3


def projected_quad_area(bpy, obj, width, height):
    """Pixel area and perimeter of a planar quad's projection by the scene camera."""
    scene = bpy.context.scene
    cam = scene.camera
    depsgraph = bpy.context.evaluated_depsgraph_get()
    proj = np.array(cam.calc_matrix_camera(depsgraph, x=width, y=height))
    view = np.linalg.inv(np.array(cam.matrix_world))
    m = np.array(obj.matrix_world)
    corners = np.array([[*v.co, 1.0] for v in obj.data.vertices]) @ m.T
    clip = corners @ (proj @ view).T
    xy = np.stack([(clip[:, 0] / clip[:, 3] + 1) / 2 * width, (1 - clip[:, 1] / clip[:, 3]) / 2 * height], axis=1)
    x, y = xy[:, 0], xy[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1)))
    perimeter = float(np.linalg.norm(xy - np.roll(xy, 1, axis=0), axis=1).sum())
    return area, perimeter


def test_mirror_mask_area_front_objects_and_behind_the_plane(wall_room):
    bpy = wall_room
    objs = bpy.data.objects
    bake = ext("addon.bake")
    # Mirror only: the mask is the projected quad (within its perimeter in pixels).
    for name in ("Wall", "Floor", "Suzanne", "Cube"):
        objs[name].hide_render = True
    add_mirror(bpy, "Mirror", "Cone")
    result = bake.bake_frame(bpy.context.scene)
    area, perimeter = projected_quad_area(bpy, objs["Mirror"], 160, 120)
    assert area > 2000
    assert abs(int((result.mirror_mask == 1).sum()) - area) <= perimeter
    # The cone is behind the mirror plane: clipped, it never shows in the mirror.
    assert not colour_pixels(result.color, (0.0, 0.0, 1.0))[result.mirror_mask == 1].any()
    # An object in front hides both mask and reflection where it covers the mirror.
    for name in ("Suzanne", "Cube"):
        objs[name].hide_render = False
    covered = bake.bake_frame(bpy.context.scene)
    red = colour_pixels(covered.color, (1.0, 0.0, 0.0))
    assert red.sum() > 50
    assert not (covered.mirror_mask[red] != 0).any()
    assert (result.mirror_mask[red] == 1).sum() > 0  # that part of the mirror was visible before


def test_each_mirror_reflects_its_own_sources_and_the_rig_decides(wall_room):
    bpy = wall_room
    objs = bpy.data.objects
    bake = ext("addon.bake")
    second = plane_object(bpy, "Side Mirror", 1.0, (1.6, 0.0, 1.0), (math.radians(90), 0, math.radians(30)))
    give(bpy, second, (0.0, 0.0, 0.0))
    second.stencil_passes.mirror_alpha = 0.0
    add_mirror(bpy, "Mirror", "Suzanne", "Floor")
    add_mirror(bpy, "Side Mirror", "Cube", "Floor")
    result = bake.bake_frame(bpy.context.scene)
    assert result.mirrors == ["Mirror", "Side Mirror"]
    assert set(np.unique(result.mirror_mask)) == {0, 1, 2}
    red, green = colour_pixels(result.color, (1, 0, 0)), colour_pixels(result.color, (0, 1, 0))
    in_1, in_2 = result.mirror_mask == 1, result.mirror_mask == 2
    assert (red & in_1).sum() > 30 and not (green & in_1).any()    # the main mirror: Suzanne only
    assert not (red & in_2).any()                                   # the side mirror: no Suzanne
    # Hiding the generated reflection (for render) takes it out of the bake.
    refl = next(o for o in objs if o.stencil_passes.rig_kind == "REFLECTION"
                and o.stencil_passes.rig_source == objs["Suzanne"])
    refl.hide_render = True
    hidden = bake.bake_frame(bpy.context.scene)
    assert not (colour_pixels(hidden.color, (1, 0, 0)) & in_1).any()
    refl.hide_render = False
    # Another material on the reflection (object-linked slot) changes its colour in the bake.
    refl.data.materials.append(None)
    refl.material_slots[0].link = "OBJECT"
    refl.material_slots[0].material = flat_material(bpy, "Gold", (1.0, 0.8, 0.0))
    gold = bake.bake_frame(bpy.context.scene)
    assert (colour_pixels(gold.color, (1.0, 0.8, 0.0)) & in_1).sum() == (red & in_1).sum()


def test_recursion_levels_and_gpu_equals_reference(wall_room):
    bpy = wall_room
    objs = bpy.data.objects
    bake = ext("addon.bake")
    # A second mirror facing the first: recursion shows mirrors in mirrors.
    back = plane_object(bpy, "Back Mirror", 4.0, (0, -3.0, 1.5), (math.radians(-90), 0, 0))
    give(bpy, back, (0.0, 0.0, 0.0))
    objs["Camera"].location = (0.6, -2.5, 1.7)
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    add_mirror(bpy, "Back Mirror", "Suzanne", "Cube", "Floor")
    scene = bpy.context.scene
    previous = None
    for depth in (0, 1, 2, 3):
        scene.stencil_passes.mirror_depth = depth
        gpu = bake.bake_frame(scene)
        ref = bake.bake_frame(scene, executor="REFERENCE")
        assert np.mean(gpu.mirror_mask == ref.mirror_mask) > 0.999, depth
        assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995, depth
        reflect_levels = {p.level for p in gpu.passes if p.kind == "reflect"}
        assert reflect_levels == set(range(1, depth + 1)), depth
        if previous is not None:
            assert np.array_equal(previous.mirror_mask, gpu.mirror_mask)  # the mask is level 0
        previous = gpu


def test_shadow_bits_per_light(wall_room):
    bpy = wall_room
    objs = bpy.data.objects
    bake = ext("addon.bake")
    for i, rotation in enumerate(((-0.7, 0.4, 0.0), (-0.6, -0.5, 0.0))):
        sun = bpy.data.objects.new(f"Sun{i}", bpy.data.lights.new(f"Sun{i}", "SUN"))
        sun.data.energy = 1e-6  # shading (nearly) unchanged; shadows cast (energy 0: none)
        sun.rotation_euler = rotation
        bpy.context.scene.collection.objects.link(sun)
    objs["Floor"].stencil_passes.role = "RECEIVER"
    for name in ("Floor", "Wall"):
        objs[name].stencil_passes.cast_shadow = False
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    gpu = bake.bake_frame(bpy.context.scene)
    ref = bake.bake_frame(bpy.context.scene, executor="REFERENCE")
    assert gpu.lights == ["Sun0", "Sun1"]
    bits = set(np.unique(gpu.shadow_mask).tolist())
    assert {1, 2} <= bits
    # Darkened exactly there: floor grey 0.3 at shadow alpha 0.5 (0.075 where both overlap).
    one = gpu.shadow_mask == 1
    assert np.allclose(gpu.color[one & (gpu.mirror_mask == 0)][:, 0], 0.15, atol=1e-3)
    assert (gpu.shadow_mask[gpu.mirror_mask == 1] > 0).sum() > 0  # seen in the mirror too
    assert np.mean(gpu.shadow_mask == ref.shadow_mask) > 0.999


def test_id_mask_isolates_mirror_one_in_a_workbench_render(wall_room, tmp_path):
    bpy = wall_room
    add_mirror(bpy, "Mirror", "Suzanne")
    bpy.ops.stencil_passes.bake_mask(filepath=str(tmp_path / "mask_####.exr"))
    scene = bpy.context.scene
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "MATERIAL"
    scene.display.render_aa = "OFF"
    scene.view_settings.view_transform = "Standard"
    if hasattr(scene, "compositing_node_group"):  # Blender 5.0+
        tree = bpy.data.node_groups.new("Stencil Comp", "CompositorNodeTree")
        scene.compositing_node_group = tree
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        out = tree.nodes.new("NodeGroupOutput")
        out_socket = out.inputs[0]
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
        out = tree.nodes.new("CompositorNodeComposite")
        out_socket = out.inputs["Image"]
    layers = tree.nodes.new("CompositorNodeRLayers")
    image = tree.nodes.new("CompositorNodeImage")
    image.image = bpy.data.images["Stencil Mask"]
    id_mask = tree.nodes.new("CompositorNodeIDMask")
    if "Index" in id_mask.inputs:
        id_mask.inputs["Index"].default_value = 1
    else:
        id_mask.index = 1
    set_alpha = tree.nodes.new("CompositorNodeSetAlpha")
    tree.links.new(image.outputs["Image"], id_mask.inputs[0])
    tree.links.new(layers.outputs["Image"], set_alpha.inputs["Image"])
    tree.links.new(id_mask.outputs[0], set_alpha.inputs["Alpha"])
    tree.links.new(set_alpha.outputs[0], out_socket)
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(tmp_path / "comp.exr")
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(str(tmp_path / "comp.exr"))
    alpha = next(v for k, v in channels.items() if k.endswith("A"))
    baked = ext("addon.exr").read_channels(str(tmp_path / "mask_0001.exr"))
    mask = baked[f"{bpy.context.view_layer.name}.Stencil.X"] == 1
    assert mask.sum() > 1000
    assert np.array_equal(alpha > 0.5, mask)
    # Those are the mirror's pixels in Workbench's own render: its flat black.
    rgb = np.stack([v for k, v in sorted(channels.items()) if k[-1] in "BGR"], axis=-1)
    assert np.mean(np.abs(rgb[mask]).max(axis=1) < 0.02) > 0.98


def test_bake_refuses_bad_input_with_the_fix(wall_room, tmp_path):
    bpy = wall_room
    bake = ext("addon.bake")
    scene = bpy.context.scene
    with reported(match=r"Nothing to bake in scene .* no mirror and no shadow receiver"):
        bpy.ops.stencil_passes.bake_mask(filepath=str(tmp_path / "a.exr"))
    add_mirror(bpy, "Mirror", "Suzanne")
    with reported(match=r"does not end in \.exr"):
        bpy.ops.stencil_passes.bake_mask(filepath=str(tmp_path / "a.png"))
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with reported(match=r"Cannot write the bake to .*: choose a folder"):
        bpy.ops.stencil_passes.bake_mask(filepath=str(blocker / "a.exr"))
    import gpu

    limit = gpu.capabilities.max_texture_size_get()
    scene.render.resolution_x = limit + 1
    with pytest.raises(bake.SceneError, match=f"exceeds the GPU's maximum texture size {limit}"):
        bake.bake_frame(scene)
    scene.render.resolution_x = 160
    camera = scene.camera
    scene.camera = None
    with reported(match="needs an active camera: the bake renders from it"):
        bpy.ops.stencil_passes.bake_mask(filepath=str(tmp_path / "a.exr"))  # the poll says why
    with pytest.raises(bake.SceneError, match="has no camera: add one and make it active"):
        bake.bake_frame(scene)
    scene.camera = camera
    assert "Stencil Mask" not in bpy.data.images and not list(tmp_path.glob("*.exr"))


def test_dropping_surely_culled_shadow_triangles_changes_no_pixel(wall_room):
    """The GPU drops a closed caster's light-back-facing triangles before its shadow
    draws (DrawPass.culled_facing); the rasterizer would cull them: same buffers."""
    import dataclasses

    bpy = wall_room
    objs = bpy.data.objects
    add_sun(bpy, 0.0)
    objs["Floor"].stencil_passes.role = "RECEIVER"
    objs["Suzanne"].hide_render = True  # not a closed surface: its shadow is not culled
    add_mirror(bpy, "Mirror", "Cube", "Floor")
    scene = bpy.context.scene
    glue, passes_mod, runtime = ext("addon.blender_scene"), ext("addon.core.passes"), ext("addon.runtime")
    extracted = glue.extract_scene(scene, bpy.context.view_layer, bpy.context.evaluated_depsgraph_get(), 160, 120)
    seq = passes_mod.stencil_passes(extracted.scene, extracted.geometry, extracted.mirrors, extracted.casters,
                                    extracted.receivers)
    hinted = [p for p in seq if getattr(p, "culled_facing", None) is not None]
    assert {p.level for p in hinted} == {0, 1}  # direct and in the mirror
    plain = [dataclasses.replace(p, culled_facing=None) if p in hinted else p for p in seq]
    device = runtime.gpu_device(160, 120, "D24_UNORM_S8_UINT")
    passes_mod.run_passes(device, extracted.scene, seq)  # meshes drawn once: now kept ones
    device = runtime.gpu_device(160, 120, "D24_UNORM_S8_UINT")
    passes_mod.run_passes(device, extracted.scene, seq)
    assert device.dropped_triangles > 0
    a = (device.color, device.depth, device.stencil)
    device = runtime.gpu_device(160, 120, "D24_UNORM_S8_UINT")
    passes_mod.run_passes(device, extracted.scene, plain)
    assert device.dropped_triangles == 0
    for x, y in zip(a, (device.color, device.depth, device.stencil), strict=True):
        assert np.array_equal(x, y)
    ref = passes_mod.run_passes(ext("addon.core.raster").ReferenceDevice(160, 120), extracted.scene, seq)
    assert np.mean(ref.stencil == a[2]) > 0.999


@pytest.mark.parametrize("executor", ["REFERENCE", "GPU"])
def test_msaa_bakes_report_sample_zero(wall_room, executor, tmp_path):
    """With MSAA the bake's masks (and stencil, Z) are sample 0's, the stated rule: a 4×
    bake's mirror mask equals a one-sample bake through a camera shifted by sample 0's
    offset (−2/16, −6/16 px: Blender's shift is in units of the larger side, y up), while
    its colour is the resolve (the mirror's rim mixes mirror and wall)."""
    bpy = wall_room
    scene = bpy.context.scene
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    bake = ext("addon.bake")
    plain = bake.bake_frame(scene, executor=executor)
    scene.stencil_passes.sample_count = "4"
    msaa = bake.bake_frame(scene, executor=executor)
    scene.stencil_passes.sample_count = "1"
    scene.camera.data.shift_x = -2 / 16 / 160
    scene.camera.data.shift_y = 6 / 16 / 160
    shifted = bake.bake_frame(scene, executor=executor)
    same = np.mean(msaa.mirror_mask == shifted.mirror_mask)
    assert same >= 0.999, same
    assert np.any(plain.mirror_mask != msaa.mirror_mask)  # the shift mattered
    # The rim: pixels neither wall nor mirror colour in the resolve, none in the plain bake.
    wall = colour_pixels(plain.color, (0.5, 0.5, 0.0))
    rim = np.zeros_like(wall)
    for axis in (0, 1):
        for step in (1, -1):
            rim |= np.roll(plain.mirror_mask != 0, step, axis) & wall
    mixed = rim & ~colour_pixels(msaa.color, (0.5, 0.5, 0.0), 1e-3)
    assert mixed.sum() > 20, mixed.sum()
    # The EXR says so, for readers without this code.
    header = ext("addon.exr").read_attributes(bake.write_exr(msaa, str(tmp_path / "msaa.exr")))
    assert header["stencilPasses/sampleCount"] == "4"
    assert "sample 0" in header["stencilPasses/perPixel"]
