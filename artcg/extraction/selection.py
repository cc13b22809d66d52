"""Scalp-vector stage: selection operators map strands onto the root grid.

Dissertation section 3.3.5. Every grid root takes one strand from those whose
root lies within ``vicinity`` of it (strand roots are first projected onto
the scalp sphere, since cards hover above the skin):

* ``nearest``: the strand whose root is nearest;
* ``average``: the mean of all strands in the vicinity;
* ``unique``: the strand that maximises its minimum distance to the strands
  already taken by other roots (roots in grid order; the first takes its
  nearest), so neighbouring roots don't all repeat one strand.

A root with no strand in its vicinity gets a *collapsed strand*: all P points
at the root. That is the documented "no hair here" value.

Optionally (``pass_over``) such a root first looks for a strand that passes
over it, lying on the scalp within the vicinity, and takes that strand's
remainder from the nearest point on: cap-like sheets that start at one
hairline and run across the crown then cover the crown too.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.augment import mirror_strands
from ..geometry.loops import rising_part
from ..geometry.scalp import root_frames

OPERATORS = ("nearest", "average", "unique")
REPEAT = 0.005     # scalp radii: a streamline whose far half lies this close to a line taken already repeats it
SPREAD_POINTS = 2  # ... and the root then tries the streamlines through this many points beside it


def select_strands(resampled, roots, scalp, operator="nearest", vicinity=0.3):
    """Generative input from resampled strands.

    Parameters
    ----------
    resampled : (M, P, 3) float
        Strands resampled to P points, root first, mesh units.
    roots : (S, 3) float
        Grid roots on the scalp sphere.
    scalp : artcg.geometry.scalp.Scalp
    operator : {"nearest", "average", "unique"}
    vicinity : float
        Search radius around each root, mesh units.

    Returns
    -------
    strands : (S, P, 3) float
    real : (S,) bool, True where a real strand was selected
    """
    if operator not in OPERATORS:
        raise ValueError(f"selection operator must be one of {OPERATORS}, got {operator!r}")
    roots = np.asarray(roots, np.float64)
    resampled = np.asarray(resampled, np.float64)
    n_roots = len(roots)
    n_points = resampled.shape[1] if resampled.ndim == 3 else 1
    out = np.repeat(roots[:, None, :], max(n_points, 1), axis=1)
    real = np.zeros(n_roots, bool)
    if len(resampled) == 0:
        return out, real
    tree = cKDTree(scalp.project(resampled[:, 0]))
    groups = tree.query_ball_point(roots, vicinity)
    taken = []  # flattened strands already selected (unique operator)
    for g, cand in enumerate(groups):
        if not cand:
            continue
        cand = np.asarray(cand)
        if operator == "average":
            out[g] = resampled[cand].mean(axis=0)
        elif operator == "nearest" or not taken:
            d = np.linalg.norm(scalp.project(resampled[cand, 0]) - roots[g], axis=1)
            out[g] = resampled[cand[np.argmin(d)]]
        else:
            flat = resampled[cand].reshape(len(cand), -1)
            # mean per-point distance to every strand taken so far
            sep = cKDTree(np.asarray(taken)).query(flat)[0] / np.sqrt(n_points)
            out[g] = resampled[cand[np.argmax(sep)]]
        real[g] = True
        taken.append(out[g].reshape(-1))
    return out, real


def pass_over(polylines, roots, real, scalp, vicinity, height, min_length):
    """Remainders of the flow lines passing over roots that have no strand (see the module docstring).

    For each such root, the strand points whose direction from the scalp centre
    lies within ``vicinity`` of the root's (measured on the sphere) and that lie
    at most ``height`` above the sphere are candidates; the one nearest the root
    (in space, so the innermost layer of hair wins) gives the rest of its strand,
    from that point to the tip.

    Parameters
    ----------
    polylines : list of (k_i, 3) arrays, root first (repaired strands)
    roots : (S, 3); real : (S,) bool, roots that already have a strand
    scalp : artcg.geometry.scalp.Scalp
    vicinity : float, mesh units (chord on the sphere)
    height : float, mesh units: hair further above the sphere is not "over" the root
    min_length : float, mesh units: shorter remainders are not taken

    Returns
    -------
    dict {root index: (m, 3) remainder polyline}
    """
    if not polylines or real.all():
        return {}
    sizes = np.array([len(p) for p in polylines])
    pts = np.concatenate(polylines)
    owner = np.repeat(np.arange(len(polylines)), sizes)
    index = np.arange(len(pts)) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    radial = np.linalg.norm(pts - scalp.center, axis=1)
    keep = (radial <= scalp.radius + height) & (index < sizes[owner] - 1)
    if not keep.any():
        return {}
    pts, owner, index = pts[keep], owner[keep], index[keep]
    tree = cKDTree(scalp.project(pts))
    missing = np.flatnonzero(~real)
    out = {}
    for g, cand in zip(missing.tolist(), tree.query_ball_point(roots[missing], vicinity)):
        if not cand:
            continue
        cand = np.asarray(cand)
        for h in cand[np.argsort(np.linalg.norm(pts[cand] - roots[g], axis=1), kind="stable")][:8].tolist():
            rest = polylines[owner[h]][index[h]:]
            if np.linalg.norm(np.diff(rest, axis=0), axis=1).sum() >= min_length:
                out[g] = rest
                break
    return out


def continue_lines(lines, strands, reach, min_length, scalp, turn, tubes=None, floating=()):
    """Lines that end where a strand begins off the scalp go on along it (a cap into its ponytail).

    A line's end may take a strand *starting* within ``reach`` of it, or within
    ``reach`` of such a start (the pieces of one tail start side by side), that
    runs on the same way (its first segment does not turn back against the
    line's last one), is at least ``min_length`` long and ends further
    downstream. Only starts count, so hair does not jump onto the middle of a
    neighbouring card, and only starts more than ``reach`` off the head: a
    strand that begins on the scalp is hair of its own (a card's tip can lie by
    another card's root).

    Lines whose ends gather in one place (the hair of a cap tied into a
    ponytail) spread over the pieces they may take, as the hair does: lines
    nearest a start first, each takes the start nearest it once every line
    already on a start counts ``reach`` more. Taking the nearest start only, the
    tail's pieces nearest the tie took every line and those behind them none.

    A closed tube coming out from under a cap (the strands of a plait whose foot
    lies under the cap's last rows, off the head) starts where no line ends, and
    was lost whole when it started more than ``repair.root_vicinity`` off the
    head. So each line of a tube that no line's end took goes on from one line
    passing over its start (:func:`_over_starts`: seen from the head centre
    within ``reach`` of it, above it, running its way, and going on into longer
    hair than the line leaves behind), nearest pairs first, one line per start:
    the line is cut there and joined to the tube's line.

    Parameters
    ----------
    lines : dict {key: (k, 3) polyline}
    strands : list of (k_i, 3) polylines, root first
    reach, min_length : float, mesh units
    scalp : artcg.geometry.scalp.Scalp (its flow potential and distance to the head)
    turn : float, mesh units: the continued line is cut where its potential turns back
        down by more than this (:func:`artcg.geometry.loops.rising_part`)
    tubes : (len(strands),) bool, optional: the strands that are lines of closed tubes
        (:meth:`artcg.geometry.loops.HairFlow.on_tubes`)
    floating : list of (k_i, 3) polylines, root first
        Lines of tubes that start too far off the head to be rooted (:func:`artcg.geometry.strands.repair`'s
        ``floating_out``): only a line going on into them keeps them.

    Returns
    -------
    dict {key: polyline}
    """
    n = len(strands)
    tube = np.concatenate([np.zeros(n, bool) if tubes is None else np.asarray(tubes, bool),
                           np.ones(len(floating), bool)])
    keep = [k for k, s_ in enumerate(list(strands) + list(floating)) if len(s_) >= 2]
    strands, tube = [(list(strands) + list(floating))[k] for k in keep], tube[keep]
    if not lines or not strands:
        return lines
    starts = np.array([s_[0] for s_ in strands])
    first_step = np.array([s_[1] - s_[0] for s_ in strands])
    length = np.array([np.linalg.norm(np.diff(s_, axis=0), axis=1).sum() for s_ in strands])
    potential = scalp.flow_potential
    ok_strand = ((length >= min_length) & (potential(np.array([s_[-1] for s_ in strands])) > potential(starts))
                 & (scalp.distance(starts) > reach))
    # the pieces of one tail start side by side: a line may take a start within reach of its end, or
    # within reach of such a start
    ok = np.flatnonzero(ok_strand)
    if not len(ok):
        return lines
    tree = cKDTree(starts[ok])
    keys = list(lines)
    cand, dist, nearest = [], [], np.full(len(keys), np.inf)
    for i, key in enumerate(keys):
        line = lines[key]
        near = tree.query_ball_point(line[-1], reach)
        c = ok[np.unique(np.concatenate(tree.query_ball_point(starts[ok[near]], reach)))] if near else ok[:0]
        c = c[first_step[c] @ (line[-1] - line[-2]) > 0]
        cand.append(c)
        dist.append(np.linalg.norm(starts[c] - line[-1], axis=1))
        if len(c):
            nearest[i] = dist[-1].min()
    # lines nearest a start first; each takes the start nearest it once every line already on a start
    # counts ``reach`` more, so lines gathered at a tie spread over its pieces
    taken = np.zeros(len(strands))
    out = dict(lines)
    for i in np.argsort(nearest, kind="stable"):
        c = cand[i]
        if not len(c):
            break  # (the rest have no start either: sorted by nearest, inf last)
        j = c[np.argmin(dist[i] + reach * taken[c])]
        taken[j] += 1
        out[keys[i]] = _joined(lines[keys[i]], strands[j], potential, turn)
    # tubes from under a cap: each tube line no end took goes on from a line passing over its start
    left = {key: lines[key] for key, d in zip(keys, nearest) if not np.isfinite(d)}
    orphans = ok[tube[ok] & (taken[ok] == 0)]
    for key, j, k, q in _over_starts(left, starts[orphans], first_step[orphans], length[orphans], reach, scalp):
        line = lines[key][:k + 1]
        if np.linalg.norm(q - line[-1]) > 1e-12 * max(1.0, np.abs(line).max()):
            line = np.concatenate([line, q[None]])
        # the step down under the cap lowers the potential: only the tube's own run is cut where it turns
        tube_line = strands[orphans[j]]
        out[key] = np.concatenate([line, rising_part(tube_line, potential(tube_line), turn)])
    return out


def _joined(line, strand, potential, turn):
    """``line`` going on along ``strand`` (the join point not repeated), up to where its potential turns back."""
    if np.linalg.norm(strand[0] - line[-1]) <= 1e-12 * max(1.0, np.abs(line).max()):
        strand = strand[1:]
    joined = np.concatenate([line, strand])
    return rising_part(joined, potential(joined), turn)


def _over_starts(lines, starts, first_step, lengths, reach, scalp):
    """Where lines pass over strand starts (see :func:`continue_lines`): at most one line per start and one
    start per line, nearest pairs first (by the distance from the line's point over the start to the start).

    A line passes over a start where one of its segments, both projected onto the scalp sphere, comes
    within ``reach`` of the projected start; the line's point there lies farther from the head centre than
    the start, the segment runs the strand's way (its ``first_step``), and what the line leaves behind from
    there is shorter than the strand (``lengths``): it goes on into the longer hair.

    Returns
    -------
    list of (line key, start index, segment index k, (3,) point on segment k over the start)
    """
    if not lines or not len(starts):
        return []
    c = scalp.center
    keys = list(lines)
    sizes = np.array([len(lines[key]) for key in keys])
    begin, end = np.cumsum(sizes) - sizes, np.cumsum(sizes) - 1  # each line's first and last point
    pts = np.concatenate([lines[key] for key in keys])
    owner = np.repeat(np.arange(len(keys)), sizes)
    seg = np.flatnonzero(np.arange(len(pts)) < end[owner])  # the first point of each segment
    if not len(seg):
        return []
    a, b = pts[seg], pts[seg + 1]
    seg_len = np.linalg.norm(b - a, axis=1)
    run = np.zeros(len(pts))
    run[seg + 1] = seg_len
    run = np.cumsum(run)
    run -= run[begin][owner]  # arc length from the line's first point
    pa, pb = scalp.project(a), scalp.project(b)
    tree = cKDTree(0.5 * (pa + pb))
    ps = scalp.project(starts)
    height = np.linalg.norm(starts - c, axis=1)
    pairs = []
    for j, near in enumerate(tree.query_ball_point(ps, reach + 0.5 * np.linalg.norm(pb - pa, axis=1).max())):
        near = np.asarray(near, np.int64)
        if not len(near):
            continue
        e = pb[near] - pa[near]
        f = np.clip(np.einsum("ij,ij->i", ps[j] - pa[near], e) / np.maximum(np.einsum("ij,ij->i", e, e), 1e-300),
                    0.0, 1.0)
        q = a[near] + f[:, None] * (b[near] - a[near])
        rest = run[end[owner[seg[near]]]] - run[seg[near]] - f * seg_len[near]
        fit = ((np.linalg.norm(pa[near] + f[:, None] * e - ps[j], axis=1) <= reach)
               & (np.linalg.norm(q - c, axis=1) > height[j]) & ((b[near] - a[near]) @ first_step[j] > 0)
               & (rest < lengths[j]))
        for m, q_ in zip(near[fit], q[fit]):
            pairs.append((float(np.linalg.norm(q_ - starts[j])), j, int(owner[seg[m]]),
                          int(seg[m] - begin[owner[seg[m]]]), q_))
    used_line, used_start, out = set(), set(), []
    for _, j, line, k, q in sorted(pairs, key=lambda p_: p_[0]):
        if line in used_line or j in used_start:
            continue
        used_line.add(line)
        used_start.add(j)
        out.append((keys[line], j, k, q))
    return out


def streamlines_over(flow, roots, real, scalp, vicinity, height, min_length, mirrored=False):
    """Streamlines of the hair over roots that have no strand yet (the longest layer's).

    Roots in a row along one flow line (down the middle of a sheet that fans out
    from the crown, say) would all take that line's tail, and the hair between
    it and the next line would get none. So a streamline whose far half repeats
    one already taken (within ``REPEAT`` r) is traded for the streamline
    through one of ``SPREAD_POINTS`` points beside the root (across the flow,
    up to half the vicinity away, on the scalp) that lies farthest from those
    taken: still the sheet's own flow, from within the root's cell.

    Parameters
    ----------
    flow : artcg.geometry.loops.HairFlow of the source mesh
    roots : (S, 3); real : (S,) bool, roots that already have a strand
    vicinity, height, min_length : float, mesh units (see :meth:`artcg.geometry.loops.HairFlow.over`)
    mirrored : bool
        The strands are for the mirror image of the source: look up each root's
        reflection and reflect the streamline back.

    Returns
    -------
    dict {root index: (m, 3) polyline from over the root to the tip}
    """
    missing = np.flatnonzero(~np.asarray(real, bool))
    at = roots[missing]
    if mirrored:
        at = mirror_strands([at], scalp.center)[0]
    # each root's layers' streamlines; of the layers over a root the long hair shows (a ponytail's
    # tail over its cap, cards over a shell)
    found = []
    for layers in flow.over(at, vicinity, height):
        lines = [flow.streamline(quad, s, t) for quad, s, t in layers]
        lines = [(line, np.linalg.norm(np.diff(line, axis=0), axis=1).sum()) for line in lines]
        lines = [(line, length) for line, length in lines if length >= min_length]
        longest = max((length for _, length in lines), default=0.0)
        found.append([line for line, length in lines if length >= 0.8 * longest])
    # the points beside each root a repeating streamline may be traded for, all looked up at once
    beside = [_beside(lines[0], point, scalp, vicinity) if lines else np.zeros((0, 3))
              for lines, point in zip(found, at)]
    hits = flow.over(np.concatenate(beside), vicinity, height) if len(at) else []
    beside_hits = np.split(np.arange(len(hits)), np.cumsum([len(b) for b in beside])[:-1]) if len(at) else []
    out = {}
    # first points and 8-point shapes of the lines chosen so far
    taken_start, taken_shape, n_taken = np.zeros((len(missing), 3)), np.zeros((len(missing), 8, 3)), 0
    for g, lines, near_hits in zip(missing.tolist(), found, beside_hits):
        if not lines:
            continue
        # among layers about as long, the one least like what the neighbouring roots took,
        # so a thick bundle is spread through, not traced on one face
        best = lines[0]
        if len(lines) > 1 and n_taken:
            near = np.linalg.norm(taken_start[:n_taken] - best[0], axis=1) <= 2 * vicinity
            if near.any():
                shapes = np.stack([_even(line, 8) for line in lines])  # (L, 8, 3)
                sep = np.linalg.norm(shapes[:, None] - taken_shape[:n_taken][near][None], axis=3).mean(axis=2)
                best = lines[int(np.argmax(sep.min(axis=1)))]
        if n_taken:
            best = _spread(flow, best, [hits[k] for k in near_hits], taken_shape[:n_taken], scalp, min_length)
        taken_start[n_taken], taken_shape[n_taken] = best[0], _even(best, 8)
        n_taken += 1
        out[g] = mirror_strands([best], scalp.center)[0] if mirrored else best
    return out


def _beside(line, point, scalp, vicinity):
    """(SPREAD_POINTS, 3) points on the scalp beside ``point``, across the flow of ``line`` there (a
    point along it would give the same line again): up to half the vicinity to either side, far ones first."""
    c = scalp.center
    n = (point - c) / max(np.linalg.norm(point - c), 1e-300)
    across = np.cross(n, line[min(1, len(line) - 1)] - line[0])
    if np.linalg.norm(across) < 1e-12 * scalp.radius:
        across = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
    across /= np.linalg.norm(across)
    steps = vicinity * np.linspace(0.5, 0.5 / (SPREAD_POINTS // 2), SPREAD_POINTS // 2)
    return scalp.project(point + np.stack([steps, -steps], 1).reshape(-1, 1) * across)


def _spread(flow, line, candidates, taken, scalp, min_length):
    """``line``, or, when its far half repeats one of the ``taken`` (T, 8, 3) shapes, the streamline
    through one of the ``candidates`` (per point beside the root, its layers' (quad, s, t)) whose far
    half lies farthest from theirs (at least ``min_length`` long), when that is farther than
    ``line``'s. See :func:`streamlines_over`."""
    reach = REPEAT * scalp.radius
    lo, hi = taken.min(axis=1) - reach, taken.max(axis=1) + reach  # the taken lines' boxes, widened

    def separation(candidate):
        """How far its far half lies from the nearest taken line: mean point-to-polyline distance
        (lines whose box does not reach it count as ``reach`` away)."""
        p = _even(candidate, 8)[4:]                                               # (4, 3)
        near = np.flatnonzero(((lo <= p.max(axis=0)) & (hi >= p.min(axis=0))).all(axis=1))
        if not len(near):
            return reach
        a, e = taken[near, :-1], np.diff(taken[near], axis=1)                     # segments (T, 7, 3)
        d = p[None, :, None] - a[:, None]                                         # (T, 4, 7, 3)
        f = np.clip(np.einsum("tpkc,tkc->tpk", d, e) / np.maximum(np.einsum("tkc,tkc->tk", e, e), 1e-300)[:, None],
                    0.0, 1.0)
        gap = np.linalg.norm(d - f[..., None] * e[:, None], axis=3).min(axis=2)   # (T, 4)
        return min(gap.mean(axis=1).min(), reach)

    best, best_sep = line, separation(line)
    if best_sep >= reach:
        return line
    for layers in candidates:
        for quad, s, t in layers:
            candidate = flow.streamline(quad, s, t)
            if np.linalg.norm(np.diff(candidate, axis=0), axis=1).sum() < min_length:
                continue
            sep = separation(candidate)
            if sep > best_sep:
                best, best_sep = candidate, sep
    return best


def _even(line, n):
    """(n, 3) points evenly spaced along a polyline (a cheap shape signature)."""
    seg = np.linalg.norm(np.diff(line, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(at, s, line[:, k]) for k in range(3)], axis=1)


def hair_over(roots, scalp, surface_points, vicinity, height):
    """(S,) bool: roots with some source hair over them (within ``vicinity`` on the sphere,
    at most ``height`` above it), from (N, 3) points of the source surface."""
    p = np.asarray(surface_points, np.float64).reshape(-1, 3)
    p = p[np.linalg.norm(p - scalp.center, axis=1) <= scalp.radius + height]
    if len(p) == 0:
        return np.zeros(len(roots), bool)
    dist, _ = cKDTree(scalp.project(p)).query(roots, distance_upper_bound=vicinity)
    return np.isfinite(dist)


def interpolate_guides(strands, real, roots, scalp, want, radius, k=4):
    """Fill gaps: roots in ``want`` with no strand, most of whose six nearest grid neighbours
    have one, get a strand from their neighbours' strands, groom-style.

    Each neighbour's strand is taken relative to its own root in its root's
    scalp frame (:func:`artcg.geometry.scalp.root_frames`), the local shapes are averaged
    with inverse-square distance weights, and the average is placed at the
    empty root in that root's frame: a child strand follows its guides around
    the head instead of cutting through it, as an average of world positions would.

    Parameters
    ----------
    strands : (S, P, 3) float, mesh units; real : (S,) bool
    roots : (S, 3); want : (S,) bool, roots that should have hair
    radius : float, mesh units: guides further away are not used

    Returns
    -------
    strands (S, P, 3), real (S,), and the (m,) indices of the interpolated roots
    """

    strands, real = np.array(strands, np.float64), np.array(real, bool)
    guides = np.flatnonzero(real)
    # gaps only: a root most of whose grid neighbours have hair (the edge of a region of
    # hair, such as the base of a ponytail, is not widened)
    around = cKDTree(roots).query(roots, k=min(7, len(roots)))[1][:, 1:]
    todo = np.flatnonzero(want & ~real & (real[around].mean(axis=1) >= 2 / 3))
    if len(todo) == 0 or len(guides) == 0:
        return strands, real, np.zeros(0, np.int64)
    frames = root_frames(roots - scalp.center)  # (S, 3, 3), rows tangent, bitangent, normal
    local = np.einsum("gpj,gij->gpi", strands[guides] - roots[guides, None], frames[guides])
    dist, near = cKDTree(roots[guides]).query(roots[todo], k=min(k, len(guides)), distance_upper_bound=radius)
    dist, near = dist.reshape(len(todo), -1), near.reshape(len(todo), -1)
    ok = np.isfinite(dist)
    filled = ok.any(axis=1)
    w = np.where(ok, 1.0 / np.maximum(dist, 1e-9 * radius) ** 2, 0.0)[filled]
    shape = np.einsum("mk,mkpi->mpi", w / w.sum(axis=1, keepdims=True),
                      local[np.where(ok, near, 0)[filled]])
    g = todo[filled]
    strands[g] = roots[g, None] + np.einsum("mpi,mij->mpj", shape, frames[g])
    real[g] = True
    return strands, real, g
