"""The extension as users get it: installed from the zip `make dist` built."""

from __future__ import annotations

import importlib
import os
import sys

import pytest
from conftest import PACKAGE, ext


def _our_classes(bpy):
    names = []
    for base in (bpy.types.Operator, bpy.types.Panel, bpy.types.PropertyGroup):
        for cls in base.__subclasses__():
            if cls.__module__.startswith(PACKAGE) and getattr(cls, "is_registered", False):
                names.append(cls.__name__)
    return sorted(names)


def _state(bpy):
    return {
        "classes": _our_classes(bpy),
        "operators": sorted(n for n in dir(bpy.ops.stencil_passes) if not n.startswith("_")) if hasattr(bpy.ops, "stencil_passes") else [],
        "handlers": sorted(
            f"{name}:{h.__module__}.{h.__name__}"
            for name in dir(bpy.app.handlers) if not name.startswith("_")
            for h in (getattr(bpy.app.handlers, name) if isinstance(getattr(bpy.app.handlers, name), list) else [])
            if getattr(h, "__module__", "").startswith(PACKAGE)
        ),
        "hooks": ext("addon.handlers").registered(),
        "object_props": hasattr(bpy.types.Object, "stencil_passes"),
        "scene_props": hasattr(bpy.types.Scene, "stencil_passes"),
    }


def test_installed_from_the_zip_with_the_bundled_wheel(installed):
    assert installed.__package__ == PACKAGE
    assert installed.__name__ == "bl_ext.user_default.stencil_passes"
    import OpenEXR

    assert OpenEXR.__version__ == "3.5.3"
    exts_lib = [p for p in sys.path if os.path.join("extensions", ".local") in p]
    assert exts_lib, "the extension's wheel directory is not on sys.path"


BUNDLED_WHEEL_PROBE = """
import glob, importlib.util, os, sys, tempfile
import numpy as np
root = os.environ["BLENDER_USER_RESOURCES"]
site = glob.glob(os.path.join(root, "extensions", ".local", "lib", "python*", "site-packages"))[0]
sys.path.insert(0, site)  # as Blender's own Python has it: no other OpenEXR anywhere
import OpenEXR
assert os.path.realpath(OpenEXR.__file__).startswith(os.path.realpath(site) + os.sep), OpenEXR.__file__
# The installed extension's EXR module writes and reads a frame with it.
# (addon/ and addon/core/ import no bpy: the extension folder on the path is enough.)
sys.path.insert(0, os.path.join(root, "extensions", "user_default", "stencil_passes"))
exr = importlib.import_module("addon.exr")
assert os.path.realpath(exr.__file__).startswith(os.path.realpath(root)), exr.__file__
out = os.path.join(tempfile.mkdtemp(), "probe.exr")
stencil = np.arange(12, dtype=np.uint32).reshape(3, 4)
exr.write_frame(out, np.full((3, 4, 4), 0.5, np.float32), np.ones((3, 4), np.float32), stencil)
assert np.array_equal(exr.read_frame(out).stencil, stencil)
print(OpenEXR.__version__, OpenEXR.__file__)
"""


def test_the_bundled_openexr_wheel_is_what_the_extension_imports(installed):
    """Blender's Python has no OpenEXR: the extension must run on the wheel its zip
    bundles. A clean interpreter that sees only that wheel imports it from the
    extension's own site-packages and writes and reads a frame with it (in this process
    the venv's OpenEXR would shadow it, proving nothing)."""
    import subprocess

    from conftest import USER_RESOURCES

    env = dict(os.environ, BLENDER_USER_RESOURCES=USER_RESOURCES)
    done = subprocess.run([sys.executable, "-c", BUNDLED_WHEEL_PROBE], env=env, capture_output=True,
                          text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    version, path = done.stdout.split()
    assert version == "3.5.3" and os.path.join("extensions", ".local") in path


def test_enable_disable_enable_leaves_nothing_behind(fresh):
    bpy = fresh
    import addon_utils

    on = _state(bpy)
    assert on["classes"] and on["object_props"] and on["scene_props"]
    assert "render_frame" in on["operators"] and "set_role" in on["operators"]
    assert any("load_pre" in h for h in on["handlers"])
    assert on["hooks"]["app_handlers"] == [
        "load_pre:_free_gpu_on_load", "depsgraph_update_post:_track_updates", "frame_change_post:_track_frame"]
    addon_utils.disable(PACKAGE, default_set=True)
    off = _state(bpy)
    assert off["classes"] == [] and off["handlers"] == []
    assert off["hooks"] == {"app_handlers": [], "draw_handlers": [], "msgbus": []}
    assert not off["object_props"] and not off["scene_props"]
    assert off["operators"] == []
    addon_utils.enable(PACKAGE, default_set=True)
    again = _state(bpy)
    assert again == on  # nothing registered twice


def test_register_touches_no_gpu(tmp_path):
    # A fresh process: install, enable, disable, enable. Had register() touched the GPU,
    # it would have raised in background mode or initialised it; both are visible.
    import subprocess

    from conftest import built_zip

    script = f"""
import os, sys
os.environ["BLENDER_USER_RESOURCES"] = {str(tmp_path)!r}
import bpy, addon_utils
bpy.ops.extensions.package_install_files(filepath={built_zip()!r}, repo="user_default", enable_on_install=True)
addon_utils.disable("{PACKAGE}", default_set=True)
addon_utils.enable("{PACKAGE}", default_set=True)
from {PACKAGE}.addon.gpu import context
print("GPU_READY", context.gpu_ready())
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert "GPU_READY False" in out.stdout, out.stdout + out.stderr


def test_data_survives_disabling_and_reopening(fresh, tmp_path):
    bpy = fresh
    import addon_utils

    mesh = bpy.data.meshes.new("Glass")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0), (1, 1, 0)], [], [(0, 1, 2)])
    obj = bpy.data.objects.new("Glass", mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.stencil_passes.role = "MIRROR"
    obj.stencil_passes.mirror_alpha = 0.42
    path = str(tmp_path / "roles.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    addon_utils.disable(PACKAGE, default_set=True)
    try:
        bpy.ops.wm.open_mainfile(filepath=path)
        assert "Glass" in bpy.data.objects  # loads without the extension
        bpy.ops.wm.save_as_mainfile(filepath=path)
    finally:
        addon_utils.enable(PACKAGE, default_set=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    glass = bpy.data.objects["Glass"].stencil_passes
    assert glass.role == "MIRROR" and glass.mirror_alpha == pytest.approx(0.42)


def test_core_is_blender_free(installed):
    core = os.path.join(os.path.dirname(installed.__file__), "addon", "core")
    for name in os.listdir(core):
        if name.endswith(".py"):
            with open(os.path.join(core, name)) as f:
                text = f.read()
            for banned in ("import bpy", "import gpu", "import mathutils", "import bmesh", "from bpy", "from gpu"):
                assert banned not in text, (name, banned)
    assert importlib.import_module(f"{PACKAGE}.addon.core.matrices").reflection_matrix
    assert ext("addon.core.raster").ReferenceDevice
