"""Training: strands in mesh units -> normalised features -> a fitted GP-LVM (or Bayesian GP-LVM).

:func:`train_model` is the story: check the data, encode it in the configured
representation (:mod:`artcg.model.representation`), normalise it around the prior
mean, pick a start (latent layout, noise and signal), fit with restarts
(Adam, then L-BFGS), keep the best optimum, and compute the manifold window
once (:mod:`artcg.model.manifold`).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from .gp import GPLVMError, fit, pca_init
from .gplvm import GPLVM
from .kernels import make_kernel, scale_variances
from .manifold import Window
from .hair_model import HairModel, normalised_data
from .bgplvm import BayesianGPLVM, inducing_init
from .kernels import Linear

NOISE_START_MIN = 1e-3  # a start at zero noise (n = q + 1 styles are fitted exactly) is singular


def mds_latent(Y, X_start):
    """Latent points (n, q) whose distances match the styles' own: metric MDS (SMACOF) from ``X_start``.

    PCA keeps the directions of largest variance, so one style far from the
    rest (a single long style) takes a whole axis and squeezes every other
    style together. Stress majorisation weighs every pairwise distance alike,
    so styles that differ stay apart. Scaled to unit variance per dimension, like the PCA start.
    """
    from sklearn.manifold import smacof

    Y = np.asarray(Y, np.float64)
    sq = (Y * Y).sum(1)
    D = np.sqrt(np.clip(sq[:, None] + sq[None, :] - 2.0 * Y @ Y.T, 0.0, None))
    D = (D + D.T) / 2
    np.fill_diagonal(D, 0.0)
    X0 = np.asarray(X_start, np.float64)
    scale = np.sqrt((D ** 2).sum() / max(((X0[:, None] - X0[None]) ** 2).sum(), 1e-300))
    X, _ = smacof(D, n_components=X0.shape[1], init=X0 * scale, max_iter=1000, eps=1e-9, normalized_stress=False)
    X = X - X.mean(0)
    std = X.std(0)
    return X / np.where(std > 0, std, 1.0)


def lengthscale_floor(X0, spacings):
    """The lengthscale floor (latent units): ``spacings`` x the median nearest-neighbour distance of
    the standardised starting layout X0 (n, q), so neighbouring styles stay correlated whatever the
    number of styles (8 styles lie about 0.9 standard deviations apart, 30 about 0.4)."""
    if not spacings or len(X0) < 2:
        return 0.0
    Z = (X0 - X0.mean(0)) / np.maximum(X0.std(0), 1e-12)
    D = np.sqrt(((Z[:, None] - Z[None]) ** 2).sum(-1)) + np.diag(np.full(len(Z), np.inf))
    return float(spacings * np.median(D.min(1)))


def check_training_data(strands, latent_dim, source="dataset"):
    """Refuse data the GP-LVM cannot train on, saying what to do instead."""
    n = len(strands)
    if latent_dim < 1:
        raise GPLVMError(f"latent dimension must be >= 1, got {latent_dim}")
    if n < latent_dim + 1:
        raise GPLVMError(f"{source}: {n} training hairstyles for a {latent_dim}-D latent space; "
                         f"need at least {latent_dim + 1} (add meshes, use --mirror, or lower --latent-dim)")
    bad = ~np.isfinite(strands).reshape(n, -1).all(1)
    if bad.any():
        raise GPLVMError(f"{source}: hairstyles {np.flatnonzero(bad).tolist()} contain NaN or infinite "
                         "values; re-extract them or drop them from the dataset")



def initial_state(Y, train):
    """Where a fit starts: latent points (``train.init``: PCA, or MDS from PCA) and the initial
    noise and kernel signal variance.

    With ``train.noise = "pca"`` (the default) the noise starts at the variance per
    value that ``latent_dim`` principal components leave unexplained, and the
    kernel's variances are scaled so k(x, x) starts at the rest. On the
    benchmark sets this lands in an optimum at least as good as a fixed
    ``noise = 0.1`` start (better in 4 of 11), in fewer L-BFGS steps. A start
    above ``train.noise_max`` is lowered to half-way between the noise bounds,
    and the kernel takes the difference.

    Returns
    -------
    (X0 (n, q), noise, signal) with ``signal`` None when the kernel keeps its defaults.
    """
    X0, residual, signal = pca_init(Y, train["latent_dim"])
    if train["init"] == "mds" and len(Y) > 2:
        X0 = mds_latent(Y, X0)
    ceiling = 0.5 * (train["noise_floor"] + train["noise_max"])  # start inside the bounds (inf: unbounded)
    if train["noise"] != "pca":
        return X0, min(float(train["noise"]), ceiling), None
    noise = min(max(residual, NOISE_START_MIN, 2.0 * train["noise_floor"]), ceiling)
    # what the noise may not take (train.noise_max) starts in the kernel
    return X0, noise, max(signal + residual - noise, NOISE_START_MIN)


def build_gplvm(train, Y, X, kernel, noise=None, signal=None):
    """The configured model (``train.model``): the GP-LVM, or the Bayesian GP-LVM with inducing inputs.

    ``noise`` and ``signal`` are the initial noise and kernel signal variance
    from :func:`initial_state` (default: ``train.noise`` and the kernel's own).
    """
    noise = float(train["noise"]) if noise is None else noise
    if signal is not None:
        Xt = torch.as_tensor(np.asarray(X), dtype=torch.float64)
        with torch.no_grad():
            scale_variances(kernel, signal / kernel.double().diag(Xt).mean().item())
    if train["model"] == "bayesian":
        m = train["inducing"] if not isinstance(kernel, Linear) else min(train["inducing"], X.shape[1])  # rank <= q
        return BayesianGPLVM(Y, X, kernel, inducing_init(X, m, train["seed"]),
                             X_variance=train["x_variance"], noise=noise, noise_floor=train["noise_floor"],
                             noise_max=train["noise_max"])
    return GPLVM(Y, X, kernel, noise=noise, noise_floor=train["noise_floor"], noise_max=train["noise_max"],
                 prior=train["prior"], standardise=not train["prior"])


def starts_after_the_first(train):
    """``train.restarts``, with ``"auto"`` resolved per model.

    Measured on the 11 benchmark sets from the PCA start: the GP-LVM's Adam start
    never found a better optimum than plain L-BFGS (and a worse one on 4), so
    "auto" is 0 there; the Bayesian GP-LVM's Adam start found a better bound on 9
    (by up to 0.8 %) and a worse one on 2, so "auto" runs both and keeps the best.
    """
    if train["restarts"] != "auto":
        return train["restarts"]
    return 1 if train["model"] == "bayesian" else 0


def train_model(strands, roots, scalp_center, scalp_radius, names, config, progress=False, desc="fit"):
    """Normalise, initialise by PCA and fit a GP-LVM (with restarts).

    Parameters
    ----------
    strands : (n, S, P, 3) array, mesh units
    config : dict, resolved config; its ``train`` table sets the kernel and optimiser

    Returns
    -------
    (HairModel, history dict from :func:`artcg.model.gp.fit` of the kept fit, plus
    ``restart_losses``)
    """
    t = config["train"]
    q = t["latent_dim"]
    strands = np.asarray(strands, np.float64)
    check_training_data(strands, q)
    make_kernel(t["kernel"], q, t["ard"])  # fail on a bad kernel name before any work
    Y, mean, scale, rep = normalised_data(strands, roots, scalp_center, scalp_radius, t)
    X0, noise, signal = initial_state(Y, t)
    # start 0: L-BFGS straight from PCA (GPy's path); start 1: Adam then L-BFGS
    # from PCA; later starts: Adam then L-BFGS from perturbed PCA points. The
    # objective is multi-modal and the best optimum is kept.
    floor = lengthscale_floor(X0, t["lengthscale_min"])
    restarts = starts_after_the_first(t)
    rng = np.random.default_rng(t["seed"])
    best = None
    restart_losses, failures = [], []
    for r in range(restarts + 1):
        torch.manual_seed(t["seed"] + r)
        X = X0 if r < 2 else X0 + 0.3 * rng.standard_normal(X0.shape)
        adam_iters = 0 if r == 0 else t["adam_iters"]
        gp = build_gplvm(t, Y, X, make_kernel(t["kernel"], q, t["ard"], floor), noise, signal)
        try:
            hist = fit(gp, adam_iters, t["adam_lr"], t["lbfgs_iters"], progress=progress,
                       desc=desc if not restarts else f"{desc} {r + 1}/{restarts + 1}")
        except GPLVMError as exc:  # this start wandered somewhere singular: the others may not
            failures.append(f"start {r}: {exc}")
            restart_losses.append(math.inf)
            continue
        hist["start"] = r
        restart_losses.append(hist["final_loss"])
        if not math.isfinite(hist["final_loss"]):
            continue
        if best is None or hist["final_loss"] < best[1]["final_loss"]:
            best = (gp, hist)
    if best is None:
        raise GPLVMError("every start failed (" + ("; ".join(failures) or "non-finite objective")
                         + "); lower train.adam_lr or raise train.noise_floor")
    gp, hist = best
    hist["restart_losses"] = restart_losses
    hist["failed_starts"] = failures
    relevance = gp.kernel.relevance()
    window = Window.around(gp.latent().detach().numpy(), None if relevance is None else relevance.detach().numpy(),
                           t["manifold_size"], t["manifold_margin"])
    model = HairModel(gp, mean, scale, np.asarray(roots, np.float64), np.asarray(scalp_center, np.float64),
                      float(scalp_radius), list(map(str, names)), config, t["kernel"], manifold=window,
                      representation=rep)
    return model, hist


