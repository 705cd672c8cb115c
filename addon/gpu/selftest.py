"""The conformance self-test (``bpy.ops.stencil_passes.self_test``): every path
configuration this GPU may run (``caps.path_variants``), each held to the reference
device on the same cases, at 1080p-class sizes:

- fixed cases (the double-blend case, depth-tested layers, back faces with INVERT and a
  write mask, NOT_EQUAL with a DEST_COLOR blend) and seeded random scenes;
- a sample of the exhaustive stencil table (func × op × outcome × face × masks, every
  stored value 0..255), exact;
- the fill rule (a triangle fan sharing edges through pixel centres: each pixel once) and
  D24/D32 depth edges (a depth tie, EQUAL and LESS_EQUAL redraws, ±1 depth bias at a
  rounding tie), exact;
- MSAA 4× (every sample's stencil, the resolve);
- one full mirror + shadow sequence at 1920 × 1080.

The outcome is stored per GPU and driver (``DriverCaps.gpu_key``) beside the extension's
user data; ``caps.effective()`` then uses the first configuration that passed, and when
none did renders use the reference device. A short text report for bug reports is
written next to it.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ..core.depth_stencil import (
    ComparisonFunc,
    DepthStencilDesc,
    DepthStencilOpDesc,
    DepthWriteMask,
    StencilOp,
    apply_stencil_op,
)
from ..core.depth_stencil import stencil_test as stencil_rule
from ..core.passes import SequenceOptions, run_passes, stencil_passes
from ..core.primitives import classic_scene
from ..core.raster import Blend, BlendDesc, BlendOp, CullMode, PipelineState, RasterizerDesc, ReferenceDevice

__all__ = ["CASES", "SelfTestResult", "report_path", "run", "stored_outcome"]

STENCIL_OK, COLOR_OK = 0.999, 0.995  # the suite's GPU-vs-reference tolerances
Device = Any


@dataclass(frozen=True)
class Case:
    """``draw(device)`` on a device of ``size`` (width, height, depth format, samples);
    ``exact``: stencil, depth codes and colour must be equal everywhere."""

    name: str
    size: tuple[int, int, str, int]
    draw: Callable[[Device], None]
    exact: bool = False


def _quad(x0: float, y0: float, x1: float, y1: float, z: float) -> npt.NDArray[np.float64]:
    return np.array([[[x0, y0, z, 1], [x1, y0, z, 1], [x1, y1, z, 1]],
                     [[x0, y0, z, 1], [x1, y1, z, 1], [x0, y1, z, 1]]], dtype=np.float64)


_NO_CULL = RasterizerDesc(CullMode.NONE)
F, Op = ComparisonFunc, StencilOp


def _fixed(device: Device) -> None:
    shadow = DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INCR, F.EQUAL)
    draws = [
        (np.concatenate([_quad(-1, 1, 0.3, -0.4, 0.5), _quad(-0.3, 0.4, 1, -1, 0.5)]),
         PipelineState(DepthStencilDesc(False, DepthWriteMask.ZERO, F.LESS, True, 0xFF, 0xFF, shadow, shadow),
                       BlendDesc.alpha_blend(), _NO_CULL), 0, (0, 0, 0, 0.5)),
        (np.concatenate([_quad(-0.5, 0.5, 0.5, -0.5, 0.3), _quad(-1, 1, 1, -1, 0.6)]),
         PipelineState(rasterizer=_NO_CULL), 0, (0.2, 0.9, 0.4, 1.0)),
        (_quad(-1, 1, 1, -1, 0.45)[:, ::-1],
         PipelineState(DepthStencilDesc(True, DepthWriteMask.ALL, F.LESS, True, 0xFF, 0x0F, DepthStencilOpDesc(),
                                        DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INVERT, F.ALWAYS)),
                       BlendDesc(), RasterizerDesc(CullMode.FRONT)), 0, (1, 1, 1, 1)),
        (_quad(-1, 1, 1, -1, 0.45),
         PipelineState(DepthStencilDesc(True, DepthWriteMask.ALL, F.NOT_EQUAL),
                       BlendDesc(True, Blend.DEST_COLOR, Blend.ZERO, BlendOp.ADD, 0xF), _NO_CULL),
         0, (0.5, 0.5, 0.5, 1)),
    ]
    device.clear_render_target((0.8, 0.7, 0.6, 1.0))
    device.clear_depth_stencil(depth_value=0.9, stencil_value=0)
    device.clear_depth_stencil(depth=False, stencil_value=3, rects=[(0, 0, 200, 120)])
    for tris, pso, ref, color in draws:
        device.draw(tris, pso, ref, color)


def _random(seed: int) -> Callable[[Device], None]:
    def draw(device: Device) -> None:
        rng = np.random.default_rng(seed)
        device.clear_render_target(tuple(float(v) for v in rng.uniform(0, 1, 4).round(3)))
        device.clear_depth_stencil(depth_value=float(rng.uniform(0.2, 1.0)), stencil_value=int(rng.integers(0, 256)))
        faces = list(F), list(Op)
        for _ in range(6):
            n = int(rng.integers(1, 12))
            w = rng.uniform(0.5, 2.0, (n, 3))
            tris = np.stack([rng.uniform(-1.3, 1.3, (n, 3)) * w, rng.uniform(-1.3, 1.3, (n, 3)) * w,
                             rng.uniform(-0.1, 1.05, (n, 3)) * w, w], axis=-1)

            def face() -> DepthStencilOpDesc:
                ops = [faces[1][int(rng.integers(8))] for _ in range(3)]
                return DepthStencilOpDesc(ops[0], ops[1], ops[2], faces[0][int(rng.integers(8))])

            write = DepthWriteMask.ALL if rng.random() < 0.7 else DepthWriteMask.ZERO
            ds = DepthStencilDesc(bool(rng.random() < 0.8), write, faces[0][int(rng.integers(8))],
                                  bool(rng.random() < 0.8), int(rng.integers(0, 256)), int(rng.integers(0, 256)),
                                  face(), face())
            blend = (BlendDesc(), BlendDesc.alpha_blend(), BlendDesc.no_color())[int(rng.integers(3))]
            pso = PipelineState(ds, blend, RasterizerDesc(list(CullMode)[int(rng.integers(3))], bool(rng.random() < 0.5)))
            device.draw(tris, pso, int(rng.integers(0, 256)), rng.uniform(0, 1, (n, 3, 4)))
    return draw


_MASKS = {"full": (0xFF, 0xFF), "split": (0x0F, 0xF0), "partial": (0x5A, 0x3C), "zero": (0x00, 0x00)}
# One row of 256 stored values per combination; every 4th of the exhaustive table's 1536.
TABLE = list(itertools.product(F, Op, ("fail", "depth_fail", "pass"), (True, False), _MASKS))[::4]
TABLE_REF = 0x6B


def _table(device: Device) -> None:
    h = len(TABLE)
    device.clear_depth_stencil(depth_value=0.5)
    for v in range(256):
        device.clear_depth_stencil(depth=False, stencil_value=v, rects=[(v, 0, v + 1, h)])
    for row, (func, op, slot, front, masks) in enumerate(TABLE):
        read, write = _MASKS[masks]
        ops = {"fail": Op.KEEP, "depth_fail": Op.KEEP, "pass": Op.KEEP, slot: op}
        face = DepthStencilOpDesc(ops["fail"], ops["depth_fail"], ops["pass"], func)
        other = DepthStencilOpDesc(Op.ZERO, Op.ZERO, Op.ZERO, F.ALWAYS)  # must not be used
        pso = PipelineState(DepthStencilDesc(True, DepthWriteMask.ZERO, F.LESS, True, read, write, face if front else other,
                                             other if front else face),
                            BlendDesc.no_color(), RasterizerDesc(CullMode.NONE, False))
        z = 0.25 if slot != "depth_fail" else 0.75
        y0, y1 = 1 - 2 * row / h, 1 - 2 * (row + 1) / h
        quad = np.array([[[-1, y0, z, 1], [1, y0, z, 1], [1, y1, z, 1]], [[-1, y0, z, 1], [1, y1, z, 1], [-1, y1, z, 1]]])
        device.draw(quad if front else quad[:, ::-1], pso, TABLE_REF)


def table_expected() -> npt.NDArray[np.uint8]:
    """The table by the rules alone (``core.depth_stencil``), one row per combination."""
    values = np.arange(256)
    rows = []
    for func, op, slot, _front, masks in TABLE:
        read, write = _MASKS[masks]
        ops = {"fail": Op.KEEP, "depth_fail": Op.KEEP, "pass": Op.KEEP, slot: op}
        passed = stencil_rule(TABLE_REF, values, read, func)
        chosen = ops["pass"] if slot != "depth_fail" else ops["depth_fail"]
        on_pass = apply_stencil_op(chosen, values, TABLE_REF, write)
        on_fail = apply_stencil_op(ops["fail"], values, TABLE_REF, write)
        rows.append(np.where(passed, on_pass, on_fail))
    return np.asarray(rows, dtype=np.uint8)


def _fill_rule(device: Device) -> None:
    """A fan of 12 triangles around a centre on a pixel centre, edges through pixel
    centres: with INCR from 0 every covered pixel is 1 (never 2, never a gap)."""
    w, h = device.width, device.height
    cx, cy = 2 * (101.5 / w) - 1, 1 - 2 * (60.5 / h)
    angles = np.linspace(0, 2 * np.pi, 13)
    rim = [(cx + 0.6 * np.cos(a), cy + 0.6 * np.sin(a)) for a in angles]
    tris = np.array([[[cx, cy, 0.5, 1], [*rim[i], 0.5, 1], [*rim[i + 1], 0.5, 1]] for i in range(12)])
    incr = DepthStencilOpDesc(Op.KEEP, Op.KEEP, Op.INCR, F.ALWAYS)
    device.clear_depth_stencil()
    device.draw(tris, PipelineState(DepthStencilDesc(False, DepthWriteMask.ZERO, F.LESS, True, 0xFF, 0xFF, incr, incr),
                                    BlendDesc.no_color(), _NO_CULL))


def _depth_edges(device: Device) -> None:
    """A D24 rounding tie (z = 0.5) biased by ±1, an EQUAL and a LESS_EQUAL redraw of the
    same depth, and a near-1 depth."""
    device.clear_render_target((0, 0, 0, 1))
    device.clear_depth_stencil(depth_value=1.0)
    for i, (z, bias) in enumerate(((0.5, 1), (0.3, -1), (0.7, -1), (0.999999, 0))):
        x0 = -1 + 0.5 * i
        device.draw(_quad(x0, 1, x0 + 0.5, 0, z), PipelineState(rasterizer=RasterizerDesc(CullMode.NONE, depth_bias=bias)),
                    0, (0.2 * i, 0.5, 0.1, 1))
    same = _quad(-1, 0, 1, -1, 0.5)
    device.draw(same, PipelineState(rasterizer=_NO_CULL), 0, (1, 0, 0, 1))
    device.draw(same, PipelineState(DepthStencilDesc(depth_func=F.EQUAL), rasterizer=_NO_CULL), 0, (0, 1, 0, 1))
    device.draw(same, PipelineState(DepthStencilDesc(depth_func=F.LESS_EQUAL), BlendDesc.alpha_blend(), _NO_CULL),
                0, (0, 0, 1, 0.5))


def _classic(device: Device) -> None:
    scene, geometry, mirrors, casters, receivers = classic_scene(device.width, device.height)
    passes = stencil_passes(scene, geometry, mirrors, casters, receivers, SequenceOptions(mirror_depth=2))
    run_passes(device, scene, passes)


CASES: tuple[Case, ...] = (
    Case("fixed cases", (256, 144, "D24_UNORM_S8_UINT", 1), _fixed, exact=True),
    *(Case(f"random scene {seed}", (192, 108, ("D24_UNORM_S8_UINT", "D32_FLOAT_S8X24_UINT")[seed % 2], 1),
           _random(seed)) for seed in range(4)),
    Case("stencil table", (256, len(TABLE), "D24_UNORM_S8_UINT", 1), _table, exact=True),
    Case("fill rule", (200, 120, "D24_UNORM_S8_UINT", 1), _fill_rule, exact=True),
    Case("D24 depth edges", (160, 80, "D24_UNORM_S8_UINT", 1), _depth_edges, exact=True),
    Case("D32 depth edges", (160, 80, "D32_FLOAT_S8X24_UINT", 1), _depth_edges, exact=True),
    Case("MSAA 4x", (192, 108, "D24_UNORM_S8_UINT", 4), _random(7)),
    Case("mirror + shadow 1080p", (1920, 1080, "D24_UNORM_S8_UINT", 1), _classic),
)


@dataclass
class SelfTestResult:
    """Per configuration: passed, the lowest agreement (0..1) and each case's."""

    gpu_key: str
    outcome: dict[str, dict[str, Any]] = field(default_factory=dict)
    seconds: float = 0.0
    report: str = ""

    @property
    def usable(self) -> str | None:
        """The configuration renders use (the first that passed), None if none did."""
        return next((name for name, o in self.outcome.items() if o["passed"]), None)


def _buffers(device: Device, samples: int) -> tuple[npt.NDArray[Any], npt.NDArray[Any], npt.NDArray[Any]]:
    stencil = device.stencil_samples if samples > 1 else device.stencil
    return np.asarray(stencil), np.asarray(device.depth_codes), np.asarray(device.color)


def _agreement(case: Case, ref: tuple[npt.NDArray[Any], ...], got: tuple[npt.NDArray[Any], ...]) -> tuple[bool, float]:
    stencil = float(np.mean(ref[0] == got[0]))
    color = float(np.mean(np.abs(ref[2] - got[2]).max(axis=-1) <= 1 / 255))
    if case.exact:
        depth = float(np.mean(ref[1] == got[1]))
        return stencil == 1.0 and depth == 1.0 and color == 1.0, min(stencil, depth, color)
    return stencil >= STENCIL_OK and color >= COLOR_OK, min(stencil, color)


def run(progress: Callable[[float, str], None] | None = None) -> SelfTestResult:
    """Run every case on every path configuration of this GPU, store the outcome and
    the report; returns them. Needs a GPU context (``gpu_probe.gpu_available``)."""
    from . import caps as caps_mod
    from .executor import GPUDevice

    started = time.perf_counter()
    base = caps_mod.probed()
    variants = caps_mod.path_variants(base)
    result = SelfTestResult(base.gpu_key)
    references: dict[str, tuple[npt.NDArray[Any], ...]] = {}
    steps = len(CASES) * (len(variants) + 1)
    done = 0
    for case in CASES:
        w, h, fmt, samples = case.size
        dev = ReferenceDevice(w, h, fmt, sample_count=samples)
        case.draw(dev)
        references[case.name] = _buffers(dev, samples)
        done += 1
        if progress is not None:
            progress(done / steps, f"reference: {case.name}")
    if np.any(references["stencil table"][0] != table_expected()):
        raise AssertionError("the reference device disagrees with the stencil rules: please report this")
    for name, variant in variants:
        cases: dict[str, float] = {}
        passed = True
        for case in CASES:
            w, h, fmt, samples = case.size
            device = GPUDevice(w, h, fmt, sample_count=samples, caps=variant)
            try:
                case.draw(device)
                ok, agreement = _agreement(case, references[case.name], _buffers(device, samples))
            except Exception as exc:  # a driver that cannot run this path at all fails it
                ok, agreement = False, 0.0
                cases[f"{case.name} error"] = str(exc)  # type: ignore[assignment]
            finally:
                device.free()
            passed &= ok
            cases[case.name] = round(agreement, 6)
            done += 1
            if progress is not None:
                progress(done / steps, f"{name}: {case.name}")
        result.outcome[name] = {"passed": passed, "agreement": min(v for v in cases.values()
                                                                   if isinstance(v, float)),
                                "cases": cases}
    result.seconds = time.perf_counter() - started
    result.report = _report_text(base, result)
    _store(result)
    return result


def _report_text(base: Any, result: SelfTestResult) -> str:
    import bpy

    lines = ["Stencil Passes GPU self-test", f"GPU: {base.vendor} / {base.renderer}",
             f"Driver: {base.driver_version}", f"Blender: {bpy.app.version_string}",
             f"Time: {result.seconds:.1f} s", ""]
    for name, outcome in result.outcome.items():
        lines.append(f"{'PASS' if outcome['passed'] else 'FAIL'}  {name}: lowest agreement "
                     f"{outcome['agreement'] * 100:.3f} %")
        for case, value in outcome["cases"].items():
            lines.append(f"      {case}: {value if isinstance(value, str) else f'{value * 100:.3f} %'}")
    usable = result.usable
    lines += ["", f"Renders use: {usable}" if usable else "Renders use: the reference device (no path passed)"]
    return "\n".join(lines) + "\n"


def _folder() -> str:
    import bpy

    root = (__package__ or "").rsplit(".addon", 1)[0]
    with contextlib.suppress(ValueError, RuntimeError, AttributeError, TypeError):
        return str(bpy.utils.extension_path_user(root, create=True))
    folder = bpy.utils.user_resource("CONFIG", path="stencil_passes", create=True)
    return str(folder)


def _store_path() -> str:
    return os.path.join(_folder(), "gpu_self_test.json")


def report_path() -> str:
    """The text report of the last self-test (attach it to a bug report)."""
    return os.path.join(_folder(), "gpu_self_test_report.txt")


_OUTCOMES: dict[str, dict[str, Any]] | None = None


def _outcomes() -> dict[str, dict[str, Any]]:
    global _OUTCOMES
    if _OUTCOMES is None:
        try:
            with open(_store_path(), encoding="utf-8") as f:
                _OUTCOMES = dict(json.load(f))
        except (OSError, ValueError):
            _OUTCOMES = {}
    return _OUTCOMES


def stored_outcome(gpu_key: str) -> dict[str, Any]:
    """The stored outcome of this GPU and driver: {configuration: {passed, ...}}, or {}."""
    entry = _outcomes().get(gpu_key)
    return dict(entry["outcome"]) if isinstance(entry, dict) and "outcome" in entry else {}


def last_result(gpu_key: str) -> dict[str, Any]:
    entry = _outcomes().get(gpu_key)
    return dict(entry) if isinstance(entry, dict) else {}


def _store(result: SelfTestResult) -> None:
    outcomes = _outcomes()
    outcomes[result.gpu_key] = {"outcome": result.outcome, "seconds": round(result.seconds, 2),
                                "usable": result.usable, "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    with contextlib.suppress(OSError):
        with open(_store_path(), "w", encoding="utf-8") as f:
            json.dump(outcomes, f, indent=1)
        with open(report_path(), "w", encoding="utf-8") as f:
            f.write(result.report)


def ensure_tested() -> None:
    """The self-test, quietly, the first time the GPU executor is used on a GPU and
    driver without a stored outcome (``STENCIL_PASSES_SELF_TEST=0`` skips it)."""
    from . import caps as caps_mod

    if caps_mod.is_forced() or os.environ.get("STENCIL_PASSES_SELF_TEST") == "0":
        return
    if not stored_outcome(caps_mod.probed().gpu_key):
        run()


def forget() -> None:
    """Read the stored outcomes again next time (tests, another user folder)."""
    global _OUTCOMES
    _OUTCOMES = None


@contextlib.contextmanager
def outcome_for_tests(gpu_key: str, outcome: dict[str, Any]) -> Iterator[None]:
    """Pretend this outcome is stored for ``gpu_key`` while inside (nothing written)."""
    outcomes = _outcomes()
    kept = outcomes.get(gpu_key)
    outcomes[gpu_key] = {"outcome": outcome}
    try:
        yield
    finally:
        if kept is None:
            outcomes.pop(gpu_key, None)
        else:
            outcomes[gpu_key] = kept
