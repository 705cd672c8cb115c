// node --test tests/flamenco: the job type compiled against the stub of Flamenco's API.
"use strict";

const assert = require("node:assert/strict");
const path = require("node:path");
const test = require("node:test");
const { commandLine, loadJobType } = require("./stub.cjs");

const FILE = path.join(__dirname, "..", "..", "farm", "flamenco", "stencil_passes_masks.js");
const SETTINGS = {
  frames: "1-7", chunk_size: 4, mask_output_root: "/farm/out", add_path_components: 0,
  mask_output_path: "/farm/out/shot/{timestamp}/masks/stencil_######.exr",
  blendfile: "/farm/shots/shot.blend", scene: "Scene",
};

test("every required setting has a default, an eval or a dir_path subtype", () => {
  const { JOB_TYPE } = loadJobType(FILE);
  assert.ok(JOB_TYPE.label && JOB_TYPE.description);
  const keys = JOB_TYPE.settings.map((s) => s.key);
  for (const key of ["frames", "chunk_size", "blendfile", "scene", "mask_output_root", "mask_output_path"]) {
    assert.ok(keys.includes(key), key);
  }
  for (const s of JOB_TYPE.settings) {
    if (!s.required) continue;
    const filled = s.default !== undefined || s.eval !== undefined || s.subtype === "dir_path" || s.key === "blendfile";
    assert.ok(filled, `required setting ${s.key} has no default, eval or dir_path`);
  }
  const root = JOB_TYPE.settings.find((s) => s.key === "mask_output_root");
  assert.equal(root.subtype, "dir_path");
  const output = JOB_TYPE.settings.find((s) => s.key === "mask_output_path");
  assert.match(output.eval, /stencil_######\.exr/);  // the frame number is the path's last number
  assert.equal(JOB_TYPE.settings.find((s) => s.key === "chunk_size").type, "int32");
});

test("one blender task per chunk, each a blender-render command with the fixed farm call", () => {
  const jobType = loadJobType(FILE);
  const job = jobType.compile(SETTINGS);
  assert.deepEqual(job.tasks.map((t) => t.name), ["masks-1-4", "masks-5-7"]);
  const expectedPath = "/farm/out/shot/2026-12-18_093000/masks/stencil_######.exr";
  assert.equal(job.settings.mask_output_path, expectedPath);
  for (const [task, chunk, frames] of [[job.tasks[0], "1-4", 4], [job.tasks[1], "5-7", 3]]) {
    assert.equal(task.type, "blender");
    assert.equal(task.commands.length, 1);
    const command = task.commands[0];
    assert.equal(command.type, "blender-render");
    assert.equal(command.totalFrames, frames);
    const p = command.parameters;
    assert.equal(p.exe, "{blender}");
    assert.equal(p.exeArgs, "{blenderArgs}");
    assert.equal(p.blendfile, "/farm/shots/shot.blend");
    const dash = p.args.indexOf("--");
    assert.deepEqual(p.args.slice(dash + 1), [chunk, expectedPath]);  // data only after --
    const before = p.args.slice(0, dash);
    assert.deepEqual(before.slice(0, 6), ["--scene", "Scene", "--addons", "bl_ext.user_default.stencil_passes",
      "--python-exit-code", "1"]);
    assert.equal(before[6], "--python-expr");
    assert.equal(before[7], "import bl_ext.user_default.stencil_passes.addon.farm as farm; farm.main()");
    assert.ok(!before[7].includes(chunk) && !before[7].includes("######"));  // never spliced into the code
  }
  const line = commandLine(job.tasks[0].commands[0], { blender: "/opt/blender/blender", blenderArgs: "-b -y" });
  assert.deepEqual(line.slice(0, 4), ["/opt/blender/blender", "-b", "-y", "/farm/shots/shot.blend"]);
});

test("chunks in every form Flamenco writes: '1-4', '5,6' and '7'", () => {
  const jobType = loadJobType(FILE);
  const six = jobType.compile({ ...SETTINGS, frames: "1-6", chunk_size: 4 });
  assert.deepEqual(six.tasks.map((t) => t.commands[0].parameters.args.at(-2)), ["1-4", "5,6"]);
  assert.deepEqual(six.tasks.map((t) => t.commands[0].totalFrames), [4, 2]);
  const seven = jobType.compile({ ...SETTINGS, frames: "1-4, 7", chunk_size: 4 });
  assert.deepEqual(seven.tasks.map((t) => t.commands[0].parameters.args.at(-2)), ["1-4", "7"]);
});

test("a job without an output path is refused at compile time", () => {
  const jobType = loadJobType(FILE);
  assert.throws(() => jobType.compile({ ...SETTINGS, mask_output_path: "" }), /mask_output_path/);
});

test("the engine-render job type: Blender's own render options after the fixed engine switch", () => {
  const file = path.join(__dirname, "..", "..", "farm", "flamenco", "stencil_passes_render.js");
  const jobType = loadJobType(file);
  const job = jobType.compile({ ...SETTINGS, frames: "1-6", render_output_root: "/farm/out",
    render_output_path: "/farm/out/shot/{timestamp}/######" });
  assert.deepEqual(job.tasks.map((t) => t.name), ["render-1-4", "render-5,6"]);
  const args = job.tasks[1].commands[0].parameters.args;
  assert.deepEqual(args.slice(0, 6), ["--scene", "Scene", "--addons", "bl_ext.user_default.stencil_passes",
    "--python-exit-code", "1"]);
  assert.equal(args[6], "--python-expr");
  assert.match(args[7], /s\.render\.engine = 'STENCIL_PASSES'/);
  assert.deepEqual(args.slice(8), ["--render-output", "/farm/out/shot/2026-12-18_093000/######",
    "--render-frame", "5,6"]);
  assert.equal(job.tasks[0].commands[0].parameters.args.at(-1), "1..4");
  for (const s of jobType.JOB_TYPE.settings) {
    if (s.required) assert.ok(s.default !== undefined || s.eval !== undefined || s.subtype === "dir_path" ||
      s.key === "blendfile", s.key);
  }
});
