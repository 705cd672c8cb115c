"""Pass sequences on the reference device: the mirror and shadow effects and the §2
improvements, each checked against numbers derived from the geometry."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.matrices import plane_from_point_normal, reflection_matrix
from addon.core.passes import (
    LEVEL_MASK,
    ClearPass,
    DrawPass,
    MirrorSpec,
    ReceiverSpec,
    SequenceOptions,
    look_at,
    perspective_projection,
    run_passes,
    scissor_pixels,
    screen_footprint,
    stencil_passes,
)
from addon.core.primitives import box, classic_scene, quad
from addon.core.raster import ReferenceDevice
from addon.core.shading import Camera, Light, Material, MeshData, SceneData

W, H = 160, 120
FLAT = Material((0.5, 0.5, 0.5, 1.0), 0.0, 1.0)


def flat(color):
    return Material((*color, 1.0), 0.0, 1.0)


def project(scene: SceneData, point) -> tuple[int, int]:
    clip = scene.camera.view_projection @ np.array([*point, 1.0])
    ndc = clip[:3] / clip[3]
    return int((ndc[0] + 1) / 2 * W), int((1 - ndc[1]) / 2 * H)


def make_scene(meshes, lights, eye=(0, -6, 2), target=(0, 0, 1), ambient=(1.0, 1.0, 1.0)):
    cam = Camera(look_at(eye, target), perspective_projection(np.radians(60), W / H, 0.1, 50))
    return SceneData({m.name: m for m in meshes}, lights, cam, ambient, (0, 0, 0, 1))


def render(scene, passes):
    dev = ReferenceDevice(W, H)
    run_passes(dev, scene, passes)
    return dev


# With ambient 1 and no lights, a flat material shows exactly its base colour.
UNLIT: list[Light] = []


def mirror_setup(cube_y=-1.0):
    floor = MeshData("floor", quad((-3, -3, 0), (6, 0, 0), (0, 6, 0)), material=flat((0.2, 0.2, 0.2)))
    mirror = MeshData("mirror", quad((-2, 1, 0.2), (4, 0, 0), (0, 0, 2.5)), material=flat((0.0, 0.0, 1.0)))
    cube = MeshData("cube", box((0.8, cube_y, 1.0), (0.4, 0.4, 0.4)), material=flat((1.0, 0.0, 0.0)))
    scene = make_scene([floor, mirror, cube], UNLIT)
    # Quad (corner, +x, +z) has normal x × z = -y: it faces the camera.
    spec = MirrorSpec("mirror", plane_from_point_normal((0, 1, 0), (0, -1, 0)), 0.25)
    return scene, spec


def test_mirror_shows_the_reflection_where_the_mirror_is_visible():
    scene, spec = mirror_setup()
    passes = stencil_passes(scene, ("floor", "cube"), [spec])
    labels = [p.label for p in passes]
    assert labels[:2] == ["clear", "opaque"]
    assert labels[2:] == ["mirror mark mirror", "mirror reset depth mirror", "reflect mirror",
                          "mirror surface mirror", "mirror unwind mirror"]
    dev = render(scene, passes)
    # The cube at y=-1 reflects to y=3 (mirror plane y=1): its image centre projects here.
    image = reflection_matrix(spec.plane) @ np.array([0.8, -1.0, 1.0, 1.0])
    assert np.allclose(image[:3], [0.8, 3.0, 1.0])
    x, y = project(scene, image[:3])
    # Mirror surface blended at alpha 0.25 over the red reflection.
    assert np.allclose(dev.color[y, x, :3], [0.75, 0.0, 0.25], atol=1e-5)
    # The real cube in front keeps its colour.
    rx, ry = project(scene, (0.8, -1.0, 1.0))
    assert np.allclose(dev.color[ry, rx, :3], [1.0, 0.0, 0.0])
    # The stencil level is back to 0 everywhere after the sequence.
    assert not (dev.stencil & LEVEL_MASK).any()


def test_mirror_mark_covers_exactly_the_visible_mirror_pixels():
    scene, spec = mirror_setup()
    passes = stencil_passes(scene, ("floor", "cube"), [spec])
    dev = ReferenceDevice(W, H)
    run_passes(dev, scene, passes[:3])  # up to and including the mark
    # Independently: draw the scene, then the mirror alone with LESS depth into a fresh device.
    only = ReferenceDevice(W, H)
    run_passes(only, scene, [ClearPass("c", color=(0, 0, 0, 1)), passes[1]])
    before = only.color.copy()
    mirror_opaque = DrawPass("m", ("mirror",), passes[1].pso)
    run_passes(only, scene, [mirror_opaque])
    visible = np.any(only.color != before, axis=2)
    assert int((dev.stencil == 1).sum()) == int(visible.sum()) > 500


def test_objects_behind_the_mirror_do_not_show_in_it():
    scene, spec = mirror_setup(cube_y=2.0)  # the cube is behind the mirror plane
    image = reflection_matrix(spec.plane) @ np.array([0.8, 2.0, 1.0, 1.0])  # at y = 0
    x, y = project(scene, image[:3])
    clipped = render(scene, stencil_passes(scene, ("floor", "cube"), [spec]))
    assert clipped.color[y, x, 0] < 1e-6  # no red: mirror over the reflected floor only
    classic = SequenceOptions(clip_at_mirror=False)
    unclipped = render(scene, stencil_passes(scene, ("floor", "cube"), [spec], options=classic))
    assert unclipped.color[y, x, 0] > 0.5  # the textbook demo shows it


SKY = (0.5, 0.5, 1.0, 1.0)


def shadow_setup(light_dir=(1.0, -0.3, 1.0), caster_center=(0.0, 0.0, 1.0), size=0.8, floor_half=3.0):
    floor = MeshData("floor", quad((-floor_half, -floor_half, 0), (2 * floor_half, 0, 0), (0, 2 * floor_half, 0)),
                     material=flat((0.8, 0.8, 0.8)))
    caster = MeshData("caster", box(caster_center, (size, size, size)), material=flat((0.1, 0.9, 0.1)))
    lights = [Light("sun", "SUN", (*light_dir, 0.0), intensity=0.0)]
    scene = make_scene([floor, caster], lights, eye=(0, -4.5, 4), target=(0, 0, 0))
    scene.background = SKY
    recv = ReceiverSpec("floor", plane_from_point_normal((0, 0, 0), (0, 0, 1)))
    return scene, recv


def regions(scene):
    """Floor, caster and sky pixels of the scene rendered without shadows."""
    plain = render(scene, stencil_passes(scene, ("floor", "caster")))
    floor = np.isclose(plain.color[..., 0], 0.8)
    caster = np.isclose(plain.color[..., 1], 0.9)
    sky = np.all(plain.color == SKY, axis=2)
    assert (floor | caster | sky).all()
    return floor, caster, sky


def test_shadow_blends_each_pixel_once():
    scene, recv = shadow_setup()
    floor, _, _ = regions(scene)
    passes = stencil_passes(scene, ("floor", "caster"), casters=("caster",), receivers=[recv])
    red = render(scene, passes).color[..., 0]
    assert np.isclose(red[floor], 0.4, atol=1e-6).sum() > 200          # 0.8 * (1 - 0.5)
    assert np.all(np.isclose(red[floor], 0.8) | np.isclose(red[floor], 0.4, atol=1e-6))
    # The same shadow draw without its stencil test darkens overlaps more than once:
    # the 12 triangles of the box overlap when flattened.
    shadow = next(p for p in passes if p.label == "shadow sun/floor")
    from dataclasses import replace

    from addon.core.raster import PipelineState
    bare = replace(shadow, pso=PipelineState(replace(shadow.pso.depth_stencil, stencil_enable=False),
                                             shadow.pso.blend, shadow.pso.rasterizer))
    doubled = render(scene, [p if p is not shadow else bare for p in passes]).color[..., 0]
    assert np.any(doubled[floor] < 0.39)


def test_shadow_is_confined_to_its_receiver():
    # A caster near the floor's edge, light low: part of the shadow falls past the edge.
    scene, recv = shadow_setup(light_dir=(-1.0, 0.0, 1.0), caster_center=(1.2, 0.0, 0.8), floor_half=2.0)
    floor, _, sky = regions(scene)
    geo = ("floor", "caster")
    confined = render(scene, stencil_passes(scene, geo, casters=("caster",), receivers=[recv]))
    free = render(scene, stencil_passes(scene, geo, casters=("caster",), receivers=[recv],
                                        options=SequenceOptions(confine_to_receiver=False)))
    assert np.all(confined.color[sky] == SKY)                        # no shadow in the air
    assert np.isclose(confined.color[floor][:, 0], 0.4).sum() > 50   # but on the floor
    in_air = np.isclose(free.color[sky][:, 0], 0.25)                 # sky 0.5 * (1 - 0.5)
    assert in_air.sum() > 20                                         # the textbook shadow hangs in the air
    textbook = next(p for p in stencil_passes(scene, geo, casters=("caster",), receivers=[recv],
                                              options=SequenceOptions.classic()) if p.label == "shadow sun/floor")
    face = textbook.pso.depth_stencil.front_face
    assert (face.stencil_func.name, face.stencil_pass_op.name, textbook.stencil_ref) == ("EQUAL", "INCR", 0)


def test_no_anti_shadows():
    # Light below the floor: no shadow pass at all, nothing darkened.
    scene, recv = shadow_setup(light_dir=(0.2, 0.1, -1.0))
    passes = stencil_passes(scene, ("floor", "caster"), casters=("caster",), receivers=[recv])
    assert not any(p.label.startswith("shadow") for p in passes)
    assert not np.any(np.isclose(render(scene, passes).color[..., 0], 0.4))
    # A caster half below the floor casts exactly what its upper half casts.
    low, recv = shadow_setup(caster_center=(0.0, 0.0, 0.0), size=1.0)
    half, _ = shadow_setup()
    half.meshes["caster"] = MeshData("caster", box((0, 0, 0.25), (1.0, 1.0, 0.5)), material=flat((0.1, 0.9, 0.1)))
    a = render(low, stencil_passes(low, ("floor",), casters=("caster",), receivers=[recv])).color[..., 0]
    b = render(half, stencil_passes(half, ("floor",), casters=("caster",), receivers=[recv])).color[..., 0]
    assert np.isclose(a, 0.4).sum() > 100
    assert np.array_equal(np.isclose(a, 0.4), np.isclose(b, 0.4))
    # Without the option the buried half casts too (the shadow is larger).
    c = render(low, stencil_passes(low, ("floor",), casters=("caster",), receivers=[recv],
                                   options=SequenceOptions(no_anti_shadows=False))).color[..., 0]
    assert np.isclose(c, 0.4).sum() > np.isclose(a, 0.4).sum()


def test_one_shadow_per_light_each_blended_once():
    scene, recv = shadow_setup()
    scene.lights.append(Light("sun2", "SUN", (0.8, 0.4, 1.0, 0.0), intensity=0.0))
    floor, _, _ = regions(scene)
    dev = render(scene, stencil_passes(scene, ("floor", "caster"), casters=("caster",), receivers=[recv]))
    red = dev.color[..., 0][floor]
    one, both = np.isclose(red, 0.4, atol=1e-6), np.isclose(red, 0.2, atol=1e-6)
    assert one.sum() > 50 and both.sum() > 50                       # 0.8 * 0.5 and 0.8 * 0.5 * 0.5
    assert np.all(one | both | np.isclose(red, 0.8))


def test_shadows_seen_in_mirrors_and_point_lights():
    w, h = 320, 240
    scene, geo, mirrors, casters, receivers = classic_scene(w, h, 16, 8)
    passes = stencil_passes(scene, geo, mirrors, casters, receivers)
    assert "shadow sun/floor@L1" in [p.label for p in passes]
    no_inner = stencil_passes(scene, geo, mirrors, casters, receivers, SequenceOptions(shadows_in_mirrors=False))
    a, b = ReferenceDevice(w, h), ReferenceDevice(w, h)
    run_passes(a, scene, passes)
    run_passes(b, scene, no_inner)
    assert np.any(np.abs(a.color - b.color) > 1e-3, axis=2).sum() > 10  # the reflected shadow
    # A point light straight above the object puts the shadow straight below it.
    scene.lights[:] = [Light("bulb", "POINT", (0.3, 0.0, 3.0, 1.0), intensity=0.0)]
    dev = ReferenceDevice(w, h)
    run_passes(dev, scene, stencil_passes(scene, geo, (), casters, receivers))
    clip = scene.camera.view_projection @ np.array([0.3 + 0.45, 0.0, 0.0, 1.0])  # beside the pedestal
    x, y = int((clip[0] / clip[3] + 1) / 2 * w), int((1 - clip[1] / clip[3]) / 2 * h)
    lit = np.asarray(scene.meshes["floor"].material.base_color[:3]) * np.asarray(scene.ambient)
    assert np.allclose(dev.color[y, x, :3], lit * 0.5, atol=1e-5)


def test_recursive_mirrors_count_levels():
    # Two parallel mirrors facing each other, the camera between them looking at one.
    floor = MeshData("floor", quad((-3, -4, 0), (6, 0, 0), (0, 8, 0)), material=flat((0.3, 0.3, 0.3)))
    front = MeshData("front", quad((-2, 2, 0.2), (4, 0, 0), (0, 0, 2.5)), material=flat((0, 0, 1)))
    back = MeshData("back", quad((2, -3, 0.2), (-4, 0, 0), (0, 0, 2.5)), material=flat((0, 1, 0)))
    scene = make_scene([floor, front, back], UNLIT, eye=(0.5, -1.0, 1.2), target=(0.2, 2, 1.1))
    specs = [MirrorSpec("front", plane_from_point_normal((0, 2, 0), (0, -1, 0))),
             MirrorSpec("back", plane_from_point_normal((0, -3, 0), (0, 1, 0)))]
    levels_seen = set()

    def spy(i, p, dev):
        levels_seen.update(np.unique(dev.stencil & LEVEL_MASK).tolist())

    # A mirror at the depth limit is marked and isolated too (one level more), only
    # without a reflection in it.
    for depth, top in ((1, 2), (2, 3), (3, 4)):
        levels_seen.clear()
        passes = stencil_passes(scene, ("floor",), specs, options=SequenceOptions(mirror_depth=depth))
        dev = ReferenceDevice(W, H)
        run_passes(dev, scene, passes, spy)
        assert max(levels_seen) == top
        assert not (dev.stencil & LEVEL_MASK).any()
    with pytest.raises(ValueError):
        SequenceOptions(mirror_depth=4)


def test_closed_casters_cull_without_changing_a_pixel():
    from dataclasses import replace

    from addon.core.raster import CullMode

    scene, geo, mirrors, casters, receivers = classic_scene(W, H, 24, 12)
    assert scene.meshes["object"].closed
    culled_seq = stencil_passes(scene, geo, mirrors, casters, receivers)
    shadow = next(p for p in culled_seq if p.label == "shadow sun/floor")
    assert shadow.pso.rasterizer.cull_mode == CullMode.BACK
    culled = render(scene, culled_seq)
    scene.meshes["object"] = replace(scene.meshes["object"], closed=False)
    full_seq = stencil_passes(scene, geo, mirrors, casters, receivers)
    assert next(p for p in full_seq if p.label == "shadow sun/floor").pso.rasterizer.cull_mode == CullMode.NONE
    full = render(scene, full_seq)
    assert np.array_equal(culled.stencil, full.stencil)
    assert np.array_equal(culled.color, full.color)
    assert culled.fragments < full.fragments  # and it did skip work


def test_shadow_scissor_changes_no_pixel_and_bounds_every_shadow():
    """Each shadow's mark, shadow and unmark are scissored to the screen box of the
    flattened casters: the same buffers as without, far fewer fragments, and every pixel
    the shadow darkens lies inside the box."""
    scene, geo, mirrors, casters, receivers = classic_scene(W, H, 24, 12)
    scissored_seq = stencil_passes(scene, geo, mirrors, casters, receivers)
    plain_seq = stencil_passes(scene, geo, mirrors, casters, receivers, SequenceOptions(scissor_shadows=False))
    shadow_passes = [p for p in scissored_seq if isinstance(p, DrawPass) and p.label.startswith("shadow")]
    assert len(shadow_passes) == 6 and all(p.scissor is not None for p in shadow_passes)
    assert all(p.scissor is None for p in plain_seq if isinstance(p, DrawPass))
    scissored, plain = render(scene, scissored_seq), render(scene, plain_seq)
    assert np.array_equal(scissored.stencil, plain.stencil)
    assert np.array_equal(scissored.color, plain.color)
    assert np.array_equal(scissored.depth_codes, plain.depth_codes)
    assert scissored.fragments < 0.8 * plain.fragments
    # The box is conservative: the real-world shadow darkens pixels only inside it.
    no_shadow = render(scene, [p for p in plain_seq if not (isinstance(p, DrawPass) and p.label == "shadow sun/floor")])
    darkened = np.argwhere(np.any(no_shadow.color != plain.color, axis=-1))
    assert darkened.size > 20
    left, top, right, bottom = scissor_pixels(next(p.scissor for p in shadow_passes if p.label == "shadow sun/floor"), W, H)
    assert (darkened[:, 0] >= top).all() and (darkened[:, 0] < bottom).all()
    assert (darkened[:, 1] >= left).all() and (darkened[:, 1] < right).all()
    assert (right - left) * (bottom - top) < 0.5 * W * H


def test_screen_footprint_is_none_behind_the_eye_and_empty_for_no_mesh():
    scene, *_ = classic_scene(W, H, 24, 12)
    behind = np.eye(4)
    behind[:3, 3] = 20 * scene.camera.view[2, :3]  # along the camera's backward axis: behind it
    assert screen_footprint(scene, ["object"], np.eye(4)) is not None
    assert screen_footprint(scene, ["object"], behind) is None
    assert screen_footprint(scene, []) == (0.0, 0.0, 0.0, 0.0)
    assert scissor_pixels(None, W, H) is None
    assert scissor_pixels((0.0, 0.0, 1.0, 1.0), W, H) == (0, 0, W, H)
    assert scissor_pixels((0.5, 0.25, 0.5, 0.25), W, H) == (W // 2 - 1, H // 4 - 1, W // 2 + 1, H // 4 + 1)


def test_two_sided_closed_meshes_are_culled_only_where_no_pixel_changes():
    """A two-sided material draws both sides, except a closed outward mesh seen from
    outside its box in an unclipped pass: there culling its back faces is proved not to
    change a pixel (checked here against drawing both sides), and it is skipped when the
    eye is inside or the winding is inward."""
    from dataclasses import replace as dc_replace

    from addon.core.passes import look_at, mesh_pso, opaque_pass, perspective_projection
    from addon.core.raster import CullMode

    two_sided = Material((0.6, 0.3, 0.2, 1.0), 0.0, 8.0, cull_backfaces=False)
    cube = MeshData("cube", box((0, 0, 0.5), (1, 1, 1)), material=two_sided, closed=True)
    inward = MeshData("inward", box((0, 0, 0.5), (1, 1, 1))[:, ::-1], material=two_sided, closed=True)
    lights = [Light("sun", "SUN", (0.3, -0.4, 0.87, 0.0))]

    def scene_from(eye, meshes):
        cam = Camera(look_at(eye, (0, 0, 0.5)), perspective_projection(1.0, 1.0, 0.05, 50.0))
        return SceneData({m.name: m for m in meshes}, lights, cam, (0.1, 0.1, 0.1))

    outside = scene_from((2.5, -3.0, 2.0), [cube])
    opaque = opaque_pass("opaque", ("cube",), cull=CullMode.BACK)
    assert mesh_pso(opaque, cube, outside).rasterizer.cull_mode == CullMode.BACK
    culled = run_passes(ReferenceDevice(48, 48), outside, [opaque])
    both = run_passes(ReferenceDevice(48, 48), outside,
                      [dc_replace(opaque, pso=dc_replace(opaque.pso, rasterizer=dc_replace(
                          opaque.pso.rasterizer, cull_mode=CullMode.NONE)))])
    assert np.array_equal(culled.color, both.color) and np.array_equal(culled.depth, both.depth)
    assert (culled.depth < 1).sum() > 150  # the cube covers ~180 pixels
    inside = scene_from((0.1, 0.1, 0.5), [cube])
    assert mesh_pso(opaque, cube, inside).rasterizer.cull_mode == CullMode.NONE
    assert (run_passes(ReferenceDevice(48, 48), inside, [opaque]).depth < 1).all()  # the walls around
    flipped = scene_from((2.5, -3.0, 2.0), [inward])
    assert mesh_pso(opaque_pass("opaque", ("inward",)), inward, flipped).rasterizer.cull_mode == CullMode.NONE
