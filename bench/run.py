"""Benchmarks (``make bench``). Machines here are noisy, so each number is printed as a
ratio against a baseline measured in the same process, next to the raw seconds.

1. Reference device, the sample scene's full mirror + shadow sequence at 640x360:
   seconds, fragments per second, and the ratio to one opaque pass of the same scene.
2. GPU executor, the same sequence for a ~100k-triangle scene at 1920x1080, against a
   Workbench render (anti-aliasing off) of the same scene at the same size: the issue's
   target is a ratio of at most 0.5.
"""

from __future__ import annotations

import os
import statistics
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "samples"))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="stencil_passes_bench_"))


REPEAT = 7


def best_of(fn, repeat=3):
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def bench_reference() -> None:
    from addon.core.passes import run_passes, stencil_passes
    from addon.core.primitives import classic_scene
    from addon.core.raster import ReferenceDevice

    w, h = 640, 360
    scene, geo, mirrors, casters, receivers = classic_scene(w, h)
    seq = stencil_passes(scene, geo, mirrors, casters, receivers)
    fragments = []

    def full():
        dev = ReferenceDevice(w, h)
        run_passes(dev, scene, seq)
        fragments.append(dev.fragments)

    def opaque():
        run_passes(ReferenceDevice(w, h), scene, seq[:2])

    base, _ = best_of(opaque)
    t, med = best_of(full)
    tris = sum(m.triangles.shape[0] for m in scene.meshes.values())
    print(f"reference device, {len(seq)} passes, {tris} triangles, {w}x{h}: {t:.3f} s (median {med:.3f} s), "
          f"{fragments[-1] / t / 1e6:.2f} M fragments/s, {t / base:.2f}x one opaque pass ({base:.3f} s)")


def bench_gpu() -> None:
    import bpy
    import classic_scene

    from addon import handlers, properties, render

    w, h = 1920, 1080
    bpy.ops.wm.read_factory_settings(use_empty=True)
    properties.register()
    handlers.register()  # the change tracker: unchanged meshes are not read again
    try:
        scene = classic_scene.build(bpy.context.scene, w, h)
        # A dense sphere: 256 x 196 segments, ~100k triangles in the whole scene.
        sphere = scene.objects["Sphere"]
        bpy.ops.mesh.primitive_uv_sphere_add(segments=256, ring_count=196, radius=0.5, location=(0.3, 0.0, 1.1))
        dense = bpy.context.active_object
        dense.data.materials.append(sphere.data.materials[0])
        bpy.ops.object.shade_smooth()
        old = sphere.data
        sphere.data = dense.data
        bpy.data.objects.remove(dense)
        bpy.data.meshes.remove(old)
        bpy.context.view_layer.update()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        tris = sum(len(o.evaluated_get(depsgraph).data.loop_triangles) for o in scene.objects if o.type == "MESH")
        render.render_frame(scene, executor="GPU")  # warm-up: shaders, GPU start
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.display.render_aa = "OFF"
        scene.render.filepath = os.path.join(tempfile.gettempdir(), "stencil_passes_bench_wb.png")
        # Interleaved, so that a slow spell of this shared machine hits both alike.
        wb_times, gpu_times, result = [], [], []
        for _ in range(REPEAT):
            start = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            wb_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            result.append(render.render_frame(scene, executor="GPU"))
            gpu_times.append(time.perf_counter() - start)
        wb, wb_med = min(wb_times), statistics.median(wb_times)
        gp, gp_med = min(gpu_times), statistics.median(gpu_times)
        from addon import runtime

        counts = next(iter(runtime._DEVICES.values())).path_counts
        print(f"GPU executor, {len(result[-1].passes)} passes, {tris} triangles, {w}x{h}: {gp:.3f} s "
              f"(median {gp_med:.3f} s); Workbench AA off: {wb:.3f} s (median {wb_med:.3f} s); "
              f"ratio {gp / wb:.2f} (of medians {gp_med / wb_med:.2f}; target <= 0.5); draw paths {counts}")
    finally:
        handlers.unregister()
        properties.unregister()


if __name__ == "__main__":
    bench_reference()
    bench_gpu()
