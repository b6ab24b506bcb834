"""``h4lo import NAME SOURCE... --out FOLDER``: many sources in parallel, one session each."""

import subprocess
import sys

H4LO = [sys.executable, "-m", "h4lo.cli"]


def h4lo(*args):
    return subprocess.run([*H4LO, *map(str, args)], capture_output=True, text=True, timeout=600)


def test_import_many_sources_into_one_folder(clf_slice, tmp_path):
    other = tmp_path / "mit-tail.clf"
    lines = clf_slice.read_text().splitlines(keepends=True)
    other.write_text("".join(lines[:3] + lines[100:]))
    out = h4lo("import", "carmen", clf_slice, other, tmp_path / "missing.clf", "--out", tmp_path / "sessions",
               "--jobs", "2")
    assert out.returncode == 1, out.stdout + out.stderr
    assert "3 sources in" in out.stdout and "2 ok, 1 failed" in out.stdout
    assert "failed: " + str(tmp_path / "missing.clf") + ": no such file or folder" in out.stdout
    for name, scans in (("mit-head", 200), ("mit-tail", 100)):
        check = h4lo("check", tmp_path / "sessions" / name)
        assert check.returncode == 0, check.stdout
        assert (tmp_path / "sessions" / name / "raw").is_dir()
    again = h4lo("import", "carmen", clf_slice, tmp_path / "x" / clf_slice.name, "--out", tmp_path / "other")
    assert again.returncode == 2 and "both would be imported to" in again.stderr
