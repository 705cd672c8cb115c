"""``GPUDevice``: the ``ReferenceDevice`` interface executed with Blender's ``gpu`` module.

Buffers: an RGBA32F colour texture, a DEPTH_COMPONENT32F depth texture (D24 is stored
as the float nearest to code / (2^24 - 1), which keeps the order of the codes) and an
R32UI stencil image. Each draw takes one of three paths:

A. *hardware*: the draw writes no stencil. The stencil test runs in the fragment shader
   (the image is constant during the draw), depth test/write and blending are the GPU's
   own, which keep submission order. Used when the depth func and blend exist in
   ``gpu.state``.
B. *atomic*: the draw writes stencil but no depth, its colour is one constant, and
   ``stencil_order_independent`` proves any fragment order gives D3D's result: the
   stencil is updated with compare-and-swap, depth is tested against a texture.
C. *ordered*: anything else. Per pixel, fragments are merged strictly by primitive
   index: one pass finds each pixel's next primitive (atomicMin), one merges it
   (stencil, depth and colour all in images); repeated until no fragment is left.

Geometry arrives two ways. ``draw`` takes clip-space triangles and per-vertex colours,
exactly like the reference device. ``draw_scene_pass`` (used by ``run_passes``) keeps a
pass sequence's meshes on the GPU: each mesh is uploaded once with shared corners, and
the pass's matrix, clip planes, lights and material arrive as one uniform block; the
vertex shader transforms and shades (the same Blinn-Phong as ``core.shading``). Scene
shaders are compiled per light kinds, clip plane count and stencil state (software
rasterizers execute both sides of every branch). Culling is the rasterizer's own
(``hardware_cull_mode``); a draw's scissor rect (``DrawPass.scissor``) is GL's scissor.

Stencil bounds: per stencil bit the device keeps a rectangle outside which that bit is
surely 0 (clears and stencil-writing draws grow it). ``untouched_where_zero`` tells,
for a draw's state, which bits being 0 prove a pixel unchanged; the draw is then
scissored to where those bits may be set (the reflection passes to the mirror, for
example), or skipped when they are 0 everywhere. No pixel differs.

MSAA (``sample_count`` 2, 4 or 8): one colour/depth/stencil plane per sample, each
rendered as a one-sample target whose geometry is shifted by minus that sample's
standard position (``ms_shift``), so its pixel centres are exactly the samples
(positions snap to 1/256 pixel, the offsets are sixteenths). The fragment shader reads
its varyings at the pixel's own centre (``AT_CENTRE``), so every sample of a pixel gets
the colour D3D shades once per pixel; depth and stencil are per sample. ``color`` is the
resolve, ``depth`` and ``stencil`` are sample 0, as on the reference device.

Writes through images are made visible to later draws by an explicit barrier (see
``_image_barrier``); llvmpipe, the only driver this was measured on, does not need it.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Iterator, Sequence

import gpu
import numpy as np
import numpy.typing as npt

from ..core.cameras import scissor_pixels
from ..core.depth_stencil import ComparisonFunc, StencilOp, stencil_order_independent, untouched_where_zero
from ..core.errors import StencilPassesError, TargetSizeError
from ..core.execution import mesh_pso, normal_matrix, pass_lights
from ..core.material_graph import RAY_PARTS, Graph
from ..core.passes import FULLSCREEN, DrawPass
from ..core.raster import (
    COLOR_FORMATS,
    Blend,
    BlendDesc,
    BlendOp,
    CullMode,
    PipelineState,
    check_sample_count,
    check_target_size,
    clip_rects,
    depth_bias,
    quantize_depth,
    resolve_samples,
    sample_offsets,
    scissor_rect,
    store_color,
    validate_clear_color,
    validate_clear_depth_stencil,
    validate_draw,
)
from ..core.shading import (
    BUMP_SHADOWING,
    IndexedMesh,
    Light,
    MeshData,
    SceneData,
    Texture,
    corner_attributes,
    ray_state,
    vertex_attributes,
)
from .caps import DriverCaps
from .caps import current as current_caps
from .context import ensure_gpu, gpu_state_guard
from .shaders import EARLY_DEPTH_BIAS, MAX_LIGHTS, SCENE_PASS_ROW_COUNT, SCENE_PASS_ROWS, shaders

Rect = tuple[int, int, int, int]  # (left, top, right, bottom) in pixels, row 0 = top


def _union(a: Rect | None, b: Rect | None) -> Rect | None:
    if a is None or b is None:
        return a if b is None else b
    return (min(a[0], b[0]), min(a[1], b[1]), max(a[2], b[2]), max(a[3], b[3]))


def _intersection(a: Rect | None, b: Rect | None) -> Rect | None:
    if a is None or b is None:
        return None
    r = (max(a[0], b[0]), max(a[1], b[1]), min(a[2], b[2]), min(a[3], b[3]))
    return r if r[0] < r[2] and r[1] < r[3] else None


def _area(r: Rect | None) -> int:
    return 0 if r is None else (r[2] - r[0]) * (r[3] - r[1])


def depth_span(points: npt.NDArray[np.float64]) -> tuple[float, float] | None:
    """(min, max) of D3D depth z/w over the convex hull of clip-space ``points``
    (..., 4), None when a point is not in front of the eye (w <= 0). z/w is linear-
    fractional, so over the hull its extremes are at the points."""
    w = points[..., 3]
    if w.size == 0 or not np.all(w > 0):
        return None
    d = points[..., 2] / w
    return float(d.min()), float(d.max())

_DEPTH_TESTS = {
    ComparisonFunc.LESS: "LESS",
    ComparisonFunc.LESS_EQUAL: "LESS_EQUAL",
    ComparisonFunc.EQUAL: "EQUAL",
    ComparisonFunc.GREATER: "GREATER",
    ComparisonFunc.GREATER_EQUAL: "GREATER_EQUAL",
    ComparisonFunc.ALWAYS: "ALWAYS",
}
MAX_CLIP_DISTANCES = 6  # what Blender enables at most


def hardware_blend_mode(desc: BlendDesc) -> str | None:
    """The ``gpu.state.blend_set`` mode equal to ``desc``, or None if there is none."""
    if not desc.blend_enable:
        return "NONE"
    rgb = (desc.src_blend, desc.dest_blend, desc.blend_op)
    alpha = (desc.src_blend_alpha, desc.dest_blend_alpha, desc.blend_op_alpha)
    over = (Blend.ONE, Blend.INV_SRC_ALPHA, BlendOp.ADD)
    add = (Blend.ONE, Blend.ONE, BlendOp.ADD)
    if rgb == (Blend.SRC_ALPHA, Blend.INV_SRC_ALPHA, BlendOp.ADD) and alpha == over:
        return "ALPHA"
    if rgb == over and alpha == over:
        return "ALPHA_PREMULT"
    if rgb == add and alpha == add:
        return "ADDITIVE_PREMULT"
    return None


def scene_pass_block(scene: SceneData, draw: DrawPass, m: npt.NDArray[np.float64],
                     lights: list[Light], placement: npt.NDArray[np.float64] | None = None) -> npt.NDArray[np.float32]:
    """The ``ScenePass`` uniform block of one pass (``shaders.SCENE_PASS_FIELDS``), as
    std140 float32 rows: matrices column-major, one 16-byte row per vec4, each field at
    its row of ``SCENE_PASS_ROWS``. The material rows are left for ``with_material`` (one
    copy of the block per mesh). ``placement``: the vertex buffer holds the mesh before
    this motion (``IndexedMesh.placed``): it joins the matrices, and the clip planes (on
    source positions) are carried back by it."""
    if placement is not None:
        m = m @ placement
    block = np.zeros(4 * SCENE_PASS_ROW_COUNT, dtype=np.float32)
    rows = block.reshape(-1, 4)
    row = SCENE_PASS_ROWS
    normal = np.eye(4)
    normal[:3, :3] = normal_matrix(m)
    for name, matrix in (("clip_from_source", scene.camera.view_projection @ m), ("world_from_source", m),
                         ("normal_matrix", normal)):
        rows[row[name]:row[name] + 4] = np.asarray(matrix).T  # column-major
    for i, plane in enumerate(draw.clip_planes):
        rows[row["clip_planes"] + i] = plane if placement is None else np.asarray(plane) @ placement
    rows[row["override_color"]] = draw.color if draw.color is not None else (0.0, 0.0, 0.0, 0.0)
    rows[row["eye"]] = scene.camera.shading_eye
    rows[row["ambient"]] = (*(scene.ambient if draw.ambient else (0.0, 0.0, 0.0)), 1.0)
    rows[row["camera_pixel"], 0] = scene.pixel_size
    ray = ray_state(scene.camera, draw.level, draw.ray_plane, draw.light_matrix)
    for name, field in (("plane", "ray_plane"), ("info", "ray_info"), ("axis", "ray_axis"), ("real", "real_from_world"),
                        ("view", "camera_view"), ("clip", "camera_clip")):
        start, shape = RAY_PARTS[name]
        part = ray[start:start + int(np.prod(shape))].reshape(shape)
        if part.ndim == 2:
            rows[row[field]:row[field] + 4] = part.T  # column-major
        else:
            rows[row[field]] = part
    # Whether a pass is lit and the lights' kinds are compiled into its shader.
    for i, light in enumerate(lights):
        axis = np.asarray(light.direction, dtype=np.float64)
        axis = axis / (np.linalg.norm(axis) or 1.0)
        rows[row["l_vec"] + i] = light.vector
        rows[row["l_col"] + i] = (*(np.asarray(light.color) * light.intensity), 0.0)
        outer = np.cos(light.spot_size / 2)
        rows[row["l_dir"] + i] = (*axis, outer)
        rows[row["l_spot"] + i, 0] = (1.0 - outer) * light.spot_blend  # shading.spot_cone
    return block


def with_material(block: npt.NDArray[np.float32], mesh: MeshData, draw: DrawPass) -> npt.NDArray[np.float32]:
    """A copy of a pass's block with ``mesh``'s material (mat_base, mat_emission, mat_params)."""
    out = block.copy()
    rows = out.reshape(-1, 4)
    mat = mesh.material
    rows[SCENE_PASS_ROWS["mat_base"]] = mat.base_color
    rows[SCENE_PASS_ROWS["mat_emission"]] = (*mat.emission, 0.0)
    rows[SCENE_PASS_ROWS["mat_params"]] = (mat.specular, mat.roughness if mat.model == "GGX" else mat.shininess,
                                           -1.0 if draw.alpha is None else draw.alpha,
                                           float(BUMP_SHADOWING.index(mat.bump_shadowing)))
    linear = np.eye(4)
    if mesh.object_linear is not None:
        linear[:3, :3] = mesh.object_linear
    at = SCENE_PASS_ROWS["object_linear"]
    rows[at:at + 4] = linear.T  # column-major
    if mesh.object_info is not None:
        at = SCENE_PASS_ROWS["object_color"]
        rows[at:at + 3] = np.asarray(mesh.object_info, dtype=np.float32).reshape(3, 4)
    if mesh.object_attributes is not None:
        at = SCENE_PASS_ROWS["object_attrs"]
        rows[at:at + 4] = np.asarray(mesh.object_attributes, dtype=np.float32).reshape(4, 4)
    return out


def _scene_format(attributes: int = 0) -> gpu.types.GPUVertFormat:
    """A scene mesh's vertex format: position, normal, UV, then a material graph's
    ``attributes`` (``ax<i>``, vec4 each)."""
    fmt = gpu.types.GPUVertFormat()
    fmt.attr_add(id="pos", comp_type="F32", len=3, fetch_mode="FLOAT")
    fmt.attr_add(id="nrm", comp_type="F32", len=3, fetch_mode="FLOAT")
    fmt.attr_add(id="uv", comp_type="F32", len=2, fetch_mode="FLOAT")
    for i in range(attributes):
        fmt.attr_add(id=f"ax{i}", comp_type="F32", len=4, fetch_mode="FLOAT")
    return fmt


def hardware_cull_mode(cull: CullMode, front_counter_clockwise: bool) -> str:
    """The ``gpu.state.face_culling_set`` mode discarding the triangles D3D culls.

    With ``front_facing_set(False)`` and the y flip of the vertex shaders, GL's front
    faces are the ones clockwise on screen; D3D's front faces are those too unless
    ``front_counter_clockwise``. GL decides facing by the sign of the same window-space
    area ``gl_FrontFacing`` reports, and zero-area triangles cover nothing in either
    API, so the rasterizer culls exactly what D3D culls (the shaders do not test again).
    """
    if cull == CullMode.NONE:
        return "NONE"
    gl_back_is_d3d_back = not front_counter_clockwise
    if cull == CullMode.BACK:
        return "BACK" if gl_back_is_d3d_back else "FRONT"
    return "FRONT" if gl_back_is_d3d_back else "BACK"


def _face_constants(pso: PipelineState, stencil_ref: int) -> dict[str, tuple[int, ...]]:
    ds = pso.depth_stencil
    bl = pso.blend
    faces = {}
    for name, face in (("stencil_front", ds.front_face), ("stencil_back", ds.back_face)):
        faces[name] = (int(face.stencil_func), int(face.stencil_fail_op),
                       int(face.stencil_depth_fail_op), int(face.stencil_pass_op))
    return {
        **faces,
        "stencil_ref_masks": (stencil_ref, ds.stencil_read_mask, ds.stencil_write_mask, int(ds.stencil_enable)),
        "depth_state": (int(ds.depth_enable), int(ds.depth_func), int(ds.writes_depth), 0),
        "raster_state": (int(pso.rasterizer.cull_mode), int(pso.rasterizer.front_counter_clockwise), 0, 0),
        "blend_rgb": (int(bl.blend_enable), int(bl.src_blend), int(bl.dest_blend), int(bl.blend_op)),
        "blend_alpha": (int(bl.src_blend_alpha), int(bl.dest_blend_alpha), int(bl.blend_op_alpha),
                     int(bl.render_target_write_mask)),
    }


class GPULimitError(StencilPassesError):
    """What this GPU executor cannot draw (too many lights, clip planes): the message
    names the limit and the way out."""


class GPUDevice:
    """Same interface and semantics as ``ReferenceDevice``; call ``free()`` when done.

    ``path_counts`` counts draws per path ("hardware", "atomic", "ordered") and
    ``ordered_iterations`` the merge passes the ordered path needed.
    """

    def __init__(self, width: int, height: int, depth_format: str = "D24_UNORM_S8_UINT",
                 color_format: str = "R32G32B32A32_FLOAT", sample_count: int = 1,
                 caps: DriverCaps | None = None):
        check_target_size(width, height, depth_format, "the GPU executor")
        self.sample_count = check_sample_count(sample_count)
        if color_format not in COLOR_FORMATS:
            raise ValueError(f"color_format must be one of {COLOR_FORMATS}, got {color_format!r}")
        # Stored as decoded float32 (as the reference device does); the shaders round
        # every colour write to the format (``shaders.color_defines``).
        self.color_format = color_format
        ensure_gpu()
        # Every path choice below comes from here (``caps``): probed, trimmed by the
        # self-test, or forced by a test.
        self.caps = caps if caps is not None else current_caps()
        limit = int(gpu.capabilities.max_texture_size_get())
        if int(width) > limit or int(height) > limit:
            raise TargetSizeError(
                f"{int(width)}×{int(height)} exceeds this GPU's maximum texture size of {limit} pixels per side: "
                "lower the resolution (or its %) in Output Properties, or use the reference device")
        self.width = int(width)
        self.height = int(height)
        self.depth_format = depth_format
        self._d24 = depth_format == "D24_UNORM_S8_UINT"
        size = (self.width, self.height)
        # Per sample: (colour, depth, stencil, depth+colour fb, colour fb, stencil fb) and
        # ms_shift; ``_use_sample`` makes one the current target.
        self._planes: list[tuple[gpu.types.GPUTexture, ...]] = []
        self._shifts: list[tuple[float, float, float, float]] = []
        for ox, oy in sample_offsets(self.sample_count):
            color = gpu.types.GPUTexture(size, format="RGBA32F")
            depth = gpu.types.GPUTexture(size, format="DEPTH_COMPONENT32F")
            stencil = gpu.types.GPUTexture(size, format="R32UI")
            self._planes.append((color, depth, stencil,
                                 gpu.types.GPUFrameBuffer(depth_slot=depth, color_slots=(color,)),
                                 gpu.types.GPUFrameBuffer(color_slots=(color,)),
                                 gpu.types.GPUFrameBuffer(color_slots=(stencil,))))
            # GL window y = D3D row (the vertex shaders flip y): both axes shift by -offset.
            self._shifts.append((-2.0 * ox / self.width, -2.0 * oy / self.height, -ox, -oy))
        self._use_sample(0)
        self._depth_dummy_fbs: dict[int, gpu.types.GPUFrameBuffer] = {}
        self.early_depth = self.caps.early_depth  # (``DriverCaps.early_depth``)
        self._ordered: dict[str, gpu.types.GPUTexture] | None = None
        # Vertex buffers of the meshes being drawn, keyed by their IndexedMesh (reused
        # across frames while the mesh cache keeps it) or MeshData; an entry goes with it.
        self._meshes: weakref.WeakKeyDictionary[object, gpu.types.GPUBatch] = (
            weakref.WeakKeyDictionary())
        self._vertex_buffers: weakref.WeakKeyDictionary[object, gpu.types.GPUVertBuf] = (
            weakref.WeakKeyDictionary())
        # Per IndexedMesh: face normals, and the batches without surely culled triangles
        # by ``culled_facing`` (a few: one light seen at a few levels).
        self._face_normals: weakref.WeakKeyDictionary[
            object, tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]] = (
            weakref.WeakKeyDictionary())
        self._facing: weakref.WeakKeyDictionary[object, dict[tuple[float, ...], tuple[gpu.types.GPUBatch, int]]] = (
            weakref.WeakKeyDictionary())
        self.mesh_uploads = 0  # vertex buffers built (for tests and benchmarks)
        self._textures: weakref.WeakKeyDictionary[object, gpu.types.GPUTexture] = weakref.WeakKeyDictionary()
        # Per mesh (as ``_meshes``): buffers that also carry material graphs' attributes.
        self._graph_meshes: weakref.WeakKeyDictionary[object, dict[tuple[str, ...], gpu.types.GPUBatch]] = (
            weakref.WeakKeyDictionary())
        self._drawn_now: weakref.WeakSet[object] = weakref.WeakSet()
        self._drawn_before: weakref.WeakSet[object] = weakref.WeakSet()
        # Scissor draws to where the stencil can let them change anything (module docstring).
        self.stencil_bounds = True
        self._shaders = shaders(self.caps.depth_write_declared)
        quad = np.array([[-1, -1], [3, -1], [-1, 3]], dtype=np.float32)
        fmt = gpu.types.GPUVertFormat()
        fmt.attr_add(id="pos", comp_type="F32", len=2, fetch_mode="FLOAT")
        vbo = gpu.types.GPUVertBuf(fmt, 3)
        vbo.attr_fill("pos", quad)
        self._fullscreen = gpu.types.GPUBatch(type="TRIS", buf=vbo)
        self._bits: list[Rect | None] = [None] * 8  # per stencil bit: where it may be 1
        # Image writes not yet made visible by a barrier: by atomic draws, by plain stores.
        self._atomics = self._stored = False
        self.reset()

    def reset(self, clear: bool = True) -> None:
        """Reset the counters and clear every buffer (colour 0, depth 1, stencil 0);
        ``clear=False`` leaves the buffers for a caller that clears them next."""
        self.path_counts = {"hardware": 0, "atomic": 0, "ordered": 0}
        # Meshes drawn before this frame are the stable ones (see draw_scene_pass).
        self._drawn_before = weakref.WeakSet(list(self._drawn_before) + list(self._drawn_now))
        self._drawn_now = weakref.WeakSet()
        self.ordered_iterations = 0
        self.bounded_draws = 0  # draws scissored by the stencil bounds
        self.skipped_draws = 0  # draws the stencil bounds proved to change nothing
        self.dropped_triangles = 0  # surely culled triangles never submitted (culled_facing)
        self.early_draws = 0  # atomic draws with the GPU's early depth test in front
        if clear:
            self.clear_render_target((0.0, 0.0, 0.0, 0.0))
            self.clear_depth_stencil()

    def _use_sample(self, index: int) -> None:
        """Make sample ``index``'s plane the target of clears, draws and reads."""
        (self._color, self._depth, self._stencil, self._fb, self._fb_color,
         self._fb_stencil) = self._planes[index]
        self._ms_shift = self._shifts[index]

    def _each_sample(self) -> Iterator[int]:
        """The samples, each made the current target in turn (sample 0 again after)."""
        try:
            for index in range(self.sample_count):
                self._use_sample(index)
                yield index
        finally:
            self._use_sample(0)

    def free(self) -> None:
        """Drop the GPU resources (textures go with their last reference)."""
        self._color = self._depth = self._stencil = None
        self._fb = self._fb_color = self._fb_stencil = None
        self._planes = []
        self._depth_dummy_fbs = {}
        self._ordered = None
        self._meshes.clear()
        self._vertex_buffers.clear()
        self._graph_meshes.clear()
        self._face_normals.clear()
        self._facing.clear()

    # -- clears ----------------------------------------------------------------------
    def _clear(self, color: Sequence[float] | None, depth: float | None, stencil: int | None,
               rects: Sequence[Rect] | None) -> None:
        if stencil is not None:  # the stencil bounds: a whole clear sets them, rects grow them
            full = (0, 0, self.width, self.height)
            if rects is None:
                self._bits = [full if stencil >> bit & 1 else None for bit in range(8)]
            else:
                for rect in clip_rects(rects, self.width, self.height):
                    for bit in range(8):
                        if stencil >> bit & 1:
                            self._bits[bit] = _union(self._bits[bit], _intersection(rect, full))
        if stencil is not None:
            self._sync_images()  # after earlier atomics: this clear's writes come last
        for _ in self._each_sample():
            self._clear_plane(color, depth, stencil, rects)
        if stencil is not None and rects is not None:
            self._stored = True

    def _clear_plane(self, color: Sequence[float] | None, depth: float | None, stencil: int | None,
                     rects: Sequence[Rect] | None) -> None:
        if rects is None:  # whole targets: the GPU's own clears, no shader
            if stencil is not None:
                self._stencil.clear(format="UINT", value=(int(stencil),))
            if color is not None or depth is not None:
                with gpu_state_guard(), self._fb.bind():
                    self._begin_target()
                    gpu.state.color_mask_set(True, True, True, True)
                    gpu.state.depth_mask_set(True)
                    kwargs: dict[str, object] = {}
                    if color is not None:
                        kwargs["color"] = tuple(color)
                    if depth is not None:
                        kwargs["depth"] = float(depth)
                    self._fb.clear(**kwargs)
            return
        sh = self._shaders.clear
        # A stencil-only clear must still run the fragment shader (see _draw_atomic).
        stencil_only = color is None and depth is None
        fb = self._ordered_images()["fb_dummy"] if stencil_only else self._fb
        with gpu_state_guard(), fb.bind():
            self._begin_target()
            gpu.state.blend_set("NONE")
            gpu.state.color_mask_set(*([color is not None or stencil_only] * 4))
            gpu.state.depth_test_set("ALWAYS" if depth is not None else "NONE")
            gpu.state.depth_mask_set(depth is not None)
            gpu.state.scissor_test_set(True)
            sh.bind()
            sh.uniform_float("clear_color", tuple(color) if color is not None else (0, 0, 0, 0))
            sh.uniform_float("clear_depth", float(depth) if depth is not None else 1.0)
            sh.uniform_int("clear_flags", (0, 0, int(stencil is not None), int(stencil or 0)))
            sh.image("stencil_img", self._stencil)
            for left, top, right, bottom in clip_rects(rects, self.width, self.height):
                if right <= left or bottom <= top:
                    continue
                # GL window y = D3D row (the vertex shaders flip y), so rects map 1:1.
                gpu.state.scissor_set(left, top, right - left, bottom - top)
                self._fullscreen.draw(sh)
            # Scissor state belongs to the framebuffer in Blender: reset it while bound.
            gpu.state.scissor_set(0, 0, self.width, self.height)
            gpu.state.scissor_test_set(False)

    def _image_barrier(self) -> None:
        """Make earlier image writes visible to later image loads, texture fetches and
        read-backs, as ``DriverCaps.barrier`` says: an empty compute dispatch, or nothing
        on a driver coherent without one."""
        if self.caps.barrier == "compute":
            gpu.compute.dispatch(self._shaders.barrier, 1, 1, 1)
        self._atomics = self._stored = False

    def _sync_images(self, atomic: bool = False) -> None:
        """The barrier, when image writes are pending and the next access needs them.
        Atomic draws (``atomic``) need none after atomic draws: their compare-and-swap
        loop retries on any stale load, and atomics on one image are coherent among
        themselves; any access needs one after plain stores (a clear with rects)."""
        if self._stored or (self._atomics and not atomic):
            self._image_barrier()

    def _begin_target(self) -> None:
        """Viewport and scissor of the framebuffer just bound (both are per framebuffer)."""
        gpu.state.viewport_set(0, 0, self.width, self.height)
        gpu.state.scissor_set(0, 0, self.width, self.height)
        gpu.state.scissor_test_set(False)

    def clear_render_target(self, rgba: Sequence[float], rects: Sequence[Rect] | None = None) -> None:
        value = store_color(validate_clear_color(rgba), self.color_format)
        self._clear(tuple(float(v) for v in value), None, None, rects)

    def clear_depth_stencil(self, depth: bool = True, stencil: bool = True, depth_value: float = 1.0,
                            stencil_value: int = 0, rects: Sequence[Rect] | None = None) -> None:
        s = validate_clear_depth_stencil(depth_value, stencil_value)
        stored = float(self._stored_depth(np.asarray([depth_value]))[0])
        if depth or stencil:
            self._clear(None, stored if depth else None, s if stencil else None, rects)

    def _stored_depth(self, depth: npt.NDArray[np.float64]) -> npt.NDArray[np.float32]:
        code = quantize_depth(depth, self.depth_format)
        if self._d24:
            return (code.astype(np.float64) / float(2**24 - 1)).astype(np.float32)
        return np.asarray(code, dtype=np.float32)

    # -- draws -----------------------------------------------------------------------
    def draw(self, triangles: npt.ArrayLike, pso: PipelineState, stencil_ref: int = 0,
             color: npt.ArrayLike = (1.0, 1.0, 1.0, 1.0), clip_distance: npt.ArrayLike | None = None,
             scissor: Rect | None = None, fragment: object | None = None) -> None:
        """Draw like ``ReferenceDevice.draw`` (same arguments, same result). A CPU pixel
        shader (``fragment``) cannot run here: the scene passes that need one (spot
        attenuation) run in ``draw_scene_pass``."""
        if fragment is not None:
            raise GPULimitError("The GPU executor shades per pixel only in scene passes: this pass has more clip "
                                f"planes than {MAX_CLIP_DISTANCES} or a depth bias; render it with the reference device")
        inputs = validate_draw(triangles, stencil_ref, color, clip_distance)
        if inputs is None:
            return
        scissor = scissor_rect(scissor, self.width, self.height)
        tris, ref, colors, cd = inputs
        n = tris.shape[0]
        clips = np.ones((n, 3, MAX_CLIP_DISTANCES), dtype=np.float32)
        clip_count = 0
        if cd is not None:
            clip_count = cd.shape[2]
            if clip_count > MAX_CLIP_DISTANCES:
                raise ValueError(f"the GPU executor takes at most {MAX_CLIP_DISTANCES} clip distances, got {clip_count}")
            clips[:, :, :clip_count] = cd
        bias = (depth_bias(tris, pso.rasterizer, "D24_UNORM_S8_UINT" if self._d24 else "D32_FLOAT_S8X24_UINT",
                           self.width, self.height) if pso.rasterizer.biased else None)
        batch = self._batch(tris, colors, clips, bias)
        uniform = bool(np.all(colors == colors[0, 0]))
        self._dispatch(batch, pso, ref, clip_count, uniform, lambda: _intersection(self._screen_rect(tris), scissor),
                       lambda path: self._shaders.generic(path, self.color_format, self.sample_count > 1), None,
                       lambda: depth_span(tris))

    def _dispatch(
        self,
        batch: gpu.types.GPUBatch,
        pso: PipelineState,
        ref: int,
        clip_count: int,
        uniform_color: bool,
        bounds: Callable[[], Rect | None],
        shader: Callable[[str], gpu.types.GPUShader],
        extra: Callable[[gpu.types.GPUShader], None] | None,
        span: Callable[[], tuple[float, float] | None] = lambda: None,
    ) -> None:
        """Pick the path for this state (module docstring) and draw ``batch`` with it.
        ``bounds`` gives a pixel rectangle holding every fragment of the draw (None: no
        fragment; the draw's scissor is applied there), ``shader``
        the shader of a path; ``extra`` sets the scene shaders' uniforms once bound;
        ``span`` the draw's depth range (``depth_span``), for the early-depth variant of
        the atomic path."""
        ds = pso.depth_stencil
        faces = {CullMode.NONE: (True, False), CullMode.BACK: (True,), CullMode.FRONT: (False,)}[
            pso.rasterizer.cull_mode]
        rect = self._stencil_scissor(pso, ref, faces, bounds())
        if rect is None:
            self.skipped_draws += 1
            return
        constants = _face_constants(pso, ref)
        constants["depth_state"] = (*constants["depth_state"][:3], int(self._d24))
        rs = constants["raster_state"]
        constants["raster_state"] = (rs[0], rs[1], 0, clip_count)
        blend_mode = hardware_blend_mode(pso.blend)
        depth_func = ds.depth_func if ds.depth_enable else ComparisonFunc.ALWAYS
        if self.color_format != "R32G32B32A32_FLOAT" and pso.blend.render_target_write_mask:
            blend_mode = None  # the format rounds each write: only the ordered path blends so
        if not ds.writes_stencil and blend_mode is not None and depth_func in _DEPTH_TESTS:
            path = "hardware"
        elif (ds.writes_stencil and not ds.writes_depth and blend_mode is not None
              and (uniform_color or pso.blend.render_target_write_mask == 0)
              and stencil_order_independent(ds, ref, faces)):
            path = "atomic"
        else:
            path = "ordered"
        if not self.caps.allows(path):
            path = "ordered"  # the exact fallback of every draw (``DriverCaps.paths``)
        self.path_counts[path] += 1
        early = False
        # Early depth only where a fragment failing the depth test changes nothing: its
        # depth-fail op, and its stencil-fail op (it may fail both), keep the stencil.
        if (path == "atomic" and self.early_depth and ds.depth_enable
                and ds.depth_func in (ComparisonFunc.LESS, ComparisonFunc.LESS_EQUAL)
                and all(op == StencilOp.KEEP for face in (ds.front_face, ds.back_face)
                        for op in (face.stencil_depth_fail_op, face.stencil_fail_op))):
            depths = span()
            early = depths is not None and depths[0] > 2 * EARLY_DEPTH_BIAS and depths[1] < 1 - 2 * EARLY_DEPTH_BIAS
        self.early_draws += int(early)
        sh = shader("atomic_early" if early else path)
        self._sync_images(atomic=path == "atomic")
        for _ in self._each_sample():  # MSAA: every sample's plane, the same fragments shifted
            if path == "hardware":
                assert blend_mode is not None
                self._draw_hardware(batch, pso, constants, blend_mode, sh, extra, rect)
            elif path == "atomic":
                assert blend_mode is not None
                self._draw_atomic(batch, pso, constants, blend_mode, sh, extra, rect, early)
            else:
                self._draw_ordered(batch, constants, rect, sh, extra)
        if ds.writes_stencil:
            for bit in range(8):
                if ds.stencil_write_mask >> bit & 1:
                    self._bits[bit] = _union(self._bits[bit], rect)

    def _stencil_scissor(self, pso: PipelineState, ref: int, faces: tuple[bool, ...],
                         bounds: Rect | None) -> Rect | None:
        """The part of ``bounds`` where the draw may change a pixel (None: nowhere).

        Outside the stencil bounds of a mask from ``untouched_where_zero`` the draw is
        proved to change nothing; of the masks, the one with the smallest area wins.
        """
        full = (0, 0, self.width, self.height)
        rect = _intersection(bounds, full)
        ds = pso.depth_stencil
        if rect is None or not (self.stencil_bounds and ds.stencil_enable):
            return rect
        writes = pso.blend.render_target_write_mask != 0 or ds.writes_depth
        best: Rect | None = rect
        for mask in untouched_where_zero(ds, ref, faces, writes):
            where: Rect | None = None
            for bit in range(8):
                if mask >> bit & 1:
                    where = _union(where, self._bits[bit])
            candidate = _intersection(rect, where)
            if _area(candidate) < _area(best):
                best = candidate
        if best is not None and best != rect:
            self.bounded_draws += 1  # (a draw left with nothing counts as skipped)
        return best

    @staticmethod
    def _raster_state(constants: dict[str, tuple[int, ...]]) -> None:
        """Clip planes in use, winding and face culling of a geometry draw (``raster_state``)."""
        cull, front_ccw, _mode, clip_count = constants["raster_state"]
        gpu.state.clip_distances_set(clip_count)  # only the planes in use
        gpu.state.front_facing_set(False)
        gpu.state.face_culling_set(hardware_cull_mode(CullMode(cull), bool(front_ccw)))

    def _scissor(self, rect: Rect) -> None:
        """Scissor the bound framebuffer to ``rect`` (after ``_begin_target``)."""
        if rect != (0, 0, self.width, self.height):
            gpu.state.scissor_set(rect[0], rect[1], rect[2] - rect[0], rect[3] - rect[1])
            gpu.state.scissor_test_set(True)

    # -- scene passes: meshes stay on the GPU, transformed and shaded there -------------
    def draw_scene_pass(self, scene: SceneData, draw: DrawPass) -> bool:
        """Execute ``draw`` of ``scene`` with GPU-resident meshes (see ``run_passes``).

        Same semantics as ``draw(*draw_inputs(scene, draw))`` with the transform and the
        per-vertex Blinn-Phong done in float32 in the vertex shader. Returns False (and
        draws nothing) when the pass is not of that kind: the caller then uses ``draw``.
        """
        if draw.geometry == (FULLSCREEN,) or len(draw.clip_planes) > MAX_CLIP_DISTANCES:
            return False
        if draw.pso.rasterizer.biased:
            return False  # a depth bias is per triangle: the clip-space path computes it
        if len(scene.lights) > MAX_LIGHTS and draw.color is None:
            raise GPULimitError(f"The scene has {len(scene.lights)} lights; the GPU executor shades with at most "
                                f"{MAX_LIGHTS}: hide some lights from the render, or use the reference device")
        m = np.eye(4) if draw.matrix is None else np.asarray(draw.matrix, dtype=np.float64)
        lights = pass_lights(scene, draw)
        block = scene_pass_block(scene, draw, m, lights)
        scissor = scissor_rect(scissor_pixels(draw.scissor, self.width, self.height), self.width, self.height)
        clip_from_source = scene.camera.view_projection @ m
        kinds = None if draw.color is not None else tuple(light.kind for light in lights)
        clips = len(draw.clip_planes)

        ds = draw.pso.depth_stencil
        state = (ds.stencil_enable, ds.front_face == ds.back_face, self._d24, self.color_format,
                 self.sample_count > 1)

        attenuate = draw.attenuate and draw.color is not None and bool(lights) and lights[0].kind == "SPOT"

        for name in draw.geometry:
            mesh = scene.meshes.get(name)
            if mesh is None:
                raise KeyError(f"pass {draw.label!r} draws unknown mesh {name!r}")
            if mesh.triangle_count == 0:  # (without making the triangles)
                continue
            placement = mesh.indexed.placed if mesh.indexed is not None else None
            graph = mesh.material.graph if kinds is not None else None
            owner: object
            if graph is not None and graph.attributes:
                # A material graph reads vertex attributes: the buffer that carries them.
                batch = self._graph_batch(mesh, graph.attributes)
                owner = mesh.indexed if mesh.indexed is not None else mesh
                mesh_block = block
                placement = None
            elif placement is not None and placement[0] in self._meshes:
                # A moved mesh whose first reading is on the GPU: drawn from that buffer
                # with the motion in its matrices, nothing uploaded.
                batch = self._meshes[placement[0]]
                owner = placement[0]
                mesh_block = scene_pass_block(scene, draw, m, lights, placement[1])
            else:
                batch = self._mesh_batch(mesh)
                owner = mesh.indexed if mesh.indexed is not None else mesh
                mesh_block = block
                placement = None
            pso = mesh_pso(draw, mesh, scene)
            texture = self._texture(mesh) if kinds is not None and graph is None else None
            samplers = [self._upload(t) for t in graph.textures] if graph is not None else []

            def shader(path: str, textured: bool = texture is not None,
                       graph: Graph | None = graph, ggx: bool = mesh.material.model == "GGX") -> gpu.types.GPUShader:
                return self._shaders.scene(path, kinds, clips, state, attenuate, textured, graph, ggx)

            if (draw.culled_facing is not None and owner in self._drawn_before and placement is None
                    and pso.rasterizer.cull_mode == draw.pso.rasterizer.cull_mode
                    and not (graph is not None and graph.attributes)):
                # A mesh kept from an earlier frame: the index buffer without its surely
                # culled triangles pays off. (A mesh just read draws whole: the rasterizer
                # culls exactly anyway. Nor a moved one: a new index buffer every frame
                # costs more than the rasterizer's own cull, measured.)
                batch = self._facing_batch(mesh, batch, draw.culled_facing)
            self._drawn_now.add(owner)
            ubo = gpu.types.GPUUniformBuf(with_material(mesh_block, mesh, draw))
            clip_corners = mesh.bounding_corners @ clip_from_source.T

            def extra(sh: gpu.types.GPUShader, ubo: gpu.types.GPUUniformBuf = ubo,
                      texture: gpu.types.GPUTexture | None = texture,
                      samplers: list[gpu.types.GPUTexture] = samplers) -> None:
                sh.uniform_block("sp", ubo)
                if texture is not None:
                    sh.uniform_sampler("base_tex", texture)
                for i, t in enumerate(samplers):
                    sh.uniform_sampler(f"gtex{i}", t)

            def bounds(c: npt.NDArray[np.float64] = clip_corners) -> Rect | None:
                return _intersection(self._screen_rect(c), scissor)

            def span(c: npt.NDArray[np.float64] = clip_corners) -> tuple[float, float] | None:
                return depth_span(c)

            self._dispatch(batch, pso, draw.stencil_ref, clips, draw.color is not None, bounds, shader, extra, span)
        return True

    def _texture(self, mesh: MeshData) -> gpu.types.GPUTexture | None:
        """The mesh's base-colour texture on the GPU (RGBA32F texels, as
        ``shading.Texture``; sampled with texelFetch, bilinear in the shader), uploaded
        once per ``Texture``; None without a texture or UVs."""
        tex = mesh.material.texture
        if tex is None or (mesh.uvs is None and (mesh.indexed is None or mesh.indexed.uvs is None)):
            return None
        return self._upload(tex)

    def _upload(self, tex: Texture) -> gpu.types.GPUTexture:
        """``tex`` on the GPU (RGBA32F texels), uploaded once per ``Texture``."""
        cached = self._textures.get(tex)
        if cached is None:
            h, w = tex.texels.shape[:2]
            data = np.ascontiguousarray(tex.texels, dtype=np.float32).ravel()
            cached = gpu.types.GPUTexture((w, h), format="RGBA32F", data=gpu.types.Buffer("FLOAT", data.size, data))
            self._textures[tex] = cached
        return cached

    def _graph_batch(self, mesh: MeshData, names: tuple[str, ...]) -> gpu.types.GPUBatch:
        """The mesh's vertex buffer with a material graph's attributes (``ax<i>``, vec4
        each) after position, normal and UV; built once per mesh and attribute list."""
        owner: object = mesh.indexed if mesh.indexed is not None else mesh
        known = self._graph_meshes.setdefault(owner, {})
        cached = known.get(names)
        if cached is not None:
            return cached
        fmt = _scene_format(len(names))
        ix = mesh.indexed
        if ix is not None:
            pos, nrm = ix.vertices, ix.normals
            uvs = ix.uvs if ix.uvs is not None else np.zeros((pos.shape[0], 2))
            values = vertex_attributes(ix, names)
        else:
            pos, nrm = mesh.triangles.reshape(-1, 3), mesh.corner_normals().reshape(-1, 3)
            uvs = mesh.uvs.reshape(-1, 2) if mesh.uvs is not None else np.zeros((pos.shape[0], 2))
            values = corner_attributes(mesh, names).reshape(pos.shape[0], -1)
        vbo = gpu.types.GPUVertBuf(fmt, pos.shape[0])
        vbo.attr_fill("pos", np.ascontiguousarray(pos, dtype=np.float32))
        vbo.attr_fill("nrm", np.ascontiguousarray(nrm, dtype=np.float32))
        vbo.attr_fill("uv", np.ascontiguousarray(uvs, dtype=np.float32))
        for i in range(len(names)):
            vbo.attr_fill(f"ax{i}", np.ascontiguousarray(values[:, 4 * i:4 * i + 4], dtype=np.float32))
        if ix is not None:
            ibo = gpu.types.GPUIndexBuf(type="TRIS", seq=np.ascontiguousarray(ix.indices, dtype=np.int32))
            batch = gpu.types.GPUBatch(type="TRIS", buf=vbo, elem=ibo)
        else:
            batch = gpu.types.GPUBatch(type="TRIS", buf=vbo)
        known[names] = batch
        self.mesh_uploads += 1
        return batch

    def _mesh_batch(self, mesh: MeshData) -> gpu.types.GPUBatch:
        """The mesh's vertex buffer, built once while the same ``MeshData`` is drawn."""
        # Keyed by the IndexedMesh the mesh cache hands out again while the object is
        # unchanged (a MeshData is made anew for every frame, its arrays are views).
        owner: object = mesh.indexed if mesh.indexed is not None else mesh
        cached = self._meshes.get(owner)
        if cached is not None:
            return cached
        fmt = _scene_format()
        if mesh.indexed is not None:
            # Shared corners: each distinct (position, normal) is transformed and shaded once.
            ix = mesh.indexed
            vbo = gpu.types.GPUVertBuf(fmt, ix.vertices.shape[0])
            vbo.attr_fill("pos", np.ascontiguousarray(ix.vertices, dtype=np.float32))
            vbo.attr_fill("nrm", np.ascontiguousarray(ix.normals, dtype=np.float32))
            uvs = ix.uvs if ix.uvs is not None else np.zeros((ix.vertices.shape[0], 2))
            vbo.attr_fill("uv", np.ascontiguousarray(uvs, dtype=np.float32))
            ibo = gpu.types.GPUIndexBuf(type="TRIS", seq=np.ascontiguousarray(ix.indices, dtype=np.int32))
            batch = gpu.types.GPUBatch(type="TRIS", buf=vbo, elem=ibo)
            self._vertex_buffers[ix] = vbo
        else:
            vbo = gpu.types.GPUVertBuf(fmt, mesh.triangles.shape[0] * 3)
            vbo.attr_fill("pos", np.ascontiguousarray(mesh.triangles.reshape(-1, 3), dtype=np.float32))
            vbo.attr_fill("nrm", np.ascontiguousarray(mesh.corner_normals().reshape(-1, 3), dtype=np.float32))
            uvs = mesh.uvs if mesh.uvs is not None else np.zeros(mesh.triangles.shape[:2] + (2,))
            vbo.attr_fill("uv", np.ascontiguousarray(uvs.reshape(-1, 2), dtype=np.float32))
            batch = gpu.types.GPUBatch(type="TRIS", buf=vbo)
        self._meshes[owner] = batch
        self.mesh_uploads += 1
        return batch

    def _facing_batch(self, mesh: MeshData, full: gpu.types.GPUBatch,
                      facing: tuple[float, float, float, float, float]) -> gpu.types.GPUBatch:
        """``full`` without the triangles the pass's rasterizer culls anyway (see
        ``DrawPass.culled_facing``), sharing its vertex buffer; kept while the mesh and
        the camera (or light) stay the same. A software rasterizer pays nearly as much
        for a culled triangle as for a drawn one: this halves a closed mesh's draws."""
        ix = mesh.indexed
        if ix is None:
            return full
        return self._facing_batch_of(ix, full, facing)

    def _facing_batch_of(self, ix: IndexedMesh, full: gpu.types.GPUBatch,
                         facing: tuple[float, float, float, float, float]) -> gpu.types.GPUBatch:
        """``_facing_batch`` of the indexed mesh whose vertex buffer ``full`` draws."""
        known = self._facing.setdefault(ix, {})
        if facing in known:
            batch, dropped = known[facing]
            self.dropped_triangles += dropped
            return batch
        normals = self._face_normals.get(ix)
        if normals is None:
            v = ix.vertices[ix.indices]
            n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
            radius = float(np.abs(ix.vertices).max()) if ix.vertices.size else 0.0
            normals = (n, np.einsum("ij,ij->i", n, v[:, 0]), np.linalg.norm(n, axis=1) * max(radius, 1.0))
            self._face_normals[ix] = normals
        n, n_dot_p, n_scale = normals
        light, sign = np.asarray(facing[:4], dtype=np.float64), facing[4]
        dot = n @ light[:3] - light[3] * n_dot_p  # n · (L.xyz − L.w p)
        # |L.xyz − L.w p| <= |L.xyz| + |L.w| · max|p|: a generous margin, so a triangle
        # anywhere near edge-on is kept and the rasterizer decides.
        scale = n_scale * (float(np.linalg.norm(light[:3])) + abs(float(light[3])))
        keep = sign * dot >= -1e-5 * scale
        if keep.all():
            batch = full
        else:
            ibo = gpu.types.GPUIndexBuf(type="TRIS", seq=np.ascontiguousarray(ix.indices[keep], dtype=np.int32))
            batch = gpu.types.GPUBatch(type="TRIS", buf=self._vertex_buffers[ix], elem=ibo)
        if len(known) >= 4:
            known.pop(next(iter(known)))  # a moving light: keep the latest few
        dropped = int(keep.size - keep.sum())
        known[facing] = (batch, dropped)
        self.dropped_triangles += dropped
        return batch

    def _batch(self, tris: npt.NDArray[np.float64], colors: npt.NDArray[np.float64],
               clips: npt.NDArray[np.float32], bias: npt.NDArray[np.float64] | None = None) -> gpu.types.GPUBatch:
        n = tris.shape[0]
        fmt = gpu.types.GPUVertFormat()
        fmt.attr_add(id="pos", comp_type="F32", len=4, fetch_mode="FLOAT")
        fmt.attr_add(id="col", comp_type="F32", len=4, fetch_mode="FLOAT")
        fmt.attr_add(id="clip_a", comp_type="F32", len=4, fetch_mode="FLOAT")
        fmt.attr_add(id="clip_b", comp_type="F32", len=4, fetch_mode="FLOAT")
        fmt.attr_add(id="tid", comp_type="I32", len=1, fetch_mode="INT")
        fmt.attr_add(id="zc", comp_type="F32", len=4, fetch_mode="FLOAT")
        fmt.attr_add(id="zlow", comp_type="F32", len=2, fetch_mode="FLOAT")
        vbo = gpu.types.GPUVertBuf(fmt, n * 3)
        vbo.attr_fill("pos", np.ascontiguousarray(tris.reshape(-1, 4), dtype=np.float32))
        vbo.attr_fill("col", np.ascontiguousarray(colors.reshape(-1, 4), dtype=np.float32))
        flat_clips = clips.reshape(-1, MAX_CLIP_DISTANCES)
        vbo.attr_fill("clip_a", np.ascontiguousarray(flat_clips[:, :4]))
        clip_b = np.ones((flat_clips.shape[0], 4), dtype=np.float32)
        clip_b[:, :2] = flat_clips[:, 4:]
        vbo.attr_fill("clip_b", clip_b)
        vbo.attr_fill("tid", np.repeat(np.arange(n, dtype=np.int32), 3))
        flat = tris.reshape(-1, 4)
        # (z, w - z) in float64: w - z of a far vertex keeps its digits this way. A D32
        # depth bias b, constant over a triangle, enters as z + b·w: still linear in clip
        # space, so the interpolated z/w is the fragment's depth plus b (clipping stays
        # unbiased). A D24 bias goes in code units, b·(2^24 - 1), flat (``fragment_depth``).
        z = flat[:, 2].copy()
        whole = rest = np.zeros(z.shape)
        if bias is not None and self._d24:
            codes = np.repeat(bias, 3) * float(2**24 - 1)
            whole = np.rint(codes)
            rest = codes - whole  # small: float32 keeps its digits
        elif bias is not None:
            z += np.repeat(bias, 3) * flat[:, 3]
        zc = np.stack([z, flat[:, 3] - z, whole, rest], axis=1)
        stored = zc.astype(np.float32)
        vbo.attr_fill("zc", stored)
        # What float32 drops of z and w - z: the D24 rounding sees it (``fragment_depth``).
        vbo.attr_fill("zlow", np.ascontiguousarray(zc[:, :2] - stored[:, :2], dtype=np.float32))
        return gpu.types.GPUBatch(type="TRIS", buf=vbo)

    @staticmethod
    def _set_constants(sh: gpu.types.GPUShader, constants: dict[str, tuple[int, ...]]) -> None:
        for name, value in constants.items():
            try:
                sh.uniform_int(name, value)
            except ValueError:
                pass  # the compiler dropped a constant this shader does not use

    def _color_mask(self, pso: PipelineState) -> None:
        m = pso.blend.render_target_write_mask
        gpu.state.color_mask_set(bool(m & 1), bool(m & 2), bool(m & 4), bool(m & 8))

    def _draw_hardware(self, batch: gpu.types.GPUBatch, pso: PipelineState,
                       constants: dict[str, tuple[int, ...]], blend_mode: str,
                       sh: gpu.types.GPUShader, extra: Callable[[gpu.types.GPUShader], None] | None,
                       rect: Rect) -> None:
        ds = pso.depth_stencil
        with gpu_state_guard(), self._fb.bind():
            self._begin_target()
            self._scissor(rect)
            self._raster_state(constants)
            gpu.state.blend_set(blend_mode)
            self._color_mask(pso)
            if ds.depth_enable:
                gpu.state.depth_test_set(_DEPTH_TESTS[ds.depth_func])
                gpu.state.depth_mask_set(ds.writes_depth)
            else:
                gpu.state.depth_test_set("ALWAYS")
                gpu.state.depth_mask_set(False)
            self._bind(sh, constants, extra)
            batch.draw(sh)
            self._begin_target()  # scissor state belongs to the framebuffer: reset it

    def _bind(self, sh: gpu.types.GPUShader, constants: dict[str, tuple[int, ...]],
              extra: Callable[[gpu.types.GPUShader], None] | None) -> None:
        """Bind a geometry shader with its state constants, scene uniforms and stencil."""
        sh.bind()
        self._set_constants(sh, constants)
        sh.uniform_float("ms_shift", self._ms_shift)
        if extra is not None:
            extra(sh)
        sh.image("stencil_img", self._stencil)

    def _draw_atomic(self, batch: gpu.types.GPUBatch, pso: PipelineState,
                     constants: dict[str, tuple[int, ...]], blend_mode: str,
                     sh: gpu.types.GPUShader, extra: Callable[[gpu.types.GPUShader], None] | None,
                     rect: Rect, early: bool = False) -> None:
        # With every colour channel masked llvmpipe skips the fragment shader, image
        # writes included: such draws render into a scratch target instead
        # (``DriverCaps.scratch_target``).
        no_color = pso.blend.render_target_write_mask == 0 and self.caps.scratch_target
        if early:  # the depth buffer attached (only read: its writes are off) for the early test
            fb = self._depth_dummy_fb() if no_color else self._fb
        else:
            fb = self._ordered_images()["fb_dummy"] if no_color else self._fb_color
        with gpu_state_guard(), fb.bind():
            self._begin_target()
            self._scissor(rect)
            self._raster_state(constants)
            gpu.state.blend_set("NONE" if no_color else blend_mode)
            if not no_color:
                self._color_mask(pso)
            gpu.state.depth_test_set("LESS_EQUAL" if early else "NONE")
            gpu.state.depth_mask_set(False)
            self._bind(sh, constants, extra)
            sh.uniform_sampler("depth_tex", self._depth)
            batch.draw(sh)
            self._begin_target()  # scissor state belongs to the framebuffer: reset it
        self._atomics = True  # made visible when something else needs it (_sync_images)

    def _depth_dummy_fb(self) -> gpu.types.GPUFrameBuffer:
        """The current sample's depth with the scratch colour target (made once)."""
        fbs = self._depth_dummy_fbs
        key = id(self._depth)
        if key not in fbs:
            fbs[key] = gpu.types.GPUFrameBuffer(depth_slot=self._depth, color_slots=(self._ordered_images()["dummy"],))
        return fbs[key]

    def _screen_rect(self, tris: npt.NDArray[np.float64]) -> Rect:
        """A pixel rectangle (left, top, right, bottom) holding every fragment of the
        clip-space points ``tris`` (..., 4) and of their convex hull: the box of the
        projected points when all lie in front of the eye, else everything."""
        w = tris[..., 3]
        if w.size == 0 or not np.all(w > 0):
            return (0, 0, self.width, self.height)
        x = (tris[..., 0] / w + 1) * 0.5 * self.width
        y = (1 - tris[..., 1] / w) * 0.5 * self.height
        x0 = int(np.clip(np.floor(x.min()) - 1, 0, self.width))
        x1 = int(np.clip(np.ceil(x.max()) + 1, 0, self.width))
        y0 = int(np.clip(np.floor(y.min()) - 1, 0, self.height))
        y1 = int(np.clip(np.ceil(y.max()) + 1, 0, self.height))
        return (x0, y0, x1, y1)

    def _ordered_images(self) -> dict[str, gpu.types.GPUTexture]:
        if self._ordered is None:
            size = (self.width, self.height)
            images = {
                "depth_img": gpu.types.GPUTexture(size, format="R32F"),
                "next_img": gpu.types.GPUTexture(size, format="R32UI"),
                "done_img": gpu.types.GPUTexture(size, format="R32UI"),
                "count_img": gpu.types.GPUTexture((1, 1), format="R32UI"),
                "dummy": gpu.types.GPUTexture(size, format="R8"),
            }
            images["fb_dummy"] = gpu.types.GPUFrameBuffer(color_slots=(images["dummy"],))
            images["fb_count"] = gpu.types.GPUFrameBuffer(color_slots=(images["count_img"],))
            self._ordered = images
        return self._ordered

    def _draw_ordered(self, batch: gpu.types.GPUBatch, constants: dict[str, tuple[int, ...]],
                      rect: Rect, sh: gpu.types.GPUShader,
                      extra: Callable[[gpu.types.GPUShader], None] | None) -> None:
        img = self._ordered_images()

        def begin() -> None:  # the copies in and out touch only the draw's rectangle
            self._begin_target()
            gpu.state.scissor_set(rect[0], rect[1], rect[2] - rect[0], rect[3] - rect[1])
            gpu.state.scissor_test_set(True)

        count = np.zeros(1, dtype=np.uint32)
        count_buf = gpu.types.Buffer("UINT", 1, count)
        img["done_img"].clear(format="UINT", value=(0,))
        with gpu_state_guard():
            self._begin_target()
            gpu.state.blend_set("NONE")
            gpu.state.depth_test_set("NONE")
            gpu.state.depth_mask_set(False)
            with img["fb_dummy"].bind():
                begin()
                copy = self._shaders.depth_to_image
                copy.bind()
                copy.uniform_sampler("depth_tex", self._depth)
                copy.image("depth_img", img["depth_img"])
                self._fullscreen.draw(copy)
            self._image_barrier()
            self._raster_state(constants)
            rs = constants["raster_state"]
            while True:
                img["next_img"].clear(format="UINT", value=(0x7FFFFFFF,))  # > any key
                img["count_img"].clear(format="UINT", value=(0,))
                for mode in (0, 1):
                    with img["fb_dummy"].bind():
                        begin()
                        self._bind(sh, {**constants, "raster_state": (rs[0], rs[1], mode, rs[3])}, extra)
                        sh.image("depth_img", img["depth_img"])
                        sh.image("color_img", self._color)
                        sh.image("next_img", img["next_img"])
                        sh.image("done_img", img["done_img"])
                        sh.image("count_img", img["count_img"])
                        batch.draw(sh)
                    self._image_barrier()
                    if mode == 0:
                        with img["fb_count"].bind():
                            img["fb_count"].read_color(0, 0, 1, 1, 1, 0, "UINT", data=count_buf)
                        if count[0] == 0:
                            break
                        self.ordered_iterations += 1
                if count[0] == 0:
                    break
            gpu.state.clip_distances_set(0)
            gpu.state.face_culling_set("NONE")
            with self._fb.bind():
                begin()
                gpu.state.color_mask_set(False, False, False, False)
                gpu.state.depth_test_set("ALWAYS")
                gpu.state.depth_mask_set(True)
                back = self._shaders.image_to_depth
                back.bind()
                back.image("depth_img", img["depth_img"])
                self._fullscreen.draw(back)
                self._begin_target()

    # -- read-back -------------------------------------------------------------------
    @property
    def color_texture(self) -> gpu.types.GPUTexture | None:
        """The one-sample colour target as a texture (GL row 0 = the image's top row),
        for drawing it without a read-back; None with MSAA (its colour is a resolve).
        Image writes still pending are made visible to texture fetches first."""
        if self.sample_count != 1:
            return None
        self._sync_images()
        return self._planes[0][0]

    @property
    def color(self) -> npt.NDArray[np.float32]:
        """The resolved colour (H, W, 4) (``core.raster.resolve_samples``)."""
        return self.read_color((0, 0, self.width, self.height))

    @property
    def color_samples(self) -> npt.NDArray[np.float32]:
        """Every sample's colour (S, H, W, 4)."""
        return np.stack([self._read_plane_color((0, 0, self.width, self.height)) for _ in self._each_sample()])

    @property
    def stencil_samples(self) -> npt.NDArray[np.uint8]:
        """Every sample's stencil (S, H, W)."""
        return np.stack([self.read_stencil((0, 0, self.width, self.height)) for _ in self._each_sample()])

    @property
    def depth_samples(self) -> npt.NDArray[np.float32]:
        """Every sample's stored depth (S, H, W) as float32 in [0, 1]."""
        return np.stack([self.depth for _ in self._each_sample()])

    @property
    def depth(self) -> npt.NDArray[np.float32]:
        """Sample 0's depth (the current plane's while ``_each_sample`` runs)."""
        out = np.empty(self.width * self.height, dtype=np.float32)
        with self._fb.bind():
            self._fb.read_depth(0, 0, self.width, self.height, data=gpu.types.Buffer("FLOAT", out.size, out))
        return out.reshape(self.height, self.width)

    @property
    def depth_codes(self) -> npt.NDArray[np.generic]:
        """Depth as stored: uint32 24-bit codes for D24, float32 for D32 (as ReferenceDevice)."""
        d = self.depth
        if self._d24:
            return np.asarray(np.rint(d.astype(np.float64) * float(2**24 - 1)), dtype=np.uint32)
        return d

    def read_color(self, rect: Rect, out: npt.NDArray[np.float32] | None = None) -> npt.NDArray[np.float32]:
        """The resolved colour inside ``rect`` (left, top, right, bottom; row 0 = top),
        read back alone (as ``read_stencil``); into ``out`` (a C-contiguous float32 array
        of the rect's size, reused by a caller rendering frame after frame) if given."""
        if self.sample_count == 1:
            return self._read_plane_color(rect, out)
        resolved = resolve_samples([self._read_plane_color(rect) for _ in self._each_sample()], self.color_format)
        if out is None:
            return resolved
        np.copyto(out, resolved)
        return out

    def _read_plane_color(self, rect: Rect, into: npt.NDArray[np.float32] | None = None) -> npt.NDArray[np.float32]:
        left, top, right, bottom = rect
        w, h = max(right - left, 0), max(bottom - top, 0)
        if into is not None and (into.shape != (h, w, 4) or into.dtype != np.float32
                                 or not into.flags.c_contiguous):
            raise ValueError(f"a colour read of {w}x{h} pixels needs a C-contiguous float32 ({h}, {w}, 4) array")
        out = into.reshape(-1) if into is not None else np.empty(w * h * 4, dtype=np.float32)
        if w and h:
            with self._fb_color.bind():
                self._fb_color.read_color(left, top, w, h, 4, 0, "FLOAT", data=gpu.types.Buffer("FLOAT", out.size, out))
        return out.reshape(h, w, 4)

    def read_stencil(self, rect: Rect) -> npt.NDArray[np.uint8]:
        """Sample 0's stencil inside ``rect`` (left, top, right, bottom; row 0 = top), read
        back alone: a mask of a small mirror costs a small read-back."""
        left, top, right, bottom = rect
        w, h = max(right - left, 0), max(bottom - top, 0)
        if w == 0 or h == 0:
            return np.zeros((h, w), dtype=np.uint8)
        self._sync_images()
        out = np.empty(w * h, dtype=np.uint32)
        with self._fb_stencil.bind():
            self._fb_stencil.read_color(left, top, w, h, 1, 0, "UINT", data=gpu.types.Buffer("UINT", out.size, out))
        return out.reshape(h, w).astype(np.uint8)

    @property
    def stencil(self) -> npt.NDArray[np.uint8]:
        """Sample 0's stencil (H, W)."""
        return self.read_stencil((0, 0, self.width, self.height))
