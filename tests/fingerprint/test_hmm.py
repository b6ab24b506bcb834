"""HMM inference against brute force on a tiny model; missing-AP marginalisation; hmmlearn."""
import itertools

import numpy as np
from scipy.stats import norm

from h4lo.fingerprint.hmm import HmmFingerprints, HmmParams, forward_backward, transitions, viterbi
from h4lo.fingerprint.knn import KnnFingerprints, KnnParams
from h4lo.fingerprint.model import RadioMap, emission_loglik, explained

STAY, JUMP, BIN = 0.6, 0.05, 0.5


def tiny_model() -> RadioMap:
    """Three states in a row (0-1-2), two access points."""
    mean = np.array([[-50.0, -80.0], [-65.0, -65.0], [-80.0, -50.0]])
    std = np.array([[4.0, 5.0], [3.0, 6.0], [5.0, 4.0]])
    return RadioMap(["a", "b"], np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]), np.zeros(3, int),
                    np.array([[0, 1], [1, 2]]), mean, std, np.full((3, 2), 10.0), np.array([5.0, 2.0, 3.0]))


def brute_force(obs, dt, rm):
    """Enumerate every state path with the model written out from its definition."""
    S, T = rm.n_states, len(obs)
    prior = (rm.occupancy + 1) / (rm.occupancy + 1).sum()
    nbrs = {0: [1], 1: [0, 2], 2: [1]}

    def trans(i, j, d):
        k = d / BIN
        eps = 1 - (1 - JUMP) ** k
        p = (1 - eps) * STAY ** k if i == j else 0.0
        if j in nbrs[i]:
            p += (1 - eps) * (1 - STAY ** k) / len(nbrs[i])
        return p + eps * prior[j]

    def emit(t, s):
        return np.prod([norm.pdf(o, rm.mean[s, a], rm.std[s, a]) for a, o in enumerate(obs[t]) if np.isfinite(o)])

    post = np.zeros((T, S))
    best, best_p, total = None, -1.0, 0.0
    for path in itertools.product(range(S), repeat=T):
        p = prior[path[0]] * emit(0, path[0])
        for t in range(1, T):
            p *= trans(path[t - 1], path[t], dt[t]) * emit(t, path[t])
        total += p
        post[np.arange(T), path] += p
        if p > best_p:
            best, best_p = path, p
    return post / total, np.array(best), np.log(total)


def test_forward_backward_and_viterbi_match_brute_force():
    rm = tiny_model()
    obs = np.array([[-52, -79], [-60, np.nan], [np.nan, -66], [-79, -52], [-75, -55.0]])
    dt = np.array([0.0, 0.5, 1.5, 0.5, 4.0])  # uneven steps, one long gap
    new = np.r_[True, np.zeros(4, bool)]
    ll, _, _ = emission_loglik(obs, rm, dtype=np.float64)
    tr = transitions(rm, dt, new, STAY, JUMP, BIN)
    post, logp = forward_backward(ll, tr)
    bf_post, bf_path, bf_logp = brute_force(obs, dt, rm)
    np.testing.assert_allclose(post, bf_post, rtol=1e-9, atol=1e-12)
    assert abs(logp - bf_logp) < 1e-9
    np.testing.assert_array_equal(viterbi(ll, tr), bf_path)
    np.testing.assert_allclose(tr.dense(2).sum(axis=1), 1.0)


def test_missing_access_point_is_marginalised_not_imputed():
    rm = tiny_model()
    obs = np.array([[-66.0, np.nan]])
    ll, _, n_heard = emission_loglik(obs, rm)
    only_a = RadioMap(["a"], rm.centres, rm.floor, rm.adjacency, rm.mean[:, :1], rm.std[:, :1], rm.n[:, :1],
                      rm.occupancy)
    ll_a, _, _ = emission_loglik(obs[:, :1], only_a)
    np.testing.assert_allclose(ll, ll_a)
    np.testing.assert_allclose(ll[0], norm.logpdf(-66.0, rm.mean[:, 0], rm.std[:, 0]))
    assert n_heard.tolist() == [1]
    imputed, _, _ = emission_loglik(np.array([[-66.0, -100.0]]), rm)
    assert np.argmax(ll[0]) == 1 and np.argmax(imputed[0]) != 1  # imputing "weak" would pull to state 0


def test_float32_emissions_agree_with_float64():
    rng = np.random.default_rng(4)
    S, A = 40, 300
    mean = rng.uniform(-95, -40, (S, A))
    rm = RadioMap([f"a{i}" for i in range(A)], rng.uniform(0, 50, (S, 2)), np.zeros(S, int), np.empty((0, 2), int),
                  mean, rng.uniform(3, 9, (S, A)), np.ones((S, A)), np.ones(S), rng.uniform(0.05, 0.95, (S, A)))
    obs = mean[rng.integers(0, S, 50)] + rng.normal(0, 5, (50, A))
    obs[rng.random(obs.shape) < 0.4] = np.nan
    for missing in ("ignore", "detect"):
        single, best32, _ = emission_loglik(obs, rm, missing)
        double, best64, _ = emission_loglik(obs, rm, missing, dtype=np.float64)
        assert single.dtype == np.float32
        np.testing.assert_allclose(single, double, rtol=0, atol=2e-3 * np.abs(double).max() / 1e3)
        np.testing.assert_allclose(best32, best64, rtol=1e-4)


def test_hmmlearn_engine_agrees_with_sparse_engine_on_even_steps():
    rng = np.random.default_rng(1)
    rm = tiny_model()
    truth = np.repeat([0, 1, 2, 1], 6)
    obs = rng.normal(rm.mean[truth], rm.std[truth])
    obs[rng.random(obs.shape) < 0.2] = np.nan
    dt = np.r_[0.0, np.full(len(obs) - 1, BIN)]
    new = np.r_[True, np.zeros(len(obs) - 1, bool)]
    params = dict(bin_s=BIN, stay=STAY, jump=JUMP, estimate="viterbi")
    a = HmmFingerprints().infer(obs, dt, new, rm, HmmParams(**params, engine="sparse"))
    b = HmmFingerprints().infer(obs, dt, new, rm, HmmParams(**params, engine="hmmlearn"))
    np.testing.assert_array_equal(a["viterbi_state"], b["viterbi_state"])
    np.testing.assert_allclose(a["mean_x"], b["mean_x"], atol=1e-9)
    assert abs(a["loglik"][0] - b["loglik"][0]) < 1e-6
    assert np.mean(a["viterbi_state"] == truth) > 0.8


def test_unexplained_observations_are_flagged():
    rm = tiny_model()
    obs = np.array([[-50.0, -80.0], [-119.0, -119.0], [np.nan, np.nan]])
    d2 = emission_loglik(obs, rm)[1]
    assert explained(d2, np.isfinite(obs).sum(1), 4.0).tolist() == [True, False, False]
    est = KnnFingerprints().infer(obs, None, None, rm, KnnParams(k=1))
    assert est["state"][0] == 0 and est["explained"].tolist() == [True, False, False]


def test_path_loss_prior_for_unmeasured_states():
    from h4lo.fingerprint.model import TAG_HEIGHT, path_loss_prior, train_radio_map

    centres = np.column_stack([np.arange(10.0), np.zeros(10)])
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0], [9.0, -1.0, TAG_HEIGHT + 1.5, 0]])
    d = np.hypot(np.linalg.norm(centres[:, None] - ap[None, :, :2], axis=2), ap[None, :, 2] - TAG_HEIGHT)
    truth = np.array([-40.0, -45.0]) - 10 * 2.2 * np.log10(d)     # one exponent per building
    n = np.full((10, 2), 5.0)
    n[6:] = 0.0                                    # states 6-9 never measured
    pred, resid, _ = path_loss_prior(centres, np.zeros(10, int), ap, np.where(n > 0, truth, 0.0), n)
    np.testing.assert_allclose(pred, truth, atol=1e-9)
    assert np.all(resid < 1e-12)
    # In a radio map, unmeasured states far from measured neighbours get the path-loss mean.
    rng = np.random.default_rng(0)
    state = np.repeat(np.arange(6), 20)
    obs = truth[state] + rng.normal(0, 2, (len(state), 2))
    adj = np.column_stack([np.arange(9), np.arange(1, 10)])
    rm = train_radio_map(obs, state, centres, np.zeros(10, int), adj, ["a", "b"], 1.0, 3.0, ap)
    np.testing.assert_allclose(rm.mean[8:], truth[8:], atol=1.5)
    no_prior = train_radio_map(obs, state, centres, np.zeros(10, int), adj, ["a", "b"], 1.0, 3.0)
    assert np.abs(no_prior.mean[9] - truth[9]).max() > 3.0   # the global mean is far off there


def test_path_loss_exponent_is_the_buildings():
    """Access point b is measured at two states near it only, its means 1 dB off the truth (body,
    shadowing): its own exponent would extrapolate that slope across the floor; the building's
    exponent, learned from a's states over the whole row, predicts b's far states."""
    from h4lo.fingerprint.model import TAG_HEIGHT, path_loss_prior

    centres = np.column_stack([np.arange(20.0), np.zeros(20)])
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0], [19.0, 1.0, TAG_HEIGHT + 1.0, 0]])
    d = np.hypot(np.linalg.norm(centres[:, None] - ap[None, :, :2], axis=2), 1.0)
    truth = np.array([-40.0, -45.0]) - 20.0 * np.log10(d)
    n = np.zeros((20, 2))
    n[:, 0] = 5.0
    n[[17, 18], 1] = 5.0
    mean = np.where(n > 0, truth, 0.0)
    mean[17, 1] += 1.0
    mean[18, 1] -= 1.0
    pred, _, _ = path_loss_prior(centres, np.zeros(20, int), ap, mean, n)
    assert np.abs(pred[:10, 1] - truth[:10, 1]).max() < 1.0
    slope = np.polyfit(-10 * np.log10(d[[17, 18], 1]), mean[[17, 18], 1], 1)      # b's own exponent
    assert np.abs(np.polyval(slope, -10 * np.log10(d[:10, 1])) - truth[:10, 1]).max() > 5.0


def test_path_loss_prior_learns_the_floor_loss():
    """Two floors of 10 states each; access point a on floor 0 heard on both (18 dB through the
    floor), b on floor 1 heard there only. Floor 1 is measured at states 0-4 only: the fit
    predicts the unmeasured floor-1 states from distance and the learned floor loss, and b's
    floor loss is a's; one fit over both floors without the floor term cannot."""
    from h4lo.fingerprint.model import TAG_HEIGHT, path_loss_prior

    centres = np.tile(np.column_stack([np.arange(10.0), np.zeros(10)]), (2, 1))
    floor = np.repeat([0, 1], 10)
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0], [9.0, 1.0, TAG_HEIGHT + 1.0, 1]])
    d = np.hypot(np.linalg.norm(centres[:, None] - ap[None, :, :2], axis=2), 1.0)
    truth = np.array([-40.0, -45.0]) - 10 * 2.5 * np.log10(d) - 18.0 * np.abs(floor[:, None] - ap[None, :, 3])
    n = np.full((20, 2), 5.0)
    n[15:, 0] = 0.0                                # floor 1 beyond state 4 never measured
    n[:10, 1] = 0.0                                # b never heard from floor 0
    pred, resid, _ = path_loss_prior(centres, floor, ap, np.where(n > 0, truth, 0.0), n)
    np.testing.assert_allclose(pred[n[:, 0] == 0, 0], truth[n[:, 0] == 0, 0], atol=1e-6)
    np.testing.assert_allclose(pred[:10, 1], truth[:10, 1], atol=1e-6)
    assert np.all(resid < 1e-9)
    seen = n[:, 0] > 0
    plain = np.polyfit(-10 * np.log10(d[seen, 0]), truth[seen, 0], 1)
    assert np.abs(np.polyval(plain, -10 * np.log10(d[15:, 0])) - truth[15:, 0]).max() > 5.0


def test_spatial_kernel_prior_borrows_residuals_from_measured_neighbours():
    from h4lo.fingerprint.model import TAG_HEIGHT, train_radio_map

    # A row of 12 states, one access point; the true map is the path-loss trend plus a local
    # +8 dB bump around states 5-7 (say, a doorway) that the trend cannot represent.
    centres = np.column_stack([np.arange(12.0) * 0.5, np.zeros(12)])
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0]])
    d = np.hypot(np.linalg.norm(centres - ap[0, :2], axis=1), 1.0)
    truth = -40.0 - 20.0 * np.log10(d)
    truth[5:8] += 8.0
    measured = np.array([0, 1, 2, 5, 7, 10, 11])  # 3, 4, 6, 8, 9 never measured
    rng = np.random.default_rng(1)
    state = np.repeat(measured, 30)
    obs = (truth[state] + rng.normal(0, 1.0, len(state)))[:, None]
    no_adj = np.empty((0, 2), np.int64)            # no neighbour prior: only the far prior counts
    args = (obs, state, centres, np.zeros(12, int), no_adj, ["a"], 1.0, 3.0, ap)
    trend = train_radio_map(*args)
    kernel = train_radio_map(*args, smooth_m=0.5)
    # State 6 lies between the two measured bump states: the kernel carries the bump over.
    assert abs(kernel.mean[6, 0] - truth[6]) < 2.0 < abs(trend.mean[6, 0] - truth[6])
    # Measured states keep (essentially) their own means either way.
    np.testing.assert_allclose(kernel.mean[measured, 0], trend.mean[measured, 0], atol=1.5)
    # Far from every measurement the kernel prior falls back to the trend, with its variance.
    far = np.column_stack([[30.0], [0.0]])
    c2 = np.vstack([centres, far])
    k2 = train_radio_map(obs, state, c2, np.zeros(13, int), no_adj, ["a"], 1.0, 3.0, ap, smooth_m=0.5)
    t2 = train_radio_map(obs, state, c2, np.zeros(13, int), no_adj, ["a"], 1.0, 3.0, ap)
    assert abs(k2.mean[12, 0] - t2.mean[12, 0]) < 0.1 and abs(k2.std[12, 0] - t2.std[12, 0]) < 0.1
    # trend_var widens the states that lean on the path-loss trend (the bump is its residual),
    # not those whose prior comes from measured neighbours.
    chain = np.column_stack([np.arange(11), np.arange(1, 12)])
    w1, w4 = (train_radio_map(obs, state, c2, np.zeros(13, int), chain, ["a"], 1.0, 3.0, ap, trend_var=v)
              for v in (1.0, 4.0))
    assert w4.std[12, 0] > 1.5 * w1.std[12, 0]
    np.testing.assert_allclose(w4.std[[0, 1, 2, 10, 11], 0], w1.std[[0, 1, 2, 10, 11], 0])
    # Other floors do not borrow.
    k3 = train_radio_map(obs, state, centres, np.r_[np.zeros(6, int), 1, np.zeros(5, int)], no_adj, ["a"], 1.0, 3.0,
                         ap, smooth_m=0.5)
    assert abs(k3.mean[6, 0] - trend.mean[6, 0]) < 0.1


def test_receivers_become_channels_with_the_access_points_position():
    from h4lo.fingerprint.data import receiver_channels

    rows = {"t": np.array([1.0, 1.1, 1.2]), "ap": np.array(["3", "3", "4"]), "rx": np.array(["1", "2", "1"]),
            "rssi": np.array([-60.0, -52.0, -70.0])}
    split = receiver_channels(rows, True)
    assert split["ap"].tolist() == ["3/rx1", "3/rx2", "4/rx1"] and rows["ap"].tolist() == ["3", "3", "4"]
    assert receiver_channels(rows, False) is rows
    no_rx = {k: v for k, v in rows.items() if k != "rx"}
    assert receiver_channels(no_rx, True) is no_rx
