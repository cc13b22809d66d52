"""Scalp repair against the scalp sphere compiled with numba.

:func:`artcg.geometry.scalp_repair.push_outside` calls :func:`push_sphere` for a scalp without a head
mesh when numba is installed and ``ARTCG_NO_JIT`` is not set. The numpy path in scalp_repair.py stays
the reference, and the only path of hosts without numba: the Blender add-on vendors scalp_repair.py,
not this module (:func:`artcg.geometry.jit.compiled` imports it on first use, with importlib). This module
exists for speed: the numpy path is vectorised over strands, so its time is the few hundred numpy
calls of its passes (about 1 ms for a hairstyle of 342 strands x 10 points), while compiled code runs
the same arithmetic in about a tenth of that.

Against the sphere every step of the repair is per strand: the raises move points one by one, the
smoothing and its weight are per strand, and a strand leaves numpy's vectorised segment passes once
a pass finds no sample of it inside (the raise leaves a clean strand where it is, so that check is
final), so the pass index it sees is its own pass count; the last resort (shortening) and its check
are per strand too. So here the raises and the smoothing run on planes of all the strands to repair,
as numpy's, and the segment passes one strand at a time, each strand through the numpy path's steps,
with the same thresholds and floors; RISE, NEAREST_PASSES, SEGMENT_PASSES and SAMPLE_AT are read from
scalp_repair on every call, not copied. Where a point or sample is beyond the radius (squared, with a
margin far beyond rounding) its square root is not taken: it cannot be inside. The two paths agree to
rounding (tests/test_scalp_repair_jit.py), except where rounding decides: a strand balanced on an
unstable equilibrium (along a line through the centre, say) goes either way on either path.
Arithmetic is float64; mesh units throughout.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import scalp_repair

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")  # x / 0 is inf or NaN, as in numpy: no checks


@_jit
def _raise(y, cx, cy, cz, r, m, rise):
    """Points y (P, 3) inside the sphere (height < -r 1e-9) moved out radially to min(m, RISE depth) above
    it (``rise``: RISE), in place (:func:`artcg.geometry.scalp_repair._raise`); returns how many were inside."""
    low = -r * 1e-9
    r2 = r * r
    count = 0
    for p in range(y.shape[0]):
        d0 = y[p, 0] - cx
        d1 = y[p, 1] - cy
        d2 = y[p, 2] - cz
        dd = d0 * d0 + d1 * d1 + d2 * d2
        if dd > r2:  # then sqrt(dd) - r > -r 1e-15: surely not inside (no square root for most points)
            continue
        n = math.sqrt(dd)
        h = n - r
        if h < low:
            f = (min(m, -rise * h) - h) / max(n, 1e-12)
            y[p, 0] = d0 * f + y[p, 0]
            y[p, 1] = d1 * f + y[p, 1]
            y[p, 2] = d2 * f + y[p, 2]
            count += 1
    return count


@_jit
def _raise_planes(Y, cx, cy, cz, r, m, rise):
    """:func:`_raise` of all points of planes Y (3, P, n), in place, as numpy's: every point moves by its
    offset from the centre times a factor, 0 for the points outside (a loop over the strands without
    branches, which the compiler vectorises). Returns how many were inside."""
    _, P, n = Y.shape
    low = -r * 1e-9
    count = 0
    for p in range(P):
        for i in range(n):
            d0 = Y[0, p, i] - cx
            d1 = Y[1, p, i] - cy
            d2 = Y[2, p, i] - cz
            nd = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            h = nd - r
            inside = h < low
            f = (min(m, -rise * h) - h) / max(nd, 1e-12) if inside else 0.0
            Y[0, p, i] = d0 * f + Y[0, p, i]
            Y[1, p, i] = d1 * f + Y[1, p, i]
            Y[2, p, i] = d2 * f + Y[2, p, i]
            count += inside
    return count


@_jit
def _smooth_planes(Y, half, prev):
    """One smoothing sweep of planes Y (3, P, n), in place: each interior point moves ``half`` (n,) of the
    way to its neighbours' midpoint, taken from the points before the sweep (prev (n,): work space)."""
    _, P, n = Y.shape
    for c in range(3):
        for i in range(n):
            prev[i] = Y[c, 0, i]
        for p in range(1, P - 1):
            for i in range(n):
                cur = Y[c, p, i]
                Y[c, p, i] = cur + half[i] * (0.5 * (prev[i] + Y[c, p + 1, i]) - cur)
                prev[i] = cur


@_jit
def _inside_count(y, cx, cy, cz, r):
    """How many points y (P, 3) are inside the sphere (height < -r 1e-9: push_outside's ``inside_after``)."""
    low = -r * 1e-9
    count = 0
    for p in range(y.shape[0]):
        d0 = y[p, 0] - cx
        d1 = y[p, 1] - cy
        d2 = y[p, 2] - cz
        dd = d0 * d0 + d1 * d1 + d2 * d2
        if dd <= r * r and math.sqrt(dd) - r < low:  # (beyond r^2 surely not inside, as in _raise)
            count += 1
    return count


@_jit
def _clear(xs, i, cx, cy, cz, r):
    """Whether every point and segment of strand i of xs (N, P >= 2, 3) surely keeps the radius from the
    centre (:func:`artcg.geometry.scalp_repair._clear_of_sphere`: on every segment, a, b from the centre,
    min(|a|^2, |b|^2) - |b - a|^2 / 4 >= r^2 (1 + 1e-12))."""
    bound = r ** 2 * (1.0 + 1e-12)
    a0 = xs[i, 0, 0] - cx
    a1 = xs[i, 0, 1] - cy
    a2 = xs[i, 0, 2] - cz
    sa = a0 * a0 + a1 * a1 + a2 * a2
    for p in range(1, xs.shape[1]):
        b0 = xs[i, p, 0] - cx
        b1 = xs[i, p, 1] - cy
        b2 = xs[i, p, 2] - cz
        sb = b0 * b0 + b1 * b1 + b2 * b2
        e0 = b0 - a0
        e1 = b1 - a1
        e2 = b2 - a2
        if not min(sa, sb) - 0.25 * (e0 * e0 + e1 * e1 + e2 * e2) >= bound:
            return False
        a0, a1, a2, sa = b0, b1, b2, sb
    return True


@_jit
def _sample_heights(y, cx, cy, cz, r, at, h, hit):
    """Which segments of the points y (P, 3) have one of their k samples (at fractions ``at``) inside,
    height < -r 1e-9 (:func:`artcg.geometry.scalp_repair._sample_heights`: |a + t e| - r from three dots):
    hit (P-1,), filled; returns whether any has. On a segment hit h (P-1, k) holds the heights of its
    samples inside and +inf for the others (which the lifts leave out)."""
    low = -r * 1e-9
    lim = r + low
    # |a + t e|^2 at or beyond this is surely not inside (its root exceeds r + low by ~5e-13 r, far beyond
    # rounding): the exact test, square root and all, only for the samples nearer
    near2 = lim * lim * (1.0 + 1e-12)
    k_n = at.shape[0]
    found = False
    for s in range(y.shape[0] - 1):
        a0 = y[s, 0] - cx
        a1 = y[s, 1] - cy
        a2 = y[s, 2] - cz
        e0 = y[s + 1, 0] - y[s, 0]
        e1 = y[s + 1, 1] - y[s, 1]
        e2 = y[s + 1, 2] - y[s, 2]
        aa = a0 * a0 + a1 * a1 + a2 * a2
        ae = a0 * e0 + a1 * e1 + a2 * e2
        ee = e0 * e0 + e1 * e1 + e2 * e2
        # all of the segment keeps |a + t e|^2 >= min(|a|^2, |b|^2) - |e|^2 / 4 (see _clear): with that
        # beyond near2 by far more than the samples' rounding (most segments), none is near
        bb = aa + 2.0 * ae + ee
        if min(aa, bb) - 0.25 * ee > near2 + 1e-12 * (aa + bb + ee):
            hit[s] = False
            continue
        near = False
        for k in range(k_n):
            t = at[k]
            near |= aa + 2.0 * t * ae + t * t * ee < near2  # (a NaN is not near, nor inside in numpy)
        inside = False
        if near:
            for k in range(k_n):
                t = at[k]
                sq = aa + 2.0 * t * ae + t * t * ee
                h[s, k] = np.inf
                if sq < near2:
                    hk = math.sqrt(max(sq, 0.0)) - r
                    if hk < low:
                        h[s, k] = hk
                        inside = True
        hit[s] = inside
        found |= inside
    return found


@_jit
def _soft_power(sq):
    """|v| ** (2 * SOFT_POWER) from a squared length (two squarings: SOFT_POWER = 4)."""
    sq2 = sq * sq
    return sq2 * sq2


@_jit
def _lift_pass(y, cx, cy, cz, r, m, rise, nearest, at, h, hit, n_pass, w, push, d, tj, move):
    """One pass of :func:`artcg.geometry.scalp_repair._lift_segments` on a strand y (P, 3) with a sample
    inside, in place: every segment lifted by the soft maximum of its inside samples' lifts (along the
    normal before NEAREST_PASSES, then radially to the surface plus the target), each point by the soft
    maximum of its two segments' moves (a first segment turns about the root, which stays), then the raise.
    h (P-1, k), hit (P-1,): its samples' heights and which segments have one inside (:func:`_sample_heights`);
    w (k,), push (k, 3), d (P-1, 3), tj (P-1,), move (P, 3): work space."""
    P = y.shape[0]
    k_n = at.shape[0]
    low = -r * 1e-9
    for s in range(P - 1):
        if not hit[s]:  # no sample inside: every weight 0, so d = 0 and tj = 0.5 there, as numpy's
            d[s, 0] = 0.0
            d[s, 1] = 0.0
            d[s, 2] = 0.0
            tj[s] = 0.5
            continue
        for k in range(k_n):
            hb = h[s, k]
            if not hb < low:
                w[k] = 0.0
                push[k, 0] = 0.0
                push[k, 1] = 0.0
                push[k, 2] = 0.0
                continue
            t = at[k]
            q0 = y[s, 0] + t * (y[s + 1, 0] - y[s, 0])
            q1 = y[s, 1] + t * (y[s + 1, 1] - y[s, 1])
            q2 = y[s, 2] + t * (y[s + 1, 2] - y[s, 2])
            target = min(0.5 * m, -rise * hb)
            e0 = q0 - cx
            e1 = q1 - cy
            e2 = q2 - cz
            n = math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
            g = max(n, 1e-12)
            u0 = e0 / g  # the normal, radial on the sphere (Scalp.height_and_normal, Scalp.outward)
            u1 = e1 / g
            u2 = e2 / g
            if n_pass < nearest:  # along the nearest normal
                l0 = (target - hb) * u0
                l1 = (target - hb) * u1
                l2 = (target - hb) * u2
            else:  # radially: to the surface (_radial_exit: Scalp.lift(q, 0.0)), then the target outward
                hq = n - r
                x0, x1, x2 = q0, q1, q2
                if hq < 0.0:
                    x0 = q0 + (0.0 - hq) * u0
                    x1 = q1 + (0.0 - hq) * u1
                    x2 = q2 + (0.0 - hq) * u2
                l0 = (x0 + target * u0) - q0
                l1 = (x1 + target * u1) - q1
                l2 = (x2 + target * u2) - q2
            push[k, 0] = l0
            push[k, 1] = l1
            push[k, 2] = l2
            w[k] = _soft_power(l0 * l0 + l1 * l1 + l2 * l2)
        # the segment's lift: the soft maximum of its samples' lifts
        total = 0.0
        for k in range(k_n):
            total += w[k]
        floor = max(total, 1e-300)
        d0 = 0.0
        d1 = 0.0
        d2 = 0.0
        tw = 0.0
        for k in range(k_n):
            wk = w[k] / floor
            d0 += wk * push[k, 0]
            d1 += wk * push[k, 1]
            d2 += wk * push[k, 2]
            tw += at[k] * wk
        d[s, 0] = d0
        d[s, 1] = d1
        d[s, 2] = d2
        tj[s] = tw if total > 0 else 0.5
    # each point: the soft maximum of its moves as the far end of segment p - 1 (the first segment's far
    # end turns about the root: d / t) and as the near end of segment p (never the root)
    for p in range(P):
        f0 = 0.0
        f1 = 0.0
        f2 = 0.0
        if p == 1:
            f0 = d[0, 0] / tj[0]
            f1 = d[0, 1] / tj[0]
            f2 = d[0, 2] / tj[0]
        elif p > 1:
            f0 = d[p - 1, 0]
            f1 = d[p - 1, 1]
            f2 = d[p - 1, 2]
        n0 = 0.0
        n1 = 0.0
        n2 = 0.0
        if 1 <= p <= P - 2:
            n0 = d[p, 0]
            n1 = d[p, 1]
            n2 = d[p, 2]
        we0 = _soft_power(f0 * f0 + f1 * f1 + f2 * f2)
        we1 = _soft_power(n0 * n0 + n1 * n1 + n2 * n2)
        floor = max(we0 + we1, 1e-300)
        move[p, 0] = (we0 * f0 + we1 * n0) / floor
        move[p, 1] = (we0 * f1 + we1 * n1) / floor
        move[p, 2] = (we0 * f2 + we1 * n2) / floor
    for p in range(P):  # a moved end can land low where the head curves: back to the margin
        y[p, 0] = y[p, 0] + move[p, 0]
        y[p, 1] = y[p, 1] + move[p, 1]
        y[p, 2] = y[p, 2] + move[p, 2]
    _raise(y, cx, cy, cz, r, m, rise)


@_jit
def _lift_strand(y, cx, cy, cz, r, m, rise, nearest, passes, at, h, hit, w, push, d, tj, move):
    """The segment lifts of one raised and smoothed strand y (P >= 2, 3), in place, and the last resort
    (:func:`artcg.geometry.scalp_repair._lift_segments` and the end of ``_repair`` for one strand): returns
    whether it was shortened; hit (P-1,) ends as its segments still cut."""
    P = y.shape[0]
    # a strand with no sample inside is done (the raise would not move it), so the pass index numpy's
    # vectorised passes give it is its own count
    for n_pass in range(passes + 1):
        if not _sample_heights(y, cx, cy, cz, r, at, h, hit) or n_pass == passes:
            break
        _lift_pass(y, cx, cy, cz, r, m, rise, nearest, at, h, hit, n_pass, w, push, d, tj, move)
    # the last resort: a strand still cutting through ends where its first cut segment starts
    first = -1
    for s in range(P - 1):
        if hit[s]:
            first = s
            break
    if first < 0:
        return False
    for p in range(first + 1, P):
        y[p, 0] = y[first, 0]
        y[p, 1] = y[first, 1]
        y[p, 2] = y[first, 2]
    _sample_heights(y, cx, cy, cz, r, at, h, hit)  # checked again
    return True


@_jit
def _strands(xs, cx, cy, cz, r, m, smooth, rise, nearest, passes, at, skip_clear, cut, shortened):
    """The repair of strands xs (N, P, 3), in place (:func:`artcg.geometry.scalp_repair._repair`); with
    ``skip_clear`` those surely clear of the sphere (:func:`_clear`, P >= 2) are left out, as push_outside
    leaves them out. Fills cut (N, P-1) and shortened (N,) (False for the strands left out); returns the
    counts (points inside before, points inside after, segments still cut, strands shortened).

    The raises and the smoothing run on planes (3, P, n) of the strands to repair, vectorised as
    numpy's; the segment passes strand by strand."""
    N, P, _ = xs.shape
    todo = np.empty(N, np.int64)
    n = 0
    for i in range(N):
        if not (skip_clear and P >= 2 and _clear(xs, i, cx, cy, cz, r)):
            todo[n] = i
            n += 1
    X = np.empty((3, P, n))
    for j in range(n):
        for p in range(P):
            for c in range(3):
                X[c, p, j] = xs[todo[j], p, c]
    Y = X.copy()
    inside = _raise_planes(Y, cx, cy, cz, r, m, rise)
    # smoothing weight per strand: how far it was moved, up to the margin
    far = np.zeros(n)
    for p in range(P):
        for j in range(n):
            v0 = Y[0, p, j] - X[0, p, j]
            v1 = Y[1, p, j] - X[1, p, j]
            v2 = Y[2, p, j] - X[2, p, j]
            v = v0 * v0 + v1 * v1 + v2 * v2
            if v > far[j] or v != v:  # (np.maximum: a NaN wins, and stays)
                far[j] = v
    half = np.empty(n)
    for j in range(n):
        q = math.sqrt(far[j]) / max(m, 1e-300)
        half[j] = 0.5 * (q if q < 1.0 or q != q else 1.0)  # (np.minimum(1.0, q): a NaN wins)
    for _ in range(smooth):
        _smooth_planes(Y, half, far)
        _raise_planes(Y, cx, cy, cz, r, m, rise)
    k = at.shape[0]
    s_n = max(P - 1, 0)
    y = np.empty((P, 3))
    h = np.empty((s_n, k))
    hit = np.zeros(s_n, np.bool_)
    w = np.empty(k)
    push = np.empty((k, 3))
    d = np.empty((s_n, 3))
    tj = np.empty(s_n)
    move = np.empty((P, 3))
    after = 0
    n_cut = 0
    n_short = 0
    for j in range(n):
        i = todo[j]
        for p in range(P):
            for c in range(3):
                y[p, c] = Y[c, p, j]
        if P >= 2:
            short = _lift_strand(y, cx, cy, cz, r, m, rise, nearest, passes, at, h, hit, w, push, d, tj, move)
            shortened[i] = short
            if short:
                n_short += 1
            for s in range(s_n):
                cut[i, s] = hit[s]
                if hit[s]:
                    n_cut += 1
        after += _inside_count(y, cx, cy, cz, r)
        for p in range(P):
            for c in range(3):
                xs[i, p, c] = y[p, c]
    return inside, after, n_cut, n_short


def _run(x, center, radius, m, smooth, skip_clear):
    """:func:`_strands` on strands x (N, P, 3) float64 C-contiguous, in place: (cut (N, P-1), shortened (N,),
    the four counts)."""
    N, P, _ = x.shape
    c = np.asarray(center, np.float64).reshape(3)
    cut = np.zeros((N, max(P - 1, 0)), bool)
    shortened = np.zeros(N, bool)
    rise, nearest, passes, at = _constants()
    counts = _strands(x, float(c[0]), float(c[1]), float(c[2]), float(radius), float(m), int(smooth), rise,
                      nearest, passes, at, skip_clear, cut, shortened)
    return cut, shortened, counts


def repair_sphere(X, center, radius, m, smooth):
    """:func:`artcg.geometry.scalp_repair._repair` against the sphere (``scalp.head is None``), compiled.

    Parameters
    ----------
    X : (3, P, N) float, the strands' coordinate planes (point p of strand i at X[:, p, i]), mesh units
    center : (3,) float, the sphere's centre, mesh units
    radius : float, mesh units
    m : float, the margin in mesh units (margin * radius)
    smooth : int, smoothing sweeps

    Returns
    -------
    (Y (3, P, N) float64 the repaired planes, cut (P-1, N) bool the segments still with a sample inside,
    shortened (N,) bool the strands ended early, inside: int how many points of X were inside)
    """
    x = np.array(np.asarray(X, np.float64).transpose(2, 1, 0), order="C")
    cut, shortened, counts = _run(x, center, radius, m, smooth, False)
    return np.array(x.transpose(2, 1, 0), order="C"), np.array(cut.T, order="C"), shortened, int(counts[0])


def push_sphere(x, center, radius, m, smooth):
    """:func:`artcg.geometry.scalp_repair.push_outside` against the sphere, compiled, on strands x (N, P, 3)
    float64 C-contiguous, mesh units, repaired in place: the strands that surely keep clear of the sphere
    (:func:`artcg.geometry.scalp_repair._clear_of_sphere`, P >= 2) are left as they are, the others
    repaired (:func:`repair_sphere`).

    Returns
    -------
    (points inside before, points inside after, segments still cut, strands shortened): ints, the
    counts of push_outside's report
    """
    _, _, counts = _run(x, center, radius, m, smooth, True)
    return tuple(int(v) for v in counts)


def push_sphere_refined(x, center, radius, m, smooth, pieces):
    """:func:`artcg.geometry.scalp_repair.push_outside` with ``refine`` = ``pieces`` > 1 against the sphere,
    compiled, on strands x (N, P >= 2, 3) float64 C-contiguous, repaired in place: the strands that surely
    keep clear of the sphere are left as they are (their finer curve is clear too: its pieces lie on their
    segments); the others are split (:func:`subdivide`), repaired (:func:`push_sphere`) and put back on
    their repaired curve (:func:`put_back`). Returns push_sphere's four counts on the finer curves (the
    clear strands' are 0)."""
    c = np.asarray(center, np.float64).reshape(3)
    todo = _not_clear(x, float(c[0]), float(c[1]), float(c[2]), float(radius))
    if not len(todo):
        return 0, 0, 0, 0
    part = np.ascontiguousarray(x[todo])
    fine = subdivide(part, int(pieces))
    before = fine.copy()
    counts = push_sphere(fine, c, radius, m, smooth)
    put_back(part, before, fine, c, float(radius), float(m), _constants()[0])
    x[todo] = part
    return counts


@_jit
def _not_clear(x, cx, cy, cz, r):
    """(n,) int64: the strands of x (N, P >= 2, 3) that :func:`_clear` cannot clear."""
    out = np.empty(x.shape[0], np.int64)
    n = 0
    for i in range(x.shape[0]):
        if not _clear(x, i, cx, cy, cz, r):
            out[n] = i
            n += 1
    return out[:n]


@_jit
def subdivide(x, pieces):
    """(N, pieces (P - 1) + 1, 3): strands x (N, P, 3) with every segment split in ``pieces`` equal parts
    (:func:`artcg.geometry.scalp_repair.subdivide`)."""
    N, P = x.shape[0], x.shape[1]
    K = pieces * (P - 1) + 1
    out = np.empty((N, K, 3))
    for n in range(N):
        for k in range(P - 1):
            for j in range(pieces):
                t = j / pieces
                for c in range(3):
                    out[n, k * pieces + j, c] = x[n, k, c] + t * (x[n, k + 1, c] - x[n, k, c])
        for c in range(3):
            out[n, K - 1, c] = x[n, P - 1, c]
    return out


@_jit
def put_back(x, before, after, center, radius, m, rise):
    """The strands x (N, P, 3) whose finer curve the repair moved (``before`` and ``after`` (N, K, 3)) put
    back on it, in place: each point at the arc-length fraction it had on its strand
    (:func:`artcg.geometry.scalp_repair.at_fractions` of :func:`~artcg.geometry.children.arc_parameter`),
    then raised as any point is (:func:`_raise`); a strand with a NaN or infinite point is left as it came.
    Returns how many strands were put back."""
    N, P, K = x.shape[0], x.shape[1], after.shape[1]
    own = np.empty(P)
    cum = np.empty(K)
    cx, cy, cz = center[0], center[1], center[2]
    step = 1.0 / (P - 1)
    count = 0
    for n in range(N):
        moved = False
        for j in range(K):
            for c in range(3):
                if after[n, j, c] != before[n, j, c]:
                    moved = True
        for k in range(P):  # (a strand with a NaN or infinite point comes back as it came)
            for c in range(3):
                if not math.isfinite(x[n, k, c]):
                    moved = False
        if not moved:
            continue
        count += 1
        own[0] = 0.0
        for k in range(1, P):
            d0, d1, d2 = x[n, k, 0] - x[n, k - 1, 0], x[n, k, 1] - x[n, k - 1, 1], x[n, k, 2] - x[n, k - 1, 2]
            own[k] = own[k - 1] + math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        cum[0] = 0.0
        for j in range(1, K):
            d0 = after[n, j, 0] - after[n, j - 1, 0]
            d1 = after[n, j, 1] - after[n, j - 1, 1]
            d2 = after[n, j, 2] - after[n, j - 1, 2]
            cum[j] = cum[j - 1] + math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        total = own[P - 1]
        for k in range(P):
            want = (own[k] / total if total > 0 else k * step) * cum[K - 1]
            j = 0
            while j + 1 < K and cum[j + 1] <= want:
                j += 1
            j = min(j, K - 2)
            lo, hi = cum[j], cum[j + 1]
            t = (want - lo) / (hi - lo) if hi > lo else 0.0
            t = min(max(t, 0.0), 1.0)
            for c in range(3):
                x[n, k, c] = after[n, j, c] + t * (after[n, j + 1, c] - after[n, j, c])
        _raise(x[n], cx, cy, cz, radius, m, rise)
    return count


def _constants():
    """scalp_repair's RISE, NEAREST_PASSES, SEGMENT_PASSES and SAMPLE_AT (k,) as the kernels take them: read
    from that module on every call, as its numpy path reads them (a test may set SEGMENT_PASSES)."""
    return (float(scalp_repair.RISE), int(scalp_repair.NEAREST_PASSES), int(scalp_repair.SEGMENT_PASSES),
            np.ascontiguousarray(scalp_repair.SAMPLE_AT, np.float64))
