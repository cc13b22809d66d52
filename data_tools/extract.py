"""Extract hair meshes into a dataset .npz of generative inputs.

    python data_tools/extract.py INPUT... --out DATASET.npz [--config configs/default.toml]
                                 [--head HEAD.obj] [--jobs N] [--mirror] [--time-limit SECONDS]

INPUT are mesh files (OBJ, GLB/glTF, PLY, ...) or folders of them. A bad file
is reported and skipped, and so is one still extracting after --time-limit
seconds (its worker process is stopped); the exit status is non-zero only when nothing could
be extracted.
"""

import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.hosts.cli import int_in  # noqa: E402
from artcg.config import ConfigError, load_config  # noqa: E402
from artcg.extraction.dataset import TIME_LIMIT, describe, extract, save_dataset  # noqa: E402
from artcg.files import InputError, check_output  # noqa: E402


MAX_JOBS = 64


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("inputs", nargs="+", help="mesh files or folders of meshes")
    ap.add_argument("--out", required=True, help="dataset .npz to write")
    ap.add_argument("--config", default=None, help="TOML config (default: built-in = configs/default.toml)")
    ap.add_argument("--head", default=None, help="reference head mesh: fits the scalp sphere, measures root distances")
    ap.add_argument("--jobs", type=int_in(1, MAX_JOBS), default=1, help=f"worker processes (1-{MAX_JOBS})")
    ap.add_argument("--mirror", action="store_true", default=None, help="add left-right mirrored copies")
    ap.add_argument("--time-limit", type=float, default=TIME_LIMIT, metavar="SECONDS",
                    help=f"seconds one mesh may take before it is stopped and skipped (default {TIME_LIMIT:g})")
    args = ap.parse_args(argv)
    try:
        check_output(args.out, (".npz",), "dataset")  # before the work, not after it
        cfg = load_config(args.config)
        ds = extract(args.inputs, cfg, head=args.head, mirror=args.mirror, jobs=args.jobs, progress=True,
                     time_limit=args.time_limit, on_mesh=lambda r: print(describe(r), file=sys.stderr))
        save_dataset(args.out, ds)
    except (InputError, ConfigError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        print(f"error: {args.out}: cannot write the dataset ({exc.strerror or exc})", file=sys.stderr)
        return 1
    n_bad = sum("error" in r for r in ds.reports)
    n_warn = sum(bool(r.get("warnings")) for r in ds.reports)
    print(f"wrote {args.out}: {len(ds)} hairstyles x {ds.strands.shape[1]} roots x {ds.strands.shape[2]} points"
          f"{f', {n_bad} files skipped' if n_bad else ''}{f', {n_warn} with warnings' if n_warn else ''}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
