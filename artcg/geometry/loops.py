"""Loops stage: edge loops that follow the hair flow, grown into pivotal strands.

Dissertation sections 3.3.1-3.3.3 grow pivotal strands from a *root loop*
(the boundary loop nearest the scalp). That works for cards, but real hair
meshes also hold helmet shells (the crown is a pole, the only boundary is the
hairline), caps and sheets that start at a parting, cards draped over the
head and closed tubes. So the edge-loop family is chosen by the hair itself:

* every quad has two edge-loop families (sides 0/2 and sides 1/3); the one
  whose loops span more of the scalp's *flow potential* (``Scalp.flow_potential``:
  arc length down from the crown plus height above the head) is the hair's
  direction there (each edge loop is scored whole, by its range of potential);
* the preferences are smoothed through the signed quad graph, so each grid
  patch takes one family (the parity is only broken around odd poles);
* *flow lines* are the maximal edge loops of flow edges (through valence-4
  vertices, stopping at poles and where the labelling changes);
* each flow line is cut where its potential turns (by more than ``TURN``) into
  runs rooted at their low end, so a line crossing a parting or the crown
  becomes two strands rooted there, a card draped over the head is rooted where
  it crosses the scalp, and a sheet folded under at its hem ends there;
* every root under a sheet gets the sheet's *streamline* through the point over
  it (:meth:`HairFlow.streamline`), an iso-parameter line between edge loops;
* a *closed tube* (a ring cross-section repeated along a length, as in braids
  and ponytails) becomes three strands: its centre line, and the lines along its
  surface on its inner and outer sides, toward and away from the head centre
  (:func:`tube_lines`). A strand's ribbon lies across the hair, tangent to the
  sphere round the head centre, so a round tube's depth away from the head
  (what a side view sees of a plait hanging down the back) shows only through
  lines spread over that depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve
from scipy.spatial import cKDTree

# how far (in quads, about 1 / sqrt of this) a quad's preference reaches when smoothed
_LOCALITY = 1e-3
# hair does not flow back against the potential by more than this (scalp radii): a line
# that turns by more (a sheet folded under at its hem, a line over the crown) is cut there;
# smaller wiggles are curls, or hair from a side parting passing over the crown
TURN = 0.4
# a closed edge loop counts this much of its range of potential: hoops round a tie tilted off the crown
# (a cap gathered into a plait or a ponytail) span about as much potential as the hair running to the tie,
# while hair seldom runs round a loop; a loop over the crown that is hair still counts (0.5 left a cap tied
# 32 degrees off the crown as hoops; MakeHuman as at 0.5 or better)
CLOSED_WEIGHT = 0.25
# barycentric slack of a ray-quad hit (a ray through a shared vertex or edge hits), and the relative
# difference in distance under which two hits of one ray are the same layer
EDGE_SLACK = 1e-9


@dataclass
class LoopReport:
    """What strand extraction found and skipped in one mesh."""

    submeshes: int = 0
    strands: int = 0
    flow_lines: int = 0  # maximal edge loops of flow edges
    split_at_root: int = 0  # flow lines cut where they turn (a parting, the crown, a draped card, a folded hem)
    tubes: int = 0  # closed tubes, each given as its centre line and its inner and outer side lines
    closed_lines: int = 0  # closed flow loops with no root (skipped)
    poles_hit: int = 0  # flow lines stopped at an interior pole


def submeshes(quads, n_vertices):
    """Label each quad with its connected sub-mesh.

    Returns
    -------
    labels : (Q,) int, sub-mesh id of each quad
    count : int
    """
    q = np.asarray(quads, np.int64)
    if len(q) == 0:
        return np.zeros(0, np.int64), 0
    rows = np.repeat(q[:, 0], 3)
    cols = q[:, 1:].ravel()
    graph = sp.coo_matrix((np.ones(len(rows), np.int8), (rows, cols)), shape=(n_vertices, n_vertices))
    _, vertex_label = connected_components(graph, directed=False)
    used, labels = np.unique(vertex_label[q[:, 0]], return_inverse=True)
    return labels.reshape(-1), len(used)


class QuadGrid:
    """Edges, incidences and edge-loop continuations of a quad mesh (all sub-meshes at once).

    Attributes
    ----------
    quads : (Q, 4) int
    edges : (E, 2) int, sorted vertex pairs
    side_edge : (Q, 4) int, edge id of side k (corner k -> corner k+1) of each quad
    edge_quads : (E, 2) int, the quads on each edge (-1 where fewer; edges on more than two
        quads keep two and are treated as breaks of the grid)
    edge_side : (E, 2) int, the side index of the edge in each of those quads
    boundary : (E,) bool, edges on one quad
    valence : (V,) int, edges at each vertex
    """

    def __init__(self, quads, n_vertices):
        q = np.asarray(quads, np.int64).reshape(-1, 4)
        self.quads = q
        sides = np.stack([q, np.roll(q, -1, axis=1)], axis=-1)  # (Q, 4, 2)
        flat = np.sort(sides.reshape(-1, 2), axis=1)
        self.edges, inverse, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
        inverse = inverse.reshape(-1)
        self.side_edge = inverse.reshape(-1, 4)
        n_e = len(self.edges)
        order = np.argsort(inverse, kind="stable")
        first = np.searchsorted(inverse[order], np.arange(n_e))
        rank = np.arange(len(order)) - first[inverse[order]]
        keep = rank < 2
        self.edge_quads = np.full((n_e, 2), -1, np.int64)
        self.edge_side = np.full((n_e, 2), -1, np.int64)
        self.edge_quads[inverse[order][keep], rank[keep]] = order[keep] // 4
        self.edge_side[inverse[order][keep], rank[keep]] = order[keep] % 4
        self.counts = counts
        self.boundary = counts == 1
        self.valence = np.bincount(self.edges.ravel(), minlength=n_vertices)
        self.on_boundary = np.zeros(n_vertices, bool)
        self.on_boundary[self.edges[self.boundary].ravel()] = True
        self._continuation = self._continuations(n_vertices)

    def _continuations(self, n_vertices):
        """dict (edge, vertex) -> the next edge of the edge loop leaving ``vertex``, for every
        edge end where the loop goes on (a regular interior vertex, or along a smooth boundary)."""
        # pairs of edges meeting at a corner of a quad: they are neighbours, not opposite
        q = self.quads
        adjacent = set()
        prev_side = self.side_edge[:, [3, 0, 1, 2]]  # side ending at corner k
        for a, b, v in zip(prev_side.ravel().tolist(), self.side_edge.ravel().tolist(), q.ravel().tolist()):
            adjacent.add((a, b, v))
            adjacent.add((b, a, v))
        at = [[] for _ in range(n_vertices)]
        for e, (u, w) in enumerate(self.edges.tolist()):
            at[u].append(e)
            at[w].append(e)
        bad = self.counts > 2  # non-manifold edges break the grid
        cont = {}
        for v, es in enumerate(at):
            if not es or any(bad[e] for e in es):
                continue
            if len(es) == 4 and not self.on_boundary[v]:
                for e in es:
                    opp = [f for f in es if f != e and (e, f, v) not in adjacent]
                    if len(opp) == 1:
                        cont[(e, v)] = opp[0]
            elif len(es) == 3 and self.on_boundary[v]:
                along = [e for e in es if self.boundary[e]]
                if len(along) == 2:
                    cont[(along[0], v)] = along[1]
                    cont[(along[1], v)] = along[0]
        return cont

    def next_edge(self, e, v):
        """The edge after ``e`` on its edge loop, leaving vertex ``v``; None where the loop stops."""
        return self._continuation.get((e, v))


def flow_family(grid, potential_values):
    """Per quad, the edge-loop family that runs with the hair.

    Each edge loop of the mesh (maximal, through regular vertices) is scored by
    the range of the flow potential along it: hair runs from a root down to a tip,
    across the most potential, while loops across the hair (hoops round the head,
    the line of a parting, a card's width) stay at nearly one potential. A range is
    independent of a loop's length, so long hoops do not win over short hair, and
    a loop crossing a parting is judged whole, not by its flat middle. The quads'
    preferences are then smoothed over their grid patch, so each patch takes one family.

    Parameters
    ----------
    grid : QuadGrid
    potential_values : (V,) float, the flow potential at each vertex (mesh units)

    Returns
    -------
    (Q,) bool: True where sides 0 and 2 (corner 0 -> 1, corner 3 -> 2) run with the
    hair, False where sides 1 and 3 do.
    """
    q, h = grid.quads, potential_values
    spread = np.zeros(len(grid.edges))
    for verts, closed, ids in _trace(grid, np.ones(len(grid.edges), bool)):
        # a loop of one edge (across a card) is weaker evidence than a loop of many, a closed loop than
        # an open one (CLOSED_WEIGHT)
        spread[ids] = np.ptp(h[verts]) * len(ids) / (len(ids) + 1.0) * (CLOSED_WEIGHT if closed else 1.0)
    ra = spread[grid.side_edge[:, 0]] + spread[grid.side_edge[:, 2]]
    rb = spread[grid.side_edge[:, 1]] + spread[grid.side_edge[:, 3]]
    pref = (ra - rb) / np.maximum(ra + rb, 1e-300)
    # couplings across shared edges: side k of one quad and side k' of the other are the same
    # edge, which is a flow edge in both or in neither: x' = x * (-1)^(k + k')
    two = (grid.edge_quads >= 0).all(axis=1) & (grid.counts == 2)
    qa, qb = grid.edge_quads[two, 0], grid.edge_quads[two, 1]
    sign = np.where((grid.edge_side[two, 0] + grid.edge_side[two, 1]) % 2 == 0, 1.0, -1.0)
    n_q = len(q)
    # the preferences smoothed through the signed couplings: (D - J) x + eps x = eps pref
    # (a signed graph Laplacian). On a grid patch without odd poles this is an ordinary
    # diffusion in the patch's own gauge, so a whole sheet follows its overall preference,
    # and a margin whose local preference disagrees (the front of a parting) is outvoted;
    # around odd poles the seams fall where the preferences are weakest. It does not depend
    # on the order of the quads, so a re-triangulated copy gets the same flow
    signed = sp.coo_matrix((np.concatenate([sign, sign]), (np.concatenate([qa, qb]), np.concatenate([qb, qa]))),
                           shape=(n_q, n_q)).tocsr()
    degree = np.asarray(abs(signed).sum(axis=1)).ravel()
    smooth = spsolve((sp.diags(degree + _LOCALITY) - signed).tocsc(), pref * _LOCALITY) if n_q > 1 else pref
    return np.atleast_1d(smooth) >= 0


def _trace(grid, is_line_edge):
    """Maximal edge loops made of edges with ``is_line_edge``.

    Returns
    -------
    list of (vertex list, closed bool, edge id list)
    """
    edges = grid.edges
    todo = np.asarray(is_line_edge, bool).copy()
    lines = []
    for e0 in np.flatnonzero(todo).tolist():
        if not todo[e0]:
            continue
        todo[e0] = False
        a, b = edges[e0].tolist()
        # forward from b, then backward from a
        halves, used, closed = [], [[], []], False
        for side, start in enumerate((b, a)):
            path, e, v = [], e0, start
            while True:
                f = grid.next_edge(e, v)
                if f is None or not is_line_edge[f]:
                    break
                if f == e0:
                    closed = True
                    break
                if not todo[f]:
                    break
                todo[f] = False
                u, w = edges[f].tolist()
                v = w if u == v else u
                path.append(v)
                used[side].append(f)
                e = f
            halves.append(path)
            if closed:
                break
        if closed:  # the forward walk came back to a
            lines.append(([a, b] + halves[0][:-1], True, [e0] + used[0]))
        else:
            lines.append((halves[1][::-1] + [a, b] + halves[0], False, used[1][::-1] + [e0] + used[0]))
    return lines


def _tubes(vertices, grid, rings_family_lines, center, along_edge):
    """Closed tubes: their quads and centre lines.

    A tube ring is a closed edge loop that the line through the head centre along
    the ring's normal does not pass through: a hoop round the head (or round the
    crown of a helmet shell) has the head's axis through it, a ponytail's or a
    braid's ring does not.

    Returns
    -------
    list of tubes, each (rings: list of vertex lists in order along the tube,
    centre: (k, 3) their centroids)
    """
    rings = []
    for verts, closed, _ in rings_family_lines:
        if not closed or len(verts) < 3:
            continue
        p = vertices[verts]
        m = p.mean(axis=0)
        rho = np.linalg.norm(p - m, axis=1).mean()
        normal = np.linalg.svd(p - m, full_matrices=False)[2][-1]
        off = (m - center) - ((m - center) @ normal) * normal
        if np.linalg.norm(off) > rho:  # the head's axis along the ring's normal misses it
            rings.append(verts)
    if not rings:
        return []
    ring_of = {}
    for k, verts in enumerate(rings):
        for v in verts:
            ring_of.setdefault(v, k)
    # rings are joined along the tube by the other family's edges
    a, b = grid.edges[along_edge, 0], grid.edges[along_edge, 1]
    pairs = {(ring_of[u], ring_of[w]) for u, w in zip(a.tolist(), b.tolist())
             if u in ring_of and w in ring_of and ring_of[u] != ring_of[w]}
    n = len(rings)
    if pairs:
        ij = np.array(sorted(pairs))
        graph = sp.coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(n, n))
        graph = ((graph + graph.T) > 0).tocsr()
    else:
        graph = sp.csr_matrix((n, n))
    count, label = connected_components(graph, directed=False)
    centroids = np.array([vertices[r].mean(axis=0) for r in rings])
    tubes = []
    degree = np.asarray(graph.sum(axis=1)).ravel()
    for c in range(count):
        members = np.flatnonzero(label == c)
        if len(members) < 2 or degree[members].max() > 2:
            continue  # a single ring, or rings that branch: not a simple tube
        ends = members[degree[members] == 1]
        if len(ends) != 2:
            continue  # a closed torus
        order, prev, cur = [int(ends[0])], -1, int(ends[0])
        while True:
            nxt = [int(j) for j in graph.indices[graph.indptr[cur]:graph.indptr[cur + 1]] if j != prev]
            if not nxt:
                break
            prev, cur = cur, nxt[0]
            order.append(cur)
        tubes.append(([rings[k] for k in order], centroids[order]))
    return tubes


def tube_lines(vertices, rings, centre, center):
    """(3, k, 3): a tube's centre line, then the lines along its surface on its inner and outer sides.

    At each ring the *depth* direction is the ring's direction from the head ``center`` with its
    component along the tube taken out; the side lines pass where the ray from the ring's centroid
    along minus and plus that direction crosses the ring's polygon, so they lie on the tube's own
    surface, between its lengthwise edge loops, and follow it through every bend and crossing.
    """
    centre = np.asarray(centre, np.float64)
    k = len(centre)
    tangent = np.gradient(centre, axis=0) if k > 1 else np.zeros_like(centre)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-300)
    out = np.repeat(centre[None], 3, axis=0)
    for j, ring in enumerate(rings):
        p = vertices[ring] - centre[j]
        t = tangent[j]
        depth = (centre[j] - center) - ((centre[j] - center) @ t) * t
        if np.linalg.norm(depth) <= 1e-12 * max(np.linalg.norm(centre[j] - center), 1e-300):
            continue  # the tube points at the head centre here: no depth across it
        depth /= np.linalg.norm(depth)
        across = np.cross(t, depth)
        x, y = p @ depth, p @ across  # the ring in the plane across the tube
        x2, y2 = np.roll(x, -1), np.roll(y, -1)
        for row, sign in ((1, -1.0), (2, 1.0)):
            # ring edges the ray (sign * depth, from the centroid) crosses: y changes sign along them
            crosses = (y * y2 <= 0) & (y != y2)
            f = np.where(crosses, y / np.where(crosses, y - y2, 1.0), 0.0)
            at = x + f * (x2 - x)
            hit = crosses & (sign * at > 0)
            if hit.any():
                out[row, j] = centre[j] + at[hit][np.argmax(sign * at[hit])] * depth
    return out


def turning_points(h, tolerance):
    """Indices where a sequence turns: its ends plus every extremum that the sequence reached
    by moving more than ``tolerance`` and left by moving more than ``tolerance`` back (a
    zigzag filter: the wiggles of a curl and a dip by a parting are not turns).

    Parameters
    ----------
    h : (k,) float
    tolerance : float, same units

    Returns
    -------
    sorted int list starting with 0 and ending with k - 1
    """
    h = np.asarray(h, np.float64)
    turns, trend, ext = [0], 0, 0  # trend +1 rising, -1 falling, 0 not yet clear of the start
    for i in range(1, len(h)):
        if trend == 0:
            if abs(h[i] - h[0]) > tolerance:
                trend, ext = (1 if h[i] > h[0] else -1), i
        elif trend * (h[i] - h[ext]) > 0:
            ext = i  # further the same way
        elif trend * (h[ext] - h[i]) > tolerance:
            turns.append(ext)
            trend, ext = -trend, i
    if turns[-1] != len(h) - 1:
        turns.append(len(h) - 1)
    return turns


def root_and_split(line, h, tolerance):
    """Cut a line into runs along which the potential ``h`` rises; each is rooted at its low end.

    A line crossing a parting or the crown (a low point inside) gives two strands
    rooted there; a sheet folded back at its hem (a high point inside, as a bob's
    inner layer) gives two strands with their tips there.

    Returns
    -------
    list of pieces of ``line`` (at least 2 points each), root first
    """
    h = np.asarray(h, np.float64)
    pieces = []
    turns = turning_points(h, tolerance)
    for a, b in zip(turns[:-1], turns[1:]):
        part = line[a:b + 1] if h[b] >= h[a] else line[a:b + 1][::-1]
        if len(part) >= 2:
            pieces.append(part)
    return pieces


def rising_part(line, h, tolerance):
    """The start of ``line`` up to its peak before the potential ``h`` first falls back by more
    than ``tolerance`` (where it turns, its tip); at least two points."""
    h = np.asarray(h, np.float64)
    fallen = np.flatnonzero(np.maximum.accumulate(h) - h > tolerance)
    if len(fallen) == 0:
        return line
    return line[:max(int(np.argmax(h[:fallen[0]])) + 1, 2)]


def _ray_quads(origin, directions, corners, candidates):
    """Every hit of rays from ``origin`` on candidate quads (each split into two triangles,
    then refined on the bilinear patch).

    Parameters
    ----------
    origin : (3,); directions : (R, 3) unit
    corners : (Q, 4, 3) quad corners
    candidates : list of R int arrays, quads to test per ray

    Returns
    -------
    ray (H,), quad (H,), s (H,), t (H,) bilinear parameters and distance (H,) of each hit,
    sorted by ray, then distance
    """
    empty = (np.zeros(0, np.int64),) * 2 + (np.zeros(0),) * 3
    ray = np.repeat(np.arange(len(directions)), [len(c) for c in candidates])
    if len(ray) == 0:
        return empty
    cand = np.concatenate([np.asarray(c, np.int64) for c in candidates])
    d = directions[ray]
    c = corners[cand]
    best = np.full(len(cand), np.inf)
    st = np.zeros((len(cand), 2))
    # triangles (0, 1, 2) and (0, 2, 3); Moller-Trumbore
    for a, b, e, to_st in ((0, 1, 2, lambda u, v: (u + v, v)), (0, 2, 3, lambda u, v: (u, u + v))):
        e1, e2 = c[:, b] - c[:, a], c[:, e] - c[:, a]
        pv = np.cross(d, e2)
        det = np.einsum("ij,ij->i", e1, pv)
        ok = np.abs(det) > 1e-14 * np.einsum("ij,ij->i", e1, e1)
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        tv = origin - c[:, a]
        u = np.einsum("ij,ij->i", tv, pv) * inv
        qv = np.cross(tv, e1)
        v = np.einsum("ij,ij->i", d, qv) * inv
        lam = np.einsum("ij,ij->i", e2, qv) * inv
        # (a little slack: a ray through a shared vertex or edge must not slip between the quads there)
        hit = ok & (u >= -EDGE_SLACK) & (v >= -EDGE_SLACK) & (u + v <= 1 + EDGE_SLACK) & (lam > 0) & (lam < best)
        s_, t_ = to_st(u, v)
        best = np.where(hit, lam, best)
        st[hit] = np.stack([s_, t_], axis=1)[hit]
    found = np.isfinite(best)
    ray, quad, lam = ray[found], cand[found], best[found]
    s_, t_ = st[found, 0], st[found, 1]
    # refine on the bilinear patch itself (Newton on P(s, t) = origin + lam d), so the hit
    # does not depend on which diagonal split the quad: a re-triangulated copy agrees
    cq, dq = corners[quad], directions[ray]
    for _ in range(4):
        w = np.stack([(1 - s_) * (1 - t_), s_ * (1 - t_), s_ * t_, (1 - s_) * t_], axis=1)
        f = np.einsum("rk,rkj->rj", w, cq) - origin - lam[:, None] * dq
        ds = (1 - t_)[:, None] * (cq[:, 1] - cq[:, 0]) + t_[:, None] * (cq[:, 2] - cq[:, 3])
        dt = (1 - s_)[:, None] * (cq[:, 3] - cq[:, 0]) + s_[:, None] * (cq[:, 2] - cq[:, 1])
        jac = np.stack([ds, dt, -dq], axis=2)
        ok = np.abs(np.linalg.det(jac)) > 1e-300
        step = np.zeros_like(f)
        step[ok] = np.linalg.solve(jac[ok], f[ok][..., None])[..., 0]
        s_, t_, lam = s_ - step[:, 0], t_ - step[:, 1], lam - step[:, 2]
    order = np.lexsort((lam, ray))
    ray, quad, s_, t_, lam = ray[order], quad[order], np.clip(s_, 0, 1)[order], np.clip(t_, 0, 1)[order], lam[order]
    # one hit where the ray meets the quads around a shared vertex or edge (the same layer), not one each
    again = np.zeros(len(ray), bool)
    again[1:] = (ray[1:] == ray[:-1]) & (lam[1:] - lam[:-1] <= EDGE_SLACK * np.maximum(lam[1:], 1e-300))
    keep = ~again
    return ray[keep], quad[keep], s_[keep], t_[keep], lam[keep]


class HairFlow:
    """The hair flow over a quad mesh: per-quad edge-loop family, flow lines, streamlines.

    Parameters
    ----------
    vertices : (V, 3) float, mesh units
    quads : (Q, 4) int
    scalp : artcg.geometry.scalp.Scalp
        Gives the flow potential (``flow_potential``) that picks each patch's
        edge-loop family and each line's root, and the head centre (tubes).
    """

    def __init__(self, vertices, quads, scalp):
        vertices = np.asarray(vertices, np.float64).reshape(-1, 3)
        quads = np.asarray(quads, np.int64).reshape(-1, 4)
        # coincident vertices are one vertex of the grid: a card cut into pieces that share
        # their cut row (or a seam split for UVs) keeps flowing across the cut
        if len(vertices):
            scale = max(float(np.abs(vertices).max()), 1e-300)
            _, first, weld = np.unique(np.round(vertices / (1e-9 * scale)), axis=0, return_index=True,
                                       return_inverse=True)
            vertices, quads = vertices[first], weld.reshape(-1)[quads]
        self.vertices, self.quads = vertices, quads
        self.scalp = scalp
        self.turn = TURN * scalp.radius
        self._over_index = None  # (height, quads near the scalp, their largest size, KD-tree) for over()
        n_v = len(self.vertices)
        self.potential = np.zeros(n_v)
        self.tubes, self.tube_of, self.tube_lines = [], np.zeros((0, 2), np.int64), []
        if len(self.quads) == 0:
            return
        self.grid = QuadGrid(self.quads, n_v)
        used = np.unique(self.quads)
        self.potential[used] = scalp.flow_potential(self.vertices[used])
        self.a_flows = flow_family(self.grid, self.potential)
        # an edge is a flow edge when every quad on it says so (side k flows where k's
        # parity matches the quad's family), a cross edge when every quad says it is not
        side_flow = np.where(np.arange(4)[None, :] % 2 == 0, self.a_flows[:, None], ~self.a_flows[:, None])
        votes = np.zeros(len(self.grid.edges))
        np.add.at(votes, self.grid.side_edge.ravel(), np.where(side_flow.ravel(), 1.0, -1.0))
        self.flow_edge = votes == self.grid.counts
        self.cross_edge = votes == -self.grid.counts
        self.flow_lines = _trace(self.grid, self.flow_edge)
        cross_lines = _trace(self.grid, self.cross_edge)
        # closed tubes, whichever family their rings fell in; each quad on a tube ring knows
        # its tube and ring, so a streamline that lands on a tube follows the centre line
        self.tubes = []
        for rings, along in ((cross_lines, self.flow_edge), (self.flow_lines, self.cross_edge)):
            self.tubes += _tubes(self.vertices, self.grid, rings, scalp.center, along)
        self.tube_of = np.full((len(self.quads), 2), -1)  # (tube, ring) of each quad
        ring_at = {}
        # each tube's centre line and side lines (inner, outer: :func:`tube_lines`)
        self.tube_lines = [tube_lines(self.vertices, rings, centre, scalp.center) for rings, centre in self.tubes]
        for k, (rings, _) in enumerate(self.tubes):
            for j, ring in enumerate(rings):
                for v in ring:
                    ring_at[v] = (k, j)
        for qi, quad in enumerate(self.quads.tolist()):
            hits = [ring_at[v] for v in quad if v in ring_at]
            if len(hits) >= 2:
                self.tube_of[qi] = min(hits)

    def pivotal_strands(self, report=None):
        """Flow lines rooted at their lowest potential, tubes as their centre and side lines; root first.

        Returns
        -------
        list of (k_i, 3) float arrays, k_i >= 2, ordered root -> tip.
        """
        report = report if report is not None else LoopReport()
        if len(self.quads) == 0:
            return []
        vertices, grid, h = self.vertices, self.grid, self.potential
        report.submeshes += submeshes(self.quads, len(vertices))[1]
        tube_verts = {v for rings, _ in self.tubes for ring in rings for v in ring}
        report.tubes += len(self.tubes)
        strands = []
        for verts, closed, _ in self.flow_lines:
            if tube_verts and tube_verts.intersection(verts):
                continue  # replaced by the tube's centre and side lines
            if closed:
                report.closed_lines += 1
                continue
            report.flow_lines += 1
            for v in (verts[0], verts[-1]):
                if not grid.on_boundary[v] and grid.valence[v] != 4:
                    report.poles_hit += 1
            line = np.asarray(verts)
            pieces = root_and_split(line, h[line], self.turn)
            report.split_at_root += len(pieces) > 1
            strands.extend(vertices[part] for part in pieces)
        for lines in self.tube_lines:
            for line in lines:
                strands.extend(root_and_split(line, self.scalp.flow_potential(line), self.turn))
        report.strands += len(strands)
        return strands

    def on_tubes(self, strands):
        """(n,) bool: the strands (root first, as :meth:`pivotal_strands` gives them and repair keeps them) that
        are pieces of a closed tube's lines, every point on one of them."""
        out = np.zeros(len(strands), bool)
        if not self.tube_lines or not len(strands):
            return out
        pts = np.concatenate([lines.reshape(-1, 3) for lines in self.tube_lines])
        tree = cKDTree(pts)
        tol = 1e-9 * max(float(np.abs(pts).max()), 1.0)
        for i, s in enumerate(strands):
            out[i] = len(s) >= 2 and bool((tree.query(np.asarray(s, np.float64))[0] <= tol).all())
        return out

    def over(self, points, vicinity, height):
        """The layers of hair over (R, 3) points: every sheet hit by the ray from the scalp
        centre through each point, among quads whose centres lie within ``vicinity`` (mesh
        units on the sphere) and at most ``height`` above the sphere.

        Returns
        -------
        list of R lists of (quad, s, t), innermost layer first
        """
        points = np.asarray(points, np.float64).reshape(-1, 3)
        out = [[] for _ in range(len(points))]
        if len(self.quads) == 0 or len(points) == 0:
            return out
        corners = self.vertices[self.quads]
        c = self.scalp.center
        if self._over_index is None or self._over_index[0] != height:  # one KD-tree per height, reused
            centre = corners.mean(axis=1)
            idx = np.flatnonzero(np.linalg.norm(centre - c, axis=1) <= self.scalp.radius + height)
            # a quad's centre can lie up to its own size from the hit: widen the search by the largest
            size = np.linalg.norm(corners[idx, 2] - corners[idx, 0], axis=1).max() if len(idx) else 0.0
            self._over_index = (height, idx, size, cKDTree(self.scalp.project(centre[idx])) if len(idx) else None)
        _, idx, size, tree = self._over_index
        if len(idx) == 0:
            return out
        cand = [idx[np.asarray(k, np.int64)] for k in tree.query_ball_point(self.scalp.project(points),
                                                                               vicinity + size)]
        dirs = points - c
        dirs /= np.maximum(np.linalg.norm(dirs, axis=1, keepdims=True), 1e-300)
        for ray, quad, s, t, dist in zip(*_ray_quads(c, dirs, corners, cand)):
            if dist <= self.scalp.radius + height:
                out[ray].append((int(quad), float(s), float(t)))
        return out

    def streamline(self, quad, s, t, max_steps=None):
        """The flow line through (s, t) of ``quad``, from there downstream to its tip.

        An iso-parameter line of the sheet's (u, v) domain: across each quad it keeps
        its fraction between the two flow edges, so it runs between the mesh's own edge
        loops. (k, 3) points: the start, then one point per quad edge crossed.
        """
        q, v, grid, h = self.quads, self.vertices, self.grid, self.potential
        max_steps = max_steps or len(q) + 1
        if self.tube_of[quad, 0] >= 0:  # a tube's flow: of its lines, the one nearest the point, from this ring on
            k, j = self.tube_of[quad]
            lines = self.tube_lines[k]
            c = v[q[quad]]
            at = ((1 - s) * (1 - t)) * c[0] + (s * (1 - t)) * c[1] + (s * t) * c[2] + ((1 - s) * t) * c[3]
            line = lines[int(np.argmin(np.linalg.norm(lines[:, j] - at, axis=1)))]
            hc = self.scalp.flow_potential(line)
            rest = line[j:] if hc[-1] >= hc[0] else line[:j + 1][::-1]
            return rising_part(rest, self.scalp.flow_potential(rest), self.turn)

        def point(qi, s_, t_):
            c = v[q[qi]]
            return ((1 - s_) * (1 - t_)) * c[0] + (s_ * (1 - t_)) * c[1] + (s_ * t_) * c[2] + ((1 - s_) * t_) * c[3]

        def walk(qi, s, t, direction):
            """Points where the iso-line leaves each quad, from (s, t) of quad qi onward."""
            along_s = bool(self.a_flows[qi])
            out, pot, seen = [], [], {qi}
            for _ in range(max_steps):
                # exit side and the fraction along it (side k runs corner k -> corner k+1)
                if along_s:
                    side, f = (1, t) if direction > 0 else (3, 1.0 - t)
                else:
                    side, f = (2, 1.0 - s) if direction > 0 else (0, s)
                a, b = q[qi, side], q[qi, (side + 1) % 4]
                out.append((1 - f) * v[a] + f * v[b])
                pot.append((1 - f) * h[a] + f * h[b])  # the vertices' potential, interpolated
                e = grid.side_edge[qi, side]
                if grid.counts[e] != 2 or not self.cross_edge[e]:
                    break  # the boundary, or the grid's labelling breaks
                nq, ns = grid.edge_quads[e], grid.edge_side[e]
                k = 1 if nq[1] == qi and ns[1] == side else 0  # which of the two is this quad
                nxt, nside = int(nq[1 - k]), int(ns[1 - k])
                if nxt in seen:
                    break
                seen.add(nxt)
                g = 1.0 - f if q[nxt, nside] == b else f  # fraction along the entered side
                along_s = bool(self.a_flows[nxt])
                s, t, direction = ((g, 0.0, 1), (1.0, g, -1), (1.0 - g, 1.0, -1), (0.0, 1.0 - g, 1))[nside]
                if along_s != (nside % 2 == 1):
                    break  # entered through a flow edge: labelling conflict
                qi = nxt
            return out, pot

        # the whole iso-line through the point, cut into runs like a pivotal strand; the run
        # holding the point, from the point to that run's tip
        (ahead, h_ahead), (behind, h_behind) = walk(quad, s, t, 1), walk(quad, s, t, -1)
        line = np.array(behind[::-1] + [point(quad, s, t)] + ahead)
        here = len(behind)
        w = np.array([(1 - s) * (1 - t), s * (1 - t), s * t, (1 - s) * t])
        hl = np.array(h_behind[::-1] + [float(w @ h[q[quad]])] + h_ahead)
        turns = turning_points(hl, self.turn)
        # each run holding the point (two when the point is where the line turns, as at the
        # crown) offers the part from the point to its tip; the longer hair is taken, so the
        # choice does not depend on which way the walk went
        best, best_length = line[here:here + 1], -1.0
        for a, b in zip(turns[:-1], turns[1:]):
            if not a <= here <= b:
                continue
            part = line[here:b + 1] if hl[b] >= hl[a] else line[a:here + 1][::-1]
            length = np.linalg.norm(np.diff(part, axis=0), axis=1).sum()
            if length > best_length:
                best, best_length = part, length
        return best  # a single point when the hit is at the tip: too short, and dropped


def pivotal_strands(vertices, quads, scalp, report=None):
    """Pivotal strand polylines of a quad mesh, root first, along the hair flow.

    Parameters
    ----------
    vertices : (V, 3) float, mesh units
    quads : (Q, 4) int
    scalp : artcg.geometry.scalp.Scalp
    report : LoopReport, optional
        Filled with counts of what was found and skipped.

    Returns
    -------
    list of (k_i, 3) float arrays, k_i >= 2, ordered root -> tip.
    """
    return HairFlow(vertices, quads, scalp).pivotal_strands(report)
