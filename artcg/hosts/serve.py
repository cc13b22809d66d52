"""``artcg serve``: the browser explorer. One page; decoding happens in the browser (onnxruntime-web).

The server only hands out a fixed set of files — the page, the vendored
front-end libraries, the model's decoder.onnx and manifold image, its metadata
as JSON, the head mesh and the hair texture, and with ``--experiment`` the target
renders, made in memory at start — and takes activity-log posts: the
page sends what it knows of a selection (the cursor path, the chosen latent and
pixel, the times), and the server writes the record of the one schema
(:mod:`artcg.hosts.activity`) with the decode and the scalp repair of ``artcg
generate``, appended to ``activity.jsonl`` in the run directory. No request path is ever
joined onto the file system: routes are a fixed table, so there is nothing to
traverse. Bodies are bounded; a malformed log is rejected with 400 and nothing
is appended.

Front-end libraries (onnxruntime-web, three) come from the npm registry with
web/package-lock.json and are copied into artcg/hosts/web/static/vendor at build
time: ``npm ci --prefix web && npm run --prefix web vendor``. Serving needs no Node.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import threading
import time
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from . import activity
from ..files import InputError, recover_run
from .experiment import choose_targets, target_image
from ..runtime.source import Source
from ..runtime.generator import Generator
from ..config import resolved, with_overrides
from ..runtime.decoder import Runtime
from ..geometry.scalp import reference_head

WEB = os.path.join(os.path.dirname(os.path.abspath(__file__)), "web")
VENDOR = os.path.join(WEB, "static", "vendor")
MAX_LOG_BYTES = 1024 * 1024   # a selection post: a cursor path of ~30,000 points fits
MAX_LOG_FILE = 512 * 1024 * 1024  # activity.jsonl stops growing here (a record is ~0.3 MB of strands)
MAX_POSTS_PER_MINUTE = 60     # an artist clicks a few times a minute; a script flooding the log is refused
SOCKET_TIMEOUT = 10.0         # seconds a client may take to send its request: a half-sent one is dropped
TOKEN_HEADER = "X-Artcg-Token"
SELECTION_FIELDS = ("started", "seconds", "cursor_path", "latent", "pixel")
EXPERIMENT_FIELDS = ("target_latent", "target_pixel", "session", "trial")  # a trial of an experiment
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".mjs": "text/javascript; charset=utf-8", ".wasm": "application/wasm", ".png": "image/png",
         ".json": "application/json", ".onnx": "application/octet-stream"}


class ServeError(InputError):
    """The model or the front-end files are not ready to serve; the message says what to do."""


def png_beside(onnx, path, what):
    """``path`` if it is a PNG file inside the decoder's folder, else ServeError: a decoder someone sent
    you must not make the server hand out other files (its metadata names the images)."""
    folder = os.path.realpath(os.path.dirname(os.path.abspath(onnx)))
    real = os.path.realpath(path) if path else ""
    if not real or os.path.dirname(real) != folder or not real.lower().endswith(".png") or not os.path.isfile(real):
        raise ServeError(f"{onnx}: its {what} {path!r} is not a PNG file in the decoder's folder; re-run export.py")
    with open(real, "rb") as f:
        if f.read(8) != b"\x89PNG\r\n\x1a\n":
            raise ServeError(f"{onnx}: its {what} {path!r} is not a PNG image; re-run export.py")
    return real


def resolve_model(path):
    """(decoder.onnx path, run directory) for a run directory or a decoder file."""
    path = os.path.abspath(os.fspath(path))
    recover_run(path)  # the run a killed train.py moved aside comes back first
    if os.path.isdir(path):
        onnx = os.path.join(path, "decoder.onnx")
        if not os.path.isfile(onnx):
            raise ServeError(f"{path} has no decoder.onnx: run python export.py {path}")
        return onnx, path
    if os.path.isfile(path) and path.lower().endswith(".onnx"):
        return path, os.path.dirname(path)
    if not os.path.exists(path):
        raise ServeError(f"{path}: no such run directory or decoder file")
    raise ServeError(f"{path}: not a run directory or a .onnx decoder")


MAX_EXACT_INT = 2 ** 53  # integers beyond it are not numbers the page (JavaScript) sends, nor exact floats


def _no_constant(name):
    raise ValueError(f"{name} is not a number a selection can hold")


def number_problem(post):
    """The first number anywhere in a parsed post that no selection field can hold, as a sentence, or None.

    JSON gives Python unbounded integers (a 400-digit one converts to no float: OverflowError) and inf
    for 1e400; every number of the post, whatever its field, must be finite and, if an integer, at most
    2**53 in magnitude. The message names the field (``latent[1]``). Walks without recursion: a post
    nested as deep as the JSON parser allows is walked too.
    """
    stack = [(post, "")]
    while stack:
        value, where = stack.pop()
        if isinstance(value, bool) or value is None or isinstance(value, str):
            continue
        if isinstance(value, dict):
            stack.extend((v, f"{where}.{k}" if where else str(k)) for k, v in reversed(list(value.items())))
        elif isinstance(value, list):
            stack.extend((v, f"{where}[{i}]") for i, v in reversed(list(enumerate(value))))
        elif isinstance(value, int):
            if abs(value) > MAX_EXACT_INT:
                digits = len(str(abs(value))) if value.bit_length() < 14000 else "more than 4,000"
                return (f"{where or 'the post'}: an integer of {digits} digits is out of range "
                        f"(numbers of a selection are at most 2**53 in magnitude)")
        elif isinstance(value, float):
            if not math.isfinite(value):
                return f"{where or 'the post'}: {value} is not a finite number (JSON such as 1e400 is beyond a float)"
        else:
            return f"{where or 'the post'}: not a JSON value a selection can hold"
    return None


def content_length_problem(lengths, transfer_encodings=None):
    """Why the Content-Length header values of a request do not say where its body ends, or None.

    RFC 9112 section 6.3: more than one Content-Length (even equal ones, or "5, 5"), a value that is not a
    plain decimal (``+5``, ``-5``, ``0x5``, ``1_0``, ``5.0``: all but the last pass int()), and
    Content-Length beside Transfer-Encoding (request smuggling) are framing errors. Spaces and tabs around
    the value are OWS, not part of it (RFC 9110 section 5.5).
    """
    if len(lengths) > 1:
        return f"{len(lengths)} Content-Length headers; a request has one (RFC 9112 section 6.3)"
    if transfer_encodings:
        return "Content-Length beside Transfer-Encoding; send the body with Content-Length only"
    value = lengths[0].strip(" \t")
    if not (value.isascii() and value.isdigit()):
        return f"Content-Length {value[:40]!r} is not a plain decimal number of bytes"
    return None


def check_selection(post, latent_dim):
    """Validate the page's selection post; returns an error message or None.

    A post is ``{started, seconds, cursor_path, latent, pixel}`` (optionally
    ``target_latent``, ``target_pixel``, ``session`` and ``trial``: a trial of an experiment); the server
    adds the rest of the record.
    """
    if not isinstance(post, dict):
        return "the selection must be a JSON object"
    missing = [k for k in SELECTION_FIELDS if k not in post]
    if missing:
        return f"missing field{'s' if len(missing) > 1 else ''} {', '.join(missing)}"
    unknown = sorted(set(post) - set(SELECTION_FIELDS) - set(EXPERIMENT_FIELDS))
    if unknown:
        return f"unknown field{'s' if len(unknown) > 1 else ''} {', '.join(unknown)}"
    problem = number_problem(post)  # before any float(), math.isfinite() or comparison can overflow
    if problem:
        return problem
    if not isinstance(post["started"], str):
        return "started must be a string"
    s = post["seconds"]
    if not isinstance(s, (int, float)) or isinstance(s, bool) or not math.isfinite(s) or s < 0:
        return "seconds must be a finite number >= 0"
    for key, shape in (("cursor_path", (None, 2)), ("latent", (latent_dim,)), ("pixel", (2,)),
                       ("target_latent", (latent_dim,)), ("target_pixel", (2,))):
        if key in post and not activity.numbers(post[key], shape):
            return f"{key} must be {'a non-empty list of [u, v] pairs' if key == 'cursor_path' else 'finite numbers'}"
    if "session" in post and not (isinstance(post["session"], str) and len(post["session"]) <= 100):
        return "session must be a string"
    if "trial" in post and not (isinstance(post["trial"], int) and not isinstance(post["trial"], bool)
                                and 0 <= post["trial"] < 10_000):
        return "trial must be an integer in [0, 10000)"
    return None


def head_json(head):
    """The reference head (a trimesh in artcg's frame) as {vertices, faces}, for the page."""
    return {"vertices": np.asarray(head.vertices, np.float32).round(6).ravel().tolist(),
            "faces": np.asarray(head.faces, np.int32).ravel().tolist()}


def _experiment(onnx, head, n, seed, config):
    """The experiment the page runs: ({session, targets}, PNG bytes of each target's render, made by the
    generator with the page's ``config`` and the head)."""
    import io


    source = Source(onnx)
    targets = choose_targets(source, n, seed)
    generator = Generator(source, config, head)
    pictures = []
    for t in targets:
        buf = io.BytesIO()
        target_image(generator, t["latent"]).save(buf, format="PNG")
        pictures.append(buf.getvalue())
        t["image"] = f"/experiment/target-{t['trial']}.png"
    session = time.strftime("%Y%m%dT%H%M%S", time.gmtime()) + "-" + secrets.token_hex(3)
    return {"session": session, "seed": seed, "targets": targets}, pictures


FRONT_END = ("ort.wasm.min.mjs", "ort-wasm-simd-threaded.wasm", "three.module.js")  # what the page imports


def check_front_end():
    """ServeError unless the vendored front-end files are in place (a build step, not an install one)."""
    missing = [f for f in FRONT_END if not os.path.isfile(os.path.join(VENDOR, f))]
    if missing:
        raise ServeError(f"front-end files missing in {VENDOR} ({', '.join(missing)}): "
                         "npm ci --prefix web && npm run --prefix web vendor")


def page_meta(rt, cfg, run_dir, token, card_plans=None):
    """The page's meta.json as a dict: the decoder's metadata, the complete config, shapes, the log token and
    ``card_plans``: per level of detail the card layers' fixed part (:meth:`Generator.card_plan`, as JSON:
    the children's places and islands, which hair.js does not compute itself)."""
    meta = {k: v for k, v in rt.meta.items()}
    if card_plans is not None:
        meta["card_plans"] = card_plans
    meta["config"] = cfg  # complete: the page has no defaults of its own
    meta.update(latent_dim=rt.latent_dim, roots_count=rt.shape[0], points_per_strand=rt.shape[1],
                scalp_radius=rt.scalp_radius, noise=rt.noise, name=os.path.basename(run_dir))
    meta["log_token"] = token  # the page reads it from meta.json; other origins cannot read that
    return meta


def vendor_routes():
    """Route -> (file, content type) for every vendored front-end file."""
    return {f"/vendor/{name}": (os.path.join(VENDOR, name), TYPES.get(os.path.splitext(name)[1],
                                                                     "application/octet-stream"))
            for name in os.listdir(VENDOR)}


class _Site:
    """What one server hands out and logs: its fixed route table, the page's log token, and the generator
    that makes the activity log's records, with the log's lock and post times (shared by the handler threads).
    """

    def __init__(self, model, host, head=None, experiment=0, seed=0, overrides=None):

        # the model first: a missing decoder is the user's error whatever the install
        self.onnx, self.run_dir = resolve_model(model)
        check_front_end()
        self.rt = Runtime(self.onnx)
        # the page repairs against the scalp sphere (hair.js, a port of this generator), so the log's records
        # do too: the log holds what was shown
        self.generator = Generator(self.rt, with_overrides(resolved(self.rt.meta.get("config")), overrides or {}))
        self.host = host
        self.token = secrets.token_urlsafe(24)
        self.routes = self._routes(head, experiment, seed)
        self.log_path = os.path.join(self.run_dir, "activity.jsonl")
        self.lock = threading.Lock()
        self.posts = []  # times of accepted posts in the last minute

    def _routes(self, head, experiment, seed):
        """Path -> (file on disk or bytes, content type): the page, the model's files, its metadata and
        head as JSON, the experiment's target renders and the vendored front-end."""

        onnx, rt, cfg = self.onnx, self.rt, self.generator.config
        png = png_beside(onnx, rt.manifold_image_path(), "manifold image")
        hair = png_beside(onnx, rt.hair_texture_path(), "hair texture")
        plans = [[p.as_json() for p in self.generator.card_plan(k)] for k in range(self.generator.lods)]
        meta = page_meta(rt, cfg, self.run_dir, self.token, plans)
        head_mesh = reference_head(head, cfg)
        head_bytes = json.dumps(head_json(head_mesh) if head_mesh is not None else None).encode()
        pictures = []
        if experiment:
            meta["experiment"], pictures = _experiment(onnx, head_mesh, experiment, seed, cfg)
        routes = {
            "/": (os.path.join(WEB, "index.html"), TYPES[".html"]),
            "/app.js": (os.path.join(WEB, "app.js"), TYPES[".js"]),
            "/hair.js": (os.path.join(WEB, "hair.js"), TYPES[".js"]),
            "/model/decoder.onnx": (onnx, TYPES[".onnx"]),
            "/model/manifold.png": (png, TYPES[".png"]),
            "/model/hair.png": (hair, TYPES[".png"]),
            "/model/meta.json": (json.dumps(meta).encode(), TYPES[".json"]),
            "/model/head.json": (head_bytes, TYPES[".json"]),
        }
        routes.update({f"/experiment/target-{k}.png": (png_bytes, TYPES[".png"]) for k, png_bytes in enumerate(pictures)})
        routes.update(vendor_routes())
        return routes

    def selection_record(self, post):
        """The schema's record of a selection: made by the hosts' one generator, as ``artcg generate`` does."""
        hair = self.generator.strands(post["latent"], min_likelihood=0.0)  # the log keeps what the page showed
        return activity.record(host="browser", model=os.path.basename(self.run_dir),
                               model_file=os.path.basename(self.onnx),
                               started=post["started"], seconds=post["seconds"], cursor_path=post["cursor_path"],
                               pixel=post["pixel"], latent=post["latent"], likelihood=hair.likelihood,
                               variance=hair.variance, strands=hair.strands, target_latent=post.get("target_latent"),
                               target_pixel=post.get("target_pixel"), session=post.get("session"),
                               trial=post.get("trial"))

    def full(self):
        """(status, message) when the log takes no more posts now (flooded, or its file full), else None."""
        now = time.monotonic()
        with self.lock:
            self.posts[:] = [t for t in self.posts if now - t < 60.0]
            if len(self.posts) >= MAX_POSTS_PER_MINUTE:
                return HTTPStatus.TOO_MANY_REQUESTS, "too many selections this minute"
            if os.path.exists(self.log_path) and os.path.getsize(self.log_path) >= MAX_LOG_FILE:
                return (HTTPStatus.INSUFFICIENT_STORAGE,
                        f"{self.log_path} is full ({MAX_LOG_FILE} bytes); move it away")
        return None

    def append(self, record):
        """Append one record to activity.jsonl, on disk before the page hears it was logged."""
        line = json.dumps(record, separators=(",", ":")) + "\n"
        with self.lock, open(self.log_path, "a") as f:  # one write per record: lines never interleave
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
            self.posts.append(time.monotonic())


class _Handler(BaseHTTPRequestHandler):
    """GET and HEAD of the site's fixed routes; POST /log of a selection. The site is ``self.server.site``."""

    server_version = "artcg"
    timeout = SOCKET_TIMEOUT  # a client that stops sending is dropped, not waited for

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
        routes = self.server.site.routes
        path = self.path.split("?", 1)[0]
        if path == "/favicon.ico":
            return self._send(HTTPStatus.NO_CONTENT)
        if path not in routes:
            return self._send(HTTPStatus.NOT_FOUND, b"not found")
        src, ctype = routes[path]
        if isinstance(src, bytes):
            return self._send(HTTPStatus.OK, src, ctype)
        try:
            with open(src, "rb") as f:
                return self._send(HTTPStatus.OK, f.read(), ctype)
        except OSError:  # the run directory was deleted or rewritten while serving
            return self._send(HTTPStatus.NOT_FOUND, b"gone: the model's files changed; restart artcg serve")

    do_HEAD = do_GET

    def do_POST(self):
        try:
            return self._post()
        except TimeoutError:  # the body stopped coming: say so, and let the connection go
            self.close_connection = True
            try:
                return self._send(HTTPStatus.REQUEST_TIMEOUT, b"the request body did not arrive in time")
            except OSError:
                return None
        except ConnectionError:
            return None  # the client went away: nobody to answer
        except Exception as exc:  # never a traceback without an answer
            return self._send(HTTPStatus.INTERNAL_SERVER_ERROR,
                              f"the selection could not be logged ({type(exc).__name__})".encode())

    def _refusal(self):
        """Why a POST is not from this server's own page (cross-site, DNS rebinding, no token), or None."""
        own = {f"{name}:{self.server.server_address[1]}" for name in (self.server.site.host, "127.0.0.1", "localhost")}
        if self.headers.get("Host") not in own:
            return HTTPStatus.FORBIDDEN, "Host is not this server (DNS rebinding?)"
        origin = self.headers.get("Origin")
        if origin is not None and origin != f"http://{self.headers.get('Host')}":
            return HTTPStatus.FORBIDDEN, "cross-origin posts are refused"
        if not secrets.compare_digest(self.headers.get(TOKEN_HEADER, ""), self.server.site.token):
            return HTTPStatus.FORBIDDEN, f"missing or wrong {TOKEN_HEADER} (the page sends it)"
        ctype = self.headers.get("Content-Type", "").split(";", 1)[0].strip().lower()
        if ctype != "application/json":
            return HTTPStatus.UNSUPPORTED_MEDIA_TYPE, "Content-Type must be application/json"
        return None

    def _read_json(self):
        """(parsed body, None) or (None, (status, message)): the body framed by its one Content-Length."""
        lengths = self.headers.get_all("Content-Length") or []
        if not lengths:
            return None, (HTTPStatus.LENGTH_REQUIRED, "Content-Length required")
        problem = content_length_problem(lengths, self.headers.get_all("Transfer-Encoding"))
        if problem:  # where the body ends is unknown: answer, and read nothing more from this connection
            self.close_connection = True
            return None, (HTTPStatus.BAD_REQUEST, problem)
        digits = lengths[0].strip(" \t")
        length = int(digits) if len(digits) <= 18 else MAX_LOG_BYTES + 1  # int() refuses 5,000 digits
        if length > MAX_LOG_BYTES:
            return None, (HTTPStatus.REQUEST_ENTITY_TOO_LARGE, "log too large")
        body = self.rfile.read(length)
        if len(body) < length:
            return None, (HTTPStatus.BAD_REQUEST, "body shorter than its Content-Length")
        try:
            return json.loads(body, parse_constant=_no_constant), None
        except (UnicodeDecodeError, ValueError, RecursionError):  # also 5,000-digit numbers, deep nesting
            return None, (HTTPStatus.BAD_REQUEST, "not JSON that a selection can be")

    def _post(self):
        site = self.server.site
        if self.path != "/log":
            return self._send(HTTPStatus.NOT_FOUND, b"not found")
        refused = self._refusal()
        if refused:
            return self._send(refused[0], refused[1].encode())
        post, refused = self._read_json()
        if refused:
            return self._send(refused[0], refused[1].encode())
        refused = site.full()
        if refused:
            return self._send(refused[0], refused[1].encode())
        problem = check_selection(post, site.rt.latent_dim)
        if problem:
            return self._send(HTTPStatus.BAD_REQUEST, problem.encode())
        try:
            record = site.selection_record(post)
        except ValueError as exc:  # e.g. a latent beyond float32: the decoder refuses it
            return self._send(HTTPStatus.BAD_REQUEST, str(exc).encode())
        problem = activity.validate(record, site.rt.latent_dim, site.rt.shape)
        if problem:  # e.g. a latent so far out that the decode is not finite
            return self._send(HTTPStatus.BAD_REQUEST, problem.encode())
        site.append(record)
        return self._send(HTTPStatus.OK, json.dumps({"ok": True, "record": record}).encode(), TYPES[".json"])


def make_server(model, host="127.0.0.1", port=8000, head=None, experiment=0, seed=0, overrides=None):
    """A ThreadingHTTPServer for ``model`` (run directory or decoder.onnx); call serve_forever().

    ``experiment`` > 0: the page runs that many target trials (:mod:`artcg.hosts.experiment`; targets chosen
    with ``seed``), their renders at ``/experiment/target-<k>.png``. ``overrides`` ({table: {key: value}},
    e.g. from ``--set cards.width=0.1``) go over the decoder's config: the page and the log both use it.
    """
    site = _Site(model, host, head, experiment, seed, overrides)
    server = ThreadingHTTPServer((host, port), _Handler)
    server.site = site
    server.log_path = site.log_path
    return server
