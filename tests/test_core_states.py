"""The state table (addon.core.states): every named pipeline state pinned field by field,
from the book's text and DESIGN §1/§2, written out independently of the table."""

from __future__ import annotations

import pytest

from addon.core import states
from addon.core.depth_stencil import ComparisonFunc as F
from addon.core.depth_stencil import StencilOp as Op
from addon.core.raster import Blend as B
from addon.core.raster import CullMode as C

L, R, S = 0x0F, 0x40, 0x80  # level bits, receiver bit, shadowed bit
NO_COLOR = (False, 0)  # (blend enabled, render-target write mask)
ALPHA = (True, 0xF, B.SRC_ALPHA, B.INV_SRC_ALPHA)
OPAQUE = (False, 0xF)
# name: depth (enable, write, func), stencil (enable, read, write, fail, depth fail, pass,
# func) for both faces, blend, cull, front counter-clockwise
EXPECTED = {
    "OPAQUE": ((True, 1, F.LESS), (False,), OPAQUE, C.BACK, True),
    "MARK_MIRROR": ((True, 0, F.LESS), (True, L, L, Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL), NO_COLOR, C.BACK, True),
    "RESET_MIRROR_DEPTH": ((True, 1, F.ALWAYS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), OPAQUE, C.NONE,
                           True),
    "REFLECT": ((True, 1, F.LESS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), OPAQUE, C.BACK, True),
    "MIRROR_SURFACE": ((True, 1, F.ALWAYS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), ALPHA, C.NONE, True),
    # From Material: the reflection times the reflectance (dst · src), the surface added.
    "MIRROR_TINT": ((True, 0, F.ALWAYS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL),
                    (True, 0xF, B.ZERO, B.SRC_COLOR), C.NONE, True),
    "MIRROR_SURFACE_ADD": ((True, 1, F.ALWAYS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL),
                           (True, 0xF, B.SRC_ALPHA, B.ONE), C.NONE, True),
    # A textured world's sky: behind everything (no depth test or write), in a mirror at its level.
    "SKY": ((True, 0, F.ALWAYS), (False,), OPAQUE, C.NONE, True),
    "SKY_IN_MIRROR": ((True, 0, F.ALWAYS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), OPAQUE, C.NONE,
                      True),
    "MIRROR_UNWIND": ((False, 0, F.LESS), (True, L, L, Op.KEEP, Op.KEEP, Op.DECR, F.EQUAL), NO_COLOR, C.NONE, True),
    "MIRROR_BACK": ((True, 1, F.LESS), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), OPAQUE, C.NONE, True),
    "SHADOW_MARK_RECEIVER": ((True, 0, F.LESS_EQUAL), (True, L, R | S, Op.KEEP, Op.KEEP, Op.REPLACE, F.EQUAL),
                             NO_COLOR, C.BACK, True),
    "SHADOW_EQUAL0_INCR": ((True, 0, F.LESS), (True, 0xFF, 0xFF, Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL), ALPHA, C.NONE,
                           True),
    "SHADOW_ONCE": ((True, 0, F.LESS), (True, R | S | L, S, Op.KEEP, Op.KEEP, Op.INVERT, F.EQUAL), ALPHA, C.NONE, True),
    "SHADOW_REMOVE_LIGHT": ((True, 0, F.LESS_EQUAL), (True, R | S | L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL),
                            (True, 0xF, B.ONE, B.ONE), C.BACK, True),
    "SHADOW_UNMARK": ((False, 0, F.LESS), (True, 0xFF, R | S, Op.KEEP, Op.KEEP, Op.ZERO, F.ALWAYS), NO_COLOR, C.NONE,
                      True),
    "TRANSPARENT": ((True, 0, F.LESS_EQUAL), (False,), ALPHA, C.BACK, True),
    "TRANSPARENT_IN_MIRROR": ((True, 0, F.LESS_EQUAL), (True, L, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL), ALPHA,
                              C.BACK, True),
    "HOLDOUT": ((True, 0, F.LESS_EQUAL), (False,), OPAQUE, C.NONE, True),
    "MARK_STENCIL": ((True, 0, F.LESS), (True, 0xFF, 0xFF, Op.KEEP, Op.KEEP, Op.REPLACE, F.ALWAYS), NO_COLOR, C.BACK,
                     True),
    # The book's five (StencilApp.cpp), counter-clockwise front faces as Blender's meshes.
    "BOOK_OPAQUE": ((True, 1, F.LESS), (False,), OPAQUE, C.BACK, True),
    "BOOK_TRANSPARENT": ((True, 1, F.LESS), (False,), ALPHA, C.BACK, True),
    "BOOK_MARK_STENCIL_MIRRORS": ((True, 0, F.LESS), (True, 0xFF, 0xFF, Op.KEEP, Op.KEEP, Op.REPLACE, F.ALWAYS),
                                  NO_COLOR, C.BACK, True),
    "BOOK_DRAW_STENCIL_REFLECTIONS": ((True, 1, F.LESS), (True, 0xFF, 0xFF, Op.KEEP, Op.KEEP, Op.KEEP, F.EQUAL),
                                      OPAQUE, C.BACK, False),
    "BOOK_SHADOW": ((True, 1, F.LESS), (True, 0xFF, 0xFF, Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL), ALPHA, C.BACK, True),
}


def test_the_table_holds_exactly_the_pinned_states():
    assert set(states.TABLE) == set(EXPECTED)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_state_fields(name):
    state = states.TABLE[name]
    (d_enable, d_write, d_func), stencil, blend, cull, ccw = EXPECTED[name]
    ds, bl, rs = state.depth_stencil, state.blend, state.rasterizer
    assert (ds.depth_enable, int(ds.depth_write_mask), ds.depth_func) == (d_enable, d_write, d_func)
    assert ds.stencil_enable == stencil[0]
    if stencil[0]:
        read, write, fail, dfail, passed, func = stencil[1:]
        assert (ds.stencil_read_mask, ds.stencil_write_mask) == (read, write)
        for face in (ds.front_face, ds.back_face):
            assert (face.stencil_fail_op, face.stencil_depth_fail_op, face.stencil_pass_op, face.stencil_func) == (
                fail, dfail, passed, func)
    assert (bl.blend_enable, bl.render_target_write_mask) == blend[:2]
    if len(blend) > 2:
        assert (bl.src_blend, bl.dest_blend) == blend[2:]
    assert (rs.cull_mode, rs.front_counter_clockwise) == (cull, ccw)
    assert (rs.depth_bias, rs.slope_scaled_depth_bias) == (0, 0.0)


def test_variations_change_only_what_they_name():
    reflected = states.oriented(states.MARK_MIRROR, reflected=True, cull=C.NONE)
    assert reflected.depth_stencil == states.MARK_MIRROR.depth_stencil and reflected.blend == states.MARK_MIRROR.blend
    assert (reflected.rasterizer.cull_mode, reflected.rasterizer.front_counter_clockwise) == (C.NONE, False)
    biased = states.oriented(states.SHADOW_ONCE, bias=(-8, 0.0, -1.0))
    assert (biased.rasterizer.depth_bias, biased.rasterizer.slope_scaled_depth_bias) == (-8, -1.0)
    masked = states.with_stencil(states.SHADOW_ONCE, read_mask=S | L, write_mask=0, pass_op=Op.KEEP)
    ds = masked.depth_stencil
    assert (ds.stencil_read_mask, ds.stencil_write_mask, ds.front_face.stencil_pass_op) == (S | L, 0, Op.KEEP)
    off = states.with_stencil(states.REFLECT, enable=False)
    assert not off.depth_stencil.stencil_enable and off.depth_stencil.front_face.stencil_func == F.ALWAYS
