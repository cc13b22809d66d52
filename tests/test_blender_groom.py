"""Blender 5.0's own importers read artcg's strand grooms as hair curves (issue 32): the .usda and the .abc
each import as one Curves object with every curve and point that was written."""

import json
import subprocess

import numpy as np
import pytest

from test_blender import blender_python

pytest.importorskip("pxr", reason="usd-core is in the test extra")
pytest.importorskip("alembic3d", reason="alembic3d is in the test extra")

SCRIPT = """
import bpy, json, sys
out = {}
for path in sys.argv[sys.argv.index("--") + 1:]:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    (bpy.ops.wm.alembic_import if path.endswith(".abc") else bpy.ops.wm.usd_import)(filepath=path)
    out[path] = [[o.type, len(o.data.points), len(o.data.curves)] for o in bpy.data.objects if o.type == "CURVES"]
print("RESULT" + json.dumps(out))
"""


@pytest.mark.blender
def test_blender_imports_usd_and_alembic_grooms_as_curves(small_run, tmp_path):
    from artcg.runtime.generator import Generator

    exe, why = blender_python()
    if exe is None:
        pytest.skip(why)
    gen = Generator.from_file(small_run / "decoder.onnx")
    gen.config["groom"]["strands"] = 2000
    hair = gen.strands(np.zeros(2), min_likelihood=0.0)
    groom = gen.groom(hair)
    paths = [str(tmp_path / "hair.usda"), str(tmp_path / "hair.abc")]
    for p in paths:
        gen.write(hair, p)
    res = subprocess.run([exe, "-c", SCRIPT, "--", *paths], capture_output=True, text=True, timeout=600)
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, res.stdout[-2000:] + res.stderr[-2000:]
    got = json.loads(line[0][6:])
    for p in paths:
        assert got[p] == [["CURVES", groom.strands.size // 3, len(groom)]], (p, got[p])
