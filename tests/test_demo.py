"""The book's StencilDemo built from rigs (samples/stencil_demo.py): its outputs checked
with numbers, frame by frame, on both devices."""

from __future__ import annotations

import os
import sys

import numpy as np
from conftest import ROOT, ext

sys.path.insert(0, os.path.join(ROOT, "samples"))


def test_the_stencil_demo_frames(fresh, gpu_ready):
    import stencil_demo

    bpy = fresh
    scene = stencil_demo.build(bpy.context.scene, 320, 180)
    objs = bpy.data.objects
    kinds = sorted((o.stencil_passes.rig_kind, o.stencil_passes.rig_source.name) for o in objs
                   if o.stencil_passes.rig_kind in ("REFLECTION", "SHADOW"))
    assert kinds == [("REFLECTION", "Floor"), ("REFLECTION", "Skull"), ("SHADOW", "Skull")]
    bake = ext("addon.bake")
    areas = {}
    for frame in stencil_demo.FRAMES:
        scene.frame_set(frame)
        result = bake.bake_frame(scene, per_pass=True)
        assert result.warnings == [], result.warnings  # every material read (a rig's own not at all)
        mirror = result.mirror_mask == 1
        floor = next(s for i, p, c, d, s in result.per_pass if p.kind == "shadow_mark" and p.level == 0) & 0x40 != 0
        direct = (result.shadow_mask > 0) & ~mirror
        assert mirror.sum() > 2000, frame
        assert not (direct & ~floor).any(), frame  # the shadow never leaves the floor
        # The reflected skull only inside the mirror: its reflect pass wrote there alone.
        before = next(c for i, p, c, d, s in result.per_pass if p.kind == "reset")
        after = next(c for i, p, c, d, s in result.per_pass if p.kind == "reflect")
        changed = np.abs(after - before).max(axis=2) > 1e-6
        assert changed.sum() > 0 and not (changed & ~mirror).any(), frame
        areas[frame] = int(direct.sum())
    assert areas[1] > 50
    assert areas[5] == 0  # behind the wall line: the shadow falls past the floor's far edge
    assert 0 < areas[7] < areas[1]  # partly off the floor: confined
    scene.frame_set(5)
    gpu, ref = bake.bake_frame(scene), bake.bake_frame(scene, executor="REFERENCE")
    assert np.array_equal(gpu.mirror_mask, ref.mirror_mask)
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995


def test_each_teaching_mode_shows_its_artifact(fresh, gpu_ready):
    """Each improvement switched off changes exactly the pixels its artifact predicts."""
    import stencil_demo

    bpy = fresh
    scene = stencil_demo.build(bpy.context.scene, 320, 180)
    settings = scene.stencil_passes
    bake = ext("addon.bake")

    def bake_with(frame, **switches):
        for name, value in switches.items():
            setattr(settings, name, value)
        scene.frame_set(frame)
        try:
            return bake.bake_frame(scene, per_pass=True, executor="REFERENCE")
        finally:
            for name, value in switches.items():
                setattr(settings, name, not value)

    def changed(a, b):
        return np.abs(a.color - b.color).max(axis=2) > 1e-4

    base = {frame: bake_with(frame) for frame in (1, 5, 7)}
    mirror = {f: r.mirror_mask > 0 for f, r in base.items()}
    floor = {f: (next(s for i, p, c, d, s in r.per_pass if p.kind == "shadow_mark" and p.level == 0) & 0x40) != 0
             for f, r in base.items()}
    shadow = {f: r.shadow_mask > 0 for f, r in base.items()}
    # No stencil: the reflected skull spills past the mirror.
    spill = changed(bake_with(1, use_stencil=False), base[1])
    assert (spill & ~mirror[1]).sum() > 20
    # No winding flip: the reflection is inside out, inside the mirror only.
    inside_out = changed(bake_with(1, flip_winding=False), base[1])
    assert inside_out.sum() > 20 and not (inside_out & ~mirror[1]).any()
    # No confinement: the shadow hangs past the floor's edge (frame 7).
    loose = changed(bake_with(7, confine_to_receiver=False), base[7])
    assert (loose & ~floor[7] & ~mirror[7]).sum() > 5
    # No double-blend prevention: overlaps darken again, on shadow pixels only.
    double = bake_with(1, prevent_double_blend=False)
    darker = changed(double, base[1])
    assert darker.sum() > 5 and not (darker & ~shadow[1]).any()
    assert np.all(double.color[darker][:, 0] < base[1].color[darker][:, 0])
    # No lift: the shadow lies in the floor's plane and loses the depth test (LESS).
    flat = changed(bake_with(1, shadow_lift=False), base[1])
    assert flat.sum() > 20 and not (flat & ~shadow[1]).any()
    # Two-sided mirrors: the demo's camera sees the mirror's front: nothing changes.
    assert not changed(bake_with(1, two_sided_mirrors=True), base[1]).any()
    # The book's own sequence: the same mirror pixels marked.
    book = bake_with(1, book_sequence=True)
    assert np.array_equal(book.mirror_mask > 0, mirror[1])
    # No clip plane: a skull behind the wall (behind the mirror plane) shows in the
    # mirror, and only there; clipped, it does not show at all.
    skull = bpy.data.objects["Skull"]
    skull.animation_data_clear()
    skull.location = (1.0, 1.5, 1.5)
    bpy.context.view_layer.update()
    hidden = bake_with(1)
    unclipped = changed(bake_with(1, clip_at_mirror=False), hidden)
    assert unclipped.sum() > 5 and not (unclipped & ~mirror[1]).any()


def _window(values, size, reduce):
    """``reduce`` (np.max / np.min) over a size × size window around each pixel."""
    pad = size // 2
    padded = np.pad(values, pad, mode="edge")
    return reduce(np.lib.stride_tricks.sliding_window_view(padded, (size, size)), axis=(2, 3))


def test_the_demo_floor_checkers_and_wall_bricks_as_cycles(fresh, gpu_ready, tmp_path):
    """#19 point 6: the demo's Checker floor and Brick wall (procedural nodes) render with
    their tiles where Cycles puts them: on the floor, light and dark squares (each pixel
    against its neighbourhood's light and dark); on the wall, mortar and bricks (mortar
    is grey, bricks are red: the saturation, whatever the light). Every pixel classified
    otherwise than in Cycles lies within 1 px of a Cycles tile boundary (but 1 in 2000)."""
    import stencil_demo

    bpy = fresh
    scene = stencil_demo.build(bpy.context.scene, 320, 180)
    scene.frame_set(5)  # the skull's shadow falls past the floor
    objs = bpy.data.objects
    objs["Floor"].pass_index = 1
    for name in ("Wall Left", "Wall Right", "Wall Top"):
        objs[name].pass_index = 2
    bpy.context.view_layer.use_pass_object_index = True
    scene.view_settings.view_transform = "Standard"
    from test_bake import multilayer

    multilayer(scene)
    scene.render.engine = "CYCLES"
    # Samples all at pixel centres: 32 of them average out which of the three suns each
    # one picks (one sample per pixel speckles the floor).
    scene.cycles.samples = 32
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    scene.cycles.max_bounces = 0  # direct light: no noise from bounces
    exr = ext("addon.exr")

    def render(name):
        scene.render.filepath = str(tmp_path / name)
        bpy.ops.render.render(write_still=True)
        channels = exr.read_channels(str(tmp_path / name))
        rgb = np.stack([next(v for k, v in channels.items() if k.endswith(f"Combined.{c}")) for c in "RGB"], axis=-1)
        index = next((v for k, v in channels.items() if "IndexOB" in k or "Object Index" in k), None)
        return rgb, index

    theirs, index = render("cycles.exr")
    scene.render.engine = "STENCIL_PASSES"
    ours, _ = render("ours.exr")
    assert index is not None, sorted(exr.read_channels(str(tmp_path / "cycles.exr")))
    # Pixels well inside the floor or the wall (no neighbour of another object).
    floor = _window(index, 3, np.min) == 1
    floor &= _window(index, 3, np.max) == 1
    floor[:120] = False  # the near floor, where a square spans 5 px or more (farther they alias)
    wall = (_window(index, 3, np.min) == 2) & (_window(index, 3, np.max) == 2)
    assert floor.sum() > 5000 and wall.sum() > 3000

    def squares(rgb):
        lum = rgb.sum(axis=2)
        lo, hi = _window(lum, 41, np.min), _window(lum, 41, np.max)
        return lum > np.sqrt(np.maximum(lo, 1e-6) * np.maximum(hi, 1e-6))

    def mortar(rgb):
        top, bottom = rgb.max(axis=2), rgb.min(axis=2)
        return (top - bottom) < 0.35 * np.maximum(top, 1e-6)

    for classify, where, what in ((squares, floor, "floor squares"), (mortar, wall, "wall mortar")):
        c_theirs, c_ours = classify(theirs), classify(ours)
        boundary = np.zeros_like(c_theirs)
        for axis in (0, 1):
            for shift in (-1, 1):
                boundary |= np.roll(c_theirs, shift, axis) != c_theirs
        differ = (c_theirs != c_ours) & where
        assert c_theirs[where].mean() > 0.1 and (~c_theirs[where]).mean() > 0.1, what  # both kinds show
        # (At most 1 in 2000 elsewhere: the highlights differ, and a white highlight on a
        # smooth mortar edge moves where its saturation crosses the threshold.)
        stray = int((differ & ~boundary).sum())
        assert stray <= where.sum() / 2000, f"{what}: {stray} pixels off a boundary"
