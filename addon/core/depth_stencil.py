"""The Direct3D 12 depth/stencil state model and its per-fragment arithmetic.

Enum values are D3D12's (``D3D12_COMPARISON_FUNC``, ``D3D12_STENCIL_OP``,
``D3D12_DEPTH_WRITE_MASK``); the dataclass defaults equal
``CD3DX12_DEPTH_STENCIL_DESC(D3D12_DEFAULT)``. Stencil values are integers 0..255.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from functools import lru_cache
from typing import TypeVar

import numpy as np
import numpy.typing as npt

__all__ = [
    "ComparisonFunc",
    "DepthStencilDesc",
    "DepthStencilOpDesc",
    "DepthWriteMask",
    "StencilOp",
    "apply_stencil_op",
    "check_byte",
    "compare",
    "stencil_order_independent",
    "stencil_test",
    "untouched_where_zero",
]

UInt8Array = npt.NDArray[np.uint8]
BoolArray = npt.NDArray[np.bool_]


class ComparisonFunc(IntEnum):
    NEVER = 1
    LESS = 2
    EQUAL = 3
    LESS_EQUAL = 4
    GREATER = 5
    NOT_EQUAL = 6
    GREATER_EQUAL = 7
    ALWAYS = 8


class StencilOp(IntEnum):
    KEEP = 1
    ZERO = 2
    REPLACE = 3
    INCR_SAT = 4
    DECR_SAT = 5
    INVERT = 6
    INCR = 7
    DECR = 8


class DepthWriteMask(IntEnum):
    ZERO = 0
    ALL = 1


E = TypeVar("E", bound=IntEnum)


def as_enum(enum: type[E], value: object, what: str) -> E:
    """``value`` as a member of ``enum``; ValueError naming ``what`` otherwise."""
    try:
        return enum(value)  # type: ignore[arg-type]  # value is checked right here
    except (ValueError, TypeError):
        allowed = ", ".join(f"{m.name}={m.value}" for m in enum)
        raise ValueError(f"{what}: {value!r} is not a {enum.__name__} ({allowed})") from None


def check_byte(value: object, what: str) -> int:
    """``value`` as an int in 0..255 (stencil values, refs and masks); ValueError otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{what} must be an integer 0..255, got {value!r}")
    if not 0 <= int(value) <= 255:
        raise ValueError(f"{what} must be in 0..255, got {int(value)}")
    return int(value)


@dataclass(frozen=True)
class DepthStencilOpDesc:
    """``D3D12_DEPTH_STENCILOP_DESC``: what one face does with the stencil."""

    stencil_fail_op: StencilOp = StencilOp.KEEP
    stencil_depth_fail_op: StencilOp = StencilOp.KEEP
    stencil_pass_op: StencilOp = StencilOp.KEEP
    stencil_func: ComparisonFunc = ComparisonFunc.ALWAYS

    def __post_init__(self) -> None:
        for name in ("stencil_fail_op", "stencil_depth_fail_op", "stencil_pass_op"):
            object.__setattr__(self, name, as_enum(StencilOp, getattr(self, name), name))
        object.__setattr__(
            self, "stencil_func", as_enum(ComparisonFunc, self.stencil_func, "stencil_func")
        )

    @property
    def writes(self) -> bool:
        """True when some outcome can change the stencil value."""
        return any(
            op != StencilOp.KEEP
            for op in (self.stencil_fail_op, self.stencil_depth_fail_op, self.stencil_pass_op)
        )


@dataclass(frozen=True)
class DepthStencilDesc:
    """``D3D12_DEPTH_STENCIL_DESC``; defaults are D3D12's."""

    depth_enable: bool = True
    depth_write_mask: DepthWriteMask = DepthWriteMask.ALL
    depth_func: ComparisonFunc = ComparisonFunc.LESS
    stencil_enable: bool = False
    stencil_read_mask: int = 0xFF
    stencil_write_mask: int = 0xFF
    front_face: DepthStencilOpDesc = field(default_factory=DepthStencilOpDesc)
    back_face: DepthStencilOpDesc = field(default_factory=DepthStencilOpDesc)

    def __post_init__(self) -> None:
        object.__setattr__(self, "depth_enable", bool(self.depth_enable))
        object.__setattr__(self, "stencil_enable", bool(self.stencil_enable))
        object.__setattr__(
            self,
            "depth_write_mask",
            as_enum(DepthWriteMask, self.depth_write_mask, "depth_write_mask"),
        )
        object.__setattr__(
            self, "depth_func", as_enum(ComparisonFunc, self.depth_func, "depth_func")
        )
        check_byte(self.stencil_read_mask, "stencil_read_mask")
        check_byte(self.stencil_write_mask, "stencil_write_mask")
        for name in ("front_face", "back_face"):
            if not isinstance(getattr(self, name), DepthStencilOpDesc):
                raise ValueError(f"{name} must be a DepthStencilOpDesc")

    @property
    def writes_depth(self) -> bool:
        return self.depth_enable and self.depth_write_mask == DepthWriteMask.ALL

    @property
    def writes_stencil(self) -> bool:
        return (
            self.stencil_enable
            and self.stencil_write_mask != 0
            and (self.front_face.writes or self.back_face.writes)
        )


def compare(func: ComparisonFunc | int, lhs: npt.ArrayLike, rhs: npt.ArrayLike) -> BoolArray:
    """``lhs FUNC rhs`` elementwise (the left operand is the incoming/reference value)."""
    f = as_enum(ComparisonFunc, func, "comparison func")
    a = np.asarray(lhs)
    b = np.asarray(rhs)
    shape = np.broadcast_shapes(a.shape, b.shape)
    if f == ComparisonFunc.NEVER:
        return np.zeros(shape, dtype=bool)
    if f == ComparisonFunc.ALWAYS:
        return np.ones(shape, dtype=bool)
    ufuncs: dict[ComparisonFunc, np.ufunc] = {
        ComparisonFunc.LESS: np.less,
        ComparisonFunc.EQUAL: np.equal,
        ComparisonFunc.LESS_EQUAL: np.less_equal,
        ComparisonFunc.GREATER: np.greater,
        ComparisonFunc.NOT_EQUAL: np.not_equal,
        ComparisonFunc.GREATER_EQUAL: np.greater_equal,
    }
    result = ufuncs[f](a, b)
    return np.asarray(result, dtype=bool)


def stencil_test(
    ref: int, value: npt.ArrayLike, read_mask: int, func: ComparisonFunc | int
) -> BoolArray:
    """``(ref & read_mask) FUNC (value & read_mask)`` for every stored ``value`` (0..255)."""
    r = check_byte(ref, "stencil ref")
    m = check_byte(read_mask, "stencil read mask")
    v = np.asarray(value)
    if v.size and (v.min() < 0 or v.max() > 255):
        raise ValueError("stencil values must be in 0..255")
    return compare(func, np.int32(r & m), v.astype(np.int32) & m)


@lru_cache(maxsize=256)
def stencil_op_table(ref: int) -> UInt8Array:
    """The one table of D3D12_STENCIL_OP results: ``table[op, value]`` (op by its enum
    value, 0 unused; value 0..255) before the write mask, for stencil ref ``ref``. The
    reference device looks every stencil write up here; the GPU shaders name the same
    enum values (``gpu.shaders.enum_defines``)."""
    r = check_byte(ref, "stencil ref")
    v = np.arange(256, dtype=np.int32)
    table = np.zeros((max(StencilOp) + 1, 256), dtype=np.uint8)
    table[StencilOp.KEEP] = v
    table[StencilOp.ZERO] = 0
    table[StencilOp.REPLACE] = r
    table[StencilOp.INCR_SAT] = np.minimum(v + 1, 255)
    table[StencilOp.DECR_SAT] = np.maximum(v - 1, 0)
    table[StencilOp.INVERT] = ~v & 0xFF
    table[StencilOp.INCR] = (v + 1) & 0xFF
    table[StencilOp.DECR] = (v - 1) & 0xFF
    table.flags.writeable = False
    return table


def apply_stencil_op(
    op: StencilOp | int | npt.ArrayLike, value: npt.ArrayLike, ref: int, write_mask: int
) -> UInt8Array:
    """The stencil value written back: ``(old & ~write_mask) | (result & write_mask)``;
    ``op`` one ``StencilOp`` or one per value (an integer array of enum values)."""
    m = check_byte(write_mask, "stencil write mask")
    if np.ndim(op) == 0:
        ops: npt.NDArray[np.int64] | int = int(as_enum(StencilOp, op, "stencil op"))
    else:
        ops = np.asarray(op, dtype=np.int64)
    old = np.asarray(value)
    if old.size and (old.min() < 0 or old.max() > 255):
        raise ValueError("stencil values must be in 0..255")
    v = old.astype(np.int64)
    result = stencil_op_table(ref)[ops, v].astype(np.int64)
    return np.asarray((v & ~m & 0xFF) | (result & m), dtype=np.uint8)


@lru_cache(maxsize=512)
def stencil_order_independent(
    desc: DepthStencilDesc, ref: int, faces: tuple[bool, ...] = (True, False)
) -> bool:
    """True when the fragments of one draw may meet the stencil in any order.

    Each fragment is one of four kinds (front/back face x depth pass/fail); a kind maps
    the stored stencil value to a new one and passes or fails. If every pair of kinds
    commutes as maps of all 256 values and their pass counts do not depend on the order,
    then so does any sequence of fragments (adjacent swaps generate every order). With
    depth writes off and one colour for the whole draw, such a draw can then be executed
    with atomics in whatever order the hardware picks and still give D3D's result.
    ``faces`` lists the facings that can occur (True = front). Cached: a sequence asks
    the same few questions every frame (descs are frozen, hence hashable).
    """
    kinds = [(new, (s_pass & depth_pass).astype(np.int32))
             for new, s_pass, depth_pass in _fragment_kinds(desc, ref, faces, (True, False))]
    for f_a, pass_a in kinds:
        for f_b, pass_b in kinds:
            if not np.array_equal(f_b[f_a], f_a[f_b]):
                return False
            if not np.array_equal(pass_a + pass_b[f_a], pass_b + pass_a[f_b]):
                return False
    return True


def _fragment_kinds(desc: DepthStencilDesc, ref: int, faces: tuple[bool, ...],
                    depth_outcomes: tuple[bool, ...]) -> list[tuple[npt.NDArray[np.int32], BoolArray, bool]]:
    """For each facing x depth outcome: the new stencil of each of the 256 stored values,
    whether the stencil test passes for it, and the depth outcome."""
    values = np.arange(256, dtype=np.int32)
    kinds = []
    for front in faces:
        face = desc.front_face if front else desc.back_face
        for depth_pass in depth_outcomes:
            if desc.stencil_enable:
                s_pass = stencil_test(ref, values, desc.stencil_read_mask, face.stencil_func)
                ops = np.where(
                    ~s_pass,
                    int(face.stencil_fail_op),
                    int(face.stencil_pass_op if depth_pass else face.stencil_depth_fail_op),
                )
                new = values.copy()
                for op in StencilOp:
                    sel = ops == op
                    new[sel] = apply_stencil_op(op, values[sel], ref, desc.stencil_write_mask)
            else:
                s_pass = np.ones(256, dtype=bool)
                new = values.copy()
            kinds.append((new, s_pass, depth_pass))
    return kinds


@lru_cache(maxsize=512)
def untouched_where_zero(
    desc: DepthStencilDesc, ref: int, faces: tuple[bool, ...] = (True, False), writes_target: bool = True
) -> tuple[int, ...]:
    """The bit masks ``B`` such that the draw leaves every pixel whose stored stencil
    has ``value & B == 0`` exactly as it was, whatever its depth test does there.

    A pixel is untouched when, for each facing in ``faces`` and each depth outcome, the
    stencil op maps its value to itself and, if ``writes_target`` (the draw writes
    colour or depth), the fragment fails the stencil or depth test. An executor that
    knows where the bits of ``B`` can be non-zero may then scissor the draw to there:
    no pixel changes. Only the minimal masks are returned (a superset of one is valid
    too), fewest bits first; ``(0,)`` means the draw changes nothing anywhere, ``()``
    that no mask proves anything. Cached like ``stencil_order_independent``.
    """
    values = np.arange(256, dtype=np.int32)
    untouched = np.ones(256, dtype=bool)
    for new, s_pass, depth_pass in _fragment_kinds(desc, ref, faces, (True, False) if desc.depth_enable else (True,)):
        untouched &= new == values
        if writes_target:
            untouched &= ~(s_pass & depth_pass)
    masks = values[:, None]  # rows: candidate B, columns: stored values
    covered = (values[None, :] & masks) == 0
    valid = np.all(untouched[None, :] | ~covered, axis=1)
    # Minimal: no valid proper subset (subset test: b & B == b).
    subset = ((masks.T & values[:, None]) == masks.T) & (values[:, None] != masks.T)
    has_valid_subset = np.any(subset & valid[None, :], axis=1)
    minimal = values[valid & ~has_valid_subset]
    order = np.argsort([bin(int(b)).count("1") for b in minimal], kind="stable")
    return tuple(int(b) for b in minimal[order])
