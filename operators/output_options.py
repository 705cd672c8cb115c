"""The output options shared by the render operators (a mixin: Blender collects the
property annotations of base classes)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty


class RenderOutputOptions:
    filepath: StringProperty(  # type: ignore[valid-type]
        name="File Path",
        description="Output path; empty: the scene's Output Properties path. The last run of # is the frame "
                    "number (## = 2 digits), none appends 4 digits, // is the .blend's folder, ~ your home",
        default="", subtype="FILE_PATH",
    )
    write_png: BoolProperty(name="PNG", description="8-bit PNG through the scene's colour management",  # type: ignore[valid-type]
                            default=True)
    write_exr: BoolProperty(name="OpenEXR", description="Scene-linear multilayer EXR: Combined, Depth and Stencil",  # type: ignore[valid-type]
                            default=True)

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

    def output_path(self) -> str | None:
        """The chosen path, or None for the scene's Output Properties path."""
        return self.filepath or None
