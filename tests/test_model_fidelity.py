"""What makes a model reproduce its training styles and blend between them: representation,
bounded noise, the latent layout, segment-level scalp repair and the manifold window."""

import dataclasses
import itertools
import os

import numpy as np
import pytest
import torch

from artcg.config import load_config
from artcg.model.evaluate import point_distance
from artcg.model.manifold import Window, relevant_dims
from artcg.model.representation import Representation
from artcg.geometry.scalp import Scalp, root_directions
from artcg.geometry.scalp_repair import _segment_samples, push_outside
from artcg.model.training import mds_latent, train_model

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "configs", "small.toml")
C, R = np.array([0.0, 1.0, 0.0]), 1.0


def hanging_strands(side, length=1.5, P=8, S=None):
    """Strands at roots all over the upper sphere, each going out then falling to one ``side`` (+1/-1 x)."""
    d = root_directions([10, 100], 6, [-180, 180], 8)
    roots = C + R * d
    t = np.linspace(0, 1, P)[:, None]
    out = roots[:, None] + 0.3 * t * d[:, None] + length * t ** 2 * np.array([0.3 * side, -1.0, 0.0])
    return roots, out


def test_root_frame_round_trip_is_exact_and_keeps_shape():
    roots, a = hanging_strands(+1)
    _, b = hanging_strands(-1, length=0.8)
    s = np.stack([a, b, np.repeat(roots[:, None], a.shape[1], axis=1)])  # the third: no hair at all
    rep = Representation("root_frame", roots, C, R).fit(s)
    f = rep.encode(s)
    assert f.shape == (3, s[0].size)
    np.testing.assert_allclose(rep.decode(f), s, atol=1e-10)
    # a bald strand has zero lengths and the typical direction: its features are exactly the offset only
    P = s.shape[2]
    bald = f[2].reshape(len(roots), 3 * P)
    assert np.abs(bald[:, 3:]).max() < 1e-12
    # the torch decoder (the exported graph's) agrees in float32 too
    dec = rep.decoder(torch.float32)
    with torch.no_grad():
        got = dec(torch.from_numpy(f).float()).numpy()
    assert np.abs(got - s).max() < 1e-4


def test_root_frame_blend_rotates_one_strand_toward_the_other():
    roots, a = hanging_strands(+1)
    _, b = hanging_strands(-1)
    s = np.stack([a, b])
    seg = np.linalg.norm(np.diff(s, axis=2), axis=-1)   # (2, S, P-1)
    length = seg.mean(0).sum(1)                          # the mean of the two strands' lengths, per segment

    def unit(x):
        return x / np.linalg.norm(x, axis=-1, keepdims=True)

    for kind in ("world", "root_frame"):
        rep = Representation(kind, roots, C, R).fit(s)
        half = rep.decode(rep.encode(s).mean(0, keepdims=True))[0]
        lh = np.linalg.norm(np.diff(half, axis=1), axis=-1).sum(1)
        if kind == "world":  # the point average is a chord: shorter than both strands
            assert (lh < seg.sum(2).min(0) - 1e-6).any()
            continue
        np.testing.assert_allclose(lh, length, rtol=1e-6)  # rotated: the lengths are blended, not cut
        # every segment points on the great circle between the two strands' segments, half-way
        ua, ub, uh = (unit(np.diff(x, axis=1)) for x in (a, b, half))
        ang = lambda p, q: np.arccos(np.clip((p * q).sum(-1), -1, 1))  # noqa: E731
        np.testing.assert_allclose(ang(ua, uh), ang(ua, ub) / 2, atol=1e-6)
        np.testing.assert_allclose(ang(ub, uh), ang(ua, ub) / 2, atol=1e-6)


def test_blending_toward_no_hair_gives_shorter_hair_of_the_same_lie():
    roots, a = hanging_strands(+1)
    bald = np.repeat(roots[:, None], a.shape[1], axis=1)
    rep = Representation("root_frame", roots, C, R).fit(np.stack([a, bald]))
    f = rep.encode(np.stack([a, bald]))
    half = rep.decode(f.mean(0, keepdims=True))[0]
    la = np.linalg.norm(np.diff(a, axis=1), axis=-1).sum(1)
    lh = np.linalg.norm(np.diff(half, axis=1), axis=-1).sum(1)
    np.testing.assert_allclose(lh, la / 2, rtol=1e-6)
    da, dh = a[:, -1] - a[:, 0], half[:, -1] - half[:, 0]
    cos = (da * dh).sum(1) / np.linalg.norm(da, axis=1) / np.linalg.norm(dh, axis=1)
    assert cos.min() > 0.999  # the same direction, not a spike


def test_segment_repair_leaves_no_segment_through_the_head():
    # chords across a sphere: both ends outside, the middle deep inside
    scalp = Scalp(C, R)
    rng = np.random.default_rng(0)
    d = rng.normal(size=(60, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    a, b = C + 1.05 * d, C - 1.05 * d[::-1] * 0.3 + 1.05 * np.roll(d, 1, axis=0) * 0.7
    t = np.linspace(0, 1, 6)[:, None]
    strands = a[:, None] + t * (b - a)[:, None]
    sub, _ = _segment_samples(strands)
    assert scalp.inside(sub.reshape(-1, 3)).any()  # the test has something to repair
    fixed, report = push_outside(strands, scalp, margin=0.02, smooth=0, refine=1)
    sub, _ = _segment_samples(fixed)
    assert not scalp.inside(sub.reshape(-1, 3)).any()
    assert report["segments_inside_after"] == 0.0 and report["inside_after"] == 0.0
    np.testing.assert_allclose(fixed[:, 0], np.where(scalp.inside(a)[:, None], fixed[:, 0], a))  # roots kept
    # strands already outside are not touched
    out = C + np.linspace(1.1, 2.0, 5)[None, :, None] * d[:, None]
    same, _ = push_outside(out, scalp)
    np.testing.assert_array_equal(same, out)


def test_a_strand_the_lifts_cannot_clear_ends_before_the_head(monkeypatch):
    """The last resort: with no lift passes left, a cutting strand ends at its first cut segment's start."""
    import artcg.geometry.scalp_repair as repair

    monkeypatch.setattr(repair, "SEGMENT_PASSES", 0)
    scalp = Scalp(C, R)
    up, side = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
    root = C + R * up
    # straight out along the surface from the crown and then across the sphere: segment 2 is a deep chord
    pts = [root, root + 0.3 * R * side + 0.05 * R * up, C + R * (1.02 * np.array([0.8, 0.62, 0.0])),
           C + R * 1.02 * np.array([-0.8, 0.62, 0.0]), C + R * 1.02 * np.array([-0.95, 0.35, 0.0])]
    strand = np.array(pts)[None]
    fixed, report = push_outside(strand, scalp, margin=0.02, smooth=0, refine=1)
    sub, _ = _segment_samples(fixed)
    assert not scalp.inside(sub.reshape(-1, 3)).any() and report["segments_inside_after"] == 0.0
    assert report["strands_shortened"] == 1.0
    np.testing.assert_allclose(fixed[0, 3:], np.repeat(fixed[0, 2:3], 2, axis=0))  # ends where segment 2 starts
    np.testing.assert_allclose(fixed[0, 0], root)
    # with the passes back, the same strand is bent around the head, not shortened
    monkeypatch.setattr(repair, "SEGMENT_PASSES", 60)
    bent, report = push_outside(strand, scalp, margin=0.02, smooth=0, refine=1)
    assert report["strands_shortened"] == 0.0 and report["segments_inside_after"] == 0.0


def test_the_repair_on_a_finer_curve_wraps_long_strands_round_the_head():
    """Long hair sampled 1 r apart over a curved scalp: each chord from point to point dips under it. On
    the strands' own segments (refine 1) the lifts clear every chord by standing the strand off the head;
    on the finer curve (the default) its pieces rise to the surface and the strand's points stay on it,
    with chords no deeper than a chord of that length on the scalp, and every point outside."""
    import artcg.geometry.scalp_repair as repair

    scalp = Scalp(C, R)
    rng = np.random.default_rng(3)
    n = 40
    u = rng.normal(size=(n, 3))
    u[:, 1] = np.abs(u[:, 1]) + 2.0                                   # roots around the crown
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    down = np.cross(np.cross(u, [0.0, -1.0, 0.0]), u)                 # along the scalp, toward the neck
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    # each strand: along a great circle at 1.005 r, 0.9 r of arc per segment, from its root on the surface
    angle = 0.9 * np.arange(5) / 1.005
    pts = C + R * 1.005 * (np.cos(angle)[None, :, None] * u[:, None] + np.sin(angle)[None, :, None] * down[:, None])
    pts[:, 0] = C + R * u
    sub, _ = _segment_samples(pts)
    assert scalp.inside(sub.reshape(-1, 3)).mean() > 0.5             # the chords dip
    coarse, report1 = push_outside(pts, scalp, margin=0.02, smooth=3, refine=1)
    fine, report4 = push_outside(pts, scalp, margin=0.02, smooth=3)
    assert repair.REFINE == 4 and report1["segments_inside_after"] == report4["segments_inside_after"] == 0.0
    h1 = np.linalg.norm(coarse - C, axis=-1) / R - 1
    h4 = np.linalg.norm(fine - C, axis=-1) / R - 1
    assert h1[:, 1:].max() > 0.08                                    # the chords cleared: standing off
    assert (h4 >= -1e-9).all() and h4[:, 1:].max() < 0.03            # on the head, at about the margin
    np.testing.assert_array_equal(fine[:, 0], pts[:, 0])
    # its chords: no deeper than a chord of their length between two points on the sphere
    sub, t = _segment_samples(fine)
    depth = 1 - np.linalg.norm(sub - C, axis=-1) / R                               # (n, P-1, k)
    length = np.linalg.norm(np.diff(fine, axis=1), axis=-1) / R                    # (n, P-1)
    natural = 1 - np.sqrt(1 - t * (1 - t) * length[..., None] ** 2)
    assert depth.max() > 0.05 and (depth <= natural + 1e-9).all()
    # continuous: a strand moved by 1e-6 r moves its repair by about as much; one left outside is not moved
    nudged, _ = push_outside(pts + 1e-6 * R, scalp, margin=0.02, smooth=3)
    assert np.abs(nudged - fine).max() < 1e-4 * R
    out = C + np.linspace(1.1, 2.0, 5)[None, :, None] * u[:, None]
    np.testing.assert_array_equal(push_outside(out, scalp)[0], out)
    with pytest.raises(ValueError, match="refine"):
        push_outside(pts, scalp, refine=0)


def test_window_maps_latent_and_pixels_both_ways():
    X = np.array([[0.0, 0.0, 5.0], [2.0, 1.0, 5.0], [1.0, 3.0, 5.0]])
    w = Window.around(X, relevance=np.array([1.0, 3.0, 0.1]), size=100, margin=0.1)
    assert w.dims == (1, 0) and w.bounds[1] - w.bounds[0] == pytest.approx(w.bounds[3] - w.bounds[2])
    uv = w.to_pixel(X)
    assert ((uv > 0) & (uv < 100)).all()
    back = w.to_latent(uv)
    np.testing.assert_allclose(back[:, list(w.dims)], X[:, list(w.dims)], atol=1e-12)
    np.testing.assert_allclose(back[:, 2], np.mean(X[:, 2]))  # the other dimension is held at the mean
    g = w.grid(4)
    assert g.shape == (16, 3)
    np.testing.assert_allclose(w.to_pixel(g[:1]), [[12.5, 12.5]])  # the first pixel centre of a 4 x 4 image
    assert Window.from_dict(w.as_dict()) == w
    with pytest.raises(ValueError, match="incomplete"):
        Window.from_dict({"dims": [0, 1]})
    assert relevant_dims(None, 3) == (0, 1) and relevant_dims(None, 1) == (0, 0)
    assert dataclasses.replace(w, size=50).step == pytest.approx(2 * w.step)


def test_mds_keeps_a_far_style_from_squeezing_the_rest():
    rng = np.random.default_rng(1)
    Y = np.concatenate([rng.normal(size=(7, 40)), 30.0 + rng.normal(size=(1, 40))])  # one style far away
    from artcg.model.gp import pca_init
    X_pca = pca_init(Y, 2)[0]
    X_mds = mds_latent(Y, X_pca)

    def spread_of_the_rest(X):  # how far apart the 7 near styles are, relative to the whole layout
        near = X[:7]
        return np.mean([np.linalg.norm(a - b) for a, b in itertools.combinations(near, 2)]) / np.ptp(X, axis=0).max()

    assert spread_of_the_rest(X_mds) > spread_of_the_rest(X_pca)
    np.testing.assert_allclose(X_mds.std(0), 1.0)


@pytest.fixture(scope="module")
def styles(tmp_path_factory):
    from artcg.extraction.dataset import synthetic_dataset
    cfg = load_config(SMALL)
    ds, _ = synthetic_dataset(tmp_path_factory.mktemp("synth"), 8, 5, cfg)
    return ds, cfg


def test_bounded_noise_makes_training_styles_decode_to_themselves(styles):
    ds, cfg = styles
    r = ds.scalp_radius
    errors = {}
    for noise_max in (1e-3, float("inf")):
        cfg["train"].update(noise_max=noise_max, adam_iters=30, lbfgs_iters=200)
        model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, r, ds.names, cfg)
        assert model.gplvm.noise.item() <= noise_max
        decoded = model.predict(model.X)[0]
        errors[noise_max] = point_distance(decoded, ds.strands).max() / r
        if noise_max < 1:
            # no collapse: distinct styles stay as far apart as their data
            for i, j in itertools.combinations(range(len(ds.strands)), 2):
                d_in = point_distance(ds.strands[i][None], ds.strands[j][None])[0] / r
                if d_in > 0.1:
                    assert point_distance(decoded[i][None], decoded[j][None])[0] / r >= 0.8 * d_in
    assert errors[1e-3] < 0.02 and errors[1e-3] < errors[float("inf")]


def test_lengthscale_floor_holds_and_blends_stay_likely(styles):
    ds, cfg = styles
    from artcg.model.hair_model import lengthscale_min
    from artcg.model.training import lengthscale_floor
    cfg["train"].update(noise_max=1e-3, lengthscale_min=1.5, adam_iters=30, lbfgs_iters=200)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    ls = np.asarray(model.hyperparameters()["kernel"]["lengthscale"])
    floor = lengthscale_min(model.gplvm.kernel)
    assert floor > 0 and (ls >= floor - 1e-12).all()
    # the floor is 1.5 nearest-neighbour spacings of the standardised layout: points 2 apart on a line
    # (standard deviation sqrt(5)) are 2 / sqrt(5) apart standardised
    line = np.array([[0.0, 0.0], [2.0, 0.0], [4.0, 0.0], [6.0, 0.0]])
    assert lengthscale_floor(line, 1.5) == pytest.approx(1.5 * 2 / np.sqrt(5), rel=1e-9)
    assert lengthscale_floor(line, 0.0) == 0.0
    X = model.X
    np.testing.assert_allclose(X.std(0), 1.0, rtol=1e-6)  # the GP-LVM sees its layout standardised
    # half-way between a style and its nearest neighbour the model is still sure of itself
    D = np.linalg.norm(X[:, None] - X[None], axis=-1) + np.eye(len(X)) * 1e9
    j = D.argmin(1)
    mid = (X + X[j]) / 2
    assert model.predict(mid)[2].min() > 0.5
