"""The registration weighed against the wheel odometry by the scan's information."""

from __future__ import annotations

import numpy as np

from h4lo.geometry import relative

from h4lo_kiss_icp import fusion
from h4lo_kiss_icp.odometry import run_odometry
from h4lo_kiss_icp.params import Params


def corridor(half_width: float = 1.0, length: float = 20.0, spacing: float = 0.05) -> np.ndarray:
    """Points on the two walls of a corridor along x, seen from its middle."""
    x = np.arange(-length / 2, length / 2, spacing)
    return np.concatenate([np.column_stack([x, np.full_like(x, -half_width)]),
                           np.column_stack([x, np.full_like(x, half_width)])])


def room(size: float = 4.0, spacing: float = 0.05) -> np.ndarray:
    """Points on the four walls of a square room, seen from its middle."""
    s = np.arange(-size / 2, size / 2, spacing)
    edge = np.full_like(s, size / 2)
    return np.concatenate([np.column_stack([s, edge]), np.column_stack([s, -edge]),
                           np.column_stack([edge, s]), np.column_stack([-edge, s])])


def test_a_corridor_constrains_only_across_it():
    info = fusion.scan_information(corridor()[::2], corridor(), sigma=0.05)
    values, vectors = np.linalg.eigh(info[:2, :2])
    assert values[0] < 1e-6 * values[1]
    assert abs(vectors[0, 0]) > 0.999            # the unconstrained direction is along the corridor
    full = np.linalg.eigvalsh(fusion.scan_information(room()[::2], room(), sigma=0.05)[:2, :2])
    assert full[0] > 0.5 * full[1]               # a room constrains both directions alike


def test_fusion_keeps_the_odometry_along_a_corridor_and_the_scan_across_it():
    """A registration that slid 0.3 m along a corridor and an odometry 0.04 m off across it: the fused
    pose takes each direction from whichever knows it."""
    info = fusion.scan_information(corridor()[::2], corridor(), sigma=0.05)
    odometry = fusion.odometry_information(0.03 + 0.1 * 0.2, np.radians(1.0))  # a 0.2 m step
    registered, predicted = np.array([10.3, 5.0, 0.0]), np.array([10.0, 5.04, 0.0])
    pose, agreed = fusion.fuse(registered, predicted, info, odometry)
    assert agreed
    assert abs(pose[0] - 10.0) < 0.01            # along: the odometry's
    assert abs(pose[1] - 5.0) < 0.005            # across: the scan's
    assert abs(pose[2]) < 1e-3


def test_a_room_keeps_the_registration_and_a_slip_is_refused():
    info = fusion.scan_information(room()[::2], room(), sigma=0.05)
    odometry = fusion.odometry_information(0.03 + 0.1 * 0.2, np.radians(1.0))  # a 0.2 m step
    registered = np.array([1.0, 2.0, 0.3])
    pose, agreed = fusion.fuse(registered, registered + [0.03, -0.02, np.radians(0.5)], info, odometry)
    assert agreed and np.abs(relative(registered, pose)).max() < 0.005
    slipped = registered + [0.0, 0.0, np.radians(20)]   # wheels that turned 20 degrees too far
    pose, agreed = fusion.fuse(registered, slipped, info, odometry)
    assert not agreed and np.array_equal(pose, registered)


def test_sparse_points_without_neighbours_carry_no_information():
    far = np.array([[10.0, 0.0], [0.0, 10.0], [-10.0, 0.0]])
    assert not fusion.scan_information(far, far, sigma=0.05).any()


def test_kiss_icp_follows_the_odometry_along_a_featureless_corridor():
    """Twenty metres down a straight corridor with no end in range, 1-degree scans: the map's samples
    of the walls hold KISS-ICP's point-to-point registration where it started; weighed against the
    odometry (2 % long) by the scans' information, it moves with the odometry along the corridor
    (the noisy normals of the walls leave a little information along it, so not exactly with the
    odometry) and keeps the scans across it."""
    rng = np.random.default_rng(1)
    n = 200
    t = np.arange(n) * 0.1
    truth = np.column_stack([0.1 * np.arange(n), np.zeros(n), np.zeros(n)])
    beams = np.radians(np.arange(0.0, 360.0, 1.0))
    beams = beams[np.abs(np.sin(beams)) > 0.05]
    ranges = 1.0 / np.abs(np.sin(beams)) + rng.normal(0, 0.01, (n, len(beams)))
    ranges[ranges > 20] = 0.0
    odometry = truth.copy()
    odometry[:, 0] *= 1.02
    odometry[:, 1] += rng.normal(0, 0.002, n).cumsum()
    offsets = np.arange(n + 1) * len(beams)
    runs = {fuse: run_odometry(t, offsets, np.tile(beams, n), ranges.ravel(), None, Params(fuse_odometry=fuse),
                               prior=odometry) for fuse in (False, True)}
    assert abs(runs[False].poses[-1, 0] - truth[-1, 0]) > 10          # stuck near the start
    assert abs(runs[True].poses[-1, 0] - truth[-1, 0]) < 1.0          # about the odometry's 2 % (0.4 m)
    assert np.abs(runs[True].poses[:, 1]).max() < 0.01                # across: the scans, not the odometry's drift
    assert np.abs(odometry[:, 1]).max() > 0.01
    assert runs[True].fused == n - 1 and runs[True].refused == 0
