"""The loops stage on small constructions with known flow: strips, sheets, shells, partings, tubes."""

import numpy as np

from artcg.geometry.loops import HairFlow, LoopReport, QuadGrid, pivotal_strands
from artcg.geometry.scalp import Scalp
from conftest import grid_quads

SCALP = Scalp([0.0, 0.0, 0.0], 1.0)


def sphere_point(theta, phi, radius=1.05):
    """Points at polar angle theta (from +Y) and azimuth phi (from +Z toward +X), degrees."""
    t, p = np.broadcast_arrays(np.radians(theta), np.radians(phi))
    return radius * np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], axis=-1)


def sheet(theta, phi, radius=1.05):
    """(rows x cols) vertex grid over polar angles ``theta`` (rows) and azimuths ``phi`` (cols)."""
    t, p = np.meshgrid(theta, phi, indexing="ij")
    return sphere_point(t, p, radius).reshape(-1, 3), grid_quads(len(theta) - 1, len(phi) - 1)


def polar(points):
    return np.degrees(np.arccos(np.clip(points[:, 1] / np.linalg.norm(points, axis=1), -1, 1)))


def test_wide_sheet_flows_down_the_head_not_around_it():
    # a sheet over the back of the head, 30 quads around and 8 down: the "around" loops are
    # longer, but the hair runs down them (bob01's hoops)
    v, q = sheet(np.linspace(40, 110, 9), np.linspace(120, 240, 31))
    report = LoopReport()
    strands = pivotal_strands(v, q, SCALP, report)
    assert len(strands) == 31 and report.submeshes == 1
    for s in strands:
        assert len(s) == 9
        assert np.all(np.diff(polar(s)) > 0)  # root at the top, running down
        assert np.ptp(np.degrees(np.arctan2(s[:, 0], s[:, 2])) % 360) < 1e-6  # one meridian each


def test_same_sheet_with_its_grid_transposed_gives_the_same_strands():
    v, q = sheet(np.linspace(40, 110, 9), np.linspace(120, 240, 31))
    a = pivotal_strands(v, q, SCALP)
    b = pivotal_strands(v, q[:, [1, 2, 3, 0]], SCALP)  # sides 0/2 and 1/3 swapped
    key = lambda ss: sorted(tuple(np.round(s[0], 6)) for s in ss)
    assert key(a) == key(b)


def test_helmet_shell_roots_at_the_crown_pole():
    # polar grid: a fan of quads around a crown vertex, then rings down to a hairline,
    # closed in azimuth; its only boundary is the hairline ring
    n_sec, thetas = 16, np.linspace(10, 100, 10)
    ring = lambda i: 1 + i * n_sec + np.arange(n_sec)
    v = [sphere_point(0.0, 0.0)[None]] + [sphere_point(th, np.linspace(0, 360, n_sec, endpoint=False))
                                           for th in thetas]
    v = np.concatenate(v)
    quads = [[0, ring(0)[2 * k], ring(0)[2 * k + 1], ring(0)[(2 * k + 2) % n_sec]] for k in range(n_sec // 2)]
    for i in range(len(thetas) - 1):
        a, b = ring(i), ring(i + 1)
        quads += [[a[j], b[j], b[(j + 1) % n_sec], a[(j + 1) % n_sec]] for j in range(n_sec)]
    q = np.array(quads)
    grid = QuadGrid(q, len(v))
    assert np.allclose(polar(v[np.unique(grid.edges[grid.boundary])]), 100)  # only the hairline is open
    strands = pivotal_strands(v, q, SCALP)
    assert len(strands) >= n_sec
    for s in strands:
        assert polar(s[:1])[0] <= 10 + 1e-6 and np.isclose(polar(s[-1:])[0], 100)  # crown -> hairline
        assert np.all(np.diff(polar(s)) >= -1e-9)


def test_sheet_across_a_parting_gives_strands_rooted_at_the_parting_on_both_sides():
    # grid lines run over the top from the left ear to the right ear; the parting is the
    # interior column of vertices on the mid-line (x = 0), not a boundary
    theta = np.linspace(-80, 80, 17)  # signed polar angle across the top, in the x-y plane
    z = np.linspace(-0.4, 0.4, 6)
    t, zz = np.meshgrid(np.radians(theta), z, indexing="ij")
    v = np.stack([1.05 * np.sin(t), 1.05 * np.cos(t), zz], axis=-1).reshape(-1, 3)
    v[:, :2] *= (np.sqrt(1.05 ** 2 + v[:, 2:] ** 2) / 1.05)  # stay off the sphere
    strands = pivotal_strands(v, grid_quads(16, 5), SCALP)
    assert len(strands) == 12  # 6 lines, each split at the parting
    for s in strands:
        assert abs(s[0, 0]) < 1e-9  # rooted on the parting
        assert abs(s[-1, 0]) > 0.9  # running down to the side
        assert np.all(np.diff(np.abs(s[:, 0])) > 0)


def test_draped_card_is_rooted_where_it_crosses_the_scalp():
    # a 1-quad-wide card over the top, both ends hanging (MakeHuman long01)
    v, q = sheet(np.linspace(-100, 100, 21), [0.0, 8.0])
    v[:, 0] = np.where(np.arange(len(v)) % 2, 0.1, 0.0)
    strands = pivotal_strands(v, q, SCALP)
    assert len(strands) == 4
    for s in strands:
        assert polar(s[:1])[0] < 6 and polar(s[-1:])[0] > 95


def test_closed_tube_becomes_its_centre_line_and_its_inner_and_outer_side_lines():
    # a ponytail: a 6-vertex ring repeated down the back of the head
    k, n = 6, 12
    ang = np.linspace(0, 2 * np.pi, k, endpoint=False)
    centre = np.stack([np.zeros(n), np.linspace(0.2, -2.0, n), np.full(n, -1.3)], axis=1)
    v = (centre[:, None, :] + 0.1 * np.stack([np.cos(ang), np.zeros(k), np.sin(ang)], axis=-1)[None]).reshape(-1, 3)
    idx = np.arange(n * k).reshape(n, k)
    q = np.stack([idx[:-1], idx[1:], np.roll(idx[1:], -1, axis=1), np.roll(idx[:-1], -1, axis=1)], axis=-1).reshape(-1, 4)
    report = LoopReport()
    strands = pivotal_strands(v, q, SCALP, report)
    assert report.tubes == 1 and len(strands) == 3
    assert np.allclose(strands[0], centre, atol=1e-9)  # root (top) first
    # the side lines: on the ring's polygon (between its apothem and its radius from the centre), straight
    # across from the centre toward the head centre (inner) and away from it (outer), root first
    for s, sign in ((strands[1], -1.0), (strands[2], 1.0)):
        off = s - centre
        assert np.allclose(off[:, :2], 0.0, atol=1e-9) and (sign * off[:, 2] < 0).all()
        assert (np.abs(off[:, 2]) >= 0.1 * np.cos(np.pi / k) - 1e-9).all() and (np.abs(off[:, 2]) <= 0.1 + 1e-9).all()


def test_hoops_around_the_head_are_not_tubes():
    # a closed band around the head (rings of it enclose the head): strands run down it
    v, q = sheet(np.linspace(60, 100, 5), np.linspace(0, 360, 25)[:-1])
    idx = np.arange(len(v)).reshape(5, 24)
    q = np.stack([idx[:-1], idx[1:], np.roll(idx[1:], -1, axis=1), np.roll(idx[:-1], -1, axis=1)], axis=-1).reshape(-1, 4)
    report = LoopReport()
    strands = pivotal_strands(v, q, SCALP, report)
    assert report.tubes == 0 and len(strands) == 24
    assert all(np.all(np.diff(polar(s)) > 0) for s in strands)


def test_flow_line_stops_at_an_interior_pole():
    # three quads around a valence-3 vertex on the top of the head
    ang, mid = np.radians([90, 210, 330]), np.radians([150, 270, 30])
    ring = [[0.0, 1.1, 0.0]]
    for a, m in zip(ang, mid):
        ring += [[0.3 * np.cos(a), 1.05, 0.3 * np.sin(a)], [0.45 * np.cos(m), 1.0, 0.45 * np.sin(m)]]
    q = np.array([[0, 1, 2, 3], [0, 3, 4, 5], [0, 5, 6, 1]])
    report = LoopReport()
    strands = pivotal_strands(np.array(ring), q, SCALP, report)
    assert report.poles_hit >= 1 and strands
    assert all(np.allclose(s[0], ring[0]) for s in strands if len(s) and np.isclose(s[0, 1], 1.1))


def test_streamline_runs_between_edge_loops_downstream():
    v, q = sheet(np.linspace(40, 110, 9), np.linspace(120, 240, 31))
    flow = HairFlow(v, q, SCALP)
    (layers,) = flow.over(sphere_point(60.0, 183.0, 1.0)[None], 0.3, 2.0)
    assert len(layers) == 1
    line = flow.streamline(*layers[0])
    phi = np.degrees(np.arctan2(line[:, 0], line[:, 2])) % 360
    assert np.ptp(phi) < 1e-6 and abs(phi[0] - 183.0) < 0.1  # an iso-parameter line, between the 180 and 184 loops
    assert np.isclose(polar(line[:1])[0], 60.0, atol=0.5) and np.isclose(polar(line[-1:])[0], 110.0, atol=0.1)
    assert np.all(np.diff(polar(line)) > 0)


def test_nothing_over_a_root_gives_no_hit():
    v, q = sheet(np.linspace(40, 110, 9), np.linspace(120, 240, 31))
    assert HairFlow(v, q, SCALP).over(sphere_point(60.0, 0.0, 1.0)[None], 0.3, 2.0) == [[]]


def test_no_quads_no_strands():
    assert pivotal_strands(np.zeros((3, 3)), np.zeros((0, 4), int), SCALP) == []


def test_roots_in_a_row_along_one_flow_line_spread_over_the_sheet(monkeypatch):
    """A sheet fanning out down the back: roots in a column down its middle line would all take that
    line's tail and leave the hair beside it bare; each takes a line of the sheet beside it instead."""
    from artcg.extraction import selection

    v, q = sheet(np.linspace(10, 110, 21), np.linspace(135, 225, 7))  # loops every 15 degrees round
    flow = HairFlow(v, q, SCALP)
    roots = sphere_point(np.linspace(22, 62, 5), 181.0, 1.0)  # (inside quads, not on their corners)
    args = (flow, roots, np.zeros(len(roots), bool), SCALP, 0.3, 2.0, 0.08)
    spread = selection.streamlines_over(*args)
    monkeypatch.setattr(selection, "REPEAT", 0.0)  # the repeat test off: every root keeps its own line
    plain = selection.streamlines_over(*args)
    assert sorted(spread) == sorted(plain) == list(range(5))

    def far_half(line):
        return selection._even(line, 8)[4:]

    def azimuth(points):
        return np.degrees(np.arctan2(points[:, 0], points[:, 2])) % 360

    # without it: one tail, down the line through the roots, five times
    assert all(np.abs(azimuth(plain[g]) - 181.0).max() < 1e-6 for g in plain)
    # with it: no two far halves within REPEAT of each other, each a line of the sheet (an iso-azimuth
    # line down to the sheet's tip) from within half the vicinity of its root
    tails = [far_half(spread[g]) for g in range(5)]
    gaps = [np.linalg.norm(a - b, axis=1).mean() for i, a in enumerate(tails) for b in tails[:i]]
    assert min(gaps) >= selection.REPEAT
    for g in range(5):  # the first keeps the line through it, the others take lines beside it
        phi = azimuth(spread[g])
        assert np.ptp(phi) < 1e-6 and (abs(phi[0] - 181.0) > 1.0) == (g > 0)
        assert np.linalg.norm(spread[g][0] / np.linalg.norm(spread[g][0]) - roots[g]) <= 0.16
        assert np.isclose(polar(spread[g][-1:])[0], 110.0, atol=0.5)  # (on the chord of the tip row)


def test_a_root_right_under_a_vertex_or_an_edge_is_under_the_sheet():
    """A ray through a vertex (or along an edge) shared by quads hits the sheet once, not never nor once per
    quad: grids built on the scalp's own angles put roots exactly there."""
    rng = np.random.default_rng(0)
    missed = doubled = 0
    for _ in range(40):
        th0, ph0, step = rng.uniform(30, 80), rng.uniform(0, 360), rng.uniform(2, 6, 2)
        v, q = sheet(th0 + np.arange(-3, 4) * step[0], ph0 + np.arange(-3, 4) * step[1], rng.uniform(1.02, 1.3))
        grid = v.reshape(7, 7, 3)
        inner = np.concatenate([grid[1:-1, 1:-1].reshape(-1, 3),                        # vertices of 4 quads
                                0.5 * (grid[1:-1, 1:-2] + grid[1:-1, 2:-1]).reshape(-1, 3)])  # edges of 2
        hits = HairFlow(v, q, SCALP).over(inner / np.linalg.norm(inner, axis=1, keepdims=True), 0.3, 0.5)
        missed += sum(len(h) == 0 for h in hits)
        doubled += sum(len(h) > 1 for h in hits)
    assert missed == 0 and doubled == 0, (missed, doubled)
