"""Shared fixtures of the project's own tests (``datasets_dir`` and the synthetic sessions come from
the ``h4lo.testing`` pytest plugin; runs of the BLE-RSS robot dataset are imported once per test
session)."""

import shutil
from pathlib import Path

import pytest

from h4lo.importers.ble_robot import BleRobotImporter, BleRobotParams
from h4lo.importers.indoor_competition import IndoorCompetitionImporter, IndoorCompetitionParams

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root folder."""
    return REPO


@pytest.fixture(scope="session")
def ble_dataset(datasets_dir):
    return datasets_dir / "ble-rss-robot"


@pytest.fixture(scope="session")
def imported(ble_dataset, tmp_path_factory):
    """``imported(run)``: the path of a pristine import of ``run`` (do not modify; copy first)."""
    root = tmp_path_factory.mktemp("ble-robot")
    done = {}

    def get(run: str):
        if run not in done:
            BleRobotImporter().import_session(ble_dataset, root / run, BleRobotParams(run=run))
            done[run] = root / run
        return done[run]

    return get


@pytest.fixture
def session_copies(_h4lo_session_template: Path, tmp_path: Path):
    """``session_copies(folder, n)``: ``n`` fresh copies of the 30-second simulated session in
    ``tmp_path/folder`` (named s0, s1, ...)."""

    def make(folder: str, n: int) -> list[Path]:
        paths = [tmp_path / folder / f"s{i}" for i in range(n)]
        for path in paths:
            shutil.copytree(_h4lo_session_template, path)
        return paths

    return make


TRACES = {"F2": "5dd36cb827889b0006b768d8", "F3": "5dd398de44333f00067aa449", "F4": "5dd3ac5f44333f00067aa66a"}


@pytest.fixture(scope="session")
def mall(datasets_dir):
    return datasets_dir / "wifi-phone-site2"


@pytest.fixture(scope="session")
def mall_traces(mall, tmp_path_factory):
    """``{floor name: session path}`` of one imported trace per floor (do not modify; copy first)."""
    root = tmp_path_factory.mktemp("mall")
    return {f: IndoorCompetitionImporter().import_session(mall / f / "path_data_files" / f"{t}.txt", root / f,
                                                          IndoorCompetitionParams()).path
            for f, t in TRACES.items()}
