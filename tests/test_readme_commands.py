"""The README's commands that make hair, run as written on a small trained run.

``runs/rbf`` becomes a copy of a small run (model files and decoder.onnx), ``head.obj`` its synthetic
head, ``some-hair.obj`` one of its synthetic meshes; outputs land in a temporary folder. Every
README command is also parsed by its real parser in tests/test_docs.py; train.py's own runs are in
tests/test_train.py, and ``artcg serve`` in tests/test_browser.py and tests/test_serve_security.py.
"""

import os
import shlex
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT
from test_docs import _expand, code_blocks, readme


def _block(heading):
    text = readme().split(heading, 1)[1]
    return code_blocks(text, "bash")[0]


def _commands(heading, prefix):
    out = []
    for line in _block(heading).replace("\\\n", " ").splitlines():
        line = _expand(line)
        if line.startswith(prefix):
            out.append(line)
    return out


GENERATE = _commands("## Generating hair", "artcg ")
EXPORT = _commands("## The ONNX decoder", "python export.py")


@pytest.fixture(scope="module")
def workdir(small_run, tmp_path_factory):
    work = tmp_path_factory.mktemp("readme")
    shutil.copytree(small_run, work / "runs" / "rbf")
    shutil.copy(small_run / "head.obj", work / "head.obj")
    shutil.copy(small_run / "hair.obj", work / "some-hair.obj")
    _log_two_selections(work / "runs" / "rbf")
    return work


def _log_two_selections(run):
    """Two selections in the run's activity log, as the browser explorer writes them (for artcg activity)."""
    import json

    from artcg.hosts import activity
    from artcg.runtime.decoder import Runtime

    rt = Runtime(run / "decoder.onnx")
    with open(run / "activity.jsonl", "w") as f:
        for i, pixel in enumerate([(40.0, 60.0), (200.0, 120.0)]):
            latent = rt.pixel_to_latent(*pixel)
            strands, variance, likelihood = rt.decode([latent])
            rec = activity.record(host="browser", model="rbf", model_file="decoder.onnx", started=f"t{i}",
                                  seconds=2.0 + i, cursor_path=[[0.0, 0.0], list(pixel)], pixel=pixel,
                                  latent=latent, likelihood=likelihood[0], variance=variance[0], strands=strands[0])
            f.write(json.dumps(rec) + "\n")


def _run(command, cwd):
    argv = shlex.split(command)
    if argv[0] == "artcg":
        exe = [sys.executable, "-m", "artcg.hosts.cli"]
    else:  # python SCRIPT.py: the project's script, run from the work folder
        exe, argv = [sys.executable, os.path.join(ROOT, argv[1])], argv[1:]
    env = {**os.environ, "PYTHONPATH": ROOT}
    return subprocess.run([*exe, *argv[1:]], cwd=cwd, capture_output=True, text=True, env=env, timeout=600)


def test_the_readme_lists_the_commands():
    assert len(GENERATE) >= 5 and EXPORT


@pytest.mark.parametrize("command", EXPORT + GENERATE)
def test_readme_command_runs_as_written(command, workdir):
    res = _run(command, workdir)
    said = res.stdout + res.stderr
    assert res.returncode == 0, f"{command}\n{said[-2000:]}"
    assert "Traceback" not in said
    if "--out" in command:
        out = shlex.split(command)[shlex.split(command).index("--out") + 1]
        assert os.path.exists(workdir / out), f"{command}: wrote no {out}"
