"""The BLE robot's runs (2 Hz Sweep scans on a robot turning on the spot; odometry integrated from
the motion commands, declared ``motion = "commanded"`` by the importer), and slow scans taken
while turning: each scan is compensated by the motion its match found, not only the predicted."""

import numpy as np

from h4lo.evaluate.slam import ate
from h4lo.geometry import read_tum, wrap_angle
from h4lo.session import Session
from h4lo.slam.local import LocalParams, run_local_slam
from h4lo.slam.plugin import GridSlam, GridSlamParams
from h4lo.slam.submaps import SubmapParams
from h4lo.stage import no_progress
from h4lo.testing import revolving_scans


def test_the_ble_robot_s_calib4_run_follows_the_authors_poses(imported, tmp_path):
    s = Session.open(imported("calib4"))
    assert s.streams()["odometry"]["motion"] == "commanded"
    result = GridSlam().run(s, GridSlamParams(), no_progress)
    assert result.summary["commanded_odometry"] is True
    (tmp_path / "t.tum").write_text(result.files["trajectory.tum"])
    assert ate(read_tum(tmp_path / "t.tum"), s.poses())["rmse"] < 0.2  # before issue 12b: 0.22-1.9 m


def _turning_in_a_room(room, period=0.5, beams=360):
    """Scans of a LiDAR revolving once per ``period`` s on a robot that turns at 1 rad/s from 5 s to
    12 s, each point taken from where the robot was when it was measured (stamped at the
    revolution's end), and odometry that under-counts the turns by a quarter."""
    t = period * np.arange(40)

    def pose(tt):
        return np.column_stack([3.0 + 0.05 * tt, np.full(len(tt), 4.0), np.clip(tt - 5.0, 0.0, 7.0)])

    revolutions = revolving_scans(room, pose, t, period, beams)
    scans = [np.column_stack([r * np.cos(a), r * np.sin(a)]) for a, r, _ in revolutions]
    delays = [dt for _, _, dt in revolutions]
    truth = pose(t)
    odometry = truth.copy()
    odometry[:, 2] *= 0.75
    return t, scans, delays, truth, odometry


def test_scans_are_compensated_by_their_matched_motion(room):
    t, scans, delays, truth, odometry = _turning_in_a_room(room)
    errors = {}
    for recompensate in (True, False):
        local = run_local_slam(t, scans, LocalParams(recompensate=recompensate), SubmapParams(), odometry,
                               point_dt=delays, commanded=True)
        moved, true_moved = local.poses - local.poses[0], truth - truth[0]
        errors[recompensate] = (np.abs(wrap_angle(moved[:, 2] - true_moved[:, 2])).max(),
                                np.hypot(*(moved[:, :2] - true_moved[:, :2]).T).max())
    assert errors[True][0] < np.radians(4.5) and errors[True][1] < 0.12, errors
    assert errors[True][0] < 0.6 * errors[False][0] and errors[True][1] < 0.6 * errors[False][1], errors
