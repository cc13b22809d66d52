"""The add-on's hair curves on the head in bpy 5.0.1 (issue 32): a Curves object with ``surface`` = the head,
``surface_uv_map``, each curve's ``surface_uv_coordinate`` the UV of its root's closest point on the head (checked
here with trimesh against the head Blender holds), roots on the surface, radius tapering root -> tip, Blender's
Interpolate Hair Curves modifier evaluating to more curves, and updates that keep the object and its modifier."""

import json
import os
import subprocess

import numpy as np
import pytest

from conftest import ROOT, small_decoder, synthetic_meshes
from test_blender import blender_python

pytestmark = pytest.mark.blender


@pytest.fixture(scope="module")
def head_hair(tmp_path_factory):
    exe, why = blender_python()
    if exe is None:
        pytest.skip(why)
    run, _, _ = small_decoder(tmp_path_factory, 6, 2)
    head = synthetic_meshes(tmp_path_factory, 6, 2) / "head.obj"  # the head the decoder's styles were made on
    out = tmp_path_factory.mktemp("head_hair")
    res = subprocess.run([exe, os.path.join(ROOT, "tests", "blender_head_hair_driver.py"), str(run / "decoder.onnx"),
                          str(head), str(out)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads((out / "result.json").read_text()), dict(np.load(out / "head_hair.npz")), run / "decoder.onnx"


def _closest(triangles, points):
    """Brute force closest points of (N, 3) points on (T, 3, 3) triangles: (points (N, 3), distances (N,),
    triangle (N,)); trimesh's exact point-triangle distance, on every triangle (no spatial index needed)."""
    import trimesh

    out = [trimesh.triangles.closest_point(triangles, np.repeat(p[None], len(triangles), axis=0)) for p in points]
    d = np.array([np.linalg.norm(c - p, axis=1) for c, p in zip(out, points)])
    tri = np.argmin(d, axis=1)
    return np.array([c[t] for c, t in zip(out, tri)]), d[np.arange(len(points)), tri], tri


def _blender(p):
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def test_the_curves_sit_on_the_head_as_blenders_hair_tools_expect(head_hair):
    import trimesh

    from artcg.runtime.decoder import Runtime
    from artcg.runtime.generator import Generator

    r, g, decoder = head_hair
    rt = Runtime(decoder)
    S, P = rt.shape
    assert r["surface"] == "head" and r["modifier_surface"] == "head"
    # the synthetic head has no UV map: the add-on made one (Smart UV Project) and says so
    assert r["head_uv_before"] == [] and r["head_uv_after"] == ["UVMap"] and r["surface_uv_map"] == "UVMap"
    assert "Smart UV Project" in r["head_artcg_uv"]
    assert r["curves"] == [S, S * P]
    assert r["attributes"]["surface_uv_coordinate"] == ["CURVE", "FLOAT2"]
    assert r["attributes"]["radius"] == ["POINT", "FLOAT"]
    head = trimesh.Trimesh(g["head_vertices"], g["head_triangles"], process=False)
    tol = 1e-5 * rt.scalp_radius + 1e-6  # Blender stores float32 positions
    gen = Generator(rt)
    for k in ("0", "1"):
        pos, uv = g["positions" + k], g["uv" + k]
        # roots on the surface, and each UV the barycentric blend of its closest triangle's loop UVs
        closest, dist, tri = _closest(head.triangles, pos[:, 0].astype(np.float64))
        assert dist.max() < tol, dist.max()
        w = trimesh.triangles.points_to_barycentric(head.triangles[tri], closest)
        expected = np.einsum("nk,nkc->nc", w, g["head_uv"][tri])
        err = np.abs(uv - expected).max(1)
        print(f"latent {k}: surface_uv_coordinate error max {err.max():.2e}, root distance max {dist.max():.2e}")
        assert err.max() < 1e-4, (err.max(), np.argmax(err))
        # each curve is the generator's strand moved, unchanged, until its root is on the head
        strands = _blender(gen.strands(g["latent" + k], min_likelihood=0.0).strands)
        assert np.abs((pos - pos[:, :1]) - (strands - strands[:, :1])).max() < 2 * tol


def test_radius_tapers_root_to_tip_by_the_groom_settings(head_hair):
    from artcg.config import resolved
    from artcg.geometry.children import arc_parameter
    from artcg.runtime.decoder import Runtime

    r, g, decoder = head_hair
    rt = Runtime(decoder)
    groom = resolved(rt.meta["config"])["groom"]
    rad = g["radius0"]
    np.testing.assert_allclose(rad[:, 0], 0.5 * groom["width"] * rt.scalp_radius, rtol=1e-5)
    assert (np.diff(rad, axis=1) <= 1e-9).all()
    long = arc_parameter(g["positions0"])[:, -1] == 1.0
    np.testing.assert_allclose(rad[long, -1], groom["tip"] * rad[long, 0], rtol=1e-4)


def test_interpolate_hair_curves_grows_children_and_updates_keep_the_object(head_hair):
    r, g, decoder = head_hair
    S = r["curves"][0]
    assert r["first"]["modifiers"] == [["artcg interpolate", "NODES", "Interpolate Hair Curves"]]
    # the modifier reads the head and grows more curves than the guides, before and after the updates
    assert r["evaluated"][0] > S and r["after"]["evaluated"] > S, (r["evaluated"], r["after"]["evaluated"], S)
    assert r["density"] > 0
    mask = g["density_mask"]
    assert mask.max() == 1.0 and mask.min() == 0.0  # children where the guides have hair, not all over the head
    # a new latent point: the same object, data and modifier, the positions rewritten
    assert not np.allclose(g["latent0"], g["latent1"])
    assert r["after"]["pointer"] == r["first"]["pointer"] and r["after"]["data"] == r["first"]["data"]
    assert r["after"]["modifiers"] == r["first"]["modifiers"]
    assert [o for o in r["after"]["objects"] if o.startswith("artcg hair curves")] == ["artcg hair curves"]
    assert np.abs(g["positions1"] - g["positions0"]).max() > 1e-3 * np.ptp(g["head_vertices"], axis=0).max()
    # cancel: back to no curves (there were none), the object and its modifier stay
    assert r["cancel"] == "cancelled" and r["after_cancel"] == [0, True, 1]
    print(f"update: move (decode + repair + curves) {r['move_ms_median']:.1f} ms, curves on the head "
          f"{r['head_update_ms_median']:.1f} ms, modifier evaluation {r['evaluate_ms_median']:.1f} ms "
          f"({r['evaluated'][0]} curves)")
