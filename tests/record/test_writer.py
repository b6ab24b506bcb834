"""The append-only writer: raw logs, torn records, events, fsync thread and the disk reserve."""

import os
import shutil
import time

import numpy as np

from h4lo.record.replay import read_events
from h4lo.record.writer import IDX, EventLog, Flusher, RawLog, read_raw


def test_raw_log_round_trip_and_append_only(tmp_path):
    log = RawLog(tmp_path, "lidar")
    log.append(b"abc", 0.5, 1)
    log.append(b"", 0.6, 1)  # nothing received: nothing written
    log.append(b"defgh", 0.7, 3)
    log.close()
    again = RawLog(tmp_path, "lidar")  # reopening appends, never truncates
    again.append(b"ij", 0.9, 1)
    again.close()
    raw = read_raw(tmp_path, "lidar")
    assert raw.data == b"abcdefghij" and raw.notes == []
    np.testing.assert_array_equal(raw.end, [3, 8, 10])
    np.testing.assert_array_equal(raw.t, [0.5, 0.7, 0.9])
    np.testing.assert_array_equal(raw.tag, [1, 3, 1])
    assert log.files == ["raw/lidar.bin", "raw/lidar.idx"]


def test_torn_index_and_unstamped_bytes_are_read_up_to_the_damage(tmp_path):
    log = RawLog(tmp_path, "imu")
    log.append(b"12345", 1.0)
    log.append(b"678", 2.0)
    log.close()
    with open(tmp_path / "imu.bin", "ab") as f:
        f.write(b"9999")  # written, then killed before its index record
    with open(tmp_path / "imu.idx", "ab") as f:
        f.write(IDX.pack(3.0, 99, 0)[:7])  # a torn record
    raw = read_raw(tmp_path, "imu")
    assert raw.data == b"12345678" and len(raw.end) == 2
    assert any("torn" in n for n in raw.notes) and any("4 bytes after the last stamp" in n for n in raw.notes)


def test_index_pointing_past_the_data_is_cut(tmp_path):
    with open(tmp_path / "x.bin", "wb") as f:
        f.write(b"abcdef")
    with open(tmp_path / "x.idx", "wb") as f:
        f.write(IDX.pack(1.0, 3, 0) + IDX.pack(2.0, 50, 0) + IDX.pack(3.0, 6, 0))
    raw = read_raw(tmp_path, "x")
    assert raw.data == b"abc" and list(raw.end) == [3]
    assert any("record 1" in n for n in raw.notes)


def test_events_csv_escapes_details_and_reads_back(tmp_path):
    events = EventLog(tmp_path / "events.csv")
    events.add(1.25, "lidar", "stall", 2000, 'no data, "motor"?')
    events.close()
    EventLog(tmp_path / "events.csv").close()  # reopening does not repeat the header
    assert read_events(tmp_path / "events.csv").content == [(1.25, "lidar", "stall", 2000, 'no data, "motor"?')]
    assert (tmp_path / "events.csv").read_text().count("t,stream") == 1


def test_flusher_fsyncs_within_the_interval_and_stops_at_the_reserve(tmp_path):
    log = RawLog(tmp_path, "lidar")
    full = []
    free = shutil.disk_usage(tmp_path).free
    flusher = Flusher([log], tmp_path, interval_s=0.05, reserve_bytes=free + (1 << 30), on_full=full.append).start()
    log.append(os.urandom(1000), 0.1)
    deadline = time.monotonic() + 2
    while (log.bin.dirty or not full) and time.monotonic() < deadline:
        time.sleep(0.01)
    flusher.stop()
    assert not log.bin.dirty and not log.idx.dirty  # synced by the thread
    assert full and "MiB free" in full[0] and flusher.full == full[0]
    assert len(full) == 1  # reported once
    log.close()
