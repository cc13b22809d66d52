"""Child strands between guide strands (artcg/geometry/children.py): counts, determinism, blends of their
guides, clump, bald roots."""

import numpy as np
import pytest

from artcg.geometry.children import PARTING, arc_parameter, child_strands, has_hair, scalp_triangles
from artcg.geometry.scalp import root_directions

C, R = np.array([0.0, 1.6, 0.1]), 0.1


def grid_guides(polar=8, azimuth=12, P=10, length=1.5, seed=0):
    """Guides on a polar x azimuth root grid: each hangs outward and down with its own wave, mesh units."""
    d = root_directions((10.0, 110.0), polar, (-180.0, 180.0), azimuth)
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, P)[None, :, None]
    wave = 0.1 * s * np.sin(6 * s + rng.uniform(0, 6, (len(d), 1, 1))) * np.cross(d, [0, 1.0, 0])[:, None]
    return C + R * (d[:, None] * (1 + length * s) + np.array([0, -0.5, 0]) * length * s + wave)


def test_counts_and_shapes():
    g = grid_guides()
    ch = child_strands(g, C, R, 500, seed=3)
    assert ch.strands.shape == (500, g.shape[1], 3) and len(ch) == 500
    assert ch.guide.shape == (500,) and ch.neighbours.shape == (500, 3) and ch.weights.shape == (500, 3)
    assert ch.t.shape == (500, g.shape[1])
    assert np.isfinite(ch.strands).all()
    assert np.allclose(ch.t[:, 0], 0) and np.allclose(ch.t[:, -1], 1) and (np.diff(ch.t, axis=1) >= 0).all()
    assert len(child_strands(g, C, R, 0)) == 0


def test_seeded_and_deterministic():
    g = grid_guides()
    a, b = child_strands(g, C, R, 300, seed=1), child_strands(g, C, R, 300, seed=1)
    assert np.array_equal(a.strands, b.strands) and np.array_equal(a.guide, b.guide)
    assert not np.allclose(a.strands, child_strands(g, C, R, 300, seed=2).strands)


def test_children_are_blends_of_their_neighbouring_guides():
    g = grid_guides()
    ch = child_strands(g, C, R, 400, seed=0)
    w = ch.weights
    assert (w >= 0).all() and np.allclose(w.sum(1), 1)
    # shape relative to the root = the weighted guides' shapes relative to theirs, where the three guides'
    # shapes agree (closer than PARTING[0] scalp radii: no parting between them)
    shape = g - g[:, :1]
    own = shape[ch.guide]
    apart = np.linalg.norm(shape[ch.neighbours] - own[:, None], axis=-1).max(-1).max(-1)
    agree = apart <= PARTING[0] * R
    assert agree.sum() >= 20 and not agree.all()  # (and some have a parting between their guides)
    blend = np.einsum("nk,nkpc->npc", w, shape[ch.neighbours])
    assert np.allclose((ch.strands - ch.strands[:, :1])[agree], blend[agree])
    # the root lies inside its triangle's cone from the centre: barycentric in the triangle of unit directions
    rel = g[ch.neighbours, 0] - C
    x = np.linalg.solve(np.transpose(rel, (0, 2, 1)), (ch.strands[:, 0] - C)[..., None])[..., 0]
    assert (x > -1e-9).all()
    # ... on the sphere through its guides' roots, and near them: within the longest edge of its triangle
    assert np.allclose(np.linalg.norm(ch.strands[:, 0] - C, axis=1), R)
    edge = np.linalg.norm(rel - np.roll(rel, 1, axis=1), axis=2).max(1)
    assert (np.linalg.norm(ch.strands[:, 0] - g[ch.guide, 0], axis=1) <= edge).all()
    # the guide is the neighbour of largest weight
    assert np.array_equal(ch.guide, ch.neighbours[np.arange(len(ch)), w.argmax(1)])


def test_triangles_join_neighbouring_roots_only():
    g = grid_guides(polar=10, azimuth=16)
    tri = scalp_triangles(g[:, 0], C)
    r = g[:, 0]
    # every edge joins roots at most one row and one column apart on the grid (columns wrap around)
    a, b = tri, np.roll(tri, 1, axis=1)
    dcol = np.abs(a % 16 - b % 16)
    assert len(tri) > len(r) and (np.abs(a // 16 - b // 16) <= 1).all() and (np.minimum(dcol, 16 - dcol) <= 1).all()
    # Delaunay: no root beyond a triangle's plane (inside its circumcircle on the sphere)
    d = (r - C) / R
    n = np.cross(d[tri[:, 1]] - d[tri[:, 0]], d[tri[:, 2]] - d[tri[:, 0]])
    n *= np.sign(np.einsum("tc,tc->t", n, d[tri[:, 0]]))[:, None] / np.linalg.norm(n, axis=1, keepdims=True)
    assert (np.einsum("tc,sc->ts", n, d) - np.einsum("tc,tc->t", n, d[tri[:, 0]])[:, None] < 1e-9).all()
    # every grid cell is covered: each root but the last row's and column's shares a triangle with the roots
    # right of it and below it
    pairs = {(a, b) for t in tri for a in t for b in t}
    for row in range(9):
        for col in range(16):
            k = row * 16 + col
            assert (k, k + 16) in pairs and (k, row * 16 + (col + 1) % 16) in pairs, (row, col)
    assert (tri[:, 0] < tri[:, 1]).all() and (tri[:, 1] < tri[:, 2]).all()


@pytest.mark.parametrize("clump", [0.0, 0.5, 1.0])
def test_clump_gathers_tips_toward_the_guide_tip(clump):
    g = grid_guides()
    loose = child_strands(g, C, R, 300, seed=4)
    ch = child_strands(g, C, R, 300, seed=4, clump=clump)
    tip_gap = np.linalg.norm(ch.strands[:, -1] - g[ch.guide, -1], axis=1)
    loose_gap = np.linalg.norm(loose.strands[:, -1] - g[loose.guide, -1], axis=1)
    assert np.allclose(ch.strands[:, 0], loose.strands[:, 0])  # roots stay
    assert np.allclose(tip_gap, (1 - clump) * loose_gap)
    if clump == 1.0:
        assert tip_gap.max() < 1e-12
    with pytest.raises(ValueError, match="clump"):
        child_strands(g, C, R, 3, clump=1.5)


def test_bald_roots_get_no_children():
    g = grid_guides()
    bald = np.zeros(len(g), bool)
    bald[: len(g) // 2] = True                      # the upper rows: no hair
    g[bald] = g[bald, :1]                           # collapsed at the root
    assert not has_hair(g, R)[bald].any() and has_hair(g, R)[~bald].all()
    ch = child_strands(g, C, R, 1000, seed=0)
    assert len(ch) == 1000
    assert not bald[ch.neighbours].any()
    # every child root is outside the bald cap: below the lowest bald root's height... or at it
    assert ch.strands[:, 0, 1].max() <= g[bald, 0, 1].min() + 1e-9
    everything_bald = g[:, :1].repeat(g.shape[1], axis=1)
    assert len(child_strands(everything_bald, C, R, 50)) == 0


def test_bad_guides_are_refused():
    g = grid_guides()
    g[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        child_strands(g, C, R, 10)
    with pytest.raises(ValueError, match="P >= 2"):
        child_strands(g[:, :1], C, R, 10)


def test_arc_parameter():
    s = np.array([[[0, 0, 0], [1, 0, 0], [3, 0, 0]], [[1, 1, 1]] * 3], float)
    assert np.allclose(arc_parameter(s), [[0, 1 / 3, 1], [0, 0.5, 1]])


def test_children_do_not_blend_across_a_parting():
    """Guides combed to +x on one side of the head and to -x on the other: a child between the two sides
    follows its own guide's side (a plain blend hangs straight down the middle, off every guide), and the
    shapes change smoothly as the two sides turn apart."""
    d = root_directions((10.0, 100.0), 10, (-180.0, 180.0), 24)
    s = np.linspace(0.0, 1.0, 10)[None, :, None]

    def combed(spread):
        side = np.where(d[:, :1] >= 0, 1.0, -1.0)                      # the parting: the plane x = 0
        way = np.concatenate([side * np.sin(spread), -np.cos(spread) * np.ones_like(side), 0 * side], 1)
        return C + R * (d[:, None] * (1 + 0.05 * s) + 1.5 * s * way[:, None])

    g = combed(1.2)                                                    # the sides 137 degrees apart
    ch = child_strands(g, C, R, 2000, seed=4)
    sides = np.where(d[ch.neighbours, 0] >= 0, 1.0, -1.0)              # (N, 3) the side of each guide
    across = (sides != sides[:, :1]).any(1)
    assert across.sum() > 50
    own = np.where(d[ch.guide, 0] >= 0, 1.0, -1.0)
    tip = (ch.strands[:, -1] - ch.strands[:, 0]) / R
    # on the parting, each child's tip goes its own guide's way, as far as its guide's does
    assert (own[across] * tip[across, 0] > 0.9 * 1.5 * np.sin(1.2)).all()
    # a plain blend (no partings) would hang some of them down the middle
    w, shape = ch.weights, g - g[:, :1]
    plain = np.einsum("nk,nkpc->npc", w, shape[ch.neighbours])[:, -1] / R
    assert (np.abs(plain[across, 0]) < 0.5).mean() > 0.3
    # continuous: the sides turning apart a little moves the children a little
    a = child_strands(combed(0.30), C, R, 2000, seed=4).strands
    b = child_strands(combed(0.30 + 1e-6), C, R, 2000, seed=4).strands
    assert np.abs(a - b).max() < 1e-4 * R
    # ... and sides close enough blend as before
    g = combed(0.1)
    ch = child_strands(g, C, R, 500, seed=4)
    np.testing.assert_allclose(ch.strands - ch.strands[:, :1],
                               np.einsum("nk,nkpc->npc", ch.weights, (g - g[:, :1])[ch.neighbours]), atol=1e-12)
