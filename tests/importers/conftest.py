"""Fixtures of the importer tests: a slice of the shared MIT CSAIL CARMEN log."""

from pathlib import Path

import pytest

N_SCANS = 200


@pytest.fixture
def clf_slice(datasets_dir: Path, tmp_path: Path) -> Path:
    """The first 200 scans of mit-csail.clf (with its comment header)."""
    lines = (datasets_dir / "slam-2d" / "mit-csail.clf").read_text().splitlines(keepends=True)
    path = tmp_path / "mit-head.clf"
    path.write_text("".join(lines[: 3 + N_SCANS]))
    return path
