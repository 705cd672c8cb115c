"""Output file names the way Blender's Output Properties make them (pure Python).

Rules (``Scene.render.frame_path`` in Blender 4.2-5.3, with three fixes a user expects):
- the last run of ``#`` in the file name or folders is the frame number, zero-padded
  to the run's length (``f_##`` -> ``f_07``; a frame wider than the run is not cut);
  other runs stay as they are, as in Blender;
- without a ``#``, the frame is appended with 4 digits (``render`` -> ``render0007``);
- an empty path or a bare folder (ending in a separator) gets ``####`` as file name;
- fixes: ``~`` is the home folder; a path already ending in ``.png`` or ``.exr``
  does not get the extension twice (Blender writes ``f.png0007.png``); negative frames
  keep their sign in front of the padding (``-007``).
"""

from __future__ import annotations

import os
import re

__all__ = ["frame_path", "strip_image_extension"]

_HASH_RUN = re.compile(r"#+")
_EXTENSIONS = (".png", ".exr")


def strip_image_extension(path: str) -> str:
    """``path`` without a trailing ``.png`` or ``.exr`` (any case)."""
    lower = path.lower()
    for ext in _EXTENSIONS:
        if lower.endswith(ext) and len(path) > len(ext):
            return path[: -len(ext)]
    return path


def frame_path(path: str, frame: int, extension: str = "") -> str:
    """The file of ``frame`` for the output ``path`` (already absolute or relative to
    the current folder: Blender's ``//`` is the caller's to resolve), with
    ``extension`` (e.g. ".png") appended."""
    path = os.path.expanduser(path)
    if path == "" or path.endswith(("/", os.sep)):
        path += "####"
    path = strip_image_extension(path)
    runs = list(_HASH_RUN.finditer(path))
    sign, number = ("-" if frame < 0 else ""), str(abs(int(frame)))
    if runs:
        run = runs[-1]
        digits = sign + number.zfill(run.end() - run.start() - len(sign))
        path = path[: run.start()] + digits + path[run.end():]
    else:
        path += sign + number.zfill(4 - len(sign))
    return path + extension
