"""Importers on damaged or foreign files (issue 14, items 9 and 10): the terminal says what was
left out, a session 'h4lo check' would reject is never written, and garbage is one line."""

from pathlib import Path

import pytest
from click.testing import CliRunner

from h4lo.check import check_session
from h4lo.cli import main
from h4lo.session import Session


@pytest.fixture
def clf_lines(datasets_dir: Path) -> list[str]:
    """The comment header and first 120 scans of mit-csail.clf."""
    return (datasets_dir / "slam-2d" / "mit-csail.clf").read_text().splitlines(keepends=True)[:123]


def imported(tmp_path: Path, data: bytes, importer="carmen", name="log.clf"):
    source = tmp_path / name
    source.write_bytes(data)
    result = CliRunner().invoke(main, ["import", importer, str(source), "--out", str(tmp_path / "s")])
    return result, tmp_path / "s"


def test_a_malformed_line_is_skipped_and_said_on_the_terminal(tmp_path, clf_lines):
    lines = clf_lines[:54] + ["FLASER 361 1.0 2.0 garbage\n"] + clf_lines[54:]
    result, out = imported(tmp_path, "".join(lines).encode())
    assert result.exit_code == 0, result.output
    assert "1 malformed line(s)" in result.output and "line 55" in result.output
    assert len(Session.open(out).read_scans()) == 120 and check_session(out) == []


def test_a_non_ascii_byte_in_a_comment_does_not_refuse_the_log(tmp_path, clf_lines):
    data = "".join(clf_lines).encode().replace(b"#", "# Universit\u00e4t".encode("latin-1"), 1)
    result, out = imported(tmp_path, data)
    assert result.exit_code == 0, result.output
    assert len(Session.open(out).read_scans()) == 120


def test_non_finite_odometry_never_reaches_the_session(tmp_path, clf_lines):
    lines = list(clf_lines)
    scans = [i for i, line in enumerate(lines) if line.startswith("FLASER")]
    for i in scans[10:13]:
        parts = lines[i].split(" ")
        parts[2 + 361 + 3] = "nan"  # odometry x
        lines[i] = " ".join(parts)
    result, out = imported(tmp_path, "".join(lines).encode())
    assert result.exit_code == 0, result.output
    assert check_session(out) == []
    session = Session.open(out)
    assert len(session.read_scans()) == 120 and len(session.read_trajectory("odometry")) == 117


@pytest.mark.parametrize("data", [b"#ROSBAG V2.0\n" + b"\x00\xff" * 500, b"garbage, not a bag at all\n" * 20])
def test_a_garbage_bag_is_one_line(tmp_path, data):
    result, out = imported(tmp_path, data, "rosbag", "junk.bag")
    assert result.exit_code == 2 and result.output.startswith("error: ") and "junk.bag" in result.output, result.output
    assert result.output.count("\n") == 1 and not out.exists()


def test_a_bag_with_a_corrupted_chunk_is_one_line(tmp_path, datasets_dir):
    data = bytearray((datasets_dir / "slam-2d" / "mit-csail.orig.bag").read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4000] = b"\xa5" * 4000
    result, out = imported(tmp_path, bytes(data), "rosbag", "cut.bag")
    assert result.exit_code == 2 and result.output.startswith("error: ") and "cut.bag" in result.output, result.output
    assert result.output.count("\n") == 1 and not out.exists()


@pytest.mark.parametrize("text", ["rosbag2_bagfile_information: [unclosed", "just a string", "rosbag2_bagfile_information:\n  version: x\n"])
def test_garbage_ros2_metadata_is_one_line(tmp_path, text):
    bag = tmp_path / "bag2"
    bag.mkdir()
    (bag / "metadata.yaml").write_text(text)
    result = CliRunner().invoke(main, ["import", "rosbag", str(bag), "--out", str(tmp_path / "s")])
    assert result.exit_code == 2 and result.output.startswith("error: ") and "bag2" in result.output, result.output
    assert result.output.count("\n") == 1 and not (tmp_path / "s").exists()
