"""The GP-LVM: latent points X and kernel hyperparameters as ``nn.Parameter``s.

The objective is the negative log marginal likelihood (dissertation eq. 2.10)
of d independent output dimensions sharing one covariance K = k(X, X) + noise I::

    nll = d/2 log|K| + 1/2 tr(K^-1 Y Y^T) + n d/2 log(2 pi)

Y enters only through the n x n matrix Y Y^T, computed once, so an iteration
costs O(n^3 + n^2 q) whatever the number d of strand values. Everything here
works on *normalised* data (see :mod:`artcg.model.hair_model` for strands in mesh units).
Training runs in float64.
"""

from __future__ import annotations

import math

import torch

from .gp import LatentGP, jitchol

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


class GPLVM(LatentGP):
    """GP-LVM on normalised data (see :class:`artcg.model.gp.LatentGP` for Y, X, kernel and noise).

    Parameters
    ----------
    prior : bool
        Add an N(0, I) prior on X (MAP instead of maximum likelihood).
    standardise : bool
        The kernel sees X standardised (zero mean, unit variance per dimension).
        The likelihood is unchanged when X and the lengthscales scale together,
        so without a prior the scale of X means nothing; standardising pins it,
        and a lengthscale floor (``train.lengthscale_min``) then says how far
        apart, in layout standard deviations, styles may be and still blend.
    """

    kind = "gplvm"

    def __init__(self, Y, X, kernel, noise=0.1, noise_floor=1e-6, noise_max=None, prior=False, standardise=False):
        super().__init__(Y, X, kernel, noise, noise_floor, noise_max)
        self.register_buffer("eye", torch.eye(self.n, dtype=torch.float64))
        self.prior = bool(prior)
        self.standardise = bool(standardise)

    def latent(self):
        """(n, q) the latent points the kernel sees: X, standardised with ``standardise``."""
        if not self.standardise:
            return self.X
        centred = self.X - self.X.mean(0)
        return centred / centred.pow(2).mean(0).sqrt().clamp_min(1e-12)

    def covariance(self):
        """K = k(X, X) + noise I, (n, n)."""
        Z = self.latent()
        return self.kernel(Z, Z) + self.noise * self.eye

    def nll(self):
        """Negative log marginal likelihood of Y given X and the hyperparameters (a scalar)."""
        return _GaussianNLL.apply(self.covariance(), self.YYt, self.d)

    def loss(self):
        """The training objective: nll, plus -log N(X; 0, I) when ``prior``."""
        value = self.nll()
        if self.prior:
            value = value + 0.5 * (self.X ** 2).sum() + 0.5 * self.X.numel() * math.log(2 * math.pi)
        return value

    def posterior_parts(self):
        """(inputs X, blend = K^-1 (n, n), factor = L^-T, jitter) for :class:`artcg.model.gp.Posterior`:
        the mean is ``k(x, X) K^-1 Y``, so ``k(x, X) blend`` are its weights on the training styles."""
        L, jitter = jitchol(self.covariance())
        eye = torch.eye(self.n, dtype=torch.float64)
        factor = torch.linalg.solve_triangular(L, eye, upper=False).T
        return self.latent().detach().clone(), factor @ factor.T, factor, jitter


