"""The still wearer: stillness from the wearable's accelerometer, and the HMM keeping a still
wearer in its state."""
import numpy as np

from h4lo.fingerprint.data import wearer_acceleration
from h4lo.fingerprint.hmm import HmmFingerprints, HmmParams
from h4lo.fingerprint.model import RadioMap
from h4lo.fingerprint.stillness import still_probability, still_samples
from h4lo.session import Session

RATE = 25.0


def wrist(still_spans: list[tuple[float, float]], noise: float, seconds: float = 60.0, seed: int = 0):
    """A wrist accelerometer at 25 Hz: gravity plus white noise, and outside ``still_spans`` an
    arm swing at 0.9 Hz with a vertical bounce at each step (1.8 Hz)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / RATE)
    still = np.zeros(len(t), bool)
    for a, b in still_spans:
        still |= (t >= a) & (t < b)
    swing = np.where(still, 0.0, 1.5 * np.sin(2 * np.pi * 0.9 * t))
    bounce = np.where(still, 0.0, 1.0 * np.cos(2 * np.pi * 1.8 * t))
    acc = np.column_stack([swing, 0.3 * swing, 9.81 + bounce]) + rng.normal(0, noise, (len(t), 3))
    return t, acc, still


def test_still_spans_are_found_at_the_noise_level_of_the_data():
    spans = [(10.0, 20.0), (35.0, 41.0)]
    for noise in (0.02, 0.2):   # a quiet and a noisy device: the level comes from the data
        t, acc, truth = wrist(spans, noise)
        found = still_samples(t, acc)
        inner = truth & ~np.isin(np.round(t), [10, 20, 35, 41])   # the window straddles an edge there
        assert found[inner].mean() > 0.9
        assert not found[~truth].any()


def test_a_step_is_still_by_the_share_of_its_samples():
    t = np.arange(0.0, 10.0, 0.04)
    still = t >= 5.0
    p = still_probability(t, still, np.array([1.0, 2.0, 4.8, 5.2, 6.0, 12.0]))
    assert p[1] == 0.0 and p[4] == 1.0
    assert 0.0 < p[3] < 1.0                 # 4.8 s -> 5.2 s: half of it still
    assert p[5] == 0.0                      # after the accelerometer stopped: unknown, as without


def row_model() -> RadioMap:
    """Five states in a row, 1 m apart, two access points at either end."""
    x = np.arange(5.0)
    mean = np.column_stack([-45.0 - 8.0 * x, -77.0 + 8.0 * x])
    return RadioMap(["a", "b"], np.column_stack([x, np.zeros(5)]), np.zeros(5, int),
                    np.array([[i, i + 1] for i in range(4)]), mean, np.full((5, 2), 5.0), np.full((5, 2), 10.0),
                    np.full(5, 10.0))


def test_a_still_wearer_stays_in_the_state():
    rm = row_model()
    rng = np.random.default_rng(3)
    obs = rm.mean[np.full(30, 2)] + rng.normal(0, 5.0, (30, 2))   # standing at state 2, noisy readings
    dt = np.r_[0.0, np.full(29, 1 / 3)]
    new = np.r_[True, np.zeros(29, bool)]
    hmm = HmmFingerprints()
    for motion in ("adjacent", "speed"):
        params = HmmParams(motion=motion, speed=1.0, still_move=0.05)
        free = hmm.infer(obs, dt, new, rm, params)
        still = hmm.infer(obs, dt, new, rm, params, np.ones(30))
        err = lambda e: np.abs(e["x"] - 2.0).mean()  # noqa: E731
        assert err(still) < 0.7 * err(free)
        # a moving wearer (p_still 0) or still_move 1 is the model without the accelerometer
        for e in (hmm.infer(obs, dt, new, rm, params, np.zeros(30)),
                  hmm.infer(obs, dt, new, rm, HmmParams(motion=motion, speed=1.0, still_move=1.0), np.ones(30))):
            np.testing.assert_array_equal(e["x"], free["x"])


def test_the_wearables_accelerometer_is_aligned_onto_the_session_clock(h4lo_session_with_poses):
    s: Session = h4lo_session_with_poses
    t, acc = wearer_acceleration(s)
    raw = s.read_table("wrist_acc")
    offset = s.manifest["clocks"]["wrist"]["offset_s"]   # the simulator's true offset
    assert abs((t[0] - raw["t"][0]) - offset) < 0.02 and acc.shape == (len(raw["t"]), 3)
    # the manifest's offset is not used: an unknown clock is estimated from the helmet's IMU
    s.update_manifest(clocks={"wrist": {"offset_s": offset + 3.0, "drift_ppm": 0.0, "known": False}})
    t2, _ = wearer_acceleration(s)
    assert abs((t2[0] - raw["t"][0]) - offset) < 0.02


def test_without_a_wearable_accelerometer_nothing_changes(imported):
    s = Session.open(imported("calib3"))   # the robot's tag: no accelerometer of its own
    assert wearer_acceleration(s) is None and HmmFingerprints.stillness(s, np.arange(3.0), HmmParams(still_move=0.1)) is None
