"""Pictures of hair with Pillow: cards or strands seen from the front and the side, with the head.

Orthographic views: hair (cards, or strands as thin ribbons) and the head
(its mesh, or the scalp sphere) as Lambert-shaded triangles in depth order
(painter's algorithm, far to near), each view framed on the head and the hair
it shows. One renderer for ``artcg preview`` and the fidelity benchmark's
contact sheets.

Views: ``front`` looks at the face (from +Z: x to the right, y up); ``side``
looks from the model's left (+X: z to the right, so the face points right).
``back`` (from -Z), ``left`` (from +X, the face points left), ``right`` (from -X,
the face points right) and ``top`` (from +Y, the face at the bottom) are true
views (screen x, screen y, towards the viewer form a right-handed frame).

Meshes (any triangles: hair, cards, the head) are drawn by :func:`render_meshes`:
Lambert-shaded triangles in depth order (painter's algorithm) over a square
window of view coordinates; :func:`mask_view` gives a view's silhouette (no
depth, no shading), and :func:`view_window` a window around some points.

Cards are drawn with the opacity a viewer gives them (:func:`card_opacity`): the
base cap's soft hairline (its COLOR_0 alpha) fades as the alpha test at the
material's cutoff thins its texture out, and card triangles a viewer would not
draw at all are left out, so the cap no longer shows as a solid helmet.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

from .material import ATLAS_WIDTH, ISLAND_PIXELS, HairMaterial

HAIR = np.array([92.0, 58.0, 34.0])      # root colour
HAIR_TIP = np.array([196.0, 150.0, 96.0])
HEAD = (222, 206, 190)
BACKGROUND = (250, 250, 250)
RIBBON_WIDTH = 0.25      # reference ribbon width, scalp radii

# view name -> (screen x axis, screen y axis, towards the viewer)
VIEWS = {
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])),
    "left": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "right": (np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([-1.0, 0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])),
}


def sphere_mesh(center, radius, rings=16, segments=32):
    """A UV sphere (vertices (V, 3), triangles (F, 3)): the head when no head mesh is given."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.sin(p), np.cos(t), np.sin(t) * np.cos(p)], -1).reshape(-1, 3)
    v = np.concatenate([[[0, 1.0, 0]], ring, [[0, -1.0, 0]]]) * radius + np.asarray(center, np.float64)
    idx = 1 + np.arange((rings - 1) * segments).reshape(rings - 1, segments)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.stack([np.zeros(segments, int), nxt[0], idx[0]], 1)]
    faces.append(np.stack([idx[:-1], nxt[:-1], nxt[1:]], -1).reshape(-1, 3))
    faces.append(np.stack([idx[:-1], nxt[1:], idx[1:]], -1).reshape(-1, 3))
    faces.append(np.stack([np.full(segments, len(v) - 1), idx[-1], nxt[-1]], 1))
    return v, np.concatenate(faces)


def head_layer(head, center, radius):
    """The head as a closed :func:`render_meshes` layer: the head mesh, or the scalp sphere."""
    if head is None:
        v, f = sphere_mesh(center, radius)
        return v, f, HEAD, True
    return np.asarray(head.vertices), np.asarray(head.faces), HEAD, True


def hair_colour(along):
    """(N, 3) RGB of hair at fractions ``along`` (N,) of a strand: root colour to tip colour."""
    a = np.clip(np.asarray(along, np.float64), 0, 1)[:, None]
    return HAIR[None] * (1 - a) + HAIR_TIP[None] * a


def card_opacity(cards, material=None):
    """(2F,) opacity in [0, 1] of each card triangle (:attr:`artcg.geometry.cards.Cards.triangles`) as a viewer draws it.

    A triangle's vertex alpha (COLOR_0's A, the mean of its corners; 1 without colours) multiplies the
    texture's alpha, as glTF says. With ``material.alpha_mode`` MASK (the default material when None: MASK
    at 0.4) a texel is drawn where that product reaches the cutoff: the base cap's triangles (strand -1)
    get the share of the atlas's cap island that passes, the strand cards that share relative to a
    full-alpha card (a card's own strands are finer than a preview's pixel; its ribbon stays solid where
    nothing fades it). BLEND: the cap, vertex alpha x the cap island's mean alpha; a card, its vertex alpha.
    """
    if material is None:
        material = HairMaterial((0.2, 0.1, 0.05), (0.8, 0.6, 0.4))
    tri = cards.triangles
    alpha = np.ones(len(tri)) if cards.colors is None else \
        np.clip(np.asarray(cards.colors, np.float64)[tri, 3].mean(1), 0.0, 1.0)
    cap = np.repeat(np.asarray(cards.strand), 2) < 0
    atlas = np.asarray(material.texture)[..., 3] / 255.0
    u = np.asarray(cards.uv, np.float64)[tri, 0].mean(1) * ATLAS_WIDTH  # which island each triangle samples
    out = alpha.copy()
    for name, (x0, x1) in ISLAND_PIXELS.items():
        here = (u >= x0) & (u < x1) & (cap if name == "cap" else ~cap)
        if not here.any():
            continue
        texels = np.sort(atlas[:, x0:x1].ravel())
        if material.alpha_mode != "MASK":
            out[here] = alpha[here] * texels.mean() if name == "cap" else alpha[here]
            continue

        def passing(a):  # share of the island's texels t with t * a >= cutoff (those with t >= cutoff / a)
            need = material.alpha_cutoff / np.maximum(a, 1e-6)
            return 1.0 - np.searchsorted(texels, need, side="left") / len(texels)

        full = 1.0 if name == "cap" else max(float(passing(np.ones(1))[0]), 1e-12)
        out[here] = np.minimum(passing(alpha[here]) / full, 1.0)
    return out


def hair_layer(view, cards=None, strands=None, width=None, material=None):
    """The hair as an open :func:`render_meshes` layer: card triangles, or strands as ribbons facing the
    viewer ``width`` mesh units wide; coloured root to tip. None when there is nothing to draw.

    Cards carry an RGBA colour per triangle, A the opacity of :func:`card_opacity` (0 .. 255), and leave out
    the triangles a viewer does not draw (opacity < 1 / 255)."""
    if cards is not None:
        if not len(cards.quads):
            return None
        tri = cards.triangles
        rgb = hair_colour(cards.uv[tri, 1].mean(1) / max(cards.uv[:, 1].max(), 1e-12))
        opacity = card_opacity(cards, material)
        keep = opacity >= 1.0 / 255
        return cards.vertices, tri[keep], np.concatenate([rgb, 255.0 * opacity[:, None]], 1)[keep], False
    if strands is None:
        return None
    s = np.asarray(strands, np.float64)
    S, P, _ = s.shape
    t = np.gradient(s, axis=1)
    side = np.cross(t, VIEWS[view][2])
    side /= np.maximum(np.linalg.norm(side, axis=-1, keepdims=True), 1e-12)
    verts = np.stack([s - 0.5 * width * side, s + 0.5 * width * side], 2).reshape(-1, 3)
    i = (np.arange(S)[:, None] * P + np.arange(P - 1)[None]) * 2
    faces = np.concatenate([np.stack([i, i + 1, i + 3], -1), np.stack([i, i + 3, i + 2], -1)], 1).reshape(-1, 3)
    along = np.repeat(np.broadcast_to(np.linspace(0, 1, P - 1), (S, P - 1)), 2, axis=1).ravel()
    return verts, faces, hair_colour(along), False


def framing_window(view, scalp_center, scalp_radius, cards=None, strands=None, head=None, pad=1.1, min_head=None):
    """The square view window (:func:`view_window`) around the head and this hair: every thumbnail is
    framed on its own style, whatever the longest style of a model.

    ``min_head``: the head's height must fill at least this fraction of the window.
    Where the hair reaches further (long hair hanging far below), the window
    keeps the top of the hair and the head, centred on the head, and crops
    the rest: the head stays readable and the scale bar says how big it is.
    """
    head_pts = head_layer(head, scalp_center, scalp_radius)[0]
    pts = [head_pts]
    if cards is not None and len(cards.vertices):
        pts.append(cards.vertices)
    elif strands is not None:
        pts.append(np.asarray(strands, np.float64).reshape(-1, 3))
    u0, v0, side = view_window(np.concatenate(pts), view, pad)
    if min_head:
        ax, ay, _ = VIEWS[view]
        hu, hv = head_pts @ ax, head_pts @ ay
        most = np.ptp(hv) / min_head
        if side > most:
            top = v0 + side - 0.5 * (side - side / pad)   # the top of the hair, with its share of the pad
            top = max(top, hv.max() + 0.05 * most)
            u0, v0, side = float((hu.min() + hu.max()) / 2 - most / 2), float(top - most), float(most)
    return u0, v0, side


def render_view(view, scalp_center, scalp_radius, cards=None, strands=None, head=None, size=256, window=None,
                material=None):
    """One view as a ``size`` x ``size`` RGB image: hair and head Lambert-shaded in depth order.

    Parameters
    ----------
    view : a key of VIEWS
    cards : artcg.geometry.cards.Cards, optional
    strands : (S, P, 3) array, optional (drawn as thin ribbons when no cards are given)
    head : trimesh.Trimesh, optional (default: the scalp sphere)
    window : (u0, v0, side) view coordinates, optional (default :func:`framing_window`)
    material : artcg.geometry.material.HairMaterial, optional: the cards' alpha (:func:`card_opacity`)
    """
    window = window or framing_window(view, scalp_center, scalp_radius, cards, strands, head)
    layers = [hair_layer(view, cards, strands, width=2.0 * window[2] / size, material=material),
              head_layer(head, scalp_center, scalp_radius)]
    return render_meshes(view, [layer for layer in layers if layer is not None], window, size)


def render(scalp_center, scalp_radius, cards=None, strands=None, head=None, size=256, views=("front", "side"),
           windows=None, material=None):
    """Views side by side: an RGB image ``size * len(views)`` wide and ``size`` high.

    ``windows``: {view: (u0, v0, side)}, default :func:`framing_window` per view; ``material``: as
    :func:`render_view`.
    """
    out = Image.new("RGB", (size * len(views), size), BACKGROUND)
    for k, view in enumerate(views):
        window = (windows or {}).get(view)
        out.paste(render_view(view, scalp_center, scalp_radius, cards, strands, head, size, window, material),
                  (k * size, 0))
    return out


def ribbon_arrays(strands, center, radius, width=RIBBON_WIDTH):
    """Reference ribbons of the given strands (all of them; filter real ones first).

    Returns vertices (n*P*2, 3), faces (n*(P-1)*2, 3) and, per face, the
    fraction along its strand (0 root .. 1 tip).
    """
    s = np.asarray(strands, np.float64)
    if s.ndim != 3 or len(s) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0)
    n, P, _ = s.shape
    t = np.gradient(s, axis=1)                                        # central differences
    side = np.cross(t, s - np.asarray(center, np.float64))
    norm = np.linalg.norm(side, axis=-1, keepdims=True)
    weak = norm[..., 0] < 1e-12
    if weak.any():  # tangent along the radial direction (or zero): any horizontal side
        alt = np.cross(t[weak], [0.0, 1.0, 0.0])
        alt[np.linalg.norm(alt, axis=-1) < 1e-12] = [1.0, 0.0, 0.0]
        side[weak], norm[weak] = alt, np.linalg.norm(alt, axis=-1, keepdims=True)
    side /= norm
    agree = np.sign(np.einsum("skc,skc->sk", side[:, 1:], side[:, :-1]))
    agree[agree == 0] = 1.0
    side *= np.concatenate([np.ones((n, 1)), np.cumprod(agree, axis=1)], axis=1)[..., None]
    half = 0.5 * width * radius * side
    verts = np.stack([s - half, s + half], axis=2).reshape(-1, 3)      # strand k, point j, left/right
    i = (np.arange(n)[:, None] * P + np.arange(P - 1)[None, :]) * 2    # left vertex of point j
    a, b, c, d = i, i + 1, i + 3, i + 2                                # L_j, R_j, R_j+1, L_j+1
    faces = np.concatenate([np.stack([a, b, c], -1)[..., None, :], np.stack([a, c, d], -1)[..., None, :]],
                           axis=2).reshape(-1, 3)
    along = np.repeat(np.broadcast_to((np.arange(P - 1) + 0.5) / (P - 1), (n, P - 1)).ravel(), 2)
    return verts, faces, along


def view_window(points, view, pad=1.1):
    """Square window ``(u0, v0, side)`` in ``view`` coordinates around (N, 3) points.

    The points' 2-D bounding box in the view, scaled by ``pad`` about its centre,
    then widened along its shorter side to a square (pixels stay square).
    """
    ax, ay, _ = VIEWS[view]
    p = np.asarray(points, np.float64).reshape(-1, 3)
    u, v = p @ ax, p @ ay
    cu, cv = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    side = pad * max(u.max() - u.min(), v.max() - v.min(), 1e-9)
    return float(cu - side / 2), float(cv - side / 2), float(side)


def to_pixels(points, view, window, size):
    """(..., 2) float pixel coordinates (x right, y down) of (..., 3) points in a square window."""
    ax, ay, _ = VIEWS[view]
    u0, v0, side = window
    p = np.asarray(points, np.float64)
    scale = size / side
    return np.stack([(p @ ax - u0) * scale, size - (p @ ay - v0) * scale], -1)


def mask_view(view, vertices, faces, window, size=256):
    """(size, size) bool silhouette of triangles (F, 3) in one view: no depth, no shading.

    Each triangle is filled with its outline (so edge-on triangles still mark the pixels they cross).
    """
    img = Image.new("L", (size, size), 0)
    faces = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(faces):
        draw = ImageDraw.Draw(img)
        pts = to_pixels(np.asarray(vertices, np.float64)[faces], view, window, size)   # (F, 3, 2)
        for tri in pts.reshape(len(faces), 6).tolist():
            draw.polygon(tri, fill=255, outline=255)
    return np.asarray(img) > 0


def _face_normals(corners):
    n = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def render_meshes(view, layers, window, size=256, background=BACKGROUND):
    """Shaded triangles of several meshes in one view, far to near, as an RGB image.

    Parameters
    ----------
    view : a key of VIEWS
    layers : list of (vertices (V, 3), faces (F, 3), colour (3,), (F, 3) or (F, 4), closed) tuples
        colours 0 .. 255; a 4th column is the opacity (255 opaque), blended over what is behind
        ``closed`` meshes (a head) are lit on their outward side only and their back
        faces are skipped (outward = away from the mesh's centroid, whatever the winding);
        open ones (hair cards) are lit on both sides.
    window : (u0, v0, side) from :func:`view_window`, view coordinates
    """
    ax, ay, toward = VIEWS[view]
    light = toward + 0.45 * ay - 0.3 * ax
    light /= np.linalg.norm(light)
    polys, depths, colours = [], [], []
    for vertices, faces, colour, closed in layers:
        v = np.asarray(vertices, np.float64)
        f = np.asarray(faces, np.int64).reshape(-1, 3)
        if not len(f):
            continue
        corners = v[f]
        n = _face_normals(corners)
        colour = np.asarray(colour, np.float64)
        col = np.broadcast_to(colour, (len(f), colour.shape[-1]))
        if col.shape[1] == 3:
            col = np.concatenate([col, np.full((len(f), 1), 255.0)], 1)
        if closed:
            centre = corners.mean(1)
            if np.einsum("ij,ij->", centre - v.mean(0), n) < 0:
                n = -n
            keep = n @ toward > 0
            corners, n, col = corners[keep], n[keep], col[keep]
            lit = 0.35 + 0.65 * np.clip(n @ light, 0, 1)
        else:
            lit = 0.35 + 0.65 * np.abs(n @ light)
        polys.append(to_pixels(corners, view, window, size).reshape(len(corners), 6))
        depths.append(corners.mean(1) @ toward)
        shaded = np.concatenate([col[:, :3] * lit[:, None], col[:, 3:]], 1)
        colours.append(shaded.clip(0, 255).round().astype(np.uint8))
    img = Image.new("RGB", (size, size), background)
    if not polys:
        return img
    polys, depths, colours = np.concatenate(polys), np.concatenate(depths), np.concatenate(colours)
    order = np.argsort(depths, kind="stable")
    draw = ImageDraw.Draw(img, "RGBA")  # RGBA fills blend over the RGB picture
    for tri, c in zip(polys[order].tolist(), map(tuple, colours[order].tolist())):
        # opaque: the outline too, so edge-on triangles still show; translucent: no outline (it would
        # blend twice along the edges)
        draw.polygon(tri, fill=c, outline=c if c[3] == 255 else None)
    return img
