"""Extract hair meshes into a dataset .npz of generative inputs.

    python data_tools/extract.py INPUT... --out DATASET.npz [--config configs/default.toml]
                                 [--head HEAD.obj] [--jobs N] [--mirror]

INPUT are mesh files (OBJ, GLB/glTF, PLY, ...) or folders of them. A bad file
is reported and skipped; the exit status is non-zero only when nothing could
be extracted.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.config import ConfigError, load_config  # noqa: E402
from artcg.dataset import extract, save_dataset  # noqa: E402


def summary(report):
    if "error" in report:
        return f"SKIPPED {report['error']}"
    skipped = []
    if report["triangles_skipped"]:
        skipped.append(f"{report['triangles_skipped']} triangles")
    if report["ngons_skipped"]:
        skipped.append(f"{report['ngons_skipped']} n-gons")
    if report["closed_lines"]:
        skipped.append(f"{report['closed_lines']} closed flow loops")
    if report["discarded_floating"]:
        skipped.append(f"{report['discarded_floating']} floating strands")
    if report["dropped_short"]:
        skipped.append(f"{report['dropped_short']} short strands")
    rec = f" ({report['quads_recovered']} recovered from triangles)" if report["quads_recovered"] else ""
    tubes = f", {report['tubes']} tubes" if report["tubes"] else ""
    return (f"{report['name']}: {report['strands']} strands from {report['submeshes']} sub-meshes{tubes}, "
            f"{report['quads']} quads{rec}, coverage {report['coverage']:.1%} (roots: {report['streamlines']} "
            f"streamlines, {report['selected']} rooted strands, {report['passed_over']} passing over, "
            f"{report['interpolated']} interpolated), {report['attached']} segments attached, "
            f"skipped: {', '.join(skipped) or 'nothing'}, {report['seconds']:.2f} s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", help="mesh files or folders of meshes")
    ap.add_argument("--out", required=True, help="dataset .npz to write")
    ap.add_argument("--config", default=None, help="TOML config (default: built-in = configs/default.toml)")
    ap.add_argument("--head", default=None, help="reference head mesh: fits the scalp sphere, measures root distances")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes")
    ap.add_argument("--mirror", action="store_true", default=None, help="add left-right mirrored copies")
    args = ap.parse_args(argv)
    try:
        cfg = load_config(args.config)
        ds = extract(args.inputs, cfg, head=args.head, mirror=args.mirror, jobs=args.jobs, progress=True,
                     on_mesh=lambda r: print(summary(r), file=sys.stderr))
    except (ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    save_dataset(args.out, ds)
    n_bad = sum("error" in r for r in ds.reports)
    print(f"wrote {args.out}: {len(ds)} hairstyles x {ds.strands.shape[1]} roots x {ds.strands.shape[2]} points"
          f"{f', {n_bad} files skipped' if n_bad else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
