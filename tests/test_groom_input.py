"""Strand grooms in (issue 32): .usda / .abc curves as training data: artcg's guides at their grid roots as they
are, other curves straight to root selection and resampling on the scalp grid; bad grooms each refused with the file named while the batch finishes the rest; the 8
MakeHuman styles trained from curve grooms match the mesh-trained model (their grooms extract back to the
same strands, so the two trainings see the same data)."""

import os

import numpy as np
import pytest

from artcg.config import load_config
from artcg.extraction.dataset import describe, extract
from artcg.geometry.children import arc_parameter
from artcg.geometry.groom import GroomError, Groom, read_curves, write_abc, write_usd

pytest.importorskip("pxr", reason="usd-core is in the test extra: pip install -e '.[test]'")
pytest.importorskip("alembic3d", reason="alembic3d is in the test extra: pip install -e '.[test]'")
from pxr import Usd, UsdGeom, Vt  # noqa: E402

from conftest import ROOT, synthetic_meshes, synthetic_set  # noqa: E402


def guides_groom(strands, real, center, meters_per_unit=1.0):
    """A groom of a dataset style's real strands only (no children): what a curve tool would hold."""
    s = np.asarray(strands, np.float64)[real]
    t = arc_parameter(s)
    n = len(s)
    return Groom(s, 0.01 * (1 - 0.75 * t), t, np.zeros((n, 2)), np.ones(n, bool), np.flatnonzero(real),
                 np.zeros(n, np.int64), "catmull_rom", meters_per_unit)


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    cfg = load_config(os.path.join(ROOT, "configs", "small.toml"))
    ds, _ = synthetic_set(tmp_path_factory, 6, 2, cfg)
    return cfg, ds, synthetic_meshes(tmp_path_factory, 6, 2) / "head.obj"


@pytest.mark.parametrize("suffix", [".usda", ".abc"])
def test_a_groom_of_a_datasets_strands_extracts_back_to_them_exactly(synthetic, tmp_path, suffix):
    """Guides on the grid (artcg's grooms flag them and give their root index) are the generative input at
    their roots as they are: no resampling, no root selection handing a root a neighbour's curve."""
    cfg, ds, head = synthetic
    for name, s, real in zip(ds.names, ds.strands, ds.real):
        (write_usd if suffix != ".abc" else write_abc)(guides_groom(s, real, ds.scalp_center), tmp_path / f"{name}{suffix}")
    got = extract([tmp_path], cfg, head=head)
    assert list(got.names) == list(ds.names) and all(r.get("kind") == "curves" for r in got.reports)
    assert "SKIPPED" not in "".join(describe(r) for r in got.reports)
    np.testing.assert_array_equal(got.real, ds.real)
    np.testing.assert_array_equal(got.strands, ds.strands)  # float32 in the file and in the dataset
    assert [r["indexed"] for r in got.reports] == [int(m.sum()) for m in ds.real]
    assert "guides at their grid roots" in describe(got.reports[0])


def test_grooms_without_grid_indices_go_through_root_selection(synthetic, tmp_path):
    """Another tool's curves (no guide index): rooted curves, root selection and resampling; every root the
    meshes gave a strand gets one, nothing is attached."""
    cfg, ds, head = synthetic
    for name, s, real in zip(ds.names, ds.strands, ds.real):
        c = ds.strands[list(ds.names).index(name)][real]
        _usd(tmp_path / f"{name}.usda", c.reshape(-1, 3), [c.shape[1]] * len(c))
    got = extract([tmp_path], cfg, head=head)
    assert list(got.names) == list(ds.names)
    for k in range(len(ds)):
        rep = got.reports[k]
        assert got.real[k][ds.real[k]].all()
        assert rep["indexed"] == 0 and rep["attached"] == 0 and rep["selected"] > 0.5 * got.real[k].sum()


def _usd(path, points, counts, up="Y"):
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetMetadata("upAxis", up)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, "/g").GetPrim())
    if points is not None:
        c = UsdGeom.BasisCurves.Define(stage, "/g/hair")
        c.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.asarray(points, np.float32).reshape(-1, 3)))
        c.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(np.asarray(counts, np.int32)))
        c.CreateTypeAttr("linear")
    stage.GetRootLayer().Save()
    return path


def test_bad_grooms_are_refused_by_name_and_the_batch_finishes(synthetic, tmp_path):
    cfg, ds, head = synthetic
    good = tmp_path / "good.usda"
    write_usd(guides_groom(ds.strands[0], ds.real[0], ds.scalp_center), good)
    s = ds.strands[0][ds.real[0]].astype(np.float64)
    p = s.shape[1]
    nan = s.copy()
    nan[3, 4, 1] = np.nan
    one = np.concatenate([s[:5].reshape(-1, 3), s[5, :1]])
    zup = np.stack([s[..., 0], -s[..., 2], s[..., 1]], -1)  # a Z-up groom in a stage that says Y
    bad = {
        "empty": (_usd(tmp_path / "empty.usda", np.zeros((0, 3)), []), "is empty"),
        "nan": (_usd(tmp_path / "nan.usda", nan, [p] * len(s)), "NaN or infinite points (curve 3 first)"),
        "one_point": (_usd(tmp_path / "one_point.usda", one, [p] * 5 + [1]), "curve 5 has 1 point"),
        "no_curves": (_usd(tmp_path / "no_curves.usda", None, None), "has no curves"),
        "wrong_up": (_usd(tmp_path / "wrong_up.usda", zup, [p] * len(s)), "the file's up axis is wrong"),
        "x_up": (_usd(tmp_path / "x_up.usda", s, [p] * len(s), up="X"), "up axis 'X'"),
    }
    (tmp_path / "truncated.abc").write_bytes(b"Ogawa\x00\x01")
    bad["truncated"] = (tmp_path / "truncated.abc", "Alembic could not open it")
    got = extract([tmp_path], cfg, head=head)
    assert list(got.names) == ["good"]
    errors = {os.path.basename(r["path"]): r["error"] for r in got.reports if "error" in r}
    assert len(errors) == len(bad)
    for name, (path, words) in bad.items():
        msg = errors[os.path.basename(path)]
        assert msg.startswith(str(path)) and words in msg, (name, msg)


def test_blend_without_bpy_says_what_it_needs(tmp_path):
    path = tmp_path / "hair.blend"
    path.write_bytes(b"BLENDER-v500")
    try:
        import bpy  # noqa: F401
        pytest.skip("bpy is importable in this Python, so .blend is read, not refused")
    except ImportError:
        pass
    with pytest.raises(GroomError, match=r"hair.blend: reading .blend hair needs Blender's bpy"):
        read_curves(path)


def test_usd_units_are_converted_to_mesh_units(tmp_path):
    s = np.array([[[0, 1.0, 0], [0, 2.0, 0], [0, 3.0, 0]]])
    g = Groom(s, np.ones((1, 3)), arc_parameter(s), np.zeros((1, 2)), np.ones(1, bool), np.zeros(1, int),
              np.zeros(1, int), "linear", 0.01)  # centimetres
    write_usd(g, tmp_path / "cm.usda")
    assert np.allclose(read_curves(tmp_path / "cm.usda", meters_per_unit=0.1)[0], s[0] / 10)  # into decimetres
    assert np.allclose(read_curves(tmp_path / "cm.usda")[0], s[0])


@pytest.mark.makehuman
def test_makehuman_trained_from_curve_grooms_matches_the_mesh_trained_model(makehuman_dataset, tmp_path):
    """Train on .abc grooms of the 8 MakeHuman styles' extracted strands; each training style decodes within
    0.01 r of the mesh-trained model's decode of it."""
    from artcg.model.training import train_model

    ds = makehuman_dataset
    for name, s, real in zip(ds.names, ds.strands, ds.real):
        write_abc(guides_groom(s, real, ds.scalp_center), tmp_path / f"{name}.abc")
    cfg = dict(ds.config)
    # the scalp the meshes were extracted on (fitted to the head): the grooms have no head to fit it to
    cfg["scalp"] = {**cfg["scalp"], "center": [float(x) for x in ds.scalp_center], "radius": float(ds.scalp_radius)}
    curves = extract([tmp_path], cfg)
    assert list(curves.names) == list(ds.names)
    # every root gets its strand back, exactly: the guides carry their grid root index (artcg_guide_index)
    np.testing.assert_array_equal(curves.real, ds.real)
    np.testing.assert_array_equal(curves.strands, ds.strands)
    r = ds.scalp_radius
    models = [train_model(d.strands, d.roots, d.scalp_center, d.scalp_radius, d.names, ds.config)[0]
              for d in (ds, curves)]
    decoded = [m.predict(m.X if not hasattr(m.X, "detach") else m.X.detach().numpy())[0] for m in models]
    diff = np.linalg.norm(decoded[0] - decoded[1], axis=-1).mean(axis=(1, 2)) / r
    print("curve-trained vs mesh-trained, per style (r):", dict(zip(ds.names, np.round(diff, 5))))
    assert (diff < 0.01).all(), dict(zip(ds.names, diff))
