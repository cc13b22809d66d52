"""Nothing the user has is lost: retrains keep (or refuse to touch) user files, export never overwrites the
run's own files, and what an interrupted train.py left behind is cleaned up or restored."""

import os

import pytest

import export as export_cli
import train
from artcg.config import load_config
from artcg.dataset import synthetic_dataset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "configs", "small.toml")
FAST = ["--adam-iters", "20", "--lbfgs-iters", "60", "--no-loo", "--kernel", "rbf"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_dataset(tmp_path_factory.mktemp("synth"), count=6, seed=2, config=load_config(SMALL))[1]


@pytest.fixture()
def run(data, tmp_path):
    out = tmp_path / "run"
    assert train.main(["--data", data, "--out", str(out), *FAST]) == 0
    return out


def test_a_retrain_refuses_to_drop_the_activity_log_and_keeps_it_with_force(data, run, capsys):
    log = run / "activity.jsonl"
    log.write_text('{"a record": 1}\n')
    assert export_cli.main([str(run)]) == 0
    capsys.readouterr()
    assert train.main(["--data", data, "--out", str(run), *FAST]) == 1
    err = capsys.readouterr().err
    assert "activity.jsonl" in err and "--force" in err
    assert log.read_text() == '{"a record": 1}\n'  # untouched
    assert train.main(["--data", data, "--out", str(run), *FAST, "--force"]) == 0
    assert log.read_text() == '{"a record": 1}\n'  # carried into the new run
    assert not (run / "decoder.onnx").exists()  # the old model's decoder does not outlive it
    assert (run / "model.json").exists()
    assert [p for p in os.listdir(run.parent) if p.startswith(".")] == []


@pytest.mark.parametrize("target", ["model.json", "model.npz", "metrics.json", "decoder.txt", "."])
def test_export_never_overwrites_the_run_or_writes_a_non_onnx_file(run, capsys, target):
    before = {f: (run / f).read_bytes() for f in os.listdir(run)}
    assert export_cli.main([str(run), "--out", str(run / target)]) == 1
    assert "error:" in capsys.readouterr().err
    assert {f: (run / f).read_bytes() for f in os.listdir(run)} == before


def test_what_an_interrupted_train_left_is_cleaned_or_restored(data, run, capsys):
    parent = run.parent
    (parent / ".run.tmp-abc").mkdir()
    (parent / ".run.tmp-abc" / "model.npz").write_bytes(b"half")
    assert train.main(["--data", data, "--out", str(run), *FAST]) == 0
    assert "left by an interrupted run" in capsys.readouterr().err
    assert [p for p in os.listdir(parent) if p.startswith(".")] == []
    # killed between moving the old run aside and moving the new one in: the old run comes back
    stash = parent / ".run.old-xyz"
    stash.mkdir()
    os.replace(run, stash / "run")
    assert train.main(["--data", data, "--out", str(parent / "other"), *FAST]) == 0  # another run: untouched
    assert stash.exists()
    assert train.clean_stale(str(run)).startswith("restored")
    assert (run / "model.json").exists() and not stash.exists()


def test_killing_extract_leaves_no_worker_behind(tmp_path):
    """data_tools/extract.py --jobs 2, killed with SIGKILL mid-batch: its workers exit within seconds."""
    import signal
    import subprocess
    import sys
    import time

    from artcg.synth import write_set

    meshes = tmp_path / "meshes"
    write_set(meshes, 40, seed=4)
    proc = subprocess.Popen([sys.executable, os.path.join(ROOT, "data_tools", "extract.py"), str(meshes),
                             "--head", str(meshes / "head.obj"), "--jobs", "2", "--out", str(tmp_path / "ds.npz")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def children():
        res = subprocess.run(["pgrep", "-P", str(proc.pid)], capture_output=True, text=True)
        return [int(p) for p in res.stdout.split()]

    deadline = time.monotonic() + 60
    while len(children()) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
    workers = children()
    assert len(workers) >= 2, "the workers never started"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()

    def alive(pid):
        try:
            with open(f"/proc/{pid}/stat") as f:
                return f.read().split()[2] != "Z"  # a zombie is gone, only not yet reaped
        except FileNotFoundError:
            return False
    deadline = time.monotonic() + 10
    while any(alive(w) for w in workers) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not any(alive(w) for w in workers)
    assert not (tmp_path / "ds.npz").exists()  # and no half-written dataset
