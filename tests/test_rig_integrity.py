"""Rigs after hand edits (part of issue 21): a deleted rig collection re-linked by the
next Add Mirror, orphans of a deleted mirror or source removed, roles that do not
collide, and refusals that say what is wrong. Each checked through the operators."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext, reported
from test_bake import build_wall_room
from test_mirror_rigs import select


@pytest.fixture
def room(fresh, gpu_ready):
    bpy = build_wall_room(fresh)
    objs = bpy.data.objects
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cube"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    return bpy


def generated(bpy, kind="REFLECTION"):
    return sorted(o.name for o in bpy.data.objects if o.stencil_passes.rig_kind == kind)


def red_in_mirror(bpy):
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    red = np.all(np.abs(baked.color[..., :3] - (1, 0, 0)) < 1e-3, axis=2)
    return int(red[baked.mirror_mask == 1].sum())


def test_a_rig_collection_deleted_by_hand_is_linked_again(room, tmp_path, capsys):
    bpy = room
    mirror = bpy.data.objects["Mirror"]
    before = red_in_mirror(bpy)
    assert before > 20
    bpy.data.collections.remove(mirror.stencil_passes.rig_collection)
    bpy.context.view_layer.update()
    assert all(not bpy.data.objects[n].users_collection for n in generated(bpy))  # 0 users: lost on save
    select(bpy, mirror, bpy.data.objects["Suzanne"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    out = capsys.readouterr().out
    assert "repaired: " in out and "linked back into 'Mirror Mirror'" in out
    assert all(bpy.data.objects[n].users_collection for n in generated(bpy))
    assert red_in_mirror(bpy) == before
    path = str(tmp_path / "repaired.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert len(generated(bpy)) == 2 and red_in_mirror(bpy) == before


def test_reflections_of_a_deleted_mirror_or_source_are_removed(room, capsys):
    bpy = room
    objs = bpy.data.objects
    cube = objs["Cube"]
    bpy.data.objects.remove(cube)  # a source deleted by hand
    select(bpy, objs["Mirror"], objs["Suzanne"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    assert "removed: 'Cube (reflected in Mirror)' (its source was deleted)" in capsys.readouterr().out
    assert generated(bpy) == ["Suzanne (reflected in Mirror)"]
    bpy.data.objects.remove(objs["Mirror"])  # the mirror deleted by hand
    leftovers = generated(bpy) + generated(bpy, "REFLECTED_LIGHT") + generated(bpy, "FRAME")
    assert leftovers
    # Until it is cleaned up, the reflection shows nothing (not its source inside out).
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert len(objs["Suzanne (reflected in Mirror)"].evaluated_get(depsgraph).data.vertices) == 0
    select(bpy, objs["Suzanne (reflected in Mirror)"])
    assert bpy.ops.stencil_passes.remove_rig() == {"FINISHED"}
    assert "whose rig was gone" in capsys.readouterr().out
    assert generated(bpy) == generated(bpy, "REFLECTED_LIGHT") == generated(bpy, "FRAME") == []
    assert "Suzanne" in objs and "Wall" in objs  # the user's objects stay


def test_a_receiver_cannot_also_be_a_mirror(room):
    bpy = room
    objs = bpy.data.objects
    floor = objs["Floor"]
    floor.stencil_passes.role = "RECEIVER"
    before = sorted(o.name for o in objs)
    select(bpy, floor, objs["Cube"])
    with reported(match="'Floor' is a shadow receiver: it cannot also be a mirror"):
        bpy.ops.stencil_passes.add_mirror()
    assert sorted(o.name for o in objs) == before and floor.stencil_passes.role == "RECEIVER"


def test_a_solid_given_the_mirror_role_is_said_not_planar_in_mm(fresh, gpu_ready):
    bpy = fresh
    bpy.ops.mesh.primitive_cube_add(size=1.0)
    cube = bpy.context.active_object
    with reported(match=r"Mirror 'Cube' is not planar: 707\.1 mm off its best-fit plane .*: use a flat mesh"):
        bpy.ops.stencil_passes.add_mirror()
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    select(bpy, empty, cube)
    with reported(match="Mirror 'Empty' is an empty, not a surface"):
        bpy.ops.stencil_passes.add_mirror()


def test_shadow_materials_are_owned_by_pointer_not_by_name(fresh, gpu_ready):
    """A receiver renamed and a new receiver given its old name: each keeps its own
    shadow material (found by pointer), so one's shadow colour leaves the other's."""
    bpy = fresh
    build_wall_room(bpy)
    objs = bpy.data.objects
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    bpy.context.scene.collection.objects.link(sun)
    select(bpy, objs["Floor"], objs["Cube"], sun)
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}
    objs["Floor"].name = "Old Floor"
    bpy.ops.mesh.primitive_plane_add(size=3.0, location=(3.0, -2.0, 0.0))
    new = bpy.context.active_object
    new.name = "Floor"
    select(bpy, new, objs["Suzanne"], sun)
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}

    def materials(receiver):
        return {o.material_slots[0].material for o in bpy.data.objects
                if o.stencil_passes.rig_kind == "SHADOW" and o.stencil_passes.rig_plane == receiver}

    old, fresh_mats = materials(objs["Old Floor"]), materials(new)
    assert old and fresh_mats and not old & fresh_mats
    new.stencil_passes.shadow_color = (1.0, 0.0, 0.0)
    assert all(tuple(m.node_tree.nodes["Shadow Colour"].inputs[0].default_value)[:3] != (1.0, 0.0, 0.0)
               for m in old)


def test_shadow_rig_notes_a_parented_light_inside_and_refuses_faceless_casters(fresh, gpu_ready):
    bpy = fresh
    build_wall_room(bpy)
    objs = bpy.data.objects
    bulb = bpy.data.objects.new("Bulb", bpy.data.lights.new("Bulb", "POINT"))
    bpy.context.scene.collection.objects.link(bulb)
    bulb.parent = objs["Cube"]  # at the cube's centre in the world, (0, 0, 0) as its location
    bulb.matrix_parent_inverse.identity()
    bpy.context.view_layer.update()
    select(bpy, objs["Floor"], objs["Cube"], bulb)
    bpy.ops.stencil_passes.add_planar_shadow()
    report = ext("addon.shadow_rigs").build_shadow_rig(bpy.context.scene, bpy.context.view_layer, objs["Floor"],
                                                       [objs["Cube"]], [bulb])
    assert "note: light 'Bulb' is inside 'Cube''s bounds" in report.message()
    hollow = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    bpy.context.scene.collection.objects.link(hollow)
    before = (sorted(o.name for o in objs), sorted(c.name for c in bpy.data.collections),
              sorted(g.name for g in bpy.data.node_groups))
    select(bpy, objs["Wall"], hollow, bulb)
    with reported(match="No caster of receiver 'Wall' has faces .'Hollow' .no faces: nothing to cast..: select"):
        bpy.ops.stencil_passes.add_planar_shadow()
    assert (sorted(o.name for o in objs), sorted(c.name for c in bpy.data.collections),
            sorted(g.name for g in bpy.data.node_groups)) == before  # nothing left behind


def test_broken_rigs_are_listed_and_repaired_with_one_button(room, capsys):
    bpy = room
    rigs = ext("addon.rigs")
    scene = bpy.context.scene
    assert rigs.problems(scene) == []
    assert bpy.ops.stencil_passes.repair_rigs() == {"CANCELLED"}  # "every rig is whole, nothing to repair"
    assert "every rig is whole, nothing to repair" in capsys.readouterr().out
    mirror = bpy.data.objects["Mirror"]
    coll = mirror.stencil_passes.rig_collection
    for parent in [c for c in bpy.data.collections if coll.name in c.children]:
        parent.children.unlink(coll)  # the rig collection unlinked by hand
    refl = bpy.data.objects["Suzanne (reflected in Mirror)"]
    other = bpy.data.collections.new("Elsewhere")
    scene.collection.children.link(other)
    other.objects.link(refl)
    coll.objects.unlink(refl)  # a generated object moved out of its collection
    bpy.data.objects.remove(bpy.data.objects["Cube"])  # a source deleted
    found = rigs.problems(scene)
    assert ("Mirror", "its rig collection 'Mirror Mirror' is not in this scene") in found
    assert ("Mirror", "1 generated object(s) outside 'Mirror Mirror': 'Suzanne (reflected in Mirror)'") in found
    assert ("Cube (reflected in Mirror)", "its mirror, receiver, source or light is gone") in found
    assert bpy.ops.stencil_passes.repair_rigs() == {"FINISHED"}
    out = capsys.readouterr().out
    assert "repaired: the rig collection 'Mirror Mirror' linked into scene 'Scene'" in out
    assert "'Suzanne (reflected in Mirror)' linked back into 'Mirror Mirror'" in out
    assert "removed: 'Cube (reflected in Mirror)' (its rig's input is gone)" in out
    assert rigs.problems(scene) == []
    assert red_in_mirror(bpy) > 20


def test_a_collection_instance_reflects_and_casts_like_what_it_instances(fresh, gpu_ready):
    """An Empty instancing a collection as a rig source and as a caster: its reflection
    and its shadow are real geometry, and the bake shows them, as a role mirror shows the
    instance itself."""
    bpy = fresh
    build_wall_room(bpy)
    objs = bpy.data.objects
    props = bpy.data.collections.new("Props")
    cube = objs["Cube"]
    for c in list(cube.users_collection):
        c.objects.unlink(cube)
    props.objects.link(cube)  # the cube lives only inside the instanced collection
    inst = bpy.data.objects.new("Instance", None)
    inst.instance_type, inst.instance_collection = "COLLECTION", props
    inst.location = (0.6, 0.1, 0.3)
    bpy.context.scene.collection.objects.link(inst)
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (0.4, -0.3, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    select(bpy, objs["Mirror"], inst)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    select(bpy, objs["Floor"], inst, sun)
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}
    depsgraph = bpy.context.evaluated_depsgraph_get()
    reflection = objs["Instance (reflected in Mirror)"]
    shadow = next(o for o in objs if o.stencil_passes.rig_kind == "SHADOW")
    assert len(reflection.evaluated_get(depsgraph).data.vertices) == 8
    assert len(shadow.evaluated_get(depsgraph).data.vertices) > 0
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    green = np.all(np.abs(baked.color[..., :3] - (0, 1, 0)) < 1e-3, axis=2)
    assert green[baked.mirror_mask == 1].sum() > 20  # the instanced cube, in the mirror
    assert (baked.shadow_mask > 0).sum() > 50


def workbench(bpy, scene, path):
    """A Workbench F12 of ``scene`` (flat object colours, AA off) as its red channel."""
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.render_aa = "OFF"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "MATERIAL"
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True, scene=scene.name)
    channels = ext("addon.exr").read_channels(str(path))
    return np.stack([next(v for k, v in channels.items() if k.endswith(c)) for c in "RGB"], axis=-1)


def test_linked_copy_scenes_each_get_their_own_rig(room, tmp_path, capsys):
    """#21 point 2: a Linked Copy shares the mirror and the first scene's collections.
    A rig made in the copy for an object only the copy has goes into the copy's own
    ``Stencil Passes`` (the first scene's is unlinked from the copy, and said), so the
    first scene's renders are unchanged; each scene has its own rig collection of the
    shared mirror, both work after save and reopen, and Remove Rig in one keeps the
    other's."""
    bpy = room
    first = bpy.context.scene
    objs = bpy.data.objects
    before = workbench(bpy, first, tmp_path / "a.exr")
    baked_a = ext("addon.bake").bake_frame(first)
    bpy.ops.scene.new(type="LINK_COPY")
    copy = bpy.context.scene
    assert copy != first and objs["Mirror"] in set(copy.objects)
    assert [p for p in ext("addon.rigs").problems(copy) if f"the rigs of scene '{first.name}' show in this scene" in p[1]]
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.35, location=(0.8, 0.2, 1.1))
    ball = bpy.context.view_layer.objects.active
    ball.name = "Ball"
    assert ball.name not in first.objects
    select(bpy, objs["Mirror"], ball)
    capsys.readouterr()
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    report = capsys.readouterr().out
    assert f"the rigs of scene '{first.name}' no longer show in scene '{copy.name}'" in report
    rigs_of = {scene.name: {o.name for o in scene.objects if o.stencil_passes.rig_kind != "NONE"}
               for scene in (first, copy)}
    assert "Ball (reflected in Mirror)" in rigs_of[copy.name]
    assert not rigs_of[first.name] & rigs_of[copy.name]  # no generated object in both
    colls = {c["stencil_passes_scene"].name: c for c in bpy.data.collections if c.get("stencil_passes_group") == "RIG"}
    assert set(colls) == {first.name, copy.name} and colls[first.name] != colls[copy.name]
    # The first scene renders as before: nothing of the copy's rig shows in it.
    after = workbench(bpy, first, tmp_path / "a2.exr")
    assert np.abs(after - before).max() < 1e-6
    assert np.array_equal(ext("addon.bake").bake_frame(first).mirror_mask, baked_a.mirror_mask)
    baked_b = ext("addon.bake").bake_frame(copy)
    assert (baked_b.mirror_mask == 1).sum() > 1000 and not ext("addon.rigs").problems(copy)
    path = str(tmp_path / "two_scenes.blend")
    names = first.name, copy.name
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    first, copy = bpy.data.scenes[names[0]], bpy.data.scenes[names[1]]
    assert np.array_equal(ext("addon.bake").bake_frame(first).mirror_mask, baked_a.mirror_mask)
    assert np.array_equal(ext("addon.bake").bake_frame(copy).mirror_mask, baked_b.mirror_mask)
    # Remove Rig in the copy: its rig goes, the first scene's stays (the mirror too).
    with bpy.context.temp_override(scene=copy, view_layer=copy.view_layers[0]):
        select(bpy, bpy.data.objects["Mirror"])
        assert bpy.ops.stencil_passes.remove_rig() == {"FINISHED"}
    assert not [o for o in copy.objects if o.stencil_passes.rig_kind != "NONE"]
    assert bpy.data.objects["Mirror"].stencil_passes.role == "MIRROR"
    assert np.array_equal(ext("addon.bake").bake_frame(first).mirror_mask, baked_a.mirror_mask)


def _break(bpy, how):
    objs = bpy.data.objects
    mirror = objs["Mirror"]
    if how == "collection deleted":
        bpy.data.collections.remove(mirror.stencil_passes.rig_collection)
    elif how == "object moved out":
        reflection = objs["Cube (reflected in Mirror)"]
        mirror.stencil_passes.rig_collection.objects.unlink(reflection)
        bpy.context.scene.collection.objects.link(reflection)
    elif how == "source deleted":
        bpy.data.objects.remove(objs["Cube"])
    elif how == "linked copy":
        bpy.ops.scene.new(type="LINK_COPY")
    bpy.context.view_layer.update()


@pytest.mark.parametrize("how", ["collection deleted", "object moved out", "source deleted", "linked copy"])
def test_each_repaired_state_survives_save_and_reopen(room, tmp_path, how):
    """#21 point 9: after a hand edit and Repair, the file saved and reopened with the
    extension enabled has no problem and bakes the same; reopened with it disabled it
    loads with every generated object and modifier intact, and enabled again it still
    has no problem."""
    import addon_utils
    from conftest import PACKAGE

    bpy = room
    _break(bpy, how)
    scene_name = bpy.context.scene.name
    rigs = ext("addon.rigs")
    assert rigs.problems(bpy.context.scene), how
    assert bpy.ops.stencil_passes.repair_rigs() == {"FINISHED"}
    assert not rigs.problems(bpy.context.scene), how
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    generated = sorted((o.name, tuple(m.name for m in o.modifiers)) for o in bpy.data.objects
                       if o.stencil_passes.rig_kind != "NONE" and o.users_collection)
    path = str(tmp_path / "repaired.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.data.scenes[scene_name]
    assert not ext("addon.rigs").problems(scene), how
    assert np.array_equal(ext("addon.bake").bake_frame(scene).mirror_mask, baked.mirror_mask)
    addon_utils.disable(PACKAGE, default_set=True)
    try:
        bpy.ops.wm.open_mainfile(filepath=path)
        names = dict(generated)
        kept = sorted((o.name, tuple(m.name for m in o.modifiers)) for o in bpy.data.objects
                      if o.name in names and o.users_collection)
        assert [g for g in generated if g not in kept] == [], how
    finally:
        addon_utils.enable(PACKAGE, default_set=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert not ext("addon.rigs").problems(bpy.data.scenes[scene_name]), how


def test_a_rig_collection_linked_into_another_scene_by_hand_is_unlinked(room, capsys):
    """#21 point 1: a rig linked by hand into another scene is listed there as a problem
    and Repair unlinks it; the other scene's own objects are untouched."""
    bpy = room
    first = bpy.context.scene
    other = bpy.data.scenes.new("Other")
    other.collection.objects.link(bpy.data.objects["Suzanne"])
    coll = bpy.data.objects["Mirror"].stencil_passes.rig_collection
    other.collection.children.link(coll)
    rigs = ext("addon.rigs")
    assert [p for p in rigs.problems(other) if p[0] == coll.name]
    with bpy.context.temp_override(scene=other, view_layer=other.view_layers[0]):
        capsys.readouterr()
        assert bpy.ops.stencil_passes.repair_rigs() == {"FINISHED"}
    assert (f"repaired: the rig '{coll.name}' of scene '{first.name}' no longer shows in scene 'Other'"
            in capsys.readouterr().out)
    assert coll not in other.collection.children_recursive and coll in first.collection.children_recursive
    assert not [o for o in other.objects if o.stencil_passes.rig_kind != "NONE"]
    assert "Suzanne" in other.objects and not rigs.problems(other) and not rigs.problems(first)


@pytest.mark.parametrize("deleted", ["Floor", "Sun", "Cube"])
def test_shadows_of_a_deleted_receiver_light_or_caster_show_nothing_and_go(fresh, gpu_ready, capsys, deleted):
    bpy = build_wall_room(fresh)
    objs = bpy.data.objects
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (-0.7, 0.4, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    select(bpy, objs["Floor"], objs["Cube"], sun)
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}
    shadow = objs["Cube shadow of Sun on Floor"]
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert len(shadow.evaluated_get(depsgraph).data.polygons) > 0
    bpy.data.objects.remove(objs[deleted])  # the receiver, the light or the caster deleted by hand
    bpy.context.view_layer.update()
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert len(shadow.evaluated_get(depsgraph).data.vertices) == 0  # nothing left to see
    rigs = ext("addon.rigs")
    assert [p for p in rigs.problems(bpy.context.scene) if p[0] == "Cube shadow of Sun on Floor"]
    capsys.readouterr()
    assert bpy.ops.stencil_passes.repair_rigs() == {"FINISHED"}
    assert "removed: 'Cube shadow of Sun on Floor' (its rig's input is gone)" in capsys.readouterr().out
    assert "Cube shadow of Sun on Floor" not in objs and not rigs.problems(bpy.context.scene)


def test_a_geometry_nodes_instancer_reflects_and_casts_like_what_it_instances(fresh, gpu_ready):
    """#21 point 5: a mesh whose geometry nodes put cubes on its points (instances, not
    realized) as a mirror source and a caster: its reflection and shadow are real
    geometry of every instance, and the bake shows them in the mirror."""
    bpy = fresh
    build_wall_room(bpy)
    objs = bpy.data.objects
    carrier = bpy.data.objects.new("Carrier", bpy.data.meshes.new("Carrier"))
    carrier.data.from_pydata([(-0.3, 0.0, 0.0), (0.3, 0.0, 0.0), (0.0, 0.0, 0.5)], [], [])
    carrier.location = (0.9, -0.2, 0.4)
    bpy.context.scene.collection.objects.link(carrier)
    tree = bpy.data.node_groups.new("Cubes on points", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    group_in, group_out = tree.nodes.new("NodeGroupInput"), tree.nodes.new("NodeGroupOutput")
    cube = tree.nodes.new("GeometryNodeMeshCube")
    cube.inputs["Size"].default_value = (0.2, 0.2, 0.2)
    on_points = tree.nodes.new("GeometryNodeInstanceOnPoints")
    tree.links.new(group_in.outputs[0], on_points.inputs["Points"])
    tree.links.new(cube.outputs[0], on_points.inputs["Instance"])
    tree.links.new(on_points.outputs[0], group_out.inputs[0])
    carrier.modifiers.new("Instances", "NODES").node_group = tree
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (0.4, -0.3, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    select(bpy, objs["Mirror"], carrier)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    select(bpy, objs["Floor"], carrier, sun)
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}
    depsgraph = bpy.context.evaluated_depsgraph_get()
    reflection = objs["Carrier (reflected in Mirror)"]
    shadow = next(o for o in objs if o.stencil_passes.rig_kind == "SHADOW")
    assert len(reflection.evaluated_get(depsgraph).data.vertices) == 3 * 8  # every instance, realized
    assert len(shadow.evaluated_get(depsgraph).data.polygons) > 0
    baked = ext("addon.bake").bake_frame(bpy.context.scene)
    assert (baked.mirror_mask == 1).sum() > 500
    assert (baked.shadow_mask > 0).sum() > 5  # three 20 cm cubes' shadows at 160 × 120
