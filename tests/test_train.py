"""train.py end to end, the model file, and bad input (errors, no half-written run directory)."""

import json
import os

import numpy as np
import pytest
from PIL import Image

import train
from artcg.config import load_config
from artcg.extraction.dataset import Dataset, load_dataset, save_dataset, synthetic_dataset
from artcg.model.evaluate import loo_groups
from artcg.model.gp import pca_init
from artcg.model.kernels import make_kernel
from artcg.model.hair_model import load_model, normalised_data, save_model
from artcg.model.training import build_gplvm, initial_state, train_model

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "configs", "small.toml")
FAST = ["--adam-iters", "30", "--lbfgs-iters", "150"]


@pytest.fixture(scope="session")
def small_set(tmp_path_factory):
    """8 synthetic hairstyles at the 2,700-value config: (Dataset, path)."""
    return synthetic_dataset(tmp_path_factory.mktemp("synth"), count=8, seed=3, config=load_config(SMALL))


def fast_config(**train):
    cfg = load_config(SMALL)
    cfg["train"].update(adam_iters=30, lbfgs_iters=150, **train)
    return cfg


def test_pca_start_sets_noise_and_signal_from_the_data(small_set):
    ds, _ = small_set
    t = load_config(SMALL)["train"]
    Y, _, _, _ = normalised_data(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, t)
    X0, noise, signal = initial_state(Y, t)
    _, residual, _ = pca_init(Y, t["latent_dim"])
    assert np.isclose(noise, min(residual, (t["noise_floor"] + t["noise_max"]) / 2))  # within train.noise_max
    assert np.isclose(noise + signal, 1.0)  # Y has unit mean square
    gp = build_gplvm(t, Y, X0, make_kernel("rbf+linear", 2), noise, signal)
    assert np.isclose(gp.noise.item(), noise)
    assert np.isclose(gp.kernel.diag(gp.X).mean().item(), signal)
    X0, fixed, none = initial_state(Y, {**t, "noise": 2e-4})
    assert fixed == 2e-4 and none is None
    _, capped, _ = initial_state(Y, {**t, "noise": 0.2})  # above train.noise_max: starts inside the bounds
    assert capped == pytest.approx((t["noise_floor"] + t["noise_max"]) / 2)


def test_restarts_keep_the_best_start(small_set):
    ds, _ = small_set
    cfg = fast_config(restarts=2)
    _, h = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    assert len(h["restart_losses"]) == 3 and h["final_loss"] == min(h["restart_losses"])
    assert h["adam_iters"] == (0 if h["start"] == 0 else 30)
    # "auto": one start for the GP-LVM, two (plain L-BFGS, Adam then L-BFGS) for the Bayesian model
    for model, starts in (("gplvm", 1), ("bayesian", 2)):
        cfg = fast_config(restarts="auto", model=model, inducing=4)
        _, h = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
        assert len(h["restart_losses"]) == starts


def test_manifold_markers_are_drawn_over_neighbouring_labels(small_set):
    import dataclasses

    import torch
    from artcg.model.plots import manifold_image
    ds, _ = small_set
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names,
                           fast_config(manifold_size=256))
    window = model.manifold
    assert window.size == 256
    # put style 0 just right of style 1's marker, where style 1's name (drawn after it) is written...
    with torch.no_grad():
        model.gplvm.X[0] = model.gplvm.X[1] + torch.tensor([12 * window.step, 0.0], dtype=torch.float64)
    img = manifold_image(model)
    # ...exactly on an inked pixel of that name (red, right of style 1's marker, not style 0's)
    rgb = np.asarray(img.convert("RGB")).astype(int)
    u1, v1 = window.to_pixel(model.X[1:2])[0]
    u0, v0 = window.to_pixel(model.X[:1])[0]
    ink = np.argwhere((rgb[..., 0] > rgb[..., 1] + 100) & ~(rgb == (220, 30, 30)).all(-1))
    ink = ink[(np.abs(ink[:, 0] - v1) < 12) & (ink[:, 1] > u1 + 6) & (ink[:, 1] < u1 + 60)
              & (np.hypot(ink[:, 0] - v0, ink[:, 1] - u0) > 4)]
    assert len(ink), "style 1's label was not found"
    v, u = ink[np.argmin(np.abs(ink[:, 1] - (u1 + 12)))]
    with torch.no_grad():
        model.gplvm.X[0] = torch.from_numpy(window.to_latent([[u + 0.5, v + 0.5]])[0])
    img = manifold_image(model)
    u0, v0 = np.floor(window.to_pixel(model.X[:1])[0]).astype(int)
    assert tuple(np.asarray(img.convert("RGB"))[v0, u0]) == (220, 30, 30)  # the marker, not the label
    # the same window at another size maps the same latent to the same place, scaled
    half = dataclasses.replace(window, size=128)
    np.testing.assert_allclose(half.to_pixel(model.X), window.to_pixel(model.X) / 2)
    np.testing.assert_allclose(window.to_latent(window.to_pixel(model.X)), model.X)


def test_train_writes_a_complete_run(small_set, tmp_path):
    ds, path = small_set
    out = tmp_path / "run"
    assert train.main(["--data", path, "--out", str(out), "--kernel", "rbf", *FAST]) == 0
    assert sorted(os.listdir(out)) == ["loss.png", "manifold.png", "metrics.json", "model.json", "model.npz"]
    m = json.loads((out / "metrics.json").read_text())
    assert np.isfinite(m["nll"]) and m["n"] == 8 and m["values"] == 2700
    assert m["phases"]["adam"]["iterations"] in (0, 30) and m["phases"]["lbfgs"]["iterations"] > 0
    assert len(m["loo"]["per_style"]) == 8 and np.isfinite(m["loo"]["mean_radii"])
    assert 0 <= m["train_reconstruction"]["mean_radii"] < m["loo"]["mean_radii"]
    model = load_model(out)
    strands, var, lik = model.predict(model.X)
    err = np.linalg.norm(strands - ds.strands, axis=-1).mean() / ds.scalp_radius
    assert err == pytest.approx(m["train_reconstruction"]["mean_radii"], rel=1e-6)
    assert (var >= 0).all() and ((lik > 0) & (lik <= 1)).all()
    img = Image.open(out / "manifold.png")
    assert img.size == (512, 512) and model.manifold.size == 512
    assert json.loads((out / "model.json").read_text())["manifold"] == model.manifold.as_dict()
    # brightness is the likelihood: next to each training point (its marker is red) the image is
    # brighter than the window's darkest corner region, and matches the likelihood there
    px = np.asarray(img.convert("L"), float)
    rgb = np.asarray(img.convert("RGB")).astype(int)
    grey = (rgb[..., 0] == rgb[..., 1]) & (rgb[..., 1] == rgb[..., 2])  # not a marker or a label
    for u, v in model.manifold.to_pixel(model.X):
        near = np.zeros_like(grey)
        near[max(0, int(v) - 12):int(v) + 13, max(0, int(u) - 12):int(u) + 13] = True
        assert px[near & grey].max() > np.percentile(px[grey], 5) + 40
    corner = model.manifold.to_latent([[0.5, 0.5]])
    assert px[0, 0] == pytest.approx(255 * model.predict(corner)[2][0], abs=1.0)


def test_model_file_round_trip(small_set, tmp_path):
    ds, _ = small_set
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names,
                           fast_config(kernel="matern52+linear"))
    save_model(model, tmp_path)
    again = load_model(tmp_path)
    z = np.random.default_rng(0).standard_normal((5, 2))
    for a, b in zip(model.predict(z), again.predict(z)):
        np.testing.assert_array_equal(a, b)
    assert again.names == list(ds.names) and again.shape == (90, 10)
    assert not any(f.endswith(".pkl") for f in os.listdir(tmp_path))
    with np.load(tmp_path / "model.npz", allow_pickle=False) as z:  # no object arrays
        assert all(z[k].dtype != object for k in z.files)


def test_projection_places_training_styles_near_their_latent_points(small_set):
    ds, _ = small_set
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, fast_config())
    latent, lik = model.project(ds.strands[:3])
    decoded = model.predict(latent)[0]
    at_x = model.predict(model.X[:3])[0]
    err_proj = np.linalg.norm(decoded - ds.strands[:3], axis=-1).mean()
    err_x = np.linalg.norm(at_x - ds.strands[:3], axis=-1).mean()
    # at most 0.001 scalp radii (far below what shows) beyond the style's own reconstruction error: the
    # objective weighs the likelihood and skips collapsed roots, so it may settle a hair's breadth away
    assert err_proj <= err_x + 1e-3 * ds.scalp_radius, (err_proj, err_x)
    assert ((lik > 0) & (lik <= 1)).all()


def test_scalp_mean_falls_back_onto_the_scalp(small_set):
    ds, _ = small_set
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names,
                           fast_config(mean="scalp", scalp_lift=0.05))
    far = model.predict(np.full((1, 2), 1e3))[0][0]  # (S, P, 3), far from every training point
    dist = np.linalg.norm(far - ds.scalp_center, axis=-1)
    np.testing.assert_allclose(dist, ds.scalp_radius * 1.05, rtol=1e-3)
    # the data mean: far away, the mean of the training features (in world points: the mean strands)
    for rep in ("world", "root_frame"):
        m, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names,
                           fast_config(representation=rep))
        far_data = m.predict(np.full((1, 2), 1e3))[0][0]
        mean_style = m.representation.decode(m.representation.encode(ds.strands).mean(0)[None])[0]
        np.testing.assert_allclose(far_data, mean_style, atol=1e-4)
        if rep == "world":
            np.testing.assert_allclose(far_data, ds.strands.mean(0), atol=1e-4)


def test_loo_groups_keep_mirrors_together():
    assert loo_groups(["a", "b", "a_mirror", "b_mirror", "c"]) == [[0, 2], [1, 3], [4]]


def _variant(ds, path, **changes):
    fields = {k: getattr(ds, k) for k in Dataset.__dataclass_fields__}
    fields.update(changes)
    save_dataset(path, Dataset(**fields))
    return str(path)


@pytest.mark.parametrize("case", ["too_few", "nan", "kernel", "config", "out_not_a_run"])
def test_bad_input_gives_a_clear_error_and_no_run_directory(case, small_set, tmp_path, capsys):
    ds, path = small_set
    out = tmp_path / "run"
    args = ["--data", path, "--out", str(out), *FAST]
    expect = {
        "too_few": "need at least 3",
        "nan": "NaN",
        "kernel": "unknown kernel 'gaussian'",
        "config": "extracted with another config",
        "out_not_a_run": "not a run directory",
    }[case]
    if case == "too_few":
        args[1] = _variant(ds, tmp_path / "two.npz", strands=ds.strands[:2], real=ds.real[:2], names=ds.names[:2],
                           coverage=ds.coverage[:2])
    elif case == "nan":
        bad = ds.strands.copy()
        bad[3, 5, 2, 1] = np.nan
        args[1] = _variant(ds, tmp_path / "nan.npz", strands=bad)
    elif case == "kernel":
        args += ["--kernel", "gaussian"]
    elif case == "config":
        args += ["--config", os.path.join(ROOT, "configs", "default.toml")]
    elif case == "out_not_a_run":
        out.mkdir()
        (out / "precious.txt").write_text("keep me")
    assert train.main(args) == 1
    err = capsys.readouterr().err
    assert expect in err, err
    if case == "out_not_a_run":
        assert (out / "precious.txt").read_text() == "keep me"
    else:
        assert not out.exists()
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p]


def test_rerun_replaces_a_previous_run(small_set, tmp_path):
    _, path = small_set
    out = tmp_path / "run"
    assert train.main(["--data", path, "--out", str(out), "--no-loo", *FAST]) == 0
    first = json.loads((out / "model.json").read_text())["kernel"]
    assert train.main(["--data", path, "--out", str(out), "--no-loo", "--kernel", "linear", *FAST]) == 0
    assert first == "rbf" and json.loads((out / "model.json").read_text())["kernel"] == "linear"
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_synthetic_default_data_is_cached(small_set, tmp_path_factory):
    ds, path = small_set
    again, path2 = synthetic_dataset(os.path.dirname(path), count=8, seed=3, config=load_config(SMALL))
    assert path2 == path
    np.testing.assert_array_equal(again.strands, load_dataset(path).strands)


def test_makehuman_trains_and_projects(makehuman, tmp_path):
    files, head = makehuman
    out = tmp_path / "mh"
    assert train.main(["--data", os.path.dirname(files[0]), "--head", head, "--out", str(out), "--no-loo"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["n"] == 8 and np.isfinite(m["nll"]) and not m["noise_at_floor"]
    model = load_model(out)
    assert sorted(model.names) == sorted(os.path.splitext(os.path.basename(f))[0] for f in files)
