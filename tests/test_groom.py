"""Strand grooms out (issue 32): USD BasisCurves and Alembic grooms from the one generator, through the one
table of formats; read back with usd-core and alembic3d."""

import os
import sys

import numpy as np
import pytest

from artcg.config import ConfigError, load_config
from artcg.files import InputError
from artcg.geometry import groom as groomlib
from artcg.geometry.children import has_hair
from artcg.geometry.groom import make_groom, read_curves, scalp_uv
from artcg.hosts import cli
from artcg.runtime.generator import Generator
from artcg.runtime.writers import FORMATS

pxr = pytest.importorskip("pxr", reason="usd-core is in the test extra: pip install -e '.[test]'")
alembic3d = pytest.importorskip("alembic3d", reason="alembic3d is in the test extra: pip install -e '.[test]'")
from pxr import Usd, UsdGeom, UsdValidation  # noqa: E402

CHILDREN = 3000


@pytest.fixture(scope="module")
def made(small_run):
    """(generator with a head, hair at a training latent, its groom) from the small test run."""
    import trimesh

    head = trimesh.load(small_run / "head.obj", force="mesh", process=False)
    gen = Generator.from_file(small_run / "decoder.onnx", head=head)
    gen.config["groom"].update(strands=CHILDREN, seed=5)
    z = np.asarray(gen.decoder.meta["latents"][0] if "latents" in gen.decoder.meta else np.zeros(2))
    hair = gen.strands(z, min_likelihood=0.0)
    return gen, hair, gen.groom(hair)


def test_the_table_names_the_groom_formats():
    for suffix in (".usda", ".usdc", ".usd", ".abc"):
        assert FORMATS[suffix].product == "groom" and FORMATS[suffix].hosts


def test_groom_holds_the_guides_with_hair_then_the_children(made):
    gen, hair, g = made
    real = has_hair(hair.strands, gen.scalp.radius, gen.config["repair"]["min_length"])
    n = int(real.sum())
    assert len(g) == n + CHILDREN and g.guide[:n].all() and not g.guide[n:].any()
    assert np.array_equal(g.strands[:n], hair.strands[real])
    assert np.array_equal(g.guide_index[:n], np.flatnonzero(real)) and real[g.guide_index].all()
    w = gen.config["groom"]["width"] * gen.scalp.radius
    assert np.allclose(g.widths[:, 0], w) and np.allclose(g.widths[:, -1], w * gen.config["groom"]["tip"])
    assert (np.diff(g.widths, axis=1) <= 1e-15).all()  # tapering root -> tip
    assert g.head is not None


def test_scalp_uv():
    c = np.array([0.0, 1.0, 0.0])
    uv = scalp_uv(c + np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0], [0, -1, 0.0]]), c)
    assert np.allclose(uv, [[0.5, 1.0], [0.5, 0.5], [0.75, 0.5], [0.5, 0.0]])


def _usd_curves(path):
    stage = Usd.Stage.Open(str(path))
    return stage, UsdGeom.BasisCurves(stage.GetPrimAtPath("/artcg/hair"))


def test_usda_opens_validates_and_equals_artcg(made, tmp_path):
    gen, hair, g = made
    path = tmp_path / "hair.usda"
    gen.write(hair, path)
    stage, c = _usd_curves(path)
    assert stage.GetDefaultPrim().GetPath() == "/artcg"
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == gen.config["groom"]["meters_per_unit"]
    errors = UsdValidation.ValidationContext(UsdValidation.ValidationRegistry().GetOrLoadAllValidators()).Validate(stage)
    assert not errors, [e.GetMessage() for e in errors]
    points = np.asarray(c.GetPointsAttr().Get())
    counts = np.asarray(c.GetCurveVertexCountsAttr().Get())
    widths = np.asarray(c.GetWidthsAttr().Get())
    t = Usd.TimeCode.Default()
    assert len(counts) == len(g) and counts.sum() == len(points) == g.strands.size // 3
    assert c.GetWidthsInterpolation() == UsdGeom.Tokens.vertex and len(widths) == len(points)
    assert c.ComputeInterpolationForSize(len(widths), t) == UsdGeom.Tokens.vertex
    assert c.GetTypeAttr().Get() == "cubic" and c.GetBasisAttr().Get() == "catmullRom"
    assert c.GetWrapAttr().Get() == "pinned"
    lo, hi = np.asarray(c.GetExtentAttr().Get())
    assert (points >= lo - 1e-6).all() and (points <= hi + 1e-6).all()
    # the strands are artcg's: the guides equal the generator's repaired strands within 1e-5 scalp radii
    real = has_hair(hair.strands, gen.scalp.radius, gen.config["repair"]["min_length"])
    guides = points.reshape(len(g), -1, 3)[: int(real.sum())]
    assert np.abs(guides - hair.strands[real]).max() < 1e-5 * gen.scalp.radius
    assert np.abs(points.reshape(g.strands.shape) - g.strands).max() < 1e-5 * gen.scalp.radius
    pv = UsdGeom.PrimvarsAPI(c)
    uv, tt = pv.GetPrimvar("rootUV"), pv.GetPrimvar("rootToTip")
    assert uv.GetInterpolation() == "uniform" and len(uv.Get()) == len(g)
    assert np.allclose(np.asarray(uv.Get()), g.root_uv, atol=1e-6)
    assert tt.GetInterpolation() == "vertex" and np.allclose(np.asarray(tt.Get()), g.t.ravel(), atol=1e-6)
    assert np.asarray(pv.GetPrimvar("guide").Get()).sum() == real.sum()
    head = UsdGeom.Mesh(stage.GetPrimAtPath("/artcg/head"))
    assert len(head.GetPointsAttr().Get()) == len(gen.scalp.head.vertices)


@pytest.mark.parametrize("suffix", [".usdc", ".usd"])
def test_binary_usd(made, tmp_path, suffix):
    gen, hair, g = made
    path = tmp_path / f"hair{suffix}"
    gen.write(hair, path)
    assert open(path, "rb").read(8) == b"PXR-USDC"  # crate, not text
    _, c = _usd_curves(path)
    assert np.abs(np.asarray(c.GetPointsAttr().Get()).reshape(g.strands.shape) - g.strands).max() < 1e-5 * gen.scalp.radius


def test_linear_basis(made, tmp_path):
    gen, hair, g = made
    g.basis = "linear"
    try:
        groomlib.write_usd(g, tmp_path / "l.usda")
    finally:
        g.basis = "catmull_rom"
    _, c = _usd_curves(tmp_path / "l.usda")
    assert c.GetTypeAttr().Get() == "linear"


def test_abc_reads_back_with_every_groom_attribute(made, tmp_path):
    from alembic3d import Abc, AbcGeom

    gen, hair, g = made
    path = tmp_path / "hair.abc"
    gen.write(hair, path)
    top = Abc.IArchive(str(path)).getTop()
    obj = top.getChild("hair")
    assert AbcGeom.ICurves.matches(obj.getMetaData())
    schema = AbcGeom.ICurves(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
    s = schema.getValue()
    pos, counts = np.array(s.getPositions()), np.array(s.getCurvesNumVertices())
    assert len(counts) == len(g) and counts.sum() == len(pos)
    assert np.abs(pos.reshape(g.strands.shape) - g.strands).max() < 1e-5 * gen.scalp.radius
    assert s.getBasis() == AbcGeom.BasisType.kCatmullromBasis and s.getType() == AbcGeom.CurveType.kCubic
    arb = schema.getArbGeomParams()
    names = {arb.getPropertyHeader(i).getName() for i in range(arb.getNumProperties())}
    assert {"groom_version", "groom_width", "groom_root_uv", "groom_guide", "groom_group_id"} <= names
    width = AbcGeom.IFloatGeomParam(arb, "groom_width")
    assert width.getScope() == AbcGeom.GeometryScope.kVertexScope
    assert np.allclose(np.array(width.getExpandedValue().getVals()), g.widths.ravel(), atol=1e-7)
    assert np.allclose(np.array(schema.getWidthsParam().getExpandedValue().getVals()), g.widths.ravel(), atol=1e-7)
    uv = AbcGeom.IV2fGeomParam(arb, "groom_root_uv")
    assert uv.getScope() == AbcGeom.GeometryScope.kUniformScope
    assert np.allclose(np.array(uv.getExpandedValue().getVals()), g.root_uv, atol=1e-6)
    guide = np.array(list(AbcGeom.IInt16GeomParam(arb, "groom_guide").getExpandedValue().getVals()))
    assert np.array_equal(guide, g.guide.astype(int))
    assert set(AbcGeom.IInt32GeomParam(arb, "groom_group_id").getExpandedValue().getVals()) == {0}
    assert list(AbcGeom.IStringGeomParam(arb, "groom_version").getExpandedValue().getVals()) == ["1.0"]


def test_read_curves_round_trip(made, tmp_path):
    gen, hair, g = made
    for suffix in (".usda", ".abc"):
        path = tmp_path / f"r{suffix}"
        gen.write(hair, path)
        lines = read_curves(path)
        assert len(lines) == len(g)
        assert np.abs(np.stack(lines) - g.strands).max() < 1e-5 * gen.scalp.radius


def test_cli_generate_writes_a_groom(small_run, tmp_path, capsys):
    out = tmp_path / "hair.usda"
    assert cli.main(["generate", str(small_run / "decoder.onnx"), "--latent", "0", "0", "--out", str(out),
                     "--min-likelihood", "0", "--set", "groom.strands=500", "--set", "groom.basis=\"linear\""]) == 0
    text = capsys.readouterr().out
    assert "500 child strands" in text and out.is_file()
    _, c = _usd_curves(out)
    assert c.GetTypeAttr().Get() == "linear" and len(c.GetCurveVertexCountsAttr().Get()) > 500


@pytest.mark.parametrize("key, value", [("strands", -1), ("width", 0.0), ("tip", 2.0), ("basis", "bezier"),
                                        ("clump", -0.1), ("meters_per_unit", 0), ("head", "yes")])
def test_groom_config_is_checked(key, value):
    with pytest.raises(ConfigError, match=f"groom.{key}"):
        load_config(overrides={"groom": {key: value}})


def test_a_missing_package_says_what_to_install(made, tmp_path, monkeypatch):
    gen, hair, g = made
    monkeypatch.setitem(sys.modules, "pxr", None)
    monkeypatch.setitem(sys.modules, "alembic3d", None)
    with pytest.raises(InputError, match="pip install usd-core"):
        gen.write(hair, tmp_path / "x.usda")
    with pytest.raises(InputError, match="pip install alembic3d"):
        gen.write(hair, tmp_path / "x.abc")
    assert os.listdir(tmp_path) == []


def test_no_half_written_file(made, tmp_path, monkeypatch):
    gen, hair, g = made

    def broken(groom, filename):
        with open(filename, "w") as f:
            f.write("#usda 1.0\n(")
        raise RuntimeError("disk full")
    monkeypatch.setattr(groomlib, "_usd", broken)
    with pytest.raises(RuntimeError):
        gen.write(hair, tmp_path / "x.usda")
    assert os.listdir(tmp_path) == []


def test_make_groom_without_hair():
    s = np.zeros((20, 5, 3))
    s[:, :, 1] = 1.0
    g = make_groom(s, np.zeros(3), 1.0, load_config()["groom"], 0.08)
    assert len(g) == 0 and g.strands.shape == (0, 5, 3)
