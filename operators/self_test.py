"""Run the GPU conformance self-test: every path configuration this GPU may use, held to
the reference device; the outcome is stored per GPU and driver and decides the paths."""

from __future__ import annotations

import bpy


class STENCIL_PASSES_OT_self_test(bpy.types.Operator):
    """Check every GPU path Stencil Passes may use on this GPU against the exact reference device (about 15 s); a failing path is not used again on this GPU and driver"""

    bl_idname = "stencil_passes.self_test"
    bl_label = "GPU Self-Test"
    bl_options = {"REGISTER"}

    def execute(self, context: bpy.types.Context) -> set[str]:
        from ..addon import gpu_probe

        if not gpu_probe.gpu_available():
            self.report({"ERROR"}, "No GPU here (EGL/OpenGL could not start): the self-test needs one; renders "
                                   "use the reference device")
            return {"CANCELLED"}
        from ..addon.gpu import selftest

        wm = context.window_manager
        wm.progress_begin(0, 100)
        try:
            result = selftest.run(lambda done, _what: wm.progress_update(int(done * 100)))
        finally:
            wm.progress_end()
        lines = [f"{name}: {'pass' if o['passed'] else 'FAIL'} ({o['agreement'] * 100:.2f} %)"
                 for name, o in result.outcome.items()]
        usable = result.usable
        level = "INFO" if usable == "default" else "WARNING"
        verdict = f"renders use '{usable}'" if usable else "no path passed: renders use the reference device"
        self.report({level}, f"GPU self-test in {result.seconds:.1f} s: " + "; ".join(lines) + f"; {verdict}. "
                             f"Report: {selftest.report_path()}")
        return {"FINISHED"}
