"""Generation end to end: the artcg command (generate, preview, project), rendering, round trip."""

import json
import os

import numpy as np
import pytest
from scipy.spatial import cKDTree
from PIL import Image

from artcg.hosts import cli
from artcg.config import generative_part, load_config
from artcg.extraction.dataset import extract, synthetic_dataset
from artcg.model.export import export
from artcg.extraction.synth import VERSION
from artcg.runtime.source import Source
from artcg.runtime.generator import Generator, LikelihoodError
from artcg.model.hair_model import save_model
from artcg.model.training import train_model
from artcg.geometry.render import BACKGROUND, render

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A small model on 8 synthetic styles (default 342-root config), its run dir, ONNX and meshes."""
    cfg = load_config(os.path.join(ROOT, "configs", "default.toml"))
    cfg["train"].update(adam_iters=30, lbfgs_iters=200)
    data = tmp_path_factory.mktemp("synth")
    ds, _ = synthetic_dataset(data, 8, 21, cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    run = tmp_path_factory.mktemp("run")
    save_model(model, run)
    export(model, run / "decoder.onnx")
    meshes = data / f"synth{VERSION}-8-s21"
    return {"run": run, "onnx": run / "decoder.onnx", "model": model, "ds": ds, "meshes": meshes,
            "head": meshes / "head.obj"}


def test_generate_from_run_dir_and_onnx_agree(trained, tmp_path, capsys):
    z = trained["model"].X[2]
    a, b = tmp_path / "a.glb", tmp_path / "b.obj"
    assert cli.main(["generate", str(trained["run"]), "--latent", *map(str, z), "--out", str(a)]) == 0
    out = capsys.readouterr().out
    assert "likelihood" in out and "cards" in out and a.stat().st_size > 0
    assert cli.main(["generate", str(trained["onnx"]), "--latent", *map(str, z), "--out", str(b),
                     "--head", str(trained["head"]), "--crossed", "--segments", "5"]) == 0
    sa = Generator(Source(trained["run"])).cards(z)
    sb = Generator.from_file(trained["onnx"]).cards(z)
    assert np.abs(sa.strands - sb.strands).max() < 1e-4 * trained["ds"].scalp_radius
    assert sa.repair["inside_after"] == 0.0
    assert len(np.unique(sa.cards.strand)) > 100


def test_min_likelihood_refuses_far_latents(trained, tmp_path, capsys):
    far_z, near_z = np.array([40.0, -40.0]), trained["model"].X[0]
    gen = Generator(Source(trained["run"]))
    far = gen.cards(far_z).likelihood
    near = gen.cards(near_z).likelihood
    assert near > far + 0.1  # a training point is more certain than a point 40 units away
    limit = 0.5 * (near + far)
    out = tmp_path / "far.glb"
    assert cli.main(["generate", str(trained["onnx"]), "--latent", "40", "-40", "--out", str(out),
                     "--min-likelihood", f"{limit:.6f}"]) == 1
    assert "likelihood" in capsys.readouterr().err and not out.exists()
    with pytest.raises(LikelihoodError, match="outside what the model learned"):
        gen.cards(far_z, min_likelihood=limit)
    assert gen.cards(near_z, min_likelihood=limit).likelihood >= limit


def test_generate_rejects_a_wrong_latent(trained, tmp_path, capsys):
    assert cli.main(["generate", str(trained["run"]), "--latent", "1", "2", "3", "--out",
                     str(tmp_path / "x.glb")]) == 1
    assert "2-D latent space" in capsys.readouterr().err
    assert cli.main(["generate", str(tmp_path / "nothing"), "--latent", "0", "0", "--out",
                     str(tmp_path / "x.glb")]) == 1
    assert "no such run directory or decoder file" in capsys.readouterr().err


@pytest.mark.parametrize("at", ["grid", "peaks"])
def test_preview_sheet(trained, tmp_path, at):
    out = tmp_path / f"{at}.png"
    assert cli.main(["preview", str(trained["onnx"]), "--out", str(out), "--grid", "3", "--thumb", "96",
                     "--at", at]) == 0
    img = Image.open(out)
    assert img.size == (512 + 3 * 2 * 96, 512)
    thumbs = np.asarray(img.convert("RGB"))[:, 512:]
    assert (np.abs(thumbs.astype(int) - BACKGROUND).sum(-1) > 60).mean() > 0.02  # something was drawn


def test_project_recovers_training_styles(trained, capsys):
    model = trained["model"]
    mesh = trained["meshes"] / f"{model.names[4]}.obj"
    assert cli.main(["project", str(trained["run"]), str(mesh), "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    spread = np.ptp(model.X, axis=0).max()
    assert np.linalg.norm(np.array(res["latent"]) - model.X[4]) < 0.1 * spread
    assert 0 < res["likelihood"] <= 1
    assert cli.main(["project", str(trained["onnx"]), str(mesh), "--json"]) == 0
    res_onnx = json.loads(capsys.readouterr().out)
    assert np.linalg.norm(np.array(res_onnx["latent"]) - np.array(res["latent"])) < 0.05 * spread


def test_round_trip_generate_then_extract(trained, tmp_path):
    """Cards written as OBJ and extracted again give back the decoded strands.

    Each strand the extractor finds (a card's lengthwise edge loops) lies within half
    a card width plus 1 % of the scalp radius of the decoded strand it came from,
    on average, and every card is found. Through the selection operator the roots
    mostly get their own strand back (median), though crowded crown cards can
    hand a root its neighbour's strand.
    """
    from artcg.geometry.loops import pivotal_strands
    from artcg.geometry.mesh import load_mesh
    from artcg.geometry.scalp import Scalp
    from artcg.geometry.strands import repair, resample

    source = Source(trained["run"])
    r, cfg = source.scalp_radius, source.config
    # the guides' cards alone: the base cap under them is a sheet of hair too, and would be extracted as one;
    # children and under-layer cards are more hair between and under the guides', not strands of their own
    from artcg.geometry.children import has_hair

    layers = {name: {"density": 0.0, "guides": name == "main"} for name in cfg["cards"]["layers"]}
    gen = Generator(source, {**cfg, "cards": {**cfg["cards"], "cap": False, "tuck": 0.0, "layers": layers}})
    hair = gen.cards(trained["model"].X[1])
    # (a card's strand index counts the cards; with one card per guide that has hair, guide k is the k-th real)
    hair.cards.strand = np.flatnonzero(has_hair(hair.strands, r, cfg["repair"]["min_length"]))[hair.cards.strand]
    path = tmp_path / "hair.obj"
    gen.write(hair, path)
    tol = 0.5 * cfg["cards"]["width"] * r + 0.01 * r

    mesh = load_mesh(path)
    scalp = Scalp(source.scalp_center, r)
    rep = cfg["repair"]
    found = pivotal_strands(mesh.vertices, mesh.quads, scalp)
    found = repair(found, scalp.distance, rep["root_vicinity"] * r, rep["attach_vicinity"] * r, rep["min_length"] * r)
    decoded = hair.strands[np.unique(hair.cards.strand)]
    # an extracted strand may be a piece of its card (cut where it turns back up the head),
    # so strands are compared as point sets: each extracted point to the decoded polylines
    fine = np.concatenate([resample(s_, 60) for s_ in decoded])
    tree = cKDTree(fine)
    near = [tree.query(resample(f, 20)) for f in found]
    per_strand = np.array([d_.mean() for d_, _ in near])
    assert len(found) >= len(decoded)
    assert per_strand.mean() <= tol, (per_strand.mean() / r, tol / r)
    # no rooted card lost: every decoded strand that starts on the head (within the repair
    # operator's root vicinity; a card hanging in the air is discarded as floating) lies
    # along extracted hair (duplicate strands give coincident cards, read as one)
    rooted = scalp.distance(decoded[:, 0]) <= rep["root_vicinity"] * r
    assert rooted.mean() > 0.5
    found_pts = cKDTree(np.concatenate([resample(f, 20) for f in found]))
    lost = np.array([found_pts.query(resample(s_, 20))[0].mean() for s_ in decoded[rooted]])
    assert (lost <= tol).all(), lost.max() / r

    sel = load_config(overrides=generative_part(cfg))
    sel["scalp"]["center"], sel["scalp"]["radius"] = source.scalp_center.tolist(), r
    ds = extract([path], sel)
    carded = np.zeros(len(hair.strands), bool)
    carded[np.unique(hair.cards.strand)] = True
    assert (ds.real[0] == carded).mean() > 0.95
    both = carded & ds.real[0]
    per_root = np.linalg.norm(ds.strands[0][both] - hair.strands[both], axis=-1).mean(-1)
    assert np.median(per_root) <= tol


def test_render_depth_sorts_hair_and_head():
    c, r = np.array([0.0, 0.0, 0.0]), 1.0
    # two vertical strands crossing the head's middle: one behind it (z < 0), one in front (x offset)
    behind = np.stack([np.full(10, -0.3), np.linspace(0.5, -0.5, 10), np.full(10, -1.5)], 1)
    front = np.stack([np.full(10, 0.3), np.linspace(0.5, -0.5, 10), np.full(10, 1.5)], 1)
    window = {"front": (-2.0, -2.0, 4.0)}
    img = np.asarray(render(c, r, strands=np.stack([behind, front]), size=200, views=("front",), windows=window))
    bare = np.asarray(render(c, r, strands=np.zeros((1, 2, 3)) + [0, 5, 0], size=200, views=("front",),
                             windows=window))
    px = lambda a, x, y: a[int(100 - y * 50), int(100 + x * 50)]  # noqa: E731
    assert tuple(px(img, -0.3, 0.0)) == tuple(px(bare, -0.3, 0.0))      # hidden behind the head
    assert tuple(px(img, 0.3, 0.0)) != tuple(px(bare, 0.3, 0.0))        # drawn over it
    head = bare[70:130, 70:130].reshape(-1, 3).astype(int)
    assert len(np.unique(head, axis=0)) > 10 and (head[:, 0] > head[:, 2]).all()  # Lambert-shaded skin
    side = render(c, r, strands=np.stack([behind, front]), size=100)
    assert side.size == (200, 100)