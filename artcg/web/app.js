// artcg explorer: decode latent points in the browser (onnxruntime-web, WASM) and draw hair with three.js.
// Mirrors artcg.runtime (pixel <-> latent), artcg.scalp.push_outside (sphere) and artcg.cards.hair_cards.
import * as ort from "/vendor/ort.wasm.min.mjs";
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFExporter } from "three/addons/exporters/GLTFExporter.js";

ort.env.wasm.wasmPaths = "/vendor/";
ort.env.wasm.numThreads = 1; // no cross-origin isolation needed
const $ = (id) => document.getElementById(id);
const state = { ready: false, latent: null, strands: null, repaired: null, likelihood: null, variance: null,
                path: [], started: null, t0: 0, records: [], posts: [], stats: { decode_ms: [], draw_ms: [], total_ms: [] } };
window.artcg = state;

const meta = await (await fetch("/model/meta.json")).json();
const head = await (await fetch("/model/head.json")).json();
const session = await ort.InferenceSession.create("/model/decoder.onnx", { executionProviders: ["wasm"] });
const S = meta.roots_count, P = meta.points_per_strand, q = meta.latent_dim, R = meta.scalp_radius;
const C = meta.scalp_center, M = meta.manifold, cfg = meta.config || {};
const cardsCfg = Object.assign({ width: 0.15, tip: 0.25, profile: "linear" }, cfg.cards || {});
const gen = Object.assign({ margin: 0.02, smooth: 3, min_likelihood: 0 }, cfg.generate || {});
const minLength = ((cfg.repair || {}).min_length ?? 0.08) * R;
$("threshold").value = gen.min_likelihood;

// ---- latent <-> image (same mapping as artcg.runtime.Runtime.pixel_to_latent)
function pixelToLatent(u, v) {
  const z = M.fixed.slice();
  z[M.dims[0]] = M.bounds[0] + u * M.step;
  z[M.dims[1]] = M.bounds[3] - v * M.step;
  return z;
}

async function decode(latent) {
  const type = meta.dtype === "float64" ? "float64" : "float32";
  const data = type === "float64" ? Float64Array.from(latent) : Float32Array.from(latent);
  const out = await session.run({ latent: new ort.Tensor(type, data, [1, q]) });
  return { strands: out.strands.data, variance: out.variance.data[0], likelihood: out.likelihood.data[0] };
}

// ---- scalp repair on the sphere (artcg.scalp.push_outside)
function pushOutside(src) {
  const x = Float64Array.from(src), m = gen.margin * R;
  const inside = (i) => Math.hypot(x[i] - C[0], x[i + 1] - C[1], x[i + 2] - C[2]) < R * (1 - 1e-9);
  const lift = (i) => {
    const d = [x[i] - C[0], x[i + 1] - C[1], x[i + 2] - C[2]], n = Math.max(Math.hypot(...d), 1e-12);
    for (let c = 0; c < 3; c++) x[i + c] = C[c] + (R + m) * d[c] / n;
  };
  for (let s = 0; s < S; s++) {
    const b = s * P * 3;
    let touched = false;
    for (let k = 0; k < P; k++) if (inside(b + 3 * k)) touched = true;
    if (!touched) continue;
    for (let it = 0; it <= gen.smooth; it++) {
      for (let k = 0; k < P; k++) if (inside(b + 3 * k)) lift(b + 3 * k);
      if (it === gen.smooth) break;
      const y = x.slice(b, b + P * 3);
      for (let k = 1; k < P - 1; k++) for (let c = 0; c < 3; c++) {
        const mid = 0.5 * (y[3 * (k - 1) + c] + y[3 * (k + 1) + c]);
        x[b + 3 * k + c] = y[3 * k + c] + 0.5 * (mid - y[3 * k + c]);
      }
    }
  }
  return x;
}

// ---- hair cards (artcg.cards.hair_cards): ribbons tangent to the scalp, no twist, tapered, UVs
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const unit = (a) => { const n = Math.max(Math.hypot(...a), 1e-12); return [a[0] / n, a[1] / n, a[2] / n]; };
const taper = (v) => cardsCfg.profile === "constant" ? 1 : cardsCfg.profile === "quadratic"
  ? 1 - (1 - cardsCfg.tip) * v * v : 1 - (1 - cardsCfg.tip) * v;

function hairCards(x) {
  const pos = [], uv = [], quads = [];
  for (let s = 0; s < S; s++) {
    const p = [];
    for (let k = 0; k < P; k++) p.push([x[(s * P + k) * 3], x[(s * P + k) * 3 + 1], x[(s * P + k) * 3 + 2]]);
    const seg = []; let total = 0;
    for (let k = 0; k < P - 1; k++) { seg.push(Math.hypot(...sub(p[k + 1], p[k]))); total += seg[k]; }
    if (total < minLength) continue; // "no hair here"
    const t = p.map((_, k) => unit(k === 0 ? sub(p[1], p[0]) : k === P - 1 ? sub(p[P - 1], p[P - 2])
      : sub(p[k + 1], p[k - 1]).map((c) => c / 2)));
    const radial = p.map((pk) => unit(sub(pk, C)));
    let side = p.map((_, k) => {
      let sd = cross(t[k], radial[k]);
      if (Math.hypot(...sd) < 1e-9) { sd = cross(t[k], [0, 1, 0]); if (Math.hypot(...sd) < 1e-9) sd = [1, 0, 0]; }
      return unit(sd);
    });
    const flips = [1];
    for (let k = 1; k < P; k++) flips.push(flips[k - 1] * (Math.sign(dot(side[k], side[k - 1])) || 1));
    side = side.map((sd, k) => sd.map((c) => c * flips[k]));
    let out = 0;
    const normal = side.map((sd, k) => unit(cross(sd, t[k])));
    normal.forEach((n, k) => { out += dot(n, radial[k]); });
    const o = Math.sign(out) || 1;
    const base = pos.length / 3;
    let acc = 0;
    for (let k = 0; k < P; k++) {
      const v = k === 0 ? 0 : (acc += seg[k - 1]) / total;
      const half = 0.5 * cardsCfg.width * R * taper(v);
      for (const sign of [-1, 1]) {
        for (let c = 0; c < 3; c++) pos.push(p[k][c] + sign * half * o * side[k][c]);
        uv.push(sign < 0 ? 0 : 1, v);
      }
    }
    for (let k = 0; k < P - 1; k++) { const i = base + 2 * k; quads.push([i, i + 1, i + 3, i + 2]); }
  }
  return { positions: new Float32Array(pos), uv: new Float32Array(uv), quads };
}

// ---- three.js scene
const view = $("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(1);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0xf4f4f4);
const camera = new THREE.PerspectiveCamera(35, 1, R * 0.05, R * 100);
camera.position.set(C[0] + 2.5 * R, C[1] + 1.0 * R, C[2] + 7 * R);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(C[0], C[1] - 0.8 * R, C[2]);
controls.update();
scene.add(new THREE.HemisphereLight(0xffffff, 0x806050, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(C[0] + 3 * R, C[1] + 6 * R, C[2] + 5 * R);
scene.add(sun);
let headMesh;
if (head) {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.Float32BufferAttribute(head.vertices, 3));
  g.setIndex(head.faces);
  g.computeVertexNormals();
  headMesh = new THREE.Mesh(g, new THREE.MeshStandardMaterial({ color: 0xe0c8b4, roughness: 0.8 }));
} else {
  headMesh = new THREE.Mesh(new THREE.SphereGeometry(R, 48, 32), new THREE.MeshStandardMaterial({ color: 0xe0c8b4 }));
  headMesh.position.set(C[0], C[1], C[2]);
}
scene.add(headMesh);
const hair = new THREE.Group();
hair.name = "artcg hair";
scene.add(hair);
// the hair material (artcg.material): the texture export.py wrote beside the decoder, alpha as the config says
const hairTexture = await new THREE.TextureLoader().loadAsync("/model/hair.png");
hairTexture.colorSpace = THREE.SRGBColorSpace; // v = 0 (the root) is the image's bottom row, as three.js's flipY reads it
const blend = cardsCfg.alpha_mode === "BLEND";
const cardMesh = new THREE.Mesh(new THREE.BufferGeometry(), new THREE.MeshStandardMaterial({
  map: hairTexture, roughness: cardsCfg.roughness ?? 0.65, metalness: 0, side: THREE.DoubleSide,
  alphaTest: blend ? 0 : (cardsCfg.alpha_cutoff ?? 0.4), transparent: blend, depthWrite: !blend }));
cardMesh.name = "cards";
const strandLines = new THREE.LineSegments(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x2b1a10 }));
strandLines.name = "strands";
hair.add(cardMesh, strandLines);
function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false); camera.aspect = w / h; camera.updateProjectionMatrix();
}
window.addEventListener("resize", () => { resize(); renderer.render(scene, camera); });
controls.addEventListener("change", () => renderer.render(scene, camera));
resize();

function draw(repaired) {
  const cards = hairCards(repaired);
  state.cards = cards;
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(cards.positions, 3));
  g.setAttribute("uv", new THREE.BufferAttribute(cards.uv, 2));
  const tri = new Uint32Array(cards.quads.length * 6);
  cards.quads.forEach(([a, b, c, d], i) => tri.set([a, b, c, a, c, d], 6 * i));
  g.setIndex(new THREE.BufferAttribute(tri, 1));
  g.computeVertexNormals();
  cardMesh.geometry.dispose(); cardMesh.geometry = g;
  const seg = new Float32Array(S * (P - 1) * 6);
  for (let s = 0, j = 0; s < S; s++) for (let k = 0; k < P - 1; k++, j += 6) {
    seg.set(repaired.subarray((s * P + k) * 3, (s * P + k) * 3 + 6), j);
  }
  const lg = new THREE.BufferGeometry();
  lg.setAttribute("position", new THREE.BufferAttribute(seg, 3));
  strandLines.geometry.dispose(); strandLines.geometry = lg;
  renderer.render(scene, camera);
}

// ---- the mouse over the manifold
const img = $("manifold");
let busy = false, pending = null;
function imageCoords(e) {
  return [e.offsetX * img.naturalWidth / img.clientWidth, e.offsetY * img.naturalHeight / img.clientHeight];
}
async function update(u, v) {
  const t0 = performance.now();
  const latent = pixelToLatent(u, v);
  const d = await decode(latent);
  const t1 = performance.now();
  const repaired = pushOutside(d.strands);
  draw(repaired);
  const t2 = performance.now();
  Object.assign(state, { latent, strands: d.strands, repaired, likelihood: d.likelihood, variance: d.variance });
  state.stats.decode_ms.push(t1 - t0); state.stats.draw_ms.push(t2 - t1); state.stats.total_ms.push(t2 - t0);
  const thr = parseFloat($("threshold").value) || 0;
  $("readout").textContent = `latent [${latent.map((z) => z.toFixed(3)).join(", ")}]  likelihood ${d.likelihood.toFixed(3)}`;
  $("warning").textContent = d.likelihood < thr ? `below the threshold ${thr}: outside what the model learned` : "";
  const n = state.stats.total_ms.length, med = (a) => [...a].sort((x, y) => x - y)[a.length >> 1];
  $("stats").textContent = `${n} updates; median decode ${med(state.stats.decode_ms).toFixed(2)} ms, ` +
    `draw ${med(state.stats.draw_ms).toFixed(2)} ms, total ${med(state.stats.total_ms).toFixed(2)} ms`;
}
async function pump() {
  if (busy) return;
  busy = true;
  while (pending) { const [u, v] = pending; pending = null; await update(u, v); }
  busy = false;
  state.idle = true;
}
img.addEventListener("mousemove", (e) => {
  const [u, v] = imageCoords(e);
  if (!state.started) { state.started = new Date().toISOString(); state.t0 = performance.now(); }
  state.path.push([u, v]);
  state.idle = false;
  pending = [u, v];
  pump();
});

img.addEventListener("click", async () => {
  await pump();
  if (!state.latent) return;
  const thr = parseFloat($("threshold").value) || 0;
  if (state.likelihood < thr) { $("status").textContent = "not kept: likelihood below the threshold"; return; }
  // the selection; the server writes the activity record (artcg.activity) with the repaired strands
  const selection = { started: state.started, seconds: (performance.now() - state.t0) / 1000,
    cursor_path: state.path, latent: state.latent, pixel: state.path[state.path.length - 1] };
  const res = await fetch("/log", { method: "POST", headers: { "Content-Type": "application/json" },
                                   body: JSON.stringify(selection) });
  state.posts.push(res.status);
  if (res.ok) state.records.push((await res.json()).record);
  $("status").textContent = res.ok ? `kept and logged (${state.records.length})` : `log refused: ${await res.text()}`;
  state.path = []; state.started = null;
});

// ---- downloads
function save(blob, name) {
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob); a.download = name; a.click();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
}
function objText(cards) {
  const lines = ["# artcg hair cards"];
  for (let i = 0; i < cards.positions.length; i += 3) lines.push(`v ${cards.positions[i]} ${cards.positions[i + 1]} ${cards.positions[i + 2]}`);
  for (let i = 0; i < cards.uv.length; i += 2) lines.push(`vt ${cards.uv[i]} ${cards.uv[i + 1]}`);
  for (const qd of cards.quads) lines.push("f " + qd.map((i) => `${i + 1}/${i + 1}`).join(" "));
  return lines.join("\n") + "\n";
}
state.objText = () => objText(state.cards);
$("obj").onclick = () => state.cards && save(new Blob([objText(state.cards)], { type: "text/plain" }), "hair.obj");
$("glb").onclick = () => new GLTFExporter().parse(cardMesh, (glb) => save(new Blob([glb]), "hair.glb"),
  (err) => { $("status").textContent = `GLB export failed: ${err}`; }, { binary: true });
$("log").onclick = () => save(new Blob([JSON.stringify(state.records)], { type: "application/json" }), "artcg-log.json");

$("title").innerHTML = `<b>artcg</b> explorer — ${meta.name}: ${meta.kernel}, ${q}-D, ${meta.training_names.length} styles, ` +
  `${S} roots × ${P} points`;
renderer.render(scene, camera);
state.ready = true;
