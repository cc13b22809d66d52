"""The Blender add-on in real Blender (bpy 5.0.1 as a module, in its own venv: bpy pins numpy 1.26).

The Blender Python is ARTCG_BLENDER_PYTHON, else .venv-blender/bin/python in the
checkout (``.ci/run`` makes it: ``pip install bpy==5.0.1 onnxruntime``). Without
it these tests skip, saying so.
"""

import json
import os
import subprocess

import numpy as np
import pytest

from conftest import small_decoder
from artcg.hosts import activity
from artcg.runtime.generator import Generator
from artcg.config import resolved
from artcg.runtime.decoder import Runtime
from artcg.geometry.scalp import Scalp
from artcg.geometry.scalp_repair import push_outside

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

pytestmark = pytest.mark.blender


def blender_python():
    exe = os.environ.get("ARTCG_BLENDER_PYTHON") or os.path.join(ROOT, ".venv-blender", "bin", "python")
    if not os.path.isfile(exe):
        return None, f"no Blender Python at {exe} (bash .ci/extras installs bpy==5.0.1 and onnxruntime there)"
    probe = subprocess.run([exe, "-c", "import bpy, onnxruntime"], capture_output=True, text=True)
    if probe.returncode:
        return None, f"{exe} cannot import bpy and onnxruntime: {probe.stderr.strip()[-200:]}"
    return exe, ""


@pytest.fixture(scope="module")
def blender_run(tmp_path_factory):
    exe, why = blender_python()
    if exe is None:
        pytest.skip(why)
    run, _, _ = small_decoder(tmp_path_factory, 6, 2)
    out = tmp_path_factory.mktemp("blender")
    res = subprocess.run([exe, os.path.join(ROOT, "tests", "blender_driver.py"), str(run / "decoder.onnx"), str(out)],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    geometry = dict(np.load(out / "geometry.npz"))
    return result, geometry, run / "decoder.onnx"


def test_registers_loads_and_reports_missing_models(blender_run):
    result, _, _ = blender_run
    assert result["blender"].startswith("5.0") and result["registered"]
    name = result["image"][0]
    assert result["load"] == ["FINISHED"] and name.startswith("decoder_manifold-") and name.endswith(".png")
    assert "no such decoder file" in result["missing_model"] and "Traceback" not in result["missing_model"]
    assert result["torch_loaded"] is False


def test_curves_and_mesh_match_the_decoder(blender_run):
    _, geo, decoder = blender_run
    rt = Runtime(decoder)
    strands, _, _ = rt.decode(geo["latent"][None].astype(np.float32))
    cfg = resolved(rt.meta["config"])
    repaired, _ = push_outside(strands[0], Scalp(rt.scalp_center, rt.scalp_radius), cfg["generate"]["margin"],
                               cfg["generate"]["smooth"])
    cfg["cards"].update(width=0.12, tip=0.3)  # the driver's panel settings over the decoder's config
    cards = Generator(rt, cfg).card_mesh(repaired)  # the cards and the base cap, as every host builds them
    assert (cards.strand < 0).any()
    tol = 1e-5 * rt.scalp_radius + 1e-6  # Blender stores float32 positions
    assert geo["strands"].shape == repaired.shape
    assert np.abs(geo["strands"] - repaired).max() < tol
    assert np.abs(geo["vertices"] - cards.vertices).max() < tol
    np.testing.assert_array_equal(geo["quads"], cards.quads)
    np.testing.assert_allclose(geo["uv_loops"], cards.uv[cards.quads.ravel()], atol=1e-6)
    assert (np.diff(geo["radius"], axis=1) <= 1e-9).all()  # tapered curves


def test_activity_log_is_the_one_schema(blender_run):
    result, geo, decoder = blender_run
    log = result["log"]
    assert len(result["logs"]) == 1 and log is not None
    rt = Runtime(decoder)
    assert activity.validate(log, rt.latent_dim, rt.shape) is None and log["host"] == "blender"
    assert log["host_stats"]["updates"] > 0
    path = np.array(log["cursor_path"])
    np.testing.assert_allclose(path, geo["path"])
    assert log["path_length_px"] == pytest.approx(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert np.asarray(log["generative_input"]).shape == geo["strands"].shape
    np.testing.assert_allclose(log["latent"], geo["latent"])
    assert result["confirm"] == ["FINISHED"] and result["pass_through"] == ["PASS_THROUGH"]


def test_cancel_and_threshold_restore(blender_run):
    result, _, _ = blender_run
    for key, moved, returned, restored in result["esc"]:
        assert moved and returned == ["CANCELLED"] and restored, key
    assert result["low_likelihood"] < 0.999
    assert result["threshold_confirm"] == ["CANCELLED"] and result["threshold_restored"]
    assert "below the threshold" in result["threshold_status"] and result["logs_after"] == 1
    assert result["cards_only_cancel"] == "cancelled"


def test_unregister_leaves_nothing(blender_run):
    result, _, _ = blender_run
    assert result["unregistered"]


def test_update_rate_is_measured(blender_run):
    result, _, _ = blender_run
    assert result["updates_per_second"] > 0 and np.isfinite(result["update_ms_median"])


def test_generated_glb_opens_in_blender_with_the_hair_material(blender_run, tmp_path):
    """`artcg generate` -> GLB -> Blender 5.0's glTF importer: the texture's colour and alpha drive the BSDF."""
    from artcg.hosts.cli import main as artcg_main

    _, _, decoder = blender_run
    exe, _ = blender_python()
    rt = Runtime(decoder)
    glb = tmp_path / "hair.glb"
    assert artcg_main(["generate", str(decoder), "--latent", *map(str, rt.training_latent[0]),
                       "--out", str(glb)]) == 0
    res = subprocess.run([exe, os.path.join(ROOT, "tests", "blender_glb.py"), str(glb), str(tmp_path / "glb.json")],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    r = json.loads((tmp_path / "glb.json").read_text())
    # one object per level of detail (Blender's importer does not read MSFT_lod: the coarser levels come in as
    # objects of their own), the finest first
    assert r["import"] == ["FINISHED"] and r["meshes"] == 3 and r["material"] == "artcg_hair"
    assert r["names"][0] == "artcg_hair_lod0" and r["faces_per_mesh"] == sorted(r["faces_per_mesh"], reverse=True)
    assert r["images"] == [[1024, 1024]]  # the atlas
    assert "TEX_IMAGE" in r["base_color_from"] and "TEX_IMAGE" in r["alpha_from"]  # alpha from the texture
    assert r["color_attributes"], r  # COLOR_0: darker roots, the base cap's soft edge
    assert r["anisotropic"] and r["anisotropic"] > 0 or r["anisotropic_from"], r  # KHR_materials_anisotropy
    assert r["render_method"] in ("DITHERED", "BLENDED") and r["backface_culling"] is False  # double-sided
    assert r["roughness"] == pytest.approx(0.65, abs=1e-3) and r["uv_layers"] == 1 and r["faces"] > 0


def test_the_panel_and_the_material_come_from_the_decoder(blender_run):
    """No defaults of the add-on's own: the decoder's config sets the panel, its texture the card material."""
    result, _, decoder = blender_run
    rt = Runtime(decoder)
    cfg = resolved(rt.meta["config"])
    width, tip, profile, margin = result["settings_on_load"]
    assert width == pytest.approx(cfg["cards"]["width"]) and tip == pytest.approx(cfg["cards"]["tip"])
    assert profile == cfg["cards"]["profile"] and margin == pytest.approx(cfg["generate"]["margin"])
    m = result["material"]
    texture = f"TEX_IMAGE:{os.path.basename(rt.hair_texture_path())}"
    # the atlas times the vertex colours (COLOR_0: darker roots, the base cap's soft edge in alpha)
    assert sorted(m["base_color_from"]) == sorted(["VECT_MATH", texture, "VERTEX_COLOR"])
    assert sorted(m["alpha_from"]) == sorted(["MATH", "MATH", texture, "VERTEX_COLOR"])  # clipped at the cutoff (MASK)
    assert m["color_attributes"] == ["COLOR_0"]
    assert m["anisotropic"] == pytest.approx(cfg["cards"]["anisotropy"]) and m["tangent_from"] == ["TANGENT"]
    assert m["render_method"] == "DITHERED" and m["backface_culling"] is False
    assert m["roughness"] == pytest.approx(cfg["cards"]["roughness"], abs=1e-6)


def test_the_experiment_runs_in_the_modal_operator(blender_run):
    """Select latent with 2 experiment targets: each is shown as hair beside the live hair, one click per
    trial logs a record with its target, session and trial; then the target hair is removed."""
    out, _, decoder = blender_run
    e = out["experiment"]
    assert e["shown"][0]["exists"] and [s["trial"] for s in e["shown"]] == [0, 1]
    assert all(s["vertices"] > 0 for s in e["shown"]) and "target 1 of 2" in e["shown"][0]["status"]
    assert e["steps"] == [["RUNNING_MODAL"], ["FINISHED"]] and not e["target_left"]
    assert "experiment done" in e["status"]
    logs = sorted(e["logs"], key=lambda r: r["trial"])
    assert [r["trial"] for r in logs] == [0, 1] and len({r["session"] for r in logs}) == 1
    for rec, target in zip(logs, e["targets"]):
        assert rec["host"] == "blender" and rec["target_pixel"] == target["pixel"]
        assert rec["target_latent"] == target["latent"]
    # the same targets the browser would show for this decoder and seed
    from artcg.hosts.experiment import choose_targets
    from artcg.runtime.source import Source
    assert choose_targets(Source(decoder), 2, 5) == e["targets"]

