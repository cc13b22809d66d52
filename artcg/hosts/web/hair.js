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

export const REFINE = 4;  // scalp_repair.REFINE: each segment split in this many pieces for the repair

export function pushOutside(src, S, P, C, R, margin, smooth, refine = REFINE) {
  // push_outside: the repair on every strand's segments split in `refine` pieces, then each strand's P
  // points put back on its repaired curve at the arc-length fractions they had (those left alone: as they were)
  if (refine === 1 || P < 2) return repairStrands(src, S, P, C, R, margin, smooth);
  const F = 3 * (refine * (P - 1) + 1), fine = new Float64Array(S * F);
  for (let s = 0; s < S; s++) {
    const o = s * P * 3, f = s * F;
    for (let k = 0; k < P - 1; k++) {
      for (let j = 0; j < refine; j++) {
        const t = j / refine, q = f + 3 * (k * refine + j);
        for (let c = 0; c < 3; c++) fine[q + c] = src[o + 3 * k + c] + t * (src[o + 3 * k + 3 + c] - src[o + 3 * k + c]);
      }
    }
    for (let c = 0; c < 3; c++) fine[f + F - 3 + c] = src[o + 3 * (P - 1) + c];
  }
  const { strands: y, report } = repairStrands(fine, S, F / 3, C, R, margin, smooth);
  const out = Float64Array.from(src), K = F / 3, cum = new Float64Array(K), own = new Float64Array(P);
  for (let s = 0; s < S; s++) {
    const o = s * P * 3, f = s * F;
    let moved = false;
    for (let j = 0; j < F && !moved; j++) moved = y[f + j] !== fine[f + j];
    for (let j = 0; j < 3 * P && moved; j++) moved = Number.isFinite(src[o + j]);  // (a broken decode: as it came)
    if (!moved) continue;
    own[0] = 0;  // children.arc_parameter of the strand
    for (let k = 1; k < P; k++) {
      const q = o + 3 * k;
      own[k] = own[k - 1] + Math.hypot(src[q] - src[q - 3], src[q + 1] - src[q - 2], src[q + 2] - src[q - 1]);
    }
    cum[0] = 0;  // at_fractions on the repaired curve
    for (let j = 1; j < K; j++) {
      const q = f + 3 * j;
      cum[j] = cum[j - 1] + Math.hypot(y[q] - y[q - 3], y[q + 1] - y[q - 2], y[q + 2] - y[q - 1]);
    }
    const total = own[P - 1];
    for (let k = 0; k < P; k++) {
      const want = (total > 0 ? own[k] / total : k / (P - 1)) * cum[K - 1];
      let j = 0;
      while (j + 1 < K && cum[j + 1] <= want) j++;
      j = Math.min(j, K - 2);
      const lo = cum[j], hi = cum[j + 1];
      const t = Math.min(Math.max(hi > lo ? (want - lo) / (hi - lo) : 0, 0), 1), q = f + 3 * j;
      for (let c = 0; c < 3; c++) out[o + 3 * k + c] = y[q + c] + t * (y[q + 3 + c] - y[q + c]);
      raiseAt(out, o + 3 * k, C, R, margin * R);  // (a hair under the surface between two samples of a piece)
    }
  }
  return { strands: out, report };
}

function repairStrands(src, S, P, C, R, margin, smooth) {  // the repair of push_outside on the strands as given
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

function resampleArclength(p, k, length = 1) {  // resample_arclength for one strand (flat K x 3 in, flat k x 3 out)
  const P = p.length / 3, seg = [], cum = [0];
  for (let j = 0; j < P - 1; j++) {
    seg.push(Math.hypot(p[3 * j + 3] - p[3 * j], p[3 * j + 4] - p[3 * j + 1], p[3 * j + 5] - p[3 * j + 2]));
    cum.push(cum[j] + seg[j]);
  }
  const total = Math.max(cum[P - 1], 1e-12), out = new Float64Array(3 * k);
  for (let i = 0; i < k; i++) {
    const target = (k === 1 ? 0 : i / (k - 1)) * length * total;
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
  const strands = [], real = new Uint8Array(S);
  for (let s = 0; s < S; s++) {
    let total = 0;
    for (let k = 0, o = s * P * 3; k < P - 1; k++, o += 3) {
      total += Math.hypot(x[o + 3] - x[o], x[o + 4] - x[o + 1], x[o + 5] - x[o + 2]);
    }
    real[s] = total >= minLength * R ? 1 : 0;
    if (real[s]) {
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
  // the texture island (cards.island: [u0, v0, u1, v1], or cards.islands: one per input strand S) and, with
  // cards.root_shade, vertex colours (times cards.shade) and tangents
  const shade = cards.root_shade, layerShade = cards.shade ?? 1, rootWidth = cards.root_width ?? 1;
  const islandOf = [];
  for (let s = 0; s < S; s++) if (real[s]) islandOf.push(cards.islands ? cards.islands[s] : cards.island || [0, 0, 1, 1]);
  const col = shade === undefined || shade === null ? null : new Float32Array(4 * V);
  const tan = col ? new Float32Array(4 * V) : null;
  const quads = new Array(F), triangles = new Uint32Array(6 * F);
  // the crossed ribbons come after all the first ones, as in Python
  for (let ribbon = 0; ribbon < R2; ribbon++) {
    for (let s = 0; s < n; s++) {
      const [p, po] = strands[s];
      ribbonFrames(p, po, K, C, work);
      arcLength(p, po);
      for (let j = 0; j < 3 * K; j++) minus[j] = -side[j];
      const across = ribbon ? normal : side, facing = ribbon ? minus : normal;
      for (let k = 0; k < K; k++) {
        asked[k] = cards.width * R * taper(v[k], cards.profile, cards.tip);
        if (rootWidth !== 1) asked[k] *= rootRamp(v[k], rootWidth);
      }
      const [u0, v0, u1, v1] = islandOf[s];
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
          uv[2 * vtx] = sd ? u1 : u0; uv[2 * vtx + 1] = v0 + (v1 - v0) * tv;
          if (col) {  // _shade_and_tangents
            const x = Math.min(Math.max(v[k] / ROOT_FADE, 0), 1);
            let grey = shade + (1 - shade) * x * x * (3 - 2 * x);
            if (layerShade !== 1) grey = Math.fround(grey) * Math.fround(layerShade);  // (float32, as Python)
            col[4 * vtx] = col[4 * vtx + 1] = col[4 * vtx + 2] = grey; col[4 * vtx + 3] = 1;
            const t = work.t, o = 3 * k, nx = nrm[3 * vtx], ny = nrm[3 * vtx + 1], nz = nrm[3 * vtx + 2];
            const d = t[o] * nx + t[o + 1] * ny + t[o + 2] * nz;
            let tx = t[o] - d * nx, ty = t[o + 1] - d * ny, tz = t[o + 2] - d * nz;
            const l = Math.sqrt(tx * tx + ty * ty + tz * tz);
            if (l > 1e-6) { tx /= l; ty /= l; tz /= l; } else {
              const ax = Math.abs(nx) < 0.9 ? [1, 0, 0] : [0, 1, 0];
              tx = ny * ax[2] - nz * ax[1]; ty = nz * ax[0] - nx * ax[2]; tz = nx * ax[1] - ny * ax[0];
              const m = Math.max(Math.sqrt(tx * tx + ty * ty + tz * tz), 1e-12); tx /= m; ty /= m; tz /= m;
            }
            tan[4 * vtx] = tx; tan[4 * vtx + 1] = ty; tan[4 * vtx + 2] = tz; tan[4 * vtx + 3] = 1;
          }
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
  return { positions: pos, normals: nrm, uv, quads, triangles, colors: col, tangents: tan };
}

const ROOT_FADE = 0.4, ROOT_RAMP = 0.12;  // cards.ROOT_FADE, cards.ROOT_RAMP

function rootRamp(v, rootWidth) {  // cards.root_ramp
  const x = Math.min(Math.max(v / ROOT_RAMP, 0), 1);
  return rootWidth + (1 - rootWidth) * x * x * (3 - 2 * x);
}

// ---- artcg.geometry.material.ISLANDS: the atlas islands (u0, v0, u1, v1)
const ATLAS = 1024, GUTTER = 4;
const island = (x0, x1) => [(x0 + GUTTER) / ATLAS, 0, (x1 - GUTTER) / ATLAS, 1];
export const ISLANDS = { cap: island(0, 256), clump: island(256, 512), clump2: island(512, 768),
                         sparse: island(768, 896), flyaway: island(896, 1024) };

// ---- artcg.geometry.cap on the scalp sphere: the base cap's grid, its alpha per hairstyle, its quads
const CAP_FULL_ROWS = 40, CAP_FULL_COLUMNS = 64, CAP_POLAR = 130.0, CAP_GROW = 2, CAP_SOFT = 2;
const CAP_MIN_ALPHA = 0.02, CAP_SHADE = 0.7;

export function capGrid(C, R, offset, coarse = 1) {  // cap_grid(Scalp(C, R), offset, coarse): vertices, normals, ...
  const CAP_ROWS = Math.floor(CAP_FULL_ROWS / coarse), CAP_COLUMNS = Math.floor(CAP_FULL_COLUMNS / coarse);
  const W = CAP_COLUMNS + 1, V = CAP_ROWS * W;
  const vertices = new Float64Array(3 * V), normals = new Float64Array(3 * V), tangents = new Float64Array(3 * V);
  const uv = new Float64Array(2 * V), dirs = new Float64Array(3 * V);
  for (let i = 0; i < CAP_ROWS; i++) for (let j = 0; j < W; j++) {
    const t = CAP_POLAR * Math.PI / 180 * (i + 0.5) / CAP_ROWS, p = (-180 + 360 * j / CAP_COLUMNS) * Math.PI / 180;
    const q = i * W + j, d = [Math.sin(t) * Math.sin(p), Math.cos(t), Math.sin(t) * Math.cos(p)];
    for (let c = 0; c < 3; c++) { dirs[3 * q + c] = d[c]; vertices[3 * q + c] = C[c] + R * d[c] + offset * R * d[c]; }
    uv[2 * q] = j / (W - 1); uv[2 * q + 1] = i / (CAP_ROWS - 1);
  }
  const quads = [];
  for (let m = 0; m < CAP_COLUMNS / 2 - 1; m++) quads.push([m, m + 1, CAP_COLUMNS - 2 - m, CAP_COLUMNS - 1 - m]);
  for (let i = 0; i < CAP_ROWS - 1; i++) for (let j = 0; j < CAP_COLUMNS; j++) {
    const a = i * W + j;
    quads.push([a, a + W, a + W + 1, a + 1]);
  }
  const vn = new Float64Array(3 * V), P3 = (k, c) => vertices[3 * k + c];
  for (const [a, b, c2, d] of quads) {
    const e = (x, y) => [P3(y, 0) - P3(x, 0), P3(y, 1) - P3(x, 1), P3(y, 2) - P3(x, 2)];
    const cr = (u, w) => [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
    const f1 = cr(e(a, b), e(a, d)), f2 = cr(e(c2, d), e(c2, b));
    for (const k of [a, b, c2, d]) for (let c = 0; c < 3; c++) vn[3 * k + c] += f1[c] + f2[c];
  }
  for (let k = 0; k < V; k++) {
    const o = 3 * k;
    if (vn[o] * dirs[o] + vn[o + 1] * dirs[o + 1] + vn[o + 2] * dirs[o + 2] <= 0) for (let c = 0; c < 3; c++) vn[o + c] = dirs[o + c];
    const l = Math.hypot(vn[o], vn[o + 1], vn[o + 2]);
    for (let c = 0; c < 3; c++) normals[o + c] = vn[o + c] / l;
    const dy = dirs[o + 1];
    let down = [dy * dirs[o], -(1 - dy * dy), dy * dirs[o + 2]];
    const dd = down[0] * normals[o] + down[1] * normals[o + 1] + down[2] * normals[o + 2];
    down = down.map((x, c) => x - dd * normals[o + c]);
    const dl = Math.hypot(...down);
    if (dl > 1e-6) down = down.map((x) => x / Math.max(dl, 1e-12));
    else {  // n x +Z
      const sx = normals[o + 1], sy = -normals[o], sl = Math.max(Math.hypot(sx, sy), 1e-12);
      down = [sx / sl, sy / sl, 0];
    }
    for (let c = 0; c < 3; c++) tangents[o + c] = down[c];
  }
  // (CapGrid.grow, .soft: as many fewer steps on a coarser grid, numpy's round: halves to even)
  return { vertices, normals, tangents, uv, quads, rows: CAP_ROWS, columns: CAP_COLUMNS,
           grow: Math.max(1, rintEven(CAP_GROW / coarse)), soft: Math.max(1, rintEven(CAP_SOFT / coarse)) };
}

const rintEven = (x) => {  // numpy's rint: halves to even
  const f = Math.floor(x), r = x - f;
  return r > 0.5 ? f + 1 : r < 0.5 ? f : (f % 2 === 0 ? f : f + 1);
};

function capBox(a, rows, cols, max) {  // cap._box
  const v = new Float64Array(rows * cols), out = new Float64Array(rows * cols);
  for (let i = 0; i < rows; i++) for (let j = 0; j < cols; j++) {
    const u = a[Math.max(i - 1, 0) * cols + j], m = a[i * cols + j], d = a[Math.min(i + 1, rows - 1) * cols + j];
    v[i * cols + j] = max ? Math.max(Math.max(u, m), d) : (u + m + d) / 3;
  }
  for (let i = 0; i < rows; i++) for (let j = 0; j < cols; j++) {
    const l = v[i * cols + (j + cols - 1) % cols], m = v[i * cols + j], r = v[i * cols + (j + 1) % cols];
    out[i * cols + j] = max ? Math.max(Math.max(l, m), r) : (l + m + r) / 3;
  }
  return out;
}

export function capAlpha(grid, x, S, P, C, real) {  // cap_alpha
  const rows = grid.rows, cols = grid.columns;
  let mark = new Float64Array(rows * cols);
  for (let s = 0; s < S; s++) {
    if (!real[s]) continue;
    const o = s * P * 3, px = x[o] - C[0], py = x[o + 1] - C[1], pz = x[o + 2] - C[2];  // the root
    const n = Math.max(Math.sqrt(px * px + py * py + pz * pz), 1e-12);
    const theta = Math.acos(Math.min(Math.max(py / n, -1), 1)) * 180 / Math.PI, phi = Math.atan2(px, pz) * 180 / Math.PI;
    const i = rintEven(theta / CAP_POLAR * rows - 0.5), j = ((rintEven((phi + 180) / 360 * cols) % cols) + cols) % cols;
    if (i >= 0 && i < rows) mark[i * cols + j] = 1;
  }
  for (let g = 0; g < grid.grow; g++) mark = capBox(mark, rows, cols, true);
  for (let g = 0; g < grid.grow; g++) mark = capBox(mark.map((a) => 1 - a), rows, cols, true).map((a) => 1 - a);
  for (let g = 0; g < grid.soft; g++) mark = capBox(mark, rows, cols, false);
  const W = cols + 1, alpha = new Float64Array(rows * W);
  for (let i = 0; i < rows; i++) for (let j = 0; j < W; j++) alpha[i * W + j] = Math.min(Math.max(2 * mark[i * cols + j % cols], 0), 1);
  return alpha;
}

// ---- artcg.geometry.children.blend_children and artcg.geometry.layers.layer_cards. The children's places
// and islands (layers.card_plan, fixed per scalp and level of detail) come from Python: the page's meta.json
// (artcg serve) or the parity test, so there is one placement and this ports only the per-hairstyle blend.

function hasHair(x, S, P, R, minLength) {  // children.has_hair
  const real = new Uint8Array(S);
  for (let s = 0; s < S; s++) {
    let total = 0;
    for (let k = 0, o = s * P * 3; k < P - 1; k++, o += 3) total += Math.hypot(x[o + 3] - x[o], x[o + 4] - x[o + 1], x[o + 5] - x[o + 2]);
    real[s] = total >= minLength * R ? 1 : 0;
  }
  return real;
}

function arcParameter(y, P, t) {  // children.arc_parameter for one strand y (P x 3) into t (P)
  let total = 0;
  t[0] = 0;
  for (let k = 0; k < P - 1; k++) {
    total += Math.hypot(y[3 * k + 3] - y[3 * k], y[3 * k + 4] - y[3 * k + 1], y[3 * k + 5] - y[3 * k + 2]);
    t[k + 1] = total;
  }
  for (let k = 0; k < P; k++) t[k] = total > 0 ? t[k] / total : P > 1 ? k / (P - 1) : 0;
}

const PARTING = [0.5, 1.0];  // children.PARTING, scalp radii

export function blendChildren(x, P, C, R, nb, w, clump, out, o0) {
  // children.blend_children for one child: guides nb[0..2] with weights w[0..2], into out from o0 (P x 3)
  let mx = 0, my = 0, mz = 0, dist = 0;
  for (let j = 0; j < 3; j++) {
    const o = nb[j] * P * 3, rx = x[o] - C[0], ry = x[o + 1] - C[1], rz = x[o + 2] - C[2];
    mx += w[j] * rx; my += w[j] * ry; mz += w[j] * rz; dist += w[j] * Math.hypot(rx, ry, rz);
  }
  const f = dist / Math.max(Math.hypot(mx, my, mz), 1e-300), root = [C[0] + mx * f, C[1] + my * f, C[2] + mz * f];
  let g = 0;  // the own guide: the neighbour of largest weight (the first of equals, as argmax)
  for (let j = 1; j < 3; j++) if (w[j] > w[g]) g = j;
  const lent = [0, 0, 0], go = nb[g] * P * 3;  // the partings: weights fade as a guide's shape departs from g's
  for (let j = 0; j < 3; j++) {
    const o = nb[j] * P * 3;
    let apart = 0;
    for (let k = 0; k < P; k++) {
      const e0 = (x[o + 3 * k] - x[o]) - (x[go + 3 * k] - x[go]), e1 = (x[o + 3 * k + 1] - x[o + 1]) - (x[go + 3 * k + 1] - x[go + 1]);
      const e2 = (x[o + 3 * k + 2] - x[o + 2]) - (x[go + 3 * k + 2] - x[go + 2]);
      apart = Math.max(apart, Math.sqrt(e0 * e0 + e1 * e1 + e2 * e2));
    }
    const a = Math.min(Math.max((apart - PARTING[0] * R) / ((PARTING[1] - PARTING[0]) * R), 0), 1);
    lent[j] = w[j] * (1 - a * a * (3 - 2 * a));
  }
  const total = lent[0] + lent[1] + lent[2];
  for (let k = 0; k < P; k++) for (let c = 0; c < 3; c++) {
    let v = 0;
    for (let j = 0; j < 3; j++) { const o = nb[j] * P * 3; v += lent[j] / total * (x[o + 3 * k + c] - x[o + c]); }
    out[o0 + 3 * k + c] = root[c] + v;
  }
  if (clump > 0) {
    const y = out.subarray(o0, o0 + 3 * P), t = new Float64Array(P);
    arcParameter(y, P, t);
    for (let k = 0; k < P; k++) for (let c = 0; c < 3; c++) y[3 * k + c] += clump * t[k] * (x[go + 3 * k + c] - y[3 * k + c]);
  }
}

function layerStrands(x, S, P, C, R, plan, real) {  // layers.layer_strands: [flat strands, n, k, islands (n)]
  const parts = [], islands = [];
  if (plan.guides) for (let s = 0; s < S; s++) if (real[s]) { parts.push(x.subarray(s * P * 3, (s + 1) * P * 3)); islands.push(plan.guide_island[s]); }
  const N = plan.child_island.length;
  for (let i = 0; i < N; i++) {
    const nb = plan.neighbours.slice(3 * i, 3 * i + 3);
    if (!(real[nb[0]] && real[nb[1]] && real[nb[2]])) continue;
    const y = new Float64Array(3 * P);
    blendChildren(x, P, C, R, nb, plan.weights.slice(3 * i, 3 * i + 3), plan.clump, y, 0);
    parts.push(y); islands.push(plan.child_island[i]);
  }
  const k = plan.segments ? plan.segments + 1 : P, resample = plan.length < 1 || k !== P;
  const out = new Float64Array(parts.length * 3 * k);
  parts.forEach((p, i) => out.set(resample ? resampleArclength(p, k, plan.length) : p, i * 3 * k));
  if (plan.reach > 0 && k > 1) {  // the last point on along the last segment by reach x the strand's length
    for (let i = 0; i < parts.length; i++) {
      const o = i * 3 * k, e = o + 3 * (k - 1);
      let length = 0;
      for (let j = 0; j < k - 1; j++) {
        const q = o + 3 * j;
        length += Math.sqrt((out[q + 3] - out[q]) ** 2 + (out[q + 4] - out[q + 1]) ** 2 + (out[q + 5] - out[q + 2]) ** 2);
      }
      const lx = out[e] - out[e - 3], ly = out[e + 1] - out[e - 2], lz = out[e + 2] - out[e - 1];
      const f = plan.reach * length / Math.max(Math.sqrt(lx * lx + ly * ly + lz * lz), 1e-300);
      out[e] += f * lx; out[e + 1] += f * ly; out[e + 2] += f * lz;
    }
  }
  return [out, parts.length, k, islands];
}

export function concatCards(parts) {  // cards.concatenate
  let V = 0, F = 0;
  for (const c of parts) { V += c.positions.length / 3; F += c.quads.length; }
  const pos = new Float32Array(3 * V), nrm = new Float32Array(3 * V), uv = new Float32Array(2 * V);
  const col = new Float32Array(4 * V), tan = new Float32Array(4 * V), quads = [], triangles = new Uint32Array(6 * F);
  let v0 = 0, f0 = 0;
  for (const c of parts) {
    pos.set(c.positions, 3 * v0); nrm.set(c.normals, 3 * v0); uv.set(c.uv, 2 * v0);
    if (c.colors) col.set(c.colors, 4 * v0);
    if (c.tangents) tan.set(c.tangents, 4 * v0);
    for (const q of c.quads) quads.push(q.map((j) => j + v0));
    for (let i = 0; i < c.triangles.length; i++) triangles[6 * f0 + i] = c.triangles[i] + v0;
    v0 += c.positions.length / 3; f0 += c.quads.length;
  }
  return { positions: pos, normals: nrm, uv, quads, triangles, colors: col, tangents: tan };
}

export function layerCards(x, S, P, C, R, cards, minLength, plans) {  // layers.layer_cards: one card set per layer
  const real = hasHair(x, S, P, R, minLength), out = [];
  for (const plan of plans) {
    const [s, n, k, isl] = layerStrands(x, S, P, C, R, plan, real);
    for (let i = 0; i < n; i++) {  // tuck_roots
      const o = i * k * 3, dx = s[o] - C[0], dy = s[o + 1] - C[1], dz = s[o + 2] - C[2];
      const f = cards.tuck * R / Math.max(Math.hypot(dx, dy, dz), 1e-300);
      if (cards.tuck > 0) { s[o] -= f * dx; s[o + 1] -= f * dy; s[o + 2] -= f * dz; }
    }
    const islands = isl.map((j) => ISLANDS[plan.islands[j]]);
    out.push(hairCards(s, n, k, C, R, { ...cards, width: plan.width, segments: 0, islands, shade: plan.shade }, 0));
  }
  return out;
}

function capCards(x, S, P, C, R, cards, minLength, grid) {  // cap.cap_cards of cap.cap_alpha
  const real = hasHair(x, S, P, R, minLength);
  const alpha = capAlpha(grid, x, S, P, C, real);
  const keep = grid.quads.filter((q) => q.some((k) => alpha[k] >= CAP_MIN_ALPHA));
  const used = new Int32Array(alpha.length).fill(-1);
  for (const q of keep) for (const k of q) used[k] = 0;
  let m = 0;
  for (let k = 0; k < used.length; k++) if (used[k] === 0) used[k] = m++;
  const pos = new Float32Array(3 * m), nrm = new Float32Array(3 * m), uv = new Float32Array(2 * m);
  const col = new Float32Array(4 * m), tan = new Float32Array(4 * m);
  const [u0, v0, u1, v1] = ISLANDS.cap;
  for (let k = 0; k < used.length; k++) {
    const o = used[k];
    if (o < 0) continue;
    for (let d = 0; d < 3; d++) {
      pos[3 * o + d] = grid.vertices[3 * k + d]; nrm[3 * o + d] = grid.normals[3 * k + d];
      tan[4 * o + d] = grid.tangents[3 * k + d]; col[4 * o + d] = CAP_SHADE;
    }
    tan[4 * o + 3] = 1; col[4 * o + 3] = alpha[k];
    uv[2 * o] = u0 + (u1 - u0) * grid.uv[2 * k]; uv[2 * o + 1] = v0 + (v1 - v0) * grid.uv[2 * k + 1];
  }
  const quads = keep.map((q) => q.map((k) => used[k])), triangles = new Uint32Array(6 * quads.length);
  quads.forEach(([a, b, c, d], f) => triangles.set([a, b, c, a, c, d], 6 * f));
  return { positions: pos, normals: nrm, uv, quads, triangles, colors: col, tangents: tan };
}

// Generator.card_mesh(x, lod) on the sphere: each layer's cards (plans: Generator.card_plan(lod) as_json, one
// per layer), then the base cap (cards.cap; grid: capGrid at the level's cards.lods[lod].cap, or made here)
export function cardMesh(x, S, P, C, R, cards, minLength, plans, grid, lod = 0) {
  const parts = layerCards(x, S, P, C, R, cards, minLength, plans);
  if (cards.cap) {
    grid ??= capGrid(C, R, cards.cap_offset, cards.lods[lod].cap);
    const cap = capCards(x, S, P, C, R, cards, minLength, grid);
    parts.push(cap);
  }
  const out = concatCards(parts);
  out.capQuads = cards.cap ? parts[parts.length - 1].quads.length : 0;
  return out;
}
