"""What the render operators share: a poll that says why they are disabled."""

from __future__ import annotations

import bpy


def camera_poll(cls: type, context: bpy.types.Context) -> bool:
    """The scene has an active camera, else False with the reason as the tooltip."""
    if context.scene is None or context.scene.camera is None:
        cls.poll_message_set("The scene needs an active camera")  # type: ignore[attr-defined]
        return False
    return True
