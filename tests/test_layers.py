"""The package's stages import one way: geometry -> extraction -> model -> runtime -> hosts, over the base
(config, files). A module may import its own stage and those below it, never one above.

Every import counts, at the top of a module or inside a function.
"""

import ast
import os

import pytest

from conftest import ROOT

PACKAGE = os.path.join(ROOT, "artcg")
LAYERS = ("", "geometry", "extraction", "model", "runtime", "hosts")  # "": artcg's own top-level modules
# numpy + onnxruntime only: what the Blender add-on vendors and browser-less hosts run on
TORCH_FREE = ("runtime",)


def stage(module):
    """The stage of a dotted module name under artcg ('' for the top-level ones)."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[1] in LAYERS else ""


def artcg_modules():
    for folder, _, files in os.walk(PACKAGE):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(folder, f), ROOT)[:-3].replace(os.sep, ".")
                yield rel.removesuffix(".__init__"), os.path.join(folder, f), f == "__init__.py"


def imported(module, path, is_package):
    """(line, dotted artcg module) of every artcg import in a file, top-level or deferred."""
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    here = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = here[:len(here) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "artcg":
                continue
            names = [target] if node.module else [f"{target}.{a.name}" for a in node.names]
            for name in names:
                yield node.lineno, name
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.split(".")[0] == "artcg":
                    yield node.lineno, a.name


def violations(modules=None):
    bad = []
    for module, path, is_package in modules or artcg_modules():
        mine = LAYERS.index(stage(module))
        for line, target in imported(module, path, is_package):
            theirs = stage(target)
            if module == "artcg" or (theirs == "" and target.count(".") == 0):
                continue  # artcg/__init__.py's lazy table names every stage, by design
            if LAYERS.index(theirs) > mine:
                bad.append(f"{os.path.relpath(path, ROOT)}:{line} ({stage(module) or 'base'}) imports {target} "
                           f"({theirs})")
    return bad


def test_every_stage_exists():
    for name in LAYERS[1:]:
        assert os.path.isfile(os.path.join(PACKAGE, name, "__init__.py")), name


def test_no_module_imports_a_higher_stage():
    bad = violations()
    assert not bad, "imports that run back up the pipeline:\n" + "\n".join(bad)


def test_the_check_sees_a_geometry_module_importing_a_host(tmp_path):
    """The layering test fails when artcg/geometry imports artcg/hosts (here a copy of cards.py that does)."""
    path = os.path.join(PACKAGE, "geometry", "cards.py")
    with open(path, encoding="utf-8") as f:
        text = f.read()
    fake = tmp_path / "cards.py"
    fake.write_text(text + "\n\ndef _upward():\n    from ..hosts import cli  # noqa: F401\n")
    modules = [(m, str(fake) if p == path else p, pkg) for m, p, pkg in artcg_modules()]
    bad = violations(modules)
    assert len(bad) == 1 and "(geometry) imports artcg.hosts (hosts)" in bad[0], bad


# The only artcg imports that stay inside functions, each because its target needs a dependency that
# the importer's users may lack: torch (a decoder-only host, the Blender add-on), or trimesh / Pillow
# (Blender bundles the importer, not the target).
DEFERRED = {
    ("artcg.runtime.source", "artcg.model.hair_model"): "torch, for a run directory only",
    ("artcg.runtime.source", "artcg.model.plots"): "torch, for a run directory's manifold image",
    ("artcg.hosts.preview", "artcg.model.plots"): "torch, for a run directory's manifold image",
    ("artcg.geometry.scalp", "artcg.geometry.mesh"): "trimesh, for a head mesh file; Blender bundles scalp",
    ("artcg.hosts.experiment", "artcg.hosts.preview"): "Pillow, for target renders; Blender bundles experiment",
    ("artcg.hosts.experiment", "artcg.geometry.render"): "Pillow, for target renders; Blender bundles experiment",
    ("artcg.model.projection", "artcg.geometry.render"): "Pillow, for a projection's silhouettes; Blender bundles "
                                                          "projection (through source) and never projects",
}


def deferred_imports():
    """(module, target) of every artcg import made inside a function body."""
    out = set()
    for module, path, is_package in artcg_modules():
        with open(path, encoding="utf-8") as f:
            tree = ast.parse(f.read())
        inner = {id(n) for fn in ast.walk(tree) if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef))
                 for n in ast.walk(fn) if isinstance(n, (ast.Import, ast.ImportFrom))}
        lines = {n.lineno for n in ast.walk(tree) if id(n) in inner}
        out |= {(module, target) for line, target in imported(module, path, is_package) if line in lines}
    return out


def test_deferred_imports_are_only_for_optional_dependencies():
    extra = deferred_imports() - set(DEFERRED)
    assert not extra, f"artcg imports inside functions without an optional dependency to wait for: {sorted(extra)}"
    stale = set(DEFERRED) - deferred_imports()
    assert not stale, f"listed as deferred but imported at the top (or not at all): {sorted(stale)}"


@pytest.mark.parametrize("stage_name", TORCH_FREE)
def test_the_runtime_loads_neither_torch_nor_trimesh(stage_name):
    import subprocess
    import sys

    code = ("import sys, artcg.runtime, artcg.runtime.generator, artcg.runtime.source, artcg.runtime.writers; "
            "print(sorted(m for m in ('torch', 'trimesh', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert out.stdout.strip() == "[]", out.stdout
