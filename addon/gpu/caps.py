"""What the GPU and its driver can do, as one value: every path choice of the executor is
read from a ``DriverCaps`` (Mesa's way: decide per state once, from capabilities), never
from the renderer string or Blender's version at draw time.

``probe()`` reads the facts once per GPU context (vendor, renderer, driver version,
Blender version, limits) and derives the choices; ``effective()`` then drops what the
self-test (``addon.gpu.selftest``) found failing on this GPU and driver. Tests force any
set with ``forced(caps)``.

The choices:

- ``paths``: which of the executor's three exact paths may run ("hardware": stencil only
  read, hardware depth test and blend; "atomic": stencil by compare-and-swap; "ordered":
  exact submission order per pixel, the fallback for everything). A draw whose path is
  not allowed takes the ordered path.
- ``early_depth``: the atomic path's early-depth variant samples the depth texture it has
  attached (writes off) right after draws that wrote it: coherent on llvmpipe (tested),
  but a GPU with depth caches needs a texture barrier the Python API does not offer.
- ``barrier``: how image writes are made visible to later image loads, fetches and
  read-backs: "compute" (an empty compute dispatch, after which Blender issues
  ``GPU_memory_barrier(TEXTURE_FETCH | SHADER_IMAGE_ACCESS)``), or "none". The probe
  always chooses "compute": without it llvmpipe gave the same pixels but a later
  Workbench render in the same process crashed, so "none" is only a forced test setting.
- ``scratch_target``: colour-masked atomic draws render into a scratch colour target,
  because llvmpipe skips the fragment shader (image writes included) when every colour
  channel is masked; harmless elsewhere, so every driver uses it.
- ``depth_write_declared``: shaders declare that they write ``gl_FragDepth`` with any
  value (Blender 4.5+ declares ``depth_unchanged`` by default, which lets a real GPU test
  the interpolated depth instead of the exact one).
- ``max_sample_planes``: MSAA sample planes the device pool keeps in all.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from typing import Any

__all__ = ["PATHS", "DriverCaps", "current", "effective", "forced", "path_variants", "probe"]

PATHS = ("hardware", "atomic", "ordered")


@dataclass(frozen=True)
class DriverCaps:
    vendor: str = ""
    renderer: str = ""
    driver_version: str = ""
    blender_version: tuple[int, int, int] = (0, 0, 0)
    max_texture_size: int = 16384
    paths: frozenset[str] = field(default_factory=lambda: frozenset(PATHS))
    early_depth: bool = False
    barrier: str = "compute"
    scratch_target: bool = True
    depth_write_declared: bool = True
    max_sample_planes: int = 8

    def __post_init__(self) -> None:
        if self.barrier not in ("compute", "none"):
            raise ValueError(f"barrier must be 'compute' or 'none', got {self.barrier!r}")
        unknown = set(self.paths) - set(PATHS)
        if unknown or "ordered" not in self.paths:
            raise ValueError(f"paths must be a subset of {PATHS} holding 'ordered', got {sorted(self.paths)}")

    @property
    def gpu_key(self) -> str:
        """This GPU and driver under this Blender: what self-test outcomes are stored by."""
        version = ".".join(str(v) for v in self.blender_version)
        return f"{self.vendor} | {self.renderer} | {self.driver_version} | Blender {version}"

    @property
    def choices(self) -> tuple[object, ...]:
        """The path choices alone (two sets with equal choices run the same code)."""
        return (tuple(sorted(self.paths)), self.early_depth, self.barrier, self.scratch_target,
                self.depth_write_declared)

    def allows(self, path: str) -> bool:
        return path in self.paths

    def with_(self, **changes: Any) -> DriverCaps:
        return replace(self, **changes)


def probe() -> DriverCaps:
    """The facts of the current GPU context and the choices they imply."""
    import bpy
    import gpu

    from .context import ensure_gpu

    ensure_gpu()
    renderer = str(gpu.platform.renderer_get())
    software = "llvmpipe" in renderer.lower() or "softpipe" in renderer.lower()
    return DriverCaps(
        vendor=str(gpu.platform.vendor_get()),
        renderer=renderer,
        driver_version=str(gpu.platform.version_get()),
        blender_version=(int(bpy.app.version[0]), int(bpy.app.version[1]), int(bpy.app.version[2])),
        max_texture_size=int(gpu.capabilities.max_texture_size_get()),
        early_depth=software,
        barrier="compute",  # (see the module docstring: "none" crashed a later Workbench render)
        depth_write_declared=hasattr(gpu.types.GPUShaderCreateInfo, "depth_write"),
    )


def path_variants(caps: DriverCaps) -> list[tuple[str, DriverCaps]]:
    """The path configurations this GPU may run, fastest first: its own choices, then
    each with one fast path fewer, down to the ordered path alone (which every draw can
    take). The self-test proves each; the first that passes is used."""
    variants = [("default", caps)]
    if caps.early_depth:
        variants.append(("no early depth", caps.with_(early_depth=False)))
    if caps.barrier == "none":
        variants.append(("compute barrier", caps.with_(barrier="compute", early_depth=False)))
    base = caps.with_(early_depth=False, barrier="compute")
    if "hardware" in caps.paths:
        variants.append(("atomic + ordered", base.with_(paths=frozenset({"atomic", "ordered"}))))
    variants.append(("ordered only", base.with_(paths=frozenset({"ordered"}))))
    return variants


_PROBED: dict[str, DriverCaps] = {}  # per GPU context (``runtime.gpu_context``)
_FORCED: list[DriverCaps] = []


def current() -> DriverCaps:
    """The capabilities the executor uses now: forced ones (tests), else ``effective``."""
    if _FORCED:
        return _FORCED[-1]
    return effective()


def known() -> DriverCaps | None:
    """The probed capabilities of the current GPU context if probed already (None:
    nothing is probed for asking: the sidebar)."""
    from .. import runtime

    return _PROBED.get(runtime.gpu_context) or next(iter(_PROBED.values()), None)


def probed() -> DriverCaps:
    from .. import runtime

    found = _PROBED.get(runtime.gpu_context)
    if found is None:
        found = _PROBED[runtime.gpu_context] = probe()
    return found


def effective() -> DriverCaps:
    """The probed choices less what the self-test stored as failing on this GPU: the
    first passing variant of ``path_variants`` (the probed one when none was tested)."""
    from . import selftest

    caps = probed()
    outcome = selftest.stored_outcome(caps.gpu_key)
    if not outcome:
        return caps
    for name, variant in path_variants(caps):
        if outcome.get(name, {}).get("passed", True):
            return variant
    return caps  # none passed: ``trusted()`` is False and renders use the reference device


def trusted() -> bool:
    """False when the self-test failed every path configuration of this GPU: renders
    then use the reference device."""
    from . import selftest

    if _FORCED:
        return True
    caps = probed()
    outcome = selftest.stored_outcome(caps.gpu_key)
    return not outcome or any(outcome.get(name, {}).get("passed", True) for name, _ in path_variants(caps))


@contextlib.contextmanager
def forced(caps: DriverCaps) -> Iterator[DriverCaps]:
    """Use ``caps`` (whatever this GPU is) while inside: how tests run every path here."""
    _FORCED.append(caps)
    try:
        yield caps
    finally:
        _FORCED.remove(caps)


def is_forced() -> bool:
    return bool(_FORCED)


def forget() -> None:
    """Probe again next time (a new file, unregister)."""
    _PROBED.clear()
