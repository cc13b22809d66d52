""".blend hair as groom input (issue 32), in bpy 5.0.1: a .blend written by Blender with a hair Curves object
(moved by its own transform and its parent's) and a mesh reads back through artcg's own path (artcg.geometry.groom.read_curves
-> _read_blend, bpy in the same Python) as the curves in world space, turned Y up; the objects it loaded are
removed again; a .blend without curves is refused naming the file.

The Blender venv has no trimesh or scipy, so the rest of extract_curves (root selection) is not run there: it is
the same code the .abc and .usda grooms go through (tests/test_groom_input.py)."""

import json
import os
import subprocess

import numpy as np
import pytest

from conftest import ROOT
from test_blender import blender_python

pytestmark = pytest.mark.blender

SCRIPT = r"""
import json, sys
import numpy as np
import bpy
sys.path.insert(0, sys.argv[sys.argv.index("--") + 1])
from artcg.geometry.groom import GroomError, read_curves

out_dir = sys.argv[sys.argv.index("--") + 2]
bpy.ops.wm.read_factory_settings(use_empty=True)
rng = np.random.default_rng(3)
counts = [4, 7, 2, 5]
pts = rng.normal(size=(sum(counts), 3))
curves = bpy.data.hair_curves.new("hair")
curves.add_curves(counts)
curves.position_data.foreach_set("vector", pts.astype(np.float32).ravel())
obj = bpy.data.objects.new("hair", curves)
obj.location = (0.5, -1.0, 2.0)
obj.rotation_euler = (0.0, 0.0, 0.7)
obj.scale = (2.0, 2.0, 2.0)
rig = bpy.data.objects.new("rig", None)  # a parent with its own transform: the hair's world is through it
rig.location, rig.rotation_euler = (0.0, 0.3, -0.4), (0.4, 0.0, 0.0)
obj.parent = rig
bpy.context.scene.collection.objects.link(rig)
bpy.context.scene.collection.objects.link(obj)
bpy.context.view_layer.update()
world = np.array(obj.matrix_world)
mesh = bpy.data.objects.new("head", bpy.data.meshes.new("head"))
bpy.context.scene.collection.objects.link(mesh)
path = out_dir + "/groom.blend"
bpy.ops.wm.save_as_mainfile(filepath=path)
empty = out_dir + "/no_curves.blend"
bpy.data.objects.remove(obj)
bpy.data.objects.remove(rig)
bpy.ops.wm.save_as_mainfile(filepath=empty)

bpy.ops.wm.read_factory_settings(use_empty=True)
before = sorted(o.name for o in bpy.data.objects)
lines = read_curves(path)
after = sorted(o.name for o in bpy.data.objects)
try:
    read_curves(empty)
    refused = "no error"
except GroomError as exc:
    refused = str(exc)
np.savez(out_dir + "/blend.npz", pts=pts, world=world, counts=np.array(counts),
         got=np.concatenate(lines), got_counts=np.array([len(c) for c in lines]))
json.dump({"before": before, "after": after, "curves_left": len(bpy.data.hair_curves), "refused": refused},
          open(out_dir + "/blend.json", "w"))
"""


def test_blend_hair_curves_read_through_artcgs_path(tmp_path):
    exe, why = blender_python()
    if exe is None:
        pytest.skip(why)
    res = subprocess.run([exe, "-c", SCRIPT, "--", ROOT, str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    r = json.loads((tmp_path / "blend.json").read_text())
    g = dict(np.load(tmp_path / "blend.npz"))
    np.testing.assert_array_equal(g["got_counts"], g["counts"])
    world = g["pts"] @ g["world"][:3, :3].T + g["world"][:3, 3]  # Blender: column vectors
    y_up = np.stack([world[:, 0], world[:, 2], -world[:, 1]], axis=1)  # Z up -> artcg's Y up
    assert np.abs(g["got"] - y_up).max() < 1e-5 * np.abs(y_up).max()  # float32 in the .blend
    # the loaded objects are removed again: reading leaves the open scene as it was
    assert r["after"] == r["before"] and r["curves_left"] == 0
    assert r["refused"].startswith(str(tmp_path / "no_curves.blend")) and "has no curves" in r["refused"]
