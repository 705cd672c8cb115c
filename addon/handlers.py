"""App handlers. The only one frees cached GPU devices before a file loads, so no
offscreen outlives the data it was made for."""

from __future__ import annotations

import bpy

from . import runtime


@bpy.app.handlers.persistent
def _free_gpu_on_load(*_args: object) -> None:
    runtime.free_devices()


def register() -> None:
    if _free_gpu_on_load not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(_free_gpu_on_load)


def unregister() -> None:
    while _free_gpu_on_load in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.remove(_free_gpu_on_load)
    runtime.free_devices()
