"""Planar-shadow rigs as real objects: add_planar_shadow, geometry = shadow_matrix ·
caster (lifted), live without Python, exact no-anti-shadow clipping, lights that cast
nothing, the bake, and bad input refused before anything changes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PACKAGE, ext, reported, use_engine
from test_mirror_rigs import plane_object, select, snapshot, world_vertices


@pytest.fixture
def yard(fresh):
    """A floor (z = 0, 8 m), a cube and a sphere above it, a sun and a point light, a camera."""
    bpy = fresh
    plane_object(bpy, "Floor", 8.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.3, 0.2, 0.9), rotation=(0.3, 0.2, 0.4))
    bpy.context.active_object.name = "Cube"
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=(-1.2, 0.5, 1.0))
    bpy.context.active_object.name = "Ball"
    bpy.ops.object.light_add(type="SUN", rotation=(0.5, 0.3, 0.0))
    bpy.context.active_object.name = "Sun"
    bpy.ops.object.light_add(type="POINT", location=(1.0, -1.0, 4.0))
    bpy.context.active_object.name = "Bulb"
    bpy.ops.object.camera_add(location=(0.0, -8.0, 5.0), rotation=(math.radians(58), 0, 0))
    scene = bpy.context.scene
    scene.camera = bpy.context.active_object
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0.5, 0.5, 0.5)
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return bpy


def add_shadow(bpy, receiver, *others):
    objs = bpy.data.objects
    select(bpy, objs[receiver], *(objs[o] for o in others))
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}


def shadows(bpy):
    return {(o.stencil_passes.rig_source.name, o.stencil_passes.rig_light.name): o
            for o in bpy.data.objects if o.stencil_passes.rig_kind == "SHADOW"}


def light4(bpy, light):
    return ext("addon.blender_scene").light_vector(bpy.data.objects[light])


def expected_shadow(bpy, caster, light, offset=0.001, receiver="Floor"):
    """Numpy: the caster's evaluated vertices through lift · S (the receiver's plane)."""
    m = ext("addon.core.matrices")
    plane = ext("addon.blender_scene").mesh_world_plane(bpy.data.objects[receiver], bpy.context.evaluated_depsgraph_get())
    s = m.shadow_matrix(plane, light4(bpy, light))
    points, _ = world_vertices(bpy, bpy.data.objects[caster])
    h = np.concatenate([points, np.ones((len(points), 1))], axis=1) @ s.T
    return h[:, :3] / h[:, 3:] + plane[:3] * offset


def unrelief(bpy, points, receiver="Floor"):
    """Rig shadow points moved back along their rays from the scene camera onto the
    receiver's lifted plane (the rig moves them toward the camera: a depth relief for
    EEVEE that the camera cannot see). Numpy line-plane intersections."""
    plane = ext("addon.blender_scene").mesh_world_plane(bpy.data.objects[receiver],
                                                        bpy.context.evaluated_depsgraph_get())
    n = plane[:3] / np.linalg.norm(plane[:3])
    obj = bpy.data.objects[receiver]
    settings = getattr(obj, "stencil_passes", None)  # (the extension may be disabled: the stored value)
    offset = settings.shadow_offset if settings is not None else 0.001  # (the default: the stored one is unreadable)
    d = plane[3] / np.linalg.norm(plane[:3]) - offset
    eye = np.array(bpy.context.scene.camera.matrix_world.translation)
    ray = points - eye
    t = -(eye @ n + d) / (ray @ n)
    return eye + ray * t[..., None]


def shadow_vertices(bpy, obj, receiver="Floor"):
    points, normals = world_vertices(bpy, obj)
    return unrelief(bpy, points, receiver), normals


def assert_projects(got, expected, atol=2e-5):
    """The shadow's vertices are the projections of the caster's (matched as sets: the
    geometry nodes may order them their way)."""
    distance = np.linalg.norm(got[:, None, :] - expected[None, :, :], axis=2).min(axis=1)
    assert distance.max() < atol, distance.max()
    assert len(got) == len(expected)


def test_add_planar_shadow_builds_one_shadow_per_caster_and_light(yard):
    bpy = yard
    add_shadow(bpy, "Floor", "Cube", "Ball")
    found = shadows(bpy)
    assert set(found) == {("Cube", "Sun"), ("Cube", "Bulb"), ("Ball", "Sun"), ("Ball", "Bulb")}
    for (caster, light), obj in found.items():
        assert obj.stencil_passes.rig_plane == bpy.data.objects["Floor"] and obj.hide_select
        got, _ = shadow_vertices(bpy, obj)
        assert_projects(got, expected_shadow(bpy, caster, light))
    assert bpy.data.objects["Floor"].stencil_passes.role == "RECEIVER"
    # Selected lights only; again: nothing duplicated; a new caster is added once.
    before = sorted(o.name for o in bpy.data.objects)
    add_shadow(bpy, "Floor", "Cube", "Ball")
    assert sorted(o.name for o in bpy.data.objects) == before
    bpy.ops.mesh.primitive_cone_add(location=(1.5, 1.5, 1.0))
    bpy.context.active_object.name = "Cone"
    add_shadow(bpy, "Floor", "Cone", "Sun")
    assert set(shadows(bpy)) - set(found) == {("Cone", "Sun")}
    # Lights that do not cast shadows are not chosen by default.
    bpy.data.objects["Bulb"].data.use_shadow = False
    bpy.ops.mesh.primitive_cube_add(size=0.3, location=(-2, -2, 0.5))
    bpy.context.active_object.name = "Small"
    add_shadow(bpy, "Floor", "Small")
    assert {k for k in shadows(bpy) if k[0] == "Small"} == {("Small", "Sun")}
    # The offset is the rig's setting (at most 1 cm), pushed to its shadows live.
    floor = bpy.data.objects["Floor"]
    floor.stencil_passes.shadow_offset = 0.004
    assert floor.stencil_passes.shadow_offset == pytest.approx(0.004)
    floor.stencil_passes.shadow_offset = 0.5
    assert floor.stencil_passes.shadow_offset == pytest.approx(0.01)
    floor.stencil_passes.shadow_offset = 0.004
    got, _ = shadow_vertices(bpy, shadows(bpy)[("Cube", "Sun")])
    assert_projects(got, expected_shadow(bpy, "Cube", "Sun", 0.004))
    # remove_rig: the generated objects go, nothing else.
    select(bpy, floor)
    bpy.ops.stencil_passes.remove_rig()
    assert not shadows(bpy) and floor.stencil_passes.role == "NONE"
    assert sorted(o.name for o in bpy.data.objects) == sorted(["Floor", "Cube", "Ball", "Sun", "Bulb", "Camera",
                                                                "Cone", "Small"])


def test_shadows_follow_lights_casters_receiver_and_animation_without_python(yard, tmp_path):
    bpy = yard
    import addon_utils

    objs = bpy.data.objects
    add_shadow(bpy, "Floor", "Cube", "Sun", "Bulb")
    handlers = ext("addon.handlers")
    handlers.unregister()
    try:
        objs["Sun"].rotation_euler = (0.2, -0.6, 0.3)
        objs["Bulb"].location = (-0.5, 0.5, 3.0)
        objs["Cube"].location = (0.0, -0.5, 1.2)
        objs["Cube"].modifiers.new("Bevel", "BEVEL").width = 0.1
        objs["Floor"].rotation_euler = (0.1, 0.0, 0.0)
        objs["Floor"].location.z = 0.1
        for light in ("Sun", "Bulb"):
            got, _ = shadow_vertices(bpy, shadows(bpy)[("Cube", light)])
            assert_projects(got, expected_shadow(bpy, "Cube", light), 5e-5)
        objs["Cube"].keyframe_insert("location", frame=1)
        objs["Cube"].location.x += 1.0
        objs["Cube"].keyframe_insert("location", frame=5)
        for frame in (1, 3, 5):
            bpy.context.scene.frame_set(frame)
            got, _ = shadow_vertices(bpy, shadows(bpy)[("Cube", "Sun")])
            assert_projects(got, expected_shadow(bpy, "Cube", "Sun"), 5e-5)
    finally:
        handlers.register()
    path = str(tmp_path / "shadows.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    addon_utils.disable(PACKAGE, default_set=True)
    try:
        bpy.ops.wm.open_mainfile(filepath=path)
        objs = bpy.data.objects
        objs["Sun"].rotation_euler = (0.6, 0.1, 0.0)
        objs["Sun"].data.energy = 0.0  # the driver, no Python: casts nothing
        bpy.context.view_layer.update()
        shadow = next(o for o in objs if o.name.startswith("Cube shadow of Sun"))
        assert len(world_vertices(bpy, shadow)[0]) == 0
        objs["Sun"].data.energy = 2.0
        bpy.context.view_layer.update()
        got, _ = shadow_vertices(bpy, shadow)
        assert len(got) > 0
    finally:
        addon_utils.enable(PACKAGE, default_set=True)
    got, _ = shadow_vertices(bpy, next(o for o in bpy.data.objects if o.name.startswith("Cube shadow of Sun")))
    assert_projects(got, expected_shadow(bpy, "Cube", "Sun"), 5e-5)


def clipped_shadow_area(bpy, caster, light):
    """Numpy: the sum over the caster's triangles of the area of the projection of the
    part that can cast (above the floor, below a point light): exact clipping."""
    m = ext("addon.core.matrices")
    l4 = light4(bpy, light)
    s = m.shadow_matrix(np.array([0.0, 0.0, 1.0, 0.0]), l4)
    glue = ext("addon.blender_scene")
    tris = glue.world_triangles(bpy.data.objects[caster], bpy.context.evaluated_depsgraph_get()).triangles

    def clip(poly, a, b):
        out = []
        for i in range(len(poly)):
            p, q = poly[i], poly[(i + 1) % len(poly)]
            dp, dq = a @ p + b, a @ q + b
            if dp >= 0:
                out.append(p)
            if (dp >= 0) != (dq >= 0):
                out.append(p + (q - p) * dp / (dp - dq))
        return out

    total = 0.0
    for tri in tris:
        poly = clip(list(tri), np.array([0.0, 0.0, 1.0]), 0.0)
        if l4[3] == 1.0:
            poly = clip(poly, np.array([0.0, 0.0, -1.0]), l4[2] * (1 - 1e-4))
        if len(poly) < 3:
            continue
        h = np.concatenate([np.array(poly), np.ones((len(poly), 1))], axis=1) @ s.T
        xy = h[:, :2] / h[:, 3:]
        total += abs(0.5 * (xy[:, 0] @ np.roll(xy[:, 1], -1) - xy[:, 1] @ np.roll(xy[:, 0], -1)))
    return total


def shadow_area(bpy, obj):
    glue = ext("addon.blender_scene")
    t = glue.world_triangles(obj, bpy.context.evaluated_depsgraph_get()).triangles
    if len(t) == 0:
        return 0.0, 0.0
    t = unrelief(bpy, np.asarray(t, dtype=np.float64))
    return float(np.abs(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])[:, 2]).sum() / 2), float(np.abs(t[..., 2] - 0.001).max())


def test_the_relief_lies_along_camera_rays(yard):
    """#21 point 7: a rig's shadow points are moved toward the scene camera by RELIEF ×
    their caster point's height, along their own camera rays: the camera sees the flat
    shadow, while the overlapping layers of one shadow get different depths."""
    bpy = yard
    relief = ext("addon.shadow_nodes").RELIEF
    add_shadow(bpy, "Floor", "Cube", "Sun")
    raw, _ = world_vertices(bpy, shadows(bpy)[("Cube", "Sun")])
    flat = unrelief(bpy, raw)
    assert_projects(flat, expected_shadow(bpy, "Cube", "Sun"))
    eye = np.array(bpy.context.scene.camera.matrix_world.translation)
    moved = raw - flat
    toward = (eye - flat) / np.linalg.norm(eye - flat, axis=1)[:, None]
    along = np.einsum("ij,ij->i", moved, toward)
    assert np.linalg.norm(moved - along[:, None] * toward, axis=1).max() < 1e-5  # on the ray
    caster, _ = world_vertices(bpy, bpy.data.objects["Cube"])
    heights = caster[:, 2]  # the floor is z = 0
    # Each flat point's relief is RELIEF × the height of the caster point it came from.
    expected = expected_shadow(bpy, "Cube", "Sun")
    match = np.linalg.norm(flat[:, None, :] - expected[None, :, :], axis=2).argmin(axis=1)
    assert np.abs(along - relief * heights[match]).max() < 1e-5
    assert along.max() > relief * 0.5  # the cube's top is above 0.5 m


def test_no_anti_shadows_exactly(yard, gpu_ready):
    bpy = yard
    objs = bpy.data.objects
    objs["Cube"].location.z = 0.2  # partly below the floor
    objs["Bulb"].location = (1.6, 0.3, 0.55)  # beside the cube, within its height: parts above it cast nothing
    add_shadow(bpy, "Floor", "Cube", "Sun", "Bulb")
    for light in ("Sun", "Bulb"):
        area, off_plane = shadow_area(bpy, shadows(bpy)[("Cube", light)])
        assert off_plane < 1e-5  # every point on the lifted plane: nothing folded under it
        expected = clipped_shadow_area(bpy, "Cube", light)
        # (Below the bulb the shadow reaches 10^4 m away: float32 geometry there.)
        tolerance = 1e-4 if light == "Sun" else 2e-3
        assert expected > 0.1 and abs(area - expected) < tolerance * expected, (light, area, expected)
    # The bake agrees: reference and GPU, the bulb's shadow reaching far away included.
    bake = ext("addon.bake")
    gpu = bake.bake_frame(bpy.context.scene)
    ref = bake.bake_frame(bpy.context.scene, executor="REFERENCE")
    assert (gpu.shadow_mask > 0).sum() > 100
    assert np.mean(gpu.shadow_mask == ref.shadow_mask) > 0.999
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995
    # A light below the floor casts nothing at all.
    objs["Bulb"].location.z = -1.0
    bpy.context.view_layer.update()
    assert shadow_area(bpy, shadows(bpy)[("Cube", "Bulb")])[0] == 0.0
    bulb_bit = 1 << bake.bake_frame(bpy.context.scene).lights.index("Bulb")
    assert not (bake.bake_frame(bpy.context.scene).shadow_mask & bulb_bit).any()


def test_lights_that_cast_nothing(yard, gpu_ready):
    bpy = yard
    objs = bpy.data.objects
    bake = ext("addon.bake")
    add_shadow(bpy, "Floor", "Cube", "Sun")
    shadow = shadows(bpy)[("Cube", "Sun")]
    base = bake.bake_frame(bpy.context.scene).shadow_mask
    assert base.sum() > 100
    for setting, off, on in ((("Sun", "data", "energy"), 0.0, 1.0), (("Sun", "data", "use_shadow"), False, True),
                             (("Cube", None, "visible_shadow"), False, True)):
        name, data, prop = setting
        target = getattr(objs[name], data) if data else objs[name]
        setattr(target, prop, off)
        bpy.context.view_layer.update()
        assert len(world_vertices(bpy, shadow)[0]) == 0, prop  # the rig is kept, empty
        assert not bake.bake_frame(bpy.context.scene).shadow_mask.any(), prop
        setattr(target, prop, on)
        bpy.context.view_layer.update()
        assert np.array_equal(bake.bake_frame(bpy.context.scene).shadow_mask, base), prop


def test_rig_shadows_are_confined_and_darken_once_in_the_bake(yard, gpu_ready):
    bpy = yard
    objs = bpy.data.objects
    bake = ext("addon.bake")
    objs["Floor"].scale = (0.3, 0.3, 1.0)  # a small floor: the sun's shadow leaves it
    objs["Bulb"].data.use_shadow = False
    add_shadow(bpy, "Floor", "Cube", "Ball")
    floor = objs["Floor"]
    floor.stencil_passes.shadow_opacity = 0.5
    result = bake.bake_frame(bpy.context.scene, per_pass=True)
    opaque = next(c for i, p, c, d, s in result.per_pass if p.kind == "opaque")
    # The floor's visible pixels: the receiver bit right after the receiver's mark.
    floor_px = next(s for i, p, c, d, s in result.per_pass if p.kind == "shadow_mark") & 0x40 != 0
    dark = result.shadow_mask > 0
    assert dark.sum() > 50 and floor_px.sum() > dark.sum()
    assert not (dark & ~floor_px).any()                      # confined to the receiver
    # Darkened once (black at opacity 0.5), however the shadows of the two casters and
    # the projected triangles of each overlap.
    assert np.allclose(result.color[dark][:, :3], opaque[dark][:, :3] * 0.5, atol=2e-3)
    assert np.array_equal(result.color[~dark], opaque[~dark])


def test_bad_receivers_and_lights_are_refused(yard, tmp_path):
    bpy = yard
    objs = bpy.data.objects

    def refused(match, receiver, *others):
        before = snapshot(bpy)
        select(bpy, objs[receiver], *(objs[o] for o in others))
        with reported(match=match):
            bpy.ops.stencil_passes.add_planar_shadow()
        assert snapshot(bpy) == before

    bumpy = plane_object(bpy, "Bumpy", 4.0, (0, 0, -0.5))
    bumpy.data.vertices[0].co.z = 0.01
    refused(r"Shadow receiver 'Bumpy' is not planar: \d+\.\d mm off its best-fit plane", "Bumpy", "Cube")
    sun = objs["Sun"]
    sun.rotation_euler = (math.radians(90), 0, 0)  # its light runs along the floor
    refused(r"Sun 'Sun' is parallel to receiver 'Floor'", "Floor", "Cube", "Sun")
    sun.rotation_euler = (0.5, 0.3, 0.0)
    objs["Bulb"].location = (2.0, 2.0, 0.0)
    refused(r"Light 'Bulb' lies in the plane of receiver 'Floor'", "Floor", "Cube", "Bulb")
    rigs, glue = ext("addon.shadow_rigs"), ext("addon.blender_scene")
    before = snapshot(bpy)
    with pytest.raises(glue.SceneError, match="Receiver 'Floor' cannot cast a shadow onto itself"):
        rigs.build_shadow_rig(bpy.context.scene, bpy.context.view_layer, objs["Floor"], [objs["Floor"]])
    assert snapshot(bpy) == before
    # Library-linked receiver.
    lib_path = str(tmp_path / "lib.blend")
    lib_floor = plane_object(bpy, "LibFloor", 4.0, (0, 0, -1))
    bpy.data.libraries.write(lib_path, {lib_floor, lib_floor.data})
    bpy.data.objects.remove(lib_floor)
    with bpy.data.libraries.load(lib_path, link=True) as (_data_from, data_to):
        data_to.objects = ["LibFloor"]
    bpy.context.scene.collection.objects.link(data_to.objects[0])
    refused(r"Receiver 'LibFloor' is linked from .* Make Local", "LibFloor", "Cube", "Sun")


def test_allowed_with_a_note(yard):
    bpy = yard
    objs = bpy.data.objects
    objs["Bulb"].location = (0.3, 0.2, 0.9)  # inside the cube
    objs["Sun"].data.energy = 0.0
    objs["Ball"].scale = (-1.0, 1.0, 1.0)
    empty = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    bpy.context.scene.collection.objects.link(empty)
    select(bpy, objs["Floor"], objs["Cube"], objs["Ball"], empty, objs["Sun"], objs["Bulb"])
    rigs = ext("addon.shadow_rigs")
    report = rigs.build_shadow_rig(bpy.context.scene, bpy.context.view_layer, objs["Floor"],
                                   [objs["Cube"], objs["Ball"], empty], [objs["Sun"], objs["Bulb"]])
    text = report.message()
    assert "'Hollow' (no faces" in text and "negative scale" in text
    assert "light 'Bulb' is inside 'Cube'" in text and "light 'Sun' has energy 0" in text
    # What was made with a caveat is a note; only what was left out is skipped.
    skipped, _, notes = text.partition("; note: ")
    assert "skipped: 'Hollow' (no faces: nothing to cast)" in skipped and "energy 0" not in skipped
    assert "light 'Sun' has energy 0: its shadows appear when it rises" in notes and "Hollow" not in notes
    assert set(shadows(bpy)) == {("Cube", "Sun"), ("Cube", "Bulb"), ("Ball", "Sun"), ("Ball", "Bulb")}
    # The negative-scale ball's shadow is no anti-shadow and keeps its winding: as drawn
    # with back faces culled, GPU and reference agree with a computed shadow of it.
    objs["Sun"].data.energy = 1.0
    bpy.context.view_layer.update()
    got, _ = shadow_vertices(bpy, shadows(bpy)[("Ball", "Sun")])
    assert_projects(got, expected_shadow(bpy, "Ball", "Sun"))


def render_linear(bpy, scene, path):
    """Render the scene camera to a float EXR (Standard view: scene-linear values)."""
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(str(path))
    r = next(v for k, v in channels.items() if k.endswith("R"))
    return r


@pytest.fixture
def overlap_stage(yard):
    """An emissive white floor (lights do not change it), the cube casting a shadow
    whose projected triangles overlap everywhere (top and bottom, every side twice),
    hidden from the camera; only the shadow object darkens the floor."""
    bpy = yard
    objs = bpy.data.objects
    floor = objs["Floor"]
    mat = bpy.data.materials.new("Glow")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    emit = nodes.new("ShaderNodeEmission")
    emit.inputs["Strength"].default_value = 1.0
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(emit.outputs[0], out.inputs["Surface"])
    floor.data.materials.append(mat)
    for name in ("Ball", "Bulb"):
        bpy.data.objects.remove(objs[name])
    objs["Cube"].visible_camera = False
    scene = bpy.context.scene
    scene.world.color = (0.0, 0.0, 0.0)
    if scene.world.node_tree is not None and "Background" in scene.world.node_tree.nodes:
        scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)
    scene.render.resolution_x, scene.render.resolution_y = 96, 72
    add_shadow(bpy, "Floor", "Cube", "Sun")
    return bpy


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_blenders_own_renders_darken_a_shadow_once(overlap_stage, tmp_path, engine):
    bpy = overlap_stage
    scene = bpy.context.scene
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.transparent_max_bounces = 16  # room for every layer: the material decides
    else:
        items = {i.identifier for i in scene.render.bl_rna.properties["engine"].enum_items}
        scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"
        scene.eevee.taa_render_samples = 1
    r = render_linear(bpy, scene, tmp_path / f"{engine}.exr")
    floor = r > 0.05
    shadow = floor & (r < 0.9)
    assert shadow.sum() > 40, engine
    # Inside the shadow (away from its anti-aliased edge) one layer: 1 · (1 − 0.5).
    inner = shadow.copy()
    for axis in (0, 1):
        for step in (-1, 1):
            inner &= np.roll(shadow, step, axis)
    assert inner.sum() > 20
    assert np.abs(r[inner] - 0.5).max() < 0.03, (engine, np.unique(np.round(r[inner], 2)))


def test_rig_shadows_show_in_rig_mirrors(yard, gpu_ready):
    """A mirror rig that reflects the floor shows the floor's rig shadows too, confined
    to the reflected floor, darkened once, the same on the GPU and the reference."""
    bpy = yard
    objs = bpy.data.objects
    bake = ext("addon.bake")
    mirror = plane_object(bpy, "Mirror", 3.0, (0.0, 2.5, 1.5), (math.radians(90), 0, 0))
    mirror.stencil_passes.mirror_alpha = 0.0
    objs["Camera"].location = (0.5, -6.0, 2.0)
    objs["Camera"].rotation_euler = (math.radians(80), 0, 0)
    objs["Bulb"].data.use_shadow = False
    objs["Sun"].rotation_euler = (-0.6, 0.2, 0.0)  # shadows fall toward the camera side
    add_shadow(bpy, "Floor", "Cube", "Ball")
    select(bpy, mirror, objs["Floor"], objs["Cube"], objs["Ball"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    gpu = bake.bake_frame(bpy.context.scene)
    ref = bake.bake_frame(bpy.context.scene, executor="REFERENCE")
    in_mirror = gpu.mirror_mask == 1
    assert in_mirror.sum() > 1000
    assert (gpu.shadow_mask[in_mirror] > 0).sum() > 20 and (gpu.shadow_mask[~in_mirror] > 0).sum() > 20
    levels = {p.level for p in gpu.passes if p.kind == "shadow"}
    assert levels == {0, 1}
    assert np.mean(gpu.shadow_mask == ref.shadow_mask) > 0.999
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995


def test_light_removed_model_in_the_bake(yard, gpu_ready):
    bpy = yard
    objs = bpy.data.objects
    bake = ext("addon.bake")
    objs["Bulb"].data.use_shadow = False
    add_shadow(bpy, "Floor", "Cube", "Ball", "Sun")
    floor = objs["Floor"]
    floor.stencil_passes.shadow_model = "LIGHT_REMOVED"
    scene = bpy.context.scene
    gpu = bake.bake_frame(scene)
    ref = bake.bake_frame(scene, executor="REFERENCE")
    shadowed = gpu.shadow_mask > 0
    assert shadowed.sum() > 50
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995
    objs["Sun"].hide_render = True  # the scene without the sun: what its shadow must show
    without = bake.bake_frame(scene, executor="REFERENCE")
    assert np.abs(ref.color[shadowed] - without.color[shadowed]).max() < 1e-4
    assert (np.abs(ref.color[~shadowed] - without.color[~shadowed]).max(axis=1) > 1e-3).mean() > 0.5


def test_a_spot_shadow_lies_in_its_cone_in_the_bake_and_in_cycles(overlap_stage, tmp_path):
    """Seen from straight above: a long bar under a spot. Its shadow fades with the
    spot's cone (spot_falloff at the floor point under each pixel centre) in the bake
    and in Cycles' render of the rig, and is gone outside the cone."""
    bpy = overlap_stage
    objs = bpy.data.objects
    scene = bpy.context.scene
    passes = ext("addon.core.passes")
    for obj in [o for o in objs if o.stencil_passes.rig_kind == "SHADOW"]:
        bpy.data.objects.remove(obj)
    objs["Cube"].location = (0.0, 0.0, 2.0)
    objs["Cube"].rotation_euler = (0.0, 0.0, 0.0)
    objs["Cube"].scale = (0.3, 6.0, 0.1)
    bpy.ops.object.light_add(type="SPOT", location=(0.0, 0.0, 3.0))
    spot = bpy.context.active_object
    spot.name = "Spot"
    spot.data.spot_size, spot.data.spot_blend = math.radians(90), 0.5
    objs["Camera"].location = (0.0, 0.0, 16.0)
    objs["Camera"].rotation_euler = (0.0, 0.0, 0.0)
    add_shadow(bpy, "Floor", "Cube", "Spot")
    from d3d_rules import ground_under_pixels

    w, h = scene.render.resolution_x, scene.render.resolution_y
    cam = ext("addon.blender_scene").camera_data(scene, bpy.context.evaluated_depsgraph_get(), w, h)
    ground = ground_under_pixels(cam.view_projection, w, h)  # the floor point under each pixel centre
    light = ext("addon.blender_scene").light_data(spot)
    f = passes.spot_falloff(light, ground)
    baked = ext("addon.bake").bake_frame(scene, executor="REFERENCE")
    shadowed = baked.shadow_mask > 0
    strip = (np.abs(ground[..., 0]) < 0.4) & (np.abs(ground[..., 0]) > 0.25)  # beside the bar itself
    strip &= np.abs(ground[..., 1]) < 3.9  # on the floor (8 m)
    assert (strip & (f > 0.5)).sum() > 10 and (strip & (f == 0)).sum() > 10
    assert not (shadowed & (f == 0)).any() and shadowed[strip & (f > 0.05)].all()
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.transparent_max_bounces = 16
    r = render_linear(bpy, scene, tmp_path / "spot.exr")
    assert np.all(r[strip & (f == 0)] > 0.98)                  # outside the cone: no shadow
    lit = strip & (f > 0.05)
    assert np.abs(r[lit] - (1 - 0.5 * f[lit])).max() < 0.05      # faded like the light


def _joined_cubes(bpy):
    """Two closed cubes interpenetrating in one mesh (one object)."""
    import bmesh

    mesh = bpy.data.meshes.new("Joined")
    bm = bmesh.new()
    bmesh.ops.create_cube(bm, size=1.0)
    second = bmesh.ops.create_cube(bm, size=0.8)
    bmesh.ops.translate(bm, verts=second["verts"], vec=(0.45, 0.3, 0.35))
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new("Joined", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location = (0.2, 0.1, 1.0)
    obj.rotation_euler = (0.3, 0.2, 0.4)
    return obj


def _spindle_torus(bpy):
    """A torus whose tube is wider than its ring: one closed surface through itself."""
    rings, sides, major, minor = 24, 12, 0.35, 0.5
    u = np.repeat(np.linspace(0, 2 * np.pi, rings, endpoint=False), sides)
    v = np.tile(np.linspace(0, 2 * np.pi, sides, endpoint=False), rings)
    points = np.stack([(major + minor * np.cos(v)) * np.cos(u), (major + minor * np.cos(v)) * np.sin(u),
                       minor * np.sin(v)], axis=1)
    faces = [(i * sides + j, i * sides + (j + 1) % sides, ((i + 1) % rings) * sides + (j + 1) % sides,
              ((i + 1) % rings) * sides + j) for i in range(rings) for j in range(sides)]
    mesh = bpy.data.meshes.new("Spindle")
    mesh.from_pydata(points.tolist(), [], faces)
    obj = bpy.data.objects.new("Spindle", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler = (0.2, 0.1, 1.1), (0.9, 0.3, 0.0)
    return obj


@pytest.mark.parametrize("caster", ["joined", "spindle"])
@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_every_caster_darkens_once_in_blenders_renders(overlap_stage, tmp_path, engine, caster):
    """#21 point 7: a caster of two interpenetrating closed parts in one mesh, and a
    self-intersecting one, hidden from the camera over a white emissive floor: every
    pixel of the shadow is darkened once (1 - 0.5), in EEVEE as in Cycles; EEVEE gave
    0.25 where the flattened parts overlap (coplanar layers pass its depth test
    together)."""
    bpy = overlap_stage
    objs = bpy.data.objects
    for obj in [o for o in objs if o.stencil_passes.rig_kind == "SHADOW"]:
        bpy.data.objects.remove(obj)
    objs["Cube"].stencil_passes.role = "NONE"
    bpy.data.objects.remove(objs["Cube"])
    bpy.context.view_layer.update()
    obj = _joined_cubes(bpy) if caster == "joined" else _spindle_torus(bpy)
    obj.name = "Caster"
    obj.visible_camera = False
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 240, 180
    add_shadow(bpy, "Floor", "Caster", "Sun")
    use_engine(scene, engine)
    if engine == "CYCLES":
        scene.cycles.min_transparent_bounces = 16  # no Russian roulette: 1 sample shows the expected value
        scene.cycles.transparent_max_bounces = 16
    r = render_linear(bpy, scene, tmp_path / f"{engine}.exr")
    floor = r > 0.05
    shadow = floor & (r < 0.9)
    assert shadow.sum() > 1000, (engine, shadow.sum())
    twice = floor & (r < 0.4)
    # Where the surfaces cross, both layers hold the same point (the same depth): EEVEE
    # 4.2 darkens 1-2 pixels of that curve twice (without the relief: 117 of the joined
    # cubes'), 4.5 and later none, Cycles none.
    assert twice.sum() <= (3 if engine == "EEVEE" else 0), (engine, caster, int(twice.sum()), int(shadow.sum()))
    once = shadow & (np.abs(r - 0.5) < 0.03)
    assert once.sum() >= 0.97 * shadow.sum(), (engine, caster, int(once.sum()), int(shadow.sum()))


@pytest.mark.parametrize("view", ["scene camera", "another view"])
def test_the_relief_is_invisible_to_the_stencil_passes(yard, gpu_ready, view):
    """The rig's shadows with their relief give the stencil passes the same shadow mask
    as the receiver's role-based shadows (the casters flattened by the shadow matrix),
    from the scene camera (F12, the bake) and from a view that is not the camera the
    relief points to (the viewport composite): the passes project the relief back."""
    bpy = yard
    objs = bpy.data.objects
    viewport = ext("addon.viewport")
    objs["Bulb"].data.use_shadow = False
    objs["Cube"].location.z, objs["Cube"].scale = 2.5, (1.5, 1.5, 1.5)  # a relief of up to 3.5 cm
    scene = bpy.context.scene
    scene.render.resolution_x, scene.render.resolution_y = 1280, 960
    other = bpy.data.objects.new("Other view", bpy.data.cameras.new("Other view"))
    scene.collection.objects.link(other)
    other.location, other.rotation_euler = (5.0, -4.0, 0.8), (math.radians(84), 0, math.radians(52))  # grazing

    def mask() -> np.ndarray:
        cam = scene.camera if view == "scene camera" else other
        w, h = scene.render.resolution_x, scene.render.resolution_y
        proj = cam.calc_matrix_camera(bpy.context.evaluated_depsgraph_get(), x=w, y=h, scale_x=1.0, scale_y=1.0)
        return viewport.composite(scene, bpy.context.view_layer, cam.matrix_world.inverted(), proj, w, h).shadow_mask

    add_shadow(bpy, "Floor", "Cube", "Ball", "Sun")
    assert max(abs(o.evaluated_get(bpy.context.evaluated_depsgraph_get()).bound_box[0][2]) for o in shadows(bpy).values())
    rigged = mask()
    select(bpy, objs["Floor"])
    assert bpy.ops.stencil_passes.remove_rig() == {"FINISHED"}
    objs["Floor"].stencil_passes.role = "RECEIVER"
    bpy.context.view_layer.update()
    role = mask()
    assert (role > 0).sum() > 200
    assert np.mean(rigged == role) > 0.999, (int((rigged != role).sum()), int((role > 0).sum()))
