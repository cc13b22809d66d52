"""Decode + draw time per mouse move in the browser explorer (headless Debian Chromium, onnxruntime-web WASM).

    python benchmarks/browser.py [--moves 300]

The model: RBF on the embedded default data (n = 30, 342 roots x 10 points),
trained and exported by benchmarks/decode.py --prepare; served by artcg serve
in this process; tests/browser/e2e.mjs moves the mouse --moves times across the
manifold. Per move the page times decode (onnxruntime-web, 1 thread) and draw
(scalp repair, cards, three.js geometry and a render call; headless Chromium
renders with SwiftShader, on the CPU). Medians; the anchor is the dissertation's
about ten updates a second (100 ms).

Last line: ``browser: decode_ms=<a> draw_ms=<b> total_ms=<c> updates_per_s=<d>``.
"""

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
sys.path.insert(0, ROOT)

from artcg.hosts.serve import make_server  # noqa: E402
from decode import prepared_model  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--moves", type=int, default=300)
    args = ap.parse_args()
    tmp = prepared_model()
    srv = make_server(tmp, "127.0.0.1", 0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    out = os.path.join(tmp, "e2e")
    os.makedirs(out)
    subprocess.run(["node", os.path.join(ROOT, "tests", "browser", "e2e.mjs"), f"http://127.0.0.1:{srv.server_address[1]}/",
                    out, str(args.moves)], check=True)
    srv.shutdown()
    st = json.load(open(os.path.join(out, "e2e.json")))["state"]["stats"]
    med = {k: statistics.median(v[1:]) for k, v in st.items()}  # the first move pays for warm-up
    print(f"{len(st['total_ms']) - 1} mouse moves, 342 roots x 10 points, medians:")
    for k in ("decode_ms", "draw_ms", "total_ms"):
        print(f"  {k:<10} {med[k]:8.2f} ms")
    print("  dissertation add-on: 100 ms per update (about ten a second)")
    print(f"browser: decode_ms={med['decode_ms']:.2f} draw_ms={med['draw_ms']:.2f} total_ms={med['total_ms']:.2f} "
          f"updates_per_s={1000 / med['total_ms']:.0f}")


if __name__ == "__main__":
    main()
