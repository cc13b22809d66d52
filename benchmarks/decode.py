"""Decode latency and throughput: the ONNX decoder (onnxruntime) against torch eager and GPy's predict.

    python benchmarks/decode.py [--calls 2000] [--batch 4096]

The model: RBF GP-LVM on the embedded default data (n = 30 synthetic styles,
S = 342 roots x P = 10 points = 10,260 values), exported as float32. Single
latency is the median over --calls individual calls of one latent point
(onnxruntime with one intra-op thread; the full artcg.runtime.decoder.decode,
input checks included, and the bare session.run), measured in --processes
fresh child processes that import numpy and onnxruntime only, as a host
application would; the median over processes is reported (single-call
latency varies from process to process and from day to day on this shared
machine, so compare rows of one run, not runs). Batch throughput is the
median over 7 runs of --batch random latents in the manifold window
(artcg.runtime.decoder decodes them BATCH_CHUNK rows per session.run). The anchor
row is the same data trained with ``train.representation = "world"``: its
graph is the kernel, one matrix product and a reshape, the floor under the
default root-frame decoder's non-linear finish (Sin, Cos, CumSum). GPy's
predict runs on a GPy GPLVM holding the same X, normalised Y and
hyperparameters (pip install -e ".[bench]").

Last line: ``decode: single_us=<a> batch_per_s=<b> speedup_vs_gpy=<c>`` with c =
GPy's single-latent predict time / ours.

    python benchmarks/decode.py --compare A.onnx B.onnx [...] [--processes 9]

Side by side instead: the given decoders (e.g. one model exported by two versions of the code)
timed in turn, A B A B ..., each time in a fresh host process, so they share the machine's
drift; the same latents (uniform over the first decoder's training latents) for all. Prints
each decoder's medians over processes, its fastest process (least disturbed by other work),
and both ratios to A; last line ``decode-compare: A_us=<a> B_us=<b> ... B_ratio=<b/a>
B_ratio_fastest=<...> ...`` (single-latent Runtime.decode).
"""

import argparse
import atexit
import json
import os
import shutil
import subprocess
import statistics
import sys
import tempfile
import time
import warnings

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from artcg.runtime.decoder import Runtime  # noqa: E402


def median_seconds(f, runs, warm):
    """Median wall time of ``runs`` calls of f after ``warm`` untimed ones."""
    for _ in range(warm):
        f()
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def per_call(f, calls, warm=200):
    return median_seconds(f, calls, warm)


def per_batch(f, batch, runs=7):
    return batch / median_seconds(f, runs, 1)


def prepared_model(representation="root_frame"):
    """Train and export the default benchmark model in a child process; returns its folder.

    ``representation``: the default "root_frame", or "world" for the anchor (a graph that is only
    the kernel, one matrix product and a reshape: the floor any representation's decode sits on).

    The folder holds model.npz / model.json, decoder.onnx and its images; it is removed when the
    process exits. A child process keeps torch (and its idle thread pool) out of the measuring process.
    """
    folder = tempfile.mkdtemp(prefix="artcg-bench-")
    atexit.register(shutil.rmtree, folder, True)
    subprocess.run([sys.executable, os.path.abspath(__file__), "--prepare", folder, representation], check=True)
    return folder


def host_timings(path, calls, batch, lo, hi):
    """onnxruntime figures, measured as a host sees them: numpy + onnxruntime only, no torch in the process."""
    rng = np.random.default_rng(0)
    one = rng.uniform(lo, hi, (1, len(lo))).astype(np.float32)
    many = rng.uniform(lo, hi, (batch, len(lo))).astype(np.float32)
    rt = Runtime(path, threads=1)
    feed = {"latent": one}
    out = {"single_rt": per_call(lambda: rt.decode(one), calls),
           "single_run": per_call(lambda: rt.session.run(None, feed), calls),
           "batch_rt": per_batch(lambda: rt.decode(many), batch)}
    rt_all = Runtime(path, threads=os.cpu_count())
    out["batch_rt_all"] = per_batch(lambda: rt_all.decode(many), batch)
    return out


def gpy_model(model):
    warnings.filterwarnings("ignore", category=ImportWarning)
    import GPy
    gp = model.gplvm
    k = GPy.kern.RBF(model.latent_dim, variance=gp.kernel.variance.item(),
                     lengthscale=gp.kernel.lengthscale.detach().numpy(), ARD=True)
    m = GPy.models.GPLVM(gp.Y.numpy(), model.latent_dim, X=model.X.copy(), kernel=k)
    m.likelihood.variance = gp.noise.item()
    return m


def compare(args):
    """--compare: each decoder in turn in fresh host processes, ``args.processes`` rounds."""
    paths = [os.path.abspath(p) for p in args.compare]
    for p in paths:
        if not os.path.isfile(p):
            sys.exit(f"error: no decoder at {p}")
    X = Runtime(paths[0]).training_latent
    lo, hi = json.dumps(X.min(0).tolist()), json.dumps(X.max(0).tolist())
    runs = {p: [] for p in paths}
    for _ in range(args.processes):
        for p in paths:  # alternating, so every decoder sees the same drift of this shared machine
            child = subprocess.run([sys.executable, __file__, "--calls", str(args.calls), "--batch", str(args.batch),
                                    "--host", p, lo, hi], capture_output=True, text=True, check=True)
            runs[p].append(json.loads(child.stdout.strip().splitlines()[-1]))
    med = {p: {k: statistics.median(x[k] for x in runs[p]) for k in runs[p][0]} for p in paths}
    # the fastest process: the figure least disturbed by other work on a shared machine
    best = {p: min(x["single_rt"] for x in runs[p]) for p in paths}
    first, a = med[paths[0]], paths[0]
    print(f"{'decoder':<44} {'single, us':>11} {'fastest':>8} {'bare run, us':>13} {'batch, latents/s':>17} "
          f"{'ratio':>6} {'fastest':>8}")
    for p in paths:
        m = med[p]
        print(f"{p[-44:]:<44} {m['single_rt'] * 1e6:>11.1f} {best[p] * 1e6:>8.1f} {m['single_run'] * 1e6:>13.1f} "
              f"{m['batch_rt']:>17,.0f} {m['single_rt'] / first['single_rt']:>6.3f} {best[p] / best[a]:>8.3f}")
        print(f"{'':<44} per process: " + ", ".join(f"{x['single_rt'] * 1e6:.1f}" for x in runs[p]))
    names = [chr(ord("A") + i) for i in range(len(paths))]
    print("decode-compare: " + " ".join(f"{n}_us={med[p]['single_rt'] * 1e6:.1f}" for n, p in zip(names, paths)) + " "
          + " ".join(f"{n}_ratio={med[p]['single_rt'] / first['single_rt']:.3f} "
                     f"{n}_ratio_fastest={best[p] / best[a]:.3f}" for n, p in zip(names[1:], paths[1:])))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--calls", type=int, default=2000)
    ap.add_argument("--batch", type=int, default=4096)
    ap.add_argument("--processes", type=int, default=5, help="fresh host processes; the median is reported")
    ap.add_argument("--host", nargs=3, metavar=("ONNX", "LO", "HI"), help=argparse.SUPPRESS)
    ap.add_argument("--prepare", nargs=2, metavar=("DIR", "REPRESENTATION"), help=argparse.SUPPRESS)
    ap.add_argument("--compare", nargs="+", metavar="ONNX", help="time these decoders side by side instead")
    args = ap.parse_args()
    if args.compare:
        return compare(args)
    if args.host:  # child process 2: the host's view, no torch imported
        path, lo, hi = args.host[0], json.loads(args.host[1]), json.loads(args.host[2])
        print(json.dumps(host_timings(path, args.calls, args.batch, np.array(lo), np.array(hi))))
        assert "torch" not in sys.modules
        return

    if args.prepare:  # child process 1: train and export, so the timing child starts on a quiet machine
        from artcg.config import load_config
        from artcg.extraction.dataset import synthetic_dataset
        from artcg.model.export import export
        from artcg.model.hair_model import save_model
        from artcg.model.training import train_model
        folder, representation = args.prepare
        cfg = load_config(os.path.join(ROOT, "configs", "default.toml"))
        cfg["train"]["representation"] = representation
        ds, _ = synthetic_dataset(os.path.join(ROOT, "data"), 30, 0, cfg)
        model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
        save_model(model, folder)
        export(model, os.path.join(folder, "decoder.onnx"), "float32")
        return

    def hosted(path, processes):
        meta = Runtime(path).training_latent
        lo, hi = meta.min(0), meta.max(0)
        hosts = []
        for _ in range(processes):
            child = subprocess.run([sys.executable, __file__, "--calls", str(args.calls), "--batch", str(args.batch),
                                    "--host", path, json.dumps(lo.tolist()), json.dumps(hi.tolist())],
                                   capture_output=True, text=True, check=True)
            hosts.append(json.loads(child.stdout.strip().splitlines()[-1]))
        return hosts, {k: statistics.median(x[k] for x in hosts) for k in hosts[0]}

    tmp = prepared_model("root_frame")
    path = os.path.join(tmp, "decoder.onnx")
    hosts, h = hosted(path, args.processes)
    print("onnxruntime single-latent medians per process, us: "
          + ", ".join(f"{x['single_rt'] * 1e6:.1f}" for x in hosts))
    _, anchor = hosted(os.path.join(prepared_model("world"), "decoder.onnx"), args.processes)

    import torch

    from artcg.model.hair_model import load_model
    model = load_model(tmp)
    n, (S, P) = len(model.names), model.shape
    import onnx
    # alpha: the (n, part) matrices alpha0, alpha1, ..., one per lifted part
    alpha = sum(np.prod(t.dims) for t in onnx.load(path).graph.initializer if t.name.startswith("alpha"))
    print(f"model: rbf, n={n}, S={S}, P={P} ({S * P * 3:,} values), decoder {os.path.getsize(path) / 1e6:.2f} MB "
          f"(alpha alone {alpha * 4 / 1e6:.2f} MB float32)")
    rng = np.random.default_rng(0)
    lo, hi = model.X.min(0), model.X.max(0)
    one32 = rng.uniform(lo, hi, (1, model.latent_dim)).astype(np.float32)
    one64 = one32.astype(np.float64)
    many32 = rng.uniform(lo, hi, (args.batch, model.latent_dim)).astype(np.float32)

    single_rt, batch_rt = h["single_rt"], h["batch_rt"]
    rows = [("onnxruntime, artcg.runtime.decoder.decode", single_rt, batch_rt),
            ("onnxruntime, bare session.run", h["single_run"], None),
            (f"onnxruntime, {os.cpu_count()} threads (batch)", None, h["batch_rt_all"]),
            ("anchor: world-representation decoder, rt", anchor["single_rt"],
             max(anchor["batch_rt"], anchor["batch_rt_all"]))]
    batch_rt_all = h["batch_rt_all"]

    torch.set_num_threads(1)
    single_torch = per_call(lambda: model.predict(one64), args.calls)
    batch_torch = per_batch(lambda: model.predict(many32.astype(np.float64)), args.batch)
    rows.append(("torch eager, HairModel.predict (float64)", single_torch, batch_torch))
    from artcg.model.export import Decoder
    dec = Decoder(model, torch.float32).eval()
    t_one, t_many = torch.from_numpy(one32), torch.from_numpy(many32)
    with torch.no_grad():
        single_dec = per_call(lambda: dec(t_one), args.calls)
        batch_dec = per_batch(lambda: dec(t_many), args.batch)
    rows.append(("torch eager, the exported Decoder (float32)", single_dec, batch_dec))

    single_gpy = batch_gpy = None
    try:
        m = gpy_model(model)
        single_gpy = per_call(lambda: m.predict(one64), min(args.calls, 1000))
        batch_gpy = per_batch(lambda: m.predict(many32.astype(np.float64)), args.batch, runs=3)
        rows.append(("GPy GPLVM.predict", single_gpy, batch_gpy))
    except ImportError:
        print("# GPy not installed (pip install -e '.[bench]'): GPy rows skipped")

    print(f"{'decoder':<42} {'single latent, us':>18} {'batch, latents/s':>18}")
    for name, single, batch in rows:
        s = f"{single * 1e6:>18.1f}" if single else f"{'':>18}"
        b = f"{batch:>18,.0f}" if batch else f"{'':>18}"
        print(f"{name:<42} {s} {b}")
    speed = single_gpy / single_rt if single_gpy else float("nan")
    print(f"decode: single_us={single_rt * 1e6:.1f} batch_per_s={max(batch_rt, batch_rt_all):.0f} "
          f"speedup_vs_gpy={speed:.1f}")


if __name__ == "__main__":
    main()
