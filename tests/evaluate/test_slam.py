"""The relation metric and ATE against hand-computed cases."""

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.evaluate.slam import ate, read_relations, relation_errors
from h4lo.geometry import Trajectory


def test_relation_error_of_a_hand_computed_case(tmp_path):
    traj = Trajectory(t=[10.0, 11.0, 12.0], poses=[[0, 0, 0], [1, 0, np.pi / 2], [1, 2, np.pi / 2]])
    path = tmp_path / "r.relations"
    # estimated (1, 0, 90°): reference (1, 0.1, 90° + 0.05 rad) -> 0.1 m and 0.05 rad off
    # estimated 10->12 (1, 2, 90°): reference exact -> no error
    path.write_text("10.0000 11.0004 1 0.1 0 0 0 1.6207963\n10 12 1 2 0 0 0 1.5707963\n")
    res = relation_errors(traj, read_relations(path))
    assert res["n"] == 2
    assert res["trans"] == pytest.approx([0.1, 0.0], abs=1e-6)
    assert res["rot_deg"] == pytest.approx([np.degrees(0.05), 0.0], abs=1e-4)
    assert res["trans_mean"] == pytest.approx(0.05, abs=1e-6)
    assert res["trans_std"] == pytest.approx(0.05, abs=1e-6)
    assert res["rot_mean_deg"] == pytest.approx(np.degrees(0.05) / 2, abs=1e-4)


def test_a_relation_without_a_pose_within_a_millisecond_is_an_error(tmp_path):
    traj = Trajectory(t=[10.0, 11.0], poses=[[0, 0, 0], [1, 0, 0]])
    path = tmp_path / "r.relations"
    path.write_text("10.0 11.002 1 0 0 0 0 0\n")
    with pytest.raises(H4loError, match="relation 1 time 11.002000 has no pose within 1 ms"):
        relation_errors(traj, read_relations(path))


def test_bad_relation_lines_name_file_and_line(tmp_path):
    path = tmp_path / "bad.relations"
    path.write_text("1 2 0 0 0 0 0 0\n1 2 zero 0 0 0 0 0\n")
    with pytest.raises(H4loError, match=r"bad.relations:2: expected numbers"):
        read_relations(path)
    path.write_text("1 2 0 0 0\n")
    with pytest.raises(H4loError, match=r"bad.relations:1: expected 8 numbers"):
        read_relations(path)


def test_ate_is_zero_for_a_moved_copy_and_exact_for_a_known_offset():
    t = np.arange(50) * 0.1
    xy = np.column_stack([np.cos(t), np.sin(2 * t)]) * 3
    ref = Trajectory(t, np.column_stack([xy, t]))
    c, s = np.cos(0.7), np.sin(0.7)
    moved = xy @ np.array([[c, s], [-s, c]]) + [5.0, -2.0]
    assert ate(Trajectory(t, np.column_stack([moved, t])), ref)["rmse"] < 1e-9
    offset = xy.copy()
    offset[::2] += [0.1, 0.0]
    offset[1::2] -= [0.1, 0.0]  # +-10 cm alternately: alignment cannot remove it
    res = ate(Trajectory(t, np.column_stack([offset, t])), ref)
    assert res["rmse"] == pytest.approx(0.1, abs=2e-3)
    assert res["n"] == 50


def _scan(segments: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """A 1° laser scan (180°, 30 m) of the simulated building from ``pose``, in the sensor's frame."""
    from h4lo.simulate.building import raycast

    angles = np.radians(np.arange(-90.0, 91.0))
    r, _ = raycast(segments, np.repeat(pose[None, :2], len(angles), axis=0), pose[2] + angles, 30.0)
    ok = np.isfinite(r)
    return np.column_stack([r[ok] * np.cos(angles[ok]), r[ok] * np.sin(angles[ok])])


def test_scan_fit_prefers_the_true_relation_and_finds_it_from_a_wrong_one():
    from h4lo.evaluate.slam import ScanFit
    from h4lo.geometry import relative
    from h4lo.simulate.building import make_building

    building = make_building(np.random.default_rng(3))
    corridor = building.rooms[building.room_kind.index("corridor")]
    start = np.array([corridor[0] + 2.0, (corridor[1] + corridor[3]) / 2, 0.0])
    end = start + np.array([1.1, 0.05, np.radians(4.0)])  # 1.1 m along the corridor, turning 4°
    a, b = _scan(building.segments(), start), _scan(building.segments(), end)
    truth = relative(start, end)
    wrong = truth + np.array([-0.1, 0.0, np.radians(-5.0)])  # short by 0.1 m, turned the other way
    fit = ScanFit(a)
    assert fit.fit(b, truth) < 0.5 * fit.fit(b, wrong)
    pose, value = fit.best(b, [wrong])
    assert value <= fit.fit(b, truth) + 1e-4
    assert abs(np.degrees(pose[2] - truth[2])) < 0.3  # the walls give the turn
    assert fit.fit(b[:0], truth) == pytest.approx(0.3**2)  # no points: none lies on the reference
    with pytest.raises(H4loError, match="reference scan has no points"):
        ScanFit(np.zeros((0, 2)))
