"""Every pipeline state the sequences use, in one named table (the way bgfx's stencil
example lists its render states): what each pass asks of D3D12's output merger, readable
next to the book. ``passes`` builds its passes from these; what varies per pass (the
winding of a reflected world, the cull mode of a teaching option, a depth bias, a
shadow's stencil bits) is applied with ``oriented`` and ``with_stencil``. A test pins
every field of every entry.

Stencil layout of the improved sequences: bits 0-3 (``LEVEL_MASK``) count mirror levels,
bit 6 (``RECEIVER_BIT``) marks a shadow receiver's visible pixels, bit 7
(``SHADOWED_BIT``) a pixel darkened once already.
"""

from __future__ import annotations

from dataclasses import replace

from .depth_stencil import ComparisonFunc, DepthStencilDesc, DepthStencilOpDesc, DepthWriteMask, StencilOp
from .raster import Blend, BlendDesc, BlendOp, CullMode, PipelineState, RasterizerDesc

__all__ = [
    "BOOK_DRAW_STENCIL_REFLECTIONS",
    "BOOK_MARK_STENCIL_MIRRORS",
    "BOOK_OPAQUE",
    "BOOK_SHADOW",
    "BOOK_TRANSPARENT",
    "HOLDOUT",
    "LEVEL_MASK",
    "MARK_MIRROR",
    "MARK_STENCIL",
    "MIRROR_BACK",
    "MIRROR_SURFACE",
    "MIRROR_SURFACE_ADD",
    "MIRROR_TINT",
    "MIRROR_UNWIND",
    "OPAQUE",
    "RECEIVER_BIT",
    "REFLECT",
    "RESET_MIRROR_DEPTH",
    "SHADOWED_BIT",
    "SHADOW_EQUAL0_INCR",
    "SHADOW_MARK_RECEIVER",
    "SHADOW_ONCE",
    "SHADOW_REMOVE_LIGHT",
    "SHADOW_UNMARK",
    "SKY",
    "SKY_IN_MIRROR",
    "SUBTRACT_LIGHT",
    "TABLE",
    "TRANSPARENT",
    "TRANSPARENT_IN_MIRROR",
    "oriented",
    "pipeline_state",
    "stencil_ops",
    "with_stencil",
]

LEVEL_MASK = 0x0F
RECEIVER_BIT = 0x40
SHADOWED_BIT = 0x80


def stencil_ops(func: ComparisonFunc, pass_op: StencilOp = StencilOp.KEEP) -> DepthStencilOpDesc:
    """One face's stencil description: ``func``, ``pass_op`` when both tests pass, KEEP
    otherwise."""
    return DepthStencilOpDesc(StencilOp.KEEP, StencilOp.KEEP, pass_op, func)


def pipeline_state(
    *,
    depth_enable: bool = True,
    depth_write: bool = True,
    depth_func: ComparisonFunc = ComparisonFunc.LESS,
    stencil: DepthStencilOpDesc | None = None,
    read_mask: int = 0xFF,
    write_mask: int = 0xFF,
    blend: BlendDesc | None = None,
    reflected: bool = False,
    cull: CullMode = CullMode.BACK,
    bias: tuple[int, float, float] | None = None,
) -> PipelineState:
    """A state with both faces alike (``stencil`` None: no stencil test), Blender's
    counter-clockwise front faces (``reflected``: clockwise, a mirrored world) and D3D12's
    defaults elsewhere; ``bias`` = (DepthBias, DepthBiasClamp, SlopeScaledDepthBias)."""
    face = stencil or DepthStencilOpDesc()
    return PipelineState(
        DepthStencilDesc(depth_enable, DepthWriteMask.ALL if depth_write else DepthWriteMask.ZERO, depth_func,
                         stencil is not None, read_mask, write_mask, face, face),
        blend or BlendDesc(),
        RasterizerDesc(cull, front_counter_clockwise=not reflected, depth_bias=bias[0] if bias else 0,
                       depth_bias_clamp=bias[1] if bias else 0.0, slope_scaled_depth_bias=bias[2] if bias else 0.0),
    )


def oriented(state: PipelineState, *, reflected: bool | None = None, cull: CullMode | None = None,
             bias: tuple[int, float, float] | None = None) -> PipelineState:
    """``state`` drawn in a mirrored world (``reflected``: clockwise front faces), with
    another cull mode, or with a depth bias."""
    rs = state.rasterizer
    return replace(state, rasterizer=replace(
        rs,
        cull_mode=rs.cull_mode if cull is None else cull,
        front_counter_clockwise=rs.front_counter_clockwise if reflected is None else not reflected,
        depth_bias=bias[0] if bias else rs.depth_bias,
        depth_bias_clamp=bias[1] if bias else rs.depth_bias_clamp,
        slope_scaled_depth_bias=bias[2] if bias else rs.slope_scaled_depth_bias))


def with_stencil(state: PipelineState, *, read_mask: int | None = None, write_mask: int | None = None,
                 pass_op: StencilOp | None = None, enable: bool | None = None) -> PipelineState:
    """``state`` with other stencil masks, pass op (both faces) or test switch."""
    ds = state.depth_stencil
    front, back = ds.front_face, ds.back_face
    if enable is False:  # no test: D3D12's default faces (never read)
        front = back = DepthStencilOpDesc()
    if pass_op is not None:
        front, back = replace(front, stencil_pass_op=pass_op), replace(back, stencil_pass_op=pass_op)
    return replace(state, depth_stencil=replace(
        ds, stencil_enable=ds.stencil_enable if enable is None else enable,
        stencil_read_mask=ds.stencil_read_mask if read_mask is None else read_mask,
        stencil_write_mask=ds.stencil_write_mask if write_mask is None else write_mask,
        front_face=front, back_face=back))


F, Op = ComparisonFunc, StencilOp
SUBTRACT_LIGHT = BlendDesc(True, Blend.ONE, Blend.ONE, BlendOp.REV_SUBTRACT, 0xF, Blend.ZERO, Blend.ONE, BlendOp.ADD)
BOOK_BLEND = BlendDesc(True, Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, BlendOp.ADD, 0xF, Blend.ONE, Blend.ZERO, BlendOp.ADD)

# -- the improved sequences ------------------------------------------------------------------
# The scene drawn normally: depth LESS and writes, stencil untouched.
OPAQUE = pipeline_state()
# A mirror's visible pixels at the current level: level -> level + 1 (EQUAL / INCR on the
# level bits), depth tested LESS, nothing written but the stencil; one-sided: back culled.
MARK_MIRROR = pipeline_state(depth_write=False, stencil=stencil_ops(F.EQUAL, Op.INCR), read_mask=LEVEL_MASK,
                             write_mask=LEVEL_MASK, blend=BlendDesc.no_color(), cull=CullMode.BACK)
# Inside a marked mirror: the world behind it goes (colour cleared, depth to far).
RESET_MIRROR_DEPTH = pipeline_state(depth_func=F.ALWAYS, stencil=stencil_ops(F.EQUAL), read_mask=LEVEL_MASK,
                                    cull=CullMode.NONE)
# The mirror's world reflected where the level matches (winding per ``oriented``).
REFLECT = pipeline_state(stencil=stencil_ops(F.EQUAL), read_mask=LEVEL_MASK)
# The mirror surface blended over its reflection; its depth written back (the mark proved
# it visible), both sides.
MIRROR_SURFACE = pipeline_state(depth_func=F.ALWAYS, stencil=stencil_ops(F.EQUAL), read_mask=LEVEL_MASK,
                                blend=BlendDesc.alpha_blend(), cull=CullMode.NONE)
# A mirror shaded from its material: its reflection first multiplied by the Fresnel
# reflectance (RGB dst · src: ZERO / SRC_COLOR, alpha kept), then its surface added with
# its alpha, 1 − the reflectance (SRC_ALPHA / ONE); depth as MIRROR_SURFACE.
MIRROR_TINT = pipeline_state(depth_func=F.ALWAYS, depth_write=False, stencil=stencil_ops(F.EQUAL),
                             read_mask=LEVEL_MASK, cull=CullMode.NONE,
                             blend=BlendDesc(True, Blend.ZERO, Blend.SRC_COLOR, BlendOp.ADD, 0xF,
                                             Blend.ZERO, Blend.ONE, BlendOp.ADD))
MIRROR_SURFACE_ADD = pipeline_state(depth_func=F.ALWAYS, stencil=stencil_ops(F.EQUAL), read_mask=LEVEL_MASK,
                                    cull=CullMode.NONE,
                                    blend=BlendDesc(True, Blend.SRC_ALPHA, Blend.ONE, BlendOp.ADD, 0xF,
                                                    Blend.ZERO, Blend.ONE, BlendOp.ADD))
# A world that varies across the sky, behind everything: no depth test or write (what
# is drawn later covers it), both sides; in a mirror where its level is marked.
SKY = pipeline_state(depth_func=F.ALWAYS, depth_write=False, cull=CullMode.NONE)
SKY_IN_MIRROR = pipeline_state(depth_func=F.ALWAYS, depth_write=False, stencil=stencil_ops(F.EQUAL),
                               read_mask=LEVEL_MASK, cull=CullMode.NONE)
# The level back down (EQUAL / DECR), stencil only, no depth test.
MIRROR_UNWIND = pipeline_state(depth_enable=False, depth_write=False, stencil=stencil_ops(F.EQUAL, Op.DECR),
                               read_mask=LEVEL_MASK, write_mask=LEVEL_MASK, blend=BlendDesc.no_color(),
                               cull=CullMode.NONE)
# A mirror seen from behind: an opaque surface at its level.
MIRROR_BACK = pipeline_state(stencil=stencil_ops(F.EQUAL), read_mask=LEVEL_MASK, cull=CullMode.NONE)
# A receiver's visible pixels at this level get the receiver bit (REPLACE with ref =
# RECEIVER_BIT | level, writing the receiver and shadowed bits): depth LESS_EQUAL.
SHADOW_MARK_RECEIVER = pipeline_state(depth_write=False, depth_func=F.LESS_EQUAL,
                                      stencil=stencil_ops(F.EQUAL, Op.REPLACE),
                                      read_mask=LEVEL_MASK, write_mask=RECEIVER_BIT | SHADOWED_BIT,
                                      blend=BlendDesc.no_color())
# The textbook planar shadow: EQUAL 0 / INCR over the whole stencil, blended once.
SHADOW_EQUAL0_INCR = pipeline_state(depth_write=False, stencil=stencil_ops(F.EQUAL, Op.INCR),
                                    blend=BlendDesc.alpha_blend(), cull=CullMode.NONE)
# The same idea on one bit: where the receiver is marked and not yet darkened, darken
# and set the shadowed bit (EQUAL / INVERT on SHADOWED_BIT).
SHADOW_ONCE = pipeline_state(depth_write=False, stencil=stencil_ops(F.EQUAL, Op.INVERT),
                             read_mask=RECEIVER_BIT | SHADOWED_BIT | LEVEL_MASK, write_mask=SHADOWED_BIT,
                             blend=BlendDesc.alpha_blend(), cull=CullMode.NONE)
# Light Removed: each shadowed receiver pixel once more, lit by the light alone,
# subtracted (dst - src).
SHADOW_REMOVE_LIGHT = pipeline_state(depth_write=False, depth_func=F.LESS_EQUAL, stencil=stencil_ops(F.EQUAL),
                                     read_mask=RECEIVER_BIT | SHADOWED_BIT | LEVEL_MASK, blend=SUBTRACT_LIGHT)
# Both shadow bits cleared again (ALWAYS / ZERO on them), no depth test.
SHADOW_UNMARK = pipeline_state(depth_enable=False, depth_write=False, stencil=stencil_ops(F.ALWAYS, Op.ZERO),
                               write_mask=RECEIVER_BIT | SHADOWED_BIT, blend=BlendDesc.no_color(),
                               cull=CullMode.NONE)
# Alpha < 1, back to front over everything: depth LESS_EQUAL, no depth writes.
TRANSPARENT = pipeline_state(depth_write=False, depth_func=F.LESS_EQUAL, blend=BlendDesc.alpha_blend())
# The same inside a mirror: only where the stencil level is the mirror's (EQUAL ref).
TRANSPARENT_IN_MIRROR = pipeline_state(depth_write=False, depth_func=F.LESS_EQUAL, stencil=stencil_ops(F.EQUAL),
                                       read_mask=LEVEL_MASK, blend=BlendDesc.alpha_blend())
# Holdout: colour (0, 0, 0, 0) where the holdout surface is nearest, both sides.
HOLDOUT = pipeline_state(depth_write=False, depth_func=F.LESS_EQUAL, cull=CullMode.NONE)
# Visible pixels of some geometry get the stencil ref (ALWAYS / REPLACE), no colour.
MARK_STENCIL = pipeline_state(depth_write=False, stencil=stencil_ops(F.ALWAYS, Op.REPLACE),
                              blend=BlendDesc.no_color())

# -- the book's five PSOs (StencilApp.cpp, Luna ch. 11), in Blender's winding --------------
BOOK_OPAQUE = pipeline_state(cull=CullMode.BACK)  # mPSOs["opaque"]
BOOK_TRANSPARENT = pipeline_state(blend=BOOK_BLEND, cull=CullMode.BACK)  # mPSOs["transparent"]: the mirror
BOOK_MARK_STENCIL_MIRRORS = pipeline_state(depth_write=False, stencil=stencil_ops(F.ALWAYS, Op.REPLACE),
                                           blend=BlendDesc.no_color(), cull=CullMode.BACK)  # ["markStencilMirrors"]
BOOK_DRAW_STENCIL_REFLECTIONS = pipeline_state(stencil=stencil_ops(F.EQUAL), reflected=True,
                                               cull=CullMode.BACK)  # mPSOs["drawStencilReflections"]
BOOK_SHADOW = pipeline_state(stencil=stencil_ops(F.EQUAL, Op.INCR), blend=BOOK_BLEND,
                             cull=CullMode.BACK)  # mPSOs["shadow"]

TABLE: dict[str, PipelineState] = {name: value for name, value in globals().items()
                                   if isinstance(value, PipelineState) and name.isupper()}
