"""Mirror rigs as real objects: add_mirror / remove_rig, live without Python, the
sequence drawing what the rig says, and bad input refused before anything changes.
Real bpy, real files; expected geometry comes from ``reflection_matrix`` of the plane."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PACKAGE, emissive, ext, reported


def select(bpy, active, *others):
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for obj in (active, *others):
        obj.select_set(True)
    bpy.context.view_layer.objects.active = active


def plane_object(bpy, name, size=2.0, location=(0, 0, 0), rotation=(0, 0, 0)):
    mesh = bpy.data.meshes.new(name)
    s = size / 2
    mesh.from_pydata([(-s, -s, 0), (s, -s, 0), (s, s, 0), (-s, s, 0)], [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.location, obj.rotation_euler = location, rotation
    return obj


def world_vertices(bpy, obj):
    """Evaluated vertices in world space and face normals (world, unit)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(depsgraph)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.attributes["position"].data.foreach_get("vector", co)
        fn = np.empty(len(mesh.polygons) * 3, dtype=np.float32)
        mesh.polygons.foreach_get("normal", fn)
    finally:
        ev.to_mesh_clear()
    m = np.array(ev.matrix_world)
    points = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    normals = fn.reshape(-1, 3) @ np.linalg.inv(m[:3, :3])
    return points, normals / np.linalg.norm(normals, axis=1, keepdims=True)


def mirror_plane(bpy, mirror):
    glue = ext("addon.blender_scene")
    return glue.mesh_world_plane(mirror, bpy.context.evaluated_depsgraph_get())


def assert_reflects(bpy, reflection, source, mirror, atol=2e-5):
    """The reflection's world geometry is R · source, with outward (reflected) normals."""
    r = ext("addon.core.matrices").reflection_matrix(mirror_plane(bpy, mirror))
    src, src_n = world_vertices(bpy, source)
    got, got_n = world_vertices(bpy, reflection)
    assert got.shape == src.shape
    assert np.abs(src @ r[:3, :3].T + r[:3, 3] - got).max() < atol
    assert np.abs(src_n @ r[:3, :3].T - got_n).max() < 1e-3  # not inside out


@pytest.fixture
def room(fresh):
    """A free-standing mirror at y = 2 facing −y, Suzanne and a cube in front of it, a
    cone behind it, a point light and a camera looking at the mirror."""
    bpy = fresh
    plane_object(bpy, "Mirror", 3.0, (0, 2, 1.5), (math.radians(90), 0, 0))
    bpy.ops.mesh.primitive_monkey_add(size=1.0, location=(0.5, 0, 1))
    monkey = bpy.context.active_object
    monkey.name = "Suzanne"
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(-1, 0.5, 0.5))
    bpy.context.active_object.name = "Cube"
    bpy.ops.mesh.primitive_cone_add(location=(0, 4, 1))
    bpy.context.active_object.name = "Cone"
    bpy.ops.object.light_add(type="POINT", location=(1, -2, 3))
    bpy.context.active_object.name = "Lamp"
    bpy.ops.object.camera_add(location=(0.3, -6, 1.6), rotation=(math.radians(88), 0, 0))
    scene = bpy.context.scene
    scene.camera = bpy.context.active_object
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0.4, 0.4, 0.4)  # the ambient light
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    return bpy


def generated(bpy, kind=None):
    return sorted(o.name for o in bpy.data.objects
                  if o.stencil_passes.rig_kind != "NONE" and (kind is None or o.stencil_passes.rig_kind == kind))


def test_add_mirror_builds_one_reflection_per_selected_source(room):
    bpy = room
    objs = bpy.data.objects
    select(bpy, objs["Mirror"], objs["Suzanne"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    reflections = [o for o in objs if o.stencil_passes.rig_kind == "REFLECTION"]
    assert len(reflections) == 1
    refl = reflections[0]
    assert refl.stencil_passes.rig_source == objs["Suzanne"] and refl.stencil_passes.rig_plane == objs["Mirror"]
    assert refl.hide_select and refl.type == "MESH"
    lights = [o for o in objs if o.stencil_passes.rig_kind == "REFLECTED_LIGHT"]
    assert [o.stencil_passes.rig_source.name for o in lights] == ["Lamp"]
    coll = objs["Mirror"].stencil_passes.rig_collection
    assert coll is not None and refl.name in coll.objects and lights[0].name in coll.objects
    assert objs["Mirror"].stencil_passes.role == "MIRROR"
    assert_reflects(bpy, refl, objs["Suzanne"], objs["Mirror"])
    # The reflected light: R · M, and it lights the mirror's world only.
    r = ext("addon.core.matrices").reflection_matrix(mirror_plane(bpy, objs["Mirror"]))
    assert np.abs(np.array(lights[0].matrix_world) - r @ np.array(objs["Lamp"].matrix_world)).max() < 1e-5
    assert lights[0].light_linking.receiver_collection == coll
    # Real geometry, not instances: any exporter sees a mesh.
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert not any(inst.is_instance and inst.object.original == refl for inst in depsgraph.object_instances)
    # Running it again changes nothing; a newly selected source is added once.
    before = generated(bpy)
    select(bpy, objs["Mirror"], objs["Suzanne"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    assert generated(bpy) == before
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cube"])
    bpy.ops.stencil_passes.add_mirror()
    assert len(generated(bpy, "REFLECTION")) == 2


def test_add_mirror_without_sources_reflects_what_is_in_front(room):
    bpy = room
    select(bpy, bpy.data.objects["Mirror"])
    bpy.ops.stencil_passes.add_mirror()
    sources = sorted(o.stencil_passes.rig_source.name for o in bpy.data.objects
                     if o.stencil_passes.rig_kind == "REFLECTION")
    assert sources == ["Cube", "Suzanne"]  # not the cone behind it, not the mirror


def test_any_orientation_and_text_mirrors(fresh):
    bpy = fresh
    mirror = plane_object(bpy, "Tilted", 2.0, (1, 2, 3), (0.4, -0.7, 1.1))
    mirror.scale = (1.5, 1.5, 1.5)
    bpy.ops.mesh.primitive_uv_sphere_add(location=(1.5, 1.0, 3.2), radius=0.3)
    ball = bpy.context.active_object
    bpy.ops.object.text_add(location=(-3, 0, 0), rotation=(math.radians(90), 0, 0))
    text = bpy.context.active_object
    text.data.body = "M"
    select(bpy, mirror, ball)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    refl = next(o for o in bpy.data.objects if o.stencil_passes.rig_plane == mirror
                and o.stencil_passes.rig_kind == "REFLECTION")
    assert_reflects(bpy, refl, ball, mirror)
    select(bpy, text, ball)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    refl = next(o for o in bpy.data.objects if o.stencil_passes.rig_plane == text
                and o.stencil_passes.rig_kind == "REFLECTION")
    assert_reflects(bpy, refl, ball, text)


def test_reflections_follow_edits_and_animation_without_python(room):
    bpy = room
    objs = bpy.data.objects
    monkey, mirror = objs["Suzanne"], objs["Mirror"]
    select(bpy, mirror, monkey)
    bpy.ops.stencil_passes.add_mirror()
    refl = next(o for o in objs if o.stencil_passes.rig_kind == "REFLECTION")
    light = next(o for o in objs if o.stencil_passes.rig_kind == "REFLECTED_LIGHT")
    # The extension's handlers play no part: take them out while the rig follows.
    handlers = ext("addon.handlers")
    handlers.unregister()
    try:
        monkey.location = (1, -0.5, 0.7)
        monkey.rotation_euler = (0.3, 0.2, 0.9)
        monkey.scale = (1.0, 2.0, 0.5)
        assert_reflects(bpy, refl, monkey, mirror)
        parent = bpy.data.objects.new("Parent", None)
        bpy.context.scene.collection.objects.link(parent)
        monkey.parent = parent
        parent.location = (0.2, -0.4, 0.1)
        con = monkey.constraints.new("LIMIT_LOCATION")
        con.use_max_z, con.max_z = True, 0.6
        monkey.modifiers.new("Twist", "SIMPLE_DEFORM").angle = 0.7
        monkey.modifiers.new("Sub", "SUBSURF").levels = 1
        assert_reflects(bpy, refl, monkey, mirror)
        mirror.location = (0.5, 2.5, 1.2)
        mirror.rotation_euler = (math.radians(80), 0.1, 0.3)
        assert_reflects(bpy, refl, monkey, mirror)
        r = ext("addon.core.matrices").reflection_matrix(mirror_plane(bpy, mirror))
        bpy.context.view_layer.update()
        assert np.abs(np.array(light.matrix_world) - r @ np.array(objs["Lamp"].matrix_world)).max() < 1e-5
        # Animation: keys on the source, evaluated by frame_set.
        monkey.keyframe_insert("location", frame=1)
        monkey.location = (-0.8, -1.0, 0.2)
        monkey.keyframe_insert("location", frame=10)
        for frame in (1, 5, 10):
            bpy.context.scene.frame_set(frame)
            assert_reflects(bpy, refl, monkey, mirror)
    finally:
        handlers.register()


def test_a_reopened_file_keeps_the_rig_working_with_the_extension_disabled(room, tmp_path):
    bpy = room
    import addon_utils

    objs = bpy.data.objects
    select(bpy, objs["Mirror"], objs["Suzanne"])
    bpy.ops.stencil_passes.add_mirror()
    path = str(tmp_path / "rig.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    addon_utils.disable(PACKAGE, default_set=True)
    try:
        bpy.ops.wm.open_mainfile(filepath=path)
        objs = bpy.data.objects
        refl = next(o for o in objs if o.name.startswith("Suzanne (reflected"))
        objs["Suzanne"].location = (0.9, -1.2, 1.4)
        objs["Mirror"].rotation_euler = (math.radians(85), 0.0, 0.2)
        bpy.context.view_layer.update()
        # Geometry nodes and constraints only: still R · source.
        src, _ = world_vertices(bpy, objs["Suzanne"])
        got, _ = world_vertices(bpy, refl)
        mesh = objs["Mirror"].evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        m = np.array(objs["Mirror"].matrix_world)
        corners = np.array([v.co for v in mesh.vertices]) @ m[:3, :3].T + m[:3, 3]
        objs["Mirror"].evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
        n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
        n /= np.linalg.norm(n)
        reflected = src - 2 * ((src - corners[0]) @ n)[:, None] * n
        assert np.abs(reflected - got).max() < 2e-5
        # The pointers survived, out of sight while the extension is off.
        assert "stencil_passes" in refl.bl_system_properties_get() if hasattr(refl, "bl_system_properties_get") else True
    finally:
        addon_utils.enable(PACKAGE, default_set=True)
    objs = bpy.data.objects
    refl = next(o for o in objs if o.name.startswith("Suzanne (reflected"))
    assert refl.stencil_passes.rig_kind == "REFLECTION" and refl.stencil_passes.rig_source == objs["Suzanne"]


def test_remove_rig_deletes_generated_objects_only(room):
    bpy = room
    objs = bpy.data.objects
    user_objects = sorted(o.name for o in objs)
    user_meshes = sorted(m.name for m in bpy.data.meshes)
    select(bpy, objs["Mirror"])
    bpy.ops.stencil_passes.add_mirror()
    assert generated(bpy)
    refl = next(o for o in objs if o.stencil_passes.rig_kind == "REFLECTION")
    # Selecting a generated object removes its rig too.
    refl.hide_select = False
    select(bpy, refl)
    assert bpy.ops.stencil_passes.remove_rig() == {"FINISHED"}
    assert sorted(o.name for o in objs) == user_objects
    assert sorted(m.name for m in bpy.data.meshes) == user_meshes
    assert not any(c.name.startswith(("Mirror Mirror", "Stencil Passes")) for c in bpy.data.collections)
    assert objs["Mirror"].stencil_passes.role == "NONE"
    select(bpy, objs["Suzanne"])
    with reported(match="No rig selected"):
        bpy.ops.stencil_passes.remove_rig()


def snapshot(bpy):
    return (sorted(o.name for o in bpy.data.objects), sorted(c.name for c in bpy.data.collections),
            sorted(m.name for m in bpy.data.meshes), sorted(g.name for g in bpy.data.node_groups),
            [(o.name, o.stencil_passes.role) for o in bpy.data.objects])


def refused(bpy, match, active, *others):
    before = snapshot(bpy)
    select(bpy, active, *others)
    with reported(match=match):
        bpy.ops.stencil_passes.add_mirror()
    assert snapshot(bpy) == before  # nothing created, nothing changed


def test_bad_mirrors_are_refused_with_the_fix(room):
    bpy = room
    objs = bpy.data.objects
    bumpy = plane_object(bpy, "Bumpy", 2.0, (3, 2, 1))
    bumpy.data.vertices[0].co.z = 0.0032
    refused(bpy, r"Mirror 'Bumpy' is not planar: .* mm off its best-fit plane", bumpy, objs["Suzanne"])
    empty_mesh = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    bpy.context.scene.collection.objects.link(empty_mesh)
    refused(bpy, r"Mirror 'Hollow' has no faces", empty_mesh)
    flat = plane_object(bpy, "Flat", 2.0, (3, 2, 1))
    flat.scale = (1, 0, 1)
    refused(bpy, r"Mirror 'Flat' has zero area: its vertices lie on a line", flat)
    dot = plane_object(bpy, "Dot", 2.0, (3, 2, 1))
    dot.scale = (0, 0, 0)
    refused(bpy, r"Mirror 'Dot' has zero area", dot)
    lamp = objs["Lamp"]
    refused(bpy, r"Mirror 'Lamp' is a light, not a surface", lamp, objs["Suzanne"])


def test_a_mirror_cannot_be_its_own_source_nor_reflect_its_rig(room):
    bpy = room
    objs = bpy.data.objects
    rigs = ext("addon.rigs")
    glue = ext("addon.blender_scene")
    before = snapshot(bpy)
    with pytest.raises(glue.SceneError, match="Mirror 'Mirror' cannot reflect itself"):
        rigs.build_mirror_rig(bpy.context.scene, bpy.context.view_layer, objs["Mirror"], [objs["Mirror"]])
    assert snapshot(bpy) == before
    select(bpy, objs["Mirror"], objs["Suzanne"])
    bpy.ops.stencil_passes.add_mirror()
    refl = next(o for o in objs if o.stencil_passes.rig_kind == "REFLECTION")
    refl.hide_select = False
    refused(bpy, r"'Suzanne \(reflected in Mirror\)' is a generated reflection of 'Mirror's rig", objs["Mirror"], refl)


def test_library_linked_mirrors_and_sources_are_refused(room, tmp_path):
    bpy = room
    lib_path = str(tmp_path / "library.blend")
    lib_mirror = plane_object(bpy, "LibGlass", 2.0, (2, 2, 1), (math.radians(90), 0, 0))
    bpy.data.libraries.write(lib_path, {lib_mirror, lib_mirror.data})
    bpy.data.objects.remove(lib_mirror)
    with bpy.data.libraries.load(lib_path, link=True) as (_data_from, data_to):
        data_to.objects = ["LibGlass"]
    linked = data_to.objects[0]
    bpy.context.scene.collection.objects.link(linked)
    bpy.context.view_layer.update()
    refused(bpy, r"Mirror 'LibGlass' is linked from .*library.blend.* Make Local", linked, bpy.data.objects["Suzanne"])
    refused(bpy, r"Source 'LibGlass' is linked from", bpy.data.objects["Mirror"], linked)


def test_frame_changes_reread_only_what_moves_and_renders_follow(room, gpu_ready, tmp_path):
    bpy = room
    objs = bpy.data.objects
    scene = bpy.context.scene
    runtime, bake = ext("addon.runtime"), ext("addon.bake")
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cube"])
    bpy.ops.stencil_passes.add_mirror()
    scene.frame_start, scene.frame_end = 1, 2
    cube = objs["Cube"]
    scene.frame_set(1)
    first = bake.bake_frame(scene)
    device = runtime.pooled_device(160, 120)
    misses, uploads = runtime.mesh_cache_misses, device.mesh_uploads
    # A static scene: a frame change re-reads and re-uploads nothing.
    scene.frame_set(2)
    bake.bake_frame(scene)
    scene.frame_set(1)
    again = bake.bake_frame(scene)
    assert runtime.mesh_cache_misses == misses and device.mesh_uploads == uploads
    assert np.array_equal(first.color, again.color)
    # Animated: the cube and its reflection alone are read again, and the bake moves.
    cube.keyframe_insert("location", frame=1)
    cube.location.z += 1.2  # up, above Suzanne: its reflection moves across the mirror
    cube.keyframe_insert("location", frame=2)
    scene.frame_set(1)
    bake.bake_frame(scene)
    misses, moves = runtime.mesh_cache_misses, runtime.mesh_cache_moves
    scene.frame_set(2)
    moved = bake.bake_frame(scene)
    # The cube's mesh is moved (its transform is animated); its reflection is read again:
    # in a render it is cut to what the camera sees through the mirror (the portal), which
    # a move changes. The result is what a fresh read gives.
    assert runtime.mesh_cache_misses - misses == 1 and runtime.mesh_cache_moves - moves == 1
    runtime.free_meshes()
    fresh_read = bake.bake_frame(scene)
    assert np.mean(np.abs(fresh_read.color - moved.color).max(axis=2) < 1e-4) > 0.999
    assert np.mean(fresh_read.mirror_mask == moved.mirror_mask) > 0.999
    refl = next(o for o in objs if o.stencil_passes.rig_source == cube and o.stencil_passes.rig_kind == "REFLECTION")
    assert_reflects(bpy, refl, cube, objs["Mirror"])
    changed = np.abs(moved.color - first.color).max(axis=2) > 0.02  # grey cube on grey: 0.056
    assert changed[moved.mirror_mask == 1].sum() > 20
    # Blender's own animation render (Workbench) evaluates the rig per frame too. (The
    # opaque mirror hides its virtual world behind it in Workbench: hide the mirror.)
    objs["Mirror"].hide_render = True
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.render.filepath = str(tmp_path / "wb_")
    scene.render.image_settings.file_format = "PNG"
    refl.hide_render = True
    bpy.ops.render.render(animation=True)
    plain = [tmp_path / f"wb_{f:04d}.png" for f in (1, 2)]
    refl.hide_render = False
    scene.render.filepath = str(tmp_path / "rig_")
    bpy.ops.render.render(animation=True)
    rigged = [tmp_path / f"rig_{f:04d}.png" for f in (1, 2)]
    assert all(p.exists() for p in plain + rigged)
    # The reflection is visible in Workbench at both frames, at a different place in each.
    images = [bpy.data.images.load(str(p)) for p in plain + rigged]
    px = []
    for im in images:
        a = np.empty(len(im.pixels), dtype=np.float32)
        im.pixels.foreach_get(a)
        px.append(a.reshape(im.size[1], im.size[0], 4))
    diff1, diff2 = np.abs(px[2] - px[0]).max(axis=2) > 0.05, np.abs(px[3] - px[1]).max(axis=2) > 0.05
    assert diff1.sum() > 20 and diff2.sum() > 20 and not np.array_equal(diff1, diff2)


def glossy_mirror(bpy):
    """A 3 m vertical mirror at y = 2 of a perfect glossy material (Cycles' mirror), cast
    no shadow, its stencil surface fully transparent over its reflection."""
    mirror = plane_object(bpy, "Mirror", 3.0, (0.0, 2.0, 1.2), (math.radians(90), 0, 0))
    glossy = bpy.data.materials.new("Glossy")
    if bpy.app.version < (5, 0, 0):
        glossy.use_nodes = True
    nodes = glossy.node_tree.nodes
    nodes.clear()
    shader = nodes.new("ShaderNodeBsdfGlossy" if "ShaderNodeBsdfGlossy" in dir(bpy.types) else "ShaderNodeBsdfAnisotropic")
    shader.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    shader.inputs["Roughness"].default_value = 0.0
    out = nodes.new("ShaderNodeOutputMaterial")
    glossy.node_tree.links.new(shader.outputs[0], out.inputs["Surface"])
    mirror.data.materials.append(glossy)
    mirror.visible_shadow = False
    mirror.stencil_passes.mirror_alpha = 0.0
    return mirror


def test_the_mirror_shows_what_a_cycles_mirror_shows(fresh, gpu_ready, tmp_path):
    """Against Cycles (a perfect glossy mirror, flat emission colours, 1 sample at pixel
    centres): inside the baked mirror mask, the same object is seen in the same pixel."""
    bpy = fresh
    scene = bpy.context.scene
    colours = {"Red": (1.0, 0.0, 0.0), "Green": (0.0, 1.0, 0.0), "Blue": (0.0, 0.0, 1.0)}
    places = {"Red": (-0.8, -0.5, 1.0), "Green": (0.6, -1.5, 0.6), "Blue": (0.2, 0.5, 1.6)}
    for name, rgb in colours.items():
        bpy.ops.mesh.primitive_cube_add(size=0.7, location=places[name], rotation=(0.3, 0.2, 0.5))
        obj = bpy.context.active_object
        obj.name = name
        mat = emissive(bpy, name, rgb)
        mat.diffuse_color = (*rgb, 1.0)
        obj.data.materials.append(mat)
    mirror = glossy_mirror(bpy)
    bpy.ops.object.camera_add(location=(0.4, -6.0, 1.8), rotation=(math.radians(86), 0, math.radians(3)))
    scene.camera = bpy.context.active_object
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)  # the stencil passes' ambient
    if bpy.app.version < (5, 0, 0):
        scene.world.use_nodes = True
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0, 0, 0, 1)  # both: black
    scene.render.resolution_x, scene.render.resolution_y = 160, 120
    scene.render.resolution_percentage = 100
    select(bpy, mirror, *(bpy.data.objects[n] for n in colours))
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    # Cycles sees the rig's reflections behind the mirror only through the mirror's
    # glossy reflection of the real cubes: hide them from Cycles' camera rays.
    for obj in bpy.data.objects:
        if obj.stencil_passes.rig_kind == "REFLECTION":
            obj.visible_camera = obj.visible_glossy = False
    baked = ext("addon.bake").bake_frame(scene)
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(tmp_path / "cycles.exr")
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(scene.render.filepath)
    cycles = np.stack([next(v for k, v in channels.items() if k.endswith(c)) for c in "RGB"], axis=-1)

    def classify(rgb):
        keys = np.array([(0, 0, 0), *colours.values()], dtype=np.float64)
        return np.argmin(np.linalg.norm(np.asarray(rgb)[..., None, :3] - keys, axis=-1), axis=-1)

    inside = baked.mirror_mask == 1
    ours, theirs = classify(baked.color[..., :3])[inside], classify(cycles)[inside]
    assert inside.sum() > 3000 and len(np.unique(ours)) >= 3  # black and reflected cubes
    assert (ours > 0).sum() > 200  # enough reflected cube pixels to compare
    assert np.mean(ours == theirs) > 0.97, np.mean(ours == theirs)
