"""The live viewport composite (README › The viewport composite) and the stencil view.

``composite_view`` runs the full pass sequence for any view (a 3D view's own view and
window matrices, or a camera's) and returns what the 3D view must show over Blender's
own drawing: an (H, W, 4) float32 premultiplied RGBA overlay, opaque exactly where the
stencil result differs from what Blender draws (visible mirror pixels, shadowed receiver
pixels, and the pixels where Blender would show a generated reflection or shadow
outside its mirror or off its receiver), transparent elsewhere, and the (H, W) uint8
mirror mask. Row 0 = top. The same function serves the draw handler (which uploads the
overlay as a texture and blends it over the region) and the headless tests.

Results are cached per view: a redraw with no change (same matrices, size, options and
no depsgraph or frame change, ``runtime.revision``) reuses the last one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import bpy
import numpy as np
import numpy.typing as npt

from . import runtime
from .blender_scene import SceneError
from .core.depth_stencil import ComparisonFunc, DepthStencilDesc, DepthStencilOpDesc, DepthWriteMask, StencilOp
from .core.passes import DrawPass, Pass, PassKind, camera_facing, d3d_from_gl_projection
from .core.raster import BlendDesc, CullMode, PipelineState, RasterizerDesc
from .core.shading import Camera, SceneData

__all__ = ["GENERATED_BIT", "CompositeResult", "composite_view", "false_colour", "stencil_legend"]

GENERATED_BIT = 0x20  # the composite's own stencil bit: Blender would show a generated object here
_CACHE: dict[Any, tuple[Any, CompositeResult]] = {}
_CACHE_SIZE = 8


@dataclass
class CompositeResult:
    """The composite of one view (row 0 = top): ``overlay`` premultiplied RGBA, opaque on
    mirror, shadow and masked generated pixels, zero elsewhere; ``stencil`` the mirror
    mask; ``color`` the sequence's colour read back where the overlay covers (the same
    array as ``overlay``'s RGB); ``shadow_mask`` light bits; ``generated`` the pixels
    where Blender's own drawing would show a generated object."""

    overlay: npt.NDArray[np.float32]
    stencil: npt.NDArray[np.uint8]
    color: npt.NDArray[np.float32]
    shadow_mask: npt.NDArray[np.uint32]
    generated: npt.NDArray[np.bool_]
    view_stencil: npt.NDArray[np.uint8] | None = None  # the raw stencil after the chosen pass
    view_image: npt.NDArray[np.float32] | None = None  # its false colours (``stencil_view_image``)
    # With ``gpu_colour``: the colour stayed on the GPU (``overlay`` and ``color`` are
    # zero); ``covered`` says where the overlay is opaque and ``device`` holds the colour
    # while its ``content_key`` is ``content_key``.
    covered: npt.NDArray[np.bool_] | None = None
    device: Any = None
    content_key: Any = None

    def colour_texture(self) -> Any:
        """The device's colour target holding this composite's colour, or None (another
        frame has been drawn into the device since, or the colour was read back)."""
        if self.device is None or getattr(self.device, "content_key", None) is not self.content_key:
            return None
        return self.device.color_texture


def _generated_passes(scene: SceneData, meshes: tuple[str, ...]) -> list[DrawPass]:
    """Where Blender's own drawing shows a generated reflection or shadow: drawn last,
    depth LESS_EQUAL against the final depth (the real world's, mirrors included),
    colour off, stencil bit GENERATED_BIT set. Closed meshes are drawn with their back
    faces culled (and dropped before drawing): along any ray a closed mesh's front face
    is nearer than its back face, so wherever a back face would pass the depth test the
    front face does too; the mask is the same, for half the fragments."""
    mark = DepthStencilOpDesc(StencilOp.KEEP, StencilOp.KEEP, StencilOp.REPLACE, ComparisonFunc.ALWAYS)
    depth_stencil = DepthStencilDesc(True, DepthWriteMask.ZERO, ComparisonFunc.LESS_EQUAL, True, 0xFF,
                                     GENERATED_BIT, mark, mark)
    closed = tuple(m for m in meshes if m in scene.meshes and scene.meshes[m].closed)
    passes = []
    for group, cull in ((tuple(m for m in meshes if m not in closed), CullMode.NONE), (closed, CullMode.BACK)):
        if group:
            pso = PipelineState(depth_stencil, BlendDesc.no_color(), RasterizerDesc(cull, front_counter_clockwise=True))
            passes.append(DrawPass("generated objects as Blender draws them", group, pso, stencil_ref=GENERATED_BIT,
                                   culled_facing=camera_facing(scene, None, cull), kind=PassKind.CUSTOM))
    return passes


def _matches(p: Pass, selector: tuple[str, int, int] | None) -> bool:
    """Whether ``p`` is of the selector's (kind, level); its third entry picks the n-th."""
    return selector is not None and str(p.kind) == selector[0] and p.level == selector[1]


def composite_view(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, view_matrix: Any, projection_matrix: Any,
                   width: int, height: int, *, viewport: bpy.types.SpaceView3D | None = None,
                   executor: str = "GPU", stencil_after: tuple[str, int, int] | None = None,
                   ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint8]]:
    """``(overlay, stencil)`` of the view (module docstring); ``view_matrix`` world →
    view and ``projection_matrix`` Blender's (GL) window matrix, e.g. ``region_3d``'s or a
    camera's. See ``composite`` for the whole result."""
    result = composite(scene, view_layer, view_matrix, projection_matrix, width, height, viewport=viewport,
                       executor=executor, stencil_after=stencil_after)
    return result.overlay, result.stencil


def composite(scene: bpy.types.Scene, view_layer: bpy.types.ViewLayer, view_matrix: Any, projection_matrix: Any,
              width: int, height: int, *, viewport: bpy.types.SpaceView3D | None = None, executor: str = "GPU",
              stencil_after: tuple[str, int, int] | None = None, gpu_colour: bool = False) -> CompositeResult:
    """The composite with its parts (colour, masks; ``stencil_after`` = (pass kind,
    level, n-th such pass) also keeps the raw stencil after that pass for the stencil
    view). ``gpu_colour``: leave the colour in the GPU device (the draw handler masks
    its texture on the GPU: no read-back, no upload), when the device can (one sample)."""
    from .frame import Rect, frame_settings, nonzero_box, pass_rect, read_stencil, run_frame, union_rect

    view = np.array(view_matrix, dtype=np.float64)
    proj = np.array(projection_matrix, dtype=np.float64)
    settings = frame_settings(scene, viewport=True, executor=executor)
    gpu_colour = gpu_colour and settings.executor == "GPU" and settings.sample_count == 1
    key = (scene.name, view_layer.name, view.tobytes(), proj.tobytes(), int(width), int(height), executor,
           stencil_after, repr(settings), viewport.as_pointer() if viewport is not None else 0, gpu_colour)
    cached = _CACHE.get(key)
    if cached is not None and cached[0] == runtime.revision_key(scene):
        return cached[1]
    with bpy.context.temp_override(scene=scene, view_layer=view_layer):
        depsgraph = bpy.context.evaluated_depsgraph_get()
    camera = Camera(view, d3d_from_gl_projection(proj))
    generated_passes: list[DrawPass] = []
    extracted_of: list[Any] = []

    def extend(extracted: Any, _passes: list[Pass]) -> list[Pass]:
        extracted_of.append(extracted)
        generated = tuple(m for spec in extracted.mirrors for m in spec.reflected) + tuple(
            m for r in extracted.receivers if r.shadows for parts in r.shadows.values() for m in parts)
        generated_passes.extend(_generated_passes(extracted.scene, tuple(dict.fromkeys(generated))))
        return list(generated_passes)

    seen: dict[str, int] = {}
    view_stencil: list[npt.NDArray[np.uint8]] = []
    generated_px = np.zeros((height, width), dtype=bool)
    generated_box: list[Rect] = []

    def after(index: int, p: Pass, dev: Any) -> None:
        if stencil_after is not None and _matches(p, stencil_after):
            count = seen.get(str(p.kind), 0)
            seen[str(p.kind)] = count + 1
            if count == stencil_after[2]:
                view_stencil.append(dev.stencil.copy())
        if generated_passes and p is generated_passes[-1]:
            # Read back only where the generated passes drew.
            box = union_rect([pass_rect(extracted_of[0], g, width, height) for g in generated_passes])
            assert box is not None
            left, top, right, bottom = box
            generated_px[top:bottom, left:right] = (read_stencil(dev, box) & GENERATED_BIT) != 0
            generated_box.append(box)

    covered = np.zeros((height, width), dtype=bool)
    covered_box: list[Rect | None] = []

    def covered_pixels(mirror_mask: npt.NDArray[np.uint32], shadow_mask: npt.NDArray[np.uint32],
                       mask_box: Rect | None) -> Rect | None:
        # Everything outside the boxes the masks and the generated pass wrote is zero.
        box = union_rect([b for b in (mask_box, *generated_box) if b is not None])
        if box is not None:
            left, top, right, bottom = box
            region = (slice(top, bottom), slice(left, right))
            covered[region] = (mirror_mask[region] > 0) | (shadow_mask[region] > 0) | generated_px[region]
            box = nonzero_box(covered, box)
        covered_box.append(box)
        return None if gpu_colour else box

    # Only the covered pixels' colour is read back (their bounding box).
    result = run_frame(scene, view_layer, depsgraph, width, height, settings, camera=camera, viewport=viewport,
                       skip_bad=True, extend=extend, after_pass=after, depth=False, color_box=covered_pixels)
    runtime.last_viewport_error = "; ".join(result.warnings)  # the sidebar shows it
    stencil = np.zeros((height, width), dtype=np.uint8)
    # Opaque where covered (premultiplied colour = colour), all zero elsewhere.
    overlay = result.color  # zero outside the covered pixels' box already
    if covered_box and covered_box[-1] is not None:
        left, top, right, bottom = covered_box[-1]
        box = (slice(top, bottom), slice(left, right))
        stencil[box] = np.minimum(result.mirror_mask[box], 255)  # the mirror mask lies in it
        if not gpu_colour:  # (else the colour and the mask meet on the GPU: ``draw_masked``)
            overlay[box] *= covered[box][..., None]
            overlay[box + (3,)] = covered[box]
    out = CompositeResult(overlay, stencil, result.color, result.shadow_mask, generated_px,
                          view_stencil[0] if view_stencil else None)
    if gpu_colour:
        out.covered, out.device, out.content_key = covered, result.device, object()
        result.device.content_key = out.content_key  # type: ignore[attr-defined]
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = (runtime.revision_key(scene), out)
    return out


def clear_cache() -> None:
    _CACHE.clear()


# -- the stencil view -------------------------------------------------------------------

def false_colour(stencil: npt.ArrayLike) -> npt.NDArray[np.float32]:
    """Stencil values 0–255 → distinct RGB colours (row 0 = top), 0 stays black; the
    mapping is invertible (``decode_false_colour``): R = value's low nibble, G = its high
    nibble, B = 1 − value/255, each quantised so a read-back decodes exactly."""
    s = np.asarray(stencil, dtype=np.uint8)
    rgb = np.zeros(s.shape + (3,), dtype=np.float32)
    nonzero = s != 0
    rgb[..., 0] = np.where(nonzero, (0.25 + (s & 0x0F) / 15.0 * 0.75), 0.0)
    rgb[..., 1] = np.where(nonzero, ((s >> 4) & 0x0F) / 15.0, 0.0)
    rgb[..., 2] = np.where(nonzero, 1.0 - s / 255.0 * 0.75, 0.0)
    return rgb


def decode_false_colour(rgb: npt.ArrayLike) -> npt.NDArray[np.uint8]:
    """The stencil values of a ``false_colour`` image."""
    c = np.asarray(rgb, dtype=np.float64)
    low = np.rint((c[..., 0] - 0.25) / 0.75 * 15.0).clip(0, 15).astype(np.uint8)
    high = np.rint(c[..., 1] * 15.0).clip(0, 15).astype(np.uint8)
    value = (high << 4) | low
    return np.where(c[..., 0] > 0.1, value, 0).astype(np.uint8)


def stencil_legend(stencil: npt.ArrayLike) -> list[tuple[int, tuple[float, float, float], int]]:
    """(value, colour, pixel count) of every value present, for the viewport legend."""
    values, counts = np.unique(np.asarray(stencil, dtype=np.uint8), return_counts=True)
    colours = false_colour(values)
    return [(int(v), (float(colours[i][0]), float(colours[i][1]), float(colours[i][2])), int(counts[i]))
            for i, v in enumerate(values)]


# -- the draw handler -------------------------------------------------------------------

_SHADER: Any = None
_BATCH: Any = None
_TEXTURES: dict[int, tuple[Any, Any]] = {}  # region pointer -> (result identity, texture)


def _draw_overlay(texture: Any) -> None:
    import gpu
    from gpu_extras.batch import batch_for_shader

    global _SHADER, _BATCH
    if _SHADER is None:
        _SHADER = gpu.shader.from_builtin("IMAGE")
        _BATCH = batch_for_shader(_SHADER, "TRIS", {
            "pos": ((-1, -1), (1, -1), (1, 1), (-1, -1), (1, 1), (-1, 1)),
            "texCoord": ((0, 0), (1, 0), (1, 1), (0, 0), (1, 1), (0, 1))})
    _blend_fullscreen(_SHADER, _BATCH, {"image": texture})


def _blend_fullscreen(shader: Any, batch: Any, samplers: dict[str, Any], images: dict[str, Any] | None = None
                      ) -> None:
    """Draw ``batch`` (a quad over the whole region) with ``shader`` and its textures
    (``samplers``) and images, blended premultiplied over what is there, no depth test."""
    import gpu
    from mathutils import Matrix

    with gpu.matrix.push_pop():
        gpu.matrix.load_identity()
        with gpu.matrix.push_pop_projection():
            gpu.matrix.load_projection_matrix(Matrix.Identity(4))
            gpu.state.blend_set("ALPHA_PREMULT")
            gpu.state.depth_test_set("NONE")
            shader.bind()
            for name, texture in samplers.items():
                shader.uniform_sampler(name, texture)
            for name, texture in (images or {}).items():
                shader.image(name, texture)
            batch.draw(shader)
            gpu.state.blend_set("NONE")


def stencil_view_image(result: CompositeResult, selector: tuple[str, int, int]) -> npt.NDArray[np.float32]:
    """The false-colour picture of the stencil after the selected pass (made once per
    composite), and its legend for the sidebar (``runtime.stencil_legend``: the values
    present, their colours and pixel counts). Without such a pass in the sequence, the
    mirror mask is shown and the sidebar says so."""
    if result.view_image is None:
        raw = result.view_stencil if result.view_stencil is not None else result.stencil
        image = np.ones(raw.shape + (4,), dtype=np.float32)
        image[..., :3] = false_colour(raw)
        result.view_image = image
        runtime.stencil_legend = stencil_legend(raw)
        kind, level, n = selector
        runtime.stencil_view_note = ("" if result.view_stencil is not None else
                                     f"No {kind} pass #{n} at level {level} in this sequence: showing the mirror mask")
    return result.view_image


def draw_callback() -> None:
    """``SpaceView3D`` POST_VIEW handler: overlay this view's stencil composite. Never
    raises into Blender's drawing (a bad rig is reported in the sidebar instead)."""
    context = bpy.context
    scene = context.scene
    settings = getattr(scene, "stencil_passes", None)
    if settings is None or not settings.viewport_composite:
        return
    region, r3d, space = context.region, context.region_data, context.space_data
    if region is None or r3d is None or region.width < 2 or region.height < 2:
        return
    import gpu

    try:
        selector = ((settings.stencil_view_pass, int(settings.stencil_view_level),
                     int(settings.stencil_view_occurrence)) if settings.stencil_view else None)
        result = composite(scene, context.view_layer, r3d.view_matrix, r3d.window_matrix, region.width,
                           region.height, viewport=space, stencil_after=selector, gpu_colour=selector is None)
    except (SceneError, ValueError, RuntimeError) as exc:
        runtime.last_viewport_error = str(exc)
        return
    key = region.as_pointer()
    if selector is None and result.device is not None:  # the colour stayed on the GPU
        texture = result.colour_texture()
        if texture is None:  # the pooled device has drawn another frame since: again
            clear_cache()
            result = composite(scene, context.view_layer, r3d.view_matrix, r3d.window_matrix, region.width,
                               region.height, viewport=space, gpu_colour=True)
            texture = result.colour_texture()
        if texture is not None:
            draw_masked(texture, _mask_texture(key, result))
            return
    image = stencil_view_image(result, selector) if selector is not None else result.overlay
    known = _TEXTURES.get(key)
    if known is None or known[0] is not image:
        flipped = np.ascontiguousarray(image[::-1])  # textures: row 0 = bottom
        buffer = gpu.types.Buffer("FLOAT", flipped.size, flipped.ravel())
        texture = gpu.types.GPUTexture((region.width, region.height), format="RGBA32F", data=buffer)
        _TEXTURES[key] = (image, texture)
        if len(_TEXTURES) > 8:
            _TEXTURES.pop(next(iter(_TEXTURES)))
    _draw_overlay(_TEXTURES[key][1])


def _mask_texture(key: int, result: CompositeResult) -> Any:
    """The composite's covered pixels as an R32F texture read as an image (row 0 = the
    top row, as the device's colour target), made once per composite."""
    import gpu

    known = _TEXTURES.get(key)
    if known is not None and known[0] is result:
        return known[1]
    assert result.covered is not None
    height, width = result.covered.shape
    values = np.ascontiguousarray(result.covered, dtype=np.float32)
    texture = gpu.types.GPUTexture((width, height), format="R32F",
                                   data=gpu.types.Buffer("FLOAT", values.size, values.ravel()))
    _TEXTURES[key] = (result, texture)
    if len(_TEXTURES) > 8:
        _TEXTURES.pop(next(iter(_TEXTURES)))
    return texture


_MASKED: Any = None


def draw_masked(colour: Any, mask: Any) -> None:
    """Blend the device's colour target over the current framebuffer where ``mask`` is
    set (premultiplied, opaque there), transparent elsewhere: the overlay drawn from the
    GPU's own colour (both textures have the image's top row first)."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    global _MASKED
    if _MASKED is None:
        info = gpu.types.GPUShaderCreateInfo()
        iface = gpu.types.GPUStageInterfaceInfo("stencil_passes_masked")
        iface.smooth("VEC2", "uv")
        info.vertex_in(0, "VEC2", "pos")
        info.vertex_out(iface)
        info.sampler(0, "FLOAT_2D", "overlay_colour")
        # The mask as an image, not a second sampler: Blender 5.3 bound both samplers of a
        # Python shader to one texture (the mask showed as the colour).
        info.image(0, "R32F", "FLOAT_2D", "overlay_mask", qualifiers={"READ"})
        info.fragment_out(0, "VEC4", "frag")
        info.vertex_source("void main() { uv = vec2(pos.x * 0.5 + 0.5, 0.5 - pos.y * 0.5); "
                           "gl_Position = vec4(pos, 0.0, 1.0); }")
        # Texel for pixel (both the size of the region): no filtering, no mip level to
        # pick (Blender 5.3 sampled a stale level of the device's target otherwise).
        info.fragment_source("void main() { ivec2 size = textureSize(overlay_colour, 0); "
                             "ivec2 p = ivec2(int(gl_FragCoord.x), size.y - 1 - int(gl_FragCoord.y)); "
                             "bool on = imageLoad(overlay_mask, p).r > 0.5; "
                             "frag = on ? vec4(texelFetch(overlay_colour, p, 0).rgb, 1.0) : vec4(0.0); }")
        shader = gpu.shader.create_from_info(info)
        batch = batch_for_shader(shader, "TRIS", {"pos": ((-1, -1), (1, -1), (1, 1), (-1, -1), (1, 1), (-1, 1))})
        _MASKED = (shader, batch)
    shader, batch = _MASKED
    _blend_fullscreen(shader, batch, {"overlay_colour": colour}, {"overlay_mask": mask})
    gpu.shader.unbind()


def free() -> None:
    global _SHADER, _BATCH, _MASKED
    _TEXTURES.clear()
    _RENDERED.clear()
    _SHADER = _BATCH = _MASKED = None
    clear_cache()


# -- Rendered shading (the engine's view_update / view_draw) ----------------------------

_RENDERED: dict[int, tuple[Any, Any]] = {}  # region pointer -> (what it shows, image or texture)


def rendered_update(engine: Any, context: bpy.types.Context, depsgraph: bpy.types.Depsgraph) -> None:
    """A change in a view in Rendered shading: the change tracker (``addon.handlers``)
    has seen it; the next ``rendered_draw`` renders anew."""
    runtime.note_any_change()


def rendered_draw(engine: Any, context: bpy.types.Context, depsgraph: bpy.types.Depsgraph) -> None:
    """Rendered shading: ``rendered_texture`` of this view drawn over the region through
    the scene's view transform (``bind_display_space_shader``). Never raises into
    Blender's drawing: a bad rig is reported in the sidebar."""
    import gpu
    from gpu_extras.presets import draw_texture_2d

    region, r3d, space = context.region, context.region_data, context.space_data
    if region is None or r3d is None or region.width < 2 or region.height < 2:
        return
    texture = rendered_texture(depsgraph, r3d.view_matrix, r3d.window_matrix, region.width, region.height,
                               space, region.as_pointer())
    if texture is None:
        return
    gpu.state.blend_set("ALPHA_PREMULT")
    engine.bind_display_space_shader(depsgraph.scene)
    draw_texture_2d(texture, (0, region.height), region.width, -region.height)  # its row 0 is the top row
    engine.unbind_display_space_shader()
    gpu.state.blend_set("NONE")


def rendered_texture(depsgraph: bpy.types.Depsgraph, view_matrix: Any, window_matrix: Any, width: int, height: int,
                     space: bpy.types.SpaceView3D | None = None, slot: int = 0) -> Any:
    """The stencil render of a view (the frame pipeline on the viewport ``depsgraph``,
    Blender's view and window matrices) as a GPU texture of scene-linear RGBA whose row
    0 is the image's top row: the GPU device's own colour target (no read-back), or an
    upload of the reference device's (or an MSAA resolve's) colour. Rendered again
    only when the view, size, a setting or the scene changed (``runtime.revision``);
    ``slot`` keeps one per region. None when the frame cannot be made (the reason in
    ``runtime.last_viewport_error``)."""
    import gpu

    from .frame import frame_settings, run_frame

    scene, view_layer = depsgraph.scene, depsgraph.view_layer
    settings = frame_settings(scene, viewport=True)
    view, proj = np.array(view_matrix, dtype=np.float64), np.array(window_matrix, dtype=np.float64)
    key = (runtime.revision_key(scene), view.tobytes(), proj.tobytes(), width, height, repr(settings))
    known = _RENDERED.get(slot)
    holder: Any
    if known is not None and known[0] == key:
        holder = known[1]
        if getattr(holder, "content_key", key) == key:  # a pooled device may hold another frame now
            return getattr(holder, "color_texture", holder)
    device_texture = settings.executor == "GPU" and settings.sample_count == 1
    try:
        result = run_frame(scene, view_layer, depsgraph, width, height, settings,
                           camera=Camera(view, d3d_from_gl_projection(proj)), viewport=space, skip_bad=True,
                           depth=False, color_box=(lambda *_: None) if device_texture else None)
    except (SceneError, ValueError, RuntimeError) as exc:
        runtime.last_viewport_error = str(exc)
        return None
    runtime.last_viewport_error = "; ".join(result.warnings)
    if device_texture:
        holder = result.device
        holder.content_key = key
    else:
        color = np.ascontiguousarray(result.color)
        holder = gpu.types.GPUTexture((width, height), format="RGBA32F",
                                      data=gpu.types.Buffer("FLOAT", color.size, color.ravel()))
    _RENDERED[slot] = (key, holder)
    if len(_RENDERED) > 8:
        _RENDERED.pop(next(iter(_RENDERED)))
    return getattr(holder, "color_texture", holder)
