"""Render farms (README › Render farms): the Flamenco job type compiled under Node with a
stub of Flamenco's API, its command lines run through a launcher that maps Blender's
command line onto the ``bpy`` module, and every frame's EXR checked against a local
bake of the same frame."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, USER_RESOURCES, ext
from test_bake import add_mirror, build_wall_room

JOB_TYPE = os.path.join(ROOT, "farm", "flamenco", "stencil_passes_masks.js")
LAUNCHER = os.path.join(ROOT, "tests", "blender_cli.py")
NODE = shutil.which("node")
needs_node = pytest.mark.skipif(NODE is None, reason="Node.js is not installed (the README names it)")


@needs_node
def test_the_job_type_under_nodes_test_runner():
    done = subprocess.run([NODE, "--test", os.path.join(ROOT, "tests", "flamenco")], capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "# pass 5" in done.stdout and "# fail 0" in done.stdout


def shot(bpy, tmp_path, rigged=True):
    """A 6-frame shot: the green cube moves across the mirror, which reflects it."""
    build_wall_room(bpy)
    scene = bpy.context.scene
    cube = bpy.data.objects["Cube"]
    for frame, x in ((1, -1.6), (6, 0.8)):
        cube.location.x = x
        cube.keyframe_insert("location", frame=frame)
    scene.frame_start, scene.frame_end = 1, 6
    if rigged:
        add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    path = str(tmp_path / "shot.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return scene, path


def compile_job(tmp_path, blend, frames="1-6", chunk=4, output=None, job_type=JOB_TYPE):
    settings = {"frames": frames, "chunk_size": chunk, "mask_output_root": str(tmp_path / "farm"),
                "add_path_components": 0, "blendfile": blend, "scene": "Scene",
                "mask_output_path": output or str(tmp_path / "farm" / "shot" / "{timestamp}" / "masks"
                                                  / "stencil_######.exr"),
                "render_output_root": str(tmp_path / "farm"),
                "render_output_path": str(tmp_path / "farm" / "render" / "{timestamp}" / "f_######")}
    variables = {"blender": f"{sys.executable} {LAUNCHER}", "blenderArgs": "-b -y"}
    done = subprocess.run([NODE, os.path.join(ROOT, "tests", "flamenco", "compile.js"), job_type,
                           json.dumps(settings), json.dumps(variables)], capture_output=True, text=True, check=True)
    return json.loads(done.stdout)


def run_task(line, **env):
    environment = dict(os.environ, BLENDER_USER_RESOURCES=USER_RESOURCES, **env)
    return subprocess.run(line, capture_output=True, text=True, env=environment, timeout=600)


def channels(path):
    return ext("addon.exr").read_channels(path)


@needs_node
def test_a_shot_in_chunks_bakes_exactly_its_frames_as_a_local_bake(fresh, gpu_ready, tmp_path):
    bpy = fresh
    scene, blend = shot(bpy, tmp_path)
    job = compile_job(tmp_path, blend)
    assert [t["name"] for t in job["tasks"]] == ["masks-1-4", "masks-5,6"]
    masks = os.path.dirname(job["settings"]["mask_output_path"])
    started = time.perf_counter()
    for task in job["tasks"]:
        (line,) = task["lines"]
        done = run_task(line)
        assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
        chunk = line[line.index("--") + 1]
        expected = ext("addon.farm").parse_frames(chunk)
        saved = [ln for ln in done.stdout.splitlines() if ln.startswith("Saved: '")]
        assert [os.path.basename(s[len("Saved: '"):-1]) for s in saved] == [f"stencil_{f:06d}.exr" for f in expected]
    task_seconds = time.perf_counter() - started
    assert sorted(os.listdir(masks)) == [f"stencil_{f:06d}.exr" for f in range(1, 7)]  # and nothing else
    umask = ext("addon.exr").current_umask()
    bake = ext("addon.bake")
    started = time.perf_counter()
    for frame in range(1, 7):
        scene.frame_set(frame)
        local = bake.bake_frame(scene)
        worker = channels(os.path.join(masks, f"stencil_{frame:06d}.exr"))
        assert np.array_equal(worker["ViewLayer.Stencil.X"], local.mirror_mask), frame
        assert np.array_equal(worker["ViewLayer.Shadow.X"], local.shadow_mask), frame
        # (Here a moved mesh may be drawn from its first reading moved by its motion, in a
        # fresh worker it is read anew: the same surface to float precision.)
        assert np.abs(worker["ViewLayer.Depth.Z"] - local.depth).max() < 1e-4, frame
        assert np.mean(np.abs(worker["ViewLayer.Combined.G"] - local.color[..., 1]) < 1e-5) > 0.999, frame
        assert os.stat(os.path.join(masks, f"stencil_{frame:06d}.exr")).st_mode & 0o777 == 0o666 & ~umask
    local_seconds = time.perf_counter() - started
    # The cube moves: its reflection differs between the first and the last frame.
    first, last = (channels(os.path.join(masks, f"stencil_{f:06d}.exr"))["ViewLayer.Combined.G"] for f in (1, 6))
    assert np.abs(first - last).max() > 0.5
    print(f"farm tasks: {task_seconds:.2f} s for 6 frames in 2 tasks; local bake {local_seconds:.2f} s; "
          f"overhead per task {(task_seconds - local_seconds) / 2:.2f} s")


@needs_node
def test_workers_sharing_a_folder_never_bake_a_frame_twice(fresh, gpu_ready, tmp_path):
    bpy = fresh
    scene, blend = shot(bpy, tmp_path)
    scene.render.use_overwrite, scene.render.use_placeholder = False, True
    bpy.ops.wm.save_mainfile()
    job = compile_job(tmp_path, blend, frames="1-3", chunk=3)
    (line,) = job["tasks"][0]["lines"]
    masks = os.path.dirname(job["settings"]["mask_output_path"])
    os.makedirs(masks)
    taken = os.path.join(masks, "stencil_000002.exr")
    open(taken, "wb").close()  # another worker's placeholder
    done = run_task(line)
    assert done.returncode == 0, done.stderr[-2000:]
    assert f"Skipped: '{taken}' exists" in done.stdout
    assert os.path.getsize(taken) == 0 and os.path.getsize(os.path.join(masks, "stencil_000003.exr")) > 0


@needs_node
@pytest.mark.parametrize("case", ["no rig", "no camera", "unwritable"])
def test_a_bad_job_fails_its_task_with_the_reason_and_writes_nothing(fresh, gpu_ready, tmp_path, case):
    bpy = fresh
    scene, blend = shot(bpy, tmp_path, rigged=case != "no rig")
    output = None
    if case == "no camera":
        scene.camera = None
        bpy.ops.wm.save_mainfile()
    if case == "unwritable":
        (tmp_path / "blocker").write_text("a file where the folder should be")
        output = str(tmp_path / "blocker" / "masks" / "stencil_######.exr")
    job = compile_job(tmp_path, blend, frames="1-2", chunk=2, output=output)
    done = run_task(job["tasks"][0]["lines"][0])
    assert done.returncode == 1
    reason = {"no rig": "Nothing to bake in scene 'Scene'", "no camera": "has no camera",
              "unwritable": "Cannot write"}[case]
    assert "Stencil Passes farm bake failed: " in done.stderr and reason in done.stderr, done.stderr[-2000:]
    written = [f for _, _, files in os.walk(tmp_path / "farm") for f in files] if (tmp_path / "farm").exists() else []
    assert written == []


def test_a_worker_without_a_gpu_bakes_on_the_reference_device(fresh, gpu_ready, tmp_path):
    """EGL cannot start (LIBGL_DRIVERS_PATH empty, as on a farm node without a GPU): the
    task neither touches ``gpu`` nor aborts; it says so once and bakes the same masks."""
    bpy = fresh
    scene, blend = shot(bpy, tmp_path)
    out = str(tmp_path / "nogpu" / "m_####.exr")
    code = "import bl_ext.user_default.stencil_passes.addon.farm as farm; farm.main()"
    line = [sys.executable, LAUNCHER, "-b", "-y", blend, "--scene", "Scene", "--addons",
            "bl_ext.user_default.stencil_passes", "--python-exit-code", "1", "--python-expr", code, "--", "2,5", out]
    empty = tmp_path / "no_drivers"
    empty.mkdir()
    done = run_task(line, LIBGL_DRIVERS_PATH=str(empty))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    assert done.stdout.count("no GPU here") == 1
    bake = ext("addon.bake")
    for frame in (2, 5):
        scene.frame_set(frame)
        local = bake.bake_frame(scene, executor="REFERENCE")
        worker = channels(str(tmp_path / "nogpu" / f"m_{frame:04d}.exr"))
        assert np.array_equal(worker["ViewLayer.Stencil.X"], local.mirror_mask)
        assert (local.mirror_mask > 0).sum() > 1000


def test_a_machine_without_a_gpu_renders_and_bakes_without_touching_it(fresh, gpu_ready, tmp_path):
    """Bake Stencil Mask (GPU or reference) and F12 through the engine, in a process whose
    EGL cannot start: no abort, the masks written."""
    bpy = fresh
    _scene, blend = shot(bpy, tmp_path)
    code = ("import bpy\n"
            f"bpy.ops.stencil_passes.bake_mask(filepath={str(tmp_path / 'gpu_####.exr')!r})\n"
            f"bpy.ops.stencil_passes.bake_mask(filepath={str(tmp_path / 'ref_####.exr')!r}, use_reference=True)\n"
            "s = bpy.context.scene\n"
            "s.render.engine = 'STENCIL_PASSES'\n"
            f"s.render.filepath = {str(tmp_path / 'f12_')!r}\n"
            "bpy.ops.render.render(write_still=True)\n"
            "try:\n"
            "    bpy.ops.stencil_passes.self_test()\n"
            "except RuntimeError as exc:\n"
            "    print('SELF-TEST:', exc)\n")
    empty = tmp_path / "no_drivers"
    empty.mkdir()
    done = run_task([sys.executable, LAUNCHER, "-b", blend, "--addons", "bl_ext.user_default.stencil_passes",
                     "--python-exit-code", "1", "--python-expr", code], LIBGL_DRIVERS_PATH=str(empty))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    for name in ("gpu_0001.exr", "ref_0001.exr"):
        assert (channels(str(tmp_path / name))["ViewLayer.Stencil.X"] > 0).sum() > 1000, name
    assert list(tmp_path.glob("f12_*.png"))
    assert "SELF-TEST: Error: No GPU here (EGL/OpenGL could not start): the self-test needs one" in done.stdout


def test_blenders_frame_options_render_through_the_engine(fresh, gpu_ready, tmp_path):
    """``blender -b shot.blend -s 2 -e 6 -j 2 -a`` and ``-f 3`` with the scene set to Stencil
    Passes: Blender's animation loop writes exactly those frames, with its own lines."""
    bpy = fresh
    scene, blend = shot(bpy, tmp_path)
    scene.render.engine = "STENCIL_PASSES"
    scene.render.filepath = str(tmp_path / "render" / "f_###")
    scene.render.image_settings.file_format = "PNG"
    bpy.ops.wm.save_mainfile()
    done = run_task([sys.executable, LAUNCHER, "-b", blend, "--addons", "bl_ext.user_default.stencil_passes",
                     "-s", "2", "-e", "6", "-j", "2", "-a"])
    assert done.returncode == 0, done.stderr[-2000:]
    assert sorted(os.listdir(tmp_path / "render")) == ["f_002.png", "f_004.png", "f_006.png"]
    assert done.stdout.count("Saved: '") == 3
    done = run_task([sys.executable, LAUNCHER, "-b", blend, "--addons", "bl_ext.user_default.stencil_passes",
                     "-f", "3"])
    assert done.returncode == 0 and (tmp_path / "render" / "f_003.png").exists()


@needs_node
def test_the_engine_render_job_writes_blenders_multilayer_exr_with_the_masks(fresh, gpu_ready, tmp_path):
    """The second job type renders through the engine (the blend file is set to Workbench)
    with Blender's own --render-output/--render-frame: multilayer EXRs whose Stencil is
    the bake's mirror mask, exactly the chunk's frames."""
    bpy = fresh
    scene, blend = shot(bpy, tmp_path)
    scene.render.engine = "BLENDER_WORKBENCH"
    bpy.ops.wm.save_mainfile()
    job = compile_job(tmp_path, blend, frames="2-4", chunk=2,
                      job_type=os.path.join(ROOT, "farm", "flamenco", "stencil_passes_render.js"))
    assert [t["name"] for t in job["tasks"]] == ["render-2,3", "render-4"]
    for task in job["tasks"]:
        done = run_task(task["lines"][0])
        assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    folder = os.path.dirname(job["settings"]["render_output_path"])
    assert sorted(os.listdir(folder)) == [f"f_{f:06d}.exr" for f in (2, 3, 4)]
    bake = ext("addon.bake")
    for frame in (2, 3, 4):
        scene.frame_set(frame)
        local = bake.bake_frame(scene)
        worker = channels(os.path.join(folder, f"f_{frame:06d}.exr"))
        assert np.array_equal(worker["ViewLayer.Stencil.X"], local.mirror_mask.astype(np.float32)), frame
