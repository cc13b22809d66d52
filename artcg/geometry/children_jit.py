""":func:`artcg.geometry.children.blend_children` compiled with numba, one child at a time
(:mod:`artcg.geometry.jit`: the numpy function is the reference and the path without numba).

The numpy blend makes a few (N, 3, P, 3) temporaries per layer; a child is a weighted sum of three
guides' offsets and one arc-length pass, which compiled code does in place. Same order of operations,
so the two agree to rounding (tests/test_jit.py).
"""

from __future__ import annotations

import math

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def _arc_parameter(x, t):
    """t (P,) (filled): the arc-length fraction along the points x (P, 3), evenly spaced without length
    (:func:`artcg.geometry.children.arc_parameter`)."""
    P = x.shape[0]
    t[0] = 0.0
    for i in range(1, P):
        d0, d1, d2 = x[i, 0] - x[i - 1, 0], x[i, 1] - x[i - 1, 1], x[i, 2] - x[i - 1, 2]
        t[i] = t[i - 1] + math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    total = t[P - 1]
    for i in range(P):
        t[i] = t[i] / total if total > 0 else i / (P - 1)


@numba.njit(cache=True, nogil=True)
def blend_children(g, c, nb, w, clump, parameter, part0, part1):
    """Children of guides g (S, P, 3) float64 blended at neighbours nb (N, 3) int64 with weights w (N, 3),
    a guide's weight fading to 0 as its shape departs from the own guide's by part0 .. part1 (mesh units,
    the partings), clumped by clump (N,) toward the guide of largest weight: (child (N, P, 3), guide (N,)
    int64, t (N, P), or (0, P) unless ``parameter``)."""
    N, P = nb.shape[0], g.shape[1]
    child = np.empty((N, P, 3))
    guide = np.empty(N, np.int64)
    t = np.empty((N if parameter else 0, P))
    tn = np.empty(P)
    for n in range(N):
        mix0 = mix1 = mix2 = 0.0
        dist = 0.0
        best = 0
        for j in range(3):
            s = nb[n, j]
            r0, r1, r2 = g[s, 0, 0] - c[0], g[s, 0, 1] - c[1], g[s, 0, 2] - c[2]
            mix0 += w[n, j] * r0
            mix1 += w[n, j] * r1
            mix2 += w[n, j] * r2
            dist += w[n, j] * math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if w[n, j] > w[n, best]:
                best = j
        # the root: the weighted point pushed out to the guide roots' weighted distance from the centre
        scale = dist / max(math.sqrt(mix0 * mix0 + mix1 * mix1 + mix2 * mix2), 1e-300)
        root = (c[0] + mix0 * scale, c[1] + mix1 * scale, c[2] + mix2 * scale)
        # the partings: each guide's weight times how far its shape stays from the own guide's
        b = nb[n, best]
        lent = np.empty(3)
        for j in range(3):
            s = nb[n, j]
            apart = 0.0
            for p in range(P):
                e0 = (g[s, p, 0] - g[s, 0, 0]) - (g[b, p, 0] - g[b, 0, 0])
                e1 = (g[s, p, 1] - g[s, 0, 1]) - (g[b, p, 1] - g[b, 0, 1])
                e2 = (g[s, p, 2] - g[s, 0, 2]) - (g[b, p, 2] - g[b, 0, 2])
                apart = max(apart, math.sqrt(e0 * e0 + e1 * e1 + e2 * e2))
            x = min(max((apart - part0) / (part1 - part0), 0.0), 1.0)
            lent[j] = w[n, j] * (1.0 - x * x * (3.0 - 2.0 * x))
        total = lent[0] + lent[1] + lent[2]
        # the shape: the guides' offsets from their roots, blended
        for p in range(P):
            for q in range(3):
                off = 0.0
                for j in range(3):
                    s = nb[n, j]
                    off += lent[j] / total * (g[s, p, q] - g[s, 0, q])
                child[n, p, q] = root[q] + off
        guide[n] = nb[n, best]
        if clump[n] > 0:
            _arc_parameter(child[n], tn)
            for p in range(P):
                f = clump[n] * tn[p]
                for q in range(3):
                    child[n, p, q] += f * (g[guide[n], p, q] - child[n, p, q])
        if parameter:
            _arc_parameter(child[n], t[n])
    return child, guide, t


@numba.njit(cache=True, nogil=True)
def has_hair(strands, threshold):
    """(S,) bool: the strands (S, P, 3) float64 at least ``threshold`` long (mesh units)
    (:func:`artcg.geometry.children.has_hair`)."""
    S, P = strands.shape[0], strands.shape[1]
    out = np.empty(S, np.bool_)
    for n in range(S):
        total = 0.0
        for i in range(P - 1):
            d0 = strands[n, i + 1, 0] - strands[n, i, 0]
            d1 = strands[n, i + 1, 1] - strands[n, i, 1]
            d2 = strands[n, i + 1, 2] - strands[n, i, 2]
            total += math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        out[n] = total >= threshold
    return out
