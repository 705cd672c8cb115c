"""Operators: one module each, registered in order and unregistered in reverse."""

from __future__ import annotations

import bpy

from .add_mirror import STENCIL_PASSES_OT_add_mirror
from .add_planar_shadow import STENCIL_PASSES_OT_add_planar_shadow
from .bake_mask import STENCIL_PASSES_OT_bake_mask
from .remove_rig import STENCIL_PASSES_OT_remove_rig
from .render_animation import STENCIL_PASSES_OT_render_animation
from .render_frame import STENCIL_PASSES_OT_render_frame
from .repair_rigs import STENCIL_PASSES_OT_repair_rigs
from .self_test import STENCIL_PASSES_OT_self_test
from .set_role import STENCIL_PASSES_OT_set_role

classes = (
    STENCIL_PASSES_OT_set_role,
    STENCIL_PASSES_OT_add_mirror,
    STENCIL_PASSES_OT_add_planar_shadow,
    STENCIL_PASSES_OT_remove_rig,
    STENCIL_PASSES_OT_repair_rigs,
    STENCIL_PASSES_OT_bake_mask,
    STENCIL_PASSES_OT_render_frame,
    STENCIL_PASSES_OT_render_animation,
    STENCIL_PASSES_OT_self_test,
)


# Registered in order, unregistered in reverse.
register, unregister = bpy.utils.register_classes_factory(classes)
