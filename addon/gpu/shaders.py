"""GLSL of the GPU executor, built with ``GPUShaderCreateInfo`` (Blender 4.2+).

Conventions shared with the reference device: the vertex shader receives D3D clip-space
positions and flips y (``gl_Position.y = -y``) so GL window coordinates equal D3D screen
coordinates (row 0 = top) and read-backs need no flip; GL clip z = 2 z - w maps D3D's
[0, w] onto GL's [-w, w]. Depth is D3D's z/w interpolated linearly in screen space
(from perspective-correct z and w - z times ``gl_FragCoord.w``). With ``front_facing_set(False)``, ``gl_FrontFacing`` is
then true for triangles that are clockwise on screen.

Push constants (all ``IVEC4``, ``'UINT'`` constants do not work in the Python API):
``stencil_front``/``stencil_back`` = (func, fail op, depth-fail op, pass op) of each face,
``stencil_ref_masks`` = (ref, read mask, write mask, stencil enable),
``depth_state`` = (depth enable, depth func, depth write, D24),
``raster_state`` = (cull mode (culled by the rasterizer, not here), front counter-clockwise,
mode, clip distance count),
``blend_rgb`` = (enable, src, dest, op), ``blend_alpha`` = (src, dest, op, write mask).
One ``VEC4``: ``ms_shift`` = (x, y) added to GL NDC per unit w (moves the geometry so
that the sample being rendered lands on pixel centres), (x, y) from the fragment to its
pixel's own centre in pixels (``AT_CENTRE``: MSAA shades once, at the centre).
"""

from __future__ import annotations

import gpu

from ..core.depth_stencil import ComparisonFunc, StencilOp
from ..core.material_graph import Graph, pre_input
from ..core.material_graph import glsl as material_glsl
from ..core.raster import Blend, BlendOp


def enum_defines() -> str:
    """GLSL ``#define``s of the D3D12 enums' values, from the Python enums the reference
    device uses (``CMP_LESS``, ``SOP_INCR``, ``BLEND_SRC_ALPHA``, ``BOP_MAX``...): the
    shaders name the values, so the two executors cannot disagree on a number."""
    lines = [f"#define CMP_{f.name} {int(f)}" for f in ComparisonFunc]
    lines += [f"#define SOP_{o.name} {int(o)}" for o in StencilOp]
    lines += [f"#define BLEND_{b.name} {int(b)}" for b in Blend]
    lines += [f"#define BOP_{o.name} {int(o)}" for o in BlendOp]
    return "\n".join(lines) + "\n"


COMMON = enum_defines() + """
/* D3D12_COMPARISON_FUNC, the same rule for stencil (uint) and depth (float). */
#define COMPARE(f, a, b) ((f) == CMP_NEVER ? false : (f) == CMP_LESS ? (a) < (b) : \\
  (f) == CMP_EQUAL ? (a) == (b) : (f) == CMP_LESS_EQUAL ? (a) <= (b) : (f) == CMP_GREATER ? (a) > (b) : \\
  (f) == CMP_NOT_EQUAL ? (a) != (b) : (f) == CMP_GREATER_EQUAL ? (a) >= (b) : true)
bool cmp_u(int f, uint a, uint b) { return COMPARE(f, a, b); }
bool cmp_f(int f, float a, float b) { return COMPARE(f, a, b); }
uint stencil_apply(int op, uint v, uint ref, uint wm) {
  uint r = v;
  if (op == SOP_ZERO) r = 0u;
  else if (op == SOP_REPLACE) r = ref;
  else if (op == SOP_INCR_SAT) r = min(v + 1u, 255u);
  else if (op == SOP_DECR_SAT) r = (v == 0u) ? 0u : v - 1u;
  else if (op == SOP_INVERT) r = (~v) & 255u;
  else if (op == SOP_INCR) r = (v + 1u) & 255u;
  else if (op == SOP_DECR) r = (v + 255u) & 255u;
  return (v & ~wm & 255u) | (r & wm);
}
/* D3D depth z/w of this fragment. zc = (z, w - z) are clip-space values computed per
 * vertex in float64 on the CPU; being linear in clip space they survive clipping, and
 * their perspective-correct interpolation times gl_FragCoord.w (= 1/w) gives z/w and
 * 1 - z/w. Near 1 the complement keeps the precision float32 lacks. Clamped to the viewport range, then the format's
 * code (D24: round-to-nearest-even UNORM, kept as the float32 nearest to
 * code / (2^24 - 1)). ``bias_codes``: a D24 depth bias in code units, bias · (2^24 - 1),
 * flat over the triangle, as (whole codes, the rest): added to z · (2^24 - 1) exactly
 * before the rounding. At a rounding tie a bias of r = float32(1 / (2^24 - 1)) =
 * 1.0000000596 codes moves the code, which no single float32 could carry. (A D32 bias is
 * already in zc.) */
float fragment_depth(vec2 zc_clip, int d24, vec2 bias_codes, vec2 zc_low_clip) {
  vec2 zc = zc_clip * gl_FragCoord.w;
  bool use_c = zc.x >= 0.5;
  float z = clamp(zc.x, 0.0, 1.0);
  float c = clamp(zc.y, 0.0, 1.0);
  if (d24 != 0) {
    float x = use_c ? c : z;
    float a = x * 16777216.0;           /* exact: a power of two */
    float fa = floor(a);
    float r = (a - fa) - x;             /* x * (2^24 - 1) = fa + r */
    float fl = floor(r);
    float frac = r - fl;
    float base = fa + fl;               /* x * (2^24 - 1) = base + frac, frac in [0, 1) */
    /* What float32 dropped of the CPU's float64 z (or w - z): its codes join frac. */
    vec2 low = zc_low_clip * gl_FragCoord.w;
    frac += (x > 0.0 && x < 1.0) ? (use_c ? low.y : low.x) * 16777215.0 : 0.0;
    /* z * M + bias = whole + part, part in [0, 1): with the complement, z * M = k - frac
     * with k = M - base. */
    float t = use_c ? bias_codes.y - frac : frac + bias_codes.y;
    float ft = floor(t);
    float whole = (use_c ? 16777215.0 - base : base) + bias_codes.x + ft;  /* integers: exact */
    float part = t - ft;
    float code = whole + ((part > 0.5 || (part == 0.5 && mod(whole, 2.0) == 1.0)) ? 1.0 : 0.0);
    return clamp(code, 0.0, 16777215.0) / 16777215.0;  /* (z + bias clamped to [0, 1]) */
  }
  return use_c ? 1.0 - c : z;
}
bool is_front() {
  return (raster_state.y != 0) ? !gl_FrontFacing : gl_FrontFacing;
}
"""
_TWO_SIDED = "(is_front() ? stencil_front : stencil_back)"

# What a render target of each format holds after a write (``core.raster.store_color``)
# and how the blender takes the shader's colour (``clamp_blend_inputs``), for the path
# that blends in the shader (ordered): the other paths never write colour for them.
_COLOR_STORES = {
    "R32G32B32A32_FLOAT": "#define STORE_COLOR(c) (c)\n#define BLEND_INPUT(c) (c)\n",
    "R16G16B16A16_FLOAT": ("#define STORE_COLOR(c) vec4(unpackHalf2x16(packHalf2x16((c).xy)), "
                           "unpackHalf2x16(packHalf2x16((c).zw)))\n#define BLEND_INPUT(c) (c)\n"),
    "R8G8B8A8_UNORM": ("#define STORE_COLOR(c) (roundEven(clamp((c), 0.0, 1.0) * 255.0) / 255.0)\n"
                       "#define BLEND_INPUT(c) clamp((c), 0.0, 1.0)\n"),
    "R8G8B8A8_UNORM_SRGB": """
vec3 srgb_encode(vec3 x) {
  x = clamp(x, 0.0, 1.0);
  return mix(1.055 * pow(x, vec3(1.0 / 2.4)) - 0.055, 12.92 * x, lessThanEqual(x, vec3(0.0031308)));
}
vec3 srgb_decode(vec3 c) {
  return mix(pow((c + 0.055) / 1.055, vec3(2.4)), c / 12.92, lessThanEqual(c, vec3(0.04045)));
}
#define STORE_COLOR(c) vec4(srgb_decode(roundEven(srgb_encode((c).rgb) * 255.0) / 255.0), \\
                            roundEven(clamp((c).a, 0.0, 1.0) * 255.0) / 255.0)
#define BLEND_INPUT(c) clamp((c), 0.0, 1.0)
""",
}


def color_defines(color_format: str) -> str:
    """``STORE_COLOR`` / ``BLEND_INPUT`` for a render-target format."""
    return _COLOR_STORES[color_format]


# Generic state switches; the scene shaders compile them in (``state_defines``).
GENERIC_STATE = f"""
#define STENCIL_ON (stencil_ref_masks.w != 0)
#define D24_ON depth_state.w
#define FACE_DESC {_TWO_SIDED}
"""


def centre_define(msaa: bool) -> str:
    """``AT_CENTRE(v)``: varying ``v`` at the pixel centre (MSAA renders each sample as
    the centre of a shifted grid; a one-sample target reads ``v`` as it is)."""
    return "#define AT_CENTRE(v) interpolateAtOffset(v, ms_shift.zw)\n" if msaa else "#define AT_CENTRE(v) (v)\n"


def state_defines(stencil: bool, one_sided: bool, d24: bool, color_format: str = "R32G32B32A32_FLOAT",
                  msaa: bool = False) -> str:
    """The state switches as constants: software rasterizers run both sides of every
    branch, so a disabled stencil test or an unused back face still cost time."""
    face = "stencil_front" if one_sided else _TWO_SIDED
    return (f"#define STENCIL_ON {'true' if stencil else 'false'}\n#define D24_ON {int(d24)}\n"
            f"#define FACE_DESC {face}\n" + color_defines(color_format) + centre_define(msaa))

# A float32 target with one sample: the clip-space shaders' state when nothing else is asked.
DEFAULT_STATE = GENERIC_STATE + _COLOR_STORES["R32G32B32A32_FLOAT"] + centre_define(False)

BLEND = """
vec4 blend_factor(int f, vec4 s, vec4 d) {
  if (f == BLEND_ZERO) return vec4(0.0);
  if (f == BLEND_ONE) return vec4(1.0);
  if (f == BLEND_SRC_COLOR) return s;
  if (f == BLEND_INV_SRC_COLOR) return vec4(1.0) - s;
  if (f == BLEND_SRC_ALPHA) return vec4(s.a);
  if (f == BLEND_INV_SRC_ALPHA) return vec4(1.0 - s.a);
  if (f == BLEND_DEST_ALPHA) return vec4(d.a);
  if (f == BLEND_INV_DEST_ALPHA) return vec4(1.0 - d.a);
  if (f == BLEND_DEST_COLOR) return d;
  if (f == BLEND_INV_DEST_COLOR) return vec4(1.0) - d;
  float sat = min(s.a, 1.0 - d.a);  /* BLEND_SRC_ALPHA_SAT */
  return vec4(sat, sat, sat, 1.0);
}
vec4 blend_op(int op, vec4 s, vec4 d, vec4 src, vec4 dst) {
  if (op == BOP_SUBTRACT) return s - d;
  if (op == BOP_REV_SUBTRACT) return d - s;
  if (op == BOP_MIN) return min(src, dst);
  if (op == BOP_MAX) return max(src, dst);
  return s + d;
}
vec4 blend_apply(vec4 src, vec4 dst) {
  vec4 res = src;
  if (blend_rgb.x != 0) {
    vec4 c = blend_op(blend_rgb.w, src * blend_factor(blend_rgb.y, src, dst),
                      dst * blend_factor(blend_rgb.z, src, dst), src, dst);
    vec4 a = blend_op(blend_alpha.z, src * blend_factor(blend_alpha.x, src, dst),
                      dst * blend_factor(blend_alpha.y, src, dst), src, dst);
    res = vec4(c.rgb, a.a);
  }
  int m = blend_alpha.w;
  return vec4(((m & 1) != 0) ? res.r : dst.r, ((m & 2) != 0) ? res.g : dst.g,
              ((m & 4) != 0) ? res.b : dst.b, ((m & 8) != 0) ? res.a : dst.a);
}
"""

VERTEX = """
void main() {
  gl_Position = vec4(pos.x, -pos.y, 2.0 * pos.z - pos.w, pos.w);
  gl_Position.xy += ms_shift.xy * pos.w;
  v_col = col;
  v_tid = tid;
  EARLY_DEPTH_SHIFT(pos.w);
  v_z = zc.xy;
  v_zbias = zc.zw;
  v_zlow = zlow;
  int n = raster_state.w;
  gl_ClipDistance[0] = (n > 0) ? clip_a.x : 1.0;
  gl_ClipDistance[1] = (n > 1) ? clip_a.y : 1.0;
  gl_ClipDistance[2] = (n > 2) ? clip_a.z : 1.0;
  gl_ClipDistance[3] = (n > 3) ? clip_a.w : 1.0;
  gl_ClipDistance[4] = (n > 4) ? clip_b.x : 1.0;
  gl_ClipDistance[5] = (n > 5) ? clip_b.y : 1.0;
}
"""

# The scene shaders: world-space meshes stay on the GPU for a whole sequence; each pass
# only sets matrices, clip planes, lights and the material. The vertex shader transforms;
# a lit pass shades per fragment (``LIT_INPUT``), with the same formulas as
# ``core.shading.shade`` in float32. The lights' kinds are compiled in
# (``scene_fragment_lights``): software rasterizers run both sides of every branch, so a
# loop over runtime kinds costs the point and spot maths for a sun too.
VERTEX_SCENE_HEAD = """
void main() {
  vec4 src = vec4(pos, 1.0);
  vec4 clip = sp.clip_from_source * src;
  gl_Position = vec4(clip.x, -clip.y, 2.0 * clip.z - clip.w, clip.w);
  gl_Position.xy += ms_shift.xy * clip.w;
  v_z = vec2(clip.z, clip.w - clip.z);
  EARLY_DEPTH_SHIFT(clip.w);
  WRITE_CLIP_DISTANCES;
"""
VERTEX_SCENE_UNLIT = """
  v_col = sp.override_color;
}
"""
VERTEX_SCENE_UNLIT_WORLD = """
  v_col = sp.override_color;
  vec4 wp = sp.world_from_source * src;
  v_wp = wp.xyz / wp.w;
}
"""
VERTEX_SCENE_LIT = """
  v_col = vec4(0.0);
  vec4 wp = sp.world_from_source * src;
  v_wp = wp.xyz / wp.w;
  v_nrm = mat3(sp.normal_matrix) * nrm;
  v_uv = uv;
  COPY_ATTRIBUTES
}
"""
# A spot's cone (``core.shading.spot_cone``): l_dir = (axis, cos(size / 2)), l_spot.x =
# the soft width (1 - cos(size / 2)) * blend.
SPOT_CONE = """
float spot_cone(int i, vec3 to_light) {
  float x = -dot(to_light, sp.l_dir[i].xyz);
  float soft = sp.l_spot[i].x;
  if (soft <= 0.0) { return x > sp.l_dir[i].w ? 1.0 : 0.0; }
  float t = clamp((x - sp.l_dir[i].w) / soft, 0.0, 1.0);
  return t * t * (3.0 - 2.0 * t);
}
"""
LIT_HEAD = """
vec3 g_spec;  /* the highlight's colour (weight × tint, or GGX's F0) of this fragment */
float g_rough;  /* GGX: its roughness (the material's, or its graph's here) */
#ifdef SURFACE_GGX
/* core.shading.ggx_albedo and ggx_highlight: mat_params.x = the layer's F0, g_rough the
   roughness. What depends on the view alone is computed once per fragment (g_*). */
float g_a2, g_nv, g_lambda_v;
vec3 g_f90;
float ggx_albedo(float f0, float roughness, float nv) {
  vec4 r = roughness * vec4(-1.0, -0.0275, -0.572, 0.022) + vec4(1.0, 0.0425, 1.04, -0.04);
  float a004 = min(r.x * r.x, exp2(-9.28 * nv)) * r.x + r.y;
  return f0 * (-1.04 * a004 + r.z) + clamp(50.0 * f0, 0.0, 1.0) * (1.04 * a004 + r.w);
}
float ggx_lambda(float mu) { return 0.5 * (-1.0 + sqrt(1.0 + g_a2 * (1.0 - mu * mu) / (mu * mu))); }
void ggx_setup(vec3 n, vec3 v) {
  float a = max(g_rough * g_rough, 1e-3);
  g_a2 = a * a;
  g_nv = clamp(dot(n, v), 1e-4, 1.0);
  g_lambda_v = ggx_lambda(g_nv);
  g_f90 = clamp(50.0 * g_spec, 0.0, 1.0);
}
vec3 ggx_highlight(vec3 n, vec3 v, vec3 l) {
  vec3 h = v + l;
  h /= max(length(h), 1e-12);
  float nh = clamp(dot(n, h), 0.0, 1.0), vh = clamp(dot(v, h), 0.0, 1.0);
  float nl = clamp(dot(n, l), 1e-4, 1.0);
  float q = nh * nh * (g_a2 - 1.0) + 1.0;
  float d = g_a2 / (3.14159265358979 * q * q);
  float g = 1.0 / (1.0 + ggx_lambda(nl) + g_lambda_v);
  float m = 1.0 - vh, m2 = m * m;
  vec3 fresnel = g_spec + (g_f90 - g_spec) * (m2 * m2 * m);
  return fresnel * (3.14159265358979 * d * g / (4.0 * g_nv));
}
#define ATTENUATE_DIFFUSE ggx_setup(nn, to_eye); base *= 1.0 - ggx_albedo(sp.mat_params.x, g_rough, g_nv);
#else
#define ATTENUATE_DIFFUSE
#endif
vec3 g_ns;  /* the smooth normal, before a graph moved it */
/* core.shading.bump_shadowing: (diffuse factor, glossy factor); sp.mat_params.w: its
   model (shading.BUMP_SHADOWING: 0 GGX_OFF, 1 GGX). */
vec2 bump_shadowing(vec3 n, vec3 l) {
#ifdef BUMP_SHADOWING
  if (n == g_ns) { return vec2(1.0); }
  float csi = dot(g_ns, l), csn = dot(g_ns, n), cni = dot(n, l);
  if (csi * csn * cni < 0.0) { return vec2(0.0); }
  if (sp.mat_params.w == 0.0) { return vec2(1.0); }
  float ci = abs(csi), cd = abs(csn);
  if (cd >= 1.0 || ci >= 1.0) { return vec2(1.0); }
  if (ci < 1e-6) { return vec2(0.0, 1.0); }
  float a2 = clamp(0.125 * (1.0 / (cd * cd) - 1.0), 0.0, 1.0);
  return vec2(2.0 / (1.0 + sqrt(1.0 + a2 * (1.0 - ci * ci) / (ci * ci))), 1.0);
#else
  return vec2(1.0);
#endif
}
vec3 blinn_phong(vec3 nn, vec3 to_eye, vec3 to_light, vec3 base, vec3 color) {
  float ndotl = dot(nn, to_light);
  if (ndotl <= 0.0) { return vec3(0.0); }
  vec2 shadowing = bump_shadowing(nn, to_light);
  vec3 spec = vec3(0.0);
  if (SPECULAR_ON) {
#ifdef SURFACE_GGX
    spec = ggx_highlight(nn, to_eye, to_light);
#else
    vec3 h = to_eye + to_light;
    float ndoth = dot(nn, h) / max(length(h), 1e-12);
    spec = pow(max(ndoth, 0.0), sp.mat_params.y) * g_spec;
#endif
  }
  return color * (ndotl * base * shadowing.x + spec * shadowing.y);
}
"""
# Bilinear between texel centres, wrapping (core.shading.Texture.sample).
BASE_TEXTURE = """
vec4 base_texture(vec2 uv) {
  ivec2 size = textureSize(base_tex, 0);
  vec2 xy = uv * vec2(size) - 0.5;
  vec2 lo = floor(xy);
  vec2 f = xy - lo;
  ivec2 i0 = ivec2(lo) % size;
  i0 = (i0 + size) % size;
  ivec2 i1 = (i0 + 1) % size;
  vec4 a = mix(texelFetch(base_tex, i0, 0), texelFetch(base_tex, ivec2(i1.x, i0.y), 0), f.x);
  vec4 b = mix(texelFetch(base_tex, ivec2(i0.x, i1.y), 0), texelFetch(base_tex, i1, 0), f.x);
  return mix(a, b, f.y);
}
"""
LIT_MAIN = """
vec4 lit_input() {
  vec3 nrm = AT_CENTRE(v_nrm);
  vec3 nn = nrm / max(length(nrm), 1e-12);
  if (!is_front()) { nn = -nn; }  /* the back of a two-sided face */
  g_ns = nn;
  vec3 p = AT_CENTRE(v_wp);
  vec4 base4;
  vec3 g_emis;
  MATERIAL_INPUTS
  vec3 base = base4.rgb;
  vec3 rgb = sp.ambient.rgb * base;  /* the ambient light: ambient × base colour, as documented */
  vec3 to_eye = sp.eye.xyz - p * sp.eye.w;  /* w = 0: toward an orthographic camera */
  to_eye /= max(length(to_eye), 1e-12);
  ATTENUATE_DIFFUSE
  LIGHT_CALLS
"""
# One function per light kind, called with the light's slot as a constant (the calls are
# generated per pass: ``lit_fragment_input``), so each is inlined for its kind.
LIGHT_FUNCTIONS = """
vec3 light_sun(int i, vec3 nn, vec3 to_eye, vec3 p, vec3 base) {
  return blinn_phong(nn, to_eye, normalize(sp.l_vec[i].xyz), base, sp.l_col[i].rgb);
}
vec3 light_point(int i, vec3 nn, vec3 to_eye, vec3 p, vec3 base) {
  vec3 to_light = sp.l_vec[i].xyz - p;
  float d2 = max(dot(to_light, to_light), 1e-12);
  return blinn_phong(nn, to_eye, to_light / sqrt(d2), base, sp.l_col[i].rgb) / d2;
}
vec3 light_spot(int i, vec3 nn, vec3 to_eye, vec3 p, vec3 base) {
  vec3 to_light = sp.l_vec[i].xyz - p;
  float d2 = max(dot(to_light, to_light), 1e-12);
  to_light /= sqrt(d2);
  return blinn_phong(nn, to_eye, to_light, base, sp.l_col[i].rgb) * (spot_cone(i, to_light) / d2);
}
vec3 light_area(int i, vec3 nn, vec3 to_eye, vec3 p, vec3 base) {
  vec3 to_light = sp.l_vec[i].xyz - p;
  float d2 = max(dot(to_light, to_light), 1e-12);
  to_light /= sqrt(d2);
  return blinn_phong(nn, to_eye, to_light, base, sp.l_col[i].rgb) * (max(-dot(to_light, sp.l_dir[i].xyz), 0.0) / d2);
}
"""
LIGHT_KINDS = ("SUN", "POINT", "SPOT", "AREA")
LIT_TAIL = """
  rgb += g_emis;
  return vec4(rgb, sp.mat_params.z >= 0.0 ? sp.mat_params.z : base4.a);
}
#define FRAG_INPUT lit_input()
"""


def scene_vertex_source(lights: tuple[str, ...] | None, clip_count: int, attenuate: bool = False,
                        attributes: int = 0, tangents: tuple[int, ...] = ()) -> str:
    """The scene vertex shader of a lit pass (``lights`` not None) or an unlit one, with
    ``clip_count`` user clip planes (only those are written: unused clip distances cost
    vertex output too); ``attributes``: a material graph's vertex attributes passed on
    (``ax<i>`` to ``v_ax<i>``; ``tangents``: those that are tangents)."""
    clips = " ".join(f"gl_ClipDistance[{i}] = dot(sp.clip_planes[{i}], src);" for i in range(int(clip_count)))
    # Blender may leave clipping on after clip_distances_set(0): write plane 0.
    defines = f"#define WRITE_CLIP_DISTANCES {clips or 'gl_ClipDistance[0] = 1.0'}\n"
    if lights is None:
        return defines + VERTEX_SCENE_HEAD + (VERTEX_SCENE_UNLIT_WORLD if attenuate else VERTEX_SCENE_UNLIT)
    # A tangent turns with the pass's matrix, its sign flips with a mirror (as normals do).
    copies = " ".join(f"v_ax{i} = vec4(mat3(sp.world_from_source) * ax{i}.xyz, "
                      f"ax{i}.w * sign(determinant(mat3(sp.world_from_source))));" if i in tangents
                      else f"v_ax{i} = ax{i};" for i in range(attributes))
    return defines + f"#define COPY_ATTRIBUTES {copies}\n" + VERTEX_SCENE_HEAD + VERTEX_SCENE_LIT


# The material inputs of a lit pass: the UBO's constants, an image on the base colour,
# or a material graph's outputs (``core.material_graph.glsl``).
CONSTANT_MATERIAL = ("base4 = BASE_COLOR; g_spec = vec3(sp.mat_params.x); g_emis = sp.mat_emission.rgb; "
                     "g_rough = sp.mat_params.y;", "(sp.mat_params.x > 0.0)")
GRAPH_MATERIAL = ("{ vec3 d; float a; g_rough = sp.mat_params.y; sp_graph(p, nn, d, a, g_emis, g_spec, g_rough); "
                  "g_rough = clamp(g_rough, 0.0, 1.0); base4 = vec4(d, a); }", "(g_spec != vec3(0.0))")


def lit_fragment_input(lights: tuple[str, ...], textured: bool, graph: str | None = None, ggx: bool = False,
                       moved_normal: bool = False) -> str:
    """``FRAG_INPUT`` of a lit pass: per-fragment shading by lights of these kinds, in
    block order; ``textured``: the base colour is sampled from ``base_tex``; ``graph``:
    a material graph's GLSL (``material_graph.glsl``) gives the material inputs; ``ggx``:
    the highlight is GGX's (``core.shading.Material.model``); ``moved_normal``: the graph
    sets the shading normal, which the lights then soften (``core.shading.bump_shadowing``)."""
    for kind in lights:
        if kind not in LIGHT_KINDS:
            raise ValueError(f"light kind must be one of {LIGHT_KINDS}, got {kind!r}")
    calls = " ".join(f"rgb += light_{kind.lower()}({i}, nn, to_eye, p, base);" for i, kind in enumerate(lights))
    base = "(base_texture(AT_CENTRE(v_uv)) * vec4(1.0, 1.0, 1.0, sp.mat_base.a))" if textured else "sp.mat_base"
    inputs, specular_on = GRAPH_MATERIAL if graph is not None else CONSTANT_MATERIAL
    defines = (f"#define BASE_COLOR {base}\n#define LIGHT_CALLS {calls}\n#define MATERIAL_INPUTS {inputs}\n"
               f"#define SPECULAR_ON {specular_on}\n" + ("#define SURFACE_GGX\n" if ggx else "")
               + ("#define BUMP_SHADOWING\n" if moved_normal else ""))
    return (defines + SPOT_CONE + LIT_HEAD + LIGHT_FUNCTIONS + (BASE_TEXTURE if textured else "")
            + (graph or "") + LIT_MAIN + LIT_TAIL)


MAX_LIGHTS = 16
# The scene pass's data as one std140 uniform block, from this one field list: (name,
# GLSL type, count). Every member is a vec4 or a mat4 (column-major), so the layout is
# plain 16-byte rows; the GLSL struct and the rows ``scene_pass_block`` packs are both
# made from it (``SCENE_PASS_ROWS``: name -> first row).
SCENE_PASS_FIELDS: tuple[tuple[str, str, int], ...] = (
    ("clip_from_source", "mat4", 1),
    ("world_from_source", "mat4", 1),
    ("normal_matrix", "mat4", 1),
    ("clip_planes", "vec4", 6),      # user clip planes on source positions
    ("mat_base", "vec4", 1),         # base colour RGBA
    ("mat_emission", "vec4", 1),     # emitted RGB (colour × strength), added unlit
    ("mat_params", "vec4", 1),       # specular weight, Blinn-Phong exponent, alpha override (< 0: none)
    ("override_color", "vec4", 1),   # one colour for the whole pass (shadows), unlit
    ("eye", "vec4", 1),              # camera position, 1 (orthographic: toward the camera, 0)
    ("ambient", "vec4", 1),          # ambient RGB (0 without), 1
    ("camera_pixel", "vec4", 1),     # x: a pixel's size at unit distance (SceneData.pixel_size)
    ("object_linear", "mat4", 1),    # the mesh's object matrix, linear part (MeshData.object_linear)
    ("object_color", "vec4", 1),     # its Object Info (MeshData.object_info): colour, alpha
    ("object_info", "vec4", 1),      # location, random
    ("object_index", "vec4", 1),     # x: pass index
    ("object_attrs", "vec4", 4),     # its object's attributes (MeshData.object_attributes)
    ("ray_plane", "vec4", 1),        # the rays' last mirror (DrawPass.ray_plane; shading.ray_state)
    ("ray_info", "vec4", 1),         # level, clip start, 1 for a reflection
    ("ray_axis", "vec4", 1),         # the camera's axis: depth = dot(xyz, p) + w
    ("real_from_world", "mat4", 1),  # the pass's world to the real one (ray_state)
    ("camera_view", "mat4", 1),      # the camera's world to camera space
    ("camera_clip", "mat4", 1),      # the camera's world to clip space (D3D)
    ("l_vec", "vec4", MAX_LIGHTS),   # lights as shadow_matrix vectors: (dir, 0) or (pos, 1)
    ("l_col", "vec4", MAX_LIGHTS),   # colour × intensity
    ("l_dir", "vec4", MAX_LIGHTS),   # spot axis, cos(size / 2)
    ("l_spot", "vec4", MAX_LIGHTS),  # x: (1 - cos(size / 2)) · blend
)
_ROWS_OF = {"mat4": 4, "vec4": 1}


def _layout(fields: tuple[tuple[str, str, int], ...]) -> tuple[dict[str, int], int]:
    rows: dict[str, int] = {}
    at = 0
    for name, kind, count in fields:
        rows[name] = at
        at += _ROWS_OF[kind] * count
    return rows, at


SCENE_PASS_ROWS, SCENE_PASS_ROW_COUNT = _layout(SCENE_PASS_FIELDS)
SCENE_PASS_STRUCT = "\nstruct ScenePass {\n" + "".join(
    f"  {kind} {name}{f'[{count}]' if count > 1 else ''};\n" for name, kind, count in SCENE_PASS_FIELDS) + "};\n"

# Path A: stencil only read (constant during the draw); hardware depth test and blend.
# The stencil test comes first: where every fragment of a block fails it (a reflection
# outside its mirror), llvmpipe skips the shading.
FRAGMENT_HARDWARE = """
void main() {
  SP_PRE_INPUT
  ivec2 p = ivec2(gl_FragCoord.xy);
  if (STENCIL_ON) {
    ivec4 f = FACE_DESC;
    uint s = imageLoad(stencil_img, p).x;
    uint rm = uint(stencil_ref_masks.y);
    if (!cmp_u(f.x, uint(stencil_ref_masks.x) & rm, s & rm)) { discard; }
  }
  gl_FragDepth = fragment_depth(v_z, D24_ON, DEPTH_BIAS_CODES, DEPTH_LOW);
  frag_color = FRAG_INPUT;
}
"""

# Path B: stencil read-modify-write by compare-and-swap (any serialisation gives D3D's
# result: checked by stencil_order_independent); depth from a texture (no depth writes).
FRAGMENT_ATOMIC = """
void main() {
  SP_PRE_INPUT
  vec4 color_in = FRAG_INPUT;
  ivec2 p = ivec2(gl_FragCoord.xy);
  float z = fragment_depth(v_z, D24_ON, DEPTH_BIAS_CODES, DEPTH_LOW);
  bool dpass = (depth_state.x == 0) || cmp_f(depth_state.y, z, texelFetch(depth_tex, p, 0).r);
  ivec4 f = FACE_DESC;
  uint ref = uint(stencil_ref_masks.x), rm = uint(stencil_ref_masks.y), wm = uint(stencil_ref_masks.z);
  uint old = imageLoad(stencil_img, p).x;
  bool spass = true;
  for (int i = 0; i < 4096; i++) {
    spass = !(STENCIL_ON) || cmp_u(f.x, ref & rm, old & rm);
    int op = !spass ? f.y : (!dpass ? f.z : f.w);
    uint nv = !(STENCIL_ON) ? old : stencil_apply(op, old, ref, wm);
    if (nv == old) { break; }
    uint prev = imageAtomicCompSwap(stencil_img, p, old, nv);
    if (prev == old) { break; }
    old = prev;
  }
  if (!(spass && dpass)) { discard; }
  frag_color = color_in;
}
"""

# Path C: exact submission order per pixel. Mode 0 finds, per pixel, the smallest
# primitive key not yet merged; mode 1 merges exactly that fragment (everything in
# images). Repeated until no fragment is left.
FRAGMENT_ORDERED = """
void main() {
  /* Never taken (the mode is 0 or 1), but a shader that may discard is not "opaque" to
   * llvmpipe, which otherwise drops the earlier fragments of a tile that one triangle
   * covers whole (their image writes with them): found by the self-test. */
  SP_PRE_INPUT
  if (raster_state.z < 0) { discard; }
  vec4 color_in = FRAG_INPUT;
  frag_color = vec4(0.0);
  ivec2 p = ivec2(gl_FragCoord.xy);
  uint key = uint(TRIANGLE_ID) + 1u;
  if (raster_state.z == 0) {
    if (key > imageLoad(done_img, p).x) {
      imageAtomicMin(next_img, p, key);
      imageAtomicAdd(count_img, ivec2(0, 0), 1u);
    }
    return;
  }
  if (key != imageLoad(next_img, p).x) { return; }
  float z = fragment_depth(v_z, D24_ON, DEPTH_BIAS_CODES, DEPTH_LOW);
  bool dpass = (depth_state.x == 0) || cmp_f(depth_state.y, z, imageLoad(depth_img, p).x);
  ivec4 f = FACE_DESC;
  uint ref = uint(stencil_ref_masks.x), rm = uint(stencil_ref_masks.y), wm = uint(stencil_ref_masks.z);
  uint s = imageLoad(stencil_img, p).x;
  bool spass = !(STENCIL_ON) || cmp_u(f.x, ref & rm, s & rm);
  if (STENCIL_ON) {
    int op = !spass ? f.y : (!dpass ? f.z : f.w);
    imageStore(stencil_img, p, uvec4(stencil_apply(op, s, ref, wm)));
  }
  if (spass && dpass) {
    if (depth_state.x != 0 && depth_state.z != 0) { imageStore(depth_img, p, vec4(z)); }
    if (blend_alpha.w != 0) {
      imageStore(color_img, p, STORE_COLOR(blend_apply(BLEND_INPUT(color_in), imageLoad(color_img, p))));
    }
  }
  imageStore(done_img, p, uvec4(key));
}
"""

# Utilities: clears (with scissor rects) and depth texture <-> image copies.
FULLSCREEN_VERTEX = """
void main() { gl_Position = vec4(pos.xy, 0.0, 1.0); }
"""
FRAGMENT_CLEAR = """
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  if (p.x < 0) { discard; }  /* never: keeps image writes from llvmpipe's "opaque" tile skip */
  gl_FragDepth = clear_depth;
  if (clear_flags.z != 0) { imageStore(stencil_img, p, uvec4(uint(clear_flags.w))); }
  frag_color = clear_color;
}
"""
FRAGMENT_DEPTH_TO_IMAGE = """
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  if (p.x < 0) { discard; }  /* never: keeps image writes from llvmpipe's "opaque" tile skip */
  imageStore(depth_img, p, vec4(texelFetch(depth_tex, p, 0).r));
  frag_color = vec4(0.0);
}
"""
FRAGMENT_IMAGE_TO_DEPTH = """
void main() {
  ivec2 p = ivec2(gl_FragCoord.xy);
  gl_FragDepth = imageLoad(depth_img, p).x;
  frag_color = vec4(0.0);
}
"""

# The fragment's colour: the interpolated one, or (an attenuated scene pass) its alpha
# times the falloff of the spot in light slot 0 at the fragment's world position, with
# fragments outside the cone discarded before any stencil or depth work
# (``core.execution.spot_falloff``, in float32).
PLAIN_INPUT = "#define FRAG_INPUT AT_CENTRE(v_col)\n"
ATTENUATED_INPUT = SPOT_CONE + """
vec4 attenuated_input() {
  vec3 to_light = sp.l_vec[0].xyz - AT_CENTRE(v_wp);
  to_light /= max(length(to_light), 1e-12);
  float f = spot_cone(0, to_light);
  if (f <= 0.0) { discard; }
  vec4 c = AT_CENTRE(v_col);
  return vec4(c.rgb, c.a * f);
}
#define FRAG_INPUT attenuated_input()
"""

# The atomic path's early-depth variant (``atomic_early``): the GPU's own depth test,
# made before the fragment shader runs, throws away fragments surely behind what the
# target holds; the exact test stays in the shader. The hardware depth is moved toward
# the eye by EARLY_DEPTH_BIAS (far more than its float32 error against the exact depth,
# so no fragment that passes exactly is thrown away); the executor uses it only for
# LESS / LESS_EQUAL draws whose geometry lies inside [2 bias, 1 - 2 bias] in depth, so
# the moved clip planes cut nothing D3D keeps, and on llvmpipe only
# (``GPUDevice.early_depth``: the shader samples the depth it has attached).
EARLY_DEPTH_BIAS = 2.0 ** -14
EARLY_TESTS = "layout(early_fragment_tests) in;\n"


def early_defines(early: bool) -> str:
    """``EARLY_DEPTH_SHIFT(w)`` of the vertex shaders: the hardware depth moved by
    -EARLY_DEPTH_BIAS for the early-depth variant, nothing otherwise."""
    shift = f"gl_Position.z -= {2.0 * EARLY_DEPTH_BIAS!r} * (w)" if early else ""
    return f"#define EARLY_DEPTH_SHIFT(w) {shift}\n"


def writes_depth(info: gpu.types.GPUShaderCreateInfo, declare: bool = True) -> None:
    """Declare that the fragment shader writes ``gl_FragDepth`` with any value
    (``DriverCaps.depth_write_declared``). Blender 4.5+ declares ``depth_unchanged``
    unless told, which lets a GPU test the interpolated depth instead of the exact one
    written (undefined results); 4.2 has no such declaration."""
    if declare and hasattr(info, "depth_write"):
        info.depth_write("ANY")


_CONSTANTS = ("stencil_front", "stencil_back", "stencil_ref_masks", "depth_state", "raster_state", "blend_rgb", "blend_alpha")


def _geometry_info(fragment: str, images: tuple[tuple[int, str, str, str], ...],
                   samplers: tuple[tuple[int, str], ...] = (), blend: bool = False,
                   scene: str | None = None, state: str = DEFAULT_STATE,
                   attenuate: bool = False, lit: str | None = None,
                   textured: bool = False, early: bool = False,
                   declare_depth: bool = True, attributes: int = 0,
                   graph_textures: int = 0) -> gpu.types.GPUShaderCreateInfo:
    """Triangles given in clip space (``scene=None``: the device's ``draw``) or as
    world-space meshes transformed by the vertex shader ``scene``; ``lit``: the
    per-fragment shading (``lit_fragment_input``) of a lit pass, ``textured`` with the
    ``base_tex`` sampler; ``state`` defines the fragment shader's state switches
    (``state_defines``); ``early``: the early-depth variant (``EARLY_DEPTH_BIAS``)."""
    if scene is None:
        iface_name = "stencil_passes_iface"
    elif lit is not None:
        iface_name = "stencil_passes_shaded_iface" + (f"_ax{attributes}" if attributes else "")
    else:
        iface_name = "stencil_passes_lit_iface" if attenuate else "stencil_passes_scene_iface"
    iface = gpu.types.GPUStageInterfaceInfo(iface_name)
    iface.smooth("VEC4", "v_col")
    if attenuate or lit is not None:
        iface.smooth("VEC3", "v_wp")
    if lit is not None:
        iface.smooth("VEC3", "v_nrm")
        iface.smooth("VEC2", "v_uv")
        for i in range(attributes):
            iface.smooth("VEC4", f"v_ax{i}")
    if scene is None:
        iface.flat("INT", "v_tid")
        iface.flat("VEC2", "v_zbias")  # a D24 depth bias in code units (``fragment_depth``)
        iface.smooth("VEC2", "v_zlow")  # what float32 dropped of z and w - z
    iface.smooth("VEC2", "v_z")
    info = gpu.types.GPUShaderCreateInfo()
    for name in _CONSTANTS:
        info.push_constant("IVEC4", name)
    info.push_constant("VEC4", "ms_shift")
    if scene is not None:
        info.typedef_source(SCENE_PASS_STRUCT)
        info.uniform_buf(0, "ScenePass", "sp")
        info.vertex_in(0, "VEC3", "pos")
        info.vertex_in(1, "VEC3", "nrm")
        info.vertex_in(2, "VEC2", "uv")
        for i in range(attributes):
            info.vertex_in(3 + i, "VEC4", f"ax{i}")
    else:
        info.vertex_in(0, "VEC4", "pos")
        info.vertex_in(1, "VEC4", "col")
        info.vertex_in(2, "VEC4", "clip_a")
        info.vertex_in(3, "VEC4", "clip_b")
        info.vertex_in(4, "INT", "tid")
        info.vertex_in(5, "VEC4", "zc")
        info.vertex_in(6, "VEC2", "zlow")
    info.vertex_out(iface)
    for slot, fmt, kind, name in images:
        info.image(slot, fmt, kind, name, qualifiers={"READ", "WRITE"})
    for slot, name in samplers:
        info.sampler(slot, "FLOAT_2D", name)
    if textured:
        # The next free sampler slot (Blender 4.5 binds only contiguous slots).
        info.sampler(len(samplers), "FLOAT_2D", "base_tex")
    for i in range(graph_textures):
        info.sampler(len(samplers) + int(textured) + i, "FLOAT_2D", f"gtex{i}")
    info.fragment_out(0, "VEC4", "frag_color")
    if "gl_FragDepth" in fragment:
        writes_depth(info, declare_depth)
    vertex = scene if scene is not None else VERTEX
    info.vertex_source(early_defines(early) + vertex)
    # The triangle's index in its draw: an attribute for clip-space triangles, the
    # primitive id for (indexed) scene meshes.
    triangle_id = ("#define TRIANGLE_ID gl_PrimitiveID\n#define DEPTH_BIAS_CODES vec2(0.0)\n"
                   "#define DEPTH_LOW vec2(0.0)\n" if scene is not None
                   else "#define TRIANGLE_ID v_tid\n#define DEPTH_BIAS_CODES v_zbias\n#define DEPTH_LOW v_zlow\n")
    frag_input = lit if lit is not None else ATTENUATED_INPUT if attenuate else PLAIN_INPUT
    info.fragment_source((EARLY_TESTS if early else "") + triangle_id + COMMON + state + (BLEND if blend else "") + frag_input
                         + "#ifndef SP_PRE_INPUT\n#define SP_PRE_INPUT\n#endif\n" + fragment)
    return info


def _fullscreen_info(fragment: str, images: tuple[tuple[int, str, str, str], ...],
                     samplers: tuple[tuple[int, str], ...] = (), clear: bool = False,
                     declare_depth: bool = True) -> gpu.types.GPUShaderCreateInfo:
    info = gpu.types.GPUShaderCreateInfo()
    if clear:
        info.push_constant("VEC4", "clear_color")
        info.push_constant("FLOAT", "clear_depth")
        info.push_constant("IVEC4", "clear_flags")
    info.vertex_in(0, "VEC2", "pos")
    for slot, fmt, kind, name in images:
        info.image(slot, fmt, kind, name, qualifiers={"READ", "WRITE"})
    for slot, name in samplers:
        info.sampler(slot, "FLOAT_2D", name)
    info.fragment_out(0, "VEC4", "frag_color")
    if "gl_FragDepth" in fragment:
        writes_depth(info, declare_depth)
    info.vertex_source(FULLSCREEN_VERTEX)
    info.fragment_source(fragment)
    return info


class Shaders:
    """The compiled shaders of one GPU context and one ``DriverCaps.depth_write_declared``;
    made by ``shaders()`` after ``ensure_gpu()``."""

    def __init__(self, declare_depth: bool = True) -> None:
        self.declare_depth = declare_depth
        stencil = (0, "R32UI", "UINT_2D", "stencil_img")
        ordered_images = (
            stencil, (1, "R32F", "FLOAT_2D", "depth_img"), (2, "RGBA32F", "FLOAT_2D", "color_img"),
            (3, "R32UI", "UINT_2D", "next_img"), (4, "R32UI", "UINT_2D", "done_img"),
            (5, "R32UI", "UINT_2D", "count_img"),
        )
        self._images = {
            "hardware": ((stencil,), (), False),
            "atomic": ((stencil,), ((0, "depth_tex"),), False),
            "ordered": (ordered_images, (), True),
        }
        self._fragments = {"hardware": FRAGMENT_HARDWARE, "atomic": FRAGMENT_ATOMIC, "ordered": FRAGMENT_ORDERED}
        self.compiled = 0  # shaders compiled (tests: a redraw with no change compiles none)
        # paths[path]: the shaders of clip-space triangles; scene variants on demand.
        self.paths = {path: self._compile(path, None, DEFAULT_STATE) for path in self._fragments}
        self._generic: dict[tuple[str, str, bool], gpu.types.GPUShader] = {}
        self._scene: dict[tuple[str, tuple[str, ...] | None, int, str], gpu.types.GPUShader] = {}
        self.clear = gpu.shader.create_from_info(_fullscreen_info(FRAGMENT_CLEAR, (stencil,), clear=True,
                                                                  declare_depth=declare_depth))
        # An empty compute shader: gpu.compute.dispatch is the one call of the Python
        # API that issues a memory barrier (texture fetch + shader image access).
        self.barrier = gpu.shader.create_from_info(_barrier_info())
        self.depth_to_image = gpu.shader.create_from_info(_fullscreen_info(
            FRAGMENT_DEPTH_TO_IMAGE, ((0, "R32F", "FLOAT_2D", "depth_img"),), ((0, "depth_tex"),)
        ))
        self.image_to_depth = gpu.shader.create_from_info(_fullscreen_info(
            FRAGMENT_IMAGE_TO_DEPTH, ((0, "R32F", "FLOAT_2D", "depth_img"),), declare_depth=declare_depth
        ))


    def _compile(self, path: str, vertex: str | None, state: str = DEFAULT_STATE,
                 attenuate: bool = False, lit: str | None = None, textured: bool = False,
                 attributes: int = 0, graph_textures: int = 0) -> gpu.types.GPUShader:
        # "atomic_early": the atomic path's shader behind the early depth test.
        base = path.removesuffix("_early")
        images, samplers, blend = self._images[base]
        self.compiled += 1
        return gpu.shader.create_from_info(
            _geometry_info(self._fragments[base], images, samplers, blend=blend, scene=vertex, state=state,
                           attenuate=attenuate, lit=lit, textured=textured, early=path != base,
                           declare_depth=self.declare_depth, attributes=attributes,
                           graph_textures=graph_textures))

    def generic(self, path: str, color_format: str, msaa: bool = False) -> gpu.types.GPUShader:
        """The clip-space ``path`` shader for a render target of ``color_format``, with
        more than one sample per pixel if ``msaa``."""
        if color_format == "R32G32B32A32_FLOAT" and not msaa and path in self.paths:
            return self.paths[path]
        shader = self._generic.get((path, color_format, msaa))
        if shader is None:
            shader = self._generic[(path, color_format, msaa)] = self._compile(
                path, None, GENERIC_STATE + color_defines(color_format) + centre_define(msaa))
        return shader

    def scene(self, path: str, lights: tuple[str, ...] | None, clip_count: int,
              state: tuple[bool, bool, bool] | tuple[bool, bool, bool, str] | tuple[bool, bool, bool, str, bool],
              attenuate: bool = False,
              textured: bool = False, graph: Graph | None = None, ggx: bool = False) -> gpu.types.GPUShader:
        """The ``path`` shader for scene meshes shaded per fragment by lights of these
        kinds (None: unlit, one override colour) with ``clip_count`` clip planes and
        ``state`` = (stencil test on, one stencil desc for both faces, D24[, colour
        format[, MSAA]]) compiled in;
        ``attenuate``: an unlit pass whose alpha the spot in light slot 0 fades
        (``ATTENUATED_INPUT``); ``textured``: a lit pass sampling ``base_tex``;
        ``graph``: a lit pass whose material inputs are this material graph's (its
        attributes and textures bound as ``ax<i>`` and ``gtex<i>``). Compiled on first
        use, once per graph code (``Graph.key``)."""
        defines = state_defines(*state)
        textured = textured and lights is not None and graph is None
        graph = graph if lights is not None else None
        ggx = ggx and lights is not None
        key = (path, lights, int(clip_count), defines + ("attenuate" if attenuate else "") + ("tex" if textured else "")
               + (graph.key if graph is not None else "") + ("ggx" if ggx else ""))
        shader = self._scene.get(key)
        if shader is None:
            n_attr = len(graph.attributes) if graph is not None else 0
            code = pre_input(graph) + material_glsl(graph) if graph is not None else None
            lit = lit_fragment_input(lights, textured, code, ggx, graph is not None and graph.normal >= 0) \
                if lights is not None else None
            tangents = tuple(i for i, name in enumerate(graph.attributes) if name.startswith("tangent:")) \
                if graph is not None else ()
            shader = self._scene[key] = self._compile(
                path, scene_vertex_source(lights, clip_count, attenuate, n_attr, tangents), defines, attenuate, lit,
                textured, n_attr, len(graph.textures) if graph is not None else 0)
        return shader


def _barrier_info() -> gpu.types.GPUShaderCreateInfo:
    info = gpu.types.GPUShaderCreateInfo()
    info.local_group_size(1, 1, 1)
    info.compute_source("void main() {}")
    return info


_SHADERS: dict[tuple[str, bool], Shaders] = {}  # per GPU context (``runtime.gpu_context``) and declaration


def compiled_count() -> int:
    """Shaders compiled so far in every GPU context (tests: a redraw with no change
    compiles none)."""
    return sum(s.compiled for s in _SHADERS.values())


def shaders(declare_depth: bool = True) -> Shaders:
    """The compiled shaders of the current GPU context (a render engine's, or the one
    drawing windows): each context compiles its own; ``declare_depth``:
    ``DriverCaps.depth_write_declared``."""
    from .. import runtime

    key = (runtime.gpu_context, bool(declare_depth))
    found = _SHADERS.get(key)
    if found is None:
        found = _SHADERS[key] = Shaders(bool(declare_depth))
    return found


def free_shaders() -> None:
    """Drop the compiled shaders (unbound first: see ``context.gpu_state_guard``). With
    none compiled nothing touches the GPU (a machine without one must not)."""
    if not _SHADERS:
        return
    gpu.shader.unbind()
    _SHADERS.clear()
