"""The recorder's read-only live status page (stdlib http.server; no external assets).

``GET /`` the page, ``/status.js`` its script, ``/api/status`` the recorder snapshot as JSON,
``/api/occupancy.png`` the occupancy preview. Any other method is refused with 405.
"""

from __future__ import annotations

import json
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources

from h4lo.errors import H4loError
from h4lo.record.gateway import is_loopback, parse_listen

STATIC = {"/": ("status.html", "text/html; charset=utf-8"), "/status.js": ("status.js", "text/javascript; charset=utf-8")}


def _static(name: str) -> bytes:
    return resources.files("h4lo.record").joinpath(name).read_bytes()


class StatusServer:
    """Serves ``recorder.snapshot()`` and ``recorder.preview.png()`` on ``host:port``: bound on
    construction (so a port in use is refused before anything is recorded), served from
    :meth:`start`."""

    IDLE_TIMEOUT_S = 30.0  # a connection silent this long is closed

    def __init__(self, listen: str, allow_remote: bool = False):
        host, port = parse_listen(listen)
        if not is_loopback(host) and not allow_remote:
            raise H4loError(f"--serve {listen}: the status page binds to 127.0.0.1 unless --serve-remote is given")
        pages = {path: (_static(name), kind) for path, (name, kind) in STATIC.items()}
        status = self
        self.recorder = None

        class Handler(BaseHTTPRequestHandler):
            timeout = self.IDLE_TIMEOUT_S

            def log_message(self, *args):  # keep the terminal for the recorder's own line
                pass

            def _send(self, code: int, body: bytes, kind: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", kind)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                self.end_headers()
                if self.command != "HEAD":
                    self.wfile.write(body)

            def do_GET(self):
                path = self.path.split("?", 1)[0]
                if path in pages:
                    self._send(200, *pages[path])
                elif path == "/api/status":
                    self._send(200, json.dumps(status.recorder.snapshot()).encode(), "application/json")
                elif path == "/api/occupancy.png":
                    self._send(200, status.recorder.preview.png(), "image/png")
                else:
                    self._send(404, b"not found\n", "text/plain")

            do_HEAD = do_GET

            def _refuse(self):
                self._send(405, b"read-only\n", "text/plain")

            do_POST = do_PUT = do_DELETE = do_PATCH = _refuse

        class Server(ThreadingHTTPServer):
            daemon_threads = True
            allow_reuse_address = True

        try:
            self.server = Server((host, port), Handler)
        except OSError as exc:
            raise H4loError(f"--serve {listen}: cannot listen ({exc.strerror})") from None
        self.url = f"http://{host}:{self.server.server_address[1]}/"
        self._thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)

    def start(self, recorder) -> "StatusServer":
        """Serve ``recorder``'s status."""
        self.recorder = recorder
        self._thread.start()
        return self

    def close(self) -> None:
        if self._thread.is_alive():
            self.server.shutdown()
        self.server.server_close()
