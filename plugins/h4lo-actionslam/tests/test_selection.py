import numpy as np

from h4lo_actionslam.evaluation import AnnotatedWalk, heading_fit, stride_errors, walk_errors
from h4lo_actionslam.plugin import ZuptParams
from h4lo_actionslam.selection import (STRIDE_GRID, WIDE_GRID, WalkCosts, changes, choose, coordinate_search, get_path,
                                       leave_one_out, replace_path, start)
from h4lo_actionslam.synth import loop_walk, synthesise


def test_nested_parameters_are_replaced_by_dotted_name():
    p = replace_path(ZuptParams(), "ins.hde.sigma_deg", 7.0)
    assert p.ins.hde.sigma_deg == 7.0 and ZuptParams().ins.hde.sigma_deg != 7.0
    assert get_path(p, "ins.hde.sigma_deg") == 7.0 and changes(p, ZuptParams()) == {"ins.hde.sigma_deg": 7.0}


def test_the_search_starts_in_the_middle_of_every_grid():
    s = start()
    for path, values in {**STRIDE_GRID, **WIDE_GRID}.items():
        assert get_path(s, path) == values[len(values) // 2]


def test_coordinate_search_finds_the_minimum_of_a_separable_cost():
    grid = {"ins.sigma_acc": (0.01, 0.035, 0.1), "ins.hde.sigma_deg": (1.0, 2.0, 3.0, 5.0)}
    cost = lambda p: (p.ins.sigma_acc - 0.1) ** 2 + (p.ins.hde.sigma_deg - 2.0) ** 2  # noqa: E731
    best = coordinate_search(cost, ZuptParams(), grid)
    assert best.ins.sigma_acc == 0.1 and best.ins.hde.sigma_deg == 2.0


def test_stride_errors_after_the_heading_fit():
    truth = np.column_stack([np.arange(10.0), np.zeros(10)])
    est = truth @ np.array([[0.0, 1.0], [-1.0, 0.0]]) + 5.0  # turned by +90°, moved: turned back by −90°
    assert np.isclose(heading_fit(est, truth), -np.pi / 2)
    e = stride_errors(est, truth)
    assert e["mean"] < 1e-9 and e["distance"] == 9.0
    bent = est.copy()
    bent[-1] += 0.9
    assert np.isclose(stride_errors(bent, truth)["final_pct"], 100 * 0.9 * np.sqrt(2) / 9.0)


def test_leave_one_out_chooses_each_walk_without_it():
    """Three short synthetic walks with different gyro biases; every fold's set must come from the
    other two: it is the set chosen on those two walks alone."""
    walks = []
    for seed, bias in enumerate((0.0, 0.003, -0.003)):
        t, xyz = loop_walk(laps=1)
        imu = synthesise(t, xyz, gyro_bias=(0.0, 0.0, bias), seed=seed)
        idx = np.searchsorted(imu.t, imu.stance[:, 1]) - 1
        walks.append(AnnotatedWalk(str(seed), imu.t, imu.acc, imu.gyro, idx, imu.footfalls[:, :2]))
    costs = WalkCosts(walks)
    small = {"ins.hde.sigma_deg": (1.0, 10.0), "ins.sigma_zupt": (0.01, 0.1)}
    folds = leave_one_out(costs, small, {})
    for w in walks:
        others = [o.name for o in walks if o.name != w.name]
        assert folds[w.name] == choose(costs, others, small, {})
    assert walk_errors(walks[0], ZuptParams().detector, ZuptParams().ins)["found"] == len(walks[0].strides)
