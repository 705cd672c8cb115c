"""addon.core is Blender-free: importing all of it pulls in numpy and nothing of Blender."""

from __future__ import annotations

import subprocess
import sys

from conftest import ROOT


def test_core_imports_no_blender_module():
    code = (
        f"import sys; sys.path.insert(0, {ROOT!r})\n"
        "import addon.core.matrices, addon.core.depth_stencil, addon.core.raster, addon.core.passes, "
        "addon.core.shading, addon.core.primitives, addon.core.image_io, addon.core.material_graph\n"
        "bad = sorted(m for m in ('bpy', 'gpu', 'mathutils', 'bmesh') if m in sys.modules)\n"
        "print('BLENDER', bad)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "BLENDER []" in out.stdout, out.stdout + out.stderr
