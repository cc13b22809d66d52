"""The one activity-log schema (artcg.hosts.activity): records, validation, schema-1 logs, damaged lines."""

import json
import subprocess
import sys

import numpy as np
import pytest

from artcg.hosts import activity

S, P, Q = 4, 3, 2


def a_record(**kw):
    args = dict(host="browser", model="run", model_file="decoder.onnx", started="2026-12-14T00:00:00Z",
                seconds=2.0, cursor_path=[[0, 0], [3, 4], [3, 10]], pixel=[3, 10], latent=[0.1, -0.2],
                likelihood=0.7, variance=1e-4, strands=np.arange(S * P * 3, dtype=float).reshape(S, P, 3))
    args.update(kw)
    return activity.record(**args)


def test_record_has_every_field_and_validates():
    rec = a_record(target_latent=[0, 0], target_pixel=[1, 1])
    assert set(activity.FIELDS) <= set(rec) and rec["schema"] == activity.SCHEMA
    assert rec["path_length_px"] == pytest.approx(11.0)
    assert activity.validate(rec, Q, (S, P)) is None
    json.dumps(rec)  # plain JSON values only


@pytest.mark.parametrize("change, message", [
    ({"latent": [0.1]}, "latent must have 2"),
    ({"generative_input": [[[0, 0, 0]]]}, "generative_input must be 4 x 3 x 3"),
    ({"likelihood": 1.5}, "likelihood must be in"),
    ({"likelihood": float("nan")}, "likelihood must be a finite number"),
    ({"seconds": -1.0}, "must not be negative"),
    ({"path_length_px": 3.0}, "not the length of cursor_path"),
    ({"cursor_path": []}, "cursor_path must be"),
    ({"schema": 3}, "schema 3"),
    ({"colour": "red"}, "unknown field colour"),
    ({"host_stats": {"updates": "many"}}, "host_stats"),
])
def test_validate_names_the_problem(change, message):
    rec = {**a_record(), **change}
    assert message in activity.validate(rec, Q, (S, P))
    rec = a_record()
    del rec["pixel"]
    assert activity.validate(rec) == "missing field pixel"


def test_schema_1_logs_of_both_hosts_upgrade(tmp_path):
    strands = np.ones((S, P, 3)).tolist()
    browser = {"model": "run", "model_file": "decoder.onnx", "started": "t", "seconds": 1.0,
               "cursor_path": [[0, 0], [0, 5]], "distance": 5.0, "likelihood": 0.5, "variance": 0.1,
               "latent": [0.0, 0.0], "outputs": strands}
    blender = {"model": "decoder.onnx", "model_path": "/x/decoder.onnx", "started": "t", "seconds": 1.0,
               "cursor_path": [[0, 0], [6, 8]], "path_length_px": 10.0, "likelihood": 0.5, "latent": [0.0, 0.0],
               "variance": 0.1, "updates": 3, "updates_per_second": 100.0, "generative_input": strands,
               "roots": S, "points_per_strand": P}
    assert "schema-1 log" in activity.validate(browser)
    log = tmp_path / "activity.jsonl"
    log.write_text(json.dumps(browser) + "\n" + json.dumps(blender) + "\n" + json.dumps(a_record()) + "\n")
    records, problems = activity.load_log(log)
    assert problems == [] and [r["host"] for r in records] == ["browser", "blender", "browser"]
    assert "outputs (raw decoded strands)" in records[0]["upgraded_from"]
    assert records[1]["path_length_px"] == pytest.approx(10.0) and records[1]["pixel"] == [6.0, 8.0]
    assert all(activity.validate(r, Q, (S, P)) is None for r in records)


def test_a_truncated_last_line_is_reported_and_skipped(tmp_path):
    good = json.dumps(a_record())
    log = tmp_path / "activity.jsonl"
    log.write_text(good + "\n" + json.dumps({"schema": 7}) + "\n" + good + "\n" + good[:200])
    records, problems = activity.load_log(log)
    assert len(records) == 2
    assert len(problems) == 2 and "activity.jsonl:2: schema 7" in problems[0]
    assert "activity.jsonl:4: not a complete JSON record (truncated?); skipped" in problems[1]
    one = tmp_path / "artcg-selection.json"  # Blender writes one JSON file per selection
    one.write_text(good)
    assert len(activity.load_log(one)[0]) == 1


def test_activity_needs_no_numpy_or_torch():
    code = ("import sys; import artcg.hosts.activity as a; r = a.record(host='h', model='m', model_file='f', started='t', "
            "seconds=1, cursor_path=[[0, 0]], pixel=[0, 0], latent=[0], likelihood=1, variance=0, "
            "strands=[[[0, 0, 0]]]); assert a.validate(r, 1, (1, 1)) is None; "
            "assert not {'numpy', 'torch'} & set(sys.modules), sorted(sys.modules)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr
