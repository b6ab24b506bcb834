"""`h4lo simulate` writes a session that `h4lo check` passes; bad arguments are one line."""

import subprocess
import sys

import pytest

H4LO = [sys.executable, "-m", "h4lo.cli"]


def test_simulated_session_passes_check(tmp_path):
    out = tmp_path / "sim"
    done = subprocess.run([*H4LO, "simulate", "--out", str(out), "--minutes", "0.3", "--floors", "2", "--seed", "3"],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    checked = subprocess.run([*H4LO, "check", str(out)], capture_output=True, text=True)
    assert checked.returncode == 0, checked.stdout
    assert checked.stdout.strip().endswith(": ok")
    again = subprocess.run([*H4LO, "simulate", "--out", str(out)], capture_output=True, text=True)
    assert again.returncode == 2 and "refusing to overwrite" in again.stderr


@pytest.mark.parametrize("args", [["--minutes", "-1"], ["--floors", "3"], ["--access-points", "40"]])
def test_bad_arguments(tmp_path, args):
    done = subprocess.run([*H4LO, "simulate", "--out", str(tmp_path / "x"), *args], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.startswith("error: ") and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists()
