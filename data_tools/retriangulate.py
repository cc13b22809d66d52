"""Re-triangulate quad meshes with a random diagonal per quad (a quad-recovery test input).

    python data_tools/retriangulate.py INPUT.obj... --out DIR [--seed K]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.mesh import load_mesh  # noqa: E402
from artcg.synth import random_diagonals, write_obj  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    for path in args.inputs:
        mesh = load_mesh(path)
        out = os.path.join(args.out, os.path.basename(path))
        write_obj(out, mesh.vertices, random_diagonals(mesh.quads, rng), f"re-triangulated from {path}")
        print(f"{out}: {len(mesh.quads)} quads -> {2 * len(mesh.quads)} triangles")
    return 0


if __name__ == "__main__":
    sys.exit(main())
