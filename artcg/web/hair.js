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

function clearOfSphere(x, C, R) {
  // every point of every segment at least R from the centre (the closest point of each segment), so no
  // segment sample can be inside: the repair would change nothing
  for (let k = 0; k < x.length - 1; k++) {
    const a = sub(x[k], C), e = sub(x[k + 1], x[k]), ee = dot(e, e);
    const t = ee > 0 ? Math.min(Math.max(-dot(a, e) / ee, 0), 1) : 0;
    if (norm(add(a, scale(e, t))) < R) return false;
  }
  return true;
}

export function pushOutside(src, S, P, C, R, margin, smooth) {
  const m = margin * R, out = Float64Array.from(src);
  let inside = 0, insideAfter = 0, cutCount = 0, shortened = 0;
  for (let s = 0; s < S; s++) {
    const x = [];
    for (let k = 0; k < P; k++) x.push([src[(s * P + k) * 3], src[(s * P + k) * 3 + 1], src[(s * P + k) * 3 + 2]]);
    let any = false;
    for (const p of x) if (height(p, C, R)[0] < -R * 1e-9) { inside++; any = true; }
    if (!any && clearOfSphere(x, C, R)) continue;  // nothing to repair: Python leaves it exactly as it is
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
  // flat arrays: this runs once per card and dominates the page's card time
  const K = L.length, Q = K - 1;
  const t = [new Float64Array(3 * Q), new Float64Array(3 * Q)];   // unit winding normals t1, t2
  for (let k = 0; k < Q; k++) {
    const a = L[k], b = Rt[k], c = Rt[k + 1], d = L[k + 1];
    const bx = b[0] - a[0], by = b[1] - a[1], bz = b[2] - a[2];
    const cx = c[0] - a[0], cy = c[1] - a[1], cz = c[2] - a[2];
    const dx = d[0] - a[0], dy = d[1] - a[1], dz = d[2] - a[2];
    const n1 = [by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx];
    const n2 = [cy * dz - cz * dy, cz * dx - cx * dz, cx * dy - cy * dx];
    const l1 = Math.max(Math.sqrt(n1[0] * n1[0] + n1[1] * n1[1] + n1[2] * n1[2]), 1e-12);
    const l2 = Math.max(Math.sqrt(n2[0] * n2[0] + n2[1] * n2[1] + n2[2] * n2[2]), 1e-12);
    for (let j = 0; j < 3; j++) { t[0][3 * k + j] = n1[j] / l1; t[1][3 * k + j] = n2[j] / l2; }
  }
  const out = new Float64Array(K * 6);                             // (row, side, component)
  for (let k = 0; k < Q; k++) {
    for (let j = 0; j < 3; j++) {
      const q = t[0][3 * k + j] + t[1][3 * k + j];
      out[6 * k + j] += q; out[6 * k + 3 + j] += q; out[6 * (k + 1) + j] += q; out[6 * (k + 1) + 3 + j] += q;
    }
  }
  const area = [new Uint8Array(Q), new Uint8Array(Q)];
  for (let i = 0; i < 2; i++) {
    for (let k = 0; k < Q; k++) {
      const x = t[i][3 * k], y = t[i][3 * k + 1], z = t[i][3 * k + 2];
      area[i][k] = Math.sqrt(x * x + y * y + z * z) > 0.5 ? 1 : 0;
    }
  }
  const touch = [[0, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 1, 1], [1, 0, 1]];  // row, side, triangle
  const against = new Uint8Array(K * 2), wrong = new Uint8Array(Q);
  for (let pass = 0; pass <= NORMAL_PASSES; pass++) {
    against.fill(0);
    let any = false;
    for (const [row, side, i] of touch) {
      const tri = t[i];
      for (let k = 0; k < Q; k++) {
        const o = 6 * (k + row) + 3 * side;
        wrong[k] = area[i][k] && out[o] * tri[3 * k] + out[o + 1] * tri[3 * k + 1] + out[o + 2] * tri[3 * k + 2] <= 0;
      }
      for (let k = 0; k < Q; k++) {
        if (!wrong[k]) continue;
        against[2 * (k + row) + side] = 1;
        any = true;
        if (pass < NORMAL_PASSES) {
          const o = 6 * (k + row) + 3 * side;
          for (let j = 0; j < 3; j++) out[o + j] += 2 * tri[3 * k + j];
        }
      }
    }
    if (!any) break;
  }
  const normals = [], flags = [];
  for (let k = 0; k < K; k++) {
    const pair = [];
    for (let side = 0; side < 2; side++) {
      const o = 6 * k + 3 * side, n = Math.sqrt(out[o] * out[o] + out[o + 1] * out[o + 1] + out[o + 2] * out[o + 2]);
      pair.push(n > 1e-9 ? [out[o] / n, out[o + 1] / n, out[o + 2] / n] : facing[k]);
    }
    normals.push(pair);
    flags.push([against[2 * k] === 1, against[2 * k + 1] === 1]);
  }
  return [normals, flags];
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
