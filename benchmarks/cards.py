"""Latent point -> hair cards: decode, scalp repair and card geometry, per hairstyle.

    python benchmarks/cards.py [--runs 1000]

The model: RBF GP-LVM on the embedded default data (n = 30, S = 342 roots x
P = 10 points), exported as a float32 decoder (trained and exported in a child
process by benchmarks/decode.py --prepare). This process imports numpy,
onnxruntime, scipy and trimesh only, like a host. Each figure is the median
over --runs calls at latent points spread over the training range. The anchor
is the dissertation's Blender pipeline: about 0.1 s per hairstyle (ten meshes a
second, section 4.4).

Last line: ``cards: decode_cards_ms=<a> with_repair_ms=<b> speedup_vs_dissertation=<c>``.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
sys.path.insert(0, ROOT)

from artcg.cards import hair_cards  # noqa: E402
from artcg.runtime import Runtime  # noqa: E402
from artcg.scalp import Scalp  # noqa: E402
from artcg.scalp_repair import push_outside  # noqa: E402
from decode import prepared_model  # noqa: E402

DISSERTATION_S = 0.1


def median_ms(f, latents, runs):
    for z in latents[:50]:
        f(z)
    times = []
    for i in range(runs):
        z = latents[i % len(latents)]
        t0 = time.perf_counter()
        f(z)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    args = ap.parse_args()
    tmp = prepared_model()
    rt = Runtime(os.path.join(tmp, "decoder.onnx"))
    c, r = rt.scalp_center, rt.scalp_radius
    scalp = Scalp(c, r)
    rng = np.random.default_rng(0)
    lo, hi = rt.training_latent.min(0), rt.training_latent.max(0)
    latents = rng.uniform(lo, hi, (64, rt.latent_dim)).astype(np.float32)[:, None, :]

    decode = median_ms(lambda z: rt.decode(z), latents, args.runs)
    cards = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r), latents, args.runs)
    full = median_ms(lambda z: hair_cards(push_outside(rt.decode(z)[0][0], scalp)[0], c, r), latents, args.runs)
    crossed = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r, crossed=True), latents, args.runs)
    mesh = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r).to_trimesh(), latents, args.runs)
    sample = hair_cards(rt.decode(latents[0])[0][0], c, r)
    print(f"S={rt.shape[0]} P={rt.shape[1]}: {len(np.unique(sample.strand))} cards, {len(sample.vertices)} vertices, "
          f"{len(sample.quads)} quads per hairstyle (median of {args.runs})")
    rows = [("decode only (onnxruntime)", decode), ("decode + cards", cards),
            ("decode + scalp repair (sphere) + cards", full), ("decode + crossed cards", crossed),
            ("decode + cards + trimesh.Trimesh", mesh), ("dissertation, Blender curves", DISSERTATION_S * 1e3)]
    for name, ms in rows:
        print(f"{name:<42} {ms:>9.3f} ms   {1e3 / ms:>8.0f} /s")
    print(f"cards: decode_cards_ms={cards:.3f} with_repair_ms={full:.3f} "
          f"speedup_vs_dissertation={DISSERTATION_S * 1e3 / cards:.0f}")


if __name__ == "__main__":
    main()
