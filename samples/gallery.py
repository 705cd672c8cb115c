"""``make gallery``: what each stencil step fixes, as one contact sheet.

Row 1–2: the demo's frame with the improved sequence, the book's, and each teaching mode
switched off (the artifact it prevents). Rows below: a film strip of that frame, the
colour and the stencil (false colours, ``viewport.false_colour``) after every pass,
labelled with the pass's identity (index, kind, level, mirror chain, light). Written to
``out/gallery.png``.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="stencil_passes_gallery_"))
sys.path.insert(0, os.path.join(ROOT, "samples"))

import bpy  # noqa: E402
import numpy as np  # noqa: E402
import stencil_demo  # noqa: E402

TILE_W, TILE_H, LABEL_H = 384, 216, 22
# (label, frame, settings switched) — each teaching mode off shows its artifact.
MODES = (
    ("improved sequence", 1, {}),
    ("the book's sequence", 1, {"book_sequence": True}),
    ("no stencil test: reflection spills", 1, {"use_stencil": False}),
    ("no winding flip: inside out", 1, {"flip_winding": False}),
    ("no clip plane: behind the mirror shows", 1, {"clip_at_mirror": False}),
    ("no confinement: shadow off the floor", 7, {"confine_to_receiver": False}),
    ("no shadow lift: z-fighting", 1, {"shadow_lift": False}),
    ("no darken-once: dark overlaps", 1, {"prevent_double_blend": False}),
    ("two-sided mirrors", 1, {"two_sided_mirrors": True}),
)


def _labels(texts: list[str]) -> list[np.ndarray]:
    """Each text drawn by Blender's font engine into a (LABEL_H, TILE_W) grey image."""
    import blf
    import gpu
    from mathutils import Matrix

    out = []
    offscreen = gpu.types.GPUOffScreen(TILE_W, LABEL_H)
    try:
        for text in texts:
            with offscreen.bind():
                fb = gpu.state.active_framebuffer_get()
                fb.clear(color=(0.0, 0.0, 0.0, 1.0))
                with gpu.matrix.push_pop(), gpu.matrix.push_pop_projection():
                    gpu.matrix.load_matrix(Matrix.Identity(4))
                    gpu.matrix.load_projection_matrix(Matrix(((2 / TILE_W, 0, 0, -1), (0, 2 / LABEL_H, 0, -1),
                                                              (0, 0, 1, 0), (0, 0, 0, 1))))
                    blf.size(0, 13)
                    blf.color(0, 1.0, 1.0, 1.0, 1.0)
                    blf.position(0, 6, 6, 0)
                    blf.draw(0, text)
                buffer = fb.read_color(0, 0, TILE_W, LABEL_H, 4, 0, "FLOAT")
            pixels = np.asarray(buffer.to_list(), dtype=np.float32).reshape(LABEL_H, TILE_W, 4)[::-1]
            out.append(pixels[..., 0])
    finally:
        offscreen.free()
    return out


def _tile(image: np.ndarray, label: np.ndarray, linear: bool = True) -> np.ndarray:
    """An image scaled to the tile (nearest), display-encoded, with its label above."""
    h, w = image.shape[:2]
    ys = (np.arange(TILE_H) * h // TILE_H).clip(0, h - 1)
    xs = (np.arange(TILE_W) * w // TILE_W).clip(0, w - 1)
    rgb = np.clip(image[ys][:, xs, :3], 0.0, 1.0)
    if linear:  # scene-linear colour → sRGB, as the PNG of a frame
        rgb = np.where(rgb <= 0.0031308, rgb * 12.92, 1.055 * np.power(rgb, 1 / 2.4) - 0.055)
    tile = np.zeros((TILE_H + LABEL_H, TILE_W, 3), dtype=np.float32)
    tile[:LABEL_H] = label[..., None]
    tile[LABEL_H:] = rgb
    return tile


def _sheet(tiles: list[np.ndarray], columns: int) -> np.ndarray:
    rows = -(-len(tiles) // columns)
    th, tw = tiles[0].shape[:2]
    sheet = np.full((rows * (th + 4), columns * (tw + 4), 3), 0.12, dtype=np.float32)
    for i, tile in enumerate(tiles):
        r, c = divmod(i, columns)
        sheet[r * (th + 4):r * (th + 4) + th, c * (tw + 4):c * (tw + 4) + tw] = tile
    return sheet


def main() -> int:
    out = os.path.join(ROOT, "out")
    os.makedirs(out, exist_ok=True)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    stencil_demo.ensure_extension()
    bake = importlib.import_module("stencil_passes.addon.bake")
    viewport = importlib.import_module("stencil_passes.addon.viewport")
    try:
        scene = stencil_demo.build(bpy.context.scene, 640, 360)
        settings = scene.stencil_passes
        images, texts = [], []
        for label, frame, switches in MODES:
            skull = scene.objects["Skull"]
            keep = skull.animation_data.action if skull.animation_data else None
            if "clip_at_mirror" in switches:  # a skull behind the wall shows what clipping hides
                skull.animation_data.action = None
                skull.location = (1.0, 1.5, 1.5)
            for name, value in switches.items():
                setattr(settings, name, value)
            scene.frame_set(frame)
            images.append(bake.bake_frame(scene).color)
            texts.append(f"{label} (frame {frame})")
            for name, value in switches.items():
                setattr(settings, name, not value)
            if "clip_at_mirror" in switches:
                skull.animation_data.action = keep
        scene.frame_set(1)
        strip = bake.bake_frame(scene, per_pass=True)
        for index, p, color, _depth, stencil in strip.per_pass:
            ident = f"{index:02d} {p.kind} L{p.level}" + (f" {'/'.join(p.chain)}" if p.chain else "") + (
                f" {p.light}" if p.light else "")
            images.append(color)
            texts.append(ident)
            images.append(viewport.false_colour(stencil))
            texts.append(ident + " stencil")
        labels = _labels(texts)
        tiles = []
        for i, (image, label) in enumerate(zip(images, labels, strict=True)):
            is_stencil = i >= len(MODES) and (i - len(MODES)) % 2 == 1
            tiles.append(_tile(image, label, linear=not is_stencil))
        sheet = _sheet(tiles[:len(MODES)], 3)
        film = _sheet(tiles[len(MODES):], 4)
        width = max(sheet.shape[1], film.shape[1])

        def pad(a: np.ndarray) -> np.ndarray:
            return np.pad(a, ((0, 0), (0, width - a.shape[1]), (0, 0)), constant_values=0.12)

        image = np.concatenate([pad(sheet), np.full((12, width, 3), 0.12, np.float32), pad(film)])
        rgba = np.concatenate([image, np.ones(image.shape[:2] + (1,), np.float32)], axis=2)
        path = os.path.join(out, "gallery.png")
        # Already display-encoded: write the values as they are.
        importlib.import_module("stencil_passes.addon.core.image_io").write_png(path, rgba, srgb=False)
        print(f"wrote {path} ({len(MODES)} modes, {len(strip.per_pass)} passes)")
        import shutil

        shutil.copyfile(path, os.path.join(ROOT, "docs", "gallery.png"))  # the README's picture
        return 0
    finally:
        sys.modules["stencil_passes"].unregister()


if __name__ == "__main__":
    sys.exit(main())
