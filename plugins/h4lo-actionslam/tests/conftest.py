"""Shared fixtures: a synthetic loop walk through the whole dead-reckoning chain, imported sessions."""

from pathlib import Path

import numpy as np
import pytest

from h4lo_actionslam.actions import recognise
from h4lo_actionslam.deadreckoning import dead_reckon
from h4lo_actionslam.importer import FootImuImporter
from h4lo_actionslam.ins import HdeParams, InsParams
from h4lo_actionslam.synth import loop_walk, synthesise


@pytest.fixture(scope="session")
def loop():
    """Four laps of a 10 m x 6 m rectangle with 3 s stops at two corners, gyro z bias 0.002 rad/s;
    dead reckoning without drift control (no ZARU, no HDE), so that the path drifts."""
    t, xyz = loop_walk(laps=4, stop_corners=(1, 3))
    imu = synthesise(t, xyz, gyro_bias=(0.0, 0.0, 0.002), seed=3)
    track = dead_reckon(imu.t, imu.acc, imu.gyro, ins=InsParams(zaru=False, hde=HdeParams(directions=0)))
    steps = track.steps
    truth = np.column_stack([np.interp(steps.t, t, xyz[:, 0]), np.interp(steps.t, t, xyz[:, 1])])
    return {"t": t, "xyz": xyz, "imu": imu, "track": track, "steps": steps, "labels": recognise(steps), "truth": truth}


@pytest.fixture(scope="session")
def hallway_session(datasets_dir: Path, tmp_path_factory: pytest.TempPathFactory):
    """Hallway walk 34 (40 m) imported once."""
    out = tmp_path_factory.mktemp("hallway") / "s"
    src = datasets_dir / "foot-imu" / "hallway" / "SensorConnectData_34_LLIO.mat"
    return FootImuImporter().import_session(src, out, FootImuImporter.Params())
