// The Khronos glTF Validator (npm gltf-validator, pinned in web/package.json) on .glb / .gltf files.
//   node tests/gltf_validate.mjs FILE... > report.json
// Prints one JSON object: per file the validator's issue counts and messages (code, severity, pointer).
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { join } from "node:path";
import { fileURLToPath } from "node:url";

const require = createRequire(join(fileURLToPath(import.meta.url), "..", "..", "web", "package.json"));
const validator = require("gltf-validator");

const out = {};
for (const file of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), { maxIssues: 1000 });
  out[file] = { issues: report.issues, info: report.info };
}
console.log(JSON.stringify(out));
