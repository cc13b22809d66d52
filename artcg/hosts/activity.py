"""The activity log: one record per selection, the same schema in every host (dissertation table 4.3).

Plain Python (json and math only), so the Blender add-on vendors this file and
``artcg serve`` writes the browser's records with it: one set of names, and
the repaired strands (what the artist saw) everywhere.

Fields of a record (schema 2), and their table 4.3 column:

==================  =====================================================  ==========================
field               meaning                                                table 4.3
==================  =====================================================  ==========================
schema              2                                                      --
host                "browser", "blender", ...                              --
model               the model's name (run directory)                       --
model_file          the decoder file name                                  --
started             ISO 8601 UTC time of the search's first move           --
seconds             search time, first move to the click                   time taken
cursor_path         [[u, v], ...] manifold-image pixels, in order          path (plotted)
path_length_px      sum of the path's segment lengths, pixels              path length (px)
pixel               [u, v] of the chosen point                             position
latent              the chosen latent point (q numbers)                    position (latent)
likelihood          normalised likelihood there, in [0, 1]                 likelihood
variance            predictive variance there, mesh units squared          --
generative_input    repaired strands (S, P, 3), mesh units                 the generative input
==================  =====================================================  ==========================

Optional: ``target_latent`` and ``target_pixel`` (a search for a shown target,
the dissertation's experiment, :mod:`artcg.hosts.experiment`), with ``session`` (the
experiment session's id) and ``trial`` (its target's number, from 0), ``host_stats`` (a host's own figures, e.g.
Blender's updates per second: an object of numbers) and ``upgraded_from``.

Schema 1 logs (before this module) load through :func:`upgrade`: the
browser's ``distance`` / ``outputs`` (raw decoded strands) and Blender's
``path_length_px`` / ``generative_input`` (repaired) become schema 2, each
upgraded record saying which fields it came from.
"""

from __future__ import annotations

import json
import math

SCHEMA = 2
FIELDS = ("schema", "host", "model", "model_file", "started", "seconds", "cursor_path", "path_length_px",
          "pixel", "latent", "likelihood", "variance", "generative_input")
OPTIONAL = ("target_latent", "target_pixel", "session", "trial", "upgraded_from", "host_stats")


def path_length(cursor_path):
    """Sum of the segment lengths of [[u, v], ...], pixels."""
    return float(sum(math.dist(a, b) for a, b in zip(cursor_path[:-1], cursor_path[1:])))


def record(*, host, model, model_file, started, seconds, cursor_path, pixel, latent, likelihood, variance,
           strands, target_latent=None, target_pixel=None, session=None, trial=None):
    """One selection's record; ``strands`` are the repaired strands (S, P, 3), any nested sequence or array."""
    path = [[float(u), float(v)] for u, v in cursor_path]
    rec = {"schema": SCHEMA, "host": str(host), "model": str(model), "model_file": str(model_file),
           "started": str(started), "seconds": float(seconds), "cursor_path": path,
           "path_length_px": path_length(path), "pixel": [float(x) for x in pixel],
           "latent": [float(x) for x in latent], "likelihood": float(likelihood), "variance": float(variance),
           "generative_input": _nested(strands)}
    if target_latent is not None:
        rec["target_latent"] = [float(x) for x in target_latent]
    if target_pixel is not None:
        rec["target_pixel"] = [float(x) for x in target_pixel]
    if session is not None:
        rec["session"] = str(session)
    if trial is not None:
        rec["trial"] = int(trial)
    return rec


def _nested(strands):
    tolist = getattr(strands, "tolist", None)
    data = tolist() if tolist else strands
    return [[[round(float(c), 6) for c in point] for point in strand] for strand in data]


def numbers(value, shape):
    """True when value is a nested list of finite real numbers of the given shape (None = any length)."""
    if not shape:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not isinstance(value, list) or (shape[0] is not None and len(value) != shape[0]) or not value:
        return False
    return all(numbers(v, shape[1:]) for v in value)


def validate(rec, latent_dim=None, shape=None):
    """The first problem of a record as a sentence, or None when it is a valid schema-2 record.

    ``latent_dim`` and ``shape`` (S, P), when given, are checked against ``latent`` and ``generative_input``.
    """
    if not isinstance(rec, dict):
        return "a record must be a JSON object"
    missing = [k for k in FIELDS if k not in rec]
    if missing:
        old = " (a schema-1 log: load it with artcg.hosts.activity.load_log, which upgrades it)" \
            if "outputs" in rec or "distance" in rec else ""
        return f"missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}{old}"
    unknown = sorted(set(rec) - set(FIELDS) - set(OPTIONAL))
    if unknown:
        return f"unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"
    if rec["schema"] != SCHEMA:
        return f"schema {rec['schema']!r}; this artcg reads schema {SCHEMA}"
    for key in ("host", "model", "model_file", "started"):
        if not isinstance(rec[key], str):
            return f"{key} must be a string"
    for key in ("seconds", "path_length_px", "likelihood", "variance"):
        if not numbers(rec[key], ()):
            return f"{key} must be a finite number"
    if rec["seconds"] < 0 or rec["path_length_px"] < 0 or rec["variance"] < 0:
        return "seconds, path_length_px and variance must not be negative"
    if not 0 <= rec["likelihood"] <= 1:
        return "likelihood must be in [0, 1]"
    if not numbers(rec["cursor_path"], (None, 2)):
        return "cursor_path must be a non-empty list of [u, v] pixel pairs"
    if abs(path_length(rec["cursor_path"]) - rec["path_length_px"]) > 1e-6 * max(1.0, rec["path_length_px"]):
        return "path_length_px is not the length of cursor_path"
    if not numbers(rec["pixel"], (2,)):
        return "pixel must be [u, v]"
    for key in ("latent", "target_latent"):
        if key in rec and not numbers(rec[key], (latent_dim,)):
            return f"{key} must have {latent_dim or 'q'} finite numbers"
    if "target_pixel" in rec and not numbers(rec["target_pixel"], (2,)):
        return "target_pixel must be [u, v]"
    if "session" in rec and not isinstance(rec["session"], str):
        return "session must be a string"
    if "trial" in rec and not (isinstance(rec["trial"], int) and not isinstance(rec["trial"], bool)
                               and 0 <= rec["trial"] < 10_000):
        return "trial must be an integer in [0, 10000)"
    stats = rec.get("host_stats", {})
    if not isinstance(stats, dict) or not all(isinstance(k, str) and numbers(v, ()) for k, v in stats.items()):
        return "host_stats must be an object of finite numbers"
    S, P = shape if shape is not None else (None, None)
    if not numbers(rec["generative_input"], (S, P, 3)):
        return f"generative_input must be {S or 'S'} x {P or 'P'} x 3 finite strand points"
    return None


def upgrade(rec):
    """A schema-1 record (browser: distance/outputs; Blender: path_length_px/generative_input) as schema 2.

    Raises ValueError naming what is missing when the record is neither.
    """
    if not isinstance(rec, dict):
        raise ValueError("a record must be a JSON object")
    if rec.get("schema") == SCHEMA:
        return rec
    if "schema" in rec:
        raise ValueError(f"schema {rec['schema']!r}; this artcg reads schemas 1 and {SCHEMA}")
    if "outputs" in rec:  # the browser's schema 1: raw decoded strands, not repaired ones
        host, strands, came = "browser", rec["outputs"], "distance, outputs (raw decoded strands)"
    elif "generative_input" in rec:
        host, strands, came = "blender", rec["generative_input"], "path_length_px, generative_input"
    else:
        raise ValueError("neither a schema-2 record nor a schema-1 one (it has no outputs or generative_input)")
    need = [k for k in ("started", "seconds", "cursor_path", "latent", "likelihood") if k not in rec]
    if need:
        raise ValueError(f"schema-1 record without {', '.join(need)}")
    path = rec["cursor_path"]
    out = record(host=rec.get("host", host), model=rec.get("model", ""), model_file=rec.get("model_file", ""),
                 started=rec["started"], seconds=rec["seconds"], cursor_path=path,
                 pixel=rec.get("pixel", path[-1] if path else [0.0, 0.0]), latent=rec["latent"],
                 likelihood=rec["likelihood"], variance=rec.get("variance", 0.0), strands=strands)
    out["upgraded_from"] = f"schema 1 ({came})"
    return out


def load_log(path):
    """Records of a JSON-lines log (``activity.jsonl``) or of a JSON file (a record or a list of them).

    Returns (records, problems): schema-1 records are upgraded; a line that is
    not JSON (a truncated last line: a browser closed mid-write) or not a
    valid record is skipped and reported in ``problems`` as "file:line: why".
    """
    with open(path, encoding="utf-8") as f:
        text = f.read()
    problems, records = [], []
    stripped = text.strip()
    if stripped.startswith("[") or (stripped.startswith("{") and "\n" not in stripped):
        try:
            data = json.loads(stripped)
        except json.JSONDecodeError as exc:
            return [], [f"{path}: not valid JSON ({exc})"]
        items = [(1, r) for r in (data if isinstance(data, list) else [data])]
    else:
        items = [(i, line) for i, line in enumerate(text.splitlines(), 1) if line.strip()]
    for i, rec in items:  # in file order, so problems are reported in order too
        if isinstance(rec, str):
            try:
                rec = json.loads(rec)
            except json.JSONDecodeError:
                problems.append(f"{path}:{i}: not a complete JSON record (truncated?); skipped")
                continue
        try:
            rec = upgrade(rec)
        except ValueError as exc:
            problems.append(f"{path}:{i}: {exc}; skipped")
            continue
        why = validate(rec)
        if why:
            problems.append(f"{path}:{i}: {why}; skipped")
        else:
            records.append(rec)
    return records, problems
