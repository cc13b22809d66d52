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
    anisotropy: float = 0.6     # KHR_materials_anisotropy strength, along the strand (the TANGENT)

    @property
    def texture(self):
        """The strand texture, a Pillow RGBA image (drawn once per colour pair); for MASK its alpha keeps the
        strands' coverage across box-filtered mip levels at ``alpha_cutoff`` (:func:`keep_coverage`)."""
        return hair_texture(self.color, self.tip_color, cutoff=self.alpha_cutoff if self.alpha_mode == "MASK" else None)

    def settings(self):
        """The material as plain JSON values (what the page and Blender read from the decoder's metadata)."""
        return {"color": list(self.color), "tip_color": list(self.tip_color), "alpha_mode": self.alpha_mode,
                "alpha_cutoff": self.alpha_cutoff, "roughness": self.roughness, "double_sided": True,
                "anisotropy": self.anisotropy}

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
                        c["alpha_mode"], float(c["alpha_cutoff"]), float(c["roughness"]), float(c["anisotropy"]))


# The atlas: islands side by side, each the full height (v along a card, root at the bottom), as
# (u0, v0, u1, v1) in uv. A gutter of GUTTER pixels each side keeps filtering inside an island.
ATLAS_WIDTH, ATLAS_HEIGHT, GUTTER = 1024, 1024, 4
ISLAND_PIXELS = {"cap": (0, 256), "clump": (256, 512), "clump2": (512, 768), "sparse": (768, 896),
                 "flyaway": (896, 1024)}
ISLANDS = {name: ((x0 + GUTTER) / ATLAS_WIDTH, 0.0, (x1 - GUTTER) / ATLAS_WIDTH, 1.0)
           for name, (x0, x1) in ISLAND_PIXELS.items()}
TEXTURE_WIDTH, TEXTURE_HEIGHT = ATLAS_WIDTH, ATLAS_HEIGHT


# Where an island's strands end, as a share of the card from its root (each strand uniform in [this, 1]).
# A dense lock's strands run nearly its whole length: ending anywhere past 55 % of it, the locks drew
# their last 45 % as a grey see-through fringe and the cards' silhouettes stopped short of the strands'
# tips (drawn IoU of the 8 MakeHuman styles 0.889 at 0.55, 0.908 at 0.85 for the clumps; long01's
# strands reach its source's lowest point). Sparse strands and flyaways stay ragged (and their mip bake,
# KEEP_COVERAGE, was chosen on them).
SHORTEST = {"clump": 0.85, "clump2": 0.85, "sparse": 0.55, "flyaway": 0.55}


@functools.lru_cache(maxsize=8)
def hair_texture(color, tip_color, seed=0, cutoff=None):
    """The card atlas (ATLAS_WIDTH x ATLAS_HEIGHT RGBA Pillow image), the same for the same arguments.

    Islands (:data:`ISLANDS`): ``cap``, dense streaks over an opaque base (alpha 0.55 .. 1: opaque on the
    cap's core, ragged where the cap's vertex alpha fades); ``clump`` and ``clump2``, two draws of a dense
    lock of strands; ``sparse``, a few strands; ``flyaway``, one or two single hairs.

    Parameters
    ----------
    color, tip_color : (3,) tuples in [0, 1]: the colour at the root (bottom row) and at the tip (top row)
    seed : int, the strands' random layout
    cutoff : float or None: the alpha test's cutoff. Given, the islands that fade at coarse mip levels
        (:data:`KEEP_COVERAGE`: sparse, flyaway) have their alpha rewritten by :func:`keep_coverage` (the
        same texels pass the test at full size, and about as many at each box-filtered mip level); None:
        strands alpha 1, gaps 0 (what BLEND wants)
    """
    from PIL import Image

    atlas = Image.new("RGBA", (ATLAS_WIDTH, ATLAS_HEIGHT))
    rng = np.random.default_rng(seed)
    for name, (x0, x1) in ISLAND_PIXELS.items():
        w = x1 - x0
        if name == "cap":
            island = _cap_island(color, tip_color, w, ATLAS_HEIGHT, rng)
        else:
            count = {"clump": 150, "clump2": 150, "sparse": 24, "flyaway": 2}[name]
            spread = {"clump": 0.45, "clump2": 0.4, "sparse": 0.6, "flyaway": 0.2}[name]
            island = _strands_island(color, tip_color, w, ATLAS_HEIGHT, count, spread, rng,
                                     thick=(1, 3) if name != "flyaway" else (2, 4), shortest=SHORTEST[name])
            if cutoff is not None and name in KEEP_COVERAGE:
                rgba = np.asarray(island).copy()
                alpha = keep_coverage(rgba[..., 3] / 255.0, cutoff, *KEEP_COVERAGE[name],
                                      rng=np.random.default_rng([seed, x0]))
                rgba[..., 3] = np.round(255 * alpha).astype(np.uint8)
                island = Image.fromarray(rgba, "RGBA")
        atlas.paste(island, (x0, 0))
    return atlas


def _rows(color, tip_color, height):
    root, tip = np.asarray(color, np.float64), np.asarray(tip_color, np.float64)
    v = 1.0 - (np.arange(height) + 0.5) / height                       # per row, 1 at the top (tip)
    return root[None] + (tip - root)[None] * v[:, None] ** 1.5           # (H, 3) root colour held longer


def _cap_island(color, tip_color, width, height, rng):
    """Opaque-ish streaks along v in the root colour: alpha 0.55 .. 1."""
    from PIL import Image

    base = np.asarray(color, np.float64)
    x = np.arange(width)
    streak = np.zeros(width)
    for _ in range(40):  # soft vertical streaks of brightness and alpha
        c, s, a = rng.uniform(0, width), rng.uniform(1.0, 4.0), rng.uniform(0.3, 1.0)
        streak += a * np.exp(-0.5 * ((x - c) / s) ** 2)
    streak = streak / streak.max()
    wave = 0.5 + 0.5 * np.sin(np.arange(height)[:, None] / rng.uniform(40, 80) + x[None] * 0.3)
    shade = 0.8 + 0.35 * streak[None] * (0.7 + 0.3 * wave)
    rgb = np.clip(base[None, None] * shade[..., None], 0, 1)
    alpha = 0.55 + 0.45 * np.clip(streak[None] * (0.6 + 0.4 * wave), 0, 1)
    img = np.concatenate([rgb, alpha[..., None]], -1)
    return Image.fromarray((img * 255).round().astype(np.uint8), "RGBA")


def _strands_island(color, tip_color, width, height, strands, spread, rng, thick=(1, 3), shortest=0.55):
    """Thin wavy strands with alpha, root colour at the bottom to tip colour at the top, ragged tips (each
    strand ends between ``shortest`` and all of the island's height); transparent pixels keep their row's
    colour (no dark fringe when filtered)."""
    from PIL import Image, ImageDraw

    rows = _rows(color, tip_color, height)
    base = np.concatenate([rows, np.zeros((height, 1))], 1)
    img = Image.fromarray((np.repeat(base[:, None], width, 1) * 255).round().astype(np.uint8), "RGBA")
    draw = ImageDraw.Draw(img)
    step = 16                                                             # pixels per polyline piece
    ys = np.arange(height - 1, -step, -step).clip(0)
    for _ in range(int(strands)):
        # denser in the middle of the card, thin at its edges: a lock, not a flat sheet
        x0 = width * (0.5 + 0.42 * np.clip(rng.normal(0, spread), -1, 1))
        length = rng.uniform(shortest, 1.0) * height                      # ragged tips
        amp, period, phase = rng.uniform(0.5, 3.0), rng.uniform(150, 420), rng.uniform(0, 2 * np.pi)
        drift = rng.normal(0, 0.02) * width
        shade = rng.uniform(0.75, 1.2)
        t = int(rng.integers(*thick))
        pts = [(x0 + amp * np.sin(2 * np.pi * (height - y) / period + phase) + drift * (height - y) / height,
                float(y)) for y in ys if height - y <= length]
        for (xa, ya), (xb, yb) in zip(pts[:-1], pts[1:]):
            c = np.clip(rows[int(min(ya, height - 1))] * shade, 0, 1)
            draw.line([(xa, ya), (xb, yb)], fill=tuple(int(round(255 * x)) for x in c) + (255,), width=t)
    return img


def box_mips(alpha):
    """The box-filtered mip chain of an (H, W) array, as ``gl.generateMipmap`` builds it for a power-of-two
    texture (each level the mean of 2 x 2 texels of the one above): a list, level 0 (``alpha``) first, down
    to 1 x 1."""
    levels = [np.asarray(alpha, np.float64)]
    while max(levels[-1].shape) > 1:
        a = levels[-1]
        h, w = max(a.shape[0] // 2, 1), max(a.shape[1] // 2, 1)
        levels.append(a[:2 * h, :2 * w].reshape(h, a.shape[0] // h, w, a.shape[1] // w).mean((1, 3)))
    return levels


def mip_coverage(image, cutoff, levels=7):
    """{island: [share of its texels with alpha >= ``cutoff`` at mip level 0, 1, ... ``levels - 1``]} of an
    atlas (a Pillow RGBA image laid out as :data:`ISLAND_PIXELS`), its mips box-filtered (:func:`box_mips`).

    An alpha-tested island keeps its coverage when these stay near level 0's: the share of a card the
    alpha test keeps is the same seen near and far."""
    chain = box_mips(np.asarray(image)[..., 3] / 255.0)
    out = {}
    for name, (x0, x1) in ISLAND_PIXELS.items():
        cov = []
        for k, level in enumerate(chain[:levels]):
            s = 2 ** k
            island = level[:, x0 // s:max(x1 // s, x0 // s + 1)]
            cov.append(float((island >= cutoff).mean()))
        out[name] = cov
    return out


# Coverage kept across mip levels (issue 31: "alpha mip levels that fade distant cards into floating tufts").
# A viewer builds the mips of a glTF PNG itself (three.js: gl.generateMipmap, a 2 x 2 box filter per level;
# a PNG cannot carry its own chain), so the base level is baked so its box-filtered levels keep coverage,
# Castano's coverage-preserving scaling approximated in the base level: an alpha test only asks whether a
# texel's alpha is at or above the cutoff, so any value in [cutoff, 1] on a strand and in [0, cutoff)
# between strands draws the same full-size picture, and those values are what the mip averages are made of.
# Strands are lowered to ``1 - lower * (1 - cutoff)`` and gaps get ``gain`` x the strands' local density
# (a 3-pass box blur of radius ``radius`` px), times ``1 + depth * n(v)``, n a smooth random ramp along v
# (a knot every 64 rows), clipped below the cutoff: where strands are sparse, a coarse texel then passes
# in some rows and not others, about as many as at full size (without the ramp a sparse island's coarse
# texels all fail, or all pass). Per island (lower, radius, gain, depth), chosen by a grid search that
# minimised the mean relative change of coverage over levels 1 .. 6 at the cutoff 0.4 (:func:`mip_coverage`:
# sparse 0.195 at level 0, levels 1-6 0.29 0.26 0.16 0.14 0.06 0 -> 0.17 0.16 0.17 0.17 0.13 0; flyaway
# 0.026, then 0.04 0.04 0 0 0 0 -> 0.02 0.02 0.03 0.03 0.04 0).
# The dense clumps are left as drawn: their coverage only grows at coarse levels (0.41 -> 0.41 .. 0.53;
# with SHORTEST 0.85, 0.48 -> 0.47 .. 0.60), it never fades. Thinned to their level-0 share too ((0.5, 1, 0.25, 0) for clump, (0.5, 8, 0.25, 0) for
# clump2 held levels 1-6 within 0.38 .. 0.45), the main layer hid less scalp from afar: show-through of
# the 8 MakeHuman styles 0.67 -> 0.89 % at 512 x 512 and 0.77 -> 1.80 % (worst 2.65 %) at 64 x 64.
KEEP_COVERAGE = {"sparse": (0.9, 16, 1.0, 2.0), "flyaway": (0.9, 16, 4.0, 2.0)}


def keep_coverage(alpha, cutoff, lower, radius, gain, depth, rng):
    """(H, W) alpha in [0, 1] rewritten so an alpha test at ``cutoff`` keeps the same texels at full size
    and about their share at each box-filtered mip level (see :data:`KEEP_COVERAGE`).

    alpha : (H, W) float, the island's alpha (strands = texels >= cutoff); rng : numpy Generator (the ramp)
    Returns (H, W) float: strands in [cutoff, 1], gaps in [0, cutoff - 1.5 / 255] (still below the cutoff
    after 8-bit rounding).
    """
    a = np.asarray(alpha, np.float64)
    strands = a >= cutoff
    density = _blur(strands.astype(np.float64), int(radius))
    knots = rng.uniform(-1.0, 1.0, a.shape[0] // 64 + 2)
    ramp = np.interp(np.arange(a.shape[0]) / 64.0, np.arange(len(knots)), knots)[:, None]
    gaps = np.clip(gain * density * (1.0 + depth * ramp), 0.0, cutoff - 1.5 / 255)
    return np.where(strands, 1.0 - lower * (1.0 - cutoff), gaps)


def _blur(a, radius, passes=3):
    """(H, W) mean over (2 radius + 1)-wide boxes along both axes, ``passes`` times (~ a Gaussian), edges held."""
    out = np.asarray(a, np.float64)
    width = 2 * radius + 1
    for axis in (0, 1):
        for _ in range(passes):
            pad = [(radius, radius) if k == axis else (0, 0) for k in (0, 1)]
            c = np.cumsum(np.pad(out, pad, mode="edge"), axis=axis)
            c = np.concatenate([np.zeros_like(np.take(c, [0], axis=axis)), c], axis=axis)
            n = out.shape[axis]
            out = (np.take(c, np.arange(width, n + width), axis=axis) - np.take(c, np.arange(n), axis=axis)) / width
    return out
