"""The golden regression of predicted strands: recipe, comparison, and the command that regenerates it.

    python tests/make_golden.py          # rewrites tests/golden/decoder.npz and decoder_bayesian.npz ON PURPOSE

A model is trained deterministically on a small fixed synthetic library (no
../shared needed); its torch predictions at fixed latent points are the
golden. tests/test_golden.py retrains with the same recipe, exports ONNX, and
compares both with the golden within TOLERANCE. Regenerate only when a change
to the model is intended, and say so in the commit.
"""

import json
import os
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg import __version__  # noqa: E402
from artcg.config import load_config  # noqa: E402
from artcg.dataset import synthetic_dataset  # noqa: E402
from artcg.files import atomic_savez  # noqa: E402
from artcg.training import train_model  # noqa: E402

GOLDEN = {"gplvm": os.path.join(ROOT, "tests", "golden", "decoder.npz"),
          "bayesian": os.path.join(ROOT, "tests", "golden", "decoder_bayesian.npz")}
RECIPE = {"count": 6, "seed": 11, "config": "configs/small.toml",
          "train": {"kernel": "rbf", "lbfgs_iters": 300, "seed": 0}}
MODELS = ("gplvm", "bayesian")
# fixed latent points: around the PCA-scaled training points and well beyond them
LATENT = np.array([[0.0, 0.0], [1.0, 0.0], [-1.0, 0.5], [0.5, 1.5], [-1.5, -1.0],
                   [2.0, -2.0], [3.0, 3.0], [-6.0, 4.0]])
# strands in scalp radii (max abs), likelihood absolute, variance relative to its scale
TOLERANCE = {"strands_radii": 1e-4, "likelihood": 1e-4, "variance_rel": 1e-3}


def golden_model(cache_dir, kind="gplvm"):
    """Train the recipe's model of ``kind`` (deterministic for a given machine and library versions)."""
    cfg = load_config(os.path.join(ROOT, RECIPE["config"]))
    cfg["train"].update(RECIPE["train"], model=kind, inducing=5)
    ds, _ = synthetic_dataset(cache_dir, RECIPE["count"], RECIPE["seed"], cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    return model


def load_golden(kind="gplvm"):
    with np.load(GOLDEN[kind], allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def compare(strands, variance, likelihood, golden):
    """Errors against the golden and whether all are within TOLERANCE."""
    r = float(golden["scalp_radius"])
    err = {
        "strands_radii": float(np.abs(strands - golden["strands"]).max() / r),
        "likelihood": float(np.abs(likelihood - golden["likelihood"]).max()),
        "variance_rel": float(np.abs(variance - golden["variance"]).max() / np.abs(golden["variance"]).max()),
    }
    return err, all(err[k] <= TOLERANCE[k] for k in TOLERANCE)


def main():
    for kind in MODELS:
        with tempfile.TemporaryDirectory() as tmp:
            model = golden_model(tmp, kind)
        strands, variance, likelihood = model.predict(LATENT)
        atomic_savez(GOLDEN[kind], latent=LATENT, strands=strands, variance=variance, likelihood=likelihood,
                     scalp_radius=np.float64(model.scalp_radius), recipe=np.array(json.dumps({**RECIPE, "model": kind})),
                     artcg_version=np.array(__version__))
        print(f"wrote {GOLDEN[kind]}: {len(LATENT)} latent points x {strands.shape[1]} roots x {strands.shape[2]} "
              f"points; objective {model.gplvm.nll().item():.6f}")


if __name__ == "__main__":
    main()
