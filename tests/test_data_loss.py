"""Nothing the user has is lost: retrains keep (or refuse to touch) user files, export never overwrites the
run's own files, and what an interrupted train.py left behind is cleaned up or restored."""

import os
import shutil

import pytest

import export as export_cli
import train
from artcg.config import load_config
from conftest import synthetic_set

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SMALL = os.path.join(ROOT, "configs", "small.toml")
FAST = ["--adam-iters", "20", "--lbfgs-iters", "60", "--no-loo", "--kernel", "rbf"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return synthetic_set(tmp_path_factory, 6, 2, load_config(SMALL))[1]  # small_decoder(.., 6, 2)'s data


@pytest.fixture(scope="module")
def trained(data, tmp_path_factory):
    """One train.py run for the module."""
    out = tmp_path_factory.mktemp("trained") / "run"
    assert train.main(["--data", data, "--out", str(out), *FAST]) == 0
    return out


@pytest.fixture()
def run(trained, tmp_path):
    """A run directory as train.py leaves it: each test's own copy of the module's run, at tmp_path / "run"."""
    out = tmp_path / "run"
    shutil.copytree(trained, out)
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
    assert "removed" in capsys.readouterr().err
    assert [p for p in os.listdir(parent) if p.startswith(".")] == []
    # killed between moving the old run aside and moving the new one in: the old run comes back
    stash = parent / ".run.old-xyz"
    stash.mkdir()
    os.replace(run, stash / "run")
    assert train.main(["--data", data, "--out", str(parent / "other"), *FAST]) == 0  # another run: untouched
    assert stash.exists()
    capsys.readouterr()
    from artcg.files import recover_run
    assert recover_run(str(run)).startswith(f"restored {run}")
    assert (run / "model.json").exists() and not stash.exists()
    assert f"restored {run}" in capsys.readouterr().err


def killed_states(run, user_file=False):
    """What a train.py killed in its write phase leaves: a half-written .run.tmp-* folder, and (killed between
    its two renames) the previous run moved into .run.old-*/run with no run directory; with ``user_file``,
    train.py --force had carried the user's activity.jsonl into the temporary run."""
    (run.parent / ".run.tmp-abc").mkdir()
    (run.parent / ".run.tmp-abc" / "manifold.png").write_bytes(b"half")
    if user_file:
        os.replace(run / "activity.jsonl", run.parent / ".run.tmp-abc" / "activity.jsonl")
    (run.parent / ".run.old-xyz").mkdir()
    os.replace(run, run.parent / ".run.old-xyz" / "run")


def dot_entries(folder):
    return sorted(p for p in os.listdir(folder) if p.startswith("."))


def test_every_command_recovers_the_run_a_killed_train_left(run, tmp_path, capsys):
    """export.py RUN, artcg generate RUN (or RUN/decoder.onnx), artcg preview RUN and artcg serve's model
    lookup find the run an interrupted train.py moved aside, and say so once on stderr; the half-written
    folder is removed."""
    from artcg.hosts import cli
    from artcg.hosts.serve import resolve_model

    metrics = (run / "metrics.json").read_bytes()
    (run / "activity.jsonl").write_text('{"a record": 1}\n')
    killed_states(run, user_file=True)
    assert export_cli.main([str(run)]) == 0
    err = capsys.readouterr().err
    print(err)
    assert err.count("\n") == 1 and f"restored {run}" in err and ".run.tmp-abc" in err and "removed" in err
    assert (run / "metrics.json").read_bytes() == metrics and (run / "decoder.onnx").exists()
    assert (run / "activity.jsonl").read_text() == '{"a record": 1}\n'  # the user's file is not lost
    assert dot_entries(run.parent) == []
    for argv in (["generate", "RUN", "--latent", "0", "0", "--out", str(tmp_path / "hair.obj")],
                 ["generate", "RUN/decoder.onnx", "--latent", "0", "0", "--out", str(tmp_path / "hair2.obj")],
                 ["preview", "RUN", "--grid", "1", "--thumb", "32", "--out", str(tmp_path / "p.png")]):
        killed_states(run)
        argv = [a.replace("RUN", str(run)) if a.startswith("RUN") else a for a in argv]
        assert cli.main(argv) == 0, capsys.readouterr().err
        err = capsys.readouterr().err
        print(argv[:2], err)
        assert f"restored {run}" in err and "no such run" not in err
        assert (run / "metrics.json").read_bytes() == metrics and dot_entries(run.parent) == []
    killed_states(run)
    assert resolve_model(str(run)) == (str(run / "decoder.onnx"), str(run))
    assert f"restored {run}" in capsys.readouterr().err and dot_entries(run.parent) == []


KILLED_TRAIN = """
import os, signal, sys
sys.path.insert(0, {root!r})
import train
mode, argv = sys.argv[1], sys.argv[2:]
if mode == "write":      # SIGKILL while the run's files are written: manifold.png and loss.png are there
    train.save_model = lambda *a, **k: os.kill(os.getpid(), signal.SIGKILL)
elif mode == "swap":     # SIGKILL between moving the previous run aside and moving the new one in
    real = os.replace
    def replace(src, dst):
        if ".run.tmp-" in os.path.basename(os.fspath(src)):
            os.kill(os.getpid(), signal.SIGKILL)
        return real(src, dst)
    os.replace = replace
elif mode == "wait":     # a training run still writing: it waits for the file GO
    real_save = train.save_model
    def save(*a, **k):
        open(os.environ["WAITING"], "w").close()
        while not os.path.exists(os.environ["GO"]):
            import time; time.sleep(0.05)
        return real_save(*a, **k)
    train.save_model = save
sys.exit(train.main(argv))
"""


def train_process(mode, data, out, **env):
    import subprocess
    import sys

    return subprocess.Popen([sys.executable, "-c", KILLED_TRAIN.format(root=ROOT), mode, "--data", data, "--out",
                             str(out), *FAST], env={**os.environ, **env}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.parametrize("mode", ["write", "swap"])
def test_a_train_py_killed_while_writing_is_recovered_by_export(data, run, capsys, mode):
    """A real train.py killed with SIGKILL while writing the run (or between its two renames): the next
    export.py RUN succeeds on the previous run and says what it cleaned up."""
    metrics = (run / "metrics.json").read_bytes()
    proc = train_process(mode, data, run)
    proc.communicate(timeout=300)
    assert proc.returncode == -9
    left = dot_entries(run.parent)
    print(mode, "left:", left, "run dir there:", run.exists())
    assert any(p.startswith(".run.tmp-") for p in left)
    assert run.exists() == (mode == "write")
    assert export_cli.main([str(run)]) == 0
    err = capsys.readouterr().err
    print(err)
    assert "removed" in err and ".run.tmp-" in err and (mode == "write" or f"restored {run}" in err)
    assert (run / "metrics.json").read_bytes() == metrics and dot_entries(run.parent) == []


def test_a_training_run_in_progress_keeps_its_folder(data, run, tmp_path, capsys):
    """Commands run while a train.py is writing its run (a second train.py --out RUN, export.py RUN) leave its
    temporary folder alone: the training finishes and its run replaces the old one."""
    waiting, go = tmp_path / "waiting", tmp_path / "go"
    proc = train_process("wait", data, run, WAITING=str(waiting), GO=str(go))
    try:
        deadline = __import__("time").monotonic() + 300
        while not waiting.exists() and proc.poll() is None and __import__("time").monotonic() < deadline:
            __import__("time").sleep(0.05)
        assert waiting.exists(), proc.communicate()[1][-2000:]
        tmp = [p for p in dot_entries(run.parent) if p.startswith(".run.tmp-")]
        assert len(tmp) == 1
        stamp = __import__("time").time() - 3600
        os.utime(run.parent / tmp[0], (stamp, stamp))  # an hour old: its age says nothing, the writer is alive
        assert train.main(["--data", data, "--out", str(run), *FAST, "--seed", "7"]) == 0
        assert export_cli.main([str(run)]) == 0
        err = capsys.readouterr().err
        assert "removed" not in err and tmp[0] in os.listdir(run.parent), err
    finally:
        go.touch()
        out, err = proc.communicate(timeout=300)
    print(err[-500:])
    assert proc.returncode == 0, err[-2000:]
    assert (run / "model.json").exists() and dot_entries(run.parent) == []


def test_killing_extract_leaves_no_worker_behind(tmp_path):
    """data_tools/extract.py --jobs 2, killed with SIGKILL mid-batch: its workers exit within seconds."""
    import signal
    import subprocess
    import sys
    import time

    from artcg.extraction.synth import write_set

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


def test_recover_run_leaves_locked_and_just_made_folders(tmp_path, capsys):
    """A .NAME.tmp-* folder whose lock a live process holds (run_folder) is kept however old it looks; so is an
    empty one made a moment ago (a train.py between mkdtemp and its lock); the lock released, it is removed."""
    import time

    from artcg.files import TMP_TAG, recover_run, run_folder, unlock_folder

    run = tmp_path / "run"
    run.mkdir()
    live, lock = run_folder(str(run), TMP_TAG)
    (tmp_path / ".run.tmp-new").mkdir()                   # unlocked, empty, seconds old
    stamp = time.time() - 3600
    os.utime(live, (stamp, stamp))
    assert lock is not None and recover_run(str(run)) == "" and capsys.readouterr().err == ""
    assert sorted(dot_entries(tmp_path)) == sorted([os.path.basename(live), ".run.tmp-new"])
    unlock_folder(lock)                                   # the writer is gone (as when killed)
    os.utime(tmp_path / ".run.tmp-new", (stamp, stamp))
    said = recover_run(str(run))
    assert said.count("removed") == 2 and dot_entries(tmp_path) == []
    assert capsys.readouterr().err == said + "\n"
