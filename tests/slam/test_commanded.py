"""The BLE robot's runs (2 Hz Sweep scans; odometry integrated from the motion commands, declared
``motion = "commanded"`` by the importer): the front end follows the authors' poses when it takes
the odometry for what it is, and loses them when it takes it for wheel odometry."""

import numpy as np

from h4lo.evaluate.slam import ate
from h4lo.geometry import Trajectory
from h4lo.session import Session
from h4lo.slam.local import LocalParams, run_local_slam
from h4lo.slam.plugin import _interp_poses, scan_point_delays, scan_points
from h4lo.slam.submaps import SubmapParams


def test_commanded_odometry_keeps_the_front_end_on_the_authors_track(imported):
    s = Session.open(imported("calib4"))
    assert s.streams()["odometry"]["motion"] == "commanded"
    scans = s.read_scans("lidar")
    points, delays = scan_points(scans, 0.1, 30.0), scan_point_delays(scans, 0.1, 30.0)
    odometry = _interp_poses(scans.t, s.read_trajectory("odometry"))
    errors = {}
    for commanded in (True, False):
        local = run_local_slam(scans.t, points, LocalParams(), SubmapParams(), odometry.copy(), point_dt=delays,
                               commanded=commanded)
        errors[commanded] = ate(Trajectory(scans.t, local.poses), s.poses())["rmse"]
    assert errors[True] < 0.3 and errors[True] < 0.5 * errors[False], errors
