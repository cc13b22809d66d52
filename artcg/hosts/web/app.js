// artcg explorer: decode latent points in the browser (onnxruntime-web, WASM) and draw hair with three.js.
// Mirrors artcg.runtime.decoder (pixel <-> latent); scalp repair and cards are ported in hair.js.
import * as ort from "/vendor/ort.wasm.min.mjs";
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFExporter } from "three/addons/exporters/GLTFExporter.js";
import { REFINE, capGrid, cardMesh, pushOutside } from "/hair.js";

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
// the decoder's config, completed by the server with artcg's defaults: the page has none of its own
const cardsCfg = cfg.cards, gen = cfg.generate, minLength = cfg.repair.min_length;
$("threshold").value = gen.min_likelihood;

// ---- latent <-> image (same mapping as artcg.runtime.decoder.Runtime.pixel_to_latent)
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
  // decoders exported before the plausibility output have none: NaN says nothing
  const plausibility = out.plausibility ? out.plausibility.data[0] : NaN;
  return { strands: out.strands.data, variance: out.variance.data[0], likelihood: out.likelihood.data[0], plausibility };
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
// the hair material (artcg.geometry.material): the texture export.py wrote beside the decoder, alpha as the config says
const hairTexture = await new THREE.TextureLoader().loadAsync("/model/hair.png");
hairTexture.colorSpace = THREE.SRGBColorSpace; // v = 0 (the root) is the image's bottom row, as three.js's flipY reads it
const blend = cardsCfg.alpha_mode === "BLEND";
const cardObject = new THREE.Mesh(new THREE.BufferGeometry(), new THREE.MeshStandardMaterial({
  map: hairTexture, roughness: cardsCfg.roughness ?? 0.65, metalness: 0, side: THREE.DoubleSide,
  alphaTest: blend ? 0 : (cardsCfg.alpha_cutoff ?? 0.4), transparent: blend, depthWrite: !blend, vertexColors: true }));
cardObject.name = "cards";
const strandLines = new THREE.LineSegments(new THREE.BufferGeometry(), new THREE.LineBasicMaterial({ color: 0x2b1a10 }));
strandLines.name = "strands";
hair.add(cardObject, strandLines);
function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  renderer.setSize(w, h, false); camera.aspect = w / h; camera.updateProjectionMatrix();
}
window.addEventListener("resize", () => { resize(); renderer.render(scene, camera); });
controls.addEventListener("change", () => renderer.render(scene, camera));
resize();

// the level of detail (?lod=K, default 0) and its card layers' plans (children's places, islands) from the server
const lod = Math.min(Math.max(Number(new URLSearchParams(location.search).get("lod")) || 0, 0), meta.card_plans.length - 1);
state.lod = lod;
// Generator.refine_at: the repair's pieces per segment, as fine against this level's quads as level 0's
const halfEven = (x) => { const f = Math.floor(x), d = x - f; return d > 0.5 ? f + 1 : d < 0.5 ? f : f % 2 ? f + 1 : f; };
const baseRefine = gen.refine ?? REFINE, quads = cardsCfg.lods[lod].segments;
const refine = !quads || P < 2 ? baseRefine : Math.max(1, Math.min(baseRefine, halfEven(baseRefine * quads / (P - 1))));
// the base cap's fixed grid at that level (artcg.geometry.cap), built once
const cap = capGrid(C, R, cardsCfg.cap_offset, cardsCfg.lods[lod].cap);
function draw(repaired) {
  const cards = cardMesh(repaired, S, P, C, R, cardsCfg, minLength, meta.card_plans[lod], cap);
  state.cards = cards;
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(cards.positions, 3));
  g.setAttribute("normal", new THREE.BufferAttribute(cards.normals, 3));
  g.setAttribute("uv", new THREE.BufferAttribute(cards.uv, 2));
  if (cards.colors) g.setAttribute("color", new THREE.BufferAttribute(cards.colors, 4));
  g.setIndex(new THREE.BufferAttribute(cards.triangles, 1));
  cardObject.geometry.dispose(); cardObject.geometry = g;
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
  const repaired = pushOutside(d.strands, S, P, C, R, gen.margin, gen.smooth, refine).strands;
  draw(repaired);
  const t2 = performance.now();
  Object.assign(state, { latent, strands: d.strands, repaired, likelihood: d.likelihood, variance: d.variance });
  state.stats.decode_ms.push(t1 - t0); state.stats.draw_ms.push(t2 - t1); state.stats.total_ms.push(t2 - t0);
  const thr = parseFloat($("threshold").value) || 0;
  $("readout").textContent = `latent [${latent.map((z) => z.toFixed(3)).join(", ")}]  likelihood ${d.likelihood.toFixed(3)}` +
    (Number.isNaN(d.plausibility) ? "" : `  plausibility ${d.plausibility.toFixed(3)}`);
  $("warning").textContent = d.likelihood < thr ? `below the threshold ${thr}: outside what the model learned`
    : d.plausibility < 1 ? `${(100 * (1 - d.plausibility)).toFixed(1)} % of the strands ` +
      "held to what the training styles do at their roots (the hatched regions of the map)" : "";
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

// ---- the experiment (artcg serve --experiment N): find each target hairstyle, click to choose it
const exp = meta.experiment;
state.experiment = exp ? { trial: 0, done: false, count: exp.targets.length } : null;
function showTarget() {
  const t = exp.targets[state.experiment.trial];
  $("experiment").style.display = "block";
  $("target").src = t.image;
  $("trial").textContent = `Target ${t.trial + 1} of ${exp.targets.length}: find this hairstyle on the manifold, ` +
    "then click where it is";
}
if (exp) showTarget();

img.addEventListener("click", async () => {
  await pump();
  if (!state.latent || (state.experiment && state.experiment.done)) return;
  const thr = parseFloat($("threshold").value) || 0;
  if (!exp && state.likelihood < thr) { $("status").textContent = "not kept: likelihood below the threshold"; return; }
  // the selection; the server writes the activity record (artcg.hosts.activity) with the repaired strands
  const selection = { started: state.started, seconds: (performance.now() - state.t0) / 1000,
    cursor_path: state.path, latent: state.latent, pixel: state.path[state.path.length - 1] };
  if (exp) {  // a trial: the target it was a search for
    const t = exp.targets[state.experiment.trial];
    Object.assign(selection, { target_latent: t.latent, target_pixel: t.pixel, session: exp.session, trial: t.trial });
  }
  const res = await fetch("/log", { method: "POST",
                                   headers: { "Content-Type": "application/json", "X-Artcg-Token": meta.log_token },
                                   body: JSON.stringify(selection) });
  state.posts.push(res.status);
  if (res.ok) state.records.push((await res.json()).record);
  $("status").textContent = res.ok ? `kept and logged (${state.records.length})` : `log refused: ${await res.text()}`;
  state.path = []; state.started = null;
  if (exp && res.ok) {
    state.experiment.trial++;
    if (state.experiment.trial < exp.targets.length) showTarget();
    else {
      state.experiment.done = true;
      $("trial").textContent = `Done: all ${exp.targets.length} targets chosen. Thank you.`;
      $("target").style.display = "none";
    }
  }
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
$("glb").onclick = () => new GLTFExporter().parse(cardObject, (glb) => save(new Blob([glb]), "hair.glb"),
  (err) => { $("status").textContent = `GLB export failed: ${err}`; }, { binary: true });
$("log").onclick = () => save(new Blob([JSON.stringify(state.records)], { type: "application/json" }), "artcg-log.json");

$("title").innerHTML = `<b>artcg</b> explorer — ${meta.name}: ${meta.kernel}, ${q}-D, ${meta.training_names.length} styles, ` +
  `${S} roots × ${P} points`;
renderer.render(scene, camera);
state.ready = true;
