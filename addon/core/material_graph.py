"""A material's node graph as one description both devices run: a list of operations
in evaluation order (SSA: each reads only earlier ones), evaluated per pixel in numpy
on the reference device (``evaluate``) and compiled to one GLSL function for the GPU
(``glsl``). The operations follow Cycles' SVM definitions (texture nodes, Math, Mix,
ramps, Hue/Saturation, ...), so a pattern's boundaries fall where Cycles puts them.

Values are floats (size 1), vectors and colours (3) or RGBA / colour-and-factor pairs
(4). A graph's four outputs feed the shading model of ``shading.shade``: the diffuse
colour, the alpha, the emitted light and the highlight's colour (weight × tint).

``Builder`` makes graphs and folds every operation whose inputs are all constant, so a
material with no per-pixel input folds to four constants (``Builder.constant_of``) and
draws without a graph. Per-vertex inputs are named in ``Graph.attributes`` (read as
vec4 per corner: ``uv``/``uv:<map>``, ``generated``, ``object``, ``color:<name>``,
``attr:<name>``, ``otangent:<map>``: object-space tangent and sign, ``tangent:<map>``:
world-space tangent and sign, which a pass's matrix carries); lookup tables (Color Ramp, RGB Curves) and images are ``Texture``s.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "GLSL_LIBRARY",
    "LUMINANCE",
    "MATH_OPS",
    "MIX_BLENDS",
    "NOISE_TYPES",
    "VECTOR_OPS",
    "Builder",
    "Graph",
    "Op",
    "evaluate",
    "glsl",
    "hash_uints",
    "orthonormals",
    "pre_input",
    "sample_image",
    "triangle_gradients",
]

FloatArray = npt.NDArray[np.float64]

# Rec.709 luminance, as Blender's default colour management converts a colour to a float.
LUMINANCE = (0.2126729, 0.7151522, 0.0721750)


@dataclass(frozen=True)
class Op:
    """One operation: ``kind``, the indices of earlier operations it reads, constant
    ``params`` and the size of its value (1, 3 or 4)."""

    kind: str
    args: tuple[int, ...]
    params: tuple[Any, ...]
    size: int


@dataclass(frozen=True, eq=False)
class Graph:
    """Operations and the indices of the four outputs (diffuse RGB, alpha, emission RGB,
    highlight RGB); the per-corner attributes and the textures they read (each a
    ``shading.Texture``). ``key`` identifies the code: two graphs with the same key
    compile to the same shader (its constants are in the code); it is a digest of the
    operations, outputs and attribute names, so no code is generated to know it."""

    ops: tuple[Op, ...]
    diffuse: int
    alpha: int
    emission: int
    specular: int
    roughness: int = -1  # the highlight's roughness (-1: the material's constant)
    normal: int = -1  # the shading normal, world space (-1: the mesh's)
    attributes: tuple[str, ...] = ()
    textures: tuple[Any, ...] = ()
    key: str = field(default="", compare=False)
    # Attributes of the object, not of its mesh (an Attribute node of type Object or
    # Instancer): (type, name) per slot of the uniform rows ``object_attrs``.
    object_attributes: tuple[tuple[str, str], ...] = ()

    @property
    def derivatives(self) -> bool:
        """The graph reads values beside the shaded point (a Bump node's height): its
        evaluation needs the surface's geometric normal, the pixel footprint and the
        gradients of ``shifted`` attributes."""
        return any(op.kind in ("attr_at", "bump") for op in self.ops)

    @property
    def shifted(self) -> tuple[int, ...]:
        """The attributes (indices into ``attributes``) read beside the shaded point."""
        return tuple(sorted({int(op.params[0]) for op in self.ops if op.kind == "attr_at"}))


# ---------------------------------------------------------------------------------------
# numpy semantics of every operation (arrays: floats (M,), vectors (M, k); constants have
# M = 1 and broadcast).

def _f(x: FloatArray) -> FloatArray:
    """A float as a column, to combine with vectors."""
    return x[:, None] if x.ndim == 1 else x


def _safe_div(a: FloatArray, b: FloatArray) -> FloatArray:
    ok = b != 0.0
    return np.where(ok, a / np.where(ok, b, 1.0), 0.0)


def _fmod(a: FloatArray, b: FloatArray) -> FloatArray:
    ok = b != 0.0
    return np.where(ok, np.fmod(a, np.where(ok, b, 1.0)), 0.0)


def _wrap(a: FloatArray, hi: FloatArray, lo: FloatArray) -> FloatArray:
    r = hi - lo
    ok = r != 0.0
    return np.where(ok, a - r * np.floor((a - lo) / np.where(ok, r, 1.0)), lo)


def _pingpong(a: FloatArray, b: FloatArray) -> FloatArray:
    ok = b != 0.0
    bb = np.where(ok, b, 1.0)
    f = (a - bb) / (bb * 2)
    return np.where(ok, np.abs((f - np.floor(f)) * bb * 2 - bb), 0.0)


def _safe_pow(a: FloatArray, b: FloatArray) -> FloatArray:
    bad = (a < 0.0) & (b != np.floor(b))
    with np.errstate(all="ignore"):
        return np.where(bad, 0.0, np.nan_to_num(np.power(a, b), nan=0.0, posinf=3.4e38))


def _safe_log(a: FloatArray, b: FloatArray) -> FloatArray:
    ok = (a > 0.0) & (b > 0.0) & (b != 1.0)
    with np.errstate(all="ignore"):
        return np.where(ok, np.log(np.where(ok, a, 1.0)) / np.log(np.where(ok, b, 2.0)), 0.0)


def _compare(a: FloatArray, b: FloatArray, c: FloatArray) -> FloatArray:
    return np.asarray((np.abs(a - b) <= np.maximum(c, 1e-5)).astype(np.float64))


def _round(a: FloatArray) -> FloatArray:
    return np.asarray(np.floor(a + 0.5))


def _exp(a: FloatArray) -> FloatArray:
    with np.errstate(over="ignore"):
        return np.minimum(np.exp(a), 3.4e38)


# Math node: Blender's operation -> (numpy of (a, b, c), GLSL of "{a}", "{b}", "{c}").
MATH_OPS: dict[str, tuple[Callable[[FloatArray, FloatArray, FloatArray], FloatArray], str]] = {
    "ADD": (lambda a, b, c: a + b, "({a} + {b})"),
    "SUBTRACT": (lambda a, b, c: a - b, "({a} - {b})"),
    "MULTIPLY": (lambda a, b, c: a * b, "({a} * {b})"),
    "DIVIDE": (lambda a, b, c: _safe_div(a, b), "sp_div({a}, {b})"),
    "MULTIPLY_ADD": (lambda a, b, c: a * b + c, "({a} * {b} + {c})"),
    "POWER": (lambda a, b, c: _safe_pow(a, b), "sp_pow({a}, {b})"),
    "LOGARITHM": (lambda a, b, c: _safe_log(a, b), "sp_log({a}, {b})"),
    "SQRT": (lambda a, b, c: np.sqrt(np.maximum(a, 0.0)), "sqrt(max({a}, 0.0))"),
    "INVERSE_SQRT": (lambda a, b, c: np.where(a > 0, 1.0 / np.sqrt(np.where(a > 0, a, 1.0)), 0.0),
                     "({a} > 0.0 ? inversesqrt({a}) : 0.0)"),
    "ABSOLUTE": (lambda a, b, c: np.abs(a), "abs({a})"),
    "EXPONENT": (lambda a, b, c: _exp(a), "exp({a})"),
    "MINIMUM": (lambda a, b, c: np.minimum(a, b), "min({a}, {b})"),
    "MAXIMUM": (lambda a, b, c: np.maximum(a, b), "max({a}, {b})"),
    "LESS_THAN": (lambda a, b, c: (a < b).astype(np.float64), "float({a} < {b})"),
    "GREATER_THAN": (lambda a, b, c: (a > b).astype(np.float64), "float({a} > {b})"),
    "SIGN": (lambda a, b, c: np.sign(a), "sign({a})"),
    "COMPARE": (_compare, "float(abs({a} - {b}) <= max({c}, 1e-5))"),
    "ROUND": (lambda a, b, c: _round(a), "floor({a} + 0.5)"),
    "FLOOR": (lambda a, b, c: np.floor(a), "floor({a})"),
    "CEIL": (lambda a, b, c: np.ceil(a), "ceil({a})"),
    "TRUNC": (lambda a, b, c: np.trunc(a), "trunc({a})"),
    "FRACT": (lambda a, b, c: a - np.floor(a), "({a} - floor({a}))"),
    "MODULO": (lambda a, b, c: _fmod(a, b), "sp_fmod({a}, {b})"),
    "FLOORED_MODULO": (lambda a, b, c: np.where(b != 0, a - np.floor(_safe_div(a, b)) * b, 0.0),
                       "({b} != 0.0 ? {a} - floor({a} / {b}) * {b} : 0.0)"),
    "WRAP": (_wrap, "sp_wrap({a}, {b}, {c})"),
    "SNAP": (lambda a, b, c: np.floor(_safe_div(a, b)) * b, "(floor(sp_div({a}, {b})) * {b})"),
    "PINGPONG": (lambda a, b, c: _pingpong(a, b), "sp_pingpong({a}, {b})"),
    "SINE": (lambda a, b, c: np.sin(a), "sin({a})"),
    "COSINE": (lambda a, b, c: np.cos(a), "cos({a})"),
    "TANGENT": (lambda a, b, c: np.tan(a), "tan({a})"),
    "ARCSINE": (lambda a, b, c: np.arcsin(np.clip(a, -1, 1)), "asin(clamp({a}, -1.0, 1.0))"),
    "ARCCOSINE": (lambda a, b, c: np.arccos(np.clip(a, -1, 1)), "acos(clamp({a}, -1.0, 1.0))"),
    "ARCTANGENT": (lambda a, b, c: np.arctan(a), "atan({a})"),
    "ARCTAN2": (lambda a, b, c: np.arctan2(a, b), "atan({a}, {b})"),
    "SINH": (lambda a, b, c: np.sinh(np.clip(a, -80, 80)), "sinh(clamp({a}, -80.0, 80.0))"),
    "COSH": (lambda a, b, c: np.cosh(np.clip(a, -80, 80)), "cosh(clamp({a}, -80.0, 80.0))"),
    "TANH": (lambda a, b, c: np.tanh(a), "tanh({a})"),
    "RADIANS": (lambda a, b, c: np.radians(a), "radians({a})"),
    "DEGREES": (lambda a, b, c: np.degrees(a), "degrees({a})"),
    "SMOOTH_MIN": (lambda a, b, c: _smooth_min(a, b, c), "sp_smoothmin({a}, {b}, {c})"),
    "SMOOTH_MAX": (lambda a, b, c: -_smooth_min(-a, -b, c), "(-sp_smoothmin(-({a}), -({b}), {c}))"),
}


def _smooth_min(a: FloatArray, b: FloatArray, k: FloatArray) -> FloatArray:
    """Cycles' smoothminf: min(a, b) − h³ k / 6 with h = max(k − |a − b|, 0) / k; min for k 0."""
    a, b, k = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64),
                                  np.asarray(k, dtype=np.float64))
    h = np.maximum(k - np.abs(a - b), 0.0) / np.where(k != 0.0, k, 1.0)
    return np.asarray(np.where(k != 0.0, np.minimum(a, b) - h * h * h * k * (1.0 / 6.0), np.minimum(a, b)))


def _normalize(v: FloatArray) -> FloatArray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))[..., None]
    return np.where(n > 0, v / np.where(n > 0, n, 1.0), 0.0)


def _dot(a: FloatArray, b: FloatArray) -> FloatArray:
    a, b = np.broadcast_arrays(a, b)
    return np.asarray(np.einsum("...i,...i->...", a, b))


def _project(a: FloatArray, b: FloatArray) -> FloatArray:
    bb = _dot(b, b)
    return np.where(_f(bb) > 0, b * _f(_safe_div(_dot(a, b), bb)), 0.0)


def _reflect(a: FloatArray, b: FloatArray) -> FloatArray:
    n = _normalize(b)
    return a - 2.0 * _f(_dot(n, a)) * n


def _refract(a: FloatArray, b: FloatArray, eta: FloatArray) -> FloatArray:
    """Cycles' refract(a, normalize(b), eta): 0 past total internal reflection."""
    n = _normalize(np.broadcast_to(b, np.broadcast_shapes(a.shape, b.shape)))
    d = _f(_dot(n, a))
    e = _f(np.asarray(eta, dtype=np.float64))
    k = 1.0 - e * e * (1.0 - d * d)
    return np.asarray(np.where(k < 0.0, 0.0, e * a - (e * d + np.sqrt(np.maximum(k, 0.0))) * n))


# Vector Math: operation -> (numpy of (a, b, c, scale), GLSL, result size).
VECTOR_OPS: dict[str, tuple[Callable[..., FloatArray], str, int]] = {
    "ADD": (lambda a, b, c, s: a + b, "({a} + {b})", 3),
    "SUBTRACT": (lambda a, b, c, s: a - b, "({a} - {b})", 3),
    "MULTIPLY": (lambda a, b, c, s: a * b, "({a} * {b})", 3),
    "DIVIDE": (lambda a, b, c, s: _safe_div(*np.broadcast_arrays(a, b)), "sp_div3({a}, {b})", 3),
    "MULTIPLY_ADD": (lambda a, b, c, s: a * b + c, "({a} * {b} + {c})", 3),
    "CROSS_PRODUCT": (lambda a, b, c, s: np.cross(np.broadcast_to(a, np.broadcast_shapes(a.shape, b.shape)),
                                                  np.broadcast_to(b, np.broadcast_shapes(a.shape, b.shape))),
                      "cross({a}, {b})", 3),
    "PROJECT": (lambda a, b, c, s: _project(a, b), "sp_project({a}, {b})", 3),
    "REFLECT": (lambda a, b, c, s: _reflect(a, b), "sp_reflect({a}, {b})", 3),
    "DOT_PRODUCT": (lambda a, b, c, s: _dot(a, b), "dot({a}, {b})", 1),
    "DISTANCE": (lambda a, b, c, s: np.sqrt(_dot(a - b, a - b)), "distance({a}, {b})", 1),
    "LENGTH": (lambda a, b, c, s: np.sqrt(_dot(a, a)), "length({a})", 1),
    "SCALE": (lambda a, b, c, s: a * _f(s), "({a} * {s})", 3),
    "NORMALIZE": (lambda a, b, c, s: _normalize(a), "sp_normalize({a})", 3),
    "ABSOLUTE": (lambda a, b, c, s: np.abs(a), "abs({a})", 3),
    "MINIMUM": (lambda a, b, c, s: np.minimum(a, b), "min({a}, {b})", 3),
    "MAXIMUM": (lambda a, b, c, s: np.maximum(a, b), "max({a}, {b})", 3),
    "FLOOR": (lambda a, b, c, s: np.floor(a), "floor({a})", 3),
    "CEIL": (lambda a, b, c, s: np.ceil(a), "ceil({a})", 3),
    "FRACTION": (lambda a, b, c, s: a - np.floor(a), "({a} - floor({a}))", 3),
    "MODULO": (lambda a, b, c, s: _fmod(*np.broadcast_arrays(a, b)), "sp_fmod3({a}, {b})", 3),
    "WRAP": (lambda a, b, c, s: _wrap(*np.broadcast_arrays(a, b, c)), "sp_wrap3({a}, {b}, {c})", 3),
    "SNAP": (lambda a, b, c, s: np.floor(_safe_div(*np.broadcast_arrays(a, b))) * b,
             "(floor(sp_div3({a}, {b})) * {b})", 3),
    "SINE": (lambda a, b, c, s: np.sin(a), "sin({a})", 3),
    "COSINE": (lambda a, b, c, s: np.cos(a), "cos({a})", 3),
    "TANGENT": (lambda a, b, c, s: np.tan(a), "tan({a})", 3),
    "REFRACT": (lambda a, b, c, s: _refract(a, b, s), "sp_refract({a}, {b}, {s})", 3),
    "FACEFORWARD": (lambda a, b, c, s: np.where(_f(_dot(c, b)) < 0.0, a, -a), "(dot({c}, {b}) < 0.0 ? {a} : -{a})", 3),
    "POWER": (lambda a, b, c, s: _safe_pow(*np.broadcast_arrays(a, b)), "sp_pow3({a}, {b})", 3),
    "SIGN": (lambda a, b, c, s: np.sign(a), "sign({a})", 3),
}


def _overlay(t: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    tm = 1.0 - t
    return np.where(a < 0.5, a * (tm + 2.0 * t * b), 1.0 - (tm + 2.0 * t * (1.0 - b)) * (1.0 - a))


def _dodge(t: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    tmp = 1.0 - t * b
    with np.errstate(all="ignore"):
        out = np.where(tmp <= 0.0, 1.0, np.minimum(a / np.where(tmp <= 0.0, 1.0, tmp), 1.0))
    return np.where(a != 0.0, out, a)


def _burn(t: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    tm = 1.0 - t
    tmp = tm + t * b
    with np.errstate(all="ignore"):
        v = 1.0 - (1.0 - a) / np.where(tmp <= 0.0, 1.0, tmp)
    return np.where(tmp <= 0.0, 0.0, np.clip(v, 0.0, 1.0))


def _soft_light(t: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    scr = 1.0 - (1.0 - b) * (1.0 - a)
    return np.asarray((1.0 - t) * a + t * ((1.0 - a) * b * a + a * scr))


# Mix (colour) blend modes as Cycles has them (svm_color_util.h): (t, a, b) -> colour.
MIX_BLENDS: dict[str, tuple[Callable[[FloatArray, FloatArray, FloatArray], FloatArray], str]] = {
    "MIX": (lambda t, a, b: a + t * (b - a), "mix({a}, {b}, {t})"),
    "ADD": (lambda t, a, b: a + t * b, "({a} + {t} * {b})"),
    "MULTIPLY": (lambda t, a, b: a * (1.0 - t + t * b), "({a} * (1.0 - {t} + {t} * {b}))"),
    "SUBTRACT": (lambda t, a, b: a - t * b, "({a} - {t} * {b})"),
    "SCREEN": (lambda t, a, b: 1.0 - (1.0 - t + t * (1.0 - b)) * (1.0 - a),
               "(1.0 - (1.0 - {t} + {t} * (1.0 - {b})) * (1.0 - {a}))"),
    "DIVIDE": (lambda t, a, b: np.where(b != 0.0, (1.0 - t) * a + t * a / np.where(b != 0.0, b, 1.0), a),
               "sp_mix_div({t}, {a}, {b})"),
    "DIFFERENCE": (lambda t, a, b: a + t * (np.abs(a - b) - a), "mix({a}, abs({a} - {b}), {t})"),
    "EXCLUSION": (lambda t, a, b: np.maximum(a + t * (a + b - 2.0 * a * b - a), 0.0),
                  "max(mix({a}, {a} + {b} - 2.0 * {a} * {b}, {t}), 0.0)"),
    "DARKEN": (lambda t, a, b: np.minimum(a, b) * t + a * (1.0 - t), "(min({a}, {b}) * {t} + {a} * (1.0 - {t}))"),
    "LIGHTEN": (lambda t, a, b: np.maximum(a, b) * t + a * (1.0 - t), "(max({a}, {b}) * {t} + {a} * (1.0 - {t}))"),
    "OVERLAY": (_overlay, "sp_overlay({t}, {a}, {b})"),
    "DODGE": (_dodge, "sp_dodge({t}, {a}, {b})"),
    "BURN": (_burn, "sp_burn({t}, {a}, {b})"),
    "SOFT_LIGHT": (_soft_light, "sp_soft_light({t}, {a}, {b})"),
    "LINEAR_LIGHT": (lambda t, a, b: a + t * (2.0 * b - 1.0), "({a} + {t} * (2.0 * {b} - 1.0))"),
}


def _rgb_to_hsv(c: FloatArray) -> FloatArray:
    r, g, b = c[..., 0], c[..., 1], c[..., 2]
    cmax = np.maximum(np.maximum(r, g), b)
    cmin = np.minimum(np.minimum(r, g), b)
    cdelta = cmax - cmin
    v = cmax
    s = np.where(cmax != 0.0, cdelta / np.where(cmax != 0.0, cmax, 1.0), 0.0)
    d = np.where(cdelta != 0.0, cdelta, 1.0)
    cr, cg, cb = (cmax - r) / d, (cmax - g) / d, (cmax - b) / d
    h = np.where(r == cmax, cb - cg, np.where(g == cmax, 2.0 + cr - cb, 4.0 + cg - cr)) / 6.0
    h = np.where(h < 0.0, h + 1.0, h)
    h = np.where(s != 0.0, h, 0.0)
    return np.stack([h, s, v], axis=-1)


def _rgb_to_hsl(c: FloatArray) -> FloatArray:
    """Cycles' rgb_to_hsl (h, s, l; l at most 1; 0, 0 for a grey)."""
    r, g, b = c[:, 0], c[:, 1], c[:, 2]
    cmax, cmin = np.maximum(r, np.maximum(g, b)), np.minimum(r, np.minimum(g, b))
    light = np.minimum(1.0, (cmax + cmin) / 2.0)
    delta = cmax - cmin
    grey = cmax == cmin
    safe = np.where(grey, 1.0, delta)
    with np.errstate(all="ignore"):
        s = np.where(light > 0.5, delta / np.where(grey, 1.0, 2.0 - cmax - cmin), delta / np.where(grey, 1.0, cmax + cmin))
        h = np.where(cmax == r, (g - b) / safe + np.where(g < b, 6.0, 0.0),
                     np.where(cmax == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0))
    return np.stack([np.where(grey, 0.0, h) / 6.0, np.where(grey, 0.0, s), light], axis=1)


def _hsl_to_rgb(c: FloatArray) -> FloatArray:
    """Cycles' hsl_to_rgb."""
    h, s, light = c[:, 0], c[:, 1], c[:, 2]
    nr = np.clip(np.abs(h * 6.0 - 3.0) - 1.0, 0.0, 1.0)
    ng = np.clip(2.0 - np.abs(h * 6.0 - 2.0), 0.0, 1.0)
    nb = np.clip(2.0 - np.abs(h * 6.0 - 4.0), 0.0, 1.0)
    chroma = (1.0 - np.abs(2.0 * light - 1.0)) * s
    return np.stack([(nr - 0.5) * chroma + light, (ng - 0.5) * chroma + light, (nb - 0.5) * chroma + light], axis=1)


def _hsv_to_rgb(c: FloatArray) -> FloatArray:
    h, s, v = c[..., 0], c[..., 1], c[..., 2]
    hh = np.where(h == 1.0, 0.0, h) * 6.0
    i = np.floor(hh)
    f = hh - i
    p, q, t = v * (1.0 - s), v * (1.0 - s * f), v * (1.0 - s * (1.0 - f))
    r = np.select([i == 0, i == 1, i == 2, i == 3, i == 4], [v, q, p, p, t], v)
    g = np.select([i == 0, i == 1, i == 2, i == 3, i == 4], [t, v, v, q, p], p)
    b = np.select([i == 0, i == 1, i == 2, i == 3, i == 4], [p, p, t, v, v], q)
    rgb = np.stack([r, g, b], axis=-1)
    return np.where((s != 0.0)[..., None], rgb, np.stack([v, v, v], axis=-1))


def _hsv(h: FloatArray, s: FloatArray, v: FloatArray, fac: FloatArray, color: FloatArray) -> FloatArray:
    hsv = _rgb_to_hsv(color)
    hue = hsv[..., 0] + h + 0.5
    hue = hue - np.floor(hue)
    out = _hsv_to_rgb(np.stack(np.broadcast_arrays(hue, np.clip(hsv[..., 1] * s, 0.0, 1.0), hsv[..., 2] * v),
                               axis=-1))
    return np.asarray(np.maximum(_f(fac) * out + (1.0 - _f(fac)) * color, 0.0))


def _checker(p: FloatArray, c1: FloatArray, c2: FloatArray, scale: FloatArray) -> FloatArray:
    q = (p[..., :3] * _f(scale) + 0.000001) * 0.999999
    i = np.abs(np.floor(q)).astype(np.int64) % 2
    check = (i[..., 0] == i[..., 1]) == (i[..., 2] == 1)
    colour = np.where(check[:, None], c1, c2)
    return np.concatenate([colour, check[:, None].astype(np.float64)], axis=1)


def _brick_noise(seed: npt.NDArray[np.int64]) -> FloatArray:
    m = np.uint64(0xFFFFFFFF)
    n = (seed.astype(np.uint64) + np.uint64(1013)) & np.uint64(0x7FFFFFFF)
    n = (n >> np.uint64(13)) ^ n
    nn = (n * ((n * n * np.uint64(60493) + np.uint64(19990303)) & m) + np.uint64(1376312589)) & np.uint64(0x7FFFFFFF)
    return np.asarray(0.5 * (nn.astype(np.float64) / 1073741824.0))


def _brick(p: FloatArray, c1: FloatArray, c2: FloatArray, mortar: FloatArray, scale: FloatArray,
           mortar_size: FloatArray, mortar_smooth: FloatArray, bias: FloatArray, width: FloatArray,
           height: FloatArray, offset_amount: float, offset_freq: int, squash: float, squash_freq: int
           ) -> FloatArray:
    q = p[..., :3] * _f(scale)
    x, y = q[:, 0], q[:, 1]
    row = np.floor(y / height).astype(np.int64)
    w = np.broadcast_to(width, row.shape).astype(np.float64)
    offset = np.zeros(row.shape)
    if offset_freq and squash_freq:
        w = np.where(np.fmod(row, squash_freq) != 0, w, w * squash)
        offset = np.where(np.fmod(row, offset_freq) != 0, 0.0, w * offset_amount)
    brick = np.floor((x + offset) / w).astype(np.int64)
    bx = x + offset - w * brick
    by = y - height * row
    seed = ((row << 16) + (brick & 0xFFFF)) & 0xFFFFFFFF
    tint = np.clip(_brick_noise(seed) + bias, 0.0, 1.0)
    d = np.minimum(np.minimum(bx, by), np.minimum(w - bx, height - by))
    smooth = np.broadcast_to(mortar_smooth, d.shape)
    size = np.broadcast_to(mortar_size, d.shape)
    rel = 1.0 - d / np.where(size != 0, size, 1.0)
    t = np.clip(rel / np.where(smooth != 0, smooth, 1.0), 0.0, 1.0)
    soft = np.where(rel < smooth, t * t * (3.0 - 2.0 * t), 1.0)
    f = np.where(d >= size, 0.0, np.where(smooth == 0.0, 1.0, soft))
    brick_colour = np.where((f != 1.0)[:, None], (1.0 - _f(tint)) * c1 + _f(tint) * c2, c1)
    colour = brick_colour + _f(f) * (mortar - brick_colour)
    return np.concatenate([colour, f[:, None]], axis=1)


def _gradient(p: FloatArray, kind: str) -> FloatArray:
    x, y = p[:, 0], p[:, 1]
    f: FloatArray
    if kind == "LINEAR":
        f = x
    elif kind == "QUADRATIC":
        f = np.asarray(np.maximum(x, 0.0) ** 2, dtype=np.float64)
    elif kind == "EASING":
        r = np.clip(x, 0.0, 1.0)
        f = 3.0 * r * r - 2.0 * r * r * r
    elif kind == "DIAGONAL":
        f = (x + y) * 0.5
    elif kind == "RADIAL":
        f = np.arctan2(y, x) / (2.0 * np.pi) + 0.5
    else:
        r = np.maximum(0.999999 - np.sqrt(_dot(p[:, :3], p[:, :3])), 0.0)
        f = r * r if kind == "QUADRATIC_SPHERE" else r
    return np.asarray(np.clip(f, 0.0, 1.0))


_WAVE_AXES = {"X": (1, 0, 0), "Y": (0, 1, 0), "Z": (0, 0, 1)}


def _wave(p: FloatArray, scale: FloatArray, phase: FloatArray, kind: str, direction: str, profile: str,
          distortion: float = 0.0, detail: float = 2.0, dscale: float = 1.0, droughness: float = 0.5
          ) -> FloatArray:
    """Cycles' svm_wave: bands or rings, the phase, the distortion (an fBM of the point),
    then the profile."""
    q = (p[:, :3] * _f(scale) + 0.000001) * 0.999999
    if kind == "BANDS":
        n = q[:, "XYZ".index(direction)] * 20.0 if direction in _WAVE_AXES else q.sum(axis=1) * 10.0
    else:
        keep = np.ones(3) - np.asarray(_WAVE_AXES.get(direction, (0, 0, 0)), dtype=np.float64)
        r = q * keep
        n = np.sqrt(_dot(r, r)) * 20.0
    n = n + phase
    if distortion != 0.0:
        n = n + distortion * (_fbm(q * dscale, detail, droughness, 2.0, True) * 2.0 - 1.0)
    if profile == "SIN":
        return np.asarray(0.5 + 0.5 * np.sin(n - np.pi / 2))
    n = n / (2.0 * np.pi)
    if profile == "SAW":
        return np.asarray(n - np.floor(n))
    return np.asarray(np.abs(n - np.floor(n + 0.5)) * 2.0)


def _rot(x: npt.NDArray[np.uint32], k: int) -> npt.NDArray[np.uint32]:
    return np.asarray((x << np.uint32(k)) | (x >> np.uint32(32 - k)), dtype=np.uint32)


def _final(a: npt.NDArray[np.uint32], b: npt.NDArray[np.uint32], c: npt.NDArray[np.uint32]
           ) -> npt.NDArray[np.uint32]:
    """Jenkins' lookup3 ``final`` (Cycles' hash_uint*), on uint32 arrays; returns c."""
    c ^= b
    c -= _rot(b, 14)
    a ^= c
    a -= _rot(c, 11)
    b ^= a
    b -= _rot(a, 25)
    c ^= b
    c -= _rot(b, 16)
    a ^= c
    a -= _rot(c, 4)
    b ^= a
    b -= _rot(a, 14)
    c ^= b
    c -= _rot(b, 24)
    return c


def _lookup3(*words: npt.NDArray[np.uint32]) -> npt.NDArray[np.uint32]:
    """Cycles' hash_uint / hash_uint2 / hash_uint3 / hash_uint4 (lookup3 on 1 to 4 uint32 words)."""
    init = np.uint32((0xDEADBEEF + (len(words) << 2) + 13) & 0xFFFFFFFF)
    a, b, c = (np.full(words[0].shape, init, dtype=np.uint32) for _ in range(3))
    with np.errstate(over="ignore"):
        a += words[0]
        if len(words) > 1:
            b += words[1]
        if len(words) > 2:
            c += words[2]
        if len(words) > 3:  # lookup3 ``mix``, then the fourth word
            a -= c; a ^= _rot(c, 4); c += b  # noqa: E702
            b -= a; b ^= _rot(a, 6); a += c  # noqa: E702
            c -= b; c ^= _rot(b, 8); b += a  # noqa: E702
            a -= c; a ^= _rot(c, 16); c += b  # noqa: E702
            b -= a; b ^= _rot(a, 19); a += c  # noqa: E702
            c -= b; c ^= _rot(b, 4); b += a  # noqa: E702
            a += words[3]
        return _final(a, b, c)


def hash_uints(*words: int) -> int:
    """Cycles' hash_uint .. hash_uint4 of 1 to 4 unsigned 32-bit words."""
    return int(_lookup3(*(np.array([w & 0xFFFFFFFF], dtype=np.uint32) for w in words))[0])


def _to_float(h: npt.NDArray[np.uint32]) -> FloatArray:
    """A hash over 0xFFFFFFFF, in float32 (Cycles' hash_uint*_to_float)."""
    return np.asarray(h.astype(np.float32) / np.float32(4294967295.0), dtype=np.float64)


def _hash_floats(*columns: FloatArray) -> FloatArray:
    """Cycles' hash_float_to_float .. hash_float4_to_float of (M,) columns: lookup3 of
    their float32 bits, over 0xFFFFFFFF."""
    m = max(np.shape(c)[0] for c in columns)
    words = [np.ascontiguousarray(np.broadcast_to(c, (m,)), dtype=np.float32).view(np.uint32) for c in columns]
    return _to_float(_lookup3(*words))


def _hash3(k: FloatArray, w: float | None = None) -> FloatArray:
    """Cycles' hash_float3_to_float (``w`` None) or hash_float4_to_float((k, w))."""
    return _hash_floats(k[:, 0], k[:, 1], k[:, 2], *(() if w is None else (np.array([w]),)))


def _white_noise(v: FloatArray, w: FloatArray, dims: int) -> FloatArray:
    """Cycles' White Noise texture (svm_node_tex_white_noise): hash_float*_to_float3 of W
    (1D), the vector's x, y (2D), the vector (3D) or (vector, W) (4D); the value is the
    colour's red."""
    m = max(v.shape[0], w.shape[0])
    x, y, z = (np.broadcast_to(v[:, i], (m,)) for i in range(3))
    w = np.broadcast_to(w, (m,))
    one, two = np.ones(m), np.full(m, 2.0)
    if dims == 1:
        parts = [_hash_floats(w), _hash_floats(w, one), _hash_floats(w, two)]
    elif dims == 2:
        parts = [_hash_floats(x, y), _hash_floats(x, y, one), _hash_floats(x, y, two)]
    elif dims == 3:
        parts = [_hash_floats(x, y, z), _hash_floats(x, y, z, one), _hash_floats(x, y, z, two)]
    else:
        parts = [_hash_floats(x, y, z, w), _hash_floats(z, x, w, y), _hash_floats(w, z, y, x)]
    return np.stack(parts, axis=1)


def _offset_hash(seed: float, k: float | None) -> float:
    """Cycles' hash_float2_to_float((seed, k)), or hash_float_to_float(seed) (``k`` None)."""
    return float(_hash_floats(*(np.array([v]) for v in (seed, k) if v is not None))[0])


_NOISE_SCALE = {1: 0.25, 2: 0.6616, 3: 0.982, 4: 0.8344}  # Cycles' noise_scale1..4


def _grad(h: npt.NDArray[np.int64], f: list[FloatArray]) -> FloatArray:
    """Cycles' grad1 / grad2 / grad3 / grad4 of hash ``h`` at the offsets ``f``."""
    if len(f) == 1:
        return np.asarray(np.where(h & 8, -1.0, 1.0) * (1 + (h & 7)) * f[0])
    if len(f) == 2:
        h = h & 7
        u, v = np.where(h < 4, f[0], f[1]), 2.0 * np.where(h < 4, f[1], f[0])
        return np.asarray(np.where(h & 1, -u, u) + np.where(h & 2, -v, v))
    if len(f) == 3:
        h = h & 15
        u = np.where(h < 8, f[0], f[1])
        v = np.where(h < 4, f[1], np.where((h == 12) | (h == 14), f[0], f[2]))
        return np.asarray(np.where(h & 1, -u, u) + np.where(h & 2, -v, v))
    h = h & 31
    u, v, t = np.where(h < 24, f[0], f[1]), np.where(h < 16, f[1], f[2]), np.where(h < 8, f[2], f[3])
    return np.asarray(np.where(h & 1, -u, u) + np.where(h & 2, -v, v) + np.where(h & 4, -t, t))


def _perlin(p: FloatArray) -> FloatArray:
    """Cycles' perlin_1d .. perlin_4d at points (M, D), scaled as its snoise_Dd, with
    the precision correction of large coordinates."""
    q = p.astype(np.float32).astype(np.float64)
    q = np.fmod(q, 100000.0) + 0.5 * (np.abs(q) >= 1000000.0)
    cell = np.floor(q)
    f = q - cell
    c = cell.astype(np.int64)
    fade = f * f * f * (f * (f * 6.0 - 15.0) + 10.0)
    dims = q.shape[1]

    def corner(offsets: tuple[int, ...]) -> FloatArray:
        h = _lookup3(*(((c[:, i] + o) & 0xFFFFFFFF).astype(np.uint32) for i, o in enumerate(offsets)))
        return _grad(h.astype(np.int64), [f[:, i] - o for i, o in enumerate(offsets)])

    def lerp(a: FloatArray, b: FloatArray, t: FloatArray) -> FloatArray:
        return np.asarray(a * (1.0 - t) + b * t)

    def level(axis: int, prefix: tuple[int, ...]) -> FloatArray:
        """Interpolated along ``axis`` and the ones after it, the others at ``prefix``."""
        if axis < 0:
            return corner(prefix)
        return lerp(level(axis - 1, (0,) + prefix), level(axis - 1, (1,) + prefix), fade[:, axis])

    # x varies fastest, as Cycles' bi_mix / tri_mix / quad_mix: the last axis last.
    return np.asarray(_NOISE_SCALE[dims] * level(dims - 1, ()))


def _fbm(p: FloatArray, detail: float, roughness: float, lacunarity: float, normalize: bool) -> FloatArray:
    """Cycles' noise_fbm of snoise_Dd (points (M, D))."""
    fscale, amp, maxamp = 1.0, 1.0, 0.0
    total = np.zeros(p.shape[0])
    for _ in range(int(detail) + 1):
        total = total + _perlin(fscale * p) * amp
        maxamp += amp
        amp *= roughness
        fscale *= lacunarity
    rmd = detail - np.floor(detail)
    if rmd != 0.0:
        more = total + _perlin(fscale * p) * amp
        if normalize:
            return np.asarray((1 - rmd) * (0.5 * total / maxamp + 0.5) + rmd * (0.5 * more / (maxamp + amp) + 0.5))
        return np.asarray((1 - rmd) * total + rmd * more)
    return np.asarray(0.5 * total / maxamp + 0.5 if normalize else total)


MAX_OBJECT_ATTRIBUTES = 4  # object attributes one material reads (uniform rows object_attrs)

NOISE_TYPES = ("FBM", "MULTIFRACTAL", "HETERO_TERRAIN", "HYBRID_MULTIFRACTAL", "RIDGED_MULTIFRACTAL")


def _noise_offset(seed: float, dims: int = 3) -> FloatArray:
    """Cycles' random_float_offset / random_float2..4_offset(seed): each component in [100, 200]."""
    if dims == 1:
        return np.array([100.0 + _offset_hash(seed, None) * 100.0])
    return np.array([100.0 + _offset_hash(seed, float(k)) * 100.0 for k in range(dims)])


def _noise_select(p: FloatArray, kind: str, detail: float, roughness: float, lacunarity: float,
                  offset: float, gain: float, normalize: bool) -> FloatArray:
    """Cycles' noise_select: fBM or one of its four multifractals, of points (M, D)."""
    if kind == "FBM":
        return _fbm(p, detail, roughness, lacunarity, normalize)
    octaves, rmd = int(detail), detail - np.floor(detail)
    if kind == "MULTIFRACTAL":
        value, pwr = np.ones(p.shape[0]), 1.0
        for _ in range(octaves + 1):
            value = value * (pwr * _perlin(p) + 1.0)
            pwr *= roughness
            p = p * lacunarity
        if rmd != 0.0:
            value = value * (rmd * pwr * _perlin(p) + 1.0)
        return np.asarray(value)
    if kind == "HETERO_TERRAIN":
        pwr = roughness
        value = offset + _perlin(p)
        p = p * lacunarity
        for _ in range(1, octaves + 1):
            value = value + (_perlin(p) + offset) * pwr * value
            pwr *= roughness
            p = p * lacunarity
        if rmd != 0.0:
            value = value + rmd * ((_perlin(p) + offset) * pwr * value)
        return np.asarray(value)
    if kind == "HYBRID_MULTIFRACTAL":
        # Per point, the octaves stop once the weight is spent (<= 0.001).
        pwr, value, weight = 1.0, np.zeros(p.shape[0]), np.ones(p.shape[0])
        for _ in range(octaves + 1):
            going = weight > 0.001
            w = np.minimum(weight, 1.0)
            signal = (_perlin(p) + offset) * pwr
            value = np.where(going, value + w * signal, value)
            weight = np.where(going, w * gain * signal, weight)
            pwr *= roughness
            p = p * lacunarity
        if rmd != 0.0:
            more = rmd * np.minimum(weight, 1.0) * ((_perlin(p) + offset) * pwr)
            value = np.where(weight > 0.001, value + more, value)
        return np.asarray(value)
    if kind == "RIDGED_MULTIFRACTAL":
        pwr = roughness
        signal = offset - np.abs(_perlin(p))
        signal = signal * signal
        value = signal
        for _ in range(1, octaves + 1):
            p = p * lacunarity
            weight = np.clip(signal * gain, 0.0, 1.0)
            signal = offset - np.abs(_perlin(p))
            signal = signal * signal * weight
            value = value + signal * pwr
            pwr *= roughness
        return np.asarray(value)
    raise ValueError(f"noise type must be one of {NOISE_TYPES}, got {kind!r}")


def _noise(p: FloatArray, scale: FloatArray, w: FloatArray, params: tuple[Any, ...]) -> FloatArray:
    """Cycles' Noise texture (noise_texture_1d .. 4d) of ``params[8]`` dimensions: of W
    (1D), the vector's x, y (2D), the vector (3D) or (vector, W) (4D), times the scale;
    the point distorted by one noise per dimension at random offsets (seeds 0 to D - 1)
    when Distortion is not 0; then (the value, and two more at offsets D and D + 1 as the
    colour's green and blue)."""
    detail, roughness, lacunarity, normalize, kind, offset, gain, distortion, dims = params
    m = max(p.shape[0], scale.shape[0], w.shape[0])
    p, s = np.broadcast_to(p, (m, p.shape[1])), _f(scale)
    ws = np.broadcast_to(w, (m,))[:, None] * s
    q = {1: ws, 2: p[:, :2] * s, 3: p[:, :3] * s, 4: np.concatenate([p[:, :3] * s, ws], axis=1)}[dims]
    if distortion != 0.0:
        q = q + np.stack([_perlin(q + _noise_offset(seed, dims)) * distortion for seed in range(dims)], axis=1)
    args = (kind, detail, roughness, lacunarity, offset, gain, normalize)
    channels = [_noise_select(q, *args)]
    for seed in (dims, dims + 1):
        channels.append(_noise_select(q + _noise_offset(float(seed), dims), *args))
    return np.stack(channels, axis=1)


# Cycles' Magic texture, step by step: (target, sign, which three of ±x ±y ±z, trig).
_MAGIC_STEPS = (
    ("y", -1.0, (1, -1, 1), "cos"), ("x", 1.0, (1, -1, -1), "cos"), ("z", 1.0, (-1, -1, -1), "sin"),
    ("x", -1.0, (-1, 1, -1), "cos"), ("y", -1.0, (-1, 1, 1), "sin"), ("y", -1.0, (-1, 1, 1), "cos"),
    ("x", 1.0, (1, 1, 1), "cos"), ("z", 1.0, (1, 1, -1), "sin"), ("x", -1.0, (-1, -1, 1), "cos"),
    ("y", -1.0, (1, -1, 1), "sin"),
)


def _magic(p: FloatArray, scale: FloatArray, distortion: FloatArray, depth: int) -> FloatArray:
    """Cycles' svm_magic of p · scale, ``depth`` turns of ``distortion``."""
    q = p[:, :3] * _f(scale)
    d = np.broadcast_to(distortion, (q.shape[0],)).astype(np.float64)
    v = {"x": np.sin((q[:, 0] + q[:, 1] + q[:, 2]) * 5.0),
         "y": np.cos((-q[:, 0] + q[:, 1] - q[:, 2]) * 5.0),
         "z": -np.cos((-q[:, 0] - q[:, 1] + q[:, 2]) * 5.0)}
    if depth > 0:
        for axis in "xyz":
            v[axis] = v[axis] * d
    for target, sign, signs, trig in _MAGIC_STEPS[:max(0, min(depth, 10))]:
        arg = signs[0] * v["x"] + signs[1] * v["y"] + signs[2] * v["z"]
        v[target] = sign * (np.cos(arg) if trig == "cos" else np.sin(arg)) * d
    out = np.stack([v["x"], v["y"], v["z"]], axis=1)
    twice = _f(2.0 * d)
    out = np.where(twice != 0.0, out / np.where(twice != 0.0, twice, 1.0), out)
    return np.asarray(0.5 - out)


def _pcg3(k: npt.NDArray[np.int64]) -> FloatArray:
    """Cycles' hash_int3_to_float3 (``hash_pcg3d_i``, Jarzynski and Olano's PCG3D on
    signed 32-bit integers, masked to 31 bits, over 0x7fffffff) of cells (M, 3)."""
    v = (k.astype(np.int64) & 0xFFFFFFFF).astype(np.uint32)
    with np.errstate(over="ignore"):
        v = v * np.uint32(1664525) + np.uint32(1013904223)
        x, y, z = v[:, 0].copy(), v[:, 1].copy(), v[:, 2].copy()
        x += y * z
        y += z * x
        z += x * y
        x ^= (x.view(np.int32) >> 16).view(np.uint32)  # an arithmetic shift, as on int
        y ^= (y.view(np.int32) >> 16).view(np.uint32)
        z ^= (z.view(np.int32) >> 16).view(np.uint32)
        x += y * z
        y += z * x
        z += x * y
    h = np.stack([x, y, z], axis=1) & np.uint32(0x7FFFFFFF)
    return np.asarray(h.astype(np.float32) * np.float32(1.0 / 2147483647.0), dtype=np.float64)


def _cell_hash(cell: FloatArray, pcg: bool) -> FloatArray:
    """A cell's three random numbers: PCG on its integer position (Blender 5.0 on) or
    lookup3 on its float bits (Blender 4.x)."""
    if pcg:
        return _pcg3(cell.astype(np.int64))
    return np.stack([_hash3(cell), _hash3(cell, 1.0), _hash3(cell, 2.0)], axis=1)


def _voronoi_distance(d: FloatArray, metric: str, exponent: FloatArray | float = 1.0) -> FloatArray:
    if metric == "MANHATTAN":
        return np.asarray(np.abs(d).sum(axis=1))
    if metric == "CHEBYCHEV":
        return np.asarray(np.abs(d).max(axis=1))
    if metric == "MINKOWSKI":
        e = np.asarray(exponent, dtype=np.float64)
        with np.errstate(all="ignore"):
            return np.asarray(np.power(np.power(np.abs(d), _f(e) if e.ndim == 1 else e).sum(axis=1), 1.0 / e))
    return np.asarray(np.sqrt(np.einsum("ij,ij->i", d, d)))


def _smoothstep01(x: FloatArray) -> FloatArray:
    """Cycles' smoothstep(0, 1, x)."""
    t = np.clip(x, 0.0, 1.0)
    return np.asarray(np.where(x < 0.0, 0.0, np.where(x >= 1.0, 1.0, (3.0 - 2.0 * t) * (t * t))))


def _voronoi(p: FloatArray, scale: FloatArray, randomness: FloatArray, metric: str, output: str,
             pcg: bool = True, feature: str = "F1", normalize: bool = False,
             exponent: FloatArray | float = 1.0, smoothness: FloatArray | float = 1.0) -> FloatArray:
    """Cycles' Voronoi in 3D (detail 0), F1, F2 or Smooth F1: (cell colour, distance) or
    the position; Distance to Edge: (0, 0, 0, distance); N-Sphere Radius: (0, 0, 0,
    radius). Randomness clamped to [0, 1], Smoothness halved and clamped to [0, 0.5];
    with ``normalize`` the distance over its bound (the metric's length of (0.5 + 0.5 r)·
    (1, 1, 1), twice that for F2; 0.5 + 0.5 r for the edge)."""
    coord = np.asarray((p[:, :3] * _f(scale)).astype(np.float32), dtype=np.float64)
    cell = np.floor(coord)
    local = coord - cell
    rand = _f(np.clip(randomness, 0.0, 1.0))
    span = (-2, -1, 0, 1, 2) if feature == "SMOOTH_F1" else (-1, 0, 1)
    offsets = [np.array([i, j, k], dtype=np.float64) for k in span for j in span for i in span]
    points = [offset + _cell_hash(cell + offset, pcg) * rand for offset in offsets]
    bound = 0.5 + 0.5 * np.clip(randomness, 0.0, 1.0)
    if feature == "N_SPHERE_RADIUS":
        best, closest, closest_offset = np.full(coord.shape[0], 8.0), np.zeros_like(coord), np.zeros_like(coord)
        for offset, point in zip(offsets, points, strict=True):
            d = _voronoi_distance(point - local, "EUCLIDEAN")
            closer = d < best
            best = np.where(closer, d, best)
            closest = np.where(closer[:, None], point, closest)
            closest_offset = np.where(closer[:, None], offset, closest_offset)
        best, neighbour = np.full(coord.shape[0], 8.0), np.zeros_like(coord)
        for offset in offsets:
            if not offset.any():
                continue
            moved = offset + closest_offset
            point = moved + _cell_hash(cell + moved, pcg) * rand
            d = _voronoi_distance(closest - point, "EUCLIDEAN")
            closer = d < best
            best, neighbour = np.where(closer, d, best), np.where(closer[:, None], point, neighbour)
        radius = _voronoi_distance(neighbour - closest, "EUCLIDEAN") / 2.0
        return np.concatenate([np.zeros_like(coord), radius[:, None]], axis=1)
    if feature == "SMOOTH_F1":
        k = np.clip(np.asarray(smoothness, dtype=np.float64) / 2.0, 0.0, 0.5)
        k = np.broadcast_to(k, (coord.shape[0],))
        if not k.all():  # Smoothness 0 is F1 (Cycles' fractal_voronoi_x_fx)
            f1 = _voronoi(p, scale, randomness, metric, output, pcg, "F1", normalize, exponent)
            if not k.any():
                return f1
            smooth = _voronoi(p, scale, randomness, metric, output, pcg, feature, normalize, exponent,
                              np.where(k > 0.0, 2.0 * k, 1.0))
            return np.asarray(np.where((k > 0.0)[:, None], smooth, f1))
        distance, colour, position = np.full(coord.shape[0], 8.0), np.zeros_like(coord), np.zeros_like(coord)
        for offset, point in zip(offsets, points, strict=True):
            d = _voronoi_distance(point - local, metric, exponent)
            with np.errstate(all="ignore"):
                h = _smoothstep01(0.5 + 0.5 * (distance - d) / k)
            correction = k * h * (1.0 - h)
            distance = distance + (d - distance) * h - correction
            correction = correction / (1.0 + 3.0 * k)
            colour = colour + (_cell_hash(cell + offset, pcg) - colour) * _f(h) - _f(correction)
            position = position + (point - position) * _f(h) - _f(correction)
        if output == "position":
            return _safe_div(*np.broadcast_arrays(cell + position, _f(scale)))
        if normalize:
            distance = distance / _voronoi_distance(np.broadcast_to(_f(bound), coord.shape), metric, exponent)
        return np.concatenate([colour, distance[:, None]], axis=1)
    if feature == "DISTANCE_TO_EDGE":
        closest = np.zeros_like(coord)
        best = np.full(coord.shape[0], np.inf)
        for point in points:
            v = point - local
            d = np.einsum("ij,ij->i", v, v)
            closer = d < best
            best, closest = np.where(closer, d, best), np.where(closer[:, None], v, closest)
        edge = np.full(coord.shape[0], 8.0)
        for point in points:
            v = point - local
            perpendicular = v - closest
            length2 = np.einsum("ij,ij->i", perpendicular, perpendicular)
            along = np.einsum("ij,ij->i", (closest + v) / 2.0, _normalize(perpendicular))
            edge = np.where(length2 > 0.0001, np.minimum(edge, along), edge)
        if normalize:
            edge = edge / bound
        return np.concatenate([np.zeros_like(coord), edge[:, None]], axis=1)
    dist = [np.full(coord.shape[0], np.inf), np.full(coord.shape[0], np.inf)]  # F1, F2
    offset_of = [np.zeros_like(coord), np.zeros_like(coord)]
    point_of = [np.zeros_like(coord), np.zeros_like(coord)]
    for offset, point in zip(offsets, points, strict=True):
        d = _voronoi_distance(point - local, metric, exponent)
        first = d < dist[0]
        second = ~first & (d < dist[1])
        # F2 takes F1's old values where F1 moves, this point where it is only second.
        dist[1] = np.where(first, dist[0], np.where(second, d, dist[1]))
        offset_of[1] = np.where(first[:, None], offset_of[0], np.where(second[:, None], offset, offset_of[1]))
        point_of[1] = np.where(first[:, None], point_of[0], np.where(second[:, None], point, point_of[1]))
        dist[0] = np.where(first, d, dist[0])
        offset_of[0] = np.where(first[:, None], offset, offset_of[0])
        point_of[0] = np.where(first[:, None], point, point_of[0])
    which = 1 if feature == "F2" else 0
    if output == "position":
        return _safe_div(*np.broadcast_arrays(point_of[which] + cell, _f(scale)))
    best = dist[which]
    if normalize:
        corner = np.broadcast_to(_f(bound), coord.shape)
        best = best / (_voronoi_distance(corner, metric, exponent) * (2.0 if feature == "F2" else 1.0))
    colour = _cell_hash(cell + offset_of[which], pcg)
    return np.concatenate([colour, best[:, None]], axis=1)


def _fractal_voronoi(p: FloatArray, scale: FloatArray, randomness: FloatArray, metric: str, output: str,
                     pcg: bool, feature: str, normalize: bool, exponent: FloatArray, smoothness: FloatArray,
                     detail: float, roughness: float, lacunarity: float) -> FloatArray:
    """Cycles' fractal_voronoi_x_fx and fractal_voronoi_distance_to_edge: octaves of
    ``_voronoi`` at scales 1, lacunarity, lacunarity², … weighted by 1, roughness, …,
    the last by Detail's fraction (Detail clamped to [0, 15], Roughness to [0, 1])."""
    detail, roughness = min(max(detail, 0.0), 15.0), min(max(roughness, 0.0), 1.0)
    if detail == 0.0 or roughness == 0.0 or lacunarity == 0.0:
        return _voronoi(p, scale, randomness, metric, output, pcg, feature, normalize, exponent, smoothness)
    bound = 0.5 + 0.5 * np.clip(randomness, 0.0, 1.0)
    amplitude, octave_scale = 1.0, 1.0
    remainder = detail - math.floor(detail)
    edge = feature == "DISTANCE_TO_EDGE"
    total = None
    max_amplitude: Any = bound if edge else 0.0
    # As Cycles: the point scaled once in float32, then each octave's scale on it.
    scaled = np.asarray((p[:, :3] * _f(scale)).astype(np.float32), dtype=np.float64)
    for i in range(math.ceil(detail) + 1):
        octave = _voronoi(scaled, np.array([octave_scale]), randomness, metric, output, pcg, feature, False,
                          exponent, smoothness)
        last = i > detail
        if last and remainder == 0.0:
            break
        t = remainder if last else 1.0
        if edge:
            d = octave[:, 3] / octave_scale
            now = np.full(p.shape[0], 8.0) if total is None else total
            lerp = now + (np.minimum(now, d) - now) * amplitude
            target_amplitude = max_amplitude + (bound / octave_scale - max_amplitude) * amplitude
            total = now + (np.minimum(now, lerp) - now) * t if last else lerp
            max_amplitude = max_amplitude + (target_amplitude - max_amplitude) * t
        elif output == "position":
            now = np.zeros_like(octave) if total is None else total
            moved = now + (octave - now) * amplitude  # (each octave's position over its scale)
            total = now + (moved - now) * t
        else:
            now = np.zeros_like(octave) if total is None else total
            total = now + octave * amplitude * t
            max_amplitude = max_amplitude + amplitude * t
        octave_scale *= lacunarity
        amplitude *= roughness
    assert total is not None
    if edge:
        out = np.zeros((p.shape[0], 4))
        out[:, 3] = total / max_amplitude if normalize else total
        return out
    if output == "position":
        return _safe_div(*np.broadcast_arrays(total, _f(scale)))
    if normalize:
        corner = np.broadcast_to(_f(bound), (p.shape[0], 3))
        bound_distance = _voronoi_distance(corner, metric, exponent) * (2.0 if feature == "F2" else 1.0)
        total = total.copy()
        total[:, 3] /= max_amplitude * bound_distance
        total[:, :3] /= _f(np.asarray(max_amplitude))
    return np.asarray(total)


def orthonormals(n: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cycles' make_orthonormals of unit vectors (M, 3): two unit vectors a, b = n × a."""
    general = (n[:, 0] != n[:, 1]) | (n[:, 0] != n[:, 2])
    a = np.where(general[:, None], np.stack([n[:, 2] - n[:, 1], n[:, 0] - n[:, 2], n[:, 1] - n[:, 0]], axis=1),
                 np.stack([n[:, 2] - n[:, 1], n[:, 0] + n[:, 2], -n[:, 1] - n[:, 0]], axis=1))
    a = _normalize(a)
    return a, np.cross(n, a)


def _bump_step(inputs: dict[str, FloatArray], fw: FloatArray, axis: int) -> FloatArray:
    """Where a Bump node reads its height beside the shaded point: Filter Width × the
    pixel footprint along one of the orthonormals of the geometric normal (M, 3)."""
    e = orthonormals(inputs["ng"])[axis - 1]
    return np.asarray(e * _f(np.broadcast_to(fw, inputs["footprint"].shape) * inputs["footprint"]))


def _attr_at(value: FloatArray, inputs: dict[str, FloatArray], index: int, fw: FloatArray, axis: int
             ) -> FloatArray:
    """An attribute at the point moved by ``_bump_step``: its value plus its gradient
    (``grad<i>``: (M, 4, 3), world space, constant over a triangle) times the step."""
    step = _bump_step(inputs, fw, axis)
    return np.asarray(value + np.einsum("mcj,mj->mc", inputs[f"grad{index}"], step))


def _bump(hc: FloatArray, hx: FloatArray, hy: FloatArray, strength: FloatArray, distance: FloatArray,
          normal: FloatArray, fw: FloatArray, inputs: dict[str, FloatArray], invert: bool) -> FloatArray:
    """Cycles' svm_node_set_bump with its differentials dP.dx, dP.dy the orthonormals of
    the geometric normal (``differential_from_compact``) and the heights read at Filter
    Width × footprint along them: the same normal, the common factors divided out."""
    e1, e2 = orthonormals(inputs["ng"])
    n = np.broadcast_to(normal, e1.shape)
    rx, ry = np.cross(e2, n), np.cross(n, e1)
    det = _dot(e1, rx)
    eps = np.broadcast_to(fw, inputs["footprint"].shape) * inputs["footprint"]
    grad = (_f(hx - hc) * rx + _f(hy - hc) * ry) / _f(np.where(eps > 0.0, eps, 1.0))
    grad = np.where(_f(eps) > 0.0, grad, 0.0)
    scale = -distance if invert else distance
    out = _normalize(_f(np.abs(det)) * n - _f(scale * np.where(det < 0.0, -1.0, 1.0)) * grad)
    zero = ~np.any(out != 0.0, axis=1)
    k = _f(np.maximum(np.broadcast_to(strength, zero.shape), 0.0))
    mixed = _normalize(k * out + (1.0 - k) * n)
    return np.asarray(np.where(zero[:, None], n, mixed))


def _vector_displacement_tangent(d: FloatArray, tangent: FloatArray, normal: FloatArray, lin: FloatArray
                                 ) -> FloatArray:
    """Cycles' Vector Displacement in Tangent space: ``d`` along the object-space tangent
    T (``otangent:``, with its sign), the normal taken into the object's space N =
    normalize(Lᵀ n) and the bitangent normalize(N × T) × sign, then through L."""
    m = max(d.shape[0], tangent.shape[0], normal.shape[0])
    d, t, n = (np.broadcast_to(v, (m, v.shape[1])) for v in (d, tangent, normal))
    no = _normalize(n @ lin)
    b = _normalize(np.cross(no, t[:, :3])) * t[:, 3:4]
    return np.asarray((t[:, :3] * d[:, :1] + no * d[:, 1:2] + b * d[:, 2:3]) @ lin.T)


def _normal_map(colour: FloatArray, strength: FloatArray, tangent: FloatArray, normal: FloatArray,
                space: str) -> FloatArray:
    """Cycles' Normal Map node (svm_node_normal_map): the colour as a normal, in tangent
    space (the mesh's tangent and sign: B = sign · N × T) or world space, blended with
    the surface normal by the strength."""
    c = 2.0 * colour - 1.0
    n = _normalize(np.broadcast_to(normal, np.broadcast_shapes(normal.shape, c.shape)).astype(np.float64))
    if space == "TANGENT":
        t = tangent[:, :3]
        shape = np.broadcast_shapes(n.shape, t.shape)
        b = _f(tangent[:, 3]) * np.cross(np.broadcast_to(n, shape), np.broadcast_to(t, shape))
        mapped = _normalize(c[:, 0:1] * t + c[:, 1:2] * b + c[:, 2:3] * n)
    else:
        mapped = _normalize(np.broadcast_to(c, n.shape).astype(np.float64))
    k = np.maximum(_f(strength), 0.0)
    return _normalize(n + (mapped - n) * k)


def _fresnel_dielectric(c: FloatArray, eta: FloatArray) -> FloatArray:
    """Cycles' fresnel_dielectric_cos at |cos| ``c`` for relative IOR ``eta`` (1 past
    total internal reflection)."""
    g2 = eta * eta - 1.0 + c * c
    g = np.sqrt(np.maximum(g2, 0.0))
    with np.errstate(all="ignore"):
        a = (g - c) / (g + c)
        b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0)
        return np.asarray(np.where(g2 > 0.0, 0.5 * a * a * (1.0 + b * b), 1.0))


def _map_range(value: FloatArray, from_min: FloatArray, from_max: FloatArray, to_min: FloatArray,
               to_max: FloatArray, steps: FloatArray, clamp: FloatArray, kind: str) -> FloatArray:
    """Cycles' Map Range (svm_node_map_range for floats: 0 where From Min = From Max;
    svm_node_vector_map_range per component), then, with ``clamp`` (1), its Range clamp
    to [To Min, To Max] either way round (floats: after Linear and Stepped only, as
    ``MapRangeNode::expand``; vectors: the same)."""
    v, f0, f1, t0, t1, st = np.broadcast_arrays(value, from_min, from_max, to_min, to_max, steps)
    width = f1 - f0
    t = _safe_div(v - f0, width)
    if kind == "STEPPED":
        t = np.where(st > 0.0, np.floor(t * (st + 1.0)) / np.where(st > 0.0, st, 1.0), 0.0)
    elif kind == "SMOOTHSTEP":
        x: FloatArray = np.clip(t, 0.0, 1.0)
        t = np.asarray((3.0 - 2.0 * x) * (x * x), dtype=np.float64)
    elif kind == "SMOOTHERSTEP":
        x = np.clip(t, 0.0, 1.0)
        t = np.asarray(x * x * x * (x * (x * 6.0 - 15.0) + 10.0), dtype=np.float64)
    result = t0 + t * (t1 - t0)
    if v.ndim == 1:
        result = np.where(width != 0.0, result, 0.0)
    if float(np.asarray(clamp).reshape(-1)[0]) > 0.5 and kind in ("LINEAR", "STEPPED"):
        result = np.clip(result, np.minimum(t0, t1), np.maximum(t0, t1))
    return np.asarray(result)


def _fresnel(dielectric: FloatArray, metal: FloatArray, normal: FloatArray, view: FloatArray,
             eta: float) -> FloatArray:
    """A perfect mirror's reflectance at the angle between ``normal`` and ``view``: the
    exact dielectric Fresnel of relative IOR ``eta`` (Cycles' fresnel_dielectric_cos)
    weighted by ``dielectric``, plus Schlick's from F0 = ``metal``."""
    c = np.clip(np.einsum("ij,ij->i", *np.broadcast_arrays(_normalize(normal), _normalize(view))), 1e-4, 1.0)
    exact = _fresnel_dielectric(c, np.asarray(eta, dtype=np.float64))
    schlick = metal + (np.clip(50.0 * metal, 0.0, 1.0) - metal) * _f((1.0 - c) ** 5)
    return np.asarray(dielectric * _f(exact) + schlick)


def _bspline(f: FloatArray) -> list[FloatArray]:
    """The four uniform cubic B-spline weights at fraction ``f``."""
    f2, f3 = f * f, f * f * f
    return [(-f3 + 3 * f2 - 3 * f + 1) / 6, (3 * f3 - 6 * f2 + 4) / 6, (-3 * f3 + 3 * f2 + 3 * f + 1) / 6, f3 / 6]


def sample_image(texels: npt.NDArray[np.float32], uv: FloatArray, interpolation: str = "Linear",
                 extension: str = "REPEAT") -> FloatArray:
    """RGBA samples (M, 4) of ``texels`` (H, W, 4; row 0 at v = 0) at ``uv`` (M, 2), as
    Cycles samples an Image Texture: Closest (the texel under the point), Linear
    (bilinear between texel centres; Smart too) or Cubic (a cubic B-spline), with extension
    Repeat, Extend (edge texels), Clip (transparent black outside 0..1) or Mirror."""
    h, w = texels.shape[:2]
    u, v = np.asarray(uv[:, 0], dtype=np.float64), np.asarray(uv[:, 1], dtype=np.float64)
    t = texels.astype(np.float64, copy=False)

    def index(i: npt.NDArray[np.int64], n: int) -> npt.NDArray[np.int64]:
        if extension == "EXTEND" or extension == "CLIP":
            return np.clip(i, 0, n - 1)
        if extension == "MIRROR":
            period = np.mod(i, 2 * n)
            return np.where(period < n, period, 2 * n - 1 - period)
        return np.mod(i, n)

    if interpolation == "Closest":
        out = t[index(np.floor(v * h).astype(np.int64), h), index(np.floor(u * w).astype(np.int64), w)]
    elif interpolation == "Cubic":
        # Cycles' bicubic: a uniform cubic B-spline over the 4 × 4 texels around the point.
        x, y = u * w - 0.5, v * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        wx, wy = _bspline(x - x0), _bspline(y - y0)
        out = np.zeros((u.shape[0], 4))
        for j in range(4):
            row = index(y0.astype(np.int64) + j - 1, h)
            for i in range(4):
                col = index(x0.astype(np.int64) + i - 1, w)
                out += (wx[i] * wy[j])[:, None] * t[row, col]
    else:
        x, y = u * w - 0.5, v * h - 0.5
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        i0, j0 = index(x0.astype(np.int64), w), index(y0.astype(np.int64), h)
        i1, j1 = index(x0.astype(np.int64) + 1, w), index(y0.astype(np.int64) + 1, h)
        top = t[j0, i0] * (1 - fx) + t[j0, i1] * fx
        bottom = t[j1, i0] * (1 - fx) + t[j1, i1] * fx
        out = top * (1 - fy) + bottom * fy
    if extension == "CLIP":
        inside = (u >= 0.0) & (u <= 1.0) & (v >= 0.0) & (v <= 1.0)
        out = np.where(inside[:, None], out, 0.0)
    return np.asarray(out)


def _lut(x: FloatArray, table: FloatArray, interpolate: bool, extrapolate: bool) -> FloatArray:
    """Cycles' ``rgb_ramp_lookup`` of ``x`` (M,) in a table (N, 4) spanning 0..1."""
    n = table.shape[0]
    f = np.clip(x, 0.0, 1.0) * (n - 1)
    i = np.clip(np.floor(f).astype(np.int64), 0, n - 1)
    t = (f - i)[:, None]
    out = table[i]
    if interpolate:
        out = np.where(t > 0, (1 - t) * out + t * table[np.minimum(i + 1, n - 1)], out)
    if extrapolate:
        low, high = x < 0.0, x > 1.0
        below = table[0] + (table[0] - table[1]) * (-x)[:, None] * (n - 1)
        above = table[-1] + (table[-1] - table[-2]) * (x - 1.0)[:, None] * (n - 1)
        out = np.where(low[:, None], below, np.where(high[:, None], above, out))
    return np.asarray(out)


def _mapping(v: FloatArray, loc: FloatArray, rot: FloatArray, scale: FloatArray, kind: str) -> FloatArray:
    def euler(r: FloatArray) -> FloatArray:  # (M, 3, 3) as Blender's XYZ Euler: Rz · Ry · Rx
        cx, cy, cz = np.cos(r[:, 0]), np.cos(r[:, 1]), np.cos(r[:, 2])
        sx, sy, sz = np.sin(r[:, 0]), np.sin(r[:, 1]), np.sin(r[:, 2])
        return np.stack([
            np.stack([cy * cz, sy * sx * cz - cx * sz, sy * cx * cz + sx * sz], axis=-1),
            np.stack([cy * sz, sy * sx * sz + cx * cz, sy * cx * sz - sx * cz], axis=-1),
            np.stack([-sy, cy * sx, cy * cx], axis=-1)], axis=-2)

    m = euler(np.broadcast_to(rot, (max(v.shape[0], rot.shape[0]), 3)))
    if kind == "POINT":
        return np.asarray(np.einsum("mij,mj->mi", m, np.broadcast_to(v * scale, (m.shape[0], 3))) + loc)
    if kind == "TEXTURE":
        inv = np.einsum("mij,mj->mi", np.transpose(m, (0, 2, 1)), np.broadcast_to(v - loc, (m.shape[0], 3)))
        return _safe_div(*np.broadcast_arrays(inv, scale))
    if kind == "VECTOR":
        return np.asarray(np.einsum("mij,mj->mi", m, np.broadcast_to(v * scale, (m.shape[0], 3))))
    n = np.einsum("mij,mj->mi", m, np.broadcast_to(_safe_div(*np.broadcast_arrays(v, scale)), (m.shape[0], 3)))
    return _normalize(n)


# Cycles' blackbody fit (kernel/tables.h): a/t + b·t + c for red and green, a cubic in t
# for blue, in seven temperature ranges from these lower bounds.
_BLACKBODY_BOUNDS = (965.0, 1167.0, 1449.0, 1902.0, 3315.0, 6365.0)
_BLACKBODY_R = ((1.61919106e+03, -2.05010916e-03, 5.02995757e+00), (2.48845471e+03, -1.11330907e-03, 3.22621544e+00),
                (3.34143193e+03, -4.86551192e-04, 1.76486769e+00), (4.09461742e+03, -1.27446582e-04, 7.25731635e-01),
                (4.67028036e+03, 2.91258199e-05, 1.26703442e-01), (4.59509185e+03, 2.87495649e-05, 1.50345020e-01),
                (3.78717450e+03, 9.35907826e-06, 3.99075871e-01))
_BLACKBODY_G = ((-4.88999748e+02, 6.04330754e-04, -7.55807526e-02), (-7.55994277e+02, 3.16730098e-04, 4.78306139e-01),
                (-1.02363977e+03, 1.20223470e-04, 9.36662319e-01), (-1.26571316e+03, 4.87340896e-06, 1.27054498e+00),
                (-1.42529332e+03, -4.01150431e-05, 1.43972784e+00), (-1.17554822e+03, -2.16378048e-05, 1.30408023e+00),
                (-5.00799571e+02, -4.59832026e-06, 1.09098763e+00))
_BLACKBODY_B = ((5.96945309e-11, -4.85742887e-08, -9.70622247e-05, -4.07936148e-03),
                (2.40430366e-11, 5.55021075e-08, -1.98503712e-04, 2.89312858e-02),
                (-1.40949732e-11, 1.89878968e-07, -3.56632824e-04, 9.10767778e-02),
                (-3.61460868e-11, 2.84822009e-07, -4.93211319e-04, 1.56723440e-01),
                (-1.97075738e-11, 1.75359352e-07, -2.50542825e-04, -2.22783266e-02),
                (-1.61997957e-13, -1.64216008e-08, 3.86216271e-04, -7.38077418e-01),
                (6.72650283e-13, -2.73078809e-08, 4.24098264e-04, -7.52335691e-01))
_BLACKBODY_HOT = (0.8262954810464208, 0.9945080501520986, 1.566307710274283)  # from 12000 K
_BLACKBODY_COLD = (5.413294490189271, -0.20319390035873933, -0.0822535242887164)  # below 800 K


def _blackbody(t: FloatArray) -> FloatArray:
    """Cycles' Blackbody node: svm_math_blackbody_color_rec709(t), clamped at 0 (Rec.709
    is the scene's linear space here)."""
    t = np.asarray(t, dtype=np.float64)
    i = np.searchsorted(np.asarray(_BLACKBODY_BOUNDS), t, side="right")
    r, g, b = (np.asarray(table)[np.minimum(i, 6)] for table in (_BLACKBODY_R, _BLACKBODY_G, _BLACKBODY_B))
    safe = np.where(t > 0.0, t, 1.0)
    fit = np.stack([r[:, 0] / safe + r[:, 1] * t + r[:, 2], g[:, 0] / safe + g[:, 1] * t + g[:, 2],
                    ((b[:, 0] * t + b[:, 1]) * t + b[:, 2]) * t + b[:, 3]], axis=1)
    fit = np.where((t >= 12000.0)[:, None], np.asarray(_BLACKBODY_HOT), fit)
    fit = np.where((t < 800.0)[:, None], np.asarray(_BLACKBODY_COLD), fit)
    return np.maximum(fit, 0.0)


def _blackbody_glsl() -> str:
    """sp_blackbody: ``_blackbody`` in GLSL, its tables as constant arrays."""
    def rows(table: tuple[tuple[float, ...], ...], kind: str) -> str:
        return ", ".join(f"{kind}({', '.join(repr(v) for v in row)})" for row in table)

    bounds = " ".join(f"i += int(t >= {v!r});" for v in _BLACKBODY_BOUNDS)
    return (f"const vec3 SP_BB_R[7] = vec3[7]({rows(_BLACKBODY_R, 'vec3')});\n"
            f"const vec3 SP_BB_G[7] = vec3[7]({rows(_BLACKBODY_G, 'vec3')});\n"
            f"const vec4 SP_BB_B[7] = vec4[7]({rows(_BLACKBODY_B, 'vec4')});\n"
            "vec3 sp_blackbody(float t) {\n"
            f"  if (t >= 12000.0) {{ return max(vec3{_BLACKBODY_HOT!r}, 0.0); }}\n"
            f"  if (t < 800.0) {{ return max(vec3{_BLACKBODY_COLD!r}, 0.0); }}\n"
            f"  int i = 0; {bounds}\n"
            "  vec3 r = SP_BB_R[i], g = SP_BB_G[i]; vec4 b = SP_BB_B[i];\n"
            "  return max(vec3(r.x / t + r.y * t + r.z, g.x / t + g.y * t + g.z,"
            " ((b.x * t + b.y) * t + b.z) * t + b.w), 0.0);\n}\n")


def _axis_rotate(v: FloatArray, axis: FloatArray, angle: FloatArray) -> FloatArray:
    """Cycles' rotate_around_axis of ``v`` about the unit ``axis`` by ``angle``, or ``v``
    where the axis has no length (svm_node_vector_rotate)."""
    m = max(v.shape[0], axis.shape[0], angle.shape[0])
    v, axis = np.broadcast_to(v, (m, 3)), np.broadcast_to(axis, (m, 3))
    length = np.sqrt(np.einsum("ij,ij->i", axis, axis))
    u = axis / np.where(length > 0.0, length, 1.0)[:, None]
    c, s = np.broadcast_to(np.cos(angle), (m,)), np.broadcast_to(np.sin(angle), (m,))
    k = 1.0 - c
    x, y, z = u[:, 0], u[:, 1], u[:, 2]
    px, py, pz = v[:, 0], v[:, 1], v[:, 2]
    r = np.stack([(c + k * x * x) * px + (k * x * y - z * s) * py + (k * x * z + y * s) * pz,
                  (k * x * y + z * s) * px + (c + k * y * y) * py + (k * y * z - x * s) * pz,
                  (k * x * z - y * s) * px + (k * y * z + x * s) * py + (c + k * z * z) * pz], axis=1)
    return np.asarray(np.where((length > 0.0)[:, None], r, v))


def _mix(t: FloatArray, a: FloatArray, b: FloatArray, blend: str, clamp: bool) -> FloatArray:
    out = MIX_BLENDS[blend][0](_f(t) if a.ndim == 2 and t.ndim == 1 else t, a, b)
    return np.clip(out, 0.0, 1.0) if clamp else np.asarray(out)


# The parts of a pass's ray state (``shading.ray_state``, the GPU's rows of the same
# names in order): name -> (first float, shape).
RAY_PARTS: dict[str, tuple[int, tuple[int, ...]]] = {
    "plane": (0, (4,)), "info": (4, (4,)), "axis": (8, (4,)),
    "real": (12, (4, 4)), "view": (28, (4, 4)), "clip": (44, (4, 4)),
}
RAY_STATE_SIZE = 60
_NO_RAY = np.concatenate([np.zeros(12), np.eye(4).reshape(-1), np.eye(4).reshape(-1), np.eye(4).reshape(-1)])


def ray_part(inputs: dict[str, FloatArray], name: str) -> FloatArray:
    """Part ``name`` of ``inputs["ray"]`` (``RAY_PARTS``); without one, a camera ray with
    no clip start and identity maps."""
    state = inputs.get("ray")
    ray = _NO_RAY if state is None else np.asarray(state, dtype=np.float64).reshape(-1)
    start, shape = RAY_PARTS[name]
    return ray[start:start + int(np.prod(shape))].reshape(shape)


def _real_point(inputs: dict[str, FloatArray]) -> FloatArray:
    """The shaded point where Cycles' ray meets it (inside a mirror, the real one)."""
    real = ray_part(inputs, "real")
    return np.asarray(inputs["position"] @ real[:3, :3].T + real[:3, 3])


def _vector_transform(v: FloatArray, kind: str, source: str, target: str, inputs: dict[str, FloatArray]) -> FloatArray:
    """Cycles' svm_node_vector_transform of ``v`` (M, 3), a POINT, VECTOR or NORMAL, from
    WORLD, OBJECT or CAMERA space to another: World is the real world (inside a mirror,
    through the ray state's map), Camera Cycles' camera space (+Z forward), Object the
    object's (its linear map in the real world and its location, ``MeshData``)."""
    real, view = ray_part(inputs, "real"), ray_part(inputs, "view")
    flip = np.diag([1.0, 1.0, -1.0])
    to_cam, cam_t = flip @ view[:3, :3], flip @ view[:3, 3]  # worldtocamera (orthonormal)
    lin = real[:3, :3] @ np.asarray(inputs.get("object_linear", np.eye(3)), dtype=np.float64)
    info = np.asarray(inputs.get("object_info", np.zeros((1, 12))), dtype=np.float64).reshape(-1)
    location = info[4:7]
    out = np.broadcast_to(np.asarray(v, dtype=np.float64), (inputs["position"].shape[0], 3))

    def apply(m: FloatArray, x: FloatArray, t: FloatArray | None = None, unit: bool = False) -> FloatArray:
        y = x @ m.T + (t if t is not None else 0.0)
        return _normalize(y) if unit else np.asarray(y)

    normal, point = kind == "NORMAL", kind == "POINT"
    inverse = np.linalg.inv(lin) if abs(np.linalg.det(lin)) > 1e-30 else np.eye(3)

    def world_to_object(x: FloatArray) -> FloatArray:
        if normal:
            return apply(lin.T, x, unit=True)
        return apply(inverse, x - location if point else x)

    def world_to_camera(x: FloatArray) -> FloatArray:
        return apply(to_cam, x, cam_t if point else None, unit=normal)

    if source == "WORLD":
        if target == "CAMERA":
            out = world_to_camera(out)
        elif target == "OBJECT":
            out = world_to_object(out)
    elif source == "CAMERA":
        if target in ("WORLD", "OBJECT"):
            out = apply(to_cam.T, out - cam_t if point else out, unit=normal)
        if target == "OBJECT":
            out = world_to_object(out)
    elif source == "OBJECT":
        if target in ("WORLD", "CAMERA"):
            if normal:
                out = apply(inverse.T, out, unit=True)
            else:
                out = apply(lin, out, location if point else None)
        if target == "CAMERA":
            out = world_to_camera(out)
    return np.asarray(out)


def _light_path(what: str, inputs: dict[str, FloatArray]) -> FloatArray:
    """A Light Path output (``shading.LIGHT_PATH_OUTPUTS``) from the pass's ray state
    (``inputs["ray"]``: ``shading.ray_state``; absent: a camera ray from a point eye with
    no clip start), the eye (``inputs["eye"]``) and the position."""
    p = inputs["position"]
    info, axis = ray_part(inputs, "info"), ray_part(inputs, "axis")
    level, near, reflected = info[0], info[1], info[2] > 0.5
    if what == "camera":
        return np.full(p.shape[0], 1.0 if level == 0 else 0.0)
    if what == "mirror":
        return np.full(p.shape[0], 1.0 if level > 0 else 0.0)
    if what == "depth":
        return np.full(p.shape[0], float(level))
    eye = np.asarray(inputs.get("eye", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64).reshape(-1)
    point = eye[3] != 0.0
    to_eye = eye[:3] / (eye[3] if point else 1.0) - p
    distance = np.sqrt(np.einsum("ij,ij->i", to_eye, to_eye))
    if reflected:  # from the mirror: the part of the eye's straight line beyond the plane
        plane = ray_part(inputs, "plane")
        s_p = p @ plane[:3] + plane[3]
        if point:
            s_e = float(plane[:3] @ (eye[:3] / eye[3]) + plane[3])
            return np.asarray(distance * s_p / np.where(s_p - s_e != 0.0, s_p - s_e, -1e-30))
        return np.asarray(-s_p / (float(plane[:3] @ eye[:3]) or 1e-30))  # parallel rays toward the eye
    depth = p @ axis[:3] + axis[3]
    if not point:  # orthographic: rays start on the near plane, parallel
        return np.asarray(depth - near)
    return np.asarray(distance * (1.0 - near / np.where(depth != 0.0, depth, 1e-30))) if near else distance


def _eval_op(op: Op, a: list[FloatArray], inputs: dict[str, FloatArray], textures: Sequence[Any]) -> FloatArray:
    k, p = op.kind, op.params
    if k == "const":
        v = np.asarray(p, dtype=np.float64)
        return v if op.size == 1 else v[None, :]
    if k == "attr":
        return inputs[f"attr{p[0]}"]
    if k == "attr_at":
        return _attr_at(a[0], inputs, int(p[0]), a[1], int(p[1]))
    if k == "obj_dir":  # L · normalize(Lᵀ n): a normal through the object's space and back
        lin = inputs.get("object_linear", np.eye(3))
        return np.asarray(_normalize(np.broadcast_to(a[0], (max(a[0].shape[0], 1), 3)) @ lin) @ lin.T)
    if k == "obj_vec":  # L · v: a vector of the object's space in the world
        lin = inputs.get("object_linear", np.eye(3))
        return np.asarray(np.broadcast_to(a[0], (max(a[0].shape[0], 1), 3)) @ lin.T)
    if k == "vdisp_tangent":
        return _vector_displacement_tangent(a[0], a[1], a[2], inputs.get("object_linear", np.eye(3)))
    if k == "bump":
        return _bump(a[0], a[1], a[2], a[3], a[4], a[5], a[6], inputs, bool(p[0]))
    if k in ("normal", "view", "sky_dir", "position", "backfacing"):
        return inputs[k]
    if k == "light_path":
        return _light_path(str(p[0]), inputs)
    if k == "vtransform":
        return _vector_transform(a[0], str(p[0]), str(p[1]), str(p[2]), inputs)
    if k == "reflect_dir":  # Cycles' Reflection: 2 (N · I) N − I
        return np.asarray(2.0 * np.einsum("ij,ij->i", a[0], a[1])[:, None] * a[0] - a[1])
    if k == "obj_normal":  # normalize(Lᵀ N): the normal in the object's space (object_inverse_normal_transform)
        return _normalize(np.asarray(np.asarray(a[0]) @ inputs.get("object_linear", np.eye(3))))
    if k in ("texco_camera", "texco_window"):
        point = _real_point(inputs)
        if k == "texco_camera":  # Cycles' camera space looks along +Z
            view = ray_part(inputs, "view")
            return np.asarray((point @ view[:3, :3].T + view[:3, 3]) * np.array([1.0, 1.0, -1.0]))
        projection = ray_part(inputs, "clip")
        clip = point @ projection[:, :3].T + projection[:, 3]
        w = np.where(clip[:, 3] != 0.0, clip[:, 3], 1e-30)
        return np.stack([clip[:, 0] / w * 0.5 + 0.5, clip[:, 1] / w * 0.5 + 0.5, np.zeros(w.shape)], axis=1)
    if k == "real_pos":
        return _real_point(inputs)
    if k in ("real_dir", "virtual_dir", "virtual_vec"):
        real = ray_part(inputs, "real")
        if k == "virtual_vec":  # a real-world vector in the pass's world (the map is orthogonal)
            return np.asarray(np.asarray(a[0]) @ real[:3, :3])
        # A direction into the real world, or back.
        return _normalize(np.asarray(a[0]) @ (real[:3, :3].T if k == "real_dir" else real[:3, :3]))
    if k == "obj_attr":  # slot p[0] of the object's attributes (vec4 each)
        values = inputs.get("object_attrs", np.zeros((1, 4 * MAX_OBJECT_ATTRIBUTES)))
        return values[:, 4 * int(p[0]):4 * int(p[0]) + 4]
    if k == "obj_info":  # a slice of the mesh's Object Info (shading.OBJECT_INFO_FIELDS)
        info = inputs.get("object_info", np.zeros((1, 12)))
        part = info[:, int(p[0]):int(p[0]) + op.size]
        return part[:, 0] if op.size == 1 else part
    if k == "map_range":
        return _map_range(a[0], a[1], a[2], a[3], a[4], a[5], a[6], str(p[0]))
    if k == "gamma":  # Cycles' svm_math_gamma_color: each positive channel to the power gamma; 1 for gamma 0
        c, g = np.broadcast_arrays(a[0], _f(a[1]))
        return np.where(g == 0.0, 1.0, np.where(c > 0.0, np.power(np.where(c > 0.0, c, 1.0), g), c))
    if k == "blackbody":
        return _blackbody(a[0])
    if k == "fresnel_cos":  # Cycles' fresnel_dielectric_cos(dot(wi, N), eta), eta by the side seen
        cos = np.abs(np.einsum("ij,ij->i", *np.broadcast_arrays(a[2], a[3])))
        eta = np.where(inputs["backfacing"] > 0.5, a[1], a[0])
        return _fresnel_dielectric(cos, eta)
    if k == "facing":  # Cycles' Layer Weight Facing
        f = np.abs(np.einsum("ij,ij->i", *np.broadcast_arrays(a[1], a[2])))
        blend = np.broadcast_to(a[0], f.shape)
        bc = np.clip(blend, 0.0, 1.0 - 1e-5)
        exponent = np.where(bc < 0.5, 2.0 * bc, 0.5 / (1.0 - bc))
        return np.asarray(1.0 - np.where(blend != 0.5, np.power(f, exponent), f))
    if k == "equirect":  # a direction as equirectangular (u, v, 0), as Cycles maps its environment
        d = _normalize(a[0][:, :3])
        u = -np.arctan2(d[:, 1], d[:, 0]) / (2.0 * np.pi) + 0.5
        v = np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])) / np.pi + 0.5
        return np.stack([u, v, np.zeros_like(u)], axis=1)
    if k == "fresnel":
        return _fresnel(a[0], a[1], a[2], a[3], float(p[0]))
    if k == "swz":
        x = a[0]
        return x[:, p[0]] if len(p) == 1 else x[:, list(p)]
    if k == "f2v":
        return np.repeat(_f(a[0]), op.size, axis=1)
    if k == "vec":
        return np.stack(np.broadcast_arrays(*a), axis=1)
    if k == "lum":
        return np.asarray(a[0][:, :3] @ np.asarray(LUMINANCE))
    if k == "avg":
        return np.asarray(a[0][:, :3].mean(axis=1))
    if k == "arith":
        x, y = a
        if x.ndim != y.ndim:
            x, y = (_f(x), y) if x.ndim == 1 else (x, _f(y))
        if p[0] == "+":
            return x + y
        if p[0] == "-":
            return x - y
        if p[0] == "*":
            return x * y
        return _safe_div(*np.broadcast_arrays(x, y))
    if k == "math":
        out = MATH_OPS[p[0]][0](a[0], a[1], a[2])
        return np.clip(out, 0.0, 1.0) if p[1] else np.asarray(out)
    if k == "vmath":
        return np.asarray(VECTOR_OPS[p[0]][0](a[0], a[1], a[2], a[3]))
    if k == "clamp":
        return np.clip(a[0], a[1] if a[1].ndim == a[0].ndim else _f(a[1]), a[2] if a[2].ndim == a[0].ndim else _f(a[2]))
    if k == "mix":
        return _mix(a[0], a[1], a[2], p[0], p[1])
    if k == "checker":
        return _checker(*a)
    if k == "brick":
        return _brick(a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9],
                      float(p[0]), int(p[1]), float(p[2]), int(p[3]))
    if k == "gradient":
        return _gradient(a[0], p[0])
    if k == "wave":
        return _wave(a[0], a[1], a[2], *p)
    if k == "normal_map":
        return _normal_map(a[0], a[1], a[2], a[3], p[0])
    if k == "noise":
        return _noise(a[0], a[1], a[2], p)
    if k == "magic":
        return _magic(a[0], a[1], a[2], int(p[0]))
    if k == "white_noise":
        return _white_noise(a[0], a[1], int(p[0]))
    if k == "axis_rotate":
        return _axis_rotate(a[0], a[1], a[2])
    if k == "voronoi":
        if len(p) > 5 and p[5] != 0.0:  # Detail, Roughness, Lacunarity: octaves
            return _fractal_voronoi(a[0], a[1], a[2], p[0], p[1], p[2] == "pcg", p[3], p[4], a[3], a[4],
                                    float(p[5]), float(p[6]), float(p[7]))
        return _voronoi(a[0], a[1], a[2], p[0], p[1], p[2] == "pcg", *p[3:5], *a[3:])
    if k == "image":
        texels = textures[p[0]].texels
        return sample_image(texels, np.broadcast_to(a[0], (a[0].shape[0], 3))[:, :2], p[1], p[2])
    if k == "lut":
        table = textures[p[0]].texels[0].astype(np.float64)
        interp, extra, lo, span, mode = p[1:6]
        if mode == "ramp":
            return _lut((a[0] - lo) / span, table, interp, extra)
        x = (a[0] - lo) / span
        chans = [_lut(x[:, c], table, interp, extra)[:, c] for c in range(3)]
        return np.stack(chans, axis=1)
    if k == "hsv":
        return _hsv(*a)
    if k == "rgb2hsv":
        return _rgb_to_hsv(a[0])
    if k == "hsv2rgb":
        return _hsv_to_rgb(a[0])
    if k == "rgb2hsl":
        return _rgb_to_hsl(np.broadcast_to(a[0], (max(a[0].shape[0], 1), 3)))
    if k == "hsl2rgb":
        return _hsl_to_rgb(np.broadcast_to(a[0], (max(a[0].shape[0], 1), 3)))
    if k == "invert":
        return np.asarray((1.0 - _f(a[0])) * a[1] + _f(a[0]) * (1.0 - a[1]))
    if k == "bc":
        c, bright, contrast = a[0], _f(a[1]), _f(a[2])
        return np.asarray(np.maximum((1.0 + contrast) * c + bright - contrast * 0.5, 0.0))
    if k == "mapping":
        return _mapping(a[0], a[1], a[2], a[3], p[0])
    raise ValueError(f"unknown material operation {k!r}")


def triangle_gradients(world: FloatArray, values: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per triangle of ``world`` (T, 3, 3) corners: the gradients (T, C, 3) in world space
    of ``values`` (T, 3, C), linear over each triangle (the rate of change along its
    plane; 0 on a degenerate one), and its unit normal (T, 3) (0 when degenerate)."""
    e1, e2 = world[:, 1] - world[:, 0], world[:, 2] - world[:, 0]
    n = np.cross(e1, e2)
    u1, u2 = np.cross(e2, n), np.cross(n, e1)  # the dual basis of (e1, e2) in the plane
    d1, d2 = np.einsum("tj,tj->t", e1, u1), np.einsum("tj,tj->t", e2, u2)
    ok = (d1 != 0.0) & (d2 != 0.0)
    u1 = np.where(ok[:, None], u1 / np.where(ok, d1, 1.0)[:, None], 0.0)
    u2 = np.where(ok[:, None], u2 / np.where(ok, d2, 1.0)[:, None], 0.0)
    da1, da2 = values[:, 1] - values[:, 0], values[:, 2] - values[:, 0]
    grads = np.einsum("tc,tj->tcj", da1, u1) + np.einsum("tc,tj->tcj", da2, u2)
    return np.asarray(grads), _normalize(n)


def evaluate(graph: Graph, inputs: dict[str, FloatArray]) -> dict[str, FloatArray]:
    """The graph's outputs per point: ``inputs`` holds ``attr<i>`` (M, 4) for each of
    ``graph.attributes`` and ``normal`` / ``view`` (toward the eye) / ``sky_dir`` (M, 3);
    returns ``diffuse``,
    ``emission``, ``specular`` (M, 3) and ``alpha`` (M,), broadcast to M points."""
    m = next((v.shape[0] for v in inputs.values()), 1)
    values: list[FloatArray] = []
    for op in graph.ops:
        values.append(_eval_op(op, [values[i] for i in op.args], inputs, graph.textures))
    out: dict[str, FloatArray] = {}
    outputs = [("diffuse", 3), ("emission", 3), ("specular", 3), ("alpha", 1)]
    if graph.roughness >= 0:
        outputs.append(("roughness", 1))
    if graph.normal >= 0:
        outputs.append(("normal", 3))
    for name, size in outputs:
        v = values[getattr(graph, name)]
        out[name] = np.broadcast_to(v, (m, size) if size > 1 else (m,)).astype(np.float64)
    return out


# ---------------------------------------------------------------------------------------
# GLSL

# Cycles' fBM and multifractals (fractal_noise.h) and the Noise texture's colour (its
# value at two more offsets), for a point type @T of one dimension (suffix @D: "" for
# 3D, "1", "2", "4" for the others, added to a shader only where a graph reads them).
_FRACTAL_GLSL = """
float sp_fbm@D(@T p, float detail, float roughness, float lacunarity, int normalize) {
  float fscale = 1.0, amp = 1.0, maxamp = 0.0, total = 0.0;
  for (int i = 0; i <= int(detail); i++) {
    total += sp_perlin@D(fscale * p) * amp;
    maxamp += amp;
    amp *= roughness;
    fscale *= lacunarity;
  }
  float rmd = detail - floor(detail);
  if (rmd != 0.0) {
    float more = total + sp_perlin@D(fscale * p) * amp;
    return normalize != 0 ? mix(0.5 * total / maxamp + 0.5, 0.5 * more / (maxamp + amp) + 0.5, rmd)
                          : mix(total, more, rmd);
  }
  return normalize != 0 ? 0.5 * total / maxamp + 0.5 : total;
}
vec3 sp_noise_fbm3@D(@T p, @T o3, @T o4, float detail, float roughness, float lacunarity, int normalize) {
  return vec3(sp_fbm@D(p, detail, roughness, lacunarity, normalize), sp_fbm@D(p + o3, detail, roughness, lacunarity, normalize),
              sp_fbm@D(p + o4, detail, roughness, lacunarity, normalize));
}
/* Cycles' multifractals (fractal_noise.h); kind: 1 multifractal, 2 hetero terrain,
   3 hybrid multifractal, 4 ridged multifractal (NOISE_TYPES). */
float sp_noise_fractal@D(@T p, int kind, float detail, float roughness, float lacunarity, float offset, float gain) {
  int octaves = int(detail);
  float rmd = detail - floor(detail);
  if (kind == 1) {
    float value = 1.0, pwr = 1.0;
    for (int i = 0; i <= octaves; i++) { value *= pwr * sp_perlin@D(p) + 1.0; pwr *= roughness; p *= lacunarity; }
    if (rmd != 0.0) { value *= rmd * pwr * sp_perlin@D(p) + 1.0; }
    return value;
  }
  if (kind == 2) {
    float pwr = roughness;
    float value = offset + sp_perlin@D(p);
    p *= lacunarity;
    for (int i = 1; i <= octaves; i++) {
      value += (sp_perlin@D(p) + offset) * pwr * value;
      pwr *= roughness;
      p *= lacunarity;
    }
    if (rmd != 0.0) { value += rmd * ((sp_perlin@D(p) + offset) * pwr * value); }
    return value;
  }
  if (kind == 3) {
    float pwr = 1.0, value = 0.0, weight = 1.0;
    for (int i = 0; (weight > 0.001) && (i <= octaves); i++) {
      weight = min(weight, 1.0);
      float signal = (sp_perlin@D(p) + offset) * pwr;
      pwr *= roughness;
      value += weight * signal;
      weight *= gain * signal;
      p *= lacunarity;
    }
    if (rmd != 0.0 && weight > 0.001) { value += rmd * min(weight, 1.0) * ((sp_perlin@D(p) + offset) * pwr); }
    return value;
  }
  float pwr = roughness;
  float signal = offset - abs(sp_perlin@D(p));
  signal *= signal;
  float value = signal;
  for (int i = 1; i <= octaves; i++) {
    p *= lacunarity;
    float weight = clamp(signal * gain, 0.0, 1.0);
    signal = offset - abs(sp_perlin@D(p));
    signal *= signal * weight;
    value += signal * pwr;
    pwr *= roughness;
  }
  return value;
}
vec3 sp_noise_fractal3@D(@T p, @T o3, @T o4, int kind, float detail, float roughness, float lacunarity,
                       float offset, float gain) {
  return vec3(sp_noise_fractal@D(p, kind, detail, roughness, lacunarity, offset, gain),
              sp_noise_fractal@D(p + o3, kind, detail, roughness, lacunarity, offset, gain),
              sp_noise_fractal@D(p + o4, kind, detail, roughness, lacunarity, offset, gain));
}
"""


def fractal_glsl(dims: int) -> str:
    """``_FRACTAL_GLSL`` for points of ``dims`` dimensions (1 to 4)."""
    kind = {1: "float", 2: "vec2", 3: "vec3", 4: "vec4"}[dims]
    return _FRACTAL_GLSL.replace("@D", "" if dims == 3 else str(dims)).replace("@T", kind)


GLSL_LIBRARY = """
float sp_div(float a, float b) { return b != 0.0 ? a / b : 0.0; }
vec3 sp_div3(vec3 a, vec3 b) { return vec3(sp_div(a.x, b.x), sp_div(a.y, b.y), sp_div(a.z, b.z)); }
float sp_fmod(float a, float b) { return b != 0.0 ? a - b * trunc(a / b) : 0.0; }
vec3 sp_fmod3(vec3 a, vec3 b) { return vec3(sp_fmod(a.x, b.x), sp_fmod(a.y, b.y), sp_fmod(a.z, b.z)); }
float sp_wrap(float a, float hi, float lo) { float r = hi - lo; return r != 0.0 ? a - r * floor((a - lo) / r) : lo; }
vec3 sp_wrap3(vec3 a, vec3 hi, vec3 lo) { return vec3(sp_wrap(a.x, hi.x, lo.x), sp_wrap(a.y, hi.y, lo.y), sp_wrap(a.z, hi.z, lo.z)); }
float sp_pingpong(float a, float b) {
  if (b == 0.0) { return 0.0; }
  float f = (a - b) / (b * 2.0);
  return abs((f - floor(f)) * b * 2.0 - b);
}
float sp_pow(float a, float b) { return (a < 0.0 && b != floor(b)) ? 0.0 : pow(abs(a), b) * ((a < 0.0 && mod(b, 2.0) == 1.0) ? -1.0 : 1.0); }
vec3 sp_pow3(vec3 a, vec3 b) { return vec3(sp_pow(a.x, b.x), sp_pow(a.y, b.y), sp_pow(a.z, b.z)); }
float sp_log(float a, float b) { return (a > 0.0 && b > 0.0 && b != 1.0) ? log(a) / log(b) : 0.0; }
vec3 sp_normalize(vec3 v) { float n = length(v); return n > 0.0 ? v / n : vec3(0.0); }
mat3 sp_object_linear() { return mat3(sp.world_from_source) * mat3(sp.object_linear); }  /* as this draw carries it */
vec3 sp_obj_dir(vec3 n) { mat3 l = sp_object_linear(); return l * sp_normalize(transpose(l) * n); }  /* L · normalize(Lᵀ n) */
vec3 sp_obj_vec(vec3 v) { return sp_object_linear() * v; }  /* L · v */
/* _vector_transform: type 0 point, 1 vector, 2 normal; spaces 0 world, 1 object, 2 camera. */
vec3 sp_to_object(vec3 v, int type, mat3 l, vec3 t) {
  if (type == 2) { return sp_normalize(transpose(l) * v); }
  mat3 inv = abs(determinant(l)) > 1e-30 ? inverse(l) : mat3(1.0);
  return inv * (type == 0 ? v - t : v);
}
vec3 sp_to_camera(vec3 v, int type, mat3 c, vec3 ct) {
  vec3 y = c * v + (type == 0 ? ct : vec3(0.0));
  return type == 2 ? sp_normalize(y) : y;
}
vec3 sp_vtransform(vec3 v, int type, int from, int to) {
  mat3 flip = mat3(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, -1.0);
  mat3 c = flip * mat3(sp.camera_view);
  vec3 ct = flip * sp.camera_view[3].xyz;
  mat3 l = mat3(sp.real_from_world) * sp_object_linear();
  vec3 t = sp.object_info.xyz;
  if (from == 0) {
    if (to == 2) { v = sp_to_camera(v, type, c, ct); }
    else if (to == 1) { v = sp_to_object(v, type, l, t); }
  } else if (from == 2) {
    if (to != 2) {
      vec3 y = transpose(c) * (type == 0 ? v - ct : v);
      v = type == 2 ? sp_normalize(y) : y;
    }
    if (to == 1) { v = sp_to_object(v, type, l, t); }
  } else {
    if (to != 1) {
      if (type == 2) {
        v = sp_normalize((abs(determinant(l)) > 1e-30 ? transpose(inverse(l)) : mat3(1.0)) * v);
      } else {
        v = l * v + (type == 0 ? t : vec3(0.0));
      }
    }
    if (to == 2) { v = sp_to_camera(v, type, c, ct); }
  }
  return v;
}
vec3 sp_real_point(vec3 p) { return (sp.real_from_world * vec4(p, 1.0)).xyz; }  /* _real_point */
vec3 sp_window(vec4 c) { float w = c.w != 0.0 ? c.w : 1e-30; return vec3(c.xy / w * 0.5 + 0.5, 0.0); }
vec3 sp_vdisp_tangent(vec3 d, vec4 t, vec3 n) {  /* _vector_displacement_tangent */
  mat3 l = sp_object_linear();
  vec3 no = sp_normalize(transpose(l) * n);
  vec3 b = sp_normalize(cross(no, t.xyz)) * t.w;
  return l * (t.xyz * d.x + no * d.y + b * d.z);
}
vec3 sp_project(vec3 a, vec3 b) { float bb = dot(b, b); return bb > 0.0 ? b * (dot(a, b) / bb) : vec3(0.0); }
vec3 sp_reflect(vec3 a, vec3 b) { vec3 n = sp_normalize(b); return a - 2.0 * dot(n, a) * n; }
vec3 sp_refract(vec3 a, vec3 b, float eta) {
  vec3 n = sp_normalize(b);
  float d = dot(n, a), k = 1.0 - eta * eta * (1.0 - d * d);
  return k < 0.0 ? vec3(0.0) : eta * a - (eta * d + sqrt(k)) * n;
}
float sp_smoothmin(float a, float b, float k) {
  if (k == 0.0) { return min(a, b); }
  float h = max(k - abs(a - b), 0.0) / k;
  return min(a, b) - h * h * h * k * (1.0 / 6.0);
}
float sp_lum(vec3 c) { return dot(c, vec3(LUM_R, LUM_G, LUM_B)); }
vec3 sp_mix_div(vec3 t, vec3 a, vec3 b) {
  vec3 o;
  for (int i = 0; i < 3; i++) { o[i] = b[i] != 0.0 ? (1.0 - t[i]) * a[i] + t[i] * a[i] / b[i] : a[i]; }
  return o;
}
vec3 sp_overlay(vec3 t, vec3 a, vec3 b) {
  vec3 o;
  for (int i = 0; i < 3; i++) {
    o[i] = a[i] < 0.5 ? a[i] * (1.0 - t[i] + 2.0 * t[i] * b[i]) : 1.0 - (1.0 - t[i] + 2.0 * t[i] * (1.0 - b[i])) * (1.0 - a[i]);
  }
  return o;
}
vec3 sp_dodge(vec3 t, vec3 a, vec3 b) {
  vec3 o;
  for (int i = 0; i < 3; i++) {
    float tmp = 1.0 - t[i] * b[i];
    o[i] = a[i] != 0.0 ? (tmp <= 0.0 ? 1.0 : min(a[i] / tmp, 1.0)) : a[i];
  }
  return o;
}
vec3 sp_burn(vec3 t, vec3 a, vec3 b) {
  vec3 o;
  for (int i = 0; i < 3; i++) {
    float tmp = 1.0 - t[i] + t[i] * b[i];
    o[i] = tmp <= 0.0 ? 0.0 : clamp(1.0 - (1.0 - a[i]) / tmp, 0.0, 1.0);
  }
  return o;
}
vec3 sp_soft_light(vec3 t, vec3 a, vec3 b) {
  vec3 scr = 1.0 - (1.0 - b) * (1.0 - a);
  return (1.0 - t) * a + t * ((1.0 - a) * b * a + a * scr);
}
vec3 sp_rgb_to_hsl(vec3 c) {  /* _rgb_to_hsl */
  float cmax = max(c.x, max(c.y, c.z)), cmin = min(c.x, min(c.y, c.z));
  float l = min(1.0, (cmax + cmin) / 2.0);
  if (cmax == cmin) { return vec3(0.0, 0.0, l); }
  float d = cmax - cmin;
  float s = l > 0.5 ? d / (2.0 - cmax - cmin) : d / (cmax + cmin);
  float h = cmax == c.x ? (c.y - c.z) / d + (c.y < c.z ? 6.0 : 0.0) : (cmax == c.y ? (c.z - c.x) / d + 2.0
                                                                                      : (c.x - c.y) / d + 4.0);
  return vec3(h / 6.0, s, l);
}
vec3 sp_hsl_to_rgb(vec3 c) {  /* _hsl_to_rgb */
  vec3 n = clamp(vec3(abs(c.x * 6.0 - 3.0) - 1.0, 2.0 - abs(c.x * 6.0 - 2.0), 2.0 - abs(c.x * 6.0 - 4.0)), 0.0, 1.0);
  float chroma = (1.0 - abs(2.0 * c.z - 1.0)) * c.y;
  return (n - 0.5) * chroma + c.z;
}
vec3 sp_rgb_to_hsv(vec3 c) {
  float cmax = max(c.r, max(c.g, c.b));
  float cmin = min(c.r, min(c.g, c.b));
  float d = cmax - cmin;
  float s = cmax != 0.0 ? d / cmax : 0.0;
  float h = 0.0;
  if (s != 0.0) {
    vec3 cc = (vec3(cmax) - c) / d;
    if (c.r == cmax) { h = cc.b - cc.g; }
    else if (c.g == cmax) { h = 2.0 + cc.r - cc.b; }
    else { h = 4.0 + cc.g - cc.r; }
    h /= 6.0;
    if (h < 0.0) { h += 1.0; }
  }
  return vec3(h, s, cmax);
}
vec3 sp_hsv_to_rgb(vec3 c) {
  float h = c.x, s = c.y, v = c.z;
  if (s == 0.0) { return vec3(v); }
  if (h == 1.0) { h = 0.0; }
  h *= 6.0;
  float i = floor(h);
  float f = h - i;
  float p = v * (1.0 - s), q = v * (1.0 - s * f), t = v * (1.0 - s * (1.0 - f));
  if (i == 0.0) { return vec3(v, t, p); }
  if (i == 1.0) { return vec3(q, v, p); }
  if (i == 2.0) { return vec3(p, v, t); }
  if (i == 3.0) { return vec3(p, q, v); }
  if (i == 4.0) { return vec3(t, p, v); }
  return vec3(v, p, q);
}
vec3 sp_hsv(float h, float s, float v, float fac, vec3 color) {
  vec3 hsv = sp_rgb_to_hsv(color);
  hsv.x = fract(hsv.x + h + 0.5);
  hsv.y = clamp(hsv.y * s, 0.0, 1.0);
  hsv.z *= v;
  return max(fac * sp_hsv_to_rgb(hsv) + (1.0 - fac) * color, vec3(0.0));
}
vec4 sp_checker(vec3 p, vec3 c1, vec3 c2, float scale) {
  vec3 q = (p * scale + 0.000001) * 0.999999;
  ivec3 i = ivec3(abs(floor(q))) % 2;
  bool check = (i.x == i.y) == (i.z == 1);
  return check ? vec4(c1, 1.0) : vec4(c2, 0.0);
}
float sp_brick_noise(uint n) {
  n = (n + 1013u) & 0x7fffffffu;
  n = (n >> 13u) ^ n;
  uint nn = (n * (n * n * 60493u + 19990303u) + 1376312589u) & 0x7fffffffu;
  return 0.5 * (float(nn) / 1073741824.0);
}
vec4 sp_brick(vec3 p, vec3 c1, vec3 c2, vec3 mortar, float scale, float mortar_size, float mortar_smooth,
              float bias, float w, float h, float offset_amount, int offset_freq, float squash, int squash_freq) {
  vec3 q = p * scale;
  int row = int(floor(q.y / h));
  float offset = 0.0;
  if (offset_freq != 0 && squash_freq != 0) {
    w *= (abs(row) % squash_freq != 0) ? 1.0 : squash;
    offset = (abs(row) % offset_freq != 0) ? 0.0 : w * offset_amount;
  }
  int brick = int(floor((q.x + offset) / w));
  float x = q.x + offset - w * float(brick);
  float y = q.y - h * float(row);
  float tint = clamp(sp_brick_noise(uint((row << 16) + (brick & 0xFFFF))) + bias, 0.0, 1.0);
  float d = min(min(x, y), min(w - x, h - y));
  float f;
  if (d >= mortar_size) { f = 0.0; }
  else if (mortar_smooth == 0.0) { f = 1.0; }
  else {
    float rel = 1.0 - d / mortar_size;
    float t = clamp(rel / mortar_smooth, 0.0, 1.0);
    f = rel < mortar_smooth ? t * t * (3.0 - 2.0 * t) : 1.0;
  }
  vec3 bc = f != 1.0 ? (1.0 - tint) * c1 + tint * c2 : c1;
  return vec4(mix(bc, mortar, f), f);
}
float sp_gradient(vec3 p, int kind) {
  float f;
  if (kind == 0) { f = p.x; }
  else if (kind == 1) { float r = max(p.x, 0.0); f = r * r; }
  else if (kind == 2) { float r = clamp(p.x, 0.0, 1.0); f = 3.0 * r * r - 2.0 * r * r * r; }
  else if (kind == 3) { f = (p.x + p.y) * 0.5; }
  else if (kind == 4) { f = atan(p.y, p.x) / (2.0 * M_PI_SP) + 0.5; }
  else { float r = max(0.999999 - length(p), 0.0); f = kind == 5 ? r * r : r; }
  return clamp(f, 0.0, 1.0);
}
float sp_fbm(vec3 p, float detail, float roughness, float lacunarity, int normalize);
float sp_wave(vec3 p, float scale, float phase, int kind, int direction, int profile, float distortion,
              float detail, float dscale, float droughness) {
  vec3 q = (p * scale + 0.000001) * 0.999999;
  float n;
  if (kind == 0) { n = direction < 3 ? q[direction] * 20.0 : (q.x + q.y + q.z) * 10.0; }
  else {
    vec3 r = q;
    if (direction < 3) { r[direction] = 0.0; }
    n = length(r) * 20.0;
  }
  n += phase;
  if (distortion != 0.0) { n += distortion * (sp_fbm(q * dscale, detail, droughness, 2.0, 1) * 2.0 - 1.0); }
  if (profile == 0) { return 0.5 + 0.5 * sin(n - M_PI_SP / 2.0); }
  n /= 2.0 * M_PI_SP;
  if (profile == 1) { return n - floor(n); }
  return abs(n - floor(n + 0.5)) * 2.0;
}
uint sp_rot(uint x, uint k) { return (x << k) | (x >> (32u - k)); }
uint sp_final(uint a, uint b, uint c) {
  c ^= b; c -= sp_rot(b, 14u); a ^= c; a -= sp_rot(c, 11u); b ^= a; b -= sp_rot(a, 25u);
  c ^= b; c -= sp_rot(b, 16u); a ^= c; a -= sp_rot(c, 4u); b ^= a; b -= sp_rot(a, 14u);
  c ^= b; c -= sp_rot(b, 24u);
  return c;
}
uint sp_hash_uint3(uint x, uint y, uint z) {
  uint a = 0xdeadbeefu + 25u;
  return sp_final(x + a, y + a, z + a);
}
float sp_hash3(vec3 k) {
  return float(sp_hash_uint3(floatBitsToUint(k.x), floatBitsToUint(k.y), floatBitsToUint(k.z))) / 4294967295.0;
}
uint sp_hash_uint4(uint x, uint y, uint z, uint w) {
  uint a = 0xdeadbeefu + 29u, b = a, c = a;
  a += x; b += y; c += z;
  a -= c; a ^= sp_rot(c, 4u); c += b;
  b -= a; b ^= sp_rot(a, 6u); a += c;
  c -= b; c ^= sp_rot(b, 8u); b += a;
  a -= c; a ^= sp_rot(c, 16u); c += b;
  b -= a; b ^= sp_rot(a, 19u); a += c;
  c -= b; c ^= sp_rot(b, 4u); b += a;
  a += w;
  return sp_final(a, b, c);
}
float sp_hash4(vec3 k, float w) {
  return float(sp_hash_uint4(floatBitsToUint(k.x), floatBitsToUint(k.y), floatBitsToUint(k.z), floatBitsToUint(w)))
      / 4294967295.0;
}
uint sp_hash_uint1(uint x) {
  uint a = 0xdeadbeefu + 17u;
  return sp_final(x + a, a, a);
}
float sp_hash1(float k) { return float(sp_hash_uint1(floatBitsToUint(k))) / 4294967295.0; }
uint sp_hash_uint2(uint x, uint y) {
  uint a = 0xdeadbeefu + 21u;
  return sp_final(x + a, y + a, a);
}
float sp_hash2(vec2 k) { return float(sp_hash_uint2(floatBitsToUint(k.x), floatBitsToUint(k.y))) / 4294967295.0; }
/* Cycles' White Noise texture: the colour (its red the value) of W (1D), the vector's
   x, y (2D), the vector (3D) or (vector, W) (4D): hash_float*_to_float3. */
vec3 sp_white_noise(vec3 v, float w, int dims) {
  if (dims == 1) { return vec3(sp_hash1(w), sp_hash2(vec2(w, 1.0)), sp_hash2(vec2(w, 2.0))); }
  if (dims == 2) { return vec3(sp_hash2(v.xy), sp_hash3(vec3(v.xy, 1.0)), sp_hash3(vec3(v.xy, 2.0))); }
  if (dims == 3) { return vec3(sp_hash3(v), sp_hash4(v, 1.0), sp_hash4(v, 2.0)); }
  vec4 k = vec4(v, w);
  return vec3(sp_hash4(k.xyz, k.w), sp_hash4(k.zxw, k.y), sp_hash4(k.wzy, k.x));
}
#ifdef SP_LOOKUP3_CELLS
vec3 sp_hash33(vec3 k) { return vec3(sp_hash3(k), sp_hash4(k, 1.0), sp_hash4(k, 2.0)); }
#else
uint sp_pcg_shift(uint v) { return v ^ uint(int(v) >> 16); }
vec3 sp_hash33(vec3 k) {
  uvec3 v = uvec3(ivec3(k)) * 1664525u + 1013904223u;
  v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
  v = uvec3(sp_pcg_shift(v.x), sp_pcg_shift(v.y), sp_pcg_shift(v.z));
  v.x += v.y * v.z; v.y += v.z * v.x; v.z += v.x * v.y;
  return vec3(v & 0x7fffffffu) * (1.0 / 2147483647.0);
}
#endif
float sp_voronoi_distance(vec3 d, int metric, float e) {
  if (metric == 3) {
    vec3 a = abs(d);
    return pow(pow(a.x, e) + pow(a.y, e) + pow(a.z, e), 1.0 / e);
  }
  return metric == 1 ? abs(d.x) + abs(d.y) + abs(d.z) : metric == 2 ? max(abs(d.x), max(abs(d.y), abs(d.z))) : length(d);
}
float sp_smoothstep01(float x) { float t = clamp(x, 0.0, 1.0); return x < 0.0 ? 0.0 : x >= 1.0 ? 1.0 : (3.0 - 2.0 * t) * (t * t); }
/* _voronoi: feature 0 F1, 1 F2, 2 Distance to Edge, 3 Smooth F1, 4 N-Sphere Radius. */
vec4 sp_voronoi(vec3 p, float scale, float randomness, int metric, int position, int feature, int unit, float e,
                float smoothness) {
  vec3 coord = p * scale;
  vec3 cell = floor(coord);
  vec3 local = coord - cell;
  float r = clamp(randomness, 0.0, 1.0), bound = 0.5 + 0.5 * r;
  if (feature == 3 && clamp(smoothness / 2.0, 0.0, 0.5) == 0.0) { feature = 0; }  /* Smoothness 0: F1 */
  if (feature == 4) {
    float best = 8.0;
    vec3 closest = vec3(0.0), closest_offset = vec3(0.0);
    for (int k = -1; k <= 1; k++) for (int j = -1; j <= 1; j++) for (int i = -1; i <= 1; i++) {
      vec3 offset = vec3(float(i), float(j), float(k));
      vec3 point = offset + sp_hash33(cell + offset) * r;
      float d = length(point - local);
      if (d < best) { best = d; closest = point; closest_offset = offset; }
    }
    best = 8.0;
    vec3 neighbour = vec3(0.0);
    for (int k = -1; k <= 1; k++) for (int j = -1; j <= 1; j++) for (int i = -1; i <= 1; i++) {
      if (i == 0 && j == 0 && k == 0) { continue; }
      vec3 moved = vec3(float(i), float(j), float(k)) + closest_offset;
      vec3 point = moved + sp_hash33(cell + moved) * r;
      float d = length(closest - point);
      if (d < best) { best = d; neighbour = point; }
    }
    return vec4(0.0, 0.0, 0.0, length(neighbour - closest) / 2.0);
  }
  if (feature == 3) {
    float sk = clamp(smoothness / 2.0, 0.0, 0.5), distance = 8.0;
    vec3 colour = vec3(0.0), where = vec3(0.0);
    for (int k = -2; k <= 2; k++) for (int j = -2; j <= 2; j++) for (int i = -2; i <= 2; i++) {
      vec3 offset = vec3(float(i), float(j), float(k));
      vec3 hash = sp_hash33(cell + offset);
      vec3 point = offset + hash * r;
      float d = sp_voronoi_distance(point - local, metric, e);
      float h = sp_smoothstep01(0.5 + 0.5 * (distance - d) / sk);
      float correction = sk * h * (1.0 - h);
      distance = distance + (d - distance) * h - correction;
      correction /= 1.0 + 3.0 * sk;
      colour = colour + (hash - colour) * h - correction;
      where = where + (point - where) * h - correction;
    }
    if (position != 0) { return vec4(sp_div3(cell + where, vec3(scale)), 0.0); }
    if (unit != 0) { distance /= sp_voronoi_distance(vec3(bound), metric, e); }
    return vec4(colour, distance);
  }
  if (feature == 2) {
    vec3 closest = vec3(0.0);
    float best = 3.4e38;
    for (int k = -1; k <= 1; k++) for (int j = -1; j <= 1; j++) for (int i = -1; i <= 1; i++) {
      vec3 offset = vec3(float(i), float(j), float(k));
      vec3 v = offset + sp_hash33(cell + offset) * r - local;
      float d = dot(v, v);
      if (d < best) { best = d; closest = v; }
    }
    float edge = 8.0;
    for (int k = -1; k <= 1; k++) for (int j = -1; j <= 1; j++) for (int i = -1; i <= 1; i++) {
      vec3 offset = vec3(float(i), float(j), float(k));
      vec3 v = offset + sp_hash33(cell + offset) * r - local;
      vec3 perpendicular = v - closest;
      if (dot(perpendicular, perpendicular) > 0.0001) {
        edge = min(edge, dot((closest + v) / 2.0, normalize(perpendicular)));
      }
    }
    return vec4(0.0, 0.0, 0.0, unit != 0 ? edge / bound : edge);
  }
  float d1 = 3.4e38, d2 = 3.4e38;
  vec3 o1 = vec3(0.0), o2 = vec3(0.0), p1 = vec3(0.0), p2 = vec3(0.0);
  for (int k = -1; k <= 1; k++) {
    for (int j = -1; j <= 1; j++) {
      for (int i = -1; i <= 1; i++) {
        vec3 offset = vec3(float(i), float(j), float(k));
        vec3 point = offset + sp_hash33(cell + offset) * r;
        float dist = sp_voronoi_distance(point - local, metric, e);
        if (dist < d1) { d2 = d1; o2 = o1; p2 = p1; d1 = dist; o1 = offset; p1 = point; }
        else if (dist < d2) { d2 = dist; o2 = offset; p2 = point; }
      }
    }
  }
  vec3 target_offset = feature == 1 ? o2 : o1, target_point = feature == 1 ? p2 : p1;
  float best = feature == 1 ? d2 : d1;
  if (position != 0) { return vec4(sp_div3(target_point + cell, vec3(scale)), 0.0); }
  if (unit != 0) { best /= sp_voronoi_distance(vec3(bound), metric, e) * (feature == 1 ? 2.0 : 1.0); }
  return vec4(sp_hash33(cell + target_offset), best);
}
/* _fractal_voronoi: octaves of sp_voronoi on the point scaled once. */
vec4 sp_voronoi_fractal(vec3 p, float scale, float randomness, int metric, int position, int feature, int unit,
                        float e, float smoothness, float detail, float roughness, float lacunarity) {
  detail = clamp(detail, 0.0, 15.0);
  roughness = clamp(roughness, 0.0, 1.0);
  if (detail == 0.0 || roughness == 0.0 || lacunarity == 0.0) {
    return sp_voronoi(p, scale, randomness, metric, position, feature, unit, e, smoothness);
  }
  vec3 scaled = p * scale;
  float bound = 0.5 + 0.5 * clamp(randomness, 0.0, 1.0), amplitude = 1.0, octave_scale = 1.0;
  float remainder = detail - floor(detail);
  bool edge = feature == 2;
  float max_amplitude = edge ? bound : 0.0;
  vec4 total = edge ? vec4(0.0, 0.0, 0.0, 8.0) : vec4(0.0);
  for (int i = 0; i <= int(ceil(detail)); i++) {
    vec4 octave = sp_voronoi(scaled, octave_scale, randomness, metric, position, feature, 0, e, smoothness);
    bool last = float(i) > detail;
    float t = last ? remainder : 1.0;
    if (edge) {
      float d = octave.w / octave_scale;
      float lerp_distance = total.w + (min(total.w, d) - total.w) * amplitude;
      float target = max_amplitude + (bound / octave_scale - max_amplitude) * amplitude;
      total.w = last ? total.w + (min(total.w, lerp_distance) - total.w) * t : lerp_distance;
      max_amplitude = max_amplitude + (target - max_amplitude) * t;
    }
    else if (position != 0) {
      vec4 moved = total + (octave - total) * amplitude;
      total = total + (moved - total) * t;
    }
    else {
      total = total + octave * amplitude * t;
      max_amplitude = max_amplitude + amplitude * t;
    }
    octave_scale *= lacunarity;
    amplitude *= roughness;
  }
  if (edge) { return vec4(0.0, 0.0, 0.0, unit != 0 ? total.w / max_amplitude : total.w); }
  if (position != 0) { return vec4(sp_div3(total.xyz, vec3(scale)), 0.0); }
  if (unit != 0) {
    total.w /= max_amplitude * sp_voronoi_distance(vec3(bound), metric, e) * (feature == 1 ? 2.0 : 1.0);
    total.xyz /= max_amplitude;
  }
  return total;
}
vec3 sp_normal_map(vec3 colour, float strength, vec4 tangent, vec3 n, int tangent_space) {
  vec3 c = 2.0 * colour - 1.0;
  n = sp_normalize(n);
  vec3 mapped = tangent_space != 0
      ? sp_normalize(c.x * tangent.xyz + c.y * (tangent.w * cross(n, tangent.xyz)) + c.z * n)
      : sp_normalize(c);
  return sp_normalize(n + (mapped - n) * max(strength, 0.0));
}
float sp_grad(uint h, vec3 f) {
  uint k = h & 15u;
  float u = k < 8u ? f.x : f.y;
  float vt = (k == 12u || k == 14u) ? f.x : f.z;
  float v = k < 4u ? f.y : vt;
  return ((k & 1u) != 0u ? -u : u) + ((k & 2u) != 0u ? -v : v);
}
float sp_perlin(vec3 p) {
  p = mod(p, 100000.0) * step(0.0, p) - mod(-p, 100000.0) * step(0.0, -p)
      + 0.5 * vec3(greaterThanEqual(abs(p), vec3(1000000.0)));
  vec3 cell = floor(p);
  vec3 f = p - cell;
  uvec3 c = uvec3(ivec3(cell));
  vec3 w = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
  float x00 = mix(sp_grad(sp_hash_uint3(c.x, c.y, c.z), f), sp_grad(sp_hash_uint3(c.x + 1u, c.y, c.z), f - vec3(1, 0, 0)), w.x);
  float x10 = mix(sp_grad(sp_hash_uint3(c.x, c.y + 1u, c.z), f - vec3(0, 1, 0)),
                  sp_grad(sp_hash_uint3(c.x + 1u, c.y + 1u, c.z), f - vec3(1, 1, 0)), w.x);
  float x01 = mix(sp_grad(sp_hash_uint3(c.x, c.y, c.z + 1u), f - vec3(0, 0, 1)),
                  sp_grad(sp_hash_uint3(c.x + 1u, c.y, c.z + 1u), f - vec3(1, 0, 1)), w.x);
  float x11 = mix(sp_grad(sp_hash_uint3(c.x, c.y + 1u, c.z + 1u), f - vec3(0, 1, 1)),
                  sp_grad(sp_hash_uint3(c.x + 1u, c.y + 1u, c.z + 1u), f - vec3(1, 1, 1)), w.x);
  return 0.982 * mix(mix(x00, x10, w.y), mix(x01, x11, w.y), w.z);
}
vec3 sp_noise_distort(vec3 p, vec3 o0, vec3 o1, vec3 o2, float distortion) {
  return p + vec3(sp_perlin(p + o0), sp_perlin(p + o1), sp_perlin(p + o2)) * distortion;
}
@@FRACTAL3@@vec3 sp_equirect(vec3 d) {
  d = sp_normalize(d);
  return vec3(-atan(d.y, d.x) / (2.0 * M_PI_SP) + 0.5, atan(d.z, length(d.xy)) / M_PI_SP + 0.5, 0.0);
}
vec3 sp_magic(vec3 p, float d, int n) {
  float x = sin((p.x + p.y + p.z) * 5.0);
  float y = cos((-p.x + p.y - p.z) * 5.0);
  float z = -cos((-p.x - p.y + p.z) * 5.0);
  if (n > 0) {
    x *= d; y *= d; z *= d;
    y = -cos(x - y + z) * d;
    if (n > 1) { x = cos(x - y - z) * d;
    if (n > 2) { z = sin(-x - y - z) * d;
    if (n > 3) { x = -cos(-x + y - z) * d;
    if (n > 4) { y = -sin(-x + y + z) * d;
    if (n > 5) { y = -cos(-x + y + z) * d;
    if (n > 6) { x = cos(x + y + z) * d;
    if (n > 7) { z = sin(x + y - z) * d;
    if (n > 8) { x = -cos(-x - y + z) * d;
    if (n > 9) { y = -sin(x - y + z) * d; } } } } } } } } }
  }
  vec3 m = vec3(x, y, z);
  if (d != 0.0) { m /= 2.0 * d; }
  return 0.5 - m;
}
float sp_fresnel_dielectric(float c, float eta) {
  float g = eta * eta - 1.0 + c * c;
  if (g <= 0.0) { return 1.0; }
  g = sqrt(g);
  float a = (g - c) / (g + c);
  float b = (c * (g + c) - 1.0) / (c * (g - c) + 1.0);
  return 0.5 * a * a * (1.0 + b * b);
}
float sp_facing(float blend, vec3 n, vec3 v) {  /* Cycles' Layer Weight Facing */
  float f = abs(dot(n, v));
  if (blend != 0.5) {
    float bc = clamp(blend, 0.0, 1.0 - 1e-5);
    f = pow(f, bc < 0.5 ? 2.0 * bc : 0.5 / (1.0 - bc));
  }
  return 1.0 - f;
}
vec3 sp_gamma(vec3 c, float g) {
  if (g == 0.0) { return vec3(1.0); }
  return vec3(c.x > 0.0 ? pow(c.x, g) : c.x, c.y > 0.0 ? pow(c.y, g) : c.y, c.z > 0.0 ? pow(c.z, g) : c.z);
}
/* _map_range: kind 0 linear, 1 stepped, 2 smoothstep, 3 smootherstep. */
float sp_map_range(float v, float f0, float f1, float t0, float t1, float st, float clamp_on, int kind) {
  if (f1 == f0) { return (clamp_on > 0.5 && kind < 2) ? clamp(0.0, min(t0, t1), max(t0, t1)) : 0.0; }
  float t = (v - f0) / (f1 - f0);
  if (kind == 1) { t = st > 0.0 ? floor(t * (st + 1.0)) / st : 0.0; }
  else if (kind == 2) { float x = clamp(t, 0.0, 1.0); t = (3.0 - 2.0 * x) * (x * x); }
  else if (kind == 3) { float x = clamp(t, 0.0, 1.0); t = x * x * x * (x * (x * 6.0 - 15.0) + 10.0); }
  float r = t0 + t * (t1 - t0);
  return (clamp_on > 0.5 && kind < 2) ? clamp(r, min(t0, t1), max(t0, t1)) : r;
}
vec3 sp_map_range3(vec3 v, vec3 f0, vec3 f1, vec3 t0, vec3 t1, vec3 st, float clamp_on, int kind) {
  vec3 t = sp_div3(v - f0, f1 - f0);
  if (kind == 1) {
    t = vec3(st.x > 0.0 ? floor(t.x * (st.x + 1.0)) / st.x : 0.0, st.y > 0.0 ? floor(t.y * (st.y + 1.0)) / st.y : 0.0,
             st.z > 0.0 ? floor(t.z * (st.z + 1.0)) / st.z : 0.0);
  }
  else if (kind == 2) { vec3 x = clamp(t, 0.0, 1.0); t = (3.0 - 2.0 * x) * (x * x); }
  else if (kind == 3) { vec3 x = clamp(t, 0.0, 1.0); t = x * x * x * (x * (x * 6.0 - 15.0) + 10.0); }
  vec3 r = t0 + t * (t1 - t0);
  return (clamp_on > 0.5 && kind < 2) ? clamp(r, min(t0, t1), max(t0, t1)) : r;
}
vec3 sp_fresnel(vec3 dielectric, vec3 metal, vec3 n, vec3 v, float eta) {
  float c = clamp(dot(sp_normalize(n), sp_normalize(v)), 1e-4, 1.0);
  float m = 1.0 - c, m2 = m * m;
  return dielectric * sp_fresnel_dielectric(c, eta) + metal + (clamp(50.0 * metal, 0.0, 1.0) - metal) * (m2 * m2 * m);
}
mat3 sp_euler(vec3 r) {
  vec3 c = cos(r), s = sin(r);
  return transpose(mat3(c.y * c.z, s.y * s.x * c.z - c.x * s.z, s.y * c.x * c.z + s.x * s.z,
                        c.y * s.z, s.y * s.x * s.z + c.x * c.z, s.y * c.x * s.z - s.x * c.z,
                        -s.y, c.y * s.x, c.y * c.x));
}
vec3 sp_axis_rotate(vec3 p, vec3 axis, float angle) {  /* _axis_rotate */
  float len = length(axis);
  if (len == 0.0) { return p; }
  vec3 u = axis / len;
  float c = cos(angle), s = sin(angle), k = 1.0 - c;
  return vec3((c + k * u.x * u.x) * p.x + (k * u.x * u.y - u.z * s) * p.y + (k * u.x * u.z + u.y * s) * p.z,
              (k * u.x * u.y + u.z * s) * p.x + (c + k * u.y * u.y) * p.y + (k * u.y * u.z - u.x * s) * p.z,
              (k * u.x * u.z - u.y * s) * p.x + (k * u.y * u.z + u.x * s) * p.y + (c + k * u.z * u.z) * p.z);
}
vec3 sp_mapping(vec3 v, vec3 loc, vec3 rot, vec3 scale, int kind) {
  mat3 m = sp_euler(rot);
  if (kind == 0) { return m * (v * scale) + loc; }
  if (kind == 1) { return sp_div3(transpose(m) * (v - loc), scale); }
  if (kind == 2) { return m * (v * scale); }
  return sp_normalize(m * sp_div3(v, scale));
}
""".replace("@@FRACTAL3@@", fractal_glsl(3))

# Cycles' perlin_1d / 2d / 4d (noise.h) with its snoise scale and the precision guard of
# the 3D one (repeat every 100000, shift by 0.5 from 1e6), and the distortion of each.
_PERLIN_GLSL = {
    1: """
float sp_grad1(uint h, float x) {
  uint k = h & 15u;
  float g = float(1u + (k & 7u));
  return ((k & 8u) != 0u ? -g : g) * x;
}
float sp_perlin1(float p) {
  p = sp_wrap1(p);
  float cell = floor(p), f = p - cell;
  uint c = uint(int(cell));
  float u = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
  return 0.25 * mix(sp_grad1(sp_hash_uint1(c), f), sp_grad1(sp_hash_uint1(c + 1u), f - 1.0), u);
}
float sp_noise_distort1(float p, float o0, float distortion) { return p + sp_perlin1(p + o0) * distortion; }
""",
    2: """
float sp_grad2(uint h, vec2 f) {
  uint k = h & 7u;
  float u = k < 4u ? f.x : f.y;
  float v = 2.0 * (k < 4u ? f.y : f.x);
  return ((k & 1u) != 0u ? -u : u) + ((k & 2u) != 0u ? -v : v);
}
float sp_perlin2(vec2 p) {
  p = vec2(sp_wrap1(p.x), sp_wrap1(p.y));
  vec2 cell = floor(p), f = p - cell;
  uvec2 c = uvec2(ivec2(cell));
  vec2 w = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
  float x0 = mix(sp_grad2(sp_hash_uint2(c.x, c.y), f), sp_grad2(sp_hash_uint2(c.x + 1u, c.y), f - vec2(1, 0)), w.x);
  float x1 = mix(sp_grad2(sp_hash_uint2(c.x, c.y + 1u), f - vec2(0, 1)),
                 sp_grad2(sp_hash_uint2(c.x + 1u, c.y + 1u), f - vec2(1, 1)), w.x);
  return 0.6616 * mix(x0, x1, w.y);
}
vec2 sp_noise_distort2(vec2 p, vec2 o0, vec2 o1, float distortion) {
  return p + vec2(sp_perlin2(p + o0), sp_perlin2(p + o1)) * distortion;
}
""",
    4: """
float sp_grad4(uint h, vec4 f) {
  uint k = h & 31u;
  float u = k < 24u ? f.x : f.y;
  float v = k < 16u ? f.y : f.z;
  float s = k < 8u ? f.z : f.w;
  return ((k & 1u) != 0u ? -u : u) + ((k & 2u) != 0u ? -v : v) + ((k & 4u) != 0u ? -s : s);
}
float sp_perlin4_cube(uvec4 c, vec4 f, vec3 w, uint dw, float fw) {
  float x00 = mix(sp_grad4(sp_hash_uint4(c.x, c.y, c.z, c.w + dw), vec4(f.xyz, fw)),
                  sp_grad4(sp_hash_uint4(c.x + 1u, c.y, c.z, c.w + dw), vec4(f.xyz - vec3(1, 0, 0), fw)), w.x);
  float x10 = mix(sp_grad4(sp_hash_uint4(c.x, c.y + 1u, c.z, c.w + dw), vec4(f.xyz - vec3(0, 1, 0), fw)),
                  sp_grad4(sp_hash_uint4(c.x + 1u, c.y + 1u, c.z, c.w + dw), vec4(f.xyz - vec3(1, 1, 0), fw)), w.x);
  float x01 = mix(sp_grad4(sp_hash_uint4(c.x, c.y, c.z + 1u, c.w + dw), vec4(f.xyz - vec3(0, 0, 1), fw)),
                  sp_grad4(sp_hash_uint4(c.x + 1u, c.y, c.z + 1u, c.w + dw), vec4(f.xyz - vec3(1, 0, 1), fw)), w.x);
  float x11 = mix(sp_grad4(sp_hash_uint4(c.x, c.y + 1u, c.z + 1u, c.w + dw), vec4(f.xyz - vec3(0, 1, 1), fw)),
                  sp_grad4(sp_hash_uint4(c.x + 1u, c.y + 1u, c.z + 1u, c.w + dw), vec4(f.xyz - vec3(1, 1, 1), fw)),
                  w.x);
  return mix(mix(x00, x10, w.y), mix(x01, x11, w.y), w.z);
}
float sp_perlin4(vec4 p) {
  p = vec4(sp_wrap1(p.x), sp_wrap1(p.y), sp_wrap1(p.z), sp_wrap1(p.w));
  vec4 cell = floor(p), f = p - cell;
  uvec4 c = uvec4(ivec4(cell));
  vec4 w = f * f * f * (f * (f * 6.0 - 15.0) + 10.0);
  return 0.8344 * mix(sp_perlin4_cube(c, f, w.xyz, 0u, f.w), sp_perlin4_cube(c, f, w.xyz, 1u, f.w - 1.0), w.w);
}
vec4 sp_noise_distort4(vec4 p, vec4 o0, vec4 o1, vec4 o2, vec4 o3, float distortion) {
  return p + vec4(sp_perlin4(p + o0), sp_perlin4(p + o1), sp_perlin4(p + o2), sp_perlin4(p + o3)) * distortion;
}
""",
}


_WRAP_GLSL = """
float sp_wrap1(float p) { return (p >= 0.0 ? mod(p, 100000.0) : -mod(-p, 100000.0)) + (abs(p) >= 1000000.0 ? 0.5 : 0.0); }
"""


def noise_glsl(dims: set[int]) -> str:
    """The GLSL that Noise textures of the ``dims`` dimensions need beyond ``GLSL_LIBRARY``."""
    other = sorted(dims - {3})
    return (_WRAP_GLSL if other else "") + "".join(_PERLIN_GLSL[d] + fractal_glsl(d) for d in other)


_LIBRARY_DEFINES = ("#define LUM_R {:.7f}\n#define LUM_G {:.7f}\n#define LUM_B {:.7f}\n".format(*LUMINANCE)
                    + "#define M_PI_SP 3.14159265358979\n")
_GRADIENTS = ("LINEAR", "QUADRATIC", "EASING", "DIAGONAL", "RADIAL", "QUADRATIC_SPHERE", "SPHERICAL")
_MAPPINGS = ("POINT", "TEXTURE", "VECTOR", "NORMAL")
_TYPES = {1: "float", 3: "vec3", 4: "vec4"}


def _literal(x: float) -> str:
    x = float(np.clip(x, -3.4e38, 3.4e38)) if math.isfinite(x) else 0.0
    text = repr(x)
    return text if ("." in text or "e" in text) else text + ".0"


def _image_function(index: int) -> str:
    """Sampling of graph texture ``index`` (sampler ``gtex<index>``), as ``sample_image``."""
    return f"""
vec4 sp_image{index}(vec2 uv, int closest, int ext) {{  /* closest: 1 Closest, 2 Cubic, 0 Linear */
  ivec2 size = textureSize(gtex{index}, 0);
  if (ext == 2 && (uv.x < 0.0 || uv.x > 1.0 || uv.y < 0.0 || uv.y > 1.0)) {{ return vec4(0.0); }}
  if (closest == 1) {{
    ivec2 i = sp_wrap_index(ivec2(floor(uv * vec2(size))), size, ext);
    return texelFetch(gtex{index}, i, 0);
  }}
  if (closest == 2) {{  /* Cubic: a B-spline over 4 x 4 texels */
    vec2 xy = uv * vec2(size) - 0.5;
    vec2 lo = floor(xy);
    vec2 f = xy - lo, f2 = f * f, f3 = f2 * f;
    vec2 w[4] = vec2[4]((-f3 + 3.0 * f2 - 3.0 * f + 1.0) / 6.0, (3.0 * f3 - 6.0 * f2 + 4.0) / 6.0,
                        (-3.0 * f3 + 3.0 * f2 + 3.0 * f + 1.0) / 6.0, f3 / 6.0);
    vec4 r = vec4(0.0);
    for (int j = 0; j < 4; j++) {{
      for (int i = 0; i < 4; i++) {{
        r += w[i].x * w[j].y * texelFetch(gtex{index}, sp_wrap_index(ivec2(lo) + ivec2(i - 1, j - 1), size, ext), 0);
      }}
    }}
    return r;
  }}
  vec2 xy = uv * vec2(size) - 0.5;
  vec2 lo = floor(xy);
  vec2 f = xy - lo;
  ivec2 i0 = sp_wrap_index(ivec2(lo), size, ext);
  ivec2 i1 = sp_wrap_index(ivec2(lo) + 1, size, ext);
  vec4 a = mix(texelFetch(gtex{index}, i0, 0), texelFetch(gtex{index}, ivec2(i1.x, i0.y), 0), f.x);
  vec4 b = mix(texelFetch(gtex{index}, ivec2(i0.x, i1.y), 0), texelFetch(gtex{index}, i1, 0), f.x);
  return mix(a, b, f.y);
}}
vec4 sp_lut{index}(float x, int interp, int extra) {{
  int n = textureSize(gtex{index}, 0).x;
  if (extra != 0 && x < 0.0) {{
    vec4 t0 = texelFetch(gtex{index}, ivec2(0, 0), 0);
    return t0 + (t0 - texelFetch(gtex{index}, ivec2(1, 0), 0)) * (-x) * float(n - 1);
  }}
  if (extra != 0 && x > 1.0) {{
    vec4 t0 = texelFetch(gtex{index}, ivec2(n - 1, 0), 0);
    return t0 + (t0 - texelFetch(gtex{index}, ivec2(n - 2, 0), 0)) * (x - 1.0) * float(n - 1);
  }}
  float f = clamp(x, 0.0, 1.0) * float(n - 1);
  int i = clamp(int(floor(f)), 0, n - 1);
  float t = f - float(i);
  vec4 r = texelFetch(gtex{index}, ivec2(i, 0), 0);
  if (interp != 0 && t > 0.0) {{ r = mix(r, texelFetch(gtex{index}, ivec2(min(i + 1, n - 1), 0), 0), t); }}
  return r;
}}
"""


_WRAP_INDEX = """
ivec2 sp_imod(ivec2 a, ivec2 b) { return a - b * ivec2(floor(vec2(a) / vec2(b))); }  /* GLSL's % of a negative is undefined */
ivec2 sp_wrap_index(ivec2 i, ivec2 n, int ext) {
  if (ext == 1 || ext == 2) { return clamp(i, ivec2(0), n - 1); }
  if (ext == 3) { ivec2 p = sp_imod(i, 2 * n); return ivec2(p.x < n.x ? p.x : 2 * n.x - 1 - p.x, p.y < n.y ? p.y : 2 * n.y - 1 - p.y); }
  return sp_imod(i, n);
}
"""
_EXTENSIONS = {"REPEAT": 0, "EXTEND": 1, "CLIP": 2, "MIRROR": 3}


def _glsl_expr(op: Op, a: list[str], sizes: list[int]) -> str:
    k, p = op.kind, op.params
    if k == "const":
        values = [_literal(v) for v in p]
        return values[0] if op.size == 1 else f"{_TYPES[op.size]}({', '.join(values)})"
    if k == "attr":
        return f"AT_CENTRE(v_ax{p[0]})"
    if k == "attr_at":
        return f"sp_attr_at(p, {a[0]}, sp_dax{p[0]}, sp_day{p[0]}, {a[1]}, {int(p[1])})"
    if k == "obj_dir":
        return f"sp_obj_dir({a[0]})"
    if k == "obj_vec":
        return f"sp_obj_vec({a[0]})"
    if k == "vdisp_tangent":
        return f"sp_vdisp_tangent({a[0]}, {a[1]}, {a[2]})"
    if k == "bump":
        return f"sp_bump(p, {', '.join(a[:7])}, {1 if p[0] else 0})"
    if k == "normal":
        return "nn"
    if k == "position":
        return "p"
    if k == "obj_attr":
        return f"sp.object_attrs[{int(p[0])}]"
    if k == "obj_info":  # rows object_color (RGBA) and object_info (location, random), object_index
        start = int(p[0])
        row = ("sp.object_color", "sp.object_info", "sp.object_index")[start // 4]
        lanes = "xyzw"[start % 4:start % 4 + op.size]
        return f"{row}.{lanes}"
    if k == "backfacing":
        return "(is_front() ? 0.0 : 1.0)"
    if k == "light_path":
        return f"sp_light_path(p, {('camera', 'mirror', 'depth', 'length').index(p[0])})"
    if k == "real_pos":
        return "sp_real_point(p)"
    if k == "real_dir":
        return f"sp_normalize(mat3(sp.real_from_world) * {a[0]})"
    if k == "virtual_dir":
        return f"sp_normalize(transpose(mat3(sp.real_from_world)) * {a[0]})"
    if k == "virtual_vec":
        return f"(transpose(mat3(sp.real_from_world)) * {a[0]})"
    if k == "reflect_dir":
        return f"(2.0 * dot({a[0]}, {a[1]}) * {a[0]} - {a[1]})"
    if k == "vtransform":
        spaces = ("WORLD", "OBJECT", "CAMERA")
        return (f"sp_vtransform({a[0]}, {('POINT', 'VECTOR', 'NORMAL').index(p[0])}, {spaces.index(p[1])}, "
                f"{spaces.index(p[2])})")
    if k == "obj_normal":
        return f"sp_normalize(transpose(sp_object_linear()) * {a[0]})"
    if k == "texco_camera":
        return "((sp.camera_view * vec4(sp_real_point(p), 1.0)).xyz * vec3(1.0, 1.0, -1.0))"
    if k == "texco_window":
        return "sp_window(sp.camera_clip * vec4(sp_real_point(p), 1.0))"
    if k == "map_range":
        suffix = "3" if op.size == 3 else ""
        return f"sp_map_range{suffix}({', '.join(a)}, {('LINEAR', 'STEPPED', 'SMOOTHSTEP', 'SMOOTHERSTEP').index(p[0])})"
    if k == "gamma":
        return f"sp_gamma({a[0]}, {a[1]})"
    if k == "blackbody":
        return f"sp_blackbody({a[0]})"
    if k == "fresnel_cos":
        return f"sp_fresnel_dielectric(abs(dot({a[2]}, {a[3]})), is_front() ? {a[0]} : {a[1]})"
    if k == "facing":
        return f"sp_facing({a[0]}, {a[1]}, {a[2]})"
    if k == "view":
        return "sp_normalize(sp.eye.xyz - p * sp.eye.w)"
    if k == "sky_dir":
        return "(transpose(mat3(sp.world_from_source)) * -sp_normalize(sp.eye.xyz - p * sp.eye.w))"
    if k == "equirect":
        return f"sp_equirect({a[0]})"
    if k == "fresnel":
        return f"sp_fresnel({a[0]}, {a[1]}, {a[2]}, {a[3]}, {_literal(p[0])})"
    if k == "swz":
        return f"{a[0]}.{''.join('xyzw'[i] for i in p)}"
    if k == "f2v":
        return f"{_TYPES[op.size]}({a[0]})"
    if k == "vec":
        return f"vec3({a[0]}, {a[1]}, {a[2]})"
    if k == "lum":
        return f"sp_lum({a[0]}.xyz)"
    if k == "avg":
        return f"(({a[0]}.x + {a[0]}.y + {a[0]}.z) / 3.0)"
    if k == "arith":
        if p[0] == "/":
            x, y = a
            if sizes[0] != sizes[1]:
                x, y = (f"vec3({x})", y) if sizes[0] == 1 else (x, f"vec3({y})")
            return f"sp_div3({x}, {y})" if op.size == 3 else f"sp_div({x}, {y})"
        return f"({a[0]} {p[0]} {a[1]})"
    if k == "math":
        text = MATH_OPS[p[0]][1].format(a=a[0], b=a[1], c=a[2])
        return f"clamp({text}, 0.0, 1.0)" if p[1] else text
    if k == "vmath":
        return VECTOR_OPS[p[0]][1].format(a=a[0], b=a[1], c=a[2], s=a[3])
    if k == "clamp":
        return f"clamp({a[0]}, {a[1]}, {a[2]})"
    if k == "mix":
        t = a[0]
        if op.size == 3 and sizes[0] == 1:
            t = f"vec3({t})"
        text = MIX_BLENDS[p[0]][1].format(t=t, a=a[1], b=a[2])
        return f"clamp({text}, 0.0, 1.0)" if p[1] else text
    if k == "checker":
        return f"sp_checker({a[0]}.xyz, {a[1]}, {a[2]}, {a[3]})"
    if k == "brick":
        return (f"sp_brick({a[0]}.xyz, {', '.join(a[1:])}, {_literal(p[0])}, {int(p[1])}, {_literal(p[2])}, "
                f"{int(p[3])})")
    if k == "gradient":
        return f"sp_gradient({a[0]}.xyz, {_GRADIENTS.index(p[0])})"
    if k == "wave":
        direction = "XYZ".index(p[1]) if p[1] in _WAVE_AXES else 3
        profile = ("SIN", "SAW", "TRI").index(p[2])
        distortion = ", ".join(_literal(float(v)) for v in (p[3:] or (0.0, 2.0, 1.0, 0.5)))
        return (f"sp_wave({a[0]}.xyz, {a[1]}, {a[2]}, {0 if p[0] == 'BANDS' else 1}, {direction}, {profile}, "
                f"{distortion})")
    if k == "normal_map":
        return f"sp_normal_map({a[0]}, {a[1]}, {a[2]}, {a[3]}, {1 if p[0] == 'TANGENT' else 0})"
    if k == "axis_rotate":
        return f"sp_axis_rotate({a[0]}, {a[1]}, {a[2]})"
    if k == "white_noise":
        return f"sp_white_noise({a[0]}.xyz, {a[1]}, {int(p[0])})"
    if k == "magic":
        return f"sp_magic({a[0]}.xyz * {a[1]}, {a[2]}, {int(p[0])})"
    if k == "noise":
        detail, roughness, lacunarity, normalize, kind, offset, gain, distortion, dims = p
        point = {1: "float", 2: "vec2", 3: "vec3", 4: "vec4"}[dims]
        suffix = "" if dims == 3 else str(dims)

        def offset_of(seed: float) -> str:
            return f"{point}({', '.join(_literal(float(v)) for v in _noise_offset(seed, dims))})"

        q = {1: f"({a[2]} * {a[1]})", 2: f"({a[0]}.xy * {a[1]})", 3: f"({a[0]}.xyz * {a[1]})",
             4: f"(vec4({a[0]}.xyz, {a[2]}) * {a[1]})"}[dims]
        if distortion != 0.0:
            offsets = ", ".join(offset_of(float(seed)) for seed in range(dims))
            q = f"sp_noise_distort{suffix}({q}, {offsets}, {_literal(distortion)})"
        colour = f"{offset_of(float(dims))}, {offset_of(float(dims + 1))}"
        if kind == "FBM":
            return (f"sp_noise_fbm3{suffix}({q}, {colour}, {_literal(detail)}, "
                    f"{_literal(roughness)}, {_literal(lacunarity)}, {1 if normalize else 0})")
        return (f"sp_noise_fractal3{suffix}({q}, {colour}, {NOISE_TYPES.index(kind)}, "
                f"{_literal(detail)}, {_literal(roughness)}, {_literal(lacunarity)}, {_literal(offset)}, "
                f"{_literal(gain)})")
    if k == "voronoi":
        metric = ("EUCLIDEAN", "MANHATTAN", "CHEBYCHEV", "MINKOWSKI").index(p[0])
        feature = ("F1", "F2", "DISTANCE_TO_EDGE", "SMOOTH_F1", "N_SPHERE_RADIUS").index(p[3] if len(p) > 3 else "F1")
        normalize = int(bool(p[4])) if len(p) > 4 else 0
        exponent, smoothness = (a[3], a[4]) if len(a) > 4 else ("1.0", "1.0")
        call = (f"sp_voronoi({a[0]}.xyz, {a[1]}, {a[2]}, {metric}, {1 if p[1] == 'position' else 0}, {feature}, "
                f"{normalize}, {exponent}, {smoothness})")
        if len(p) > 5 and p[5] != 0.0:
            call = (f"sp_voronoi_fractal({a[0]}.xyz, {a[1]}, {a[2]}, {metric}, {1 if p[1] == 'position' else 0}, "
                    f"{feature}, {normalize}, {exponent}, {smoothness}, {_literal(float(p[5]))}, "
                    f"{_literal(float(p[6]))}, {_literal(float(p[7]))})")
        return f"{call}.xyz" if p[1] == "position" else call
    if k == "image":
        mode = {"Closest": 1, "Cubic": 2}.get(p[1], 0)
        return f"sp_image{p[0]}({a[0]}.xy, {mode}, {_EXTENSIONS.get(p[2], 0)})"
    if k == "lut":
        index, interp, extra, lo, span, mode = p[:6]
        x = f"(({a[0]} - {_literal(lo)}) / {_literal(span)})"
        call = "sp_lut{i}({x}, {ip}, {ex})"
        if mode == "ramp":
            return call.format(i=index, x=x, ip=int(interp), ex=int(extra))
        chans = [call.format(i=index, x=f"{x}.{c}", ip=int(interp), ex=int(extra)) + f".{c}" for c in "xyz"]
        return f"vec3({', '.join(chans)})"
    if k == "hsv":
        return f"sp_hsv({', '.join(a)})"
    if k == "rgb2hsv":
        return f"sp_rgb_to_hsv({a[0]})"
    if k == "hsv2rgb":
        return f"sp_hsv_to_rgb({a[0]})"
    if k == "rgb2hsl":
        return f"sp_rgb_to_hsl({a[0]})"
    if k == "hsl2rgb":
        return f"sp_hsl_to_rgb({a[0]})"
    if k == "invert":
        return f"mix({a[1]}, 1.0 - {a[1]}, {a[0]})"
    if k == "bc":
        return f"max((1.0 + {a[2]}) * {a[0]} + {a[1]} - {a[2]} * 0.5, 0.0)"
    if k == "mapping":
        return f"sp_mapping({a[0]}, {a[1]}, {a[2]}, {a[3]}, {_MAPPINGS.index(p[0])})"
    raise ValueError(f"unknown material operation {k!r}")


# A Light Path output (``_light_path``) from the pass's ray rows (``shading.ray_state``):
# what 0 camera, 1 mirror, 2 depth, 3 length.
_LIGHT_PATH_GLSL = """
float sp_light_path(vec3 p, int what) {
  float level = sp.ray_info.x;
  if (what == 0) { return level == 0.0 ? 1.0 : 0.0; }
  if (what == 1) { return level > 0.0 ? 1.0 : 0.0; }
  if (what == 2) { return level; }
  bool point = sp.eye.w != 0.0;
  vec3 e = point ? sp.eye.xyz / sp.eye.w : sp.eye.xyz;
  float dist = length(e - p);
  if (sp.ray_info.z > 0.5) {
    float s_p = dot(sp.ray_plane.xyz, p) + sp.ray_plane.w;
    if (point) {
      float d = s_p - (dot(sp.ray_plane.xyz, e) + sp.ray_plane.w);
      return dist * s_p / (d != 0.0 ? d : -1e-30);
    }
    float c = dot(sp.ray_plane.xyz, sp.eye.xyz);
    return -s_p / (c != 0.0 ? c : 1e-30);
  }
  float depth = dot(sp.ray_axis.xyz, p) + sp.ray_axis.w;
  if (!point) { return depth - sp.ray_info.y; }
  return sp.ray_info.y != 0.0 ? dist * (1.0 - sp.ray_info.y / (depth != 0.0 ? depth : 1e-30)) : dist;
}
"""

# A Bump node's helpers (``Graph.derivatives``): the world position's screen derivatives
# (taken by ``SP_PRE_INPUT`` at the top of the fragment shader, before any discard), the
# geometric normal toward the eye, the pixel footprint (``camera_pixel``: a pixel's size
# at unit distance, or its world size for an orthographic camera), Cycles' orthonormals.
_BUMP_LIBRARY = """
vec3 sp_dpdx, sp_dpdy;
vec3 sp_geometric_normal(vec3 p) {
  vec3 n = sp_normalize(cross(sp_dpdx, sp_dpdy));
  return dot(n, sp.eye.xyz - p * sp.eye.w) < 0.0 ? -n : n;
}
float sp_footprint(vec3 p) {
  return sp.eye.w != 0.0 ? length(p - sp.eye.xyz) * sp.camera_pixel.x : sp.camera_pixel.x;
}
void sp_orthonormals(vec3 n, out vec3 a, out vec3 b) {
  a = (n.x != n.y || n.x != n.z) ? vec3(n.z - n.y, n.x - n.z, n.y - n.x) : vec3(n.z - n.y, n.x + n.z, -n.y - n.x);
  a = normalize(a);
  b = cross(n, a);
}
vec3 sp_bump_step(vec3 p, float fw, int axis) {
  vec3 a, b;
  sp_orthonormals(sp_geometric_normal(p), a, b);
  return (axis == 1 ? a : b) * (fw * sp_footprint(p));
}
/* The attribute at p + step: the step as a sum of the position's screen derivatives,
   then the attribute's derivatives so summed (both are linear over the triangle). */
vec4 sp_attr_at(vec3 p, vec4 value, vec4 ddx, vec4 ddy, float fw, int axis) {
  vec3 d = sp_bump_step(p, fw, axis);
  float xx = dot(sp_dpdx, sp_dpdx), xy = dot(sp_dpdx, sp_dpdy), yy = dot(sp_dpdy, sp_dpdy);
  float det = xx * yy - xy * xy;
  if (det == 0.0) { return value; }
  float rx = dot(sp_dpdx, d), ry = dot(sp_dpdy, d);
  return value + ((yy * rx - xy * ry) / det) * ddx + ((xx * ry - xy * rx) / det) * ddy;
}
vec3 sp_bump(vec3 p, float hc, float hx, float hy, float strength, float dist, vec3 n, float fw, int invert) {
  vec3 e1, e2;
  sp_orthonormals(sp_geometric_normal(p), e1, e2);
  vec3 rx = cross(e2, n), ry = cross(n, e1);
  float det = dot(e1, rx);
  float eps = fw * sp_footprint(p);
  vec3 grad = eps > 0.0 ? ((hx - hc) * rx + (hy - hc) * ry) / eps : vec3(0.0);
  float scale = invert != 0 ? -dist : dist;
  vec3 o = sp_normalize(abs(det) * n - scale * (det < 0.0 ? -1.0 : 1.0) * grad);
  if (o == vec3(0.0)) { return n; }
  float k = max(strength, 0.0);
  return normalize(k * o + (1.0 - k) * n);
}
"""


def pre_input(graph: Graph) -> str:
    """``SP_PRE_INPUT``: the screen derivatives a graph with a Bump node reads, taken at
    the top of the fragment shader (derivatives after a discard are undefined)."""
    if not graph.derivatives:
        return ""
    parts = ["sp_dpdx = dFdx(AT_CENTRE(v_wp)); sp_dpdy = dFdy(AT_CENTRE(v_wp));"]
    parts += [f"sp_dax{i} = dFdx(AT_CENTRE(v_ax{i})); sp_day{i} = dFdy(AT_CENTRE(v_ax{i}));" for i in graph.shifted]
    return "#define SP_PRE_INPUT " + " ".join(parts) + "\n"


def glsl(graph: Graph) -> str:
    """The graph as GLSL: ``void sp_graph(vec3 p, vec3 nn, out vec3 diffuse, out float
    alpha, out vec3 emission, out vec3 specular, inout float roughness)`` (p: world
    position, nn: the shading normal; roughness set when the graph has one), reading
    varyings ``v_ax<i>`` and samplers ``gtex<i>``; the helper library first."""
    lines = []
    for i, op in enumerate(graph.ops):
        expr = _glsl_expr(op, [f"g{j}" for j in op.args], [graph.ops[j].size for j in op.args])
        lines.append(f"  {_TYPES[op.size]} g{i} = {expr};")
    images = "".join(_image_function(i) for i in range(len(graph.textures)))
    lookup3 = any(op.kind == "voronoi" and op.params[2] != "pcg" for op in graph.ops)
    noises = noise_glsl({int(op.params[8]) for op in graph.ops if op.kind == "noise"})
    if any(op.kind == "blackbody" for op in graph.ops):
        noises += _blackbody_glsl()
    if any(op.kind == "light_path" for op in graph.ops):
        noises += _LIGHT_PATH_GLSL
    bump = ""
    if graph.derivatives:
        bump = _BUMP_LIBRARY + "".join(f"vec4 sp_dax{i}, sp_day{i};\n" for i in graph.shifted)
    return (_LIBRARY_DEFINES + ("#define SP_LOOKUP3_CELLS\n" if lookup3 else "") + GLSL_LIBRARY + noises + bump
            + (_WRAP_INDEX + images if graph.textures else "")
            + "void sp_graph(vec3 p, inout vec3 nn, out vec3 diffuse, out float alpha, out vec3 emission,"
            + " out vec3 specular, inout float roughness) {\n"
            + "\n".join(lines)
            + f"\n  diffuse = g{graph.diffuse};\n  alpha = g{graph.alpha};\n  emission = g{graph.emission};\n"
            + f"  specular = g{graph.specular};\n"
            + (f"  roughness = g{graph.roughness};\n" if graph.roughness >= 0 else "")
            + (f"  nn = sp_normalize(g{graph.normal});\n" if graph.normal >= 0 else "") + "}\n")


# ---------------------------------------------------------------------------------------
# Building

_VARYING = frozenset({"attr", "attr_at", "obj_dir", "obj_vec", "vdisp_tangent", "normal", "view", "sky_dir",
                      "position", "backfacing", "obj_info", "obj_attr", "light_path", "real_pos", "real_dir",
                      "virtual_dir", "virtual_vec", "reflect_dir", "obj_normal", "texco_camera", "texco_window",
                      "vtransform"})


class Builder:
    """Makes a graph operation by operation, folding constants: ``op`` returns the
    index of a new (or identical earlier) operation; an operation whose inputs are all
    constant is evaluated at once and becomes a constant."""

    def __init__(self) -> None:
        self.ops: list[Op] = []
        self._index: dict[Op, int] = {}
        self._values: dict[int, FloatArray] = {}
        self.attributes: list[str] = []
        self.object_attributes: list[tuple[str, str]] = []
        self.textures: list[Any] = []
        self._texture_index: dict[int, int] = {}

    def _add(self, op: Op) -> int:
        known = self._index.get(op)
        if known is not None:
            return known
        self.ops.append(op)
        index = self._index[op] = len(self.ops) - 1
        return index

    def const(self, value: float | Sequence[float]) -> int:
        values = (float(value),) if isinstance(value, (int, float)) else tuple(float(v) for v in value)
        index = self._add(Op("const", (), values, len(values)))
        self._values[index] = _eval_op(self.ops[index], [], {}, ())
        return index

    def constant_of(self, index: int) -> FloatArray | None:
        """The value of a constant operation (a float as shape (1,), a vector (1, k)); None
        when it varies per pixel."""
        return self._values.get(index)

    def size(self, index: int) -> int:
        return self.ops[index].size

    def attribute(self, name: str) -> int:
        if name not in self.attributes:
            self.attributes.append(name)
        return self._add(Op("attr", (), (self.attributes.index(name),), 4))

    def object_attribute(self, kind: str, name: str) -> int:
        """An attribute of the shaded object (``kind`` OBJECT or INSTANCER), as vec4."""
        if (kind, name) not in self.object_attributes:
            self.object_attributes.append((kind, name))
        return self._add(Op("obj_attr", (), (self.object_attributes.index((kind, name)), kind, name), 4))

    def attribute_at(self, name: str, fw: int, axis: int) -> int:
        """Attribute ``name`` beside the shaded point, for a Bump node's height: moved by
        Filter Width ``fw`` × the pixel footprint along orthonormal ``axis`` (1 or 2)."""
        attr = self.attribute(name)
        return self.op("attr_at", [attr, fw], (self.attributes.index(name), axis), 4)

    def texture(self, texture: Any) -> int:
        key = id(texture)
        if key not in self._texture_index:
            self.textures.append(texture)
            self._texture_index[key] = len(self.textures) - 1
        return self._texture_index[key]

    def op(self, kind: str, args: Sequence[int], params: Sequence[Any] = (), size: int = 3) -> int:
        op = Op(kind, tuple(int(a) for a in args), tuple(params), size)
        if kind not in _VARYING and all(a in self._values for a in op.args):
            value = _eval_op(op, [self._values[a] for a in op.args], {}, self.textures)
            flat = np.asarray(value, dtype=np.float64).reshape(-1)
            return self.const(flat.tolist() if size > 1 else float(flat[0]))
        return self._add(op)

    # Conversions between socket types, as Blender converts them.
    def as_float(self, index: int) -> int:
        size = self.size(index)
        if size == 1:
            return index
        return self.op("lum", [index], size=1)

    def as_vector(self, index: int) -> int:
        size = self.size(index)
        if size == 3:
            return index
        if size == 1:
            return self.op("f2v", [index], size=3)
        return self.op("swz", [index], (0, 1, 2), size=3)

    def vector_as_float(self, index: int) -> int:
        return index if self.size(index) == 1 else self.op("avg", [index], size=1)

    def arith(self, sign: str, a: int, b: int) -> int:
        size = max(self.size(a), self.size(b))
        return self.op("arith", [a, b], (sign,), size)

    def graph(self, diffuse: int, alpha: int, emission: int, specular: int, roughness: int = -1,
              normal: int = -1) -> Graph:
        """The graph of these outputs (``roughness``, ``normal``: -1, the material's
        constant and the mesh's normal), without the operations they do not read."""
        keep: set[int] = set()
        stack = [diffuse, alpha, emission, specular] + [i for i in (roughness, normal) if i >= 0]
        while stack:
            i = stack.pop()
            if i not in keep:
                keep.add(i)
                stack.extend(self.ops[i].args)
        order = sorted(keep)
        remap = {old: new for new, old in enumerate(order)}
        ops = []
        used_attrs: list[int] = []
        used_textures: list[int] = []
        used_object: list[int] = []
        for old in order:
            op = self.ops[old]
            params = op.params
            if op.kind == "attr":
                if params[0] not in used_attrs:
                    used_attrs.append(params[0])
                params = (used_attrs.index(params[0]),)
            elif op.kind == "attr_at":  # (after its attribute: an argument comes first)
                params = (used_attrs.index(params[0]), *params[1:])
            elif op.kind == "obj_attr":
                if params[0] not in used_object:
                    used_object.append(params[0])
                params = (used_object.index(params[0]), *params[1:])
            elif op.kind in ("image", "lut"):
                if params[0] not in used_textures:
                    used_textures.append(params[0])
                params = (used_textures.index(params[0]), *params[1:])
            ops.append(Op(op.kind, tuple(remap[a] for a in op.args), params, op.size))
        graph = Graph(tuple(ops), remap[diffuse], remap[alpha], remap[emission], remap[specular],
                      remap[roughness] if roughness >= 0 else -1, remap[normal] if normal >= 0 else -1,
                      tuple(self.attributes[i] for i in used_attrs), tuple(self.textures[i] for i in used_textures),
                      object_attributes=tuple(self.object_attributes[i] for i in used_object))
        # The code is a function of the operations, the outputs and the attributes' names
        # (a tangent is carried differently): hashed as they are, no GLSL made per frame.
        shape = (graph.ops, graph.diffuse, graph.alpha, graph.emission, graph.specular, graph.roughness,
                 graph.normal, graph.attributes, len(graph.textures))
        return replace(graph, key=_digest(repr(shape)))


def _digest(text: str) -> str:
    return hashlib.blake2b(text.encode(), digest_size=12).hexdigest()
