"""SE(2) algebra, interpolation and TUM files."""

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.geometry import (Trajectory, compose, format_tum, interpolate_poses, inverse, quaternion_to_yaw, read_tum, relative,
                           transform_points, wrap_angle, yaw_to_quaternion)


def test_compose_with_inverse_is_identity():
    rng = np.random.default_rng(0)
    poses = rng.uniform(-5, 5, size=(50, 3))
    assert np.allclose(compose(poses, inverse(poses)), 0, atol=1e-12)


def test_relative_of_a_known_pair():
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([1.0, 3.0, np.pi])
    # b is 1 m ahead of a (a faces +y) and turned left by 90 degrees
    assert np.allclose(relative(a, b), [1.0, 0.0, np.pi / 2])
    assert np.allclose(compose(a, relative(a, b)), b)


def test_transform_points_rotates_then_translates():
    pts = transform_points(np.array([1.0, 0.0, np.pi / 2]), np.array([[1.0, 0.0], [0.0, 2.0]]))
    assert np.allclose(pts, [[1.0, 1.0], [-1.0, 0.0]])


def test_wrap_angle_range():
    a = wrap_angle(np.linspace(-20, 20, 1001))
    assert np.all(a > -np.pi) and np.all(a <= np.pi)
    assert np.isclose(wrap_angle(3 * np.pi), np.pi)


def test_quaternion_round_trip():
    yaw = np.linspace(-3.1, 3.1, 25)
    assert np.allclose(quaternion_to_yaw(yaw_to_quaternion(yaw)), yaw)


def test_tum_round_trip(tmp_path):
    traj = Trajectory(np.arange(5) * 0.1 + 1e9, np.column_stack([np.arange(5.0), -np.arange(5.0), np.linspace(-3, 3, 5)]),
                      np.full(5, 3.0))
    (tmp_path / "a.tum").write_text(format_tum(traj))
    back = read_tum(tmp_path / "a.tum")
    assert np.allclose(back.t, traj.t, atol=1e-6) and np.allclose(back.poses, traj.poses, atol=1e-6)
    assert np.allclose(back.z, 3.0)
    assert back.distance() == pytest.approx(4 * np.sqrt(2), rel=1e-6)


def test_tum_bad_line_names_file_and_line(tmp_path):
    path = tmp_path / "bad.tum"
    path.write_text("# header\n0 0 0 0 0 0 0 1\n1 0 0 0 0 0 1\n")
    with pytest.raises(H4loError, match=r"bad.tum:3: expected 8 numbers"):
        read_tum(path)


def test_tum_rejects_time_going_back(tmp_path):
    path = tmp_path / "back.tum"
    path.write_text("1 0 0 0 0 0 0 1\n0.5 0 0 0 0 0 0 1\n")
    with pytest.raises(H4loError, match="not strictly increasing at pose 2"):
        read_tum(path)


def test_interpolation_along_shortest_yaw_arc_and_max_gap():
    t = np.array([0.0, 1.0, 2.0, 10.0])
    poses = np.array([[0, 0, np.deg2rad(170)], [1, 0, np.deg2rad(-170)], [1, 1, 0], [5, 1, 0]])
    at, ok = interpolate_poses(t, poses, np.array([0.5, 1.5, 5.0, -1.0, 10.0]), max_gap=1.0)
    assert ok.tolist() == [True, True, False, False, True]
    np.testing.assert_allclose(at[0], [0.5, 0, np.pi], atol=1e-12)  # through 180°, not through 0°
    np.testing.assert_allclose(at[1, :2], [1, 0.5])
    assert np.isnan(at[2]).all()
