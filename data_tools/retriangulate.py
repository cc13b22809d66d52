"""Re-triangulate quad meshes with a random diagonal per quad (a quad-recovery test input).

    python data_tools/retriangulate.py INPUT.obj... --out DIR [--seed K]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.files import InputError, check_output  # noqa: E402
from artcg.geometry.mesh import load_mesh  # noqa: E402
from artcg.extraction.synth import random_diagonals, write_obj  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", help="quad meshes (OBJ, GLB, PLY, ...)")
    ap.add_argument("--out", required=True, help="folder for the re-triangulated OBJs (named as the inputs)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.seed < 0:
        ap.error("--seed must be a non-negative integer")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        print(f"error: {args.out}: is a file; --out is a folder", file=sys.stderr)
        return 1
    rng = np.random.default_rng(args.seed)
    written = 0
    for path in args.inputs:  # a bad file is reported and skipped; the others are written
        out = os.path.join(args.out, os.path.splitext(os.path.basename(path))[0] + ".obj")
        try:
            if os.path.exists(out) and os.path.samefile(out, path):
                raise InputError(f"{path}: --out would overwrite this input; choose another folder")
            check_output(out, (".obj",), "re-triangulated mesh")
            mesh = load_mesh(path)
            write_obj(out, mesh.vertices, random_diagonals(mesh.quads, rng), f"re-triangulated from {path}")
        except InputError as exc:
            print(f"SKIPPED {exc}", file=sys.stderr)
            continue
        except OSError as exc:
            print(f"SKIPPED {out}: cannot write ({exc.strerror or exc})", file=sys.stderr)
            continue
        written += 1
        print(f"{out}: {len(mesh.quads)} quads -> {2 * len(mesh.quads)} triangles")
    return 0 if written else 1


if __name__ == "__main__":
    sys.exit(main())
