"""No Python traceback reaches a user: every command line turns what it can anticipate into one line
naming the file and the problem, exit status 1 (argparse: 2), with nothing written; outputs are checked
before the work; messages say what is really wrong; meshes that are not hair are warned about."""

import contextlib
import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import export as export_cli
import train
from conftest import ROOT, small_decoder, write_obj
from artcg.hosts import cli
from artcg.config import load_config
from artcg.extraction.dataset import synthetic_dataset

sys.path.insert(0, os.path.join(ROOT, "data_tools"))
import extract as extract_cli  # noqa: E402
import retriangulate as retriangulate_cli  # noqa: E402
import synth as synth_cli  # noqa: E402

SMALL = os.path.join(ROOT, "configs", "small.toml")
FAST = ["--adam-iters", "5", "--lbfgs-iters", "10", "--no-loo"]


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small synthetic library (meshes + head), its dataset file and a trained, exported run."""
    from artcg.model.hair_model import save_model

    folder = tmp_path_factory.mktemp("synth")
    ds, dataset = synthetic_dataset(folder, 4, 5, load_config(SMALL))
    meshes = sorted(os.path.join(r, f) for r, _, fs in os.walk(folder) for f in fs if f.startswith("synth")
                    and f.endswith(".obj"))
    head = next(os.path.join(r, f) for r, _, fs in os.walk(folder) for f in fs if f == "head.obj")
    run, model, _ = small_decoder(tmp_path_factory, 6, 2)  # the one small_run and others use
    save_model(model, run)
    return {"meshes": meshes, "head": head, "dataset": dataset, "run": run, "onnx": run / "decoder.onnx"}


def _run(main, argv, capsys):
    """(exit status, stderr + stdout) of a command line run in-process; an uncaught exception fails the test."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code
    captured = capsys.readouterr()
    return rc, captured.err + captured.out


def _bad_files(tmp):
    """Damaged inputs of every kind, written into ``tmp``."""
    (tmp / "garbage.npz").write_bytes(os.urandom(3000))
    with zipfile.ZipFile(tmp / "notarrays.npz", "w") as z:
        z.writestr("x.txt", "hello")
    (tmp / "confdir").mkdir()
    (tmp / "binary.toml").write_bytes(bytes(range(256)))
    (tmp / "table.toml").write_text("train = 3\n")
    (tmp / "huge.toml").write_text("[roots]\npolar_count = 100000000\n")
    (tmp / "existing.txt").write_text("x")
    (tmp / "outdir").mkdir()
    (tmp / "ngon.obj").write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0.5 1.5 0\nv 0 1 0\nf 1 2 3 4 5\n")
    (tmp / "degenerate.obj").write_text("v 0 1 0\nv 0 1 0\nv 0 1 0\nv 0 1 0\nf 1 2 3 4\n")
    (tmp / "huge.obj").write_text("v 1e300 0 0\nv 0 1e300 0\nv 0 0 1e300\nv 1e300 1e300 0\nf 1 2 3 4\n")


CASES = [
    # (tool, argv, message) -- {T} is the temporary folder; D, M, H, R, O: dataset, mesh, head, run, decoder
    ("train", ["--data", "{T}/garbage.npz"], "garbage.npz: not a dataset .npz (not a zip archive)"),
    ("train", ["--data", "{T}/notarrays.npz"], "notarrays.npz: not an artcg dataset, missing strands"),
    ("train", ["--data", "{T}/missing.npz"], "missing.npz: no such dataset .npz, mesh file or folder"),
    ("train", ["--data", "{T}/existing.txt"], "existing.txt: neither a dataset .npz"),
    ("train", ["--data", "D", "--config", "{T}/confdir"], "confdir: is a folder; --config takes a TOML file"),
    ("train", ["--data", "D", "--config", "{T}/binary.toml"], "binary.toml: not a text file"),
    ("train", ["--data", "D", "--config", "{T}/table.toml"], "table.toml: train must be a table"),
    ("train", ["--data", "D", "--config", "{T}/huge.toml"], "roots.polar_count must be an integer in [1, 1000]"),
    ("train", ["--data", "D", "--latent-dim", "100000"], "argument --latent-dim: train.latent_dim must be an integer in [1, 64], got 100000"),
    ("train", ["--data", "D", "--out", "{T}/existing.txt"], "existing.txt is a file; --out is the run directory"),
    ("train", ["--data", "{T}/ngon.obj", "--head", "H"], "ngon.obj: no quad faces"),
    ("train", ["--data", "{T}/degenerate.obj", "--head", "H"], "degenerate.obj: all 1 quads are degenerate"),
    ("train", ["--data", "M", "--head", "{T}/confdir"], "confdir: is a folder; --head takes a head mesh"),
    ("train", ["--data", "M", "--head", "{T}/huge.obj"], "huge.obj: head coordinates up to 1e+300"),
    ("train", ["--data", "M", "--head", "{T}/degenerate.obj"], "degenerate.obj: the head mesh is degenerate"),
    ("export", ["{T}/missing"], "missing: no such run directory"),
    ("export", ["O"], "decoder.onnx: is a file; give the run directory"),
    ("export", ["R", "--out", "{T}/outdir"], "outdir: is a folder; give a file name for the decoder"),
    ("export", ["R", "--out", "{T}/existing.txt"], "existing.txt: the decoder must end in .onnx"),
    ("export", ["R", "--out", "{T}/existing.txt/d.onnx"], "existing.txt is a file, so no folder can be made"),
    ("export", ["R", "--tolerance", "nan"], "--tolerance: nan is not in [0, 1]"),
    ("extract", ["M", "--out", "{T}/outdir"], "outdir: is a folder; give a file name for the dataset"),
    ("extract", ["M", "--out", "{T}/x.txt"], "x.txt: the dataset must end in .npz"),
    ("extract", ["{T}/missing.obj", "--out", "{T}/x.npz"], "no such mesh file or folder"),
    ("extract", ["M", "--out", "{T}/x.npz", "--config", "{T}/confdir"], "confdir: is a folder"),
    ("extract", ["M", "--out", "{T}/x.npz", "--jobs", "0"], "--jobs: 0 is not in [1, 64]"),
    ("extract", ["{T}/ngon.obj", "--out", "{T}/x.npz", "--head", "H"], "ngon.obj: no quad faces"),
    ("cli", ["generate", "O", "--latent", "0", "0", "--out", "{T}/outdir"], "outdir: is a folder"),
    ("cli", ["generate", "O", "--latent", "0", "0", "--out", "{T}/hair.xyz"], "hair file must end in .glb or .gltf or .obj or .ply or .npz"),
    ("cli", ["generate", "O", "--latent", "0", "0", "--out", "{T}/hair.obj", "--strands", "{T}/outdir"],
     "outdir: is a folder; give a file name for the strands file"),
    ("cli", ["generate", "{T}/missing", "--latent", "0", "0", "--out", "{T}/h.obj"], "no such run directory"),
    ("cli", ["generate", "{T}/garbage.npz", "--latent", "0", "0", "--out", "{T}/h.obj"], "not a run directory"),
    ("cli", ["generate", "O", "--latent", "0", "0", "--out", "{T}/h.obj", "--head", "{T}/degenerate.obj"],
     "the head mesh is degenerate"),
    ("cli", ["preview", "O", "--out", "{T}/sheet.jpg"], "the preview sheet must end in .png"),
    ("cli", ["preview", "O", "--out", "{T}/outdir"], "outdir: is a folder"),
    ("cli", ["project", "O", "{T}/ngon.obj"], "ngon.obj: no quad faces"),
    ("cli", ["serve", "{T}/missing"], "missing: no such run directory or decoder file"),
    ("synth", ["--out", "{T}/existing.txt", "--count", "2"], "existing.txt: is a file; --out is the folder"),
    ("synth", ["--out", "{T}/s", "--count", "100000"], "--count must be in [1, 10000]"),
    ("retriangulate", ["{T}/ngon.obj", "--out", "{T}/existing.txt"], "existing.txt: is a file; --out is a folder"),
    ("retriangulate", ["{T}/ngon.obj", "--out", "{T}"], "ngon.obj: --out would overwrite this input"),
    ("retriangulate", ["{T}/degenerate.obj", "--out", "{T}/r"], "degenerate.obj: all 1 quads are degenerate"),
    ("cli", ["serve", "O", "--port", "99999"], "99999 is not a TCP port"),
]


@pytest.mark.parametrize("tool, argv, message", CASES, ids=[f"{c[0]}-{i}" for i, c in enumerate(CASES)])
def test_a_bad_input_is_one_line_naming_it(world, tmp_path, capsys, tool, argv, message):
    _bad_files(tmp_path)
    subs = {"D": world["dataset"], "M": world["meshes"][0], "H": world["head"], "R": str(world["run"]),
            "O": str(world["onnx"])}
    argv = [subs.get(a, a.replace("{T}", str(tmp_path))) for a in argv]
    if tool == "train" and "--out" not in argv:
        argv += ["--out", str(tmp_path / "run")]
    main = {"train": train.main, "export": export_cli.main, "extract": extract_cli.main, "cli": cli.main,
            "synth": synth_cli.main, "retriangulate": retriangulate_cli.main}[tool]
    before = sorted(os.listdir(tmp_path))
    rc, err = _run(main, argv + (FAST if tool == "train" else []), capsys)
    assert rc in (1, 2), err
    assert message in err, err
    assert "Traceback" not in err
    assert sorted(os.listdir(tmp_path)) == before  # nothing written, not even a temporary file
    assert not os.path.exists(world["run"] / "x.onnx")


def test_an_upper_case_npz_is_a_dataset(world, tmp_path, capsys):
    """DS.NPZ is read as a dataset (it used to be taken for a mesh and asked for a head)."""
    upper = tmp_path / "DS.NPZ"
    shutil.copy(world["dataset"], upper)
    rc, err = _run(train.main, ["--data", str(upper), "--out", str(tmp_path / "run"), *FAST], capsys)
    assert rc == 0, err
    assert (tmp_path / "run" / "model.json").is_file()


@contextlib.contextmanager
def _read_only(folder):
    """``folder`` made unwritable for the duration: chmod 555, or for root (who writes through permission
    bits) the immutable attribute, chattr +i."""
    if os.geteuid() != 0:
        os.chmod(folder, 0o555)
        try:
            yield
        finally:
            os.chmod(folder, 0o755)
        return
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(folder)]).returncode != 0:
        pytest.skip("running as root without chattr +i (e2fsprogs, an ext2/3/4 file system): no way to make "
                    "a folder read-only to this process")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(folder)], check=True)


@pytest.mark.parametrize("tool", ["extract", "train"])
def test_a_read_only_output_folder_is_found_before_the_work(world, tmp_path, capsys, tool):
    """extract.py and train.py check that they can write the output first: the error comes before any mesh
    is extracted or any model trained, and names the folder."""
    ro = tmp_path / "readonly"
    ro.mkdir()
    if tool == "extract":
        main, argv = extract_cli.main, [world["meshes"][0], "--head", world["head"], "--out", str(ro / "x.npz")]
    else:
        main, argv = train.main, ["--data", world["dataset"], "--out", str(ro / "run"), *FAST]
    with _read_only(ro):
        rc, err = _run(main, argv, capsys)
    assert rc == 1, err
    assert "cannot write" in err and "readonly" in err, err
    assert "strands from" not in err and "fit" not in err  # no mesh extracted, no optimiser started
    assert os.listdir(ro) == []


def test_colliding_style_names_are_told_apart(world, tmp_path, capsys):
    """good.obj and good.glb (and one name in two folders) give styles of distinct names, with a warning."""
    import trimesh

    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    shutil.copy(world["meshes"][0], tmp_path / "a" / "good.obj")
    trimesh.load(world["meshes"][1], process=False).export(tmp_path / "a" / "good.glb")
    shutil.copy(world["meshes"][2], tmp_path / "b" / "good.obj")
    out = tmp_path / "ds.npz"
    rc, err = _run(extract_cli.main, [str(tmp_path / "a"), str(tmp_path / "b"), "--head", world["head"],
                                      "--out", str(out), "--config", SMALL], capsys)
    assert rc == 0, err
    from artcg.extraction.dataset import load_dataset
    names = list(load_dataset(out).names)
    assert len(names) == 3 and len(set(names)) == 3, names
    assert "good.glb" in names
    assert err.count("another input is also named 'good'") == 3


def test_a_polygon_soup_is_extracted_with_a_warning(world, tmp_path, capsys):
    """A random triangle soup over the scalp and a random quad soup are not hair: the per-mesh report and
    stderr say so; a real hair mesh gets no warning."""
    import trimesh

    head = trimesh.load(world["head"], process=False)
    c, r = head.bounds.mean(axis=0), float(np.ptp(head.bounds, axis=0).max()) / 2
    rng = np.random.default_rng(0)
    tri_soup = c + rng.normal(size=(600, 3)) * r * 0.8
    write_obj(tmp_path / "triangles.obj", tri_soup, rng.integers(0, 600, size=(400, 3)))
    write_obj(tmp_path / "quads.obj", tri_soup, rng.integers(0, 600, size=(300, 4)))
    out = tmp_path / "ds.npz"
    rc, err = _run(extract_cli.main, [str(tmp_path / "triangles.obj"), str(tmp_path / "quads.obj"),
                                      world["meshes"][0], "--head", world["head"], "--out", str(out)], capsys)
    assert rc == 0, err
    from artcg.extraction.dataset import load_dataset
    reports = {r["name"]: r for r in load_dataset(out).reports if "name" in r}
    assert any("make quads" in w for w in reports["triangles"]["warnings"]), reports["triangles"]
    assert any("polygon soup" in w for w in reports["quads"]["warnings"]), reports["quads"]
    assert reports[os.path.splitext(os.path.basename(world["meshes"][0]))[0]]["warnings"] == []
    assert "warning: triangles: only" in err and "warning: quads:" in err and "2 with warnings" in err


def test_the_eight_makehuman_styles_get_no_warning(makehuman, makehuman_dataset):
    """The not-hair warnings do not fire on real hair cards."""
    files, _ = makehuman
    ds = makehuman_dataset  # extracted with the default config
    assert [r["warnings"] for r in ds.reports] == [[]] * len(files)


def test_write_failures_during_the_work_are_one_line(world, tmp_path, capsys, monkeypatch):
    """A disk that fills while train.py writes: one error line, the temporary run removed, the previous run
    and the user's files (--force) kept."""
    import artcg.files

    out = tmp_path / "run"
    rc, err = _run(train.main, ["--data", world["dataset"], "--out", str(out), *FAST], capsys)
    assert rc == 0, err
    (out / "notes.txt").write_text("mine")
    before = (out / "model.json").read_bytes()

    def full_disk(*a, **k):
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(artcg.files.np, "savez", full_disk)
    rc, err = _run(train.main, ["--data", world["dataset"], "--out", str(out), *FAST, "--force", "--seed", "3"],
                   capsys)
    assert rc == 1 and "No space left on device" in err and "Traceback" not in err
    assert (out / "model.json").read_bytes() == before and (out / "notes.txt").read_text() == "mine"
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_model_arrays_of_shapes_that_do_not_fit_are_refused(world, tmp_path, capsys):
    """model.npz with its mean cut short (or an array missing): one line naming model.npz, for export.py and
    artcg generate alike."""
    run = tmp_path / "run"
    shutil.copytree(world["run"], run)
    with np.load(run / "model.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for change, message in ((lambda a: a.update(mean=a["mean"][:10]), "shapes do not fit together"),
                            (lambda a: a.pop("X"), "shapes do not fit together"),
                            (lambda a: a.pop("raw_noise"), "array 'raw_noise' is missing")):
        bad = dict(arrays)
        change(bad)
        np.savez(run / "model.npz", **bad)
        for main, argv in ((export_cli.main, [str(run), "--out", str(tmp_path / "x.onnx")]),
                           (cli.main, ["generate", str(run), "--latent", "0", "0", "--out", str(tmp_path / "h.obj")])):
            rc, err = _run(main, argv, capsys)
            assert rc == 1 and "model.npz" in err and message in err and "Traceback" not in err, err
    assert sorted(os.listdir(tmp_path)) == ["run"]


def test_a_decoder_with_an_int64_latent_input_is_refused(world, tmp_path, capsys):
    """A graph that takes int64 latents, with a real decoder's metadata: refused on load, naming the file."""
    import onnx
    from onnx import TensorProto, helper

    real = onnx.load(world["onnx"])
    graph = helper.make_graph([helper.make_node("Identity", ["latent"], [n]) for n in ("strands",)], "int",
                              [helper.make_tensor_value_info("latent", TensorProto.INT64, ["B", 2])],
                              [helper.make_tensor_value_info("strands", TensorProto.INT64, None)])
    bad = helper.make_model(graph, opset_imports=real.opset_import)
    bad.ir_version = real.ir_version
    for entry in real.metadata_props:
        bad.metadata_props.add(key=entry.key, value=entry.value)
    target = tmp_path / "int.onnx"
    target.write_bytes(bad.SerializeToString())
    rc, err = _run(cli.main, ["generate", str(target), "--latent", "0", "0", "--out", str(tmp_path / "h.obj")],
                   capsys)
    assert rc == 1 and "int.onnx" in err and "latent input" in err and "Traceback" not in err, err
