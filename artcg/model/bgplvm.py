"""The Bayesian GP-LVM (Titsias and Lawrence 2010; dissertation sections 2.5, 3.4).

A variational posterior ``q(X) = prod_n N(mu_n, diag(S_n))`` over the latent
points and m inducing inputs Z replace the point estimate of X; the objective
is the negative of the collapsed lower bound

    F = -nd/2 log(2 pi s2) - tr(YY^T) / (2 s2) + tr(c YY^T c^T) / (2 s2^2) - d/2 log|B|
        - d / (2 s2) (psi0 - tr(C)) - KL(q(X) || N(0, I))

with ``C = L^-1 Psi2 L^-T`` (``Kmm = L L^T``, so tr(C) = tr(Kmm^-1 Psi2)),
``B = I + C / s2 = LB LB^T`` and ``c = LB^-1 L^-1 Psi1^T`` (m x n).
Y enters only through ``tr(YY^T)`` and ``YY^T`` (n x n), computed once: an
iteration costs O(n^2 m + n m^2 + m^3), whatever the number d of strand values.

The Psi statistics ``psi0 = sum_n <k(x_n, x_n)>``, ``Psi1 = <k(X, Z)>`` (n x m) and
``Psi2 = sum_n <k(Z, x_n) k(x_n, Z)>`` (m x m) are exact for rbf and linear
kernels and by Gauss-Hermite quadrature (a tensor grid over the latent
dimensions) for every other kernel and for sums.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from .gp import LatentGP, jitchol
from .kernels import RBF, Linear, Positive

QUADRATURE_POINTS = 8  # Gauss-Hermite nodes per latent dimension
KMM_JITTER = 1e-6      # relative to the mean prior variance


def psi_rbf(kernel, mu, S, Z):
    """Exact Psi statistics of an RBF-ARD kernel: (psi0, Psi1 (n, m), Psi2 (m, m))."""
    var, ls2 = kernel.variance, kernel.lengthscale.expand(mu.shape[1]) ** 2
    n = mu.shape[0]
    psi0 = n * var
    d1 = ls2 + S                                                        # (n, q)
    diff = mu[:, None, :] - Z[None, :, :]                               # (n, m, q)
    psi1 = var * torch.exp(-0.5 * (diff ** 2 / d1[:, None, :]).sum(-1) - 0.5 * torch.log(1 + S / ls2).sum(-1)[:, None])
    zbar = 0.5 * (Z[:, None, :] + Z[None, :, :])                        # (m, m, q)
    zdist = ((Z[:, None, :] - Z[None, :, :]) ** 2 / (4 * ls2)).sum(-1)  # (m, m)
    d2 = ls2 + 2 * S                                                    # (n, q)
    e = ((mu[:, None, None, :] - zbar[None]) ** 2 / d2[:, None, None, :]).sum(-1)   # (n, m, m)
    scale = -0.5 * torch.log(1 + 2 * S / ls2).sum(-1)                   # (n,)
    psi2 = var ** 2 * torch.exp(-zdist)[None] * torch.exp(-e + scale[:, None, None])
    return psi0, psi1, psi2.sum(0)


def psi_linear(kernel, mu, S, Z):
    """Exact Psi statistics of a linear ARD kernel."""
    a = kernel.variance.expand(mu.shape[1])
    psi0 = (a * (mu ** 2 + S)).sum()
    psi1 = (mu * a) @ Z.T
    second = mu.T @ mu + torch.diag(S.sum(0))                           # sum_n <x x^T>
    za = Z * a
    return psi0, psi1, za @ second @ za.T


def psi_quadrature(kernel, mu, S, Z, points=QUADRATURE_POINTS):
    """Psi statistics of any kernel by Gauss-Hermite quadrature over q(x_n) (a tensor grid)."""
    n, q = mu.shape
    x, w = np.polynomial.hermite_e.hermegauss(points)                   # probabilists': N(0, 1)
    w = w / w.sum()
    grid = np.stack(np.meshgrid(*([x] * q), indexing="ij"), -1).reshape(-1, q)
    weights = np.prod(np.stack(np.meshgrid(*([w] * q), indexing="ij"), -1).reshape(-1, q), axis=1)
    grid, weights = torch.from_numpy(grid), torch.from_numpy(weights)
    X = (mu[:, None, :] + torch.sqrt(S)[:, None, :] * grid[None]).reshape(-1, q)   # (n * H, q)
    kxz = kernel(X, Z).reshape(n, len(grid), -1)                        # (n, H, m)
    psi0 = (kernel.diag(X).reshape(n, -1) * weights).sum()
    psi1 = torch.einsum("nhm,h->nm", kxz, weights)
    psi2 = torch.einsum("nhm,h,nhk->mk", kxz, weights, kxz)
    return psi0, psi1, psi2


def psi_statistics(kernel, mu, S, Z):
    if type(kernel) is RBF:
        return psi_rbf(kernel, mu, S, Z)
    if type(kernel) is Linear:
        return psi_linear(kernel, mu, S, Z)
    return psi_quadrature(kernel, mu, S, Z)


class BoundPieces(NamedTuple):
    """The shared quantities of the bound and the predictive distribution (see the module docstring)."""

    S: torch.Tensor       # (n, q) variances of q(X)
    psi0: torch.Tensor    # scalar
    psi1: torch.Tensor    # (n, m)
    C: torch.Tensor       # (m, m) L^-1 Psi2 L^-T
    L: torch.Tensor       # (m, m) Cholesky factor of Kmm (with jitter)
    LB: torch.Tensor      # (m, m) Cholesky factor of B = I + C / s2
    c: torch.Tensor       # (m, n) LB^-1 L^-1 Psi1^T
    s2: torch.Tensor      # noise variance


class BayesianGPLVM(LatentGP):
    """Bayesian GP-LVM on normalised data (see :class:`artcg.model.gp.LatentGP` for Y, X, kernel and noise).

    Parameters
    ----------
    X : (n, q) array, initial means of q(X) (``X`` is the mean, like the GP-LVM's points)
    Z : (m, q) array, initial inducing inputs
    X_variance : float or (n, q) array, initial variances of q(X)
    """

    kind = "bayesian"
    prior = True  # the KL term plays the prior's part; projection uses N(0, I) too

    def __init__(self, Y, X, kernel, Z, X_variance=0.1, noise=0.1, noise_floor=1e-6, noise_max=None):
        super().__init__(Y, X, kernel, noise, noise_floor, noise_max)
        self.trYY = float(torch.trace(self.YYt))
        self.Z = nn.Parameter(torch.as_tensor(np.asarray(Z), dtype=torch.float64).clone())
        self.variance_positive = Positive(1e-10)
        S0 = torch.as_tensor(np.broadcast_to(np.asarray(X_variance, np.float64), self.X.shape).copy())
        self.raw_X_variance = nn.Parameter(self.variance_positive.inverse(S0))

    m = property(lambda self: self.Z.shape[0])

    @property
    def X_variance(self):
        return self.variance_positive(self.raw_X_variance)

    def _pieces(self):
        S = self.X_variance
        psi0, psi1, psi2 = psi_statistics(self.kernel, self.X, S, self.Z)
        eye = torch.eye(self.m, dtype=torch.float64)
        Kmm = self.kernel(self.Z, self.Z)
        # a constant jitter (like GPy's VarDTC) keeps L^-1 sane when inducing inputs crowd together
        Kmm = Kmm + KMM_JITTER * Kmm.diagonal().mean() * eye
        L, _ = jitchol(Kmm, "the inducing covariance K(Z, Z)")
        Li_psi2 = torch.linalg.solve_triangular(L, psi2, upper=False)
        C = torch.linalg.solve_triangular(L, Li_psi2.T, upper=False)     # L^-1 Psi2 L^-T (symmetric)
        s2 = self.noise
        LB, _ = jitchol(eye + C / s2, "B = I + L^-1 Psi2 L^-T / noise")
        c = torch.linalg.solve_triangular(LB, torch.linalg.solve_triangular(L, psi1.T, upper=False), upper=False)
        return BoundPieces(S, psi0, psi1, C, L, LB, c, s2)

    def bound(self):
        """The variational lower bound F on log p(Y) (a scalar; larger is better)."""
        S, psi0, _, C, _, LB, c, s2 = self._pieces()
        n, d = self.n, self.d
        data = 0.5 * ((c @ self.YYt) * c).sum() / s2 ** 2
        logdetB = 2.0 * torch.log(LB.diagonal()).sum()
        kl = 0.5 * (self.X ** 2 + S - torch.log(S) - 1.0).sum()
        return (-0.5 * n * d * (math.log(2 * math.pi) + torch.log(s2)) - 0.5 * self.trYY / s2 + data
                - 0.5 * d * logdetB - 0.5 * d * (psi0 - torch.trace(C)) / s2 - kl)

    def nll(self):
        """Negative bound (the objective; an upper bound on -log p(Y))."""
        return -self.bound()

    loss = nll

    def posterior_parts(self):
        """(inputs Z, blend (m, n), factor (m, m), jitter) of the sparse predictive distribution.

        The mean is ``k(x, Z) alpha`` with ``alpha = blend Y``, ``blend = Sigma Psi1^T / s2`` and
        ``Sigma = (Kmm + Psi2 / s2)^-1``, so ``k(x, Z) blend`` are its weights on the training styles;
        the latent variance is ``k** - k*^T (Kmm^-1 - Sigma) k*`` and ``Kmm^-1 - Sigma = F F^T``
        with ``F = L^-T chol(I - B^-1)``.
        """
        with torch.no_grad():
            p = self._pieces()
            L, LB, c, s2 = p.L, p.LB, p.c, p.s2
            eye = torch.eye(self.m, dtype=torch.float64)
            LBi_c = torch.linalg.solve_triangular(LB.T, c, upper=True)
            blend = torch.linalg.solve_triangular(L.T, LBi_c, upper=True) / s2
            Binv = torch.cholesky_solve(eye, LB)
            R, jitter = jitchol(eye - Binv, "I - B^-1")
            factor = torch.linalg.solve_triangular(L.T, R, upper=True)
            return self.Z.detach().clone(), blend, factor, jitter


def inducing_init(X, m, seed=0):
    """Initial inducing inputs: m of the initial latent means, chosen by farthest-point sampling (deterministic)."""
    X = np.asarray(X, np.float64)
    m = min(m, len(X))
    chosen = [int(np.argmin(np.linalg.norm(X - X.mean(0), axis=1)))]
    d = np.linalg.norm(X - X[chosen[0]], axis=1)
    for _ in range(m - 1):
        chosen.append(int(np.argmax(d)))
        d = np.minimum(d, np.linalg.norm(X - X[chosen[-1]], axis=1))
    jitter = np.random.default_rng(seed).normal(0, 1e-3, (m, X.shape[1]))  # no two Z exactly equal
    return X[chosen] + jitter
