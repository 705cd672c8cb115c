"""OpenEXR output and input of rendered frames and stencil masks.

Channel names follow Blender's multilayer convention so Blender loads the file as a
multilayer image with Combined, Depth and Stencil passes:
``<layer>.Combined.{R,G,B,A}`` (FLOAT or HALF), ``<layer>.Depth.Z`` (FLOAT) and
``<layer>.Stencil.X`` (UINT). Arrays are row 0 = top, as EXR stores them.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from .core.errors import StencilPassesError

Array = npt.NDArray[Any]  # an array of any dtype


class ExrError(StencilPassesError, ValueError):
    """A file is not a readable frame: names the file and what is wrong."""


@dataclass
class ExrFrame:
    color: npt.NDArray[np.float32] | None
    depth: npt.NDArray[np.float32] | None
    stencil: npt.NDArray[np.uint32] | None
    layer: str


def _openexr() -> Any:
    try:
        import OpenEXR
    except ImportError as exc:  # pragma: no cover - the wheel ships with the extension
        raise ExrError("the OpenEXR module is missing: reinstall the Stencil Passes extension") from exc
    return OpenEXR


def write_frame(
    path: str,
    color: npt.ArrayLike | None = None,
    depth: npt.ArrayLike | None = None,
    stencil: npt.ArrayLike | None = None,
    layer: str = "ViewLayer",
    half: bool = False,
) -> None:
    """Write the given buffers as one multilayer EXR (ZIP compression, atomically)."""
    _openexr()
    channels: dict[str, Array] = {}
    shape = None
    if color is not None:
        c = np.asarray(color, dtype=np.float32)
        if c.ndim != 3 or c.shape[2] != 4:
            raise ValueError(f"color must have shape (H, W, 4), got {c.shape}")
        shape = c.shape[:2]
        dtype = np.float16 if half else np.float32
        for i, name in enumerate("RGBA"):
            # Contiguous copies: OpenEXR writes strided views silently wrong.
            channels[f"{layer}.Combined.{name}"] = np.ascontiguousarray(c[..., i], dtype=dtype)
    if depth is not None:
        d = np.ascontiguousarray(depth, dtype=np.float32)
        shape = shape or d.shape
        channels[f"{layer}.Depth.Z"] = d
    if stencil is not None:
        s = np.ascontiguousarray(stencil, dtype=np.uint32)
        shape = shape or s.shape
        channels[f"{layer}.Stencil.X"] = s
    if not channels:
        raise ValueError("nothing to write: give color, depth or stencil")
    for name, array in channels.items():
        if array.shape != shape:
            raise ValueError(f"channel {name} has shape {array.shape}, expected {shape}")
    write_channels(path, channels)


def current_umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_channels(path: str, channels: dict[str, Array], attributes: dict[str, str] | None = None) -> None:
    """Write named channels (float16 → HALF, float32 → FLOAT, uint32 → UINT; all one
    shape, row 0 = top) as one scanline EXR, ZIP compressed, atomically: the file is
    written beside its final name and renamed over it, so a reader never sees half a
    file and a failed write leaves the old file. Folders are created. ``attributes``:
    string header attributes (e.g. how the bake was made)."""
    OpenEXR = _openexr()
    shapes = {a.shape for a in channels.values()}
    if len(shapes) != 1:
        raise ValueError(f"channels differ in shape: {sorted(shapes)}")
    for name, array in channels.items():
        if array.dtype not in (np.float16, np.float32, np.uint32):
            raise ValueError(f"channel {name}: dtype {array.dtype} is not float16, float32 or uint32")
    contiguous = {name: np.ascontiguousarray(a) for name, a in channels.items()}  # strided views write wrong
    header: dict[str, object] = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update(attributes or {})
    final = os.path.abspath(path)
    directory = os.path.dirname(final)
    os.makedirs(directory, exist_ok=True)
    fd, temporary = tempfile.mkstemp(prefix=".stencil_passes_", suffix=".exr", dir=directory)
    os.close(fd)
    try:
        OpenEXR.File(header, contiguous).write(temporary)
        os.chmod(temporary, 0o666 & ~current_umask())  # mkstemp makes 0600: other machines could not read it
        os.replace(temporary, final)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(temporary)
        raise


def read_channels(path: str) -> dict[str, Array]:
    """Every channel of an EXR file by its full name, from every part (Blender 5 writes
    one part per pass), validated: a truncated or foreign file raises ``ExrError``."""
    OpenEXR = _openexr()
    if not os.path.isfile(path):
        raise ExrError(f"'{path}' does not exist")
    try:
        with OpenEXR.File(path, separate_channels=True) as f:
            if not f.parts:
                raise ExrError(f"'{path}' has no image parts (truncated or not an EXR)")
            return {name: np.array(ch.pixels) for part in f.parts for name, ch in part.channels.items()}
    except (RuntimeError, ValueError, OSError) as exc:
        if isinstance(exc, ExrError):
            raise
        raise ExrError(f"'{path}' is not a readable OpenEXR file: {exc}") from exc


def read_attributes(path: str) -> dict[str, str]:
    """The string header attributes of an EXR file's first part (e.g. a bake's
    ``stencilPasses/sampleCount``)."""
    OpenEXR = _openexr()
    if not os.path.isfile(path):
        raise ExrError(f"'{path}' does not exist")
    try:
        with OpenEXR.File(path, separate_channels=True) as f:
            header = f.parts[0].header if f.parts else {}
            return {str(k): v for k, v in header.items() if isinstance(v, str)}
    except (RuntimeError, ValueError, OSError) as exc:
        raise ExrError(f"'{path}' is not a readable OpenEXR file: {exc}") from exc


def read_frame(path: str, layer: str | None = None) -> ExrFrame:
    """Read a frame written by ``write_frame`` (or Blender); validates what it reads."""
    channels = read_channels(path)
    layers = sorted({n.split(".")[0] for n in channels if n.count(".") == 2})
    if layer is None:
        if not layers:
            raise ExrError(f"'{path}' has no multilayer channels (<layer>.<pass>.<channel>)")
        layer = layers[0]

    def get(name: str) -> Array | None:
        return channels.get(f"{layer}.{name}")

    rgba = [c for c in (get(f"Combined.{c}") for c in "RGBA") if c is not None]
    color = np.stack(rgba, axis=-1).astype(np.float32) if len(rgba) == 4 else None
    depth = get("Depth.Z")
    stencil = get("Stencil.X")
    if stencil is not None and stencil.dtype != np.uint32:
        # Blender's writer stores a render's Stencil pass as FLOAT holding integers.
        if stencil.dtype.kind != "f" or not np.array_equal(stencil, np.rint(stencil)) or stencil.min(initial=0) < 0:
            raise ExrError(f"'{path}': {layer}.Stencil.X must hold integer values (UINT, or FLOAT as Blender "
                           f"writes it), found {stencil.dtype}")
        stencil = stencil.astype(np.uint32)
    if color is None and depth is None and stencil is None:
        raise ExrError(f"'{path}' has no Combined, Depth or Stencil pass in layer '{layer}'")
    return ExrFrame(color, None if depth is None else depth.astype(np.float32), stencil, layer)
