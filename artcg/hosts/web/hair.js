// Scalp repair and hair cards in the browser: ports of artcg.geometry.scalp_repair.push_outside (against the
// scalp sphere) and artcg.geometry.cards.hair_cards, step for step, so the page makes the hair `artcg generate`
// makes. tests/test_browser.py compares both with Python on the same latents (within 1e-4 r).
// Arrays are flat Float64Arrays of S strands x P points x 3, root first.

// ---- artcg.geometry.scalp_repair (constants and steps as there; the sphere: height = |p - c| - r). Strands are
// flat Float64Arrays of P points x 3, worked on in place: the page repairs on every mouse move.
const SEGMENT_SAMPLES = 8, SEGMENT_PASSES = 60, RISE = 10.0;
const softPower = (sq) => { const s2 = sq * sq; return s2 * s2; };  // |v|^(2 SOFT_POWER), SOFT_POWER = 4

function heightAt(p, o, C, R) {
  return Math.hypot(p[o] - C[0], p[o + 1] - C[1], p[o + 2] - C[2]) - R;
}

function raiseAt(p, o, C, R, m) {  // _raise: a point inside rises to min(m, RISE * depth) above the surface
  const dx = p[o] - C[0], dy = p[o + 1] - C[1], dz = p[o + 2] - C[2], n = Math.sqrt(dx * dx + dy * dy + dz * dz);
  const h = n - R;
  if (!(h < -R * 1e-9)) return;
  const s = (Math.min(m, -RISE * h) - h) / Math.max(n, 1e-12);
  p[o] += dx * s; p[o + 1] += dy * s; p[o + 2] += dz * s;
}

function segmentCut(y, k, C, R) {  // a sample inside segment k of strand y
  const o = 3 * k;
  for (let j = 1; j <= SEGMENT_SAMPLES; j++) {
    const t = j / (SEGMENT_SAMPLES + 1);
    const h = Math.hypot(y[o] + (y[o + 3] - y[o]) * t - C[0], y[o + 1] + (y[o + 4] - y[o + 1]) * t - C[1],
                         y[o + 2] + (y[o + 5] - y[o + 2]) * t - C[2]) - R;
    if (h < -R * 1e-9) return true;
  }
  return false;
}

function liftSegments(y, P, C, R, m) {  // _lift_segments for one strand, in place
  const d = new Float64Array(3 * (P - 1)), tj = new Float64Array(P - 1);
  const push = new Float64Array(3 * SEGMENT_SAMPLES), ws = new Float64Array(SEGMENT_SAMPLES);
  for (let pass = 0; pass <= SEGMENT_PASSES; pass++) {
    let hit = false;
    for (let k = 0; k < P - 1; k++) {
      const o = 3 * k;
      let total = 0;
      for (let j = 0; j < SEGMENT_SAMPLES; j++) {
        const t = (j + 1) / (SEGMENT_SAMPLES + 1);
        const dx = y[o] + (y[o + 3] - y[o]) * t - C[0], dy = y[o + 1] + (y[o + 4] - y[o + 1]) * t - C[1];
        const dz = y[o + 2] + (y[o + 5] - y[o + 2]) * t - C[2], n = Math.sqrt(dx * dx + dy * dy + dz * dz);
        const h = n - R;
        let s = 0;
        if (h < -R * 1e-9) {  // along the normal, which on a sphere is the radial exit too
          hit = true;
          s = (Math.min(0.5 * m, -RISE * h) - h) / Math.max(n, 1e-12);
        }
        push[3 * j] = dx * s; push[3 * j + 1] = dy * s; push[3 * j + 2] = dz * s;
        ws[j] = softPower(push[3 * j] * push[3 * j] + push[3 * j + 1] * push[3 * j + 1] + push[3 * j + 2] * push[3 * j + 2]);
        total += ws[j];
      }
      let ax = 0, ay = 0, az = 0, at = 0;
      for (let j = 0; j < SEGMENT_SAMPLES; j++) {
        const wn = ws[j] / Math.max(total, 1e-300);
        ax += push[3 * j] * wn; ay += push[3 * j + 1] * wn; az += push[3 * j + 2] * wn;
        at += wn * (j + 1) / (SEGMENT_SAMPLES + 1);
      }
      d[o] = ax; d[o + 1] = ay; d[o + 2] = az;
      tj[k] = total > 0 ? at : 0.5;
    }
    if (!hit || pass === SEGMENT_PASSES) return;
    for (let k = 0; k < P; k++) {
      // a segment moves rigidly by d; the first turns about the fixed root (its far end moves d / t)
      const f = k === 1 ? 1 / tj[0] : 1, e0 = 3 * (k - 1);
      const x0 = k ? d[e0] * f : 0, y0 = k ? d[e0 + 1] * f : 0, z0 = k ? d[e0 + 2] * f : 0;
      let x1 = 0, y1 = 0, z1 = 0;
      if (k >= 1 && k <= P - 2) { x1 = d[3 * k]; y1 = d[3 * k + 1]; z1 = d[3 * k + 2]; }  // never the root
      const w0 = softPower(x0 * x0 + y0 * y0 + z0 * z0), w1 = softPower(x1 * x1 + y1 * y1 + z1 * z1);
      const sum = Math.max(w0 + w1, 1e-300), o = 3 * k;
      y[o] += (w0 * x0 + w1 * x1) / sum; y[o + 1] += (w0 * y0 + w1 * y1) / sum; y[o + 2] += (w0 * z0 + w1 * z1) / sum;
      raiseAt(y, o, C, R, m);
    }
  }
}

function clearOfSphere(x, o0, P, C, R) {
  // every point of every segment at least R from the centre (the closest point of each segment), so no
  // segment sample can be inside: the repair would change nothing
  for (let k = 0, o = o0; k < P - 1; k++, o += 3) {
    const ax = x[o] - C[0], ay = x[o + 1] - C[1], az = x[o + 2] - C[2];
    const ex = x[o + 3] - x[o], ey = x[o + 4] - x[o + 1], ez = x[o + 5] - x[o + 2], ee = ex * ex + ey * ey + ez * ez;
    const t = ee > 0 ? Math.min(Math.max(-(ax * ex + ay * ey + az * ez) / ee, 0), 1) : 0;
    const cx = ax + ex * t, cy = ay + ey * t, cz = az + ez * t;
    if (cx * cx + cy * cy + cz * cz < R * R) return false;
  }
  return true;
}

export function pushOutside(src, S, P, C, R, margin, smooth) {
  const m = margin * R, out = Float64Array.from(src);
  let inside = 0, insideAfter = 0, cutCount = 0, shortened = 0;
  const y = new Float64Array(3 * P), z = new Float64Array(3 * P);
  for (let s = 0; s < S; s++) {
    const o0 = s * P * 3;
    let any = false;
    for (let k = 0; k < P; k++) if (heightAt(src, o0 + 3 * k, C, R) < -R * 1e-9) { inside++; any = true; }
    if (!any && clearOfSphere(src, o0, P, C, R)) continue;  // nothing to repair: Python leaves it exactly as it is
    for (let j = 0; j < 3 * P; j++) y[j] = src[o0 + j];
    for (let k = 0; k < P; k++) raiseAt(y, 3 * k, C, R, m);
    let moved = 0;
    for (let k = 0; k < P; k++) {
      const o = 3 * k;
      moved = Math.max(moved, Math.hypot(y[o] - src[o0 + o], y[o + 1] - src[o0 + o + 1], y[o + 2] - src[o0 + o + 2]));
    }
    const weight = Math.min(1.0, moved / Math.max(m, 1e-300));
    for (let it = 0; it < smooth; it++) {  // interior points halfway to their neighbours' midpoint, all at once
      z.set(y);
      for (let k = 1; k < P - 1; k++) {
        for (let c = 0; c < 3; c++) {
          const o = 3 * k + c, mid = 0.5 * (y[o - 3] + y[o + 3]);
          z[o] = y[o] + (mid - y[o]) * 0.5 * weight;
        }
      }
      y.set(z);
      for (let k = 0; k < P; k++) raiseAt(y, 3 * k, C, R, m);
    }
    if (P > 1) {
      liftSegments(y, P, C, R, m);
      let first = -1;
      for (let k = 0; k < P - 1 && first < 0; k++) if (segmentCut(y, k, C, R)) first = k;
      if (first >= 0) {  // the last resort: the strand ends where its first cut segment starts
        shortened++;
        for (let k = first + 1; k < P; k++) y.copyWithin(3 * k, 3 * first, 3 * first + 3);
      }
      for (let k = 0; k < P - 1; k++) if (segmentCut(y, k, C, R)) cutCount++;
    }
    for (let k = 0; k < P; k++) if (heightAt(y, 3 * k, C, R) < -R * 1e-9) insideAfter++;
    out.set(y, o0);
  }
  return { strands: out, report: { inside_before: inside / (S * P), inside_after: insideAfter / (S * P),
    segments_inside_after: P > 1 ? cutCount / (S * (P - 1)) : 0, strands_shortened: shortened / S } };
}

// ---- artcg.geometry.cards (constants and steps as there)
const TANGENT_BLEND = 0.3, WIDTH_PER_LENGTH = 0.5, CURL = 0.5, NORMAL_PASSES = 2, FOLD_PASSES = 10;
const MIN_WIDTH = 1e-3;  // scalp radii: narrower is a point (cards.MIN_WIDTH)

function taper(v, profile, tip) {
  if (profile === "linear") return 1 - (1 - tip) * v;
  if (profile === "quadratic") return 1 - (1 - tip) * v * v;
  return 1;
}

function resampleArclength(p, k) {  // resample_arclength for one strand (flat K x 3 in, flat k x 3 out)
  const P = p.length / 3, seg = [], cum = [0];
  for (let j = 0; j < P - 1; j++) {
    seg.push(Math.hypot(p[3 * j + 3] - p[3 * j], p[3 * j + 4] - p[3 * j + 1], p[3 * j + 5] - p[3 * j + 2]));
    cum.push(cum[j] + seg[j]);
  }
  const total = Math.max(cum[P - 1], 1e-12), out = new Float64Array(3 * k);
  for (let i = 0; i < k; i++) {
    const target = (k === 1 ? 0 : i / (k - 1)) * total;
    let idx = -1;
    for (let j = 0; j < P; j++) if (cum[j] <= target) idx++;
    idx = Math.min(Math.max(idx, 0), P - 2);
    const t = Math.min(Math.max((target - cum[idx]) / Math.max(seg[idx], 1e-12), 0), 1);
    for (let c = 0; c < 3; c++) out[3 * i + c] = p[3 * idx + c] + (p[3 * idx + 3 + c] - p[3 * idx + c]) * t;
  }
  return out;
}

// The card steps below work on one strand at a time in flat Float64Arrays: the strand is p[po ..
// po + 3K), and every step writes into scratch buffers made once per call (`work`). The page builds
// every card on every mouse move; small [x, y, z] arrays, or typed arrays made per strand, made this
// several times slower.

function scratch(K) {
  const f = (n) => new Float64Array(n), b = (n) => new Uint8Array(n);
  return { t: f(3 * K), rad: f(3 * K), on: f(3 * K), strength: f(K), side: f(3 * K), normal: f(3 * K),
           minus: f(3 * K), seg: f(K), arc: f(K), v: f(K), asked: f(K), w: f(K), w2: f(K), cap: f(K),
           empty: b(K), pinch: b(K), atEnd: b(K), n1: f(3 * K), n2: f(3 * K), t1: f(3 * K), t2: f(3 * K),
           area1: b(K), area2: b(K), out: f(6 * K), against: b(2 * K), wrong: b(K), bad: b(K), crease: b(K) };
}

function unitAt(a, o) {  // a[o .. o+2] made unit in place (|v| floored at 1e-12, as _unit)
  const l = Math.max(Math.sqrt(a[o] * a[o] + a[o + 1] * a[o + 1] + a[o + 2] * a[o + 2]), 1e-12);
  a[o] /= l; a[o + 1] /= l; a[o + 2] /= l;
}

function ribbonFrames(p, po, K, C, work) {  // ribbon_frames for one strand: work.side, work.normal
  const { t, rad, on, strength, side, normal } = work;
  for (let k = 0; k < K; k++) {
    const o = 3 * k, q = po + o;
    for (let c = 0; c < 3; c++) {
      t[o + c] = k === 0 ? p[q + 3 + c] - p[q + c] : k === K - 1 ? p[q + c] - p[q - 3 + c]
        : 0.5 * (p[q + 3 + c] - p[q - 3 + c]);
      rad[o + c] = p[q + c] - C[c];
    }
    unitAt(t, o); unitAt(rad, o);
    const x = t[o + 1] * rad[o + 2] - t[o + 2] * rad[o + 1], y = t[o + 2] * rad[o] - t[o] * rad[o + 2];
    const z = t[o] * rad[o + 1] - t[o + 1] * rad[o], l = Math.sqrt(x * x + y * y + z * z);
    strength[k] = Math.min(Math.max(l / TANGENT_BLEND, 0), 1);
    const lu = Math.max(l, 1e-12);
    on[o] = x / lu; on[o + 1] = y / lu; on[o + 2] = z / lu;
  }
  // the first point: tangent to the scalp, or a horizontal side for a root heading straight out
  let fx = -t[2], fz = t[0];
  const fl = Math.sqrt(fx * fx + fz * fz);
  if (fl > 1e-9) { fx /= fl; fz /= fl; } else { fx = 1; fz = 0; }
  side[0] = on[0] * strength[0] + fx * (1 - strength[0]);
  side[1] = on[1] * strength[0];
  side[2] = on[2] * strength[0] + fz * (1 - strength[0]);
  unitAt(side, 0);
  for (let k = 1; k < K; k++) {
    const o = 3 * k, q = o - 3;
    const d = side[q] * t[o] + side[q + 1] * t[o + 1] + side[q + 2] * t[o + 2];
    let cx = side[q] - t[o] * d, cy = side[q + 1] - t[o + 1] * d, cz = side[q + 2] - t[o + 2] * d;
    const cl = Math.sqrt(cx * cx + cy * cy + cz * cz);
    if (cl > 1e-9) { cx /= cl; cy /= cl; cz /= cl; } else { cx = side[q]; cy = side[q + 1]; cz = side[q + 2]; }
    const sign = on[o] * cx + on[o + 1] * cy + on[o + 2] * cz < 0 ? -1 : 1, w = strength[k];
    side[o] = on[o] * w * sign + cx * (1 - w);
    side[o + 1] = on[o + 1] * w * sign + cy * (1 - w);
    side[o + 2] = on[o + 2] * w * sign + cz * (1 - w);
    unitAt(side, o);
  }
  let out = 0;
  for (let k = 0; k < K; k++) {
    const o = 3 * k;
    normal[o] = side[o + 1] * t[o + 2] - side[o + 2] * t[o + 1];
    normal[o + 1] = side[o + 2] * t[o] - side[o] * t[o + 2];
    normal[o + 2] = side[o] * t[o + 1] - side[o + 1] * t[o];
    out += normal[o] * rad[o] + normal[o + 1] * rad[o + 1] + normal[o + 2] * rad[o + 2];
  }
  if ((Math.sign(out) || 1) < 0) for (let j = 0; j < 3 * K; j++) { side[j] = -side[j]; normal[j] = -normal[j]; }
}

function cardWidths(across, K, work) {  // card_widths: work.asked -> work.w
  const { seg, asked, cap, empty, w } = work;
  let total = 0;
  for (let k = 0; k < K - 1; k++) total += seg[k];
  const f = Math.min(1, WIDTH_PER_LENGTH * total / Math.max(asked[0], 1e-300));
  for (let k = 0; k < K - 1; k++) {
    const o = 3 * k;
    const turn = Math.hypot(across[o + 3] - across[o], across[o + 4] - across[o + 1], across[o + 5] - across[o + 2]);
    cap[k] = 2 * CURL * seg[k] / Math.max(turn, 1e-12);
    empty[k] = seg[k] <= 1e-9 * Math.max(total, 1e-300) ? 1 : 0;
  }
  for (let k = 0; k < K; k++) {
    const pointCap = Math.min(cap[Math.min(k, K - 2)], cap[Math.max(k - 1, 0)]);
    const lone = (k === K - 1 || empty[k]) && (k === 0 || empty[k - 1]);
    w[k] = lone ? 0 : Math.min(asked[k] * f, pointCap);
  }
}

function triangleNormals(p, po, across, w, K, work) {  // _triangle_normals: work.n1, work.n2
  const { n1, n2 } = work;
  for (let k = 0; k < K - 1; k++) {
    const o = 3 * k, q = po + o, h0 = 0.5 * w[k], h1 = 0.5 * w[k + 1];
    // a = left_k, b = right_k, c = right_k+1, d = left_k+1
    const ax = p[q] - across[o] * h0, ay = p[q + 1] - across[o + 1] * h0, az = p[q + 2] - across[o + 2] * h0;
    const bx = p[q] + across[o] * h0 - ax, by = p[q + 1] + across[o + 1] * h0 - ay, bz = p[q + 2] + across[o + 2] * h0 - az;
    const cx = p[q + 3] + across[o + 3] * h1 - ax, cy = p[q + 4] + across[o + 4] * h1 - ay, cz = p[q + 5] + across[o + 5] * h1 - az;
    const dx = p[q + 3] - across[o + 3] * h1 - ax, dy = p[q + 4] - across[o + 4] * h1 - ay, dz = p[q + 5] - across[o + 5] * h1 - az;
    n1[o] = by * cz - bz * cy; n1[o + 1] = bz * cx - bx * cz; n1[o + 2] = bx * cy - by * cx;
    n2[o] = cy * dz - cz * dy; n2[o + 1] = cz * dx - cx * dz; n2[o + 2] = cx * dy - cy * dx;
  }
}

function folded(K, work) {  // _folded: work.bad (K-1 quads), work.crease (K-2 rows) from the triangle normals
  const { n1, n2, bad, crease } = work;
  for (let k = 0; k < K - 1; k++) {
    const o = 3 * k;
    bad[k] = n1[o] * n2[o] + n1[o + 1] * n2[o + 1] + n1[o + 2] * n2[o + 2] < 0 ? 1 : 0;
  }
  for (let k = 0; k < K - 2; k++) {
    const o = 3 * k;
    let d = 0;
    for (let c = 0; c < 3; c++) d += (n1[o + c] + n2[o + c]) * (n1[o + 3 + c] + n2[o + 3 + c]);
    crease[k] = d < 0 ? 1 : 0;
  }
}

const TOUCH = [[0, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, 1], [1, 1, 1], [1, 0, 1]];  // row, side, triangle

function vertexNormals(facing, K, work) {  // _vertex_normals: work.out (K x 2 x 3), work.against (K x 2)
  const { n1, n2, t1, t2, area1, area2, out, against, wrong } = work, Q = K - 1;
  for (let k = 0; k < Q; k++) {
    const o = 3 * k;
    const l1 = Math.sqrt(n1[o] * n1[o] + n1[o + 1] * n1[o + 1] + n1[o + 2] * n1[o + 2]);
    const l2 = Math.sqrt(n2[o] * n2[o] + n2[o + 1] * n2[o + 1] + n2[o + 2] * n2[o + 2]);
    const u1 = Math.max(l1, 1e-12), u2 = Math.max(l2, 1e-12);
    for (let j = 0; j < 3; j++) { t1[o + j] = n1[o + j] / u1; t2[o + j] = n2[o + j] / u2; }
    area1[k] = l1 > 0.5e-12 ? 1 : 0; area2[k] = l2 > 0.5e-12 ? 1 : 0;
  }
  out.fill(0, 0, 6 * K);
  for (let k = 0; k < Q; k++) {
    for (let j = 0; j < 3; j++) {
      const q = t1[3 * k + j] + t2[3 * k + j];
      out[6 * k + j] += q; out[6 * k + 3 + j] += q; out[6 * (k + 1) + j] += q; out[6 * (k + 1) + 3 + j] += q;
    }
  }
  for (let pass = 0; pass <= NORMAL_PASSES; pass++) {
    against.fill(0, 0, 2 * K);
    let any = false;
    for (const [row, side, i] of TOUCH) {
      const tri = i ? t2 : t1, area = i ? area2 : area1;
      for (let k = 0; k < Q; k++) {
        const o = 6 * (k + row) + 3 * side;
        wrong[k] = area[k] && out[o] * tri[3 * k] + out[o + 1] * tri[3 * k + 1] + out[o + 2] * tri[3 * k + 2] <= 0 ? 1 : 0;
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
  for (let k = 0; k < K; k++) {
    for (let side = 0; side < 2; side++) {
      const o = 6 * k + 3 * side, n = Math.sqrt(out[o] * out[o] + out[o + 1] * out[o + 1] + out[o + 2] * out[o + 2]);
      for (let j = 0; j < 3; j++) out[o + j] = n > 1e-9 ? out[o + j] / n : facing[3 * k + j];
    }
  }
}

function halvings(p, q, across, o, w0, w1) {  // _halvings for the folded quad from point q (across at o)
  const a = [across[o] * w0, across[o + 1] * w0, across[o + 2] * w0];
  const b = [across[o + 3] * w1, across[o + 4] * w1, across[o + 5] * w1];
  const e = [p[q + 3] - p[q], p[q + 4] - p[q + 1], p[q + 5] - p[q + 2]];
  const cross = (u, v) => [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]];
  const dot = (u, v) => u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
  const A = cross(a, e), B = cross(b, e), C = cross(a, b).map((c) => 0.5 * c);
  const ab = dot(A, B), lin = dot(C, B) - dot(C, A), cc = dot(C, C);
  for (let m = 1; m <= FOLD_PASSES; m++) {
    const s = 0.5 ** m;
    if (ab + s * lin - s * s * cc >= 0) return m;
  }
  return FOLD_PASSES;
}

function foldFree(p, po, across, facing, K, floor, work) {  // _fold_free for one strand: work.w, work.out
  const { w, w2, pinch, against, bad, crease } = work;
  for (let k = 0; k < K; k++) if (w[k] < floor) w[k] = 0;
  for (let pass = 0; pass <= FOLD_PASSES; pass++) {
    triangleNormals(p, po, across, w, K, work);
    vertexNormals(facing, K, work);
    folded(K, work);
    let trouble = false;
    for (let k = 0; k < K; k++) {
      pinch[k] = (against[2 * k] || against[2 * k + 1] || (k >= 1 && k < K - 1 && crease[k - 1])) && w[k] > 0 ? 1 : 0;
      if (pinch[k] || (k < K - 1 && bad[k])) trouble = true;
    }
    if (!trouble || pass === FOLD_PASSES) break;
    for (let k = 0; k < K; k++) w2[k] = 1;
    for (let k = 0; k < K - 1; k++) {
      if (!bad[k]) continue;
      const scale = 0.5 ** halvings(p, po + 3 * k, across, 3 * k, w[k], w[k + 1]);
      w2[k] = Math.min(w2[k], scale); w2[k + 1] = Math.min(w2[k + 1], scale);
    }
    for (let k = 0; k < K; k++) {
      w[k] *= w2[k];
      if (pinch[k] || w[k] < floor) w[k] = 0;
    }
  }
}

export function hairCards(x, S, P, C, R, cards, minLength) {
  // the real strands (longer than minLength), resampled when cards.segments is set: [array, offset]
  const strands = [];
  for (let s = 0; s < S; s++) {
    let total = 0;
    for (let k = 0, o = s * P * 3; k < P - 1; k++, o += 3) {
      total += Math.hypot(x[o + 3] - x[o], x[o + 4] - x[o + 1], x[o + 5] - x[o + 2]);
    }
    if (total >= minLength * R) {
      strands.push(cards.segments ? [resampleArclength(x.subarray(s * P * 3, (s + 1) * P * 3), cards.segments + 1), 0]
        : [x, s * P * 3]);
    }
  }
  const n = strands.length, K = cards.segments ? cards.segments + 1 : P;
  const work = scratch(K), { seg, arc, v, asked, side, normal, minus, w, out } = work;
  const arcLength = (p, po) => {  // seg, arc and v of a strand; returns its length
    arc[0] = 0;
    for (let k = 0; k < K - 1; k++) {
      const o = po + 3 * k;
      seg[k] = Math.hypot(p[o + 3] - p[o], p[o + 4] - p[o + 1], p[o + 5] - p[o + 2]);
      arc[k + 1] = arc[k] + seg[k];
    }
    for (let k = 0; k < K; k++) v[k] = arc[k] / Math.max(arc[K - 1], 1e-12);
    return arc[K - 1];
  };
  let longest = 1e-12;
  if (cards.v_scale === "longest") for (const [p, po] of strands) longest = Math.max(longest, arcLength(p, po));
  const R2 = cards.crossed ? 2 : 1, V = R2 * n * K * 2, F = R2 * n * (K - 1);
  const pos = new Float32Array(3 * V), nrm = new Float32Array(3 * V), uv = new Float32Array(2 * V);
  const quads = new Array(F), triangles = new Uint32Array(6 * F);
  // the crossed ribbons come after all the first ones, as in Python
  for (let ribbon = 0; ribbon < R2; ribbon++) {
    for (let s = 0; s < n; s++) {
      const [p, po] = strands[s];
      ribbonFrames(p, po, K, C, work);
      arcLength(p, po);
      for (let j = 0; j < 3 * K; j++) minus[j] = -side[j];
      const across = ribbon ? normal : side, facing = ribbon ? minus : normal;
      for (let k = 0; k < K; k++) asked[k] = cards.width * R * taper(v[k], cards.profile, cards.tip);
      cardWidths(across, K, work);
      // a hairpin (the two ends span opposite ways about the segment) is pinched at its narrower end
      const { pinch, atEnd } = work;
      for (let k = 0; k < K - 1; k++) {
        const o = 3 * k, q = po + o;
        const ex = p[q + 3] - p[q], ey = p[q + 4] - p[q + 1], ez = p[q + 5] - p[q + 2];
        const a0 = across[o + 1] * ez - across[o + 2] * ey, a1 = across[o + 2] * ex - across[o] * ez;
        const a2 = across[o] * ey - across[o + 1] * ex;
        const b0 = across[o + 4] * ez - across[o + 5] * ey, b1 = across[o + 5] * ex - across[o + 3] * ez;
        const b2 = across[o + 3] * ey - across[o + 4] * ex;
        pinch[k] = a0 * b0 + a1 * b1 + a2 * b2 < 0 ? 1 : 0;
        atEnd[k] = w[k + 1] <= w[k] ? 1 : 0;
      }
      for (let k = 0; k < K - 1; k++) if (pinch[k] && atEnd[k]) w[k + 1] = 0;
      for (let k = 0; k < K - 1; k++) if (pinch[k] && !atEnd[k]) w[k] = 0;
      foldFree(p, po, across, facing, K, MIN_WIDTH * R, work);
      const base = (ribbon * n + s) * K * 2;
      for (let k = 0; k < K; k++) {
        const tv = cards.v_scale === "longest" ? arc[k] / longest : v[k];
        for (let sd = 0; sd < 2; sd++) {
          const vtx = base + 2 * k + sd, h = (sd ? 0.5 : -0.5) * w[k];
          for (let c = 0; c < 3; c++) {
            pos[3 * vtx + c] = p[po + 3 * k + c] + across[3 * k + c] * h;
            nrm[3 * vtx + c] = out[6 * k + 3 * sd + c];
          }
          uv[2 * vtx] = sd; uv[2 * vtx + 1] = tv;
        }
      }
      for (let k = 0; k < K - 1; k++) {
        const j = base + 2 * k, f = (ribbon * n + s) * (K - 1) + k;
        quads[f] = [j, j + 1, j + 3, j + 2];
        triangles[6 * f] = j; triangles[6 * f + 1] = j + 1; triangles[6 * f + 2] = j + 3;
        triangles[6 * f + 3] = j; triangles[6 * f + 4] = j + 3; triangles[6 * f + 5] = j + 2;
      }
    }
  }
  return { positions: pos, normals: nrm, uv, quads, triangles };
}
