"""GP-LVM maths: kernels, objective gradients, PCA equivalence, jitter, prediction, projection."""

import numpy as np
import pytest
import torch

from artcg.model.gp import GPLVMError, Posterior, fit, jitchol, pca_init, pca_latent, project
from artcg.model.gplvm import GPLVM
from artcg.model.kernels import KERNELS, Positive, Sum, make_kernel, scale_variances, sq_dist

ALL_KERNELS = list(KERNELS) + ["rbf+linear", "matern52+bias+white"]


def toy_data(n=12, d=40, q=2, seed=0, noise=0.05):
    rng = np.random.default_rng(seed)
    Z = rng.standard_normal((n, q)) * np.array([3.0, 1.5, 0.5][:q])
    W = rng.standard_normal((q, d))
    Y = np.tanh(Z) @ W + noise * rng.standard_normal((n, d))
    Y -= Y.mean(0)
    return Y / Y.std()


@pytest.mark.parametrize("spec", ALL_KERNELS)
@pytest.mark.parametrize("prior", [False, True])
def test_gradcheck_objective(spec, prior):
    Y = toy_data(n=6, d=5)
    gp = GPLVM(Y, pca_latent(Y, 2) + 0.01, make_kernel(spec, 2), noise=0.2, prior=prior)
    names = [name for name, _ in gp.named_parameters()]
    values = tuple(p.detach().clone().requires_grad_(True) for _, p in gp.named_parameters())

    def objective(*params):
        return torch.func.functional_call(gp, dict(zip(names, params)), ())

    assert torch.autograd.gradcheck(objective, values, eps=1e-6, atol=1e-5, rtol=1e-4)


def test_kernels_are_positive_semidefinite_and_symmetric():
    x = torch.randn(15, 3, dtype=torch.float64)
    for spec in ALL_KERNELS:
        K = make_kernel(spec, 3)(x, x).detach()
        assert torch.allclose(K, K.T), spec
        assert torch.linalg.eigvalsh(K).min() > -1e-9, spec
        assert torch.allclose(K.diagonal(), make_kernel(spec, 3).diag(x).detach()), spec


def test_sq_dist_matches_cdist_and_white_is_zero_between_points():
    a, b = torch.randn(7, 2, dtype=torch.float64), torch.randn(5, 2, dtype=torch.float64)
    assert torch.allclose(sq_dist(a, b), torch.cdist(a, b) ** 2, atol=1e-12)
    assert (sq_dist(a, a, zero_diagonal=True).diagonal() == 0).all()
    white = make_kernel("white", 2)
    assert (white(a, b) == 0).all() and (white(a, a).diagonal() > 0).all()


def test_make_kernel_errors_and_sums():
    with pytest.raises(ValueError, match="unknown kernel 'gauss'"):
        make_kernel("rbf+gauss", 2)
    k = make_kernel("rbf+linear+bias", 2)
    assert isinstance(k, Sum) and [p.name for p in k.parts] == ["rbf", "linear", "bias"]
    assert make_kernel("rbf", 3).raw_lengthscale.shape == (3,)
    assert make_kernel("rbf", 3, ard=False).raw_lengthscale.shape == (1,)


def test_positive_transform_round_trip():
    pos = Positive(1e-3)
    v = torch.tensor([1e-3 + 1e-9, 0.5, 30.0, 1e4], dtype=torch.float64)
    assert torch.allclose(pos(pos.inverse(v)), v, rtol=1e-6)
    with pytest.raises(ValueError, match="floor"):
        pos.inverse(1e-4)


def test_linear_kernel_recovers_pca_subspace():
    # section 2.4.1: with a linear kernel the maximum-likelihood X spans Y's principal subspace
    rng = np.random.default_rng(1)
    n, d = 20, 60
    Y = (rng.standard_normal((n, 2)) * [4.0, 2.0]) @ rng.standard_normal((2, d)) + 0.3 * rng.standard_normal((n, d))
    Y -= Y.mean(0)
    gp = GPLVM(Y, rng.standard_normal((n, 2)), make_kernel("linear", 2), noise=0.5)  # random, not PCA, start
    fit(gp, adam_iters=200, adam_lr=0.05, lbfgs_iters=1000)
    U = np.linalg.svd(Y, full_matrices=False)[0][:, :2]
    Q = np.linalg.qr(gp.X.detach().numpy())[0]
    cosines = np.linalg.svd(U.T @ Q)[1]  # cosines of the principal angles
    assert cosines.min() > 0.999


def test_fit_lowers_objective_and_reports_phases():
    Y = toy_data()
    gp = GPLVM(Y, pca_latent(Y, 2), make_kernel("rbf", 2), noise=0.3)
    start = gp.loss().item()
    h = fit(gp, adam_iters=20, lbfgs_iters=100)
    assert h["final_loss"] < start
    assert h["adam_iters"] == 20 and 0 < h["lbfgs_iters"] <= 100 and h["lbfgs_evals"] >= h["lbfgs_iters"]
    assert len(h["losses"]) == 20 + h["lbfgs_evals"] + 1


def test_jitchol_escalates_then_fails_clearly():
    v = torch.randn(6, 1, dtype=torch.float64)
    K = v @ v.T  # rank 1: not positive definite
    L, jitter = jitchol(K)
    assert jitter > 0 and torch.allclose(L @ L.T, K + jitter * torch.eye(6, dtype=torch.float64))
    with pytest.raises(GPLVMError, match="not positive definite even with jitter"):
        jitchol(-torch.eye(4, dtype=torch.float64))
    with pytest.raises(GPLVMError, match="non-finite"):
        jitchol(torch.full((3, 3), float("nan"), dtype=torch.float64))


def test_pca_latent_is_deterministic_unit_variance():
    Y = toy_data()
    X = pca_latent(Y, 2)
    assert np.allclose(X.std(0), 1.0) and np.allclose(X, pca_latent(Y.copy(), 2))


def test_pca_init_matches_the_svd_and_splits_the_variance():
    Y = toy_data(n=15, d=60, q=3) + 0.3  # an offset: the mean square is more than the centred variance
    X, residual, signal = pca_init(Y, 2)
    U, S, _ = np.linalg.svd(Y - Y.mean(0), full_matrices=False)
    scores = U[:, :2] * S[:2]
    ref = scores / scores.std(0)
    assert np.allclose(np.abs(X), np.abs(ref), atol=1e-8)  # same components, up to sign
    assert np.isclose(residual, (S[2:] ** 2).sum() / Y.size)
    assert np.isclose(residual + signal, (Y ** 2).mean())


@pytest.mark.parametrize("spec", ALL_KERNELS)
def test_scale_variances_scales_the_covariance(spec):
    x = torch.as_tensor(np.random.default_rng(1).standard_normal((6, 2)))
    k = make_kernel(spec, 2)
    before = k(x, x).detach()
    scale_variances(k, 2.5)
    assert torch.allclose(k(x, x).detach(), 2.5 * before)


def test_posterior_interpolates_and_projection_finds_training_points():
    Y = toy_data(noise=0.01)
    gp = GPLVM(Y, pca_latent(Y, 2), make_kernel("rbf", 2), noise=0.1, noise_floor=1e-4)
    fit(gp, adam_iters=50, lbfgs_iters=300)
    post = Posterior(gp)
    mean, var = post.predict(gp.X.detach())
    resid = ((mean.numpy() - Y) ** 2).mean() / (Y ** 2).mean()
    assert resid < 0.05
    far = post.predict(torch.full((1, 2), 1e3, dtype=torch.float64))
    assert far[1].item() == pytest.approx(gp.kernel.variance.item(), rel=1e-6)  # prior variance far away
    far_x = torch.full((1, 2), 1e3, dtype=torch.float64)
    assert post.likelihood(gp.X.detach(), var).min() > 0.9   # a training point: the data explain its variance
    assert post.likelihood(far_x, far[1]).item() == pytest.approx(0.0, abs=1e-6)
    X_new = project(post, Y[:3], gp.X.detach().numpy(), Y)
    mean_new = post.predict(torch.from_numpy(X_new))[0].numpy()
    assert np.abs(mean_new - Y[:3]).mean() <= np.abs(mean.numpy()[:3] - Y[:3]).mean() * 1.05


def test_noise_floor_is_reported():
    # 5 centred points span 4 dimensions: a 4-D linear GP-LVM explains them exactly
    Y = toy_data(n=5, d=200, noise=0.0)
    gp = GPLVM(Y, pca_latent(Y, 4), make_kernel("linear", 4), noise=0.1, noise_floor=1e-3)
    fit(gp, adam_iters=0, lbfgs_iters=300)
    assert gp.noise.item() >= 1e-3
    assert gp.noise_at_floor()
