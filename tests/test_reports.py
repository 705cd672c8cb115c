"""What the rig operators say, word for word (#21 point 6): created / kept / repaired /
removed / skipped, each with its reason, notes apart; refusals naming the object and the
fix. Every message is the whole status-bar line an artist reads."""

from __future__ import annotations

import math

import pytest
from conftest import reported
from test_bake import build_wall_room
from test_mirror_rigs import select


@pytest.fixture
def room(fresh, gpu_ready):
    return build_wall_room(fresh)


def said(capsys, op) -> str:
    """The INFO line ``op`` reported (Blender prints reports in background mode)."""
    capsys.readouterr()
    assert op() == {"FINISHED"}
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("Info: ")]
    assert len(lines) == 1, lines
    return lines[0][len("Info: "):]


def test_mirror_rig_reports(room, capsys):
    bpy = room
    objs = bpy.data.objects
    add = bpy.ops.stencil_passes.add_mirror
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cube"])
    assert said(capsys, add) == ("Mirror 'Mirror': 2 created (Suzanne (reflected in Mirror), "
                                 "Cube (reflected in Mirror)) 0 kept")
    assert said(capsys, add) == "Mirror 'Mirror': 0 created 2 kept"
    # A camera selected as a source: skipped, with the reason.
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Camera"])
    assert said(capsys, add) == ("Mirror 'Mirror': 0 created 1 kept; skipped: 'Camera' (a camera: nothing "
                                 "to reflect)")
    # Hand edits: the rig collection deleted, a source deleted.
    bpy.data.collections.remove(objs["Mirror"].stencil_passes.rig_collection)
    bpy.data.objects.remove(objs["Cube"])
    bpy.context.view_layer.update()
    select(bpy, objs["Mirror"], objs["Suzanne"])
    assert said(capsys, add) == (
        "Mirror 'Mirror': 0 created 1 kept; repaired: the rig collection 'Mirror Mirror' linked into scene "
        "'Scene'; 'Mirror Frame' linked back into 'Mirror Mirror'; 'Mirror Frame Flip' linked back into 'Mirror "
        "Mirror'; 'Suzanne (reflected in Mirror)' linked back into 'Mirror Mirror'; removed: 'Cube (reflected "
        "in Mirror)' (its source was deleted)")


def test_notes_for_a_rig_that_shows_nothing(room, capsys):
    """A source behind the mirror plane, and a mirror seen from behind by the camera."""
    bpy = room
    objs = bpy.data.objects
    add = bpy.ops.stencil_passes.add_mirror
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cone"])  # the cone stands behind the wall
    assert said(capsys, add) == (
        "Mirror 'Mirror': 2 created (Suzanne (reflected in Mirror), Cone (reflected in Mirror)) 0 kept; note: "
        "'Cone' lies behind the plane of mirror 'Mirror': its reflection is in front of the mirror and never "
        "seen in it")
    objs["Camera"].location.y = 6.0  # behind the wall, looking away from the mirror's front
    objs["Camera"].rotation_euler = (math.radians(87), 0, math.radians(180))
    bpy.context.view_layer.update()
    select(bpy, objs["Mirror"], objs["Suzanne"])
    assert said(capsys, add) == (
        "Mirror 'Mirror': 0 created 1 kept; note: mirror 'Mirror' faces away from camera 'Camera', which sees its "
        "back and no reflection: turn the mirror, flip its normals or make it Two-Sided")


def test_shadow_rig_reports(room, capsys):
    bpy = room
    objs = bpy.data.objects
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.rotation_euler = (-0.7, 0.4, 0.0)
    bpy.context.scene.collection.objects.link(sun)
    sun.data.energy = 0.0
    hollow = bpy.data.objects.new("Hollow", bpy.data.meshes.new("Hollow"))
    hollow.data.from_pydata([(0, 0, 1), (1, 0, 1)], [(0, 1)], [])
    bpy.context.scene.collection.objects.link(hollow)
    bpy.context.view_layer.update()
    add = bpy.ops.stencil_passes.add_planar_shadow
    select(bpy, objs["Floor"], objs["Cube"], hollow, sun)
    assert said(capsys, add) == ("Receiver 'Floor': 1 created (Cube shadow of Sun on Floor) 0 kept; skipped: "
                                 "'Hollow' (no faces: nothing to cast); note: light 'Sun' has energy 0: its "
                                 "shadows appear when it rises")
    sun.data.energy = 1.0
    assert said(capsys, add) == "Receiver 'Floor': 0 created 1 kept; skipped: 'Hollow' (no faces: nothing to cast)"


def test_remove_and_repair_reports(room, capsys):
    bpy = room
    objs = bpy.data.objects
    select(bpy, objs["Mirror"], objs["Suzanne"], objs["Cube"])
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    reflection = objs["Cube (reflected in Mirror)"]
    objs["Mirror"].stencil_passes.rig_collection.objects.unlink(reflection)
    bpy.context.scene.collection.objects.link(reflection)  # moved into another collection by hand
    assert said(capsys, bpy.ops.stencil_passes.repair_rigs) == (
        "Scene 'Scene': 0 created 0 kept; repaired: 'Cube (reflected in Mirror)' linked back into 'Mirror Mirror'")
    select(bpy, objs["Mirror"])
    assert said(capsys, bpy.ops.stencil_passes.remove_rig) == (
        "Removed 4 generated objects of 'Mirror'")


def test_refusals_word_for_word(room):
    bpy = room
    objs = bpy.data.objects
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.update()
    select(bpy, empty, objs["Suzanne"])
    with reported(match=r"Error: Mirror 'Empty' is an empty, not a surface: make the mirror the active object "
                        r"\(a flat mesh, or a filled curve or text\)\n$"):
        bpy.ops.stencil_passes.add_mirror()
    select(bpy, objs["Cube"], objs["Suzanne"])
    with reported(match=r"Error: Mirror 'Cube' is not planar: 353\.6 mm off its best-fit plane \(tolerance "
                        r"1\.0 mm\): use a flat mesh \(a plane\)\n$"):
        bpy.ops.stencil_passes.add_mirror()
