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

from artcg.config import (ConfigError, add_config_options, generative_part, load_config, overrides,  # noqa: E402
                          with_overrides)
from artcg.extraction.dataset import (INPUT_EXTENSIONS, TIME_LIMIT, describe, extract, load_dataset,  # noqa: E402
                           synthetic_dataset)
from artcg.model.evaluate import leave_one_out, reconstruction  # noqa: E402
from artcg.model.gp import GPLVMError  # noqa: E402
from artcg.model.kernels import make_kernel  # noqa: E402
from artcg.files import (RUN_FILES, InputError, OLD_TAG, TMP_TAG, check_output, recover_run, run_folder,  # noqa: E402
                         save_png, unlock_folder, write_json)
from artcg.model.hair_model import save_model  # noqa: E402
from artcg.model.training import check_training_data, train_model  # noqa: E402
from artcg.model.plots import loss_image, manifold_image  # noqa: E402

DEFAULT_DATA = os.path.join(ROOT, "data")
DEFAULT_COUNT, DEFAULT_SEED = 30, 0


TRAIN_ALIASES = ("--model", "--inducing", "--kernel", "--latent-dim", "--seed", "--adam-iters", "--lbfgs-iters",
                 "--restarts", "--mean", "--prior", "--mirror")


def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--data", help="dataset .npz (data_tools/extract.py) or a folder of meshes; "
                                   "default: the embedded synthetic library")
    ap.add_argument("--head", help="reference head mesh, for --data given as meshes")
    ap.add_argument("--config", help="TOML config (default: built-in = configs/default.toml)")
    ap.add_argument("--out", help="run directory (default runs/<kernel>)")
    ap.add_argument("--no-loo", action="store_true", help="skip the leave-one-out evaluation")
    ap.add_argument("--force", action="store_true",
                    help="retrain into a run directory that holds other files (they are kept in the new run)")
    add_config_options(ap, TRAIN_ALIASES)
    return ap.parse_args(argv)


class Refused(Exception):
    """A step of training cannot go on; the message says why and what to do."""


def fail(msg):
    print(f"error: {msg}", file=sys.stderr)
    return 1


EXPORT_PREFIX = "decoder"  # export.py's decoder.onnx and its images: they belong to the old model


def main(argv=None):
    args = parse_args(argv)
    t_start = time.perf_counter()
    try:
        cfg, out = settings(args)                          # 1. the config; where the run goes
        user_files = check_run_directory(out, args.force)  # 2. checks that need no data
        ds, source = training_data(args, cfg)              # 3. generative inputs (n, S, P, 3), mesh units
        model, history = fit(ds, source, cfg)              # 4. PCA/MDS start, L-BFGS (and Adam), best kept
        recon, loo = evaluate(model, ds, cfg, args.no_loo)  # 5. reconstruction and leave-one-out
        metrics = run_metrics(model, history, ds, source, recon, loo, t_start)
        write_run(out, model, history, metrics, user_files)  # 6. under a temporary name, then renamed
    except (Refused, ConfigError, InputError, GPLVMError) as exc:
        return fail(exc)
    print(f"wrote {out}: model.npz, model.json, metrics.json, manifold.png, loss.png "
          f"(train error {recon.mean() / ds.scalp_radius:.4f} scalp radii)")
    print(json.dumps({"nll": metrics["nll"], "loo_radii": (loo or {}).get("mean_radii")}))
    return 0


def settings(args):
    """The config (a plain TOML file over the defaults; --set and the flags win) and the run directory."""
    cfg = load_config(args.config, overrides(args))
    t = cfg["train"]
    try:
        make_kernel(t["kernel"], t["latent_dim"], t["ard"])  # a typo costs nothing
    except ValueError as exc:
        raise Refused(exc) from None
    name = t["kernel"].replace("+", "-") + ("-bayesian" if t["model"] == "bayesian" else "")
    return cfg, os.path.abspath(args.out or os.path.join(ROOT, "runs", name))


def check_run_directory(out, force):
    """Refuse an --out that is a file, a folder of something else, or read-only; recover what a killed
    train.py left there. Returns the user's files in it, which a retrain keeps only with --force."""
    if os.path.exists(out) and not os.path.isdir(out):
        raise Refused(f"{out} is a file; --out is the run directory to write, choose another name")
    if os.path.exists(out) and not os.path.isfile(os.path.join(out, "model.json")) and os.listdir(out):
        raise Refused(f"{out} exists and is not a run directory; choose another --out")
    # a read-only folder is found now, not after the training
    check_output(os.path.join(out if os.path.isdir(out) else os.path.dirname(out), "model.json"),
                 what="run directory")
    recover_run(out)  # what a killed train.py left: the previous run moved back, half-written runs removed
    # a retrain replaces the run's own files; anything else there (the explorer's activity.jsonl, notes)
    # is the user's: refuse to touch it unless --force, which carries it over into the new run
    user_files = sorted(f for f in (os.listdir(out) if os.path.isdir(out) else [])
                        if f not in RUN_FILES and not f.startswith(EXPORT_PREFIX))
    if user_files and not force:
        raise Refused(f"{out} holds files a retrain would lose: {', '.join(user_files)}; move them, choose another "
                      "--out, or pass --force to retrain and keep them in the new run")
    return user_files


def training_data(args, cfg):
    """(Dataset, where it came from): the embedded synthetic library, a dataset .npz (whose extraction
    config must match --config) or a folder of meshes extracted now. ``cfg`` takes a dataset's
    extraction tables when no --config is given."""
    data = args.data
    if data is not None and not os.path.exists(data):
        raise Refused(f"{data}: no such dataset .npz, mesh file or folder of meshes")
    if os.path.isfile(data or "") and not data.lower().endswith((".npz",) + INPUT_EXTENSIONS):
        raise Refused(f"{data}: neither a dataset .npz (data_tools/extract.py) nor a mesh file "
                      f"({', '.join(INPUT_EXTENSIONS)})")
    if data is None:
        ds, source = synthetic_dataset(DEFAULT_DATA, DEFAULT_COUNT, DEFAULT_SEED, cfg, progress=True)
    elif os.path.isfile(data) and data.lower().endswith(".npz"):
        ds, source = load_dataset(data), data
        if args.config is None:  # the dataset's own tables, then the command line's over them again
            cfg.update({k: v for k, v in ds.config.items() if k != "train" and k in cfg})
            cfg.update(with_overrides(cfg, overrides(args)))
        if generative_part(ds.config) != generative_part(cfg):
            diff = [f"{table}.{key}" for table, values in generative_part(cfg).items() for key in values
                    if ds.config.get(table, {}).get(key) != values[key]]
            given = f"--config {args.config}" if args.config else "--set"
            raise Refused(f"{data} was extracted with another config than {given} asks for "
                          f"(differs in {', '.join(diff)}); re-extract it with data_tools/extract.py "
                          f"{given}, or leave it out to use the dataset's")
    else:
        # skipped files and meshes that do not look like hair are said as they come
        said = lambda r: ("error" in r or r["warnings"]) and print(describe(r), file=sys.stderr)  # noqa: E731
        ds, source = extract([data], cfg, head=args.head, progress=True, time_limit=TIME_LIMIT, on_mesh=said), data
    n, S, P, _ = ds.strands.shape
    check_training_data(ds.strands, cfg["train"]["latent_dim"], source)
    print(f"data: {source}: {n} hairstyles x {S} roots x {P} points = {S * P * 3:,} values")
    return ds, source


def fit(ds, source, cfg):
    """The fitted model and its optimiser history, said in one line (and a warning at the noise floor)."""
    t = cfg["train"]
    model, history = train_model(ds.strands.astype(np.float64), ds.roots, ds.scalp_center, ds.scalp_radius,
                                 ds.names, cfg, progress=True)
    gp = model.gplvm
    print(f"trained {t['kernel']} (q={t['latent_dim']}): objective {history['final_loss']:.6g}, "
          f"noise {gp.noise.item():.4g}, {history['adam_iters']} Adam + {history['lbfgs_iters']} L-BFGS iterations "
          f"in {history['adam_seconds'] + history['lbfgs_seconds']:.2f} s")
    if gp.noise_at_floor():
        print(f"warning: the noise variance reached its floor ({gp.noise_floor:g}): a degenerate optimum that "
              "interpolates the data; raise train.noise_floor or use fewer latent dimensions", file=sys.stderr)
    return model, history


def evaluate(model, ds, cfg, no_loo):
    """Training reconstruction error per style (mesh units) and leave-one-out (each style projected into a
    model trained without it), or None with --no-loo."""
    strands = ds.strands.astype(np.float64)
    recon = reconstruction(model, strands)
    if no_loo:
        return recon, None
    try:
        loo = leave_one_out(strands, ds.roots, ds.scalp_center, ds.scalp_radius, list(ds.names), cfg, progress=True)
    except GPLVMError as exc:
        print(f"leave-one-out skipped: {exc}", file=sys.stderr)
        return recon, {"skipped": str(exc)}
    print(f"leave-one-out error: {loo['mean_radii']:.4f} scalp radii ({loo['mean_units']:.4g} mesh units); "
          f"baselines: nearest training style {loo['nearest_radii']:.4f}, mean style {loo['mean_style_radii']:.4f}")
    return recon, loo


def run_metrics(model, history, ds, source, recon, loo, t_start):
    """metrics.json: the fit, its phases and starts, the reconstruction and leave-one-out errors."""
    gp, t, radius = model.gplvm, model.config["train"], ds.scalp_radius
    n, S, P, _ = ds.strands.shape
    return {
        "model": t["model"], "kernel": t["kernel"], "latent_dim": t["latent_dim"], "n": n, "values": S * P * 3,
        "data": source, "names": list(map(str, ds.names)), "nll": gp.nll().item(), "objective": history["final_loss"],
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


def write_run(out, model, history, metrics, user_files):
    """Write the run under a temporary name (locked while this process lives, so other commands'
    recover_run leaves it alone), then swap it into place; on failure the previous run stays."""
    try:
        os.makedirs(os.path.dirname(out), exist_ok=True)
        tmp, tmp_lock = run_folder(out, TMP_TAG)
    except OSError as exc:
        raise Refused(f"{out}: cannot write the run directory ({exc.strerror or exc})") from None
    old = old_lock = None
    try:
        save_png(manifold_image(model), os.path.join(tmp, "manifold.png"))
        save_png(loss_image(history), os.path.join(tmp, "loss.png"))
        save_model(model, tmp)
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
            raise Refused(f"{out}: cannot write the run directory ({exc.strerror or exc}); the previous run, "
                          "if any, is unchanged") from None
        raise
    finally:
        unlock_folder(tmp_lock)
        unlock_folder(old_lock)


if __name__ == "__main__":
    sys.exit(main())
