"""benchmarks/fidelity.py: the measures of shared/fidelity.md on synthetic cases with known answers.

No ../shared needed: heads are spheres, hair is built here (or by artcg.extraction.synth for the command-line run).
"""

import json
import os

import numpy as np
import pytest
import trimesh

from artcg.geometry.cards import Cards
from artcg.geometry.render import VIEWS, mask_view, render_meshes, view_window
from artcg.geometry.scalp import Scalp, root_directions
from benchmarks.fidelity import (accuracy, completeness, crown_rays, extraction_measures, folded_quads,
                                 main, mesh_distance, polyline_distance, radial_hits, ray_coverage,
                                 real_mask, reference_ribbons, root_coverage, silhouette_iou, source_surface,
                                 through_head, upward_spikes, view_windows)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
C = np.array([0.0, 1.0, 0.0])
R = 0.5


@pytest.fixture(scope="module")
def scene():
    """A sphere head of radius R about C, a root grid, and strands lying over the head, down from the crown."""
    head = trimesh.creation.icosphere(subdivisions=4, radius=R)
    head.apply_translation(C)
    roots_dir = root_directions([10.0, 100.0], 8, [-180.0, 180.0], 12)
    roots = C + R * roots_dir
    P = 8
    polar = np.arccos(roots_dir[:, 1])
    azim = np.arctan2(roots_dir[:, 0], roots_dir[:, 2])
    th = polar[:, None] + np.linspace(0, 0.9, P)[None, :]            # down the head, 0.9 rad long
    rad = R * (1.02 + 0.1 * np.linspace(0, 1, P))[None, :]
    strands = C + rad[..., None] * np.stack([np.sin(th) * np.sin(azim[:, None]), np.cos(th),
                                             np.sin(th) * np.cos(azim[:, None])], -1)
    return {"head": head, "roots": roots, "strands": strands}


def test_distances_are_exact():
    seg = np.array([[[0.0, 0, 0], [1.0, 0, 0], [1.0, 1.0, 0]]])
    p = np.array([[0.5, 0.3, 0], [2.0, 0.5, 0], [-1.0, 0, 0], [1.0, 2.0, 0.0]])
    np.testing.assert_allclose(polyline_distance(p, seg), [0.3, 1.0, 1.0, 1.0], atol=1e-12)
    assert np.isinf(polyline_distance(p, np.zeros((0, 3, 3)))).all()
    tri = trimesh.Trimesh([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]], [[0, 1, 2]], process=False)
    q = np.array([[0.2, 0.2, 0.7], [2.0, 0, 0], [-0.3, -0.4, 0], [0.5, 0.5, 0]])
    np.testing.assert_allclose(mesh_distance(q, tri), [0.7, 1.0, 0.5, 0.0], atol=1e-12)


def test_radial_hits_respect_the_segment():
    # a big triangle in the plane y = 2 above the centre (0, 0, 0)
    tri = trimesh.Trimesh([[-5.0, 2, -5], [5.0, 2, -5], [0, 2, 5]], [[0, 1, 2]], process=False)
    d = np.array([[0.0, 1, 0], [0.0, 1, 0], [0.0, -1, 0], [0.6, 0.8, 0]])
    t1 = np.array([3.0, 1.9, 3.0, 3.0])     # the second ray ends before the plane; the fourth reaches y = 2 at t = 2.5
    np.testing.assert_array_equal(radial_hits(np.zeros(3), d, 0.5, t1, tri), [True, False, False, True])


def test_identical_hair_scores_perfectly(scene):
    c, r, strands = C, R, scene["strands"]
    source = reference_ribbons(strands, c, r)
    assert len(source.faces) == len(strands) * (strands.shape[1] - 1) * 2
    m = extraction_measures(source, strands, scene["roots"], c, r, scene["head"])
    assert m["root_coverage"] == 1.0 and m["roots_with_hair"] > 0.9 * len(strands)
    assert m["crown_ratio"] == pytest.approx(1.0) and m["crown_coverage_source"] > 0.5
    assert m["iou"] == pytest.approx(1.0)
    assert m["accuracy"] < 1e-9                      # strand points lie on their own ribbons' centre lines
    # ribbon points are at most half a ribbon width (0.125 r) from their strand
    assert 0.02 < m["completeness"] < 0.125


def test_no_strands_cover_nothing(scene):
    c, r, strands = C, R, scene["strands"]
    source = reference_ribbons(strands, c, r)
    collapsed = np.repeat(scene["roots"][:, None], strands.shape[1], axis=1)
    assert not real_mask(collapsed, r).any()
    cov, with_hair, got = root_coverage(source, collapsed, scene["roots"], c, r)
    assert cov == 0.0 and with_hair > 0 and got == 0
    rays = crown_rays(scene["head"], c, r)
    assert ray_coverage(reference_ribbons(collapsed, c, r), rays, c) == 0.0
    assert np.isinf(completeness(source, collapsed, r))
    assert np.isnan(accuracy(source, collapsed, r))
    windows = view_windows(source, scene["head"])
    iou = silhouette_iou(source, reference_ribbons(collapsed, c, r), windows)
    assert iou["mean"] == 0.0 and set(iou) == {"front", "back", "left", "right", "top", "mean"}


def test_half_the_strands(scene):
    c, r, strands = C, R, scene["strands"]
    source = reference_ribbons(strands, c, r)
    half = strands.copy()
    drop = np.arange(len(strands)) % 2 == 1
    half[drop] = half[drop, :1]                      # collapsed at the root
    cov, with_hair, got = root_coverage(source, half, scene["roots"], c, r)
    assert got == (with_hair + 1) // 2 or got == with_hair // 2
    rays = crown_rays(scene["head"], c, r)
    ratio = ray_coverage(reference_ribbons(half, c, r), rays, c) / ray_coverage(source, rays, c)
    assert 0.3 < ratio < 0.9
    assert completeness(source, half, r) > completeness(source, strands, r)


def test_crown_rays_leave_out_the_face(scene):
    d, t0, t1 = crown_rays(scene["head"], C, R)
    polar = np.degrees(np.arccos(d[:, 1]))
    azimuth = np.degrees(np.arctan2(d[:, 0], d[:, 2]))
    assert (polar < 90).all() and not ((np.abs(azimuth) < 50) & (polar > 55)).any()
    np.testing.assert_allclose(t0, R - 0.05 * R, atol=0.02 * R)   # sphere head: 0.05 r below its surface
    np.testing.assert_allclose(t1, 2 * R)
    assert len(d) > 500


def test_silhouette_iou_of_overlapping_squares():
    def square(x0):
        v = np.array([[x0, 0, 0], [x0 + 1, 0, 0], [x0 + 1, 1, 0], [x0, 1, 0]], float)
        return trimesh.Trimesh(v, [[0, 1, 2], [0, 2, 3]], process=False)
    a, b = square(0.0), square(0.5)
    windows = {"front": view_window(np.array([[-0.5, -1, 0], [2.0, 1.5, 0]]), "front", 1.0)}
    assert silhouette_iou(a, b, windows)["front"] == pytest.approx(1 / 3, abs=0.02)


def test_views_are_right_handed_and_masks_fill():
    for name in ("front", "back", "left", "right", "top"):
        ax, ay, toward = VIEWS[name]
        np.testing.assert_allclose(np.cross(ax, ay), toward)
    v = np.array([[0.0, 0, 0], [1.0, 0, 0], [0, 1.0, 0]])
    m = mask_view("front", v, [[0, 1, 2]], (0.0, 0.0, 1.0), 100)
    assert m.shape == (100, 100) and m.mean() == pytest.approx(0.5, abs=0.03)
    assert not mask_view("left", v, [[0, 1, 2]], (-0.5, 0.0, 1.0), 100)[:, :45].any()   # edge-on: a line only
    img = render_meshes("front", [(v, [[0, 1, 2]], (200, 100, 50), False)], (0.0, 0.0, 1.0), 64)
    assert img.size == (64, 64) and np.asarray(img)[50, 10].tolist() != [250, 250, 250]


def test_defect_counts():
    # one flat quad, one folded (its two triangles face opposite ways)
    verts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0], [3, 0, 0], [2, 1, 0.5], [3, 1, -3]], float)
    cards = Cards(verts, np.array([[0, 1, 2, 3], [4, 5, 6, 7]]), np.zeros((8, 2)), np.zeros((8, 3)),
                  np.zeros(2, np.int64), np.zeros((1, 2)))
    np.testing.assert_array_equal(folded_quads(cards), [False, True])
    c, r = np.zeros(3), 1.0
    spike = np.array([[0, -0.2, 1.0], [0, 0.3, 1.2], [0, 0.6, 1.3]])       # root at polar ~ 101 deg, rises 0.8 r
    crown = np.array([[0, 1.0, 0.0], [0, 1.5, 0.0], [0, 2.0, 0.0]])        # at the crown top: not a spike
    hang = np.array([[0, -0.2, 1.0], [0, -0.5, 1.1], [0, -1.0, 1.1]])
    assert upward_spikes(np.stack([spike, crown, hang]), c, r) == (3, 1)
    scalp = Scalp(c, r)
    chord = np.array([[[-1.2, 0.5, 0], [0.0, 0.5, 0.0], [1.2, 0.5, 0]],   # segments cross the sphere
                      [[-1.2, 1.5, 0], [0.0, 1.5, 0.0], [1.2, 1.5, 0]]])  # above it
    assert through_head(chord, scalp, r)[:2] == (4, 2)


def test_command_line_on_synthetic_meshes(tmp_path, capsys):
    from artcg.extraction.synth import write_set

    paths = write_set(tmp_path / "meshes", 2, seed=3)
    out = tmp_path / "out"
    assert main([*paths, "--head", str(tmp_path / "meshes" / "head.obj"), "--config",
                 os.path.join(ROOT, "configs", "small.toml"), "--out", str(out), "--thumb", "64"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("fidelity: ")
    keys = dict(kv.split("=", 1) for kv in last[len("fidelity: "):].split())
    for k in ("root_coverage_mean", "crown_ratio_mean", "iou_mean", "completeness_mean", "accuracy_mean"):
        assert k in keys
    data = json.loads((out / "fidelity.json").read_text())
    assert len(data["styles"]) == 2 and 0 <= data["summary"]["iou_mean"] <= 1
    assert (out / "fidelity.png").stat().st_size > 1000


def test_command_line_with_a_model_makes_its_hair_by_the_generator(small_run, tmp_path, capsys):
    """--model: reconstruction, projection, plausibility and interpolation run, and every decode is the
    hair the generator (what `artcg generate --head` runs) makes at that latent point."""
    import shutil

    from artcg.runtime.source import Source
    from artcg.runtime.generator import Generator
    from artcg.geometry.scalp import reference_head
    from artcg.extraction.synth import write_set
    from benchmarks.fidelity import DECODED_REAL

    meshes = sorted(p for p in (small_run / "meshes").glob("*.obj") if p.name != "head.obj")[:2]
    unseen = shutil.copy(write_set(tmp_path / "other", 1, seed=5)[0], tmp_path / "unseen.obj")
    a, b = (p.stem for p in meshes)
    out = tmp_path / "out"
    assert main([*map(str, meshes), str(unseen), "--head", str(small_run / "head.obj"), "--model", str(small_run),
                 "--grid", "3", "--thumb", "48", "--interpolate", f"{a}:{b}", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "plausibility (3 x 3 grid" in text and f"interpolation {a}->{b}" in text
    mm = json.loads((out / "fidelity.json").read_text())["model_measures"]
    assert set(mm["reconstruction"]) == {a, b} and set(mm["projection"]) == {"unseen"}
    assert len(mm["plausibility"]["per_point"]) == 9 and (out / "interpolation.png").stat().st_size > 1000

    source = Source(small_run)
    gen = Generator(source, source.config, reference_head(str(small_run / "head.obj"), source.config))
    names = list(map(str, source.names))
    for name in (a, b):
        hair = gen.cards(source.training_latent[names.index(name)], min_likelihood=0.0)
        rec = mm["reconstruction"][name]
        assert rec["likelihood"] == pytest.approx(hair.likelihood, rel=1e-6)
        assert rec["real_strands"] == int(real_mask(hair.strands, gen.scalp.radius, DECODED_REAL).sum())
    for point in mm["plausibility"]["per_point"]:
        hair = gen.cards(point["latent"], min_likelihood=0.0)
        assert point["likelihood"] == pytest.approx(hair.likelihood, rel=1e-6)
        assert point["quads"] == len(hair.cards.quads)
        assert point["folded"] == int(folded_quads(hair.cards).sum())
    steps = mm["interpolation"][f"{a}->{b}"]
    ends = gen.cards(source.training_latent[names.index(b)], min_likelihood=0.0)
    assert steps["likelihood"][-1] == pytest.approx(ends.likelihood, rel=1e-6)
    assert steps["folded"][-1] == int(folded_quads(ends.cards).sum())


def test_source_surface_splits_quads():
    from artcg.geometry.mesh import HairMesh

    m = HairMesh(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]], float), np.array([[0, 1, 2, 3]]),
                 np.array([[1, 4, 2]]))
    s = source_surface(m)
    assert len(s.faces) == 3 and s.area == pytest.approx(1.5)
