"""A mesh that runs over the extraction time limit: only its worker process is stopped; the caller
survives, the batch reports that mesh (file and limit) and extracts and writes the rest."""

import multiprocessing
import os
import shutil
import threading
import time

import numpy as np
import pytest

from artcg.extraction import dataset, synth
from artcg.config import load_config
from conftest import ROOT

LIMIT = 2.0


@pytest.fixture(scope="module")
def meshes(tmp_path_factory):
    folder = tmp_path_factory.mktemp("meshes")
    synth.write_set(str(folder), 3, seed=5, kinds=("cards",))
    first = sorted(p for p in os.listdir(folder) if p.endswith(".obj") and p != "head.obj")[0]
    shutil.copy(folder / first, folder / "slow_style.obj")
    return folder


@pytest.fixture
def slow_mesh(monkeypatch):
    """extract_mesh as it is, except that it hangs on slow_style.obj (worker processes are forked
    from this one, so they run the patched function)."""
    real = dataset.extract_mesh

    def extract_mesh(path, *args, **kwargs):
        if os.path.basename(path) == "slow_style.obj":
            time.sleep(300)
        return real(path, *args, **kwargs)

    monkeypatch.setattr(dataset, "extract_mesh", extract_mesh)


def _config():
    return load_config(os.path.join(ROOT, "configs", "small.toml"))


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_mesh_over_the_time_limit_is_skipped_and_the_rest_extracted(meshes, slow_mesh, jobs):
    seen = []
    ds = dataset.extract([str(meshes)], _config(), head=str(meshes / "head.obj"), jobs=jobs, time_limit=LIMIT,
                         on_mesh=seen.append)
    errors = [r for r in ds.reports if "error" in r]
    assert [os.path.basename(r["path"]) for r in errors] == ["slow_style.obj"]
    assert "slow_style.obj" in errors[0]["error"] and f"time limit of {LIMIT:g} s" in errors[0]["error"]
    assert len(ds) == 3 and "slow_style" not in list(ds.names)
    assert any("error" in r for r in seen)  # reported as it happened, not only at the end
    assert not multiprocessing.active_children()  # the stopped worker is gone


def test_the_time_limited_result_equals_the_in_process_one(meshes):
    cfg, head = _config(), str(meshes / "head.obj")
    a = dataset.extract([str(meshes)], cfg, head=head)
    b = dataset.extract([str(meshes)], cfg, head=head, time_limit=60)
    np.testing.assert_array_equal(a.strands, b.strands)
    assert list(a.names) == list(b.names)


def test_the_callers_process_runs_no_watchdog(meshes):
    """The orphan watch exits its process when the parent changes: in a notebook or a host application
    that would kill the caller, so it runs in worker processes only."""
    dataset.extract([str(meshes / "slow_style.obj")], _config(), head=str(meshes / "head.obj"))
    watches = [t for t in threading.enumerate()
               if t.name == dataset.ORPHAN_WATCH or getattr(t, "_target", None) is dataset._orphan_watch]
    assert not watches


def test_the_command_line_batch_writes_the_rest(meshes, slow_mesh, tmp_path, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("extract_tool", os.path.join(ROOT, "data_tools", "extract.py"))
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    out = tmp_path / "ds.npz"
    assert tool.main([str(meshes), "--head", str(meshes / "head.obj"), "--config",
                      os.path.join(ROOT, "configs", "small.toml"), "--out", str(out),
                      "--time-limit", str(LIMIT)]) == 0
    err = capsys.readouterr().err
    assert "slow_style.obj" in err and "time limit" in err
    assert len(dataset.load_dataset(out)) == 3


def test_a_time_limit_must_be_positive(meshes):
    with pytest.raises(ValueError, match="time_limit"):
        dataset.extract([str(meshes)], _config(), head=str(meshes / "head.obj"), time_limit=0)
