"""Poll helpers the operators share: say why a button is disabled (poll_message_set)."""

from __future__ import annotations

import bpy


def object_mode_with_active(cls: type, context: bpy.types.Context, hint: str) -> bool:
    """Object Mode and an active object, else False with the reason as the tooltip."""
    if context.mode != "OBJECT":
        cls.poll_message_set("Switch to Object Mode first")  # type: ignore[attr-defined]
        return False
    if context.active_object is None:
        cls.poll_message_set(hint)  # type: ignore[attr-defined]
        return False
    return True
