import numpy as np
import pytest

from artcg.geometry.scalp import Scalp, fit_head_sphere, root_directions
from artcg.geometry.augment import mirror_strands
from artcg.extraction.selection import select_strands
from artcg.geometry.strands import RepairReport, polyline_length, repair, resample

import trimesh


def test_resample_arclength_even_and_keeps_ends():
    p = np.array([[0, 0, 0], [1, 0, 0], [1, 3, 0.0]])
    r = resample(p, 5)
    assert np.allclose(r[0], p[0]) and np.allclose(r[-1], p[-1])
    assert np.allclose(np.linalg.norm(np.diff(r, axis=0), axis=1), 1.0)


def test_resample_curvature_concentrates_at_the_bend():
    p = np.concatenate([np.c_[np.linspace(0, 1, 20), np.zeros(20), np.zeros(20)],
                        np.c_[np.ones(20), np.linspace(0, 1, 20)[1:].tolist() + [1.0], np.zeros(20)][:-1]])
    even = resample(p, 9)
    bent = resample(p, 9, "curvature", curvature_weight=8.0)
    corner = np.array([1.0, 0.0, 0.0])
    near = lambda r: (np.linalg.norm(r - corner, axis=1) < 0.3).sum()
    assert near(bent) > near(even)
    with pytest.raises(ValueError):
        resample(p, 9, "bogus")


def scalp_plane(p):
    return np.abs(1.0 - np.asarray(p)[:, 1])


def line(x, y0, y1, n=5):
    return np.c_[np.full(n, x), np.linspace(y0, y1, n), np.zeros(n)]


def test_repair_attaches_floating_discards_rest_drops_short():
    rooted = line(0.0, 1.0, 0.5)
    floating = line(0.0, 0.5, 0.1)[::-1]  # reversed: its near end is its last point
    lost = line(3.0, 0.2, 0.0)
    short = line(1.0, 1.0, 0.99)
    report = RepairReport()
    out = repair([rooted, floating, lost, short], scalp_plane, 0.05, 0.02, 0.1, report)
    assert len(out) == 1
    assert np.isclose(polyline_length(out[0]), 0.9)
    assert np.isclose(out[0][0, 1], 1.0) and np.isclose(out[0][-1, 1], 0.1)
    assert report.attached == 1 and report.discarded_floating == 1 and report.dropped_short == 1


def test_repair_chains_segments_tip_by_tip():
    pieces = [line(0.0, 1.0, 0.7), line(0.0, 0.7, 0.4), line(0.0, 0.4, 0.1)]
    out = repair(pieces[::-1], scalp_plane, 0.05, 0.01, 0.0)
    assert len(out) == 1 and np.isclose(out[0][-1, 1], 0.1)
    assert len(out[0]) == 13  # shared join points not repeated


def test_repair_turns_hair_rooted_at_its_far_end_and_continues_cut_cards():
    # gathered up off the head to a tie: only its far end is on the scalp, so it grows from there
    report = RepairReport()
    out = repair([line(2.0, 0.5, 1.0)], scalp_plane, 0.05, 0.02, 0.0, report)
    assert report.reversed == 1 and report.rooted == 1 and np.isclose(out[0][0, 1], 1.0)
    # a piece whose far end touches a rooted strand's tip continues it, turned, though that end is
    # near enough to the scalp to look like a root
    report = RepairReport()
    out = repair([line(0.0, 1.0, 0.97), line(0.0, 0.2, 0.97)], scalp_plane, 0.05, 0.02, 0.0, report)
    assert (report.reversed, report.rooted, report.attached) == (0, 1, 1)
    assert len(out) == 1 and len(out[0]) == 9 and np.isclose(out[0][-1, 1], 0.2)


def unit_scalp():
    return Scalp([0.0, 0.0, 0.0], 1.0)


def test_selection_operators_and_collapsed_roots():
    scalp = unit_scalp()
    roots = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    a = np.array([[0.0, 1.0, 0.0], [0.0, 1.5, 0.0]])
    b = np.array([[0.05, 1.0, 0.0], [0.05, 1.5, 0.1]])
    res = np.stack([a, b])
    out, real = select_strands(res, roots, scalp, "nearest", 0.2)
    assert real.tolist() == [True, False]
    assert np.allclose(out[0], a)
    assert np.allclose(out[1], roots[1])  # collapsed: "no hair here"
    out, _ = select_strands(res, roots, scalp, "average", 0.2)
    assert np.allclose(out[0], (a + b) / 2)
    # unique: the second root prefers the strand farthest from what the first took
    roots2 = np.array([[0.0, 1.0, 0.0], [0.02, 1.0, 0.0]])
    c = a + [0.0, 0.0, 0.0]
    out, _ = select_strands(np.stack([a, c, b]), scalp.project(roots2), scalp, "unique", 0.2)
    assert np.allclose(out[0], a) and np.allclose(out[1], b)
    with pytest.raises(ValueError):
        select_strands(res, roots, scalp, "median", 0.2)


def test_mirror_is_an_involution_and_flips_x():
    s = [np.array([[0.3, 1.0, 0.2], [0.5, 0.5, 0.1]])]
    m = mirror_strands(s, np.array([0.1, 0.0, 0.0]))
    assert np.allclose(m[0][:, 0], 0.2 - s[0][:, 0])
    assert np.allclose(mirror_strands(m, np.array([0.1, 0.0, 0.0]))[0], s[0])


def test_root_grid_counts_and_full_circle():
    d = root_directions([8, 115], 18, [-180, 180], 19)
    assert d.shape == (342, 3)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert len(np.unique(np.round(d, 9), axis=0)) == 342  # no repeated end point


def test_sphere_fit_to_top_of_head():
    head = trimesh.creation.icosphere(3, radius=2.0)
    head.apply_translation([1.0, 5.0, -1.0])
    c, r = fit_head_sphere(head)
    assert np.allclose(c, [1.0, 5.0, -1.0], atol=1e-6) and np.isclose(r, 2.0, rtol=1e-3)
    scalp = Scalp(c, r, head)
    assert scalp.distance(np.array([[1.0, 7.5, -1.0]]))[0] == pytest.approx(0.5, abs=0.02)


def test_lines_gathered_at_a_tie_spread_over_the_tail_they_go_on_along():
    """Cap lines that all end at one tie go on along every piece of the tail that starts there, not only the
    piece nearest the tie; a piece that starts apart, or turns back, is never taken."""
    from artcg.extraction.selection import continue_lines

    scalp, reach = Scalp(np.zeros(3), 1.0), 0.12
    polar = np.radians(np.linspace(20.0, 90.0, 12))
    lines = {}
    for i, az in enumerate(np.radians(np.linspace(178.0, 182.0, 8))):  # over the back, into one tie
        lines[i] = 1.1 * np.stack([np.sin(polar) * np.sin(az), np.cos(polar), np.sin(polar) * np.cos(az)], 1)
    down = np.linspace(0.0, 2.0, 10)[:, None] * np.array([0.0, -1.0, 0.0])
    # six tail pieces whose starts lie side by side behind the tie, each within reach of the first, but only
    # the first within reach of the line ends
    tail = [np.array([0.0, 0.0, -1.2 - 0.022 * k]) + down for k in range(6)]
    apart = np.array([0.0, 0.0, -1.45]) + down         # a piece of its own, out of reach of the tie's starts
    back = np.array([0.03, 0.0, -1.21]) - down          # starts by the tie, but runs back up
    strands = tail + [apart, back]
    ends = np.array([line[-1] for line in lines.values()])
    starts = np.array([s[0] for s in strands])
    gap = np.linalg.norm(ends[:, None] - starts[None, :6], axis=2)
    assert (gap.argmin(1) == 0).all() and (gap[:, 1:] > reach).all()  # the nearest rule would take piece 0 only

    out = continue_lines(lines, strands, reach, 0.08, scalp, 0.05)
    taken = []
    for key, line in lines.items():
        rest = out[key][len(line):]
        assert len(rest), f"line {key} did not go on into the tail"
        match = [j for j, s in enumerate(strands) if len(s) == len(rest) and np.allclose(s, rest)]
        assert match, f"line {key} went on along something that is not one of the strands"
        taken.append(match[0])
    assert set(taken) == set(range(6))                  # the whole tail, and only the tail
    assert max(np.bincount(taken)) == 2                 # 8 lines over 6 pieces: none takes more than 2


def test_a_line_passing_over_a_tube_start_goes_on_into_the_tube():
    """A closed tube's line that starts off the head under a cap, where no line ends (a plait's foot under
    the cap's last rows), goes on from the line passing over its start: the line is cut over the start and
    joined to it. A strand that is not a tube's line is left alone, and so is a tube shorter than what the
    line would leave behind."""
    from artcg.extraction.selection import continue_lines

    scalp, reach = Scalp(np.zeros(3), 1.0), 0.12
    polar = np.radians(np.linspace(20.0, 130.0, 23))
    cap = {0: 1.6 * np.stack([np.zeros_like(polar), np.cos(polar), -np.sin(polar)], 1)}  # down the back
    foot = 1.4 * np.array([0.0, np.cos(np.radians(101.0)), -np.sin(np.radians(101.0))])  # 0.4 under the cap
    tube = foot + np.linspace(0.0, 2.0, 12)[:, None] * np.array([0.0, -1.0, -0.2])
    assert np.linalg.norm(cap[0][-1] - foot) > 3 * reach  # no line ends near it

    out = continue_lines(cap, [], reach, 0.08, scalp, 0.05, floating=[tube])
    joined = out[0]
    assert np.allclose(joined[-len(tube):], tube)                   # it goes on along the whole tube
    over = joined[-len(tube) - 1]                                   # from the cap's point over the foot
    assert np.linalg.norm(scalp.project(over[None]) - scalp.project(foot[None])) <= reach
    assert np.linalg.norm(over) == pytest.approx(1.6, abs=0.01)             # on the cap, above the foot
    assert np.allclose(joined[:-len(tube) - 1], cap[0][:len(joined) - len(tube) - 1])

    # the same strand given as ordinary rooted hair, not a tube's line: the cap stays as it is
    assert np.array_equal(continue_lines(cap, [tube], reach, 0.08, scalp, 0.05)[0], cap[0])
    # a tube shorter than the cap's rest beyond its foot (about 0.8): the cap is not cut short for it
    short = tube[:4]
    assert np.array_equal(continue_lines(cap, [], reach, 0.08, scalp, 0.05, floating=[short])[0], cap[0])
