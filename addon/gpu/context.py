"""Lazy initialisation of Blender's GPU module and a guard that restores GPU state.

In ``blender -b`` (and the ``bpy`` module) drawing raises ``SystemError`` until something
initialises the GPU; no public call does. A 1x1 Workbench render of a temporary scene
does it (~0.1-0.9 s, once per process). Never call this at import or register time.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import bpy
import gpu

_INIT_SCENE = "stencil_passes.gpu_init"


_ready = False  # once drawing worked in this process, it keeps working


def gpu_ready() -> bool:
    """True when ``gpu`` drawing works in this process now."""
    global _ready
    if _ready:
        return True
    try:
        gpu.types.GPUTexture((1, 1), format="R8")
    except SystemError:
        return False
    _ready = True
    return True


def ensure_gpu() -> None:
    """Make ``gpu`` drawing available (headless: by a 1x1 Workbench render).

    Everything it creates (scene, camera, the Render Result image when there was none)
    is removed again; the user's scenes, data and the active scene are untouched.
    Raises ``RuntimeError`` with a hint when no OpenGL/EGL driver can be had.
    """
    if gpu_ready():
        return
    had_render_result = "Render Result" in bpy.data.images
    scene = bpy.data.scenes.new(_INIT_SCENE)
    cam_data = bpy.data.cameras.new(_INIT_SCENE)
    cam = bpy.data.objects.new(_INIT_SCENE, cam_data)
    try:
        scene.collection.objects.link(cam)
        scene.camera = cam
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.render.resolution_x = 1
        scene.render.resolution_y = 1
        scene.render.resolution_percentage = 100
        bpy.ops.render.render(write_still=False, scene=scene.name)
    finally:
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(scene)
        if not had_render_result and "Render Result" in bpy.data.images:
            bpy.data.images.remove(bpy.data.images["Render Result"])
    if not gpu_ready():
        raise RuntimeError(
            "Blender's GPU module could not be initialised: install Mesa's EGL and DRI "
            "drivers (Debian: libegl1 libegl-mesa0 libgl1-mesa-dri) to run headless"
        )


@contextlib.contextmanager
def gpu_state_guard() -> Iterator[None]:
    """Restore blend, depth, face, clip, viewport and scissor state after drawing."""
    blend = gpu.state.blend_get()
    depth_test = gpu.state.depth_test_get()
    depth_mask = gpu.state.depth_mask_get()
    viewport = gpu.state.viewport_get()
    scissor = gpu.state.scissor_get()
    try:
        yield
    finally:
        gpu.state.blend_set(blend)
        gpu.state.depth_test_set(depth_test)
        gpu.state.depth_mask_set(depth_mask)
        gpu.state.viewport_set(*viewport)
        gpu.state.scissor_set(*scissor)
        gpu.state.scissor_test_set(False)
        gpu.state.front_facing_set(False)
        gpu.state.face_culling_set("NONE")
        gpu.state.color_mask_set(True, True, True, True)
        gpu.state.clip_distances_set(0)
        # Leave no shader of ours bound: a freed shader whose address a new one reuses
        # would otherwise look "already bound" to Blender, and its stale program draw.
        gpu.shader.unbind()
