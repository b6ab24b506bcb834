import numpy as np

from h4lo_actionslam import eskf
from h4lo_actionslam.deadreckoning import dead_reckon
from h4lo_actionslam.ins import HdeParams, InsParams, filter_inputs, initial_attitude, run_ins
from h4lo_actionslam.steps import extract_steps
from h4lo_actionslam.synth import loop_walk, synthesise
from h4lo_actionslam.zupt import detect


def static_imu(n=4000, gyro_bias=(0.0, 0.0, 0.0), seed=1):
    """20 s at 200 Hz of a tilted sensor at rest."""
    rng = np.random.default_rng(seed)
    f = initial_attitude(np.array([1.0, -2.0, 9.5])).T @ np.array([0.0, 0.0, 9.8])
    acc = f + rng.normal(0, 0.02, (n, 3))
    gyro = np.asarray(gyro_bias) + rng.normal(0, 0.002, (n, 3))
    return np.arange(n) / 200.0, acc, gyro


def test_static_imu_does_not_drift():
    t, acc, gyro = static_imu()
    ins = run_ins(t, acc, gyro, detect(acc, gyro, 200.0).zv)
    assert np.abs(ins.position).max() < 0.005
    assert np.abs(ins.velocity).max() < 0.01


def test_static_imu_without_zupt_drifts_away():
    t, acc, gyro = static_imu()
    acc[200:] += 0.05  # a 5 cm/s² bias appears after the first second
    free = run_ins(t, acc, gyro, np.zeros(len(t), bool))
    aided = run_ins(t, acc, gyro, np.ones(len(t), bool))
    assert np.linalg.norm(free.position[-1]) > 5.0
    assert np.linalg.norm(aided.position[-1]) < 0.01


def test_zero_angular_rate_at_rest_estimates_the_gyro_bias():
    bias = np.array([0.01, -0.02, 0.005])  # rad/s
    t, acc, gyro = static_imu(gyro_bias=bias)
    ones = np.ones(len(t), bool)
    with_zaru = run_ins(t, acc, gyro, ones, rest=ones, rest_noise=0.002)
    without = run_ins(t, acc, gyro, ones)
    assert np.abs(with_zaru.bias[-1, 3:] - bias).max() < 1e-3
    assert abs(with_zaru.yaw[-1]) < np.radians(0.2) < abs(without.yaw[-1])  # 0.005 rad/s for 20 s: 5.7°
    assert np.allclose(run_ins(t, acc, gyro, ones, rest=ones, rest_noise=0.002, params=InsParams(zaru=False)).yaw,
                       without.yaw)


def test_one_known_stride():
    t = np.arange(0.0, 4.0, 0.05)
    x = np.clip((t - 1.0) * 1.3 / 0.7, 0.0, 1.3)  # one 1.3 m stride in 0.7 s, at rest before and after
    xyz = np.column_stack([x * np.cos(0.5), x * np.sin(0.5), np.zeros(len(t))])
    imu = synthesise(t, xyz, stride_s=0.7, max_stride=1.3, acc_noise=0.005, gyro_noise=0.0005)
    found = detect(imu.acc, imu.gyro, 200.0)
    steps = extract_steps(run_ins(imu.t, imu.acc, imu.gyro, found.zv, found.stance))
    assert len(steps) == 2
    assert abs(steps.length[1] - 1.3) < 0.01
    assert abs(steps.dz[1]) < 0.01
    # the INS starts with yaw 0 along the foot's x axis, which points along the stride
    assert abs(steps.heading[1]) < np.radians(0.5)


def test_walk_reproduces_the_footfalls(loop):
    steps, imu = loop["steps"], loop["imu"]
    ff = imu.footfalls - imu.footfalls[0]
    at_step = ff[np.searchsorted(imu.stance[:, 1], steps.t - 1e-6)]  # the footfall whose stance holds the step
    # the gyro bias bends the path; the first lap (about 32 m) stays within 0.5 m
    first = np.linalg.norm(steps.position[:, :2] - at_step[:, :2], axis=1)[steps.t < 30.0]
    assert len(first) > 20 and first.max() < 0.5
    assert np.isclose(steps.length[1:].sum(), np.linalg.norm(np.diff(ff[:, :2], axis=0), axis=1).sum(), rtol=0.01)


def test_heuristic_drift_elimination_holds_the_heading_of_a_rectangular_walk():
    t, xyz = loop_walk(laps=4)  # without ZARU at the first rest, the gyro bias stays unobserved but by HDE
    imu = synthesise(t, xyz, gyro_bias=(0.0, 0.0, 0.005), seed=4)
    truth = imu.footfalls[:, :2] - imu.footfalls[0, :2]
    errors = {}
    for directions in (0, 4):
        params = InsParams(zaru=False, hde=HdeParams(directions=directions))
        track = dead_reckon(imu.t, imu.acc, imu.gyro, ins=params)
        xy = track.steps.position[:, :2]
        errors[directions] = np.linalg.norm(xy[-1] - truth[len(xy) - 1])
        assert (track.ins.hde_updates > 40) == (directions == 4)
    assert errors[0] > 2.0 and errors[4] < 0.2 * errors[0], errors


def test_the_compiled_loop_is_its_python_source():
    t, xyz = loop_walk(laps=1)
    imu = synthesise(t, xyz, gyro_bias=(0.0, 0.0, 0.005), seed=4)
    n = 2500  # 12.5 s, a corner with HDE updates
    found = detect(imu.acc, imu.gyro, 200.0)
    args = filter_inputs(imu.t[:n], imu.acc[:n], imu.gyro[:n], found.zv[:n], found.stance[:n], found.rest[:n],
                         found.gyro_noise, InsParams(hde=HdeParams(learn_steps=2)))
    compiled, python = eskf.run_filter(*args), eskf.run_filter.py_func(*args)
    assert compiled[4] > 0  # HDE updates happened
    for a, b in zip(compiled, python):
        assert np.allclose(a, b, equal_nan=True)
