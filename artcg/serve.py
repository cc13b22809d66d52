"""``artcg serve``: the browser explorer. One page; decoding happens in the browser (onnxruntime-web).

The server only hands out a fixed set of files — the page, the vendored
front-end libraries, the model's decoder.onnx and manifold image, its metadata
as JSON, the head mesh and the hair texture — and takes activity-log posts: the
page sends what it knows of a selection (the cursor path, the chosen latent and
pixel, the times), and the server writes the record of the one schema
(:mod:`artcg.activity`) with the decode and the scalp repair of ``artcg
generate``, appended to ``activity.jsonl`` in the run directory. No request path is ever
joined onto the file system: routes are a fixed table, so there is nothing to
traverse. Bodies are bounded; a malformed log is rejected with 400 and nothing
is appended.

Front-end libraries (onnxruntime-web, three) come from the npm registry with
web/package-lock.json and are copied into artcg/web/static/vendor at build
time: ``npm ci --prefix web && npm run --prefix web vendor``. Serving needs no Node.
"""

from __future__ import annotations

import json
import math
import os
import threading
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from . import activity

WEB = os.path.join(os.path.dirname(os.path.abspath(__file__)), "web")
VENDOR = os.path.join(WEB, "static", "vendor")
MAX_LOG_BYTES = 1024 * 1024   # a selection post: a cursor path of ~30,000 points fits
SELECTION_FIELDS = ("started", "seconds", "cursor_path", "latent", "pixel")
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".mjs": "text/javascript; charset=utf-8", ".wasm": "application/wasm", ".png": "image/png",
         ".json": "application/json", ".onnx": "application/octet-stream"}


class ServeError(ValueError):
    """The model or the front-end files are not ready to serve; the message says what to do."""


def resolve_model(path):
    """(decoder.onnx path, run directory) for a run directory or a decoder file."""
    path = os.path.abspath(os.fspath(path))
    if os.path.isdir(path):
        onnx = os.path.join(path, "decoder.onnx")
        if not os.path.isfile(onnx):
            raise ServeError(f"{path} has no decoder.onnx: run python export.py {path}")
        return onnx, path
    if os.path.isfile(path) and path.endswith(".onnx"):
        return path, os.path.dirname(path)
    raise ServeError(f"{path}: not a run directory or a .onnx decoder")


def check_selection(post, latent_dim):
    """Validate the page's selection post; returns an error message or None.

    A post is ``{started, seconds, cursor_path, latent, pixel}`` (optionally
    ``target_latent`` and ``target_pixel``); the server adds the rest of the record.
    """
    if not isinstance(post, dict):
        return "the selection must be a JSON object"
    missing = [k for k in SELECTION_FIELDS if k not in post]
    if missing:
        return f"missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
    unknown = sorted(set(post) - set(SELECTION_FIELDS) - {"target_latent", "target_pixel"})
    if unknown:
        return f"unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"
    if not isinstance(post["started"], str):
        return "started must be a string"
    s = post["seconds"]
    if not isinstance(s, (int, float)) or isinstance(s, bool) or not math.isfinite(s) or s < 0:
        return "seconds must be a finite number >= 0"
    for key, shape in (("cursor_path", (None, 2)), ("latent", (latent_dim,)), ("pixel", (2,)),
                       ("target_latent", (latent_dim,)), ("target_pixel", (2,))):
        if key in post and not activity._numbers(post[key], shape):
            return f"{key} must be {'a non-empty list of [u, v] pairs' if key == 'cursor_path' else 'finite numbers'}"
    return None


def head_json(head):
    """The reference head (a trimesh in artcg's frame) as {vertices, faces}, for the page."""
    return {"vertices": np.asarray(head.vertices, np.float32).round(6).ravel().tolist(),
            "faces": np.asarray(head.faces, np.int32).ravel().tolist()}


def make_server(model, host="127.0.0.1", port=8000, head=None):
    """A ThreadingHTTPServer for ``model`` (run directory or decoder.onnx); call serve_forever()."""
    from .config import resolved
    from .runtime import Runtime
    from .scalp import Scalp, load_head
    from .scalp_repair import push_outside

    # the model first: a missing decoder is the user's error whatever the install
    onnx, run_dir = resolve_model(model)
    missing = [f for f in ("ort.wasm.min.mjs", "ort-wasm-simd-threaded.wasm", "three.module.js")
               if not os.path.isfile(os.path.join(VENDOR, f))]
    if missing:
        raise ServeError(f"front-end files missing in {VENDOR} ({', '.join(missing)}): "
                         "npm ci --prefix web && npm run --prefix web vendor")
    rt = Runtime(onnx)
    png = rt.manifold_image_path()
    if not png or not os.path.isfile(png):
        raise ServeError(f"{onnx}: manifold image {png!r} is missing; re-run export.py")
    hair = rt.hair_texture_path()
    if not hair or not os.path.isfile(hair):
        raise ServeError(f"{onnx}: hair texture {hair!r} is missing; re-run export.py")
    meta = {k: v for k, v in rt.meta.items()}
    meta["config"] = resolved(rt.meta.get("config"))  # complete: the page has no defaults of its own
    meta.update(latent_dim=rt.latent_dim, roots_count=rt.shape[0], points_per_strand=rt.shape[1],
                scalp_radius=rt.scalp_radius, noise=rt.noise, name=os.path.basename(run_dir))
    meta_bytes = json.dumps(meta).encode()
    cfg = resolved(rt.meta.get("config"))
    head_mesh = load_head(head, cfg["mesh"]["up"]) if head else None
    head_bytes = json.dumps(head_json(head_mesh) if head_mesh is not None else None).encode()
    routes = {  # path -> (file on disk or bytes, content type)
        "/": (os.path.join(WEB, "index.html"), TYPES[".html"]),
        "/app.js": (os.path.join(WEB, "app.js"), TYPES[".js"]),
        "/hair.js": (os.path.join(WEB, "hair.js"), TYPES[".js"]),
        "/model/decoder.onnx": (onnx, TYPES[".onnx"]),
        "/model/manifold.png": (png, TYPES[".png"]),
        "/model/hair.png": (hair, TYPES[".png"]),
        "/model/meta.json": (meta_bytes, TYPES[".json"]),
        "/model/head.json": (head_bytes, TYPES[".json"]),
    }
    for name in os.listdir(VENDOR):
        routes[f"/vendor/{name}"] = (os.path.join(VENDOR, name), TYPES.get(os.path.splitext(name)[1],
                                                                          "application/octet-stream"))
    log_path = os.path.join(run_dir, "activity.jsonl")
    lock = threading.Lock()
    # the page repairs against the scalp sphere (hair.js), so its records do too: the log holds what was shown
    scalp = Scalp(rt.scalp_center, rt.scalp_radius)

    def selection_record(post):
        """The schema's record of a selection: decoded and repaired as ``artcg generate`` does."""
        strands, variance, likelihood = rt.decode(np.asarray([post["latent"]], np.float64))
        repaired, _ = push_outside(strands[0], scalp, cfg["generate"]["margin"], cfg["generate"]["smooth"])
        return activity.record(host="browser", model=os.path.basename(run_dir), model_file=os.path.basename(onnx),
                               started=post["started"], seconds=post["seconds"], cursor_path=post["cursor_path"],
                               pixel=post["pixel"], latent=post["latent"], likelihood=likelihood[0],
                               variance=variance[0], strands=repaired, target_latent=post.get("target_latent"),
                               target_pixel=post.get("target_pixel"))

    class Handler(BaseHTTPRequestHandler):
        server_version = "artcg"

        def log_message(self, fmt, *args):  # quiet: the terminal shows only what matters
            pass

        def _send(self, status, body=b"", ctype="text/plain; charset=utf-8"):
            self.send_response(status)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.send_header("X-Content-Type-Options", "nosniff")
            self.end_headers()
            if self.command != "HEAD":
                self.wfile.write(body)

        def do_GET(self):
            path = self.path.split("?", 1)[0]
            if path == "/favicon.ico":
                return self._send(HTTPStatus.NO_CONTENT)
            if path not in routes:
                return self._send(HTTPStatus.NOT_FOUND, b"not found")
            src, ctype = routes[path]
            if isinstance(src, bytes):
                return self._send(HTTPStatus.OK, src, ctype)
            with open(src, "rb") as f:
                return self._send(HTTPStatus.OK, f.read(), ctype)

        do_HEAD = do_GET

        def do_POST(self):
            if self.path != "/log":
                return self._send(HTTPStatus.NOT_FOUND, b"not found")
            try:
                length = int(self.headers.get("Content-Length", ""))
            except ValueError:
                return self._send(HTTPStatus.LENGTH_REQUIRED, b"Content-Length required")
            if length < 0 or length > MAX_LOG_BYTES:
                return self._send(HTTPStatus.REQUEST_ENTITY_TOO_LARGE, b"log too large")
            body = self.rfile.read(length)
            try:
                post = json.loads(body)
            except (UnicodeDecodeError, json.JSONDecodeError):
                return self._send(HTTPStatus.BAD_REQUEST, b"not JSON")
            problem = check_selection(post, rt.latent_dim)
            if problem:
                return self._send(HTTPStatus.BAD_REQUEST, problem.encode())
            try:
                record = selection_record(post)
            except ValueError as exc:  # e.g. a latent beyond float32: the decoder refuses it
                return self._send(HTTPStatus.BAD_REQUEST, str(exc).encode())
            problem = activity.validate(record, rt.latent_dim, rt.shape)
            if problem:  # e.g. a latent so far out that the decode is not finite
                return self._send(HTTPStatus.BAD_REQUEST, problem.encode())
            line = json.dumps(record, separators=(",", ":")) + "\n"
            with lock, open(log_path, "a") as f:  # one write per record: lines never interleave
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            return self._send(HTTPStatus.OK, json.dumps({"ok": True, "record": record}).encode(), TYPES[".json"])

    server = ThreadingHTTPServer((host, port), Handler)
    server.log_path = log_path
    return server
