"""The LiDAR decides ambiguous climbs on a simulated two-floor walk (up at 52 s, down at 121 s):
stairs the IMU under-measured, and a fake climb while the walker stays on the ground floor; and
the grid plugin's own run on a session whose IMU under-measured the climb down."""
import dataclasses

import numpy as np
import pytest

from h4lo.floors import FloorParams
from h4lo.floors.detect import Climb, assign_floors, climbs
from h4lo.slam.climbs import lidar_verdicts
from h4lo.floors.vertical import vertical_motion, vertical_specific_force
from h4lo.plugins import load_plugin
from h4lo.simulate import simulate_walk
from h4lo.slam.plugin import scan_points
from h4lo.testing import check_climb_decided_by_scans


@pytest.fixture(scope="module")
def walk():
    sim = simulate_walk(seed=2, floors=2, minutes=2.5)
    params = FloorParams()
    motion = vertical_motion(sim.imu["t"], vertical_specific_force(sim.imu, "imu"), climb_speed=params.climb_speed)
    found = climbs(motion, min_rise=0.35 * params.min_storey)
    t = sim.scans.t
    gt = sim.truth
    poses = np.column_stack([np.interp(t, gt.t, gt.poses[:, 0]), np.interp(t, gt.t, gt.poses[:, 1]),
                             np.interp(t, gt.t, np.unwrap(gt.poses[:, 2]))])
    drifted = poses.copy()   # a front end's poses drift between the visits of a floor
    drifted[t > 60] += [0.4, -0.3, np.radians(3.0)]
    true_floor = np.round(np.interp(t, gt.t, gt.z) / 3.0).astype(int)
    return {"motion": motion, "found": found, "t": t, "poses": drifted, "scans": scan_points(sim.scans, 0.15, 12.0),
            "true_floor": true_floor, "min_storey": params.min_storey}


def decide(walk, found):
    retrack = lambda verdicts: assign_floors(found, 0, {0: 0.0}, walk["min_storey"], walk["motion"], verdicts)  # noqa: E731
    verdicts = lidar_verdicts(retrack, walk["t"], walk["poses"], walk["scans"], 0.05)
    hit = lambda track: np.mean(track.floor_at(walk["t"]) == walk["true_floor"])  # noqa: E731
    return verdicts, hit(retrack({})), hit(retrack(verdicts)), retrack(verdicts)


def test_the_scans_confirm_stairs_down_to_a_known_floor_the_imu_under_measured(walk):
    assert [round(c.rise) for c in walk["found"]] == [3, -3]
    short = [dataclasses.replace(c, rise=c.rise * (0.45 if i == 1 else 1.0)) for i, c in enumerate(walk["found"])]
    verdicts, imu_hit, hit, track = decide(walk, short)
    assert imu_hit < 0.9                      # the IMU alone refuses the climb: the rest of the walk on floor 1
    assert verdicts == {short[1].t: True} and hit > 0.99
    assert [(tr.from_floor, tr.to_floor, tr.ambiguous, tr.decided_by) for tr in track.transitions] == [
        (0, 1, False, "imu"), (1, 0, True, "lidar")]


def test_the_scans_refuse_a_climb_that_left_the_walker_on_its_floor(walk):
    fake = sorted(walk["found"] + [Climb(140.0, 143.0, 1.7, False)], key=lambda c: c.t)
    verdicts, imu_hit, hit, track = decide(walk, fake)
    assert imu_hit < 0.95                     # the IMU counts half a storey: the end of the walk on floor 1
    assert verdicts == {140.0: False} and hit > 0.99
    assert len(track.transitions) == 2


def test_a_first_visit_to_a_floor_has_no_map_so_the_imu_decides(walk):
    short = [dataclasses.replace(c, rise=c.rise * (0.45 if i == 0 else 1.0)) for i, c in enumerate(walk["found"])]
    verdicts, imu_hit, hit, _ = decide(walk, short)
    assert verdicts == {} and hit == imu_hit


def test_the_grid_plugin_lets_the_scans_decide_a_climb_the_imu_under_measured(h4lo_short_climb_session, tmp_path):
    check_climb_decided_by_scans(load_plugin("poses", "grid"), h4lo_short_climb_session, tmp_path)
