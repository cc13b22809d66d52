"""Hair cards: counts, UVs, taper, no twist, lying on the scalp, formats; scalp repair."""

import dataclasses
import json
import os
import struct

import numpy as np
import pytest
import trimesh

from artcg.geometry.cards import TANGENT_BLEND, hair_cards, resample_arclength, ribbon_frames, taper
from artcg.runtime.writers import write_cards
from artcg.geometry.material import HairMaterial, hair_material, hair_texture
from artcg.geometry.scalp import Scalp
from artcg.geometry.scalp_repair import push_outside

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
    # float32 vertices (FLOAT), 1.65 from the origin: each coordinate rounds by up to 6e-8 = 6e-7 r
    np.testing.assert_allclose(np.linalg.norm(right - left, axis=-1), cards.width, rtol=0, atol=2e-6 * R)
    with pytest.raises(ValueError, match="unknown taper profile"):
        taper(np.zeros(3), "cubic")


def test_ribbons_lie_on_the_scalp_without_twist():
    s = hanging_strands(n=30, P=16)
    s[:, :, 0] += 0.004 * np.sin(np.linspace(0, 12, 16))  # wiggles that tempt the frame to flip
    t, side, normal = ribbon_frames(s, C)
    radial = (s - C) / np.linalg.norm(s - C, axis=-1, keepdims=True)
    steep = np.linalg.norm(np.cross(t, radial), axis=-1) < TANGENT_BLEND  # nearly radial: side carried along
    assert steep.any() and not steep.all()  # the test covers both
    # (frames are float32, FLOAT: 1e-6 is some ten roundings)
    assert np.abs(np.einsum("skc,skc->sk", side, radial))[~steep].max() < 1e-6   # tangent to the scalp
    assert np.abs(np.einsum("skc,skc->sk", side, t)).max() < 1e-6        # across the strand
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


MATERIAL = HairMaterial((0.2, 0.1, 0.05), (0.8, 0.6, 0.4), "MASK", 0.4, 0.65)


def _gltf_json(path):
    """The JSON of a .glb (its first chunk) or .gltf file."""
    data = path.read_bytes()
    if path.suffix == ".glb":
        length = struct.unpack_from("<I", data, 12)[0]
        return json.loads(data[20:20 + length])
    return json.loads(data)


@pytest.mark.parametrize("ext", [".obj", ".glb", ".gltf", ".ply"])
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
    if ext in (".glb", ".gltf", ".ply"):  # UVs kept
        assert mesh.visual.uv is not None and mesh.visual.uv.shape == (len(mesh.vertices), 2)
        np.testing.assert_allclose(np.sort(mesh.visual.uv[:, 1]), np.sort(cards.uv[:, 1]), atol=1e-6)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temp files left
    with pytest.raises(ValueError, match="unknown output format"):
        write_cards(cards, tmp_path / "hair.fbx")


@pytest.mark.parametrize("ext", [".glb", ".gltf"])
@pytest.mark.parametrize("mode", ["MASK", "BLEND"])
def test_gltf_carries_the_hair_material(tmp_path, ext, mode):
    cards = hair_cards(hanging_strands(), C, R)
    path = tmp_path / f"hair{ext}"
    write_cards(cards, path, dataclasses.replace(MATERIAL, alpha_mode=mode))
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # a .gltf is self-contained too
    doc = _gltf_json(path)
    (mat,) = doc["materials"]
    assert mat["doubleSided"] is True and mat["alphaMode"] == mode
    assert mat.get("alphaCutoff") == (0.4 if mode == "MASK" else None)
    pbr = mat["pbrMetallicRoughness"]
    assert pbr["roughnessFactor"] == pytest.approx(0.65) and pbr["metallicFactor"] == 0.0
    assert doc["images"] and doc["textures"] and pbr["baseColorTexture"]["index"] == 0
    loaded = trimesh.load(path, force="mesh", process=False)
    tex = loaded.visual.material.baseColorTexture
    assert tex.mode == "RGBA" and tex.size == MATERIAL.texture.size
    # the written material's own atlas (BLEND's alpha is not baked for an alpha test)
    np.testing.assert_array_equal(np.asarray(tex), np.asarray(dataclasses.replace(MATERIAL, alpha_mode=mode).texture))


def test_obj_gets_an_mtl_and_the_texture_beside_it(tmp_path):
    cards = hair_cards(hanging_strands(), C, R)
    path = tmp_path / "bob.obj"
    write_cards(cards, path, MATERIAL)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bob.mtl", "bob.obj", "bob_hair.png"]
    text = path.read_text().splitlines()
    assert "mtllib bob.mtl" in text and "usemtl artcg_hair" in text
    mtl = (tmp_path / "bob.mtl").read_text()
    assert "map_Kd bob_hair.png" in mtl and "map_d bob_hair.png" in mtl
    loaded = trimesh.load(path, force="mesh", process=False)
    assert np.asarray(loaded.visual.material.image).shape[:2] == MATERIAL.texture.size[::-1]


def test_the_atlas_cap_island_is_dense_hair_in_the_root_colour():
    from artcg.geometry.material import ISLAND_PIXELS

    x0, x1 = ISLAND_PIXELS["cap"]
    cap = np.asarray(MATERIAL.texture, float)[:, x0:x1] / 255
    assert cap[..., 3].min() >= 0.54 and cap[..., 3].max() == 1.0  # opaque past the cutoff, streaked
    assert np.abs(cap[..., :3].mean((0, 1)) / np.asarray(MATERIAL.color) - 1).max() < 0.35
    assert cap[..., :3].std() > 0.005  # streaks, not a flat fill


@pytest.mark.parametrize("island", ["clump", "clump2"])
def test_the_strand_texture_has_strands_with_alpha_and_the_root_to_tip_colours(island):
    from artcg.geometry.material import ISLAND_PIXELS

    x0, x1 = ISLAND_PIXELS[island]
    tex = np.asarray(MATERIAL.texture, float)[:, x0:x1] / 255
    h, w, _ = tex.shape
    alpha = tex[..., 3]
    assert 0.15 < (alpha > 0.5).mean() < 0.85  # strands with gaps between them
    raw = np.asarray(hair_texture(MATERIAL.color, MATERIAL.tip_color), float)[:, x0:x1, 3] / 255
    assert set(np.unique(raw)) == {0.0, 1.0}  # unbaked (BLEND's): strands and gaps
    # MASK's alpha, baked for its mips (tests/test_material.py), passes the alpha test on the same texels
    np.testing.assert_array_equal(alpha >= MATERIAL.alpha_cutoff, raw > 0.5)
    root, tip = tex[-h // 10:], tex[:h // 10]  # v = 0 (the root) is the bottom row
    opaque = lambda part: part[part[..., 3] > 0.5][:, :3].mean(0)  # noqa: E731
    assert np.abs(opaque(root) - MATERIAL.color).max() < 0.08
    assert np.abs(opaque(tip) - MATERIAL.tip_color).max() < 0.15
    assert alpha[-h // 10:].mean() > alpha[:h // 10].mean()  # strands end at different heights: a ragged tip
    # transparent texels keep their row's colour (no dark fringe when filtered)
    clear = tex[-1][tex[-1, :, 3] < MATERIAL.alpha_cutoff][:, :3]
    assert np.abs(clear - MATERIAL.color).max() < 0.02
    assert np.array_equal(np.asarray(hair_texture(MATERIAL.color, MATERIAL.tip_color, cutoff=0.4)),
                          np.asarray(MATERIAL.texture))
    other = np.asarray(hair_texture((0.9, 0.9, 0.1), (1.0, 1.0, 1.0)), float)[:, x0:x1, :3] / 255
    assert np.abs(other - tex[..., :3]).max() > 0.5  # the colour comes from the arguments


def test_hair_material_reads_the_config():
    from artcg.config import ConfigError, load_config

    cfg = load_config(overrides={"cards": {"color": "#102030", "tip_color": [1.0, 0.5, 0.0],
                                           "alpha_mode": "BLEND"}})
    m = hair_material(cfg["cards"])
    assert m.color == pytest.approx((16 / 255, 32 / 255, 48 / 255)) and m.tip_color == (1.0, 0.5, 0.0)
    assert m.alpha_mode == "BLEND" and m.settings()["double_sided"] is True
    for bad, match in (({"color": "brown"}, "cards.color must be a colour"),
                       ({"tip_color": [1, 2, 3]}, "cards.tip_color must be a colour"),
                       ({"alpha_mode": "OPAQUE"}, "cards.alpha_mode"),
                       ({"alpha_cutoff": float("nan")}, "cards.alpha_cutoff"),
                       ({"roughness": 2}, "cards.roughness"),
                       ({"v_scale": "metres"}, "cards.v_scale")):
        with pytest.raises(ConfigError, match=match):
            load_config(overrides={"cards": bad})


def test_v_scale_longest_keeps_texel_density_constant():
    s = hanging_strands()
    s[2] = s[2, 0] + 0.3 * (s[2] - s[2, 0])  # a short strand
    cards = hair_cards(s, C, R, v_scale="longest")
    n, k = len(s), s.shape[1]
    v = cards.uv[:, 1].reshape(n, k, 2)[..., 0]
    arc = np.concatenate([np.zeros((n, 1)), np.cumsum(np.linalg.norm(np.diff(s, axis=1), axis=-1), 1)], 1)
    ratio = v[:, 1:] / arc[:, 1:]
    np.testing.assert_allclose(ratio, ratio[0, 0], rtol=1e-5)  # one v per unit length on every card (float32)
    assert v.max() == pytest.approx(1.0) and v[2, -1] < 0.5
    with pytest.raises(ValueError, match="unknown v_scale"):
        hair_cards(s, C, R, v_scale="metres")


def _folds_and_reversed_normals(cards):
    q = cards.vertices[cards.quads]
    n1 = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    n2 = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 0])
    tri = cards.triangles
    p = cards.vertices[tri]
    face = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    has_area = np.linalg.norm(face, axis=1) > 1e-12 * R * R
    against = (np.einsum("tc,tkc->tk", face, cards.normals[tri]) <= 0).any(1) & has_area
    return int((np.einsum("ij,ij->i", n1, n2) < 0).sum()), int(against.sum())


def test_curls_and_stubs_narrow_their_cards_instead_of_folding():
    P = 24
    a = np.linspace(0, 6 * np.pi, P)
    root = C + R * np.array([0.0, 0.0, 1.0])
    # a tight curl (radius 0.03 r) standing off the forehead, and a stub 0.1 r long
    curl = root + R * np.stack([0.03 * np.cos(a) - 0.03, 0.03 * np.sin(a), np.linspace(0.0, 0.6, P)], 1)
    stub = root + R * np.stack([np.zeros(P), -np.linspace(0, 0.1, P), np.linspace(0, 0.02, P)], 1)
    cards = hair_cards(np.stack([curl, stub]), C, R, width=0.15, min_length=0.01)
    assert _folds_and_reversed_normals(cards) == (0, 0)
    w = cards.width / R
    assert np.median(w[0]) < 0.15 * 0.5  # the curl's card is narrower than asked
    length = np.linalg.norm(np.diff(stub, axis=0), axis=1).sum() / R
    assert w[1].max() == pytest.approx(0.5 * length)  # a card is at most half as wide as its strand is long
    # the same curl with the limits off would fold: the test has something to catch
    import artcg.geometry.cards as cardmod
    span = cardmod._planes(0.15 * R * ribbon_frames(curl[None], C)[1])
    e = np.diff(cardmod._planes(curl[None]), axis=1)
    assert cardmod._folded(cardmod._triangle_normals(span, e))[0].any()


def test_decoded_hair_has_no_folded_cards_and_no_reversed_normals(tmp_path_factory):
    """Many latents of a trained model, far ones included: every card quad flat-facing, every normal with its winding."""
    from artcg.config import load_config
    from artcg.extraction.dataset import synthetic_dataset
    from artcg.model.hair_model import save_model
    from artcg.runtime.source import Source
    from artcg.runtime.generator import Generator
    from artcg.model.training import train_model

    cfg = load_config()
    ds, _ = synthetic_dataset(tmp_path_factory.mktemp("synth"), 12, 3, cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    run = tmp_path_factory.mktemp("run")
    save_model(model, run)
    src = Source(run)
    window = src.manifold
    latents = np.concatenate([window.grid(10), 4.0 * window.grid(4)])
    strands = src.decode(latents)[0]
    repaired, _ = push_outside(strands, Scalp(src.scalp_center, src.scalp_radius), 0.02)
    folds = reversed_ = quads = 0
    for x in repaired:
        cards = Generator(src).card_mesh(x)
        f, r = _folds_and_reversed_normals(cards)
        folds, reversed_, quads = folds + f, reversed_ + r, quads + len(cards.quads)
    assert quads > 10000 and folds == 0 and reversed_ == 0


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


class _Sphere:
    """A stand-in decoder: a Generator on the scalp sphere alone (only card_mesh is used)."""

    latent_dim, config = 2, None

    def __init__(self, center, radius):
        self.scalp_center, self.scalp_radius = np.asarray(center, float), float(radius)


def test_coarse_levels_repair_on_a_coarser_curve():
    """Generator.refine_at: the repair's pieces per segment as fine against a level's quads as level 0's
    against the strand's segments (the default levels: 9, 5 and 3 quads -> 4, 2 and 1 pieces), and
    Generator.cards at a level repairs that way."""
    from artcg.config import resolved
    from artcg.geometry.scalp import Scalp
    from artcg.runtime.generator import Generator

    cfg = resolved(None)
    gen = Generator(_Sphere(C, R), cfg)
    assert [gen.refine_at(k, 10) for k in range(gen.lods)] == [4, 2, 1]
    assert gen.refine_at(2, 2) == gen.refine_at(0, 10) == cfg["generate"]["refine"] == 4
    # strands lying on the sphere 0.9 r apart, from roots around the crown: their chords dip into it
    u = np.random.default_rng(2).normal(size=(30, 3))
    u[:, 1] = np.abs(u[:, 1]) + 2.0
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    down = np.cross(np.cross(u, [0.0, -1.0, 0.0]), u)
    down /= np.linalg.norm(down, axis=1, keepdims=True)
    a = 0.9 * np.arange(10)[None, :, None] / 1.005
    s = C + R * 1.005 * (np.cos(a) * u[:, None] + np.sin(a) * down[:, None])
    for k, pieces in enumerate((4, 2, 1)):
        got, _ = gen.repair(s, k)
        want, _ = push_outside(s, Scalp(C, R), cfg["generate"]["margin"], cfg["generate"]["smooth"], pieces)
        np.testing.assert_array_equal(got, want)
    assert not np.array_equal(gen.repair(s, 0)[0], gen.repair(s, 2)[0])


def test_the_cap_ends_at_the_hairline_not_under_hair_lying_past_it():
    """A fringe: roots on the crown (polar angle < 40 degrees), strands lying on the skin down to 80
    degrees in front. The cap is opaque under the roots and ends within a few grid steps of the outermost
    ones (closed, then a soft edge): the skin the fringe lies on gets no cap (it showed as a dark mask
    between the fringe's cards), nor does a band beyond the roots."""
    from artcg.config import resolved
    from artcg.geometry.cap import POLAR, ROWS
    from artcg.runtime.generator import Generator

    rng = np.random.default_rng(3)
    n, P = 60, 10
    theta0 = np.radians(rng.uniform(5, 40, n))
    phi = np.radians(rng.uniform(-40, 40, n))                  # the front, azimuth 0 = +Z
    t = np.linspace(0, 1, P)[None, :]
    theta = theta0[:, None] + (np.radians(80) - theta0[:, None]) * t  # down over the forehead
    d = np.stack([np.sin(theta) * np.sin(phi)[:, None], np.cos(theta), np.sin(theta) * np.cos(phi)[:, None]], -1)
    strands = C + R * 1.02 * d                                  # lying on the skin
    cards = Generator(_Sphere(C, R), resolved(None)).card_mesh(strands)
    k = np.unique(cards.quads[cards.strand < 0])
    v = cards.vertices[k] - C
    polar = np.degrees(np.arccos(np.clip(v[:, 1] / np.linalg.norm(v, axis=1), -1, 1)))
    alpha = cards.colors[k, 3]
    step = POLAR / ROWS
    assert (alpha[polar < 35] == 1).mean() > 0.5                # under the roots
    assert polar[alpha > 0.4].max() < 40 + 3 * step             # a visible cap ends near the outermost roots
    assert polar[alpha > 0].max() < 40 + 5 * step               # its soft edge too: nothing down the forehead

def test_the_card_mesh_has_a_base_cap_under_the_hair_with_a_soft_edge():
    from artcg.config import resolved
    from artcg.geometry.cap import MIN_ALPHA
    from artcg.runtime.generator import Generator

    from artcg.geometry.scalp import root_directions

    # roots as close as a style's on its root grid, some 10 degrees apart, over a patch of the head (a
    # dozen scattered roots are islands, each a faint blob: the mark is closed, so it grows no further than
    # its roots)
    d = root_directions((10.0, 80.0), 7, (-180.0, 90.0), 27)
    t = np.linspace(0, 1, 10)[None, :, None]
    strands = C + R * (d[:, None] * (1 + 2.0 * t) + np.array([0, -1.0, 0]) * t)
    cfg = resolved(None)
    cards = Generator(_Sphere(C, R), cfg).card_mesh(strands)
    cap = np.unique(cards.quads[cards.strand < 0])
    assert len(cap) > 100 and (cards.strand >= 0).any()
    d = np.linalg.norm(cards.vertices[cap] - C, axis=1) / R
    np.testing.assert_allclose(d, 1 + cfg["cards"]["cap_offset"], atol=1e-5)  # just above the scalp
    alpha = cards.colors[cap, 3]
    assert (alpha == 1).mean() > 0.15 and ((alpha > MIN_ALPHA) & (alpha < 1)).mean() > 0.1  # a core and a soft edge
    # under every real strand's root the cap is (nearly) opaque; far from all hair it is left out
    roots = strands[:, 0] - C
    roots /= np.linalg.norm(roots, axis=1, keepdims=True)
    near = np.argmax((cards.vertices[cap] - C) @ roots.T / np.linalg.norm(cards.vertices[cap] - C, axis=1)[:, None],
                     axis=0)
    # (opaque under the roots inside the patch; at its corners, where the closed mark turns, nearly)
    assert (alpha[near] >= 0.85).all() and (alpha[near] == 1).mean() > 0.9
    off = Generator(_Sphere(C, R), {**cfg, "cards": {**cfg["cards"], "cap": False}}).card_mesh(strands)
    assert (off.strand >= 0).all() and len(off.quads) == (cards.strand >= 0).sum()
    # darker roots in COLOR_0, tangents along the strand
    k = cards.strand >= 0
    card_vertices = np.unique(cards.quads[k])
    root = card_vertices[cards.uv[card_vertices, 1] == 0]  # v = 0: the cards' roots (each layer's)
    shades = {round(cfg["cards"]["root_shade"] * layer["shade"], 5) for layer in cfg["cards"]["layers"].values()}
    assert len(root) > 0 and set(np.round(cards.colors[root, 0].astype(float), 5).tolist()) <= shades
    assert cards.colors[card_vertices, 0].max() == pytest.approx(1.0)  # brightening toward the tips
    assert np.abs(np.linalg.norm(cards.tangents[:, :3], axis=1) - 1).max() < 1e-5
    assert np.abs(np.einsum("ij,ij->i", cards.tangents[:, :3], cards.normals)).max() < 1e-4


@pytest.mark.browser
def test_khronos_validator_finds_no_error_or_warning_in_glb_and_gltf(tmp_path):
    """The GLB and .gltf artcg writes (cards, base cap, COLOR_0, TANGENT, KHR_materials_anisotropy) through the
    Khronos glTF Validator (npm gltf-validator, web/package.json): 0 errors, 0 warnings."""
    import shutil
    import subprocess

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if shutil.which("node") is None or not os.path.isdir(os.path.join(root, "web", "node_modules", "gltf-validator")):
        pytest.skip("needs node and web/node_modules/gltf-validator (npm ci --prefix web); bash .ci/extras installs them")
    from artcg.config import resolved
    from artcg.geometry.material import hair_material
    from artcg.runtime.generator import Generator

    from artcg.runtime.generator import Hair

    cfg = resolved(None)
    gen = Generator(_Sphere(C, R), cfg)
    strands = hanging_strands(n=60)
    files = []
    for ext in (".glb", ".gltf"):  # every level of detail, as artcg generate writes them (scene k = LOD k)
        hair = Hair(np.zeros(2), strands, 1.0, 0.0, {}, None, {})
        gen.write(hair, tmp_path / f"hair{ext}")
        files.append(str(tmp_path / f"hair{ext}"))
    res = subprocess.run(["node", os.path.join(root, "tests", "gltf_validate.mjs"), *files], capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    for path, report in json.loads(res.stdout).items():
        issues = report["issues"]
        bad = [m for m in issues["messages"] if m["severity"] <= 1]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (path, bad)
        doc = _gltf_json(type(tmp_path)(path))
        # every level of detail: the finest in the scene, the coarser ones its MSFT_lod levels
        assert len(doc["meshes"]) == len(doc["nodes"]) == gen.lods == 3 and doc["scenes"][0]["nodes"] == [0]
        assert doc["nodes"][0]["extensions"]["MSFT_lod"]["ids"] == [1, 2]
        for mesh in doc["meshes"]:
            attributes = mesh["primitives"][0]["attributes"]
            assert {"POSITION", "NORMAL", "TANGENT", "TEXCOORD_0", "COLOR_0"} <= set(attributes)
        triangles = [doc["accessors"][m["primitives"][0]["indices"]]["count"] // 3 for m in doc["meshes"]]
        assert triangles[0] > triangles[1] > triangles[2] > 0  # fewer triangles at each level
        assert doc["materials"][0]["extensions"]["KHR_materials_anisotropy"]["anisotropyStrength"] > 0
        assert doc["extensionsUsed"] == ["MSFT_lod", "KHR_materials_anisotropy"]


def test_layers_children_and_levels_of_detail():
    """The card mesh's layers: children between the guides at the layer's density (independent of the guide
    count), clumped toward their guides, a seeded island per card, short under-layer cards, tucked and
    narrowed roots; fewer, wider cards at coarser levels of detail."""
    from artcg.config import resolved
    from artcg.geometry.children import has_hair, scalp_triangles, sphere_places
    from artcg.geometry.layers import card_plan, layer_strands
    from artcg.geometry.material import ISLANDS
    from artcg.geometry.scalp import root_directions
    from artcg.runtime.generator import Generator

    cfg = resolved(None)
    # guides on two root grids of different sizes: the children's count follows the density, not the grid
    counts = []
    for polar, azimuth in ((10, 12), (20, 24)):
        d = root_directions((10.0, 110.0), polar, (-180.0, 180.0), azimuth)
        roots = C + R * d
        tri = scalp_triangles(roots, C)
        nb, w = sphere_places(roots, C, tri, 30.0, seed=1)
        assert (w >= 0).all() and np.allclose(w.sum(1), 1)
        counts.append(len(nb))
    area = 2 * np.pi * (np.cos(np.radians(10)) - np.cos(np.radians(110)))  # the grid's band, in r^2
    for n in counts:
        assert abs(n - 30.0 * area) < 0.12 * 30.0 * area
    # the same places every time (seeded), others with another seed
    assert np.array_equal(sphere_places(roots, C, tri, 30.0, 1)[0], sphere_places(roots, C, tri, 30.0, 1)[0])
    assert not np.array_equal(sphere_places(roots, C, tri, 30.0, 2)[1][:50], sphere_places(roots, C, tri, 30.0, 1)[1][:50])

    s = np.linspace(0, 1, 10)[None, :, None]
    guides = roots[:, None] + R * (0.6 * d[:, None] * s + np.array([0, -2.0, 0]) * s)
    guides[:40] = guides[:40, :1]  # a bald patch: no child between bald guides
    real = has_hair(guides, R)
    plans = card_plan(guides[:, 0], C, R, cfg["cards"], tri, 0)
    names = [p.name for p in plans]
    assert names == list(cfg["cards"]["layers"])
    for plan in plans:
        layer = cfg["cards"]["layers"][plan.name]
        strands, isl = layer_strands(guides, C, R, plan, real)
        kids = real[plan.neighbours].all(1).sum()
        assert len(strands) == kids + (real.sum() if layer["guides"] else 0) and kids > 0
        assert set(np.unique(isl)) <= set(range(len(layer["islands"])))
        if len(layer["islands"]) > 1:
            assert len(np.unique(isl)) == len(layer["islands"])  # the draw uses them all
        # length: the share of the blended strand's arc the layer's cards cover, and the tip's reach past it
        # along the last segment (cards.tip_reach of that)
        full = np.linalg.norm(np.diff(guides[real][:1], axis=1), axis=-1).sum()
        assert plan.reach == cfg["cards"]["tip_reach"] > 0
        if layer["guides"]:
            got = np.linalg.norm(np.diff(strands[:1], axis=1), axis=-1).sum()
            assert got == pytest.approx(layer["length"] * full * (1 + plan.reach), rel=1e-6)
            short, _ = layer_strands(guides, C, R, dataclasses.replace(plan, reach=0.0), real)
            np.testing.assert_array_equal(short[:, :-1], strands[:, :-1])
            step = strands[:, -1] - short[:, -1]
            last = short[:, -1] - short[:, -2]
            np.testing.assert_allclose(np.cross(step, last), 0.0, atol=1e-9 * R)  # on along the last segment
        assert strands.shape[1] == (layer["segments"] or 9) + 1
    # the clump pulls children's tips toward their guide's tip
    main = dataclasses.replace(plans[names.index("main")], reach=0.0)
    keep = real[main.neighbours].all(1)
    loose = dataclasses.replace(main, clump=0.0)
    a, _ = layer_strands(guides, C, R, main, real)
    b, _ = layer_strands(guides, C, R, loose, real)
    guide = main.neighbours[keep][np.arange(keep.sum()), main.weights[keep].argmax(1)]
    n = real.sum()
    gap = lambda x: np.linalg.norm(x[n:, -1] - guides[guide, -1], axis=1)  # noqa: E731
    np.testing.assert_allclose(gap(a), (1 - main.clump) * gap(b), rtol=1e-6, atol=1e-9)

    gen = Generator(_Sphere(C, R), cfg)
    cards = gen.card_mesh(guides)
    k = cards.strand >= 0
    # each card's UVs inside one island of its layer
    u = cards.uv[np.unique(cards.quads[k])][:, 0]
    edges = {round(x, 6) for name in ("clump", "clump2", "sparse", "flyaway") for x in ISLANDS[name][::2]}
    assert set(np.round(u.astype(float), 6).tolist()) <= edges
    # roots: sunk cards.tuck under their strand's root, and narrower than the card further on
    v = cards.vertices.reshape(-1, 3)
    root_rows = np.flatnonzero(cards.uv[:cards.quads[k].max() + 1, 1] == 0)[::2]  # (the cards' vertices, not the cap's)
    depth = np.linalg.norm(0.5 * (v[root_rows] + v[root_rows + 1]) - C, axis=1) / R
    assert depth.max() < 1 - 0.9 * cfg["cards"]["tuck"]
    # levels of detail: fewer cards and triangles, wider cards
    per_level = [gen.card_mesh(guides, lod) for lod in range(gen.lods)]
    tris = [len(c.quads) for c in per_level]
    assert tris[0] > tris[1] > tris[2]
    for fine, coarse in zip(gen.card_plan(0, guides[:, 0]), gen.card_plan(2, guides[:, 0])):
        assert coarse.width > fine.width and len(coarse.neighbours) < len(fine.neighbours) + 1
    # the main layer's guide cards (first at level 2, which has no under-layer children) are wider there
    main0 = layer_strands(guides, C, R, gen.card_plan(0, guides[:, 0])[names.index("main")], real)[0]
    assert per_level[2].width.shape[0] == len(main0) - main.neighbours[keep].shape[0]
    assert np.median(per_level[2].width[:, 1]) > 1.3 * np.median(per_level[0].width[:, 1]) * \
        main.width / plans[0].width
    with pytest.raises(ValueError, match="level of detail 3 out of range"):
        gen.card_mesh(guides, 3)
