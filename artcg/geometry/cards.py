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
(texture, alpha) is :mod:`artcg.geometry.material`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

from . import jit
from .material import ISLANDS

PROFILES = ("linear", "quadratic", "constant")
V_SCALES = ("card", "longest")
TANGENT_BLEND = 0.3     # |tangent x radial| below this: the side is partly carried along from the previous point
WIDTH_PER_LENGTH = 0.5  # a card is at most this many times as wide as its strand is long
CURL = 0.5              # half-width x turn of the side (radians) <= CURL x quad length: no bow-ties
NORMAL_PASSES = 2       # perceptron steps that turn a vertex normal toward the triangles it faces away from
FOLD_PASSES = 10        # last resort: narrow quads that still fold (by powers of 1/2), this many rounds at most
MIN_WIDTH = 1e-3        # scalp radii: a card narrower than this is a point (the rounding of float32
                        # vertices, ~1e-6 r for a head far from the origin, would decide its winding)
# Card geometry is built in float32, what glTF buffers and GPUs hold: about 1e-6 r from a float64
# build, and the builder's arrays (a few thousand values each) are half the bytes to stream
FLOAT = np.float32
_TINY = 1e-30           # a floor for lengths before dividing (1e-300 is 0 in float32)
_MINUS, _PLUS = FLOAT(-1.0), FLOAT(1.0)


@dataclass
class Cards:
    """Card geometry as arrays (no mesh object): what hosts and exporters consume.

    vertices (V, 3) mesh units; quads (F, 4) vertex indices, counter-clockwise seen
    from the side the ``normals`` (V, 3) point to; uv (V, 2); strand (F,) index of
    the strand each quad belongs to (-1: the base cap); width (S_real, K) card width at each sample;
    colors (V, 4) RGBA vertex colours (COLOR_0: darker roots, the cap's soft edge in alpha) and
    tangents (V, 4) unit directions along the strand, w = 1 (TANGENT), or None.
    Vertices, normals, uv, width, colors and tangents are float32 (:data:`FLOAT`).
    """

    vertices: np.ndarray
    quads: np.ndarray
    uv: np.ndarray
    normals: np.ndarray
    strand: np.ndarray
    width: np.ndarray
    colors: Optional[np.ndarray] = None
    tangents: Optional[np.ndarray] = None

    @property
    def triangles(self):
        """(2F, 3) triangles of the quads (diagonal 0-2)."""
        q = self.quads
        tris = np.empty((2 * len(q), 3), np.int64)
        tris[0::2], tris[1::2] = q[:, [0, 1, 2]], q[:, [0, 2, 3]]
        return tris

    def to_trimesh(self, material=None):
        """A ``trimesh.Trimesh`` with UVs (triangulated: trimesh holds triangles), and the hair
        material's PBR settings when ``material`` (:class:`artcg.geometry.material.HairMaterial`) is given."""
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


def resample_arclength(strands, k, length=1.0):
    """Strands (S, P, 3) resampled to k points evenly spaced by arc length (vectorised), over the first
    ``length`` share of each strand's arc (1: the whole strand; a short under-layer card: less)."""
    compiled = jit.compiled("cards_jit")
    if compiled is not None:
        return compiled.resample_arclength(np.ascontiguousarray(strands, np.float64),
                                           np.linspace(0.0, 1.0, k) * float(length))
    S, P, _ = strands.shape
    seg = np.linalg.norm(np.diff(strands, axis=1), axis=-1)                   # (S, P-1)
    cum = np.concatenate([np.zeros((S, 1)), np.cumsum(seg, axis=1)], axis=1)  # (S, P)
    total = np.maximum(cum[:, -1:], 1e-12)
    target = (np.linspace(0.0, 1.0, k) * float(length))[None, :] * total                       # (S, k)
    # segment index of each target, found per strand by counting cumulative lengths below it
    idx = np.clip((cum[:, None, :] <= target[:, :, None]).sum(-1) - 1, 0, P - 2)  # (S, k)
    rows = np.arange(S)[:, None]
    a, b = strands[rows, idx], strands[rows, idx + 1]
    t = ((target - cum[rows, idx]) / np.maximum(seg[rows, idx], 1e-12))[..., None]
    return a + np.clip(t, 0.0, 1.0) * (b - a)


def _norm(v):
    return np.sqrt(np.einsum("...c,...c->...", v, v))[..., None]


# Inside the card builder vectors are laid out (3, k, n): component, point along the strand,
# strand; scalars per point (k, n). Every operand of a product, dot or cross is then a contiguous
# run over all strands, also where it is sliced along the strand (about twice as fast as the
# (n, k, 3) layout, where each is a strided view with a last axis of 3).

def _dot3(a, b):
    """Dot products over the leading axis of 3: (3, ...) x (3, ...) -> (...)."""
    return np.einsum("c...,c...->...", a, b)


def _norm3(v):
    return np.sqrt(_dot3(v, v))


def _unit3(v, inplace=False):
    """Unit vectors of v (3, ...) (of a temporary: in place); one division per vector, not per component."""
    scale = 1.0 / np.maximum(_norm3(v), 1e-12)
    if inplace:
        v *= scale
        return v
    return v * scale


def _cross3(a, b, out=None):
    """Cross products over the leading axis of 3 (broadcasting the rest), into ``out`` when given."""
    x = a[1] * b[2]
    if out is None:
        out = np.empty((3,) + x.shape, x.dtype)
    y = a[2] * b[1]  # one scratch plane besides x, reused for each component
    np.subtract(x, y, out=out[0])
    np.multiply(a[2], b[0], out=x)
    np.multiply(a[0], b[2], out=y)
    np.subtract(x, y, out=out[1])
    np.multiply(a[0], b[1], out=x)
    np.multiply(a[1], b[0], out=y)
    np.subtract(x, y, out=out[2])
    return out


def _planes(v, origin=None):
    """(n, k, 3) -> (3, k, n), contiguous, in :data:`FLOAT`; less ``origin`` (3,) when given.

    The builder takes points relative to the scalp centre: float32 then keeps
    their differences (segments, and so normals and arc lengths) to about 1e-8 r
    however far the head sits from the origin.
    """
    v = np.asarray(v).transpose(2, 1, 0)
    if origin is None:
        return np.ascontiguousarray(v, FLOAT)
    out = np.empty(v.shape, FLOAT)
    np.subtract(v, np.asarray(origin, np.float64)[:, None, None], out=out, casting="same_kind")
    return out


def _tangents(s):
    """Unit tangents (3, k, n) of strands (3, k, n): central differences inside, one-sided at the ends
    (``np.gradient``'s)."""
    d = np.empty(s.shape, s.dtype)
    np.subtract(s[:, 2:], s[:, :-2], out=d[:, 1:-1])  # (halving it would not change its direction)
    np.subtract(s[:, 1], s[:, 0], out=d[:, 0])
    np.subtract(s[:, -1], s[:, -2], out=d[:, -1])
    return _unit3(d, inplace=True)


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
    return tuple(f.transpose(2, 1, 0) for f in _frames(_planes(strands, scalp_center)))


def _frames(s):
    """:func:`ribbon_frames` on strands laid out (3, k, n) relative to the scalp centre; returns
    tangent, side, normal, each (3, k, n)."""
    t = _tangents(s)
    radial = _unit3(s)
    on_scalp = _cross3(t, radial)
    length = _norm3(on_scalp)                                                     # (k, n)
    strength = np.minimum(length / TANGENT_BLEND, 1.0)                            # in [0, 1]
    on_scalp /= np.maximum(length, 1e-12)
    side = np.empty(t.shape, t.dtype)
    # the first point: tangent to the scalp, or (blended in) a horizontal side for a root heading
    # straight out; roots with their full scalp side (all of them, usually) just take it
    weak = np.flatnonzero(strength[0] < 1.0)
    side[:, 0] = on_scalp[:, 0]
    if len(weak):
        tw, sw = t[:, 0, weak], strength[0, weak]
        first = np.zeros(tw.shape, tw.dtype)                                                 # t x +Y = (-t_z, 0, t_x)
        np.negative(tw[2], out=first[0])
        first[2] = tw[0]
        first = np.where(_norm3(first) > 1e-9, _unit3(first), np.array([1.0, 0.0, 0.0], t.dtype)[:, None])
        side[:, 0, weak] = _unit3(sw * on_scalp[:, 0, weak] + (1.0 - sw) * first)
    # Where a point has its full scalp side (strength 1, the usual case) its side is +-on_scalp with the
    # sign of its dot with the previous side: a running product of signs, for every strand at once. A
    # strand with a point heading out of the scalp is right up to that point; from the first such point
    # of any of them on, those strands are carried along point by point.
    dots = np.empty((length.shape[0] - 1, length.shape[1]), t.dtype)
    dots[0] = _dot3(side[:, 0], on_scalp[:, 1])
    dots[1:] = _dot3(on_scalp[:, 1:-1], on_scalp[:, 2:])                          # (k-1, n)
    signs = np.cumprod(np.where(dots < 0, _MINUS, _PLUS), axis=0)
    np.multiply(signs, on_scalp[:, 1:], out=side[:, 1:])
    regular = (strength[1:] >= 1.0) & (dots != 0)                                  # (k-1, n)
    if not regular.all():
        slow = np.flatnonzero(~regular.all(0))
        k0 = int(np.argmin(regular[:, slow], axis=0).min()) + 1  # the first point any of them carries
        t_s, on_s, w_s = t[:, k0:, slow], on_scalp[:, k0:, slow], strength[k0:, slow]
        carry = np.empty(t_s.shape, t.dtype)
        prev = side[:, k0 - 1, slow]
        for j in range(t_s.shape[1]):  # along the strand, vectorised over those strands (K is small)
            tk, w = t_s[:, j], w_s[j]
            carried = prev - _dot3(prev, tk) * tk
            carried = np.where(_norm3(carried) > 1e-9, _unit3(carried), prev)
            sign = np.where(_dot3(on_s[:, j], carried) < 0, _MINUS, _PLUS)
            prev = carry[:, j] = _unit3(w * sign * on_s[:, j] + (1.0 - w) * carried)
        side[:, k0:, slow] = carry
    normal = _cross3(side, t)  # unit already: side is a unit vector across the unit tangent
    # normals away from the head: flip the whole card (and its side, keeping handedness) if needed
    flip = np.flatnonzero(np.einsum("ckn,ckn->n", normal, radial) < 0)
    if len(flip):
        side[..., flip] *= -1.0
        normal[..., flip] *= -1.0
    return t, side, normal


def card_widths(strands, across, width, seg):
    """Widths (n, K) limited so a card never folds: by its strand's length, and by how fast it turns.

    ``width`` (n, K) is the tapered width asked for; ``across`` (n, K, 3) the
    unit vectors the card spans; ``seg`` (n, K-1) the segment lengths. A card
    is at most ``WIDTH_PER_LENGTH`` times as wide as its strand is long (a
    stub is not wider than long), and at each quad the half-width times the
    turn of ``across`` stays under ``CURL`` times the quad's length, so a tight
    curl narrows the card instead of crossing its own edges.
    """
    return _widths(_planes(across), np.asarray(width).T, np.asarray(seg).T).T


def _widths(across, width, seg):
    """:func:`card_widths` in the builder's layout: ``across`` (3, K, n), ``width`` (K, n), ``seg`` (K-1, n)."""
    total = seg.sum(0)
    w = width * np.minimum(1.0, WIDTH_PER_LENGTH * total / np.maximum(width[0], _TINY))
    turn = _norm3(across[:, 1:] - across[:, :-1])                                  # (K-1, n) ~ angle
    cap = 2.0 * CURL * seg / np.maximum(turn, 1e-12)                                 # full width per quad
    point_cap = np.empty(w.shape, w.dtype)
    point_cap[0], point_cap[-1] = cap[0], cap[-1]
    np.minimum(cap[:-1], cap[1:], out=point_cap[1:-1])
    # points with no length on either side (a collapsed tail, e.g. a strand scalp repair ended early)
    # get no width: their quads shrink to nothing instead of folding about a point
    np.minimum(w, point_cap, out=w)
    if seg.min() <= 1e-9 * total.max():  # (else no segment is empty)
        empty = seg <= 1e-9 * np.maximum(total, _TINY)
        lone = np.empty(w.shape, bool)
        lone[0], lone[-1] = empty[0], empty[-1]
        np.logical_and(empty[:-1], empty[1:], out=lone[1:-1])
        w[lone] = 0.0
    return w


def _triangle_normals(span, e):
    """Winding normals (not unit) of the two triangles of each quad (left_j, right_j, right_j+1, left_j+1)
    of ribbons with left = s - span / 2, right = s + span / 2: (3, 2, k-1, n), [:, 0] of
    (left_j, right_j, right_j+1) and [:, 1] of (left_j, right_j+1, left_j+1) (one array, so the steps
    after it treat both triangles at once).

    ``span`` (3, k, n) is the full width vector at each point, ``e`` (3, k-1, n) the strand's segments.
    With h the half span: (right_j - left_j) x (right_j+1 - left_j) = 2 h_j x (e_j + h_j+1), and
    (right_j+1 - left_j) x (left_j+1 - left_j) = 2 h_j+1 x (e_j + h_j).
    """
    out = np.empty((3, 2) + e.shape[1:], e.dtype)
    half = 0.5 * span
    _cross3(span[:, :-1], e + half[:, 1:], out=out[:, 0])
    _cross3(span[:, 1:], e + half[:, :-1], out=out[:, 1])
    return out


def _folded(tri):
    """From a ribbon's triangle normals (:func:`_triangle_normals`): (k-1, n) bool, quads whose two
    triangles face opposite ways, and (k-2, n) bool, rows where two neighbouring quads do."""
    n1, n2 = tri[:, 0], tri[:, 1]
    quad = n1 + n2
    return _dot3(n1, n2) < 0, _dot3(quad[:, :-1], quad[:, 1:]) < 0


def taper(v, profile="linear", tip=0.25):
    """Width factor along a card, 1 at the root (v = 0) to ``tip`` at the tip (v = 1)."""
    if profile == "linear":
        return 1.0 - (1.0 - tip) * v
    if profile == "quadratic":
        return 1.0 - (1.0 - tip) * v ** 2
    if profile == "constant":
        return np.ones_like(v)
    raise ValueError(f"unknown taper profile {profile!r}; use one of {', '.join(PROFILES)}")


ROOT_RAMP = 0.12  # the share of a card over which its width grows from cards.root_width to the asked width


def root_ramp(v, root_width):
    """Width factor near a card's root: ``root_width`` at v = 0, rising (smoothstep) to 1 at v = ROOT_RAMP."""
    x = np.clip(v / ROOT_RAMP, 0.0, 1.0)
    return root_width + (1.0 - root_width) * x * x * (3.0 - 2.0 * x)


def hair_cards(strands, scalp_center, scalp_radius, width=0.15, tip=0.25, profile="linear",
               segments=None, crossed=False, min_length=0.08, v_scale="card", island=None, root_shade=None,
               shade=1.0, root_width=1.0):
    """Hair-card geometry for one hairstyle.

    Parameters
    ----------
    strands : (S, P, 3) array, mesh units, root first
    scalp_center : (3,), scalp_radius : float, mesh units
    width : float, or (S,) one per strand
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
    island : (u0, v0, u1, v1), or (S, 4) one per strand, optional
        The texture island the UVs map into (an atlas's, :data:`artcg.geometry.material.ISLANDS`);
        default the whole texture.
    root_shade : float in [0, 1], optional
        With it, vertex colours (grey root_shade at the root to 1 at 0.4 of the card, times ``shade``,
        alpha 1) and tangents along the strand are filled in.
    shade : float in [0, 1], or (S,) one per strand
        A factor on the whole card's vertex colour (a layer in the others' shadow).
    root_width : float in [0, 1]
        The width at the root as a share of the asked width, widening to it over the first ``ROOT_RAMP``
        of the card (a root that narrows into the hair, not a square end).

    Widths are limited so cards never fold (:func:`card_widths`); where a quad
    still folds, its width is halved as often as that quad needs, in up to ``FOLD_PASSES`` rounds. A width under
    ``MIN_WIDTH`` scalp radii is 0 (the card narrows to a point there).

    Returns
    -------
    Cards
    """
    strands = _checked(strands)
    if profile not in PROFILES:
        raise ValueError(f"unknown taper profile {profile!r}; use one of {', '.join(PROFILES)}")
    if v_scale not in V_SCALES:
        raise ValueError(f"unknown v_scale {v_scale!r}; use one of {', '.join(V_SCALES)}")
    compiled = jit.compiled("cards_jit")
    if compiled is not None:
        return _compiled_cards(compiled, strands, scalp_center, scalp_radius, width, tip, profile, segments, crossed,
                               min_length, v_scale, island, root_shade, shade, root_width)
    s, seg, real = _samples(strands, scalp_center, scalp_radius, segments, min_length)
    k, n = s.shape[1], s.shape[2]
    if n == 0:
        return no_cards(k)
    tangent, side, normal = _frames(s)
    v, tex_v = _arc_v(seg, v_scale)
    width = float(width) if np.ndim(width) == 0 else np.asarray(width, np.float64)[real]                # (n,) per card
    asked = width * float(scalp_radius) * taper(v, profile, float(tip))                               # (k, n)
    if root_width != 1.0:
        asked *= root_ramp(v, float(root_width))
    ribbons = [(side, normal)] + ([(normal, -side)] if crossed else [])
    if island is not None and np.ndim(island) == 2:
        island = np.asarray(island, np.float64)[real]
    uv, quad = _ribbon_uv(tex_v, island), _ribbon_quads(n, k)
    owner = np.repeat(np.flatnonzero(real), k - 1)
    e = s[:, 1:] - s[:, :-1]
    ee = _dot3(e, e)
    world = s + np.asarray(scalp_center, FLOAT)[:, None, None]  # (the vertices' points: back from the centre)
    floor = MIN_WIDTH * float(scalp_radius)
    parts = [_ribbon(world, e, ee, across, facing, asked, seg, floor) for across, facing in ribbons]
    colors = tangents = None
    if root_shade is not None:
        shade = float(shade) if np.ndim(shade) == 0 else np.asarray(shade, np.float64)[real]
        colors, tangents = _shade_and_tangents(v, tangent, float(root_shade), parts, shade)
    if len(parts) == 1:
        (verts, normals, w), = parts
        return Cards(verts, quad, uv, normals, owner, w, colors, tangents)
    # crossed: the second ribbons after all the first ones, their vertices numbered after the first's
    return Cards(np.concatenate([p[0] for p in parts]), np.concatenate([quad, quad + n * k * 2]),
                 np.concatenate([uv, uv]), np.concatenate([p[1] for p in parts]), np.concatenate([owner, owner]),
                 parts[0][2], colors, tangents)


def _compiled_cards(compiled, strands, scalp_center, scalp_radius, width, tip, profile, segments, crossed,
                    min_length, v_scale, island, root_shade, shade, root_width):
    """:func:`hair_cards` by the compiled builder (:func:`artcg.geometry.cards_jit.hair_cards`): the same cards
    to float32 rounding."""
    S, k = len(strands), strands.shape[1] if segments is None else int(segments) + 1
    if k < 2:
        raise ValueError(f"segments must be >= 1, got {segments}")
    # one value per strand (np.full and np.tile: np.broadcast_to's nditer costs some 50 us a call)
    per_strand = [np.full(S, float(x)) if np.ndim(x) == 0 else np.ascontiguousarray(x, np.float64)
                  for x in (width, shade)]
    box = np.asarray((0.0, 0.0, 1.0, 1.0) if island is None else island, np.float64)
    per_strand.append(np.tile(box, (S, 1)) if box.ndim == 1 else np.ascontiguousarray(box))
    index = np.arange(S)
    s = np.asarray(strands, np.float64)
    if segments is not None:  # which strands are hair is decided before resampling (the numpy path's rule)
        index = np.flatnonzero(_samples(strands, scalp_center, scalp_radius, None, min_length)[2])
        s, per_strand = resample_arclength(s[index], k), [x[index] for x in per_strand]
    v, q, uv, nrm, owner, w, colors, tangents = compiled.hair_cards(
        np.ascontiguousarray(s), index, np.asarray(scalp_center, np.float64), float(scalp_radius), per_strand[0],
        float(tip), PROFILES.index(profile), float(min_length), v_scale == "longest", per_strand[2],
        np.nan if root_shade is None else float(root_shade), per_strand[1], float(root_width), bool(crossed),
        MIN_WIDTH * float(scalp_radius), JIT_LIMITS)
    if len(q) == 0:
        return no_cards(k)
    shaded = root_shade is not None
    return Cards(v, q, uv, nrm, owner, w if np.ndim(width) else w.astype(FLOAT), colors if shaded else None,
                 tangents if shaded else None)


ROOT_FADE = 0.4  # the share of a card over which the root shade brightens to 1
# the builder's constants as the compiled builder takes them (artcg.geometry.cards_jit: arguments, not globals)
JIT_LIMITS = (TANGENT_BLEND, WIDTH_PER_LENGTH, CURL, FOLD_PASSES, NORMAL_PASSES, ROOT_FADE, ROOT_RAMP, _TINY)


def _shade_and_tangents(v, tangent, root_shade, parts, shade=1.0):
    """Vertex colours (V, 4) and tangents (V, 4) of the ribbons ``parts`` (each (verts, normals, w)):
    grey from ``root_shade`` at the root (v = 0) to 1 at v = ROOT_FADE (smoothstep), alpha 1; the strand
    tangent (3, k, n) made orthogonal to each vertex normal, w = 1."""
    x = np.clip(v / ROOT_FADE, 0.0, 1.0)
    grey = (root_shade + (1.0 - root_shade) * x * x * (3.0 - 2.0 * x)).T                     # (n, k)
    if np.ndim(shade):                                                                        # one per card
        grey = grey * np.asarray(shade, FLOAT)[:, None]
    elif shade != 1.0:
        grey = grey * FLOAT(shade)
    one = np.empty(grey.shape + (2, 4), FLOAT)
    one[..., :3] = grey[:, :, None, None]
    one[..., 3] = 1.0
    colors = np.concatenate([one.reshape(-1, 4)] * len(parts))
    t = np.repeat(tangent.transpose(2, 1, 0)[:, :, None], 2, axis=2).reshape(-1, 3)         # (n k 2, 3)
    out = []
    for _, normals, _ in parts:
        d = t - np.einsum("ij,ij->i", t, normals)[:, None] * normals
        length = np.sqrt(np.einsum("ij,ij->i", d, d))
        tan = np.ones((len(d), 4), FLOAT)
        np.multiply(d, (1.0 / np.maximum(length, 1e-12))[:, None], out=tan[:, :3])
        along = length <= 1e-6  # (a normal along the strand, rare: any direction across it)
        if along.any():
            tan[along, :3] = _any_perpendicular(normals[along])
        out.append(tan)
    return colors, np.concatenate(out)


def _any_perpendicular(n):
    """(N, 3) unit vectors perpendicular to unit vectors n (N, 3)."""
    a = np.where(np.abs(n[:, :1]) < 0.9, np.array([[1.0, 0, 0]]), np.array([[0, 1.0, 0]]))
    p = np.cross(n, a)
    return p / np.maximum(np.linalg.norm(p, axis=1, keepdims=True), 1e-12)


def concatenate(parts):
    """One :class:`Cards` of several (cards, cap, layers), vertices renumbered; colours and tangents kept
    when every part has them. ``width`` is the first part's (the first run of layers built by one call,
    :func:`artcg.geometry.layers.layer_cards`)."""
    parts = [p for p in parts if p is not None]
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    both = all(p.colors is not None and p.tangents is not None for p in parts)
    return Cards(np.concatenate([p.vertices for p in parts]).astype(FLOAT, copy=False),
                 np.concatenate([p.quads + o for p, o in zip(parts, offsets)]),
                 np.concatenate([p.uv for p in parts]).astype(FLOAT, copy=False),
                 np.concatenate([p.normals for p in parts]).astype(FLOAT, copy=False),
                 np.concatenate([p.strand for p in parts]), parts[0].width,
                 np.concatenate([p.colors for p in parts]).astype(FLOAT, copy=False) if both else None,
                 np.concatenate([p.tangents for p in parts]).astype(FLOAT, copy=False) if both else None)


def _checked(strands):
    """``strands`` as a floating (S, P >= 2, 3) array of finite values, else ValueError."""
    strands = np.asarray(strands)
    if not np.issubdtype(strands.dtype, np.floating):
        strands = strands.astype(np.float64)
    if strands.ndim != 3 or strands.shape[-1] != 3 or strands.shape[1] < 2:
        raise ValueError(f"strands must be (S, P >= 2, 3), got {strands.shape}")
    if not np.isfinite(strands.sum()) and not np.isfinite(strands).all():  # (a finite sum: all are)
        raise ValueError("strands contain NaN or infinite values")
    return strands


def _samples(strands, scalp_center, scalp_radius, segments, min_length):
    """The points cards are built on: (3, k, n) from the scalp centre, their segment lengths (k-1, n), and
    (S,) bool, the strands long enough to be hair (the n that get a card). k = P, or ``segments`` + 1
    points resampled by arc length."""
    planes = _planes(strands, scalp_center)                                       # (3, P, S) from the centre
    seg_all = _norm3(planes[:, 1:] - planes[:, :-1])                              # (P-1, S)
    real = seg_all.sum(0) >= min_length * scalp_radius
    k = strands.shape[1] if segments is None else int(segments) + 1
    if k < 2:
        raise ValueError(f"segments must be >= 1, got {segments}")
    if segments is None:
        # (a boolean index along the last axis leaves a strided layout: copy it back to planes)
        s, seg = np.ascontiguousarray(planes[..., real]), np.ascontiguousarray(seg_all[:, real])
    else:
        s = _planes(resample_arclength(strands[real], k), scalp_center)
        seg = _norm3(s[:, 1:] - s[:, :-1])
    return s, seg, real


def no_cards(k):
    """Cards of a hairstyle with no hair: every array empty, widths (0, k)."""
    return Cards(np.zeros((0, 3), FLOAT), np.zeros((0, 4), np.int64), np.zeros((0, 2), FLOAT),
                 np.zeros((0, 3), FLOAT), np.zeros(0, np.int64), np.zeros((0, k), FLOAT))


def _arc_v(seg, v_scale):
    """From segment lengths (k-1, n): v (k, n), 0 at the root to 1 at the tip (the taper's), and the
    texture's v, that or arc length over the longest card's (``v_scale``)."""
    k, n = seg.shape[0] + 1, seg.shape[1]
    arc = np.zeros((k, n), FLOAT)                                                        # arc length from the root
    np.cumsum(seg, axis=0, out=arc[1:])
    v = arc / np.maximum(arc[-1], 1e-12)                                          # (k, n) 0 at root, 1 at tip
    if v_scale == "card":
        tex_v = v
    elif v_scale == "longest":  # constant texel density: v is arc length over the longest card's
        tex_v = arc / max(arc[-1].max(), 1e-12)
    else:
        raise ValueError(f"unknown v_scale {v_scale!r}; use one of {', '.join(V_SCALES)}")
    return v, tex_v


def _ribbon_uv(tex_v, island=None):
    """(n k 2, 2) uv of a ribbon's vertices from the texture's v (k, n), in ``island`` (u0, v0, u1, v1).

    Every ribbon has the same layout: per strand k rows of (left, right) vertices, u 0 | 1 across, v along.
    """
    k, n = tex_v.shape
    uv = np.empty((n, k, 2, 2), FLOAT)
    if island is None:
        uv[:, :, 0, 0], uv[:, :, 1, 0] = 0.0, 1.0
        uv[:, :, 0, 1] = uv[:, :, 1, 1] = tex_v.T
    elif np.ndim(island) == 2:  # one island per strand: (n, 4)
        u0, v0, u1, v1 = (np.asarray(island, FLOAT)[:, j, None] for j in range(4))
        uv[:, :, 0, 0], uv[:, :, 1, 0] = u0, u1
        uv[:, :, 0, 1] = uv[:, :, 1, 1] = v0 + (v1 - v0) * tex_v.T
    else:
        u0, v0, u1, v1 = (float(x) for x in island)
        uv[:, :, 0, 0], uv[:, :, 1, 0] = u0, u1
        uv[:, :, 0, 1] = uv[:, :, 1, 1] = v0 + (v1 - v0) * tex_v.T
    return uv.reshape(-1, 2)


def _ribbon_quads(n, k):
    """(n (k-1), 4) vertex indices of a ribbon's quads (left_j, right_j, right_j+1, left_j+1)."""
    left = (np.arange(n)[:, None] * k + np.arange(k - 1)[None, :]).reshape(-1) * 2  # (n (k-1),) left vertex
    quad = np.empty((len(left), 4), np.int64)  # its normal is across x tangent = ``facing``
    quad[:, 0], quad[:, 1], quad[:, 2], quad[:, 3] = left, left + 1, left + 3, left + 2
    return quad


def _ribbon(world, e, ee, across, facing, asked, seg, floor):
    """One ribbon per strand: vertices (n k 2, 3), vertex normals (n k 2, 3) and widths (n, k), spanning
    ``across`` (3, k, n) about the points ``world`` (3, k, n), their quads facing ``facing``.

    ``e`` (3, k-1, n) are the segments and ``ee`` (k-1, n) their squared lengths, ``asked`` (k, n) the
    tapered widths, ``seg`` (k-1, n) the segment lengths; widths below ``floor`` are 0.
    """
    w = _widths(across, asked, seg)
    _pinch_hairpins(across, e, ee, w)
    w, normals = _fold_free(e, across, facing, w, floor)
    half = 0.5 * w * across
    n, k = world.shape[2], world.shape[1]
    verts = np.empty((n, k, 2, 3), FLOAT)
    verts[:, :, 0] = (world - half).transpose(2, 1, 0)
    verts[:, :, 1] = (world + half).transpose(2, 1, 0)
    return verts.reshape(-1, 3), normals.reshape(-1, 3), np.ascontiguousarray(w.T)


def _pinch_hairpins(across, e, ee, w):
    """Zero, in place, the width (k, n) at the narrower end of each quad whose two ends span opposite ways
    about its segment: such a quad folds at any width (a hairpin turn); pinched, it is a triangle, never
    a bow-tie."""
    # (a x e).(b x e) < 0 for its ends' spans a, b, written as (a.b)(e.e) - (a.e)(b.e) (Binet-Cauchy)
    a0, a1 = across[:, :-1], across[:, 1:]
    pinch = _dot3(a0, a1) * ee < _dot3(a0, e) * _dot3(a1, e)
    if pinch.any():
        at_end = w[1:] <= w[:-1]
        w[1:][pinch & at_end] = 0.0
        w[:-1][pinch & ~at_end] = 0.0


def _fold_free(e, across, facing, w, floor):
    """Widths (k, n) and vertex normals (n, k, 2, 3) of ribbons (3, k, n) with no fold, crease or
    reversed normal; ``e`` (3, k-1, n) are the strands' segments. Widths below ``floor`` are 0.

    The last resort after :func:`card_widths`, on the few cards that still need
    it: a quad that folds is narrowed, its widths halved as often as it needs
    to open on its own (:func:`_halvings`, solved at once rather than one halving a round); a row where
    two neighbouring quads face opposite ways (a hairpin seen edge-on), or
    where a vertex normal cannot face all its triangles, is pinched to a
    point. Up to ``FOLD_PASSES`` rounds, each checking the cards it changed.
    """
    w = np.where(w < floor, 0.0, w)
    normals = np.empty((across.shape[2], across.shape[1], 2, 3), across.dtype)
    live = slice(None)  # all cards in the first pass, then those still in trouble
    for n_pass in range(FOLD_PASSES + 1):
        wl, al, el = w[:, live], across[..., live], e[..., live]
        tri = _triangle_normals(wl * al, el)
        normals[live], pinch = _vertex_normals(tri, facing[..., live])
        bad, crease = _folded(tri)
        pinch[1:-1] |= crease
        pinch &= wl > 0  # a row pinched already is a point: its quads are triangles that share nothing
        trouble = bad.any(0) | pinch.any(0)
        if not trouble.any() or n_pass == FOLD_PASSES:
            break
        if bad.any():
            # each end of a folded quad takes the narrowing its quad needs (the larger, at an end two share)
            at, col = np.nonzero(bad)
            scale = np.ones(bad.shape, wl.dtype)
            scale[at, col] = 0.5 ** _halvings(wl[at, col] * al[:, at, col], wl[at + 1, col] * al[:, at + 1, col],
                                              el[:, at, col])
            shrink = np.ones_like(wl)
            np.minimum(shrink[:-1], scale, out=shrink[:-1])
            np.minimum(shrink[1:], scale, out=shrink[1:])
            wl *= shrink
        w[:, live] = np.where(pinch | (wl < floor), 0.0, wl)
        live = np.flatnonzero(trouble) if isinstance(live, slice) else live[trouble]
    return w, normals


def _halvings(a, b, e):
    """(m,) how many times (1 .. ``FOLD_PASSES``) both widths of each folded quad are halved so that it
    opens: its two triangles face the same way. ``a``, ``b`` (3, m) are the quads' full width vectors at
    their two ends, ``e`` (3, m) their segments.

    With both spans scaled by s the triangle normals (:func:`_triangle_normals`) are s (A + s C) and
    s (B - s C), A = a x e, B = b x e, C = a x b / 2, so the quad opens where
    A.B + s (C.B - C.A) - s^2 C.C >= 0: the first s = 1/2, 1/4, ... where it does, or the last.
    """
    A, B, C = _cross3(a, e), _cross3(b, e), _cross3(a, b)
    C *= 0.5
    s = 0.5 ** np.arange(1, FOLD_PASSES + 1, dtype=a.dtype)[:, None]                 # (passes, 1)
    opens = _dot3(A, B) + s * (_dot3(C, B) - _dot3(C, A)) - s * s * _dot3(C, C) >= 0   # (passes, m)
    return np.where(opens.any(0), np.argmax(opens, axis=0) + 1, FOLD_PASSES).astype(a.dtype)


def _vertex_normals(tri, facing):
    """Vertex normals (n, k, 2, 3) that agree with the winding of the triangles they touch, and (k, n)
    bool: rows with a vertex where one touching triangle still faces away.

    ``tri`` (3, 2, k-1, n) are the quads' triangle normals (:func:`_triangle_normals`), ``facing``
    (3, k, n) the frame normals. Each vertex starts from the sum of its quads' unit winding normals (both
    triangles of each); where a triangle touching it faces away from it (a sharp turn of the ribbon),
    that triangle's normal is added again, up to ``NORMAL_PASSES`` times (a perceptron step: it converges
    when the triangles at the vertex lie within a half-space), on the cards that need it. A vertex whose
    triangles have no area (zero width) takes the frame normal ``facing``.
    """
    length = _norm3(tri)                                                           # (2, k-1, n)
    unit = tri * (1.0 / np.maximum(length, 1e-12))
    has = length > 0.5e-12  # triangles with area (a unit normal)
    k = tri.shape[2] + 1
    quad = unit[:, 0] + unit[:, 1]
    start = np.empty((3, k) + tri.shape[3:], tri.dtype)  # each row: the sum of the quads on either side of it
    start[:, 0], start[:, -1] = quad[:, 0], quad[:, -1]
    np.add(quad[:, :-1], quad[:, 1:], out=start[:, 1:-1])
    # both sides of a row start alike: a card none of whose triangles faces away from its starting
    # normals (most cards) keeps them; the others take the perceptron steps
    before, after = start[:, None, :-1], start[:, None, 1:]
    away = (((_dot3(before, unit) <= 0) | (_dot3(after, unit) <= 0)) & has).any(0)     # (k-1, n)
    steps = np.flatnonzero(away.any(0))
    out = np.empty(start.shape[:0:-1] + (2, 3), start.dtype)                                   # (n, k, 2, 3)
    out[:, :, 0] = out[:, :, 1] = _unit_or(start, facing).transpose(2, 1, 0)
    against = np.zeros(start.shape[1:], bool)
    if len(steps):  # (the few cards that step, planes (3, k, m))
        o, still = _perceptron(np.repeat(start[:, :, None, steps], 2, axis=2), unit[:, 0][..., steps],
                               unit[:, 1][..., steps], has[0][:, steps], has[1][:, steps])
        out[steps] = _unit_or(o, facing[:, :, None, steps]).transpose(3, 1, 2, 0)
        against[:, steps] = still.any(1)
    return out, against


def _unit_or(v, fallback):
    """Unit vectors of v (3, ...), and ``fallback`` (broadcast to v) where v has no length."""
    n = _norm3(v)
    out = v * (1.0 / np.maximum(n, _TINY))
    none = n <= 1e-9
    if none.any():
        out[:, none] = np.broadcast_to(fallback, v.shape)[:, none]
    return out


def _perceptron(out, t1, t2, has1, has2):
    """The perceptron steps of :func:`_vertex_normals` on vertex normals, planes ``out`` (3, k, 2, m), in
    place, with the unit triangle normals ``t1``, ``t2`` (3, k-1, m) and where they have area ``has1``,
    ``has2`` (k-1, m); returns them and the (k, 2, m) vertices where a touching triangle still faces away."""
    k = out.shape[1]
    against = np.zeros(out.shape[1:], bool)
    rows = slice(None)  # the cards checked: all in the first pass, then only those a step changed
    for n_pass in range(NORMAL_PASSES + 1):
        sub, a, b, has_a, has_b = out[..., rows], t1[..., rows], t2[..., rows], has1[:, rows], has2[:, rows]
        hit = np.zeros(sub.shape[1:], bool)
        # (row offset, side) of the quad corners each triangle touches, in a fixed order: each step
        # sees the steps before it (the browser's port does the same)
        for row, side, tri, has in ((0, 0, a, has_a), (0, 1, a, has_a), (1, 1, a, has_a),
                                    (0, 0, b, has_b), (1, 1, b, has_b), (1, 0, b, has_b)):
            view = sub[:, row:k - 1 + row, side]
            wrong = (_dot3(view, tri) <= 0) & has
            if wrong.any():
                hit[row:k - 1 + row, side] |= wrong
                if n_pass < NORMAL_PASSES:
                    np.add(view, 2.0 * tri, out=view, where=wrong)
        against[..., rows] = hit
        if not isinstance(rows, slice) and n_pass < NORMAL_PASSES:
            out[..., rows] = sub  # an index array took a copy
        changed = np.flatnonzero(hit.any(axis=(0, 1)))
        if len(changed) == 0:
            break
        rows = changed if isinstance(rows, slice) else rows[changed]
    return out, against


def cards_from_config(strands, scalp_center, scalp_radius, cfg):
    """Hair cards for strands (S, P, 3) with a resolved config's ``cards`` table and ``repair.min_length``:
    what ``artcg generate``, the Blender add-on and (ported) the browser page build."""
    c = cfg["cards"]
    return hair_cards(strands, scalp_center, scalp_radius, c["width"], c["tip"], c["profile"], c["segments"] or None,
                      c["crossed"], cfg["repair"]["min_length"], c["v_scale"], ISLANDS["clump"], c["root_shade"])
