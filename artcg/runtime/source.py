"""A model to generate from, whatever its file: :class:`Source` opens a run directory (the torch
model; exact gradients for projection) or a ``decoder.onnx`` (onnxruntime only) behind one interface
(``decode``, ``project``, the manifold and the metadata hosts need), so the ``artcg`` command and
hosts work with either. Hair itself is made by :class:`artcg.runtime.generator.Generator`.
"""

from __future__ import annotations

import os

import numpy as np

from ..config import checked, resolved
from ..files import InputError
from ..model.projection import (LIKELIHOOD_WEIGHT, STARTS, choose, latent_step, masked_distance, selection_candidates,
                                start_candidates)
from .decoder import Runtime


class Source:
    """A trained model to decode from: ``decode``, ``project`` and the metadata hosts need."""

    def __init__(self, path):
        path = os.fspath(path)
        self.path = path
        if os.path.isdir(path) and path.lower().endswith(".onnx"):
            raise InputError(f"{path}: is a folder, not a decoder file (export.py writes one)")
        if os.path.isdir(path):
            from ..model.hair_model import load_model
            self.model = load_model(path)
            self.runtime = None
            m = self.model
            self.latent_dim, self.names, self.training_latent = m.latent_dim, list(m.names), m.X
            self.scalp_center, self.scalp_radius, self.roots = m.scalp_center, m.scalp_radius, m.roots
            self.config, self.manifold = checked(resolved(m.config), f"{path}: the model's config"), m.manifold
        elif os.path.isfile(path) and path.lower().endswith(".onnx"):
            self.model = None
            self.runtime = rt = Runtime(path)
            self.latent_dim, self.names, self.training_latent = rt.latent_dim, rt.names, rt.training_latent
            self.scalp_center, self.scalp_radius, self.roots = rt.scalp_center, rt.scalp_radius, rt.roots
            self.config, self.manifold = checked(resolved(rt.meta.get("config")), f"{path}: the decoder's config"), rt.window
        elif not os.path.exists(path):
            raise InputError(f"{path}: no such run directory or decoder file")
        else:
            raise InputError(f"{path}: not a run directory (train.py) or a .onnx decoder (export.py)")

    def decode(self, latent, plausibility=False):
        """strands (B, S, P, 3), variance (B,), likelihood (B,) (and plausibility (B,)) for latent (B, q)."""
        if self.model is not None:
            return self.model.predict(np.atleast_2d(np.asarray(latent, np.float64)), plausibility)
        return tuple(np.asarray(a, np.float64) for a in self.runtime.decode(latent, plausibility))

    def manifold_image(self):
        """The manifold image (PIL) of the window ``self.manifold`` (:class:`artcg.model.manifold.Window`)."""
        from PIL import Image
        if self.model is not None:
            from ..model.plots import manifold_image
            return manifold_image(self.model)
        png = self.runtime.manifold_image_path()
        if not png or not os.path.isfile(png):
            raise InputError(f"{self.path}: its manifold image {png!r} is missing; re-run export.py")
        return Image.open(png).convert("RGB")

    def likelihood_grid(self, n=128):
        """Normalised likelihood (n, n) at the pixel centres of an n x n grid over the manifold window.

        Row 0 is the top, like the manifold image (whose own pixels carry markers and labels).
        """
        latent = self.manifold.grid(n)
        if self.model is not None:
            import torch
            post = self.model.posterior
            with torch.no_grad():
                z = torch.from_numpy(latent)
                lik = post.likelihood(z, post.variance(z)).numpy()
            return lik.reshape(n, n)
        return self.runtime.likelihood_grid(n)

    def project(self, strands, meshes=None):
        """Latent points (m, q) and likelihoods (m,) of hairstyles (m, S, P, 3); ``meshes``: each one's
        hair mesh as (vertices (V, 3), triangles (F, 3)), whose silhouette the projection matches (else
        the strands')."""
        strands = np.asarray(strands, np.float64)
        if self.model is not None:
            return self.model.project(strands, meshes=meshes)
        return _project_onnx(self, strands, meshes=meshes)


def _project_onnx(source, strands, starts=None, likelihood_weight=None, meshes=None):
    """Projection with onnxruntime alone, as :meth:`artcg.model.hair_model.HairModel.project`: the
    objective of :func:`artcg.model.gp.project`, the mean squared point distance (scalp radii) between
    the decoded and the given strands over the roots whose given strand is real, plus
    ``likelihood_weight * (1 - likelihood)``; the same deterministic starts (the training latents
    nearest by that distance, midpoints of their pairs, a small grid over the training latents),
    evaluated at once, then Nelder-Mead from the best ``starts``; then the same choice by silhouette
    (:func:`artcg.model.projection.choose`)."""
    from scipy.optimize import minimize

    starts = STARTS if starts is None else starts
    weight = LIKELIHOOD_WEIGHT if likelihood_weight is None else float(likelihood_weight)
    X = np.asarray(source.training_latent, np.float64)
    train = source.decode(X)[0]
    r = float(source.scalp_radius)
    step = latent_step(X)

    def decode(z):
        decoded, _, lik = source.decode(z)[:3]
        return decoded, lik
    out = []
    for k, y in enumerate(np.asarray(strands, np.float64)):
        real = np.linalg.norm(np.diff(y, axis=-2), axis=-1).sum(-1) > 1e-9 * r

        def dist(decoded):  # (B, S, P, 3) -> (B,)
            return masked_distance(decoded, y, real, r)

        def objective(z):  # (B, q) -> (B,)
            decoded, _, lik = source.decode(np.atleast_2d(z))[:3]
            return dist(decoded) + weight * (1.0 - lik)

        cand = start_candidates(X, dist(train))
        first = objective(cand)
        ends = []
        for i in np.argsort(first, kind="stable")[:starts]:
            res = minimize(lambda z: float(objective(z)[0]), cand[i], method="Nelder-Mead",
                           options={"xatol": 1e-4, "fatol": 1e-9, "maxiter": 400 * source.latent_dim})
            ends.append((float(res.fun), res.x) if res.fun < first[i] else (float(first[i]), cand[i]))
        optima = np.array([x for _, x in sorted(ends, key=lambda t: t[0])])
        out.append(choose(decode, selection_candidates(X, dist(train), optima), y, source.scalp_center, r, step,
                          None if meshes is None else meshes[k]))
    latent = np.array(out)
    return latent, source.decode(latent)[2]
