"""Operators: one module each, registered in order and unregistered in reverse."""

from __future__ import annotations

import bpy

from .render_animation import STENCIL_PASSES_OT_render_animation
from .render_frame import STENCIL_PASSES_OT_render_frame
from .set_role import STENCIL_PASSES_OT_set_role

classes = (STENCIL_PASSES_OT_set_role, STENCIL_PASSES_OT_render_frame, STENCIL_PASSES_OT_render_animation)


# Registered in order, unregistered in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)
