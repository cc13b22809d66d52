"""How well a hair model reproduces hairstyles: training reconstruction and leave-one-out.

Errors are mean per-point distances: the Euclidean distance between
corresponding strand points, averaged over all S roots x P points (collapsed
"no hair" strands included), in mesh units and in scalp radii.
"""

from __future__ import annotations

import numpy as np

from .training import train_model


def point_distance(a, b):
    """(m,) mean per-point distance between strand sets (m, S, P, 3), mesh units."""
    return np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64), axis=-1).mean(axis=(-1, -2))


def reconstruction(model, strands):
    """Per-hairstyle error (n,) of decoding the training latent points, mesh units."""
    return point_distance(model.predict(model.X)[0], strands)


def loo_groups(names):
    """Hairstyles left out together: a style and its ``_mirror`` copy (else the mirror leaks it)."""
    keys = [str(n)[:-len("_mirror")] if str(n).endswith("_mirror") else str(n) for n in names]
    order = list(dict.fromkeys(keys))
    return [[i for i, k in enumerate(keys) if k == g] for g in order]


def leave_one_out(strands, roots, scalp_center, scalp_radius, names, config, progress=False):
    """Leave-one-out reconstruction error.

    Each hairstyle (with its mirrored copy, if any) is left out in turn; a
    model is trained on the rest with the same config, the left-out style is
    projected into its latent space (:meth:`artcg.model.hair_model.HairModel.project`) and decoded.
    Two baselines are measured the same way: the *nearest* remaining training
    style (by the same mean per-point distance: what picking the closest
    example gives), and the *mean style* (the remaining model's prior mean,
    decoded: what a model that learned nothing gives).

    Returns
    -------
    dict with ``mean_units``, ``mean_radii``, ``nearest_radii``, ``mean_style_radii``
    and ``per_style``: a list of ``{name, error_units, error_radii, nearest,
    nearest_radii, mean_style_radii, latent, likelihood}``.
    """
    strands = np.asarray(strands, np.float64)
    groups = loo_groups(names)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(groups), desc="leave-one-out", unit="style", leave=False)
    per_style = []
    for group in groups:
        keep = np.setdiff1d(np.arange(len(strands)), group)
        model, _ = train_model(strands[keep], roots, scalp_center, scalp_radius, [names[i] for i in keep], config)
        latent, lik = model.project(strands[group])
        err = point_distance(model.predict(latent)[0], strands[group])
        mean_style = model.representation.decode(model.mean[None])
        for j, i in enumerate(group):
            near = point_distance(strands[keep], strands[i][None])
            per_style.append({"name": str(names[i]), "error_units": float(err[j]),
                              "error_radii": float(err[j] / scalp_radius),
                              "nearest": str(names[keep[int(np.argmin(near))]]),
                              "nearest_radii": float(near.min() / scalp_radius),
                              "mean_style_radii": float(point_distance(mean_style, strands[i][None])[0] / scalp_radius),
                              "latent": latent[j].tolist(), "likelihood": float(lik[j])})
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    errs = np.array([p["error_units"] for p in per_style])
    return {"mean_units": float(errs.mean()), "mean_radii": float(errs.mean() / scalp_radius),
            "nearest_radii": float(np.mean([p["nearest_radii"] for p in per_style])),
            "mean_style_radii": float(np.mean([p["mean_style_radii"] for p in per_style])),
            "per_style": per_style}
