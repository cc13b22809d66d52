"""benchmarks/showthrough.py: the scalp show-through and drawn IoU of ../shared/fidelity.md, checked as a measure.

Headless Debian Chromium with three.js 0.187 (``bash .ci/extras``); the MakeHuman cases also need ../shared.
Without them these tests skip, naming what is missing.

* Synthetic scenes with known answers: a cube head, a larger cube shell as the "source hair" (so C is the
  whole head in every view), and generated "hair" that covers exactly half of it, or all of it with half
  of its texture's alpha below the cutoff, or all of it blended at alpha 0.25.
* The shared sources themselves written as opaque GLBs score (fidelity.md) ~0.001 and a drawn IoU of ~1
  against themselves; the same source with every other quad removed scores clearly
  higher, so the measure sees holes.
"""

import os

import numpy as np
import pytest
import trimesh
from PIL import Image
from trimesh.visual.material import PBRMaterial

from benchmarks.mip_coverage import plain_glb, quad
from benchmarks.showthrough import VIEWS, measure, prerequisites, source_glb

pytestmark = pytest.mark.browser

# half-size of the head cube and of the source shell around it (mesh units)
HEAD, SHELL = 1.0, 1.1


@pytest.fixture(scope="module")
def chromium():
    missing = prerequisites()
    if missing:
        pytest.skip("the show-through measure needs " + ", ".join(missing) + " (bash .ci/extras installs them)")


def half_shell():
    """The x >= 0 half of the source shell: its front, back, top and bottom halves and its whole +X face."""
    s = SHELL
    return [quad([[0, -s, s], [s, -s, s], [s, s, s], [0, s, s]]),            # front (+Z), x in [0, s]
            quad([[0, -s, -s], [0, s, -s], [s, s, -s], [s, -s, -s]]),        # back (-Z)
            quad([[0, s, -s], [0, s, s], [s, s, s], [s, s, -s]]),            # top (+Y)
            quad([[0, -s, -s], [s, -s, -s], [s, -s, s], [0, -s, s]]),        # bottom
            quad([[s, -s, -s], [s, s, -s], [s, s, s], [s, -s, s]])]          # +X, whole


def front_sheet():
    """One quad just over the source shell's front face, the whole face, uv 0..1 across x and y."""
    s = SHELL
    return [quad([[-s, -s, s], [s, -s, s], [s, s, s], [-s, s, s]], uv=np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]))]


@pytest.fixture(scope="module")
def synthetic(chromium, tmp_path_factory):
    """The measure of three generated GLBs over the cube head, against the cube shell as the source."""
    tmp = tmp_path_factory.mktemp("showthrough")
    head = trimesh.creation.box(extents=[2 * HEAD] * 3)
    source = trimesh.creation.box(extents=[2 * SHELL] * 3)
    opaque = PBRMaterial(doubleSided=True, baseColorFactor=[255, 255, 255, 255])
    # a 64 x 64 texture, alpha 0 on its left half (u < 0.5), 255 on its right half; alpha test at 0.5
    alpha = np.zeros((64, 64, 4), np.uint8)
    alpha[..., :3] = 200
    alpha[:, 32:, 3] = 255
    masked = PBRMaterial(doubleSided=True, baseColorTexture=Image.fromarray(alpha, "RGBA"), alphaMode="MASK",
                         alphaCutoff=0.5)
    blended = PBRMaterial(doubleSided=True, baseColorFactor=[255, 255, 255, 64], alphaMode="BLEND")
    jobs = [{"name": "half shell", "glb": plain_glb(tmp / "half.glb", half_shell(), opaque), "source": source},
            {"name": "masked sheet", "glb": plain_glb(tmp / "masked.glb", front_sheet(), masked), "source": source},
            {"name": "blended sheet", "glb": plain_glb(tmp / "blend.glb", front_sheet(), blended), "source": source},
            {"name": "source", "glb": plain_glb(tmp / "shell.glb", [quad(c) for c in _shell_faces()], opaque),
             "source": source}]
    return {r["name"]: r for r in measure(jobs, head)}


def _shell_faces():
    s = SHELL
    return [[[-s, -s, s], [s, -s, s], [s, s, s], [-s, s, s]], [[-s, -s, -s], [-s, s, -s], [s, s, -s], [s, -s, -s]],
            [[-s, s, -s], [-s, s, s], [s, s, s], [s, s, -s]], [[-s, -s, -s], [s, -s, -s], [s, -s, s], [-s, -s, s]],
            [[s, -s, -s], [s, s, -s], [s, s, s], [s, -s, s]], [[-s, -s, -s], [-s, -s, s], [-s, s, s], [-s, s, -s]]]


def test_half_covered_head_shows_half_its_scalp(synthetic):
    r = synthetic["half shell"]
    # every view sees the whole head under the source shell, so C = H
    for v in VIEWS:
        assert r["views"][v]["C"] == r["views"][v]["H"] > 1000, v
    per_view = {v: r["views"][v]["showthrough"] for v in VIEWS}
    # front, back, top: the x >= 0 half covered; left (from +X): the whole +X face; right (from -X): the
    # +X face is behind the head, so nothing covers it
    expected = {"front": 0.5, "back": 0.5, "top": 0.5, "left": 0.0, "right": 1.0}
    for v in VIEWS:
        assert per_view[v] == pytest.approx(expected[v], abs=0.01), (v, per_view)
    assert r["showthrough"] == pytest.approx(0.5, abs=0.01)
    # drawn IoU (hair only, no head): half of the shell's square in front/back/top, all of it from the sides
    ious = {v: r["views"][v]["iou"] for v in VIEWS}
    for v, want in {"front": 0.5, "back": 0.5, "top": 0.5, "left": 1.0, "right": 1.0}.items():
        assert ious[v] == pytest.approx(want, abs=0.01), (v, ious)


def test_texture_alpha_and_blending_count(synthetic):
    masked, blended = synthetic["masked sheet"], synthetic["blended sheet"]
    assert masked["materials"][0]["alphaTest"] == pytest.approx(0.5) and masked["materials"][0]["map"]
    assert blended["materials"][0]["transparent"]
    # the front sheet covers the whole front, its texture's left half is cut away by the alpha test
    assert masked["views"]["front"]["showthrough"] == pytest.approx(0.5, abs=0.01)
    # blended at alpha 64/255 everywhere: coverage 0.25 over the whole front
    assert blended["views"]["front"]["showthrough"] == pytest.approx(1 - 64 / 255, abs=0.01)
    # the sheet is behind the head from the back, edge-on from the sides and the top: nothing covered there
    for r in (masked, blended):
        for v in ("back", "left", "right", "top"):
            assert r["views"][v]["showthrough"] == pytest.approx(1.0, abs=0.01), (r["name"], v)


def test_source_shell_covers_everything(synthetic):
    r = synthetic["source"]
    assert r["showthrough"] < 1e-3 and r["iou"] > 0.999


def every_other_quad(mesh):
    """The source surface with every other quad (in the file's order, so along each card) removed, its
    triangles kept: a trimesh.Trimesh with holes all over the hair. (Every other connected piece is not
    enough: short01's 200 pieces overlap so much that half of them still hide the scalp, 0.13 %.)"""
    from artcg.extraction.fidelity import source_surface

    surf = source_surface(mesh)
    q = len(np.asarray(mesh.quads).reshape(-1, 4))
    half = np.arange(q) % 2 == 0  # source_surface splits quad k into faces k and q + k
    keep = np.concatenate([half, half, np.ones(len(surf.faces) - 2 * q, bool)])
    return trimesh.Trimesh(surf.vertices, surf.faces[keep], process=False)


HOLED = ("short01", "bob01", "long01")  # the shortest, a bob and the longest style


@pytest.mark.makehuman
def test_shared_sources_score_themselves_and_holes_show(chromium, makehuman, tmp_path):
    from artcg.config import load_config
    from artcg.geometry.mesh import load_mesh
    from artcg.geometry.scalp import reference_head

    files, head_path = makehuman
    cfg = load_config()
    head = reference_head(head_path, cfg)
    jobs = []
    for path in files:
        name = os.path.splitext(os.path.basename(path))[0]
        mesh = load_mesh(path, cfg["mesh"]["up"])
        glb = tmp_path / f"{name}.glb"
        source_glb(mesh, glb)
        jobs.append({"name": name, "glb": str(glb), "source": mesh})
        if name in HOLED:
            holed_glb = tmp_path / f"{name}_holed.glb"
            source_glb(every_other_quad(mesh), holed_glb)
            jobs.append({"name": name + " holed", "glb": str(holed_glb), "source": mesh})
    results = {r["name"]: r for r in measure(jobs, head)}
    assert len(files) == 8
    for path in files:
        name = os.path.splitext(os.path.basename(path))[0]
        r = results[name]
        # fidelity.md: the source mesh itself scores 0.001 by this measure; drawn IoU against itself is 1
        assert r["showthrough"] <= 0.002, (name, r["showthrough"])
        assert r["iou"] >= 0.995, (name, r["iou"])
        if name in HOLED:
            # measured 0.42, 0.31, 0.27 (short01, bob01, long01): far above the 2 % target
            h = results[name + " holed"]
            assert h["showthrough"] > max(0.1, 50 * r["showthrough"]), (name, h["showthrough"], r["showthrough"])
            assert h["iou"] < r["iou"] - 0.05, (name, h["iou"], r["iou"])


def test_baked_atlas_keeps_each_islands_coverage_far_away(chromium):
    """One card per island drawn at 512, 128, 64 and 32 pixels (coarser mip levels as it gets farther):
    the MASK atlas's baked alpha (artcg.geometry.material.keep_coverage) shows about the share of texels
    that pass at full resolution; the unbaked one loses sparse strands and flyaways."""
    from artcg.geometry.material import HairMaterial
    from benchmarks.mip_coverage import island_cards

    material = HairMaterial((0.23, 0.15, 0.1), (0.55, 0.42, 0.28), "MASK", 0.4)
    cards = island_cards(material, (512, 128, 64, 32), islands=("clump", "sparse", "flyaway"))
    baked, raw = cards["baked"], cards["raw"]
    # measured (vs base): sparse 1.35 0.77 0.54 0.01 -> 0.92 0.89 0.73 0.15, flyaway 1.43 0 0 0 -> 0.93 1.29
    # 0.79 0; the clumps are not baked (1.25 1.25 1.22 1.20: they never fade)
    for size in (512, 128, 64):
        assert 0.65 < baked["sparse"][size]["vs_base"] < 1.2, (size, baked["sparse"])
        assert baked["clump"][size]["vs_base"] > 0.9, (size, baked["clump"])
    assert 0.5 < baked["flyaway"][128]["vs_base"] < 1.5 and baked["flyaway"][64]["vs_base"] > 0.5, baked["flyaway"]
    assert raw["sparse"][64]["vs_base"] < 0.6 and raw["flyaway"][128]["vs_base"] < 0.1, raw
