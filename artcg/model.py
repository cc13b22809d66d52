"""A trained hair model: the GP-LVM plus everything needed to work in mesh units.

Generative inputs (n, S, P, 3) are flattened to Y (n, d = S P 3) and
normalised as ``(Y - mean) / scale`` with ``mean`` (d,) the *prior mean*:

* ``"data"``: the mean hairstyle of the training set (section 3.4's default);
* ``"scalp"``: every strand collapsed at its root, lifted ``scalp_lift`` scalp
  radii above the sphere, so uncertain predictions fall back onto the scalp
  ("no hair") instead of into the head or to the origin;

and ``scale`` one scalar (the RMS of ``Y - mean``), so near-constant values
(roots that are bald in every style) are not blown up.

Model file (``RUN_DIR/model.npz`` + ``RUN_DIR/model.json``; no pickle):
``model.npz`` holds ``X`` (n, q) (the means of q(X) for the Bayesian model),
``Y`` (n, d) normalised training data, ``mean`` (d,), ``roots`` (S, 3),
``scalp_center`` (3,), ``raw_noise``, the kernel's raw parameters as
``kernel.<name>``, and for the Bayesian model ``Z`` and ``raw_X_variance``; ``model.json`` holds the format
tag, artcg version, model kind (gplvm or bayesian), kernel spec, latent dimension, scale, shapes, names,
scalp radius, the resolved config, readable hyperparameters and the manifold
window.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np
import torch

from . import __version__
from .config import config_json
from .files import atomic_savez, write_json
from .gplvm import GPLVM, GPLVMError, Posterior, fit, pca_init, project
from .kernels import Sum, make_kernel, scale_variances

FORMAT = "artcg-gplvm-1"
NOISE_START_MIN = 1e-3  # a start at zero noise (n = q + 1 styles are fitted exactly) is singular


def prior_mean(strands, roots, scalp_center, scalp_radius, kind="data", scalp_lift=0.05):
    """The prior mean (d,) of flattened generative inputs (see the module docstring).

    Parameters
    ----------
    strands : (n, S, P, 3) array, mesh units
    roots : (S, 3) array
    kind : "data" or "scalp"
    scalp_lift : float, scalp radii
    """
    n, S, P, _ = strands.shape
    if kind == "data":
        return strands.reshape(n, -1).astype(np.float64).mean(0)
    if kind == "scalp":
        normal = roots - scalp_center
        normal = normal / np.linalg.norm(normal, axis=1, keepdims=True)
        lifted = roots + scalp_lift * scalp_radius * normal
        return np.repeat(lifted[:, None, :], P, axis=1).reshape(-1)
    raise ValueError(f"unknown prior mean {kind!r}; use 'data' or 'scalp'")


@dataclass
class HairModel:
    """A trained GP-LVM over generative inputs, in mesh units.

    Use :meth:`predict` to decode latent points to strands and
    :meth:`project` to place new hairstyles in the latent space.
    """

    gplvm: GPLVM
    mean: np.ndarray              # (d,) prior mean, mesh units
    scale: float                  # mesh units per normalised unit
    roots: np.ndarray             # (S, 3)
    scalp_center: np.ndarray      # (3,)
    scalp_radius: float
    names: list
    config: dict
    kernel_spec: str
    manifold: dict = field(default_factory=dict)
    posterior: Posterior = None

    def __post_init__(self):
        if self.posterior is None:
            self.posterior = Posterior(self.gplvm)

    @property
    def shape(self):
        """(S, P): roots and points per strand."""
        return len(self.roots), len(self.mean) // (3 * len(self.roots))

    @property
    def latent_dim(self):
        return self.gplvm.X.shape[1]

    @property
    def X(self):
        """(n, q) training latent points."""
        return self.gplvm.X.detach().numpy()

    def normalise(self, strands):
        """(m, S, P, 3) or (S, P, 3) strands -> (m, d) normalised data."""
        strands = np.asarray(strands, np.float64)
        S, P = self.shape
        if strands.shape[-3:] != (S, P, 3):
            raise ValueError(f"strands must be (m, {S}, {P}, 3) for this model, got {strands.shape}")
        if not np.isfinite(strands).all():
            raise ValueError("strands contain NaN or infinite values")
        return (strands.reshape(-1, S * P * 3) - self.mean) / self.scale

    def predict(self, latent):
        """Decode latent points.

        Parameters
        ----------
        latent : (B, q) array

        Returns
        -------
        strands : (B, S, P, 3) float64, mesh units
        variance : (B,) float64, predictive variance of each strand coordinate, mesh units squared
        likelihood : (B,) float64 in (0, 1], ``sqrt(noise / (noise + v))`` with v the
            latent variance in normalised units (see :meth:`artcg.gplvm.Posterior.likelihood`)
        """
        z = np.asarray(latent, np.float64)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise ValueError(f"latent must be (B, {self.latent_dim}), got {z.shape}")
        if not np.isfinite(z).all():
            raise ValueError("latent points contain NaN or infinite values")
        with torch.no_grad():
            mean, var = self.posterior.predict(torch.from_numpy(z))
            lik = self.posterior.likelihood(var)
        S, P = self.shape
        strands = (self.mean + self.scale * mean.numpy()).reshape(-1, S, P, 3)
        return strands, var.numpy() * self.scale ** 2, lik.numpy()

    def project(self, strands, starts=3):
        """Latent points (m, q) and normalised likelihoods (m,) of new hairstyles (m, S, P, 3)."""
        Y = self.normalise(strands)
        latent = project(self.posterior, Y, self.X, self.gplvm.Y.numpy(), prior=self.gplvm.prior, starts=starts)
        return latent, self.predict(latent)[2]

    def manifold_grid(self, size=None, margin=None):
        """Latent points of the manifold image's pixel centres.

        The window is square in latent units: the training points' extent in
        the two most relevant dimensions plus ``margin`` each side. Other
        latent dimensions are held at the training mean. Image coordinates
        (u, v), pixels from the top-left corner, map to ``dims[0] = x0 + u * step``
        and ``dims[1] = y1 - v * step``; the grid holds the pixel centres
        (u, v) = (i + 0.5, j + 0.5).

        Returns
        -------
        (latent (size*size, q), info dict with dims, bounds [x0, x1, y0, y1], size, step)
        """
        t = self.config["train"]
        size = t["manifold_size"] if size is None else size
        margin = t["manifold_margin"] if margin is None else margin
        X = self.X
        dims = relevant_dims(self.gplvm.kernel, self.latent_dim)
        lo, hi = X[:, dims].min(0), X[:, dims].max(0)
        centre, half = (lo + hi) / 2, max((hi - lo).max() / 2, 1e-6) * (1 + 2 * margin)
        x0, x1, y0, y1 = centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half
        step = (x1 - x0) / size
        xs = x0 + (np.arange(size) + 0.5) * step
        ys = y1 - (np.arange(size) + 0.5) * step
        gx, gy = np.meshgrid(xs, ys)
        latent = np.tile(X.mean(0), (size * size, 1))
        latent[:, dims[0]], latent[:, dims[1]] = gx.ravel(), gy.ravel()
        info = {"dims": [int(d) for d in dims], "bounds": [float(x0), float(x1), float(y0), float(y1)],
                "size": int(size), "step": float(step), "fixed": X.mean(0).tolist()}
        return latent, info

    def hyperparameters(self):
        """Constrained hyperparameter values (plain floats and lists, for JSON)."""
        k = self.gplvm.kernel
        kernel = k.describe() if isinstance(k, Sum) else {"kernel": k.name, **k.describe()}
        return {"kernel": kernel, "noise": self.gplvm.noise.item()}


def relevant_dims(kernel, q):
    """The two most relevant latent dimensions (ARD), in order; (0, 1) without ARD information."""
    if q == 1:
        return [0, 0]
    rel = kernel.relevance()
    if rel is None:
        return [0, 1]
    order = np.argsort(-rel.detach().numpy(), kind="stable")
    return [int(order[0]), int(order[1])]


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


def normalised_data(strands, roots, scalp_center, scalp_radius, train_config):
    """Training data Y (n, d) = (strands - mean) / scale, with the mean (d,) and scale (mesh units)."""
    t = train_config
    mean = prior_mean(strands, roots, scalp_center, scalp_radius, t["mean"], t["scalp_lift"])
    Yc = np.asarray(strands, np.float64).reshape(len(strands), -1) - mean
    scale = float(np.sqrt((Yc ** 2).mean()))
    if not scale > 0:
        raise GPLVMError("all training hairstyles are identical to the prior mean; nothing to learn")
    return Yc / scale, mean, scale


def initial_state(Y, train):
    """Where a fit starts: PCA latent points and the initial noise and kernel signal variance.

    With ``train.noise = "pca"`` (the default) the noise starts at the variance per
    value that ``latent_dim`` principal components leave unexplained, and the
    kernel's variances are scaled so k(x, x) starts at the rest. On the
    benchmark sets this lands in an optimum at least as good as a fixed
    ``noise = 0.1`` start (better in 4 of 11), in fewer L-BFGS steps.

    Returns
    -------
    (X0 (n, q), noise, signal) with ``signal`` None when the kernel keeps its defaults.
    """
    X0, residual, signal = pca_init(Y, train["latent_dim"])
    if train["noise"] != "pca":
        return X0, float(train["noise"]), None
    noise = max(residual, NOISE_START_MIN, 2.0 * train["noise_floor"])
    return X0, noise, max(signal, NOISE_START_MIN)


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
        from .bgplvm import BayesianGPLVM, inducing_init
        from .kernels import Linear
        m = train["inducing"] if not isinstance(kernel, Linear) else min(train["inducing"], X.shape[1])  # rank <= q
        return BayesianGPLVM(Y, X, kernel, inducing_init(X, m, train["seed"]),
                             X_variance=train["x_variance"], noise=noise, noise_floor=train["noise_floor"])
    return GPLVM(Y, X, kernel, noise=noise, noise_floor=train["noise_floor"], prior=train["prior"])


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
    (HairModel, history dict from :func:`artcg.gplvm.fit` of the kept fit, plus
    ``restart_losses``)
    """
    t = config["train"]
    q = t["latent_dim"]
    strands = np.asarray(strands, np.float64)
    check_training_data(strands, q)
    make_kernel(t["kernel"], q, t["ard"])  # fail on a bad kernel name before any work
    Y, mean, scale = normalised_data(strands, roots, scalp_center, scalp_radius, t)
    X0, noise, signal = initial_state(Y, t)
    # start 0: L-BFGS straight from PCA (GPy's path); start 1: Adam then L-BFGS
    # from PCA; later starts: Adam then L-BFGS from perturbed PCA points. The
    # objective is multi-modal and the best optimum is kept.
    restarts = starts_after_the_first(t)
    rng = np.random.default_rng(t["seed"])
    best = None
    restart_losses, failures = [], []
    for r in range(restarts + 1):
        torch.manual_seed(t["seed"] + r)
        X = X0 if r < 2 else X0 + 0.3 * rng.standard_normal(X0.shape)
        adam_iters = 0 if r == 0 else t["adam_iters"]
        gp = build_gplvm(t, Y, X, make_kernel(t["kernel"], q, t["ard"]), noise, signal)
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
    model = HairModel(gp, mean, scale, np.asarray(roots, np.float64), np.asarray(scalp_center, np.float64),
                      float(scalp_radius), list(map(str, names)), config, t["kernel"])
    return model, hist


def save_model(model, folder):
    """Write ``model.npz`` and ``model.json`` into ``folder`` (see the module docstring)."""
    os.makedirs(folder, exist_ok=True)
    gp = model.gplvm
    arrays = {"X": gp.X.detach().numpy(), "Y": gp.Y.numpy(), "mean": model.mean, "roots": model.roots,
              "scalp_center": model.scalp_center, "raw_noise": gp.raw_noise.detach().numpy()}
    for name, p in gp.kernel.state_dict().items():
        arrays["kernel." + name] = p.detach().numpy()
    if hasattr(gp, "Z"):  # Bayesian GP-LVM: q(X) variances and the inducing inputs
        arrays["Z"] = gp.Z.detach().numpy()
        arrays["raw_X_variance"] = gp.raw_X_variance.detach().numpy()
    atomic_savez(os.path.join(folder, "model.npz"), **arrays)
    S, P = model.shape
    write_json(os.path.join(folder, "model.json"), {
        "format": FORMAT, "artcg_version": __version__, "kernel": model.kernel_spec,
        "model": "bayesian" if hasattr(gp, "Z") else "gplvm",
        "latent_dim": model.latent_dim, "ard": model.config["train"]["ard"], "prior": gp.prior,
        "noise_floor": gp.noise_floor, "scale": model.scale, "roots": S, "points": P,
        "scalp_radius": model.scalp_radius, "names": model.names, "manifold": model.manifold,
        "hyperparameters": model.hyperparameters(), "config": json.loads(config_json(model.config)),
    })


def load_model(run_dir):
    """Read a model written by ``train.py`` (``RUN_DIR/model.npz`` + ``model.json``).

    Returns
    -------
    HairModel
    """
    run_dir = os.fspath(run_dir)
    jpath, npath = os.path.join(run_dir, "model.json"), os.path.join(run_dir, "model.npz")
    for p in (jpath, npath):
        if not os.path.isfile(p):
            raise ValueError(f"{run_dir}: no {os.path.basename(p)}; is this a run directory written by train.py?")
    try:
        with open(jpath) as f:
            meta = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{jpath}: not valid JSON ({exc})") from None
    if meta.get("format") != FORMAT:
        raise ValueError(f"{jpath}: unknown model format {meta.get('format')!r}, expected {FORMAT!r}")
    with np.load(npath, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    kernel = make_kernel(meta["kernel"], meta["latent_dim"], meta["ard"])
    if meta.get("model", "gplvm") == "bayesian":
        from .bgplvm import BayesianGPLVM
        gp = BayesianGPLVM(arrays["Y"], arrays["X"], kernel, arrays["Z"], noise=meta["noise_floor"] + 1.0,
                           noise_floor=meta["noise_floor"])
        with torch.no_grad():
            gp.raw_X_variance.copy_(torch.from_numpy(arrays["raw_X_variance"]))
    else:
        gp = GPLVM(arrays["Y"], arrays["X"], kernel, noise=meta["noise_floor"] + 1.0,
                   noise_floor=meta["noise_floor"], prior=meta["prior"])
    with torch.no_grad():
        gp.raw_noise.copy_(torch.from_numpy(arrays["raw_noise"]))
    kernel.load_state_dict({k[len("kernel."):]: torch.from_numpy(v) for k, v in arrays.items()
                            if k.startswith("kernel.")})
    return HairModel(gp, arrays["mean"], float(meta["scale"]), arrays["roots"], arrays["scalp_center"],
                     float(meta["scalp_radius"]), list(meta["names"]), meta["config"], meta["kernel"],
                     manifold=meta.get("manifold", {}))
