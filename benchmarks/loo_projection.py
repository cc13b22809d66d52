"""Leave-one-out projection against the nearest training style, by silhouette IoU (issue 30).

    python benchmarks/loo_projection.py [--models DIR] [--cached] [--onnx] [--prior-weight W ...] [--before COMMIT]

For each of the 8 shared MakeHuman styles: a model is trained (``train_model``, default config) on the
other 7 and their mirrors (extraction ``mirror=True``), the left-out mesh, extracted as ``artcg project``
extracts it (the model's config and scalp sphere), is projected (``Source.project``: the run directory's
torch model, or with ``--onnx`` the onnxruntime path ``_project_onnx`` on the same model's features) and
decoded as ``artcg generate --head`` makes it (:class:`artcg.runtime.generator.Generator`, scalp repair
against the head). Its silhouette IoU against the left-out SOURCE mesh (reference ribbons of the
repaired real strands, benchmarks/fidelity.py's windows and masks) is compared with that of the
reconstruction of the training style nearest to it by strands (smallest mean per-point distance between
the two extracted strand vectors, collapsed strands included), decoded at its training latent.

The 8 models are written to ``--models`` (default runs/loo_projection/; ``--cached`` reuses them), and
every projection variant of a run compares on the same fits; ``--before COMMIT`` adds the projection of
that commit's artcg/model/gp.py as a variant. Also printed: the README leave-one-out figures
(metrics.json's ``loo``: mean per-point error of the decoded projection of each left-out style and its
mirror, against the nearest remaining style), from the same models. ``--prior-weight`` runs the
measurement for several weights of the projection's likelihood prior (the choice of
``artcg.model.gp.LIKELIHOOD_WEIGHT``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from benchmarks.fidelity import DECODED_REAL, SHARED, decode_repaired, extracted_items, scene  # noqa: E402
from artcg.extraction.fidelity import point_distance, reference_ribbons, silhouette_iou  # noqa: E402


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--models", default=os.path.join(ROOT, "runs", "loo_projection"), help="cached models")
    ap.add_argument("--cached", action="store_true",
                    help="reuse the models in --models (default: train them again, on this extraction)")
    ap.add_argument("--before", metavar="COMMIT",
                    help="also project with artcg/model/gp.py's project of that commit (same models)")
    ap.add_argument("--onnx", action="store_true", help="project with the onnxruntime path (_project_onnx)")
    ap.add_argument("--prior-weight", type=float, nargs="*", default=None,
                    help="likelihood prior weights to measure (default: the library's)")
    ap.add_argument("--all-roots", action="store_true",
                    help="for comparison: measure the distance over every root, collapsed ones included")
    ap.add_argument("--only", nargs="*", help="left-out styles to measure (default: all)")
    ap.add_argument("--strands-only", action="store_true",
                    help="project without the left-out mesh (its silhouette from its strands), as from a .npz")
    return ap.parse_args(argv)


def trained_models(ds, cfg, folder, retrain=True):
    """{style: run directory} of the 8 leave-one-out models (trained once, then read back)."""
    from artcg.model.evaluate import loo_groups
    from artcg.model.hair_model import save_model
    from artcg.model.training import train_model

    names = list(map(str, ds.names))
    out = {}
    for group in loo_groups(names):
        style = names[group[0]]
        run = os.path.join(folder, style)
        out[style] = run
        if os.path.isfile(os.path.join(run, "model.json")) and not retrain:
            continue
        keep = np.setdiff1d(np.arange(len(names)), group)
        t0 = time.perf_counter()
        model, _ = train_model(ds.strands[keep].astype(np.float64), ds.roots, ds.scalp_center, ds.scalp_radius,
                               [names[i] for i in keep], cfg)
        save_model(model, run)
        print(f"trained without {style} ({len(keep)} styles) in {time.perf_counter() - t0:.1f} s", flush=True)
    return out


def before_project(model, strands, commit):
    """Latent points of ``strands`` by HairModel.project as it was at ``commit`` (its gp.project, 3 starts)."""
    import subprocess
    import types

    import torch

    if commit not in _BEFORE:
        src = subprocess.check_output(["git", "-C", ROOT, "show", f"{commit}:artcg/model/gp.py"], text=True)
        mod = types.ModuleType("artcg.model._gp_before")
        mod.__package__ = "artcg.model"
        exec(compile(src, f"{commit}:artcg/model/gp.py", "exec"), mod.__dict__)
        _BEFORE[commit] = mod
    mean = torch.from_numpy(model.mean)

    def world(f):
        return model._features_to_strands(mean + model.scale * f) / model.scale
    latent = _BEFORE[commit].project(model.posterior, model.normalise(strands), model.X, model.gplvm.Y.numpy(),
                                     prior=model.gplvm.prior, starts=3, output=world)
    return latent, model.predict(latent)[2]


_BEFORE = {}


def main(argv=None):
    from artcg import extract
    from artcg.config import load_config
    from artcg.model import gp
    from artcg.model.evaluate import loo_groups
    from artcg.runtime.generator import Generator
    from artcg.runtime.source import Source, _project_onnx

    args = parse_args(argv)
    if args.all_roots:
        from artcg.model import hair_model
        hair_model.real_roots = lambda s, radius: np.ones(np.shape(s)[:2], bool)
    t_start = time.perf_counter()
    cfg = load_config()
    hair, head_path = os.path.join(SHARED, "makehuman-hair"), os.path.join(SHARED, "makehuman-head.obj")
    ds = extract([hair], cfg, head=head_path, mirror=True)
    names = list(map(str, ds.names))
    strands = ds.strands.astype(np.float64)
    runs = trained_models(ds, cfg, args.models, not args.cached)
    head, scalp, roots, rays = scene(head_path, cfg)
    files = [os.path.join(hair, f"{s}.obj") for s in runs]
    items = {it["name"]: it for it in extracted_items(files, cfg, head, scalp, roots, rays)}
    r = float(ds.scalp_radius)
    groups = {names[g[0]]: g for g in loo_groups(names)}
    weights = args.prior_weight if args.prior_weight is not None else [gp.LIKELIHOOD_WEIGHT]
    variants = ([(f"before ({args.before})", None)] if args.before else []) + [(f"prior weight {w:g}", w)
                                                                              for w in weights]
    results = {v: [] for v, _ in variants}
    for style, run in runs.items():
        if args.only and style not in args.only:
            continue
        source = Source(run)
        generator = Generator(source, source.config, head)
        it = items[style]
        # extracted as `artcg project` does: the model's config and scalp sphere
        assert np.allclose(it["strands"], strands[names.index(style)]), style
        train = source.model.training_strands()
        dist = [point_distance(it["strands"], t, r) for t in train]
        j = int(np.argmin(dist))
        sn, _, _ = decode_repaired(generator, source.training_latent[j])

        def iou(x):
            return silhouette_iou(it["mesh"], reference_ribbons(x, scalp.center, r, DECODED_REAL),
                                  it["windows"])["mean"]
        inn = iou(sn[0])
        # the oracle: the best reconstruction of any training style, picked by looking at the answer
        oracle = max(iou(decode_repaired(generator, x)[0][0]) for x in source.training_latent)
        group = groups[style]
        for variant, w in variants:
            def project(x, meshes=None):
                if w is None:
                    return before_project(source.model, x, args.before)
                gp.LIKELIHOOD_WEIGHT = w
                return _project_onnx(source, x, likelihood_weight=w, meshes=meshes) if args.onnx else \
                    source.project(x, meshes)
            z, _ = project(it["strands"][None], None if args.strands_only else [(it["mesh"].vertices, it["mesh"].faces)])
            s, lik, _ = decode_repaired(generator, z[0])
            ip = iou(s[0])
            # the README's leave-one-out figure: the style and its mirror projected, decoded raw
            zl, _ = project(strands[group])
            dec = source.decode(zl)[0]
            loo = [point_distance(dec[k], strands[i], r) for k, i in enumerate(group)]
            near = [min(point_distance(strands[i], t, r) for t in train) for i in group]
            results[variant].append((style, source.names[j], ip, inn, float(lik[0]),
                                     point_distance(s[0], it["strands"], r), dist[j], loo, near, oracle))
            print(f"  {style} {variant}: {ip:.3f} vs {inn:.3f} ({time.perf_counter() - t_start:.0f} s)", flush=True)
    for variant, rows in results.items():
        print(f"\n{variant}{' (onnx)' if args.onnx else ''}")
        print(f"{'style':12s} {'nearest':>16s} {'IoU proj':>8s} {'IoU near':>8s} {'lik':>5s} "
              f"{'dist proj':>9s} {'dist near':>9s} {'oracle':>6s}  result")
        for style, near, ip, inn, lik, dp, dn, _, _, orc in rows:
            print(f"{style:12s} {near:>16s} {ip:8.3f} {inn:8.3f} {lik:5.2f} {dp:9.3f} {dn:9.3f} {orc:6.3f}  "
                  f"{'win' if ip > inn else 'lose'}")
        wins = sum(ip > inn for _, _, ip, inn, *_ in rows)
        print(f"loo_projection: {variant.replace(' ', '_')} wins={wins}/{len(rows)} "
              f"iou_projection_mean={np.mean([x[2] for x in rows]):.3f} "
              f"iou_nearest_mean={np.mean([x[3] for x in rows]):.3f} iou_oracle_mean={np.mean([x[9] for x in rows]):.3f} "
              f"loo_radii={np.mean([e for x in rows for e in x[7]]):.4f} "
              f"nearest_radii={np.mean([e for x in rows for e in x[8]]):.4f} "
              f"seconds={time.perf_counter() - t_start:.0f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
