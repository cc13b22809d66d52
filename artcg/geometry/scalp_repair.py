"""Scalp repair after prediction: decoded strands are moved out of the head (generation, not extraction).

numpy only, so hosts (the Blender add-on vendors this file) repair strands the
same way as ``artcg generate``. Where numba is installed, the repair against the scalp sphere runs
compiled (:mod:`artcg.geometry.scalp_repair_jit`, imported on first use by
:func:`artcg.geometry.jit.compiled`, so this module needs numpy alone); ``ARTCG_NO_JIT=1`` in the
environment keeps it on numpy, the reference.
``scalp`` is an :class:`artcg.geometry.scalp.Scalp` (or anything with its ``height``,
``height_and_normal``, ``inside``, ``outward``, ``center``, ``radius`` and ``head``).
"""

from __future__ import annotations

import numpy as np

from . import jit
from .children import arc_parameter


REFINE = 4            # the repair works on each strand split into REFINE times as many segments (below)
SEGMENT_SAMPLES = 8   # points tested inside each segment (t = 1/9 .. 8/9)
SEGMENT_PASSES = 60   # lifts of segments that still cut through the head (most need 1-3)
RISE = 10.0           # a point at depth h inside rises to min(margin, RISE * h) above the surface
SOFT_POWER = 4        # soft maximum of lifts: weights |lift|^(2 * SOFT_POWER) (_soft_power squares twice)
NEAREST_PASSES = 6    # ... the first of them along the nearest normal, the rest radially


def push_outside(strands, scalp, margin=0.02, smooth=3, refine=REFINE):
    """Scalp repair after prediction: no strand point below the margin, and no strand inside the head.

    The repair works on a finer curve: each strand's segments split in ``refine`` equal pieces. A
    strand of 10 points samples long hair about 1 r apart, and the straight chord between two such
    samples on a curved head (a crown root and a point 48 degrees further down) passes up to 0.1 r
    under the scalp: for that chord to clear the head, its far end would have to stand some 0.5 r off
    it. On the finer curve the pieces in the head rise to the surface and the curve wraps the head,
    as the hair it samples does. The strand returned keeps its P points: they are put back on the
    repaired curve at the arc-length fractions they had on the strand (:func:`at_fractions`), so a
    strand the repair left alone comes back exactly, and its chords pass under the scalp no deeper
    than a chord of a curve lying on the head does (under the base cap, where cards are tucked too).
    ``refine`` = 1 repairs the strand's own segments (every chord clear of the head). (The decoded strands
    of a MakeHuman long hairstyle: with ``refine`` 1, 30 % of them moved over 0.2 r, 0.145 r on average,
    standing off the side of the head, and the drawn silhouette IoU of their cards fell from 0.873
    unrepaired to 0.809; with 4, 2.9 % moved over 0.2 r, 0.045 r on average, IoU 0.863.)

    On that curve:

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
    margin : float, scalp radii; smooth : int, smoothing passes
    refine : int >= 1, pieces each segment is split in for the repair

    Returns
    -------
    (repaired strands, same shape; report dict with ``inside_before`` and
    ``inside_after`` (fractions of all points inside the head),
    ``segments_inside_after`` (fraction of all segments with a sample inside)
    and ``strands_shortened`` (fraction of strands ended early, the last resort), all of them counted
    on the finer curve)
    """
    refine = int(refine)
    if refine < 1:
        raise ValueError(f"refine must be an integer >= 1 (pieces per segment), got {refine}")
    x = np.array(strands, np.float64)
    shape = x.shape
    x = np.ascontiguousarray(x.reshape(-1, shape[-2], 3))
    if refine == 1 or shape[-2] < 2:
        y, report = _push_outside(x, scalp, margin, smooth)
        return y.reshape(shape), report
    compiled = jit.compiled("scalp_repair_jit") if getattr(scalp, "head", None) is None and x.size else None
    if compiled is not None:  # the sphere, compiled: the same steps (its kernels' docstrings name them)
        counts = compiled.push_sphere_refined(x, scalp.center, scalp.radius, margin * scalp.radius, smooth, refine)
        return x.reshape(shape), _report((len(x), refine * (shape[-2] - 1) + 1), *counts)
    fine = subdivide(x, refine)
    y, report = _push_outside(fine.copy(), scalp, margin, smooth)
    # the others come back exactly as they were (and a strand with a NaN or infinite point, a broken decode,
    # as it came: it has no arc length to put its points back by)
    moved = np.flatnonzero((y != fine).any(axis=(1, 2)) & np.isfinite(x).all(axis=(1, 2)))
    if len(moved):
        placed = at_fractions(y[moved], arc_parameter(x[moved]))
        # a point put between two samples of a piece can sit a hair under the surface: raised as any point is
        x[moved] = _raise(placed.transpose(2, 1, 0), scalp, margin * scalp.radius).transpose(2, 1, 0)
    return x.reshape(shape), report


def subdivide(strands, pieces):
    """(N, pieces (P - 1) + 1, 3): strands (N, P, 3) with every segment split in ``pieces`` equal parts
    (the strand's own points kept, every ``pieces``-th)."""
    x = np.asarray(strands, np.float64)
    n, p = x.shape[:2]
    t = np.arange(pieces) / pieces
    a = x[:, :-1, None]
    out = np.empty((n, pieces * (p - 1) + 1, 3))
    out[:, :-1] = (a + t[None, None, :, None] * (x[:, 1:, None] - a)).reshape(n, -1, 3)
    out[:, -1] = x[:, -1]
    return out


def at_fractions(curves, fractions):
    """(N, k, 3) points of polylines ``curves`` (N, K, 3) at arc-length fractions (N, k) of each (0: its
    first point, 1: its last)."""
    c = np.asarray(curves, np.float64)
    n, K = c.shape[:2]
    cum = np.zeros((n, K))
    np.cumsum(_lengths(c), axis=1, out=cum[:, 1:])
    s = np.asarray(fractions, np.float64) * cum[:, -1:]                                     # (N, k) arc wanted
    # the segment each lands in: the last point at or before it (a curve with no length: its first), by one
    # search over the rows laid end to end (each row's arcs lifted above the row before's)
    lift = np.arange(n)[:, None] * (cum[:, -1:].max() + 1.0)
    j = np.searchsorted((cum + lift).ravel(), (s + lift).ravel(), side="right").reshape(s.shape) - 1
    rows = np.arange(n)[:, None]
    j = np.clip(j - rows * K, 0, K - 2)
    lo, hi = cum[rows, j], cum[rows, j + 1]
    t = np.clip(np.where(hi > lo, (s - lo) / np.where(hi > lo, hi - lo, 1.0), 0.0), 0.0, 1.0)
    a = c[rows, j]
    return a + t[..., None] * (c[rows, j + 1] - a)


def _lengths(x):
    """(N, P - 1) segment lengths of polylines x (N, P, 3) (an einsum: np.linalg.norm over a last axis of 3
    costs several times as much)."""
    d = np.diff(x, axis=1)
    return np.sqrt(np.einsum("npc,npc->np", d, d))


def _push_outside(x, scalp, margin, smooth):
    """The repair of strands x (N, P, 3) (C-contiguous float64, repaired in place where compiled):
    (repaired (N, P, 3), report)."""
    m = margin * scalp.radius
    compiled = jit.compiled("scalp_repair_jit") if getattr(scalp, "head", None) is None and x.size else None
    if compiled is not None:  # the sphere, compiled: the same steps, in place, and the report's counts
        inside, after, cut, shortened = compiled.push_sphere(x, scalp.center, scalp.radius, m, smooth)
        return x, _report(x.shape, inside, after, cut, shortened)
    # the repair works on coordinate planes (3, points, strands): every step is then a contiguous run over
    # the strands, also where it slices along them, instead of a strided view with a last axis of 3
    X = np.array(x.transpose(2, 1, 0), order="C")
    # against the sphere a strand with every point and every segment outside is left exactly as it is
    # (each step below would move it by 0), so only the others (and a few clear ones) are repaired
    todo = np.arange(len(x)) if getattr(scalp, "head", None) is not None or x.shape[1] < 2 else \
        np.flatnonzero(~_clear_of_sphere(X, scalp))
    cut = 0
    shortened = inside = after = 0  # points inside: only repaired strands can have any
    if len(todo):
        Y, cut, shortened, inside = _repair(X[:, :, todo], scalp, m, smooth)
        x[todo] = Y.transpose(2, 1, 0)
        after = np.count_nonzero(_heights(Y, scalp) < -scalp.radius * 1e-9)
        cut, shortened = np.count_nonzero(cut), np.count_nonzero(shortened)
    # (count_nonzero: a bool array's mean converts it to floats first)
    return x, _report(x.shape, inside, after, cut, shortened)


def _report(shape, inside, after, cut, shortened):
    """push_outside's report for strands of shape (N, P, 3) from its counts."""
    n_points = max(shape[0] * shape[1], 1)
    return {"inside_before": inside / n_points,
            "inside_after": after / n_points,
            "segments_inside_after": cut / max(shape[0] * (shape[1] - 1), 1),
            "strands_shortened": shortened / max(shape[0], 1)}


def _from_center(X, scalp):
    """Planes X (3, ...) relative to the scalp centre."""
    return X - scalp.center.reshape((3,) + (1,) * (X.ndim - 1))


def _dot(a, b):
    """(...) dot products of planes a, b (3, ...)."""
    return np.einsum("i...,i...->...", a, b)


def _points(X):
    """(M, 3) points (a view) of planes X (3, ...)."""
    return X.reshape(3, -1).T


def _heights(X, scalp):
    """(...) heights (:meth:`artcg.geometry.scalp.Scalp.height`) of the points of planes X (3, ...)."""
    if getattr(scalp, "head", None) is not None:
        return scalp.height(_points(X)).reshape(X.shape[1:])
    d = _from_center(X, scalp)
    return np.sqrt(_dot(d, d)) - scalp.radius


def _clear_of_sphere(X, scalp):
    """(N,) bool: strands, planes X (3, P >= 2, N), whose every point and segment surely keeps the radius
    from the sphere's centre.

    On a segment ``|(1 - t) a + t b|^2 = (1 - t) |a|^2 + t |b|^2 - t (1 - t) |b - a|^2 >=
    min(|a|^2, |b|^2) - |b - a|^2 / 4`` (a, b from the centre), so a strand whose segments clear the
    sphere by that bound (most) cannot be moved by the repair, and has no point inside either.
    The others are repaired; those among them that were clear after all come out of it unchanged
    (no point and no segment sample is inside), so no closest points are needed.
    """
    d = _from_center(X, scalp)
    sq = _dot(d, d)
    e = d[:, 1:] - d[:, :-1]
    low = np.minimum(sq[:-1], sq[1:])
    low -= 0.25 * _dot(e, e)
    return (low >= scalp.radius ** 2 * (1.0 + 1e-12)).all(0)


def _repair(X, scalp, m, smooth):
    """The repair of strands, planes X (3, P, N): (repaired planes, (P-1, N) segments still cut,
    (N,) shortened, how many points were inside). numpy, vectorised over the strands: the reference of
    :func:`artcg.geometry.scalp_repair_jit.repair_sphere`."""
    Y, inside = _raise(X, scalp, m, count=True)
    # smoothing weight per strand: how far it was moved, up to the margin (0 for a strand left alone,
    # so the weight, and the repair, change continuously with the strand)
    moved = Y - X
    half = 0.5 * np.minimum(1.0, np.sqrt(_dot(moved, moved).max(0)) / max(m, 1e-300))
    for _ in range(smooth):
        mid = 0.5 * (Y[:, :-2] + Y[:, 2:])
        Y[:, 1:-1] += half * (mid - Y[:, 1:-1])
        Y = _raise(Y, scalp, m)
    _, P, N = Y.shape
    shortened = np.zeros(N, bool)
    cut = np.zeros((max(P - 1, 0), N), bool)
    if P > 1:
        cut = _lift_segments(Y, scalp, m)
        # the last resort: a strand still cutting through ends where its first cut segment starts
        shortened = cut.any(0)
        for i in np.flatnonzero(shortened):
            k = int(np.argmax(cut[:, i]))
            Y[:, k + 1:, i] = Y[:, k, i, None]
        if shortened.any():  # check them again (the others are unchanged)
            cut[:, shortened] = (_sample_heights(Y[:, :, shortened], scalp) < -scalp.radius * 1e-9).any(0)
    return Y, cut, shortened, inside


def _raise(X, scalp, m, count=False):
    """Points of planes X (3, ...) inside the head moved out along the normal to min(m, RISE * depth)
    above it (and, with ``count``, how many were inside).

    Points outside are not moved, and a point just inside moves just out: the
    move grows from 0 with the depth, so repair is continuous in the strands.
    With none inside X itself is returned.
    """
    if getattr(scalp, "head", None) is None:  # the sphere: the normal is d / |d|, d from the centre
        d = _from_center(X, scalp)
        n = np.sqrt(_dot(d, d))
        h = n - scalp.radius
        # a move of exactly 0 for the points outside (no gathers: this runs on every point several times)
        low = h < -scalp.radius * 1e-9  # rounding at the surface (a root on it) is not inside
        if not low.any():  # (four raises in ten, after smoothing and after lifts)
            return (X, 0) if count else X
        d *= np.where(low, (np.minimum(m, -RISE * h) - h) / np.maximum(n, 1e-12), 0.0)
        d += X
        return (d, np.count_nonzero(low)) if count else d
    h, normal = scalp.height_and_normal(_points(X))
    low = h < -scalp.radius * 1e-9
    # a move of exactly 0 for the others (no gathers: this runs on every point several times a repair)
    out = X + (np.where(low, np.minimum(m, -RISE * h) - h, 0.0)[:, None] * normal).T.reshape(X.shape)
    return (out, np.count_nonzero(low)) if count else out


SAMPLE_AT = (np.arange(SEGMENT_SAMPLES) + 1.0) / (SEGMENT_SAMPLES + 1.0)  # fractions along a segment
# |a + t e|^2 = |a|^2 + 2 t a.e + t^2 |e|^2 at each sample: this @ (|a|^2, a.e, |e|^2)
_SQUARED_AT = np.stack([np.ones(SEGMENT_SAMPLES), 2.0 * SAMPLE_AT, SAMPLE_AT ** 2], axis=1)


def _samples(X):
    """Planes (3, k, P-1, N) of points evenly inside each segment of strands, planes X (3, P, N)."""
    a = X[:, None, :-1]
    return a + SAMPLE_AT[:, None, None] * (X[:, None, 1:] - a)


def _segment_samples(x):
    """(N, P-1, k, 3) points evenly inside each segment of strands x (N, P, 3), and their fractions (k,)."""
    return _samples(np.asarray(x, np.float64).transpose(2, 1, 0)).transpose(3, 2, 1, 0), SAMPLE_AT


def _sample_heights(X, scalp):
    """(k, P-1, N) heights (:meth:`artcg.geometry.scalp.Scalp.height`) of the :func:`_samples` of strands, planes X (3, P, N)."""
    if getattr(scalp, "head", None) is not None:
        return _heights(_samples(X), scalp)
    # the sphere: |a + t e| - r from three dots per segment, without making the points
    a = _from_center(X[:, :-1], scalp)
    e = X[:, 1:] - X[:, :-1]
    dots = np.empty((3,) + e.shape[1:])
    for i, (u, v) in enumerate(((a, a), (a, e), (e, e))):
        np.einsum("i...,i...->...", u, v, out=dots[i])
    h = (_SQUARED_AT @ dots.reshape(3, -1)).reshape((SEGMENT_SAMPLES,) + e.shape[1:])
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


def _lift_segments(X, scalp, m):
    """Lift segments of strands, planes X (3, P, N), in place, until none dips into the head; returns
    (P-1, N) still inside."""
    _, P, N = X.shape
    head = getattr(scalp, "head", None) is not None
    live = np.arange(N)  # the strands to check: all, then those the last pass moved
    moved = np.zeros(N, bool)
    cut = np.zeros((P - 1, N), bool)
    for n_pass in range(SEGMENT_PASSES + 1):
        y = X[:, :, live]
        # a sample inside rises to min(margin / 2, RISE x depth) above the surface: clear of it, so the
        # passes converge, and by 0 at depth 0, so the repair stays continuous
        h = _sample_heights(y, scalp)                       # (k, P-1, n)
        bad = h < -scalp.radius * 1e-9
        hit = bad.any(0)
        rows = hit.any(0)
        if not rows.any() or n_pass == SEGMENT_PASSES:
            cut[:, live] = hit
            break
        moved[live[rows]] = True
        # Against the sphere only the strands with a sample inside move, and only they are checked again:
        # the raise below would leave the others where they are (a radially raised point stays out), so
        # a strand's clean check is final. Against a head mesh that raise can still move a point of a clean
        # strand (raised along one sample's normal, it may be below another's): every checked strand takes
        # it, and every strand a pass moved is checked once more at the end.
        if not head and not rows.all():
            live, y, h, bad = live[rows], y[:, :, rows], h[:, :, rows], bad[:, :, rows]
        at, seg, col = np.nonzero(bad)                      # the samples inside (their points only)
        a = y[:, seg, col]
        q = (a + SAMPLE_AT[at] * (y[:, seg + 1, col] - a)).T
        hb = h[bad]
        target = np.minimum(0.5 * m, -RISE * hb)
        if n_pass < NEAREST_PASSES:  # along the nearest normal first (the smallest lift)
            lift = (target - hb)[:, None] * scalp.height_and_normal(q)[1]
        else:  # then radially, which cannot be pushed back and forth between two sides of a nose or an ear
            lift = _radial_exit(q, scalp) + target[:, None] * scalp.outward(q) - q
        push = np.zeros((3,) + bad.shape)
        push[:, bad] = lift.T
        # the segment's lift: its samples' lifts weighted by a high power of their size (a soft
        # maximum: the deepest dominates), not an argmax, so the lift changes smoothly with the strand
        w = _soft_power(_dot(push, push))                   # (k, P-1, n)
        total = w.sum(0)
        w /= np.maximum(total, 1e-300)
        d = np.einsum("kpn,ckpn->cpn", w, push)             # (3, P-1, n)
        tj = np.where(total > 0, (SAMPLE_AT @ w.reshape(SEGMENT_SAMPLES, -1)).reshape(total.shape), 0.5)
        # a segment moves rigidly by d; the first one turns about its fixed root (its far end moves d / t)
        ends = np.zeros((2, 3, P, len(live)))
        ends[0, :, 1:] = d                               # as the far end of segment k - 1
        ends[0, :, 1] = d[:, 0] / tj[0]
        ends[1, :, :-1] = d                              # as the near end of segment k (never the root)
        ends[1, :, 0] = 0.0
        # a point shared by two segments takes their lifts' soft maximum too
        we = _soft_power(np.einsum("ecpn,ecpn->epn", ends, ends))
        move = np.einsum("epn,ecpn->cpn", we, ends) / np.maximum(we.sum(0), 1e-300)
        # a moved end can land low where the head curves: back to the margin
        X[:, :, live] = _raise(y + move, scalp, m)
        if head:
            live = live[rows]
    if head and moved.any():
        cut[:, moved] = (_sample_heights(X[:, :, moved], scalp) < -scalp.radius * 1e-9).any(0)
    return cut
