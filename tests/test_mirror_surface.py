"""#19 point 1: a mirror's surface shaded from its material (Mirror Surface: From Material):
the reflection times the Fresnel reflectance (the IOR's exact dielectric Fresnel, the
base colour's Schlick on a metal: its tint), the surface over it with 1 − that
reflectance; the book's constant opacity stays the default. Compared with Cycles, which
ray-traces the same perfect mirror (1 sample at pixel centres, no bounces but the
mirror's, an emissive box, no world)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ext, node_material
from test_bake import multilayer
from test_materials import emission


def mirror_material(tree, base=(1.0, 1.0, 1.0), metallic=1.0, ior=1.5):
    """A Principled BSDF of roughness 0: a perfect mirror in Cycles (white metal by default)."""
    node = tree.nodes.new("ShaderNodeBsdfPrincipled")
    node.inputs["Base Color"].default_value = (*base, 1.0)
    node.inputs["Metallic"].default_value = metallic
    node.inputs["Roughness"].default_value = 0.0
    node.inputs["IOR"].default_value = ior
    return node.outputs[0]


def _scene(bpy, base, metallic, ior=1.5):
    scene = bpy.context.scene
    scene.world = None
    mesh = bpy.data.meshes.new("Mirror")
    mesh.from_pydata([(-2, 0, 0), (2, 0, 0), (2, 0, 3), (-2, 0, 3)], [], [(0, 1, 2, 3)])  # faces -y

    mesh.materials.append(node_material(bpy, "Mirror", lambda tree: mirror_material(tree, base, metallic, ior)))
    mirror = bpy.data.objects.new("Mirror", mesh)
    scene.collection.objects.link(mirror)
    mirror.pass_index = 1
    mirror.stencil_passes.role = "MIRROR"
    mirror.stencil_passes.mirror_surface = "MATERIAL"
    bpy.ops.mesh.primitive_cube_add(size=0.8, location=(0.9, -1.6, 1.2))
    box = bpy.context.active_object
    box.data.materials.append(node_material(bpy, "Glow", lambda t: emission(t, (1.0, 0.3, 0.1), 2.0)))
    camera_with_index_pass(bpy, scene, (-1.8, -6.0, 1.6), (88, 0, -18))
    return scene


def camera_with_index_pass(bpy, scene, location, degrees, angle=None):
    """A 96 × 72 camera, Standard view, Object Index pass, a multilayer EXR."""
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    cam.location = location
    cam.rotation_euler = tuple(np.radians(d) for d in degrees)
    if angle is not None:
        cam.data.angle = np.radians(angle)
    scene.camera = cam
    scene.render.resolution_x, scene.render.resolution_y = 96, 72
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    bpy.context.view_layer.use_pass_object_index = True
    multilayer(scene)
    bpy.context.view_layer.update()


def _render(bpy, scene, path):
    scene.render.filepath = str(path)
    bpy.ops.render.render(write_still=True)
    channels = ext("addon.exr").read_channels(str(path))
    rgb = np.stack([next(v for k, v in channels.items() if k.endswith(f"Combined.{c}")) for c in "RGB"], axis=-1)
    index = next((v for k, v in channels.items() if "IndexOB" in k or "Object Index" in k), None)
    return rgb, index


@pytest.mark.parametrize("kind, base, metallic", [
    ("silver", (0.95, 0.95, 0.95), 1.0),
    ("gold", (1.0, 0.78, 0.34), 1.0),
    ("black glass", (0.0, 0.0, 0.0), 0.0),
])
def test_a_mirror_shaded_from_its_material_as_cycles(fresh, gpu_ready, tmp_path, kind, base, metallic):
    bpy = fresh
    scene = _scene(bpy, base, metallic)
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    scene.cycles.max_bounces = 1  # the mirror's reflection, and no more
    theirs, index = _render(bpy, scene, tmp_path / "cycles.exr")
    assert index is not None
    inside = index == 1
    for axis in (0, 1):  # off the mirror's edges
        for shift in (-1, 1):
            inside &= np.roll(index, shift, axis) == 1
    seen = inside & (theirs.max(axis=2) > 0.01)  # the box's reflection
    assert seen.sum() > 40, seen.sum()
    scene.render.engine = "STENCIL_PASSES"
    for executor in ("REFERENCE", "GPU"):
        scene.stencil_passes.executor = executor
        ours, _ = _render(bpy, scene, tmp_path / f"{executor}.exr")
        # Where the box is reflected: the reflection's colour and strength as Cycles'.
        edge = np.zeros_like(seen)
        bright = theirs.max(axis=2) > 0.01
        for axis in (0, 1):
            for shift in (-1, 1):
                edge |= np.roll(bright, shift, axis) != bright
        core = seen & ~edge
        ratio = ours[core].sum(axis=1) / theirs[core].sum(axis=1)
        assert abs(np.median(ratio) - 1.0) < 0.05, (kind, executor, np.median(ratio))
        assert np.mean(np.abs(ratio - 1.0) < 0.08) > 0.9, (kind, executor, np.quantile(np.abs(ratio - 1), 0.9))
        hue = ours[core] / ours[core].sum(axis=1, keepdims=True)
        cycles_hue = theirs[core] / theirs[core].sum(axis=1, keepdims=True)
        assert np.abs(np.median(hue, axis=0) - np.median(cycles_hue, axis=0)).max() < 0.02, kind  # the tint
        # Elsewhere in the mirror it reflects the black world: black, as in Cycles.
        dark = inside & ~bright & ~edge
        assert np.abs(ours[dark]).max() < 0.02


def test_the_books_opacity_is_the_default(fresh, gpu_ready):
    """A mirror made without the setting keeps the book's constant opacity."""
    bpy = fresh
    mesh = bpy.data.meshes.new("M")
    mirror = bpy.data.objects.new("M", mesh)
    assert mirror.stencil_passes.mirror_surface == "OPACITY"


def test_add_mirror_shades_a_mirror_material_from_it_and_keeps_the_books_way_otherwise(fresh, gpu_ready):
    """A new mirror whose material is a mirror's (a metal: it reflects far more than 20 %
    head-on) gets From Material; a plain Principled BSDF (4 %) or no material gets the
    book's Opacity; running Add Mirror again, or on a mirror whose setting the user
    chose, changes nothing."""
    bpy = fresh

    def mirror_with(name, material):
        bpy.ops.mesh.primitive_plane_add(size=2.0, location=(0.0, 2.0, 1.0), rotation=(np.radians(90), 0.0, 0.0))
        obj = bpy.context.active_object
        obj.name = name
        if material is not None:
            obj.data.materials.append(material)
        return obj

    chrome = mirror_with("Chrome", node_material(bpy, "Chrome", mirror_material))
    plain = mirror_with("Plain", node_material(bpy, "Plain", lambda t: t.nodes.new("ShaderNodeBsdfPrincipled").outputs[0]))
    bare = mirror_with("Bare", None)
    chosen = mirror_with("Chosen", node_material(bpy, "Chrome 2", mirror_material))
    chosen.stencil_passes.mirror_surface = "OPACITY"  # the user's choice, before Add Mirror
    bpy.ops.mesh.primitive_cube_add(size=0.5, location=(0.0, 0.0, 1.0))
    cube = bpy.context.active_object
    for mirror in (chrome, plain, bare, chosen):
        for obj in bpy.data.objects:
            obj.select_set(obj in (mirror, cube))
        bpy.context.view_layer.objects.active = mirror
        assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    surfaces = {m.name: m.stencil_passes.mirror_surface for m in (chrome, plain, bare, chosen)}
    assert surfaces == {"Chrome": "MATERIAL", "Plain": "OPACITY", "Bare": "OPACITY", "Chosen": "OPACITY"}
    plain.stencil_passes.mirror_surface = "MATERIAL"  # changed after: a second Add Mirror keeps it
    chrome.stencil_passes.mirror_surface = "OPACITY"
    for mirror in (chrome, plain):
        for obj in bpy.data.objects:
            obj.select_set(obj in (mirror, cube))
        bpy.context.view_layer.objects.active = mirror
        assert bpy.ops.stencil_passes.add_mirror() == {"FINISHED"}
    assert (chrome.stencil_passes.mirror_surface, plain.stencil_passes.mirror_surface) == ("OPACITY", "MATERIAL")
