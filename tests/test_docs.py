"""The documentation names things that exist: the public API, the README's names, paths and commands,
and the modules, functions and classes that docstrings refer to.

The README's commands are parsed by the real parsers of train.py, export.py, the data tools, the
benchmarks and ``artcg`` (an unknown verb or flag fails here); the ones a user runs to make hair
are run for real in tests/test_readme_commands.py.
"""

import argparse
import ast
import importlib
import os
import re
import runpy
import shlex
import sys

import pytest

import artcg
from conftest import ROOT

README = os.path.join(ROOT, "README.md")
PACKAGE = os.path.join(ROOT, "artcg")


def readme():
    with open(README, encoding="utf-8") as f:
        return f.read()


def code_blocks(text, lang):
    return re.findall(rf"^```{lang}\n(.*?)^```", text, flags=re.S | re.M)


def resolve(dotted):
    """The object a dotted name ``artcg.a.b.C.m`` names: the longest importable module prefix, then
    attributes. Raises ImportError / AttributeError when it names nothing."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:cut]))
        except ModuleNotFoundError:
            continue
        for name in parts[cut:]:
            obj = getattr(obj, name)
        return obj
    raise ImportError(f"no module in {dotted!r}")


# --- the public API


def test_every_name_in_all_resolves():
    missing = []
    for name in artcg.__all__:
        try:
            if getattr(artcg, name) is None:
                missing.append(f"{name}: None")
        except AttributeError as exc:
            missing.append(f"{name}: {exc}")
    assert not missing, f"artcg.__all__ names what artcg does not have: {missing}"


def test_an_unknown_top_level_name_is_an_attribute_error():
    with pytest.raises(AttributeError, match="no attribute 'train_models'"):
        artcg.train_models  # noqa: B018


def test_every_artcg_name_in_the_readme_resolves():
    text = readme()
    names = sorted(set(re.findall(r"(?<![\w/-])artcg(?:\.[A-Za-z_]\w*)+", text)))
    assert len(names) >= 10, names  # the parse found the API paragraphs
    bad = []
    for name in names:
        parts = name.split(".")
        if len(parts) == 2 and not parts[1].startswith("__") and parts[1] not in artcg.__all__ and not os.path.isfile(
                os.path.join(PACKAGE, parts[1] + ".py")) and not os.path.isdir(os.path.join(PACKAGE, parts[1])):
            bad.append(f"{name}: neither a module nor in artcg.__all__")
            continue
        try:
            resolve(name)
        except (ImportError, AttributeError) as exc:
            bad.append(f"{name}: {exc}")
    assert not bad, "the README names what artcg does not have:\n" + "\n".join(bad)


def test_the_readme_api_section_lists_all_of_all():
    section = readme().split("## Python API", 1)
    assert len(section) == 2, "the README has no '## Python API' section"
    body = section[1].split("\n## ", 1)[0]
    listed = set(re.findall(r"`artcg\.(\w+)", body))
    assert set(artcg.__all__) - {"__version__"} <= listed, set(artcg.__all__) - listed - {"__version__"}


def test_the_readme_python_blocks_run(tmp_path, small_run, monkeypatch):
    """Each Python example, with the README's runs/rbf replaced by a small trained run and the shared
    MakeHuman folder by a small synthetic one; each ends with strands decoded at one latent point."""
    blocks = code_blocks(readme(), "python")
    assert len(blocks) >= 2
    monkeypatch.chdir(tmp_path)
    for block in blocks:
        code = (block.replace("runs/rbf", str(small_run))
                .replace("../shared/data/makehuman-hair", str(small_run / "meshes"))
                .replace("../shared/data/makehuman-head.obj", str(small_run / "meshes" / "head.obj")))
        scope = {"u": 12.0, "v": 34.0}
        exec(compile(code, "README.md", "exec"), scope)  # noqa: S102
        strands, likelihood = scope["strands"], scope["likelihood"]
        assert strands.shape[0] == 1 and strands.shape[-1] == 3 and 0.0 <= float(likelihood[0]) <= 1.0


# --- paths


TRACKED_DIRS = ("artcg", "tests", "benchmarks", "data_tools", "integrations", "configs", "web")
GENERATED = ("artcg/hosts/web/static/vendor", "web/node_modules", "tests/artifacts")  # made by builds and tests


def test_every_project_path_in_the_readme_exists():
    text = readme()
    paths = set(re.findall(rf"(?<![\w./-])((?:{'|'.join(TRACKED_DIRS)})/[\w./-]*\w)", text))
    paths |= set(re.findall(r"(?<![\w./-])(\w+\.py)\b", text))
    assert len(paths) >= 20
    files = {os.path.relpath(os.path.join(d, f), ROOT) for d, _, fs in os.walk(ROOT)
             if "/." not in d and "node_modules" not in d for f in fs}
    basenames = {os.path.basename(f) for f in files}
    bad = [p for p in sorted(paths)
           if not p.startswith(GENERATED) and not os.path.exists(os.path.join(ROOT, p))
           and not ("/" not in p and p in basenames)]
    assert not bad, f"the README names files the project does not have: {bad}"


# --- docstrings


ROLE = re.compile(r":(func|meth|class|mod|data|attr):`~?([\w.]+)`")


def _module_sources():
    for folder, _, files in os.walk(PACKAGE):
        for f in files:
            if f.endswith(".py"):
                path = os.path.join(folder, f)
                mod = os.path.relpath(path, ROOT)[:-3].replace(os.sep, ".").removesuffix(".__init__")
                yield mod, path


def _defined_names(path):
    """Every function, class, method and module-level name defined in a file."""
    with open(path, encoding="utf-8") as f:
        tree = ast.parse(f.read())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for t in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names.update(n.id for n in ast.walk(t) if isinstance(n, ast.Name))
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names.update((a.asname or a.name).split(".")[0] for a in node.names)
    return names


def test_docstring_references_name_what_exists():
    bad = []
    for mod, path in _module_sources():
        with open(path, encoding="utf-8") as f:
            text = f.read()
        local = None
        for role, ref in ROLE.findall(text):
            if ref.startswith("artcg"):
                try:
                    resolve(ref)
                except (ImportError, AttributeError) as exc:
                    bad.append(f"{os.path.relpath(path, ROOT)}: :{role}:`{ref}` ({exc})")
                continue
            local = _defined_names(path) if local is None else local
            head, _, tail = ref.partition(".")
            if head not in local and not (tail and tail in local):
                bad.append(f"{os.path.relpath(path, ROOT)}: :{role}:`{ref}` is defined nowhere in {mod}")
    assert not bad, "docstrings refer to names that have moved or gone:\n" + "\n".join(bad)


# --- commands


class _Parsed(Exception):
    pass


def _parse_only(monkeypatch):
    """Every ArgumentParser stops right after parsing: a command is checked, nothing runs."""
    real = argparse.ArgumentParser.parse_args

    def parse_args(self, args=None, namespace=None):
        raise _Parsed(real(self, args, namespace))

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_args)


def _expand(line):
    """A README usage line as one concrete command: options in [...] taken, the first of a|b, and
    placeholders (..., INPUT...) given a value."""
    line = line.split("  #", 1)[0].strip()
    line = re.sub(r"\[([^\[\]]*)\]", r"\1", re.sub(r"\[([^\[\]]*)\]", r"\1", line))
    line = re.sub(r"(\S+)\|\S+", r"\1", line)
    line = line.replace("INPUT...", "mesh.obj").replace(" ...", "")
    return re.sub(r"(?<= )(N|K|SECONDS)(?= |$)", "2", line)  # --jobs N, --seed K, --time-limit SECONDS


def readme_commands():
    cmds = []
    for block in code_blocks(readme(), "bash"):
        for line in block.replace("\\\n", " ").splitlines():
            for part in line.split("&&"):
                part = _expand(part)
                if part.startswith(("python ", "artcg ")) and not part.startswith(("python -m", "python3")):
                    cmds.append(part)
    return cmds


def test_the_readme_has_its_commands():
    cmds = readme_commands()
    assert any(c.startswith("python train.py") for c in cmds) and any(c.startswith("artcg generate") for c in cmds)


@pytest.mark.parametrize("command", readme_commands())
def test_every_readme_command_parses(command, monkeypatch, tmp_path):
    argv = shlex.split(command)
    _parse_only(monkeypatch)
    monkeypatch.chdir(tmp_path)
    if argv[0] == "artcg":
        from artcg.hosts import cli
        entry = lambda: cli.main(argv[1:])  # noqa: E731
    else:
        script = os.path.join(ROOT, argv[1])
        assert os.path.isfile(script), f"{command}: no such script {argv[1]}"
        monkeypatch.setattr(sys, "argv", [script, *argv[2:]])
        entry = lambda: runpy.run_path(script, run_name="__main__")  # noqa: E731
    try:
        entry()
    except _Parsed:
        return
    except SystemExit as exc:
        pytest.fail(f"{command}: the parser refused it (exit {exc.code})")
    pytest.fail(f"{command}: ran without parsing any arguments")
