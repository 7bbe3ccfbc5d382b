// Run the Khronos glTF Validator (npm package gltf-validator, installed by `npm ci --prefix tools/gltf`) on
// .glb/.gltf files: prints one JSON report per file ({path, errors, warnings, infos, hints, messages}) on a line,
// exits 1 if any file has an error or a warning, 2 on a usage problem. Usage: node tools/gltf_validate.mjs FILE...
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";

const require = createRequire(new URL("./gltf/package.json", import.meta.url));
const validator = require("gltf-validator");
const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node tools/gltf_validate.mjs FILE.glb|FILE.gltf ...");
  process.exit(2);
}
let failed = false;
for (const file of files) {
  const report = await validator.validateBytes(new Uint8Array(await readFile(file)), {
    uri: file,
    maxIssues: 100,
    externalResourceFunction: (uri) => readFile(path.resolve(path.dirname(file), decodeURIComponent(uri))),
  });
  const issues = report.issues;
  const messages = issues.messages.map((m) => `${["error", "warning", "info", "hint"][m.severity]} ${m.code}: ${m.message} (${m.pointer ?? m.offset ?? ""})`);
  console.log(JSON.stringify({ path: file, errors: issues.numErrors, warnings: issues.numWarnings, infos: issues.numInfos, hints: issues.numHints, messages }));
  failed ||= issues.numErrors > 0 || issues.numWarnings > 0;
}
process.exit(failed ? 1 : 0);
