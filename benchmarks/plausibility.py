"""Plausibility of the whole map (../shared/fidelity.md): the grid and the pairwise blends of any run.

    python benchmarks/plausibility.py RUN_OR_DECODER [--grid 16] [--out DIR] [--head HEAD] [--thumb 72]

RUN_OR_DECODER is a run directory (its decoder.onnx; export one first with python export.py RUN)
or an .onnx file. Everything is measured on the decoder's own output as a host gets it
(artcg.runtime.decoder.Runtime: onnxruntime, raw strands before scalp repair), by
artcg.model.plausibility (its docstring has every definition and how each is read):

* the grid x grid latent points over the manifold window, and t = 0.25, 0.5, 0.75 on the straight
  latent line between every pair of training styles ("blends");
* the same grid stretched 1.5 x about the window's centre ("beyond"), and the training latents
  themselves (a self-check: 0 everywhere by construction);
* the reference: the real training strands decoded at the training latents.

Prints a table and a last line ``plausibility: key=value ...`` (fractions, not percent); writes
DIR/plausibility.json (every figure and each latent point's counts) and contact sheets,
DIR/plausibility_grid.png, DIR/plausibility_beyond.png and DIR/plausibility_training.png (the
training styles decoded, for comparison): per cell the decoded raw strands as
reference ribbons (0.25 r wide) from the front and the side, with the head (--head, else the scalp
sphere); overshooting strands red, out-of-envelope ones blue; a cell's frame red when it holds an
overshooting strand, blue when it holds an out-of-envelope one. Every thumbnail has the same window
(head and real reference strands x 1.15), so hair reaching beyond it is cut at the frame. DIR
defaults to runs/plausibility/<name of the run or decoder>.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from PIL import Image, ImageDraw  # noqa: E402

from artcg.model import plausibility as pl  # noqa: E402

OVERSHOOT_COLOUR = (215, 25, 25)
OUT_COLOUR = (40, 90, 235)
PLAIN_FRAME = (205, 205, 205)
VIEWS = ("front", "side")
KINDS = ("grid", "blends", "beyond", "training")
LAST_LINE = ("grid_cells_overshoot", "grid_cells_overshoot_high_likelihood", "grid_strands_overshoot",
             "blends_strands_overshoot", "grid_envelope_mean", "grid_envelope_p90", "blends_envelope_mean",
             "blends_envelope_p90", "beyond_cells_overshoot", "beyond_strands_overshoot", "beyond_envelope_mean",
             "beyond_envelope_p90", "training_strands_overshoot", "training_envelope_mean", "seconds")


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("target", help="run directory (its decoder.onnx) or an .onnx decoder")
    ap.add_argument("--grid", type=int, default=pl.GRID, help="the grid is GRID x GRID over the manifold window")
    ap.add_argument("--out", help="output folder (default runs/plausibility/NAME)")
    ap.add_argument("--head", help="head mesh for the pictures (default: the scalp sphere)")
    ap.add_argument("--thumb", type=int, default=88, help="contact sheet view size, pixels")
    ap.add_argument("--no-pictures", action="store_true", help="figures and JSON only")
    args = ap.parse_args(argv)
    if args.grid < 1:
        ap.error("--grid must be at least 1")
    return args


def decoder_path(target):
    """The .onnx file of a run directory or decoder path; exits with a message when there is none."""
    path = os.path.join(target, "decoder.onnx") if os.path.isdir(target) else target
    if not os.path.isfile(path):
        sys.exit(f"error: no decoder at {path}; export one with python export.py RUN_DIR")
    return path


def default_out(target, path):
    name = os.path.basename(os.path.normpath(target)) if os.path.isdir(target) else \
        os.path.splitext(os.path.basename(path))[0]
    return os.path.join(ROOT, "runs", "plausibility", name)


# ---------------------------------------------------------------- report


def _pct(v):
    return "   -   " if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{100 * v:6.2f}%"


def table(s):
    """Prints the figures per kind of latent point."""
    print(f"{'points':<10} {'n':>5} {'cells overshoot':>16} {'(lik >= 0.8)':>13} {'strands overshoot':>18} "
          f"{'length':>8} {'rise':>8} {'out of env. mean':>17} {'p90':>8} {'worst rise':>11}")
    for k in KINDS:
        if f"{k}_points" not in s:
            continue
        print(f"{k:<10} {s[f'{k}_points']:>5} {_pct(s[f'{k}_cells_overshoot']):>16} "
              f"{_pct(s.get(f'{k}_cells_overshoot_high_likelihood')):>13} {_pct(s[f'{k}_strands_overshoot']):>18} "
              f"{_pct(s[f'{k}_strands_overshoot_length']):>8} {_pct(s[f'{k}_strands_overshoot_rise']):>8} "
              f"{_pct(s[f'{k}_envelope_mean']):>17} {_pct(s[f'{k}_envelope_p90']):>8} "
              f"{s[f'{k}_worst_rise_excess']:>9.3f} r")
    print("(cells overshoot: points holding an overshooting strand; strands: of the real strands, also by length and "
          "by rise; out of envelope: share of a point's real strands, mean and 90th percentile over points; "
          "worst rise: the largest rise above the neighbourhood's highest)")


def _clean(obj):
    """JSON-safe copy: non-finite floats -> None, numpy -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def per_point(result, kind, names):
    """The JSON rows of one kind of latent point."""
    r = result[kind]
    keys = ("real", "overshoot", "overshoot_length", "overshoot_rise", "out_of_envelope", "worst_length_excess",
            "worst_rise_excess", "worst_envelope_margin", "likelihood")
    rows = [{"latent": z.tolist(), **{k: r[k][b] for k in keys}} for b, z in enumerate(r["latent"])]
    if kind == "blends":
        _, pairs = pl.line_latents(result["training"]["latent"])
        for row, (i, j, t) in zip(rows, pairs):
            row.update({"a": names[int(i)], "b": names[int(j)], "t": float(t)})
    if kind == "training":
        for row, name in zip(rows, names):
            row["name"] = name
    return rows


def key_line(s):
    def fmt(v):
        return "nan" if not math.isfinite(v) else f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return "plausibility: " + " ".join(f"{k}={fmt(float(s[k]))}" for k in LAST_LINE if k in s)


# ---------------------------------------------------------------- pictures


def windows(rt, ref, head, pad=1.15):
    """One window per view for every thumbnail: the head (or the scalp sphere) and the real reference strands."""
    from artcg.geometry.render import head_layer, view_window

    pts = [head_layer(head, rt.scalp_center, rt.scalp_radius)[0], ref.strands[ref.real].reshape(-1, 3)]
    every = np.concatenate(pts)
    return {v: view_window(every, v, pad) for v in VIEWS}


def cell_layers(strands, real, over, out, center, radius):
    """The :func:`render_meshes` layer of one decoded hairstyle: its real strands as reference ribbons,
    hair-coloured root to tip, overshooting ones red, out-of-envelope ones blue."""
    from artcg.extraction.fidelity import ribbon_arrays
    from artcg.geometry.render import hair_colour

    s = strands[real]
    v, f, along = ribbon_arrays(s, center, radius)
    if not len(f):
        return []
    colour = hair_colour(along)
    per = len(f) // len(s)
    flag = np.repeat(np.where(over[real], 2, np.where(out[real], 1, 0)), per)
    colour[flag == 1] = OUT_COLOUR
    colour[flag == 2] = OVERSHOOT_COLOUR
    return [(v, f, colour, False)]


def contact_sheet(rt, result, kind, head, n, thumb, title, wins):
    """The sheet of one kind of latent point, n cells a row (an n x n grid: ``grid``, ``beyond``; or the
    ``training`` styles): per cell front and side thumbnails, a label (likelihood, overshooting and
    out-of-envelope strand counts; a training style's name) and a frame coloured by its worst flag."""
    from artcg.geometry.render import head_layer, render_meshes
    from artcg.model.plots import _font

    r = result[kind]
    c, rad = rt.scalp_center, rt.scalp_radius
    hl = head_layer(head, c, rad)
    real = pl.real_strands(r["strands"], rad)
    label, gap, top = 13, 4, 64
    cw, ch = len(VIEWS) * thumb + gap, thumb + label + gap
    rows = -(-len(r["latent"]) // n)
    sheet = Image.new("RGB", (max(n * cw + gap, 1100), top + rows * ch + gap), "white")
    draw = ImageDraw.Draw(sheet)
    font, small = _font(16), _font(11)
    s = result["summary"]
    draw.text((gap, 4), title, fill=(20, 20, 20), font=font)
    draw.text((gap, 24), f"{kind}: cells with an overshooting strand {100 * s[f'{kind}_cells_overshoot']:.1f} %, "
                         f"overshooting strands {100 * s[f'{kind}_strands_overshoot']:.2f} %, out of envelope "
                         f"{100 * s[f'{kind}_envelope_mean']:.2f} % mean / {100 * s[f'{kind}_envelope_p90']:.2f} % p90 "
                         "per cell", fill=(20, 20, 20), font=small)
    draw.text((gap, 40), "raw decoded strands (no scalp repair) as 0.25 r ribbons, front | side; red: overshooting "
                         "strand / frame, blue: out of envelope; label: likelihood, overshooting, out-of-envelope "
                         "strands", fill=(90, 90, 90), font=small)
    for b in range(len(r["latent"])):
        i, j = divmod(b, n)
        x, y = gap + j * cw, top + i * ch
        over, out = r["_overshoot_mask"][b], r["_out_mask"][b]
        layers = cell_layers(r["strands"][b], real[b], over, out, c, rad)
        for k, view in enumerate(VIEWS):
            sheet.paste(render_meshes(view, layers + [hl], wins[view], thumb), (x + k * thumb, y + label))
        frame = OVERSHOOT_COLOUR if over.any() else OUT_COLOUR if out.any() else PLAIN_FRAME
        draw.rectangle([x - 1, y + label - 1, x + len(VIEWS) * thumb, y + label + thumb], outline=frame,
                       width=2 if frame != PLAIN_FRAME else 1)
        name = f"{rt.names[b]} " if kind == "training" else ""
        draw.text((x + 1, y), f"{name}L{r['likelihood'][b]:.2f} o{int(over.sum())} e{int(out.sum())}",
                  fill=frame if frame != PLAIN_FRAME else (60, 60, 60), font=small)
    return sheet


def pictures(rt, result, args, out_dir, title):
    from artcg.files import save_png

    head = None
    if args.head:
        from artcg.geometry.mesh import MeshError
        from artcg.geometry.scalp import load_head
        try:
            head = load_head(args.head, (rt.meta.get("config") or {}).get("mesh", {}).get("up", "y"))
        except MeshError as exc:
            sys.exit(f"error: {exc}")
    wins = windows(rt, result["reference"], head)
    written = []
    sheets = (("grid", args.grid, f"{args.grid} x {args.grid} grid over the manifold window"),
              ("beyond", args.grid, f"{args.grid} x {args.grid} grid over {pl.BEYOND:g} x the window"),
              ("training", min(args.grid, 8), "the training styles (the reference)"))
    for kind, columns, what in sheets:
        t0 = time.perf_counter()
        sheet = contact_sheet(rt, result, kind, head, columns, args.thumb, f"{title}: {what}", wins)
        path = os.path.join(out_dir, f"plausibility_{kind}.png")
        save_png(sheet, path)
        written.append(path)
        print(f"wrote {path} ({sheet.size[0]} x {sheet.size[1]}, {time.perf_counter() - t0:.1f} s)")
    return written


# ---------------------------------------------------------------- main


def main(argv=None):
    from artcg.files import InputError, write_json
    from artcg.runtime.decoder import Runtime

    args = parse_args(argv)
    path = decoder_path(args.target)
    out_dir = args.out or default_out(args.target, path)
    os.makedirs(out_dir, exist_ok=True)
    try:
        rt = Runtime(path)
    except InputError as exc:
        sys.exit(f"error: {exc}")
    S, P = rt.shape
    print(f"decoder {path}: {len(rt.names)} training styles, {S} roots x {P} points, scalp radius "
          f"{rt.scalp_radius:.4g}; grid {args.grid} x {args.grid}, {len(rt.names) * (len(rt.names) - 1) // 2} "
          f"pairs x {len(pl.LINE_STEPS)} blends")
    result = pl.map_plausibility(rt, args.grid)
    s = result["summary"]
    print(f"reference: {s['reference_real_strands']} real training strands (decoded at the training latents); "
          f"measured in {s['seconds']:.1f} s")
    table(s)
    written = [] if args.no_pictures else pictures(rt, result, args, out_dir, os.path.abspath(path))
    out_json = os.path.join(out_dir, "plausibility.json")
    write_json(out_json, _clean({
        "decoder": os.path.abspath(path), "summary": s, "pictures": written,
        "definitions": {"neighbours": pl.NEIGHBOURS, "overshoot_r": pl.OVERSHOOT, "envelope_min_r": pl.ENVELOPE_MIN,
                        "envelope_share_of_length": pl.ENVELOPE_SHARE, "envelope_blend_weights": pl.BLEND_WEIGHTS,
                        "line_steps": pl.LINE_STEPS, "densify_per_segment": pl.DENSIFY, "real_r": pl.REAL,
                        "high_likelihood": pl.HIGH_LIKELIHOOD, "beyond_factor": pl.BEYOND},
        "points": {k: per_point(result, k, rt.names) for k in KINDS if k in result},
    }))
    print(f"wrote {out_json}")
    print(key_line(s))
    return 0


if __name__ == "__main__":
    sys.exit(main())
