"""Plausibility of the whole map: ../shared/fidelity.md, "Plausibility of the whole map".

Measured on a decoder's own output, as a host gets it (an :class:`artcg.runtime.decoder.Runtime`:
``decoder.onnx`` run by onnxruntime; raw strands, before scalp repair), at two kinds of latent point:
the n x n grid over the manifold window (``window.grid(n)``) and t = 0.25, 0.5, 0.75 on the straight
latent line between every pair of training styles. The reference is the training set: the real
training strands decoded at the training latents (the decoder's ``training_latent``).

    from artcg.model.plausibility import map_plausibility
    figures = map_plausibility(Runtime("runs/rbf/decoder.onnx"))["summary"]

Definitions (lengths in scalp radii r):

* a root's **neighbourhood**: the root and its 8 nearest roots (Euclidean, on the root grid), and
  any root tied with the 8th nearest (the grid is symmetric: see :func:`neighbourhoods`);
* **length** of a strand: the sum of its segment lengths; **rise**: the largest height of any of its
  points above its own root (its first point) along +Y, so never below 0;
* **real**: length > 0. A float32 decoder returns a collapsed strand with a length of rounding
  noise, so lengths up to :data:`REAL` r (the export's parity limit, 1e-4 r: within it a length
  *is* 0 for this decoder) count as 0;
* **overshooting strand**: a real strand longer than the longest real reference strand of its
  root's neighbourhood by more than 0.1 r, or rising higher than the highest rise of those by more
  than 0.1 r (a neighbourhood without real reference strands bounds both by 0);
* **out of envelope**: a real strand with one of its points farther than max(0.2 r, 0.25 x its
  length) from every point of its root's envelope: the real reference strands of the root's
  neighbourhood; for every pair of real reference strands at the root itself their blends at
  w = 0.25, 0.5, 0.75, as world points ((1 - w) a + w b) and as segment-wise slerp of the segment
  directions with linearly blended segment lengths (from the blended first point); every envelope
  strand densified to 4 points per segment (t = 0, 1/4, 1/2, 3/4 of each, and the tip). The
  strand's own points are its P points. A root without real reference strands has an empty
  envelope: every real strand there is out of it.

Figures (:func:`summary`): the fraction of grid cells holding at least one overshooting strand
(also among the cells of likelihood >= 0.8); the fraction of real strands that overshoot (grid,
and blends); the fraction of real strands out of envelope per cell, its mean and 90th percentile
over the cells (cells without a real strand left out). The same are given for the blends and for
the grid beyond the window (1.5 x its extent around its centre).

numpy and scipy only (a KD-tree per root for the envelope), no torch: any host can measure.
"""

from __future__ import annotations

import itertools
import time

import numpy as np
from scipy.spatial import cKDTree

NEIGHBOURS = 9                 # a root and its 8 nearest roots
OVERSHOOT = 0.1                # r: longer or higher than the neighbourhood's reference by more than this
ENVELOPE_MIN = 0.2             # r: a point farther than max(ENVELOPE_MIN r, ENVELOPE_SHARE x length) ...
ENVELOPE_SHARE = 0.25          # ... from every envelope point is out of the envelope
BLEND_WEIGHTS = (0.25, 0.5, 0.75)   # envelope blends of two reference strands at a root
LINE_STEPS = (0.25, 0.5, 0.75)      # latent points on the line between two training styles
DENSIFY = 4                    # envelope points per segment
TIE = 1e-4                     # roots this much (x the scalp's size) farther than the 8th nearest tie with it
REAL = 1e-4                    # r: decoded lengths up to this are 0 (float32 rounding; the export's parity limit)
GRID = 16
HIGH_LIKELIHOOD = 0.8
BEYOND = 1.5                   # the grid beyond the window: this times its extent around its centre


# ---------------------------------------------------------------- definitions


def strand_lengths(strands):
    """(...,) the sum of the segment lengths of strands (..., P, 3)."""
    s = np.asarray(strands, np.float64)
    return np.linalg.norm(np.diff(s, axis=-2), axis=-1).sum(-1)


def strand_rises(strands):
    """(...,) the largest height of any point above the strand's first point along +Y (>= 0)."""
    y = np.asarray(strands, np.float64)[..., 1]
    return (y - y[..., :1]).max(-1)


def real_strands(strands, radius, real=REAL):
    """(...,) bool: strands (..., P, 3) of length > ``real`` scalp radii."""
    return strand_lengths(strands) > real * radius


def neighbourhoods(roots, neighbours=NEIGHBOURS, tie=TIE):
    """(S, K) indices: each root first, then its ``neighbours - 1`` nearest roots (Euclidean on the
    root grid), and every other root as near as the last of them (within ``tie`` x the largest root
    distance from the roots' centroid, about 1e-4 r). Rows with fewer than K are padded with the
    root itself.

    The root grid is rings of roots, symmetric left to right: at 57 of the 342 default roots the
    8th and 9th nearest are equally near, and which of them a KD-tree returns depends on rounding
    (the decoder's float32 metadata roots and the model's float64 ones pick differently at 31
    roots). Taking every tied root makes the neighbourhood a property of the grid, not of rounding.
    """
    roots = np.asarray(roots, np.float64)
    S = len(roots)
    k = min(int(neighbours), S)
    tree = cKDTree(roots)
    extra = min(S, k + 16)
    d, near = tree.query(roots, extra)
    d, near = np.asarray(d).reshape(S, extra), np.asarray(near).reshape(S, extra)
    scale = max(float(np.linalg.norm(roots - roots.mean(0), axis=1).max()), 1e-300)
    rows = []
    for s in range(S):
        keep = near[s][d[s] <= d[s, k - 1] + tie * scale]
        if len(keep) == extra:  # more ties than looked for: ask the tree for all of them
            keep = np.asarray(tree.query_ball_point(roots[s], d[s, k - 1] + tie * scale))
        rows.append([s] + [j for j in keep.tolist() if j != s])
    out = np.full((S, max(map(len, rows))), -1, np.int64)
    for s, row in enumerate(rows):
        out[s] = row + [s] * (out.shape[1] - len(row))
    return out


def densify(strands, per_segment=DENSIFY):
    """Strands (..., P, 3) -> (..., k (P - 1) + 1, 3), k = ``per_segment``: each segment at
    t = 0, 1/k, .., (k-1)/k, then the tip."""
    s = np.asarray(strands, np.float64)
    t = np.arange(per_segment) / per_segment                                   # (k,)
    a, b = s[..., :-1, :], s[..., 1:, :]
    inner = a[..., None, :] + t[:, None] * (b - a)[..., None, :]               # (..., P-1, k, 3)
    inner = inner.reshape(*s.shape[:-2], (s.shape[-2] - 1) * per_segment, 3)
    return np.concatenate([inner, s[..., -1:, :]], axis=-2)


def world_blend(a, b, w):
    """(1 - w) a + w b of strands (..., P, 3)."""
    return (1.0 - w) * np.asarray(a, np.float64) + w * np.asarray(b, np.float64)


def _unit(v):
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > 0, v / np.maximum(n, 1e-300), 0.0), n[..., 0]


def _perpendicular(u):
    """A unit vector perpendicular to each unit vector u (..., 3)."""
    axis = np.zeros_like(u)
    np.put_along_axis(axis, np.abs(u).argmin(-1)[..., None], 1.0, axis=-1)
    return _unit(np.cross(u, axis))[0]


def slerp_blend(a, b, w):
    """Strands (..., P, 3) blended segment by segment: each segment's direction slerped from a's to
    b's by w, its length (1 - w) la + w lb, from the blended first point (1 - w) a0 + w b0.

    A zero-length segment takes the other strand's direction; opposite directions turn about
    a perpendicular axis.
    """
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    ua, la = _unit(np.diff(a, axis=-2))
    ub, lb = _unit(np.diff(b, axis=-2))
    ua = np.where((la > 0)[..., None], ua, ub)
    ub = np.where((lb > 0)[..., None], ub, ua)
    cos = np.clip((ua * ub).sum(-1), -1.0, 1.0)
    omega = np.arccos(cos)
    sin = np.sin(omega)
    # the second axis of the great circle through ua and ub (any perpendicular when they are opposite)
    other = np.where((sin > 1e-9)[..., None], (ub - cos[..., None] * ua) / np.maximum(sin, 1e-300)[..., None],
                     _perpendicular(ua))
    angle = (w * omega)[..., None]
    u = np.cos(angle) * ua + np.sin(angle) * other
    u = np.where((omega[..., None] > 0), u, ua)
    length = (1.0 - w) * la + w * lb
    start = world_blend(a[..., :1, :], b[..., :1, :], w)
    return np.concatenate([start, start + np.cumsum(length[..., None] * u, axis=-2)], axis=-2)


def pair_blends(strands, weights=BLEND_WEIGHTS):
    """(pairs x weights x 2, P, 3): for every pair of the strands (m, P, 3), their world and slerp
    blends at each weight (none when m < 2)."""
    s = np.asarray(strands, np.float64)
    if len(s) < 2:
        return np.zeros((0,) + s.shape[1:])
    i, j = np.array(list(itertools.combinations(range(len(s)), 2))).T
    a, b = s[i], s[j]
    return np.concatenate([f(a, b, w) for w in weights for f in (world_blend, slerp_blend)])


# ---------------------------------------------------------------- the reference


class Reference:
    """The training set as the measure's reference: strands (n, S, P, 3) decoded at the training
    latents, on ``roots`` (S, 3), scalp radius ``radius``.

    ``longest`` and ``highest`` (S,): the longest real reference strand and the highest rise of one
    in each root's neighbourhood (0 without one); :meth:`envelope` the densified envelope of a root.
    """

    def __init__(self, strands, roots, radius, neighbours=NEIGHBOURS, real=REAL):
        self.strands = np.asarray(strands, np.float64)
        self.roots = np.asarray(roots, np.float64)
        self.radius = float(radius)
        self.real_min = float(real)
        n, S, P, _ = self.strands.shape
        if S != len(self.roots):
            raise ValueError(f"reference strands on {S} roots, but {len(self.roots)} roots given")
        self.length = strand_lengths(self.strands)                       # (n, S)
        self.rise = strand_rises(self.strands)
        self.real = self.length > self.real_min * self.radius
        self.near = neighbourhoods(self.roots, neighbours)               # (S, k)
        self.longest = np.where(self.real, self.length, 0.0).max(0)[self.near].max(-1)
        self.highest = np.where(self.real, self.rise, 0.0).max(0)[self.near].max(-1)

    def envelope(self, root):
        """(N, 3) the densified envelope points of one root (possibly none)."""
        near = [self.strands[self.real[:, j], j] for j in np.unique(self.near[root])]
        here = self.strands[self.real[:, root], root]
        parts = near + [pair_blends(here)]
        s = np.concatenate(parts) if parts else np.zeros((0, self.strands.shape[2], 3))
        return densify(s).reshape(-1, 3)


# ---------------------------------------------------------------- the measures


def overshoot(strands, ref):
    """Per strand of strands (B, S, P, 3): (real, overshooting, length excess, rise excess), each (B, S);
    the excesses over the neighbourhood's longest / highest reference, in scalp radii."""
    s = np.asarray(strands, np.float64)
    r = ref.radius
    length, rise = strand_lengths(s), strand_rises(s)
    real = length > ref.real_min * r
    long_by = (length - ref.longest) / r
    high_by = (rise - ref.highest) / r
    over = real & ((long_by > OVERSHOOT) | (high_by > OVERSHOOT))
    return real, over, np.where(real, long_by, -np.inf), np.where(real, high_by, -np.inf)


def out_of_envelope(strands, ref, workers=1):
    """(B, S) bool: real strands of strands (B, S, P, 3) with a point farther than
    max(0.2 r, 0.25 x length) from every envelope point of their root; and (B, S) the farthest
    point's distance over that tolerance (r; -inf for strands that are not real).

    One KD-tree per root over its envelope, queried with the points of every strand at that root."""
    s = np.asarray(strands, np.float64)
    B, S, P, _ = s.shape
    r = ref.radius
    length = strand_lengths(s)
    real = length > ref.real_min * r
    tol = np.maximum(ENVELOPE_MIN * r, ENVELOPE_SHARE * length)
    out = np.zeros((B, S), bool)
    margin = np.full((B, S), -np.inf)
    for root in range(S):
        rows = np.flatnonzero(real[:, root])
        if not len(rows):
            continue
        env = ref.envelope(root)
        if not len(env):
            out[rows, root], margin[rows, root] = True, np.inf
            continue
        d, _ = cKDTree(env).query(s[rows, root].reshape(-1, 3), k=1, workers=workers)
        far = d.reshape(len(rows), P).max(1)
        out[rows, root] = far > tol[rows, root]
        margin[rows, root] = (far - tol[rows, root]) / r
    return out, margin


def measure(strands, ref, likelihood=None):
    """Per hairstyle of strands (B, S, P, 3): dict of arrays (B,): real strands, overshooting strands
    (and by length / by rise), out of envelope, the worst length / rise excess and envelope margin (r),
    and the likelihood when given."""
    real, over, long_by, high_by = overshoot(strands, ref)
    out, margin = out_of_envelope(strands, ref)
    per = {"real": real.sum(1), "overshoot": over.sum(1),
           "overshoot_length": (real & (long_by > OVERSHOOT)).sum(1),
           "overshoot_rise": (real & (high_by > OVERSHOOT)).sum(1),
           "out_of_envelope": out.sum(1),
           "worst_length_excess": long_by.max(1), "worst_rise_excess": high_by.max(1),
           "worst_envelope_margin": margin.max(1)}
    if likelihood is not None:
        per["likelihood"] = np.asarray(likelihood, np.float64)
    per["_overshoot_mask"], per["_out_mask"] = over, out
    return per


def _share(a, b):
    a, b = float(np.sum(a)), float(np.sum(b))
    return a / b if b else 0.0


def summary(per, prefix):
    """The figures of one set of latent points (``measure``'s output), keys ``prefix_*``:
    cells (points) with an overshooting strand, and among likelihood >= 0.8; overshooting real
    strands; out-of-envelope share per point, mean and 90th percentile over points with a real strand."""
    has_real = per["real"] > 0
    share_out = per["out_of_envelope"][has_real] / per["real"][has_real]
    out = {f"{prefix}_points": int(len(per["real"])),
           f"{prefix}_cells_overshoot": float(np.mean(per["overshoot"] > 0)),
           f"{prefix}_strands_overshoot": _share(per["overshoot"], per["real"]),
           f"{prefix}_strands_overshoot_length": _share(per["overshoot_length"], per["real"]),
           f"{prefix}_strands_overshoot_rise": _share(per["overshoot_rise"], per["real"]),
           f"{prefix}_envelope_mean": float(share_out.mean()) if len(share_out) else 0.0,
           f"{prefix}_envelope_p90": float(np.percentile(share_out, 90)) if len(share_out) else 0.0,
           f"{prefix}_cells_out_of_envelope": float(np.mean(per["out_of_envelope"] > 0)),
           f"{prefix}_worst_length_excess": float(per["worst_length_excess"].max()),
           f"{prefix}_worst_rise_excess": float(per["worst_rise_excess"].max()),
           f"{prefix}_worst_envelope_margin": float(per["worst_envelope_margin"].max())}
    if "likelihood" in per:
        high = per["likelihood"] >= HIGH_LIKELIHOOD
        out[f"{prefix}_high_likelihood_points"] = int(high.sum())
        out[f"{prefix}_cells_overshoot_high_likelihood"] = (
            float(np.mean(per["overshoot"][high] > 0)) if high.any() else float("nan"))
    return out


# ---------------------------------------------------------------- latent points


def line_latents(training_latent, steps=LINE_STEPS):
    """(pairs x steps, q) points (1 - t) X_i + t X_j for every pair i < j of training latents, and
    (pairs x steps, 3) rows (i, j, t)."""
    X = np.asarray(training_latent, np.float64)
    rows = [(i, j, t) for i, j in itertools.combinations(range(len(X)), 2) for t in steps]
    if not rows:
        return np.zeros((0, X.shape[1])), np.zeros((0, 3))
    idx = np.array(rows)
    i, j, t = idx[:, 0].astype(int), idx[:, 1].astype(int), idx[:, 2]
    return (1 - t)[:, None] * X[i] + t[:, None] * X[j], idx


def beyond_grid(window, n=GRID, factor=BEYOND):
    """(n * n, q) the grid of ``window`` stretched ``factor`` times about the window's centre
    (in its two image dimensions; the others stay at the window's fixed point)."""
    z = window.grid(n)
    x0, x1, y0, y1 = window.bounds
    d0, d1 = window.dims
    z[:, d0] = (x0 + x1) / 2 + factor * (z[:, d0] - (x0 + x1) / 2)
    z[:, d1] = (y0 + y1) / 2 + factor * (z[:, d1] - (y0 + y1) / 2)
    return z


# ---------------------------------------------------------------- the whole map


def decode(decoder, latent):
    """(strands (B, S, P, 3) float64, likelihood (B,)) of the decoder's own output at latent (B, q)."""
    strands, _, likelihood = decoder.decode(np.asarray(latent, np.float64))[:3]
    return np.asarray(strands, np.float64), np.asarray(likelihood, np.float64)


def map_plausibility(decoder, n=GRID, steps=LINE_STEPS, beyond=BEYOND):
    """The measures of the whole map of a decoder.

    Parameters
    ----------
    decoder : an :class:`artcg.runtime.decoder.Runtime` (or anything with ``decode(latent)`` ->
        (strands, variance, likelihood), ``training_latent``, ``roots``, ``scalp_radius`` and the
        manifold ``window``)
    n : the grid is n x n over the manifold window
    steps : t on the latent line between every pair of training styles
    beyond : the grid stretched this much about the window's centre (None: not measured)

    Returns
    -------
    dict: ``summary`` (the figures; see :func:`summary`, prefixes grid, blends, beyond, training),
    and per kind of point (``grid``, ``blends``, ``beyond``, ``training``) the latents, the decoded
    strands and :func:`measure`'s arrays.
    """
    t0 = time.perf_counter()
    X = np.asarray(decoder.training_latent, np.float64)
    points = {"training": X, "grid": decoder.window.grid(n), "blends": line_latents(X, steps)[0]}
    if beyond:
        points["beyond"] = beyond_grid(decoder.window, n, beyond)
    decoded = {kind: decode(decoder, z) for kind, z in points.items()}
    ref = Reference(decoded["training"][0], decoder.roots, decoder.scalp_radius)
    # one pass over the roots for every kind of point: each root's envelope is built once
    every = measure(np.concatenate([decoded[k][0] for k in points]), ref,
                    np.concatenate([decoded[k][1] for k in points]))
    result = {"reference": ref, "summary": {"grid": int(n), "styles": int(len(X)),
                                            "reference_real_strands": int(ref.real.sum())}}
    start = 0
    for kind, z in points.items():
        rows = slice(start, start + len(z))
        start += len(z)
        per = {k: v[rows] for k, v in every.items()}
        result[kind] = {"latent": z, "strands": decoded[kind][0], **per}
        result["summary"].update(summary(per, kind))
    result["summary"]["seconds"] = time.perf_counter() - t0
    return result
