"""``--head`` is loaded by one helper (artcg.geometry.scalp.reference_head) that honours the config's mesh.up."""

import json
import shutil

import numpy as np
import pytest
import trimesh

from artcg.hosts import cli
from artcg.extraction import synth
from artcg.config import load_config
from artcg.extraction.dataset import synthetic_dataset
from artcg.model.hair_model import save_model
from artcg.geometry.scalp import reference_head
from artcg.model.training import train_model
from conftest import ROOT


def _z_up(vertices):
    """Y-up points written as a Z-up file: mesh.up = "z" maps (x, y, z) -> (x, z, -y), so (X, -Z, Y)."""
    v = np.asarray(vertices, np.float64)
    return np.column_stack([v[:, 0], -v[:, 2], v[:, 1]])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The same model twice: its config saying mesh.up = "y", and a copy saying "z"."""
    cfg = load_config(f"{ROOT}/configs/small.toml")
    cfg["train"].update(adam_iters=0, lbfgs_iters=60)
    ds, _ = synthetic_dataset(tmp_path_factory.mktemp("synth"), 6, 3, cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    base = tmp_path_factory.mktemp("runs")
    save_model(model, base / "y")
    shutil.copytree(base / "y", base / "z")
    meta = json.loads((base / "z" / "model.json").read_text())
    meta["config"]["mesh"]["up"] = "z"
    (base / "z" / "model.json").write_text(json.dumps(meta))
    head = synth.head_mesh()
    trimesh.Trimesh(head.vertices, head.faces, process=False).export(base / "head_y.obj")
    trimesh.Trimesh(_z_up(head.vertices), head.faces, process=False).export(base / "head_z.obj")
    return base


def test_reference_head_turns_a_z_up_head_y_up(runs):
    cfg = load_config(f"{ROOT}/configs/small.toml")
    y = reference_head(str(runs / "head_y.obj"), cfg)
    cfg["mesh"]["up"] = "z"
    z = reference_head(str(runs / "head_z.obj"), cfg)
    np.testing.assert_allclose(z.vertices, y.vertices, atol=1e-6)
    assert reference_head(None, cfg) is None


@pytest.mark.parametrize("verb", ["generate", "preview"])
def test_cli_verbs_honour_mesh_up_of_the_models_config(runs, tmp_path, verb):
    """A Z-up head under a Z-up config gives the hair a Y-up head gives under a Y-up one; the same
    Z-up head read as Y-up (the bug) would repair the hair against a head lying on its back."""
    def run(up, head):
        out = tmp_path / f"{verb}-{up}-{head}"
        if verb == "generate":
            args = ["generate", str(runs / up), "--latent", "0.3", "-0.2", "--out", f"{out}.obj",
                    "--strands", f"{out}.npz"]
        else:
            args = ["preview", str(runs / up), "--out", f"{out}.png", "--grid", "2", "--thumb", "64"]
        assert cli.main([*args, "--head", str(runs / f"head_{head}.obj")]) == 0
        return out

    y, z = run("y", "y"), run("z", "z")
    if verb == "generate":
        a, b = np.load(f"{y}.npz")["strands"], np.load(f"{z}.npz")["strands"]
        np.testing.assert_allclose(b, a, atol=1e-6)
        wrong = np.load(f"{run('y', 'z')}.npz")["strands"]  # a Z-up head taken as Y-up
        assert np.abs(wrong - a).max() > 1e-3
    else:
        from PIL import Image
        a, b = np.asarray(Image.open(f"{y}.png")), np.asarray(Image.open(f"{z}.png"))
        assert a.shape == b.shape and np.abs(a.astype(int) - b.astype(int)).max() <= 1
