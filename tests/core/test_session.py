"""Session format v1: creating, opening, streams, derived outputs, damage."""

import json

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.geometry import Trajectory
from h4lo.stage import StageResult
from h4lo.session import Scans, Session


def make_scans(n=3, k=4):
    return Scans(t=np.arange(n) * 0.1, offsets=np.arange(n + 1) * k,
                 angle=np.tile(np.linspace(0, np.pi, k), n), range=np.tile([1.0, 0.0, 2.0, 3.0], n),
                 quality=np.full(n * k, 40))


def test_create_then_open_round_trips_streams(tmp_path):
    s = Session.create(tmp_path / "s", "demo", devices=[{"id": "lidar0", "type": "rplidar-a1"}])
    s.write_table("rss", {"t": np.array([0.0, 0.2]), "ap": np.array(["a1", "a2"]), "tag": np.array(["w", "w"]),
                          "rssi": np.array([-60.5, np.nan])}, device="gateway", rate_hz=5.0)
    s.write_scans("lidar", make_scans(), device="lidar0", rate_hz=10.0)
    s.write_trajectory("ground_truth", Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0.5]]), reference=True)
    again = Session.open(tmp_path / "s")
    rss = again.read_table("rss")
    assert rss["ap"].tolist() == ["a1", "a2"] and rss["rssi"][0] == -60.5 and np.isnan(rss["rssi"][1])
    scans = again.read_scans()
    assert len(scans) == 3 and scans.points(1).shape == (3, 2)
    assert np.allclose(scans.points(0, max_range=2.5), [[1, 0], [2 * np.cos(2 * np.pi / 3), 2 * np.sin(2 * np.pi / 3)]], atol=1e-6)
    assert again.read_trajectory("ground_truth").poses[1, 2] == pytest.approx(0.5)
    assert again.streams()["ground_truth"]["reference"] is True


def test_create_refuses_a_non_empty_folder(tmp_path):
    (tmp_path / "s").mkdir()
    (tmp_path / "s" / "keep.txt").write_text("recorded")
    with pytest.raises(H4loError, match="refusing to overwrite"):
        Session.create(tmp_path / "s", "x")
    assert (tmp_path / "s" / "keep.txt").read_text() == "recorded"


def test_streams_are_not_overwritten_by_accident(tmp_path):
    s = Session.create(tmp_path / "s", "x")
    s.write_table("imu", {"t": np.array([0.0])})
    with pytest.raises(H4loError, match="refusing to overwrite"):
        s.write_table("imu", {"t": np.array([1.0])})


@pytest.mark.parametrize("text, message", [
    ("format_version = 1\nname = 'x'\n[streams.a]\nkind = 'video'\nfile = 'a'\n", "kind 'video'"),
    ("format_version = 7\nname = 'x'\n", "unknown format_version 7"),
    ("name = 'x'\n", "missing 'format_version'"),
    ("format_version = 1\nname = [\n", "malformed TOML"),
    ("format_version = 1\nname = 'x'\n[streams.a]\nkind = 'table'\nfile = 'a.csv'\nclock = 'wrist'\n", "clock 'wrist' not in"),
])
def test_bad_manifests_give_one_line(tmp_path, text, message):
    (tmp_path / "session.toml").write_text(text)
    with pytest.raises(H4loError, match=message) as info:
        Session.open(tmp_path)
    assert "\n" not in str(info.value) and "session.toml" in str(info.value)


def test_truncated_table_reads_up_to_the_damage(tmp_path):
    s = Session.create(tmp_path / "s", "x")
    s.write_table("imu", {"t": np.arange(3.0), "ax": np.ones(3)})
    with open(s.stream_path("imu"), "a") as f:
        f.write("3.0,1.")  # a writer killed mid-line
    assert s.read_table("imu")["t"].tolist() == [0.0, 1.0, 2.0]


def test_unsorted_table_is_rejected_with_its_line(tmp_path):
    s = Session.create(tmp_path / "s", "x")
    s.write_table("imu", {"t": np.array([0.0, 2.0, 1.0])})
    with pytest.raises(H4loError, match=r"imu.csv:4: column 't' is not sorted"):
        s.read_table("imu")


def test_write_derived_replaces_the_whole_stage(tmp_path):
    s = Session.create(tmp_path / "s", "x")
    s.write_derived("poses", StageResult({"a.txt": "1", "sub/b.bin": b"\x00"}, {"n": 1}), {"plugin": "p"})
    s.write_derived("poses", StageResult({"c.txt": "2"}), {"plugin": "q"})
    folder = s.derived_dir("poses")
    assert sorted(p.name for p in folder.iterdir()) == ["c.txt", "provenance.json"]
    record = json.loads((folder / "provenance.json").read_text())
    assert record["plugin"] == "q" and record["files"] == ["c.txt"]
    assert not [p for p in folder.parent.iterdir() if p.name.startswith(".")]


def test_floor_of_picks_the_nearest_floor_height(tmp_path):
    s = Session.create(tmp_path / "s", "x", floors=[{"index": 0, "name": "g", "height": 0.0},
                                                     {"index": 1, "name": "1st", "height": 3.0}])
    assert s.floor_of(np.array([0.1, 1.4, 1.6, 2.9])).tolist() == [0, 0, 1, 1]


def test_damaged_scans_file_is_reported(tmp_path):
    s = Session.create(tmp_path / "s", "x")
    s.write_scans("lidar", make_scans())
    path = s.stream_path("lidar")
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(H4loError, match="damaged scans file"):
        s.read_scans()
