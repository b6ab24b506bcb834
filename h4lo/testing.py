"""A pytest plugin for plugin authors: synthetic sessions and the contract every plugin must meet.

Installed with h4lo (entry point ``pytest11``), so in a plugin's tests::

    from h4lo.testing import check_states_plugin

    def test_contract(h4lo_session_with_poses, tmp_path):
        check_states_plugin(MyStates(), h4lo_session_with_poses, tmp_path)

Fixtures: ``datasets_dir`` (the shared real datasets), ``h4lo_session`` (a fresh copy of a 30-second simulated session with LiDAR, IMU, RSS,
wrist accelerometer and ground truth) and ``h4lo_session_with_poses`` (the same with the ground
truth as its poses stage), ``h4lo_short_climb_session`` (a two-floor walk whose IMU under-measures
a climb, for :func:`check_climb_decided_by_scans`). :func:`revolving_scans` simulates a slow
LiDAR on a moving robot (points seen during the motion, for deskewing tests).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from h4lo.check import check_session
from h4lo.errors import H4loError
from h4lo.geometry import read_tum
from h4lo.rss import read_rss
from h4lo.stage import API_VERSION, StageResult, required_methods, run_plugin
from h4lo.session import Session
from h4lo.states.files import read_labels, read_states

EVALUATION_KEYS = ("n", "mean", "median", "p75", "p90", "rmse", "max", "cdf")
STATES_KEYS = ("states", "adjacency", "unlabelled")  # of states.json
STATE_KEYS = ("id", "x", "y", "size", "floor", "n_samples", "n_poses")  # of each of its states


def tree_digest(path: Path) -> str:
    """A hash of every file's relative path and contents below ``path``."""
    digest = hashlib.sha256()
    for file in sorted(p for p in Path(path).rglob("*") if p.is_file()):
        digest.update(str(file.relative_to(path)).encode())
        digest.update(file.read_bytes())
    return digest.hexdigest()


def check_plugin_shape(plugin: Any, group: str) -> None:
    """The attributes every plugin of ``group`` must have."""
    assert isinstance(plugin.name, str) and plugin.name, "a plugin needs a non-empty name"
    assert plugin.api_version == API_VERSION, f"api_version {plugin.api_version}, expected {API_VERSION}"
    for method in required_methods(group):
        assert callable(getattr(plugin, method, None)), f"missing method {method}"
    plugin.Params()  # defaults must be valid


def run_stage_contract(plugin: Any, group: str, session: Session, params: Any = None) -> StageResult:
    """Run a stage plugin and check what every stage must do: no writes into the session, a valid
    StageResult, a JSON summary and a monotone progress."""
    check_plugin_shape(plugin, group)
    before = tree_digest(session.path)
    calls: list[tuple[int, int]] = []
    chosen = params if params is not None else plugin.Params()
    record = lambda d, t: calls.append((d, t))  # noqa: E731
    (result,) = run_plugin(group, plugin, [session], chosen, record)
    assert tree_digest(session.path) == before, "a stage plugin must not write into the session"
    assert isinstance(result, StageResult), "run() must return a StageResult"
    for rel, content in result.files.items():
        assert isinstance(rel, str) and not Path(rel).is_absolute() and ".." not in Path(rel).parts, rel
        assert isinstance(content, (bytes, str)), f"{rel}: content must be bytes or str"
    json.dumps(result.summary)
    done = [d for d, _ in calls]
    assert done == sorted(done), "progress must not go backwards"
    assert all(0 <= d <= t for d, t in calls), "progress needs 0 <= done <= total"
    return result


def _write(result: StageResult, folder: Path) -> Path:
    for rel, content in result.files.items():
        target = folder / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(content.encode() if isinstance(content, str) else content)
    return folder


def check_poses_plugin(plugin: Any, session: Session, tmp_path: Path, params: Any = None) -> StageResult:
    """Contract of a poses plugin: a sorted, finite trajectory.tum over the session's time span, and a
    well-formed map and graph when it writes them."""
    result = run_stage_contract(plugin, "poses", session, params)
    assert "trajectory.tum" in result.files, "a poses plugin must write trajectory.tum"
    folder = _write(result, tmp_path / "poses")
    traj = read_tum(folder / "trajectory.tum")
    assert len(traj) > 0 and np.all(np.isfinite(traj.poses))
    span = [session.read_table(n)["t"] if session.streams()[n]["kind"] == "table" else
            session.read_scans(n).t for n in ("lidar", "foot_imu", "imu") if session.has_stream(n)]
    if span:
        t = np.concatenate(span)
        assert traj.t[0] >= t.min() - 1.0 and traj.t[-1] <= t.max() + 1.0, "poses outside the session's time"
    if "map.yaml" in result.files:
        text = (folder / "map.yaml").read_text()
        for key in ("image", "resolution", "origin", "occupied_thresh", "free_thresh"):
            assert key in text, f"map.yaml lacks {key}"
        assert (folder / "map.pgm").read_bytes()[:2] == b"P5", "map.pgm must be a binary PGM (P5)"
    if "graph.json" in result.files:
        graph = json.loads((folder / "graph.json").read_text())
        assert {"nodes", "edges"} <= set(graph)
    return result


def check_states_plugin(plugin: Any, session: Session, tmp_path: Path, params: Any = None) -> StageResult:
    """Contract of a states plugin: states.json with every documented key and a valid adjacency,
    one label per RSS sample at its time on the session clock, and counts that match the labels."""
    result = run_stage_contract(plugin, "states", session, params)
    folder = _write(result, tmp_path / "states")
    document = json.loads((folder / "states.json").read_text())
    missing = [key for key in STATES_KEYS if key not in document]
    assert not missing, f"states.json lacks {missing} (docs/architecture.md)"
    for k, entry in enumerate(document["states"]):
        missing = [key for key in STATE_KEYS if key not in entry]
        assert not missing, f"states.json: states[{k}] lacks {missing} (docs/architecture.md)"
    states = read_states(folder / "states.json")  # H4loError names what is malformed
    ids = set(states.id.tolist())
    assert ids, "no states"
    assert states.id.tolist() == list(range(len(states))), "state ids must be 0, 1, ... in order"
    for i, j in states.adjacency.tolist():
        assert i in ids and j in ids and i != j, f"adjacency pair {(i, j)} names unknown states"
    labels = read_labels(folder / "labels.csv")
    rss, _ = read_rss(session)
    assert len(labels["t"]) == len(rss["t"]), "one label row per RSS sample"
    np.testing.assert_allclose(labels["t"], rss["t"], atol=1e-6, err_msg="labels.csv t must be the RSS "
                               "times on the session clock (h4lo.states.inputs.tag_paths reads them so)")
    state = labels["state"].astype(int)
    assert set(np.unique(state)) <= ids | {-1}
    counts = np.bincount(state[state >= 0], minlength=len(states))
    assert np.array_equal(states.n_samples, counts), "n_samples must count each state's rows in labels.csv"
    assert states.unlabelled == int(np.sum(state < 0)), "unlabelled must count the rows of state -1"
    assert np.all(states.n_poses >= 0) and states.n_poses.sum() > 0, "n_poses must count the poses in each state"
    return result


def check_fingerprints_plugin(plugin: Any, session: Session, tmp_path: Path, params: Any = None) -> StageResult:
    """Contract of a fingerprints plugin: a model and a held-out evaluation with the standard keys."""
    result = run_stage_contract(plugin, "fingerprints", session, params)
    assert "evaluation.json" in result.files, "a fingerprints plugin must write evaluation.json"
    evaluation = json.loads(_write(result, tmp_path / "fingerprints").joinpath("evaluation.json").read_text())
    missing = [k for k in EVALUATION_KEYS if k not in evaluation]
    assert not missing, f"evaluation.json lacks {missing}"
    return result


def check_importer(plugin: Any, source: Path, out: Path, params: Any = None) -> Session:
    """Contract of an importer: a session that passes ``h4lo check``, its source kept under raw/, and
    a refusal to overwrite an existing session."""
    check_plugin_shape(plugin, "importers")
    session = plugin.import_session(Path(source), Path(out), params if params is not None else plugin.Params())
    problems = check_session(Path(out))
    assert not problems, problems
    assert any((Path(out) / "raw").iterdir()), "an importer keeps the original bytes under raw/"
    with pytest.raises(H4loError):
        plugin.import_session(Path(source), Path(out), params if params is not None else plugin.Params())
    return session


def default_datasets_dir() -> Path:
    """``$H4LO_DATASETS``, or ``shared/datasets`` beside the checkout h4lo is installed from."""
    configured = os.environ.get("H4LO_DATASETS")
    return Path(configured) if configured else Path(__file__).resolve().parents[2] / "shared" / "datasets"


@pytest.fixture(scope="session")
def datasets_dir() -> Path:
    """The shared real datasets (``<repo>/../shared/datasets``).

    CI always has them, so there their absence fails the run; elsewhere the tests that need them
    skip with the reason.
    """
    path = default_datasets_dir()
    if not path.is_dir():
        if os.environ.get("CI"):
            pytest.fail(f"the shared datasets are expected at {path}")
        pytest.skip(f"the shared datasets are not at {path} (set H4LO_DATASETS)")
    return path


@pytest.fixture(scope="session")
def _h4lo_session_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from h4lo.simulate import simulate_session

    path = tmp_path_factory.mktemp("h4lo-template") / "session"
    simulate_session(path, seed=7, floors=1, minutes=0.5)
    return path


@pytest.fixture
def h4lo_session(_h4lo_session_template: Path, tmp_path: Path) -> Session:
    """A fresh copy of a 30-second simulated session (LiDAR, IMU, RSS, wrist, ground truth)."""
    target = tmp_path / "session"
    shutil.copytree(_h4lo_session_template, target)
    return Session.open(target)


@pytest.fixture
def h4lo_session_with_poses(h4lo_session: Session) -> Session:
    """The simulated session with its ground truth as the poses stage's output."""
    from h4lo.pipeline import run_stage, streams_digest
    from h4lo.plugins import load_plugin
    from h4lo.stage import no_progress

    plugin = load_plugin("poses", "reference")
    run_stage(h4lo_session, "poses", "reference", plugin, plugin.Params(), streams_digest(h4lo_session), no_progress)
    return h4lo_session


@pytest.fixture(scope="session")
def _h4lo_short_climb_template(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from h4lo.floors import FloorParams
    from h4lo.floors.detect import climbs
    from h4lo.floors.vertical import vertical_motion, vertical_specific_force
    from h4lo.simulate import simulate_walk
    from h4lo.simulate.session_writer import write_session

    sim = simulate_walk(seed=2, floors=2, minutes=2.5)  # up the stairs at 52 s, down at 121 s
    params = FloorParams()
    motion = vertical_motion(sim.imu["t"], vertical_specific_force(sim.imu, "imu"), climb_speed=params.climb_speed)
    down = climbs(motion, min_rise=0.35 * params.min_storey)[-1]
    damp_vertical_motion(sim.imu, down.t - 2.0, down.t_end + 2.0, keep=0.45)
    path = tmp_path_factory.mktemp("h4lo-short-climb") / "session"
    write_session(path, sim)
    return path


@pytest.fixture
def h4lo_short_climb_session(_h4lo_short_climb_template: Path, tmp_path: Path) -> Session:
    """A fresh copy of a 2.5-minute two-floor simulated session (up the stairs at 52 s, down at
    121 s) whose IMU measures under half of the climb back down (0.4 storeys, so it refuses it): the IMU alone cannot tell
    whether the walker reached the ground floor again; the scans can (:mod:`h4lo.slam.climbs`)."""
    target = tmp_path / "session"
    shutil.copytree(_h4lo_short_climb_template, target)
    return Session.open(target)


def damp_vertical_motion(imu: dict[str, np.ndarray], t0: float, t1: float, keep: float) -> None:
    """Scale, in place, the vertical part of the specific force (its departure from gravity) of
    the IMU samples within ``t0``..``t1`` by ``keep``, about the fused orientation's world up:
    an IMU that under-measures that climb."""
    from h4lo.floors.vertical import world_up_in_body

    acc = np.column_stack([np.asarray(imu[k], float) for k in ("ax", "ay", "az")])
    up = world_up_in_body(imu, acc)
    assert up is not None, "the IMU table needs its fused orientation (qw qx qy qz)"
    along = np.sum(up * acc, axis=1)
    inside = (np.asarray(imu["t"], float) >= t0) & (np.asarray(imu["t"], float) <= t1)
    acc[inside] -= (1.0 - keep) * (along[inside] - np.median(along))[:, None] * up[inside]
    for k, column in zip(("ax", "ay", "az"), acc.T):
        imu[k][:] = column


def check_climb_decided_by_scans(plugin: Any, session: Session, tmp_path: Path) -> StageResult:
    """On :func:`h4lo_short_climb_session`: the IMU alone leaves the walker upstairs after the
    short climb down; a poses plugin that lets the scans decide (:mod:`h4lo.slam.climbs`) writes
    that climb ``decided_by = lidar`` and puts 99 % of the poses at the right floor's height."""
    from h4lo.floors import FloorParams, session_floors
    from h4lo.floors.files import read_floor_changes

    truth = session.read_trajectory("ground_truth")
    imu_alone = session_floors(session, FloorParams())
    result = check_poses_plugin(plugin, session, tmp_path)
    folder = tmp_path / "poses"
    changes = [(tr.from_floor, tr.to_floor, tr.decided_by) for tr in read_floor_changes(folder / "floor_changes.csv")]
    assert changes == [(0, 1, "imu"), (1, 0, "lidar")], changes
    trajectory = read_tum(folder / "trajectory.tum")
    true_z = np.interp(trajectory.t, truth.t, truth.z)
    imu_z = imu_alone.z_at(trajectory.t)
    assert np.mean(np.abs(imu_z - true_z) < 1.0) < 0.9, "the IMU alone should miss the climb down"
    assert np.mean(np.abs(trajectory.z - true_z) < 1.0) > 0.99
    return result


def revolving_scans(walls: np.ndarray, pose_at: Any, stamps: np.ndarray, period: float = 0.5, beams: int = 360,
                    max_range: float = 15.0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """A slow LiDAR (one revolution per ``period`` s, ``beams`` per turn) among the wall segments
    ``walls (K, 4)``, carried along ``pose_at(t) -> (N, 3)``: each revolution stamped at its end,
    each point seen from where the LiDAR was when it was measured. Per stamp: the returns' angles,
    ranges and times relative to the stamp (in [-period, 0))."""
    from h4lo.simulate.building import raycast

    out = []
    dt = (np.arange(beams) / beams - 1.0) * period
    angle = 2 * np.pi * np.arange(beams) / beams
    for stamp in np.asarray(stamps, float):
        pose = pose_at(stamp + dt)
        dist, _ = raycast(walls, pose[:, :2], angle + pose[:, 2], max_range)
        ok = np.isfinite(dist)
        out.append((angle[ok], dist[ok], dt[ok]))
    return out
