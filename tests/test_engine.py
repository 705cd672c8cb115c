"""The Stencil Passes render engine (README › Rendering with F12; DESIGN §5 › The render
engine): evaluated as F12 evaluates (checked against Cycles' Object Index and Z passes),
its passes in Blender's compositor and EXR writer, Holdout and ray visibility as Cycles,
no user setting touched, the bake on the same pipeline."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from conftest import ext, node_material, reported
from test_bake import add_mirror, build_wall_room

BACKGROUND = 1.0e9


@pytest.fixture
def room(fresh, gpu_ready):
    return build_wall_room(fresh)


def cycles_passes(bpy, scene, tmp_path, name="cycles"):
    """Cycles at 1 sample (pixel centres): {pass name: (H, W) array} of Z, IndexOB and
    alpha, row 0 = top, through Blender's own multilayer EXR."""
    engine = scene.render.engine
    layer = scene.view_layers[0]
    layer.use_pass_z = layer.use_pass_object_index = True
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.render.film_transparent = True
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    scene.render.filepath = str(tmp_path / f"{name}_")
    try:
        bpy.ops.render.render(write_still=True)
    finally:
        scene.render.engine = engine
        scene.render.film_transparent = False
    channels = ext("addon.exr").read_channels(str(next(tmp_path.glob(f"{name}_*.exr"))))
    out = {}
    for key, value in channels.items():
        parts = key.split(".")
        out[".".join(parts[-2:]).replace("Object Index.", "IndexOB.")] = value  # 5.0 / 4.x names
    return out


def subdivided_cube_scene(bpy):
    """A cube whose Subdivision is 0 in the viewport and 3 for renders, and an Array
    modifier shown in renders only (a second cube), before a mirror rig reflecting
    them; the mirror has Object Index 2, the cubes 1."""
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.world = bpy.data.worlds.new("World")
    scene.world.color = (1.0, 1.0, 1.0)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(-0.8, 0.0, 1.0))
    cube = bpy.context.active_object
    cube.name = "Cube"
    cube.pass_index = 1
    sub = cube.modifiers.new("Subdivision", "SUBSURF")
    sub.levels, sub.render_levels = 0, 3
    array = cube.modifiers.new("Array", "ARRAY")
    array.count, array.relative_offset_displace = 2, (1.6, 0.0, 0.0)
    array.show_viewport = False
    bpy.ops.mesh.primitive_plane_add(size=1.6, location=(0.9, 2.0, 1.2), rotation=(math.radians(90), 0, 0))
    mirror = bpy.context.active_object
    mirror.name = "Mirror"
    mirror.pass_index = 2
    bpy.ops.object.camera_add(location=(0.3, -5.0, 1.6), rotation=(math.radians(88), 0, math.radians(2)))
    scene.camera = bpy.context.active_object
    scene.render.resolution_x, scene.render.resolution_y = 192, 128
    scene.render.resolution_percentage = 100
    for obj in bpy.data.objects:
        obj.select_set(obj.name in ("Cube", "Mirror"))
    bpy.context.view_layer.objects.active = mirror
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    return scene, cube, mirror


def test_the_bake_is_evaluated_as_f12_against_cycles(fresh, gpu_ready, tmp_path):
    """Render levels and render-only modifiers: the bake's coverage and mirror mask
    land on Cycles' Object Index of the same frame pixel for pixel (edges aside); the
    viewport's evaluation (levels 0, no Array) would be ~1000 px off."""
    bpy = fresh
    scene, cube, _mirror = subdivided_cube_scene(bpy)
    for obj in bpy.data.objects:  # Cycles must not show the rig's reflections beside the mirror
        if obj.stencil_passes.rig_kind == "REFLECTION":
            obj.visible_camera = False
    truth = cycles_passes(bpy, scene, tmp_path)
    for obj in bpy.data.objects:
        obj.visible_camera = True
    index = np.rint(truth["IndexOB.X"]).astype(int)
    baked = ext("addon.bake").bake_frame(scene)
    outside = baked.mirror_mask == 0
    ours_cube = (baked.depth < BACKGROUND) & outside
    theirs_cube = (index == 1) & outside
    assert theirs_cube.sum() > 3000 and (index == 2).sum() > 2000
    assert np.mean(ours_cube == theirs_cube) > 0.995
    assert np.mean((baked.mirror_mask == 1) == (index == 2)) > 0.995
    # Depth as Cycles' Z where both see the cubes (scene units along the camera axis).
    both = ours_cube & theirs_cube
    assert np.median(np.abs(baked.depth[both] - truth["Depth.Z"][both])) < 2e-3
    # What the viewport evaluation would give: far off.
    cube.modifiers["Subdivision"].render_levels = 0
    cube.modifiers["Array"].show_render = False
    viewport_like = ext("addon.bake").bake_frame(scene)
    assert np.sum(((viewport_like.depth < BACKGROUND) & outside) != theirs_cube) > 800


def test_holdout_and_camera_visibility_as_cycles(fresh, gpu_ready, tmp_path):
    """Holdout (object and collection) is a transparent hole that still hides what is
    behind it; camera visibility off and Indirect Only are not seen by the camera:
    alpha equals Cycles' on 99.5 % of the pixels."""
    bpy = fresh
    scene, _cube, _mirror = subdivided_cube_scene(bpy)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(-0.4, -1.0, 1.0))
    hole = bpy.context.active_object
    hole.is_holdout = True
    bpy.ops.mesh.primitive_cube_add(size=0.6, location=(1.2, -1.0, 0.6))
    unseen = bpy.context.active_object
    unseen.visible_camera = False
    extra = bpy.data.collections.new("Extra")
    scene.collection.children.link(extra)
    for name, loc, flag in (("HeldOut", (-1.6, -1.5, 1.8), "holdout"), ("Indirect", (1.6, -1.5, 1.8), "indirect_only")):
        mesh = bpy.data.meshes.new(name)
        obj = bpy.data.objects.new(name, mesh)
        coll = bpy.data.collections.new(name)
        extra.children.link(coll)
        coll.objects.link(obj)
        import bmesh

        bm = bmesh.new()
        bmesh.ops.create_cube(bm, size=0.5)
        bm.to_mesh(mesh)
        bm.free()
        obj.location = loc
        setattr(scene.view_layers[0].layer_collection.children["Extra"].children[name], flag, True)
    for obj in bpy.data.objects:
        if obj.stencil_passes.rig_kind == "REFLECTION":
            obj.visible_camera = False  # for Cycles: no ghosts beside the mirror
    _holes_as_cycles(bpy, scene, tmp_path, lambda obj: obj != unseen)


def _holes_as_cycles(bpy, scene, tmp_path, seen):
    """Cycles' alpha of ``scene`` against a bake's (camera visibility as ``seen(obj)``
    says): equal on 99.5 % of the pixels, and holes (a holdout surface nearest: our
    depth, alpha 0) on more than 300 pixels, where Cycles' alpha is 0 too."""
    truth = cycles_passes(bpy, scene, tmp_path)
    for obj in bpy.data.objects:
        obj.visible_camera = seen(obj)
    scene.render.film_transparent = True
    baked = ext("addon.bake").bake_frame(scene)
    ours = baked.color[..., 3] > 0.5
    theirs = truth["Combined.A"] > 0.5
    assert np.mean(ours == theirs) > 0.995
    holes = (baked.depth < BACKGROUND) & ~ours
    assert holes.sum() > 300 and np.mean(theirs[holes]) < 0.01


def test_a_holdout_shader_as_cycles(fresh, gpu_ready, tmp_path):
    """A material whose Surface is a Holdout shader is a transparent hole where it is the
    nearest surface (and still hides what is behind it), as Cycles: alpha equals Cycles'
    on 99.5 % of the pixels; a Holdout mixed with another shader is named in a warning."""
    bpy = fresh
    scene, _cube, _mirror = subdivided_cube_scene(bpy)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.5, location=(-0.4, -1.0, 1.0))
    sphere = bpy.context.active_object
    sphere.data.materials.append(node_material(bpy, "Hole", lambda tree: tree.nodes.new("ShaderNodeHoldout").outputs[0]))
    for obj in bpy.data.objects:
        if obj.stencil_passes.rig_kind == "REFLECTION":
            obj.visible_camera = False  # for Cycles: no ghosts beside the mirror
    _holes_as_cycles(bpy, scene, tmp_path, lambda obj: True)

    def mixed(tree):
        mix = tree.nodes.new("ShaderNodeMixShader")
        tree.links.new(tree.nodes.new("ShaderNodeHoldout").outputs[0], mix.inputs[1])
        tree.links.new(tree.nodes.new("ShaderNodeBsdfDiffuse").outputs[0], mix.inputs[2])
        return mix.outputs[0]

    warnings: list[str] = []
    material = ext("addon.blender_scene")._material(node_material(bpy, "Half hole", mixed), None, warnings)
    assert not material.holdout and any("Holdout" in w for w in warnings), warnings


def test_stencil_socket_id_mask_isolates_one_mirror_of_the_same_render(fresh, gpu_ready, tmp_path):
    """The engine's Stencil pass is a Render Layers socket: an ID Mask of index 2 on it
    keeps exactly mirror 2's pixels of the same F12 render."""
    bpy = fresh
    scene, _cube, _mirror = subdivided_cube_scene(bpy)
    bpy.ops.mesh.primitive_plane_add(size=1.0, location=(-1.6, 1.5, 1.6), rotation=(math.radians(90), 0, 0))
    second = bpy.context.active_object
    second.name = "Second"
    for obj in bpy.data.objects:
        obj.select_set(obj.name in ("Cube", "Second"))
    bpy.context.view_layer.objects.active = second
    assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    scene.render.engine = "STENCIL_PASSES"
    if hasattr(scene, "compositing_node_group"):  # Blender 5.0+
        tree = bpy.data.node_groups.new("Stencil Comp", "CompositorNodeTree")
        scene.compositing_node_group = tree
        tree.interface.new_socket("Image", in_out="OUTPUT", socket_type="NodeSocketColor")
        out_socket = tree.nodes.new("NodeGroupOutput").inputs[0]
    else:
        scene.use_nodes = True
        tree = scene.node_tree
        tree.nodes.clear()
        out_socket = tree.nodes.new("CompositorNodeComposite").inputs["Image"]
    layers = tree.nodes.new("CompositorNodeRLayers")
    assert "Stencil" in layers.outputs and "Shadow" in layers.outputs
    id_mask = tree.nodes.new("CompositorNodeIDMask")
    if "Index" in id_mask.inputs:
        id_mask.inputs["Index"].default_value = 2
    else:
        id_mask.index = 2
    tree.links.new(layers.outputs["Stencil"], id_mask.inputs[0])
    tree.links.new(id_mask.outputs[0], out_socket)
    settings = scene.render.image_settings
    settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(tmp_path / "comp_")
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(str(next(tmp_path.glob("comp_*.exr"))))
    kept = next(v for k, v in channels.items() if k.endswith("R")) > 0.5
    baked = ext("addon.bake").bake_frame(scene)
    mirrors = baked.mirrors
    assert sorted(mirrors) == ["Mirror", "Second"]
    assert (baked.mirror_mask == 2).sum() > 500 and (baked.mirror_mask == 1).sum() > 500
    assert np.array_equal(kept, baked.mirror_mask == 2)


def test_stencil_layer_of_a_render_region_is_the_mask_cut_where_blender_cuts(fresh, gpu_ready, tmp_path):
    """F12 into Blender's multilayer EXR with a Render Region through the middle of the
    mirror: the Stencil layer is the bake's mirror mask inside the region (cropped, or
    the full frame with zeros outside it), for mask pixels on both sides of its edges."""
    from test_bake import multilayer

    bpy = fresh
    scene, _cube, _mirror = subdivided_cube_scene(bpy)
    baked = ext("addon.bake").bake_frame(scene).mirror_mask
    height, width = baked.shape
    rows, cols = np.nonzero(baked)
    # A region whose left and bottom edges cut the mirror's mask in the middle.
    x_mid, y_mid = (cols.min() + cols.max()) // 2, (rows.min() + rows.max()) // 2
    r = scene.render
    r.engine = "STENCIL_PASSES"
    multilayer(scene)
    r.border_min_x, r.border_max_x = (x_mid + 0.5) / width, 1.0
    r.border_min_y, r.border_max_y = 0.0, (height - y_mid - 0.5) / height
    r.use_border = True
    x0, y0, w, h = ext("addon.engine").border_region(r, width, height)
    inside = baked[height - y0 - h:height - y0, x0:x0 + w]
    assert 0 < (inside > 0).sum() < (baked > 0).sum()  # the region cuts the mask
    layer = scene.view_layers[0].name
    for crop in (True, False):
        r.use_border, r.use_crop_to_border = True, crop
        r.filepath = str(tmp_path / f"region{int(crop)}_")
        assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
        stencil = ext("addon.exr").read_channels(str(next(tmp_path.glob(f"region{int(crop)}_*.exr"))))[
            f"{layer}.Stencil.X"]
        if crop:
            assert np.array_equal(stencil, inside)
        else:
            expected = np.zeros_like(baked)
            expected[height - y0 - h:height - y0, x0:x0 + w] = inside
            assert np.array_equal(stencil, expected)
    # The next frame's smaller mirror: nothing of the last frame's mask is left in the layer.
    r.use_border = False
    bpy.data.objects["Mirror"].scale = (0.5, 0.5, 0.5)
    bpy.context.view_layer.update()
    smaller = ext("addon.bake").bake_frame(scene).mirror_mask
    assert 0 < (smaller > 0).sum() < (baked > 0).sum() / 2
    for k in range(2):  # (twice: the layer buffers are reused frame after frame)
        r.filepath = str(tmp_path / f"smaller{k}_")
        assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
        channels = ext("addon.exr").read_channels(str(next(tmp_path.glob(f"smaller{k}_*.exr"))))
        assert np.array_equal(channels[f"{layer}.Stencil.X"], smaller)
        assert not channels[f"{layer}.Shadow.X"].any()  # no receiver: nothing of the mirror's mask


def test_a_background_render_written_in_place_equals_the_merged_result(fresh, gpu_ready, tmp_path):
    """Background F12 writes the frame's own Render Result in place; the UI's way (a
    full-frame result merged into it) gives the same multilayer EXR, channel for channel:
    two view layers (the second with its own Z pass and per-pass snapshots, passes added
    during the render), a Render Region cropped and not, and a frame with no mirror in
    view (its Stencil all zero after a frame that had one)."""
    from test_bake import multilayer

    bpy = fresh
    scene, _cube, mirror = subdivided_cube_scene(bpy)
    engine = ext("addon.engine")
    r = scene.render
    r.engine = "STENCIL_PASSES"
    multilayer(scene)
    second = scene.view_layers.new("Second")
    second.use_pass_z = True
    second.stencil_passes.per_pass_snapshots = True
    r.border_min_x, r.border_max_x, r.border_min_y, r.border_max_y = 0.1, 0.9, 0.2, 0.95
    r.use_border = r.use_crop_to_border = True

    def render(name):
        r.filepath = str(tmp_path / f"{name}_")
        assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
        return ext("addon.exr").read_channels(str(next(tmp_path.glob(f"{name}_*.exr"))))

    try:
        for frame, (hidden, crop) in enumerate(((False, True), (True, True), (False, False))):
            mirror.hide_render, r.use_crop_to_border = hidden, crop
            engine.WRITE_IN_PLACE = True
            in_place = render(f"in_place{frame}")
            engine.WRITE_IN_PLACE = False
            merged = render(f"merged{frame}")
            assert sorted(in_place) == sorted(merged)
            snapshots = [k for k in in_place if k.startswith("Second.Pass")]
            assert "Second.Depth.Z" in in_place and (hidden or snapshots)
            for key, value in merged.items():
                assert np.array_equal(in_place[key], value, equal_nan=True), key
            stencil = in_place[f"{scene.view_layers[0].name}.Stencil.X"]
            x, y, w, h = engine.border_region(r, 192, 128)
            assert stencil.shape == ((h, w) if crop else (128, 192))
            assert (stencil.any() if not hidden else not stencil.any())
            alpha = in_place["Second.Combined.A"]
            inside = alpha[128 - y - h:128 - y, x:x + w] if not crop else alpha
            assert inside.min() == 1.0 and (crop or alpha.sum() == w * h)  # the region's pixels, all written
    finally:
        engine.WRITE_IN_PLACE = True


def test_per_pass_snapshots_are_an_opt_in_of_the_view_layer(fresh, gpu_ready, tmp_path):
    bpy = fresh
    scene, _cube, _mirror = subdivided_cube_scene(bpy)
    scene.render.engine = "STENCIL_PASSES"
    settings = scene.render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "MULTI_LAYER_IMAGE"
    settings.file_format = "OPEN_EXR_MULTILAYER"
    scene.render.filepath = str(tmp_path / "plain_")
    bpy.ops.render.render(write_still=True)
    plain = ext("addon.exr").read_channels(str(next(tmp_path.glob("plain_*.exr"))))
    assert not [k for k in plain if ".Pass" in k]
    scene.view_layers[0].stencil_passes.per_pass_snapshots = True
    scene.render.filepath = str(tmp_path / "snap_")
    bpy.ops.render.render(write_still=True)
    snap = ext("addon.exr").read_channels(str(next(tmp_path.glob("snap_*.exr"))))
    baked = ext("addon.bake").bake_frame(scene, per_pass=True)
    layer = scene.view_layers[0].name
    names = [ext("addon.bake").pass_layer_name(i, p) for i, p, *_ in baked.per_pass]
    assert len(names) == len(baked.passes) >= 6
    for (_i, _p, color, _depth, stencil), name in zip(baked.per_pass, names, strict=True):
        assert np.array_equal(snap[f"{layer}.{name}.R"], color[..., 0]), name
        assert np.array_equal(snap[f"{layer}.{name}_Stencil.X"], stencil.astype(np.float32)), name
    mark = next(n for (i, p, *_), n in zip(baked.per_pass, names, strict=True) if str(p.kind) == "mark")
    assert snap[f"{layer}.{mark}_Stencil.X"].max() >= 1  # the mirror's marked pixels


def test_no_user_setting_changes_during_a_render(room):
    """Objects hidden in the viewport (eye, monitor, a disabled collection) render; the
    render reads them from its own depsgraph: no flag is flipped and set back (no
    viewport update at all during the bake)."""
    bpy = room
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    objs = bpy.data.objects
    objs["Suzanne"].hide_set(True)
    objs["Cube"].hide_viewport = True
    seen = []

    generated = {o.name for o in objs if o.stencil_passes.rig_kind != "NONE"} | {
        c.name for c in bpy.data.collections if c.get("stencil_passes_group")} | {"Mirror Mirror"}

    def watch(_scene, depsgraph):
        # (The bake switches the scene's render engine: Blender then re-evaluates what
        # follows the scene's active camera, the reflections' render-only portal. Those
        # are the rig's own objects; no object of the user's may be touched.)
        if depsgraph.mode == "VIEWPORT":
            seen.extend(u.id.name for u in depsgraph.updates if isinstance(u.id, (bpy.types.Object,
                                                                                 bpy.types.Collection))
                        and u.id.name not in generated)

    bpy.context.view_layer.update()
    bpy.app.handlers.depsgraph_update_post.append(watch)
    try:
        baked = ext("addon.bake").bake_frame(bpy.context.scene)
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(watch)
    assert seen == []
    assert objs["Suzanne"].hide_get() and objs["Cube"].hide_viewport
    red = np.all(np.abs(baked.color[..., :3] - (1, 0, 0)) < 1e-3, axis=2)
    assert red.sum() > 200 and red[baked.mirror_mask == 1].sum() > 20  # Suzanne, and in the mirror


def test_a_bake_in_a_cycles_scene_renders_through_the_engine_and_keeps_the_setting(room, tmp_path):
    bpy = room
    add_mirror(bpy, "Mirror", "Suzanne")
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    baked = ext("addon.bake").bake_frame(scene, executor="REFERENCE")
    assert scene.render.engine == "CYCLES" and (baked.mirror_mask == 1).sum() > 1000
    # After a resolution change (today: TypeError after the EXR was written).
    path = str(tmp_path / "m_####.exr")
    assert bpy.ops.stencil_passes.bake_mask(filepath=path) == {"FINISHED"}
    scene.render.resolution_x, scene.render.resolution_y = 96, 50
    assert bpy.ops.stencil_passes.bake_mask(filepath=path) == {"FINISHED"}
    image = bpy.data.images["Stencil Mask"]
    assert tuple(image.size) == (96, 50)
    written = tmp_path / "m_0001.exr"
    mask = ext("addon.exr").read_frame(str(written)).stencil
    assert mask.shape == (50, 96)
    # Readable by the farm's other machines: the umask decides, as for Blender's files.
    umask = ext("addon.exr").current_umask()
    assert os.stat(written).st_mode & 0o777 == 0o666 & ~umask
    # Every rule of Blender's paths: the last # run only, ~ expanded.
    scene.frame_current = 7
    bake = ext("addon.bake")
    assert bake.frame_path(str(tmp_path / "a_##_b_###.exr"), scene) == str(tmp_path / "a_##_b_007.exr")
    assert bake.frame_path("~/m_#.exr", scene) == os.path.expanduser("~/m_7.exr")
    with pytest.raises(bake.SceneError, match=r"does not end in \.exr"):
        bake.frame_path(str(tmp_path / "m.png"), scene)


def test_f12_errors_go_through_blenders_render_error_path(room, tmp_path):
    bpy = room
    add_mirror(bpy, "Mirror", "Suzanne")
    scene = bpy.context.scene
    scene.render.engine = "STENCIL_PASSES"
    scene.render.filepath = str(tmp_path / "f_")
    mirror = bpy.data.objects["Mirror"]
    mirror.data.vertices[0].co.z += 0.01
    with reported(match=r"Mirror 'Mirror' is not planar: .* mm off"):
        bpy.ops.render.render(write_still=True)
    assert not os.listdir(tmp_path)
    mirror.data.vertices[0].co.z -= 0.01
    scene.render.resolution_x = 20000
    with reported(match="exceeds the GPU's maximum texture size"):
        bpy.ops.render.render(write_still=True)
    assert not os.listdir(tmp_path)


def test_an_internal_error_is_reported_and_writes_no_file(room, tmp_path, monkeypatch):
    """A bug of ours during F12 (here an error raised inside the frame) goes through
    Blender's render error path too, naming itself; Blender writes no file (it crashed
    writing an EXR of the empty result when the error left render()), and the next
    frame renders."""
    bpy = room
    scene = bpy.context.scene
    scene.render.engine = "STENCIL_PASSES"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.filepath = str(tmp_path / "f_")
    engine = ext("addon.engine")
    run_frame = engine.run_frame

    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(engine, "run_frame", broken)
    with reported(match=r"internal error \(ZeroDivisionError: a bug\); nothing was written"):
        bpy.ops.render.render(write_still=True)
    assert not os.listdir(tmp_path)
    monkeypatch.setattr(engine, "run_frame", run_frame)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    assert len(os.listdir(tmp_path)) == 1


def test_rendered_shading_texture_is_the_frame_without_a_read_back(room):
    """Rendered shading (view_draw) draws the device's own colour target: for the
    camera's matrices it holds the bake's colour; a redraw with nothing changed renders
    nothing (the same texture, no pass run)."""
    bpy = room
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    scene = bpy.context.scene
    viewport, runtime = ext("addon.viewport"), ext("addon.runtime")
    depsgraph = bpy.context.evaluated_depsgraph_get()
    cam = scene.camera
    w, h = scene.render.resolution_x, scene.render.resolution_y
    proj = cam.calc_matrix_camera(depsgraph, x=w, y=h)
    texture = viewport.rendered_texture(depsgraph, cam.matrix_world.inverted(), proj, w, h, slot=1)
    device = runtime.pooled_device(w, h, context="draw")
    assert texture is device.color_texture
    shown = np.array(texture.read().to_list(), dtype=np.float32).reshape(h, w, 4)
    baked = ext("addon.bake").bake_frame(scene)
    assert np.mean(np.abs(shown - baked.color).max(axis=2) < 1e-5) > 0.999
    draws = device.draws if hasattr(device, "draws") else None
    again = viewport.rendered_texture(depsgraph, cam.matrix_world.inverted(), proj, w, h, slot=1)
    assert again is texture and (draws is None or device.draws == draws)
