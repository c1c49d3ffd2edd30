"""The live view: a small standard-library HTTP server with three routes.

* ``/``            an HTML page: the annotated stream and live numbers (polled from ``/stats``);
* ``/stream.mjpg`` the annotated frames as MJPEG (``multipart/x-mixed-replace``);
* ``/stats``       the current numbers as JSON.

Anything else is a 404 (the path must be exactly one of the routes; a query
string is ignored), methods other than GET and HEAD are refused, and when the
server listens on a loopback address only loopback ``Host`` names are served
(no DNS rebinding from a web page).  It binds to 127.0.0.1 unless told otherwise.
A client has 10 s for its request line and headers in all (and may stay
silent at most 10 s at a time); then the connection is closed.
"""

from __future__ import annotations

import http.server
import io
import ipaddress
import json
import socket
import threading
import time

__all__ = ["LiveServer", "parse_serve"]

BOUNDARY = "textlocframe"

PAGE = """<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>textloc live</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>
body{font:15px system-ui,sans-serif;margin:16px;background:#111;color:#eee}
h1{font-size:18px;margin:0 0 10px}
#wrap{display:flex;gap:16px;flex-wrap:wrap;align-items:flex-start}
#view{max-width:100%;background:#000;border:1px solid #333;min-width:320px;min-height:240px}
table{border-collapse:collapse}td{padding:3px 10px;border-bottom:1px solid #333}
td.v{text-align:right;font-variant-numeric:tabular-nums;min-width:5em}
#status{color:#8c8}#status.off{color:#e66}
</style></head>
<body><h1>textloc live &mdash; <span id="source"></span> <span id="status">connecting</span></h1>
<div id="wrap"><img id="view" src="/stream.mjpg" alt="annotated stream">
<table>
<tr><td>frames/s</td><td class="v" id="fps">-</td></tr>
<tr><td>latency (ms)</td><td class="v" id="latency_ms">-</td></tr>
<tr><td>detect (ms)</td><td class="v" id="detect_ms">-</td></tr>
<tr><td>regions</td><td class="v" id="regions">-</td></tr>
<tr><td>tracks</td><td class="v" id="tracks">-</td></tr>
<tr><td>frame</td><td class="v" id="frame">-</td></tr>
<tr><td>processed</td><td class="v" id="processed">-</td></tr>
<tr><td>dropped</td><td class="v" id="dropped">-</td></tr>
</table>
<table id="texts"><tr><td colspan="2">read (textloc demo --read)</td></tr></table></div>
<script>
const keys = ["fps", "latency_ms", "detect_ms", "regions", "tracks", "frame", "processed", "dropped"];
const st = document.getElementById("status");
function show(v) { return typeof v === "number" && !Number.isInteger(v) ? v.toFixed(1) : String(v); }
async function tick() {
  try {
    const r = await fetch("/stats", {cache: "no-store"});
    const s = await r.json();
    for (const k of keys) if (k in s) document.getElementById(k).textContent = show(s[k]);
    document.getElementById("source").textContent = s.source || "";
    const t = document.getElementById("texts");
    while (t.rows.length > 1) t.deleteRow(1);
    for (const [id, text] of Object.entries(s.texts || {})) {
      const row = t.insertRow(); row.insertCell().textContent = "#" + id; row.insertCell().textContent = text;
    }
    st.textContent = s.running ? "live" : "ended"; st.className = s.running ? "" : "off";
  } catch (e) { st.textContent = "disconnected"; st.className = "off"; }
  setTimeout(tick, 250);
}
tick();
</script></body></html>
"""

_LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1", "[::1]"}


def parse_serve(text: str) -> "tuple[str, int]":
    """``[HOST:]PORT`` -> ``(host, port)``; the host defaults to 127.0.0.1.

    Examples
    --------
    >>> parse_serve("8000"), parse_serve("0.0.0.0:8000"), parse_serve("[::1]:0")
    (('127.0.0.1', 8000), ('0.0.0.0', 8000), ('::1', 0))
    """
    host, sep, port = str(text).rpartition(":")
    if not sep:
        host = "127.0.0.1"
    host = host.strip("[]") or "127.0.0.1"
    if not port.isdigit() or not 0 <= int(port) <= 65535:
        raise ValueError(f"--serve must be [HOST:]PORT with PORT in 0..65535, got {text!r}")
    return host, int(port)


def _is_loopback(host: str) -> bool:
    if host in _LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class _HTTPServer(http.server.ThreadingHTTPServer):
    daemon_threads = True
    block_on_close = False
    live: "LiveServer"


class _DeadlineReader(io.RawIOBase):
    """The connection's bytes, each read waiting at most until the handler's ``_deadline`` (if set)."""

    def __init__(self, sock, handler):
        self._sock, self._handler = sock, handler

    def readable(self):
        return True

    def readinto(self, buf):
        deadline = self._handler._deadline
        if deadline is not None:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"request line and headers not complete within {self._handler.header_timeout} s")
            self._sock.settimeout(min(left, self._handler.timeout))
        return self._sock.recv_into(buf)


class _Handler(http.server.BaseHTTPRequestHandler):
    server_version = "textloc-live"
    timeout = 10  # seconds a client may stay silent while sending its request
    # seconds for the whole request line and headers: the timeout above restarts with every byte, so a
    # client sending one byte every 5 s held a connection (and a thread) open forever
    header_timeout = 10.0

    def setup(self):
        super().setup()
        self._deadline = None
        self.rfile.close()  # (the socket closes only once every file made from it is closed)
        self.rfile = io.BufferedReader(_DeadlineReader(self.connection, self))

    def handle_one_request(self):
        self._deadline = time.monotonic() + self.header_timeout
        super().handle_one_request()  # (a TimeoutError there ends the connection, no reply)

    def parse_request(self):
        ok = super().parse_request()  # reads the headers
        self._deadline = None
        self.connection.settimeout(self.timeout)
        return ok

    def version_string(self):
        return self.server_version

    def log_message(self, format, *args):  # quiet: the demo prints its own numbers
        pass

    def _host_ok(self) -> bool:
        live = self.server.live
        if not live.loopback_only:
            return True
        host = (self.headers.get("Host") or "").strip()
        if host.startswith("["):
            name = host[: host.find("]") + 1] if "]" in host else host
        else:
            name = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
        return name.lower() in _LOOPBACK_NAMES or _is_loopback(name.strip("[]"))

    def _send(self, code, body: bytes, ctype: str, head: bool):
        self.send_response(code)
        self.send_header("Content-Type", ctype)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.send_header("X-Content-Type-Options", "nosniff")
        self.end_headers()
        if not head:
            self.wfile.write(body)

    def _route(self, head: bool):
        # the request target as sent (http.server rewrites a leading "//" in self.path)
        parts = self.requestline.split()
        raw = parts[1] if len(parts) >= 2 else ""
        path = raw.split("?", 1)[0] if raw.startswith("/") else None
        if path not in ("/", "/stats", "/stream.mjpg"):
            return self._send(404, b"not found\n", "text/plain; charset=utf-8", head)
        if not self._host_ok():
            return self._send(403, b"forbidden host\n", "text/plain; charset=utf-8", head)
        if path == "/":
            return self._send(200, PAGE.encode(), "text/html; charset=utf-8", head)
        if path == "/stats":
            body = json.dumps(self.server.live.stats()).encode()
            return self._send(200, body, "application/json", head)
        return self._stream(head)

    def do_GET(self):
        self._route(head=False)

    def do_HEAD(self):
        self._route(head=True)

    def _stream(self, head: bool):
        live = self.server.live
        self.send_response(200)
        self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={BOUNDARY}")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        if head:
            return
        self.close_connection = True
        seq = 0  # the first frame is the next one published (or the current one, if any)
        with live._cond:
            live._viewers += 1
        try:
            while True:
                with live._cond:
                    live._cond.wait_for(lambda: live._closed or live._seq != seq, timeout=1.0)
                    if live._closed:
                        return
                    if live._seq == seq:
                        continue
                    seq, jpeg = live._seq, live._jpeg
                self.wfile.write(b"--" + BOUNDARY.encode() + b"\r\nContent-Type: image/jpeg\r\nContent-Length: "
                                 + str(len(jpeg)).encode() + b"\r\n\r\n" + jpeg + b"\r\n")
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, ConnectionAbortedError, socket.timeout, OSError):
            return  # the viewer went away
        finally:
            with live._cond:
                live._viewers -= 1
                live._cond.notify_all()


class LiveServer:
    """Serve the live page, the MJPEG stream and the numbers, in background threads.

    Parameters
    ----------
    host : str
        Address to bind (default 127.0.0.1, loopback only).
    port : int
        Port (0 = any free port; see :attr:`url`).

    Examples
    --------
    >>> srv = LiveServer(port=0).start()
    >>> srv.url.startswith("http://127.0.0.1:")
    True
    >>> srv.close()
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 0):
        family = socket.AF_INET6 if ":" in host else socket.AF_INET

        class Server(_HTTPServer):
            address_family = family

        self._httpd = Server((host, port), _Handler)
        self._httpd.live = self
        self.loopback_only = _is_loopback(host)
        self._cond = threading.Condition()
        self._seq = 0
        self._jpeg = b""
        self._stats = {"running": True}
        self._viewers = 0
        self._closed = False
        self._thread = threading.Thread(target=self._httpd.serve_forever, kwargs={"poll_interval": 0.1},
                                        name="textloc-http", daemon=True)

    @property
    def url(self) -> str:
        host, port = self._httpd.server_address[:2]
        shown = f"[{host}]" if ":" in host else host
        return f"http://{shown}:{port}/"

    @property
    def viewers(self) -> int:
        """MJPEG clients connected now."""
        return self._viewers

    def start(self) -> "LiveServer":
        self._thread.start()
        return self

    def publish_frame(self, jpeg: bytes):
        """Make ``jpeg`` the current frame of every stream."""
        with self._cond:
            self._jpeg = bytes(jpeg)
            self._seq += 1
            self._cond.notify_all()

    def publish_stats(self, stats: dict):
        """Replace the numbers served by ``/stats`` (a JSON-ready dict)."""
        self._stats = dict(stats)

    def stats(self) -> dict:
        out = dict(self._stats)
        out["viewers"] = self._viewers
        out["server_time"] = round(time.time(), 3)
        return out

    def close(self):
        """Stop serving and end the streams (idempotent)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._cond.notify_all()
        if self._thread.is_alive():
            self._httpd.shutdown()
        self._httpd.server_close()
        self._thread.join(2.0)
