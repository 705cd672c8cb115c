"""8-bit PNG encoding of linear float images (numpy and zlib only)."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import numpy.typing as npt

__all__ = ["encode_png", "linear_to_srgb", "write_png"]


def linear_to_srgb(linear: npt.ArrayLike) -> npt.NDArray[np.float64]:
    """The sRGB transfer function (IEC 61966-2-1) of values clamped to [0, 1]."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)


def encode_png(rgba: npt.ArrayLike, srgb: bool = True) -> bytes:
    """PNG bytes of an (H, W, 3|4) float image in [0, 1], row 0 = top.

    Colour channels are sRGB-encoded when ``srgb`` (scene-linear input), alpha never.
    """
    img = np.asarray(rgba, dtype=np.float64)
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3|4), got {img.shape}")
    out = img.copy()
    out[..., :3] = linear_to_srgb(img[..., :3]) if srgb else np.clip(img[..., :3], 0, 1)
    if img.shape[2] == 4:
        out[..., 3] = np.clip(img[..., 3], 0, 1)
    data = np.floor(out * 255.0 + 0.5).astype(np.uint8)
    height, width, channels = data.shape
    raw = np.concatenate([np.zeros((height, 1), np.uint8), data.reshape(height, -1)], axis=1)

    def chunk(tag: bytes, payload: bytes) -> bytes:
        crc = zlib.crc32(tag + payload) & 0xFFFFFFFF
        return struct.pack(">I", len(payload)) + tag + payload + struct.pack(">I", crc)

    colour_type = 6 if channels == 4 else 2
    header = struct.pack(">IIBBBBB", width, height, 8, colour_type, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", header)
        + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
        + chunk(b"IEND", b"")
    )


def write_png(path: str, rgba: npt.ArrayLike, srgb: bool = True) -> None:
    with open(path, "wb") as f:
        f.write(encode_png(rgba, srgb))
