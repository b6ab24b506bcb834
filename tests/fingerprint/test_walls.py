"""The multi-wall term of the path-loss prior: walls counted on the occupancy maps, their loss
fitted per building."""
import numpy as np

from h4lo.fingerprint.data import ap_positions, read_states
from h4lo.fingerprint.model import TAG_HEIGHT, path_loss_prior, train_radio_map
from h4lo.fingerprint.walls import wall_counts, walls_crossed
from h4lo.mapfiles import FREE, OCCUPIED, OccupancyMap


def corridor_map() -> OccupancyMap:
    """10 x 4 m at 5 cm: walls one cell thick at x = 3 m and x = 6 m, and at x = 8 m a wall
    speckled with one-cell gaps (one wall, not several)."""
    img = np.full((80, 200), FREE, np.uint8)         # rows from the top (max y)
    img[:, 60] = OCCUPIED
    img[:, 120] = OCCUPIED
    img[::2, 160] = OCCUPIED
    return OccupancyMap(img, 0.05, (0.0, 0.0))


def test_walls_are_counted_along_the_line_of_sight():
    occ = corridor_map()
    a = np.array([[1.0, 2.0]] * 5 + [[3.02, 2.0], [1.0, 0.5], [9.0, 2.0]])
    b = np.array([[2.0, 2.0], [4.0, 2.0], [7.0, 2.0], [9.0, 2.0], [7.0, 3.9], [4.0, 2.0], [12.0, 0.5], [1.0, 2.0]])
    # the line from inside a wall (an access point on it) does not count that wall; off the map is no wall
    assert walls_crossed(occ, a, b).tolist() == [0, 1, 2, 3, 2, 0, 3, 3]


def test_wall_loss_is_fitted_and_predicts_states_behind_walls():
    """Two access points along a row of 20 states behind 0-3 walls (6 dB each); the states
    beyond x = 10 m (behind the most walls) are never measured: the fit with the walls predicts
    them, the log-distance trend alone cannot; walls that explain nothing (a loss that would fit
    <= 0) leave the trend as it was."""
    centres = np.column_stack([np.arange(20.0), np.zeros(20)])
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0], [19.0, 1.0, TAG_HEIGHT + 1.0, 0]])
    walls = np.column_stack([centres[:, 0] // 5, (19 - centres[:, 0]) // 7]).astype(float)
    d = np.hypot(np.linalg.norm(centres[:, None] - ap[None, :, :2], axis=2), 1.0)
    truth = np.array([-40.0, -45.0]) - 20.0 * np.log10(d) - 6.0 * walls
    n = np.full((20, 2), 5.0)
    n[11:, 0] = 0.0
    n[:4, 1] = 0.0
    mean = np.where(n > 0, truth, 0.0)
    pred, resid, w = path_loss_prior(centres, np.zeros(20, int), ap, mean, n, walls)
    assert abs(w - 6.0) < 1e-6 and np.all(resid < 1e-9)
    np.testing.assert_allclose(pred, truth, atol=1e-6)
    plain, _, w0 = path_loss_prior(centres, np.zeros(20, int), ap, mean, n)
    assert w0 == 0.0 and np.abs(plain[11:, 0] - truth[11:, 0]).max() > 3.0
    gain = np.array([-40.0, -45.0]) - 20.0 * np.log10(d) + 6.0 * walls      # "walls" that amplify
    pred, _, w = path_loss_prior(centres, np.zeros(20, int), ap, np.where(n > 0, gain, 0.0), n, walls)
    reference, _, _ = path_loss_prior(centres, np.zeros(20, int), ap, np.where(n > 0, gain, 0.0), n)
    assert w == 0.0
    np.testing.assert_allclose(pred, reference)


def test_radio_map_takes_the_walls_into_the_prior_of_unmeasured_states():
    centres = np.column_stack([np.arange(20.0), np.zeros(20)])
    ap = np.array([[0.0, 1.0, TAG_HEIGHT + 1.0, 0], [19.0, 1.0, TAG_HEIGHT + 1.0, 0]])
    walls = np.column_stack([centres[:, 0] // 5, (19 - centres[:, 0]) // 7]).astype(float)
    d = np.hypot(np.linalg.norm(centres[:, None] - ap[None, :, :2], axis=2), 1.0)
    truth = np.array([-40.0, -45.0]) - 20.0 * np.log10(d) - 6.0 * walls
    state = np.repeat(np.arange(10), 20)                  # states 10-19 never measured
    obs = truth[state] + np.random.default_rng(4).normal(0, 2.0, (len(state), 2))
    adj = np.column_stack([np.arange(19), np.arange(1, 20)])
    args = (obs, state, centres, np.zeros(20, int), adj, ["a", "b"], 2.0, 3.0, ap)
    with_walls, without = train_radio_map(*args, walls=walls), train_radio_map(*args)
    far = np.arange(12, 20)
    assert 4.0 < with_walls.wall_db < 8.0 and without.wall_db == 0.0
    assert np.abs(with_walls.mean[far, 0] - truth[far, 0]).max() < 2.5
    assert np.abs(without.mean[far, 0] - truth[far, 0]).max() > 4.0


def test_reference_poses_map_the_walls_the_simulated_building_has(h4lo_session_with_poses):
    """The reference poses lay the scans into a map; the walls counted on it between the states
    and the access points are the simulated building's (against its wall segments)."""
    from h4lo.simulate.building import crossings
    from h4lo.states.buffer import BufferStates

    s = h4lo_session_with_poses
    assert (s.derived_dir("poses") / "map.pgm").is_file()
    s.write_derived("states", next(BufferStates().run_many([s], BufferStates.Params())), {"plugin": "buffer"})
    states = read_states(s)
    aps = sorted(s.access_points())
    ap = ap_positions(s, aps)
    counted = wall_counts(s, states.centres, states.floor, ap)
    from h4lo.simulate import simulate_motion
    building = simulate_motion(7, 1, 0.5, False)[0]
    true = np.column_stack([crossings(building.segments(0), states.centres, np.broadcast_to(p, states.centres.shape))
                            for p in ap[:, :2]])
    assert counted.shape == true.shape and counted.max() >= 2
    assert np.mean(np.abs(counted - true) <= 1) > 0.8 and np.corrcoef(counted.ravel(), true.ravel())[0, 1] > 0.6
    assert wall_counts(s, states.centres, states.floor + 1, ap) is None     # no map of that floor
    assert wall_counts(s, states.centres, states.floor, None) is None


def test_a_damaged_map_is_one_clear_error(h4lo_session_with_poses):
    import pytest

    from h4lo.errors import H4loError

    s = h4lo_session_with_poses
    (s.derived_dir("poses") / "map.pgm").write_bytes(b"P5\n10 10\n255\n")
    ap = ap_positions(s, sorted(s.access_points()))
    with pytest.raises(H4loError, match=r"map\.pgm: byte \d+: expected 100 pixels"):
        wall_counts(s, np.zeros((3, 2)), np.zeros(3, int), ap)
