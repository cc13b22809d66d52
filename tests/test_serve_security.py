"""artcg serve against hostile input: decoders that point elsewhere, cross-site writes, stalled clients, bad numbers."""

import http.client
import json
import os
import shutil
import socket
import subprocess
import threading
import time

import onnx
import pytest

from conftest import small_decoder
from artcg.hosts import cli
from artcg.hosts.serve import MAX_POSTS_PER_MINUTE, SOCKET_TIMEOUT, VENDOR, ServeError, make_server

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    if not os.path.isfile(os.path.join(VENDOR, "ort-wasm-simd-threaded.wasm")):
        pytest.skip(f"front-end files not vendored in {VENDOR}: bash .ci/extras "
                    "(or npm ci --prefix web && npm run --prefix web vendor)")
    return small_decoder(tmp_path_factory, 6, 2)[0]  # the one small_run and others use


def serving(path, **kw):
    srv = make_server(path, "127.0.0.1", 0, **kw)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


@pytest.fixture()
def server(run_dir):
    srv = serving(run_dir)
    yield srv
    srv.shutdown()
    srv.server_close()


@pytest.fixture()
def quick_timeout(server, monkeypatch):
    """The server with its socket timeout (SOCKET_TIMEOUT) cut to 2 s, for the tests that wait it out: the
    same drop and 408, without waiting the full timeout."""
    assert server.RequestHandlerClass.timeout == SOCKET_TIMEOUT  # what artcg serve really uses
    monkeypatch.setattr(server.RequestHandlerClass, "timeout", 2.0)
    return server


def call(srv, method, path, body=None, headers=None, host=None):
    conn = http.client.HTTPConnection(*srv.server_address[:2], timeout=30)
    conn.putrequest(method, path, skip_host=host is not None)
    if host is not None:
        conn.putheader("Host", host)
    for k, v in (headers or {}).items():
        conn.putheader(k, v)
    data = body or b""
    if method == "POST" and "Content-Length" not in (headers or {}):
        conn.putheader("Content-Length", str(len(data)))
    conn.endheaders(data)
    res = conn.getresponse()
    out = res.status, res.read()
    conn.close()
    return out


def selection():
    return json.dumps({"started": "t", "seconds": 1.0, "cursor_path": [[0, 0], [3, 4]], "latent": [0.0, 0.0],
                       "pixel": [3, 4]}).encode()


def own_headers(srv, **extra):
    token = json.loads(call(srv, "GET", "/model/meta.json")[1])["log_token"]
    return {"Content-Type": "application/json", "X-Artcg-Token": token, **extra}


def log_size(srv):
    return os.path.getsize(srv.log_path) if os.path.exists(srv.log_path) else 0


def hostile_copy(run_dir, tmp_path, **meta):
    """The decoder with some metadata values replaced."""
    folder = tmp_path / "hostile"
    shutil.copytree(run_dir, folder)
    proto = onnx.load(folder / "decoder.onnx")
    for entry in proto.metadata_props:
        if entry.key in meta:
            entry.value = meta[entry.key]
    onnx.save(proto, folder / "decoder.onnx")
    return folder


@pytest.mark.parametrize("name", ["../../secret.txt", "/etc/passwd", "model.npz", "model.json", "fake.png"])
def test_a_hostile_decoder_serves_no_other_file(run_dir, tmp_path, name):
    folder = hostile_copy(run_dir, tmp_path, manifold_image=name)
    (tmp_path / "secret.txt").write_text("secret")
    (folder / "fake.png").write_text("not a png")
    with pytest.raises(ServeError, match="not a PNG"):
        make_server(folder)
    with pytest.raises(ServeError, match="hair texture"):
        make_server(hostile_copy(run_dir, tmp_path / "b", hair_texture="../decoder.onnx"))


def test_posts_from_other_sites_are_refused(server):
    before = log_size(server)
    ok = own_headers(server)
    cases = [
        ({**ok, "Content-Type": "text/plain"}, None, 415),                  # a form or no-cors fetch
        ({k: v for k, v in ok.items() if k != "X-Artcg-Token"}, None, 403),  # no token
        ({**ok, "X-Artcg-Token": "guess"}, None, 403),
        ({**ok, "Origin": "http://evil.example"}, None, 403),                # another site's page
        (ok, "evil.example:8000", 403),                                      # DNS rebinding: a foreign Host
    ]
    for headers, host, status in cases:
        assert call(server, "POST", "/log", selection(), headers, host=host)[0] == status, (headers, host)
    assert log_size(server) == before
    assert call(server, "POST", "/log", selection(), ok)[0] == 200  # the page itself still logs
    assert log_size(server) > before


def test_bad_numbers_and_deep_json_get_an_answer(quick_timeout):
    server = quick_timeout
    ok = own_headers(server)
    bodies = [selection().replace(b'"seconds": 1.0', b'"seconds": 1e400'),
              selection().replace(b'"seconds": 1.0', b'"seconds": ' + b"9" * 5000),
              selection().replace(b'"seconds": 1.0', b'"seconds": NaN'),
              b"[" * 3000 + b"]" * 3000, b'{"a":' * 3000 + b"1" + b"}" * 3000]
    for body in bodies:
        status, text = call(server, "POST", "/log", body, ok)
        assert status == 400, (body[:60], text)
    # a body shorter than its Content-Length: answered 408 once the socket timeout passes, not held forever
    status, _ = call(server, "POST", "/log", selection()[:20], {**ok, "Content-Length": str(len(selection()))})
    assert status == 408


def test_selections_per_minute_are_capped(server):
    ok = own_headers(server)
    codes = [call(server, "POST", "/log", selection(), ok)[0] for _ in range(MAX_POSTS_PER_MINUTE + 3)]
    assert codes[:MAX_POSTS_PER_MINUTE].count(200) == MAX_POSTS_PER_MINUTE and codes[-1] == 429


def test_a_half_sent_request_times_out_while_others_are_served(quick_timeout):
    server = quick_timeout
    port = server.server_address[1]
    token = own_headers(server)["X-Artcg-Token"]
    line = socket.create_connection(server.server_address[:2])
    line.sendall(b"POST /lo")                                   # a partial request line
    body = socket.create_connection(server.server_address[:2])
    body.sendall(f"POST /log HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
                 f"X-Artcg-Token: {token}\r\nContent-Length: 100\r\n\r\n{{\"started\"".encode())  # a partial body
    t0 = time.monotonic()
    assert call(server, "GET", "/model/meta.json")[0] == 200  # another client, served meanwhile
    line.settimeout(40)
    assert line.recv(1024) == b""                             # dropped ...
    body.settimeout(40)
    assert body.recv(1024).startswith(b"HTTP/1.0 408")        # ... or told it timed out
    line.close()
    body.close()
    assert time.monotonic() - t0 < 30 and SOCKET_TIMEOUT < 30  # ... within 30 s


def test_a_deleted_run_directory_is_answered(run_dir, tmp_path):
    folder = tmp_path / "gone"
    shutil.copytree(run_dir, folder)
    srv = serving(folder)
    try:
        shutil.rmtree(folder)
        status, text = call(srv, "GET", "/model/decoder.onnx")
        assert status == 404 and b"restart" in text
    finally:
        srv.shutdown()
        srv.server_close()


def test_port_and_exposed_host(capsys):
    with pytest.raises(SystemExit):
        cli.main(["serve", "x", "--port", "99999"])
    assert "not a TCP port" in capsys.readouterr().err


@pytest.mark.browser
def test_a_page_on_another_origin_cannot_write_the_log(server, tmp_path):
    """Playwright: a page served by a second local server POSTs to artcg serve; nothing is logged."""
    if shutil.which("node") is None or not os.path.isfile("/usr/bin/chromium") or \
            not os.path.isdir(os.path.join(ROOT, "web", "node_modules", "playwright-core")):
        pytest.skip("browser test needs node, web/node_modules and /usr/bin/chromium; bash .ci/extras installs them")
    from functools import partial
    from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer

    site = tmp_path / "evil"
    site.mkdir()
    (site / "index.html").write_text("<!doctype html><title>another site</title>")
    evil = ThreadingHTTPServer(("127.0.0.1", 0), partial(SimpleHTTPRequestHandler, directory=str(site)))
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    before = log_size(server)
    try:
        target = f"http://127.0.0.1:{server.server_address[1]}/log"
        res = subprocess.run(["node", os.path.join(ROOT, "tests", "browser", "cross_origin.mjs"),
                              f"http://localhost:{evil.server_address[1]}/", target, str(tmp_path / "out.json")],
                             capture_output=True, text=True, timeout=120)
    finally:
        evil.shutdown()
        evil.server_close()
    assert res.returncode == 0, res.stderr[-2000:]
    attempts = json.loads((tmp_path / "out.json").read_text())["attempts"]
    assert len(attempts) == 3
    assert attempts[0]["type"] == "opaque"            # no-cors: the page learns nothing ...
    assert all("error" in a for a in attempts[1:])     # cors: the browser blocks it (no grant from the server)
    assert log_size(server) == before                  # ... and nothing reached the log


BIG = "9" * 400  # converts to no float: math.isfinite and float() raise OverflowError


@pytest.mark.parametrize("field, value, named", [
    ("seconds", BIG, "seconds"),
    ("seconds", "-" + BIG, "seconds"),
    ("latent", f"[{BIG}, 0]", "latent[0]"),
    ("latent", "[0, 1e400]", "latent[1]"),
    ("latent", "[0, -1e400]", "latent[1]"),
    ("latent", f"[0, {2 ** 60}]", "latent[1]"),
    ("cursor_path", f"[[0, 0], [3, {BIG}]]", "cursor_path[1][1]"),
    ("pixel", f"[{BIG}, 4]", "pixel[0]"),
    ("target_latent", f"[0, {BIG}]", "target_latent[1]"),
    ("target_pixel", f"[1e400, 4]", "target_pixel[0]"),
    ("trial", BIG, "trial"),
])
def test_numbers_beyond_a_float_get_400_naming_the_field(server, field, value, named):
    """400-digit integers (OverflowError on float conversion), inf from 1e400 and integers past 2**53, in any
    numeric field of a post, are refused with 400 and a message naming the field; nothing is appended."""
    ok = own_headers(server)
    post = json.loads(selection())
    post[field] = "@@"
    body = json.dumps(post).replace('"@@"', value).encode()
    before = log_size(server)
    status, text = call(server, "POST", "/log", body, ok)
    print(field, value[:20], status, text[:120])
    assert status == 400, (field, value[:40], status, text)
    assert named.encode() in text, text
    assert log_size(server) == before


def raw_post(srv, lengths, body, extra=b""):
    """POST /log with exactly these Content-Length header values (bytes, as sent); (status, body)."""
    port = srv.server_address[1]
    token = own_headers(srv)["X-Artcg-Token"].encode()
    head = (b"POST /log HTTP/1.1\r\nHost: 127.0.0.1:%d\r\nContent-Type: application/json\r\nX-Artcg-Token: %s\r\n"
            % (port, token)) + b"".join(b"Content-Length:" + v + b"\r\n" for v in lengths) + extra + b"\r\n"
    with socket.create_connection(srv.server_address[:2], timeout=30) as s:
        s.sendall(head + body)
        res = http.client.HTTPResponse(s)
        res.begin()
        return res.status, res.read()


def test_content_length_is_one_plain_decimal_or_400(server):
    """RFC 9112 6.3: two Content-Length headers (equal or not), or one that is not a plain decimal (+5, 5,5,
    -5, 0x5, 1_0, 5.0), is a framing error: 400 and nothing appended. Whitespace around the value is OWS,
    not part of it (RFC 9110 5.5), and a missing Content-Length is still 411."""
    body = selection()
    n = str(len(body)).encode()
    before = log_size(server)
    bad = [[b" " + n, b" " + n], [b" " + n, b" 3"], [b" 3", b" " + n], [b" " + n + b", " + n], [b" +" + n],
           [b" -5"], [b" -0"], [b" 0x" + n], [b" " + n[:1] + b"_" + n[1:]], [b" " + n + b".0"], [b" " + n + b" 5"],
           [b""]]
    for lengths in bad:
        status, text = raw_post(server, lengths, body)
        print(lengths, status, text[:80])
        assert status == 400 and b"Content-Length" in text, (lengths, status, text)
    status, text = raw_post(server, [b" " + n], body, b"Transfer-Encoding: chunked\r\n")  # request smuggling
    print("Transfer-Encoding + Content-Length", status, text[:80])
    assert status == 400, text
    assert log_size(server) == before
    assert raw_post(server, [], body)[0] == 411
    assert raw_post(server, [b" \t" + n + b" \t"], body)[0] == 200  # OWS around one decimal: the page's own post
    assert log_size(server) > before
