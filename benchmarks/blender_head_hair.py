"""Update rate of the Blender add-on's hair curves on the head (issue 32): decode + repair + the guides on the
head (closest points, UVs, radius, density mask, written with foreach_set), and the Interpolate Hair Curves
modifier's evaluation of the children, apart.

    python benchmarks/blender_head_hair.py DECODER.onnx HEAD.obj [--moves 100]

e.g. the MakeHuman model ``/work/runs/mh/decoder.onnx`` on ``../shared/data/makehuman-head.obj``. The Blender
Python (ARTCG_BLENDER_PYTHON, else .venv-blender/bin/python with bpy==5.0.1) runs
tests/blender_head_hair_driver.py: a Session with the head set, moved over --moves points of the manifold
image. Figures: medians over the moves.

Last line: ``blender_head_hair: move_ms=<a> head_update_ms=<b> evaluate_ms=<c> children=<n>``.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
from blender import blender_python  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("decoder")
    ap.add_argument("head")
    ap.add_argument("--moves", type=int, default=100)
    args = ap.parse_args()
    exe = blender_python()
    with tempfile.TemporaryDirectory(prefix="artcg-bench-") as out:
        subprocess.run([exe, os.path.join(ROOT, "tests", "blender_head_hair_driver.py"), args.decoder, args.head,
                        out, "--moves", str(args.moves)], check=True, capture_output=True)
        r = json.load(open(os.path.join(out, "result.json")))
    S, points = r["curves"]
    print(f"Blender {r['blender']}: {S} guides x {points // S} points on the head "
          f"({'its own UV map' if r['head_uv_before'] else 'Smart UV Project'}), "
          f"{r['evaluated'][0]} children in the viewport; median of {args.moves - 1} moves")
    print(f"{'move (decode, repair, curves on the head)':<44} {r['move_ms_median']:>8.2f} ms "
          f"{1e3 / r['move_ms_median']:>7.0f} /s")
    print(f"{'  of which the curves on the head':<44} {r['head_update_ms_median']:>8.2f} ms")
    print(f"{'Interpolate Hair Curves evaluation':<44} {r['evaluate_ms_median']:>8.2f} ms "
          f"{1e3 / r['evaluate_ms_median']:>7.0f} /s")
    print(f"blender_head_hair: move_ms={r['move_ms_median']:.2f} head_update_ms={r['head_update_ms_median']:.2f} "
          f"evaluate_ms={r['evaluate_ms_median']:.2f} children={r['evaluated'][0]}")


if __name__ == "__main__":
    main()
