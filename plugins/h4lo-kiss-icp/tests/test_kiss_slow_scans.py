"""A slow LiDAR on a turning robot (the BLE robot's 2 Hz Sweep): every revolution is stamped at its
end, so its points were measured during the motion from the scan before, not the one after."""

import numpy as np

from h4lo.evaluate.slam import ate
from h4lo.geometry import Trajectory, relative, wrap_angle
from h4lo.importers.ble_robot import BleRobotImporter, BleRobotParams
from h4lo.testing import revolving_scans

from h4lo_kiss_icp.odometry import run_odometry
from h4lo_kiss_icp.params import Params
from h4lo_kiss_icp.plugin import _odometry, _read_scans


def _walls(*rects: tuple[float, float, float, float]) -> np.ndarray:
    segs = []
    for x0, y0, x1, y1 in rects:
        segs += [(x0, y0, x1, y0), (x1, y0, x1, y1), (x1, y1, x0, y1), (x0, y1, x0, y0)]
    return np.array(segs, float)


ROOM = _walls((0, 0, 10, 8), (1, 6, 3, 7.5), (6, 2, 7.5, 3), (4, 5, 4.4, 5.4))


def _true_pose(tt: np.ndarray) -> np.ndarray:
    """Drives at 5 cm/s and turns at 1 rad/s from 5 s to 12 s, then again the other way from 14 s."""
    turn = np.clip(tt - 5.0, 0.0, 7.0) - np.clip(tt - 14.0, 0.0, 4.0)
    return np.column_stack([3.0 + 0.05 * tt, np.full(len(tt), 4.0), turn])


def _turning_robot(period: float = 0.5, beams: int = 360):
    """Flat scan arrays of a LiDAR revolving once per ``period`` s, each point seen from where the
    robot was when it was measured (stamped at the revolution's end: point_dt in [-period, 0)),
    the truth at the stamps, and an odometry whose turns are a quarter short (commanded motion)."""
    t = period * (1 + np.arange(44))
    scans = revolving_scans(ROOM, _true_pose, t, period, beams)
    angle, rng, point_dt = (np.concatenate([scan[k] for scan in scans]) for k in range(3))
    offsets = np.r_[0, np.cumsum([len(scan[0]) for scan in scans])]
    truth = _true_pose(t)
    odometry = truth.copy()
    odometry[:, 2] *= 0.75
    return t, offsets, angle, rng, point_dt, truth, odometry


def _errors(poses: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Largest yaw (rad) and position (m) error of the motion since the first scan."""
    moved, true_moved = relative(poses[0], poses), relative(truth[0], truth)
    return (float(np.abs(wrap_angle(moved[:, 2] - true_moved[:, 2])).max()),
            float(np.hypot(*(moved[:, :2] - true_moved[:, :2]).T).max()))


def test_scans_stamped_at_their_end_are_deskewed_by_the_motion_before_them():
    t, offsets, angle, rng, point_dt, truth, odometry = _turning_robot()
    on = run_odometry(t, offsets, angle, rng, point_dt, Params(), prior=odometry)
    yaw_err, xy_err = _errors(on.poses, truth)
    assert yaw_err < np.radians(9.0) and xy_err < 0.08, (np.degrees(yaw_err), xy_err)  # before: 19.6 deg, 0.17 m
    # the frames handed to the back end are the deskewed ones: at the true poses they line up
    pts = [on.frames[k] @ np.array([[np.cos(p[2]), np.sin(p[2])], [-np.sin(p[2]), np.cos(p[2])]]) + p[:2]
           for k, p in ((k, truth[k]) for k in (20, 21))]
    gap = np.median(np.min(np.hypot(*(pts[0][:, None, :] - pts[1][None, :, :]).transpose(2, 0, 1)), axis=1))
    assert gap < 0.03, gap


def test_matched_motion_deskews_better_than_the_predicted_one():
    t, offsets, angle, rng, point_dt, truth, odometry = _turning_robot()
    again = _errors(run_odometry(t, offsets, angle, rng, point_dt, Params(), prior=odometry).poses, truth)
    once = _errors(run_odometry(t, offsets, angle, rng, point_dt, Params(recompensate=False), prior=odometry).poses,
                   truth)
    assert again[0] < 0.7 * once[0], (again, once)


def test_the_ble_robot_s_calib4_odometry_follows_the_authors_poses(datasets_dir, tmp_path):
    """KISS-ICP alone on the real 2 Hz run (commanded odometry as the guess): 1.18 m ATE when the
    scans were deskewed by the motion after them, 0.12 m now."""
    session = BleRobotImporter().import_session(datasets_dir / "ble-rss-robot", tmp_path / "calib4",
                                                BleRobotParams(run="calib4"))
    scans, params = _read_scans(session, "lidar"), Params()
    assert session.streams()["odometry"].get("motion") == "commanded"
    odo = run_odometry(scans.t, scans.offsets, scans.angle, scans.range, scans.point_dt, params,
                       prior=_odometry(session, params, scans.t), commanded=True)
    assert ate(Trajectory(scans.t, odo.poses), session.poses())["rmse"] < 0.2
