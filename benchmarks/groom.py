"""Strand-groom export time (issue 32): a decoder's hair at one latent, with N child strands, written as USD and
Alembic; medians over repeated runs.

    python benchmarks/groom.py DECODER.onnx [--strands 20000] [--runs 15] [--latent X Y]

Times, per format: the groom (children, widths, UVs: :meth:`artcg.runtime.generator.Generator.groom`) and the
file write (``Generator.write`` of an already decoded :class:`Hair`), after one warm-up run (imports, the
root triangulation, cached once per generator).
"""

import argparse
import os
import statistics
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from artcg.geometry.groom import write_abc, write_usd  # noqa: E402
from artcg.runtime.generator import Generator  # noqa: E402


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("decoder")
    ap.add_argument("--strands", type=int, default=20000)
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--latent", type=float, nargs="+", default=None)
    args = ap.parse_args(argv)
    gen = Generator.from_file(args.decoder)
    gen.config["groom"]["strands"] = args.strands
    hair = gen.strands(args.latent or [0.0] * gen.decoder.latent_dim, min_likelihood=0.0)
    folder = tempfile.mkdtemp()
    rows = []
    for suffix, write in ((".usdc", write_usd), (".usda", write_usd), (".abc", write_abc)):
        path = os.path.join(folder, "hair" + suffix)
        groom_s, write_s, total_s = [], [], []
        for run in range(args.runs + 1):
            t0 = time.perf_counter()
            g = gen.groom(hair)
            t1 = time.perf_counter()
            write(g, path)
            t2 = time.perf_counter()
            if run:  # the first is the warm-up
                groom_s.append(t1 - t0), write_s.append(t2 - t1), total_s.append(t2 - t0)
        rows.append((suffix, len(g), statistics.median(groom_s), statistics.median(write_s),
                     statistics.median(total_s), min(total_s), os.path.getsize(path)))
    print(f"{args.decoder}: {args.strands} child strands, median of {args.runs} runs")
    print(f"{'format':<7} {'curves':>7} {'groom ms':>9} {'write ms':>9} {'total ms':>9} {'fastest':>8} {'MB':>6}")
    for suffix, n, gm, wm, tm, fast, size in rows:
        print(f"{suffix:<7} {n:>7} {gm * 1e3:>9.1f} {wm * 1e3:>9.1f} {tm * 1e3:>9.1f} {fast * 1e3:>8.1f} {size / 1e6:>6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
