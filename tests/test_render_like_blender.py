"""The stencil render draws what Blender renders, lit as Blender lights it, and delivers
frames the way Blender does (issue: render like Blender).

Most scenes here are seen from above by an orthographic camera (10 × 10 m onto 100 × 100
pixels: world (x, y) is pixel column (x + 5) · 10, row (5 − y) · 10), lit by nothing
but a white ambient, so every object shows exactly its base colour: a pixel says which
object it is. Lighting is held against Cycles (direct light, 1 sample at pixel centres).
"""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from conftest import ext, reported

SIZE = 100


# -- scene helpers ------------------------------------------------------------------------


def top_view(bpy, size=SIZE):
    """An empty scene with a top-down orthographic camera over [-5, 5]², a white
    ambient (World colour), a black background, no lights."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.type = "ORTHO"
    cam.data.ortho_scale = 10.0
    cam.location = (0.0, 0.0, 20.0)
    scene.collection.objects.link(cam)
    scene.camera = cam
    scene.render.resolution_x = scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    world = bpy.data.worlds.new("World")
    world.color = (1.0, 1.0, 1.0)  # the ambient light: shows base colours exactly
    scene.world = world
    background(bpy, world, (0.0, 0.0, 0.0), 1.0)
    return scene


def background(bpy, world, rgb, strength):
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    node = next(n for n in world.node_tree.nodes if n.type == "BACKGROUND")
    node.inputs["Color"].default_value = (*rgb, 1.0)
    node.inputs["Strength"].default_value = strength


def flat(bpy, name, rgb, backface_culling=False):
    mat = bpy.data.materials.get(name) or bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    bsdf.inputs["Roughness"].default_value = 1.0
    bsdf.inputs["Specular IOR Level"].default_value = 0.0  # pure Lambert
    mat.diffuse_color = (*rgb, 1.0)
    mat.use_backface_culling = backface_culling
    return mat


def square(bpy, name, x, y, size=1.0, z=0.0, rgb=(1.0, 0.0, 0.0), collection=None, down=False):
    """A square plane of side ``size`` centred at (x, y, z), facing up (or down)."""
    h = size / 2
    mesh = bpy.data.meshes.new(name)
    quad = [(0, 1, 2, 3)] if not down else [(3, 2, 1, 0)]
    mesh.from_pydata([(-h, -h, 0), (h, -h, 0), (h, h, 0), (-h, h, 0)], [], quad)
    mesh.materials.append(flat(bpy, f"{name} colour", rgb))
    obj = bpy.data.objects.new(name, mesh)
    obj.location = (x, y, z)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj


def pixel(x, y, size=SIZE):
    """(row, column) of world (x, y) in the top view."""
    return int((5.0 - y) * size / 10.0), int((x + 5.0) * size / 10.0)


def shows(image, x, y, rgb, tol=2e-3):
    r, c = pixel(x, y)
    return bool(np.abs(image[r, c, :3] - np.asarray(rgb)).max() <= tol)


def render_both(bpy, scene=None, **kwargs):
    render = ext("addon.render")
    scene = scene or bpy.context.scene
    ref = render.render_frame(scene, executor="REFERENCE", **kwargs)
    gpu = render.render_frame(scene, executor="GPU", **kwargs)
    differ = np.abs(ref.color - gpu.color).max(axis=2) > 2 / 255
    rows, cols = np.nonzero(differ)
    assert differ.mean() < 0.005, (f"GPU and reference differ on {differ.sum()} pixels, rows {rows.min()}-{rows.max()}, "
                                   f"columns {cols.min()}-{cols.max()}")
    return ref, gpu


def cycles(bpy, scene, tmp_path, name="cycles", samples=1):
    """Cycles' render of ``scene``, scene-linear RGBA (row 0 = top), 1 sample at pixel
    centres (or ``samples``), direct light only."""
    scene.render.engine = "CYCLES"
    scene.cycles.samples = samples
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.max_bounces = 0
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    if hasattr(scene.render.image_settings, "media_type"):
        scene.render.image_settings.media_type = "IMAGE"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / f"{name}.exr")
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(scene.render.filepath)
    return np.stack([next(v for k, v in channels.items() if k.split(".")[-1] == c) for c in "RGBA"], axis=-1)


# -- 1. render visibility -----------------------------------------------------------------


def test_render_visibility_is_a_render_engines(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    square(bpy, "Plain", -3, 3, rgb=(1, 0, 0))
    square(bpy, "NoRender", -1, 3, rgb=(0, 1, 0)).hide_render = True
    eye = square(bpy, "EyeHidden", 1, 3, rgb=(0, 0, 1))
    eye.hide_set(True)
    disabled = square(bpy, "Disabled", 3, 2, rgb=(1, 1, 0))
    array = disabled.modifiers.new("Array", "ARRAY")  # evaluated although disabled in the viewport
    array.relative_offset_displace = (0.0, 2.0, 0.0)
    disabled.hide_viewport = True
    layer = bpy.context.view_layer
    excluded = bpy.data.collections.new("Excluded")
    no_render = bpy.data.collections.new("NoRenderCollection")
    monitor = bpy.data.collections.new("ViewportDisabled")
    for coll in (excluded, no_render, monitor):
        scene.collection.children.link(coll)
    square(bpy, "InExcluded", -3, -1, rgb=(1, 0, 1), collection=excluded)
    square(bpy, "InNoRender", -1, -1, rgb=(0, 1, 1), collection=no_render)
    square(bpy, "InMonitor", 1, -1, rgb=(1, 0.5, 0), collection=monitor)
    layer.layer_collection.children["Excluded"].exclude = True
    no_render.hide_render = True
    monitor.hide_viewport = True
    layer.layer_collection.children["ViewportDisabled"].hide_viewport = True
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        assert shows(image, -3, 3, (1, 0, 0))
        assert shows(image, -1, 3, (0, 0, 0))  # hide_render: absent
        assert shows(image, 1, 3, (0, 0, 1))  # hidden in the viewport only: present
        assert shows(image, 3, 2, (1, 1, 0)) and shows(image, 3, 4, (1, 1, 0))  # disabled, modifiers applied
        assert shows(image, -3, -1, (0, 0, 0))  # excluded collection
        assert shows(image, -1, -1, (0, 0, 0))  # collection hidden for render
        assert shows(image, 1, -1, (1, 0.5, 0))  # collection disabled in the viewport only
    # Every viewport flag is as the user left it.
    assert eye.hide_get() and disabled.hide_viewport and monitor.hide_viewport
    assert layer.layer_collection.children["ViewportDisabled"].hide_viewport


def test_shadow_ray_visibility_off_casts_no_planar_shadow(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    floor = square(bpy, "Floor", 0, 0, size=10, rgb=(0.8, 0.8, 0.8))
    floor.stencil_passes.role = "RECEIVER"
    floor.stencil_passes.cast_shadow = False
    caster = square(bpy, "Caster", 2, 2, z=1.0, rgb=(1, 0, 0))
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 1e-6  # shading (nearly) unchanged: the shadow alone darkens (energy 0: no shadow)
    scene.collection.objects.link(sun)
    scene.stencil_passes.shadow_alpha = 0.5
    sun.rotation_euler = (0.9, 0.0, 0.0)  # tilted: the shadow lands beside the caster
    render = ext("addon.render")
    shadowed = render.render_frame(scene, executor="REFERENCE").color
    dark = np.abs(shadowed[..., 0] - 0.4) < 1e-3
    assert dark.sum() > 80  # the 1 m² caster's shadow: ~100 pixels
    caster.visible_shadow = False
    lit = render.render_frame(scene, executor="REFERENCE").color
    assert not (np.abs(lit[..., 0] - 0.4) < 1e-3).any()


# -- 2. everything the depsgraph renders -----------------------------------------------------


def test_instances_curves_text_and_metaballs_are_drawn(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    layer = bpy.context.view_layer
    proto = bpy.data.collections.new("Proto")
    scene.collection.children.link(proto)
    square(bpy, "Tile", 0, 0, rgb=(1, 0, 0), collection=proto)
    layer.layer_collection.children["Proto"].exclude = True  # only its instances render
    for i, (x, y) in enumerate(((-4, 4), (-2, 4))):
        empty = bpy.data.objects.new(f"Instancer{i}", None)
        empty.instance_type = "COLLECTION"
        empty.instance_collection = proto
        empty.location = (x, y, 0)
        scene.collection.objects.link(empty)
    # Geometry nodes: a green tile on each point of a 2-point mesh.
    green = square(bpy, "GreenTile", 0, 0, z=-5, rgb=(0, 1, 0), collection=proto)
    points = bpy.data.meshes.new("Points")
    points.from_pydata([(0, 0, 0), (2, 0, 0)], [], [])
    scatter = bpy.data.objects.new("Scatter", points)
    scatter.location = (0, 4, 0)
    scene.collection.objects.link(scatter)
    group = bpy.data.node_groups.new("Scatter", "GeometryNodeTree")
    group.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    gin, gout = group.nodes.new("NodeGroupInput"), group.nodes.new("NodeGroupOutput")
    on_points = group.nodes.new("GeometryNodeInstanceOnPoints")
    info = group.nodes.new("GeometryNodeObjectInfo")
    info.inputs["Object"].default_value = green
    info.inputs["As Instance"].default_value = True
    info.transform_space = "ORIGINAL"  # the tile as modelled, placed at each point
    group.links.new(gin.outputs[0], on_points.inputs["Points"])
    group.links.new(info.outputs["Geometry"], on_points.inputs["Instance"])
    group.links.new(on_points.outputs[0], gout.inputs[0])
    scatter.modifiers.new("Scatter", "NODES").node_group = group
    # A filled curve, a text and a metaball, each its own colour.
    curve = bpy.data.curves.new("Disc", "CURVE")
    curve.dimensions = "2D"
    curve.fill_mode = "BOTH"
    spline = curve.splines.new("POLY")
    spline.points.add(3)
    for p, co in zip(spline.points, ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5)), strict=True):
        p.co = (*co, 0.0, 1.0)
    spline.use_cyclic_u = True
    curve.materials.append(flat(bpy, "Curve colour", (0, 0, 1)))
    disc = bpy.data.objects.new("Disc", curve)
    disc.location = (-3, 0, 0)
    scene.collection.objects.link(disc)
    text = bpy.data.curves.new("Label", "FONT")
    text.body = "II"
    text.size = 3.0
    text.materials.append(flat(bpy, "Text colour", (1, 1, 0)))
    label = bpy.data.objects.new("Label", text)
    label.location = (-1, -4.5, 0)
    scene.collection.objects.link(label)
    ball = bpy.data.metaballs.new("Ball")
    ball.elements.new().radius = 1.0
    ball.materials.append(flat(bpy, "Ball colour", (1, 0, 1)))
    meta = bpy.data.objects.new("Ball", ball)
    meta.location = (3, -3, 0)
    scene.collection.objects.link(meta)
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        assert shows(image, -4, 4, (1, 0, 0)) and shows(image, -2, 4, (1, 0, 0))  # collection instances
        assert shows(image, 0, 0, (0, 0, 0))  # ...and not the excluded prototype
        assert shows(image, 0, 4, (0, 1, 0)) and shows(image, 2, 4, (0, 1, 0))  # geometry-nodes instances
        assert shows(image, -3, 0, (0, 0, 1))  # filled curve
        assert (np.abs(image[..., :3] - (1, 1, 0)).max(axis=2) < 2e-3).sum() > 20  # text
        assert shows(image, 3, -3, (1, 0, 1))  # metaball


def test_particles_instancing_an_object(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    proto = bpy.data.collections.new("Proto")
    scene.collection.children.link(proto)
    bpy.ops.mesh.primitive_cube_add(size=0.6)  # a cube: seen whatever way a hair turns it
    dot = bpy.context.active_object
    dot.data.materials.append(flat(bpy, "Dot colour", (0, 1, 0)))
    for coll in dot.users_collection:
        coll.objects.unlink(dot)
    proto.objects.link(dot)
    bpy.context.view_layer.layer_collection.children["Proto"].exclude = True
    emitter = square(bpy, "Emitter", 0, 0, size=6, z=-1, rgb=(0.2, 0.2, 0.2))
    system = emitter.modifiers.new("Hair", "PARTICLE_SYSTEM").particle_system.settings
    system.type = "HAIR"
    system.count = 6
    system.hair_length = 1.0  # instances are scaled by the hair length
    system.render_type = "OBJECT"
    system.instance_object = dot
    system.particle_size = 1.0
    result = ext("addon.render").render_frame(scene, executor="REFERENCE")
    green = np.abs(result.color[..., :3] - (0, 1, 0)).max(axis=2) < 2e-3
    assert green.sum() > 6 * 10  # six dots of ~36 pixels, some overlapping


# -- 3. both sides of a face ----------------------------------------------------------------


def test_a_face_seen_from_behind_shows_unless_its_material_culls(fresh, gpu_ready):
    bpy = fresh
    top_view(bpy)
    square(bpy, "Back", -2, 0, size=2, rgb=(1, 0, 0), down=True)  # its back faces the camera
    culled = square(bpy, "Culled", 2, 0, size=2, rgb=(0, 1, 0), down=True)
    culled.data.materials[0].use_backface_culling = True
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        assert shows(image, -2, 0, (1, 0, 0))
        assert shows(image, 2, 0, (0, 0, 0))


def test_a_receiver_with_flipped_normals_shows_and_receives_its_shadow(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    floor = square(bpy, "Floor", 0, 0, size=10, rgb=(0.8, 0.8, 0.8), down=True)
    floor.stencil_passes.role = "RECEIVER"
    floor.stencil_passes.cast_shadow = False
    square(bpy, "Caster", 2, 2, z=1.0, rgb=(1, 0, 0))
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 1e-6  # (energy 0 casts no shadow)
    sun.rotation_euler = (0.9, 0.0, 0.0)
    scene.collection.objects.link(sun)
    scene.stencil_passes.shadow_alpha = 0.5
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        assert shows(image, -3, -3, (0.8, 0.8, 0.8))  # the floor shows from its back
        assert (np.abs(image[..., 0] - 0.4) < 1e-3).sum() > 80  # and darkens once under the shadow


# -- 4. identity by pointer ------------------------------------------------------------------


def test_objects_are_known_by_pointer_not_by_composed_names(fresh, gpu_ready):
    bpy = fresh
    top_view(bpy)
    box = square(bpy, "Box", -2, 0, size=2, rgb=(1, 0, 0))
    box.data.materials.append(flat(bpy, "Blue", (0, 0, 1)))
    mesh = box.data  # a second face, in material slot 1
    bm_verts = [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0), (-1, -3, 0), (1, -3, 0)]
    mesh.clear_geometry()
    mesh.from_pydata(bm_verts, [], [(0, 1, 2, 3), (4, 5, 1, 0)])
    mesh.polygons[1].material_index = 1
    other = square(bpy, "Box#1", 2, 0, size=2, rgb=(0, 1, 0))
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        for rgb, expected in (((1, 0, 0), 400), ((0, 0, 1), 400), ((0, 1, 0), 400)):
            count = (np.abs(image[..., :3] - rgb).max(axis=2) < 2e-3).sum()
            assert abs(count - expected) <= 2 * 20 + 4, (rgb, count)  # within the squares' perimeter
    assert other.name == "Box#1"


# -- 5. any scene, any view layer -----------------------------------------------------------


def test_another_scene_and_a_second_view_layer(fresh, gpu_ready):
    bpy = fresh
    first = top_view(bpy)
    square(bpy, "Here", 0, 0, rgb=(1, 0, 0))
    other = bpy.data.scenes.new("Other")
    cam = bpy.data.objects.new("OtherCam", first.camera.data)
    cam.location = (0.0, 0.0, 20.0)
    other.collection.objects.link(cam)
    other.camera = cam
    other.render.resolution_x = other.render.resolution_y = SIZE
    other.world = first.world
    square(bpy, "There", 2, 2, rgb=(0, 1, 0), collection=other.collection)
    render = ext("addon.render")
    there = render.render_frame(other, executor="REFERENCE").color
    assert shows(there, 2, 2, (0, 1, 0)) and shows(there, 0, 0, (0, 0, 0))
    coll = bpy.data.collections.new("Extra")
    first.collection.children.link(coll)
    square(bpy, "Extra", -2, -2, rgb=(0, 0, 1), collection=coll)
    second = first.view_layers.new("Second")
    second.layer_collection.children["Extra"].exclude = True
    with_extra = render.render_frame(first, first.view_layers[0], executor="GPU").color
    without = render.render_frame(first, second, executor="GPU")
    assert shows(with_extra, -2, -2, (0, 0, 1)) and shows(without.color, -2, -2, (0, 0, 0))
    assert without.layer == "Second"


# -- 6. per-pixel shading ---------------------------------------------------------------------


def test_a_point_light_makes_a_pool_on_a_four_vertex_floor(fresh, gpu_ready):
    """Radiance ρ·P·cos θ/(4π²d²) at every pixel of a single-quad floor (per-vertex
    shading would interpolate the four corners' values: no pool at all), the same on a
    floor subdivided 16 times."""
    bpy = fresh
    scene = top_view(bpy)
    scene.world.color = (0.0, 0.0, 0.0)
    floor = square(bpy, "Floor", 0, 0, size=10, rgb=(1, 1, 1))
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    lamp.data.energy = 200.0
    lamp.location = (0.5, -0.5, 2.0)
    scene.collection.objects.link(lamp)
    ref, gpu = render_both(bpy)
    rows, cols = np.mgrid[0:SIZE, 0:SIZE]
    x, y = (cols + 0.5) / 10 - 5, 5 - (rows + 0.5) / 10
    d2 = (x - 0.5) ** 2 + (y + 0.5) ** 2 + 4.0
    expected = 200.0 * (2.0 / np.sqrt(d2)) / (4 * math.pi**2 * d2)
    for image, tol in ((ref.color, 1e-6), (gpu.color, 1e-4)):
        assert np.abs(image[..., 0] - expected).max() < tol * 10 + 1e-5 * expected.max()
    assert expected.max() / expected.min() > 10  # a real pool
    floor.modifiers.new("Subdivide", "SUBSURF").subdivision_type = "SIMPLE"
    floor.modifiers[0].levels = floor.modifiers[0].render_levels = 4
    dense = ext("addon.render").render_frame(scene, executor="REFERENCE").color
    assert np.abs(dense[..., 0] - ref.color[..., 0]).max() < 1e-4


# -- 7. Blender's light units, against Cycles ----------------------------------------------


def lit_stage(bpy, kind, energy, size=64):
    """A white Lambert floor and a red box under one light, world black and out of the
    lighting, shadows off in Cycles (the stencil render has none without receivers)."""
    scene = top_view(bpy, size)
    scene.world.color = (0.0, 0.0, 0.0)
    background(bpy, scene.world, (0.2, 0.3, 0.4), 1.5)
    scene.world.cycles_visibility.diffuse = False
    scene.world.cycles_visibility.glossy = False
    floor = square(bpy, "Floor", 0, 0, size=9, rgb=(0.8, 0.8, 0.8))
    bpy.ops.mesh.primitive_cube_add(size=2, location=(1.5, 1.0, 1.0), rotation=(0, 0, 0.4))
    box = bpy.context.active_object
    box.data.materials.append(flat(bpy, "Box colour", (0.9, 0.2, 0.1)))
    for obj in (floor, box):
        obj.visible_shadow = False
    light = bpy.data.objects.new("Light", bpy.data.lights.new("Light", kind))
    light.data.energy = energy
    if kind != "SUN":
        light.data.shadow_soft_size = 0.0
        light.location = (-1.0, -0.5, 4.0)
    if kind == "SPOT":
        light.data.spot_size = math.radians(70)
        light.data.spot_blend = 0.3
    if kind == "AREA":
        light.data.size = 0.05
        light.rotation_euler = (0.2, -0.1, 0.0)
    if kind == "SUN":
        light.data.angle = 0.0
        light.rotation_euler = (0.5, 0.3, 0.0)
    scene.collection.objects.link(light)
    return scene


@pytest.mark.parametrize("kind,energy", [("SUN", 3.0), ("POINT", 800.0), ("SPOT", 800.0), ("AREA", 300.0)])
def test_diffuse_brightness_and_silhouettes_match_cycles(fresh, gpu_ready, tmp_path, kind, energy):
    bpy = fresh
    scene = lit_stage(bpy, kind, energy)
    ref, gpu = render_both(bpy)
    theirs = cycles(bpy, scene, tmp_path)
    bg = np.array([0.3, 0.45, 0.6])
    for ours in (ref.color, gpu.color):
        ours_bg = np.abs(ours[..., :3] - bg).max(axis=2) < 1 / 255
        cycles_bg = np.abs(theirs[..., :3] - bg).max(axis=2) < 1 / 255
        assert cycles_bg.mean() > 0.05
        # Same silhouettes within a pixel: where the two disagree, a neighbour of the
        # Cycles pixel is on the other side.
        differ = ours_bg != cycles_bg
        edge = np.zeros_like(cycles_bg)
        for axis in (0, 1):
            for shift in (-1, 1):
                edge |= np.roll(cycles_bg, shift, axis) != cycles_bg
        assert not (differ & ~edge).any()
        assert np.abs(ours[cycles_bg & ours_bg, :3] - bg).max() < 1 / 255  # the background
        lit = ~cycles_bg & ~ours_bg & ~edge & (theirs[..., :3].max(axis=2) > 0.02)
        assert lit.mean() > 0.15  # a spot lights a disc of ~30 % of the frame
        ratio = ours[lit, :3].sum(axis=1) / theirs[lit, :3].sum(axis=1)
        assert abs(np.median(ratio) - 1) < 0.03, np.median(ratio)
        assert np.quantile(np.abs(ratio - 1), 0.95) < 0.03, np.quantile(np.abs(ratio - 1), 0.95)


def test_base_color_texture_sampled_bilinear_on_both_devices(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy, 40)
    floor = square(bpy, "Floor", 0, 0, size=10, rgb=(1, 1, 1))
    uv = floor.data.uv_layers.new(name="UVMap")
    for loop, (u, v) in zip(uv.data, ((0, 0), (1, 0), (1, 1), (0, 1)), strict=True):
        loop.uv = (u, v)
    image = bpy.data.images.new("Checker", 2, 2, float_buffer=True)
    texels = np.array([[0.0, 0.0, 0.0, 1.0], [1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]],
                      dtype=np.float32)  # rows from the bottom: (black, red), (green, blue)
    image.pixels.foreach_set(texels.ravel())
    mat = floor.data.materials[0]
    tex = mat.node_tree.nodes.new("ShaderNodeTexImage")
    tex.image = image
    mat.node_tree.links.new(tex.outputs["Color"], mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
    ref, gpu = render_both(bpy)
    # Independently: bilinear with wrap between texel centres at each pixel centre's UV.
    rows, cols = np.mgrid[0:40, 0:40]
    u, v = (cols + 0.5) / 40, 1 - (rows + 0.5) / 40
    t = texels.reshape(2, 2, 4).astype(np.float64)
    x, y = u * 2 - 0.5, v * 2 - 0.5
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = (x - x0)[..., None], (y - y0)[..., None]

    def at(j, i):
        return t[j % 2, i % 2]

    expected = ((at(y0, x0) * (1 - fx) + at(y0, x0 + 1) * fx) * (1 - fy)
                + (at(y0 + 1, x0) * (1 - fx) + at(y0 + 1, x0 + 1) * fx) * fy)
    assert np.abs(ref.color[..., :3] - expected[..., :3]).max() < 1e-5
    assert np.abs(gpu.color[..., :3] - expected[..., :3]).max() < 1e-3
    assert scene.camera is not None


# -- 8. the world ---------------------------------------------------------------------------


def test_background_is_the_world_node_and_film_transparent_clears_it(fresh, gpu_ready):
    bpy = fresh
    scene = top_view(bpy)
    background(bpy, scene.world, (0.2, 0.3, 0.4), 2.0)
    square(bpy, "Tile", 0, 0, rgb=(1, 0, 0))
    render = ext("addon.render")
    result = render.render_frame(scene, executor="GPU").color
    assert np.allclose(result[2, 2], (0.4, 0.6, 0.8, 1.0), atol=1e-6)
    scene.render.film_transparent = True
    clear = render.render_frame(scene, executor="GPU").color
    assert np.array_equal(clear[2, 2], np.zeros(4, np.float32))
    assert clear[pixel(0, 0)][3] == 1.0


# -- 9. colour management -------------------------------------------------------------------


def _png_pixels(bpy, path):
    image = bpy.data.images.load(path)
    image.colorspace_settings.name = "Non-Color"  # the stored bytes, undecoded
    px = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    out = np.round(px.reshape(image.size[1], image.size[0], 4)[::-1] * 255)
    bpy.data.images.remove(image)
    return out


def test_png_through_the_engine_is_colour_managed_as_cycles_png(fresh, gpu_ready, tmp_path):
    """AgX with a look, exposure and an 8-bit PNG: the background (the World colour × 2)
    written by Blender from our render and from Cycles' agrees within 1/255 (Blender's
    colour management, not ours)."""
    bpy = fresh
    scene = top_view(bpy, 16)
    background(bpy, scene.world, (0.9, 0.4, 0.02), 2.0)
    scene.view_settings.view_transform = "AgX"
    looks = [i.name for i in type(scene.view_settings).bl_rna.properties["look"].enum_items_static]
    scene.view_settings.look = "AgX - Punchy" if "AgX - Punchy" in looks else "None"
    scene.view_settings.exposure = 0.5
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    pixels = {}
    for engine in ("CYCLES", "STENCIL_PASSES"):
        scene.render.engine = engine
        if engine == "CYCLES":
            scene.cycles.samples = 1
            scene.cycles.use_denoising = False
        scene.render.filepath = str(tmp_path / f"{engine}_")
        bpy.ops.render.render(write_still=True)
        (path,) = tmp_path.glob(f"{engine}_*.png")
        pixels[engine] = _png_pixels(bpy, str(path))
    assert pixels["CYCLES"].std(axis=(0, 1)).max() < 0.6 and pixels["CYCLES"][0, 0, 0] > 100  # one flat colour
    assert np.abs(pixels["CYCLES"] - pixels["STENCIL_PASSES"]).max() <= 1


# -- 10-13. where the result goes ----------------------------------------------------------------


def test_frame_paths_follow_blenders_rules(fresh):
    bpy = fresh
    paths = ext("addon.core.output_paths")
    scene = bpy.context.scene
    scene.render.use_file_extension = True
    scene.render.image_settings.file_format = "PNG"
    # Blender's own frame_path is the oracle where its rules and ours coincide.
    for path in ("/tmp/a_##_b_###", "/tmp/out/", "/tmp/render", "/tmp/x####y", "/tmp/f_#"):
        scene.render.filepath = path
        for frame in (7, 12345):
            assert paths.frame_path(path, frame, ".png") == scene.render.frame_path(frame=frame), path
    assert paths.frame_path("/tmp/f.png", 7, ".png") == "/tmp/f0007.png"  # not doubled
    assert paths.frame_path("/tmp/f####.EXR", 7, ".exr") == "/tmp/f0007.exr"
    assert paths.frame_path("~/shots/s_##", 3, ".png") == os.path.expanduser("~/shots/s_03.png")
    assert paths.frame_path("", 3, ".png") == "0003.png"
    assert paths.frame_path("/tmp/f_###", -3) == "/tmp/f_-03"


def test_f12_honours_output_properties_as_workbench_does(fresh, gpu_ready, tmp_path):
    """Resolution %, Render Region with and without Crop, colour depth and mode, file
    format: the files Blender writes of our render have exactly the size and kind of
    the files it writes of a Workbench render of the same settings."""
    bpy = fresh
    scene = top_view(bpy, 32)
    square(bpy, "Tile", 0, 0, rgb=(1, 0, 0))
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = 161, 91, 50
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.25, 0.75, 0.1, 0.6
    settings = r.image_settings
    cases = [(False, False, "PNG", "RGBA", "16"), (True, False, "PNG", "RGB", "8"), (True, True, "JPEG", "RGB", "8"),
             (True, True, "OPEN_EXR", "RGBA", "16"), (False, False, "TIFF", "RGBA", "16")]
    for i, (border, crop, fmt, mode, depth) in enumerate(cases):
        r.use_border, r.use_crop_to_border = border, crop
        settings.file_format = fmt
        settings.color_mode = mode
        settings.color_depth = depth
        loaded = {}
        for engine in ("BLENDER_WORKBENCH", "STENCIL_PASSES"):
            r.engine = engine
            r.filepath = str(tmp_path / f"{i}_{engine}_")
            assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
            (path,) = tmp_path.glob(f"{i}_{engine}_*")
            image = bpy.data.images.load(str(path))
            loaded[engine] = (path.suffix, tuple(image.size), image.depth, image.is_float, image.channels)
            if engine == "STENCIL_PASSES" and fmt == "PNG" and border and not crop:
                px = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
                image.pixels.foreach_get(px)
                px = px.reshape(image.size[1], image.size[0], 4)
                # Outside the region Blender leaves the frame black; inside it is ours.
                assert px[0, 0, :3].max() == 0 and px[45 * 6 // 10 - 2, 80 // 2, :3].max() > 0
            bpy.data.images.remove(image)
        assert loaded["STENCIL_PASSES"] == loaded["BLENDER_WORKBENCH"], cases[i]
        assert loaded["STENCIL_PASSES"][1] == ((40, 23) if crop else (80, 45))
    # File permissions as Blender creates them (the umask), not 0600.
    mode = os.stat(next(tmp_path.glob("0_STENCIL_PASSES_*"))).st_mode & 0o777
    assert mode == os.stat(next(tmp_path.glob("0_BLENDER_WORKBENCH_*"))).st_mode & 0o777


def test_region_pixels_are_where_blender_puts_them(fresh, gpu_ready, tmp_path):
    """A cropped Render Region of our render equals the same rectangle of the full
    frame, pixel for pixel (Blender's rounding of the region)."""
    bpy = fresh
    scene = top_view(bpy, 64)
    square(bpy, "Tile", 0.7, -1.3, size=3.1, rgb=(1, 0.5, 0))
    r = scene.render
    r.engine = "STENCIL_PASSES"
    r.image_settings.file_format = "OPEN_EXR"
    r.image_settings.color_depth = "32"
    exr = ext("addon.exr")
    r.filepath = str(tmp_path / "full_")
    bpy.ops.render.render(write_still=True)
    full = exr.read_channels(str(next(tmp_path.glob("full_*"))))
    r.use_border, r.use_crop_to_border = True, True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.13, 0.71, 0.27, 0.9
    r.filepath = str(tmp_path / "crop_")
    bpy.ops.render.render(write_still=True)
    crop = exr.read_channels(str(next(tmp_path.glob("crop_*"))))
    x0, x1 = int(np.float32(0.13) * np.float32(64)), int(np.float32(0.71) * np.float32(64))
    y0, y1 = int(np.float32(0.27) * np.float32(64)), int(np.float32(0.9) * np.float32(64))
    name = next(k for k in full if k.endswith("R"))
    assert crop[name].shape == (y1 - y0, x1 - x0)
    assert np.array_equal(crop[name], full[name][64 - y1:64 - y0, x0:x1])
    assert crop[name].max() > 0.1 and crop[name].min() < crop[name].max()


def test_overwrite_and_placeholders_are_blenders(fresh, gpu_ready, tmp_path):
    """Two machines sharing a folder: without Overwrite a frame whose file exists is
    skipped (Blender's animation loop decides, as for any engine)."""
    bpy = fresh
    scene = top_view(bpy, 16)
    square(bpy, "Tile", 0, 0, rgb=(1, 0, 0))
    r = scene.render
    r.engine = "STENCIL_PASSES"
    r.image_settings.file_format = "PNG"
    r.filepath = str(tmp_path / "f_###")
    scene.frame_start, scene.frame_end = 1, 3
    (tmp_path / "f_002.png").write_bytes(b"")  # another machine's placeholder
    r.use_overwrite, r.use_placeholder = False, True
    bpy.ops.render.render(animation=True)
    assert sorted(os.listdir(tmp_path)) == ["f_001.png", "f_002.png", "f_003.png"]
    assert os.path.getsize(tmp_path / "f_002.png") == 0 and os.path.getsize(tmp_path / "f_003.png") > 0
    r.use_overwrite = True
    bpy.ops.render.render(animation=True)
    assert os.path.getsize(tmp_path / "f_002.png") > 0


def test_user_fixable_errors_share_one_base_and_name_the_limit(fresh, gpu_ready, tmp_path):
    bpy = fresh
    scene = top_view(bpy, 16)
    render = ext("addon.render")
    errors = ext("addon.core.errors")
    assert issubclass(render.SceneError, errors.StencilPassesError)
    assert issubclass(ext("addon.exr").ExrError, errors.StencilPassesError)
    scene.render.resolution_x = 20000
    for executor in ("GPU", "REFERENCE"):
        with pytest.raises(errors.StencilPassesError, match="16384"):
            render.render_frame(scene, executor=executor)
    scene.render.filepath = str(tmp_path / "x")
    with reported(match="16384"):
        bpy.ops.stencil_passes.render_frame()
    assert not os.listdir(tmp_path)
    raster = ext("addon.core.raster")
    with pytest.raises(errors.TargetSizeError):
        raster.ReferenceDevice(0, 5)


def test_material_alpha_blends_over_what_is_behind(fresh, gpu_ready):
    bpy = fresh
    top_view(bpy)
    square(bpy, "Floor", 0, 0, size=6, rgb=(0, 0, 1))
    glass = square(bpy, "Glass", 1, 1, size=2, z=1.0, rgb=(1, 0, 0))
    glass.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Alpha"].default_value = 0.25
    tint = square(bpy, "Tint", 1.5, 1.5, size=1, z=2.0, rgb=(0, 1, 0))
    tint.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Alpha"].default_value = 0.5
    ref, gpu = render_both(bpy)
    glass_over_floor = 0.25 * np.array([1, 0, 0]) + 0.75 * np.array([0, 0, 1])
    both = 0.5 * np.array([0, 1, 0]) + 0.5 * glass_over_floor  # sorted: the farther glass first
    for image in (ref.color, gpu.color):
        assert shows(image, 0.3, 0.3, glass_over_floor)
        assert shows(image, 1.7, 1.7, both)
        assert shows(image, -2, -2, (0, 0, 1))
        assert image[pixel(1.7, 1.7)][3] == pytest.approx(1.0)


def test_the_scene_render_target_format_reaches_both_devices(fresh, gpu_ready):
    """A see-through layer over a floor in an 8-bit target: every pixel is a whole
    8-bit code, the same on both devices, and differs from the float target's."""
    bpy = fresh
    scene = top_view(bpy, 32)
    square(bpy, "Floor", 0, 0, size=8, rgb=(0.3, 0.6, 0.9))
    glass = square(bpy, "Glass", 0, 0, size=4, z=1.0, rgb=(0.8, 0.1, 0.2))
    glass.data.materials[0].node_tree.nodes["Principled BSDF"].inputs["Alpha"].default_value = 0.37
    render = ext("addon.render")
    floating = render.render_frame(scene, executor="REFERENCE").color
    scene.stencil_passes.color_format = "R8G8B8A8_UNORM"
    ref, gpu = render_both(bpy)
    for image in (ref.color, gpu.color):
        codes = image * 255
        assert np.abs(codes - np.rint(codes)).max() < 1e-3
    # Float32 shading on the GPU may land on the other side of a rounding tie
    # (0.3 · 255 = 76.5): at most one code apart.
    assert np.abs(gpu.color - ref.color).max() <= 1 / 255 + 1e-6
    assert np.abs(floating - ref.color).max() > 1e-4


def test_a_library_object_disabled_in_the_viewport_renders(fresh, gpu_ready, tmp_path):
    """A linked object disabled in the viewport (its flag saved in the library) is drawn
    in the render like a local one, and its flag is as it was afterwards."""
    bpy = fresh
    top_view(bpy)
    tile = square(bpy, "LibTile", 2, 2, rgb=(0, 1, 0))
    tile.hide_viewport = True
    library = str(tmp_path / "library.blend")
    bpy.data.libraries.write(library, {tile})
    scene = top_view(bpy)
    square(bpy, "Here", -2, -2, rgb=(1, 0, 0))
    with bpy.data.libraries.load(library, link=True) as (_, data_to):
        data_to.objects = ["LibTile"]
    linked = data_to.objects[0]
    scene.collection.objects.link(linked)
    result = ext("addon.render").render_frame(scene, executor="REFERENCE").color
    assert shows(result, -2, -2, (1, 0, 0)) and shows(result, 2, 2, (0, 1, 0))
    assert linked.hide_viewport  # as it was


def test_msaa_edges_approach_cycles_area_coverage(fresh, gpu_ready, tmp_path):
    """A tilted square over a transparent film: the alpha of an edge pixel is the share
    of the pixel it covers. Cycles with a 1-pixel box filter and 256 samples measures that
    share; our 8× MSAA resolve comes within a sample's worth of it, and far closer than
    one sample per pixel does (on both devices). The 8 standard positions take one of 8
    columns and one of 8 rows each: along a straight edge the estimate is off by at most
    1/8, 1/16 on average (measured 0.061; one sample: 0.23); Cycles' own noise at 256
    samples is below 0.03."""
    bpy = fresh
    size = 64
    scene = top_view(bpy, size)
    scene.render.film_transparent = True
    obj = square(bpy, "Tilted", 0.3, -0.2, size=6.0, rgb=(0.8, 0.4, 0.2))
    obj.rotation_euler[2] = math.radians(23)
    render = ext("addon.render")
    scene.cycles.pixel_filter_type = "BOX"
    scene.cycles.filter_width = 1.0
    theirs = cycles(bpy, scene, tmp_path, samples=256)[..., 3]
    edge = (theirs > 0.02) & (theirs < 0.98)
    assert edge.sum() > 80
    errors = {}
    for executor in ("REFERENCE", "GPU"):
        for count in (1, 8):
            ours = render.render_frame(scene, executor=executor, sample_count=count).color[..., 3]
            assert np.all(ours[theirs == 0] == 0) and np.all(ours[theirs == 1] == 1)
            errors[executor, count] = float(np.abs(ours[edge] - theirs[edge]).mean())
    for executor in ("REFERENCE", "GPU"):
        assert errors[executor, 8] < 1 / 12, errors
        assert errors[executor, 8] < 0.4 * errors[executor, 1], errors
