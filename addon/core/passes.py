"""Mirror and planar-shadow pass sequences as data, and one executor loop for any device.

A sequence is a list of ``ClearPass`` and ``DrawPass``. A draw names the meshes it
draws, a ``PipelineState``, a stencil ref, a world-matrix modifier (identity, R, T·S,
R·T·S, R1·R2, …) applied to world-space positions (column vectors), the lights' modifier
for shading, and source-space clip planes. ``run_passes`` executes a sequence on any
device with the ``ReferenceDevice`` interface (the GPU executor has the same one).

Stencil bit layout of the built-in sequences:
- bits 0..3 (``LEVEL_MASK``): mirror recursion level (0 = the real world);
- bit 6 (``RECEIVER_BIT``): the pixel shows the shadow receiver being shaded;
- bit 7 (``SHADOWED_BIT``): the current light's shadow was already blended here.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from enum import StrEnum

import numpy as np
import numpy.typing as npt

from .cameras import d3d_from_gl_projection, look_at, perspective_projection, scissor_pixels, screen_footprint
from .depth_stencil import (
    StencilOp,
)
from .matrices import normalize_plane, reflection_matrix, shadow_matrix
from .raster import BlendDesc, CullMode, PipelineState
from .shading import SceneData
from .states import (
    BOOK_DRAW_STENCIL_REFLECTIONS,
    BOOK_MARK_STENCIL_MIRRORS,
    BOOK_SHADOW,
    BOOK_TRANSPARENT,
    HOLDOUT,
    LEVEL_MASK,
    MARK_MIRROR,
    MARK_STENCIL,
    MIRROR_BACK,
    MIRROR_SURFACE,
    MIRROR_SURFACE_ADD,
    MIRROR_TINT,
    MIRROR_UNWIND,
    OPAQUE,
    RECEIVER_BIT,
    REFLECT,
    RESET_MIRROR_DEPTH,
    SHADOW_EQUAL0_INCR,
    SHADOW_MARK_RECEIVER,
    SHADOW_ONCE,
    SHADOW_REMOVE_LIGHT,
    SHADOW_UNMARK,
    SHADOWED_BIT,
    SKY,
    SKY_IN_MIRROR,
    TRANSPARENT,
    TRANSPARENT_IN_MIRROR,
    oriented,
    with_stencil,
)

__all__ = [
    "FULLSCREEN",
    "LEVEL_MASK",
    "RECEIVER_BIT",
    "SHADOWED_BIT",
    "TWO_SIDED_KINDS",
    "ClearPass",
    "Device",
    "DrawCall",
    "DrawPass",
    "MirrorSpec",
    "Pass",
    "PassKind",
    "ReceiverSpec",
    "SequenceOptions",
    "book_sequence",
    "d3d_from_gl_projection",
    "draw_calls",
    "holdout_pass",
    "look_at",
    "mesh_pso",
    "mirror_sequence",
    "normal_matrix",
    "opaque_pass",
    "pass_lights",
    "perspective_projection",
    "run_passes",
    "scissor_pixels",
    "screen_footprint",
    "shadow_sequence",
    "spot_falloff",
    "stencil_mark_pass",
    "stencil_passes",
]

FloatArray = npt.NDArray[np.float64]
FULLSCREEN = "@fullscreen"
MAX_MIRROR_DEPTH = 3
# CLASSIC: the shadow colour blended once over the receiver; LIGHT_REMOVED: a shadowed
# receiver pixel is shaded without that light (its contribution subtracted once).
SHADOW_MODELS = ("CLASSIC", "LIGHT_REMOVED")


class PassKind(StrEnum):
    """What a pass does in a sequence: bakes, tests and the inspector select passes by
    this (and by ``chain``, ``light``, ``receiver``, ``level``), never by their label."""

    CLEAR = "clear"
    OPAQUE = "opaque"
    MARK = "mark"                    # a mirror's visible pixels: stencil level + 1
    RESET = "reset"                  # inside a marked mirror: clear colour, far depth
    REFLECT = "reflect"              # the mirror's world, reflected
    SURFACE = "surface"              # a mirror surface blended over what it shows
    UNWIND = "unwind"                # the mirror's level back to the outer one (DECR)
    SHADOW_MARK = "shadow_mark"      # the receiver's visible pixels
    SHADOW = "shadow"                # flattened casters, blended once per pixel
    SHADOW_UNMARK = "shadow_unmark"  # the receiver and shadow bits cleared again
    UNLIGHT = "unlight"              # a shadowed receiver without the light (light removed)
    TRANSPARENT = "transparent"      # meshes with alpha < 1, blended last, back to front
    SKY = "sky"                      # a world that varies across the sky, behind everything
    HOLDOUT = "holdout"              # Holdout objects: a transparent hole where they are nearest
    CUSTOM = "custom"                # a pass a caller composed


@dataclass(frozen=True)
class ClearPass:
    """``ClearRenderTargetView`` (when ``color`` is given) and ``ClearDepthStencilView``."""

    label: str
    color: tuple[float, float, float, float] | None = None
    depth: bool = True
    stencil: bool = True
    depth_value: float = 1.0
    stencil_value: int = 0
    rects: tuple[tuple[int, int, int, int], ...] | None = None
    kind: PassKind = PassKind.CLEAR
    chain: tuple[str, ...] = ()
    light: str | None = None
    receiver: str | None = None
    level: int = 0


@dataclass(frozen=True, eq=False)
class DrawPass:
    """Draw ``geometry`` (mesh names, or ``FULLSCREEN``) with ``pso``.

    ``matrix`` modifies world positions (``M @ p``; None = identity), ``light_matrix``
    carries the lights for shading (None = identity). ``color`` overrides shading with
    one RGBA (shadows); ``alpha`` overrides only the alpha of the shaded colour (mirrors). ``clip_planes`` are planes evaluated on the *source* world
    position: a point is kept where ``plane . (p, 1) >= 0``. ``fullscreen_depth`` is the
    depth of the ``FULLSCREEN`` quad. ``scissor`` is the pass's scissor rectangle as
    fractions of the target (left, top, right, bottom in [0, 1], row 0 = top; None =
    the whole target): resolution-independent, it becomes the device's D3D12_RECT in
    ``run_passes`` (``scissor_pixels``).

    Identity (what the pass is, as data): ``kind``; ``chain``, the mirror meshes the
    pass is seen through, outermost first (the mirror a mark, reset, reflect, surface or
    unwind pass belongs to is the last); ``light`` and ``receiver`` of a shadow pass;
    ``level``, the stencil recursion level the pass tests (0 = the real world).

    ``lights``: the names of the lights that shade this pass (None: all of them);
    ``ambient`` False leaves the ambient term out (a light's contribution alone).
    ``attenuate``: the colour's alpha is multiplied per fragment by the spot cone falloff
    of the pass's first light at the fragment's world position (``spot_falloff``), and
    fragments outside the cone are discarded (a spot's shadow lies inside its cone).

    ``culled_facing``: (Lx, Ly, Lz, Lw, s), a promise that this pass's rasterizer culls
    every triangle with s · n · (L.xyz − L.w · p) < 0, n its face normal and p a point
    of it (in the meshes' own space): a device may drop those before drawing (faces
    turned away from the camera, a flattened shadow's light-back-facing triangles).
    Exactness stays with the rasterizer's cull; a device keeps the near edge-on ones.

    ``ray_plane``: the plane of the last mirror the rays of this pass were reflected by
    (in the pass's world, after ``matrix``; its positive side toward the eye), None for
    camera rays: a material's Light Path measures its Ray Length from there
    (``shading.ray_state``); ``level`` counts the reflections.
    """

    label: str
    geometry: tuple[str, ...]
    pso: PipelineState
    stencil_ref: int = 0
    matrix: FloatArray | None = None
    light_matrix: FloatArray | None = None
    color: tuple[float, float, float, float] | None = None
    alpha: float | None = None
    clip_planes: tuple[FloatArray, ...] = ()
    fullscreen_depth: float = 1.0
    scissor: tuple[float, float, float, float] | None = None
    culled_facing: tuple[float, float, float, float, float] | None = None
    lights: tuple[str, ...] | None = None
    ambient: bool = True
    attenuate: bool = False
    kind: PassKind = PassKind.CUSTOM
    chain: tuple[str, ...] = ()
    light: str | None = None
    receiver: str | None = None
    level: int = 0
    ray_plane: FloatArray | None = None


Pass = ClearPass | DrawPass


# -- states -----------------------------------------------------------------------------


def relief_undo(recv: ReceiverSpec) -> FloatArray:
    """The projection from ``recv.relief_eye`` onto the receiver's lifted plane: a rig's
    shadow points, moved toward that eye along their rays, back where they lay."""
    assert recv.relief_eye is not None
    plane = normalize_plane(recv.plane)
    lifted = np.array([plane[0], plane[1], plane[2], plane[3] - recv.lift])
    try:
        return shadow_matrix(lifted, recv.relief_eye)
    except ValueError:  # the eye in the plane: nothing of it is seen anyway
        return np.eye(4)


def same_eye(a: Sequence[float], b: Sequence[float]) -> bool:
    """Two eyes (x, y, z, w): the same point, or directions the same way (w = 0)."""
    u, v = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if (u[3] == 0.0) != (v[3] == 0.0):
        return False
    if u[3] != 0.0:
        return bool(np.allclose(u[:3] / u[3], v[:3] / v[3], rtol=1e-9, atol=1e-9))
    nu, nv = np.linalg.norm(u[:3]), np.linalg.norm(v[:3])
    return bool(nu > 0 and nv > 0 and np.allclose(u[:3] / nu, v[:3] / nv, rtol=1e-9, atol=1e-9))


def camera_facing(scene: SceneData, matrix: FloatArray | None,
                  cull: CullMode) -> tuple[float, float, float, float, float] | None:
    """``DrawPass.culled_facing`` of a pass that culls ``cull`` faces of meshes drawn with
    ``matrix``: the camera as seen from the meshes' own space (a position, or a direction
    for an orthographic camera). A face is front-facing iff n · (eye − p) > 0 there, also
    through a reflection (the pass flips its winding with it)."""
    if cull == CullMode.NONE:
        return None
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=np.float64)
    inverse = np.linalg.inv(m)
    projection = np.asarray(scene.camera.projection, dtype=np.float64)
    if projection[3, 3] != 0.0 and projection[3, 2] == 0.0:  # orthographic: a direction
        toward = np.asarray(scene.camera.view, dtype=np.float64)[2, :3]
        eye = inverse @ np.array([*toward, 0.0])
    else:
        eye = inverse @ np.array([*scene.camera.position, 1.0])
        eye = eye / eye[3]
    sign = 1.0 if cull == CullMode.BACK else -1.0
    return (float(eye[0]), float(eye[1]), float(eye[2]), float(eye[3]), sign)


def opaque_pass(label: str, geometry: tuple[str, ...], cull: CullMode = CullMode.BACK) -> DrawPass:
    """Step 1 of the mirror demo: draw normally, stencil untouched."""
    return DrawPass(label, geometry, oriented(OPAQUE, cull=cull), kind=PassKind.OPAQUE)


def stencil_mark_pass(label: str, geometry: tuple[str, ...], ref: int) -> DrawPass:
    """Step 3: the visible pixels of ``geometry`` get stencil ``ref``; no colour, no depth."""
    return DrawPass(label, geometry, MARK_STENCIL, stencil_ref=ref)


# -- specs ------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MirrorSpec:
    """A planar mirror: its mesh, its world plane, the alpha its surface is blended with.

    The plane's normal points to the mirror's front, the side its faces point to; a
    mirror reflects on its front only, unless ``two_sided`` (then the plane is turned
    toward the eye). Seen from behind, a one-sided mirror is its opaque material.

    What it reflects: ``sources`` are meshes drawn with the reflection matrix R (None:
    every mesh of the sequence's ``geometry``, unless ``reflected`` is given);
    ``reflected`` are meshes whose world geometry already is R · source (a rig's
    reflections), drawn as they are. ``reflected_receivers`` maps a shadow receiver to
    its already reflected mesh, so a shadow seen in the mirror marks exactly the pixels
    that reflection drew; a computed receiver shows in the mirror when it is a source.
    """

    mesh: str
    plane: FloatArray
    alpha: float = 0.3
    sources: tuple[str, ...] | None = None
    reflected: tuple[str, ...] = ()
    reflected_receivers: Mapping[str, str] = field(default_factory=dict)
    two_sided: bool = False
    # Each reflected mesh's source mesh, where the source is in the scene: drawn with R
    # instead where the rig's geometry may be cut to what the scene camera sees through
    # this mirror (Blender's renders clip it so: ``portal_nodes``), i.e. inside another
    # mirror and in the teaching modes that show what lies outside the mirror.
    reflected_sources: Mapping[str, str] = field(default_factory=dict)
    cut_sources: tuple[str, ...] = ()  # sources whose rig reflection is there but cut whole (drawn as above)
    # Shaded from its material (None: the book's constant ``alpha``): the mesh, the same
    # surface, whose colour is the Fresnel reflectance the reflection is multiplied by;
    # the mirror's own material then gives its surface and its alpha (1 − reflectance).
    tint: str | None = None

    def computed_sources(self, geometry: tuple[str, ...]) -> tuple[str, ...]:
        """The meshes this mirror reflects with R (the rest of what it shows is ``reflected``)."""
        if self.sources is not None:
            return self.sources
        return () if self.reflected or self.reflected_receivers else geometry


@dataclass(frozen=True, eq=False)
class ReceiverSpec:
    """A shadow receiver: its mesh and its world plane (normal toward the lit side).

    ``exclude`` names further meshes that never cast onto it (other parts of the same
    object); the receiver itself never does. ``shadows``: a rig's shadow meshes per light
    name, already projected onto this plane (and clipped, and lifted): drawn as they are
    instead of the casters flattened by the shadow matrix; None: computed from the
    casters. ``color``: the shadows' RGBA (None: the sequence's ``shadow_color``).
    ``model``: ``"CLASSIC"`` blends the shadow colour once per light; ``"LIGHT_REMOVED"``
    shades a shadowed pixel without that light (subtracting its contribution once), so a
    highlight vanishes in the shadow and two lights' overlap leaves the ambient alone.
    """

    mesh: str
    plane: FloatArray
    exclude: tuple[str, ...] = ()
    shadows: Mapping[str, tuple[str, ...]] | None = None
    color: tuple[float, float, float, float] | None = None
    model: str = "CLASSIC"
    lift: float = 0.0  # the lift already in the rig's shadows (undone by the no-lift teaching mode)
    # The point (x, y, z, 1) or direction (x, y, z, 0) the rig's shadow points were moved
    # toward along their rays (the scene camera: a relief that only separates depths for
    # Blender's engines): projected back from it onto the lifted plane, exactly.
    relief_eye: tuple[float, float, float, float] | None = None
    # Both sides receive (a two-sided surface): a light on the plane's negative side casts
    # onto that side, as if the normal were flipped (a floor whose normals point down).
    two_sided: bool = False

    def __post_init__(self) -> None:
        if self.model not in SHADOW_MODELS:
            raise ValueError(f"receiver {self.mesh!r}: shadow model must be one of {SHADOW_MODELS}, got {self.model!r}")


@dataclass(frozen=True)
class SequenceOptions:
    """What the sequence improves over the textbook (clip at the mirror, depth reset, confined
    and anti-shadow-free shadows, shadows in mirrors, recursion) and its teaching switches;
    ``SequenceOptions.classic()`` is the textbook demo."""

    clip_at_mirror: bool = True
    reset_mirror_depth: bool = True
    confine_to_receiver: bool = True
    no_anti_shadows: bool = True
    shadows_in_mirrors: bool = True
    mirror_depth: int = 1
    shadow_color: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.5)
    shadow_offset: float = 0.002
    cull: CullMode = CullMode.BACK
    # Scissor each shadow's passes to the screen box of its flattened casters: the same
    # pixels, far fewer fragments (a receiver is large, a shadow small).
    scissor_shadows: bool = True
    # The draw list of the book's stencil demo, pass for pass (see ``book_sequence``).
    book: bool = False
    # Teaching modes: switch a step off to see the artifact it prevents.
    use_stencil: bool = True            # off: reflections drawn everywhere (they spill past the mirror)
    flip_winding: bool = True           # off: reflections drawn with their front faces culled (inside out)
    shadow_lift: bool = True            # off: shadows on the receiver plane itself (z-fighting)
    prevent_double_blend: bool = True   # off: every overlapping shadow triangle blends (dark overlaps)
    two_sided_mirrors: bool = False     # on: every mirror reflects from behind too
    # The shadow passes' D3D12 depth bias (DepthBias, DepthBiasClamp, SlopeScaledDepthBias),
    # Kilgard's polygon offset, instead of or beside the lift: negative pulls toward the eye.
    shadow_depth_bias: tuple[int, float, float] | None = None

    TEACHING_MODES = ("use_stencil", "flip_winding", "shadow_lift", "prevent_double_blend", "clip_at_mirror",
                      "confine_to_receiver", "two_sided_mirrors")

    def __post_init__(self) -> None:
        if not 0 <= self.mirror_depth <= MAX_MIRROR_DEPTH:
            raise ValueError(f"mirror_depth must be 0..{MAX_MIRROR_DEPTH}, got {self.mirror_depth}")
        if self.shadow_offset < 0:
            raise ValueError("shadow_offset must be >= 0")

    @classmethod
    def classic(cls) -> SequenceOptions:
        """The book's stencil demo exactly (``book_sequence``): none of the improvements, the
        shadow lifted 0.001 after its projection, drawn last."""
        return cls(clip_at_mirror=False, reset_mirror_depth=False, confine_to_receiver=False,
                   no_anti_shadows=False, shadows_in_mirrors=False, mirror_depth=1, shadow_offset=0.001,
                   book=True)


# -- sequences --------------------------------------------------------------------------

# The light-removed model's redraw: RGB dst − src (REV_SUBTRACT, ONE/ONE), alpha kept.


def _oriented(plane: FloatArray, eye: FloatArray) -> FloatArray | None:
    """``plane`` with its positive side toward ``eye``; None when the eye is on it."""
    p = normalize_plane(plane)
    side = float(p[:3] @ eye + p[3])
    if abs(side) < 1e-9:
        return None
    return p if side > 0 else -p


def shadow_sequence(
    scene: SceneData,
    casters: tuple[str, ...],
    receivers: Sequence[ReceiverSpec],
    options: SequenceOptions = SequenceOptions(),
    level: int = 0,
    matrix: FloatArray | None = None,
    clip_planes: tuple[FloatArray, ...] = (),
    chain: tuple[str, ...] = (),
    receiver_draws: Mapping[str, tuple[str, FloatArray | None, tuple[FloatArray, ...]]] | None = None,
) -> list[Pass]:
    """Planar shadows of ``casters`` on each receiver, one per shadow-casting light.

    Each (light, receiver) pair: mark the receiver's visible pixels (RECEIVER_BIT, clear
    SHADOWED_BIT), draw the casters flattened by T·S with stencil EQUAL / INVERT on
    SHADOWED_BIT so every pixel is blended once, then clear both bits. ``level`` and
    ``matrix`` place the whole sequence inside a mirror (stencil level ``level``, seen
    through the mirror meshes ``chain``). ``receiver_draws`` says how each receiver is
    drawn for its mark and unmark, as (mesh, matrix, clip planes), exactly as that
    level drew it (a rig's reflected receiver); a receiver missing from it is not seen
    at this level and gets no shadow. None: every receiver, with ``matrix``.
    """
    passes: list[Pass] = []
    base = np.eye(4) if matrix is None else np.asarray(matrix, dtype=np.float64)
    reflected = bool(np.linalg.det(base[:3, :3]) < 0)
    for light in scene.lights:
        if not light.casts_shadow:
            continue
        for recv in receivers:
            if receiver_draws is None:
                recv_mesh, recv_matrix, recv_clips = recv.mesh, matrix, clip_planes
            elif recv.mesh in receiver_draws:
                recv_mesh, recv_matrix, recv_clips = receiver_draws[recv.mesh]
            else:
                continue
            recv_reflected = recv_matrix is not None and bool(np.linalg.det(np.asarray(recv_matrix)[:3, :3]) < 0)
            ident = {"chain": chain, "level": level, "light": light.name, "receiver": recv.mesh}
            plane = normalize_plane(recv.plane)
            lv = np.asarray(light.vector, dtype=np.float64)
            if light.kind != "SUN":
                lv = lv / lv[3]
            else:
                lv = lv / np.linalg.norm(lv[:3])
            light_side = float(plane @ lv)
            if recv.two_sided and recv.shadows is None and light_side < 0:
                plane, light_side = -plane, -light_side  # the side this light shines on
            if options.no_anti_shadows and light_side <= 1e-9:
                continue  # the light is below (or in) the receiver plane: no shadow at all
            try:
                s = shadow_matrix(plane, lv)
            except ValueError:
                continue
            lift = np.eye(4)
            lift[:3, 3] = plane[:3] * (options.shadow_offset if options.shadow_lift else 0.0)
            flatten = base @ lift @ s
            # The level's clip planes hold for the shadow point (lift·S·p), not for p.
            shadow_clips = [(lift @ s).T @ c for c in clip_planes]
            if options.no_anti_shadows:
                shadow_clips.append(plane)  # caster parts below the receiver cast nothing
                if light.kind != "SUN":  # nor parts beyond the light
                    shadow_clips.append(np.array([*(-plane[:3]), light_side - plane[3]]))
            tag = f"{light.name}/{recv.mesh}" + (f"@L{level}" if level else "")
            shadow_color = recv.color if recv.color is not None else options.shadow_color
            if recv.shadows is not None:
                # A rig's shadows: already flattened, clipped and lifted in the world
                # (the teaching mode without a lift moves them back onto the plane).
                casters_here = tuple(m for m in recv.shadows.get(light.name, ()) if m in scene.meshes)
                flatten = base
                if not options.shadow_lift and recv.lift:
                    down = np.eye(4)
                    down[:3, 3] = -plane[:3] * recv.lift
                    flatten = base @ down
                if recv.relief_eye is not None:
                    flatten = flatten @ relief_undo(recv)
                shadow_clips = list(clip_planes)
            else:
                casters_here = tuple(c for c in casters if c != recv.mesh and c not in recv.exclude)
            if not casters_here:
                continue
            # Marks outside the shadow would only be unmarked again: scissor all three.
            scissor = screen_footprint(scene, casters_here, flatten) if options.scissor_shadows else None
            # The light-removed model redraws the receiver: it needs the receiver marked.
            removed = recv.model == "LIGHT_REMOVED"
            confine = options.confine_to_receiver or removed
            if confine:
                passes.append(DrawPass(
                    f"shadow mark receiver {tag}", (recv_mesh,),
                    oriented(SHADOW_MARK_RECEIVER, reflected=recv_reflected, cull=options.cull),
                    stencil_ref=RECEIVER_BIT | level, matrix=recv_matrix, clip_planes=recv_clips,
                    scissor=scissor, kind=PassKind.SHADOW_MARK, **ident,  # type: ignore[arg-type]
                ))
                ref, read = RECEIVER_BIT | level, RECEIVER_BIT | SHADOWED_BIT | LEVEL_MASK
            else:
                ref, read = level, SHADOWED_BIT | LEVEL_MASK
            # In the real world without confinement this is the textbook pass exactly:
            # EQUAL 0 / INCR over the whole stencil. Elsewhere the same idea on one bit.
            textbook = not confine and level == 0
            op, write = (StencilOp.INCR, 0xFF) if textbook else (StencilOp.INVERT, SHADOWED_BIT)
            read = 0xFF if textbook else read
            if not options.prevent_double_blend:
                # Teaching mode: the stencil only confines (no bit that says "darkened
                # already"), so every overlapping triangle blends again.
                op, write, read = StencilOp.KEEP, 0, read & ~SHADOWED_BIT
            # Closed casters: their light-facing triangles alone cover the whole shadow,
            # and after flattening the others face away from the camera: cull them.
            closed = all(scene.meshes[c].closed for c in casters_here if c in scene.meshes)
            cull = CullMode.BACK if closed and options.no_anti_shadows and options.cull == CullMode.BACK else CullMode.NONE
            if recv.shadows is not None:
                # A closed flattened mesh: its camera-facing triangles cover it (the
                # caster's light-facing ones), as drawn.
                cull = CullMode.BACK if closed and options.cull == CullMode.BACK else CullMode.NONE
            # Which triangles that cull drops, in source terms: a flattened triangle faces
            # the (virtual) camera iff sign(n·L_t) · sign(N·L) · side(camera) > 0, with
            # side() taken against the lifted plane (N·L > 0 here: no anti-shadows).
            culled_facing: tuple[float, float, float, float, float] | None = None
            if recv.shadows is not None:
                culled_facing = camera_facing(scene, base, cull)
                if culled_facing is not None and recv.relief_eye is not None and not same_eye(
                        culled_facing, recv.relief_eye):
                    # The relief's triangles face this eye as their flat ones do only
                    # when it is the eye they were moved toward: the rasterizer decides.
                    culled_facing = None
            elif cull == CullMode.BACK:
                eye_here = np.linalg.inv(base) @ np.array([*scene.camera.position, 1.0])
                side = float(plane[:3] @ (eye_here[:3] / eye_here[3]) + plane[3] - options.shadow_offset)
                if abs(side) > 1e-9:
                    culled_facing = (float(lv[0]), float(lv[1]), float(lv[2]), float(lv[3]),
                                     1.0 if side > 0 else -1.0)
            # A spot darkens only inside its cone, faded like its own light (classic; the
            # light-removed model subtracts the spot's own, already faded, light).
            spot = light.kind == "SPOT" and not removed
            shadow_state = with_stencil(SHADOW_EQUAL0_INCR if textbook else SHADOW_ONCE, read_mask=read,
                                        write_mask=write, pass_op=op)
            if removed:  # the light is taken away instead (``SHADOW_REMOVE_LIGHT``)
                shadow_state = replace(shadow_state, blend=BlendDesc.no_color())
            passes.append(DrawPass(
                f"shadow {tag}", casters_here,
                oriented(shadow_state, reflected=reflected, cull=cull, bias=options.shadow_depth_bias),
                stencil_ref=ref, matrix=flatten, color=shadow_color,
                clip_planes=tuple(shadow_clips), scissor=scissor, culled_facing=culled_facing,
                lights=(light.name,) if spot else None, light_matrix=matrix if spot else None,
                attenuate=spot, kind=PassKind.SHADOW,
                **ident,  # type: ignore[arg-type]
            ))
            if removed:
                # Each shadowed receiver pixel once: the receiver again, lit by this light
                # alone (its diffuse and highlight, no ambient), subtracted (dst − src).
                passes.append(DrawPass(
                    f"shadow remove light {tag}", (recv_mesh,),
                    oriented(SHADOW_REMOVE_LIGHT, reflected=recv_reflected, cull=options.cull),
                    stencil_ref=RECEIVER_BIT | SHADOWED_BIT | level, matrix=recv_matrix,
                    light_matrix=matrix, clip_planes=recv_clips, scissor=scissor,
                    lights=(light.name,), ambient=False, kind=PassKind.UNLIGHT,
                    **ident,  # type: ignore[arg-type]
                ))
            # Clear both bits again where they can be set: over the receiver when the
            # shadow is confined to it, over the flattened casters otherwise.
            unmark = with_stencil(SHADOW_UNMARK, write_mask=0xFF) if textbook else SHADOW_UNMARK
            if confine:
                passes.append(DrawPass(f"shadow unmark {tag}", (recv_mesh,), unmark,
                                       matrix=recv_matrix, clip_planes=recv_clips, scissor=scissor,
                                       kind=PassKind.SHADOW_UNMARK, **ident))  # type: ignore[arg-type]
            else:
                passes.append(DrawPass(f"shadow unmark {tag}", casters_here, unmark, matrix=flatten,
                                       color=shadow_color, clip_planes=tuple(shadow_clips),
                                       scissor=scissor, kind=PassKind.SHADOW_UNMARK,
                                       **ident))  # type: ignore[arg-type]
    return passes


def _mirror_surface(
    mirror: MirrorSpec, chain: tuple[str, ...], level: int, matrix: FloatArray | None,
    clips: tuple[FloatArray, ...],
) -> list[DrawPass]:
    """The mirror surface blended with its alpha where the stencil level is ``level``
    (its marked pixels), writing its depth back (depth ALWAYS: the mark proved it
    visible); then a stencil-only draw of the same surface DECRs the level back.

    Two draws rather than one: the colour draw only reads the stencil, so both run on
    the executors' fast paths. (A mirror mesh whose faces overlap on screen would be
    blended once per face; planar mirror meshes do not overlap.)
    """
    tag = "/".join(chain)
    ident = {"chain": chain, "level": level}
    surface = [
        DrawPass(
            f"mirror surface {tag}", (mirror.mesh,), MIRROR_SURFACE,
            stencil_ref=level, matrix=matrix, light_matrix=matrix, alpha=mirror.alpha, clip_planes=clips,
            kind=PassKind.SURFACE, **ident,  # type: ignore[arg-type]
        ),
    ]
    if mirror.tint is not None:
        # Shaded from its material: the reflection times the Fresnel reflectance, then
        # the surface added with its own alpha (1 − the reflectance).
        surface = [
            DrawPass(
                f"mirror reflectance {tag}", (mirror.tint,), MIRROR_TINT,
                stencil_ref=level, matrix=matrix, light_matrix=matrix, clip_planes=clips, ambient=False,
                kind=PassKind.SURFACE, **ident,  # type: ignore[arg-type]
            ),
            DrawPass(
                f"mirror surface {tag}", (mirror.mesh,), MIRROR_SURFACE_ADD,
                stencil_ref=level, matrix=matrix, light_matrix=matrix, clip_planes=clips,
                kind=PassKind.SURFACE, **ident,  # type: ignore[arg-type]
            ),
        ]
    return [
        *surface,
        DrawPass(
            f"mirror unwind {tag}", (mirror.mesh,), MIRROR_UNWIND,
            stencil_ref=level, matrix=matrix, clip_planes=clips, kind=PassKind.UNWIND,
            **ident,  # type: ignore[arg-type]
        ),
    ]


def _mirror_level(
    scene: SceneData,
    geometry: tuple[str, ...],
    mirrors: Sequence[MirrorSpec],
    casters: tuple[str, ...],
    receivers: Sequence[ReceiverSpec],
    options: SequenceOptions,
    chain: tuple[int, ...],
    matrix: FloatArray,
    clips: tuple[FloatArray, ...],
) -> list[Pass]:
    """Passes for every mirror visible at level ``len(chain)``, recursing deeper.

    ``matrix`` maps source world positions to this level's virtual world (R1·R2·…) and
    ``clips`` are this level's source-space clip planes. Each mirror is seen at
    ``matrix`` applied to it. A mirror at the depth limit is marked, isolated and
    blended like any other, only without a reflection in it.
    """
    level = len(chain)
    eye = scene.camera.position
    at_level = matrix if level else None
    outer_reflected = level % 2 == 1  # det(matrix) = (-1)^level
    passes: list[Pass] = []
    for index, mirror in enumerate(mirrors):
        if chain and chain[-1] == index:
            continue  # a mirror does not see itself
        start = len(passes)
        names = tuple(mirrors[i].mesh for i in (*chain, index))
        tag = "/".join(names)
        ident = {"chain": names, "level": level}
        # This mirror's plane in this level's world; its positive side is the front.
        plane_level = normalize_plane(np.linalg.inv(matrix).T @ normalize_plane(mirror.plane))
        side = float(plane_level[:3] @ eye + plane_level[3])
        if abs(side) < 1e-9:
            continue  # seen edge-on: covers no pixel
        two_sided = mirror.two_sided or options.two_sided_mirrors
        if side < 0 and not two_sided:
            # Its back: an opaque surface of the mirror's material, tested like any other.
            passes.append(DrawPass(
                f"mirror back {tag}", (mirror.mesh,), MIRROR_BACK,
                stencil_ref=level, matrix=at_level, light_matrix=at_level, alpha=1.0, clip_planes=clips,
                kind=PassKind.SURFACE, **ident,  # type: ignore[arg-type]
            ))
            continue
        plane_here = plane_level if side > 0 else -plane_level
        new_level = level + 1
        # Mark: visible pixels of this mirror at this level go level -> level + 1. A
        # one-sided mirror culls its back faces, as the book's mirror does.
        passes.append(DrawPass(
            f"mirror mark {tag}", (mirror.mesh,),
            oriented(MARK_MIRROR, reflected=outer_reflected, cull=CullMode.NONE if two_sided else CullMode.BACK),
            stencil_ref=level, matrix=at_level, clip_planes=clips, kind=PassKind.MARK,
            **ident,  # type: ignore[arg-type]
        ))
        if options.reset_mirror_depth:
            # Isolate the mirror's world: what was drawn behind the mirror (a wall, an
            # object behind a free-standing mirror) must not show through it, and its
            # depth would hide the reflection. Clear colour and far depth where marked.
            passes.append(DrawPass(
                f"mirror reset depth {tag}", (FULLSCREEN,), RESET_MIRROR_DEPTH,
                stencil_ref=new_level, color=scene.background, kind=PassKind.RESET,
                chain=names, level=new_level,
            ))
            passes += sky_passes(scene, new_level, reflection_matrix(plane_here) @ matrix, names)
        if level < options.mirror_depth:
            inner = reflection_matrix(plane_here) @ matrix
            # Source-space clip planes of the reflected world: the earlier constraints
            # carried through this mirror's reflection, plus "in front of this mirror".
            step = np.linalg.inv(matrix) @ inner  # this mirror's reflection in source space
            inner_clips = tuple(step.T @ c for c in clips)
            if options.clip_at_mirror:
                inner_clips += (matrix.T @ plane_here,)
            # A rig's reflections p' = R p (R: this mirror in the real world) are drawn
            # with the outer matrix; their clip planes carried back through R.
            real_r = reflection_matrix(mirror.plane)
            rig_clips = tuple(real_r.T @ c for c in inner_clips)
            # Teaching modes: without the stencil test the reflection spills past the
            # mirror; without the winding flip its front faces are culled (inside out).
            tested = REFLECT if options.use_stencil else with_stencil(REFLECT, enable=False)
            flip = options.flip_winding
            reflect = oriented(tested, reflected=(new_level % 2 == 1) == flip, cull=options.cull)
            reflect_rig = oriented(tested, reflected=outer_reflected == flip, cull=options.cull)
            computed = mirror.computed_sources(geometry)
            rig_meshes, receivers_drawn = mirror.reflected, dict(mirror.reflected_receivers)
            if level or not options.use_stencil or not options.clip_at_mirror:
                # The whole reflected world: the sources with R (see MirrorSpec).
                via = tuple(dict.fromkeys([*(mirror.reflected_sources[m] for m in rig_meshes
                                             if m in mirror.reflected_sources), *mirror.cut_sources]))
                computed = tuple(dict.fromkeys((*computed, *via)))
                rig_meshes = tuple(m for m in rig_meshes if m not in mirror.reflected_sources)
                receivers_drawn = {}
            inner_ident = {"chain": names, "level": new_level}
            # Alpha-blended meshes are drawn after the mirror's opaque world, sorted back to
            # front, as outside mirrors (``transparent_pass``).
            see_computed = transparent_meshes(scene, computed)
            see_rig = transparent_meshes(scene, rig_meshes)
            computed = tuple(m for m in computed if m not in see_computed)
            rig_meshes = tuple(m for m in rig_meshes if m not in see_rig)
            if computed:
                passes.append(DrawPass(
                    f"reflect {tag}", computed, reflect, stencil_ref=new_level, matrix=inner,
                    light_matrix=inner, clip_planes=inner_clips,
                    culled_facing=camera_facing(scene, inner, options.cull), kind=PassKind.REFLECT,
                    **inner_ident,  # type: ignore[arg-type]
                ))
            if rig_meshes:
                passes.append(DrawPass(
                    f"reflect {tag}" + (" (rig)" if computed else ""), rig_meshes, reflect_rig,
                    stencil_ref=new_level, matrix=at_level, light_matrix=inner, clip_planes=rig_clips,
                    culled_facing=camera_facing(scene, at_level, options.cull),
                    kind=PassKind.REFLECT, **inner_ident,  # type: ignore[arg-type]
                ))
            if options.shadows_in_mirrors and receivers:
                # The receivers this mirror shows, drawn as its reflect pass drew them.
                draws: dict[str, tuple[str, FloatArray | None, tuple[FloatArray, ...]]] = {}
                for recv in receivers:
                    if recv.mesh in receivers_drawn:
                        draws[recv.mesh] = (receivers_drawn[recv.mesh], at_level, rig_clips)
                    elif recv.mesh in computed:
                        draws[recv.mesh] = (recv.mesh, inner, inner_clips)
                passes += shadow_sequence(scene, casters, receivers, options, new_level, inner, inner_clips,
                                          chain=names, receiver_draws=draws)
            passes += _mirror_level(scene, geometry, mirrors, casters, receivers, options,
                                    (*chain, index), inner, inner_clips)
            if see_computed or see_rig:
                see_state = TRANSPARENT_IN_MIRROR if options.use_stencil else TRANSPARENT
                eye_world = np.asarray(scene.camera.position, dtype=np.float64)
                drawn = [(m, inner, inner_clips, (new_level % 2 == 1) == flip) for m in see_computed] + [
                    (m, at_level, rig_clips, outer_reflected == flip) for m in see_rig]

                def seen_at(item: tuple[str, FloatArray | None, tuple[FloatArray, ...], bool],
                            eye_world: FloatArray = eye_world) -> float:
                    name, m = item[0], item[1]
                    centre = np.append(scene.meshes[name].bounding_corners[:, :3].mean(axis=0), 1.0)
                    placed = (np.eye(4) if m is None else np.asarray(m)) @ centre
                    return float(np.linalg.norm(placed[:3] / placed[3] - eye_world))

                for name, m, clip, mirrored in sorted(drawn, key=seen_at, reverse=True):
                    passes.append(DrawPass(
                        f"transparent {tag}", (name,), oriented(see_state, reflected=mirrored, cull=options.cull),
                        stencil_ref=new_level, matrix=m, light_matrix=inner, clip_planes=clip,
                        kind=PassKind.TRANSPARENT, **inner_ident,  # type: ignore[arg-type]
                    ))
        # The surface over its reflection; restores its depth and the level (DECR).
        passes += _mirror_surface(mirror, names, new_level, at_level, clips)
        # What this mirror shows (deeper levels have their own mirror) is seen by rays
        # it reflected: it fixes ``plane_here`` in the inner world.
        passes[start:] = [_seen_from(p, names, new_level, plane_here) for p in passes[start:]]
    return passes


def _seen_from(p: Pass, chain: tuple[str, ...], level: int, plane: FloatArray) -> Pass:
    """``p`` with ``ray_plane`` = ``plane`` when it draws at ``level`` inside ``chain``."""
    if not isinstance(p, DrawPass) or p.ray_plane is not None or p.level != level or p.chain[:len(chain)] != chain:
        return p
    return replace(p, ray_plane=np.asarray(plane, dtype=np.float64))


def mirror_sequence(
    scene: SceneData,
    geometry: tuple[str, ...],
    mirrors: Sequence[MirrorSpec],
    options: SequenceOptions = SequenceOptions(),
    casters: tuple[str, ...] = (),
    receivers: Sequence[ReceiverSpec] = (),
) -> list[Pass]:
    """Steps 3–5 of the mirror demo for every mirror (steps 1–2 are the caller's).

    For each mirror visible to the camera: mark its visible pixels (stencil level
    0 → 1, INCR), optionally reset depth there, draw ``geometry`` reflected (``R``, winding
    flipped, lights reflected, clipped at the mirror plane) where the level matches,
    recurse into the other mirrors up to ``options.mirror_depth``, then blend the mirror
    surface with its alpha and DECR the level back, so the next mirror starts from 0.
    """
    return _mirror_level(scene, geometry, mirrors, casters, receivers, options, (), np.eye(4), ())


def book_sequence(
    scene: SceneData,
    geometry: tuple[str, ...],
    mirrors: Sequence[MirrorSpec] = (),
    casters: tuple[str, ...] = (),
    receivers: Sequence[ReceiverSpec] = (),
    options: SequenceOptions = SequenceOptions.classic(),
) -> list[Pass]:
    """The draw list of the stencil demo of Luna's book (Introduction to 3D Game Programming with
    DirectX 12, ch. 11), in Blender's winding (counter-clockwise is front):

    1. clear; 2. opaque (depth LESS, cull BACK);
    3. per mirror: mark it — colour writes off, depth LESS write ZERO, stencil ALWAYS /
       REPLACE ref 1, cull BACK;
    4. its sources reflected by R — stencil EQUAL ref 1, depth LESS write ALL, winding
       flipped, lights reflected, no clip plane, no depth reset;
    5. the mirror blended — SRC_ALPHA / INV_SRC_ALPHA, alpha ONE / ZERO, depth LESS write
       ALL, cull BACK, no stencil;
    6. last, each planar shadow — the casters flattened by T·S (T lifts ``shadow_offset``
       along the plane normal after the projection), stencil EQUAL ref 0 / INCR, depth
       LESS write ALL, the same blend, cull BACK.

    The final stencil is what the book leaves: 1 on the mirror and on the shadow. (With
    several mirrors each is marked with 1 too, as the book's method knows one mirror.)
    """
    passes: list[Pass] = [
        ClearPass("clear", color=scene.background, kind=PassKind.CLEAR),
        opaque_pass("opaque", geometry, cull=CullMode.BACK),
    ]
    eye = np.array([*scene.camera.position, 1.0])
    for mirror in mirrors:
        names = (mirror.mesh,)
        r = reflection_matrix(mirror.plane)
        toward_eye = normalize_plane(mirror.plane)
        toward_eye = toward_eye if float(toward_eye @ eye) >= 0.0 else -toward_eye
        passes.append(DrawPass(
            f"mirror mark {mirror.mesh}", names, BOOK_MARK_STENCIL_MIRRORS,
            stencil_ref=1, kind=PassKind.MARK, chain=names,
        ))
        sources = mirror.computed_sources(geometry)
        if sources:
            passes.append(DrawPass(
                f"reflect {mirror.mesh}", sources, BOOK_DRAW_STENCIL_REFLECTIONS,
                stencil_ref=1, matrix=r, light_matrix=r, kind=PassKind.REFLECT, chain=names, level=1,
                ray_plane=toward_eye,
            ))
        if mirror.reflected:
            passes.append(DrawPass(
                f"reflect {mirror.mesh}" + (" (rig)" if sources else ""), mirror.reflected,
                oriented(BOOK_DRAW_STENCIL_REFLECTIONS, reflected=False),  # (a rig's: reflected already)
                stencil_ref=1, light_matrix=r, kind=PassKind.REFLECT, chain=names, level=1,
                ray_plane=toward_eye,
            ))
        passes.append(DrawPass(
            f"mirror surface {mirror.mesh}", names, BOOK_TRANSPARENT,
            alpha=mirror.alpha, kind=PassKind.SURFACE, chain=names,
        ))
    for light in scene.lights:
        if not light.casts_shadow:
            continue
        for recv in receivers:
            plane = normalize_plane(recv.plane)
            lv = np.asarray(light.vector, dtype=np.float64)
            try:
                s = shadow_matrix(plane, lv)
            except ValueError:
                continue
            lift = np.eye(4)
            lift[:3, 3] = plane[:3] * options.shadow_offset
            flatten: FloatArray | None = lift @ s
            if recv.shadows is not None:  # a rig's shadows, projected already
                shadow_casters = tuple(m for m in recv.shadows.get(light.name, ()) if m in scene.meshes)
                flatten = relief_undo(recv) if recv.relief_eye is not None else None
            else:
                shadow_casters = tuple(c for c in casters if c != recv.mesh and c not in recv.exclude)
            if not shadow_casters:
                continue
            passes.append(DrawPass(
                f"shadow {light.name}/{recv.mesh}", shadow_casters,
                BOOK_SHADOW,
                stencil_ref=0, matrix=flatten,
                color=recv.color if recv.color is not None else options.shadow_color, kind=PassKind.SHADOW,
                light=light.name, receiver=recv.mesh,
            ))
    return passes


def stencil_passes(
    scene: SceneData,
    geometry: tuple[str, ...],
    mirrors: Sequence[MirrorSpec] = (),
    casters: tuple[str, ...] = (),
    receivers: Sequence[ReceiverSpec] = (),
    options: SequenceOptions = SequenceOptions(),
    holdout: tuple[str, ...] = (),
) -> list[Pass]:
    """The full composite: clear, opaque scene, shadows, then mirrors (with their content);
    with ``options.book`` the book's draw list instead (``book_sequence``). ``holdout``:
    meshes of ``geometry`` that become transparent holes (``holdout_pass``)."""
    if options.book:
        book = book_sequence(scene, geometry, mirrors, casters, receivers, options)
        return [*book, holdout_pass(holdout)] if holdout else book
    see_through = transparent_meshes(scene, geometry)
    opaque = opaque_pass("opaque", tuple(g for g in geometry if g not in see_through), cull=options.cull)
    passes: list[Pass] = [
        ClearPass("clear", color=scene.background, kind=PassKind.CLEAR),
        *sky_passes(scene),
        replace(opaque, culled_facing=camera_facing(scene, None, options.cull)),
    ]
    if receivers and casters:
        passes += shadow_sequence(scene, casters, receivers, options)
    if mirrors:
        passes += mirror_sequence(scene, geometry, mirrors, options, casters, receivers)
    if holdout:
        passes.append(holdout_pass(holdout))
    if see_through:
        passes.append(transparent_pass(scene, see_through, options.cull))
    return passes


def sky_passes(scene: SceneData, level: int = 0, matrix: FloatArray | None = None,
               chain: tuple[str, ...] = ()) -> list[DrawPass]:
    """The sky of a world that varies across it (``SceneData.sky``), where the stencil
    level is ``level`` (0: the whole frame, right after the clear), drawn with this
    level's ``matrix``: its material reads the camera ray's direction in the real world
    (``sky_dir``), so a mirror shows the sky its reflection sees. None without a sky."""
    if scene.sky is None:
        return []
    state = SKY if level == 0 else SKY_IN_MIRROR
    return [DrawPass(f"sky {'/'.join(chain)}".strip(), (scene.sky,), state, stencil_ref=level,
                     matrix=matrix if level else None, lights=(), ambient=False, kind=PassKind.SKY,
                     chain=chain, level=level)]


def holdout_pass(meshes: tuple[str, ...]) -> DrawPass:
    """Holdout (Object or Collection › Holdout): where one of ``meshes`` is the nearest
    surface, colour and alpha become 0, a hole to what is composited behind, as in
    Cycles. The meshes were drawn normally (so they hide what is behind them); this pass
    draws them again with depth LESS_EQUAL against the final depth, no depth write and
    the colour (0, 0, 0, 0) written without blending, from both sides."""
    return DrawPass("holdout", meshes, HOLDOUT, color=(0.0, 0.0, 0.0, 0.0), kind=PassKind.HOLDOUT)


def transparent_meshes(scene: SceneData, geometry: tuple[str, ...]) -> tuple[str, ...]:
    """The meshes of ``geometry`` whose material alpha is below 1."""
    return tuple(g for g in geometry if g in scene.meshes and scene.meshes[g].material.base_color[3] < 1.0)


def transparent_pass(scene: SceneData, meshes: tuple[str, ...], cull: CullMode = CullMode.BACK) -> DrawPass:
    """Meshes with alpha < 1 over everything drawn before: sorted back to front by the
    distance of their bounding-box centres from the camera, alpha-blended (SRC_ALPHA,
    INV_SRC_ALPHA), depth tested LESS_EQUAL without depth writes, so each shows what is
    behind it (objects sorted, not triangles: EEVEE's Blended mode does the same). In
    mirrors the same, after the mirror's opaque world (``_mirror_level``)."""
    eye = scene.camera.position

    def distance(name: str) -> float:
        corners = scene.meshes[name].bounding_corners
        return float(np.linalg.norm(corners[:, :3].mean(axis=0) - eye))

    order = tuple(sorted(meshes, key=distance, reverse=True))
    return DrawPass("transparent", order, oriented(TRANSPARENT, cull=cull), kind=PassKind.TRANSPARENT)


# Execution and the camera helpers live in their own modules; these names stay
# importable from here (``addon.core`` imports this module first, so the cycle closes).
from .execution import (  # noqa: E402
    TWO_SIDED_KINDS,
    Device,
    DrawCall,
    draw_calls,
    mesh_pso,
    normal_matrix,
    pass_lights,
    run_passes,
    spot_falloff,
)
