"""Report test fixtures: artefacts in the documented formats (docs/architecture.md), written without the stages.

Used where a test needs exact control over the inputs (missing or corrupt files); the end-to-end
tests run the real stages on ``h4lo.simulate`` sessions instead.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from h4lo.geometry import Trajectory, format_tum
from h4lo.stage import StageResult
from h4lo.session import Session
from h4lo.simulate import simulate_session
from h4lo.tables import format_csv_table


def walk(rng: np.random.Generator, minutes: float, rate_hz: float = 10.0) -> Trajectory:
    """A walk between random waypoints in a 30 m x 20 m floor at 1.2 m/s."""
    n = int(minutes * 60 * rate_hz)
    points = rng.uniform([1, 1], [29, 19], size=(max(4, int(minutes * 6)), 2))
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    along = np.concatenate([[0], np.cumsum(seg)])
    s = np.linspace(0, min(along[-1], 1.2 * n / rate_hz), n)
    xy = np.column_stack([np.interp(s, along, points[:, 0]), np.interp(s, along, points[:, 1])])
    yaw = np.arctan2(*np.gradient(xy, axis=0)[:, ::-1].T)
    return Trajectory(t=1000.0 + np.arange(n) / rate_hz, poses=np.column_stack([xy, yaw]))


def occupancy_pgm(width_m: float, height_m: float, res: float) -> bytes:
    """A rectangular room with an inner wall, as a P5 PGM."""
    w, h = int(width_m / res), int(height_m / res)
    img = np.full((h, w), 254, np.uint8)
    img[:3], img[-3:], img[:, :3], img[:, -3:] = 0, 0, 0, 0
    img[: h // 2, w // 2 : w // 2 + 3] = 0
    return f"P5\n{w} {h}\n255\n".encode() + img.tobytes()


def make_session(path: Path, minutes: float = 2.0, seed: int = 1, n_aps: int = 6) -> Session:
    """A session with streams and every stage's artefacts (poses, states, fingerprints,
    localisation) on one floor."""
    path = Path(path)
    rng = np.random.default_rng(seed)
    session = Session.create(path, "synthetic walk", devices=[
        {"id": "lidar", "type": "lidar", "model": "RPLIDAR A1"},
        {"id": "imu", "type": "imu", "model": "BNO055"},
    ])
    truth = walk(rng, minutes)
    session.write_trajectory("ground_truth", truth, reference=True)
    aps = rng.uniform([0, 0], [30, 20], size=(n_aps, 2))
    t_rss = np.arange(truth.t[0], truth.t[-1], 1 / 3.0)
    t_all = np.repeat(t_rss, n_aps)
    ap_idx = np.tile(np.arange(n_aps), len(t_rss))
    pos = np.column_stack([np.interp(t_all, truth.t, truth.xy[:, i]) for i in range(2)])
    d = np.linalg.norm(pos - aps[ap_idx], axis=1)
    rssi = -45 - 20 * np.log10(np.maximum(d, 0.5)) + rng.normal(0, 3, len(d))
    heard = rssi > -95
    ap_names = np.array([f"ap{k}" for k in range(n_aps)])
    rss = {"t": t_all[heard], "ap": ap_names[ap_idx[heard]], "tag": np.full(heard.sum(), "tag1"),
           "rssi": np.round(rssi[heard], 1)}
    session.write_table("rss", rss, device="gateway", rate_hz=3.0)
    t_imu = np.arange(truth.t[0], truth.t[-1], 0.01)
    t_imu = t_imu[(t_imu < truth.t[0] + 30) | (t_imu > truth.t[0] + 40)]  # a 10 s gap
    zeros = np.zeros(len(t_imu))
    session.write_table("imu", {"t": t_imu, "ax": zeros, "ay": zeros, "az": zeros + 9.81,
                                "gx": zeros, "gy": zeros, "gz": zeros}, device="imu", rate_hz=100.0)
    (path / "streams" / "drops.csv").write_text(format_csv_table({
        "t": np.array([truth.t[0] + 30, truth.t[0] + 55.0]),
        "stream": np.array(["imu", "lidar"]), "kind": np.array(["gap", "checksum"]),
        "count": np.array([1000.0, 3.0]), "detail": np.array(["serial stall", "bad capsule"]),
    }))
    est = Trajectory(truth.t, truth.poses + rng.normal(0, [0.05, 0.05, 0.01], truth.poses.shape))
    graph = {
        "nodes": [{"id": k, "t": float(est.t[k]), "x": float(est.poses[k, 0]), "y": float(est.poses[k, 1]),
                   "yaw": float(est.poses[k, 2])} for k in range(0, len(est), 20)],
        "loop_closures": 2, "submaps": 3,
    }
    ids = [n["id"] for n in graph["nodes"]]
    graph["edges"] = [{"from": a, "to": b, "kind": "odometry", "dx": 0, "dy": 0, "dyaw": 0, "score": 1}
                      for a, b in zip(ids, ids[1:])]
    graph["edges"] += [{"from": ids[0], "to": ids[-1], "kind": "loop", "dx": 0, "dy": 0, "dyaw": 0, "score": 0.8}]
    session.write_derived("poses", StageResult({
        "trajectory.tum": format_tum(est),
        "map.pgm": occupancy_pgm(31, 21, 0.1),
        "map.yaml": "image: map.pgm\nresolution: 0.1\norigin: [-0.5, -0.5, 0.0]\nnegate: 0\n"
                    "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        "graph.json": json.dumps(graph),
    }), {"plugin": "synthetic", "version": "1"})
    # states: 2 m grid cells the walk visited
    cell = np.floor(pos / 2.0).astype(int)
    keys, state, counts = np.unique(cell, axis=0, return_inverse=True, return_counts=True)
    state = state.ravel()
    centres = (keys + 0.5) * 2.0
    pose_cells = np.floor(est.xy / 2.0).astype(int)
    n_poses = [int(np.sum(np.all(pose_cells == k, axis=1))) for k in keys]
    seq = state[np.flatnonzero(np.diff(state)) + 1]
    prev = state[np.flatnonzero(np.diff(state))]
    adjacency = sorted({(int(min(a, b)), int(max(a, b))) for a, b in zip(prev, seq)})
    labels_n = np.bincount(state[heard], minlength=len(keys))
    states_doc = {"states": [{"id": k, "x": float(centres[k, 0]), "y": float(centres[k, 1]), "size": 2.0,
                              "floor": 0, "n_samples": int(labels_n[k]), "n_poses": n_poses[k]}
                             for k in range(len(keys))],
                  "adjacency": [list(p) for p in adjacency], "unlabelled": 0}
    labels = {**rss, "x": np.round(pos[heard, 0], 3), "y": np.round(pos[heard, 1], 3),
              "floor": np.zeros(heard.sum()), "state": state[heard].astype(float)}
    session.write_derived("states", StageResult({
        "states.json": json.dumps(states_doc), "labels.csv": format_csv_table(labels),
    }), {"plugin": "synthetic", "version": "1"})
    pair = state[heard] * n_aps + ap_idx[heard]
    keys2, inv2, n2 = np.unique(pair, return_inverse=True, return_counts=True)
    mean2 = np.bincount(inv2, weights=rssi[heard]) / n2
    radio_map = {"state": (keys2 // n_aps).astype(float), "ap": ap_names[keys2 % n_aps],
                 "mean": np.round(mean2, 2), "std": np.full(len(keys2), 3.0), "n": n2.astype(float)}
    e_xy = truth.xy[::10] + rng.normal(0, 1.5, truth.xy[::10].shape)
    err = np.linalg.norm(e_xy - truth.xy[::10], axis=1)
    estimates = {"t": truth.t[::10], "x": e_xy[:, 0], "y": e_xy[:, 1], "floor": np.zeros(len(err)),
                 "state": np.zeros(len(err)), "p": np.full(len(err), 0.5),
                 "true_x": truth.xy[::10, 0], "true_y": truth.xy[::10, 1], "error": err}
    evaluation = {"n": len(err), "mean": float(err.mean()), "median": float(np.median(err)),
                  "p75": float(np.percentile(err, 75)), "p90": float(np.percentile(err, 90)),
                  "rmse": float(np.sqrt(np.mean(err**2))), "max": float(err.max()), "cdf": []}
    session.write_derived("fingerprints", StageResult({
        "model.json": json.dumps({"kind": "synthetic"}), "radio_map.csv": format_csv_table(radio_map),
        "estimates.csv": format_csv_table(estimates), "evaluation.json": json.dumps(evaluation),
    }), {"plugin": "synthetic", "version": "1"})
    session.write_derived("localisation", StageResult({
        "estimates.csv": format_csv_table(estimates), "evaluation.json": json.dumps(evaluation),
    }), {"plugin": "synthetic", "version": "1"})
    return session


@pytest.fixture(scope="session")
def simulated_session(tmp_path_factory) -> Path:
    """A simulated 1-minute walk (``h4lo.simulate``) through the real stages, with the
    reference poses plugin (ground truth as poses) so that it runs in seconds."""
    path = tmp_path_factory.mktemp("simulated") / "walk"
    simulate_session(path, seed=1, minutes=1.0)
    run = subprocess.run([str(Path(sys.executable).with_name("h4lo")), "run", str(path), "--poses",
                          "reference"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return path


@pytest.fixture(scope="session")
def synthetic_session(tmp_path_factory) -> Path:
    """A 2-minute session with every stage's artefacts (built once; copy it before changing it)."""
    return make_session(tmp_path_factory.mktemp("report") / "walk", minutes=2.0).path


@pytest.fixture
def session_copy(synthetic_session, tmp_path) -> Path:
    """A private copy of the synthetic session that a test may damage."""
    target = tmp_path / "walk"
    shutil.copytree(synthetic_session, target)
    return target
