"""Writers of a session: one lock per session ("session busy"), temporary files that cannot be
planted, fsync before rename, and no leftovers of killed runs that nobody sees (issue 14, 11-12)."""

import os
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.check import check_session
from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.files import atomic_write
from h4lo.session import Session
from h4lo.stage import StageResult
from h4lo.testing import tree_digest

HOLD = """
import sys, time
from h4lo.session import Session
with Session.open(sys.argv[1]).locked():
    print("locked", flush=True)
    time.sleep(60)
"""


@pytest.fixture(scope="module")
def held(tmp_path_factory):
    """A small session whose lock another process holds (for the whole module: nothing may change it)."""
    session = Session.create(tmp_path_factory.mktemp("held") / "s", "s")
    session.write_table("rss", {"t": np.arange(3.0), "ap": np.array(["a", "b", "c"]), "tag": np.array(["t"] * 3),
                                "rssi": np.full(3, -60.0)})
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(session.path)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield session
    finally:
        proc.kill()
        proc.wait()


@pytest.mark.parametrize("command", [
    ["run", "{s}"], ["poses", "{s}", "--plugin", "reference"], ["check", "--repair", "{s}"],
    ["import-rss", "{s}", "{log}", "--format", "csv"], ["report", "{s}"], ["frame", "{s}", "--transform", "1,2,30"],
])
def test_every_command_that_writes_a_session_refuses_while_it_is_busy(held, tmp_path, command):
    log = tmp_path / "gw.csv"
    log.write_text("t,ap,tag,rssi\n1700000000,a,t,-50\n")
    before = tree_digest(held.path)
    result = CliRunner().invoke(main, [part.format(s=held.path, log=log) for part in command])
    assert result.exit_code == 2 and "session busy" in result.output, result.output
    assert result.output.startswith("error: ") and result.output.count("\n") == 1
    assert tree_digest(held.path) == before


def test_library_writers_refuse_a_busy_session_and_the_lock_is_reentrant(held):
    with pytest.raises(H4loError, match="session busy"):
        held.write_derived("poses", StageResult({"a.txt": "1"}), {"plugin": "p"})
    with pytest.raises(H4loError, match="session busy"):
        held.update_manifest(notes="changed")
    assert "changed" not in (held.path / "session.toml").read_text()


def test_the_lock_is_reentrant_in_one_process_and_released_after(walked):
    with walked.locked():
        with walked.locked():
            walked.write_derived("poses", StageResult({"a.txt": "1"}), {"plugin": "p"})
        walked.update_manifest(notes="changed")
    code = "import sys; from h4lo.session import Session\nwith Session.open(sys.argv[1]).locked(): print('ok')"
    out = subprocess.run([sys.executable, "-c", code, str(walked.path)], capture_output=True, text=True)
    assert out.stdout.strip() == "ok", out.stderr


def test_leftovers_of_killed_stage_runs_are_reported_then_cleared(walked):
    walked.write_derived("poses", StageResult({"a.txt": "1"}), {"plugin": "p"})
    derived = walked.path / "derived"
    for name in (".poses.k3j_x9", ".poses.old"):  # what kill -9 during write_derived leaves
        (derived / name).mkdir()
        (derived / name / "trajectory.tum").write_bytes(b"0" * 1000)
    problems = check_session(walked.path)
    assert sum("interrupted" in p and ".poses." in p for p in problems) == 2, problems
    walked.write_derived("poses", StageResult({"b.txt": "2"}), {"plugin": "p"})
    assert sorted(p.name for p in derived.iterdir()) == ["poses"]
    assert check_session(walked.path) == []


def test_check_repair_clears_the_leftovers(walked):
    (walked.path / "derived" / ".states.abc").mkdir(parents=True)
    result = CliRunner().invoke(main, ["check", "--repair", str(walked.path)])
    assert result.exit_code == 0 and "derived/.states.abc" in result.output, result.output
    assert not (walked.path / "derived" / ".states.abc").exists()


def test_write_derived_fsyncs_every_file_and_folder_before_renaming(walked, monkeypatch):
    synced, real = [], os.fsync

    def spy(fd):  # records what reached the disk: (device, inode) of every fsync'ed descriptor
        st = os.fstat(fd)
        synced.append((st.st_dev, st.st_ino))
        return real(fd)

    monkeypatch.setattr(os, "fsync", spy)
    final = walked.write_derived("poses", StageResult({"a.txt": "1", "sub/b.bin": b"\x00"}), {"plugin": "p"})
    for path in (final / "a.txt", final / "sub" / "b.bin", final / "provenance.json", final / "sub", final, final.parent):
        st = os.stat(path)
        assert (st.st_dev, st.st_ino) in synced, path


def test_atomic_write_never_follows_a_planted_temporary_file(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    folder = tmp_path / "out"
    folder.mkdir()
    for name in (".report.html.tmp", ".report.html.0.tmp"):
        os.symlink(victim, folder / name)
    atomic_write(folder / "report.html", "<html></html>")
    assert victim.read_text() == "mine" and (folder / "report.html").read_text() == "<html></html>"
    assert not (folder / "report.html").is_symlink()


def test_a_report_never_overwrites_a_file_a_planted_symlink_points_to(walked, tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("mine")
    folder = walked.path / "derived" / "report"
    folder.mkdir(parents=True)
    os.symlink(victim, folder / ".report.html.tmp")
    result = CliRunner().invoke(main, ["report", str(walked.path)])
    assert result.exit_code == 0, result.output
    assert victim.read_text() == "mine" and (folder / "report.html").stat().st_size > 1000


def test_concurrent_writers_of_one_stage_never_corrupt_it(walked):
    code = """
import sys
from h4lo.errors import H4loError
from h4lo.session import Session
from h4lo.stage import StageResult
s, busy = Session.open(sys.argv[1]), 0
for i in range(40):
    try:
        s.write_derived("poses", StageResult({"trajectory.tum": "# t x y z qx qy qz qw\\n"}), {"plugin": sys.argv[2]})
    except H4loError as exc:
        assert "session busy" in str(exc), exc
        busy += 1
print(busy)
"""
    procs = [subprocess.Popen([sys.executable, "-c", code, str(walked.path), str(k)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for k in range(3)]
    outs = [p.communicate(timeout=120) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-400:] for o in outs]
    assert check_session(walked.path) == []
    assert sorted(p.name for p in (walked.path / "derived").iterdir()) == ["poses"]



HOLD_FOLDER = """
import sys, time
from h4lo.files import folder_lock
with folder_lock(sys.argv[1], "session"):
    print("locked", flush=True)
    time.sleep(60)
"""


def test_an_import_into_an_empty_folder_another_import_holds_is_refused(tmp_path):
    out = tmp_path / "new"
    out.mkdir()
    log = tmp_path / "a.clf"
    log.write_text("FLASER 3 1.0 1.0 1.0 0 0 0 0 0 0 0 0 1.0 host 1.0\n")
    proc = subprocess.Popen([sys.executable, "-c", HOLD_FOLDER, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "locked"
        result = CliRunner().invoke(main, ["import", "carmen", str(log), "--out", str(out)])
    finally:
        proc.kill()
        proc.wait()
    assert result.exit_code == 2 and "session busy" in result.output, result.output
    assert not any(out.iterdir())


def test_a_failed_import_leaves_no_empty_folder(tmp_path):
    log = tmp_path / "empty.clf"
    log.write_text("# no scans\n")
    result = CliRunner().invoke(main, ["import", "carmen", str(log), "--out", str(tmp_path / "new")])
    assert result.exit_code == 2 and result.output.startswith("error: "), result.output
    assert not (tmp_path / "new").exists()
