"""The hair material of cards: a procedural strand texture (Pillow) and its glTF PBR settings.

Cards are ribbons with UVs (u across, 0 .. 1; v along, 0 at the root), so a
texture of many thin strands with alpha between them makes a ribbon read as a
lock of hair. The texture is drawn, never downloaded: each strand is a thin
wavy polyline from the root edge towards the tip edge, coloured from
``cards.color`` at the root to ``cards.tip_color`` at the tip, with a little
brightness jitter; strands end at different heights, so the tip is ragged and
thins out. Pixels between strands are transparent (alpha 0) but keep the
colour of their row, so filtering never bleeds a dark fringe into the hair.

Image layout: v = 0 (the root) is the **bottom** row of the image, as OpenGL,
OBJ and trimesh's UVs have it (glTF's exporter flips v itself).

Every host uses the same file: ``artcg generate`` embeds it in GLB/glTF and
writes it beside OBJ; ``export.py`` writes it beside the decoder for the
browser explorer and the Blender add-on (metadata ``hair_texture``).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..config import parse_color

TEXTURE_WIDTH = 256      # pixels across a card (u)
TEXTURE_HEIGHT = 1024    # pixels along it (v), root at the bottom
STRANDS = 150            # strands drawn across the texture


@dataclass(frozen=True)
class HairMaterial:
    """What a host needs to shade cards: base colours, alpha handling, roughness and the strand texture.

    color, tip_color : (3,) linear-ish RGB in [0, 1] (sRGB values, as glTF's base colour texture)
    alpha_mode : "MASK" (alpha test at ``alpha_cutoff``: cheap, sorts itself) or "BLEND"
    alpha_cutoff : float in (0, 1)
    roughness : float in [0, 1]
    """

    color: tuple
    tip_color: tuple
    alpha_mode: str = "MASK"
    alpha_cutoff: float = 0.4
    roughness: float = 0.65

    @property
    def texture(self):
        """The strand texture, a Pillow RGBA image (drawn once per colour pair)."""
        return hair_texture(self.color, self.tip_color)

    def settings(self):
        """The material as plain JSON values (what the page and Blender read from the decoder's metadata)."""
        return {"color": list(self.color), "tip_color": list(self.tip_color), "alpha_mode": self.alpha_mode,
                "alpha_cutoff": self.alpha_cutoff, "roughness": self.roughness, "double_sided": True}

    def pbr(self):
        """A ``trimesh.visual.material.PBRMaterial``: base colour texture with alpha, double-sided."""
        from trimesh.visual.material import PBRMaterial

        return PBRMaterial(name="artcg_hair", baseColorTexture=self.texture, baseColorFactor=[255, 255, 255, 255],
                           metallicFactor=0.0, roughnessFactor=self.roughness, doubleSided=True,
                           alphaMode=self.alpha_mode,
                           alphaCutoff=self.alpha_cutoff if self.alpha_mode == "MASK" else None)


def hair_material(cards_cfg):
    """The :class:`HairMaterial` of a resolved config's ``cards`` table."""
    c = cards_cfg
    return HairMaterial(parse_color(c["color"], "cards.color"), parse_color(c["tip_color"], "cards.tip_color"),
                        c["alpha_mode"], float(c["alpha_cutoff"]), float(c["roughness"]))


@functools.lru_cache(maxsize=8)
def hair_texture(color, tip_color, width=TEXTURE_WIDTH, height=TEXTURE_HEIGHT, strands=STRANDS, seed=0):
    """A procedural strand texture (width x height RGBA Pillow image), the same for the same arguments.

    Parameters
    ----------
    color, tip_color : (3,) tuples in [0, 1]: the colour at the root (bottom row) and at the tip (top row)
    strands : int, number of strands drawn
    seed : int, the strands' random layout
    """
    from PIL import Image, ImageDraw

    rng = np.random.default_rng(seed)
    root, tip = np.asarray(color, np.float64), np.asarray(tip_color, np.float64)
    v = 1.0 - (np.arange(height) + 0.5) / height                       # per row, 1 at the top (tip)
    rows = root[None] + (tip - root)[None] * v[:, None] ** 1.5           # (H, 3) root colour held longer
    # transparent background that keeps its row's colour (no dark fringe when filtered)
    base = np.concatenate([rows, np.zeros((height, 1))], 1)
    img = Image.fromarray((np.repeat(base[:, None], width, 1) * 255).round().astype(np.uint8), "RGBA")
    draw = ImageDraw.Draw(img)
    step = 16                                                             # pixels per polyline piece
    ys = np.arange(height - 1, -step, -step).clip(0)
    for _ in range(int(strands)):
        # denser in the middle of the card, thin at its edges: a lock, not a flat sheet
        x0 = width * (0.5 + 0.42 * np.clip(rng.normal(0, 0.45), -1, 1))
        length = rng.uniform(0.55, 1.0) * height                          # ragged tips
        amp, period, phase = rng.uniform(0.5, 3.0), rng.uniform(150, 420), rng.uniform(0, 2 * np.pi)
        drift = rng.normal(0, 0.02) * width
        shade = rng.uniform(0.75, 1.2)
        thick = int(rng.integers(1, 3))
        pts = [(x0 + amp * np.sin(2 * np.pi * (height - y) / period + phase) + drift * (height - y) / height,
                float(y)) for y in ys if height - y <= length]
        for (xa, ya), (xb, yb) in zip(pts[:-1], pts[1:]):
            c = np.clip(rows[int(min(ya, height - 1))] * shade, 0, 1)
            draw.line([(xa, ya), (xb, yb)], fill=tuple(int(round(255 * x)) for x in c) + (255,), width=thick)
    return img
