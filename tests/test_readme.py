"""Every Python block of the README runs, as written, on a scene with a mirror rig saved
in a temporary folder (so ``//`` paths land there)."""

from __future__ import annotations

import os
import re

import pytest
from conftest import ROOT
from test_bake import add_mirror, build_wall_room


def python_blocks() -> list[str]:
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        text = f.read()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_the_readme_has_python_blocks():
    assert len(python_blocks()) >= 5


@pytest.mark.parametrize("index", range(len(python_blocks())))
def test_readme_block_runs(fresh, gpu_ready, tmp_path, index):
    bpy = fresh
    build_wall_room(bpy)
    add_mirror(bpy, "Mirror", "Suzanne", "Cube")
    bpy.context.scene.render.filepath = "//out_"  # a block that renders without its own path
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "shot.blend"))
    code = python_blocks()[index]
    exec(compile(code, f"README.md block {index + 1}", "exec"), {"__name__": "readme"})
    if "render.render(write_still=True)" in code:
        assert list((tmp_path / "renders").iterdir())  # the F12 block wrote its file
    if "write_exr" in code:
        assert list((tmp_path / "masks").glob("frame_0001.exr"))
