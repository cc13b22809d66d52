"""Build the artcg hair Blender extension zip, with the artcg modules it needs and onnxruntime wheels.

    python integrations/blender/build.py [--out dist] [--platform linux-x64 ...] [--no-wheels]

The zip holds artcg_hair/ plus, as artcg_hair/_artcg, a copy of every artcg
module the add-on needs, so the extension needs no artcg install. That set is
computed, not listed: the modules ``artcg_hair/_deps.py`` imports, and every
artcg module they import in turn through relative imports (``from .x import``,
``from . import x``, ``from ..pkg.x import``; the ``__init__.py`` of each
package on the way), found by reading their source with :mod:`ast`
(:func:`vendored_modules`). At module top level a bundled module may import only
the standard library, numpy, onnxruntime and bpy; anything else (torch, trimesh,
Pillow, scipy, ...) is a build error naming the file, the line and the chain of
imports that brought the module in. Imports inside functions (or guarded by
``try: ... except ImportError``) may need more: such an artcg module is bundled
when it can be, and otherwise must be one of ``LEFT_OUT``, each with the reason
the add-on never reaches it (checked both ways: an unlisted one and a stale
entry are errors). Imports made with importlib (artcg/__init__.py's names on
first use) are not seen; tests/test_blender_zip.py runs the installed zip's
entry points with artcg, torch, trimesh, PIL and scipy blocked, which catches
what reading the source cannot.

Unless --no-wheels, ``pip download`` fetches the onnxruntime wheels for
Blender's Python (3.11) on each platform into wheels/ and the manifest lists
them, so Blender installs onnxruntime with the extension (numpy ships with
Blender). Install the zip in Blender: Edit > Preferences > Get Extensions >
Install from Disk.
"""

import argparse
import ast
import os
import re
import shutil
import subprocess
import sys
import tempfile
import zipfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
ADDON = os.path.join(HERE, "artcg_hair")
SRC = os.path.join(ROOT, "artcg")
PLATFORMS = {  # Blender platform name -> pip platform tag
    "linux-x64": "manylinux_2_28_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
}
# what a bundled module may import at module top level, beside the standard library
RUNTIME = {"numpy", "onnxruntime", "bpy", "bpy_extras", "mathutils", "bmesh", "gpu", "gpu_extras", "blf", "aud",
           "idprop", "imbuf", "bl_math"}
# artcg modules that bundled modules import only inside functions the add-on never calls, and that cannot be
# bundled (they need more than RUNTIME at top level): module (dotted, inside artcg) -> why the add-on never needs it
LEFT_OUT = {
    "model.hair_model": "runtime.source.Source on a run folder (a torch model); the add-on opens decoder.onnx",
    "model.plots": "runtime.source.Source.manifold_image of a run folder (torch); the add-on loads the decoder's PNG",
    "hosts.preview": "hosts.experiment.target_image, the browser's pictures of the targets (Pillow)",
    "geometry.render": "hosts.experiment.target_image, the browser's pictures of the targets (Pillow)",
    "geometry.mesh": "geometry.scalp.load_head, a head mesh file (trimesh); the add-on's scalp is the decoder's sphere",
}


class VendorError(Exception):
    """The add-on's artcg modules cannot be bundled as they are (the message says why and where)."""


def _catches_import_error(handler):
    names = {"ImportError", "ModuleNotFoundError", "Exception", "BaseException"}
    t = handler.type
    if t is None:
        return True
    return any(isinstance(e, ast.Name) and e.id in names for e in (t.elts if isinstance(t, ast.Tuple) else [t]))


class _Imports(ast.NodeVisitor):
    """Every import statement of a module, with whether it runs when the module is imported.

    Deferred (not at import): inside a function, in the body of a ``try`` that catches ImportError,
    under ``if TYPE_CHECKING``. Class bodies run at import.
    """

    def __init__(self):
        self.found, self.at_import = [], True

    def _deferred(self, nodes):
        old, self.at_import = self.at_import, False
        for n in nodes:
            self.visit(n)
        self.at_import = old

    def visit_FunctionDef(self, node):
        self._deferred(node.body)

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_Lambda(self, node):
        pass  # an expression: holds no import statement

    def visit_Try(self, node):
        if any(_catches_import_error(h) for h in node.handlers):
            self._deferred(node.body)
            for n in node.handlers + node.orelse + node.finalbody:
                self.visit(n)
        else:
            self.generic_visit(node)

    visit_TryStar = visit_Try

    def visit_If(self, node):
        t = node.test
        if (isinstance(t, ast.Name) and t.id == "TYPE_CHECKING") or (
                isinstance(t, ast.Attribute) and t.attr == "TYPE_CHECKING"):
            self._deferred(node.body)
            for n in node.orelse:
                self.visit(n)
        else:
            self.generic_visit(node)

    def visit_Import(self, node):
        self.found.append((node, self.at_import))

    visit_ImportFrom = visit_Import


def _imports(path):
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read(), path)
    v = _Imports()
    v.visit(tree)
    return v.found


def _allowed(top):
    return top in RUNTIME or top in sys.stdlib_module_names


class _Tree:
    """The artcg source tree: dotted module names ('' for the package itself, 'x', 'sub.x') -> files."""

    def __init__(self, src):
        self.src = src

    def is_package(self, name):
        return os.path.isfile(os.path.join(self.src, *name.split("."), "__init__.py")) if name else True

    def file(self, name):
        """The module's file relative to the source folder, or None when there is no such module."""
        parts = name.split(".") if name else []
        if self.is_package(name):
            rel = os.path.join(*parts, "__init__.py")
        else:
            rel = os.path.join(*parts) + ".py"
        return rel if os.path.isfile(os.path.join(self.src, rel)) else None

    def parents(self, name):
        """The packages a module's import imports first: '', 'a', 'a.b' for 'a.b.c'."""
        parts = name.split(".") if name else []
        return [".".join(parts[:k]) for k in range(len(parts))]

    def where(self, name, line=None):
        rel = self.file(name) or name
        return f"artcg/{rel.replace(os.sep, '/')}" + (f":{line}" if line else "")

    def targets(self, name, node):
        """The artcg modules a relative import statement of module ``name`` imports."""
        parts = name.split(".") if name else []
        package = parts if self.is_package(name) else parts[:-1]
        up = node.level - 1
        if up > len(package):
            raise VendorError(f"{self.where(name, node.lineno)}: 'from {'.' * node.level}{node.module or ''} import' "
                              "goes above the artcg package")
        base = package[:len(package) - up] + (node.module.split(".") if node.module else [])
        base_name = ".".join(base)
        if self.file(base_name) is None:
            raise VendorError(f"{self.where(name, node.lineno)}: imports {'.' * node.level}{node.module or ''}, "
                              f"which is not a module of artcg (no {self.where(base_name)})")
        found = [base_name]
        for alias in node.names:
            sub = ".".join(base + [alias.name])
            if alias.name != "*" and self.is_package(base_name) and self.file(sub) is not None:
                found.append(sub)  # a submodule; otherwise a name defined in base
        return found


def _roots(addon):
    """The artcg modules the add-on imports (from its _deps.py), checked: both of _deps' branches agree, and no
    other add-on module imports artcg or its bundled copy directly or needs more than RUNTIME at top level."""
    dev, bundled = set(), set()
    for fname in sorted(os.listdir(addon)):
        if not fname.endswith(".py"):
            continue
        path = os.path.join(addon, fname)
        for node, at_import in _imports(path):
            if isinstance(node, ast.Import):
                mods = [(0, a.name, None) for a in node.names]
            else:
                mods = [(node.level, node.module or "", a.name) for a in node.names]
            for level, mod, name in mods:
                top = mod.split(".")[0]
                if (level == 0 and top == "artcg") or (level == 1 and top == "_artcg"):
                    if fname != "_deps.py":
                        raise VendorError(f"{path}:{node.lineno}: imports {'.' * level}{mod} directly; the add-on's "
                                          "artcg modules come through _deps.py (the checkout's artcg, else the "
                                          "bundled copy)")
                    sub = mod.split(".")[1:]
                    (dev if level == 0 else bundled).add((".".join(sub), name))
                elif level == 0 and at_import and not _allowed(top):
                    raise VendorError(f"{path}:{node.lineno}: imports {mod} at module top level; the add-on may "
                                      "need only the standard library, numpy, onnxruntime and bpy there")
    if not dev and not bundled:
        raise VendorError(f"{addon}/_deps.py: imports no artcg module (expected 'from artcg import ...' and "
                          "'from ._artcg import ...')")
    if dev != bundled:
        def show(names):
            return ", ".join(sorted(".".join(p for p in pair if p) for pair in names)) or "nothing"
        raise VendorError(f"{addon}/_deps.py: the development branch imports {show(dev)} from artcg but the "
                          f"bundled branch {show(bundled)} from ._artcg; they must name the same modules")
    return dev


def vendored_modules(addon=ADDON, src=SRC, left_out=None):
    """The artcg modules the add-on's zip must carry: {dotted name: file relative to ``src``}.

    The closure of ``_deps.py``'s imports over relative imports (see the module docstring);
    ``left_out`` (default ``LEFT_OUT``) the deferred imports allowed to stay out.
    Raises :class:`VendorError` with the file, line and import chain when it cannot be bundled.
    """
    left_out = LEFT_OUT if left_out is None else left_out
    tree = _Tree(src)
    memo = {}  # module -> (eager imports needed: [(target, line)], deferred: [(target, line)], problem or None)

    def scan(name):
        if name not in memo:
            path = os.path.join(src, tree.file(name))
            eager, deferred, problem = [(p, None) for p in tree.parents(name)], [], None
            for node, at_import in _imports(path):
                if isinstance(node, ast.ImportFrom) and node.level:
                    (eager if at_import else deferred).extend((t, node.lineno) for t in tree.targets(name, node))
                    continue
                for mod in ([a.name for a in node.names] if isinstance(node, ast.Import) else [node.module]):
                    top = mod.split(".")[0]
                    if top == "artcg":
                        raise VendorError(f"{tree.where(name, node.lineno)}: imports {mod} absolutely; in the "
                                          "Blender zip the package is artcg_hair._artcg, so artcg modules must "
                                          "import each other relatively (from .x import ...)")
                    if at_import and not _allowed(top) and problem is None:
                        problem = f"{tree.where(name, node.lineno)} imports {mod} at module top level"
            memo[name] = (eager, deferred, problem)
        return memo[name]

    def blocker(name, seen=None):
        """Why ``name`` cannot be bundled: (its own or an eager dependency's top-level import, the chain of eager
        imports from ``name`` to that module), or None."""
        seen = set() if seen is None else seen
        if name in seen:
            return None
        seen.add(name)
        eager, _, problem = scan(name)
        if problem:
            return problem, [name]
        for target, _ in eager:
            found = blocker(target, seen)
            if found:
                return found[0], [name] + found[1]
        return None

    vendored, skipped = {}, {}
    todo = []
    for base, name in sorted(_roots(addon), key=lambda r: (r[0], r[1] or "")):
        sub = ".".join(p for p in (base, name) if p)
        mod = sub if name and tree.file(sub) is not None and tree.is_package(base) else base
        if tree.file(mod) is None:
            raise VendorError(f"{addon}/_deps.py imports artcg.{sub}, which is not a module of artcg")
        todo.append((mod, ["_deps"], True, None))

    def show(m):
        return m or "artcg"  # '' is the package itself, artcg/__init__.py

    while todo:
        name, chain, at_import, line = todo.pop(0)  # chain: the modules that brought it in, _deps first
        if name in vendored:
            continue
        found = blocker(name)
        if found:
            why, tail = found
            if at_import:
                via = " -> ".join(map(show, chain + tail))
                raise VendorError(f"artcg module '{show(tail[-1])}' cannot go into the Blender zip: {why} "
                                  f"(brought in by {via}); the add-on may need only the standard library, numpy, "
                                  "onnxruntime and bpy at module top level: import it inside the function that "
                                  "needs it")
            skipped.setdefault(name, (chain[-1], line, why))
            continue
        vendored[name] = tree.file(name)
        eager, deferred, _ = scan(name)
        todo += [(t, chain + [name], True, ln) for t, ln in eager]
        todo += [(t, chain + [name], False, ln) for t, ln in deferred]
    skipped = {k: v for k, v in skipped.items() if k not in vendored}
    unlisted = sorted(set(skipped) - set(left_out))
    if unlisted:
        lines = [f"{tree.where(skipped[m][0], skipped[m][1])} imports '{show(m)}' inside a function (or guarded), and "
                 f"it cannot be bundled: {skipped[m][2]}" for m in unlisted]
        raise VendorError("; ".join(lines) + ". If the add-on can reach that function, make the module need only "
                          "the standard library, numpy, onnxruntime and bpy at top level; if it never can, add it to "
                          "LEFT_OUT in integrations/blender/build.py with the reason")
    stale = sorted(set(left_out) - set(skipped))
    if stale:
        raise VendorError(f"LEFT_OUT in integrations/blender/build.py names {', '.join(stale)}, which no bundled "
                          "module imports (or which is bundled now): remove the entry")
    return dict(sorted(vendored.items()))


def build(out, platforms, wheels=True, onnxruntime="1.32.0"):
    modules = vendored_modules()  # first: a module that cannot be bundled stops the build before any work
    stage = tempfile.mkdtemp()
    pkg = os.path.join(stage, "artcg_hair")
    shutil.copytree(ADDON, pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "_artcg", "wheels"))
    vendor = os.path.join(pkg, "_artcg")
    for rel in modules.values():  # artcg/__init__.py becomes _artcg/__init__.py, artcg/x/y.py _artcg/x/y.py
        os.makedirs(os.path.dirname(os.path.join(vendor, rel)), exist_ok=True)
        shutil.copy(os.path.join(SRC, rel), os.path.join(vendor, rel))
    manifest_path = os.path.join(pkg, "blender_manifest.toml")
    manifest = open(manifest_path).read()
    if wheels:
        wdir = os.path.join(pkg, "wheels")
        for plat in platforms:
            subprocess.run([sys.executable, "-m", "pip", "download", f"onnxruntime=={onnxruntime}", "--no-deps",
                            "--only-binary=:all:", "--python-version", "3.11", "--platform", PLATFORMS[plat],
                            "-d", wdir, "-q"], check=True)
        names = sorted(os.listdir(wdir))
        listing = ("wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in names) + "]\n"
                   + "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]\n")
        manifest = re.sub(r"^# wheels = \[\]\n", listing, manifest, flags=re.M)
    with open(manifest_path, "w") as f:
        f.write(manifest)
    version = re.search(r'^version = "([^"]+)"', manifest, re.M).group(1)
    os.makedirs(out, exist_ok=True)
    target = os.path.join(out, f"artcg_hair-{version}.zip")
    tmp = target + ".tmp"
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as z:
        for folder, _, files in os.walk(pkg):
            for name in files:
                full = os.path.join(folder, name)
                z.write(full, os.path.relpath(full, pkg))  # the manifest sits at the zip's root
    os.replace(tmp, target)
    shutil.rmtree(stage)
    return target


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=os.path.join(ROOT, "dist"))
    ap.add_argument("--platform", nargs="+", choices=sorted(PLATFORMS), default=sorted(PLATFORMS))
    ap.add_argument("--no-wheels", action="store_true", help="leave onnxruntime to Blender's environment")
    args = ap.parse_args()
    try:
        target = build(args.out, args.platform, not args.no_wheels)
    except VendorError as exc:
        sys.exit(f"build.py: {exc}")
    print(f"wrote {target}, bundling artcg modules: {', '.join(m or '__init__' for m in vendored_modules())}")


if __name__ == "__main__":
    main()
