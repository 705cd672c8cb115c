"""The main job (``make demo``): build the book's StencilDemo in Blender from rigs
(``samples/stencil_demo.py``), render its 5 frames headless with the Stencil Passes
engine (GPU executor) at 1280x720 into ``out/`` as any Blender render is made (Blender's
animation loop writes the PNGs of Output Properties), bake each frame's masks as the
multilayer EXR of the §5 layers (Combined, Depth, Stencil = the mirror mask, Shadow =
the key light's shadow), check the GPU against the reference device on one frame, and
save the .blend."""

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
    try:
        scene = stencil_demo.build(bpy.context.scene, width, height)
        scene.render.engine = "STENCIL_PASSES"
        scene.render.filepath = os.path.join(out, "stencil_demo_####")
        scene.render.image_settings.file_format = "PNG"
        scene.render.image_settings.color_mode = "RGBA"
        blend = os.path.join(out, "stencil_demo.blend")
        bpy.ops.wm.save_as_mainfile(filepath=blend)
        print(f"wrote {blend}")
        start = time.perf_counter()
        bpy.ops.render.render(animation=True)  # F12's animation: Blender writes the PNGs
        print(f"rendered frames {stencil_demo.FRAMES} in {time.perf_counter() - start:.2f} s")
        if (width, height) == (1280, 720):  # the README's picture
            import shutil

            shutil.copyfile(os.path.join(out, "stencil_demo_0001.png"), os.path.join(ROOT, "docs", "stencil_demo.png"))
        for frame in stencil_demo.FRAMES:
            scene.frame_set(frame)
            start = time.perf_counter()
            result = bake.bake_frame(scene)
            seconds = time.perf_counter() - start
            exr = os.path.join(out, f"stencil_demo_{frame:04d}.exr")
            bake.write_exr(result, exr)
            print(f"frame {frame}: {len(result.passes)} passes in {seconds:.2f} s; mirror on "
                  f"{int((result.mirror_mask > 0).sum())} px, shadow on {int((result.shadow_mask > 0).sum())} px"
                  f" -> {exr}")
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
