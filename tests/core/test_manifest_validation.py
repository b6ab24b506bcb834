"""Manifests, trajectories and configuration files of the wrong shape give one line, never a
traceback (issue 14, item 10)."""

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.geometry import Trajectory
from h4lo.session import Session

HEAD = 'format_version = 1\nname = "x"\ncreated = "2026-01-01T00:00:00Z"\n'


@pytest.mark.parametrize("text, message", [
    (HEAD + "access_points = [1, 2]\n", "access_points"),
    (HEAD + 'frame = "abc"\n', "[frame]"),
    (HEAD + 'devices = "abc"\n', "devices"),
    (HEAD + "floors = 3\n", "floors"),
    (HEAD + 'clocks = "x"\n', "clocks"),
    (HEAD + "[clocks.wrist]\noffset_s = 'soon'\n", "clocks.wrist"),
    (HEAD + "notes = 5\n", "notes"),
    (HEAD + "streams = 5\n", "streams"),
    ('format_version = true\nname = "x"\n', "format_version"),
    ('format_version = 1.0\nname = "x"\n', "format_version"),
    (HEAD + '[streams.rss]\nkind = "table"\nfile = "streams/rss.csv"\nraw = "raw/rss.bin"\n', "'raw'"),
    (HEAD + '[streams.rss]\nkind = "table"\nfile = "streams/rss.csv"\nraw = [1]\n', "'raw'"),
    (HEAD + '[streams.rss]\nkind = "table"\nfile = "streams/rss.csv"\ndecoder = 3\n', "decoder"),
    (HEAD + '[streams.rss]\nkind = "table"\nfile = ""\n', "file"),
    (HEAD + '[streams.odometry]\nkind = "trajectory"\nfile = "streams/odometry.tum"\nmotion = "guessed"\n', "motion"),
    (HEAD + '[streams.odometry]\nkind = "trajectory"\nfile = "streams/odometry.tum"\nmotion = 1\n', "motion"),
    (HEAD + '[[floors]]\nindex = "one"\nheight = 0.0\n', "floors[0]"),
    (HEAD + '[access_points.a]\nx = 1\ny = 2\nfloor = "g"\n', "access_points.a"),
])
def test_manifests_of_the_wrong_shape_are_refused_in_one_line(tmp_path, text, message):
    (tmp_path / "session.toml").write_text(text)
    with pytest.raises(H4loError) as info:
        Session.open(tmp_path)
    assert message in str(info.value) and "\n" not in str(info.value)
    result = CliRunner().invoke(main, ["check", str(tmp_path)])
    assert result.exit_code == 1 and "Traceback" not in result.output and message in result.output


def test_a_binary_manifest_is_one_line(tmp_path):
    (tmp_path / "session.toml").write_bytes(b"\xff\xfe\x00binary")
    result = CliRunner().invoke(main, ["run", str(tmp_path)])
    assert result.exit_code == 2 and "not UTF-8" in result.output and result.output.count("\n") == 1


def test_a_binary_config_file_is_one_line(tmp_path, walked):
    config = tmp_path / "h4lo.toml"
    config.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00")
    result = CliRunner().invoke(main, ["run", str(walked.path), "--config", str(config)])
    assert result.exit_code == 2 and result.output.startswith("error: ") and "h4lo.toml" in result.output, result.output
    assert result.output.count("\n") == 1


def test_a_non_utf8_trajectory_is_one_line(tmp_path):
    s = Session.create(tmp_path / "s", "s")
    s.write_trajectory("odometry", Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]]))
    s.stream_path("odometry").write_bytes(b"# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1 \xe9\xff\n")
    with pytest.raises(H4loError, match="odometry.tum.*UTF-8"):
        s.read_trajectory("odometry")
    result = CliRunner().invoke(main, ["check", str(s.path)])
    assert result.exit_code == 1 and "Traceback" not in result.output and "odometry.tum" in result.output


def test_string_raw_lists_are_not_read_one_character_at_a_time(tmp_path):
    s = Session.create(tmp_path / "s", "s")
    s.write_table("rss", {"t": np.zeros(1), "ap": np.array(["a"]), "tag": np.array(["t"]), "rssi": np.array([-50.0])})
    text = (s.path / "session.toml").read_text().replace('file = "streams/rss.csv"', 'file = "streams/rss.csv"\nraw = "raw/rss.bin"')
    (s.path / "session.toml").write_text(text)
    result = CliRunner().invoke(main, ["check", "--repair", str(s.path)])
    assert result.exit_code == 2 and "'raw'" in result.output and result.output.count("\n") == 1, result.output
