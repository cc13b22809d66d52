"""The card builder's per-card work compiled with numba: frames, widths, fold repair, vertex normals,
vertices, UVs, vertex colours and tangents of every ribbon, one card at a time; and the arc-length
resampling and root tuck the layers run before it.

:func:`artcg.geometry.cards.hair_cards` calls :func:`hair_cards` here when numba is installed (the
``fast`` extra) and ``ARTCG_NO_JIT`` is not set (:mod:`artcg.geometry.jit`); its numpy path stays the
reference, and the only path of hosts without numba (the Blender add-on's vendored copy; the browser's
port follows the numpy path). The numpy path is vectorised over cards, so its time is some hundred
numpy calls per layer plus a few hundred ns per card point; here a card is a few loops over its k points.

Each function is the per-card form of the numpy function it names, step for step with the same
thresholds, so the two agree to float32 rounding: tests/test_jit.py holds them to it. Where the numpy
path's vectorisation couples cards (the first point any card of a call carries its side along from),
each card here follows its own points; the sides agree up to rounding. Arithmetic is float64 inside,
the outputs float32 as the numpy path's.
"""
from __future__ import annotations

import math

import numba
import numpy as np

# The numpy module's constants come in as ``lim``, (TANGENT_BLEND, WIDTH_PER_LENGTH, CURL, FOLD_PASSES,
# NORMAL_PASSES, ROOT_FADE, ROOT_RAMP, _TINY) of artcg.geometry.cards (:data:`~artcg.geometry.cards.JIT_LIMITS`),
# not as globals: numba freezes a global into its on-disk cache, which only this file's changes invalidate.

_jit = numba.njit(cache=True, nogil=True)


@_jit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@_jit
def _unit(v, floor):
    """v (3, m) scaled to unit length in place, each by 1 / max(|v|, floor)."""
    for i in range(v.shape[1]):
        scale = 1.0 / max(math.sqrt(v[0, i] ** 2 + v[1, i] ** 2 + v[2, i] ** 2), floor)
        v[0, i] *= scale
        v[1, i] *= scale
        v[2, i] *= scale


@_jit
def _frames(s, t, side, normal, radial, on, strength, lim):
    """One card's tangent, side and normal (each (3, k), filled) of its points s (3, k) from the scalp
    centre (:func:`artcg.geometry.cards._frames`); radial, on (3, k) and strength (k,) are scratch."""
    k = s.shape[1]
    for c in range(3):
        t[c, 0] = s[c, 1] - s[c, 0]
        t[c, k - 1] = s[c, k - 1] - s[c, k - 2]
        for i in range(1, k - 1):
            t[c, i] = s[c, i + 1] - s[c, i - 1]
    _unit(t, 1e-12)
    for c in range(3):  # (loops, not slice assignments: those take numba seconds to compile)
        for i in range(k):
            radial[c, i] = s[c, i]
    _unit(radial, 1e-12)
    for i in range(k):
        x, y, z = _cross(t[0, i], t[1, i], t[2, i], radial[0, i], radial[1, i], radial[2, i])
        length = math.sqrt(x * x + y * y + z * z)
        strength[i] = min(length / lim[0], 1.0)
        scale = 1.0 / max(length, 1e-12)
        on[0, i], on[1, i], on[2, i] = x * scale, y * scale, z * scale
    # the root: tangent to the scalp, or (blended in) a horizontal side for a root heading straight out
    for c in range(3):
        side[c, 0] = on[c, 0]
    if strength[0] < 1.0:
        f0, f2 = -t[2, 0], t[0, 0]  # t x +Y
        n = math.sqrt(f0 * f0 + f2 * f2)
        if n > 1e-9:
            f0, f2 = f0 / max(n, 1e-12), f2 / max(n, 1e-12)
        else:
            f0, f2 = 1.0, 0.0
        w = strength[0]
        x, y, z = w * on[0, 0] + (1.0 - w) * f0, w * on[1, 0], w * on[2, 0] + (1.0 - w) * f2
        scale = 1.0 / max(math.sqrt(x * x + y * y + z * z), 1e-12)
        side[0, 0], side[1, 0], side[2, 0] = x * scale, y * scale, z * scale
    # with its full scalp side a point's side is +-on with the sign that follows the previous side; from
    # the first point heading out of the scalp on, sides are carried along point by point
    carrying = False
    for i in range(1, k):
        p0, p1, p2 = side[0, i - 1], side[1, i - 1], side[2, i - 1]
        d = p0 * on[0, i] + p1 * on[1, i] + p2 * on[2, i]
        if not carrying and (strength[i] < 1.0 or d == 0.0):
            carrying = True
        if not carrying:
            sign = -1.0 if d < 0 else 1.0
            side[0, i], side[1, i], side[2, i] = sign * on[0, i], sign * on[1, i], sign * on[2, i]
            continue
        tk0, tk1, tk2 = t[0, i], t[1, i], t[2, i]
        pt = p0 * tk0 + p1 * tk1 + p2 * tk2
        c0, c1, c2 = p0 - pt * tk0, p1 - pt * tk1, p2 - pt * tk2
        n = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
        if n > 1e-9:
            scale = 1.0 / max(n, 1e-12)
            c0, c1, c2 = c0 * scale, c1 * scale, c2 * scale
        else:
            c0, c1, c2 = p0, p1, p2
        sign = -1.0 if on[0, i] * c0 + on[1, i] * c1 + on[2, i] * c2 < 0 else 1.0
        w = strength[i]
        x = w * sign * on[0, i] + (1.0 - w) * c0
        y = w * sign * on[1, i] + (1.0 - w) * c1
        z = w * sign * on[2, i] + (1.0 - w) * c2
        scale = 1.0 / max(math.sqrt(x * x + y * y + z * z), 1e-12)
        side[0, i], side[1, i], side[2, i] = x * scale, y * scale, z * scale
    out = 0.0
    for i in range(k):
        x, y, z = _cross(side[0, i], side[1, i], side[2, i], t[0, i], t[1, i], t[2, i])
        normal[0, i], normal[1, i], normal[2, i] = x, y, z
        out += x * radial[0, i] + y * radial[1, i] + z * radial[2, i]
    if out < 0:  # normals away from the head: the whole card flips (its side too, keeping handedness)
        for c in range(3):
            for i in range(k):
                side[c, i] = -side[c, i]
                normal[c, i] = -normal[c, i]


@_jit
def _widths(across, asked, seg, w, cap, lim):
    """One card's widths w (k,) (filled) limited by its length and its turns (:func:`artcg.geometry.cards._widths`);
    cap (k-1,) is scratch."""
    k = asked.shape[0]
    total = 0.0
    for i in range(k - 1):
        total += seg[i]
    scale = min(1.0, lim[1] * total / max(asked[0], lim[7]))
    for i in range(k - 1):
        d0, d1, d2 = across[0, i + 1] - across[0, i], across[1, i + 1] - across[1, i], across[2, i + 1] - across[2, i]
        cap[i] = 2.0 * lim[2] * seg[i] / max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-12)
    floor = 1e-9 * max(total, lim[7])
    for i in range(k):
        point_cap = cap[0] if i == 0 else (cap[k - 2] if i == k - 1 else min(cap[i - 1], cap[i]))
        w[i] = min(asked[i] * scale, point_cap)
        # a point with no length on either side (a collapsed tail) gets no width
        if (i == 0 or seg[i - 1] <= floor) and (i == k - 1 or seg[i] <= floor):
            w[i] = 0.0


@_jit
def _pinch_hairpins(across, e, w, before):
    """Zero the width at the narrower end of each hairpin quad, in place (:func:`artcg.geometry.cards._pinch_hairpins`);
    before (k,) is scratch."""
    k = w.shape[0]
    for i in range(k):  # every quad's choice is made on the widths as they came
        before[i] = w[i]
    for i in range(k - 1):
        aa = across[0, i] * across[0, i + 1] + across[1, i] * across[1, i + 1] + across[2, i] * across[2, i + 1]
        ae = across[0, i] * e[0, i] + across[1, i] * e[1, i] + across[2, i] * e[2, i]
        be = across[0, i + 1] * e[0, i] + across[1, i + 1] * e[1, i] + across[2, i + 1] * e[2, i]
        ee = e[0, i] * e[0, i] + e[1, i] * e[1, i] + e[2, i] * e[2, i]
        if aa * ee < ae * be:
            if before[i + 1] <= before[i]:
                w[i + 1] = 0.0
            else:
                w[i] = 0.0


@_jit
def _triangles(w, across, e, tri):
    """Winding normals tri (3, 2, k-1) (filled) of one ribbon's quads
    (:func:`artcg.geometry.cards._triangle_normals`)."""
    k = w.shape[0]
    for i in range(k - 1):
        a0, a1, a2 = w[i] * across[0, i], w[i] * across[1, i], w[i] * across[2, i]
        b0, b1, b2 = w[i + 1] * across[0, i + 1], w[i + 1] * across[1, i + 1], w[i + 1] * across[2, i + 1]
        x, y, z = _cross(a0, a1, a2, e[0, i] + 0.5 * b0, e[1, i] + 0.5 * b1, e[2, i] + 0.5 * b2)
        tri[0, 0, i], tri[1, 0, i], tri[2, 0, i] = x, y, z
        x, y, z = _cross(b0, b1, b2, e[0, i] + 0.5 * a0, e[1, i] + 0.5 * a1, e[2, i] + 0.5 * a2)
        tri[0, 1, i], tri[1, 1, i], tri[2, 1, i] = x, y, z


@_jit
def _halvings(a0, a1, a2, b0, b1, b2, e0, e1, e2, passes):
    """How many halvings (1 .. ``passes``) open one folded quad (:func:`artcg.geometry.cards._halvings`)."""
    A = _cross(a0, a1, a2, e0, e1, e2)
    B = _cross(b0, b1, b2, e0, e1, e2)
    C0, C1, C2 = _cross(a0, a1, a2, b0, b1, b2)
    C0, C1, C2 = 0.5 * C0, 0.5 * C1, 0.5 * C2
    AB = A[0] * B[0] + A[1] * B[1] + A[2] * B[2]
    CB = C0 * B[0] + C1 * B[1] + C2 * B[2]
    CA = C0 * A[0] + C1 * A[1] + C2 * A[2]
    CC = C0 * C0 + C1 * C1 + C2 * C2
    s = 1.0
    for j in range(1, passes + 1):
        s *= 0.5
        if AB + s * (CB - CA) - s * s * CC >= 0:
            return j
    return passes


@_jit
def _unit_or(x, y, z, f0, f1, f2, tiny):
    n = math.sqrt(x * x + y * y + z * z)
    if n <= 1e-9:
        return f0, f1, f2
    scale = 1.0 / max(n, tiny)
    return x * scale, y * scale, z * scale


# (row offset, side, triangle) of the quad corners each triangle touches, in the numpy path's order
_STEPS = ((0, 0, 0), (0, 1, 0), (1, 1, 0), (0, 0, 1), (1, 1, 1), (1, 0, 1))


@_jit
def _vertex_normals(tri, facing, out, against, unit, has, start, o, hit, lim):
    """One ribbon's vertex normals out (k, 2, 3) and rows with a vertex still facing away against (k,)
    (both filled) from its triangle normals tri (3, 2, k-1) (:func:`artcg.geometry.cards._vertex_normals`);
    unit (3, 2, k-1), has (2, k-1), start (3, k), o (3, k, 2) and hit (k, 2) are scratch."""
    k = tri.shape[2] + 1
    for j in range(2):
        for i in range(k - 1):
            length = math.sqrt(tri[0, j, i] ** 2 + tri[1, j, i] ** 2 + tri[2, j, i] ** 2)
            scale = 1.0 / max(length, 1e-12)
            for c in range(3):
                unit[c, j, i] = tri[c, j, i] * scale
            has[j, i] = length > 0.5e-12
    for i in range(k):
        for c in range(3):
            start[c, i] = 0.0
    for i in range(k - 1):
        for c in range(3):
            q = unit[c, 0, i] + unit[c, 1, i]
            start[c, i] += q
            start[c, i + 1] += q
    away = False
    for i in range(k - 1):
        for j in range(2):
            if has[j, i]:
                d0 = start[0, i] * unit[0, j, i] + start[1, i] * unit[1, j, i] + start[2, i] * unit[2, j, i]
                d1 = start[0, i + 1] * unit[0, j, i] + start[1, i + 1] * unit[1, j, i] + start[2, i + 1] * unit[2, j, i]
                if d0 <= 0 or d1 <= 0:
                    away = True
    for i in range(k):
        against[i] = False
    if not away:
        for i in range(k):
            x, y, z = _unit_or(start[0, i], start[1, i], start[2, i], facing[0, i], facing[1, i], facing[2, i], lim[7])
            out[i, 0, 0], out[i, 0, 1], out[i, 0, 2] = x, y, z
            out[i, 1, 0], out[i, 1, 1], out[i, 1, 2] = x, y, z
        return
    # the perceptron steps: a triangle a vertex faces away from is added again, in a fixed order
    for i in range(k):
        for c in range(3):
            o[c, i, 0] = o[c, i, 1] = start[c, i]
    for n_pass in range(lim[4] + 1):
        any_hit = False
        for i in range(k):
            hit[i, 0] = hit[i, 1] = False
        for step in _STEPS:
            row, sd, j = step
            for i in range(k - 1):
                r = i + row
                d = o[0, r, sd] * unit[0, j, i] + o[1, r, sd] * unit[1, j, i] + o[2, r, sd] * unit[2, j, i]
                if d <= 0 and has[j, i]:
                    hit[r, sd] = any_hit = True
                    if n_pass < lim[4]:
                        for c in range(3):
                            o[c, r, sd] += 2.0 * unit[c, j, i]
        if not any_hit:
            break
    for i in range(k):
        against[i] = hit[i, 0] or hit[i, 1]
        for sd in range(2):
            x, y, z = _unit_or(o[0, i, sd], o[1, i, sd], o[2, i, sd], facing[0, i], facing[1, i], facing[2, i], lim[7])
            out[i, sd, 0], out[i, sd, 1], out[i, sd, 2] = x, y, z


@_jit
def _fold_free(e, across, facing, w, floor, normals, tri, pinch, shrink, unit, has, start, o, hit, lim):
    """One ribbon's widths w (k,) (in place) and vertex normals (k, 2, 3) (filled) with no fold, crease
    or reversed normal (:func:`artcg.geometry.cards._fold_free`); tri (3, 2, k-1), pinch (k,), shrink (k,) and
    :func:`_vertex_normals`'s are scratch."""
    k = w.shape[0]
    for i in range(k):
        if w[i] < floor:
            w[i] = 0.0
    for n_pass in range(lim[3] + 1):
        _triangles(w, across, e, tri)
        _vertex_normals(tri, facing, normals, pinch, unit, has, start, o, hit, lim)
        any_bad = False
        for i in range(k - 1):
            if tri[0, 0, i] * tri[0, 1, i] + tri[1, 0, i] * tri[1, 1, i] + tri[2, 0, i] * tri[2, 1, i] < 0:
                any_bad = True
        for i in range(k - 2):  # a crease: two neighbouring quads facing opposite ways
            d = 0.0
            for c in range(3):
                d += (tri[c, 0, i] + tri[c, 1, i]) * (tri[c, 0, i + 1] + tri[c, 1, i + 1])
            if d < 0:
                pinch[i + 1] = True
        trouble = any_bad
        for i in range(k):
            pinch[i] = pinch[i] and w[i] > 0
            trouble = trouble or pinch[i]
        if not trouble or n_pass == lim[3]:
            break
        if any_bad:
            for i in range(k):
                shrink[i] = 1.0
            for i in range(k - 1):
                if tri[0, 0, i] * tri[0, 1, i] + tri[1, 0, i] * tri[1, 1, i] + tri[2, 0, i] * tri[2, 1, i] < 0:
                    h = _halvings(w[i] * across[0, i], w[i] * across[1, i], w[i] * across[2, i],
                                  w[i + 1] * across[0, i + 1], w[i + 1] * across[1, i + 1],
                                  w[i + 1] * across[2, i + 1], e[0, i], e[1, i], e[2, i], lim[3])
                    scale = 0.5 ** h
                    shrink[i] = min(shrink[i], scale)
                    shrink[i + 1] = min(shrink[i + 1], scale)
            for i in range(k):
                w[i] *= shrink[i]
        for i in range(k):
            if pinch[i] or w[i] < floor:
                w[i] = 0.0


@_jit
def _any_perpendicular(n0, n1, n2):
    if abs(n0) < 0.9:
        x, y, z = _cross(n0, n1, n2, 1.0, 0.0, 0.0)
    else:
        x, y, z = _cross(n0, n1, n2, 0.0, 1.0, 0.0)
    scale = 1.0 / max(math.sqrt(x * x + y * y + z * z), 1e-12)
    return x * scale, y * scale, z * scale


@_jit
def hair_cards(strands, index, center, radius, width, tip, profile, min_length, longest, island, root_shade, shade,
               root_width, crossed, floor, lim):
    """:func:`artcg.geometry.cards.hair_cards` of strands (S, P, 3) float64 (resampled already), one card at a
    time.

    Parameters
    ----------
    index : (S,) int64, each strand's number in the cards' ``strand`` (a caller that resampled some strands
        of a hairstyle: their places in it)
    center : (3,) float64 and radius, the scalp's (mesh units)
    width, shade : (S,) float64 per strand, scalp radii and a colour factor; island : (S, 4) float64
    tip, root_width : floats, :func:`artcg.geometry.cards.taper`'s and :func:`~artcg.geometry.cards.root_ramp`'s
    profile : int, the index of the taper profile in :data:`artcg.geometry.cards.PROFILES`
    min_length : float, scalp radii; longest : bool, ``v_scale`` "longest" (else "card")
    root_shade : float, NaN for no vertex colours and tangents; crossed : bool; floor : float, mesh units
    lim : the builder's constants (see the top of this module)

    Returns
    -------
    vertices (V, 3), quads (F, 4) int64, uv (V, 2), normals (V, 3), strand (F,) int64, widths (n, k) float64,
    colors (V, 4) and tangents (V, 4) ((0, 4) without shading); float32 but the widths.
    """
    S, k = strands.shape[0], strands.shape[1]
    # which strands are hair, by their float32 points from the centre (the numpy path's)
    pts = np.empty((S, k, 3))
    seg = np.empty((S, k - 1))
    real = np.zeros(S, np.bool_)
    n = 0
    longest_arc = 0.0
    for j in range(S):
        for i in range(k):
            for c in range(3):
                pts[j, i, c] = np.float32(strands[j, i, c] - center[c])
        total = 0.0
        for i in range(k - 1):
            d0 = pts[j, i + 1, 0] - pts[j, i, 0]
            d1 = pts[j, i + 1, 1] - pts[j, i, 1]
            d2 = pts[j, i + 1, 2] - pts[j, i, 2]
            seg[j, i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            total += seg[j, i]
        if total >= min_length * radius:
            real[j] = True
            n += 1
            longest_arc = max(longest_arc, total)
    R = 2 if crossed else 1
    shading = not math.isnan(root_shade)
    V = R * n * k * 2
    verts = np.empty((V, 3), np.float32)
    normals = np.empty((V, 3), np.float32)
    uv = np.empty((V, 2), np.float32)
    colors = np.empty((V if shading else 0, 4), np.float32)
    tangents = np.empty((V if shading else 0, 4), np.float32)
    quads = np.empty((R * n * (k - 1), 4), np.int64)
    owner = np.empty(R * n * (k - 1), np.int64)
    widths = np.empty((n, k))
    p = np.empty((3, k))
    world = np.empty((3, k))
    e = np.empty((3, k - 1))
    t = np.empty((3, k))
    side = np.empty((3, k))
    normal = np.empty((3, k))
    across = np.empty((3, k))
    facing = np.empty((3, k))
    v = np.empty(k)
    asked = np.empty(k)
    w = np.empty(k)
    vn = np.empty((k, 2, 3))
    # scratch of the per-card steps, allocated once per call
    radial, on, strength = np.empty((3, k)), np.empty((3, k)), np.empty(k)
    cap, before = np.empty(k - 1), np.empty(k)
    tri, pinch, shrink = np.empty((3, 2, k - 1)), np.empty(k, np.bool_), np.empty(k)
    unit, has, start = np.empty((3, 2, k - 1)), np.empty((2, k - 1), np.bool_), np.empty((3, k))
    o, hit = np.empty((3, k, 2)), np.empty((k, 2), np.bool_)
    cf = np.empty(3)
    for c in range(3):
        cf[c] = np.float32(center[c])
    card = -1
    for src in range(S):
        if not real[src]:
            continue
        card += 1
        arc = 0.0
        for i in range(k):
            if i > 0:
                arc += seg[src, i - 1]
            v[i] = arc
            for c in range(3):
                p[c, i] = pts[src, i, c]
                # the vertices' points: back from the centre, in float32 like the numpy path's
                world[c, i] = np.float32(np.float32(pts[src, i, c]) + np.float32(cf[c]))
        total = v[k - 1]
        for i in range(k):
            tex = v[i] / max(longest_arc, 1e-12) if longest else v[i] / max(total, 1e-12)
            v[i] = v[i] / max(total, 1e-12)
            # the taper, then the root ramp (smoothstep over the first ROOT_RAMP, lim[6], of the card)
            if profile == 0:
                f = 1.0 - (1.0 - tip) * v[i]
            elif profile == 1:
                f = 1.0 - (1.0 - tip) * v[i] * v[i]
            else:
                f = 1.0
            asked[i] = width[src] * radius * f
            if root_width != 1.0:
                x = min(max(v[i] / lim[6], 0.0), 1.0)
                asked[i] *= root_width + (1.0 - root_width) * x * x * (3.0 - 2.0 * x)
            # uv: u 0 | 1 across the island, v along it; the same for both ribbons
            tv = island[src, 1] + (island[src, 3] - island[src, 1]) * tex
            grey = 0.0
            if shading:
                x = min(max(v[i] / lim[5], 0.0), 1.0)
                grey = (root_shade + (1.0 - root_shade) * x * x * (3.0 - 2.0 * x)) * shade[src]
            for r in range(R):
                base = ((r * n + card) * k + i) * 2
                uv[base, 0], uv[base + 1, 0] = island[src, 0], island[src, 2]
                uv[base, 1] = uv[base + 1, 1] = tv
                if shading:
                    for sd in range(2):
                        colors[base + sd, 0] = colors[base + sd, 1] = colors[base + sd, 2] = grey
                        colors[base + sd, 3] = 1.0
        for c in range(3):
            for i in range(k - 1):
                e[c, i] = p[c, i + 1] - p[c, i]
        _frames(p, t, side, normal, radial, on, strength, lim)
        for r in range(R):
            for c in range(3):
                for i in range(k):
                    if r == 0:
                        across[c, i], facing[c, i] = side[c, i], normal[c, i]
                    else:
                        across[c, i], facing[c, i] = normal[c, i], -side[c, i]
            _widths(across, asked, seg[src], w, cap, lim)
            _pinch_hairpins(across, e, w, before)
            _fold_free(e, across, facing, w, floor, vn, tri, pinch, shrink, unit, has, start, o, hit, lim)
            for i in range(k):
                if r == 0:
                    widths[card, i] = w[i]
                base = ((r * n + card) * k + i) * 2
                if i < k - 1:
                    q = (r * n + card) * (k - 1) + i
                    quads[q, 0], quads[q, 1], quads[q, 2], quads[q, 3] = base, base + 1, base + 3, base + 2
                    owner[q] = index[src]
                for c in range(3):
                    half = 0.5 * w[i] * across[c, i]
                    verts[base, c] = world[c, i] - half
                    verts[base + 1, c] = world[c, i] + half
                    normals[base, c] = vn[i, 0, c]
                    normals[base + 1, c] = vn[i, 1, c]
                if shading:
                    for sd in range(2):
                        # the tangent made orthogonal to the (float32) vertex normal
                        n0 = np.float64(normals[base + sd, 0])
                        n1 = np.float64(normals[base + sd, 1])
                        n2 = np.float64(normals[base + sd, 2])
                        tn = t[0, i] * n0 + t[1, i] * n1 + t[2, i] * n2
                        d0, d1, d2 = t[0, i] - tn * n0, t[1, i] - tn * n1, t[2, i] - tn * n2
                        length = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
                        if length <= 1e-6:  # a normal along the strand (rare): any direction across it
                            d0, d1, d2 = _any_perpendicular(n0, n1, n2)
                        else:
                            scale = 1.0 / max(length, 1e-12)
                            d0, d1, d2 = d0 * scale, d1 * scale, d2 * scale
                        tangents[base + sd, 0] = d0
                        tangents[base + sd, 1] = d1
                        tangents[base + sd, 2] = d2
                        tangents[base + sd, 3] = 1.0
    return verts, quads, uv, normals, owner, widths, colors, tangents


@_jit
def resample_arclength(strands, at):
    """Strands (S, P, 3) float64 resampled at the arc-length fractions ``at`` (k,) of each strand
    (:func:`artcg.geometry.cards.resample_arclength`, ``at`` = linspace(0, 1, k) x length): (S, k, 3)."""
    S, P, k = strands.shape[0], strands.shape[1], at.shape[0]
    out = np.empty((S, k, 3))
    seg = np.empty(P - 1)
    cum = np.empty(P)
    for n in range(S):
        cum[0] = 0.0
        for i in range(P - 1):
            d0 = strands[n, i + 1, 0] - strands[n, i, 0]
            d1 = strands[n, i + 1, 1] - strands[n, i, 1]
            d2 = strands[n, i + 1, 2] - strands[n, i, 2]
            seg[i] = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            cum[i + 1] = cum[i] + seg[i]
        total = max(cum[P - 1], 1e-12)
        idx = 0
        for m in range(k):
            target = at[m] * total
            # the segment holding the target: the last cumulative length at or below it (they rise)
            while idx < P - 2 and cum[idx + 1] <= target:
                idx += 1
            while idx > 0 and cum[idx] > target:
                idx -= 1
            t = min(max((target - cum[idx]) / max(seg[idx], 1e-12), 0.0), 1.0)
            for c in range(3):
                a = strands[n, idx, c]
                out[n, m, c] = a + t * (strands[n, idx + 1, c] - a)
    return out


@_jit
def tuck_roots(strands, center, amount):
    """Strands (n, k, 3) float64 with each first point moved ``amount`` (mesh units) toward ``center`` (3,),
    in place (:func:`artcg.geometry.layers.tuck_roots`)."""
    for n in range(strands.shape[0]):
        d0, d1, d2 = strands[n, 0, 0] - center[0], strands[n, 0, 1] - center[1], strands[n, 0, 2] - center[2]
        f = amount / max(math.sqrt(d0 * d0 + d1 * d1 + d2 * d2), 1e-300)
        strands[n, 0, 0] -= f * d0
        strands[n, 0, 1] -= f * d1
        strands[n, 0, 2] -= f * d2
    return strands


@_jit
def reach_tips(strands, reach):
    """Strands (n, k >= 2, 3) float64, in place: each last point carried on along its last segment by
    ``reach`` times the strand's length (:func:`artcg.geometry.layers.layer_strands`)."""
    n, k = strands.shape[0], strands.shape[1]
    for i in range(n):
        length = 0.0
        last = 0.0
        for j in range(k - 1):
            d0 = strands[i, j + 1, 0] - strands[i, j, 0]
            d1 = strands[i, j + 1, 1] - strands[i, j, 1]
            d2 = strands[i, j + 1, 2] - strands[i, j, 2]
            last = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            length += last
        f = reach * length / max(last, 1e-300)
        for c in range(3):
            strands[i, k - 1, c] += f * (strands[i, k - 1, c] - strands[i, k - 2, c])
