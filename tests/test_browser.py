"""artcg serve: the server's rules, and the page end to end in headless Debian Chromium (playwright-core).

Browser tests need node, web/node_modules (npm ci --prefix web), the vendored
front-end files (npm run --prefix web vendor) and /usr/bin/chromium (Debian's
chromium package); .ci/run installs all of them. Elsewhere they skip, saying so.
"""

import http.client
import json
import os
import shutil
import subprocess
import threading

import numpy as np
import pytest

from conftest import browser_prereqs, run_browser_driver, small_decoder
from artcg.runtime.decoder import Runtime
from artcg.hosts import activity
from artcg.config import resolved
from artcg.runtime.generator import Generator
from artcg.geometry.scalp import Scalp
from artcg.geometry.scalp_repair import REFINE, push_outside
from artcg.hosts.serve import VENDOR, ServeError, check_selection, make_server

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARTIFACTS = os.path.join(ROOT, "tests", "artifacts")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return small_decoder(tmp_path_factory, 8, 4)[0]


@pytest.fixture(scope="module")
def server(run_dir):
    if not os.path.isfile(os.path.join(VENDOR, "ort-wasm-simd-threaded.wasm")):
        pytest.skip(f"front-end files not vendored in {VENDOR}: bash .ci/extras "
                    "(or npm ci --prefix web && npm run --prefix web vendor)")
    srv = make_server(run_dir, "127.0.0.1", 0)
    thread = threading.Thread(target=srv.serve_forever, daemon=True)
    thread.start()
    yield srv
    srv.shutdown()
    srv.server_close()


def request(srv, method, path, body=None, headers=None):
    conn = http.client.HTTPConnection(*srv.server_address[:2], timeout=30)
    conn.request(method, path, body=body, headers=headers or {})
    res = conn.getresponse()
    data = res.read()
    conn.close()
    return res.status, data


def good_selection(rt):
    """What the page posts when the artist clicks: the server writes the record."""
    return {"started": "2026-12-14T00:00:00Z", "seconds": 1.5, "cursor_path": [[1, 2], [3, 4]],
            "latent": rt.training_latent[0].tolist(), "pixel": [3, 4]}


def token(srv):
    return json.loads(request(srv, "GET", "/model/meta.json")[1])["log_token"]


def post_log(srv, body, **headers):
    """POST /log as the page does (its token, JSON); ``headers`` override or add (None removes one)."""
    h = {"Content-Type": "application/json", "X-Artcg-Token": token(srv), **headers}
    return request(srv, "POST", "/log", body, {k: v for k, v in h.items() if v is not None})


def log_lines(srv):
    return open(srv.log_path).read().splitlines() if os.path.exists(srv.log_path) else []


def test_serves_only_its_files(server):
    assert request(server, "GET", "/")[0] == 200
    status, meta = request(server, "GET", "/model/meta.json")
    assert status == 200 and json.loads(meta)["roots_count"] == 90
    assert request(server, "GET", "/model/decoder.onnx")[0] == 200
    assert request(server, "GET", "/vendor/ort-wasm-simd-threaded.wasm")[0] == 200
    for bad in ("/../decoder.onnx", "/model/../model.npz", "/vendor/../../serve.py", "/%2e%2e/%2e%2e/etc/passwd",
                "/model/model.npz", "/etc/passwd", "/vendor/", "/model//decoder.onnx"):
        assert request(server, "GET", bad)[0] == 404, bad
    assert server.server_address[0] == "127.0.0.1"


def test_log_posts_are_validated(server, run_dir):
    rt = Runtime(run_dir / "decoder.onnx")
    before = len(log_lines(server))
    sel = good_selection(rt)
    bad_bodies = [b"{not json", b'"a string"', json.dumps({**sel, "latent": [1.0]}).encode(),
                  json.dumps({k: v for k, v in sel.items() if k != "cursor_path"}).encode(),
                  json.dumps({**sel, "seconds": "long"}).encode(), json.dumps({**sel, "seconds": -1}).encode(),
                  json.dumps({**sel, "cursor_path": [[1, 2, 3]]}).encode(),
                  json.dumps({**sel, "outputs": [[1, 2, 3]]}).encode(), b"\xff\xfe",
                  json.dumps({**sel, "latent": [1e308, 1e308]}).encode()]
    for body in bad_bodies:
        assert post_log(server, body)[0] == 400, body[:40]
    assert post_log(server, b"x" * 10, **{"Content-Length": str(10 ** 9)})[0] == 413
    assert request(server, "POST", "/elsewhere", json.dumps(sel).encode())[0] == 404
    assert len(log_lines(server)) == before  # nothing appended
    status, body = post_log(server, json.dumps(sel).encode())
    assert status == 200
    lines = log_lines(server)
    assert len(lines) == before + 1
    rec = json.loads(lines[-1])
    assert rec == json.loads(body)["record"] and rec["latent"] == sel["latent"] and rec["host"] == "browser"
    assert activity.validate(rec, rt.latent_dim, rt.shape) is None
    # the record's strands are the decode repaired as artcg generate repairs it
    strands = rt.decode(np.array([sel["latent"]]))[0][0]
    repaired, _ = push_outside(strands, Scalp(rt.scalp_center, rt.scalp_radius), 0.02, 3)
    np.testing.assert_allclose(rec["generative_input"], repaired, atol=2e-6)
    assert rec["path_length_px"] == pytest.approx(2 * np.sqrt(2))


def test_check_selection_and_missing_model(tmp_path):
    assert check_selection([], 2) == "the selection must be a JSON object"
    with pytest.raises(ServeError, match="no decoder.onnx"):
        make_server(tmp_path)


@pytest.mark.browser
def test_page_decodes_like_python_and_logs(server, run_dir, tmp_path):
    missing = browser_prereqs()
    if missing:
        pytest.skip("browser test needs " + ", ".join(missing) + "; bash .ci/extras installs them")
    url = f"http://127.0.0.1:{server.server_address[1]}/"
    before = len(log_lines(server))
    out = run_browser_driver("e2e", tmp_path, url, tmp_path, 60)
    assert not out["errors"], out["errors"]
    os.makedirs(ARTIFACTS, exist_ok=True)
    shutil.copy(tmp_path / "browser.png", os.path.join(ARTIFACTS, "browser.png"))
    rt = Runtime(run_dir / "decoder.onnx")
    st = out["state"]
    strands, _, lik = rt.decode(np.array([st["latent"]], np.float32))
    page = np.asarray(st["strands"], np.float32).reshape(strands.shape)
    assert np.abs(page - strands).max() <= 1e-4 * rt.scalp_radius
    assert st["likelihood"] == pytest.approx(float(lik[0]), abs=1e-5)
    # the page's scalp repair and cards (hair.js) against Python's, on the page's decoded strands
    cfg = resolved(rt.meta["config"])
    r = rt.scalp_radius
    scalp = Scalp(rt.scalp_center, r)
    ours, report = push_outside(page.astype(np.float64)[0], scalp, cfg["generate"]["margin"], cfg["generate"]["smooth"],
                                cfg["generate"]["refine"])
    assert report["inside_before"] > 0  # the repair had something to do at this latent
    repaired = np.asarray(st["repaired"]).reshape(ours.shape)
    assert np.abs(repaired - ours).max() <= 1e-4 * r
    cards = Generator.from_file(run_dir / "decoder.onnx").card_mesh(ours)
    got = st["card_arrays"]
    assert np.array_equal(np.asarray(got["quads"]), cards.quads)
    assert np.abs(np.asarray(got["positions"]).reshape(-1, 3) - cards.vertices).max() <= 1e-4 * r
    assert np.abs(np.asarray(got["normals"]).reshape(-1, 3) - cards.normals).max() <= 1e-3
    assert np.abs(np.asarray(got["uv"]).reshape(-1, 2) - cards.uv).max() <= 1e-5
    assert (cards.strand < 0).any()  # the base cap is in both
    assert np.abs(np.asarray(got["colors"]).reshape(-1, 4) - cards.colors).max() <= 1e-5
    assert np.abs(np.asarray(got["tangents"]).reshape(-1, 4) - cards.tangents).max() <= 1e-3
    # and the comparison catches a port that drifts: a margin 0.01 r off is seen
    drifted, _ = push_outside(page.astype(np.float64)[0], scalp, cfg["generate"]["margin"] + 0.01,
                              cfg["generate"]["smooth"], cfg["generate"]["refine"])
    assert np.abs(repaired - drifted).max() > 1e-4 * r
    assert st["path"] == 60 and st["cards"]["quads"] > 0 and st["obj_lines"] > st["cards"]["vertices"]
    assert out["posts"] == [200] and "kept and logged" in out["status"]
    lines = log_lines(server)
    assert len(lines) == before + 1
    rec = json.loads(lines[-1])
    assert activity.validate(rec, rt.latent_dim, rt.shape) is None and rec["host"] == "browser"
    assert rec["latent"] == out["kept_latent"] and len(rec["cursor_path"]) >= 60
    assert (tmp_path / "hair.glb").read_bytes()[:4] == b"glTF"
    med = float(np.median(st["stats"]["total_ms"]))
    print(f"decode + draw per mouse move (median of {len(st['stats']['total_ms'])}): {med:.2f} ms")


@pytest.mark.browser
def test_generated_glb_shows_its_hair_texture_in_three_js(run_dir, tmp_path):
    """`artcg generate` -> GLB -> three.js GLTFLoader in headless Chromium: textured, alpha-tested, double-sided."""
    missing = browser_prereqs()
    if missing:
        pytest.skip("browser test needs " + ", ".join(missing) + "; bash .ci/extras installs them")
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
    from functools import partial

    from PIL import Image

    from artcg.hosts.cli import main as artcg_main

    rt = Runtime(run_dir / "decoder.onnx")
    site = tmp_path / "site"
    site.mkdir()
    assert artcg_main(["generate", str(run_dir / "decoder.onnx"), "--latent", *map(str, rt.training_latent[0]),
                       "--out", str(site / "hair.glb")]) == 0
    shutil.copy(os.path.join(ROOT, "tests", "browser", "glb_view.html"), site / "view.html")
    os.symlink(os.path.join(ROOT, "web", "node_modules", "three"), site / "three")
    httpd = ThreadingHTTPServer(("127.0.0.1", 0), partial(SimpleHTTPRequestHandler, directory=str(site)))
    threading.Thread(target=httpd.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{httpd.server_address[1]}/view.html?glb=/hair.glb"
        out = run_browser_driver("glb", tmp_path, url, tmp_path)
    finally:
        httpd.shutdown()
        httpd.server_close()
    assert not out["errors"], out["errors"]
    m = out["view"]["material"]
    assert m["map"] and m["mapSize"] == [1024, 1024] and m["doubleSided"] and m["uv"] and m["normals"]
    assert m["alphaTest"] == pytest.approx(0.4) and not m["transparent"] and m["metalness"] == 0
    os.makedirs(ARTIFACTS, exist_ok=True)
    shutil.copy(tmp_path / "glb.png", os.path.join(ARTIFACTS, "glb.png"))
    img = np.asarray(Image.open(tmp_path / "glb.png").convert("RGB"), float)
    background = np.abs(img - [32, 96, 160]).sum(-1) < 30
    hair = img[~background]
    assert len(hair) > 0.02 * background.size  # the hair is there
    # not one flat grey: coloured (red over blue, as the brown texture is) and varied (strands, shading)
    assert (hair[:, 0] - hair[:, 2]).mean() > 10
    assert hair.std(0).mean() > 8 and len(np.unique(hair.astype(int), axis=0)) > 200
    # the alpha texture is visible: background shows between the strands inside the hair's outline
    ys, xs = np.nonzero(~background)
    inner = background[ys.min():ys.max() + 1, xs.min():xs.max() + 1]
    assert 0.05 < inner.mean() < 0.95


class _Sphere:
    """A stand-in decoder for a Generator on the scalp sphere alone (only card_mesh is used), with a root
    grid when ``roots`` (S, 3) is given."""

    latent_dim = 2

    def __init__(self, center, radius, roots=None):
        self.scalp_center, self.scalp_radius, self.config = np.asarray(center, float), float(radius), None
        if roots is not None:
            self.roots = np.asarray(roots, float)


@pytest.mark.browser
def test_page_hair_port_matches_python_on_hard_cases(tmp_path, monkeypatch):
    """hair.js (the page's repair and cards) in Node against Python: through-head chords, curls, hairpins,
    stubs, kinks; crossed cards, level of detail, taper profiles and constant texel density."""
    if shutil.which("node") is None:
        pytest.skip("needs node; bash .ci/extras installs it")
    import artcg.geometry.cards as cardmod
    from artcg.geometry.cards import MIN_WIDTH, hair_cards

    # against the numpy path, the reference (tests/test_jit.py holds the compiled builder to it)
    monkeypatch.setenv("ARTCG_NO_JIT", "1")
    halvings, solve = [], cardmod._halvings  # how often the fold-free pass halves folded quads, per case

    def counted(a, b, e):
        m = solve(a, b, e)
        halvings[-1].extend(m.tolist())
        return m
    monkeypatch.setattr(cardmod, "_halvings", counted)

    rng = np.random.default_rng(4)
    C, R, S, P = np.array([0.0, 1.6, 0.05]), 0.1, 40, 10
    d = rng.normal(size=(S, 3))
    d[:, 1] = np.abs(d[:, 1]) + 0.3
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.linspace(0, 1, P)[None, :, None]
    hang = C + R * (d[:, None] * (1 + 0.1 * t) + np.array([0, -1.8, 0]) * t + 0.3 * rng.normal(size=(S, 1, 3)) * t)
    a = np.linspace(0, 5 * np.pi, P)
    curl = C + R * (d[:5, None] * 1.02 + 0.04 * np.stack([np.cos(a), np.sin(a), 0 * a], -1)[None] * t[0])
    hang[:5] = curl                                                   # tight curls
    hang[5, 4:] = hang[5, 3] + (hang[5, 3] - hang[5, 2]) * np.arange(-1, -7, -1)[:, None]  # a hairpin
    hang[6] = hang[6, 0] + 0.02 * (hang[6] - hang[6, 0])             # a stub
    hang[7] = hang[7, 0]                                              # no hair
    # kinky hair: random walks off the scalp, whose cards fold where card_widths' limits are not enough,
    # so the fold-free pass narrows some quads several halvings at once (checked below)
    kink = np.random.default_rng(5)
    d2 = kink.normal(size=(30, 3))
    d2[:, 1] = np.abs(d2[:, 1]) + 0.3
    d2 /= np.linalg.norm(d2, axis=1, keepdims=True)
    walk = np.cumsum(kink.normal(size=(30, P - 1, 3)) * 0.08 * R, 1) + 0.05 * R * d2[:, None] * np.arange(1, P)[:, None]
    hang = np.concatenate([hang, C + R * d2[:, None] + np.concatenate([np.zeros((30, 1, 3)), walk], 1)])
    S = len(hang)
    cases = [
        {"margin": 0.02, "smooth": 3, "min_length": 0.08,
         "cards": {"width": 0.15, "tip": 0.25, "profile": "linear", "segments": 0, "crossed": False, "v_scale": "card"}},
        {"margin": 0.05, "smooth": 0, "min_length": 0.01, "refine": 1,  # the repair on the strands' own segments
         "cards": {"width": 0.3, "tip": 0.5, "profile": "quadratic", "segments": 4, "crossed": True,
                   "v_scale": "longest"}},
        # hair-thin cards: their tips fall under cards.MIN_WIDTH and end in points
        {"margin": 0.02, "smooth": 3, "min_length": 0.08,
         "cards": {"width": 0.004, "tip": 0.1, "profile": "linear", "segments": 0, "crossed": False,
                   "v_scale": "card"}},
        # the whole card mesh, as Generator.card_mesh builds it on the sphere: the layers (guides and children
        # with clumps, shortened and resampled under-layer cards, a seeded island per card, tucked and tapered
        # roots, shades), root shade and tangents, the base cap; at each level of detail
        *({"margin": 0.02, "smooth": 3, "min_length": 0.08, "lod": lod,
           "cards": {"width": 0.15, "tip": 0.25, "profile": "linear", "segments": 0, "crossed": False,
                     "v_scale": "longest", "cap": True, "cap_offset": 0.01, "root_shade": 0.55, "tuck": 0.03,
                     "root_width": 0.6}} for lod in range(3)),
    ]
    plans = {}
    for case in cases:  # the plans (children's places and islands) as the page gets them from the server
        if "cap" in case["cards"]:
            cfg = resolved({"cards": case["cards"], "repair": {"min_length": case["min_length"]}})
            gen = Generator(_Sphere(C, R, hang[:, 0]), cfg)
            plans[case["lod"]] = gen, gen.card_plan(case["lod"])
            case["plans"] = [p.as_json() for p in plans[case["lod"]][1]]
            case["cards"] = {**cfg["cards"], "layers": None}  # (the page reads the plans, not the layer tables)
    assert sum(len(p.neighbours) for p in plans[0][1]) > 200 and not any(len(p.neighbours) for p in plans[2][1])
    (tmp_path / "in.json").write_text(json.dumps({"S": S, "P": P, "C": C.tolist(), "R": R,
                                                   "strands": hang.ravel().tolist(), "cases": cases}))
    res = subprocess.run(["node", os.path.join(ROOT, "tests", "browser", "hair_parity.mjs"), str(tmp_path / "in.json"),
                          str(tmp_path / "out.json")], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    for case, got in zip(cases, json.loads((tmp_path / "out.json").read_text())):
        ours, report = push_outside(hang, Scalp(C, R), case["margin"], case["smooth"], case.get("refine", REFINE))
        assert report["inside_before"] > 0.05
        assert np.abs(np.asarray(got["repaired"]).reshape(ours.shape) - ours).max() <= 1e-9
        for key in ("inside_before", "inside_after", "segments_inside_after", "strands_shortened"):
            assert got["report"][key] == pytest.approx(report[key]), key
        c = case["cards"]
        halvings.append([])
        if "cap" in c:
            cards = plans[case["lod"]][0].card_mesh(ours, case["lod"])
            assert (cards.strand < 0).any() and cards.colors is not None
            if case["lod"] == 0:  # children, clumped, with several islands and shades: all compared
                assert cards.strand.max() + 1 > 1.5 * (cards.width.shape[0])
                assert len(np.unique(cards.uv[:, 0])) >= 8 and len(np.unique(cards.colors[:, 0])) > 20
            np.testing.assert_allclose(np.asarray(got["colors"]).reshape(-1, 4), cards.colors, atol=1e-5)
            np.testing.assert_allclose(np.asarray(got["tangents"]).reshape(-1, 4), cards.tangents, atol=1e-3)
        else:
            cards = hair_cards(ours, C, R, c["width"], c["tip"], c["profile"], c["segments"] or None, c["crossed"],
                               case["min_length"], c["v_scale"])
        assert np.array_equal(np.asarray(got["quads"]), cards.quads)
        if c["width"] < 0.01:  # the case that reaches the floor
            assert (cards.width == 0).any() and (cards.width[cards.width > 0] >= MIN_WIDTH * R).all()
        assert np.abs(np.asarray(got["positions"]).reshape(-1, 3) - cards.vertices).max() <= 1e-5 * R  # float32
        # (Python builds cards in float32, the port in doubles: normals of thin, turning quads round most)
        assert np.abs(np.asarray(got["normals"]).reshape(-1, 3) - cards.normals).max() <= 1e-4
        assert np.abs(np.asarray(got["uv"]).reshape(-1, 2) - cards.uv).max() <= 1e-6
    assert max(halvings[0]) >= 3  # the fold-free narrowing by several halvings at once is compared too
