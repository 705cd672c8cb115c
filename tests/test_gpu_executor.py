"""The GPU executor held to the reference device: fixed cases, the full mirror and shadow
sequence pass by pass, 60 seeded random scenes, and an exhaustive stencil table.

Tolerances (issue: GPU vs reference): stencil equal on >= 99.9 % of pixels, colour within
1/255 on >= 99.5 %. The exhaustive table is compared exactly, also against the rules."""

from __future__ import annotations

import itertools

import d3d_rules as rules
import numpy as np
import pytest
from conftest import ext

STENCIL_OK, COLOR_OK = 0.999, 0.995
# Every path configuration a capability set can select (``caps.path_variants``, and the
# undeclared depth write of Blender 4.2), forced here on llvmpipe: the paths a real GPU
# takes are tested on every commit. Random scenes: all 60 seeds by default, every 4th else.
VARIANTS = ("default", "no early depth", "atomic + ordered", "ordered only", "undeclared depth write")


def pytest_generate_tests(metafunc):
    if "seed" in metafunc.fixturenames:
        combos = [(v, seed) for v in VARIANTS for seed in range(60) if v == "default" or seed % 4 == 0]
        metafunc.parametrize(("path_config", "seed"), combos, indirect=["path_config"],
                             ids=[f"{v}-{seed}" for v, seed in combos])
    elif "path_config" in metafunc.fixturenames:
        metafunc.parametrize("path_config", VARIANTS, indirect=True)


@pytest.fixture
def path_config(request, gpu_ready):
    caps = ext("addon.gpu.caps")
    probed = caps.probed()
    variants = dict(caps.path_variants(probed.with_(early_depth=True)))  # llvmpipe's choices, whatever ran before
    variants["undeclared depth write"] = probed.with_(depth_write_declared=False)
    return variants[request.param]


@pytest.fixture(autouse=True)
def forced_paths(path_config):
    """Each test of this module runs once per path configuration (``VARIANTS``)."""
    with ext("addon.gpu.caps").forced(path_config):
        yield path_config


@pytest.fixture(scope="module")
def api(gpu_ready):
    class Api:
        ds = ext("addon.core.depth_stencil")
        raster = ext("addon.core.raster")
        passes = ext("addon.core.passes")
        primitives = ext("addon.core.primitives")
        GPUDevice = ext("addon.gpu.executor").GPUDevice

    return Api


def all_paths(gpu):
    """Whether the device may take every path (the path counts mean something then)."""
    return len(gpu.caps.paths) == 3


def agreement(ref, gpu):
    stencil = float(np.mean(ref.stencil == gpu.stencil))
    color = float(np.mean(np.abs(ref.color - gpu.color).max(axis=2) <= 1 / 255))
    return stencil, color


def both(api, w, h, fmt="D24_UNORM_S8_UINT"):
    return api.raster.ReferenceDevice(w, h, fmt), api.GPUDevice(w, h, fmt)


def test_fixed_cases(api):
    R, DS = api.raster, api.ds
    F, Op = DS.ComparisonFunc, DS.StencilOp
    w, h = 32, 24
    quad = lambda x0, y0, x1, y1, z: np.array([
        [[x0, y0, z, 1], [x1, y0, z, 1], [x1, y1, z, 1]],
        [[x0, y0, z, 1], [x1, y1, z, 1], [x0, y1, z, 1]]], dtype=float)
    no_cull = R.RasterizerDesc(R.CullMode.NONE)
    shadow_face = DS.DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL)
    cases = [
        # Overlapping triangles in one draw, EQUAL 0 / INCR, blended: double-blend case.
        (np.concatenate([quad(-1, 1, 0.3, -0.4, 0.5), quad(-0.3, 0.4, 1, -1, 0.5)]),
         R.PipelineState(DS.DepthStencilDesc(False, 0, F.LESS, True, 0xFF, 0xFF, shadow_face, shadow_face),
                         R.BlendDesc.alpha_blend(), no_cull), 0, (0, 0, 0, 0.5)),
        # Depth test + write, then a second surface behind: only visible parts.
        (np.concatenate([quad(-0.5, 0.5, 0.5, -0.5, 0.3), quad(-1, 1, 1, -1, 0.6)]),
         R.PipelineState(rasterizer=no_cull), 0, (0.2, 0.9, 0.4, 1.0)),
        # Back faces only (counter-clockwise quad), INVERT with a write mask.
        (quad(-1, 1, 1, -1, 0.5)[:, ::-1],
         R.PipelineState(DS.DepthStencilDesc(True, 1, F.LESS, True, 0xFF, 0x0F, DS.DepthStencilOpDesc(),
                                             DS.DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INVERT, F.ALWAYS)),
                         R.BlendDesc(), R.RasterizerDesc(R.CullMode.FRONT)), 0, (1, 1, 1, 1)),
        # NOT_EQUAL depth, DEST_COLOR blend: the ordered path.
        (quad(-1, 1, 1, -1, 0.5),
         R.PipelineState(DS.DepthStencilDesc(True, 1, F.NOT_EQUAL),
                         R.BlendDesc(True, R.Blend.DEST_COLOR, R.Blend.ZERO, R.BlendOp.ADD, 0xF), no_cull),
         0, (0.5, 0.5, 0.5, 1)),
    ]
    for tris, pso, ref_value, color in cases:
        ref, gpu = both(api, w, h)
        for dev in (ref, gpu):
            dev.clear_render_target((0.8, 0.7, 0.6, 1.0))
            dev.clear_depth_stencil(depth_value=0.9, stencil_value=0, rects=None)
            dev.clear_depth_stencil(depth=False, stencil_value=3, rects=[(0, 0, 8, 8)])
            dev.draw(tris, pso, ref_value, color)
        s, c = agreement(ref, gpu)
        assert s == 1.0 and c == 1.0, (s, c, pso)
        assert np.allclose(ref.depth, gpu.depth, atol=1e-6)
    assert sum(gpu.path_counts.values()) == 1  # one draw per device


@pytest.mark.parametrize("fmt", ["D24_UNORM_S8_UINT", "D32_FLOAT_S8X24_UINT"])
def test_classic_sequence_pass_by_pass(api, fmt):
    """Scene passes (GPU-resident meshes, shaders specialised per state and format)
    against the reference after every pass: stencil, colour and depth."""
    w, h = 320, 180
    scene, geo, mirrors, casters, receivers = api.primitives.classic_scene(w, h, 24, 12)
    seq = api.passes.stencil_passes(scene, geo, mirrors, casters, receivers)
    ref, gpu = both(api, w, h, fmt)
    snaps: dict[int, list] = {}

    def keep(i, p, dev):
        snaps.setdefault(i, []).append((dev.color.copy(), dev.stencil.copy(), dev.depth.copy()))

    api.passes.run_passes(ref, scene, seq, keep)
    api.passes.run_passes(gpu, scene, seq, keep)
    for i, p in enumerate(seq):
        (rc, rs, rd), (gc, gs, gd) = snaps[i]
        assert np.mean(rs == gs) >= STENCIL_OK, p.label
        assert np.mean(np.abs(rc - gc).max(axis=2) <= 1 / 255) >= COLOR_OK, p.label
        assert np.mean(np.abs(rd - gd) <= 1e-6) >= STENCIL_OK, p.label  # a few D24 codes at most
    assert not all_paths(gpu) or (gpu.path_counts["hardware"] >= 2 and gpu.path_counts["atomic"] >= 2)
    assert np.any(snaps[len(seq) - 1][0][0] != snaps[1][0][0])  # the sequence did change the image


def test_two_sided_stencil_on_scene_passes(api):
    """A user pass over scene meshes with different front and back stencil ops (the
    shaders pick the face at run time only then), replayed against the reference."""
    DS, R, P = api.ds, api.raster, api.passes
    w, h = 160, 90
    scene, *_ = api.primitives.classic_scene(w, h, 24, 12)
    front = DS.DepthStencilOpDesc(DS.StencilOp.KEEP, DS.StencilOp.KEEP, DS.StencilOp.INCR_SAT, DS.ComparisonFunc.ALWAYS)
    back = DS.DepthStencilOpDesc(DS.StencilOp.KEEP, DS.StencilOp.REPLACE, DS.StencilOp.INVERT,
                                 DS.ComparisonFunc.ALWAYS)
    pso = R.PipelineState(DS.DepthStencilDesc(True, DS.DepthWriteMask.ZERO, DS.ComparisonFunc.LESS, True,
                                              0xFF, 0xFF, front, back),
                          R.BlendDesc.no_color(), R.RasterizerDesc(R.CullMode.NONE))
    seq = [P.ClearPass("clear", color=(0, 0, 0, 1)), P.opaque_pass("opaque", ("floor", "wall")),
           P.DrawPass("both faces", ("object",), pso, stencil_ref=9)]
    ref, gpu = both(api, w, h)
    P.run_passes(ref, scene, seq)
    P.run_passes(gpu, scene, seq)
    assert len(set(np.unique(ref.stencil).tolist()) - {0}) >= 2  # front, back and both faces seen
    assert not all_paths(gpu) or gpu.path_counts["ordered"] == 1  # INCR_SAT and INVERT do not commute: strict order
    assert np.mean(ref.stencil == gpu.stencil) >= STENCIL_OK


def random_pso(api, rng):
    R, DS = api.raster, api.ds
    F, Op = list(DS.ComparisonFunc), list(DS.StencilOp)
    masks = (0xFF, 0x0F, 0xF0, int(rng.integers(0, 256)))

    def face():
        return DS.DepthStencilOpDesc(*(Op[int(rng.integers(8))] for _ in range(3)), F[int(rng.integers(8))])

    ds = DS.DepthStencilDesc(bool(rng.random() < 0.8), int(rng.random() < 0.7), F[int(rng.integers(8))],
                             bool(rng.random() < 0.8), masks[int(rng.integers(4))], masks[int(rng.integers(4))],
                             face(), face())
    blends = [R.BlendDesc(), R.BlendDesc.alpha_blend(), R.BlendDesc.no_color(),
              R.BlendDesc(True, R.Blend.ONE, R.Blend.ONE, R.BlendOp.ADD, 0xF, R.Blend.ONE, R.Blend.ONE, R.BlendOp.ADD)]
    factors = list(R.Blend)
    ops = list(R.BlendOp)
    if rng.random() < 0.4:
        bd = R.BlendDesc(True, factors[int(rng.integers(len(factors)))], factors[int(rng.integers(len(factors)))],
                         ops[int(rng.integers(5))], int(rng.integers(0, 16)),
                         factors[int(rng.integers(len(factors)))], factors[int(rng.integers(len(factors)))],
                         ops[int(rng.integers(5))])
    else:
        bd = blends[int(rng.integers(len(blends)))]
    rs = R.RasterizerDesc(list(R.CullMode)[int(rng.integers(3))], bool(rng.random() < 0.5))
    return R.PipelineState(ds, bd, rs)


def random_triangles(rng, n):
    w = rng.uniform(0.5, 2.0, (n, 3))
    x = rng.uniform(-1.3, 1.3, (n, 3)) * w
    y = rng.uniform(-1.3, 1.3, (n, 3)) * w
    z = rng.uniform(-0.15, 1.05, (n, 3)) * w  # some cross the near or far plane
    return np.stack([x, y, z, w], axis=-1)


def test_random_scenes(api, seed):
    rng = np.random.default_rng(seed)
    fmt = api.raster.DEPTH_FORMATS[seed % 2]
    w, h = 96, 72
    ref, gpu = both(api, w, h, fmt)
    clear = (float(rng.uniform(0.2, 1.0)), int(rng.integers(0, 256)))
    clear_color = tuple(float(v) for v in rng.uniform(0, 1, 4).round(3))
    for dev in (ref, gpu):
        dev.clear_render_target(clear_color)
        dev.clear_depth_stencil(depth_value=clear[0], stencil_value=clear[1])
        dev.clear_depth_stencil(depth=False, stencil_value=(clear[1] + 7) % 256, rects=[(10, 5, 50, 40)])
    for _ in range(int(rng.integers(3, 8))):
        n = int(rng.integers(1, 16))
        tris = random_triangles(rng, n)
        pso = random_pso(api, rng)
        ref_value = int(rng.integers(0, 256))
        color = rng.uniform(0, 1, (n, 3, 4))
        clip = rng.uniform(-1, 2, (n, 3, int(rng.integers(1, 3)))) if rng.random() < 0.3 else None
        ref.draw(tris, pso, ref_value, color, clip)
        gpu.draw(tris, pso, ref_value, color, clip)
    s, c = agreement(ref, gpu)
    assert s >= STENCIL_OK and c >= COLOR_OK, (seed, s, c, gpu.path_counts)


def test_exhaustive_stencil_table(api):
    """Every func x op x outcome x face x mask class, from every stored value 0..255.

    One row per combination; the row's pixels hold the stored values 0..255 (columns).
    Depth pass/fail comes from the quad's depth against the cleared 0.5; the face from
    its winding. Both executors must equal the rules exactly."""
    R, DS = api.raster, api.ds
    F, Op = DS.ComparisonFunc, DS.StencilOp
    mask_classes = {"full": (0xFF, 0xFF), "split": (0x0F, 0xF0), "partial": (0x5A, 0x3C), "zero": (0x00, 0x00)}
    ref_value = 0x6B
    combos = list(itertools.product(F, Op, ("fail", "depth_fail", "pass"), (True, False), mask_classes))
    w, h = 256, len(combos)
    ref, gpu = both(api, w, h)
    for dev in (ref, gpu):
        dev.clear_depth_stencil(depth_value=0.5)
        for v in range(256):
            dev.clear_depth_stencil(depth=False, stencil_value=v, rects=[(v, 0, v + 1, h)])
    expected = np.zeros((h, w), dtype=np.uint8)
    for row, (func, op, slot, front, masks) in enumerate(combos):
        read, write = mask_classes[masks]
        ops = {"fail": Op.KEEP, "depth_fail": Op.KEEP, "pass": Op.KEEP}
        ops[slot] = op
        face = DS.DepthStencilOpDesc(ops["fail"], ops["depth_fail"], ops["pass"], func)
        other = DS.DepthStencilOpDesc(Op.ZERO, Op.ZERO, Op.ZERO, F.ALWAYS)  # must not be used
        depth_passes = slot != "depth_fail"
        pso = R.PipelineState(
            DS.DepthStencilDesc(True, 0, F.LESS, True, read, write, face if front else other, other if front else face),
            R.BlendDesc.no_color(), R.RasterizerDesc(R.CullMode.NONE, False))
        z = 0.25 if depth_passes else 0.75
        y0, y1 = 1 - 2 * row / h, 1 - 2 * (row + 1) / h
        quad = np.array([[[-1, y0, z, 1], [1, y0, z, 1], [1, y1, z, 1]], [[-1, y0, z, 1], [1, y1, z, 1], [-1, y1, z, 1]]])
        if not front:
            quad = quad[:, ::-1]
        ref.draw(quad, pso, ref_value)
        gpu.draw(quad, pso, ref_value)
        for v in range(256):
            s_ok = rules.stencil_passes(ref_value, v, read, int(func))
            chosen = ops["fail"] if not s_ok else (ops["pass"] if depth_passes else ops["depth_fail"])
            expected[row, v] = rules.stencil_result(int(chosen), v, ref_value, write)
    assert np.array_equal(ref.stencil, expected)
    assert np.array_equal(gpu.stencil, expected)


def test_scene_passes_with_every_light_kind_and_recursive_mirrors(api):
    """GPU-resident scene passes (vertex-shader transform and Blinn-Phong) against the
    reference: point, spot and sun lights, two facing mirrors to depth 3 (up to 6 clip
    planes per draw), shadows in mirrors."""
    P, S = api.passes, ext("addon.core.shading")
    w, h = 240, 160
    scene, geo, mirrors, casters, receivers = api.primitives.classic_scene(w, h, 24, 12)
    back = api.primitives.quad((1.5, -3.0, 0.4), (-3.0, 0.0, 0.0), (0.0, 0.0, 2.0))  # faces +y
    scene.meshes["back mirror"] = S.MeshData("back mirror", back, material=S.Material((0.9, 0.9, 0.8, 1.0), 0.3, 16))
    mirrors = [*mirrors, P.MirrorSpec("back mirror", ext("addon.core.matrices").plane_from_point_normal((0, -3, 0), (0, 1, 0)), 0.4)]
    scene.lights[:] = [
        S.Light("sun", "SUN", (-0.4, -0.5, 1.0, 0.0), (1.0, 0.95, 0.9), 0.6),
        S.Light("bulb", "POINT", (1.5, -1.0, 2.5, 1.0), (1.0, 0.6, 0.3), 6.0),
        S.Light("spot", "SPOT", (-1.0, -2.0, 3.0, 1.0), (0.4, 0.6, 1.0), 12.0, (0.3, 0.6, -1.0), np.radians(50), 0.3),
    ]
    seq = P.stencil_passes(scene, geo, mirrors, casters, receivers, P.SequenceOptions(mirror_depth=3))
    assert max(len(p.clip_planes) for p in seq if isinstance(p, P.DrawPass)) >= 4
    ref, gpu = both(api, w, h)
    P.run_passes(ref, scene, seq)
    P.run_passes(gpu, scene, seq)
    s, c = agreement(ref, gpu)
    assert s >= STENCIL_OK and c >= COLOR_OK, (s, c)
    assert not all_paths(gpu) or gpu.path_counts["ordered"] == 0  # every built-in pass runs on a fast path


def test_stencil_bounds_follow_clears_and_draws(api):
    """The executor's per-bit stencil bounds: a rect clear sets bits inside the rect only,
    so a full-screen EQUAL draw is scissored to it; a draw proved idle is skipped."""
    DS, R = api.ds, api.raster
    w, h = 32, 16
    ref, gpu = both(api, w, h)
    quad = np.array([[[-1, -1, 0.5, 1], [-1, 3, 0.5, 1], [3, -1, 0.5, 1]]], dtype=float)  # covers all
    test = DS.DepthStencilOpDesc(stencil_func=DS.ComparisonFunc.EQUAL)
    pso = R.PipelineState(DS.DepthStencilDesc(False, DS.DepthWriteMask.ZERO, DS.ComparisonFunc.ALWAYS, True,
                                              0xFF, 0xFF, test, test), R.BlendDesc(), R.RasterizerDesc(R.CullMode.NONE))
    for dev in (ref, gpu):
        dev.clear_depth_stencil(stencil_value=0)
        dev.clear_depth_stencil(depth=False, stencil_value=5, rects=[(3, 2, 11, 9)])
        dev.draw(quad, pso, stencil_ref=5, color=(1, 0, 0, 1))
        dev.draw(quad, pso, stencil_ref=8, color=(0, 1, 0, 1))  # bit 3 is set nowhere: idle
    assert gpu.bounded_draws == 1 and gpu.skipped_draws == 1
    red = np.zeros((h, w), dtype=bool)
    red[2:9, 3:11] = True
    assert np.array_equal(ref.color[..., 0] == 1, red)
    assert np.array_equal(gpu.color[..., 0] == 1, red) and np.array_equal(gpu.stencil, ref.stencil)
    assert not np.any(gpu.color[..., 1])


def test_early_depth_keeps_ties_and_changes_no_pixel(api):
    """Stencil-writing draws without depth writes run behind the GPU's early depth test
    (``atomic_early``), moved toward the eye so that it only throws away fragments
    surely behind: a coplanar redraw with LESS_EQUAL still passes everywhere (ties), a
    plane behind passes nowhere, a sloped plane crossing the stored depth splits exactly
    as on the reference device; the early path was taken each time."""
    R, DS = api.raster, api.ds
    F, Op = DS.ComparisonFunc, DS.StencilOp
    w, h = 64, 48
    ref, gpu = both(api, w, h)
    write_depth = R.PipelineState(DS.DepthStencilDesc(True, DS.DepthWriteMask.ALL, F.LESS), R.BlendDesc(),
                                  R.RasterizerDesc(R.CullMode.NONE))

    def mark(func, value):
        face = DS.DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.REPLACE, F.ALWAYS)
        return R.PipelineState(DS.DepthStencilDesc(True, DS.DepthWriteMask.ZERO, func, True, 0xFF, value, face, face),
                               R.BlendDesc.no_color(), R.RasterizerDesc(R.CullMode.NONE))

    def plane(z_left, z_right):
        return np.array([[[-1, 1, z_left, 1], [1, 1, z_right, 1], [1, -1, z_right, 1]],
                         [[-1, 1, z_left, 1], [1, -1, z_right, 1], [-1, -1, z_left, 1]]], dtype=float)

    # Perspective-divided depths 0.3..0.7 with w = 2: float32 rounding in play.
    base = plane(0.5, 0.5) * 2.0
    for dev in (ref, gpu):
        dev.clear_depth_stencil()
        dev.draw(base, write_depth)
        dev.draw(base, mark(F.LESS_EQUAL, 0x01), 0x01)             # ties: every pixel
        dev.draw(plane(0.6, 0.6), mark(F.LESS_EQUAL, 0x02), 0x02)   # behind: none
        dev.draw(plane(0.3, 0.7) * 1.5, mark(F.LESS, 0x04), 0x04)   # in front on the left half
    assert gpu.early_draws == (3 if gpu.caps.early_depth else 0)
    assert np.all(ref.stencil & 1) and not np.any(ref.stencil & 2)
    left = (ref.stencil & 4) != 0
    assert 0.4 < left.mean() < 0.6
    assert np.array_equal(gpu.stencil, ref.stencil)
    # A fragment behind that also fails its stencil test gets the stencil-fail op (D3D
    # tests both): not for the early path.
    face = DS.DepthStencilOpDesc(Op.INCR, Op.KEEP, Op.KEEP, F.EQUAL)
    fails_both = R.PipelineState(DS.DepthStencilDesc(True, DS.DepthWriteMask.ZERO, F.LESS, True, 0xFF, 0xFF, face, face),
                                 R.BlendDesc.no_color(), R.RasterizerDesc(R.CullMode.NONE))
    for dev in (ref, gpu):
        dev.draw(plane(0.6, 0.6), fails_both, 0x80)
    assert gpu.early_draws == (3 if gpu.caps.early_depth else 0)
    assert np.array_equal(gpu.stencil, ref.stencil)
    assert np.all(ref.stencil[left] == 1 + 4 + 1) and np.all(ref.stencil[~left] == 1 + 1)


@pytest.mark.parametrize("color_format", ["R8G8B8A8_UNORM", "R32G32B32A32_FLOAT"])
def test_ordered_path_keeps_fragments_of_tiles_a_later_triangle_covers(api, color_format):
    """Opaque layers in one draw on the ordered path (every draw of an 8-bit target is):
    a later triangle covering a whole 64x64 tile made llvmpipe drop the tile's earlier
    fragments, image writes and all, because the shader could not discard (found by the
    self-test's ordered-only configuration; the near quad showed the far colour there)."""
    caps = ext("addon.gpu.caps")
    R = api.raster
    quad = lambda x0, y0, x1, y1, z: np.array([
        [[x0, y0, z, 1], [x1, y0, z, 1], [x1, y1, z, 1]], [[x0, y0, z, 1], [x1, y1, z, 1], [x0, y1, z, 1]]], float)
    tris = np.concatenate([quad(-0.5, 0.5, 0.5, -0.5, 0.3), quad(-1, 1, 1, -1, 0.6)])
    colors = np.array([[1, 0, 0, 1], [1, 0, 0, 1], [0, 1, 0, 1], [0, 1, 0, 1]], float)
    pso = R.PipelineState(rasterizer=R.RasterizerDesc(R.CullMode.NONE))
    ordered = caps.probed().with_(paths=frozenset({"ordered"}), early_depth=False)
    for w, h in ((256, 144), (200, 120)):
        ref = R.ReferenceDevice(w, h, color_format=color_format)
        gpu = api.GPUDevice(w, h, color_format=color_format, caps=ordered)
        for dev in (ref, gpu):
            dev.clear_render_target((0.8, 0.7, 0.6, 1.0))
            dev.clear_depth_stencil(depth_value=0.9)
            dev.draw(tris, pso, 0, colors)
        assert gpu.path_counts["ordered"] == 1
        assert np.abs(ref.color - gpu.color).max() <= 1 / 255, (w, h)
        assert np.array_equal(ref.depth_codes, gpu.depth_codes)
