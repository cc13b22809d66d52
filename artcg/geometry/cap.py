"""The base cap: a mesh just above the scalp under the hair, so no bare scalp shows between cards.

Its shape is fixed per scalp (:class:`CapGrid`, built once per generator): a polar x azimuth grid of
``ROWS`` x ``COLUMNS`` directions from the scalp centre, polar angle 0 .. ``POLAR`` degrees from +Y
(azimuth 0 = +Z, as the root grid), each vertex on the head surface (or the scalp sphere) plus
``cards.cap_offset`` scalp radii, the crown closed by a strip of quads across the first ring. Per
hairstyle only its alpha changes (:func:`cap_alpha`): the grid vertices nearest a real strand's root
are hair; the mark is closed (dilated by ``GROW`` grid steps, filling the gaps between roots, then
eroded as many, so it ends at the outermost roots) and softened by ``SOFT`` box blurs, so the cap ends
in a soft hairline where the hair grows, not a helmet edge beyond it (the texture's streaks make the
alpha-tested edge ragged). Eroded one step less, it ended a step (some 0.06 r) past the hairline's
roots: a dark band of bare cap in front of the hair at the forehead and the temples, and a rim of cap
beside the ears where the source has none (the 8 MakeHuman styles: drawn silhouette IoU 0.924 -> 0.929
mean, afro01 0.878 -> 0.888, short01 0.922 -> 0.935; scalp show-through 0.46 -> 0.71 % mean, 1.15 ->
1.84 % worst, short02). Quads whose four corners are all transparent
are left out.

UVs point at the atlas's ``cap`` island (:mod:`artcg.geometry.material`): u around the head, v from
the crown down. numpy only; the browser's ``hair.js`` ports it (on the sphere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jit
from .cards import FLOAT, Cards

ROWS = 40          # rings from the crown down to POLAR
COLUMNS = 64       # vertices per ring (even: the crown strip pairs them)
POLAR = 130.0      # degrees from +Y: the cap reaches past the root grid's last row (115) to the nape
GROW = 2           # grid steps the hair mark is dilated by (roots are ~2 steps apart), then eroded by as many
SOFT = 2           # 3 x 3 box blurs of the dilated mark: the soft edge
MIN_ALPHA = 0.02   # quads with all corners below this are left out
CAP_SHADE = 0.7    # the cap's vertex colour: an under layer in the cards' shadow


@dataclass
class CapGrid:
    """The cap's fixed geometry on one scalp.

    vertices (V, 3) float64 mesh units, V = ROWS x (COLUMNS + 1) (the seam column repeated for UVs);
    normals (V, 3) unit, outward; uv (V, 2) in [0, 1] over the cap island (v = 0 at the crown);
    quads (F, 4) vertex indices, counter-clockwise seen from outside; directions (V, 3) unit, from the
    centre; rows, columns: the grid's shape (vertex (i, j) is i * (columns + 1) + j); surface (V,) mesh
    units, the head's (or the sphere's) distance from the centre along each direction (the cap less its offset).
    """

    vertices: np.ndarray
    normals: np.ndarray
    uv: np.ndarray
    quads: np.ndarray
    directions: np.ndarray
    tangents: np.ndarray
    rows: int
    columns: int
    surface: np.ndarray = None
    coarse: int = 1

    @property
    def grow(self):
        """Grid steps the hair mark is dilated by: ``GROW`` at full resolution, as many fewer on a coarser grid."""
        return max(1, round(GROW / self.coarse))

    @property
    def soft(self):
        """3 x 3 box blurs of the dilated mark (``SOFT`` at full resolution)."""
        return max(1, round(SOFT / self.coarse))


def grid_directions(rows=ROWS, columns=COLUMNS, polar=POLAR):
    """(rows, columns + 1, 3) unit directions of the cap grid: ring i at polar (i + 0.5) / rows x ``polar``
    degrees, column j at azimuth -180 + 360 j / columns degrees (j = columns repeats j = 0)."""
    theta = np.radians(polar) * (np.arange(rows) + 0.5) / rows
    phi = np.radians(-180.0 + 360.0 * np.arange(columns + 1) / columns)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    return np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1)


def cap_quads(rows=ROWS, columns=COLUMNS):
    """(F, 4) quads of the grid, outward counter-clockwise: the crown strip, then ring to ring."""
    w = columns + 1
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(columns), indexing="ij")
    a = (i * w + j).ravel()
    ring = np.stack([a, a + w, a + w + 1, a + 1], 1)  # (polar down, then azimuth on): outward seen from outside
    m = np.arange(columns // 2 - 1)
    crown = np.stack([m, m + 1, columns - 2 - m, columns - 1 - m], 1)
    return np.concatenate([crown, ring]).astype(np.int64)


def cap_grid(scalp, offset, coarse=1):
    """The :class:`CapGrid` of a :class:`artcg.geometry.scalp.Scalp`, ``offset`` scalp radii above its head
    (bisection along each direction to the head surface; where a direction misses the head's box, or
    there is no head, the sphere). ``coarse`` (1, 2 or 4): ``ROWS / coarse`` x ``COLUMNS / coarse``
    directions, for a coarser level of detail (its alpha grown and softened by as many fewer steps, so
    the hairline stays where it was)."""
    rows, columns = ROWS // int(coarse), COLUMNS // int(coarse)
    d = grid_directions(rows, columns)
    rows, w = d.shape[:2]
    dirs = d.reshape(-1, 3)
    c, r = scalp.center, scalp.radius
    dist = np.full(len(dirs), r)
    normals = dirs.copy()
    if scalp.head is not None:
        lo, hi = np.full(len(dirs), 0.3 * r), np.full(len(dirs), 2.0 * r)
        h_lo = scalp.height(c + lo[:, None] * dirs)
        h_hi = scalp.height(c + hi[:, None] * dirs)
        ok = (h_lo < 0) & (h_hi > 0)
        for _ in range(24):
            mid = 0.5 * (lo + hi)
            inside = scalp.height(c + mid[:, None] * dirs) < 0
            lo, hi = np.where(inside, mid, lo), np.where(inside, hi, mid)
        dist = np.where(ok, 0.5 * (lo + hi), r)
        _, n = scalp.height_and_normal(c + dist[:, None] * dirs)
        good = ok & (np.einsum("ij,ij->i", n, dirs) > 0.2)
        normals = np.where(good[:, None], n, dirs)
    verts = c + dist[:, None] * dirs + offset * r * normals
    # tangents down the head (d/d polar), off the normals: the way hair combed from the crown runs
    down = np.stack([dirs[:, 1] * dirs[:, 0], -(1.0 - dirs[:, 1] ** 2), dirs[:, 1] * dirs[:, 2]], 1)
    uv = np.stack(np.meshgrid(np.arange(rows) / (rows - 1), np.arange(w) / (w - 1), indexing="ij")[::-1], -1)
    quads = cap_quads(rows, w - 1)
    # vertex normals from the quads' winding (outward), so lighting follows the head's shape
    vn = np.zeros_like(verts)
    q = quads
    fn = np.cross(verts[q[:, 1]] - verts[q[:, 0]], verts[q[:, 3]] - verts[q[:, 0]]) + \
        np.cross(verts[q[:, 3]] - verts[q[:, 2]], verts[q[:, 1]] - verts[q[:, 2]])
    for k in range(4):
        np.add.at(vn, q[:, k], fn)
    vn = np.where((np.einsum("ij,ij->i", vn, dirs) > 0)[:, None], vn, dirs)
    vn /= np.linalg.norm(vn, axis=1, keepdims=True)
    down -= np.einsum("ij,ij->i", down, vn)[:, None] * vn
    length = np.linalg.norm(down, axis=1, keepdims=True)
    side = np.cross(vn, np.array([0.0, 0.0, 1.0]))  # at the crown, where "down" has no direction
    down = np.where(length > 1e-6, down / np.maximum(length, 1e-12),
                    side / np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12))
    return CapGrid(verts, vn, uv.reshape(-1, 2), quads, dirs, down, rows, w - 1, dist, int(coarse))


def cap_alpha(grid, strands, center, real):
    """(V,) alpha of the cap's vertices for one hairstyle: 1 under the hair, a soft edge, 0 elsewhere.

    strands (S, P, 3) mesh units; real (S,) bool, the strands that have hair (get cards). The grid
    vertices nearest each real strand's root are marked; the mark is dilated by the grid's ``grow``
    steps and eroded by as many (3 x 3, the azimuth wrapping round), blurred ``soft`` times, then
    doubled and clipped to [0, 1]. Only roots mark it: strands lying on the skin past the hairline (a
    fringe on the forehead) marked the face too, and the cap showed there as a dark mask between the
    fringe's cards; the dilation alone put a dark band one step beyond the front roots.
    """
    rows, cols = grid.rows, grid.columns
    fast = jit.compiled("cap_jit")
    if fast is not None:
        return fast.cap_alpha(rows, cols, np.ascontiguousarray(np.asarray(strands, np.float64)[:, 0]),
                              np.asarray(real, bool), np.asarray(center, np.float64), POLAR, grid.grow, grid.soft)
    mark = np.zeros((rows, cols), np.float64)
    s = np.asarray(strands, np.float64)[np.asarray(real, bool)]
    if len(s):
        p = s[:, 0] - np.asarray(center, np.float64)                                   # the roots
        n = np.maximum(np.sqrt(np.einsum("ij,ij->i", p, p)), 1e-12)
        theta = np.degrees(np.arccos(np.clip(p[:, 1] / n, -1.0, 1.0)))
        phi = np.degrees(np.arctan2(p[:, 0], p[:, 2]))
        i = np.rint(theta / POLAR * rows - 0.5).astype(np.int64)
        j = np.rint((phi + 180.0) / 360.0 * cols).astype(np.int64) % cols
        keep = (i >= 0) & (i < rows)
        mark[i[keep], j[keep]] = 1.0
    grown = mark.copy()
    for _ in range(grid.grow):
        grown = _box(grown, np.maximum)
    for _ in range(grid.grow):  # erosion: the minimum, as the maximum of the complement
        grown = 1.0 - _box(1.0 - grown, np.maximum)
    for _ in range(grid.soft):
        grown = _box(grown, None)
    alpha = np.clip(2.0 * grown, 0.0, 1.0)
    return np.concatenate([alpha, alpha[:, :1]], 1).ravel()  # the seam column repeats column 0


def _box(a, op):
    """3 x 3 neighbourhood of a (rows, cols) grid, wrapping in azimuth, edge rows repeated: the maximum
    (``op`` np.maximum) or the mean (``op`` None)."""
    up = np.concatenate([a[:1], a[:-1]])
    down = np.concatenate([a[1:], a[-1:]])
    if op is None:
        v = (up + a + down) / 3.0
        return (np.roll(v, 1, 1) + v + np.roll(v, -1, 1)) / 3.0
    v = op(op(up, a), down)
    return op(op(np.roll(v, 1, 1), v), np.roll(v, -1, 1))


def visible_quads(grid, alpha):
    """(F',) indices of the cap quads with a corner at least ``MIN_ALPHA`` opaque."""
    return np.flatnonzero((alpha[grid.quads] >= MIN_ALPHA).any(1))


def cap_cards(grid, alpha, island=None):
    """The cap as :class:`artcg.geometry.cards.Cards` (strand -1, no widths): the visible quads and their
    vertices, UVs in ``island`` (u0, v0, u1, v1), colours grey ``CAP_SHADE`` with ``alpha`` (V,) in A,
    tangents down the head."""
    fast = jit.compiled("cap_jit")
    if fast is not None:
        v, q, uv, nrm, colors, tangents = fast.cap_cards(
            grid.quads, np.asarray(alpha, np.float64), MIN_ALPHA, grid.vertices, grid.normals, grid.tangents, grid.uv,
            np.asarray((0.0, 0.0, 1.0, 1.0) if island is None else island, np.float64), CAP_SHADE)
        return Cards(v, q, uv, nrm, np.full(len(q), -1, np.int64), np.zeros((0, 2), FLOAT), colors, tangents)
    quads = grid.quads[visible_quads(grid, alpha)]
    # the vertices the visible quads use, in order, and the quads renumbered onto them: a mark and a
    # running count over the grid's vertices (what np.unique gives, without its sort)
    mark = np.zeros(len(grid.vertices), bool)
    mark[quads.ravel()] = True
    used = np.flatnonzero(mark)
    inverse = (np.cumsum(mark) - 1)[quads]
    uv = grid.uv[used]
    if island is not None:
        u0, v0, u1, v1 = island
        uv = np.stack([u0 + (u1 - u0) * uv[:, 0], v0 + (v1 - v0) * uv[:, 1]], 1)
    colors = np.empty((len(used), 4), FLOAT)
    colors[:, :3] = CAP_SHADE
    colors[:, 3] = alpha[used]
    tangents = np.ones((len(used), 4), FLOAT)
    tangents[:, :3] = grid.tangents[used]
    return Cards(grid.vertices[used].astype(FLOAT), inverse.reshape(-1, 4).astype(np.int64), uv.astype(FLOAT),
                 grid.normals[used].astype(FLOAT), np.full(len(quads), -1, np.int64), np.zeros((0, 2), FLOAT),
                 colors, tangents)
