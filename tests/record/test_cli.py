"""``h4lo record`` as a newcomer meets it: a wrong port, a device that never answers."""

import os
import subprocess
import sys

from h4lo.session import Session

H4LO = [sys.executable, "-m", "h4lo.cli"]


def test_a_wrong_port_and_a_silent_device_are_one_line_each_a_fault_and_a_failed_exit(tmp_path):
    master, slave = os.openpty()  # a port that exists, with nothing behind it
    silent = os.ttyname(slave)
    try:
        done = subprocess.run([*H4LO, "record", "--lidar", str(tmp_path / "ttyUSB9"), "--imu", silent,
                               "--duration", "2", "--quiet", "--out", str(tmp_path / "s")],
                              capture_output=True, text=True, timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    assert done.returncode == 1, done.stderr
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 2 and "Traceback" not in done.stderr, done.stderr
    assert f"error: lidar on {tmp_path / 'ttyUSB9'} never answered: expected an RPLIDAR A1 at 115200 baud; " \
           f"got cannot open {tmp_path / 'ttyUSB9'}: No such file or directory;" in errors[0]
    assert errors[1].startswith(f"error: imu on {silent} never answered: expected a BNO055 in UART mode at "
                                f"115200 baud; got ") and "no reply" in errors[1], errors[1]
    drops = Session.open(tmp_path / "s").read_table("drops")
    assert sorted(drops["stream"][drops["kind"] == "no_answer"].tolist()) == ["imu", "lidar"]
    check = subprocess.run([*H4LO, "check", str(tmp_path / "s")], capture_output=True, text=True)
    assert check.returncode == 1
    assert sum("never answered" in line and "expected " in line and "no data was recorded from it" in line
               for line in check.stdout.splitlines()) == 2, check.stdout


def test_a_lidar_on_a_silent_pty_names_the_port_and_the_device_expected(tmp_path):
    """A port that opens (a real pty) but where no RPLIDAR answers: its protocol error, one line."""
    master, slave = os.openpty()
    silent = os.ttyname(slave)
    try:
        done = subprocess.run([*H4LO, "record", "--lidar", silent, "--duration", "2", "--quiet",
                               "--out", str(tmp_path / "s")], capture_output=True, text=True, timeout=60)
    finally:
        os.close(master)
        os.close(slave)
    errors = [line for line in done.stderr.splitlines() if line.startswith("error: ")]
    assert done.returncode == 1 and len(errors) == 1 and "Traceback" not in done.stderr, done.stderr
    assert errors[0].startswith(f"error: lidar on {silent} never answered: expected an RPLIDAR A1 at 115200 "
                                f"baud; got protocol: RPLIDAR: descriptor timed out"), errors[0]
    assert errors[0].endswith(f"its stream is empty (fault 'no_answer' in {tmp_path / 's'}/streams/drops.csv)")


def test_record_emulate_plays_the_walk_in_real_time_through_the_real_recorder(tmp_path):
    """``h4lo record --emulate``: every device at its own real rate, all on the walk's clock, and a
    session that replays from raw/ and passes ``h4lo check``."""
    import numpy as np

    from h4lo.record.emulate import walk_feed
    from h4lo.record.helmet import walk_minutes
    from h4lo.simulate import simulate_walk

    seconds = 4.0
    done = subprocess.run([*H4LO, "record", "--emulate", "--duration", str(seconds), "--quiet", "--out",
                           str(tmp_path / "s")], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "emulated helmet: " in done.stderr and "RPLIDAR A1 on " in done.stderr
    session = Session.open(tmp_path / "s")
    assert "emulated helmet" in session.manifest["notes"]
    for command in ("check", "replay"):
        assert subprocess.run([*H4LO, command, str(session.path)], capture_output=True).returncode == 0, command
    walk = simulate_walk(seed=0, floors=1, minutes=walk_minutes(seconds))  # what the helmet walked
    feed = walk_feed(walk)
    scans, imu, rss = session.read_scans("lidar"), session.read_table("imu"), session.read_table("rss")
    span = scans.t[-1] - scans.t[0]
    assert abs(len(scans.angle) / (span + len(scans.scan(len(scans) - 1)[0]) / 2000.0) / 2000.0 - 1) < 0.1
    assert abs((len(scans) - 1) / span / (2000.0 / 360) - 1) < 0.1  # the A1's 5.5 revolutions a second
    assert len(imu["t"]) / np.ptp(imu["t"]) > 50  # polled at up to 100 Hz
    # all three on the walk's clock: what each device sent at session time t is the walk at t
    yaw = 2 * np.arctan2(imu["qz"], imu["qw"])
    walk_yaw = 2 * np.arctan2(feed.quat[:, 3], feed.quat[:, 0])
    lag = [np.argmin(np.abs(np.angle(np.exp(1j * (walk_yaw - y))))[: int(seconds * 150)]) / 100.0 - t
           for t, y in zip(imu["t"][::25], yaw[::25])]
    assert np.median(np.abs(lag)) < 0.2, lag
    for i in range(1, len(scans) - 1, 5):
        angle, ranges = scans.scan(i)
        k = np.round(np.rad2deg(angle) % 360 / (360 / feed.ranges_m.shape[1])).astype(int) % feed.ranges_m.shape[1]
        revs = np.arange(min(len(feed.ranges_m), int((seconds + 2) * feed.rev_hz)))
        misfit = np.abs(feed.ranges_m[revs][:, k] - ranges[None, :]).mean(axis=1)
        assert abs(revs[np.argmin(misfit)] / feed.rev_hz - scans.t[i]) < 0.3, (i, scans.t[i])
    # the gateway's advertisements arrive in the walk's order, none lost, each near its time in the walk
    # (what fell due while the recorder was stopping may be missing: the loaded machine's last instants)
    order = np.argsort(walk.rss["t"], kind="stable")
    walk_t, walk_rssi, n = walk.rss["t"][order], walk.rss["rssi"][order], len(rss["t"])
    assert n > 0 and np.allclose(rss["rssi"], walk_rssi[:n])
    assert np.all(np.abs(rss["t"] - walk_t[:n]) < 0.3)
    assert n == len(walk_t) or walk_t[n] > rss["t"][-1] - 0.3, (n, walk_t[n], rss["t"][-1])


def test_emulate_with_device_ports_is_one_line(tmp_path):
    done = subprocess.run([*H4LO, "record", "--emulate", "--lidar", "/dev/ttyUSB0", "--out", str(tmp_path / "s")],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and done.stderr.strip() == (
        "error: --emulate records the built-in emulated devices; leave out --lidar and --imu")
