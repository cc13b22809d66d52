"""Projection (issue 30): the masked strand distance plus the likelihood prior, from several starts,
the same in the torch path (HairModel.project / gp.project) and the onnxruntime path (_project_onnx)."""

import numpy as np
import pytest
import torch

from conftest import small_decoder


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """(run dir with decoder.onnx and the model files, HairModel, Dataset): the 6-style seed-2 model."""
    from artcg.model.hair_model import save_model

    run, model, ds = small_decoder(tmp_path_factory, 6, 2)
    save_model(model, run)
    return run, model, ds


def masked(model, decoded, given):
    """The projection's distance (scalp radii^2) of decoded strands (B, S, P, 3) to ``given`` (S, P, 3)."""
    from artcg.model.gp import masked_distance
    from artcg.model.hair_model import real_roots

    return masked_distance(np.asarray(decoded), np.asarray(given), real_roots(given[None], model.scalp_radius)[0],
                           model.scalp_radius)


def test_runtime_uses_the_same_constants_and_starts():
    from artcg.model import gp, projection
    from artcg.runtime import source

    # one implementation (numpy only, so the runtime needs no torch), used by both projections
    assert source.start_candidates is gp.start_candidates is projection.start_candidates
    assert source.masked_distance is gp.masked_distance and source.STARTS == gp.STARTS
    X = np.random.default_rng(0).standard_normal((7, 2))
    dist = np.random.default_rng(1).random(7)
    a = projection.start_candidates(X, dist)
    assert a.shape == (4 + 6 + 25, 2)
    assert np.array_equal(a[:4], X[np.argsort(dist)[:4]])  # the nearest first


def test_masked_distance_ignores_collapsed_roots():
    from artcg.model.gp import masked_distance

    given = np.zeros((3, 2, 3))
    given[0, 1] = [0, 1, 0]
    decoded = given.copy()[None]
    decoded[0, 1, 1] = [0, 5, 0]   # hair where the given root is bald: not counted
    real = np.array([True, False, False])
    assert masked_distance(decoded, given, real)[0] == 0.0
    decoded[0, 0, 1] = [0, 2, 0]   # a real root one unit off at one of its two points
    assert masked_distance(decoded, given, real, unit=2.0)[0] == pytest.approx(0.5 / 4)
    t = masked_distance(torch.from_numpy(decoded), torch.from_numpy(given), torch.from_numpy(real), 2.0)
    assert t.item() == pytest.approx(0.5 / 4)


def test_training_style_projects_onto_its_own_latent(small):
    _, model, ds = small
    X = model.X
    latent, lik = model.project(ds.strands[:3])
    spread = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(spread, np.inf)
    assert np.linalg.norm(latent - X[:3], axis=1).max() < 0.05 * spread.min()
    assert lik.min() > 0.9


def test_style_with_bald_roots_projects_onto_itself(small):
    """Roots the given mesh does not cover (collapsed strands) pull nothing: a training style with half
    its real roots made bald still projects onto its own latent, while the decoded style there does
    not match it on those roots at all."""
    _, model, ds = small
    k = 1
    style = np.array(ds.strands[k], np.float64)
    real = np.flatnonzero(np.linalg.norm(np.diff(style, axis=1), axis=-1).sum(-1) > 0)
    bald = real[::2]
    style[bald] = style[bald, :1]                          # collapsed at the root
    latent, _ = model.project(style[None])
    X = model.X
    spread = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(spread, np.inf)
    assert np.linalg.norm(latent[0] - X[k]) < 0.05 * spread.min()
    decoded = model.predict(latent)[0]
    assert masked(model, decoded, style)[0] < 1e-3
    # the distance over every root sees the bald ones
    assert np.linalg.norm(decoded[0][bald] - style[bald], axis=-1).mean() > 0.05 * model.scalp_radius


def test_left_out_style_projects_at_least_as_close_as_the_nearest(small):
    """A synthetic style left out of training: its projection is at least as close to it (the masked
    distance) as every training style's reconstruction, the nearest by strands included."""
    from artcg.model.training import train_model

    _, model, ds = small
    out = 3
    keep = [i for i in range(len(ds.names)) if i != out]
    sub, _ = train_model(ds.strands[keep], ds.roots, ds.scalp_center, ds.scalp_radius,
                         [ds.names[i] for i in keep], model.config)
    given = np.asarray(ds.strands[out], np.float64)
    latent, _ = sub.project(given[None])
    projected = masked(sub, sub.predict(latent)[0], given)[0]
    recon = masked(sub, sub.predict(sub.X)[0], given)
    full = np.linalg.norm(np.asarray(ds.strands[keep]) - given, axis=-1).mean(axis=(1, 2))
    assert projected <= recon.min() + 1e-9
    assert projected <= recon[int(np.argmin(full))] + 1e-9   # the nearest by strands
    # a larger likelihood weight keeps it closer to the training styles
    _, lik0 = sub.project(given[None], likelihood_weight=0.0)
    _, lik1 = sub.project(given[None], likelihood_weight=1.0)
    assert lik1[0] >= lik0[0] - 1e-9


def test_onnx_path_projects_like_the_torch_path(small):
    """_project_onnx (onnxruntime, Nelder-Mead) minimises the same objective from the same starts."""
    from artcg.runtime.source import Source, _project_onnx

    run, model, ds = small
    onnx, torch_source = Source(run / "decoder.onnx"), Source(run)
    style = np.array(ds.strands[2], np.float64)
    z_onnx, lik_onnx = onnx.project(style[None])
    z_torch, lik_torch = torch_source.project(style[None])
    X = model.X
    spread = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(spread, np.inf)
    assert np.linalg.norm(z_onnx - z_torch) < 0.05 * spread.min()
    assert lik_onnx[0] == pytest.approx(lik_torch[0], abs=0.02)
    # on a left-out-like target (a blend of two styles, bald where either is): the objectives agree
    blend = 0.5 * (np.asarray(ds.strands[0]) + np.asarray(ds.strands[4]))
    z1, _ = _project_onnx(onnx, blend[None])
    z2, _ = torch_source.project(blend[None])
    d1, d2 = (masked(model, model.predict(z)[0], blend)[0] for z in (z1, z2))
    assert d1 == pytest.approx(d2, rel=0.05, abs=1e-4)
