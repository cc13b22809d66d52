"""What the GP-LVM and the Bayesian GP-LVM share: the base model, its fit, prediction and projection.

* :class:`LatentGP`: Y and YY^T, latent X, kernel, bounded noise, ``kind``;
* :func:`jitchol`: Cholesky with escalating jitter;
* :func:`pca_init`: the PCA start;
* :func:`fit`: Adam then L-BFGS (``torch.optim``), in float64;
* :class:`Posterior`: the predictive distribution, precomputed once;
* :func:`project`: latent points of new data (GPy's ``infer_newX``).

Everything here works on *normalised* data (see :mod:`artcg.model.hair_model` for strands
in mesh units).
"""

from __future__ import annotations

import contextlib
import copy
import math
import time

import numpy as np
import torch
from torch import nn

from .kernels import Bounded, Positive
from .projection import LIKELIHOOD_WEIGHT, STARTS, masked_distance, start_candidates  # noqa: F401

JITTER_TRIES = 5  # GPy's jitchol: 5 tries, x10 each, from 1e-6 x mean diagonal


@contextlib.contextmanager
def one_thread_if_small(n):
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


class LatentGP(nn.Module):
    """What both latent-variable GPs share: data Y (n, d) and YY^T, latent points X (n, q),
    a kernel and a Gaussian noise variance between a floor and a ceiling.

    Subclasses set ``kind`` ("gplvm" or "bayesian", the model file's tag) and
    define ``loss()`` (the objective, minimised) and ``posterior_parts()``
    (for :class:`Posterior`).

    Parameters
    ----------
    Y : (n, d) array, normalised data
    X : (n, q) array, initial latent points (means of q(X) for the Bayesian GP-LVM)
    kernel : artcg.model.kernels.Kernel
    noise : float, initial noise variance (normalised units)
    noise_floor : float, its lower bound (keeps K well conditioned)
    noise_max : float or None, its upper bound: the noise cannot absorb what makes
        training styles differ (None: unbounded)
    """

    kind = None
    prior = False

    def __init__(self, Y, X, kernel, noise=0.1, noise_floor=1e-6, noise_max=None):
        super().__init__()
        Y = torch.as_tensor(np.asarray(Y), dtype=torch.float64)
        self.register_buffer("Y", Y)
        self.register_buffer("YYt", Y @ Y.T)
        self.X = nn.Parameter(torch.as_tensor(np.asarray(X), dtype=torch.float64).clone())
        self.kernel = kernel.double()
        self.noise_floor = float(noise_floor)
        if noise_max is not None and not np.isfinite(noise_max):
            noise_max = None  # train.noise_max = inf: unbounded
        self.noise_max = None if noise_max is None else float(noise_max)
        self.noise_transform = Positive(noise_floor) if noise_max is None else Bounded(noise_floor, noise_max)
        self.raw_noise = nn.Parameter(self.noise_transform.inverse(noise).reshape(()))

    @property
    def n(self):
        return self.Y.shape[0]

    @property
    def d(self):
        return self.Y.shape[1]

    @property
    def noise(self):
        return self.noise_transform(self.raw_noise)

    def forward(self):
        """The training objective (see ``loss``)."""
        return self.loss()

    def latent(self):
        """(n, q) the latent points the kernel sees (and the decoder takes): X itself here."""
        return self.X

    def noise_at_floor(self):
        """True when the optimum drove the noise to its floor (a degenerate, interpolating fit)."""
        return self.noise.item() < self.noise_floor * 1.05 + 1e-12


def fit(model, adam_iters=300, adam_lr=0.05, lbfgs_iters=500, adam_latent=True, progress=False, desc="fit"):
    """Optimise X and the hyperparameters: Adam, then L-BFGS (strong Wolfe line search).

    The objective is divided by n * d while optimising so tolerances do not
    depend on the data size (the optimum is the same). L-BFGS stops when the
    scaled objective changes by less than 1e-9 (about scipy's L-BFGS-B default
    ``factr=1e7``, which GPy uses) or its gradient falls below 1e-7.
    ``adam_latent=False`` keeps X fixed during Adam (hyperparameter warm-up).

    Returns
    -------
    dict with ``losses`` (the objective after each step / L-BFGS evaluation), ``seconds``
    (when each was reached, from the start of the fit),
    ``adam_iters``, ``lbfgs_iters``, ``lbfgs_evals``, ``adam_seconds``, ``lbfgs_seconds``.
    """
    with one_thread_if_small(model.n):
        return _fit(model, adam_iters, adam_lr, lbfgs_iters, adam_latent, progress, desc)


def _fit(model, adam_iters, adam_lr, lbfgs_iters, adam_latent, progress, desc):
    scale = 1.0 / (model.n * model.d)
    params = [p for p in model.parameters() if p.requires_grad]
    losses, stamps = [], []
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
            stamps.append(time.perf_counter() - t0)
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
            stamps.append(time.perf_counter() - t0)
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
    stamps.append(time.perf_counter() - t0)
    return {"losses": losses, "seconds": stamps, "final_loss": final, "adam_iters": adam_iters, "lbfgs_iters": int(iters),
            "lbfgs_evals": evals, "adam_seconds": t1 - t0, "lbfgs_seconds": t2 - t1}


class Posterior:
    """Predictive distribution of a trained model, precomputed once.

    ``var(x*) = k(x*, x*) - |k(x*, inputs) factor|^2`` (latent function, normalised units), and the
    mean is the GP mean ``k(x*, inputs) blend Y``, an affine blend of the training data, or with
    ``convex`` the same weights made a convex blend (:func:`convex_weights`: what a hair model
    decodes). For the GP-LVM the inputs are X, ``blend = K^-1`` and ``factor = L^-T`` (K = L L^T);
    the Bayesian GP-LVM gives its inducing inputs and the matching sparse quantities
    (``model.posterior_parts``).
    """

    def __init__(self, model, convex=False):
        self.convex = convex
        with torch.no_grad():
            # a frozen copy: projection differentiates w.r.t. new latent points only
            self.kernel = copy.deepcopy(model.kernel).requires_grad_(False)
            self.noise = model.noise.item()
            self.inputs, self.blend, self.factor, self.jitter = model.posterior_parts()
            self.Y = model.Y.detach().clone()

    def weights(self, Xnew, Ks=None):
        """(B, n) weights of the training data in the mean at ``Xnew`` (B, q): affine, or convex."""
        Ks = self.kernel(Xnew, self.inputs) if Ks is None else Ks
        a = Ks @ self.blend
        return convex_weights(a) if self.convex else a

    def predict(self, Xnew):
        """Mean (B, d) and latent variance (B,) at latent points ``Xnew`` (B, q); differentiable in Xnew."""
        Ks = self.kernel(Xnew, self.inputs)
        return self.weights(Xnew, Ks) @ self.Y, self._variance(Xnew, Ks)

    def variance(self, Xnew):
        """Latent variance (B,) only: O(B n^2), for dense grids such as the manifold image."""
        return self._variance(Xnew, self.kernel(Xnew, self.inputs))

    def _variance(self, Xnew, Ks):
        w = Ks @ self.factor
        return (self.kernel.diag(Xnew) - (w * w).sum(-1)).clamp_min(0.0)

    def likelihood(self, Xnew, var):
        """Normalised likelihood in [0, 1] at latent points Xnew (B, q) of latent variance var (B,):
        ``1 - var / k(x, x)``.

        The share of the prior variance at x that the training styles explain:
        1 at a training style, 0 far from all of them, whatever the noise. (The
        earlier ``sqrt(noise / (noise + var))`` depends on the noise; with the
        small noise that lets training styles decode to themselves
        (``train.noise_max``) it fell to a few percent one step from a training
        point, and the manifold image went black.)
        """
        prior = self.kernel.diag(Xnew)
        return (1.0 - var / prior.clamp_min(1e-300)).clamp(0.0, 1.0)


def convex_weights(a, with_rest=False):
    """The GP mean's weights ``a`` (B, n) on the training styles, made a convex blend (B, n).

    In data units the GP mean is ``sum_i a_i F_i + (1 - sum_i a_i) mean``: an affine blend of the
    training styles F_i and the prior mean. Between and beyond the styles some weights go negative
    and others above 1, so the mean extrapolates: strands longer than any style has at that root,
    antennae rising from the crown, curtains over the face. Here negative weights (the prior mean's
    included) are dropped and the rest renormalised, so every output is a blend of training styles
    (and the prior mean) with weights in [0, 1]: no length can exceed the longest training strand at
    its root, and a style's own point, where the weights are one-hot to within the noise, decodes
    as before. Far from every style the weights fall to the prior mean. Returned without the prior
    mean's weight, which multiplies a zero row in normalised units.

    ``with_rest``: ``a`` (B, n + 1) already holds the prior mean's weight ``1 - sum_i a_i`` last
    (the exported decoder gets it from the same matrix product as the others), and all n + 1
    weights are returned.
    """
    b = a if with_rest else torch.cat([a, 1.0 - a.sum(-1, keepdim=True)], -1)
    b = b.clamp_min(0.0)
    b = b / b.sum(-1, keepdim=True)
    return b if with_rest else b[..., :-1]


OBJECTIVES = ("distance", "density")
def project(posterior, Y_new, X_train, Y_train, prior=False, starts=STARTS, iters=200, objective="distance",
            output=None, real=None, unit=1.0, likelihood_weight=None, optima=False):
    """Latent points of new normalised data.

    ``objective="distance"`` (the default) minimises what the decoded hair looks like against ``y``:
    :func:`masked_distance`, the mean squared point distance between ``output(mean(x))`` and
    ``output(y)`` over the entries whose ``real`` is true (a hair model: the roots whose given strand
    is real, so roots the mesh does not cover pull nothing), in ``unit``^2, plus the likelihood as a
    prior, ``likelihood_weight * (1 - likelihood(x))`` (default :data:`LIKELIHOOD_WEIGHT`, chosen by
    leave-one-out on the MakeHuman styles: benchmarks/loo_projection.py). ``"density"`` minimises
    the negative log predictive density ``d/2 log(var + noise) + |y - mean|^2 / (2 (var + noise))``
    (GPy's ``infer_newX``; with a small noise it prefers points far from the data, where the mean
    falls back to the average style: measured on the 8 MakeHuman styles it decoded left-out styles
    worse than their nearest training style). Either adds ``|x|^2 / 2`` (over d) with the prior.

    Starts (deterministic, :func:`start_candidates`): the training latents nearest ``y`` by the same
    masked distance, the midpoints of every pair of them, and a small grid over the training latents;
    the objective is evaluated at all of them and L-BFGS runs from the best ``starts``; the best
    optimum is kept. L-BFGS never leaves a start for a worse point, so the result's objective is at
    most the nearest training style's.

    Parameters
    ----------
    Y_new : (m, d) array, normalised
    X_train, Y_train : the training latent points (n, q) and normalised data (n, d)
    objective : "distance" or "density"
    output : callable, optional
        Differentiable map of normalised data (B, d) to what the distance is measured on,
        (B, S, ..., c) with points on the last axis, e.g. world strands (B, S, P, 3); default: the
        data itself, each value a point of one coordinate.
    real : (m, S) bool array, optional: the entries of each new item that count (default: all)
    unit : float, the distance's length unit in output units (e.g. the scalp radius)

    Returns
    -------
    (m, q) float64 array of latent points; with ``optima``, also a list of m (k, q) arrays: every
    start's optimum, the best first
    """
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown projection objective {objective!r}; use one of {', '.join(OBJECTIVES)}")
    weight = LIKELIHOOD_WEIGHT if likelihood_weight is None else float(likelihood_weight)
    with one_thread_if_small(len(X_train)):
        best, found = _project(posterior, Y_new, X_train, Y_train, prior, starts, iters, objective, output, real,
                               unit, weight)
    return (best, found) if optima else best


def _project(posterior, Y_new, X_train, Y_train, prior, starts, iters, objective, output, real, unit, weight):
    Y_new = torch.as_tensor(np.asarray(Y_new), dtype=torch.float64)
    X_train = torch.as_tensor(np.asarray(X_train), dtype=torch.float64)
    d = Y_new.shape[1]
    if output is None:
        def output(f):
            return f.reshape(*f.shape, 1)
    with torch.no_grad():
        train_out = output(posterior.predict(X_train)[0])  # what the training latents decode to
    out, found = [], []
    for k, y in enumerate(Y_new):
        with torch.no_grad():
            target = output(y[None])[0]
        mask = torch.ones(target.shape[0], dtype=torch.bool) if real is None else \
            torch.as_tensor(np.asarray(real[k], bool))

        def loss(x):  # (B, q) -> (B,)
            mean, var = posterior.predict(x)
            if objective == "distance":
                value = masked_distance(output(mean), target, mask, unit)
                if weight:
                    value = value + weight * (1.0 - posterior.likelihood(x, var))
            else:
                s2 = var + posterior.noise
                value = 0.5 * torch.log(s2) + 0.5 * ((y - mean) ** 2).sum(-1) / (d * s2)
            if prior:
                value = value + 0.5 * (x ** 2).sum(-1) / d
            return value

        with torch.no_grad():
            cand = torch.from_numpy(start_candidates(X_train.numpy(), masked_distance(
                train_out, target, mask, unit).numpy()))
            first = loss(cand)
        best, best_x, ends = math.inf, None, []
        for i in torch.argsort(first, stable=True)[:starts]:
            x = cand[i].clone().reshape(1, -1).requires_grad_(True)
            opt = torch.optim.LBFGS([x], lr=1.0, max_iter=iters, tolerance_grad=1e-9, tolerance_change=1e-12,
                                    line_search_fn="strong_wolfe")

            def closure():
                opt.zero_grad()
                value = loss(x).sum()
                value.backward()
                return value

            opt.step(closure)
            with torch.no_grad():
                value = loss(x).item()
            if not value < first[i].item():  # no better than where it started (or non-finite)
                value, x = first[i].item(), cand[i].reshape(1, -1)
            ends.append((value, x.detach().clone()[0]))
            if value < best:
                best, best_x = value, x.detach().clone()
        out.append(best_x[0])
        found.append(torch.stack([e for _, e in sorted(ends, key=lambda t: t[0])]).numpy())
    return torch.stack(out).numpy(), found
