// A stub of the Flamenco 3.x Manager's job-compiler API, as documented (and summarised in
// BLENDER-NOTES › Flamenco): the globals `author` (Task, Command), `frameChunker`, `path`,
// `formatTimestampLocal`, `print`; a job type file is evaluated with them and
// `compileJob(job)` adds tasks to `job`. Only what a job type can observe is modelled.
"use strict";

const fs = require("node:fs");
const nodePath = require("node:path");
const vm = require("node:vm");

// "1-10", "3, 5-10, 47" -> [frames], as the Manager parses a `frames` setting.
function frameRangeExplode(text) {
  const frames = [];
  for (const raw of String(text).split(",")) {
    const item = raw.trim();
    if (!item) continue;
    const dash = item.indexOf("-", 1);
    if (dash > 0) {
      const first = parseInt(item.slice(0, dash), 10);
      const last = parseInt(item.slice(dash + 1), 10);
      if (Number.isNaN(first) || Number.isNaN(last) || last < first) throw `invalid frame range "${item}"`;
      for (let f = first; f <= last; f++) frames.push(f);
    } else {
      const f = parseInt(item, 10);
      if (Number.isNaN(f)) throw `invalid frame "${item}"`;
      frames.push(f);
    }
  }
  return frames;
}

// One chunk as the Manager writes it: a run of 3 or more consecutive frames as "a-b",
// shorter runs frame by frame, joined with commas ("1-4", "5,6", "7").
function frameRangeImplode(frames) {
  const parts = [];
  let start = 0;
  while (start < frames.length) {
    let end = start;
    while (end + 1 < frames.length && frames[end + 1] === frames[end] + 1) end++;
    if (end - start >= 2) parts.push(`${frames[start]}-${frames[end]}`);
    else for (let i = start; i <= end; i++) parts.push(String(frames[i]));
    start = end + 1;
  }
  return parts.join(",");
}

function frameChunker(frames, chunkSize) {
  if (!Number.isInteger(chunkSize) || chunkSize < 1) throw `chunk size must be a positive integer, got ${chunkSize}`;
  const all = frameRangeExplode(frames);
  const chunks = [];
  for (let i = 0; i < all.length; i += chunkSize) chunks.push(frameRangeImplode(all.slice(i, i + chunkSize)));
  return chunks;
}

class Task {
  constructor(name, type) {
    if (typeof name !== "string" || !name) throw "author.Task: a name is required";
    if (typeof type !== "string" || !type) throw "author.Task: a task type is required";
    this.name = name;
    this.type = type;
    this.commands = [];
    this.dependencies = [];
  }
  addCommand(command) { this.commands.push(command); }
  addDependency(task) { this.dependencies.push(task.name); }
}

const author = {
  Task: (name, type) => new Task(name, type),
  Command: (type, parameters, totalFrames) => ({ type, parameters, totalFrames }),
};

function formatTimestampLocal(date) {
  const pad = (n) => String(n).padStart(2, "0");
  return `${date.getFullYear()}-${pad(date.getMonth() + 1)}-${pad(date.getDate())}_${pad(date.getHours())}` +
    `${pad(date.getMinutes())}${pad(date.getSeconds())}`;
}

// Evaluate a job type file; returns {JOB_TYPE, compile(settings) -> job}.
function loadJobType(file) {
  const printed = [];
  const context = vm.createContext({
    author, frameChunker, formatTimestampLocal, path: nodePath.posix,
    print: (...args) => printed.push(args.map(String).join(" ")),
  });
  vm.runInContext(fs.readFileSync(file, "utf8") + "\n;this.JOB_TYPE = JOB_TYPE; this.compileJob = compileJob;",
    context, { filename: file });
  return {
    JOB_TYPE: context.JOB_TYPE,
    printed,
    compile(settings, created = new Date(2026, 11, 18, 9, 30, 0)) {
      const job = { settings: { ...settings }, created, tasks: [], addTask(task) { this.tasks.push(task); } };
      context.compileJob(job);
      // Plain data (arrays made inside the job type's context have that context's prototypes).
      return JSON.parse(JSON.stringify({ settings: job.settings, tasks: job.tasks }));
    },
  };
}

// The worker's command line of a blender-render command (Flamenco runs
// `{exe} {exeArgs} {argsBefore} {blendfile} {args}`), with its variables filled in.
function commandLine(command, variables) {
  const fill = (s) => s.replace(/{([^}]+)}/g, (m, key) => (key in variables ? variables[key] : m));
  const p = command.parameters;
  const split = (s) => fill(s).split(" ").filter((x) => x.length > 0);
  return [...split(p.exe), ...split(p.exeArgs || ""), ...(p.argsBefore || []), p.blendfile, ...p.args];
}

module.exports = { author, commandLine, formatTimestampLocal, frameChunker, frameRangeExplode, loadJobType };
