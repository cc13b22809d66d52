"""Latent point -> hair cards: decode, scalp repair and card geometry, per hairstyle.

    python benchmarks/cards.py [--runs 1000]

The model: RBF GP-LVM on the embedded default data (n = 30, S = 342 roots x
P = 10 points), exported as a float32 decoder (trained and exported in a child
process by benchmarks/decode.py --prepare). This process imports numpy,
onnxruntime, scipy and trimesh only, like a host. Each figure is the median
over --runs calls at latent points spread over the training range, in wall-clock
time and, beside it, in this thread's CPU time: on a virtual machine whose host
takes the CPU away ("steal", read from /proc/stat on Linux and printed for the
whole run) the wall clock grows while the CPU time the code needs does not. The
anchor is the dissertation's Blender pipeline: about 0.1 s per hairstyle (ten
meshes a second, section 4.4).

Last line: ``cards: decode_cards_ms=<a> with_repair_ms=<b> with_repair_cpu_ms=<c> steal=<d>
speedup_vs_dissertation=<e>`` (steal: the share of the machine's CPU time its host took during the run,
``n/a`` where /proc/stat is not there).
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

from artcg.geometry.cards import hair_cards  # noqa: E402
from artcg.runtime.generator import Generator  # noqa: E402
from decode import prepared_model  # noqa: E402

DISSERTATION_S = 0.1


def median_ms(f, latents, runs):
    """(wall-clock, thread CPU time) medians in ms of f over ``runs`` latents."""
    for z in latents[:50]:
        f(z)
    wall, cpu = [], []
    for i in range(runs):
        z = latents[i % len(latents)]
        t0, c0 = time.perf_counter(), time.thread_time()
        f(z)
        c1, t1 = time.thread_time(), time.perf_counter()
        wall.append(t1 - t0)
        cpu.append(c1 - c0)
    return statistics.median(wall) * 1e3, statistics.median(cpu) * 1e3


def cpu_ticks():
    """The machine's CPU time counters (user ... steal) from /proc/stat, or None off Linux."""
    try:
        with open("/proc/stat") as f:
            return [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None


def steal_share(before, after):
    """The share of all CPU time between two :func:`cpu_ticks` readings that the host took (steal)."""
    if before is None or after is None or len(before) < 8:
        return None
    d = [b - a for a, b in zip(before, after)]
    return d[7] / max(sum(d), 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=1000)
    args = ap.parse_args()
    tmp = prepared_model()
    gen = Generator.from_file(os.path.join(tmp, "decoder.onnx"))
    rt = gen.decoder
    c, r = rt.scalp_center, rt.scalp_radius
    rng = np.random.default_rng(0)
    lo, hi = rt.training_latent.min(0), rt.training_latent.max(0)
    latents = rng.uniform(lo, hi, (64, rt.latent_dim)).astype(np.float32)[:, None, :]

    ticks = cpu_ticks()
    decode = median_ms(lambda z: rt.decode(z), latents, args.runs)
    cards = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r), latents, args.runs)
    full = median_ms(lambda z: gen.cards(z[0]), latents, args.runs)  # what every host runs
    crossed = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r, crossed=True), latents, args.runs)
    mesh = median_ms(lambda z: hair_cards(rt.decode(z)[0][0], c, r).to_trimesh(), latents, args.runs)
    steal = steal_share(ticks, cpu_ticks())
    sample = hair_cards(rt.decode(latents[0])[0][0], c, r)
    print(f"S={rt.shape[0]} P={rt.shape[1]}: {len(np.unique(sample.strand))} cards, {len(sample.vertices)} vertices, "
          f"{len(sample.quads)} quads per hairstyle (median of {args.runs})")
    rows = [("decode only (onnxruntime)", decode), ("decode + cards", cards),
            ("generator: decode + repair (sphere) + cards", full), ("decode + crossed cards", crossed),
            ("decode + cards + trimesh.Trimesh", mesh)]
    print(f"{'':<46} {'wall':>9}      {'per s':>8}   {'CPU':>9}")
    for name, (ms, cpu) in rows:
        print(f"{name:<46} {ms:>9.3f} ms   {1e3 / ms:>8.0f} /s {cpu:>9.3f} ms")
    print(f"{'dissertation, Blender curves':<46} {DISSERTATION_S * 1e3:>9.3f} ms   {1 / DISSERTATION_S:>8.0f} /s")
    print(f"host steal during the run: {'n/a' if steal is None else f'{100 * steal:.1f} % of CPU time'}")
    print(f"cards: decode_cards_ms={cards[0]:.3f} with_repair_ms={full[0]:.3f} with_repair_cpu_ms={full[1]:.3f} "
          f"steal={'n/a' if steal is None else f'{steal:.3f}'} speedup_vs_dissertation={DISSERTATION_S * 1e3 / cards[0]:.0f}")


if __name__ == "__main__":
    main()
