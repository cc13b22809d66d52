"""Loops stage: sub-meshes, boundary edge loops, root loops and pivotal strands.

Dissertation sections 3.3.1-3.3.3 (algorithms 3.2 and 3.3), on a quad mesh:

* sub-meshes are the connected components of the quads;
* the boundary of each is cut into *boundary edge loops* at its corner
  vertices (valence 2; a boundary vertex of valence 3 is a border vertex, any
  other valence is treated like a corner, since the grid breaks there);
* the *root loop* is the boundary loop nearest the scalp (mean distance);
* from every root-loop vertex a *pivotal strand* grows along an edge loop:
  through a valence-4 interior vertex it leaves by the edge sharing no face
  with the edge it came in by, along the boundary it follows the boundary,
  and it stops at a pole, a corner, or where it meets the boundary.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


@dataclass
class LoopReport:
    """What strand extraction found and skipped in one mesh."""

    submeshes: int = 0
    strands: int = 0
    no_boundary: int = 0  # closed sub-meshes: no boundary, so no root loop
    poles_hit: int = 0  # strands stopped early at an interior pole


def quad_edges(quads):
    """Unique edges of (Q, 4) quads and the number of quads on each.

    Returns
    -------
    edges : (E, 2) int, sorted vertex pairs
    counts : (E,) int
    """
    q = np.asarray(quads, np.int64)
    e = np.sort(np.concatenate([q[:, [0, 1]], q[:, [1, 2]], q[:, [2, 3]], q[:, [3, 0]]]), axis=1)
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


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


class _Topology:
    """Adjacency of one quad sub-mesh, for walking edge loops."""

    def __init__(self, quads):
        self.neighbours = defaultdict(set)
        self.edge_quads = defaultdict(list)
        for qi, quad in enumerate(quads.tolist()):
            for k in range(4):
                a, b = quad[k], quad[(k + 1) % 4]
                self.neighbours[a].add(b)
                self.neighbours[b].add(a)
                self.edge_quads[(min(a, b), max(a, b))].append(qi)
        self.quads = quads.tolist()
        self.boundary_edges = {e for e, qs in self.edge_quads.items() if len(qs) == 1}
        self.boundary_nbrs = defaultdict(list)
        for a, b in self.boundary_edges:
            self.boundary_nbrs[a].append(b)
            self.boundary_nbrs[b].append(a)

    def valence(self, v):
        return len(self.neighbours[v])

    def is_boundary(self, v):
        return v in self.boundary_nbrs

    def is_boundary_edge(self, a, b):
        return (min(a, b), max(a, b)) in self.boundary_edges

    def next_along_loop(self, u, v):
        """The vertex after v on the edge loop through u -> v, or None at a stop."""
        if not self.is_boundary(v):
            if self.valence(v) != 4:
                return None  # a pole ends the edge loop
            beside = set()
            for qi in self.edge_quads[(min(u, v), max(u, v))]:
                beside.update(self.quads[qi])
            ahead = self.neighbours[v] - beside
            return ahead.pop() if len(ahead) == 1 else None
        if self.valence(v) == 3 and self.is_boundary_edge(u, v):
            ahead = [w for w in self.boundary_nbrs[v] if w != u]
            return ahead[0] if len(ahead) == 1 else None
        return None  # reached the boundary, a corner, or a broken boundary

    def boundary_loops(self):
        """Boundary edge loops: boundary cycles cut at every non-border vertex.

        Returns a list of vertex-index lists (a closed cycle with no cut comes
        back as one loop, its first vertex not repeated).
        """
        loops = []
        seen = set()
        cuts = {v for v in self.boundary_nbrs if self.valence(v) != 3 or len(self.boundary_nbrs[v]) != 2}
        # start at cut vertices first, so each loop runs corner to corner
        starts = sorted(cuts) + sorted(set(self.boundary_nbrs) - cuts)
        for s in starts:
            for first in sorted(self.boundary_nbrs[s]):
                edge = (min(s, first), max(s, first))
                if edge in seen:
                    continue
                loop, prev, cur = [s], s, first
                seen.add(edge)
                while True:
                    loop.append(cur)
                    if cur in cuts or cur == s:
                        break
                    nxt = [w for w in self.boundary_nbrs[cur] if w != prev]
                    if len(nxt) != 1:
                        break
                    edge = (min(cur, nxt[0]), max(cur, nxt[0]))
                    if edge in seen:
                        break
                    seen.add(edge)
                    prev, cur = cur, nxt[0]
                if loop[-1] == loop[0] and len(loop) > 2:
                    loop.pop()  # closed cycle without corners
                loops.append(loop)
        return loops


def _length(polyline):
    return float(np.linalg.norm(np.diff(polyline, axis=0), axis=1).sum())


def _grow(topo, vertices, root_loop):
    """Pivotal strands grown from every vertex of a root loop, and how many
    of them stopped at an interior pole."""
    in_root = set(root_loop)
    strands, poles = [], 0
    for r in root_loop:
        for first in sorted(topo.neighbours[r] - in_root):
            path, prev, cur = [r], r, first
            visited = {r}
            while cur is not None and cur not in visited:
                path.append(cur)
                visited.add(cur)
                prev, cur = cur, topo.next_along_loop(prev, cur)
            last = path[-1]
            if not topo.is_boundary(last) and topo.valence(last) != 4:
                poles += 1
            strands.append(vertices[path])
    return strands, poles


def _cut_at_scalp(strands, scalp_distance, root_vicinity):
    """Split each strand at its point nearest the scalp into two rooted strands;
    strands that never come within root_vicinity are dropped."""
    out = []
    for s in strands:
        d = scalp_distance(s)
        k = int(np.argmin(d))
        if d[k] > root_vicinity:
            continue
        for part in (s[k::-1], s[k:]):
            if len(part) >= 2:
                out.append(part)
    return out


def pivotal_strands(vertices, quads, scalp_distance, report=None, root_vicinity=None):
    """Pivotal strand polylines of a quad mesh, root first (algorithm 3.3).

    Parameters
    ----------
    vertices : (V, 3) float
    quads : (Q, 4) int
    scalp_distance : callable
        (N, 3) points -> (N,) distance to the scalp (or head) surface; picks
        each sub-mesh's root loop.
    report : LoopReport, optional
        Filled with counts of what was found and skipped.
    root_vicinity : float, optional
        Mesh units. When no boundary loop of a sub-mesh lies this close to the
        scalp on average, its strands are rooted where they cross the scalp
        instead (cards draped over the head, as in MakeHuman's long01).

    Returns
    -------
    list of (k_i, 3) float arrays, k_i >= 2, ordered root -> tip.
    """
    vertices = np.asarray(vertices, np.float64)
    quads = np.asarray(quads, np.int64).reshape(-1, 4)
    report = report if report is not None else LoopReport()
    labels, count = submeshes(quads, len(vertices))
    report.submeshes += count
    order = np.argsort(labels, kind="stable")
    bounds = np.searchsorted(labels[order], np.arange(count + 1))
    strands = []
    for c in range(count):
        topo = _Topology(quads[order[bounds[c]:bounds[c + 1]]])
        loops = topo.boundary_loops()
        if not loops:
            report.no_boundary += 1
            continue
        mean_dist = np.array([float(scalp_distance(vertices[loop]).mean()) for loop in loops])
        best = int(np.argmin(mean_dist))
        grown = {}
        if root_vicinity is not None:
            # cards hanging close to the head put a long side about as near
            # the scalp as the true root end: among the loops nearly as near
            # as the nearest, take the nearest whose strands run the long way
            near = np.flatnonzero(mean_dist <= mean_dist[best] + 0.5 * root_vicinity)
            if len(near) > 1:
                grown = {i: _grow(topo, vertices, loops[i]) for i in near}
                reach = {i: np.mean([_length(s) for s in ss]) if ss else 0.0 for i, (ss, _) in grown.items()}
                longest = max(reach.values())
                best = min((i for i in near if reach[i] >= 0.8 * longest), key=lambda i: mean_dist[i])
        found, poles = grown[best] if best in grown else _grow(topo, vertices, loops[best])
        report.poles_hit += poles
        if root_vicinity is not None and mean_dist[best] > root_vicinity:
            # no boundary loop lies on the scalp: a card draped over the head
            # (both ends hanging) is rooted where it crosses the scalp, so
            # try every loop, cut its strands there, keep the best rooted
            found = max((_cut_at_scalp(_grow(topo, vertices, loop)[0], scalp_distance, root_vicinity)
                         for loop in loops), key=lambda ss: sum(_length(s) for s in ss))
        strands.extend(found)
    report.strands += len(strands)
    return strands
