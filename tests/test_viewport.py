"""The viewport composite, driven headless: composite_view with a camera's matrices
(held to the bake), the mask of generated objects Blender would show, the cache, the
draw handler's own drawing into an offscreen, and the stencil view (held to the
reference device)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import ext
from test_bake import add_mirror, add_sun
from test_bake import wall_room as wall_room  # the fixture


def camera_matrices(bpy, scene):
    cam = scene.camera
    w, h = scene.render.resolution_x, scene.render.resolution_y
    depsgraph = bpy.context.evaluated_depsgraph_get()
    proj = cam.calc_matrix_camera(depsgraph, x=w, y=h, scale_x=1.0, scale_y=1.0)
    return cam.matrix_world.inverted(), proj, w, h


@pytest.fixture
def rigged(wall_room):
    bpy = wall_room
    objs = bpy.data.objects
    add_sun(bpy, 0.5)
    add_mirror(bpy, "Mirror", "Suzanne", "Cube", "Floor")
    for o in bpy.context.view_layer.objects:
        o.select_set(o.name in ("Floor", "Suzanne", "Cube"))
    bpy.context.view_layer.objects.active = objs["Floor"]
    assert bpy.ops.stencil_passes.add_planar_shadow() == {"FINISHED"}
    bpy.context.view_layer.update()
    return bpy


@pytest.mark.parametrize("samples", ["1", "4"])
def test_composite_view_of_the_camera_equals_the_bake(rigged, samples):
    """Also with 4× MSAA: the mask is sample 0's in both, the colour the resolve. The
    composite has its own setting (Viewport MSAA): the render's alone changes nothing."""
    bpy = rigged
    scene = bpy.context.scene
    scene.stencil_passes.sample_count = samples
    if samples != "1":
        viewport = ext("addon.viewport")
        view, proj, w, h = camera_matrices(bpy, scene)
        one = viewport.composite_view(scene, bpy.context.view_layer, view, proj, w, h)[1]
        assert np.array_equal(one, ext("addon.bake").bake_frame(scene, sample_count=1).mirror_mask)
        scene.stencil_passes.viewport_sample_count = samples
    viewport, bake = ext("addon.viewport"), ext("addon.bake")
    view, proj, w, h = camera_matrices(bpy, scene)
    overlay, stencil = viewport.composite_view(scene, bpy.context.view_layer, view, proj, w, h)
    baked = bake.bake_frame(scene)
    assert overlay.shape == (h, w, 4) and overlay.dtype == np.float32
    assert stencil.shape == (h, w) and stencil.dtype == np.uint8
    assert np.array_equal(stencil, baked.mirror_mask)
    shown = overlay[..., 3] > 0
    result = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)  # the cached parts
    # Opaque only on mirror and shadow pixels, and where Blender's drawing would show a
    # generated object (here only the reflected floor's first 2 cm, coplanar with the
    # real floor in front of the wall).
    assert (baked.shadow_mask > 0).sum() > 50
    assert not (shown & (baked.mirror_mask == 0) & (baked.shadow_mask == 0) & ~result.generated).any()
    assert result.generated.sum() < 0.01 * w * h
    assert shown[baked.mirror_mask > 0].all() and shown[baked.shadow_mask > 0].all()
    inside = baked.mirror_mask == 1
    assert np.abs(overlay[inside][:, :3] - baked.color[inside][:, :3]).max() < 1e-6
    assert np.all(overlay[~shown] == 0.0)  # premultiplied: transparent is all zero


def test_generated_objects_blender_would_show_are_masked(wall_room):
    """A free-standing mirror: its reflections stand behind it in the scene, visible to
    Blender's own drawing around the mirror. The composite covers exactly those pixels
    with the real scene (where nothing generated is)."""
    bpy = wall_room
    objs = bpy.data.objects
    bpy.data.objects.remove(objs["Wall"])
    objs["Mirror"].scale = (0.5, 0.5, 1.0)  # small: the reflections stand out around it
    bpy.context.view_layer.update()
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    scene = bpy.context.scene
    viewport = ext("addon.viewport")
    view, proj, w, h = camera_matrices(bpy, scene)
    result = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    outside = result.generated & (result.stencil == 0)
    assert outside.sum() > 20  # the reflections seen around the mirror
    # There the overlay shows our real-world colour: no reflection's red or green.
    colours = result.overlay[outside][:, :3]
    assert not np.any(np.all(np.abs(colours - (1, 0, 0)) < 1e-4, axis=1))
    assert np.all(result.overlay[outside][:, 3] == 1.0)
    # Where Blender itself shows them: a Workbench render, objects in flat object
    # colours, the reflections in pure magenta; with the reflections' render-only portal
    # off, so the render draws them whole, as the viewport does.
    for o in bpy.data.objects:
        if "Stencil Portal" in o.modifiers:
            o.modifiers["Stencil Portal"].show_render = False
    for o in bpy.data.objects:
        if o.type == "MESH":
            o.color = (1.0, 0.0, 1.0, 1.0) if o.stencil_passes.rig_kind == "REFLECTION" else (0.2, 0.2, 0.2, 1.0)
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.render_aa = "OFF"
    scene.display.shading.light = "FLAT"
    scene.display.shading.color_type = "OBJECT"
    scene.view_settings.view_transform = "Standard"
    scene.render.filepath = str(bpy.app.tempdir) + "/reflections.exr"
    scene.render.image_settings.file_format = "OPEN_EXR"
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(scene.render.filepath)
    r, g = (next(v for k, v in channels.items() if k.endswith(c)) for c in "RG")
    reflections_px = (r > 0.9) & (g < 0.1)
    assert reflections_px.sum() > 20
    # Every pixel where Blender shows a reflection is masked (or is a mirror pixel),
    # and the mask covers nothing else; a pixel of silhouette difference allowed.
    missed = reflections_px & ~result.generated & (result.stencil == 0)
    extra = result.generated & ~reflections_px & (result.stencil == 0)
    assert missed.sum() <= 0.05 * reflections_px.sum() and extra.sum() <= 0.1 * reflections_px.sum()


def test_the_composite_is_cached_until_something_changes(rigged):
    import time

    bpy = rigged
    scene = bpy.context.scene
    viewport = ext("addon.viewport")
    view, proj, w, h = camera_matrices(bpy, scene)
    first = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    start = time.perf_counter()
    again = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    assert again is first and time.perf_counter() - start < 0.05
    bpy.data.objects["Cube"].location.x += 0.3
    bpy.context.view_layer.update()
    moved = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    assert moved is not first and not np.array_equal(moved.color, first.color)
    scene.stencil_passes.mirror_depth = 0  # a setting: a new result too
    assert viewport.composite(scene, bpy.context.view_layer, view, proj, w, h) is not moved


def test_the_draw_handler_draws_the_overlay(rigged):
    """The handler's own code, called inside an offscreen with a 3D view's context
    (headless Blender never calls draw handlers itself)."""
    import gpu

    bpy = rigged
    scene = bpy.context.scene
    viewport, handlers = ext("addon.viewport"), ext("addon.handlers")
    assert any(entry.startswith("SpaceView3D:WINDOW") for entry in handlers.registered()["draw_handlers"])
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    space = area.spaces.active
    r3d = space.region_3d
    scene.stencil_passes.viewport_composite = True
    w, h = region.width, region.height
    offscreen = gpu.types.GPUOffScreen(w, h, format="RGBA32F")  # scene-linear, like the viewport
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            with bpy.context.temp_override(window=window, area=area, region=region):
                viewport.draw_callback()
            buffer = fb.read_color(0, 0, w, h, 4, 0, "FLOAT")
        drawn = np.asarray(buffer.to_list(), dtype=np.float32).reshape(h, w, 4)[::-1]
    finally:
        offscreen.free()
        scene.stencil_passes.viewport_composite = False
    overlay, _ = viewport.composite_view(scene, bpy.context.view_layer, r3d.view_matrix, r3d.window_matrix, w, h,
                                         viewport=space)
    shown = overlay[..., 3] > 0
    assert shown.sum() > 100
    assert np.abs(drawn[shown][:, :3] - overlay[shown][:, :3]).max() < 1e-3
    # The rest stays as Blender drew it (bilinear sampling may leak 1e-4 at edges).
    assert drawn[~shown][:, 3].max() < 1e-3


def test_the_stencil_view_decodes_to_the_reference_stencil(rigged):
    bpy = rigged
    scene = bpy.context.scene
    viewport, bake = ext("addon.viewport"), ext("addon.bake")
    view, proj, w, h = camera_matrices(bpy, scene)
    for kind in ("mark", "shadow"):
        result = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, stencil_after=(kind, 0, 0))
        ref = bake.bake_frame(scene, per_pass=True, executor="REFERENCE")
        expected = next(s for i, p, c, d, s in ref.per_pass if p.kind == kind and p.level == 0)
        assert np.mean(result.view_stencil == expected) > 0.999, kind
        decoded = viewport.decode_false_colour(viewport.false_colour(result.view_stencil))
        assert np.array_equal(decoded, result.view_stencil)
        assert len(np.unique(result.view_stencil)) >= 2
    legend = viewport.stencil_legend(result.view_stencil)
    assert sum(count for _, _, count in legend) == w * h and legend[0][0] == 0
    # Any pass by its identity: each (kind, level) of the sequence, its last occurrence.
    occurrences: dict[tuple[str, int], int] = {}
    for _, p, _, _, _ in ref.per_pass:
        occurrences[(str(p.kind), p.level)] = occurrences.get((str(p.kind), p.level), 0) + 1
    assert any(level > 0 for _, level in occurrences)  # passes seen in the mirror too
    beyond = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, stencil_after=("mark", 0, 1))
    assert beyond.view_stencil is None  # one mirror: no second mark at level 0
    for (kind, level), count in occurrences.items():
        selector = (kind, level, count - 1)
        result = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, stencil_after=selector)
        expected = [s for i, p, c, d, s in ref.per_pass if str(p.kind) == kind and p.level == level][-1]
        assert np.mean(result.view_stencil == expected) > 0.999, selector
        image = viewport.stencil_view_image(result, selector)
        assert np.array_equal(viewport.decode_false_colour(image[..., :3]), result.view_stencil)
    runtime = ext("addon.runtime")
    assert sum(count for _, _, count in runtime.stencil_legend) == w * h and runtime.stencil_view_note == ""
    missing = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, stencil_after=("mark", 9, 0))
    assert missing.view_stencil is None
    viewport.stencil_view_image(missing, ("mark", 9, 0))
    assert "No mark pass #0 at level 9" in runtime.stencil_view_note
    every = np.arange(256, dtype=np.uint8)
    assert np.array_equal(viewport.decode_false_colour(viewport.false_colour(every)), every)


def test_viewport_visibility_and_local_rules(rigged):
    bpy = rigged
    scene = bpy.context.scene
    viewport = ext("addon.viewport")
    window = bpy.context.window_manager.windows[0]
    space = next(a for a in window.screen.areas if a.type == "VIEW_3D").spaces.active
    view, proj, w, h = camera_matrices(bpy, scene)
    base = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, viewport=space)
    bpy.data.objects["Suzanne"].hide_set(True)  # hidden in the viewport only
    bpy.context.view_layer.update()
    hidden = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, viewport=space)
    assert not np.array_equal(base.color, hidden.color)
    bpy.data.objects["Suzanne"].hide_set(False)


def test_a_bad_mirror_is_skipped_with_a_warning(rigged):
    """In the composite one bent mirror does not stop the others (the bake refuses it)."""
    import pytest

    bpy = rigged
    scene = bpy.context.scene
    viewport, runtime, bake = ext("addon.viewport"), ext("addon.runtime"), ext("addon.bake")
    view, proj, w, h = camera_matrices(bpy, scene)
    good = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    mirror = bpy.data.objects["Mirror"]
    mirror.data.vertices[0].co.z += 0.05  # bent by 5 cm
    mirror.data.update()
    bpy.context.view_layer.update()
    bent = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h)
    assert "Mirror 'Mirror' is not planar" in runtime.last_viewport_error
    # The mirror is left out; everything else is drawn as before (shadows included).
    assert not bent.stencil.any()
    outside = good.stencil == 0
    assert np.array_equal(bent.shadow_mask[outside], good.shadow_mask[outside])
    same = outside & ~good.generated & ~bent.generated  # (the bent mirror's reflections are not masked)
    assert np.abs(bent.overlay[same] - good.overlay[same]).max() < 1e-5
    with pytest.raises(bake.SceneError, match="Mirror 'Mirror' is not planar"):
        bake.bake_frame(scene)


def test_composite_shadows_stay_on_their_receiver(rigged):
    bpy = rigged
    scene = bpy.context.scene
    scene.camera.rotation_euler.x = math.radians(72)  # down onto the floor and its shadows
    bpy.data.objects["Floor"].scale = (0.5, 0.5, 1.0)  # the shadows reach past its edge
    bpy.data.objects["Floor"].location.y = -2.3
    bpy.context.view_layer.update()
    viewport = ext("addon.viewport")
    view, proj, w, h = camera_matrices(bpy, scene)
    marked = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, stencil_after=("shadow_mark", 0, 0))
    receiver = (marked.view_stencil & 0x40) != 0  # the floor's visible pixels, as marked
    shadowed = (marked.shadow_mask > 0) & (marked.stencil == 0)  # seen directly
    assert shadowed.sum() > 20 and not (shadowed & ~receiver).any()
    # The shadow objects do reach past the floor (Blender would draw them there): the
    # composite covers those pixels with the undarkened scene.
    off_floor = marked.generated & ~receiver & (marked.stencil == 0)
    assert off_floor.sum() > 5 and np.all(marked.overlay[off_floor][:, 3] == 1.0)
    assert not (marked.shadow_mask[off_floor] > 0).any()


def test_several_views_sizes_projections_and_playback(rigged):
    """Each view gets its own composite (its matrices, its size, perspective or
    orthographic), a cached one is never another view's, a resize recomposites, and a
    frame change during playback shows the new frame (and the old one again after)."""
    bpy = rigged
    scene = bpy.context.scene
    viewport = ext("addon.viewport")
    layer = bpy.context.view_layer
    view, proj, w, h = camera_matrices(bpy, scene)
    # A second view: an orthographic camera elsewhere, another size.
    ortho = bpy.data.objects.new("Ortho", bpy.data.cameras.new("Ortho"))
    ortho.data.type = "ORTHO"
    ortho.data.ortho_scale = 9.0
    ortho.matrix_world = scene.camera.matrix_world.copy()
    ortho.location.x += 0.7
    scene.collection.objects.link(ortho)
    layer.update()
    w2, h2 = w // 2 + 7, h // 2 + 3
    depsgraph = bpy.context.evaluated_depsgraph_get()
    view2, proj2 = ortho.matrix_world.inverted(), ortho.calc_matrix_camera(depsgraph, x=w2, y=h2)
    a1 = viewport.composite(scene, layer, view, proj, w, h)
    b1 = viewport.composite(scene, layer, view2, proj2, w2, h2)
    assert viewport.composite(scene, layer, view, proj, w, h) is a1  # cached per view
    assert b1.overlay.shape == (h2, w2, 4) and b1.stencil.any()
    reference = viewport.composite(scene, layer, view2, proj2, w2, h2, executor="REFERENCE")
    assert np.mean(b1.stencil == reference.stencil) > 0.999
    assert np.mean(np.abs(b1.overlay - reference.overlay).max(axis=2) <= 2 / 255) > 0.995
    # A resized region.
    wide = viewport.composite(scene, layer, view, proj, w + 10, h)
    assert wide.overlay.shape == (h, w + 10, 4)
    assert np.mean(wide.stencil == viewport.composite(scene, layer, view, proj, w + 10, h,
                                                       executor="REFERENCE").stencil) > 0.999
    # Playback: an animated source moves its reflection from frame to frame.
    cube = bpy.data.objects["Cube"]
    cube.keyframe_insert("location", frame=1)
    cube.location.z += 0.8
    cube.keyframe_insert("location", frame=2)
    scene.frame_set(1)
    first = viewport.composite(scene, layer, view, proj, w, h)
    scene.frame_set(2)
    second = viewport.composite(scene, layer, view, proj, w, h)
    assert np.abs(second.overlay - first.overlay).max() > 0.05
    scene.frame_set(1)
    again = viewport.composite(scene, layer, view, proj, w, h)
    assert np.mean(np.abs(again.overlay - first.overlay).max(axis=2) < 1e-5) > 0.999


def test_the_draw_handler_masks_the_devices_colour_on_the_gpu(rigged):
    """The Solid-mode overlay is drawn from the GPU device's own colour target masked by
    the covered pixels (no colour read-back, no RGBA upload): drawn into an offscreen, it
    equals the overlay composite_view computes, and a composite that left the colour on
    the GPU read none of it back."""
    import gpu

    bpy = rigged
    scene = bpy.context.scene
    viewport = ext("addon.viewport")
    view, proj, w, h = camera_matrices(bpy, scene)
    expected, _ = viewport.composite_view(scene, bpy.context.view_layer, view, proj, w, h)
    assert expected[..., 3].sum() > 500
    result = viewport.composite(scene, bpy.context.view_layer, view, proj, w, h, gpu_colour=True)
    assert not result.color.any() and result.covered is not None  # nothing read back
    texture = result.colour_texture()
    assert texture is not None
    offscreen = gpu.types.GPUOffScreen(w, h, format="RGBA32F")
    try:
        with offscreen.bind():
            fb = gpu.state.active_framebuffer_get()
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.viewport_set(0, 0, w, h)
            viewport.draw_masked(texture, viewport._mask_texture(-1, result))
            pixels = np.array(fb.read_color(0, 0, w, h, 4, 0, "FLOAT").to_list(), dtype=np.float32)
    finally:
        offscreen.free()
    drawn = pixels.reshape(h, w, 4)[::-1]  # framebuffer row 0 is the bottom
    assert np.array_equal(drawn[..., 3] > 0.5, expected[..., 3] > 0.5)
    assert np.abs(drawn - expected).max() < 1e-4  # float32 texture sampling and blending
    # Another frame drawn into the pooled device: the composite knows its colour is gone.
    other = viewport.composite(scene, bpy.context.view_layer, view, proj * 1.0001, w, h, gpu_colour=True)
    assert other.colour_texture() is not None and result.colour_texture() is None
