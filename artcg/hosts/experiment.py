"""The latent application experiment (dissertation section 4.2): targets to find, and what the searches show.

``artcg serve RUN --experiment N`` shows a participant N target hairstyles, one at a time, beside the
manifold image (:func:`choose_targets`, :func:`target_image`); they search the manifold for each and
click. Every trial is one activity record (:mod:`artcg.hosts.activity`) with the target's latent point and
pixel, the experiment's ``session`` and the ``trial`` number.

``artcg activity RUN_DIR`` reads those logs (and the Blender add-on's) and writes the dissertation's
per-session tables (4.4-4.6: path length, likelihood, likelihood difference to the target, position,
target distance, error as a percentage of the image size, time), a path plot per trial over the
manifold image (start green, end red, the path fading from dim to bright), a summary across sessions
and a self-contained HTML page, with the same figures as JSON (:func:`write_report`).

Pixels are manifold-image pixels (the image ``artcg.runtime.decoder`` maps to latents); the image size is its
side, so an error of 10 % is a choice a tenth of the image's width from its target.
"""

from __future__ import annotations

import base64
import io
import math
import os
import statistics

import numpy as np
from .activity import load_log
from ..files import atomic_write, save_png, write_json

TARGET_MIN_LIKELIHOOD = 0.8  # targets are hairstyles the model is sure of
FOUND = 10.0                 # a choice within this percentage of the image size of its target counts as found
EDGE = 0.08                  # targets keep this fraction of the image size away from its border


def choose_targets(source, n, seed=0, grid=64, min_likelihood=TARGET_MIN_LIKELIHOOD):
    """``n`` target points with high likelihood, spread over the manifold.

    Among the pixels of a ``grid`` x ``grid`` likelihood image whose likelihood is at least
    ``min_likelihood`` (else the brightest quarter), away from the border (``EDGE``), a seeded first pick, then each next one the
    farthest from those chosen (farthest-point sampling).

    Returns
    -------
    list of dicts ``{"trial", "latent" (q,), "pixel" [u, v], "likelihood"}``, manifold-image pixels.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"an experiment needs at least one target, got {n!r}")
    lik = source.likelihood_grid(grid)
    keep = lik >= min_likelihood
    if keep.sum() < n:  # a model unsure everywhere: its most likely quarter
        keep = lik >= np.quantile(lik, 0.75)
    # not at the image's border, where the cursor has nowhere to overshoot
    edge = max(1, int(round(EDGE * grid)))
    keep[:edge], keep[-edge:], keep[:, :edge], keep[:, -edge:] = False, False, False, False
    if not keep.any():
        raise ValueError("the manifold has no likely point away from its border to use as a target")
    rows, cols = np.nonzero(keep)
    uv = (np.stack([cols, rows], 1) + 0.5) * (source.manifold.size / grid)
    rng = np.random.default_rng(seed)
    chosen = [int(rng.integers(len(uv)))]
    dist = np.linalg.norm(uv - uv[chosen[0]], axis=1)
    while len(chosen) < min(n, len(uv)):
        chosen.append(int(np.argmax(dist)))
        dist = np.minimum(dist, np.linalg.norm(uv - uv[chosen[-1]], axis=1))
    pixels = uv[chosen]
    latent = source.manifold.to_latent(pixels)
    likelihood = source.decode(latent)[2]
    return [{"trial": k, "latent": latent[k].tolist(), "pixel": pixels[k].tolist(), "likelihood": float(likelihood[k])}
            for k in range(len(chosen))]


def target_image(generator, latent, size=256, views=("front", "side")):
    """The render of a target: made by the hosts' one generator (:class:`artcg.runtime.generator.Generator`), as
    ``artcg generate`` makes it, and framed on its head (PIL image)."""
    from .preview import MIN_HEAD
    from ..geometry.render import framing_window, render

    cards = generator.cards(latent, min_likelihood=0.0).cards  # a target is shown whatever its likelihood
    c, r, head = generator.scalp.center, generator.scalp.radius, generator.scalp.head
    windows = {v: framing_window(v, c, r, cards=cards, head=head, min_head=MIN_HEAD) for v in views}
    return render(c, r, cards=cards, head=head, size=size, views=views, windows=windows, material=generator.material)


def trial_figures(rec, image_size, target_likelihood=None):
    """The table 4.4-4.6 figures of one record: a dict of numbers (target fields None for a free selection).

    ``target_likelihood``: the likelihood at the target's latent point (the report decodes it).
    """
    target = rec.get("target_pixel")
    dist = math.dist(rec["pixel"], target) if target is not None else None
    return {
        "session": rec.get("session", ""), "trial": rec.get("trial"), "host": rec["host"], "started": rec["started"],
        "path_length_px": rec["path_length_px"], "likelihood": rec["likelihood"],
        "likelihood_difference": None if target_likelihood is None else rec["likelihood"] - target_likelihood,
        "target_likelihood": target_likelihood, "position": rec["pixel"], "target_pixel": target,
        "target_distance_px": dist, "error_percent": None if dist is None else 100.0 * dist / image_size,
        "seconds": rec["seconds"], "moves": len(rec["cursor_path"]),
    }


def summary(trials):
    """Medians across the target trials, and how often the choice was within ``FOUND`` % of its target."""
    done = [t for t in trials if t["target_distance_px"] is not None]
    if not done:
        return {"trials": 0}

    def med(key, f=float):
        return statistics.median(f(t[key]) for t in done)
    return {"trials": len(done), "sessions": len({t["session"] for t in done}),
            "median_path_length_px": med("path_length_px"), "median_seconds": med("seconds"),
            "median_target_distance_px": med("target_distance_px"), "median_error_percent": med("error_percent"),
            "median_abs_likelihood_difference": med("likelihood_difference", abs),
            "found_within_percent": FOUND,
            "found_rate": sum(t["error_percent"] <= FOUND for t in done) / len(done)}


def path_plot(manifold, rec):
    """A trial's path over the manifold image (PIL): start green, end red, the path white, fading from dim
    (its beginning) to bright (the choice); the target, when there is one, a blue ring."""
    from PIL import Image, ImageDraw

    img = manifold.convert("RGBA")
    layer = Image.new("RGBA", img.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    path = rec["cursor_path"]
    n = max(len(path) - 1, 1)
    # white on a dark edge, so the path reads over the bright (likely) parts of the image too
    for width, colour in ((5, (25, 25, 25)), (2, (255, 255, 255))):
        for i, (a, b) in enumerate(zip(path[:-1], path[1:])):
            draw.line([tuple(a), tuple(b)], fill=colour + (int(50 + 205 * (i + 1) / n),), width=width)
    if rec.get("target_pixel") is not None:
        u, v = rec["target_pixel"]
        draw.ellipse([u - 9, v - 9, u + 9, v + 9], outline=(30, 90, 220, 255), width=3)
        draw.line([(u - 4, v), (u + 4, v)], fill=(30, 90, 220, 255), width=2)
        draw.line([(u, v - 4), (u, v + 4)], fill=(30, 90, 220, 255), width=2)
    for (u, v), colour in ((path[0], (40, 200, 60, 255)), (rec["pixel"], (230, 40, 40, 255))):
        draw.ellipse([u - 7, v - 7, u + 7, v + 7], fill=colour, outline=(255, 255, 255, 255), width=2)
    return Image.alpha_composite(img, layer).convert("RGB")


def read_logs(paths):
    """Records from activity logs: files (JSON lines or JSON) or folders of them (``*.jsonl``, ``*.json``).

    Returns (records, problems), each record with ``_source`` (its file); a missing path, a file that is
    not a log, a truncated last line or a bad record is a problem, reported and skipped.
    """

    files, problems = [], []
    for p in paths:
        p = os.fspath(p)
        if os.path.isdir(p):
            files += sorted(os.path.join(p, f) for f in os.listdir(p) if f.endswith((".jsonl", ".json")))
        elif os.path.isfile(p):
            files.append(p)
        else:
            problems.append(f"{p}: no such log file or folder")
    records = []
    for f in files:
        try:
            recs, probs = load_log(f)
        except (OSError, UnicodeDecodeError) as exc:
            problems.append(f"{f}: cannot read it as a log ({type(exc).__name__})")
            continue
        problems += probs
        records += [dict(r, _source=f) for r in recs]
    return records, problems


def write_report(source, records, out, problems=()):
    """The report of ``records`` (activity records of one model) into folder ``out``.

    Writes ``index.html`` (self-contained: tables, plots and summary), ``report.json`` (the same
    figures) and ``trial-<n>.png`` per record. Returns the JSON dict.
    """

    os.makedirs(out, exist_ok=True)
    manifold = source.manifold_image()
    size = source.manifold.size
    targets = [r["target_latent"] for r in records if "target_latent" in r]
    target_lik = iter(source.decode(np.asarray(targets, np.float64))[2].tolist() if targets else [])
    trials, images = [], []
    for i, rec in enumerate(sorted(records, key=lambda r: (r.get("session", ""), r.get("trial") or 0, r["started"]))):
        fig = trial_figures(rec, size, next(target_lik) if "target_latent" in rec else None)
        fig["source"] = rec.get("_source", "")
        fig["plot"] = f"trial-{i + 1}.png"
        plot = path_plot(manifold, rec)
        save_png(plot, os.path.join(out, fig["plot"]))
        trials.append(fig)
        images.append(plot)
    report = {"model": source.path, "image_size_px": size, "trials": trials, "summary": summary(trials),
              "problems": list(problems)}
    write_json(os.path.join(out, "report.json"), report)
    html = _html(report, images)
    atomic_write(os.path.join(out, "index.html"), lambda f: f.write(html.encode()), ".html")
    return report


def _fmt(v, digits=2):
    if v is None:
        return "—"
    if isinstance(v, list):
        return "[" + ", ".join(f"{x:.0f}" for x in v) + "]"
    if isinstance(v, float):
        return f"{v:.{digits}f}"
    return str(v)


def _html(report, images):
    """The report as one HTML page, its plots inline (data URIs): it can be mailed or archived as one file."""
    import html

    cols = [("trial", "trial"), ("path_length_px", "path length (px)"), ("likelihood", "likelihood"),
            ("likelihood_difference", "likelihood − target's"), ("position", "position (px)"),
            ("target_pixel", "target (px)"), ("target_distance_px", "target distance (px)"),
            ("error_percent", "error (% of image)"), ("seconds", "time (s)")]
    sessions = {}
    for t, img in zip(report["trials"], images):
        sessions.setdefault((t["session"] or "(free selections)", t["host"]), []).append((t, img))
    parts = [f"<!doctype html><meta charset='utf-8'><title>artcg activity — {html.escape(report['model'])}</title>",
             "<style>body{font:14px system-ui,sans-serif;margin:20px;color:#222}table{border-collapse:collapse;"
             "margin:8px 0 18px}td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f3f3f3}"
             ".plots{display:flex;flex-wrap:wrap;gap:10px}.plots figure{margin:0}img{width:256px;height:256px}"
             "figcaption{font-size:12px;color:#555}</style>",
             f"<h1>artcg activity report</h1><p>model: {html.escape(report['model'])}; manifold image "
             f"{report['image_size_px']} px; {len(report['trials'])} records.</p>"]
    s = report["summary"]
    if s.get("trials"):
        parts.append(f"<h2>Summary ({s['trials']} target trials, {s['sessions']} sessions)</h2><table>"
                     + "".join(f"<tr><th>{html.escape(k.replace('_', ' '))}</th><td>{_fmt(v, 3)}</td></tr>"
                               for k, v in s.items() if k not in ("trials", "sessions"))
                     + "</table>")
    for (session, host), rows in sessions.items():
        parts.append(f"<h2>Session {html.escape(str(session))} ({html.escape(host)})</h2><table><tr>"
                     + "".join(f"<th>{html.escape(label)}</th>" for _, label in cols) + "</tr>")
        for t, _ in rows:
            parts.append("<tr>" + "".join(f"<td>{html.escape(_fmt(t[key]))}</td>" for key, _ in cols) + "</tr>")
        parts.append("</table><div class='plots'>")
        for t, img in rows:
            buf = io.BytesIO()
            img.save(buf, format="PNG")
            uri = "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode()
            parts.append(f"<figure><img src='{uri}' alt='{html.escape(t['plot'])}'><figcaption>trial "
                         f"{_fmt(t['trial'])}: {_fmt(t['path_length_px'], 0)} px path, error "
                         f"{_fmt(t['error_percent'], 1)} %</figcaption></figure>")
        parts.append("</div>")
    if report["problems"]:
        parts.append("<h2>Skipped</h2><ul>" + "".join(f"<li>{html.escape(p)}</li>" for p in report["problems"])
                     + "</ul>")
    parts.append("<p>Plots: start green, choice red, the path white from dim (its start) to bright; the target a "
                 "blue ring. Error: the target distance as a percentage of the image size.</p>")
    return "\n".join(parts)
