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


def test_left_out_style_looks_at_least_as_close_as_every_training_style(small):
    """A synthetic style left out of training: its projection's silhouette (the one the projection
    chooses by) is at least as close to it as every training style's reconstruction, the nearest by
    strands included, and the distance objective still finds a point at least as close by strands."""
    from artcg.model.gp import project
    from artcg.model.projection import Silhouette
    from artcg.model.training import train_model

    _, model, ds = small
    out = 3
    keep = [i for i in range(len(ds.names)) if i != out]
    sub, _ = train_model(ds.strands[keep], ds.roots, ds.scalp_center, ds.scalp_radius,
                         [ds.names[i] for i in keep], model.config)
    given = np.asarray(ds.strands[out], np.float64)
    latent, _ = sub.project(given[None])
    sil = Silhouette(given, sub.scalp_center, sub.scalp_radius)
    chosen = sil.iou(sub.predict(latent)[0])[0]
    recon = sil.iou(sub.predict(sub.X)[0])
    assert chosen >= recon.max() - 1e-9
    full = np.linalg.norm(np.asarray(ds.strands[keep]) - given, axis=-1).mean(axis=(1, 2))
    assert chosen >= recon[int(np.argmin(full))]      # the nearest by strands
    # the distance optima the choice starts from: at least as close by strands as every training style
    mean = torch.from_numpy(sub.mean)
    best = project(sub.posterior, sub.normalise(given[None]), sub.X, sub.gplvm.Y.numpy(),
                   output=lambda f: sub._features_to_strands(mean + sub.scale * f) / sub.scale,
                   real=np.linalg.norm(np.diff(given, axis=1), axis=-1).sum(-1)[None] > 0,
                   unit=sub.scalp_radius / sub.scale)
    assert masked(sub, sub.predict(best)[0], given)[0] <= masked(sub, sub.predict(sub.X)[0], given).min() + 1e-9


def _hair(height, center=(0.0, 0.0, 0.0), n=40):
    """(n, 5, 3) strands hanging from a ring of roots on the unit sphere, ``height`` long, straight down."""
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    roots = np.stack([np.cos(a) * 0.8, np.full(n, 0.6), np.sin(a) * 0.8], -1) + np.asarray(center)
    return roots[:, None] - np.linspace(0, height, 5)[None, :, None] * np.array([0.0, 1.0, 0.0])


def test_choice_takes_the_best_silhouette_above_the_likelihood_floor():
    """choose() keeps the candidate that looks like the given hair, wherever it is listed, never one
    below MIN_LIKELIHOOD, and its local search only ever improves on it."""
    from artcg.model import projection

    styles = {0.0: _hair(0.5), 1.0: _hair(1.5), 2.0: _hair(3.0), 3.0: _hair(1.5)}
    likelihood = {0.0: 1.0, 1.0: 0.9, 2.0: 1.0, 3.0: 0.2}

    def decode(z):  # latent (B, 1): a piecewise-constant decoder over four styles
        keys = [min(styles, key=lambda k: abs(k - float(x[0]))) for x in np.atleast_2d(z)]
        return np.stack([styles[k] for k in keys]), np.array([likelihood[k] for k in keys])
    cand = np.array([[0.0], [2.0], [1.0], [3.0]])
    target = _hair(1.5)
    z = projection.choose(decode, cand, target, np.zeros(3), 1.0, step=0.3)
    assert decode(z[None])[1][0] >= projection.MIN_LIKELIHOOD
    assert abs(z[0] - 1.0) < 0.5          # the 1.5-long style (3.0 looks the same but is unlikely)
    sil = projection.Silhouette(target, np.zeros(3), 1.0)
    assert sil.iou(decode(z[None])[0])[0] == pytest.approx(1.0)
    assert sil.iou(decode(np.array([[0.0]]))[0])[0] < 0.9
    # with only the unlikely look-alike and a worse likely one, the likely one wins
    z = projection.choose(decode, np.array([[3.0], [2.0]]), target, np.zeros(3), 1.0, step=0.3, evaluations=0)
    assert z[0] == 2.0


def test_silhouette_of_a_mesh_target():
    """With the given hair's mesh, the silhouette is the mesh's: its own ribbons score ~1, a shorter
    style less."""
    from artcg.geometry.render import ribbon_arrays
    from artcg.model.projection import Silhouette

    target = _hair(1.5)
    v, f, _ = ribbon_arrays(target, np.zeros(3), 1.0)
    sil = Silhouette(target, np.zeros(3), 1.0, mesh=(v, f))
    assert sil.iou(target[None])[0] > 0.97
    assert sil.iou(_hair(0.5)[None])[0] < 0.6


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
