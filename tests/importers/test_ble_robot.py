"""The ble-robot importer on the shared dataset files."""
import re
import shutil

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.importers.ble_robot import BleRobotImporter, BleRobotParams, parse_ble
from h4lo.session import Session
from h4lo.tables import read_csv_table
from h4lo.testing import check_importer


def count_packets(path):
    """Independent count of BLE packets with an RSS value in a raw anchor file."""
    heard = 0
    for line in path.read_text().splitlines():
        f = line.split("\t")
        n_ble = int(f[5])
        heard += sum(1 for k in range(n_ble) if f[7 + 8 * k + 3] != "0")
    return heard


def test_calibration_run_imports_every_packet_and_the_authors_poses(imported, ble_dataset):
    s = Session.open(imported("calib3"))
    rss = s.read_table("rss")
    assert len(rss["t"]) == count_packets(ble_dataset / "calibration" / "calib3_ble.txt")
    assert set(rss["ap"]) == {"1", "2", "3", "4", "5", "6"} and set(rss["rx"]) == {"1", "2"}
    assert rss["t"][0] > 1.6e9 and np.all(np.diff(rss["t"]) >= 0)  # dataset's epoch clock, seconds
    assert s.access_points()["4"] == {"x": 3.79, "y": 7.06, "z": 1.85, "floor": 0}
    # The tag's truth equals the authors' layout-frame table (shifted to the tag) to 0.1 mm.
    gt = s.read_trajectory("ground_truth")
    ref = read_csv_table(ble_dataset / "calibration" / "calibration_df.csv", required=("ts", "x", "y"))
    t = ref["ts"] / 1e9
    m = (t >= gt.t[0]) & (t <= gt.t[-1])
    assert m.sum() > 400
    np.testing.assert_allclose(np.interp(t[m], gt.t, gt.poses[:, 0]), ref["x"][m], atol=1e-4)
    np.testing.assert_allclose(np.interp(t[m], gt.t, gt.poses[:, 1]), ref["y"][m], atol=1e-4)
    poses = s.poses()
    assert s.read_provenance("poses")["dataset"] == "ble-rss-robot" and len(poses) == len(gt)
    scans = s.read_scans("lidar")
    assert len(scans) > 500 and 0.3 < np.median(scans.range[scans.range > 0]) < 8.0
    # Odometry from the commands covers about the distance the authors' SLAM travelled.
    odo = s.read_trajectory("odometry")
    assert 0.7 < odo.distance() / poses.distance() < 1.3
    assert (s.path / "streams" / "layout.csv").is_file() and (s.path / "raw" / "calib3_ble.txt").is_file()


def test_importer_contract_and_test_walk(ble_dataset, tmp_path):
    s = check_importer(BleRobotImporter(), ble_dataset, tmp_path / "walk", BleRobotParams(run="test_walk"))
    assert set(s.streams()) == {"rss"} and (s.path / "raw" / "path_reference.csv").is_file()
    assert s.manifest["frame"]["reference"] == "ble-rss-robot layout"


def test_damaged_anchor_file_is_read_up_to_the_damage(ble_dataset, tmp_path):
    src = tmp_path / "ds"
    (src / "calibration").mkdir(parents=True)
    for name in ("anchors.csv", "layout.csv"):
        shutil.copyfile(ble_dataset / name, src / name)
    lines = (ble_dataset / "calibration" / "calib4_ble.txt").read_bytes().splitlines(keepends=True)
    (src / "calibration" / "calib4_ble.txt").write_bytes(b"".join(lines[:700]) + lines[700][:25])
    cols, counts = parse_ble(src / "calibration" / "calib4_ble.txt")
    assert counts["damaged_line"] == 701 and counts["packets"] == len(cols["t"]) > 0
    s = BleRobotImporter().import_session(src, tmp_path / "out", BleRobotParams(run="calib4"))
    assert "damaged line 701" in s.manifest["notes"]


def test_unknown_run_is_a_clear_error(ble_dataset, tmp_path):
    with pytest.raises(H4loError, match="no such file"):
        BleRobotImporter().import_session(ble_dataset, tmp_path / "x", BleRobotParams(run="calib9"))
    with pytest.raises(ValueError, match="expected run"):
        BleRobotParams(run="calib1; rm")


def test_packet_times_from_the_anchor_clocks(ble_dataset):
    cols, counts = parse_ble(ble_dataset / "calibration" / "calib4_ble.txt")
    wait = cols["t_report"] - cols["t"]
    assert np.percentile(wait, 0.5) >= -1e-3 and np.percentile(wait, 99.5) < 1.2  # packets precede their report
    assert 0.3 < np.median(wait) < 0.7                                              # spread over the second before
    assert all(abs(d) < 1000 for d in counts["anchor_drift_ppm"].values())
    # One packet heard by both receivers of an anchor (anchor clocks 1 ms apart) gets one time.
    clock = ((cols["seq"] & 0xFF) << 8) | (cols["seq"] >> 8)
    key = np.char.add(np.char.add(cols["ap"], "/"), cols["t_report"].astype(str))
    pairs = 0
    for k in np.unique(key)[:300]:
        i = np.flatnonzero(key == k)
        r1, r2 = i[cols["rx"][i] == "1"], i[cols["rx"][i] == "2"]
        for a in r1:
            b = r2[np.abs(clock[r2] - clock[a]) <= 1]
            if len(b):
                assert abs(cols["t"][a] - cols["t"][b[0]]) < 0.003
                pairs += 1
    assert pairs > 100


@pytest.mark.parametrize("run", ["calib3", "calib4"])
def test_odometry_turns_as_the_authors_poses_turn(imported, run):
    """The command rates were fitted on calib1 + calib2; on the runs with scans (not fitted on),
    the odometry's turn over every 2 s is within 0.14 rad RMS of the authors' poses' (their first
    appearances: the 3 Hz table repeats a pose until their SLAM updates it). The rates read off
    the median speeds before (0.96 rad/s, 0.285 m/s per 0.15 setting) gave 0.172 / 0.161."""
    s = Session.open(imported(run))
    odo, authors = s.read_trajectory("odometry"), s.poses()
    new = np.r_[True, np.any(np.diff(authors.poses, axis=0) != 0, axis=1)]
    at, ayaw = authors.t[new], np.unwrap(authors.poses[new, 2])
    t = np.arange(at[0], at[-1], 2.0)
    turned = np.diff(np.interp(t, odo.t, np.unwrap(odo.poses[:, 2])))
    truth = np.diff(np.interp(t, at, ayaw))
    assert np.sqrt(np.mean((turned - truth) ** 2)) < 0.14


def test_scan_points_and_records_that_are_not_a_revolution_are_dropped(ble_dataset, imported):
    raw = (ble_dataset / "calibration" / "calib4_scan.txt").read_text()
    records = [np.array(r.split(), float) for r in re.findall(r"\[([^\]]*)\]", raw)[0::2]]  # angles, mdeg
    one_angle = sum(len(set(r)) <= 2 for r in records)
    assert one_angle > 40  # the file's bursts of records whose points all lie at one or two angles
    repeats = sum(int(np.sum(np.diff(r) == 0)) for r in records if len(set(r)) > 2)
    assert repeats > 100  # and runs of points at one angle inside whole revolutions
    s = Session.open(imported("calib4"))
    scans = s.read_scans("lidar")
    assert len(scans) <= len(records) - one_angle
    for i in range(len(scans)):
        angle = scans.scan(i)[0]
        assert np.all(np.diff(angle) != 0)  # no two neighbouring points at one angle
        assert np.ptp(np.unwrap(angle)) > np.pi  # every kept record turns through at least half a revolution
    assert f"and {len(records) - len(scans)} scan records that are not a revolution dropped" in s.manifest["notes"]


def test_the_sweep_s_mount_is_where_the_authors_poses_put_it(ble_dataset, imported):
    from h4lo.importers.ble_robot import LIDAR_MOUNT, lidar_mount, parse_authors_poses
    from h4lo.slam.plugin import sensor_mount

    folder = ble_dataset / "calibration"
    runs = {r: (parse_authors_poses(folder / f"{r}_df.csv"), folder / f"{r}_motion.txt") for r in
            ("calib1", "calib2", "calib3", "calib4")}
    fitted = lidar_mount([runs["calib1"], runs["calib2"]])  # the runs without scans chose it
    np.testing.assert_allclose(fitted, LIDAR_MOUNT[:2], atol=0.005)
    for run in ("calib3", "calib4"):  # ahead of the centre the robot turns about on the runs with scans too
        assert 0.02 < lidar_mount([runs[run]])[0] < 0.08
    s = Session.open(imported("calib3"))
    np.testing.assert_allclose(sensor_mount(s, "lidar"), LIDAR_MOUNT)
