"""Executing a pass sequence on a device: the ``Device`` protocol, the draws a pass
becomes (``draw_calls``: transforms, per-pixel shaders, per-mesh culling), and the one
loop that runs a sequence on any device (``run_passes``)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np
import numpy.typing as npt

from .cameras import scissor_pixels
from .material_graph import triangle_gradients
from .passes import FULLSCREEN, ClearPass, DrawPass, Pass, PassKind
from .raster import CullMode, FragmentShader, PipelineState
from .shading import Light, MeshData, SceneData, corner_attributes, ray_state, shade, spot_cone, transform_light

__all__ = ["TWO_SIDED_KINDS", "Device", "DrawCall", "draw_calls", "mesh_pso", "normal_matrix", "pass_lights",
           "run_passes", "spot_falloff"]

FloatArray = npt.NDArray[np.float64]


class Device(Protocol):
    """What ``run_passes`` needs of a device: ``ReferenceDevice`` and ``GPUDevice`` both
    are one. A device may also offer ``draw_scene_pass(scene, draw) -> bool``."""

    width: int
    height: int

    def clear_render_target(self, rgba: Sequence[float], rects: Sequence[tuple[int, int, int, int]] | None = None) -> None: ...
    def clear_depth_stencil(self, depth: bool = True, stencil: bool = True, depth_value: float = 1.0, stencil_value: int = 0, rects: Sequence[tuple[int, int, int, int]] | None = None) -> None: ...
    def draw(self, triangles: npt.ArrayLike, pso: PipelineState, stencil_ref: int = 0, color: npt.ArrayLike = (1.0, 1.0, 1.0, 1.0), clip_distance: npt.ArrayLike | None = None, scissor: tuple[int, int, int, int] | None = None, fragment: FragmentShader | None = None) -> None: ...


def _fullscreen(depth: float) -> FloatArray:
    z = float(depth)
    quad = np.array(
        [[[-1, -1, z, 1], [1, -1, z, 1], [1, 1, z, 1]], [[-1, -1, z, 1], [1, 1, z, 1], [-1, 1, z, 1]]],
        dtype=np.float64,
    )
    return quad


def normal_matrix(m: FloatArray) -> FloatArray:
    """The matrix that carries normals under ``m`` (inverse transpose of its 3x3)."""
    a = np.asarray(m, dtype=np.float64)[:3, :3]
    # Cofactors by cross products: inv(A)^T has columns (a1 x a2, a2 x a0, a0 x a1) / det
    # for the columns a_i of A. No LAPACK call: on a busy 2-core machine its thread
    # pool cost ~0.4 ms per 3x3 inverse.
    cof = np.cross(a[:, [1, 2, 0]].T, a[:, [2, 0, 1]].T).T
    det = float(a[:, 0] @ cof[:, 0])
    if abs(det) < 1e-12:
        return np.eye(3)  # singular (flattening): shading is overridden anyway
    return np.asarray(cof / det)


def spot_falloff(light: Light, points: FloatArray) -> FloatArray:
    """A spot's cone falloff at world ``points`` (..., 3): ``shading.spot_cone`` (0
    outside the cone, Cycles' smoothstep across its blend), as ``shading.shade`` lights."""
    v = np.asarray(light.vector, dtype=np.float64)
    to_light = v[:3] - np.asarray(points, dtype=np.float64)
    to_light /= np.maximum(np.linalg.norm(to_light, axis=-1, keepdims=True), 1e-12)
    return spot_cone(light, to_light)


# Passes that draw what the camera sees of a surface: there a mesh whose material does
# not ask for Backface Culling is drawn without culling (both sides show, as in Blender).
# Mirror marks and surfaces stay one-sided (MirrorSpec.two_sided), and shadow passes keep
# their culls (they decide anti-shadows and double blending, not visibility).
TWO_SIDED_KINDS = frozenset({PassKind.OPAQUE, PassKind.REFLECT, PassKind.SHADOW_MARK, PassKind.UNLIGHT,
                             PassKind.TRANSPARENT})


def mesh_pso(draw: DrawPass, mesh: MeshData, scene: SceneData | None = None) -> PipelineState:
    """The pipeline state ``draw`` uses for ``mesh``: its own, or without culling for a
    two-sided mesh in a pass of ``TWO_SIDED_KINDS``.

    Except where culling is proved to change no pixel: a closed, outward-wound mesh that
    the pass's clip planes do not cut, seen by a perspective camera from outside its
    bounding box (in the pass's space: a reflection's eye is the reflected one). Along every ray from such an eye
    the mesh's nearest face is a front face, so each back-face fragment lies behind a
    front-face fragment of the same pixel and never shows (the depth test removes it in
    any order); culling it saves its shading. ``scene`` gives the eye (None: no culling).
    """
    pso = draw.pso
    if (draw.kind in TWO_SIDED_KINDS and not mesh.material.cull_backfaces
            and pso.rasterizer.cull_mode != CullMode.NONE):
        if (scene is not None and mesh.closed and _unclipped(draw, mesh) and _outside(scene, draw, mesh)
                and mesh.closed_outward):
            return pso
        return replace(pso, rasterizer=replace(pso.rasterizer, cull_mode=CullMode.NONE))
    return pso


def _unclipped(draw: DrawPass, mesh: MeshData) -> bool:
    """Whether the pass's clip planes (on source positions) keep the whole mesh: every
    corner of its bounding box on the kept side, so clipping cuts nothing open."""
    if not draw.clip_planes:
        return True
    corners = mesh.bounding_corners
    return all(bool(np.all(corners @ np.asarray(plane, dtype=np.float64) >= 0.0)) for plane in draw.clip_planes)


def _outside(scene: SceneData, draw: DrawPass, mesh: MeshData) -> bool:
    """Whether the camera (perspective) is outside the mesh's bounding box in the mesh's
    own space of ``draw`` (before the pass's matrix), with a margin."""
    projection = np.asarray(scene.camera.projection, dtype=np.float64)
    if projection[3, 3] != 0.0 and projection[3, 2] == 0.0:
        return False  # orthographic: rays start on the near plane, not at one point
    eye = np.array([*scene.camera.position, 1.0])
    if draw.matrix is not None:
        eye = np.linalg.solve(np.asarray(draw.matrix, dtype=np.float64), eye)
        if abs(eye[3]) < 1e-12:
            return False
        eye = eye / eye[3]
    corners = mesh.bounding_corners[:, :3]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    margin = 1e-6 * max(float(np.abs(corners).max()), 1.0)
    return bool(np.any(eye[:3] < lo - margin) or np.any(eye[:3] > hi + margin))


def pass_lights(scene: SceneData, draw: DrawPass) -> list[Light]:
    """The lights that shade ``draw`` (its ``lights`` subset), carried by its light matrix."""
    lights = [light for light in scene.lights if draw.lights is None or light.name in draw.lights]
    if draw.light_matrix is not None:
        lights = [transform_light(light, draw.light_matrix) for light in lights]
    return lights


@dataclass
class DrawCall:
    """One device draw of a pass: clip-space triangles (N, 3, 4), per-vertex attributes
    (N, 3, C), clip distances (N, 3, K) or None, the pipeline state and pixel shader."""

    pso: PipelineState
    clip: FloatArray
    attributes: FloatArray
    clip_distance: FloatArray | None
    fragment: FragmentShader | None


def _attenuated_shader(light: Light, rgba: FloatArray) -> FragmentShader:
    """The override colour, its alpha faded by ``light``'s cone at the fragment's world
    position (attributes: homogeneous world position); none outside the cone."""
    def shade_fragments(world: FloatArray, _front: npt.NDArray[np.bool_]) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        f = spot_falloff(light, world[:, :3] / world[:, 3:4])
        out = np.broadcast_to(rgba, (world.shape[0], 4)).copy()
        out[:, 3] *= f
        return out, f > 0.0

    return shade_fragments


def _lit_shader(mesh: MeshData, lights: list[Light], eye: FloatArray, ambient: tuple[float, float, float],
                alpha: float | None, matrix: FloatArray | None = None, pixel_size: float = 1e-3,
                ray: FloatArray | None = None) -> FragmentShader:
    """Per-pixel shading of ``mesh`` (``shading.shade``); attributes: world position (3),
    normal (3), texture coordinates (2); back faces lit with the flipped normal."""
    def shade_fragments(a: FloatArray, front: npt.NDArray[np.bool_]) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
        rgba = shade(a[:, 0:3], a[:, 3:6], mesh.material, lights, eye, ambient, a[:, 6:8], front, a[:, 8:], matrix,
                     pixel_size, mesh.object_linear, mesh.object_info, mesh.object_attributes, ray)
        if alpha is not None:
            rgba[:, 3] = alpha
        return rgba, np.ones(a.shape[0], dtype=bool)

    return shade_fragments


def carried_attributes(values: FloatArray, names: tuple[str, ...], m: FloatArray) -> FloatArray:
    """Graph attributes (..., 4 · k) as a pass's matrix ``m`` carries them: a world-space
    tangent (``tangent:<map>``) turns with the geometry, its sign flips with a mirror."""
    out = values
    lin = np.asarray(m, dtype=np.float64)[:3, :3]
    for i, name in enumerate(names):
        if name.startswith("tangent:"):
            if out is values:
                out = values.copy()
            out[..., 4 * i:4 * i + 3] = values[..., 4 * i:4 * i + 3] @ lin.T
            out[..., 4 * i + 3] *= np.sign(np.linalg.det(lin)) or 1.0
    return out


def derivative_attributes(points: FloatArray, values: FloatArray, shifted: tuple[int, ...]) -> list[FloatArray]:
    """What a graph with a Bump node reads beside each point, as per-corner attributes
    constant over each triangle (``shading.shade``): the world-space gradients (4 × 3)
    of the ``shifted`` attributes of ``values`` (T, 3, 4 · k), then the triangle's normal."""
    parts: list[FloatArray] = []
    corners = points.shape[1]
    for i in shifted:
        grads, _ = triangle_gradients(points, values[..., 4 * i:4 * i + 4])
        parts.append(np.repeat(grads.reshape(-1, 1, 12), corners, axis=1))
    normals = triangle_gradients(points, np.zeros(points.shape[:2] + (0,)))[1]
    parts.append(np.repeat(normals[:, None, :], corners, axis=1))
    return parts


def draw_calls(scene: SceneData, draw: DrawPass) -> list[DrawCall]:
    """The device draws that execute ``draw``, in submission order: unlit passes as one
    draw per run of meshes with the same pipeline state, lit passes one per mesh (its
    material is its pixel shader)."""
    if draw.geometry == (FULLSCREEN,):
        quad = _fullscreen(draw.fullscreen_depth)
        rgba = (1.0, 1.0, 1.0, 1.0) if draw.color is None else draw.color
        return [DrawCall(draw.pso, quad, np.broadcast_to(np.asarray(rgba, dtype=np.float64), (2, 3, 4)).copy(),
                         None, None)]
    m = np.eye(4) if draw.matrix is None else np.asarray(draw.matrix, dtype=np.float64)
    lights = pass_lights(scene, draw)
    ambient = scene.ambient if draw.ambient else (0.0, 0.0, 0.0)
    ray = ray_state(scene.camera, draw.level, draw.ray_plane, draw.light_matrix)  # (one per pass)
    planes = (np.stack([np.asarray(p, dtype=np.float64) for p in draw.clip_planes], axis=1)
              if draw.clip_planes else None)
    attenuated = None
    if draw.attenuate and draw.color is not None and lights and lights[0].kind == "SPOT":
        attenuated = _attenuated_shader(lights[0], np.asarray(draw.color, dtype=np.float64))
    calls: list[DrawCall] = []
    for name in draw.geometry:
        mesh = scene.meshes.get(name)
        if mesh is None:
            raise KeyError(f"pass {draw.label!r} draws unknown mesh {name!r}")
        t = mesh.triangles
        if t.shape[0] == 0:
            continue
        homog = np.concatenate([t, np.ones(t.shape[:2] + (1,))], axis=2)
        world = np.einsum("tvj,ij->tvi", homog, m)
        clip = np.einsum("tvj,ij->tvi", world, scene.camera.view_projection)
        distance = np.einsum("tvj,jk->tvk", homog, planes) if planes is not None else None
        pso = mesh_pso(draw, mesh, scene)
        if draw.color is None:
            nrm = mesh.corner_normals() @ normal_matrix(m).T
            uvs = mesh.uvs if mesh.uvs is not None else np.zeros(t.shape[:2] + (2,))
            graph = mesh.material.graph
            extra = [carried_attributes(corner_attributes(mesh, graph.attributes), graph.attributes, m)] \
                if graph is not None and graph.attributes else []
            points = world[..., :3] / world[..., 3:4]
            if graph is not None and graph.derivatives:
                extra += derivative_attributes(points, extra[0] if extra else np.zeros(t.shape[:2] + (0,)),
                                               graph.shifted)
            attrs = np.concatenate([points, nrm, uvs, *extra], axis=2)
            calls.append(DrawCall(pso, clip, attrs, distance, _lit_shader(mesh, lights, scene.camera.shading_eye,
                                                                          ambient, draw.alpha, m, scene.pixel_size,
                                                                          ray)))
            continue
        attrs = world if attenuated is not None else np.broadcast_to(
            np.asarray(draw.color, dtype=np.float64), t.shape[:2] + (4,))
        last = calls[-1] if calls else None
        if last is not None and last.pso == pso and (last.clip_distance is None) == (distance is None):
            last.clip = np.concatenate([last.clip, clip])
            last.attributes = np.concatenate([last.attributes, attrs])
            if distance is not None and last.clip_distance is not None:
                last.clip_distance = np.concatenate([last.clip_distance, distance])
        else:
            calls.append(DrawCall(pso, clip, np.array(attrs), distance, attenuated))
    return calls


def run_passes(
    device: Device,
    scene: SceneData,
    passes: Sequence[Pass],
    after_pass: Callable[[int, Pass, Device], None] | None = None,
) -> Device:
    """Execute ``passes`` in order on ``device``; ``after_pass(i, pass, device)`` may
    copy buffers after any pass (debugging, EXR layers, the inspector)."""
    for index, p in enumerate(passes):
        if isinstance(p, ClearPass):
            if p.color is not None:
                device.clear_render_target(p.color, p.rects)
            if p.depth or p.stencil:
                device.clear_depth_stencil(p.depth, p.stencil, p.depth_value, p.stencil_value, p.rects)
        else:
            # A device may execute scene passes itself (the GPU keeps meshes resident);
            # the result is the same as the draws of ``draw_calls``.
            fast = getattr(device, "draw_scene_pass", None)
            if fast is None or not fast(scene, p):
                scissor = scissor_pixels(p.scissor, device.width, device.height)
                for call in draw_calls(scene, p):
                    if call.fragment is not None:
                        device.draw(call.clip, call.pso, p.stencil_ref, call.attributes, call.clip_distance,
                                    scissor, fragment=call.fragment)
                    else:
                        device.draw(call.clip, call.pso, p.stencil_ref, call.attributes, call.clip_distance,
                                    scissor)
        if after_pass is not None:
            after_pass(index, p, device)
    return device
