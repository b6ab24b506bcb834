"""The pose graph: Gauss-Newton with a Huber loss, and pruning of loops that disagree with the rest."""

import numpy as np

from h4lo.geometry import compose, relative
from h4lo.slam.backend import optimise_graph, optimise_pruned


def _square_walk() -> np.ndarray:
    """Twice around a 10 x 10 m square, a pose every 0.25 m (N, 3)."""
    side = np.linspace(0, 10, 40, endpoint=False)
    legs = [np.column_stack([side, np.zeros(40), np.zeros(40)]),
            np.column_stack([np.full(40, 10.0), side, np.full(40, np.pi / 2)]),
            np.column_stack([10 - side, np.full(40, 10.0), np.full(40, np.pi)]),
            np.column_stack([np.zeros(40), 10 - side, np.full(40, -np.pi / 2)])]
    return np.vstack(legs * 2)


def _graph(truth: np.ndarray, wrong_loop: bool):
    """Odometry with a yaw bias, correct loops from lap 2 to lap 1, optionally one loop 1.5 m off."""
    n = len(truth)
    odo = relative(truth[:-1], truth[1:])
    odo[:, 2] += np.radians(0.1)
    lap = n // 2
    loops_i = np.arange(0, lap, 16)
    loops_j = loops_i + lap
    z_loop = relative(truth[loops_i], truth[loops_j])
    if wrong_loop:
        loops_i, loops_j = np.r_[loops_i, 70], np.r_[loops_j, 70 + lap]
        z_loop = np.vstack([z_loop, relative(truth[70], compose(truth[70 + lap], [1.5, 0.0, 0.0]))])
    ei = np.r_[np.arange(n - 1), loops_i]
    ej = np.r_[np.arange(1, n), loops_j]
    z = np.vstack([odo, z_loop])
    sqrt_info = np.vstack([np.tile([50.0, 50.0, 115.0], (n - 1, 1)), np.tile([20.0, 20.0, 57.0], (len(loops_i), 1))])
    is_loop = np.r_[np.zeros(n - 1, bool), np.ones(len(loops_i), bool)]
    huber = np.where(is_loop, 2.0, np.inf)
    x0 = [truth[0]]
    for d in odo:
        x0.append(compose(x0[-1], d))
    return np.array(x0), ei, ej, z, sqrt_info, huber, is_loop


def _error(x: np.ndarray, truth: np.ndarray) -> float:
    return float(np.max(np.hypot(*(x[:, :2] - truth[:, :2]).T)))


def test_consistent_loops_remove_the_drift_and_none_is_pruned():
    truth = _square_walk()
    x0, ei, ej, z, sqrt_info, huber, is_loop = _graph(truth, wrong_loop=False)
    x, pruned = optimise_pruned(x0, ei, ej, z, sqrt_info, huber, is_loop, prune=4.0)
    assert _error(x0, truth) > 2.0
    assert _error(x, truth) < 0.1 * _error(x0, truth)
    assert not pruned.any()


def test_a_loop_that_disagrees_with_the_others_is_pruned():
    truth = _square_walk()
    consistent, _ = optimise_pruned(*_graph(truth, wrong_loop=False), prune=4.0)
    x0, ei, ej, z, sqrt_info, huber, is_loop = _graph(truth, wrong_loop=True)
    huber_only = optimise_graph(x0, ei, ej, z, sqrt_info, huber)
    x, pruned = optimise_pruned(x0, ei, ej, z, sqrt_info, huber, is_loop, prune=4.0)
    assert np.flatnonzero(pruned).tolist() == [len(ei) - 1]
    assert _error(huber_only, consistent) > 0.05  # the Huber loss alone still lets the wrong loop bend the path
    assert _error(x, consistent) < 0.01
    same, none = optimise_pruned(x0, ei, ej, z, sqrt_info, huber, is_loop, prune=0.0)
    assert not none.any() and np.allclose(same, huber_only)


def test_wrong_loops_that_pull_the_right_ones_off_are_pruned_alone():
    """Four loops slid 2-3.5 m along one side drag the right loops beside them above the threshold
    too; pruning the worst first (and taking back what then agrees) drops only the wrong four."""
    truth = _square_walk()
    consistent, _ = optimise_pruned(*_graph(truth, wrong_loop=False), prune=4.0)
    x0, ei, ej, z, sqrt_info, huber, is_loop = _graph(truth, wrong_loop=False)
    lap, n_right = len(truth) // 2, int(is_loop.sum())
    for i, slide in [(60, 2.0), (64, 2.5), (70, 3.0), (76, 3.5)]:
        ei, ej = np.r_[ei, i], np.r_[ej, i + lap]
        z = np.vstack([z, relative(truth[i], compose(truth[i + lap], [slide, 0.0, 0.0]))])
        sqrt_info, huber, is_loop = np.vstack([sqrt_info, [20.0, 20.0, 57.0]]), np.r_[huber, 2.0], np.r_[is_loop, True]
    x, pruned = optimise_pruned(x0, ei, ej, z, sqrt_info, huber, is_loop, prune=4.0)
    first_loop = len(ei) - int(is_loop.sum())
    assert (np.flatnonzero(pruned) - first_loop).tolist() == [n_right, n_right + 1, n_right + 2, n_right + 3]
    assert _error(x, consistent) < 0.01


def test_the_own_solver_reaches_gtsams_solution():
    """GTSAM's Levenberg-Marquardt on the same factors (BetweenFactorPose2, Huber on the loops, node
    0 held) finds the same poses: the own solver, 3-15x faster on the benchmark graphs
    (docs/benchmarks/slam.md), is kept because it does not give up accuracy for it."""
    import gtsam

    x0, ei, ej, z, sqrt_info, huber, _ = _graph(_square_walk(), wrong_loop=True)
    own = optimise_graph(x0, ei, ej, z, sqrt_info, huber, iterations=50)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for k, p in enumerate(x0):
        values.insert(k, gtsam.Pose2(*p))
    graph.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(*x0[0]), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    for i, j, zz, w, k in zip(ei, ej, z, sqrt_info, huber):
        noise = gtsam.noiseModel.Diagonal.Sigmas(1.0 / w)
        if np.isfinite(k):
            noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), noise)
        graph.add(gtsam.BetweenFactorPose2(int(i), int(j), gtsam.Pose2(*zz), noise))
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(50)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
    ref = np.array([[ref.atPose2(k).x(), ref.atPose2(k).y(), ref.atPose2(k).theta()] for k in range(len(x0))])
    assert np.abs(own[:, :2] - x0[:, :2]).max() > 0.5  # the loops did move the poses
    assert np.abs(own[:, :2] - ref[:, :2]).max() < 2e-3
    assert np.abs(np.angle(np.exp(1j * (own[:, 2] - ref[:, 2])))).max() < np.radians(0.05)
