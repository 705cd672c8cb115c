"""The mirror sequence where a mirror can be: isolated from what lies behind it, tested
against what is in front of it at the depth limit, one-sided, reflecting its own
sources or a rig's already reflected meshes; passes carry their identity as fields.
Reference device; every expected value comes from the geometry or the materials."""

from __future__ import annotations

import numpy as np

from addon.core.matrices import plane_from_point_normal, reflection_matrix
from addon.core.passes import (
    LEVEL_MASK,
    DrawPass,
    MirrorSpec,
    PassKind,
    ReceiverSpec,
    SequenceOptions,
    look_at,
    perspective_projection,
    run_passes,
    stencil_passes,
)
from addon.core.primitives import box, quad
from addon.core.raster import ReferenceDevice
from addon.core.shading import Camera, Light, Material, MeshData, SceneData

W, H = 160, 120
BACKGROUND = (0.0, 0.0, 0.0, 1.0)
MIRROR_PLANE = plane_from_point_normal((0, 1, 0), (0, -1, 0))  # faces the camera at y = -6


def flat(rgb):
    return Material((*rgb, 1.0), 0.0, 1.0)


def make_scene(meshes, eye=(0, -6, 2), target=(0, 0, 1), lights=()):
    cam = Camera(look_at(eye, target), perspective_projection(np.radians(60), W / H, 0.1, 50))
    return SceneData({m.name: m for m in meshes}, list(lights), cam, (1.0, 1.0, 1.0), BACKGROUND)


def project(scene, point):
    clip = scene.camera.view_projection @ np.array([*point, 1.0])
    ndc = clip[:3] / clip[3]
    return int((ndc[0] + 1) / 2 * W), int((1 - ndc[1]) / 2 * H)


def render(scene, passes, after=None):
    dev = ReferenceDevice(W, H)
    run_passes(dev, scene, passes, after)
    return dev


def reflected_mesh(mesh: MeshData, plane, name: str) -> MeshData:
    """What a rig builds: R · source, winding reversed so faces stay outward."""
    r = reflection_matrix(plane)
    t = mesh.triangles @ r[:3, :3].T + r[:3, 3]
    return MeshData(name, t[:, ::-1], material=mesh.material)


def room(cube_y=-1.0, wall=True, alpha=0.0):
    """Floor, a mirror at y = 1 (z 0.2..2.7), a red cube in front of it, and (optionally)
    a green wall at y = 1.5 right behind the mirror."""
    floor = MeshData("floor", quad((-3, -3, 0), (6, 0, 0), (0, 6, 0)), material=flat((0.2, 0.2, 0.2)))
    mirror = MeshData("mirror", quad((-2, 1, 0.2), (4, 0, 0), (0, 0, 2.5)), material=flat((0.0, 0.0, 1.0)))
    cube = MeshData("cube", box((0.8, cube_y, 1.0), (0.4, 0.4, 0.4)), material=flat((1.0, 0.0, 0.0)))
    meshes = [floor, mirror, cube]
    geometry = ["floor", "cube"]
    if wall:
        meshes.append(MeshData("wall", quad((-4, 1.5, 0), (8, 0, 0), (0, 0, 4)), material=flat((0.0, 1.0, 0.0))))
        geometry.append("wall")
    return make_scene(meshes), tuple(geometry), MirrorSpec("mirror", MIRROR_PLANE, alpha)


def test_what_lies_behind_the_mirror_never_shows_through_it():
    scene, geometry, spec = room(wall=True, alpha=0.0)
    # Top of the mirror, above the reflected horizon: the reflected world is empty there
    # (the wall is behind the mirror plane: clipped), so the clear colour shows.
    x, y = project(scene, (-1.5, 1.0, 2.6))
    dev = render(scene, stencil_passes(scene, geometry, [spec]))
    assert np.allclose(dev.color[y, x], BACKGROUND)  # not the green wall behind it
    # Where the reflection lands it shows at opacity 0 exactly.
    image = reflection_matrix(MIRROR_PLANE) @ np.array([0.8, -1.0, 1.0, 1.0])
    cx, cy = project(scene, image[:3])
    assert np.allclose(dev.color[cy, cx, :3], (1.0, 0.0, 0.0))
    # At opacity 0.3 the mirror blends over the clear colour there, still no green.
    spec03 = MirrorSpec("mirror", MIRROR_PLANE, 0.3)
    dev = render(scene, stencil_passes(scene, geometry, [spec03]))
    assert np.allclose(dev.color[y, x, :3], (0.0, 0.0, 0.3), atol=1e-6)
    # No mirror pixel anywhere is green (the wall is everywhere behind the mirror).
    marked = np.zeros((H, W), dtype=bool)

    def spy(i, p, d):
        if isinstance(p, DrawPass) and p.kind == PassKind.MARK:
            marked[:] |= (d.stencil & LEVEL_MASK) == 1

    dev = render(scene, stencil_passes(scene, geometry, [spec]), spy)
    assert marked.sum() > 2000
    inside = dev.color[marked]
    assert not np.any(inside[:, 1] > inside[:, 0] + 0.1)  # grey floor, red cube, never green


def test_a_mirror_at_the_depth_limit_stays_behind_objects_in_front_of_it():
    scene, geometry, spec = room(cube_y=-1.0, wall=False, alpha=0.3)
    x, y = project(scene, (0.8, -1.0, 1.0))  # the real cube, in front of the mirror
    for options in (SequenceOptions(mirror_depth=0), SequenceOptions(mirror_depth=0, reset_mirror_depth=False)):
        dev = render(scene, stencil_passes(scene, geometry, [spec], options=options))
        assert np.allclose(dev.color[y, x, :3], (1.0, 0.0, 0.0)), options
        # Beside it the bare mirror is blended over the clear colour (no reflection;
        # nothing is behind this mirror, so with or without the reset).
        mx, my = project(scene, (-1.5, 1.0, 2.6))
        assert np.allclose(dev.color[my, mx, :3], (0.0, 0.0, 0.3), atol=1e-6)
        assert not (dev.stencil & LEVEL_MASK).any()


def test_mirrors_reflect_on_their_front_side_only():
    floor = MeshData("floor", quad((-3, -3, 0), (6, 0, 6 * 0), (0, 6, 0)), material=flat((0.2, 0.2, 0.2)))
    mirror = MeshData("mirror", quad((-2, 1, 0.2), (4, 0, 0), (0, 0, 2.5)), material=flat((0.0, 0.0, 1.0)))
    cube = MeshData("cube", box((0.3, 3.0, 1.0), (0.4, 0.4, 0.4)), material=flat((1.0, 0.0, 0.0)))
    # The camera behind the mirror (y > 1) looking at its back; the cube behind the
    # camera side would reflect into view if the mirror were two-sided.
    scene = make_scene([floor, mirror, cube], eye=(0, 6, 2), target=(0, 0, 1))
    marks = []

    def spy(i, p, d):
        if isinstance(p, DrawPass) and p.kind == PassKind.MARK:
            marks.append(int(((d.stencil & LEVEL_MASK) == 1).sum()))

    one_sided = MirrorSpec("mirror", MIRROR_PLANE, 0.3)
    passes = stencil_passes(scene, ("floor", "cube"), [one_sided])
    assert [p.kind for p in passes if isinstance(p, DrawPass)] == [PassKind.OPAQUE, PassKind.SURFACE]
    dev = render(scene, passes, spy)
    assert marks == []
    x, y = project(scene, (-1.5, 1.0, 2.0))
    assert np.allclose(dev.color[y, x, :3], (0.0, 0.0, 1.0))  # its opaque back
    # The mark culls back faces even if the sequence were asked to mark it.
    two_sided = MirrorSpec("mirror", MIRROR_PLANE, 0.3, two_sided=True)
    dev = render(scene, stencil_passes(scene, ("floor", "cube"), [two_sided]), spy)
    assert marks and marks[0] > 2000
    image = reflection_matrix(MIRROR_PLANE) @ np.array([0.3, 3.0, 1.0, 1.0])
    cx, cy = project(scene, image[:3])
    assert np.allclose(dev.color[cy, cx, :3], (0.7, 0.0, 0.3), atol=1e-6)


def test_a_mirror_reflects_its_own_sources_only():
    scene, geometry, _ = room(wall=False, alpha=0.0)
    only_cube = MirrorSpec("mirror", MIRROR_PLANE, 0.0, sources=("cube",))
    everything = MirrorSpec("mirror", MIRROR_PLANE, 0.0)
    floor_image = reflection_matrix(MIRROR_PLANE) @ np.array([-1.5, -0.5, 0.0, 1.0])
    fx, fy = project(scene, floor_image[:3])
    a = render(scene, stencil_passes(scene, geometry, [everything]))
    b = render(scene, stencil_passes(scene, geometry, [only_cube]))
    assert np.allclose(a.color[fy, fx, :3], (0.2, 0.2, 0.2))  # the reflected floor
    assert np.allclose(b.color[fy, fx], BACKGROUND)           # not reflected
    cube_image = reflection_matrix(MIRROR_PLANE) @ np.array([0.8, -1.0, 1.0, 1.0])
    cx, cy = project(scene, cube_image[:3])
    assert np.allclose(b.color[cy, cx, :3], (1.0, 0.0, 0.0))


def rig_room():
    """The room plus a rig's reflections of floor and cube (already reflected meshes)."""
    scene, geometry, _ = room(wall=True, alpha=0.3)
    for name in ("floor", "cube"):
        scene.meshes[f"{name}_r"] = reflected_mesh(scene.meshes[name], MIRROR_PLANE, f"{name}_r")
    return scene, geometry


def test_rig_reflections_draw_as_the_computed_reflection():
    scene, geometry = rig_room()
    computed = MirrorSpec("mirror", MIRROR_PLANE, 0.3, sources=("floor", "cube"))
    rig = MirrorSpec("mirror", MIRROR_PLANE, 0.3, reflected=("floor_r", "cube_r"))
    rig_passes = stencil_passes(scene, geometry, [rig])
    reflect = [p for p in rig_passes if isinstance(p, DrawPass) and p.kind == PassKind.REFLECT]
    assert len(reflect) == 1 and reflect[0].geometry == ("floor_r", "cube_r") and reflect[0].matrix is None
    # Not inside-out: with back faces culled, the rig's meshes are front-facing as drawn.
    assert reflect[0].pso.rasterizer.front_counter_clockwise
    a = render(scene, stencil_passes(scene, geometry, [computed]))
    b = render(scene, rig_passes)
    assert np.mean(np.abs(a.color - b.color).max(axis=2) < 1e-5) > 0.999
    assert np.array_equal(a.stencil, b.stencil)
    # Hiding the rig's cube (dropping it from the rig) removes it from the mirror.
    c = render(scene, stencil_passes(scene, geometry, [MirrorSpec("mirror", MIRROR_PLANE, 0.3, reflected=("floor_r",))]))
    image = reflection_matrix(MIRROR_PLANE) @ np.array([0.8, -1.0, 1.0, 1.0])
    x, y = project(scene, image[:3])
    assert b.color[y, x, 0] > 0.6 and c.color[y, x, 0] < 0.2


def test_rig_reflections_are_clipped_at_the_mirror_plane():
    scene, geometry = rig_room()
    # A cube behind the mirror plane, and its rig reflection (in front of the mirror).
    scene.meshes["back"] = MeshData("back", box((0.8, 1.3, 1.0), (0.4, 0.4, 0.4)), material=flat((1.0, 1.0, 0.0)))
    scene.meshes["back_r"] = reflected_mesh(scene.meshes["back"], MIRROR_PLANE, "back_r")
    rig = MirrorSpec("mirror", MIRROR_PLANE, 0.0, reflected=("floor_r", "back_r"))
    image = reflection_matrix(MIRROR_PLANE) @ np.array([0.8, 1.3, 1.0, 1.0])
    x, y = project(scene, image[:3])
    on = render(scene, stencil_passes(scene, geometry, [rig]))
    off = render(scene, stencil_passes(scene, geometry, [rig], options=SequenceOptions(clip_at_mirror=False)))
    assert on.color[y, x, 2] < 1e-6 and on.color[y, x, 0] < 0.5   # not yellow
    assert np.allclose(off.color[y, x, :3], (1.0, 1.0, 0.0))


def test_shadows_seen_in_a_rig_mirror_use_its_reflected_receiver():
    scene, geometry = rig_room()
    scene.lights.append(Light("sun", "SUN", (1.0, -0.5, 0.7, 0.0), intensity=0.0))
    floor_plane = plane_from_point_normal((0, 0, 0), (0, 0, 1))
    receivers = [ReceiverSpec("floor", floor_plane)]
    rig = MirrorSpec("mirror", MIRROR_PLANE, 0.0, reflected=("floor_r", "cube_r"),
                     reflected_receivers={"floor": "floor_r"})
    computed = MirrorSpec("mirror", MIRROR_PLANE, 0.0, sources=("floor", "cube"))
    rig_passes = stencil_passes(scene, geometry, [rig], ("cube",), receivers)
    marks = [p for p in rig_passes if isinstance(p, DrawPass) and p.kind == PassKind.SHADOW_MARK]
    assert [(p.level, p.geometry, p.light, p.receiver, p.chain) for p in marks] == [
        (0, ("floor",), "sun", "floor", ()), (1, ("floor_r",), "sun", "floor", ("mirror",))]
    a = render(scene, stencil_passes(scene, geometry, [computed], ("cube",), receivers))
    b = render(scene, rig_passes)
    darkened = np.isclose(b.color[..., 0], 0.1, atol=1e-6)  # 0.2 floor at shadow alpha 0.5
    marked = np.zeros((H, W), dtype=bool)

    def spy(i, p, d):
        if isinstance(p, DrawPass) and p.kind == PassKind.MARK:
            marked[:] |= (d.stencil & LEVEL_MASK) == 1

    render(scene, rig_passes, spy)
    assert (darkened & ~marked).sum() > 30 and (darkened & marked).sum() > 10  # direct, and in the mirror
    assert np.mean(np.abs(a.color - b.color).max(axis=2) < 1e-5) > 0.999
    # A mirror that does not show the floor shows no shadow on it either.
    cube_only = MirrorSpec("mirror", MIRROR_PLANE, 0.0, reflected=("cube_r",))
    passes = stencil_passes(scene, geometry, [cube_only], ("cube",), receivers)
    assert all(p.level == 0 for p in passes if isinstance(p, DrawPass) and p.kind == PassKind.SHADOW)


def test_passes_carry_their_identity():
    scene, geometry = rig_room()
    scene.lights.append(Light("sun", "SUN", (0.2, -0.6, 1.0, 0.0), intensity=0.0))
    receivers = [ReceiverSpec("floor", plane_from_point_normal((0, 0, 0), (0, 0, 1)))]
    passes = stencil_passes(scene, geometry, [MirrorSpec("mirror", MIRROR_PLANE)], ("cube",), receivers)
    kinds = [(p.kind, p.level, p.chain) for p in passes]
    assert kinds[:2] == [(PassKind.CLEAR, 0, ()), (PassKind.OPAQUE, 0, ())]
    assert (PassKind.MARK, 0, ("mirror",)) in kinds and (PassKind.RESET, 1, ("mirror",)) in kinds
    assert (PassKind.REFLECT, 1, ("mirror",)) in kinds and (PassKind.UNWIND, 1, ("mirror",)) in kinds
    assert [p.light for p in passes if p.kind == PassKind.SHADOW] == ["sun", "sun"]
    assert {p.kind for p in passes} >= {PassKind.SHADOW_MARK, PassKind.SHADOW_UNMARK, PassKind.SURFACE}


def test_classic_is_the_books_draw_list_pass_for_pass(make_device):
    """SequenceOptions.classic(): Luna's StencilApp.cpp, every state pinned."""
    from addon.core.depth_stencil import ComparisonFunc as F
    from addon.core.depth_stencil import DepthWriteMask
    from addon.core.depth_stencil import StencilOp as Op
    from addon.core.matrices import shadow_matrix
    from addon.core.raster import Blend, CullMode

    scene, geometry, _ = room(wall=True, alpha=0.3)
    scene.lights.append(Light("sun", "SUN", (1.0, -0.5, 0.7, 0.0), intensity=0.0))
    floor_plane = plane_from_point_normal((0, 0, 0), (0, 0, 1))
    mirror = MirrorSpec("mirror", MIRROR_PLANE, 0.3, sources=("cube",))  # "reflect the skull only"
    options = SequenceOptions.classic()
    assert options.shadow_offset == 0.001 and options.book
    seq = stencil_passes(scene, geometry, [mirror], ("cube",), [ReceiverSpec("floor", floor_plane)], options)
    assert [p.kind for p in seq] == [PassKind.CLEAR, PassKind.OPAQUE, PassKind.MARK, PassKind.REFLECT,
                                     PassKind.SURFACE, PassKind.SHADOW]  # no reset, no unwind, shadow last
    _, opaque, mark, reflect, surface, shadow = seq

    def faces(p):
        ds = p.pso.depth_stencil
        assert ds.front_face == ds.back_face
        f = ds.front_face
        return (f.stencil_fail_op, f.stencil_depth_fail_op, f.stencil_pass_op, f.stencil_func)

    ds = opaque.pso.depth_stencil
    assert not ds.stencil_enable and (ds.depth_write_mask, ds.depth_func) == (DepthWriteMask.ALL, F.LESS)
    assert opaque.pso.rasterizer.cull_mode == CullMode.BACK
    ds = mark.pso.depth_stencil
    assert mark.pso.blend.render_target_write_mask == 0
    assert (ds.depth_enable, ds.depth_write_mask, ds.depth_func) == (True, DepthWriteMask.ZERO, F.LESS)
    assert ds.stencil_enable and (ds.stencil_read_mask, ds.stencil_write_mask) == (0xFF, 0xFF)
    assert faces(mark) == (Op.KEEP, Op.KEEP, Op.REPLACE, F.ALWAYS) and mark.stencil_ref == 1
    assert mark.pso.rasterizer.cull_mode == CullMode.BACK and mark.pso.rasterizer.front_counter_clockwise
    r = reflection_matrix(MIRROR_PLANE)
    ds = reflect.pso.depth_stencil
    assert reflect.geometry == ("cube",)
    assert faces(reflect) == (Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL) and reflect.stencil_ref == 1
    assert (ds.depth_enable, ds.depth_write_mask, ds.depth_func) == (True, DepthWriteMask.ALL, F.LESS)
    assert reflect.pso.rasterizer.cull_mode == CullMode.BACK
    assert not reflect.pso.rasterizer.front_counter_clockwise  # winding flipped
    assert np.allclose(reflect.matrix, r) and np.allclose(reflect.light_matrix, r) and reflect.clip_planes == ()
    blend = surface.pso.blend
    assert (blend.blend_enable, blend.src_blend, blend.dest_blend) == (True, Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA)
    assert (blend.src_blend_alpha, blend.dest_blend_alpha) == (Blend.ONE, Blend.ZERO)
    ds = surface.pso.depth_stencil
    assert not ds.stencil_enable and (ds.depth_write_mask, ds.depth_func) == (DepthWriteMask.ALL, F.LESS)
    assert surface.pso.rasterizer.cull_mode == CullMode.BACK and surface.alpha == 0.3
    ds = shadow.pso.depth_stencil
    assert faces(shadow) == (Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL) and shadow.stencil_ref == 0
    assert (ds.depth_write_mask, ds.depth_func) == (DepthWriteMask.ALL, F.LESS)
    assert shadow.pso.blend == blend and shadow.pso.rasterizer.cull_mode == CullMode.BACK
    lift = np.eye(4)
    lift[2, 3] = 0.001  # after the projection
    assert np.allclose(shadow.matrix, lift @ shadow_matrix(floor_plane, (1.0, -0.5, 0.7, 0.0)))
    # What the book leaves in the stencil: 1 on the visible mirror and on the shadow.
    dev = make_device(W, H)
    marked = np.zeros((H, W), dtype=bool)

    def spy(i, p, d):
        if p.kind == PassKind.MARK:
            marked[:] = d.stencil == 1

    run_passes(dev, scene, seq, spy)
    shadowed = np.isclose(dev.color[..., 0], 0.1, atol=1e-3) & ~marked  # grey 0.2 floor at alpha 0.5
    assert marked.sum() > 2000 and shadowed.sum() > 30
    assert set(np.unique(dev.stencil)) == {0, 1}
    assert np.array_equal(dev.stencil == 1, marked | shadowed)


def test_light_removed_shadows_shade_without_the_light(make_device):
    """ReceiverSpec(model="LIGHT_REMOVED"): a pixel in light A's shadow is exactly what
    the scene shows without light A (no highlight of A there); in both shadows only the
    ambient is left; elsewhere nothing changes. Same on both devices."""
    floor = MeshData("floor", quad((-3, -3, 0), (6, 0, 0), (0, 6, 0)),
                     material=Material((0.6, 0.6, 0.6, 1.0), 0.8, 16.0))
    cube = MeshData("cube", box((0.0, 0.0, 1.0), (0.6, 0.6, 0.6)), material=flat((0.9, 0.1, 0.1)))
    sun_a = Light("A", "SUN", (0.7, 0.3, 1.0, 0.0), intensity=0.5)
    sun_b = Light("B", "SUN", (0.3, 0.7, 1.0, 0.0), intensity=0.4)
    cam = Camera(look_at((0, -6, 5), (0, 0, 0)), perspective_projection(np.radians(60), W / H, 0.1, 50))
    scene = SceneData({"floor": floor, "cube": cube}, [sun_a, sun_b], cam, (0.2, 0.2, 0.2), BACKGROUND)
    plane = plane_from_point_normal((0, 0, 0), (0, 0, 1))
    removed = ReceiverSpec("floor", plane, model="LIGHT_REMOVED")
    geometry = ("floor", "cube")

    def draw(lights, receivers, casters=("cube",)):
        s = SceneData(scene.meshes, lights, cam, scene.ambient, BACKGROUND)
        dev = make_device(W, H)
        bits = np.zeros((H, W), dtype=np.uint8)

        def spy(i, p, d):
            if p.kind == PassKind.SHADOW:
                bits[:] |= np.where(d.stencil & 0x80, 1 if p.light == "A" else 2, 0).astype(np.uint8)

        run_passes(dev, s, stencil_passes(s, geometry, (), casters, receivers), spy)
        return dev.color.copy(), bits

    got, bits = draw([sun_a, sun_b], [removed])
    only_b, _ = draw([sun_b], [])
    only_a, _ = draw([sun_a], [])
    ambient, _ = draw([], [])
    full, _ = draw([sun_a, sun_b], [])
    cube_px = np.all(np.abs(full[..., :3] - got[..., :3]) < 1e-5, axis=2) & (bits == 0)
    assert (bits == 1).sum() > 30 and (bits == 2).sum() > 30 and (bits == 3).sum() > 10
    for value, reference in ((1, only_b), (2, only_a), (3, ambient)):
        px = bits == value
        assert np.abs(got[px][:, :3] - reference[px][:, :3]).max() < 1e-5, value
    assert cube_px.sum() > 0.9 * (bits == 0).sum()
    assert np.abs(got[bits == 0] - full[bits == 0]).max() < 1e-5
    # The passes carry what they do.
    seq = stencil_passes(scene, geometry, (), ("cube",), [removed])
    unlight = [p for p in seq if p.kind == PassKind.UNLIGHT]
    assert [(p.lights, p.ambient, p.receiver) for p in unlight] == [(("A",), False, "floor"), (("B",), False, "floor")]
    assert all(p.pso.blend.render_target_write_mask == 0 for p in seq if p.kind == PassKind.SHADOW)


def test_a_spots_shadow_lies_inside_its_cone_faded_like_its_light(make_device):
    """Classic model: a spot's shadow darkens by alpha · falloff(p) (0 outside the cone,
    so no fragment, no stencil bit there). Numbers from spot_falloff at pixel centres."""
    from addon.core.passes import spot_falloff

    floor = MeshData("floor", quad((-4, -4, 0), (8, 0, 0), (0, 8, 0)), material=flat((0.8, 0.8, 0.8)))
    # A long thin bar under the spot: its shadow, three times as wide, runs out of the cone.
    slab = MeshData("slab", box((0.0, 0.0, 2.0), (0.3, 6.0, 0.1)), material=flat((0.2, 0.2, 0.9)))
    spot = Light("spot", "SPOT", (0.0, 0.0, 3.0, 1.0), intensity=0.0, direction=(0.0, 0.0, -1.0),
                 spot_size=np.radians(90), spot_blend=0.5)
    cam = Camera(look_at((0, -0.01, 9), (0, 0, 0)), perspective_projection(np.radians(60), W / H, 0.1, 50))
    scene = SceneData({"floor": floor, "slab": slab}, [spot], cam, (1.0, 1.0, 1.0), BACKGROUND)
    receivers = [ReceiverSpec("floor", plane_from_point_normal((0, 0, 0), (0, 0, 1)))]
    seq = stencil_passes(scene, ("floor", "slab"), (), ("slab",), receivers)
    shadow = next(p for p in seq if p.kind == PassKind.SHADOW)
    assert shadow.attenuate and shadow.lights == ("spot",)
    dev = make_device(W, H)
    shadowed = np.zeros((H, W), dtype=bool)

    def spy(i, p, d):
        if p.kind == PassKind.SHADOW:
            shadowed[:] = (d.stencil & 0x80) != 0

    run_passes(dev, scene, seq, spy)
    from d3d_rules import ground_under_pixels

    ground = ground_under_pixels(cam.view_projection, W, H)  # the floor is z = 0
    f = spot_falloff(spot, ground)
    floor_visible = np.abs(dev.color[..., 2] - dev.color[..., 0]) < 1e-6  # grey, not the blue slab
    inside = floor_visible & shadowed
    assert inside.sum() > 200 and (f[floor_visible] == 0).sum() > 200
    assert not (shadowed & floor_visible & (f == 0)).any()          # nothing outside the cone
    expected = 0.8 * (1 - 0.5 * f)
    err = np.abs(dev.color[..., 0] - expected)[inside]
    assert np.quantile(err, 0.99) < 2e-3 and err.max() < 2e-2       # faded like the light


def test_a_depth_bias_can_replace_the_shadow_lift(make_device):
    """SequenceOptions.shadow_depth_bias: a shadow drawn on the receiver plane itself
    (no lift) is at the mercy of rounding against the receiver's depth; a D3D12 depth
    bias decides it: pushed away (positive) it is hidden, pulled toward the eye
    (negative) it is the same shadow the 2 mm lift gives."""
    floor = MeshData("floor", quad((-3, -3, 0), (6, 0, 0), (0, 6, 0)), material=flat((0.8, 0.8, 0.8)))
    cube = MeshData("cube", box((0.0, 0.0, 1.0), (0.8, 0.8, 0.8)), material=flat((0.1, 0.1, 0.9)))
    cam = Camera(look_at((0, -6, 5), (0, 0, 0)), perspective_projection(np.radians(60), W / H, 0.1, 50))
    scene = SceneData({"floor": floor, "cube": cube}, [Light("sun", "SUN", (0.6, 0.3, 1.0, 0.0), intensity=0.0)],
                      cam, (1.0, 1.0, 1.0), BACKGROUND)
    receivers = [ReceiverSpec("floor", plane_from_point_normal((0, 0, 0), (0, 0, 1)))]

    def shadowed(options):
        dev = make_device(W, H)
        run_passes(dev, scene, stencil_passes(scene, ("floor", "cube"), (), ("cube",), receivers, options))
        return np.isclose(dev.color[..., 0], 0.4, atol=1e-3)

    lifted = shadowed(SequenceOptions())
    pushed = shadowed(SequenceOptions(shadow_lift=False, shadow_depth_bias=(64, 0.0, 1.0)))
    biased = shadowed(SequenceOptions(shadow_lift=False, shadow_depth_bias=(-8, 0.0, -1.0)))
    assert lifted.sum() > 100 and pushed.sum() < 0.05 * lifted.sum()
    assert np.mean(biased == lifted) > 0.998
    shadow = next(p for p in stencil_passes(scene, ("floor", "cube"), (), ("cube",), receivers,
                                            SequenceOptions(shadow_depth_bias=(-8, 0.0, -1.0))) if p.kind == PassKind.SHADOW)
    assert (shadow.pso.rasterizer.depth_bias, shadow.pso.rasterizer.slope_scaled_depth_bias) == (-8, -1.0)
