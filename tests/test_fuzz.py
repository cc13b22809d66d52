"""Seeded fuzzing of every file artcg reads: random mutations of a valid OBJ, dataset .npz, model file
(model.json + model.npz) and decoder metadata. Each mutated file either loads (and then works) or is
refused with one InputError naming it; no other exception ever reaches a user.

The seeds are fixed, so a failure reproduces; the counts assert that the mutations really break files.
"""

import json
import shutil

import numpy as np
import pytest

from conftest import grid_quads, small_decoder, strip_vertices, write_obj
from artcg.files import InputError

pytestmark = pytest.mark.fuzz


def _outcome(path, load):
    """'loaded' or 'refused' (an InputError naming ``path``); anything else fails the test."""
    try:
        load()
        return "loaded"
    except InputError as exc:
        assert path.name in str(exc), f"the error does not name {path.name}: {exc}"
        return "refused"


# ---------------------------------------------------------------- OBJ

OBJ_JUNK = ["0", "-0", "nan", "inf", "-inf", "1e400", "", "abc", "99999", "-99999", "1/2/3", "1//1", "\x00",
            "3.5", "0x10", "1e-400", "--1", "\u00e9"]


def _mutate_obj(lines, rng):
    lines = list(lines)
    op = rng.integers(8)
    i = int(rng.integers(len(lines)))
    if op == 0:                       # a token replaced
        tokens = lines[i].split()
        if len(tokens) > 1:
            tokens[int(rng.integers(1, len(tokens)))] = OBJ_JUNK[rng.integers(len(OBJ_JUNK))]
            lines[i] = " ".join(tokens)
    elif op == 1:                     # a line dropped
        del lines[i]
    elif op == 2:                     # a line duplicated
        lines.insert(i, lines[i])
    elif op == 3:                     # a face with too few or too many corners
        lines.insert(i, "f " + " ".join(str(int(k)) for k in rng.integers(1, 20, size=rng.integers(1, 9))))
    elif op == 4:                     # a keyword changed
        lines[i] = ("f" if lines[i].startswith("v") else "v") + lines[i][1:]
    elif op == 5:                     # other OBJ statements, and tabs / CRLF
        lines.insert(i, ["vt 0.5 0.5", "vn 0 1 0", "o hair", "g cards", "s off", "usemtl hair", "#", "l 1 2",
                         "v\t0\t1\t0", "f 1 2 3 4\r"][rng.integers(10)])
    elif op == 6:                     # the file cut at a random byte
        text = "\n".join(lines)
        return [text[: int(rng.integers(len(text)))]]
    else:                             # random bytes in a line
        lines[i] = rng.bytes(int(rng.integers(1, 30))).decode("latin-1")
    return lines


def test_mutated_obj_files_load_extract_or_are_refused(tmp_path):
    """300 mutations of a small all-quad hair mesh (3 hanging strips): load_mesh loads or refuses it naming
    the file; a mesh that loads goes through extraction, which keeps it or skips it with a MeshError
    message, never an internal error (IndexError, ...)."""
    from artcg.config import load_config
    from artcg.extraction.dataset import extract
    from artcg.geometry.mesh import load_mesh

    verts = np.concatenate([strip_vertices(6, 2, x0=x, top=1.1) for x in (-0.2, 0.0, 0.2)])
    quads = np.concatenate([grid_quads(6, 2, offset=k * 21) for k in range(3)])
    good = write_obj(tmp_path / "good.obj", verts, quads)
    lines = open(good).read().splitlines()
    cfg = load_config(overrides={"scalp": {"center": [0.0, 0.9, 0.0], "radius": 0.3}})
    rng = np.random.default_rng(0)
    counts = {"loaded": 0, "refused": 0, "extracted": 0, "skipped": 0}
    for trial in range(300):
        path = tmp_path / f"m{trial}.obj"
        text = "\n".join(_mutate_obj(lines, rng))
        path.write_bytes(text.encode("utf-8", "surrogateescape"))
        outcome = _outcome(path, lambda: load_mesh(path))
        counts[outcome] += 1
        if outcome == "loaded":
            try:
                ds = extract([path], cfg)
                counts["extracted"] += 1
                assert np.isfinite(ds.strands).all()
            except InputError as exc:
                counts["skipped"] += 1
                # a per-file error from the mesh stages, not an exception type leaking through
                assert "Error:" not in str(exc), exc
                assert path.name in str(exc)
    print("OBJ mutations:", counts)
    assert counts["refused"] >= 30 and counts["extracted"] >= 100, counts


# ---------------------------------------------------------------- dataset .npz

@pytest.fixture(scope="module")
def dataset_file(tmp_path_factory):
    from artcg.config import load_config
    from artcg.extraction.dataset import save_dataset, synthetic_dataset
    from conftest import ROOT

    ds, _ = synthetic_dataset(tmp_path_factory.mktemp("synth"), 4, 3, load_config(f"{ROOT}/configs/small.toml"))
    path = tmp_path_factory.mktemp("ds") / "ds.npz"
    save_dataset(path, ds)
    return path


def _mutate_arrays(arrays, rng):
    """One random change to a dict of arrays: a key dropped, a dtype, a shape, a value, an empty array."""
    arrays = dict(arrays)
    key = sorted(arrays)[rng.integers(len(arrays))]
    a = arrays[key]
    op = rng.integers(8)
    if op == 0:
        del arrays[key]
    elif op == 1:
        dtype = [np.int8, np.bool_, np.complex64, "U3", np.float16][rng.integers(5)]
        try:
            arrays[key] = a.astype(dtype)
        except ValueError:  # text that is not numbers
            arrays[key] = np.zeros(a.shape, dtype)
    elif op == 2 and a.size > 1:
        arrays[key] = a.reshape(-1)[: max(1, a.size // 2)]
    elif op == 3 and a.dtype.kind == "f" and a.size:
        b = a.copy().reshape(-1)
        b[rng.integers(b.size)] = [np.nan, np.inf, -np.inf, 1e38, -0.0, 0.0][rng.integers(6)]
        arrays[key] = b.reshape(a.shape)
    elif op == 4:
        arrays[key] = np.zeros((0,) + a.shape[1:], a.dtype) if a.ndim else np.zeros(0)
    elif op == 5:
        arrays[key] = np.array(["{", "[]", "null", "1e999", '{"a": ' * 50][rng.integers(5)])
    elif op == 6:
        arrays[key] = np.expand_dims(a, 0)
    else:
        arrays[f"extra{rng.integers(9)}"] = rng.normal(size=3)
    return arrays


def _cut_or_flip(data, rng):
    data = bytearray(data)
    if rng.random() < 0.5:
        return bytes(data[: int(rng.integers(len(data)))])
    for i in rng.integers(len(data), size=int(rng.integers(1, 8))):
        data[i] ^= 1 << int(rng.integers(8))
    return bytes(data)


def test_mutated_datasets_load_train_or_are_refused(dataset_file, tmp_path):
    """200 mutations of a real dataset file (array changes, cut files, flipped bits): load_dataset loads it
    or refuses it naming the file; one that loads has finite strands of a consistent shape."""
    from artcg.extraction.dataset import load_dataset

    with np.load(dataset_file, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    raw = dataset_file.read_bytes()
    rng = np.random.default_rng(1)
    counts = {"loaded": 0, "refused": 0}
    for trial in range(200):
        path = tmp_path / f"d{trial}.npz"
        if trial % 4 == 3:
            path.write_bytes(_cut_or_flip(raw, rng))
        else:
            np.savez(path, **_mutate_arrays(arrays, rng))

        def load():
            ds = load_dataset(path)
            n, S = ds.strands.shape[:2]
            assert np.isfinite(ds.strands).all() and ds.roots.shape == (S, 3) and len(ds.names) == n
        counts[_outcome(path, load)] += 1
    print("dataset mutations:", counts)
    assert counts["refused"] >= 100 and counts["loaded"] >= 10, counts


# ---------------------------------------------------------------- model file

@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from artcg.model.hair_model import save_model

    run, model, _ = small_decoder(tmp_path_factory, 5, 21)
    save_model(model, run)
    return run


JSON_JUNK = [None, "", "x", -1, 0, 1e12, 10 ** 30, float("nan"), float("inf"), True, [], {}, [1, 2], {"a": 1},
             "rbf+nope", [[[[]]]], 2.5]


def _mutate_json(meta, rng):
    """One field of a model.json changed or removed, at the top level or nested (config tables, manifold)."""
    meta = json.loads(json.dumps(meta))
    node = meta
    while True:
        keys = list(node) if isinstance(node, dict) else list(range(len(node)))
        key = keys[rng.integers(len(keys))]
        child = node[key]
        if not isinstance(child, (dict, list)) or not child or rng.random() < 0.5:
            break
        node = child
    if isinstance(node, dict) and rng.random() < 0.25:
        del node[key]
    else:
        node[key] = JSON_JUNK[rng.integers(len(JSON_JUNK))]
    return meta


def test_mutated_model_files_load_decode_or_are_refused(run_dir, tmp_path):
    """250 mutations of a trained run's model.json (nested fields included) and model.npz: load_model loads
    it, and the model then predicts finite strands, or it is refused naming the file."""
    from artcg.model.hair_model import load_model

    meta = json.loads((run_dir / "model.json").read_text())
    with np.load(run_dir / "model.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    raw_npz = (run_dir / "model.npz").read_bytes()
    rng = np.random.default_rng(2)
    counts = {"loaded": 0, "refused": 0}
    for trial in range(250):
        run = tmp_path / f"run{trial}"
        run.mkdir()
        shutil.copy(run_dir / "model.json", run)
        shutil.copy(run_dir / "model.npz", run)
        kind = trial % 5
        if kind < 3:
            (run / "model.json").write_text(json.dumps(_mutate_json(meta, rng)))
        elif kind == 3:
            np.savez(run / "model.npz", **_mutate_arrays(arrays, rng))
        else:
            (run / "model.npz").write_bytes(_cut_or_flip(raw_npz, rng))

        def load():
            model = load_model(run)
            strands = model.predict(np.zeros((1, model.latent_dim)))[0]
            assert np.isfinite(strands).all()
        counts[_outcome(run, load)] += 1
        shutil.rmtree(run)
    print("model mutations:", counts)
    assert counts["refused"] >= 80 and counts["loaded"] >= 30, counts


# ---------------------------------------------------------------- decoder metadata

def test_mutated_decoder_metadata_loads_decodes_or_is_refused(run_dir, tmp_path):
    """240 mutations of every metadata field of a real decoder: Runtime loads it and decodes, or raises one
    InputError naming the file."""
    import onnx

    from artcg.runtime.decoder import Runtime

    proto = onnx.load(run_dir / "decoder.onnx")
    keys = [e.key for e in proto.metadata_props]
    rng = np.random.default_rng(0)
    junk = ["", "x", "-1", "1e12", "nan", "[]", "{}", "[1, 2]", '{"dims": [0]}', "[[" * 3000, "9" * 5000, "int64"]
    counts = {"loaded": 0, "refused": 0}
    for trial in range(240):
        m = onnx.ModelProto()
        m.CopyFrom(proto)
        key = keys[trial % len(keys)]
        entry = next(e for e in m.metadata_props if e.key == key)
        entry.value = junk[rng.integers(len(junk))] if rng.random() < 0.8 else entry.value[: rng.integers(1, 40)]
        path = tmp_path / f"m{trial}.onnx"
        path.write_bytes(m.SerializeToString())

        def load():
            strands, variance, likelihood = Runtime(path).decode(np.zeros((1, 2)))
            assert np.isfinite(strands).all()
        counts[_outcome(path, load)] += 1
    print("decoder metadata mutations:", counts)
    assert counts["refused"] > 100, counts
