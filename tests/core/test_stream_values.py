"""Values the file formats allow but the pipeline cannot use (NaN angles, infinite times) are
refused by the readers in one line, and a stage never commits a trajectory 'h4lo check' would
reject (issue 14, item 4)."""

import json
from dataclasses import dataclass

import numpy as np
import pytest
from click.testing import CliRunner

from h4lo.check import check_session
from h4lo.cli import main
from h4lo.errors import H4loError
from h4lo.pipeline import run_stage
from h4lo.session import Scans, Session
from h4lo.stage import StageResult, no_progress


def scans(n=20, k=90):
    a = np.tile(np.linspace(0, 2 * np.pi, k, endpoint=False), n)
    return Scans(t=np.arange(n) * 0.1, offsets=np.arange(n + 1) * k, angle=a,
                 range=np.full(n * k, 3.0), quality=np.zeros(n * k))


def saved(tmp_path, **changes):
    s = Session.create(tmp_path / "s", "s")
    s.write_scans("lidar", scans())
    path = s.stream_path("lidar")
    arrays = dict(np.load(path))
    for key, (index, value) in changes.items():
        arrays[key][index] = value
    np.savez(path, **arrays)
    return s


@pytest.mark.parametrize("changes, message", [
    ({"angle": (slice(100, 110), np.nan)}, "angles"),
    ({"angle": (5, np.inf)}, "angles"),
    ({"t": (-1, np.inf)}, "scan times"),
    ({"t": (3, np.nan)}, "scan times"),
    ({"point_dt": (4, np.nan)}, "point_dt"),
])
def test_non_finite_scans_are_refused_by_the_reader_and_by_the_commands(tmp_path, changes, message):
    if "point_dt" in changes:
        s = Session.create(tmp_path / "s", "s")
        sc = scans()
        sc.point_dt = np.zeros(len(sc.angle), np.float32)
        s.write_scans("lidar", sc)
        arrays = dict(np.load(s.stream_path("lidar")))
        arrays["point_dt"][4] = np.nan
        np.savez(s.stream_path("lidar"), **arrays)
    else:
        s = saved(tmp_path, **changes)
    with pytest.raises(H4loError, match=message):
        s.read_scans()
    result = CliRunner().invoke(main, ["poses", str(s.path)])
    assert result.exit_code == 2 and result.output.startswith("error: ") and "lidar.npz" in result.output, result.output
    assert result.output.count("\n") == 1
    assert any("lidar.npz" in p for p in check_session(s.path))


def test_a_table_with_an_infinite_or_missing_time_is_refused(tmp_path):
    s = Session.create(tmp_path / "s", "s")
    s.write_table("imu", {"t": np.array([0.0, 1.0, 2.0]), "ax": np.zeros(3)})
    s.stream_path("imu").write_text("t,ax\n0.0,0\ninf,0\n")
    with pytest.raises(H4loError, match=r"imu.csv:3: column 't'.*finite"):
        s.read_table("imu")
    s.stream_path("imu").write_text("t,ax\n0.0,0\n,0\n")
    with pytest.raises(H4loError, match=r"imu.csv:3: column 't'.*finite"):
        s.read_table("imu")


class InfinitePoses:
    """A poses plugin that returns a trajectory with an infinite timestamp."""

    name, api_version, needs, priority = "inf", 1, (), 0

    @dataclass
    class Params:
        pass

    def run(self, session, params, progress):
        return StageResult({"trajectory.tum": "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\ninf 1 0 0 0 0 0 1\n"})


def test_a_stage_never_commits_a_trajectory_check_would_reject(tmp_path):
    s = saved(tmp_path)
    with pytest.raises(H4loError, match=r"trajectory.tum.*not finite"):
        run_stage(s, "poses", "reference", InfinitePoses(), InfinitePoses.Params(), "x", no_progress)
    assert not s.has_derived("poses") and check_session(s.path) == []


def test_check_reads_the_derived_trajectory(tmp_path):
    s = saved(tmp_path)
    s.write_derived("poses", StageResult({"trajectory.tum": "# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\n"}), {"plugin": "p"})
    assert check_session(s.path) == []
    (s.derived_dir("poses") / "trajectory.tum").write_text("# t x y z qx qy qz qw\n0 0 0 0 0 0 0 1\ninf 1 0 0 0 0 0 1\n")
    problems = check_session(s.path)
    assert len(problems) == 1 and "trajectory.tum" in problems[0] and "not finite" in problems[0]
    (s.derived_dir("poses") / "provenance.json").write_text(json.dumps({"files": ["trajectory.tum"], "plugin": "p"}))
    assert check_session(s.path) == problems
