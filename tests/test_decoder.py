"""ONNX export: graph rules, metadata, parity gate, dynamic batch; the torch-free runtime."""

import os
import subprocess
import sys

import numpy as np
import onnx
import pytest
from PIL import Image

import export as export_cli
from artcg.config import load_config
from artcg.files import InputError
from artcg.extraction.dataset import synthetic_dataset
from artcg.model.export import FORBIDDEN_OPS, OPSET, ExportError, export
from artcg.model.hair_model import save_model
from artcg.model.training import train_model
from artcg.runtime.decoder import BATCH_CHUNK, Runtime

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A small trained model (q = 3, matern52+linear+bias) saved as a run directory."""
    cfg = load_config(os.path.join(ROOT, "configs", "small.toml"))
    cfg["train"].update(kernel="matern52+linear+bias", latent_dim=3, adam_iters=30, lbfgs_iters=150)
    ds, _ = synthetic_dataset(tmp_path_factory.mktemp("synth"), 7, 5, cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    out = tmp_path_factory.mktemp("run")
    save_model(model, out)
    return out, model


@pytest.fixture(scope="module")
def exported(run_dir):
    out, model = run_dir
    path = out / "decoder.onnx"
    assert export_cli.main([str(out)]) == 0
    return path, model


def test_graph_is_standard_onnx(exported):
    path, _ = exported
    proto = onnx.load(path)
    onnx.checker.check_model(proto, full_check=True)
    ops = {n.op_type for n in proto.graph.node}
    assert not ops & FORBIDDEN_OPS and all(n.domain in ("", "ai.onnx") for n in proto.graph.node)
    assert max(o.version for o in proto.opset_import if o.domain in ("", "ai.onnx")) >= OPSET
    assert [i.name for i in proto.graph.input] == ["latent"]
    assert [o.name for o in proto.graph.output] == ["strands", "variance", "likelihood", "plausibility"]


def test_metadata_is_enough_for_a_host(exported):
    path, model = exported
    rt = Runtime(path)
    assert rt.latent_dim == 3 and rt.shape == model.shape and rt.names == model.names
    np.testing.assert_allclose(rt.roots, model.roots, atol=1e-6)
    np.testing.assert_allclose(rt.training_latent, model.X, atol=1e-8)
    assert rt.scalp_radius == model.scalp_radius
    for key in ("artcg_version", "kernel", "likelihood_definition", "manifold_pixel_mapping"):
        assert rt.meta[key]
    # the manifold image sits beside the decoder, and the pixel mapping places the training points on it
    img = np.asarray(Image.open(rt.manifold_image_path()).convert("RGB"), float)
    assert img.shape[:2] == (rt.meta["manifold"]["size"],) * 2
    dims = rt.meta["manifold"]["dims"]
    for z in rt.training_latent:
        u, v = rt.latent_to_pixel(z)
        back = rt.pixel_to_latent(u, v)
        np.testing.assert_allclose(back[dims], z[dims], atol=1e-9)
        r, g, b = img[int(v), int(u)]
        assert r > g + 60 and r > b + 60  # the red training-point marker


@pytest.mark.parametrize("batch", [1, 7, 1000])
def test_onnx_matches_torch_with_a_dynamic_batch(exported, batch):
    path, model = exported
    z = np.random.default_rng(batch).normal(0, 2, (batch, 3))
    strands, variance, likelihood = Runtime(path).decode(z)
    ref = model.predict(z)
    assert strands.shape == (batch, *model.shape, 3) and variance.shape == likelihood.shape == (batch,)
    assert np.abs(strands - ref[0]).max() <= 1e-4 * model.scalp_radius
    np.testing.assert_allclose(likelihood, ref[2], atol=1e-5)
    np.testing.assert_allclose(variance, ref[1], rtol=1e-3, atol=1e-9 * model.scale ** 2)


def test_float64_export_is_tighter(run_dir, tmp_path):
    _, model = run_dir
    r32 = export(model, tmp_path / "a.onnx", "float32", manifold_png=False)
    r64 = export(model, tmp_path / "b.onnx", "float64", manifold_png=False)
    assert r64["max_strand_error_radii"] < r32["max_strand_error_radii"] <= 1e-4
    assert Runtime(tmp_path / "b.onnx").decode(np.zeros(3))[0].dtype == np.float64


@pytest.mark.parametrize("kernel", ["linear", "linear+bias"])
def test_an_affine_kernel_exports_in_float32(kernel, tmp_path):
    """k(x, X) of a linear kernel grows with |x| and the whitened factor with 1 / sqrt(noise): in float32
    their products cancelled to weights in [0, 1] with 3.6e-3 r of error on the default data, and the
    parity gate refused the export. The decoder composes those products at export instead."""
    cfg = load_config(os.path.join(ROOT, "configs", "small.toml"))
    cfg["train"].update(kernel=kernel, latent_dim=2, adam_iters=30, lbfgs_iters=100)
    ds, _ = synthetic_dataset(tmp_path / "synth", 7, 5, cfg)
    model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
    r = export(model, tmp_path / "a.onnx", "float32", manifold_png=False)
    assert r["max_strand_error_radii"] <= 2e-5 and r["max_likelihood_error"] <= 1e-5
    strands, _, lik = Runtime(tmp_path / "a.onnx").decode(model.X)
    ref, _, ref_lik = model.predict(model.X)
    assert np.abs(strands - ref).max() <= 2e-5 * model.scalp_radius and np.abs(lik - ref_lik).max() <= 1e-5


def test_parity_gate_refuses_to_write(run_dir, tmp_path, capsys):
    out, model = run_dir
    target = tmp_path / "refused.onnx"
    with pytest.raises(ExportError, match="parity check failed"):
        export(model, target, "float32", tolerance=0.0)
    assert export_cli.main([str(out), "--out", str(target), "--tolerance", "0"]) == 1
    assert "scalp radii" in capsys.readouterr().err
    assert not target.exists() and os.listdir(tmp_path) == []


def test_runtime_rejects_bad_input(exported, tmp_path):
    path, _ = exported
    rt = Runtime(path)
    with pytest.raises(ValueError, match=r"latent must be \(B, 3\)"):
        rt.decode(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="NaN or infinite"):
        rt.decode([[0.0, np.nan, 1.0]])
    with pytest.raises(TypeError, match="real numbers"):
        rt.decode(np.array([["a", "b", "c"]]))
    with pytest.raises(TypeError, match="real numbers"):
        rt.decode(np.zeros((1, 3), complex))
    with pytest.raises(InputError, match="no such decoder"):
        Runtime(tmp_path / "missing.onnx")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"not a graph")
    with pytest.raises(ValueError, match="cannot load"):
        Runtime(junk)


def test_runtime_batches_in_chunks_without_seams(exported):
    path, _ = exported
    rt = Runtime(path)
    z = np.random.default_rng(3).normal(0, 1, (2 * BATCH_CHUNK + 3, 3))
    strands, variance, likelihood = rt.decode(z)
    for i in (0, BATCH_CHUNK - 1, BATCH_CHUNK, 2 * BATCH_CHUNK + 2):
        one = rt.decode(z[i])
        np.testing.assert_allclose(strands[i], one[0][0], rtol=1e-6, atol=1e-6)
        assert variance[i] == pytest.approx(one[1][0], rel=1e-5) and likelihood[i] == pytest.approx(one[2][0], abs=1e-6)


def test_runtime_refuses_outputs_that_disagree_with_the_metadata(exported, tmp_path):
    """A graph whose outputs are not (B, S, P, 3), (B,), (B,) is refused, naming the file."""
    from onnx import TensorProto, helper

    path, _ = exported
    real = onnx.load(path)
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    graph = helper.make_graph(
        [helper.make_node("Identity", ["latent"], ["strands"]),
         helper.make_node("ReduceSum", ["latent", "axes"], ["variance"], keepdims=0),
         helper.make_node("ReduceSum", ["latent", "axes"], ["likelihood"], keepdims=0)],
        "wrong", [helper.make_tensor_value_info("latent", TensorProto.FLOAT, ["B", 3])],
        [helper.make_tensor_value_info(n, TensorProto.FLOAT, None) for n in ("strands", "variance", "likelihood")],
        initializer=[axes])
    bad = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)])
    bad.ir_version = real.ir_version
    for entry in real.metadata_props:
        bad.metadata_props.add(key=entry.key, value=entry.value)
    target = tmp_path / "wrong.onnx"
    target.write_bytes(bad.SerializeToString())
    with pytest.raises(ValueError, match=r"wrong\.onnx: the graph returned outputs of shapes"):
        Runtime(target).decode(np.zeros(3))


def test_runtime_imports_no_torch(exported):
    path, _ = exported
    code = ("import sys; from artcg.runtime.decoder import Runtime; "
            f"s, v, l = Runtime({str(path)!r}).decode([[0.0, 0.0, 0.0]]); "
            "assert s.shape[0] == 1; bad = [m for m in ('torch', 'trimesh', 'scipy') if m in sys.modules]; "
            "assert not bad, bad; print('ok')")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_export_cli_errors_on_a_non_run(tmp_path, capsys):
    assert export_cli.main([str(tmp_path)]) == 1
    assert "is this a run directory" in capsys.readouterr().err


def test_a_decoder_always_sees_its_own_images(run_dir, tmp_path, monkeypatch):
    """Images are named by content and written first: an export killed before the decoder lands leaves the
    old decoder with its old images; a finished one removes them."""
    import artcg.model.export as dec
    from artcg.files import atomic_write as real_write

    _, model = run_dir
    target = tmp_path / "decoder.onnx"
    export(model, target)
    old = Runtime(target)
    old_images = {os.path.basename(old.manifold_image_path()), os.path.basename(old.hair_texture_path())}
    assert old_images == {p.name for p in tmp_path.glob("*.png")}
    model.config = {**model.config, "cards": {**model.config["cards"], "color": "#ff0000"}}  # a new texture

    def killed(path, write, suffix=""):
        if str(path).endswith(".onnx"):
            raise KeyboardInterrupt("killed")
        return real_write(path, write, suffix)
    monkeypatch.setattr(dec, "atomic_write", killed)
    with pytest.raises(KeyboardInterrupt):
        export(model, target)
    still = Runtime(target)
    assert os.path.isfile(still.manifold_image_path()) and os.path.isfile(still.hair_texture_path())
    assert {os.path.basename(still.hair_texture_path())} <= old_images  # the old decoder, its old images
    monkeypatch.setattr(dec, "atomic_write", real_write)
    export(model, target)
    new = Runtime(target)
    left = {p.name for p in tmp_path.glob("*.png")}
    assert left == {os.path.basename(new.manifold_image_path()), os.path.basename(new.hair_texture_path())}
    assert os.path.basename(new.hair_texture_path()) not in old_images
