"""``artcg preview``: the manifold image beside thumbnails of the hair at points across it.

Each thumbnail is rendered by :mod:`artcg.geometry.render` (the fidelity benchmark's
renderer: Lambert-shaded hair and head in depth order), framed on the head and
that thumbnail's own hair, with a scale bar one scalp radius long, so a short
style is not a speck beside the longest one and sizes still compare; the head
fills at least ``MIN_HEAD`` of a thumbnail (hair hanging further is cropped). The
manifold's training labels and the thumbnails' numbers are placed so that no
two overlap (:func:`artcg.model.plots.label_layout`).
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw
from ..geometry.render import VIEWS, framing_window, head_layer, render

PEAK_SEPARATION = 0.25  # peaks at least this many thumbnail cells apart (cell = grid / k pixels)
MIN_HEAD = 0.3         # the head fills at least this fraction of a thumbnail's height (long hair is cropped)


def likelihood_peaks(lik, count, separation):
    """Up to ``count`` separate peaks of a likelihood image (n, n): (rows, cols), brightest first.

    A peak is a connected plateau of pixels no lower than their 8 neighbours
    (its brightest pixel stands for it); peaks closer than ``separation``
    pixels to a brighter chosen one are dropped. Fewer than ``count`` come back
    when the image has fewer.
    """
    from scipy.ndimage import label, maximum_filter, maximum_position

    top = lik >= maximum_filter(lik, size=3, mode="nearest")
    regions, n = label(top, structure=np.ones((3, 3)))
    if n == 0:
        return np.zeros(0, int), np.zeros(0, int)
    pos = np.array(maximum_position(lik, regions, np.arange(1, n + 1)))        # (n, 2) row, col
    order = np.argsort(-lik[pos[:, 0], pos[:, 1]], kind="stable")
    chosen = []
    for i in order:
        if all(np.hypot(*(pos[i] - pos[j])) >= separation for j in chosen):
            chosen.append(i)
            if len(chosen) == count:
                break
    return pos[chosen, 0], pos[chosen, 1]


def preview_points(source, k, at, grid=128):
    """Latent points (m, q) and their image coordinates (m, 2) on the manifold image.

    ``grid``: the centres of a k x k grid over the window (m = k * k); ``peaks``:
    the k * k brightest separate peaks of the likelihood, the dissertation's
    suggested previews (m <= k * k: as many as the likelihood has).
    """
    window = source.manifold
    size = window.size
    if at == "grid":
        cells = (np.arange(k) + 0.5) / k * size
        uu, vv = np.meshgrid(cells, cells)
        uv = np.stack([uu.ravel(), vv.ravel()], 1)
    elif at == "peaks":
        rows, cols = likelihood_peaks(source.likelihood_grid(grid), k * k, PEAK_SEPARATION * grid / k)
        uv = np.stack([cols + 0.5, rows + 0.5], 1) * (size / grid)
    else:
        raise ValueError(f"unknown preview points {at!r}; use grid or peaks")
    return window.to_latent(uv), uv


def preview_sheet(source, manifold, uv, likelihood, cards, head, thumb, k, views=("front", "side"), material=None):
    """The preview sheet and its layout.

    Parameters
    ----------
    source : artcg.runtime.source.Source (scalp sphere, window, training points and names)
    manifold : PIL image of the manifold (drawn with its training labels)
    uv : (m, 2) image coordinates of the previewed points; likelihood : (m,)
    cards : list of m artcg.geometry.cards.Cards; head : trimesh.Trimesh or None
    thumb : view size, pixels; k : thumbnails per row
    material : artcg.geometry.material.HairMaterial or None (MASK at 0.4): the cards' alpha as a viewer
        draws it (artcg.geometry.render.card_opacity)

    Returns
    -------
    (PIL image, layout): ``layout["labels"]`` the ink boxes (x0, y0, x1, y1) of
    every label on the manifold (training names and thumbnail numbers);
    ``layout["thumbs"]`` per thumbnail and view its ``head_px`` (the head's
    height in pixels) and ``radius_px`` (one scalp radius in pixels).
    """
    from ..model.plots import _font, label_layout, marker_radius, training_label_font

    c, r = source.scalp_center, source.scalp_radius
    side = manifold.size[0]
    m = len(cards)
    rows = max(1, -(-m // k))
    sheet = Image.new("RGB", (side + k * len(views) * thumb, max(side, rows * thumb)), "white")
    marked = manifold.copy()
    draw = ImageDraw.Draw(marked)
    # the training labels as the manifold image placed them: the thumbnail numbers keep clear of them
    train_px = source.manifold.to_pixel(source.training_latent)
    names = label_layout(train_px, [str(n) for n in source.names], training_label_font(side), manifold.size,
                         marker_radius(side))
    font = _font(max(11, side // 36))
    ring = 7
    numbers = label_layout(uv, [str(i + 1) for i in range(m)], font, manifold.size, ring,
                           avoid=[b for b, _, _ in names]
                           + [(x - 4, y - 4, x + 4, y + 4) for x, y in train_px])
    for (u, v), (box, origin, leader) in zip(uv, numbers):
        draw.ellipse([u - ring, v - ring, u + ring, v + ring], outline=(30, 90, 220), width=2)
        if leader:
            draw.line([(u, v), (min(max(u, box[0]), box[2]), min(max(v, box[1]), box[3]))], fill=(30, 90, 220))
    for i, (_, origin, _) in enumerate(numbers):
        draw.text(origin, str(i + 1), fill=(30, 90, 220), font=font, stroke_width=2, stroke_fill="white")
    sheet.paste(marked, (0, 0))
    head_pts = head_layer(head, c, r)[0]
    small = _font(max(10, thumb // 14))
    thumbs = []
    for i, card in enumerate(cards):
        windows = {view: framing_window(view, c, r, cards=card, head=head, min_head=MIN_HEAD) for view in views}
        img = render(c, r, cards=card, head=head, size=thumb, views=views, windows=windows, material=material)
        d = ImageDraw.Draw(img)
        d.text((4, 2), f"{i + 1}  L={likelihood[i]:.2f}", fill=(30, 90, 220), font=small)
        info = []
        for j, view in enumerate(views):
            ax, ay, _ = VIEWS[view]
            px = thumb / windows[view][2]                                # pixels per mesh unit
            head_px = float(np.ptp(head_pts @ ay) * px)
            bar = r * px                                                 # scale bar: one scalp radius
            x0, y0 = j * thumb + 6, thumb - 8
            d.line([(x0, y0), (x0 + bar, y0)], fill=(60, 60, 60), width=2)
            d.text((x0 + bar + 4, y0 - small.size + 2), "r", fill=(60, 60, 60), font=small)
            info.append({"view": view, "head_px": head_px, "radius_px": float(bar)})
        thumbs.append(info)
        sheet.paste(img, (side + (i % k) * len(views) * thumb, (i // k) * thumb))
    return sheet, {"labels": [b for b, _, _ in names] + [b for b, _, _ in numbers], "thumbs": thumbs}
