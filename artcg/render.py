"""Pictures of hair with Pillow: cards or strands seen from the front and the side, with the head.

Orthographic views, painter's algorithm (far to near). The head is its
silhouette (the convex hull of the head mesh's projection, or the scalp
circle) placed at the head centre's depth: hair behind the centre is drawn
before it, hair in front after it, which is what reads at thumbnail size.

Views: ``front`` looks at the face (from +Z: x to the right, y up); ``side``
looks from the model's left (+X: z to the right, so the face points right).
``back`` (from -Z), ``left`` (from +X, the face points left), ``right`` (from -X,
the face points right) and ``top`` (from +Y, the face at the bottom) are true
views (screen x, screen y, towards the viewer form a right-handed frame).

Meshes (any triangles: hair, cards, the head) are drawn by :func:`render_meshes`:
Lambert-shaded triangles in depth order (painter's algorithm) over a square
window of view coordinates; :func:`mask_view` gives a view's silhouette (no
depth, no shading), and :func:`view_window` a window around some points.
"""

from __future__ import annotations

import numpy as np
from PIL import Image, ImageDraw

HAIR = np.array([92.0, 58.0, 34.0])      # root colour
HAIR_TIP = np.array([196.0, 150.0, 96.0])
HEAD = (222, 206, 190)
BACKGROUND = (250, 250, 250)

# view name -> (screen x axis, screen y axis, towards the viewer)
VIEWS = {
    "front": (np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])),
    "side": (np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "back": (np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, -1.0])),
    "left": (np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])),
    "right": (np.array([0, 0, 1.0]), np.array([0, 1.0, 0]), np.array([-1.0, 0, 0])),
    "top": (np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), np.array([0, 1.0, 0])),
}


def _head_outline(head, center, radius, ax, ay):
    if head is None:
        t = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        return np.stack([radius * np.cos(t), radius * np.sin(t)], 1) + [center @ ax, center @ ay]
    from scipy.spatial import ConvexHull
    p = np.stack([np.asarray(head.vertices) @ ax, np.asarray(head.vertices) @ ay], 1)
    return p[ConvexHull(p).vertices]


def fit_extent(scalp_center, scalp_radius, cards=None, strands=None):
    """Half-width (mesh units) of a square window around the scalp centre holding all the geometry."""
    pts = cards.vertices if cards is not None and len(cards.vertices) else (
        np.asarray(strands).reshape(-1, 3) if strands is not None else np.zeros((0, 3)))
    reach = np.abs(pts - scalp_center).max() if len(pts) else 0.0
    return max(1.6 * scalp_radius, 1.05 * reach)


def render_view(view, scalp_center, scalp_radius, cards=None, strands=None, head=None, size=256, extent=None):
    """One view as a ``size`` x ``size`` RGB image.

    Parameters
    ----------
    view : "front" or "side"
    cards : artcg.cards.Cards, optional (drawn as shaded quads)
    strands : (S, P, 3) array, optional (drawn as polylines when no cards are given)
    head : trimesh.Trimesh, optional
    extent : float, optional
        Half-width of the square world window around the scalp centre, mesh units
        (default: fit the geometry, at least 1.6 scalp radii).
    """
    ax, ay, toward = VIEWS[view]
    c = np.asarray(scalp_center, np.float64)
    half = extent or fit_extent(c, scalp_radius, cards, strands)
    scale = size / (2 * half)
    cx, cy = c @ ax, c @ ay

    def screen(p):
        return np.stack([(p @ ax - cx) * scale + size / 2, size / 2 - (p @ ay - cy) * scale], -1)

    img = Image.new("RGB", (size, size), BACKGROUND)
    draw = ImageDraw.Draw(img)
    prims = []  # (depth, kind, data)
    if cards is not None and len(cards.quads):
        quads = cards.quads
        corners = cards.vertices[quads]                                     # (F, 4, 3)
        depth = (corners @ toward).mean(1)
        pts = screen(corners)
        v = cards.uv[quads, 1].mean(1)
        facing = np.abs((cards.normals[quads].mean(1)) @ toward)
        shade = 0.55 + 0.45 * facing
        colour = ((HAIR[None] * (1 - v[:, None]) + HAIR_TIP[None] * v[:, None]) * shade[:, None]).clip(0, 255)
        for i in range(len(quads)):
            prims.append((depth[i], "poly", (pts[i].ravel().tolist(), tuple(int(x) for x in colour[i]))))
    elif strands is not None:
        s = np.asarray(strands, np.float64)
        seg_a, seg_b = s[:, :-1], s[:, 1:]
        depth = ((seg_a + seg_b) / 2 @ toward).ravel()
        a, b = screen(seg_a).reshape(-1, 2), screen(seg_b).reshape(-1, 2)
        v = np.broadcast_to(np.linspace(0, 1, s.shape[1] - 1)[None], seg_a.shape[:2]).ravel()
        colour = (HAIR[None] * (1 - v[:, None]) + HAIR_TIP[None] * v[:, None]).clip(0, 255)
        width = max(1, size // 200)
        for i in range(len(a)):
            prims.append((depth[i], "line", ((*a[i], *b[i]), tuple(int(x) for x in colour[i]), width)))
    outline = _head_outline(head, c, scalp_radius, ax, ay)
    screen_outline = np.stack([(outline[:, 0] - cx) * scale + size / 2, size / 2 - (outline[:, 1] - cy) * scale], 1)
    prims.append((c @ toward, "head", screen_outline.ravel().tolist()))
    prims.sort(key=lambda p: p[0])
    for _, kind, data in prims:
        if kind == "poly":
            draw.polygon(data[0], fill=data[1])
        elif kind == "line":
            draw.line(data[0], fill=data[1], width=data[2])
        else:
            draw.polygon(data, fill=HEAD, outline=(170, 150, 135))
    return img


def render(scalp_center, scalp_radius, cards=None, strands=None, head=None, size=256, views=("front", "side"),
           extent=None):
    """Views side by side: an RGB image ``size * len(views)`` wide and ``size`` high (one scale for all)."""
    extent = extent or fit_extent(np.asarray(scalp_center, np.float64), scalp_radius, cards, strands)
    out = Image.new("RGB", (size * len(views), size), BACKGROUND)
    for k, view in enumerate(views):
        out.paste(render_view(view, scalp_center, scalp_radius, cards, strands, head, size, extent), (k * size, 0))
    return out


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
    layers : list of (vertices (V, 3), faces (F, 3), colour (3,) or (F, 3), closed) tuples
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
        col = np.broadcast_to(np.asarray(colour, np.float64), (len(f), 3))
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
        colours.append((col * lit[:, None]).clip(0, 255).astype(np.uint8))
    img = Image.new("RGB", (size, size), background)
    if not polys:
        return img
    polys, depths, colours = np.concatenate(polys), np.concatenate(depths), np.concatenate(colours)
    order = np.argsort(depths, kind="stable")
    draw = ImageDraw.Draw(img)
    for tri, c in zip(polys[order].tolist(), map(tuple, colours[order].tolist())):
        draw.polygon(tri, fill=c, outline=c)
    return img
