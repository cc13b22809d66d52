"""Plausibility of the whole map (artcg/model/plausibility.py, benchmarks/plausibility.py): each definition of
../shared/fidelity.md on tiny hand-made strands, and the measure on a small model's ONNX decoder, bounded
(no overshoot) and with its bounds removed (overshoot seen: a change that drops the bound fails here)."""

import copy
import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from artcg.model import plausibility as pl
from conftest import ROOT, small_decoder

R = 1.0  # scalp radius of the hand-made cases


def strand(*points):
    return np.asarray(points, np.float64)


# ---------------------------------------------------------------- definitions


def test_length_is_the_sum_of_segment_lengths_and_rise_the_highest_point_above_the_root():
    s = strand((0, 0, 0), (3, 4, 0), (3, 4, 12))
    assert pl.strand_lengths(s) == pytest.approx(17.0)
    assert pl.strand_rises(s) == pytest.approx(4.0)
    up_then_down = strand((0, 1, 0), (0, 1.5, 0), (0, -2, 0))
    assert pl.strand_rises(up_then_down) == pytest.approx(0.5)       # its highest point, not its tip
    hanging = strand((0, 1, 0), (0, 0, 0), (0, -1, 0))
    assert pl.strand_rises(hanging) == 0.0                            # the root itself: never below 0
    batch = np.stack([s, up_then_down])[None]                         # (1, 2, P, 3)
    assert pl.strand_lengths(batch).shape == (1, 2)


def test_a_real_strand_has_a_length_above_rounding():
    s = np.stack([strand((0, 0, 0), (0, 0, 0), (0, 0, 0)), strand((0, 0, 0), (0, 0, 1e-6), (0, 0, 2e-6)),
                  strand((0, 0, 0), (0, 0, 0.01), (0, 0, 0.02))])
    assert pl.real_strands(s, R).tolist() == [False, False, True]


def grid_roots(n=5, spacing=1.0):
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    return np.stack([i.ravel() * spacing, j.ravel() * spacing, np.zeros(n * n)], 1)


def test_a_neighbourhood_is_the_root_and_its_8_nearest():
    roots = grid_roots()
    near = pl.neighbourhoods(roots)
    centre = 12                                                       # (2, 2) of the 5 x 5 grid
    assert near[centre, 0] == centre
    assert sorted(set(near[centre].tolist())) == [6, 7, 8, 11, 12, 13, 16, 17, 18]   # rows padded with the root
    corner = near[0]                                                  # 0, 1, 1, 1.41, 2, 2, 2.24, 2.24, 2.83 away
    assert corner[0] == 0 and sorted(set(corner.tolist())) == [0, 1, 2, 5, 6, 7, 10, 11, 12]


def test_roots_tied_with_the_8th_nearest_all_belong_to_the_neighbourhood():
    """A ring: the root's 8 nearest are 4 each side, and the 9th-and-10th are a tie (one each side)."""
    a = np.linspace(0, 2 * np.pi, 24, endpoint=False)
    ring = np.stack([np.cos(a), np.zeros_like(a), np.sin(a)], 1)
    near = pl.neighbourhoods(ring)
    assert sorted(set(near[0].tolist())) == [0, 1, 2, 3, 4, 20, 21, 22, 23]  # 8 nearest, no tie at the 8th
    # two roots at the same distance beyond 3 nearest: with k = 4 both are in
    near4 = pl.neighbourhoods(ring, neighbours=4)
    assert sorted(set(near4[0].tolist())) == [0, 1, 2, 22, 23]
    # rounding of the roots (the decoder's float32 metadata) does not change the neighbourhood
    noisy = pl.neighbourhoods(ring.astype(np.float32).astype(np.float64) + 1e-9, neighbours=4)
    assert [sorted(set(r)) for r in noisy.tolist()] == [sorted(set(r)) for r in near4.tolist()]


def test_densify_gives_4_points_per_segment_and_the_tip():
    s = strand((0, 0, 0), (4, 0, 0), (4, 8, 0))
    d = pl.densify(s)
    assert d.shape == (9, 3)
    np.testing.assert_allclose(d[:, 0], [0, 1, 2, 3, 4, 4, 4, 4, 4])
    np.testing.assert_allclose(d[:, 1], [0, 0, 0, 0, 0, 2, 4, 6, 8])


def test_world_blend_is_the_straight_mix_of_points():
    a, b = strand((0, 0, 0), (1, 0, 0)), strand((0, 0, 0), (0, 2, 0))
    np.testing.assert_allclose(pl.world_blend(a, b, 0.25), [(0, 0, 0), (0.75, 0.5, 0)])


def test_slerp_blend_turns_each_segment_and_blends_its_length():
    a, b = strand((0, 0, 0), (1, 0, 0)), strand((0, 0, 0), (0, 2, 0))
    half = pl.slerp_blend(a, b, 0.5)
    np.testing.assert_allclose(half[1], [1.5 / math.sqrt(2), 1.5 / math.sqrt(2), 0], atol=1e-12)
    third = pl.slerp_blend(a, b, 1 / 3)  # 30 degrees from a, length 4/3
    np.testing.assert_allclose(third[1], [4 / 3 * math.cos(math.pi / 6), 4 / 3 * math.sin(math.pi / 6), 0], atol=1e-12)
    # segment by segment, from the blended first point
    a2 = strand((1, 0, 0), (2, 0, 0), (2, 1, 0))
    b2 = strand((3, 0, 0), (4, 0, 0), (4, -1, 0))
    mid = pl.slerp_blend(a2, b2, 0.5)
    np.testing.assert_allclose(mid[0], [2, 0, 0])
    np.testing.assert_allclose(mid[1], [3, 0, 0])
    assert np.linalg.norm(mid[2] - mid[1]) == pytest.approx(1.0)     # +y and -y: turned about a perpendicular
    assert abs(mid[2, 1] - mid[1, 1]) < 1e-9
    # ends: w = 0 and 1 give the strands themselves
    np.testing.assert_allclose(pl.slerp_blend(a2, b2, 0.0), a2, atol=1e-12)
    np.testing.assert_allclose(pl.slerp_blend(a2, b2, 1.0), b2, atol=1e-12)


def test_a_zero_length_segment_takes_the_other_strands_direction():
    a, b = strand((0, 0, 0), (0, 0, 0)), strand((0, 0, 0), (0, 0, 2))
    np.testing.assert_allclose(pl.slerp_blend(a, b, 0.25)[1], [0, 0, 0.5])


def test_pair_blends_are_every_pair_at_three_weights_both_ways():
    s = np.stack([strand((0, 0, 0), (0, -1, 0)), strand((0, 0, 0), (1, 0, 0)), strand((0, 0, 0), (0, 0, 1))])
    blends = pl.pair_blends(s)
    assert blends.shape == (3 * 3 * 2, 2, 3)
    assert len(pl.pair_blends(s[:1])) == 0


def reference_on(roots, per_root):
    """A Reference whose strands (n, S, P, 3) are per_root[s] (list of n strands) at each root."""
    return pl.Reference(np.stack([np.stack(list(col)) for col in zip(*per_root)]), roots, R)


def line_roots(count=12, spacing=1.0):
    return np.stack([np.arange(count) * spacing, np.zeros(count), np.zeros(count)], 1)


def hanging(root, length, points=5):
    t = np.linspace(0, 1, points)[:, None]
    return root + t * np.array([0.0, -length, 0.0])


def rising(root, height, points=5):
    t = np.linspace(0, 1, points)[:, None]
    return root + t * np.array([0.0, height, 0.0])


def test_overshoot_is_longer_or_higher_than_the_neighbourhood_by_more_than_a_tenth_of_r():
    roots = line_roots(20)
    # two styles: every root hangs 1 r; root 6 has a strand rising 0.5 r in style b
    per_root = [[hanging(x, 1.0), hanging(x, 1.0)] for x in roots]
    per_root[6][1] = rising(roots[6], 0.5)
    ref = reference_on(roots, per_root)
    assert ref.longest[0] == pytest.approx(1.0) and ref.highest[6] == pytest.approx(0.5)
    assert ref.highest[2] == pytest.approx(0.5) and ref.highest[15] == 0.0    # root 6 is among root 2's 8 nearest
    cases = np.stack([np.stack([hanging(x, 1.0) for x in roots])] * 5)
    cases[0, 0] = hanging(roots[0], 1.09)      # within 0.1 r: fine
    cases[1, 0] = hanging(roots[0], 1.11)      # longer by more than 0.1 r
    cases[2, 15] = rising(roots[15], 0.11)     # no real strand of its neighbourhood (roots 11-19) rises
    cases[3, 6] = rising(roots[6], 0.59)       # within 0.1 r of the highest
    cases[4, 6] = rising(roots[6], 0.61)
    cases[4, 11] = roots[11]                   # collapsed: never overshoots
    real, over, long_by, high_by = pl.overshoot(cases, ref)
    assert over.sum(1).tolist() == [0, 1, 1, 0, 1]
    assert over[1, 0] and over[2, 15] and over[4, 6]
    assert not real[4, 11] and long_by[4, 11] == -np.inf
    assert long_by[1, 0] == pytest.approx(0.11) and high_by[4, 6] == pytest.approx(0.11)


def test_a_neighbourhood_without_real_training_strands_bounds_by_zero():
    roots = line_roots()
    per_root = [[hanging(x, 1.0)] for x in roots]
    for s in range(9):                                    # roots 0..8 bald: root 0's neighbourhood has no hair
        per_root[s] = [np.repeat(roots[s][None], 5, 0)]
    ref = reference_on(roots, per_root)
    assert ref.longest[0] == 0.0
    case = np.stack([hanging(x, 0.05) for x in roots])[None]
    case[0, 0] = hanging(roots[0], 0.11)
    assert pl.overshoot(case, ref)[1][0].tolist() == [True] + [False] * 11
    out, _ = pl.out_of_envelope(case, ref)
    assert out[0, 0] and out[0, 1]                        # an empty envelope: every real strand is out of it


def test_the_envelope_holds_the_neighbourhoods_strands_and_the_roots_own_blends():
    roots = line_roots(spacing=0.05)          # roots close together: the neighbours' strands are near
    hang = [hanging(x, 2.0) for x in roots]
    side = [x + np.linspace(0, 1, 5)[:, None] * np.array([0.0, 0.0, 2.0]) for x in roots]  # straight out along +z
    per_root = [[h, s] for h, s in zip(hang, side)]
    ref = reference_on(roots, per_root)
    s = 5
    # the world and slerp blends of the root's own two strands are in its envelope
    for w in pl.BLEND_WEIGHTS:
        for blend in (pl.world_blend(hang[s], side[s], w), pl.slerp_blend(hang[s], side[s], w)):
            case = np.stack(hang)[None].copy()
            case[0, s] = blend
            out, margin = pl.out_of_envelope(case, ref)
            assert not out[0, s], (w, margin[0, s])
    # a strand pointing where no training strand goes (up, 2 r) is out
    case = np.stack(hang)[None].copy()
    case[0, s] = rising(roots[s], 2.0)
    assert pl.out_of_envelope(case, ref)[0][0, s]
    # the tolerance: max(0.2 r, 0.25 x length). A short strand 0.15 r off is in, 0.3 r off is out ...
    short = [hanging(x, 0.4) for x in roots]
    ref_short = reference_on(roots, [[h] for h in short])
    case = np.stack([np.stack(short)] * 2)
    case[0, s] = short[s] + [0.0, 0.0, 0.15] * (np.arange(5) > 0)[:, None]
    case[1, s] = short[s] + [0.0, 0.0, 0.3] * (np.arange(5) > 0)[:, None]
    assert pl.out_of_envelope(case, ref_short)[0][:, s].tolist() == [False, True]
    # ... while a 2 r strand may stray 0.45 r (0.25 x its length is 0.5 r)
    long_ = [hanging(x, 2.0) for x in roots]
    ref_long = reference_on(roots, [[h] for h in long_])
    case = np.stack([np.stack(long_)] * 2)
    tip = np.linspace(0, 1, 5)[:, None] ** 2
    case[0, s] = long_[s] + tip * [0.0, 0.0, 0.45]
    case[1, s] = long_[s] + tip * [0.0, 0.0, 0.7]
    assert pl.out_of_envelope(case, ref_long)[0][:, s].tolist() == [False, True]


def test_blends_of_a_neighbours_strands_are_not_in_the_envelope():
    """Only pairs at the root itself are blended: a blend of two strands of a neighbouring root is out
    when nothing at the root comes near it."""
    roots = line_roots(spacing=0.05)
    up = [x + np.linspace(0, 1, 5)[:, None] * np.array([0.0, 0.0, 3.0]) for x in roots]     # along +z
    down = [x + np.linspace(0, 1, 5)[:, None] * np.array([0.0, 0.0, -3.0]) for x in roots]  # along -z
    per_root = [[u, u] for u in up]
    per_root[6] = [up[6], down[6]]            # only root 6 (in root 5's neighbourhood) has both
    ref = reference_on(roots, per_root)
    half = pl.slerp_blend(up[6], down[6], 0.5) - roots[6] + roots[5]   # root 6's blend moved to root 5
    case = np.stack(up)[None].copy()
    case[0, 5] = half
    case[0, 6] = pl.slerp_blend(up[6], down[6], 0.5)
    out, _ = pl.out_of_envelope(case, ref)
    assert out[0, 5] and not out[0, 6]


def test_summary_figures_per_cell():
    per = {"real": np.array([10, 10, 10, 0]), "overshoot": np.array([0, 2, 0, 0]),
           "overshoot_length": np.array([0, 1, 0, 0]), "overshoot_rise": np.array([0, 1, 0, 0]),
           "out_of_envelope": np.array([0, 1, 3, 0]), "worst_length_excess": np.array([0.0, 0.2, 0.0, -np.inf]),
           "worst_rise_excess": np.zeros(4), "worst_envelope_margin": np.zeros(4),
           "likelihood": np.array([0.9, 0.95, 0.1, 0.5])}
    s = pl.summary(per, "grid")
    assert s["grid_cells_overshoot"] == 0.25
    assert s["grid_cells_overshoot_high_likelihood"] == 0.5          # 1 of the 2 cells with likelihood >= 0.8
    assert s["grid_strands_overshoot"] == pytest.approx(2 / 30)
    assert s["grid_envelope_mean"] == pytest.approx((0 + 0.1 + 0.3) / 3)  # the cell without a real strand left out
    assert s["grid_envelope_p90"] == pytest.approx(np.percentile([0, 0.1, 0.3], 90))


def test_line_latents_are_every_pair_at_a_quarter_half_and_three_quarters():
    X = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, 8.0]])
    z, rows = pl.line_latents(X)
    assert z.shape == (9, 2)
    np.testing.assert_allclose(z[:3], [[1, 0], [2, 0], [3, 0]])
    np.testing.assert_allclose(z[-1], [0 + 0.75 * 0 + 0.25 * 4, 0.75 * 8])
    assert rows[-1].tolist() == [1, 2, 0.75]


# ---------------------------------------------------------------- a model's decoder


def unbounded(model, convex=False, rise=False):
    """The model with its bounds removed: the GP mean's affine weights (``convex=False``) and no rise bound."""
    rep = copy.copy(model.representation)
    out = dataclasses.replace(model, posterior=model.posterior if convex else
                              type(model.posterior)(model.gplvm, convex=False), representation=rep)
    if not rise:
        out.representation.rise_max = None
    out._features_to_strands = out.representation.decoder()
    return out


@pytest.fixture(scope="module")
def decoders(tmp_path_factory):
    """(bounded decoder.onnx of the small synthetic run, the same model exported without its bounds)."""
    from artcg.model.export import export

    run, model, _ = small_decoder(tmp_path_factory, 6, 2)
    free = tmp_path_factory.mktemp("unbounded") / "decoder.onnx"
    export(unbounded(model), free, manifold_png=False)
    return run / "decoder.onnx", free


def test_the_bounded_decoder_has_no_overshooting_strand(decoders):
    from artcg.runtime.decoder import Runtime

    s = pl.map_plausibility(Runtime(decoders[0]))["summary"]
    assert s["grid_cells_overshoot"] == 0.0 and s["grid_strands_overshoot"] == 0.0, s
    assert s["blends_strands_overshoot"] == 0.0 and s["beyond_cells_overshoot"] == 0.0, s
    assert s["training_strands_overshoot"] == 0.0 and s["training_envelope_mean"] == 0.0, s
    assert s["grid_envelope_mean"] <= 0.005 and s["grid_envelope_p90"] <= 0.01, s


def test_the_measure_sees_the_overshoot_of_the_unbounded_decoder(decoders):
    """Without the convex weights and the rise bound the same model overshoots on the grid: what a change
    that removed the bound would bring back (test_the_bounded_decoder_has_no_overshooting_strand fails)."""
    from artcg.runtime.decoder import Runtime

    s = pl.map_plausibility(Runtime(decoders[1]))["summary"]
    assert s["grid_cells_overshoot"] >= 0.05 and s["grid_strands_overshoot"] > 0.0, s
    assert s["training_strands_overshoot"] == 0.0, s   # the training styles themselves stay their own reference


@pytest.fixture(scope="module")
def makehuman_model(makehuman_dataset, tmp_path_factory):
    """The 8 MakeHuman styles trained as train.py does (default config), and the measure of its decoder."""
    from artcg.config import load_config
    from artcg.model.export import export
    from artcg.model.training import train_model
    from artcg.runtime.decoder import Runtime

    ds = makehuman_dataset
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, load_config())
    path = tmp_path_factory.mktemp("makehuman") / "decoder.onnx"
    export(model, path, manifold_png=False)
    return model, pl.map_plausibility(Runtime(path), beyond=None)["summary"]


@pytest.mark.makehuman
def test_the_makehuman_map_stays_inside_the_training_styles(makehuman_model):
    s = makehuman_model[1]
    assert s["grid_cells_overshoot"] == 0.0 and s["blends_strands_overshoot"] == 0.0, s
    assert s["grid_envelope_mean"] <= 0.005, s   # measured 0.0035 (90th percentile 0.0117)


@pytest.mark.makehuman
@pytest.mark.parametrize("removed", ["convex weights", "rise bound"])
def test_each_bound_matters_on_makehuman(makehuman_model, tmp_path, removed):
    """On the 8 MakeHuman styles either bound alone leaves overshooting strands on the grid (measured:
    without the convex weights 1.6 % of cells, by length, without the rise bound 2 %, by rise); with both, none."""
    from artcg.model.export import export
    from artcg.runtime.decoder import Runtime

    variant = unbounded(makehuman_model[0], convex=removed != "convex weights", rise=removed != "rise bound")
    export(variant, tmp_path / "variant.onnx", manifold_png=False)
    s = pl.map_plausibility(Runtime(tmp_path / "variant.onnx"), beyond=None)["summary"]
    assert s["grid_cells_overshoot"] > 0.0, s


def test_the_benchmark_prints_writes_and_draws(decoders, tmp_path):
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, os.path.join(ROOT, "benchmarks", "plausibility.py"), str(decoders[0]),
                          "--grid", "6", "--thumb", "24", "--out", str(out)],
                         capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    last = res.stdout.strip().splitlines()[-1]
    assert last.startswith("plausibility: grid_cells_overshoot=0 "), last
    figures = dict(kv.split("=") for kv in last.split(": ", 1)[1].split())
    assert float(figures["blends_strands_overshoot"]) == 0.0
    report = json.loads((out / "plausibility.json").read_text())
    assert report["summary"]["grid"] == 6 and len(report["points"]["grid"]) == 36
    assert len(report["points"]["blends"]) == 15 * 3 and report["points"]["blends"][0]["t"] == 0.25
    for name in ("grid", "beyond", "training"):
        assert (out / f"plausibility_{name}.png").stat().st_size > 1000
