"""Every path a manifest names stays inside the session folder: no '..', no absolute path, no
symlink out. A session that breaks this is refused in one line before anything is written."""

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.session import Session
from h4lo.testing import tree_digest

MANIFEST = """format_version = 1
name = "x"
created = "2026-01-01T00:00:00Z"
[streams.rss]
kind = "table"
file = {file!r}
raw = {raw!r}
decoder = "gateway-jsonl"
"""


def outside_and_session(tmp_path, file="streams/rss.csv", raw=("raw/rss.bin", "raw/rss.idx")):
    """A folder of the user's own files beside a session whose manifest names ``file`` and ``raw``."""
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "victim.txt").write_text("the user's own file\n")
    session = tmp_path / "s"
    for sub in ("raw", "streams", "derived"):
        (session / sub).mkdir(parents=True)
    (session / "raw" / "rss.bin").write_bytes(b"")
    (session / "raw" / "rss.idx").write_bytes(b"")
    (session / "session.toml").write_text(MANIFEST.format(file=file, raw=list(raw)))
    return mine, session


def one_line_refusal(result, *words):
    assert result.exit_code == 2, result.output
    assert result.output.startswith("error: ") and result.output.count("\n") == 1, result.output
    assert "Traceback" not in result.output and all(w in result.output for w in words), result.output


@pytest.mark.parametrize("file", ["../mine/victim.txt", "streams/../../mine/victim.txt", "ABSOLUTE"])
def test_check_repair_refuses_a_stream_file_outside_the_session(tmp_path, file):
    mine, session = outside_and_session(tmp_path)
    file = str(mine / "victim.txt") if file == "ABSOLUTE" else file
    (session / "session.toml").write_text(MANIFEST.format(file=file, raw=["raw/rss.bin", "raw/rss.idx"]))
    before = tree_digest(mine), tree_digest(session)
    result = CliRunner().invoke(main, ["check", "--repair", str(session)])
    one_line_refusal(result, "session.toml", "outside the session")
    assert (tree_digest(mine), tree_digest(session)) == before
    assert "outside the session" in CliRunner().invoke(main, ["check", str(session)]).output


def test_raw_files_outside_the_session_are_refused(tmp_path):
    mine, session = outside_and_session(tmp_path, raw=["../mine/victim.txt"])
    with pytest.raises(H4loError, match=r"raw.*outside the session"):
        Session.open(session)


@pytest.mark.parametrize("link", ["streams", "streams/rss.csv", "raw", "derived"])
def test_a_symlink_out_of_the_session_is_refused(tmp_path, link):
    mine, session = outside_and_session(tmp_path)
    target = session / link
    if target.is_dir():
        shutil.rmtree(target)
        os.symlink(mine, target)
    else:
        os.symlink(mine / "victim.txt", target)
    before = tree_digest(mine)
    for command in (["check", "--repair", str(session)], ["import-rss", str(session), str(tmp_path / "gw.csv"), "--format", "csv"],
                    ["poses", str(session)]):
        (tmp_path / "gw.csv").write_text("t,ap,tag,rssi\n1700000000,a,t,-50\n")
        one_line_refusal(CliRunner().invoke(main, command), "symlink out of the session")
    assert tree_digest(mine) == before and (mine / "victim.txt").read_text() == "the user's own file\n"


def test_writers_refuse_paths_out_of_the_session(tmp_path):
    session = Session.create(tmp_path / "s", "s")
    with pytest.raises(H4loError, match="outside the session"):
        session.write_table("x", {"t": np.zeros(1)}, file="../x.csv")
    with pytest.raises(H4loError, match="outside the session"):
        session.resolve("/etc/passwd")
    assert not (tmp_path / "x.csv").exists()
    from h4lo.stage import StageResult

    with pytest.raises(H4loError, match="outside the session"):
        session.write_derived("poses", StageResult({"../../../escaped.txt": "x"}), {"plugin": "p"})
    assert not list(tmp_path.rglob("escaped.txt"))
    assert Path(session.resolve("streams/x.csv")) == session.path / "streams" / "x.csv"
