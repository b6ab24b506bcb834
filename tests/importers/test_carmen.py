"""The CARMEN importer on a slice of the shared MIT CSAIL log."""

from pathlib import Path

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.importers.carmen import CarmenImporter, CarmenParams
from h4lo.testing import check_importer


def test_carmen_import_keeps_timestamps_ranges_and_odometry(clf_slice: Path, tmp_path: Path):
    session = check_importer(CarmenImporter(), clf_slice, tmp_path / "s")
    scans = session.read_scans()
    first = next(line.split() for line in clf_slice.read_text().splitlines() if line.startswith("FLASER"))
    assert len(scans) == sum(line.startswith("FLASER") for line in clf_slice.read_text().splitlines())
    assert scans.t[0] == float(first[-3])  # ipc_timestamp, exactly
    angle, rng = scans.scan(0)
    assert len(angle) == 361
    assert angle[0] == pytest.approx(-np.pi / 2) and angle[-1] == pytest.approx(np.pi / 2)
    raw = np.array(first[2:363], float)
    np.testing.assert_allclose(rng, np.where(raw >= 80.0, 0.0, raw), atol=1e-5)
    odom = session.read_trajectory("odometry")
    assert len(odom) == len(scans) and odom.poses[0, 0] == pytest.approx(float(first[366]))
    assert (session.path / "raw" / clf_slice.name).read_bytes() == clf_slice.read_bytes()


def test_carmen_skips_a_damaged_line_and_drops_repeated_times(clf_slice: Path, tmp_path: Path):
    lines = clf_slice.read_text().splitlines(keepends=True)
    damaged = tmp_path / "damaged.clf"
    damaged.write_text("".join(lines[:53] + [lines[52]] + ["FLASER 361 1.0 2.0 garbage\n"] + lines[53:]))
    session = CarmenImporter().import_session(damaged, tmp_path / "d", CarmenParams())
    assert len(session.read_scans()) == sum(line.startswith("FLASER") for line in lines)
    notes = session.manifest["notes"]
    assert "skipped 1 malformed line(s) (first at line 55)" in notes and "1 scans with non-increasing timestamps dropped" in notes


def test_carmen_rejects_a_file_without_scans(tmp_path: Path):
    path = tmp_path / "empty.clf"
    path.write_text("# nothing here\nPARAM robot_width 0.5\n")
    with pytest.raises(H4loError, match="empty.clf: no FLASER scans found"):
        CarmenImporter().import_session(path, tmp_path / "s", CarmenParams())
    with pytest.raises(ValueError, match="expected laser"):
        CarmenParams(laser="SONAR")
