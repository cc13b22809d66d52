"""Bayesian GP-LVM: Psi statistics, gradients of the bound, fitting, and everything downstream."""

import json
import os

import numpy as np
import pytest
import torch

import train
from artcg.model.bgplvm import BayesianGPLVM, inducing_init, psi_linear, psi_quadrature, psi_rbf
from artcg.model.export import export
from artcg.model.gp import Posterior, fit, pca_latent
from artcg.model.kernels import make_kernel
from artcg.model.hair_model import load_model
from artcg.runtime.decoder import Runtime
from test_gplvm import toy_data

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_exact_psi_statistics_match_quadrature():
    rng = np.random.default_rng(3)
    mu = torch.tensor(rng.normal(size=(7, 2)))
    S = torch.tensor(rng.uniform(0.05, 0.6, (7, 2)))
    Z = torch.tensor(rng.normal(size=(4, 2)))
    with torch.no_grad():
        for kernel, exact in ((make_kernel("rbf", 2), psi_rbf), (make_kernel("linear", 2), psi_linear)):
            with torch.no_grad():
                kernel.raw_lengthscale.add_(0.3) if hasattr(kernel, "raw_lengthscale") else kernel.raw_variance.add_(0.2)
            a, b = exact(kernel, mu, S, Z), psi_quadrature(kernel, mu, S, Z, points=24)
            for x, y in zip(a, b):
                assert torch.allclose(x, y, rtol=1e-8, atol=1e-10), kernel.name


def test_psi_statistics_match_monte_carlo_for_quadrature_kernels():
    rng = np.random.default_rng(4)
    mu, S, Z = (torch.tensor(rng.normal(size=(3, 2))), torch.tensor(rng.uniform(0.1, 0.4, (3, 2))),
                torch.tensor(rng.normal(size=(4, 2))))
    k = make_kernel("matern52+bias", 2)
    with torch.no_grad():
        psi0, psi1, psi2 = psi_quadrature(k, mu, S, Z, points=16)
        x = mu[:, None] + torch.sqrt(S)[:, None] * torch.tensor(rng.normal(size=(3, 200000, 2)))
        kxz = k(x.reshape(-1, 2), Z).reshape(3, -1, 4)
        assert torch.allclose(psi1, kxz.mean(1), atol=3e-3)
        assert torch.allclose(psi2, torch.einsum("nsm,nsk->mk", kxz, kxz) / kxz.shape[1], atol=6e-3)


@pytest.mark.parametrize("spec", ["rbf", "linear", "matern52", "rbf+linear"])
def test_gradcheck_bound(spec):
    Y = toy_data(n=6, d=4)
    X = pca_latent(Y, 2)
    m = 2 if spec == "linear" else 3  # a linear K(Z, Z) has rank <= q
    model = BayesianGPLVM(Y, X, make_kernel(spec, 2), inducing_init(X, m), X_variance=0.2, noise=0.3)
    names = [n for n, _ in model.named_parameters()]
    values = tuple(p.detach().clone().requires_grad_(True) for _, p in model.named_parameters())
    assert torch.autograd.gradcheck(lambda *p: torch.func.functional_call(model, dict(zip(names, p)), ()),
                                    values, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_fit_raises_the_bound_and_predicts():
    Y = toy_data(n=14, d=60, noise=0.05)
    X = pca_latent(Y, 2)
    model = BayesianGPLVM(Y, X, make_kernel("rbf", 2), inducing_init(X, 8), X_variance=0.1, noise=0.3)
    start = model.bound().item()
    fit(model, adam_iters=50, lbfgs_iters=500)
    assert model.bound().item() > start
    post = Posterior(model)
    mean, var = post.predict(model.X.detach())
    assert ((mean.numpy() - Y) ** 2).mean() < 0.1 * (Y ** 2).mean()
    assert (model.X_variance > 0).all() and var.min() >= 0
    far_away = 10 * model.kernel.lengthscale.max().item() + model.X.abs().max().item()  # many lengthscales off
    far = post.predict(torch.full((1, 2), far_away, dtype=torch.float64))
    assert far[1].item() == pytest.approx(model.kernel.variance.item(), rel=1e-4)
    assert far[0].abs().max().item() < 1e-3 * np.abs(Y).max()  # back to the prior mean far from the data


@pytest.mark.slow
def test_bayesian_run_end_to_end(tmp_path):
    from artcg.config import load_config
    from artcg.extraction.dataset import synthetic_dataset
    ds, path = synthetic_dataset(tmp_path / "data", 7, 9, load_config(os.path.join(ROOT, "configs", "small.toml")))
    out = tmp_path / "run"
    assert train.main(["--data", path, "--out", str(out), "--model", "bayesian", "--inducing", "5",
                       "--adam-iters", "30", "--lbfgs-iters", "200"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["model"] == "bayesian" and np.isfinite(metrics["loo"]["mean_radii"])
    model = load_model(out)
    assert model.gplvm.Z.shape == (5, 2) and json.loads((out / "model.json").read_text())["model"] == "bayesian"
    report = export(model, out / "decoder.onnx")
    assert report["max_strand_error_radii"] <= 1e-4
    z = np.random.default_rng(0).normal(0, 1.5, (6, 2))
    s_onnx, v_onnx, l_onnx = Runtime(out / "decoder.onnx").decode(z)
    s_torch, v_torch, l_torch = model.predict(z)
    assert np.abs(s_onnx - s_torch).max() <= 1e-4 * model.scalp_radius
    np.testing.assert_allclose(l_onnx, l_torch, atol=1e-5)
    latent, lik = model.project(ds.strands[:2])
    assert latent.shape == (2, 2) and ((lik > 0) & (lik <= 1)).all()
