import os
import shutil

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SHARED = os.path.join(os.path.dirname(ROOT), "shared", "data")
MAKEHUMAN = os.path.join(SHARED, "makehuman-hair")
MAKEHUMAN_HEAD = os.path.join(SHARED, "makehuman-head.obj")

# Heavy tests (markers registered in pyproject.toml): deselected by the default run (addopts -m "not heavy"),
# run by `python -m pytest -m heavy` (only them) or `-m ""` (everything, as .ci/run does after the extras).
# A test marked with one of these kinds is heavy; a test that uses the makehuman fixture is marked makehuman.
HEAVY_KINDS = ("blender", "browser", "makehuman", "fuzz", "slow")


@pytest.hookimpl(tryfirst=True)  # before -m deselects by marker
def pytest_collection_modifyitems(config, items):
    for item in items:
        if "makehuman" in getattr(item, "fixturenames", ()) and item.get_closest_marker("makehuman") is None:
            item.add_marker(pytest.mark.makehuman)
        if any(item.get_closest_marker(kind) for kind in HEAVY_KINDS):
            item.add_marker(pytest.mark.heavy)


def pytest_terminal_summary(terminalreporter, config):
    deselected = terminalreporter.stats.get("deselected", [])
    if config.getoption("markexpr") == "not heavy" and deselected:
        terminalreporter.write_line(
            f"{len(deselected)} heavy test{'s' * (len(deselected) != 1)} ({', '.join(HEAVY_KINDS)}) deselected: "
            "python -m pytest -m heavy runs them, -m \"\" runs every test")


@pytest.fixture(scope="session")
def makehuman():
    """Paths of the 8 MakeHuman meshes and the head; skips when ../shared is absent."""
    if not os.path.isdir(MAKEHUMAN) or not os.path.isfile(MAKEHUMAN_HEAD):
        pytest.skip(f"MakeHuman data not found at {MAKEHUMAN}: these tests need the project's shared/ folder "
                    "beside the checkout (CI has it)")
    files = sorted(os.path.join(MAKEHUMAN, f) for f in os.listdir(MAKEHUMAN) if f.endswith(".obj"))
    return files, MAKEHUMAN_HEAD


@pytest.fixture(scope="session")
def small_run(tmp_path_factory):
    """A run directory as train.py + export.py leave it (model files and decoder.onnx), trained quickly
    on a small synthetic set; built once per test run. Also holds the synthetic ``head.obj`` and one of
    the synthetic hair meshes as ``hair.obj``, and the whole synthetic set in ``meshes/``."""
    from artcg.model.hair_model import save_model

    run, model, _ = small_decoder(tmp_path_factory, 6, 2)
    save_model(model, run)
    folder = synthetic_meshes(tmp_path_factory, 6, 2)  # small_decoder's synthetic set
    shutil.copy(folder / "head.obj", run / "head.obj")
    shutil.copy(sorted(p for p in folder.glob("*.obj") if p.name != "head.obj")[0], run / "hair.obj")
    shutil.copytree(folder, run / "meshes")
    return run


def grid_quads(rows, cols, offset=0):
    """Quads of a (rows+1) x (cols+1) vertex grid, row-major vertex ids."""
    idx = offset + np.arange((rows + 1) * (cols + 1)).reshape(rows + 1, cols + 1)
    return np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)


def strip_vertices(rows, cols, x0=0.0, width=0.1, length=0.1, top=1.0):
    """A hanging strip: row i at height top - i*length, columns across x."""
    i, j = np.meshgrid(np.arange(rows + 1), np.arange(cols + 1), indexing="ij")
    return np.stack([x0 + j * width, top - i * length, np.zeros_like(i, float)], axis=-1).reshape(-1, 3).astype(float)


def write_obj(path, vertices, faces):
    with open(path, "w") as f:
        for v in vertices:
            f.write("v %r %r %r\n" % tuple(float(x) for x in v))
        for face in faces:
            f.write("f " + " ".join(str(int(i) + 1) for i in face) + "\n")
    return str(path)


def synthetic_set(tmp_path_factory, count, seed, config):
    """``synthetic_dataset(folder, count, seed, config)`` in one folder for the whole test run: the meshes of a
    (count, seed) are written once and each config's extraction is made once, later calls load it from
    its .npz (a new Dataset each call). (Dataset, path of the .npz)."""
    from artcg.extraction.dataset import synthetic_dataset

    folder = tmp_path_factory.getbasetemp() / "synthetic-sets"
    folder.mkdir(exist_ok=True)
    return synthetic_dataset(folder, count, seed, config)


def synthetic_meshes(tmp_path_factory, count, seed):
    """The folder of :func:`synthetic_set`'s meshes (the hairstyles and head.obj) of a (count, seed)."""
    from artcg.extraction.synth import VERSION

    return tmp_path_factory.getbasetemp() / "synthetic-sets" / f"synth{VERSION}-{count}-s{seed}"


_DECODERS = {}  # (basetemp, arguments) -> (run dir as exported, HairModel, Dataset): one training per test run


def small_decoder(tmp_path_factory, count, seed, config="small.toml", **train):
    """Train a quick model on a synthetic set and export it: (run dir with decoder.onnx, HairModel, Dataset).

    Each set of arguments is trained and exported once per test run; every call gets its own copy of the
    exported run directory (callers add model files and more to it), the model and dataset are shared."""
    key = (str(tmp_path_factory.getbasetemp()), count, seed, config, tuple(sorted(train.items())))
    if key not in _DECODERS:
        from artcg.config import load_config
        from artcg.model.export import export
        from artcg.model.training import train_model

        cfg = load_config(os.path.join(ROOT, "configs", config))
        cfg["train"].update({"adam_iters": 30, "lbfgs_iters": 150, **train})
        ds, _ = synthetic_set(tmp_path_factory, count, seed, cfg)
        model, _ = train_model(ds.strands, ds.roots, ds.scalp_center, ds.scalp_radius, ds.names, cfg)
        exported = tmp_path_factory.mktemp("decoder")
        export(model, exported / "decoder.onnx")
        _DECODERS[key] = exported, model, ds
    exported, model, ds = _DECODERS[key]
    run = tmp_path_factory.mktemp("run")
    shutil.copytree(exported, run, dirs_exist_ok=True)
    return run, model, ds


@pytest.fixture(scope="session")
def makehuman_dataset(makehuman):
    """The 8 MakeHuman styles extracted with the default config (as train.py --data ... --head ...), once per
    test run; the Dataset is shared, so tests must not change it."""
    from artcg.config import load_config
    from artcg.extraction.dataset import extract

    files, head = makehuman
    return extract(files, load_config(), head=head)


def flow_truth_error(strands, real, truth, vertices, faces, radius, tubes_only=False):
    """How well extracted strands follow a synthetic mesh's ground-truth flow.

    Parameters
    ----------
    strands : (S, P, 3); real : (S,) bool
    truth : list of (k, 3) truth flow lines, root first
    vertices, faces : the source mesh (quads or triangles): the truth flow surface
    radius : scalp radius
    tubes_only : bool, the mesh is closed tubes: its truth lines are their centre lines

    Returns
    -------
    distance : mean distance of real strand points to the truth flow surface, scalp radii
        (lines between two truth lines of a sheet are flow lines too, so the surface,
        not the sampled lines, is the reference)
    along : fraction of real strand segments that run the truth's way (cosine > 0.5 with
        the truth tangent nearest to the segment's midpoint)
    """
    import trimesh
    from scipy.spatial import cKDTree

    f = np.asarray(faces)
    tris = np.concatenate([f[:, [0, 1, 2]], f[:, [0, 2, 3]]]) if f.shape[1] == 4 else f
    surface = trimesh.Trimesh(vertices, tris, process=False)
    pts = np.asarray(strands)[np.asarray(real)]
    lines = np.concatenate([np.concatenate([np.linspace(a, b, 12) for a, b in zip(t[:-1], t[1:])]) for t in truth])
    if tubes_only:  # a tube's flow is its centre line, not its wall
        dense = lines
    else:
        dense, _ = trimesh.sample.sample_surface_even(surface, 200000, seed=0)
        dense = np.concatenate([dense, np.asarray(vertices), lines])
    distance = cKDTree(dense).query(pts.reshape(-1, 3))[0].mean() / radius
    # each strand is compared with the truth line it follows (least mean distance), so
    # overlapping curls of other cards nearby do not lend it their tangents
    dense_lines = []
    for t in truth:
        seg = np.diff(t, axis=0)
        keep = np.linalg.norm(seg, axis=1) > 0
        a = np.linspace(0, 1, 8, endpoint=False)[:, None, None]
        p = (t[:-1][keep][None] + a * seg[keep][None]).reshape(-1, 3)
        d = np.tile(seg[keep] / np.linalg.norm(seg[keep], axis=1, keepdims=True), (len(a), 1))
        dense_lines.append((p, d))
    owner = np.concatenate([np.full(len(p), k) for k, (p, _) in enumerate(dense_lines)])
    tp = np.concatenate([p for p, _ in dense_lines])
    tree = cKDTree(tp)
    cos = []
    for strand in pts:
        seg = np.diff(strand, axis=0)
        ok = np.linalg.norm(seg, axis=1) > 1e-9 * radius
        if not ok.any():
            continue
        mid = (strand[:-1] + 0.5 * seg)[ok]
        # candidate truth lines: those nearest to any of the strand's points
        near = np.unique(owner[tree.query(strand, k=8)[1].ravel()])
        best = min(near, key=lambda k: cKDTree(dense_lines[k][0]).query(strand)[0].mean())
        p, d = dense_lines[best]
        u = seg[ok] / np.linalg.norm(seg[ok], axis=1, keepdims=True)
        cos.append(np.einsum("ij,ij->i", u, d[cKDTree(p).query(mid)[1]]))
    cos = np.concatenate(cos) if cos else np.ones(1)
    return distance, float((cos > 0.5).mean())


def browser_prereqs():
    """What the browser tests need and this machine lacks (empty when they can run)."""
    import shutil

    missing = []
    if shutil.which("node") is None:
        missing.append("node")
    if not os.path.isdir(os.path.join(ROOT, "web", "node_modules", "playwright-core")):
        missing.append("web/node_modules/playwright-core (npm ci --prefix web)")
    if not os.path.isfile("/usr/bin/chromium"):
        missing.append("/usr/bin/chromium (apt-get install chromium)")
    return missing


def run_browser_driver(name, out_dir, *args, timeout=300):
    """Run the Playwright driver ``tests/browser/<name>.mjs`` with ``args`` and return the result it wrote
    to ``out_dir/<name>.json``; fails with the driver's stderr and the page's errors when it exits non-zero."""
    import json
    import subprocess

    res = subprocess.run(["node", os.path.join(ROOT, "tests", "browser", f"{name}.mjs"), *map(str, args)],
                         capture_output=True, text=True, timeout=timeout)
    path = os.path.join(str(out_dir), f"{name}.json")
    out = json.loads(open(path).read()) if os.path.exists(path) else {}
    assert res.returncode == 0, (res.stderr[-2000:], out.get("errors"))
    return out
