"""Scalp repair after prediction: decoded strands are moved out of the head (generation, not extraction).

numpy only, so hosts (the Blender add-on vendors this file) repair strands the
same way as ``artcg generate``. ``scalp`` is an :class:`artcg.scalp.Scalp` (or
anything with its ``height``, ``height_and_normal``, ``inside``, ``outward``, ``center``, ``radius``
and ``head``).
"""

from __future__ import annotations

import numpy as np


SEGMENT_SAMPLES = 8   # points tested inside each segment (t = 1/9 .. 8/9)
SEGMENT_PASSES = 60   # lifts of segments that still cut through the head (most need 1-3)
RISE = 10.0           # a point at depth h inside rises to min(margin, RISE * h) above the surface
SOFT_POWER = 4        # soft maximum of lifts: weights |lift|^(2 * SOFT_POWER) (_soft_power squares twice)
NEAREST_PASSES = 6    # ... the first of them along the nearest normal, the rest radially


def push_outside(strands, scalp, margin=0.02, smooth=3):
    """Scalp repair after prediction: no strand point below the margin, and no strand segment inside the head.

    Every point inside the head moves out along the surface normal to
    ``margin`` (scalp radii) above it (less when it is barely inside: RISE
    times its depth, so the move starts from 0); then moved strands are
    smoothed ``smooth`` times (each interior point halfway to its neighbours'
    midpoint, roots kept, weighted by how far the strand was moved, up to the
    margin) and pushed out again, so a repaired strand bends smoothly around
    the head instead of kinking at the surface. Then segments whose straight line still dips into the head
    (a chord across a curved scalp, or a strand whose two ends are outside on
    either side of it) are lifted: the deepest of ``SEGMENT_SAMPLES`` points
    inside the segment is moved out above the surface by moving its two ends
    (only the far end for a strand's first segment, whose root stays), along
    the normal, then radially from the scalp centre if that has not converged
    after ``NEAREST_PASSES``, until no sample is inside or ``SEGMENT_PASSES``
    runs out. A strand that still cuts through then (a decode lying deep in
    the face, where lifts of neighbouring segments push each other back) ends
    at the near end of its first such segment: shorter hair, never hair
    through the head.

    Every move shrinks to 0 as a point reaches the height it is moved to, so
    the repair is continuous in the strands: a latent point moved a little
    moves the repaired hair a little (no flicker while browsing).

    Parameters
    ----------
    strands : (S, P, 3) or (B, S, P, 3) array, mesh units
    scalp : Scalp (with a head mesh: tested against the head surface)

    Returns
    -------
    (repaired strands, same shape; report dict with ``inside_before`` and
    ``inside_after`` (fractions of all points inside the head),
    ``segments_inside_after`` (fraction of all segments with a sample inside)
    and ``strands_shortened`` (fraction of strands ended early, the last resort))
    """
    x = np.array(strands, np.float64)
    shape = x.shape
    x = x.reshape(-1, shape[-2], 3)
    m = margin * scalp.radius
    # against the sphere a strand with every point and every segment outside is left exactly as it is
    # (each step below would move it by 0), so only the others (and a few clear ones) are repaired
    todo = np.arange(len(x)) if getattr(scalp, "head", None) is not None or x.shape[1] < 2 else \
        np.flatnonzero(~_clear_of_sphere(x, scalp))
    cut = np.zeros((len(x), max(x.shape[1] - 1, 0)), bool)
    shortened = np.zeros(len(x), bool)
    inside = after = 0  # points inside (Scalp.inside): only repaired strands can have any
    if len(todo):
        x[todo], cut[todo], shortened[todo], inside = _repair(x[todo], scalp, m, smooth)
        after = np.count_nonzero(scalp.inside(x[todo].reshape(-1, 3)))
    # (count_nonzero: a bool array's mean converts it to floats first)
    return x.reshape(shape), {"inside_before": inside / max(x.shape[0] * x.shape[1], 1),
                              "inside_after": after / max(x.shape[0] * x.shape[1], 1),
                              "segments_inside_after": np.count_nonzero(cut) / max(cut.size, 1),
                              "strands_shortened": np.count_nonzero(shortened) / max(len(x), 1)}


def _clear_of_sphere(x, scalp):
    """(N,) bool: strands (N, P >= 2, 3) whose every point and segment surely keeps the radius from the
    sphere's centre.

    On a segment ``|(1 - t) a + t b|^2 = (1 - t) |a|^2 + t |b|^2 - t (1 - t) |b - a|^2 >=
    min(|a|^2, |b|^2) - |b - a|^2 / 4`` (a, b from the centre), so a strand whose segments clear the
    sphere by that bound (most) cannot be moved by the repair, and has no point inside either.
    The others are repaired; those among them that were clear after all come out of it unchanged
    (no point and no segment sample is inside), so no closest points are needed.
    """
    d = x - scalp.center
    sq = np.einsum("npc,npc->np", d, d)
    e = d[:, 1:] - d[:, :-1]
    low = np.minimum(sq[:, :-1], sq[:, 1:])
    low -= 0.25 * np.einsum("nkc,nkc->nk", e, e)
    return (low >= scalp.radius ** 2 * (1.0 + 1e-12)).all(1)


def _repair(x, scalp, m, smooth):
    """The repair of strands (N, P, 3): (repaired, (N, P-1) segments still cut, (N,) shortened,
    how many points were inside)."""
    y, inside = _raise(x.reshape(-1, 3), scalp, m, count=True)
    y = y.reshape(x.shape)
    # smoothing weight per strand: how far it was moved, up to the margin (0 for a strand left alone,
    # so the weight, and the repair, change continuously with the strand)
    moved = y - x
    weight = np.minimum(1.0, np.sqrt(np.einsum("npc,npc->np", moved, moved).max(1)) / max(m, 1e-300))
    half = (0.5 * weight)[:, None, None]
    for _ in range(smooth):
        mid = 0.5 * (y[:, :-2] + y[:, 2:])
        y[:, 1:-1] += half * (mid - y[:, 1:-1])
        y = _raise(y.reshape(-1, 3), scalp, m).reshape(y.shape)
    x = y
    shortened = np.zeros(len(x), bool)
    cut = np.zeros((len(x), max(x.shape[1] - 1, 0)), bool)
    if x.shape[1] > 1:
        cut = _lift_segments(x, scalp, m)
        # the last resort: a strand still cutting through ends where its first cut segment starts
        shortened = cut.any(1)
        for i in np.flatnonzero(shortened):
            k = int(np.argmax(cut[i]))
            x[i, k + 1:] = x[i, k]
        if shortened.any():  # check them again (the others are unchanged)
            cut[shortened] = (_sample_heights(x[shortened], scalp) < -scalp.radius * 1e-9).any(2)
    return x, cut, shortened, inside


def _raise(points, scalp, m, count=False):
    """(N, 3) points inside the head moved out along the normal to min(m, RISE * depth) above it
    (and, with ``count``, how many were inside).

    Points outside are not moved, and a point just inside moves just out: the
    move grows from 0 with the depth, so repair is continuous in the strands.
    """
    p = np.asarray(points, np.float64).reshape(-1, 3)
    if getattr(scalp, "head", None) is None:  # the sphere: the normal is d / |d|, d from the centre
        d = p - scalp.center
        n = np.sqrt(np.einsum("ij,ij->i", d, d))
        h = n - scalp.radius
        # a move of exactly 0 for the points outside (no gathers: this runs on every point several times)
        low = h < -scalp.radius * 1e-9  # rounding at the surface (a root on it) is not inside
        d *= np.where(low, (np.minimum(m, -RISE * h) - h) / np.maximum(n, 1e-12), 0.0)[:, None]
        d += p
        return (d, np.count_nonzero(low)) if count else d
    h, normal = scalp.height_and_normal(p)
    low = h < -scalp.radius * 1e-9
    # a move of exactly 0 for the others (no gathers: this runs on every point several times a repair)
    out = p + np.where(low, np.minimum(m, -RISE * h) - h, 0.0)[:, None] * normal
    return (out, np.count_nonzero(low)) if count else out


SAMPLE_AT = (np.arange(SEGMENT_SAMPLES) + 1.0) / (SEGMENT_SAMPLES + 1.0)  # fractions along a segment
# |a + t e|^2 = |a|^2 + 2 t a.e + t^2 |e|^2 at each sample: (|a|^2, a.e, |e|^2) @ this
_SQUARED_AT = np.stack([np.ones(SEGMENT_SAMPLES), 2.0 * SAMPLE_AT, SAMPLE_AT ** 2])


def _segment_samples(x):
    """(N, P-1, k, 3) points evenly inside each segment of strands x (N, P, 3), and their fractions (k,)."""
    a, b = x[:, :-1, None, :], x[:, 1:, None, :]
    return a + SAMPLE_AT[:, None] * (b - a), SAMPLE_AT


def _sample_heights(x, scalp):
    """(N, P-1, k) heights (:meth:`Scalp.height`) of the :func:`_segment_samples` of strands x (N, P, 3)."""
    if getattr(scalp, "head", None) is not None:
        pts, _ = _segment_samples(x)
        return scalp.height(pts.reshape(-1, 3)).reshape(pts.shape[:3])
    # the sphere: |a + t e| - r from three dots per segment, without making the points
    a = x[:, :-1] - scalp.center
    e = x[:, 1:] - x[:, :-1]
    dots = np.empty(e.shape)
    for i, (u, v) in enumerate(((a, a), (a, e), (e, e))):
        np.einsum("nkc,nkc->nk", u, v, out=dots[..., i])
    h = (dots.reshape(-1, 3) @ _SQUARED_AT).reshape(e.shape[:2] + (SEGMENT_SAMPLES,))
    np.sqrt(np.maximum(h, 0.0, out=h), out=h)
    h -= scalp.radius
    return h


def _radial_exit(points, scalp, step=0.1, refine=6):
    """(N, 3) points inside moved outward from the scalp centre to the surface.

    Radially, not along the nearest normal: a chord through the nose or an
    ear then leaves on one side instead of being pushed back and forth
    between two. Marching in ``step`` r, then bisection. A point that has not
    left within three times its depth (plus 0.1 r) is moved along the normal
    instead, so no point is thrown far from the head.
    """
    p = np.asarray(points, np.float64)
    if not len(p) or getattr(scalp, "head", None) is None:  # a sphere: the normal is radial already
        return scalp.lift(p, 0.0) if len(p) else p.copy()
    u = p - scalp.center
    u = u / np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
    reach = 3.0 * np.abs(scalp.height(p)) + 0.1 * scalp.radius
    out = scalp.lift(p, 0.0)
    lo, hi = np.zeros(len(p)), np.full(len(p), np.nan)
    live = np.arange(len(p))
    k = 1
    while len(live):
        a = k * step * scalp.radius
        done = ~scalp.inside(p[live] + a * u[live, :])
        hi[live[done]] = a
        lo[live[~done]] = a
        live = live[~done & (a < reach[live])]
        k += 1
    ok = np.isfinite(hi)
    for _ in range(refine):  # bisection: the exit, not the next marching step
        mid = 0.5 * (lo[ok] + hi[ok])
        inside = scalp.inside(p[ok] + mid[:, None] * u[ok])
        lo[ok] = np.where(inside, mid, lo[ok])
        hi[ok] = np.where(inside, hi[ok], mid)
    out[ok] = p[ok] + hi[ok, None] * u[ok]
    return out


def _soft_power(sq):
    """|v| ** (2 * SOFT_POWER) from squared lengths |v|^2: two squarings (SOFT_POWER = 4), cheaper than pow."""
    sq2 = sq * sq
    return sq2 * sq2


def _lift_segments(x, scalp, m):
    """Lift segments of x (N, P, 3), in place, until none dips into the head; returns (N, P-1) still inside."""
    N, P, _ = x.shape
    head = getattr(scalp, "head", None) is not None
    live = np.arange(N)  # the strands to check: all, then those the last pass moved
    moved = np.zeros(N, bool)
    cut = np.zeros((N, P - 1), bool)
    for n_pass in range(SEGMENT_PASSES + 1):
        y = x[live]
        # a sample inside rises to min(margin / 2, RISE x depth) above the surface: clear of it, so the
        # passes converge, and by 0 at depth 0, so the repair stays continuous
        h = _sample_heights(y, scalp)
        bad = h < -scalp.radius * 1e-9
        hit = bad.any(2)
        rows = hit.any(1)
        if not rows.any() or n_pass == SEGMENT_PASSES:
            cut[live] = hit
            break
        moved[live[rows]] = True
        # Against the sphere only the strands with a sample inside move, and only they are checked again:
        # the raise below would leave the others where they are (a radially raised point stays out), so
        # a strand's clean check is final. Against a head mesh that raise can still move a point of a clean
        # strand (raised along one sample's normal, it may be below another's): every checked strand takes
        # it, and every strand a pass moved is checked once more at the end.
        if not head and not rows.all():
            live, y, h, bad = live[rows], y[rows], h[rows], bad[rows]
        push = np.zeros(bad.shape + (3,))
        seg, at = np.nonzero(bad.reshape(-1, bad.shape[2]))   # the samples inside (their points only)
        start = seg + seg // (P - 1)                            # segment -> its first point in y's rows
        flat = y.reshape(-1, 3)
        a = flat[start]
        q = a + SAMPLE_AT[at, None] * (flat[start + 1] - a)
        hb = h[bad]
        target = np.minimum(0.5 * m, -RISE * hb)
        if n_pass < NEAREST_PASSES:  # along the nearest normal first (the smallest lift)
            push[bad] = (target - hb)[:, None] * scalp.height_and_normal(q)[1]
        else:  # then radially, which cannot be pushed back and forth between two sides of a nose or an ear
            push[bad] = _radial_exit(q, scalp) + target[:, None] * scalp.outward(q) - q
        # the segment's lift: its samples' lifts weighted by a high power of their size (a soft
        # maximum: the deepest dominates), not an argmax, so the lift changes smoothly with the strand
        w = _soft_power(np.einsum("nkjc,nkjc->nkj", push, push))             # (n, P-1, k)
        total = w.sum(2)
        wn = w / np.maximum(total, 1e-300)[..., None]
        d = np.einsum("nkj,nkjc->nkc", wn, push)                             # (n, P-1, 3)
        tj = np.where(total > 0, wn @ SAMPLE_AT, 0.5)
        # a segment moves rigidly by d; the first one turns about its fixed root (its far end moves d / t)
        ends = np.zeros((len(y), P, 2, 3))
        ends[:, 1:, 0] = d                               # as the far end of segment k - 1
        ends[:, 1, 0] = d[:, 0] / tj[:, :1]
        ends[:, :-1, 1] = d                              # as the near end of segment k (never the root)
        ends[:, 0, 1] = 0.0
        # a point shared by two segments takes their lifts' soft maximum too
        we = _soft_power(np.einsum("nkjc,nkjc->nkj", ends, ends))
        move = np.einsum("npj,npjc->npc", we, ends) / np.maximum(we.sum(2), 1e-300)[..., None]
        # a moved end can land low where the head curves: back to the margin
        x[live] = _raise((y + move).reshape(-1, 3), scalp, m).reshape(y.shape)
        if head:
            live = live[rows]
    if head and moved.any():
        cut[moved] = (_sample_heights(x[moved], scalp) < -scalp.radius * 1e-9).any(2)
    return cut
