"""Pictures of a trained model, drawn with Pillow: the latent manifold and the loss curve."""

from __future__ import annotations

import numpy as np
import torch
from PIL import Image, ImageDraw, ImageFont


def _font(size):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: fixed bitmap font
        return ImageFont.load_default()


def manifold_likelihood(model, size=None):
    """Normalised likelihood (n, n) float64 in (0, 1] at the pixel centres of an n x n image of the
    model's manifold window (default n: the window's size), row 0 at the top."""
    window = model.manifold
    n = window.size if size is None else int(size)
    latent = window.grid(n)
    post = model.posterior
    with torch.no_grad():
        chunks = [torch.from_numpy(c) for c in np.array_split(latent, max(1, len(latent) // 16384))]
        lik = torch.cat([post.likelihood(c, post.variance(c)) for c in chunks])
    return lik.numpy().reshape(n, n)


PLAUSIBILITY_GRID = 32  # decodes per side for the shading of implausible regions (upsampled to the image)
HATCH = (235, 120, 25)  # orange diagonal hatching where the decoder had to hold strands to their bounds


def manifold_plausibility(model, n=PLAUSIBILITY_GRID):
    """Plausibility (n, n) in [0, 1] at the cell centres of an n x n grid over the manifold window, row 0
    at the top (:meth:`artcg.model.hair_model.HairModel.predict`)."""
    latent = model.manifold.grid(n)
    parts = [model.predict(c, plausibility=True)[3] for c in np.array_split(latent, max(1, len(latent) // 512))]
    return np.concatenate(parts).reshape(n, n)


def manifold_image(model):
    """The latent manifold (dissertation fig. 3.10) as an RGB image.

    Brightness is the normalised likelihood (white = 1); regions where the decoder had to hold
    strands to what the training styles do (plausibility < 1) are hatched orange; training hairstyles
    are marked with a red dot and labelled with their names. For q > 2 the two
    most relevant ARD dimensions are shown, the others held at the training mean.

    Returns
    -------
    PIL.Image.Image of the model's manifold window (:class:`artcg.model.manifold.Window`,
    which also maps its pixels to latent points)
    """
    window = model.manifold
    lik = manifold_likelihood(model)
    grey = np.clip(np.round(lik * 255), 0, 255).astype(np.uint8)
    rgb = np.repeat(grey[:, :, None], 3, axis=2)
    n = len(grey)
    cells = (np.arange(n) * PLAUSIBILITY_GRID) // n                      # image pixel -> grid cell
    shaded = (manifold_plausibility(model) < 1.0)[cells[:, None], cells[None, :]]
    stripes = ((np.arange(n)[:, None] + np.arange(n)[None, :]) % 8) < 3
    rgb[shaded & stripes] = HATCH
    img = Image.fromarray(rgb, "RGB")
    draw_training_labels(img, window.to_pixel(model.X), model.names)
    return img


def training_label_font(size):
    """The font of the training-style names on a ``size`` pixel manifold image."""
    return _font(max(9, size // 40))


def marker_radius(size):
    return max(2, size // 120)


def draw_training_labels(img, points, names):
    """Red markers at the training points (N, 2) and their names, placed so no two labels overlap.

    Returns the label layout (:func:`label_layout`).
    """
    size = img.size[0]
    font, radius = training_label_font(size), marker_radius(size)
    draw = ImageDraw.Draw(img)
    layout = label_layout(points, [str(n) for n in names], font, img.size, radius)
    for (cx, cy), (box, _, leader) in zip(points, layout):
        if leader:  # the label sits away from its point: a thin line ties them
            draw.line([(cx, cy), _nearest_on_box(box, (cx, cy))], fill=(200, 0, 0), width=1)
    for (_, origin, _), name in zip(layout, names):
        draw.text(origin, str(name), fill=(200, 0, 0), font=font, stroke_width=1, stroke_fill=(255, 255, 255))
    for cx, cy in points:  # markers last: a neighbour's label or leader never hides a training point
        draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=(220, 30, 30), outline=(0, 0, 0))
    return layout


def _nearest_on_box(box, p):
    return (min(max(p[0], box[0]), box[2]), min(max(p[1], box[1]), box[3]))


def _overlaps(a, b, gap=1.0):
    return not (a[2] + gap <= b[0] or b[2] + gap <= a[0] or a[3] + gap <= b[1] or b[3] + gap <= a[1])


def label_layout(points, texts, font, image_size, radius=3, avoid=()):
    """Where to put each text next to its point (N, 2) so no two labels overlap:
    [(ink box (x0, y0, x1, y1), text origin for ``ImageDraw.text``, leader), ...].

    Greedy, in order of the points: each label takes the first free spot
    among 8 directions on rings of growing distance from its point (the
    nearest ring first), inside the image, clear of every placed label, every
    point's marker and the ``avoid`` boxes (x0, y0, x1, y1). ``leader`` is True
    when the label sits beyond the first ring, so a line should tie it to its
    point. Where no spot is free even far away, the label goes to its first
    spot (and may overlap): the caller's test can see it.
    """
    width, height = image_size
    draw = ImageDraw.Draw(Image.new("L", (1, 1)))
    markers = [(x - radius - 1, y - radius - 1, x + radius + 1, y + radius + 1) for x, y in points]
    placed, out = list(avoid), []
    directions = [(1, -1), (1, 1), (-1, -1), (-1, 1), (1, 0), (-1, 0), (0, -1), (0, 1)]
    rings = [radius + 2, radius + 12, radius + 26, radius + 44, radius + 70, radius + 110, radius + 160]
    for (x, y), text in zip(points, texts):
        l, t, r, b = draw.textbbox((0, 0), text, font=font, stroke_width=1)
        w, h = r - l, b - t
        choice = None
        for k, d in enumerate(rings):
            for dx, dy in directions:
                # the label's near corner (or edge centre) at distance d from the point
                x0 = x + dx * d - (w if dx < 0 else 0) - (w / 2 if dx == 0 else 0)
                y0 = y + dy * d - (h if dy < 0 else 0) - (h / 2 if dy == 0 else 0)
                box = (x0, y0, x0 + w, y0 + h)
                inside = box[0] >= 0 and box[1] >= 0 and box[2] <= width and box[3] <= height
                if inside and not any(_overlaps(box, o) for o in placed + markers):
                    choice = (box, k > 0)
                    break
            if choice:
                break
        if choice is None:
            choice = ((x + radius + 2, y - radius - 2 - h, x + radius + 2 + w, y - radius - 2), False)
        placed.append(choice[0])
        box = tuple(float(v) for v in choice[0])
        out.append((box, (box[0] - l, box[1] - t), choice[1]))  # ink box, text origin, leader
    return out


def loss_image(history, width=640, height=400):
    """Objective against evaluation: Adam steps, then L-BFGS evaluations (a dashed line between).

    ``history`` is the dict returned by :func:`artcg.model.gp.fit`. The y axis
    runs from the final value to the 95th percentile, so the first big steps
    do not flatten the rest of the curve.
    """
    losses = np.asarray(history["losses"], np.float64)
    losses = losses[np.isfinite(losses)]
    img = Image.new("RGB", (width, height), "white")
    draw = ImageDraw.Draw(img)
    font = _font(12)
    left, right, top, bottom = 80, width - 20, 30, height - 40
    draw.rectangle([left, top, right, bottom], outline=(0, 0, 0))
    draw.text((left, 8), "training objective (negative log likelihood)", fill=(0, 0, 0), font=font)
    draw.text(((left + right) // 2 - 40, bottom + 20), "evaluation", fill=(0, 0, 0), font=font)
    if len(losses) < 2:
        return img
    lo, hi = losses.min(), np.percentile(losses, 95)
    hi = hi if hi > lo else lo + 1.0
    xs = left + (right - left) * np.arange(len(losses)) / (len(losses) - 1)
    ys = bottom - (bottom - top) * (np.clip(losses, lo, hi) - lo) / (hi - lo)
    draw.line(list(zip(xs.tolist(), ys.tolist())), fill=(30, 60, 200), width=2)
    a = history.get("adam_iters", 0)
    if 0 < a < len(losses):
        x = xs[a]
        for y in range(top, bottom, 8):
            draw.line([(x, y), (x, min(y + 4, bottom))], fill=(120, 120, 120))
        draw.text((left + 4, top + 4), "Adam", fill=(90, 90, 90), font=font)
        draw.text((x + 4, top + 4), "L-BFGS", fill=(90, 90, 90), font=font)
    for v in (lo, (lo + hi) / 2, hi):
        y = bottom - (bottom - top) * (v - lo) / (hi - lo)
        draw.line([(left - 4, y), (left, y)], fill=(0, 0, 0))
        draw.text((4, y - 6), f"{v:.5g}" if abs(v) < 1e5 else f"{v:.4e}", fill=(0, 0, 0), font=font)
    for frac in (0.0, 0.5, 1.0):
        x = left + (right - left) * frac
        draw.text((x - 8, bottom + 4), str(int(round(frac * (len(losses) - 1)))), fill=(0, 0, 0), font=font)
    return img
