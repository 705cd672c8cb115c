"""Benchmarks (``make bench``). Machines here are noisy, so each number is printed as a
ratio against a baseline measured in the same process, next to the raw seconds.

1. Reference device, the sample scene's full mirror + shadow sequence at 640x360:
   seconds, fragments per second, and the ratio to one opaque pass of the same scene.
2. GPU executor, the same sequence for a ~100k-triangle scene at 1920x1080, against a
   Workbench render (anti-aliasing off) of the same scene at the same size: the issue's
   target is a ratio of at most 0.5.
3. MSAA: the GPU executor at 8 samples against Workbench with 8 anti-aliasing samples,
   and against itself at one sample.
4. The shadow rig's update after a light move against a numpy round trip.
5. The viewport composite (the draw handler's work) after a change, repeated and
   orbiting, against draw_view3d of the same views.
6. F12 through the engine with mirror and shadow rigs against Workbench's F12.
7. The GPU self-test's time (budget 15 s).
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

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


def _dense_classic_scene(bpy, w: int, h: int):  # type: ignore[no-untyped-def]
    """The sample scene with a dense sphere: ~100k triangles in the whole scene."""
    import classic_scene

    scene = classic_scene.build(bpy.context.scene, w, h)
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
    return scene, tris


def bench_gpu() -> None:
    import bpy

    load_extension()
    render = importlib.import_module("stencil_passes.addon.render")
    runtime = importlib.import_module("stencil_passes.addon.runtime")
    w, h = 1920, 1080
    with blank_blender():  # the engine, and the change tracker: unchanged meshes are not read again
        scene, tris = _dense_classic_scene(bpy, w, h)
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
        counts = next(iter(runtime._DEVICES.values())).path_counts
        print(f"GPU executor, {len(result[-1].passes)} passes, {tris} triangles, {w}x{h}: {gp:.3f} s "
              f"(median {gp_med:.3f} s); Workbench AA off: {wb:.3f} s (median {wb_med:.3f} s); "
              f"ratio {gp / wb:.2f} (of medians {gp_med / wb_med:.2f}; target <= 0.5); draw paths {counts}")


def bench_msaa() -> None:
    """The GPU executor with 8× MSAA against Workbench with 8 anti-aliasing samples, and
    against itself at one sample, same scene and size, interleaved."""
    import bpy

    load_extension()
    render = importlib.import_module("stencil_passes.addon.render")
    w, h = 1920, 1080
    with blank_blender():
        scene, tris = _dense_classic_scene(bpy, w, h)
        for count in (1, 8):
            render.render_frame(scene, executor="GPU", sample_count=count)  # warm-up
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.display.render_aa = "8"
        scene.render.filepath = os.path.join(tempfile.gettempdir(), "stencil_passes_bench_wb8.png")
        times: dict[str, list[float]] = {"wb8": [], "1": [], "8": []}
        for _ in range(REPEAT):
            start = time.perf_counter()
            bpy.ops.render.render(write_still=False)
            times["wb8"].append(time.perf_counter() - start)
            for count in (1, 8):
                start = time.perf_counter()
                render.render_frame(scene, executor="GPU", sample_count=count)
                times[str(count)].append(time.perf_counter() - start)
        best = {k: min(v) for k, v in times.items()}
        med = {k: statistics.median(v) for k, v in times.items()}
        print(f"GPU executor 8x MSAA, {tris} triangles, {w}x{h}: {best['8']:.3f} s (median {med['8']:.3f} s); "
              f"Workbench 8 AA samples {best['wb8']:.3f} s (median {med['wb8']:.3f} s): ratio "
              f"{best['8'] / best['wb8']:.2f} (of medians {med['8'] / med['wb8']:.2f}); "
              f"vs one sample {best['8'] / best['1']:.2f}x ({best['1']:.3f} s)")


def load_extension():  # type: ignore[no-untyped-def]
    """The repository as the package ``stencil_passes`` (what Blender installs), so that
    its operators and relative imports work without installing the zip."""
    if "stencil_passes" in sys.modules:
        return sys.modules["stencil_passes"]
    spec = importlib.util.spec_from_file_location("stencil_passes", os.path.join(ROOT, "__init__.py"),
                                                  submodule_search_locations=[ROOT])
    module = importlib.util.module_from_spec(spec)
    sys.modules["stencil_passes"] = module
    spec.loader.exec_module(module)
    return module


@contextlib.contextmanager
def blank_blender():  # type: ignore[no-untyped-def]
    """Blender's factory settings without objects, the extension registered while inside."""
    import bpy

    extension = load_extension()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    extension.register()
    try:
        yield extension
    finally:
        extension.unregister()


def dense_sphere(bpy, name: str, rings: int, segments: int, radius: float, location) -> object:
    """A closed UV sphere (one vertex per pole, like Blender's): rings bands of segments
    faces, about 2·rings·segments triangles, built through the fast attribute API
    (primitive_uv_sphere_add takes minutes at 1M vertices)."""
    import numpy as np

    theta = np.linspace(0.0, np.pi, rings + 1)[1:-1]  # the rings between the poles
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring_co = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], axis=-1).reshape(-1, 3)
    co = np.concatenate([ring_co, [[0, 0, 1], [0, 0, -1]]]) * radius
    top, bottom = ring_co.shape[0], ring_co.shape[0] + 1
    j = np.arange(segments)
    jn = (j + 1) % segments
    i = np.arange(rings - 2)[:, None] * segments
    quads = np.stack([i + j, i + segments + j, i + segments + jn, i + jn], axis=-1).reshape(-1, 4)
    last = (rings - 2) * segments
    caps_top = np.stack([np.full(segments, top), j, jn], axis=-1)
    caps_bottom = np.stack([np.full(segments, bottom), last + jn, last + j], axis=-1)
    loops = np.concatenate([quads.ravel(), caps_top.ravel(), caps_bottom.ravel()]).astype(np.int32)
    sizes = np.concatenate([np.full(quads.shape[0], 4), np.full(2 * segments, 3)]).astype(np.int32)
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(co.shape[0])
    mesh.vertices.foreach_set("co", co.astype(np.float32).ravel())
    mesh.loops.add(loops.size)
    mesh.loops.foreach_set("vertex_index", loops)
    mesh.polygons.add(sizes.size)
    mesh.polygons.foreach_set("loop_start", (np.cumsum(sizes) - sizes).astype(np.int32))
    mesh.polygons.foreach_set("loop_total", sizes)
    mesh.update(calc_edges=True)
    mesh.validate()
    mesh.shade_smooth()
    obj = bpy.data.objects.new(name, mesh)
    obj.location = location
    bpy.context.scene.collection.objects.link(obj)
    return obj


def rig_scene(bpy, classic_scene, w: int, h: int, rings: int, segments: int,  # type: ignore[no-untyped-def]
              shadow_rig: bool):
    """The classic scene with a dense closed sphere, a mirror rig (Add Mirror: sphere,
    pedestal, floor) and either the floor's receiver role or a shadow rig (Add Planar
    Shadow: sphere and pedestal, the sun). Returns (scene, sphere)."""
    scene = classic_scene.build(bpy.context.scene, w, h)
    old = scene.objects["Sphere"]
    material = old.data.materials[0]
    bpy.data.objects.remove(old)
    sphere = dense_sphere(bpy, "Sphere", rings, segments, 0.5, (0.3, 0.0, 1.1))
    sphere.data.materials.append(material)
    scene.objects["Mirror"].stencil_passes.role = "NONE"

    def operator(active: str, others: tuple[str, ...], op) -> None:  # type: ignore[no-untyped-def]
        for obj in bpy.context.view_layer.objects:
            obj.select_set(obj.name in (active, *others))
        bpy.context.view_layer.objects.active = scene.objects[active]
        op()

    operator("Mirror", ("Sphere", "Pedestal", "Floor"), bpy.ops.stencil_passes.add_mirror)
    if shadow_rig:
        scene.objects["Floor"].stencil_passes.role = "NONE"
        operator("Floor", ("Sphere", "Pedestal", "Sun"), bpy.ops.stencil_passes.add_planar_shadow)
    bpy.context.view_layer.update()
    return scene, sphere


def interleaved_f12(bpy, scene, warmed=None):  # type: ignore[no-untyped-def]
    """F12 times of Workbench (AA off) and of the Stencil Passes engine, interleaved
    REPEAT times after a warm-up of each (``warmed()`` is called after it)."""
    scene.display.render_aa = "OFF"
    for engine in ("BLENDER_WORKBENCH", "STENCIL_PASSES"):
        scene.render.engine = engine
        bpy.ops.render.render(write_still=False)  # warm-up (and the shaders' compile)
    if warmed is not None:
        warmed()
    wb_times, sp_times = [], []
    for _ in range(REPEAT):
        scene.render.engine = "BLENDER_WORKBENCH"
        start = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        wb_times.append(time.perf_counter() - start)
        scene.render.engine = "STENCIL_PASSES"
        start = time.perf_counter()
        bpy.ops.render.render(write_still=False)
        sp_times.append(time.perf_counter() - start)
    return wb_times, sp_times


def bench_rig(target_triangles: int) -> None:
    """The mirror + shadow *rigs* (made with the operators: the mirror reflects the
    sphere, floor and pedestal through generated reflections; the floor receives the
    sun's shadow through a shadow rig), rendered with F12 through the Stencil Passes
    engine at 1920x1080 against Workbench's F12 (AA off) of the same scene, interleaved
    in one process. Also: a frame change in the static scene must re-read and
    re-upload no mesh (the bake, on the same pipeline)."""
    import bpy
    import classic_scene

    load_extension()
    bake = importlib.import_module("stencil_passes.addon.bake")
    runtime = importlib.import_module("stencil_passes.addon.runtime")

    w, h = 1920, 1080
    with blank_blender():
        rings = max(8, int((target_triangles / 2) ** 0.5 / 1.4))
        scene, _ = rig_scene(bpy, classic_scene, w, h, rings, max(8, int(target_triangles / (2 * rings))),
                             shadow_rig=True)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        tris = sum(len(o.evaluated_get(depsgraph).data.loop_triangles) for o in scene.objects
                   if o.type == "MESH" and o.stencil_passes.rig_kind == "NONE")
        start = time.perf_counter()
        first = bake.bake_frame(scene)
        first_time = time.perf_counter() - start
        bake.bake_frame(scene)
        misses = runtime.mesh_cache_misses
        device = next(iter(runtime._DEVICES.values()))
        uploads = device.mesh_uploads
        scene.frame_set(scene.frame_current + 1)
        start = time.perf_counter()
        bake.bake_frame(scene)
        frame_change = time.perf_counter() - start
        reread = runtime.mesh_cache_misses - misses, device.mesh_uploads - uploads
        wb_times, gpu_times = interleaved_f12(bpy, scene)
        wb, wb_med = min(wb_times), statistics.median(wb_times)
        gp, gp_med = min(gpu_times), statistics.median(gpu_times)
        print(f"rig F12 (Stencil Passes engine, GPU), {len(first.passes)} passes, {tris} source triangles (+ their reflections), "
              f"{w}x{h}: {gp:.3f} s (median {gp_med:.3f} s); Workbench AA off: {wb:.3f} s (median {wb_med:.3f} s); "
              f"ratio {gp / wb:.2f} (of medians {gp_med / wb_med:.2f}; target <= 0.5); first bake "
              f"{first_time:.2f} s; after a frame change {frame_change:.3f} s, re-read {reread[0]} meshes, "
              f"re-uploaded {reread[1]}")


def shading_report(bpy, scene, shaders, what: str) -> None:  # type: ignore[no-untyped-def]
    """Print ``interleaved_f12`` of ``scene`` against #19's target, and how many shaders
    the unchanged frames after the warm-up compiled (none, when graphs are kept)."""
    compiled: list[int] = []
    wb_times, sp_times = interleaved_f12(bpy, scene, lambda: compiled.append(shaders.compiled_count()))
    wb, sp = min(wb_times), min(sp_times)
    print(f"{what} F12 (Stencil Passes engine, GPU), 1920x1080: {sp:.3f} s (median "
          f"{statistics.median(sp_times):.3f} s); Workbench AA off: {wb:.3f} s (median "
          f"{statistics.median(wb_times):.3f} s); ratio {sp / wb:.2f} (of medians "
          f"{statistics.median(sp_times) / statistics.median(wb_times):.2f}; target <= 0.6); shaders compiled "
          f"over {REPEAT} unchanged frames: {shaders.compiled_count() - compiled[0]}")


def bench_textured_demo() -> None:
    """#19's speed target: the book's demo (Checker floor, Brick wall: procedural node
    graphs per pixel) F12 through the engine at 1920x1080 against Workbench F12 (AA off)
    of the same scene, interleaved in one process; and a redraw with nothing changed
    compiles no shader."""
    import bpy

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "samples"))
    import stencil_demo

    load_extension()
    shaders = importlib.import_module("stencil_passes.addon.gpu.shaders")
    with blank_blender():
        scene = stencil_demo.build(bpy.context.scene, 1920, 1080)
        shading_report(bpy, scene, shaders, "textured demo")


def bench_material_heavy() -> None:
    """#19's second speed target: a material-heavy scene (24 spheres, each its own node
    graph: image, checker, brick, noise, voronoi and wave textures through ramps, mixes
    and a normal map, on Principled BSDFs; a floor of bricks; three suns) F12 through the
    engine at 1920x1080 against Workbench F12 (AA off), interleaved in one process."""
    import bpy

    load_extension()
    shaders = importlib.import_module("stencil_passes.addon.gpu.shaders")
    with blank_blender():
        scene = bpy.context.scene
        scene.render.resolution_x, scene.render.resolution_y = 1920, 1080
        image = bpy.data.images.new("Tiles", 64, 64)
        image.pixels.foreach_set(
            __import__("numpy").random.default_rng(3).random(64 * 64 * 4).astype("float32"))
        kinds = ("ShaderNodeTexChecker", "ShaderNodeTexBrick", "ShaderNodeTexNoise", "ShaderNodeTexVoronoi",
                 "ShaderNodeTexWave", "ShaderNodeTexImage")
        for i in range(24):
            mat = bpy.data.materials.new(f"M{i}")
            if bpy.app.version < (5, 0, 0):
                mat.use_nodes = True
            nodes, links = mat.node_tree.nodes, mat.node_tree.links
            bsdf = nodes["Principled BSDF"]
            tex = nodes.new(kinds[i % len(kinds)])
            if tex.bl_idname == "ShaderNodeTexImage":
                tex.image = image
            coords = nodes.new("ShaderNodeTexCoord")
            links.new(coords.outputs["UV" if i % 2 else "Object"], tex.inputs["Vector"])
            ramp = nodes.new("ShaderNodeValToRGB")
            ramp.color_ramp.elements[0].color = (0.1 + 0.03 * i, 0.2, 0.5, 1.0)
            links.new(tex.outputs[1] if tex.bl_idname != "ShaderNodeTexImage" else tex.outputs[0], ramp.inputs[0])
            mix = nodes.new("ShaderNodeMix")
            mix.data_type, mix.blend_type = "RGBA", "MULTIPLY"
            links.new(ramp.outputs[0], mix.inputs[6])
            links.new(tex.outputs[0], mix.inputs[7])
            links.new(mix.outputs[2], bsdf.inputs["Base Color"])
            if i % 3 == 0:
                nmap = nodes.new("ShaderNodeNormalMap")
                links.new(tex.outputs[0], nmap.inputs["Color"])
                links.new(nmap.outputs[0], bsdf.inputs["Normal"])
            bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.8,
                                                 location=((i % 6) * 2.0 - 5.0, (i // 6) * 2.0 - 3.0, 0.8))
            bpy.context.active_object.data.materials.append(mat)
            bpy.ops.object.shade_smooth()
        bpy.ops.mesh.primitive_plane_add(size=20)
        floor = bpy.data.materials.new("Floor")
        if bpy.app.version < (5, 0, 0):
            floor.use_nodes = True
        brick = floor.node_tree.nodes.new("ShaderNodeTexBrick")
        floor.node_tree.links.new(brick.outputs[0], floor.node_tree.nodes["Principled BSDF"].inputs["Base Color"])
        bpy.context.active_object.data.materials.append(floor)
        for k, rotation in enumerate(((0.6, 0.2, 0.0), (0.9, -0.4, 1.0), (0.3, 0.5, 2.0))):
            sun = bpy.data.objects.new(f"Sun{k}", bpy.data.lights.new(f"Sun{k}", "SUN"))
            sun.data.energy = 2.0 - 0.5 * k
            sun.rotation_euler = rotation
            scene.collection.objects.link(sun)
        cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        cam.location, cam.rotation_euler = (0.0, -13.0, 9.0), (0.95, 0.0, 0.0)
        scene.collection.objects.link(cam)
        scene.camera = cam
        shading_report(bpy, scene, shaders, "material-heavy (25 node graphs)")


def bench_shadow_update() -> None:
    """A shadow rig's update after a light move, for a 1,000,000-vertex caster (the
    geometry-nodes projection, evaluated by the depsgraph), against a numpy round trip
    of the same vertices through the fast attribute API: read, 4×4 multiply, divide,
    write. Interleaved in one process; the target is a ratio of at most 1.0."""
    import bpy
    import numpy as np

    load_extension()
    matrices = importlib.import_module("stencil_passes.addon.core.matrices")
    with blank_blender():
        scene = bpy.context.scene
        floor_mesh = bpy.data.meshes.new("Floor")
        floor_mesh.from_pydata([(-9, -9, 0), (9, -9, 0), (9, 9, 0), (-9, 9, 0)], [], [(0, 1, 2, 3)])
        floor = bpy.data.objects.new("Floor", floor_mesh)
        scene.collection.objects.link(floor)
        caster = dense_sphere(bpy, "Caster", 500, 2000, 1.0, (0.0, 0.0, 2.0))
        vertices = len(caster.data.vertices)
        sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
        sun.rotation_euler = (0.3, 0.2, 0.0)
        scene.collection.objects.link(sun)
        for obj in scene.objects:
            obj.select_set(obj in (floor, caster, sun))
        bpy.context.view_layer.objects.active = floor
        bpy.ops.stencil_passes.add_planar_shadow()
        shadow = next(o for o in scene.objects if o.stencil_passes.rig_kind == "SHADOW")
        target = bpy.data.meshes.new("Round trip")  # the numpy baseline writes here
        target.vertices.add(vertices)
        plane = np.array([0.0, 0.0, 1.0, 0.0])

        def move_light() -> None:
            sun.rotation_euler.x += 0.001
            bpy.context.view_layer.update()
            evaluated = shadow.evaluated_get(bpy.context.evaluated_depsgraph_get())
            assert len(evaluated.data.vertices) == vertices

        def numpy_round_trip() -> None:
            sun.rotation_euler.x += 0.001
            m = np.array(sun.matrix_world)
            toward = m[:3, :3] @ np.array([0.0, 0.0, 1.0])
            s = matrices.shadow_matrix(plane, (*toward, 0.0))
            co = np.empty(vertices * 3, dtype=np.float32)
            caster.data.attributes["position"].data.foreach_get("vector", co)
            h = co.reshape(-1, 3) @ s[:3, :3].T.astype(np.float32) + s[:3, 3].astype(np.float32)
            w = co.reshape(-1, 3) @ s[3, :3].astype(np.float32) + np.float32(s[3, 3])
            out = (h / w[:, None]).astype(np.float32)
            target.attributes["position"].data.foreach_set("vector", out.ravel())
            target.update()

        move_light()
        numpy_round_trip()
        rig_times, numpy_times = [], []
        for _ in range(REPEAT):
            start = time.perf_counter()
            move_light()
            rig_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            numpy_round_trip()
            numpy_times.append(time.perf_counter() - start)
        rig, rig_med = min(rig_times), statistics.median(rig_times)
        base, base_med = min(numpy_times), statistics.median(numpy_times)
        print(f"shadow rig update after a light move, {vertices} vertices: {rig * 1000:.1f} ms (median "
              f"{rig_med * 1000:.1f} ms); numpy round trip: {base * 1000:.1f} ms (median {base_med * 1000:.1f} ms); "
              f"ratio {rig / base:.2f} (of medians {rig_med / base_med:.2f}; target <= 1.0)")


def bench_composite() -> None:
    """The viewport composite at 1920x1080 (~100k triangles, mirror + shadow rigs) of a
    3D view's own matrices, against GPUOffScreen.draw_view3d of the same view (viewport
    anti-aliasing off, overlays off), interleaved in one process: after a change (an
    object moved) the target is <= 0.5x, a repeated composite with no change <= 0.1x."""
    import bpy
    import classic_scene
    import gpu

    load_extension()
    viewport = importlib.import_module("stencil_passes.addon.viewport")
    context_mod = importlib.import_module("stencil_passes.addon.gpu.context")
    w, h = 1920, 1080
    with blank_blender():
        bpy.context.preferences.system.viewport_aa = "OFF"
        scene, sphere = rig_scene(bpy, classic_scene, w, h, 157, 314, shadow_rig=True)
        context_mod.ensure_gpu()
        window = bpy.context.window_manager.windows[0]
        area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
        region = next(r for r in area.regions if r.type == "WINDOW")
        space = area.spaces.active
        space.overlay.show_overlays = False
        cam = scene.camera
        view = cam.matrix_world.inverted()
        depsgraph = bpy.context.evaluated_depsgraph_get()
        proj = cam.calc_matrix_camera(depsgraph, x=w, y=h)
        tris = sum(len(o.evaluated_get(depsgraph).data.loop_triangles) for o in scene.objects
                   if o.type == "MESH" and o.stencil_passes.rig_kind == "NONE")
        offscreen = gpu.types.GPUOffScreen(w, h)

        def blender_view() -> None:
            offscreen.draw_view3d(scene, bpy.context.view_layer, space, region, view, proj, do_color_management=False)

        def change() -> None:
            sphere.location.x += 1e-4
            bpy.context.view_layer.update()

        target = gpu.types.GPUOffScreen(w, h)

        def handler(view_matrix: object) -> None:
            """What the draw handler does: the composite with its colour left on the GPU,
            masked and blended over the view (here an offscreen)."""
            result = viewport.composite(scene, bpy.context.view_layer, view_matrix, proj, w, h, viewport=space,
                                        gpu_colour=True)
            with target.bind():
                viewport.draw_masked(result.colour_texture(), viewport._mask_texture(0, result))

        def composite() -> None:
            handler(view)

        # Orbiting: a new view matrix every redraw (turned about the world Z axis through
        # the camera's target), the composite against draw_view3d of the same views.
        from mathutils import Matrix

        step = [0]

        def orbit_view() -> object:
            step[0] += 1
            return view @ Matrix.Rotation(0.002 * step[0], 4, "Z")

        def blender_orbit() -> None:
            offscreen.draw_view3d(scene, bpy.context.view_layer, space, region, orbit_view(), proj,
                                  do_color_management=False)

        def composite_orbit() -> None:
            handler(orbit_view())

        blender_view()
        change()
        composite()
        wb_times, after_change, repeated = [], [], []
        for _ in range(REPEAT):
            change()
            start = time.perf_counter()
            blender_view()
            wb_times.append(time.perf_counter() - start)
            change()
            start = time.perf_counter()
            composite()
            after_change.append(time.perf_counter() - start)
            start = time.perf_counter()
            composite()
            repeated.append(time.perf_counter() - start)
        orbit_wb, orbit_ours = [], []
        composite_orbit()
        for _ in range(REPEAT):
            start = time.perf_counter()
            blender_orbit()
            orbit_wb.append(time.perf_counter() - start)
            start = time.perf_counter()
            composite_orbit()
            orbit_ours.append(time.perf_counter() - start)
        base, base_med = min(wb_times), statistics.median(wb_times)
        ch, ch_med = min(after_change), statistics.median(after_change)
        rep = min(repeated)
        ob, ob_med = min(orbit_wb), statistics.median(orbit_wb)
        oc, oc_med = min(orbit_ours), statistics.median(orbit_ours)
        print(f"viewport composite orbiting (a new view every redraw): {oc:.3f} s (median {oc_med:.3f} s); "
              f"draw_view3d of the same views {ob:.3f} s (median {ob_med:.3f} s); ratio {oc / ob:.2f} (of medians "
              f"{oc_med / ob_med:.2f}; target <= 0.5)")
        offscreen.free()
        target.free()
        print(f"viewport composite (the draw handler's work), {tris} source triangles, {w}x{h}: after a change {ch:.3f} s (median "
              f"{ch_med:.3f} s), repeated {rep * 1000:.2f} ms; draw_view3d (AA off) {base:.3f} s (median "
              f"{base_med:.3f} s); ratios {ch / base:.2f} (of medians {ch_med / base_med:.2f}; target <= 0.5) "
              f"and {rep / base:.4f} (target <= 0.1)")


def bench_self_test() -> None:
    """The GPU self-test (every path configuration against the reference device): its
    time against the 15 s budget, and against one 1080p mirror + shadow bake (the
    reference device's share printed apart)."""
    load_extension()
    selftest = importlib.import_module("stencil_passes.addon.gpu.selftest")
    context_mod = importlib.import_module("stencil_passes.addon.gpu.context")
    with blank_blender():
        context_mod.ensure_gpu()
        marks: list[tuple[float, str]] = []
        start = time.perf_counter()
        result = selftest.run(lambda done, what: marks.append((time.perf_counter() - start, what)))
        reference = next(t for t, what in marks if what == "reference: " + selftest.CASES[-1].name)
        print(f"GPU self-test: {result.seconds:.1f} s for {len(result.outcome)} path configurations x "
              f"{len(selftest.CASES)} cases (reference device {reference:.1f} s of it; budget 15 s); "
              + ", ".join(f"{name} {'pass' if o['passed'] else 'FAIL'}" for name, o in result.outcome.items()))


if __name__ == "__main__":
    only = sys.argv[1:]
    if not only or "selftest" in only:
        bench_self_test()
    if not only or "reference" in only:
        bench_reference()
    if not only or "gpu" in only:
        bench_gpu()
    if not only or "msaa" in only:
        bench_msaa()
    if not only or "shadow" in only:
        bench_shadow_update()
    if not only or "composite" in only:
        bench_composite()
    if not only or "textured" in only:
        bench_textured_demo()
        bench_material_heavy()
    if not only or "rig" in only:
        bench_rig(100_000)
        bench_rig(2_000_000) if "small" not in only else None
