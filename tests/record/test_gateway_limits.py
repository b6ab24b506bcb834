"""The gateway listener under hostile or careless gateways (issue 14, items 2, 5, 6 and 8): names
that cannot be written, bursts of connections, floods from many addresses, idle sockets, tokens."""

import json
import socket
import threading
import time

import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.record import gateway
from h4lo.record.listener import GatewayListener
from h4lo.record.recorder import Recorder, RecorderConfig
from h4lo.record.replay import repair_session
from h4lo.record.writer import RawLog
from h4lo.session import Session


def line(ap="ap1", rssi=-60.0, **extra) -> bytes:
    return (json.dumps({"t": 1.0, "ap": ap, "tag": "helmet", "rssi": rssi, **extra}) + "\n").encode()


def wait_for(condition, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.01)
    return condition()


class Collected:
    """What a listener handed on: accepted lines and (kind, count, detail) refusals."""

    def __init__(self):
        self.lines, self.problems = [], []

    def refused(self, kind=None):
        return sum(c for k, c, _ in self.problems if kind in (None, k))


@pytest.fixture
def listen():
    made = []

    def make(**options):
        got = Collected()
        listener = GatewayListener("127.0.0.1", 0, lambda d, t: got.lines.append(d),
                                   lambda k, c, d: got.problems.append((k, c, d)), **options).start()
        made.append(listener)
        return listener, got

    yield make
    for listener in made:
        listener.close()


LONE_SURROGATES = [b'{"ap": "\\ud83d", "tag": "t", "rssi": -50}', b'{"ap": "a", "tag": "\xed\xa0\x80", "rssi": -50}',
                   b'{"ap": "cut \xf0\x9f", "tag": "t", "rssi": -50}', b'{"ap": "a\\u0000b", "tag": "t", "rssi": -50}']


@pytest.mark.parametrize("text", LONE_SURROGATES)
def test_names_that_cannot_be_written_as_utf8_are_bad_lines(text):
    reason = gateway.parse_line(text)
    assert isinstance(reason, str) and "\n" not in reason


def test_a_lone_surrogate_never_stops_the_recording_or_the_repair(tmp_path):
    recorder = Recorder(RecorderConfig(out=tmp_path / "s", rss_listen="127.0.0.1:0")).start()
    try:
        with socket.create_connection(recorder.listener.address) as tcp:
            tcp.sendall(line("before") + b"\n".join(LONE_SURROGATES) + b"\n" + line("after"))
        assert wait_for(lambda: recorder.listener.counts["accepted"] == 2 + len(LONE_SURROGATES))
    finally:
        messages = recorder.stop()
    session = Session.open(tmp_path / "s")
    assert session.read_table("rss")["ap"].tolist() == ["before", "after"], messages
    assert list(session.read_table("drops")["kind"]).count("bad_line") == len(LONE_SURROGATES)
    assert repair_session(session) and session.read_table("rss")["ap"].tolist() == ["before", "after"]


def test_repair_survives_a_surrogate_recorded_by_an_older_recorder(tmp_path):
    session = Session.create(tmp_path / "s", "s")
    log = RawLog(session.path / "raw", "rss")
    for i, data in enumerate([line("a"), b'{"ap": "\xed\xa0\x80", "tag": "t", "rssi": -50}\n', line("b")]):
        log.append(data, float(i), gateway.TAG_TCP)
    log.close()
    session.update_manifest(streams={"rss": {"kind": "table", "file": "streams/rss.csv", "clock": "session",
                                             "raw": log.files, "decoder": "gateway-jsonl"}})
    result = CliRunner().invoke(main, ["check", "--repair", str(session.path)])
    assert result.exit_code == 0, result.output
    assert Session.open(session.path).read_table("rss")["ap"].tolist() == ["a", "b"]


def test_a_burst_of_connections_beside_idle_ones_loses_no_line(listen):
    listener, got = listen()
    idle = [socket.create_connection(listener.address) for _ in range(20)]
    errors = []

    def gateway_once(i):  # an embedded gateway: short connect timeout, one line, no retry
        try:
            with socket.create_connection(listener.address, timeout=0.5) as tcp:
                tcp.sendall(line(f"a{i}"))
        except OSError as exc:
            errors.append(exc)

    threads = [threading.Thread(target=gateway_once, args=(i,)) for i in range(50)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    try:
        assert wait_for(lambda: len(got.lines) + got.refused() >= 50)
        assert not errors and len(got.lines) == 50
    finally:
        for s in idle:
            s.close()


def test_connections_beyond_the_limit_are_refused_and_counted(listen):
    listener, got = listen(max_connections=4)
    held = [socket.create_connection(listener.address) for _ in range(4)]
    assert wait_for(lambda: listener.connections == 4)
    extra = socket.create_connection(listener.address, timeout=2)
    assert extra.recv(1) == b""  # closed by the listener
    extra.close()
    assert wait_for(lambda: got.refused("busy") == 1), got.problems
    for s in held:
        s.close()


def test_idle_connections_are_closed_after_the_timeout(listen):
    listener, _ = listen(idle_timeout_s=0.3)
    tcp = socket.create_connection(listener.address, timeout=5)
    started = time.monotonic()
    assert tcp.recv(1) == b""
    assert 0.2 < time.monotonic() - started < 3
    tcp.close()
    assert wait_for(lambda: listener.connections == 0)


def test_udp_datagrams_up_to_the_largest_size_are_read_whole(listen):
    listener, got = listen()
    lines = [line(f"ap{i:03d}", extra="x" * 150) for i in range(280)]  # 63 kB in one datagram
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 17)
    udp.sendto(b"".join(lines), listener.address)
    assert sum(map(len, lines)) > 60_000
    assert wait_for(lambda: len(got.lines) == 280), len(got.lines)
    assert got.lines == lines and got.refused() == 0


def test_refusals_are_summed_not_written_one_row_each(listen):
    listener, got = listen(max_rate=50)
    started = time.monotonic()
    with socket.create_connection(listener.address) as tcp:
        tcp.sendall(b"".join(line(f"f{i}") for i in range(3000)))
    assert wait_for(lambda: listener.counts["accepted"] + listener.counts["flood"] == 3000)
    listener.close()  # reports what was still being summed
    elapsed = time.monotonic() - started
    assert got.refused("flood") == listener.counts["flood"] > 2000
    assert len(got.problems) <= 2 + elapsed / listener.report_every_s, got.problems


def test_many_source_addresses_share_one_global_limit(listen):
    listener, got = listen(max_rate=100, max_total_rate=200)
    started = time.monotonic()
    for k in range(2, 42):  # 40 sources on 127.0.0.k, each within its own limit
        with socket.create_connection(listener.address, source_address=(f"127.0.0.{k}", 0)) as tcp:
            tcp.sendall(b"".join(line(f"s{k}-{i}") for i in range(50)))
    assert wait_for(lambda: listener.counts["accepted"] + listener.counts["flood"] == 2000)
    elapsed = time.monotonic() - started
    assert listener.counts["accepted"] <= 2 * 200 + 200 * elapsed + 1
    assert len(listener.sources()) <= 40


def test_idle_sources_are_forgotten(listen):
    listener, _ = listen(max_rate=1000)
    for k in range(2, 12):
        with socket.create_connection(listener.address, source_address=(f"127.0.0.{k}", 0)) as tcp:
            tcp.sendall(line())
    assert wait_for(lambda: listener.counts["accepted"] == 10)
    assert wait_for(lambda: len(listener.sources()) == 0, timeout=8)  # a full bucket equals a new one


def test_with_a_token_malformed_lines_are_refused_and_the_token_is_not_stored(listen):
    listener, got = listen(token="s3cret")
    with socket.create_connection(listener.address) as tcp:
        tcp.sendall(b"{broken s3cret\n" + b"[1]\n" + line("a", token=["s3cret"]) + line("b", token="s3cret") +
                    line("c", token="S3CRET") + line("d", token=5))
    assert wait_for(lambda: listener.counts["accepted"] + listener.counts["token"] == 6)
    assert listener.counts["token"] == 5 and len(got.lines) == 1
    assert b"s3cret" not in got.lines[0] and gateway.parse_line(got.lines[0])[0] == "b"


def test_the_status_table_of_access_points_is_bounded(tmp_path):
    recorder = Recorder(RecorderConfig(out=tmp_path / "s", rss_listen="127.0.0.1:0", rss_max_rate=1e6,
                                       rss_max_total_rate=1e6)).start()
    try:
        with socket.create_connection(recorder.listener.address) as tcp:
            tcp.sendall(b"".join(line(f"ap{i}") for i in range(3000)))
        assert wait_for(lambda: recorder.listener.counts["accepted"] == 3000)
        rss = recorder.snapshot()["rss"]
        assert len(rss) == recorder.config.status_max_aps and "ap2999" in rss and "ap0" not in rss
        assert len(json.dumps(recorder.snapshot())) < 100_000
    finally:
        recorder.stop()


def busy_port():
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    return sock, sock.getsockname()[1]


@pytest.mark.parametrize("option", ["--serve", "--rss-listen"])
def test_a_port_in_use_is_one_line_and_leaves_no_session_behind(tmp_path, option):
    sock, port = busy_port()
    out = tmp_path / "s"
    args = ["record", "--out", str(out), "--quiet", "--duration", "0.2"]
    args += [option, f"127.0.0.1:{port}"] + (["--rss-listen", "127.0.0.1:0"] if option == "--serve" else [])
    try:
        result = CliRunner().invoke(main, args)
    finally:
        sock.close()
    assert result.exit_code == 2 and result.output.startswith("error: ") and "cannot listen" in result.output, result.output
    assert result.output.count("\n") == 1 and not out.exists()
    retry = CliRunner().invoke(main, ["record", "--out", str(out), "--quiet", "--duration", "0.2", "--rss-listen", "127.0.0.1:0"])
    assert retry.exit_code == 0, retry.output
