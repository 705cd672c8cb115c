"""The D3D12 rules every device obeys: rasterisation, clipping, depth formats, stencil,
blending, clears. Each case runs on the reference device and on the GPU executor
(``make_device``, conftest), with the same expected numbers, derived by hand (pixel
counts of known shapes, closed-form colours)."""

from __future__ import annotations

import numpy as np
import pytest

from addon.core.depth_stencil import ComparisonFunc as F
from addon.core.depth_stencil import (
    DepthStencilDesc,
    DepthStencilOpDesc,
    DepthWriteMask,
)
from addon.core.depth_stencil import StencilOp as Op
from addon.core.raster import (
    Blend,
    BlendDesc,
    BlendOp,
    CullMode,
    PipelineState,
    RasterizerDesc,
)

NO_CULL = RasterizerDesc(CullMode.NONE)


def px_to_clip(points, width, height, z=0.5, w=1.0):
    """Screen pixels (x right, y down) to clip space at depth z."""
    pts = np.asarray(points, dtype=float)
    x = (pts[..., 0] / width * 2 - 1) * w
    y = (1 - pts[..., 1] / height * 2) * w
    return np.stack([x, y, np.full_like(x, z * w), np.full_like(x, w)], axis=-1)


def quad_tris(x0, y0, x1, y1, width, height, z=0.5):
    """A rectangle as two clockwise-on-screen triangles."""
    a, b, c, d = (x0, y0), (x1, y0), (x1, y1), (x0, y1)
    return px_to_clip([[a, b, c], [a, c, d]], width, height, z)


def stencil_pso(func=F.ALWAYS, ok=Op.KEEP, fail=Op.KEEP, dfail=Op.KEEP, read=0xFF, write=0xFF,
                depth=True, depth_write=True, depth_func=F.LESS, blend=None, raster=NO_CULL, back=None):
    front = DepthStencilOpDesc(fail, dfail, ok, func)
    return PipelineState(
        DepthStencilDesc(depth, DepthWriteMask.ALL if depth_write else DepthWriteMask.ZERO,
                         depth_func, True, read, write, front, back or front),
        blend or BlendDesc(), raster)


def test_shared_edges_cover_every_pixel_exactly_once(make_device):
    dev = make_device(16, 16)
    fan = px_to_clip([[(8, 8), (0, 0), (16, 0)], [(8, 8), (16, 0), (16, 16)],
                      [(8, 8), (16, 16), (0, 16)], [(8, 8), (0, 16), (0, 0)]], 16, 16)
    dev.draw(fan, stencil_pso(ok=Op.INCR, depth=False))
    assert np.all(dev.stencil == 1)  # no pixel twice, none missed (centres on edges included)


def test_top_left_rule(make_device):
    # A 4x4 pixel square exactly on pixel boundaries covers 16 pixels; shifting it by
    # half a pixel puts pixel centres on its edges: top and left edges include them,
    # bottom and right exclude them, so it still covers 16.
    for shift in (0.0, 0.5):
        dev = make_device(10, 10)
        dev.draw(quad_tris(2 + shift, 2 + shift, 6 + shift, 6 + shift, 10, 10), PipelineState(rasterizer=NO_CULL))
        cov = dev.color[..., 0] > 0
        assert cov.sum() == 16
        ys, xs = np.nonzero(cov)
        # Shifted, centres x + 0.5 in [2.5, 6.5): columns 2..5 (2.5 lies on the left edge,
        # 6.5 on the right one); the same for rows with the top and bottom edges.
        first = 2
        assert (xs.min(), xs.max(), ys.min(), ys.max()) == (first, first + 3, first, first + 3)


def test_top_edge_versus_bottom_edge(make_device):
    # Triangle with a horizontal top edge on row-centre y = 2.5 and one with a horizontal
    # bottom edge on y = 2.5: the first includes row 2, the second excludes it.
    top = px_to_clip([[(0, 2.5), (8, 2.5), (0, 6.5)]], 8, 8)
    bottom = px_to_clip([[(0, 2.5), (8, 2.5), (0, -1.5)]], 8, 8)
    for tri, row_in in ((top, True), (bottom, False)):
        dev = make_device(8, 8)
        dev.draw(tri, PipelineState(rasterizer=NO_CULL))
        assert bool(dev.color[2, 0, 0] > 0) == row_in


def test_winding_and_cull_modes(make_device):
    cw = quad_tris(0, 0, 4, 4, 4, 4)
    ccw = cw[:, ::-1]
    # Every winding x front_counter_clockwise x cull mode (replayed on the GPU, where
    # the rasterizer's own face culling must drop exactly these).
    for tris, clockwise in ((cw, True), (ccw, False)):
        for front_ccw in (False, True):
            for cull in (CullMode.NONE, CullMode.FRONT, CullMode.BACK):
                front = clockwise != front_ccw
                drawn = cull == CullMode.NONE or (cull == CullMode.BACK) == front
                dev = make_device(4, 4)
                dev.draw(tris, PipelineState(rasterizer=RasterizerDesc(cull, front_ccw)))
                assert bool(dev.color[..., 0].all()) == drawn, (clockwise, front_ccw, cull)
                assert bool(dev.color[..., 0].any()) == drawn, (clockwise, front_ccw, cull)


def test_scissor_rect_discards_before_any_test(make_device):
    # RSSetScissorRects: fragments outside the rect change nothing, not even the stencil.
    dev = make_device(6, 4)
    pso = stencil_pso(ok=Op.INCR, fail=Op.INCR, dfail=Op.INCR)
    dev.draw(quad_tris(0, 0, 6, 4, 6, 4), pso, color=(1, 0, 0, 1), scissor=(1, 1, 4, 3))
    inside = np.zeros((4, 6), dtype=bool)
    inside[1:3, 1:4] = True
    assert np.array_equal(dev.stencil == 1, inside) and np.all(dev.stencil[~inside] == 0)
    assert np.array_equal(dev.color[..., 0] == 1, inside)
    assert np.array_equal(dev.depth_codes < dev.depth_codes.max(), inside)
    # A rect reaching past the target is clamped; an empty one draws nothing.
    dev.draw(quad_tris(0, 0, 6, 4, 6, 4), pso, scissor=(4, -5, 99, 1))
    assert np.all(dev.stencil[0, 4:] == 1) and dev.stencil.sum() == 6 + 2
    dev.draw(quad_tris(0, 0, 6, 4, 6, 4), pso, scissor=(3, 3, 3, 4))
    assert dev.stencil.sum() == 8


def test_separate_front_and_back_stencil_ops(make_device):
    cw = quad_tris(0, 0, 4, 2, 4, 4)      # top half, front
    ccw = quad_tris(0, 2, 4, 4, 4, 4)[:, ::-1]  # bottom half, back
    pso = stencil_pso(ok=Op.REPLACE, back=DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INVERT, F.ALWAYS))
    dev = make_device(4, 4)
    dev.draw(np.concatenate([cw, ccw]), pso, stencil_ref=7)
    assert np.all(dev.stencil[:2] == 7) and np.all(dev.stencil[2:] == 255)


def test_near_far_clipping_and_no_wraparound(make_device):
    # A floor triangle 1 m below the eye reaching from 2 m in front to 2 m behind the
    # camera. Its far vertex has w < 0: projected without clipping it would land in the
    # upper half of the screen. Clipped at z = 0 it covers only the lower half.
    from addon.core.passes import perspective_projection

    proj = perspective_projection(np.pi / 2, 1.0, 0.1, 100.0)
    view_pts = np.array([[-1, -1, -2, 1], [1, -1, -2, 1], [0, -1, 2, 1]], dtype=float)
    tri = (view_pts @ proj.T)[None]
    assert tri[0, 2, 3] < 0
    w, h = 32, 32
    dev = make_device(w, h)
    dev.draw(tri, PipelineState(rasterizer=NO_CULL))
    cov = dev.color[..., 0] > 0
    assert cov[h - 1, w // 2]  # straight down, just in front of the camera
    assert not cov[: h // 2].any()
    assert np.all((dev.depth[cov] >= 0.0) & (dev.depth[cov] <= 1.0))
    # Entirely beyond the far plane (z > w): nothing at all.
    dev2 = make_device(w, h)
    far = quad_tris(0, 0, w, h, w, h, z=1.5)
    dev2.draw(far, PipelineState(rasterizer=NO_CULL))
    assert not (dev2.color[..., 0] > 0).any()


def test_user_clip_distance(make_device):
    dev = make_device(8, 8)
    tris = quad_tris(0, 0, 8, 8, 8, 8)
    # Distance = x_ndc: keeps the right half.
    dist = tris[..., 0].copy()
    dev.draw(tris, PipelineState(rasterizer=NO_CULL), clip_distance=dist)
    cov = dev.color[..., 0] > 0
    assert cov[:, 4:].all() and not cov[:, :4].any()


def test_depth_d24_ties_and_d32_resolves(make_device):
    z1 = 0.001  # 16777.215 in 24-bit steps
    z2 = z1 + 0.2 / (2**24 - 1)  # 16777.415: the same D24 code, a different float32
    for fmt, second_passes in (("D24_UNORM_S8_UINT", False), ("D32_FLOAT_S8X24_UINT", True)):
        dev = make_device(4, 4, fmt)
        dev.draw(quad_tris(0, 0, 4, 4, 4, 4, z=z2), PipelineState(rasterizer=NO_CULL), color=(1, 0, 0, 1))
        # z1 < z2 in float64, but D24 stores both as the same code: LESS fails.
        dev.draw(quad_tris(0, 0, 4, 4, 4, 4, z=z1), PipelineState(rasterizer=NO_CULL), color=(0, 1, 0, 1))
        assert bool(dev.color[0, 0, 1] == 1) == second_passes, fmt
    dev = make_device(2, 2)
    assert dev.depth_codes.dtype == np.uint32
    dev.clear_depth_stencil(depth_value=0.25)
    assert dev.depth_codes[0, 0] == round(0.25 * (2**24 - 1))


def test_failing_fragments_write_no_colour_and_no_depth(make_device):
    dev = make_device(4, 4)
    dev.clear_depth_stencil(stencil_value=3)
    dev.draw(quad_tris(0, 0, 4, 4, 4, 4, z=0.2), stencil_pso(func=F.EQUAL, fail=Op.INCR), stencil_ref=1)
    assert np.all(dev.color == 0) and np.all(dev.depth == 1.0) and np.all(dev.stencil == 4)
    # Depth fail: depth-fail op runs, colour and depth untouched.
    dev.clear_depth_stencil(depth_value=0.1, stencil_value=0)
    dev.draw(quad_tris(0, 0, 4, 4, 4, 4, z=0.2), stencil_pso(dfail=Op.REPLACE, ok=Op.ZERO), stencil_ref=9)
    assert np.all(dev.stencil == 9) and np.all(dev.color == 0)


def test_submission_order_inside_one_draw_prevents_double_blending(make_device):
    # Two overlapping triangles in ONE draw, stencil EQUAL 0 / INCR: the overlap is
    # blended once. Floor colour 0.8, shadow black alpha 0.5 -> 0.4 everywhere covered.
    dev = make_device(16, 16)
    dev.clear_render_target((0.8, 0.8, 0.8, 1.0))
    tris = np.concatenate([quad_tris(0, 0, 10, 10, 16, 16), quad_tris(6, 6, 16, 16, 16, 16)])
    dev.draw(tris, stencil_pso(func=F.EQUAL, ok=Op.INCR, depth=False, blend=BlendDesc.alpha_blend()),
             color=(0, 0, 0, 0.5))
    covered = dev.stencil == 1
    assert covered.sum() == 100 + 100 - 16
    assert np.allclose(dev.color[covered][:, 0], 0.4)
    assert np.allclose(dev.color[~covered][:, 0], 0.8)
    # Without the stencil the overlap darkens twice: 0.2.
    dev2 = make_device(16, 16)
    dev2.clear_render_target((0.8, 0.8, 0.8, 1.0))
    dev2.draw(tris, PipelineState(DepthStencilDesc(depth_enable=False), BlendDesc.alpha_blend(), NO_CULL),
              color=(0, 0, 0, 0.5))
    assert np.isclose(dev2.color[7, 7, 0], 0.2)


@pytest.mark.parametrize("src,dst,op,expected", [
    (Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, BlendOp.ADD, lambda s, d: s * s[3] + d * (1 - s[3])),
    (Blend.ONE, Blend.ONE, BlendOp.ADD, lambda s, d: s + d),
    (Blend.ONE, Blend.ONE, BlendOp.SUBTRACT, lambda s, d: s - d),
    (Blend.ONE, Blend.ONE, BlendOp.REV_SUBTRACT, lambda s, d: d - s),
    (Blend.ZERO, Blend.SRC_COLOR, BlendOp.ADD, lambda s, d: d * s),
    (Blend.DEST_ALPHA, Blend.INV_DEST_ALPHA, BlendOp.ADD, lambda s, d: s * d[3] + d * (1 - d[3])),
    (Blend.INV_SRC_COLOR, Blend.ZERO, BlendOp.ADD, lambda s, d: s * (1 - s)),
    (Blend.ONE, Blend.ONE, BlendOp.MIN, lambda s, d: np.minimum(s, d)),
    (Blend.ZERO, Blend.ZERO, BlendOp.MAX, lambda s, d: np.maximum(s, d)),
])
def test_blend_factors_and_ops(make_device, src, dst, op, expected):
    s = np.array([0.6, 0.2, 0.9, 0.25], dtype=np.float32)
    d = np.array([0.3, 0.7, 0.1, 0.5], dtype=np.float32)
    dev = make_device(2, 2)
    dev.clear_render_target(d)
    desc = BlendDesc(True, src, dst, op, 0xF, src, dst, op)
    dev.draw(quad_tris(0, 0, 2, 2, 2, 2), PipelineState(blend=desc, rasterizer=NO_CULL), color=s)
    assert np.allclose(dev.color[0, 0], expected(s.astype(float), d.astype(float)), atol=1e-6)


def test_render_target_write_mask_and_clear_rects(make_device):
    dev = make_device(8, 4)
    dev.clear_render_target((0.1, 0.2, 0.3, 0.4))
    dev.draw(quad_tris(0, 0, 8, 4, 8, 4), PipelineState(blend=BlendDesc(render_target_write_mask=0b0101),
             rasterizer=NO_CULL), color=(1, 1, 1, 1))
    assert np.allclose(dev.color[0, 0], [1, 0.2, 1, 0.4])
    dev.clear_depth_stencil(depth=False, stencil=True, stencil_value=5, rects=[(1, 1, 3, 2), (6, 0, 8, 4)])
    expected = np.zeros((4, 8), np.uint8)
    expected[1:2, 1:3] = 5
    expected[:, 6:8] = 5
    assert np.array_equal(dev.stencil, expected)
    dev.clear_depth_stencil(depth=True, stencil=False, depth_value=0.0, rects=[(0, 0, 1, 1)])
    assert dev.depth[0, 0] == 0.0 and dev.depth[0, 1] == np.float32(2**23 / (2**24 - 1))  # drawn z=0.5
    assert np.array_equal(dev.stencil, expected)
    with pytest.raises(ValueError):
        dev.clear_depth_stencil(depth_value=1.5)
    with pytest.raises(ValueError):
        dev.clear_depth_stencil(stencil_value=256)


def test_perspective_correct_colour(make_device):
    # A quad receding in depth: w = 1 at the bottom edge, w = 3 at the top. Colour goes
    # 0 -> 1 bottom to top in world space, so at the screen's middle row (which is not the
    # quad's middle) the colour is the perspective-correct value, not 0.5.
    w0, w1 = 1.0, 3.0
    bl = [-w0, -w0, 0.5 * w0, w0]
    br = [w0, -w0, 0.5 * w0, w0]
    tl = [-w1, w1, 0.5 * w1, w1]
    tr = [w1, w1, 0.5 * w1, w1]
    tris = np.array([[tl, tr, br], [tl, br, bl]])
    cols = np.array([[[1] * 4, [1] * 4, [0, 0, 0, 1]], [[1] * 4, [0, 0, 0, 1], [0, 0, 0, 1]]], dtype=float)
    dev = make_device(4, 64)
    dev.draw(tris, PipelineState(rasterizer=NO_CULL), color=cols)
    row = 31  # centre y_ndc = 1 - 31.5/32 = 1/64
    y_ndc = 1 - (row + 0.5) / 32
    # Screen-space parameter s (0 bottom, 1 top); the attribute is (s/w1)/((1-s)/w0 + s/w1).
    s = (y_ndc + 1) / 2
    expected = (s / w1) / ((1 - s) / w0 + s / w1)
    assert dev.color[row, 1, 0] == pytest.approx(expected, abs=1e-5)
    assert abs(expected - s) > 0.1  # really not affine


def test_mask_area_of_a_triangle(make_device):
    # Right triangle with legs of 40 px on pixel corners: pixels whose centres are inside
    # (x + 0.5) + (y + 0.5) < 40, plus the hypotenuse centres (not top-left): 40*39/2.
    dev = make_device(64, 64)
    dev.draw(px_to_clip([[(0, 0), (40, 0), (0, 40)]], 64, 64), stencil_pso(ok=Op.REPLACE, depth=False), 1)
    # Pixel centres (x + 0.5, y + 0.5) strictly inside x + y < 40; those on the hypotenuse
    # (x + y = 39) lie on a bottom-right edge, which the top-left rule leaves out.
    assert int((dev.stencil == 1).sum()) == sum(39 - y for y in range(39)) == 780


def test_validation(make_device):
    dev = make_device(2, 2)
    with pytest.raises(ValueError):
        dev.draw(np.zeros((1, 3, 3)), PipelineState())
    with pytest.raises(ValueError):
        dev.draw(np.full((1, 3, 4), np.nan), PipelineState())
    with pytest.raises(ValueError):
        dev.draw(quad_tris(0, 0, 2, 2, 2, 2), PipelineState(), stencil_ref=300)
    with pytest.raises(ValueError):
        make_device(2, 2, "D16_UNORM")
    with pytest.raises(ValueError):
        dev.draw(quad_tris(0, 0, 2, 2, 2, 2), PipelineState(), color=np.ones((3, 4)))


def test_clear_rects_outside_the_target_clear_nothing(make_device):
    """D3D12 clears only the intersection of each rect with the target: a rect above,
    left of, right of or below the target clears nothing; one partly outside clears its
    part inside."""
    dev = make_device(8, 8)
    dev.clear_render_target((0.0, 0.0, 0.0, 0.0))
    dev.clear_depth_stencil(depth_value=1.0, stencil_value=0)
    outside = [(2, -6, 6, -4), (-6, 2, -4, 6), (9, 2, 12, 6), (2, 8, 6, 12), (-3, -3, 0, 0)]
    dev.clear_depth_stencil(depth_value=0.25, stencil_value=9, rects=outside)
    dev.clear_render_target((1.0, 1.0, 1.0, 1.0), rects=outside)
    assert not dev.stencil.any() and np.all(dev.depth == 1.0) and not dev.color.any()
    dev.clear_depth_stencil(depth=False, stencil_value=3, rects=[(-2, -2, 2, 3), (6, 7, 20, 20)])
    expected = np.zeros((8, 8), np.uint8)
    expected[0:3, 0:2] = 3
    expected[7:8, 6:8] = 3
    assert np.array_equal(dev.stencil, expected)
    dev.clear_render_target((0.5, 0.5, 0.5, 0.5), rects=[(7, -1, 9, 1)])
    assert int((dev.color[..., 0] == 0.5).sum()) == 1 and dev.color[0, 7, 0] == 0.5


def test_a_constant_depth_stays_constant_at_a_d24_rounding_tie(make_device):
    """z = 0.5 is a D24 tie (0.5 · (2^24 − 1) = 8388607.5): the same plane drawn again
    with the other diagonal passes depth EQUAL on every pixel."""
    w, h = 37, 29
    dev = make_device(w, h, "D24_UNORM_S8_UINT")
    a, b, c, d = (0, 0), (w, 0), (w, h), (0, h)
    first = px_to_clip([[a, b, c], [a, c, d]], w, h, z=0.5)
    other = px_to_clip([[a, b, d], [b, c, d]], w, h, z=0.5)
    dev.draw(first, PipelineState(rasterizer=NO_CULL), color=(1, 0, 0, 1))
    assert len(np.unique(dev.depth_codes)) == 1
    equal = PipelineState(DepthStencilDesc(depth_func=F.EQUAL), rasterizer=NO_CULL)
    dev.draw(other, equal, color=(0, 1, 0, 1))
    assert np.all(dev.color[..., 1] == 1.0)


def test_depth_bias_d24_d32_slope_and_clamp(make_device):
    """D3D12's depth bias: r = float32(1 / (2^24 - 1)) (D24), r = 2^(e - 23) (FLOAT, e the
    exponent of the triangle's largest depth), the slope term in pixels, the clamp."""
    from addon.core.raster import depth_bias

    w, h = 16, 8
    flat = quad_tris(0, 0, w, h, w, h, z=0.5)
    for fmt in ("D24_UNORM_S8_UINT", "D32_FLOAT_S8X24_UINT"):
        dev = make_device(w, h, fmt)
        raster = RasterizerDesc(CullMode.NONE, depth_bias=10)
        dev.draw(flat, PipelineState(rasterizer=raster), color=(1, 0, 0, 1))
        # 0.5 has exponent -1: in FLOAT r = 2^(-1-23) = 2^-24 as well.
        expected = np.float32(0.5 + 10 * 2.0 ** -24) if fmt != "D24_UNORM_S8_UINT" else None
        if expected is None:  # 0.5 is a D24 tie (8388607.5), + 10 · r · (2^24 - 1) = 10.0000006
            assert np.all(dev.depth_codes == 8388618), fmt
        else:
            assert np.all(dev.depth == expected), fmt
    # The slope term: a plane tilted in x, depth 0.2 → 0.6 across 16 px: ∂z/∂x = 0.025.
    tilted = px_to_clip([[(0, 0), (w, 0), (w, h)], [(0, 0), (w, h), (0, h)]], w, h)
    tilted[..., 2] = np.where(tilted[..., 0] > 0, 0.6, 0.2)
    slope = RasterizerDesc(CullMode.NONE, slope_scaled_depth_bias=2.0)
    assert np.allclose(depth_bias(tilted, slope, "D32_FLOAT_S8X24_UINT", w, h), 2.0 * 0.4 / w)
    plain, biased = make_device(w, h, "D32_FLOAT_S8X24_UINT"), make_device(w, h, "D32_FLOAT_S8X24_UINT")
    plain.draw(tilted, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE)))
    biased.draw(tilted, PipelineState(rasterizer=slope))
    assert np.allclose(biased.depth - plain.depth, 0.05, atol=1e-6)
    clamped = make_device(w, h, "D32_FLOAT_S8X24_UINT")
    clamped.draw(tilted, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE, depth_bias_clamp=0.01,
                                                                 slope_scaled_depth_bias=2.0)))
    assert np.allclose(clamped.depth - plain.depth, 0.01, atol=1e-6)
    # A negative bias pulls a coplanar redraw in front: LESS passes where it failed.
    dev = make_device(w, h)
    dev.draw(flat, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE)), color=(1, 0, 0, 1))
    dev.draw(flat, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE)), color=(0, 1, 0, 1))
    assert not np.any(dev.color[..., 1] == 1.0)
    dev.draw(flat, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE, depth_bias=-2)), color=(0, 0, 1, 1))
    assert np.all(dev.color[..., 2] == 1.0)


@pytest.mark.parametrize(("z", "bias", "code"), [(0.5, 1, 8388609), (0.3, -1, 5033163), (0.7, -1, 11744049),
                                                  (0.5, 0, 8388608), (0.5, -1, 8388606)])
def test_d24_depth_bias_unit_is_float32_of_one_over_2_24_minus_1(make_device, z, bias, code):
    """D3D12: a UNORM depth bias unit is "the minimum representable value > 0 in the
    depth-buffer format converted to float32": float32(1 / (2^24 - 1)) = 2^-24·(1 + 2^-23).
    It differs from 2^-24 only at rounding ties, where it moves the code (z = 0.5, bias
    +1: 8388609, where 2^-24 gives 8388608); elsewhere both agree (0.3, 0.7 with -1)."""
    w, h = 8, 4
    dev = make_device(w, h, "D24_UNORM_S8_UINT")
    flat = quad_tris(0, 0, w, h, w, h, z=z)
    dev.draw(flat, PipelineState(rasterizer=RasterizerDesc(CullMode.NONE, depth_bias=bias)), color=(1, 0, 0, 1))
    assert np.all(dev.depth_codes == code)


# -- render-target formats ------------------------------------------------------------------

def _srgb(x):
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)


def _linear(c):
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


@pytest.mark.parametrize("fmt", ["R32G32B32A32_FLOAT", "R16G16B16A16_FLOAT", "R8G8B8A8_UNORM", "R8G8B8A8_UNORM_SRGB"])
def test_render_target_formats_store_and_blend_as_d3d12(make_device, fmt):
    """Eight 50 % layers of a colour over a clear colour, each blended against what the
    target stores: UNORM rounds to 8 bits after every write (so the result differs from
    the float one), SRGB blends in linear and stores sRGB-encoded codes, FLOAT16 rounds
    to half precision. Expected numbers are computed here, layer by layer."""
    dev = make_device(8, 4, color_format=fmt)
    clear = np.array([0.9, 0.05, 0.3, 1.0])
    src = np.array([0.1, 0.7, 0.55, 0.5])
    dev.clear_render_target(clear)
    blend = BlendDesc.alpha_blend()

    def store(c):
        if fmt == "R16G16B16A16_FLOAT":
            return c.astype(np.float32).astype(np.float16).astype(np.float64)
        if fmt == "R8G8B8A8_UNORM":
            return np.rint(np.clip(c, 0, 1) * 255) / 255
        if fmt == "R8G8B8A8_UNORM_SRGB":
            out = c.copy()
            out[:3] = _linear(np.rint(_srgb(c[:3]) * 255) / 255)
            out[3] = np.rint(np.clip(c[3], 0, 1) * 255) / 255
            return out
        return c.astype(np.float32).astype(np.float64)

    expected = store(clear)
    for _ in range(8):
        dev.draw(quad_tris(0, 0, 8, 4, 8, 4), stencil_pso(depth=False, blend=blend), color=src)
        rgb = src[:3] * src[3] + expected[:3] * (1 - src[3])
        alpha = src[3] + expected[3] * (1 - src[3])
        expected = store(np.array([*rgb, alpha]))
    got = dev.color.astype(np.float64)
    tol = 1e-6 if fmt != "R8G8B8A8_UNORM_SRGB" else 2e-6
    assert np.abs(got - expected).max() <= tol, (fmt, got[0, 0], expected)
    if fmt == "R8G8B8A8_UNORM":
        codes = got * 255
        assert np.abs(codes - np.rint(codes)).max() < 1e-3  # whole 8-bit codes
    if fmt != "R32G32B32A32_FLOAT":  # the rounding after each layer shows
        exact = clear.copy()
        for _ in range(8):
            exact = np.array([*(src[:3] * src[3] + exact[:3] * (1 - src[3])), src[3] + exact[3] * (1 - src[3])])
        assert np.abs(got[0, 0] - exact).max() > 1e-7


def test_unorm_clamps_the_blend_inputs_and_formats_are_checked(make_device):
    dev = make_device(4, 4, color_format="R8G8B8A8_UNORM")
    dev.clear_render_target((0.2, 0.2, 0.2, 1.0))
    add = BlendDesc(True, Blend.ONE, Blend.ONE, BlendOp.ADD, 0xF, Blend.ONE, Blend.ZERO, BlendOp.ADD)
    dev.draw(quad_tris(0, 0, 4, 4, 4, 4), stencil_pso(depth=False, blend=add), color=(3.0, -1.0, 0.5, 1.0))
    # src clamped to (1, 0, 0.5) before the add: (1, 0.2, 0.7) stored as 8-bit codes.
    assert np.allclose(dev.color[0, 0], (1.0, 51 / 255, 178 / 255, 1.0), atol=1e-6)
    with pytest.raises(ValueError, match="color_format"):
        make_device(4, 4, color_format="B5G6R5")
