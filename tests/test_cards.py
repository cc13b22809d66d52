"""Hair cards: counts, UVs, taper, no twist, lying on the scalp, formats; scalp repair."""

import numpy as np
import pytest
import trimesh

from artcg.cards import hair_cards, resample_arclength, ribbon_frames, taper, write_cards
from artcg.scalp import Scalp
from artcg.scalp_repair import push_outside

C, R = np.array([0.0, 1.65, 0.0]), 0.1


def hanging_strands(n=12, P=10, length=2.0, seed=0):
    """Strands rooted on the upper sphere, falling down and outward (never inside it), with a little wave."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0.2, 1.6, n)
    phi = rng.uniform(-np.pi, np.pi, n)
    d = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), np.sin(theta) * np.cos(phi)], 1)
    s = np.linspace(0, 1, P)[None, :, None]
    out = d[:, None, :] * (1 + length * s)          # |out + down| >= 1 + length s / 2
    down = np.array([0, -1.0, 0]) * s * length / 2
    wave = 0.02 * np.sin(6 * s) * np.cross(d, [0, 1.0, 0])[:, None, :]
    return C + R * (out + down + wave)


def test_counts_uvs_and_no_nan():
    s = hanging_strands()
    s[3] = s[3, :1]  # a collapsed strand: "no hair here"
    cards = hair_cards(s, C, R)
    n, k = 11, s.shape[1]
    assert cards.vertices.shape == (n * k * 2, 3) and cards.quads.shape == (n * (k - 1), 4)
    assert 3 not in cards.strand and len(np.unique(cards.strand)) == n
    assert np.isfinite(cards.vertices).all() and np.isfinite(cards.normals).all()
    assert cards.uv.min() == 0.0 and cards.uv.max() == 1.0
    v = cards.uv[:, 1].reshape(n, k, 2)
    assert (v[:, 0] == 0).all() and (v[:, -1] == 1).all() and (np.diff(v, axis=1) > 0).all()
    assert set(np.unique(cards.uv[:, 0])) == {0.0, 1.0}
    crossed = hair_cards(s, C, R, crossed=True)
    assert len(crossed.vertices) == 2 * len(cards.vertices) and len(crossed.quads) == 2 * len(cards.quads)


@pytest.mark.parametrize("segments", [3, 20])
def test_segments_set_the_level_of_detail(segments):
    s = hanging_strands(n=5)
    cards = hair_cards(s, C, R, segments=segments)
    assert cards.quads.shape == (5 * segments, 4)
    # resampled points stay on the strand polyline
    fine = resample_arclength(s, 400)
    d = np.linalg.norm(cards.vertices.reshape(5, segments + 1, 2, 3).mean(2)[:, :, None] - fine[:, None], axis=-1)
    assert d.min(-1).max() < 0.01 * R


@pytest.mark.parametrize("profile", ["linear", "quadratic", "constant"])
def test_taper_is_monotone(profile):
    cards = hair_cards(hanging_strands(), C, R, width=0.2, tip=0.3, profile=profile)
    assert (np.diff(cards.width, axis=1) <= 1e-12).all()
    assert cards.width[:, 0] == pytest.approx(0.2 * R)
    assert cards.width[:, -1] == pytest.approx((1.0 if profile == "constant" else 0.3) * 0.2 * R)
    left, right = cards.vertices.reshape(len(cards.width), -1, 2, 3).transpose(2, 0, 1, 3)
    np.testing.assert_allclose(np.linalg.norm(right - left, axis=-1), cards.width, rtol=1e-9)
    with pytest.raises(ValueError, match="unknown taper profile"):
        taper(np.zeros(3), "cubic")


def test_ribbons_lie_on_the_scalp_without_twist():
    s = hanging_strands(n=30, P=16)
    s[:, :, 0] += 0.004 * np.sin(np.linspace(0, 12, 16))  # wiggles that tempt the frame to flip
    t, side, normal = ribbon_frames(s, C)
    radial = (s - C) / np.linalg.norm(s - C, axis=-1, keepdims=True)
    assert np.abs(np.einsum("skc,skc->sk", side, radial)).max() < 1e-9   # tangent to the scalp
    assert np.abs(np.einsum("skc,skc->sk", side, t)).max() < 1e-9        # across the strand
    assert (np.einsum("skc,skc->sk", normal[:, 1:], normal[:, :-1]) > 0).all()  # no twist
    assert (np.einsum("skc,skc->s", normal, radial) > 0).all()           # facing away from the head


def test_quad_winding_matches_the_normals():
    cards = hair_cards(hanging_strands(), C, R, crossed=True)
    mesh = cards.to_trimesh()
    face_n = mesh.face_normals
    vert_n = cards.normals[cards.triangles[:, 0]]
    assert (np.einsum("ij,ij->i", face_n, vert_n) > 0.9).all()


def test_degenerate_radial_strand_still_gets_a_card():
    s = C + R * np.array([[0, 1.0 + 0.1 * i, 0] for i in range(10)])[None]  # straight up from the pole
    cards = hair_cards(s, C, R)
    assert np.isfinite(cards.vertices).all() and len(cards.quads) == 9


@pytest.mark.parametrize("ext", [".obj", ".glb", ".ply"])
def test_formats(tmp_path, ext):
    cards = hair_cards(hanging_strands(), C, R)
    path = tmp_path / f"hair{ext}"
    write_cards(cards, path)
    mesh = trimesh.load(path, force="mesh", process=False)
    assert len(mesh.faces) == 2 * len(cards.quads)
    assert np.allclose(mesh.bounds, [cards.vertices.min(0), cards.vertices.max(0)], atol=1e-5)
    if ext == ".obj":
        assert sum(line.startswith("f ") and line.count(" ") == 4 for line in path.read_text().splitlines()) \
            == len(cards.quads)  # quads kept
    if ext == ".glb":
        assert mesh.visual.uv is not None and mesh.visual.uv.shape == (len(mesh.vertices), 2)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp files left
    with pytest.raises(ValueError, match="unknown card format"):
        write_cards(cards, tmp_path / "hair.fbx")


def test_bad_strands():
    with pytest.raises(ValueError, match=r"\(S, P >= 2, 3\)"):
        hair_cards(np.zeros((4, 3)), C, R)
    bad = hanging_strands()
    bad[0, 2, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        hair_cards(bad, C, R)


def test_scalp_repair_pushes_every_point_out_smoothly():
    s = hanging_strands(n=40)
    # drive the middle of some strands into the head
    s[:20, 3:7] = C + (s[:20, 3:7] - C) * 0.4
    scalp = Scalp(C, R)
    fixed, report = push_outside(s, scalp, margin=0.02)
    d = np.linalg.norm(fixed - C, axis=-1)
    assert report["inside_before"] > 0.05 and report["inside_after"] == 0.0
    assert d.min() >= R * (1 - 1e-9)
    np.testing.assert_array_equal(fixed[20:], s[20:])     # untouched strands unchanged
    np.testing.assert_allclose(fixed[:20, 0], s[:20, 0])  # roots kept
    # smooth: no sharper turns than the naive projection makes
    naive = s.copy()
    inside = np.linalg.norm(naive - C, axis=-1) < R
    naive[inside] = scalp.lift(naive[inside], 0.02 * R)

    def max_turn(x):
        a, b = np.diff(x, axis=1)[:, :-1], np.diff(x, axis=1)[:, 1:]
        cos = np.einsum("skc,skc->sk", a, b) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
        return np.degrees(np.arccos(np.clip(cos, -1, 1))).max()

    assert max_turn(fixed[:20]) < max_turn(naive[:20])


def test_scalp_repair_against_a_head_mesh():
    head = trimesh.creation.icosphere(subdivisions=3, radius=R * 1.1)
    head.apply_translation(C)
    scalp = Scalp(C, R, head)
    s = hanging_strands(n=30)
    fixed, report = push_outside(s, scalp, margin=0.01)
    assert report["inside_before"] > 0 and report["inside_after"] == 0.0
    assert not scalp.inside(fixed.reshape(-1, 3)).any()
    # inverted winding (inward normals) is handled too
    flipped = trimesh.Trimesh(head.vertices, head.faces[:, ::-1], process=False)
    assert not Scalp(C, R, flipped).inside(fixed.reshape(-1, 3)).any()
