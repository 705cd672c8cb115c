"""Operators: one module each, registered in order and unregistered in reverse."""

from __future__ import annotations

import bpy

from .render_frame import STENCIL_PASSES_OT_render_frame
from .set_role import STENCIL_PASSES_OT_set_role

classes = (STENCIL_PASSES_OT_set_role, STENCIL_PASSES_OT_render_frame)


def register() -> None:
    for cls in classes:
        bpy.utils.register_class(cls)


def unregister() -> None:
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
