"""The base cap's alpha filter (:func:`artcg.geometry.cap.cap_alpha`) compiled with numba
(:mod:`artcg.geometry.jit`: the numpy function is the reference and the path without numba).

The numpy filter is some dozens of whole-grid numpy calls (each 3 x 3 box a concatenate, two rolls and
four maxima), whose fixed cost is most of a coarse level's card time; here each pass is one loop over the
grid. The same sums in the same order, so the alpha is the numpy path's to the bit.
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _box(a, out, mean):
    """out (rows, cols) = the 3 x 3 maximum (or ``mean``) of a, wrapping in azimuth, edge rows repeated
    (:func:`artcg.geometry.cap._box`)."""
    rows, cols = a.shape
    v = np.empty(cols)
    for i in range(rows):
        up, down = max(i - 1, 0), min(i + 1, rows - 1)
        for j in range(cols):
            if mean:
                v[j] = (a[up, j] + a[i, j] + a[down, j]) / 3.0
            else:
                v[j] = max(max(a[up, j], a[i, j]), a[down, j])
        for j in range(cols):
            left, right = v[j - 1], v[(j + 1) % cols]  # (v[-1]: the last column, the wrap)
            if mean:
                out[i, j] = (left + v[j] + right) / 3.0
            else:
                out[i, j] = max(max(left, v[j]), right)


@numba.njit(cache=True, nogil=True)
def cap_alpha(rows, cols, roots, real, center, polar, grow, soft):
    """(rows x (cols + 1),) alpha of the cap grid's vertices for the roots (S, 3) of the strands with hair
    (``real`` (S,) bool): each root's cell (by its polar angle over ``polar`` degrees and its azimuth) marked,
    the mark dilated ``grow`` times, eroded ``grow`` times, blurred ``soft`` times, doubled and clipped
    to [0, 1], the seam column repeating column 0."""
    a = np.zeros((rows, cols))
    for m in range(roots.shape[0]):
        if not real[m]:
            continue
        p0, p1, p2 = roots[m, 0] - center[0], roots[m, 1] - center[1], roots[m, 2] - center[2]
        n = max(math.sqrt(p0 * p0 + p1 * p1 + p2 * p2), 1e-12)
        theta = math.degrees(math.acos(min(max(p1 / n, -1.0), 1.0)))
        phi = math.degrees(math.atan2(p0, p2))
        i = int(np.rint(theta / polar * rows - 0.5))
        j = int(np.rint((phi + 180.0) / 360.0 * cols)) % cols
        if 0 <= i < rows:
            a[i, j] = 1.0
    b = np.empty((rows, cols))
    for _ in range(grow):
        _box(a, b, False)
        a, b = b, a
    for _ in range(grow):  # erosion: the minimum, as the maximum of the complement
        for r in range(rows):
            for c in range(cols):
                a[r, c] = 1.0 - a[r, c]
        _box(a, b, False)
        for r in range(rows):
            for c in range(cols):
                b[r, c] = 1.0 - b[r, c]
        a, b = b, a
    for _ in range(soft):
        _box(a, b, True)
        a, b = b, a
    out = np.empty(rows * (cols + 1))
    for r in range(rows):
        for c in range(cols + 1):
            out[r * (cols + 1) + c] = min(max(2.0 * a[r, c % cols], 0.0), 1.0)
    return out


@numba.njit(cache=True, nogil=True)
def cap_cards(quads, alpha, min_alpha, vertices, normals, tangents, uv, island, shade):
    """The visible quads of the cap grid (a corner's alpha >= ``min_alpha``) and the vertices they use, in
    order (:func:`artcg.geometry.cap.cap_cards`): vertices (V', 3), quads (F', 4) int64 renumbered onto
    them, uv (V', 2) in ``island`` (u0, v0, u1, v1), normals (V', 3), colours (V', 4) grey ``shade`` with
    alpha, tangents (V', 4), all float32 but the quads; from the grid's arrays (float64)."""
    F, V = quads.shape[0], vertices.shape[0]
    visible = np.zeros(F, np.bool_)
    used = np.zeros(V, np.bool_)
    nf = 0
    for f in range(F):
        for c in range(4):
            if alpha[quads[f, c]] >= min_alpha:
                visible[f] = True
        if visible[f]:
            nf += 1
            for c in range(4):
                used[quads[f, c]] = True
    number = np.empty(V, np.int64)
    nv = 0
    for i in range(V):
        number[i] = nv
        if used[i]:
            nv += 1
    out_q = np.empty((nf, 4), np.int64)
    f2 = 0
    for f in range(F):
        if visible[f]:
            for c in range(4):
                out_q[f2, c] = number[quads[f, c]]
            f2 += 1
    out_v = np.empty((nv, 3), np.float32)
    out_n = np.empty((nv, 3), np.float32)
    out_uv = np.empty((nv, 2), np.float32)
    out_c = np.empty((nv, 4), np.float32)
    out_t = np.empty((nv, 4), np.float32)
    u0, v0, u1, v1 = island[0], island[1], island[2], island[3]
    for i in range(V):
        if used[i]:
            m = number[i]
            for c in range(3):
                out_v[m, c] = vertices[i, c]
                out_n[m, c] = normals[i, c]
                out_t[m, c] = tangents[i, c]
                out_c[m, c] = shade
            out_t[m, 3] = 1.0
            out_c[m, 3] = alpha[i]
            out_uv[m, 0] = u0 + (u1 - u0) * uv[i, 0]
            out_uv[m, 1] = v0 + (v1 - v0) * uv[i, 1]
    return out_v, out_q, out_uv, out_n, out_c, out_t
