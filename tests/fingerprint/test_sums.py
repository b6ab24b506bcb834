"""The radio map from sufficient statistics added session by session is the one from all samples."""

import numpy as np

from h4lo.fingerprint.model import LabelledSums, radio_map_from_sums, train_radio_map


def test_sums_added_in_pieces_give_the_radio_map_of_all_samples_at_once():
    rng = np.random.default_rng(3)
    n_states, aps = 6, ["a", "b", "c", "d"]
    rss = np.where(rng.random((300, 4)) < 0.3, np.nan, rng.normal(-70, 6, (300, 4)))
    state = rng.integers(-1, n_states, 300)  # -1: unlabelled
    centres = np.column_stack([np.arange(n_states, dtype=float), np.zeros(n_states)])
    floor = np.zeros(n_states, int)
    adjacency = np.array([[i, i + 1] for i in range(n_states - 1)])
    sums = LabelledSums.empty(n_states)
    # three "sessions", the last hearing its access points in another column order and one less
    sums.add(rss[:100], state[:100], aps)
    sums.add(rss[100:200, [2, 0, 1, 3]], state[100:200], ["c", "a", "b", "d"])
    sums.add(rss[200:, :3], state[200:], aps[:3])
    assert sums.observations == 300 and sums.occupancy.sum() == int((state >= 0).sum())
    whole = rss.copy()
    whole[200:, 3] = np.nan  # what the last session did not hear
    once = train_radio_map(whole, state, centres, floor, adjacency, aps, 2.0, 3.0)
    pieces = radio_map_from_sums(sums.select(aps), centres, floor, adjacency, 2.0, 3.0)
    np.testing.assert_allclose(pieces.mean, once.mean, rtol=1e-12)
    np.testing.assert_allclose(pieces.std, once.std, rtol=1e-12)
    assert np.array_equal(once.n, pieces.n)


def test_an_access_point_heard_only_unlabelled_is_dropped_from_the_sums_model():
    sums = LabelledSums.empty(2)
    sums.add(np.array([[-60.0, np.nan], [-62.0, -70.0]]), np.array([0, -1]), ["a", "b"])
    centres = np.array([[0.0, 0.0], [1.0, 0.0]])
    rm = radio_map_from_sums(sums.select(["a", "b"]), centres, np.zeros(2, int), np.array([[0, 1]]), 2.0, 3.0)
    assert rm.aps == ["a"] and rm.dropped_aps == ("b",) and rm.mean.shape == (2, 1)
