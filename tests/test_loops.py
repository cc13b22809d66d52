import numpy as np

from artcg.loops import LoopReport, _Topology, pivotal_strands
from conftest import grid_quads, strip_vertices


def scalp_above(top=1.0):
    # the "scalp" is the plane y = top: distance is how far below it a point hangs
    return lambda p: np.abs(top - np.asarray(p)[:, 1])


def test_single_strip_gives_every_lengthwise_loop_root_first():
    v = strip_vertices(6, 2)
    report = LoopReport()
    strands = pivotal_strands(v, grid_quads(6, 2), scalp_above(), report)
    assert len(strands) == 3 and report.submeshes == 1
    for j, s in enumerate(sorted(strands, key=lambda s: s[0, 0])):
        assert len(s) == 7
        assert np.allclose(s[:, 0], j * 0.1)  # one column each
        assert np.all(np.diff(s[:, 1]) < 0)  # root at the top, running down


def test_boundary_loops_of_a_strip_are_its_four_sides():
    loops = _Topology(grid_quads(4, 2)).boundary_loops()
    assert sorted(len(loop) for loop in loops) == [3, 3, 5, 5]


def test_strip_ending_at_a_pole_stops_there():
    # a 1-wide strip whose middle column meets a valence-5 interior vertex
    v = strip_vertices(4, 2)
    q = grid_quads(4, 2)
    # add a quad hanging off the interior vertex (row 2, col 1) -> valence 5 there
    centre = 2 * 3 + 1
    extra = np.array([[0.1, 0.8, 0.1], [0.15, 0.75, 0.1], [0.1, 0.7, 0.1]])
    v = np.concatenate([v, extra])
    q = np.concatenate([q, [[centre, 15, 16, 17]]])
    report = LoopReport()
    strands = pivotal_strands(v, q, scalp_above(), report)
    middle = [s for s in strands if np.isclose(s[0, 0], 0.1) and np.isclose(s[0, 1], 1.0)]
    assert len(middle) == 1 and len(middle[0]) == 3  # root, row 1, stopped where the grid breaks


def test_strand_into_an_interior_pole_is_reported():
    # three quads around a valence-3 interior vertex
    ang, mid = np.radians([90, 210, 330]), np.radians([150, 270, 30])
    ring = [[0.0, 0.0, 0.0]]
    for a, m in zip(ang, mid):
        ring += [[np.cos(a), np.sin(a), 0.0], [1.2 * np.cos(m), 1.2 * np.sin(m), 0.0]]
    q = np.array([[0, 1, 2, 3], [0, 3, 4, 5], [0, 5, 6, 1]])
    report = LoopReport()
    strands = pivotal_strands(np.array(ring), q, scalp_above(1.2), report)
    assert report.poles_hit == 1
    assert any(np.allclose(s[-1], 0.0) for s in strands)


def test_two_touching_strips_are_one_submesh_with_their_strands():
    v = strip_vertices(3, 2)
    q = grid_quads(3, 2)
    # second strip shares the first strip's right column
    v2 = strip_vertices(3, 1, x0=0.2)
    ids = np.arange(len(v), len(v) + len(v2)).reshape(4, 2)
    ids[:, 0] = np.arange(4) * 3 + 2  # reuse the shared column
    q2 = np.stack([ids[:-1, 0], ids[1:, 0], ids[1:, 1], ids[:-1, 1]], axis=1)
    v = np.concatenate([v, v2])
    report = LoopReport()
    strands = pivotal_strands(v, np.concatenate([q, q2]), scalp_above(), report)
    assert report.submeshes == 1
    xs = sorted(round(float(s[0, 0]), 6) for s in strands)
    assert xs == [0.0, 0.1, 0.2, 0.3]
    assert all(len(s) == 4 for s in strands)


def test_mesh_with_no_strips_closed_cube():
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    q = np.array([[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]])
    report = LoopReport()
    assert pivotal_strands(v, q, scalp_above(), report) == []
    assert report.no_boundary == 1


def test_single_quad_gives_two_point_strands():
    v = strip_vertices(1, 1)
    strands = pivotal_strands(v, grid_quads(1, 1), scalp_above())
    assert len(strands) == 2 and all(len(s) == 2 for s in strands)


def test_draped_card_rooted_where_it_crosses_the_scalp():
    # a strip over the "head": both ends hang, the middle touches y = 1
    v = strip_vertices(8, 1)
    v[:, 1] = 1.0 - np.abs(v[:, 1] - v[:, 1].mean()) * 2  # peak in the middle row
    strands = pivotal_strands(v, grid_quads(8, 1), scalp_above(), root_vicinity=0.05)
    assert len(strands) == 4
    assert all(np.isclose(s[0, 1], 1.0) and s[-1, 1] < 0.5 for s in strands)
