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


def manifold_image(model):
    """The latent manifold (dissertation fig. 3.10) as an RGB image.

    Brightness is the normalised likelihood (white = 1); training hairstyles
    are marked with a red dot and labelled with their names. For q > 2 the two
    most relevant ARD dimensions are shown, the others held at the training mean.

    Returns
    -------
    PIL.Image.Image of the model's manifold window (:class:`artcg.manifold.Window`,
    which also maps its pixels to latent points)
    """
    window = model.manifold
    lik = manifold_likelihood(model)
    grey = np.clip(np.round(lik * 255), 0, 255).astype(np.uint8)
    img = Image.fromarray(np.repeat(grey[:, :, None], 3, axis=2), "RGB")
    draw = ImageDraw.Draw(img)
    font = _font(max(9, window.size // 40))
    radius = max(2, window.size // 120)
    points = window.to_pixel(model.X)
    for (cx, cy), name in zip(points, model.names):
        draw.text((cx + radius + 2, cy - radius - 2), name, fill=(200, 0, 0), font=font,
                  stroke_width=1, stroke_fill=(255, 255, 255))
    for cx, cy in points:  # markers last: a neighbour's label never hides a training point
        draw.ellipse([cx - radius, cy - radius, cx + radius, cy + radius], fill=(220, 30, 30), outline=(0, 0, 0))
    return img


def loss_image(history, width=640, height=400):
    """Objective against evaluation: Adam steps, then L-BFGS evaluations (a dashed line between).

    ``history`` is the dict returned by :func:`artcg.gplvm.fit`. The y axis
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
