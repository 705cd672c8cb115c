"""Blender's command line on the ``bpy`` module (which has no ``blender`` executable): runs
``blender_cli.py <Blender's arguments>`` as ``blender <arguments>`` would, for the options
render farms and pipelines use, processed in order as Blender does:

``-b`` (background; the module always is), ``-y`` (trust scripts), a ``.blend`` file
(opened), ``--scene NAME`` / ``-S``, ``--addons A,B`` (enabled), ``--python-exit-code N``
(the exit code of a failing Python expression; Blender's default, 0, without it),
``--python-expr CODE``, ``-s`` / ``-e`` / ``-j`` (frame start, end, step), ``-o`` /
``--render-output``, ``-f N`` (render frames ``N``, ``a..b`` or ``a,b`` and write them, as
``blender -f``), ``-a`` (render the animation); everything after
``--`` is left to the scripts in ``sys.argv``, as Blender leaves it.
"""

from __future__ import annotations

import os
import sys
import traceback


def main(argv: list[str]) -> int:
    import bpy  # (first: it puts Blender's own modules, addon_utils among them, on the path)

    addon_utils = __import__("addon_utils")

    args = argv[:argv.index("--")] if "--" in argv else list(argv)
    sys.argv = [sys.argv[0], *argv]  # what scripts see: Blender's own argv, '--' and after
    exit_code = 0
    i = 0

    def value() -> str:
        nonlocal i
        i += 1
        if i >= len(args):
            raise SystemExit(f"blender_cli: {args[i - 1]} needs a value")
        return args[i]

    while i < len(args):
        arg = args[i]
        if arg in ("-b", "--background", "-y", "--enable-autoexec", "--factory-startup"):
            pass
        elif arg.endswith(".blend"):
            bpy.ops.wm.open_mainfile(filepath=os.path.abspath(arg))
        elif arg in ("--scene", "-S"):
            bpy.context.window.scene = bpy.data.scenes[value()]
        elif arg == "--addons":
            for name in value().split(","):
                addon_utils.enable(name, default_set=True)
        elif arg == "--python-exit-code":
            exit_code = int(value())
        elif arg == "--python-expr":
            code = value()
            try:
                exec(compile(code, "<string>", "exec"), {"__name__": "__main__"})
            except Exception:
                traceback.print_exc()
                if exit_code:
                    return exit_code
        elif arg in ("-s", "--frame-start"):
            bpy.context.scene.frame_start = int(value())
        elif arg in ("-e", "--frame-end"):
            bpy.context.scene.frame_end = int(value())
        elif arg in ("-j", "--frame-jump"):
            bpy.context.scene.frame_step = int(value())
        elif arg in ("-o", "--render-output"):
            bpy.context.scene.render.filepath = value()
        elif arg in ("-f", "--render-frame"):
            scene = bpy.context.scene
            for item in value().split(","):  # "7", "1..4", "5,6"
                first, _, last = item.partition("..")
                # (Blender renders each as an animation of those frames)
                scene.frame_start, scene.frame_end = int(first), int(last or first)
                bpy.ops.render.render(animation=True)
        elif arg in ("-a", "--render-anim"):
            bpy.ops.render.render(animation=True)
        else:
            raise SystemExit(f"blender_cli: unknown argument {arg!r}")
        i += 1
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
