"""The gateway listener: TCP and UDP on one port, with limits no gateway can get round.

Each source address may send ``max_rate`` lines/s and all sources together ``max_total_rate``
(token buckets, bursts of twice that); at most ``max_connections`` TCP connections are open at once
and each is closed after ``idle_timeout_s`` without a byte; lines over ``max_line`` bytes are
refused. Every refusal is counted: refusals are summed per kind over ``report_every_s`` and handed
on as one ``(kind, count, detail)``, so a flood costs a few rows of ``raw/events.csv``, not one per
line. With a token, a line must be a JSON object carrying it (compared in constant time); the
token is removed before the line is handed on, so it never reaches ``raw/``.
"""

from __future__ import annotations

import hmac
import json
import socket
import socketserver
import threading
import time
from collections import Counter
from typing import Callable

from h4lo.errors import H4loError
from h4lo.record.gateway import TAG_TCP, TAG_UDP, is_loopback

LARGEST_DATAGRAM = 65536  # a UDP payload is at most 65,507 bytes over IPv4: no datagram is cut


class RateLimiter:
    """Token bucket: ``rate`` lines/s with bursts of ``burst``."""

    def __init__(self, rate: float, burst: float):
        self.rate, self.burst = rate, burst
        self.level, self.last = burst, time.monotonic()
        self.lock = threading.Lock()

    def allow(self) -> bool:
        with self.lock:
            now = time.monotonic()
            self.level = min(self.burst, self.level + (now - self.last) * self.rate)
            self.last = now
            if self.level >= 1:
                self.level -= 1
                return True
            return False

    def idle(self) -> bool:
        """Whether the bucket has refilled: it then behaves exactly like a new one."""
        with self.lock:
            return self.level + (time.monotonic() - self.last) * self.rate >= self.burst


class Refusals:
    """Refused lines summed by kind and source until :meth:`take`."""

    def __init__(self) -> None:
        self._by_kind: dict[str, Counter] = {}
        self._lock = threading.Lock()

    def add(self, kind: str, source: str) -> None:
        with self._lock:
            self._by_kind.setdefault(kind, Counter())[source] += 1

    def take(self, reasons: dict[str, str]) -> list[tuple[str, int, str]]:
        """``(kind, count, detail)`` of everything refused since the last call."""
        with self._lock:
            taken, self._by_kind = self._by_kind, {}
        out = []
        for kind, sources in taken.items():
            count = sum(sources.values())
            top, most = sources.most_common(1)[0]
            out.append((kind, count, f"{count} line(s) from {len(sources)} source(s), most from {top} ({most}): "
                                     f"{reasons[kind]}"))
        return out


class GatewayListener:
    """TCP and UDP listener on ``host:port`` for gateway lines (bound on construction, served
    from :meth:`start`).

    ``on_line(data, tag)`` receives each accepted line with its newline (``TAG_TCP``/``TAG_UDP``);
    ``on_problem(kind, count, detail)`` the refusals, summed (kinds ``oversized``, ``flood``,
    ``token``, ``busy``). A host other than loopback needs ``token``.
    """

    def __init__(self, host: str, port: int, on_line: Callable[[bytes, int], None],
                 on_problem: Callable[[str, int, str], None], token: str | None = None,
                 max_line: int = 1024, max_rate: float = 200.0, max_total_rate: float = 2000.0,
                 max_connections: int = 64, idle_timeout_s: float = 60.0, report_every_s: float = 1.0):
        if not is_loopback(host) and not token:
            raise H4loError(f"--rss-listen {host}:{port}: binding beyond loopback needs --rss-token")
        self.on_line, self.on_problem = on_line, on_problem
        self.token = token.encode() if token else None
        self.max_line, self.max_rate, self.max_connections = max_line, max_rate, max_connections
        self.report_every_s = report_every_s
        self.counts = {"accepted": 0, "oversized": 0, "flood": 0, "token": 0, "busy": 0}
        self.reasons = {"oversized": f"over {max_line} bytes", "token": "without the right token",
                        "flood": f"over {max_rate:g} lines/s from one source or {max_total_rate:g} from all",
                        "busy": f"over {max_connections} open connections"}
        self._limiters: dict[str, RateLimiter] = {}
        self._total = RateLimiter(max_total_rate, 2 * max_total_rate)
        self._refusals = Refusals()
        self._open: set = set()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self.tcp, self.udp = self._bind(host, port, idle_timeout_s)
        self.address = self.tcp.server_address[:2]

    def _bind(self, host: str, port: int, idle_timeout_s: float):
        listener = self

        class Tcp(socketserver.StreamRequestHandler):
            timeout = idle_timeout_s  # a connection silent this long is closed

            def handle(self):
                try:
                    self._lines(self.client_address[0])
                except OSError:  # timed out or reset: the connection ends, the lines so far are kept
                    return

            def _lines(self, source: str) -> None:
                while True:
                    line = self.rfile.readline(listener.max_line + 1)
                    if not line:
                        return
                    if len(line) > listener.max_line and not line.endswith(b"\n"):
                        listener.refuse("oversized", source)
                        while line and not line.endswith(b"\n"):  # skip the rest of that line
                            line = self.rfile.readline(listener.max_line + 1)
                        continue
                    listener.offer(line.rstrip(b"\r\n"), TAG_TCP, source)

        class Udp(socketserver.BaseRequestHandler):
            def handle(self):
                data, source = self.request[0], self.client_address[0]
                for line in data.splitlines():
                    if len(line) > listener.max_line:
                        listener.refuse("oversized", source)
                    else:
                        listener.offer(line, TAG_UDP, source)

        family = socket.AF_INET6 if ":" in host else socket.AF_INET

        class TcpServer(socketserver.ThreadingTCPServer):
            address_family, allow_reuse_address, daemon_threads = family, True, True
            request_queue_size = socket.SOMAXCONN  # a burst of connecting gateways waits, not refused

            def verify_request(self, request, client_address):
                return listener._admit(request, client_address[0])

            def shutdown_request(self, request):
                with listener._lock:
                    listener._open.discard(request)
                super().shutdown_request(request)

        class UdpServer(socketserver.UDPServer):
            address_family, allow_reuse_address = family, True
            max_packet_size = LARGEST_DATAGRAM

        try:
            tcp = TcpServer((host, port), Tcp)
        except OSError as exc:
            raise H4loError(f"--rss-listen {host}:{port}: cannot listen ({exc.strerror})") from None
        try:
            udp = UdpServer((host, tcp.server_address[1]), Udp)
        except OSError as exc:
            tcp.server_close()
            raise H4loError(f"--rss-listen {host}:{port}: cannot listen on UDP ({exc.strerror})") from None
        return tcp, udp

    # -- what happens to a line ------------------------------------------------------------------
    @property
    def connections(self) -> int:
        """TCP connections open now."""
        with self._lock:
            return len(self._open)

    def _admit(self, request, source: str) -> bool:
        with self._lock:
            if len(self._open) < self.max_connections:
                self._open.add(request)
                return True
        self.refuse("busy", source)
        return False

    def refuse(self, kind: str, source: str) -> None:
        """Count one refused line (or connection) of ``kind`` from ``source``."""
        with self._lock:
            self.counts[kind] += 1
        self._refusals.add(kind, source)

    def offer(self, line: bytes, tag: int, source: str) -> None:
        """One line (without its newline) from ``source``: accepted and handed on, or refused."""
        if not line.strip():
            return
        with self._lock:
            limiter = self._limiters.get(source)
            if limiter is None:
                limiter = self._limiters[source] = RateLimiter(self.max_rate, 2 * self.max_rate)
        if not limiter.allow() or not self._total.allow():
            self.refuse("flood", source)
            return
        if self.token is not None:
            line = self._without_token(line)
            if line is None:
                self.refuse("token", source)
                return
        with self._lock:
            self.counts["accepted"] += 1
        self.on_line(line + b"\n", tag)

    def _without_token(self, line: bytes) -> bytes | None:
        """The line without its token when it carries the right one, else None."""
        try:
            obj = json.loads(line)
        except (ValueError, RecursionError):  # malformed JSON or bytes: no token can be read
            return None
        given = obj.get("token") if isinstance(obj, dict) else None
        if not isinstance(given, str) or not hmac.compare_digest(given.encode("utf-8", "surrogatepass"), self.token):
            return None
        del obj["token"]
        return json.dumps(obj, ensure_ascii=False).encode("utf-8", "surrogatepass")

    def sources(self) -> list[str]:
        """Source addresses with a rate limiter (those heard recently)."""
        with self._lock:
            return list(self._limiters)

    def report(self) -> None:
        """Hand on the refusals summed so far and forget sources whose bucket has refilled."""
        for kind, count, detail in self._refusals.take(self.reasons):
            self.on_problem(kind, count, detail)
        with self._lock:
            for source in [s for s, limiter in self._limiters.items() if limiter.idle()]:
                del self._limiters[source]

    def _reporter(self) -> None:
        while not self._stop.wait(self.report_every_s):
            self.report()

    # -- running -----------------------------------------------------------------------------------
    def start(self) -> "GatewayListener":
        self._threads = [threading.Thread(target=s.serve_forever, kwargs={"poll_interval": 0.1}, daemon=True)
                         for s in (self.tcp, self.udp)] + [threading.Thread(target=self._reporter, daemon=True)]
        for thread in self._threads:
            thread.start()
        return self

    def close(self, drain_s: float = 2.0) -> None:
        """Stop serving (when started), end the open connections (waiting up to ``drain_s`` for
        their handlers), close the sockets and report the last refusals."""
        self._stop.set()
        for server in (self.tcp, self.udp):
            if self._threads:
                server.shutdown()
            server.server_close()
        with self._lock:
            open_now = list(self._open)
        for request in open_now:
            try:
                request.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        deadline = time.monotonic() + drain_s
        while self.connections and time.monotonic() < deadline:
            time.sleep(0.01)
        for thread in self._threads:
            thread.join(timeout=5)
        self._threads = []
        self.report()
