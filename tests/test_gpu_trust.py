"""Trust on every GPU (README › GPU trust): capabilities as data, the self-test users run,
what its outcome changes, and a self-test that cannot run saying why."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
from conftest import ROOT, ext, reported
from test_bake import add_mirror, build_wall_room


@pytest.fixture
def room(fresh, gpu_ready):
    bpy = build_wall_room(fresh)
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    return bpy


def test_no_code_outside_the_caps_reads_the_renderer_or_blenders_version_to_pick_a_path():
    offenders = []
    for folder, _dirs, files in os.walk(os.path.join(ROOT, "addon", "gpu")):
        for name in files:
            if not name.endswith(".py") or name == "caps.py":
                continue
            with open(os.path.join(folder, name), encoding="utf-8") as f:
                text = f.read()
            offenders += [f"{name}: {m}" for m in re.findall(r"renderer_get|app\.version\b(?!_string)|\"llvmpipe\"", text)]
    assert offenders == []


def test_forced_capabilities_pick_the_paths(room):
    caps, executor = ext("addon.gpu.caps"), ext("addon.gpu.executor")
    probed = caps.probed()
    assert probed.gpu_key and probed.renderer and probed.max_texture_size >= 4096
    scene = room.context.scene
    counts = {}
    for name, variant in caps.path_variants(probed.with_(early_depth=True)):
        with caps.forced(variant):
            assert caps.current() is variant
            device = executor.GPUDevice(64, 48)
            assert device.caps is variant and device.early_depth == variant.early_depth
            device.free()
            baked = ext("addon.bake").bake_frame(scene)
            device = ext("addon.runtime").pooled_device(*baked.mirror_mask.shape[::-1])
            counts[name] = (dict(device.path_counts), device.early_draws, baked.mirror_mask.copy())
    assert counts["ordered only"][0]["hardware"] == counts["ordered only"][0]["atomic"] == 0
    assert counts["atomic + ordered"][0]["hardware"] == 0 and counts["atomic + ordered"][0]["atomic"] > 0
    assert counts["default"][0]["hardware"] > 0 and counts["default"][1] > 0
    assert counts["no early depth"][1] == 0
    masks = [c[2] for c in counts.values()]
    assert all(np.array_equal(m, masks[0]) for m in masks)  # every path, the same mask
    with pytest.raises(ValueError, match="holding 'ordered'"):
        probed.with_(paths=frozenset({"hardware"}))


def test_the_self_test_operator_reports_stores_and_writes_its_report(room):
    bpy = room
    selftest, caps = ext("addon.gpu.selftest"), ext("addon.gpu.caps")
    assert bpy.ops.stencil_passes.self_test() == {"FINISHED"}
    key = caps.probed().gpu_key
    outcome = selftest.stored_outcome(key)
    names = [name for name, _ in caps.path_variants(caps.probed())]
    assert list(outcome) == names and all(o["passed"] for o in outcome.values()), outcome
    for o in outcome.values():
        assert set(o["cases"]) >= {"stencil table", "fill rule", "D24 depth edges", "D32 depth edges", "MSAA 4x",
                                   "mirror + shadow 1080p"}
        assert o["cases"]["stencil table"] == 1.0 and o["cases"]["D24 depth edges"] == 1.0
    with open(selftest.report_path(), encoding="utf-8") as f:
        report = f.read()
    assert f"GPU: {caps.probed().vendor} / {caps.probed().renderer}" in report
    assert "Driver: " in report and f"Blender: {bpy.app.version_string}" in report
    assert "PASS  default" in report and "Renders use: default" in report
    selftest.forget()  # read back from the file as a new process would
    assert selftest.stored_outcome(key) == outcome


def test_a_failing_path_is_not_used_again_and_none_passing_falls_back_once(room):
    bpy = room
    selftest, caps = ext("addon.gpu.selftest"), ext("addon.gpu.caps")
    scene = bpy.context.scene
    key = caps.probed().gpu_key
    names = [name for name, _ in caps.path_variants(caps.probed())]
    failing_default = {name: {"passed": name != "default", "agreement": 1.0, "cases": {}} for name in names}
    with selftest.outcome_for_tests(key, failing_default):
        assert caps.effective() == caps.path_variants(caps.probed())[1][1]  # the next exact path
        assert caps.trusted()
        baked = ext("addon.bake").bake_frame(scene)
        assert baked.executor == "GPU"
    none_pass = {name: {"passed": False, "agreement": 0.5, "cases": {}} for name in names}
    with selftest.outcome_for_tests(key, none_pass):
        assert not caps.trusted()
        first = ext("addon.bake").bake_frame(scene)
        second = ext("addon.bake").bake_frame(scene)
        assert first.executor == second.executor == "REFERENCE"
        warned = [w for w in first.warnings + second.warnings if "self-test failed every path" in w]
        assert len(warned) == 1  # one clear warning
        assert (first.mirror_mask == 1).sum() > 1000


def test_the_self_test_runs_once_by_itself_on_a_new_gpu(room, monkeypatch):
    """No stored outcome for this GPU: the first GPU render runs it, quietly."""
    monkeypatch.delenv("STENCIL_PASSES_SELF_TEST")  # (conftest turns the automatic run off)
    selftest, caps = ext("addon.gpu.selftest"), ext("addon.gpu.caps")
    store = selftest._store_path()
    if os.path.exists(store):
        os.remove(store)
    selftest.forget()
    assert not selftest.stored_outcome(caps.probed().gpu_key)
    ext("addon.bake").bake_frame(room.context.scene)
    assert os.path.exists(store) and selftest.stored_outcome(caps.probed().gpu_key)


def test_a_self_test_that_cannot_run_says_why(room, monkeypatch):
    probe = ext("addon.gpu_probe")
    monkeypatch.setattr(probe, "_answer", False)  # as on a machine whose EGL cannot start
    with reported(match="No GPU here .* the self-test needs one"):
        room.ops.stencil_passes.self_test()


def test_the_uniform_block_layout_is_generated_from_one_field_list(room):
    """The GLSL struct and the rows the executor packs come from SCENE_PASS_FIELDS: a
    shader reading fields back from a packed block gets exactly what was packed there."""
    import gpu
    from gpu_extras.batch import batch_for_shader

    shaders = ext("addon.gpu.shaders")
    rows_of, total = shaders.SCENE_PASS_ROWS, shaders.SCENE_PASS_ROW_COUNT
    for name, kind, _count in shaders.SCENE_PASS_FIELDS:
        assert f"{kind} {name}" in shaders.SCENE_PASS_STRUCT
    block = np.zeros((total, 4), dtype=np.float32)
    probes = {"eye": 0, "ambient": 0, "mat_params": 0, "l_vec": 2, "l_spot": 15, "clip_planes": 5}
    for k, (name, index) in enumerate(probes.items()):
        block[rows_of[name] + index] = (k + 0.25, k + 0.5, k + 0.75, 1.0)
    info = gpu.types.GPUShaderCreateInfo()
    info.typedef_source(shaders.SCENE_PASS_STRUCT)
    info.uniform_buf(0, "ScenePass", "sp")
    info.push_constant("INT", "which")
    info.vertex_in(0, "VEC2", "pos")
    info.fragment_out(0, "VEC4", "frag")
    info.vertex_source("void main() { gl_Position = vec4(pos, 0.0, 1.0); }")
    reads = ["sp.eye", "sp.ambient", "sp.mat_params", "sp.l_vec[2]", "sp.l_spot[15]", "sp.clip_planes[5]"]
    info.fragment_source("void main() { frag = " + " : ".join(
        f"which == {i} ? {r}" for i, r in enumerate(reads)) + " : vec4(-1.0); }")
    shader = gpu.shader.create_from_info(info)
    batch = batch_for_shader(shader, "TRIS", {"pos": ((-1, -1), (3, -1), (-1, 3))})
    ubo = gpu.types.GPUUniformBuf(gpu.types.Buffer("FLOAT", block.size, block.ravel()))
    offscreen = gpu.types.GPUOffScreen(4, 4, format="RGBA32F")
    try:
        for k in range(len(reads)):
            with offscreen.bind():
                shader.bind()
                shader.uniform_block("sp", ubo)
                shader.uniform_int("which", k)
                batch.draw(shader)
                got = np.array(gpu.state.active_framebuffer_get().read_color(1, 1, 1, 1, 4, 0, "FLOAT").to_list())
            assert np.allclose(got.ravel(), (k + 0.25, k + 0.5, k + 0.75, 1.0)), reads[k]
    finally:
        offscreen.free()
