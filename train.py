"""Train a GP-LVM on hair strands: the latent space artists browse.

    python train.py --kernel rbf
    python train.py --kernel rbf+linear --data mh.npz --out runs/mh-rbf-linear
    python train.py --data ../shared/data/makehuman-hair --head ../shared/data/makehuman-head.obj

With no --data, trains on the embedded default data: a synthetic library of 30
hairstyles from data_tools/synth.py (seed 0), generated and extracted once and
cached under data/. RUN_DIR (default runs/<kernel>) receives model.npz +
model.json (read with artcg.load_model), metrics.json, manifold.png and
loss.png; it is written under a temporary name and renamed at the end, so a
failed run leaves no half-written directory.
"""

import argparse
import json
import os
import shutil
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, ROOT)

from artcg.config import ConfigError, generative_part, load_config  # noqa: E402
from artcg.dataset import (MESH_EXTENSIONS, TIME_LIMIT, describe, extract, load_dataset,  # noqa: E402
                           synthetic_dataset)
from artcg.evaluate import leave_one_out, reconstruction  # noqa: E402
from artcg.gp import GPLVMError  # noqa: E402
from artcg.kernels import make_kernel  # noqa: E402
from artcg.files import (InputError, OLD_TAG, TMP_TAG, check_output, recover_run, run_folder,  # noqa: E402
                         save_png, unlock_folder, write_json)
from artcg.model import RUN_FILES, save_model  # noqa: E402
from artcg.training import check_training_data, train_model  # noqa: E402
from artcg.plots import loss_image, manifold_image  # noqa: E402

DEFAULT_DATA = os.path.join(ROOT, "data")
DEFAULT_COUNT, DEFAULT_SEED = 30, 0


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--model", choices=("gplvm", "bayesian"),
                    help="gplvm (MAP / maximum likelihood X) or bayesian (variational q(X), inducing inputs)")
    ap.add_argument("--inducing", type=int, help="inducing inputs of the Bayesian GP-LVM (default 10)")
    ap.add_argument("--kernel", help="rbf, exponential, linear, matern32, matern52, bias, white or a sum (rbf+linear)")
    ap.add_argument("--data", help="dataset .npz (data_tools/extract.py) or a folder of meshes; "
                                   "default: the embedded synthetic library")
    ap.add_argument("--head", help="reference head mesh, for --data given as meshes")
    ap.add_argument("--mirror", action="store_true", default=None, help="add mirrored copies (mesh folders)")
    ap.add_argument("--config", help="TOML config (default: built-in = configs/default.toml)")
    ap.add_argument("--latent-dim", type=int, help="latent dimension q (default 2)")
    ap.add_argument("--seed", type=int)
    ap.add_argument("--out", help="run directory (default runs/<kernel>)")
    ap.add_argument("--adam-iters", type=int)
    ap.add_argument("--lbfgs-iters", type=int)
    ap.add_argument("--restarts", type=int, help="extra optimiser starts; the best optimum is kept")
    ap.add_argument("--mean", choices=("data", "scalp"), help="prior mean of the strands")
    ap.add_argument("--prior", action="store_true", default=None, help="N(0, I) prior on X (MAP)")
    ap.add_argument("--no-loo", action="store_true", help="skip the leave-one-out evaluation")
    ap.add_argument("--force", action="store_true",
                    help="retrain into a run directory that holds other files (they are kept in the new run)")
    return ap.parse_args(argv)


def fail(msg):
    print(f"error: {msg}", file=sys.stderr)
    return 1


EXPORT_PREFIX = "decoder"  # export.py's decoder.onnx and its images: they belong to the old model


def main(argv=None):
    args = parse_args(argv)
    t_start = time.perf_counter()

    # 1. The config: a plain TOML file over the defaults; command-line options win.
    options = {"model": args.model, "inducing": args.inducing, "kernel": args.kernel, "latent_dim": args.latent_dim, "seed": args.seed, "mean": args.mean,
               "prior": args.prior, "adam_iters": args.adam_iters, "lbfgs_iters": args.lbfgs_iters,
               "restarts": args.restarts}
    try:
        cfg = load_config(args.config, {"train": {k: v for k, v in options.items() if v is not None}})
    except ConfigError as exc:
        return fail(exc)
    t = cfg["train"]
    name = t["kernel"].replace("+", "-") + ("-bayesian" if t["model"] == "bayesian" else "")
    out = os.path.abspath(args.out or os.path.join(ROOT, "runs", name))

    # 2. Checks that need no data, so a typo costs nothing.
    try:
        make_kernel(t["kernel"], t["latent_dim"], t["ard"])
    except ValueError as exc:
        return fail(exc)
    if os.path.exists(out) and not os.path.isdir(out):
        return fail(f"{out} is a file; --out is the run directory to write, choose another name")
    if os.path.exists(out) and not os.path.isfile(os.path.join(out, "model.json")) and os.listdir(out):
        return fail(f"{out} exists and is not a run directory; choose another --out")
    try:  # a read-only folder is found now, not after the training
        check_output(os.path.join(out if os.path.isdir(out) else os.path.dirname(out), "model.json"),
                     what="run directory")
    except InputError as exc:
        return fail(exc)
    recover_run(out)  # what a killed train.py left: the previous run moved back, half-written runs removed
    # a retrain replaces the run's own files; anything else there (the explorer's activity.jsonl, notes)
    # is the user's: refuse to touch it unless --force, which carries it over into the new run
    user_files = sorted(f for f in (os.listdir(out) if os.path.isdir(out) else [])
                        if f not in RUN_FILES and not f.startswith(EXPORT_PREFIX))
    if user_files and not args.force:
        return fail(f"{out} holds files a retrain would lose: {', '.join(user_files)}; move them, choose another "
                    "--out, or pass --force to retrain and keep them in the new run")

    # 3. The data: generative inputs (n, S, P, 3) in mesh units.
    if args.data is not None and not os.path.exists(args.data):
        return fail(f"{args.data}: no such dataset .npz, mesh file or folder of meshes")
    if os.path.isfile(args.data or "") and not args.data.lower().endswith((".npz",) + MESH_EXTENSIONS):
        return fail(f"{args.data}: neither a dataset .npz (data_tools/extract.py) nor a mesh file "
                    f"({', '.join(MESH_EXTENSIONS)})")
    try:
        if args.data is None:
            ds, source = synthetic_dataset(DEFAULT_DATA, DEFAULT_COUNT, DEFAULT_SEED, cfg, progress=True)
        elif os.path.isfile(args.data) and args.data.lower().endswith(".npz"):
            ds, source = load_dataset(args.data), args.data
            if args.config is None:
                cfg.update({k: v for k, v in ds.config.items() if k != "train" and k in cfg})
            elif generative_part(ds.config) != generative_part(cfg):
                diff = [f"{table}.{key}" for table, values in generative_part(cfg).items() for key in values
                        if ds.config.get(table, {}).get(key) != values[key]]
                return fail(f"{args.data} was extracted with another config than {args.config} "
                            f"(differs in {', '.join(diff)}); re-extract it with data_tools/extract.py "
                            f"--config {args.config}, or leave out --config to use the dataset's")
        else:
            # skipped files and meshes that do not look like hair are said as they come
            ds = extract([args.data], cfg, head=args.head, mirror=args.mirror, progress=True,
                         time_limit=TIME_LIMIT, on_mesh=lambda r: ("error" in r or r["warnings"]) and print(describe(r), file=sys.stderr))
            source = args.data
    except InputError as exc:
        return fail(exc)
    strands = ds.strands.astype(np.float64)
    n, S, P, _ = strands.shape
    try:
        check_training_data(strands, t["latent_dim"], source)
    except GPLVMError as exc:
        return fail(exc)
    print(f"data: {source}: {n} hairstyles x {S} roots x {P} points = {S * P * 3:,} values")

    # 4. Train: PCA initialisation, Adam then L-BFGS (and a straight L-BFGS start), best kept.
    try:
        model, history = train_model(strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg,
                                     progress=True)
    except GPLVMError as exc:
        return fail(exc)
    gp = model.gplvm
    print(f"trained {t['kernel']} (q={t['latent_dim']}): objective {history['final_loss']:.6g}, "
          f"noise {gp.noise.item():.4g}, {history['adam_iters']} Adam + {history['lbfgs_iters']} L-BFGS iterations "
          f"in {history['adam_seconds'] + history['lbfgs_seconds']:.2f} s")
    if gp.noise_at_floor():
        print(f"warning: the noise variance reached its floor ({gp.noise_floor:g}): a degenerate optimum that "
              "interpolates the data; raise train.noise_floor or use fewer latent dimensions", file=sys.stderr)

    # 5. Evaluate: training reconstruction, leave-one-out (each style projected into a model without it).
    radius = ds.scalp_radius
    recon = reconstruction(model, strands)
    loo = None
    if not args.no_loo:
        try:
            loo = leave_one_out(strands, ds.roots, ds.scalp_center, radius, list(ds.names), cfg, progress=True)
            print(f"leave-one-out error: {loo['mean_radii']:.4f} scalp radii ({loo['mean_units']:.4g} mesh units); "
                  f"baselines: nearest training style {loo['nearest_radii']:.4f}, mean style "
                  f"{loo['mean_style_radii']:.4f}")
        except GPLVMError as exc:
            loo = {"skipped": str(exc)}
            print(f"leave-one-out skipped: {exc}", file=sys.stderr)

    # 6. Write the run directory under a temporary name, then rename it into place.
    parent = os.path.dirname(out)
    try:  # locked while this process lives: other commands' recover_run leaves it alone
        os.makedirs(parent, exist_ok=True)
        tmp, tmp_lock = run_folder(out, TMP_TAG)
    except OSError as exc:
        return fail(f"{out}: cannot write the run directory ({exc.strerror or exc})")
    old = old_lock = None
    try:
        save_png(manifold_image(model), os.path.join(tmp, "manifold.png"))
        save_png(loss_image(history), os.path.join(tmp, "loss.png"))
        save_model(model, tmp)
        metrics = {
            "model": t["model"], "kernel": t["kernel"], "latent_dim": t["latent_dim"], "n": n, "values": S * P * 3, "data": source,
            "names": list(map(str, ds.names)), "nll": gp.nll().item(), "objective": history["final_loss"],
            "noise": gp.noise.item(), "noise_at_floor": gp.noise_at_floor(), "jitter": model.posterior.jitter,
            "hyperparameters": model.hyperparameters(),
            "phases": {"adam": {"iterations": history["adam_iters"], "seconds": history["adam_seconds"]},
                       "lbfgs": {"iterations": history["lbfgs_iters"], "evaluations": history["lbfgs_evals"],
                                 "seconds": history["lbfgs_seconds"]}},
            "starts": {"objectives": history["restart_losses"], "kept": history["start"]},
            "train_reconstruction": {"mean_units": float(recon.mean()), "mean_radii": float(recon.mean() / radius),
                                     "per_style": dict(zip(map(str, ds.names), (recon / radius).tolist()))},
            "loo": loo, "seconds_total": time.perf_counter() - t_start,
        }
        write_json(os.path.join(tmp, "metrics.json"), metrics)
        for f in user_files:  # --force: the user's files move into the new run
            os.replace(os.path.join(out, f), os.path.join(tmp, f))
        if os.path.exists(out):
            old, old_lock = run_folder(out, OLD_TAG)
            os.replace(out, os.path.join(old, "run"))
        os.replace(tmp, out)
        if old:
            shutil.rmtree(old)
    except BaseException as exc:
        if old and not os.path.exists(out):  # the swap failed half-way: the previous run goes back
            os.replace(os.path.join(old, "run"), out)
            shutil.rmtree(old, ignore_errors=True)
        for f in user_files:  # and so do the user's files (--force), before the temporary run is removed
            if os.path.exists(os.path.join(tmp, f)) and os.path.isdir(out):
                os.replace(os.path.join(tmp, f), os.path.join(out, f))
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(exc, OSError):  # a full disk, a folder made read-only meanwhile
            return fail(f"{out}: cannot write the run directory ({exc.strerror or exc}); the previous run, "
                        "if any, is unchanged")
        raise
    finally:
        unlock_folder(tmp_lock)
        unlock_folder(old_lock)
    print(f"wrote {out}: model.npz, model.json, metrics.json, manifold.png, loss.png "
          f"(train error {recon.mean() / radius:.4f} scalp radii)")
    print(json.dumps({"nll": metrics["nll"], "loo_radii": (loo or {}).get("mean_radii")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
