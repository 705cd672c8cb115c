"""Shared fixtures. Pure tests (test_core_*) import only numpy and ``addon.core``;
Blender tests install the zip that ``make dist`` built, the way users install it."""

from __future__ import annotations

import glob
import os
import sys
import tempfile

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
# Before bpy is imported anywhere: keep Blender's user files out of ~/.config.
USER_RESOURCES = tempfile.mkdtemp(prefix="stencil_passes_tests_")
os.environ["BLENDER_USER_RESOURCES"] = USER_RESOURCES
# The GPU self-test runs by itself on a new GPU; here it is run by the tests that check it
# (test_gpu_trust), not by whichever test renders first.
os.environ["STENCIL_PASSES_SELF_TEST"] = "0"
EXTENSION_ID = "stencil_passes"
PACKAGE = f"bl_ext.user_default.{EXTENSION_ID}"


def built_zip() -> str:
    zips = sorted(glob.glob(os.path.join(ROOT, "dist", f"{EXTENSION_ID}-*.zip")))
    if not zips:
        pytest.fail("dist/stencil_passes-*.zip is missing: run `make dist` (make test does)")
    return zips[-1]


@pytest.fixture(scope="session")
def bpy_module():
    import bpy

    return bpy


@pytest.fixture(scope="session")
def installed(bpy_module):
    """Install the built zip into the temporary user resources and enable it."""
    bpy = bpy_module
    result = bpy.ops.extensions.package_install_files(
        filepath=built_zip(), repo="user_default", enable_on_install=True
    )
    assert result == {"FINISHED"}
    import importlib

    module = importlib.import_module(PACKAGE)
    return module


@pytest.fixture
def fresh(bpy_module, installed):
    """An empty scene with the extension enabled (read_homefile keeps extensions)."""
    bpy = bpy_module
    bpy.ops.wm.read_homefile(use_empty=True)
    import addon_utils

    if not addon_utils.check(PACKAGE)[1]:
        addon_utils.enable(PACKAGE, default_set=True)
    return bpy


@pytest.fixture(scope="session")
def gpu_ready(bpy_module, installed):
    import importlib

    context = importlib.import_module(f"{PACKAGE}.addon.gpu.context")
    context.ensure_gpu()
    return context


def ext(name: str):
    """A module of the installed extension, e.g. ext("addon.render")."""
    import importlib

    return importlib.import_module(f"{PACKAGE}.{name}")


@pytest.fixture(params=["REFERENCE", "GPU"])
def make_device(request):
    """A device factory ``(width, height, depth_format="D24_UNORM_S8_UINT")``: every D3D12
    rule case runs on the reference device and on the GPU executor, with the same
    expected numbers."""
    if request.param == "REFERENCE":
        from addon.core.raster import ReferenceDevice

        return ReferenceDevice
    request.getfixturevalue("gpu_ready")
    return ext("addon.gpu.executor").GPUDevice


class reported:
    """``with reported(match=...)``: the operator inside must refuse through
    ``self.report({'ERROR'}, ...)`` with a message matching ``match``. Blender raises
    RuntimeError for both a report and a Python exception escaping the operator; only
    the latter carries a traceback, and that fails here."""

    def __init__(self, match: str):
        self._raises = pytest.raises(RuntimeError, match=match)

    def __enter__(self):
        self._info = self._raises.__enter__()
        return self._info

    def __exit__(self, *exc):
        handled = self._raises.__exit__(*exc)
        if not handled:
            return handled
        message = str(self._info.value)
        assert "Traceback" not in message and "Python:" not in message, f"a traceback, not a report: {message}"
        return handled


def node_world(bpy, name):
    """A new World using nodes: (it, its node tree, its Background node)."""
    world = bpy.data.worlds.new(name)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    tree = world.node_tree
    return world, tree, next(n for n in tree.nodes if n.type == "BACKGROUND")


def node_material(bpy, name, build):
    """A material whose Material Output's Surface is ``build(node_tree)`` (a socket)."""
    mat = bpy.data.materials.new(name)
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes = mat.node_tree.nodes
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    mat.node_tree.links.new(build(mat.node_tree), out.inputs["Surface"])
    return mat


def emissive(bpy, name, rgb):
    """A material emitting ``rgb`` (strength 1): lights do not change it, so it classifies
    objects in Blender's renders."""
    def glow(tree):
        emit = tree.nodes.new("ShaderNodeEmission")
        emit.inputs["Color"].default_value = (*rgb, 1.0)
        return emit.outputs[0]

    return node_material(bpy, name, glow)


def use_engine(scene, engine):
    """``scene`` rendered by Cycles or EEVEE at pixel centres: one sample, a tiny filter."""
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.samples = 1
        scene.cycles.use_denoising = False
        scene.cycles.use_adaptive_sampling = False
        scene.cycles.filter_width = 0.01
    else:
        items = {i.identifier for i in scene.render.bl_rna.properties["engine"].enum_items}
        scene.render.engine = "BLENDER_EEVEE_NEXT" if "BLENDER_EEVEE_NEXT" in items else "BLENDER_EEVEE"
        scene.eevee.taa_render_samples = 1
        if hasattr(scene.render, "filter_size"):
            scene.render.filter_size = 0.01
