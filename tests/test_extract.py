import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import flow_truth_error

import artcg
from artcg.extraction.dataset import load_dataset, save_dataset
from artcg.extraction.synth import KINDS, load_truth, truth_kind, write_set

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def synth_sets(tmp_path_factory):
    base = tmp_path_factory.mktemp("synth")
    sets = {}
    for kind, kw in [("plain", {}), ("tri", {"triangulate": True}), ("split", {"split_cards": True})]:
        write_set(base / kind, 4, seed=3, **kw)
        sets[kind] = base / kind
    return sets


def truth_error(ds, folder):
    """Per mesh: (mean distance of real strand points to the truth flow surface in scalp radii,
    fraction of segments running the truth's way)."""
    from artcg.geometry.mesh import load_mesh
    out = []
    for i, name in enumerate(ds.names):
        mesh = load_mesh(folder / f"{name}.obj")
        faces = mesh.quads if len(mesh.quads) else mesh.triangles
        out.append(flow_truth_error(ds.strands[i], ds.real[i], load_truth(folder / f"{name}.truth.npz"),
                                    mesh.vertices, faces, ds.scalp_radius))
    return np.array(out)


@pytest.mark.parametrize("kind", ["plain", "tri", "split"])
def test_synthetic_strands_follow_the_ground_truth(synth_sets, kind):
    folder = synth_sets[kind]
    ds = artcg.extract([folder], head=folder / "head.obj")
    assert len(ds) == 4  # head.obj inside the input folder is not a hairstyle
    err = truth_error(ds, folder)
    assert (err[:, 0] <= 0.01).all() and (err[:, 1] >= 0.99).all(), err
    assert (ds.coverage > 0.5).all()
    if kind == "tri":
        assert all(r["quads_recovered"] == r["quads"] for r in ds.reports)


@pytest.fixture(scope="module")
def construction_sets(tmp_path_factory):
    """Two styles of every construction (cards, shells, shells with cards, caps with a parting,
    sheets hanging from a parting, tubes, braids), plain, re-triangulated and with cut pieces."""
    base = tmp_path_factory.mktemp("kinds")
    for kind, kw in [("plain", {}), ("tri", {"triangulate": True}), ("split", {"split_cards": True})]:
        write_set(base / kind, 2 * len(KINDS), seed=5, kinds=KINDS, **kw)
    return base


def _tube_strands_along(strands, truth):
    """Fraction of strands whose root -> tip runs within 60 degrees of the root -> tip of the truth line
    nearest them (least mean distance)."""
    from scipy.spatial import cKDTree
    trees = [cKDTree(t) for t in truth]
    ok = []
    for s_ in strands:
        k = int(np.argmin([tree.query(s_)[0].mean() for tree in trees]))
        a, b = s_[-1] - s_[0], truth[k][-1] - truth[k][0]
        ok.append(a @ b > 0.5 * np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.mean(ok)) if ok else 1.0


@pytest.mark.parametrize("kind", ["plain", *(pytest.param(k, marks=pytest.mark.slow) for k in ("tri", "split"))])
def test_every_construction_follows_its_ground_truth(construction_sets, kind):
    """Strands lie within 0.01 r of the truth flow (a tube's: its centre line, or its wall where its side
    lines run) and >= 99 % of their segments run the truth's way, root -> tip, for every construction.

    A braid's side lines, resampled to P points, cut across its weave beside the centre line, so a chord's
    midpoint can lie nearest a part of the truth line that turns another way: for tubes and braids the way
    is judged per strand, root to tip against the root to tip of the truth line nearest it."""
    from artcg.geometry.mesh import load_mesh
    folder = construction_sets / kind
    ds = artcg.extract([folder], head=folder / "head.obj")
    assert len(ds) == 2 * len(KINDS)
    for i, name in enumerate(ds.names):
        path = folder / f"{name}.truth.npz"
        mesh = load_mesh(folder / f"{name}.obj")
        faces = mesh.quads if len(mesh.quads) else mesh.triangles
        # (a tube gives its centre line and lines along its wall: the truth is the centre lines and the surface)
        dist, along = flow_truth_error(ds.strands[i], ds.real[i], load_truth(path), mesh.vertices, faces,
                                       ds.scalp_radius)
        if truth_kind(path) in ("tube", "braid"):
            along = _tube_strands_along(ds.strands[i][ds.real[i]], load_truth(path))
        what = f"{name} ({truth_kind(path)}): distance {dist:.4f} r, along {along:.3f}"
        assert dist <= 0.01 and along >= 0.99, what
        assert ds.real[i].any(), what
        if truth_kind(path) in ("tube", "braid"):
            assert ds.reports[i]["tubes"] >= 1, what
    if kind == "tri":
        assert all(r["quads_recovered"] == r["quads"] for r in ds.reports)


@pytest.mark.slow
def test_constructions_triangulated_give_the_same_strands(construction_sets):
    plain = artcg.extract([construction_sets / "plain"], head=construction_sets / "plain" / "head.obj")
    tri = artcg.extract([construction_sets / "tri"], head=construction_sets / "tri" / "head.obj")
    both = plain.real & tri.real
    d = np.linalg.norm(plain.strands - tri.strands, axis=-1)[both].mean() / plain.scalp_radius
    assert d <= 0.01 and (plain.real == tri.real).mean() >= 0.99, d


def test_split_and_triangulated_sets_match_the_plain_one(synth_sets):
    plain = artcg.extract([synth_sets["plain"]], head=synth_sets["plain"] / "head.obj")
    tri = artcg.extract([synth_sets["tri"]], head=synth_sets["tri"] / "head.obj")
    assert np.array_equal(tri.real, plain.real)
    assert np.abs(tri.strands - plain.strands).max() < 1e-5
    # cut cards share their cut row, so the grid flows on across the cut as if whole
    split = artcg.extract([synth_sets["split"]], head=synth_sets["split"] / "head.obj")
    assert np.array_equal(split.real, plain.real)
    assert np.abs(split.strands - plain.strands).max() < 1e-5


def test_dataset_file_round_trip(synth_sets, tmp_path):
    ds = artcg.extract([synth_sets["plain"]], head=synth_sets["plain"] / "head.obj", mirror=True)
    assert len(ds) == 8 and ds.names[1].endswith("_mirror")
    path = tmp_path / "d.npz"
    save_dataset(path, ds)
    z = np.load(path, allow_pickle=False)
    assert z["strands"].dtype == np.float32 and z["strands"].shape == (8, 342, 10, 3)
    for key in ("roots", "names", "scalp_center", "scalp_radius", "coverage", "config"):
        assert key in z.files
    back = load_dataset(path)
    assert np.array_equal(back.strands, ds.strands.astype(np.float32))
    assert back.config == ds.config
    assert [f for f in os.listdir(tmp_path) if f.startswith(".tmp")] == []


def test_no_scalp_is_a_clear_error(synth_sets):
    with pytest.raises(ValueError, match="--head"):
        artcg.extract([synth_sets["plain"]])


def run_extract(*args):
    return subprocess.run([sys.executable, os.path.join(ROOT, "data_tools", "extract.py"), *map(str, args)],
                          capture_output=True, text=True, cwd=ROOT)


def test_cli_skips_bad_files_and_still_writes(synth_sets, tmp_path):
    bad = tmp_path / "junk.obj"
    bad.write_bytes(b"\x00\xff" * 100)
    out = tmp_path / "d.npz"
    res = run_extract(synth_sets["plain"], bad, tmp_path / "missing.obj", "--head",
                      synth_sets["plain"] / "head.obj", "--out", out, "--jobs", "2")
    assert res.returncode == 0, res.stderr
    assert "junk.obj" in res.stderr and "missing.obj" in res.stderr and "SKIPPED" in res.stderr
    assert "coverage" in res.stderr  # a summary line per mesh
    assert len(np.load(out)["names"]) == 4


def test_cli_fails_when_nothing_extracts(tmp_path):
    bad = tmp_path / "junk.obj"
    bad.write_text("v 0 0 0\n")
    out = tmp_path / "d.npz"
    head = tmp_path / "head.obj"
    head.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n")
    res = run_extract(bad, "--out", out, "--head", head, "--config", os.path.join(ROOT, "configs", "default.toml"))
    assert res.returncode != 0 and "junk.obj" in res.stderr and "nothing could be extracted" in res.stderr
    assert not out.exists()


# --- the 8 real MakeHuman hairstyles -------------------------------------------------

@pytest.fixture(scope="module")
def makehuman_ds(makehuman):
    files, head = makehuman
    return artcg.extract(files, head=head)


def test_makehuman_extracts_root_to_tip(makehuman_ds, makehuman):
    ds = makehuman_ds
    assert len(ds) == 8 and not np.isnan(ds.strands).any()
    _, head = makehuman
    scalp = artcg.geometry.scalp.make_scalp(ds.config, head)
    real = ds.strands[ds.real]
    # root -> tip along the flow: down from the crown, or out from the head
    first, last = scalp.flow_potential(real[:, 0]), scalp.flow_potential(real[:, -1])
    assert (first < last).mean() >= 0.97
    assert (ds.coverage > 0).all()


def test_makehuman_retriangulated_gives_the_same_strands(makehuman, makehuman_ds, tmp_path):
    files, head = makehuman
    sys.path.insert(0, os.path.join(ROOT, "data_tools"))
    from retriangulate import main as retri
    retri([*files, "--out", str(tmp_path), "--seed", "0"])
    tri = artcg.extract([tmp_path], head=head)
    assert list(tri.names) == list(makehuman_ds.names)
    for i, name in enumerate(tri.names):  # every style (fidelity.md: within 0.01 r of the quad original's)
        both = tri.real[i] & makehuman_ds.real[i]
        d = np.linalg.norm(tri.strands[i] - makehuman_ds.strands[i], axis=-1)[both].mean()
        assert d / makehuman_ds.scalp_radius <= 0.01, name


# --- pass-over selection: roots under a cap-like sheet ---------------------------------

def test_pass_over_fills_roots_under_a_sheet():
    """A strip rooted at the front hairline and lying over the crown gives the crown roots its remainder."""
    from artcg.config import load_config
    from artcg.extraction.dataset import _generative_input
    from artcg.geometry.scalp import Scalp, root_grid

    cfg = load_config(os.path.join(ROOT, "configs", "small.toml"))
    scalp = Scalp([0.0, 0.0, 0.0], 1.0)
    roots = root_grid(scalp, cfg["roots"])
    # polar angle from +Y: from the forehead (+z side) over the crown to the back (-z side), on the y-z meridian
    polar = np.radians(np.linspace(100, -100, 60))   # signed: + toward the front
    strand = 1.02 * np.stack([np.zeros_like(polar), np.cos(polar), np.sin(polar)], 1)
    off = load_config(os.path.join(ROOT, "configs", "small.toml"), {"selection": {"pass_over": False}})
    out_off, real_off, _ = _generative_input([strand], off, scalp, roots)
    out_on, real_on, counts = _generative_input([strand], cfg, scalp, roots)
    assert real_on.sum() > real_off.sum() + 10  # the roots under the strip, not only those near its root
    assert counts["passed_over"] == real_on.sum() - real_off.sum()
    # every remainder is a piece of the strand, running toward its tip
    dense = np.concatenate([np.linspace(a, b, 20) for a, b in zip(strand[:-1], strand[1:])])
    assert cKDTree(dense).query(out_on[real_on].reshape(-1, 3))[0].max() < 1e-2
    angle = np.arctan2(out_on[real_on][..., 2], out_on[real_on][..., 1])  # signed polar angle along the strip
    assert (angle[:, -1] < angle[:, 0]).all()  # remainders run on toward the tip (the back)


def test_guide_interpolation_follows_the_head():
    """A gap between guides gets a child strand built in its root's frame: it lies off the head
    like its guides, where averaging world positions would cut through the sphere."""
    from artcg.geometry.scalp import Scalp, root_frames
    from artcg.extraction.selection import interpolate_guides

    scalp = Scalp([0.0, 0.0, 0.0], 1.0)
    az = np.radians([-40.0, 0.0, 40.0])
    roots = np.stack([np.sin(az) * np.sin(1.2), np.full(3, np.cos(1.2)), np.cos(az) * np.sin(1.2)], 1)
    frames = root_frames(roots)
    # guides: each runs 0.8 down its own tangent, lifted 0.05 off the scalp
    local = np.stack([np.linspace(0, 0.8, 10), np.zeros(10), np.full(10, 0.05)], 1)
    strands = roots[:, None] + np.einsum("pi,gij->gpj", local, frames)
    real = np.array([True, False, True])
    out, real_out, filled = interpolate_guides(strands, real, roots, scalp, np.ones(3, bool), radius=2.0)
    assert list(filled) == [1] and real_out.all()
    assert np.allclose(out[1], strands[1], atol=1e-9)  # the child is its guides' shape in its own frame
    world_mean = strands[[0, 2]].mean(axis=0)
    assert (np.linalg.norm(world_mean, axis=1) < 1.0).any()  # what a world-space average does
    # no guide within the radius: nothing is invented
    _, _, none = interpolate_guides(strands, real, roots, scalp, np.ones(3, bool), radius=0.01)
    assert len(none) == 0


def test_makehuman_roots_under_hair_get_hair(makehuman_ds, makehuman):
    """Every root with source hair over it gets a real strand; roots with none stay collapsed."""
    from artcg.geometry.mesh import load_mesh
    from artcg.extraction.selection import hair_over
    files, head = makehuman
    ds = makehuman_ds
    scalp = artcg.geometry.scalp.make_scalp(ds.config, head)
    r, sel = scalp.radius, ds.config["selection"]
    for i, path in enumerate(files):
        mesh = load_mesh(path)
        surface = np.concatenate([mesh.vertices[np.unique(mesh.quads)], mesh.vertices[mesh.quads].mean(axis=1)])
        over = hair_over(ds.roots, scalp, surface, sel["vicinity"] * r, sel["over_height"] * r)
        assert ds.real[i][over].mean() >= 0.95, ds.names[i]
        assert not ds.real[i][~over].any(), ds.names[i]  # no hair invented over bald scalp
        rep = ds.reports[i]
        assert rep["interpolated"] + rep["streamlines"] + rep["selected"] + rep["passed_over"] == ds.real[i].sum()
