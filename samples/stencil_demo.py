"""The book's StencilDemo (Luna, Introduction to 3D Game Programming with DirectX 12,
ch. 11) rebuilt in Blender from rigs.

The book is left-handed, Y up; Blender is right-handed, Z up: (x, y, z)_Blender =
(x, z, y)_book, and each triangle's order reversed. A checkered floor, a brick wall with
an opening holding an "ice" mirror (nothing behind it), a skull stand-in (Suzanne) that
moves left/right and up/down over the frame range (partly behind the mirror plane on one
frame, its shadow leaving the floor on another), three suns, the book's camera. The
mirror rig reflects the skull and the floor (so the skull's shadow shows in the mirror
too); the key light's shadow rig casts the skull onto the floor.

    python samples/stencil_demo.py [out.blend]                  # with the bpy module
    blender -b --python samples/stencil_demo.py -- [out.blend]  # inside Blender
"""

from __future__ import annotations

import math
import os
import sys

import bpy
from mathutils import Vector

FRAMES = (1, 3, 5, 7, 9)
# The skull's keys (Blender coordinates): the book's A/D (x) and W/S (up) moves.
# From the book's camera a skull at y = -5 shows in the mirror for x in [1.3, 9.4].
SKULL_KEYS = {
    1: (2.5, -5.0, 1.0),
    3: (3.5, -3.0, 1.6),
    5: (2.5, -0.25, 1.2),   # partly behind the mirror plane (y = 0): clipped in the mirror
    7: (7.0, -3.0, 0.9),    # its shadow falls past the floor's side edge (x = 7.5): confined
    9: (2.5, -5.0, 1.0),
}


def _material(name: str, rgba: tuple[float, float, float, float], texture: str | None = None) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = rgba
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    bsdf = nodes.get("Principled BSDF")
    bsdf.inputs["Base Color"].default_value = rgba
    bsdf.inputs["Roughness"].default_value = 0.8
    if "Alpha" in bsdf.inputs:
        bsdf.inputs["Alpha"].default_value = rgba[3]
    if texture is not None:  # generated, no image files
        coords = nodes.new("ShaderNodeTexCoord")
        tex = nodes.new("ShaderNodeTexChecker" if texture == "checker" else "ShaderNodeTexBrick")
        if texture == "checker":
            tex.inputs["Scale"].default_value = 8.0  # 4 x 4 tiles of 2 x 2 squares over the UVs
            tex.inputs["Color1"].default_value = (0.9, 0.9, 0.9, 1.0)
            tex.inputs["Color2"].default_value = (0.25, 0.25, 0.25, 1.0)
        else:
            tex.inputs["Scale"].default_value = 6.0
            tex.inputs["Color1"].default_value = (0.55, 0.2, 0.12, 1.0)
            tex.inputs["Color2"].default_value = (0.45, 0.15, 0.1, 1.0)
        links.new(coords.outputs["UV"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def _quad(name: str, corners: list[tuple[float, float, float]], mat: bpy.types.Material,
          coll: bpy.types.Collection, uv_scale: tuple[float, float] = (1.0, 1.0)) -> bpy.types.Object:
    """A quad from corners given counter-clockwise seen from its front, with UVs."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(corners, [], [(0, 1, 2, 3)])
    uv = mesh.uv_layers.new(name="UVMap")
    su, sv = uv_scale
    for loop, (u, v) in zip(mesh.loops, ((0, 0), (su, 0), (su, sv), (0, sv)), strict=True):
        uv.data[loop.index].uv = (u, v)
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(name, mesh)
    coll.objects.link(obj)
    return obj


def _sun(name: str, strength: float, travels: tuple[float, float, float], coll: bpy.types.Collection) -> bpy.types.Object:
    light = bpy.data.lights.new(name, "SUN")
    light.energy = strength
    obj = bpy.data.objects.new(name, light)
    # A sun shines along its local -Z: point -Z along the travel direction.
    obj.rotation_euler = (-Vector(travels)).to_track_quat("Z", "Y").to_euler()
    coll.objects.link(obj)
    return obj


def _select(active: bpy.types.Object, *others: bpy.types.Object) -> None:
    for obj in bpy.context.view_layer.objects:
        obj.select_set(False)
    for obj in (active, *others):
        obj.select_set(True)
    bpy.context.view_layer.objects.active = active


def build(scene: bpy.types.Scene | None = None, width: int = 1280, height: int = 720) -> bpy.types.Scene:
    """Populate ``scene`` (default: the context scene) with the demo and its rigs."""
    scene = scene or bpy.context.scene
    coll = scene.collection
    checker = _material("Checker Floor", (0.6, 0.6, 0.6, 1.0), "checker")
    bricks = _material("Bricks", (0.5, 0.18, 0.11, 1.0), "bricks")
    ice = _material("Ice", (0.7, 0.85, 1.0, 0.3))
    skull_mat = _material("Skull", (0.85, 0.82, 0.75, 1.0))
    floor = _quad("Floor", [(-3.5, -10, 0), (7.5, -10, 0), (7.5, 0, 0), (-3.5, 0, 0)], checker, coll, (4, 4))
    # The wall in the plane y = 0, facing the camera (-y), around the opening.
    _quad("Wall Left", [(-3.5, 0, 0), (-2.5, 0, 0), (-2.5, 0, 4), (-3.5, 0, 4)], bricks, coll, (0.2, 0.8))
    _quad("Wall Right", [(2.5, 0, 0), (7.5, 0, 0), (7.5, 0, 4), (2.5, 0, 4)], bricks, coll, (1.0, 0.8))
    _quad("Wall Top", [(-3.5, 0, 4), (7.5, 0, 4), (7.5, 0, 6), (-3.5, 0, 6)], bricks, coll, (2.2, 0.4))
    # Quads (x, 0, z) counter-clockwise seen from -y face -y: (a, b, c) with b - a = +x,
    # c - b = +z gives x × z = -y. The mirror fills the opening, nothing behind it.
    mirror = _quad("Mirror", [(-2.5, 0, 0), (2.5, 0, 0), (2.5, 0, 4), (-2.5, 0, 4)], ice, coll)
    mirror.stencil_passes.mirror_surface = "OPACITY"  # the book's ice: blended with one alpha
    mirror.stencil_passes.mirror_alpha = 0.3
    bpy.ops.mesh.primitive_monkey_add(size=2.0, location=SKULL_KEYS[1])
    skull = bpy.context.active_object
    skull.name = "Skull"
    skull.scale = (0.45, 0.45, 0.45)  # facing -y, the camera's side: the mirror shows its back
    skull.data.materials.append(skull_mat)
    bpy.ops.object.shade_smooth()
    if skull.name not in coll.objects:
        coll.objects.link(skull)
    for frame, location in SKULL_KEYS.items():
        skull.location = location
        skull.keyframe_insert("location", frame=frame)
    key = _sun("Key Light", 0.6, (0.577, 0.577, -0.577), coll)
    fill = _sun("Fill Light", 0.3, (-0.577, 0.577, -0.577), coll)
    back = _sun("Back Light", 0.15, (0.0, -0.707, -0.707), coll)
    fill.data.use_shadow = back.data.use_shadow = False  # the book shadows the key light only
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.sensor_fit = "VERTICAL"
    cam_data.angle = math.radians(45)
    cam_data.clip_start, cam_data.clip_end = 0.1, 100.0
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (-8.47, -7.96, 2.98)
    cam.rotation_euler = (Vector((0, 0, 0)) - cam.location).to_track_quat("-Z", "Y").to_euler()
    coll.objects.link(cam)
    scene.camera = cam
    # Ambient (the world colour) and the book's 0.7 grey clear colour (its Background).
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (0.25, 0.25, 0.35)
    if bpy.app.version < (5, 0, 0):
        world.use_nodes = True
    if world.node_tree is None or "Background" not in world.node_tree.nodes:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.7, 0.7, 0.7, 1.0)
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 1.0
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"  # the book shows its colours through sRGB, no tone curve
    scene.frame_start, scene.frame_end, scene.frame_step = FRAMES[0], FRAMES[-1], 2
    scene.frame_set(FRAMES[0])
    bpy.context.view_layer.update()
    # The rigs, made with the operators as an artist would.
    if hasattr(bpy.ops, "stencil_passes"):
        for name in ("Wall Left", "Wall Right", "Wall Top", "Floor"):
            scene.objects[name].stencil_passes.cast_shadow = False
        _select(mirror, skull, floor)
        bpy.ops.stencil_passes.add_mirror()
        _select(floor, skull, key)
        bpy.ops.stencil_passes.add_planar_shadow()
    return scene


def ensure_extension() -> None:
    """With the plain bpy module, register the extension from this checkout (inside
    Blender it is installed and enabled already)."""
    if "add_mirror" in dir(bpy.ops.stencil_passes):
        return
    import importlib.util

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("stencil_passes", os.path.join(root, "__init__.py"),
                                                  submodule_search_locations=[root])
    module = importlib.util.module_from_spec(spec)  # type: ignore[arg-type]
    sys.modules["stencil_passes"] = module
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    module.register()


def main(argv: list[str]) -> int:
    args = argv[argv.index("--") + 1:] if "--" in argv else argv[1:]
    ensure_extension()
    build(bpy.context.scene)
    if args:
        bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(args[0]))
        print(f"saved {os.path.abspath(args[0])}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
