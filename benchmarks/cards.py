"""Latent point -> hair cards: decode, scalp repair and every card layer at each level of detail, per hairstyle.

    python benchmarks/cards.py [--runs 1000] [--decoder DECODER.onnx]

The model: RBF GP-LVM on the embedded default data (n = 30, S = 342 roots x
P = 10 points), exported as a float32 decoder (trained and exported in a child
process by benchmarks/decode.py --prepare), or ``--decoder``. This process imports numpy,
onnxruntime, scipy and trimesh only, like a host. Each figure is the median
over --runs calls at latent points spread over the training range, in wall-clock
time and, beside it, in this thread's CPU time: on a virtual machine whose host
takes the CPU away ("steal", read from /proc/stat on Linux and printed for the
whole run) the wall clock grows while the CPU time the code needs does not.

The rows that count: ``Generator.cards(latent, lod=K)`` (decode + repair + all layers + base cap, what
every host runs) at each level of detail, compiled where numba is installed (:mod:`artcg.geometry.jit`),
and the finest and coarsest level again on the numpy path (``ARTCG_NO_JIT``: what a host without numba,
the Blender add-on, runs). Beside them, measured in the same run and so in the same machine state, the
anchor: the previous card mesh (one card per guide strand, the clump island, the base cap:
``cards_from_config`` + the cap, repaired on the strands' own segments) on the numpy path, whose time was 3.8 ms CPU when the machine was
quiet; the ratio of a level's median to the anchor's says what the layers cost whatever the machine's
load. And the dissertation's Blender pipeline: about 0.1 s per hairstyle (ten meshes a second, section 4.4).

Last line: ``cards: lod0_ms=<a> lod0_cpu_ms=<b> lod2_ms=<c> lod2_cpu_ms=<d> anchor_cpu_ms=<e> steal=<f>
triangles=<lod0>/<lod1>/<lod2>`` (steal: the share of the machine's CPU time its host took during the run,
``n/a`` where /proc/stat is not there).
"""

import argparse
import contextlib
import os
import statistics
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "benchmarks"))
sys.path.insert(0, ROOT)

from artcg.geometry.cap import cap_alpha, cap_cards  # noqa: E402
from artcg.geometry.cards import cards_from_config, concatenate  # noqa: E402
from artcg.geometry.children import has_hair  # noqa: E402
from artcg.geometry.material import ISLANDS  # noqa: E402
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


@contextlib.contextmanager
def numpy_path():
    """The geometry on its numpy path (``ARTCG_NO_JIT``, :mod:`artcg.geometry.jit`) inside the block."""
    was = os.environ.get("ARTCG_NO_JIT")
    os.environ["ARTCG_NO_JIT"] = "1"
    try:
        yield
    finally:
        if was is None:
            del os.environ["ARTCG_NO_JIT"]
        else:
            os.environ["ARTCG_NO_JIT"] = was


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
    ap.add_argument("--decoder", help="a decoder.onnx (default: the embedded data's, benchmarks/decode.py --prepare)")
    args = ap.parse_args()
    onnx = args.decoder or os.path.join(prepared_model(), "decoder.onnx")
    gen = Generator.from_file(onnx)
    rt = gen.decoder
    cfg = gen.config
    rng = np.random.default_rng(0)
    lo, hi = rt.training_latent.min(0), rt.training_latent.max(0)
    latents = rng.uniform(lo, hi, (64, rt.latent_dim))[:, None, :]
    for k in range(gen.lods):  # the per-scalp constants (triangulation, children's places, cap grid), once
        gen.card_plan(k)
    gen.cap  # noqa: B018

    # the anchor's repair as it was, on the strands' own segments (generate.refine = 1)
    before_refine = Generator(rt, {**cfg, "generate": {**cfg["generate"], "refine": 1}})

    def anchor(z):  # the previous card mesh: one card per guide, then the base cap
        hair = before_refine.strands(z[0], min_likelihood=0.0)
        s = hair.strands
        cards = cards_from_config(s, gen.scalp.center, gen.scalp.radius, cfg)
        alpha = cap_alpha(gen.cap, s, gen.scalp.center, has_hair(s, gen.scalp.radius, cfg["repair"]["min_length"]))
        return concatenate([cards, cap_cards(gen.cap, alpha, ISLANDS["cap"])])

    ticks = cpu_ticks()
    decode = median_ms(lambda z: rt.decode(z), latents, args.runs)
    repair = median_ms(lambda z: gen.strands(z[0], min_likelihood=0.0), latents, args.runs)
    with numpy_path():
        before = median_ms(anchor, latents, args.runs)
    levels = [median_ms(lambda z, k=k: gen.cards(z[0], min_likelihood=0.0, lod=k), latents, args.runs)
              for k in range(gen.lods)]
    with numpy_path():  # what hosts without numba run (the Blender add-on), and the anchor again: the
        # machine's state may change during the run
        plain = [median_ms(lambda z, k=k: gen.cards(z[0], min_likelihood=0.0, lod=k), latents, args.runs)
                 for k in (0, gen.lods - 1)]
        after = median_ms(anchor, latents, args.runs)
    steal = steal_share(ticks, cpu_ticks())
    sample = [gen.cards(latents[0][0], min_likelihood=0.0, lod=k).cards for k in range(gen.lods)]
    triangles = [2 * len(c.quads) for c in sample]
    print(f"S={rt.shape[0]} P={rt.shape[1]}, {os.path.basename(os.path.dirname(onnx)) or onnx}; median of {args.runs}")
    for k, c in enumerate(sample):
        cap = int((c.strand < 0).sum())
        print(f"  LOD{k}: {len(np.unique(c.strand[c.strand >= 0]))} cards, {len(c.vertices)} vertices, "
              f"{triangles[k]} triangles ({2 * cap} of them the base cap)")
    a = 0.5 * (before[1] + after[1])
    rows = [("decode only (onnxruntime)", decode, None), ("decode + repair (sphere)", repair, None),
            ("anchor: 1 card/guide + cap, numpy path", before, None)]
    rows += [(f"generator: decode + repair + all layers, LOD{k}", m, m[1] / a) for k, m in enumerate(levels)]
    rows += [(f"  the same on the numpy path, LOD{k}", m, m[1] / a) for k, m in zip((0, gen.lods - 1), plain)]
    rows += [("anchor again (numpy path)", after, None)]
    print(f"{'':<50} {'wall':>9}      {'per s':>8}   {'CPU':>9}   {'CPU / anchor':>12}")
    for name, (ms, cpu), ratio in rows:
        print(f"{name:<50} {ms:>9.3f} ms   {1e3 / ms:>8.0f} /s {cpu:>9.3f} ms   "
              + (f"{ratio:>12.2f}" if ratio is not None else ""))
    print(f"{'dissertation, Blender curves':<50} {DISSERTATION_S * 1e3:>9.3f} ms   {1 / DISSERTATION_S:>8.0f} /s")
    print(f"host steal during the run: {'n/a' if steal is None else f'{100 * steal:.1f} % of CPU time'}")
    last = len(levels) - 1
    print(f"cards: lod0_ms={levels[0][0]:.3f} lod0_cpu_ms={levels[0][1]:.3f} lod{last}_ms={levels[last][0]:.3f} "
          f"lod{last}_cpu_ms={levels[last][1]:.3f} anchor_cpu_ms={a:.3f} "
          f"steal={'n/a' if steal is None else f'{steal:.3f}'} triangles={'/'.join(map(str, triangles))}")


if __name__ == "__main__":
    main()
