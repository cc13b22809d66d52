// Copy the front-end files artcg serve needs from node_modules into the Python package
// (artcg/hosts/web/static/vendor), so serving needs no Node. Run after `npm ci`:
//   npm ci --prefix web && npm run --prefix web vendor
import { copyFileSync, mkdirSync, readFileSync, writeFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

const here = dirname(fileURLToPath(import.meta.url));
const out = join(here, "..", "artcg", "hosts", "web", "static", "vendor");
const files = {
  "onnxruntime-web/dist/ort.wasm.min.mjs": "ort.wasm.min.mjs",
  "onnxruntime-web/dist/ort-wasm-simd-threaded.mjs": "ort-wasm-simd-threaded.mjs",
  "onnxruntime-web/dist/ort-wasm-simd-threaded.wasm": "ort-wasm-simd-threaded.wasm",
  "three/build/three.module.js": "three.module.js",
  "three/build/three.core.js": "three.core.js",
  "three/examples/jsm/controls/OrbitControls.js": "OrbitControls.js",
  "three/examples/jsm/exporters/GLTFExporter.js": "GLTFExporter.js",
};
mkdirSync(out, { recursive: true });
for (const [src, dst] of Object.entries(files)) copyFileSync(join(here, "node_modules", src), join(out, dst));
const lock = JSON.parse(readFileSync(join(here, "package-lock.json"), "utf8"));
const versions = Object.fromEntries(["onnxruntime-web", "three"].map((p) => [p, lock.packages[`node_modules/${p}`].version]));
writeFileSync(join(out, "VERSIONS.json"), JSON.stringify({ versions, files: Object.values(files) }, null, 2) + "\n");
console.log(`vendored ${Object.keys(files).length} files into ${out}:`, versions);
