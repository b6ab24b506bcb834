"""The workbench's guard: who may talk to it, which requests may change state, which paths it serves.

- Loopback by default. Listening on another address needs a token; then every request must carry
  it (the ``X-H4lo-Token`` header, or the cookie set when a page is opened with ``?token=``).
- Every state-changing request (POST, PUT, PATCH, DELETE) needs the page's token in the
  ``X-H4lo-Token`` header and an ``Origin`` equal to the server's own: another site's page can
  neither read the token nor forge the origin (cross-site request forgery, DNS rebinding).
- Tokens are compared in constant time (``hmac.compare_digest``).
- Paths from a request are confined to the workspace: no ``..``, no absolute path, no symlink
  out of it.
"""
from __future__ import annotations

import hmac
import ipaddress
import json
from http.cookies import SimpleCookie
from pathlib import Path
from urllib.parse import parse_qs

from h4lo.errors import H4loError

TOKEN_HEADER = "x-h4lo-token"
TOKEN_COOKIE = "h4lo_token"
UNSAFE_METHODS = {"POST", "PUT", "PATCH", "DELETE"}
CSP = ("default-src 'self'; img-src 'self' data: blob:; style-src 'self' 'unsafe-inline'; "
       "script-src 'self'; connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'")


def is_loopback(host: str) -> bool:
    """Whether ``host`` (an address or ``localhost``) is on the loopback interface."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:8080`` for IPv6) into its parts; H4loError when malformed."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise H4loError(f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    return host.strip("[]"), int(port)


def allowed_hosts(host: str, port: int) -> set[str] | None:
    """The Host headers a server listening on ``host:port`` answers (DNS-rebinding defence);
    None (any) for a wildcard address."""
    if host in ("0.0.0.0", "::"):
        return None
    shown = f"[{host}]" if ":" in host else host
    local = {f"127.0.0.1:{port}", f"localhost:{port}", f"[::1]:{port}"} if is_loopback(host) else set()
    return {f"{shown}:{port}"} | local


def same_token(given: str | None, token: str) -> bool:
    """Constant-time comparison of a presented token with the server's."""
    return given is not None and hmac.compare_digest(given.encode(), token.encode())


def confine(root: Path, rel: str) -> Path:
    """``root / rel`` resolved, when it stays inside ``root``; H4loError otherwise."""
    if not rel or "\x00" in rel or rel.startswith(("/", "\\")) or ".." in Path(rel).parts:
        raise H4loError(f"{rel!r}: not a path inside the workspace")
    root = root.resolve()
    path = (root / rel).resolve()
    if path != root and not path.is_relative_to(root):
        raise H4loError(f"{rel!r}: leads out of the workspace")
    return path


class Guard:
    """ASGI middleware applying the rules above to every HTTP request."""

    def __init__(self, app, *, page_token: str, require_token: bool, hosts: set[str] | None):
        self.app = app
        self.page_token = page_token      # what the page sends back on state-changing requests
        self.require_token = require_token  # every request needs it (not listening on loopback)
        self.hosts = hosts                # allowed Host headers (None: any)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
        host = headers.get("host", "")
        if self.hosts is not None and host not in self.hosts:
            return await _deny(send, 403, f"host {host!r} is not this workbench's")
        given = headers.get(TOKEN_HEADER)
        set_cookie = None
        if self.require_token:
            query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [None])[0]
            cookie = SimpleCookie(headers.get("cookie", "")).get(TOKEN_COOKIE)
            presented = given or query or (cookie.value if cookie else None)
            if not same_token(presented, self.page_token):
                return await _deny(send, 401, "a token is needed (open the link the server printed)")
            if query is not None:
                set_cookie = f"{TOKEN_COOKIE}={self.page_token}; Path=/; HttpOnly; SameSite=Strict"
        if scope["method"] in UNSAFE_METHODS:
            if not same_token(given, self.page_token):
                return await _deny(send, 401, f"a state-changing request needs the page's {TOKEN_HEADER} header")
            if headers.get("origin") != f"http://{host}":
                return await _deny(send, 403, "a state-changing request needs this workbench's Origin")

        async def send_with_headers(message):
            if message["type"] == "http.response.start":
                extra = [(b"content-security-policy", CSP.encode()), (b"x-content-type-options", b"nosniff"),
                         (b"referrer-policy", b"no-referrer"), (b"x-frame-options", b"DENY")]
                if set_cookie:
                    extra.append((b"set-cookie", set_cookie.encode()))
                message = {**message, "headers": list(message.get("headers", [])) + extra}
            await send(message)

        return await self.app(scope, receive, send_with_headers)


async def _deny(send, status: int, message: str) -> None:
    body = json.dumps({"error": message}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
    await send({"type": "http.response.body", "body": body})
