"""Layers of hair cards: an under layer, a main layer and a top layer, each with its own children.

A layer (config ``[cards.layers.NAME]``, :data:`artcg.config.DEFAULTS`) is a set of cards with its own
density, width, length, atlas islands, clump amount and shade:

* ``guides``: a card on every guide strand with hair (the decoder's S strands);
* ``density``: children per squared scalp radius, interpolated between neighbouring guides by
  :func:`artcg.geometry.children.blend_children` (the one child interpolation, shared with grooms),
  placed once per scalp at an even density (:func:`artcg.geometry.children.sphere_places`), so the
  count is independent of the root grid, and the same children stay in place as the latent moves;
  a child whose three guides are not all hair is left out;
* ``clump``: each child's points pulled toward its guide's by ``clump * t`` (t root to tip);
* ``length``: the card covers that fraction of its strand's arc from the root (an under layer is short);
* ``width``: a factor on ``cards.width``; ``shade``: a factor on the whole card's vertex colour (an
  under layer sits in the others' shadow);
* ``islands``: the atlas islands its cards draw from, one per card by a seeded draw fixed per scalp;
* ``segments``: quads along each card (0: ``cards.segments``, or one per strand segment).

Levels of detail (``cards.lods``, a list of ``{density, width, segments, cap}``): level k multiplies every
layer's density and width by its own, sets the segments of every card (0: each layer's), and divides the
base cap's grid by ``cap`` (:func:`artcg.geometry.cap.cap_grid`).

Card roots sit in the hair: each card's first point is sunk ``cards.tuck`` scalp radii toward the scalp
centre (under the base cap, into the head), its width starts at ``cards.root_width`` of the asked width
and widens over the first part of the card (:func:`artcg.geometry.cards.taper`'s root ramp), and its
vertex colour is ``cards.root_shade`` at the root (darker roots).

numpy only; the browser's ``hair.js`` ports :func:`layer_cards` (the places and islands come from
:func:`card_plan`, through the page's metadata).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import jit
from .cards import hair_cards, resample_arclength
from .children import blend_children, has_hair, sphere_places
from .material import ISLANDS


@dataclass
class LayerPlan:
    """One layer's cards at one level of detail, fixed per scalp (what varies per hairstyle is the guides).

    name : str; guides : bool, a card on every guide with hair; width : float, scalp radii at the root
    (``cards.width`` x the layer's x the level's); length : float in (0, 1], the share of the strand the
    card covers; clump : float in [0, 1]; shade : float in [0, 1]; segments : int, quads along each card
    (0: one per strand segment); islands : tuple of atlas island names; reach : float >= 0, the card runs on
    past its strand's tip by this share of the strand's length (``cards.tip_reach``);
    guide_island (S,) int, the island (index into ``islands``) of each guide's card;
    neighbours (N, 3) int and weights (N, 3) float, the children's guides and barycentric weights;
    child_island (N,) int, each child's island.
    """

    name: str
    guides: bool
    width: float
    length: float
    clump: float
    shade: float
    segments: int
    islands: tuple
    reach: float
    guide_island: np.ndarray
    neighbours: np.ndarray
    weights: np.ndarray
    child_island: np.ndarray

    def as_json(self):
        """Plain JSON values (the browser page's metadata: ``hair.js`` builds the same cards from them)."""
        return {"name": self.name, "guides": self.guides, "width": self.width, "length": self.length,
                "clump": self.clump, "shade": self.shade, "segments": self.segments, "islands": list(self.islands),
                "reach": self.reach,
                "guide_island": self.guide_island.tolist(), "neighbours": self.neighbours.ravel().tolist(),
                "weights": self.weights.ravel().tolist(), "child_island": self.child_island.tolist()}


def card_plan(roots, center, radius, cards_cfg, triangles, lod=0):
    """The :class:`LayerPlan` of every layer of a resolved ``cards`` table at level of detail ``lod``.

    roots (S, 3) mesh units: the decoder's root grid; triangles (T, 3): their triangulation
    (:func:`artcg.geometry.children.scalp_triangles`). Seeded by each layer's ``seed``.
    """
    c = cards_cfg
    levels = c["lods"]
    if not 0 <= int(lod) < len(levels):
        raise ValueError(f"level of detail {lod} out of range: cards.lods has {len(levels)} levels (0 .. "
                         f"{len(levels) - 1})")
    level = levels[int(lod)]
    plans = []
    for name, layer in c["layers"].items():
        rng = np.random.default_rng(int(layer["seed"]))
        islands = tuple(layer["islands"])
        guide_island = rng.integers(len(islands), size=len(roots))
        nb, w = sphere_places(roots, center, triangles, layer["density"] * level["density"], int(layer["seed"]))
        child_island = rng.integers(len(islands), size=len(nb))
        plans.append(LayerPlan(name, bool(layer["guides"]), float(c["width"] * layer["width"] * level["width"]),
                               float(layer["length"]), float(layer["clump"]), float(layer["shade"]),
                               int(level["segments"] or layer["segments"] or c["segments"]), islands,
                               float(c["tip_reach"]), guide_island, nb, w, child_island))
    return plans


def layer_strands(strands, center, radius, plan, real):
    """The strands (n, k, 3) one layer's cards are built on, and their islands (n,) (indices into
    ``plan.islands``): the guides with hair (``real`` (S,) bool), then the children of guides that all
    have hair; cut to ``plan.length`` of their arc and resampled to ``plan.segments`` + 1 points (when
    either asks), the last point carried on along the last segment by ``plan.reach`` of the strand's length
    (the atlas's strands end at 85-100 % of a card: so their ragged ends straddle the strand's tip instead of
    stopping short of it), roots not yet tucked."""
    g = np.asarray(strands, np.float64)
    parts, islands = [], []
    if plan.guides:
        parts.append(g[real])
        islands.append(plan.guide_island[real])
    keep = real[plan.neighbours].all(1) if len(plan.neighbours) else np.zeros(0, bool)
    if keep.any():
        child, _, _ = blend_children(g, np.asarray(center, np.float64), radius, plan.neighbours[keep],
                                     plan.weights[keep], plan.clump, parameter=False)
        parts.append(child)
        islands.append(plan.child_island[keep])
    if not parts:
        return np.zeros((0,) + g.shape[1:]), np.zeros(0, np.int64)
    s, isl = (parts[0], islands[0]) if len(parts) == 1 else (np.concatenate(parts), np.concatenate(islands))
    k = plan.segments + 1 if plan.segments else g.shape[1]
    if plan.length < 1.0 or k != g.shape[1]:
        s = resample_arclength(s, k, plan.length)
    fast = jit.compiled("cards_jit") if plan.reach > 0 and k > 1 else None
    if fast is not None:
        fast.reach_tips(s, float(plan.reach))
    elif plan.reach > 0 and k > 1:  # (s is this function's own array: indexed, blended or resampled)
        d = np.diff(s, axis=1)
        piece = np.sqrt(np.einsum("npc,npc->np", d, d))
        s[:, -1] += (plan.reach * piece.sum(1) / np.maximum(piece[:, -1], 1e-300))[:, None] * d[:, -1]
    return s, isl


def tuck_roots(strands, center, radius, tuck):
    """Strands (n, k, 3) with each first point moved ``tuck`` scalp radii toward the centre (in place)."""
    if tuck > 0 and len(strands):
        fast = jit.compiled("cards_jit")
        if fast is not None and strands.dtype == np.float64 and strands.flags.c_contiguous:
            return fast.tuck_roots(strands, np.asarray(center, np.float64), tuck * radius)
        d = strands[:, 0] - np.asarray(center, np.float64)
        # (einsum, not np.linalg.norm: a norm over a last axis of 3 is some times slower)
        strands[:, 0] -= (tuck * radius / np.maximum(np.sqrt(np.einsum("ij,ij->i", d, d)), 1e-300))[:, None] * d
    return strands


_RECTS = np.asarray([ISLANDS[name] for name in ISLANDS])  # (islands, 4), in ISLANDS' order
_ORDER = {name: i for i, name in enumerate(ISLANDS)}


def layer_cards(strands, center, radius, cards_cfg, min_length, plans, real=None):
    """:class:`artcg.geometry.cards.Cards` of the layers of ``plans`` that have cards (:func:`card_plan`) for guides
    (S, P, 3): each card's UVs in its island, widths tapered from ``cards.root_width`` at the root, vertex colours
    ``cards.root_shade`` at the root times the layer's shade, roots tucked ``cards.tuck``; the cards numbered in
    layer order. Consecutive layers whose cards have as many points are built by one
    :func:`artcg.geometry.cards.hair_cards` call (its work is per card; one call's fixed cost of some hundred
    numpy calls is about 0.5 ms), so the list holds one part per run of such layers; with ``cards.v_scale``
    "longest" (texel density set by the longest card of a call) each layer keeps its own call. ``real`` (S,)
    bool: the guides with hair (:func:`artcg.geometry.children.has_hair`), when the caller has it already."""
    c = cards_cfg
    g = np.asarray(strands, np.float64)
    real = has_hair(g, radius, min_length) if real is None else np.asarray(real, bool)
    rects, order = _RECTS, _ORDER
    runs = []  # [(strands, islands, width, shade) of each layer], one hair_cards call per run
    for plan in plans:
        s, isl = layer_strands(g, center, radius, plan, real)
        if len(s) == 0:  # (a layer with no cards adds nothing, not an empty part without colours)
            continue
        layer = (s, rects[np.asarray([order[name] for name in plan.islands])[isl]], plan.width, plan.shade)
        if runs and c["v_scale"] == "card" and runs[-1][-1][0].shape[1] == s.shape[1]:
            runs[-1].append(layer)
        else:
            runs.append([layer])
    out, cards = [], 0
    for run in runs:
        s = tuck_roots(np.concatenate([x[0] for x in run]), center, radius, float(c["tuck"]))  # (per card: one call)
        island = np.concatenate([x[1] for x in run])
        width = run[0][2] if len(run) == 1 else np.concatenate([np.full(len(x[0]), x[2]) for x in run])
        shade = run[0][3] if len(run) == 1 else np.concatenate([np.full(len(x[0]), x[3]) for x in run])
        part = hair_cards(s, center, radius, width, c["tip"], c["profile"], None, c["crossed"], 0.0,
                          c["v_scale"], island, c["root_shade"], shade, c["root_width"])
        part.strand += cards  # numbered on from the layers before: one index per card in the whole mesh
        cards += len(s)
        out.append(part)
    return out
