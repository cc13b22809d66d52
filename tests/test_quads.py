import numpy as np
import pytest

from artcg.geometry.mesh import load_mesh
from artcg.geometry.quads import recover_quads
from artcg.extraction.synth import random_diagonals as retriangulate
from conftest import grid_quads, strip_vertices


def rates(quads, recovered):
    orig = {frozenset(q) for q in np.asarray(quads).tolist()}
    rec = [frozenset(q) for q in np.asarray(recovered).tolist()]
    good = sum(r in orig for r in rec)
    return good / len(orig), (len(rec) - good) / len(orig)


def sheared_grid(rows, cols, shear=0.8, seed=0):
    v = strip_vertices(rows, cols, width=0.1, length=0.1)
    v[:, 0] += shear * (1.0 - v[:, 1])  # strongly sheared, like real cards
    v += np.random.default_rng(seed).normal(scale=0.005, size=v.shape)
    return v


@pytest.mark.parametrize("seed", range(5))
def test_sheared_grid_recovered_exactly(seed):
    rng = np.random.default_rng(seed)
    q = grid_quads(12, 6)
    v = sheared_grid(12, 6, seed=seed)
    res = recover_quads(v, retriangulate(q, rng))
    recall, false = rates(q, res.quads)
    assert recall == 1.0 and false == 0.0
    assert len(res.triangles) == 0


def test_recovered_quads_keep_winding():
    q = grid_quads(3, 3)
    v = strip_vertices(3, 3)
    res = recover_quads(v, retriangulate(q, np.random.default_rng(1)))
    p = v[res.quads]
    normal = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    ref = np.cross(v[q[0, 1]] - v[q[0, 0]], v[q[0, 2]] - v[q[0, 0]])
    assert (normal @ ref > 0).all()


def test_real_triangles_stay_triangles():
    # a single triangle next to nothing cannot become a quad
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    res = recover_quads(v, [[0, 1, 2]])
    assert len(res.quads) == 0 and len(res.triangles) == 1


def test_pole_grid():
    # a fan of three quads around a valence-3 interior vertex, plus a ring
    c = np.array([0.0, 0.0, 0.0])
    ang = np.radians([90, 210, 330])
    mid = np.radians([150, 270, 30])
    ring = [c]
    for a, m in zip(ang, mid):
        ring.append([np.cos(a), np.sin(a), 0.0])
        ring.append([1.2 * np.cos(m), 1.2 * np.sin(m), 0.0])
    v = np.array(ring, float)
    q = np.array([[0, 1, 2, 3], [0, 3, 4, 5], [0, 5, 6, 1]])
    for seed in range(4):
        res = recover_quads(v, retriangulate(q, np.random.default_rng(seed)))
        assert rates(q, res.quads) == (1.0, 0.0)


def test_a_run_of_wrong_pairs_beside_poles_is_re_paired():
    """A helmet shell whose crown poles let propagation settle a consistent run of 16 wrong pairs
    (found by searching seeds): the re-matching around broken counts recovers every quad."""
    from artcg.extraction.synth import generate

    shell = generate(1, seed=6, kinds=("shell",))[0]
    res = recover_quads(shell.vertices, retriangulate(shell.faces, np.random.default_rng([6, 1, 7])))
    assert rates(shell.faces, res.quads) == (1.0, 0.0) and len(res.triangles) == 0


def test_rematch_repairs_broken_counts_and_keeps_a_right_pairing():
    from artcg.geometry import quads

    v = sheared_grid(6, 6)
    q = grid_quads(6, 6)
    t = retriangulate(q, np.random.default_rng(3))
    edges, tri_edges, cand_tris, cand_edge, _, cand_score, cand_ok = quads._candidates(v, t)
    need = quads._needed_diagonals(edges, tri_edges, len(v))
    truth = recover_quads(v, t)
    assert rates(q, truth.quads) == (1.0, 0.0)
    index = {frozenset(p): c for c, p in enumerate(cand_tris.tolist())}
    right = np.full(len(t), -1)
    for a, b in truth.pairs.tolist():
        right[a] = right[b] = index[frozenset((a, b))]
    args = (t, edges, cand_tris, cand_edge, cand_score, cand_ok, need)
    assert np.array_equal(quads._rematch_broken_counts(*args, right), right)  # nothing broken: unchanged
    # break two quads in the middle: one triangle of each paired across the real edge between them,
    # their partners left alone
    a0, b0 = truth.pairs[14]
    c = next(c for c in np.flatnonzero((cand_tris == b0).any(1)) if c != right[b0] and cand_ok[c])
    x = int(cand_tris[c][cand_tris[c] != b0][0])
    y = int(cand_tris[right[x]][cand_tris[right[x]] != x][0])
    wrong = right.copy()
    wrong[[a0, y]] = -1
    wrong[[b0, x]] = c
    assert quads._diagonal_counts(edges, cand_edge, wrong, len(v)).tolist() != \
        quads._diagonal_counts(edges, cand_edge, right, len(v)).tolist()
    assert np.array_equal(quads._rematch_broken_counts(*args, wrong), right)


def test_makehuman_retriangulated(makehuman):
    files, _ = makehuman
    for path in files:
        mesh = load_mesh(path)
        tris = retriangulate(mesh.quads, np.random.default_rng(0))
        res = recover_quads(mesh.vertices, tris)
        assert rates(mesh.quads, res.quads) == (1.0, 0.0), path
