import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree

import artcg
from artcg.dataset import load_dataset, save_dataset
from artcg.synth import load_truth, write_set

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
    """Mean distance (scalp radii) of real strand points to the ground-truth polylines, per mesh."""
    errs = []
    for i, name in enumerate(ds.names):
        truth = load_truth(folder / f"{name}.truth.npz")
        dense = np.concatenate([np.concatenate([np.linspace(a, b, 25) for a, b in zip(t[:-1], t[1:])]) for t in truth])
        pts = ds.strands[i][ds.real[i]].reshape(-1, 3)
        errs.append(cKDTree(dense).query(pts)[0].mean() / ds.scalp_radius)
    return np.array(errs)


@pytest.mark.parametrize("kind", ["plain", "tri", "split"])
def test_synthetic_strands_lie_on_ground_truth(synth_sets, kind):
    folder = synth_sets[kind]
    ds = artcg.extract([folder], head=folder / "head.obj")
    assert len(ds) == 4  # head.obj inside the input folder is not a hairstyle
    assert (truth_error(ds, folder) <= 0.01).all()
    assert (ds.coverage > 0.5).all()
    if kind == "tri":
        assert all(r["quads_recovered"] == r["quads"] for r in ds.reports)
    if kind == "split":
        assert sum(r["attached"] for r in ds.reports) > 0


def test_split_and_triangulated_sets_match_the_plain_one(synth_sets):
    plain = artcg.extract([synth_sets["plain"]], head=synth_sets["plain"] / "head.obj")
    tri = artcg.extract([synth_sets["tri"]], head=synth_sets["tri"] / "head.obj")
    assert np.array_equal(tri.real, plain.real)
    assert np.abs(tri.strands - plain.strands).max() < 1e-5
    # repair rejoins most cut cards exactly; where a floating piece hangs
    # nearer another card's root, selection can pick differently
    split = artcg.extract([synth_sets["split"]], head=synth_sets["split"] / "head.obj")
    same = np.abs(split.strands - plain.strands).max(axis=(2, 3)) < 1e-5
    assert same.mean() >= 0.9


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
    scalp = artcg.dataset.make_scalp(ds.config, head)
    real = ds.strands[ds.real]
    first, last = scalp.distance(real[:, 0]), scalp.distance(real[:, -1])
    assert (first < last).mean() >= 0.95
    assert (ds.coverage > 0).all()


def test_makehuman_retriangulated_gives_the_same_strands(makehuman, makehuman_ds, tmp_path):
    files, head = makehuman
    sys.path.insert(0, os.path.join(ROOT, "data_tools"))
    from retriangulate import main as retri
    retri([*files, "--out", str(tmp_path), "--seed", "0"])
    tri = artcg.extract([tmp_path], head=head)
    assert list(tri.names) == list(makehuman_ds.names)
    both = tri.real & makehuman_ds.real
    d = np.linalg.norm(tri.strands - makehuman_ds.strands, axis=-1)[both].mean()
    assert d / makehuman_ds.scalp_radius <= 0.01


# --- pass-over selection: roots under a cap-like sheet ---------------------------------

def test_pass_over_fills_roots_under_a_sheet():
    """A strip rooted at the front hairline and lying over the crown gives the crown roots its remainder."""
    from artcg.config import load_config
    from artcg.dataset import _generative_input
    from artcg.scalp import Scalp, root_grid

    cfg = load_config(os.path.join(ROOT, "configs", "small.toml"))
    scalp = Scalp([0.0, 0.0, 0.0], 1.0)
    roots = root_grid(scalp, cfg["roots"])
    # polar angle from +Y: from the forehead (+z side) over the crown to the back (-z side), on the y-z meridian
    polar = np.radians(np.linspace(100, -100, 60))   # signed: + toward the front
    strand = 1.02 * np.stack([np.zeros_like(polar), np.cos(polar), np.sin(polar)], 1)
    off = dict(cfg)
    off["selection"] = {**cfg["selection"], "pass_over": False}
    on = dict(cfg)
    on["selection"] = {**cfg["selection"], "pass_over": True}
    out_off, real_off = _generative_input([strand], off, scalp, roots)
    out_on, real_on = _generative_input([strand], on, scalp, roots)
    assert real_on.sum() > real_off.sum() + 10  # the roots under the strip, not only those near its root
    # every remainder is a piece of the strand, running toward its tip
    dense = np.concatenate([np.linspace(a, b, 20) for a, b in zip(strand[:-1], strand[1:])])
    assert cKDTree(dense).query(out_on[real_on].reshape(-1, 3))[0].max() < 1e-2
    angle = np.arctan2(out_on[real_on][..., 2], out_on[real_on][..., 1])  # signed polar angle along the strip
    assert (angle[:, -1] < angle[:, 0]).all()  # remainders run on toward the tip (the back)


def test_makehuman_pass_over_covers_the_caps(makehuman_ds, makehuman):
    files, head = makehuman
    from artcg.config import load_config
    cfg = load_config(overrides={"selection": {"pass_over": True}})
    ds = artcg.extract(files, cfg, head=head)
    assert not np.isnan(ds.strands).any()
    assert (ds.coverage >= makehuman_ds.coverage).all() and ds.coverage.mean() > 0.9
    # every strand, taken whole or as the rest of a strand passing over its root, starts on the head
    scalp = artcg.dataset.make_scalp(ds.config, head)
    first = scalp.distance(ds.strands[ds.real][:, 0]) / scalp.radius
    assert first.max() <= ds.config["repair"]["root_vicinity"] + 1e-6
