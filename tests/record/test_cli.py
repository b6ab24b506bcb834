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
    assert f"error: lidar on {tmp_path / 'ttyUSB9'} never answered (cannot open {tmp_path / 'ttyUSB9'}: " \
           f"No such file or directory)" in errors[0]
    assert errors[1].startswith(f"error: imu on {silent} never answered (") and "BNO055" in errors[1]
    drops = Session.open(tmp_path / "s").read_table("drops")
    assert sorted(drops["stream"][drops["kind"] == "no_answer"].tolist()) == ["imu", "lidar"]
    check = subprocess.run([*H4LO, "check", str(tmp_path / "s")], capture_output=True, text=True)
    assert check.returncode == 1
    assert sum("never answered" in line and "no data was recorded from it" in line
               for line in check.stdout.splitlines()) == 2, check.stdout
