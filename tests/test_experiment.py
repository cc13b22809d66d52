"""The latent application experiment: targets, trial records, the analysis (`artcg activity`), and the whole
study end to end in headless Chromium with scripted mouse paths."""

import json
import math
import os
import shutil
import threading
import urllib.request

import numpy as np
import pytest

from conftest import browser_prereqs, run_browser_driver, small_decoder
from artcg.hosts import activity, cli
from artcg.hosts.experiment import FOUND, choose_targets, read_logs, summary, trial_figures
from artcg.runtime.source import Source
from artcg.hosts.serve import VENDOR, make_server

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ARTIFACTS = os.path.join(ROOT, "tests", "artifacts")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    from artcg.model.hair_model import save_model

    run, model, _ = small_decoder(tmp_path_factory, 8, 4)
    save_model(model, run)  # a run directory: model files and decoder.onnx
    return run


def _record(path, pixel, target=None, trial=None, session="s1", latent=(0.0, 0.0), likelihood=0.9):
    rec = activity.record(host="browser", model="m", model_file="decoder.onnx", started="2026-12-15T00:00:00Z",
                          seconds=4.0, cursor_path=path, pixel=pixel, latent=latent, likelihood=likelihood,
                          variance=0.1, strands=[[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]],
                          target_latent=None if target is None else (0.5, 0.5), target_pixel=target,
                          session=session if target is not None else None, trial=trial)
    assert activity.validate(rec) is None
    return rec


def test_targets_are_likely_spread_and_seeded(run_dir):
    source = Source(run_dir / "decoder.onnx")
    targets = choose_targets(source, 5, seed=3)
    assert [t["trial"] for t in targets] == list(range(5))
    lik = source.likelihood_grid(64)
    px = np.array([t["pixel"] for t in targets])
    size = source.manifold.size
    assert (px > 0.07 * size).all() and (px < 0.93 * size).all()  # away from the border
    floor = min(0.8, float(np.quantile(lik, 0.75)))
    assert all(t["likelihood"] >= floor - 1e-6 for t in targets)
    gaps = [math.dist(a, b) for i, a in enumerate(px) for b in px[i + 1:]]
    assert min(gaps) > 0.1 * size  # spread: no two targets within a tenth of the image
    np.testing.assert_allclose(np.array([t["latent"] for t in targets]), source.manifold.to_latent(px))
    assert choose_targets(source, 5, seed=3) == targets and choose_targets(source, 5, seed=4) != targets


def test_trial_figures_follow_from_the_path_and_the_target():
    rec = _record([[10, 10], [13, 14], [13, 20]], [13, 20], target=[16, 24], trial=0)
    fig = trial_figures(rec, 512, target_likelihood=0.95)
    assert fig["path_length_px"] == pytest.approx(11.0)
    assert fig["target_distance_px"] == pytest.approx(5.0)
    assert fig["error_percent"] == pytest.approx(100 * 5 / 512)
    assert fig["likelihood_difference"] == pytest.approx(0.9 - 0.95)
    free = trial_figures(_record([[1, 1], [2, 2]], [2, 2]), 512)
    assert free["target_distance_px"] is None and free["error_percent"] is None
    far = trial_figures(_record([[0, 0], [1, 0]], [1, 0], target=[101, 0], trial=1), 512, 0.9)
    s = summary([fig, far, free])
    assert s["trials"] == 2 and s["found_rate"] == 0.5  # 1 % found, 19.5 % not (FOUND = 10 %)
    assert FOUND == 10.0 and s["median_target_distance_px"] == pytest.approx(52.5)


def test_logs_with_a_truncated_line_old_records_and_bad_ones_load(tmp_path):
    good = _record([[1, 1], [4, 5]], [4, 5], target=[4, 9], trial=0)
    old = {"started": "2026-01-01T00:00:00Z", "seconds": 2.0, "cursor_path": [[0, 0], [3, 4]], "latent": [0.0, 0.0],
           "likelihood": 0.5, "distance": 5.0, "outputs": [[[0.0, 0.0, 0.0], [0.0, 1.0, 0.0]]]}
    log = tmp_path / "activity.jsonl"
    log.write_text(json.dumps(good) + "\n" + json.dumps(old) + "\n" + json.dumps({"schema": 2}) + "\n"
                   + json.dumps(good)[:40])  # a browser closed mid-write
    blender = tmp_path / "blender_logs"
    blender.mkdir()
    (blender / "sel1.json").write_text(json.dumps(dict(good, host="blender", trial=1)))
    records, problems = read_logs([log, blender, tmp_path / "missing.jsonl"])
    assert [r["host"] for r in records] == ["browser", "browser", "blender"]
    assert records[1]["upgraded_from"].startswith("schema 1")
    assert len(problems) == 3
    assert any("activity.jsonl:4: not a complete JSON record" in p for p in problems)
    assert any("activity.jsonl:3: missing fields" in p for p in problems)
    assert any("missing.jsonl: no such log" in p for p in problems)


def test_artcg_activity_writes_the_report(run_dir, tmp_path, capsys):
    source = Source(run_dir / "decoder.onnx")
    t = choose_targets(source, 2, seed=1)
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    recs = [_record([[100, 100], [100 + 3 * k, 104], t[k]["pixel"]], t[k]["pixel"], target=t[k]["pixel"],
                    trial=k, latent=t[k]["latent"], likelihood=t[k]["likelihood"]) for k in range(2)]
    for r, tk in zip(recs, t):
        r["target_latent"] = tk["latent"]
    (run / "activity.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs) + '{"trunc')
    out = tmp_path / "report"
    assert cli.main(["activity", str(run), "--out", str(out)]) == 0
    io = capsys.readouterr()
    assert "not a complete JSON record" in io.err and "2 target trials in 1 sessions" in io.out
    report = json.loads((out / "report.json").read_text())
    assert [round(x["target_distance_px"], 6) for x in report["trials"]] == [0.0, 0.0]
    assert all(abs(x["likelihood_difference"]) < 1e-4 for x in report["trials"])  # chose the targets themselves
    assert report["summary"]["found_rate"] == 1.0
    html = (out / "index.html").read_text()
    assert html.count("data:image/png;base64,") == 2 and "target distance (px)" in html
    assert sorted(p.name for p in out.iterdir()) == ["index.html", "report.json", "trial-1.png", "trial-2.png"]
    from PIL import Image
    plot = np.asarray(Image.open(out / "trial-1.png").convert("RGB")).astype(int)
    u0, v0 = (int(x) for x in recs[0]["cursor_path"][0])
    assert plot[v0, u0, 1] > 150 and plot[v0, u0, 0] < 100  # the start is drawn green
    assert cli.main(["activity", str(tmp_path / "empty")]) == 1


def _scripted_paths(targets):
    """One direct path (ends 2 px off its target), one wandering (loops, ends 30 px off), one direct onto it."""
    paths = []
    for k, t in enumerate(targets):
        tu, tv = (int(round(x)) for x in t["pixel"])
        su, sv = min(max(tu - 120, 5), 506), min(max(tv + 90, 5), 506)
        if k == 1:
            loop = [(su + int(60 * math.cos(a)), sv + int(60 * math.sin(a))) for a in np.linspace(0, 5.5, 14)]
            end = (tu + 18, tv - 24)
            pts = loop + [(int(loop[-1][0] + (end[0] - loop[-1][0]) * f), int(loop[-1][1] + (end[1] - loop[-1][1]) * f))
                          for f in np.linspace(0.2, 1, 5)]
        else:
            end = (tu + 2, tv) if k == 0 else (tu, tv)
            pts = [(int(su + (end[0] - su) * f), int(sv + (end[1] - sv) * f)) for f in np.linspace(0, 1, 12)]
        pts = [(min(max(u, 1), 510), min(max(v, 1), 510)) for u, v in pts]
        paths.append([list(p) for i, p in enumerate(pts) if i == 0 or p != pts[i - 1]])
    return paths


@pytest.mark.browser
def test_an_experiment_of_three_targets_end_to_end(run_dir, tmp_path):
    """The page shows 3 targets in turn; scripted mouse paths (direct, wandering, direct) and clicks; then
    `artcg activity` reports each trial's path length and target distance as the paths give them (1 px) and
    the error % that follows."""
    missing = browser_prereqs()
    if not os.path.isfile(os.path.join(VENDOR, "ort-wasm-simd-threaded.wasm")):
        missing.append(f"front-end files in {VENDOR}")
    if missing:
        pytest.skip("browser test needs " + ", ".join(missing) + "; bash .ci/extras installs them")
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    srv = make_server(run, "127.0.0.1", 0, experiment=3, seed=2)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        meta = json.load(urllib.request.urlopen(f"http://127.0.0.1:{srv.server_address[1]}/model/meta.json"))
        targets = meta["experiment"]["targets"]
        assert len(targets) == 3
        paths = _scripted_paths(targets)
        (tmp_path / "paths.json").write_text(json.dumps(paths))
        out = run_browser_driver("experiment", tmp_path, f"http://127.0.0.1:{srv.server_address[1]}/", tmp_path,
                                 tmp_path / "paths.json")
    finally:
        srv.shutdown()
        srv.server_close()
    assert not out["errors"] and out["posts"] == [200, 200, 200]
    assert [t["target_src"] for t in out["trials"]] == [f"/experiment/target-{k}.png" for k in range(3)]
    assert out["trials"][0]["shown"].startswith("Target 1 of 3") and out["final_text"].startswith("Done")
    os.makedirs(ARTIFACTS, exist_ok=True)
    shutil.copy(tmp_path / "experiment.png", os.path.join(ARTIFACTS, "experiment.png"))

    report_dir = tmp_path / "report"
    assert cli.main(["activity", str(run), "--out", str(report_dir)]) == 0
    report = json.loads((report_dir / "report.json").read_text())
    trials = sorted(report["trials"], key=lambda t: t["trial"])
    assert [t["trial"] for t in trials] == [0, 1, 2] and len({t["session"] for t in trials}) == 1
    for t, path, target in zip(trials, paths, targets):
        length = sum(math.dist(a, b) for a, b in zip(path[:-1], path[1:]))
        dist = math.dist(path[-1], target["pixel"])
        assert abs(t["path_length_px"] - length) <= 1.0, (t["path_length_px"], length)
        assert abs(t["target_distance_px"] - dist) <= 1.0, (t["target_distance_px"], dist)
        assert t["error_percent"] == pytest.approx(100 * t["target_distance_px"] / report["image_size_px"])
        assert t["target_pixel"] == target["pixel"] and t["moves"] == len(path)
    assert trials[1]["path_length_px"] > trials[0]["path_length_px"]  # the wandering one is the longest
    assert trials[2]["target_distance_px"] <= 1.0 and trials[1]["error_percent"] > trials[0]["error_percent"]
    shutil.copytree(report_dir, os.path.join(ARTIFACTS, "experiment-report"), dirs_exist_ok=True)


def test_trial_fields_of_a_selection_post_are_checked():
    from artcg.hosts.serve import check_selection

    post = {"started": "2026-12-15T00:00:00Z", "seconds": 1.0, "cursor_path": [[1, 2], [3, 4]], "latent": [0.0, 0.0],
            "pixel": [3, 4], "target_latent": [0.1, 0.2], "target_pixel": [5, 6], "session": "s", "trial": 2}
    assert check_selection(post, 2) is None
    for key, bad, message in (("trial", "2", "trial must be an integer"), ("trial", -1, "trial must be"),
                              ("trial", True, "trial must be"), ("session", 5, "session must be a string"),
                              ("session", "x" * 101, "session must be"), ("target_pixel", [1], "target_pixel must be")):
        assert message in check_selection(dict(post, **{key: bad}), 2)
    rec = _record([[1, 1], [2, 2]], [2, 2], target=[3, 3], trial=0)
    assert activity.validate(dict(rec, trial=1.5)) == "trial must be an integer in [0, 10000)"
    assert activity.validate(dict(rec, session=None)) == "session must be a string"


def test_activity_skips_records_of_another_model_and_text_that_is_not_a_log(run_dir, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(run_dir, run)
    good = _record([[1, 1], [4, 5]], [4, 5])
    other = dict(_record([[1, 1], [4, 5]], [4, 5]), latent=[0.0, 0.0, 0.0])  # a 3-D model's
    (run / "activity.jsonl").write_text(json.dumps(good) + "\n" + json.dumps(other) + "\n")
    notes = tmp_path / "notes.txt"
    notes.write_text("\n".join(f"line {i}" for i in range(50)))
    out = tmp_path / "report"
    assert cli.main(["activity", str(run), "--logs", str(notes), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "notes.txt:1: not a complete JSON record" in err and "Traceback" not in err
    assert "... and 31 more skipped" in err  # 20 shown of 51
    report = json.loads((out / "report.json").read_text())
    assert len(report["trials"]) == 1 and len(report["problems"]) == 51
    assert any("another model?" in p and "latent must have 2 finite numbers" in p for p in report["problems"])
    (tmp_path / "file").write_text("x")
    assert cli.main(["activity", str(run), "--out", str(tmp_path / "file")]) == 1
    assert "is a file; --out is the report folder" in capsys.readouterr().err
