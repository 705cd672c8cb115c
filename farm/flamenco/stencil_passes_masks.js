// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3.x job type "stencil-passes-masks": the stencil masks of a shot (mirror mask,
// shadow bits, depth, colour) as one multilayer OpenEXR per frame, beside a render made
// with any engine. Copy this file into the `scripts/` folder next to the Flamenco Manager
// executable; the workers need Blender with the Stencil Passes extension installed in
// their `user_default` extension repository. Each task runs the worker's Blender on the
// blend file and calls the extension's farm bake (addon/farm.py) with its chunk of
// frames and the output path after `--`; a worker without a GPU bakes on the reference
// device.

const JOB_TYPE = {
  label: "Stencil Passes Masks",
  description: "Bake the stencil masks (mirror mask, shadow bits, depth) of every frame as OpenEXR",
  settings: [
    // Settings for artists to determine:
    { key: "frames", type: "string", required: true,
      eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
      evalInfo: { showLinkButton: true, description: "Scene frame range" },
      description: "Frames to bake. Examples: '47', '1-30', '3, 5-10, 47-327'" },
    { key: "chunk_size", type: "int32", default: 4, propargs: { min: 1, max: 1000 }, visible: "submission",
      description: "Frames baked by one task: larger chunks pay Blender's start-up fewer times" },
    { key: "mask_output_root", type: "string", subtype: "dir_path", required: true, visible: "submission",
      description: "Base folder of the masks; job-specific parts are appended to it" },
    { key: "add_path_components", type: "int32", required: true, default: 0, propargs: { min: 0, max: 32 },
      visible: "submission",
      description: "Number of path components of the current blend file to use in the mask path" },
    { key: "mask_output_path", type: "string", subtype: "file_path", editable: false,
      eval: "str(Path(abspath(settings.mask_output_root), last_n_dir_parts(settings.add_path_components), " +
            "jobname, '{timestamp}', 'masks', 'stencil_######.exr'))",
      description: "Final path of the masks; the frame number is its last number" },

    // Automatically evaluated settings:
    { key: "blendfile", type: "string", required: true, visible: "web",
      description: "Path of the Blend file to bake" },
    { key: "scene", type: "string", required: true, eval: "C.scene.name", visible: "web",
      description: "Name of the scene to bake" },
  ],
};

// The extension's module name in the workers' user_default repository.
const EXTENSION = "bl_ext.user_default.stencil_passes";
// Fixed code: frames and paths come after `--` (read from sys.argv), never spliced in.
const FARM_BAKE = `import ${EXTENSION}.addon.farm as farm; farm.main()`;

function compileJob(job) {
  print("Stencil Passes masks job submitted");
  const settings = job.settings;
  const maskOutput = maskOutputPath(job);
  // When the job is investigated later, it shows the path actually used:
  settings.mask_output_path = maskOutput;
  for (const task of authorBakeTasks(settings, maskOutput)) {
    job.addTask(task);
  }
}

// Field replacement in the mask output path.
function maskOutputPath(job) {
  const maskPath = job.settings.mask_output_path;
  if (!maskPath) {
    throw "no mask_output_path setting!";
  }
  return maskPath.replace(/{([^}]+)}/g, (match, group0) => {
    switch (group0) {
      case "timestamp":
        return formatTimestampLocal(job.created);
      default:
        return match;
    }
  });
}

function chunkFrameCount(chunk) {
  let count = 0;
  for (const item of chunk.split(",")) {
    const part = item.trim();
    const dash = part.indexOf("-", 1);
    count += dash > 0 ? parseInt(part.slice(dash + 1), 10) - parseInt(part.slice(0, dash), 10) + 1 : 1;
  }
  return count;
}

function authorBakeTasks(settings, maskOutput) {
  const tasks = [];
  const chunks = frameChunker(settings.frames, settings.chunk_size);
  for (const chunk of chunks) {
    const task = author.Task(`masks-${chunk}`, "blender");
    const command = author.Command("blender-render", {
      exe: "{blender}",
      exeArgs: "{blenderArgs}",
      argsBefore: [],
      blendfile: settings.blendfile,
      args: [
        "--scene", settings.scene,
        "--addons", EXTENSION,
        "--python-exit-code", "1",
        "--python-expr", FARM_BAKE,
        "--", chunk, maskOutput,
      ],
    }, chunkFrameCount(chunk));
    task.addCommand(command);
    tasks.push(task);
  }
  return tasks;
}
