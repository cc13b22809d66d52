"""Leave-one-out reconstruction error of every kernel on the MakeHuman library.

    python benchmarks/loo_kernels.py [--mirror] [--latent-dim 2] [--kernels rbf,linear,...] [--model gplvm|bayesian]

Each hairstyle is left out in turn (with its mirrored copy when --mirror), a
model is trained on the rest with the default config and the given kernel,
the left-out style is projected into its latent space and decoded; the error
is the mean per-point distance in scalp radii. ``linear`` is probabilistic
PCA, the baseline; ``mean`` predicts the mean hairstyle for everything (the
floor any model must beat). Two oracle rows, which look at the left-out style,
bound what decoding blends of training styles can give: ``nearest`` is the
closest remaining style, ``blend`` the best blend of any two remaining styles
(weights 0, 0.05, ..., 1) in the model's representation (``train.representation``,
fitted to the remaining styles) and in world points. A GP-LVM's decode is such a
blend, so a LOO error far below ``blend`` is not to be expected.
Needs ../shared/data/makehuman-hair.
"""

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg.config import load_config  # noqa: E402
from artcg.extraction.dataset import extract  # noqa: E402
from artcg.model.evaluate import leave_one_out, loo_groups, point_distance, reconstruction  # noqa: E402
from artcg.model.representation import Representation  # noqa: E402
from artcg.model.training import train_model  # noqa: E402

SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
KERNELS = "linear,rbf,exponential,matern32,matern52,rbf+linear,rbf+bias"


def mean_baseline(strands, names):
    errs = []
    for group in loo_groups(names):
        rest = np.setdiff1d(np.arange(len(strands)), group)
        errs.extend(point_distance(strands[rest].mean(0)[None], strands[group]))
    return float(np.mean(errs))


def blend_bounds(strands, roots, center, radius, names, kind, steps=21):
    """Oracle LOO errors (mean over styles, scalp radii): nearest remaining style, and the best blend
    (1 - w) a + w b of two remaining styles, in features of representation ``kind`` and in world points."""
    w = np.linspace(0.0, 1.0, steps)[:, None]
    nearest, feature, world = [], [], []
    for group in loo_groups(names):
        rest = np.setdiff1d(np.arange(len(strands)), group)
        rep = Representation(kind, roots, center, radius).fit(strands[rest])
        f = rep.encode(strands[rest])
        pairs = [(a, b) for i, a in enumerate(range(len(rest))) for b in range(i + 1, len(rest))]
        for i in group:
            target = strands[i][None]
            nearest.append(point_distance(strands[rest], target).min())
            best_f = best_w = np.inf
            for a, b in pairs:
                fb = (1.0 - w) * f[a] + w * f[b]                                  # (steps, d)
                best_f = min(best_f, point_distance(rep.decode(fb), target).min())
                sb = (1.0 - w[..., None, None]) * strands[rest[a]] + w[..., None, None] * strands[rest[b]]
                best_w = min(best_w, point_distance(sb, target).min())
            feature.append(best_f)
            world.append(best_w)
    return {"nearest": float(np.mean(nearest)) / radius, "blend": float(np.mean(feature)) / radius,
            "blend_world": float(np.mean(world)) / radius}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mirror", action="store_true")
    ap.add_argument("--latent-dim", type=int, default=2)
    ap.add_argument("--kernels", default=KERNELS)
    ap.add_argument("--model", choices=("gplvm", "bayesian"), default="gplvm")
    ap.add_argument("--prior", action="store_true", help="GP-LVM with the N(0, I) prior on X (MAP)")
    args = ap.parse_args()
    mh, head = os.path.join(SHARED, "makehuman-hair"), os.path.join(SHARED, "makehuman-head.obj")
    if not os.path.isdir(mh):
        sys.exit(f"{mh} not found: this benchmark needs the MakeHuman meshes in ../shared")
    cfg = load_config(os.path.join(ROOT, "configs", "default.toml"))
    ds = extract([mh], cfg, head=head, mirror=args.mirror)
    strands, names, r = ds.strands.astype(np.float64), list(ds.names), ds.scalp_radius
    print(f"MakeHuman: {len(names)} hairstyles x {strands.shape[1] * strands.shape[2] * 3:,} values, "
          f"q = {args.latent_dim}, model {args.model}{' (MAP)' if args.prior else ''}; errors in scalp radii")
    base = mean_baseline(strands, names)
    print(f"{'kernel':<14} {'LOO':>8} {'vs linear':>10} {'train err':>10} {'nll':>12} {'s':>6}  per style (LOO)")
    print(f"{'mean':<14} {base:>8.4f}")
    bound = blend_bounds(strands, ds.roots, ds.scalp_center, r, names, cfg["train"]["representation"])
    print(f"{'nearest':<14} {bound['nearest']:>8.4f}   oracle: the closest remaining style")
    print(f"{'blend':<14} {bound['blend']:>8.4f}   oracle: best two-style blend, {cfg['train']['representation']} "
          f"features ({(bound['blend'] / bound['nearest'] - 1) * 100:+.1f} % vs nearest); in world points "
          f"{bound['blend_world']:.4f} ({(bound['blend_world'] / bound['nearest'] - 1) * 100:+.1f} %)")
    rows = {}
    for spec in args.kernels.split(","):
        cfg["train"].update(kernel=spec, latent_dim=args.latent_dim, model=args.model, prior=args.prior)
        t0 = time.perf_counter()
        model, hist = train_model(strands, ds.roots, ds.scalp_center, r, names, cfg)
        train_err = reconstruction(model, strands).mean() / r
        loo = leave_one_out(strands, ds.roots, ds.scalp_center, r, names, cfg)
        rows[spec] = loo["mean_radii"]
        rel = "" if "linear" not in rows else f"{(loo['mean_radii'] / rows['linear'] - 1) * 100:+.1f} %"
        per = " ".join(f"{p['name'][:8]}={p['error_radii']:.3f}" for p in loo["per_style"])
        print(f"{spec:<14} {loo['mean_radii']:>8.4f} {rel:>10} {train_err:>10.4f} {hist['final_loss']:>12.1f} "
              f"{time.perf_counter() - t0:>6.1f}  {per}", flush=True)
    best = min(rows, key=rows.get)
    print(f"loo_kernels: best={best} loo={rows[best]:.4f} linear={rows.get('linear', float('nan')):.4f} "
          f"mean={base:.4f} nearest={bound['nearest']:.4f} blend={bound['blend']:.4f} "
          f"blend_world={bound['blend_world']:.4f}")


if __name__ == "__main__":
    main()
