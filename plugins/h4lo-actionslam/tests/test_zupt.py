import numpy as np
import scipy.io as sio

from h4lo_actionslam.evaluation import f1_score, stride_scores
from h4lo_actionslam.zupt import DetectorParams, adaptive_threshold, ared, close_gaps, detect, runs, shoe, stance_floor


def test_standing_still_is_one_stance_of_zero_velocity():
    rng = np.random.default_rng(0)
    acc = np.array([0.0, 0.0, 9.8]) + rng.normal(0, 0.01, (1000, 3))
    gyro = rng.normal(0, 0.001, (1000, 3))
    found = detect(acc, gyro, 200.0)
    assert found.stance.all() and found.zv.mean() > 0.9 and found.rest.mean() > 0.9


def test_the_synthetic_stances_are_found_one_phase_each(loop):
    imu = loop["imu"]
    found = detect(imu.acc, imu.gyro, 200.0)
    zv, stance = found.zv, found.stance
    truth = np.zeros(len(imu.t), bool)
    for a, b in imu.stance:
        truth |= (imu.t >= a - 0.005) & (imu.t <= b + 0.005)  # within a sample
    swings = imu.stance[1:, 0] - imu.stance[:-1, 1]  # the synthetic walker's swings after stops are shorter
    assert len(runs(stance)[0]) == len(imu.stance) - np.sum(swings < DetectorParams().min_swing_s)
    assert (zv & ~truth).sum() == 0  # no zero velocity while the foot moves
    assert (zv & truth).sum() > 0.5 * truth.sum()


def test_the_detector_has_no_absolute_level(loop):
    """A rougher gait or another sensor scales the statistic: the flags follow it (ARED, which has no
    accelerometer term, scales exactly with the square of the angular rates)."""
    imu = loop["imu"]
    params = DetectorParams(statistic="ared")
    one, three = detect(imu.acc, imu.gyro, 200.0, params), detect(imu.acc, 3.0 * imu.gyro, 200.0, params)
    assert np.array_equal(one.stance, three.stance) and np.array_equal(one.zv, three.zv)
    stat = shoe(imu.acc, imu.gyro, 5)
    assert np.allclose(adaptive_threshold(20.0 * stat, 200.0, 1.5, 0.3, 0.0), 20.0 * adaptive_threshold(stat, 200.0, 1.5, 0.3, 0.0))
    assert np.isclose(stance_floor(20.0 * stat, 200.0, 1.5), 20.0 * stance_floor(stat, 200.0, 1.5))


def test_shoe_statistic_is_large_in_swing_small_at_rest(loop):
    imu = loop["imu"]
    stat = shoe(imu.acc, imu.gyro, 5)
    mid = (imu.stance[1:, 0] + imu.stance[:-1, 1]) / 2  # middle of each swing
    swing = stat[np.searchsorted(imu.t, mid)]
    rest = stat[np.searchsorted(imu.t, imu.stance[:, :].mean(axis=1))]
    assert np.median(swing) > 100 * np.median(rest)


def test_ared_matches_the_datasets_tuned_flags(datasets_dir):
    m = sio.loadmat(datasets_dir / "foot-imu" / "vicon" / "2017-11-22-11-22-46.mat")
    zv = ared(m["imu"][:, 3:], 5) < m["G_ared_opt"][0, 0]
    assert (zv == m["zv_ared_opt"][0].astype(bool)).mean() > 0.98


def test_short_gaps_are_closed():
    flags = np.array([1, 0, 1, 1, 0, 0, 0, 1, 0, 1], bool)
    assert close_gaps(flags, 2).astype(int).tolist() == [1, 1, 1, 1, 0, 0, 0, 1, 1, 1]
    assert np.array_equal(close_gaps(flags, 0), flags)


def test_rest_is_found_at_the_stops_with_the_sensors_noise(loop):
    imu = loop["imu"]
    found = detect(imu.acc, imu.gyro, 200.0)
    rest, stance = found.rest, found.stance
    assert np.isclose(found.gyro_noise, 0.002, rtol=0.25)  # the synthetic gyro's white noise, rad/s
    long_stops = [(a, b) for a, b in imu.stance if b - a > 2.0]
    assert len(long_stops) == 8
    for a, b in long_stops:
        assert rest[(imu.t > a + 0.5) & (imu.t < b - 0.5)].mean() > 0.9
    assert not (rest & ~stance).any()
    assert rest.sum() < 0.5 * stance.sum()  # the stances within the gait are no rest


def test_every_annotated_stride_of_a_real_walk_is_found_once(datasets_dir):
    """Nontraining walk 11 (29 annotated strides, no parameter chosen on it)."""
    m = sio.loadmat(datasets_dir / "foot-imu" / "nontraining" / "SensorConnectData_11_LLIO_nontraining_data.mat")
    stance = detect(m["imu_data"][:, :3], m["imu_data"][:, 3:], 200.0).stance
    counts = stride_scores(stance, m["strideIndex"].ravel(), tolerance=20)
    assert counts == {"found": 29, "annotated": 29, "detected": 29}


def test_stride_scores_match_each_phase_once():
    stance = np.zeros(100, bool)
    stance[10:20] = stance[40:50] = stance[70:75] = True
    counts = stride_scores(stance, np.array([19, 21, 52, 90]), tolerance=3)
    assert counts == {"found": 2, "annotated": 4, "detected": 3}  # 21 falls in the used phase 10-20
    assert f1_score(**counts) == {"precision": 2 / 3, "recall": 0.5, "f1": 2 * (2 / 3 * 0.5) / (2 / 3 + 0.5)}
