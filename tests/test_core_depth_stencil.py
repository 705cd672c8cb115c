"""The D3D12 state model: enum values, defaults, vectorised test and ops, validation."""

from __future__ import annotations

import itertools

import d3d_rules as rules
import numpy as np
import pytest

from addon.core.depth_stencil import (
    ComparisonFunc,
    DepthStencilDesc,
    DepthStencilOpDesc,
    DepthWriteMask,
    StencilOp,
    apply_stencil_op,
    stencil_order_independent,
    stencil_test,
    untouched_where_zero,
)
from addon.core.raster import Blend, BlendDesc, BlendOp, CullMode, RasterizerDesc

VALUES = np.arange(256)
MASKS = (0x00, 0x01, 0x0F, 0x5A, 0xF0, 0xFF)


def test_enum_values_are_d3d12s():
    assert [f.value for f in ComparisonFunc] == list(range(1, 9))
    assert [f.name for f in ComparisonFunc] == [
        "NEVER", "LESS", "EQUAL", "LESS_EQUAL", "GREATER", "NOT_EQUAL", "GREATER_EQUAL", "ALWAYS"]
    assert [o.name for o in StencilOp] == [
        "KEEP", "ZERO", "REPLACE", "INCR_SAT", "DECR_SAT", "INVERT", "INCR", "DECR"]
    assert [o.value for o in StencilOp] == list(range(1, 9))
    assert (DepthWriteMask.ZERO, DepthWriteMask.ALL) == (0, 1)
    assert (Blend.ZERO, Blend.ONE, Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, Blend.DEST_ALPHA) == (1, 2, 5, 6, 7)
    assert (BlendOp.ADD, BlendOp.SUBTRACT, BlendOp.REV_SUBTRACT, BlendOp.MIN, BlendOp.MAX) == (1, 2, 3, 4, 5)
    assert (CullMode.NONE, CullMode.FRONT, CullMode.BACK) == (1, 2, 3)


def test_defaults_are_cd3dx12_defaults():
    d = DepthStencilDesc()
    assert d.depth_enable is True
    assert d.depth_write_mask == DepthWriteMask.ALL
    assert d.depth_func == ComparisonFunc.LESS
    assert d.stencil_enable is False
    assert (d.stencil_read_mask, d.stencil_write_mask) == (0xFF, 0xFF)
    for face in (d.front_face, d.back_face):
        assert (face.stencil_fail_op, face.stencil_depth_fail_op, face.stencil_pass_op) == (
            StencilOp.KEEP, StencilOp.KEEP, StencilOp.KEEP)
        assert face.stencil_func == ComparisonFunc.ALWAYS
    b = BlendDesc()
    assert (b.blend_enable, b.src_blend, b.dest_blend, b.blend_op, b.render_target_write_mask) == (
        False, Blend.ONE, Blend.ZERO, BlendOp.ADD, 0xF)
    r = RasterizerDesc()
    assert (r.cull_mode, r.front_counter_clockwise) == (CullMode.BACK, False)


@pytest.mark.parametrize("func", list(ComparisonFunc))
def test_stencil_test_matches_the_rule_for_every_value(func):
    for ref, mask in itertools.product((0, 1, 0x5A, 0x80, 0xFF), MASKS):
        got = stencil_test(ref, VALUES, mask, func)
        want = [rules.stencil_passes(ref, int(v), mask, int(func)) for v in VALUES]
        assert got.tolist() == want, (func.name, ref, mask)


@pytest.mark.parametrize("op", list(StencilOp))
def test_stencil_ops_match_the_rule_for_every_value(op):
    for ref, mask in itertools.product((0, 7, 0xA5, 0xFF), MASKS):
        got = apply_stencil_op(op, VALUES, ref, mask)
        assert got.dtype == np.uint8
        want = [rules.stencil_result(int(op), int(v), ref, mask) for v in VALUES]
        assert got.tolist() == want, (op.name, ref, mask)


def test_wrapping_and_saturation_edges():
    assert apply_stencil_op(StencilOp.INCR, [255], 0, 0xFF).tolist() == [0]
    assert apply_stencil_op(StencilOp.DECR, [0], 0, 0xFF).tolist() == [255]
    assert apply_stencil_op(StencilOp.INCR_SAT, [255], 0, 0xFF).tolist() == [255]
    assert apply_stencil_op(StencilOp.DECR_SAT, [0], 0, 0xFF).tolist() == [0]
    assert apply_stencil_op(StencilOp.INVERT, [0x0F], 0, 0xFF).tolist() == [0xF0]
    # Write mask: only the masked bits change.
    assert apply_stencil_op(StencilOp.REPLACE, [0b1010_1010], 0b0101_0101, 0x0F).tolist() == [0b1010_0101]


@pytest.mark.parametrize("bad", [
    dict(stencil_read_mask=256), dict(stencil_write_mask=-1), dict(depth_func=9),
    dict(depth_func=0), dict(depth_write_mask=2), dict(stencil_read_mask=1.5),
])
def test_desc_validation(bad):
    with pytest.raises(ValueError):
        DepthStencilDesc(**bad)


def test_op_desc_and_function_validation():
    with pytest.raises(ValueError):
        DepthStencilOpDesc(stencil_pass_op=9)
    with pytest.raises(ValueError):
        DepthStencilOpDesc(stencil_func=0)
    with pytest.raises(ValueError):
        stencil_test(256, VALUES, 0xFF, ComparisonFunc.EQUAL)
    with pytest.raises(ValueError):
        stencil_test(0, [300], 0xFF, ComparisonFunc.EQUAL)
    with pytest.raises(ValueError):
        apply_stencil_op(StencilOp.KEEP, VALUES, -1, 0xFF)
    with pytest.raises(ValueError):
        apply_stencil_op(StencilOp.KEEP, VALUES, 0, 0x100)
    with pytest.raises(ValueError):
        BlendDesc(render_target_write_mask=16)
    with pytest.raises(ValueError):
        BlendDesc(src_blend=42)


def _desc(func, fail=StencilOp.KEEP, dfail=StencilOp.KEEP, ok=StencilOp.KEEP, read=0xFF, write=0xFF):
    face = DepthStencilOpDesc(fail, dfail, ok, func)
    return DepthStencilDesc(True, DepthWriteMask.ZERO, ComparisonFunc.LESS, True, read, write, face, face)


def _brute_force_order_independent(desc, ref) -> bool:
    """Every order of three fragments (depth pass/fail mixed) from every start value."""
    face = desc.front_face
    for start in range(256):
        for kinds in itertools.product((True, False), repeat=3):
            outcomes = set()
            for order in itertools.permutations(kinds):
                v, passed = start, 0
                for depth_ok in order:
                    s_ok = rules.stencil_passes(ref, v, desc.stencil_read_mask, int(face.stencil_func))
                    op = face.stencil_fail_op if not s_ok else (
                        face.stencil_pass_op if depth_ok else face.stencil_depth_fail_op)
                    passed += s_ok and depth_ok
                    v = rules.stencil_result(int(op), v, ref, desc.stencil_write_mask)
                outcomes.add((v, passed))
            if len(outcomes) > 1:
                return False
    return True


@pytest.mark.parametrize("desc,ref,expected", [
    (_desc(ComparisonFunc.EQUAL, ok=StencilOp.INCR), 0, True),          # the shadow pattern
    (_desc(ComparisonFunc.ALWAYS, ok=StencilOp.REPLACE), 1, True),      # the mirror mark
    (_desc(ComparisonFunc.LESS, ok=StencilOp.INCR), 3, True),
    (_desc(ComparisonFunc.ALWAYS, ok=StencilOp.INCR), 0, True),         # counting commutes
    (_desc(ComparisonFunc.ALWAYS, dfail=StencilOp.ZERO, ok=StencilOp.REPLACE), 1, False),  # last wins
    (_desc(ComparisonFunc.EQUAL, dfail=StencilOp.INVERT, ok=StencilOp.INCR, write=0x0F), 5, False),
])
def test_order_independence_is_decided_correctly(desc, ref, expected):
    assert stencil_order_independent(desc, ref, (True,)) == expected
    assert _brute_force_order_independent(desc, ref) == expected


def _untouched_brute_force(desc, ref, writes_target):
    """The stored values every fragment kind leaves exactly as they were."""
    face = desc.front_face
    keep = []
    for v in range(256):
        same = True
        for depth_ok in (True, False):
            s_ok = rules.stencil_passes(ref, v, desc.stencil_read_mask, int(face.stencil_func))
            op = face.stencil_fail_op if not s_ok else (face.stencil_pass_op if depth_ok else face.stencil_depth_fail_op)
            if rules.stencil_result(int(op), v, ref, desc.stencil_write_mask) != v:
                same = False
            if writes_target and s_ok and depth_ok:
                same = False
        keep.append(same)
    return keep


@pytest.mark.parametrize("writes_target", [True, False])
def test_untouched_where_zero_masks_are_proofs_and_minimal(writes_target):
    rng = np.random.default_rng(5)
    found = 0
    for _ in range(60):
        ops = [StencilOp(int(rng.integers(1, 9))) for _ in range(3)]
        desc = _desc(ComparisonFunc(int(rng.integers(1, 9))), *ops, read=int(rng.choice(MASKS)),
                     write=int(rng.choice(MASKS)))
        ref = int(rng.integers(256))
        keep = _untouched_brute_force(desc, ref, writes_target)
        masks = untouched_where_zero(desc, ref, (True,), writes_target)
        valid = [all(keep[v] for v in range(256) if v & b == 0) for b in range(256)]
        for b in masks:
            assert valid[b], (desc, ref, b)
            # minimal: dropping any bit breaks the proof
            assert all(not valid[b & ~(1 << i)] for i in range(8) if b >> i & 1), (desc, ref, b)
        # complete: every valid mask contains one of those returned
        for b in range(256):
            if valid[b]:
                assert any(m & b == m for m in masks), (desc, ref, b)
        found += bool(masks)
    assert found > 5


def test_untouched_where_zero_on_the_mirror_passes():
    # Reflection: stencil EQUAL level 1 on the level bits, colour and depth written: a
    # pixel whose bit 0 is 0 cannot be level 1, so it is untouched.
    reflect = _desc(ComparisonFunc.EQUAL, read=0x0F)
    assert untouched_where_zero(reflect, 1) == (0x01,)
    # Level 0 passes everywhere the level is 0: no proof.
    assert untouched_where_zero(reflect, 0) == ()
    # Unmark (ALWAYS / ZERO on the receiver bits, no colour): untouched where both are 0.
    unmark = _desc(ComparisonFunc.ALWAYS, ok=StencilOp.ZERO, write=0xC0)
    assert untouched_where_zero(unmark, 0, writes_target=False) == (0xC0,)
