"""What artcg makes of a model, written by the ``artcg`` command of a given checkout, to compare two commits.

    python data_tools/output_snapshot.py RUN_DIR --out SNAP_DIR [--checkout DIR] [--head HEAD.obj]
    python data_tools/output_snapshot.py --compare SNAP_A SNAP_B

A snapshot holds, at 6 latent points (3 training styles, 2 points between them, one far beyond):
the repaired strands (``--strands`` .npz) and GLB cards from the run directory (torch), OBJ cards
from its decoder.onnx (onnxruntime; with ``--head``, repaired against the head mesh), and a 2 x 2
preview sheet. ``--checkout`` runs that checkout's code (e.g. a ``git worktree`` of an older
commit); the default is this one. ``--compare`` prints, file by file, whether two snapshots are
identical bit for bit, or how far apart (strands in scalp radii), and exits non-zero when any
differs beyond float32 parity (1e-6 r).
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PARITY = 1e-6  # scalp radii: float32 rounding of strands a few radii from the origin


def latents(run):
    with np.load(os.path.join(run, "model.npz")) as z:
        X = z["X"]
    a, b, c = X[0], X[len(X) // 2], X[-1]
    return [a, b, c, 0.5 * (a + b), 0.5 * (b + c), 4.0 * (c - X.mean(0)) + X.mean(0)]


def snapshot(run, out, checkout, head=None):
    os.makedirs(out, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": checkout}

    def artcg(*args):
        res = subprocess.run([sys.executable, "-m", "artcg.hosts.cli", *map(str, args)], cwd=checkout, env=env,
                             capture_output=True, text=True)
        if res.returncode:
            raise SystemExit(f"artcg {' '.join(map(str, args))} failed:\n{res.stderr[-2000:]}")

    points = latents(run)
    for i, z in enumerate(points):
        zs = [f"{v:.17g}" for v in z]
        artcg("generate", run, "--latent", *zs, "--out", os.path.join(out, f"{i}.glb"),
              "--strands", os.path.join(out, f"{i}.npz"))
        extra = ["--head", head] if head else []
        artcg("generate", os.path.join(run, "decoder.onnx"), "--latent", *zs,
              "--out", os.path.join(out, f"{i}_onnx.obj"), "--strands", os.path.join(out, f"{i}_onnx.npz"), *extra)
    artcg("preview", run, "--out", os.path.join(out, "preview.png"), "--grid", "2", "--thumb", "96")
    with open(os.path.join(run, "model.json")) as f:
        radius = json.load(f)["scalp_radius"]
    with open(os.path.join(out, "snapshot.json"), "w") as f:
        json.dump({"run": os.path.abspath(run), "checkout": checkout, "scalp_radius": radius,
                   "latents": [np.asarray(z).tolist() for z in points]}, f)
    return out


def compare(a, b):
    """(lines, worst strand difference in scalp radii, files that differ beyond parity)."""
    with open(os.path.join(a, "snapshot.json")) as f:
        radius = json.load(f)["scalp_radius"]
    names = sorted((set(os.listdir(a)) | set(os.listdir(b))) - {"snapshot.json"})
    lines, worst, bad = [], 0.0, []
    for name in names:
        pa, pb = os.path.join(a, name), os.path.join(b, name)
        if not (os.path.isfile(pa) and os.path.isfile(pb)):
            lines.append(f"{name}: only in {a if os.path.isfile(pa) else b}")
            bad.append(name)
            continue
        with open(pa, "rb") as fa, open(pb, "rb") as fb:
            same = fa.read() == fb.read()
        if same:
            lines.append(f"{name}: identical bit for bit")
            continue
        if name.endswith(".npz"):
            with np.load(pa) as za, np.load(pb) as zb:
                d = float(np.abs(za["strands"].astype(np.float64) - zb["strands"]).max() / radius)
                lik = float(abs(za["likelihood"] - zb["likelihood"]))
            worst = max(worst, d)
            lines.append(f"{name}: strands within {d:.3g} r, likelihood within {lik:.3g}")
            if d > PARITY:
                bad.append(name)
        elif name.endswith(".png"):
            from PIL import Image
            ia, ib = (np.asarray(Image.open(p).convert("RGB"), np.int16) for p in (pa, pb))
            d = int(np.abs(ia - ib).max()) if ia.shape == ib.shape else -1
            lines.append(f"{name}: pixels differ by at most {d} of 255")
            if d != 0:
                bad.append(name)
        else:
            lines.append(f"{name}: bytes differ")
            bad.append(name)
    return lines, worst, bad


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run", nargs="?", help="run directory with decoder.onnx (train.py, export.py)")
    ap.add_argument("--out", help="snapshot folder to write")
    ap.add_argument("--checkout", default=ROOT, help="the artcg checkout whose code makes the snapshot")
    ap.add_argument("--head", help="head mesh for the decoder's OBJ cards")
    ap.add_argument("--compare", nargs=2, metavar=("SNAP_A", "SNAP_B"), help="compare two snapshots")
    args = ap.parse_args(argv)
    if args.compare:
        lines, worst, bad = compare(*args.compare)
        print("\n".join(lines))
        print(f"compare: {len(lines) - len(bad)} of {len(lines)} files identical or within float32 parity; "
              f"worst strand difference {worst:.3g} r")
        return 1 if bad else 0
    if not (args.run and args.out):
        ap.error("give RUN_DIR and --out, or --compare SNAP_A SNAP_B")
    print(f"wrote {snapshot(os.path.abspath(args.run), os.path.abspath(args.out), os.path.abspath(args.checkout), args.head)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
