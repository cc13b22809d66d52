"""The compiled twins of the card builder (artcg.geometry.cards_jit, children_jit, cap_jit) make what the
numpy path makes: the same cards to float32 rounding, the same children, the same cap.

Each case runs a function twice, with ``ARTCG_NO_JIT`` set (the numpy path, the reference and what the
Blender add-on runs) and without (compiled), on strands that reach every branch: roots heading straight
out of the scalp (sides carried along), hairpins and tight curls (pinched and narrowed quads, perceptron
normals), collapsed tails, strands too short to be hair, and a head far from the origin.
"""

import numpy as np
import pytest

from conftest import small_decoder

pytest.importorskip("numba", reason="numba is not installed (pip install -e '.[fast]'): the compiled twins "
                                    "are not built and the numpy path is the only one")

from artcg.geometry import jit  # noqa: E402
from artcg.geometry.cap import cap_alpha, cap_cards, cap_grid  # noqa: E402
from artcg.geometry.cards import hair_cards, resample_arclength  # noqa: E402
from artcg.geometry.children import PARTING, blend_children, has_hair, scalp_triangles  # noqa: E402
from artcg.geometry.material import ISLANDS  # noqa: E402
from artcg.geometry.scalp import Scalp  # noqa: E402

CENTER = np.array([3.0, 150.0, -2.0])  # a head far from the origin: float32 vertices round at ~1e-5
RADIUS = 9.0
FIELDS = ("vertices", "quads", "uv", "normals", "strand", "width", "colors", "tangents")


def both(monkeypatch, f):
    """(numpy result, compiled result) of f()."""
    monkeypatch.setenv("ARTCG_NO_JIT", "1")
    assert jit.compiled("cards_jit") is None
    reference = f()
    monkeypatch.delenv("ARTCG_NO_JIT")
    assert jit.compiled("cards_jit") is not None
    return reference, f()


def kinds_of_strands(rng, count=240, points=10):
    """(count, points, 3) strands on the scalp sphere of every kind the builder branches on."""
    polar = rng.uniform(0.0, 1.9, count)
    azimuth = rng.uniform(-np.pi, np.pi, count)
    d = np.stack([np.sin(polar) * np.sin(azimuth), np.cos(polar), np.sin(polar) * np.cos(azimuth)], 1)
    t = np.linspace(0.0, 1.0, points)[:, None]
    out = np.empty((count, points, 3))
    for n in range(count):
        root = CENTER + RADIUS * d[n]
        kind = n % 8
        length = RADIUS * rng.uniform(0.3, 2.5)
        side = np.cross(d[n], [0.3, 1.0, 0.2])
        side /= np.linalg.norm(side)
        down = np.array([0.0, -1.0, 0.0])
        if kind == 0:    # draped: out, then down
            p = root + length * (0.3 * t * d[n] + t ** 2 * down)
        elif kind == 1:  # nearly straight out of the scalp: little scalp side, carried along (exactly radial
            # would be a tie: such a card faces either way, as rounding has it, in either path)
            p = root + length * t * (d[n] + 0.1 * side)
        elif kind == 2:  # a hairpin: out and back along itself
            p = root + length * (np.minimum(t, 1.0 - t) * d[n] + 0.02 * t * side)
        elif kind == 3:  # a tight curl
            a = 6 * np.pi * t
            p = root + 0.2 * RADIUS * (np.cos(a) * side + np.sin(a) * np.cross(d[n], side)) + length * t * down
        elif kind == 4:  # collapsed tail: the last points on one spot
            p = root + length * np.minimum(t, 0.4) * (d[n] + down)
        elif kind == 5:  # too short to be hair
            p = root + 0.01 * RADIUS * t * d[n]
        elif kind == 6:  # a zigzag: quads that fold
            p = root + length * (t * down + 0.15 * ((np.arange(points) % 2)[:, None] - 0.5) * side)
        else:            # random walk
            p = root + np.cumsum(rng.normal(0, 0.15 * RADIUS, (points, 3)), 0) * (t > 0)
        out[n] = p
    return out


def assert_same_cards(a, b, radius=RADIUS):
    for f in FIELDS:
        x, y = getattr(a, f), getattr(b, f)
        if x is None or y is None:
            assert x is None and y is None, f
            continue
        assert x.shape == y.shape, (f, x.shape, y.shape)
        if f in ("quads", "strand") or x.size == 0:
            assert np.array_equal(x, y), f
            continue
        # normals and tangents are unit vectors; the rest mesh units or [0, 1]
        limit = 2e-3 if f in ("normals", "tangents") else (2e-5 * radius if f in ("vertices", "width") else 1e-5)
        diff = np.abs(np.asarray(x, np.float64) - y)
        assert diff.max() <= limit, (f, diff.max(), np.unravel_index(np.argmax(diff), diff.shape))


@pytest.mark.parametrize("options", [
    {},
    {"crossed": True, "profile": "quadratic", "root_width": 0.3},
    {"segments": 4, "v_scale": "longest", "profile": "constant", "root_shade": None},
    {"per_strand": True, "root_shade": 0.4, "tip": 0.1},
])
def test_compiled_cards_are_the_numpy_cards(monkeypatch, options):
    rng = np.random.default_rng(7)
    s = kinds_of_strands(rng)
    kw = {k: v for k, v in options.items() if k != "per_strand"}
    kw.setdefault("root_shade", 0.5)
    if options.get("per_strand"):
        kw["width"] = rng.uniform(0.05, 0.4, len(s))
        kw["shade"] = rng.uniform(0.5, 1.0, len(s))
        kw["island"] = np.asarray(list(ISLANDS.values()))[rng.integers(len(ISLANDS), size=len(s))]
    else:
        kw.setdefault("width", 0.3)
        kw["island"] = ISLANDS["clump"]
    a, b = both(monkeypatch, lambda: hair_cards(s, CENTER, RADIUS, **kw))
    assert_same_cards(a, b)
    # the cases reach the fold repair: some widths are pinched to 0, and some cards are left out as too short
    assert (a.width == 0).any() and len(np.unique(a.strand)) < len(s)


def test_compiled_cards_of_no_hair_are_empty_like_the_numpy_ones(monkeypatch):
    s = np.repeat(CENTER[None, None], 5, 0).repeat(6, 1) + [0.0, RADIUS, 0.0]
    a, b = both(monkeypatch, lambda: hair_cards(s, CENTER, RADIUS, root_shade=0.5))
    assert len(a.quads) == 0 and b.colors is None and b.width.shape == a.width.shape == (0, 6)


def test_compiled_children_resampling_and_hair_test_are_the_numpy_ones(monkeypatch):
    rng = np.random.default_rng(3)
    g = kinds_of_strands(rng, 120)
    tri = scalp_triangles(g[:, 0], CENTER)
    nb = tri[rng.integers(len(tri), size=300)]
    w = rng.dirichlet(np.ones(3), 300)
    # the partings are reached: guides that lend fully, partly (fading) and not at all
    shape = g - g[:, :1]
    apart = np.linalg.norm(shape[nb] - shape[nb[np.arange(300), w.argmax(1)]][:, None], axis=-1).max(-1) / RADIUS
    assert all(((apart > lo) & (apart < hi)).sum() > 20 for lo, hi in
               ((1e-9, PARTING[0]), (PARTING[0], PARTING[1]), (PARTING[1], np.inf)))
    for clump in (0.0, 0.6, rng.uniform(0, 1, 300)):
        for parameter in (True, False):
            a, b = both(monkeypatch, lambda: blend_children(g, CENTER, RADIUS, nb, w, clump, parameter))
            assert np.array_equal(a[1], b[1])
            assert np.abs(a[0] - b[0]).max() <= 1e-9 * RADIUS
            assert (a[2] is None and b[2] is None) or np.abs(a[2] - b[2]).max() <= 1e-9
    for k, length in ((10, 1.0), (5, 0.6), (17, 0.25)):
        a, b = both(monkeypatch, lambda: resample_arclength(g, k, length))
        assert a.shape == b.shape == (len(g), k, 3) and np.abs(a - b).max() <= 1e-9 * RADIUS
    a, b = both(monkeypatch, lambda: has_hair(g, RADIUS, 0.08))
    assert np.array_equal(a, b) and a.any() and not a.all()


@pytest.mark.parametrize("coarse", [1, 3])
def test_compiled_cap_is_the_numpy_cap(monkeypatch, coarse):
    rng = np.random.default_rng(5)
    s = kinds_of_strands(rng, 342)
    real = (s[:, 0, 0] > CENTER[0]) & (rng.random(len(s)) < 0.8)  # hair on one side: a cap with an edge
    grid = cap_grid(Scalp(CENTER, RADIUS), 0.02, coarse)
    a, b = both(monkeypatch, lambda: cap_alpha(grid, s, CENTER, real))
    assert np.array_equal(a, b) and 0 < a.mean() < 1
    a, b = both(monkeypatch, lambda: cap_cards(grid, a, ISLANDS["cap"]))
    assert_same_cards(a, b)
    assert 0 < len(a.quads) < len(grid.quads)


def test_the_generator_makes_the_same_cards_both_ways(monkeypatch, tmp_path_factory):
    """Every level of detail of a trained model's hair, layers, children and cap, at training and other latents."""
    from artcg.runtime.generator import Generator

    run, _, _ = small_decoder(tmp_path_factory, 6, 2)
    gen = Generator.from_file(run / "decoder.onnx")
    z = gen.decoder.training_latent
    latents = np.concatenate([z[:3], np.random.default_rng(0).uniform(z.min(0), z.max(0), (3, z.shape[1]))])
    strands = [gen.strands(x, min_likelihood=0.0).strands for x in latents]
    radius = gen.scalp.radius
    for lod in range(gen.lods):
        for s in strands:
            a, b = both(monkeypatch, lambda: gen.card_mesh(s, lod))
            assert_same_cards(a, b, radius)
            assert (a.strand < 0).any() and len(a.quads) > len(s)  # the cap and the children are in it
