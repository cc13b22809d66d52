"""artcg.extraction.synth: every construction makes valid quad meshes whose ground truth lies on them and flows root -> tip."""

import functools
import os
import sys

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from artcg.extraction.synth import (ALL_KINDS, HEAD_CENTER, HEAD_RADIUS, KINDS, PLAIT_KINDS, generate, load_truth, truth_kind, truth_parts,
                         write_set)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
C, R = HEAD_CENTER, HEAD_RADIUS
STYLES = 8  # per kind: enough to draw every variant (helmet / bob, ponytail / pigtails, ...)
VARIANTS = {"plain": {}, "tri": {"triangulate": True}, "split": {"split_cards": True}}


@functools.lru_cache(maxsize=None)
def hairs(kind, variant="plain", seed=0):
    return generate(STYLES, seed, kinds=(kind,), **VARIANTS[variant])


def undirected(faces):
    """(E, 2) sorted vertex pairs of every face side, one row per face side."""
    e = np.stack([faces, np.roll(faces, -1, axis=1)], -1).reshape(-1, 2)
    return np.sort(e, axis=1)


def edge_counts(faces):
    """{(a, b): number of faces} over the mesh's undirected edges."""
    e, n = np.unique(undirected(faces), axis=0, return_counts=True)
    return dict(zip(map(tuple, e), n))


def boundary_edges(faces):
    e, n = np.unique(undirected(faces), axis=0, return_counts=True)
    return e[n == 1]


def components(n_vertices, faces):
    e = undirected(faces)
    return connected_components(coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n_vertices,) * 2))


def euler(n_vertices, faces):
    return n_vertices - len(edge_counts(faces)) + len(faces)


def vertex_index(hair):
    """Position -> vertex index (exact coordinates)."""
    return {tuple(v): i for i, v in enumerate(hair.vertices)}


def face_normals(v, faces):
    p = v[faces]
    if faces.shape[1] == 4:
        return np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    return np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])


def sphere_distance(p):
    return np.linalg.norm(p - C, axis=-1) - R


def sheet_lines(hair):
    return [t for t, p in zip(hair.truth, hair.parts) if p != "tube"]


def tube_lines(hair):
    return [t for t, p in zip(hair.truth, hair.parts) if p == "tube"]


# ---------------------------------------------------------------- the default set


def test_default_is_the_cards_set_unchanged():
    old = generate(3, 0)
    new = generate(3, 0, kinds=("cards",))
    for a, b in zip(old, new):
        assert a.kind == b.kind == "cards"
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)
        assert len(a.truth) == len(b.truth) and all(np.array_equal(x, y) for x, y in zip(a.truth, b.truth))
        assert a.style == b.style and "kind" not in a.style
        assert a.parts == ["cards"] * len(a.truth)
    # figures of generate(3, 0) from before constructions existed (artcg.extraction.synth VERSION 2)
    assert [len(h.vertices) for h in old] == [2472, 2226, 2730]
    assert [len(h.faces) for h in old] == [1133, 1272, 1638]
    assert [len(h.truth) for h in old] == [206, 318, 273]
    sums = [[-2.793866121813064, 3927.9517165149177, -125.88242510695731],
            [-0.8528021283817847, 3468.820969465594, -114.18419667933499],
            [3.977065104511284, 4549.369141126843, -89.86423408557302]]
    assert np.allclose([h.vertices.sum(0) for h in old], sums, rtol=0, atol=1e-9)


def test_mixed_kinds_take_turns_and_keep_each_kinds_hair():
    mixed = generate(4, 7, kinds=("shell", "tube"))
    assert [h.kind for h in mixed] == ["shell", "tube", "shell", "tube"]
    shells, tubes = generate(4, 7, kinds=("shell",)), generate(4, 7, kinds="tube")
    for k, h in enumerate(mixed):
        assert np.array_equal(h.vertices, (shells if k % 2 == 0 else tubes)[k].vertices)


def test_plaits_are_kept_out_of_the_default_mix():
    assert not set(PLAIT_KINDS) & set(KINDS) and ALL_KINDS == KINDS + PLAIT_KINDS
    assert [h.kind for h in generate(2, 1, kinds=PLAIT_KINDS)] == list(PLAIT_KINDS)


def test_plaits_are_a_cap_and_three_interwoven_tubes_from_its_tie():
    for kind in PLAIT_KINDS:
        for h in hairs(kind):
            assert h.parts.count("tube") == 3 and set(h.parts) == {"plait_cap", "tube"}, h.name
            V = len(h.vertices)
            assert components(V, h.faces)[0] == 4  # the cap and three separate tubes
            cap = [t for t, p in zip(h.truth, h.parts) if p == "plait_cap"]
            tubes = tube_lines(h)
            r = h.style["tube_radius"] * R
            # interwoven: the strands cross, coming nearer than two radii (touching, sinking a little
            # into each other), but stay apart by more than one radius
            for i in range(3):
                for j in range(i + 1, 3):
                    gap = cKDTree(tubes[i]).query(tubes[j])[0].min()
                    assert 1.2 * r < gap < 2 * r, (h.name, gap / r)
            # each crosses from one side of the plait to the other, again and again
            axis = np.mean(tubes, axis=0)
            side = np.cross(np.diff(axis, axis=0), axis[1:] - C)  # across the plait
            for t in tubes:
                s_ = np.sign(np.einsum("ij,ij->i", t[1:] - axis[1:], side))
                assert (np.diff(s_[s_ != 0]) != 0).sum() >= 2, h.name
            # the cap runs from the hairline on the scalp to the tie, where the tubes start
            ends = np.array([c[-1] for c in cap])
            assert all(sphere_distance(c[0]) <= sphere_distance(c).min() + 1e-12 for c in cap), h.name
            assert np.mean([sphere_distance(c[0]) < 0.1 * R for c in cap]) > 0.8, h.name
            starts = np.array([t[0] for t in tubes])
            assert np.linalg.norm(starts.mean(0) - ends.mean(0)) < R, h.name
            below = tubes[0][-1][1] < tubes[0][0][1] - 0.5 * R  # hanging down
            assert below, h.name
            if kind == "plait_crown":
                polar = np.degrees(np.arccos(((starts.mean(0) - C) / np.linalg.norm(starts.mean(0) - C))[1]))
                assert polar < 40, h.name


def test_unknown_kind_is_an_error():
    with pytest.raises(ValueError, match="unknown"):
        generate(1, kinds=("cards", "wig"))
    with pytest.raises(ValueError):
        generate(1, kinds=())


# ---------------------------------------------------------------- every kind


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("kind", ALL_KINDS)
def test_faces_are_quads_or_triangles_and_valid(kind, variant):
    for h in hairs(kind, variant):
        assert h.kind == kind and len(h.parts) == len(h.truth) > 0
        f = h.faces
        assert f.shape[1] == (3 if variant == "tri" else 4)
        assert f.min() == 0 and f.max() == len(h.vertices) - 1
        assert len(np.unique(f)) == len(h.vertices)  # no stray vertices
        assert all(len(set(row)) == f.shape[1] for row in f.tolist())
        # not degenerate: sides of 0.5 mm .. 8 cm (a realistic hair mesh on a 10 cm head), some area
        side = np.linalg.norm(h.vertices[f] - h.vertices[np.roll(f, -1, axis=1)], axis=-1)
        assert side.min() > 5e-4 and side.max() < 0.08, (h.name, side.min(), side.max())
        area = np.linalg.norm(face_normals(h.vertices, f), axis=1) / 2
        assert area.min() > 1e-7, (h.name, area.min())
        # manifold and consistently wound: every directed side at most once
        directed = np.stack([f, np.roll(f, -1, axis=1)], -1).reshape(-1, 2)
        assert len(np.unique(directed, axis=0)) == len(directed), h.name
        assert max(edge_counts(f).values()) <= 2


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("kind", ALL_KINDS)
def test_hair_stays_outside_the_head(kind, variant):
    for h in hairs(kind, variant):
        assert sphere_distance(h.vertices).min() > 0.01 * R, h.name
        assert sphere_distance(h.vertices[h.faces].mean(1)).min() > 0, h.name  # faces too, not only corners
        assert np.linalg.norm(h.vertices - C, axis=1).max() < 6 * R  # hair, not a cloud


@pytest.mark.parametrize("kind", [k for k in KINDS if k != "cards"])
def test_sheets_face_away_from_the_head_and_tubes_from_their_axis(kind):
    for h in hairs(kind):
        n = face_normals(h.vertices, h.faces)
        mid = h.vertices[h.faces].mean(1)
        if kind in ("tube", "braid"):
            axis = np.concatenate(tube_lines(h))
            out = mid - axis[cKDTree(axis).query(mid)[1]]
            # the tip caps' quads face along the tube, about square to ``out``: all but those point out
            assert (np.einsum("ij,ij->i", n, out) > 0).mean() > 0.9, h.name
        else:
            sheet = np.ones(len(h.faces), bool)
            if kind == "shell_cards":  # the cards keep their own winding: check the shell's piece
                label = components(len(h.vertices), h.faces)[1]
                sheet = label[h.faces[:, 0]] == label[vertex_index(h)[tuple(h.truth[0][0])]]
            assert (np.einsum("ij,ij->i", n, mid - C)[sheet] > 0).all(), h.name


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_no_duplicated_vertices(kind):
    for h in hairs(kind):
        assert len(np.unique(h.vertices.round(9), axis=0)) == len(h.vertices), h.name


@pytest.mark.parametrize("variant", list(VARIANTS))
@pytest.mark.parametrize("kind", ALL_KINDS)
def test_truth_lies_on_the_mesh(kind, variant):
    for h in hairs(kind, variant):
        tree = cKDTree(h.vertices)
        edges = set(edge_counts(h.faces))
        index = vertex_index(h)
        for line in sheet_lines(h):
            # every truth vertex is a mesh vertex, and (unsplit) consecutive ones are joined by a mesh edge
            assert tree.query(line)[0].max() == 0.0, h.name
            if variant != "split":
                ids = [index[tuple(p)] for p in line]
                assert all(tuple(sorted(e)) in edges for e in zip(ids[:-1], ids[1:])), h.name
        M = h.style.get("ring_vertices")
        unique = np.unique(h.vertices, axis=0)  # a cut ring is doubled
        for line in tube_lines(h) if kind not in PLAIT_KINDS else []:  # (a plait's strands touch: its
            # nearest vertices need not be its own ring; see test_plaits_are_a_cap_and_three_interwoven_tubes)
            # a centre line: its ring's M vertices all at the tube radius round it, centred on it
            d, i = cKDTree(unique).query(line, k=M)
            assert np.allclose(unique[i].mean(1), line, rtol=0, atol=1e-12), h.name
            assert (d.std(1) < 1e-9 * R).all(), h.name
            taper = 1 - h.style["taper"] * np.linspace(0, 1, len(line))
            assert np.allclose(d[:, 0], h.style["tube_radius"] * R * taper), h.name  # tapering to the tip


@pytest.mark.parametrize("kind", KINDS)
def test_truth_runs_root_to_tip(kind):
    for h in hairs(kind):
        for line, part in zip(h.truth, h.parts):
            root, tip = line[0], line[-1]
            if part == "shell":
                # from the crown: every root on ring 0, at the crown angle from the pole
                pole = np.array(h.style["pole"])
                ang = np.degrees(np.arccos(np.clip(((line - C) / np.linalg.norm(line - C, axis=1)[:, None]) @ pole,
                                                   -1, 1)))
                assert np.isclose(ang[0], h.style["crown_angle"]) and (ang[1:] > ang[0]).all(), h.name
            elif part == "parting_cap":
                # from the parting: the root is ON the parting plane, and the line turns away from it over the scalp
                off = np.abs(parting_angle(h, line[:h.style["side_quads"] + 1]))
                assert off[0] < 1e-12 and (np.diff(off) > 0).all() and off[-1] > 30, h.name
            elif part == "hanging_sheet":
                # from beside the parting, within the gap, away from it over the scalp (hanging, a side
                # parting's far side may swing back under its plane)
                off = np.abs(parting_angle(h, line[:h.style["scalp_rows"] + 1]))
                assert np.isclose(off[0], h.style["root_gap"]) and (np.diff(off) > 0).all(), h.name
                assert sphere_distance(root) < sphere_distance(tip) and tip[1] < root[1] - R, h.name
            else:  # cards and tubes: rooted on the scalp, away from it at the tip
                if kind != "braid":  # a plait's strands weave in and out round its axis
                    # (a tapering tube may come a little nearer the head just after its root)
                    assert sphere_distance(root) <= sphere_distance(line).min() + 0.01 * R, h.name
                assert sphere_distance(root) < sphere_distance(tip) or part == "cards", h.name
                assert sphere_distance(root) < 0.3 * R if part == "cards" else True
            if part == "tube":
                reach = 2 * np.hypot(2.4, 1.7) * h.style["tube_radius"] if kind == "braid" else 0.0
                assert sphere_distance(root) < R * (0.03 + h.style["tube_radius"] + reach), h.name


def parting_side(h):
    a = np.radians(h.style["parting_tilt"])
    return np.array([np.cos(a), -np.sin(a), 0.0])


def parting_angle(h, points):
    """Degrees round the front axis from the parting plane to ``points`` (..., 3), signed toward its side."""
    a = np.radians(h.style["parting_tilt"])
    up = np.array([np.sin(a), np.cos(a), 0.0])
    return np.degrees(np.arctan2((points - C) @ parting_side(h), (points - C) @ up))


# ---------------------------------------------------------------- each construction's topology


def test_shell_is_one_disc_bounded_only_by_its_tip_ring():
    variants = set()
    for h in hairs("shell"):
        variants.add((h.style["shell_mode"], h.style["hang"] > 0))
        V = len(h.vertices)
        assert components(V, h.faces)[0] == 1
        assert euler(V, h.faces) == 1  # a disc: the crown is capped, no hole at the pole
        assert len(h.truth) == h.style["sectors"] == 4 * h.style["cap_quads"]
        index = vertex_index(h)
        tips = {index[tuple(t[-1])] for t in h.truth}
        bnd = boundary_edges(h.faces)
        assert len(bnd) == h.style["sectors"] and set(bnd.ravel()) == tips, h.name
        # all quads; the crown patch's four corners are the only vertices not of valence 4 inside
        inner = np.setdiff1d(np.arange(V), list(tips))
        valence = np.bincount(np.unique(undirected(h.faces), axis=0).ravel(), minlength=V)
        assert sorted(set(valence[inner])) == [3, 4] and (valence[inner] == 3).sum() == 4, h.name
    assert {("hairline", False), ("cap", True)} <= variants  # a helmet and a bob, at least


def test_shell_boundary_after_triangulation_is_still_the_tip_ring():
    for h in hairs("shell", "tri"):
        index = vertex_index(h)
        assert set(boundary_edges(h.faces).ravel()) == {index[tuple(t[-1])] for t in h.truth}


def test_parting_cap_is_continuous_across_the_parting():
    for h in hairs("parting_cap"):
        V = len(h.vertices)
        assert components(V, h.faces)[0] == 1 and euler(V, h.faces) == 1
        index = vertex_index(h)
        parting = [index[tuple(t[0])] for t in h.truth[:len(h.truth) // 2]]  # along the parting, front to back
        counts = edge_counts(h.faces)
        assert all(counts[tuple(sorted(e))] == 2 for e in zip(parting[:-1], parting[1:])), h.name
        bnd = {tuple(e) for e in boundary_edges(h.faces)}
        assert not any(a in parting and b in parting for a, b in bnd)
        # each cross line is split at the parting: left and right halves share only their root
        n = len(h.truth) // 2
        for right, left in zip(h.truth[:n], h.truth[n:]):
            assert np.array_equal(right[0], left[0]) and not np.array_equal(right[1], left[1])
            G = h.style["side_quads"]
            assert parting_angle(h, right[G]) > 30 and parting_angle(h, left[G]) < -30  # down either side


def test_hanging_sheets_hang_from_their_top_edge_on_the_parting():
    for h in hairs("hanging_sheet"):
        V = len(h.vertices)
        count, label = components(V, h.faces)
        assert count == 2 and euler(V, h.faces) == 2
        W = h.style["sheet_quads"]
        assert 10 <= W <= 30 and len(h.truth) == 2 * (W + 1)
        index = vertex_index(h)
        bnd = {tuple(e) for e in boundary_edges(h.faces)}
        for sheet in (h.truth[:W + 1], h.truth[W + 1:]):
            top = [index[tuple(t[0])] for t in sheet]
            assert len({label[i] for i in top}) == 1
            assert all(tuple(sorted(e)) in bnd for e in zip(top[:-1], top[1:])), h.name  # a boundary edge
            assert np.mean([t[-1][1] for t in sheet]) < C[1] - 1.2 * R  # long hair


@pytest.mark.parametrize("kind", ["tube", "braid"])
def test_tubes_are_closed_but_at_the_root(kind):
    seen = set()
    for h in hairs(kind):
        seen.add(h.style["tubes"])
        V, M = len(h.vertices), h.style["ring_vertices"]
        lines = tube_lines(h)
        assert len(lines) == (1 if h.style["tubes"] == "single" else 2) * (3 if kind == "braid" else 1)
        count, label = components(V, h.faces)
        assert count == len(lines) and euler(V, h.faces) == len(lines)  # each a disc: open at one end
        bnd = boundary_edges(h.faces)
        assert len(bnd) == M * len(lines)
        roots = np.array([t[0] for t in lines])
        d = np.linalg.norm(h.vertices[np.unique(bnd)][:, None] - roots[None], axis=-1).min(1)
        assert np.allclose(d, h.style["tube_radius"] * R), h.name  # the open ends are the root rings
    assert seen == {"single", "pair"}


def test_braid_strands_keep_apart():
    for h in hairs("braid"):
        lines = tube_lines(h)
        r = h.style["tube_radius"] * R
        for p in range(0, len(lines), 3):
            plait = lines[p:p + 3]
            for i in range(3):
                for j in range(i + 1, 3):
                    assert cKDTree(plait[i]).query(plait[j])[0].min() > 2 * r, h.name


def test_shell_cards_mix_a_shell_with_cards():
    for h in hairs("shell_cards"):
        assert h.parts[0] == "shell" and set(h.parts) == {"shell", "cards"}
        assert h.parts.count("shell") == h.style["sectors"]
        cards = [t for t, p in zip(h.truth, h.parts) if p == "cards"]
        lift = lambda pts: np.median(sphere_distance(pts))  # noqa: E731
        # the cards lie over the shell
        assert lift(np.concatenate(cards)) > lift(np.concatenate(h.truth[:h.style["sectors"]]))


# ---------------------------------------------------------------- options


@pytest.mark.parametrize("kind", ALL_KINDS)
def test_triangulated_and_split_sets_keep_the_hair(kind):
    plain, tri, split = hairs(kind), hairs(kind, "tri"), hairs(kind, "split")
    more = 0
    for p, t, s in zip(plain, tri, split):
        assert np.array_equal(p.vertices, t.vertices) and len(t.faces) == 2 * len(p.faces)
        assert len(s.faces) == len(p.faces)  # cuts duplicate vertices, not faces
        assert len(p.truth) == len(s.truth) and all(np.array_equal(a, b) for a, b in zip(p.truth, s.truth))
        assert len(np.unique(s.vertices, axis=0)) == len(p.vertices)  # only cut rows doubled
        more += components(len(s.vertices), s.faces)[0] > components(len(p.vertices), p.faces)[0]
    assert more >= 2  # floating pieces to repair


# ---------------------------------------------------------------- files


def test_write_set_records_the_construction(tmp_path):
    kinds = ("shell", "parting_cap", "braid")
    paths = write_set(tmp_path, 3, seed=4, kinds=kinds)
    for path, hair in zip(paths, generate(3, 4, kinds=kinds)):
        npz = path[:-4] + ".truth.npz"
        assert truth_kind(npz) == hair.kind and truth_parts(npz) == hair.parts
        assert all(np.allclose(a, b) for a, b in zip(load_truth(npz), hair.truth))
        with open(path) as f:
            faces = [line for line in f if line.startswith("f ")]
            assert len(faces) == len(hair.faces) and all(len(line.split()) == 5 for line in faces)
    # sets written before kinds were recorded read as cards
    old = tmp_path / "old.truth.npz"
    np.savez(old, points=np.zeros((2, 3)), offsets=np.array([0, 2]))
    assert truth_kind(old) == "cards" and truth_parts(old) == ["cards"] and len(load_truth(old)) == 1


def test_cli_kinds(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "data_tools"))
    try:
        from synth import main
    finally:
        sys.path.pop(0)
    assert main(["--out", str(tmp_path), "--count", "3", "--kinds", "hanging_sheet", "tube"]) == 0
    assert [truth_kind(tmp_path / f"synth0{k}.truth.npz") for k in range(3)] == ["hanging_sheet", "tube",
                                                                                 "hanging_sheet"]
    assert truth_kind(tmp_path / "synth00.truth.npz") == "hanging_sheet"
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path), "--kinds", "wig"])
