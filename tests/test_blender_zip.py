"""The Blender zip from integrations/blender/build.py carries every artcg module the add-on needs.

Two halves. The set of bundled modules is computed by build.vendored_modules from
the add-on's _deps.py over relative imports: tested here on small made-up source
trees (plain Python, always run). And the zip, installed as a user installs it
(bpy.ops.extensions.package_install_files into a fresh user repository) in a
Python with bpy and onnxruntime only, runs every entry point of the add-on
(tests/blender_zip_driver.py, which also blocks artcg, torch, trimesh, PIL and
scipy); a zip with one bundled module taken out fails those same checks, naming
the module. The Blender half needs .venv-blender (bash .ci/extras) and skips
without it, saying so.
"""

import ast
import json
import os
import subprocess
import sys
import textwrap
import zipfile

import numpy as np
import pytest

from conftest import small_decoder
from test_blender import blender_python

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "integrations", "blender"))
try:
    import build
finally:
    sys.path.pop(0)

PKG = "bl_ext.user_default.artcg_hair"  # the installed extension's module (Blender's user repository)


# -- the computed set of bundled modules, on made-up trees ------------------------------------------------------

def tree(tmp_path, files, deps=("a",)):
    """A made-up artcg source folder and add-on: ``files`` {relative path: source}; _deps imports ``deps``."""
    src, addon = tmp_path / "artcg", tmp_path / "addon"
    for rel, text in {"__init__.py": "", **files}.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_text(textwrap.dedent(text))
    addon.mkdir()
    names = ", ".join(deps)
    (addon / "_deps.py").write_text(f"try:\n    from artcg import {names}\nexcept ImportError:\n"
                                    f"    from ._artcg import {names}\n")
    (addon / "core.py").write_text("import json\nimport numpy as np\nfrom ._deps import a\n")
    return str(addon), str(src)


def test_the_real_addon_bundles_what_it_imports_and_what_those_import():
    mods = build.vendored_modules()
    with open(os.path.join(build.ADDON, "_deps.py")) as f:
        deps = [a.name for node in ast.walk(ast.parse(f.read())) if isinstance(node, ast.ImportFrom)
                and node.level == 0 and (node.module or "").split(".")[0] == "artcg" for a in node.names]
    assert deps and {m.split(".")[-1] for m in mods} >= set(deps)
    assert "" in mods  # artcg/__init__.py, the package's own
    assert any(m.split(".")[-1] == "material" for m in mods)  # config's lazy import: the zip once left it out
    assert any(m.split(".")[-1] == "manifold" for m in mods)  # runtime's, not named in _deps
    assert not set(mods) & set(build.LEFT_OUT)
    for rel in mods.values():
        assert os.path.isfile(os.path.join(build.SRC, rel)), rel


def test_relative_imports_are_followed_into_subpackages(tmp_path):
    addon, src = tree(tmp_path, {
        "a.py": "from .b import f\nfrom . import c\ndef g():\n    from .lazy import h\n",
        "b.py": "import numpy as np\nfrom .pkg.x import y\n",
        "c.py": "import json, os\n",
        "lazy.py": "import onnxruntime\n",
        "pkg/__init__.py": "from . import z\n",
        "pkg/x.py": "from ..c import k\nfrom .w import v\n",
        "pkg/w.py": "",
        "pkg/z.py": "import bpy\n",
        "unused.py": "import torch\n",
    })
    mods = build.vendored_modules(addon, src, left_out={})
    assert sorted(mods) == ["", "a", "b", "c", "lazy", "pkg", "pkg.w", "pkg.x", "pkg.z"]
    assert mods["pkg"] == os.path.join("pkg", "__init__.py") and mods["pkg.x"] == os.path.join("pkg", "x.py")


def test_a_top_level_import_beyond_numpy_and_onnxruntime_is_an_error_naming_the_chain(tmp_path):
    addon, src = tree(tmp_path, {"a.py": "from .b import f\n", "b.py": "import os\nimport trimesh\n"})
    with pytest.raises(build.VendorError) as err:
        build.vendored_modules(addon, src, left_out={})
    msg = str(err.value)
    assert "artcg/b.py:2 imports trimesh at module top level" in msg and "_deps -> a -> b" in msg


@pytest.mark.parametrize("line", ["import torch", "from PIL import Image", "from scipy.spatial import cKDTree"])
def test_each_heavy_import_at_top_level_is_refused(tmp_path, line):
    addon, src = tree(tmp_path, {"a.py": f"import numpy\n{line}\n"})
    with pytest.raises(build.VendorError, match=line.split()[1].replace(".", r"\.")):
        build.vendored_modules(addon, src, left_out={})


def test_heavy_imports_inside_functions_or_guarded_are_allowed(tmp_path):
    addon, src = tree(tmp_path, {"a.py": """
        try:
            import scipy
        except ImportError:
            scipy = None
        def f():
            import torch
            from PIL import Image
        class K:
            def g(self):
                import trimesh
        """})
    assert sorted(build.vendored_modules(addon, src, left_out={})) == ["", "a"]


def test_a_class_body_runs_at_import(tmp_path):
    addon, src = tree(tmp_path, {"a.py": "class K:\n    import torch\n"})
    with pytest.raises(build.VendorError, match="imports torch at module top level"):
        build.vendored_modules(addon, src, left_out={})


def test_a_lazily_imported_module_that_cannot_be_bundled_must_be_listed_and_the_list_cannot_go_stale(tmp_path):
    addon, src = tree(tmp_path, {"a.py": "def f():\n    from .heavy import g\n", "heavy.py": "import torch\n"})
    with pytest.raises(build.VendorError) as err:
        build.vendored_modules(addon, src, left_out={})
    assert "artcg/a.py:2 imports 'heavy' inside a function" in str(err.value) and "LEFT_OUT" in str(err.value)
    assert sorted(build.vendored_modules(addon, src, left_out={"heavy": "never reached"})) == ["", "a"]
    with pytest.raises(build.VendorError, match="LEFT_OUT .* names gone"):
        build.vendored_modules(addon, src, left_out={"heavy": "never reached", "gone": "was once"})
    addon, src = tree(tmp_path / "2", {"__init__.py": "def f():\n    from .sub.heavy import g\n", "a.py": "",
                                       "sub/__init__.py": "", "sub/heavy.py": "import scipy\n"})
    with pytest.raises(build.VendorError, match=r"artcg/__init__.py:2 imports 'sub.heavy' inside a function .* "
                                                r"artcg/sub/heavy.py:1 imports scipy"):
        build.vendored_modules(addon, src, left_out={})


def test_deps_branches_must_agree_and_artcg_is_imported_relatively(tmp_path):
    addon, src = tree(tmp_path, {"a.py": "", "b.py": ""}, deps=("a", "b"))
    with open(os.path.join(addon, "_deps.py"), "w") as f:
        f.write("try:\n    from artcg import a, b\nexcept ImportError:\n    from ._artcg import a\n")
    with pytest.raises(build.VendorError, match="development branch imports a, b .* bundled branch a"):
        build.vendored_modules(addon, src, left_out={})
    addon, src = tree(tmp_path / "2", {"a.py": "from artcg.b import f\n", "b.py": ""})
    with pytest.raises(build.VendorError, match="imports artcg.b absolutely"):
        build.vendored_modules(addon, src, left_out={})
    addon, src = tree(tmp_path / "3", {"a.py": "from .nothere import f\n"})
    with pytest.raises(build.VendorError, match="not a module of artcg"):
        build.vendored_modules(addon, src, left_out={})


def test_the_addon_itself_goes_through_deps_and_needs_no_heavy_module(tmp_path):
    addon, src = tree(tmp_path, {"a.py": ""})
    with open(os.path.join(addon, "core.py"), "a") as f:
        f.write("from artcg import a\n")
    with pytest.raises(build.VendorError, match="core.py:4: imports artcg directly"):
        build.vendored_modules(addon, src, left_out={})
    addon, src = tree(tmp_path / "2", {"a.py": ""})
    with open(os.path.join(addon, "core.py"), "a") as f:
        f.write("import trimesh\n")
    with pytest.raises(build.VendorError, match="core.py:4: imports trimesh at module top level"):
        build.vendored_modules(addon, src, left_out={})


# -- the zip installed in a Python with bpy and onnxruntime only ------------------------------------------------

@pytest.fixture(scope="module")
def zip_setup(tmp_path_factory):
    exe, why = blender_python()
    if exe is None:
        pytest.skip(why)
    run, _, _ = small_decoder(tmp_path_factory, 6, 2)
    zpath = build.build(str(tmp_path_factory.mktemp("dist")), [], wheels=False)
    return exe, zpath, str(run / "decoder.onnx")


def install_and_drive(exe, zpath, decoder, tmp):
    """Run tests/blender_zip_driver.py on the zip in a fresh user folder; its result.json."""
    res_dir, cwd, out = tmp / "user", tmp / "cwd", tmp / "out"
    for d in (res_dir, cwd, out):
        d.mkdir()
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env["BLENDER_USER_RESOURCES"] = str(res_dir)
    res = subprocess.run([exe, "-I", os.path.join(ROOT, "tests", "blender_zip_driver.py"), zpath, decoder, str(out)],
                         capture_output=True, text=True, cwd=cwd, env=env, timeout=600)
    assert res.returncode == 0 and (out / "result.json").is_file(), res.stderr[-3000:]
    return json.loads((out / "result.json").read_text()), out


def check(result, out, decoder):
    """What a user gets from the installed zip: every entry point works on the bundled modules alone."""
    from artcg.hosts import activity
    from artcg.runtime.generator import Generator
    from artcg.config import resolved
    from artcg.hosts.experiment import choose_targets
    from artcg.runtime.source import Source
    from artcg.runtime.decoder import Runtime
    from artcg.geometry.scalp import Scalp
    from artcg.geometry.scalp_repair import push_outside

    assert result["failed"] is None, (f"step {result['failed']!r} of the installed zip failed: {result['error']}\n"
                                      f"{result.get('traceback', '')}")
    assert result["blender"].startswith("5.0")
    # nothing but the zip could supply artcg: the checkout is not on the path (an install would be blocked), and
    # the blocker saw only _deps' development branch ask for artcg
    assert ROOT not in [os.path.realpath(p) for p in result["sys_path"] + result["on_path"]["artcg"]]
    assert result["preloaded"] == [] and result["blocked_loaded"] == []
    asked = {name for name, _ in result["blocked_attempts"]}
    assert asked == {"artcg"}, result["blocked_attempts"]
    assert all(where.rsplit(":", 1)[0].endswith(os.path.join("artcg_hair", "_deps.py"))
               for _, where in result["blocked_attempts"])

    inst = result["install"]
    assert inst["op"] == ["FINISHED"] and inst["enabled"] and inst["registered"] and inst["package"] == PKG
    assert inst["repo_dir"].startswith(inst["res_dir"] + os.sep)
    assert inst["module_file"] == os.path.join(inst["repo_dir"], "artcg_hair", "__init__.py")

    rt = Runtime(decoder)
    cfg = resolved(rt.meta["config"])
    load = result["load_decoder"]
    assert load["op"] == ["FINISHED"] and f"{len(rt.names)} styles" in load["status"]
    # _deps' names, each the bundled copy of the checkout's module of that name (sub-packages kept)
    bundled = {"config": "config", "files": "files", "cards": "geometry.cards", "children": "geometry.children",
               "groom": "geometry.groom", "activity": "hosts.activity",
               "experiment": "hosts.experiment", "runtime": "runtime.decoder", "generator": "runtime.generator",
               "generate": "runtime.source"}
    assert load["deps"] == {k: f"{PKG}._artcg.{m}" for k, m in bundled.items()}, load["deps"]
    width, tip, profile, margin = load["settings_on_load"]
    assert width == pytest.approx(cfg["cards"]["width"]) and tip == pytest.approx(cfg["cards"]["tip"])
    assert profile == cfg["cards"]["profile"] and margin == pytest.approx(cfg["generate"]["margin"])
    assert "no such decoder file" in result["missing_decoder"]["report"]

    labels = [i for i in result["panel"]["items"] if i[0] == "label"]
    assert not [i for i in labels if i[2] == "ERROR"], labels
    assert sum(f"{rt.shape[0]} roots x {rt.shape[1]} points" in i[1] for i in labels) == 2  # both panels

    sel = result["select"]
    assert sel["invoke"] == ["RUNNING_MODAL"] and set(map(tuple, sel["moves"])) == {("RUNNING_MODAL",)}
    assert sel["pass_through"] == ["PASS_THROUGH"] and sel["confirm"] == ["FINISHED"]
    S, P = rt.shape
    assert sel["curves"] == [S, S * P]  # one curve per root of the decoder, every point
    vertices, faces, uv_layers, materials = sel["mesh"]
    assert vertices > 0 and faces > 0 and uv_layers == 1 and materials == ["artcg hair"]
    geo = dict(np.load(out / "geometry.npz"))
    strands, _, _ = rt.decode(geo["latent"][None].astype(rt.dtype))
    repaired, _ = push_outside(strands[0], Scalp(rt.scalp_center, rt.scalp_radius), cfg["generate"]["margin"],
                               cfg["generate"]["smooth"])
    cards = Generator(rt, cfg).card_mesh(repaired)  # the cards and the base cap
    assert (cards.strand < 0).any()
    tol = 1e-5 * rt.scalp_radius + 1e-6  # Blender stores float32
    assert geo["strands"].shape == repaired.shape and np.abs(geo["strands"] - repaired).max() < tol
    assert len(geo["vertices"]) == vertices == len(cards.vertices)
    assert np.abs(geo["vertices"] - cards.vertices).max() < tol
    np.testing.assert_array_equal(geo["quads"], cards.quads)
    log = sel["log"]
    assert len(sel["logs"]) == 1 and activity.validate(log, rt.latent_dim, rt.shape) is None
    assert log["host"] == "blender" and log["host_stats"]["updates"] == len(geo["path"])
    np.testing.assert_allclose(log["cursor_path"], geo["path"])
    np.testing.assert_allclose(log["generative_input"], geo["strands"], atol=tol)

    modes = result["build_modes"]
    assert modes["CURVES"]["strands_changed"] and not modes["CURVES"]["cards_changed"]
    assert modes["CARDS"]["cards_changed"] and not modes["CARDS"]["strands_changed"]
    assert all(m["cancel"] == "cancelled" and m["restored"] for m in modes.values())
    for key, c in result["cancel"].items():
        assert c["moved"] and c["returned"] == ["CANCELLED"] and c["restored"], key

    e = result["experiment"]
    assert e["steps"] == [["RUNNING_MODAL"], ["FINISHED"]] and not e["target_left"] and "experiment done" in e["status"]
    assert [s["trial"] for s in e["shown"]] == [0, 1] and all(s["exists"] and s["vertices"] > 0 for s in e["shown"])
    assert choose_targets(Source(decoder), 2, 5) == e["targets"]  # the browser's targets for this decoder and seed
    logs = sorted(e["logs"], key=lambda r: r["trial"])
    assert [r["trial"] for r in logs] == [0, 1] and len({r["session"] for r in logs}) == 1
    for rec, target in zip(logs, e["targets"]):
        assert rec["target_latent"] == target["latent"] and rec["target_pixel"] == target["pixel"]
        assert rec["generative_input"] == [S, P, 3]

    d = result["disable"]
    assert d["op"] == ["FINISHED"] and not d["enabled"] and not d["scene_property"] and d["types_left"] == []


@pytest.mark.blender
def test_the_installed_zip_runs_every_entry_point_without_artcg(zip_setup, tmp_path):
    exe, zpath, decoder = zip_setup
    with zipfile.ZipFile(zpath) as z:
        names = z.namelist()
    assert "blender_manifest.toml" in names and "_artcg/__init__.py" in names
    assert sorted(n for n in names if n.startswith("_artcg/")) == sorted(
        "_artcg/" + rel.replace(os.sep, "/") for rel in build.vendored_modules().values())
    result, out = install_and_drive(exe, zpath, decoder, tmp_path)
    check(result, out, decoder)


def without(zpath, module, target):
    """A copy of the zip without the bundled module named ``module`` (its last dotted part); its dotted name."""
    with zipfile.ZipFile(zpath) as z:
        hits = [n for n in z.namelist() if n.startswith("_artcg/") and os.path.basename(n) == f"{module}.py"]
        assert len(hits) == 1, f"the zip bundles no single {module}.py: {hits}"
        with zipfile.ZipFile(target, "w") as w:
            for item in z.infolist():
                if item.filename != hits[0]:
                    w.writestr(item, z.read(item))
    return hits[0][len("_artcg/"):-len(".py")].replace("/", ".")


@pytest.mark.blender
@pytest.mark.parametrize("module, step", [
    ("config", "load_decoder"),   # named in _deps: the add-on's first use fails
    ("manifold", "load_decoder"),  # imported by runtime at top level, not named in _deps
    ("material", "load_decoder"),  # imported by the generator, which _deps loads
])
def test_a_zip_missing_a_module_fails_the_checks_naming_it(zip_setup, tmp_path, module, step):
    exe, zpath, decoder = zip_setup
    dotted = without(zpath, module, tmp_path / "broken.zip")
    result, out = install_and_drive(exe, str(tmp_path / "broken.zip"), decoder, tmp_path)
    with pytest.raises(AssertionError) as err:
        check(result, out, decoder)
    msg = str(err.value)
    # the add-on's own report to the user, naming the module the zip lacks
    named = (f"artcg: No module named '{PKG}._artcg.{dotted}'" in msg  # a sub-package's module, or a top one:
             or f"artcg: cannot import name '{dotted}' from '{PKG}._artcg'" in msg)
    assert named, msg[-2000:]
    assert result["failed"] == step and result["steps"][0] == "install"
