"""Bad input never gives silent garbage: command-line overrides and config numbers are checked like a config
file (NaN and inf included), OBJ index 0 is an error, negative latents parse, and work is bounded."""

import math

import numpy as np
import pytest

from conftest import small_decoder
from artcg.hosts import cli
from artcg.config import ConfigError, load_config
from artcg.geometry.mesh import MeshError, load_mesh


@pytest.fixture(scope="module")
def decoder(tmp_path_factory):
    """decoder.onnx in a run directory that also holds the model files."""
    from artcg.model.hair_model import save_model

    run, model, _ = small_decoder(tmp_path_factory, 6, 2)  # the one small_run and others use
    save_model(model, run)
    return run / "decoder.onnx"


@pytest.mark.parametrize("option, value, message", [
    ("--width", "nan", "cards.width must be a number in [0, 10]"),
    ("--width", "inf", "cards.width"),
    ("--width", "-1", "cards.width"),
    ("--tip", "nan", "cards.tip must be a number in [0, 1]"),
    ("--margin", "-5", "generate.margin must be a number in [0, 1]"),
    ("--margin", "1e9", "generate.margin"),
    ("--min-likelihood", "nan", "generate.min_likelihood must be in [0, 1]"),
])
def test_generate_overrides_are_checked(decoder, tmp_path, capsys, option, value, message):
    # a flag is checked as it is parsed (a usage error, exit 2); the same value through --set when the
    # config is checked (exit 1); both name the key and its range
    out = tmp_path / "hair.obj"
    with pytest.raises(SystemExit) as exc:
        cli.main(["generate", str(decoder), "--latent", "0", "0", option, value, "--out", str(out)])
    assert exc.value.code == 2
    table_key = message.split(" ")[0]
    assert cli.main(["generate", str(decoder), "--latent", "0", "0", "--set", f"{table_key}={value}",
                     "--out", str(out)]) == 1
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv, message", [
    (["preview", "M", "--thumb", "0", "--out", "x.png"], "--thumb: 0 is not in [32, 2048]"),
    (["preview", "M", "--grid", "100", "--out", "x.png"], "--grid: 100 is not in [1, 16]"),
    (["generate", "M", "--latent", "0", "0", "--segments", "100000", "--out", "x.obj"],
     "--segments: cards.segments must be 0 (one quad per strand segment) or an integer up to 256, "
     "got 100000"),
])
def test_unbounded_work_and_empty_pictures_are_refused(decoder, tmp_path, capsys, argv, message):
    argv = [str(decoder) if a == "M" else str(tmp_path / a) if a.startswith("x.") else a for a in argv]
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2 and message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_a_negative_latent_in_scientific_notation_parses(decoder, tmp_path):
    out = tmp_path / "hair.obj"
    assert cli.main(["generate", str(decoder), "--latent", "-1e-3", "0.5", "--out", str(out)]) == 0
    assert out.exists()


@pytest.mark.parametrize("table, key, value", [
    ("selection", "vicinity", math.nan), ("selection", "vicinity", math.inf), ("repair", "min_length", -1.0),
    ("scalp", "fit_top_fraction", -2.0), ("scalp", "fit_top_fraction", math.nan), ("train", "adam_lr", math.nan),
    ("train", "noise_floor", math.inf), ("train", "lengthscale_min", math.nan), ("cards", "roughness", math.nan),
    ("generate", "smooth", 10 ** 6), ("cards", "segments", True), ("generate", "refine", 0),
    ("generate", "refine", 2.5), ("cards", "tip_reach", -0.1), ("cards", "tip_reach", math.nan),
])
def test_config_numbers_reject_nan_inf_and_out_of_range(table, key, value):
    with pytest.raises(ConfigError, match=f"{table}.{key}"):
        load_config(overrides={table: {key: value}})


@pytest.mark.parametrize("center, radius", [([0, 1, 0], math.nan), ([0, 1, 0], -1.0), ([0, math.inf, 0], 1.0),
                                            ([0, 1], 1.0)])
def test_a_bad_scalp_sphere_is_refused(center, radius):
    with pytest.raises(ConfigError, match="scalp.center must be 3 finite numbers"):
        load_config(overrides={"scalp": {"center": center, "radius": radius}})


def test_obj_index_zero_is_an_error(tmp_path):
    path = tmp_path / "zero.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 0 2 4 3\n")
    with pytest.raises(MeshError, match=r"zero.obj:5: face index 0: OBJ indices start at 1"):
        load_mesh(path)
    path.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n")  # negative: relative, fine
    assert np.asarray(load_mesh(path).quads).tolist() == [[0, 1, 2, 3]]


@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    from artcg.extraction.dataset import synthetic_dataset
    import os
    cfg = load_config(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs",
                                   "small.toml"))
    return synthetic_dataset(tmp_path_factory.mktemp("synth"), count=4, seed=1, config=cfg)[1]


@pytest.mark.parametrize("change, message", [
    ({"scalp_radius": np.float64(0.0)}, "scalp_radius must be a finite positive number"),
    ({"scalp_radius": np.float64(np.nan)}, "scalp_radius must be a finite positive number"),
    ({"scalp_radius": np.float64(-1.0)}, "scalp_radius must be a finite positive number"),
    ({"scalp_center": np.zeros(2)}, "scalp_center must be 3 finite numbers"),
    ({"strands": "x1e200"}, "scalp radii from the scalp centre"),
    ({"roots": np.zeros((3, 3))}, "roots must be"),
    ({"names": np.array(["a"])}, "one entry per style"),
    ({"config": np.array("{not json")}, "not valid JSON"),
])
def test_a_damaged_dataset_is_refused_naming_the_field(dataset_file, tmp_path, change, message):
    import train
    from artcg.extraction.dataset import load_dataset

    with np.load(dataset_file, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    for k, v in change.items():
        arrays[k] = arrays[k].astype(np.float64) * 1e200 if isinstance(v, str) else v
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(ValueError, match=message):
        load_dataset(bad)
    assert train.main(["--data", str(bad), "--out", str(tmp_path / "run"), "--no-loo"]) == 1
    assert not (tmp_path / "run").exists()


def test_a_truncated_dataset_is_refused(dataset_file, tmp_path):
    from artcg.extraction.dataset import load_dataset

    bad = tmp_path / "cut.npz"
    data = open(dataset_file, "rb").read()
    bad.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.npz: not a"):
        load_dataset(bad)


@pytest.mark.parametrize("field, value, message", [
    ("scale", 0.0, "field 'scale'"), ("scale", -2.0, "field 'scale'"), ("latent_dim", "2", "field 'latent_dim'"),
    ("latent_dim", 10 ** 12, "field 'latent_dim'"), ("names", None, "field 'names'"), ("config", None, "field 'config'"),
    ("scalp_radius", float("nan"), "field 'scalp_radius'"),
])
def test_a_damaged_model_file_is_refused_naming_the_field(decoder, tmp_path, field, value, message, capsys):
    import json
    import shutil

    import export as export_cli
    from artcg.model.hair_model import load_model

    run = tmp_path / "run"
    shutil.copytree(decoder.parent, run)
    meta = json.loads((run / "model.json").read_text())
    if value is None:
        del meta[field]
    else:
        meta[field] = value
    (run / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=message):
        load_model(run)
    assert export_cli.main([str(run), "--out", str(tmp_path / "x.onnx")]) == 1
    assert message in capsys.readouterr().err and not (tmp_path / "x.onnx").exists()


def test_model_json_nested_deep_or_huge_numbers_is_refused(decoder, tmp_path):
    import shutil

    from artcg.model.hair_model import load_model

    run = tmp_path / "run"
    shutil.copytree(decoder.parent, run)
    for text in ("[" * 100000 + "]" * 100000, '{"format": ' + "9" * 5000 + "}", "\xff\xfe"):
        (run / "model.json").write_bytes(text.encode("latin-1"))
        with pytest.raises(ValueError, match="model.json: not valid JSON|unknown model format"):
            load_model(run)


def _cards_obj_text():
    """A small all-quad hair mesh (3 hanging strips) as OBJ text with texture coordinates, f v/vt records."""
    from conftest import grid_quads, strip_vertices

    verts = np.concatenate([strip_vertices(6, 2, x0=x, top=1.1) for x in (-0.2, 0.0, 0.2)])
    quads = np.concatenate([grid_quads(6, 2, offset=k * 21) for k in range(3)])
    lines = ["# cards", "o hair"] + [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in verts]
    lines += [f"vt {i / len(verts):.6f} 0.500000" for i in range(len(verts))]
    lines += ["usemtl hair"] + ["f " + " ".join(f"{i + 1}/{i + 1}" for i in q) for q in quads]
    return "\n".join(lines) + "\n", len(lines), len(quads)


@pytest.mark.parametrize("tail, why", [
    ("v 0.1 0.2", "fewer than three coordinates"),
    ("v 0.1 0.2 0.3e", "not three numbers"),
    ("v", "no coordinates"),
    ("f 1/1 2/2 3/", "ends in '/'"),
    ("f 1/1 2/2 3/3 4", "'4' is written unlike '1/1'"),
    ("f 1/1 2/2 3/3", "3 corners where the face before has 4"),
    ("f 1/1 2/2", "at least three vertices"),
    ("f 1/1 2", "'2' is written unlike '1/1'"),
    ("f 1/1 2/2 -", "non-integer index"),
    ("f", "no corners"),
    ("vt 0.5", "vt line of 1 number where the vt line before has 2"),
    ("usemt", "not an OBJ statement"),
])
def test_an_obj_cut_off_mid_line_is_refused_naming_file_and_line(tmp_path, tail, why):
    """A file that ends in the middle of a v / vt / f record (a download or copy cut short) is refused with
    file:line, what is wrong and that the file was cut off; not extracted as part of its hair."""
    text, n_lines, _ = _cards_obj_text()
    path = tmp_path / "cut.obj"
    path.write_text(text + tail)
    with pytest.raises(MeshError) as exc:
        load_mesh(path)
    print(tail, "->", exc.value)
    assert f"cut.obj:{n_lines + 1}:" in str(exc.value) and why in str(exc.value) and "cut off" in str(exc.value)


def test_a_complete_obj_without_a_final_newline_loads(tmp_path):
    text, _, n_quads = _cards_obj_text()
    (tmp_path / "a.obj").write_text(text)
    (tmp_path / "b.obj").write_text(text.rstrip("\n"))                    # no final newline: complete all the same
    (tmp_path / "c.obj").write_text(text + "f 1/1 2/2 3/3\n")             # a last triangle, newline: as written
    (tmp_path / "d.obj").write_text(text + "f 1/1 2/2 3/3 4/4\n# end")   # a comment last: nothing cut
    (tmp_path / "e.obj").write_text(text.replace("\n", "\r\n")[:-1])      # CRLF cut between \r and \n
    a = load_mesh(tmp_path / "a.obj")
    for name in "bde":
        m = load_mesh(tmp_path / f"{name}.obj")
        assert len(m.quads) == n_quads + (name == "d") and np.array_equal(m.vertices, a.vertices)
    assert len(load_mesh(tmp_path / "c.obj").triangles) + len(load_mesh(tmp_path / "c.obj").quads) >= n_quads


def test_a_batch_skips_a_cut_off_obj_and_extracts_the_rest(tmp_path):
    from artcg.extraction.dataset import extract

    text, n_lines, _ = _cards_obj_text()
    (tmp_path / "good.obj").write_text(text)
    head, last = text.rstrip("\n").rsplit("\n", 1)
    corners = last.split()[1:]
    cut = f"{head}\nf {corners[0]} {corners[1]} {corners[2].split('/')[0]}/"  # the last face cut in its third corner
    (tmp_path / "cut.obj").write_text(cut)
    cfg = load_config(overrides={"scalp": {"center": [0.0, 0.9, 0.0], "radius": 0.3}})
    ds = extract([tmp_path / "good.obj", tmp_path / "cut.obj"], cfg)
    errors = [r for r in ds.reports if "error" in r]
    print(errors)
    assert list(ds.names) == ["good"]
    assert len(errors) == 1 and f"cut.obj:{n_lines}:" in errors[0]["error"] and "cut off" in errors[0]["error"]
