"""One override syntax: ``--set table.key=value`` on train.py, export.py and every artcg verb, typed by the
config, with the everyday flags as aliases from one table (artcg.config.ALIASES)."""

import json
import shutil
import threading
import urllib.request

import numpy as np
import pytest

import export
import train
from artcg.hosts import cli
from artcg.config import ALIASES, DEFAULTS, ConfigError, parse_setting
from artcg.runtime.decoder import Runtime


@pytest.mark.parametrize("item, want", [
    ("cards.width=0.1", ("cards", "width", 0.1)),
    ("cards.width=1", ("cards", "width", 1.0)),          # an integer where a number is due
    ("train.kernel=rbf+linear", ("train", "kernel", "rbf+linear")),  # a bare word is a string
    ("train.kernel='rbf'", ("train", "kernel", "rbf")),
    ("cards.crossed=true", ("cards", "crossed", True)),
    ("cards.color=#3b2619", ("cards", "color", "#3b2619")),
    ("roots.polar_range=[10, 100]", ("roots", "polar_range", [10, 100])),
    ("train.restarts=2", ("train", "restarts", 2)),      # "auto" or a number
])
def test_a_setting_is_read_as_toml_and_typed_by_the_config(item, want):
    assert parse_setting(item) == want


@pytest.mark.parametrize("item, message", [
    ("cards.width=wide", "cards.width must be a number (like its default 0.15), got 'wide'"),
    ("cards.crossed=1", "cards.crossed must be true or false"),
    ("cards.widht=0.1", "unknown key cards.widht; valid keys of [cards]: width, tip, profile"),
    ("cardz.width=0.1", "unknown table [cardz]; valid tables: mesh, scalp, roots"),
    ("cards.width", "write it as table.key=value"),
])
def test_a_wrong_setting_says_what_is_valid(item, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")
                       .replace("+", r"\+")):
        parse_setting(item)


def test_a_trained_models_fixed_tables_are_refused_by_hosts():
    with pytest.raises(ConfigError, match=r"\[roots\] is fixed by the model's training; retrain to change it"):
        parse_setting("roots.polar_count=5", ("cards", "generate", "mesh"))


def test_every_alias_names_a_config_key():
    for flag, (table, key, _) in ALIASES.items():
        assert key in DEFAULTS[table], flag


@pytest.fixture(scope="module")
def run(small_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("overrides") / "run"
    shutil.copytree(small_run, out)
    return out


def test_train_py_takes_set(tmp_path, small_run):
    out = tmp_path / "run"
    assert train.main(["--data", str(small_run / "meshes"), "--head", str(small_run / "meshes" / "head.obj"),
                       "--out", str(out), "--no-loo", "--set", "cards.width=0.1", "--set", "train.lbfgs_iters=40",
                       "--adam-iters", "0"]) == 0
    cfg = json.loads((out / "model.json").read_text())["config"]
    assert cfg["cards"]["width"] == 0.1 and cfg["train"]["lbfgs_iters"] == 40 and cfg["train"]["adam_iters"] == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["phases"]["lbfgs"]["iterations"] <= 40


def test_export_py_takes_set(run, tmp_path):
    out = tmp_path / "decoder.onnx"
    assert export.main([str(run), "--out", str(out), "--set", "cards.width=0.1", "--margin", "0.05"]) == 0
    cfg = Runtime(out).meta["config"]
    assert cfg["cards"]["width"] == 0.1 and cfg["generate"]["margin"] == 0.05


def _cards(path):
    return [line for line in path.read_text().splitlines() if line.startswith("v ")]


def test_artcg_generate_takes_set_and_its_alias_is_the_same(run, tmp_path):
    a, b, c = tmp_path / "a.obj", tmp_path / "b.obj", tmp_path / "c.obj"
    base = ["generate", str(run / "decoder.onnx"), "--latent", "0.2", "0.1"]
    assert cli.main([*base, "--out", str(a), "--set", "cards.width=0.1"]) == 0
    assert cli.main([*base, "--out", str(b), "--width", "0.1"]) == 0
    assert cli.main([*base, "--out", str(c)]) == 0
    assert _cards(a) == _cards(b) and _cards(a) != _cards(c)


def test_artcg_serve_takes_set(run):
    import os

    from artcg.hosts.serve import VENDOR, make_server

    if not os.path.isfile(os.path.join(VENDOR, "ort-wasm-simd-threaded.wasm")):
        pytest.skip(f"front-end files not vendored in {VENDOR}: bash .ci/extras "
                    "(or npm ci --prefix web && npm run --prefix web vendor)")

    ap_args = cli.build_parser().parse_args(["serve", str(run), "--port", "0", "--set", "cards.width=0.1"])
    server = make_server(ap_args.model, "127.0.0.1", 0, overrides=cli.overrides(ap_args))
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        host, port = server.server_address[:2]
        with urllib.request.urlopen(f"http://{host}:{port}/model/meta.json", timeout=10) as r:
            meta = json.loads(r.read())
    finally:
        server.shutdown()
        server.server_close()
    assert meta["config"]["cards"]["width"] == 0.1


@pytest.mark.parametrize("program", ["train", "export", "generate", "serve"])
def test_a_wrong_set_is_one_clear_error(program, run, tmp_path, capsys):
    bad = ["--set", "cards.widht=0.1"]
    if program == "train":
        code = train.main(["--data", str(run / "meshes"), "--out", str(tmp_path / "r"), *bad])
    elif program == "export":
        code = export.main([str(run), "--out", str(tmp_path / "d.onnx"), *bad])
    elif program == "generate":
        code = cli.main(["generate", str(run), "--latent", "0", "0", "--out", str(tmp_path / "h.glb"), *bad])
    else:
        code = cli.main(["serve", str(run), "--port", "0", *bad])
    err = capsys.readouterr().err
    assert code != 0 and "unknown key cards.widht; valid keys of [cards]: width, tip" in err
    assert "Traceback" not in err


def test_a_wrongly_typed_alias_names_the_key(run, tmp_path, capsys):
    with pytest.raises(SystemExit):
        cli.main(["generate", str(run), "--latent", "0", "0", "--out", str(tmp_path / "h.glb"), "--width", "wide"])
    assert "cards.width must be a number" in capsys.readouterr().err


def test_card_widths_follow_the_override(run, tmp_path):
    from artcg.runtime.source import Source
    from artcg.runtime.generator import Generator
    from artcg.config import with_overrides

    src = Source(run / "decoder.onnx")
    z = src.training_latent[0]
    wide = Generator(src).cards(z).cards.width
    narrow = Generator(src, with_overrides(src.config, {"cards": {"width": 0.05}})).cards(z).cards.width
    assert np.nanmax(narrow) < np.nanmax(wide)
