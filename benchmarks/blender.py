"""Updates per second of the Blender add-on's latent selection: decode + scalp repair + curves + cards.

    python benchmarks/blender.py [--moves 300]

The model: RBF on the embedded default data (n = 30, 342 roots x 10 points),
trained and exported by benchmarks/decode.py --prepare. The Blender Python
(ARTCG_BLENDER_PYTHON, else .venv-blender/bin/python with bpy==5.0.1) runs
tests/blender_driver.py, whose modal operator receives --moves synthetic
MOUSEMOVE events along a path over the manifold image; each event decodes and
rebuilds the Curves object and the card mesh in place. Figure: the median
time per event. The anchor: the dissertation's add-on managed about ten
updates a second (section 4.4).

Last line: ``blender: update_ms=<a> updates_per_s=<b> speedup_vs_dissertation=<c>``.
"""

import argparse
import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
from decode import prepared_model  # noqa: E402


def blender_python():
    """The Blender Python (ARTCG_BLENDER_PYTHON, else the checkout's .venv-blender); exits saying how to make it."""
    exe = os.environ.get("ARTCG_BLENDER_PYTHON") or os.path.join(ROOT, ".venv-blender", "bin", "python")
    if not os.path.isfile(exe):
        sys.exit(f"no Blender Python at {exe}: python3 -m venv .venv-blender && "
                 ".venv-blender/bin/pip install bpy==5.0.1 onnxruntime")
    return exe


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moves", type=int, default=300)
    args = ap.parse_args()
    exe = blender_python()
    tmp = prepared_model()
    out = os.path.join(tmp, "blender")
    os.makedirs(out)
    subprocess.run([exe, os.path.join(ROOT, "tests", "blender_driver.py"), os.path.join(tmp, "decoder.onnx"), out,
                    "--moves", str(args.moves)], check=True, capture_output=True)
    r = json.load(open(os.path.join(out, "result.json")))
    S, P = len(r["log"]["generative_input"]), len(r["log"]["generative_input"][0])
    print(f"Blender {r['blender']}: {S} roots x {P} points, curves + cards rebuilt "
          f"per MOUSEMOVE; median of {args.moves} events")
    print(f"{'artcg add-on (onnxruntime)':<34} {r['update_ms_median']:>8.2f} ms {r['updates_per_second']:>8.0f} /s")
    print(f"{'dissertation add-on (GPy)':<34} {100.0:>8.2f} ms {10:>8.0f} /s")
    print(f"blender: update_ms={r['update_ms_median']:.2f} updates_per_s={r['updates_per_second']:.0f} "
          f"speedup_vs_dissertation={r['updates_per_second'] / 10:.0f}")


if __name__ == "__main__":
    main()
