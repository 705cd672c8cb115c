"""Build the classic stencil scene in Blender: floor, back wall, a mirror on the wall,
a sphere on a pedestal, one sun and a camera. Same layout as
``addon.core.primitives.classic_scene`` (Z up, metres)."""

from __future__ import annotations

import math

import bpy
from mathutils import Vector


def _material(name: str, rgba: tuple[float, float, float, float], roughness: float) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    mat.diffuse_color = rgba
    mat.roughness = roughness
    if bpy.app.version < (5, 0, 0):  # always on (and deprecated) in 5.0
        mat.use_nodes = True
    bsdf = mat.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = rgba
        bsdf.inputs["Roughness"].default_value = roughness
    return mat


def _mesh_object(name: str, verts: list[tuple[float, float, float]], faces: list[tuple[int, ...]],
                 mat: bpy.types.Material, collection: bpy.types.Collection) -> bpy.types.Object:
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.materials.append(mat)
    obj = bpy.data.objects.new(name, mesh)
    collection.objects.link(obj)
    return obj


def build(scene: bpy.types.Scene | None = None, width: int = 1280, height: int = 720) -> bpy.types.Scene:
    """Populate ``scene`` (default: the context scene) and return it."""
    scene = scene or bpy.context.scene
    coll = scene.collection
    floor = _mesh_object("Floor", [(-4, -4, 0), (4, -4, 0), (4, 4, 0), (-4, 4, 0)], [(0, 1, 2, 3)],
                         _material("Floor", (0.55, 0.5, 0.45, 1.0), 0.7), coll)
    _mesh_object("Wall", [(-4, 2, 0), (4, 2, 0), (4, 2, 3), (-4, 2, 3)], [(0, 1, 2, 3)],
                 _material("Wall", (0.35, 0.45, 0.6, 1.0), 0.8), coll)
    mirror = _mesh_object("Mirror", [(-1.5, 1.98, 0.5), (1.5, 1.98, 0.5), (1.5, 1.98, 2.5), (-1.5, 1.98, 2.5)],
                          [(0, 1, 2, 3)], _material("Mirror", (0.7, 0.8, 0.9, 1.0), 0.1), coll)
    bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.5, location=(0.3, 0.0, 1.1))
    sphere = bpy.context.active_object
    sphere.name = "Sphere"
    sphere.data.materials.append(_material("Sphere", (0.8, 0.25, 0.2, 1.0), 0.3))
    bpy.ops.object.shade_smooth()
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.3, 0.0, 0.3), scale=(0.5, 0.5, 0.6))
    pedestal = bpy.context.active_object
    pedestal.name = "Pedestal"
    pedestal.data.materials.append(scene.objects["Sphere"].data.materials[0])
    for obj in (sphere, pedestal):
        if obj.name not in coll.objects:
            coll.objects.link(obj)

    sun_data = bpy.data.lights.new("Sun", "SUN")
    sun_data.energy = 1.0
    sun = bpy.data.objects.new("Sun", sun_data)
    sun.rotation_euler = Vector((-0.4, -0.5, 1.0)).to_track_quat("Z", "Y").to_euler()
    sun.location = (0, 0, 6)
    coll.objects.link(sun)

    cam_data = bpy.data.cameras.new("Camera")
    cam_data.sensor_fit = "VERTICAL"
    cam_data.angle = math.radians(50)
    cam_data.clip_start, cam_data.clip_end = 0.1, 50.0
    cam = bpy.data.objects.new("Camera", cam_data)
    cam.location = (2.2, -5.5, 2.6)
    cam.rotation_euler = (Vector((0.0, 0.8, 1.0)) - cam.location).to_track_quat("-Z", "Y").to_euler()
    coll.objects.link(cam)
    scene.camera = cam

    if scene.world is None:
        scene.world = bpy.data.worlds.new("World")
    scene.world.color = (0.15, 0.15, 0.17)
    scene.render.resolution_x, scene.render.resolution_y = width, height
    scene.render.resolution_percentage = 100

    if hasattr(mirror, "stencil_passes"):
        mirror.stencil_passes.role = "MIRROR"
        mirror.stencil_passes.mirror_alpha = 0.3
        floor.stencil_passes.role = "RECEIVER"
        for name in ("Floor", "Wall"):
            scene.objects[name].stencil_passes.cast_shadow = False
    return scene
