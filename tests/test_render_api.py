"""The scripted-render API and the engine on the classic sample scene: both executors,
Blender's own output (names and types it writes), validation of what is read, operators."""

from __future__ import annotations

import os
import struct
import sys

import numpy as np
import pytest
from conftest import ROOT, ext, reported

sys.path.insert(0, os.path.join(ROOT, "samples"))
W, H = 320, 180


@pytest.fixture
def classic(fresh, gpu_ready):
    import classic_scene

    scene = classic_scene.build(fresh.context.scene, W, H)
    fresh.context.view_layer.update()
    return fresh, scene


def test_render_frame_both_executors_agree(classic):
    bpy, scene = classic
    render = ext("addon.render")
    gpu = render.render_frame(scene, executor="GPU")
    ref = render.render_frame(scene, executor="REFERENCE")
    assert gpu.color.shape == (H, W, 4) and gpu.stencil.dtype == np.uint8
    assert np.mean(gpu.stencil == ref.stencil) >= 0.999
    assert np.mean(np.abs(gpu.color - ref.color).max(axis=2) <= 1 / 255) >= 0.995
    labels = [p.label for p in ref.passes]
    assert "reflect Mirror" in labels and "shadow Sun/Floor" in labels
    # The reflection of the sphere centre (mirror plane y = 1.98) shows the sphere's red.
    view_proj = ref_view_projection(bpy, scene)
    image = np.array([0.3, 2 * 1.98 - 0.0, 1.1, 1.0])
    clip = view_proj @ image
    x, y = int((clip[0] / clip[3] + 1) / 2 * W), int((1 - clip[1] / clip[3]) / 2 * H)
    scene.objects["Sphere"].hide_render = True
    bare = render.render_frame(scene, executor="REFERENCE")
    scene.objects["Sphere"].hide_render = False
    r, g, b, _ = ref.color[y, x]
    assert r > g and r > b  # the red sphere seen through the bluish mirror...
    r, g, b, _ = bare.color[y, x]
    assert b > r  # ...where, without it, the blue wall is reflected
    # The camera renders at the scene's resolution by default.
    scene.render.resolution_percentage = 50
    half = render.render_frame(scene, executor="REFERENCE")
    assert half.color.shape == (H // 2, W // 2, 4)


def ref_view_projection(bpy, scene):
    glue = ext("addon.blender_scene")
    cam = glue.camera_data(scene, bpy.context.evaluated_depsgraph_get(), W, H)
    return cam.view_projection


def _png_size(path):
    with open(path, "rb") as f:
        data = f.read()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", data[16:24])
    return w, h, data


def _engine_output(bpy, scene, path, media="MULTI_LAYER_IMAGE"):
    scene.render.engine = "STENCIL_PASSES"
    scene.render.filepath = path
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):  # Blender 5.0+
        settings.media_type = media
    settings.file_format = "OPEN_EXR_MULTILAYER" if media == "MULTI_LAYER_IMAGE" else "PNG"


def test_f12_writes_blenders_multilayer_exr_with_the_bakes_passes(classic, tmp_path):
    """F12 through the engine: Blender's writer makes the multilayer EXR; its Stencil
    is the mirror mask (not the cleared final stencil), its Depth Blender's Z, both
    equal to the bake of the same frame; Shadow holds the light bits."""
    bpy, scene = classic
    scene.view_layers[0].use_pass_z = True
    _engine_output(bpy, scene, str(tmp_path / "f_####"))
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    (path,) = (str(p) for p in tmp_path.glob("f_*.exr"))  # named by Blender's rules for stills
    channels = ext("addon.exr").read_channels(path)
    layer = scene.view_layers[0].name
    for name in ["Combined.R", "Combined.G", "Combined.B", "Combined.A", "Depth.Z", "Stencil.X", "Shadow.X"]:
        assert f"{layer}.{name}" in channels, name
    baked = ext("addon.bake").bake_frame(scene)
    stencil = channels[f"{layer}.Stencil.X"]
    assert stencil.shape == (H, W) and stencil.max() == 1 and (stencil == 1).sum() > 1000
    assert np.array_equal(stencil, baked.mirror_mask.astype(np.float32))
    assert np.array_equal(channels[f"{layer}.Shadow.X"], baked.shadow_mask.astype(np.float32))
    assert (baked.shadow_mask > 0).sum() > 200  # the sun's shadow of the sphere
    assert np.array_equal(channels[f"{layer}.Depth.Z"], baked.depth)
    assert np.abs(channels[f"{layer}.Combined.R"] - baked.color[..., 0]).max() < 1e-6
    # Blender opens it as a multilayer image.
    img = bpy.data.images.load(path)
    img.size[:]
    assert img.type == "MULTILAYER"


def test_exr_reader_rejects_bad_files(fresh, tmp_path):
    exr = ext("addon.exr")
    with pytest.raises(exr.ExrError, match="does not exist"):
        exr.read_frame(str(tmp_path / "missing.exr"))
    garbage = tmp_path / "garbage.exr"
    garbage.write_bytes(b"not an exr at all" * 10)
    with pytest.raises(exr.ExrError):
        exr.read_frame(str(garbage))
    good = tmp_path / "good.exr"
    exr.write_frame(str(good), stencil=np.arange(12, dtype=np.uint32).reshape(3, 4))
    truncated = tmp_path / "truncated.exr"
    truncated.write_bytes(good.read_bytes()[:60])
    with pytest.raises(exr.ExrError):
        exr.read_frame(str(truncated))
    plain = tmp_path / "plain.exr"
    import OpenEXR

    OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                 {"R": np.zeros((2, 2), np.float32)}).write(str(plain))
    with pytest.raises(exr.ExrError, match="no multilayer channels"):
        exr.read_frame(str(plain))


def test_non_planar_mirror_is_reported_not_raised(classic, tmp_path):
    bpy, scene = classic
    mirror = scene.objects["Mirror"]
    mirror.data.vertices[2].co.y += 0.0032  # 3.2 mm bump
    bpy.context.view_layer.update()
    render = ext("addon.render")
    with pytest.raises(render.SceneError, match="Mirror 'Mirror' is not planar"):
        render.render_frame(scene, executor="REFERENCE")
    scene.render.filepath = str(tmp_path / "never_")
    with reported(match="Mirror 'Mirror' is not planar"):
        bpy.ops.stencil_passes.render_frame()
    scene.render.engine = "STENCIL_PASSES"
    with reported(match="Mirror 'Mirror' is not planar"):
        bpy.ops.render.render(write_still=True)  # Blender's own render reports it too
    assert not os.listdir(tmp_path)  # and writes nothing


def test_render_frame_operator_writes_output_properties(classic, tmp_path):
    bpy, scene = classic
    scene.render.filepath = str(tmp_path / "shot_####")
    scene.render.image_settings.file_format = "PNG"
    engine = scene.render.engine
    assert bpy.ops.stencil_passes.render_frame() == {"FINISHED"}
    assert scene.render.engine == engine  # rendered through Stencil Passes, the setting kept
    (written,) = os.listdir(tmp_path)  # one file, named by Blender's rules for stills
    assert written.startswith("shot_") and written.endswith(".png")
    assert _png_size(str(tmp_path / written))[:2] == (W, H)


def test_set_role_operator_is_idempotent_and_never_half_applied(classic):
    bpy, scene = classic
    wall, sphere = scene.objects["Wall"], scene.objects["Sphere"]
    before = [tuple(v.co) for v in wall.data.vertices]
    for obj in bpy.context.selected_objects:
        obj.select_set(False)
    wall.select_set(True)
    bpy.context.view_layer.objects.active = wall
    for _ in range(2):
        assert bpy.ops.stencil_passes.set_role(role="MIRROR") == {"FINISHED"}
        assert wall.stencil_passes.role == "MIRROR"
    assert [tuple(v.co) for v in wall.data.vertices] == before  # the mesh is untouched
    # A sphere is no mirror: nothing changes on any selected object.
    sphere.select_set(True)
    wall.stencil_passes.role = "NONE"
    with reported(match="Mirror 'Sphere'"):
        bpy.ops.stencil_passes.set_role(role="MIRROR")
    assert wall.stencil_passes.role == "NONE" and sphere.stencil_passes.role == "NONE"


def test_animation_through_the_engine_follows_the_animation(classic, tmp_path, capfd):
    bpy, scene = classic
    sphere = scene.objects["Sphere"]
    sphere.location = (0.3, 0.0, 1.1)
    sphere.keyframe_insert("location", frame=1)
    sphere.location = (-1.0, 0.0, 1.1)
    sphere.keyframe_insert("location", frame=2)
    scene.frame_start, scene.frame_end, scene.frame_current = 1, 2, 1
    _engine_output(bpy, scene, str(tmp_path / "a_####"))
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    exr = ext("addon.exr")
    a, b = (exr.read_frame(str(tmp_path / f"a_{f:04d}.exr")).color for f in (1, 2))
    assert np.abs(a - b).max() > 0.1  # the sphere moved
    out = capfd.readouterr().out
    assert out.count("Saved: '") == 2  # Blender's own lines, one per frame


def test_mesh_cache_follows_edits(classic):
    bpy, scene = classic
    render, runtime = ext("addon.render"), ext("addon.runtime")
    assert runtime.tracking
    first = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    hits, misses = runtime.mesh_cache_hits, runtime.mesh_cache_misses
    again = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert runtime.mesh_cache_hits - hits == 5 and runtime.mesh_cache_misses == misses  # five meshes
    assert np.array_equal(first.color, again.color)
    # A Workbench render in between (it tags the scene collection) changes no mesh.
    engine = scene.render.engine
    scene.render.engine = "BLENDER_WORKBENCH"
    try:
        bpy.ops.render.render(write_still=False)
    finally:
        scene.render.engine = engine
    hits = runtime.mesh_cache_hits
    render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert runtime.mesh_cache_hits - hits == 5 and runtime.mesh_cache_misses == misses
    # A new object linked to the collection is read (and seen); the others are reused.
    extra = bpy.data.objects.new("Extra", scene.objects["Pedestal"].data.copy())
    extra.location = (-0.9, 0.4, 0.0)
    scene.collection.objects.link(extra)
    try:
        hits = runtime.mesh_cache_hits
        added = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
        assert runtime.mesh_cache_misses == misses + 1 and runtime.mesh_cache_hits - hits == 5
        assert np.abs(added.color - first.color).max() > 0.1
    finally:
        mesh = extra.data
        bpy.data.objects.remove(extra)
        bpy.data.meshes.remove(mesh)
    gone = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert np.array_equal(gone.color, first.color)
    misses = runtime.mesh_cache_misses
    # The GPU keeps the unchanged meshes' vertex buffers from one frame to the next.
    render.render_frame(scene, executor="GPU", width=96, height=54)
    device = runtime.pooled_device(96, 54)
    uploads = device.mesh_uploads
    render.render_frame(scene, executor="GPU", width=96, height=54)
    assert device.mesh_uploads == uploads
    # A transform edit: the sphere's cached mesh is moved (not read again), and the
    # image changes exactly as reading it again would make it.
    moves = runtime.mesh_cache_moves
    scene.objects["Sphere"].location.x -= 0.6
    bpy.context.view_layer.update()
    moved = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert runtime.mesh_cache_misses == misses and runtime.mesh_cache_moves == moves + 1
    assert np.abs(moved.color - first.color).max() > 0.1
    gpu_moved = render.render_frame(scene, executor="GPU", width=96, height=54)
    # Drawn from the buffer of its first reading with the motion in its matrices: no
    # upload, and the same image as the reference's moved mesh.
    assert device.mesh_uploads == uploads
    assert np.mean(np.abs(gpu_moved.color - moved.color).max(axis=2) <= 2 / 255) > 0.995
    runtime.free_meshes()
    reread = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert np.abs(reread.color - moved.color).max() < 1e-5
    # A mesh edit through the data API.
    misses = runtime.mesh_cache_misses
    floor = scene.objects["Floor"].data
    for v in floor.vertices:
        v.co.z -= 0.5
    floor.update()
    bpy.context.view_layer.update()
    lowered = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    assert runtime.mesh_cache_misses > misses
    assert np.abs(lowered.color - moved.color).max() > 0.05


def test_render_animation_operator(classic, tmp_path):
    bpy, scene = classic
    scene.frame_start, scene.frame_end, scene.frame_current = 3, 4, 7
    scene.render.resolution_percentage = 25
    scene.render.filepath = str(tmp_path / "anim_####")
    scene.render.image_settings.file_format = "PNG"
    assert bpy.ops.stencil_passes.render_animation() == {"FINISHED"}
    for frame in (3, 4):
        assert _png_size(str(tmp_path / f"anim_{frame:04d}.png"))[:2] == (W // 4, H // 4)
    assert scene.frame_current == 7  # the user's frame is restored
    # A farm chunk: another range, the scene's own range kept.
    assert bpy.ops.stencil_passes.render_animation(use_scene_range=False, frame_start=9, frame_end=13,
                                                   frame_step=2) == {"FINISHED"}
    assert sorted(os.listdir(tmp_path)) == [f"anim_{f:04d}.png" for f in (3, 4, 9, 11, 13)]
    assert (scene.frame_start, scene.frame_end, scene.frame_step) == (3, 4, 1)
    with reported(match="End frame 2 is before start frame 5"):
        bpy.ops.stencil_passes.render_animation(use_scene_range=False, frame_start=5, frame_end=2)


def test_bad_input_is_reported_with_the_fix(classic, tmp_path):
    bpy, scene = classic
    render = ext("addon.render")
    with pytest.raises(ValueError, match="executor must be"):
        render.render_frame(scene, executor="VULKAN")
    camera = scene.camera
    scene.camera = None
    with pytest.raises(render.SceneError, match="has no camera: add one and make it active"):
        render.render_frame(scene, executor="REFERENCE")
    with reported(match="needs an active camera"):
        bpy.ops.stencil_passes.render_frame()  # the poll says why
    scene.camera = camera
    camera.data.type = "PANO"
    scene.render.filepath = str(tmp_path / "pano_")
    with pytest.raises(render.SceneError, match=r"Camera 'Camera' is panoramic: .* Perspective or Orthographic"):
        render.render_frame(scene, executor="REFERENCE")
    with reported(match="is panoramic"):
        bpy.ops.stencil_passes.render_frame()
    assert not os.listdir(tmp_path)


def test_stencil_bounds_scissor_changes_no_pixel(classic):
    """The GPU executor scissors draws to where the stencil lets them act (the mirror's
    passes to the mirror) and skips draws it proves idle: the same buffers as without."""
    _, scene = classic
    render, runtime = ext("addon.render"), ext("addon.runtime")
    bounded = render.render_frame(scene, executor="GPU")
    device = runtime.pooled_device(W, H)  # the one that just rendered
    assert device.bounded_draws >= 4  # depth reset, reflection, shadow in the mirror...
    device.stencil_bounds = False
    try:
        plain = render.render_frame(scene, executor="GPU")
        assert device.bounded_draws == 0
    finally:
        device.stencil_bounds = True
    assert np.array_equal(bounded.stencil, plain.stencil)
    assert np.array_equal(bounded.color, plain.color)
    assert np.array_equal(bounded.depth, plain.depth)


@pytest.mark.parametrize("executor", ["GPU", "REFERENCE"])
def test_buffers_after_any_pass(classic, executor):
    _, scene = classic
    render = ext("addon.render")
    probe = render.render_frame(scene, executor="REFERENCE", width=96, height=54)
    mark = next(i for i, p in enumerate(probe.passes) if p.label == "mirror mark Mirror")
    result = render.render_frame(scene, executor=executor, width=96, height=54, snapshot_passes=(1, mark))
    color, depth, stencil = result.snapshots[mark]
    assert stencil.dtype == np.uint8 and color.shape == (54, 96, 4) and depth.shape == (54, 96)
    assert (stencil == 1).sum() > 100          # the mirror's visible pixels are marked...
    assert not result.stencil.any()            # ...and unwound by the end of the sequence
    assert not result.snapshots[1][2].any()    # after the opaque pass nothing is marked yet
