"""Repair and import-rss on damaged input (issue 14, items 7 and 14): values are checked before
anything reaches raw/, and one damaged file or row never blocks the rebuild of the rest."""

import json

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.check import check_session
from h4lo.cli import main
from h4lo.record import gateway
from h4lo.record.replay import repair_session
from h4lo.record.writer import EventLog, RawLog
from h4lo.session import Session
from h4lo.testing import tree_digest


def recorded(tmp_path, stamps=(0.5, 1.0, 1.5), events=((0.7, "rss", "flood", 3, "x"),)):
    """A session as the recorder leaves it: raw/rss.*, raw/events.csv, raw/recorder.json."""
    session = Session.create(tmp_path / "s", "s")
    raw = session.path / "raw"
    log = RawLog(raw, "rss")
    for i, t in enumerate(stamps):
        log.append(json.dumps({"ap": f"a{i}", "tag": "t", "rssi": -50 - i}).encode() + b"\n", t, gateway.TAG_TCP)
    log.close()
    ev = EventLog(raw / "events.csv")
    for row in events:
        ev.add(*row)
    ev.close()
    (raw / "recorder.json").write_text(json.dumps({"t0_epoch": 1700000000.0, "t0_monotonic": 5.0}) + "\n")
    session.update_manifest(streams={
        "rss": {"kind": "table", "file": "streams/rss.csv", "clock": "session", "raw": log.files, "decoder": "gateway-jsonl"},
        "drops": {"kind": "table", "file": "streams/drops.csv", "clock": "session", "raw": ["raw/events.csv"],
                  "decoder": "recorder-drops"}})
    return session


def repaired(session):
    result = CliRunner().invoke(main, ["check", "--repair", str(session.path)])
    return result, Session.open(session.path)


@pytest.mark.parametrize("row, what", [
    ("nan,ap1,h,-60", "'t'"), ("inf,ap1,h,-60", "'t'"), ("1700000005,ap1,h,500", "'rssi'"),
    ("1700000005,ap1,h,inf", "'rssi'"), ("1700000005,ap1,h,nan", "'rssi'"), ("1e400,ap1,h,-60", "'t'"),
])
def test_import_rss_checks_every_value_before_anything_reaches_raw(tmp_path, row, what):
    session = recorded(tmp_path)
    log = tmp_path / "gw.csv"
    log.write_text(f"t,ap,tag,rssi\n1700000001,ap1,h,-60\n{row}\n")
    before = tree_digest(session.path)
    result = CliRunner().invoke(main, ["import-rss", str(session.path), str(log), "--format", "csv"])
    assert result.exit_code == 2 and "gw.csv:3" in result.output and what in result.output, result.output
    assert result.output.count("\n") == 1 and tree_digest(session.path) == before


def test_a_bad_row_imported_by_an_older_version_is_skipped_and_reported(tmp_path):
    session = recorded(tmp_path)
    (session.path / "raw" / "rss-import-1.csv").write_text("t,ap,tag,rssi\n1700000001,ap1,h,-60\nnan,ap1,h,500\n")
    entry = dict(session.streams()["rss"], raw=session.streams()["rss"]["raw"] + ["raw/rss-import-1.csv"])
    session.update_manifest(streams={**session.streams(), "rss": entry})
    result, session = repaired(session)
    assert result.exit_code == 0, result.output
    assert len(session.read_table("rss")["t"]) == 4
    drops = session.read_table("drops")
    assert "rss-import-1.csv:3" in " ".join(drops["detail"]) and "bad_line" in drops["kind"]


def test_a_corrupt_recorder_json_does_not_block_the_repair(tmp_path):
    session = recorded(tmp_path)
    (session.path / "raw" / "recorder.json").write_bytes(b"\x00\x00garbage")
    result, session = repaired(session)
    assert result.exit_code == 0, result.output
    assert "recorder.json" in result.output and len(session.read_table("rss")["t"]) == 3


def test_a_malformed_events_line_is_skipped_and_the_rest_kept(tmp_path):
    session = recorded(tmp_path, events=((0.7, "rss", "flood", 3, "x"), (0.9, "lidar", "stall", 10, "y")))
    events = session.path / "raw" / "events.csv"
    lines = events.read_text().splitlines(True)
    events.write_text(lines[0] + lines[1] + "oops,not,a,number\n" + "\xff\n" + lines[2])
    result, session = repaired(session)
    assert result.exit_code == 0, result.output
    assert "events.csv:3" in result.output
    assert session.read_table("drops")["kind"].tolist() == ["flood", "stall"]


def test_a_nan_or_backward_stamp_in_an_index_gives_a_stream_check_accepts(tmp_path):
    session = recorded(tmp_path, stamps=(0.5, float("nan"), 1.5, 0.2, float("inf"), 2.0))
    result, session = repaired(session)
    assert result.exit_code == 0, result.output
    assert check_session(session.path) == []
    rss = session.read_table("rss")
    assert len(rss["t"]) == 6 and np.all(np.isfinite(rss["t"])) and np.all(np.diff(rss["t"]) >= 0)
    assert "rss.idx" in result.output


def test_repair_rebuilds_every_stream_it_can_and_names_the_one_it_cannot(tmp_path):
    session = recorded(tmp_path)
    entry = {"kind": "table", "file": "streams/rss_gateway.csv", "clock": "session", "raw": ["raw/strange.bin"],
             "decoder": "gateway-jsonl"}
    (session.path / "raw" / "strange.bin").write_bytes(b"x")
    session.update_manifest(streams={**session.streams(), "rss_gateway": entry})
    messages = repair_session(session)
    assert any("rss_gateway" in m and "strange.bin" in m for m in messages), messages
    assert Session.open(session.path).read_table("rss")["ap"].tolist() == ["a0", "a1", "a2"]
