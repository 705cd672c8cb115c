"""The main job (``make demo``): build the classic scene headless, render it through the
mirror and shadow passes with the GPU executor at 1280x720, write ``out/classic.png`` and
the multilayer ``out/classic.exr``, and check the GPU against the reference device."""

from __future__ import annotations

import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="stencil_passes_demo_"))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "samples"))

import bpy  # noqa: E402
import classic_scene  # noqa: E402
import numpy as np  # noqa: E402

from addon import properties, render  # noqa: E402


def main() -> int:
    out = os.path.join(ROOT, "out")
    width, height = (int(v) for v in os.environ.get("DEMO_SIZE", "1280x720").split("x"))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    properties.register()
    try:
        scene = classic_scene.build(bpy.context.scene, width, height)
        bpy.context.view_layer.update()
        gpu_result = render.render_frame(scene, executor="GPU")
        png, exr = os.path.join(out, "classic.png"), os.path.join(out, "classic.exr")
        render.write_outputs(gpu_result, png=png, exr=exr)
        first = gpu_result.seconds
        again = render.render_frame(scene, executor="GPU").seconds  # shaders compiled, meshes on the GPU
        print(f"GPU executor: {len(gpu_result.passes)} passes at {width}x{height} in {again:.3f} s"
              f" ({first:.2f} s for the first frame: GPU start, shader compiles, uploads)")
        ref = render.render_frame(scene, executor="REFERENCE")
        print(f"Reference device: {ref.seconds:.2f} s")
        stencil_match = float(np.mean(gpu_result.stencil == ref.stencil))
        color_match = float(np.mean(np.abs(gpu_result.color - ref.color).max(axis=2) <= 1 / 255))
        print(f"GPU vs reference: stencil equal on {stencil_match:.4%}, colour within 1/255 on {color_match:.4%}"
              f" of {width * height} pixels")
        print(f"wrote {png}\nwrote {exr}")
        return 0 if stencil_match >= 0.999 and color_match >= 0.995 else 1
    finally:
        properties.unregister()


if __name__ == "__main__":
    sys.exit(main())
