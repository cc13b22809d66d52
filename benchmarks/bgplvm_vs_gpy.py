"""Bayesian GP-LVM fit time and bound: artcg (torch) against GPy's BayesianGPLVM.

    python benchmarks/bgplvm_vs_gpy.py [--repeats 3] [--gpy-repeats 1] [--quick]

Cases as benchmarks/fit_vs_gpy.py: the MakeHuman library (plain, mirrored;
skipped with a message without ../shared) and synthetic n = 10, 20, 30 at
2,700 / 10,260 / 38,850 values. Both fit an RBF-ARD Bayesian GP-LVM with the
same normalised Y, the same initial q(X) (PCA means, variance train.x_variance),
the same inducing inputs (artcg.model.bgplvm.inducing_init, train.inducing of them)
and the same initial hyperparameters. GPy runs its default L-BFGS-B
(max_iters=1000); artcg runs exactly what ``train.py --model bayesian`` runs.
Times are medians over the repeats (GPy's fits take seconds to minutes, so it
is repeated --gpy-repeats times). GPy is a benchmark-only dependency.

Last line: ``bgplvm_vs_gpy: min_speedup=<x> max_bound_gap_pct=<y>``; the gap is
how much lower our bound is than GPy's, in percent of |GPy's| (0 when higher).
"""

import argparse
import os
import sys
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))

from artcg.model.bgplvm import inducing_init  # noqa: E402
from artcg.model.hair_model import normalised_data  # noqa: E402
from artcg.model.training import initial_state  # noqa: E402
from fit_vs_gpy import cases, compare, ours, timed  # noqa: E402


def gpy(Y, t):
    import GPy
    q = t["latent_dim"]
    X0, noise, signal = initial_state(Y, t)
    Z0 = inducing_init(X0, t["inducing"], t["seed"])
    k = GPy.kern.RBF(q, variance=1.0 if signal is None else signal, lengthscale=1.0, ARD=True)
    m = GPy.models.BayesianGPLVM(Y, q, X=X0.copy(), X_variance=np.full(X0.shape, t["x_variance"]), Z=Z0.copy(),
                                 kernel=k, num_inducing=len(Z0))
    m.likelihood.variance = noise
    m.optimize(max_iters=1000)
    return float(np.asarray(m.log_likelihood()).ravel()[0]), m.optimization_runs[-1].funct_eval


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--gpy-repeats", type=int, default=1)
    ap.add_argument("--quick", action="store_true", help="only n = 30 synthetic cases")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    try:
        import GPy  # noqa: F401
    except ImportError:
        sys.exit("GPy is not installed: pip install -e '.[bench]' (benchmark-only dependency)")
    print(f"{'case':<22} {'n':>3} {'d':>6} {'gpy s':>8} {'artcg s':>8} {'speedup':>8} {'gpy bound':>14} "
          f"{'artcg bound':>14} {'gap %':>7} {'gpy evals':>9} {'artcg evals':>11}", flush=True)
    speedups, gaps = [], []
    warmed = False
    for name, strands, ds, cfg in cases(args.quick):
        cfg = {**cfg, "train": {**cfg["train"], "model": "bayesian"}}
        t = cfg["train"]
        Y, _, _, _ = normalised_data(strands, ds.roots, ds.scalp_center, ds.scalp_radius, t)
        if not warmed:  # lazy imports and thread pools, once
            ours(strands, ds, cfg)
            warmed = True
        runs_g = [timed(gpy, Y, t) for _ in range(args.gpy_repeats)]
        runs_o = [timed(ours, strands, ds, cfg) for _ in range(args.repeats)]
        row, speedup, gap = compare(name, Y, runs_g, runs_o)
        speedups.append(speedup)
        gaps.append(gap)
        print(row, flush=True)
    print(f"bgplvm_vs_gpy: min_speedup={min(speedups):.2f} max_bound_gap_pct={max(gaps):.4f}")


if __name__ == "__main__":
    main()
