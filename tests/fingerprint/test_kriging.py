"""The kriging prior of the radio map: path-loss trend plus a spatially correlated residual."""
import numpy as np

from h4lo.fingerprint.model import GP_STATES, TAG_HEIGHT, gp_states, kriging_prior, train_radio_map


def field(length_m: float, xy: np.ndarray, seed: int) -> np.ndarray:
    """A zero-mean Gaussian field of std 4 dB with a squared-exponential correlation of ``length_m``."""
    d2 = np.sum((xy[:, None] - xy[None]) ** 2, axis=2)
    C = 16.0 * np.exp(-0.5 * d2 / length_m ** 2) + 1e-6 * np.eye(len(xy))
    return np.linalg.cholesky(C) @ np.random.default_rng(seed).standard_normal(len(xy))


def test_length_scale_by_marginal_likelihood_follows_the_field():
    # 4 access points over a 12 x 8 m grid of 0.5 m states, every state measured (n = 20):
    # the chosen length scale tracks the field's correlation length, short or long.
    g = np.arange(0.0, 12.0, 0.5)
    xy = np.array([(x, y) for x in g for y in np.arange(0.0, 8.0, 0.5)])
    n = np.full((len(xy), 4), 20.0)
    for true_length in (1.0, 4.0):
        r = np.column_stack([field(true_length, xy, s) for s in range(4)])
        _, _, chosen = kriging_prior(xy, np.zeros(len(xy), int), r, n, np.zeros_like(r), np.full(4, 1.0))
        assert 0.6 * true_length <= chosen <= 1.6 * true_length


def test_unmeasured_state_borrows_the_residual_of_measured_states_near_it_on_its_floor():
    # A corridor of states along y = 0 (measured) and a parallel row at y = 1 m with no data and no
    # adjacency to the corridor (a stretch walked once and held out): the trend misses a +8 dB
    # shadowing bump; kriging carries it over to the parallel row, the plain trend cannot.
    xs = np.arange(0.0, 10.0, 0.5)
    centres = np.vstack([np.column_stack([xs, np.zeros_like(xs)]), np.column_stack([xs, np.ones_like(xs)])])
    S = len(centres)
    ap = np.array([[0.0, 3.0, TAG_HEIGHT + 1.0, 0]])
    d = np.hypot(np.linalg.norm(centres - ap[0, :2], axis=1), 1.0)
    truth = -40.0 - 20.0 * np.log10(d) + 8.0 * np.exp(-0.5 * ((centres[:, 0] - 5.0) / 1.5) ** 2)
    measured = np.arange(len(xs))
    state = np.repeat(measured, 20)
    obs = (truth[state] + np.random.default_rng(2).normal(0, 2.0, len(state)))[:, None]
    chain = np.column_stack([np.arange(len(xs) - 1), np.arange(1, len(xs))])   # the corridor only
    args = (obs, state, centres, np.zeros(S, int), chain, ["a"], 5.0, 3.0, ap)
    plain, kriged = train_radio_map(*args), train_radio_map(*args, kriging=True)
    bump = len(xs) + np.flatnonzero(np.abs(xs - 5.0) < 1.0)          # the unmeasured row at the bump
    assert np.abs(kriged.mean[bump, 0] - truth[bump]).max() < 2.5
    assert np.abs(plain.mean[bump, 0] - truth[bump]).min() > 4.0
    # Far from every measurement (another floor's states here) the prior is the trend again, wide.
    other = train_radio_map(obs, state, centres, np.r_[np.zeros(len(xs), int), np.ones(len(xs), int)], chain,
                            ["a"], 5.0, 3.0, ap, kriging=True)
    plain_other = train_radio_map(obs, state, centres, np.r_[np.zeros(len(xs), int), np.ones(len(xs), int)], chain,
                                  ["a"], 5.0, 3.0, ap)
    np.testing.assert_allclose(other.mean[bump, 0], plain_other.mean[bump, 0], atol=0.5)
    assert np.all(other.std[bump, 0] > kriged.std[bump, 0])


def test_without_access_point_positions_kriging_changes_nothing():
    centres = np.column_stack([np.arange(6.0), np.zeros(6)])
    state = np.repeat([0, 2, 4], 10)
    obs = np.random.default_rng(3).normal(-60.0, 3.0, (len(state), 2))
    chain = np.column_stack([np.arange(5), np.arange(1, 6)])
    args = (obs, state, centres, np.zeros(6, int), chain, ["a", "b"], 5.0, 3.0, None)
    a, b = train_radio_map(*args), train_radio_map(*args, kriging=True)
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_array_equal(a.std, b.std)


def test_a_large_floor_is_kriged_from_a_spread_subset_of_its_measured_states():
    # 2,400 measured states of a 60 x 20 m floor (a long field of 3 m correlation): the process
    # conditions on GP_STATES of them spread over the floor, and still predicts held-out states
    # between them far better than the trend (0) does.
    xy = np.array([(x, y) for x in np.arange(0.0, 60.0, 0.5) for y in np.arange(0.0, 20.0, 0.5)])
    rng = np.random.default_rng(4)
    coarse = np.array([(x, y) for x in np.arange(-3.0, 63.0, 1.5) for y in np.arange(-3.0, 23.0, 1.5)])
    weights = field(3.0, coarse, 5)             # the field on a coarse grid, interpolated smoothly
    d2 = np.sum((xy[:, None] - coarse[None]) ** 2, axis=2)
    kernel = np.exp(-0.5 * d2 / 1.5 ** 2)
    truth = kernel @ weights / kernel.sum(axis=1)
    truth = 4.0 * truth / truth.std()
    held = rng.random(len(xy)) < 0.2
    n = np.where(held, 0.0, 10.0)[:, None]
    chosen = gp_states(np.flatnonzero(~held))
    assert len(chosen) == GP_STATES and np.ptp(xy[chosen, 0]) > 55.0 and np.ptp(xy[chosen, 1]) > 15.0
    mean, _, _ = kriging_prior(xy, np.zeros(len(xy), int), np.where(held, 0.0, truth)[:, None], n,
                               np.zeros((len(xy), 1)), np.array([1.0]))
    error = np.abs(mean[held, 0] - truth[held])
    assert np.sqrt(np.mean(error ** 2)) < 0.5 * truth[held].std()
