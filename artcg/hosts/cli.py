"""The ``artcg`` command: generate hair cards, preview the latent space, project existing hair.

    artcg generate MODEL --latent X Y --out hair.glb [--head HEAD.obj] [--min-likelihood T]
    artcg preview MODEL --out grid.png [--grid 4] [--at grid|peaks] [--head HEAD.obj]
    artcg project MODEL mesh.obj [--head HEAD.obj] [--json]
    artcg serve MODEL [--port 8000] [--host 127.0.0.1] [--head HEAD.obj] [--experiment N [--seed K]]
    artcg activity RUN_DIR [--out REPORT_DIR] [--logs PATH ...]

MODEL is a run directory (train.py) or a decoder.onnx (export.py).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ..config import CARD_ALIASES, HOST_TABLES, add_config_options, overrides, with_overrides
from ..files import InputError, check_output
from ..runtime.source import Source
from ..runtime.generator import Generator
from ..geometry.scalp import reference_head
from ..runtime.writers import FORMATS
from ..geometry.children import has_hair
from ..files import save_png
from .preview import preview_points, preview_sheet
from ..config import generative_part, load_config
from ..extraction.dataset import MESH_EXTENSIONS, TIME_LIMIT, extract
from ..geometry.mesh import load_mesh
from .serve import make_server
from . import activity
from .experiment import read_logs, write_report
from ..runtime.writers import formats_table
from .serve import ServeError
from ..runtime.generator import LikelihoodError
from ..files import recover_run


def _port(text):
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a TCP port (0-65535)")
    return port


def int_in(lo, hi):
    """An argparse type: an integer in [lo, hi] (no unbounded work, no empty pictures)."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"{value} is not in [{lo}, {hi}]")
        return value
    return parse


def _negative_numbers(argv):
    """argv with numbers such as -1e-3 written as -0.001: argparse takes "-1e-3" for an option."""
    out = []
    for tok in argv:
        if tok.startswith("-") and len(tok) > 1 and not tok.startswith("--"):
            try:
                out.append(np.format_float_positional(float(tok), trim="-"))
                continue
            except ValueError:
                pass
        out.append(tok)
    return out


def _config(source, args):
    """The model's config with the command line's ``--set`` and flags over it, checked as a config file is."""
    return with_overrides(source.config, overrides(args))


def cmd_generate(args):

    check_output(args.out, tuple(FORMATS), "hair file")  # both outputs before any work, so none is half done
    if args.strands:
        check_output(args.strands, (".npz",), "strands file")
    source = Source(args.model)
    cfg = _config(source, args)
    generator = Generator(source, cfg, reference_head(args.head, cfg))
    groom = FORMATS[os.path.splitext(args.out)[1].lower()].product == "groom"
    if not groom and not 0 <= args.lod < generator.lods:
        raise InputError(f"--lod {args.lod} out of range: the config's cards.lods has "
                         f"{generator.lods} levels (0 .. {generator.lods - 1})")
    hair = generator.strands(args.latent) if groom else generator.cards(args.latent, lod=args.lod)
    t = time.perf_counter()
    generator.write(hair, args.out)
    written = time.perf_counter() - t
    if args.strands:
        generator.write(hair, args.strands)
    c = hair.cards
    if hair.plausibility < 1.0:  # NaN (an older decoder) says nothing
        print(f"warning: {1.0 - hair.plausibility:.1%} of the strands at this latent went beyond what the training "
              "styles do at their roots (longer, or rising higher) and the decoder held them to it; a point "
              "nearer a training style keeps its hair as decoded", file=sys.stderr)
    print(f"latent {np.round(hair.latent, 4).tolist()}: likelihood {hair.likelihood:.3f}, plausibility "
          f"{hair.plausibility:.3f}; "
          + (f"{int(has_hair(hair.strands, generator.scalp.radius, cfg['repair']['min_length']).sum())} guides and "
             f"{cfg['groom']['strands']} child strands; " if groom else
             f"{len(np.unique(c.strand[c.strand >= 0]))} cards, {len(c.vertices)} vertices, {len(c.quads)} quads; ") +
          f"points inside the head {hair.repair['inside_before']:.2%} -> {hair.repair['inside_after']:.2%}; "
          f"decode {hair.seconds['decode'] * 1e3:.2f} ms, repair {hair.seconds['repair'] * 1e3:.2f} ms, "
          + (f"groom and file {written * 1e3:.2f} ms" if groom else f"cards {hair.seconds['cards'] * 1e3:.2f} ms"))
    print(f"wrote {args.out}")
    return 0


def cmd_preview(args):

    check_output(args.out, (".png",), "preview sheet")
    source = Source(args.model)
    cfg = _config(source, args)
    latent, uv = preview_points(source, args.grid, args.at)
    wanted = args.grid * args.grid
    if len(latent) < wanted:
        print(f"the likelihood has {len(latent)} separate peaks, fewer than the {wanted} asked for: "
              f"previewing all {len(latent)}", file=sys.stderr)
    generator = Generator(source, cfg, reference_head(args.head, cfg))
    hairs = [generator.cards(z, min_likelihood=0.0) for z in latent]  # a preview shows every point
    likelihood = np.array([h.likelihood for h in hairs])
    sheet, _ = preview_sheet(source, source.manifold_image(), uv, likelihood, [h.cards for h in hairs],
                             generator.scalp.head, args.thumb, args.grid)
    save_png(sheet, args.out)
    print(f"wrote {args.out}: manifold ({source.manifold.size} px) and {len(hairs)} previews at the {args.at} "
          f"points, likelihood {likelihood.min():.2f} .. {likelihood.max():.2f}")
    return 0


def cmd_project(args):

    source = Source(args.model)
    cfg = with_overrides(load_config(overrides=generative_part(source.config)), overrides(args))
    # the model's scalp sphere, so the mesh lands on the same roots
    cfg["scalp"]["center"], cfg["scalp"]["radius"] = list(map(float, source.scalp_center)), float(source.scalp_radius)
    t0 = time.perf_counter()
    ds = extract([args.mesh], cfg, head=args.head, mirror=False, time_limit=TIME_LIMIT)
    latent, likelihood = source.project(ds.strands, _hair_triangles(args.mesh, cfg, len(ds.strands)))
    result = [{"name": str(n), "latent": z.tolist(), "likelihood": float(lk), "coverage": float(cv)}
              for n, z, lk, cv in zip(ds.names, latent, likelihood, ds.coverage)]
    if args.json:
        print(json.dumps(result if len(result) > 1 else result[0]))
    else:
        for r in result:
            print(f"{r['name']}: latent {np.round(r['latent'], 4).tolist()}, likelihood {r['likelihood']:.3f} "
                  f"(coverage {r['coverage']:.1%}, {time.perf_counter() - t0:.2f} s)")
    return 0


def _hair_triangles(path, cfg, count):
    """[(vertices (V, 3), triangles (F, 3))] of a hair-card mesh, whose silhouette the projection
    matches; None for a strand groom (its strands are the silhouette) or when the file gave no style."""
    if count != 1 or not os.fspath(path).lower().endswith(MESH_EXTENSIONS):
        return None
    mesh = load_mesh(path, cfg["mesh"]["up"])
    return [(np.asarray(mesh.vertices, np.float64), mesh.faces)]


def cmd_serve(args):

    server = make_server(args.model, args.host, args.port, args.head, args.experiment, args.seed, overrides(args))
    host, port = server.server_address[:2]
    if host not in ("127.0.0.1", "::1", "localhost"):
        print(f"warning: serving on {host}, reachable from other machines on the network; anyone who can reach "
              "it can read the model and, through the page, add to its activity log. Use --host 127.0.0.1 "
              "unless you mean this", file=sys.stderr, flush=True)
    mode = f"an experiment of {args.experiment} targets (seed {args.seed}), " if args.experiment else ""
    print(f"artcg explorer on http://{host}:{port}/  ({mode}activity log: {server.log_path}; Ctrl-C stops)",
          flush=True)
    try:
        server.serve_forever()
    except KeyboardInterrupt:
        pass
    finally:
        server.server_close()
    return 0


SHOWN_PROBLEMS = 20  # skipped log lines printed; the report lists them all


def cmd_activity(args):
    import os


    if not os.path.isdir(args.run_dir):
        raise InputError(f"{args.run_dir}: give the run directory (its activity.jsonl is read)")
    source = Source(args.run_dir)
    paths = [os.path.join(args.run_dir, "activity.jsonl")] if os.path.isfile(
        os.path.join(args.run_dir, "activity.jsonl")) else []
    records, problems = read_logs(paths + list(args.logs or []))
    kept = []
    for rec in records:  # a log of another model (another latent space) is not this one's
        why = activity.validate({k: v for k, v in rec.items() if k != "_source"}, source.latent_dim)
        if why:
            problems.append(f"{rec['_source']}: a record of another model? {why}; skipped")
        else:
            kept.append(rec)
    records = kept
    for p in problems[:SHOWN_PROBLEMS]:
        print(f"skipped: {p}", file=sys.stderr)
    if len(problems) > SHOWN_PROBLEMS:
        print(f"... and {len(problems) - SHOWN_PROBLEMS} more skipped (all in the report)", file=sys.stderr)
    if not records:
        raise InputError(f"{args.run_dir}: no activity records found (activity.jsonl, or --logs for the Blender "
                         "add-on's log folder)")
    out = args.out or os.path.join(args.run_dir, "activity-report")
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"{out}: is a file; --out is the report folder")
    check_output(os.path.join(out, "index.html"), (".html",), "report")
    report = write_report(source, records, out, problems)
    s = report["summary"]
    found = (f"; {s['trials']} target trials in {s['sessions']} sessions, median error {s['median_error_percent']:.1f} %"
             f", {s['found_rate']:.0%} within {s['found_within_percent']:g} %") if s.get("trials") else ""
    print(f"wrote {out}: index.html, report.json and {len(report['trials'])} path plots{found}")
    return 0


def build_parser():
    """The ``artcg`` command's parser: one sub-command per verb, each with its ``run`` function."""
    ap = argparse.ArgumentParser(prog="artcg", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)


    g = sub.add_parser("generate", help="latent point -> hair cards (OBJ keeps quads; GLB, glTF, PLY)",
                       epilog="output formats (--out, by suffix):\n" + formats_table(),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    g.add_argument("model", help="run directory or decoder.onnx")
    g.add_argument("--latent", type=float, nargs="+", required=True, help="latent coordinates (q numbers)")
    g.add_argument("--out", required=True, help="the file to write; its suffix picks the format (below)")
    g.add_argument("--head", help="reference head mesh: scalp repair tests against its surface")
    g.add_argument("--strands", help="also write the repaired strands to this .npz")
    g.add_argument("--lod", type=int, default=0, help="level of detail of the cards (0 = finest; cards.lods); "
                   ".glb and .gltf hold it and every coarser level (MSFT_lod)")
    add_config_options(g, CARD_ALIASES + ("--min-likelihood", "--min-plausibility"), HOST_TABLES)
    g.set_defaults(run=cmd_generate)

    p = sub.add_parser("preview", help="the manifold image beside rendered thumbnails across it")
    p.add_argument("model", help="run directory or decoder.onnx")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--grid", type=int_in(1, 16), default=4, help="k: k x k thumbnails (1-16)")
    p.add_argument("--at", choices=("grid", "peaks"), default="grid",
                   help="thumbnails at a grid over the window, or at the brightest likelihood peaks")
    p.add_argument("--thumb", type=int_in(32, 2048), default=192, help="thumbnail view size, pixels (32-2048)")
    p.add_argument("--head", help="reference head mesh (silhouette and scalp repair)")
    add_config_options(p, CARD_ALIASES, HOST_TABLES)
    p.set_defaults(run=cmd_preview)

    j = sub.add_parser("project", help="an existing hairstyle -> latent coordinates and likelihood")
    j.add_argument("model", help="run directory or decoder.onnx")
    j.add_argument("mesh", help="hair mesh (OBJ, GLB, PLY, ...)")
    j.add_argument("--head", help="reference head mesh (root distances)")
    j.add_argument("--json", action="store_true", help="print JSON")
    add_config_options(j, (), ("mesh",))
    j.set_defaults(run=cmd_project)

    w = sub.add_parser("serve", help="the browser explorer: decode in the page with onnxruntime-web")
    w.add_argument("model", help="run directory (with decoder.onnx) or decoder.onnx")
    w.add_argument("--port", type=_port, default=8000, help="TCP port, 0-65535 (0: any free port)")
    w.add_argument("--host", default="127.0.0.1", help="bind address (default loopback only)")
    w.add_argument("--head", help="reference head mesh to draw (default: the scalp sphere)")
    w.add_argument("--experiment", type=int_in(0, 50), default=0, metavar="N",
                   help="run the latent application experiment: N target hairstyles to find (1-50)")
    w.add_argument("--seed", type=int_in(0, 2**31 - 1), default=0, help="the experiment's choice of targets")
    add_config_options(w, CARD_ALIASES + ("--min-likelihood", "--min-plausibility"), HOST_TABLES)
    w.set_defaults(run=cmd_serve)

    a = sub.add_parser("activity", help="activity logs -> tables, path plots and an HTML report (experiments)")
    a.add_argument("run_dir", help="run directory (reads its activity.jsonl)")
    a.add_argument("--out", help="report folder (default RUN_DIR/activity-report)")
    a.add_argument("--logs", nargs="+", help="more logs: files or folders (the Blender add-on's log folder)")
    a.set_defaults(run=cmd_activity)
    return ap


def main(argv=None):
    args = build_parser().parse_args(_negative_numbers(sys.argv[1:] if argv is None else list(argv)))
    recover_run(getattr(args, "model", None) or getattr(args, "run_dir", None))  # what a killed train.py left
    try:
        return args.run(args)
    except (InputError, LikelihoodError, ServeError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:  # writing: a full disk, a folder made read-only meanwhile
        print(f"error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
