"""``artcg serve``: the browser explorer. One page; decoding happens in the browser (onnxruntime-web).

The server only hands out a fixed set of files — the page, the vendored
front-end libraries, the model's decoder.onnx and manifold image, its metadata
as JSON, the head mesh — and takes activity-log posts, which it validates and
appends to ``activity.jsonl`` in the run directory. No request path is ever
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

WEB = os.path.join(os.path.dirname(os.path.abspath(__file__)), "web")
VENDOR = os.path.join(WEB, "static", "vendor")
MAX_LOG_BYTES = 8 * 1024 * 1024   # a log holds the strands: 342 x 10 x 3 numbers fit many times over
LOG_FIELDS = {"model": str, "started": str, "seconds": (int, float), "cursor_path": list, "distance": (int, float),
              "likelihood": (int, float), "latent": list, "outputs": list}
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


def check_log(record, latent_dim, shape):
    """Validate an activity-log record (dissertation table 4.3); returns an error message or None."""
    if not isinstance(record, dict):
        return "the log must be a JSON object"
    for key, kind in LOG_FIELDS.items():
        if key not in record:
            return f"missing field {key!r}"
        if not isinstance(record[key], kind) or isinstance(record[key], bool):
            return f"field {key!r} has the wrong type"
    nums = [record["seconds"], record["distance"], record["likelihood"]]
    try:
        path = np.asarray(record["cursor_path"], np.float64)
        latent = np.asarray(record["latent"], np.float64)
        outputs = np.asarray(record["outputs"], np.float64)
    except (TypeError, ValueError):
        return "cursor_path, latent and outputs must be numeric arrays"
    if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
        return "cursor_path must be a non-empty list of [u, v] pairs"
    if latent.shape != (latent_dim,):
        return f"latent must have {latent_dim} numbers"
    if outputs.shape != (*shape, 3):
        return f"outputs must be {shape[0]} x {shape[1]} x 3 strand points"
    if not all(math.isfinite(x) for x in nums) or not (np.isfinite(path).all() and np.isfinite(latent).all()
                                                      and np.isfinite(outputs).all()):
        return "numbers must be finite"
    return None


def head_json(head_path, up="y"):
    """The reference head as {vertices, faces} in artcg's frame (for the page)."""
    from .scalp import load_head
    head = load_head(head_path, up)
    return {"vertices": np.asarray(head.vertices, np.float32).round(6).ravel().tolist(),
            "faces": np.asarray(head.faces, np.int32).ravel().tolist()}


def make_server(model, host="127.0.0.1", port=8000, head=None):
    """A ThreadingHTTPServer for ``model`` (run directory or decoder.onnx); call serve_forever()."""
    from .runtime import Runtime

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
    meta.update(latent_dim=rt.latent_dim, roots_count=rt.shape[0], points_per_strand=rt.shape[1],
                scalp_radius=rt.scalp_radius, noise=rt.noise, name=os.path.basename(run_dir))
    meta_bytes = json.dumps(meta).encode()
    head_bytes = json.dumps(head_json(head, rt.meta.get("config", {}).get("mesh", {}).get("up", "y"))
                            if head else None).encode()
    routes = {  # path -> (file on disk or bytes, content type)
        "/": (os.path.join(WEB, "index.html"), TYPES[".html"]),
        "/app.js": (os.path.join(WEB, "app.js"), TYPES[".js"]),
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
                record = json.loads(body)
            except (UnicodeDecodeError, json.JSONDecodeError):
                return self._send(HTTPStatus.BAD_REQUEST, b"not JSON")
            problem = check_log(record, rt.latent_dim, rt.shape)
            if problem:
                return self._send(HTTPStatus.BAD_REQUEST, problem.encode())
            line = json.dumps(record, separators=(",", ":")) + "\n"
            with lock, open(log_path, "a") as f:  # one write per record: lines never interleave
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            return self._send(HTTPStatus.OK, b'{"ok": true}', TYPES[".json"])

    server = ThreadingHTTPServer((host, port), Handler)
    server.log_path = log_path
    return server
