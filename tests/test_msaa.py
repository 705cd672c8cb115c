"""D3D12 MSAA on both devices: 1, 2, 4 and 8 samples at the standard sample positions,
coverage, depth and stencil per sample, colour shaded once per pixel at its centre, the
resolve, and whole pass sequences at every count.

Expected values come from the geometry (which sample positions lie on which side of an
edge, worked out by hand below) and from an identity that holds for any rasterizer that
follows the rules: sample i of an S-sample target is the one-sample target of the same
draws moved by minus sample i's offset (positions snap to 1/256 pixel, offsets are
sixteenths, so the move is exact). The reference device is held to both exactly; the GPU
to >= 99.9 % of samples (the issue's bar) and its colour to the reference's."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext
from test_core_raster import px_to_clip, quad_tris, stencil_pso

from addon.core.depth_stencil import ComparisonFunc as F
from addon.core.depth_stencil import StencilOp as Op
from addon.core.raster import (
    SAMPLE_COUNTS,
    STANDARD_SAMPLE_POSITIONS,
    Blend,
    BlendDesc,
    BlendOp,
    ReferenceDevice,
    resolve_samples,
    sample_offsets,
    srgb_decode,
    srgb_encode,
)

SAMPLES_OK = 0.999
ALPHA_BLEND = BlendDesc(True, Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, BlendOp.ADD,
                        Blend.ONE, Blend.INV_SRC_ALPHA, BlendOp.ADD)


def test_the_standard_sample_positions_are_d3d12s():
    """D3D12_STANDARD_MULTISAMPLE_PATTERN as fractions of the pixel from its top-left
    corner (the table the D3D and Vulkan specifications print), in sample order."""
    corner = {n: [tuple(float(v) for v in p) for p in sample_offsets(n) + 0.5] for n in SAMPLE_COUNTS}
    assert corner[1] == [(0.5, 0.5)]
    assert corner[2] == [(0.75, 0.75), (0.25, 0.25)]
    assert corner[4] == [(0.375, 0.125), (0.875, 0.375), (0.125, 0.625), (0.625, 0.875)]
    assert corner[8] == [(0.5625, 0.3125), (0.4375, 0.6875), (0.8125, 0.5625), (0.3125, 0.1875),
                         (0.1875, 0.8125), (0.0625, 0.4375), (0.6875, 0.9375), (0.9375, 0.0625)]
    assert set(STANDARD_SAMPLE_POSITIONS) == set(SAMPLE_COUNTS) == {1, 2, 4, 8}
    with pytest.raises(ValueError, match="sample_count"):
        ReferenceDevice(4, 4, sample_count=3)


# The right edge of a rectangle at x = 10 + 5/16 crosses pixel column 10 (centre 10.5).
EDGE_X = 10 + 5 / 16
# Samples of column 10 left of it, by the table above: 2x: 10.25 (sample 1); 4x: 10.125
# (sample 2); 8x: 10.1875 and 10.0625 (samples 4, 5), while sample 3 lies exactly on the
# edge (10.3125): a right edge is not a top-left edge, so it is not covered.
COVERED_IN_COLUMN_10 = {1: [], 2: [1], 4: [2], 8: [4, 5]}


@pytest.mark.parametrize("count", SAMPLE_COUNTS)
def test_an_edge_covers_exactly_the_samples_on_its_side(make_device, count):
    dev = make_device(16, 8, sample_count=count)
    dev.clear_render_target((0.0, 0.0, 0.0, 0.0))
    dev.draw(quad_tris(2, 2, EDGE_X, 6, 16, 8), stencil_pso(ok=Op.INCR, depth=False), 0, (1.0, 0.0, 0.0, 1.0))
    stencil = dev.stencil_samples
    assert stencil.shape == (count, 8, 16)
    column = stencil[:, 2:6, 10]
    expected = np.zeros(count, dtype=bool)
    expected[COVERED_IN_COLUMN_10[count]] = True
    assert np.array_equal(column, np.repeat(expected[:, None], 4, axis=1).astype(np.uint8))
    # Columns 2-9, rows 2-5: every sample (the nearest sample is 1/16 px inside).
    assert np.all(stencil[:, 2:6, 2:10] == 1)
    assert np.all(stencil[:, :2] == 0) and np.all(stencil[:, 6:] == 0) and np.all(stencil[:, :, 11:] == 0)
    # The resolve: the covered fraction of red, 0 or 1 elsewhere.
    k = len(COVERED_IN_COLUMN_10[count])
    assert np.allclose(dev.color[2:6, 10, 0], k / count, atol=1e-6)
    assert np.allclose(dev.color[2:6, 2:10], (1.0, 0.0, 0.0, 1.0))
    assert np.array_equal(dev.stencil, stencil[0])  # the per-pixel stencil is sample 0's


def test_colour_is_shaded_once_at_the_pixel_centre(make_device):
    """Red grows with x (r = x / 16 at a vertex): every covered sample of column 10 holds
    the value at the pixel centre 10.5, which lies outside the rectangle; the resolve
    mixes it with the clear colour by coverage (D3D's default interpolation)."""
    count = 8
    dev = make_device(16, 8, sample_count=count)
    dev.clear_render_target((0.0, 0.0, 1.0, 1.0))
    tris = quad_tris(2, 2, EDGE_X, 6, 16, 8)
    x = (tris[..., 0] + 1) / 2 * 16
    colors = np.stack([x / 16, np.zeros_like(x), np.zeros_like(x), np.ones_like(x)], axis=-1)
    dev.draw(tris, stencil_pso(depth=False), 0, colors)
    samples = dev.color_samples[:, 3, 10]
    for s in range(count):
        want = (10.5 / 16, 0.0, 0.0, 1.0) if s in COVERED_IN_COLUMN_10[count] else (0.0, 0.0, 1.0, 1.0)
        assert np.allclose(samples[s], want, atol=1e-5), (s, samples[s])
    assert np.allclose(dev.color[3, 10], (10.5 / 16 * 2 / 8, 0.0, 6 / 8, 1.0), atol=1e-5)
    assert np.allclose(dev.color[3, 4, 0], 4.5 / 16, atol=1e-5)  # inside: the centre's value too


def _grid_triangles(rng, n, width, height):
    """Triangles with screen coordinates on the 1/256 grid and w = 1: moving them by a
    sample offset is exact in float64."""
    sx = rng.integers(-8 * 256, (width + 8) * 256, (n, 3)) / 256.0
    sy = rng.integers(-8 * 256, (height + 8) * 256, (n, 3)) / 256.0
    z = rng.uniform(0.05, 0.95, (n, 3))
    return np.stack([sx / width * 2 - 1, 1 - sy / height * 2, z, np.ones_like(z)], axis=-1)


def _shifted(tris, offset, width, height):
    out = tris.copy()
    out[..., 0] -= 2 * offset[0] / width * out[..., 3]
    out[..., 1] += 2 * offset[1] / height * out[..., 3]
    return out


@pytest.mark.parametrize("count", (2, 4, 8))
def test_each_sample_is_the_one_sample_target_moved_by_its_offset(make_device, count):
    """Depth test, stencil ops and blending per sample, over overlapping triangles with
    one colour each: every sample plane equals a one-sample reference render of the same
    draws moved by minus that sample's offset."""
    width, height = 48, 32
    rng = np.random.default_rng(count)
    draws = []
    for i in range(5):
        n = 12
        tris = _grid_triangles(rng, n, width, height)
        colors = np.concatenate([rng.uniform(0, 1, (n, 3)), rng.uniform(0.3, 1, (n, 1))], axis=1)
        pso = stencil_pso(ok=(Op.INCR, Op.INVERT, Op.REPLACE, Op.INCR_SAT, Op.DECR)[i], dfail=Op.INCR,
                          depth_func=(F.LESS, F.GREATER_EQUAL, F.LESS_EQUAL, F.ALWAYS, F.LESS)[i],
                          blend=ALPHA_BLEND if i % 2 else None)
        draws.append((tris, pso, int(rng.integers(0, 256)), colors))
    dev = make_device(width, height, sample_count=count)
    dev.clear_render_target((0.1, 0.2, 0.3, 1.0))
    dev.clear_depth_stencil(depth_value=0.6, stencil_value=3)
    for tris, pso, ref, colors in draws:
        dev.draw(tris, pso, ref, colors)
    stencil, depth, color = dev.stencil_samples, dev.depth_samples, dev.color_samples
    same_stencil = same_depth = same_color = 0.0
    for s, offset in enumerate(sample_offsets(count)):
        one = ReferenceDevice(width, height)
        one.clear_render_target((0.1, 0.2, 0.3, 1.0))
        one.clear_depth_stencil(depth_value=0.6, stencil_value=3)
        for tris, pso, ref, colors in draws:
            one.draw(_shifted(tris, offset, width, height), pso, ref, colors)
        same_stencil += np.mean(stencil[s] == one.stencil) / count
        # The GPU interpolates depth in float32: within 1e-6 (test_gpu_executor's bar).
        same_depth += np.mean(np.abs(depth[s] - one.depth) <= (0.0 if isinstance(dev, ReferenceDevice) else 1e-6)) / count
        same_color += np.mean(np.abs(color[s] - one.color).max(axis=2) <= 1e-5) / count
    if isinstance(dev, ReferenceDevice):
        assert same_stencil == same_depth == same_color == 1.0
    else:
        assert min(same_stencil, same_depth, same_color) >= SAMPLES_OK, (same_stencil, same_depth, same_color)
    assert np.mean(stencil != 3) > 0.3  # the draws did something


@pytest.mark.parametrize("fmt", ["R32G32B32A32_FLOAT", "R16G16B16A16_FLOAT", "R8G8B8A8_UNORM",
                                 "R8G8B8A8_UNORM_SRGB"])
def test_the_resolve_is_the_mean_of_the_samples_stored_in_the_format(make_device, fmt):
    """Half the samples white, half black: the resolve is 0.5 as the format stores it
    (8-bit: code 128 = rint(127.5) to even; sRGB: the mean is taken in linear light, then
    encoded: code rint(255 · srgb(0.5)) = 188)."""
    dev = make_device(4, 4, color_format=fmt, sample_count=2)
    dev.clear_render_target((0.0, 0.0, 0.0, 1.0))
    dev.draw(px_to_clip([[(0, 0), (4, 0), (0, 4)]], 4, 4), stencil_pso(depth=False), 0, (1.0, 1.0, 1.0, 1.0))
    # The pixels (row i, column 3 - i) have their centre on the hypotenuse x + y = 4:
    # sample 1 (-1/4, -1/4 from it) is inside, sample 0 (+1/4, +1/4) outside.
    samples = dev.color_samples
    for i in range(4):
        assert samples[1, i, 3 - i, 0] == 1.0 and samples[0, i, 3 - i, 0] == 0.0
    resolved = dev.color[np.arange(4), 3 - np.arange(4), 0]
    if fmt == "R8G8B8A8_UNORM":
        want = 128 / 255
    elif fmt == "R8G8B8A8_UNORM_SRGB":
        code = np.rint(255 * (1.055 * 0.5 ** (1 / 2.4) - 0.055))
        assert code == 188
        want = ((code / 255 + 0.055) / 1.055) ** 2.4
    else:
        want = 0.5
    assert np.allclose(resolved, want, atol=1e-6), (resolved, want)
    assert np.allclose(dev.color[0, 0, :3], 1.0) and np.allclose(dev.color[3, 3, :3], 0.0)


def test_resolve_samples_rules():
    s = np.zeros((4, 1, 2, 4), dtype=np.float32)
    s[:3, 0, 0] = 1.0
    assert np.allclose(resolve_samples(s, "R32G32B32A32_FLOAT")[0, 0], 0.75)
    assert np.allclose(resolve_samples(s, "R8G8B8A8_UNORM")[0, 0], np.rint(0.75 * 255) / 255)
    srgb = resolve_samples(s, "R8G8B8A8_UNORM_SRGB")[0, 0]
    assert np.isclose(srgb[0], srgb_decode(np.rint(srgb_encode(0.75) * 255) / 255), atol=1e-7)
    assert np.array_equal(resolve_samples(s[:1], "R8G8B8A8_UNORM"), s[0])  # one sample: itself


def _jittered(scene, offset, width, height):
    """``scene`` seen through a projection moved by minus ``offset`` pixels."""
    from addon.core.shading import Camera, SceneData

    shift = np.eye(4)
    shift[0, 3] = -2 * offset[0] / width
    shift[1, 3] = 2 * offset[1] / height
    camera = Camera(scene.camera.view, shift @ scene.camera.projection)
    return SceneData(scene.meshes, scene.lights, camera, scene.ambient, scene.background)


@pytest.mark.parametrize("book", [False, True], ids=["recursive", "book"])
@pytest.mark.parametrize("count", (4, 8))
def test_the_mirror_and_shadow_sequence_at_any_sample_count(make_device, count, book):
    """The whole sequence (mirrors to depth 2, clip planes, shadows, blending; and the
    book's draw list), the
    stencil compared after every pass: each sample's is the one-sample sequence seen
    through a camera moved by minus its offset; the GPU agrees with the reference on
    >= 99.9 % of samples and its resolved colour within 1/255 on >= 99.5 % of pixels.

    The passes' scissor rects are dropped: D3D scissors whole pixels, so at a rect's
    border a moved one-sample render is not a sample plane (and the rects only bound
    where a pass can matter)."""
    import dataclasses

    from addon.core.passes import DrawPass, SequenceOptions, run_passes, stencil_passes
    from addon.core.primitives import classic_scene

    width, height = 120, 80
    scene, geo, mirrors, casters, receivers = classic_scene(width, height, 12, 6)
    options = SequenceOptions.classic() if book else SequenceOptions(mirror_depth=2)

    def sequence(sc):
        return [dataclasses.replace(p, scissor=None) if isinstance(p, DrawPass) else p
                for p in stencil_passes(sc, geo, mirrors, casters, receivers, options)]

    seq = sequence(scene)

    def run(device, sc, passes):
        after = []
        run_passes(device, sc, passes, lambda i, p, d: after.append(d.stencil_samples.copy()))
        return np.stack(after)  # (pass, sample, row, column)

    dev = make_device(width, height, sample_count=count)
    stencil = run(dev, scene, seq)
    # Marks at two levels and shadow bits; the book's stencil holds 0 and 1.
    assert len(np.unique(stencil)) == 2 if book else len(np.unique(stencil)) > 2
    if not isinstance(dev, ReferenceDevice):
        ref = ReferenceDevice(width, height, sample_count=count)
        ref_stencil = run(ref, scene, seq)
        assert np.mean(stencil == ref_stencil) >= SAMPLES_OK
        close = np.abs(dev.color - ref.color).max(axis=2) <= 1 / 255
        assert np.mean(close) >= 0.995, np.mean(close)
        return
    agree = []
    for s, offset in enumerate(sample_offsets(count)):
        moved = _jittered(scene, offset, width, height)
        one = run(ReferenceDevice(width, height), moved, sequence(moved))
        agree.append(np.mean(stencil[:, s] == one[:, 0]))
    # The moved projection is rounded once more than the shifted positions are: a
    # sample exactly on an edge could fall the other way (none did when written).
    assert min(agree) >= 0.9999, agree
    # Anti-aliasing: where a pixel's samples differ, the resolve mixes them.
    mixed = np.any(stencil[:, 1:] != stencil[:, :1], axis=(0, 1))
    assert 0.005 < mixed.mean() < 0.3, mixed.mean()


def test_the_device_pool_counts_sample_planes(gpu_ready):
    """The pool of GPU devices keeps at most MAX_DEVICES and at most MAX_PLANES sample
    planes in all: an 8x device pushes every other out, and a one-sample one it."""
    runtime = ext("addon.runtime")
    for size in (40, 48):
        runtime.gpu_device(size, size, "D24_UNORM_S8_UINT")
    assert runtime.pooled_device(40, 40) is not None and runtime.pooled_device(48, 48) is not None
    runtime.gpu_device(40, 40, "D24_UNORM_S8_UINT", sample_count=8)
    assert runtime.pooled_device(40, 40, sample_count=8) is not None
    assert runtime.pooled_device(40, 40) is None and runtime.pooled_device(48, 48) is None
    runtime.gpu_device(48, 48, "D24_UNORM_S8_UINT")
    assert runtime.pooled_device(40, 40, sample_count=8) is None
    planes = sum(d.sample_count for d in runtime._DEVICES.values())
    assert planes <= runtime.MAX_PLANES and len(runtime._DEVICES) <= runtime.MAX_DEVICES
