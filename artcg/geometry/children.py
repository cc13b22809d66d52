"""Child strands: more hair interpolated between neighbouring guide strands on the scalp.

The one implementation of child interpolation, shared by every product that needs more strands than
the model's S guides: strand grooms (USD, Alembic, Blender curves) and child hair cards. numpy only,
so the runtime layer and the Blender add-on's vendored copy run it.

How a child is made:

1. The guide roots (each strand's first point) are triangulated on the scalp (Delaunay on the sphere,
   among each root's ``NEIGHBOURS`` nearest: :func:`scalp_triangles`). A triangle is kept only when its three guides have hair (total
   length at least ``min_length`` scalp radii, the rule of :func:`artcg.geometry.cards.hair_cards`),
   so no child grows across a bald patch, and a bald root gets no child.
2. Each child picks a triangle (probability proportional to its area) and a uniform point in it
   (barycentric weights ``w``, three non-negative numbers that sum to 1). Its root is that point
   pushed onto the sphere through the guide roots' mean distance from the centre.
3. Its shape is the weighted blend of the three guides' shapes relative to their roots (point minus
   root, in mesh units), added to its root.
   Partings: a guide whose shape differs from the child's own guide's (the triangle corner of largest
   weight) by more than ``PARTING`` scalp radii at some point lends it nothing (between the two bounds,
   its weight fades smoothly to 0). Hair on the two sides of a parting, or of the edge of a ponytail's
   bundle, goes two ways, and their blend goes neither: it hangs in the air between them (on the 8
   MakeHuman styles, of the children whose guides' shapes differ by over 1 r, 45-85 % lie over 0.15 r
   from the source hair; under 0.5 r, 0-1 %).
4. ``clump`` in [0, 1] pulls each point toward the child's guide by ``clump * t``, t the root-to-tip
   parameter (0 at the root, 1 at the tip, by arc length of the blended strand): with ``clump = 1`` every
   tip lands on its guide's tip and the root stays put.

Seeded by ``seed`` (numpy's default generator): the same guides, count and seed give the same children.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jit

NEIGHBOURS = 10     # nearest roots a root may share a triangle with (a grid root's 8 around it, and some slack)
PARTING = (0.5, 1.0)  # scalp radii: a guide this far from the child's own guide's shape starts / ends lending it none
MIN_LENGTH = 0.08   # scalp radii: a shorter guide is "no hair" (config repair.min_length; cards use the same rule)


@dataclass
class Children:
    """Child strands and where they come from.

    Attributes
    ----------
    strands : (N, P, 3) float64, mesh units, root first
    guide : (N,) int, index (into the S guides) of the guide each child belongs to: the triangle corner
        of largest weight, the one ``clump`` pulls it toward
    neighbours : (N, 3) int, the three guides each child is blended from
    weights : (N, 3) float64, their barycentric weights (non-negative, summing to 1)
    t : (N, P) float64, root-to-tip parameter of each point (arc-length fraction of the child as returned,
        0 at the root, 1 at the tip)
    """

    strands: np.ndarray
    guide: np.ndarray
    neighbours: np.ndarray
    weights: np.ndarray
    t: np.ndarray

    def __len__(self):
        return len(self.strands)


def has_hair(strands, radius, min_length=MIN_LENGTH):
    """(S,) bool: the strands (S, P, 3) at least ``min_length`` scalp radii long (``radius`` mesh units)."""
    s = np.asarray(strands, np.float64)
    fast = jit.compiled("children_jit")
    if fast is not None and s.ndim == 3 and s.shape[-1] == 3:
        return fast.has_hair(np.ascontiguousarray(s), min_length * float(radius))
    return np.linalg.norm(np.diff(s, axis=1), axis=-1).sum(1) >= min_length * float(radius)


def arc_parameter(strands):
    """(N, P) root-to-tip parameter of strands (N, P, 3): arc-length fraction, 0 at the root, 1 at the tip
    (a strand with no length: evenly spaced)."""
    s = np.asarray(strands, np.float64)
    d = np.diff(s, axis=1)
    cum = np.zeros(s.shape[:2])
    # (an einsum: np.linalg.norm over a last axis of 3 costs several times as much)
    np.cumsum(np.sqrt(np.einsum("npc,npc->np", d, d)), axis=1, out=cum[:, 1:])
    total = cum[:, -1:]
    even = np.linspace(0.0, 1.0, s.shape[1])[None]
    return np.where(total > 0, cum / np.where(total > 0, total, 1.0), even)


def scalp_triangles(roots, center, neighbours=NEIGHBOURS):
    """Delaunay triangles over root points on a sphere, found among each root's nearest roots.

    A candidate is a root with any two of its ``neighbours`` nearest roots. It is kept when no nearby root
    lies beyond its plane, away from the centre (on a sphere, the empty-circumcircle rule of a Delaunay
    triangle; the facets of the roots' convex hull), and when no angle exceeds 150 degrees (a sliver along
    a row of roots at the grid's edge), and when at most one other root lies on its circle. Four roots on
    one circle, as every cell of the polar x azimuth grid is, keep both diagonals: each cell is covered
    twice, evenly. Five or more on one circle bound a hole in the grid (the crown inside the first row
    of roots, the face below the last), which is not filled.

    Parameters
    ----------
    roots : (S, 3) float, mesh units, points on (or near) the scalp sphere
    center : (3,) float, the sphere's centre, mesh units
    neighbours : int, nearest roots each root may share a triangle with

    Returns
    -------
    (T, 3) int, each triangle's root indices, ascending; rows sorted
    """
    r = np.asarray(roots, np.float64) - np.asarray(center, np.float64).reshape(3)
    s = len(r)
    if s < 3:
        return np.zeros((0, 3), np.int64)
    d = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-300)
    k = min(int(neighbours), s - 1)
    # nearest by angle between directions; a stable sort, so ties break the same way every time
    near = np.argsort(-(d @ d.T), axis=1, kind="stable")[:, 1:k + 1]                       # (S, k)
    j, l = np.triu_indices(k, 1)
    i = np.repeat(np.arange(s), len(j))
    tri = np.unique(np.sort(np.stack([i, near[:, j].ravel(), near[:, l].ravel()], 1), axis=1), axis=0)
    pa, pb, pc = d[tri[:, 0]], d[tri[:, 1]], d[tri[:, 2]]
    n = np.cross(pb - pa, pc - pa)
    n *= np.sign(np.einsum("tc,tc->t", n, pa + pb + pc))[:, None]                          # outward
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-12
    tri, pa, n = tri[ok], pa[ok], n[ok] / norm[ok, None]
    # nearby roots beyond the plane, and on it (the three corners sit on it, up to rounding)
    others = np.sort(near[tri].reshape(len(tri), 3 * k), axis=1)                           # (T, 3k)
    height = np.einsum("tmc,tc->tm", d[others] - pa[:, None], n)
    beyond = height > 1e-9
    first = np.concatenate([np.ones((len(tri), 1), bool), others[:, 1:] != others[:, :-1]], axis=1)
    corner = (others[..., None] == tri[:, None]).any(-1)
    on = ((np.abs(height) <= 1e-9) & first & ~corner).sum(1)
    edges = np.linalg.norm(d[tri] - d[np.roll(tri, 1, axis=1)], axis=2)                    # (T, 3)
    area = 0.5 * norm[ok]
    circumradius = edges.prod(1) / (4 * area)
    return tri[~beyond.any(1) & (on <= 1) & (circumradius <= edges.max(1) * (1 + 1e-9))]


def child_strands(strands, center, radius, count, seed=0, clump=0.0, min_length=MIN_LENGTH, triangles=None):
    """``count`` child strands between the guide strands.

    Parameters
    ----------
    strands : (S, P, 3) float, the guides, mesh units, root first (as the generator gives them)
    center : (3,) float, scalp centre, mesh units
    radius : float, scalp radius, mesh units
    count : int >= 0, children to make
    seed : int, seeds where the children grow
    clump : float in [0, 1], how far each child's points move toward its guide's, ``clump * t`` of the way
        at root-to-tip parameter t (1: every tip on its guide's tip)
    min_length : float, scalp radii: shorter guides are bald and neither get nor lend children
    triangles : (T, 3) int, optional, the triangulation of the guide roots; default
        :func:`scalp_triangles` of the strands' first points (pass it to reuse it over many calls)

    Returns
    -------
    Children; empty (N = 0) when no three neighbouring guides have hair
    """
    g = np.asarray(strands, np.float64)
    if g.ndim != 3 or g.shape[-1] != 3 or g.shape[1] < 2:
        raise ValueError(f"guide strands must be (S, P >= 2, 3), got {g.shape}")
    if not np.isfinite(g).all():
        raise ValueError("guide strands contain NaN or infinite values")
    count = int(count)
    if count < 0:
        raise ValueError(f"child count must be >= 0, got {count}")
    clump = float(clump)
    if not 0.0 <= clump <= 1.0:
        raise ValueError(f"clump must be in [0, 1], got {clump}")
    c = np.asarray(center, np.float64).reshape(3)
    p = g.shape[1]
    tri = scalp_triangles(g[:, 0], c) if triangles is None else np.asarray(triangles, np.int64).reshape(-1, 3)
    tri = tri[has_hair(g, radius, min_length)[tri].all(1)]
    roots = g[:, 0]
    area = 0.5 * np.linalg.norm(np.cross(roots[tri[:, 1]] - roots[tri[:, 0]], roots[tri[:, 2]] - roots[tri[:, 0]]),
                                axis=1)
    if count == 0 or len(tri) == 0 or not area.sum() > 0:
        return Children(np.zeros((0, p, 3)), np.zeros(0, np.int64), np.zeros((0, 3), np.int64),
                        np.zeros((0, 3)), np.zeros((0, p)))
    rng = np.random.default_rng(seed)
    pick = rng.choice(len(tri), size=count, p=area / area.sum())
    # uniform in a triangle: fold the unit square's upper half back onto the lower one
    a, b = rng.random(count), rng.random(count)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    w = np.stack([1 - a - b, a, b], axis=1)                                                # (N, 3)
    nb = tri[pick]                                                                          # (N, 3)
    child, guide, t = blend_children(g, c, radius, nb, w, clump)
    return Children(child, guide, nb, w, t)


def blend_children(strands, center, radius, neighbours, weights, clump=0.0, parameter=True):
    """Children of guides at given places: steps 2 (the root), 3 (the shape, with its partings) and 4 (the
    clump) above.

    The one blend every product of children uses (:func:`child_strands` for grooms, and the hair cards'
    layers, :mod:`artcg.geometry.layers`, which place their children once per scalp).

    Parameters
    ----------
    strands : (S, P, 3) float64, the guides, mesh units, root first
    center : (3,) float, scalp centre, mesh units
    radius : float, scalp radius, mesh units (the unit of :data:`PARTING`)
    neighbours : (N, 3) int, the three guides each child is blended from
    weights : (N, 3) float, their barycentric weights (non-negative, summing to 1)
    clump : float in [0, 1], or (N,) per child: the pull toward the guide of largest weight, ``clump * t``
    parameter : bool, also return t; else None in its place (a caller that resamples the children
        anyway: the parameter of the clumped children is another arc-length pass)

    Returns
    -------
    child (N, P, 3) float64 mesh units, guide (N,) int, t (N, P) float64 root-to-tip parameter
    """
    g, c = strands, center
    nb, w = np.asarray(neighbours, np.int64), np.asarray(weights, np.float64)
    count = len(nb)
    fast = jit.compiled("children_jit")
    if fast is not None:
        per_child = np.full(count, float(clump)) if np.ndim(clump) == 0 else np.ascontiguousarray(clump, np.float64)
        child, guide, t = fast.blend_children(np.ascontiguousarray(g, np.float64), np.asarray(c, np.float64),
                                              np.ascontiguousarray(nb), np.ascontiguousarray(w), per_child,
                                              bool(parameter), PARTING[0] * float(radius),
                                              PARTING[1] * float(radius))
        return child, guide, (t if parameter else None)
    roots = g[:, 0]
    # the root: the weighted point pushed out to the guide roots' weighted distance from the centre
    rel = roots[nb] - c                                                                     # (N, 3, 3)
    mix = np.einsum("nk,nkc->nc", w, rel)
    dist = np.einsum("nk,nk->n", w, np.linalg.norm(rel, axis=2))
    root = c + mix * (dist / np.maximum(np.linalg.norm(mix, axis=1), 1e-300))[:, None]
    # the shape: the guides' offsets from their roots, blended by the weights left after the partings
    shapes = g[nb] - roots[nb][:, :, None]                                                  # (N, 3, P, 3)
    own = np.argmax(w, axis=1)
    guide = nb[np.arange(count), own]
    apart = np.sqrt(((shapes - shapes[np.arange(count), own][:, None]) ** 2).sum(-1)).max(-1)  # (N, 3)
    x = np.clip((apart - PARTING[0] * radius) / ((PARTING[1] - PARTING[0]) * radius), 0.0, 1.0)
    lent = w * (1.0 - x * x * (3.0 - 2.0 * x))                          # (the own guide keeps its weight)
    child = root[:, None] + np.einsum("nk,nkpc->npc", lent / lent.sum(1, keepdims=True), shapes)
    clump = np.asarray(clump, np.float64)
    clumped = bool((clump > 0).any())
    t = arc_parameter(child) if clumped or parameter else None
    if clumped:
        child += (clump.reshape(-1, 1) * t if clump.ndim else clump * t)[..., None] * (g[guide] - child)
        t = arc_parameter(child) if parameter else None
    return child, guide, t


def sphere_places(roots, center, triangles, density, seed=0):
    """Where children grow at an even ``density``, fixed for a root grid: (neighbours (N, 3), weights (N, 3)).

    Points of a Fibonacci lattice over the whole unit sphere, ``round(4 pi density)`` of them (so
    ``density`` children per squared scalp radius, whatever the number of guides), turned by a seeded
    random rotation; each point inside a triangle of the guide roots' directions (``triangles`` (T, 3),
    :func:`scalp_triangles`) becomes a child of that triangle's three guides, with the barycentric weights
    of the point's ray through the triangle. Points outside every triangle (the face, the crown's hole)
    get none; a point in two (the grid's cells are covered twice) takes the first. Unlike
    :func:`child_strands`, the places do not depend on which guides have hair: a host moving through
    the latent space keeps its children where they were, and drops those whose guides are bald.

    Parameters
    ----------
    roots : (S, 3) float, the guide roots, mesh units
    center : (3,) float, scalp centre, mesh units
    triangles : (T, 3) int
    density : float >= 0, children per squared scalp radius of the sphere
    seed : int, the lattice's rotation
    """
    d = np.asarray(roots, np.float64) - np.asarray(center, np.float64).reshape(3)
    d /= np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-300)
    tri = np.asarray(triangles, np.int64).reshape(-1, 3)
    n = int(round(4.0 * np.pi * float(density)))
    if n == 0 or len(tri) == 0:
        return np.zeros((0, 3), np.int64), np.zeros((0, 3))
    i = np.arange(n) + 0.5
    polar, azimuth = np.arccos(1.0 - 2.0 * i / n), np.pi * (1.0 + 5.0 ** 0.5) * i
    p = np.stack([np.sin(polar) * np.cos(azimuth), np.cos(polar), np.sin(polar) * np.sin(azimuth)], 1)
    q, r = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    p = p @ (q * np.sign(np.diag(r))).T                                                   # a random rotation
    corners = np.transpose(d[tri], (0, 2, 1))                                              # (T, 3 xyz, 3 corners)
    ok = np.abs(np.linalg.det(corners)) > 1e-12
    tri, inverse = tri[ok], np.linalg.inv(corners[ok])
    owner, weights = np.full(n, -1), np.zeros((n, 3))
    for lo in range(0, n, 256):  # (chunks of points: (256, T, 3) at a time)
        x = np.einsum("tkc,nc->ntk", inverse, p[lo:lo + 256])
        total = x.sum(2)
        inside = (x >= -1e-12).all(2) & (total > 0)
        first = np.argmax(inside, axis=1)
        has = inside[np.arange(len(x)), first]
        owner[lo:lo + 256] = np.where(has, first, -1)
        w = x[np.arange(len(x)), first] / np.maximum(total[np.arange(len(x)), first], 1e-300)[:, None]
        weights[lo:lo + 256] = np.clip(w, 0.0, None)
    keep = owner >= 0
    w = weights[keep]
    return tri[owner[keep]], w / w.sum(1, keepdims=True)
