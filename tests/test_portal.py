"""Reflections seen only through their mirror in Blender's own renders (#21 point 8).

A free-standing mirror over a floor that ends at it: without the portal, EEVEE and
Cycles F12 show the rig's reflected floor and ball as ghosts beyond the mirror's edges.
With it, outside the mirror's pixels the render equals the same render without the rig
objects, and inside them it shows the reflection; the clip follows the camera and the
mirror when they move, and the viewport still evaluates the whole reflection. Pixel
centres (1 sample, a tiny filter); the mirror's pixels from the bake's mirror mask."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import emissive, ext, use_engine
from test_mirror_rigs import plane_object, select
from test_shadow_rigs import render_linear


@pytest.fixture
def stage(fresh, gpu_ready):
    """A 2 m mirror standing on a floor that stops at it, a ball in front, a camera
    looking at the mirror from the side; a black world; the mirror itself invisible to
    the camera (Blender's renders then show exactly what lies behind it)."""
    bpy = fresh
    floor = plane_object(bpy, "Floor", 1.0)
    floor.scale = (6.0, 3.0, 1.0)
    floor.location = (0.0, -1.5, 0.0)  # y in [-3, 0]: it ends at the mirror
    floor.data.materials.append(emissive(bpy, "Floor glow", (0.2, 0.6, 0.3)))
    mirror = plane_object(bpy, "Mirror", 2.0, (0.0, 0.0, 1.0), (math.radians(90), 0, 0))
    mirror.visible_camera = False
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.4, location=(0.6, -1.2, 0.6))
    ball = bpy.context.view_layer.objects.active
    ball.name = "Ball"
    ball.data.materials.append(emissive(bpy, "Ball glow", (0.9, 0.2, 0.1)))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (2.5, -6.0, 2.2), (math.radians(78), 0, math.radians(22))
    scene = bpy.context.scene
    scene.camera = cam
    scene.world = bpy.data.worlds.new("Black")
    scene.world.color = (0.0, 0.0, 0.0)
    scene.render.resolution_x, scene.render.resolution_y = 240, 135
    scene.render.resolution_percentage = 100
    bpy.context.view_layer.update()
    select(bpy, mirror, floor, ball)
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    return bpy


def generated(bpy):
    return [o for o in bpy.data.objects if o.stencil_passes.rig_kind != "NONE"]


def portals(bpy, on):
    for obj in generated(bpy):
        mod = obj.modifiers.get("Stencil Portal")
        if mod is not None:
            mod.show_render = on


def renders(bpy, tmp_path, engine, tag=""):
    """(with the rig, with the rig but its portals off, without its objects, the
    mirror's pixels, a 1-pixel band at its edge)."""
    scene = bpy.context.scene
    mask = ext("addon.bake").bake_frame(scene).mirror_mask > 0
    use_engine(scene, engine)
    with_rig = render_linear(bpy, scene, tmp_path / f"rig{tag}.exr")
    portals(bpy, False)
    try:
        unclipped = render_linear(bpy, scene, tmp_path / f"unclipped{tag}.exr")
    finally:
        portals(bpy, True)
    for obj in generated(bpy):
        obj.hide_render = True
    try:
        without = render_linear(bpy, scene, tmp_path / f"bare{tag}.exr")
    finally:
        for obj in generated(bpy):
            obj.hide_render = False
    near = mask.copy()
    for axis in (0, 1):
        for step in (-1, 1):
            near |= np.roll(mask, step, axis)
    inner = mask.copy()
    for axis in (0, 1):
        for step in (-1, 1):
            inner &= np.roll(mask, step, axis)
    return with_rig, unclipped, without, mask, near & ~inner


def check(with_rig, unclipped, without, mask, edge, label):
    """Outside the mirror: as without the rig's objects. Inside: as without the portal
    (the whole reflection), which differs from the bare render there (the reflection
    shows) and outside (the ghosts the portal removes: the check can fail)."""
    assert mask.sum() > 1500, label
    outside, inside = ~mask & ~edge, mask & ~edge
    ghost = outside & (np.abs(with_rig - without) > 1e-3)
    assert ghost.sum() == 0, (label, int(ghost.sum()))
    lost = inside & (np.abs(with_rig - unclipped) > 1e-3)
    assert lost.sum() == 0, (label, int(lost.sum()))
    assert (inside & (np.abs(with_rig - without) > 1e-3)).sum() > 800, label
    assert (outside & (np.abs(unclipped - without) > 1e-3)).sum() > 300, label


@pytest.mark.parametrize("engine", ["CYCLES", "EEVEE"])
def test_reflections_show_only_through_the_mirror(stage, tmp_path, engine):
    bpy = stage
    check(*renders(bpy, tmp_path, engine), engine)
    # The viewport evaluates the whole reflection (the portal is a render-only modifier).
    reflection = next(o for o in generated(bpy) if o.name.startswith("Floor (reflected"))
    depsgraph = bpy.context.evaluated_depsgraph_get()
    assert len(reflection.evaluated_get(depsgraph).data.polygons) == 1


def test_the_portal_follows_the_camera_and_the_mirror(stage, tmp_path):
    bpy = stage
    scene = bpy.context.scene
    objs = bpy.data.objects
    for frame, cam_x, turn, mirror_x in ((1, 2.5, 22, 0.0), (10, -2.0, -16, 0.8)):
        objs["Camera"].location.x = cam_x
        objs["Camera"].rotation_euler.z = math.radians(turn)
        objs["Camera"].keyframe_insert("location", frame=frame)
        objs["Camera"].keyframe_insert("rotation_euler", frame=frame)
        objs["Mirror"].location.x = mirror_x
        objs["Mirror"].keyframe_insert("location", frame=frame)
    for frame in (1, 10):
        scene.frame_set(frame)
        check(*renders(bpy, tmp_path, "CYCLES", str(frame)), f"frame {frame}")



def test_a_render_of_a_moving_camera_reads_each_frames_cut(stage):
    """The engine's own render reads the cut reflections: after the camera moved, a frame
    rendered with the earlier frame's readings cached equals one read afresh."""
    bpy = stage
    scene = bpy.context.scene
    objs = bpy.data.objects
    bake, runtime = ext("addon.bake"), ext("addon.runtime")
    for frame, x, turn in ((1, 2.5, 22), (10, -2.0, -16)):
        objs["Camera"].location.x = x
        objs["Camera"].rotation_euler.z = math.radians(turn)
        objs["Camera"].keyframe_insert("location", frame=frame)
        objs["Camera"].keyframe_insert("rotation_euler", frame=frame)
    scene.frame_set(1)
    bake.bake_frame(scene)
    scene.frame_set(10)
    warm = bake.bake_frame(scene)
    runtime.free_meshes()
    cold = bake.bake_frame(scene)
    assert (warm.mirror_mask > 0).sum() > 1500
    assert np.array_equal(warm.mirror_mask, cold.mirror_mask)
    assert np.abs(warm.color - cold.color).max() < 1e-6
