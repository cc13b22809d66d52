"""The golden regression of predicted strands: recipe, comparisons, and the command that regenerates it.

    python tests/make_golden.py          # rewrites everything under tests/golden/ ON PURPOSE

Two goldens per model kind (GP-LVM and Bayesian GP-LVM), each machine-independent by construction:

* **The frozen model** (``tests/golden/<kind>/model.npz`` + ``model.json``, the model files
  train.py writes). The test loads them, with no optimiser involved, and compares its torch and
  ONNX predictions at fixed latent points with the golden within ``TOLERANCE``. Only deterministic
  linear algebra stands between the files and the strands, so another CPU's rounding moves them by
  ~1e-10 r; any change to what the parameters mean (kernel maths, noise transform, representation,
  posterior, export) moves them by far more.
* **The fit** (``tests/golden/decoder.npz``, ``decoder_bayesian.npz``). The recipe is retrained on
  a small fixed synthetic library (no ../shared needed) and compared on what the fitted model
  *means*, not on where the optimiser stopped: the objective reached and the training styles'
  reconstruction (strands decoded at the model's own training latents), within ``FIT_TOLERANCE``.
  The GP-LVM's optimum is isolated (1e-12 relative perturbations of the data and the start move
  its strands by 3e-8 r), so its decode at the fixed latents is compared too. The Bayesian
  GP-LVM's bound is flat along its latent layout: the same perturbations move its decode at fixed
  latents by up to 0.7 r and its bound by up to 1e-4 relative while each style still
  reconstructs within 0.003 r, so only the objective and the reconstruction are compared there.

``tests/test_golden.py`` shows both goldens pass under rounding-level perturbations (5 seeds) and
fail on a 1 % lengthscale change, a wrong kernel and a changed noise floor. Regenerate only when a
change to the model (or to the embedded synthetic data) is intended, and say so in the commit.
"""

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
from unittest import mock

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg import __version__  # noqa: E402
from artcg.model import training  # noqa: E402
from artcg.config import load_config  # noqa: E402
from artcg.extraction.dataset import synthetic_dataset  # noqa: E402
from artcg.files import atomic_savez  # noqa: E402
from artcg.model.hair_model import save_model  # noqa: E402

GOLDEN_DIR = os.path.join(ROOT, "tests", "golden")
GOLDEN = {"gplvm": os.path.join(GOLDEN_DIR, "decoder.npz"),
          "bayesian": os.path.join(GOLDEN_DIR, "decoder_bayesian.npz")}
FROZEN = {kind: os.path.join(GOLDEN_DIR, kind) for kind in GOLDEN}
RECIPE = {"count": 6, "seed": 11, "config": "configs/small.toml",
          "train": {"kernel": "rbf", "lbfgs_iters": 300, "seed": 0}}
MODELS = ("gplvm", "bayesian")
# fixed latent points: around the standardised training points and well beyond them
LATENT = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.5], [0.5, 1.5], [-1.5, -1.0],
                   [2.0, -2.0], [3.0, 3.0], [-6.0, 4.0]])
# the frozen model: strands in scalp radii (max abs), likelihood absolute, variance relative to its scale
# (float32 ONNX rounding is ~1e-6 r; another CPU's float64 rounding ~1e-10 r)
TOLERANCE = {"strands_radii": 1e-4, "likelihood": 1e-4, "variance_rel": 1e-3}
# the fit, per kind: objective relative, reconstruction and fixed-latent strands in scalp radii (max abs).
# Measured spread over 5 seeds of 1e-12 relative perturbations of the data and the start (see the
# module docstring): GP-LVM objective 1e-11, reconstruction and strands 3e-8 r; Bayesian objective
# 1e-4, reconstruction 0.003 r. A wrong kernel moves the objective by 5 % (GP-LVM) and 1.5 % (Bayesian).
FIT_TOLERANCE = {"gplvm": {"objective_rel": 1e-6, "reconstruction_radii": 1e-4, "strands_radii": 1e-4},
                 "bayesian": {"objective_rel": 1e-3, "reconstruction_radii": 0.01}}
PERTURBATION = 1e-12  # relative: the size of a different CPU's rounding of the data and the start


def recipe_config(kind, **train):
    cfg = load_config(os.path.join(ROOT, RECIPE["config"]))
    cfg["train"].update(RECIPE["train"], model=kind, inducing=5)
    cfg["train"].update(train)
    return cfg


@contextlib.contextmanager
def _perturbed_start(rng, eps):
    """Training's starting latent layout multiplied by (1 + eps N(0, 1)), element-wise."""
    initial_state = training.initial_state

    def perturbed(Y, train):
        X0, noise, signal = initial_state(Y, train)
        return X0 * (1.0 + eps * rng.standard_normal(X0.shape)), noise, signal

    with mock.patch.object(training, "initial_state", perturbed):
        yield


def golden_model(cache_dir, kind="gplvm", perturb=None, eps=PERTURBATION, **train):
    """Train the recipe's model of ``kind``.

    ``perturb`` (a seed) multiplies the training strands and the starting latent layout by
    (1 + eps N(0, 1)), which is what another machine's rounding does to them; ``train`` overrides
    keys of the recipe's ``train`` table (a deliberately changed model).
    """
    cfg = recipe_config(kind, **train)
    ds, _ = synthetic_dataset(cache_dir, RECIPE["count"], RECIPE["seed"], cfg)
    strands = np.asarray(ds.strands, np.float64)
    start = contextlib.nullcontext()
    if perturb is not None:
        rng = np.random.default_rng(perturb)
        strands = strands * (1.0 + eps * rng.standard_normal(strands.shape))
        start = _perturbed_start(rng, eps)
    with start:
        model, _ = training.train_model(strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    return model


def load_golden(kind="gplvm"):
    with np.load(GOLDEN[kind], allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def compare(strands, variance, likelihood, golden):
    """The frozen model's errors against the golden and whether all are within TOLERANCE."""
    r = float(golden["scalp_radius"])
    err = {
        "strands_radii": float(np.abs(strands - golden["strands"]).max() / r),
        "likelihood": float(np.abs(likelihood - golden["likelihood"]).max()),
        "variance_rel": float(np.abs(variance - golden["variance"]).max() / np.abs(golden["variance"]).max()),
    }
    return err, all(err[k] <= TOLERANCE[k] for k in TOLERANCE)


def fit_summary(model):
    """What a fit means: the objective reached, the training styles decoded at their own latents,
    and the decode at the fixed latents."""
    return {"objective": float(model.gplvm.nll().item()),
            "reconstruction": model.predict(model.X)[0],
            "strands": model.predict(LATENT)[0]}


def compare_fit(model, golden, kind):
    """A retrained fit's errors against the golden and whether all are within FIT_TOLERANCE[kind]."""
    got, r = fit_summary(model), float(golden["scalp_radius"])
    err = {"objective_rel": abs(got["objective"] - float(golden["objective"])) / abs(float(golden["objective"])),
           "reconstruction_radii": float(np.abs(got["reconstruction"] - golden["reconstruction"]).max() / r),
           "strands_radii": float(np.abs(got["strands"] - golden["strands"]).max() / r)}
    tol = FIT_TOLERANCE[kind]
    return {k: err[k] for k in tol}, all(err[k] <= tol[k] for k in tol)


def main(argv=None):
    ap = argparse.ArgumentParser(description="Rewrite tests/golden/ from the recipe: only when a change to the "
                                             "model or the embedded synthetic data is intended (say so in the commit).")
    ap.add_argument("--model", choices=MODELS, nargs="+", default=list(MODELS), help="which goldens to rewrite")
    args = ap.parse_args(argv)
    for kind in args.model:
        with tempfile.TemporaryDirectory() as tmp:
            model = golden_model(tmp, kind)
        frozen = FROZEN[kind]
        shutil.rmtree(frozen, ignore_errors=True)
        save_model(model, frozen)
        strands, variance, likelihood = model.predict(LATENT)
        fit = fit_summary(model)
        atomic_savez(GOLDEN[kind], latent=LATENT, strands=strands, variance=variance, likelihood=likelihood,
                     objective=np.float64(fit["objective"]), reconstruction=fit["reconstruction"],
                     scalp_radius=np.float64(model.scalp_radius),
                     recipe=np.array(json.dumps({**RECIPE, "model": kind})), artcg_version=np.array(__version__))
        print(f"wrote {GOLDEN[kind]} and {frozen}/: {len(LATENT)} latent points x {strands.shape[1]} roots x "
              f"{strands.shape[2]} points; objective {fit['objective']:.6f}")


if __name__ == "__main__":
    main()
