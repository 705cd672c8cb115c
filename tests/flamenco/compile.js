// node tests/flamenco/compile.js <job type file> '<settings JSON>' '<variables JSON>':
// prints the worker command line of every task the job type compiles, as JSON.
"use strict";

const { commandLine, loadJobType } = require("./stub.cjs");

const [file, settings, variables] = process.argv.slice(2);
const job = loadJobType(file).compile(JSON.parse(settings));
const lines = job.tasks.map((task) => ({
  name: task.name, type: task.type,
  lines: task.commands.map((command) => commandLine(command, JSON.parse(variables))),
}));
process.stdout.write(JSON.stringify({ settings: job.settings, tasks: lines }));
