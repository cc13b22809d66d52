"""Hair fidelity: the measures of ../shared/fidelity.md, per source mesh, and for a trained model.

    python benchmarks/fidelity.py [MESHES...] [--head HEAD] [--config C] [--model RUN_DIR] [--out DIR]

MESHES are hair mesh files or folders (default: the 8 MakeHuman styles of
../shared/data with their head). Prints a table per mesh and a final
``fidelity: key=value ...`` line; writes ``DIR/fidelity.json`` (every number)
and ``DIR/fidelity.png`` (contact sheet: original | extracted | reconstruction,
each seen from the front, the right side, the back and the top, with the head).
DIR defaults to runs/fidelity/.

Every length is divided by the scalp radius r; c is the scalp centre. "Real
strand" = a strand of length > 0 (extracted; lengths under 1e-9 r, rounding
of a collapsed strand, count as 0) or > 0.02 r (decoded).

How each definition is read here (where fidelity.md leaves a choice):

* Reference ribbons: per real strand a constant-width ribbon 0.25 r wide
  centred on the strand, side = normalise(tangent x (point - c)) at each
  point, tangents by central differences (one-sided at the ends); the side's
  sign is propagated along the strand so the ribbon never twists into a bow
  tie. Each segment is a quad split into two triangles.
* Root coverage: the source surface (quads split on the 0-2 diagonal, plus its
  triangles) sampled at 50,000 area-uniform points plus its vertices; a grid
  root "has hair over it" when some sample lies within 10 degrees of the
  root's direction from c (an angular KD-tree on unit directions) at a
  distance from c in [0.8 r, 3 r]. Root coverage = fraction of those roots
  whose strand is real. Roots are the config's grid (artcg.geometry.scalp.root_grid).
* Crown rays: 8,000 even samples of the head surface (trimesh
  sample_surface_even, seed 0), kept where polar < 90 degrees and not
  (|azimuth| < 50 and polar > 55). The ray of a sample p runs along
  d = (p - c) / |p - c| from p - 0.05 r d to the point 2 r from c, i.e. it
  "reaches 2 r" from the centre (the reading where 2 r is a distance from c
  like the 0.8 r .. 3 r of root coverage; see RAY_REACH). Hits are exact
  segment-triangle tests (Moller-Trumbore) on candidates pruned by angle
  from c, so no rtree/embree is needed. The same rays serve every mesh;
  ratio = coverage(ribbons) / coverage(source).
* Silhouette IoU: views front (from +Z), back (-Z), left (+X), right (-X),
  top (+Y), 256 x 256 px. The window of a view is the 2-D bounding box of the
  source hair and head vertices seen in that view, scaled x1.1 about its
  centre and widened along its shorter side to a square (square pixels).
  Every triangle is filled with its outline (Pillow), so edge-on cards still
  mark their pixels. IoU per view, then the mean of the five.
* Completeness: 3,000 even source-surface samples (sample_surface_even, seed
  0); exact point-to-segment distance to the nearest segment of any real
  strand (candidate segments from a KD-tree, no resampling error).
* Accuracy: every point of every real strand; exact point-to-triangle
  distance to the source surface (candidates from a KD-tree of triangle
  centroids, no sampling error).
* Model (--model RUN_DIR): every decode is the hair ``artcg generate --head``
  makes, by the same code: one artcg.runtime.generator.Generator of the model, its
  own config and the head (decode, scalp repair against the head with the
  config's generate margin and smoothing, cards with its ``cards`` table),
  ``Generator.cards`` per latent point with no likelihood gate. Meshes are
  extracted with the model's generative config and scalp sphere (as
  ``artcg project`` does), so strands share its roots.
  Reconstruction IoU and crown ratio use reference ribbons of the decoded
  real strands, as the definitions say; the same figures with the cards
  ``artcg generate`` makes (config widths, strands >= cards min_length) are
  given beside them (``*_cards``), since the project's last recorded
  reconstruction figures match those.
  Reconstruction distance = mean over all S x P points of the distance
  between corresponding points of the repaired decoded strands and the
  mesh's extracted strands. Projection vs nearest neighbour, for meshes not
  among the model's training names: the projection (Source.project) decoded
  and repaired is compared by IoU with the unseen source; the baseline is
  the reconstruction of the nearest training style (nearest by mean
  per-point distance between its training strands and the unseen style's
  extracted strands) compared with the same unseen source. The projection
  wins when its IoU is higher. (The baseline's IoU against its own source is
  reported too.) Plausibility: a 16 x 16 grid of pixel centres over the
  manifold window, decoded and repaired, cards with the config defaults.
  A segment of a real strand "passes through the head" when one of 8 points
  evenly inside it (t = 1/9 .. 8/9) is inside the head: inside the head
  mesh's bounding box (hair below a cut-off neck is not "inside") and
  Scalp.inside (the nearest-surface-normal test scalp repair uses); "deep"
  when such a point is also more than 0.1 r below the surface. A card quad
  is folded when the normals of its triangles (0, 1, 2) and (0, 2, 3) have a
  negative dot product. An upward spike is a real strand whose tip is more
  than 0.5 r above its root (y) while its root (first point) is more than 30
  degrees from +Y about c, i.e. below the crown's top. Every rate (segments,
  quads, strands) is also measured on the model's training strands (cards
  from the same config) as the baseline. Mean likelihoods of grid points with
  and without each kind of defect (and any) are reported, and the Spearman
  correlation of likelihood with a point's through-head rate.
* Contact sheet: every column shows strands as reference ribbons (original:
  the source mesh), one window per view and style (the IoU windows), the
  head drawn Lambert-shaded in depth order (artcg.geometry.render.render_meshes).
"""

from __future__ import annotations

import argparse
import itertools
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from PIL import Image, ImageDraw  # noqa: E402

from artcg.extraction.fidelity import (  # noqa: E402, F401  (the extraction measures, re-exported)
    COLLAPSED, COMPLETENESS_SAMPLES, CROWN_SAMPLES, IOU_VIEWS, MASK_SIZE, RAY_BELOW, RAY_REACH, RIBBON_WIDTH,
    ROOT_ANGLE, ROOT_SAMPLES, ROOT_SHELL, accuracy, cards_mesh, completeness, crown_rays, extraction_measures, mesh_distance,
    point_distance, polyline_distance, radial_hits, ray_coverage, real_mask, reference_ribbons, ribbon_arrays,
    root_coverage, root_hair, silhouette_iou, source_surface, strand_lengths, surface_points, view_windows,
)
from artcg.geometry.render import (HAIR, hair_colour, hair_layer, head_layer, mask_view, render_meshes,  # noqa: E402
                                   view_window)

SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
SHEET_VIEWS = ("front", "right", "back", "top")
DECODED_REAL = 0.02          # decoded strand is real above this length (r)
SPIKE_RISE = 0.5             # r
SPIKE_POLAR = 30.0           # degrees: roots farther than this from +Y are below the crown's top
SEGMENT_SUBSAMPLES = 8
DEEP = 0.1                   # r: a segment through the head deeper than this below its surface
GRID = 16
COLLAPSE_APART = 0.1          # r: pairs of styles this different must stay apart when decoded
INTERPOLATE = ("bob01:long01", "afro01:ponytail01")
SOURCE_COLOUR = (120, 82, 50)


# ---------------------------------------------------------------- model


def decode_repaired(generator, latent):
    """What ``artcg generate --head`` makes of latent points (B, q) or (q,): the generator's
    :meth:`~artcg.runtime.generator.Generator.cards` of each, every point kept (no likelihood gate).

    Returns (strands (B, S, P, 3) repaired, likelihood (B,), list of B Cards).
    """
    hairs = [generator.cards(z, min_likelihood=0.0) for z in np.atleast_2d(np.asarray(latent, np.float64))]
    return (np.stack([h.strands for h in hairs]), np.array([h.likelihood for h in hairs], np.float64),
            [h.cards for h in hairs])


def training_strands(source):
    """(n, S, P, 3) the model's training strands, mesh units (a run directory's model), or None."""
    m = source.model
    if m is None:
        return None
    return m.training_strands()


def through_head(strands, scalp, radius, min_length=DECODED_REAL, subsamples=SEGMENT_SUBSAMPLES, deep=DEEP):
    """Segments of the real strands of (S, P, 3) strands that pass through the head.

    A segment passes through when one of ``subsamples`` points evenly inside it
    (t = 1/(k+1) .. k/(k+1)) is inside the head: within the head's bounding box
    (below a cut neck is not "inside") and :meth:`Scalp.inside` (the test scalp
    repair uses). ``deep``: that point is also more than ``deep`` r from the head surface.

    Returns (segments, through, through deep).
    """
    s = np.asarray(strands, np.float64)
    s = s[real_mask(s, radius, min_length)]
    a, b = s[:, :-1].reshape(-1, 3), s[:, 1:].reshape(-1, 3)
    t = (np.arange(subsamples) + 1.0) / (subsamples + 1.0)
    pts = (a[:, None] + t[None, :, None] * (b - a)[:, None]).reshape(-1, 3)
    inside = scalp.inside(pts)  # within the head's bounding box and behind its surface
    deeper = np.zeros(len(pts), bool)
    deeper[inside] = scalp.distance(pts[inside]) > deep * radius
    return (len(a), int(inside.reshape(len(a), subsamples).any(1).sum()),
            int(deeper.reshape(len(a), subsamples).any(1).sum()))


def folded_quads(cards):
    """(F,) bool: card quads whose triangles (0, 1, 2) and (0, 2, 3) face opposite ways."""
    q = cards.vertices[cards.quads]
    n1 = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    n2 = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0])
    return np.einsum("ij,ij->i", n1, n2) < 0


def upward_spikes(strands, center, radius, min_length=0.0, rise=SPIKE_RISE, polar=SPIKE_POLAR):
    """(real strands, spikes) of strands (..., S, P, 3): tip > ``rise`` r above the root, root polar > ``polar``."""
    s = np.asarray(strands, np.float64).reshape(-1, *np.shape(strands)[-2:])
    s = s[real_mask(s, radius, min_length)]
    d = s[:, 0] - np.asarray(center, np.float64)
    root_polar = np.degrees(np.arccos(np.clip(d[:, 1] / np.maximum(np.linalg.norm(d, axis=1), 1e-300), -1, 1)))
    spike = (s[:, -1, 1] - s[:, 0, 1] > rise * radius) & (root_polar > polar)
    return len(s), int(spike.sum())


def grid_latents(source, n=GRID):
    """(n*n, q) latent points at the pixel centres of an n x n grid over the manifold window (row 0 = top)."""
    return source.manifold.grid(n)


def defects(strands, cards, scalp, center, radius, min_length=DECODED_REAL):
    """Per hairstyle (list of dicts): segments / through_head / through_head_deep, quads / folded,
    real_strands / spikes, for strands (B, S, P, 3) and their cards (list of B artcg.geometry.cards.Cards)."""
    out = []
    for s, k in zip(strands, cards):
        seg, th, deep = through_head(s, scalp, radius, min_length)
        f = folded_quads(k)
        nr, ns = upward_spikes(s, center, radius, min_length)
        out.append({"segments": seg, "through_head": th, "through_head_deep": deep, "quads": int(len(f)),
                    "folded": int(f.sum()), "real_strands": nr, "spikes": ns})
    return out


def _rates(per):
    def frac(a, b):
        tot = sum(p[b] for p in per)
        return sum(p[a] for p in per) / tot if tot else 0.0
    return {"through_head_segments": frac("through_head", "segments"),
            "through_head_deep_segments": frac("through_head_deep", "segments"),
            "folded_quads": frac("folded", "quads"), "spike_rate": frac("spikes", "real_strands"),
            "through_head_styles": float(np.mean([p["through_head"] > 0 for p in per])),
            "folded_styles": float(np.mean([p["folded"] > 0 for p in per])),
            "spike_styles": float(np.mean([p["spikes"] > 0 for p in per]))}


def plausibility(generator, n=GRID, train=None):
    """Defects of an n x n grid of decoded hairstyles over the manifold window, beside the training strands'.

    ``generator`` : :class:`artcg.runtime.generator.Generator` of the model, with the head. The training strands
    (default: the run's model data) get the same tests, with cards from the generator's config (as
    extracted: length > 0 is real), as the baseline.
    """
    source, scalp = generator.decoder, generator.scalp
    r, c = scalp.radius, scalp.center
    z = grid_latents(source, n)
    strands, lik, cards = decode_repaired(generator, z)
    per = defects(strands, cards, scalp, c, r, DECODED_REAL)
    out = {"grid": n, "points": int(len(z)), **_rates(per)}
    train = training_strands(source) if train is None else train
    if train is not None and len(train):
        base = _rates(defects(train, [generator.card_mesh(s) for s in train], scalp, c, r, 0.0))
        out.update({k + "_training": v for k, v in base.items()})
    out.update(_likelihood_by_defect(lik, per))
    out["likelihood_mean"] = float(lik.mean())
    out["per_point"] = [{"latent": zi.tolist(), "likelihood": float(li), **p} for zi, li, p in zip(z, lik, per)]
    return out


def _likelihood_by_defect(lik, per):
    """Mean likelihood of the grid points with and without each kind of defect, and the Spearman
    correlation of likelihood with a point's through-head rate."""
    kinds = {"any": [p["through_head"] + p["folded"] + p["spikes"] > 0 for p in per],
             "through_head": [p["through_head"] > 0 for p in per],
             "through_head_deep": [p["through_head_deep"] > 0 for p in per],
             "folded": [p["folded"] > 0 for p in per], "spike": [p["spikes"] > 0 for p in per]}
    out = {}
    for kind, flag in kinds.items():
        flag = np.asarray(flag)
        out[f"likelihood_{kind}_with"] = float(lik[flag].mean()) if flag.any() else float("nan")
        out[f"likelihood_{kind}_without"] = float(lik[~flag].mean()) if (~flag).any() else float("nan")
    seg_rate = np.array([p["through_head"] / max(p["segments"], 1) for p in per])
    out["likelihood_vs_through_head_spearman"] = _spearman(lik, seg_rate)
    return out


def _spearman(a, b):
    from scipy.stats import spearmanr
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        return float("nan")
    return float(spearmanr(a, b)[0])


def model_measures(generator, items, rays, size=MASK_SIZE, grid=GRID):
    """Reconstruction, projection vs nearest neighbour and plausibility of a trained model.

    Parameters
    ----------
    generator : artcg.runtime.generator.Generator
        Of the model (an :class:`artcg.runtime.source.Source`), its config and the head: every decode is
        its hair, scalp repair and the through-head test use its scalp.
    items : list of dicts with ``name``, ``mesh`` (trimesh source surface), ``strands``
        (S, P, 3) extracted with the model's config, ``windows`` (:func:`view_windows`) and
        ``measures`` (:func:`extraction_measures`). Items that get decoded receive
        ``recon_strands`` and ``recon_cards`` (and ``projected`` for unseen styles).
    rays : from :func:`crown_rays`

    Returns
    -------
    {"reconstruction": {name: ...}, "projection": {name: ...}, "plausibility": ...}
    """
    source = generator.decoder
    train = training_strands(source)
    if train is None:  # an ONNX decoder only: the extraction of the training meshes given
        by_name = {it["name"]: it for it in items}
        train = np.stack([by_name[n]["strands"] if n in by_name else np.full_like(items[0]["strands"], np.nan)
                          for n in map(str, source.names)])
    recon = reconstruction(generator, items, rays, size)
    projection = projection_vs_nearest(generator, items, train, recon, size)
    t0 = time.perf_counter()
    plaus = plausibility(generator, grid, training_strands(source) if source.model is not None else
                         train[np.isfinite(train).all(axis=(1, 2, 3))])
    plaus["seconds"] = time.perf_counter() - t0
    return {"reconstruction": recon, "projection": projection, "plausibility": plaus}


def reconstruction(generator, items, rays, size=MASK_SIZE):
    """Each training style among ``items`` decoded at its own latent point against its source:
    {name: {latent, likelihood, real_strands, iou, crown_ratio, ..., *_cards}} (see :func:`model_measures`)."""
    source, c, r = generator.decoder, generator.scalp.center, generator.scalp.radius
    X = np.asarray(source.training_latent, np.float64)
    by_name = {it["name"]: it for it in items}
    recon = {}
    for i, name in enumerate(map(str, source.names)):
        if name not in by_name:
            continue
        it = by_name[name]
        s, lik, k = decode_repaired(generator, X[i])
        raw = generator.decode(X[i])[0]
        rib, cards = reference_ribbons(s[0], c, r, DECODED_REAL), cards_mesh(k[0])
        cov_src = it["measures"]["crown_coverage_source"]
        cov, cov_cards = ray_coverage(rib, rays, c), ray_coverage(cards, rays, c)
        recon[name] = {
            "latent": X[i].tolist(), "likelihood": float(lik[0]),
            "real_strands": int(real_mask(s[0], r, DECODED_REAL).sum()),
            "iou": silhouette_iou(it["mesh"], rib, it["windows"], size)["mean"],
            "crown_ratio": cov / cov_src if cov_src > 0 else float("nan"), "crown_coverage": cov,
            "distance": point_distance(s[0], it["strands"], r),
            "distance_decoded": point_distance(raw[0], it["strands"], r),  # before scalp repair
            # the same with the generated cards (config widths) instead of reference ribbons
            "iou_cards": silhouette_iou(it["mesh"], cards, it["windows"], size)["mean"],
            "crown_ratio_cards": cov_cards / cov_src if cov_src > 0 else float("nan"),
        }
        it["recon_strands"], it["recon_cards"], it["decoded"] = s[0], k[0], raw[0]
    return recon


def projection_vs_nearest(generator, items, train, recon, size=MASK_SIZE):
    """Each unseen style among ``items`` projected and decoded, against the reconstruction of the
    training style nearest to it by strands (``train`` (n, S, P, 3), NaN where unknown); ``recon`` from
    :func:`reconstruction` gives the nearest's IoU against its own source. {name: {...}}."""
    source, c, r = generator.decoder, generator.scalp.center, generator.scalp.radius
    names = list(map(str, source.names))
    X = np.asarray(source.training_latent, np.float64)
    projection = {}
    for it in items:
        if it["name"] in names:
            continue
        z, _ = source.project(np.asarray(it["strands"], np.float64)[None])
        s, lik, k = decode_repaired(generator, z[0])
        dist = [point_distance(it["strands"], t, r) if np.isfinite(t).all() else np.inf for t in train]
        j = int(np.argmin(dist))
        near = names[j]
        sn, _, kn = decode_repaired(generator, X[j])

        def iou(mesh):
            return silhouette_iou(it["mesh"], mesh, it["windows"], size)["mean"]
        iou_p = iou(reference_ribbons(s[0], c, r, DECODED_REAL))
        iou_n = iou(reference_ribbons(sn[0], c, r, DECODED_REAL))
        iou_pc, iou_nc = iou(cards_mesh(k[0])), iou(cards_mesh(kn[0]))
        projection[it["name"]] = {
            "latent": z[0].tolist(), "likelihood": float(lik[0]), "nearest": near,
            "nearest_distance": float(dist[j]), "iou_projection": iou_p, "iou_nearest": iou_n,
            "iou_nearest_own": recon.get(near, {}).get("iou", float("nan")),
            "distance_projection": point_distance(s[0], it["strands"], r),
            "win": bool(iou_p > iou_n),
            "iou_projection_cards": iou_pc, "iou_nearest_cards": iou_nc, "win_cards": bool(iou_pc > iou_nc),
        }
        it["recon_strands"], it["recon_cards"], it["projected"] = s[0], k[0], True
    return projection


# ---------------------------------------------------------------- pictures


def collapse(items, radius, apart=COLLAPSE_APART):
    """No-collapse figure: over pairs of training styles whose extracted strands differ by more than
    ``apart`` r (mean per-point), the smallest ratio of their decodes' distance to that distance
    (decodes at their own latents, before repair). Returns (ratio or nan, pairs, worst pair)."""
    decoded = [it for it in items if it.get("decoded") is not None]
    best = (float("nan"), 0, None)
    ratios = []
    for a, b in itertools.combinations(decoded, 2):
        d_in = point_distance(a["strands"], b["strands"], radius)
        if d_in > apart:
            ratios.append((point_distance(a["decoded"], b["decoded"], radius) / d_in, (a["name"], b["name"])))
    if ratios:
        worst = min(ratios)
        best = (worst[0], len(ratios), worst[1])
    return best


def interpolation_sheet(generator, pairs, steps=5, thumb=176, views=("front", "right", "top")):
    """Rows of ``steps`` decodes (the generator's repaired strands and cards, drawn with its head) along
    the straight latent line between two training styles, each in ``views``; returns (PIL image,
    per-pair figures)."""
    from artcg.model.plots import _font

    source, scalp, head = generator.decoder, generator.scalp, generator.scalp.head
    names = list(map(str, source.names))
    X = np.asarray(source.training_latent, np.float64)
    c, r = scalp.center, scalp.radius
    rows, figures = [], {}
    for a, b in pairs:
        za, zb = X[names.index(a)], X[names.index(b)]
        t = np.linspace(0.0, 1.0, steps)
        z = (1 - t)[:, None] * za + t[:, None] * zb
        s, lik, cards = decode_repaired(generator, z)
        ends = s[[0, -1]]
        figures[f"{a}->{b}"] = {
            "t": t.tolist(), "likelihood": lik.tolist(),
            "distance_to_start": [point_distance(x, ends[0], r) for x in s],
            "distance_to_end": [point_distance(x, ends[1], r) for x in s],
            "spikes": [upward_spikes(x, c, r, DECODED_REAL)[1] for x in s],
            "folded": [int(folded_quads(k).sum()) for k in cards],
        }
        rows.append((a, b, t, lik, cards))
    label_h, gap = 22, 10
    width = steps * (thumb * len(views) + gap)
    sheet = Image.new("RGB", (width, len(rows) * (thumb + label_h)), "white")
    draw = ImageDraw.Draw(sheet)
    font = _font(13)
    for i, (a, b, t, lik, cards) in enumerate(rows):
        # one window per row (its head and all its steps), so steps compare and short styles are not specks
        every = np.concatenate([head.vertices] + [k.vertices.reshape(-1, 3) for k in cards if len(k.vertices)])
        windows = {v: view_window(every, v, 1.05) for v in views}
        y = i * (thumb + label_h)
        for j, k in enumerate(cards):
            x = j * (thumb * len(views) + gap)
            draw.text((x + 4, y + 4), f"{a} -> {b}  t={t[j]:.2f}  L={lik[j]:.2f}", fill=(20, 20, 20), font=font)
            for v, view in enumerate(views):
                # the cards as a viewer draws them: root-to-tip colour, the cap's soft edge faded (render.card_opacity)
                hair = hair_layer(view, cards=k, material=generator.material)
                layers = [hair] * (hair is not None) + [head_layer(head, scalp.center, scalp.radius)]
                img = render_meshes(view, layers, windows[view], thumb)
                sheet.paste(img, (x + v * thumb, y + label_h))
    return sheet, figures


def contact_sheet(items, head, center, radius, views=SHEET_VIEWS, thumb=176, with_model=False):
    """The contact sheet: a row per style, columns original | extracted | reconstruction, each in ``views``."""
    from artcg.model.plots import _font

    columns = ["original mesh", f"extracted strands (reference ribbons, {RIBBON_WIDTH:g} r)"]
    if with_model:
        columns.append("model: reconstruction (training style) or projection (unseen), repaired, ribbons")
    label_w, head_h = 150, 40
    group_w = thumb * len(views)
    sheet = Image.new("RGB", (label_w + group_w * len(columns) + 8 * (len(columns) - 1),
                              head_h + thumb * len(items)), "white")
    draw = ImageDraw.Draw(sheet)
    font, small = _font(15), _font(12)
    for j, title in enumerate(columns):
        x = label_w + j * (group_w + 8)
        draw.text((x + 4, 4), title, fill=(20, 20, 20), font=font)
        for v, view in enumerate(views):
            draw.text((x + v * thumb + 4, 23), view, fill=(90, 90, 90), font=small)
    for i, it in enumerate(items):
        y = head_h + i * thumb
        m = it["measures"]
        lines = [it["name"], f"real {m['real_strands']}/{m['roots']}", f"roots {m['root_coverage']:.2f}",
                 f"crown {m['crown_ratio']:.2f}", f"IoU {m['iou']:.2f}", f"compl {m['completeness']:.3f} r"]
        if it.get("recon_iou") is not None:
            lines.append(f"{'proj' if it.get('projected') else 'recon'} IoU {it['recon_iou']:.2f}")
        for k, line in enumerate(lines):
            draw.text((6, y + 8 + 18 * k), line, fill=(20, 20, 20), font=font if k == 0 else small)
        mesh = it["mesh"]
        rv, rf, ra = ribbon_arrays(it["strands"][real_mask(it["strands"], radius)], center, radius)
        groups = [[(mesh.vertices, mesh.faces, SOURCE_COLOUR, False)], [(rv, rf, hair_colour(ra), False)]]
        if with_model:
            d = it.get("recon_strands")
            if d is not None:
                dv, df, da = ribbon_arrays(d[real_mask(d, radius, DECODED_REAL)], center, radius)
                groups.append([(dv, df, hair_colour(da), False)])
            else:
                groups.append(None)
        for j, layers in enumerate(groups):
            x = label_w + j * (group_w + 8)
            for v, view in enumerate(views):
                window = it.get("windows", {}).get(view) or view_window(
                    np.concatenate([mesh.vertices, head.vertices]), view, 1.1)
                if layers is None:
                    img = Image.new("RGB", (thumb, thumb), (235, 235, 235))
                    ImageDraw.Draw(img).text((8, thumb // 2 - 8), "(not decoded)", fill=(120, 120, 120), font=small)
                else:
                    img = render_meshes(view, layers + [head_layer(head, center, radius)], window, thumb)
                sheet.paste(img, (x + v * thumb, y))
        draw.line([(0, y), (sheet.size[0], y)], fill=(200, 200, 200))
    return sheet


# ---------------------------------------------------------------- command line


def _clean(obj):
    """JSON-safe copy: non-finite floats -> None, numpy scalars -> Python."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def _stats(prefix, values, names, worst="min"):
    """mean / worst / worst_style keys over finite values (worst = min or max)."""
    v = np.array([x if x is not None and np.isfinite(x) else np.nan for x in values], np.float64)
    if np.isnan(v).all():
        return {f"{prefix}_mean": float("nan")}
    pick = np.nanargmin if worst == "min" else np.nanargmax
    j = int(pick(v))
    return {f"{prefix}_mean": float(np.nanmean(v)), f"{prefix}_worst": float(v[j]),
            f"{prefix}_worst_style": names[j]}


def _fmt(v):
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"
    return str(v)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("meshes", nargs="*", help="hair mesh files or folders (default: ../shared MakeHuman styles)")
    ap.add_argument("--head", help="reference head mesh (default with no MESHES: ../shared's MakeHuman head)")
    ap.add_argument("--config", help="TOML config (default: built-in defaults)")
    ap.add_argument("--model", help="run directory (train.py) or decoder.onnx: reconstruction, projection, "
                                    "plausibility")
    ap.add_argument("--out", default=os.path.join(ROOT, "runs", "fidelity"), help="output folder")
    ap.add_argument("--thumb", type=int, default=176, help="contact sheet view size, pixels")
    ap.add_argument("--grid", type=int, default=GRID, help="plausibility grid side")
    ap.add_argument("--interpolate", nargs="*", default=None, metavar="A:B",
                    help="training-style pairs for the 5-step interpolation sheet (default: "
                         f"{' '.join(INTERPOLATE)}, where the model has them)")
    return ap.parse_args(argv)


def inputs(args):
    """(mesh files, head path) of the command line; the shared MakeHuman styles and head by default."""
    from artcg.extraction.dataset import mesh_inputs

    meshes, head_path = args.meshes, args.head
    if not meshes:
        hair = os.path.join(SHARED, "makehuman-hair")
        if not os.path.isdir(hair):
            sys.exit(f"no MESHES given and the default MakeHuman data is not at {hair}; "
                     "pass hair meshes and --head HEAD")
        meshes = [hair]
        head_path = head_path or os.path.join(SHARED, "makehuman-head.obj")
    if head_path is None:
        sys.exit("the fidelity measures need the reference head (crown rays, windows, pictures): pass --head HEAD")
    files = mesh_inputs(meshes, head_path)
    if not files:
        sys.exit(f"no mesh files found in {meshes}")
    return files, head_path


def open_model(path, cfg):
    """The :class:`artcg.runtime.source.Source` of ``--model``; ``cfg`` then extracts as ``artcg project``
    does: with the model's generative config and scalp sphere (same roots)."""
    from artcg.config import EXTRACTION_TABLES
    from artcg.runtime.source import Source

    try:
        source = Source(path)
    except (ValueError, FileNotFoundError) as exc:
        sys.exit(f"error: {exc}")
    for table in EXTRACTION_TABLES:
        if table in source.config and source.config[table] != cfg[table]:
            print(f"note: using the model's [{table}] table for extraction")
        cfg[table] = dict(source.config.get(table, cfg[table]))
    cfg["scalp"]["center"] = list(map(float, source.scalp_center))
    cfg["scalp"]["radius"] = float(source.scalp_radius)
    return source


def scene(head_path, cfg):
    """The reference head, its Scalp, the root grid and the crown rays; prints them."""
    from artcg.geometry.mesh import MeshError
    from artcg.geometry.scalp import load_head, make_scalp, root_grid

    t0 = time.perf_counter()
    try:
        head = load_head(head_path, cfg["mesh"]["up"])
    except MeshError as exc:
        sys.exit(f"error: {exc}")
    scalp = make_scalp(cfg, head)
    roots = root_grid(scalp, cfg["roots"])
    rays = crown_rays(head, scalp.center, scalp.radius)
    print(f"head {head_path}: scalp centre {np.round(scalp.center, 4).tolist()}, radius {scalp.radius:.4f}; "
          f"{len(roots)} roots; {len(rays[0])} crown rays ({time.perf_counter() - t0:.2f} s)")
    return head, scalp, roots, rays


def extracted_items(files, cfg, head, scalp, roots, rays):
    """Each mesh extracted and measured (:func:`extraction_measures`): a list of dicts with ``name``,
    ``path``, ``mesh`` (source surface), ``strands``, ``windows`` and ``measures``."""
    from artcg.extraction.dataset import extract_mesh
    from artcg.geometry.mesh import MeshError, load_mesh

    items = []
    for path in files:
        t0 = time.perf_counter()
        try:
            name, strands, real, report = extract_mesh(path, cfg, scalp, roots)[0]
        except MeshError as exc:
            print(f"skipped: {exc}")
            continue
        t_ext = time.perf_counter() - t0
        mesh = source_surface(load_mesh(path, cfg["mesh"]["up"]))
        windows = view_windows(mesh, head)
        t0 = time.perf_counter()
        m = extraction_measures(mesh, strands, roots, scalp.center, scalp.radius, head, rays, windows)
        m["seconds"]["extract"] = t_ext
        m["seconds"]["measures"] = time.perf_counter() - t0
        if int(real.sum()) != m["real_strands"]:
            print(f"note: {name}: {int(real.sum())} strands flagged real, {m['real_strands']} of length > 0")
        items.append({"name": name, "path": path, "mesh": mesh, "strands": np.asarray(strands, np.float64),
                      "windows": windows, "measures": m})
        print(f"{name:12s} extracted in {t_ext:.2f} s, measured in {m['seconds']['measures']:.2f} s")
    if not items:
        sys.exit("nothing could be extracted")
    return items


def extraction_table(items):
    """Prints the per-mesh extraction table; returns the summary's extraction figures."""
    print()
    print(f"{'style':12s} {'real':>7s} {'root cov':>14s} {'crown':>6s} {'(src':>5s} {'rib)':>5s} "
          f"{'IoU':>5s} {'F':>5s} {'B':>5s} {'L':>5s} {'R':>5s} {'T':>5s} {'compl r':>8s} {'acc r':>8s}")
    for it in items:
        m = it["measures"]
        iv = m["iou_views"]
        print(f"{it['name']:12s} {m['real_strands']:3d}/{m['roots']:3d} "
              f"{m['root_coverage']:5.2f} ({m['roots_with_hair_covered']:3d}/{m['roots_with_hair']:3d}) "
              f"{m['crown_ratio']:6.2f} {m['crown_coverage_source']:5.2f} {m['crown_coverage_ribbons']:5.2f} "
              f"{m['iou']:5.2f} " + " ".join(f"{iv[v]:5.2f}" for v in IOU_VIEWS) +
              f" {m['completeness']:8.3f} {m['accuracy']:8.4f}")
    names = [it["name"] for it in items]
    ms = [it["measures"] for it in items]
    summary = {}
    summary.update(_stats("root_coverage", [m["root_coverage"] for m in ms], names))
    summary.update(_stats("crown_ratio", [m["crown_ratio"] for m in ms], names))
    summary.update(_stats("iou", [m["iou"] for m in ms], names))
    summary.update(_stats("completeness", [m["completeness"] for m in ms], names, "max"))
    summary.update(_stats("accuracy", [m["accuracy"] for m in ms], names, "max"))
    return summary


def model_table(generator, items, rays, grid, model_path):
    """Measures the model (:func:`model_measures`) and prints its reconstruction, projection and
    plausibility lines; returns (model measures, the summary's model figures)."""
    source = generator.decoder
    t0 = time.perf_counter()
    out = model_measures(generator, items, rays, grid=grid)
    rec, proj = out["reconstruction"], out["projection"]
    for it in items:
        it["recon_iou"] = (rec.get(it["name"]) or {}).get("iou", (proj.get(it["name"]) or {}).get(
            "iou_projection"))
    print(f"\nmodel {model_path} ({len(source.names)} training styles), {time.perf_counter() - t0:.1f} s")
    summary = {}
    if rec:
        summary.update(reconstruction_lines(rec, items, generator.scalp.radius))
    if proj:
        summary.update(projection_lines(proj))
    else:
        print("projection: every mesh is a training style (no unseen style to project)")
    summary.update(plausibility_lines(out["plausibility"]))
    return out, summary


def reconstruction_lines(rec, items, radius):
    """Prints the reconstruction table and the no-collapse line; returns their summary figures."""
    print(f"{'reconstruction':14s} {'IoU':>5s} {'crown':>6s} {'dist r':>7s} {'lik':>5s} {'real':>5s}   "
          f"with the generated cards instead of ribbons: {'IoU':>5s} {'crown':>6s}")
    by_name = {it["name"]: it for it in items}
    for name, v in rec.items():
        ext = by_name[name]["measures"]
        print(f"{name:14s} {v['iou']:5.2f} {v['crown_ratio']:6.2f} {v['distance']:7.3f} "
              f"{v['likelihood']:5.2f} {v['real_strands']:5d}   {'':44s}{v['iou_cards']:5.2f} "
              f"{v['crown_ratio_cards']:6.2f}   decoded {v['distance_decoded']:.4f} r; IoU "
              f"{v['iou'] / ext['iou']:.3f} x extraction, crown {v['crown_ratio'] / ext['crown_ratio']:.3f} x")
    ratio, pairs, worst = collapse(items, radius)
    print(f"no collapse: {pairs} pairs of styles > {COLLAPSE_APART:g} r apart; smallest ratio of decoded "
          f"to dataset distance {ratio:.3f} ({' / '.join(worst) if worst else '-'})")
    summary = {"collapse_ratio_min": ratio,
               "recon_distance_decoded_max": max(rec[n]["distance_decoded"] for n in rec),
               "recon_iou_ratio_min": min(rec[n]["iou"] / by_name[n]["measures"]["iou"] for n in rec),
               "recon_crown_ratio_min": min(rec[n]["crown_ratio"] / by_name[n]["measures"]["crown_ratio"]
                                            for n in rec)}
    rn = list(rec)
    summary.update(_stats("recon_iou", [rec[n]["iou"] for n in rn], rn))
    summary.update(_stats("recon_crown", [rec[n]["crown_ratio"] for n in rn], rn))
    summary.update(_stats("recon_distance", [rec[n]["distance"] for n in rn], rn, "max"))
    summary.update(_stats("recon_cards_iou", [rec[n]["iou_cards"] for n in rn], rn))
    summary.update(_stats("recon_cards_crown", [rec[n]["crown_ratio_cards"] for n in rn], rn))
    return summary


def projection_lines(proj):
    """Prints the projection vs nearest table; returns its summary figures."""
    print(f"{'projection':14s} {'IoU':>5s} {'nearest':>12s} {'IoU':>5s} {'(own)':>6s} {'result':>6s}   "
          f"with cards: {'IoU':>5s} {'near':>5s} {'result':>6s}")
    for name, v in proj.items():
        print(f"{name:14s} {v['iou_projection']:5.2f} {v['nearest']:>12s} {v['iou_nearest']:5.2f} "
              f"{v['iou_nearest_own']:6.2f} {'win' if v['win'] else 'lose':>6s}   {'':11s} "
              f"{v['iou_projection_cards']:5.2f} {v['iou_nearest_cards']:5.2f} "
              f"{'win' if v['win_cards'] else 'lose':>6s}")
    return {"projection_wins": sum(v["win"] for v in proj.values()),
            "projection_wins_cards": sum(v["win_cards"] for v in proj.values()),
            "projection_tried": len(proj),
            "projection_iou_mean": float(np.mean([v["iou_projection"] for v in proj.values()])),
            "nearest_iou_mean": float(np.mean([v["iou_nearest"] for v in proj.values()]))}


PLAUSIBILITY_SUMMARY = (
    "through_head_segments", "through_head_segments_training", "through_head_deep_segments",
    "through_head_deep_segments_training", "folded_quads", "folded_quads_training", "spike_rate",
    "spike_rate_training", "likelihood_any_with", "likelihood_any_without", "likelihood_through_head_deep_with",
    "likelihood_through_head_deep_without", "likelihood_folded_with", "likelihood_folded_without")


def plausibility_lines(pl):
    """Prints the plausibility lines (grid vs training strands); returns their summary figures."""
    tr = lambda k: pl.get(k + "_training", float("nan"))  # noqa: E731
    print(f"plausibility ({pl['grid']} x {pl['grid']} grid, {pl['seconds']:.1f} s), grid vs training strands:")
    print(f"  segments through the head  {pl['through_head_segments']:7.2%} vs {tr('through_head_segments'):7.2%}"
          f"   (deeper than {DEEP:g} r: {pl['through_head_deep_segments']:.2%} vs "
          f"{tr('through_head_deep_segments'):.2%}; styles with any {pl['through_head_styles']:.0%})")
    print(f"  folded card quads          {pl['folded_quads']:7.2%} vs {tr('folded_quads'):7.2%}"
          f"   (styles with any {pl['folded_styles']:.0%})")
    print(f"  upward spikes              {pl['spike_rate']:7.2%} vs {tr('spike_rate'):7.2%}"
          f"   of real strands (styles with any {pl['spike_styles']:.0%})")
    print("  mean likelihood with / without: " + ", ".join(
        f"{k} {pl[f'likelihood_{k}_with']:.3f} / {pl[f'likelihood_{k}_without']:.3f}"
        for k in ("any", "through_head", "through_head_deep", "folded", "spike")) +
        f"; Spearman(likelihood, through-head rate) {pl['likelihood_vs_through_head_spearman']:.2f}")
    return {key: pl.get(key, float("nan")) for key in PLAUSIBILITY_SUMMARY}


def interpolation(generator, wanted, out_dir, thumb):
    """The interpolation sheet of the training-style pairs ``wanted`` ("A:B") the model has, written to
    ``out_dir/interpolation.png``, with its figures printed; returns the figures (None: no such pair)."""
    from artcg.files import save_png

    names = list(map(str, generator.decoder.names))
    pairs = [tuple(p.split(":", 1)) for p in wanted if ":" in p]
    pairs = [p for p in pairs if all(n in names for n in p)]
    if not pairs:
        return None
    img, figs = interpolation_sheet(generator, pairs, thumb=thumb)
    save_png(img, os.path.join(out_dir, "interpolation.png"))
    for key, f in figs.items():
        print(f"interpolation {key}: likelihood " + " ".join(f"{v:.2f}" for v in f["likelihood"]) +
              "; distance to start " + " ".join(f"{v:.2f}" for v in f["distance_to_start"]) +
              " r; spikes " + " ".join(str(v) for v in f["spikes"]) +
              "; folded quads " + " ".join(str(v) for v in f["folded"]))
    print(f"wrote {os.path.join(out_dir, 'interpolation.png')}")
    return figs


def write_report(args, items, head, scalp, cfg, head_path, summary, model_out, t_start):
    """The contact sheet ``fidelity.png`` and every number in ``fidelity.json``; prints the last lines."""
    from artcg.files import save_png, write_json

    c, r = scalp.center, scalp.radius
    t0 = time.perf_counter()
    sheet = contact_sheet(items, head, c, r, thumb=args.thumb, with_model=model_out is not None)
    png = os.path.join(args.out, "fidelity.png")
    save_png(sheet, png)
    t_sheet = time.perf_counter() - t0
    out_json = os.path.join(args.out, "fidelity.json")
    summary["seconds_total"] = time.perf_counter() - t_start
    write_json(out_json, _clean({
        "summary": summary, "head": os.path.abspath(head_path), "model": args.model,
        "scalp_center": c.tolist(), "scalp_radius": r, "config": cfg,
        "definitions": {"ribbon_width_r": RIBBON_WIDTH, "root_angle_deg": ROOT_ANGLE, "root_shell_r": ROOT_SHELL,
                        "ray_below_r": RAY_BELOW, "ray_reach_from_center_r": RAY_REACH,
                        "crown_head_samples": CROWN_SAMPLES, "mask_size": MASK_SIZE, "views": IOU_VIEWS,
                        "completeness_samples": COMPLETENESS_SAMPLES, "decoded_real_r": DECODED_REAL},
        "styles": [{"name": it["name"], "path": it["path"], **it["measures"]} for it in items],
        **({"model_measures": model_out} if model_out is not None else {}),
    }))
    print(f"\nwrote {out_json} and {png} ({sheet.size[0]} x {sheet.size[1]}, {t_sheet:.1f} s); "
          f"total {summary['seconds_total']:.1f} s")
    print("fidelity: " + " ".join(f"{k}={_fmt(v)}" for k, v in summary.items()))


def main(argv=None):
    from artcg.config import ConfigError, load_config
    from artcg.runtime.generator import Generator

    args = parse_args(argv)
    t_start = time.perf_counter()
    files, head_path = inputs(args)
    try:
        cfg = load_config(args.config)
    except ConfigError as exc:
        sys.exit(f"error: {exc}")
    source = open_model(args.model, cfg) if args.model else None
    head, scalp, roots, rays = scene(head_path, cfg)
    items = extracted_items(files, cfg, head, scalp, roots, rays)
    summary = extraction_table(items)
    model_out = None
    if source is not None:
        # the hair `artcg generate --head` makes: the model's own config, scalp repair against the head
        generator = Generator(source, source.config, head)
        model_out, figures = model_table(generator, items, rays, args.grid, args.model)
        summary.update(figures)
        figs = interpolation(generator, INTERPOLATE if args.interpolate is None else args.interpolate, args.out,
                             args.thumb)
        if figs is not None:
            model_out["interpolation"] = figs
    write_report(args, items, head, scalp, cfg, head_path, summary, model_out, t_start)
    return 0


if __name__ == "__main__":
    sys.exit(main())
