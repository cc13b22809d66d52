"""Write synthetic hair meshes with ground-truth guide strands.

    python data_tools/synth.py --out DIR --count N --seed K [--triangulate] [--split-cards]
        [--kinds cards shell shell_cards parting_cap hanging_sheet tube braid]

Writes DIR/NAME.obj, DIR/NAME.truth.npz (ground-truth polylines, the style's
construction and each polyline's part) and DIR/head.obj (the head sphere,
usable as --head). With several --kinds, style k uses the (k mod count)-th.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.synth import KINDS, write_set  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True)
    ap.add_argument("--count", type=int, default=12)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--triangulate", action="store_true", help="random diagonal per quad")
    ap.add_argument("--split-cards", action="store_true",
                    help="cut some cards, sheets and tubes into a rooted and a floating piece")
    ap.add_argument("--kinds", nargs="+", choices=KINDS, default=["cards"], metavar="KIND",
                    help=f"constructions, taking turns over the styles: {', '.join(KINDS)} (default: cards)")
    args = ap.parse_args(argv)
    if args.count < 1:
        ap.error("--count must be at least 1")
    paths = write_set(args.out, args.count, args.seed, args.triangulate, args.split_cards, kinds=args.kinds)
    print(f"wrote {len(paths)} meshes and head.obj to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
