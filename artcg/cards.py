"""Hair cards from strands: a tapered ribbon along each real strand, lying on the scalp.

Vectorised over all strands of a hairstyle (S, P, 3). Each ribbon's side
direction is ``tangent x radial``: perpendicular to the strand and to the
direction from the scalp centre, so the card lies tangent to the scalp (the
dissertation's proposed improvement over Blender's bevelled curves, section
3.5), and its sign is kept consistent along the strand, so cards never twist.
UVs: u across the card (0 .. 1), v along it by arc length from 0 at the root
(to 1 at the tip, or scaled by card length for constant texel density).
Widths are limited by strand length and curvature so cards never fold into
bow-ties, and vertex normals come from the quads' winding. The material
(texture, alpha) is :mod:`artcg.material`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

PROFILES = ("linear", "quadratic", "constant")
V_SCALES = ("card", "longest")
TANGENT_BLEND = 0.3     # |tangent x radial| below this: the side is partly carried along from the previous point
WIDTH_PER_LENGTH = 0.5  # a card is at most this many times as wide as its strand is long
CURL = 0.5              # half-width x turn of the side (radians) <= CURL x quad length: no bow-ties
NORMAL_PASSES = 2       # perceptron steps that turn a vertex normal toward the triangles it faces away from
FOLD_PASSES = 10        # last resort: halve the width at quads that still fold, this many times


@dataclass
class Cards:
    """Card geometry as arrays (no mesh object): what hosts and exporters consume.

    vertices (V, 3) mesh units; quads (F, 4) vertex indices, counter-clockwise seen
    from the side the ``normals`` (V, 3) point to; uv (V, 2); strand (F,) index of
    the strand each quad belongs to; width (S_real, K) card width at each sample.
    """

    vertices: np.ndarray
    quads: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    strand: np.ndarray
    width: np.ndarray

    @property
    def triangles(self):
        """(2F, 3) triangles of the quads (diagonal 0-2)."""
        q = self.quads
        tris = np.empty((2 * len(q), 3), np.int64)
        tris[0::2], tris[1::2] = q[:, [0, 1, 2]], q[:, [0, 2, 3]]
        return tris

    def to_trimesh(self, material=None):
        """A ``trimesh.Trimesh`` with UVs (triangulated: trimesh holds triangles), and the hair
        material's PBR settings when ``material`` (:class:`artcg.material.HairMaterial`) is given."""
        import trimesh
        from trimesh.visual import TextureVisuals

        visual = TextureVisuals(uv=self.uv, material=None if material is None else material.pbr())
        return trimesh.Trimesh(self.vertices, self.triangles, vertex_normals=self.normals,
                               visual=visual, process=False)


def arclength_fraction(strands, seg=None):
    """(S, K) arc length from the root over total length: 0 at the root, 1 at the tip.

    ``seg`` (S, K-1): segment lengths, when the caller has them already.
    """
    if seg is None:
        seg = _norm(np.diff(strands, axis=1))[..., 0]
    v = np.concatenate([np.zeros((len(seg), 1)), np.cumsum(seg, axis=1)], axis=1)
    return v / np.maximum(v[:, -1:], 1e-12)


def resample_arclength(strands, k):
    """Strands (S, P, 3) resampled to k points evenly spaced by arc length (vectorised)."""
    S, P, _ = strands.shape
    seg = np.linalg.norm(np.diff(strands, axis=1), axis=-1)                   # (S, P-1)
    cum = np.concatenate([np.zeros((S, 1)), np.cumsum(seg, axis=1)], axis=1)  # (S, P)
    total = np.maximum(cum[:, -1:], 1e-12)
    target = np.linspace(0.0, 1.0, k)[None, :] * total                         # (S, k)
    # segment index of each target, found per strand by counting cumulative lengths below it
    idx = np.clip((cum[:, None, :] <= target[:, :, None]).sum(-1) - 1, 0, P - 2)  # (S, k)
    rows = np.arange(S)[:, None]
    a, b = strands[rows, idx], strands[rows, idx + 1]
    t = ((target - cum[rows, idx]) / np.maximum(seg[rows, idx], 1e-12))[..., None]
    return a + np.clip(t, 0.0, 1.0) * (b - a)


def _norm(v):
    return np.sqrt(np.einsum("...c,...c->...", v, v))[..., None]


def _unit(v):
    return v / np.maximum(_norm(v), 1e-12)


def _cross(a, b):
    """``np.cross`` over the last axis, written out: about twice as fast on these small arrays."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _tangents(strands):
    """Unit tangents (S, K, 3): central differences inside, one-sided at the ends (``np.gradient``'s)."""
    d = np.empty_like(strands)
    d[:, 1:-1] = 0.5 * (strands[:, 2:] - strands[:, :-2])
    d[:, 0] = strands[:, 1] - strands[:, 0]
    d[:, -1] = strands[:, -1] - strands[:, -2]
    return _unit(d)


def ribbon_frames(strands, scalp_center):
    """Per-point tangent, side and normal directions (each (S, K, 3)) of ribbons on the scalp.

    The side lies tangent to the scalp, ``tangent x radial``, where that is
    well defined. Where a strand heads nearly straight out of the scalp
    (tangent close to radial) it is the previous point's side carried along
    the strand (projected off the new tangent), blended in continuously as
    ``|tangent x radial|`` falls, and its sign always follows its predecessor:
    sides stay consistent through turns and cards never twist. normal = side x
    tangent, pointing away from the head.
    """
    t = _tangents(strands)
    radial = _unit(strands - np.asarray(scalp_center))
    on_scalp = _cross(t, radial)
    length = _norm(on_scalp)
    strength = np.clip(length[..., 0] / TANGENT_BLEND, 0.0, 1.0)                   # (S, K)
    on_scalp = on_scalp / np.maximum(length, 1e-12)
    side = np.empty_like(t)
    # the first point: tangent to the scalp, or a horizontal side for a root heading straight out
    first = _cross(t[:, 0], np.array([0.0, 1.0, 0.0]))
    first = np.where(_norm(first) > 1e-9, _unit(first), [1.0, 0.0, 0.0])
    side[:, 0] = _unit(strength[:, :1] * on_scalp[:, 0] + (1.0 - strength[:, :1]) * first)
    # Where every later point has its full scalp side (strength 1, the usual case), each side is
    # +-on_scalp with the sign of its dot with the previous side: a running product of signs. The
    # strands with a point heading out of the scalp are carried along point by point.
    dots = np.concatenate([np.einsum("sc,sc->s", side[:, 0], on_scalp[:, 1])[:, None],
                           np.einsum("skc,skc->sk", on_scalp[:, 1:-1], on_scalp[:, 2:])], axis=1)  # (S, K-1)
    fast = (strength[:, 1:] >= 1.0).all(1) & (dots != 0).all(1)
    signs = np.cumprod(np.where(dots[fast] < 0, -1.0, 1.0), axis=1)
    side[fast, 1:] = signs[..., None] * on_scalp[fast, 1:]
    slow = np.flatnonzero(~fast)
    for k in range(1, t.shape[1]):  # along the strand, vectorised over strands (K is small)
        if len(slow) == 0:
            break
        prev, tk = side[slow, k - 1], t[slow, k]
        carried = prev - np.einsum("sc,sc->s", prev, tk)[:, None] * tk
        carried = np.where(_norm(carried) > 1e-9, _unit(carried), prev)
        sign = np.where(np.einsum("sc,sc->s", on_scalp[slow, k], carried) < 0, -1.0, 1.0)[:, None]
        w = strength[slow, k:k + 1]
        side[slow, k] = _unit(w * sign * on_scalp[slow, k] + (1.0 - w) * carried)
    normal = _cross(side, t)  # unit already: side is a unit vector across the unit tangent
    # normals away from the head: flip the whole card (and its side, keeping handedness) if needed
    out = np.sign(np.einsum("skc,skc->s", normal, radial))
    out[out == 0] = 1.0
    out = out[:, None, None]
    return t, side * out, normal * out


def card_widths(strands, across, width, seg):
    """Widths (n, K) limited so a card never folds: by its strand's length, and by how fast it turns.

    ``width`` (n, K) is the tapered width asked for; ``across`` (n, K, 3) the
    unit vectors the card spans; ``seg`` (n, K-1) the segment lengths. A card
    is at most ``WIDTH_PER_LENGTH`` times as wide as its strand is long (a
    stub is not wider than long), and at each quad the half-width times the
    turn of ``across`` stays under ``CURL`` times the quad's length, so a tight
    curl narrows the card instead of crossing its own edges.
    """
    total = seg.sum(1, keepdims=True)
    w = width * np.minimum(1.0, WIDTH_PER_LENGTH * total / np.maximum(width[:, :1], 1e-300))
    turn = _norm(np.diff(across, axis=1))[..., 0]                                   # (n, K-1) ~ angle
    cap = 2.0 * CURL * seg / np.maximum(turn, 1e-12)                                 # full width per quad
    point_cap = np.minimum(np.concatenate([cap, cap[:, -1:]], 1), np.concatenate([cap[:, :1], cap], 1))
    # points with no length on either side (a collapsed tail, e.g. a strand scalp repair ended early)
    # get no width: their quads shrink to nothing instead of folding about a point
    empty = seg <= 1e-9 * np.maximum(total, 1e-300)
    pad = np.ones((len(seg), 1), bool)
    lone = np.concatenate([empty, pad], 1) & np.concatenate([pad, empty], 1)
    return np.where(lone, 0.0, np.minimum(w, point_cap))


def _triangle_normals(left, right):
    """Winding normals (not unit) of the two triangles of each quad (left_j, right_j, right_j+1, left_j+1)
    of ribbons (n, k, 3): (left_j, right_j, right_j+1) and (left_j, right_j+1, left_j+1), each (n, k-1, 3)."""
    a, b, c, d = left[:, :-1], right[:, :-1], right[:, 1:], left[:, 1:]
    ac = c - a
    return _cross(b - a, ac), _cross(ac, d - a)


def _folded(n1, n2):
    """From a ribbon's triangle normals (:func:`_triangle_normals`): (n, k-1) bool, quads whose two
    triangles face opposite ways, and (n, k-2) bool, rows where two neighbouring quads do."""
    quad = n1 + n2
    return (np.einsum("nkc,nkc->nk", n1, n2) < 0,
            np.einsum("nkc,nkc->nk", quad[:, :-1], quad[:, 1:]) < 0)


def taper(v, profile="linear", tip=0.25):
    """Width factor along a card, 1 at the root (v = 0) to ``tip`` at the tip (v = 1)."""
    if profile == "linear":
        return 1.0 - (1.0 - tip) * v
    if profile == "quadratic":
        return 1.0 - (1.0 - tip) * v ** 2
    if profile == "constant":
        return np.ones_like(v)
    raise ValueError(f"unknown taper profile {profile!r}; use one of {', '.join(PROFILES)}")


def hair_cards(strands, scalp_center, scalp_radius, width=0.15, tip=0.25, profile="linear",
               segments=None, crossed=False, min_length=0.08, v_scale="card"):
    """Hair-card geometry for one hairstyle.

    Parameters
    ----------
    strands : (S, P, 3) array, mesh units, root first
    scalp_center : (3,), scalp_radius : float, mesh units
    width : float
        Card width at the root, scalp radii.
    tip : float
        Width at the tip as a fraction of the root width.
    profile : "linear", "quadratic" or "constant"
        How the width goes from root to tip.
    segments : int, optional
        Quads along each card (level of detail); default P - 1 (one per strand segment).
    crossed : bool
        Add a second ribbon at 90 degrees around each strand (volume seen edge-on).
    min_length : float
        Strands shorter than this (scalp radii) are "no hair" (collapsed) and get no card.
    v_scale : "card" or "longest"
        v along a card follows arc length: 0 .. 1 on every card ("card"), or arc
        length over the longest card's, so texel density is the same on every
        card ("longest").

    Widths are limited so cards never fold (:func:`card_widths`); where a quad
    still folds, its width is halved, up to ``FOLD_PASSES`` times.

    Returns
    -------
    Cards
    """
    strands = np.asarray(strands, np.float64)
    if strands.ndim != 3 or strands.shape[-1] != 3 or strands.shape[1] < 2:
        raise ValueError(f"strands must be (S, P >= 2, 3), got {strands.shape}")
    if not np.isfinite(strands).all():
        raise ValueError("strands contain NaN or infinite values")
    seg_all = _norm(np.diff(strands, axis=1))[..., 0]                              # (S, P-1)
    real = seg_all.sum(1) >= min_length * scalp_radius
    s = strands[real]
    k = strands.shape[1] if segments is None else int(segments) + 1
    if k < 2:
        raise ValueError(f"segments must be >= 1, got {segments}")
    if segments is not None:
        s = resample_arclength(s, k)
    n = len(s)
    empty = Cards(np.zeros((0, 3)), np.zeros((0, 4), np.int64), np.zeros((0, 2)), np.zeros((0, 3)),
                  np.zeros(0, np.int64), np.zeros((0, k)))
    if n == 0:
        return empty
    _, side, normal = ribbon_frames(s, scalp_center)
    seg = seg_all[real] if segments is None else _norm(np.diff(s, axis=1))[..., 0]  # (n, k-1)
    v = arclength_fraction(s, seg)                                                # (n, k) 0 at root, 1 at tip
    if v_scale == "card":
        tex_v = v
    elif v_scale == "longest":  # constant texel density: v is arc length over the longest card's
        arc = np.concatenate([np.zeros((n, 1)), np.cumsum(seg, axis=1)], axis=1)
        tex_v = arc / max(arc[:, -1].max(), 1e-12)
    else:
        raise ValueError(f"unknown v_scale {v_scale!r}; use one of {', '.join(V_SCALES)}")
    asked = width * scalp_radius * taper(v, profile, tip)                         # (n, k)
    ribbons = [(side, normal)] + ([(normal, -side)] if crossed else [])
    # per ribbon the same layout: per strand k rows of (left, right) vertices, u 0 | 1 across, v along
    uv = np.empty((n, k, 2, 2))
    uv[:, :, 0, 0], uv[:, :, 1, 0] = 0.0, 1.0
    uv[:, :, :, 1] = tex_v[:, :, None]
    uv = uv.reshape(-1, 2)
    left = (np.arange(n)[:, None] * k + np.arange(k - 1)[None, :]).reshape(-1) * 2  # (n (k-1),) left vertex
    quad = np.stack([left, left + 1, left + 3, left + 2], axis=-1)   # its normal is across x tangent = ``facing``
    owner = np.repeat(np.flatnonzero(real), k - 1)
    parts = []
    for across, facing in ribbons:
        w = card_widths(s, across, asked, seg)
        # a quad whose two ends span opposite ways about its segment folds at any width (a hairpin
        # turn): it is pinched to a point at its narrower end, which leaves a triangle, never a bow-tie
        e = np.diff(s, axis=1)
        pinch = np.einsum("nkc,nkc->nk", _cross(across[:, :-1], e), _cross(across[:, 1:], e)) < 0
        if pinch.any():
            at_end = w[:, 1:] <= w[:, :-1]
            w[:, 1:][pinch & at_end] = 0.0
            w[:, :-1][pinch & ~at_end] = 0.0
        w, normals = _fold_free(s, across, facing, w)
        half = 0.5 * w[..., None] * across
        verts = np.empty((n, k, 2, 3))
        np.subtract(s, half, out=verts[:, :, 0])
        np.add(s, half, out=verts[:, :, 1])
        parts.append((verts.reshape(-1, 3), normals.reshape(-1, 3), w))
    if len(parts) == 1:
        (verts, normals, w), = parts
        return Cards(verts, quad, uv, normals, owner, w)
    # crossed: the second ribbons after all the first ones, their vertices numbered after the first's
    return Cards(np.concatenate([p[0] for p in parts]), np.concatenate([quad, quad + n * k * 2]),
                 np.concatenate([uv, uv]), np.concatenate([p[1] for p in parts]), np.concatenate([owner, owner]),
                 parts[0][2])


def _fold_free(s, across, facing, w):
    """Widths (n, k) and vertex normals (n, k, 2, 3) of ribbons with no fold, crease or reversed normal.

    The last resort after :func:`card_widths`, on the few cards that still need
    it: a quad that folds is narrowed (its widths halved); a row where two
    neighbouring quads face opposite ways (a hairpin seen edge-on), or where a
    vertex normal cannot face all its triangles, is pinched to a point. Up to
    ``FOLD_PASSES`` rounds.
    """
    w = w.copy()
    normals = np.empty(s.shape[:2] + (2, 3))
    live = slice(None)  # all cards in the first pass, then those still in trouble
    for n_pass in range(FOLD_PASSES + 1):
        half = 0.5 * w[live, :, None] * across[live]
        n1, n2 = _triangle_normals(s[live] - half, s[live] + half)
        normals[live], against = _vertex_normals(n1, n2, facing[live])
        bad, crease = _folded(n1, n2)
        pinch = against.any(2)
        pinch[:, 1:-1] |= crease
        pinch &= w[live] > 0  # a row pinched already is a point: its quads are triangles that share nothing
        trouble = bad.any(1) | pinch.any(1)
        if not trouble.any() or n_pass == FOLD_PASSES:
            break
        sub = w[live]
        shrink = np.ones_like(sub)
        shrink[:, :-1][bad] = 0.5
        shrink[:, 1:][bad] = 0.5
        w[live] = np.where(pinch, 0.0, sub * shrink)
        live = np.flatnonzero(trouble) if isinstance(live, slice) else live[trouble]
    return w, normals


def _vertex_normals(n1, n2, facing):
    """Vertex normals (n, k, 2, 3) that agree with the winding of the triangles they touch, and (n, k, 2)
    bool: vertices where one touching triangle still faces away.

    ``n1``, ``n2`` (n, k-1, 3) are the quads' triangle normals (:func:`_triangle_normals`). Each vertex
    starts from the sum of its quads' unit winding normals (both triangles of each); where a triangle
    touching it faces away from it (a sharp turn of the ribbon), that triangle's normal is added again,
    up to ``NORMAL_PASSES`` times (a perceptron step: it converges when the triangles at the vertex lie
    within a half-space), on the cards that need it. A vertex whose triangles have no area (zero width)
    takes the frame normal ``facing``.
    """
    l1, l2 = _norm(n1), _norm(n2)
    t1, t2 = n1 / np.maximum(l1, 1e-12), n2 / np.maximum(l2, 1e-12)
    has1, has2 = l1[..., 0] > 0.5e-12, l2[..., 0] > 0.5e-12  # triangles with area (a unit normal)
    k = n1.shape[1] + 1
    quad = t1 + t2
    start = np.empty(n1.shape[:1] + (k, 3))  # each row: the sum of the quads on either side of it
    start[:, 0], start[:, -1] = quad[:, 0], quad[:, -1]
    np.add(quad[:, :-1], quad[:, 1:], out=start[:, 1:-1])
    # both sides of a row start alike: a card none of whose triangles faces away from its starting
    # normals (most cards) keeps them; the others take the perceptron steps
    away = ((((np.einsum("nkc,nkc->nk", start[:, :-1], t1) <= 0) | (np.einsum("nkc,nkc->nk", start[:, 1:], t1) <= 0))
             & has1)
            | (((np.einsum("nkc,nkc->nk", start[:, :-1], t2) <= 0) | (np.einsum("nkc,nkc->nk", start[:, 1:], t2) <= 0))
               & has2))
    steps = np.flatnonzero(away.any(1))
    out = np.empty(start.shape[:2] + (2, 3))
    out[:, :, 0] = out[:, :, 1] = _unit_or(start, facing)
    against = np.zeros(out.shape[:3], bool)
    if len(steps):
        o, against[steps] = _perceptron(np.repeat(start[steps, :, None], 2, axis=2), t1[steps], t2[steps],
                                        has1[steps], has2[steps])
        out[steps] = _unit_or(o, facing[steps, :, None])
    return out, against


def _unit_or(v, fallback):
    """Unit vectors of v, and ``fallback`` (broadcast to v) where v has no length."""
    n = _norm(v)
    out = v / np.maximum(n, 1e-300)
    none = n[..., 0] <= 1e-9
    if none.any():
        out[none] = np.broadcast_to(fallback, v.shape)[none]
    return out


def _perceptron(out, t1, t2, has1, has2):
    """The perceptron steps of :func:`_vertex_normals` on vertex normals ``out`` (n, k, 2, 3), in place;
    returns them and the (n, k, 2) vertices where a touching triangle still faces away."""
    k = out.shape[1]
    against = np.zeros(out.shape[:3], bool)
    rows = slice(None)  # the cards checked: all in the first pass, then only those a step changed
    for n_pass in range(NORMAL_PASSES + 1):
        sub, a, b, has_a, has_b = out[rows], t1[rows], t2[rows], has1[rows], has2[rows]
        hit = np.zeros(sub.shape[:3], bool)
        # (row offset, side) of the quad corners each triangle touches, in a fixed order: each step
        # sees the steps before it (the browser's port does the same)
        for row, side, tri, has in ((0, 0, a, has_a), (0, 1, a, has_a), (1, 1, a, has_a),
                                    (0, 0, b, has_b), (1, 1, b, has_b), (1, 0, b, has_b)):
            view = sub[:, row:k - 1 + row, side]
            wrong = (np.einsum("nkc,nkc->nk", view, tri) <= 0) & has
            if wrong.any():
                hit[:, row:k - 1 + row, side] |= wrong
                if n_pass < NORMAL_PASSES:
                    view[wrong] += 2.0 * tri[wrong]
        against[rows] = hit
        if not isinstance(rows, slice) and n_pass < NORMAL_PASSES:
            out[rows] = sub  # an index array took a copy
        changed = np.flatnonzero(hit.any(axis=(1, 2)))
        if len(changed) == 0:
            break
        rows = changed if isinstance(rows, slice) else rows[changed]
    return out, against


def cards_from_config(strands, scalp_center, scalp_radius, cfg):
    """Hair cards for strands (S, P, 3) with a resolved config's ``cards`` table and ``repair.min_length``:
    what ``artcg generate``, the Blender add-on and (ported) the browser page build."""
    c = cfg["cards"]
    return hair_cards(strands, scalp_center, scalp_radius, c["width"], c["tip"], c["profile"], c["segments"] or None,
                      c["crossed"], cfg["repair"]["min_length"], c["v_scale"])


CARD_FORMATS = (".obj", ".glb", ".gltf", ".ply")


def write_cards(cards, path, material=None):
    """Write cards, atomically, with the hair material when given (:class:`artcg.material.HairMaterial`).

    * ``.glb`` / ``.gltf``: a glTF PBR material (base colour texture with alpha,
      ``alphaMode`` MASK or BLEND, double-sided); a ``.gltf`` is one file with
      its buffers and texture embedded.
    * ``.obj``: quads, UVs and normals kept; with a material also ``<stem>.mtl``
      and the texture ``<stem>_hair.png`` beside it (written first, so the OBJ
      never names a file that is not there yet).
    * ``.ply``: triangles with UVs (s, t) and vertex normals.
    """
    from .files import atomic_write

    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in CARD_FORMATS:
        raise ValueError(f"{path}: unknown card format {ext!r}; use {', '.join(CARD_FORMATS)}")
    if ext == ".obj":
        stem = os.path.splitext(os.path.basename(path))[0]
        head = b"# artcg hair cards\n"
        if material is not None:
            folder = os.path.dirname(os.path.abspath(path))
            png, mtl = f"{stem}_hair.png", f"{stem}.mtl"
            atomic_write(os.path.join(folder, png), lambda f: material.texture.save(f, format="PNG"), ".png")
            atomic_write(os.path.join(folder, mtl), lambda f: f.write(_mtl(material, png).encode()), ".mtl")
            head += f"mtllib {mtl}\nusemtl artcg_hair\n".encode()

        def write(f):
            f.write(head)
            f.write("".join(f"v {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in cards.vertices).encode())
            f.write("".join(f"vt {u:.6f} {v:.6f}\n" for u, v in cards.uv).encode())
            f.write("".join(f"vn {x:.5f} {y:.5f} {z:.5f}\n" for x, y, z in cards.normals).encode())
            f.write("".join("f " + " ".join(f"{i + 1}/{i + 1}/{i + 1}" for i in q) + "\n"
                            for q in cards.quads).encode())
        atomic_write(path, write, ext)
        return
    mesh = cards.to_trimesh(material)
    if ext == ".gltf":
        import trimesh

        # one self-contained file (buffers and texture as data URIs): one atomic write, nothing beside it
        data = trimesh.exchange.gltf.export_gltf(trimesh.Scene(mesh), include_normals=True,
                                                 embed_buffers=True)["model.gltf"]
    elif ext == ".glb":
        data = mesh.export(file_type="glb", include_normals=True)
    else:
        data = mesh.export(file_type="ply", vertex_normal=True)
    atomic_write(path, lambda f: f.write(data if isinstance(data, bytes) else data.encode()), ext)


def _mtl(material, png):
    """A Wavefront material: diffuse colour and map with the texture's alpha as dissolve (``map_d``)."""
    r, g, b = (0.5 * (x + y) for x, y in zip(material.color, material.tip_color))
    return (f"# artcg hair material ({material.alpha_mode} alpha, cutoff {material.alpha_cutoff:g}; "
            "double-sided: turn off back-face culling)\n"
            f"newmtl artcg_hair\nKa 0 0 0\nKd {r:.4f} {g:.4f} {b:.4f}\nKs 0.04 0.04 0.04\n"
            f"Ns {max(1.0, (1.0 - material.roughness) * 200):.1f}\nd 1\nillum 2\n"
            f"map_Kd {png}\nmap_d {png}\n")
