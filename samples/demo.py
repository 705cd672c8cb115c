"""The main job (``make demo``): build the book's StencilDemo in Blender from rigs
(``samples/stencil_demo.py``), bake 5 frames of its animation headless with the GPU
executor at 1280x720 into ``out/`` (display-ready PNG and multilayer EXR with the §5
layers: Combined, Depth, Stencil = the mirror mask, Shadow = the key light's shadow),
check the GPU against the reference device on one frame, and save the .blend."""

from __future__ import annotations

import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="stencil_passes_demo_"))
sys.path.insert(0, os.path.join(ROOT, "samples"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
import stencil_demo  # noqa: E402


def main() -> int:
    out = os.path.join(ROOT, "out")
    os.makedirs(out, exist_ok=True)
    width, height = (int(v) for v in os.environ.get("DEMO_SIZE", "1280x720").split("x"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    stencil_demo.ensure_extension()
    import importlib

    bake = importlib.import_module("stencil_passes.addon.bake")
    image_io = importlib.import_module("stencil_passes.addon.core.image_io")
    try:
        scene = stencil_demo.build(bpy.context.scene, width, height)
        blend = os.path.join(out, "stencil_demo.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        print(f"wrote {blend}")
        for frame in stencil_demo.FRAMES:
            scene.frame_set(frame)
            start = time.perf_counter()
            result = bake.bake_frame(scene)
            seconds = time.perf_counter() - start
            png = os.path.join(out, f"stencil_demo_{frame:04d}.png")
            exr = os.path.join(out, f"stencil_demo_{frame:04d}.exr")
            image_io.write_png(png, result.color)
            bake.write_exr(result, exr)
            print(f"frame {frame}: {len(result.passes)} passes in {seconds:.2f} s; mirror on "
                  f"{int((result.mirror_mask > 0).sum())} px, shadow on {int((result.shadow_mask > 0).sum())} px"
                  f" -> {png}, {exr}")
        check = stencil_demo.FRAMES[2]  # the skull partly behind the mirror plane
        scene.frame_set(check)
        gpu = bake.bake_frame(scene)
        start = time.perf_counter()
        ref = bake.bake_frame(scene, executor="REFERENCE")
        print(f"reference device, frame {check}: {time.perf_counter() - start:.2f} s")
        stencil_match = float(np.mean(gpu.mirror_mask == ref.mirror_mask))
        shadow_match = float(np.mean(gpu.shadow_mask == ref.shadow_mask))
        color_match = float(np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255))
        print(f"GPU vs reference: mirror mask equal on {stencil_match:.4%}, shadow mask on {shadow_match:.4%}, "
              f"colour within 1/255 on {color_match:.4%} of {width * height} pixels")
        return 0 if min(stencil_match, shadow_match) >= 0.999 and color_match >= 0.995 else 1
    finally:
        sys.modules["stencil_passes"].unregister()


if __name__ == "__main__":
    sys.exit(main())
