"""The simulator: ray casting, the walk's ground truth and every sensor stream behave as stated."""

from __future__ import annotations

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.geometry import wrap_angle
from h4lo.session import Session
from h4lo.simulate import simulate_session, simulate_walk
from h4lo.simulate.building import crossings, raycast
from h4lo.simulate.sensors import GRAVITY, LIDAR_MAX_RANGE


@pytest.fixture(scope="module")
def walk1():
    return simulate_walk(seed=1, floors=1, minutes=2.0)


@pytest.fixture(scope="module")
def walk2():
    return simulate_walk(seed=2, floors=2, minutes=2.5)


def _brute_force(segs, origins, angles, max_range):
    px, py = segs[:, 0], segs[:, 1]
    ex, ey = segs[:, 2] - px, segs[:, 3] - py
    dx, dy = np.cos(angles)[:, None], np.sin(angles)[:, None]
    qx, qy = px[None] - origins[:, :1], py[None] - origins[:, 1:]
    den = dx * ey - dy * ex
    with np.errstate(all="ignore"):
        t = (qx * ey - qy * ex) / den
        u = (qx * dy - qy * dx) / den
    t[~((t > 1e-9) & (u >= 0) & (u <= 1) & (t <= max_range))] = np.inf
    return t.min(axis=1)


def test_raycast_against_a_known_wall():
    wall = np.array([[3.0, -5.0, 3.0, 5.0], [-1.0, -1.0, -1.0, 1.0]])
    origins = np.zeros((4, 2))
    dist, index = raycast(wall, origins, np.array([0.0, np.pi / 4, np.pi, np.pi / 2]), max_range=6.0)
    assert dist[0] == pytest.approx(3.0)
    assert dist[1] == pytest.approx(3.0 * np.sqrt(2))
    assert dist[2] == pytest.approx(1.0) and index[2] == 1
    assert np.isinf(dist[3]) and index[3] == -1  # parallel to both walls, hits nothing
    far, idx = raycast(wall, np.array([[-5.0, 0.0]]), np.array([0.0]), max_range=6.0)
    assert far[0] == pytest.approx(4.0) and idx[0] == 1  # the nearer wall shadows the far one


def test_raycast_matches_brute_force_on_sweeps_and_random_rays(walk1):
    segs = walk1.building.segments(0)
    t = np.arange(6000) / 3600.0
    origins = np.column_stack([3 + 0.8 * t, 2.5 + 0.3 * np.sin(t)])
    angles = -2 * np.pi * 10 * t + 0.4 * np.sin(3 * t)
    rng = np.random.default_rng(0)
    origins = np.vstack([origins, rng.uniform([1, 1], [8, 8], (500, 2))])
    angles = np.concatenate([angles, rng.uniform(-np.pi, np.pi, 500)])
    dist, _ = raycast(segs, origins, angles, max_range=6.5)
    ref = _brute_force(segs, origins, angles, 6.5)
    assert np.array_equal(np.isfinite(dist), np.isfinite(ref))
    assert np.allclose(dist[np.isfinite(ref)], ref[np.isfinite(ref)])


def test_walk_raycast_sees_the_corridor_end_wall(walk1):
    b = walk1.building
    corridor = b.rooms[b.room_kind.index("corridor")]
    y_mid = (corridor[1] + corridor[3]) / 2
    ranges = walk1.raycast(np.array([1.25, y_mid, np.pi]), np.array([0.0, np.pi / 2, -np.pi / 2]))
    assert len(walk1.raycast(np.array([1.25, y_mid, 0.0]))) == 360
    assert ranges[0] == pytest.approx(1.25)  # the corridor's west end is the building's outer wall
    assert np.all(ranges[1:] > 0.9)  # the corridor's side walls (or a door's view beyond them)
    assert np.all(walk1.raycast(np.array([1.25, y_mid, 0.0]), max_range=1.0) <= 1.0)


def test_walk_stays_inside_and_never_crosses_a_wall(walk1, walk2):
    for sim in (walk1, walk2):
        b, xy = sim.building, sim.truth.xy
        assert np.all(b.room_at(xy) >= 0)
        floor = b.floor_of(sim.truth.z)
        for f in range(b.n_floors):
            step = floor[:-1] == f
            assert crossings(b.segments(f), xy[:-1][step], xy[1:][step]).sum() == 0
        assert np.all(np.diff(sim.truth.t) == pytest.approx(0.01))
        speed = np.linalg.norm(np.diff(xy, axis=0), axis=1) * 100
        assert 0.8 < np.percentile(speed[speed > 0.3], 50) < 1.4 and speed.max() < 2.0


def test_walk_visits_every_room_and_revisits_places(walk1):
    b = walk1.building
    rooms = b.room_at(walk1.truth.xy)
    assert set(rooms) == set(range(len(b.rooms)))
    # a loop: the walk comes back within 0.5 m of where it was at least 20 s earlier
    xy, t = walk1.truth.xy[::50], walk1.truth.t[::50]
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    later = (t[None, :] - t[:, None]) > 20
    assert np.any((d < 0.5) & later)
    kinds = set(walk1.actions["type"])
    assert {"stand", "sit"} <= kinds
    sit = walk1.actions["type"] == "sit"
    ends = walk1.actions["t"] + walk1.actions["duration"]
    assert sit.any()
    assert np.all((walk1.actions["duration"][sit] >= 5) | (ends[sit] >= walk1.truth.t[-1] - 0.02))
    seated = walk1.walk.sitting > 0.9
    assert seated.any() and np.ptp(walk1.truth.xy[seated], axis=0).max() < 0.05  # still while seated


def test_scans_look_like_an_rplidar_a1(walk1):
    s = walk1.scans
    assert s.problems() == []
    per = np.diff(s.offsets)
    assert 340 < per.mean() < 380 and per.std() > 0  # ~360 a revolution, not perfectly uniform
    assert 9.5 < 1 / np.median(np.diff(s.t)) < 10.5
    assert s.range.max() <= LIDAR_MAX_RANGE and s.range.min() == 0
    assert 0.02 < np.mean(s.range == 0) < 0.4
    assert np.all(s.quality[s.range == 0] == 0) and np.all(s.quality[s.range > 0] > 0)
    assert np.all(s.point_dt >= 0) and s.point_dt.max() < 0.12
    assert np.all((s.angle >= 0) & (s.angle < 2 * np.pi))


def test_points_fit_the_walls_only_at_their_own_poses(walk1):
    """Each point was measured at its own pose: de-skewed points lie on walls, start-pose ones less so."""
    s, truth, b = walk1.scans, walk1.walk, walk1.building
    turning = np.abs(np.gradient(truth.yaw, 0.01)) > 0.8
    picks = [i for i in range(len(s)) if turning[min(int(s.t[i] * 100), len(turning) - 1)]][:20]
    assert len(picks) >= 5
    own, start = [], []
    segs = b.segments(0)
    for i in picks:
        lo, hi = s.offsets[i], s.offsets[i + 1]
        valid = s.range[lo:hi] > 0
        tp = (s.t[i] + s.point_dt[lo:hi])[valid]
        ang, rng_ = s.angle[lo:hi][valid].astype(float), s.range[lo:hi][valid].astype(float)
        for times, store in ((tp, own), (np.full_like(tp, s.t[i]), start)):
            x = np.interp(times, truth.t, truth.xy[:, 0])
            y = np.interp(times, truth.t, truth.xy[:, 1])
            yaw = np.interp(times, truth.t, truth.yaw)
            pts = np.column_stack([x + rng_ * np.cos(yaw + ang), y + rng_ * np.sin(yaw + ang)])
            store.append(np.median(_distance_to_segments(pts, segs)))
    assert np.median(own) < 0.02
    assert np.median(start) > 2 * np.median(own)


def _distance_to_segments(pts, segs):
    a, e = segs[:, :2], segs[:, 2:] - segs[:, :2]
    u = np.clip(np.einsum("pkd,kd->pk", pts[:, None] - a[None], e) / np.sum(e * e, axis=1), 0, 1)
    return np.min(np.linalg.norm(pts[:, None] - a[None] - u[..., None] * e[None], axis=2), axis=1)


def test_imu_measures_gravity_and_turning(walk1):
    imu, truth = walk1.imu, walk1.walk
    assert 99 < 1 / np.median(np.diff(imu["t"])) < 101
    still = truth.speed < 0.01
    acc = np.column_stack([imu["ax"], imu["ay"], imu["az"]])
    assert np.median(np.linalg.norm(acc[still], axis=1)) == pytest.approx(GRAVITY, abs=0.1)
    walking = truth.gait > 0.9
    assert np.std(imu["az"][walking]) > 3 * np.std(imu["az"][still])  # steps shake the helmet
    turned = np.cumsum(imu["gz"]) * 0.01
    true_turn = truth.yaw - truth.yaw[0]
    assert np.abs(turned[3000] - true_turn[3000]) < np.radians(5)  # 30 s of gyro integration
    fused = 2 * np.arctan2(imu["qz"], imu["qw"])
    assert np.abs(wrap_angle(fused[-1] - (true_turn[-1]))) < np.radians(8)  # drifts slowly
    assert set(np.unique(imu["calib_gyr"])) <= {0, 1, 2, 3} and imu["calib_gyr"][-1] == 3


def test_rss_falls_with_distance_at_the_stated_exponent(walk1):
    rss, aps, radio, b = walk1.rss, walk1.access_points, walk1.radio, walk1.building
    assert set(rss["ap"]) <= set(aps) and set(rss["tag"]) == {"wrist"}
    assert np.all(np.diff(rss["t"]) >= 0) and np.all(rss["rssi"] == np.round(rss["rssi"]))
    # a path-loss fit with the walls as a regressor gives the simulator's exponent back
    from h4lo.simulate.sensors import wrist_position

    tag = np.column_stack([np.interp(rss["t"], walk1.walk.t, wrist_position(walk1.walk)[:, k]) for k in range(3)])
    ap_xyz = np.array([[aps[a]["x"], aps[a]["y"], aps[a]["z"]] for a in rss["ap"]])
    d = np.linalg.norm(tag - ap_xyz, axis=1)
    walls = crossings(b.walls[0], tag[:, :2], ap_xyz[:, :2])
    body_x = np.interp(rss["t"], walk1.walk.t, walk1.walk.xy[:, 0])
    body_y = np.interp(rss["t"], walk1.walk.t, walk1.walk.xy[:, 1])
    facing = np.interp(rss["t"], walk1.walk.t, walk1.walk.body_yaw)
    away = (1 - np.cos(np.arctan2(ap_xyz[:, 1] - body_y, ap_xyz[:, 0] - body_x) - facing)) / 2
    assert np.corrcoef(rss["rssi"], np.log10(d))[0, 1] < -0.4  # weaker further away
    # the documented model: P0 - 10 n log10(d) - walls - body + shadowing + N(0, 2 dB); subtracting
    # the known terms and fitting P0 and n back, on samples whose expected RSS is well above the
    # receiver's sensitivity (selected by the model, not the noisy value, so the fit is unbiased)
    shadow = np.zeros(len(d))
    for a in aps:
        sel = rss["ap"] == a
        shadow[sel] = radio.shadowing(a, np.zeros(int(sel.sum()), dtype=int), tag[sel, :2])
    known = -radio.wall_db * walls - radio.body_db * away + shadow
    expected = radio.p0 - 10 * radio.exponent * np.log10(d) + known
    keep = expected > -86
    design = np.column_stack([np.ones(len(d)), -10 * np.log10(d)])[keep]
    coef, *_ = np.linalg.lstsq(design, (rss["rssi"] - known)[keep], rcond=None)
    assert keep.sum() > 500
    assert coef[1] == pytest.approx(radio.exponent, abs=0.15)
    assert coef[0] == pytest.approx(radio.p0, abs=1.5)
    residual = rss["rssi"][keep] - expected[keep]
    assert np.std(residual) == pytest.approx(radio.noise_db, abs=0.5)
    per_ap = [np.sum(rss["ap"] == a) / walk1.truth.t[-1] for a in aps]
    assert max(per_ap) < 5.0 and max(per_ap) > 3.5  # ~5 Hz less missed packets


def test_wrist_clock_offset_is_recovered_by_cross_correlation(walk1):
    imu, wrist = walk1.imu, walk1.wrist_acc
    assert 24 < 1 / np.median(np.diff(wrist["t"])) < 26
    grid = np.arange(0, walk1.truth.t[-1], 0.04)

    def energy(t, ax, ay, az, when):
        e = np.abs(np.sqrt(ax**2 + ay**2 + az**2) - GRAVITY)
        n = int(round(1.0 / np.median(np.diff(t))))  # a 1 s window: walking versus standing
        e = np.convolve(e, np.ones(n) / n, mode="same")
        return np.interp(when, t, e)

    helmet = energy(imu["t"], imu["ax"], imu["ay"], imu["az"], grid)
    lags = np.arange(-10, 10, 0.04)
    scores = [np.corrcoef(helmet, energy(wrist["t"], wrist["ax"], wrist["ay"], wrist["az"], grid - lag))[0, 1]
              for lag in lags]
    assert lags[int(np.argmax(scores))] == pytest.approx(walk1.wrist_clock_offset_s, abs=0.1)
    assert 2.0 <= abs(walk1.wrist_clock_offset_s) <= 6.0


def test_same_seed_same_output_other_seed_other_output():
    a = simulate_walk(seed=3, minutes=0.3)
    b = simulate_walk(seed=3, minutes=0.3)
    c = simulate_walk(seed=4, minutes=0.3)
    assert np.array_equal(a.truth.poses, b.truth.poses)
    assert np.array_equal(a.scans.range, b.scans.range) and np.array_equal(a.scans.angle, b.scans.angle)
    for name in ("imu", "rss", "wrist_acc"):
        for col in getattr(a, name):
            assert np.array_equal(getattr(a, name)[col], getattr(b, name)[col]), (name, col)
    assert a.access_points == b.access_points and a.wrist_clock_offset_s == b.wrist_clock_offset_s
    assert not np.array_equal(a.building.walls[0], c.building.walls[0])
    longer = simulate_walk(seed=3, minutes=0.6)
    assert np.array_equal(longer.building.walls[0], a.building.walls[0])  # the building is the seed's


def test_two_floors_change_floor_on_the_stairs(walk2):
    b, z, xy = walk2.building, walk2.truth.z, walk2.truth.xy
    assert list(b.floor_heights) == [0.0, 3.0]
    floor = b.floor_of(z)
    assert set(floor) == {0, 1}
    changing = (z > 0.01) & (z < 2.99)
    well = b.rooms[b.room_kind.index("stairwell")]
    inside = (xy[changing, 0] >= well[0]) & (xy[changing, 0] <= well[2])
    assert changing.any() and inside.all()  # height changes only in the stairwell
    up = walk2.actions["type"] == "stairs_up"
    assert up.any() and walk2.actions["floor"][up][0] == 0
    t_up = walk2.actions["t"][up][0]
    assert np.interp(t_up - 1, walk2.truth.t, z) < 0.2
    assert np.interp(t_up + walk2.actions["duration"][up][0] + 2, walk2.truth.t, z) > 2.8
    scan_floor = b.floor_of(np.interp(walk2.scans.t, walk2.truth.t, z))
    assert set(scan_floor) == {0, 1}
    assert {p["floor"] for p in walk2.access_points.values()} == {0, 1}


def test_simulate_session_writes_a_complete_session(tmp_path):
    out = tmp_path / "sim"
    session = simulate_session(out, seed=5, minutes=0.4, access_points=6)
    opened = Session.open(out)
    streams = opened.streams()
    for name in ("lidar", "imu", "rss", "wrist_acc", "ground_truth", "actions"):
        assert name in streams
    assert streams["ground_truth"]["reference"] and streams["actions"]["reference"]
    assert streams["wrist_acc"]["clock"] == "wrist"
    sim = simulate_walk(seed=5, minutes=0.4, access_points=6)
    wrist = opened.manifest["clocks"]["wrist"]
    assert wrist["known"] is False and wrist["offset_s"] == pytest.approx(sim.wrist_clock_offset_s, abs=1e-6)
    assert opened.manifest["simulation"]["seed"] == 5
    assert set(opened.access_points()) == set(sim.access_points)
    assert {d["id"] for d in opened.manifest["devices"]} == {"rplidar-a1", "bno055", "wearable"}
    scans = opened.read_scans()
    assert np.array_equal(scans.range, sim.scans.range) and np.array_equal(scans.offsets, sim.scans.offsets)
    rss = opened.read_table("rss")
    assert np.array_equal(rss["ap"], sim.rss["ap"]) and np.allclose(rss["rssi"], sim.rss["rssi"])
    truth = opened.read_trajectory("ground_truth")
    assert np.allclose(truth.xy, sim.truth.xy, atol=1e-6)
    actions = opened.read_table("actions")
    assert list(actions["type"]) == list(sim.actions["type"])
    assert (out / "streams" / "layout.csv").is_file() and (out / "streams" / "walls.csv").is_file()
    assert session.path == out
    with pytest.raises(H4loError, match="not empty"):
        simulate_session(out, seed=5, minutes=0.4)


@pytest.mark.parametrize("kwargs, option", [
    ({"minutes": 0}, "--minutes"), ({"minutes": -1.0}, "--minutes"), ({"minutes": float("nan")}, "--minutes"),
    ({"floors": 4}, "--floors"), ({"floors": 0}, "--floors"),
    ({"access_points": 5}, "--access-points"), ({"access_points": 13}, "--access-points"),
    ({"seed": -1}, "--seed"),
])
def test_bad_arguments_are_one_line_errors(tmp_path, kwargs, option):
    with pytest.raises(H4loError, match=option) as info:
        simulate_session(tmp_path / "x", **kwargs)
    assert "\n" not in str(info.value)
    assert not (tmp_path / "x").exists()


def test_cli_simulate_writes_a_session_and_rejects_bad_options(tmp_path):
    import subprocess
    import sys

    h4lo = [sys.executable, "-c", "from h4lo.cli import main; main()"]
    out = tmp_path / "cli"
    done = subprocess.run(h4lo + ["simulate", "--out", str(out), "--minutes", "0.2", "--seed", "9"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert Session.open(out).has_stream("lidar")
    from click.testing import CliRunner

    from h4lo.cli import main

    for args, option in ((["--floors", "4"], "--floors"), (["--minutes", "-2"], "--minutes"),
                         (["--access-points", "20"], "--access-points")):
        bad = CliRunner().invoke(main, ["simulate", "--out", str(tmp_path / "bad")] + args)
        assert bad.exit_code == 2
        assert bad.stderr.startswith(f"error: {option}") and bad.stderr.count("\n") == 1
        assert not (tmp_path / "bad").exists()
