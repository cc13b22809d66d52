"""GP-LVM fit time and log-likelihood: artcg (torch) against GPy's GPLVM.

    python benchmarks/fit_vs_gpy.py [--repeats 3] [--quick]

Cases: the MakeHuman library (../shared/data/makehuman-hair, plain and
mirrored, 10,260 values; skipped with a message when ../shared is absent) and
synthetic sets of n = 10, 20, 30 hairstyles at 2,700 / 10,260 / 38,850 values
(the grid of the dissertation's table 4.7). Both fit an RBF-ARD GP-LVM to the
same normalised Y from the same PCA latent points and the same initial
hyperparameters (artcg.model.training.initial_state: noise and kernel variance from
PCA); GPy runs its default L-BFGS-B to convergence (max_iters=1000); artcg
runs what train.py runs with the config's defaults, except for the choices
that change the model itself, set to GPy's model (GPY_EQUIVALENT: world
points, PCA start, unbounded noise, no lengthscale floor), so both optimise
the same objective. artcg is timed end to end including normalisation and PCA
(GPy gets those for free). "to GPy obj" is the time our fit first reached
GPy's final objective, to 1e-6 of it (seconds from the start of the fit;
"-" if it never did). Times are medians over --repeats runs, after a warm-up fit of each. GPy
is a benchmark-only dependency: pip install -e ".[bench]".

Last line: ``fit_vs_gpy: min_speedup=<x> max_loglik_gap_pct=<y>`` where the gap
is how much lower our log-likelihood is than GPy's, in percent of |GPy's|
(0 when ours is higher).
"""

import argparse
import os
import statistics
import sys
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg.config import load_config  # noqa: E402
from artcg.extraction.dataset import extract, synthetic_dataset  # noqa: E402
from artcg.model.hair_model import normalised_data  # noqa: E402
from artcg.model.training import initial_state, train_model  # noqa: E402

SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
CONFIGS = {2700: "configs/small.toml", 10260: "configs/default.toml", 38850: "configs/large.toml"}
# the model GPy's GPLVM fits: the optimiser is compared, not artcg's model choices
GPY_EQUIVALENT = {"representation": "world", "init": "pca", "noise_max": float("inf"), "lengthscale_min": 0.0}


def cases(quick):
    cache = os.path.join(ROOT, "data", "bench")
    mh, head = os.path.join(SHARED, "makehuman-hair"), os.path.join(SHARED, "makehuman-head.obj")
    cfg = load_config(os.path.join(ROOT, CONFIGS[10260]))
    if os.path.isdir(mh) and os.path.isfile(head):
        ds = extract([mh], cfg, head=head, mirror=True)
        plain = ~np.char.endswith(ds.names.astype(str), "_mirror")
        yield "makehuman", ds.strands[plain], ds, cfg
        yield "makehuman+mirror", ds.strands, ds, cfg
    else:
        print(f"# MakeHuman cases skipped: {mh} not found (a checkout without ../shared)")
    for d, path in CONFIGS.items():
        cfg = load_config(os.path.join(ROOT, path))
        for n in (10, 20, 30):
            if quick and n != 30:
                continue
            ds, _ = synthetic_dataset(cache, n, 0, cfg)
            yield f"synth n={n} d={d}", ds.strands, ds, cfg


def ours(strands, ds, cfg):
    """The fit train.py does (the config's defaults)."""
    model, h = train_model(strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    return -h["final_loss"], h["lbfgs_evals"], (h["losses"], h["seconds"])


REACH = 1e-6  # "reached GPy's objective": within this fraction of it (GPy's own convergence tolerance)


def time_to(objective, trace):
    """Seconds from the start of our fit until its objective (nll) first came within REACH of
    GPy's final -``objective``, or None."""
    losses, stamps = trace
    hit = [t for loss, t in zip(losses, stamps) if loss <= -objective + REACH * abs(objective)]
    return hit[0] if hit else None


def gpy(Y, t):
    import GPy
    X0, noise, signal = initial_state(Y, t)
    k = GPy.kern.RBF(X0.shape[1], variance=1.0 if signal is None else signal, lengthscale=1.0, ARD=True)
    m = GPy.models.GPLVM(Y, X0.shape[1], X=X0.copy(), kernel=k)
    m.likelihood.variance = noise
    m.optimize(max_iters=1000)
    return float(m.log_likelihood()), m.optimization_runs[-1].funct_eval, None


def compare(name, Y, runs_g, runs_o):
    """One table row from GPy's and our timed runs [(seconds, (objective, evaluations))].

    Returns (row text, speedup, gap in % of |GPy's objective|, 0 when ours is higher).
    """
    tg, to = statistics.median(r[0] for r in runs_g), statistics.median(r[0] for r in runs_o)
    (vg, evg, _), (vo, evo, _) = runs_g[-1][1], runs_o[-1][1]
    reach = [time_to(vg, r[1][2]) for r in runs_o]
    tt = statistics.median(reach) if all(x is not None for x in reach) else None
    gap = max(0.0, (vg - vo) / abs(vg) * 100)
    row = (f"{name:<22} {Y.shape[0]:>3} {Y.shape[1]:>6} {tg:>8.3f} {to:>8.3f} {tg / to:>7.1f}x "
           f"{'-' if tt is None else f'{tt:.3f}':>10} {vg:>14.2f} {vo:>14.2f} {gap:>7.3f} {evg:>9} {evo:>11}")
    return row, tg / to, gap, tt


def timed(f, *args):
    t0 = time.perf_counter()
    out = f(*args)
    return time.perf_counter() - t0, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="only n = 30 synthetic cases")
    args = ap.parse_args()
    warnings.filterwarnings("ignore", category=ImportWarning)  # GPy: "matplotlib not available"
    try:
        import GPy  # noqa: F401
    except ImportError:
        sys.exit("GPy is not installed: pip install -e '.[bench]' (benchmark-only dependency)")

    # warm-up: lazy imports, thread pools
    rng = np.random.default_rng(0)
    cfg = load_config(None, {"train": GPY_EQUIVALENT})
    warm = type("D", (), {"roots": np.zeros((5, 3)) + [0, 1, 0], "scalp_center": np.zeros(3), "scalp_radius": 1.0,
                          "names": [str(i) for i in range(6)]})
    ours(rng.standard_normal((6, 5, 2, 3)), warm, cfg)
    Yw = rng.standard_normal((6, 30))
    gpy(Yw, cfg["train"])

    print(f"{'case':<22} {'n':>3} {'d':>6} {'gpy s':>8} {'artcg s':>8} {'speedup':>8} {'to GPy obj':>10} "
          f"{'gpy loglik':>14} {'artcg loglik':>14} {'gap %':>7} {'gpy evals':>9} {'artcg evals':>11}")
    speedups, gaps, reach = [], [], []
    for name, strands, ds, cfg in cases(args.quick):
        cfg["train"].update(GPY_EQUIVALENT)
        t = cfg["train"]
        Y, _, _, _ = normalised_data(strands, ds.roots, ds.scalp_center, ds.scalp_radius, t)
        runs_g = [timed(gpy, Y, t) for _ in range(args.repeats)]
        runs_o = [timed(ours, strands, ds, cfg) for _ in range(args.repeats)]
        row, speedup, gap, tt = compare(name, Y, runs_g, runs_o)
        speedups.append(speedup)
        gaps.append(gap)
        reach.append(tt)
        print(row, flush=True)
    reached = [x for x in reach if x is not None]
    print(f"fit_vs_gpy: min_speedup={min(speedups):.2f} max_loglik_gap_pct={max(gaps):.4f} "
          f"reached_gpy_objective={len(reached)}/{len(reach)} "
          f"max_seconds_to_gpy_objective={max(reached) if reached else float('nan'):.3f}")


if __name__ == "__main__":
    main()
