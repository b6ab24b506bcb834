"""RSS gateways: the TCP/UDP listener with its limits, and importing gateway logs."""

import json
import socket
import time

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.record import gateway
from h4lo.record.listener import GatewayListener
from h4lo.session import Session


def line(ap="ap1", rssi=-60.0, **extra):
    return (json.dumps({"t": 1.0, "ap": ap, "tag": "helmet", "rssi": rssi, **extra}) + "\n").encode()


@pytest.mark.parametrize(
    "text, reason",
    [(b"{nope", "malformed JSON"), (b"[1, 2]", "expected a JSON object"), (b'{"ap": 1.5, "tag": "x", "rssi": -50}', "string 'ap'"),
     (b'{"ap": "a", "tag": "x", "rssi": 99}', "between -130 and 20"), (b'{"ap": "a", "tag": "x", "rssi": true}', "'rssi'"),
     (b"\xff\xfe", "malformed JSON"), (b"[" * 2000, "nested too deeply")],
)
def test_parse_line_gives_a_reason_for_every_bad_line(text, reason):
    assert reason in gateway.parse_line(text)


def test_listener_tcp_udp_limits_and_accounting():
    lines, problems = [], []
    listener = GatewayListener("127.0.0.1", 0, lambda data, tag: lines.append((data, tag)),
                               lambda kind, count, detail: problems.append(kind), max_line=200, max_rate=50).start()
    try:
        host, port = listener.address
        with socket.create_connection((host, port)) as tcp:
            tcp.sendall(line("a") + b"x" * 500 + b"\n" + b"{broken\n" + line("b"))
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.sendto(line("c") + line("d"), (host, port))
        deadline = time.monotonic() + 3
        while len(lines) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        got = [json.loads(d)["ap"] if d.startswith(b"{\"") else d for d, _ in lines]
        assert b"{broken\n" in got and {"a", "b", "c", "d"} <= set(got) and len(got) == 5
        assert {tag for d, tag in lines if b'"c"' in d} == {gateway.TAG_UDP}
        assert listener.counts["oversized"] == 1
        deadline = time.monotonic() + 3
        while not problems and time.monotonic() < deadline:  # refusals are reported summed, each second
            time.sleep(0.01)
        assert problems == ["oversized"]
        started = time.monotonic()
        with socket.create_connection((host, port)) as tcp:  # a flood: 50 lines/s, bursts of 100
            tcp.sendall(b"".join(line(f"f{i}") for i in range(400)))
        deadline = time.monotonic() + 5
        while listener.counts["accepted"] + listener.counts["flood"] < 405 and time.monotonic() < deadline:
            time.sleep(0.01)
        elapsed = time.monotonic() - started
        assert listener.counts["accepted"] + listener.counts["flood"] == 405
        assert 95 <= listener.counts["accepted"] - 5 <= 100 + 50 * elapsed + 1  # the burst, then 50/s
    finally:
        listener.close()


def test_listener_beyond_loopback_needs_a_token_and_checks_it():
    with pytest.raises(H4loError, match="needs --rss-token"):
        GatewayListener("0.0.0.0", 0, print, print)
    lines, problems = [], []
    listener = GatewayListener("127.0.0.1", 0, lambda d, t: lines.append(d), lambda k, c, d: problems.append(k), token="s3cret").start()
    try:
        with socket.create_connection(listener.address) as tcp:
            tcp.sendall(line("a") + line("b", token="s3cret"))
        deadline = time.monotonic() + 3
        while len(lines) + len(problems) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert problems == ["token"] and len(lines) == 1 and b'"b"' in lines[0]
    finally:
        listener.close()


@pytest.mark.parametrize("text", ["nothing", "host:", ":80", "h:99999"])
def test_bad_listen_addresses(text):
    with pytest.raises(H4loError, match="expected HOST:PORT"):
        gateway.parse_listen(text)


def test_ble_robot_log_reads_the_real_dataset(datasets_dir):
    path = datasets_dir / "ble-rss-robot" / "calibration" / "calib4_ble.txt"
    out = gateway.read_ble_robot_log(path, epoch0=1627997000.0).columns
    assert len(out["t"]) > 1000 and np.all(np.diff(out["t"]) >= 0)
    assert set(out["ap"]) <= {"3", "4", "5", "8", "10", "11"} and len(set(out["ap"])) == 6
    assert np.all((out["rssi"] < 0) & (out["rssi"] > -110)) and len(out["rx"]) == len(out["t"])


def test_bad_logs_raise_one_line_naming_file_and_line(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("1627997409228\t4\t90\t27\t100298\t1\t0\t1\t2\n")
    with pytest.raises(H4loError, match=r"bad.txt:1: expected 7 \+ 8\*n_ble"):
        gateway.read_ble_robot_log(bad, 0.0)
    csv_log = tmp_path / "log.csv"
    csv_log.write_text("t,ap,tag,rssi\n1.0,a,b,-50\n2.0,a,b,loud\n")
    with pytest.raises(H4loError, match=r"log.csv:3: expected numbers"):
        gateway.read_csv_log(csv_log, 0.0)
    (tmp_path / "nohead.csv").write_text("time,ap\n")
    with pytest.raises(H4loError, match="nohead.csv:1: missing column"):
        gateway.read_csv_log(tmp_path / "nohead.csv", 0.0)


def test_import_rss_adds_logs_without_overwriting(tmp_path, datasets_dir):
    session = Session.create(tmp_path / "s", "s")
    created = (tmp_path / "s" / "session.toml").stat().st_mtime
    log = tmp_path / "gw.csv"
    log.write_text("t,ap,tag,rssi\n1700000010.5,ap2,h,-71\n1700000005.0,ap1,h,-60\n")
    runner = CliRunner()
    result = runner.invoke(main, ["import-rss", str(session.path), str(log), "--format", "csv"])
    assert result.exit_code == 0, result.output
    rss = Session.open(session.path).read_table("rss")
    assert list(rss["ap"]) == ["ap1", "ap2"] and rss["rssi"].tolist() == [-60.0, -71.0]
    assert (session.path / "raw" / "rss-import-1.csv").read_bytes() == log.read_bytes()
    again = runner.invoke(main, ["import-rss", str(session.path), str(log), "--format", "csv"])
    assert again.exit_code == 2 and "already imported" in again.output and "Traceback" not in again.output
    ble = datasets_dir / "ble-rss-robot" / "tests" / "test_walk_ble.txt"
    result = runner.invoke(main, ["import-rss", str(session.path), str(ble), "--format", "ble-robot"])
    assert result.exit_code == 0, result.output
    merged = Session.open(session.path)
    rss = merged.read_table("rss")
    assert {"ap1", "ap2"} <= set(rss["ap"]) and len(rss["t"]) > 1000 and np.all(np.diff(rss["t"]) >= 0)
    assert merged.streams()["rss"]["raw"] == ["raw/rss-import-1.csv", "raw/rss-import-2.txt"]
    assert (session.path / "raw" / "rss-import-1.csv").read_bytes() == log.read_bytes()
    assert created <= (tmp_path / "s" / "session.toml").stat().st_mtime
    missing = runner.invoke(main, ["import-rss", str(session.path), str(tmp_path / "none.csv"), "--format", "csv"])
    assert missing.exit_code == 2 and missing.output.startswith("error: ") and missing.output.count("\n") == 1


def test_import_rss_beside_an_rss_stream_from_elsewhere(tmp_path):
    session = Session.create(tmp_path / "s", "s")
    session.write_table("rss", {"t": np.array([0.5]), "ap": np.array(["x"]), "tag": np.array(["y"]), "rssi": np.array([-40.0])},
                        raw=["raw/other.txt"], decoder="ble-robot")
    before = (tmp_path / "s" / "streams" / "rss.csv").read_bytes()
    log = tmp_path / "gw.csv"
    log.write_text("t,ap,tag,rssi\n5.0,ap1,h,-60\n")
    result = CliRunner().invoke(main, ["import-rss", str(session.path), str(log), "--format", "csv"])
    assert result.exit_code == 0 and "rss_gateway: now 1 rows" in result.output
    assert (tmp_path / "s" / "streams" / "rss.csv").read_bytes() == before
    assert Session.open(session.path).read_table("rss_gateway")["ap"].tolist() == ["ap1"]
