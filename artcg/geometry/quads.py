"""Quad recovery: pair the triangles of a triangulated quad mesh back into quads.

Hair cards are authored as strips of quads, but trimesh, glTF and most game
assets hand us triangles. Pure geometry is a poor guide here: real hair-card
quads are strongly sheared (in the MakeHuman set a tenth of the quads have
corner angles near 60/120 degrees), so "most rectangular pair first" leaves
orphans and false quads. The grid itself is the better guide: in a quad mesh
an interior vertex has four quad edges, so a vertex with ``k`` triangle edges
carries ``k - 4`` diagonals. We treat each interior edge as a variable
(diagonal or real), each triangle as "exactly one diagonal", each interior
vertex as "``k - 4`` diagonals", and solve by unit propagation. A pole
(interior valence 3 or 5) breaks its count; the contradiction it causes is
traced back along the chain of implications to the count that started it,
which is dropped, and that connected piece is solved again. What stays open
is solved as a maximum-cardinality matching weighted by shape. Last, where the
pairing still breaks vertex counts, the triangles nearby are re-paired by
best-shape matching, kept where that breaks fewer counts with better shapes.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np

UNKNOWN, DIAGONAL, REAL = 0, 1, 2


@dataclass
class QuadRecovery:
    """Result of :func:`recover_quads`.

    Attributes
    ----------
    quads : (Q, 4) int
        Recovered quads, wound like their source triangles.
    triangles : (R, 3) int
        Triangles left unpaired.
    pairs : (Q, 2) int
        Indices of the two source triangles of each quad.
    """

    quads: np.ndarray
    triangles: np.ndarray
    pairs: np.ndarray


def _candidates(vertices, triangles):
    """Every interior edge shared by exactly two triangles, as a candidate quad.

    Returns
    -------
    edges : (E, 2) int, sorted vertex pairs of all edges
    tri_edges : (T, 3) int, edge id of each triangle side
    cand_tris : (C, 2) int, the two triangles of each candidate
    cand_edge : (C,) int, edge id of each candidate
    cand_quads : (C, 4) int
    cand_score : (C,) float, geometric quality in [0, 1], 1 is best
    cand_ok : (C,) bool, geometrically acceptable (convex, not folded)
    """
    t = np.asarray(triangles, dtype=np.int64)
    n_tri = len(t)
    sides = np.stack([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]], axis=1)  # (T, 3, 2)
    flat = np.sort(sides.reshape(-1, 2), axis=1)
    edges, inverse, counts = np.unique(flat, axis=0, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    tri_edges = inverse.reshape(n_tri, 3)

    # group triangle sides by edge; keep edges with exactly two triangles
    order = np.argsort(inverse, kind="stable")
    sorted_edge = inverse[order]
    two = counts[sorted_edge] == 2
    order, sorted_edge = order[two], sorted_edge[two]
    first, second = order[0::2], order[1::2]
    cand_edge = sorted_edge[0::2]
    tri_a, side_a = first // 3, first % 3
    tri_b, side_b = second // 3, second % 3
    cand_tris = np.stack([tri_a, tri_b], axis=1)

    # quad (a, d, b, c): a->b is tri_a's shared side, c its third vertex,
    # d the third vertex of tri_b
    a = t[tri_a, side_a]
    b = t[tri_a, (side_a + 1) % 3]
    c = t[tri_a, (side_a + 2) % 3]
    d = t[tri_b, (side_b + 2) % 3]
    cand_quads = np.stack([a, d, b, c], axis=1)
    cand_score, cand_ok = _shapes(vertices, cand_quads)
    return edges, tri_edges, cand_tris, cand_edge, cand_quads, cand_score, cand_ok


def _shapes(vertices, cand_quads):
    """(C,) float shape score in [0, 1] (1 is best) and (C,) bool acceptable (not degenerate) of the
    candidate quads (C, 4) (a, d, b, c): tri_a (a, b, c) and tri_b (a, d, b)."""
    p = np.asarray(vertices, dtype=np.float64)[cand_quads]  # (C, 4, 3)
    side = np.roll(p, -1, axis=1) - p  # side i: corner i -> corner i+1
    length = np.linalg.norm(side, axis=2)
    unit = side / np.maximum(length, 1e-300)[..., None]
    # parallelism of opposite sides (sheared but regular grids stay near
    # parallelograms or trapezoids)
    par = 0.5 * (np.abs(np.einsum("ij,ij->i", unit[:, 0], unit[:, 2]))
                 + np.abs(np.einsum("ij,ij->i", unit[:, 1], unit[:, 3])))
    # convexity and folding: the two triangle normals must agree, and the
    # other diagonal c-d must cross the shared edge a-b
    n1 = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 0])  # tri_a (a, b, c)
    n2 = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # tri_b (a, d, b)
    n1n = np.linalg.norm(n1, axis=1)
    n2n = np.linalg.norm(n2, axis=1)
    fold = np.einsum("ij,ij->i", n1, n2) / np.maximum(n1n * n2n, 1e-300)
    nq = n1 + n2
    # each corner must turn the same way as the quad normal (convex)
    prev = np.roll(side, 1, axis=1)
    turn = np.einsum("ijk,ik->ij", np.cross(prev, side), nq)
    convex = (turn > 0).all(axis=1)
    nondegenerate = (n1n > 1e-12 * length.max(axis=1) ** 2) & (n2n > 1e-12 * length.max(axis=1) ** 2)
    # artist quads are sometimes concave or folded, so shape only ranks
    # candidates; only degenerate pairs are out (a concave quad split along its outer
    # diagonal even gives two opposite-facing triangles)
    cand_ok = nondegenerate
    corner_cos = np.abs(np.einsum("ijk,ijk->ij", unit, -np.roll(unit, 1, axis=1)))
    rect = 1.0 - corner_cos.mean(axis=1)
    cand_score = (rect * par) * np.clip(fold, 0.0, 1.0) * np.where(convex, 1.0, 0.5)
    return cand_score, cand_ok


class _Solver:
    """Unit propagation over diagonal/real edge states.

    Every forced assignment remembers the vertex count that forced it and the
    assignment that set that rule off, so a contradiction can be traced back
    to the counts that led to it.
    """

    def __init__(self, edges, tri_edges, cand_tris, edge_cand, state, need):
        self.edges = edges.tolist()
        self.tri_edges = tri_edges.tolist()
        self.cand_tris = cand_tris.tolist()
        self.edge_cand = edge_cand.tolist()
        self.state = state.tolist()
        self.need = need.tolist()
        n_vert = len(self.need)
        self.vert_edges = [[] for _ in range(n_vert)]
        for e, (u, v) in enumerate(self.edges):
            self.vert_edges[u].append(e)
            self.vert_edges[v].append(e)
        self.match = [-1] * len(self.tri_edges)
        self.chosen = [0] * n_vert
        self.cause = [-1] * len(self.edges)  # vertex whose count forced the edge
        self.parent = [-1] * len(self.edges)  # assignment that set that rule off
        self.conflicts = 0
        self.suspects = []  # vertex counts on the paths to contradictions

    def open_edges(self, tri):
        st = self.state
        return [e for e in self.tri_edges[tri] if st[e] == UNKNOWN]

    def _assign(self, e, value, cause, parent, tris, verts):
        self.state[e] = value
        self.cause[e] = cause
        self.parent[e] = parent
        for tri in self.cand_tris[self.edge_cand[e]]:
            tris.append((tri, e))
        for v in self.edges[e]:
            verts.append((v, e))

    def set_real(self, e, cause, parent, tris, verts):
        if self.state[e] == UNKNOWN:
            self._assign(e, REAL, cause, parent, tris, verts)

    def choose(self, e, cause, parent, tris, verts):
        """Make edge e a diagonal: merge its two triangles into a quad."""
        c = self.edge_cand[e]
        ta, tb = self.cand_tris[c]
        self._assign(e, DIAGONAL, cause, parent, tris, verts)
        self.match[ta] = c
        self.match[tb] = c
        for v in self.edges[e]:
            self.chosen[v] = self.chosen[v] + 1
        for tri in (ta, tb):  # their other sides are real quad edges now
            for f in self.tri_edges[tri]:
                if f != e:
                    self.set_real(f, -1, e, tris, verts)

    def _blame(self, e, v=-1):
        """Blame the count that started the chain of assignments ending at e.

        A pole's wrong count forces a run of assignments that stays consistent
        until it meets the grid somewhere else; the contradiction shows where
        the run ends, the start of the chain where it came from.
        """
        origin = v
        while e >= 0:
            if self.cause[e] >= 0:
                origin = self.cause[e]
            e = self.parent[e]
        if origin >= 0:
            self.suspects.append(origin)

    def propagate(self, tris, verts):
        """Apply forced moves until none is left; count contradictions met.

        tris, verts: work lists of (triangle or vertex, triggering edge).
        """
        st, need, chosen, match = self.state, self.need, self.chosen, self.match
        while tris or verts:
            while verts:
                v, trigger = verts.pop()
                if need[v] < 0:
                    continue
                unknown = [e for e in self.vert_edges[v] if st[e] == UNKNOWN]
                left = need[v] - chosen[v]
                if left < 0 or left > len(unknown):
                    self.conflicts += 1
                    self._blame(trigger, v)
                    need[v] = -1  # stop counting here
                    continue
                if not unknown:
                    continue
                if left == 0:
                    for e in unknown:
                        self.set_real(e, v, trigger, tris, verts)
                elif left == len(unknown):
                    for e in unknown:
                        if st[e] == UNKNOWN:
                            self.choose(e, v, trigger, tris, verts)
            while tris:
                tri, trigger = tris.pop()
                if match[tri] >= 0:
                    continue
                opts = self.open_edges(tri)
                if len(opts) == 1:
                    self.choose(opts[0], -1, trigger, tris, verts)
                elif not opts:
                    self.conflicts += 1
                    self._blame(trigger)

_POLE_PASSES = 32
_REMATCH_RINGS = 2  # rings of triangles around a broken count that a local re-matching may re-pair


def _pieces(cand_tris, cand_ok, n_tri):
    """(T,) connected piece of each triangle, joined across candidate (pairable) edges."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    ab = cand_tris[cand_ok]
    graph = coo_matrix((np.ones(len(ab)), (ab[:, 0], ab[:, 1])), shape=(n_tri, n_tri))
    return connected_components(graph, directed=False)[1]


def recover_quads(vertices, triangles) -> QuadRecovery:
    """Pair triangles into quads using the grid regularity of hair strips.

    Parameters
    ----------
    vertices : (V, 3) float
        Vertex positions (any units).
    triangles : (T, 3) int
        Triangle vertex indices, consistently wound where possible.

    Returns
    -------
    QuadRecovery
        Quads, leftover triangles and the source pair of each quad.
    """
    t = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    n_tri = len(t)
    if n_tri == 0:
        return QuadRecovery(np.zeros((0, 4), np.int64), t, np.zeros((0, 2), np.int64))
    edges, tri_edges, cand_tris, cand_edge, cand_quads, cand_score, cand_ok = _candidates(vertices, t)
    n_vert = int(max(t.max() + 1, len(vertices)))
    edge_cand, state = _edge_states(len(edges), cand_edge, cand_ok)
    need = _needed_diagonals(edges, tri_edges, n_vert)
    state, match = _propagate(t, edges, tri_edges, cand_tris, cand_ok, edge_cand, state, need)
    _match_open(match, state, edge_cand, cand_tris, cand_score)
    _pair_leftovers(match, cand_tris, cand_score, cand_ok)
    match = _rematch_broken_counts(t, edges, cand_tris, cand_edge, cand_score, cand_ok, need, match)
    used = np.unique(match[match >= 0])
    return QuadRecovery(cand_quads[used], t[match < 0], cand_tris[used])


def _edge_states(n_edge, cand_edge, cand_ok):
    """(E,) candidate of each edge or -1, and (E,) int8 state: UNKNOWN for an acceptable candidate's
    shared edge, REAL for every other edge."""
    # at most one candidate per edge by construction
    edge_cand = np.full(n_edge, -1, np.int64)
    edge_cand[cand_edge[cand_ok]] = np.flatnonzero(cand_ok)
    state = np.full(n_edge, REAL, np.int8)
    state[cand_edge[cand_ok]] = UNKNOWN
    return edge_cand, state


def _propagate(t, edges, tri_edges, cand_tris, cand_ok, edge_cand, state, need):
    """Unit propagation of the vertex counts ``need`` (V,) from the edge states ``state`` (E,): the edge
    states (E,) and the candidate matched to each triangle (T,) (-1: none yet) it arrives at.

    Poles (valence 3 or 5) make their vertex's count wrong and the error runs along the row until it
    meets the grid elsewhere, so where propagation meets a contradiction, the count that started the
    chain of implications is dropped and that piece of the mesh is solved again.
    """
    n_tri, n_vert = len(t), len(need)
    # one pass over the whole mesh; then only the connected pieces that met a
    # contradiction are solved again, each with its blamed counts dropped
    solver = _Solver(edges, tri_edges, cand_tris, edge_cand, state, need)
    solver.propagate([(tri, -1) for tri in range(n_tri)], [(v, -1) for v in np.flatnonzero(need >= 0).tolist()])
    final_state = np.asarray(solver.state, np.int8)
    final_match = np.asarray(solver.match, np.int64)
    if solver.suspects:
        piece = _pieces(cand_tris, cand_ok, n_tri)
        vert_piece = np.full(n_vert, -1, np.int64)
        vert_piece[t.ravel()] = np.repeat(piece, 3)
        for p in np.unique(vert_piece[solver.suspects]).tolist():
            tris_p = np.flatnonzero(piece == p)
            edges_p = np.unique(tri_edges[tris_p])
            sub = _solve_piece(t, edges, tri_edges, cand_tris, edge_cand, state, need, solver.suspects, tris_p)
            final_state[edges_p] = np.asarray(sub.state, np.int8)[edges_p]
            final_match[tris_p] = np.asarray(sub.match, np.int64)[tris_p]
    return final_state, final_match


def _solve_piece(t, edges, tri_edges, cand_tris, edge_cand, state, need, suspects, tris_p):
    """The :class:`_Solver` of one connected piece (its triangles ``tris_p``) solved again without the
    counts of ``suspects`` and of the vertices its own contradictions blame, up to ``_POLE_PASSES``
    times."""
    verts_p = np.unique(t[tris_p])
    need_p = need.copy()
    need_p[suspects] = -1
    for _ in range(_POLE_PASSES):
        sub = _Solver(edges, tri_edges, cand_tris, edge_cand, state, need_p)
        sub.propagate([(tri, -1) for tri in tris_p.tolist()],
                      [(v, -1) for v in verts_p[need_p[verts_p] >= 0].tolist()])
        fresh = [v for v in sub.suspects if need_p[v] >= 0]
        if not fresh:  # (solving again with the same counts would give the same result)
            break
        need_p[fresh] = -1
    return sub


def _match_open(match, state, edge_cand, cand_tris, cand_score):
    """Pair, in ``match`` (T,), the triangles of the candidates propagation left open (around poles) by a
    maximum-cardinality, best-shape matching."""
    open_c = edge_cand[state == UNKNOWN].tolist()
    graph = nx.Graph()
    for c in open_c:
        ta, tb = cand_tris[c]
        if match[ta] < 0 and match[tb] < 0:
            graph.add_edge(int(ta), int(tb), weight=float(cand_score[c]), cand=c)
    for ta, tb in nx.max_weight_matching(graph, maxcardinality=True):
        c = graph.edges[ta, tb]["cand"]
        match[ta], match[tb] = c, c


def _pair_leftovers(match, cand_tris, cand_score, cand_ok):
    """Pair, in ``match`` (T,), whatever is left with any free neighbour, best shape first."""
    free = np.flatnonzero(cand_ok)
    for c in free[np.argsort(-cand_score[free])].tolist():
        ta, tb = cand_tris[c]
        if match[ta] < 0 and match[tb] < 0:
            match[ta], match[tb] = c, c


def _needed_diagonals(edges, tri_edges, n_vert):
    """(V,) diagonals each vertex carries if its quad valence is 4: its triangle edges - 4 (-1 on the
    boundary, where no count holds)."""
    edge_tris = np.bincount(tri_edges.ravel(), minlength=len(edges))
    boundary = np.zeros(n_vert, bool)
    boundary[edges[edge_tris != 2].ravel()] = True
    return np.where(boundary, -1, np.bincount(edges.ravel(), minlength=n_vert) - 4)


def _diagonal_counts(edges, cand_edge, match, n_vert):
    """(V,) how many diagonals (paired candidates' shared edges) meet at each vertex."""
    used = np.unique(match[match >= 0])
    return np.bincount(edges[cand_edge[used]].ravel(), minlength=n_vert)


def _rematch_broken_counts(t, edges, cand_tris, cand_edge, cand_score, cand_ok, need, match):
    """Re-pair the triangles around vertices whose diagonal count the pairing breaks, where that helps.

    Poles break their counts in the true quads too, but a count dropped for a
    pole can let propagation settle a consistent, wrong run of pairings beside
    it (skinny "quads" across real grid edges). Around every broken count,
    ``_REMATCH_RINGS`` rings of triangles (with their partners) are re-paired
    by a maximum-cardinality, best-shape matching, one connected region at a
    time. A region keeps its new pairs only when it pairs as many triangles,
    breaks no more counts, fits no worse shapes, and is better in one of the
    two (the true quads satisfy every count but the poles' and are the better
    shaped): otherwise nothing changes.

    ``match`` (T,): candidate index of each triangle's pair, or -1. Returns the new one.
    """
    n_tri, n_vert = len(t), len(need)
    counts = _diagonal_counts(edges, cand_edge, match, n_vert)
    broken = (need >= 0) & (counts != need)
    if not broken.any():
        return match
    from scipy.sparse import csr_matrix

    incidence = csr_matrix((np.ones(3 * n_tri), (t.ravel(), np.repeat(np.arange(n_tri), 3))), shape=(n_vert, n_tri))
    verts, tris = broken.astype(np.float64), np.zeros(n_tri)
    for _ in range(_REMATCH_RINGS):  # triangles touching the region's vertices, then their vertices
        tris = incidence.T @ verts
        verts = incidence @ (tris > 0).astype(np.float64)
    region = tris > 0
    paired = region & (match >= 0)
    partner = cand_tris[match[paired]]
    region[partner.ravel()] = True  # a triangle is re-paired with its partner
    inside = cand_ok & region[cand_tris[:, 0]] & region[cand_tris[:, 1]]
    label = _pieces(cand_tris, inside, n_tri)
    label[~region] = -1
    inside = np.flatnonzero(inside)
    for piece in np.unique(label[region]).tolist():
        tris_p = np.flatnonzero(label == piece)
        cands = inside[label[cand_tris[inside, 0]] == piece]
        if len(tris_p) < 4 or not len(cands):
            continue
        g = nx.Graph()
        for c in cands.tolist():
            g.add_edge(int(cand_tris[c, 0]), int(cand_tris[c, 1]), weight=float(cand_score[c]), cand=c)
        new = match.copy()
        new[tris_p] = -1
        for a, b in nx.max_weight_matching(g, maxcardinality=True):
            new[a] = new[b] = g.edges[a, b]["cand"]
        old_pairs, new_pairs = np.unique(match[tris_p][match[tris_p] >= 0]), np.unique(new[tris_p][new[tris_p] >= 0])
        if len(new_pairs) < len(old_pairs) or np.array_equal(old_pairs, new_pairs):
            continue
        new_counts = _diagonal_counts(edges, cand_edge, new, n_vert)
        v = np.unique(t[tris_p])
        v = v[need[v] >= 0]
        before, after = int((counts[v] != need[v]).sum()), int((new_counts[v] != need[v]).sum())
        old_shape, new_shape = cand_score[old_pairs].sum(), cand_score[new_pairs].sum()
        if after <= before and new_shape >= old_shape - 1e-9 and (after < before or new_shape > old_shape + 1e-9):
            match, counts = new, new_counts
    return match
