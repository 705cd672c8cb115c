"""D3D12 depth/stencil rules written out a second time, one scalar at a time, straight
from the spec text (DESIGN §1). The tests hold both executors to these."""

from __future__ import annotations

NEVER, LESS, EQUAL, LESS_EQUAL, GREATER, NOT_EQUAL, GREATER_EQUAL, ALWAYS = range(1, 9)
KEEP, ZERO, REPLACE, INCR_SAT, DECR_SAT, INVERT, INCR, DECR = range(1, 9)


def compare(func: int, a: float, b: float) -> bool:
    return {
        NEVER: False,
        LESS: a < b,
        EQUAL: a == b,
        LESS_EQUAL: a <= b,
        GREATER: a > b,
        NOT_EQUAL: a != b,
        GREATER_EQUAL: a >= b,
        ALWAYS: True,
    }[func]


def stencil_passes(ref: int, value: int, read_mask: int, func: int) -> bool:
    return compare(func, ref & read_mask, value & read_mask)


def stencil_result(op: int, value: int, ref: int, write_mask: int) -> int:
    if op == KEEP:
        r = value
    elif op == ZERO:
        r = 0
    elif op == REPLACE:
        r = ref
    elif op == INCR_SAT:
        r = min(value + 1, 255)
    elif op == DECR_SAT:
        r = max(value - 1, 0)
    elif op == INVERT:
        r = 255 - value
    elif op == INCR:
        r = 0 if value == 255 else value + 1
    else:
        r = 255 if value == 0 else value - 1
    return (value & (255 - write_mask)) | (r & write_mask)


def ground_under_pixels(view_projection, width: int, height: int):  # type: ignore[no-untyped-def]
    """The point of the plane z = 0 under each pixel centre (row 0 = top), found by
    un-projecting the D3D clip-space ray through it: independent of any rasterizer."""
    import numpy as np

    inv = np.linalg.inv(np.asarray(view_projection, dtype=np.float64))
    ys, xs = np.mgrid[0:height, 0:width]
    ndc = np.stack([(xs + 0.5) / width * 2 - 1, 1 - (ys + 0.5) / height * 2], axis=-1)
    ones = np.ones((height, width, 1))
    near = np.einsum("ij,hwj->hwi", inv, np.concatenate([ndc, 0 * ones, ones], axis=-1))
    far = np.einsum("ij,hwj->hwi", inv, np.concatenate([ndc, ones, ones], axis=-1))
    near, far = near[..., :3] / near[..., 3:], far[..., :3] / far[..., 3:]
    t = near[..., 2] / (near[..., 2] - far[..., 2])
    return near + (far - near) * t[..., None]
