"""The numeric parts of the figures: radio-map regression, error per state, stream rates."""

import numpy as np
import pytest

from h4lo.report.figures import errors, radio, streams, style


def test_gp_recovers_a_smooth_radio_field():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 10, size=(3000, 2))
    field = lambda p: -50 - 20 * np.log10(1 + np.linalg.norm(p - [3, 7], axis=1))
    cells = radio.bin_samples(xy, field(xy) + rng.normal(0, 3, len(xy)), cell=0.5)
    assert cells.count.sum() == 3000 and len(cells.mean) <= 400
    grid = rng.uniform(1, 9, size=(200, 2))
    mean = radio.gp_regression(cells, grid, length_scale=2.0, noise_db=3.0)
    assert np.sqrt(np.mean((mean - field(grid)) ** 2)) < 1.5
    far = radio.gp_regression(cells, np.array([[40.0, 40.0]]), 2.0, 3.0)
    assert far[0] == pytest.approx(cells.mean.mean(), abs=0.01)  # back to the prior mean


def test_bin_samples_ignores_unheard():
    xy = np.array([[0.1, 0.1], [0.2, 0.3], [0.4, 0.2], [5.0, 5.0]])
    cells = radio.bin_samples(xy, np.array([-60.0, -70.0, np.nan, -80.0]), cell=1.0)
    assert sorted(cells.mean.tolist()) == [-80.0, -65.0]
    assert sorted(cells.count.tolist()) == [1, 2]


def test_strongest_cells_keeps_best_sampled():
    cells = radio.Cells(np.arange(10.0).reshape(5, 2), np.arange(5.0), np.array([1, 9, 3, 7, 5]))
    kept = radio.strongest_cells(cells, 2)
    assert kept.count.tolist() == [9, 7]


def test_error_per_state_assigns_truth_to_nearest_state():
    states_xy = np.array([[0.0, 0.0], [10.0, 0.0], [20.0, 0.0]])
    truth = np.array([[1.0, 0.0], [-1.0, 0.5], [9.0, 0.0]])
    mean, count = errors.error_per_state(truth, np.array([1.0, 3.0, 5.0]), states_xy)
    assert count.tolist() == [2, 1, 0]
    assert mean[:2].tolist() == [2.0, 5.0] and np.isnan(mean[2])


def test_rates_per_stream():
    times = {"imu": np.arange(0, 20, 0.01), "rss": np.arange(0, 20, 1 / 3)}
    edges, rates = streams.rates(times, bin_s=5.0)
    assert len(edges) >= 5
    assert rates["imu"][:3] == pytest.approx([100, 100, 100], abs=0.5)
    assert rates["rss"][:3] == pytest.approx([3, 3, 3], abs=0.3)


def test_index_of_marks_unknown_ids():
    idx, found = style.index_of(np.array([7, 3, 9]), np.array([[3, 9], [9, 4]]))
    assert found.tolist() == [[True, True], [True, False]]
    assert idx[0].tolist() == [1, 2]


def test_state_at_times_matches_labels_by_time():
    labels = {"t": np.array([3.0, 1.0, 2.0, 2.0]), "state": np.array([7.0, 5.0, 6.0, 6.0])}
    state = errors.state_at_times(labels, np.array([1.0, 2.0, 3.0, 2.5]))
    assert state.tolist() == [5, 6, 7, -1]
    assert errors.state_at_times(None, np.array([1.0])) is None


def test_mean_by_state():
    mean = errors.mean_by_state(np.array([4, 4, 9, -1, 2]), np.array([1.0, 3.0, 5.0, 100.0, 7.0]),
                                np.array([2, 4, 9, 11]))
    assert mean[:3].tolist() == [7.0, 2.0, 5.0] and np.isnan(mean[3])


def test_shared_kernels_give_the_same_fields_as_one_regression_each():
    rng = np.random.default_rng(5)
    xy = rng.uniform(0, 8, size=(800, 2))
    left, top = xy * [0.5, 1], xy * [1, 0.5] + [0, 4]  # each heard over half the floor
    per_ap = {
        "a": radio.bin_samples(left, -60 - left[:, 0] + rng.normal(0, 2, 800), 0.5),
        "b": radio.bin_samples(top, -70 + top[:, 1] + rng.normal(0, 2, 800), 0.5),
    }
    grid = np.column_stack([a.ravel() for a in np.meshgrid(np.linspace(0, 8, 30), np.linspace(0, 8, 30))])
    fields = radio.radio_fields(per_ap, grid, 2.0, 4.0, mask_distance=0.6)
    for name, cells in per_ap.items():
        alone = radio.gp_regression(cells, grid, 2.0, 4.0)
        shown = np.isfinite(fields[name])
        assert 0.3 < shown.mean() < 1.0  # masked away from the measured cells
        assert np.allclose(fields[name][shown], alone[shown])


def test_pose_graph_draws_pruned_loops_apart_from_odometry_and_kept_loops():
    from h4lo.report.figures.pose_graph import pose_graph_figure

    ids = np.arange(6)
    x, y = np.arange(6.0), np.zeros(6)
    kinds = np.array(["odometry"] * 5 + ["loop", "pruned_loop"])
    fig = pose_graph_figure(ids, x, y, np.r_[ids[:-1], 0, 1], np.r_[ids[1:], 5, 4], kinds, "g")
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert labels == ["6 nodes", "5 odometry edges", "1 loop closures", "1 pruned loops"]
    segments = [len(c.get_segments()) for c in fig.axes[0].collections]
    assert sorted(segments) == [1, 1, 5]
