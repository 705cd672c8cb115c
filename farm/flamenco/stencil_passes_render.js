// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3.x job type "stencil-passes-render": frames rendered through the Stencil
// Passes render engine as multilayer OpenEXR with its passes (Combined, Depth when the
// view layer's Z pass is on, Stencil = the mirror mask, Shadow = the light bits), whatever
// engine the blend file is set to. Copy it into the Manager's `scripts/` folder; workers
// need the extension in their `user_default` repository.

const JOB_TYPE = {
  label: "Stencil Passes Render",
  description: "Render frames with the Stencil Passes engine as multilayer EXR with its Stencil and Shadow passes",
  settings: [
    { key: "frames", type: "string", required: true,
      eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
      evalInfo: { showLinkButton: true, description: "Scene frame range" },
      description: "Frames to render. Examples: '47', '1-30', '3, 5-10, 47-327'" },
    { key: "chunk_size", type: "int32", default: 4, propargs: { min: 1, max: 1000 }, visible: "submission",
      description: "Frames rendered by one task" },
    { key: "render_output_root", type: "string", subtype: "dir_path", required: true, visible: "submission",
      description: "Base folder of the renders; job-specific parts are appended to it" },
    { key: "add_path_components", type: "int32", required: true, default: 0, propargs: { min: 0, max: 32 },
      visible: "submission",
      description: "Number of path components of the current blend file to use in the render path" },
    { key: "render_output_path", type: "string", subtype: "file_path", editable: false,
      eval: "str(Path(abspath(settings.render_output_root), last_n_dir_parts(settings.add_path_components), " +
            "jobname, '{timestamp}', '######'))",
      description: "Final path of the renders; the frame number is its last number" },
    { key: "blendfile", type: "string", required: true, visible: "web",
      description: "Path of the Blend file to render" },
    { key: "scene", type: "string", required: true, eval: "C.scene.name", visible: "web",
      description: "Name of the scene to render" },
  ],
};

const EXTENSION = "bl_ext.user_default.stencil_passes";
// Fixed code, run before the render: the scene renders through the engine as multilayer EXR.
const USE_ENGINE = "import bpy; s = bpy.context.scene; s.render.engine = 'STENCIL_PASSES'; " +
  "i = s.render.image_settings; hasattr(i, 'media_type') and setattr(i, 'media_type', 'MULTI_LAYER_IMAGE'); " +
  "i.file_format = 'OPEN_EXR_MULTILAYER'";

function compileJob(job) {
  print("Stencil Passes render job submitted");
  const settings = job.settings;
  const renderOutput = renderOutputPath(job);
  settings.render_output_path = renderOutput;
  for (const chunk of frameChunker(settings.frames, settings.chunk_size)) {
    const task = author.Task(`render-${chunk}`, "blender");
    task.addCommand(author.Command("blender-render", {
      exe: "{blender}",
      exeArgs: "{blenderArgs}",
      argsBefore: [],
      blendfile: settings.blendfile,
      args: [
        "--scene", settings.scene,
        "--addons", EXTENSION,
        "--python-exit-code", "1",
        "--python-expr", USE_ENGINE,
        "--render-output", renderOutput,
        "--render-frame", chunk.replaceAll("-", ".."),  // Blender's frame range notation
      ],
    }, frameCount(chunk)));
    job.addTask(task);
  }
}

function renderOutputPath(job) {
  const renderPath = job.settings.render_output_path;
  if (!renderPath) {
    throw "no render_output_path setting!";
  }
  return renderPath.replace(/{([^}]+)}/g, (match, group0) =>
    group0 === "timestamp" ? formatTimestampLocal(job.created) : match);
}

function frameCount(chunk) {
  let count = 0;
  for (const item of chunk.split(",")) {
    const part = item.trim();
    const dash = part.indexOf("-", 1);
    count += dash > 0 ? parseInt(part.slice(dash + 1), 10) - parseInt(part.slice(0, dash), 10) + 1 : 1;
  }
  return count;
}
