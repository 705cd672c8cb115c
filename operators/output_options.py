"""The output options shared by the render operators (a mixin: Blender collects the
property annotations of base classes)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty


class RenderOutputOptions:
    filepath: StringProperty(  # type: ignore[valid-type]
        name="File Path",
        description="Output path without extension; #### is the frame number (// = next to the .blend)",
        default="//stencil_passes/frame_####", subtype="FILE_PATH",
    )
    write_png: BoolProperty(name="PNG", default=True)  # type: ignore[valid-type]
    write_exr: BoolProperty(name="OpenEXR", description="Combined, Depth and Stencil layers", default=True)  # type: ignore[valid-type]

    @classmethod
    def poll(cls, context: bpy.types.Context) -> bool:
        if context.scene is None or context.scene.camera is None:
            cls.poll_message_set("The scene needs an active camera")  # type: ignore[attr-defined]
            return False
        return True

    def outputs_chosen(self) -> bool:
        """False (with an error report) when neither PNG nor OpenEXR is enabled."""
        if self.write_png or self.write_exr:
            return True
        self.report({"ERROR"}, "Nothing to write: enable PNG or OpenEXR")  # type: ignore[attr-defined]
        return False
