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
    assert areas[5] == 0  # behind the wall line: the shadow falls past the floor's edge
    assert 0 < areas[7] < areas[1]  # partly off the floor: confined
    scene.frame_set(5)
    gpu, ref = bake.bake_frame(scene), bake.bake_frame(scene, executor="REFERENCE")
    assert np.array_equal(gpu.mirror_mask, ref.mirror_mask)
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) > 0.995
