"""The reference device: a CPU rasterizer and output merger with exact D3D12 semantics.

This is the oracle the GPU executor is held to. Conventions:
- Input triangles are D3D clip-space positions ``(N, 3, 4)``; visible when
  ``-w <= x, y <= w`` and ``0 <= z <= w``. Triangles are clipped (never wrapped) at
  z = 0, z = w and an optional per-vertex user clip distance (``SV_ClipDistance``).
- Viewport: the whole target, depth range [0, 1]. Screen x grows right, y grows down,
  row 0 is the top row. Vertex positions are snapped to 1/256 pixel (D3D's 8 bits of
  sub-pixel precision), so edge functions are evaluated exactly in float64.
- A sample is covered when it is inside the triangle, or on an edge that is a top or
  left edge (D3D's top-left rule). With one sample per pixel the sample is the pixel
  centre; with 2, 4 or 8 (MSAA) they sit at D3D12's standard sample positions
  (``STANDARD_SAMPLE_POSITIONS``). Depth is z/w interpolated linearly in screen space at
  each sample; depth and stencil are tested and written per sample.
- The pixel shader runs once per pixel with at least one covered sample, with its
  attributes interpolated perspective-correctly at the pixel centre (D3D's default
  ``linear`` interpolation, also when the centre lies outside the triangle); its colour
  is blended into every covered sample that passes the tests. ``color`` is the resolve
  (``resolve_samples``), ``depth`` and ``stencil`` are sample 0.
- Fragments reach the output merger strictly in submission order, also within one draw:
  a later triangle sees the stencil, depth and colour written by an earlier one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np
import numpy.typing as npt

from .depth_stencil import (
    DepthStencilDesc,
    DepthStencilOpDesc,
    apply_stencil_op,
    as_enum,
    check_byte,
    compare,
)
from .errors import D3D12_MAX_TEXTURE_DIMENSION, TargetSizeError

__all__ = [
    "COLOR_FORMATS",
    "DEPTH_FORMATS",
    "SAMPLE_COUNTS",
    "STANDARD_SAMPLE_POSITIONS",
    "Blend",
    "BlendDesc",
    "BlendOp",
    "CullMode",
    "PipelineState",
    "RasterizerDesc",
    "ReferenceDevice",
    "quantize_depth",
    "resolve_samples",
    "sample_offsets",
    "srgb_decode",
    "srgb_encode",
    "store_color",
]

FloatArray = npt.NDArray[np.float64]
Rect = tuple[int, int, int, int]

DEPTH_FORMATS = ("D24_UNORM_S8_UINT", "D32_FLOAT_S8X24_UINT")
_D24_MAX = float(2**24 - 1)
_SUBPIXEL = 256.0
_GUARD_BAND = 4.0
# Upper bound of bounding-box pixels examined at once (memory per batch ~ 100 B/pixel).
_FRAGMENT_BATCH = 1 << 20


class Blend(IntEnum):
    ZERO = 1
    ONE = 2
    SRC_COLOR = 3
    INV_SRC_COLOR = 4
    SRC_ALPHA = 5
    INV_SRC_ALPHA = 6
    DEST_ALPHA = 7
    INV_DEST_ALPHA = 8
    DEST_COLOR = 9
    INV_DEST_COLOR = 10
    SRC_ALPHA_SAT = 11


class BlendOp(IntEnum):
    ADD = 1
    SUBTRACT = 2
    REV_SUBTRACT = 3
    MIN = 4
    MAX = 5


class CullMode(IntEnum):
    NONE = 1
    FRONT = 2
    BACK = 3


@dataclass(frozen=True)
class BlendDesc:
    """One render target's ``D3D12_RENDER_TARGET_BLEND_DESC``; defaults are D3D12's.

    ``src_blend``/``dest_blend``/``blend_op`` act on RGB, the ``*_alpha`` fields on A
    (for A a ``*_COLOR`` factor means the matching alpha). The write mask has bits
    R=1, G=2, B=4, A=8.
    """

    blend_enable: bool = False
    src_blend: Blend = Blend.ONE
    dest_blend: Blend = Blend.ZERO
    blend_op: BlendOp = BlendOp.ADD
    render_target_write_mask: int = 0xF
    src_blend_alpha: Blend = Blend.ONE
    dest_blend_alpha: Blend = Blend.ZERO
    blend_op_alpha: BlendOp = BlendOp.ADD

    def __post_init__(self) -> None:
        object.__setattr__(self, "blend_enable", bool(self.blend_enable))
        for name in ("src_blend", "dest_blend", "src_blend_alpha", "dest_blend_alpha"):
            object.__setattr__(self, name, as_enum(Blend, getattr(self, name), name))
        for name in ("blend_op", "blend_op_alpha"):
            object.__setattr__(self, name, as_enum(BlendOp, getattr(self, name), name))
        mask = self.render_target_write_mask
        if not isinstance(mask, (int, np.integer)) or not 0 <= int(mask) <= 0xF:
            raise ValueError(f"render_target_write_mask must be in 0..15, got {mask!r}")

    @classmethod
    def alpha_blend(cls, write_mask: int = 0xF) -> BlendDesc:
        """Transparency: RGB ``src*a + dst*(1-a)``; A ``a + dst_a*(1-a)`` ("over")."""
        return cls(
            True, Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, BlendOp.ADD, write_mask,
            Blend.ONE, Blend.INV_SRC_ALPHA, BlendOp.ADD,
        )

    @classmethod
    def no_color(cls) -> BlendDesc:
        """Colour writes off (``RenderTargetWriteMask = 0``)."""
        return cls(render_target_write_mask=0)


@dataclass(frozen=True)
class RasterizerDesc:
    """The parts of ``D3D12_RASTERIZER_DESC`` that matter here; defaults are D3D12's.

    Depth bias (D3D12's rules, added to each fragment's depth before the depth test,
    then clamped to [0, 1]): ``depth_bias · r + slope_scaled_depth_bias · MaxDepthSlope``
    with r = float32(1 / (2^24 - 1)) for D24 UNORM and r = 2^(e − 23) for FLOAT, e the exponent of the
    largest depth of the triangle's vertices; MaxDepthSlope = max(|∂z/∂x|, |∂z/∂y|) in
    pixels; a ``depth_bias_clamp`` > 0 caps the bias, < 0 floors it, 0 leaves it.
    """

    cull_mode: CullMode = CullMode.BACK
    front_counter_clockwise: bool = False
    depth_bias: int = 0
    depth_bias_clamp: float = 0.0
    slope_scaled_depth_bias: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "cull_mode", as_enum(CullMode, self.cull_mode, "cull_mode"))
        object.__setattr__(self, "front_counter_clockwise", bool(self.front_counter_clockwise))
        object.__setattr__(self, "depth_bias", int(self.depth_bias))
        object.__setattr__(self, "depth_bias_clamp", float(self.depth_bias_clamp))
        object.__setattr__(self, "slope_scaled_depth_bias", float(self.slope_scaled_depth_bias))

    @property
    def biased(self) -> bool:
        return self.depth_bias != 0 or self.slope_scaled_depth_bias != 0.0


def depth_bias(triangles: npt.ArrayLike, rasterizer: RasterizerDesc, depth_format: str, width: int,
               height: int) -> npt.NDArray[np.float64]:
    """Per triangle (N,) the D3D12 depth bias of clip-space ``triangles`` (N, 3, 4).

    The slope comes from the triangle's plane in homogeneous terms (z = a x + b y + c w
    over the triangle, so z/w = a X + b Y + c on screen): exact for triangles crossing
    the eye plane too, where per-vertex z/w is meaningless. The FLOAT exponent uses the
    largest depth of the vertices in front of the eye.
    """
    t = np.asarray(triangles, dtype=np.float64)
    n = t.shape[0]
    rs = rasterizer
    m = t[:, :, [0, 1, 3]]
    det = np.linalg.det(m)
    ok = np.abs(det) > 1e-300
    coef = np.zeros((n, 3))
    if np.any(ok):
        coef[ok] = np.linalg.solve(m[ok], t[ok][:, :, 2:3])[:, :, 0]
    slope = np.maximum(np.abs(coef[:, 0]) * 2.0 / width, np.abs(coef[:, 1]) * 2.0 / height)
    if depth_format == "D24_UNORM_S8_UINT":
        # "The minimum representable value > 0 in the depth-buffer format converted to
        # float32": float32(1 / (2^24 - 1)) = 2^-24 · (1 + 2^-23), not 2^-24 (they differ
        # at rounding ties: z = 0.5 with DepthBias 1 is code 8388609).
        unit = np.full(n, float(np.float32(1.0 / _D24_MAX)))
    else:
        w = t[:, :, 3]
        z = np.where(w > 0, np.clip(t[:, :, 2] / np.where(w > 0, w, 1.0), 0.0, 1.0), 0.0)
        largest = z.max(axis=1)
        _, exponent = np.frexp(largest)  # largest = mantissa · 2^exponent, mantissa in [0.5, 1)
        unit = np.where(largest > 0, np.ldexp(1.0, exponent - 1 - 23), 2.0 ** -149)
    bias = rs.depth_bias * unit + rs.slope_scaled_depth_bias * slope
    if rs.depth_bias_clamp > 0:
        bias = np.minimum(bias, rs.depth_bias_clamp)
    elif rs.depth_bias_clamp < 0:
        bias = np.maximum(bias, rs.depth_bias_clamp)
    return np.asarray(bias)


@dataclass(frozen=True)
class PipelineState:
    depth_stencil: DepthStencilDesc = field(default_factory=DepthStencilDesc)
    blend: BlendDesc = field(default_factory=BlendDesc)
    rasterizer: RasterizerDesc = field(default_factory=RasterizerDesc)


def quantize_depth(depth: npt.ArrayLike, depth_format: str) -> npt.NDArray[np.generic]:
    """Depth as stored: uint32 24-bit UNORM codes (round to nearest) or float32."""
    d = np.clip(np.asarray(depth, dtype=np.float64), 0.0, 1.0) + 0.0  # +0.0: no -0.0
    if depth_format == "D24_UNORM_S8_UINT":
        return np.asarray(np.rint(d * _D24_MAX), dtype=np.uint32)
    return np.asarray(d, dtype=np.float32)


# A pixel shader: (interpolated attributes (M, C), front-facing (M,) bool) -> (RGBA (M, 4),
# kept (M,) bool). "Front" is D3D's (the rasterizer state's winding), as SV_IsFrontFace.
FragmentShader = Callable[[npt.NDArray[np.float64], npt.NDArray[np.bool_]],
                          tuple[npt.NDArray[np.float64], npt.NDArray[np.bool_]]]


def clip_rects(rects: Sequence[Rect] | None, width: int, height: int) -> list[Rect]:
    """D3D12_RECTs (left, top, right, bottom; right/bottom exclusive) intersected with
    the target, as D3D12 clears and scissors them: every coordinate is clamped into the
    target, and a rect that keeps no pixel is dropped (a rect above or left of the
    target clears nothing). None means the whole target. ValueError for a malformed rect."""
    if rects is None:
        return [(0, 0, width, height)]
    out = []
    for rect in rects:
        if len(rect) != 4:
            raise ValueError(f"a rect is (left, top, right, bottom), got {rect!r}")
        left, top, right, bottom = (int(v) for v in rect)
        left, right = min(max(left, 0), width), min(max(right, 0), width)
        top, bottom = min(max(top, 0), height), min(max(bottom, 0), height)
        if left < right and top < bottom:
            out.append((left, top, right, bottom))
    return out


def scissor_rect(scissor: Rect | None, width: int, height: int) -> Rect:
    """A draw's scissor D3D12_RECT clamped to the target; None means the whole target;
    a scissor outside the target is (0, 0, 0, 0): nothing is drawn."""
    kept = clip_rects(None if scissor is None else (scissor,), width, height)
    return kept[0] if kept else (0, 0, 0, 0)


def _clip(
    attrs: FloatArray, origin: npt.NDArray[np.int64], dist: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Clip triangles ``attrs`` (N, 3, K) against ``dist >= 0`` (N, 3), keeping winding.

    Attributes are interpolated linearly (clip-space linear = perspective-correct).
    Returns the new attributes and, for each output triangle, its source index.
    """
    inside = dist >= 0.0
    count = inside.sum(axis=1)
    keep = count == 3
    out_attrs = [attrs[keep]]
    out_origin = [origin[keep]]
    for n_inside in (1, 2):
        sel = np.nonzero(count == n_inside)[0]
        if sel.size == 0:
            continue
        a = attrs[sel]
        d = dist[sel]
        ins = inside[sel]
        # Rotate so vertex 0 is the odd one out (inside for 1, outside for 2).
        first = np.argmax(ins, axis=1) if n_inside == 1 else np.argmin(ins, axis=1)
        idx = (first[:, None] + np.arange(3)[None, :]) % 3
        a = np.take_along_axis(a, idx[:, :, None], axis=1)
        d = np.take_along_axis(d, idx, axis=1)
        v0, v1, v2 = a[:, 0], a[:, 1], a[:, 2]
        t01 = (d[:, 0] / (d[:, 0] - d[:, 1]))[:, None]
        t02 = (d[:, 0] / (d[:, 0] - d[:, 2]))[:, None]
        p01 = v0 + t01 * (v1 - v0)
        p02 = v0 + t02 * (v2 - v0)
        if n_inside == 1:
            out_attrs.append(np.stack([v0, p01, p02], axis=1))
            out_origin.append(origin[sel])
        else:
            first_tri = np.stack([p01, v1, v2], axis=1)
            second_tri = np.stack([p01, v2, p02], axis=1)
            pair = np.stack([first_tri, second_tri], axis=1).reshape(-1, 3, a.shape[2])
            out_attrs.append(pair)
            out_origin.append(np.repeat(origin[sel], 2))
    new_attrs = np.concatenate(out_attrs, axis=0)
    new_origin = np.concatenate(out_origin, axis=0)
    order = np.argsort(new_origin, kind="stable")
    return new_attrs[order], new_origin[order]


def _vertex_colors(color: npt.ArrayLike, n: int, attributes: bool = False) -> FloatArray:
    c = np.asarray(color, dtype=np.float64)
    if attributes and c.ndim == 3 and c.shape[:2] == (n, 3) and c.shape[2] >= 1:
        return c.copy()  # a pixel shader's inputs: any number of attributes per vertex
    if c.shape == (4,):
        return np.broadcast_to(c, (n, 3, 4)).copy()
    if c.shape == (n, 4):
        return np.repeat(c[:, None, :], 3, axis=1)
    if c.shape == (n, 3, 4):
        return c.copy()
    raise ValueError(f"color must have shape (4,), ({n}, 4) or ({n}, 3, 4), got {c.shape}")


def _blend_factor(
    factor: Blend, src: npt.NDArray[np.float32], dst: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    one = np.ones_like(src)
    sa = src[:, 3:4]
    da = dst[:, 3:4]
    if factor == Blend.ZERO:
        return np.zeros_like(src)
    if factor == Blend.ONE:
        return one
    if factor == Blend.SRC_COLOR:
        return src
    if factor == Blend.INV_SRC_COLOR:
        return one - src
    if factor == Blend.SRC_ALPHA:
        return np.broadcast_to(sa, src.shape)
    if factor == Blend.INV_SRC_ALPHA:
        return np.broadcast_to(1 - sa, src.shape)
    if factor == Blend.DEST_ALPHA:
        return np.broadcast_to(da, src.shape)
    if factor == Blend.INV_DEST_ALPHA:
        return np.broadcast_to(1 - da, src.shape)
    if factor == Blend.DEST_COLOR:
        return dst
    if factor == Blend.INV_DEST_COLOR:
        return one - dst
    sat = np.minimum(sa, 1 - da)  # SRC_ALPHA_SAT
    return np.concatenate([np.broadcast_to(sat, (src.shape[0], 3)), one[:, 3:4]], axis=1)


def _blend_op(
    op: BlendOp, s: npt.NDArray[np.float32], d: npt.NDArray[np.float32],
    src: npt.NDArray[np.float32], dst: npt.NDArray[np.float32],
) -> npt.NDArray[np.float32]:
    if op == BlendOp.ADD:
        return s + d
    if op == BlendOp.SUBTRACT:
        return s - d
    if op == BlendOp.REV_SUBTRACT:
        return d - s
    if op == BlendOp.MIN:  # factors are ignored by MIN and MAX
        return np.minimum(src, dst)
    return np.maximum(src, dst)


def blend_colors(
    desc: BlendDesc, src: npt.NDArray[np.float32], dst: npt.NDArray[np.float32]
) -> npt.NDArray[np.float32]:
    """The colour the output merger writes for fragments ``src`` over ``dst`` (M, 4)."""
    if not desc.blend_enable:
        result = src
    else:
        rgb = _blend_op(
            desc.blend_op,
            src * _blend_factor(desc.src_blend, src, dst),
            dst * _blend_factor(desc.dest_blend, src, dst),
            src,
            dst,
        )
        alpha = _blend_op(
            desc.blend_op_alpha,
            src * _blend_factor(desc.src_blend_alpha, src, dst),
            dst * _blend_factor(desc.dest_blend_alpha, src, dst),
            src,
            dst,
        )
        result = np.concatenate([rgb[:, :3], alpha[:, 3:4]], axis=1)
    mask = desc.render_target_write_mask
    if mask != 0xF:
        channels = np.array([(mask >> i) & 1 for i in range(4)], dtype=bool)
        result = np.where(channels[None, :], result, dst)
    return np.asarray(result, dtype=np.float32)


SAMPLE_COUNTS = (1, 2, 4, 8)
# D3D12_STANDARD_MULTISAMPLE_PATTERN: sample i's offset from the pixel centre in 1/16
# pixel, x right, y down (the same table as Vulkan's standard sample locations).
STANDARD_SAMPLE_POSITIONS: dict[int, tuple[tuple[int, int], ...]] = {
    1: ((0, 0),),
    2: ((4, 4), (-4, -4)),
    4: ((-2, -6), (6, -2), (-6, 2), (2, 6)),
    8: ((1, -3), (-1, 3), (5, 1), (-3, -5), (-5, 5), (-7, -1), (3, 7), (7, -7)),
}


def check_sample_count(sample_count: int) -> int:
    """``sample_count`` as an int, or ``ValueError`` naming the counts D3D12 guarantees."""
    if isinstance(sample_count, bool) or int(sample_count) != sample_count or int(sample_count) not in SAMPLE_COUNTS:
        raise ValueError(f"sample_count must be one of {SAMPLE_COUNTS}, got {sample_count!r}")
    return int(sample_count)


def sample_offsets(sample_count: int) -> FloatArray:
    """(S, 2) offsets of the standard sample positions from the pixel centre, in pixels
    (x right, y down, multiples of 1/16)."""
    return np.asarray(STANDARD_SAMPLE_POSITIONS[check_sample_count(sample_count)], dtype=np.float64) / 16.0


def resolve_samples(samples: npt.ArrayLike | Sequence[npt.NDArray[np.float32]],
                    color_format: str) -> npt.NDArray[np.float32]:
    """``ResolveSubresource`` of S sample planes ((S, H, W, 4), or a sequence of S
    (H, W, 4) planes) into (H, W, 4) of ``color_format``: the mean of the samples' values
    as read (so in linear light for the _SRGB format), stored again as the format stores
    (``store_color``). One sample resolves to itself. Summed plane by plane in float64
    (S is a power of two: dividing by it is exact)."""
    planes = samples if isinstance(samples, (list, tuple)) else list(np.asarray(samples, dtype=np.float32))
    if len(planes) == 1:
        return np.array(planes[0], dtype=np.float32)
    total = np.array(planes[0], dtype=np.float64)
    for plane in planes[1:]:
        total += plane
    total *= 1.0 / len(planes)
    return store_color(total, color_format)


COLOR_FORMATS = ("R32G32B32A32_FLOAT", "R16G16B16A16_FLOAT", "R8G8B8A8_UNORM", "R8G8B8A8_UNORM_SRGB")


def srgb_encode(linear: npt.ArrayLike) -> FloatArray:
    """The sRGB transfer function (IEC 61966-2-1), linear [0, 1] -> encoded [0, 1]."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.asarray(np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055))


def srgb_decode(encoded: npt.ArrayLike) -> FloatArray:
    """The inverse of ``srgb_encode``."""
    c = np.asarray(encoded, dtype=np.float64)
    return np.asarray(np.where(c <= 0.04045, c / 12.92, np.power((c + 0.055) / 1.055, 2.4)))


def _unorm8(x: npt.ArrayLike) -> FloatArray:
    """D3D's FLOAT -> UNORM8 conversion (NaN -> 0, clamp, x · 255 rounded to nearest,
    ties to even), as the stored code / 255."""
    x = np.nan_to_num(np.asarray(x, dtype=np.float64), nan=0.0)
    return np.asarray(np.rint(np.clip(x, 0.0, 1.0) * 255.0) / 255.0)


# The 256 values an sRGB 8-bit code reads back as (D3D decodes on every read and blend).
_SRGB_TABLE = srgb_decode(np.arange(256) / 255.0).astype(np.float32)


def store_color(rgba: npt.ArrayLike, color_format: str) -> npt.NDArray[np.float32]:
    """What a render target of ``color_format`` holds after a write of ``rgba`` (..., 4),
    as the value a later read or blend sees: R32G32B32A32_FLOAT as is; R16G16B16A16_FLOAT
    rounded to half precision (nearest even); R8G8B8A8_UNORM clamped and quantised to 8
    bits per channel; R8G8B8A8_UNORM_SRGB with RGB encoded by the sRGB curve before the 8
    bits and decoded again on read (alpha is plain UNORM)."""
    c = np.asarray(rgba, dtype=np.float32)
    if color_format == "R32G32B32A32_FLOAT":
        return c
    if color_format == "R16G16B16A16_FLOAT":
        return c.astype(np.float16).astype(np.float32)
    if color_format == "R8G8B8A8_UNORM":
        return _unorm8(c).astype(np.float32)
    if color_format == "R8G8B8A8_UNORM_SRGB":
        out = np.empty(c.shape, dtype=np.float32)
        codes = np.rint(srgb_encode(np.nan_to_num(c[..., :3], nan=0.0)) * 255.0).astype(np.int64)
        out[..., :3] = _SRGB_TABLE[codes]
        out[..., 3] = _unorm8(c[..., 3])
        return out
    raise ValueError(f"color_format must be one of {COLOR_FORMATS}, got {color_format!r}")


def clamp_blend_inputs(src: npt.NDArray[np.float32], color_format: str) -> npt.NDArray[np.float32]:
    """The pixel shader's colour as the blender takes it for ``color_format``: clamped to
    [0, 1] for the UNORM formats (D3D clamps blend inputs to the target's range)."""
    if color_format.startswith("R8G8B8A8_UNORM"):
        return np.clip(np.nan_to_num(src, nan=0.0), 0.0, 1.0).astype(np.float32)
    return src


def _stencil_after(
    ops: npt.NDArray[np.int64], old: npt.NDArray[np.int32], ref: int, write_mask: int
) -> npt.NDArray[np.uint8]:
    """``apply_stencil_op`` with a per-fragment op (the one stencil-op table)."""
    return apply_stencil_op(ops, old, ref, write_mask)


def validate_clear_color(rgba: Sequence[float]) -> npt.NDArray[np.float32]:
    """The checked ``ClearRenderTargetView`` colour (every device): 4 finite floats."""
    value = np.asarray(rgba, dtype=np.float32)
    if value.shape != (4,) or not np.all(np.isfinite(value)):
        raise ValueError(f"clear colour must be 4 finite floats, got {rgba!r}")
    return value


def validate_clear_depth_stencil(depth_value: float, stencil_value: int) -> int:
    """The checked ``ClearDepthStencilView`` values (every device): depth in [0, 1],
    the stencil a byte (returned)."""
    if not (isinstance(depth_value, (int, float, np.floating)) and 0.0 <= depth_value <= 1.0):
        raise ValueError(f"depth clear value must be in [0, 1], got {depth_value!r}")
    return check_byte(stencil_value, "stencil clear value")


def validate_draw(
    triangles: npt.ArrayLike,
    stencil_ref: int,
    color: npt.ArrayLike,
    clip_distance: npt.ArrayLike | None,
    attributes: bool = False,
) -> tuple[FloatArray, int, FloatArray, FloatArray | None] | None:
    """The checked arguments of a draw, shared by every device: triangles (N, 3, 4),
    the stencil ref, per-vertex colours (N, 3, 4) and clip distances (N, 3, K) or None.
    None for an empty draw; ``ValueError`` naming the bad argument otherwise."""
    ref = check_byte(stencil_ref, "stencil ref")
    tris = np.asarray(triangles, dtype=np.float64)
    if tris.ndim != 3 or tris.shape[1:] != (3, 4):
        raise ValueError(f"triangles must have shape (N, 3, 4), got {tris.shape}")
    if not np.all(np.isfinite(tris)):
        raise ValueError("triangles contain a non-finite coordinate")
    n = tris.shape[0]
    if n == 0:
        return None
    colors = _vertex_colors(color, n, attributes)
    if clip_distance is None:
        return tris, ref, colors, None
    cd = np.asarray(clip_distance, dtype=np.float64)
    if cd.ndim == 2:
        cd = cd[:, :, None]
    if cd.ndim != 3 or cd.shape[:2] != (n, 3) or not np.all(np.isfinite(cd)):
        raise ValueError(f"clip_distance must be finite, shape ({n}, 3) or ({n}, 3, K), got {cd.shape}")
    return tris, ref, colors, cd


def check_target_size(width: int, height: int, depth_format: str, device: str) -> None:
    """Refuse what no D3D12 device creates: a size below 1×1 or above 16384 per side
    (``TargetSizeError`` names the limit), or an unknown depth format (``ValueError``)."""
    if int(width) < 1 or int(height) < 1:
        raise TargetSizeError(f"A render target must be at least 1×1 pixels, got {width}×{height}")
    if int(width) > D3D12_MAX_TEXTURE_DIMENSION or int(height) > D3D12_MAX_TEXTURE_DIMENSION:
        raise TargetSizeError(
            f"{int(width)}×{int(height)} is beyond {device}'s limit of {D3D12_MAX_TEXTURE_DIMENSION} pixels per "
            "side (D3D12's largest render target): lower the resolution (or its %) in Output Properties")
    if depth_format not in DEPTH_FORMATS:
        raise ValueError(f"depth_format must be one of {DEPTH_FORMATS}, got {depth_format!r}")


class ReferenceDevice:
    """A render target (RGBA float32) and a depth/stencil buffer, driven like D3D12.

    ``color_samples`` (S, H, W, 4) float32, ``depth_samples`` and ``stencil_samples``
    (S, H, W) are the buffers, one plane per sample (S = ``sample_count``), row 0 = top.
    ``color`` (H, W, 4) is their resolve; ``depth`` and ``stencil`` (H, W) are sample 0
    (the stated per-pixel rule of bakes). With one sample they are views of the buffers.
    ``fragments`` counts pixel-shader invocations that reached the output merger
    (pixels with a covered sample, not clipped, not culled).
    """

    def __init__(self, width: int, height: int, depth_format: str = "D24_UNORM_S8_UINT",
                 color_format: str = "R32G32B32A32_FLOAT", sample_count: int = 1):
        check_target_size(width, height, depth_format, "the reference device")
        if color_format not in COLOR_FORMATS:
            raise ValueError(f"color_format must be one of {COLOR_FORMATS}, got {color_format!r}")
        self.sample_count = check_sample_count(sample_count)
        self.width = int(width)
        self.height = int(height)
        self.depth_format = depth_format
        self.color_format = color_format
        shape = (self.sample_count, self.height, self.width)
        try:
            self.color_samples = np.zeros(shape + (4,), dtype=np.float32)
            self._depth = quantize_depth(np.ones(shape), depth_format)
            self.stencil_samples = np.zeros(shape, dtype=np.uint8)
        except MemoryError:
            need = self.sample_count * self.width * self.height * (16 + 8 + 8 + 1) / 2**30
            raise TargetSizeError(
                f"The reference device cannot hold {self.width}×{self.height}×{self.sample_count} samples "
                f"(about {need:.1f} GiB of buffers): lower the resolution or the sample count, or render "
                "with the GPU executor") from None
        self.fragments = 0

    # -- buffers -------------------------------------------------------------------
    @property
    def color(self) -> npt.NDArray[np.float32]:
        """The resolved colour (H, W, 4) (``resolve_samples``)."""
        if self.sample_count == 1:
            return np.asarray(self.color_samples[0])
        return resolve_samples(self.color_samples, self.color_format)

    @property
    def stencil(self) -> npt.NDArray[np.uint8]:
        """Sample 0's stencil (H, W)."""
        return np.asarray(self.stencil_samples[0])

    @property
    def depth_samples(self) -> npt.NDArray[np.float32]:
        """Stored depth per sample (S, H, W) as float32 in [0, 1] (D24 codes / (2^24 - 1))."""
        if self.depth_format == "D24_UNORM_S8_UINT":
            return (self._depth.astype(np.float64) / _D24_MAX).astype(np.float32)
        return self._depth.astype(np.float32, copy=True)

    @property
    def depth(self) -> npt.NDArray[np.float32]:
        """Sample 0's stored depth as float32 in [0, 1] (D24 codes divided by 2^24 - 1)."""
        return np.asarray(self.depth_samples[0])

    @property
    def depth_codes(self) -> npt.NDArray[np.generic]:
        """Sample 0's depth exactly as stored (uint32 UNORM codes for D24, float32 for D32)."""
        return np.array(self._depth[0])

    def clear_render_target(
        self, rgba: Sequence[float], rects: Sequence[Rect] | None = None
    ) -> None:
        value = store_color(validate_clear_color(rgba), self.color_format)
        for left, top, right, bottom in clip_rects(rects, self.width, self.height):
            self.color_samples[:, top:bottom, left:right] = value

    def clear_depth_stencil(
        self,
        depth: bool = True,
        stencil: bool = True,
        depth_value: float = 1.0,
        stencil_value: int = 0,
        rects: Sequence[Rect] | None = None,
    ) -> None:
        """``ClearDepthStencilView``: flags DEPTH and/or STENCIL, optional D3D12_RECTs
        (every sample of a cleared pixel)."""
        s = validate_clear_depth_stencil(depth_value, stencil_value)
        code = quantize_depth(depth_value, self.depth_format)
        for left, top, right, bottom in clip_rects(rects, self.width, self.height):
            if depth:
                self._depth[:, top:bottom, left:right] = code
            if stencil:
                self.stencil_samples[:, top:bottom, left:right] = s

    # -- drawing -------------------------------------------------------------------
    def draw(
        self,
        triangles: npt.ArrayLike,
        pso: PipelineState,
        stencil_ref: int = 0,
        color: npt.ArrayLike = (1.0, 1.0, 1.0, 1.0),
        clip_distance: npt.ArrayLike | None = None,
        scissor: Rect | None = None,
        fragment: FragmentShader | None = None,
    ) -> None:
        """Draw ``triangles`` (N, 3, 4) clip-space, in order, with ``pso``.

        ``color``: one RGBA, (N, 4) per triangle or (N, 3, 4) per vertex; with a
        ``fragment`` shader, (N, 3, C): any C attributes it interpolates.
        ``clip_distance``: optional (N, 3) or (N, 3, K) per-vertex ``SV_ClipDistance``
        values; the part of a triangle where an interpolated distance is negative is
        clipped away. ``scissor``: one D3D12_RECT (left, top, right, bottom; pixels,
        right/bottom exclusive) as set by ``RSSetScissorRects``: fragments outside it
        are discarded before any test. None = the whole target. ``fragment``: a pixel
        shader, ``fragment(interpolated attributes (M, C), front (M,)) -> (RGBA (M, 4),
        kept (M,) bool)``; a fragment it does not keep is discarded before the stencil and
        depth tests (``color`` then carries whatever the shader interpolates, e.g. world
        positions and normals, perspective-correct).
        """
        inputs = validate_draw(triangles, stencil_ref, color, clip_distance, attributes=fragment is not None)
        if inputs is None:
            return
        rect = scissor_rect(scissor, self.width, self.height)
        tris, ref, colors, cd = inputs
        n = tris.shape[0]
        width = colors.shape[2]  # attributes after the position
        # A depth bias rides along after the attributes (a constant over the triangle stays
        # one through clipping); user clip distances follow it.
        bias = (depth_bias(tris, pso.rasterizer, self.depth_format, self.width, self.height)
                if pso.rasterizer.biased else None)
        parts = [tris, colors] + ([] if bias is None else [np.repeat(bias[:, None, None], 3, axis=1)])
        parts += [] if cd is None else [cd]
        attrs = np.concatenate(parts, axis=2)
        origin = np.arange(n)
        # User clip distances, near (z >= 0), far (z <= w): clipping is an intersection
        # of half-spaces, so the order changes nothing but rounding.
        for k in range(4 + width + (0 if bias is None else 1), attrs.shape[2]):
            attrs, origin = _clip(attrs, origin, attrs[:, :, k])
        attrs, origin = _clip(attrs, origin, attrs[:, :, 2])
        attrs, origin = _clip(attrs, origin, attrs[:, :, 3] - attrs[:, :, 2])
        # Guard band: keeps screen coordinates small enough for exact edge functions.
        for axis in (0, 1):
            for sign in (1.0, -1.0):
                dist = _GUARD_BAND * attrs[:, :, 3] - sign * attrs[:, :, axis]
                if np.any(dist < 0):
                    attrs, origin = _clip(attrs, origin, dist)
        if attrs.shape[0] == 0:
            return
        self._rasterize(attrs, pso, ref, rect, fragment, bias is not None, width)

    def _rasterize(self, attrs: FloatArray, pso: PipelineState, ref: int, scissor: Rect,
                   fragment: FragmentShader | None = None, biased: bool = False, width: int = 4) -> None:
        w_clip = attrs[:, :, 3]
        keep = np.all(w_clip > 0.0, axis=1)
        attrs = attrs[keep]
        w_clip = w_clip[keep]
        inv_w = 1.0 / w_clip
        sx = (attrs[:, :, 0] * inv_w + 1.0) * (0.5 * self.width)
        sy = (1.0 - attrs[:, :, 1] * inv_w) * (0.5 * self.height)
        sx = np.rint(sx * _SUBPIXEL) / _SUBPIXEL
        sy = np.rint(sy * _SUBPIXEL) / _SUBPIXEL
        sz = attrs[:, :, 2] * inv_w
        area = (sx[:, 1] - sx[:, 0]) * (sy[:, 2] - sy[:, 0]) - (sx[:, 2] - sx[:, 0]) * (
            sy[:, 1] - sy[:, 0]
        )
        clockwise = area > 0.0  # y grows down: positive area is clockwise on screen
        front = ~clockwise if pso.rasterizer.front_counter_clockwise else clockwise
        visible = area != 0.0
        if pso.rasterizer.cull_mode == CullMode.BACK:
            visible &= front
        elif pso.rasterizer.cull_mode == CullMode.FRONT:
            visible &= ~front
        sel = np.nonzero(visible)[0]
        if sel.size == 0:
            return
        # Make every triangle clockwise so "inside" is where all edge functions are > 0.
        swap = ~clockwise[sel]
        order = np.where(swap[:, None], [0, 2, 1], [0, 1, 2])
        sx = np.take_along_axis(sx[sel], order, axis=1)
        sy = np.take_along_axis(sy[sel], order, axis=1)
        sz = np.take_along_axis(sz[sel], order, axis=1)
        inv_w = np.take_along_axis(inv_w[sel], order, axis=1)
        col = np.take_along_axis(attrs[sel][:, :, 4 : 4 + width], order[:, :, None], axis=1)
        tri_bias = attrs[sel][:, 0, 4 + width] if biased else None
        front = front[sel]
        area = np.abs(area[sel])

        left, top, right, bottom = scissor
        offsets = sample_offsets(self.sample_count)
        # Pixels whose samples may be covered: a sample sits at centre + offset.
        ox_lo, oy_lo = offsets.min(axis=0)
        ox_hi, oy_hi = offsets.max(axis=0)
        x0 = np.clip(np.ceil(sx.min(axis=1) - 0.5 - ox_hi), left, self.width).astype(np.int64)
        x1 = np.clip(np.floor(sx.max(axis=1) - 0.5 - ox_lo), -1, right - 1).astype(np.int64)
        y0 = np.clip(np.ceil(sy.min(axis=1) - 0.5 - oy_hi), top, self.height).astype(np.int64)
        y1 = np.clip(np.floor(sy.max(axis=1) - 0.5 - oy_lo), -1, bottom - 1).astype(np.int64)
        bw = np.maximum(x1 - x0 + 1, 0)
        bh = np.maximum(y1 - y0 + 1, 0)
        count = bw * bh
        cumulative = np.cumsum(count)
        start = 0
        total_tris = sel.size
        batch = max(_FRAGMENT_BATCH // self.sample_count, 1)
        plane = self.width * self.height

        def depth_at(e0: FloatArray, e2: FloatArray, t: npt.NDArray[np.int64], a: FloatArray) -> FloatArray:
            """z/w where triangles ``t`` have edge values e0, e2 (area ``a``), anchored at
            vertex 0 so that a constant depth stays exactly constant (at a D24 rounding
            tie, b0·z + b1·z + b2·z can round to the next code); biased and clamped."""
            z = sz[t, 0] + e2 / a * (sz[t, 1] - sz[t, 0]) + e0 / a * (sz[t, 2] - sz[t, 0])
            return np.asarray(np.clip(z + tri_bias[t], 0.0, 1.0) if tri_bias is not None else z)

        while start < total_tris:
            base = cumulative[start - 1] if start else 0
            stop = int(np.searchsorted(cumulative, base + batch, side="right"))
            stop = max(stop, start + 1)
            t = np.arange(start, stop)
            t = t[count[t] > 0]
            start = stop
            if t.size == 0:
                continue
            frag_tri = np.repeat(t, count[t])
            offs = np.cumsum(count[t]) - count[t]
            k = np.arange(frag_tri.size) - np.repeat(offs, count[t])
            px = x0[frag_tri] + k % bw[frag_tri]
            py = y0[frag_tri] + k // bw[frag_tri]
            cx = px + 0.5
            cy = py + 0.5
            # Edge functions at the centre, then at each sample: e is affine, and every
            # term is a multiple of 1/256 small enough to be exact in float64.
            edges = []
            for i in range(3):
                a, b = i, (i + 1) % 3
                ax, ay = sx[frag_tri, a], sy[frag_tri, a]
                dx = sx[frag_tri, b] - ax
                dy = sy[frag_tri, b] - ay
                top_left = (dy < 0) | ((dy == 0) & (dx > 0))
                edges.append((dx * (cy - ay) - dy * (cx - ax), dx, dy, top_left))
            # Per sample: its coverage and its three edge values (the centre's, with one sample).
            covers: list[npt.NDArray[np.bool_]] = []
            sample_edges: list[list[FloatArray]] = []
            for ox, oy in offsets:
                cover = np.ones(frag_tri.size, dtype=bool)
                values = []
                for e_c, dx, dy, top_left in edges:
                    e = e_c + dx * oy - dy * ox if (ox or oy) else e_c
                    cover &= (e > 0) | ((e == 0) & top_left)
                    values.append(e)
                covers.append(cover)
                sample_edges.append(values)
            any_cover = covers[0] if self.sample_count == 1 else np.logical_or.reduce(covers)
            idx = np.nonzero(any_cover)[0]
            if idx.size == 0:
                continue
            ft = frag_tri[idx]
            # Edge i (v_i -> v_i+1) is opposite vertex i+2. Attributes at the pixel centre.
            a_t = area[ft]
            b0 = edges[1][0][idx] / a_t
            b1 = edges[2][0][idx] / a_t
            b2 = edges[0][0][idx] / a_t
            p0 = b0 * inv_w[ft, 0]
            p1 = b1 * inv_w[ft, 1]
            p2 = b2 * inv_w[ft, 2]
            norm = p0 + p1 + p2
            frag_color = (
                p0[:, None] * col[ft, 0] + p1[:, None] * col[ft, 1] + p2[:, None] * col[ft, 2]
            ) / norm[:, None]
            fx, fy, front_ft = px[idx], py[idx], front[ft]
            if fragment is not None:
                frag_color, kept = fragment(frag_color, front_ft)
                fx, fy, frag_color, front_ft = fx[kept], fy[kept], frag_color[kept], front_ft[kept]
                idx, ft, a_t = idx[kept], ft[kept], a_t[kept]
            self.fragments += int(fx.size)
            # One output-merger fragment per covered sample, depth at the sample.
            if self.sample_count == 1:
                z = depth_at(edges[0][0][idx], edges[2][0][idx], ft, a_t)
                self._merge(fy * self.width + fx, z, frag_color, front_ft, pso, ref)
                continue
            # Each sample's list keeps submission order, which is all the merger needs.
            loc, zs, which = [], [], []
            for si in range(self.sample_count):
                m = np.nonzero(covers[si][idx])[0]
                zs.append(depth_at(sample_edges[si][0][idx[m]], sample_edges[si][2][idx[m]], ft[m], a_t[m]))
                loc.append(si * plane + fy[m] * self.width + fx[m])
                which.append(m)
            m_all = np.concatenate(which)
            self._merge(np.concatenate(loc), np.concatenate(zs), frag_color[m_all], front_ft[m_all], pso, ref)

    def _merge(
        self,
        pixel: npt.NDArray[np.int64],
        z: FloatArray,
        frag_color: FloatArray,
        front: npt.NDArray[np.bool_],
        pso: PipelineState,
        ref: int,
    ) -> None:
        """Output merger for sample fragments given in submission order (any sample
        repeats); ``pixel`` is the flat index (sample, row, column) into the buffers."""
        if pixel.size == 0:
            return
        order = np.argsort(pixel, kind="stable")
        sorted_pixel = pixel[order]
        new_group = np.empty(sorted_pixel.size, dtype=bool)
        new_group[0] = True
        new_group[1:] = sorted_pixel[1:] != sorted_pixel[:-1]
        group_start = np.maximum.accumulate(np.where(new_group, np.arange(order.size), 0))
        rank = np.arange(order.size) - group_start
        # Layer k holds the k-th fragment of every sample: distinct samples, so one
        # vectorised step per layer applies them in submission order.
        by_layer = order[np.argsort(rank, kind="stable")]
        layer_sizes = np.bincount(rank)
        depth_codes = quantize_depth(z, self.depth_format)
        color32 = clamp_blend_inputs(frag_color.astype(np.float32), self.color_format)
        flat_color = self.color_samples.reshape(-1, 4)
        flat_depth = self._depth.reshape(-1)
        flat_stencil = self.stencil_samples.reshape(-1)
        ds = pso.depth_stencil
        start = 0
        for size in layer_sizes:
            f = by_layer[start : start + size]
            start += size
            pix = pixel[f]
            if ds.stencil_enable:
                old = flat_stencil[pix].astype(np.int32)
                s_pass = self._stencil_pass(ds, ref, old, front[f])
            else:
                s_pass = np.ones(f.size, dtype=bool)
            if ds.depth_enable:
                d_pass = compare(ds.depth_func, depth_codes[f], flat_depth[pix])
            else:
                d_pass = np.ones(f.size, dtype=bool)
            if ds.writes_stencil:
                ops = self._stencil_ops(ds, front[f], s_pass, d_pass)
                flat_stencil[pix] = _stencil_after(ops, old, ref, ds.stencil_write_mask)
            passed = s_pass & d_pass
            if not np.any(passed):
                continue
            wpix = pix[passed]
            if ds.writes_depth:
                flat_depth[wpix] = depth_codes[f[passed]]
            if pso.blend.render_target_write_mask:
                # Blended against what the target holds, stored as its format stores.
                flat_color[wpix] = store_color(blend_colors(pso.blend, color32[f[passed]], flat_color[wpix]),
                                               self.color_format)

    @staticmethod
    def _stencil_pass(
        ds: DepthStencilDesc, ref: int, old: npt.NDArray[np.int32], front: npt.NDArray[np.bool_]
    ) -> npt.NDArray[np.bool_]:
        m = ds.stencil_read_mask
        lhs = np.int32(ref & m)
        rhs = old & m
        return np.where(
            front,
            compare(ds.front_face.stencil_func, lhs, rhs),
            compare(ds.back_face.stencil_func, lhs, rhs),
        )

    @staticmethod
    def _stencil_ops(
        ds: DepthStencilDesc,
        front: npt.NDArray[np.bool_],
        s_pass: npt.NDArray[np.bool_],
        d_pass: npt.NDArray[np.bool_],
    ) -> npt.NDArray[np.int64]:
        def ops_of(face: DepthStencilOpDesc) -> npt.NDArray[np.int64]:
            return np.where(
                ~s_pass,
                int(face.stencil_fail_op),
                np.where(~d_pass, int(face.stencil_depth_fail_op), int(face.stencil_pass_op)),
            ).astype(np.int64)

        return np.where(front, ops_of(ds.front_face), ops_of(ds.back_face))

