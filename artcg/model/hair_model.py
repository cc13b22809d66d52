"""A trained hair model: the GP-LVM plus everything needed to work in mesh units, and its files.

Generative inputs (n, S, P, 3) are encoded as features F (n, d = S P 3) by the
model's representation (:mod:`artcg.model.representation`: world points, or
segments in each root's scalp frame, the default) and normalised as
``Y = (F - mean) / scale`` with ``mean`` (d,) the *prior mean*:

* ``"data"``: the mean features of the training set (section 3.4's default);
* ``"scalp"``: every strand collapsed at its root, lifted ``scalp_lift`` scalp
  radii above the sphere, so uncertain predictions fall back onto the scalp
  ("no hair") instead of into the head or to the origin;

and ``scale`` one scalar (the RMS of ``F - mean``), so near-constant values
(roots that are bald in every style) are not blown up. Decoding inverts both.

Model file (``RUN_DIR/model.npz`` + ``RUN_DIR/model.json``; no pickle):
``model.npz`` holds ``X`` (n, q) (the means of q(X) for the Bayesian model),
``Y`` (n, d) normalised training data, ``mean`` (d,), ``roots`` (S, 3),
``scalp_center`` (3,), ``raw_noise``, the kernel's raw parameters as
``kernel.<name>``, the representation's constants as ``representation.<name>``,
and for the Bayesian model ``Z`` and ``raw_X_variance``; ``model.json`` holds
the format tag, artcg version, model kind (``gplvm`` or ``bayesian``; loading
dispatches on it), representation, kernel spec, latent dimension, noise bounds,
scale, shapes, names, scalp radius, the resolved config, readable
hyperparameters and the manifold window (:class:`artcg.model.manifold.Window`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass

import numpy as np
import torch

from .. import __version__
from ..config import checked, config_json, resolved
from ..files import InputError, atomic_savez, read_npz, recover_run, write_json
from .gp import STARTS, GPLVMError, LatentGP, Posterior, project
from .gplvm import GPLVM
from .kernels import Sum, make_kernel
from .manifold import Window
from .projection import choose, latent_step, masked_distance, selection_candidates
from .representation import Representation
from .bgplvm import BayesianGPLVM

FORMAT = "artcg-gplvm-2"  # 2: representation, bounded noise, the manifold window saved by training


def prior_mean(strands, rep, kind="data", scalp_lift=0.05):
    """The prior mean (d,) of the features of generative inputs (see the module docstring).

    Parameters
    ----------
    strands : (n, S, P, 3) array, mesh units
    rep : artcg.model.representation.Representation, fitted
    kind : "data" or "scalp"
    scalp_lift : float, scalp radii
    """
    n, S, P, _ = strands.shape
    if kind == "data":
        return rep.encode(strands).mean(0)
    if kind == "scalp":
        normal = rep.roots - rep.center
        normal = normal / np.linalg.norm(normal, axis=1, keepdims=True)
        lifted = rep.roots + scalp_lift * rep.radius * normal
        return rep.encode(np.repeat(lifted[:, None, :], P, axis=1)[None])[0]
    raise ValueError(f"unknown prior mean {kind!r}; use 'data' or 'scalp'")


def real_roots(strands, radius):
    """(m, S) bool: the roots whose strand (m, S, P, 3) is real, of length > 0 (what projection matches);
    below 1e-9 scalp radii counts as 0, as in artcg.extraction.fidelity.real_mask (float rounding)."""
    return np.linalg.norm(np.diff(np.asarray(strands, np.float64), axis=-2), axis=-1).sum(-1) > 1e-9 * radius


@dataclass
class HairModel:
    """A trained GP-LVM over generative inputs, in mesh units.

    Use :meth:`predict` to decode latent points to strands and
    :meth:`project` to place new hairstyles in the latent space.
    """

    gplvm: LatentGP               # GPLVM or BayesianGPLVM
    mean: np.ndarray              # (d,) prior mean of the features, mesh units
    scale: float                  # mesh units per normalised unit
    roots: np.ndarray             # (S, 3)
    scalp_center: np.ndarray      # (3,)
    scalp_radius: float
    names: list
    config: dict
    kernel_spec: str
    manifold: Window = None          # the manifold image's window, computed once in training
    posterior: Posterior = None
    representation: Representation = None   # features the GP-LVM models; default: world points

    def __post_init__(self):
        if self.posterior is None:  # the decoded hair is a convex blend of the training styles
            self.posterior = Posterior(self.gplvm, convex=True)
        if self.representation is None:
            self.representation = Representation("world", self.roots, self.scalp_center, self.scalp_radius)
        if self.representation.rise_max is None:  # from the training strands, decoded unbounded
            self.representation.fit_bounds(self.representation.decode(self.mean + self.scale * self.gplvm.Y.numpy()))
        self._features_to_strands = self.representation.decoder()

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
        return self.gplvm.latent().detach().numpy()

    def normalise(self, strands):
        """(m, S, P, 3) or (S, P, 3) strands -> (m, d) normalised data."""
        strands = np.asarray(strands, np.float64)
        S, P = self.shape
        if strands.shape[-3:] != (S, P, 3):
            raise ValueError(f"strands must be (m, {S}, {P}, 3) for this model, got {strands.shape}")
        if not np.isfinite(strands).all():
            raise ValueError("strands contain NaN or infinite values")
        return (self.representation.encode(strands.reshape(-1, S, P, 3)) - self.mean) / self.scale

    def predict(self, latent, plausibility=False):
        """Decode latent points.

        Parameters
        ----------
        latent : (B, q) array
        plausibility : bool, also return the plausibility

        Returns
        -------
        strands : (B, S, P, 3) float64, mesh units
        variance : (B,) float64, predictive variance of each strand coordinate, mesh units squared
        likelihood : (B,) float64 in [0, 1], ``1 - v / k(x, x)`` with v the latent variance in
            normalised units (see :meth:`artcg.model.gp.Posterior.likelihood`)
        plausibility : (B,) float64 in [0, 1], with ``plausibility``: the share of real strands
            that stayed within their root's training bounds before the decoder held them there
            (:meth:`artcg.model.representation.FeatureDecoder.plausible_share`)
        """
        z = np.asarray(latent, np.float64)
        if z.ndim != 2 or z.shape[1] != self.latent_dim:
            raise ValueError(f"latent must be (B, {self.latent_dim}), got {z.shape}")
        if not np.isfinite(z).all():
            raise ValueError("latent points contain NaN or infinite values")
        with torch.no_grad():
            mean, var = self.posterior.predict(torch.from_numpy(z))
            lik = self.posterior.likelihood(torch.from_numpy(z), var)
            dec = self._features_to_strands
            strands, plaus = dec.finish(dec.lift(torch.from_numpy(self.mean) + self.scale * mean), plausibility=True)
        out = strands.numpy(), var.numpy() * self.scale ** 2, lik.numpy()
        return (*out, plaus.numpy()) if plausibility else out

    def training_strands(self):
        """(n, S, P, 3) the training hairstyles, mesh units, rebuilt from the normalised data."""
        return self.representation.decode(self.mean + self.scale * self.gplvm.Y.numpy())

    def project(self, strands, starts=None, likelihood_weight=None, meshes=None):
        """Latent points (m, q) and normalised likelihoods (m,) of new hairstyles (m, S, P, 3).

        Two steps. :func:`artcg.model.gp.project`'s distance objective on world strands: the mean
        squared point distance (scalp radii) between the decoded and the given strands over the roots
        whose given strand is real (length > 0; a collapsed root is one the mesh does not cover, or one
        its extraction missed), plus ``likelihood_weight * (1 - likelihood)``, from several starts.
        Then the choice by what the hair looks like (:func:`artcg.model.projection.choose`): among
        those optima, the training styles, midpoints of the nearest and a grid, the point of likelihood
        >= 0.5 whose decoded silhouette best matches the given hair's (``meshes``: each style's hair
        mesh, (vertices (V, 3), triangles (F, 3)), else its strands), refined by a local search.
        """
        Y = self.normalise(strands)
        mean = torch.from_numpy(self.mean)
        real = real_roots(np.asarray(strands, np.float64).reshape(len(Y), *self.shape, 3), self.scalp_radius)

        def world(f):  # world strands in mesh units / scale, whatever the representation
            return self._features_to_strands(mean + self.scale * f) / self.scale

        _, optima = project(self.posterior, Y, self.X, self.gplvm.Y.numpy(), prior=self.gplvm.prior,
                            starts=STARTS if starts is None else starts, output=world, real=real,
                            unit=self.scalp_radius / self.scale, likelihood_weight=likelihood_weight, optima=True)
        train = self.predict(self.X)[0]
        r, step = float(self.scalp_radius), latent_step(self.X)

        def decode(z):
            strands, _, likelihood = self.predict(z)
            return strands, likelihood
        meshes = [None] * len(Y) if meshes is None else meshes
        latent = np.array([choose(decode, selection_candidates(self.X, masked_distance(train, y, mask, r), found),
                                  y, self.scalp_center, r, step, mesh)
                           for y, found, mask, mesh in zip(np.asarray(strands, np.float64).reshape(len(Y), *self.shape, 3),
                                                           optima, real, meshes)])
        return latent, self.predict(latent)[2]

    def hyperparameters(self):
        """Constrained hyperparameter values (plain floats and lists, for JSON)."""
        k = self.gplvm.kernel
        kernel = k.describe() if isinstance(k, Sum) else {"kernel": k.name, **k.describe()}
        return {"kernel": kernel, "noise": self.gplvm.noise.item()}


def normalised_data(strands, roots, scalp_center, scalp_radius, train_config):
    """Training data Y (n, d) = (features - mean) / scale, with the mean (d,), the scale (mesh units)
    and the representation (``train.representation``, fitted to ``strands``)."""
    t = train_config
    rep = Representation(t["representation"], roots, scalp_center, scalp_radius).fit(strands)
    mean = prior_mean(strands, rep, t["mean"], t["scalp_lift"])
    Yc = rep.encode(strands) - mean
    scale = float(np.sqrt((Yc ** 2).mean()))
    if not scale > 0:
        raise GPLVMError("all training hairstyles are identical to the prior mean; nothing to learn")
    return Yc / scale, mean, scale, rep


# what train.py writes into a run directory (export.py adds decoder files; anything else is the user's)


def save_model(model, folder):
    """Write ``model.npz`` and ``model.json`` into ``folder`` (see the module docstring)."""
    os.makedirs(folder, exist_ok=True)
    gp = model.gplvm
    arrays = {"X": gp.X.detach().numpy(), "Y": gp.Y.numpy(), "mean": model.mean, "roots": model.roots,
              "scalp_center": model.scalp_center, "raw_noise": gp.raw_noise.detach().numpy()}
    arrays.update(model.representation.arrays())
    for name, p in gp.kernel.state_dict().items():
        arrays["kernel." + name] = p.detach().numpy()
    if gp.kind == "bayesian":  # q(X) variances and the inducing inputs
        arrays["Z"] = gp.Z.detach().numpy()
        arrays["raw_X_variance"] = gp.raw_X_variance.detach().numpy()
    atomic_savez(os.path.join(folder, "model.npz"), **arrays)
    S, P = model.shape
    write_json(os.path.join(folder, "model.json"), {
        "format": FORMAT, "artcg_version": __version__, "kernel": model.kernel_spec,
        "model": gp.kind, "representation": model.representation.kind,
        "latent_dim": model.latent_dim, "ard": model.config["train"]["ard"], "prior": gp.prior,
        "noise_floor": gp.noise_floor, "noise_max": gp.noise_max, "standardise": getattr(gp, "standardise", False),
        "lengthscale_min": lengthscale_min(gp.kernel), "scale": model.scale, "roots": S, "points": P,
        "scalp_radius": model.scalp_radius, "names": model.names, "manifold": model.manifold.as_dict(),
        "hyperparameters": model.hyperparameters(), "config": json.loads(config_json(model.config)),
    })


def lengthscale_min(kernel):
    """The lengthscale floor of a kernel's stationary parts (latent units; 0 without any)."""
    return max([m.lengthscale_min for m in kernel.modules() if hasattr(m, "lengthscale_min")], default=0.0)


def _build(meta, arrays, kernel):
    """The saved model's GP, by ``kind``, with a placeholder noise (its raw value is loaded after)."""
    floor, ceiling = meta["noise_floor"], meta.get("noise_max")
    start = floor + 1.0 if ceiling is None else (floor + ceiling) / 2
    kind = meta.get("model")
    if kind == "bayesian":
        gp = BayesianGPLVM(arrays["Y"], arrays["X"], kernel, arrays["Z"], noise=start, noise_floor=floor,
                           noise_max=ceiling)
        with torch.no_grad():
            gp.raw_X_variance.copy_(torch.from_numpy(arrays["raw_X_variance"]))
        return gp
    if kind == "gplvm":
        return GPLVM(arrays["Y"], arrays["X"], kernel, noise=start, noise_floor=floor, noise_max=ceiling,
                     prior=meta["prior"], standardise=meta["standardise"])
    raise ValueError(f"unknown model kind {kind!r}; expected 'gplvm' or 'bayesian'")


def load_model(run_dir):
    """Read a model written by ``train.py`` (``RUN_DIR/model.npz`` + ``model.json``).

    Returns
    -------
    HairModel
    """
    run_dir = os.fspath(run_dir)
    recover_run(run_dir)  # a train.py killed mid-swap left the run in .NAME.old-*/run: it is moved back
    if not os.path.exists(run_dir):
        raise InputError(f"{run_dir}: no such run directory; train one with python train.py")
    if not os.path.isdir(run_dir):
        raise InputError(f"{run_dir}: is a file; give the run directory train.py wrote")
    jpath, npath = os.path.join(run_dir, "model.json"), os.path.join(run_dir, "model.npz")
    for p in (jpath, npath):
        if not os.path.isfile(p):
            raise InputError(f"{run_dir}: no {os.path.basename(p)}; is this a run directory written by train.py?")
    try:
        with open(jpath, "rb") as f:
            meta = json.loads(f.read())
    except (ValueError, RecursionError) as exc:  # also bad UTF-8, 5,000-digit numbers, deep nesting
        raise InputError(f"{jpath}: not valid JSON ({type(exc).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        found = meta.get("format") if isinstance(meta, dict) else type(meta).__name__
        raise InputError(f"{jpath}: unknown model format {found!r}, expected {FORMAT!r} "
                         "(re-train it with this artcg's train.py)")
    arrays = read_npz(npath, "model .npz", "re-train it with train.py")
    _check_model_file(jpath, npath, meta, arrays)
    try:
        kernel = make_kernel(meta["kernel"], meta["latent_dim"], meta["ard"], meta["lengthscale_min"])
        gp = _build(meta, arrays, kernel)
        with torch.no_grad():
            gp.raw_noise.copy_(torch.from_numpy(arrays["raw_noise"]))
        kernel.load_state_dict({k[len("kernel."):]: torch.from_numpy(v) for k, v in arrays.items()
                                if k.startswith("kernel.")})
        rep = Representation(meta["representation"], arrays["roots"], arrays["scalp_center"],
                             float(meta["scalp_radius"]), arrays.get("representation.axes"),
                             arrays.get("representation.reach"))
        model = HairModel(gp, arrays["mean"], float(meta["scale"]), arrays["roots"], arrays["scalp_center"],
                          float(meta["scalp_radius"]), list(meta["names"]), meta["config"], meta["kernel"],
                          manifold=Window.from_dict(meta["manifold"]), representation=rep)
        # one decode at a training point: a model that loads must also work
        if not np.isfinite(model.predict(model.X[:1])[0]).all():
            raise ValueError("it decodes to non-finite strands")
        return model
    except (KeyError, TypeError, ValueError, RuntimeError, IndexError, GPLVMError) as exc:
        raise InputError(f"{run_dir}: model.json and model.npz do not make a model ({type(exc).__name__}: {exc}); "
                         "re-train it with train.py") from None


def _check_model_file(jpath, npath, meta, arrays):
    """Every top-level field of a model file: present, of its type, in range (InputError naming it)."""
    def real(v, positive=False):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and \
            (v > 0 if positive else v >= 0)

    fields = {"kernel": lambda v: isinstance(v, str) and v,
              "latent_dim": lambda v: isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 64,
              "ard": lambda v: isinstance(v, bool), "lengthscale_min": real,
              "representation": lambda v: v in ("world", "root_frame"),
              "scalp_radius": lambda v: real(v, True), "scale": lambda v: real(v, True),
              "names": lambda v: isinstance(v, list) and v and all(isinstance(x, str) for x in v),
              "config": lambda v: isinstance(v, dict), "manifold": lambda v: isinstance(v, dict)}
    for key, ok in fields.items():
        if key not in meta or not ok(meta[key]):
            raise InputError(f"{jpath}: field {key!r} is missing or invalid ({meta.get(key)!r:.60}); "
                             "re-train it with train.py")
    checked(resolved(meta["config"]), f"{jpath}: config")
    for key in ("roots", "scalp_center", "mean", "raw_noise"):
        a = arrays.get(key)
        if a is None or a.dtype.kind not in "fi" or not np.isfinite(a).all():
            raise InputError(f"{npath}: array {key!r} is missing or not finite numbers; re-train it with train.py")
    if (arrays["roots"].ndim != 2 or arrays["roots"].shape[1] != 3 or len(arrays["roots"]) < 1
            or arrays["scalp_center"].shape != (3,)):
        raise InputError(f"{npath}: roots must be (S >= 1, 3) and scalp_center (3,); re-train it with train.py")
    # the arrays' shapes against each other: X (n, q), Y (n, d), mean (d,) with d = S * P * 3
    S, d = len(arrays["roots"]), arrays["mean"].shape[0] if arrays["mean"].ndim == 1 else -1
    X, Y = arrays.get("X"), arrays.get("Y")
    shapes_ok = (X is not None and Y is not None and X.ndim == 2 and X.shape[1] == meta["latent_dim"]
                 and Y.ndim == 2 and Y.shape == (X.shape[0], d) and d > 0 and d % (3 * S) == 0
                 and d // (3 * S) >= 2 and arrays["raw_noise"].shape == ())
    if shapes_ok and meta["representation"] == "root_frame":
        P = d // (3 * S)
        axes, reach = arrays.get("representation.axes"), arrays.get("representation.reach")
        shapes_ok = (axes is not None and reach is not None and axes.shape == (S, P - 1, 3, 3)
                     and reach.shape == (S, P - 1))
    if not shapes_ok:
        raise InputError(f"{npath}: its arrays' shapes do not fit together (X {_shape(X)}, Y {_shape(Y)}, mean "
                         f"{arrays['mean'].shape}, roots {arrays['roots'].shape}, latent_dim {meta['latent_dim']}); "
                         "re-train it with train.py")


def _shape(a):
    return None if a is None else a.shape
