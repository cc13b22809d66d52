"""artcg.geometry.render draws cards with the opacity a viewer gives them (card_opacity): the base cap's
COLOR_0 alpha times its texture, alpha-tested at the material's cutoff (MASK) or blended (BLEND)."""

import dataclasses

import numpy as np
import pytest

from artcg.geometry.cards import Cards
from artcg.geometry.material import ISLANDS, HairMaterial
from artcg.geometry.render import BACKGROUND, card_opacity, hair_layer, render_meshes

MASK = HairMaterial((0.2, 0.1, 0.05), (0.8, 0.6, 0.4), "MASK", 0.4)


def quads_in_a_row(alphas, strand, island):
    """One unit quad per alpha, side by side along x at z = 0, facing +Z; vertex alpha ``alphas[k]`` on
    quad k's corners; uv over ``island``; ``strand`` per quad (-1: the cap)."""
    v, q, uv, col = [], [], [], []
    u0, v0, u1, v1 = ISLANDS[island]
    for k, a in enumerate(alphas):
        v += [[2 * k, 0, 0], [2 * k + 1, 0, 0], [2 * k + 1, 1, 0], [2 * k, 1, 0]]
        uv += [[u0, v0], [u1, v0], [u1, v1], [u0, v1]]
        q.append([4 * k, 4 * k + 1, 4 * k + 2, 4 * k + 3])
        col += [[0.7, 0.7, 0.7, a]] * 4
    f = np.float32
    n = len(v)
    return Cards(np.array(v, f), np.array(q), np.array(uv, f), np.tile(np.array([[0, 0, 1]], f), (n, 1)),
                 np.full(len(q), strand), np.zeros((0, 2), f), np.array(col, f), None)


def cap_share(material, a):
    """The share of the atlas's cap island texels t with t * a >= cutoff, by brute force."""
    from artcg.geometry.material import ISLAND_PIXELS

    x0, x1 = ISLAND_PIXELS["cap"]
    t = np.asarray(material.texture)[:, x0:x1, 3] / 255.0
    return float((t * a >= material.alpha_cutoff).mean())


def test_cap_opacity_is_the_share_of_its_texture_that_passes_the_alpha_test():
    alphas = [1.0, 0.63, 0.2]  # 0.63: no texel sits exactly on cutoff / alpha
    op = card_opacity(quads_in_a_row(alphas, -1, "cap"), MASK)
    assert op.shape == (6,)
    for k, a in enumerate(alphas):
        assert op[2 * k] == op[2 * k + 1] == pytest.approx(cap_share(MASK, a), abs=1e-9)
    # the cap island's alpha is 0.55 .. 1: solid at full vertex alpha, gone at 0.2 (0.2 x 1 < 0.4), partial between
    assert op[0] == 1.0 and 0.05 < op[2] < 0.95 and op[4] == 0.0
    blend = card_opacity(quads_in_a_row(alphas, -1, "cap"), dataclasses.replace(MASK, alpha_mode="BLEND"))
    assert blend[4] == pytest.approx(0.2 * blend[0]) and 0.5 < blend[0] < 1.0


def test_strand_cards_fade_only_where_their_vertex_alpha_does():
    op = card_opacity(quads_in_a_row([1.0, 0.1], 3, "clump"), MASK)
    assert op[0] == op[1] == 1.0 and op[2] == op[3] == 0.0  # a full card's ribbon stays solid
    none = quads_in_a_row([1.0, 0.1], 3, "clump")
    none.colors = None
    assert np.all(card_opacity(none, MASK) == 1.0)  # no COLOR_0: as before, every triangle drawn


def test_pictures_show_the_head_through_a_fading_cap():
    cards = quads_in_a_row([1.0, 0.63, 0.2], -1, "cap")
    verts, faces, colours, closed = hair_layer("front", cards=cards, material=MASK)
    assert len(faces) == 4 and colours.shape == (4, 4)  # the transparent quad is left out

    def picture(wall_colour):
        """The cards over a wall behind them, so what shows through is plain."""
        wall = (np.array([[-1, -1, -1], [7, -1, -1], [7, 2, -1], [-1, 2, -1.0]]), np.array([[0, 1, 2], [0, 2, 3]]),
                wall_colour, False)
        return np.asarray(render_meshes("front", [wall, (verts, faces, colours, closed)], (-0.5, -2.0, 6.0), 120))

    red, blue = picture((255, 0, 0)), picture((0, 0, 255))
    px = lambda img, x, y: img[int(120 - (y + 2.0) * 20), int((x + 0.5) * 20)].astype(int)  # noqa: E731
    # the full-alpha cap quad hides the wall; the 0.63 one lets some through; the 0.2 one is not drawn
    assert np.array_equal(px(red, 0.5, 0.5), px(blue, 0.5, 0.5))
    partial = px(red, 2.5, 0.5) - px(blue, 2.5, 0.5)
    assert partial[0] > 20 and partial[2] < -20
    assert px(red, 4.5, 0.5)[0] > 150 and px(blue, 4.5, 0.5)[2] > 150 and px(red, 4.5, 0.5)[2] < 10
    assert tuple(red[0, 0]) == BACKGROUND
