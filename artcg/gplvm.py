"""The GP-LVM: latent points X and kernel hyperparameters as ``nn.Parameter``s.

The objective is the negative log marginal likelihood (dissertation eq. 2.10)
of d independent output dimensions sharing one covariance K = k(X, X) + noise I::

    nll = d/2 log|K| + 1/2 tr(K^-1 Y Y^T) + n d/2 log(2 pi)

Y enters only through the n x n matrix Y Y^T, computed once, so an iteration
costs O(n^3 + n^2 q) whatever the number d of strand values. Everything here
works on *normalised* data (see :mod:`artcg.model` for strands in mesh units).
Training runs in float64.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time

import numpy as np
import torch
from torch import nn

from .kernels import Positive

JITTER_TRIES = 5  # GPy's jitchol: 5 tries, x10 each, from 1e-6 x mean diagonal


@contextlib.contextmanager
def small_ops(n):
    """One intra-op thread while optimising an n x n problem (n < 512).

    Matrices this small never gain from threads, and idle OpenMP workers
    spinning between the many tiny ops steal the core the optimiser runs on
    (measured: fits 30-50 % slower on 2 cores).
    """
    old = torch.get_num_threads()
    if n < 512:
        torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(old)


class GPLVMError(ValueError):
    """Training or prediction cannot go on; the message says what to change."""


def jitchol(K, what="the covariance K(X, X) + noise I"):
    """Cholesky factor of ``K``, adding escalating jitter when it is not positive definite.

    Returns
    -------
    (L, jitter) with ``L @ L.T = K + jitter * I``.
    """
    L, info = torch.linalg.cholesky_ex(K)
    if not bool(info):
        return L, 0.0
    if not torch.isfinite(K).all():
        raise GPLVMError(f"{what} has non-finite entries; the hyperparameters diverged "
                         "(try fewer Adam iterations, a smaller learning rate or a larger noise floor)")
    jitter = 1e-6 * K.diagonal().mean().abs().item()
    eye = torch.eye(len(K), dtype=K.dtype)
    for _ in range(JITTER_TRIES):
        L, info = torch.linalg.cholesky_ex(K + jitter * eye)
        if not bool(info):
            return L, jitter
        jitter *= 10.0
    raise GPLVMError(f"{what} is not positive definite even with jitter {jitter / 10:.3g}; "
                     "raise train.noise_floor in the config or use another kernel")


def pca_init(Y, q):
    """PCA start of a fit: latent points and how much of Y they explain.

    The principal components come from the eigenvectors of the n x n Gram matrix
    of the centred data, which costs O(n^2 d) instead of an SVD's O(n d min(n, d))
    with its larger constant (a 30 x 38,850 set: 9 ms against 70 ms, centring included).

    Returns
    -------
    X : (n, q) principal component scores, each scaled to unit variance, signs fixed
    residual : float, mean square of Y per value left unexplained by q components
    signal : float, mean square of Y per value minus ``residual`` (the part a kernel must model)
    """
    Y = np.asarray(Y, np.float64)
    Yc = Y - Y.mean(0)
    lam, U = np.linalg.eigh(Yc @ Yc.T)
    lam, U = np.clip(lam[::-1], 0.0, None), U[:, ::-1]
    X = U[:, :q] * np.sqrt(lam[:q])
    X = X * np.sign(X[np.argmax(np.abs(X), axis=0), np.arange(q)])  # deterministic sign
    std = X.std(0)
    residual = float(lam[q:].sum() / Y.size)
    return X / np.where(std > 0, std, 1.0), residual, float((Y ** 2).mean()) - residual


def pca_latent(Y, q):
    """PCA initialisation (n, q): principal component scores, each scaled to unit variance."""
    return pca_init(Y, q)[0]


class _GaussianNLL(torch.autograd.Function):
    """nll(K) = d/2 log|K| + 1/2 tr(K^-1 YY^T) + n d/2 log 2 pi, with the closed-form gradient
    dnll/dK = 1/2 (d K^-1 - K^-1 YY^T K^-1).

    One Cholesky and one inverse per evaluation instead of autograd through the
    factorisation: a third of the operations, which is what an n = 30 fit pays for.
    """

    @staticmethod
    def forward(ctx, K, YYt, d):
        n = K.shape[0]
        L, _ = jitchol(K)
        K_inv = torch.cholesky_inverse(L)
        A = K_inv @ YYt
        nll = d * torch.log(L.diagonal()).sum() + 0.5 * A.diagonal().sum() + 0.5 * n * d * math.log(2 * math.pi)
        ctx.save_for_backward(K_inv, A)
        ctx.d = d
        return nll

    @staticmethod
    def backward(ctx, grad):
        K_inv, A = ctx.saved_tensors
        dK = 0.5 * (ctx.d * K_inv - A @ K_inv)
        return grad * dK, None, None


class GPLVM(nn.Module):
    """GP-LVM on normalised data.

    Parameters
    ----------
    Y : (n, d) array
        Normalised training data (prior mean removed, scaled).
    X : (n, q) array
        Initial latent points.
    kernel : artcg.kernels.Kernel
    noise : float
        Initial Gaussian noise variance (normalised units).
    noise_floor : float
        Lower bound of the noise variance; keeps K well conditioned.
    prior : bool
        Add an N(0, I) prior on X (MAP instead of maximum likelihood).
    """

    def __init__(self, Y, X, kernel, noise=0.1, noise_floor=1e-6, prior=False):
        super().__init__()
        Y = torch.as_tensor(np.asarray(Y), dtype=torch.float64)
        self.register_buffer("Y", Y)
        self.register_buffer("YYt", Y @ Y.T)
        self.register_buffer("eye", torch.eye(len(Y), dtype=torch.float64))
        self.X = nn.Parameter(torch.as_tensor(np.asarray(X), dtype=torch.float64).clone())
        self.kernel = kernel.double()
        self.noise_positive = Positive(noise_floor)
        self.raw_noise = nn.Parameter(self.noise_positive.inverse(noise).reshape(()))
        self.noise_floor = float(noise_floor)
        self.prior = bool(prior)

    @property
    def n(self):
        return self.Y.shape[0]

    @property
    def d(self):
        return self.Y.shape[1]

    @property
    def noise(self):
        return self.noise_positive(self.raw_noise)

    def covariance(self):
        """K = k(X, X) + noise I, (n, n)."""
        return self.kernel(self.X, self.X) + self.noise * self.eye

    def nll(self):
        """Negative log marginal likelihood of Y given X and the hyperparameters (a scalar)."""
        return _GaussianNLL.apply(self.covariance(), self.YYt, self.d)

    def forward(self):
        """The training objective (see :meth:`loss`)."""
        return self.loss()

    def loss(self):
        """The training objective: nll, plus -log N(X; 0, I) when ``prior``."""
        value = self.nll()
        if self.prior:
            value = value + 0.5 * (self.X ** 2).sum() + 0.5 * self.X.numel() * math.log(2 * math.pi)
        return value

    def noise_at_floor(self):
        """True when the optimum drove the noise to its floor (a degenerate, interpolating fit)."""
        return self.noise.item() < self.noise_floor * 1.05 + 1e-12

    def posterior_parts(self):
        """(inputs X, alpha = K^-1 Y, factor = L^-T, jitter) for :class:`Posterior`."""
        L, jitter = jitchol(self.covariance())
        eye = torch.eye(self.n, dtype=torch.float64)
        factor = torch.linalg.solve_triangular(L, eye, upper=False).T
        return self.X.detach().clone(), torch.cholesky_solve(self.Y, L), factor, jitter


def fit(model, adam_iters=300, adam_lr=0.05, lbfgs_iters=500, adam_latent=True, progress=False, desc="fit"):
    """Optimise X and the hyperparameters: Adam, then L-BFGS (strong Wolfe line search).

    The objective is divided by n * d while optimising so tolerances do not
    depend on the data size (the optimum is the same). L-BFGS stops when the
    scaled objective changes by less than 1e-9 (about scipy's L-BFGS-B default
    ``factr=1e7``, which GPy uses) or its gradient falls below 1e-7.
    ``adam_latent=False`` keeps X fixed during Adam (hyperparameter warm-up).

    Returns
    -------
    dict with ``losses`` (the objective after each step / L-BFGS evaluation),
    ``adam_iters``, ``lbfgs_iters``, ``lbfgs_evals``, ``adam_seconds``, ``lbfgs_seconds``.
    """
    with small_ops(model.n):
        return _fit(model, adam_iters, adam_lr, lbfgs_iters, adam_latent, progress, desc)


def _fit(model, adam_iters, adam_lr, lbfgs_iters, adam_latent, progress, desc):
    scale = 1.0 / (model.n * model.d)
    params = [p for p in model.parameters() if p.requires_grad]
    losses = []
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=adam_iters + lbfgs_iters, desc=desc, unit="it", leave=False)

    t0 = time.perf_counter()
    if adam_iters:
        warm = params if adam_latent else [p for p in params if p is not model.X]
        opt = torch.optim.Adam(warm, lr=adam_lr)
        for _ in range(adam_iters):
            opt.zero_grad()
            loss = model.loss()
            loss.mul(scale).backward()
            opt.step()
            losses.append(loss.item())
            if bar is not None:
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.6g}", refresh=False)
    t1 = time.perf_counter()

    evals = 0
    iters = 0
    if lbfgs_iters:
        opt = torch.optim.LBFGS(params, lr=1.0, max_iter=lbfgs_iters, max_eval=int(lbfgs_iters * 1.25),
                                tolerance_grad=1e-7, tolerance_change=1e-9, history_size=10,
                                line_search_fn="strong_wolfe")

        def closure():
            nonlocal evals
            opt.zero_grad()
            loss = model.loss()
            (loss * scale).backward()
            evals += 1
            losses.append(loss.item())
            if bar is not None and evals <= lbfgs_iters:
                bar.update(1)
                bar.set_postfix(loss=f"{losses[-1]:.6g}", refresh=False)
            return loss * scale

        opt.step(closure)
        iters = opt.state[opt._params[0]].get("n_iter", 0)
    t2 = time.perf_counter()
    if bar is not None:
        bar.close()
    with torch.no_grad():
        final = model.loss().item()
    losses.append(final)
    return {"losses": losses, "final_loss": final, "adam_iters": adam_iters, "lbfgs_iters": int(iters),
            "lbfgs_evals": evals, "adam_seconds": t1 - t0, "lbfgs_seconds": t2 - t1}


class Posterior:
    """Predictive distribution of a trained model, precomputed once.

    ``mean(x*) = k(x*, inputs) alpha`` and ``var(x*) = k(x*, x*) - |k(x*, inputs) factor|^2``
    (latent function, normalised units). For the GP-LVM the inputs are X,
    ``alpha = K^-1 Y`` and ``factor = L^-T`` (K = L L^T); the Bayesian GP-LVM gives
    its inducing inputs and the matching sparse quantities (``model.posterior_parts``).
    """

    def __init__(self, model):
        with torch.no_grad():
            # a frozen copy: projection differentiates w.r.t. new latent points only
            self.kernel = copy.deepcopy(model.kernel).requires_grad_(False)
            self.noise = model.noise.item()
            self.inputs, self.alpha, self.factor, self.jitter = model.posterior_parts()

    def predict(self, Xnew):
        """Mean (B, d) and latent variance (B,) at latent points ``Xnew`` (B, q); differentiable in Xnew."""
        Ks = self.kernel(Xnew, self.inputs)
        return Ks @ self.alpha, self._variance(Xnew, Ks)

    def variance(self, Xnew):
        """Latent variance (B,) only: O(B n^2), for dense grids such as the manifold image."""
        return self._variance(Xnew, self.kernel(Xnew, self.inputs))

    def _variance(self, Xnew, Ks):
        w = Ks @ self.factor
        return (self.kernel.diag(Xnew) - (w * w).sum(-1)).clamp_min(0.0)

    def likelihood(self, var):
        """Normalised likelihood in (0, 1] from the latent variance: ``sqrt(noise / (noise + var))``.

        It is the Gaussian density of the decoded (mean) value under the
        predictive distribution, per strand value, divided by the same density
        for a perfectly certain prediction (var = 0): 1 where the model is sure,
        falling toward ``sqrt(noise / (noise + prior variance))`` far from the data.
        """
        return torch.sqrt(self.noise / (self.noise + var))


def project(posterior, Y_new, X_train, Y_train, prior=False, starts=3, iters=200):
    """Latent points of new normalised data (like GPy's ``infer_newX``).

    Minimises the negative log predictive density
    ``d/2 log(var + noise) + |y - mean|^2 / (2 (var + noise))`` (+ ``|x|^2 / 2``
    with the prior) with L-BFGS from the ``starts`` training points whose data
    are nearest ``y``; the best optimum is kept.

    Parameters
    ----------
    Y_new : (m, d) array, normalised
    X_train, Y_train : the training latent points (n, q) and normalised data (n, d)

    Returns
    -------
    (m, q) float64 array of latent points
    """
    with small_ops(len(X_train)):
        return _project(posterior, Y_new, X_train, Y_train, prior, starts, iters)


def _project(posterior, Y_new, X_train, Y_train, prior, starts, iters):
    Y_new = torch.as_tensor(np.asarray(Y_new), dtype=torch.float64)
    Y_train = torch.as_tensor(np.asarray(Y_train), dtype=torch.float64)
    X_train = torch.as_tensor(np.asarray(X_train), dtype=torch.float64)
    d = Y_new.shape[1]
    out = []
    for y in Y_new:
        dist = ((Y_train - y) ** 2).sum(1)
        best, best_x = math.inf, None
        for i in torch.argsort(dist)[:starts]:
            x = X_train[i].clone().reshape(1, -1).requires_grad_(True)
            opt = torch.optim.LBFGS([x], lr=1.0, max_iter=iters, tolerance_grad=1e-9, tolerance_change=1e-12,
                                    line_search_fn="strong_wolfe")

            def objective():
                mean, var = posterior.predict(x)
                s2 = var[0] + posterior.noise
                value = 0.5 * d * torch.log(s2) + 0.5 * ((y - mean[0]) ** 2).sum() / s2
                if prior:
                    value = value + 0.5 * (x ** 2).sum()
                return value / d

            def closure():
                opt.zero_grad()
                value = objective()
                value.backward()
                return value

            opt.step(closure)
            with torch.no_grad():
                value = objective().item()
            if value < best:
                best, best_x = value, x.detach().clone()
        out.append(best_x[0])
    return torch.stack(out).numpy()
