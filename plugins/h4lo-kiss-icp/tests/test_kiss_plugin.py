"""The kiss-icp poses plugin through h4lo: contract, truth, outputs, bad input, kiss-icp versions."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from h4lo.errors import H4loError
from h4lo.geometry import compose, read_tum
from h4lo.params import make_params
from h4lo.plugins import load_plugin
from h4lo.session import Scans, Session
from h4lo.stage import no_progress
from h4lo.testing import check_climb_decided_by_scans, check_poses_plugin

from h4lo_kiss_icp import kiss, priors
from h4lo_kiss_icp.plugin import KissIcpPoses

VENV_BIN = Path(sys.executable).parent


def _trajectory(result, tmp_path: Path):
    path = tmp_path / "trajectory.tum"
    path.write_text(result.files["trajectory.tum"])
    return read_tum(path)


def test_contract_truth_and_outputs(h4lo_session, tmp_path):
    """The h4lo.testing contract on its simulated session; poses on the truth; map and graph consistent."""
    result = check_poses_plugin(load_plugin("poses", "kiss-icp"), h4lo_session, tmp_path / "out")
    assert {"trajectory.tum", "map.pgm", "map.yaml", "graph.json"} <= set(result.files)
    traj = _trajectory(result, tmp_path)
    scans = h4lo_session.read_scans("lidar")
    assert np.allclose(traj.t, scans.t, atol=1e-6)  # one pose per scan at the scan's time
    assert result.summary["imu_yaw"] is True and result.summary["registered"] == len(scans)

    gt = h4lo_session.read_trajectory("ground_truth")
    truth = priors.poses_at(traj.t, gt.t, gt.poses)
    est = compose(truth[0], traj.poses)
    err = np.hypot(est[:, 0] - truth[:, 0], est[:, 1] - truth[:, 1])
    assert err.mean() < 0.1 and err.max() < 0.3, (err.mean(), err.max())

    graph = json.loads(result.files["graph.json"])
    assert len(graph["nodes"]) == len(scans)
    assert sum(e["kind"] == "odometry" for e in graph["edges"]) == len(scans) - 1
    assert graph["loop_closures"] == sum(e["kind"] == "loop" for e in graph["edges"])
    nodes = np.array([[n["x"], n["y"], n["yaw"]] for n in graph["nodes"]])
    assert np.allclose(nodes[:, :2], traj.poses[:, :2], atol=1e-5)

    header = result.files["map.pgm"].split(b"\n", 4)
    w, h = (int(v) for v in header[2].split())
    img = np.frombuffer(header[4], np.uint8).reshape(h, w)
    assert (img == 0).sum() > 200 and (img == 254).sum() > (img == 0).sum()  # walls and free space


def test_kiss_icp_alone_has_no_loops(tmp_path):
    from h4lo.simulate import simulate_session

    simulate_session(tmp_path / "s", seed=2, floors=1, minutes=0.25)
    session = Session.open(tmp_path / "s")
    plugin = KissIcpPoses()
    params = make_params(plugin, {"backend.close_loops": "false"}, "--set poses")
    result = check_poses_plugin(plugin, session, tmp_path / "out", params)
    graph = json.loads(result.files["graph.json"])
    assert graph["loop_closures"] == 0 and all(e["kind"] == "odometry" for e in graph["edges"])
    assert result.summary["loop_closure"] is False


def test_two_floors_get_their_maps_and_loops_stay_on_their_floor(tmp_path):
    """A 70-s walk up the stairs (seed 7): a map per floor, z the floor's height, no loop across."""
    from h4lo.simulate import simulate_session

    simulate_session(tmp_path / "s", seed=7, floors=2, minutes=1.2)
    session = Session.open(tmp_path / "s")
    result = KissIcpPoses().run(session, KissIcpPoses.Params(), no_progress)
    assert {"map_floor0.pgm", "map_floor1.yaml", "map.pgm", "floor_changes.csv", "floors.json"} <= set(result.files)
    assert result.summary["floors"] == 2 and result.summary["floor_changes"] == 1
    graph = json.loads(result.files["graph.json"])
    floor = {n["id"]: n["floor"] for n in graph["nodes"]}
    assert set(floor.values()) == {0, 1}
    assert all(floor[e["from"]] == floor[e["to"]] for e in graph["edges"] if e["kind"] == "loop")
    z = np.array([float(line.split()[3]) for line in result.files["trajectory.tum"].splitlines()
                  if line and not line.startswith("#")])
    truth = session.read_trajectory("ground_truth")
    on_floor = np.isin(np.round(z, 3), [0.0, 3.0])
    assert on_floor.mean() > 0.8 and abs(z[-1] - truth.z[-1]) < 0.2


def _session_with_scans(path: Path, n: int) -> Session:
    session = Session.create(path, "tiny")
    m = 360 * n
    angle = np.tile(np.radians(np.arange(360.0)), n)
    session.write_scans("lidar", Scans(np.arange(n) * 0.1, np.arange(n + 1) * 360, angle,
                                       np.full(m, 3.0), np.zeros(m, np.uint8)))
    return session


def test_missing_scans_stream_is_one_line_error(tmp_path):
    session = Session.create(tmp_path / "empty", "empty")
    with pytest.raises(H4loError, match="needs a scans stream 'lidar'") as info:
        KissIcpPoses().run(session, KissIcpPoses.Params(), no_progress)
    assert "\n" not in str(info.value)


def test_too_few_scans_is_an_error(tmp_path):
    session = _session_with_scans(tmp_path / "one", 1)
    with pytest.raises(H4loError, match="1 scan"):
        KissIcpPoses().run(session, KissIcpPoses.Params(), no_progress)


@pytest.mark.parametrize("values, message", [
    ({"voxel_size": "0"}, "voxel_size > 0"),
    ({"max_range": "-1"}, "max_range > 0"),
    ({"min_range": "30"}, "min_range < max_range"),
    ({"backend.loop_min_score": "1.5"}, "loop_min_score"),
    ({"threads": "-2"}, "threads >= 0"),
    ({"voxel_size": "inf"}, "voxel_size to be a finite number"),
    ({"max_range": "nan"}, "max_range to be a finite number"),
    ({"deskew": "maybe"}, "true or false"),
])
def test_bad_parameters_are_rejected(values, message):
    with pytest.raises(H4loError, match=message):
        make_params(KissIcpPoses(), values, "--set poses")


@pytest.mark.parametrize("version, ok", [("1.3.0", True), ("1.4.2", True), ("1.2.9", False), ("0.4.1", False),
                                         ("2.0.0", False), ("dev", False)])
def test_version_check(version, ok):
    if ok:
        assert kiss.check_version(version) == version
    else:
        with pytest.raises(H4loError, match=f"kiss-icp {version} is installed, expected a version >=1.3,<2"):
            kiss.check_version(version)


def test_missing_kiss_icp_is_named():
    with pytest.raises(H4loError, match="kiss-icp is not installed; install it with: pip install"):
        kiss.check_version(None)


def test_plugins_check_names_an_unsupported_kiss_icp(tmp_path):
    """A real older kiss-icp distribution earlier on the path: h4lo keeps working, the check names it."""
    dist = tmp_path / "kiss_icp-0.4.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: kiss-icp\nVersion: 0.4.1\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    check = subprocess.run([str(VENV_BIN / "h4lo"), "plugins", "check"], capture_output=True, text=True, env=env)
    assert check.returncode == 1
    out = check.stdout + check.stderr
    assert "kiss-icp 0.4.1 is installed, expected a version >=1.3,<2" in out
    assert "Traceback" not in out
    listing = subprocess.run([str(VENV_BIN / "h4lo"), "plugins", "list"], capture_output=True, text=True, env=env)
    assert listing.returncode == 0 and "kiss-icp" in listing.stdout


def test_the_scans_decide_a_climb_the_imu_under_measured(h4lo_short_climb_session, tmp_path):
    """As grid: an ambiguous climb is decided by the scans against each floor's earlier map."""
    check_climb_decided_by_scans(load_plugin("poses", "kiss-icp"), h4lo_short_climb_session, tmp_path)
