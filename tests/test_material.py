"""The card atlas's alpha across mip levels (artcg.geometry.material: keep_coverage, box_mips, mip_coverage).

A viewer builds a glTF PNG's mips itself with a box filter; the MASK atlas's islands that would fade (sparse
strands, flyaways) are baked so an alpha test at the cutoff keeps about their full-size share at every level.
What the GPU makes of it is in tests/test_showthrough.py (browser)."""

import dataclasses

import numpy as np
import pytest

from artcg.geometry.material import (ISLAND_PIXELS, KEEP_COVERAGE, HairMaterial, box_mips, hair_texture,
                                     keep_coverage, mip_coverage)

MASK = HairMaterial((0.23, 0.15, 0.1), (0.55, 0.42, 0.28), "MASK", 0.4)


def relative_change(coverage, levels=range(1, 5)):
    """Worst |coverage at a level - at level 0| / level 0 over ``levels``."""
    return max(abs(coverage[k] - coverage[0]) / coverage[0] for k in levels)


def test_box_mips_average_two_by_two():
    a = np.arange(16.0).reshape(4, 4)
    chain = box_mips(a)
    assert [c.shape for c in chain] == [(4, 4), (2, 2), (1, 1)]
    np.testing.assert_allclose(chain[1], [[2.5, 4.5], [10.5, 12.5]])
    assert chain[2][0, 0] == pytest.approx(a.mean())


def test_the_same_texels_pass_the_alpha_test_at_full_size():
    raw = np.asarray(hair_texture(MASK.color, MASK.tip_color))
    baked = np.asarray(MASK.texture)
    np.testing.assert_array_equal(raw[..., :3], baked[..., :3])  # colours untouched
    # three.js discards alpha < cutoff on the 8-bit value / 255
    np.testing.assert_array_equal(baked[..., 3] / 255.0 >= MASK.alpha_cutoff, raw[..., 3] / 255.0 >= MASK.alpha_cutoff)
    x0, x1 = ISLAND_PIXELS["sparse"]
    gaps = baked[:, x0:x1, 3][raw[:, x0:x1, 3] == 0]
    assert gaps.max() < 0.4 * 255 and gaps.mean() > 5  # gaps carry alpha below the cutoff


def test_strand_islands_keep_their_coverage_across_mip_levels():
    raw = mip_coverage(hair_texture(MASK.color, MASK.tip_color), MASK.alpha_cutoff)
    baked = mip_coverage(MASK.texture, MASK.alpha_cutoff)
    assert raw["cap"] == baked["cap"] == [1.0] * 7
    for island in ("clump", "clump2", "sparse", "flyaway"):
        assert raw[island][0] == pytest.approx(baked[island][0])
        # no island fades at levels 1-5 (measured, baked: clumps >= 1.1 x level 0, sparse >= 0.64, flyaway >= 0.77)
        assert min(baked[island][1:6]) > 0.6 * baked[island][0], (island, baked[island])
    # the clumps never fade, so they are left as drawn (their coverage grows at coarse levels: 0.48 -> 0.60)
    assert raw["clump"] == baked["clump"] and raw["clump2"] == baked["clump2"]
    # sparse strands: unbaked 0.195 -> 0.29 .. 0.06 at levels 1-5 (worst change 0.68 of level 0), baked within 0.36
    assert relative_change(baked["sparse"], range(1, 6)) < 0.4 < 0.6 < relative_change(raw["sparse"], range(1, 6))
    # the flyaway (2 or 3 hairs): unbaked it is gone from level 3 on; baked it stays within a half of level 0
    assert raw["flyaway"][3] == 0.0
    assert all(0.5 * baked["flyaway"][0] < c < 2.0 * baked["flyaway"][0] for c in baked["flyaway"][1:6])


def test_blend_atlas_is_not_baked_and_the_bake_is_deterministic():
    blend = dataclasses.replace(MASK, alpha_mode="BLEND")
    alpha = np.asarray(blend.texture)[..., 3]
    for island in ("clump", "sparse", "flyaway"):
        x0, x1 = ISLAND_PIXELS[island]
        assert set(np.unique(alpha[:, x0:x1])) == {0, 255}  # blended gaps would show as haze
    a = np.asarray(MASK.texture)
    hair_texture.cache_clear()
    np.testing.assert_array_equal(np.asarray(MASK.texture), a)


def test_keep_coverage_bounds():
    rng = np.random.default_rng(0)
    alpha = (rng.uniform(size=(128, 32)) > 0.8).astype(float)
    out = keep_coverage(alpha, 0.4, *KEEP_COVERAGE["sparse"], rng=np.random.default_rng(1))
    strands = alpha >= 0.4
    assert np.all(out[strands] >= 0.4) and np.all(out[strands] <= 1.0)
    assert np.all(out[~strands] >= 0.0) and np.all(np.round(255 * out[~strands]) < 0.4 * 255)
