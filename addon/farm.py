"""The farm bake: stencil masks of a frame list, one EXR per frame, as a render-farm task
runs it (README › Render farms; ``farm/flamenco/stencil_passes_masks.js``).

    blender -b -y shot.blend --scene Scene --addons bl_ext.user_default.stencil_passes \\
        --python-exit-code 1 \\
        --python-expr "import bl_ext.user_default.stencil_passes.addon.farm as f; f.main()" \\
        -- 1-4 /farm/shot/masks/shot_######.exr

Each frame: claimed by Blender's rules (without Overwrite a frame whose file exists is
skipped, so two workers never write the same frame; with Placeholders an empty file
claims it first), baked through the Stencil Passes engine (the reference device on a
worker without a GPU), written atomically and readable by the farm's other machines,
and reported in Blender's own form, ``Saved: '<path>'``, which Flamenco shows. A failure
prints its reason, removes this task's placeholder of the frame and raises (with
``--python-exit-code 1`` Blender then exits non-zero: the task fails).
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Sequence

import bpy

from .core.errors import StencilPassesError

__all__ = ["FarmError", "bake_frames", "main", "parse_frames"]


class FarmError(StencilPassesError, ValueError):
    """A farm task that cannot run: names what is wrong."""


def parse_frames(text: str) -> list[int]:
    """Frames of a Flamenco chunk or frame list: ``"1-4"``, ``"5,6"``, ``"7"``, or
    ``"3, 5-10, 47"`` (Blender's ``..`` too), in order, each once."""
    frames: list[int] = []
    for item in text.replace("..", "-").split(","):
        item = item.strip()
        if not item:
            continue
        try:
            if "-" in item[1:]:
                cut = item.index("-", 1)
                first, last = int(item[:cut]), int(item[cut + 1:])
                if last < first:
                    raise FarmError(f"Frame range '{item}' ends before it starts: write it as {last}-{first}")
                frames.extend(range(first, last + 1))
            else:
                frames.append(int(item))
        except ValueError:
            raise FarmError(f"'{item}' is not a frame or a frame range (like 7, 1-4 or 5,6)") from None
    if not frames:
        raise FarmError(f"No frames in '{text}': give a frame list like 1-4, 5,6 or 7")
    return list(dict.fromkeys(frames))


def _claim(path: str, overwrite: bool, placeholder: bool) -> bool:
    """Whether this task bakes the frame of ``path`` (Blender's Overwrite and
    Placeholders rules); with Placeholders an empty file claims it now."""
    if not overwrite and os.path.exists(path):
        return False
    if placeholder and not os.path.exists(path):
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        with open(path, "xb"):
            pass
    return True


def bake_frames(scene: bpy.types.Scene, frames: Iterable[int], path: str, *,
                view_layer: bpy.types.ViewLayer | None = None, overwrite: bool | None = None,
                placeholders: bool | None = None, executor: str = "GPU", per_pass: bool = False) -> list[str]:
    """Bake ``frames`` of ``scene`` to ``path`` (Blender's path rules: the last run of
    ``#`` is the frame number, none appends 4 digits, ``//`` the .blend's folder, ``~``
    the home folder, ``.exr`` once). ``overwrite``/``placeholders`` default to Output
    Properties'. Returns the files written; prints ``Saved: '<path>'`` per frame, and
    ``Skipped: '<path>' exists`` for a frame another machine has."""
    from . import bake

    overwrite = scene.render.use_overwrite if overwrite is None else overwrite
    placeholders = scene.render.use_placeholder if placeholders is None else placeholders
    view_layer = view_layer or scene.view_layers[0]
    written: list[str] = []
    kept = scene.frame_current, scene.frame_subframe
    try:
        for frame in frames:
            scene.frame_set(frame)
            target = bake.frame_path(path, scene)
            if os.path.isdir(target):
                raise FarmError(f"Cannot write '{target}': a folder of that name is in the way")
            try:
                if not _claim(target, overwrite, placeholders):
                    print(f"Skipped: '{target}' exists", flush=True)
                    continue
            except OSError as exc:
                raise FarmError(f"Cannot write '{target}': {exc.strerror or exc}: choose an output folder every "
                                "worker can write to") from None
            try:
                result = bake.bake_frame(scene, view_layer, per_pass=per_pass, executor=executor)
                bake.write_exr(result, target)
            except BaseException:
                with contextlib.suppress(OSError):
                    if os.path.getsize(target) == 0:
                        os.remove(target)  # our placeholder: the frame is free again
                raise
            written.append(target)
            print(f"Saved: '{target}'", flush=True)
    finally:
        scene.frame_set(kept[0], subframe=kept[1])
    return written


def _arguments(argv: Sequence[str]) -> tuple[list[int], str]:
    rest = list(argv[argv.index("--") + 1:]) if "--" in argv else []
    if len(rest) != 2:
        raise FarmError("The farm bake takes two arguments after '--': the frames (like 1-4) and the output "
                        f"path (like /farm/masks/shot_######.exr); got {rest}")
    return parse_frames(rest[0]), rest[1]


def main(argv: Sequence[str] | None = None) -> list[str]:
    """The farm task: ``-- <frames> <output path>`` from ``sys.argv``; bakes the current
    scene (``--scene``). Any failure is printed with its reason and raised."""
    try:
        frames, path = _arguments(sys.argv if argv is None else argv)
        scene = bpy.context.scene
        return bake_frames(scene, frames, path)
    except StencilPassesError as exc:
        print(f"Stencil Passes farm bake failed: {exc}", file=sys.stderr, flush=True)
        raise
