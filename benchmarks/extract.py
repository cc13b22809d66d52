"""Extraction benchmark on the 8 MakeHuman meshes (needs ../shared).

Prints seconds per mesh (median of --repeats runs, one core) at the 10,260-
and 38,850-value configs, the totals beside the dissertation's figure
(1,321 s for 30 meshes at 38,850 values, table 4.7: 44 s per mesh), and the
quad-recovery rates on copies re-triangulated with a random diagonal per
quad, for several seeds.

    python benchmarks/extract.py [--repeats 5] [--seeds 0 1 2 3 4]
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg.config import load_config  # noqa: E402
from artcg.extraction.dataset import extract_mesh  # noqa: E402
from artcg.geometry.scalp import make_scalp  # noqa: E402
from artcg.geometry.mesh import load_mesh  # noqa: E402
from artcg.geometry.quads import recover_quads  # noqa: E402
from artcg.geometry.scalp import root_grid  # noqa: E402
from artcg.extraction.synth import random_diagonals as retriangulate  # noqa: E402

SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
DISSERTATION_S_PER_MESH = 1321 / 30


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = ap.parse_args()
    hair = os.path.join(SHARED, "makehuman-hair")
    head = os.path.join(SHARED, "makehuman-head.obj")
    if not os.path.isdir(hair):
        sys.exit(f"benchmark needs the MakeHuman data at {hair}")
    files = sorted(os.path.join(hair, f) for f in os.listdir(hair) if f.endswith(".obj"))

    print("== extraction, seconds per mesh (median of %d) ==" % args.repeats)
    for cfg_name in ("default", "large"):
        cfg = load_config(os.path.join(ROOT, "configs", cfg_name + ".toml"))
        scalp = make_scalp(cfg, head)
        roots = root_grid(scalp, cfg["roots"])
        values = len(roots) * cfg["strands"]["points"] * 3
        total = 0.0
        for path in files:
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                extract_mesh(path, cfg, scalp, roots)
                times.append(time.perf_counter() - t0)
            med = statistics.median(times)
            total += med
            n_vert = len(load_mesh(path).vertices)
            print(f"{cfg_name:8s} {values:6d} values  {os.path.basename(path):15s} {n_vert:5d} vertices  {med:.3f} s")
        print(f"{cfg_name:8s} {values:6d} values  total {total:.2f} s for {len(files)} meshes, "
              f"{total / len(files):.3f} s per mesh  (dissertation: {DISSERTATION_S_PER_MESH:.0f} s per mesh "
              f"at 38,850 values; speed-up {DISSERTATION_S_PER_MESH / (total / len(files)):.0f}x)")

    print("== quad recovery on random-diagonal re-triangulations ==")
    worst_recall, worst_false, means = 1.0, 0.0, []
    for seed in args.seeds:
        rng = np.random.default_rng(seed)
        rec_all = []
        for path in files:
            mesh = load_mesh(path)
            t0 = time.perf_counter()
            res = recover_quads(mesh.vertices, retriangulate(mesh.quads, rng))
            dt = time.perf_counter() - t0
            orig = {frozenset(q) for q in mesh.quads.tolist()}
            got = [frozenset(q) for q in res.quads.tolist()]
            good = sum(g in orig for g in got)
            recall, false = good / len(orig), (len(got) - good) / len(orig)
            worst_recall, worst_false = min(worst_recall, recall), max(worst_false, false)
            rec_all.append(recall)
            print(f"seed {seed} {os.path.basename(path):15s} recovered {recall:7.2%}  false {false:6.2%}  {dt:.3f} s")
        means.append(np.mean(rec_all))
        print(f"seed {seed} mean recovered {np.mean(rec_all):.2%}")
    print(f"extract: quad_recall_mean={np.mean(means):.4f} quad_recall_worst={worst_recall:.4f} "
          f"quad_false_worst={worst_false:.4f}")


if __name__ == "__main__":
    main()
