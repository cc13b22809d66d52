// Scalp repair and hair cards in the browser: ports of artcg.scalp_repair.push_outside (against the
// scalp sphere) and artcg.cards.hair_cards, step for step, so the page makes the hair `artcg generate`
// makes. tests/test_browser.py compares both with Python on the same latents (within 1e-4 r).
// Arrays are flat Float64Arrays of S strands x P points x 3, root first.

// ---- small vector helpers on [x, y, z] arrays
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const scale = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => Math.sqrt(dot(a, a));
const unit = (a) => scale(a, 1 / Math.max(norm(a), 1e-12));

// ---- artcg.scalp_repair (constants and steps as there; the sphere: height = |p - c| - r)
const SEGMENT_SAMPLES = 8, SEGMENT_PASSES = 60, RISE = 10.0, SOFT_POWER = 4;

function height(p, C, R) {
  const d = sub(p, C), n = norm(d);
  return [n - R, scale(d, 1 / Math.max(n, 1e-12))];
}

function raise(p, C, R, m) {  // _raise: a point inside rises to min(m, RISE * depth) above the surface
  const [h, n] = height(p, C, R);
  if (!(h < -R * 1e-9)) return p;
  return add(p, scale(n, Math.min(m, -RISE * h) - h));
}

function samples(a, b) {
  const out = [];
  for (let j = 1; j <= SEGMENT_SAMPLES; j++) {
    const t = j / (SEGMENT_SAMPLES + 1);
    out.push([add(a, scale(sub(b, a), t)), t]);
  }
  return out;
}

function cutSegments(y, C, R) {  // (P-1) bools: a segment sample inside the head
  const cut = [];
  for (let k = 0; k < y.length - 1; k++) {
    cut.push(samples(y[k], y[k + 1]).some(([q]) => height(q, C, R)[0] < -R * 1e-9));
  }
  return cut;
}

function liftSegments(y, C, R, m) {  // _lift_segments for one strand (list of points), in place
  const P = y.length;
  for (let pass = 0; pass <= SEGMENT_PASSES; pass++) {
    const d = [], tj = [];
    let hit = false;
    for (let k = 0; k < P - 1; k++) {
      let total = 0, acc = [0, 0, 0], at = 0;
      const pushes = [];
      for (const [q, t] of samples(y[k], y[k + 1])) {
        const [h, n] = height(q, C, R);
        let push = [0, 0, 0];
        if (h < -R * 1e-9) {  // along the normal, which on a sphere is the radial exit too
          hit = true;
          push = scale(n, Math.min(0.5 * m, -RISE * h) - h);
        }
        pushes.push([push, t]);
      }
      const ws = pushes.map(([p]) => dot(p, p) ** SOFT_POWER);
      for (const w of ws) total += w;
      pushes.forEach(([p, t], i) => {
        const wn = ws[i] / Math.max(total, 1e-300);
        acc = add(acc, scale(p, wn));
        at += wn * t;
      });
      d.push(acc);
      tj.push(total > 0 ? at : 0.5);
    }
    if (!hit || pass === SEGMENT_PASSES) return;
    const moved = [];
    for (let k = 0; k < P; k++) {
      // a segment moves rigidly by d; the first turns about the fixed root (its far end moves d / t)
      const ends = [k >= 1 ? (k === 1 ? scale(d[0], 1 / tj[0]) : d[k - 1]) : [0, 0, 0],
                    k <= P - 2 && k >= 1 ? d[k] : [0, 0, 0]];
      let wsum = 0, mv = [0, 0, 0];
      for (const e of ends) { const w = dot(e, e) ** SOFT_POWER; wsum += w; mv = add(mv, scale(e, w)); }
      moved.push(raise(add(y[k], scale(mv, 1 / Math.max(wsum, 1e-300))), C, R, m));
    }
    for (let k = 0; k < P; k++) y[k] = moved[k];
  }
}

export function pushOutside(src, S, P, C, R, margin, smooth) {
  const m = margin * R, out = Float64Array.from(src);
  let inside = 0, insideAfter = 0, cutCount = 0, shortened = 0;
  for (let s = 0; s < S; s++) {
    const x = [];
    for (let k = 0; k < P; k++) x.push([src[(s * P + k) * 3], src[(s * P + k) * 3 + 1], src[(s * P + k) * 3 + 2]]);
    for (const p of x) if (height(p, C, R)[0] < -R * 1e-9) inside++;
    let y = x.map((p) => raise(p, C, R, m));
    let moved = 0;
    for (let k = 0; k < P; k++) moved = Math.max(moved, norm(sub(y[k], x[k])));
    const weight = Math.min(1.0, moved / Math.max(m, 1e-300));
    for (let it = 0; it < smooth; it++) {
      const z = y.map((p) => p.slice());
      for (let k = 1; k < P - 1; k++) {
        const mid = scale(add(y[k - 1], y[k + 1]), 0.5);
        z[k] = add(y[k], scale(sub(mid, y[k]), 0.5 * weight));
      }
      y = z.map((p) => raise(p, C, R, m));
    }
    if (P > 1) {
      liftSegments(y, C, R, m);
      let cut = cutSegments(y, C, R);
      const first = cut.indexOf(true);
      if (first >= 0) {  // the last resort: the strand ends where its first cut segment starts
        shortened++;
        for (let k = first + 1; k < P; k++) y[k] = y[first].slice();
        cut = cutSegments(y, C, R);
      }
      cutCount += cut.filter(Boolean).length;
    }
    for (let k = 0; k < P; k++) {
      if (height(y[k], C, R)[0] < -R * 1e-9) insideAfter++;
      out.set(y[k], (s * P + k) * 3);
    }
  }
  return { strands: out, report: { inside_before: inside / (S * P), inside_after: insideAfter / (S * P),
    segments_inside_after: P > 1 ? cutCount / (S * (P - 1)) : 0, strands_shortened: shortened / S } };
}

// ---- artcg.cards (constants and steps as there)
const TANGENT_BLEND = 0.3, WIDTH_PER_LENGTH = 0.5, CURL = 0.5, NORMAL_PASSES = 2, FOLD_PASSES = 10;

function taper(v, profile, tip) {
  if (profile === "linear") return 1 - (1 - tip) * v;
  if (profile === "quadratic") return 1 - (1 - tip) * v * v;
  return 1;
}

function resampleArclength(p, k) {  // resample_arclength for one strand
  const P = p.length, seg = [], cum = [0];
  for (let j = 0; j < P - 1; j++) { seg.push(norm(sub(p[j + 1], p[j]))); cum.push(cum[j] + seg[j]); }
  const total = Math.max(cum[P - 1], 1e-12), out = [];
  for (let i = 0; i < k; i++) {
    const target = (k === 1 ? 0 : i / (k - 1)) * total;
    let idx = -1;
    for (let j = 0; j < P; j++) if (cum[j] <= target) idx++;
    idx = Math.min(Math.max(idx, 0), P - 2);
    const t = Math.min(Math.max((target - cum[idx]) / Math.max(seg[idx], 1e-12), 0), 1);
    out.push(add(p[idx], scale(sub(p[idx + 1], p[idx]), t)));
  }
  return out;
}

function ribbonFrames(p, C) {  // ribbon_frames for one strand: [side, normal] lists
  const K = p.length;
  const t = p.map((_, k) => unit(k === 0 ? sub(p[1], p[0]) : k === K - 1 ? sub(p[K - 1], p[K - 2])
    : scale(sub(p[k + 1], p[k - 1]), 0.5)));
  const radial = p.map((q) => unit(sub(q, C)));
  const onScalp = [], strength = [];
  for (let k = 0; k < K; k++) {
    const o = cross(t[k], radial[k]);
    strength.push(Math.min(Math.max(norm(o) / TANGENT_BLEND, 0), 1));
    onScalp.push(unit(o));
  }
  let first = cross(t[0], [0, 1, 0]);
  first = norm(first) > 1e-9 ? unit(first) : [1, 0, 0];
  const side = [unit(add(scale(onScalp[0], strength[0]), scale(first, 1 - strength[0])))];
  for (let k = 1; k < K; k++) {
    const prev = side[k - 1];
    let carried = sub(prev, scale(t[k], dot(prev, t[k])));
    carried = norm(carried) > 1e-9 ? unit(carried) : prev;
    const sign = dot(onScalp[k], carried) < 0 ? -1 : 1;
    side.push(unit(add(scale(onScalp[k], strength[k] * sign), scale(carried, 1 - strength[k]))));
  }
  const normal = side.map((sd, k) => unit(cross(sd, t[k])));
  let out = 0;
  for (let k = 0; k < K; k++) out += dot(normal[k], radial[k]);
  const o = Math.sign(out) || 1;
  return [side.map((v) => scale(v, o)), normal.map((v) => scale(v, o))];
}

function cardWidths(across, asked, seg) {  // card_widths
  const K = asked.length;
  const total = seg.reduce((a, b) => a + b, 0);
  const f = Math.min(1, WIDTH_PER_LENGTH * total / Math.max(asked[0], 1e-300));
  const cap = seg.map((l, k) => 2 * CURL * l / Math.max(norm(sub(across[k + 1], across[k])), 1e-12));
  const empty = seg.map((l) => l <= 1e-9 * Math.max(total, 1e-300));
  const w = [];
  for (let k = 0; k < K; k++) {
    const pointCap = Math.min(cap[Math.min(k, K - 2)], cap[Math.max(k - 1, 0)]);
    const lone = (k === K - 1 || empty[k]) && (k === 0 || empty[k - 1]);
    w.push(lone ? 0 : Math.min(asked[k] * f, pointCap));
  }
  return w;
}

function corners(p, across, w) {
  return [p.map((q, k) => sub(q, scale(across[k], 0.5 * w[k]))), p.map((q, k) => add(q, scale(across[k], 0.5 * w[k])))];
}

function folded(L, Rt) {  // _folded: [bad quads (K-1), creases (K-2)]
  const K = L.length, bad = [], quad = [];
  for (let k = 0; k < K - 1; k++) {
    const a = L[k], b = Rt[k], c = Rt[k + 1], d = L[k + 1];
    const n1 = cross(sub(b, a), sub(c, a)), n2 = cross(sub(c, a), sub(d, a));
    bad.push(dot(n1, n2) < 0);
    quad.push(add(n1, n2));
  }
  const crease = [];
  for (let k = 0; k < K - 2; k++) crease.push(dot(quad[k], quad[k + 1]) < 0);
  return [bad, crease];
}

function vertexNormals(L, Rt, facing) {  // _vertex_normals: [normals K x 2, against K x 2]
  const K = L.length, t1 = [], t2 = [];
  for (let k = 0; k < K - 1; k++) {
    const a = L[k], b = Rt[k], c = Rt[k + 1], d = L[k + 1];
    t1.push(unit(cross(sub(b, a), sub(c, a))));
    t2.push(unit(cross(sub(c, a), sub(d, a))));
  }
  const out = [];
  for (let k = 0; k < K; k++) out.push([[0, 0, 0], [0, 0, 0]]);
  for (let k = 0; k < K - 1; k++) {
    const q = add(t1[k], t2[k]);
    for (const row of [0, 1]) for (const side of [0, 1]) out[k + row][side] = add(out[k + row][side], q);
  }
  const touch = [[0, 0, t1], [0, 1, t1], [1, 1, t1], [0, 0, t2], [1, 1, t2], [1, 0, t2]];
  let against;
  for (let pass = 0; pass <= NORMAL_PASSES; pass++) {
    against = out.map(() => [false, false]);
    let any = false;
    for (const [row, side, tri] of touch) {
      const wrong = [];
      for (let k = 0; k < K - 1; k++) {
        wrong.push(dot(out[k + row][side], tri[k]) <= 0 && norm(tri[k]) > 0.5);
      }
      for (let k = 0; k < K - 1; k++) {
        if (!wrong[k]) continue;
        against[k + row][side] = true;
        any = true;
        if (pass < NORMAL_PASSES) out[k + row][side] = add(out[k + row][side], scale(tri[k], 2));
      }
    }
    if (!any) break;
  }
  const normals = out.map((pair, k) => pair.map((v) => (norm(v) > 1e-9 ? scale(v, 1 / norm(v)) : facing[k])));
  return [normals, against];
}

function foldFree(p, across, facing, w0) {  // _fold_free for one strand
  const K = p.length;
  let w = w0.slice(), normals;
  for (let pass = 0; pass <= FOLD_PASSES; pass++) {
    const [L, Rt] = corners(p, across, w);
    let against;
    [normals, against] = vertexNormals(L, Rt, facing);
    const [bad, crease] = folded(L, Rt);
    const pinch = against.map((a) => a[0] || a[1]);
    for (let k = 1; k < K - 1; k++) pinch[k] = pinch[k] || crease[k - 1];
    for (let k = 0; k < K; k++) pinch[k] = pinch[k] && w[k] > 0;
    const trouble = bad.some(Boolean) || pinch.some(Boolean);
    if (!trouble || pass === FOLD_PASSES) break;
    const shrink = w.map(() => 1);
    for (let k = 0; k < K - 1; k++) if (bad[k]) { shrink[k] = 0.5; shrink[k + 1] = 0.5; }
    w = w.map((x, k) => (pinch[k] ? 0 : x * shrink[k]));
  }
  return [w, normals];
}

export function hairCards(x, S, P, C, R, cards, minLength) {
  const strands = [];
  for (let s = 0; s < S; s++) {
    const p = [];
    for (let k = 0; k < P; k++) p.push([x[(s * P + k) * 3], x[(s * P + k) * 3 + 1], x[(s * P + k) * 3 + 2]]);
    let total = 0;
    for (let k = 0; k < P - 1; k++) total += norm(sub(p[k + 1], p[k]));
    if (total >= minLength * R) strands.push(cards.segments ? resampleArclength(p, cards.segments + 1) : p);
  }
  const n = strands.length, K = n ? strands[0].length : 0;
  const info = strands.map((p) => {
    const [side, normal] = ribbonFrames(p, C);
    const seg = [], arc = [0];
    for (let k = 0; k < K - 1; k++) { seg.push(norm(sub(p[k + 1], p[k]))); arc.push(arc[k] + seg[k]); }
    const v = arc.map((a) => a / Math.max(arc[K - 1], 1e-12));
    return { p, side, normal, seg, arc, v };
  });
  const longest = Math.max(1e-12, ...info.map((i) => i.arc[K - 1]));
  const ribbons = [(i) => [i.side, i.normal]];
  if (cards.crossed) ribbons.push((i) => [i.normal, i.side.map((v) => scale(v, -1))]);
  const pos = [], nrm = [], uv = [], quads = [];
  for (const ribbon of ribbons) {
    for (const i of info) {
      const [across, facing] = ribbon(i);
      const asked = i.v.map((v) => cards.width * R * taper(v, cards.profile, cards.tip));
      let w = cardWidths(across, asked, i.seg);
      // a hairpin (the two ends span opposite ways about the segment) is pinched at its narrower end
      const atEnd = [], pinch = [];
      for (let k = 0; k < K - 1; k++) {
        const e = sub(i.p[k + 1], i.p[k]);
        pinch.push(dot(cross(across[k], e), cross(across[k + 1], e)) < 0);
        atEnd.push(w[k + 1] <= w[k]);
      }
      w = w.slice();
      for (let k = 0; k < K - 1; k++) if (pinch[k] && atEnd[k]) w[k + 1] = 0;
      for (let k = 0; k < K - 1; k++) if (pinch[k] && !atEnd[k]) w[k] = 0;
      let normals;
      [w, normals] = foldFree(i.p, across, facing, w);
      const base = pos.length / 3;
      const texV = cards.v_scale === "longest" ? i.arc.map((a) => a / longest) : i.v;
      for (let k = 0; k < K; k++) {
        for (const side of [0, 1]) {
          pos.push(...add(i.p[k], scale(across[k], (side ? 0.5 : -0.5) * w[k])));
          nrm.push(...normals[k][side]);
          uv.push(side, texV[k]);
        }
      }
      for (let k = 0; k < K - 1; k++) { const j = base + 2 * k; quads.push([j, j + 1, j + 3, j + 2]); }
    }
  }
  return { positions: new Float32Array(pos), normals: new Float32Array(nrm), uv: new Float32Array(uv), quads };
}
