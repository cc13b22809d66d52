"""Write synthetic hair meshes with ground-truth guide strands.

    python data_tools/synth.py --out DIR --count N --seed K [--triangulate] [--split-cards]
        [--kinds cards shell shell_cards parting_cap hanging_sheet tube braid plait_nape plait_crown]

Writes DIR/NAME.obj, DIR/NAME.truth.npz (ground-truth polylines, the style's
construction and each polyline's part) and DIR/head.obj (the head sphere,
usable as --head). With several --kinds, style k uses the (k mod count)-th.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.files import InputError, check_output  # noqa: E402
from artcg.extraction.synth import ALL_KINDS, write_set  # noqa: E402

MAX_COUNT = 10000


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder to write the meshes into")
    ap.add_argument("--count", type=int, default=12, help=f"styles (1-{MAX_COUNT})")
    ap.add_argument("--seed", type=int, default=0, help="random seed (>= 0)")
    ap.add_argument("--triangulate", action="store_true", help="random diagonal per quad")
    ap.add_argument("--split-cards", action="store_true",
                    help="cut some cards, sheets and tubes into a rooted and a floating piece")
    ap.add_argument("--kinds", nargs="+", choices=ALL_KINDS, default=["cards"], metavar="KIND",
                    help=f"constructions, taking turns over the styles: {', '.join(ALL_KINDS)} (default: cards)")
    args = ap.parse_args(argv)
    if not 1 <= args.count <= MAX_COUNT:
        ap.error(f"--count must be in [1, {MAX_COUNT}]")
    if args.seed < 0:
        ap.error("--seed must be a non-negative integer")
    try:
        if os.path.exists(args.out) and not os.path.isdir(args.out):
            raise InputError(f"{args.out}: is a file; --out is the folder to write the meshes into")
        check_output(os.path.join(args.out, "head.obj"), what="synthetic set")
        paths = write_set(args.out, args.count, args.seed, args.triangulate, args.split_cards, kinds=args.kinds)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {args.out}: cannot write the synthetic set ({exc.strerror or exc})", file=sys.stderr)
        return 1
    print(f"wrote {len(paths)} meshes and head.obj to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
