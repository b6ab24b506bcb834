"""The CARMEN and ROS bag importers on (slices of) the shared SLAM benchmark files."""

from pathlib import Path

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.importers.carmen import CarmenImporter, CarmenParams
from h4lo.importers.rosbag import RosbagImporter, RosbagParams
from h4lo.testing import check_importer

N_SCANS = 200


@pytest.fixture
def clf_slice(datasets_dir: Path, tmp_path: Path) -> Path:
    """The first 200 scans of mit-csail.clf (with its comment header)."""
    lines = (datasets_dir / "slam-2d" / "mit-csail.clf").read_text().splitlines(keepends=True)
    path = tmp_path / "mit-head.clf"
    path.write_text("".join(lines[: 3 + N_SCANS]))
    return path


def test_carmen_import_keeps_timestamps_ranges_and_odometry(clf_slice: Path, tmp_path: Path):
    session = check_importer(CarmenImporter(), clf_slice, tmp_path / "s")
    scans = session.read_scans()
    first = next(line.split() for line in clf_slice.read_text().splitlines() if line.startswith("FLASER"))
    assert len(scans) == N_SCANS
    assert scans.t[0] == float(first[-3])  # ipc_timestamp, exactly
    angle, rng = scans.scan(0)
    assert len(angle) == 361
    assert angle[0] == pytest.approx(-np.pi / 2) and angle[-1] == pytest.approx(np.pi / 2)
    raw = np.array(first[2:363], float)
    np.testing.assert_allclose(rng, np.where(raw >= 80.0, 0.0, raw), atol=1e-5)
    odom = session.read_trajectory("odometry")
    assert len(odom) == N_SCANS and odom.poses[0, 0] == pytest.approx(float(first[366]))
    assert (session.path / "raw" / clf_slice.name).read_bytes() == clf_slice.read_bytes()


def test_carmen_skips_a_damaged_line_and_drops_repeated_times(clf_slice: Path, tmp_path: Path):
    lines = clf_slice.read_text().splitlines(keepends=True)
    damaged = tmp_path / "damaged.clf"
    damaged.write_text("".join(lines[:53] + [lines[52]] + ["FLASER 361 1.0 2.0 garbage\n"] + lines[53:]))
    session = CarmenImporter().import_session(damaged, tmp_path / "d", CarmenParams())
    assert len(session.read_scans()) == N_SCANS
    notes = session.manifest["notes"]
    assert "skipped 1 malformed line(s) (first at line 55)" in notes and "1 scans with non-increasing timestamps dropped" in notes


def test_carmen_rejects_a_file_without_scans(tmp_path: Path):
    path = tmp_path / "empty.clf"
    path.write_text("# nothing here\nPARAM robot_width 0.5\n")
    with pytest.raises(H4loError, match="empty.clf: no FLASER scans found"):
        CarmenImporter().import_session(path, tmp_path / "s", CarmenParams())
    with pytest.raises(ValueError, match="expected laser"):
        CarmenParams(laser="SONAR")


def test_rosbag_import_matches_the_carmen_log(datasets_dir: Path, clf_slice: Path, tmp_path: Path):
    bag = datasets_dir / "slam-2d" / "mit-csail.orig.bag"
    session = check_importer(RosbagImporter(), bag, tmp_path / "bag")
    scans = session.read_scans()
    assert len(scans) == 1988
    assert session.has_stream("odometry")
    ref = CarmenImporter().import_session(clf_slice, tmp_path / "clf", CarmenParams()).read_scans()
    np.testing.assert_allclose(scans.t[:N_SCANS], ref.t, atol=1e-6)
    np.testing.assert_allclose(scans.range[: ref.offsets[-1]], ref.range, atol=1e-4)


def test_rosbag_topic_choice_and_a_bag_without_scans(datasets_dir: Path, tmp_path: Path):
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    bag = datasets_dir / "slam-2d" / "mit-csail.orig.bag"
    with pytest.raises(H4loError, match="no topic /laser"):
        RosbagImporter().import_session(bag, tmp_path / "a", RosbagParams(scan_topic="/laser"))
    with pytest.raises(H4loError, match="topic /odom is nav_msgs/msg/Odometry, expected sensor_msgs/msg/LaserScan"):
        RosbagImporter().import_session(bag, tmp_path / "b", RosbagParams(scan_topic="/odom"))
    store = get_typestore(Stores.ROS1_NOETIC)
    string = store.types["std_msgs/msg/String"]
    chatter = tmp_path / "chatter.bag"
    with Writer(chatter) as writer:
        conn = writer.add_connection("/chatter", string.__msgtype__, typestore=store)
        writer.write(conn, 1000, store.serialize_ros1(string(data="hello"), string.__msgtype__))
    with pytest.raises(H4loError, match=r"chatter.bag: no sensor_msgs/LaserScan topic \(topics: /chatter"):
        RosbagImporter().import_session(chatter, tmp_path / "c", RosbagParams())
    assert not (tmp_path / "c").exists()
