"""The one generator behind every host: latent point -> decode -> likelihood gate -> scalp repair ->
hair cards -> material -> file.

Every host (``artcg generate`` and ``preview``, ``artcg serve``, the experiment, the Blender add-on,
the benchmarks and the fidelity report) makes its hair here, so a change to any step reaches all of
them; the browser page's ``hair.js`` is a port of :meth:`Generator.strands` and
:meth:`Generator.card_mesh`, held to it by tests/test_browser.py. The generator has no defaults of its
own: every setting comes from the config (the decoder's ``meta.config``, or one a host passes).

numpy + onnxruntime only (a run directory's torch model is read through :class:`artcg.runtime.source.Source`,
which has the same ``decode``).
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Optional

import numpy as np

from ..geometry.cap import cap_alpha, cap_cards, cap_grid
from ..geometry.cards import Cards, concatenate, no_cards
from ..geometry.layers import card_plan, layer_cards
from ..geometry.material import ISLANDS
from ..config import checked, resolved
from ..geometry.scalp import Scalp
from ..geometry.scalp_repair import push_outside
from ..geometry.children import has_hair, scalp_triangles
from ..geometry.groom import make_groom
from .writers import format_of
from .decoder import Runtime
from ..geometry.material import hair_material


class LikelihoodError(ValueError):
    """A latent point is outside what the model learned (likelihood or plausibility below the threshold)."""


@dataclass
class Hair:
    """One generated hairstyle."""

    latent: np.ndarray          # (q,)
    strands: np.ndarray         # (S, P, 3) mesh units, after scalp repair
    likelihood: float
    variance: float
    repair: dict                # inside_before / inside_after fractions
    cards: Optional[Cards]      # None from Generator.strands
    seconds: dict               # decode / repair / cards, seconds
    plausibility: float = float("nan")  # share of strands the decoder did not have to hold to their bounds
    lod: int = 0                # the level of detail of ``cards``


class Generator:
    """latent -> hair, from a decoder and a config.

    Parameters
    ----------
    decoder : object with ``decode(latent (B, q)) -> strands (B, S, P, 3), variance (B,), likelihood (B,)``
        and ``latent_dim``, ``scalp_center``, ``scalp_radius``, ``config``: an :class:`artcg.runtime.decoder.Runtime`
        (a decoder file) or an :class:`artcg.runtime.source.Source`.
    config : dict, optional
        A config over the decoder's own (a host's settings: card width, margin, ...); checked.
    head : trimesh.Trimesh, optional
        The reference head in artcg's frame (:func:`artcg.geometry.scalp.reference_head`): scalp repair tests
        against its surface instead of the scalp sphere.
    """

    def __init__(self, decoder, config=None, head=None):
        self.decoder = decoder
        base = config if config is not None else getattr(decoder, "config", None)
        if base is None:  # a Runtime keeps its config in the decoder file's metadata
            base = decoder.meta.get("config")
        self.config = checked(resolved(base), "the generator's config")
        self.scalp = Scalp(decoder.scalp_center, decoder.scalp_radius, head)
        self._material = None
        self._cap = None

    @classmethod
    def from_file(cls, path, config=None, head=None, threads=1):
        """The generator of a decoder file (export.py's ``decoder.onnx``), onnxruntime only."""

        return cls(Runtime(path, threads), config, head)

    @property
    def material(self):
        """The hair material of the config's ``cards`` table (:class:`artcg.geometry.material.HairMaterial`)."""
        if self._material is None:

            self._material = hair_material(self.config["cards"])
        return self._material

    def decode(self, latent, plausibility=False):
        """The decoder's raw output, as every host gets it: strands (B, S, P, 3) mesh units (before
        scalp repair), variance (B,), likelihood (B,) (and plausibility (B,)), all float64, for latent
        (B, q) or (q,)."""
        z = np.atleast_2d(np.asarray(latent, np.float64))
        if z.shape[-1] != self.decoder.latent_dim:
            raise ValueError(f"the model has a {self.decoder.latent_dim}-D latent space; got {z.shape[-1]} "
                             "coordinates")
        return tuple(np.asarray(a, np.float64) for a in self.decoder.decode(z, plausibility))

    def repair(self, strands, lod=0):
        """Scalp repair of strands (S, P, 3) or (B, S, P, 3) with the config's ``generate`` margin and
        smoothing, on the finer curve of :meth:`refine_at` ``lod``: (repaired, report)."""
        g = self.config["generate"]
        return push_outside(strands, self.scalp, g["margin"], g["smooth"], self.refine_at(lod, np.shape(strands)[-2]))

    def refine_at(self, lod, points):
        """The scalp repair's pieces per strand segment (``generate.refine``) for cards at level ``lod`` of
        strands of ``points`` points: as fine against the level's quads as level 0's against the strand's
        segments, so a coarse level (``cards.lods[k].segments`` quads along a card, fewer than the strand's
        segments) repairs on a coarser curve (1 at least), which its cards could not follow anyway."""
        g, quads = self.config["generate"], int(self.config["cards"]["lods"][lod]["segments"])
        if not quads or points < 2:
            return int(g["refine"])
        return max(1, min(int(g["refine"]), round(g["refine"] * quads / (points - 1))))

    @property
    def cap(self):
        """The base cap's fixed geometry on this scalp at level of detail 0 (:class:`artcg.geometry.cap.CapGrid`)."""
        return self.cap_at(0)

    def cap_at(self, lod):
        """The base cap's fixed geometry at level ``lod`` (its grid divided by ``cards.lods[lod].cap``), built once."""
        caps = self._cap if isinstance(self._cap, dict) else {}
        self._cap = caps
        coarse = int(self.config["cards"]["lods"][lod]["cap"])
        if coarse not in caps:
            caps[coarse] = cap_grid(self.scalp, self.config["cards"]["cap_offset"], coarse)
        return caps[coarse]

    @property
    def lods(self):
        """How many levels of detail the config's ``cards.lods`` has (level 0 the finest)."""
        return len(self.config["cards"]["lods"])

    def card_plan(self, lod=0, roots=None):
        """The layers' fixed part at level ``lod`` (list of :class:`artcg.geometry.layers.LayerPlan`): where
        children grow and each card's island, from the decoder's root grid (or ``roots`` (S, 3), a
        stand-in decoder's), built once per level."""
        grid = getattr(self.decoder, "roots", None)
        if grid is None:  # (a stand-in decoder without a root grid: the strands' own roots, not kept)
            return card_plan(roots, self.scalp.center, self.scalp.radius, self.config["cards"],
                             scalp_triangles(roots, self.scalp.center), lod)
        plans = self.__dict__.setdefault("_plans", {})
        if lod not in plans:
            if getattr(self, "_grid_triangles", None) is None:
                self._grid_triangles = scalp_triangles(grid, self.scalp.center)
            plans[lod] = card_plan(grid, self.scalp.center, self.scalp.radius, self.config["cards"],
                                   self._grid_triangles, lod)
        return plans[lod]

    def card_mesh(self, strands, lod=0):
        """Hair cards (:class:`artcg.geometry.cards.Cards`) for repaired strands (S, P, 3), by the config's
        ``cards`` at level of detail ``lod`` (0 .. :attr:`lods` - 1): each layer's cards
        (:mod:`artcg.geometry.layers`: guides and children, in the layers' order), then (``cards.cap``) the
        base cap under the hair."""
        s = np.asarray(strands, np.float64)
        c, radius = self.config["cards"], self.scalp.radius
        plans = self.card_plan(lod, s[:, 0])
        real = has_hair(s, radius, self.config["repair"]["min_length"])
        parts = layer_cards(s, self.scalp.center, radius, c, self.config["repair"]["min_length"], plans, real)
        if c["cap"]:
            grid = self.cap_at(lod)
            alpha = cap_alpha(grid, s, self.scalp.center, real)
            parts.append(cap_cards(grid, alpha, ISLANDS["cap"]))
        return concatenate(parts) if parts else no_cards(s.shape[1])

    def strands(self, latent, min_likelihood=None, lod=0):
        """One latent point (q,) -> :class:`Hair` with repaired strands (for cards at level ``lod``:
        :meth:`refine_at`) and no cards.

        ``min_likelihood`` (default: the config's ``generate.min_likelihood``): a latent whose
        normalised likelihood is below it raises :class:`LikelihoodError`.
        """
        z = np.asarray(latent, np.float64).reshape(-1)
        t0 = time.perf_counter()
        strands, variance, likelihood, plausibility = self.decode(z, plausibility=True)
        t1 = time.perf_counter()
        g = self.config["generate"]
        threshold = g["min_likelihood"] if min_likelihood is None else min_likelihood
        if likelihood[0] < threshold:
            raise LikelihoodError(f"latent {z.tolist()} has likelihood {likelihood[0]:.3f} < {threshold:g}: "
                                  "outside what the model learned; pick a brighter point of the manifold image")
        if min_likelihood is None and plausibility[0] < g["min_plausibility"]:  # NaN: an older decoder, never
            raise LikelihoodError(f"latent {z.tolist()} has plausibility {plausibility[0]:.3f} < "
                                  f"{g['min_plausibility']:g}: the decoder had to hold strands here to what "
                                  "the training styles do; pick a point away from the shaded regions")
        repaired, report = self.repair(strands[0], lod)
        t2 = time.perf_counter()
        return Hair(z, repaired, float(likelihood[0]), float(variance[0]), report, None,
                    {"decode": t1 - t0, "repair": t2 - t1, "cards": 0.0}, float(plausibility[0]))

    def cards(self, latent, min_likelihood=None, lod=0):
        """One latent point (q,) -> :class:`Hair` with repaired strands and their cards at level ``lod``."""
        hair = self.strands(latent, min_likelihood, lod)
        t = time.perf_counter()
        hair.cards = self.card_mesh(hair.strands, lod)
        hair.lod = lod
        hair.seconds["cards"] = time.perf_counter() - t
        return hair

    def groom(self, hair):
        """The strand groom (:class:`artcg.geometry.groom.Groom`) of a :class:`Hair`: its guides with hair and
        ``groom.strands`` children between them, by the config's ``groom`` table; with the reference head
        when the generator has one and ``groom.head`` is set."""
        head = self.scalp.head
        if head is not None and self.config["groom"]["head"]:
            head = (np.asarray(head.vertices), np.asarray(head.faces))
        else:
            head = None
        if getattr(self, "_triangles", None) is None:  # the root grid is the decoder's: triangulated once
            self._triangles = scalp_triangles(hair.strands[:, 0], self.scalp.center)
        return make_groom(hair.strands, self.scalp.center, self.scalp.radius, self.config["groom"],
                          self.config["repair"]["min_length"], head, self._triangles)

    def write(self, hair, path):
        """Write a :class:`Hair` in the format its suffix names (:data:`artcg.runtime.writers.FORMATS`), with the
        material; cards are built first if the hair has none. A format that holds levels of detail (.glb,
        .gltf) gets the hair's own level (``hair.lod``) and every coarser level of ``cards.lods`` after it."""
        fmt, path = format_of(path), os.fspath(path)
        if fmt.product == "strands":
            fmt.write(hair, path)
            return fmt
        if fmt.product == "groom":
            fmt.write(self.groom(hair), path)
            return fmt
        if hair.cards is None:
            hair.cards = self.card_mesh(hair.strands, hair.lod)
        if fmt.levels:
            levels = [hair.cards] + [self.card_mesh(hair.strands, k) for k in range(hair.lod + 1, self.lods)]
            fmt.write(levels, path, self.material)
        else:
            fmt.write(hair.cards, path, self.material)
        return fmt
